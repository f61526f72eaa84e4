//! The ridge response in the band along the frame border, where the neighbours at distance
//! `d` of [`super::ridge::ridge_response`] fall outside the image. Without it every wall stops
//! `d` pixels short of the border, so nodes between `d` and the truth margin are lost or
//! replaced by wall ends a few pixels off, and the short walls joining them are missing.

/// Fills the ridge response (same definition as [`super::ridge::ridge_response`]) of the
/// pixels closer than `d` to the border, with neighbour coordinates clamped into the image:
/// the clamped neighbour is the last pixel before the border, which lies beside a wall that
/// does not touch the border itself. `out` must already hold the interior response.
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
    let at = |x: isize, y: isize| src[(y.clamp(0, h - 1) * w + x.clamp(0, w - 1)) as usize] as i16;
    for y in 0..h {
        let in_band_row = y < di || y >= h - di;
        let mut x = 0;
        while x < w {
            if !in_band_row && x == di {
                // Skip the interior of the row: computed by `ridge_response`.
                x = (w - di).max(di);
                continue;
            }
            let c = at(x, y);
            let mut best = 0i16;
            for (dx, dy) in [(1, 0), (0, 1), (1, 1), (1, -1)] {
                let a = at(x - dx * di, y - dy * di);
                let b = at(x + dx * di, y + dy * di);
                let r = if bright {
                    (c - a).min(c - b)
                } else {
                    (a - c).min(b - c)
                };
                best = best.max(r);
            }
            out[(y * w + x) as usize] = best.max(0) as u8;
            x += 1;
        }
    }
}
