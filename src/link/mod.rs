//! The serial link to the cutting controller: the `[serial]` config section, port handling
//! (exclusive open, re-open with back-off) and reliable, bandwidth-bounded delivery of results
//! over the protocol of [`crate::link::protocol`] (`docs/protocol.md`).
//!
//! # API for the pipeline
//!
//! ```no_run
//! # use honeycombd::{link::{SerialConfig, SerialSink}, calib::{CalibrationConfig, Mapping, SharedMapping}};
//! # use honeycombd::{recipe::detection::Detection, link::protocol::CameraState};
//! let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
//! let sink = SerialSink::start(&SerialConfig::default(), &mapping)?;
//! // For every result, from any thread; never blocks: the newest result supersedes an unsent one.
//! sink.offer(17, 1_000_000, &Detection::default());
//! // Now and then, for the STATUS heartbeat.
//! sink.update_status(30.0, 29.5, 3, CameraState::Streaming);
//! println!("{:?}", sink.stats());
//! // Waits a bounded time for the last result's ACK, then stops the link thread.
//! let final_stats = sink.shutdown();
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! For the demo and the tests: [`pty_pair`] makes a kernel pseudo-terminal pair and
//! [`sim::run_controller`] is the reference controller, runnable on a thread with a callback
//! per complete result.
//!
//! One thread owns the port. It holds at most one result in flight and one waiting (the
//! newest offered), so memory stays bounded however slow or silent the controller is.

pub mod protocol;
pub mod sim;

use crate::calib::SharedMapping;
use crate::link::protocol::{
    CameraState, Decoder, Encoder, Message, Mode, NodesChunk, Status, WireNode,
};
use crate::recipe::detection::Detection;
use crate::validate::{check_range, Invalid};
use serde::{Deserialize, Serialize};
use std::io;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Parity bit setting of the port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Parity {
    None,
    Even,
    Odd,
}

/// Flow control of the port.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FlowControl {
    None,
    /// XON/XOFF. COBS frames contain 0x11 and 0x13, so this only works with a line that
    /// escapes them itself; prefer `hardware`.
    Software,
    /// RTS/CTS.
    Hardware,
}

/// The `[serial]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialConfig {
    /// Serial device of the controller; empty means no serial link.
    pub port: String,
    pub baud: u32,
    pub parity: Parity,
    /// 1 or 2.
    pub stop_bits: u8,
    pub flow_control: FlowControl,
    /// Time to wait for an ACK after a frame has left the port.
    pub ack_timeout_ms: u64,
    /// Resends of one frame before the result is given up.
    pub retries: u32,
    /// Most results per second sent in streaming mode; 0 = as fast as the line allows.
    pub max_rate_hz: f64,
    /// Mode at start; the controller may change it with MODE.
    pub mode: Mode,
    /// Milliseconds between STATUS heartbeats; 0 = none.
    pub status_interval_ms: u64,
    /// First delay before re-opening a vanished port; doubled per failure up to the maximum.
    pub reopen_min_ms: u64,
    pub reopen_max_ms: u64,
}

impl Default for SerialConfig {
    fn default() -> Self {
        SerialConfig {
            port: String::new(),
            baud: 115_200,
            parity: Parity::None,
            stop_bits: 1,
            flow_control: FlowControl::None,
            ack_timeout_ms: 200,
            retries: 5,
            max_rate_hz: 10.0,
            mode: Mode::Streaming,
            status_interval_ms: 1000,
            reopen_min_ms: 250,
            reopen_max_ms: 5000,
        }
    }
}

