//! The `graph` recipe (the default): from the grey frame to a planar wall/node graph with
//! sub-pixel nodes. This module owns the recipe's parameters (`[recipe.graph]`) and the
//! detector that runs the stages with reused buffers:
//!
//! 1. [`ridge`]: automatic polarity, ridge response, threshold (survives uneven light, glare,
//!    and ignores the wide wall faces and the faint bottom-edge lattice of a tall block);
//!    [`border`] extends the response into the band along the frame's edges, [`level`]
//!    raises dim regions toward the frame's typical wall strength before the threshold;
//!    faint dark walls (foils on a light table) also get the outward step response that
//!    finds the top edges of the bands of inner face ([`ridge::add_outward_step`]);
//! 2. [`thin`]: hole filling, speck removal; then Guo–Hall thinning
//!    ([`crate::recipe::vision::thinning`]), all on bit-packed rows;
//! 3. [`skel`]: skeleton graph with junction clusters, spur pruning, corner splitting;
//! 4. [`fit`]: each wall fitted as a line on the grey-level ridge (on a light table moved
//!    onto its top edge), each node at the least-squares intersection of its walls.
//!
//! When the walls found say that the cells are much smaller or larger than the configured
//! ridge distance suits, the frame is detected once more with a distance that does.

pub mod border;
pub mod fit;
pub mod level;
pub mod ridge;
pub mod skel;
pub mod thin;

use crate::recipe::detection::{segments_image, Detect, Detection, Edge, Node, Segment, Trace};
use crate::recipe::vision::binary::BitImage;
use crate::recipe::vision::thinning::{self, Thinning};
use crate::validate::{check_range, Invalid};
use image::GrayImage;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Parameters of the `graph` recipe (`[recipe.graph]` in the config). Lengths that depend on
/// the wall thickness are given as multiples of the thickness measured in each frame (the
/// foreground area over the skeleton length), so they follow the camera's scale by themselves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraphParams {
    /// Distance in pixels at which a wall pixel must stand above both of its sides: more than
    /// half the thickest (glued) wall, less than half the smallest cell.
    pub ridge_radius_px: u32,
    /// Multiplies the automatic (Otsu) threshold of the ridge response.
    pub threshold_scale: f64,
    /// Lowest ridge height, in grey levels, that counts as a wall.
    pub min_contrast: f64,
    /// The ridge threshold is at least this many times the frame's noise level (estimated from
    /// neighbouring pixel differences), so sensor noise alone never makes walls.
    pub noise_factor: f64,
    /// Holes in the binarised walls smaller than this many pixels are filled.
    pub max_hole_px: u32,
    /// Holes of any length whose mean width is at most this many pixels are filled (the dark
    /// seam between the two foils of a glued double wall).
    pub max_seam_width_px: f64,
    /// Wall pieces smaller than this many pixels are removed before thinning.
    pub min_blob_px: u32,
    /// Spurs (a free end on a junction) shorter than this many wall thicknesses are pruned.
    pub spur_len: f64,
    /// Junctions closer than this many wall thicknesses are one node.
    pub merge_len: f64,
    /// A chain bends into a new wall where it leaves its chord by more than this many wall
    /// thicknesses.
    pub corner_tol: f64,
    /// Free wall ends facing another node across a gap of at most this many thicknesses are
    /// joined to it (walls broken near a junction or in glare).
    pub gap_len: f64,
    /// Fitted walls whose ridge points scatter more than this many pixels (RMS) from their
    /// line are rejected.
    pub max_residual_px: f64,
    /// Not a config key: where the walls' vertical faces vanish in the image (the image of
    /// the table's normal), filled from the `[calibration]` camera form when the config
    /// loads. Without it a light-table frame's bands give it (see
    /// [`fit::vanishing_point`]).
    #[serde(skip)]
    pub vanishing_point: Option<[f64; 2]>,
}

impl Default for GraphParams {
    fn default() -> Self {
        GraphParams {
            ridge_radius_px: 5,
            threshold_scale: 0.6,
            min_contrast: 12.0,
            noise_factor: 5.0,
            max_hole_px: 60,
            max_seam_width_px: 2.5,
            min_blob_px: 30,
            spur_len: 2.5,
            merge_len: 1.5,
            corner_tol: 0.6,
            gap_len: 3.0,
            max_residual_px: 1.0,
            vanishing_point: None,
        }
    }
}

