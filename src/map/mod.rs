//! The block map: the block's top face as the daemon knows it over time, nodes and walls with
//! ids that stay the same for the life of the map, positions fused over the frames that saw
//! them. This module owns the map's published form ([`MapSnapshot`], [`MapDelta`],
//! [`MapUpdate`]), which the serial link delivers and the operator's view draws.
//!
//! A new version is published only when the map changed in a way the controller must know:
//! a node or wall added or removed, or a node moved by more than the tolerance from where the
//! last version put it. A block lying still therefore costs nothing on the line.
//!
//! [`BlockMap`] makes the versions: each frame in order, with its [`Confidence`]
//! ([`confidence`]), is either fused into the map's tracks ([`fusion`]), or flagged and left
//! out (low confidence, or far from the map). Frames far from the map that agree with each
//! other for `new_map_frames` frames in a row are a new block, or the block moved: they
//! start a new map. Positions are fused in pixels, where the detector's noise is known, and
//! published in table millimetres through the calibration. Nodes and walls are never
//! removed from a map: a part of the block hidden for a while keeps its nodes, only older;
//! a block that changed is a new map.

mod confidence;
mod fusion;

pub use confidence::Confidence;

use crate::calib::{Mapping, SharedMapping};
use crate::recipe::detection::Detection;
use crate::validate::{check_range, Invalid};
use fusion::{FrameNodes, Fusion};
use serde::{Deserialize, Serialize};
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

/// The `[map]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Observations per node in its robust mean: the last frames that saw it.
    pub observations: u32,
    /// Frames in a row that must see a new node or wall before it joins the map.
    pub confirm_frames: u32,
    /// A published node is sent again when its fused position moved farther than this, mm.
    pub move_tolerance_mm: f64,
    /// A frame whose nodes lie farther than this from the map's (mm) does not belong to it.
    pub new_map_distance_mm: f64,
    /// Frames in a row that do not belong to the map but agree with each other before they
    /// start a new map (a new block, or the block moved).
    pub new_map_frames: u32,
    /// Share of a frame's nodes that must match the map's for the frame to belong to it.
    pub min_match: f64,
    /// Frames with a lower confidence (0..1) are flagged and never change the map.
    pub min_confidence: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            observations: 30,
            confirm_frames: 3,
            move_tolerance_mm: 0.05,
            new_map_distance_mm: 1.0,
            new_map_frames: 5,
            min_match: 0.5,
            min_confidence: 0.5,
        }
    }
}

impl MapConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("observations", self.observations, 1, 1000)?;
        check_range("confirm_frames", self.confirm_frames, 1, 1000)?;
        check_range("move_tolerance_mm", self.move_tolerance_mm, 0.0, 100.0)?;
        check_range(
            "new_map_distance_mm",
            self.new_map_distance_mm,
            0.0,
            10_000.0,
        )?;
        check_range("new_map_frames", self.new_map_frames, 1, 1000)?;
        check_range("min_match", self.min_match, 0.0, 1.0)?;
        check_range("min_confidence", self.min_confidence, 0.0, 1.0)?;
        Ok(())
    }
}

/// What the map made of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MapStatus {
    /// Fused into the map.
    Fused,
    /// Below `min_confidence`: left out.
    LowConfidence,
    /// Confident, but not this block where the map has it: left out (it counts towards a
    /// new map when the next frames agree with it).
    FarFromMap,
    /// Started a new map, with the frames before it that agreed with it.
    NewMap,
}

/// One frame through the map.
#[derive(Debug, Clone)]
pub struct MapFrame {
    pub confidence: Confidence,
    pub status: MapStatus,
    /// The version this frame published, if any.
    pub update: Option<MapUpdate>,
}

/// The block map: fuses frames in order and publishes versions (see the module doc).
pub struct BlockMap {
    config: MapConfig,
    /// The link's pixel → machine-mm mapping; read once per frame, so a new block height
    /// moves the published nodes (as changes) from the next frame on.
    mapping: SharedMapping,
    main: Fusion,
    /// Frames far from the map that agree with each other, and how many in a row.
    challenger: Option<(Fusion, u32)>,
    frame: FrameNodes,
    /// The latest version, with the seen counts and ages of the latest fused frame.
    current: Arc<MapSnapshot>,
}

