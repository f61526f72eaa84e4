//! The serial link as a sink: the adapter between the pipeline's results and the link's own
//! thread in [`crate::link`]. It offers each published map version and passes the pipeline's
//! figures on for STATUS.

use crate::daemon::stats::Stats;
use crate::link::protocol::CameraState;
use crate::link::{SerialSink, StatusInput};
use crate::sink::{FrameResult, Sink};

/// The serial link as a pipeline sink: map versions are handed to the link's own thread, so
/// a slow or absent controller never holds up the pipeline.
pub struct LinkSink(Option<SerialSink>);

impl LinkSink {
    pub fn new(link: SerialSink) -> LinkSink {
        LinkSink(Some(link))
    }
}

impl Sink for LinkSink {
    fn accept(&mut self, _result: &FrameResult) -> anyhow::Result<()> {
        Ok(())
    }

    fn statistics(&mut self, stats: &Stats) {
        let camera = match stats.source_state.as_str() {
            "streaming" => CameraState::Streaming,
            "lost" | "reopening" => CameraState::Lost,
            "stalled" => CameraState::Stalled,
            "replay" | "ended" => CameraState::Replay,
            _ => CameraState::Unknown,
        };
        if let Some(link) = &self.0 {
            link.update_status(StatusInput {
                fps_in: stats.fps_in,
                fps_out: stats.fps_out,
                drops: stats.dropped,
                low_confidence: 0,
                camera,
            });
        }
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        if let Some(link) = self.0.take() {
            let s = link.shutdown();
            log::info!(
                "serial link: {} map versions published, {} delivered ({} whole), {} skipped, {} chunks, {} resent, {} NAKs, {} timeouts, {} REQUESTs",
                s.published, s.delivered, s.whole_maps, s.skipped, s.chunks, s.retransmits, s.naks, s.timeouts, s.requests
            );
        }
        Ok(())
    }
}
