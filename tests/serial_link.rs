//! The serial link over real kernel pseudo-terminals: the daemon's `SerialSink` on one end, the
//! reference controller on the other, with noise, silence and a vanishing port in between.

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::protocol::{CameraState, Message, Mode};
use honeycombd::link::sim::{self, CompleteResult, Controller, Event, SimOptions, SimStats};
use honeycombd::link::{pty_pair, LinkState, LinkStats, PtyPair, SerialConfig, SerialSink};
use honeycombd::recipe::detection::{Detection, Node};
use serialport::SerialPort;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

fn config(port: &str) -> SerialConfig {
    SerialConfig {
        port: port.to_string(),
        ack_timeout_ms: 40,
        retries: 8,
        max_rate_hz: 0.0,
        status_interval_ms: 100,
        reopen_min_ms: 10,
        reopen_max_ms: 50,
        ..SerialConfig::default()
    }
}

fn calibration() -> SharedMapping {
    SharedMapping::new(
        Mapping::new(&CalibrationConfig {
            mm_per_px: 0.05,
            origin_mm: [10.0, -5.0],
            ..CalibrationConfig::default()
        })
        .unwrap(),
    )
}

/// A detection with `n` nodes at irregular sub-pixel positions.
fn detection(n: u32, salt: u32) -> Detection {
    Detection {
        width: 1280,
        height: 960,
        nodes: (0..n)
            .map(|i| Node {
                id: i,
                x: ((i * 7919 + salt * 31) % 1280) as f64 + 0.37 * (i % 3) as f64,
                y: ((i * 104_729 + salt) % 960) as f64 + 0.81 * (i % 2) as f64,
                degree: (i % 4) as u8,
                x_mm: None,
                y_mm: None,
            })
            .collect(),
        ..Detection::default()
    }
}

/// The reference controller on its own thread, collecting complete results.
struct SimThread {
    stop: Arc<AtomicBool>,
    results: Arc<Mutex<Vec<CompleteResult>>>,
    /// Every intact frame's message, in order.
    messages: Arc<Mutex<Vec<Message>>>,
    thread: Option<JoinHandle<SimStats>>,
}

impl SimThread {
    fn start(mut port: Box<dyn SerialPort>, options: SimOptions) -> SimThread {
        let stop = Arc::new(AtomicBool::new(false));
        let results = Arc::new(Mutex::new(Vec::new()));
        let messages = Arc::new(Mutex::new(Vec::new()));
        let thread = {
            let (stop, results) = (Arc::clone(&stop), Arc::clone(&results));
            let messages = Arc::clone(&messages);
            std::thread::spawn(move || {
                sim::run_controller(port.as_mut(), &options, &stop, |event| match event {
                    Event::Result(r) => results.lock().unwrap().push(r.clone()),
                    Event::Frame(f) => messages.lock().unwrap().push(f.message.clone()),
                    _ => {}
                })
                .expect("controller port works")
            })
        };
        SimThread {
            stop,
            results,
            messages,
            thread: Some(thread),
        }
    }

    fn results(&self) -> Vec<CompleteResult> {
        self.results.lock().unwrap().clone()
    }

    fn wait_for(&self, count: usize, limit: Duration) -> Vec<CompleteResult> {
        let end = Instant::now() + limit;
        while Instant::now() < end && self.results.lock().unwrap().len() < count {
            std::thread::sleep(Duration::from_millis(5));
        }
        self.results()
    }

