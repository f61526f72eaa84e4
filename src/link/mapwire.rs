//! The block map as it travels in MAP chunks (protocol version 2): the map in wire units
//! ([`WireMap`]), the change between two versions ([`WireChange`]), their compact body
//! encoding, and the two ends of a transfer: [`Transfer`] cuts a body into chunks of any size
//! at any offset, [`MapReceiver`] (the controller's side) puts them together, checks the
//! body's CRC-32 and applies it, or says why the whole map must be asked for.
//!
//! # Body encoding
//!
//! Unsigned integers are LEB128 varints (7 bits a byte, low bits first, high bit set on all
//! but the last byte); signed ones are zigzag-mapped first (0, -1, 1, -2 … → 0, 1, 2, 3 …).
//! Lists are sorted (nodes by id, walls by `(a, b)`, `a < b`) and each entry is coded against
//! the one before it in its list, starting from id −1, position (0, 0) and wall (0, 0):
//!
//! * node: `varint(gap << 3 | d)`, where `gap = id − previous id − 1` and `d` the degree when
//!   below 7 (7: a `varint(degree)` follows), then `zigzag(x − previous x)`,
//!   `zigzag(y − previous y)` in hundredths of a millimetre;
//! * wall: `varint(a − previous a)`, `varint(b − a − 1)`;
//! * removed node id: `varint(gap)` as for nodes.
//!
//! Whole map: `varint(nodes) varint(walls)`, the nodes, the walls. Change: the five counts
//! (added nodes, moved nodes, removed nodes, added walls, removed walls), then the five lists
//! in that order. A map whose ids follow its rows (as the detector numbers them) costs 1 byte
//! of id and 2 + 2 of position per node and 2 bytes per wall; the worst case is 17 bytes a
//! node (5 + 2 + 5 + 5) and 10 a wall.

use crate::link::protocol::{self, MapChunk, CRC32, MAX_CHUNK_DATA};
use crate::map::MapSnapshot;
use std::collections::BTreeMap;
use std::fmt;

/// A node in wire units: position in hundredths of a millimetre.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct WireNode {
    pub id: u32,
    pub x: i32,
    pub y: i32,
    pub degree: u8,
}

impl WireNode {
    pub fn x_mm(&self) -> f64 {
        protocol::to_mm(self.x)
    }

    pub fn y_mm(&self) -> f64 {
        protocol::to_mm(self.y)
    }
}

/// A wall between node ids `a < b`.
pub type WireWall = (u32, u32);

/// One version of the block map as the controller keeps it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WireMap {
    pub map_id: u32,
    pub version: u32,
    /// Sorted by id.
    pub nodes: Vec<WireNode>,
    /// Sorted, `a < b`.
    pub walls: Vec<WireWall>,
}

impl WireMap {
    /// The wire form of a published map version: millimetres rounded to 0.01 mm. The
    /// snapshot promises sorted nodes and walls; sorting again costs little and means a
    /// broken promise can never keep a map off the line.
    pub fn from_snapshot(s: &MapSnapshot) -> WireMap {
        let mut nodes: Vec<WireNode> = s
            .nodes
            .iter()
            .map(|n| WireNode {
                id: n.id,
                x: protocol::to_units(n.x_mm),
                y: protocol::to_units(n.y_mm),
                degree: n.degree,
            })
            .collect();
        nodes.sort_unstable_by_key(|n| n.id);
        nodes.dedup_by_key(|n| n.id);
        let mut walls: Vec<WireWall> = s
            .walls
            .iter()
            .filter(|w| w.a != w.b)
            .map(|w| (w.a.min(w.b), w.a.max(w.b)))
            .collect();
        walls.sort_unstable();
        walls.dedup();
        WireMap {
            map_id: s.map_id,
            version: s.version,
            nodes,
            walls,
        }
    }

