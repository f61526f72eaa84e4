//! Checks that every worked hex example in `docs/protocol.md` is exactly what the encoder
//! produces, and that the decoder reads each back to the same message. On a mismatch the test
//! prints the block the document should contain.

use honeycombd::link::mapwire::{Transfer, WireMap, WireNode};
use honeycombd::link::protocol::{
    encode, CameraState, Decoder, Encoder, Frame, Message, Mode, Status, MAX_WIRE_FRAME, UNIT_UM,
    VERSION,
};

fn map_v1() -> WireMap {
    WireMap {
        map_id: 7,
        version: 1,
        nodes: vec![
            WireNode {
                id: 0,
                x: 1250,
                y: 4000,
                degree: 3,
            },
            WireNode {
                id: 1,
                x: 1870,
                y: 4180,
                degree: 3,
            },
        ],
        walls: vec![(0, 1)],
    }
}

fn map_v2() -> WireMap {
    let mut m = map_v1();
    m.version = 2;
    m.nodes[1].x = 1875;
    m
}

/// The messages the document shows, by the name in its `<!-- example NAME -->` markers.
fn examples() -> Vec<(&'static str, u16, Message)> {
    vec![
        (
            "hello",
            0,
            Message::Hello {
                protocol: VERSION,
                unit_um: UNIT_UM,
                daemon_version: "0.1.0".into(),
            },
        ),
        (
            "map",
            1,
            Message::Map(Transfer::whole(&map_v1()).unwrap().chunk(1000)),
        ),
        (
            "change",
            2,
            Message::Map(Transfer::change(&map_v1(), &map_v2()).unwrap().chunk(1000)),
        ),
        (
            "status",
            3,
            Message::Status(Status {
                fps_in_centi: 3000,
                fps_out_centi: 2950,
                drops: 4,
                low_confidence: 2,
                map_id: 7,
                version: 12,
                delivered: 12,
                skipped: 0,
                block_height_um: 25_000,
                camera: CameraState::Streaming,
                mode: Mode::Streaming,
            }),
        ),
        (
            "error",
            4,
            Message::Error {
                code: 1,
                text: "camera lost".into(),
            },
        ),
        ("pong", 5, Message::Pong { token: 0xDEADBEEF }),
        ("ack", 0, Message::Ack { seq: 1 }),
        ("nak", 1, Message::Nak { seq: 1 }),
        ("request", 2, Message::Request),
        ("mode", 3, Message::Mode(Mode::OnRequest)),
        ("ping", 4, Message::Ping { token: 0xDEADBEEF }),
        ("height", 5, Message::Height { height_um: 25_400 }),
    ]
}

fn hex_lines(bytes: &[u8]) -> String {
    bytes
        .chunks(16)
        .map(honeycombd::link::protocol::hex)
        .collect::<Vec<_>>()
        .join("\n")
}

fn block(seq: u16, message: &Message) -> String {
    let mut enc = Encoder::new();
    let mut wire = Vec::new();
    enc.encode(seq, message, &mut wire).unwrap();
    format!(
        "frame before COBS:\n{}\non the wire:\n{}",
        hex_lines(enc.last_raw()),
        hex_lines(&wire)
    )
}

fn doc_block(doc: &str, name: &str) -> Option<String> {
    let marker = format!("<!-- example {name} -->");
    let start = doc.find(&marker)? + marker.len();
    let rest = &doc[start..];
    let open = rest.find("```text\n")? + "```text\n".len();
    let close = rest[open..].find("\n```")?;
    Some(rest[open..open + close].to_string())
}

#[test]
fn doc_examples_match_the_encoder() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md"))
        .expect("docs/protocol.md");
    let mut wrong = Vec::new();
    for (name, seq, message) in examples() {
        let want = block(seq, &message);
        match doc_block(&doc, name) {
            Some(got) if got == want => {}
            got => wrong.push(format!(
                "example `{name}` is {got:?}; it should be:\n<!-- example {name} -->\n```text\n{want}\n```\n"
            )),
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn doc_examples_decode_back() {
    for (name, seq, message) in examples() {
        let wire = encode(seq, &message).unwrap();
        let mut frames = Vec::new();
        Decoder::new().feed(&wire, |r| frames.push(r.expect(name)));
        assert_eq!(frames, vec![Frame { seq, message }], "{name}");
    }
}

#[test]
fn doc_states_the_crc_test_vector() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md"))
        .expect("docs/protocol.md");
    let check = honeycombd::link::protocol::CRC16.checksum(b"123456789");
    assert!(
        doc.contains(&format!("0x{check:04X}")),
        "doc lacks 0x{check:04X}"
    );
    assert!(doc.contains("CRC-16/CCITT-FALSE"));
}

#[test]
fn doc_states_max_wire_frame_and_the_map_body_example() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/protocol.md"))
        .expect("docs/protocol.md");
    assert!(
        doc.contains(&format!("**MAX_WIRE_FRAME = {MAX_WIRE_FRAME}**")),
        "doc must state MAX_WIRE_FRAME = {MAX_WIRE_FRAME}"
    );
    let body = Transfer::whole(&map_v1()).unwrap().body;
    let spelled = "`02 01` (2 nodes, 1 wall), `03 c4 13 c0 3e`";
    let want = honeycombd::link::protocol::hex(&body);
    assert_eq!(want, "02 01 03 c4 13 c0 3e 03 d8 09 e8 02 00 00");
    assert!(
        doc.contains(spelled),
        "body example in the doc is not {want}"
    );
}
