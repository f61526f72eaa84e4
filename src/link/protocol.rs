//! The serial protocol between the daemon and the cutting controller, version 1: the message
//! types, their byte layout, COBS framing with a 0x00 delimiter and CRC-16/CCITT-FALSE, the
//! streaming decoder that resynchronises after garbage, and the splitting of a result into
//! numbered NODES chunks. `docs/protocol.md` is the normative description; its hex examples
//! are checked against this encoder by `tests/serial_protocol_doc.rs`.
//!
//! Frame before COBS (all integers little-endian):
//!
//! ```text
//! type u8 | seq u16 | len u16 | payload[len] | crc u16 (CRC-16/CCITT-FALSE of everything before)
//! ```

use std::fmt;

/// Protocol version carried in HELLO.
pub const VERSION: u8 = 1;
/// Size of one coordinate step in micrometres: coordinates are hundredths of a millimetre.
pub const UNIT_UM: u16 = 10;
/// Largest payload of one frame. Small enough for a controller with a few KB of RAM and short
/// enough that a corrupted frame costs under 0.1 s to resend at 115200 baud.
pub const MAX_PAYLOAD: usize = 1024;
const HEADER_LEN: usize = 5;
const CRC_LEN: usize = 2;
/// Largest frame before COBS: header, payload, CRC.
pub const MAX_RAW_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
/// Largest frame on the wire: COBS adds one byte per 254 and the 0x00 delimiter.
pub const MAX_WIRE_FRAME: usize = MAX_RAW_FRAME + MAX_RAW_FRAME / 254 + 2;
/// Bytes of one node in a NODES payload: id u32, x i32, y i32, degree u8.
pub const NODE_LEN: usize = 13;
/// Bytes of the NODES payload before its nodes.
pub const NODES_HEADER_LEN: usize = 26;
/// Nodes that fit in one NODES frame.
pub const NODES_PER_CHUNK: usize = (MAX_PAYLOAD - NODES_HEADER_LEN) / NODE_LEN;

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0; check value of
/// "123456789" is 0x29B1). The `crc` catalogue calls it CRC-16/IBM-3740.
pub const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// Message type codes (the first byte of a frame).
pub mod kind {
    pub const HELLO: u8 = 0x01;
    pub const NODES: u8 = 0x02;
    pub const STATUS: u8 = 0x04;
    pub const ERROR: u8 = 0x05;
    pub const PONG: u8 = 0x06;
    pub const ACK: u8 = 0x10;
    pub const NAK: u8 = 0x11;
    pub const REQUEST: u8 = 0x12;
    pub const MODE: u8 = 0x13;
    pub const PING: u8 = 0x14;
}

/// How the daemon sends results: every new result (rate limited), or only on REQUEST.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    Streaming,
    OnRequest,
}

impl Mode {
    fn code(self) -> u8 {
        match self {
            Mode::Streaming => 0,
            Mode::OnRequest => 1,
        }
    }

    fn from_code(code: u8) -> Option<Mode> {
        match code {
            0 => Some(Mode::Streaming),
            1 => Some(Mode::OnRequest),
            _ => None,
        }
    }
}

/// The camera's state as reported in STATUS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraState {
    Unknown = 0,
    /// Frames arrive at the expected rate.
    Streaming = 1,
    /// The camera is open but no frames arrive.
    Stalled = 2,
    /// The camera is gone and being reopened.
    Lost = 3,
    /// Frames come from a recording, not a camera.
    Replay = 4,
}

impl CameraState {
    fn from_code(code: u8) -> CameraState {
        match code {
            1 => CameraState::Streaming,
            2 => CameraState::Stalled,
            3 => CameraState::Lost,
            4 => CameraState::Replay,
            _ => CameraState::Unknown,
        }
    }
}

/// One node on the wire: table coordinates in hundredths of a millimetre.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireNode {
    pub id: u32,
    pub x: i32,
    pub y: i32,
    pub degree: u8,
}

impl WireNode {
    /// Converts millimetres to the wire's fixed point, rounding to the nearest 0.01 mm.
    /// Values beyond the i32 range saturate and NaN becomes 0 (Rust's `as` semantics), so a
    /// wild calibration shows up as a wild coordinate, never as a panic.
    pub fn from_mm(id: u32, x_mm: f64, y_mm: f64, degree: u8) -> WireNode {
        WireNode {
            id,
            x: (x_mm * 100.0).round() as i32,
            y: (y_mm * 100.0).round() as i32,
            degree,
        }
    }

