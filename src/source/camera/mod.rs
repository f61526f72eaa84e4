//! Live capture from a V4L2 camera: the `[camera]` config section, format and control
//! negotiation, and [`Camera`], the [`Source`] that streams mmap buffers and always hands out
//! the newest frame.
//!
//! The `v4l` crate opens the device and negotiates formats; buffers, dequeueing and controls
//! go through its ioctl layer (`v4l::v4l2`) instead of its high-level stream, because that
//! stream re-queues a buffer the kernel still owns after a poll timeout, hands out whole
//! mapped buffers instead of `bytesused`, panics in `Drop` when STREAMOFF fails on a vanished
//! device, and cannot drain the queue to reach the newest frame. Controls are enumerated with
//! `VIDIOC_QUERYCTRL` because the crate's `query_controls` panics on control types it does not
//! know (vivid has several).

use crate::backoff::Backoff;
use crate::source::frame::{PixelFormat, RawFrame};
use crate::source::{Next, Source, SourceCounters, SourceState};
mod controls;
mod device;
mod stream;

pub use controls::{control_name, query_controls, ControlInfo};
pub use device::{query_formats, FormatOffer};
use stream::{timestamp_us, Stream};

use crate::validate::{check_range, Invalid};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use v4l::v4l_sys::*;

/// The `[camera]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Device node: `/dev/video0` or a stable `/dev/v4l/by-id/...` link.
    pub device: PathBuf,
    /// Pixel format asked of the driver: `GREY`, `YUYV`, `MJPEG` or `RGB24`.
    pub format: String,
    pub width: u32,
    pub height: u32,
    /// Frames per second asked of the driver.
    pub fps: u32,
    /// mmap buffers: enough that the driver always has one to fill while we hold one.
    pub buffers: u32,
    /// How long one poll waits for a frame. No frame for this long (or for three frame
    /// intervals, if longer) counts as a stall and the camera is re-opened.
    pub dequeue_timeout_ms: u64,
    /// First wait before re-opening a lost camera; doubles per failed attempt.
    pub reopen_min_ms: u64,
    /// Longest wait between re-open attempts.
    pub reopen_max_ms: u64,
    /// `false` switches auto exposure off (manual exposure); unset leaves the device as it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub auto_exposure: Option<bool>,
    /// Exposure time in the driver's unit (UVC: 100 µs); implies manual exposure.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gain: Option<i64>,
    /// White balance temperature in kelvin; implies manual white balance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub white_balance: Option<i64>,
    /// Focus position in the driver's unit; implies manual focus.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub focus: Option<i64>,
    /// Any other control by its name as `honeycombd devices` prints it (`brightness`,
    /// `power_line_frequency`, ...), set after the ones above.
    pub controls: BTreeMap<String, i64>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            device: PathBuf::from("/dev/video0"),
            format: "YUYV".into(),
            width: 1280,
            height: 960,
            fps: 30,
            buffers: 4,
            dequeue_timeout_ms: 1000,
            reopen_min_ms: 250,
            reopen_max_ms: 8000,
            auto_exposure: None,
            exposure: None,
            gain: None,
            white_balance: None,
            focus: None,
            controls: BTreeMap::new(),
        }
    }
}

impl CameraConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        if self.device.as_os_str().is_empty() {
            return Err(Invalid::new("device", "must name a device node"));
        }
        self.pixel_format()?;
        check_range("width", self.width, 16, 8192)?;
        check_range("height", self.height, 16, 8192)?;
        check_range("fps", self.fps, 1, 1000)?;
        check_range("buffers", self.buffers, 2, 32)?;
        check_range("dequeue_timeout_ms", self.dequeue_timeout_ms, 50, 1000)?;
        check_range("reopen_min_ms", self.reopen_min_ms, 10, 60_000)?;
        check_range(
            "reopen_max_ms",
            self.reopen_max_ms,
            self.reopen_min_ms,
            600_000,
        )?;
        if self.auto_exposure == Some(true) && self.exposure.is_some() {
            return Err(Invalid::new(
                "exposure",
                "a fixed exposure needs auto_exposure = false (or unset)",
            ));
        }
        for name in self.controls.keys() {
            if name.is_empty()
                || !name
                    .bytes()
                    .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_')
            {
                return Err(Invalid::new(
                    format!("controls.{name}"),
                    "control names are lower case with underscores, as `honeycombd devices` prints them",
                ));
            }
        }
        Ok(())
    }

    /// The configured pixel format.
    pub fn pixel_format(&self) -> Result<PixelFormat, Invalid> {
        PixelFormat::from_name(&self.format).ok_or_else(|| {
            Invalid::new(
                "format",
                format!("`{}` is not one of GREY, YUYV, MJPEG, RGB24", self.format),
            )
        })
    }
}

