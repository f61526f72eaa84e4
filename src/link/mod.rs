//! The serial link to the cutting controller: the `[serial]` config section, port handling
//! (exclusive open, re-open with back-off) and the delivery of the block map over protocol
//! version 2 ([`protocol`], [`mapwire`], `docs/protocol.md`): the whole map once, then every
//! published version as a change, in chunks that are resent alone and sized to the line.
//!
//! # API for the pipeline
//!
//! ```no_run
//! # use honeycombd::link::{SerialConfig, SerialSink, StatusInput};
//! # use honeycombd::map::{MapSnapshot, MapUpdate};
//! # use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
//! # use std::sync::Arc;
//! // The mapping the workers use: a HEIGHT from the controller changes its block height.
//! let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
//! let sink = SerialSink::start(&SerialConfig::default(), &mapping)?;
//! // For every published map version, from any thread; never blocks.
//! let update = MapUpdate { snapshot: Arc::new(MapSnapshot::default()), delta: None };
//! sink.offer_map(&update);
//! // Now and then, for the STATUS heartbeat.
//! sink.update_status(StatusInput::default());
//! // Waits a bounded time for the queued versions to be acknowledged, then stops.
//! let final_stats = sink.shutdown();
//! # Ok::<(), anyhow::Error>(())
//! ```
//!
//! For the demo and the tests: [`pty_pair`] makes a kernel pseudo-terminal pair,
//! [`sim::run_controller`] is the reference controller and [`line::Line`] a paced, noisy
//! cable between two pty pairs.
//!
//! One thread owns the port. It keeps the map version the controller is known to hold and a
//! bounded queue of newer versions; memory stays bounded however slow or silent the controller
//! is (beyond [`MAX_QUEUED`] versions the oldest are skipped: the controller later gets a
//! change across them).

pub mod line;
pub mod mapwire;
pub mod protocol;
pub mod sim;

use crate::backoff::Backoff;
use crate::calib::SharedMapping;
use crate::link::mapwire::{Transfer, WireMap};
use crate::link::protocol::{CameraState, Decoder, Encoder, Message, Mode, Status};
use crate::map::MapUpdate;
use crate::validate::{check_range, Invalid};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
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
    /// XON/XOFF: refused by [`SerialConfig::validate`]. The protocol is binary, its frames
    /// carry 0x11 and 0x13 as data, and the line would stop and start on them. Parsed only
    /// so that the refusal can say why.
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
    /// Least time to wait for an ACK beyond the line time of the frame and its ACK; the link
    /// waits longer when it measures that the controller answers more slowly.
    pub ack_timeout_ms: u64,
    /// Resends of one frame before the controller counts as unresponsive (the link keeps
    /// resending, once a second, until it answers).
    pub retries: u32,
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
            ack_timeout_ms: 100,
            retries: 5,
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
        check_range("status_interval_ms", self.status_interval_ms, 0, 3_600_000)?;
        check_range("reopen_min_ms", self.reopen_min_ms, 1, 600_000)?;
        check_range(
            "reopen_max_ms",
            self.reopen_max_ms,
            self.reopen_min_ms,
            600_000,
        )?;
        if self.flow_control == FlowControl::Software {
            return Err(Invalid::new(
                "flow_control",
                "\"software\" (XON/XOFF) cannot work: protocol frames carry the bytes 0x11 and 0x13 as data; use \"none\" or \"hardware\"",
            ));
        }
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
    pub fn byte_time(&self) -> Duration {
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
                FlowControl::Hardware => serialport::FlowControl::Hardware,
                FlowControl::None | FlowControl::Software => serialport::FlowControl::None,
            })
            .timeout(POLL)
            .exclusive(true)
            .open()
    }
}

