//! Accuracy of a [`Detection`] against ground truth ([`Truth`]): node matching, graph edges,
//! wall coverage and false-line rate, defined exactly as in the "vision core" issue so that
//! figures from different recipes and programs (honeycombd, the OpenCV reference) compare.
//!
//! * **Nodes**: detected and truth nodes are matched one-to-one, greedily by increasing
//!   distance, within r = max(2, 0.15 × `cell_size_px`). Precision, recall and F1 count the
//!   matches; RMS and p95 (nearest rank) are over the matched distances. The mean radial
//!   offset is the mean, over the matched pairs, of the detected node's offset from its truth
//!   node along the direction away from the frame centre: a systematic pull toward the centre
//!   (negative) or away from it, which scatter alone averages out.
//! * **Edges** (only when the recipe emits edges): a detected edge is correct when both its
//!   nodes are matched to truth nodes joined by a truth edge; each truth edge is credited
//!   once, so a duplicated detected edge is a false one.
//! * **Wall coverage**: each truth wall is sampled once per pixel along its middle 70 %; a
//!   sample is covered when a detected line piece (a segment, or an edge drawn between its
//!   two nodes) passes within t = max(2, 0.6 × `wall_px`) with a direction within 10°; a wall
//!   is found when at least 80 % of its samples are covered.
//! * **False-line rate**: the share of detected line length (sampled once per pixel) farther
//!   than t + 2 px from every truth wall.
//! * **Border**: truth lists only nodes at least 2 px inside the frame and walls with both
//!   nodes listed. An unmatched detected node within r of that margin (or outside it) counts
//!   neither way, and so does a wrong detected edge touching such a node; line length closer
//!   to the frame border than 1.1 × the longest truth wall + 2 px is left out of the
//!   false-line rate.
//!
//! * **Millimetres** (only when the truth carries them, as the 3D synthetic scenes' truth
//!   does in `params.nodes_mm`, and the detected nodes carry `x_mm`, `y_mm`): the RMS and the
//!   worst of the matched pairs' distances in machine millimetres, so the calibration is
//!   scored with the detector, end to end, where the knife meets the nodes.
//!
//! Counts, not ratios, are kept per image so that [`total`] pools them over a set of images
//! (micro average) and the pooled matched distances give the set's RMS and p95.

use crate::recipe::detection::Detection;
use crate::tools::truth::Truth;
use serde::Serialize;
use std::collections::{HashMap, HashSet};

/// Truth lists only nodes with `MARGIN_PX <= x <= W - 1 - MARGIN_PX` (same for y).
pub const MARGIN_PX: f64 = 2.0;
/// Share of a truth wall's length, centred, that is sampled for coverage.
pub const WALL_SAMPLED_SHARE: f64 = 0.7;
/// Share of a wall's samples that must be covered for the wall to be found.
pub const WALL_FOUND_SHARE: f64 = 0.8;
/// Largest angle between a detected line piece and a truth wall that still covers it.
pub const MAX_ANGLE_DEG: f64 = 10.0;

/// Node match radius r for a truth: max(2 px, 0.15 × cell size).
pub fn node_radius(truth: &Truth) -> f64 {
    (0.15 * truth.cell_size_px).max(2.0)
}

/// Wall distance tolerance t for a truth: max(2 px, 0.6 × wall thickness).
pub fn wall_tolerance(truth: &Truth) -> f64 {
    (0.6 * truth.wall_px).max(2.0)
}

/// The counts behind every metric for one image, or pooled over several ([`total`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ImageScore {
    /// Truth nodes (all count: truth lists only nodes inside the margin).
    pub nodes_truth: usize,
    /// Detected nodes, including those ignored at the border.
    pub nodes_detected: usize,
    /// One-to-one matched pairs.
    pub nodes_matched: usize,
    /// Unmatched detected nodes away from the border: false positives.
    pub nodes_false: usize,
    /// Unmatched detected nodes within r of the margin: counted neither way.
    pub nodes_border_ignored: usize,
    /// Distances of the matched pairs, pixels, in no particular order (left out of reports:
    /// RMS and p95 say it).
    #[serde(skip)]
    pub matched_distances_px: Vec<f64>,
    /// Of each matched pair, the detected node's offset from the truth node along the
    /// direction away from the frame centre (the principal point of an uncalibrated camera),
    /// pixels; pairs within a pixel of the centre have no direction and are left out.
    #[serde(skip)]
    pub matched_radial_px: Vec<f64>,
    /// Distances of the matched pairs in millimetres, where the truth and the detected node
    /// both have them (left out of reports: the RMS and the worst say it).
    #[serde(skip)]
    pub matched_distances_mm: Vec<f64>,
    /// Whether the recipe emitted any edge (edge metrics are reported only then).
    #[serde(skip)]
    pub emits_edges: bool,
    pub edges_truth: usize,
    pub edges_detected: usize,
    /// Detected edges credited to a distinct truth edge.
    pub edges_correct: usize,
    /// Wrong detected edges touching a border-ignored node: counted neither way.
    pub edges_border_ignored: usize,
    /// Truth walls (= truth edges) and those found by the detected line pieces.
    pub walls_truth: usize,
    pub walls_found: usize,
    /// Detected line length away from the border, pixels, and the part of it far from truth.
    pub line_length_px: f64,
    pub false_line_length_px: f64,
}