impl GraphParams {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("ridge_radius_px", self.ridge_radius_px, 1, 20)?;
        check_range("threshold_scale", self.threshold_scale, 0.1, 10.0)?;
        check_range("min_contrast", self.min_contrast, 0.0, 255.0)?;
        check_range("noise_factor", self.noise_factor, 0.0, 100.0)?;
        check_range("max_hole_px", self.max_hole_px, 0, 100_000)?;
        check_range("max_seam_width_px", self.max_seam_width_px, 0.0, 20.0)?;
        check_range("min_blob_px", self.min_blob_px, 0, 100_000)?;
        check_range("spur_len", self.spur_len, 0.0, 50.0)?;
        check_range("merge_len", self.merge_len, 0.0, 50.0)?;
        check_range("corner_tol", self.corner_tol, 0.05, 20.0)?;
        check_range("gap_len", self.gap_len, 0.0, 50.0)?;
        check_range("max_residual_px", self.max_residual_px, 0.05, 20.0)?;
        Ok(())
    }
}

/// Otsu level of the dark ridge response below which the walls are faint foils against a
/// bright panel (the 3D light-table frames: 14-25; drawn backlit walls of 2-3 px: 43-61).
const FAINT_WALLS: u8 = 35;

/// How far from its end nodes a faint foil's profiles start, pixels: past the blurred foil
/// of the wall that meets it there. (3D light-table dev frames, 1280×960: trim 1-2 px node
/// F1 0.95-0.99, 3 px 0.92-0.99, the thickness-based 6.5 px 0.89-0.98.)
const FAINT_TRIM_PX: f32 = 1.5;

/// A vanishing point estimated this share of the half diagonal or more from the one the walls
/// were found with has them found again; nearer, only their placement takes it. (A camera
/// leaning 1° puts the point ~100 px from the principal point at these focal lengths; the
/// estimate lands within ~10 px of the true point on frames seen straight down.)
const REESTIMATE_SHARE: f32 = 0.05;

/// The `graph` recipe with its scratch buffers, reused from frame to frame.
pub struct GraphDetector {
    params: GraphParams,
    level_scratch: level::LevelScratch,
    smooth_tmp: Vec<u16>,
    smoothed: Vec<u8>,
    vote_rows: Vec<u8>,
    response: Vec<u8>,
    lengths: Vec<f64>,
    binary: BitImage,
    components: thin::Components,
    thinning: Thinning,
    topo: skel::Topology,
    lines: Vec<fit::WallLine>,
    keep: Vec<bool>,
    fit_scratch: fit::FitScratch,
    /// Band sides of the walls ([`fit::band_sides`]), for the vanishing point.
    sides: Vec<f32>,
    /// The frame's walls are faint dark foils (the light-table path runs).
    faint: bool,
    /// Where the walls' shadows fall on a lit face sheet, when the frame shows them
    /// ([`ridge::shadow_direction`]; bright walls only).
    shadow: Option<[f32; 2]>,
    positions: Vec<[f64; 2]>,
    degree: Vec<u32>,
    ids: Vec<u32>,
    /// The ridge distance the last frame's cells wanted over the configured one, tried first
    /// on the next frame.
    learned_radius: Option<u32>,
}

impl GraphDetector {
    pub fn new(params: &GraphParams) -> GraphDetector {
        GraphDetector {
            params: params.clone(),
            level_scratch: level::LevelScratch::default(),
            smooth_tmp: Vec::new(),
            smoothed: Vec::new(),
            vote_rows: Vec::new(),
            response: Vec::new(),
            lengths: Vec::new(),
            binary: BitImage::default(),
            components: thin::Components::new(),
            thinning: Thinning::new(),
            topo: skel::Topology::default(),
            lines: Vec::new(),
            keep: Vec::new(),
            fit_scratch: fit::FitScratch::default(),
            sides: Vec::new(),
            faint: false,
            shadow: None,
            positions: Vec::new(),
            degree: Vec::new(),
            ids: Vec::new(),
            learned_radius: None,
        }
    }
}

