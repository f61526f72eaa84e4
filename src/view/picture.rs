//! The view's pictures: the newest frame with its overlay drawn, as JPEG, encoded once per
//! frame however many clients watch, and the raw grey frame as PNG.

use crate::view::{Board, Frame};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::PngEncoder;
use image::ImageEncoder;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

/// JPEG quality of the stream: the walls and nodes stay crisp at a fraction of PNG's size.
const QUALITY: u8 = 80;

/// An encoded picture and the sequence number of the frame it shows.
pub struct Encoded {
    pub seq: u64,
    pub jpeg: Vec<u8>,
}

/// The last encoded picture. Clients that ask while it is being encoded wait for that one
/// encoding instead of starting their own, so encoding costs at most `stream_fps` a second.
#[derive(Default)]
pub struct Pictures {
    last: Mutex<Option<Arc<Encoded>>>,
}

impl Pictures {
    /// The newest frame as overlay JPEG, `None` before the first frame.
    pub fn jpeg(&self, board: &Board) -> Option<Arc<Encoded>> {
        let frame = board.frame()?;
        let mut last = self.last.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(e) = last.as_ref().filter(|e| e.seq == frame.result.seq) {
            return Some(e.clone());
        }
        let encoded = Arc::new(Encoded {
            seq: frame.result.seq,
            jpeg: overlay_jpeg(&frame, board.mapping().as_deref()),
        });
        board.view.encoded.fetch_add(1, Ordering::Relaxed);
        *last = Some(encoded.clone());
        Some(encoded)
    }
}

/// The frame with the block map (or its detection) and the legend drawn
/// ([`crate::sink::overlay::draw_scene`]), as JPEG.
pub fn overlay_jpeg(frame: &Frame, mapping: Option<&crate::calib::Mapping>) -> Vec<u8> {
    let result = &frame.result;
    let scene = crate::sink::overlay::Scene {
        detection: &result.detection,
        map: Some(&result.map),
        map_status: Some(result.map_status),
        unfused_frames: result.unfused_frames,
        mapping,
    };
    let rgb = crate::sink::overlay::draw_scene(&frame.gray, &scene);
    let mut out = Vec::with_capacity(rgb.len() / 8);
    // Writing into a Vec cannot fail, and the image's size is the frame's own.
    let _ = JpegEncoder::new_with_quality(&mut out, QUALITY).encode_image(&rgb);
    out
}

/// The raw grey frame as PNG (for calibration and bug reports: no overlay, no loss).
pub fn gray_png(frame: &Frame) -> Vec<u8> {
    let g = &frame.gray;
    let mut out = Vec::with_capacity(g.len() / 2);
    let _ = PngEncoder::new(&mut out).write_image(
        g.as_raw(),
        g.width(),
        g.height(),
        image::ExtendedColorType::L8,
    );
    out
}