/// The device is not there (no node, or its driver is gone): the reason, from `open(2)`.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct Absent(String);

/// Where a camera is in its life, as `state()` reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Streaming,
    /// Open, or re-opening fine, but no frame has come since frames stopped: the device is
    /// there and the driver answers, so it is the camera (or its cable) that is stuck.
    Stalled,
    /// Lost (unplugged, fatal stream error, a re-open that fails): waiting to re-open.
    Lost,
}

impl State {
    /// The state once a stream has (re-)started: a camera that stalled is only streaming
    /// again when a frame comes, not when the device opens.
    fn opened(self) -> State {
        match self {
            State::Stalled => State::Stalled,
            State::Streaming | State::Lost => State::Streaming,
        }
    }

    /// As STATUS reports it: a loss is `lost` until a re-open attempt has failed.
    fn reported(self, failed_attempts: u32) -> SourceState {
        match self {
            State::Streaming => SourceState::Streaming,
            State::Stalled => SourceState::Stalled,
            State::Lost if failed_attempts == 0 => SourceState::Lost,
            State::Lost => SourceState::Reopening,
        }
    }
}

/// A live V4L2 camera as a frame [`Source`].
///
/// Each `next()` waits up to `dequeue_timeout_ms` for the driver, then drains every filled
/// buffer, keeps the newest good one and re-queues the rest (counted as skipped). A stall or
/// an unplug closes the device; later calls re-open it with exponential back-off from
/// `reopen_min_ms` to `reopen_max_ms`, sleeping (never spinning) in between and returning
/// [`Next::Idle`] within about a second so the caller can notice a shutdown.
pub struct Camera {
    config: CameraConfig,
    format: PixelFormat,
    stream: Option<Stream>,
    state: State,
    counters: SourceCounters,
    /// Seq of the next buffer dequeued: every captured frame gets one, so gaps show skips.
    next_seq: u64,
    backoff: Backoff,
    retry_at: Instant,
    failed_attempts: u32,
    /// Why the last open attempt failed, so a repeat of the same failure is not logged again.
    last_failure: String,
    /// Bad frames not yet reported (a drain can find several).
    pending_bad: std::collections::VecDeque<(u64, String)>,
}

impl Camera {
    /// Opens the configured device, negotiates the format, size and rate, sets the controls
    /// and starts streaming. Input errors are returned (bad config, no such device, format,
    /// size or control not offered); a device that opens but fails to stream (busy, STREAMON
    /// error) starts out lost and is re-opened with back-off like any later failure.
    pub fn open(config: &CameraConfig) -> anyhow::Result<Camera> {
        Camera::start(config, false)
    }

    /// Like [`Camera::open`], but a device that is not there yet (its node is missing, or its
    /// driver is gone) is waited for with the same capped back-off as a re-open, instead of
    /// being an error: the daemon may start before the camera's driver has loaded or while
    /// the camera is unplugged. The wait is logged once; the caller keeps polling `next()`,
    /// which returns [`Next::Idle`] within about a second.
    pub fn open_waiting(config: &CameraConfig) -> anyhow::Result<Camera> {
        Camera::start(config, true)
    }

    fn start(config: &CameraConfig, wait_for_device: bool) -> anyhow::Result<Camera> {
        config
            .validate()
            .map_err(|i| crate::input_error(format!("camera.{}: {}", i.key, i.reason)))?;
        let format = config
            .pixel_format()
            .map_err(|i| crate::input_error(i.reason))?;
        let mut camera = Camera {
            config: config.clone(),
            format,
            stream: None,
            state: State::Lost,
            counters: SourceCounters::default(),
            next_seq: 0,
            backoff: Backoff::new(config.reopen_min_ms, config.reopen_max_ms),
            retry_at: Instant::now(),
            failed_attempts: 0,
            last_failure: String::new(),
            pending_bad: Default::default(),
        };
        match Stream::open(config, format) {
            Ok(stream) => camera.streaming(stream),
            Err(e) => match e.downcast::<Absent>() {
                Ok(Absent(reason)) if wait_for_device => {
                    camera.stream = None;
                    camera.retry_at = Instant::now() + camera.backoff.next_delay();
                    log::warn!(
                        "camera {}: not there yet ({reason}); waiting for it with back-off up to {} ms",
                        config.device.display(),
                        config.reopen_max_ms
                    );
                    // Re-open attempts log only a *different* failure.
                    camera.last_failure = format!("cannot open: {reason}");
                }
                Ok(Absent(reason)) => {
                    return Err(crate::input_error(format!(
                        "{}: cannot open: {reason}",
                        config.device.display()
                    )))
                }
                // A wrong config stays wrong: stop with its one line.
                Err(e) if e.chain().any(|c| c.is::<crate::InputError>()) => return Err(e),
                // The device exists but fails to start (busy, STREAMON error): retry as for
                // a loss.
                Err(e) => camera.lose(&format!("{e:#}"), State::Lost),
            },
        }
        Ok(camera)
    }

