//! Canny edges as a [`BitImage`], for recipes that start from edges rather than from a
//! threshold. The edge detector itself is imageproc's (Gaussian σ = 1.4, Sobel gradients,
//! non-maximum suppression, hysteresis).

use super::binary::BitImage;
use image::GrayImage;

/// Canny edges of `gray` with hysteresis thresholds `low` < `high` on the gradient magnitude,
/// into `out`.
///
/// ```
/// use honeycombd::recipe::vision::{binary::BitImage, canny::canny_into};
/// // A vertical step from dark to bright between columns 3 and 4.
/// let gray = image::GrayImage::from_fn(8, 8, |x, _| image::Luma([if x < 4 { 0 } else { 255 }]));
/// let mut edges = BitImage::default();
/// canny_into(&gray, 20.0, 60.0, &mut edges);
/// assert!(edges.ones().all(|(x, _)| x == 3 || x == 4));
/// assert!(edges.count_ones() >= 6);
/// ```
pub fn canny_into(gray: &GrayImage, low: f32, high: f32, out: &mut BitImage) {
    let edges = imageproc::edges::canny(gray, low, high);
    let (w, h) = edges.dimensions();
    if out.dimensions() != (w, h) {
        out.resize(w, h);
    }
    out.clear();
    for (x, y, p) in edges.enumerate_pixels() {
        if p.0[0] != 0 {
            out.set(x, y, true);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bright_square_gives_a_closed_outline_and_flat_gives_nothing() {
        let gray = GrayImage::from_fn(40, 40, |x, y| {
            image::Luma([if (10..30).contains(&x) && (10..30).contains(&y) {
                200
            } else {
                20
            }])
        });
        let mut edges = BitImage::default();
        canny_into(&gray, 30.0, 90.0, &mut edges);
        // Every edge pixel lies within a pixel of the square's outline.
        for (x, y) in edges.ones() {
            let on_x = (9..=10).contains(&x) || (29..=30).contains(&x);
            let on_y = (9..=10).contains(&y) || (29..=30).contains(&y);
            assert!(on_x || on_y, "({x},{y})");
        }
        assert!(edges.count_ones() >= 70, "{}", edges.count_ones());
        canny_into(
            &GrayImage::from_pixel(20, 20, image::Luma([90])),
            30.0,
            90.0,
            &mut edges,
        );
        assert!(edges.is_empty());
    }
}
