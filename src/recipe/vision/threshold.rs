//! Binarisation of grey images into [`BitImage`]s: a static level with a polarity, Otsu's
//! automatic level, and an adaptive threshold against the local mean.
//!
//! All of them write into a caller-provided image (and scratch buffer) so that a detector
//! threshold every frame without allocating.

use super::binary::BitImage;
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Which pixels are foreground: the bright ones (walls lit from above on a dark background)
/// or the dark ones (walls against a bright backlight).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Polarity {
    #[default]
    Bright,
    Dark,
}

/// Static threshold, with OpenCV's `THRESH_BINARY` / `THRESH_BINARY_INV` semantics: for
/// [`Polarity::Bright`] a pixel is foreground when `value > level`, for [`Polarity::Dark`]
/// when `value <= level`.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::{binary::BitImage, threshold::{threshold_into, Polarity}};
/// let gray = gray_image!(10, 200; 128, 129);
/// let mut out = BitImage::default();
/// threshold_into(&gray, 128, Polarity::Bright, &mut out);
/// assert_eq!(out.to_gray(), gray_image!(0, 255; 0, 255));
/// threshold_into(&gray, 128, Polarity::Dark, &mut out);
/// assert_eq!(out.to_gray(), gray_image!(255, 0; 255, 0));
/// ```
pub fn threshold_into(gray: &GrayImage, level: u8, polarity: Polarity, out: &mut BitImage) {
    let (w, h) = gray.dimensions();
    if out.dimensions() != (w, h) {
        out.resize(w, h);
    }
    if w == 0 {
        return;
    }
    // Dark is the complement of bright: `value <= level` is `!(value > level)`.
    let flip = match polarity {
        Polarity::Bright => 0,
        Polarity::Dark => u64::MAX,
    };
    let wpr = out.words_per_row();
    let full = w as usize / 64;
    let words = out.words_mut();
    for (src, dst) in gray
        .as_raw()
        .chunks_exact(w as usize)
        .zip(words.chunks_exact_mut(wpr))
    {
        let (body, tail) = src.split_at(full * 64);
        pack_words_above(body, level, flip, &mut dst[..full]);
        if !tail.is_empty() {
            let mut word = 0u64;
            for (i, &p) in tail.iter().enumerate() {
                word |= ((p > level) as u64) << i;
            }
            dst[full] = (word ^ flip) & low_bits(tail.len());
        }
    }
}

/// Bits 0..n set.
fn low_bits(n: usize) -> u64 {
    if n >= 64 {
        u64::MAX
    } else {
        (1u64 << n) - 1
    }
}

/// Packs each 64 bytes of `src` into a word of `dst`, bit i = `src[i] > level`, XORed with
/// `flip`. SSE2 (always there on x86-64) compares 16 pixels and gathers their bits in three
/// instructions.
#[cfg(target_arch = "x86_64")]
fn pack_words_above(src: &[u8], level: u8, flip: u64, dst: &mut [u64]) {
    use std::arch::x86_64::{
        _mm_cmpgt_epi8, _mm_loadu_si128, _mm_movemask_epi8, _mm_set1_epi8, _mm_xor_si128,
    };
    // SAFETY: SSE2 is part of the x86-64 baseline, so its intrinsics are always available;
    // each load reads the 16 bytes of `sixteen` and needs no alignment.
    unsafe {
        // SSE2 compares signed bytes: offsetting both sides by 128 makes that unsigned.
        let bias = _mm_set1_epi8(i8::MIN);
        let above = _mm_set1_epi8((level ^ 0x80) as i8);
        for (word, pixels) in dst.iter_mut().zip(src.chunks_exact(64)) {
            let mut bits = 0u64;
            for (quarter, sixteen) in pixels.chunks_exact(16).enumerate() {
                let v = _mm_loadu_si128(sixteen.as_ptr().cast());
                let mask = _mm_movemask_epi8(_mm_cmpgt_epi8(_mm_xor_si128(v, bias), above));
                bits |= (mask as u32 as u64) << (16 * quarter);
            }
            *word = bits ^ flip;
        }
    }
}

