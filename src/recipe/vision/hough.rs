//! The progressive probabilistic Hough transform (Matas, Galambos & Kittler 2000) returning
//! line segments, as OpenCV's `HoughLinesP`: foreground pixels are visited in random order,
//! each votes in a (θ, ρ) accumulator; when a bin reaches the threshold the line through the
//! pixel is walked both ways, bridging gaps of up to `max_line_gap` pixels, the walked pixels
//! are taken out of the image (and, for a kept line, their votes out of the accumulator), and
//! the segment is kept when it spans at least `min_line_length` pixels in x or y. Like
//! OpenCV, a kept line removes the votes of all its pixels, also of those that had not voted
//! yet, so a collinear piece beyond a gap larger than `max_line_gap` is often left without
//! enough votes: faithful to the reference, on purpose.
//!
//! It goes further than the same algorithm: it visits the pixels in OpenCV's order (the
//! same generator and seed) and votes and walks with OpenCV's `f32` trig table and rounding,
//! so on the same image it returns the same segments in the same order
//! (`benches/compare_opencv.sh` checks this on the dev frames). What differs is only how the
//! work is laid out: each angle's row of the accumulator spans just the ρ the frame can
//! reach, in 16-bit bins when they cannot overflow, so the accumulator of a 1920×1080 frame
//! is 1 MB instead of OpenCV's 4.3 MB; a pixel's 180 bin indices are computed in one
//! vectorised pass before its votes are scattered; and every buffer is reused across frames.
//!
//! imageproc only has the standard transform, which returns infinite lines.

use super::binary::BitImage;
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

/// A straight line piece in pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    pub x1: f64,
    pub y1: f64,
    pub x2: f64,
    pub y2: f64,
}

/// Fixed-point shift of the line walk, as in OpenCV.
const SHIFT: u32 = 16;

/// 1.5·2²³: adding it to an `f32` of magnitude below 2²² rounds it to an integer (ties to
/// even, like OpenCV's `cvRound`) held in the low mantissa bits, so the rounding of a whole
/// row of angles vectorises into plain adds.
const ROUNDER: f32 = 12_582_912.0;
/// Largest |ρ| in bins that [`ROUNDER`] rounds exactly.
const ROUNDER_RANGE: f32 = 4_194_304.0;

/// Per-angle tables of a frame size and parameters.
#[derive(Debug, Default, Clone)]
struct Tables {
    /// cos θ / ρ and sin θ / ρ as `f32`, as OpenCV's table holds them, so that every pixel
    /// votes in the same bins as in OpenCV.
    cos: Vec<f32>,
    sin: Vec<f32>,
    /// Where the angle's row of ρ bins starts in the accumulator, minus its lowest ρ and
    /// minus the bits of [`ROUNDER`], so a bin's index is the rounded sum's bits plus this.
    row_offset: Vec<i32>,
    /// Whether the CPU has AVX2 (for [`bins_of`]).
    avx2: bool,
}

/// The transform with its reusable buffers: accumulator, pixel list, trig tables and mask.
#[derive(Debug, Default, Clone)]
pub struct Hough {
    tables: Tables,
    /// Length of the accumulator: the bins of all rows (each spans only the ρ the frame's
    /// pixels can reach), rounded up to a power of two.
    bins_total: usize,
    table_for: Option<(u64, u64, u32, u32)>,
    /// The accumulator in 16 bits when no bin can overflow them (the usual case: half the
    /// memory traffic), else in 32 bits.
    narrow: Vec<i16>,
    wide: Vec<i32>,
    /// The bin index of the current pixel at each angle, and the bins' counts after its vote.
    pixel_bins: Vec<u32>,
    counts16: Vec<i16>,
    counts32: Vec<i32>,
    points: Vec<(u32, u32)>,
    mask: BitImage,
}

/// OpenCV's `cv::RNG` (multiply-with-carry), seeded as `HoughLinesP` seeds it, so that the
/// pixels are visited in OpenCV's order and the segments come out the same.
struct Mwc(u64);

impl Mwc {
    fn next(&mut self) -> u32 {
        self.0 = (self.0 as u32 as u64)
            .wrapping_mul(4_164_903_690)
            .wrapping_add(self.0 >> 32);
        self.0 as u32
    }

    /// Uniform in 0..n (n > 0), as `cv::RNG::uniform(0, n)`.
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u32) as usize
    }
}

/// An accumulator bin: `i16` or `i32`.
trait Bin: Copy + Ord + Default {
    /// Adds a vote and returns the new count.
    fn vote(&mut self) -> Self;
    fn unvote(&mut self);
    fn count(self) -> i32;
}

