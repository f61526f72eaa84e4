//! Thinning to a true one-pixel-wide, 8-connected centre line: Guo–Hall's two-subiteration
//! parallel algorithm (Guo & Hall 1989, "Parallel thinning with two-subiteration algorithms",
//! algorithm A1), evaluated 64 pixels at a time on [`BitImage`] words, followed by one
//! sequential pass that removes the staircase pixels parallel thinning leaves at diagonal
//! steps.
//!
//! Guo–Hall rather than Zhang–Suen because Zhang–Suen erases two-pixel-thick diagonal lines
//! and 2×2 squares entirely, and thin walls of small cells are exactly that.

use super::binary::{east, west, BitImage};

/// Reusable buffers of [`thin_into`]/[`thin_in_place`]: row copies and per-row change
/// marks, so thinning allocates nothing in steady state.
#[derive(Debug, Default, Clone)]
pub struct Thinning {
    above: Vec<u64>,
    current: Vec<u64>,
    below: Vec<u64>,
    /// Per row, nonzero where the row lost a pixel in the last pass, the pass before, and the
    /// current pass: a pixel's fate can only change when its neighbourhood changed since the
    /// last pass of the same subiteration.
    changed_last: Vec<u64>,
    changed_before: Vec<u64>,
    changed_now: Vec<u64>,
    /// The pixels the pass deletes from the current row.
    deleted: Vec<u64>,
}

impl Thinning {
    pub fn new() -> Thinning {
        Thinning::default()
    }
}

/// Thins `input` into `out`: see [`thin_in_place`].
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::vision::{binary::BitImage, thinning::{thin_into, Thinning}};
/// let bar = BitImage::from_gray(&gray_image!(
///     0,   0,   0,   0,   0,   0,   0;
///     0, 255, 255, 255, 255, 255,   0;
///     0, 255, 255, 255, 255, 255,   0;
///     0, 255, 255, 255, 255, 255,   0;
///     0,   0,   0,   0,   0,   0,   0));
/// let mut out = BitImage::default();
/// thin_into(&bar, &mut out, &mut Thinning::new());
/// assert_eq!(out.to_gray(), gray_image!(
///     0,   0,   0,   0,   0,   0,   0;
///     0,   0,   0,   0,   0,   0,   0;
///     0,   0, 255, 255, 255,   0,   0;
///     0,   0,   0,   0,   0,   0,   0;
///     0,   0,   0,   0,   0,   0,   0));
/// ```
pub fn thin_into(input: &BitImage, out: &mut BitImage, scratch: &mut Thinning) {
    out.copy_from(input);
    thin_in_place(out, scratch);
}

/// Thins `img` in place to a one-pixel-wide, 8-connected skeleton with the same topology
/// (components and holes): afterwards no pixel has two perpendicular 4-neighbours unless
/// removing it would change the connectivity. Pixels outside the image count as background.
pub fn thin_in_place(img: &mut BitImage, scratch: &mut Thinning) {
    let h = img.height() as usize;
    if h == 0 || img.width() == 0 {
        return;
    }
    // As if every word had just changed, so the first pass of each subiteration sees them all.
    for marks in [&mut scratch.changed_last, &mut scratch.changed_before] {
        marks.clear();
        marks.resize(h, u64::MAX);
    }
    scratch.changed_now.clear();
    scratch.changed_now.resize(h, 0);
    loop {
        let mut any = false;
        for subiteration in 0..2 {
            any |= guo_hall_pass(img, subiteration, scratch);
            let s = &mut *scratch;
            std::mem::swap(&mut s.changed_before, &mut s.changed_last);
            std::mem::swap(&mut s.changed_last, &mut s.changed_now);
            s.changed_now.fill(0);
        }
        if !any {
            break;
        }
    }
    remove_staircases(img);
}