    /// Takes a freshly started stream into use and says so.
    fn streaming(&mut self, stream: Stream) {
        let again = if self.counters.reopens > 0 || self.failed_attempts > 0 {
            format!(" after {} failed attempt(s)", self.failed_attempts)
        } else {
            String::new()
        };
        log::info!(
            "camera {}: streaming {} {}x{} at {:.2} fps with {} buffers{again}",
            self.config.device.display(),
            self.format,
            self.config.width,
            self.config.height,
            stream.fps,
            stream.buffers.len()
        );
        self.stream = Some(stream);
        self.state = self.state.opened();
        self.failed_attempts = 0;
        self.last_failure.clear();
    }

    /// Closes the device after a failure (`state` says which kind) and schedules the first
    /// re-open attempt.
    fn lose(&mut self, reason: &str, state: State) {
        self.stream = None;
        self.state = state;
        self.backoff.reset();
        self.retry_at = Instant::now() + self.backoff.next_delay();
        self.failed_attempts = 0;
        self.last_failure.clear();
        log::warn!(
            "camera {}: lost ({reason}); re-opening with back-off up to {} ms",
            self.config.device.display(),
            self.config.reopen_max_ms
        );
    }

    /// One re-open attempt when it is due; sleeps (at most a second) when it is not. A failure
    /// is logged only when its reason differs from the last one, so a camera that stays away
    /// costs one line, however long it is gone.
    fn try_reopen(&mut self) {
        let now = Instant::now();
        if now < self.retry_at {
            std::thread::sleep((self.retry_at - now).min(Duration::from_secs(1)));
            return;
        }
        match Stream::open(&self.config, self.format) {
            Ok(stream) => {
                self.counters.reopens += 1;
                self.streaming(stream);
            }
            Err(e) => {
                self.failed_attempts += 1;
                // The device does not even open: it is gone, not merely stuck.
                self.state = State::Lost;
                let delay = self.backoff.next_delay();
                self.retry_at = Instant::now() + delay;
                let reason = match e.downcast_ref::<Absent>() {
                    Some(Absent(reason)) => format!("cannot open: {reason}"),
                    None => format!("{e:#}"),
                };
                if reason != self.last_failure {
                    log::warn!(
                        "camera {}: re-open failed ({reason}); retrying with back-off up to {} ms",
                        self.config.device.display(),
                        self.config.reopen_max_ms
                    );
                    self.last_failure = reason;
                } else {
                    log::debug!(
                        "camera {}: re-open failed again, next try in {} ms",
                        self.config.device.display(),
                        delay.as_millis()
                    );
                }
            }
        }
    }
}

impl Source for Camera {
    fn next(&mut self) -> anyhow::Result<Next> {
        // Bad frames found while draining are reported one per call, so each is counted.
        if let Some((seq, reason)) = self.pending_bad.pop_front() {
            return Ok(Next::Bad { seq, reason });
        }
        let Some(stream) = self.stream.as_mut() else {
            self.try_reopen();
            return Ok(Next::Idle);
        };
        stream.requeue_held();
        let mut bad = Vec::new();
        match stream.wait(self.config.dequeue_timeout_ms) {
            Ok(true) => stream.last_buffer_at = Instant::now(),
            Ok(false) => {
                // A slow rate is not a stall: wait at least three frame intervals.
                let stall = Duration::from_millis(self.config.dequeue_timeout_ms)
                    .max(Duration::from_secs_f64(3.0 / stream.fps.max(0.01)));
                let quiet = stream.last_buffer_at.elapsed();
                if quiet >= stall {
                    self.lose(
                        &format!("no frame for {} ms", quiet.as_millis()),
                        State::Stalled,
                    );
                }
                return Ok(Next::Idle);
            }
            Err(e) => {
                self.lose(&e.to_string(), State::Lost);
                return Ok(Next::Idle);
            }
        }
        // Drain the queue: the newest good buffer wins, older ones go back to the driver.
        let mut newest: Option<(u64, v4l2_buffer)> = None;
        loop {
            let buf = match stream.dequeue() {
                Ok(Some(buf)) => buf,
                Ok(None) => break,
                Err(e) => {
                    self.lose(&format!("VIDIOC_DQBUF: {e}"), State::Lost);
                    return Ok(Next::Idle);
                }
            };
            let seq = self.next_seq;
            self.next_seq += 1;
            if let Err(reason) =
                stream.check(&buf, self.format, self.config.width, self.config.height)
            {
                bad.push((seq, reason));
                stream.queue(seq, buf.index, &mut bad);
                continue;
            }
            if let Some((older_seq, older)) = newest.replace((seq, buf)) {
                self.counters.skipped += 1;
                stream.queue(older_seq, older.index, &mut bad);
            }
        }
        let frame = newest.map(|(seq, buf)| {
            let frame = RawFrame {
                seq,
                timestamp_us: timestamp_us(&buf),
                format: self.format,
                width: self.config.width,
                height: self.config.height,
                data: stream.copy_out(&buf, self.format, self.config.width, self.config.height),
            };
            stream.queue(seq, buf.index, &mut bad);
            frame
        });
        for (seq, reason) in bad {
            self.counters.bad += 1;
            log::debug!(
                "camera {}: frame {seq} is bad: {reason}",
                self.config.device.display()
            );
            self.pending_bad.push_back((seq, reason));
        }
        Ok(match frame {
            Some(frame) => {
                self.state = State::Streaming;
                Next::Frame(frame)
            }
            None => match self.pending_bad.pop_front() {
                Some((seq, reason)) => Next::Bad { seq, reason },
                None => Next::Idle,
            },
        })
    }