/// The ridge distance that suits the cells of a detection, from the median length of its
/// walls, or `None` when the configured one does. The ridge test must reach past the
/// thickest wall (a glued double wall whose two foils show apart) yet stay inside the
/// smallest cell: cells of about 15 px (walls under 14 px long) want 4 px, cells of 70 px
/// and more (walls over 40 px) want 6 px and, from walls of ~72 px on, a pixel more per
/// 11 px of wall; between, the configured distance stands.
fn radius_for_cells(det: &Detection, configured: u32, lengths: &mut Vec<f64>) -> Option<u32> {
    lengths.clear();
    lengths.extend(
        det.segments
            .iter()
            .map(|s| (s.x2 - s.x1).hypot(s.y2 - s.y1)),
    );
    if lengths.len() < 20 {
        return None;
    }
    let mid = lengths.len() / 2;
    let median = *lengths.select_nth_unstable_by(mid, |a, b| a.total_cmp(b)).1;
    let wanted = if median < 14.0 {
        // 4 rather than 3: a 2 px wall blurred by the optics spreads over ~5 px, and 3 px
        // does not reach past it (dev small_cells under a 1.5 px blur: F1 0.67 at 3, 0.996 at 4).
        configured.min(4)
    } else if median > 40.0 {
        // The thickest walls grow with the cells: 6 px holds the glued walls of cells up to
        // ~120 px (walls of ~70 px), and the reach grows by one per 11 px of wall beyond.
        configured.max(((median / 11.0).round() as u32).clamp(6, 20))
    } else {
        configured
    };
    (wanted != configured).then_some(wanted)
}

/// Forgets the stage images and times of a pass whose result is thrown away, and books its
/// whole time (from `started`) as `first_pass`.
/// Half the diagonal of an image, pixels: how far the bands of inner face reach, which the
/// light-table and band corrections measure distances from their vanishing point against.
fn half_diagonal(width: u32, height: u32) -> f32 {
    0.5 * (width as f32).hypot(height as f32)
}

fn discard_pass(trace: &mut Trace, started: Instant) {
    trace.images.clear();
    trace.timings_ms.clear();
    trace.time("first_pass", started);
}

impl Detect for GraphDetector {
    /// Detects with the configured ridge distance and, when the cells found say that another
    /// one suits them (see `radius_for_cells`), once more with that one. A camera sees the
    /// same block frame after frame, so the distance its cells wanted is tried first on the
    /// next frame and kept while the cells found with it still want it: only the first frame
    /// (and a new block of other cells) pays for two passes, with or without a config that
    /// holds the right distance (as `tune` writes it).
    fn detect(&mut self, gray: &GrayImage, trace: &mut Trace) -> Detection {
        let started = Instant::now();
        let configured = self.params.ridge_radius_px;
        if let Some(learned) = self.learned_radius {
            let det = self.detect_with_radius(gray, trace, learned);
            if radius_for_cells(&det, configured, &mut self.lengths) == Some(learned) {
                return det;
            }
            self.learned_radius = None;
            discard_pass(trace, started);
        }
        let det = self.detect_with_radius(gray, trace, configured);
        match radius_for_cells(&det, configured, &mut self.lengths) {
            Some(radius) => {
                discard_pass(trace, started);
                self.learned_radius = Some(radius);
                self.detect_with_radius(gray, trace, radius)
            }
            None => det,
        }
    }
}

impl GraphDetector {
    /// One pass of the recipe at ridge distance `radius`: binarise, thin, trace the graph,
    /// fit walls and nodes, and collect the accepted ones into the result.
    fn detect_with_radius(
        &mut self,
        gray: &GrayImage,
        trace: &mut Trace,
        radius: u32,
    ) -> Detection {
        let mut det = Detection {
            width: gray.width(),
            height: gray.height(),
            ..Detection::default()
        };
        let d = radius as usize;
        let (w, h) = (gray.width() as usize, gray.height() as usize);
        if w < 2 * d + 3 || h < 2 * d + 3 {
            return det;
        }
        let known = self
            .params
            .vanishing_point
            .map(|[x, y]| [x as f32, y as f32]);
        let mut point = known.unwrap_or([0.5 * (w as f32 - 1.0), 0.5 * (h as f32 - 1.0)]);
        let mut bright = self.walls_toward(gray, d, point, trace);
        // Without a calibration the light table's bands say where their vanishing point is;
        // a camera leaning away from straight down puts it far from the frame centre, and the
        // outward step taken from there finds bottom edges wherever "outward" points the
        // wrong way: then the walls are found again from the point the bands give.
        if self.faint && known.is_none() {
            let started = Instant::now();
            let estimate = self.estimate_vanishing_point(gray, point);
            trace.time("vanishing_point", started);
            if let Some(v) = estimate {
                let moved = (v[0] - point[0]).hypot(v[1] - point[1]);
                point = v;
                if moved > REESTIMATE_SHARE * half_diagonal(gray.width(), gray.height()) {
                    bright = self.walls_toward(gray, d, point, trace);
                }
            }
        }
        self.place(bright, point, trace);
        self.collect(&mut det);
        trace.image("walls", || {
            segments_image(det.width, det.height, &det.segments)
        });
        det
    }