    /// The `controller-sim --json` line:
    /// `{"map":N,"version":N,"nodes":[{"id","x_mm","y_mm","degree"}],"walls":[{"a","b"}]}`.
    pub fn to_json(&self) -> String {
        let nodes: Vec<serde_json::Value> = self
            .nodes
            .iter()
            .map(|n| {
                serde_json::json!({"id": n.id, "x_mm": n.x_mm(), "y_mm": n.y_mm(), "degree": n.degree})
            })
            .collect();
        let walls: Vec<serde_json::Value> = self
            .walls
            .iter()
            .map(|&(a, b)| serde_json::json!({"a": a, "b": b}))
            .collect();
        serde_json::json!({"map": self.map_id, "version": self.version, "nodes": nodes, "walls": walls})
            .to_string()
    }
}

/// What turns one version of a map into a later one. Moved nodes are those whose position or
/// degree changed (on the wire, after rounding to 0.01 mm).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct WireChange {
    pub added_nodes: Vec<WireNode>,
    pub moved_nodes: Vec<WireNode>,
    pub removed_nodes: Vec<u32>,
    pub added_walls: Vec<WireWall>,
    pub removed_walls: Vec<WireWall>,
}

impl WireChange {
    /// The change from `from` to `to` (both sorted as [`WireMap`] requires).
    pub fn between(from: &WireMap, to: &WireMap) -> WireChange {
        let mut c = WireChange::default();
        let (mut i, mut j) = (0, 0);
        while i < from.nodes.len() || j < to.nodes.len() {
            match (from.nodes.get(i), to.nodes.get(j)) {
                (Some(a), Some(b)) if a.id == b.id => {
                    if a != b {
                        c.moved_nodes.push(*b);
                    }
                    i += 1;
                    j += 1;
                }
                (Some(a), Some(b)) if a.id < b.id => {
                    c.removed_nodes.push(a.id);
                    i += 1;
                }
                (Some(a), None) => {
                    c.removed_nodes.push(a.id);
                    i += 1;
                }
                (_, Some(b)) => {
                    c.added_nodes.push(*b);
                    j += 1;
                }
                (None, None) => unreachable!("loop condition"),
            }
        }
        let (mut i, mut j) = (0, 0);
        while i < from.walls.len() || j < to.walls.len() {
            match (from.walls.get(i), to.walls.get(j)) {
                (Some(a), Some(b)) if a == b => {
                    i += 1;
                    j += 1;
                }
                (Some(a), Some(b)) if a < b => {
                    c.removed_walls.push(*a);
                    i += 1;
                }
                (Some(a), None) => {
                    c.removed_walls.push(*a);
                    i += 1;
                }
                (_, Some(b)) => {
                    c.added_walls.push(*b);
                    j += 1;
                }
                (None, None) => unreachable!("loop condition"),
            }
        }
        c
    }

    /// Applies the change to `map`, strictly: an added node or wall must be new, a moved or
    /// removed one must exist. On an error `map` is left as it was.
    pub fn apply(&self, map: &mut WireMap) -> Result<(), BodyError> {
        let mut nodes: BTreeMap<u32, WireNode> = map.nodes.iter().map(|n| (n.id, *n)).collect();
        for n in &self.added_nodes {
            if nodes.insert(n.id, *n).is_some() {
                return Err(BodyError::Apply("added node exists already"));
            }
        }
        for n in &self.moved_nodes {
            match nodes.get_mut(&n.id) {
                Some(old) => *old = *n,
                None => return Err(BodyError::Apply("moved node does not exist")),
            }
        }
        for id in &self.removed_nodes {
            if nodes.remove(id).is_none() {
                return Err(BodyError::Apply("removed node does not exist"));
            }
        }
        let mut walls: std::collections::BTreeSet<WireWall> = map.walls.iter().copied().collect();
        for w in &self.added_walls {
            if !walls.insert(*w) {
                return Err(BodyError::Apply("added wall exists already"));
            }
        }
        for w in &self.removed_walls {
            if !walls.remove(w) {
                return Err(BodyError::Apply("removed wall does not exist"));
            }
        }
        map.nodes = nodes.into_values().collect();
        map.walls = walls.into_iter().collect();
        Ok(())
    }