/// The ratios of an [`ImageScore`], `None` where the denominator is empty, for tables and
/// JSON reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Metrics {
    pub node_precision: Option<f64>,
    pub node_recall: Option<f64>,
    pub node_f1: Option<f64>,
    pub node_rms_px: Option<f64>,
    pub node_p95_px: Option<f64>,
    /// Mean radial offset of the matched nodes, pixels (negative: pulled toward the centre).
    pub node_radial_px: Option<f64>,
    /// RMS and worst of the matched nodes' distances in millimetres, when the truth has them.
    pub node_rms_mm: Option<f64>,
    pub node_worst_mm: Option<f64>,
    pub edge_precision: Option<f64>,
    pub edge_recall: Option<f64>,
    pub wall_coverage: Option<f64>,
    pub false_line_rate: Option<f64>,
}

fn ratio(num: usize, den: usize) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

impl ImageScore {
    /// Matched / counted detections; `None` when nothing counted was detected.
    pub fn node_precision(&self) -> Option<f64> {
        ratio(self.nodes_matched, self.nodes_matched + self.nodes_false)
    }

    /// Matched / truth nodes; `None` without truth nodes.
    pub fn node_recall(&self) -> Option<f64> {
        ratio(self.nodes_matched, self.nodes_truth)
    }

    /// Harmonic mean of precision and recall, as 2·TP / (2·TP + FP + FN).
    pub fn node_f1(&self) -> Option<f64> {
        let missed = self.nodes_truth - self.nodes_matched;
        ratio(
            2 * self.nodes_matched,
            2 * self.nodes_matched + self.nodes_false + missed,
        )
    }