    fn stop(mut self) -> SimStats {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().unwrap().join().unwrap()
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

/// Checks every node of `got` against the detection it came from, through the calibration.
fn assert_same_nodes(got: &CompleteResult, sent: &Detection) {
    let cal = calibration().current();
    assert_eq!(got.nodes.len(), sent.nodes.len(), "frame {}", got.frame);
    for (g, s) in got.nodes.iter().zip(&sent.nodes) {
        let (x, y) = cal.to_mm(s.x, s.y).unwrap();
        assert_eq!((g.id, g.degree), (s.id, s.degree));
        assert!(
            (g.x_mm() - x).abs() <= 0.005 + 1e-9 && (g.y_mm() - y).abs() <= 0.005 + 1e-9,
            "node {}: got ({}, {}) mm, sent ({x}, {y}) mm",
            s.id,
            g.x_mm(),
            g.y_mm()
        );
    }
}

/// Offers results one after another, each once the previous was acknowledged, and checks that
/// the controller got exactly them, whole, in order.
fn offer_and_check(sink: &SerialSink, sim: &SimThread, count: u32, nodes: u32) -> LinkStats {
    let mut sent = Vec::new();
    for i in 0..count {
        let d = detection(nodes, i);
        let acked_before = sink.stats().acked;
        sink.offer(100 + i as u64, 1_000_000 + i as u64 * 33_333, &d);
        sent.push(d);
        assert!(
            wait_until(Duration::from_secs(10), || sink.stats().acked
                > acked_before),
            "result {i} not acknowledged: {:?}",
            sink.stats()
        );
    }
    let got = sim.wait_for(count as usize, Duration::from_secs(2));
    let frames: Vec<u64> = got.iter().map(|r| r.frame).collect();
    let want: Vec<u64> = (0..count as u64).map(|i| 100 + i).collect();
    assert_eq!(frames, want, "lost or duplicated results");
    for (i, (g, s)) in got.iter().zip(&sent).enumerate() {
        assert_eq!(g.timestamp_us, 1_000_000 + i as u64 * 33_333);
        assert_same_nodes(g, s);
    }
    sink.stats()
}

#[test]
fn round_trip_compares_every_node() {
    let pty = pty_pair().unwrap();
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &calibration()).unwrap();
    // 500 nodes is seven chunks; 0 nodes is one empty chunk.
    let stats = offer_and_check(&sink, &sim, 3, 500);
    assert_eq!(stats.state, LinkState::Connected);
    let acked = stats.acked;
    sink.offer(7, 8, &detection(0, 0));
    assert!(wait_until(Duration::from_secs(5), || sink.stats().acked > acked));
    let stats = sink.shutdown();
    let sim_stats = sim.stop();
    assert_eq!(stats.retransmits, 0, "{stats:?}");
    assert_eq!(
        (sim_stats.damaged, sim_stats.seq_gaps),
        (0, 0),
        "{sim_stats:?}"
    );
    drop(pty.hold);
}

#[test]
fn damaged_acks_are_retransmitted_without_duplicates() {
    let pty = pty_pair().unwrap();
    let options = SimOptions {
        drop_acks_percent: 10.0,
        corrupt_acks_percent: 15.0,
        seed: 7,
        ..SimOptions::default()
    };
    let sim = SimThread::start(Box::new(pty.controller), options);
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &calibration()).unwrap();
    let stats = offer_and_check(&sink, &sim, 15, 120);
    drop(sink);
    let sim_stats = sim.stop();
    assert!(
        stats.retransmits > 0 && sim_stats.repeats > 0,
        "{stats:?} {sim_stats:?}"
    );
    assert!(stats.rx_errors > 0, "corrupt ACKs not seen: {stats:?}");
    assert_eq!(stats.failed, 0, "{stats:?}");
}

/// Copies bytes between two pty pairs, flipping random bits on the daemon → controller side.
fn noisy_line(
    mut daemon_side: serialport::TTYPort,
    mut controller_side: serialport::TTYPort,
    one_in: u64,
    stop: Arc<AtomicBool>,
) -> JoinHandle<u64> {
    std::thread::spawn(move || {
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut flips = 0;
        let mut buf = [0u8; 4096];
        daemon_side.set_timeout(Duration::from_millis(2)).unwrap();
        controller_side
            .set_timeout(Duration::from_millis(2))
            .unwrap();
        while !stop.load(Ordering::Relaxed) {
            if let Ok(n) = daemon_side.read(&mut buf) {
                for b in &mut buf[..n] {
                    rng = rng.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                    if (rng >> 33) % one_in == 0 {
                        *b ^= 1 << ((rng >> 20) % 8);
                        flips += 1;
                    }
                }
                controller_side.write_all(&buf[..n]).unwrap();
            }
            if let Ok(n) = controller_side.read(&mut buf) {
                daemon_side.write_all(&buf[..n]).unwrap();
            }
        }
        flips
    })
}