    pub fn x_mm(&self) -> f64 {
        self.x as f64 / 100.0
    }

    pub fn y_mm(&self) -> f64 {
        self.y as f64 / 100.0
    }
}

/// One NODES frame: chunk `index` of `count` of the result of camera frame `frame`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodesChunk {
    /// The camera frame's sequence number (what `replay --json` prints as `seq`).
    pub frame: u64,
    /// Capture time of the frame in microseconds.
    pub timestamp_us: u64,
    /// Nodes in the whole result, over all chunks.
    pub total: u32,
    pub index: u16,
    pub count: u16,
    pub nodes: Vec<WireNode>,
}

/// The daemon's heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// Frames per second in from the camera, ×100.
    pub fps_in_centi: u32,
    /// Results per second out of the detector, ×100.
    pub fps_out_centi: u32,
    /// Frames the pipeline dropped because detection could not keep up.
    pub drops: u32,
    /// Results replaced by a newer one before they were sent.
    pub superseded: u32,
    pub camera: CameraState,
    pub mode: Mode,
}

/// Every message of protocol version 1.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    /// Daemon → controller, first frame after the port opens.
    Hello {
        protocol: u8,
        unit_um: u16,
        daemon_version: String,
    },
    /// Daemon → controller: one chunk of a result.
    Nodes(NodesChunk),
    /// Daemon → controller heartbeat; not acknowledged.
    Status(Status),
    /// Daemon → controller: something the operator should know.
    Error { code: u16, text: String },
    /// Daemon → controller: answer to PING with its token; not acknowledged.
    Pong { token: u32 },
    /// Either direction: frame `seq` arrived intact.
    Ack { seq: u16 },
    /// Controller → daemon: a frame arrived damaged; `seq` is the last intact one.
    Nak { seq: u16 },
    /// Controller → daemon: send the latest result now.
    Request,
    /// Controller → daemon: switch between streaming and on-request.
    Mode(Mode),
    /// Controller → daemon: answered by PONG.
    Ping { token: u32 },
}

/// ERROR codes.
pub mod error_code {
    /// The camera failed; the text says how.
    pub const CAMERA: u16 = 1;
    /// Anything else.
    pub const INTERNAL: u16 = 2;
}

impl Message {
    /// The type code of this message.
    pub fn kind(&self) -> u8 {
        match self {
            Message::Hello { .. } => kind::HELLO,
            Message::Nodes(_) => kind::NODES,
            Message::Status(_) => kind::STATUS,
            Message::Error { .. } => kind::ERROR,
            Message::Pong { .. } => kind::PONG,
            Message::Ack { .. } => kind::ACK,
            Message::Nak { .. } => kind::NAK,
            Message::Request => kind::REQUEST,
            Message::Mode(_) => kind::MODE,
            Message::Ping { .. } => kind::PING,
        }
    }

    /// Whether the receiver answers this message with ACK (HELLO, NODES, ERROR, REQUEST, MODE).
    pub fn needs_ack(&self) -> bool {
        matches!(
            self,
            Message::Hello { .. }
                | Message::Nodes(_)
                | Message::Error { .. }
                | Message::Request
                | Message::Mode(_)
        )
    }

