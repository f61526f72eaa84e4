//! The tracks of one map: a frame's nodes matched to the tracks, each track's position as the
//! robust mean of its last observations, and the confirmation that turns a track or a wall
//! seen in enough frames in a row into a part of the map with an id.
//!
//! Matching is in two steps because the honeycomb repeats: nearest tracks within half a wall
//! length give the frame's shift against the map (their median), then each node takes the
//! nearest track within 0.3 wall lengths of its shifted position, one node per track. A node
//! that matches nothing and lies farther than that from every track starts a new tentative
//! track; one that lost its track to a nearer node starts nothing, so a node is never
//! duplicated. A tentative track is confirmed (gets an id) when it was seen in the last
//! `confirm_frames` frames in a row and in [`CONFIRM_SHARE`] of the frames since it was
//! first seen: a node at the frame border that the detector finds in some frames and not in
//! others (its walls cut by the border) stays tentative however often it comes three times
//! in a row. One not seen for [`FORGET_FRAMES`] frames is dropped (it was noise, or the edge
//! of something passing over the block); a confirmed one is never dropped, only aged.
//!
//! Each track knows how well its fused position is known: the standard error of its robust
//! mean, from the scatter of the views it averages. While its ring of observations fills,
//! every view makes the position better; once full, a new view only replaces an old one, and
//! the fused position wanders by about that standard error with nothing learnt (the map
//! publishes a settled node's move only beyond it). When the frame's shift against the
//! tracks is more than [`NUDGE_PX`] for `confirm_frames` frames in a row, the block was
//! nudged: every track's older views move by that shift, so the fused positions follow at
//! once (a robust mean would resist until half its ring had the new place), the hidden
//! nodes with the rest, and no ring loses what it knows.

use crate::recipe::detection::Detection;

const NONE: u32 = u32::MAX;

/// Wall ends this close to the frame border are where the border cuts a wall.
const BORDER_CUT_PX: f64 = 4.0;

/// The share of the frames since a tentative track was first seen that must have seen it
/// before it is confirmed.
const CONFIRM_SHARE: f64 = 0.8;

/// A tentative track unseen for this many frames is dropped.
const FORGET_FRAMES: u64 = 60;

/// A frame shifted against the tracks by more than this (the median of its nodes' offsets:
/// of a 2000-node frame with 0.2 px scatter a node, about 0.2 / √2000 px of noise) is of a
/// nudged block, once `confirm_frames` in a row are.
const NUDGE_PX: f64 = 0.25;

/// The matching radii, as shares of the typical wall length.
const COARSE_RADIUS: f64 = 0.5;
const FINE_RADIUS: f64 = 0.3;

/// A frame's nodes as the map takes them (junctions, and wall ends at the frame border) and
/// the walls between them.
#[derive(Debug, Default)]
pub(super) struct FrameNodes {
    pub pos: Vec<[f64; 2]>,
    pub degree: Vec<u8>,
    /// Walls as pairs of indices into `pos`.
    pub walls: Vec<(u32, u32)>,
    /// Median wall length of the frame, pixels.
    pub wall_px: f64,
    slot: Vec<u32>,
    lengths: Vec<f64>,
}

impl FrameNodes {
    /// Refills from `detection`, reusing the buffers.
    pub fn fill(&mut self, detection: &Detection) {
        self.pos.clear();
        self.degree.clear();
        self.walls.clear();
        self.lengths.clear();
        let max_id = detection
            .nodes
            .iter()
            .map(|n| n.id)
            .max()
            .map_or(0, |m| m as usize + 1);
        self.slot.clear();
        // Recipes number nodes by position; a sparse list still indexes, through `slot`.
        self.slot
            .resize(max_id.min(16 * detection.nodes.len() + 16), NONE);
        for (i, n) in detection.nodes.iter().enumerate() {
            if let Some(s) = self.slot.get_mut(n.id as usize) {
                *s = i as u32;
            }
        }
        let slot = |id: u32| self.slot.get(id as usize).copied().unwrap_or(NONE);
        for e in &detection.edges {
            let (a, b) = (slot(e.a), slot(e.b));
            if a != NONE && b != NONE && a != b {
                let (p, q) = (&detection.nodes[a as usize], &detection.nodes[b as usize]);
                self.lengths.push((p.x - q.x).hypot(p.y - q.y));
            }
        }
        self.wall_px = if self.lengths.is_empty() {
            0.0
        } else {
            let mid = self.lengths.len() / 2;
            *self.lengths.select_nth_unstable_by(mid, f64::total_cmp).1
        };
        // A wall end inside the view is where something over the block cuts a wall; near the
        // frame border it is a node whose other walls the border cuts, except right at the
        // border, where it is the cut itself.
        let (w, h) = (f64::from(detection.width), f64::from(detection.height));
        let within = |x: f64, y: f64, d: f64| x < d || y < d || x > w - 1.0 - d || y > h - 1.0 - d;
        let reach = self.wall_px;
        let near_border = |x: f64, y: f64| within(x, y, reach) && !within(x, y, BORDER_CUT_PX);
        for s in self.slot.iter_mut() {
            if *s == NONE {
                continue;
            }
            let n = &detection.nodes[*s as usize];
            if n.degree >= 2 || (n.degree == 1 && near_border(n.x, n.y)) {
                *s = self.pos.len() as u32;
                self.pos.push([n.x, n.y]);
                self.degree.push(n.degree);
            } else {
                *s = NONE;
            }
        }
        for e in &detection.edges {
            let (a, b) = (self.slot(e.a), self.slot(e.b));
            if a != NONE && b != NONE && a != b {
                self.walls.push((a, b));
            }
        }
    }

