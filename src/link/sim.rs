//! The reference controller: the controller side of `docs/protocol.md`, as used by
//! `honeycombd controller-sim`, `honeycombd demo` and the serial tests. It validates every
//! CRC and sequence number, ACKs only frames that arrived intact, NAKs damaged ones,
//! reassembles NODES chunks into whole results and can be told to drop, corrupt or delay its
//! ACKs to exercise the daemon's retransmission.

use crate::link::protocol::{
    self, Assembled, DecodeError, Decoder, Encoder, Frame, Message, Reassembler, WireNode,
};
use serialport::SerialPort;
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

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

/// A whole result as the controller received it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompleteResult {
    /// Daemon sequence number of the result's first NODES frame.
    pub seq: u16,
    /// The camera frame's sequence number.
    pub frame: u64,
    pub timestamp_us: u64,
    pub nodes: Vec<WireNode>,
}

impl CompleteResult {
    /// The `controller-sim --json` line:
    /// `{"seq":N,"frame":N,"timestamp_us":N,"nodes":[{"id":..,"x_mm":..,"y_mm":..,"degree":..}]}`.
    pub fn to_json(&self) -> String {
        let nodes: Vec<serde_json::Value> = self
            .nodes
            .iter()
            .map(|n| {
                serde_json::json!({
                    "id": n.id, "x_mm": n.x_mm(), "y_mm": n.y_mm(), "degree": n.degree
                })
            })
            .collect();
        serde_json::json!({
            "seq": self.seq,
            "frame": self.frame,
            "timestamp_us": self.timestamp_us,
            "nodes": nodes,
        })
        .to_string()
    }
}

/// What the controller saw, reported to the caller as it happens.
#[derive(Debug)]
pub enum Event<'a> {
    /// An intact frame.
    Frame(&'a Frame),
    /// A frame that failed its checks (answered with NAK).
    Damaged(&'a DecodeError),
    /// A daemon sequence number that is neither the next one nor a resend.
    SeqGap { expected: u16, got: u16 },
    /// A repeat of a reliable frame already received (its ACK was lost or late).
    Repeat(&'a Frame),
    /// A result complete with all its chunks.
    Result(&'a CompleteResult),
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
    pub results: u64,
    /// Results left unfinished because a chunk of another result came first.
    pub abandoned: u64,
}

/// The controller's protocol state on one port.
pub struct Controller {
    options: SimOptions,
    decoder: Decoder,
    encoder: Encoder,
    reassembler: Reassembler,
    wire: Vec<u8>,
    next_seq: u16,
    last_seq: Option<u16>,
    last_reliable: Option<u16>,
    first_chunk_seq: u16,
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
            reassembler: Reassembler::new(),
            wire: Vec::with_capacity(64),
            next_seq: 0,
            last_seq: None,
            last_reliable: None,
            first_chunk_seq: 0,
            stats: SimStats::default(),
        }
    }

    /// Reads what the port has (waiting at most the port's timeout) and answers it.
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
                return Ok(())
            }
            Err(e) => return Err(e),
        };
        for &byte in &buf[..n] {
            if let Some(frame) = self.decoder.push(byte) {
                self.handle(port, frame, on_event)?;
            }
        }
        Ok(())
    }

    /// Sends a controller → daemon message (REQUEST, MODE, PING) with the next sequence number.
    pub fn send(&mut self, port: &mut dyn SerialPort, message: &Message) -> io::Result<()> {
        let seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
        self.wire.clear();
        self.encoder
            .encode(seq, message, &mut self.wire)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        port.write_all(&self.wire)
    }

    fn handle(
        &mut self,
        port: &mut dyn SerialPort,
        frame: Result<Frame, DecodeError>,
        on_event: &mut dyn FnMut(Event<'_>),
    ) -> io::Result<()> {
        let frame = match frame {
            Ok(f) => f,
            Err(e) if e.is_unknown_type() => return Ok(()),
            Err(e) => {
                self.stats.damaged += 1;
                on_event(Event::Damaged(&e));
                self.stats.naks_sent += 1;
                let seq = self.last_seq.unwrap_or(0);
                return self.send(port, &Message::Nak { seq });
            }
        };
        self.stats.frames += 1;
        let reliable = frame.message.needs_ack();
        let repeat = reliable && self.last_reliable == Some(frame.seq);
        if let Message::Hello { .. } = frame.message {
            // A new session: the daemon restarted or re-opened its port.
            self.reassembler.reset();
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
        if let Message::Nodes(chunk) = frame.message {
            if chunk.index == 0 {
                self.first_chunk_seq = frame.seq;
            }
            let abandoned_before = self.reassembler.abandoned;
            if let Assembled::Complete(done) = self.reassembler.add(chunk) {
                self.stats.results += 1;
                on_event(Event::Result(&CompleteResult {
                    seq: self.first_chunk_seq,
                    frame: done.frame,
                    timestamp_us: done.timestamp_us,
                    nodes: done.nodes,
                }));
            }
            self.stats.abandoned += self.reassembler.abandoned - abandoned_before;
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
        let ack_seq = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1);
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
/// it sees (match [`Event::Result`] for each complete result). A hang-up (the daemon side
/// closed) is waited out, as a controller would wait for the daemon to come back.
pub fn run_controller(
    port: &mut dyn SerialPort,
    options: &SimOptions,
    stop: &AtomicBool,
    mut on_event: impl FnMut(Event<'_>),
) -> io::Result<SimStats> {
    let mut controller = Controller::new(options.clone());
    while !stop.load(Ordering::Relaxed) {
        match controller.poll(port, &mut on_event) {
            Ok(()) => {}
            Err(e) if e.kind() == io::ErrorKind::BrokenPipe => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => return Err(e),
        }
    }
    Ok(controller.stats)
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
        Event::Result(r) => {
            let mut s = format!(
                "result frame {} t {} us: {} nodes",
                r.frame,
                r.timestamp_us,
                r.nodes.len()
            );
            for n in r.nodes.iter().take(3) {
                s.push_str(&format!(
                    "  #{} ({:.2}, {:.2}) mm d{}",
                    n.id,
                    n.x_mm(),
                    n.y_mm(),
                    n.degree
                ));
            }
            if r.nodes.len() > 3 {
                s.push_str("  ...");
            }
            s
        }
    }
}

fn protocol_name(message: &Message) -> &'static str {
    match message.kind() {
        protocol::kind::HELLO => "HELLO",
        protocol::kind::NODES => "NODES",
        protocol::kind::ERROR => "ERROR",
        protocol::kind::REQUEST => "REQUEST",
        protocol::kind::MODE => "MODE",
        _ => "frame",
    }
}