/// How long the link thread waits for bytes before looking at its other duties; bounds the
/// latency from `offer_map` to the first byte on the line.
const POLL: Duration = Duration::from_millis(2);
/// Published versions kept for the controller beyond the one it holds.
pub const MAX_QUEUED: usize = 64;
/// Smallest and largest body bytes per MAP chunk; the size halves after a NAK or a timeout
/// and grows by [`CHUNK_STEP`] after each chunk acknowledged at the first try.
pub const MIN_CHUNK: usize = 32;
pub const CHUNK_STEP: usize = 48;
/// How often an unresponsive controller is tried again.
const PROBE: Duration = Duration::from_secs(1);
/// Interval of the line-fault summary in the log.
const FAULT_REPORT: Duration = Duration::from_secs(10);
/// ERROR messages kept while the controller does not take them.
const MAX_ERRORS: usize = 8;

/// Where the link is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LinkState {
    /// The port is not open (not yet, or it vanished and is being re-opened).
    Closed,
    /// The port is open and the controller answers.
    Connected,
    /// The port is open but the controller did not acknowledge a frame after `retries`
    /// resends.
    Unresponsive,
}

/// Counters of the link since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LinkStats {
    /// Map versions given to `offer_map`.
    pub published: u64,
    /// Versions the controller acknowledged whole, as a change or as the whole map.
    pub delivered: u64,
    /// Versions the controller never got on their own (a later one replaced them: after a
    /// REQUEST or a reconnect the newest is sent whole; beyond [`MAX_QUEUED`] waiting).
    pub skipped: u64,
    /// Of the delivered: sent as the whole map.
    pub whole_maps: u64,
    /// MAP frames sent, first tries and resends.
    pub chunks: u64,
    /// MAP, HELLO and ERROR frames sent again (timeout or NAK).
    pub retransmits: u64,
    /// NAKs received.
    pub naks: u64,
    /// ACKs that did not come in time.
    pub timeouts: u64,
    /// REQUESTs received (repeats not counted).
    pub requests: u64,
    /// Times the port was opened again after it vanished.
    pub reconnects: u64,
    /// Damaged frames received from the controller.
    pub rx_errors: u64,
    /// Body bytes per chunk now.
    pub chunk_size: usize,
    /// Wait for an ACK beyond the line time now, in ms.
    pub ack_wait_ms: u64,
    pub state: LinkState,
    pub mode: Mode,
}

/// The pipeline's figures for STATUS.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StatusInput {
    pub fps_in: f64,
    pub fps_out: f64,
    pub drops: u64,
    pub low_confidence: u64,
    pub camera: CameraState,
}

#[derive(Debug)]
struct Inbox {
    /// Published versions the link thread has not taken yet, oldest first.
    queue: VecDeque<Arc<WireMap>>,
    /// The newest published version, for a REQUEST or a reconnect.
    newest: Option<Arc<WireMap>>,
    status: StatusInput,
    /// ERROR messages not sent yet, oldest first, at most [`MAX_ERRORS`].
    errors: VecDeque<(u16, String)>,
    shutdown: bool,
    stats: LinkStats,
}

struct Shared {
    inbox: Mutex<Inbox>,
    /// Wakes the link thread from its re-open back-off on shutdown.
    wake: Condvar,
}

