//! Sub-pixel geometry of the `graph` recipe: every wall is fitted as a straight line on the
//! grey-level ridge (not on the jagged skeleton), and every node is placed at the
//! least-squares intersection of its walls' lines.

use super::skel::Topology;

/// A wall fitted as a line: a point on it, its unit direction, and how well it fits.
#[derive(Debug, Clone, Copy, Default)]
pub struct WallLine {
    pub cx: f32,
    pub cy: f32,
    pub ux: f32,
    pub uy: f32,
    /// Mean height of the ridge above its surroundings, in grey levels.
    pub contrast: f32,
    /// RMS distance of the ridge points from the line, in pixels.
    pub residual: f32,
    /// Share of the profiles along the wall, of those inside the image, where a ridge was
    /// found.
    pub support: f32,
    /// Mean width of the ridge's run above its cut, pixels: the foil alone, or the foil and
    /// the band of inner face that perspective shows beside it.
    pub width: f32,
    /// Mean offset of the run's middle from the ridge centre along the normal (-uy, ux).
    pub mid_offset: f32,
    /// Mean offset, along the normal (-uy, ux), of the run's outer edge (the side away from
    /// the principal point) from the ridge centre; see [`outer_edge`].
    pub edge_offset: f32,
    /// The line through the runs' outer edges (point, unit direction along the wall's), when
    /// three profiles or more gave one: the top edge's own direction, which the band beside it
    /// does not turn (see [`place_on_top_edges`]). This and the two fields after it are
    /// measured on dark walls only (the ones that function places), none or zero on bright
    /// walls.
    pub edge_line: Option<[f32; 4]>,
    /// RMS distance of the runs' outer edges from [`WallLine::edge_line`], pixels (weighted
    /// like [`WallLine::residual`]); infinite without an edge line.
    pub edge_residual: f32,
    /// Mean distance of the runs' outer edges outside the darkest point next to them (the
    /// foil): the blurred foil's half width, which no band beside it changes.
    pub edge_depth: f32,
    /// Mean, over the profiles, of the level 3 px inside the foil over the foil's height,
    /// both above the low outside the outer edge: how dark the band of inner face beside the
    /// top edge is against the foil (with a wide blur, also the foil's own tail); see
    /// [`band_ratio`].
    pub band_ratio: f32,
    /// The wall was fitted on the shoulders of its shadow's fall ([`shadow_shoulder`]): its
    /// line is the top edge already, and no band correction moves it.
    pub shadow_step: bool,
}

impl WallLine {
    /// Signed distance of the line from `point` along its normal (-uy, ux): which side of the
    /// point the wall lies on, and how far. The light-table and face-pull corrections grow
    /// with it.
    pub fn offset_from(&self, point: [f32; 2]) -> f32 {
        (self.cx - point[0]) * -self.uy + (self.cy - point[1]) * self.ux
    }

    /// Moves the line by `shift` pixels along its normal (-uy, ux).
    pub fn move_along_normal(&mut self, shift: f32) {
        self.cx += shift * -self.uy;
        self.cy += shift * self.ux;
    }
}

/// How walls are sampled, in pixels.
#[derive(Debug, Clone, Copy)]
pub struct FitParams {
    /// Skeleton pixels closer than this to an end node are left out of the fit (the skeleton
    /// bends into junctions).
    pub trim: f32,
    /// Half length of the intensity profile taken across the wall.
    pub half_width: f32,
    /// Profiles whose peak rises less than this above their lowest value are not a ridge.
    pub min_contrast: f32,
    /// Widest dip, in samples (pixels), between two runs of a profile that still belong to
    /// one wall: the glue seam between the two foils of a double wall.
    pub max_seam: usize,
    /// The unit direction in which the walls' shadows fall on a lit face sheet, when the
    /// frame shows them ([`super::ridge::shadow_direction`]).
    pub shadow: Option<[f32; 2]>,
    /// The walls are faint dark foils on a light table: a profile that shows only the step
    /// from the band to the panel, without a ridge, still gives the top edge
    /// ([`step_edge`]).
    pub faint: bool,
}

/// Reusable buffers of [`fit_walls`].
#[derive(Debug, Default)]
pub struct FitScratch {
    points: Vec<[f32; 3]>,
    /// The runs' outer edges, weighted like the ridge points.
    edge_points: Vec<[f32; 3]>,
    profile: Vec<f32>,
    /// Normal equations per node of [`place_nodes`].
    normals: Vec<[f64; 5]>,
    /// Per-wall values to take a percentile of ([`vanishing_point`]).
    values: Vec<f32>,
}

/// Weighted total-least-squares line through points: centroid and principal direction.
fn fit_line(points: &[[f32; 3]]) -> Option<(f32, f32, f32, f32)> {
    let (mut sw, mut sx, mut sy) = (0f64, 0f64, 0f64);
    for p in points {
        sw += p[2] as f64;
        sx += (p[0] * p[2]) as f64;
        sy += (p[1] * p[2]) as f64;
    }
    if sw <= 0.0 {
        return None;
    }
    let (mx, my) = (sx / sw, sy / sw);
    let (mut xx, mut xy, mut yy) = (0f64, 0f64, 0f64);
    for p in points {
        let (dx, dy, w) = (p[0] as f64 - mx, p[1] as f64 - my, p[2] as f64);
        xx += w * dx * dx;
        xy += w * dx * dy;
        yy += w * dy * dy;
    }
    let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
    Some((mx as f32, my as f32, angle.cos() as f32, angle.sin() as f32))
}

/// Weighted RMS distance of `points` ([x, y, weight]) from the line through (x, y) along the
/// unit vector (dx, dy).
fn rms_distance(points: &[[f32; 3]], (x, y, dx, dy): (f32, f32, f32, f32)) -> f32 {
    let (mut r2, mut sw) = (0f32, 0f32);
    for q in points {
        let d = (q[0] - x) * -dy + (q[1] - y) * dx;
        r2 += q[2] * d * d;
        sw += q[2];
    }
    (r2 / sw.max(1e-6)).sqrt()
}

/// Grey values along a straight run of `out.len()` points from (x, y) in steps of
/// (dx, dy), bilinear in 8-bit fixed point (1/256 pixel, so the run's end drifts by at most
/// `out.len() / 512` pixels). Returns false, leaving `out` unspecified, when a point would
/// need a pixel outside the image.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::fit::sample_run;
/// let img = gray_image!(
///     0, 100, 200;
///     0, 100, 200;
///     0, 100, 200);
/// let mut out = [0.0; 3];
/// assert!(sample_run(img.as_raw(), 3, 3, (0.0, 0.5), (0.75, 0.0), &mut out));
/// assert_eq!(out, [0.0, 75.0, 150.0]);
/// assert!(!sample_run(img.as_raw(), 3, 3, (0.0, 0.5), (1.0, 0.0), &mut out));
/// ```
#[inline]
pub fn sample_run(
    img: &[u8],
    width: usize,
    height: usize,
    (x, y): (f32, f32),
    (dx, dy): (f32, f32),
    out: &mut [f32],
) -> bool {
    if !(x >= 0.0 && y >= 0.0) || out.is_empty() {
        return false;
    }
    let (mut fx, mut fy) = ((x * 256.0) as i32, (y * 256.0) as i32);
    let (sx, sy) = ((dx * 256.0).round() as i32, (dy * 256.0).round() as i32);
    let last = out.len() as i32 - 1;
    let (ex, ey) = (fx + sx * last, fy + sy * last);
    // The right and lower neighbours must exist, so positions stay below the last pixel.
    let (xmax, ymax) = ((width as i32 - 1) << 8, (height as i32 - 1) << 8);
    if ex < 0 || ey < 0 || fx.max(ex) >= xmax || fy.max(ey) >= ymax {
        return false;
    }
    for v in out.iter_mut() {
        let i = (fy >> 8) as usize * width + (fx >> 8) as usize;
        let (wx, wy) = (fx & 255, fy & 255);
        // One bounds check for the 2×2 neighbourhood.
        let quad = &img[i..i + width + 2];
        let (a, b) = (quad[0] as i32, quad[1] as i32);
        let (c, d) = (quad[width] as i32, quad[width + 1] as i32);
        let top = (a << 8) + (b - a) * wx;
        let bottom = (c << 8) + (d - c) * wx;
        *v = ((top << 8) + (bottom - top) * wy) as f32 * (1.0 / 65536.0);
        fx += sx;
        fy += sy;
    }
    true
}

