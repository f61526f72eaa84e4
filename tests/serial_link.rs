//! The serial link over real kernel pseudo-terminals: the daemon's `SerialSink` on one end, the
//! reference controller on the other, with noise, silence, garbage and a vanishing port in
//! between. Every test checks the map the controller holds against the daemon's, version by
//! version.

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::line::{Line, LineOptions};
use honeycombd::link::mapwire::WireMap;
use honeycombd::link::protocol::{CameraState, Message, Mode};
use honeycombd::link::sim::{self, testmap, Controller, Event, SimOptions, SimStats};
use honeycombd::link::{pty_pair, LinkState, PtyPair, SerialConfig, SerialSink, StatusInput};
use honeycombd::map::{MapSnapshot, MapUpdate};
use serialport::SerialPort;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The default calibration, shared as the daemon shares it with its workers.
fn mapping() -> SharedMapping {
    SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap())
}

fn config(port: &str) -> SerialConfig {
    SerialConfig {
        port: port.to_string(),
        ack_timeout_ms: 40,
        retries: 8,
        status_interval_ms: 100,
        reopen_min_ms: 10,
        reopen_max_ms: 50,
        ..SerialConfig::default()
    }
}

fn offer(sink: &SerialSink, s: &MapSnapshot) {
    sink.offer_map(&MapUpdate {
        snapshot: Arc::new(s.clone()),
        delta: None,
    });
}

/// Versions 1..=n of one map, starting from a honeycomb of `nodes` nodes.
fn versions(map_id: u32, nodes: usize, n: usize, seed: u64) -> Vec<MapSnapshot> {
    let mut rng = testmap::Rng(seed);
    let mut out = vec![testmap::honeycomb(map_id, nodes, seed)];
    while out.len() < n {
        let next = testmap::evolve(out.last().unwrap(), &mut rng);
        out.push(next);
    }
    out
}

/// The reference controller on its own thread, recording each map version it completes.
struct SimThread {
    stop: Arc<AtomicBool>,
    maps: Arc<Mutex<Vec<(WireMap, bool)>>>,
    thread: Option<JoinHandle<Controller>>,
}

impl SimThread {
    fn start(mut port: Box<dyn SerialPort>, options: SimOptions) -> SimThread {
        let stop = Arc::new(AtomicBool::new(false));
        let maps = Arc::new(Mutex::new(Vec::new()));
        let thread = {
            let (stop, maps) = (Arc::clone(&stop), Arc::clone(&maps));
            std::thread::spawn(move || {
                let c = Controller::new(options);
                sim::run_with(port.as_mut(), c, &stop, |event| {
                    if let Event::Map { map, whole } = event {
                        maps.lock().unwrap().push((map.clone(), whole))
                    }
                })
                .expect("controller port works")
            })
        };
        SimThread {
            stop,
            maps,
            thread: Some(thread),
        }
    }

    fn maps(&self) -> Vec<(WireMap, bool)> {
        self.maps.lock().unwrap().clone()
    }

    /// Waits until the controller holds `want`.
    fn wait_for(&self, want: &MapSnapshot, limit: Duration) -> bool {
        let want = WireMap::from_snapshot(want);
        wait_until(limit, || {
            self.maps.lock().unwrap().last().map(|m| &m.0) == Some(&want)
        })
    }

    fn stop(mut self) -> SimStats {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap().stats
    }
}

fn wait_until(limit: Duration, mut done: impl FnMut() -> bool) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    done()
}

/// Offers every version, each once the controller holds the one before, and checks that the
/// controller got each exactly once, in order, equal to the daemon's.
fn offer_and_check(sink: &SerialSink, sim: &SimThread, all: &[MapSnapshot]) {
    for s in all {
        offer(sink, s);
        assert!(
            sim.wait_for(s, Duration::from_secs(20)),
            "map {} v{} not delivered: {:?}",
            s.map_id,
            s.version,
            sink.stats()
        );
    }
    let got: Vec<u32> = sim.maps().iter().map(|(m, _)| m.version).collect();
    let want: Vec<u32> = all.iter().map(|s| s.version).collect();
    assert_eq!(got, want, "versions lost or repeated");
    for ((m, _), s) in sim.maps().iter().zip(all) {
        assert_eq!(*m, WireMap::from_snapshot(s));
    }
}