impl SerialConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("baud", self.baud, 50, 12_000_000)?;
        check_range("stop_bits", self.stop_bits, 1, 2)?;
        check_range("ack_timeout_ms", self.ack_timeout_ms, 1, 60_000)?;
        check_range("retries", self.retries, 0, 100)?;
        check_range("max_rate_hz", self.max_rate_hz, 0.0, 1000.0)?;
        check_range("status_interval_ms", self.status_interval_ms, 0, 3_600_000)?;
        check_range("reopen_min_ms", self.reopen_min_ms, 1, 600_000)?;
        check_range(
            "reopen_max_ms",
            self.reopen_max_ms,
            self.reopen_min_ms,
            600_000,
        )?;
        if self.port.contains('\0') {
            return Err(Invalid::new("port", "contains a NUL byte"));
        }
        Ok(())
    }

    /// Whether a serial link is configured at all.
    pub fn enabled(&self) -> bool {
        !self.port.is_empty()
    }

    /// Time one byte takes on the line: start bit, 8 data bits, parity, stop bits.
    fn byte_time(&self) -> Duration {
        let bits = 1 + 8 + u32::from(self.parity != Parity::None) + u32::from(self.stop_bits);
        Duration::from_secs_f64(bits as f64 / self.baud as f64)
    }

    /// Opens the port exclusively with the configured line settings.
    pub fn open(&self) -> serialport::Result<Box<dyn serialport::SerialPort>> {
        serialport::new(&self.port, self.baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(match self.parity {
                Parity::None => serialport::Parity::None,
                Parity::Even => serialport::Parity::Even,
                Parity::Odd => serialport::Parity::Odd,
            })
            .stop_bits(if self.stop_bits == 2 {
                serialport::StopBits::Two
            } else {
                serialport::StopBits::One
            })
            .flow_control(match self.flow_control {
                FlowControl::None => serialport::FlowControl::None,
                FlowControl::Software => serialport::FlowControl::Software,
                FlowControl::Hardware => serialport::FlowControl::Hardware,
            })
            .timeout(POLL)
            .exclusive(true)
            .open()
    }
}

/// How long the link thread waits for bytes before looking at its other duties; bounds the
/// latency from `offer` to the first byte on the line.
const POLL: Duration = Duration::from_millis(5);

/// Where the link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkState {
    /// The port is not open (not yet, or it vanished and is being re-opened).
    Closed,
    /// The port is open and the controller answers.
    Connected,
    /// The port is open but the controller did not acknowledge the last result.
    Unresponsive,
}

/// Counters of the link since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Results given to `offer`.
    pub offered: u64,
    /// Results whose first chunk went out.
    pub sent: u64,
    /// Results of which every chunk was acknowledged.
    pub acked: u64,
    /// Frames sent again (timeout or NAK).
    pub retransmits: u64,
    /// NAKs received.
    pub naks: u64,
    /// Results replaced by a newer one before they were sent.
    pub superseded: u64,
    /// Results given up after `retries` resends of a chunk, or cut off by a vanished port.
    pub failed: u64,
    /// Times the port was opened again after it vanished.
    pub reconnects: u64,
    /// Damaged frames received from the controller.
    pub rx_errors: u64,
    pub state: LinkState,
    pub mode: Mode,
}

/// The result of one frame, ready for the wire.
#[derive(Debug)]
struct Outgoing {
    frame: u64,
    timestamp_us: u64,
    nodes: Vec<WireNode>,
}

#[derive(Debug, Clone, Copy)]
struct StatusInput {
    fps_in: f64,
    fps_out: f64,
    drops: u64,
    camera: CameraState,
}

#[derive(Debug)]
struct Inbox {
    /// The newest offered result not yet started; at most one, so memory is bounded.
    waiting: Option<Arc<Outgoing>>,
    /// The newest offered result, kept to send again after a reconnect or on REQUEST.
    latest: Option<Arc<Outgoing>>,
    status: StatusInput,
    error: Option<(u16, String)>,
    shutdown: bool,
    stats: LinkStats,
}

