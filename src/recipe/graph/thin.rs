//! Binary clean-up of the `graph` recipe before thinning, on bit-packed images: the cleared
//! one-pixel frame, filling of small holes and glued-wall seams, removal of small specks. The
//! components are labelled on runs of equal pixels (union–find over the runs of neighbouring
//! rows), so the cost follows the number of runs, not of pixels. Thinning itself is
//! [`crate::recipe::vision::thinning`].

use crate::recipe::vision::binary::{BitImage, BitIter};

/// Clears the one-pixel frame of a binary image, so that neighbour lookups of foreground
/// pixels never leave the image.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::thin::clear_frame;
/// use honeycombd::recipe::vision::binary::BitImage;
/// let mut img = BitImage::from_gray(&gray_image!(255, 255, 255; 255, 255, 255; 255, 255, 255));
/// clear_frame(&mut img);
/// assert_eq!(img.to_gray(), gray_image!(0, 0, 0; 0, 255, 0; 0, 0, 0));
/// ```
pub fn clear_frame(img: &mut BitImage) {
    let (w, h) = img.dimensions();
    if w == 0 || h == 0 {
        return;
    }
    img.row_mut(0).fill(0);
    img.row_mut(h - 1).fill(0);
    let last = (w as usize - 1) / 64;
    let last_bit = (w - 1) % 64;
    for y in 1..h.saturating_sub(1) {
        let row = img.row_mut(y);
        row[0] &= !1;
        row[last] &= !(1u64 << last_bit);
    }
}

/// A horizontal run of equal pixels: row `y`, columns `x0..x1`.
#[derive(Debug, Clone, Copy)]
struct Run {
    y: u32,
    x0: u32,
    x1: u32,
}

/// Area and bounding box of a component, gathered at its root run.
#[derive(Debug, Clone, Copy, Default)]
struct Extent {
    area: u32,
    x0: u32,
    x1: u32,
    y0: u32,
    y1: u32,
    /// Decided by [`flip_components`] once the extent is complete.
    flip: bool,
}

/// Reusable buffers of [`flip_components`], so the clean-up allocates nothing in steady state.
#[derive(Debug, Default)]
pub struct Components {
    runs: Vec<Run>,
    /// Index of the first run of each row, and one past the last run.
    row_start: Vec<u32>,
    parent: Vec<u32>,
    extent: Vec<Extent>,
}

impl Components {
    pub fn new() -> Components {
        Components::default()
    }

    /// Collects the runs of pixels equal to `value`, row by row.
    fn collect_runs(&mut self, img: &BitImage, value: bool) {
        let (w, h) = img.dimensions();
        let mask = img.last_word_mask();
        let wpr = img.words_per_row();
        self.runs.clear();
        self.row_start.clear();
        for y in 0..h {
            self.row_start.push(self.runs.len() as u32);
            let mut open: Option<u32> = None;
            // The pixel left of each word's first bit; left of the image counts as not `value`.
            let mut carry = 0u64;
            for (i, &stored) in img.row(y).iter().enumerate() {
                let mut word = if value { stored } else { !stored };
                if i + 1 == wpr {
                    word &= mask;
                }
                // Set where a pixel differs from its left neighbour: runs start and end there,
                // alternately.
                let transitions = word ^ (word << 1 | carry);
                carry = word >> 63;
                for b in BitIter(transitions) {
                    let x = i as u32 * 64 + b;
                    match open.take() {
                        None => open = Some(x),
                        Some(x0) => self.runs.push(Run { y, x0, x1: x }),
                    }
                }
            }
            if let Some(x0) = open {
                self.runs.push(Run { y, x0, x1: w });
            }
        }
        self.row_start.push(self.runs.len() as u32);
    }