    fn slot(&self, id: u32) -> u32 {
        self.slot.get(id as usize).copied().unwrap_or(NONE)
    }
}

/// One node of the map, confirmed (with an id) or tentative.
#[derive(Debug, Clone)]
pub(super) struct Track {
    /// Names the track in wall keys while it has no id yet.
    key: u32,
    pub id: Option<u32>,
    /// The last observations: position and the degree the frame saw (capped at 3).
    ring: Vec<Observation>,
    next: usize,
    pub fused: [f64; 2],
    /// The newest view replaced an older one: the ring was full before it.
    pub settled: bool,
    /// Standard error of `fused`, pixels (the scatter of its views over their root count;
    /// infinite with fewer than three).
    pub standard_error_px: f64,
    pub seen: u32,
    streak: u32,
    pub last_frame: u64,
    /// The frame it was first seen in.
    first_frame: u64,
    /// Frames in a row that saw every neighbour of the node but not the node.
    contradicted: u32,
    /// Observed degrees up to 2 (at the frame border), 3, and 4 or more.
    degrees: [u32; 3],
}

impl Track {
    fn fuse_views(&mut self, scratch: &mut Vec<f64>) {
        let fused = robust_mean(&self.ring, scratch);
        self.fused = fused.pos;
        self.standard_error_px = fused.standard_error_px;
    }

    /// Where a degree is counted in `degrees`.
    fn degree_class(degree: u8) -> usize {
        (degree.clamp(2, 4) - 2) as usize
    }

    /// The degree observed most often.
    pub fn degree(&self) -> u8 {
        let best = (0..3).max_by_key(|&i| (self.degrees[i], i)).unwrap_or(1);
        best as u8 + 2
    }

    /// The degree to publish for a node whose last version had `published`: the commonest
    /// one once it has been observed `margin` times more often than `published`, so a node
    /// at the border seen about as often with either degree does not flip with every frame.
    pub fn degree_beyond(&self, published: u8, margin: u32) -> u8 {
        let count = |degree: u8| self.degrees[Track::degree_class(degree)];
        let best = self.degree();
        if count(best) >= count(published) + margin {
            best
        } else {
            published
        }
    }
}

/// One wall of the map, between two tracks; it gets its ids once both ends have theirs.
#[derive(Debug, Clone, Copy)]
pub(super) struct Wall {
    pub ids: Option<(u32, u32)>,
    pub seen: u32,
    streak: u32,
    pub last_frame: u64,
    /// Frames in a row that saw both ends of the wall but not the wall.
    contradicted: u32,
}

/// How a frame lies against the tracks: shift and the share of its nodes that matched.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Registration {
    pub nodes: usize,
    pub matched: usize,
    pub shift_px: [f64; 2],
}

impl Registration {
    pub fn matched_share(&self) -> f64 {
        if self.nodes == 0 {
            0.0
        } else {
            self.matched as f64 / self.nodes as f64
        }
    }
}