struct Shared {
    inbox: Mutex<Inbox>,
    /// Wakes the link thread from its re-open back-off on shutdown.
    wake: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inbox> {
        // A panic in the link thread must not take the pipeline down with a poisoned lock.
        self.inbox.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The serial sink: converts results to table coordinates and delivers them to the controller
/// from its own thread. See the module documentation.
pub struct SerialSink {
    shared: Arc<Shared>,
    mapping: SharedMapping,
    thread: Option<JoinHandle<()>>,
}

impl SerialSink {
    /// Starts the link thread, which opens `config.port` (re-opening it with back-off for as
    /// long as it is missing). Fails only on an invalid config or an empty port path; a port
    /// that cannot be opened yet is not an error, the link keeps trying.
    /// Node pixels become millimetres through `mapping`, at the block height it holds when
    /// each result is offered.
    pub fn start(config: &SerialConfig, mapping: &SharedMapping) -> anyhow::Result<Self> {
        config
            .validate()
            .map_err(|i| crate::input_error(format!("key `serial.{}`: {}", i.key, i.reason)))?;
        if !config.enabled() {
            return Err(crate::input_error(
                "key `serial.port`: empty, there is no serial link to start",
            ));
        }
        let shared = Arc::new(Shared {
            inbox: Mutex::new(Inbox {
                waiting: None,
                latest: None,
                status: StatusInput {
                    fps_in: 0.0,
                    fps_out: 0.0,
                    drops: 0,
                    camera: CameraState::Unknown,
                },
                error: None,
                shutdown: false,
                stats: LinkStats {
                    offered: 0,
                    sent: 0,
                    acked: 0,
                    retransmits: 0,
                    naks: 0,
                    superseded: 0,
                    failed: 0,
                    reconnects: 0,
                    rx_errors: 0,
                    state: LinkState::Closed,
                    mode: config.mode,
                },
            }),
            wake: Condvar::new(),
        });
        let thread = {
            let shared = Arc::clone(&shared);
            let config = config.clone();
            std::thread::Builder::new()
                .name("serial-link".into())
                .spawn(move || Link::new(config, shared).run())?
        };
        Ok(SerialSink {
            shared,
            mapping: mapping.clone(),
            thread: Some(thread),
        })
    }

    /// Hands over the result of camera frame `frame_seq`, captured at `timestamp_us`. Returns
    /// at once: node positions are converted to table millimetres here, and the result replaces
    /// any older one still waiting (counted as superseded).
    pub fn offer(&self, frame_seq: u64, timestamp_us: u64, detection: &Detection) {
        let mapping = self.mapping.current();
        // A validated mapping maps every pixel of its image (Mapping::new checks the border),
        // so no node is dropped here in practice.
        let nodes = detection
            .nodes
            .iter()
            .filter_map(|n| {
                let (x, y) = mapping.to_mm(n.x, n.y)?;
                Some(WireNode::from_mm(n.id, x, y, n.degree))
            })
            .collect();
        let result = Arc::new(Outgoing {
            frame: frame_seq,
            timestamp_us,
            nodes,
        });
        let mut inbox = self.shared.lock();
        inbox.stats.offered += 1;
        if inbox.waiting.replace(Arc::clone(&result)).is_some() {
            inbox.stats.superseded += 1;
        }
        inbox.latest = Some(result);
    }

    /// Sets the figures of the next STATUS heartbeat.
    pub fn update_status(&self, fps_in: f64, fps_out: f64, drops: u64, camera: CameraState) {
        self.shared.lock().status = StatusInput {
            fps_in,
            fps_out,
            drops,
            camera,
        };
    }

    /// Sends an ERROR message (reliably) to the controller; a newer error replaces an unsent one.
    pub fn report_error(&self, code: u16, text: &str) {
        self.shared.lock().error = Some((code, text.to_string()));
    }

    pub fn stats(&self) -> LinkStats {
        self.shared.lock().stats
    }

    /// Stops the link. While the port is open it first waits, at most `retries + 1` ACK
    /// timeouts plus the line time of the result, for the result in flight and (in streaming
    /// mode) the waiting one to be acknowledged.
    pub fn shutdown(mut self) -> LinkStats {
        self.stop();
        self.stats()
    }

    fn stop(&mut self) {
        self.shared.lock().shutdown = true;
        self.shared.wake.notify_all();
        if let Some(thread) = self.thread.take() {
            if thread.join().is_err() {
                log::error!("serial link thread panicked");
            }
        }
    }
}

impl Drop for SerialSink {
    fn drop(&mut self) {
        self.stop();
    }
}

/// What the outstanding reliable frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reliable {
    Hello,
    Error,
    /// Chunk `index` of the current result.
    Chunk(usize),
}

#[derive(Debug)]
struct Outstanding {
    what: Reliable,
    seq: u16,
    wire: Vec<u8>,
    deadline: Instant,
    resends: u32,
}

/// The result being sent, chunk by chunk.
#[derive(Debug)]
struct Current {
    result: Arc<Outgoing>,
    chunks: Vec<NodesChunk>,
    next: usize,
}

/// The link thread's state.
struct Link {
    config: SerialConfig,
    shared: Arc<Shared>,
    encoder: Encoder,
    decoder: Decoder,
    wire: Vec<u8>,
    next_seq: u16,
    mode: Mode,
    hello_due: bool,
    outstanding: Option<Outstanding>,
    current: Option<Current>,
    /// Whether the newest result has been acknowledged whole; if not, it is sent again when
    /// the controller shows life or the port is re-opened.
    latest_delivered: bool,
    requested: bool,
    last_result_start: Option<Instant>,
    next_status: Instant,
    /// A write was cut off mid-frame: start the next one with a delimiter.
    torn: bool,
}

impl Link {
    fn new(config: SerialConfig, shared: Arc<Shared>) -> Link {
        let mode = config.mode;
        Link {
            config,
            shared,
            encoder: Encoder::new(),
            decoder: Decoder::new(),
            wire: Vec::with_capacity(protocol::MAX_WIRE_FRAME + 1),
            next_seq: 0,
            mode,
            hello_due: true,
            outstanding: None,
            current: None,
            latest_delivered: true,
            requested: false,
            last_result_start: None,
            next_status: Instant::now(),
            torn: false,
        }
    }