    /// Root mean square of the matched distances, pixels.
    pub fn node_rms_px(&self) -> Option<f64> {
        let d = &self.matched_distances_px;
        (!d.is_empty()).then(|| (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt())
    }

    /// Root mean square of the matched distances in millimetres.
    pub fn node_rms_mm(&self) -> Option<f64> {
        let d = &self.matched_distances_mm;
        (!d.is_empty()).then(|| (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt())
    }

    /// The largest matched distance in millimetres.
    pub fn node_worst_mm(&self) -> Option<f64> {
        let d = &self.matched_distances_mm;
        (!d.is_empty()).then(|| d.iter().copied().fold(0.0, f64::max))
    }

    /// Mean of the matched nodes' radial offsets, pixels: a systematic pull toward or away from
    /// the frame centre (perspective, inner faces) that the RMS does not tell from scatter.
    pub fn node_radial_px(&self) -> Option<f64> {
        let r = &self.matched_radial_px;
        (!r.is_empty()).then(|| r.iter().sum::<f64>() / r.len() as f64)
    }

    /// 95th percentile (nearest rank) of the matched distances, pixels.
    pub fn node_p95_px(&self) -> Option<f64> {
        let mut d = self.matched_distances_px.clone();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        let rank = (0.95 * d.len() as f64).ceil() as usize;
        Some(d[rank.max(1) - 1])
    }

    /// Correct / counted detected edges; `None` when the recipe emits no edges.
    pub fn edge_precision(&self) -> Option<f64> {
        if !self.emits_edges {
            return None;
        }
        ratio(
            self.edges_correct,
            self.edges_detected - self.edges_border_ignored,
        )
    }

    /// Truth edges found / truth edges; `None` when the recipe emits no edges.
    pub fn edge_recall(&self) -> Option<f64> {
        if !self.emits_edges {
            return None;
        }
        ratio(self.edges_correct, self.edges_truth)
    }

    /// Found walls / truth walls.
    pub fn wall_coverage(&self) -> Option<f64> {
        ratio(self.walls_found, self.walls_truth)
    }

    /// Share of the counted detected line length far from every truth wall.
    pub fn false_line_rate(&self) -> Option<f64> {
        (self.line_length_px > 0.0).then(|| self.false_line_length_px / self.line_length_px)
    }

    /// Every ratio at once.
    pub fn metrics(&self) -> Metrics {
        Metrics {
            node_precision: self.node_precision(),
            node_recall: self.node_recall(),
            node_f1: self.node_f1(),
            node_rms_px: self.node_rms_px(),
            node_p95_px: self.node_p95_px(),
            node_radial_px: self.node_radial_px(),
            node_rms_mm: self.node_rms_mm(),
            node_worst_mm: self.node_worst_mm(),
            edge_precision: self.edge_precision(),
            edge_recall: self.edge_recall(),
            wall_coverage: self.wall_coverage(),
            false_line_rate: self.false_line_rate(),
        }
    }

    /// Adds another image's counts to these.
    pub fn add(&mut self, other: &ImageScore) {
        self.nodes_truth += other.nodes_truth;
        self.nodes_detected += other.nodes_detected;
        self.nodes_matched += other.nodes_matched;
        self.nodes_false += other.nodes_false;
        self.nodes_border_ignored += other.nodes_border_ignored;
        self.matched_distances_px
            .extend_from_slice(&other.matched_distances_px);
        self.matched_radial_px
            .extend_from_slice(&other.matched_radial_px);
        self.matched_distances_mm
            .extend_from_slice(&other.matched_distances_mm);
        self.emits_edges |= other.emits_edges;
        self.edges_truth += other.edges_truth;
        self.edges_detected += other.edges_detected;
        self.edges_correct += other.edges_correct;
        self.edges_border_ignored += other.edges_border_ignored;
        self.walls_truth += other.walls_truth;
        self.walls_found += other.walls_found;
        self.line_length_px += other.line_length_px;
        self.false_line_length_px += other.false_line_length_px;
    }
}

/// Pools the counts of several images: the ratios of the result are micro averages (every
/// node, edge, wall and pixel of line weighs the same, whichever image it is in).
pub fn total<'a>(scores: impl IntoIterator<Item = &'a ImageScore>) -> ImageScore {
    let mut sum = ImageScore::default();
    for s in scores {
        sum.add(s);
    }
    sum
}

/// Scores one detection against its truth. The truth's frame size is the one that counts.
///
/// ```
/// use honeycombd::recipe::detection::{Detection, Edge, Node};
/// use honeycombd::tools::truth::{Truth, TruthEdge, TruthNode};
///
/// let node = |id, x, y| TruthNode { id, x, y, degree: 3 };
/// let truth = Truth {
///     width: 100, height: 100, preset: String::new(), seed: 0,
///     cell_size_px: 40.0, wall_px: 2.0,
///     nodes: vec![node(0, 30.0, 50.0), node(1, 70.0, 50.0)],
///     edges: vec![TruthEdge { a: 0, b: 1 }],
///     params: serde_json::Value::Null,
/// };
/// let detection = Detection {
///     width: 100, height: 100,
///     nodes: vec![
///         Node { id: 7, x: 31.0, y: 50.0, degree: 0, x_mm: None, y_mm: None },
///         Node { id: 8, x: 70.0, y: 50.0, degree: 0, x_mm: None, y_mm: None },
///     ],
///     edges: vec![Edge { a: 7, b: 8 }],
///     segments: vec![],
/// };
/// let score = honeycombd::tools::eval::score(&detection, &truth);
/// assert_eq!(score.node_recall(), Some(1.0));
/// assert_eq!(score.edge_precision(), Some(1.0));
/// assert_eq!(score.wall_coverage(), Some(1.0));
/// ```
pub fn score(detection: &Detection, truth: &Truth) -> ImageScore {
    let r = node_radius(truth);
    let t = wall_tolerance(truth);
    let (w, h) = (truth.width as f64, truth.height as f64);

    let truth_index: HashMap<u32, usize> = truth
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.id, i))
        .collect();
    let detected_index: HashMap<u32, usize> = detection
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.id, i))
        .collect();

    // Nodes: greedy one-to-one matching by increasing distance.
    let truth_points: Vec<Point> = truth.nodes.iter().map(|n| Point::new(n.x, n.y)).collect();
    let detected_points: Vec<Point> = detection
        .nodes
        .iter()
        .map(|n| Point::new(n.x, n.y))
        .collect();
    let matching = match_points(&detected_points, &truth_points, r, w, h);

    let mut score = ImageScore {
        nodes_truth: truth.nodes.len(),
        nodes_detected: detection.nodes.len(),
        ..ImageScore::default()
    };
    let near_margin = |p: Point| {
        let inner = MARGIN_PX + r;
        p.x < inner || p.y < inner || p.x > w - 1.0 - inner || p.y > h - 1.0 - inner
    };
    let truth_mm = nodes_mm(truth);
    let mut border_ignored = vec![false; detection.nodes.len()];
    for (i, m) in matching.iter().enumerate() {
        match m {
            Some((t, d)) => {
                score.nodes_matched += 1;
                score.matched_distances_px.push(*d);
                let n = &detection.nodes[i];
                let truth_node = truth_mm.get(truth.nodes[*t].id as usize);
                if let (Some(x), Some(y), Some(tm)) = (n.x_mm, n.y_mm, truth_node) {
                    score
                        .matched_distances_mm
                        .push((x - tm[0]).hypot(y - tm[1]));
                }
                let (tp, dp) = (truth_points[*t], detected_points[i]);
                let (rx, ry) = (tp.x - 0.5 * (w - 1.0), tp.y - 0.5 * (h - 1.0));
                let r = rx.hypot(ry);
                if r >= 1.0 {
                    score
                        .matched_radial_px
                        .push(((dp.x - tp.x) * rx + (dp.y - tp.y) * ry) / r);
                }
            }
            None if near_margin(detected_points[i]) => {
                score.nodes_border_ignored += 1;
                border_ignored[i] = true;
            }
            None => score.nodes_false += 1,
        }
    }

    // Edges: credited once per truth edge.
    let truth_edges: HashSet<(usize, usize)> = truth
        .edges
        .iter()
        .filter_map(|e| Some(ordered(*truth_index.get(&e.a)?, *truth_index.get(&e.b)?)))
        .collect();
    let mut credited: HashSet<(usize, usize)> = HashSet::new();
    score.emits_edges = !detection.edges.is_empty();
    score.edges_truth = truth.edges.len();
    score.edges_detected = detection.edges.len();
    for e in &detection.edges {
        let ends = (detected_index.get(&e.a), detected_index.get(&e.b));
        let (Some(&a), Some(&b)) = ends else {
            continue; // an edge to an unknown node is simply wrong
        };
        let truth_pair = match (matching[a], matching[b]) {
            (Some((ta, _)), Some((tb, _))) => Some(ordered(ta, tb)),
            _ => None,
        };
        match truth_pair {
            Some(pair) if truth_edges.contains(&pair) && credited.insert(pair) => {
                score.edges_correct += 1;
            }
            _ if border_ignored[a] || border_ignored[b] => score.edges_border_ignored += 1,
            _ => {}
        }
    }

    // Line pieces: the segments, and the edges drawn between their nodes.
    let mut pieces: Vec<Line> = detection
        .segments
        .iter()
        .map(|s| Line::new(Point::new(s.x1, s.y1), Point::new(s.x2, s.y2)))
        .collect();
    pieces.extend(detection.edges.iter().filter_map(|e| {
        let a = detection.nodes[*detected_index.get(&e.a)?];
        let b = detection.nodes[*detected_index.get(&e.b)?];
        Some(Line::new(Point::new(a.x, a.y), Point::new(b.x, b.y)))
    }));
    let walls: Vec<Line> = truth
        .edges
        .iter()
        .filter_map(|e| {
            let a = truth_points[*truth_index.get(&e.a)?];
            let b = truth_points[*truth_index.get(&e.b)?];
            Some(Line::new(a, b))
        })
        .collect();

    // Coverage.
    let piece_grid = LineGrid::new(&pieces, t, w, h);
    let min_cos = MAX_ANGLE_DEG.to_radians().cos();
    score.walls_truth = truth.edges.len();
    for wall in &walls {
        let samples = ((WALL_SAMPLED_SHARE * wall.length).round() as usize).max(1);
        let first = (1.0 - WALL_SAMPLED_SHARE) / 2.0;
        let covered = (0..samples)
            .filter(|k| {
                let along = first + WALL_SAMPLED_SHARE * (*k as f64 + 0.5) / samples as f64;
                let p = wall.at(along);
                piece_grid.candidates(p).iter().any(|&i| {
                    let piece = &pieces[i as usize];
                    piece.length > 0.0
                        && wall.length > 0.0
                        && piece.abs_cos(wall) >= min_cos
                        && piece.distance(p) <= t
                })
            })
            .count();
        if covered as f64 >= WALL_FOUND_SHARE * samples as f64 {
            score.walls_found += 1;
        }
    }

    // False-line rate.
    let far = t + 2.0;
    let longest_wall = walls.iter().map(|l| l.length).fold(0.0, f64::max);
    let border_band = 1.1 * longest_wall + 2.0;
    let wall_grid = LineGrid::new(&walls, far, w, h);
    for piece in &pieces {
        let samples = (piece.length.round() as usize).max(1);
        let step = piece.length / samples as f64;
        for k in 0..samples {
            let p = piece.at((k as f64 + 0.5) / samples as f64);
            let to_border = (p.x + 0.5)
                .min(p.y + 0.5)
                .min(w - 0.5 - p.x)
                .min(h - 0.5 - p.y);
            if to_border < border_band {
                continue;
            }
            score.line_length_px += step;
            let near_wall = wall_grid
                .candidates(p)
                .iter()
                .any(|&i| walls[i as usize].distance(p) <= far);
            if !near_wall {
                score.false_line_length_px += step;
            }
        }
    }
    score
}

