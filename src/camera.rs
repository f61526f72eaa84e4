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

use crate::config::{check_range, Invalid};
use crate::frame::{PixelFormat, RawFrame};
use crate::source::{Next, Source, SourceCounters};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io;
use std::os::raw::c_void;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use v4l::v4l_sys::*;
use v4l::video::Capture;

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

    /// The controls to set, in order: the automatic modes first (a manual value is refused
    /// while its automatic mode is on), then the values, then the named extras.
    fn control_requests(&self) -> Vec<(ControlKey, i64)> {
        let mut out = Vec::new();
        let manual_exposure = self.auto_exposure == Some(false) || self.exposure.is_some();
        if manual_exposure {
            out.push((
                ControlKey::Id(V4L2_CID_EXPOSURE_AUTO),
                v4l2_exposure_auto_type_V4L2_EXPOSURE_MANUAL as i64,
            ));
        } else if self.auto_exposure == Some(true) {
            out.push((
                ControlKey::Id(V4L2_CID_EXPOSURE_AUTO),
                v4l2_exposure_auto_type_V4L2_EXPOSURE_APERTURE_PRIORITY as i64,
            ));
        }
        if self.white_balance.is_some() {
            out.push((ControlKey::Id(V4L2_CID_AUTO_WHITE_BALANCE), 0));
        }
        if self.focus.is_some() {
            out.push((ControlKey::Id(V4L2_CID_FOCUS_AUTO), 0));
        }
        for (id, value) in [
            (V4L2_CID_EXPOSURE_ABSOLUTE, self.exposure),
            (V4L2_CID_GAIN, self.gain),
            (V4L2_CID_WHITE_BALANCE_TEMPERATURE, self.white_balance),
            (V4L2_CID_FOCUS_ABSOLUTE, self.focus),
        ] {
            if let Some(v) = value {
                out.push((ControlKey::Id(id), v));
            }
        }
        for (name, &v) in &self.controls {
            out.push((ControlKey::Name(name.clone()), v));
        }
        out
    }
}

/// A control as the config names it.
#[derive(Debug, Clone)]
enum ControlKey {
    Id(u32),
    Name(String),
}

/// One control a device offers, from `VIDIOC_QUERYCTRL`.
#[derive(Debug, Clone)]
pub struct ControlInfo {
    pub id: u32,
    /// The name as the driver gives it (`Exposure Time, Absolute`).
    pub label: String,
    /// The name the config uses: lower case, words joined by `_` (`exposure_time_absolute`).
    pub name: String,
    pub kind: &'static str,
    pub minimum: i64,
    pub maximum: i64,
    pub step: i64,
    pub default: i64,
    /// The current value, when it can be read.
    pub value: Option<i64>,
    pub read_only: bool,
    pub inactive: bool,
    /// Menu entries (index, name) for menu controls.
    pub menu: Vec<(u32, String)>,
}

