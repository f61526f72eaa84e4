//! Log lines for the journal or a terminal.

use crate::config::Invalid;
use serde::{Deserialize, Serialize};

/// The `[logging]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingConfig {}

impl LoggingConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}