    /// Appends the payload bytes. Text is cut at a character boundary to fit one frame.
    fn write_payload(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        match self {
            Message::Hello {
                protocol,
                unit_um,
                daemon_version,
            } => {
                out.push(*protocol);
                out.extend_from_slice(&unit_um.to_le_bytes());
                push_text(out, daemon_version, MAX_PAYLOAD - 3);
            }
            Message::Nodes(chunk) => {
                if chunk.nodes.len() > NODES_PER_CHUNK {
                    return Err(EncodeError::TooManyNodes(chunk.nodes.len()));
                }
                out.extend_from_slice(&chunk.frame.to_le_bytes());
                out.extend_from_slice(&chunk.timestamp_us.to_le_bytes());
                out.extend_from_slice(&chunk.total.to_le_bytes());
                out.extend_from_slice(&chunk.index.to_le_bytes());
                out.extend_from_slice(&chunk.count.to_le_bytes());
                out.extend_from_slice(&(chunk.nodes.len() as u16).to_le_bytes());
                for n in &chunk.nodes {
                    out.extend_from_slice(&n.id.to_le_bytes());
                    out.extend_from_slice(&n.x.to_le_bytes());
                    out.extend_from_slice(&n.y.to_le_bytes());
                    out.push(n.degree);
                }
            }
            Message::Status(s) => {
                out.extend_from_slice(&s.fps_in_centi.to_le_bytes());
                out.extend_from_slice(&s.fps_out_centi.to_le_bytes());
                out.extend_from_slice(&s.drops.to_le_bytes());
                out.extend_from_slice(&s.superseded.to_le_bytes());
                out.push(s.camera as u8);
                out.push(s.mode.code());
            }
            Message::Error { code, text } => {
                out.extend_from_slice(&code.to_le_bytes());
                push_text(out, text, MAX_PAYLOAD - 2);
            }
            Message::Pong { token } | Message::Ping { token } => {
                out.extend_from_slice(&token.to_le_bytes())
            }
            Message::Ack { seq } | Message::Nak { seq } => {
                out.extend_from_slice(&seq.to_le_bytes())
            }
            Message::Request => {}
            Message::Mode(mode) => out.push(mode.code()),
        }
        Ok(())
    }

    fn parse_payload(kind: u8, p: &[u8]) -> Result<Message, DecodeError> {
        let bad = |reason: &'static str| DecodeError::BadPayload { kind, reason };
        let exact = |n: usize| {
            if p.len() == n {
                Ok(())
            } else {
                Err(bad("wrong payload length for this type"))
            }
        };
        let msg = match kind {
            kind::HELLO => {
                if p.len() < 3 {
                    return Err(bad("HELLO shorter than 3 bytes"));
                }
                Message::Hello {
                    protocol: p[0],
                    unit_um: le16(&p[1..]),
                    daemon_version: std::str::from_utf8(&p[3..])
                        .map_err(|_| bad("daemon version is not UTF-8"))?
                        .to_string(),
                }
            }
            kind::NODES => {
                if p.len() < NODES_HEADER_LEN {
                    return Err(bad("NODES shorter than its header"));
                }
                let n = le16(&p[24..]) as usize;
                if p.len() != NODES_HEADER_LEN + n * NODE_LEN {
                    return Err(bad("NODES node count does not match its length"));
                }
                let chunk = NodesChunk {
                    frame: le64(&p[0..]),
                    timestamp_us: le64(&p[8..]),
                    total: le32(&p[16..]),
                    index: le16(&p[20..]),
                    count: le16(&p[22..]),
                    nodes: p[NODES_HEADER_LEN..]
                        .chunks_exact(NODE_LEN)
                        .map(|b| WireNode {
                            id: le32(b),
                            x: le32(&b[4..]) as i32,
                            y: le32(&b[8..]) as i32,
                            degree: b[12],
                        })
                        .collect(),
                };
                if chunk.count == 0 || chunk.index >= chunk.count {
                    return Err(bad("NODES chunk index not below chunk count"));
                }
                Message::Nodes(chunk)
            }
            kind::STATUS => {
                exact(18)?;
                Message::Status(Status {
                    fps_in_centi: le32(p),
                    fps_out_centi: le32(&p[4..]),
                    drops: le32(&p[8..]),
                    superseded: le32(&p[12..]),
                    camera: CameraState::from_code(p[16]),
                    mode: Mode::from_code(p[17]).ok_or(bad("unknown mode"))?,
                })
            }
            kind::ERROR => {
                if p.len() < 2 {
                    return Err(bad("ERROR shorter than 2 bytes"));
                }
                Message::Error {
                    code: le16(p),
                    text: String::from_utf8_lossy(&p[2..]).into_owned(),
                }
            }
            kind::PONG => {
                exact(4)?;
                Message::Pong { token: le32(p) }
            }
            kind::ACK => {
                exact(2)?;
                Message::Ack { seq: le16(p) }
            }
            kind::NAK => {
                exact(2)?;
                Message::Nak { seq: le16(p) }
            }
            kind::REQUEST => {
                exact(0)?;
                Message::Request
            }
            kind::MODE => {
                exact(1)?;
                Message::Mode(Mode::from_code(p[0]).ok_or(bad("unknown mode"))?)
            }
            kind::PING => {
                exact(4)?;
                Message::Ping { token: le32(p) }
            }
            other => return Err(DecodeError::UnknownType(other)),
        };
        Ok(msg)
    }
}