    /// Labels the 4-connected components of pixels equal to `value` and gathers their extents
    /// at the root runs.
    fn label(&mut self, img: &BitImage, value: bool) {
        let h = img.height() as usize;
        self.collect_runs(img, value);
        let (runs, parent) = (&self.runs[..], &mut self.parent);
        let n = runs.len();
        parent.clear();
        parent.extend(0..n as u32);
        // Runs of consecutive rows that share a column are 4-connected.
        for y in 1..h {
            let (above_start, start) = (self.row_start[y - 1] as usize, self.row_start[y] as usize);
            let above = &runs[above_start..start];
            let row = &runs[start..self.row_start[y + 1] as usize];
            let (mut i, mut j) = (0, 0);
            while i < above.len() && j < row.len() {
                let (a, b) = (above[i], row[j]);
                if a.x0 < b.x1 && b.x0 < a.x1 {
                    union(parent, (above_start + i) as u32, (start + j) as u32);
                }
                if a.x1 <= b.x1 {
                    i += 1;
                } else {
                    j += 1;
                }
            }
        }
        // Roots are their component's first run, so each extent starts at its root and is
        // complete once the last run is passed; the other entries are never read.
        self.extent.resize(n, Extent::default());
        let (parent, extent) = (&mut parent[..n], &mut self.extent[..n]);
        for (k, r) in runs.iter().enumerate() {
            // A run's parent never comes after it, and every earlier run already points
            // straight at its root: the parent's parent is the root. Every run then points
            // straight at its root, for the flipping pass.
            let root = parent[parent[k] as usize];
            parent[k] = root;
            if root as usize == k {
                extent[k] = Extent {
                    area: r.x1 - r.x0,
                    x0: r.x0,
                    x1: r.x1,
                    y0: r.y,
                    y1: r.y + 1,
                    flip: false,
                };
            } else {
                // Runs come row by row, so the root's row is the component's first.
                let e = &mut extent[root as usize];
                e.area += r.x1 - r.x0;
                e.x0 = e.x0.min(r.x0);
                e.x1 = e.x1.max(r.x1);
                e.y1 = r.y + 1;
            }
        }
    }
}

/// The root of run `i`, halving the path on the way.
fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[parent[i as usize] as usize];
        parent[i as usize] = p;
        i = p;
    }
    i
}

/// Joins the components of runs `a` and `b`.
fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    // The lower index becomes the root, so roots are the component's first run.
    if ra < rb {
        parent[rb as usize] = ra;
    } else if rb < ra {
        parent[ra as usize] = rb;
    }
}

/// Flips every 4-connected component of pixels equal to `value` smaller than `min_area`
/// pixels to the other value: with `value = false` it fills holes inside walls (a node whose
/// centre fails the ridge test), with `value = true` it removes noise specks. Components
/// touching the frame are left alone.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::thin::{flip_small_components, Components};
/// use honeycombd::recipe::vision::binary::BitImage;
/// let mut img = BitImage::from_gray(&gray_image!(
///     0,   0,   0,   0, 0;
///     0, 255, 255, 255, 0;
///     0, 255,   0, 255, 0;
///     0, 255, 255, 255, 0;
///     0,   0,   0,   0, 0));
/// flip_small_components(&mut img, false, 2, &mut Components::new());
/// assert!(img.get(2, 2)); // the one-pixel hole is filled
/// flip_small_components(&mut img, true, 10, &mut Components::new());
/// assert!(img.is_empty()); // and the 9-pixel blob removed
/// ```
pub fn flip_small_components(
    img: &mut BitImage,
    value: bool,
    min_area: usize,
    scratch: &mut Components,
) {
    flip_components(img, value, min_area, 0.0, scratch);
}

/// Like [`flip_small_components`], but also flips components of any area whose mean width
/// (area over the diagonal of the bounding box) is at most `max_mean_width`: the dark seam
/// between the two foils of a glued double wall is long but thin, a cell's interior is wide.
pub fn flip_components(
    img: &mut BitImage,
    value: bool,
    min_area: usize,
    max_mean_width: f32,
    scratch: &mut Components,
) {
    let (w, h) = img.dimensions();
    scratch.label(img, value);
    // Decide once per component, at its root run (roots come before their other runs).
    let Components {
        runs,
        parent,
        extent,
        ..
    } = scratch;
    for (k, (r, &root)) in runs.iter().zip(parent.iter()).enumerate() {
        let root = root as usize;
        if root == k {
            let e = &mut extent[k];
            let diagonal = (((e.x1 - e.x0) as f32).powi(2) + ((e.y1 - e.y0) as f32).powi(2)).sqrt();
            let small = (e.area as usize) < min_area || e.area as f32 <= max_mean_width * diagonal;
            // A component touches the frame where its bounding box does.
            let touches_frame = e.x0 == 0 || e.x1 == w || e.y0 == 0 || e.y1 == h;
            e.flip = small && !touches_frame;
        }
        if extent[root].flip {
            set_span(img.row_mut(r.y), r.x0, r.x1, !value);
        }
    }
}

