//! The serial protocol between the daemon and the cutting controller, version 2: the message
//! types and their byte layout, COBS framing with a 0x00 delimiter and CRC-16/CCITT-FALSE, and
//! the streaming decoder that resynchronises after garbage. What a MAP chunk carries (the
//! block map, whole or as a change) is encoded by [`crate::link::mapwire`].
//! `docs/protocol.md` is the normative description; its hex examples are checked against this
//! encoder by `tests/serial_protocol_doc.rs`.
//!
//! Frame before COBS (all integers little-endian):
//!
//! ```text
//! type u8 | seq u16 | len u16 | payload[len] | crc u16 (CRC-16/CCITT-FALSE of everything before)
//! ```

use std::fmt;

/// Protocol version carried in HELLO.
pub const VERSION: u8 = 2;
/// Size of one coordinate step in micrometres: coordinates are hundredths of a millimetre.
pub const UNIT_UM: u16 = 10;
/// Largest payload of one frame. Small enough for a controller with a few KB of RAM and short
/// enough that a corrupted frame costs under 0.1 s to resend at 115200 baud.
pub const MAX_PAYLOAD: usize = 1024;
const HEADER_LEN: usize = 5;
const CRC_LEN: usize = 2;
/// Largest frame before COBS: header, payload, CRC.
pub const MAX_RAW_FRAME: usize = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
/// Largest frame on the wire: COBS adds one code byte per started 254 bytes, then the 0x00
/// delimiter (1031 + 5 + 1 = 1037).
pub const MAX_WIRE_FRAME: usize = MAX_RAW_FRAME + MAX_RAW_FRAME.div_ceil(254) + 1;
/// Bytes of the MAP payload before its data.
pub const CHUNK_HEADER_LEN: usize = 24;
/// Most body bytes one MAP frame carries.
pub const MAX_CHUNK_DATA: usize = MAX_PAYLOAD - CHUNK_HEADER_LEN;

/// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, xorout 0; check value of
/// "123456789" is 0x29B1). The `crc` catalogue calls it CRC-16/IBM-3740.
pub const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);
/// CRC-32 of a whole map body (the one of zlib and Ethernet; "123456789" gives 0xCBF43926):
/// the frame CRC lets one damaged frame in 65536 through, and a map must never be corrupted.
pub const CRC32: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// Message type codes (the first byte of a frame).
pub mod kind {
    pub const HELLO: u8 = 0x01;
    pub const STATUS: u8 = 0x04;
    pub const ERROR: u8 = 0x05;
    pub const PONG: u8 = 0x06;
    pub const MAP: u8 = 0x07;
    pub const ACK: u8 = 0x10;
    pub const NAK: u8 = 0x11;
    pub const REQUEST: u8 = 0x12;
    pub const MODE: u8 = 0x13;
    pub const PING: u8 = 0x14;
    pub const HEIGHT: u8 = 0x15;
}

/// How the daemon sends the map: every new version as it is published, or the whole map
/// only on REQUEST.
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
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum CameraState {
    #[default]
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

/// Converts millimetres to the wire's fixed point (hundredths of a millimetre), rounding half
/// away from zero. Values beyond the i32 range saturate and NaN becomes 0 (Rust's `as`), so a
/// wild calibration shows up as a wild coordinate, never as a panic.
pub fn to_units(mm: f64) -> i32 {
    (mm * 100.0).round() as i32
}

/// The inverse of [`to_units`].
pub fn to_mm(units: i32) -> f64 {
    units as f64 / 100.0
}

/// One MAP frame: bytes `offset .. offset + data.len()` of the body of one transfer. A
/// transfer is the whole map (`base` 0) or the change that turns version `base` of map
/// `map_id` into `version`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MapChunk {
    pub map_id: u32,
    pub version: u32,
    /// 0: the body is the whole map; otherwise the version the change applies to.
    pub base: u32,
    pub body_len: u32,
    /// CRC-32 ([`CRC32`]) of the whole body.
    pub body_crc: u32,
    pub offset: u32,
    pub data: Vec<u8>,
}

