//! Pixel → table millimetre mapping (a 3×3 homography).

use crate::config::Invalid;
use serde::{Deserialize, Serialize};

/// The `[calibration]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {}

impl CalibrationConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}
