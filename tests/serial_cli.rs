//! `honeycombd controller-sim` and `honeycombd listen` as programs: real binaries on kernel
//! ptys, their `--json` output checked node by node, and their errors on bad input.

mod pty_bridge;
use pty_bridge::bridge;

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::mapwire::{Transfer, WireMap};
use honeycombd::link::protocol::{encode, Message};
use honeycombd::link::sim::testmap;
use honeycombd::link::{pty_pair, SerialConfig, SerialSink};
use honeycombd::map::MapUpdate;
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The default calibration, shared as the daemon shares it with its workers.
fn mapping() -> SharedMapping {
    SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap())
}

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

/// Kills the child if the test has not finished with it in time, so a broken tool fails the
/// test instead of hanging CI on a read of its output.
fn watchdog(child: &std::process::Child) {
    let pid = child.id() as libc::pid_t;
    std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs(20));
        // SAFETY: kill has no memory effects; the pid is our own child.
        unsafe { libc::kill(pid, libc::SIGKILL) };
    });
}

#[test]
fn controller_sim_prints_one_json_line_per_map_version() {
    let daemon = pty_pair().unwrap();
    let controller = pty_pair().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let line = bridge(daemon.controller, controller.controller, Arc::clone(&stop));
    let mut child = Command::new(BIN)
        .args(["controller-sim", "--json", "--port"])
        .arg(&controller.path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    watchdog(&child);
    let config = SerialConfig {
        port: daemon.path.to_string_lossy().into_owned(),
        ack_timeout_ms: 50,
        reopen_min_ms: 10,
        ..SerialConfig::default()
    };
    let sink = SerialSink::start(&config, &mapping()).unwrap();
    let v1 = testmap::honeycomb(5, 300, 9);
    let v2 = testmap::evolve(&v1, &mut testmap::Rng(4));
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut got = Vec::new();
    for snapshot in [&v1, &v2] {
        sink.offer_map(&MapUpdate {
            snapshot: Arc::new(snapshot.clone()),
            delta: None,
        });
        got.push(lines.next().unwrap().unwrap());
    }
    let _ = child.kill();
    let _ = child.wait();
    drop(sink);
    stop.store(true, Ordering::Relaxed);
    line.join().unwrap();

    for (line, sent) in got.iter().zip([&v1, &v2]) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        assert_eq!(
            (v["map"].as_u64(), v["version"].as_u64()),
            (Some(5), Some(sent.version as u64))
        );
        let nodes = v["nodes"].as_array().unwrap();
        assert_eq!(nodes.len(), sent.nodes.len());
        for (got, sent) in nodes.iter().zip(&sent.nodes) {
            assert_eq!(
                (got["id"].as_u64(), got["degree"].as_u64()),
                (Some(sent.id as u64), Some(sent.degree as u64))
            );
            let x = got["x_mm"].as_f64().unwrap();
            let y = got["y_mm"].as_f64().unwrap();
            assert!((x - sent.x_mm).abs() <= 0.005 + 1e-9, "{got}");
            assert!((y - sent.y_mm).abs() <= 0.005 + 1e-9, "{got}");
        }
        let walls: Vec<(u64, u64)> = v["walls"]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| (w["a"].as_u64().unwrap(), w["b"].as_u64().unwrap()))
            .collect();
        let want: Vec<(u64, u64)> = sent
            .walls
            .iter()
            .map(|w| (w.a as u64, w.b as u64))
            .collect();
        assert_eq!(walls, want);
    }
    drop((daemon.hold, controller.hold));
}

#[test]
fn listen_decodes_traffic_and_follows_the_map() {
    let mut pty = pty_pair().unwrap();
    let mut child = Command::new(BIN)
        .args(["listen", "--hex", "--port"])
        .arg(&pty.path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    watchdog(&child);
    // Give listen time to open the port before anything is written.
    std::thread::sleep(Duration::from_millis(300));
    let mut bytes = vec![0x55, 0x66, 0x00];
    bytes.extend(encode(9, &Message::Ping { token: 77 }).unwrap());
    // A whole map in two chunks: listen follows it and prints the version once complete.
    let map = WireMap::from_snapshot(&testmap::honeycomb(7, 40, 3));
    let mut transfer = Transfer::whole(&map).unwrap();
    let half = transfer.body.len() / 2;
    let first = transfer.chunk(half);
    transfer.acked = half;
    for (seq, chunk) in [(10, first), (11, transfer.chunk(1000))] {
        bytes.extend(encode(seq, &Message::Map(chunk)).unwrap());
    }
    pty.controller.write_all(&bytes).unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let mut next = || lines.next().unwrap().unwrap();
    let damaged = next();
    let _hex = next();
    let ping = next();
    let _hex = next();
    // The map line comes right after the frame that completed it, before its hex.
    let (chunk1, _, chunk2, whole) = (next(), next(), next(), next());
    let _ = child.kill();
    let _ = child.wait();
    assert!(damaged.contains("damaged"), "{damaged}");
    assert!(
        ping.contains("seq     9") && ping.contains("PING 77"),
        "{ping}"
    );
    assert!(chunk1.contains("MAP 7 whole v1 bytes 0.."), "{chunk1}");
    assert!(chunk2.contains("seq    11"), "{chunk2}");
    assert!(
        whole.contains(&format!(
            "map 7 v1 (whole): 40 nodes, {} walls",
            map.walls.len()
        )),
        "{whole}"
    );
}

#[test]
fn missing_port_is_a_one_line_input_error() {
    for tool in ["controller-sim", "listen"] {
        let out = Command::new(BIN)
            .args([tool, "--port", "/nonexistent/ttyNOPE"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{tool}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim().lines().count(), 1, "{err}");
        assert!(err.contains("/nonexistent/ttyNOPE"), "{err}");
    }
    let out = Command::new(BIN)
        .args([
            "controller-sim",
            "--port",
            "/dev/null",
            "--drop-acks",
            "150%",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("150%"));
}