    /// Binarises, thins, traces and fits the walls of `gray` at ridge distance `d`, with the
    /// light-table bands' vanishing point at `point`; returns the polarity (`true`: bright
    /// walls).
    fn walls_toward(
        &mut self,
        gray: &GrayImage,
        d: usize,
        point: [f32; 2],
        trace: &mut Trace,
    ) -> bool {
        let bright = self.binarise(gray, d, point, trace);
        let thickness = self.clean_and_thin(trace);
        self.build_graph(thickness, trace);
        self.fit(gray, bright, thickness, point, trace);
        bright
    }

    /// Ridge response at distance `d` in the polarity the frame votes for, raised in dim
    /// regions, thresholded into `self.binary`; faint dark walls (`self.faint`) also get the
    /// outward step away from `point`. Returns the polarity (`true`: bright walls).
    fn binarise(&mut self, gray: &GrayImage, d: usize, point: [f32; 2], trace: &mut Trace) -> bool {
        let started = Instant::now();
        let p = &self.params;
        let (w, h) = (gray.width() as usize, gray.height() as usize);
        ridge::smooth(
            gray.as_raw(),
            w,
            h,
            &mut self.smooth_tmp,
            &mut self.smoothed,
        );
        let vote = d.min(ridge::VOTE_DISTANCE);
        let bright = ridge::walls_are_bright(&self.smoothed, w, h, vote, &mut self.vote_rows);
        ridge::ridge_response(&self.smoothed, w, h, d, bright, &mut self.response);
        border::ridge_response_band(&self.smoothed, w, h, d, bright, &mut self.response);
        // Walls whose shadows fall on a lit face sheet show only the fall into the shadow.
        self.shadow = if bright {
            ridge::shadow_direction(&self.smoothed, w, h)
        } else {
            None
        };
        if let Some(shadow) = self.shadow {
            ridge::add_shadow_steps(&self.smoothed, w, h, d, shadow, &mut self.response);
        }
        // Faint dark walls (foils on a light table, whose Otsu split of the ridge response
        // lies far below that of drawn or thick walls) get the top edges of their bands too.
        let dark_otsu = (!bright).then(|| ridge::otsu_nonzero(&self.response));
        self.faint = dark_otsu.is_some_and(|otsu| otsu < FAINT_WALLS);
        if self.faint {
            ridge::add_outward_step(&self.smoothed, w, h, d, point, &mut self.response);
        }
        // The floor keeps pure sensor noise (no honeycomb at all) from passing as walls.
        let noise = ridge::noise_sigma(&self.smoothed, w, h);
        let floor = p.min_contrast.max(p.noise_factor * noise).min(255.0) as u8;
        let raised =
            level::raise_weak_regions(&mut self.response, w, h, floor, &mut self.level_scratch);
        // The response changed neither by the outward step nor by the raise: its split is
        // the one already measured.
        let otsu = match dark_otsu {
            Some(otsu) if !self.faint && !raised => otsu,
            _ => ridge::otsu_nonzero(&self.response),
        } as f64;
        let level = ((otsu * p.threshold_scale).min(255.0) as u8).max(floor);
        ridge::threshold_bits(&self.response, w, h, level, &mut self.binary);
        thin::clear_frame(&mut self.binary);
        trace.time("binarise", started);
        trace.image("binary", || self.binary.to_gray());
        bright
    }