    /// Entries in the change (0: nothing changed).
    pub fn len(&self) -> usize {
        self.added_nodes.len()
            + self.moved_nodes.len()
            + self.removed_nodes.len()
            + self.added_walls.len()
            + self.removed_walls.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Why a body cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BodyError {
    #[error("body ends inside a value")]
    Truncated,
    #[error("varint longer than its type")]
    Overlong,
    #[error("{0}")]
    Malformed(&'static str),
    #[error("change does not apply: {0}")]
    Apply(&'static str),
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v as u8 | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(v: u64) -> i64 {
    (v >> 1) as i64 ^ -((v & 1) as i64)
}

fn encode_nodes(out: &mut Vec<u8>, nodes: &[WireNode]) {
    let (mut prev_id, mut px, mut py) = (-1i64, 0i64, 0i64);
    for n in nodes {
        let gap = (n.id as i64 - prev_id - 1) as u64;
        let d = n.degree.min(7) as u64;
        put_varint(out, gap << 3 | d);
        if d == 7 {
            put_varint(out, n.degree as u64);
        }
        put_varint(out, zigzag(n.x as i64 - px));
        put_varint(out, zigzag(n.y as i64 - py));
        (prev_id, px, py) = (n.id as i64, n.x as i64, n.y as i64);
    }
}

fn encode_ids(out: &mut Vec<u8>, ids: &[u32]) {
    let mut prev = -1i64;
    for &id in ids {
        put_varint(out, (id as i64 - prev - 1) as u64);
        prev = id as i64;
    }
}

fn encode_walls(out: &mut Vec<u8>, walls: &[WireWall]) {
    let mut prev_a = 0u32;
    for &(a, b) in walls {
        put_varint(out, (a - prev_a) as u64);
        put_varint(out, (b - a - 1) as u64);
        prev_a = a;
    }
}

/// The body of a whole-map transfer. Nodes must be sorted by id and walls sorted with
/// `a < b`, as [`WireMap`] requires; anything else is refused (the map's contract broken).
pub fn encode_map(map: &WireMap) -> Result<Vec<u8>, BodyError> {
    check_sorted(&map.nodes, &map.walls)?;
    let mut out = Vec::with_capacity(map.nodes.len() * 6 + map.walls.len() * 3 + 8);
    put_varint(&mut out, map.nodes.len() as u64);
    put_varint(&mut out, map.walls.len() as u64);
    encode_nodes(&mut out, &map.nodes);
    encode_walls(&mut out, &map.walls);
    Ok(out)
}

/// The body of a change transfer.
pub fn encode_change(c: &WireChange) -> Result<Vec<u8>, BodyError> {
    check_sorted(&c.added_nodes, &c.added_walls)?;
    check_sorted(&c.moved_nodes, &c.removed_walls)?;
    if c.removed_nodes.windows(2).any(|w| w[0] >= w[1]) {
        return Err(BodyError::Malformed("removed node ids not ascending"));
    }
    let mut out = Vec::with_capacity(c.len() * 6 + 8);
    for n in [
        c.added_nodes.len(),
        c.moved_nodes.len(),
        c.removed_nodes.len(),
        c.added_walls.len(),
        c.removed_walls.len(),
    ] {
        put_varint(&mut out, n as u64);
    }
    encode_nodes(&mut out, &c.added_nodes);
    encode_nodes(&mut out, &c.moved_nodes);
    encode_ids(&mut out, &c.removed_nodes);
    encode_walls(&mut out, &c.added_walls);
    encode_walls(&mut out, &c.removed_walls);
    Ok(out)
}

fn check_sorted(nodes: &[WireNode], walls: &[WireWall]) -> Result<(), BodyError> {
    if nodes.windows(2).any(|w| w[0].id >= w[1].id) {
        return Err(BodyError::Malformed("node ids not ascending"));
    }
    if walls.iter().any(|&(a, b)| a >= b) || walls.windows(2).any(|w| w[0] >= w[1]) {
        return Err(BodyError::Malformed("walls not sorted pairs with a < b"));
    }
    Ok(())
}

/// Reads a body back, never trusting a count further than the bytes that remain.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn varint(&mut self, bits: u32) -> Result<u64, BodyError> {
        let mut v = 0u64;
        let mut shift = 0;
        loop {
            let &b = self.bytes.get(self.at).ok_or(BodyError::Truncated)?;
            self.at += 1;
            if shift >= bits || (shift > 0 && ((b & 0x7F) as u64) >> (bits - shift).min(63) != 0) {
                return Err(BodyError::Overlong);
            }
            v |= ((b & 0x7F) as u64) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
            shift += 7;
        }
    }

    /// A count of entries at least `min_bytes` long each, checked against what remains.
    fn count(&mut self, min_bytes: usize) -> Result<usize, BodyError> {
        let n = self.varint(32)? as usize;
        if n.saturating_mul(min_bytes) > self.bytes.len() - self.at {
            return Err(BodyError::Malformed("count larger than the body"));
        }
        Ok(n)
    }

    fn nodes(&mut self, n: usize) -> Result<Vec<WireNode>, BodyError> {
        let mut out = Vec::with_capacity(n);
        let (mut prev_id, mut px, mut py) = (-1i64, 0i64, 0i64);
        for _ in 0..n {
            let head = self.varint(35)?;
            let id = prev_id + 1 + (head >> 3) as i64;
            let degree = match head & 7 {
                7 => u8::try_from(self.varint(8)?).map_err(|_| BodyError::Overlong)?,
                d => d as u8,
            };
            let x = px + unzigzag(self.varint(33)?);
            let y = py + unzigzag(self.varint(33)?);
            let (Ok(id), Ok(xi), Ok(yi)) = (u32::try_from(id), i32::try_from(x), i32::try_from(y))
            else {
                return Err(BodyError::Malformed("node id or coordinate out of range"));
            };
            out.push(WireNode {
                id,
                x: xi,
                y: yi,
                degree,
            });
            (prev_id, px, py) = (id as i64, x, y);
        }
        Ok(out)
    }

    fn ids(&mut self, n: usize) -> Result<Vec<u32>, BodyError> {
        let mut out = Vec::with_capacity(n);
        let mut prev = -1i64;
        for _ in 0..n {
            let id = prev + 1 + self.varint(32)? as i64;
            let id = u32::try_from(id).map_err(|_| BodyError::Malformed("id out of range"))?;
            out.push(id);
            prev = id as i64;
        }
        Ok(out)
    }

    fn walls(&mut self, n: usize) -> Result<Vec<WireWall>, BodyError> {
        let mut out: Vec<WireWall> = Vec::with_capacity(n);
        let mut prev_a = 0u64;
        for _ in 0..n {
            let a = prev_a + self.varint(32)?;
            let b = a + 1 + self.varint(32)?;
            let (Ok(a32), Ok(b32)) = (u32::try_from(a), u32::try_from(b)) else {
                return Err(BodyError::Malformed("wall id out of range"));
            };
            if out.last().is_some_and(|&last| last >= (a32, b32)) {
                return Err(BodyError::Malformed("walls not sorted"));
            }
            out.push((a32, b32));
            prev_a = a;
        }
        Ok(out)
    }

    fn end(&self) -> Result<(), BodyError> {
        if self.at == self.bytes.len() {
            Ok(())
        } else {
            Err(BodyError::Malformed("bytes after the last entry"))
        }
    }
}

/// Decodes a whole-map body.
pub fn decode_map(map_id: u32, version: u32, body: &[u8]) -> Result<WireMap, BodyError> {
    let mut r = Reader { bytes: body, at: 0 };
    let n = r.count(3)?;
    let w = r.count(2)?;
    let nodes = r.nodes(n)?;
    let walls = r.walls(w)?;
    r.end()?;
    Ok(WireMap {
        map_id,
        version,
        nodes,
        walls,
    })
}

/// Decodes a change body.
pub fn decode_change(body: &[u8]) -> Result<WireChange, BodyError> {
    let mut r = Reader { bytes: body, at: 0 };
    let counts = [
        r.count(3)?,
        r.count(3)?,
        r.count(1)?,
        r.count(2)?,
        r.count(2)?,
    ];
    let c = WireChange {
        added_nodes: r.nodes(counts[0])?,
        moved_nodes: r.nodes(counts[1])?,
        removed_nodes: r.ids(counts[2])?,
        added_walls: r.walls(counts[3])?,
        removed_walls: r.walls(counts[4])?,
    };
    r.end()?;
    Ok(c)
}

/// One transfer on the daemon's side: the body and how much of it the controller has.
#[derive(Debug, Clone)]
pub struct Transfer {
    pub map_id: u32,
    pub version: u32,
    /// 0 for the whole map, else the version the change applies to.
    pub base: u32,
    pub body: Vec<u8>,
    pub crc: u32,
    /// Body bytes the controller acknowledged.
    pub acked: usize,
}

impl Transfer {
    pub fn whole(map: &WireMap) -> Result<Transfer, BodyError> {
        Ok(Transfer::new(map.map_id, map.version, 0, encode_map(map)?))
    }

    pub fn change(from: &WireMap, to: &WireMap) -> Result<Transfer, BodyError> {
        let body = encode_change(&WireChange::between(from, to))?;
        Ok(Transfer::new(to.map_id, to.version, from.version, body))
    }

    fn new(map_id: u32, version: u32, base: u32, body: Vec<u8>) -> Transfer {
        Transfer {
            map_id,
            version,
            base,
            crc: CRC32.checksum(&body),
            body,
            acked: 0,
        }
    }

    /// The next chunk, at most `size` data bytes from where the controller's copy ends.
    pub fn chunk(&self, size: usize) -> MapChunk {
        let end = (self.acked + size.clamp(1, MAX_CHUNK_DATA)).min(self.body.len());
        MapChunk {
            map_id: self.map_id,
            version: self.version,
            base: self.base,
            body_len: self.body.len() as u32,
            body_crc: self.crc,
            offset: self.acked as u32,
            data: self.body[self.acked..end].to_vec(),
        }
    }

    pub fn is_done(&self) -> bool {
        self.acked >= self.body.len()
    }
}

/// Why the controller asks for the whole map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Gap {
    /// A change for a version the controller does not have (one was missed, or a new map).
    Version { have: Option<(u32, u32)>, base: u32 },
    /// A chunk beyond what has arrived of its transfer (the start was missed).
    Offset { expected: u32, got: u32 },
    /// The body's CRC-32 does not match: a damaged frame passed the frame CRC.
    Crc,
    /// The body does not decode or the change does not apply.
    Body(BodyError),
}

impl fmt::Display for Gap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Gap::Version {
                have: Some((m, v)),
                base,
            } => write!(f, "change from v{base} but the map held is {m} v{v}"),
            Gap::Version { have: None, base } => {
                write!(f, "change from v{base} but no map is held")
            }
            Gap::Offset { expected, got } => {
                write!(f, "chunk at byte {got}, expected byte {expected}")
            }
            Gap::Crc => write!(f, "body CRC-32 mismatch"),
            Gap::Body(e) => write!(f, "{e}"),
        }
    }
}