/// One parallel Guo–Hall subiteration; returns whether any pixel was deleted. Deletions are
/// decided on the image as it was before the pass, so the originals of the row above and of
/// the current row are kept aside while rows are rewritten in place. Rows with no recent
/// change in or beside them are skipped whole; the others are evaluated word by word without
/// branches (see [`row_deletions`]).
fn guo_hall_pass(img: &mut BitImage, subiteration: u32, s: &mut Thinning) -> bool {
    let h = img.height() as usize;
    let wpr = img.words_per_row();
    // Row copies with a zero word at each end, so the neighbour shifts need no edge cases.
    for copy in [&mut s.above, &mut s.current, &mut s.below] {
        copy.clear();
        copy.resize(wpr + 2, 0);
    }
    s.deleted.clear();
    s.deleted.resize(wpr, 0);
    let words = img.words_mut();
    let recent = |r: usize| s.changed_last[r] | s.changed_before[r];
    let mut any = false;
    // Set once a row is skipped: the copy of the row above is then not that row, which,
    // skipped, is still its original in the image.
    let mut above_stale = false;
    for y in 0..h {
        let near = (y.saturating_sub(1)..(y + 2).min(h)).fold(0, |m, r| m | recent(r));
        if near == 0 {
            above_stale = true;
            continue;
        }
        if above_stale {
            s.above[1..=wpr].copy_from_slice(&words[(y - 1) * wpr..y * wpr]);
            above_stale = false;
        }
        s.current[1..=wpr].copy_from_slice(&words[y * wpr..(y + 1) * wpr]);
        if y + 1 < h {
            s.below[1..=wpr].copy_from_slice(&words[(y + 1) * wpr..(y + 2) * wpr]);
        } else {
            s.below.fill(0);
        }
        row_deletions(subiteration, &s.above, &s.current, &s.below, &mut s.deleted);
        let row = &mut words[y * wpr..(y + 1) * wpr];
        // Only whether a row changed is read later, so its mark is any deleted bit.
        let mut row_changes = 0u64;
        for (word, &deleted) in row.iter_mut().zip(&s.deleted) {
            *word &= !deleted;
            row_changes |= deleted;
        }
        if row_changes != 0 {
            s.changed_now[y] = row_changes;
            any = true;
        }
        // The original of this row is the row above of the next one.
        std::mem::swap(&mut s.above, &mut s.current);
    }
    any
}

/// The pixels of one row that subiteration `SUB` deletes, from padded copies of the rows
/// above, at and below it (one zero word at each end). Every word is evaluated, with no
/// branch, so the loop compiles to vector instructions: cheaper than skipping the words that
/// cannot change, and the same result, since a word whose neighbourhood did not change since
/// the last pass of the same subiteration keeps every pixel.
fn row_deletions(
    subiteration: u32,
    above: &[u64],
    current: &[u64],
    below: &[u64],
    out: &mut [u64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the running CPU has AVX2.
        unsafe { row_deletions_avx2(subiteration, above, current, below, out) };
        return;
    }
    match subiteration {
        0 => row_deletions_portable::<0>(above, current, below, out),
        _ => row_deletions_portable::<1>(above, current, below, out),
    }
}

/// [`row_deletions`] compiled for four words per instruction.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn row_deletions_avx2(
    subiteration: u32,
    above: &[u64],
    current: &[u64],
    below: &[u64],
    out: &mut [u64],
) {
    match subiteration {
        0 => row_deletions_portable::<0>(above, current, below, out),
        _ => row_deletions_portable::<1>(above, current, below, out),
    }
}

#[inline(always)]
fn row_deletions_portable<const SUB: u32>(
    above: &[u64],
    current: &[u64],
    below: &[u64],
    out: &mut [u64],
) {
    let n = out.len();
    let (a, c, b) = (&above[..n + 2], &current[..n + 2], &below[..n + 2]);
    for (i, deleted) in out.iter_mut().enumerate() {
        // Bit x of `east(r)` is pixel x + 1 of row r, of `west(r)` pixel x - 1.
        let east = |r: &[u64]| (r[i + 1] >> 1) | (r[i + 2] << 63);
        let west = |r: &[u64]| (r[i + 1] << 1) | (r[i] >> 63);
        let planes = [
            a[i + 1],
            east(a),
            east(c),
            east(b),
            b[i + 1],
            west(b),
            west(c),
            west(a),
        ];
        *deleted = c[i + 1] & deletable::<SUB>(planes);
    }
}

