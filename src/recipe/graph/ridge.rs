//! Binarisation of the `graph` recipe: automatic polarity, the ridge response (how much a pixel
//! stands above both of its neighbours at a fixed distance across a wall) and its threshold.
//!
//! A ridge test rather than a grey-level threshold because walls are thin lines: uneven light
//! and glare shift both sides of a wall together and cancel, while the wide grey wall faces and
//! the faint bottom-edge lattice of a tall block are not brighter than *both* sides.

use crate::recipe::vision::binary::BitImage;
use crate::recipe::vision::resize_for_overwrite;

/// Smooths `src` into `out` with a separable [1 2 1]/4 kernel (edges replicated), so the ridge
/// test and the polarity vote are not driven by single noisy pixels or JPEG blocks. `tmp`
/// holds one row of vertical sums.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::ridge::smooth;
/// let img = gray_image!(0, 0, 0; 0, 160, 0; 0, 0, 0);
/// let mut out = Vec::new();
/// smooth(img.as_raw(), 3, 3, &mut Vec::new(), &mut out);
/// assert_eq!(out, vec![10, 20, 10, 20, 40, 20, 10, 20, 10]);
/// ```
pub fn smooth(src: &[u8], width: usize, height: usize, tmp: &mut Vec<u16>, out: &mut Vec<u8>) {
    // Every pixel is written below.
    resize_for_overwrite(out, width * height);
    if width == 0 || height == 0 {
        return;
    }
    tmp.clear();
    tmp.resize(width, 0);
    let row = |y: usize| &src[y * width..(y + 1) * width];
    for (y, dst) in out.chunks_exact_mut(width).enumerate() {
        let (up, mid, down) = (
            row(y.saturating_sub(1)),
            row(y),
            row((y + 1).min(height - 1)),
        );
        // Vertical first, on whole rows, so the loop is plain element-wise arithmetic.
        for (((t, &u), &m), &d) in tmp.iter_mut().zip(up).zip(mid).zip(down) {
            *t = u as u16 + 2 * m as u16 + d as u16;
        }
        let t = &tmp[..];
        let round = |l: u16, c: u16, r: u16| ((l + 2 * c + r + 8) >> 4) as u8;
        if width == 1 {
            dst[0] = round(t[0], t[0], t[0]);
            continue;
        }
        dst[0] = round(t[0], t[0], t[1]);
        dst[width - 1] = round(t[width - 2], t[width - 1], t[width - 1]);
        for (((o, &l), &c), &r) in dst[1..width - 1]
            .iter_mut()
            .zip(&t[..width - 2])
            .zip(&t[1..width - 1])
            .zip(&t[2..])
        {
            *o = round(l, c, r);
        }
    }
}

/// The ridge response of row `y` for the pixels `d..width - d` into `out` (as long as that
/// span), both neighbours at distance `d` along each of the four directions (horizontal,
/// vertical, both diagonals). Needs `d <= y < height - d`.
#[inline]
fn ridge_row(src: &[u8], width: usize, y: usize, d: usize, bright: bool, out: &mut [u8]) {
    let n = width - 2 * d;
    let row = |r: usize, x0: usize| &src[r * width + x0..r * width + x0 + n];
    let (up_l, up_c, up_r) = (row(y - d, 0), row(y - d, d), row(y - d, 2 * d));
    let (mid_l, c, mid_r) = (row(y, 0), row(y, d), row(y, 2 * d));
    let (dn_l, dn_c, dn_r) = (row(y + d, 0), row(y + d, d), row(y + d, 2 * d));
    let out = &mut out[..n];
    // Pairs across the centre: W–E, N–S, NW–SE, SW–NE. With u8 saturating arithmetic
    // min(c - a, c - b) clamped at zero is c - max(a, b), saturated.
    for i in 0..n {
        let pairs = [
            (mid_l[i], mid_r[i]),
            (up_c[i], dn_c[i]),
            (up_l[i], dn_r[i]),
            (dn_l[i], up_r[i]),
        ];
        let mut best = 0u8;
        for (a, b) in pairs {
            let r = if bright {
                c[i].saturating_sub(a.max(b))
            } else {
                a.min(b).saturating_sub(c[i])
            };
            best = best.max(r);
        }
        out[i] = best;
    }
}

