//! `honeycombd controller-sim` and `honeycombd listen` as programs: real binaries on kernel
//! ptys, their `--json` output checked node by node, and their errors on bad input.

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::{pty_pair, SerialConfig, SerialSink};
use honeycombd::recipe::detection::{Detection, Node};
use serialport::SerialPort;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

/// Joins the master sides of two pty pairs, so that two programs can each open a device path.
fn bridge(
    mut a: serialport::TTYPort,
    mut b: serialport::TTYPort,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        a.set_timeout(Duration::from_millis(2)).unwrap();
        b.set_timeout(Duration::from_millis(2)).unwrap();
        let mut buf = [0u8; 4096];
        while !stop.load(Ordering::Relaxed) {
            if let Ok(n) = a.read(&mut buf) {
                let _ = b.write_all(&buf[..n]);
            }
            if let Ok(n) = b.read(&mut buf) {
                let _ = a.write_all(&buf[..n]);
            }
        }
    })
}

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
fn controller_sim_prints_one_json_line_per_result() {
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
        max_rate_hz: 0.0,
        reopen_min_ms: 10,
        ..SerialConfig::default()
    };
    let mapping = Mapping::new(&CalibrationConfig {
        mm_per_px: 0.25,
        origin_mm: [100.0, 50.0],
        ..CalibrationConfig::default()
    })
    .unwrap();
    let sink = SerialSink::start(&config, &SharedMapping::new(mapping)).unwrap();
    let detection = Detection {
        nodes: (0..150)
            .map(|i| Node {
                id: i * 2,
                x: i as f64 * 3.3,
                y: 700.0 - i as f64 * 1.7,
                degree: 3,
                x_mm: None,
                y_mm: None,
            })
            .collect(),
        ..Detection::default()
    };
    sink.offer(41, 123_456, &detection);
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    sink.offer(42, 123_999, &Detection::default());
    let second = lines.next().unwrap().unwrap();
    let _ = child.kill();
    let _ = child.wait();
    drop(sink);
    stop.store(true, Ordering::Relaxed);
    line.join().unwrap();

    let v: serde_json::Value = serde_json::from_str(&first).unwrap();
    assert_eq!(v["frame"], 41);
    assert_eq!(v["timestamp_us"], 123_456);
    assert!(v["seq"].is_u64());
    let nodes = v["nodes"].as_array().unwrap();
    assert_eq!(nodes.len(), 150);
    for (got, sent) in nodes.iter().zip(&detection.nodes) {
        assert_eq!(got["id"], sent.id);
        assert_eq!(got["degree"], 3);
        let x = got["x_mm"].as_f64().unwrap();
        let y = got["y_mm"].as_f64().unwrap();
        assert!((x - (100.0 + 0.25 * sent.x)).abs() <= 0.005 + 1e-9, "{got}");
        assert!((y - (50.0 + 0.25 * sent.y)).abs() <= 0.005 + 1e-9, "{got}");
    }
    let v: serde_json::Value = serde_json::from_str(&second).unwrap();
    assert_eq!(
        (v["frame"].as_u64(), v["nodes"].as_array().map(Vec::len)),
        (Some(42), Some(0))
    );
    drop((daemon.hold, controller.hold));
}

#[test]
fn listen_decodes_traffic() {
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
    bytes.extend(
        honeycombd::link::protocol::encode(
            9,
            &honeycombd::link::protocol::Message::Ping { token: 77 },
        )
        .unwrap(),
    );
    pty.controller.write_all(&bytes).unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let damaged = lines.next().unwrap().unwrap();
    let _hex = lines.next().unwrap().unwrap();
    let ping = lines.next().unwrap().unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(damaged.contains("damaged"), "{damaged}");
    assert!(
        ping.contains("seq     9") && ping.contains("PING 77"),
        "{ping}"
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
