//! The result of running a recipe on one frame: nodes, walls between nodes and line
//! segments, in pixel coordinates. Its JSON form is a public interface (see
//! `docs/json.md`): keys are only ever added, never renamed or removed.

use serde::{Deserialize, Serialize};

/// Segments are the Hough stage's own type; a detection carries them as they are.
pub use crate::recipe::vision::hough::Segment;

/// A nodal point: where walls meet, or where a wall ends (missing wall, defect, frame border).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Node {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    /// Number of walls that meet here (3 at a regular junction); 0 when the recipe does not know.
    #[serde(default)]
    pub degree: u8,
}

/// One wall, between two nodes given by id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Edge {
    pub a: u32,
    pub b: u32,
}

/// Everything one recipe found in one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub width: u32,
    pub height: u32,
    pub nodes: Vec<Node>,
    pub edges: Vec<Edge>,
    pub segments: Vec<Segment>,
}
