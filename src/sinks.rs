//! Sinks that receive detections in frame order: JSON lines to stdout or a file, and an
//! overlay image every N frames for an operator to look at. The serial link's sink lives in
//! [`crate::link`].

use crate::config::{check_range, Invalid};
use crate::detection::Detection;
use crate::pipeline::{FrameResult, Sink};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::PathBuf;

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

/// One JSON line: the `detect` schema plus the frame's sequence number and capture time.
#[derive(Serialize)]
struct JsonLine<'a> {
    seq: u64,
    timestamp_us: u64,
    #[serde(flatten)]
    detection: &'a Detection,
}

/// Writes one JSON object per result and flushes it, so a reader (or a crash) never sees
/// half a line and the last result is out before the process exits.
pub struct JsonSink {
    out: Box<dyn Write + Send>,
    target: String,
}

impl JsonSink {
    /// `-` is stdout; anything else is a file, created or truncated.
    pub fn open(target: &str) -> anyhow::Result<JsonSink> {
        let out: Box<dyn Write + Send> = if target == "-" {
            Box::new(std::io::stdout())
        } else {
            let file = std::fs::File::create(target)
                .map_err(|e| crate::input_error(format!("{target}: cannot create: {e}")))?;
            Box::new(std::io::BufWriter::new(file))
        };
        Ok(JsonSink {
            out,
            target: target.to_string(),
        })
    }
}

impl Sink for JsonSink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        let line = JsonLine {
            seq: result.seq,
            timestamp_us: result.timestamp_us,
            detection: &result.detection,
        };
        serde_json::to_writer(&mut self.out, &line)?;
        self.out.write_all(b"\n")?;
        self.out
            .flush()
            .map_err(|e| anyhow::anyhow!("{}: write failed: {e}", self.target))
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        Ok(self.out.flush()?)
    }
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
        let due = self.count % self.every == 0;
        self.count = self.count.wrapping_add(1);
        if !due {
            return Ok(());
        }
        let image = crate::overlay::draw(&result.gray, &result.detection);
        let tmp = self.path.with_extension("png.tmp");
        image
            .save_with_format(&tmp, image::ImageFormat::Png)
            .map_err(|e| anyhow::anyhow!("{}: cannot write overlay: {e}", tmp.display()))?;
        std::fs::rename(&tmp, &self.path)
            .map_err(|e| anyhow::anyhow!("{}: cannot write overlay: {e}", self.path.display()))?;
        Ok(())
    }
}
