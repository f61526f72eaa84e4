//! The JSON-lines sink: one object per result, to stdout or a file.

use crate::recipe::detection::Detection;
use crate::sink::{FrameResult, Sink};
use serde::Serialize;
use std::io::Write;

/// One JSON line: the `detect` schema plus the frame's sequence number and capture time
/// (also the view's `/result.json`).
#[derive(Serialize)]
pub struct JsonLine<'a> {
    pub seq: u64,
    pub timestamp_us: u64,
    pub confidence: f64,
    pub map_status: crate::map::MapStatus,
    pub map_id: u32,
    pub map_version: u32,
    #[serde(flatten)]
    pub detection: &'a Detection,
}

/// Writes one JSON object per result with one write, so a reader (or a crash) never sees
/// half a line and the last result is out before the process exits. A failed write leaves
/// nothing behind to be written later: the next line starts clean.
pub struct JsonSink {
    out: Box<dyn Write + Send>,
    /// The file's path, or `stdout`, for error messages.
    target: String,
    /// The line being written, kept across results.
    line: Vec<u8>,
}

impl JsonSink {
    /// `-` is stdout; anything else is a file, created or truncated.
    pub fn open(target: &str) -> anyhow::Result<JsonSink> {
        let (out, target): (Box<dyn Write + Send>, String) = if target == "-" {
            (Box::new(std::io::stdout()), "stdout".into())
        } else {
            let file = std::fs::File::create(target)
                .map_err(|e| crate::input_error(format!("{target}: cannot create: {e}")))?;
            (Box::new(file), target.into())
        };
        Ok(JsonSink {
            out,
            target,
            line: Vec::new(),
        })
    }
}

impl Sink for JsonSink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        let line = JsonLine {
            seq: result.seq,
            timestamp_us: result.timestamp_us,
            confidence: result.confidence,
            map_status: result.map_status,
            map_id: result.map.map_id,
            map_version: result.map.version,
            detection: &result.detection,
        };
        self.line.clear();
        serde_json::to_writer(&mut self.line, &line)?;
        self.line.push(b'\n');
        self.out
            .write_all(&self.line)
            .and_then(|()| self.out.flush())
            .map_err(|e| anyhow::anyhow!("{}: cannot write JSON: {e}", self.target))
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        self.out
            .flush()
            .map_err(|e| anyhow::anyhow!("{}: cannot write JSON: {e}", self.target))
    }
}