/// Guo–Hall A1's deletion rule for 64 pixels at once, given the neighbour planes
/// (p2 = north, clockwise to p9 = north-west):
/// C(P) = 1, 2 ≤ N(P) ≤ 3, and the subiteration's directional condition is 0.
#[inline(always)]
fn deletable<const SUB: u32>([p2, p3, p4, p5, p6, p7, p8, p9]: [u64; 8]) -> u64 {
    // C(P): number of 8-connected components of foreground around P.
    let t = [
        !p2 & (p3 | p4),
        !p4 & (p5 | p6),
        !p6 & (p7 | p8),
        !p8 & (p9 | p2),
    ];
    let one_component = exactly_one(t);
    let n1 = [p9 | p2, p3 | p4, p5 | p6, p7 | p8];
    let n2 = [p2 | p3, p4 | p5, p6 | p7, p8 | p9];
    // min(N1, N2) in 2..=3.
    let n_ok = at_least_two(n1)
        & at_least_two(n2)
        & !((n1[0] & n1[1] & n1[2] & n1[3]) & (n2[0] & n2[1] & n2[2] & n2[3]));
    let directional = if SUB == 0 {
        (p6 | p7 | !p9) & p8
    } else {
        (p2 | p3 | !p5) & p4
    };
    one_component & n_ok & !directional
}

#[inline(always)]
fn exactly_one(t: [u64; 4]) -> u64 {
    let any = t[0] | t[1] | t[2] | t[3];
    any & !at_least_two(t)
}

#[inline(always)]
fn at_least_two(t: [u64; 4]) -> u64 {
    (t[0] & (t[1] | t[2] | t[3])) | (t[1] & (t[2] | t[3])) | (t[2] & t[3])
}

/// Removes, in raster order, every pixel that has two perpendicular 4-neighbours and whose
/// removal changes no connectivity (a "simple" pixel): what parallel thinning leaves at
/// diagonal steps. Sequential, so that of two such pixels only one goes. Only pixels with a
/// vertical and a horizontal neighbour, found 64 at a time, are looked at one by one: removals
/// never give a pixel such neighbours, so the candidates of a word can be found before its
/// pixels are visited.
fn remove_staircases(img: &mut BitImage) {
    let h = img.height() as usize;
    let wpr = img.words_per_row();
    let mask = img.last_word_mask();
    let words = img.words_mut();
    for y in 0..h {
        for i in 0..wpr {
            let (above, rest) = words.split_at_mut(y * wpr);
            let above: &[u64] = if y > 0 { &above[(y - 1) * wpr..] } else { &[] };
            let (row, below) = rest.split_at_mut(wpr);
            let below: &[u64] = if y + 1 < h { &below[..wpr] } else { &[] };
            let vertical = above.get(i).copied().unwrap_or(0) | below.get(i).copied().unwrap_or(0);
            let horizontal = east(row, i, false, mask) | west(row, i, false);
            let mut candidates = row[i] & vertical & horizontal;
            while candidates != 0 {
                let b = candidates.trailing_zeros() as usize;
                candidates &= candidates - 1;
                let x = i * 64 + b;
                if STAIRCASE[packed_neighbourhood(above, row, below, x) as usize] {
                    row[i] &= !(1u64 << b);
                }
            }
        }
    }
}

/// The 8 neighbours of column `x` as in [`neighbourhood`], from the packed rows above, at and
/// below it (empty slices outside the image).
#[inline]
fn packed_neighbourhood(above: &[u64], row: &[u64], below: &[u64], x: usize) -> u8 {
    let bit = |r: &[u64], xx: usize| -> u8 {
        r.get(xx / 64).map_or(0, |&w| ((w >> (xx % 64)) & 1) as u8)
    };
    // x - 1 wraps to usize::MAX at the left border, which `get` reads as background.
    let (l, r) = (x.wrapping_sub(1), x + 1);
    bit(above, x)
        | bit(above, r) << 1
        | bit(row, r) << 2
        | bit(below, r) << 3
        | bit(below, x) << 4
        | bit(below, l) << 5
        | bit(row, l) << 6
        | bit(above, l) << 7
}