fn push_text(out: &mut Vec<u8>, text: &str, room: usize) {
    let mut end = text.len().min(room);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out.extend_from_slice(&text.as_bytes()[..end]);
}

fn le16(b: &[u8]) -> u16 {
    u16::from_le_bytes([b[0], b[1]])
}

fn le32(b: &[u8]) -> u32 {
    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
}

fn le64(b: &[u8]) -> u64 {
    u64::from_le_bytes(b[..8].try_into().expect("8 bytes"))
}

/// A decoded frame: the sender's sequence number and the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub seq: u16,
    pub message: Message,
}

/// A message that cannot be put into one frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("{0} nodes do not fit in one NODES frame (at most {max})", max = NODES_PER_CHUNK)]
    TooManyNodes(usize),
}

/// Why bytes between two delimiters are not a frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("more than {max} bytes without a 0x00 delimiter", max = MAX_WIRE_FRAME)]
    TooLong,
    #[error("invalid COBS encoding")]
    Cobs,
    #[error("frame of {0} bytes is shorter than header and CRC")]
    TooShort(usize),
    #[error("length field says {declared} payload bytes, frame has {got}")]
    Length { declared: usize, got: usize },
    #[error("CRC mismatch: frame says {got:#06x}, bytes give {computed:#06x}")]
    Crc { got: u16, computed: u16 },
    #[error("unknown message type {0:#04x}")]
    UnknownType(u8),
    #[error("bad payload of type {kind:#04x}: {reason}")]
    BadPayload { kind: u8, reason: &'static str },
}

impl DecodeError {
    /// Whether the frame arrived intact but is of a type this version does not know; receivers
    /// ignore such frames instead of NAKing them, so newer senders stay compatible.
    pub fn is_unknown_type(&self) -> bool {
        matches!(self, DecodeError::UnknownType(_))
    }
}

/// Builds wire frames, reusing its scratch buffer so encoding does not allocate.
#[derive(Debug, Default)]
pub struct Encoder {
    raw: Vec<u8>,
}

impl Encoder {
    pub fn new() -> Encoder {
        Encoder {
            raw: Vec::with_capacity(MAX_RAW_FRAME),
        }
    }

    /// Appends the wire bytes of `message` with sequence number `seq` to `out`: the COBS
    /// encoding of header, payload and CRC, then the 0x00 delimiter.
    pub fn encode(
        &mut self,
        seq: u16,
        message: &Message,
        out: &mut Vec<u8>,
    ) -> Result<(), EncodeError> {
        self.raw.clear();
        self.raw.push(message.kind());
        self.raw.extend_from_slice(&seq.to_le_bytes());
        self.raw.extend_from_slice(&[0, 0]);
        message.write_payload(&mut self.raw)?;
        let len = (self.raw.len() - HEADER_LEN) as u16;
        self.raw[3..5].copy_from_slice(&len.to_le_bytes());
        let crc = CRC16.checksum(&self.raw);
        self.raw.extend_from_slice(&crc.to_le_bytes());
        cobs_encode(&self.raw, out);
        out.push(0);
        Ok(())
    }

    /// The bytes of the last encoded frame before COBS (header, payload, CRC).
    pub fn last_raw(&self) -> &[u8] {
        &self.raw
    }
}

/// Encodes one message into a fresh vector (for tests and tools; the link reuses an [`Encoder`]).
pub fn encode(seq: u16, message: &Message) -> Result<Vec<u8>, EncodeError> {
    let mut out = Vec::new();
    Encoder::new().encode(seq, message, &mut out)?;
    Ok(out)
}

/// Consistent Overhead Byte Stuffing: rewrites `data` without 0x00 bytes, appending to `out`.
pub fn cobs_encode(data: &[u8], out: &mut Vec<u8>) {
    let mut code_at = out.len();
    out.push(0);
    let mut code = 1u8;
    for &b in data {
        if b == 0 {
            out[code_at] = code;
            code_at = out.len();
            out.push(0);
            code = 1;
        } else {
            out.push(b);
            code += 1;
            if code == 0xFF {
                out[code_at] = code;
                code_at = out.len();
                out.push(0);
                code = 1;
            }
        }
    }
    out[code_at] = code;
}