/// The tracks and walls of one map, and the scratch of matching a frame to them.
pub(super) struct Fusion {
    pub tracks: Vec<Track>,
    /// By the keys of their two tracks, smaller first.
    pub walls: std::collections::HashMap<(u32, u32), Wall>,
    id_of_key: std::collections::HashMap<u32, u32>,
    next_key: u32,
    /// Ids handed out: confirmed tracks have ids `0..next_id`.
    pub next_id: u32,
    /// Frames fused.
    pub frames: u64,
    /// Typical wall length, pixels (0 before the first frame).
    pub wall_px: f64,
    /// The last registered frame's shift against the tracks.
    shift_px: [f64; 2],
    /// The shifts of the frames in a row shifted by more than [`NUDGE_PX`], summed, and how
    /// many.
    nudge: ([f64; 2], u32),
    observations: usize,
    confirm_frames: u32,
    remove_frames: u32,
    /// Ids of the nodes and walls removed since the last [`Self::take_removed`].
    removed_nodes: Vec<u32>,
    removed_walls: Vec<(u32, u32)>,
    /// Per track: whether a neighbour was seen in this frame, and whether one was not.
    neighbours: Vec<u8>,
    grid: Grid,
    assigned: Vec<u32>,
    nearest: Vec<f64>,
    claim: Vec<(u32, f64)>,
    dx: Vec<f64>,
    dy: Vec<f64>,
    robust: Vec<f64>,
}

impl Fusion {
    pub fn new(observations: usize, confirm_frames: u32, remove_frames: u32) -> Fusion {
        Fusion {
            tracks: Vec::new(),
            walls: Default::default(),
            id_of_key: Default::default(),
            next_key: 0,
            next_id: 0,
            frames: 0,
            wall_px: 0.0,
            shift_px: [0.0, 0.0],
            nudge: ([0.0, 0.0], 0),
            observations: observations.max(1),
            confirm_frames: confirm_frames.max(1),
            remove_frames: remove_frames.max(1),
            removed_nodes: Vec::new(),
            removed_walls: Vec::new(),
            neighbours: Vec::new(),
            grid: Grid::default(),
            assigned: Vec::new(),
            nearest: Vec::new(),
            claim: Vec::new(),
            dx: Vec::new(),
            dy: Vec::new(),
            robust: Vec::new(),
        }
    }

    fn radii(&self, frame: &FrameNodes) -> (f64, f64) {
        let wall = if self.wall_px > 0.0 {
            self.wall_px
        } else {
            frame.wall_px
        };
        (COARSE_RADIUS * wall, FINE_RADIUS * wall)
    }

    /// Matches `frame` to the tracks (kept for [`Self::fuse`] of the same frame).
    pub fn register(&mut self, frame: &FrameNodes) -> Registration {
        let n = frame.pos.len();
        self.assigned.clear();
        self.assigned.resize(n, NONE);
        self.nearest.clear();
        self.nearest.resize(n, f64::INFINITY);
        let mut reg = Registration {
            nodes: n,
            ..Registration::default()
        };
        let (coarse, fine) = self.radii(frame);
        self.shift_px = [0.0, 0.0];
        if self.tracks.is_empty() || n == 0 || coarse <= 0.0 {
            return reg;
        }
        self.grid.build(self.tracks.iter().map(|t| t.fused), coarse);
        self.dx.clear();
        self.dy.clear();
        // How the frame lies against the map is a matter of its confirmed nodes: tentative
        // tracks (noise, the edges of what passes over the block) linger for a while.
        let of_map = |t: &Track| t.id.is_some() || self.next_id == 0;
        for p in &frame.pos {
            let nearest = self.grid.nearest(*p, coarse, &self.tracks);
            if let Some((t, _)) = nearest.filter(|&(t, _)| of_map(&self.tracks[t as usize])) {
                let q = self.tracks[t as usize].fused;
                self.dx.push(p[0] - q[0]);
                self.dy.push(p[1] - q[1]);
            }
        }
        if self.dx.len() >= 3 {
            reg.shift_px = [median(&mut self.dx), median(&mut self.dy)];
            self.shift_px = reg.shift_px;
        }
        self.claim.clear();
        self.claim.resize(self.tracks.len(), (NONE, f64::INFINITY));
        for (i, p) in frame.pos.iter().enumerate() {
            let q = [p[0] - reg.shift_px[0], p[1] - reg.shift_px[1]];
            if let Some((t, d)) = self.grid.nearest(q, coarse, &self.tracks) {
                self.nearest[i] = d;
                let c = &mut self.claim[t as usize];
                if d <= fine && d < c.1 {
                    *c = (i as u32, d);
                }
            }
        }
        for (t, c) in self.claim.iter().enumerate() {
            if c.0 != NONE {
                self.assigned[c.0 as usize] = t as u32;
                reg.matched += usize::from(of_map(&self.tracks[t]));
            }
        }
        reg
    }