impl MapChunk {
    /// Whether two chunks belong to the same transfer.
    pub fn same_transfer(&self, other: &MapChunk) -> bool {
        (
            self.map_id,
            self.version,
            self.base,
            self.body_len,
            self.body_crc,
        ) == (
            other.map_id,
            other.version,
            other.base,
            other.body_len,
            other.body_crc,
        )
    }
}

/// The daemon's heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    /// Frames per second in from the camera over the last statistics interval, ×100.
    pub fps_in_centi: u32,
    /// Results per second out of the pipeline (detection rate, not line rate), ×100.
    pub fps_out_centi: u32,
    /// Frames the pipeline dropped because detection could not keep up.
    pub drops: u32,
    /// Frames whose detection was of low confidence (they never change the map).
    pub low_confidence: u32,
    /// The newest published map (0, 0: none yet).
    pub map_id: u32,
    pub version: u32,
    /// Map versions the controller acknowledged whole (as a change or as the whole map).
    pub delivered: u32,
    /// Map versions the controller never got on their own because a later one replaced them.
    pub skipped: u32,
    /// Block height in use for pixel → millimetre mapping, in µm.
    pub block_height_um: i32,
    pub camera: CameraState,
    pub mode: Mode,
}

/// Bytes of the STATUS payload.
pub const STATUS_LEN: usize = 38;

/// Every message of protocol version 2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Message {
    /// Daemon → controller, first frame after the port opens.
    Hello {
        protocol: u8,
        unit_um: u16,
        daemon_version: String,
    },
    /// Daemon → controller: one chunk of the block map, whole or as a change.
    Map(MapChunk),
    /// Daemon → controller heartbeat; not acknowledged.
    Status(Status),
    /// Daemon → controller: something the operator should know.
    Error { code: u16, text: String },
    /// Daemon → controller: answer to PING with its token; not acknowledged.
    Pong { token: u32 },
    /// Either direction: frame `seq` arrived intact.
    Ack { seq: u16 },
    /// Controller → daemon: a frame arrived damaged; `seq` is the last intact one (65535
    /// before any).
    Nak { seq: u16 },
    /// Controller → daemon: send the whole map now.
    Request,
    /// Controller → daemon: switch between streaming and on-request.
    Mode(Mode),
    /// Controller → daemon: answered by PONG.
    Ping { token: u32 },
    /// Controller → daemon: the block now on the table is this high (µm above the table).
    Height { height_um: i32 },
}

/// ERROR codes.
pub mod error_code {
    /// The camera failed; the text says how.
    pub const CAMERA: u16 = 1;
    /// Anything else.
    pub const INTERNAL: u16 = 2;
    /// A request of the controller that the daemon refuses (a HEIGHT out of range).
    pub const REFUSED: u16 = 3;
}

impl Message {
    /// The type code of this message.
    pub fn kind(&self) -> u8 {
        match self {
            Message::Hello { .. } => kind::HELLO,
            Message::Map(_) => kind::MAP,
            Message::Status(_) => kind::STATUS,
            Message::Error { .. } => kind::ERROR,
            Message::Pong { .. } => kind::PONG,
            Message::Ack { .. } => kind::ACK,
            Message::Nak { .. } => kind::NAK,
            Message::Request => kind::REQUEST,
            Message::Mode(_) => kind::MODE,
            Message::Ping { .. } => kind::PING,
            Message::Height { .. } => kind::HEIGHT,
        }
    }

    /// Whether the receiver answers this message with ACK (HELLO, MAP, ERROR from the daemon;
    /// REQUEST, MODE, HEIGHT from the controller).
    pub fn needs_ack(&self) -> bool {
        self.from_daemon_reliable() || self.from_controller_reliable()
    }

    /// The reliable messages the daemon sends: what a controller ACKs.
    pub fn from_daemon_reliable(&self) -> bool {
        matches!(
            self,
            Message::Hello { .. } | Message::Map(_) | Message::Error { .. }
        )
    }

