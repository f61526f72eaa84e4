//! Drawing for the renderer on floating-point canvases: antialiased walls and wall faces
//! by analytic coverage, smooth random fields, Gaussian blur and sensor noise.
//!
//! Walls are drawn as capsules whose coverage of a pixel is the wall's band integrated over a
//! tent-shaped pixel footprint (width 2 px) across the centre line. The profile is symmetric
//! about the centre line, and because the tent's spectrum has double zeros at every integer
//! frequency, even the centroid of the *sampled* profile lies exactly on the centre line at
//! any sub-pixel position (a box footprint leaves errors of a few hundredths of a pixel). So
//! the truth needs no correction for antialiasing.

use super::rng::Rng;

/// A coverage/value pair per pixel. Shapes drawn into one layer are merged by keeping the
/// largest coverage (overlapping pieces of one wall do not add up), then the whole layer is
/// blended onto the canvas at once.
pub(crate) struct Layer {
    pub width: usize,
    pub height: usize,
    cov: Vec<f32>,
    val: Vec<f32>,
}

impl Layer {
    pub(crate) fn new(width: usize, height: usize) -> Layer {
        Layer {
            width,
            height,
            cov: vec![0.0; width * height],
            val: vec![0.0; width * height],
        }
    }

    /// Pixel ranges of a box, clipped to the layer; `None` when it misses the layer.
    fn clip(&self, lo: [f64; 2], hi: [f64; 2]) -> Option<(usize, usize, usize, usize)> {
        let x0 = lo[0].floor().max(0.0);
        let y0 = lo[1].floor().max(0.0);
        let x1 = hi[0].ceil().min(self.width as f64 - 1.0);
        let y1 = hi[1].ceil().min(self.height as f64 - 1.0);
        if x0 > x1 || y0 > y1 {
            return None;
        }
        Some((x0 as usize, y0 as usize, x1 as usize, y1 as usize))
    }

    fn splat(&mut self, i: usize, c: f32, v: f32) {
        if c > self.cov[i] {
            self.cov[i] = c;
            self.val[i] = v;
        }
    }

    /// A straight piece of wall from `a` to `b` (centre line) of full width `width`.
    pub(crate) fn capsule(&mut self, a: [f64; 2], b: [f64; 2], width: f64, value: f32) {
        let half = width / 2.0;
        let reach = half + 1.0;
        let lo = [a[0].min(b[0]) - reach, a[1].min(b[1]) - reach];
        let hi = [a[0].max(b[0]) + reach, a[1].max(b[1]) + reach];
        let Some((x0, y0, x1, y1)) = self.clip(lo, hi) else {
            return;
        };
        let d = [b[0] - a[0], b[1] - a[1]];
        let len2 = (d[0] * d[0] + d[1] * d[1]).max(1e-12);
        for y in y0..=y1 {
            let py = y as f64 - a[1];
            let row = y * self.width;
            for x in x0..=x1 {
                let px = x as f64 - a[0];
                let t = ((px * d[0] + py * d[1]) / len2).clamp(0.0, 1.0);
                let (ex, ey) = (px - t * d[0], py - t * d[1]);
                let dist2 = ex * ex + ey * ey;
                if dist2 >= reach * reach {
                    continue;
                }
                let d = dist2.sqrt();
                let c = tent_cdf(half - d) + tent_cdf(half + d) - 1.0;
                self.splat(row + x, c as f32, value);
            }
        }
    }