#[test]
fn whole_map_then_changes_arrive_intact() {
    let pty = pty_pair().unwrap();
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &mapping()).unwrap();
    let all = versions(3, 600, 12, 1);
    offer_and_check(&sink, &sim, &all);
    let whole: Vec<bool> = sim.maps().iter().map(|m| m.1).collect();
    assert_eq!(whole.iter().filter(|w| **w).count(), 1, "{whole:?}");
    assert!(whole[0]);
    // A new block: a new map id goes whole.
    let other = testmap::honeycomb(4, 50, 2);
    offer(&sink, &other);
    assert!(sim.wait_for(&other, Duration::from_secs(5)));
    assert!(sim.maps().last().unwrap().1);
    let stats = sink.shutdown();
    let sim_stats = sim.stop();
    assert_eq!(stats.retransmits, 0, "{stats:?}");
    assert_eq!((stats.delivered, stats.skipped), (13, 0), "{stats:?}");
    assert_eq!(
        (sim_stats.damaged, sim_stats.seq_gaps, sim_stats.requests),
        (0, 0, 0),
        "{sim_stats:?}"
    );
    drop(pty.hold);
}

#[test]
fn lost_and_damaged_acks_neither_lose_nor_repeat_a_version() {
    let pty = pty_pair().unwrap();
    let options = SimOptions {
        drop_acks_percent: 10.0,
        corrupt_acks_percent: 15.0,
        seed: 7,
        ..SimOptions::default()
    };
    let sim = SimThread::start(Box::new(pty.controller), options);
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &mapping()).unwrap();
    offer_and_check(&sink, &sim, &versions(1, 800, 15, 3));
    let stats = sink.shutdown();
    let sim_stats = sim.stop();
    assert!(
        stats.retransmits > 0 && sim_stats.duplicate_chunks > 0,
        "{stats:?} {sim_stats:?}"
    );
    assert!(stats.rx_errors > 0, "corrupt ACKs not seen: {stats:?}");
    assert_eq!(
        sim_stats.whole_maps, 1,
        "a transfer restarted: {sim_stats:?}"
    );
}

/// A short version of `benches/line.sh`: both directions noisy, and one byte in 997 damaged
/// on the way to the controller. Every version arrives, once, intact, and no transfer starts
/// again from its first byte.
#[test]
fn noisy_line_both_ways_delivers_every_version_once() {
    for (rate, nth) in [(1e-3, 0), (0.0, 997)] {
        let daemon = pty_pair().unwrap();
        let controller = pty_pair().unwrap();
        let line = Line::start(
            daemon.controller,
            controller.controller,
            LineOptions {
                error_rate_down: rate,
                error_rate_up: rate,
                every_nth_down: nth,
                seed: 11,
                ..LineOptions::default()
            },
        )
        .unwrap();
        let sim = SimThread::start(Box::new(controller.hold), SimOptions::default());
        let sink = SerialSink::start(&config(daemon.path.to_str().unwrap()), &mapping()).unwrap();
        offer_and_check(&sink, &sim, &versions(2, 2000, 10, 5));
        let stats = sink.shutdown();
        let sim_stats = sim.stop();
        let line_stats = line.stop();
        assert!(line_stats.damaged_down > 0, "{line_stats:?}");
        assert!(
            sim_stats.damaged > 0 && stats.retransmits > 0,
            "{stats:?} {sim_stats:?}"
        );
        assert_eq!(sim_stats.whole_maps, 1, "{sim_stats:?}");
        assert!(stats.chunk_size < 1000 || nth == 0, "{stats:?}");
        drop(daemon.hold);
    }
}

#[test]
fn silent_controller_keeps_memory_bounded_and_gets_the_newest_map_later() {
    let pty = pty_pair().unwrap();
    let cfg = SerialConfig {
        retries: 2,
        ack_timeout_ms: 10,
        ..config(pty.path.to_str().unwrap())
    };
    let sink = SerialSink::start(&cfg, &mapping()).unwrap();
    let all = versions(1, 200, 300, 8);
    for s in &all {
        offer(&sink, s);
    }
    assert!(
        wait_until(Duration::from_secs(5), || sink.stats().state
            == LinkState::Unresponsive),
        "{:?}",
        sink.stats()
    );
    let stats = sink.stats();
    assert_eq!(stats.published, 300);
    assert!(stats.skipped >= 300 - 64 - 1, "{stats:?}");
    // The controller wakes up: it gets the newest version without a new offer.
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    assert!(
        sim.wait_for(all.last().unwrap(), Duration::from_secs(10)),
        "newest map never delivered: {:?}",
        sink.stats()
    );
    let stats = sink.shutdown();
    sim.stop();
    assert_eq!(stats.state, LinkState::Closed);
    drop(pty.hold);
}