/// Reverses [`cobs_encode`] (without the delimiter), appending to `out`; `None` when `data`
/// is not valid COBS.
pub fn cobs_decode(data: &[u8], out: &mut Vec<u8>) -> Option<()> {
    let mut i = 0;
    while i < data.len() {
        let code = data[i] as usize;
        if code == 0 || i + code > data.len() {
            return None;
        }
        out.extend_from_slice(&data[i + 1..i + code]);
        i += code;
        // A group shorter than 254 data bytes stands for a zero, except at the very end.
        if code < 0xFF && i < data.len() {
            out.push(0);
        }
    }
    Some(())
}

/// Splits a byte stream into frames. Feed it whatever the port delivers; it never holds more
/// than [`MAX_WIRE_FRAME`] bytes, and after garbage it is back in step at the next 0x00.
#[derive(Debug)]
pub struct Decoder {
    wire: Vec<u8>,
    raw: Vec<u8>,
    overflowed: bool,
}

impl Default for Decoder {
    fn default() -> Self {
        Decoder::new()
    }
}

impl Decoder {
    pub fn new() -> Decoder {
        Decoder {
            wire: Vec::with_capacity(MAX_WIRE_FRAME),
            raw: Vec::with_capacity(MAX_RAW_FRAME),
            overflowed: false,
        }
    }

    /// Takes one byte; at a delimiter returns the frame it ends, or why it is not one. Empty
    /// frames (two delimiters in a row) are skipped silently: senders use a lone 0x00 to flush
    /// a receiver's partial frame.
    pub fn push(&mut self, byte: u8) -> Option<Result<Frame, DecodeError>> {
        if byte != 0 {
            if self.wire.len() < MAX_WIRE_FRAME {
                self.wire.push(byte);
            } else {
                self.overflowed = true;
            }
            return None;
        }
        if self.overflowed {
            self.overflowed = false;
            self.wire.clear();
            return Some(Err(DecodeError::TooLong));
        }
        if self.wire.is_empty() {
            return None;
        }
        let result = self.finish();
        self.wire.clear();
        Some(result)
    }

    /// Feeds a slice, calling `on_frame` for each frame or error it completes.
    pub fn feed(&mut self, bytes: &[u8], mut on_frame: impl FnMut(Result<Frame, DecodeError>)) {
        for &b in bytes {
            if let Some(r) = self.push(b) {
                on_frame(r);
            }
        }
    }

    /// Bytes of an unfinished frame held so far.
    pub fn pending(&self) -> usize {
        self.wire.len()
    }

    fn finish(&mut self) -> Result<Frame, DecodeError> {
        self.raw.clear();
        cobs_decode(&self.wire, &mut self.raw).ok_or(DecodeError::Cobs)?;
        let raw = &self.raw;
        if raw.len() < HEADER_LEN + CRC_LEN {
            return Err(DecodeError::TooShort(raw.len()));
        }
        let declared = le16(&raw[3..]) as usize;
        let got = raw.len() - HEADER_LEN - CRC_LEN;
        if declared != got {
            return Err(DecodeError::Length { declared, got });
        }
        let body = &raw[..raw.len() - CRC_LEN];
        let crc_got = le16(&raw[raw.len() - CRC_LEN..]);
        let computed = CRC16.checksum(body);
        if crc_got != computed {
            return Err(DecodeError::Crc {
                got: crc_got,
                computed,
            });
        }
        let message = Message::parse_payload(raw[0], &body[HEADER_LEN..])?;
        Ok(Frame {
            seq: le16(&raw[1..]),
            message,
        })
    }
}

/// Splits one result into NODES chunks of at most [`NODES_PER_CHUNK`] nodes, in order. An
/// empty result is one chunk with no nodes, so the controller learns that nothing was found.
pub fn split_result(frame: u64, timestamp_us: u64, nodes: &[WireNode]) -> Vec<NodesChunk> {
    let count = nodes.len().div_ceil(NODES_PER_CHUNK).max(1);
    // More than 65535 chunks (5 million nodes) cannot be numbered; no camera frame has that many.
    let count = count.min(u16::MAX as usize);
    (0..count)
        .map(|i| {
            let start = (i * NODES_PER_CHUNK).min(nodes.len());
            let end = (start + NODES_PER_CHUNK).min(nodes.len());
            NodesChunk {
                frame,
                timestamp_us,
                total: nodes.len().min(u32::MAX as usize) as u32,
                index: i as u16,
                count: count as u16,
                nodes: nodes[start..end].to_vec(),
            }
        })
        .collect()
}