/// The truth's nodes in millimetres, indexed by node id (`params.nodes_mm`, written by the 3D
/// synthetic scenes); empty when the truth has none.
pub fn nodes_mm(truth: &Truth) -> Vec<[f64; 2]> {
    truth
        .params
        .get("nodes_mm")
        .and_then(|v| serde_json::from_value(v.clone()).ok())
        .unwrap_or_default()
}

fn ordered(a: usize, b: usize) -> (usize, usize) {
    (a.min(b), a.max(b))
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    x: f64,
    y: f64,
}

impl Point {
    fn new(x: f64, y: f64) -> Point {
        Point { x, y }
    }

    fn distance(self, o: Point) -> f64 {
        (self.x - o.x).hypot(self.y - o.y)
    }
}

/// A finite straight line piece with its length cached.
#[derive(Debug, Clone, Copy)]
struct Line {
    a: Point,
    b: Point,
    length: f64,
}

impl Line {
    fn new(a: Point, b: Point) -> Line {
        Line {
            a,
            b,
            length: a.distance(b),
        }
    }

    /// The point at `s` of the way from `a` to `b`.
    fn at(&self, s: f64) -> Point {
        Point::new(
            self.a.x + s * (self.b.x - self.a.x),
            self.a.y + s * (self.b.y - self.a.y),
        )
    }