/// The 8 neighbours of (x, y) as bits 0..8 = N, NE, E, SE, S, SW, W, NW.
#[cfg(test)]
fn neighbourhood(img: &BitImage, x: u32, y: u32, w: u32, h: u32) -> u8 {
    const OFFSETS: [(i32, i32); 8] = [
        (0, -1),
        (1, -1),
        (1, 0),
        (1, 1),
        (0, 1),
        (-1, 1),
        (-1, 0),
        (-1, -1),
    ];
    let mut nb = 0u8;
    for (k, (dx, dy)) in OFFSETS.iter().enumerate() {
        let (xx, yy) = (x as i32 + dx, y as i32 + dy);
        if xx >= 0 && yy >= 0 && (xx as u32) < w && (yy as u32) < h && img.get(xx as u32, yy as u32)
        {
            nb |= 1 << k;
        }
    }
    nb
}

/// For each neighbourhood (bits as in [`neighbourhood`]): the centre is a staircase pixel.
static STAIRCASE: [bool; 256] = staircase_table();

const fn staircase_table() -> [bool; 256] {
    let mut table = [false; 256];
    let mut nb = 0;
    while nb < 256 {
        let nb8 = nb as u8;
        let (n, e, s, w) = (bit(nb8, 0), bit(nb8, 2), bit(nb8, 4), bit(nb8, 6));
        // Two perpendicular 4-neighbours: one vertical and one horizontal.
        let corner = (n || s) && (e || w);
        table[nb] = corner && is_simple(nb as u8);
        nb += 1;
    }
    table
}

/// Whether deleting the centre of this neighbourhood keeps the topology: its foreground
/// neighbours form one 8-connected component, and its background 4-neighbours one
/// 4-connected component (so no hole opens or closes).
/// Neighbour `k` (mod 8, clockwise from north) of a neighbourhood.
const fn bit(nb: u8, k: usize) -> bool {
    (nb >> (k % 8)) & 1 == 1
}