    fn run(mut self) {
        let mut backoff = Duration::from_millis(self.config.reopen_min_ms);
        let mut opened_before = false;
        let mut logged_failure = false;
        loop {
            // Shutdown is looked at only after an open attempt, so a result offered just
            // before shutdown still gets its chance to be delivered.
            let mut port = match self.config.open() {
                Ok(port) => port,
                Err(e) => {
                    if !logged_failure {
                        log::warn!("serial port {}: {e}; retrying", self.config.port);
                        logged_failure = true;
                    }
                    let inbox = self.shared.lock();
                    if inbox.shutdown {
                        break;
                    }
                    drop(self.shared.wake.wait_timeout(inbox, backoff));
                    backoff = (backoff * 2).min(Duration::from_millis(self.config.reopen_max_ms));
                    continue;
                }
            };
            log::info!("serial port {} open", self.config.port);
            logged_failure = false;
            backoff = Duration::from_millis(self.config.reopen_min_ms);
            {
                let mut inbox = self.shared.lock();
                if opened_before {
                    inbox.stats.reconnects += 1;
                }
                inbox.stats.state = LinkState::Connected;
            }
            opened_before = true;
            self.start_session();
            let end = self.serve(port.as_mut());
            self.end_session();
            match end {
                Ok(()) => break,
                Err(e) => log::warn!("serial port {}: {e}; re-opening", self.config.port),
            }
        }
        self.shared.lock().stats.state = LinkState::Closed;
    }

    fn start_session(&mut self) {
        self.hello_due = true;
        self.torn = true;
        self.decoder = Decoder::new();
        self.next_status = Instant::now();
        // A controller that restarted with the adapter lost what it had: send the newest
        // result again even if it was acknowledged before.
        let mut inbox = self.shared.lock();
        if inbox.waiting.is_none() && self.current.is_none() {
            inbox.waiting = inbox.latest.clone();
        }
    }

