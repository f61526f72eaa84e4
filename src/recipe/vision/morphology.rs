//! Binary morphology on [`BitImage`]s, 64 pixels per word operation: erosion and dilation with
//! a square k×k kernel, and the morphological skeleton of the published recipe.
//!
//! Borders follow OpenCV's defaults so results compare pixel for pixel with `cv2.erode`,
//! `cv2.dilate` and `cv2.morphologyEx`: outside the image counts as foreground for erosion and
//! as background for dilation.

use super::binary::{east, west, BitImage};

/// Reusable buffers of the morphology functions (frame-sized images).
#[derive(Debug, Default, Clone)]
pub struct Morphology {
    horizontal: BitImage,
    work: BitImage,
    eroded: BitImage,
    opened: BitImage,
}

impl Morphology {
    pub fn new() -> Morphology {
        Morphology::default()
    }
}

/// The largest kernel side the word-parallel shifts support.
pub const MAX_KERNEL: u32 = 63;

/// Dilation with a `k`×`k` square kernel (k odd, 1..=63, anchored at its centre), repeated
/// `iterations` times, into `out`.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::{binary::BitImage, morphology::{dilate, Morphology}};
/// let dot = BitImage::from_gray(&gray_image!(
///     0, 0,   0, 0;
///     0, 0,   0, 0;
///     0, 0, 255, 0;
///     0, 0,   0, 0));
/// let mut out = BitImage::default();
/// dilate(&dot, 3, 1, &mut out, &mut Morphology::new());
/// assert_eq!(out.to_gray(), gray_image!(
///     0,   0,   0,   0;
///     0, 255, 255, 255;
///     0, 255, 255, 255;
///     0, 255, 255, 255));
/// ```
pub fn dilate(src: &BitImage, k: u32, iterations: u32, out: &mut BitImage, s: &mut Morphology) {
    repeat(src, k, iterations, out, s, false);
}

/// Erosion with a `k`×`k` square kernel (k odd, 1..=63, anchored at its centre), repeated
/// `iterations` times, into `out`. Pixels outside the image count as foreground, as in OpenCV.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::{binary::BitImage, morphology::{erode, Morphology}};
/// let block = BitImage::from_gray(&gray_image!(
///     255, 255, 255, 0;
///     255, 255, 255, 0;
///     255, 255, 255, 0;
///       0,   0,   0, 0));
/// let mut out = BitImage::default();
/// erode(&block, 3, 1, &mut out, &mut Morphology::new());
/// assert_eq!(out.to_gray(), gray_image!(
///     255, 255, 0, 0;
///     255, 255, 0, 0;
///       0,   0, 0, 0;
///       0,   0, 0, 0));
/// ```
pub fn erode(src: &BitImage, k: u32, iterations: u32, out: &mut BitImage, s: &mut Morphology) {
    repeat(src, k, iterations, out, s, true);
}

fn repeat(
    src: &BitImage,
    k: u32,
    iterations: u32,
    out: &mut BitImage,
    s: &mut Morphology,
    erode: bool,
) {
    assert!(
        k % 2 == 1 && k <= MAX_KERNEL,
        "kernel side {k} must be odd and <= {MAX_KERNEL}"
    );
    if iterations == 0 || k == 1 {
        out.copy_from(src);
        return;
    }
    square(src, k / 2, out, &mut s.horizontal, erode);
    for _ in 1..iterations {
        std::mem::swap(out, &mut s.work);
        square(&s.work, k / 2, out, &mut s.horizontal, erode);
    }
}