const fn is_simple(nb: u8) -> bool {
    // Hall's crossing number: the number of 8-connected foreground components in the ring,
    // counted side by side (a 4-neighbour that is background followed by foreground). It is 0
    // for an interior pixel, whose removal would open a hole.
    let mut crossings = 0;
    let mut side = 0;
    while side < 4 {
        if !bit(nb, 2 * side) && (bit(nb, 2 * side + 1) || bit(nb, 2 * side + 2)) {
            crossings += 1;
        }
        side += 1;
    }
    crossings == 1
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::GrayImage;
    use imageproc::gray_image;

    fn components8(img: &BitImage) -> usize {
        let (w, h) = img.dimensions();
        let mut seen = vec![false; (w * h) as usize];
        let mut count = 0;
        for (x, y) in img.ones() {
            if seen[(y * w + x) as usize] {
                continue;
            }
            count += 1;
            let mut stack = vec![(x, y)];
            seen[(y * w + x) as usize] = true;
            while let Some((cx, cy)) = stack.pop() {
                for dy in -1i32..=1 {
                    for dx in -1i32..=1 {
                        let (nx, ny) = (cx as i32 + dx, cy as i32 + dy);
                        if nx < 0 || ny < 0 || nx >= w as i32 || ny >= h as i32 {
                            continue;
                        }
                        let (nx, ny) = (nx as u32, ny as u32);
                        if img.get(nx, ny) && !seen[(ny * w + nx) as usize] {
                            seen[(ny * w + nx) as usize] = true;
                            stack.push((nx, ny));
                        }
                    }
                }
            }
        }
        count
    }

    /// One pixel wide: no 2×2 block and no pixel with two perpendicular 4-neighbours that
    /// could go without changing connectivity.
    fn assert_one_pixel_wide(img: &BitImage) {
        let (w, h) = img.dimensions();
        for (x, y) in img.ones() {
            if x + 1 < w && y + 1 < h {
                assert!(
                    !(img.get(x + 1, y) && img.get(x, y + 1) && img.get(x + 1, y + 1)),
                    "2x2 block at ({x},{y})\n{img:?}"
                );
            }
            assert!(
                !STAIRCASE[neighbourhood(img, x, y, w, h) as usize],
                "staircase at ({x},{y})\n{img:?}"
            );
        }
    }

    fn draw_thick_line(img: &mut BitImage, (x0, y0): (f64, f64), (x1, y1): (f64, f64), half: f64) {
        let (w, h) = img.dimensions();
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len2 = dx * dx + dy * dy;
        for y in 0..h {
            for x in 0..w {
                let t = (((x as f64 - x0) * dx + (y as f64 - y0) * dy) / len2).clamp(0.0, 1.0);
                let (px, py) = (x0 + t * dx - x as f64, y0 + t * dy - y as f64);
                if px * px + py * py <= half * half {
                    img.set(x, y, true);
                }
            }
        }
    }

    #[test]
    fn thick_lines_become_one_pixel_lines_with_their_length() {
        let mut scratch = Thinning::new();
        for (a, b) in [
            ((5.0, 20.0), (90.0, 20.0)),
            ((5.0, 5.0), (70.0, 60.0)),
            ((10.0, 60.0), (80.0, 30.0)),
        ] {
            let mut img = BitImage::new(100, 70);
            draw_thick_line(&mut img, a, b, 3.0);
            let before = components8(&img);
            thin_in_place(&mut img, &mut scratch);
            assert_eq!(components8(&img), before);
            assert_one_pixel_wide(&img);
            // The centre line keeps most of the length (ends shorten by about the half width).
            let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
            let chebyshev = (b.0 - a.0).abs().max((b.1 - a.1).abs());
            let n = img.count_ones() as f64;
            assert!(
                n >= chebyshev - 8.0 && n <= len + 2.0,
                "{n} pixels for {a:?}-{b:?}\n{img:?}"
            );
            // Every remaining pixel lies near the centre line.
            for (x, y) in img.ones() {
                let (dx, dy) = (b.0 - a.0, b.1 - a.1);
                let d = ((x as f64 - a.0) * dy - (y as f64 - a.1) * dx).abs() / len;
                assert!(d <= 1.0, "({x},{y}) is {d} px off the centre line");
            }
        }
    }

    #[test]
    fn two_pixel_diagonals_and_small_squares_survive() {
        let mut scratch = Thinning::new();
        let mut img = BitImage::new(20, 20);
        for i in 2..17 {
            img.set(i, i, true);
            img.set(i + 1, i, true);
        }
        thin_in_place(&mut img, &mut scratch);
        assert_eq!(components8(&img), 1);
        assert!(img.count_ones() >= 12, "{img:?}");
        assert_one_pixel_wide(&img);

        let mut square = BitImage::from_gray(
            &gray_image!(0, 0, 0, 0; 0, 255, 255, 0; 0, 255, 255, 0; 0, 0, 0, 0),
        );
        thin_in_place(&mut square, &mut scratch);
        assert_eq!(square.count_ones(), 1);
    }

    #[test]
    fn a_ring_keeps_its_hole_and_a_junction_its_three_arms() {
        let mut scratch = Thinning::new();
        let gray = GrayImage::from_fn(60, 60, |x, y| {
            let d = ((x as f64 - 30.0).powi(2) + (y as f64 - 30.0).powi(2)).sqrt();
            image::Luma([if (14.0..=19.0).contains(&d) { 255 } else { 0 }])
        });
        let mut ring = BitImage::from_gray(&gray);
        thin_in_place(&mut ring, &mut scratch);
        assert_one_pixel_wide(&ring);
        assert_eq!(components8(&ring), 1);
        // The hole survives: the centre is still enclosed (background component count 2).
        let mut inverse = BitImage::new(60, 60);
        for y in 0..60 {
            for x in 0..60 {
                inverse.set(x, y, !ring.get(x, y));
            }
        }
        // 4-connected background components: count with a flood fill from the centre.
        let mut seen = vec![false; 3600];
        let mut stack = vec![(30u32, 30u32)];
        seen[30 * 60 + 30] = true;
        let mut reached_border = false;
        while let Some((x, y)) = stack.pop() {
            if x == 0 || y == 0 || x == 59 || y == 59 {
                reached_border = true;
            }
            for (dx, dy) in [(0i32, -1i32), (1, 0), (0, 1), (-1, 0)] {
                let (nx, ny) = ((x as i32 + dx) as u32, (y as i32 + dy) as u32);
                if nx < 60 && ny < 60 && inverse.get(nx, ny) && !seen[(ny * 60 + nx) as usize] {
                    seen[(ny * 60 + nx) as usize] = true;
                    stack.push((nx, ny));
                }
            }
        }
        assert!(!reached_border, "the ring opened\n{ring:?}");

        // A Y junction: three thick arms from the centre.
        let mut y = BitImage::new(80, 80);
        for end in [(40.0, 5.0), (8.0, 70.0), (72.0, 70.0)] {
            draw_thick_line(&mut y, (40.0, 45.0), end, 2.5);
        }
        thin_in_place(&mut y, &mut scratch);
        assert_one_pixel_wide(&y);
        assert_eq!(components8(&y), 1);
        let (w, h) = y.dimensions();
        let ends = y
            .ones()
            .filter(|&(x, yy)| neighbourhood(&y, x, yy, w, h).count_ones() == 1)
            .count();
        assert_eq!(ends, 3, "{y:?}");
    }

    #[test]
    fn lines_across_word_boundaries_and_borders() {
        let mut scratch = Thinning::new();
        let mut img = BitImage::new(200, 9);
        for y in 0..9 {
            for x in 0..200 {
                if (2..7).contains(&y) {
                    img.set(x, y, true);
                }
            }
        }
        thin_in_place(&mut img, &mut scratch);
        assert_one_pixel_wide(&img);
        assert_eq!(components8(&img), 1);
        // A horizontal bar thins to its middle row, over nearly its whole length.
        assert!(img.count_ones() >= 190, "{}", img.count_ones());
        assert!(img.ones().all(|(_, y)| y == 4), "{img:?}");
    }

    /// The definition, one pixel at a time on whole-image passes: Guo–Hall's rule on a copy
    /// of the image taken before each subiteration, then staircases in raster order.
    fn thin_by_definition(img: &mut BitImage) {
        let (w, h) = img.dimensions();
        loop {
            let mut any = false;
            for subiteration in 0..2 {
                let before = img.clone();
                for (x, y) in before.ones().collect::<Vec<_>>() {
                    let nb = neighbourhood(&before, x, y, w, h);
                    let planes: [u64; 8] = std::array::from_fn(|k| ((nb >> k) & 1) as u64);
                    let deleted = if subiteration == 0 {
                        deletable::<0>(planes)
                    } else {
                        deletable::<1>(planes)
                    };
                    if deleted & 1 == 1 {
                        img.set(x, y, false);
                        any = true;
                    }
                }
            }
            if !any {
                break;
            }
        }
        for (x, y) in img.clone().ones() {
            if STAIRCASE[neighbourhood(img, x, y, w, h) as usize] {
                img.set(x, y, false);
            }
        }
    }

    #[test]
    fn change_tracking_thins_exactly_like_whole_image_passes() {
        let mut scratch = Thinning::new();
        let mut state = 7u32;
        for (w, h) in [(150, 60), (64, 64), (70, 9)] {
            for round in 0..3 {
                // Random thick strokes of several widths, crossing word boundaries.
                let mut img = BitImage::new(w, h);
                for _ in 0..6 + round {
                    let mut next = |m: u32| {
                        state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                        ((state >> 16) % m) as f64
                    };
                    let (a, b) = ((next(w), next(h)), (next(w), next(h)));
                    let half = 0.8 + next(5);
                    if a != b {
                        draw_thick_line(&mut img, a, b, half);
                    }
                }
                let mut want = img.clone();
                thin_by_definition(&mut want);
                thin_in_place(&mut img, &mut scratch);
                assert_eq!(img, want, "{w}x{h} round {round}");
            }
        }
    }

    #[test]
    fn simple_table_agrees_with_definitions() {
        // An end pixel of a line is simple, a pixel in the middle of a straight line is not.
        assert!(is_simple(0b0000_0001));
        assert!(!is_simple(0b0001_0001));
        // Interior pixel: not simple.
        assert!(!is_simple(0xff));
        // Staircase corner: N and E set.
        assert!(STAIRCASE[0b0000_0101]);
        // The centre of a cross and the middle of a straight line stay.
        assert!(!STAIRCASE[0b0101_0101]);
        assert!(!STAIRCASE[0b0001_0001]);
    }
}
