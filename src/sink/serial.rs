//! The serial link as a sink: the adapter between the pipeline's results and the link's own
//! thread in [`crate::link`].

use crate::daemon::stats::Stats;
use crate::link::protocol::CameraState;
use crate::link::SerialSink;
use crate::sink::{FrameResult, Sink};

/// The serial link as a pipeline sink: results are handed to the link's own thread, so a
/// slow or absent controller never holds up the pipeline.
pub struct LinkSink(Option<SerialSink>);

impl LinkSink {
    pub fn new(link: SerialSink) -> LinkSink {
        LinkSink(Some(link))
    }
}

impl Sink for LinkSink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        if let Some(link) = &self.0 {
            link.offer(result.seq, result.timestamp_us, &result.detection);
        }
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
            link.update_status(stats.fps_in, stats.fps_out, stats.dropped, camera);
        }
    }

    fn finish(&mut self) -> anyhow::Result<()> {
        if let Some(link) = self.0.take() {
            let s = link.shutdown();
            log::info!(
                "serial link: {} results offered, {} sent, {} acknowledged, {} superseded, {} retransmits, {} failed",
                s.offered, s.sent, s.acked, s.superseded, s.retransmits, s.failed
            );
        }
        Ok(())
    }
}