impl BlockMap {
    pub fn new(config: &MapConfig, mapping: SharedMapping) -> BlockMap {
        BlockMap {
            main: Fusion::new(config.observations as usize, config.confirm_frames),
            config: config.clone(),
            mapping,
            challenger: None,
            frame: FrameNodes::default(),
            current: Arc::new(MapSnapshot::default()),
        }
    }

    /// The latest version (map id 0, version 0 and empty before the first), with the seen
    /// counts and ages as of the latest fused frame.
    pub fn snapshot(&self) -> &Arc<MapSnapshot> {
        &self.current
    }

    /// Takes the next frame's detection, in frame order.
    pub fn observe(&mut self, detection: &Detection) -> MapFrame {
        let confidence = Confidence::of(detection);
        if confidence.value < self.config.min_confidence {
            return MapFrame {
                confidence,
                status: MapStatus::LowConfidence,
                update: None,
            };
        }
        self.frame.fill(detection);
        let mapping = self.mapping.current();
        let status = if self.belongs(detection, &mapping) {
            self.main.fuse(&self.frame);
            self.challenger = None;
            MapStatus::Fused
        } else if self.challenge(detection, &mapping) {
            let (fusion, _) = self.challenger.take().expect("a challenger that won");
            self.main = fusion;
            self.current = Arc::new(MapSnapshot {
                map_id: self.current.map_id + 1,
                ..MapSnapshot::default()
            });
            MapStatus::NewMap
        } else {
            MapStatus::FarFromMap
        };
        let update = match status {
            MapStatus::Fused | MapStatus::NewMap => self.publish(&mapping),
            _ => None,
        };
        MapFrame {
            confidence,
            status,
            update,
        }
    }

    /// Whether the frame (in `self.frame`) is of the map's block where the map has it; a
    /// map with no confirmed node yet takes any confident frame.
    fn belongs(&mut self, detection: &Detection, mapping: &Mapping) -> bool {
        let reg = self.main.register(&self.frame);
        self.main.next_id == 0 || self.agrees(&reg, detection, mapping)
    }

    fn agrees(&self, reg: &fusion::Registration, detection: &Detection, mapping: &Mapping) -> bool {
        let centre = [
            f64::from(detection.width.max(1) - 1) / 2.0,
            f64::from(detection.height.max(1) - 1) / 2.0,
        ];
        let a = to_mm(mapping, centre);
        let b = to_mm(
            mapping,
            [centre[0] + reg.shift_px[0], centre[1] + reg.shift_px[1]],
        );
        let shift_mm = (a.0 - b.0).hypot(a.1 - b.1);
        reg.matched_share() >= self.config.min_match && shift_mm <= self.config.new_map_distance_mm
    }

    /// Feeds a frame far from the map to the challenger; true when it has agreed with
    /// enough frames in a row to become the map.
    fn challenge(&mut self, detection: &Detection, mapping: &Mapping) -> bool {
        let fresh = || {
            Fusion::new(
                self.config.observations as usize,
                self.config.confirm_frames,
            )
        };
        let mut challenger = match self.challenger.take() {
            Some((mut fusion, run)) => {
                let reg = fusion.register(&self.frame);
                if self.agrees(&reg, detection, mapping) {
                    (fusion, run + 1)
                } else {
                    let mut f = fresh();
                    f.register(&self.frame);
                    (f, 1)
                }
            }
            None => {
                let mut f = fresh();
                f.register(&self.frame);
                (f, 1)
            }
        };
        challenger.0.fuse(&self.frame);
        let won = challenger.1 >= self.config.new_map_frames;
        self.challenger = Some(challenger);
        won
    }