/// What became of one chunk given to the [`MapReceiver`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Received {
    /// Taken; the transfer is not complete yet.
    Partial,
    /// Nothing new: the bytes arrived before, or the version is one already held.
    Duplicate,
    /// Ignored while waiting for the whole map asked for (it is not the start of one).
    Waiting,
    /// The transfer completed and the map is now this version.
    Applied,
    /// The map cannot be kept up to date from this: ask for the whole map (REQUEST).
    NeedWhole(Gap),
}

/// The controller's side of the map: the map it holds, the transfer being received, and
/// whether it is waiting for the whole map it asked for.
#[derive(Debug, Default)]
pub struct MapReceiver {
    map: Option<WireMap>,
    current: Option<(MapChunk, Vec<u8>)>,
    waiting: bool,
}

impl MapReceiver {
    pub fn new() -> MapReceiver {
        MapReceiver::default()
    }

    /// The map held, if any.
    pub fn map(&self) -> Option<&WireMap> {
        self.map.as_ref()
    }

    /// Whether the whole map was asked for and has not arrived yet.
    pub fn waiting(&self) -> bool {
        self.waiting
    }

    /// After HELLO: the daemon starts every transfer again; the map held stays (it is still
    /// the block's), but the daemon sends it whole anyway.
    pub fn new_session(&mut self) {
        self.current = None;
    }