/// The same counting for both widths.
macro_rules! impl_bin {
    ($($t:ty),*) => {$(
        impl Bin for $t {
            #[inline]
            fn vote(&mut self) -> $t {
                *self += 1;
                *self
            }
            #[inline]
            fn unvote(&mut self) {
                *self -= 1;
            }
            #[inline]
            fn count(self) -> i32 {
                self as i32
            }
        }
    )*};
}

impl_bin!(i16, i32);

// The accumulator's length is a power of two, so masking an index proves it in bounds (one
// AND instead of a compare and branch per vote) without `unsafe`; valid indices are unchanged.

/// Adds a vote in each of `bins` and writes the new counts, angle by angle, into `counts`;
/// returns the angle of the first largest count when it reaches `threshold`.
#[inline]
fn vote<T: Bin>(acc: &mut [T], bins: &[u32], counts: &mut [T], threshold: i32) -> Option<usize> {
    let mask = acc.len() - 1;
    // Four at a time: the compiler keeps the loop overhead off each vote.
    let mut quads = bins.chunks_exact(4);
    let mut counts_quads = counts.chunks_exact_mut(4);
    for (b, c) in (&mut quads).zip(&mut counts_quads) {
        for i in 0..4 {
            c[i] = acc[b[i] as usize & mask].vote();
        }
    }
    for (&b, c) in quads.remainder().iter().zip(counts_quads.into_remainder()) {
        *c = acc[b as usize & mask].vote();
    }
    // The counts are contiguous, so their maximum is a vectorised pass; the position of
    // the first maximum (OpenCV's choice) is needed only when a line will be walked.
    let most = counts.iter().copied().max().unwrap_or_default();
    if most.count() < threshold {
        return None;
    }
    counts.iter().position(|&c| c == most)
}

#[inline]
fn unvote<T: Bin>(acc: &mut [T], bins: &[u32]) {
    let mask = acc.len() - 1;
    let mut quads = bins.chunks_exact(4);
    for b in &mut quads {
        for &bin in b {
            acc[bin as usize & mask].unvote();
        }
    }
    for &b in quads.remainder() {
        acc[b as usize & mask].unvote();
    }
}

/// Fills `bins` with the accumulator index of pixel (x, y)'s bin at each angle; with `avx2`
/// (only when the CPU has it) eight angles per instruction instead of SSE2's four.
#[inline]
fn bins_of(t: &Tables, bins: &mut [u32], x: i32, y: i32) {
    #[cfg(target_arch = "x86_64")]
    if t.avx2 {
        // SAFETY: `avx2` is set only when the running CPU has AVX2.
        unsafe { bins_of_avx2(t, bins, x, y) };
        return;
    }
    bins_of_portable(t, bins, x, y);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn bins_of_avx2(t: &Tables, bins: &mut [u32], x: i32, y: i32) {
    bins_of_portable(t, bins, x, y);
}

#[inline(always)]
fn bins_of_portable(t: &Tables, bins: &mut [u32], x: i32, y: i32) {
    let (xf, yf) = (x as f32, y as f32);
    for (((bin, &c), &s), &offset) in bins.iter_mut().zip(&t.cos).zip(&t.sin).zip(&t.row_offset) {
        // Same float expression as OpenCV's `cvRound(j * cos + i * sin)` (Rust never fuses
        // the multiply and add, so the rounding matches too).
        let rounded = (xf * c + yf * s + ROUNDER).to_bits() as i32;
        *bin = rounded.wrapping_add(offset) as u32;
    }
}

/// The walk's view of the remaining pixels: the mask's words, read and cleared without
/// `BitImage::get`'s coordinate checks (the walk has checked the coordinates already).
struct Remaining<'a> {
    words: &'a mut [u64],
    words_per_row: usize,
}

impl Remaining<'_> {
    #[inline]
    fn word(x: i32, y: i32, words_per_row: usize) -> (usize, u64) {
        (
            y as usize * words_per_row + (x as usize >> 6),
            1u64 << (x & 63),
        )
    }

    #[inline]
    fn has(&self, x: i32, y: i32) -> bool {
        let (i, bit) = Self::word(x, y, self.words_per_row);
        self.words[i] & bit != 0
    }

    #[inline]
    fn remove(&mut self, x: i32, y: i32) {
        let (i, bit) = Self::word(x, y, self.words_per_row);
        self.words[i] &= !bit;
    }
}

impl Hough {
    pub fn new() -> Hough {
        Hough::default()
    }