    /// Brings `current` up to date with the main tracks; a new version when a node or wall
    /// joined or a node moved by more than the tolerance.
    fn publish(&mut self, mapping: &Mapping) -> Option<MapUpdate> {
        let now = self.main.frames;
        let tolerance = self.config.move_tolerance_mm;
        let snapshot = Arc::make_mut(&mut self.current);
        let mut delta = MapDelta {
            map_id: snapshot.map_id,
            from_version: snapshot.version,
            ..MapDelta::default()
        };
        if snapshot.map_id == 0 {
            snapshot.map_id = 1;
            delta.map_id = 1;
        }
        let known = snapshot.nodes.len();
        snapshot.nodes.resize(
            self.main.next_id as usize,
            MapNode {
                id: 0,
                x_px: 0.0,
                y_px: 0.0,
                x_mm: 0.0,
                y_mm: 0.0,
                degree: 0,
                seen: 0,
                age_frames: 0,
            },
        );
        for track in &self.main.tracks {
            let Some(id) = track.id else { continue };
            let node = &mut snapshot.nodes[id as usize];
            node.seen = track.seen;
            node.age_frames = (now - track.last_frame) as u32;
            let (x_mm, y_mm) = to_mm(mapping, track.fused);
            let fresh = id as usize >= known;
            if fresh || (x_mm - node.x_mm).hypot(y_mm - node.y_mm) > tolerance {
                *node = MapNode {
                    id,
                    x_px: track.fused[0],
                    y_px: track.fused[1],
                    x_mm,
                    y_mm,
                    degree: track.degree(),
                    seen: track.seen,
                    age_frames: node.age_frames,
                };
                if fresh {
                    delta.added_nodes.push(*node);
                } else {
                    delta.moved_nodes.push(*node);
                }
            }
        }
        for wall in self.main.walls.values_mut() {
            let Some((a, b)) = wall.ids else { continue };
            let age_frames = (now - wall.last_frame) as u32;
            match snapshot.walls.binary_search_by_key(&(a, b), |w| (w.a, w.b)) {
                Ok(i) => {
                    snapshot.walls[i].seen = wall.seen;
                    snapshot.walls[i].age_frames = age_frames;
                }
                Err(i) => {
                    let w = MapWall {
                        a,
                        b,
                        seen: wall.seen,
                        age_frames,
                    };
                    snapshot.walls.insert(i, w);
                    delta.added_walls.push(w);
                }
            }
        }
        let changed = !(delta.added_nodes.is_empty()
            && delta.moved_nodes.is_empty()
            && delta.added_walls.is_empty());
        if !changed {
            return None;
        }
        delta.added_nodes.sort_by_key(|n| n.id);
        delta.moved_nodes.sort_by_key(|n| n.id);
        delta.added_walls.sort_by_key(|w| (w.a, w.b));
        snapshot.version += 1;
        let first = snapshot.version == 1;
        Some(MapUpdate {
            snapshot: self.current.clone(),
            delta: (!first).then(|| Arc::new(delta)),
        })
    }
}

/// Machine mm of a pixel position; NaN where the mapping has none (behind the camera).
fn to_mm(mapping: &Mapping, p: [f64; 2]) -> (f64, f64) {
    mapping.to_mm(p[0], p[1]).unwrap_or((f64::NAN, f64::NAN))
}

impl MapSnapshot {
    /// The map as a detection in a `width` × `height` view (node ids are map ids), so it is
    /// scored against ground truth exactly like a single frame ([`crate::tools::eval`]).
    pub fn as_detection(&self, width: u32, height: u32) -> Detection {
        use crate::recipe::detection::{Edge, Node};
        Detection {
            width,
            height,
            nodes: self
                .nodes
                .iter()
                .map(|n| Node {
                    id: n.id,
                    x: n.x_px,
                    y: n.y_px,
                    degree: n.degree,
                    x_mm: Some(n.x_mm),
                    y_mm: Some(n.y_mm),
                })
                .collect(),
            edges: self.walls.iter().map(|w| Edge { a: w.a, b: w.b }).collect(),
            segments: Vec::new(),
        }
    }
}
