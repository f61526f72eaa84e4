//! The progressive probabilistic Hough transform (Matas, Galambos & Kittler 2000) returning
//! line segments, behaving like OpenCV's `HoughLinesP`: foreground pixels are visited in random
//! order (a seeded PRNG, so results repeat), each votes in a (θ, ρ) accumulator; when a bin
//! reaches the threshold the line through the pixel is walked both ways, bridging gaps of up to
//! `max_line_gap` pixels, the walked pixels are taken out of the image (and, for a kept line,
//! their votes out of the accumulator), and the segment is kept when it spans at least
//! `min_line_length` pixels in x or y. Like OpenCV, a kept line removes the votes of all its
//! pixels, also of those that had not voted yet, so a collinear piece beyond a gap larger
//! than `max_line_gap` is often left without enough votes: faithful to the reference, on
//! purpose.
//!
//! imageproc only has the standard transform, which returns infinite lines.

use super::binary::BitImage;
use crate::config::{check_range, Invalid};
use crate::detection::Segment;
use serde::{Deserialize, Serialize};

/// Parameters, named and meant as in `cv2.HoughLinesP(img, rho, theta, threshold,
/// minLineLength, maxLineGap)` (with θ in degrees).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HoughParams {
    /// Distance resolution of the accumulator, pixels.
    pub rho: f64,
    /// Angle resolution of the accumulator, degrees.
    pub theta_deg: f64,
    /// Votes a bin needs before its line is walked.
    pub threshold: u32,
    /// Shortest segment kept, pixels (its extent in x or in y).
    pub min_line_length: u32,
    /// Longest run of background pixels bridged within one segment.
    pub max_line_gap: u32,
}

impl Default for HoughParams {
    fn default() -> Self {
        HoughParams {
            rho: 1.0,
            theta_deg: 1.0,
            threshold: 12,
            min_line_length: 4,
            max_line_gap: 6,
        }
    }
}

impl HoughParams {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("rho", self.rho, 0.1, 100.0)?;
        check_range("theta_deg", self.theta_deg, 0.05, 45.0)?;
        check_range("threshold", self.threshold, 1, 100_000)?;
        check_range("min_line_length", self.min_line_length, 0, 100_000)?;
        check_range("max_line_gap", self.max_line_gap, 0, 10_000)?;
        Ok(())
    }
}

/// Fixed-point shift of the walk (as in OpenCV) and of the integer trig tables.
const SHIFT: u32 = 16;

/// The transform with its reusable buffers: accumulator, pixel list, trig tables and mask.
#[derive(Debug, Default, Clone)]
pub struct Hough {
    accumulator: Vec<i32>,
    points: Vec<(u32, u32)>,
    /// Per angle: (cos/ρ, sin/ρ) in `SHIFT` fixed point, and the float values for the walk.
    trig: Vec<(i64, i64)>,
    trig_f: Vec<(f64, f64)>,
    table_for: Option<(u64, u64, u32, u32)>,
    mask: BitImage,
}

/// A small, fast PRNG (SplitMix64) with a fixed seed, so that a frame always gives the same
/// segments.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0) by multiply-shift.
    fn below(&mut self, n: usize) -> usize {
        (((self.next() >> 32) * n as u64) >> 32) as usize
    }
}

impl Hough {
    pub fn new() -> Hough {
        Hough::default()
    }

    /// Sizes the accumulator (zeroed) and the trig tables; returns the number of ρ bins.
    fn prepare(&mut self, width: u32, height: u32, p: &HoughParams) -> usize {
        let theta = p.theta_deg.to_radians();
        let numangle = ((std::f64::consts::PI / theta).round() as usize).max(1);
        let numrho = (((width + height) as f64 * 2.0 + 1.0) / p.rho).round() as usize;
        let key = (p.rho.to_bits(), p.theta_deg.to_bits(), width, height);
        if self.table_for != Some(key) {
            let irho = 1.0 / p.rho;
            self.trig_f = (0..numangle)
                .map(|n| {
                    let a = n as f64 * theta;
                    (a.cos() * irho, a.sin() * irho)
                })
                .collect();
            self.trig = self
                .trig_f
                .iter()
                .map(|&(c, s)| {
                    let scale = (1u64 << SHIFT) as f64;
                    ((c * scale).round() as i64, (s * scale).round() as i64)
                })
                .collect();
            self.table_for = Some(key);
        }
        self.accumulator.clear();
        self.accumulator.resize(numangle * numrho, 0);
        numrho
    }