    fn state(&self) -> SourceState {
        self.state.reported(self.failed_attempts)
    }

    fn counters(&self) -> SourceCounters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::controls::ControlKey;
    use super::*;

    #[test]
    fn control_names_follow_driver_labels() {
        assert_eq!(
            control_name("Exposure Time, Absolute"),
            "exposure_time_absolute"
        );
        assert_eq!(
            control_name("White Balance Temperature"),
            "white_balance_temperature"
        );
        assert_eq!(control_name("Gain"), "gain");
    }

    #[test]
    fn default_config_is_valid_and_bad_values_name_their_key() {
        CameraConfig::default().validate().unwrap();
        let bad = |edit: fn(&mut CameraConfig), key: &str| {
            let mut c = CameraConfig::default();
            edit(&mut c);
            assert_eq!(c.validate().unwrap_err().key, key);
        };
        bad(|c| c.format = "NV12".into(), "format");
        bad(|c| c.buffers = 1, "buffers");
        bad(|c| c.fps = 0, "fps");
        bad(|c| c.width = 100_000, "width");
        bad(|c| c.dequeue_timeout_ms = 5000, "dequeue_timeout_ms");
        bad(|c| c.reopen_max_ms = 1, "reopen_max_ms");
        bad(
            |c| {
                c.auto_exposure = Some(true);
                c.exposure = Some(100);
            },
            "exposure",
        );
        bad(
            |c| {
                c.controls.insert("Brightness".into(), 1);
            },
            "controls.Brightness",
        );
    }

    #[test]
    fn manual_values_switch_their_automatic_mode_off_first() {
        let c = CameraConfig {
            exposure: Some(200),
            focus: Some(10),
            ..Default::default()
        };
        let ids: Vec<u32> = c
            .control_requests()
            .iter()
            .map(|(k, _)| match k {
                ControlKey::Id(id) => *id,
                ControlKey::Name(_) => 0,
            })
            .collect();
        assert_eq!(
            ids,
            [
                V4L2_CID_EXPOSURE_AUTO,
                V4L2_CID_FOCUS_AUTO,
                V4L2_CID_EXPOSURE_ABSOLUTE,
                V4L2_CID_FOCUS_ABSOLUTE
            ]
        );
    }

    #[test]
    fn a_stall_is_reported_until_a_frame_comes_and_a_failing_reopen_as_a_loss() {
        // Frames stop: stalled, also once the device has been re-opened without a frame.
        let stalled = State::Stalled;
        assert_eq!(stalled.reported(0), SourceState::Stalled);
        assert_eq!(stalled.opened().reported(0), SourceState::Stalled);
        // An unplug or a stream error is a loss, reopening once an attempt has failed; a
        // device that opens again streams.
        assert_eq!(State::Lost.reported(0), SourceState::Lost);
        assert_eq!(State::Lost.reported(2), SourceState::Reopening);
        assert_eq!(State::Lost.opened(), State::Streaming);
        assert_eq!(State::Streaming.reported(5), SourceState::Streaming);
    }

    #[test]
    fn missing_device_is_a_clear_error() {
        let c = CameraConfig {
            device: "/dev/video-does-not-exist".into(),
            ..Default::default()
        };
        let err = format!("{:#}", Camera::open(&c).err().unwrap());
        assert!(
            err.contains("/dev/video-does-not-exist: cannot open"),
            "{err}"
        );
    }
}