    /// Fills seams and small holes, removes specks and thins `self.binary` to its skeleton.
    /// Returns the wall thickness of this frame: area over length of the wall pixels.
    fn clean_and_thin(&mut self, trace: &mut Trace) -> f32 {
        let started = Instant::now();
        let p = &self.params;
        let (bin, components) = (&mut self.binary, &mut self.components);
        let seam = p.max_seam_width_px as f32;
        thin::flip_components(bin, false, p.max_hole_px as usize, seam, components);
        thin::flip_small_components(bin, true, p.min_blob_px as usize, components);
        let foreground = bin.count_ones();
        thinning::thin_in_place(bin, &mut self.thinning);
        let skeleton = bin.count_ones();
        trace.time("thin", started);
        trace.image("skeleton", || self.binary.to_gray());
        if skeleton > 0 {
            (foreground as f64 / skeleton as f64).clamp(1.0, 20.0) as f32
        } else {
            1.0
        }
    }

    /// Traces the skeleton into `self.topo`, with lengths in units of the wall `thickness`.
    fn build_graph(&mut self, thickness: f32, trace: &mut Trace) {
        let started = Instant::now();
        let p = &self.params;
        let simplify = skel::Simplify {
            spur_len: p.spur_len as f32 * thickness + 2.0,
            merge_len: p.merge_len as f32 * thickness + 1.0,
            corner_tol: (p.corner_tol as f32 * thickness).max(1.5),
            gap_len: p.gap_len as f32 * thickness + 2.0,
        };
        self.topo.build(&self.binary, &simplify);
        trace.time("graph", started);
    }

    /// Fits every wall of `self.topo` on the grey-level ridge (the outer edges of dark runs
    /// taken on the side away from `point`) and keeps the walls that fit (`self.keep`).
    fn fit(
        &mut self,
        gray: &GrayImage,
        bright: bool,
        thickness: f32,
        point: [f32; 2],
        trace: &mut Trace,
    ) {
        let started = Instant::now();
        let p = &self.params;
        let fit_params = fit::FitParams {
            // Faint foils' thickness counts the bands of inner face beside them (area over
            // skeleton length 5-6 px for foils of 0.5 px), and a trim from it left 4 profiles
            // over the middle 6 px of a 15 px wall: lines turned by 5-30°.
            trim: if self.faint {
                FAINT_TRIM_PX
            } else {
                thickness + 1.0
            },
            half_width: 0.9 * thickness + 1.2,
            min_contrast: p.min_contrast as f32,
            // A seam is narrower than a foil; where cells are large enough to resolve it,
            // it scales with the walls.
            max_seam: ((0.8 * thickness) as usize).max(2),
            shadow: self.shadow,
            faint: self.faint,
        };
        fit::fit_walls(
            gray,
            bright,
            point,
            &self.topo,
            &fit_params,
            &mut self.lines,
            &mut self.fit_scratch,
        );
        self.keep.clear();
        let max_residual = p.max_residual_px as f32;
        let reach = half_diagonal(gray.width(), gray.height());
        let faint = self.faint;
        // Faint foils on a light table are placed on their top edges, so their top edges'
        // points must lie on a line, whatever the ridge beside them does.
        self.keep
            .extend(self.lines.iter().zip(&self.topo.walls).map(|(l, w)| {
                let residual = if faint {
                    fit::placement_residual(l, point, reach)
                } else {
                    l.residual
                };
                w.alive && l.support >= 0.5 && residual <= max_residual
            }));
        trace.time("fit", started);
    }

    /// The vanishing point of the light-table bands that the accepted walls show, with
    /// profiles reaching half the median wall (4 to 12 px: inside the cells, past the foil).
    fn estimate_vanishing_point(&mut self, gray: &GrayImage, start: [f32; 2]) -> Option<[f32; 2]> {
        let topo = &self.topo;
        self.lengths.clear();
        self.lengths
            .extend(
                topo.walls
                    .iter()
                    .zip(&self.keep)
                    .filter(|(_, k)| **k)
                    .map(|(w, _)| {
                        let (a, b) = (topo.nodes[w.a as usize], topo.nodes[w.b as usize]);
                        (b.x - a.x).hypot(b.y - a.y) as f64
                    }),
            );
        if self.lengths.is_empty() {
            return None;
        }
        let mid = self.lengths.len() / 2;
        let median = *self
            .lengths
            .select_nth_unstable_by(mid, |a, b| a.total_cmp(b))
            .1;
        let reach = (0.5 * median).clamp(4.0, 12.0) as usize;
        fit::band_sides(
            gray,
            &self.lines,
            &self.keep,
            reach,
            &mut self.sides,
            &mut self.fit_scratch,
        );
        fit::vanishing_point(
            &self.lines,
            &self.keep,
            &self.sides,
            start,
            &mut self.fit_scratch,
        )
    }