#[test]
fn vanished_port_is_reopened_and_the_map_sent_again() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyHONEYCOMB");
    let first = pty_pair().unwrap();
    std::os::unix::fs::symlink(&first.path, &link).unwrap();
    let sink = SerialSink::start(&config(link.to_str().unwrap()), &mapping()).unwrap();
    let PtyPair {
        controller, hold, ..
    } = first;
    let sim = SimThread::start(Box::new(controller), SimOptions::default());
    let all = versions(6, 300, 3, 4);
    offer(&sink, &all[0]);
    assert!(sim.wait_for(&all[0], Duration::from_secs(5)));
    // Unplug: the device disappears with both its ends.
    sim.stop();
    drop(hold);
    std::fs::remove_file(&link).unwrap();
    assert!(
        wait_until(Duration::from_secs(5), || sink.stats().state
            == LinkState::Closed),
        "{:?}",
        sink.stats()
    );
    offer(&sink, &all[1]);
    // Re-plug under the same name: a fresh controller gets the newest map whole, then changes.
    let second = pty_pair().unwrap();
    std::os::unix::fs::symlink(&second.path, &link).unwrap();
    let sim = SimThread::start(Box::new(second.controller), SimOptions::default());
    assert!(
        sim.wait_for(&all[1], Duration::from_secs(5)),
        "{:?}",
        sink.stats()
    );
    offer(&sink, &all[2]);
    assert!(sim.wait_for(&all[2], Duration::from_secs(5)));
    let whole: Vec<bool> = sim.maps().iter().map(|m| m.1).collect();
    assert_eq!(whole, vec![true, false]);
    let stats = sink.shutdown();
    assert_eq!(stats.reconnects, 1, "{stats:?}");
    sim.stop();
    drop(second.hold);
}

/// Drives a [`Controller`] on this thread for `limit` or until `done`.
fn drive(
    controller: &mut Controller,
    port: &mut dyn SerialPort,
    limit: Duration,
    events: &mut Vec<String>,
    mut done: impl FnMut(&Controller) -> bool,
) {
    let end = Instant::now() + limit;
    while Instant::now() < end && !done(controller) {
        controller
            .poll(port, &mut |e| events.push(sim::describe(&e)))
            .unwrap();
    }
}

#[test]
fn on_request_mode_sends_only_when_asked_and_ping_is_answered() {
    let mut pty = pty_pair().unwrap();
    let cfg = SerialConfig {
        mode: Mode::OnRequest,
        ..config(pty.path.to_str().unwrap())
    };
    let sink = SerialSink::start(&cfg, &mapping()).unwrap();
    let mut controller = Controller::new(SimOptions::default());
    let mut events = Vec::new();
    let all = versions(1, 100, 5, 2);
    for s in &all {
        offer(&sink, s);
    }
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_millis(400),
        &mut events,
        |_| false,
    );
    assert!(
        controller.map().is_none(),
        "sent without REQUEST: {events:?}"
    );
    controller
        .send(&mut pty.controller, Message::Request)
        .unwrap();
    let newest = WireMap::from_snapshot(&all[4]);
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_secs(5),
        &mut events,
        |c| c.map() == Some(&newest),
    );
    assert_eq!(controller.map(), Some(&newest));
    assert_eq!(
        controller.stats.versions, 1,
        "older versions were sent: {events:?}"
    );
    // Switch to streaming: new versions flow without asking.
    controller
        .send(&mut pty.controller, Message::Mode(Mode::Streaming))
        .unwrap();
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_millis(300),
        &mut events,
        |_| false,
    );
    assert_eq!(sink.stats().mode, Mode::Streaming);
    let next = testmap::evolve(&all[4], &mut testmap::Rng(99));
    offer(&sink, &next);
    let want = WireMap::from_snapshot(&next);
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_secs(5),
        &mut events,
        |c| c.map() == Some(&want),
    );
    assert_eq!(controller.map(), Some(&want));
    // PING is answered with PONG carrying the token.
    controller
        .send(&mut pty.controller, Message::Ping { token: 0xC0FFEE })
        .unwrap();
    let mut pong = false;
    let end = Instant::now() + Duration::from_secs(5);
    while !pong && Instant::now() < end {
        controller
            .poll(&mut pty.controller, &mut |e| {
                if let Event::Frame(f) = e {
                    pong |= f.message == Message::Pong { token: 0xC0FFEE };
                }
            })
            .unwrap();
    }
    assert!(pong, "no PONG");
    assert_eq!(controller.stats.seq_gaps, 0, "{:?}", controller.stats);
    sink.shutdown();
}

