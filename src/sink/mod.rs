//! Sinks: what receives the results in frame order. This module owns the [`Sink`] trait, the
//! [`FrameResult`] every sink receives and the `[output]` config section; each sink has its
//! file: JSON lines ([`json`]), overlay images for an operator ([`overlay`]) and the adapter to
//! the serial link's thread ([`serial`]).

pub mod json;
pub mod overlay;
pub mod serial;
pub mod stats;
pub mod text;

pub use json::JsonSink;
pub use overlay::OverlaySink;
pub use serial::LinkSink;

use crate::map::{MapSnapshot, MapStatus, MapUpdate};
use crate::recipe::detection::Detection;
use crate::sink::stats::Stats;
use crate::validate::{check_range, Invalid};
use image::GrayImage;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The `[output]` section of the config.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// JSON lines of every result: a file path, `-` for stdout, empty for none.
    pub json: String,
    /// Overlay PNG rewritten every `overlay_every` results; empty for none.
    pub overlay: String,
    /// Results between two overlay images.
    pub overlay_every: u32,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            json: String::new(),
            overlay: String::new(),
            overlay_every: 30,
        }
    }
}

impl OutputConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("overlay_every", self.overlay_every, 1, 1_000_000)?;
        if !self.overlay.is_empty() && !self.overlay.ends_with(".png") {
            return Err(Invalid::new(
                "overlay",
                format!("`{}` must be a .png path", self.overlay),
            ));
        }
        Ok(())
    }
}

/// One frame's result on its way to the sinks.
#[derive(Debug)]
pub struct FrameResult {
    /// The source's sequence number of the frame.
    pub seq: u64,
    /// The source's capture timestamp in microseconds.
    pub timestamp_us: u64,
    pub detection: Detection,
    /// The grey frame the detection was made on (for overlays).
    pub gray: GrayImage,
    /// Milliseconds from entering the pipeline to reaching the sinks.
    pub latency_ms: f64,
    /// How much the detection looks like a honeycomb seen whole, 0..=1
    /// ([`crate::map::Confidence`]).
    pub confidence: f64,
    /// What the block map made of this frame (low-confidence frames never change it).
    pub map_status: MapStatus,
    /// The map version this frame published, if any.
    pub map_update: Option<MapUpdate>,
    /// The map's latest version, with seen counts and ages as of this frame (for sinks that
    /// draw it).
    pub map: Arc<MapSnapshot>,
}

/// Receives results in frame order. Sinks run on the ordering thread: they must not block for
/// long (the serial sink hands results to its own thread).
pub trait Sink: Send {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()>;
    /// Called at every statistics interval with the latest figures.
    fn statistics(&mut self, _stats: &Stats) {}
    /// Flushes what the sink holds; called once at the end.
    fn finish(&mut self) -> anyhow::Result<()> {
        Ok(())
    }
}
