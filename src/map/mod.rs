//! The block map: the block's top face as the daemon knows it over time, nodes and walls with
//! ids that stay the same for the life of the map, positions fused over the frames that saw
//! them. This module owns the map's published form ([`MapSnapshot`], [`MapDelta`],
//! [`MapUpdate`]), which the serial link delivers and the operator's view draws.
//!
//! A new version is published only when the map changed in a way the controller must know:
//! a node or wall added or removed, a node's degree changed (most frames now see another
//! number of walls there; once settled, clearly more of them), or a node moved farther from
//! where the last version put it than its fused position's noise explains. While a node's
//! ring of observations fills, each view makes its position better and the published node
//! follows it to within
//! `move_tolerance_mm` (0.005 mm, half the wire's unit). Once the ring is full, the last-N mean
//! only wanders by its standard error: a move goes out only beyond `move_standard_errors` of
//! them (and the tolerance), so a block lying still goes quiet once the fusion settles. A
//! block nudged goes out at once: the tracks follow the frames' shift ([`fusion`]).
//!
//! [`BlockMap`] makes the versions: each frame in order, with its [`Confidence`]
//! ([`confidence`]), is either fused into the map's tracks ([`fusion`]), or flagged and left
//! out (low confidence, or far from the map). Frames far from the map that agree with each
//! other for `new_map_frames` frames in a row are a new block, or the block moved: they
//! start a new map. Positions are fused in pixels, where the detector's noise is known, and
//! published in table millimetres through the calibration. A part of the block hidden for a
//! while keeps its nodes, only older; a block that changed is a new map. A node or wall is
//! removed only when `remove_frames` frames in a row saw everything around it but not it
//! (it was never there: a chip on the table, a wall end at the border taken for a node).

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
    /// Nodes whose published position changed by more than the tolerance, or whose degree
    /// changed (the new position and degree).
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
    /// A published node is sent again only when its fused position moved farther than
    /// this, mm.
    pub move_tolerance_mm: f64,
    /// ... and, once its ring of observations is full, farther than this many standard
    /// errors of the fused position (what its noise explains).
    pub move_standard_errors: f64,
    /// Frames in a row that must see every neighbour of a node but not the node (both ends
    /// of a wall but not the wall) before it is removed from the map.
    pub remove_frames: u32,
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
            // Half the wire's unit (0.01 mm), the rounding the wire applies anyway. The
            // fused position of a still node creeps by less than the tolerance from frame to
            // frame, so the published node stays where it last crossed it: at the full unit
            // that left the published map of a clean block 0.056 px off its truth against
            // 0.048 at half of it (benches/map.rs, docs/results.md "Block map").
            move_tolerance_mm: 0.005,
            move_standard_errors: 6.0,
            remove_frames: 60,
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
            "move_standard_errors",
            self.move_standard_errors,
            0.0,
            1000.0,
        )?;
        check_range("remove_frames", self.remove_frames, 1, 100_000)?;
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
            main: Fusion::new(
                config.observations as usize,
                config.confirm_frames,
                config.remove_frames,
            ),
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
                self.config.remove_frames,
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
    /// joined or left, or a node moved by more than its noise explains.
    fn publish(&mut self, mapping: &Mapping) -> Option<MapUpdate> {
        let now = self.main.frames;
        let (floor, errors) = (
            self.config.move_tolerance_mm,
            self.config.move_standard_errors,
        );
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
        let (removed_nodes, removed_walls) = self.main.take_removed();
        for id in removed_nodes {
            // A new map starts empty: what its tracks removed before was never published.
            if let Ok(i) = snapshot.nodes.binary_search_by_key(&id, |n| n.id) {
                snapshot.nodes.remove(i);
                delta.removed_nodes.push(id);
            }
        }
        for ids in removed_walls {
            if let Ok(i) = snapshot.walls.binary_search_by_key(&ids, |w| (w.a, w.b)) {
                snapshot.walls.remove(i);
                delta.removed_walls.push(ids);
            }
        }
        for track in &self.main.tracks {
            let Some(id) = track.id else { continue };
            let age_frames = (now - track.last_frame) as u32;
            let (x_mm, y_mm) = to_mm(mapping, track.fused);
            let node = MapNode {
                id,
                x_px: track.fused[0],
                y_px: track.fused[1],
                x_mm,
                y_mm,
                degree: track.degree(),
                seen: track.seen,
                age_frames,
            };
            match snapshot.nodes.binary_search_by_key(&id, |n| n.id) {
                Ok(i) => {
                    let old = &mut snapshot.nodes[i];
                    // Like its position, a settled node's degree goes out only when the
                    // views clearly say so: border nodes seen about as often with either
                    // degree would flip with every frame of a still block.
                    let margin = if track.settled {
                        self.config.confirm_frames
                    } else {
                        0
                    };
                    let node = MapNode {
                        degree: track.degree_beyond(old.degree, margin),
                        ..node
                    };
                    (old.seen, old.age_frames) = (node.seen, node.age_frames);
                    let moved = (x_mm - old.x_mm).hypot(y_mm - old.y_mm);
                    // In mm, so a new block height moves the nodes too; the noise is in
                    // pixels, scaled where the node is.
                    let explained = || {
                        let noise_px = errors * track.standard_error_px;
                        let (nx, ny) = to_mm(mapping, [track.fused[0] + noise_px, track.fused[1]]);
                        (nx - x_mm).hypot(ny - y_mm)
                    };
                    let settled = track.settled && track.standard_error_px.is_finite();
                    // The degree tells the controller whether a node is a junction it may
                    // cut near, so a node whose degree changed goes out however still it is.
                    let regraded = node.degree != old.degree;
                    if regraded || (moved > floor && !(settled && moved <= explained())) {
                        *old = node;
                        delta.moved_nodes.push(node);
                    }
                }
                Err(i) => {
                    snapshot.nodes.insert(i, node);
                    delta.added_nodes.push(node);
                }
            }
        }
        for wall in self.main.walls.values() {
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
            && delta.removed_nodes.is_empty()
            && delta.added_walls.is_empty()
            && delta.removed_walls.is_empty());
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::CalibrationConfig;
    use crate::recipe::detection::{Edge, Node};

    /// A brick-wall lattice of 30 px walls in a 640 × 480 view (every node has two walls in
    /// its row and one up or down), nodes jittered a little from frame to frame, without the
    /// nodes inside `hidden`, and with the extra nodes and walls `extra` names.
    fn frame(
        i: u64,
        hidden: Option<[f64; 4]>,
        extra: &[[f64; 2]],
        extra_walls: &[(u32, u32)],
    ) -> Detection {
        lattice(i, 0.2, [0.0, 0.0], hidden, extra, extra_walls)
    }

    /// [`frame`] with the nodes jittered uniformly over `jitter` px and the block shifted.
    fn lattice(
        i: u64,
        jitter: f64,
        shift: [f64; 2],
        hidden: Option<[f64; 4]>,
        extra: &[[f64; 2]],
        extra_walls: &[(u32, u32)],
    ) -> Detection {
        let (cols, rows) = (20u32, 15u32);
        let at = |r: u32, c: u32| r * cols + c;
        let spread = jitter;
        let jitter = |k: u32, axis: u64| {
            let h = (u64::from(k) * 0x9e37_79b9 + i * 0x85eb_ca6b + axis * 0xc2b2_ae35) % 1000;
            (h as f64 / 1000.0 - 0.5) * spread
        };
        let mut nodes = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                let k = at(r, c);
                nodes.push(Node {
                    id: k,
                    x: 30.0 + 30.0 * f64::from(c) + jitter(k, 0) + shift[0],
                    y: 30.0 + 30.0 * f64::from(r) + jitter(k, 1) + shift[1],
                    degree: 0,
                    x_mm: None,
                    y_mm: None,
                });
            }
        }
        let mut edges = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                if c > 0 {
                    edges.push(Edge {
                        a: at(r, c - 1),
                        b: at(r, c),
                    });
                }
                if r > 0 && (r + c) % 2 == 1 {
                    edges.push(Edge {
                        a: at(r - 1, c),
                        b: at(r, c),
                    });
                }
            }
        }
        for (j, p) in extra.iter().enumerate() {
            let id = rows * cols + j as u32;
            nodes.push(Node {
                id,
                x: p[0],
                y: p[1],
                degree: 0,
                x_mm: None,
                y_mm: None,
            });
        }
        edges.extend(extra_walls.iter().map(|&(a, b)| Edge { a, b }));
        let inside = |n: &Node| {
            hidden.is_some_and(|[x0, y0, x1, y1]| n.x > x0 && n.x < x1 && n.y > y0 && n.y < y1)
        };
        let gone: std::collections::HashSet<u32> =
            nodes.iter().filter(|n| inside(n)).map(|n| n.id).collect();
        edges.retain(|e| !gone.contains(&e.a) && !gone.contains(&e.b));
        nodes.retain(|n| !gone.contains(&n.id));
        for e in &edges {
            for id in [e.a, e.b] {
                nodes.iter_mut().find(|n| n.id == id).unwrap().degree += 1;
            }
        }
        Detection {
            width: 640,
            height: 480,
            nodes,
            edges,
            segments: Vec::new(),
        }
    }

    #[test]
    fn what_the_frames_keep_contradicting_is_removed_and_a_hidden_part_stays() {
        let config = MapConfig {
            min_confidence: 0.0,
            remove_frames: 10,
            ..MapConfig::default()
        };
        let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
        let mut map = BlockMap::new(&config, mapping);
        // A chip in the middle of a cell, taken for a node with walls to two lattice nodes,
        // and a diagonal wall that is not there, for the first four frames.
        let chip = [[225.0, 165.0]];
        let chip_walls = [(300, 86), (300, 87), (45, 66)];
        for i in 0..4 {
            let seen = map.observe(&frame(i, None, &chip, &chip_walls));
            assert_eq!(seen.status, MapStatus::Fused);
        }
        let start = map.snapshot().clone();
        // Every node but the corner with one wall (30 px from the border: a wall end).
        assert_eq!(start.nodes.len(), 300);
        // The map's ids, by where the lattice has the nodes (row 4, column 6 is at 210, 150).
        let id_at = |x: f64, y: f64| {
            start
                .nodes
                .iter()
                .find(|n| (n.x_px - x).hypot(n.y_px - y) < 1.0)
                .unwrap()
                .id
        };
        let chip_id = id_at(225.0, 165.0);
        let (n86, n87, n45, n66) = (
            id_at(210.0, 150.0),
            id_at(240.0, 150.0),
            id_at(180.0, 90.0),
            id_at(210.0, 120.0),
        );
        let ids = |a: u32, b: u32| (a.min(b), a.max(b));
        let wall_of = |a, b| start.walls.iter().any(|w| (w.a, w.b) == ids(a, b));
        assert!(wall_of(chip_id, n86) && wall_of(chip_id, n87) && wall_of(n45, n66));
        // Then a knife head hides a part of the block for the rest of the run.
        let knife = Some([375.0, 105.0, 525.0, 285.0]);
        let mut removed = Vec::new();
        for i in 4..40 {
            let seen = map.observe(&frame(i, knife, &[], &[]));
            assert_eq!(seen.status, MapStatus::Fused, "frame {i}");
            if let Some(delta) = seen.update.and_then(|u| u.delta) {
                if !(delta.removed_nodes.is_empty() && delta.removed_walls.is_empty()) {
                    removed.push((i, delta.removed_nodes.clone(), delta.removed_walls.clone()));
                }
            }
        }
        // Ten frames saw every neighbour of the chip but not the chip, both ends of the
        // diagonal but not the diagonal: removed once, with the chip's walls.
        assert_eq!(
            removed,
            vec![(13, vec![chip_id], {
                let mut w = vec![ids(chip_id, n86), ids(chip_id, n87), ids(n45, n66)];
                w.sort_unstable();
                w
            })]
        );
        let end = map.snapshot();
        assert_eq!(end.nodes.len(), 299);
        assert!(end.walls.iter().all(|w| w.a != chip_id && w.b != chip_id));
        // The hidden nodes stay, aged by the 36 frames they were hidden, with their ids.
        let hidden: Vec<&MapNode> = end
            .nodes
            .iter()
            .filter(|n| n.x_px > 375.0 && n.x_px < 525.0 && n.y_px > 105.0 && n.y_px < 285.0)
            .collect();
        assert_eq!(hidden.len(), 5 * 6);
        assert!(hidden.iter().all(|n| n.age_frames == 36), "{hidden:?}");
        for n in &end.nodes {
            let before = start.nodes.iter().find(|m| m.id == n.id).unwrap();
            assert!((n.x_px - before.x_px).hypot(n.y_px - before.y_px) < 0.3);
        }
    }

    #[test]
    fn a_wall_found_late_makes_its_nodes_junctions_at_the_controller() {
        let config = MapConfig {
            min_confidence: 0.0,
            ..MapConfig::default()
        };
        let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
        let mut map = BlockMap::new(&config, mapping);
        // Nodes that never move, so only their degree can change. The first frames miss the
        // wall between the junctions at (180, 150) and (210, 150): both have two walls there.
        let ends = [[180.0, 150.0], [210.0, 150.0]];
        let at = |d: &Detection, p: [f64; 2]| {
            d.nodes
                .iter()
                .position(|n| (n.x - p[0]).hypot(n.y - p[1]) < 0.5)
                .unwrap()
        };
        let without_the_wall = |i| {
            let mut d = lattice(i, 0.0, [0.0, 0.0], None, &[], &[]);
            let (a, b) = (at(&d, ends[0]), at(&d, ends[1]));
            let (ida, idb) = (d.nodes[a].id, d.nodes[b].id);
            d.edges
                .retain(|e| (e.a.min(e.b), e.a.max(e.b)) != (ida.min(idb), ida.max(idb)));
            d.nodes[a].degree -= 1;
            d.nodes[b].degree -= 1;
            d
        };
        let degrees = |map: &BlockMap| {
            ends.map(|p| {
                let s = map.snapshot();
                s.nodes
                    .iter()
                    .find(|n| (n.x_px - p[0]).hypot(n.y_px - p[1]) < 0.5)
                    .unwrap()
                    .degree
            })
        };
        for i in 0..4 {
            map.observe(&without_the_wall(i));
        }
        assert_eq!(degrees(&map), [2, 2]);
        let full = lattice(0, 0.0, [0.0, 0.0], None, &[], &[]);
        assert_eq!(full.nodes[at(&full, ends[0])].degree, 3);
        let mut regraded = 0;
        for i in 4..12 {
            let seen = map.observe(&lattice(i, 0.0, [0.0, 0.0], None, &[], &[]));
            regraded += seen.update.and_then(|u| u.delta).map_or(0, |d| {
                d.moved_nodes.iter().filter(|n| n.degree == 3).count()
            });
        }
        // Once most frames have seen the wall, both nodes go out again as junctions.
        assert_eq!(degrees(&map), [3, 3]);
        assert_eq!(regraded, 2);

        // A wall seen in every other frame from the start: the commonest degree flips with
        // every frame; once the nodes have settled, their degree no longer goes out.
        let mut map = BlockMap::new(&config, map.mapping.clone());
        let mut versions_late = 0;
        for i in 0..80 {
            let d = if i % 2 == 0 {
                without_the_wall(i)
            } else {
                lattice(i, 0.0, [0.0, 0.0], None, &[], &[])
            };
            let published = map.observe(&d).update.is_some();
            if i >= 40 && published {
                versions_late += 1;
            }
        }
        assert_eq!(versions_late, 0);
    }

    #[test]
    fn a_still_block_goes_quiet_once_settled_and_a_nudged_one_goes_out_at_once() {
        let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
        // Nodes scattered over 1 px (0.1 mm) from frame to frame, as a noisy detector does.
        let still = |i| lattice(i, 1.0, [0.0, 0.0], None, &[], &[]);
        let versions_after_settling = |config: &MapConfig| {
            let mut map = BlockMap::new(config, mapping.clone());
            let late = (0..120)
                .filter(|&i| map.observe(&still(i)).update.is_some() && i >= 40)
                .count();
            (map, late)
        };
        let fixed = MapConfig {
            min_confidence: 0.0,
            move_standard_errors: 0.0,
            ..MapConfig::default()
        };
        // The tolerance alone: the last-30 mean keeps wandering past 0.01 mm.
        let (_, chatty) = versions_after_settling(&fixed);
        assert!(chatty > 40, "{chatty}");
        let (mut map, quiet) = versions_after_settling(&MapConfig {
            move_standard_errors: MapConfig::default().move_standard_errors,
            ..fixed
        });
        assert_eq!(quiet, 0);
        let before = map.snapshot().clone();
        // Every node but the corner with one wall.
        assert_eq!(before.nodes.len(), 299);
        // Nudged by 0.22 mm: every node goes out in the third frame that sees it there.
        let shift = [2.0, 1.0];
        for i in 120..126 {
            let seen = map.observe(&lattice(i, 1.0, shift, None, &[], &[]));
            assert_eq!(seen.status, MapStatus::Fused);
            let moved = seen
                .update
                .and_then(|u| u.delta)
                .map_or(0, |d| d.moved_nodes.len());
            if i == 122 {
                assert_eq!(moved, 299, "frame {i}");
            }
        }
        let after = map.snapshot();
        for (a, b) in before.nodes.iter().zip(&after.nodes) {
            assert_eq!(a.id, b.id);
            let off = (b.x_px - a.x_px - shift[0]).hypot(b.y_px - a.y_px - shift[1]);
            assert!(off < 0.75, "{a:?} {b:?}");
        }
    }
}
