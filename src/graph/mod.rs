//! The `graph` recipe: from the grey frame to a planar wall/node graph with sub-pixel nodes.

use crate::config::Invalid;
use crate::detection::Detection;
use crate::recipe::{Detect, Trace};
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Parameters of the `graph` recipe (`[recipe.graph]` in the config).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphParams {}

impl GraphParams {
    pub fn validate(&self) -> Result<(), Invalid> {
        Ok(())
    }
}

/// The `graph` recipe with its scratch buffers.
pub struct GraphDetector {
    params: GraphParams,
}

impl GraphDetector {
    pub fn new(params: &GraphParams) -> GraphDetector {
        GraphDetector {
            params: params.clone(),
        }
    }
}

impl Detect for GraphDetector {
    fn detect(&mut self, gray: &GrayImage, _trace: &mut Trace) -> Detection {
        let _ = &self.params;
        Detection {
            width: gray.width(),
            height: gray.height(),
            ..Detection::default()
        }
    }
}
