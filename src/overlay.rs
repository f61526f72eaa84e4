//! Drawing a detection on its frame, for `detect --overlay` and the daemon's overlay sink:
//! segments in green, walls (graph edges) in blue, nodes as red crosses.

use crate::detection::Detection;
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_cross_mut, draw_line_segment_mut};

/// The grey frame as RGB with the detection drawn on it.
pub fn draw(gray: &GrayImage, detection: &Detection) -> RgbImage {
    let mut out = RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
        let v = gray.get_pixel(x, y).0[0];
        Rgb([v, v, v])
    });
    for s in &detection.segments {
        draw_line_segment_mut(
            &mut out,
            (s.x1 as f32, s.y1 as f32),
            (s.x2 as f32, s.y2 as f32),
            Rgb([0, 220, 0]),
        );
    }
    let by_id: std::collections::HashMap<u32, &crate::detection::Node> =
        detection.nodes.iter().map(|n| (n.id, n)).collect();
    let position = |id: u32| by_id.get(&id);
    for e in &detection.edges {
        if let (Some(a), Some(b)) = (position(e.a), position(e.b)) {
            draw_line_segment_mut(
                &mut out,
                (a.x as f32, a.y as f32),
                (b.x as f32, b.y as f32),
                Rgb([40, 120, 255]),
            );
        }
    }
    for n in &detection.nodes {
        draw_cross_mut(
            &mut out,
            Rgb([255, 30, 30]),
            n.x.round() as i32,
            n.y.round() as i32,
        );
    }
    out
}