/// The samples `k0..=k1` of a profile of `2 * half + 1` samples centred on `centre` in steps
/// of `step` that [`sample_run`] can read, or `None` when none lies inside on either side of
/// the centre (no room to see the ridge fall).
///
/// ```
/// use honeycombd::recipe::graph::fit::samples_inside;
/// assert_eq!(samples_inside(20, 20, (10.0, 10.0), (1.0, 0.0), 4), Some((0, 8)));
/// // 3 px from the right border: the samples from x = 19 on are left out.
/// assert_eq!(samples_inside(20, 20, (16.0, 10.0), (1.0, 0.0), 4), Some((0, 6)));
/// assert_eq!(samples_inside(20, 20, (17.5, 10.0), (1.0, 0.0), 4), Some((0, 5)));
/// assert_eq!(samples_inside(20, 20, (18.5, 10.0), (1.0, 0.0), 4), None);
/// ```
pub fn samples_inside(
    width: usize,
    height: usize,
    centre: (f32, f32),
    step: (f32, f32),
    half: usize,
) -> Option<(usize, usize)> {
    // sample_run needs the right and lower neighbours: positions below the last pixel,
    // with a 1/256 px margin for its fixed point.
    let (xmax, ymax) = (
        width as f32 - 1.0 - 1.0 / 128.0,
        height as f32 - 1.0 - 1.0 / 128.0,
    );
    let inside = |k: isize| {
        let (x, y) = (centre.0 + k as f32 * step.0, centre.1 + k as f32 * step.1);
        x >= 0.0 && y >= 0.0 && x < xmax && y < ymax
    };
    let h = half as isize;
    // A segment meets the image in one run of samples, so both ends inside (nearly every
    // profile) means all of it is: no per-sample walk in the fit's inner loop.
    if inside(-h) && inside(h) {
        return Some((0, 2 * half));
    }
    if !inside(0) {
        return None;
    }
    let (mut lo, mut hi) = (0isize, 0isize);
    while lo > -h && inside(lo - 1) {
        lo -= 1;
    }
    while hi < h && inside(hi + 1) {
        hi += 1;
    }
    (lo <= -1 && hi >= 1).then_some(((lo + h) as usize, (hi + h) as usize))
}

/// Distance in pixels between profiles along a wall. Every second pixel: the line fit
/// averages the profiles, and the error of a node is set by the ridge's own noise well before
/// by the count of profiles (tried on the dev set: stride 1 gives the same RMS within 0.005
/// px at twice the cost).
const PROFILE_STRIDE: f32 = 2.0;

/// Most profiles per wall: past a dozen the line's position no longer improves (walls of
/// large cells get a longer stride).
const MAX_PROFILES: usize = 16;

/// How far from its end nodes a shadow wall's profiles start, pixels ([`shadow_shoulder`]).
/// The ridge trim (a wall thickness and a pixel) keeps a ridge's profiles off the runs of
/// the walls that meet it; the shoulder is one-sided (the fall into this wall's shadow, the
/// other walls' falls left out as outliers, see [`SHADOW_OUTLIER_PX`]), so the profiles
/// reach to within the blur of the node, where the line's direction is decided: on the 18 px
/// walls of calibration scene 4 the thickness trim (5.2 px) left 4 profiles over the middle
/// 7.6 px, and one stray shoulder turned a line by tens of degrees. Frame 0 node RMS of
/// scenes 4 / 6 (`honeycombd eval`, true camera), trim 5.2 px: 0.892 / 0.833 px; 3 px:
/// 0.586 / 0.789; 1 px: 0.513 / 0.765; 0: 0.510 / 0.787.
const SHADOW_TRIM_PX: f32 = 1.0;

/// Least distance between a shadow wall's profiles, pixels: each shoulder is a second
/// difference, noisier than a ridge's centroid, so every pixel gets one (with
/// [`SHADOW_TRIM_PX`], scenes 4 / 6 node RMS 0.513 / 0.765 px at 2 px, 0.486 / 0.727 at 1).
const SHADOW_PROFILE_STRIDE: f32 = 1.0;

/// Shoulder points farther than this from the first line through them are left out of the
/// wall's line, pixels: near a junction a profile across the wall also crosses the fall of
/// the wall that meets it there, which may be the steeper.
const SHADOW_OUTLIER_PX: f32 = 0.75;