/// Puts NODES chunks back together into whole results. Chunks must arrive in order (the daemon
/// sends the next only after the previous was acknowledged); a repeated chunk of the result
/// being assembled is ignored and a chunk of a new frame abandons an unfinished older one.
/// Repeats of a result's last chunk are recognised by sequence number, one level up.
#[derive(Debug, Default)]
pub struct Reassembler {
    current: Option<NodesChunk>,
    next_index: u16,
    /// Results abandoned because a chunk of another frame arrived before they were complete.
    pub abandoned: u64,
}

/// What became of one chunk given to the [`Reassembler`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Assembled {
    /// The chunk was taken; the result is not complete yet.
    Partial,
    /// The chunk was a repeat of one already taken (its ACK was lost); nothing new.
    Duplicate,
    /// The chunk completed a result: all its nodes, in order.
    Complete(NodesChunk),
    /// The chunk does not follow on from what came before (a chunk was skipped); dropped.
    OutOfOrder,
}

impl Reassembler {
    pub fn new() -> Reassembler {
        Reassembler::default()
    }

    /// Takes one chunk.
    pub fn add(&mut self, chunk: NodesChunk) -> Assembled {
        if let Some(cur) = &self.current {
            if cur.frame == chunk.frame {
                if chunk.index < self.next_index {
                    return Assembled::Duplicate;
                }
                if chunk.index != self.next_index || chunk.count != cur.count {
                    return Assembled::OutOfOrder;
                }
            } else {
                self.abandoned += 1;
                self.current = None;
            }
        }
        if self.current.is_none() {
            if chunk.index != 0 {
                return Assembled::OutOfOrder;
            }
            self.next_index = 1;
            if chunk.count == 1 {
                return Assembled::Complete(chunk);
            }
            self.current = Some(chunk);
            return Assembled::Partial;
        }
        let cur = self.current.as_mut().expect("checked above");
        cur.nodes.extend_from_slice(&chunk.nodes);
        self.next_index += 1;
        if self.next_index == cur.count {
            let done = self.current.take().expect("checked above");
            return Assembled::Complete(done);
        }
        Assembled::Partial
    }

    /// Forgets a half-assembled result (after HELLO: the daemon restarted or reconnected and
    /// sends its latest result again from the first chunk).
    pub fn reset(&mut self) {
        self.current = None;
        self.next_index = 0;
    }
}

/// Lower-case hex with a space between bytes, as in `docs/protocol.md`.
pub fn hex(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() * 3);
    for (i, b) in bytes.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        s.push_str(&format!("{b:02x}"));
    }
    s
}

impl fmt::Display for Message {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Message::Hello {
                protocol,
                unit_um,
                daemon_version,
            } => write!(
                f,
                "HELLO protocol {protocol} unit {unit_um} um daemon {daemon_version}"
            ),
            Message::Nodes(c) => write!(
                f,
                "NODES frame {} t {} us chunk {}/{} nodes {} of {}",
                c.frame,
                c.timestamp_us,
                c.index + 1,
                c.count,
                c.nodes.len(),
                c.total
            ),
            Message::Status(s) => write!(
                f,
                "STATUS in {:.2} fps out {:.2} fps drops {} superseded {} camera {:?} mode {:?}",
                s.fps_in_centi as f64 / 100.0,
                s.fps_out_centi as f64 / 100.0,
                s.drops,
                s.superseded,
                s.camera,
                s.mode
            ),
            Message::Error { code, text } => write!(f, "ERROR {code}: {text}"),
            Message::Pong { token } => write!(f, "PONG {token}"),
            Message::Ack { seq } => write!(f, "ACK {seq}"),
            Message::Nak { seq } => write!(f, "NAK {seq}"),
            Message::Request => write!(f, "REQUEST"),
            Message::Mode(m) => write!(f, "MODE {m:?}"),
            Message::Ping { token } => write!(f, "PING {token}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
    }