    /// The visible inner face of a wall: the band between its top edge `t0..t1` and its bottom
    /// edge `b0..b1`, shaded from `v_top` at the top to `v_bottom` at the bottom.
    pub(crate) fn face(
        &mut self,
        t0: [f64; 2],
        t1: [f64; 2],
        b0: [f64; 2],
        b1: [f64; 2],
        v_top: f32,
        v_bottom: f32,
    ) {
        // Signed distance to the line p→q, positive on the side of `inside`.
        let edge = |p: [f64; 2], q: [f64; 2], inside: [f64; 2]| {
            let n = [q[1] - p[1], p[0] - q[0]];
            let len = n[0].hypot(n[1]).max(1e-12);
            let mut n = [n[0] / len, n[1] / len];
            if (inside[0] - p[0]) * n[0] + (inside[1] - p[1]) * n[1] < 0.0 {
                n = [-n[0], -n[1]];
            }
            (n, n[0] * p[0] + n[1] * p[1])
        };
        let centre = [
            (t0[0] + t1[0] + b0[0] + b1[0]) / 4.0,
            (t0[1] + t1[1] + b0[1] + b1[1]) / 4.0,
        ];
        let top = edge(t0, t1, centre);
        let bottom = edge(b0, b1, centre);
        let side0 = edge(t0, b0, centre);
        let side1 = edge(t1, b1, centre);
        let lo = [
            t0[0].min(t1[0]).min(b0[0]).min(b1[0]) - 1.0,
            t0[1].min(t1[1]).min(b0[1]).min(b1[1]) - 1.0,
        ];
        let hi = [
            t0[0].max(t1[0]).max(b0[0]).max(b1[0]) + 1.0,
            t0[1].max(t1[1]).max(b0[1]).max(b1[1]) + 1.0,
        ];
        let Some((x0, y0, x1, y1)) = self.clip(lo, hi) else {
            return;
        };
        let dist = |e: &([f64; 2], f64), x: f64, y: f64| e.0[0] * x + e.0[1] * y - e.1;
        for y in y0..=y1 {
            let row = y * self.width;
            for x in x0..=x1 {
                let (fx, fy) = (x as f64, y as f64);
                let s_top = dist(&top, fx, fy);
                let s_bottom = dist(&bottom, fx, fy);
                let inside = s_top
                    .min(s_bottom)
                    .min(dist(&side0, fx, fy))
                    .min(dist(&side1, fx, fy));
                if inside <= -0.5 {
                    continue;
                }
                let c = (inside + 0.5).min(1.0) as f32;
                let depth = (s_top / (s_top + s_bottom).max(1e-9)).clamp(0.0, 1.0) as f32;
                self.splat(row + x, c, v_top + (v_bottom - v_top) * depth);
            }
        }
    }

    /// Multiplies the values by `1 + amount * field` (texture within the shapes).
    pub(crate) fn modulate(&mut self, field: &[f32], amount: f32) {
        for ((v, c), f) in self.val.iter_mut().zip(&self.cov).zip(field) {
            if *c > 0.0 {
                *v *= 1.0 + amount * f;
            }
        }
    }

    /// Blends the layer onto `canvas` and clears it for the next use.
    pub(crate) fn composite_onto(&mut self, canvas: &mut [f32]) {
        for ((p, c), v) in canvas.iter_mut().zip(&mut self.cov).zip(&mut self.val) {
            if *c > 0.0 {
                *p += (*v - *p) * *c;
                *c = 0.0;
            }
        }
    }
}

/// The integral of the unit tent `max(0, 1 - |t|)` from minus infinity to `x`.
fn tent_cdf(x: f64) -> f64 {
    if x <= -1.0 {
        0.0
    } else if x <= 0.0 {
        (x + 1.0) * (x + 1.0) / 2.0
    } else if x <= 1.0 {
        1.0 - (1.0 - x) * (1.0 - x) / 2.0
    } else {
        1.0
    }
}

/// Adds `amplitude` along two perpendicular families of 1 px lines, `spacing` apart and
/// turned by `angle`, covering the whole canvas (a printed grid on the table).
pub(crate) fn grid_lines(
    data: &mut [f32],
    width: usize,
    height: usize,
    spacing: f64,
    angle: f64,
    amplitude: f32,
) {
    let (s, c) = angle.sin_cos();
    // Distance to the nearest line of a family through the origin, with normal (nx, ny).
    let near = |v: f64| {
        let t = v / spacing;
        (t - t.round()).abs() * spacing
    };
    for y in 0..height {
        for x in 0..width {
            let (fx, fy) = (x as f64, y as f64);
            let d = near(c * fx + s * fy).min(near(-s * fx + c * fy));
            let cover = tent_cdf(0.5 - d) + tent_cdf(0.5 + d) - 1.0;
            if cover > 0.0 {
                data[y * width + x] += amplitude * cover as f32;
            }
        }
    }
}