/// Fits every wall of `topo` on the ridge of `gray` (`bright`: walls brighter than their
/// surroundings). `lines` gets one entry per wall. When the frame shows the walls' shadows
/// falling along `p.shadow` on a lit sheet (bright walls only, see
/// [`super::ridge::shadow_direction`]), the walls that cast one across them are fitted on
/// the bright shoulder of the fall into it ([`shadow_shoulder`]) instead.
///
/// One pass: profiles are taken across the skeleton's line, and a profile a little oblique
/// to the ridge still crosses it at the ridge's centre, so refitting on the refined line
/// changes the nodes by hundredths of a pixel.
pub fn fit_walls(
    gray: &image::GrayImage,
    bright: bool,
    centre: [f32; 2],
    topo: &Topology,
    p: &FitParams,
    lines: &mut Vec<WallLine>,
    scratch: &mut FitScratch,
) {
    let (width, height) = (gray.width() as usize, gray.height() as usize);
    let gray = gray.as_raw().as_slice();
    let FitScratch {
        points: scratch,
        edge_points,
        profile,
        ..
    } = scratch;
    lines.clear();
    // One sample per pixel across the wall: the centroid below integrates the linear
    // interpolation between them exactly, so finer steps add no information.
    let half_steps = p.half_width.ceil().max(1.0) as usize;
    profile.clear();
    profile.resize(2 * half_steps + 1, 0.0);
    for wall in &topo.walls {
        if !wall.alive {
            lines.push(WallLine::default());
            continue;
        }
        let a = topo.nodes[wall.a as usize];
        let b = topo.nodes[wall.b as usize];
        let pts = &topo.points[wall.start as usize..(wall.start + wall.len) as usize];
        // Initial line: the skeleton pixels away from the junctions, else the node chord.
        scratch.clear();
        for q in pts {
            let da = (q[0] - a.x).powi(2) + (q[1] - a.y).powi(2);
            let db = (q[0] - b.x).powi(2) + (q[1] - b.y).powi(2);
            if da >= p.trim * p.trim && db >= p.trim * p.trim {
                scratch.push([q[0], q[1], 1.0]);
            }
        }
        let line = if scratch.len() >= 3 {
            fit_line(scratch)
        } else {
            None
        };
        let (cx, cy, ux, uy) = line.unwrap_or_else(|| {
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            let len = (dx * dx + dy * dy).sqrt().max(1e-6);
            (0.5 * (a.x + b.x), 0.5 * (a.y + b.y), dx / len, dy / len)
        });
        // +1 when the wall's shadow lies along the normal, -1 against it, 0 when the wall
        // casts none across itself (or the frame shows no shadows).
        let shadow_side = match p.shadow {
            Some(shadow) if bright => super::ridge::shadow_side([-uy, ux], shadow),
            _ => 0.0,
        };
        let ta = (a.x - cx) * ux + (a.y - cy) * uy;
        let tb = (b.x - cx) * ux + (b.y - cy) * uy;
        let (t0, t1) = (ta.min(tb), ta.max(tb));
        let (trim, min_stride) = if shadow_side != 0.0 {
            (SHADOW_TRIM_PX, SHADOW_PROFILE_STRIDE)
        } else {
            (p.trim, PROFILE_STRIDE)
        };
        let (mut s0, mut s1) = (t0 + trim, t1 - trim);
        if s1 - s0 < 2.0 {
            // Short wall: sample its middle half.
            let mid = 0.5 * (t0 + t1);
            let quarter = 0.25 * (t1 - t0).max(2.0);
            s0 = mid - quarter;
            s1 = mid + quarter;
        }
        let (nx, ny) = (-uy, ux);
        // +1 when the normal points away from the principal point.
        let outward = if (cx - centre[0]) * nx + (cy - centre[1]) * ny >= 0.0 {
            1.0
        } else {
            -1.0
        };
        scratch.clear();
        edge_points.clear();
        let (mut contrast_sum, mut width_sum, mut mid_sum) = (0f32, 0f32, 0f32);
        let (mut edge_sum, mut edges, mut sampled) = (0f32, 0u32, 0usize);
        let (mut depth_sum, mut depths) = (0f32, 0u32);
        let mut steps = 0usize;
        let mut ratio_sum = 0f32;
        // Profiles centred on the sampled span, at least two and at most `MAX_PROFILES`.
        let stride = min_stride.max((s1 - s0) / (MAX_PROFILES - 1) as f32);
        let count = (((s1 - s0) / stride).floor() as usize + 1).max(2);
        let stride = if count > 2 { stride } else { s1 - s0 };
        let first = 0.5 * (s0 + s1) - 0.5 * (count - 1) as f32 * stride;
        let reach = half_steps as f32;
        for i in 0..count {
            let t = first + i as f32 * stride;
            let (px, py) = (cx + t * ux, cy + t * uy);
            // Beside the frame border the profile keeps the samples inside the image: a
            // wall running a few pixels from the border is still fitted, so a junction
            // there keeps its walls (else it is placed as the end of the one left).
            let Some((k0, k1)) = samples_inside(width, height, (px, py), (nx, ny), half_steps)
            else {
                continue;
            };
            sampled += 1;
            let from = (
                px - (half_steps - k0) as f32 * nx,
                py - (half_steps - k0) as f32 * ny,
            );
            let profile = &mut profile[..=k1 - k0];
            if !sample_run(gray, width, height, from, (nx, ny), profile) {
                continue;
            }
            if !bright {
                for v in profile.iter_mut() {
                    *v = 255.0 - *v;
                }
            }
            if shadow_side != 0.0 {
                if shadow_side < 0.0 {
                    profile.reverse();
                }
                if let Some((at, height)) = shadow_shoulder(profile, p.min_contrast) {
                    let at = if shadow_side < 0.0 {
                        (profile.len() - 1) as f32 - at
                    } else {
                        at
                    };
                    let off = at + k0 as f32 - reach;
                    scratch.push([px + off * nx, py + off * ny, height]);
                    contrast_sum += height;
                }
                continue;
            }
            if let Some(r) = ridge_run(profile, p.min_contrast, p.max_seam) {
                let off = r.centre + k0 as f32 - reach;
                scratch.push([px + off * nx, py + off * ny, r.height]);
                contrast_sum += r.height;
                width_sum += r.right - r.left;
                mid_sum += 0.5 * (r.left + r.right) - r.centre;
                if let Some(e) = outer_edge(profile, &r, outward > 0.0) {
                    edge_sum += e - r.centre;
                    edges += 1;
                    // The top edge's own line, the foil's depth and the band's darkness
                    // place dark walls only (`place_on_top_edges`); bright walls use the
                    // edge offset alone, so they skip the cost (~5 % of a drawn frame).
                    if !bright {
                        let off = e + k0 as f32 - reach;
                        edge_points.push([px + off * nx, py + off * ny, r.height]);
                        if let Some(foil) = peak_inside(profile, e, outward > 0.0) {
                            depth_sum += (e - foil).abs();
                            depths += 1;
                            ratio_sum += band_ratio(profile, foil, e, outward > 0.0);
                        }
                    }
                }
            } else if p.faint {
                // The skeleton, at the profile's middle sample, lies on the dark run inside
                // the top edge.
                let middle = half_steps - k0;
                if let Some((e, height)) = step_edge(profile, middle, outward > 0.0, p.min_contrast)
                {
                    let off = e + k0 as f32 - reach;
                    edge_points.push([px + off * nx, py + off * ny, height]);
                    steps += 1;
                }
            }
        }
        let mut result = WallLine {
            cx,
            cy,
            ux,
            uy,
            contrast: 0.0,
            residual: f32::INFINITY,
            support: 0.0,
            width: 0.0,
            mid_offset: 0.0,
            edge_offset: 0.0,
            edge_line: None,
            edge_residual: f32::INFINITY,
            edge_depth: 0.0,
            band_ratio: 0.0,
            shadow_step: false,
        };
        if shadow_side != 0.0 && scratch.len() >= 4 {
            if let Some((x, y, dx, dy)) = fit_line(scratch) {
                let near = |q: &[f32; 3]| ((q[0] - x) * -dy + (q[1] - y) * dx).abs();
                if scratch
                    .iter()
                    .filter(|q| near(q) <= SHADOW_OUTLIER_PX)
                    .count()
                    >= 3
                {
                    scratch.retain(|q| near(q) <= SHADOW_OUTLIER_PX);
                }
            }
        }
        if scratch.len() >= 2 {
            if let Some(line @ (x, y, dx, dy)) = fit_line(scratch) {
                // Keep the direction of travel from a to b.
                let flip = if dx * ux + dy * uy < 0.0 { -1.0 } else { 1.0 };
                let (ux, uy) = (flip * dx, flip * dy);
                result = WallLine {
                    cx: x,
                    cy: y,
                    ux,
                    uy,
                    contrast: contrast_sum / scratch.len() as f32,
                    residual: rms_distance(scratch, line),
                    // Profiles past the frame border are no evidence against the wall: a
                    // wall that leaves the image keeps the support of the part inside.
                    support: (scratch.len() + steps) as f32 / sampled.max(1) as f32,
                    width: width_sum / scratch.len() as f32,
                    mid_offset: mid_sum / scratch.len() as f32,
                    edge_offset: if edges > 0 {
                        edge_sum / edges as f32
                    } else {
                        0.0
                    },
                    edge_line: None,
                    edge_residual: f32::INFINITY,
                    edge_depth: if depths > 0 {
                        depth_sum / depths as f32
                    } else {
                        0.0
                    },
                    band_ratio: if depths > 0 {
                        ratio_sum / depths as f32
                    } else {
                        0.0
                    },
                    shadow_step: shadow_side != 0.0,
                };
                if edge_points.len() >= 3 {
                    if let Some(line @ (x, y, dx, dy)) = fit_line(edge_points) {
                        let flip = if dx * ux + dy * uy < 0.0 { -1.0 } else { 1.0 };
                        result.edge_line = Some([x, y, flip * dx, flip * dy]);
                        result.edge_residual = rms_distance(edge_points, line);
                    }
                }
            }
        }
        lines.push(result);
    }
}

