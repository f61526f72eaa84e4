//! The block map: the block's top face as the daemon knows it over time, nodes and walls with
//! ids that stay the same for the life of the map, positions fused over the frames that saw
//! them. This module owns the map's published form ([`MapSnapshot`], [`MapDelta`],
//! [`MapUpdate`]), which the serial link delivers and the operator's view draws.
//!
//! A new version is published only when the map changed in a way the controller must know:
//! a node or wall added or removed, or a node moved by more than the tolerance from where the
//! last version put it. A block lying still therefore costs nothing on the line.

use std::sync::Arc;

/// One node of the map, where its last published version put it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MapNode {
    /// Stable for the life of the map: the same physical node keeps its id.
    pub id: u32,
    /// Fused image position (pixel centres at integer coordinates).
    pub x_px: f64,
    pub y_px: f64,
    /// Machine coordinates of the fused position, on the block's top face.
    pub x_mm: f64,
    pub y_mm: f64,
    /// Walls that meet here (3 at a regular junction).
    pub degree: u8,
    /// Frames that saw this node.
    pub seen: u32,
    /// Frames since a frame last saw it (0: seen in the newest frame); a hidden part of the
    /// block keeps its nodes, only older.
    pub age_frames: u32,
}

/// One wall of the map, between two node ids (`a < b`); the pair is the wall's id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct MapWall {
    pub a: u32,
    pub b: u32,
    pub seen: u32,
    pub age_frames: u32,
}

/// A whole version of the map: nodes sorted by id, walls sorted by `(a, b)`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct MapSnapshot {
    /// Changes whenever a new map starts (a new block, or the block moved).
    pub map_id: u32,
    /// Starts at 1 for a new map and grows by one with each published change.
    pub version: u32,
    pub nodes: Vec<MapNode>,
    pub walls: Vec<MapWall>,
}

/// What turns version `from_version` of map `map_id` into `from_version + 1`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct MapDelta {
    pub map_id: u32,
    pub from_version: u32,
    pub added_nodes: Vec<MapNode>,
    /// Nodes whose published position changed by more than the tolerance (new position).
    pub moved_nodes: Vec<MapNode>,
    pub removed_nodes: Vec<u32>,
    pub added_walls: Vec<MapWall>,
    pub removed_walls: Vec<(u32, u32)>,
}

/// A newly published version: the whole map, and the change from the version before when
/// there is one (`None` for the first version of a new map).
#[derive(Debug, Clone)]
pub struct MapUpdate {
    pub snapshot: Arc<MapSnapshot>,
    pub delta: Option<Arc<MapDelta>>,
}
