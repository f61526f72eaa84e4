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
    /// Share of the samples along the wall where a ridge was found.
    pub support: f32,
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
}

/// Reusable buffers of [`fit_walls`].
#[derive(Debug, Default)]
pub struct FitScratch {
    points: Vec<[f32; 3]>,
    profile: Vec<f32>,
}

/// Grey value with bilinear interpolation; `None` outside the image.
#[inline]
fn sample(img: &[u8], width: usize, height: usize, x: f32, y: f32) -> Option<f32> {
    if x < 0.0 || y < 0.0 || x > (width - 1) as f32 || y > (height - 1) as f32 {
        return None;
    }
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let p = |xx: usize, yy: usize| img[yy * width + xx] as f32;
    let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * fx;
    let bottom = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * fx;
    Some(top + (bottom - top) * fy)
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

/// Fits every wall of `topo` on the ridge of `gray` (`bright`: walls brighter than their
/// surroundings). `lines` gets one entry per wall.
pub fn fit_walls(
    gray: &image::GrayImage,
    bright: bool,
    topo: &Topology,
    p: &FitParams,
    lines: &mut Vec<WallLine>,
    scratch: &mut FitScratch,
) {
    let (width, height) = (gray.width() as usize, gray.height() as usize);
    let gray = gray.as_raw().as_slice();
    let FitScratch {
        points: scratch,
        profile,
    } = scratch;
    lines.clear();
    let step = 0.5f32;
    let half_steps = (p.half_width / step).ceil() as i32;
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
        let mut line = if scratch.len() >= 3 {
            fit_line(scratch)
        } else {
            None
        };
        if line.is_none() {
            let (dx, dy) = (b.x - a.x, b.y - a.y);
            let len = (dx * dx + dy * dy).sqrt().max(1e-6);
            line = Some((0.5 * (a.x + b.x), 0.5 * (a.y + b.y), dx / len, dy / len));
        }
        let (mut cx, mut cy, mut ux, mut uy) = line.unwrap();
        let mut result = WallLine::default();
        for _round in 0..2 {
            let ta = (a.x - cx) * ux + (a.y - cy) * uy;
            let tb = (b.x - cx) * ux + (b.y - cy) * uy;
            let (t0, t1) = (ta.min(tb), ta.max(tb));
            let (mut s0, mut s1) = (t0 + p.trim, t1 - p.trim);
            if s1 - s0 < 2.0 {
                // Short wall: sample its middle half.
                let mid = 0.5 * (t0 + t1);
                let quarter = 0.25 * (t1 - t0).max(2.0);
                s0 = mid - quarter;
                s1 = mid + quarter;
            }
            let (nx, ny) = (-uy, ux);
            scratch.clear();
            let (mut tried, mut contrast_sum) = (0usize, 0f32);
            let mut t = s0;
            while t <= s1 + 1e-3 {
                tried += 1;
                let (px, py) = (cx + t * ux, cy + t * uy);
                profile.clear();
                let mut inside = true;
                for k in -half_steps..=half_steps {
                    let o = k as f32 * step;
                    match sample(gray, width, height, px + o * nx, py + o * ny) {
                        Some(v) => profile.push(if bright { v } else { 255.0 - v }),
                        None => {
                            inside = false;
                            break;
                        }
                    }
                }
                t += 1.0;
                if !inside {
                    continue;
                }
                if let Some((off, c)) = ridge_centre(profile, step, half_steps, p.min_contrast) {
                    scratch.push([px + off * nx, py + off * ny, c]);
                    contrast_sum += c;
                }
            }
            if scratch.len() < 2 {
                result = WallLine {
                    cx,
                    cy,
                    ux,
                    uy,
                    contrast: 0.0,
                    residual: f32::INFINITY,
                    support: 0.0,
                };
                break;
            }
            if let Some((x, y, dx, dy)) = fit_line(scratch) {
                // Keep the direction of travel from a to b.
                let (dx, dy) = if dx * ux + dy * uy < 0.0 {
                    (-dx, -dy)
                } else {
                    (dx, dy)
                };
                cx = x;
                cy = y;
                ux = dx;
                uy = dy;
            }
            let (nx, ny) = (-uy, ux);
            let (mut r2, mut sw) = (0f32, 0f32);
            for q in scratch.iter() {
                let d = (q[0] - cx) * nx + (q[1] - cy) * ny;
                r2 += q[2] * d * d;
                sw += q[2];
            }
            result = WallLine {
                cx,
                cy,
                ux,
                uy,
                contrast: contrast_sum / scratch.len() as f32,
                residual: (r2 / sw.max(1e-6)).sqrt(),
                support: scratch.len() as f32 / tried.max(1) as f32,
            };
        }
        lines.push(result);
    }
}