    /// Takes one chunk (from an intact, non-repeated MAP frame).
    pub fn take(&mut self, chunk: MapChunk) -> Received {
        let held = self.map.as_ref().map(|m| (m.map_id, m.version));
        let whole = chunk.base == 0;
        if !self.waiting {
            if let Some((m, v)) = held {
                if m == chunk.map_id && chunk.version <= v {
                    return Received::Duplicate;
                }
            }
        }
        let continues = self
            .current
            .as_ref()
            .is_some_and(|(c, _)| c.same_transfer(&chunk));
        if !continues {
            if self.waiting && !(whole && chunk.offset == 0) {
                return Received::Waiting;
            }
            if !whole && held != Some((chunk.map_id, chunk.base)) {
                return self.need_whole(Gap::Version {
                    have: held,
                    base: chunk.base,
                });
            }
            if chunk.offset != 0 {
                return self.need_whole(Gap::Offset {
                    expected: 0,
                    got: chunk.offset,
                });
            }
            self.current = Some((chunk.clone(), Vec::with_capacity(chunk.body_len as usize)));
        }
        let (head, body) = self.current.as_mut().expect("set above");
        let have = body.len();
        let (start, end) = (
            chunk.offset as usize,
            chunk.offset as usize + chunk.data.len(),
        );
        if start > have {
            return self.need_whole(Gap::Offset {
                expected: have as u32,
                got: chunk.offset,
            });
        }
        if end <= have {
            return Received::Duplicate;
        }
        // Resends may be cut at another size: keep only what is new.
        body.extend_from_slice(&chunk.data[have - start..]);
        if body.len() < head.body_len as usize {
            return Received::Partial;
        }
        let (head, body) = self.current.take().expect("set above");
        if CRC32.checksum(&body) != head.body_crc {
            return self.need_whole(Gap::Crc);
        }
        let result = if whole {
            decode_map(head.map_id, head.version, &body)
        } else {
            decode_change(&body).and_then(|c| {
                let mut map = self.map.clone().expect("checked against held above");
                c.apply(&mut map)?;
                map.version = head.version;
                Ok(map)
            })
        };
        match result {
            Ok(map) => {
                self.map = Some(map);
                self.waiting = false;
                Received::Applied
            }
            Err(e) => self.need_whole(Gap::Body(e)),
        }
    }

