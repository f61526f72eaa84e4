//! Protocol version 2 figures: bytes per node and per wall on the wire for a 2000-node map,
//! encode/decode speed, the time a whole map takes over paced kernel ptys at 115200 and
//! 921600 baud, and delivery over noisy lines (random byte errors both ways at 1e-4 and 1e-3,
//! one damaged byte in every 997 daemon → controller): versions delivered per minute, each
//! checked against the daemon's (none lost, none twice, none corrupted).
//!
//! Run: `cargo bench --bench protocol` (noisy runs of 20 s each), or `benches/line.sh` for
//! the 5-minute runs (`LINE_SECONDS=300`).

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::line::{Line, LineOptions};
use honeycombd::link::mapwire::{decode_map, encode_map, Transfer, WireMap};
use honeycombd::link::protocol::{Encoder, Message, MAX_CHUNK_DATA};
use honeycombd::link::sim::{self, testmap, Controller, Event, SimOptions};
use honeycombd::link::{pty_pair, SerialConfig, SerialSink};
use honeycombd::map::{MapSnapshot, MapUpdate};
use std::hint::black_box;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The default calibration, shared as the daemon shares it with its workers.
fn mapping() -> SharedMapping {
    SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap())
}

const NODES: usize = 2000;

/// Wire bytes of a whole map in full-size chunks: frames, COBS and delimiters included.
fn wire_bytes(map: &WireMap) -> usize {
    let mut t = Transfer::whole(map).unwrap();
    let mut enc = Encoder::new();
    let mut wire = Vec::new();
    let mut seq = 0u16;
    while !t.is_done() {
        let c = t.chunk(MAX_CHUNK_DATA);
        t.acked += c.data.len();
        enc.encode(seq, &Message::Map(c), &mut wire).unwrap();
        seq = seq.wrapping_add(1);
    }
    wire.len()
}