/// The config name of a driver's control label: `Exposure Time, Absolute` →
/// `exposure_time_absolute`.
pub fn control_name(label: &str) -> String {
    label
        .split(|c: char| !c.is_ascii_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(|w| w.to_ascii_lowercase())
        .collect::<Vec<_>>()
        .join("_")
}

fn c_string(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// The value controls of the open device `fd`, in driver order (control classes, buttons and
/// compound controls left out: the config cannot set them).
pub fn query_controls(fd: i32) -> Vec<ControlInfo> {
    let mut out = Vec::new();
    let mut id = 0u32;
    loop {
        // SAFETY: v4l2_queryctrl is plain data; all-zero is a valid value.
        let mut q: v4l2_queryctrl = unsafe { std::mem::zeroed() };
        q.id = id | V4L2_CTRL_FLAG_NEXT_CTRL;
        // SAFETY: the ioctl writes at most size_of::<v4l2_queryctrl>() bytes into `q`.
        if unsafe {
            v4l::v4l2::ioctl(
                fd,
                v4l::v4l2::vidioc::VIDIOC_QUERYCTRL,
                &mut q as *mut _ as *mut c_void,
            )
        }
        .is_err()
        {
            return out;
        }
        id = q.id;
        let kind = match q.type_ {
            1 => "int",
            2 => "bool",
            3 => "menu",
            9 => "intmenu",
            _ => continue,
        };
        if q.flags & V4L2_CTRL_FLAG_DISABLED != 0 {
            continue;
        }
        let label = c_string(&q.name);
        let mut menu = Vec::new();
        if kind == "menu" || kind == "intmenu" {
            for index in q.minimum.max(0)..=q.maximum.max(0) {
                // SAFETY: as above, plain data.
                let mut m: v4l2_querymenu = unsafe { std::mem::zeroed() };
                m.id = q.id;
                m.index = index as u32;
                // SAFETY: the ioctl fills `m`; drivers may refuse indexes inside the range.
                if unsafe {
                    v4l::v4l2::ioctl(
                        fd,
                        v4l::v4l2::vidioc::VIDIOC_QUERYMENU,
                        &mut m as *mut _ as *mut c_void,
                    )
                }
                .is_ok()
                {
                    // SAFETY: the union member follows from the control type.
                    let text = unsafe {
                        if kind == "menu" {
                            c_string(&m.__bindgen_anon_1.name)
                        } else {
                            { m.__bindgen_anon_1.value }.to_string()
                        }
                    };
                    menu.push((m.index, text));
                }
            }
        }
        out.push(ControlInfo {
            id: q.id,
            name: control_name(&label),
            label,
            kind,
            minimum: q.minimum as i64,
            maximum: q.maximum as i64,
            step: q.step as i64,
            default: q.default_value as i64,
            value: get_control(fd, q.id).ok(),
            read_only: q.flags & V4L2_CTRL_FLAG_READ_ONLY != 0,
            inactive: q.flags & V4L2_CTRL_FLAG_INACTIVE != 0,
            menu,
        });
    }
}

fn get_control(fd: i32, id: u32) -> io::Result<i64> {
    let mut c = v4l2_control { id, value: 0 };
    // SAFETY: the ioctl reads and writes one v4l2_control.
    unsafe {
        v4l::v4l2::ioctl(
            fd,
            v4l::v4l2::vidioc::VIDIOC_G_CTRL,
            &mut c as *mut _ as *mut c_void,
        )
    }?;
    Ok(c.value as i64)
}

fn set_control(fd: i32, id: u32, value: i64) -> io::Result<()> {
    let mut c = v4l2_control {
        id,
        value: value as i32,
    };
    // SAFETY: the ioctl reads and writes one v4l2_control.
    unsafe {
        v4l::v4l2::ioctl(
            fd,
            v4l::v4l2::vidioc::VIDIOC_S_CTRL,
            &mut c as *mut _ as *mut c_void,
        )
    }
}

/// Sets the configured controls on `fd` and reads each back; the error names the control and
/// what the device offers. A value the driver rounds (to its step) is logged, not refused.
fn apply_controls(fd: i32, device: &Path, config: &CameraConfig) -> anyhow::Result<()> {
    let requests = config.control_requests();
    if requests.is_empty() {
        return Ok(());
    }
    let available = query_controls(fd);
    for (key, value) in requests {
        let found = available.iter().find(|c| match &key {
            ControlKey::Id(id) => c.id == *id,
            ControlKey::Name(name) => &c.name == name,
        });
        let Some(control) = found else {
            let wanted = match &key {
                ControlKey::Id(id) => format!("control {id:#x}"),
                ControlKey::Name(name) => format!("control `{name}`"),
            };
            let names: Vec<&str> = available.iter().map(|c| c.name.as_str()).collect();
            return Err(crate::input_error(format!(
                "{}: has no {wanted} (key camera.{}); its controls are: {}",
                device.display(),
                config_key_of(&key),
                if names.is_empty() {
                    "none".to_string()
                } else {
                    names.join(", ")
                }
            )));
        };
        if value < control.minimum || value > control.maximum {
            return Err(crate::input_error(format!(
                "{}: control `{}` = {value} is out of the device's range {}..={} (key camera.{})",
                device.display(),
                control.name,
                control.minimum,
                control.maximum,
                config_key_of(&key)
            )));
        }
        set_control(fd, control.id, value).map_err(|e| {
            crate::input_error(format!(
                "{}: cannot set control `{}` to {value}: {e}",
                device.display(),
                control.name
            ))
        })?;
        match get_control(fd, control.id) {
            Ok(now) if now == value => {
                log::info!("camera {}: {} = {now}", device.display(), control.name)
            }
            Ok(now) => log::warn!(
                "camera {}: {} asked {value}, the device holds {now}",
                device.display(),
                control.name
            ),
            Err(e) => log::warn!(
                "camera {}: {} set to {value}, cannot read it back: {e}",
                device.display(),
                control.name
            ),
        }
    }
    Ok(())
}

fn config_key_of(key: &ControlKey) -> String {
    match key {
        ControlKey::Name(name) => format!("controls.{name}"),
        ControlKey::Id(V4L2_CID_EXPOSURE_AUTO) => "auto_exposure".into(),
        ControlKey::Id(V4L2_CID_EXPOSURE_ABSOLUTE) => "exposure".into(),
        ControlKey::Id(V4L2_CID_GAIN) => "gain".into(),
        ControlKey::Id(V4L2_CID_AUTO_WHITE_BALANCE | V4L2_CID_WHITE_BALANCE_TEMPERATURE) => {
            "white_balance".into()
        }
        ControlKey::Id(_) => "focus".into(),
    }
}

/// What a device offers for capture, for `honeycombd devices` and for error messages.
#[derive(Debug, Clone)]
pub struct FormatOffer {
    pub fourcc: String,
    pub description: String,
    /// Discrete sizes, or one `min..max` entry for stepwise sizes, each with its rates.
    pub sizes: Vec<(String, Vec<String>)>,
}

/// The capture formats of an open device with their sizes and frame rates.
pub fn query_formats(device: &v4l::Device) -> io::Result<Vec<FormatOffer>> {
    let mut out = Vec::new();
    for desc in device.enum_formats()? {
        let fourcc = String::from_utf8_lossy(&desc.fourcc.repr).into_owned();
        let mut sizes = Vec::new();
        for size in device.enum_framesizes(desc.fourcc).unwrap_or_default() {
            match size.size {
                v4l::framesize::FrameSizeEnum::Discrete(d) => {
                    let rates = device
                        .enum_frameintervals(desc.fourcc, d.width, d.height)
                        .unwrap_or_default()
                        .into_iter()
                        .map(|i| match i.interval {
                            v4l::frameinterval::FrameIntervalEnum::Discrete(f) => fps_text(f),
                            v4l::frameinterval::FrameIntervalEnum::Stepwise(s) => {
                                format!("{}..{}", fps_text(s.max), fps_text(s.min))
                            }
                        })
                        .collect();
                    sizes.push((format!("{}x{}", d.width, d.height), rates));
                }
                v4l::framesize::FrameSizeEnum::Stepwise(s) => sizes.push((
                    format!(
                        "{}x{}..{}x{} (step {}x{})",
                        s.min_width,
                        s.min_height,
                        s.max_width,
                        s.max_height,
                        s.step_width,
                        s.step_height
                    ),
                    Vec::new(),
                )),
            }
        }
        out.push(FormatOffer {
            fourcc,
            description: desc.description,
            sizes,
        });
    }
    Ok(out)
}

fn fps_text(interval: v4l::Fraction) -> String {
    if interval.numerator == 0 {
        return "?".into();
    }
    let fps = interval.denominator as f64 / interval.numerator as f64;
    if fps.fract() == 0.0 {
        format!("{fps:.0}")
    } else {
        format!("{fps:.2}")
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
    /// Lost (unplugged, stalled, fatal stream error): waiting to re-open.
    Lost,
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
    backoff: Duration,
    retry_at: Instant,
    failed_attempts: u32,
    /// Why the last open attempt failed, so a repeat of the same failure is not logged again.
    last_failure: String,
    /// Bad frames not yet reported (a drain can find several).
    pending_bad: std::collections::VecDeque<(u64, String)>,
}

/// An open, streaming device with its mapped buffers.
struct Stream {
    /// Owns the fd below; it closes when the Stream is dropped, after the buffers are freed.
    _device: v4l::Device,
    fd: i32,
    buffers: Vec<Mapped>,
    stride: usize,
    /// Buffers (with the seq of their frame) we hold because QBUF failed; queued again on
    /// the next poll.
    unqueued: Vec<(u64, u32)>,
    /// The first frame after STREAMON is often garbage (half-exposed, stale DMA): dropped.
    first_frame_pending: bool,
    /// When the driver last had a buffer ready (or the stream started), to tell a stall.
    last_buffer_at: Instant,
    /// The frame rate the driver runs at (the configured one when it does not say).
    fps: f64,
}

struct Mapped {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: the mappings belong to the device fd the Stream owns and are only touched by the
// thread that owns the Stream.
unsafe impl Send for Stream {}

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
            backoff: Duration::from_millis(config.reopen_min_ms),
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
                    camera.retry_at = Instant::now() + camera.backoff;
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
                Err(e) => camera.lose(&format!("{e:#}")),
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
        self.state = State::Streaming;
        self.failed_attempts = 0;
        self.last_failure.clear();
    }

    /// Closes the device after a failure and schedules the first re-open attempt.
    fn lose(&mut self, reason: &str) {
        self.stream = None;
        self.state = State::Lost;
        self.backoff = Duration::from_millis(self.config.reopen_min_ms);
        self.retry_at = Instant::now() + self.backoff;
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
                self.backoff =
                    (self.backoff * 2).min(Duration::from_millis(self.config.reopen_max_ms));
                self.retry_at = Instant::now() + self.backoff;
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
                        self.backoff.as_millis()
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
                    self.lose(&format!("no frame for {} ms", quiet.as_millis()));
                }
                return Ok(Next::Idle);
            }
            Err(e) => {
                self.lose(&e.to_string());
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
                    self.lose(&format!("VIDIOC_DQBUF: {e}"));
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
            Some(frame) => Next::Frame(frame),
            None => match self.pending_bad.pop_front() {
                Some((seq, reason)) => Next::Bad { seq, reason },
                None => Next::Idle,
            },
        })
    }

    fn state(&self) -> &'static str {
        match self.state {
            State::Streaming => "streaming",
            State::Lost if self.failed_attempts == 0 => "lost",
            State::Lost => "reopening",
        }
    }

    fn counters(&self) -> SourceCounters {
        self.counters
    }
}

