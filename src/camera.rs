//! Live capture from a V4L2 camera with the `v4l` crate.

use crate::config::Invalid;
use serde::{Deserialize, Serialize};

/// The `[camera]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {}

impl CameraConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}