    #[test]
    fn cobs_known_vectors() {
        // Vectors from the COBS paper / Wikipedia table.
        let cases: [(&[u8], &[u8]); 4] = [
            (&[0x00], &[0x01, 0x01]),
            (&[0x00, 0x00], &[0x01, 0x01, 0x01]),
            (&[0x11, 0x22, 0x00, 0x33], &[0x03, 0x11, 0x22, 0x02, 0x33]),
            (&[0x11, 0x00, 0x00, 0x00], &[0x02, 0x11, 0x01, 0x01, 0x01]),
        ];
        for (plain, coded) in cases {
            let mut out = Vec::new();
            cobs_encode(plain, &mut out);
            assert_eq!(out, coded);
            let mut back = Vec::new();
            cobs_decode(coded, &mut back).unwrap();
            assert_eq!(back, plain);
        }
    }

    #[test]
    fn cobs_long_runs_round_trip() {
        for len in [253usize, 254, 255, 508, 509, 1031] {
            let plain: Vec<u8> = (0..len).map(|i| (i % 255 + 1) as u8).collect();
            let mut out = Vec::new();
            cobs_encode(&plain, &mut out);
            assert!(!out.contains(&0));
            let mut back = Vec::new();
            cobs_decode(&out, &mut back).unwrap();
            assert_eq!(back, plain, "len {len}");
        }
    }

    #[test]
    fn full_chunk_fits_the_wire_limit() {
        let nodes = vec![
            WireNode {
                id: u32::MAX,
                x: -1,
                y: i32::MAX,
                degree: 3
            };
            NODES_PER_CHUNK
        ];
        let msg = Message::Nodes(split_result(7, 9, &nodes).remove(0));
        let wire = encode(1, &msg).unwrap();
        assert!(wire.len() <= MAX_WIRE_FRAME, "{}", wire.len());
        let mut d = Decoder::new();
        let mut got = Vec::new();
        d.feed(&wire, |r| got.push(r.unwrap()));
        assert_eq!(
            got,
            vec![Frame {
                seq: 1,
                message: msg
            }]
        );
    }

    #[test]
    fn single_flipped_bit_is_caught() {
        let wire = encode(
            3,
            &Message::Error {
                code: 1,
                text: "camera gone".into(),
            },
        )
        .unwrap();
        for i in 0..wire.len() - 1 {
            for bit in 0..8 {
                let mut bad = wire.clone();
                bad[i] ^= 1 << bit;
                let mut d = Decoder::new();
                let mut frames = Vec::new();
                d.feed(&bad, |r| frames.push(r));
                d.feed(&[0], |r| frames.push(r));
                assert!(
                    frames.iter().all(|r| r.is_err()),
                    "flip at byte {i} bit {bit} accepted"
                );
            }
        }
    }

    #[test]
    fn reassembles_chunks_and_ignores_repeats() {
        let nodes: Vec<WireNode> = (0..200)
            .map(|i| WireNode {
                id: i,
                x: i as i32 * 10,
                y: -(i as i32),
                degree: 3,
            })
            .collect();
        let chunks = split_result(42, 1000, &nodes);
        assert_eq!(chunks.len(), 200usize.div_ceil(NODES_PER_CHUNK));
        let mut r = Reassembler::new();
        assert_eq!(r.add(chunks[0].clone()), Assembled::Partial);
        assert_eq!(r.add(chunks[0].clone()), Assembled::Duplicate);
        assert_eq!(r.add(chunks[2].clone()), Assembled::OutOfOrder);
        assert_eq!(r.add(chunks[1].clone()), Assembled::Partial);
        match r.add(chunks[2].clone()) {
            Assembled::Complete(done) => {
                assert_eq!(done.nodes, nodes);
                assert_eq!(done.frame, 42);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(r.add(chunks[2].clone()), Assembled::OutOfOrder);
        assert!(matches!(r.add(chunks[0].clone()), Assembled::Partial));
        assert_eq!(r.abandoned, 0);
        let other = split_result(43, 1001, &nodes[..1]);
        assert!(matches!(r.add(other[0].clone()), Assembled::Complete(_)));
        assert_eq!(r.abandoned, 1);
    }

    #[test]
    fn empty_result_is_one_chunk() {
        let chunks = split_result(5, 6, &[]);
        assert_eq!(chunks.len(), 1);
        assert_eq!((chunks[0].count, chunks[0].total), (1, 0));
    }

    #[test]
    fn fixed_point_rounds_to_hundredths() {
        let n = WireNode::from_mm(1, 12.345_1, -0.004, 3);
        assert_eq!((n.x, n.y), (1235, 0));
        let n = WireNode::from_mm(1, f64::NAN, 1e30, 3);
        assert_eq!((n.x, n.y), (0, i32::MAX));
    }
}
