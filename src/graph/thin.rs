//! Binary clean-up and thinning of the `graph` recipe: filling of small holes, removal of small
//! specks, Zhang–Suen thinning to a one-pixel 8-connected skeleton and removal of the staircase
//! pixels it leaves, so that every skeleton pixel of a wall has exactly two neighbours.
//!
//! Images are one byte per pixel (0 or 1) with a cleared one-pixel frame, so neighbour lookups
//! need no bounds checks.

/// Neighbour offsets in the order P2..P9 of Zhang–Suen (N, NE, E, SE, S, SW, W, NW).
pub fn neighbour_offsets(width: usize) -> [isize; 8] {
    let w = width as isize;
    [-w, -w + 1, 1, w + 1, w, w - 1, -1, -w - 1]
}

/// The 8-neighbour pattern of pixel `p` as a byte, bit i = neighbour i of [`neighbour_offsets`].
#[inline]
pub fn pattern(img: &[u8], p: usize, offs: &[isize; 8]) -> u8 {
    let mut m = 0u8;
    for (i, &o) in offs.iter().enumerate() {
        m |= img[(p as isize + o) as usize] << i;
    }
    m
}

/// Clears the one-pixel frame of a binary image.
pub fn clear_frame(img: &mut [u8], width: usize, height: usize) {
    img[..width].fill(0);
    img[(height - 1) * width..].fill(0);
    for y in 0..height {
        img[y * width] = 0;
        img[y * width + width - 1] = 0;
    }
}

/// Flips every 4-connected component of value `value` smaller than `min_area` pixels to the
/// other value: with `value = 0` it fills holes inside walls (a dark seam in a glued double
/// wall, a node whose centre fails the ridge test), with `value = 1` it removes noise specks.
/// Components touching the frame are left alone. `stack` and `label` are scratch.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::graph::thin::flip_small_components;
/// let img = gray_image!(
///     0, 0, 0, 0, 0;
///     0, 1, 1, 1, 0;
///     0, 1, 0, 1, 0;
///     0, 1, 1, 1, 0;
///     0, 0, 0, 0, 0);
/// let mut px = img.into_raw();
/// flip_small_components(&mut px, 5, 5, 0, 2, &mut Vec::new(), &mut Vec::new());
/// assert_eq!(px[2 * 5 + 2], 1); // the one-pixel hole is filled
/// ```
pub fn flip_small_components(
    img: &mut [u8],
    width: usize,
    height: usize,
    value: u8,
    min_area: usize,
    stack: &mut Vec<u32>,
    label: &mut Vec<bool>,
) {
    flip_components(img, width, height, value, min_area, 0.0, stack, label);
}

/// Like [`flip_small_components`], but also flips components of any area up to `max_extent`
/// pixels across whose mean width (area over the diagonal of the bounding box) is at most
/// `max_mean_width`: the dark seam between the two foils of a glued double wall is long but
/// thin, a cell's interior is wide.
#[allow(clippy::too_many_arguments)]
pub fn flip_components(
    img: &mut [u8],
    width: usize,
    height: usize,
    value: u8,
    min_area: usize,
    max_mean_width: f32,
    stack: &mut Vec<u32>,
    label: &mut Vec<bool>,
) {
    label.clear();
    label.resize(width * height, false);
    let mut members: Vec<u32> = Vec::new();
    for start in 0..width * height {
        if img[start] != value || label[start] {
            continue;
        }
        members.clear();
        stack.clear();
        stack.push(start as u32);
        label[start] = true;
        let mut touches_frame = false;
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        let mut too_big = false;
        while let Some(p) = stack.pop() {
            let p = p as usize;
            members.push(p as u32);
            let (x, y) = (p % width, p / width);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
            if x == 0 || y == 0 || x == width - 1 || y == height - 1 {
                touches_frame = true;
                continue;
            }
            for q in [p - 1, p + 1, p - width, p + width] {
                if img[q] == value && !label[q] {
                    label[q] = true;
                    stack.push(q as u32);
                }
            }
            if members.len() >= min_area {
                let diagonal = (((x1 - x0 + 1).pow(2) + (y1 - y0 + 1).pow(2)) as f32).sqrt();
                if members.len() as f32 > max_mean_width * diagonal {
                    too_big = true;
                }
            }
        }
        let _ = too_big;
        let diagonal = (((x1 - x0 + 1).pow(2) + (y1 - y0 + 1).pow(2)) as f32).sqrt();
        let small = members.len() < min_area || members.len() as f32 <= max_mean_width * diagonal;
        if !touches_frame && small {
            for &p in &members {
                img[p as usize] = 1 - value;
            }
        }
    }
}

