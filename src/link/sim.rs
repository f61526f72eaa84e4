//! The reference controller: the controller side of `docs/protocol.md` (version 2), as used
//! by `honeycombd controller-sim`, `honeycombd demo`, the serial tests and benchmarks. It
//! checks every CRC and sequence number, ACKs only frames that arrived intact, NAKs damaged
//! ones, keeps the block map the way a controller would (applies each change, asks for the
//! whole map with REQUEST when it cannot), resends its own REQUEST, MODE and HEIGHT until
//! they are acknowledged, and can be told to drop, corrupt or delay its ACKs to exercise the
//! daemon's retransmission.

use crate::link::mapwire::{Gap, MapReceiver, Received, WireMap};
use crate::link::protocol::{self, DecodeError, Decoder, Encoder, Frame, Message};
use serialport::SerialPort;
use std::collections::VecDeque;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Misbehaviour on request, for testing the daemon.
#[derive(Debug, Clone, PartialEq)]
pub struct SimOptions {
    /// Percentage of ACKs not sent at all.
    pub drop_acks_percent: f64,
    /// Percentage of ACKs sent with a damaged byte (the daemon sees a CRC error).
    pub corrupt_acks_percent: f64,
    /// Delay before each ACK.
    pub delay_ack: Duration,
    /// Seed of the generator choosing which ACKs to drop or corrupt.
    pub seed: u64,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions {
            drop_acks_percent: 0.0,
            corrupt_acks_percent: 0.0,
            delay_ack: Duration::ZERO,
            seed: 1,
        }
    }
}

/// How long the controller waits for the ACK of its own reliable frame before resending it,
/// beyond the line time; and how long it waits for a whole map it asked for before asking
/// again.
pub const OWN_ACK_WAIT: Duration = Duration::from_millis(300);
pub const WHOLE_MAP_WAIT: Duration = Duration::from_secs(10);

