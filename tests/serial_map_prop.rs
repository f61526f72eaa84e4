//! The property of issue 14: any sequence of map versions and line faults leaves the
//! controller's map equal to the daemon's. The daemon's `SerialSink` and the reference
//! controller talk over real kernel ptys joined by a noisy line; the sequence mixes changes,
//! removals of nodes and walls, new maps, bursts of versions, REQUESTs, garbage and silences
//! of the controller.

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::line::{Line, LineOptions};
use honeycombd::link::mapwire::WireMap;
use honeycombd::link::protocol::Message;
use honeycombd::link::sim::{testmap, Controller, SimOptions};
use honeycombd::link::{pty_pair, SerialConfig, SerialSink};
use honeycombd::map::{MapSnapshot, MapUpdate};
use proptest::prelude::*;
use serialport::SerialPort;
use std::io::Write;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The default calibration, shared as the daemon shares it with its workers.
fn mapping() -> SharedMapping {
    SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap())
}

#[derive(Debug, Clone)]
enum Step {
    /// Publish `n` new versions one after another without waiting.
    Versions(usize),
    /// The map drops `n` nodes with their walls, and `n` walls between nodes that stay (what
    /// the frames kept contradicting).
    Remove(usize),
    /// A new block: a new map id.
    NewMap(usize),
    /// The controller asks for the whole map.
    Request,
    /// Bytes of garbage (and 0x00 floods) from the controller's side.
    Garbage(Vec<u8>),
    /// The controller does not read for a while.
    Silence(u64),
}

fn step() -> impl Strategy<Value = Step> {
    prop_oneof![
        4 => (1usize..6).prop_map(Step::Versions),
        2 => (1usize..20).prop_map(Step::Remove),
        1 => (1usize..400).prop_map(Step::NewMap),
        1 => Just(Step::Request),
        1 => prop::collection::vec(prop_oneof![Just(0u8), any::<u8>()], 1..300).prop_map(Step::Garbage),
        1 => (10u64..300).prop_map(Step::Silence),
    ]
}

fn poll_for(c: &mut Controller, port: &mut dyn SerialPort, ms: u64) {
    let end = Instant::now() + Duration::from_millis(ms);
    while Instant::now() < end {
        c.poll(port, &mut |_| {}).unwrap();
    }
}

fn offer(sink: &SerialSink, s: &MapSnapshot) {
    sink.offer_map(&MapUpdate {
        snapshot: Arc::new(s.clone()),
        delta: None,
    });
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    #[test]
    fn controller_map_ends_equal_to_the_daemons(
        steps in prop::collection::vec(step(), 3..14),
        error_rate in prop_oneof![Just(0.0), Just(1e-3), Just(4e-3)],
        seed in 1u64..1000,
    ) {
        let daemon = pty_pair().unwrap();
        let controller_pty = pty_pair().unwrap();
        let line = Line::start(daemon.controller, controller_pty.controller, LineOptions {
            error_rate_down: error_rate,
            error_rate_up: error_rate,
            seed,
            ..LineOptions::default()
        }).unwrap();
        let mut port = controller_pty.hold;
        port.set_timeout(Duration::from_millis(2)).unwrap();
        let sink = SerialSink::start(&SerialConfig {
            port: daemon.path.to_string_lossy().into_owned(),
            ack_timeout_ms: 20,
            retries: 3,
            status_interval_ms: 50,
            ..SerialConfig::default()
        }, &mapping()).unwrap();
        let mut controller = Controller::new(SimOptions::default());
        let mut rng = testmap::Rng(seed);
        let mut newest = testmap::honeycomb(1, 300, seed);
        offer(&sink, &newest);
        for s in &steps {
            match s {
                Step::Versions(n) => {
                    for _ in 0..*n {
                        newest = testmap::evolve(&newest, &mut rng);
                        offer(&sink, &newest);
                    }
                }
                Step::Remove(n) => {
                    let mut next = newest.clone();
                    next.version += 1;
                    for _ in 0..*n {
                        if next.nodes.len() > 1 {
                            let gone = next.nodes.remove(rng.below(next.nodes.len() as u64) as usize).id;
                            next.walls.retain(|w| w.a != gone && w.b != gone);
                        }
                        if !next.walls.is_empty() {
                            next.walls.remove(rng.below(next.walls.len() as u64) as usize);
                        }
                    }
                    newest = next;
                    offer(&sink, &newest);
                }
                Step::NewMap(nodes) => {
                    newest = testmap::honeycomb(newest.map_id + 1, *nodes, rng.next_u64());
                    offer(&sink, &newest);
                }
                Step::Request => controller.send(&mut port, Message::Request).unwrap(),
                Step::Garbage(bytes) => port.write_all(bytes).unwrap(),
                Step::Silence(ms) => std::thread::sleep(Duration::from_millis(*ms)),
            }
            poll_for(&mut controller, &mut port, rng.below(80));
        }
        let want = WireMap::from_snapshot(&newest);
        let end = Instant::now() + Duration::from_secs(30);
        while controller.map() != Some(&want) && Instant::now() < end {
            poll_for(&mut controller, &mut port, 20);
        }
        let stats = sink.shutdown();
        line.stop();
        prop_assert_eq!(controller.map(), Some(&want), "{:?} {:?}", stats, controller.stats);
        drop(daemon.hold);
    }
}
