//! The daemon's conversation with systemd, through the real binary and a real Unix datagram
//! socket standing in for the service manager's `NOTIFY_SOCKET`: READY, then WATCHDOG pings
//! and STATUS lines while results flow, STOPPING and a clean exit on SIGTERM; and no more
//! WATCHDOG pings once the source stalls, though the process is still alive; and `run`
//! without its camera alive and reporting STATUS but never READY, so systemd's start timeout
//! and `Restart=` deal with it.

use honeycombd::source::frame::{encode, PixelFormat, RawFrame};
use honeycombd::source::recording::Writer;
use std::io::Read;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

/// systemd's watchdog interval as the test sets it: the daemon may ping at most every
/// quarter of it, so 400 ms gives pings about every 100 ms.
const WATCHDOG_USEC: &str = "400000";

/// A small recording in the camera's own YUYV format, written with the daemon's recording
/// writer: crops of synthetic frames, small so that detection (and so the orderly stop, which
/// finishes the frames in flight) is quick even in a debug build on a busy machine.
fn small_recording(dir: &Path) -> PathBuf {
    let path = dir.join("recording");
    let mut writer = Writer::create(&path).unwrap();
    for seq in 0..4u64 {
        let (full, _truth) = honeycombd::tools::synth::render("clean", seq + 1).unwrap();
        let (w, h) = (320, 240);
        let crop =
            image::imageops::crop_imm(&full, (full.width() - w) / 2, (full.height() - h) / 2, w, h)
                .to_image();
        let frame = RawFrame {
            seq,
            timestamp_us: seq * 33_333,
            format: PixelFormat::Yuyv,
            width: w,
            height: h,
            data: encode(&crop, PixelFormat::Yuyv),
        };
        writer.write(&frame, None).unwrap();
    }
    writer.finish().unwrap();
    path
}

/// One datagram as received, with when it arrived.
struct Message {
    at: Instant,
    text: String,
}

/// The stand-in service manager: a bound datagram socket in a temp dir, and the daemon it
/// started.
struct Manager {
    socket: UnixDatagram,
    child: Child,
    received: Vec<Message>,
    /// stderr is read on its own thread so a chatty daemon can never block on a full pipe.
    stderr: Option<std::thread::JoinHandle<String>>,
    _dir: tempfile::TempDir,
}

impl Manager {
    /// Starts `honeycombd replay <small recording> --loop` under the fake manager, with a
    /// short statistics interval so STATUS lines come quickly.
    fn start(extra_env: &[(&str, &str)]) -> Manager {
        Manager::spawn(
            |dir| {
                vec![
                    "replay".into(),
                    small_recording(dir).into(),
                    "--loop".into(),
                ]
            },
            "",
            extra_env,
        )
    }

    /// Starts the daemon with the arguments `args` makes in the test's directory, and a config
    /// of `config` plus the short statistics interval.
    fn spawn(
        args: impl FnOnce(&Path) -> Vec<std::ffi::OsString>,
        config: &str,
        extra_env: &[(&str, &str)],
    ) -> Manager {
        let dir = tempfile::tempdir().unwrap();
        let socket_path = dir.path().join("notify");
        let socket = UnixDatagram::bind(&socket_path).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let config_path = dir.path().join("honeycombd.toml");
        let config = format!("[pipeline]\nstats_interval_s = 0.2\n{config}");
        std::fs::write(&config_path, config).unwrap();

        let mut child = Command::new(BIN)
            .args(args(dir.path()))
            .arg("--config")
            .arg(&config_path)
            .env("NOTIFY_SOCKET", &socket_path)
            .env("WATCHDOG_USEC", WATCHDOG_USEC)
            .env_remove("WATCHDOG_PID")
            .env_remove("HONEYCOMBD_LOG")
            .envs(extra_env.iter().copied())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut pipe = child.stderr.take().unwrap();
        let stderr = std::thread::spawn(move || {
            let mut text = String::new();
            let _ = pipe.read_to_string(&mut text);
            text
        });
        Manager {
            socket,
            child,
            received: Vec::new(),
            stderr: Some(stderr),
            _dir: dir,
        }
    }