#[test]
fn corrupted_line_gets_nak_and_resend_nothing_lost_or_duplicated() {
    let daemon_pty = pty_pair().unwrap();
    let controller_pty = pty_pair().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let line = noisy_line(
        daemon_pty.controller,
        controller_pty.controller,
        2500,
        Arc::clone(&stop),
    );
    let sim = SimThread::start(Box::new(controller_pty.hold), SimOptions::default());
    let sink =
        SerialSink::start(&config(daemon_pty.path.to_str().unwrap()), &calibration()).unwrap();
    let stats = offer_and_check(&sink, &sim, 15, 150);
    drop(sink);
    let sim_stats = sim.stop();
    stop.store(true, Ordering::Relaxed);
    let flips = line.join().unwrap();
    assert!(flips > 0);
    assert!(
        sim_stats.damaged > 0 && sim_stats.naks_sent > 0,
        "{sim_stats:?}"
    );
    assert!(stats.naks > 0 && stats.retransmits > 0, "{stats:?}");
    assert_eq!(stats.failed, 0, "{stats:?}");
    drop(daemon_pty.hold);
}

#[test]
fn silent_controller_keeps_memory_bounded_and_counts_superseded() {
    let pty = pty_pair().unwrap();
    let cfg = SerialConfig {
        retries: 2,
        ack_timeout_ms: 10,
        ..config(pty.path.to_str().unwrap())
    };
    let sink = SerialSink::start(&cfg, &calibration()).unwrap();
    let offers = 3000u64;
    let d = detection(300, 1);
    for i in 0..offers {
        sink.offer(i, i * 1000, &d);
    }
    let stats = sink.stats();
    // At most one result waits; every other offered result was either started or superseded.
    assert_eq!(stats.offered, offers);
    assert!(
        stats.sent + stats.superseded >= offers - 1 && stats.sent + stats.superseded <= offers,
        "{stats:?}"
    );
    assert!(stats.superseded >= offers - 50, "{stats:?}");
    assert!(
        wait_until(Duration::from_secs(5), || {
            let s = sink.stats();
            s.state == LinkState::Unresponsive && s.failed >= 1
        }),
        "{:?}",
        sink.stats()
    );
    // The controller wakes up: the newest result reaches it without a new offer.
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    let got = sim.wait_for(1, Duration::from_secs(5));
    assert!(
        wait_until(Duration::from_secs(5), || sim
            .results()
            .iter()
            .any(|r| r.frame == offers - 1)),
        "newest result never delivered: {got:?} {:?}",
        sink.stats()
    );
    let stats = sink.shutdown();
    sim.stop();
    assert_eq!(stats.state, LinkState::Closed);
    drop(pty.hold);
}

#[test]
fn vanished_port_is_reopened_and_latest_result_sent_again() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("ttyHONEYCOMB");
    let first = pty_pair().unwrap();
    std::os::unix::fs::symlink(&first.path, &link).unwrap();
    let sink = SerialSink::start(&config(link.to_str().unwrap()), &calibration()).unwrap();
    let PtyPair {
        controller, hold, ..
    } = first;
    let sim = SimThread::start(Box::new(controller), SimOptions::default());
    let a = detection(90, 3);
    sink.offer(1, 10, &a);
    assert_eq!(sim.wait_for(1, Duration::from_secs(5)).len(), 1);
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
    // Re-plug under the same name.
    let second = pty_pair().unwrap();
    std::os::unix::fs::symlink(&second.path, &link).unwrap();
    let sim = SimThread::start(Box::new(second.controller), SimOptions::default());
    let got = sim.wait_for(1, Duration::from_secs(5));
    assert_eq!(
        got.len(),
        1,
        "latest result not sent again: {:?}",
        sink.stats()
    );
    assert_eq!(got[0].frame, 1);
    assert_same_nodes(&got[0], &a);
    let b = detection(10, 4);
    sink.offer(2, 20, &b);
    let got = sim.wait_for(2, Duration::from_secs(5));
    assert_eq!(got.iter().map(|r| r.frame).collect::<Vec<_>>(), vec![1, 2]);
    let stats = sink.shutdown();
    assert_eq!(stats.reconnects, 1, "{stats:?}");
    sim.stop();
    drop(second.hold);
}