/// One pass of a square kernel of radius `r`: a horizontal pass into `tmp` and a vertical
/// pass into `out` (the square is separable).
fn square(src: &BitImage, r: u32, out: &mut BitImage, tmp: &mut BitImage, erode: bool) {
    let (w, h) = src.dimensions();
    tmp.match_size(src);
    out.match_size(src);
    if w == 0 || h == 0 {
        return;
    }
    let wpr = src.words_per_row();
    let mask = src.last_word_mask();
    let r = r as usize;
    for y in 0..h {
        let row = src.row(y);
        let dst = tmp.row_mut(y);
        for i in 0..wpr {
            let mut acc = row[i];
            for d in 1..=r {
                let (a, b) = (
                    shift_west(row, i, d, erode),
                    shift_east(row, i, d, erode, mask),
                );
                acc = if erode { acc & a & b } else { acc | a | b };
            }
            dst[i] = acc;
        }
        dst[wpr - 1] &= mask;
    }
    for y in 0..h as usize {
        let lo = y.saturating_sub(r);
        let hi = (y + r).min(h as usize - 1);
        let dst = out.row_mut(y as u32);
        dst.copy_from_slice(tmp.row(y as u32));
        // Rows outside the image are all foreground (erosion) or all background (dilation):
        // either way they do not change the result, so they are simply skipped.
        for yy in lo..=hi {
            if yy == y {
                continue;
            }
            let other = tmp.row(yy as u32);
            if erode {
                dst.iter_mut().zip(other).for_each(|(a, b)| *a &= b);
            } else {
                dst.iter_mut().zip(other).for_each(|(a, b)| *a |= b);
            }
        }
    }
}

/// Word `i` of `row` with bit x holding pixel x-d (1 <= d <= 63); pixels left of the image
/// read as `outside`.
#[inline]
fn shift_west(row: &[u64], i: usize, d: usize, outside: bool) -> u64 {
    if d == 1 {
        return west(row, i, outside);
    }
    let carry = if i > 0 {
        row[i - 1] >> (64 - d)
    } else if outside {
        (1u64 << d) - 1
    } else {
        0
    };
    (row[i] << d) | carry
}

/// Word `i` of `row` with bit x holding pixel x+d (1 <= d <= 63); pixels right of the image
/// read as `outside`. Bits beyond the width are garbage and masked by the caller.
#[inline]
fn shift_east(row: &[u64], i: usize, d: usize, outside: bool, last_mask: u64) -> u64 {
    if d == 1 {
        return east(row, i, outside, last_mask);
    }
    if i + 1 < row.len() {
        (row[i] >> d) | (row[i + 1] << (64 - d))
    } else if outside {
        // Everything at or beyond the width reads as set.
        (row[i] | !last_mask) >> d | !(u64::MAX >> d)
    } else {
        row[i] >> d
    }
}

/// One erosion (`erode`) or dilation with the 3×3 cross kernel, the skeleton's element, of
/// rows `lo..=hi` only (the caller knows the other rows of `out` are background).
fn cross_rows(src: &BitImage, out: &mut BitImage, erode: bool, lo: u32, hi: u32) {
    let h = src.height();
    let wpr = src.words_per_row();
    let mask = src.last_word_mask();
    let edge = if erode { u64::MAX } else { 0 };
    for y in lo..=hi {
        let row = src.row(y);
        let above = (y > 0).then(|| src.row(y - 1));
        let below = (y + 1 < h).then(|| src.row(y + 1));
        let dst = out.row_mut(y);
        for i in 0..wpr {
            let n = above.map_or(edge, |r| r[i]);
            let s = below.map_or(edge, |r| r[i]);
            let we = west(row, i, erode);
            let ea = east(row, i, erode, mask);
            dst[i] = if erode {
                row[i] & n & s & we & ea
            } else {
                row[i] | n | s | we | ea
            };
        }
        dst[wpr - 1] &= mask;
    }
}

/// First and last row of `img` within `lo..=hi` that hold foreground.
fn nonzero_rows(img: &BitImage, lo: u32, hi: u32) -> Option<(u32, u32)> {
    let busy = |y: &u32| img.row(*y).iter().any(|&w| w != 0);
    let first = (lo..=hi).find(busy)?;
    let last = (first..=hi).rev().find(busy)?;
    Some((first, last))
}