    /// Receives datagrams until `done` says so or `limit` passes; returns whether `done` did.
    fn receive_until(&mut self, limit: Duration, done: impl Fn(&[Message]) -> bool) -> bool {
        let deadline = Instant::now() + limit;
        let mut buf = [0u8; 4096];
        while Instant::now() < deadline {
            if done(&self.received) {
                return true;
            }
            if let Ok(n) = self.socket.recv(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                self.received.push(Message {
                    at: Instant::now(),
                    text,
                });
            }
            if let Some(status) = self.child.try_wait().unwrap() {
                panic!(
                    "honeycombd exited early with {status}: {}",
                    self.stderr_text()
                );
            }
        }
        done(&self.received)
    }

    fn terminate(&self) {
        let pid = self.child.id() as libc::pid_t;
        // SAFETY: kill(2) with a pid this test spawned and still owns (not yet reaped).
        assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    }

    /// Waits up to `limit` for the daemon to exit; kills it and fails when it does not.
    fn wait_exit(&mut self, limit: Duration) -> std::process::ExitStatus {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("honeycombd did not exit within {limit:?} of SIGTERM");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Everything the daemon wrote to stderr; call it once the daemon has exited.
    fn stderr_text(&mut self) -> String {
        self.stderr
            .take()
            .map(|reader| reader.join().unwrap())
            .unwrap_or_default()
    }
}

impl Drop for Manager {
    fn drop(&mut self) {
        // A failed assertion must not leave a looping daemon behind.
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn count(messages: &[Message], text: &str) -> usize {
    messages.iter().filter(|m| m.text == text).count()
}

fn statuses(messages: &[Message]) -> impl Iterator<Item = &Message> {
    messages.iter().filter(|m| m.text.starts_with("STATUS="))
}

/// Results delivered so far, from a STATUS line's "frames N in M out".
fn frames_out(status: &str) -> Option<u64> {
    let words: Vec<&str> = status.split_whitespace().collect();
    words
        .windows(5)
        .find(|w| w[0] == "frames" && w[2] == "in" && w[4].starts_with("out"))
        .and_then(|w| w[3].parse().ok())
}

#[test]
fn looping_replay_tells_systemd_ready_watchdog_status_and_stopping() {
    let mut manager = Manager::start(&[]);
    let alive = manager.receive_until(Duration::from_secs(30), |m| {
        count(m, "READY=1") == 1
            && count(m, "WATCHDOG=1") >= 5
            && statuses(m).count() >= 2
            && statuses(m).filter_map(|s| frames_out(&s.text)).max() >= Some(20)
    });
    assert!(
        alive,
        "expected READY=1, 5 WATCHDOG=1 and STATUS= lines up to 20 results within 30 s, got {:?}",
        manager.received.iter().map(|m| &m.text).collect::<Vec<_>>()
    );
    // READY comes with the first result, before any watchdog ping.
    let first = |text: &str| manager.received.iter().position(|m| m.text == text);
    assert!(first("READY=1") < first("WATCHDOG=1"));
    let status = statuses(&manager.received).last().unwrap().text.clone();
    assert!(status.contains("fps"), "{status}");
    assert!(!status.contains('\n'), "{status}");

    let sigterm_at = Instant::now();
    manager.terminate();
    let stopping = manager.receive_until(Duration::from_secs(2), |m| {
        m.iter()
            .any(|m| m.text == "STOPPING=1" && m.at >= sigterm_at)
    });
    assert!(stopping, "no STOPPING=1 within 2 s of SIGTERM");
    let status = manager.wait_exit(Duration::from_secs(2).saturating_sub(sigterm_at.elapsed()));
    assert_eq!(status.code(), Some(0), "{}", manager.stderr_text());

    // stderr is a pipe here, as it is under systemd: journal lines, each with a syslog
    // priority prefix and no timestamp of its own, and at the default level nothing per
    // frame: besides the statistics lines only a few start and stop events for 20+ results.
    let stderr = manager.stderr_text();
    assert!(!stderr.is_empty(), "the daemon logged nothing");
    let events = stderr.lines().filter(|l| !l.contains(" fps ")).count();
    assert!(
        events <= 5,
        "{events} non-statistics lines at the default level:\n{stderr}"
    );
    for line in stderr.lines() {
        let prefix = line.as_bytes();
        assert!(
            prefix.len() > 3
                && prefix[0] == b'<'
                && (b'0'..=b'7').contains(&prefix[1])
                && prefix[2] == b'>',
            "not a journal line: {line:?}"
        );
        assert!(
            !line[3..].starts_with(|c: char| c.is_ascii_digit()),
            "journal line carries its own timestamp: {line:?}"
        );
    }
}

#[test]
fn watchdog_pings_stop_when_the_source_stalls() {
    let mut manager = Manager::start(&[("HONEYCOMBD_TEST_STALL_AFTER_FRAMES", "3")]);
    // The first results ping; the source then stalls but the process lives on and keeps
    // reporting STATUS. Watch for 3 s after the first ping, far beyond the 400 ms watchdog
    // interval.
    assert!(
        manager.receive_until(Duration::from_secs(30), |m| count(m, "WATCHDOG=1") >= 1),
        "the first results sent no WATCHDOG=1 within 30 s"
    );
    let ready = manager.received.iter().find(|m| m.text == "READY=1");
    let ready_at = ready.expect("READY=1 with the first results").at;
    manager.receive_until(Duration::from_secs(3), |_| false);
    let watch_end = Instant::now();

    let pings: Vec<Instant> = manager
        .received
        .iter()
        .filter(|m| m.text == "WATCHDOG=1")
        .map(|m| m.at)
        .collect();
    let last_ping = *pings.last().unwrap();
    // The other two frames follow within a frame time; the rest of the window has to be
    // silent, far longer than systemd would wait before killing the service.
    let silence = watch_end - last_ping;
    assert!(
        silence > Duration::from_millis(1500),
        "WATCHDOG=1 went on after the source stalled: {} pings, last {:?} after READY",
        pings.len(),
        last_ping - ready_at
    );
    let statuses_while_silent = statuses(&manager.received)
        .filter(|m| m.at > last_ping)
        .count();
    assert!(
        statuses_while_silent >= 2,
        "the stalled daemon should still be alive and reporting STATUS, got {statuses_while_silent}"
    );

    // A stalled source must not keep the daemon from stopping.
    manager.terminate();
    let status = manager.wait_exit(Duration::from_secs(2));
    assert_eq!(status.code(), Some(0), "{}", manager.stderr_text());
}

#[test]
fn run_without_its_camera_reports_status_but_never_ready_or_watchdog() {
    let mut manager = Manager::spawn(
        |_| vec!["run".into()],
        "[camera]\ndevice = \"/dev/video-not-plugged-in\"\n",
        &[],
    );
    // Far beyond the 400 ms watchdog interval: a ready daemon would have pinged by now.
    manager.receive_until(Duration::from_secs(3), |_| false);
    let texts: Vec<&str> = manager.received.iter().map(|m| m.text.as_str()).collect();
    assert_eq!(count(&manager.received, "READY=1"), 0, "{texts:?}");
    assert_eq!(count(&manager.received, "WATCHDOG=1"), 0, "{texts:?}");
    assert!(
        statuses(&manager.received)
            .any(|s| s.text.contains("camera lost") || s.text.contains("camera reopening")),
        "STATUS should say what the daemon waits for: {texts:?}"
    );
    manager.terminate();
    let status = manager.wait_exit(Duration::from_secs(2));
    assert_eq!(status.code(), Some(0), "{}", manager.stderr_text());
}
