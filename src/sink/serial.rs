//! The serial link as a sink: the adapter between the pipeline's results and the link's own
//! thread in [`crate::link`]. It offers each published map version and passes the pipeline's
//! figures on for STATUS.

use crate::link::protocol::CameraState;
use crate::link::{SerialSink, StatusInput};
use crate::sink::stats::Stats;
use crate::sink::{FrameResult, Sink};
use crate::source::SourceState;

/// The serial link as a pipeline sink: map versions are handed to the link's own thread, so
/// a slow or absent controller never holds up the pipeline.
pub struct LinkSink(Option<SerialSink>);

impl LinkSink {
    pub fn new(link: SerialSink) -> LinkSink {
        LinkSink(Some(link))
    }
}

impl Sink for LinkSink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        if let (Some(link), Some(update)) = (&self.0, &result.map_update) {
            link.offer_map(update);
        }
        Ok(())
    }

    fn statistics(&mut self, stats: &Stats) {
        if let Some(link) = &self.0 {
            link.update_status(StatusInput {
                fps_in: stats.fps_in,
                fps_out: stats.fps_out,
                drops: stats.dropped,
                low_confidence: stats.low_confidence,
                camera: camera_state(stats.source_state),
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

/// The source's state as the controller's STATUS message carries it.
fn camera_state(state: SourceState) -> CameraState {
    match state {
        SourceState::Starting => CameraState::Unknown,
        SourceState::Streaming => CameraState::Streaming,
        SourceState::Stalled => CameraState::Stalled,
        SourceState::Lost | SourceState::Reopening => CameraState::Lost,
        SourceState::Replay | SourceState::Ended => CameraState::Replay,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_source_state_has_its_status_code() {
        let codes = [
            (SourceState::Starting, 0),
            (SourceState::Streaming, 1),
            (SourceState::Stalled, 2),
            (SourceState::Lost, 3),
            (SourceState::Reopening, 3),
            (SourceState::Replay, 4),
            (SourceState::Ended, 4),
        ];
        for (state, code) in codes {
            assert_eq!(camera_state(state) as u8, code, "{state}");
        }
    }
}