/// Ridge response at distance `d`: for each pixel the largest, over four directions, of
/// `min(v(p) - v(p - d·u), v(p) - v(p + d·u))`, clamped at zero, where `v` is the grey value
/// (bright walls) or its inverse (dark walls). Pixels closer than `d` to the border get zero.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::ridge::ridge_response;
/// let img = gray_image!(
///     10, 10, 90, 10, 10;
///     10, 10, 90, 10, 10;
///     10, 10, 90, 10, 10;
///     10, 10, 90, 10, 10;
///     10, 10, 90, 10, 10);
/// let mut out = Vec::new();
/// ridge_response(img.as_raw(), 5, 5, 2, true, &mut out);
/// assert_eq!(out[2 * 5 + 2], 80); // the wall's centre
/// assert_eq!(out[2 * 5 + 1], 0); // beside it
/// ```
pub fn ridge_response(
    src: &[u8],
    width: usize,
    height: usize,
    d: usize,
    bright: bool,
    out: &mut Vec<u8>,
) {
    resize_for_overwrite(out, width * height);
    if width <= 2 * d || height <= 2 * d {
        out.fill(0);
        return;
    }
    // Only the band closer than `d` to the border is cleared: `ridge_row` writes the rest.
    out[..d * width].fill(0);
    out[(height - d) * width..].fill(0);
    for y in d..height - d {
        out[y * width..y * width + d].fill(0);
        out[(y + 1) * width - d..(y + 1) * width].fill(0);
    }
    for y in d..height - d {
        ridge_row(src, width, y, d, bright, &mut out[y * width + d..]);
    }
}

/// Adds the outward step of dark walls to `out` (the larger of the two is kept): for each
/// pixel, the largest over four directions of `v(p + d·u) - v(p)`, clamped at zero, where `u`
/// points away from `centre` (the principal point) along that direction.
///
/// A tall block seen from above shows, beside each top edge, the band of inner face between
/// it and the bottom edge, on the side toward the principal point. On a light table that band
/// mirrors the panel a little darker, so a wall wider than `2d` is no ridge: both of its sides
/// are not brighter. Its top edge is still where the frame turns bright going outward, and
/// only there (the bottom edge turns bright going inward), so the one-sided test finds the
/// top edges of bands of any width and leaves their bottom edges alone. Near the centre,
/// where there is no band, a thin dark line is brighter outward too, and gives the same
/// response as the ridge test. Pixels closer than `d` to the border are left as they are.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::ridge::add_outward_step;
/// // A band (grey 150) on a panel (230), right of the centre: its outer side steps up.
/// let img = gray_image!(
///     230, 230, 150, 150, 150, 230, 230, 230;
///     230, 230, 150, 150, 150, 230, 230, 230;
///     230, 230, 150, 150, 150, 230, 230, 230);
/// let mut out = vec![0u8; 24];
/// add_outward_step(img.as_raw(), 8, 3, 1, [0.0, 1.0], &mut out);
/// assert_eq!(out[8 + 4], 80); // the band's outer column
/// assert_eq!(out[8 + 2], 0); // its inner column: the step goes the other way
/// ```
pub fn add_outward_step(
    src: &[u8],
    width: usize,
    height: usize,
    d: usize,
    centre: [f32; 2],
    out: &mut [u8],
) {
    if width <= 2 * d || height <= 2 * d {
        return;
    }
    let (cx, cy) = (centre[0], centre[1]);
    let di = d as isize;
    let wi = width as isize;
    let (x0, x1) = (d, width - d);
    for y in d..height - d {
        let ry = y as f32 - cy;
        // The outward neighbour along each direction (horizontal, vertical, the two
        // diagonals) flips side where the row crosses the line through the centre
        // perpendicular to it. Each flip is found with the same f32 test a per-pixel loop
        // would make, so the row splits into at most four runs of fixed offsets, which the
        // compiler vectorises (a per-pixel choice of offsets did not).
        let left_of = |x: usize| (x as f32 - cx) < 0.0;
        let above_falling = |x: usize| (x as f32 - cx) + ry < 0.0;
        let above_rising = |x: usize| (x as f32 - cx) - ry < 0.0;
        let mut cuts = [
            x0,
            first_false(x0, x1, left_of),
            first_false(x0, x1, above_falling),
            first_false(x0, x1, above_rising),
            x1,
        ];
        cuts.sort_unstable();
        let vertical = if ry < 0.0 { -di * wi } else { di * wi };
        let row = y * width;
        for run in cuts.windows(2) {
            let (a, b) = (run[0], run[1]);
            if a == b {
                continue;
            }
            let horizontal = if left_of(a) { -di } else { di };
            let falling = if above_falling(a) {
                -di * (wi + 1)
            } else {
                di * (wi + 1)
            };
            let rising = if above_rising(a) {
                -di * (1 - wi)
            } else {
                di * (1 - wi)
            };
            let (start, len) = (row + a, b - a);
            let centres = &src[start..start + len];
            let dst = &mut out[start..start + len];
            for step in [horizontal, vertical, falling, rising] {
                let from = (start as isize + step) as usize;
                let outward = &src[from..from + len];
                for ((o, &c), &n) in dst.iter_mut().zip(centres).zip(outward) {
                    *o = (*o).max(n.saturating_sub(c));
                }
            }
        }
    }
}

