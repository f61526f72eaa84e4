//! Issue 14's bad input, as the log sees it: a controller that does not answer, then rounds
//! of garbage, floods of 0x00, runs without a delimiter and malformed v2 frames from its side,
//! over a real kernel pty. The link logs the first fault of each kind and nothing more (the
//! counts follow once per interval), and the controller still ends up with the map.

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::mapwire::WireMap;
use honeycombd::link::protocol::{cobs_encode, CRC16};
use honeycombd::link::sim::{testmap, Controller, SimOptions};
use honeycombd::link::{pty_pair, LinkState, SerialConfig, SerialSink};
use honeycombd::map::MapUpdate;
use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

static LINES: Mutex<Vec<String>> = Mutex::new(Vec::new());

struct Capture;

impl log::Log for Capture {
    fn enabled(&self, meta: &log::Metadata) -> bool {
        meta.level() <= log::Level::Warn
    }
    fn log(&self, record: &log::Record) {
        if self.enabled(record.metadata()) {
            LINES.lock().unwrap().push(record.args().to_string());
        }
    }
    fn flush(&self) {}
}

/// An intact frame of `kind` with `payload`, delimited.
fn raw(kind: u8, seq: u16, payload: &[u8]) -> Vec<u8> {
    let mut f = vec![kind];
    f.extend(seq.to_le_bytes());
    f.extend((payload.len() as u16).to_le_bytes());
    f.extend(payload);
    let crc = CRC16.checksum(&f);
    f.extend(crc.to_le_bytes());
    let mut w = Vec::new();
    cobs_encode(&f, &mut w);
    w.push(0);
    w
}

#[test]
fn faults_are_logged_once_per_kind_and_the_map_still_arrives() {
    log::set_logger(&Capture).unwrap();
    log::set_max_level(log::LevelFilter::Warn);
    let mut pty = pty_pair().unwrap();
    let sink = SerialSink::start(
        &SerialConfig {
            port: pty.path.to_string_lossy().into_owned(),
            ack_timeout_ms: 10,
            retries: 2,
            status_interval_ms: 100,
            ..SerialConfig::default()
        },
        &SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap()),
    )
    .unwrap();
    let map = testmap::honeycomb(4, 500, 3);
    sink.offer_map(&MapUpdate {
        snapshot: Arc::new(map.clone()),
        delta: None,
    });
    // A controller that never answers: timeouts, then unresponsive.
    let end = Instant::now() + Duration::from_secs(5);
    while sink.stats().state != LinkState::Unresponsive && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(sink.stats().state, LinkState::Unresponsive);
    // Then 40 rounds of everything wrong a line can carry, each a fault of its kind.
    for round in 0..40u16 {
        let mut junk: Vec<u8> = (0..300u32)
            .map(|i| (i * 37 % 251) as u8 | 1)
            .chain([0u8; 200])
            .chain(std::iter::repeat_n(0x42, 1500))
            .chain([0])
            .collect();
        // A PONG (a daemon message) from the controller, a MAP chunk that is not one, a
        // HEIGHT of 3 bytes, a type of no version, a frame with a bad CRC.
        junk.extend(raw(0x06, round, &[1, 2, 3, 4]));
        junk.extend(raw(0x07, round, &[1; 30]));
        junk.extend(raw(0x15, round, &[1, 2, 3]));
        junk.extend(raw(0x7E, round, &[9; 4]));
        let mut bad = raw(0x14, round, &[]);
        bad[2] ^= 0x55;
        junk.extend(bad);
        pty.controller.write_all(&junk).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    // The controller wakes up and gets the map.
    let mut controller = Controller::new(SimOptions::default());
    let want = WireMap::from_snapshot(&map);
    let end = Instant::now() + Duration::from_secs(10);
    while controller.map() != Some(&want) && Instant::now() < end {
        controller.poll(&mut pty.controller, &mut |_| {}).unwrap();
    }
    assert_eq!(controller.map(), Some(&want), "{:?}", sink.stats());
    let stats = sink.shutdown();
    assert!(stats.rx_errors >= 80, "{stats:?}");
    let lines = LINES.lock().unwrap().clone();
    let firsts: Vec<&String> = lines
        .iter()
        .filter(|l| l.contains("(first of the"))
        .collect();
    // One line per kind: timeouts, unresponsive, damaged, unknown type, wrong direction.
    let mut kinds: Vec<&str> = firsts
        .iter()
        .map(|l| l.split("(first of the ").nth(1).unwrap())
        .collect();
    kinds.sort_unstable();
    let before = kinds.len();
    kinds.dedup();
    assert_eq!(before, kinds.len(), "{lines:#?}");
    assert!(kinds.len() >= 5, "{lines:#?}");
    // Nothing else but the interval summaries (at most one in this run).
    let others: Vec<&String> = lines
        .iter()
        .filter(|l| !l.contains("(first of the") && !l.starts_with("serial line in the last"))
        .collect();
    assert!(others.is_empty(), "{others:#?}");
    assert!(lines.len() <= kinds.len() + 1, "{lines:#?}");
    drop(pty.hold);
}