/// A camera-form calibration, the one form that follows the block height.
const CAMERA: &str = "
block_height_mm = 10.0
[camera]
width = 200
height = 150
fx = 400.0
fy = 402.0
cx = 99.0
cy = 76.0
[table]
rvec = [0.05, -0.04, 1.2]
tvec = [-20.0, 15.0, 600.0]
";

#[test]
fn status_error_and_block_height_travel_both_ways() {
    let mut pty = pty_pair().unwrap();
    let calibration: CalibrationConfig = toml::from_str(CAMERA).unwrap();
    let mapping = SharedMapping::new(Mapping::new(&calibration).unwrap());
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &mapping).unwrap();
    sink.update_status(StatusInput {
        fps_in: 30.0,
        fps_out: 29.5,
        drops: 3,
        low_confidence: 7,
        camera: CameraState::Lost,
    });
    sink.report_error(1, "camera lost");
    let mut controller = Controller::new(SimOptions::default());
    let mut messages = Vec::new();
    let mut poll = |c: &mut Controller, port: &mut dyn SerialPort, ms: u64| {
        let end = Instant::now() + Duration::from_millis(ms);
        while Instant::now() < end {
            c.poll(port, &mut |e| {
                if let Event::Frame(f) = e {
                    messages.push(f.message.clone())
                }
            })
            .unwrap();
        }
        messages.clone()
    };
    let seen = poll(&mut controller, &mut pty.controller, 300);
    assert!(seen.iter().any(|m| matches!(
        m,
        Message::Hello {
            protocol: 2,
            unit_um: 10,
            ..
        }
    )));
    assert!(seen.contains(&Message::Error {
        code: 1,
        text: "camera lost".into()
    }));
    assert!(seen.iter().any(|m| matches!(m, Message::Status(s)
        if s.fps_in_centi == 3000 && s.fps_out_centi == 2950 && s.drops == 3
            && s.low_confidence == 7 && s.block_height_um == 10_000
            && s.camera == CameraState::Lost && s.mode == Mode::Streaming)));
    controller
        .send(&mut pty.controller, Message::Height { height_um: 31_750 })
        .unwrap();
    controller
        .send(&mut pty.controller, Message::Height { height_um: -5 })
        .unwrap();
    let seen = poll(&mut controller, &mut pty.controller, 500);
    assert_eq!(mapping.block_height_mm(), 31.75);
    assert!(
        seen.iter()
            .any(|m| matches!(m, Message::Status(s) if s.block_height_um == 31_750)),
        "{seen:?}"
    );
    assert!(
        seen.iter()
            .any(|m| matches!(m, Message::Error { code: 3, text } if text.contains("-5"))),
        "{seen:?}"
    );
    assert_eq!(controller.stats.own_resends, 0, "{:?}", controller.stats);
    sink.shutdown();
}

#[test]
fn shutdown_waits_for_the_last_ack() {
    let pty = pty_pair().unwrap();
    let options = SimOptions {
        delay_ack: Duration::from_millis(30),
        ..SimOptions::default()
    };
    let sim = SimThread::start(Box::new(pty.controller), options);
    let sink = SerialSink::start(
        &SerialConfig {
            ack_timeout_ms: 100,
            ..config(pty.path.to_str().unwrap())
        },
        &mapping(),
    )
    .unwrap();
    let all = versions(1, 500, 3, 6);
    for s in &all {
        offer(&sink, s);
    }
    let stats = sink.shutdown();
    // Offered before the link said HELLO: the controller gets the newest whole.
    assert_eq!((stats.delivered, stats.skipped), (1, 2), "{stats:?}");
    assert!(sim.wait_for(&all[2], Duration::from_secs(1)));
    sim.stop();
    drop(pty.hold);
}

