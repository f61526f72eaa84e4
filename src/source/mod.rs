//! Frame sources: what the capture thread pulls from, a live camera or a recording.

pub mod camera;
pub mod frame;
pub mod gray;
pub mod recording;

use crate::source::frame::RawFrame;

/// What a source has after one poll. A poll returns within about a second even when the
/// camera stalls, so the capture thread can notice a shutdown request.
#[derive(Debug)]
pub enum Next {
    /// A good frame.
    Frame(RawFrame),
    /// A frame that arrived but is unusable (corrupt, truncated, error flag): counted, skipped.
    Bad { seq: u64, reason: String },
    /// Nothing yet (timeout, camera being re-opened); poll again.
    Idle,
    /// A finite source is exhausted.
    End,
}

/// Counters a source keeps about itself, for STATUS and the statistics line.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct SourceCounters {
    /// Frames the driver delivered that were older than the newest and were requeued unseen.
    pub skipped: u64,
    /// Frames rejected as corrupt.
    pub bad: u64,
    /// Times the device was (re-)opened after a failure.
    pub reopens: u64,
}

/// A source of frames in the camera's own pixel format.
pub trait Source: Send {
    /// The next frame, or why there is none. `Err` is fatal (the source cannot go on).
    fn next(&mut self) -> anyhow::Result<Next>;
    /// Short state for STATUS lines: `streaming`, `lost`, `reopening`, `replay`, ...
    fn state(&self) -> &'static str;
    fn counters(&self) -> SourceCounters;
    /// Whether frames keep coming whether or not anyone takes them (a camera, a replay in
    /// real time). The pipeline never makes such a source wait and drops frames instead; a
    /// source that can wait (a replay as fast as possible) waits, so no frame is dropped.
    fn is_live(&self) -> bool {
        true
    }
}
