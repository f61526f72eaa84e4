//! Chessboard inner corners in a grey image: saddle-point candidates, sub-pixel refinement
//! and the grid that labels them. Boards cut by the image border are kept: for the lens and
//! its distortion a view only needs corners labelled consistently among themselves (each
//! view has its own pose, which absorbs where the labels start); only the table view needs
//! the whole board, to fix the origin.
//!
//! 1. Candidates: the determinant of the Hessian of the smoothed image is strongly negative at
//!    a chessboard's X-junctions; its local minima are the candidates.
//! 2. Sub-pixel: at the true corner every image gradient in a window is orthogonal to the
//!    vector from the corner to where it is measured, so the corner solves a 2×2 least-squares
//!    system (the method of OpenCV's `cornerSubPix`), iterated as the window recentres.
//! 3. A candidate is an X-corner only if a circle around it crosses four light/dark
//!    boundaries (an L-corner at the board's outer edge crosses two).
//! 4. The grid grows from the candidate nearest the middle along its two neighbour
//!    directions, predicting each next corner from the two before it. The directions are
//!    neighbours joined to it by a square's edge, not through a square's middle: under a
//!    steep tilt a diagonal neighbour can look more like an axis than the axis does.

use image::GrayImage;
use std::collections::HashMap;

/// One found corner: its grid label (i along the first grid direction, j along the second,
/// both ≥ 0, handedness as the image's) and its pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridCorner {
    pub i: i32,
    pub j: i32,
    pub px: [f64; 2],
}

/// The corners found in one view, and the grid's extent in corners.
#[derive(Debug, Clone, PartialEq)]
pub struct FoundGrid {
    pub corners: Vec<GridCorner>,
    pub cols: i32,
    pub rows: i32,
}

/// Smoothing before the Hessian, pixels: X-junctions of squares from ~10 px up respond.
const HESSIAN_SIGMA: f64 = 1.5;
/// Half-size of the sub-pixel window while candidates are sought, pixels.
const SUBPIX_RADIUS: i32 = 5;
/// Once the grid is known, each corner is refined again in a window of this fraction of the
/// distance to its nearest grid neighbour (within the limits below): only the four edges
/// through the corner reach that far, and a window of 2 × 0.4 squares averages 3–5 times
/// the gradients of the small one, as OpenCV's usual 11 (half-size) window on large squares.
const GRID_WINDOW_FRACTION: f64 = 0.4;
const MAX_SUBPIX_RADIUS: i32 = 15;
/// Radius of the X-corner test circle, pixels.
const RING_RADIUS: f64 = 4.0;

/// Finds the chessboard grid in `image`; `None` when fewer than four corners form a grid.
///
/// ```no_run
/// use image::{GrayImage, Luma};
/// // 3 × 3 squares of 12 pixels: 2 × 2 inner corners at 12 - 0.5 and 24 - 0.5.
/// let img = GrayImage::from_fn(48, 48, |x, y| {
///     let (sx, sy) = (x.saturating_sub(6) / 12, y.saturating_sub(6) / 12);
///     let inside = (6..42).contains(&x) && (6..42).contains(&y);
///     Luma([if inside && (sx + sy) % 2 == 0 { 20 } else { 220 }])
/// });
/// let grid = honeycombd::calib::corners::find_grid(&img).unwrap();
/// assert_eq!((grid.cols, grid.rows), (2, 2));
/// let c = grid.corners.iter().find(|c| (c.i, c.j) == (0, 0)).unwrap();
/// assert!((c.px[0] - 17.5).abs() < 0.05 && (c.px[1] - 17.5).abs() < 0.05, "{c:?}");
/// ```
pub fn find_grid(image: &GrayImage) -> Option<FoundGrid> {
    let (w, h) = (image.width() as usize, image.height() as usize);
    let raw: Vec<f32> = image.as_raw().iter().map(|&v| f32::from(v)).collect();
    let smooth = blur(&raw, w, h, HESSIAN_SIGMA);
    let fine = blur(&raw, w, h, 0.7);
    let candidates: Vec<[f64; 2]> = saddle_candidates(&smooth, w, h)
        .into_iter()
        .filter_map(|p| refine(&fine, w, h, p, SUBPIX_RADIUS))
        .filter(|&p| is_x_corner(&fine, w, h, p))
        .collect();
    let candidates = dedupe(candidates, 2.0);
    let mut grid = grow_grid(&candidates, |p, q| edge_contrast(&fine, w, h, p, q))?;
    refine_in_grid_windows(&mut grid, &fine, w, h);
    Some(grid)
}