/// The buffer's capture time (CLOCK_MONOTONIC for the usual drivers), or now if it has none.
fn timestamp_us(buf: &v4l2_buffer) -> u64 {
    let t = buf.timestamp;
    if t.tv_sec > 0 || t.tv_usec > 0 {
        return t.tv_sec as u64 * 1_000_000 + t.tv_usec as u64;
    }
    // SAFETY: clock_gettime writes one timespec.
    let mut now: libc::timespec = unsafe { std::mem::zeroed() };
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut now) };
    now.tv_sec as u64 * 1_000_000 + now.tv_nsec as u64 / 1000
}

fn buffer_desc(index: u32) -> v4l2_buffer {
    // SAFETY: v4l2_buffer is plain data; all-zero is valid.
    let mut buf: v4l2_buffer = unsafe { std::mem::zeroed() };
    buf.index = index;
    buf.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = v4l2_memory_V4L2_MEMORY_MMAP;
    buf
}

impl Stream {
    /// Opens the device, negotiates, sets controls, maps and queues the buffers, streams on.
    fn open(config: &CameraConfig, format: PixelFormat) -> anyhow::Result<Stream> {
        let path = &config.device;
        let device = v4l::Device::with_path(path).map_err(|e| {
            match e.raw_os_error() {
                // No node, or a node whose driver or device has gone: it may come (back).
                Some(libc::ENOENT | libc::ENODEV | libc::ENXIO) => {
                    anyhow::Error::new(Absent(e.to_string()))
                }
                _ => crate::input_error(format!("{}: cannot open: {e}", path.display())),
            }
        })?;
        let caps = device.query_caps().map_err(|e| {
            crate::input_error(format!("{}: not a V4L2 device: {e}", path.display()))
        })?;
        let wanted_caps = v4l::capability::Flags::VIDEO_CAPTURE | v4l::capability::Flags::STREAMING;
        if !caps.capabilities.contains(wanted_caps) {
            return Err(crate::input_error(format!(
                "{}: {} ({}) is not a streaming single-plane capture device",
                path.display(),
                caps.card,
                caps.driver
            )));
        }
        let offers = query_formats(&device).map_err(|e| {
            crate::input_error(format!("{}: cannot list formats: {e}", path.display()))
        })?;
        let fourcc = String::from_utf8_lossy(&format.fourcc()).into_owned();
        let Some(offer) = offers.iter().find(|o| {
            PixelFormat::from_fourcc(o.fourcc.as_bytes().try_into().unwrap_or_default())
                == Some(format)
        }) else {
            let list: Vec<String> = offers
                .iter()
                .map(|o| format!("{} ({})", o.fourcc, o.description))
                .collect();
            return Err(crate::input_error(format!(
                "{}: does not offer {format} (key camera.format); it offers: {}",
                path.display(),
                if list.is_empty() {
                    "nothing".to_string()
                } else {
                    list.join(", ")
                }
            )));
        };
        let asked = v4l::Format::new(
            config.width,
            config.height,
            v4l::FourCC::new(
                &offer
                    .fourcc
                    .as_bytes()
                    .try_into()
                    .unwrap_or(format.fourcc()),
            ),
        );
        let got = device.set_format(&asked).map_err(|e| {
            crate::input_error(format!(
                "{}: cannot set format {fourcc}: {e}",
                path.display()
            ))
        })?;
        if (got.width, got.height) != (config.width, config.height) {
            let sizes: Vec<&str> = offer.sizes.iter().map(|s| s.0.as_str()).collect();
            return Err(crate::input_error(format!(
                "{}: does not offer {format} at {}x{} (keys camera.width, camera.height), the driver chose {}x{}; sizes offered: {}",
                path.display(),
                config.width,
                config.height,
                got.width,
                got.height,
                sizes.join(", ")
            )));
        }
        let bytes_per_pixel = match format {
            PixelFormat::Grey => 1,
            PixelFormat::Yuyv => 2,
            PixelFormat::Rgb24 => 3,
            PixelFormat::Mjpeg => 0,
        };
        let stride = (got.stride as usize).max(config.width as usize * bytes_per_pixel);
        let fps = match device.set_params(&v4l::video::capture::Parameters::with_fps(config.fps)) {
            Ok(params) if params.interval.numerator > 0 && params.interval.denominator > 0 => {
                let fps = params.interval.denominator as f64 / params.interval.numerator as f64;
                if (fps - config.fps as f64).abs() > 0.5 {
                    log::warn!(
                        "camera {}: asked {} fps, the driver gives {fps:.2}",
                        path.display(),
                        config.fps
                    );
                }
                fps
            }
            Ok(_) => config.fps as f64,
            Err(e) => {
                log::warn!(
                    "camera {}: cannot set {} fps: {e}",
                    path.display(),
                    config.fps
                );
                config.fps as f64
            }
        };
        let fd = device.handle().fd();
        apply_controls(fd, path, config)?;
        let mut stream = Stream {
            _device: device,
            fd,
            buffers: Vec::new(),
            stride,
            unqueued: Vec::new(),
            first_frame_pending: true,
            last_buffer_at: Instant::now(),
            fps,
        };
        stream
            .start(config.buffers)
            .map_err(|e| anyhow::anyhow!("{}: cannot start streaming: {e}", path.display()))?;
        Ok(stream)
    }