/// Smooth random values (zero mean, unit-ish spread) on a grid of `cell` pixels, interpolated
/// with smoothstep weights: cheap low-frequency texture for light and background.
pub(crate) fn value_noise(width: usize, height: usize, cell: f64, rng: &mut Rng) -> Vec<f32> {
    let gw = (width as f64 / cell).ceil() as usize + 2;
    let gh = (height as f64 / cell).ceil() as usize + 2;
    let grid: Vec<f32> = (0..gw * gh).map(|_| rng.normal() as f32).collect();
    let mut out = vec![0.0f32; width * height];
    let smooth = |t: f64| (t * t * (3.0 - 2.0 * t)) as f32;
    for y in 0..height {
        let gy = y as f64 / cell;
        let iy = gy as usize;
        let wy = smooth(gy - iy as f64);
        for x in 0..width {
            let gx = x as f64 / cell;
            let ix = gx as usize;
            let wx = smooth(gx - ix as f64);
            let g = |i: usize, j: usize| grid[j * gw + i];
            let top = g(ix, iy) + (g(ix + 1, iy) - g(ix, iy)) * wx;
            let bottom = g(ix, iy + 1) + (g(ix + 1, iy + 1) - g(ix, iy + 1)) * wx;
            out[y * width + x] = top + (bottom - top) * wy;
        }
    }
    out
}

/// Separable Gaussian blur of standard deviation `sigma` pixels, edges clamped.
pub(crate) fn gaussian_blur(data: &mut [f32], width: usize, height: usize, sigma: f64) {
    if sigma < 0.05 {
        return;
    }
    let radius = (3.0 * sigma).ceil() as usize;
    let mut kernel: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let d = i as f64 - radius as f64;
            (-d * d / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= sum);
    let mut line = vec![0.0f32; width.max(height) + 2 * radius];
    // Rows.
    for y in 0..height {
        let row = &mut data[y * width..(y + 1) * width];
        for (i, l) in line[..width + 2 * radius].iter_mut().enumerate() {
            *l = row[i.saturating_sub(radius).min(width - 1)];
        }
        for (x, out) in row.iter_mut().enumerate() {
            *out = kernel
                .iter()
                .zip(&line[x..x + 2 * radius + 1])
                .map(|(k, v)| k * v)
                .sum();
        }
    }
    // Columns.
    for x in 0..width {
        for (i, l) in line[..height + 2 * radius].iter_mut().enumerate() {
            *l = data[i.saturating_sub(radius).min(height - 1) * width + x];
        }
        for y in 0..height {
            data[y * width + x] = kernel
                .iter()
                .zip(&line[y..y + 2 * radius + 1])
                .map(|(k, v)| k * v)
                .sum();
        }
    }
}