/// Sub-pixel centre of the ridge in a profile sampled every `step` pixels from
/// `-half_steps·step` to `+half_steps·step`: the centroid of the contiguous part around the
/// peak that lies above half the peak's height, so a neighbouring wall face or a fainter
/// parallel edge does not pull it. Returns the offset and the peak's height.
fn ridge_centre(
    profile: &[f32],
    step: f32,
    half_steps: i32,
    min_contrast: f32,
) -> Option<(f32, f32)> {
    let (mut peak_i, mut peak, mut low) = (0usize, f32::MIN, f32::MAX);
    for (i, &v) in profile.iter().enumerate() {
        if v > peak {
            peak = v;
            peak_i = i;
        }
        low = low.min(v);
    }
    // Both sides must fall: a peak at the end of the profile is another structure's flank.
    if peak_i == 0 || peak_i == profile.len() - 1 {
        return None;
    }
    let left_low = profile[..peak_i].iter().cloned().fold(f32::MAX, f32::min);
    let right_low = profile[peak_i + 1..]
        .iter()
        .cloned()
        .fold(f32::MAX, f32::min);
    let base = left_low.max(right_low);
    let height = peak - base;
    if height < min_contrast {
        return None;
    }
    let half = base + 0.5 * height;
    let (mut i0, mut i1) = (peak_i, peak_i);
    // A glued double wall shows two foils with a dark seam: runs above half height separated
    // by a dip of at most `max_dip` samples belong to one wall.
    let max_dip = (1.5 / step) as usize;
    loop {
        while i0 > 0 && profile[i0 - 1] > half {
            i0 -= 1;
        }
        let mut j = i0;
        while j > 0 && i0 - j < max_dip && profile[j - 1] <= half {
            j -= 1;
        }
        if j > 0 && j < i0 && profile[j - 1] > half {
            i0 = j - 1;
        } else {
            break;
        }
    }
    loop {
        while i1 + 1 < profile.len() && profile[i1 + 1] > half {
            i1 += 1;
        }
        let mut j = i1;
        while j + 1 < profile.len() && j - i1 < max_dip && profile[j + 1] <= half {
            j += 1;
        }
        if j + 1 < profile.len() && j > i1 && profile[j + 1] > half {
            i1 = j + 1;
        } else {
            break;
        }
    }
    let (mut sw, mut so) = (0f32, 0f32);
    for (i, &v) in profile.iter().enumerate().take(i1 + 1).skip(i0) {
        let w = (v - half).max(0.0);
        sw += w;
        so += w * (i as i32 - half_steps) as f32 * step;
    }
    let _ = low;
    Some((so / sw.max(1e-6), height))
}

/// Places every node at the least-squares intersection of the lines of its accepted walls
/// (`keep`), pulled weakly toward its skeleton position so a node with one wall, or two
/// parallel ones, lands on the projection of that position. Returns positions per node.
pub fn place_nodes(topo: &Topology, lines: &[WallLine], keep: &[bool], out: &mut Vec<[f64; 2]>) {
    const PRIOR: f64 = 0.01;
    let n = topo.nodes.len();
    // Normal equations per node: [a11 a12 a22 b1 b2].
    let mut acc = vec![[0f64; 5]; n];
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