fn main() {
    let snapshot = testmap::honeycomb(1, NODES, 1);
    let map = WireMap::from_snapshot(&snapshot);
    let nodes_only = WireMap {
        walls: Vec::new(),
        ..map.clone()
    };
    let full = wire_bytes(&map);
    let node_part = wire_bytes(&nodes_only);
    println!(
        "{NODES}-node map, {} walls: {full} bytes on the wire; {:.2} bytes/node, {:.2} bytes/wall (targets <= 6, <= 3)",
        map.walls.len(),
        node_part as f64 / map.nodes.len() as f64,
        (full - node_part) as f64 / map.walls.len() as f64
    );

    let rounds = 300;
    let start = Instant::now();
    for _ in 0..rounds {
        black_box(encode_map(black_box(&map)).unwrap());
    }
    let t = start.elapsed().as_secs_f64() / rounds as f64;
    let body = encode_map(&map).unwrap();
    let start = Instant::now();
    for _ in 0..rounds {
        black_box(decode_map(1, 1, black_box(&body)).unwrap());
    }
    let d = start.elapsed().as_secs_f64() / rounds as f64;
    println!(
        "encode {:.0} us, decode {:.0} us per whole map",
        t * 1e6,
        d * 1e6
    );

    for baud in [115_200u32, 921_600] {
        let times: Vec<f64> = (0..3)
            .map(|i| map_time(baud, testmap::honeycomb(10 + i, NODES, i as u64)))
            .collect();
        println!(
            "{baud} baud, clean line: whole {NODES}-node map with walls in {} s (target <= 2 s at 115200)",
            times
                .iter()
                .map(|t| format!("{t:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }

    let seconds: u64 = std::env::var("LINE_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    for (name, rate, nth) in [
        ("random 1e-4 both ways", 1e-4, 0),
        ("random 1e-3 both ways", 1e-3, 0),
        ("1 byte in 997 to the controller", 0.0, 997),
    ] {
        noisy(name, rate, nth, Duration::from_secs(seconds));
    }
}

struct Rig {
    sink: SerialSink,
    line: Line,
    stop: Arc<AtomicBool>,
    maps: Arc<Mutex<Vec<WireMap>>>,
    controller: std::thread::JoinHandle<Controller>,
    _holds: (serialport::TTYPort,),
}

fn rig(options: LineOptions) -> Rig {
    let daemon = pty_pair().unwrap();
    let controller = pty_pair().unwrap();
    let line = Line::start(daemon.controller, controller.controller, options).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let maps = Arc::new(Mutex::new(Vec::new()));
    let thread = {
        let (stop, maps) = (Arc::clone(&stop), Arc::clone(&maps));
        let mut port = controller.hold;
        std::thread::spawn(move || {
            sim::run_with(
                &mut port,
                Controller::new(SimOptions::default()),
                &stop,
                |e| {
                    if let Event::Map { map, .. } = e {
                        maps.lock().unwrap().push(map.clone());
                    }
                },
            )
            .unwrap()
        })
    };
    let sink = SerialSink::start(
        &SerialConfig {
            port: daemon.path.to_string_lossy().into_owned(),
            baud: 115_200,
            ..SerialConfig::default()
        },
        &mapping(),
    )
    .unwrap();
    Rig {
        sink,
        line,
        stop,
        maps,
        controller: thread,
        _holds: (daemon.hold,),
    }
}

fn offer(sink: &SerialSink, s: &MapSnapshot) {
    sink.offer_map(&MapUpdate {
        snapshot: Arc::new(s.clone()),
        delta: None,
    });
}

fn wait_for(maps: &Mutex<Vec<WireMap>>, want: &WireMap, limit: Duration) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if maps.lock().unwrap().last() == Some(want) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

/// Seconds from offering a whole map to the controller holding it, on a clean paced line.
fn map_time(baud: u32, snapshot: MapSnapshot) -> f64 {
    let rig = rig(LineOptions {
        baud,
        ..LineOptions::default()
    });
    // Let HELLO and the first STATUS cross first, as on a running link.
    std::thread::sleep(Duration::from_millis(300));
    let want = WireMap::from_snapshot(&snapshot);
    let start = Instant::now();
    offer(&rig.sink, &snapshot);
    assert!(wait_for(&rig.maps, &want, Duration::from_secs(30)));
    let t = start.elapsed().as_secs_f64();
    finish(rig);
    t
}

fn finish(rig: Rig) -> Controller {
    drop(rig.sink);
    rig.stop.store(true, Ordering::Relaxed);
    let c = rig.controller.join().unwrap();
    rig.line.stop();
    c
}

/// Publishes a new version as soon as the controller holds the previous one, for `run`, at
/// 115200 baud; checks every version the controller completed against what was published.
fn noisy(name: &str, rate: f64, nth: u64, run: Duration) {
    let rig = rig(LineOptions {
        baud: 115_200,
        error_rate_down: rate,
        error_rate_up: rate,
        every_nth_down: nth,
        seed: 97,
    });
    let mut rng = testmap::Rng(5);
    let mut published = vec![testmap::honeycomb(1, NODES, 3)];
    let start = Instant::now();
    offer(&rig.sink, &published[0]);
    let first = WireMap::from_snapshot(&published[0]);
    assert!(
        wait_for(&rig.maps, &first, Duration::from_secs(120)),
        "{name}: whole map not delivered: {:?}",
        rig.sink.stats()
    );
    let first_time = start.elapsed().as_secs_f64();
    let mut stalled = false;
    while start.elapsed() < run {
        let next = testmap::evolve(published.last().unwrap(), &mut rng);
        offer(&rig.sink, &next);
        let want = WireMap::from_snapshot(&next);
        published.push(next);
        if !wait_for(&rig.maps, &want, Duration::from_secs(60)) {
            stalled = true;
            break;
        }
    }
    let t = start.elapsed().as_secs_f64() - first_time;
    let stats = rig.sink.stats();
    let maps = rig.maps.lock().unwrap().clone();
    let controller = finish(rig);
    let line = controller.stats;
    let intact = maps.len() == published.len()
        && maps
            .iter()
            .zip(&published)
            .all(|(got, sent)| *got == WireMap::from_snapshot(sent));
    println!(
        "{name}: whole map in {first_time:.2} s, then {} versions in {t:.0} s = {:.0} versions/min; \
         every version once and intact: {}; controller: {} damaged frames, {} duplicate chunks, {} REQUESTs; \
         daemon: {} chunks, {} resent, {} NAKs, {} timeouts, chunk size now {}, ACK wait {} ms{}",
        published.len() - 1,
        (published.len() - 1) as f64 / t * 60.0,
        if intact { "yes" } else { "NO" },
        line.damaged,
        line.duplicate_chunks,
        line.requests,
        stats.chunks,
        stats.retransmits,
        stats.naks,
        stats.timeouts,
        stats.chunk_size,
        stats.ack_wait_ms,
        if stalled { "; STALLED" } else { "" }
    );
}
