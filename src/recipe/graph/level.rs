//! Local contrast of the ridge response: walls in a dim part of the frame (vignetting, a
//! shadowed corner, a faint foil) rise less above their cells than walls elsewhere, and one
//! global threshold loses them. This module measures the wall strength per tile and raises
//! the response of weak regions toward the frame's typical strength before the threshold.

/// Tile size in pixels over which the wall strength is measured: a few cells of the smallest
/// sizes; larger cells are covered by taking the strongest of the neighbouring tiles.
const TILE: usize = 64;
/// Share of a tile's (subsampled) pixels above its strength: walls cover more than this even
/// in cells of 120 px, so the strength is a wall level, not a noise level.
const TOP_SHARE: f32 = 0.05;
/// Largest factor by which a region is raised: a region four times weaker than the rest is no
/// longer a dim part of the same block.
const MAX_GAIN: f32 = 3.0;
/// Regions within this factor of the typical strength are left as they are: the global
/// threshold already holds for them, and raising them only lifts noise beside good walls
/// (on the dev set it cost small cells edge recall and moved no node closer).
const SAME_LIGHT: f32 = 1.3;

/// Reusable buffers of [`raise_weak_regions`].
#[derive(Debug, Default)]
pub struct LevelScratch {
    hist: Vec<u16>,
    strength: Vec<u8>,
    local: Vec<u8>,
    sorted: Vec<u8>,
    gain: Vec<f32>,
}