/// What the controller saw, reported to the caller as it happens.
#[derive(Debug)]
pub enum Event<'a> {
    /// An intact frame.
    Frame(&'a Frame),
    /// A frame that failed its checks (answered with NAK).
    Damaged(&'a DecodeError),
    /// A daemon sequence number that is neither the next one nor a repeat.
    SeqGap { expected: u16, got: u16 },
    /// A repeat of a reliable frame already received (its ACK was lost or late).
    Repeat(&'a Frame),
    /// A new version of the map is complete and held: `whole` when it came as the whole map.
    Map { map: &'a WireMap, whole: bool },
    /// The map could not be kept up to date; REQUEST sent.
    Requested(&'a Gap),
}

/// Counters of the controller.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimStats {
    pub frames: u64,
    pub damaged: u64,
    pub repeats: u64,
    pub seq_gaps: u64,
    pub acks_sent: u64,
    pub acks_dropped: u64,
    pub acks_corrupted: u64,
    pub naks_sent: u64,
    /// Map versions applied (whole or as a change).
    pub versions: u64,
    pub whole_maps: u64,
    /// MAP chunks that brought nothing new (resends after a lost ACK).
    pub duplicate_chunks: u64,
    pub requests: u64,
    /// Own reliable frames (REQUEST, MODE, HEIGHT) sent again for want of an ACK.
    pub own_resends: u64,
}

/// One of the controller's own reliable frames, until the daemon acknowledges it.
struct Pending {
    seq: u16,
    wire: Vec<u8>,
    deadline: Instant,
}

/// The controller's protocol state on one port.
pub struct Controller {
    options: SimOptions,
    decoder: Decoder,
    encoder: Encoder,
    receiver: MapReceiver,
    wire: Vec<u8>,
    next_seq: u16,
    last_seq: Option<u16>,
    last_reliable: Option<u16>,
    /// Messages waiting for `pending` to be acknowledged, one at a time.
    outbox: VecDeque<Message>,
    pending: Option<Pending>,
    /// When the whole map was last asked for.
    asked_at: Option<Instant>,
    rng: u64,
    pub stats: SimStats,
}

impl Controller {
    pub fn new(options: SimOptions) -> Controller {
        Controller {
            rng: options.seed.max(1),
            options,
            decoder: Decoder::new(),
            encoder: Encoder::new(),
            receiver: MapReceiver::new(),
            wire: Vec::with_capacity(64),
            next_seq: 0,
            last_seq: None,
            last_reliable: None,
            outbox: VecDeque::new(),
            pending: None,
            asked_at: None,
            stats: SimStats::default(),
        }
    }

    /// The map held, if any.
    pub fn map(&self) -> Option<&WireMap> {
        self.receiver.map()
    }

    /// Reads what the port has (waiting at most the port's timeout), answers it, and resends
    /// its own unacknowledged frame when due.
    pub fn poll(
        &mut self,
        port: &mut dyn SerialPort,
        on_event: &mut dyn FnMut(Event<'_>),
    ) -> io::Result<()> {
        let mut buf = [0u8; 1024];
        let n = match port.read(&mut buf) {
            Ok(n) => n,
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::TimedOut | io::ErrorKind::Interrupted
                ) =>
            {
                0
            }
            Err(e) => return Err(e),
        };
        for &byte in &buf[..n] {
            if let Some(frame) = self.decoder.push(byte) {
                self.handle(port, frame, on_event)?;
            }
        }
        self.tick(port)
    }

    /// Queues a controller → daemon message. Reliable ones (REQUEST, MODE, HEIGHT) go one at
    /// a time, each resent until acknowledged; PING goes at once.
    pub fn send(&mut self, port: &mut dyn SerialPort, message: Message) -> io::Result<()> {
        if message.from_controller_reliable() {
            self.outbox.push_back(message);
            return self.tick(port);
        }
        let seq = self.take_seq();
        self.write(port, seq, &message)
    }

    fn take_seq(&mut self) -> u16 {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        seq
    }

    fn write(&mut self, port: &mut dyn SerialPort, seq: u16, message: &Message) -> io::Result<()> {
        self.wire.clear();
        self.encoder
            .encode(seq, message, &mut self.wire)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        port.write_all(&self.wire)
    }

    fn tick(&mut self, port: &mut dyn SerialPort) -> io::Result<()> {
        let now = Instant::now();
        if let Some(p) = &mut self.pending {
            if now >= p.deadline {
                p.deadline = now + OWN_ACK_WAIT;
                self.stats.own_resends += 1;
                let wire = std::mem::take(&mut p.wire);
                port.write_all(&wire)?;
                self.pending.as_mut().expect("checked").wire = wire;
            }
            return Ok(());
        }
        if self.receiver.waiting()
            && self.outbox.is_empty()
            && self.asked_at.is_none_or(|t| now >= t + WHOLE_MAP_WAIT)
        {
            self.asked_at = Some(now);
            self.stats.requests += 1;
            self.outbox.push_back(Message::Request);
        }
        if let Some(message) = self.outbox.pop_front() {
            let seq = self.take_seq();
            self.write(port, seq, &message)?;
            self.pending = Some(Pending {
                seq,
                wire: self.wire.clone(),
                deadline: now + OWN_ACK_WAIT,
            });
        }
        Ok(())
    }

    fn handle(
        &mut self,
        port: &mut dyn SerialPort,
        frame: Result<Frame, DecodeError>,
        on_event: &mut dyn FnMut(Event<'_>),
    ) -> io::Result<()> {
        let frame = match frame {
            Ok(f) => f,
            // Later protocol versions may add types: ignored, neither ACKed nor NAKed.
            Err(e) if e.is_unknown_type() => return Ok(()),
            Err(e) => {
                self.stats.damaged += 1;
                on_event(Event::Damaged(&e));
                self.stats.naks_sent += 1;
                let seq = self.last_seq.unwrap_or(u16::MAX);
                let nak = self.take_seq();
                return self.write(port, nak, &Message::Nak { seq });
            }
        };
        self.stats.frames += 1;
        let reliable = frame.message.from_daemon_reliable();
        let hello = matches!(frame.message, Message::Hello { .. });
        // HELLO always starts a session, whatever its number: the daemon may have restarted.
        let repeat = reliable && !hello && self.last_reliable == Some(frame.seq);
        if hello {
            self.receiver.new_session();
        } else if let Some(prev) = self.last_seq {
            let expected = prev.wrapping_add(1);
            if frame.seq != expected && !repeat {
                self.stats.seq_gaps += 1;
                on_event(Event::SeqGap {
                    expected,
                    got: frame.seq,
                });
            }
        }
        if repeat {
            self.stats.repeats += 1;
            on_event(Event::Repeat(&frame));
        } else {
            self.last_seq = Some(frame.seq);
            if reliable {
                self.last_reliable = Some(frame.seq);
            }
            on_event(Event::Frame(&frame));
        }
        if reliable {
            self.acknowledge(port, frame.seq)?;
        }
        if repeat {
            return Ok(());
        }
        match frame.message {
            Message::Ack { seq } if self.pending.as_ref().is_some_and(|p| p.seq == seq) => {
                self.pending = None;
                self.tick(port)?;
            }
            Message::Map(chunk) => {
                let whole = chunk.base == 0;
                match self.receiver.take(chunk) {
                    Received::Applied => {
                        self.stats.versions += 1;
                        if whole {
                            self.stats.whole_maps += 1;
                        }
                        let map = self.receiver.map().expect("just applied");
                        on_event(Event::Map { map, whole });
                    }
                    Received::Duplicate => self.stats.duplicate_chunks += 1,
                    Received::NeedWhole(gap) => {
                        on_event(Event::Requested(&gap));
                        self.asked_at = None;
                        self.tick(port)?;
                    }
                    Received::Partial | Received::Waiting => {}
                }
            }
            // This controller takes every other daemon message as information only.
            _ => {}
        }
        Ok(())
    }

    fn acknowledge(&mut self, port: &mut dyn SerialPort, seq: u16) -> io::Result<()> {
        if self.chance(self.options.drop_acks_percent) {
            self.stats.acks_dropped += 1;
            return Ok(());
        }
        if !self.options.delay_ack.is_zero() {
            std::thread::sleep(self.options.delay_ack);
        }
        let ack_seq = self.take_seq();
        self.wire.clear();
        self.encoder
            .encode(ack_seq, &Message::Ack { seq }, &mut self.wire)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        if self.chance(self.options.corrupt_acks_percent) {
            self.stats.acks_corrupted += 1;
            // Damage a byte inside the frame (never the delimiter, never into a 0x00 so the
            // frame keeps its length): the daemon must see a CRC error, not a shorter frame.
            let i = self.wire.len() / 2;
            self.wire[i] = if self.wire[i] == 0xFF {
                0x01
            } else {
                self.wire[i] ^ 0xFF
            };
        } else {
            self.stats.acks_sent += 1;
        }
        port.write_all(&self.wire)
    }

    /// xorshift64*: reproducible from the seed, no dependency for a test knob.
    fn chance(&mut self, percent: f64) -> bool {
        if percent <= 0.0 {
            return false;
        }
        self.rng ^= self.rng >> 12;
        self.rng ^= self.rng << 25;
        self.rng ^= self.rng >> 27;
        let r = self.rng.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11;
        (r as f64 / (1u64 << 53) as f64) * 100.0 < percent
    }
}

/// Runs the reference controller on `port` until `stop` is set, calling `on_event` for what
/// it sees (match [`Event::Map`] for each new map version). A hang-up (the daemon side
/// closed) is waited out, as a controller would wait for the daemon to come back.
pub fn run_controller(
    port: &mut dyn SerialPort,
    options: &SimOptions,
    stop: &AtomicBool,
    on_event: impl FnMut(Event<'_>),
) -> io::Result<SimStats> {
    Ok(run_with(port, Controller::new(options.clone()), stop, on_event)?.stats)
}

/// As [`run_controller`], with a controller made by the caller; returns it at the end (its
/// map and its counters).
pub fn run_with(
    port: &mut dyn SerialPort,
    mut controller: Controller,
    stop: &AtomicBool,
    mut on_event: impl FnMut(Event<'_>),
) -> io::Result<Controller> {
    while !stop.load(Ordering::Relaxed) {
        match controller.poll(port, &mut on_event) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => return Err(e),
        }
    }
    Ok(controller)
}

/// Formats an event as one line for people (`controller-sim` without `--json`, `listen`).
pub fn describe(event: &Event<'_>) -> String {
    match event {
        Event::Frame(f) => format!("seq {:5}  {}", f.seq, f.message),
        Event::Damaged(e) => format!("damaged frame: {e}"),
        Event::SeqGap { expected, got } => {
            format!("sequence gap: expected {expected}, got {got}")
        }
        Event::Repeat(f) => format!("seq {:5}  repeat of {}", f.seq, protocol_name(&f.message)),
        Event::Map { map, whole } => summary(map, *whole),
        Event::Requested(gap) => format!("asking for the whole map: {gap}"),
    }
}

/// One line about a map version: id, version, counts and the first nodes.
pub fn summary(map: &WireMap, whole: bool) -> String {
    let mut s = format!(
        "map {} v{} ({}): {} nodes, {} walls",
        map.map_id,
        map.version,
        if whole { "whole" } else { "change" },
        map.nodes.len(),
        map.walls.len()
    );
    for n in map.nodes.iter().take(3) {
        s.push_str(&format!(
            "  #{} ({:.2}, {:.2}) mm d{}",
            n.id,
            n.x_mm(),
            n.y_mm(),
            n.degree
        ));
    }
    if map.nodes.len() > 3 {
        s.push_str("  ...");
    }
    s
}

fn protocol_name(message: &Message) -> &'static str {
    match message.kind() {
        protocol::kind::HELLO => "HELLO",
        protocol::kind::MAP => "MAP",
        protocol::kind::ERROR => "ERROR",
        _ => "frame",
    }
}

/// Block maps for tests and benchmarks: a honeycomb-like lattice and its evolution, with the
/// ids numbered along rows as the detector numbers them.
pub mod testmap {
    use crate::map::{MapNode, MapSnapshot, MapWall};

    /// A reproducible generator (splitmix64).
    #[derive(Debug, Clone)]
    pub struct Rng(pub u64);

    impl Rng {
        pub fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }

        pub fn below(&mut self, n: u64) -> u64 {
            self.next_u64() % n.max(1)
        }

        pub fn unit(&mut self) -> f64 {
            (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn node(id: u32, x_mm: f64, y_mm: f64) -> MapNode {
        MapNode {
            id,
            x_px: x_mm * 10.0,
            y_px: y_mm * 10.0,
            x_mm,
            y_mm,
            degree: 0,
            seen: 1,
            age_frames: 0,
        }
    }

    fn wall(a: u32, b: u32) -> MapWall {
        MapWall {
            a: a.min(b),
            b: a.max(b),
            seen: 1,
            age_frames: 0,
        }
    }

    /// Sorts nodes and walls and sets each node's degree from its walls.
    fn finish(s: &mut MapSnapshot) {
        s.nodes.sort_by_key(|n| n.id);
        s.walls.sort_by_key(|w| (w.a, w.b));
        s.walls.dedup_by_key(|w| (w.a, w.b));
        for n in &mut s.nodes {
            n.degree = 0;
        }
        for w in &s.walls {
            for id in [w.a, w.b] {
                if let Ok(i) = s.nodes.binary_search_by_key(&id, |n| n.id) {
                    s.nodes[i].degree = s.nodes[i].degree.saturating_add(1);
                }
            }
        }
    }

    /// About `nodes` nodes of a honeycomb with 5 mm cells (brick-wall topology: every node
    /// has two neighbours in its row and one above or below), jittered by up to 0.1 mm.
    pub fn honeycomb(map_id: u32, nodes: usize, seed: u64) -> MapSnapshot {
        let mut rng = Rng(seed);
        let cols = ((nodes as f64 * 1.25).sqrt().round() as u32).max(2);
        let rows = (nodes as u32).div_ceil(cols).max(1);
        let mut s = MapSnapshot {
            map_id,
            version: 1,
            ..MapSnapshot::default()
        };
        for r in 0..rows {
            for c in 0..cols {
                let id = r * cols + c;
                if id as usize >= nodes {
                    break;
                }
                let jitter = |rng: &mut Rng| (rng.unit() - 0.5) * 0.2;
                let x = 20.0 + c as f64 * 4.33 + jitter(&mut rng);
                let y = 15.0 + r as f64 * 7.5 + ((r + c) % 2) as f64 * 2.5 + jitter(&mut rng);
                s.nodes.push(node(id, x, y));
                if c > 0 {
                    s.walls.push(wall(id - 1, id));
                }
                if r > 0 && (r + c) % 2 == 1 {
                    s.walls.push(wall(id - cols, id));
                }
            }
        }
        finish(&mut s);
        s
    }

    /// The next version: a few nodes moved by 0.05–0.5 mm, sometimes a node added (with a
    /// wall to a neighbour) or removed (with its walls).
    pub fn evolve(prev: &MapSnapshot, rng: &mut Rng) -> MapSnapshot {
        let mut s = prev.clone();
        s.version += 1;
        if s.nodes.is_empty() {
            s.nodes.push(node(0, 10.0, 10.0));
        }
        for _ in 0..1 + rng.below(8) {
            let i = rng.below(s.nodes.len() as u64) as usize;
            let d = 0.05 + rng.unit() * 0.45;
            s.nodes[i].x_mm += if rng.below(2) == 0 { d } else { -d };
            s.nodes[i].y_mm += (rng.unit() - 0.5) * d;
        }
        if rng.below(3) == 0 {
            let near = s.nodes[rng.below(s.nodes.len() as u64) as usize];
            let id = s.nodes.last().map_or(0, |n| n.id + 1);
            s.nodes
                .push(node(id, near.x_mm + 2.0, near.y_mm + rng.unit() * 3.0));
            s.walls.push(wall(near.id, id));
        }
        if rng.below(4) == 0 && s.nodes.len() > 1 {
            let gone = s.nodes.remove(rng.below(s.nodes.len() as u64) as usize).id;
            s.walls.retain(|w| w.a != gone && w.b != gone);
        }
        finish(&mut s);
        s
    }
}