/// Deletion tables of the two Zhang–Suen sub-iterations, indexed by [`pattern`].
fn zhang_suen_tables() -> [[bool; 256]; 2] {
    let mut t = [[false; 256]; 2];
    for m in 0..256usize {
        let n = |i: usize| (m >> i) & 1;
        let (t0, t1) = t.split_at_mut(1);
        let b: usize = (0..8).map(n).sum();
        let a = (0..8).filter(|&i| n(i) == 0 && n((i + 1) % 8) == 1).count();
        let (p2, p4, p6, p8) = (n(0), n(2), n(4), n(6));
        let base = (2..=6).contains(&b) && a == 1;
        t0[0][m] = base && p2 * p4 * p6 == 0 && p4 * p6 * p8 == 0;
        t1[0][m] = base && p2 * p4 * p8 == 0 && p2 * p6 * p8 == 0;
    }
    t
}

/// Zhang–Suen thinning in place, followed by the removal of staircase corners, giving a
/// one-pixel-wide 8-connected skeleton. The frame must be clear. `cand` and `del` are scratch.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::graph::thin::thin;
/// let img = gray_image!(
///     0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0;
///     0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0;
///     0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0;
///     0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0;
///     0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0);
/// let mut px = img.into_raw();
/// thin(&mut px, 11, 5, &mut Vec::new(), &mut Vec::new());
/// // A one-pixel line along the bar's middle row, shortened at the ends.
/// let middle: u32 = px[2 * 11..3 * 11].iter().map(|&v| v as u32).sum();
/// assert!(middle >= 5);
/// assert_eq!(px.iter().map(|&v| v as u32).sum::<u32>(), middle);
/// ```
pub fn thin(img: &mut [u8], width: usize, height: usize, cand: &mut Vec<u32>, del: &mut Vec<u32>) {
    let tables = zhang_suen_tables();
    let offs = neighbour_offsets(width);
    cand.clear();
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let p = y * width + x;
            // Interior pixels of a wall cannot go in the first pass; border pixels can.
            if img[p] == 1 && pattern(img, p, &offs) != 0xff {
                cand.push(p as u32);
            }
        }
    }
    loop {
        let mut changed = false;
        for table in &tables {
            del.clear();
            for &p in cand.iter() {
                let p = p as usize;
                if img[p] == 1 && table[pattern(img, p, &offs) as usize] {
                    del.push(p as u32);
                }
            }
            if !del.is_empty() {
                changed = true;
                for &p in del.iter() {
                    img[p as usize] = 0;
                }
                // The neighbours of deleted pixels are the next candidates.
                cand.retain(|&p| img[p as usize] == 1);
                for &p in del.iter() {
                    for &o in &offs {
                        let q = (p as isize + o) as usize;
                        if img[q] == 1 {
                            cand.push(q as u32);
                        }
                    }
                }
                cand.sort_unstable();
                cand.dedup();
            }
        }
        if !changed {
            break;
        }
    }
    remove_staircases(img, width, height);
}

/// Removes skeleton pixels that only make a corner of an 8-connected staircase: a pixel with
/// two 4-neighbours at a right angle (which touch each other diagonally) and nothing on the
/// opposite side is redundant, and leaving it would make it look like a junction.
fn remove_staircases(img: &mut [u8], width: usize, height: usize) {
    let offs = neighbour_offsets(width);
    // (first 4-neighbour, second 4-neighbour, the three opposite neighbours that must be clear)
    const CORNERS: [(usize, usize, [usize; 3]); 4] = [
        (0, 2, [4, 5, 6]), // N and E; S, SW, W clear
        (2, 4, [6, 7, 0]), // E and S; W, NW, N clear
        (4, 6, [0, 1, 2]), // S and W; N, NE, E clear
        (6, 0, [2, 3, 4]), // W and N; E, SE, S clear
    ];
    for y in 1..height - 1 {
        for x in 1..width - 1 {
            let p = y * width + x;
            if img[p] == 0 {
                continue;
            }
            let m = pattern(img, p, &offs);
            let bit = |i: usize| (m >> i) & 1 == 1;
            if CORNERS
                .iter()
                .any(|&(a, b, clear)| bit(a) && bit(b) && clear.iter().all(|&c| !bit(c)))
            {
                img[p] = 0;
            }
        }
    }
}