    /// Builds the trig tables and the rows of the accumulator for this frame size (kept
    /// while it does not change) and zeroes the accumulator. Returns false when the frame
    /// is too large for the `f32` rounding.
    fn prepare(&mut self, width: u32, height: u32, p: &HoughParams) -> bool {
        let key = (p.rho.to_bits(), p.theta_deg.to_bits(), width, height);
        if self.table_for != Some(key) {
            // OpenCV takes ρ and θ as f32 and builds the table from them.
            let irho = 1.0 / p.rho as f32;
            let theta = p.theta_deg.to_radians() as f32;
            let numangle =
                ((std::f64::consts::PI / theta as f64).round_ties_even() as usize).max(1);
            self.tables.cos.clear();
            self.tables.sin.clear();
            for n in 0..numangle {
                let a = n as f64 * theta as f64;
                self.tables.cos.push((a.cos() * irho as f64) as f32);
                self.tables.sin.push((a.sin() * irho as f64) as f32);
            }
            // Rounding is monotonic, so each angle's extreme bins are at frame corners.
            let (xm, ym) = ((width - 1) as f32, (height - 1) as f32);
            let reach = (width + height) as f32 * irho;
            if reach >= ROUNDER_RANGE {
                self.table_for = None;
                return false;
            }
            self.tables.row_offset.clear();
            let mut start = 0i64;
            for (&c, &s) in self.tables.cos.iter().zip(&self.tables.sin) {
                let rho_at = |x: f32, y: f32| (x * c + y * s + ROUNDER).to_bits() as i64;
                let corners = [
                    rho_at(0.0, 0.0),
                    rho_at(xm, 0.0),
                    rho_at(0.0, ym),
                    rho_at(xm, ym),
                ];
                let (lo, hi) = (corners.iter().min().unwrap(), corners.iter().max().unwrap());
                self.tables.row_offset.push((start - lo) as i32);
                start += hi - lo + 1;
            }
            if start > i32::MAX as i64 {
                self.table_for = None;
                return false;
            }
            self.bins_total = (start as usize).next_power_of_two();
            self.table_for = Some(key);
            #[cfg(target_arch = "x86_64")]
            {
                self.tables.avx2 = std::arch::is_x86_feature_detected!("avx2");
            }
        }
        // A bin counts pixels within ρ of one line: per column (or row) at most
        // ⌊ρ·√2⌋ + 2 of them, and each pixel votes and unvotes at most once.
        let most = width.max(height) as f64 * ((p.rho * std::f64::consts::SQRT_2).floor() + 2.0);
        self.narrow.clear();
        self.wide.clear();
        if most <= i16::MAX as f64 {
            self.narrow.resize(self.bins_total, 0);
        } else {
            self.wide.resize(self.bins_total, 0);
        }
        true
    }

    /// Finds line segments among the foreground pixels of `img`, replacing the contents of
    /// `out`. Segment end points are pixel centres (integer coordinates).
    ///
    /// ```
    /// use imageproc::gray_image;
    /// use honeycombd::recipe::vision::{binary::BitImage, hough::{Hough, HoughParams}};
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
        if !self.prepare(width, height, p) {
            log::warn!(
                "hough: a {width}x{height} frame is too large for rho {}; no segments",
                p.rho
            );
            return;
        }
        self.pixel_bins.resize(self.tables.cos.len(), 0);
        self.counts16.resize(self.tables.cos.len(), 0);
        self.counts32.resize(self.tables.cos.len(), 0);
        self.mask.copy_from(img);
        self.points.clear();
        self.points.extend(img.ones());
        let mut rng = Mwc(u64::MAX);
        let threshold = p.threshold as i32;
        let gap_limit = p.max_line_gap as i32;
        let min_len = p.min_line_length as i32;
        let (w, h) = (width as i32, height as i32);
        let narrow = !self.narrow.is_empty();
        let half = 1i32 << (SHIFT - 1);
        let words_per_row = self.mask.words_per_row();
        let mut remaining = Remaining {
            words: self.mask.words_mut(),
            words_per_row,
        };

