//! The ridge response in the band along the frame border, where the neighbours at distance
//! `d` of [`super::ridge::ridge_response`] fall outside the image. Without it every wall stops
//! `d` pixels short of the border, so nodes between `d` and the truth margin are lost or
//! replaced by wall ends a few pixels off, and the short walls joining them are missing; and a
//! wall running along the border within `d` of it must respond too, or the junction where it
//! meets a wall from inside is placed as that wall's end.

/// Fills the ridge response (same definition as [`super::ridge::ridge_response`]) of the
/// pixels closer than `d` to the border, where a direction whose neighbour on one side lies
/// outside the image is tested on its other side alone. `out` must already hold the interior
/// response.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::graph::border::ridge_response_band;
/// let img = gray_image!(
///     10, 90, 10, 10, 10, 10;
///     10, 90, 10, 10, 10, 10;
///     10, 90, 10, 10, 10, 10);
/// let mut out = vec![0u8; 18];
/// ridge_response_band(img.as_raw(), 6, 3, 2, true, &mut out);
/// assert_eq!(out[6 + 1], 80); // the wall one pixel from the left border
/// assert_eq!(out[6 + 2], 0); // beside it
/// ```
pub fn ridge_response_band(
    src: &[u8],
    width: usize,
    height: usize,
    d: usize,
    bright: bool,
    out: &mut [u8],
) {
    let (w, h, di) = (width as isize, height as isize, d as isize);
    let near_d = 2.min(di);
    // Which sides of each direction are seen follows from four tests per pixel, and `fall`
    // of a dark wall is that of a bright one negated: the per-direction work is then index
    // arithmetic alone.
    let sign: i16 = if bright { 1 } else { -1 };
    for y in 0..h {
        let in_band_row = y < di || y >= h - di;
        let (up, down) = (y >= di, y + di < h);
        let mut x = 0;
        while x < w {
            if !in_band_row && x == di {
                // Skip the interior of the row: computed by `ridge_response`.
                x = (w - di).max(di);
                continue;
            }
            let (left, right) = (x >= di, x + di < w);
            let here = y * w + x;
            let c = src[here as usize] as i16;
            let fall = |offset: isize| sign * (c - src[(here + offset) as usize] as i16);
            let mut best = 0i16;
            // Each direction as (step to its side b, side a seen, side b seen); side a lies
            // at the negated step.
            let directions = [
                (1, left, right),
                (w, up, down),
                (w + 1, left && up, right && down),
                (1 - w, left && down, right && up),
            ];
            for (step, seen_a, seen_b) in directions {
                // A side that falls outside the image is not seen: the test takes the other
                // side alone. Clamped onto the last pixel instead, it would land on a wall
                // that runs along the border within `d` of it, and such a wall (the two
                // walls of a junction just inside the border) never responded. Alone, the
                // side seen must fall by a quarter of that within two pixels: a ridge does,
                // a bright region reaching the border (the table beside a block) does not.
                let r = match (seen_a, seen_b) {
                    (true, true) => fall(-step * di).min(fall(step * di)),
                    (false, false) => continue,
                    (seen_a, _) => {
                        let toward = if seen_a { -step } else { step };
                        let far = fall(toward * di);
                        let near = fall(toward * near_d);
                        if 4 * near >= far {
                            far
                        } else {
                            0
                        }
                    }
                };
                best = best.max(r);
            }
            out[here as usize] = best.max(0) as u8;
            x += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::graph::ridge::ridge_response;

    #[test]
    fn a_wall_along_the_border_responds_and_a_bright_region_reaching_it_does_not() {
        // 16×8, bright walls (polarity true), d = 4: a wall on column 14, one pixel from
        // the right border; and, in a second frame, a bright region over columns 10-15.
        let (w, h, d) = (16usize, 8usize, 4usize);
        let frame = |lit: &dyn Fn(usize) -> bool| {
            let img: Vec<u8> = (0..w * h)
                .map(|i| if lit(i % w) { 150 } else { 30 })
                .collect();
            let mut out = Vec::new();
            ridge_response(&img, w, h, d, true, &mut out);
            ridge_response_band(&img, w, h, d, true, &mut out);
            out
        };
        let wall = frame(&|x| x == 14);
        assert_eq!(wall[4 * w + 14], 120);
        assert_eq!(wall[4 * w + 12], 0);
        let region = frame(&|x| x >= 10);
        for x in 13..w {
            assert_eq!(region[4 * w + x], 0, "column {x} of the region");
        }
    }

    #[test]
    fn walls_along_each_border_respond_and_the_interior_is_kept() {
        // 12×10, dark walls (polarity false) on row 1, row 8, column 1 and column 10.
        let (w, h, d) = (12usize, 10usize, 2usize);
        let mut img = vec![200u8; w * h];
        for x in 0..w {
            img[w + x] = 50;
            img[8 * w + x] = 50;
        }
        for y in 0..h {
            img[y * w + 1] = 50;
            img[y * w + 10] = 50;
        }
        let mut out = Vec::new();
        ridge_response(&img, w, h, d, false, &mut out);
        // Mark the interior, which the band must not touch.
        for y in d..h - d {
            for x in d..w - d {
                out[y * w + x] = 7;
            }
        }
        ridge_response_band(&img, w, h, d, false, &mut out);
        for (x, y) in [(5, 1), (5, 8), (1, 4), (10, 4)] {
            assert_eq!(out[y * w + x], 150, "wall pixel ({x}, {y})");
        }
        for (x, y) in [(5, 0), (0, 4), (11, 5), (6, 9)] {
            assert_eq!(out[y * w + x], 0, "pixel ({x}, {y}) outside the walls");
        }
        for y in d..h - d {
            for x in d..w - d {
                assert_eq!(out[y * w + x], 7, "interior ({x}, {y})");
            }
        }
    }
}
