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

/// What a source is doing, for the statistics line, STATUS= and the serial link's STATUS
/// message: one type from the source to the wire, so no state is lost or misspelt on the way.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SourceState {
    /// Not polled yet.
    #[default]
    Starting,
    /// Frames arrive.
    Streaming,
    /// The camera is there (it opens) but sends no frames.
    Stalled,
    /// The camera failed or went away; re-opening has not failed yet.
    Lost,
    /// The camera is gone and re-open attempts fail.
    Reopening,
    /// Frames come from a recording or image files.
    Replay,
    /// A finite source has delivered everything.
    Ended,
}

impl std::fmt::Display for SourceState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SourceState::Starting => "starting",
            SourceState::Streaming => "streaming",
            SourceState::Stalled => "stalled",
            SourceState::Lost => "lost",
            SourceState::Reopening => "reopening",
            SourceState::Replay => "replay",
            SourceState::Ended => "ended",
        })
    }
}

/// A source of frames in the camera's own pixel format.
pub trait Source: Send {
    /// The next frame, or why there is none. `Err` is fatal (the source cannot go on).
    fn next(&mut self) -> anyhow::Result<Next>;
    /// What the source is doing, for STATUS.
    fn state(&self) -> SourceState;
    fn counters(&self) -> SourceCounters;
    /// Whether frames keep coming whether or not anyone takes them (a camera, a replay in
    /// real time). The pipeline never makes such a source wait and drops frames instead; a
    /// source that can wait (a replay as fast as possible) waits, so no frame is dropped.
    fn is_live(&self) -> bool {
        true
    }
}