    /// Distance from `p` to the nearest point of the piece.
    fn distance(&self, p: Point) -> f64 {
        if self.length == 0.0 {
            return self.a.distance(p);
        }
        let (dx, dy) = (self.b.x - self.a.x, self.b.y - self.a.y);
        let s = (((p.x - self.a.x) * dx + (p.y - self.a.y) * dy) / (self.length * self.length))
            .clamp(0.0, 1.0);
        self.at(s).distance(p)
    }

    /// |cos| of the angle between the two pieces' directions (lines are undirected).
    fn abs_cos(&self, o: &Line) -> f64 {
        let dot = (self.b.x - self.a.x) * (o.b.x - o.a.x) + (self.b.y - self.a.y) * (o.b.y - o.a.y);
        dot.abs() / (self.length * o.length)
    }
}

/// Square cells over the frame, each listing the line pieces that pass within `reach` of
/// some point of the cell, so a query needs only the pieces of the query point's cell.
struct LineGrid {
    cell: f64,
    cols: usize,
    rows: usize,
    lists: Vec<Vec<u32>>,
}

const GRID_CELL_PX: f64 = 16.0;

impl LineGrid {
    fn new(lines: &[Line], reach: f64, width: f64, height: f64) -> LineGrid {
        let cell = GRID_CELL_PX;
        let cols = ((width / cell).ceil() as usize).max(1);
        let rows = ((height / cell).ceil() as usize).max(1);
        let mut lists = vec![Vec::new(); cols * rows];
        // A cell is within reach when its centre is within reach + half its diagonal.
        let slack = reach + cell * std::f64::consts::FRAC_1_SQRT_2;
        let col_of = |x: f64| (((x + 0.5) / cell).floor().max(0.0) as usize).min(cols - 1);
        let row_of = |y: f64| (((y + 0.5) / cell).floor().max(0.0) as usize).min(rows - 1);
        for (i, line) in lines.iter().enumerate() {
            let finite = [line.a.x, line.a.y, line.b.x, line.b.y];
            if !finite.iter().all(|v| v.is_finite()) {
                continue;
            }
            let (c0, c1) = (
                col_of(line.a.x.min(line.b.x) - reach),
                col_of(line.a.x.max(line.b.x) + reach),
            );
            let (r0, r1) = (
                row_of(line.a.y.min(line.b.y) - reach),
                row_of(line.a.y.max(line.b.y) + reach),
            );
            for row in r0..=r1 {
                for col in c0..=c1 {
                    let centre = Point::new(
                        (col as f64 + 0.5) * cell - 0.5,
                        (row as f64 + 0.5) * cell - 0.5,
                    );
                    // Cells on the grid's rim also stand for everything beyond it.
                    let rim = col == 0 || row == 0 || col == cols - 1 || row == rows - 1;
                    if rim || line.distance(centre) <= slack {
                        lists[row * cols + col].push(i as u32);
                    }
                }
            }
        }
        LineGrid {
            cell,
            cols,
            rows,
            lists,
        }
    }

    /// The pieces that may pass within reach of `p`.
    fn candidates(&self, p: Point) -> &[u32] {
        if !(p.x.is_finite() && p.y.is_finite()) {
            return &[];
        }
        let col = (((p.x + 0.5) / self.cell).floor().max(0.0) as usize).min(self.cols - 1);
        let row = (((p.y + 0.5) / self.cell).floor().max(0.0) as usize).min(self.rows - 1);
        &self.lists[row * self.cols + col]
    }
}