/// The first `x` in `lo..hi` where `holds` is false, `hi` when it holds throughout; `holds`
/// must be true then false along the range (a monotone test).
fn first_false(lo: usize, hi: usize, holds: impl Fn(usize) -> bool) -> usize {
    let (mut lo, mut hi) = (lo, hi);
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        if holds(mid) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Share of the sampled neighbour pairs whose differences form the tails that
/// [`shadow_direction`] compares: the sharpest steps of the frame, a few pixels per wall.
const STEP_TAIL: f64 = 0.005;

/// Length of [`shadow_direction`]'s vector (the log ratios of sharp falls to sharp rises)
/// from which the frame shows the shadows of a key light on a lit face sheet: calibration
/// scenes 4 and 6 give 0.62-0.69; the dev set, the presets at seed 500 and `3d_above` seeds
/// 11-50 at most 0.19 (their ridges fall as sharply as they rise); a camera tilted 10° over
/// a block lit from above, whose bands of inner face all lie on one side, up to 0.46
/// (`3d_tilt` even seeds 12-50 and 100, 102).
pub const MIN_SHADOW_ASYMMETRY: f32 = 0.55;

/// Shadows fall on a lit face sheet only where the sheet fills the cells: the frame's median
/// grey is then at least this share of its 99th percentile (scenes 4 and 6: 0.68 and 0.73).
/// Where the cells show the table or lie in their own shadow it is lower (0.19-0.54 on the
/// dev set, the presets at seed 500 and `3d_above` seeds 11-50; 0.51 on scene 11 and under
/// 0.46 on scene 23, a tilted camera over narrow deep cells whose bands give an asymmetry of
/// 0.59).
pub const MIN_LIT_SHEET: f32 = 0.6;

/// The unit direction in which the walls' shadows fall, when the frame shows them as sharp
/// steps: `None` on a frame whose sharp steps fall as often as they rise.
///
/// A key light over a face sheet bonded under the cells throws each wall's shadow onto the
/// lit sheet on the side away from the light: across the wall the frame falls from the lit
/// sheet to the shadow within the blur, and rises again at the shadow's far edge, a
/// penumbra that widens with the distance from the wall. Along the shadows' direction the
/// sharpest one-pixel falls are therefore stronger than the sharpest rises, and across them
/// the two are alike; a ridge (a wall's top edge) falls and rises alike. For each of the
/// four directions (horizontal, vertical, both diagonals) the log of the ratio of the two
/// tails of the neighbour differences weighs that direction's unit vector; the sum points
/// where the shadows fall. Only a frame whose median grey is near its bright level (the lit
/// sheet fills the cells, [`MIN_LIT_SHEET`]) is asked: a camera tilted over a block with
/// dark cells shows asymmetric steps too, the bottom edges of bands that all lie on one
/// side. Sampled on every fourth row of `src` (the smoothed frame).
///
/// ```
/// use honeycombd::recipe::graph::ridge::shadow_direction;
/// // Walls every 12 px; right of each a shadow (90) from a sharp fall that ends 6 px on
/// // in a soft rise back to the lit sheet (160).
/// let row: Vec<u8> = (0..48)
///     .map(|x| match x % 12 {
///         0 => 170,
///         1..=5 => 90,
///         6 => 110,
///         7 => 125,
///         8 => 140,
///         _ => 160,
///     })
///     .collect();
/// let img: Vec<u8> = (0..16).flat_map(|_| row.iter().copied()).collect();
/// let [sx, sy] = shadow_direction(&img, 48, 16).unwrap();
/// assert!(sx > 0.9 && sy.abs() < 0.3, "{sx} {sy}");
/// // The same walls without shadows: bright lines on the sheet.
/// let ridges: Vec<u8> = (0..16 * 48).map(|i| if i % 12 == 0 { 170 } else { 160 }).collect();
/// assert_eq!(shadow_direction(&ridges, 48, 16), None);
/// ```
pub fn shadow_direction(src: &[u8], width: usize, height: usize) -> Option<[f32; 2]> {
    if width < 3 || height < 3 {
        return None;
    }
    let mut levels = [0u32; 256];
    for y in (1..height - 1).step_by(4) {
        for &v in &src[y * width..(y + 1) * width] {
            levels[v as usize] += 1;
        }
    }
    let total: u32 = levels.iter().sum();
    let level_at = |share: f64| {
        let want = (share * total as f64).ceil() as u32;
        let mut seen = 0u32;
        levels
            .iter()
            .position(|&c| {
                seen += c;
                seen >= want
            })
            .unwrap_or(255) as f32
    };
    if level_at(0.5) < MIN_LIT_SHEET * level_at(0.99) {
        return None;
    }
    let mut sum = [0f64; 2];
    for (dx, dy) in [(1isize, 0isize), (0, 1), (1, 1), (1, -1)] {
        let (mut falls, mut rises) = ([0u32; 256], [0u32; 256]);
        let offset = dy * width as isize + dx;
        for y in (1..height - 1).step_by(4) {
            let row = y * width;
            for x in 1..width - 1 {
                let c = src[row + x];
                let next = src[((row + x) as isize + offset) as usize];
                falls[c.saturating_sub(next) as usize] += 1;
                rises[next.saturating_sub(c) as usize] += 1;
            }
        }
        let (fall, rise) = (tail_mean(&falls, STEP_TAIL), tail_mean(&rises, STEP_TAIL));
        if fall <= 0.0 || rise <= 0.0 {
            continue;
        }
        let weight = (fall / rise).ln() / ((dx * dx + dy * dy) as f64).sqrt();
        sum[0] += weight * dx as f64;
        sum[1] += weight * dy as f64;
    }
    let length = sum[0].hypot(sum[1]) as f32;
    (length >= MIN_SHADOW_ASYMMETRY).then(|| {
        [
            (sum[0] / length as f64) as f32,
            (sum[1] / length as f64) as f32,
        ]
    })
}

/// Directions within this angle's cosine of the shadows' get the shadow step (the nearest of
/// the four and its two neighbours; the one across the shadows sees no step).
pub const SHADOW_STEP_COS: f32 = 0.38;

/// Which way the walls' shadows (falling along the unit vector `shadow`) lie along the unit
/// vector `direction`: 1.0 with it, -1.0 against it, 0.0 when it runs across them (its
/// cosine with them under [`SHADOW_STEP_COS`]). The shadow step is sought, and a wall fitted
/// on its shadow's shoulder, only along directions that see the fall.
///
/// ```
/// use honeycombd::recipe::graph::ridge::shadow_side;
/// assert_eq!(shadow_side([1.0, 0.0], [0.8, 0.6]), 1.0);
/// assert_eq!(shadow_side([0.0, -1.0], [0.8, 0.6]), -1.0);
/// assert_eq!(shadow_side([0.6, -0.8], [0.8, 0.6]), 0.0);
/// ```
pub fn shadow_side(direction: [f32; 2], shadow: [f32; 2]) -> f32 {
    let cos = direction[0] * shadow[0] + direction[1] * shadow[1];
    if cos.abs() >= SHADOW_STEP_COS {
        cos.signum()
    } else {
        0.0
    }
}

/// Adds the shadow step to the bright ridge response `out` (the larger of the two is kept):
/// for each pixel, the largest over the directions `u` near `shadow` (the unit direction in
/// which the walls' shadows fall, see [`shadow_direction`]) of
/// `min(v(p) - v(p + 2u), v(p) - v(p + d·u))`, clamped at zero.
///
/// A wall whose shadow falls on a lit face sheet shows no ridge, only the fall from the lit
/// sheet on its side toward the light to its shadow: the one-sided test finds that fall on
/// its bright side, within two pixels (so a soft fall is no wall), and only where the
/// frame stays dark `d` on (so a lit strip is no shadow). The shadow's far edge rises along
/// `u` and gives nothing. Pixels closer than `d` to the border are left as they are.
///
/// ```
/// use honeycombd::recipe::graph::ridge::add_shadow_steps;
/// // The lit sheet (160) falls to a shadow (90) right of column 2; the test reaches 2 px.
/// let img = image::GrayImage::from_fn(8, 5, |x, _| image::Luma([if x <= 2 { 160 } else { 90 }]));
/// let mut out = vec![0u8; 40];
/// add_shadow_steps(img.as_raw(), 8, 5, 2, [1.0, 0.0], &mut out);
/// assert_eq!(&out[16..24], &[0, 0, 70, 0, 0, 0, 0, 0]);
/// // Lit toward the other side, the same fall is a shadow's far edge: no step.
/// let mut out = vec![0u8; 40];
/// add_shadow_steps(img.as_raw(), 8, 5, 2, [-1.0, 0.0], &mut out);
/// assert!(out.iter().all(|&v| v == 0));
/// ```
pub fn add_shadow_steps(
    src: &[u8],
    width: usize,
    height: usize,
    d: usize,
    shadow: [f32; 2],
    out: &mut [u8],
) {
    let d = d.max(2);
    if width <= 2 * d || height <= 2 * d {
        return;
    }
    let diagonal = std::f32::consts::FRAC_1_SQRT_2;
    for (dx, dy, norm) in [
        (1isize, 0isize, 1.0),
        (0, 1, 1.0),
        (1, 1, diagonal),
        (1, -1, diagonal),
    ] {
        let sign = shadow_side([dx as f32 * norm, dy as f32 * norm], shadow) as isize;
        if sign == 0 {
            continue;
        }
        let step = sign * (dy * width as isize + dx);
        let (near, far) = (2 * step, d as isize * step);
        let len = width - 2 * d;
        for y in d..height - d {
            let start = y * width + d;
            let centres = &src[start..start + len];
            let near_row = &src[(start as isize + near) as usize..][..len];
            let far_row = &src[(start as isize + far) as usize..][..len];
            let dst = &mut out[start..start + len];
            for (((o, &c), &a), &b) in dst.iter_mut().zip(centres).zip(near_row).zip(far_row) {
                *o = (*o).max(c.saturating_sub(a).min(c.saturating_sub(b)));
            }
        }
    }
}

/// Distance at which the polarity is voted (at most the ridge distance): the reach of a top
/// edge, a foil of 0.4-3 px under the optics' blur. A band wider than twice the distance gives
/// no ridge response, so shadows of the walls on a face sheet lit from above (dark bands of
/// 8-15 px) and lit inner faces do not outvote the thin bright edges beside them (at 5 px the
/// shadows did: scene seed 6, dark 49.1 against bright 45.6; at 2 px bright 20.7 against
/// 16.3). Walls of drawn frames up to 7.6 px wide, light-table foils and blurred foils keep
/// their polarity at 2 px (dev set, presets, 3D presets).
pub const VOTE_DISTANCE: usize = 2;

/// Decides the polarity: `true` when walls are brighter than their surroundings. Votes with
/// the strong tail of the ridge response at distance `d` of both polarities on every eighth
/// row: cell interiors are wide plateaus and give no response in either polarity, walls give a
/// strong one only in theirs. `scratch` holds one row of each polarity's response.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::ridge::walls_are_bright;
/// let bright = gray_image!(
///     10, 10, 90, 10, 10;
///     10, 10, 90, 10, 10;
///     10, 10, 90, 10, 10);
/// assert!(walls_are_bright(bright.as_raw(), 5, 3, 1, &mut Vec::new()));
/// let dark = gray_image!(
///     90, 90, 10, 90, 90;
///     90, 90, 10, 90, 90;
///     90, 90, 10, 90, 90);
/// assert!(!walls_are_bright(dark.as_raw(), 5, 3, 1, &mut Vec::new()));
/// ```
pub fn walls_are_bright(
    src: &[u8],
    width: usize,
    height: usize,
    d: usize,
    scratch: &mut Vec<u8>,
) -> bool {
    let mut hist = [[0u32; 256]; 2];
    if width <= 2 * d || height <= 2 * d {
        return true;
    }
    let n = width - 2 * d;
    scratch.clear();
    scratch.resize(2 * n, 0);
    let (bright_row, dark_row) = scratch.split_at_mut(n);
    for y in (d..height - d).step_by(8) {
        ridge_row(src, width, y, d, true, bright_row);
        ridge_row(src, width, y, d, false, dark_row);
        for (&b, &k) in bright_row.iter().zip(dark_row.iter()) {
            hist[0][b as usize] += 1;
            hist[1][k as usize] += 1;
        }
    }
    tail_mean(&hist[0], 0.05) >= tail_mean(&hist[1], 0.05)
}

/// Packs `response >= level` into `out` (resized to `width`×`height`), 64 pixels per word.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::ridge::threshold_bits;
/// use honeycombd::recipe::vision::binary::BitImage;
/// let response = gray_image!(0, 30, 12; 11, 0, 200);
/// let mut out = BitImage::default();
/// threshold_bits(response.as_raw(), 3, 2, 12, &mut out);
/// assert_eq!(out.to_gray(), gray_image!(0, 255, 255; 0, 0, 255));
/// ```
pub fn threshold_bits(response: &[u8], width: usize, height: usize, level: u8, out: &mut BitImage) {
    out.resize(width as u32, height as u32);
    if width == 0 {
        return;
    }
    for (y, src) in response.chunks_exact(width).take(height).enumerate() {
        for (word, chunk) in out.row_mut(y as u32).iter_mut().zip(src.chunks(64)) {
            *word = pack_at_least(chunk, level);
        }
    }
}

/// Bit i set where `chunk[i] >= level` (at most 64 values).
#[inline]
fn pack_at_least(chunk: &[u8], level: u8) -> u64 {
    let mut flags = [0u8; 64];
    for (f, &v) in flags.iter_mut().zip(chunk) {
        *f = (v >= level) as u8;
    }
    let mut word = 0u64;
    for (k, group) in flags.chunks_exact(8).enumerate() {
        let bytes = u64::from_le_bytes(group.try_into().expect("8 bytes"));
        // Each byte is 0 or 1; the multiplication gathers byte i into bit 56 + i.
        let bits = bytes.wrapping_mul(0x0102_0408_1020_4080) >> 56;
        word |= bits << (8 * k);
    }
    word
}

/// Mean of the top `share` of a histogram's samples.
fn tail_mean(hist: &[u32; 256], share: f64) -> f64 {
    let total: u64 = hist.iter().map(|&c| c as u64).sum();
    let want = ((total as f64 * share).ceil() as u64).max(1);
    let (mut taken, mut sum) = (0u64, 0f64);
    for v in (0..256).rev() {
        let take = (hist[v] as u64).min(want - taken);
        taken += take;
        sum += take as f64 * v as f64;
        if taken == want {
            break;
        }
    }
    sum / want as f64
}

/// Otsu's threshold of the non-zero part of a response histogram: the level that best splits
/// wall responses from noise responses, for `response >= level` (one above the vision
/// library's class boundary, so 1 when nothing splits), 255 when every response is zero.
pub fn otsu_nonzero(values: &[u8]) -> u8 {
    // Four histograms so that runs of equal values do not serialise on one counter.
    let mut parts = [[0u32; 256]; 4];
    let mut quads = values.chunks_exact(4);
    for q in &mut quads {
        for (part, &v) in parts.iter_mut().zip(q) {
            part[v as usize] += 1;
        }
    }
    for &v in quads.remainder() {
        parts[0][v as usize] += 1;
    }
    let mut hist = [0u64; 256];
    for (v, count) in hist.iter_mut().enumerate() {
        *count = parts.iter().map(|p| p[v] as u64).sum();
    }
    hist[0] = 0;
    if hist.iter().all(|&count| count == 0) {
        return 255;
    }
    crate::recipe::vision::threshold::otsu_level_of_histogram(&hist).saturating_add(1)
}

/// Robust noise level of an image: the standard deviation that the median absolute difference
/// of horizontally adjacent pixels implies (walls' edges are a minority and do not move the
/// median). Sampled on every fourth row.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::ridge::noise_sigma;
/// let flat = gray_image!(7, 7, 7; 7, 7, 7);
/// assert_eq!(noise_sigma(flat.as_raw(), 3, 2), 0.0);
/// ```
pub fn noise_sigma(src: &[u8], width: usize, height: usize) -> f64 {
    // Two histograms, for even and odd pixels, so that equal differences in a row do not
    // serialise on one counter.
    let mut parts = [[0u32; 256]; 2];
    // The differences of 64 pairs at a time first, a loop that vectorises.
    let mut diffs = [0u8; 64];
    for y in (0..height).step_by(4) {
        let row = &src[y * width..(y + 1) * width];
        let (left, right) = (&row[..width.saturating_sub(1)], &row[1.min(width)..]);
        for (l, r) in left.chunks(64).zip(right.chunks(64)) {
            for ((d, &a), &b) in diffs.iter_mut().zip(l).zip(r) {
                *d = a.abs_diff(b);
            }
            for (k, &d) in diffs[..l.len()].iter().enumerate() {
                parts[k & 1][d as usize] += 1;
            }
        }
    }
    let mut hist = [0u64; 256];
    for (v, count) in hist.iter_mut().enumerate() {
        *count = parts[0][v] as u64 + parts[1][v] as u64;
    }
    let total: u64 = hist.iter().sum();
    let (mut seen, mut median) = (0u64, 0usize);
    for (v, &c) in hist.iter().enumerate() {
        seen += c;
        if 2 * seen >= total {
            median = v;
            break;
        }
    }
    1.4826 * median as f64 / std::f64::consts::SQRT_2
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A noisy image with bright and dark lines, different on every row and column.
    fn test_image(width: usize, height: usize) -> Vec<u8> {
        let mut state = 12345u32;
        (0..width * height)
            .map(|i| {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                let (x, y) = (i % width, i / width);
                let line = if x % 17 == 3 || y % 13 == 5 { 120 } else { 0 };
                let dark = if (x + y) % 23 == 0 { 0 } else { 60 };
                ((state >> 16) % 40) as u8 + line + dark
            })
            .collect()
    }

    #[test]
    fn outward_step_runs_match_the_per_pixel_definition() {
        let (w, h) = (61, 37);
        let src = test_image(w, h);
        for (d, centre) in [
            (2, [30.0, 18.0]),
            (3, [12.25, 30.5]),
            (1, [-400.0, 900.0]),
            (4, [60.5, -3.0]),
            (2, [29.5, 17.5]),
        ] {
            // A small non-zero start: the larger of it and the step is kept.
            let mut got: Vec<u8> = test_image(h, w).iter().map(|v| v / 16).collect();
            let mut want = got.clone();
            add_outward_step(&src, w, h, d, centre, &mut got);
            let di = d as isize;
            for y in d..h - d {
                for x in d..w - d {
                    let (rx, ry) = (x as f32 - centre[0], y as f32 - centre[1]);
                    let side = |negative: bool| if negative { -di } else { di };
                    let steps = [
                        side(rx < 0.0),
                        side(ry < 0.0) * w as isize,
                        side(rx + ry < 0.0) * (w as isize + 1),
                        side(rx - ry < 0.0) * (1 - w as isize),
                    ];
                    let i = (y * w + x) as isize;
                    for step in steps {
                        let n = src[(i + step) as usize].saturating_sub(src[i as usize]);
                        want[i as usize] = want[i as usize].max(n);
                    }
                }
            }
            assert_eq!(got, want, "d {d}, centre {centre:?}");
        }
    }

    #[test]
    fn smooth_matches_the_kernel_with_replicated_edges() {
        let (w, h) = (70, 9);
        let src = test_image(w, h);
        let mut out = Vec::new();
        smooth(&src, w, h, &mut Vec::new(), &mut out);
        let at = |x: isize, y: isize| {
            let (x, y) = (x.clamp(0, w as isize - 1), y.clamp(0, h as isize - 1));
            src[y as usize * w + x as usize] as u32
        };
        for y in 0..h as isize {
            for x in 0..w as isize {
                let mut sum = 0;
                for (dy, ky) in [(-1, 1), (0, 2), (1, 1)] {
                    for (dx, kx) in [(-1, 1), (0, 2), (1, 1)] {
                        sum += ky * kx * at(x + dx, y + dy);
                    }
                }
                assert_eq!(out[y as usize * w + x as usize] as u32, (sum + 8) >> 4);
            }
        }
    }

    #[test]
    fn ridge_response_matches_its_definition_in_both_polarities() {
        let (w, h, d) = (75, 20, 3);
        let src = test_image(w, h);
        for bright in [true, false] {
            let mut out = Vec::new();
            ridge_response(&src, w, h, d, bright, &mut out);
            for y in 0..h {
                for x in 0..w {
                    let mut want = 0i32;
                    if (d..w - d).contains(&x) && (d..h - d).contains(&y) {
                        let v = |x: usize, y: usize| {
                            let g = src[y * w + x] as i32;
                            if bright {
                                g
                            } else {
                                -g
                            }
                        };
                        for (dx, dy) in [(1isize, 0isize), (0, 1), (1, 1), (1, -1)] {
                            let a = v(
                                (x as isize - dx * d as isize) as usize,
                                (y as isize - dy * d as isize) as usize,
                            );
                            let b = v(
                                (x as isize + dx * d as isize) as usize,
                                (y as isize + dy * d as isize) as usize,
                            );
                            want = want.max((v(x, y) - a).min(v(x, y) - b));
                        }
                    }
                    assert_eq!(out[y * w + x] as i32, want, "({x},{y}) bright {bright}");
                }
            }
        }
    }

    #[test]
    fn threshold_bits_packs_every_pixel_across_words() {
        let (w, h) = (130, 3);
        let src = test_image(w, h);
        let mut bits = BitImage::default();
        threshold_bits(&src, w, h, 100, &mut bits);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(bits.get(x as u32, y as u32), src[y * w + x] >= 100);
            }
            assert_eq!(bits.row(y as u32)[2] & !bits.last_word_mask(), 0);
        }
    }

    #[test]
    fn otsu_splits_two_clusters() {
        let mut values = vec![0u8; 1000];
        values.extend(std::iter::repeat_n(10u8, 301));
        values.extend(std::iter::repeat_n(80u8, 103));
        let t = otsu_nonzero(&values);
        assert!(t > 10 && t <= 80, "{t}");
    }
}
