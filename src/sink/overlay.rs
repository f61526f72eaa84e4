//! Overlay images: a [`Detection`] drawn over the grey frame as RGB, for `detect --overlay`
//! and the daemon's overlay sink. Segments are green, walls between nodes (edges) blue, nodes
//! red, so a user sees at a glance what a recipe found and where it missed walls.

use crate::recipe::detection::Detection;
use crate::sink::{FrameResult, Sink};
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_line_segment_mut};
use std::path::PathBuf;

/// Colour of Hough segments / fitted walls.
pub const SEGMENT: Rgb<u8> = Rgb([0, 255, 0]);
/// Colour of graph edges (walls between two nodes).
pub const EDGE: Rgb<u8> = Rgb([0, 128, 255]);
/// Colour of nodes.
pub const NODE: Rgb<u8> = Rgb([255, 0, 0]);

/// The grey frame as RGB with `detection` drawn on it: segments, then edges between their
/// nodes, then nodes (radius 2) on top. Coordinates are pixel centres; anything outside the
/// frame is clipped.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::detection::{Detection, Node, Segment};
/// use honeycombd::sink::overlay::{draw, NODE, SEGMENT};
/// let gray = gray_image!(
///     9, 9, 9, 9, 9, 9, 9;
///     9, 9, 9, 9, 9, 9, 9;
///     9, 9, 9, 9, 9, 9, 9);
/// let det = Detection {
///     width: 7, height: 3,
///     segments: vec![Segment { x1: 0.0, y1: 0.0, x2: 6.0, y2: 0.0 }],
///     nodes: vec![Node { id: 0, x: 5.0, y: 2.0, degree: 3, x_mm: None, y_mm: None }],
///     ..Detection::default()
/// };
/// let rgb = draw(&gray, &det);
/// assert_eq!(*rgb.get_pixel(0, 0), SEGMENT);
/// assert_eq!(*rgb.get_pixel(5, 2), NODE);
/// assert_eq!(*rgb.get_pixel(0, 2), image::Rgb([9, 9, 9]));
/// ```
pub fn draw(gray: &GrayImage, detection: &Detection) -> RgbImage {
    let mut rgb = RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
        let v = gray.get_pixel(x, y).0[0];
        Rgb([v, v, v])
    });
    for s in &detection.segments {
        draw_line_segment_mut(
            &mut rgb,
            (s.x1 as f32, s.y1 as f32),
            (s.x2 as f32, s.y2 as f32),
            SEGMENT,
        );
    }
    // Nodes by id: ids are usually 0..n in order, but the schema does not promise it.
    let by_id: std::collections::HashMap<u32, (f64, f64)> =
        detection.nodes.iter().map(|n| (n.id, (n.x, n.y))).collect();
    for e in &detection.edges {
        if let (Some(a), Some(b)) = (by_id.get(&e.a), by_id.get(&e.b)) {
            draw_line_segment_mut(
                &mut rgb,
                (a.0 as f32, a.1 as f32),
                (b.0 as f32, b.1 as f32),
                EDGE,
            );
        }
    }
    for n in &detection.nodes {
        draw_filled_circle_mut(&mut rgb, (n.x.round() as i32, n.y.round() as i32), 2, NODE);
    }
    rgb
}

/// Rewrites one PNG every N results. Written to a temporary name and renamed, so a viewer
/// never shows a half-written image.
pub struct OverlaySink {
    path: PathBuf,
    every: u32,
    count: u32,
}

impl OverlaySink {
    pub fn new(path: impl Into<PathBuf>, every: u32) -> OverlaySink {
        OverlaySink {
            path: path.into(),
            every: every.max(1),
            count: 0,
        }
    }
}

impl Sink for OverlaySink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        let due = self.count.is_multiple_of(self.every);
        self.count = self.count.wrapping_add(1);
        if !due {
            return Ok(());
        }
        let image = draw(&result.gray, &result.detection);
        let tmp = self.path.with_extension("png.tmp");
        image
            .save_with_format(&tmp, image::ImageFormat::Png)
            .map_err(|e| anyhow::anyhow!("{}: cannot write overlay: {e}", tmp.display()))?;
        std::fs::rename(&tmp, &self.path)
            .map_err(|e| anyhow::anyhow!("{}: cannot write overlay: {e}", self.path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::detection::{Edge, Node};

    #[test]
    fn edges_join_their_nodes_and_out_of_frame_parts_are_clipped() {
        let gray = GrayImage::from_pixel(40, 20, image::Luma([50]));
        let det = Detection {
            width: 40,
            height: 20,
            nodes: vec![
                Node {
                    id: 7,
                    x: 5.0,
                    y: 10.0,
                    degree: 3,
                    x_mm: None,
                    y_mm: None,
                },
                Node {
                    id: 3,
                    x: 35.0,
                    y: 10.0,
                    degree: 3,
                    x_mm: None,
                    y_mm: None,
                },
                Node {
                    id: 9,
                    x: 100.0,
                    y: -50.0,
                    degree: 1,
                    x_mm: None,
                    y_mm: None,
                },
            ],
            edges: vec![
                Edge { a: 7, b: 3 },
                Edge { a: 3, b: 9 },
                Edge { a: 3, b: 42 },
            ],
            segments: vec![],
        };
        let rgb = draw(&gray, &det);
        assert_eq!(rgb.dimensions(), (40, 20));
        // Between the nodes the edge colour, away from everything the frame.
        assert_eq!(*rgb.get_pixel(20, 10), EDGE);
        assert_eq!(*rgb.get_pixel(5, 10), NODE);
        assert_eq!(*rgb.get_pixel(20, 2), Rgb([50, 50, 50]));
    }
}