/// Greedy one-to-one matching by increasing distance within `radius`: for each detected
/// point, the index of its truth point and the distance.
fn match_points(
    detected: &[Point],
    truth: &[Point],
    radius: f64,
    width: f64,
    height: f64,
) -> Vec<Option<(usize, f64)>> {
    let cell = radius.max(1.0);
    let cols = ((width / cell).ceil() as usize).max(1);
    let rows = ((height / cell).ceil() as usize).max(1);
    let cell_of = |p: Point| {
        let col = (((p.x + 0.5) / cell).floor().max(0.0) as usize).min(cols - 1);
        let row = (((p.y + 0.5) / cell).floor().max(0.0) as usize).min(rows - 1);
        (col, row)
    };
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); cols * rows];
    for (j, p) in truth.iter().enumerate() {
        if p.x.is_finite() && p.y.is_finite() {
            let (col, row) = cell_of(*p);
            buckets[row * cols + col].push(j);
        }
    }
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, p) in detected.iter().enumerate() {
        if !(p.x.is_finite() && p.y.is_finite()) {
            continue;
        }
        let (col, row) = cell_of(*p);
        // Clamping puts far-outside points on the rim, so the 3×3 block still holds every
        // truth point within one cell size.
        for r in row.saturating_sub(1)..=(row + 1).min(rows - 1) {
            for c in col.saturating_sub(1)..=(col + 1).min(cols - 1) {
                for &j in &buckets[r * cols + c] {
                    let d = p.distance(truth[j]);
                    if d <= radius {
                        pairs.push((d, i, j));
                    }
                }
            }
        }
    }
    pairs.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut result = vec![None; detected.len()];
    let mut truth_taken = vec![false; truth.len()];
    for (d, i, j) in pairs {
        if result[i].is_none() && !truth_taken[j] {
            result[i] = Some((j, d));
            truth_taken[j] = true;
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::detection::{Edge, Node, Segment};
    use crate::tools::truth::{TruthEdge, TruthNode};

    /// A brick-wall lattice, topologically a honeycomb: nodes on a square grid, edges to the
    /// right and, in a checkerboard pattern, downward, so every node has degree ≤ 3 and walls
    /// run in two directions. Coordinates are round, so expected scores are exact.
    fn lattice(width: u32, height: u32, step: f64, origin: f64) -> Truth {
        let mut nodes = Vec::new();
        let mut edges = Vec::new();
        let cols = ((width as f64 - 2.0 * origin) / step) as usize + 1;
        let rows = ((height as f64 - 2.0 * origin) / step) as usize + 1;
        for row in 0..rows {
            for col in 0..cols {
                let id = (row * cols + col) as u32;
                nodes.push(TruthNode {
                    id,
                    x: origin + col as f64 * step,
                    y: origin + row as f64 * step,
                    degree: 3,
                });
                if col + 1 < cols {
                    edges.push(TruthEdge { a: id, b: id + 1 });
                }
                if row + 1 < rows && (row + col) % 2 == 0 {
                    edges.push(TruthEdge {
                        a: id,
                        b: id + cols as u32,
                    });
                }
            }
        }
        Truth {
            width,
            height,
            preset: "test".into(),
            seed: 0,
            cell_size_px: step * 2.0,
            wall_px: 2.0,
            nodes,
            edges,
            params: serde_json::Value::Null,
        }
    }

    fn perfect(truth: &Truth) -> Detection {
        Detection {
            width: truth.width,
            height: truth.height,
            nodes: truth
                .nodes
                .iter()
                .map(|n| Node {
                    id: n.id + 1000,
                    x: n.x,
                    y: n.y,
                    degree: n.degree,
                    x_mm: None,
                    y_mm: None,
                })
                .collect(),
            edges: truth
                .edges
                .iter()
                .map(|e| Edge {
                    a: e.a + 1000,
                    b: e.b + 1000,
                })
                .collect(),
            segments: Vec::new(),
        }
    }

    fn segments_of(truth: &Truth) -> Vec<Segment> {
        let node = |id: u32| truth.nodes.iter().find(|n| n.id == id).unwrap();
        truth
            .edges
            .iter()
            .map(|e| {
                let (a, b) = (node(e.a), node(e.b));
                Segment {
                    x1: a.x,
                    y1: a.y,
                    x2: b.x,
                    y2: b.y,
                }
            })
            .collect()
    }

    fn close(a: Option<f64>, b: f64) -> bool {
        a.is_some_and(|a| (a - b).abs() < 1e-9)
    }

    #[test]
    fn perfect_detection_scores_one() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let s = score(&perfect(&truth), &truth);
        assert!(close(s.node_precision(), 1.0));
        assert!(close(s.node_recall(), 1.0));
        assert!(close(s.node_f1(), 1.0));
        assert!(close(s.node_rms_px(), 0.0));
        assert!(close(s.node_p95_px(), 0.0));
        assert!(close(s.edge_precision(), 1.0));
        assert!(close(s.edge_recall(), 1.0));
        assert!(close(s.wall_coverage(), 1.0));
        assert!(close(s.false_line_rate(), 0.0), "{:?}", s.false_line_rate());
        assert!(s.line_length_px > 0.0);
    }

    #[test]
    fn shifted_nodes_give_their_distance_until_beyond_the_radius() {
        let truth = lattice(400, 300, 20.0, 30.0);
        // r = max(2, 0.15 × 40) = 6.
        let shifted = |dx: f64| {
            let mut d = perfect(&truth);
            d.edges.clear();
            for n in &mut d.nodes {
                n.x += dx;
            }
            score(&d, &truth)
        };
        let s = shifted(3.0);
        assert!(close(s.node_recall(), 1.0));
        assert!(close(s.node_rms_px(), 3.0));
        assert!(close(s.node_p95_px(), 3.0));
        assert_eq!(s.edge_recall(), None, "no edges emitted, no edge metrics");
        let s = shifted(6.5);
        assert_eq!(s.nodes_matched, 0);
        assert!(close(s.node_recall(), 0.0));
        assert!(close(s.node_precision(), 0.0));
        assert_eq!(s.node_rms_px(), None);
    }

    #[test]
    fn p95_is_the_nearest_rank() {
        let s = ImageScore {
            matched_distances_px: (1..=20).rev().map(f64::from).collect(),
            ..ImageScore::default()
        };
        // ceil(0.95 × 20) = 19th smallest.
        assert_eq!(s.node_p95_px(), Some(19.0));
    }

    #[test]
    fn missing_extra_and_duplicated_nodes_are_counted() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let n = truth.nodes.len();
        let mut d = perfect(&truth);
        d.edges.clear();
        // Drop 10 nodes, duplicate 5 (1 px off), add 3 halfway between truth nodes.
        d.nodes.drain(0..10);
        let dups: Vec<Node> = d.nodes[..5]
            .iter()
            .map(|m| Node {
                id: m.id + 5000,
                x: m.x + 1.0,
                ..*m
            })
            .collect();
        d.nodes.extend(dups);
        for k in 0..3 {
            d.nodes.push(Node {
                id: 9000 + k,
                x: 120.0,
                y: 120.0 + 20.0 * k as f64,
                degree: 0,
                x_mm: None,
                y_mm: None,
            });
        }
        let s = score(&d, &truth);
        assert_eq!(s.nodes_matched, n - 10);
        assert_eq!(s.nodes_false, 8);
        assert_eq!(s.nodes_border_ignored, 0);
        assert!(close(s.node_recall(), (n - 10) as f64 / n as f64));
        assert!(close(s.node_precision(), (n - 10) as f64 / (n - 2) as f64));
        // The duplicates lose to the exact nodes: all matched distances are zero.
        assert!(close(s.node_rms_px(), 0.0));
    }

    #[test]
    fn greedy_matching_prefers_the_nearest_pair() {
        let truth_points = [Point::new(10.0, 10.0), Point::new(14.0, 10.0)];
        let detected = [Point::new(12.5, 10.0), Point::new(14.2, 10.0)];
        let m = match_points(&detected, &truth_points, 3.0, 50.0, 50.0);
        // 14.2 ↔ 14 (0.2) first, then 12.5 ↔ 10 (2.5).
        assert_eq!(m[1].map(|x| x.0), Some(1));
        assert_eq!(m[0].map(|x| x.0), Some(0));
    }

    #[test]
    fn unmatched_detections_near_the_border_count_neither_way() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let mut d = perfect(&truth);
        d.edges.clear();
        let r = node_radius(&truth);
        // Outside the margin, and inside it but within r: ignored. Just beyond r: false.
        for (k, (x, y)) in [
            (1.0, 150.0),
            (2.0 + r - 0.1, 150.0),
            (200.0, 297.0 - r + 0.1),
        ]
        .into_iter()
        .enumerate()
        {
            d.nodes.push(Node {
                id: 7000 + k as u32,
                x,
                y,
                degree: 0,
                x_mm: None,
                y_mm: None,
            });
        }
        d.nodes.push(Node {
            id: 7100,
            x: 2.0 + r + 0.5,
            y: 150.0,
            degree: 0,
            x_mm: None,
            y_mm: None,
        });
        let s = score(&d, &truth);
        assert_eq!(s.nodes_border_ignored, 3);
        assert_eq!(s.nodes_false, 1);
        // An edge to a border-ignored node is neither right nor wrong.
        d.edges.push(Edge { a: 7000, b: 1000 });
        d.edges.push(Edge { a: 7100, b: 1000 });
        let s = score(&d, &truth);
        assert_eq!(s.edges_border_ignored, 1);
        assert!(close(s.edge_precision(), 0.0));
    }

    #[test]
    fn duplicated_and_wrong_edges_are_false() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let mut d = perfect(&truth);
        let total = d.edges.len();
        let first = d.edges[0];
        d.edges.push(first);
        d.edges.push(Edge {
            a: first.b,
            b: first.a,
        });
        // Two matched nodes that are not neighbours in the truth.
        d.edges.push(Edge { a: 1000, b: 1002 });
        d.edges.push(Edge { a: 1000, b: 424242 });
        let s = score(&d, &truth);
        assert_eq!(s.edges_correct, total);
        assert!(close(s.edge_precision(), total as f64 / (total + 4) as f64));
        assert!(close(s.edge_recall(), 1.0));
    }

    #[test]
    fn segments_along_walls_cover_them() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let d = Detection {
            width: truth.width,
            height: truth.height,
            segments: segments_of(&truth),
            ..Detection::default()
        };
        let s = score(&d, &truth);
        assert!(close(s.wall_coverage(), 1.0));
        assert!(close(s.false_line_rate(), 0.0));
        assert_eq!(s.edge_precision(), None);
        assert!(close(s.node_recall(), 0.0));
    }

    #[test]
    fn coverage_tolerates_offset_up_to_t_only() {
        let truth = lattice(400, 300, 20.0, 30.0);
        // t = max(2, 0.6 × 2) = 2; offset every segment perpendicular to itself.
        let offset = |by: f64| {
            let segments = segments_of(&truth)
                .into_iter()
                .map(|s| {
                    let horizontal = s.y1 == s.y2;
                    let (dx, dy) = if horizontal { (0.0, by) } else { (by, 0.0) };
                    Segment {
                        x1: s.x1 + dx,
                        y1: s.y1 + dy,
                        x2: s.x2 + dx,
                        y2: s.y2 + dy,
                    }
                })
                .collect();
            let d = Detection {
                width: truth.width,
                height: truth.height,
                segments,
                ..Detection::default()
            };
            score(&d, &truth)
        };
        assert!(close(offset(1.9).wall_coverage(), 1.0));
        assert!(close(offset(2.1).wall_coverage(), 0.0));
        // Still near the walls for the false-line rate (t + 2 = 4).
        assert!(close(offset(2.1).false_line_rate(), 0.0));
        let s = offset(4.5);
        // Offset lines run parallel between walls 20 px apart, far from all of them except
        // where they cross perpendicular walls; most of their length is false.
        assert!(
            s.false_line_rate().unwrap() > 0.5,
            "{:?}",
            s.false_line_rate()
        );
    }

    #[test]
    fn segments_at_a_wrong_angle_do_not_cover() {
        let truth = lattice(400, 300, 20.0, 30.0);
        // Rotate each segment about its midpoint by 11° (beyond 10°) and by 5° (within).
        let rotated = |deg: f64| {
            let (sin, cos) = deg.to_radians().sin_cos();
            let segments = segments_of(&truth)
                .into_iter()
                .map(|s| {
                    let (mx, my) = ((s.x1 + s.x2) / 2.0, (s.y1 + s.y2) / 2.0);
                    let (hx, hy) = ((s.x2 - s.x1) / 2.0, (s.y2 - s.y1) / 2.0);
                    let (rx, ry) = (hx * cos - hy * sin, hx * sin + hy * cos);
                    Segment {
                        x1: mx - rx,
                        y1: my - ry,
                        x2: mx + rx,
                        y2: my + ry,
                    }
                })
                .collect();
            let d = Detection {
                width: truth.width,
                height: truth.height,
                segments,
                ..Detection::default()
            };
            score(&d, &truth).wall_coverage()
        };
        assert!(close(rotated(5.0), 1.0));
        assert!(close(rotated(11.0), 0.0));
    }

    #[test]
    fn a_wall_needs_eighty_percent_of_its_middle() {
        let truth = Truth {
            nodes: vec![
                TruthNode {
                    id: 0,
                    x: 50.0,
                    y: 100.0,
                    degree: 3,
                },
                TruthNode {
                    id: 1,
                    x: 150.0,
                    y: 100.0,
                    degree: 3,
                },
            ],
            edges: vec![TruthEdge { a: 0, b: 1 }],
            ..lattice(200, 200, 20.0, 30.0)
        };
        // Middle 70 %: 70 samples at x = 65.5, 66.5, ..., 134.5. A piece from 65 to `to`
        // covers the samples up to `to` + t, t = 2.
        let cover = |to: f64| {
            let d = Detection {
                width: 200,
                height: 200,
                segments: vec![Segment {
                    x1: 65.0,
                    y1: 100.0,
                    x2: to,
                    y2: 100.0,
                }],
                ..Detection::default()
            };
            score(&d, &truth).wall_coverage()
        };
        // 56 of 70 samples needed, up to x = 120.5, so the piece must reach 118.5.
        assert!(close(cover(119.2), 1.0));
        assert!(close(cover(117.0), 0.0));
        // Outside the middle 70 % nothing counts: a piece on the outer 15 % only.
        assert!(close(cover(62.0), 0.0));
    }

    #[test]
    fn edges_drawn_between_nodes_cover_walls() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let s = score(&perfect(&truth), &truth);
        assert!(close(s.wall_coverage(), 1.0));
        // The same nodes without edges draw nothing.
        let mut d = perfect(&truth);
        d.edges.clear();
        assert!(close(score(&d, &truth).wall_coverage(), 0.0));
    }

    #[test]
    fn line_length_near_the_border_is_left_out_of_the_false_line_rate() {
        let truth = lattice(400, 300, 20.0, 30.0);
        // Longest wall 20 px: band = 1.1 × 20 + 2 = 24 px from the frame border.
        let line = |y: f64| Detection {
            width: 400,
            height: 300,
            segments: vec![Segment {
                x1: 100.0,
                y1: y,
                x2: 200.0,
                y2: y,
            }],
            ..Detection::default()
        };
        // 10 px from the top border: ignored entirely.
        let s = score(&line(9.5), &truth);
        assert_eq!(s.line_length_px, 0.0);
        assert_eq!(s.false_line_rate(), None);
        // Mid-frame between walls (y = 40 is 10 px from the rows at 30 and 50): all false.
        let s = score(&line(40.0), &truth);
        assert!((s.line_length_px - 100.0).abs() < 1e-9);
        // It crosses vertical walls though: those samples within t + 2 are not false.
        let rate = s.false_line_rate().unwrap();
        assert!(rate > 0.5 && rate < 1.0, "{rate}");
    }

    #[test]
    fn totals_pool_counts_and_distances() {
        let truth = lattice(400, 300, 20.0, 30.0);
        let good = score(&perfect(&truth), &truth);
        let empty = score(
            &Detection {
                width: 400,
                height: 300,
                ..Detection::default()
            },
            &truth,
        );
        let sum = total([&good, &empty]);
        assert!(close(sum.node_recall(), 0.5));
        assert!(close(sum.node_precision(), 1.0));
        assert!(close(sum.wall_coverage(), 0.5));
        assert!(close(sum.edge_recall(), 0.5));
        assert_eq!(empty.node_precision(), None);
        assert_eq!(sum.matched_distances_px.len(), truth.nodes.len());
    }
}