    /// The reliable messages the controller sends: what the daemon ACKs.
    pub fn from_controller_reliable(&self) -> bool {
        matches!(
            self,
            Message::Request | Message::Mode(_) | Message::Height { .. }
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
            Message::Map(c) => {
                if c.data.len() > MAX_CHUNK_DATA {
                    return Err(EncodeError::ChunkTooLong(c.data.len()));
                }
                for v in [
                    c.map_id, c.version, c.base, c.body_len, c.body_crc, c.offset,
                ] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
                out.extend_from_slice(&c.data);
            }
            Message::Status(s) => {
                for v in [
                    s.fps_in_centi,
                    s.fps_out_centi,
                    s.drops,
                    s.low_confidence,
                    s.map_id,
                    s.version,
                    s.delivered,
                    s.skipped,
                ] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
                out.extend_from_slice(&s.block_height_um.to_le_bytes());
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
            Message::Height { height_um } => out.extend_from_slice(&height_um.to_le_bytes()),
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
            kind::MAP => {
                if p.len() <= CHUNK_HEADER_LEN {
                    return Err(bad("MAP without data"));
                }
                let c = MapChunk {
                    map_id: le32(p),
                    version: le32(&p[4..]),
                    base: le32(&p[8..]),
                    body_len: le32(&p[12..]),
                    body_crc: le32(&p[16..]),
                    offset: le32(&p[20..]),
                    data: p[CHUNK_HEADER_LEN..].to_vec(),
                };
                if c.version == 0 || c.base >= c.version {
                    return Err(bad("MAP version 0 or base not below version"));
                }
                if c.offset as u64 + c.data.len() as u64 > c.body_len as u64 {
                    return Err(bad("MAP data runs past the body length"));
                }
                Message::Map(c)
            }
            kind::STATUS => {
                exact(STATUS_LEN)?;
                Message::Status(Status {
                    fps_in_centi: le32(p),
                    fps_out_centi: le32(&p[4..]),
                    drops: le32(&p[8..]),
                    low_confidence: le32(&p[12..]),
                    map_id: le32(&p[16..]),
                    version: le32(&p[20..]),
                    delivered: le32(&p[24..]),
                    skipped: le32(&p[28..]),
                    block_height_um: le32(&p[32..]) as i32,
                    camera: CameraState::from_code(p[36]),
                    mode: Mode::from_code(p[37]).ok_or(bad("unknown mode"))?,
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
            kind::HEIGHT => {
                exact(4)?;
                Message::Height {
                    height_um: le32(p) as i32,
                }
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

/// A decoded frame: the sender's sequence number and the message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub seq: u16,
    pub message: Message,
}

/// A message that cannot be put into one frame.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("{0} data bytes do not fit in one MAP frame (at most {max})", max = MAX_CHUNK_DATA)]
    ChunkTooLong(usize),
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
    #[error("length field says {declared} payload bytes, frame has {got} (at most {max})", max = MAX_PAYLOAD)]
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
        if declared != got || declared > MAX_PAYLOAD {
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
            Message::Map(c) => write!(
                f,
                "MAP {} {} v{}{} bytes {}..{} of {}",
                c.map_id,
                if c.base == 0 { "whole" } else { "change" },
                c.version,
                if c.base == 0 {
                    String::new()
                } else {
                    format!(" from v{}", c.base)
                },
                c.offset,
                c.offset as usize + c.data.len(),
                c.body_len
            ),
            Message::Status(s) => write!(
                f,
                "STATUS in {:.2} fps out {:.2} fps drops {} low-confidence {} map {} v{} delivered {} skipped {} height {:.3} mm camera {:?} mode {:?}",
                s.fps_in_centi as f64 / 100.0,
                s.fps_out_centi as f64 / 100.0,
                s.drops,
                s.low_confidence,
                s.map_id,
                s.version,
                s.delivered,
                s.skipped,
                s.block_height_um as f64 / 1000.0,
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
            Message::Height { height_um } => {
                write!(f, "HEIGHT {:.3} mm", *height_um as f64 / 1000.0)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_values() {
        assert_eq!(CRC16.checksum(b"123456789"), 0x29B1);
        assert_eq!(CRC32.checksum(b"123456789"), 0xCBF4_3926);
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

    /// A group of 255 ends the data without an implied zero; a trailing group after it is
    /// still data (the case an independent implementation asked about).
    #[test]
    fn cobs_group_after_a_full_group() {
        let plain: Vec<u8> = (0..256).map(|i| (i % 255 + 1) as u8).collect();
        let mut out = Vec::new();
        cobs_encode(&plain, &mut out);
        assert_eq!((out[0], out[255]), (0xFF, 3));
        let mut back = Vec::new();
        cobs_decode(&out, &mut back).unwrap();
        assert_eq!(back, plain);
    }

    #[test]
    fn largest_frame_is_max_wire_frame_long() {
        // All-0xFF data: no zero anywhere, so COBS needs a code byte per 254 bytes.
        let chunk = MapChunk {
            map_id: u32::MAX,
            version: u32::MAX,
            base: u32::MAX - 1,
            body_len: u32::MAX,
            body_crc: u32::MAX,
            offset: u32::MAX - MAX_CHUNK_DATA as u32,
            data: vec![0xFF; MAX_CHUNK_DATA],
        };
        let msg = Message::Map(chunk);
        let mut enc = Encoder::new();
        let mut wire = Vec::new();
        enc.encode(0xFFFF, &msg, &mut wire).unwrap();
        assert_eq!(enc.last_raw().len(), MAX_RAW_FRAME);
        assert!(wire.len() <= MAX_WIRE_FRAME, "{}", wire.len());
        let mut d = Decoder::new();
        let mut got = Vec::new();
        d.feed(&wire, |r| got.push(r.unwrap()));
        assert_eq!(got[0].message, msg);
        let too_long = Message::Map(MapChunk {
            data: vec![1; MAX_CHUNK_DATA + 1],
            offset: 0,
            ..match msg {
                Message::Map(c) => c,
                _ => unreachable!(),
            }
        });
        assert!(encode(0, &too_long).is_err());
    }

    #[test]
    fn length_over_the_payload_limit_is_damaged() {
        // A frame claiming and carrying 1025 payload bytes: CRC right, length not allowed.
        let mut raw = vec![kind::ERROR, 0, 0];
        raw.extend_from_slice(&((MAX_PAYLOAD + 1) as u16).to_le_bytes());
        raw.extend(std::iter::repeat_n(b'x', MAX_PAYLOAD + 1));
        let crc = CRC16.checksum(&raw);
        raw.extend_from_slice(&crc.to_le_bytes());
        let mut wire = Vec::new();
        cobs_encode(&raw, &mut wire);
        // Within what the decoder holds, so it is the length rule that refuses it.
        assert!(wire.len() <= MAX_WIRE_FRAME);
        wire.push(0);
        let mut got = Vec::new();
        Decoder::new().feed(&wire, |r| got.push(r));
        assert!(
            matches!(got[..], [Err(DecodeError::Length { .. })]),
            "{got:?}"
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
    fn malformed_map_chunks_are_refused() {
        let good = MapChunk {
            map_id: 1,
            version: 2,
            base: 1,
            body_len: 10,
            body_crc: 0,
            offset: 5,
            data: vec![1; 5],
        };
        assert!(encode(0, &Message::Map(good.clone())).is_ok());
        let cases = [
            MapChunk {
                version: 0,
                base: 0,
                ..good.clone()
            },
            MapChunk {
                base: 2,
                ..good.clone()
            },
            MapChunk {
                offset: 6,
                ..good.clone()
            },
            MapChunk {
                data: vec![],
                ..good.clone()
            },
        ];
        for c in cases {
            let wire = encode(0, &Message::Map(c.clone())).unwrap();
            let mut got = Vec::new();
            Decoder::new().feed(&wire, |r| got.push(r));
            assert!(
                matches!(got[..], [Err(DecodeError::BadPayload { .. })]),
                "{c:?}: {got:?}"
            );
        }
    }

    #[test]
    fn fixed_point_rounds_half_away_from_zero() {
        assert_eq!(to_units(12.345_1), 1235);
        assert_eq!(to_units(-0.004), 0);
        assert_eq!(to_units(0.005), 1);
        assert_eq!(to_units(-0.015), -2);
        assert_eq!((to_units(f64::NAN), to_units(1e30)), (0, i32::MAX));
    }
}