/// Garbage, floods of 0x00, a frame without its delimiter, malformed v2 messages and a
/// REQUEST in the middle of a transfer, all from the controller's side: the daemon keeps
/// going and the controller ends up with the daemon's map.
#[test]
fn garbage_and_malformed_messages_lose_no_map() {
    let mut pty = pty_pair().unwrap();
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &mapping()).unwrap();
    let all = versions(9, 2000, 4, 12);
    offer(&sink, &all[0]);
    let mut controller = Controller::new(SimOptions::default());
    let mut events = Vec::new();
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_millis(100),
        &mut events,
        |_| false,
    );
    let mut junk: Vec<u8> = (0..3000u32).map(|i| (i * 37 % 251) as u8 | 1).collect();
    junk.extend([0u8; 500]);
    junk.extend(vec![0x42; 2000]);
    junk.push(0);
    // Intact frames whose payloads are wrong for their type: a MAP from the controller, a
    // HEIGHT of 3 bytes, an unknown type.
    let mut raw = |kind: u8, payload: &[u8]| {
        let mut f = vec![kind, 1, 0];
        f.extend((payload.len() as u16).to_le_bytes());
        f.extend(payload);
        let crc = honeycombd::link::protocol::CRC16.checksum(&f);
        f.extend(crc.to_le_bytes());
        let mut w = Vec::new();
        honeycombd::link::protocol::cobs_encode(&f, &mut w);
        w.push(0);
        junk.extend(w);
    };
    raw(0x07, &[1; 30]);
    raw(0x15, &[1, 2, 3]);
    raw(0x7E, &[9; 4]);
    pty.controller.write_all(&junk).unwrap();
    controller
        .send(&mut pty.controller, Message::Request)
        .unwrap();
    for s in &all[1..] {
        offer(&sink, s);
    }
    let want = WireMap::from_snapshot(&all[3]);
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_secs(15),
        &mut events,
        |c| c.map() == Some(&want),
    );
    assert_eq!(
        controller.map().map(|m| m.version),
        Some(4),
        "{:?}",
        sink.stats()
    );
    assert_eq!(controller.map(), Some(&want));
    let stats = sink.shutdown();
    assert!(stats.rx_errors >= 3, "{stats:?}");
    assert_eq!(stats.requests, 1, "{stats:?}");
}

/// The pipeline's side: `LinkSink` offers the version a frame published, and nothing for a
/// frame that published none.
#[test]
fn link_sink_offers_each_published_version_once() {
    use honeycombd::map::MapStatus;
    use honeycombd::recipe::detection::Detection;
    use honeycombd::sink::{FrameResult, LinkSink, Sink};
    let pty = pty_pair().unwrap();
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    let link = SerialSink::start(&config(pty.path.to_str().unwrap()), &mapping()).unwrap();
    let mut sink = LinkSink::new(link);
    let all = versions(3, 200, 4, 9);
    let mut seq = 0;
    for s in &all {
        let snapshot = Arc::new(s.clone());
        let published = MapUpdate {
            snapshot: Arc::clone(&snapshot),
            delta: None,
        };
        for update in [Some(published), None, None] {
            seq += 1;
            sink.accept(&FrameResult {
                seq,
                timestamp_us: seq * 33_333,
                detection: Detection::default(),
                gray: image::GrayImage::new(1, 1),
                latency_ms: 1.0,
                confidence: 1.0,
                map_status: MapStatus::Fused,
                map_update: update,
                map: Arc::clone(&snapshot),
            })
            .unwrap();
        }
        assert!(
            sim.wait_for(s, Duration::from_secs(5)),
            "v{} not delivered",
            s.version
        );
    }
    sink.finish().unwrap();
    let got: Vec<u32> = sim.maps().iter().map(|(m, _)| m.version).collect();
    assert_eq!(got, vec![1, 2, 3, 4]);
    sim.stop();
    drop(pty.hold);
}