    /// Fuses the frame last given to [`Self::register`].
    pub fn fuse(&mut self, frame: &FrameNodes) {
        self.frames += 1;
        let now = self.frames;
        self.wall_px = if self.wall_px > 0.0 {
            0.9 * self.wall_px + 0.1 * frame.wall_px
        } else {
            frame.wall_px
        };
        let (_, fine) = self.radii(frame);
        for i in 0..frame.pos.len() {
            if self.assigned[i] == NONE && self.nearest[i] > fine {
                self.assigned[i] = self.tracks.len() as u32;
                self.tracks.push(Track {
                    key: self.next_key,
                    id: None,
                    ring: Vec::with_capacity(self.observations),
                    next: 0,
                    fused: frame.pos[i],
                    settled: false,
                    standard_error_px: f64::INFINITY,
                    seen: 0,
                    streak: 0,
                    last_frame: 0,
                    first_frame: now,
                    contradicted: 0,
                    degrees: [0; 3],
                });
                self.next_key += 1;
            }
            let t = self.assigned[i];
            if t == NONE {
                continue;
            }
            let track = &mut self.tracks[t as usize];
            let seen = Observation {
                pos: frame.pos[i],
                degree: frame.degree[i].min(3),
                frame: now,
            };
            // A view that replaces an older one adds nothing new; until then each did.
            track.settled = track.ring.len() == self.observations;
            if track.ring.len() < self.observations {
                track.ring.push(seen);
            } else {
                track.ring[track.next] = seen;
            }
            track.next = (track.next + 1) % self.observations;
            track.streak = if track.last_frame + 1 == now {
                track.streak + 1
            } else {
                1
            };
            track.seen += 1;
            track.last_frame = now;
            track.degrees[Track::degree_class(frame.degree[i])] += 1;
            track.fuse_views(&mut self.robust);
        }
        self.follow_nudge(now);
        for &(a, b) in &frame.walls {
            let (ta, tb) = (self.assigned[a as usize], self.assigned[b as usize]);
            if ta == NONE || tb == NONE || ta == tb {
                continue;
            }
            let (ka, kb) = (self.tracks[ta as usize].key, self.tracks[tb as usize].key);
            let wall = self.walls.entry((ka.min(kb), ka.max(kb))).or_insert(Wall {
                ids: None,
                seen: 0,
                streak: 0,
                last_frame: 0,
                contradicted: 0,
            });
            if wall.last_frame == now {
                continue;
            }
            wall.streak = if wall.last_frame + 1 == now {
                wall.streak + 1
            } else {
                1
            };
            wall.seen += 1;
            wall.last_frame = now;
        }
        self.remove_contradicted(now);
        // A tentative wall must be seen in every frame until it is confirmed.
        self.tracks
            .retain(|t| t.id.is_some() || now - t.last_frame < FORGET_FRAMES);
        self.walls
            .retain(|_, w| w.ids.is_some() || w.last_frame == now);
        for track in &mut self.tracks {
            let frames = (now - track.first_frame + 1) as f64;
            if track.id.is_none()
                && track.last_frame == now
                && track.streak >= self.confirm_frames
                && f64::from(track.seen) >= CONFIRM_SHARE * frames
            {
                track.id = Some(self.next_id);
                self.id_of_key.insert(track.key, self.next_id);
                self.next_id += 1;
            }
        }
        for ((ka, kb), wall) in self.walls.iter_mut() {
            if wall.ids.is_none() && wall.streak >= self.confirm_frames {
                if let (Some(&a), Some(&b)) = (self.id_of_key.get(ka), self.id_of_key.get(kb)) {
                    wall.ids = Some((a.min(b), a.max(b)));
                }
            }
        }
    }
}

impl Fusion {
    /// Moves every track's views from before a nudge of the block by the nudge, once
    /// `confirm_frames` frames in a row were shifted by more than [`NUDGE_PX`].
    fn follow_nudge(&mut self, now: u64) {
        let [dx, dy] = self.shift_px;
        if dx.hypot(dy) <= NUDGE_PX {
            self.nudge = ([0.0, 0.0], 0);
            return;
        }
        let ([sx, sy], frames) = self.nudge;
        self.nudge = ([sx + dx, sy + dy], frames + 1);
        if self.nudge.1 < self.confirm_frames {
            return;
        }
        let ([sx, sy], frames) = std::mem::take(&mut self.nudge);
        let by = [sx / f64::from(frames), sy / f64::from(frames)];
        let since = now + 1 - u64::from(frames);
        for track in &mut self.tracks {
            for view in track.ring.iter_mut().filter(|v| v.frame < since) {
                view.pos = [view.pos[0] + by[0], view.pos[1] + by[1]];
            }
            track.fuse_views(&mut self.robust);
        }
    }

