//! Sinks that receive detections: JSON lines, overlay images, the serial link.

use crate::config::Invalid;
use serde::{Deserialize, Serialize};

/// The `[output]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {}

impl OutputConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}
