//! Protocol figures: encode/decode throughput, bytes per node on the wire, and the highest rate
//! of 500-node results per second at 115200 and 921600 baud, from the exact wire sizes and the
//! stop-and-wait ACK exchange; plus a measured round trip over a kernel pty (no baud limit).
//!
//! Run: `cargo bench --bench protocol`

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::protocol::{encode, split_result, Decoder, Encoder, Message, WireNode};
use honeycombd::link::sim::{self, Event, SimOptions};
use honeycombd::link::{pty_pair, SerialConfig, SerialSink};
use honeycombd::recipe::detection::{Detection, Node};
use std::hint::black_box;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const NODES: usize = 500;

fn nodes() -> Vec<WireNode> {
    (0..NODES as u32)
        .map(|i| {
            WireNode::from_mm(
                i,
                (i * 37 % 1280) as f64 * 0.1,
                (i * 91 % 960) as f64 * 0.1,
                3,
            )
        })
        .collect()
}

fn main() {
    let nodes = nodes();
    let chunks = split_result(1, 2, &nodes);
    let mut encoder = Encoder::new();
    let mut wire = Vec::with_capacity(8192);
    for (i, c) in chunks.iter().enumerate() {
        encoder
            .encode(i as u16, &Message::Nodes(c.clone()), &mut wire)
            .unwrap();
    }
    let result_bytes = wire.len();
    let ack_bytes = encode(0, &Message::Ack { seq: 0 }).unwrap().len();
    println!(
        "500-node result: {} chunks, {result_bytes} bytes on the wire, {:.2} bytes/node; ACK {ack_bytes} bytes",
        chunks.len(),
        result_bytes as f64 / NODES as f64
    );

    // Encode: chunking and framing of whole results, reusing buffers as the link does.
    let messages: Vec<Message> = chunks.iter().cloned().map(Message::Nodes).collect();
    let rounds = 20_000;
    let start = Instant::now();
    let mut out = Vec::with_capacity(8192);
    for r in 0..rounds {
        out.clear();
        for (i, m) in messages.iter().enumerate() {
            encoder
                .encode((r + i) as u16, black_box(m), &mut out)
                .unwrap();
        }
        black_box(&out);
    }
    let t = start.elapsed().as_secs_f64();
    println!(
        "encode: {:.0} results/s, {:.1} MB/s of wire bytes, {:.0} ns/node",
        rounds as f64 / t,
        (rounds * result_bytes) as f64 / t / 1e6,
        t * 1e9 / (rounds * NODES) as f64
    );

    let start = Instant::now();
    let mut decoder = Decoder::new();
    let mut frames = 0usize;
    for _ in 0..rounds {
        decoder.feed(black_box(&wire), |r| {
            frames += usize::from(r.is_ok());
        });
    }
    let t = start.elapsed().as_secs_f64();
    assert_eq!(frames, rounds * chunks.len());
    println!(
        "decode: {:.0} results/s, {:.1} MB/s of wire bytes, {:.0} ns/node",
        rounds as f64 / t,
        (rounds * result_bytes) as f64 / t / 1e6,
        t * 1e9 / (rounds * NODES) as f64
    );

    for baud in [115_200u32, 921_600] {
        // 8N1: ten bits per byte.
        let bytes_per_s = baud as f64 / 10.0;
        let line_limit = bytes_per_s / result_bytes as f64;
        // Stop and wait: after each chunk the daemon waits for its ACK to come back.
        let per_result = (result_bytes + chunks.len() * ack_bytes) as f64 / bytes_per_s;
        println!(
            "{baud} baud 8N1: line limit {line_limit:.2} results/s; with stop-and-wait ACKs and an instant controller {:.2} results/s ({:.0} ms per result)",
            1.0 / per_result,
            per_result * 1000.0
        );
    }

    pty_round_trip();
}

/// Whole link, daemon sink → kernel pty → reference controller, as fast as the pty allows.
fn pty_round_trip() {
    let pty = pty_pair().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let received = Arc::new(AtomicU64::new(0));
    let sim = {
        let (stop, received) = (Arc::clone(&stop), Arc::clone(&received));
        let mut port = pty.controller;
        std::thread::spawn(move || {
            sim::run_controller(&mut port, &SimOptions::default(), &stop, |e| {
                if let Event::Result(_) = e {
                    received.fetch_add(1, Ordering::Relaxed);
                }
            })
            .unwrap()
        })
    };
    let config = SerialConfig {
        port: pty.path.to_string_lossy().into_owned(),
        max_rate_hz: 0.0,
        ..SerialConfig::default()
    };
    let mapping = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
    let sink = SerialSink::start(&config, &mapping).unwrap();
    let detection = Detection {
        nodes: (0..NODES as u32)
            .map(|i| Node {
                id: i,
                x: (i % 40) as f64 * 30.5,
                y: (i / 40) as f64 * 26.25,
                degree: 3,
                x_mm: None,
                y_mm: None,
            })
            .collect(),
        ..Detection::default()
    };
    let run = Duration::from_secs(2);
    let start = Instant::now();
    let mut frame = 0;
    while start.elapsed() < run {
        // Offer at most one ahead, so the figure is delivered results, not superseded ones.
        let acked = sink.stats().acked;
        sink.offer(frame, frame, &detection);
        frame += 1;
        while sink.stats().acked == acked && start.elapsed() < run + Duration::from_secs(1) {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    let t = start.elapsed().as_secs_f64();
    let stats = sink.shutdown();
    stop.store(true, Ordering::Relaxed);
    sim.join().unwrap();
    println!(
        "pty round trip (no baud limit): {:.0} acknowledged 500-node results/s ({} received, {} retransmits)",
        stats.acked as f64 / t,
        received.load(Ordering::Relaxed),
        stats.retransmits
    );
    drop(pty.hold);
}