    /// Counts, for every confirmed node and wall the frame `now` did not see, whether it
    /// saw what is around it, and removes those contradicted in `remove_frames` frames in a
    /// row. A node is contradicted when the frame saw every node it shares a wall with but
    /// not the node; a wall, when the frame saw both its nodes but not the wall. Something
    /// over the block hides a node's neighbours with it, so a hidden node is never
    /// contradicted and stays, only older; what the frames keep contradicting was not there
    /// (a chip on the table, a wall end at the frame border taken for a node) and goes.
    fn remove_contradicted(&mut self, now: u64) {
        const SEEN: u8 = 1;
        const UNSEEN: u8 = 2;
        self.neighbours.clear();
        self.neighbours.resize(self.tracks.len(), 0);
        // Tracks are kept in the order they were made, so their keys ascend.
        let index = |tracks: &[Track], key: u32| {
            tracks
                .binary_search_by_key(&key, |t| t.key)
                .expect("a wall's tracks exist")
        };
        for (&(ka, kb), wall) in self.walls.iter_mut() {
            let (ia, ib) = (index(&self.tracks, ka), index(&self.tracks, kb));
            let (seen_a, seen_b) = (
                self.tracks[ia].last_frame == now,
                self.tracks[ib].last_frame == now,
            );
            self.neighbours[ia] |= if seen_b { SEEN } else { UNSEEN };
            self.neighbours[ib] |= if seen_a { SEEN } else { UNSEEN };
            wall.contradicted = if seen_a && seen_b && wall.last_frame != now {
                wall.contradicted + 1
            } else {
                0
            };
        }
        let mut gone = false;
        for (track, &around) in self.tracks.iter_mut().zip(&self.neighbours) {
            track.contradicted = if track.last_frame != now && around == SEEN {
                track.contradicted + 1
            } else {
                0
            };
            gone |= track.id.is_some() && track.contradicted >= self.remove_frames;
        }
        let remove_frames = self.remove_frames;
        if gone {
            for track in &self.tracks {
                if let Some(id) = track.id.filter(|_| track.contradicted >= remove_frames) {
                    self.removed_nodes.push(id);
                    self.id_of_key.remove(&track.key);
                }
            }
            self.tracks.retain(|t| t.contradicted < remove_frames);
        }
        let tracks = &self.tracks;
        let kept = |key: u32| tracks.binary_search_by_key(&key, |t| t.key).is_ok();
        let removed_walls = &mut self.removed_walls;
        self.walls.retain(|&(ka, kb), wall| {
            let keep = wall.contradicted < remove_frames && kept(ka) && kept(kb);
            if let (false, Some(ids)) = (keep, wall.ids) {
                removed_walls.push(ids);
            }
            keep
        });
    }

    /// The ids of the nodes and walls removed since the last call, each list ascending.
    pub fn take_removed(&mut self) -> (Vec<u32>, Vec<(u32, u32)>) {
        let mut nodes = std::mem::take(&mut self.removed_nodes);
        let mut walls = std::mem::take(&mut self.removed_walls);
        nodes.sort_unstable();
        walls.sort_unstable();
        (nodes, walls)
    }
}