/// Where the bright shoulder of the steepest fall of `profile` lies (the profile oriented so
/// that the shadow lies toward higher indices), in samples from its start, with the fall's
/// height: the sample, within a pixel or two of the fall's start, where the profile bends
/// down most sharply (its most negative second difference, refined by a parabola). `None`
/// when no fall over two samples reaches `min_contrast`, or nothing bends there.
///
/// A wall whose shadow falls on a lit face sheet shows as that fall, and its top edge lies
/// where the lit level turns into the fall, not at its middle: the blurred step's upper part
/// is the top edge itself, its lower part the wall's shadowed face and the shadow. The bend
/// is that turn whatever the blur and the levels (a blurred step bends one blur width
/// before its middle). On calibration scenes 4 and 6 (profiles across the truth walls'
/// middles, blur σ 0.74 px) it lies a median 0.09 and 0.15 px before the top edge (median
/// absolute deviation 0.12 px); the crossing of 90 % of the fall lies 0.22 and 0.08 px
/// beyond it (0.11 and 0.20 px), the half-height crossing 1.25 and 1.00 px.
///
/// ```
/// use honeycombd::recipe::graph::fit::shadow_shoulder;
/// // The lit sheet (150) with the top edge a little brighter, falling to a shadow (90).
/// let p = [150.0, 150.0, 156.0, 150.0, 110.0, 92.0, 90.0, 90.0];
/// let (at, height) = shadow_shoulder(&p, 12.0).unwrap();
/// assert_eq!(height, 66.0);
/// // The sharpest bend is at sample 3 (-34), pulled toward sample 2 (-12) more than 4 (+22).
/// assert!((at - 2.782).abs() < 0.01, "{at}");
/// // The shadow's soft far edge rises along the profile: no fall, no shoulder.
/// assert!(shadow_shoulder(&[90.0, 90.0, 105.0, 120.0, 135.0, 150.0, 150.0], 12.0).is_none());
/// ```
pub fn shadow_shoulder(profile: &[f32], min_contrast: f32) -> Option<(f32, f32)> {
    let n = profile.len();
    if n < 5 {
        return None;
    }
    let (mut fall_at, mut fall) = (0usize, f32::MIN);
    for k in 0..n - 2 {
        let f = profile[k] - profile[k + 2];
        if f > fall {
            fall = f;
            fall_at = k;
        }
    }
    if fall < min_contrast {
        return None;
    }
    let low = profile[fall_at + 1..(fall_at + 5).min(n)]
        .iter()
        .copied()
        .fold(f32::INFINITY, f32::min);
    let first = fall_at.saturating_sub(2);
    let high = profile[first..=fall_at + 1]
        .iter()
        .copied()
        .fold(f32::MIN, f32::max);
    if high - low < min_contrast {
        return None;
    }
    let bend = |i: usize| profile[i - 1] - 2.0 * profile[i] + profile[i + 1];
    let (lo, hi) = (fall_at.max(2) - 1, (fall_at + 2).min(n - 2));
    let i = (lo..=hi).fold(lo, |best, i| if bend(i) < bend(best) { i } else { best });
    if bend(i) >= 0.0 {
        return None;
    }
    let refine = if i >= 2 && i + 2 < n {
        let (a, b, c) = (bend(i - 1), bend(i), bend(i + 1));
        let curvature = a - 2.0 * b + c;
        if curvature > 0.0 {
            (0.5 * (a - c) / curvature).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    Some((i as f32 + refine, high - low))
}

/// Sub-pixel centre of the ridge in a profile sampled once per pixel, as a position in
/// samples from its start, with the ridge's height: the centroid of the part of the
/// piecewise-linear profile that lies above 60 % of the peak's height, taken contiguously
/// around the peak. Above the middle so that the blurred shoulder of a wall face or of a
/// fainter parallel edge beside the wall does not pull the centre; contiguous so that a
/// neighbouring wall is not averaged in.
///
/// ```
/// use honeycombd::recipe::graph::fit::ridge_centre;
/// // A symmetric ridge on a step: the shoulder on the right does not move the centre.
/// let (centre, height) = ridge_centre(&[10.0, 10.0, 90.0, 170.0, 90.0, 60.0, 60.0], 12.0, 2).unwrap();
/// assert!((centre - 3.0).abs() < 0.05, "{centre}");
/// assert_eq!(height, 110.0);
/// // A peak at the end of the profile is another structure's flank, not a ridge.
/// assert!(ridge_centre(&[10.0, 20.0, 30.0, 40.0], 12.0, 2).is_none());
/// ```
pub fn ridge_centre(profile: &[f32], min_contrast: f32, max_seam: usize) -> Option<(f32, f32)> {
    ridge_run(profile, min_contrast, max_seam).map(|r| (r.centre, r.height))
}

/// A ridge found in a profile, positions in samples from its start.
#[derive(Debug, Clone, Copy)]
pub struct Ridge {
    /// Centroid of the part above the cut (see [`ridge_centre`]).
    pub centre: f32,
    pub height: f32,
    /// Where the run above the cut begins and ends (linear between samples).
    pub left: f32,
    pub right: f32,
}

/// [`ridge_centre`] with the extent of the run above the cut.
///
/// ```
/// use honeycombd::recipe::graph::fit::ridge_run;
/// // A foil (the peak) with a plateau beside it: the run covers both, the centre leans
/// // toward the plateau.
/// let r = ridge_run(&[0.0, 0.0, 100.0, 80.0, 80.0, 80.0, 0.0, 0.0], 12.0, 2).unwrap();
/// assert_eq!((r.left, r.right), (1.6, 5.25));
/// assert!(r.centre > 3.0 && r.centre < 3.6, "{}", r.centre);
/// ```
pub fn ridge_run(profile: &[f32], min_contrast: f32, max_seam: usize) -> Option<Ridge> {
    let n = profile.len();
    let (mut peak_i, mut peak) = (0usize, f32::MIN);
    for (i, &v) in profile.iter().enumerate() {
        if v > peak {
            peak = v;
            peak_i = i;
        }
    }
    // Both sides must fall: a peak at the end of the profile is another structure's flank.
    if peak_i == 0 || peak_i == n - 1 {
        return None;
    }
    let (mut left_low, mut right_low) = (peak, peak);
    for &v in &profile[..peak_i] {
        if v < left_low {
            left_low = v;
        }
    }
    for &v in &profile[peak_i + 1..] {
        if v < right_low {
            right_low = v;
        }
    }
    let base = left_low.max(right_low);
    let height = peak - base;
    if height < min_contrast {
        return None;
    }
    let cut = base + 0.6 * height;
    let (mut i0, mut i1) = (peak_i, peak_i);
    // A glued double wall shows two foils with a dark seam: runs above the cut separated by
    // a dip of at most `max_seam` samples belong to one wall.
    loop {
        while i0 > 0 && profile[i0 - 1] > cut {
            i0 -= 1;
        }
        let mut j = i0;
        while j > 0 && i0 - j < max_seam && profile[j - 1] <= cut {
            j -= 1;
        }
        if j > 0 && j < i0 && profile[j - 1] > cut {
            i0 = j - 1;
        } else {
            break;
        }
    }
    loop {
        while i1 + 1 < n && profile[i1 + 1] > cut {
            i1 += 1;
        }
        let mut j = i1;
        while j + 1 < n && j - i1 < max_seam && profile[j + 1] <= cut {
            j += 1;
        }
        if j + 1 < n && j > i1 && profile[j + 1] > cut {
            i1 = j + 1;
        } else {
            break;
        }
    }
    // Area and first moment of (profile - cut)+ over the segments from one sample before
    // the run to one after it, each segment linear between its two samples.
    let (mut area, mut moment) = (0f32, 0f32);
    for k in i0.saturating_sub(1)..i1.min(n - 2) + 1 {
        let (a, b) = (profile[k] - cut, profile[k + 1] - cut);
        let (ar, mo) = if a >= 0.0 && b >= 0.0 {
            (0.5 * (a + b), (a + 2.0 * b) / 6.0)
        } else if a >= 0.0 {
            let c = a / (a - b); // where the segment falls through the cut
            (0.5 * a * c, a * c * c / 6.0)
        } else if b >= 0.0 {
            let c = a / (a - b); // where it rises through the cut
            let l = 1.0 - c;
            (0.5 * b * l, b * l * (l / 3.0 + 0.5 * c))
        } else {
            (0.0, 0.0)
        };
        area += ar;
        moment += k as f32 * ar + mo;
    }
    // Crossings of the cut just outside the run.
    let left = if i0 > 0 {
        let (a, b) = (profile[i0 - 1], profile[i0]);
        (i0 - 1) as f32 + (cut - a) / (b - a).max(1e-6)
    } else {
        0.0
    };
    let right = if i1 + 1 < n {
        let (a, b) = (profile[i1], profile[i1 + 1]);
        i1 as f32 + (a - cut) / (a - b).max(1e-6)
    } else {
        (n - 1) as f32
    };
    Some(Ridge {
        centre: moment / area.max(1e-6),
        height,
        left,
        right,
    })
}

/// Where the outer flank of a ridge run falls, in samples from the profile's start: where
/// the profile, going outward from the highest sample near the run's outer end, crosses
/// halfway down to its low on that side (`outward_up`: outward is toward higher indices).
/// For a blurred step that is the step itself, whatever the blur; for a thin line it lies
/// the blurred line's half width outside the line's centre. `None` when the profile does
/// not fall on the outer side.
///
/// ```
/// use honeycombd::recipe::graph::fit::{outer_edge, ridge_run};
/// // A band from sample 1.5 to a sharp outer edge at 5.5 (dark walls, inverted: high).
/// let p = [0.0, 0.0, 60.0, 60.0, 60.0, 60.0, 0.0, 0.0];
/// let r = ridge_run(&p, 12.0, 2).unwrap();
/// assert_eq!(outer_edge(&p, &r, true), Some(5.5));
/// assert_eq!(outer_edge(&p, &r, false), Some(1.5));
/// ```
pub fn outer_edge(profile: &[f32], run: &Ridge, outward_up: bool) -> Option<f32> {
    let n = profile.len();
    // In outward-up coordinates: sample k of the view is profile[at(k)].
    let at = |k: usize| if outward_up { k } else { n - 1 - k };
    let q = |k: usize| profile[at(k)];
    let end = if outward_up {
        run.right
    } else {
        (n - 1) as f32 - run.left
    };
    // The highest sample within a pixel inside the run's outer end starts the fall.
    let last = (end.floor() as usize).min(n - 1);
    let first = (end - 1.5).ceil().max(0.0) as usize;
    let mut start = first.min(last);
    for k in first..=last {
        if q(k) > q(start) {
            start = k;
        }
    }
    let low = (start + 1..n).map(q).fold(f32::INFINITY, f32::min);
    if low >= q(start) {
        return None;
    }
    let half = 0.5 * (q(start) + low);
    let mut k = start;
    while q(k + 1) > half {
        k += 1;
    }
    let e = k as f32 + (q(k) - half) / (q(k) - q(k + 1)).max(1e-6);
    Some(if outward_up { e } else { (n - 1) as f32 - e })
}

/// Where a profile across a faint wall (dark high, as the fit inverts it) steps down going
/// outward from sample `middle` (`outward_up`: outward is toward higher indices), in
/// samples from its start, with the step's height: the halfway crossing, after the steepest
/// fall over two samples outward of `middle`, between the highest sample from `middle` to
/// that fall and the lowest after it. `None` when the step is lower than `min_contrast` or
/// `middle` lies below its half (outside the dark run).
///
/// On a light table a wide blur merges the foil into the step from the band of inner face
/// to the panel seen past the top edge, so the profile shows no ridge that falls on both
/// sides; the step is still the top edge, at the place a ridge's outer edge
/// ([`outer_edge`]) would give. The skeleton (the profile's middle) lies on the dark run
/// inside the top edge, so the step is sought outward of it: a steeper fall on the other
/// side is a neighbouring wall's or a band's inner outline (on the 640×480 `3d_deep` seed 11
/// frame a search over the whole profile raised node RMS 0.342 → 0.442 px).
///
/// ```
/// use honeycombd::recipe::graph::fit::step_edge;
/// // The band (70) falls to the panel (10) between samples 3 and 5.
/// let p = [70.0, 70.0, 70.0, 70.0, 40.0, 10.0, 10.0];
/// assert_eq!(step_edge(&p, 2, true, 12.0), Some((4.0, 60.0)));
/// // Outward the other way there is no fall; nor from a middle on the panel.
/// assert_eq!(step_edge(&p, 2, false, 12.0), None);
/// assert_eq!(step_edge(&p, 5, true, 12.0), None);
/// ```
pub fn step_edge(
    profile: &[f32],
    middle: usize,
    outward_up: bool,
    min_contrast: f32,
) -> Option<(f32, f32)> {
    let n = profile.len();
    if n < 3 || middle >= n {
        return None;
    }
    let at = |k: usize| if outward_up { k } else { n - 1 - k };
    let q = |k: usize| profile[at(k)];
    let c = if outward_up { middle } else { n - 1 - middle };
    if c + 2 >= n {
        return None;
    }
    let mut steepest = c;
    for k in c..n - 2 {
        if q(k) - q(k + 2) > q(steepest) - q(steepest + 2) {
            steepest = k;
        }
    }
    let high = (c..=steepest).map(q).fold(f32::MIN, f32::max);
    let low = (steepest + 1..n).map(q).fold(f32::INFINITY, f32::min);
    if high - low < min_contrast {
        return None;
    }
    let half = 0.5 * (high + low);
    if q(c) < half {
        return None;
    }
    let mut k = steepest;
    while k + 1 < n - 1 && q(k + 1) > half {
        k += 1;
    }
    if q(k) < half {
        return None;
    }
    let e = k as f32 + (q(k) - half) / (q(k) - q(k + 1)).max(1e-6);
    Some((if outward_up { e } else { (n - 1) as f32 - e }, high - low))
}

/// The level of `profile` 3 samples inside `foil` (linear interpolation), over the level at
/// `foil`, both above the profile's low outside `edge` (`outward_up`: outward is toward
/// higher indices), clamped to 0..=0.8; 0 when the foil does not rise above that low.
///
/// Beside a top edge on a light table lies the band of inner face, darker than the panel:
/// its blurred step adds to the foil's outer flank and moves the flank's halfway crossing
/// inward (see [`place_on_top_edges`]), the more the darker the band is against the foil.
///
/// ```
/// use honeycombd::recipe::graph::fit::band_ratio;
/// // A foil (100) at sample 4 with its band (30) inside it and the panel (0) outside.
/// let p = [30.0, 30.0, 30.0, 30.0, 100.0, 0.0, 0.0];
/// assert_eq!(band_ratio(&p, 4.0, 4.5, true), 0.3);
/// ```
pub fn band_ratio(profile: &[f32], foil: f32, edge: f32, outward_up: bool) -> f32 {
    /// Far enough inside the foil to be past its blurred flank on sharp frames.
    const INSIDE: f32 = 3.0;
    /// A sample near the foil's level or above it is more often another wall or a junction
    /// than a band (on `3d_blur` dev this cap gives RMS 0.945 px, 1.5 gave 0.969).
    const MAX: f32 = 0.8;
    let n = profile.len();
    if n < 2 {
        return 0.0;
    }
    let at = |x: f32| {
        let x = x.clamp(0.0, (n - 1) as f32);
        let i = (x.floor() as usize).min(n - 2);
        let t = x - i as f32;
        profile[i] * (1.0 - t) + profile[i + 1] * t
    };
    let e = (edge.round().max(0.0) as usize).min(n - 1);
    let outside = if outward_up {
        &profile[e..]
    } else {
        &profile[..=e]
    };
    let low = outside.iter().copied().fold(f32::INFINITY, f32::min);
    let peak = at(foil);
    if peak - low <= 1e-3 {
        return 0.0;
    }
    let band = at(if outward_up {
        foil - INSIDE
    } else {
        foil + INSIDE
    });
    ((band - low) / (peak - low)).clamp(0.0, MAX)
}

/// The sub-pixel position (parabola through the highest sample and its neighbours) of the
/// highest sample of `profile` within 2 samples inside `edge` (`outward_up`: outward is toward
/// higher indices), or `None` when that sample has no neighbour on either side.
///
/// ```
/// use honeycombd::recipe::graph::fit::peak_inside;
/// // A blurred foil centred on 3.25 with its outer flank crossing half height at 4.2.
/// let p = [0.0, 10.0, 70.0, 100.0, 90.0, 30.0, 0.0];
/// let foil = peak_inside(&p, 4.2, true).unwrap();
/// assert!((foil - 3.25).abs() < 0.01, "{foil}");
/// ```
pub fn peak_inside(profile: &[f32], edge: f32, outward_up: bool) -> Option<f32> {
    let n = profile.len();
    let (lo, hi) = if outward_up {
        ((edge - 2.0).ceil().max(1.0) as usize, edge.floor() as usize)
    } else {
        (edge.ceil() as usize, (edge + 2.0).floor() as usize)
    };
    let hi = hi.min(n.saturating_sub(2));
    let lo = lo.max(1);
    if lo > hi {
        return None;
    }
    let k = (lo..=hi).fold(
        lo,
        |best, k| if profile[k] > profile[best] { k } else { best },
    );
    let (a, b, c) = (profile[k - 1], profile[k], profile[k + 1]);
    let curvature = a - 2.0 * b + c;
    if curvature >= 0.0 {
        return None;
    }
    Some(k as f32 + (0.5 * (a - c) / curvature).clamp(-0.5, 0.5))
}

/// Light-table walls whose line passes within this share of the half diagonal (`reach`) of
/// the bands' vanishing point have no band to speak of: [`place_on_top_edges`] leaves them
/// on their ridge line.
pub const CENTRAL_SHARE: f32 = 0.06;

/// How far the points that will place a faint dark wall scatter from their line (RMS, px):
/// its top edge's points ([`WallLine::edge_residual`]) where [`place_on_top_edges`] puts it
/// on its top edge (outside the central walls, with an edge line), else its ridge points.
///
/// Beside a top edge lies the band of inner face, mottled and widening along the wall, and
/// the ridge's centroid follows the band as much as the foil: on `3d_table` seed 14 (dev)
/// 558 of 6 092 walls scattered more than 1 px from their ridge line, 50 from their
/// top-edge line, and most of the 558 were truth walls whose nodes then lost them. A wall is
/// to be judged by the line it is placed on.
///
/// ```
/// use honeycombd::recipe::graph::fit::{placement_residual, WallLine};
/// let wall = |cx: f32| WallLine {
///     cx, cy: 0.0, ux: 0.0, uy: 1.0, residual: 1.4, edge_residual: 0.3,
///     edge_line: Some([cx, 0.0, 0.0, 1.0]), ..WallLine::default()
/// };
/// // 200 px from the point, of a half diagonal of 800: placed on its top edge.
/// assert_eq!(placement_residual(&wall(200.0), [0.0, 0.0], 800.0), 0.3);
/// // 20 px from it: a central wall, left on its ridge.
/// assert_eq!(placement_residual(&wall(20.0), [0.0, 0.0], 800.0), 1.4);
/// ```
pub fn placement_residual(line: &WallLine, centre: [f32; 2], reach: f32) -> f32 {
    if line.edge_line.is_some() && line.offset_from(centre).abs() >= CENTRAL_SHARE * reach {
        line.edge_residual
    } else {
        line.residual
    }
}

/// Puts each accepted dark wall (`keep`) on its top edge, from the outer edges of its runs;
/// returns the blurred foil's half width that the frame's central walls show (0 when there
/// are too few of them, and nothing moves).
///
/// On a light table the cut edge of a foil is the darkest thing across a wall, and the band
/// of inner face that a tall block shows beside it lies on the side toward the principal
/// point (see [`super::ridge::add_outward_step`]); the band joins the ridge and pulls its
/// centre inward, growing with the wall's distance from that point, while the run's outer
/// edge stays at the top edge's centre plus the blurred edge's half width. That half width
/// is measured on the walls passing close to the centre, where there is no band, as the
/// outer edge's distance from the darkest point inside it (the foil; the ridge's centroid
/// leans into what little band there is: 0.1-0.2 px more); every other wall is put on the
/// line through its runs' outer edges (the band beside a top edge turns the ridge's line
/// by degrees on short walls, not the edge's), that far inside, less what its own band
/// moved the edge in: the band's blurred step adds to the foil's outer flank, so the
/// flank's halfway crossing lies nearer the foil the darker the band is against it
/// ([`WallLine::band_ratio`] beyond the central walls'; on `3d_table` 1.0 px outside the
/// top edge near the centre, 0.5 px where the band is darkest). `centre` is the vanishing
/// point of the walls' vertical faces (see [`vanishing_point`]).
pub fn place_on_top_edges(
    lines: &mut [WallLine],
    keep: &[bool],
    centre: [f32; 2],
    reach: f32,
) -> f32 {
    /// Offsets are counted in steps of 1/16 px up to 16 px, so the median needs no buffer.
    const STEPS: usize = 256;
    /// Walls that rise more than this many grey levels above their surroundings (median)
    /// are walls of 2 px and more, drawn on a backlit panel or lit from above, not a foil
    /// against the panel: their outer edges follow the walls' own width.
    const FAINT: f32 = 80.0;
    /// Band ratios are counted in steps of 1/128 up to 2.
    const RATIO_STEPS: f32 = 128.0;
    /// How far a band pulls the outer edge inward, in px² per unit of band ratio over the
    /// half width: a sharper foil (smaller half width) is moved more by the same band. Chosen
    /// on the dev seeds 11-14 of `3d_table`, `3d_deep` and `3d_blur` (2.0 overshoots, before
    /// the caps: `3d_table` mean radial +0.08, `3d_blur` +0.12 px; a share of the half width instead
    /// of px² over it overshoots `3d_blur` more).
    const BAND_PULL: f32 = 1.5;
    /// The most a band moves an edge in, px: the truth shows 0.5 px on the darkest bands.
    const MAX_BAND_PULL: f32 = 0.6;
    let central = CENTRAL_SHARE * reach;
    let mut contrasts = [0u32; STEPS];
    for (l, _) in lines.iter().zip(keep).filter(|(_, k)| **k) {
        contrasts[(l.contrast as usize).min(STEPS - 1)] += 1;
    }
    let walls: u32 = contrasts.iter().sum();
    let faint: u32 = contrasts[..FAINT as usize].iter().sum();
    if 2 * faint < walls {
        return 0.0;
    }
    let mut counts = [0u32; STEPS];
    for (l, _) in lines.iter().zip(keep).filter(|(_, k)| **k) {
        let g = l.offset_from(centre);
        if g.abs() < central && l.edge_depth > 0.0 {
            counts[((l.edge_depth * 16.0) as usize).min(STEPS - 1)] += 1;
        }
    }
    let total: u32 = counts.iter().sum();
    if total < 10 {
        return 0.0;
    }
    let half_width = (quantile(&counts, 2) as f32 + 0.5) / 16.0;
    // The central walls' band ratio is the foil's own tail (a wide blur raises it to 0.75,
    // sharp frames show 0.15); what a wall shows beyond it is its band.
    let mut ratios = [0u32; STEPS];
    for (l, _) in lines.iter().zip(keep).filter(|(_, k)| **k) {
        if l.offset_from(centre).abs() < central && l.edge_depth > 0.0 {
            ratios[((l.band_ratio * RATIO_STEPS) as usize).min(STEPS - 1)] += 1;
        }
    }
    let central_ratio = (quantile(&ratios, 2) as f32 + 0.5) / RATIO_STEPS;
    for (l, _) in lines.iter_mut().zip(keep).filter(|(_, k)| **k) {
        let g = l.offset_from(centre);
        if g.abs() < central || l.edge_offset == 0.0 {
            continue;
        }
        let band = (l.band_ratio - central_ratio).max(0.0);
        let hw = half_width - (BAND_PULL * band / half_width).min(MAX_BAND_PULL);
        if let Some(edge_line) = l.edge_line {
            [l.cx, l.cy, l.ux, l.uy] = edge_line;
            l.move_along_normal(-hw * g.signum());
        } else {
            let shift = l.edge_offset - hw * g.signum();
            l.move_along_normal(shift);
        }
    }
    half_width
}

/// How much darker the frame is on the +normal side of each accepted dark wall (`keep`)
/// than on its −normal side, in grey levels, into `out` (0 for the other walls): the mean
/// of profiles across the wall's middle half from 2 to `reach` px on each side.
///
/// On a light table the band of inner face beside each top edge mirrors the panel some
/// 20-30 levels darker, on the side toward the vanishing point of the walls' vertical faces
/// and as wide as the wall's distance from that point allows; so the difference grows
/// linearly with that distance until the band fills the `reach`, and its sign says on which
/// side of the wall the point lies (see [`vanishing_point`]).
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::fit::{band_sides, FitScratch, WallLine};
/// // A dark foil in column 3, a band (200) right of it, the panel (240) left of it.
/// let row = [240, 240, 240, 150, 200, 200, 200, 240];
/// let img = image::GrayImage::from_fn(8, 8, |x, _| image::Luma([row[x as usize]]));
/// // A vertical wall: its normal (-uy, ux) = (-1, 0) points left, away from the band.
/// let line = WallLine { cx: 3.0, cy: 4.0, ux: 0.0, uy: 1.0, ..WallLine::default() };
/// let mut out = Vec::new();
/// band_sides(&img, &[line], &[true], 3, &mut out, &mut FitScratch::default());
/// assert_eq!(out, vec![-40.0]);
/// ```
pub fn band_sides(
    gray: &image::GrayImage,
    lines: &[WallLine],
    keep: &[bool],
    reach: usize,
    out: &mut Vec<f32>,
    scratch: &mut FitScratch,
) {
    /// Profiles per wall, over its middle half.
    const PROFILES: usize = 5;
    let (width, height) = (gray.width() as usize, gray.height() as usize);
    let profile = &mut scratch.profile;
    profile.clear();
    profile.resize(2 * reach + 1, 0.0);
    out.clear();
    out.resize(lines.len(), 0.0);
    let near = 2.min(reach);
    for ((l, _), side) in lines
        .iter()
        .zip(keep)
        .zip(out.iter_mut())
        .filter(|((_, k), _)| **k)
    {
        let (nx, ny) = (-l.uy, l.ux);
        let (mut sum, mut count) = (0f32, 0u32);
        for i in 0..PROFILES {
            // Lines pass through their walls' middles; the reach, about half a wall, keeps
            // the profiles of most walls off the junctions.
            let t = (i as f32 / (PROFILES - 1) as f32 - 0.5) * 2.0 * reach as f32;
            let (px, py) = (l.cx + t * l.ux, l.cy + t * l.uy);
            let from = (px - reach as f32 * nx, py - reach as f32 * ny);
            if !sample_run(gray.as_raw(), width, height, from, (nx, ny), profile) {
                continue;
            }
            let minus: f32 = profile[..=reach - near].iter().sum();
            let plus: f32 = profile[reach + near..].iter().sum();
            sum += minus - plus;
            count += 1;
        }
        if count > 0 {
            *side = sum / (count * (reach - near + 1) as u32) as f32;
        }
    }
}

/// The vanishing point of the walls' vertical faces (the image of the table's normal; the
/// principal point when the camera looks straight down) from the band sides of the accepted
/// walls ([`band_sides`]), starting at `start`; `None` when the frame shows no bands to
/// speak of or too few walls say where it is.
///
/// The band seen beside a wall is `k · n·(V − c)` wide (line point `c`, normal `n`, `k` the
/// block's height over the camera's distance), so where it is narrower than the profiles'
/// reach the side difference is `β · n·(V − c)`: linear in `(βV, β)`, a least-squares fit
/// of three unknowns. Walls whose band fills the reach (the difference saturates) are left
/// out, by the fit's own prediction after the first round; so are walls whose difference has
/// the other sign than predicted (a bottom edge taken for a wall sees the band on its far
/// side).
pub fn vanishing_point(
    lines: &[WallLine],
    keep: &[bool],
    sides: &[f32],
    start: [f32; 2],
    scratch: &mut FitScratch,
) -> Option<[f32; 2]> {
    /// Fewest walls a fit stands on.
    const MIN_WALLS: usize = 20;
    /// A band this many grey levels darker than the panel, filling the reach, is one to
    /// speak of: the sensor noise averages out well below it over 5 profiles of 10 samples.
    const MIN_SATURATED: f32 = 6.0;
    let kept = || {
        lines
            .iter()
            .zip(keep)
            .zip(sides)
            .filter(|((_, k), _)| **k)
            .map(|((l, _), &a)| (l, a))
    };
    // The saturated difference: the 90th percentile of its size.
    let sizes = &mut scratch.values;
    sizes.clear();
    sizes.extend(kept().map(|(_, a)| a.abs()));
    if sizes.len() < MIN_WALLS {
        return None;
    }
    let at = sizes.len() * 9 / 10;
    let saturated = *sizes.select_nth_unstable_by(at, |a, b| a.total_cmp(b)).1;
    if saturated < MIN_SATURATED {
        return None;
    }
    let linear = 0.5 * saturated;
    // Relative to `start`, so the normal equations stay well scaled.
    let (x0, y0) = (start[0] as f64, start[1] as f64);
    let mut fit: Option<(f64, f64, f64)> = None;
    for _ in 0..6 {
        let mut n = [[0f64; 3]; 3];
        let mut rhs = [0f64; 3];
        let mut used = 0;
        for (l, a) in kept() {
            let (nx, ny) = (-l.uy as f64, l.ux as f64);
            let g = nx * (l.cx as f64 - x0) + ny * (l.cy as f64 - y0);
            let a = a as f64;
            let take = match fit {
                None => a.abs() < linear as f64,
                Some((vx, vy, beta)) => {
                    let predicted = beta * (nx * vx + ny * vy - g);
                    predicted.abs() < linear as f64 && predicted * a >= 0.0
                }
            };
            if !take {
                continue;
            }
            let x = [nx, ny, -g];
            for i in 0..3 {
                rhs[i] += x[i] * a;
                for j in 0..3 {
                    n[i][j] += x[i] * x[j];
                }
            }
            used += 1;
        }
        if used < MIN_WALLS {
            return None;
        }
        let [bx, by, beta] = solve3(n, rhs)?;
        if beta <= 0.0 {
            return None;
        }
        let next = (bx / beta, by / beta, beta);
        let settled = fit.is_some_and(|(vx, vy, _)| (vx - next.0).hypot(vy - next.1) < 1.0);
        fit = Some(next);
        if settled {
            break;
        }
    }
    let (vx, vy, _) = fit?;
    let v = [(x0 + vx) as f32, (y0 + vy) as f32];
    v.iter().all(|c| c.is_finite()).then_some(v)
}

/// Solves the 3×3 system `n · x = rhs` by Cramer's rule; `None` when it is singular.
fn solve3(n: [[f64; 3]; 3], rhs: [f64; 3]) -> Option<[f64; 3]> {
    let det3 = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(n);
    let scale = n.iter().flatten().fold(0f64, |m, v| m.max(v.abs()));
    if d.abs() <= 1e-12 * scale.powi(3) || !d.is_finite() {
        return None;
    }
    let mut x = [0f64; 3];
    for (k, xk) in x.iter_mut().enumerate() {
        let mut m = n;
        for (row, &r) in m.iter_mut().zip(&rhs) {
            row[k] = r;
        }
        *xk = det3(m) / d;
    }
    Some(x)
}

/// Moves the lines of the accepted walls (`keep`) off the band of inner face that a tall
/// block shows beside each top edge, away from the frame centre, and returns the band width
/// per pixel of distance it found (0 when it found none).
///
/// A camera above the block sees each wall's plane from its top edge down to its bottom edge,
/// which perspective puts closer to the principal point: the band seen across a wall is
/// proportional to the wall's distance from that point along the wall's normal, `g`, and the
/// top edge is its side away from the point. When the band is dark enough to join the ridge
/// (a light table: the faces mirror the panel, a little darker), the run measured across each
/// wall widens linearly with `g`; the slope of that line, over the walls of the frame, is the
/// band per pixel of `g`, and the top edge lies half the band outward from the run's middle.
/// `centre` is the vanishing point of the walls' vertical faces (see [`vanishing_point`]).
pub fn correct_band_pull(
    lines: &mut [WallLine],
    keep: &[bool],
    centre: [f32; 2],
    reach: f32,
) -> f32 {
    /// Distance bins of the width-over-distance line: medians per bin, so the double walls
    /// (a third of the walls, twice as wide) do not move it.
    const BINS: usize = 8;
    /// Widths are counted in steps of 1/8 px up to 32 px, so the medians need no buffers.
    const STEPS: usize = 256;
    let mut counts = [[0u32; STEPS]; BINS];
    for (l, _) in lines.iter().zip(keep).filter(|(l, k)| **k && l.width > 0.0) {
        let g = l.offset_from(centre).abs();
        let bin = ((g / reach * BINS as f32) as usize).min(BINS - 1);
        counts[bin][((l.width * 8.0) as usize).min(STEPS - 1)] += 1;
    }
    // Weighted least squares on the bin medians.
    let mut points = [[0f32; 3]; BINS];
    let mut used = 0;
    for (b, hist) in counts.iter().enumerate() {
        let n: u32 = hist.iter().sum();
        if n < 5 {
            continue;
        }
        let median = (quantile(hist, 2) as f32 + 0.5) / 8.0;
        points[used] = [(b as f32 + 0.5) * reach / BINS as f32, median, n as f32];
        used += 1;
    }
    let points = &points[..used];
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0f32, 0f32, 0f32, 0f32, 0f32);
    for &[x, y, w] in points {
        sw += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
    }
    let var = sxx * sw - sx * sx;
    if used < 4 || var <= 0.0 {
        return 0.0;
    }
    let slope = (sxy * sw - sx * sy) / var;
    let intercept = (sy - slope * sx) / sw;
    let mean = sy / sw;
    let (mut explained, mut total) = (0f32, 0f32);
    for &[x, y, w] in points {
        total += w * (y - mean).powi(2);
        explained += w * (intercept + slope * x - mean).powi(2);
    }
    // A band is there when the widths follow the line (the drawn frames' spread of single
    // and double walls does not) and it reaches, at the far corner, at least 3 px and the
    // foil's own width: narrower ones are within the foils' own spread.
    let band_at_corner = slope * reach;
    if total <= 0.0 || explained < 0.7 * total || band_at_corner < intercept.max(3.0) {
        return 0.0;
    }
    for (l, _) in lines
        .iter_mut()
        .zip(keep)
        .filter(|(l, k)| **k && !l.shadow_step)
    {
        let g = l.offset_from(centre);
        let shift = l.mid_offset + 0.5 * slope * g.abs() * g.signum();
        l.move_along_normal(shift);
    }
    slope
}

/// The step of a histogram below which lies `1 / parts` of its count.
fn quantile(hist: &[u32], parts: u32) -> usize {
    let n: u32 = hist.iter().sum();
    let (mut seen, mut step) = (0u32, 0usize);
    while step + 1 < hist.len() && parts * (seen + hist[step]) < n {
        seen += hist[step];
        step += 1;
    }
    step
}

/// Moves the lines of the accepted walls (`keep`) outward, away from `centre`, by
/// the pull toward it that the frame's walls show, and returns the largest shift (0 when
/// there is no pull to correct).
///
/// Toward the borders a tall block shows each wall's inner face as a band beside its top
/// edge, on the side toward the principal point, widening with the wall's distance from that
/// point along its normal, `g`. Where the band is too faint or narrow to join the run (lit
/// from above, drawn backlit walls: [`correct_band_pull`] finds nothing there) it still
/// lifts the ridge's inner flank and pulls its centre inward, by the same amount in every
/// frame of a still block, so no average over frames removes it. The outer edge of the run
/// stays where the top edge is: its distance beyond the centre grows by the pull. Its median
/// over the single foils per band of `|g|`, less that of the central walls, is the pull at
/// that distance; every wall is moved out by it, interpolated. `centre` is the vanishing
/// point of the walls' vertical faces (see [`vanishing_point`]).
pub fn correct_face_pull(
    lines: &mut [WallLine],
    keep: &[bool],
    centre: [f32; 2],
    reach: f32,
) -> f32 {
    /// Distance bands of `|g|` over the half diagonal.
    const BINS: usize = 8;
    /// Outer-edge offsets are counted in steps of 1/32 px up to 8 px.
    const STEPS: usize = 256;
    /// Walls a band needs for its quantile to count.
    const MIN_WALLS: u32 = 30;
    let bin_of = |g: f32| ((g.abs() / reach * BINS as f32) as usize).min(BINS - 1);
    let mut counts = [[0u32; STEPS]; BINS];
    for (l, _) in lines
        .iter()
        .zip(keep)
        .filter(|(l, k)| **k && l.edge_offset != 0.0)
    {
        let g = l.offset_from(centre);
        let out = l.edge_offset * g.signum();
        counts[bin_of(g)][((out * 32.0).max(0.0) as usize).min(STEPS - 1)] += 1;
    }
    // The glued double walls' outer edges lie farther out than the single foils' (by a
    // foil's width and more), and their share changes from band to band (their normals all
    // share the ribbon's direction), so only the single foils are compared: those below
    // 1.4 times the low quartile of the central walls, whose edges no band has moved.
    let Some(central) = counts.iter().find(|h| h.iter().sum::<u32>() >= MIN_WALLS) else {
        return 0.0;
    };
    let split = ((1.4 * (quantile(central, 4) as f32 + 0.5)) as usize).min(STEPS);
    // (band centre |g|, the single foils' median outer edge) of the bands with enough walls.
    let mut curve = [[0f32; 2]; BINS];
    let mut used = 0;
    for (b, hist) in counts.iter().enumerate() {
        let singles = &hist[..split];
        if singles.iter().sum::<u32>() < MIN_WALLS {
            continue;
        }
        let q = (quantile(singles, 2) as f32 + 0.5) / 32.0;
        curve[used] = [(b as f32 + 0.5) * reach / BINS as f32, q];
        used += 1;
    }
    if used < 3 {
        return 0.0;
    }
    let curve = &curve[..used];
    let base = curve[0][1];
    // The pull at |g|: linear between the bands' centres, on along the last segment beyond
    // them, none inside the first; never inward.
    let pull = |g: f32| {
        let i = curve.partition_point(|c| c[0] < g).clamp(1, used - 1);
        let ([g0, q0], [g1, q1]) = (curve[i - 1], curve[i]);
        let q = q0 + (q1 - q0) * (g - g0) / (g1 - g0);
        if g <= curve[0][0] {
            0.0
        } else {
            (q - base).max(0.0)
        }
    };
    let mut largest = 0f32;
    for (l, _) in lines
        .iter_mut()
        .zip(keep)
        .filter(|(l, k)| **k && !l.shadow_step)
    {
        let g = l.offset_from(centre);
        let shift = pull(g.abs());
        largest = largest.max(shift);
        l.move_along_normal(shift * g.signum());
    }
    largest
}

/// Places every node at the least-squares intersection of the lines of its accepted walls
/// (`keep`), pulled weakly toward its skeleton position so a node with one wall, or two
/// parallel ones, lands on the projection of that position. Returns positions per node.
pub fn place_nodes(
    topo: &Topology,
    lines: &[WallLine],
    keep: &[bool],
    out: &mut Vec<[f64; 2]>,
    scratch: &mut FitScratch,
) {
    const PRIOR: f64 = 0.01;
    let n = topo.nodes.len();
    // Normal equations per node: [a11 a12 a22 b1 b2].
    let acc = &mut scratch.normals;
    acc.clear();
    acc.resize(n, [0f64; 5]);
    for (i, wall) in topo.walls.iter().enumerate() {
        if !keep[i] || !wall.alive {
            continue;
        }
        let l = &lines[i];
        let (nx, ny) = (-(l.uy as f64), l.ux as f64);
        let c = nx * l.cx as f64 + ny * l.cy as f64;
        for v in [wall.a, wall.b] {
            let a = &mut acc[v as usize];
            a[0] += nx * nx;
            a[1] += nx * ny;
            a[2] += ny * ny;
            a[3] += nx * c;
            a[4] += ny * c;
        }
    }
    out.clear();
    for (i, a) in acc.iter().enumerate() {
        let (x0, y0) = (topo.nodes[i].x as f64, topo.nodes[i].y as f64);
        let (a11, a12, a22) = (a[0] + PRIOR, a[1], a[2] + PRIOR);
        let (b1, b2) = (a[3] + PRIOR * x0, a[4] + PRIOR * y0);
        let det = a11 * a22 - a12 * a12;
        out.push([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_double_wall_profile_is_centred_between_its_foils() {
        // Two foils with a seam of one sample, the pair centred on sample 4.3.
        let profile = [
            10.0, 10.0, 50.0, 170.0, 120.0, 40.0, 150.0, 110.0, 10.0, 10.0,
        ];
        let (centre, height) = ridge_centre(&profile, 12.0, 2).unwrap();
        assert!((centre - 4.4).abs() < 0.3, "{centre}");
        assert_eq!(height, 160.0);
        // Without room for a seam only the brighter foil is the ridge.
        let (single, _) = ridge_centre(&profile, 12.0, 0).unwrap();
        assert!((single - 3.2).abs() < 0.3, "{single}");
    }

    #[test]
    fn a_flat_or_faint_profile_is_no_ridge() {
        assert!(ridge_centre(&[40.0; 7], 12.0, 2).is_none());
        assert!(ridge_centre(&[40.0, 42.0, 48.0, 44.0, 40.0], 12.0, 2).is_none());
    }

    #[test]
    fn a_node_with_one_wall_lands_on_the_line_and_an_l_at_its_corner() {
        use crate::recipe::graph::skel::{SkelNode, SkelWall, Topology};
        let mut topo = Topology::default();
        // A horizontal wall on y = 5.25 from node 0 to node 1, and a vertical wall on
        // x = 9.75 from node 1 to node 2; skeleton positions a pixel off.
        topo.nodes = vec![
            SkelNode { x: 1.0, y: 6.0 },
            SkelNode { x: 10.0, y: 6.0 },
            SkelNode { x: 10.0, y: 15.0 },
        ];
        let wall = |a, b| SkelWall {
            a,
            b,
            start: 0,
            len: 0,
            alive: true,
        };
        topo.walls = vec![wall(0, 1), wall(1, 2)];
        let line = |cx, cy, ux, uy| WallLine {
            cx,
            cy,
            ux,
            uy,
            contrast: 100.0,
            residual: 0.1,
            support: 1.0,
            width: 2.0,
            mid_offset: 0.0,
            ..WallLine::default()
        };
        let lines = [line(5.0, 5.25, 1.0, 0.0), line(9.75, 10.0, 0.0, 1.0)];
        let mut out = Vec::new();
        place_nodes(
            &topo,
            &lines,
            &[true, true],
            &mut out,
            &mut FitScratch::default(),
        );
        // The free ends are projected onto their walls' lines; the corner is the intersection.
        assert!(
            (out[0][0] - 1.0).abs() < 1e-3 && (out[0][1] - 5.25).abs() < 0.01,
            "{:?}",
            out[0]
        );
        assert!(
            (out[1][0] - 9.75).abs() < 0.01 && (out[1][1] - 5.25).abs() < 0.01,
            "{:?}",
            out[1]
        );
        assert!(
            (out[2][0] - 9.75).abs() < 0.01 && (out[2][1] - 15.0).abs() < 1e-3,
            "{:?}",
            out[2]
        );
    }
}
