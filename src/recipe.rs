//! Recipes: sequences of stages, with unioned branches, that turn a grey frame into a detection.

use crate::config::Invalid;
use serde::{Deserialize, Serialize};

/// The `[recipe]` section of the config.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecipeConfig {}

impl RecipeConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}