/// Other CPUs use the portable eight-pixels-per-word version.
#[cfg(not(target_arch = "x86_64"))]
fn pack_words_above(src: &[u8], level: u8, flip: u64, dst: &mut [u64]) {
    pack_words_above_swar(src, level, flip, dst);
}

/// Packs each 64 bytes of `src` into a word of `dst`, bit i = `src[i] > level`, XORed with
/// `flip`, comparing eight pixels per 64-bit operation (SWAR) so that CPUs without the SSE2
/// version are not left with a bit-by-bit loop.
#[cfg_attr(target_arch = "x86_64", allow(dead_code))]
fn pack_words_above_swar(src: &[u8], level: u8, flip: u64, dst: &mut [u64]) {
    const HIGH: u64 = 0x8080_8080_8080_8080;
    for (word, pixels) in dst.iter_mut().zip(src.chunks_exact(64)) {
        let mut bits = 0u64;
        if level < u8::MAX {
            // p > level is p >= b with b = level + 1, per byte: compare the low seven bits
            // by a subtraction that cannot borrow across bytes, then settle on the top bits.
            let b = u64::from_ne_bytes([level + 1; 8]);
            for (eighth, eight) in pixels.chunks_exact(8).enumerate() {
                let a = u64::from_le_bytes(eight.try_into().expect("8 bytes"));
                let low_ge = (a | HIGH) - (b & !HIGH);
                let ge = ((a & !b) | (!(a ^ b) & low_ge)) & HIGH;
                // Gather the eight top bits into a byte, pixel 0 lowest.
                let byte = (ge >> 7).wrapping_mul(0x0102_0408_1020_4080) >> 56;
                bits |= byte << (8 * eighth);
            }
        }
        *word = bits ^ flip;
    }
}

/// Otsu's level: the grey value `t` that maximises the between-class variance of the
/// classes `<= t` and `> t` (as OpenCV's `THRESH_OTSU` computes it), so that
/// [`threshold_into`] with it separates the two modes of the histogram.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::threshold::otsu_level;
/// let gray = gray_image!(10, 12, 200; 11, 198, 202);
/// let t = otsu_level(&gray);
/// assert!((12..198).contains(&t));
/// ```
pub fn otsu_level(gray: &GrayImage) -> u8 {
    let mut hist = [0u64; 256];
    for &p in gray.as_raw() {
        hist[p as usize] += 1;
    }
    otsu_level_of_histogram(&hist)
}

/// Otsu's level of a histogram of grey values, in the convention of [`otsu_level`]: the
/// classes are `<= t` and `> t`, so a `>=` threshold takes `t + 1`. 0 when no level splits
/// the histogram in two non-empty classes. The one Otsu of the crate: the `paper` recipe's
/// binarisation and the `graph` recipe's ridge level both use it.
///
/// ```
/// use honeycombd::recipe::vision::threshold::otsu_level_of_histogram;
/// let mut hist = [0u64; 256];
/// hist[10] = 50;
/// hist[12] = 40;
/// hist[200] = 30;
/// let t = otsu_level_of_histogram(&hist);
/// assert!((12..200).contains(&t));
/// ```
pub fn otsu_level_of_histogram(hist: &[u64; 256]) -> u8 {
    let total = hist.iter().sum::<u64>() as f64;
    if total == 0.0 {
        return 0;
    }
    let mu: f64 = hist
        .iter()
        .enumerate()
        .map(|(i, &n)| i as f64 * n as f64)
        .sum::<f64>()
        / total;
    let (mut q1, mut mu1) = (0.0f64, 0.0f64);
    let (mut best_sigma, mut best) = (0.0f64, 0u8);
    for (i, &n) in hist.iter().enumerate() {
        let p = n as f64 / total;
        mu1 *= q1;
        q1 += p;
        let q2 = 1.0 - q1;
        if q1.min(q2) < f64::EPSILON || q1.max(q2) > 1.0 - f64::EPSILON {
            continue;
        }
        mu1 = (mu1 + i as f64 * p) / q1;
        let mu2 = (mu - q1 * mu1) / q2;
        let sigma = q1 * q2 * (mu1 - mu2) * (mu1 - mu2);
        if sigma > best_sigma {
            best_sigma = sigma;
            best = i as u8;
        }
    }
    best
}