    /// Finds line segments among the foreground pixels of `img`, replacing the contents of
    /// `out`. Segment end points are pixel centres (integer coordinates).
    ///
    /// ```
    /// use imageproc::gray_image;
    /// use honeycombd::vision::{binary::BitImage, hough::{Hough, HoughParams}};
    /// let img = BitImage::from_gray(&gray_image!(
    ///     0,   0,   0,   0,   0,   0,   0,   0;
    ///     0, 255, 255, 255, 255, 255, 255,   0;
    ///     0,   0,   0,   0,   0,   0,   0,   0));
    /// let params = HoughParams { threshold: 4, min_line_length: 4, max_line_gap: 1, ..HoughParams::default() };
    /// let mut segments = Vec::new();
    /// Hough::new().segments(&img, &params, &mut segments);
    /// assert_eq!(segments.len(), 1);
    /// let s = segments[0];
    /// assert_eq!((s.x1.min(s.x2), s.x1.max(s.x2), s.y1, s.y2), (1.0, 6.0, 1.0, 1.0));
    /// ```
    pub fn segments(&mut self, img: &BitImage, p: &HoughParams, out: &mut Vec<Segment>) {
        out.clear();
        let (width, height) = img.dimensions();
        if width == 0 || height == 0 {
            return;
        }
        let numrho = self.prepare(width, height, p);
        let centre = ((numrho - 1) / 2) as i64;
        let half = 1i64 << (SHIFT - 1);
        self.mask.copy_from(img);
        self.points.clear();
        self.points.extend(img.ones());
        let mut rng = SplitMix(0x5EED_0FC0_FFEE);
        let threshold = p.threshold as i32;
        let gap_limit = p.max_line_gap as i64;
        let min_len = p.min_line_length as i64;
        let (w, h) = (width as i64, height as i64);

        let mut count = self.points.len();
        while count > 0 {
            let idx = rng.below(count);
            let (px, py) = self.points[idx];
            self.points[idx] = self.points[count - 1];
            count -= 1;
            // A pixel already walked over by an earlier line has left the image.
            if !self.mask.get(px, py) {
                continue;
            }
            let (x, y) = (px as i64, py as i64);
            let mut best = threshold - 1;
            let mut best_n = usize::MAX;
            for (n, (row, &(c, s))) in self
                .accumulator
                .chunks_exact_mut(numrho)
                .zip(&self.trig)
                .enumerate()
            {
                let r = ((x * c + y * s + half) >> SHIFT) + centre;
                let votes = &mut row[r as usize];
                *votes += 1;
                if *votes > best {
                    best = *votes;
                    best_n = n;
                }
            }
            if best_n == usize::MAX {
                continue;
            }

            // Walk along the line direction (−sin, cos) in fixed point, stepping one pixel in
            // the dominant axis.
            let (cos, sin) = self.trig_f[best_n];
            let (a, b) = (-sin, cos);
            let x_major = a.abs() > b.abs();
            let (x0, y0, dx0, dy0) = if x_major {
                let dy = (b * (1i64 << SHIFT) as f64 / a.abs()).round() as i64;
                (x, (y << SHIFT) + half, if a > 0.0 { 1 } else { -1 }, dy)
            } else {
                let dx = (a * (1i64 << SHIFT) as f64 / b.abs()).round() as i64;
                ((x << SHIFT) + half, y, dx, if b > 0.0 { 1 } else { -1 })
            };
            let pixel = |fx: i64, fy: i64| {
                if x_major {
                    (fx, fy >> SHIFT)
                } else {
                    (fx >> SHIFT, fy)
                }
            };
            let mut ends = [(x, y); 2];
            for (k, end) in ends.iter_mut().enumerate() {
                let (dx, dy) = if k == 0 { (dx0, dy0) } else { (-dx0, -dy0) };
                let (mut fx, mut fy) = (x0, y0);
                let mut gap = 0;
                loop {
                    let (jx, iy) = pixel(fx, fy);
                    if jx < 0 || jx >= w || iy < 0 || iy >= h {
                        break;
                    }
                    if self.mask.get(jx as u32, iy as u32) {
                        gap = 0;
                        *end = (jx, iy);
                    } else {
                        gap += 1;
                        if gap > gap_limit {
                            break;
                        }
                    }
                    fx += dx;
                    fy += dy;
                }
            }
            let good = (ends[1].0 - ends[0].0).abs() >= min_len
                || (ends[1].1 - ends[0].1).abs() >= min_len;

            // Take the walked pixels out of the image; for a kept line also their votes.
            for (k, &end) in ends.iter().enumerate() {
                let (dx, dy) = if k == 0 { (dx0, dy0) } else { (-dx0, -dy0) };
                let (mut fx, mut fy) = (x0, y0);
                loop {
                    let (jx, iy) = pixel(fx, fy);
                    if jx < 0 || jx >= w || iy < 0 || iy >= h {
                        break;
                    }
                    if self.mask.get(jx as u32, iy as u32) {
                        if good {
                            for (row, &(c, s)) in
                                self.accumulator.chunks_exact_mut(numrho).zip(&self.trig)
                            {
                                let r = ((jx * c + iy * s + half) >> SHIFT) + centre;
                                row[r as usize] -= 1;
                            }
                        }
                        self.mask.set(jx as u32, iy as u32, false);
                    }
                    if (jx, iy) == end {
                        break;
                    }
                    fx += dx;
                    fy += dy;
                }
            }
            if good {
                out.push(Segment {
                    x1: ends[0].0 as f64,
                    y1: ends[0].1 as f64,
                    x2: ends[1].0 as f64,
                    y2: ends[1].1 as f64,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn draw(img: &mut BitImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64)) {
        let n = (x1 - x0).abs().max((y1 - y0).abs());
        for i in 0..=n {
            let x = x0 as f64 + (x1 - x0) as f64 * i as f64 / n as f64;
            let y = y0 as f64 + (y1 - y0) as f64 * i as f64 / n as f64;
            img.set(x.round() as u32, y.round() as u32, true);
        }
    }

    fn near(s: &Segment, a: (f64, f64), b: (f64, f64), tol: f64) -> bool {
        let d = |p: (f64, f64), q: (f64, f64)| ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt();
        let (p, q) = ((s.x1, s.y1), (s.x2, s.y2));
        (d(p, a) <= tol && d(q, b) <= tol) || (d(p, b) <= tol && d(q, a) <= tol)
    }

    #[test]
    fn finds_each_drawn_line_with_its_end_points() {
        let mut img = BitImage::new(200, 150);
        let lines = [
            ((10, 20), (180, 20)),
            ((30, 10), (30, 140)),
            ((50, 130), (170, 40)),
        ];
        for (a, b) in lines {
            draw(&mut img, a, b);
        }
        let params = HoughParams {
            threshold: 30,
            min_line_length: 40,
            max_line_gap: 2,
            ..HoughParams::default()
        };
        let mut out = Vec::new();
        Hough::new().segments(&img, &params, &mut out);
        for (a, b) in lines {
            let a = (a.0 as f64, a.1 as f64);
            let b = (b.0 as f64, b.1 as f64);
            assert!(
                out.iter().any(|s| near(s, a, b, 3.0)),
                "{a:?}-{b:?} not in {out:?}"
            );
        }
        assert!(out.len() <= 5, "{out:?}");
    }

    #[test]
    fn gaps_are_bridged_up_to_max_line_gap_only() {
        let mut img = BitImage::new(120, 10);
        draw(&mut img, (5, 5), (50, 5));
        draw(&mut img, (54, 5), (110, 5)); // a gap of 3 background pixels
        let mut hough = Hough::new();
        let mut out = Vec::new();
        let bridged = HoughParams {
            threshold: 20,
            min_line_length: 30,
            max_line_gap: 3,
            ..HoughParams::default()
        };
        hough.segments(&img, &bridged, &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        assert!(near(&out[0], (5.0, 5.0), (110.0, 5.0), 0.5), "{out:?}");
        // With a smaller gap no segment crosses it. (As in OpenCV, the votes of every pixel
        // of a kept line are removed, also of pixels that had not voted yet, so the other,
        // collinear piece may be left without enough votes.)
        let split = HoughParams {
            max_line_gap: 2,
            ..bridged
        };
        hough.segments(&img, &split, &mut out);
        assert!(!out.is_empty() && out.len() <= 2, "{out:?}");
        for s in &out {
            let (lo, hi) = (s.x1.min(s.x2), s.x1.max(s.x2));
            assert!(hi <= 50.0 || lo >= 54.0, "{s:?} crosses the gap");
        }
    }

    #[test]
    fn short_lines_and_noise_give_nothing_and_results_repeat() {
        let mut img = BitImage::new(100, 100);
        draw(&mut img, (10, 10), (20, 10));
        let mut state = 12345u64;
        for _ in 0..150 {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
            img.set(
                ((state >> 33) % 100) as u32,
                ((state >> 13) % 100) as u32,
                true,
            );
        }
        let params = HoughParams {
            threshold: 25,
            min_line_length: 25,
            max_line_gap: 1,
            ..HoughParams::default()
        };
        let mut hough = Hough::new();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        hough.segments(&img, &params, &mut a);
        assert!(a.is_empty(), "{a:?}");
        draw(&mut img, (5, 90), (95, 60));
        hough.segments(&img, &params, &mut a);
        hough.segments(&img, &params, &mut b);
        assert_eq!(a, b);
        assert!(
            a.iter().any(|s| near(s, (5.0, 90.0), (95.0, 60.0), 3.0)),
            "{a:?}"
        );
    }

    #[test]
    fn empty_image_gives_no_segments() {
        let mut out = vec![Segment {
            x1: 0.0,
            y1: 0.0,
            x2: 1.0,
            y2: 1.0,
        }];
        Hough::new().segments(&BitImage::new(30, 20), &HoughParams::default(), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = HoughParams {
            theta_deg: 0.0,
            ..HoughParams::default()
        };
        assert_eq!(p.validate().unwrap_err().key, "theta_deg");
    }
}