impl Inbox {
    fn push_error(&mut self, code: u16, text: String) {
        // A controller that does not read must not make errors pile up without end.
        if self.errors.len() >= MAX_ERRORS {
            self.errors.pop_front();
        }
        self.errors.push_back((code, text));
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Inbox> {
        // A panic in the link thread must not take the pipeline down with a poisoned lock.
        self.inbox.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The serial sink: delivers the block map to the controller from its own thread. See the
/// module documentation.
pub struct SerialSink {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl SerialSink {
    /// Starts the link thread, which opens `config.port` (re-opening it with back-off for as
    /// long as it is missing). Fails only on an invalid config or an empty port path; a port
    /// that cannot be opened yet is not an error, the link keeps trying. A HEIGHT from the
    /// controller sets the block height of `mapping` (shared with the workers), and STATUS
    /// reports the height it holds.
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
                queue: VecDeque::new(),
                newest: None,
                status: StatusInput::default(),
                errors: VecDeque::new(),
                shutdown: false,
                stats: LinkStats {
                    published: 0,
                    delivered: 0,
                    skipped: 0,
                    whole_maps: 0,
                    chunks: 0,
                    retransmits: 0,
                    naks: 0,
                    timeouts: 0,
                    requests: 0,
                    reconnects: 0,
                    rx_errors: 0,
                    chunk_size: protocol::MAX_CHUNK_DATA,
                    ack_wait_ms: config.ack_timeout_ms,
                    state: LinkState::Closed,
                    mode: config.mode,
                },
            }),
            wake: Condvar::new(),
        });
        let thread = {
            let shared = Arc::clone(&shared);
            let (config, mapping) = (config.clone(), mapping.clone());
            std::thread::Builder::new()
                .name("serial-link".into())
                .spawn(move || Link::new(config, shared, mapping).run())?
        };
        Ok(SerialSink {
            shared,
            thread: Some(thread),
        })
    }

    /// Hands over a newly published map version. Returns at once: the version is rounded to
    /// wire units here and queued for the link thread.
    pub fn offer_map(&self, update: &MapUpdate) {
        let map = Arc::new(WireMap::from_snapshot(&update.snapshot));
        let mut inbox = self.shared.lock();
        inbox.stats.published += 1;
        if inbox.queue.len() >= MAX_QUEUED {
            inbox.queue.pop_front();
            inbox.stats.skipped += 1;
        }
        inbox.queue.push_back(Arc::clone(&map));
        inbox.newest = Some(map);
    }

    /// Sets the figures of the next STATUS heartbeat.
    pub fn update_status(&self, status: StatusInput) {
        self.shared.lock().status = status;
    }

    /// Sends an ERROR message (reliably) to the controller.
    pub fn report_error(&self, code: u16, text: &str) {
        self.shared.lock().push_error(code, text.to_string());
    }

    pub fn stats(&self) -> LinkStats {
        self.shared.lock().stats
    }

    /// A read-only handle on the link's counters and state for other threads (the operator's
    /// view), valid for as long as the handle lives, also after the link has stopped.
    pub fn monitor(&self) -> LinkMonitor {
        LinkMonitor(Arc::clone(&self.shared))
    }

    /// Stops the link. While the port is open and the controller answers it first waits a
    /// bounded time for the queued versions to be acknowledged (in streaming mode).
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

/// See [`SerialSink::monitor`].
#[derive(Clone)]
pub struct LinkMonitor(Arc<Shared>);

impl LinkMonitor {
    pub fn stats(&self) -> LinkStats {
        self.0.lock().stats
    }
}

impl Drop for SerialSink {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The kinds of line fault, each logged on its first occurrence and then counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    Damaged,
    UnknownType,
    WrongDirection,
    Nak,
    Timeout,
    Unresponsive,
    Gap,
}

impl Fault {
    const ALL: [Fault; 7] = [
        Fault::Damaged,
        Fault::UnknownType,
        Fault::WrongDirection,
        Fault::Nak,
        Fault::Timeout,
        Fault::Unresponsive,
        Fault::Gap,
    ];

    fn name(self) -> &'static str {
        match self {
            Fault::Damaged => "damaged frames from the controller",
            Fault::UnknownType => "frames of unknown type",
            Fault::WrongDirection => "daemon messages received from the controller",
            Fault::Nak => "NAKs",
            Fault::Timeout => "ACK timeouts",
            Fault::Unresponsive => "times the controller stopped answering",
            Fault::Gap => "REQUESTs for the whole map",
        }
    }
}

/// Line faults for the log: the first of each kind with its details, then one line per
/// interval with the counts, never a line per fault (issue 12 B7).
#[derive(Debug)]
pub struct FaultLog {
    seen: [bool; 7],
    counts: [u64; 7],
    next_report: Instant,
}

impl FaultLog {
    pub fn new(now: Instant) -> FaultLog {
        FaultLog {
            seen: [false; 7],
            counts: [0; 7],
            next_report: now + FAULT_REPORT,
        }
    }

    /// Records a fault; returns the line to log when it is the first of its kind.
    pub fn record(&mut self, fault: Fault, detail: &dyn std::fmt::Display) -> Option<String> {
        let i = fault as usize;
        if self.seen[i] {
            self.counts[i] += 1;
            return None;
        }
        self.seen[i] = true;
        Some(format!(
            "serial line: {detail} (first of the {}; further ones are counted every {} s)",
            fault.name(),
            FAULT_REPORT.as_secs()
        ))
    }