/// Refines every grid corner again in a window sized by its grid neighbours (see
/// [`GRID_WINDOW_FRACTION`]); a corner whose larger window does not converge near the first
/// answer keeps that answer.
fn refine_in_grid_windows(grid: &mut FoundGrid, d: &[f32], w: usize, h: usize) {
    let at: HashMap<(i32, i32), [f64; 2]> =
        grid.corners.iter().map(|c| ((c.i, c.j), c.px)).collect();
    for c in &mut grid.corners {
        let spacing = [(1, 0), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .filter_map(|(di, dj)| at.get(&(c.i + di, c.j + dj)))
            .map(|q| (q[0] - c.px[0]).hypot(q[1] - c.px[1]))
            .fold(f64::INFINITY, f64::min);
        if !spacing.is_finite() {
            continue;
        }
        let radius = ((GRID_WINDOW_FRACTION * spacing) as i32).min(MAX_SUBPIX_RADIUS);
        if radius <= SUBPIX_RADIUS {
            continue;
        }
        if let Some(p) = refine(d, w, h, c.px, radius) {
            if (p[0] - c.px[0]).hypot(p[1] - c.px[1]) < 1.0 {
                c.px = p;
            }
        }
    }
}

/// Separable Gaussian blur, edges clamped.
fn blur(data: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let sum: f32 = k.iter().sum();
    let k: Vec<f32> = k.iter().map(|v| v / sum).collect();
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = (-r..=r)
                .map(|i| {
                    let xx = (x as isize + i).clamp(0, w as isize - 1) as usize;
                    k[(i + r) as usize] * data[y * w + xx]
                })
                .sum();
        }
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = (-r..=r)
                .map(|i| {
                    let yy = (y as isize + i).clamp(0, h as isize - 1) as usize;
                    k[(i + r) as usize] * tmp[yy * w + x]
                })
                .sum();
        }
    }
    out
}

/// Local minima of the Hessian determinant below a fraction of the strongest one.
fn saddle_candidates(s: &[f32], w: usize, h: usize) -> Vec<[f64; 2]> {
    let mut det = vec![0f32; w * h];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            let i = y * w + x;
            let ixx = s[i + 1] - 2.0 * s[i] + s[i - 1];
            let iyy = s[i + w] - 2.0 * s[i] + s[i - w];
            let ixy = (s[i + w + 1] - s[i + w - 1] - s[i - w + 1] + s[i - w - 1]) / 4.0;
            det[i] = ixx * iyy - ixy * ixy;
        }
    }
    let strongest = det.iter().fold(0f32, |m, &v| m.min(v));
    let threshold = 0.05 * strongest;
    let r = 3usize;
    let mut out = Vec::new();
    for y in r..h.saturating_sub(r) {
        for x in r..w.saturating_sub(r) {
            let v = det[y * w + x];
            if v >= threshold {
                continue;
            }
            let is_min = (y - r..=y + r)
                .all(|yy| (x - r..=x + r).all(|xx| det[yy * w + xx] >= v || (xx, yy) == (x, y)));
            if is_min {
                out.push([x as f64, y as f64]);
            }
        }
    }
    out
}

fn sample(d: &[f32], w: usize, h: usize, x: f64, y: f64) -> f64 {
    let x = x.clamp(0.0, w as f64 - 1.001);
    let y = y.clamp(0.0, h as f64 - 1.001);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let at = |xx: usize, yy: usize| f64::from(d[yy * w + xx]);
    (at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx) * (1.0 - fy)
        + (at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx) * fy
}