/// Drives a [`Controller`] on this thread until `done` says so or `limit` passes.
fn drive(
    controller: &mut Controller,
    port: &mut dyn SerialPort,
    limit: Duration,
    results: &mut Vec<CompleteResult>,
    mut done: impl FnMut(&[CompleteResult]) -> bool,
) {
    let end = Instant::now() + limit;
    while Instant::now() < end && !done(results) {
        controller
            .poll(port, &mut |e| {
                if let Event::Result(r) = e {
                    results.push(r.clone())
                }
            })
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
    let sink = SerialSink::start(&cfg, &calibration()).unwrap();
    let mut controller = Controller::new(SimOptions::default());
    let mut results = Vec::new();
    for i in 0..5 {
        sink.offer(i, i, &detection(20, i as u32));
    }
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_millis(400),
        &mut results,
        |_| false,
    );
    assert!(results.is_empty(), "sent without REQUEST: {results:?}");
    controller
        .send(&mut pty.controller, &Message::Request)
        .unwrap();
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_secs(5),
        &mut results,
        |r| !r.is_empty(),
    );
    assert_eq!(results.iter().map(|r| r.frame).collect::<Vec<_>>(), vec![4]);
    // Switch to streaming: new results flow without asking.
    controller
        .send(&mut pty.controller, &Message::Mode(Mode::Streaming))
        .unwrap();
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_millis(200),
        &mut results,
        |_| false,
    );
    assert_eq!(sink.stats().mode, Mode::Streaming);
    sink.offer(9, 9, &detection(3, 9));
    drive(
        &mut controller,
        &mut pty.controller,
        Duration::from_secs(5),
        &mut results,
        |r| r.len() == 2,
    );
    assert_eq!(results.last().map(|r| r.frame), Some(9));
    // PING is answered with PONG carrying the token.
    controller
        .send(&mut pty.controller, &Message::Ping { token: 0xC0FFEE })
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

#[test]
fn status_heartbeat_and_error_reach_the_controller() {
    let pty = pty_pair().unwrap();
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    let sink = SerialSink::start(&config(pty.path.to_str().unwrap()), &calibration()).unwrap();
    sink.update_status(30.0, 29.5, 3, CameraState::Lost);
    sink.report_error(1, "camera lost");
    let seen = |want: &dyn Fn(&Message) -> bool| {
        wait_until(Duration::from_secs(5), || {
            sim.messages.lock().unwrap().iter().any(want)
        })
    };
    assert!(seen(&|m| matches!(
        m,
        Message::Hello {
            protocol: 1,
            unit_um: 10,
            ..
        }
    )));
    assert!(seen(&|m| *m
        == Message::Error {
            code: 1,
            text: "camera lost".into()
        }));
    assert!(seen(&|m| matches!(m, Message::Status(s)
        if s.fps_in_centi == 3000 && s.fps_out_centi == 2950 && s.drops == 3
            && s.camera == CameraState::Lost && s.mode == Mode::Streaming)));
    sink.shutdown();
    sim.stop();
    drop(pty.hold);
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
        &calibration(),
    )
    .unwrap();
    sink.offer(5, 50, &detection(200, 5));
    let stats = sink.shutdown();
    assert_eq!(stats.acked, 1, "{stats:?}");
    assert_eq!(sim.wait_for(1, Duration::from_secs(1)).len(), 1);
    sim.stop();
    drop(pty.hold);
}

#[test]
fn streaming_rate_limit_holds_and_the_rest_is_superseded() {
    let pty = pty_pair().unwrap();
    let sim = SimThread::start(Box::new(pty.controller), SimOptions::default());
    let sink = SerialSink::start(
        &SerialConfig {
            max_rate_hz: 20.0,
            ..config(pty.path.to_str().unwrap())
        },
        &calibration(),
    )
    .unwrap();
    let d = detection(40, 2);
    let start = Instant::now();
    let mut offered = 0;
    while start.elapsed() < Duration::from_millis(500) {
        sink.offer(offered, offered, &d);
        offered += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    let elapsed = start.elapsed().as_secs_f64();
    let stats = sink.shutdown();
    sim.stop();
    // Starts are at least 50 ms apart; shutdown may flush one more.
    let most = (elapsed * 20.0).floor() as u64 + 2;
    assert!(
        stats.sent <= most,
        "{} results in {elapsed} s: {stats:?}",
        stats.sent
    );
    assert!(stats.sent >= 3, "{stats:?}");
    assert_eq!(stats.sent + stats.superseded, offered, "{stats:?}");
    drop(pty.hold);
}