    fn ioctl<T>(&self, request: v4l::v4l2::vidioc::_IOC_TYPE, arg: &mut T) -> io::Result<()> {
        // SAFETY: every call passes the struct type its request is defined for.
        unsafe { v4l::v4l2::ioctl(self.fd, request, arg as *mut T as *mut c_void) }
    }

    /// REQBUFS, QUERYBUF + mmap per buffer, QBUF all, STREAMON.
    fn start(&mut self, count: u32) -> io::Result<()> {
        use v4l::v4l2::vidioc::*;
        // SAFETY: plain data.
        let mut req: v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.count = count;
        req.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = v4l2_memory_V4L2_MEMORY_MMAP;
        self.ioctl(VIDIOC_REQBUFS, &mut req)?;
        if req.count < 2 {
            return Err(io::Error::other(format!(
                "the driver gave {} buffers, at least 2 are needed",
                req.count
            )));
        }
        for index in 0..req.count {
            let mut buf = buffer_desc(index);
            self.ioctl(VIDIOC_QUERYBUF, &mut buf)?;
            // SAFETY: maps the buffer the driver just described; unmapped in Drop.
            let ptr = unsafe {
                v4l::v4l2::mmap(
                    std::ptr::null_mut(),
                    buf.length as usize,
                    libc::PROT_READ | libc::PROT_WRITE,
                    libc::MAP_SHARED,
                    self.fd,
                    buf.m.offset as libc::off_t,
                )
            }?;
            self.buffers.push(Mapped {
                ptr: ptr as *mut u8,
                len: buf.length as usize,
            });
        }
        for index in 0..req.count {
            self.ioctl(VIDIOC_QBUF, &mut buffer_desc(index))?;
        }
        let mut kind = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE as i32;
        self.ioctl(VIDIOC_STREAMON, &mut kind)
    }