/// Adaptive threshold against the mean of the `block`×`block` window around each pixel
/// (`block` odd, ≥ 3; the window is clipped at the image border, not padded): for
/// [`Polarity::Bright`] a pixel is foreground when `value > mean + offset`, for
/// [`Polarity::Dark`] when `value < mean - offset`. A positive `offset` therefore demands that
/// much contrast; flat regions are background either way.
///
/// `column_sums` is scratch space, reused across calls.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::{binary::BitImage, threshold::{adaptive_threshold_into, Polarity}};
/// // A bright column on a background whose brightness varies; the dim bump at the left
/// // stands out of its own neighbourhood, the (1,1) pixel not quite enough.
/// let gray = gray_image!(
///     10, 10, 90, 90, 90;
///     60, 60, 160, 90, 90;
///     10, 10, 90, 90, 90);
/// let (mut out, mut scratch) = (BitImage::default(), Vec::new());
/// adaptive_threshold_into(&gray, 3, 5, Polarity::Bright, &mut out, &mut scratch);
/// assert_eq!(out.to_gray(), gray_image!(
///     0, 0, 255, 0, 0;
///     255, 0, 255, 0, 0;
///     0, 0, 255, 0, 0));
/// ```
pub fn adaptive_threshold_into(
    gray: &GrayImage,
    block: u32,
    offset: i32,
    polarity: Polarity,
    out: &mut BitImage,
    column_sums: &mut Vec<u32>,
) {
    assert!(block >= 3 && block % 2 == 1, "block must be odd and >= 3");
    let (w, h) = gray.dimensions();
    if out.dimensions() != (w, h) {
        out.resize(w, h);
    }
    if w == 0 || h == 0 {
        return;
    }
    let (wu, hu) = (w as usize, h as usize);
    let r = (block / 2) as usize;
    let src = gray.as_raw();
    column_sums.clear();
    column_sums.resize(wu, 0);
    // Column sums over rows 0..=r start the sliding window for row 0.
    for row in src.chunks_exact(wu).take(r + 1) {
        for (s, &p) in column_sums.iter_mut().zip(row) {
            *s += p as u32;
        }
    }
    let wpr = out.words_per_row();
    let words = out.words_mut();
    for y in 0..hu {
        if y > 0 {
            // Slide the vertical window: add row y+r, drop row y-r-1.
            if y + r < hu {
                for (s, &p) in column_sums
                    .iter_mut()
                    .zip(&src[(y + r) * wu..(y + r + 1) * wu])
                {
                    *s += p as u32;
                }
            }
            if y > r {
                let old = y - r - 1;
                for (s, &p) in column_sums.iter_mut().zip(&src[old * wu..(old + 1) * wu]) {
                    *s -= p as u32;
                }
            }
        }
        let rows_in = (y.min(r) + 1 + (hu - 1 - y).min(r)) as i64;
        let row = &src[y * wu..(y + 1) * wu];
        let dst = &mut words[y * wpr..(y + 1) * wpr];
        dst.fill(0);
        // Horizontal sliding sum of the column sums.
        let mut sum: i64 = column_sums[..(r + 1).min(wu)]
            .iter()
            .map(|&s| s as i64)
            .sum();
        for x in 0..wu {
            if x > 0 {
                if x + r < wu {
                    sum += column_sums[x + r] as i64;
                }
                if x > r {
                    sum -= column_sums[x - r - 1] as i64;
                }
            }
            let cols_in = (x.min(r) + 1 + (wu - 1 - x).min(r)) as i64;
            let count = rows_in * cols_in;
            // Compare value·count with sum ± offset·count: exact, no division.
            let scaled = row[x] as i64 * count;
            let fg = match polarity {
                Polarity::Bright => scaled > sum + offset as i64 * count,
                Polarity::Dark => scaled < sum - offset as i64 * count,
            };
            dst[x / 64] |= (fg as u64) << (x % 64);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_threshold_on_wide_rows_matches_pixelwise_rule() {
        let gray = GrayImage::from_fn(131, 4, |x, y| image::Luma([((x * 7 + y * 31) % 256) as u8]));
        let mut out = BitImage::default();
        for polarity in [Polarity::Bright, Polarity::Dark] {
            threshold_into(&gray, 100, polarity, &mut out);
            for (x, y, p) in gray.enumerate_pixels() {
                let want = match polarity {
                    Polarity::Bright => p.0[0] > 100,
                    Polarity::Dark => p.0[0] <= 100,
                };
                assert_eq!(out.get(x, y), want, "({x},{y}) {polarity:?}");
            }
            // Padding stays clear so counts are exact.
            let expected = gray
                .pixels()
                .filter(|p| (p.0[0] > 100) == (polarity == Polarity::Bright))
                .count();
            assert_eq!(out.count_ones() as usize, expected);
        }
    }

    #[test]
    fn both_packings_agree_with_the_pixelwise_rule() {
        let src: Vec<u8> = (0..64 * 5)
            .map(|i| ((i * 37 + i / 7) % 256) as u8)
            .collect();
        for level in [0u8, 1, 100, 127, 128, 200, 254, 255] {
            for flip in [0, u64::MAX] {
                let (mut fast, mut swar) = (vec![0u64; 5], vec![0u64; 5]);
                pack_words_above(&src, level, flip, &mut fast);
                pack_words_above_swar(&src, level, flip, &mut swar);
                for (i, &p) in src.iter().enumerate() {
                    let want = (p > level) != (flip != 0);
                    assert_eq!((fast[i / 64] >> (i % 64)) & 1 == 1, want, "{i} {level}");
                    assert_eq!((swar[i / 64] >> (i % 64)) & 1 == 1, want, "{i} {level}");
                }
            }
        }
    }

    #[test]
    fn otsu_splits_a_bimodal_histogram_between_the_modes() {
        let gray = GrayImage::from_fn(100, 100, |x, _| {
            image::Luma([if x < 70 {
                40 + (x % 5) as u8
            } else {
                180 + (x % 7) as u8
            }])
        });
        let t = otsu_level(&gray);
        assert!((44..180).contains(&t), "{t}");
        let mut out = BitImage::default();
        threshold_into(&gray, t, Polarity::Bright, &mut out);
        assert_eq!(out.count_ones(), 30 * 100);
    }

    #[test]
    fn otsu_of_a_flat_image_is_zero() {
        assert_eq!(
            otsu_level(&GrayImage::from_pixel(5, 5, image::Luma([77]))),
            0
        );
    }

    #[test]
    fn adaptive_matches_a_direct_window_mean() {
        let gray = GrayImage::from_fn(90, 23, |x, y| {
            image::Luma([((x * x + 3 * y * y + x * y) % 251) as u8])
        });
        let (mut out, mut scratch) = (BitImage::default(), Vec::new());
        for (block, offset, polarity) in [
            (3, 0, Polarity::Bright),
            (7, 4, Polarity::Dark),
            (15, -3, Polarity::Bright),
        ] {
            adaptive_threshold_into(&gray, block, offset, polarity, &mut out, &mut scratch);
            let r = (block / 2) as i64;
            for (x, y, p) in gray.enumerate_pixels() {
                let (mut sum, mut n) = (0i64, 0i64);
                for yy in (y as i64 - r).max(0)..=(y as i64 + r).min(22) {
                    for xx in (x as i64 - r).max(0)..=(x as i64 + r).min(89) {
                        sum += gray.get_pixel(xx as u32, yy as u32).0[0] as i64;
                        n += 1;
                    }
                }
                let v = p.0[0] as i64 * n;
                let want = match polarity {
                    Polarity::Bright => v > sum + offset as i64 * n,
                    Polarity::Dark => v < sum - offset as i64 * n,
                };
                assert_eq!(out.get(x, y), want, "({x},{y}) block {block}");
            }
        }
    }

    #[test]
    fn adaptive_threshold_of_a_flat_image_is_empty() {
        let gray = GrayImage::from_pixel(40, 30, image::Luma([120]));
        let (mut out, mut scratch) = (BitImage::default(), Vec::new());
        adaptive_threshold_into(&gray, 11, 0, Polarity::Bright, &mut out, &mut scratch);
        assert!(out.is_empty());
        adaptive_threshold_into(&gray, 11, 0, Polarity::Dark, &mut out, &mut scratch);
        assert!(out.is_empty());
    }
}
