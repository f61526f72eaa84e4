//! Property tests of the frame decoder: arbitrary bytes never make it panic, hang or hold more
//! than one frame's worth of memory, and valid frames mixed with garbage come out exactly.

use honeycombd::link::mapwire::{decode_change, decode_map};
use honeycombd::link::protocol::{
    encode, CameraState, Decoder, Frame, MapChunk, Message, Mode, Status, MAX_CHUNK_DATA,
    MAX_WIRE_FRAME,
};
use proptest::prelude::*;

fn message() -> impl Strategy<Value = Message> {
    prop_oneof![
        (
            any::<u32>(),
            1u32..,
            any::<u32>(),
            prop::collection::vec(any::<u8>(), 1..=MAX_CHUNK_DATA),
            any::<u32>()
        )
            .prop_map(|(map_id, version, crc, data, extra)| {
                let offset = extra % 5000;
                Message::Map(MapChunk {
                    map_id,
                    version,
                    base: crc % version,
                    body_len: offset + data.len() as u32 + extra % 7,
                    body_crc: crc,
                    offset,
                    data,
                })
            }),
        (any::<u16>(), ".{0,40}").prop_map(|(code, text)| Message::Error { code, text }),
        ".{0,20}".prop_map(|v| Message::Hello {
            protocol: 2,
            unit_um: 10,
            daemon_version: v
        }),
        (
            any::<u32>(),
            any::<u32>(),
            any::<u32>(),
            any::<i32>(),
            any::<bool>()
        )
            .prop_map(|(a, b, c, h, on_request)| Message::Status(Status {
                fps_in_centi: a,
                fps_out_centi: b,
                drops: c,
                low_confidence: a ^ b,
                map_id: b,
                version: c,
                delivered: a,
                skipped: c,
                block_height_um: h,
                camera: CameraState::Stalled,
                mode: if on_request {
                    Mode::OnRequest
                } else {
                    Mode::Streaming
                },
            })),
        any::<u16>().prop_map(|seq| Message::Ack { seq }),
        any::<u16>().prop_map(|seq| Message::Nak { seq }),
        Just(Message::Request),
        any::<u32>().prop_map(|token| Message::Ping { token }),
        any::<i32>().prop_map(|height_um| Message::Height { height_um }),
    ]
}

proptest! {
    /// Map bodies from a damaged or hostile sender: errors, never a panic or a huge allocation.
    #[test]
    fn arbitrary_bodies_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..3000)) {
        let _ = decode_map(1, 1, &bytes);
        let _ = decode_change(&bytes);
    }
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic_and_stay_bounded(bytes in prop::collection::vec(any::<u8>(), 0..5000)) {
        let mut d = Decoder::new();
        for b in bytes {
            let _ = d.push(b);
            prop_assert!(d.pending() <= MAX_WIRE_FRAME);
        }
    }

    #[test]
    fn long_runs_without_delimiter_are_dropped(run in 1usize..4000, fill in 1u8..=255) {
        let mut d = Decoder::new();
        let mut out = Vec::new();
        d.feed(&vec![fill; run], |r| out.push(r));
        d.feed(&[0], |r| out.push(r));
        prop_assert_eq!(out.len(), 1);
        prop_assert!(out[0].is_err());
        prop_assert_eq!(d.pending(), 0);
    }

    #[test]
    fn valid_frames_among_garbage_come_out_exactly(
        items in prop::collection::vec(
            prop_oneof![
                (any::<u16>(), message()).prop_map(Ok),
                prop::collection::vec(any::<u8>(), 1..300).prop_map(Err),
            ],
            0..30,
        )
    ) {
        let mut stream = Vec::new();
        let mut want = Vec::new();
        for item in items {
            match item {
                Ok((seq, message)) => {
                    stream.extend(encode(seq, &message).unwrap());
                    want.push(Frame { seq, message });
                }
                Err(garbage) => {
                    // Line noise between frames: whatever it is, it ends at a delimiter.
                    stream.extend(garbage);
                    stream.push(0);
                }
            }
        }
        let mut got = Vec::new();
        Decoder::new().feed(&stream, |r| if let Ok(f) = r { got.push(f) });
        prop_assert_eq!(got, want);
    }
}