    /// The summary line of the interval ending `now`, if one is due and anything happened.
    pub fn report(&mut self, now: Instant) -> Option<String> {
        if now < self.next_report {
            return None;
        }
        self.next_report = now + FAULT_REPORT;
        let parts: Vec<String> = Fault::ALL
            .iter()
            .filter(|f| self.counts[**f as usize] > 0)
            .map(|f| format!("{} {}", self.counts[*f as usize], f.name()))
            .collect();
        self.counts = [0; 7];
        if parts.is_empty() {
            return None;
        }
        Some(format!(
            "serial line in the last {} s: {}",
            FAULT_REPORT.as_secs(),
            parts.join(", ")
        ))
    }
}

/// What the outstanding reliable frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Reliable {
    Hello,
    Error,
    /// MAP data `offset .. offset + len` of the current transfer.
    Chunk {
        offset: usize,
        len: usize,
    },
}

#[derive(Debug)]
struct Outstanding {
    what: Reliable,
    seq: u16,
    /// The wire bytes, for resending HELLO and ERROR as they were (MAP chunks are cut
    /// afresh at the size of the moment).
    wire: Vec<u8>,
    /// When the frame and its ACK will have crossed the line, by the baud rate.
    line_done: Instant,
    deadline: Instant,
    resends: u32,
    /// A NAK said it was damaged: resend now, not a timeout.
    naked: bool,
}

/// The transfer being sent and the version it brings the controller to.
#[derive(Debug)]
struct Current {
    transfer: Transfer,
    target: Arc<WireMap>,
}

/// The link thread's state.
struct Link {
    config: SerialConfig,
    shared: Arc<Shared>,
    mapping: SharedMapping,
    encoder: Encoder,
    decoder: Decoder,
    wire: Vec<u8>,
    next_seq: u16,
    mode: Mode,
    hello_due: bool,
    /// The controller must get the whole map next (new session, REQUEST).
    whole_due: bool,
    /// In on-request mode: a REQUEST came and its whole map is not sent yet.
    requested: bool,
    outstanding: Option<Outstanding>,
    current: Option<Current>,
    /// The version the controller is known to hold (all of its transfer acknowledged).
    peer: Option<Arc<WireMap>>,
    /// The controller's last reliable frame, to recognise its repeats.
    last_controller_seq: Option<u16>,
    chunk_size: usize,
    /// Smoothed answer delay beyond the line time, and its variation (Jacobson's estimator).
    srtt: Duration,
    rttvar: Duration,
    /// When what was written so far will have left the port at the baud rate.
    line_free: Instant,
    next_status: Instant,
    faults: FaultLog,
    /// A write was cut off mid-frame: start the next one with a delimiter.
    torn: bool,
}

impl Link {
    fn new(config: SerialConfig, shared: Arc<Shared>, mapping: SharedMapping) -> Link {
        let mode = config.mode;
        let now = Instant::now();
        Link {
            config,
            shared,
            mapping,
            encoder: Encoder::new(),
            decoder: Decoder::new(),
            wire: Vec::with_capacity(protocol::MAX_WIRE_FRAME + 1),
            next_seq: 0,
            mode,
            hello_due: true,
            whole_due: true,
            requested: false,
            outstanding: None,
            current: None,
            peer: None,
            last_controller_seq: None,
            chunk_size: protocol::MAX_CHUNK_DATA,
            srtt: Duration::ZERO,
            rttvar: Duration::ZERO,
            line_free: now,
            next_status: now,
            faults: FaultLog::new(now),
            torn: false,
        }
    }

