//! The serial link to the cutting controller: port handling and reliable delivery.

use crate::config::Invalid;
use serde::{Deserialize, Serialize};

/// The `[serial]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialConfig {}

impl SerialConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}