/// Sets columns `x0..x1` of a packed row to `value`.
fn set_span(row: &mut [u64], x0: u32, x1: u32, value: bool) {
    let (first, last) = ((x0 / 64) as usize, ((x1 - 1) / 64) as usize);
    for (i, word) in row.iter_mut().enumerate().take(last + 1).skip(first) {
        let lo = if i == first { x0 % 64 } else { 0 };
        let hi = if i == last { (x1 - 1) % 64 + 1 } else { 64 };
        let bits = (u64::MAX >> (64 - (hi - lo))) << lo;
        if value {
            *word |= bits;
        } else {
            *word &= !bits;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, one pixel at a time: flood fill each 4-connected component.
    fn flip_by_flood_fill(img: &mut BitImage, value: bool, min_area: usize, max_mean_width: f32) {
        let (w, h) = img.dimensions();
        let mut seen = vec![false; (w * h) as usize];
        let mut flips = Vec::new();
        for (sx, sy) in (0..h).flat_map(|y| (0..w).map(move |x| (x, y))) {
            if img.get(sx, sy) != value || seen[(sy * w + sx) as usize] {
                continue;
            }
            seen[(sy * w + sx) as usize] = true;
            let (mut stack, mut members) = (vec![(sx, sy)], Vec::new());
            let (mut x0, mut y0, mut x1, mut y1, mut touches) = (sx, sy, sx, sy, false);
            while let Some((x, y)) = stack.pop() {
                members.push((x, y));
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
                touches |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
                for (dx, dy) in [(-1i32, 0i32), (1, 0), (0, -1), (0, 1)] {
                    let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                    if nx < 0 || ny < 0 || nx >= w as i32 || ny >= h as i32 {
                        continue;
                    }
                    let (nx, ny) = (nx as u32, ny as u32);
                    if img.get(nx, ny) == value && !seen[(ny * w + nx) as usize] {
                        seen[(ny * w + nx) as usize] = true;
                        stack.push((nx, ny));
                    }
                }
            }
            let diagonal = (((x1 - x0 + 1).pow(2) + (y1 - y0 + 1).pow(2)) as f32).sqrt();
            let small =
                members.len() < min_area || members.len() as f32 <= max_mean_width * diagonal;
            if small && !touches {
                flips.extend(members);
            }
        }
        for (x, y) in flips {
            img.set(x, y, !value);
        }
    }

    fn random_image(w: u32, h: u32, density: u32, seed: u32) -> BitImage {
        let mut state = seed;
        let mut img = BitImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                // Blocky patterns, so components of every size and long runs occur.
                let block = ((x / 3) * 7 + (y / 2) * 13) % 100 < density;
                if block ^ ((state >> 16) % 100 < 8) {
                    img.set(x, y, true);
                }
            }
        }
        img
    }

    #[test]
    fn run_labelling_flips_exactly_what_flood_fill_flips() {
        let mut scratch = Components::new();
        for (w, h) in [(130, 40), (64, 20), (200, 7), (5, 5)] {
            for (seed, density) in [(1, 30), (2, 50), (3, 70)] {
                for (value, min_area, seam) in [(false, 12, 0.0), (false, 5, 1.5), (true, 9, 0.0)] {
                    let mut fast = random_image(w, h, density, seed);
                    let mut slow = fast.clone();
                    flip_components(&mut fast, value, min_area, seam, &mut scratch);
                    flip_by_flood_fill(&mut slow, value, min_area, seam);
                    assert_eq!(fast, slow, "{w}x{h} seed {seed} value {value}");
                }
            }
        }
    }

    #[test]
    fn seams_are_filled_and_cells_are_not() {
        // A 30-pixel-long one-pixel seam and a 6×6 cell interior, both enclosed.
        let mut img = BitImage::new(50, 12);
        for y in 1..11 {
            for x in 1..49 {
                img.set(x, y, true);
            }
        }
        for x in 4..34 {
            img.set(x, 3, false);
        }
        for y in 4..10 {
            for x in 40..46 {
                img.set(x, y, false);
            }
        }
        flip_components(&mut img, false, 10, 1.5, &mut Components::new());
        assert!((4..34).all(|x| img.get(x, 3)), "the seam is filled");
        assert!(!img.get(42, 6), "the cell stays open");
    }

    #[test]
    fn spans_cover_word_boundaries() {
        let mut row = [0u64; 3];
        set_span(&mut row, 60, 130, true);
        assert_eq!(row[0], 0xf << 60);
        assert_eq!(row[1], u64::MAX);
        assert_eq!(row[2], 0b11);
        set_span(&mut row, 63, 65, false);
        assert_eq!(row[0], 0x7 << 60);
        assert_eq!(row[1], u64::MAX - 1);
    }
}