/// Multiplies the response of every pixel at or above `floor` by the gain of its region, the
/// frame's median wall strength over 1.3 times the region's (at least 1, at most 3),
/// interpolated between tile centres. Pixels below `floor` (sensor noise) are left alone, so
/// the noise floor of the threshold keeps its meaning everywhere. Returns whether any pixel
/// changed.
///
/// ```
/// use honeycombd::recipe::graph::level::{raise_weak_regions, LevelScratch};
/// // 256×64: walls of response 90 on the left half, 30 on the right half.
/// let (w, h) = (256, 64);
/// let mut r = vec![0u8; w * h];
/// for y in 0..h {
///     for x in (0..w).step_by(8) {
///         r[y * w + x] = if x < 128 { 90 } else { 30 };
///     }
/// }
/// assert!(raise_weak_regions(&mut r, w, h, 10, &mut LevelScratch::default()));
/// assert_eq!(r[10 * w + 8], 90); // strong region unchanged
/// assert_eq!(r[10 * w + 248], 69); // weak region raised to 90 / 1.3
/// assert_eq!(r[10 * w + 249], 0); // background stays
/// ```
pub fn raise_weak_regions(
    response: &mut [u8],
    width: usize,
    height: usize,
    floor: u8,
    s: &mut LevelScratch,
) -> bool {
    let (tw, th) = (width.div_ceil(TILE), height.div_ceil(TILE));
    if tw == 0 || th == 0 {
        return false;
    }
    // Strength per tile: the value above which TOP_SHARE of its pixels lie, on every fourth
    // row and column.
    s.strength.clear();
    s.strength.resize(tw * th, 0);
    s.hist.clear();
    s.hist.resize(tw * 256, 0);
    for ty in 0..th {
        s.hist.fill(0);
        let (y0, y1) = (ty * TILE, ((ty + 1) * TILE).min(height));
        for y in (y0..y1).step_by(4) {
            let row = &response[y * width..(y + 1) * width];
            for (x, &v) in row.iter().enumerate().step_by(4) {
                s.hist[(x / TILE) * 256 + v as usize] += 1;
            }
        }
        for tx in 0..tw {
            let hist = &s.hist[tx * 256..(tx + 1) * 256];
            let total: u32 = hist.iter().map(|&c| c as u32).sum();
            let want = (total as f32 * TOP_SHARE).ceil() as u32;
            let mut seen = 0u32;
            let mut level = 0u8;
            for v in (0..256).rev() {
                seen += hist[v] as u32;
                if seen >= want.max(1) {
                    level = v as u8;
                    break;
                }
            }
            s.strength[ty * tw + tx] = level;
        }
    }
    // A region's strength is the strongest of its 3×3 tiles, so a tile inside a large cell
    // takes its walls' strength from its neighbours.
    s.local.clear();
    s.local.resize(tw * th, 0);
    for ty in 0..th {
        for tx in 0..tw {
            let mut m = 0u8;
            for ny in ty.saturating_sub(1)..(ty + 2).min(th) {
                for nx in tx.saturating_sub(1)..(tx + 2).min(tw) {
                    m = m.max(s.strength[ny * tw + nx]);
                }
            }
            s.local[ty * tw + tx] = m;
        }
    }
    s.sorted.clear();
    s.sorted.extend_from_slice(&s.local);
    s.sorted.sort_unstable();
    let typical = s.sorted[s.sorted.len() / 2] as f32;
    if typical <= floor as f32 {
        return false;
    }
    s.gain.clear();
    s.gain.extend(s.local.iter().map(|&l| {
        if l as f32 <= floor as f32 {
            // No wall above the noise floor here: nothing to raise.
            1.0
        } else {
            (typical / (SAME_LIGHT * l as f32)).clamp(1.0, MAX_GAIN)
        }
    }));
    if s.gain.iter().all(|&g| g < 1.05) {
        return false;
    }
    // Bilinear between tile centres (clamped at the outer half tiles).
    let gain_at = |tx: usize, ty: usize| s.gain[ty.min(th - 1) * tw + tx.min(tw - 1)];
    let half = TILE as f32 / 2.0;
    let mut changed = false;
    for y in 0..height {
        let gy = ((y as f32 - half + 0.5) / TILE as f32).max(0.0);
        let (ty, fy) = (gy as usize, gy.fract());
        let row = &mut response[y * width..(y + 1) * width];
        // Span k of the row lies between tile centres k and k + 1; spans whose four corner
        // gains are all 1 are skipped.
        let mut x0 = 0;
        for k in 0..tw {
            let x1 = (TILE * k + TILE + TILE / 2).min(width);
            let corners = [
                gain_at(k, ty),
                gain_at(k + 1, ty),
                gain_at(k, ty + 1),
                gain_at(k + 1, ty + 1),
            ];
            if corners.iter().any(|&g| g > 1.0) {
                for (x, v) in row.iter_mut().enumerate().take(x1).skip(x0) {
                    if *v < floor {
                        continue;
                    }
                    let fx = ((x as f32 - half + 0.5) / TILE as f32).max(0.0) - k as f32;
                    let fx = fx.clamp(0.0, 1.0);
                    let top = corners[0] + (corners[1] - corners[0]) * fx;
                    let bottom = corners[2] + (corners[3] - corners[2]) * fx;
                    let g = top + (bottom - top) * fy;
                    let raised = (*v as f32 * g).min(255.0) as u8;
                    changed |= raised != *v;
                    *v = raised;
                }
            }
            x0 = x1;
            if x0 >= width {
                break;
            }
        }
    }
    changed
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 256×64 with vertical walls every 8 px: `left` on the left half, `right` on the right.
    fn two_halves(left: u8, right: u8) -> Vec<u8> {
        let (w, h) = (256, 64);
        let mut r = vec![0u8; w * h];
        for y in 0..h {
            for x in (0..w).step_by(8) {
                r[y * w + x] = if x < 128 { left } else { right };
            }
        }
        r
    }

    #[test]
    fn even_walls_are_left_alone() {
        let mut r = two_halves(60, 60);
        let before = r.clone();
        assert!(!raise_weak_regions(
            &mut r,
            256,
            64,
            10,
            &mut LevelScratch::default()
        ));
        assert_eq!(r, before);
    }

    #[test]
    fn a_region_without_walls_is_not_raised() {
        // Only noise below the floor on the right: nothing there to raise.
        let mut r = two_halves(90, 6);
        let before = r.clone();
        assert!(!raise_weak_regions(
            &mut r,
            256,
            64,
            10,
            &mut LevelScratch::default()
        ));
        assert_eq!(r, before);
    }

    #[test]
    fn a_much_weaker_region_is_raised_at_most_threefold() {
        let mut r = two_halves(90, 12);
        assert!(raise_weak_regions(
            &mut r,
            256,
            64,
            10,
            &mut LevelScratch::default()
        ));
        assert_eq!(r[10 * 256 + 8], 90);
        assert_eq!(r[10 * 256 + 248], 36);
    }
}