        let mut count = self.points.len();
        while count > 0 {
            let idx = rng.below(count);
            let (px, py) = self.points[idx];
            self.points[idx] = self.points[count - 1];
            count -= 1;
            // A pixel already walked over by an earlier line has left the image.
            if !remaining.has(px as i32, py as i32) {
                continue;
            }
            let (x, y) = (px as i32, py as i32);
            bins_of(&self.tables, &mut self.pixel_bins, x, y);
            let strongest = if narrow {
                vote(
                    &mut self.narrow,
                    &self.pixel_bins,
                    &mut self.counts16,
                    threshold,
                )
            } else {
                vote(
                    &mut self.wide,
                    &self.pixel_bins,
                    &mut self.counts32,
                    threshold,
                )
            };
            let Some(best) = strongest else {
                continue;
            };

            // Walk along the line direction (−sin, cos), stepping one pixel along the major
            // axis and a fixed-point fraction along the other, in OpenCV's float arithmetic.
            let (a, b) = (-self.tables.sin[best], self.tables.cos[best]);
            let x_major = a.abs() > b.abs();
            let one = (1i32 << SHIFT) as f32;
            let (x0, y0, dx0, dy0) = if x_major {
                let dy = (b * one / a.abs()).round_ties_even() as i32;
                (x, (y << SHIFT) + half, if a > 0.0 { 1 } else { -1 }, dy)
            } else {
                let dx = (a * one / b.abs()).round_ties_even() as i32;
                ((x << SHIFT) + half, y, dx, if b > 0.0 { 1 } else { -1 })
            };
            let pixel = |fx: i32, fy: i32| {
                if x_major {
                    (fx, fy >> SHIFT)
                } else {
                    (fx >> SHIFT, fy)
                }
            };
            let inside = |(jx, iy): (i32, i32)| jx >= 0 && jx < w && iy >= 0 && iy < h;
            let mut ends = [(x, y); 2];
            for (k, end) in ends.iter_mut().enumerate() {
                let (dx, dy) = if k == 0 { (dx0, dy0) } else { (-dx0, -dy0) };
                let (mut fx, mut fy) = (x0, y0);
                let mut gap = 0;
                loop {
                    let (jx, iy) = pixel(fx, fy);
                    if !inside((jx, iy)) {
                        break;
                    }
                    if remaining.has(jx, iy) {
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
                    if !inside((jx, iy)) {
                        break;
                    }
                    if remaining.has(jx, iy) {
                        if good {
                            bins_of(&self.tables, &mut self.pixel_bins, jx, iy);
                            if narrow {
                                unvote(&mut self.narrow, &self.pixel_bins);
                            } else {
                                unvote(&mut self.wide, &self.pixel_bins);
                            }
                        }
                        remaining.remove(jx, iy);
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
            // A walk follows the angle bin's direction, up to 0.5° off the drawn line, so
            // its pixels drift from the walk by a pixel over 80: a gap of 1 may stop it.
            max_line_gap: 2,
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
    fn coarse_rho_uses_32_bit_bins_and_still_finds_lines() {
        // ρ = 5 px on a 4000 px wide frame lets a bin collect more pixels than 16 bits
        // can count.
        let mut img = BitImage::new(4000, 40);
        draw(&mut img, (20, 30), (3980, 30));
        draw(&mut img, (100, 8), (3000, 8));
        let params = HoughParams {
            rho: 5.0,
            threshold: 40,
            min_line_length: 40,
            max_line_gap: 2,
            ..HoughParams::default()
        };
        let mut hough = Hough::new();
        let mut out = Vec::new();
        hough.segments(&img, &params, &mut out);
        assert!(!hough.wide.is_empty() && hough.narrow.is_empty());
        assert!(
            out.iter()
                .any(|s| near(s, (20.0, 30.0), (3980.0, 30.0), 3.0)),
            "{out:?}"
        );
        assert!(
            out.iter()
                .any(|s| near(s, (100.0, 8.0), (3000.0, 8.0), 3.0)),
            "{out:?}"
        );
        // The default ρ counts in 16 bits.
        hough.segments(&img, &HoughParams::default(), &mut out);
        assert!(hough.wide.is_empty() && !hough.narrow.is_empty());
    }

    #[test]
    fn a_frame_too_large_for_the_float_rounding_gives_no_segments_and_no_panic() {
        // With ρ = 0.1 px, |ρ| in bins would exceed the 2²² the f32 rounding handles.
        let mut img = BitImage::new(420_000, 2);
        draw(&mut img, (10, 0), (400_000, 0));
        let params = HoughParams {
            rho: 0.1,
            ..HoughParams::default()
        };
        let mut out = Vec::new();
        Hough::new().segments(&img, &params, &mut out);
        assert!(out.is_empty());
        // The same line on a frame of a workable width is found.
        let mut img = BitImage::new(4000, 2);
        draw(&mut img, (10, 0), (3990, 0));
        Hough::new().segments(&img, &params, &mut out);
        assert!(!out.is_empty());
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
}