/// Linear motion blur over `length` pixels in direction `angle`: the mean of samples spaced
/// at most half a pixel along the path, bilinearly interpolated, edges clamped. Symmetric
/// about each pixel, so it widens walls without moving their centre lines.
pub(crate) fn motion_blur(data: &mut [f32], width: usize, height: usize, length: f64, angle: f64) {
    if length < 0.5 {
        return;
    }
    let taps = (2.0 * length).ceil() as usize + 1;
    let (dx, dy) = (angle.cos(), angle.sin());
    let offsets: Vec<(f64, f64)> = (0..taps)
        .map(|i| {
            let t = length * (i as f64 / (taps - 1) as f64 - 0.5);
            (t * dx, t * dy)
        })
        .collect();
    let source = data.to_vec();
    let at = |x: isize, y: isize| {
        let x = x.clamp(0, width as isize - 1) as usize;
        let y = y.clamp(0, height as isize - 1) as usize;
        source[y * width + x]
    };
    for y in 0..height {
        for x in 0..width {
            let mut sum = 0.0f32;
            for &(ox, oy) in &offsets {
                let (sx, sy) = (x as f64 + ox, y as f64 + oy);
                let (fx, fy) = (sx.floor(), sy.floor());
                let (wx, wy) = ((sx - fx) as f32, (sy - fy) as f32);
                let (ix, iy) = (fx as isize, fy as isize);
                let top = at(ix, iy) + (at(ix + 1, iy) - at(ix, iy)) * wx;
                let bottom = at(ix, iy + 1) + (at(ix + 1, iy + 1) - at(ix, iy + 1)) * wx;
                sum += top + (bottom - top) * wy;
            }
            data[y * width + x] = sum / taps as f32;
        }
    }
}

/// Read noise of `read_sigma` grey levels plus shot noise whose variance grows with the
/// signal (`shot` grey levels of variance per grey level).
pub(crate) fn sensor_noise(data: &mut [f32], read_sigma: f64, shot: f64, rng: &mut Rng) {
    for p in data.iter_mut() {
        let var = read_sigma * read_sigma + shot * f64::from(p.max(0.0));
        *p += (var.sqrt() * rng.normal()) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The coverage-weighted centroid across a wall must be its centre line, whatever the
    /// wall's sub-pixel position, width and direction.
    #[test]
    fn capsule_centre_line_is_the_coverage_centroid() {
        for (i, angle) in [0.0f64, 0.4, 1.1, 2.0].iter().enumerate() {
            let mut layer = Layer::new(64, 64);
            let (s, c) = angle.sin_cos();
            let centre = [31.3 + 0.17 * i as f64, 32.6 - 0.11 * i as f64];
            let a = [centre[0] - 40.0 * c, centre[1] - 40.0 * s];
            let b = [centre[0] + 40.0 * c, centre[1] + 40.0 * s];
            layer.capsule(a, b, 2.3 + 0.4 * i as f64, 1.0);
            // Signed distance of coverage mass from the line, over a window away from the ends.
            let (mut m0, mut m1) = (0.0, 0.0);
            for y in 16..48 {
                for x in 16..48 {
                    let w = f64::from(layer.cov[y * 64 + x]);
                    let d = -(x as f64 - centre[0]) * s + (y as f64 - centre[1]) * c;
                    m0 += w;
                    m1 += w * d;
                }
            }
            assert!(m0 > 30.0);
            assert!((m1 / m0).abs() < 0.002, "angle {angle}: offset {}", m1 / m0);
        }
    }

    #[test]
    fn motion_blur_smears_along_its_direction_only() {
        let mut d = vec![0.0f32; 21 * 21];
        d[10 * 21 + 10] = 1.0;
        motion_blur(&mut d, 21, 21, 4.0, 0.0);
        let sum: f32 = d.iter().sum();
        assert!((sum - 1.0).abs() < 1e-4);
        assert!(d[10 * 21 + 12] > 0.1 && d[10 * 21 + 8] > 0.1);
        assert_eq!(d[12 * 21 + 10], 0.0);
        assert!((d[10 * 21 + 12] - d[10 * 21 + 8]).abs() < 1e-6);
    }

    #[test]
    fn blur_keeps_mean_and_spreads_a_point() {
        let mut d = vec![0.0f32; 21 * 21];
        d[10 * 21 + 10] = 1.0;
        gaussian_blur(&mut d, 21, 21, 1.0);
        let sum: f32 = d.iter().sum();
        assert!((sum - 1.0).abs() < 1e-4);
        assert!(d[10 * 21 + 10] < 0.2 && d[10 * 21 + 11] > 0.05);
        assert!((d[10 * 21 + 11] - d[11 * 21 + 10]).abs() < 1e-6);
    }
}