/// The median of `values` (reordered).
fn median(values: &mut [f64]) -> f64 {
    let mid = values.len() / 2;
    *values.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// One frame's view of a track's node.
#[derive(Debug, Clone, Copy)]
struct Observation {
    pos: [f64; 2],
    /// The frame that saw it.
    frame: u64,
    /// Walls the frame saw meeting there, capped at 3.
    degree: u8,
}

/// Observations of the most complete view that the ring holds at least this often count
/// alone.
const COMPLETE_VIEWS: usize = 3;

/// A track's position from its ring, and how well it is known.
struct Fused {
    pos: [f64; 2],
    /// Infinite with fewer than three views.
    standard_error_px: f64,
}

/// The fused position of a track: the mean of its most complete views within three median
/// distances of their median point, with its standard error from the scatter of them all.
///
/// A node seen with fewer walls than it has (the frame border or something over the block
/// cuts them) is placed where the walls it kept end, pixels off the junction, and always the
/// same pixels for a block lying still, so averaging does not remove it: once the ring holds
/// [`COMPLETE_VIEWS`] views of the highest degree, the views of lower degree are left out.
/// Among those, the median limit keeps a false match from pulling the node.
fn robust_mean(ring: &[Observation], scratch: &mut Vec<f64>) -> Fused {
    let best = (1..=3u8)
        .rev()
        .find(|&d| ring.iter().filter(|o| o.degree >= d).count() >= COMPLETE_VIEWS)
        .unwrap_or(0);
    let views = || ring.iter().filter(move |o| o.degree >= best).map(|o| o.pos);
    let count = views().count();
    if count < 3 {
        let s = views().fold([0.0, 0.0], |s, p| [s[0] + p[0], s[1] + p[1]]);
        return Fused {
            pos: [s[0] / count as f64, s[1] / count as f64],
            standard_error_px: f64::INFINITY,
        };
    }
    scratch.clear();
    scratch.extend(views().map(|p| p[0]));
    let mx = median(scratch);
    scratch.clear();
    scratch.extend(views().map(|p| p[1]));
    let my = median(scratch);
    scratch.clear();
    scratch.extend(views().map(|p| (p[0] - mx).hypot(p[1] - my)));
    // The floor keeps identical observations (a noiseless source) from excluding each other.
    let limit_px = (3.0 * median(scratch)).max(0.05);
    let (mut s, mut n) = ([0.0, 0.0], 0.0);
    for p in views() {
        if (p[0] - mx).hypot(p[1] - my) <= limit_px {
            s = [s[0] + p[0], s[1] + p[1]];
            n += 1.0;
        }
    }
    let pos = [s[0] / n, s[1] / n];
    // From all the views, those the limit left out too: a node the detector puts at two
    // places by turns wanders between them as the ring turns over, and that is noise.
    let scatter2: f64 = views()
        .map(|p| (p[0] - pos[0]).powi(2) + (p[1] - pos[1]).powi(2))
        .sum();
    let views = count as f64;
    Fused {
        pos,
        standard_error_px: (scatter2 / (views * (views - 1.0))).sqrt(),
    }
}

/// Track positions bucketed in square cells, for nearest-track queries within a cell size.
#[derive(Default)]
struct Grid {
    origin: [f64; 2],
    cell: f64,
    cols: usize,
    rows: usize,
    head: Vec<u32>,
    next: Vec<u32>,
}

impl Grid {
    fn build(&mut self, points: impl Iterator<Item = [f64; 2]> + Clone, cell: f64) {
        let (mut lo, mut hi) = ([f64::MAX; 2], [f64::MIN; 2]);
        for p in points.clone() {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        self.origin = lo;
        self.cell = cell;
        self.cols = ((hi[0] - lo[0]) / cell) as usize + 1;
        self.rows = ((hi[1] - lo[1]) / cell) as usize + 1;
        self.head.clear();
        self.head.resize(self.cols * self.rows, NONE);
        self.next.clear();
        for (i, p) in points.enumerate() {
            let c = self.cell_of(p).expect("inside its own bounds");
            self.next.push(self.head[c]);
            self.head[c] = i as u32;
        }
    }

    fn cell_of(&self, p: [f64; 2]) -> Option<usize> {
        let (cx, cy) = (
            ((p[0] - self.origin[0]) / self.cell).floor(),
            ((p[1] - self.origin[1]) / self.cell).floor(),
        );
        (cx >= 0.0 && cy >= 0.0 && (cx as usize) < self.cols && (cy as usize) < self.rows)
            .then(|| cy as usize * self.cols + cx as usize)
    }

    /// The nearest track within `radius` (at most the cell size) of `q`, and its distance.
    fn nearest(&self, q: [f64; 2], radius: f64, tracks: &[Track]) -> Option<(u32, f64)> {
        let cx = ((q[0] - self.origin[0]) / self.cell).floor() as i64;
        let cy = ((q[1] - self.origin[1]) / self.cell).floor() as i64;
        let mut best: Option<(u32, f64)> = None;
        for y in cy - 1..=cy + 1 {
            for x in cx - 1..=cx + 1 {
                if x < 0 || y < 0 || x as usize >= self.cols || y as usize >= self.rows {
                    continue;
                }
                let mut i = self.head[y as usize * self.cols + x as usize];
                while i != NONE {
                    let p = tracks[i as usize].fused;
                    let d = (p[0] - q[0]).hypot(p[1] - q[1]);
                    if d <= radius && best.is_none_or(|b| d < b.1) {
                        best = Some((i, d));
                    }
                    i = self.next[i as usize];
                }
            }
        }
        best
    }
}