    /// Moves the accepted walls off the bands of inner face (toward `point` on a light
    /// table, see [`fit::place_on_top_edges`]) and places the nodes at the intersections of
    /// their walls.
    fn place(&mut self, bright: bool, point: [f32; 2], trace: &mut Trace) {
        let started = Instant::now();
        let reach = half_diagonal(self.binary.width(), self.binary.height());
        // Faint dark foils on a light table are placed by their outer edges; any other walls
        // by the band that their widths show, if any.
        let mut moved = fit::correct_band_pull(&mut self.lines, &self.keep, point, reach) != 0.0;
        if !moved && !bright {
            moved = fit::place_on_top_edges(&mut self.lines, &self.keep, point, reach) != 0.0;
        }
        // Bands too faint to join the ridge still pull it toward the centre.
        if !moved {
            fit::correct_face_pull(&mut self.lines, &self.keep, point, reach);
        }
        fit::place_nodes(
            &self.topo,
            &self.lines,
            &self.keep,
            &mut self.positions,
            &mut self.fit_scratch,
        );
        trace.time("place", started);
    }

    /// Puts the nodes with at least one accepted wall, renumbered densely, and the accepted
    /// walls into `det`.
    fn collect(&mut self, det: &mut Detection) {
        self.degree.clear();
        self.degree.resize(self.topo.nodes.len(), 0);
        for (wall, &k) in self.topo.walls.iter().zip(&self.keep) {
            if k {
                self.degree[wall.a as usize] += 1;
                self.degree[wall.b as usize] += 1;
            }
        }
        self.ids.clear();
        self.ids.resize(self.topo.nodes.len(), u32::MAX);
        // The result leaves with the frame, so it is allocated once per frame at its size.
        let walls = self.keep.iter().filter(|&&k| k).count();
        det.nodes
            .reserve_exact(self.degree.iter().filter(|&&d| d > 0).count());
        det.edges.reserve_exact(walls);
        det.segments.reserve_exact(walls);
        for (i, &deg) in self.degree.iter().enumerate() {
            if deg > 0 {
                let [x, y] = self.positions[i];
                self.ids[i] = det.nodes.len() as u32;
                det.nodes.push(Node {
                    id: det.nodes.len() as u32,
                    x,
                    y,
                    degree: deg.min(255) as u8,
                    x_mm: None,
                    y_mm: None,
                });
            }
        }
        for (wall, &k) in self.topo.walls.iter().zip(&self.keep) {
            if k {
                let (a, b) = (self.ids[wall.a as usize], self.ids[wall.b as usize]);
                det.edges.push(Edge { a, b });
                let (pa, pb) = (det.nodes[a as usize], det.nodes[b as usize]);
                det.segments.push(Segment {
                    x1: pa.x,
                    y1: pa.y,
                    x2: pb.x,
                    y2: pb.y,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance from (x, y) to the nearest of the segments `[x1, y1, x2, y2]`.
    fn distance(segments: &[[f64; 4]], x: f64, y: f64) -> f64 {
        segments
            .iter()
            .map(|&[x1, y1, x2, y2]| {
                let (dx, dy) = (x2 - x1, y2 - y1);
                let t = (((x - x1) * dx + (y - y1) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
                (x - x1 - t * dx).hypot(y - y1 - t * dy)
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// A `w`×`h` frame of grey 30 with bright (200) walls of `width` px along the given
    /// segments, antialiased by the distance to their centre lines.
    fn walls_image(w: u32, h: u32, width: f64, segments: &[[f64; 4]]) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let d = distance(segments, x as f64, y as f64);
            let cover = (0.5 * width + 0.5 - d).clamp(0.0, 1.0);
            image::Luma([(30.0 + 170.0 * cover).round() as u8])
        })
    }

    /// Runs the recipe's steps one by one at the configured ridge distance.
    fn steps(gray: &GrayImage) -> (GraphDetector, bool, f32, Detection) {
        let mut g = GraphDetector::new(&GraphParams::default());
        let trace = &mut Trace::default();
        let mut det = Detection {
            width: gray.width(),
            height: gray.height(),
            ..Detection::default()
        };
        let centre = [
            0.5 * (gray.width() as f32 - 1.0),
            0.5 * (gray.height() as f32 - 1.0),
        ];
        let d = g.params.ridge_radius_px as usize;
        let bright = g.binarise(gray, d, centre, trace);
        let thickness = g.clean_and_thin(trace);
        g.build_graph(thickness, trace);
        g.fit(gray, bright, thickness, centre, trace);
        g.place(bright, centre, trace);
        g.collect(&mut det);
        (g, bright, thickness, det)
    }

    #[test]
    fn a_y_step_by_step() {
        // Junction at (30.3, 29.6), arms at 90°, 210° and 330° out to the frame.
        let (cx, cy) = (30.3, 29.6);
        let arm = |deg: f64| {
            let a = deg.to_radians();
            [cx, cy, cx + 40.0 * a.cos(), cy + 40.0 * a.sin()]
        };
        let arms = [arm(90.0), arm(210.0), arm(330.0)];
        let gray = walls_image(60, 60, 2.0, &arms);
        let (g, bright, thickness, det) = steps(&gray);
        assert!(bright);
        // The skeleton follows the walls' centre lines, and its area ratio is their
        // thickness.
        assert!(g.binary.count_ones() > 60);
        for (x, y) in g.binary.ones() {
            assert!(
                distance(&arms, x as f64, y as f64) <= 1.5,
                "skeleton pixel ({x}, {y})"
            );
        }
        assert!((1.0..=4.0).contains(&thickness), "{thickness}");
        // The graph: one junction of three walls.
        let junctions: Vec<_> = det.nodes.iter().filter(|n| n.degree == 3).collect();
        assert_eq!(junctions.len(), 1, "{:?}", det.nodes);
        assert_eq!(det.edges.len(), 3, "{:?}", det.edges);
        // The fit puts it at the intersection of the walls' ridges, well inside a pixel.
        let j = junctions[0];
        assert!(
            (j.x - cx).hypot(j.y - cy) < 0.1,
            "junction at ({}, {})",
            j.x,
            j.y
        );
    }

    #[test]
    fn a_double_wall_step_by_step() {
        // Two foils of 1.5 px with a dark seam of 1.5 px between them, centred on y = 20.4.
        let y = 20.4;
        let gray = walls_image(
            60,
            40,
            1.5,
            &[[5.0, y - 1.5, 55.0, y - 1.5], [5.0, y + 1.5, 55.0, y + 1.5]],
        );
        let (g, _, _, det) = steps(&gray);
        // The seam is filled before thinning, so the skeleton is one line: one wall whose two
        // ends lie on the centre line between the foils.
        assert_eq!(det.edges.len(), 1, "{:?}", det.nodes);
        assert_eq!(g.topo.walls.iter().filter(|w| w.alive).count(), 1);
        for n in &det.nodes {
            assert!((n.y - y).abs() < 0.1, "end at ({}, {})", n.x, n.y);
        }
    }

    fn walls_of_length(n: usize, length: f64) -> Detection {
        Detection {
            segments: (0..n)
                .map(|i| Segment {
                    x1: 0.0,
                    y1: i as f64,
                    x2: length,
                    y2: i as f64,
                })
                .collect(),
            ..Detection::default()
        }
    }

    #[test]
    fn ridge_distance_follows_the_cell_size() {
        let mut scratch = Vec::new();
        // (walls, their length, configured distance, wanted distance)
        let cases = [
            // Small cells want a shorter reach, large ones a longer; ordinary ones keep the
            // config.
            (30, 9.0, 5, Some(4)),
            (30, 25.0, 5, None),
            (30, 60.0, 5, Some(6)),
            (30, 88.0, 5, Some(8)),
            // A config that already suits the cells is kept, and so is one for too few walls.
            (30, 9.0, 3, None),
            (30, 60.0, 7, None),
            (5, 60.0, 5, None),
        ];
        for (n, length, configured, wanted) in cases {
            assert_eq!(
                radius_for_cells(&walls_of_length(n, length), configured, &mut scratch),
                wanted,
                "{n} walls of {length} px, configured {configured}"
            );
        }
    }
}