    /// Waits for a filled buffer; `Ok(false)` on timeout, `Err` when the device failed
    /// (unplugged: POLLERR/POLLHUP, or a fatal streaming error).
    fn wait(&self, timeout_ms: u64) -> io::Result<bool> {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd.
        let n = unsafe { libc::poll(&mut pfd, 1, timeout_ms as i32) };
        if n < 0 {
            let e = io::Error::last_os_error();
            return if e.kind() == io::ErrorKind::Interrupted {
                Ok(false)
            } else {
                Err(e)
            };
        }
        if n == 0 {
            return Ok(false);
        }
        if pfd.revents & libc::POLLIN == 0
            && pfd.revents & (libc::POLLERR | libc::POLLHUP | libc::POLLNVAL) != 0
        {
            return Err(io::Error::other(format!(
                "the device reports an error (poll revents {:#x})",
                pfd.revents
            )));
        }
        Ok(true)
    }

    /// One filled buffer, or `None` when the driver has no more.
    fn dequeue(&mut self) -> io::Result<Option<v4l2_buffer>> {
        let mut buf = buffer_desc(0);
        match self.ioctl(v4l::v4l2::vidioc::VIDIOC_DQBUF, &mut buf) {
            Ok(()) => Ok(Some(buf)),
            Err(e) if e.raw_os_error() == Some(libc::EAGAIN) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Gives a buffer back to the driver. If that fails the frame it held counts as bad and
    /// the buffer is held and queued again on the next poll, so a transient QBUF error costs
    /// one frame, not one buffer for good.
    fn queue(&mut self, seq: u64, index: u32, bad: &mut Vec<(u64, String)>) {
        if let Err(e) = self.ioctl(v4l::v4l2::vidioc::VIDIOC_QBUF, &mut buffer_desc(index)) {
            bad.push((
                seq,
                format!("VIDIOC_QBUF of its buffer {index} failed: {e}"),
            ));
            self.unqueued.push((seq, index));
        }
    }

    /// Queues the buffers a failed QBUF left with us; the frames they held are counted already.
    fn requeue_held(&mut self) {
        for (seq, index) in std::mem::take(&mut self.unqueued) {
            if self
                .ioctl(v4l::v4l2::vidioc::VIDIOC_QBUF, &mut buffer_desc(index))
                .is_err()
            {
                self.unqueued.push((seq, index));
            }
        }
    }

    /// Why the dequeued buffer cannot be used, if it cannot.
    fn check(
        &mut self,
        buf: &v4l2_buffer,
        format: PixelFormat,
        width: u32,
        height: u32,
    ) -> Result<(), String> {
        if std::mem::take(&mut self.first_frame_pending) {
            return Err("first frame after stream-on".into());
        }
        if buf.flags & V4L2_BUF_FLAG_ERROR != 0 {
            return Err("the driver flagged the buffer as erroneous".into());
        }
        let Some(mapped) = self.buffers.get(buf.index as usize) else {
            return Err(format!("the driver returned unknown buffer {}", buf.index));
        };
        let used = buf.bytesused as usize;
        if used == 0 || used > mapped.len {
            return Err(format!("bytesused {used} with a buffer of {}", mapped.len));
        }
        // SAFETY: the driver filled `used` bytes of this mapping and we own the buffer until QBUF.
        let bytes = unsafe { std::slice::from_raw_parts(mapped.ptr, used) };
        match format.frame_len(width, height) {
            Some(tight) => {
                let row = tight / height as usize;
                let needed = self.stride * (height as usize - 1) + row;
                if used < needed {
                    return Err(format!(
                        "{format} frame of {width}x{height} needs {needed} bytes, got {used}"
                    ));
                }
                Ok(())
            }
            None => crate::frame::validate(format, width, height, bytes).map_err(|e| e.to_string()),
        }
    }

    /// The frame's bytes: `bytesused` for MJPEG, the rows without stride padding otherwise.
    fn copy_out(&self, buf: &v4l2_buffer, format: PixelFormat, width: u32, height: u32) -> Vec<u8> {
        let mapped = &self.buffers[buf.index as usize];
        // SAFETY: checked by `check`: bytesused fits the mapping and covers the frame.
        let bytes = unsafe { std::slice::from_raw_parts(mapped.ptr, buf.bytesused as usize) };
        match format.frame_len(width, height) {
            None => bytes.to_vec(),
            Some(tight) => {
                let row = tight / height as usize;
                if self.stride == row {
                    bytes[..tight].to_vec()
                } else {
                    let mut out = Vec::with_capacity(tight);
                    for r in 0..height as usize {
                        out.extend_from_slice(&bytes[r * self.stride..r * self.stride + row]);
                    }
                    out
                }
            }
        }
    }
}

impl Drop for Stream {
    /// STREAMOFF, unmap, free the buffers; a vanished device fails these, which is fine: the
    /// kernel frees everything when the fd closes.
    fn drop(&mut self) {
        let mut kind = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE as i32;
        let _ = self.ioctl(v4l::v4l2::vidioc::VIDIOC_STREAMOFF, &mut kind);
        for m in self.buffers.drain(..) {
            // SAFETY: unmaps a mapping made in `start`, exactly once.
            unsafe { libc::munmap(m.ptr as *mut c_void, m.len) };
        }
        // SAFETY: plain data.
        let mut req: v4l2_requestbuffers = unsafe { std::mem::zeroed() };
        req.type_ = v4l2_buf_type_V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = v4l2_memory_V4L2_MEMORY_MMAP;
        let _ = self.ioctl(v4l::v4l2::vidioc::VIDIOC_REQBUFS, &mut req);
    }
}

#[cfg(test)]
mod tests {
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