    fn run(mut self) {
        let mut backoff = Backoff::new(self.config.reopen_min_ms, self.config.reopen_max_ms);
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
                    drop(self.shared.wake.wait_timeout(inbox, backoff.next_delay()));
                    continue;
                }
            };
            log::info!("serial port {} open", self.config.port);
            logged_failure = false;
            backoff.reset();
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
        // A controller that restarted with the adapter lost what it had; one that did not
        // gets the same map again, which it recognises.
        self.whole_due = true;
        self.torn = true;
        self.decoder = Decoder::new();
        self.last_controller_seq = None;
        self.line_free = Instant::now();
        self.next_status = Instant::now();
    }

    fn end_session(&mut self) {
        self.outstanding = None;
        self.current = None;
        self.peer = None;
        self.shared.lock().stats.state = LinkState::Closed;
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
                let unresponsive = self.shared.lock().stats.state == LinkState::Unresponsive;
                if self.idle_for_shutdown() || unresponsive || now >= deadline {
                    self.log_unflushed();
                    return Ok(());
                }
            }
            self.check_timeout(port, now)?;
            if self.outstanding.is_none() {
                self.send_next(port)?;
            }
            if self.config.status_interval_ms > 0 && now >= self.next_status {
                self.send_status(port)?;
                self.next_status = now + Duration::from_millis(self.config.status_interval_ms);
            }
            if let Some(line) = self.faults.report(now) {
                log::warn!("{line}");
            }
        }
    }

    fn fault(&mut self, fault: Fault, detail: &dyn std::fmt::Display) {
        if let Some(line) = self.faults.record(fault, detail) {
            log::warn!("{line}");
        }
    }

    /// How long shutdown waits for the queued versions to be acknowledged: their line time
    /// at the current chunk size, and the answer waits of all their chunks with resends.
    fn flush_budget(&self) -> Duration {
        let inbox = self.shared.lock();
        let nodes: usize = inbox.queue.iter().map(|m| m.nodes.len()).sum::<usize>()
            + self
                .current
                .as_ref()
                .map_or(0, |c| c.transfer.body.len() / 5);
        let bytes = nodes as u32 * 8 + protocol::MAX_WIRE_FRAME as u32;
        let chunks = bytes / self.chunk_size as u32 + 1 + inbox.queue.len() as u32;
        self.config.byte_time() * bytes * 2 + self.ack_wait() * chunks * (self.config.retries + 1)
    }

    fn idle_for_shutdown(&self) -> bool {
        let queued = self.mode == Mode::Streaming && !self.shared.lock().queue.is_empty();
        self.outstanding.is_none() && self.current.is_none() && !queued && !self.hello_due
    }

    fn log_unflushed(&self) {
        let inbox = self.shared.lock();
        if let Some(cur) = &self.current {
            log::warn!(
                "serial link stopped before map {} v{} was acknowledged",
                cur.transfer.map_id,
                cur.transfer.version
            );
        } else if let (Mode::Streaming, Some(w)) = (self.mode, inbox.queue.back()) {
            log::warn!(
                "serial link stopped before map {} v{} was sent",
                w.map_id,
                w.version
            );
        }
    }

    fn receive(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        frame: Result<protocol::Frame, protocol::DecodeError>,
    ) -> io::Result<()> {
        let frame = match frame {
            Ok(f) => f,
            Err(e) if e.is_unknown_type() => {
                self.fault(Fault::UnknownType, &e);
                return Ok(());
            }
            Err(e) => {
                self.shared.lock().stats.rx_errors += 1;
                self.fault(Fault::Damaged, &format_args!("damaged frame: {e}"));
                return Ok(());
            }
        };
        self.heard_from_controller();
        if frame.message.from_controller_reliable() {
            self.send_unreliable(port, &Message::Ack { seq: frame.seq })?;
            if self.last_controller_seq == Some(frame.seq) {
                return Ok(());
            }
            self.last_controller_seq = Some(frame.seq);
        }
        match frame.message {
            Message::Ack { seq } => self.acked(seq),
            Message::Nak { seq } => {
                self.shared.lock().stats.naks += 1;
                self.fault(Fault::Nak, &format_args!("NAK after frame {seq}"));
                // The NAK names the last frame that arrived intact: if that is the one
                // outstanding, its ACK is on the way and what was damaged came after it.
                if let Some(out) = &mut self.outstanding {
                    if out.seq != seq {
                        out.deadline = Instant::now();
                        out.naked = true;
                    }
                }
            }
            Message::Request => {
                self.shared.lock().stats.requests += 1;
                self.fault(Fault::Gap, &"the controller asked for the whole map");
                self.whole_due = true;
                self.requested = true;
                // What is in flight is of no use to a controller that lost its map.
                if self.current.take().is_some() {
                    if let Some(Reliable::Chunk { .. }) = self.outstanding.as_ref().map(|o| o.what)
                    {
                        self.outstanding = None;
                    }
                }
                self.peer = None;
            }
            Message::Mode(mode) => {
                self.mode = mode;
                self.requested = false;
                self.shared.lock().stats.mode = mode;
                self.send_status(port)?;
            }
            Message::Ping { token } => self.send_unreliable(port, &Message::Pong { token })?,
            Message::Height { height_um } => {
                let refused = self
                    .mapping
                    .set_block_height_mm(height_um as f64 / 1000.0)
                    .err();
                match refused {
                    Some(why) => self.shared.lock().push_error(
                        protocol::error_code::REFUSED,
                        format!("HEIGHT {height_um} um refused: {why}"),
                    ),
                    None => {
                        log::info!(
                            "block height set to {} mm by the controller",
                            height_um as f64 / 1000.0
                        );
                        self.send_status(port)?;
                    }
                }
            }
            // A looped-back line or a confused peer: not for the daemon.
            Message::Hello { .. }
            | Message::Map(_)
            | Message::Status(_)
            | Message::Error { .. }
            | Message::Pong { .. } => self.fault(
                Fault::WrongDirection,
                &format_args!("{} received from the controller", frame.message),
            ),
        }
        Ok(())
    }

    fn heard_from_controller(&mut self) {
        let mut inbox = self.shared.lock();
        if inbox.stats.state == LinkState::Unresponsive {
            inbox.stats.state = LinkState::Connected;
            drop(inbox);
            // Resend at once what it missed while silent.
            if let Some(out) = &mut self.outstanding {
                out.deadline = Instant::now();
                out.resends = 0;
            }
        }
    }

    fn acked(&mut self, seq: u16) {
        let Some(out) = &self.outstanding else { return };
        if out.seq != seq {
            return;
        }
        let out = self.outstanding.take().expect("checked");
        if out.resends == 0 {
            // Karn: only first tries measure the answer delay, and only first tries that
            // came back clean let the chunks grow.
            self.measure(Instant::now().saturating_duration_since(out.line_done));
            self.chunk_size = (self.chunk_size + CHUNK_STEP).min(protocol::MAX_CHUNK_DATA);
        }
        let mut inbox = self.shared.lock();
        inbox.stats.state = LinkState::Connected;
        inbox.stats.chunk_size = self.chunk_size;
        inbox.stats.ack_wait_ms = self.ack_wait().as_millis() as u64;
        match out.what {
            Reliable::Hello => self.hello_due = false,
            Reliable::Error => {}
            Reliable::Chunk { offset, len } => {
                let Some(cur) = self.current.as_mut() else {
                    return;
                };
                cur.transfer.acked = cur.transfer.acked.max(offset + len);
                if cur.transfer.is_done() {
                    let done = self.current.take().expect("checked");
                    inbox.stats.delivered += 1;
                    if done.transfer.base == 0 {
                        inbox.stats.whole_maps += 1;
                    }
                    self.peer = Some(done.target);
                }
            }
        }
    }

    fn measure(&mut self, sample: Duration) {
        if self.srtt.is_zero() && self.rttvar.is_zero() {
            self.srtt = sample;
            self.rttvar = sample / 2;
        } else {
            let diff = self.srtt.abs_diff(sample);
            self.rttvar = (self.rttvar * 3 + diff) / 4;
            self.srtt = (self.srtt * 7 + sample) / 8;
        }
    }

    /// Wait for an ACK beyond the line time: at least the configured minimum, more when the
    /// controller (or our own scheduling) has been measured to answer more slowly.
    fn ack_wait(&self) -> Duration {
        let min = Duration::from_millis(self.config.ack_timeout_ms);
        (self.srtt + self.rttvar * 4).clamp(min, Duration::from_secs(5).max(min))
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
        out.resends += 1;
        let resends = out.resends;
        let what = out.what;
        let seq = out.seq;
        let naked = std::mem::take(&mut out.naked);
        {
            let mut inbox = self.shared.lock();
            inbox.stats.timeouts += u64::from(!naked);
            inbox.stats.retransmits += 1;
        }
        if !naked {
            self.fault(
                Fault::Timeout,
                &format_args!("no ACK for frame {seq} in time"),
            );
        }
        self.chunk_size = (self.chunk_size / 2).max(MIN_CHUNK);
        let unresponsive = resends > self.config.retries;
        if resends == self.config.retries + 1 {
            self.shared.lock().stats.state = LinkState::Unresponsive;
            let retries = self.config.retries;
            self.fault(
                Fault::Unresponsive,
                &format_args!(
                    "controller did not acknowledge frame {seq} after {retries} resends; trying again every {} s",
                    PROBE.as_secs()
                ),
            );
        }
        match what {
            Reliable::Chunk { .. } => {
                self.outstanding = None;
                self.send_chunk(port)?;
            }
            Reliable::Hello | Reliable::Error => {
                let wire = std::mem::take(&mut self.outstanding.as_mut().expect("checked").wire);
                let (line_done, written) = self.write_frame(port, &wire)?;
                let deadline = self.deadline(line_done, written);
                let out = self.outstanding.as_mut().expect("checked");
                out.wire = wire;
                out.line_done = line_done;
                out.deadline = deadline;
            }
        }
        if let Some(out) = &mut self.outstanding {
            out.resends = resends;
            if unresponsive {
                out.deadline = out.deadline.max(Instant::now() + PROBE);
            }
        }
        Ok(())
    }

    fn deadline(&self, line_done: Instant, written: bool) -> Instant {
        // A frame the port did not take at once (a full buffer) still has its whole line
        // time ahead of it: wait from now.
        let from = if written { line_done } else { Instant::now() };
        from + self.ack_wait()
    }

    fn send_next(&mut self, port: &mut dyn serialport::SerialPort) -> io::Result<()> {
        if self.hello_due {
            let hello = Message::Hello {
                protocol: protocol::VERSION,
                unit_um: protocol::UNIT_UM,
                daemon_version: env!("CARGO_PKG_VERSION").to_string(),
            };
            return self.send_reliable(port, Reliable::Hello, &hello);
        }
        let error = self.shared.lock().errors.pop_front();
        if let Some((code, text)) = error {
            return self.send_reliable(port, Reliable::Error, &Message::Error { code, text });
        }
        if self.current.is_none() {
            self.current = self.next_transfer();
            if self.current.is_none() {
                return Ok(());
            }
        }
        self.send_chunk(port)
    }

    /// Chooses what the controller gets next: the whole newest map when due, else the change
    /// to the next queued version.
    fn next_transfer(&mut self) -> Option<Current> {
        let mut inbox = self.shared.lock();
        if self.mode == Mode::OnRequest {
            if !self.requested {
                return None;
            }
            self.whole_due = true;
        }
        loop {
            let target = if self.whole_due || self.peer.is_none() {
                let newest = inbox.newest.clone()?;
                // Everything queued before the newest is replaced by it.
                let drained = inbox.queue.drain(..).filter(|m| !Arc::ptr_eq(m, &newest));
                let skipped = drained.count() as u64;
                inbox.stats.skipped += skipped;
                newest
            } else {
                inbox.queue.pop_front()?
            };
            let transfer = match &self.peer {
                Some(p) if !self.whole_due && p.map_id == target.map_id => {
                    if target.version <= p.version {
                        continue;
                    }
                    Transfer::change(p, &target)
                }
                _ => Transfer::whole(&target),
            };
            self.whole_due = false;
            self.requested = false;
            match transfer {
                Ok(transfer) => return Some(Current { transfer, target }),
                Err(e) => {
                    inbox.stats.skipped += 1;
                    log::error!(
                        "internal: map {} v{} cannot be encoded: {e}",
                        target.map_id,
                        target.version
                    );
                }
            }
        }
    }

    fn send_chunk(&mut self, port: &mut dyn serialport::SerialPort) -> io::Result<()> {
        let Some(cur) = &self.current else {
            return Ok(());
        };
        let chunk = cur.transfer.chunk(self.chunk_size);
        let what = Reliable::Chunk {
            offset: chunk.offset as usize,
            len: chunk.data.len(),
        };
        self.shared.lock().stats.chunks += 1;
        self.send_reliable(port, what, &Message::Map(chunk))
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
            // Chunks are cut to fit; refuse rather than send garbage.
            log::error!("internal: message does not fit a frame: {msg}");
            return Ok(());
        }
        let (line_done, written) = self.write_frame(port, &wire)?;
        self.outstanding = Some(Outstanding {
            what,
            seq,
            deadline: self.deadline(line_done, written),
            line_done,
            wire,
            resends: 0,
            naked: false,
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
            let s = inbox.status;
            let centi = |fps: f64| (fps.max(0.0) * 100.0).round().min(u32::MAX as f64) as u32;
            let (map_id, version) = inbox
                .newest
                .as_ref()
                .map_or((0, 0), |m| (m.map_id, m.version));
            Status {
                fps_in_centi: centi(s.fps_in),
                fps_out_centi: centi(s.fps_out),
                drops: s.drops as u32,
                low_confidence: s.low_confidence as u32,
                map_id,
                version,
                delivered: inbox.stats.delivered as u32,
                skipped: inbox.stats.skipped as u32,
                block_height_um: (self.mapping.block_height_mm() * 1000.0).round() as i32,
                camera: s.camera,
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

    /// Writes one frame, giving up after one ACK wait when the port does not take it (a
    /// controller not reading, flow control holding us off). Returns when the frame and an
    /// ACK will have crossed the line at the baud rate, and whether the frame went out whole;
    /// a torn frame is followed by a delimiter so the receiver drops the half.
    fn write_frame(
        &mut self,
        port: &mut dyn serialport::SerialPort,
        wire: &[u8],
    ) -> io::Result<(Instant, bool)> {
        let deadline = Instant::now() + self.ack_wait();
        if self.torn {
            if !write_until(port, &[0], deadline)? {
                return Ok((Instant::now(), false));
            }
            self.torn = false;
        }
        let complete = write_until(port, wire, deadline)?;
        self.torn = !complete;
        let now = Instant::now();
        let byte = self.config.byte_time();
        self.line_free = self.line_free.max(now) + byte * wire.len() as u32;
        Ok((self.line_free + byte * ACK_WIRE_LEN, complete))
    }
}

/// Bytes of an ACK on the wire.
const ACK_WIRE_LEN: u32 = 11;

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
    fn xon_xoff_is_refused_with_the_reason() {
        let c: SerialConfig = toml::from_str("flow_control = \"software\"\n").unwrap();
        let e = c.validate().unwrap_err();
        assert_eq!(e.key, "flow_control");
        assert!(e.reason.contains("0x11"), "{}", e.reason);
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

    #[test]
    fn faults_are_logged_once_then_counted_per_interval() {
        let t0 = Instant::now();
        let mut log = FaultLog::new(t0);
        let mut lines = Vec::new();
        for i in 0..1000 {
            lines.extend(log.record(Fault::Damaged, &format_args!("crc {i}")));
            lines.extend(log.record(Fault::Nak, &"nak"));
            lines.extend(log.report(t0 + Duration::from_millis(i * 30)));
        }
        // 30 s of faults: two first occurrences and two interval summaries so far.
        assert_eq!(lines.len(), 4, "{lines:#?}");
        assert!(lines[0].contains("crc 0"));
        assert!(lines[2].contains("damaged frames") && lines[2].contains("NAKs"));
        let last = log.report(t0 + Duration::from_secs(3600)).unwrap();
        assert!(last.contains("331 damaged"), "{last}");
        assert_eq!(log.report(t0 + Duration::from_secs(7200)), None);
    }
}