/// The gradient-orthogonality corner near `p`; `None` when it wanders off or degenerates.
fn refine(d: &[f32], w: usize, h: usize, start: [f64; 2], r: i32) -> Option<[f64; 2]> {
    let mut q = start;
    for _ in 0..20 {
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (q[0] + f64::from(dx), q[1] + f64::from(dy));
                if x < 1.0 || y < 1.0 || x > w as f64 - 2.0 || y > h as f64 - 2.0 {
                    continue;
                }
                let gx = (sample(d, w, h, x + 1.0, y) - sample(d, w, h, x - 1.0, y)) / 2.0;
                let gy = (sample(d, w, h, x, y + 1.0) - sample(d, w, h, x, y - 1.0)) / 2.0;
                // Gaussian weight as in cornerSubPix: the window's middle counts most.
                let wt = (-(f64::from(dx * dx + dy * dy)) / (f64::from(r * r) / 2.0)).exp();
                let (gxx, gxy, gyy) = (wt * gx * gx, wt * gx * gy, wt * gy * gy);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * x + gxy * y;
                by += gxy * x + gyy * y;
            }
        }
        let det = a * c - b * b;
        if det.abs() < 1e-9 * (a * c).max(1e-30) || det == 0.0 {
            return None;
        }
        let next = [(c * bx - b * by) / det, (a * by - b * bx) / det];
        let moved = (next[0] - q[0]).hypot(next[1] - q[1]);
        q = next;
        if (q[0] - start[0]).hypot(q[1] - start[1]) > f64::from(r) {
            return None;
        }
        if moved < 1e-4 {
            break;
        }
    }
    Some(q)
}

/// Four light/dark crossings on a circle around `p`.
fn is_x_corner(d: &[f32], w: usize, h: usize, p: [f64; 2]) -> bool {
    const N: usize = 32;
    let ring: Vec<f64> = (0..N)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / N as f64;
            sample(
                d,
                w,
                h,
                p[0] + RING_RADIUS * a.cos(),
                p[1] + RING_RADIUS * a.sin(),
            )
        })
        .collect();
    let (lo, hi) = ring
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    if hi - lo < 20.0 {
        return false;
    }
    let mid = (lo + hi) / 2.0;
    let crossings = (0..N)
        .filter(|&k| (ring[k] > mid) != (ring[(k + 1) % N] > mid))
        .count();
    crossings == 4
}

/// Merges candidates closer than `min_dist` (two minima that refined to one corner).
fn dedupe(points: Vec<[f64; 2]>, min_dist: f64) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = Vec::new();
    for p in points {
        if out
            .iter()
            .all(|q| (q[0] - p[0]).hypot(q[1] - p[1]) >= min_dist)
        {
            out.push(p);
        }
    }
    out
}

fn nearest(points: &[[f64; 2]], at: [f64; 2], used: &[bool], within: f64) -> Option<usize> {
    points
        .iter()
        .enumerate()
        .filter(|(k, _)| !used[*k])
        .map(|(k, p)| (k, (p[0] - at[0]).hypot(p[1] - at[1])))
        .filter(|&(_, d)| d < within)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(k, _)| k)
}

/// How differently the two sides of the segment from `p` to `q` are lit, at its middle, a
/// quarter of its length to either side: two neighbours along a grid axis are joined by the
/// edge between a dark and a light square (the full contrast), two diagonal neighbours by
/// the middle of one square (none).
fn edge_contrast(d: &[f32], w: usize, h: usize, p: [f64; 2], q: [f64; 2]) -> f64 {
    let (mx, my) = ((p[0] + q[0]) / 2.0, (p[1] + q[1]) / 2.0);
    let (nx, ny) = (-(q[1] - p[1]) / 4.0, (q[0] - p[0]) / 4.0);
    (sample(d, w, h, mx + nx, my + ny) - sample(d, w, h, mx - nx, my - ny)).abs()
}

