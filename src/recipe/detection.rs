//! What a recipe is and what it gives: the [`Detect`] trait every recipe implements, the
//! [`Trace`] a run may record, and the result of running a recipe on one frame: nodes, walls
//! between nodes and line segments, in pixel coordinates. Its JSON form is a public interface (see
//! `docs/json.md`): keys are only ever added, never renamed or removed.

use image::GrayImage;
use serde::{Deserialize, Serialize};

/// Segments are the Hough stage's own type; a detection carries them as they are.
pub use crate::recipe::vision::hough::Segment;

/// A nodal point: where walls meet, or where a wall ends (missing wall, defect, frame border).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Node {
    pub id: u32,
    pub x: f64,
    pub y: f64,
    /// Number of walls that meet here (3 at a regular junction); 0 when the recipe does not know.
    #[serde(default)]
    pub degree: u8,
    /// Machine millimetres of the node on the block's top face, filled from the calibration
    /// after detection ([`crate::calib::Mapping::fill_mm`]); absent before that.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x_mm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub y_mm: Option<f64>,
}

/// One wall, between two nodes given by id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Edge {
    pub a: u32,
    pub b: u32,
}

/// Everything one recipe found in one frame.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    pub width: u32,
    pub height: u32,
    pub nodes: Vec<Node>,
    pub edges: Vec<Edge>,
    pub segments: Vec<Segment>,
}

/// What a recipe run records besides its result, for `detect --stages` and `--timings`.
/// Collecting images costs time, so a recipe asks [`Trace::wants_images`] first.
#[derive(Debug, Default)]
pub struct Trace {
    /// Collect stage images (only when a user asked for them).
    pub collect_images: bool,
    /// Collect stage times. Off in the daemon: naming each stage would allocate per frame.
    pub collect_timings: bool,
    /// Stage images in the order they were made, with a file-name-safe stage name.
    pub images: Vec<(String, GrayImage)>,
    /// Milliseconds per stage, in order, excluding image decoding.
    pub timings_ms: Vec<(String, f64)>,
}

impl Trace {
    /// A trace that records only timings.
    pub fn timings_only() -> Trace {
        Trace {
            collect_timings: true,
            ..Trace::default()
        }
    }

    pub fn wants_images(&self) -> bool {
        self.collect_images
    }

    /// Records a stage image; `make` runs only when images are wanted.
    pub fn image(&mut self, stage: &str, make: impl FnOnce() -> GrayImage) {
        if self.collect_images {
            self.images.push((stage.to_string(), make()));
        }
    }

    /// Records how long a stage took.
    pub fn time(&mut self, stage: &str, started: std::time::Instant) {
        if !self.collect_timings {
            return;
        }
        self.timings_ms
            .push((stage.to_string(), started.elapsed().as_secs_f64() * 1e3));
    }
}

/// A recipe instance with its own scratch buffers: one per worker thread, reused across frames
/// so the steady state allocates nothing.
pub trait Detect: Send {
    fn detect(&mut self, gray: &GrayImage, trace: &mut Trace) -> Detection;
}

/// Segments drawn white on black: the stage image of a recipe's lines, for the trace.
pub(crate) fn segments_image(width: u32, height: u32, segments: &[Segment]) -> GrayImage {
    let mut img = GrayImage::new(width, height);
    for s in segments {
        imageproc::drawing::draw_line_segment_mut(
            &mut img,
            (s.x1 as f32, s.y1 as f32),
            (s.x2 as f32, s.y2 as f32),
            image::Luma([255]),
        );
    }
    img
}
