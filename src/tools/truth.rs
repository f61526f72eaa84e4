//! Ground truth for a frame (`STEM.truth.json`), in the format of the shared evaluation set:
//! nodes on the top edges of the walls, walls between them, and the frame's cell and wall size.

use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthNode {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub degree: u8,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TruthEdge {
    pub a: u32,
    pub b: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub width: u32,
    pub height: u32,
    #[serde(default)]
    pub preset: String,
    #[serde(default)]
    pub seed: u64,
    pub cell_size_px: f64,
    pub wall_px: f64,
    pub nodes: Vec<TruthNode>,
    pub edges: Vec<TruthEdge>,
    #[serde(default)]
    pub params: serde_json::Value,
}

impl Truth {
    /// Reads a truth file; errors name the file and what is wrong with it.
    pub fn load(path: &Path) -> anyhow::Result<Truth> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| crate::input_error(format!("{}: cannot read: {e}", path.display())))?;
        serde_json::from_str(&text)
            .map_err(|e| crate::input_error(format!("{}: bad truth file: {e}", path.display())))
    }
}
