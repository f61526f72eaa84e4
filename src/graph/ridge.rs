//! Binarisation of the `graph` recipe: automatic polarity, the ridge response (how much a pixel
//! stands above both of its neighbours at a fixed distance across a wall) and its threshold.
//!
//! A ridge test rather than a grey-level threshold because walls are thin lines: uneven light
//! and glare shift both sides of a wall together and cancel, while the wide grey wall faces and
//! the faint bottom-edge lattice of a tall block are not brighter than *both* sides.

/// Offsets (dx, dy) of the four directions across which a ridge is tested.
const DIRECTIONS: [(isize, isize); 4] = [(1, 0), (0, 1), (1, 1), (1, -1)];

/// Smooths `src` into `out` with a separable [1 2 1]/4 kernel (edges replicated), so the ridge
/// test and the polarity vote are not driven by single noisy pixels or JPEG blocks.
pub fn smooth(src: &[u8], width: usize, height: usize, tmp: &mut Vec<u16>, out: &mut Vec<u8>) {
    tmp.clear();
    tmp.resize(width * height, 0);
    out.clear();
    out.resize(width * height, 0);
    for y in 0..height {
        let row = &src[y * width..(y + 1) * width];
        let dst = &mut tmp[y * width..(y + 1) * width];
        for x in 0..width {
            let l = row[x.saturating_sub(1)] as u16;
            let r = row[(x + 1).min(width - 1)] as u16;
            dst[x] = l + 2 * row[x] as u16 + r;
        }
    }
    for y in 0..height {
        let up = &tmp[y.saturating_sub(1) * width..][..width];
        let mid = &tmp[y * width..][..width];
        let down = &tmp[(y + 1).min(height - 1) * width..][..width];
        let dst = &mut out[y * width..(y + 1) * width];
        for x in 0..width {
            dst[x] = ((up[x] + 2 * mid[x] + down[x] + 8) >> 4) as u8;
        }
    }
}

/// Ridge response at distance `d`: for each pixel the largest, over four directions, of
/// `min(v(p) - v(p - d·u), v(p) - v(p + d·u))`, clamped at zero, where `v` is the grey value
/// (bright walls) or its inverse (dark walls). Pixels closer than `d` to the border get zero.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::graph::ridge::ridge_response;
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
    out.clear();
    out.resize(width * height, 0);
    if width <= 2 * d || height <= 2 * d {
        return;
    }
    let offsets: [isize; 4] = DIRECTIONS.map(|(dx, dy)| (dy * width as isize + dx) * d as isize);
    for y in d..height - d {
        for x in d..width - d {
            let p = y * width + x;
            let c = src[p] as i16;
            let mut best = 0i16;
            for &o in &offsets {
                let a = src[(p as isize - o) as usize] as i16;
                let b = src[(p as isize + o) as usize] as i16;
                let r = if bright {
                    (c - a).min(c - b)
                } else {
                    (a - c).min(b - c)
                };
                best = best.max(r);
            }
            out[p] = best as u8;
        }
    }
}

/// Decides the polarity: `true` when walls are brighter than their surroundings. Votes with
/// the strong tail of the ridge response of both polarities on a subsample of rows: cell
/// interiors are wide plateaus and give no response in either polarity, walls give a strong one
/// only in theirs.
pub fn walls_are_bright(src: &[u8], width: usize, height: usize, d: usize) -> bool {
    let mut hist = [[0u32; 256]; 2];
    if width <= 2 * d || height <= 2 * d {
        return true;
    }
    for y in (d..height - d).step_by(4) {
        for x in d..width - d {
            let p = y * width + x;
            let c = src[p] as i16;
            let mut best = [0i16; 2];
            for (dx, dy) in DIRECTIONS {
                let o = (dy * width as isize + dx) * d as isize;
                let a = src[(p as isize - o) as usize] as i16;
                let b = src[(p as isize + o) as usize] as i16;
                best[0] = best[0].max((c - a).min(c - b));
                best[1] = best[1].max((a - c).min(b - c));
            }
            hist[0][best[0].max(0) as usize] += 1;
            hist[1][best[1].max(0) as usize] += 1;
        }
    }
    tail_mean(&hist[0], 0.05) >= tail_mean(&hist[1], 0.05)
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
/// wall responses from noise responses.
pub fn otsu_nonzero(values: &[u8]) -> u8 {
    let mut hist = [0u64; 256];
    for &v in values {
        hist[v as usize] += 1;
    }
    hist[0] = 0;
    let total: u64 = hist.iter().sum();
    if total == 0 {
        return 255;
    }
    let sum_all: f64 = hist
        .iter()
        .enumerate()
        .map(|(v, &c)| v as f64 * c as f64)
        .sum();
    let (mut w0, mut sum0, mut best, mut best_t) = (0f64, 0f64, -1f64, 1u8);
    for (t, &count) in hist.iter().enumerate().take(255).skip(1) {
        w0 += count as f64;
        sum0 += t as f64 * count as f64;
        let w1 = total as f64 - w0;
        if w0 == 0.0 || w1 == 0.0 {
            continue;
        }
        let m0 = sum0 / w0;
        let m1 = (sum_all - sum0) / w1;
        let between = w0 * w1 * (m0 - m1) * (m0 - m1);
        if between > best {
            best = between;
            best_t = (t + 1) as u8;
        }
    }
    best_t
}

/// Robust noise level of an image: the standard deviation that the median absolute difference
/// of horizontally adjacent pixels implies (walls' edges are a minority and do not move the
/// median). Sampled on every fourth row.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::graph::ridge::noise_sigma;
/// let flat = gray_image!(7, 7, 7; 7, 7, 7);
/// assert_eq!(noise_sigma(flat.as_raw(), 3, 2), 0.0);
/// ```
pub fn noise_sigma(src: &[u8], width: usize, height: usize) -> f64 {
    let mut hist = [0u64; 256];
    for y in (0..height).step_by(4) {
        let row = &src[y * width..(y + 1) * width];
        for pair in row.windows(2) {
            hist[pair[0].abs_diff(pair[1]) as usize] += 1;
        }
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