    fn end_session(&mut self) {
        self.outstanding = None;
        let mut inbox = self.shared.lock();
        inbox.stats.state = LinkState::Closed;
        // A result cut off by the port vanishing starts again from its first chunk after the
        // re-open, unless a newer one is already waiting.
        if let Some(cur) = self.current.take() {
            if inbox.waiting.is_none() {
                inbox.waiting = Some(cur.result);
            } else {
                inbox.stats.failed += 1;
            }
        }
    }

    /// Runs the protocol on an open port until shutdown (Ok) or a port error (Err).
    fn serve(&mut self, port: &mut dyn serialport::SerialPort) -> io::Result<()> {
        let mut buf = [0u8; 512];
        let mut flush_deadline: Option<Instant> = None;
        loop {
            match port.read(&mut buf) {
                Ok(0) => return Err(io::Error::new(io::ErrorKind::BrokenPipe, "end of file")),
                Ok(n) => {
                    for &byte in &buf[..n] {
                        if let Some(frame) = self.decoder.push(byte) {
                            self.receive(port, frame)?;
                        }
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::TimedOut => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
            let now = Instant::now();
            let shutdown = self.shared.lock().shutdown;
            if shutdown {
                let deadline = *flush_deadline.get_or_insert_with(|| now + self.flush_budget());
                if self.idle_for_shutdown() || now >= deadline {
                    self.log_unflushed();
                    return Ok(());
                }
            }
            self.check_timeout(port, now)?;
            if self.outstanding.is_none() {
                self.send_next(port, now, shutdown)?;
            }
            if self.config.status_interval_ms > 0 && now >= self.next_status {
                self.send_status(port)?;
                self.next_status = now + Duration::from_millis(self.config.status_interval_ms);
            }
        }
    }

    /// How long shutdown waits for the last results to be acknowledged.
    fn flush_budget(&self) -> Duration {
        let inbox = self.shared.lock();
        let nodes = inbox.waiting.as_ref().map_or(0, |r| r.nodes.len())
            + self.current.as_ref().map_or(0, |c| c.result.nodes.len());
        let line =
            self.config.byte_time() * (nodes as u32 * 14 + 2 * protocol::MAX_WIRE_FRAME as u32);
        Duration::from_millis(self.config.ack_timeout_ms) * (self.config.retries + 1) + line
    }

    fn idle_for_shutdown(&self) -> bool {
        let waiting = self.mode == Mode::Streaming && self.shared.lock().waiting.is_some();
        self.outstanding.is_none() && self.current.is_none() && !waiting
    }

    fn log_unflushed(&self) {
        let inbox = self.shared.lock();
        if let Some(cur) = &self.current {
            log::warn!(
                "serial link stopped before frame {} was acknowledged",
                cur.result.frame
            );
        } else if let (Mode::Streaming, Some(w)) = (self.mode, &inbox.waiting) {
            log::warn!("serial link stopped before frame {} was sent", w.frame);
        }
    }

    fn receive(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        frame: Result<protocol::Frame, protocol::DecodeError>,
    ) -> io::Result<()> {
        let frame = match frame {
            Ok(f) => f,
            Err(e) if e.is_unknown_type() => return Ok(()),
            Err(e) => {
                log::debug!("damaged frame from controller: {e}");
                self.shared.lock().stats.rx_errors += 1;
                return Ok(());
            }
        };
        self.heard_from_controller();
        if frame.message.needs_ack() {
            self.send_unreliable(port, &Message::Ack { seq: frame.seq })?;
        }
        match frame.message {
            Message::Ack { seq } => self.acked(seq),
            Message::Nak { .. } => {
                self.shared.lock().stats.naks += 1;
                if let Some(out) = &mut self.outstanding {
                    // Resend now rather than at the timeout: the line is known to be noisy,
                    // not the controller slow.
                    out.deadline = Instant::now();
                }
            }
            Message::Request => {
                self.requested = true;
                let mut inbox = self.shared.lock();
                if inbox.waiting.is_none() && self.current.is_none() {
                    inbox.waiting = inbox.latest.clone();
                }
            }
            Message::Mode(mode) => {
                self.mode = mode;
                self.requested = false;
                self.shared.lock().stats.mode = mode;
                self.send_status(port)?;
            }
            Message::Ping { token } => self.send_unreliable(port, &Message::Pong { token })?,
            // Daemon → controller messages are not expected here; a looped-back line shows
            // up as these and must not confuse the link.
            Message::Hello { .. }
            | Message::Nodes(_)
            | Message::Status(_)
            | Message::Error { .. }
            | Message::Pong { .. } => {}
        }
        Ok(())
    }

    fn heard_from_controller(&mut self) {
        let mut inbox = self.shared.lock();
        if inbox.stats.state == LinkState::Unresponsive {
            inbox.stats.state = LinkState::Connected;
            if !self.latest_delivered && inbox.waiting.is_none() && self.current.is_none() {
                inbox.waiting = inbox.latest.clone();
            }
        }
    }

    fn acked(&mut self, seq: u16) {
        let Some(out) = &self.outstanding else { return };
        if out.seq != seq {
            return;
        }
        let what = out.what;
        self.outstanding = None;
        let mut inbox = self.shared.lock();
        inbox.stats.state = LinkState::Connected;
        match what {
            Reliable::Hello => self.hello_due = false,
            Reliable::Error => {}
            Reliable::Chunk(index) => {
                let cur = self.current.as_mut().expect("a chunk is in flight");
                cur.next = index + 1;
                if cur.next == cur.chunks.len() {
                    inbox.stats.acked += 1;
                    let done = self.current.take().expect("checked");
                    self.latest_delivered = inbox
                        .latest
                        .as_ref()
                        .is_some_and(|l| Arc::ptr_eq(l, &done.result));
                }
            }
        }
    }

    fn check_timeout(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        now: Instant,
    ) -> io::Result<()> {
        let Some(out) = &mut self.outstanding else {
            return Ok(());
        };
        if now < out.deadline {
            return Ok(());
        }
        if out.resends >= self.config.retries {
            let what = out.what;
            self.outstanding = None;
            let mut inbox = self.shared.lock();
            inbox.stats.state = LinkState::Unresponsive;
            match what {
                Reliable::Chunk(_) => {
                    let cur = self.current.take().expect("a chunk is in flight");
                    inbox.stats.failed += 1;
                    log::warn!(
                        "controller did not acknowledge frame {} after {} resends",
                        cur.result.frame,
                        self.config.retries
                    );
                }
                // The controller will be greeted again when it shows life; results need not
                // wait for that.
                Reliable::Hello => self.hello_due = false,
                Reliable::Error => {}
            }
            return Ok(());
        }
        out.resends += 1;
        let wire = std::mem::take(&mut out.wire);
        self.shared.lock().stats.retransmits += 1;
        let complete = self.write_frame(port, &wire)?;
        let deadline = Instant::now() + self.ack_wait(wire.len(), complete);
        let out = self.outstanding.as_mut().expect("checked");
        out.deadline = deadline;
        out.wire = wire;
        Ok(())
    }

    fn ack_wait(&self, bytes: usize, written: bool) -> Duration {
        let ack = Duration::from_millis(self.config.ack_timeout_ms);
        // A frame the port did not take at once (flow control, full buffer) still has its
        // whole line time ahead of it.
        let line = self.config.byte_time() * (bytes as u32 + 16);
        if written {
            ack + line
        } else {
            ack
        }
    }

    fn send_next(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        now: Instant,
        shutdown: bool,
    ) -> io::Result<()> {
        if self.hello_due {
            let hello = Message::Hello {
                protocol: protocol::VERSION,
                unit_um: protocol::UNIT_UM,
                daemon_version: env!("CARGO_PKG_VERSION").to_string(),
            };
            return self.send_reliable(port, Reliable::Hello, &hello);
        }
        let error = self.shared.lock().error.take();
        if let Some((code, text)) = error {
            return self.send_reliable(port, Reliable::Error, &Message::Error { code, text });
        }
        if self.current.is_none() {
            let allowed = match self.mode {
                Mode::OnRequest => self.requested,
                Mode::Streaming => {
                    shutdown
                        || self.config.max_rate_hz == 0.0
                        || self.last_result_start.is_none_or(|t| {
                            now.duration_since(t)
                                >= Duration::from_secs_f64(1.0 / self.config.max_rate_hz)
                        })
                }
            };
            if !allowed {
                return Ok(());
            }
            let Some(result) = self.shared.lock().waiting.take() else {
                return Ok(());
            };
            self.requested = false;
            self.last_result_start = Some(now);
            self.shared.lock().stats.sent += 1;
            self.latest_delivered = false;
            let chunks = protocol::split_result(result.frame, result.timestamp_us, &result.nodes);
            self.current = Some(Current {
                result,
                chunks,
                next: 0,
            });
        }
        let cur = self.current.as_ref().expect("set above");
        let index = cur.next;
        let msg = Message::Nodes(cur.chunks[index].clone());
        self.send_reliable(port, Reliable::Chunk(index), &msg)
    }

    fn send_reliable(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        what: Reliable,
        msg: &Message,
    ) -> io::Result<()> {
        let seq = self.take_seq();
        let mut wire = Vec::with_capacity(protocol::MAX_WIRE_FRAME + 1);
        if self.encoder.encode(seq, msg, &mut wire).is_err() {
            // split_result never makes an oversized chunk; refuse rather than send garbage.
            log::error!("internal: message does not fit a frame: {msg}");
            return Ok(());
        }
        let complete = self.write_frame(port, &wire)?;
        self.outstanding = Some(Outstanding {
            what,
            seq,
            deadline: Instant::now() + self.ack_wait(wire.len(), complete),
            wire,
            resends: 0,
        });
        Ok(())
    }

    fn send_unreliable(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        msg: &Message,
    ) -> io::Result<()> {
        // Every daemon frame takes a number, so a controller counting them sees no gaps.
        let seq = self.take_seq();
        let mut wire = std::mem::take(&mut self.wire);
        wire.clear();
        let encoded = self.encoder.encode(seq, msg, &mut wire);
        let result = match encoded {
            Ok(()) => self.write_frame(port, &wire).map(|_| ()),
            Err(_) => Ok(()),
        };
        self.wire = wire;
        result
    }

    fn send_status(&mut self, port: &mut dyn serialport::SerialPort) -> io::Result<()> {
        let status = {
            let inbox = self.shared.lock();
            let centi = |fps: f64| (fps.max(0.0) * 100.0).round().min(u32::MAX as f64) as u32;
            Status {
                fps_in_centi: centi(inbox.status.fps_in),
                fps_out_centi: centi(inbox.status.fps_out),
                drops: inbox.status.drops as u32,
                superseded: inbox.stats.superseded as u32,
                camera: inbox.status.camera,
                mode: self.mode,
            }
        };
        self.send_unreliable(port, &Message::Status(status))
    }

    fn take_seq(&mut self) -> u16 {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        seq
    }

    /// Writes one frame, giving up after one ACK timeout when the port does not take it (a
    /// controller not reading, flow control holding us off). Returns whether it went out whole;
    /// a torn frame is followed by a delimiter so the receiver drops the half.
    fn write_frame(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        wire: &[u8],
    ) -> io::Result<bool> {
        let deadline = Instant::now() + Duration::from_millis(self.config.ack_timeout_ms);
        if self.torn {
            if !write_until(port, &[0], deadline)? {
                return Ok(false);
            }
            self.torn = false;
        }
        let complete = write_until(port, wire, deadline)?;
        self.torn = !complete;
        Ok(complete)
    }
}

/// Writes `bytes` until all are written (true) or `deadline` passes (false).
fn write_until(
    port: &mut dyn serialport::SerialPort,
    mut bytes: &[u8],
    deadline: Instant,
) -> io::Result<bool> {
    while !bytes.is_empty() {
        match port.write(bytes) {
            Ok(0) => {
                return Err(io::Error::new(
                    io::ErrorKind::WriteZero,
                    "port took no bytes",
                ))
            }
            Ok(n) => bytes = &bytes[n..],
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                        | io::ErrorKind::WouldBlock
                ) =>
            {
                if Instant::now() >= deadline {
                    return Ok(false);
                }
            }
            Err(e) => return Err(e),
        }
    }
    Ok(true)
}

/// A kernel pseudo-terminal pair standing in for a serial cable: the daemon opens `path`
/// like any serial device, the controller side talks through `controller`.
pub struct PtyPair {
    /// The master side, for the controller (simulator).
    pub controller: serialport::TTYPort,
    /// The slave device path (`/dev/pts/N`), for `[serial] port`.
    pub path: PathBuf,
    /// Keeps the slave open so that the master does not see a hang-up while the daemon
    /// closes and re-opens the port. Drop the whole pair to make the device vanish.
    pub hold: serialport::TTYPort,
}

/// Opens a new pseudo-terminal pair (`posix_openpt` through `serialport::TTYPort::pair`).
pub fn pty_pair() -> anyhow::Result<PtyPair> {
    let (mut controller, hold) = serialport::TTYPort::pair()
        .map_err(|e| anyhow::anyhow!("cannot create a pseudo-terminal pair: {e}"))?;
    let path = serialport::SerialPort::name(&hold)
        .map(PathBuf::from)
        .ok_or_else(|| anyhow::anyhow!("pseudo-terminal has no device name"))?;
    serialport::SerialPort::set_timeout(&mut controller, POLL)?;
    Ok(PtyPair {
        controller,
        path,
        hold,
    })
}

/// Opens a port given on the command line (`controller-sim`, `listen`) with default line
/// settings except the baud rate; errors name the path.
pub fn open_tool_port(path: &Path, baud: u32) -> anyhow::Result<Box<dyn serialport::SerialPort>> {
    let config = SerialConfig {
        port: path.to_string_lossy().into_owned(),
        baud,
        ..SerialConfig::default()
    };
    config.open().map_err(|e| {
        crate::input_error(format!("{}: cannot open serial port: {e}", path.display()))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_config_is_valid_and_disabled() {
        let c = SerialConfig::default();
        c.validate().unwrap();
        assert!(!c.enabled());
    }

    #[test]
    fn bad_values_name_their_key() {
        let c = SerialConfig {
            stop_bits: 3,
            ..SerialConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "stop_bits");
        let c = SerialConfig {
            reopen_min_ms: 100,
            reopen_max_ms: 10,
            ..SerialConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "reopen_max_ms");
        let c = SerialConfig {
            baud: 0,
            ..SerialConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "baud");
    }

    #[test]
    fn config_parses_from_toml() {
        let c: SerialConfig = toml::from_str(
            "port = \"/dev/ttyUSB0\"\nparity = \"even\"\nflow_control = \"hardware\"\nmode = \"on-request\"\n",
        )
        .unwrap();
        assert_eq!(c.parity, Parity::Even);
        assert_eq!(c.flow_control, FlowControl::Hardware);
        assert_eq!(c.mode, Mode::OnRequest);
    }

    #[test]
    fn byte_time_counts_start_parity_and_stop_bits() {
        let c = SerialConfig {
            baud: 12_000,
            parity: Parity::Even,
            stop_bits: 2,
            ..SerialConfig::default()
        };
        // 1 start + 8 data + 1 parity + 2 stop = 12 bits at 12000 bit/s.
        assert!(c.byte_time().abs_diff(Duration::from_millis(1)) < Duration::from_nanos(10));
    }
}