/// Labels the candidates as a grid grown from the one nearest their middle; `contrast(p, q)`
/// tells grid neighbours from diagonal ones ([`edge_contrast`]).
fn grow_grid(
    points: &[[f64; 2]],
    contrast: impl Fn([f64; 2], [f64; 2]) -> f64,
) -> Option<FoundGrid> {
    if points.len() < 4 {
        return None;
    }
    let n = points.len() as f64;
    let mid = points
        .iter()
        .fold([0.0, 0.0], |m, p| [m[0] + p[0] / n, m[1] + p[1] / n]);
    let mut seeds: Vec<usize> = (0..points.len()).collect();
    let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    seeds.sort_by(|&a, &b| dist(points[a], mid).total_cmp(&dist(points[b], mid)));
    // A seed on a false candidate grows nothing, and one whose true neighbour is missing
    // takes a diagonal for an axis: its labels are sheared, a lattice just as regular but
    // with an extent far beyond its corner count. Try a few seeds and keep the grid that is
    // large and fills its extent.
    seeds
        .into_iter()
        .take(8)
        .filter_map(|s| grow_from(points, s, &contrast))
        .max_by_key(|g| 2 * g.corners.len() as i64 - i64::from(g.cols * g.rows))
}

fn grow_from(
    points: &[[f64; 2]],
    seed: usize,
    contrast: &impl Fn([f64; 2], [f64; 2]) -> f64,
) -> Option<FoundGrid> {
    let s = points[seed];
    let mut others: Vec<(usize, [f64; 2], f64)> = points
        .iter()
        .enumerate()
        .filter(|(k, _)| *k != seed)
        .map(|(k, p)| {
            (
                k,
                [p[0] - s[0], p[1] - s[1]],
                (p[0] - s[0]).hypot(p[1] - s[1]),
            )
        })
        .collect();
    others.sort_by(|a, b| a.2.total_cmp(&b.2));
    // The grid's directions: of the eight nearest neighbours, those joined to the seed by
    // a square's edge (under a steep tilt a diagonal neighbour can be nearer, or more nearly
    // perpendicular to the first axis, than the second axis's neighbour: only the squares'
    // colours tell them apart). The first axis is the nearest of them, the second the one
    // most nearly perpendicular to it.
    let near: Vec<(usize, [f64; 2], f64, f64)> = others
        .iter()
        .take(8)
        .map(|&(k, v, l)| (k, v, l, contrast(s, points[k])))
        .collect();
    let strongest = near.iter().map(|n| n.3).fold(0.0, f64::max);
    let along_edges: Vec<&(usize, [f64; 2], f64, f64)> =
        near.iter().filter(|n| n.3 >= 0.5 * strongest).collect();
    let &&(_, a, la, _) = along_edges.first()?;
    let cos = |v: [f64; 2], l: f64| ((v[0] * a[0] + v[1] * a[1]) / (l * la)).abs();
    let &&(_, b, _, _) = along_edges
        .iter()
        .skip(1)
        .filter(|(_, v, l, _)| cos(*v, *l) < 0.9 && *l < 2.5 * la)
        .min_by(|x, y| cos(x.1, x.2).total_cmp(&cos(y.1, y.2)))?;
    // Handedness as the image's: a × b > 0 (x right, y down).
    let b = if a[0] * b[1] - a[1] * b[0] > 0.0 {
        b
    } else {
        [-b[0], -b[1]]
    };
    let mut used = vec![false; points.len()];
    let mut grid: HashMap<(i32, i32), usize> = HashMap::new();
    grid.insert((0, 0), seed);
    used[seed] = true;
    let mut queue = vec![(0, 0)];
    let tolerance = 0.3;
    while let Some((i, j)) = queue.pop() {
        let p = points[grid[&(i, j)]];
        for (di, dj) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
            let key = (i + di, j + dj);
            if grid.contains_key(&key) {
                continue;
            }
            // Step from the corner behind this one, else from a neighbouring row or column,
            // else the seed's own step.
            let behind = grid.get(&(i - di, j - dj)).map(|&k| points[k]);
            let side = [(dj, di), (-dj, -di)].iter().find_map(|&(oi, oj)| {
                let a = grid.get(&(i + oi, j + oj))?;
                let b = grid.get(&(i + oi + di, j + oj + dj))?;
                Some([points[*b][0] - points[*a][0], points[*b][1] - points[*a][1]])
            });
            let step = match (behind, side) {
                (Some(q), _) => [p[0] - q[0], p[1] - q[1]],
                (None, Some(v)) => v,
                (None, None) => {
                    let v = if di != 0 { a } else { b };
                    let sign = f64::from(di + dj);
                    [sign * v[0], sign * v[1]]
                }
            };
            let predicted = [p[0] + step[0], p[1] + step[1]];
            let len = step[0].hypot(step[1]);
            if let Some(k) = nearest(points, predicted, &used, tolerance * len) {
                used[k] = true;
                grid.insert(key, k);
                queue.push(key);
            }
        }
    }
    if grid.len() < 4 {
        return None;
    }
    let imin = grid.keys().map(|k| k.0).min()?;
    let jmin = grid.keys().map(|k| k.1).min()?;
    let imax = grid.keys().map(|k| k.0).max()?;
    let jmax = grid.keys().map(|k| k.1).max()?;
    let mut corners: Vec<GridCorner> = grid
        .iter()
        .map(|(&(i, j), &k)| GridCorner {
            i: i - imin,
            j: j - jmin,
            px: points[k],
        })
        .collect();
    corners.sort_by_key(|c| (c.j, c.i));
    Some(FoundGrid {
        corners,
        cols: imax - imin + 1,
        rows: jmax - jmin + 1,
    })
}

