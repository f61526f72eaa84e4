//! The pipeline's figures ([`Stats`]): counts of the whole run, rates and latency percentiles
//! of the last interval, and the one-line summary for the log and systemd's STATUS=. They live
//! beside the sinks that read them (and the view), so the pipeline that fills them in is the
//! only module above: nothing the daemon assembles imports the daemon back.

use crate::source::{SourceCounters, SourceState};
use serde::Serialize;

/// Latency percentiles of one stage over the last statistics interval, in milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
}

/// Figures of the whole run, and of the last interval for rates and latencies.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Stats {
    /// Frames the capture thread took from the source.
    pub frames_in: u64,
    /// Results delivered to the sinks.
    pub frames_out: u64,
    /// Frames dropped because the workers were behind.
    pub dropped: u64,
    /// Frames the source or the decoder rejected as corrupt.
    pub bad: u64,
    /// Results some sink failed to write (a full disk, a removed directory).
    pub unwritten: u64,
    /// Counters of the source itself (stale frames skipped, re-opens).
    pub source: SourceCounters,
    pub source_state: SourceState,
    pub fps_in: f64,
    pub fps_out: f64,
    pub queue_wait_ms: Percentiles,
    pub decode_ms: Percentiles,
    pub detect_ms: Percentiles,
    pub capture_to_sink_ms: Percentiles,
    pub workers: usize,
    /// Results below the map's confidence threshold (left out of the map).
    pub low_confidence: u64,
    /// Confident results far from the map (left out; they start a new map once they agree).
    pub far_from_map: u64,
    /// The block map's id, version and node count (0 before the first version).
    pub map_id: u32,
    pub map_version: u32,
    pub map_nodes: usize,
}

impl Stats {
    /// The one-line summary used in the log and in systemd's STATUS=.
    pub fn summary(&self) -> String {
        let unwritten = match self.unwritten {
            0 => String::new(),
            n => format!(", {n} results not written"),
        };
        format!(
            "fps in {:.1} out {:.1}, frames {} in {} out, dropped {}, bad {}, skipped {}, camera {}, latency p50 {:.1} ms p99 {:.1} ms, low confidence {}, far from map {}, map {} v{} ({} nodes){unwritten}",
            self.fps_in,
            self.fps_out,
            self.frames_in,
            self.frames_out,
            self.dropped,
            self.bad,
            self.source.skipped,
            self.source_state,
            self.capture_to_sink_ms.p50,
            self.capture_to_sink_ms.p99,
            self.low_confidence,
            self.far_from_map,
            self.map_id,
            self.map_version,
            self.map_nodes
        )
    }
}