    fn need_whole(&mut self, gap: Gap) -> Received {
        self.current = None;
        self.waiting = true;
        Received::NeedWhole(gap)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(map_id: u32, version: u32, cols: u32, rows: u32) -> WireMap {
        let mut nodes = Vec::new();
        let mut walls = Vec::new();
        for r in 0..rows {
            for c in 0..cols {
                let id = r * cols + c;
                nodes.push(WireNode {
                    id,
                    x: (c * 520) as i32 + (r % 2 * 260) as i32,
                    y: (r * 450) as i32 + (c % 2 * 150) as i32,
                    degree: 3,
                });
                if c + 1 < cols {
                    walls.push((id, id + 1));
                }
                if r + 1 < rows && c % 2 == 0 {
                    walls.push((id, id + cols));
                }
            }
        }
        walls.sort_unstable();
        WireMap {
            map_id,
            version,
            nodes,
            walls,
        }
    }

    #[test]
    fn varints_and_zigzag_round_trip_at_the_limits() {
        for v in [
            0u64,
            1,
            127,
            128,
            16_383,
            16_384,
            u32::MAX as u64,
            (1 << 35) - 1,
        ] {
            let mut out = Vec::new();
            put_varint(&mut out, v);
            let mut r = Reader { bytes: &out, at: 0 };
            assert_eq!(r.varint(35).unwrap(), v);
        }
        for v in [
            0i64,
            -1,
            1,
            i32::MIN as i64 - i32::MAX as i64,
            u32::MAX as i64,
        ] {
            assert_eq!(unzigzag(zigzag(v)), v);
        }
        let mut r = Reader {
            bytes: &[0xFF, 0xFF, 0xFF, 0xFF, 0x7F],
            at: 0,
        };
        assert_eq!(r.varint(32), Err(BodyError::Overlong));
        let mut r = Reader {
            bytes: &[0x80],
            at: 0,
        };
        assert_eq!(r.varint(32), Err(BodyError::Truncated));
    }

    #[test]
    fn whole_map_round_trips_in_few_bytes() {
        let map = grid(3, 1, 50, 40);
        let body = encode_map(&map).unwrap();
        assert_eq!(decode_map(3, 1, &body).unwrap(), map);
        let per_node = body.len() as f64 / (map.nodes.len() as f64 + 0.5 * map.walls.len() as f64);
        assert!(per_node < 5.0, "{per_node}");
    }

    #[test]
    fn snapshots_out_of_order_are_sorted_for_the_wire() {
        let mut s = crate::link::sim::testmap::honeycomb(1, 30, 2);
        s.nodes.reverse();
        for w in &mut s.walls {
            std::mem::swap(&mut w.a, &mut w.b);
        }
        s.walls.reverse();
        let m = WireMap::from_snapshot(&s);
        assert!(m.nodes.windows(2).all(|w| w[0].id < w[1].id));
        assert!(encode_map(&m).is_ok());
        assert_eq!(m.walls.len(), s.walls.len());
    }

    #[test]
    fn extreme_values_round_trip() {
        let map = WireMap {
            map_id: 1,
            version: 1,
            nodes: vec![
                WireNode {
                    id: 0,
                    x: i32::MIN,
                    y: i32::MAX,
                    degree: 255,
                },
                WireNode {
                    id: u32::MAX,
                    x: i32::MAX,
                    y: i32::MIN,
                    degree: 7,
                },
            ],
            walls: vec![(0, u32::MAX), (u32::MAX - 1, u32::MAX)],
        };
        let body = encode_map(&map).unwrap();
        assert!(body.len() <= 2 + 2 * 17 + 2 * 10);
        assert_eq!(decode_map(1, 1, &body).unwrap(), map);
    }

    #[test]
    fn change_turns_one_version_into_the_next() {
        let a = grid(1, 4, 10, 8);
        let mut b = a.clone();
        b.version = 5;
        b.nodes.retain(|n| n.id != 13);
        b.walls.retain(|&(x, y)| x != 13 && y != 13);
        b.nodes[2].x += 40;
        b.nodes[5].degree = 2;
        b.nodes.push(WireNode {
            id: 900,
            x: -5,
            y: 7,
            degree: 1,
        });
        b.walls.push((3, 900));
        b.walls.sort_unstable();
        let change = WireChange::between(&a, &b);
        assert_eq!(
            (
                change.added_nodes.len(),
                change.moved_nodes.len(),
                change.removed_nodes.clone(),
                change.added_walls.clone(),
            ),
            (1, 2, vec![13], vec![(3, 900)])
        );
        let decoded = decode_change(&encode_change(&change).unwrap()).unwrap();
        assert_eq!(decoded, change);
        let mut got = a.clone();
        decoded.apply(&mut got).unwrap();
        got.version = 5;
        assert_eq!(got, b);
        // Applied twice, it fails and leaves the map alone.
        let before = got.clone();
        assert!(decoded.apply(&mut got).is_err());
        assert_eq!(got, before);
    }

    #[test]
    fn malformed_bodies_are_errors_not_panics() {
        let body = encode_map(&grid(1, 1, 4, 4)).unwrap();
        for cut in 0..body.len() {
            assert!(decode_map(1, 1, &body[..cut]).is_err(), "cut at {cut}");
        }
        let mut extra = body.clone();
        extra.push(0);
        assert!(decode_map(1, 1, &extra).is_err());
        // A count of 2^32 - 1 nodes in three bytes is refused before any allocation.
        assert!(decode_map(1, 1, &[0xFF, 0xFF, 0xFF, 0xFF, 0x0F, 0]).is_err());
        // Unsorted input is refused at the daemon, not sent.
        let mut bad = grid(1, 1, 3, 1);
        bad.walls.reverse();
        assert!(encode_map(&bad).is_err());
    }

    /// Feeds a transfer in chunks of changing sizes, resending some from earlier offsets.
    fn deliver(rx: &mut MapReceiver, t: &mut Transfer, sizes: &[usize]) -> Received {
        let mut last = Received::Partial;
        let mut i = 0;
        while !t.is_done() {
            let size = sizes[i % sizes.len()];
            let chunk = t.chunk(size);
            // Every third chunk "loses its ACK": it arrives, but the daemon sends again
            // from the same offset with another size.
            let r = rx.take(chunk.clone());
            if last != Received::Applied {
                last = r;
            }
            if i % 3 != 2 {
                t.acked += chunk.data.len();
            }
            i += 1;
        }
        last
    }

    #[test]
    fn receiver_assembles_resent_chunks_of_any_size() {
        let v1 = grid(7, 1, 30, 20);
        let mut v2 = v1.clone();
        v2.version = 2;
        v2.nodes[40].y -= 300;
        let mut rx = MapReceiver::new();
        let mut t = Transfer::whole(&v1).unwrap();
        assert_eq!(
            deliver(&mut rx, &mut t, &[300, 17, 1000, 64]),
            Received::Applied
        );
        assert_eq!(rx.map(), Some(&v1));
        // The last chunk again (its ACK lost): a duplicate, nothing applied twice.
        let mut again = Transfer::whole(&v1).unwrap();
        again.acked = again.body.len() - 5;
        assert_eq!(rx.take(again.chunk(100)), Received::Duplicate);
        let mut t = Transfer::change(&v1, &v2).unwrap();
        assert_eq!(deliver(&mut rx, &mut t, &[3, 5]), Received::Applied);
        assert_eq!(rx.map(), Some(&v2));
    }

    #[test]
    fn receiver_asks_for_the_whole_map_on_a_gap_and_waits_for_it() {
        let v1 = grid(7, 1, 5, 5);
        let mut v2 = v1.clone();
        v2.version = 2;
        v2.nodes[0].x = 1;
        let mut v3 = v2.clone();
        v3.version = 3;
        v3.nodes[1].x = 1;
        let mut rx = MapReceiver::new();
        assert_eq!(
            rx.take(Transfer::whole(&v1).unwrap().chunk(1000)),
            Received::Applied
        );
        // v2 missed: the change from v2 cannot apply.
        let gap = rx.take(Transfer::change(&v2, &v3).unwrap().chunk(1000));
        assert!(
            matches!(gap, Received::NeedWhole(Gap::Version { .. })),
            "{gap:?}"
        );
        assert!(rx.waiting());
        assert_eq!(
            rx.take(Transfer::change(&v2, &v3).unwrap().chunk(1000)),
            Received::Waiting
        );
        let mut whole = Transfer::whole(&v3).unwrap();
        whole.acked = 3;
        assert_eq!(rx.take(whole.chunk(10)), Received::Waiting);
        assert_eq!(
            rx.take(Transfer::whole(&v3).unwrap().chunk(1000)),
            Received::Applied
        );
        assert_eq!(rx.map(), Some(&v3));
        assert!(!rx.waiting());
    }

    #[test]
    fn receiver_catches_a_corrupted_body() {
        let v1 = grid(7, 1, 5, 5);
        let t = Transfer::whole(&v1).unwrap();
        let mut chunk = t.chunk(1000);
        chunk.data[4] ^= 0x10;
        let mut rx = MapReceiver::new();
        assert_eq!(rx.take(chunk), Received::NeedWhole(Gap::Crc));
        assert_eq!(rx.map(), None);
    }
}