impl FoundGrid {
    /// The labelling of a whole `cols` × `rows` board with the board's origin: i along the
    /// side with `cols` corners, turned (by a half or quarter turn, never mirrored) so that
    /// the board's x axis points as nearly along the image's +x as the board allows. `None`
    /// when this grid is not the whole board.
    pub fn as_whole_board(&self, cols: i32, rows: i32) -> Option<FoundGrid> {
        if self.corners.len() != (cols * rows) as usize {
            return None;
        }
        let (c, r) = (self.cols, self.rows);
        // The four proper turns of the labels (quarter turns k = 0..4, never a mirror).
        let turn = |k: u8, i: i32, j: i32| match k {
            0 => (i, j),
            1 => (r - 1 - j, i),
            2 => (c - 1 - i, r - 1 - j),
            _ => (j, c - 1 - i),
        };
        (0u8..4)
            .map(|k| (k, if k % 2 == 0 { (c, r) } else { (r, c) }))
            .filter(|&(_, size)| size == (cols, rows))
            .map(|(k, (tc, tr))| {
                let mut corners: Vec<GridCorner> = self
                    .corners
                    .iter()
                    .map(|g| {
                        let (i, j) = turn(k, g.i, g.j);
                        GridCorner { i, j, px: g.px }
                    })
                    .collect();
                corners.sort_by_key(|g| (g.j, g.i));
                FoundGrid {
                    corners,
                    cols: tc,
                    rows: tr,
                }
            })
            .max_by(|a, b| a.x_axis_alignment().total_cmp(&b.x_axis_alignment()))
    }

    /// Cosine between the image's +x and the direction from corner (0, 0) to (1, 0).
    fn x_axis_alignment(&self) -> f64 {
        let at = |i, j| self.corners.iter().find(|g| (g.i, g.j) == (i, j));
        match (at(0, 0), at(1, 0)) {
            (Some(a), Some(b)) => {
                let (dx, dy) = (b.px[0] - a.px[0], b.px[1] - a.px[1]);
                dx / dx.hypot(dy)
            }
            _ => -2.0,
        }
    }
}