/// The morphological skeleton exactly as published (the classic OpenCV loop with a 3×3 cross
/// element): repeat { open the current image, subtract the opening from it, OR the difference
/// into the skeleton, erode the current image } until the current image is empty.
///
/// The loop also stops when an erosion changes nothing — an image whose foreground touches
/// every border never empties under OpenCV's border rule, and the published loop would spin
/// forever on it; at that point every further difference is empty, so the result is the same.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::{binary::BitImage, morphology::{skeleton, Morphology}};
/// let bar = BitImage::from_gray(&gray_image!(
///     0,   0,   0,   0,   0,   0, 0;
///     0, 255, 255, 255, 255, 255, 0;
///     0, 255, 255, 255, 255, 255, 0;
///     0, 255, 255, 255, 255, 255, 0;
///     0,   0,   0,   0,   0,   0, 0));
/// let mut out = BitImage::default();
/// skeleton(&bar, &mut out, &mut Morphology::new());
/// assert_eq!(out.to_gray(), gray_image!(
///     0,   0,   0,   0,   0,   0, 0;
///     0, 255,   0,   0,   0, 255, 0;
///     0,   0, 255, 255, 255,   0, 0;
///     0, 255,   0,   0,   0, 255, 0;
///     0,   0,   0,   0,   0,   0, 0));
/// ```
pub fn skeleton(src: &BitImage, out: &mut BitImage, s: &mut Morphology) {
    out.match_size(src);
    out.clear();
    let (w, h) = src.dimensions();
    if w == 0 || h == 0 {
        return;
    }
    s.work.copy_from(src);
    for buffer in [&mut s.eroded, &mut s.opened] {
        buffer.match_size(src);
        buffer.clear();
    }
    // Only the rows between the first and last foreground row of the current image take part,
    // and that band shrinks with every erosion: a large bright blob (glare) keeps the loop
    // going long after the walls are gone, but then only its own rows are worked on.
    let Some((mut lo, mut hi)) = nonzero_rows(&s.work, 0, h - 1) else {
        return;
    };
    let wpr = src.words_per_row();
    loop {
        // open = dilate(erode(img)); the erosion is also the next current image.
        cross_rows(&s.work, &mut s.eroded, true, lo, hi);
        cross_rows(
            &s.eroded,
            &mut s.opened,
            false,
            lo.saturating_sub(1),
            (hi + 1).min(h - 1),
        );
        let band = lo as usize * wpr..(hi as usize + 1) * wpr;
        for ((sk, &img), &open) in out.words_mut()[band.clone()]
            .iter_mut()
            .zip(&s.work.words()[band.clone()])
            .zip(&s.opened.words()[band.clone()])
        {
            *sk |= img & !open;
        }
        let Some((next_lo, next_hi)) = nonzero_rows(&s.eroded, lo, hi) else {
            break;
        };
        if s.eroded.words()[band.clone()] == s.work.words()[band] {
            break;
        }
        std::mem::swap(&mut s.work, &mut s.eroded);
        // The buffer that becomes the next erosion's output still holds this image's rows
        // outside the new band; they must read as background from now on.
        for y in (lo..next_lo).chain(next_hi + 1..=hi) {
            s.eroded.row_mut(y).fill(0);
        }
        (lo, hi) = (next_lo, next_hi);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Direct definition: out(x,y) = AND/OR of src over the k×k window, outside = `outside`.
    fn reference(src: &BitImage, k: u32, erode: bool) -> BitImage {
        let (w, h) = src.dimensions();
        let r = (k / 2) as i64;
        let mut out = BitImage::new(w, h);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let mut acc = erode;
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (xx, yy) = (x + dx, y + dy);
                        let v = if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                            erode
                        } else {
                            src.get(xx as u32, yy as u32)
                        };
                        acc = if erode { acc && v } else { acc || v };
                    }
                }
                out.set(x as u32, y as u32, acc);
            }
        }
        out
    }

    fn pattern(w: u32, h: u32, seed: u64) -> BitImage {
        let mut img = BitImage::new(w, h);
        let mut state = seed;
        for y in 0..h {
            for x in 0..w {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                // Blobs, not salt: a pixel is set when a coarse cell is "on" or at random.
                let coarse = ((x / 7) * 31 + (y / 5) * 17 + seed as u32).is_multiple_of(3);
                if coarse || (state >> 60) == 0 {
                    img.set(x, y, true);
                }
            }
        }
        img
    }

    #[test]
    fn square_kernels_match_the_definition_including_borders() {
        let mut s = Morphology::new();
        let mut out = BitImage::default();
        for (w, h) in [(1, 1), (5, 3), (64, 6), (131, 17)] {
            let src = pattern(w, h, (w * h) as u64);
            for k in [1, 3, 5, 7, 9] {
                for erode_it in [false, true] {
                    if erode_it {
                        erode(&src, k, 1, &mut out, &mut s);
                    } else {
                        dilate(&src, k, 1, &mut out, &mut s);
                    }
                    assert_eq!(
                        out,
                        reference(&src, k, erode_it),
                        "{w}x{h} k={k} erode={erode_it}"
                    );
                }
            }
        }
    }

    #[test]
    fn iterations_compose() {
        let mut s = Morphology::new();
        let src = pattern(100, 40, 7);
        let (mut twice, mut once, mut again) = (
            BitImage::default(),
            BitImage::default(),
            BitImage::default(),
        );
        erode(&src, 3, 2, &mut twice, &mut s);
        erode(&src, 3, 1, &mut once, &mut s);
        erode(&once, 3, 1, &mut again, &mut s);
        assert_eq!(twice, again);
        // Two 3x3 iterations equal one 5x5 for a square kernel.
        erode(&src, 5, 1, &mut once, &mut s);
        assert_eq!(twice, once);
        dilate(&src, 3, 3, &mut twice, &mut s);
        dilate(&src, 7, 1, &mut once, &mut s);
        assert_eq!(twice, once);
    }

    /// The published loop written with plain per-pixel operations.
    fn reference_skeleton(src: &BitImage) -> BitImage {
        let cross_op = |img: &BitImage, erode: bool| {
            let (w, h) = img.dimensions();
            let mut out = BitImage::new(w, h);
            for y in 0..h as i64 {
                for x in 0..w as i64 {
                    let mut acc = erode;
                    for (dx, dy) in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)] {
                        let (xx, yy) = (x + dx, y + dy);
                        let v = if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                            erode
                        } else {
                            img.get(xx as u32, yy as u32)
                        };
                        acc = if erode { acc && v } else { acc || v };
                    }
                    out.set(x as u32, y as u32, acc);
                }
            }
            out
        };
        let mut img = src.clone();
        let mut skel = BitImage::new(src.width(), src.height());
        while !img.is_empty() {
            let open = cross_op(&cross_op(&img, true), false);
            let mut temp = img.clone();
            temp.and_not_assign(&open);
            let eroded = cross_op(&img, true);
            skel.or_assign(&temp);
            if eroded == img {
                break;
            }
            img = eroded;
        }
        skel
    }

    #[test]
    fn skeleton_matches_the_published_loop() {
        let mut s = Morphology::new();
        let mut out = BitImage::default();
        for (w, h, seed) in [(9, 9, 1), (70, 30, 2), (150, 41, 3)] {
            let src = pattern(w, h, seed);
            skeleton(&src, &mut out, &mut s);
            assert_eq!(out, reference_skeleton(&src), "{w}x{h}");
        }
    }

    #[test]
    fn skeleton_of_a_full_image_terminates_and_of_empty_is_empty() {
        let mut s = Morphology::new();
        let mut out = BitImage::default();
        let mut full = BitImage::new(70, 5);
        for y in 0..5 {
            for x in 0..70 {
                full.set(x, y, true);
            }
        }
        skeleton(&full, &mut out, &mut s);
        assert!(out.is_empty());
        skeleton(&BitImage::new(10, 10), &mut out, &mut s);
        assert!(out.is_empty());
    }

    #[test]
    fn skeleton_of_a_thick_line_lies_on_its_centre() {
        let mut s = Morphology::new();
        let mut img = BitImage::new(80, 21);
        for y in 7..14 {
            for x in 5..75 {
                img.set(x, y, true);
            }
        }
        let mut out = BitImage::default();
        skeleton(&img, &mut out, &mut s);
        // The 7-px bar's skeleton is its middle row plus the corner diagonals.
        for x in 9..71 {
            assert!(out.get(x, 10), "centre row gap at x={x}");
            assert!(!out.get(x, 9) && !out.get(x, 11));
        }
    }
}
