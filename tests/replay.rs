//! The daemon's replay path end to end, through the real binary: bundled recordings give the
//! same nodes as `detect`, corrupt frames are counted and skipped, slow workers make capture
//! drop frames instead of slowing down, and SIGTERM stops it cleanly with the last result out.

use honeycombd::recipe::detection::Detection;
use honeycombd::recipe::{detector, RecipeConfig, Trace};
use honeycombd::source::recording::{Replay, ReplayOptions};
use honeycombd::source::{Next, Source};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn bundled_recordings() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(repo("recordings"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("index.tsv").is_file())
        .collect();
    dirs.sort();
    assert!(
        dirs.len() >= 2,
        "recordings/ must hold at least two recordings"
    );
    dirs
}

/// Every frame of a recording decoded and detected in this process, in order.
fn detect_in_process(dir: &Path) -> Vec<(u64, Detection)> {
    let mut source = Replay::open(dir, ReplayOptions::default()).unwrap();
    let mut recipe = detector(&RecipeConfig::default(), None).unwrap();
    let mut out = Vec::new();
    loop {
        match source.next().unwrap() {
            Next::Frame(f) => {
                let gray = f.to_gray().unwrap();
                out.push((f.seq, recipe.detect(&gray, &mut Trace::default())));
            }
            Next::End => break,
            Next::Idle => {}
            Next::Bad { seq, reason } => panic!("bundled frame {seq} is bad: {reason}"),
        }
    }
    out
}

fn replay_json(args: &[&str]) -> (std::process::Output, Vec<Value>) {
    let out = Command::new(BIN)
        .arg("replay")
        .args(args)
        .args(["--json", "-"])
        .env("HONEYCOMBD_LOG", "warn")
        .output()
        .unwrap();
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    (out, lines)
}

#[test]
fn replay_of_each_bundled_recording_matches_detection_frame_by_frame() {
    for dir in bundled_recordings() {
        let expected = detect_in_process(&dir);
        let (out, lines) = replay_json(&[dir.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(
            lines.len(),
            expected.len(),
            "{}: frames missing",
            dir.display()
        );
        for (line, (seq, det)) in lines.iter().zip(&expected) {
            assert_eq!(line["seq"].as_u64(), Some(*seq));
            let nodes: Vec<(f64, f64)> = line["nodes"]
                .as_array()
                .unwrap()
                .iter()
                .map(|n| (n["x"].as_f64().unwrap(), n["y"].as_f64().unwrap()))
                .collect();
            let want: Vec<(f64, f64)> = det.nodes.iter().map(|n| (n.x, n.y)).collect();
            assert_eq!(nodes.len(), want.len(), "{} frame {seq}", dir.display());
            // JSON text carries the shortest decimal form; parsing it back may differ in the
            // last bit, so positions are compared to well below any meaningful precision.
            for (got, want) in nodes.iter().zip(&want) {
                let off = (got.0 - want.0).hypot(got.1 - want.1);
                assert!(
                    off < 1e-9,
                    "{} frame {seq}: {got:?} vs {want:?}",
                    dir.display()
                );
            }
            assert!(!want.is_empty() || det.segments.is_empty());
        }
    }
}

fn copy_recording(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, to.join(p.file_name().unwrap())).unwrap();
    }
}

fn frame_files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == ext))
        .collect();
    v.sort();
    v
}

#[test]
fn a_truncated_mjpeg_frame_is_counted_and_the_rest_are_processed() {
    let mjpeg = bundled_recordings()
        .into_iter()
        .find(|d| !frame_files(d, "mjpeg").is_empty())
        .expect("an MJPEG recording");
    let tmp = tempfile::tempdir().unwrap();
    copy_recording(&mjpeg, tmp.path());
    let files = frame_files(tmp.path(), "mjpeg");
    let victim = &files[1];
    let bytes = std::fs::read(victim).unwrap();
    std::fs::write(victim, &bytes[..bytes.len() / 2]).unwrap();
    let (out, lines) = replay_json(&[tmp.path().to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_eq!(
        lines.len(),
        files.len() - 1,
        "only the corrupt frame is missing"
    );
    assert!(
        stderr.contains("rejected") || stderr.contains("bad"),
        "{stderr}"
    );
}

#[test]
fn a_missing_frame_file_or_truncated_index_is_a_clear_error() {
    let dir = &bundled_recordings()[0];
    let tmp = tempfile::tempdir().unwrap();
    copy_recording(dir, tmp.path());
    let index = tmp.path().join("index.tsv");
    let text = std::fs::read_to_string(&index).unwrap();
    std::fs::write(&index, &text[..text.len() - 7]).unwrap();
    let (out, _) = replay_json(&[tmp.path().to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("index.tsv"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
}

/// `honeycombd replay DIR --loop --realtime --json -`: a camera that never ends.
fn looping_replay(dir: &Path) -> Command {
    let mut command = Command::new(BIN);
    command.args([
        "replay",
        dir.to_str().unwrap(),
        "--loop",
        "--realtime",
        "--json",
        "-",
    ]);
    command
}

/// Peak resident memory of a running process in kB.
fn vm_hwm_kb(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .unwrap()
        .parse()
        .unwrap()
}

#[test]
fn slow_workers_drop_frames_and_memory_stays_bounded() {
    let dir = &bundled_recordings()[0];
    let child = looping_replay(dir)
        .env("HONEYCOMBD_TEST_SLOW_WORKER_MS", "200")
        .env("HONEYCOMBD_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The first seconds fill the buffer pool and the allocator's per-thread arenas; after
    // that the peak must stay put however many frames are dropped.
    std::thread::sleep(Duration::from_millis(4000));
    let early = vm_hwm_kb(child.id());
    std::thread::sleep(Duration::from_millis(4000));
    let late = vm_hwm_kb(child.id());
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let last = stderr
        .lines()
        .rev()
        .find(|l| l.contains("stopped:"))
        .unwrap();
    let dropped: u64 = last
        .split("dropped ")
        .nth(1)
        .and_then(|s| s.split(',').next())
        .unwrap()
        .parse()
        .unwrap();
    let results = String::from_utf8_lossy(&out.stdout).lines().count() as u64;
    assert!(
        dropped > results,
        "a 30 frames/s replay must outrun 200 ms workers: {last}"
    );
    assert!(
        late < early + 8 * 1024,
        "peak RSS grew from {early} kB to {late} kB"
    );
}

#[test]
fn sigterm_on_a_looping_replay_exits_0_within_2_s_with_the_last_result_flushed() {
    let dir = &bundled_recordings()[0];
    let mut child = looping_replay(dir)
        .env("HONEYCOMBD_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    // Read on a thread, as a real consumer would: a daemon blocked on a full pipe could not
    // flush and exit, and that would be the test's fault.
    let (first_tx, first_rx) = std::sync::mpsc::channel();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let reader = std::thread::spawn(move || {
        let mut lines = Vec::new();
        for line in stdout.lines() {
            let line = line.unwrap();
            if lines.is_empty() {
                first_tx.send(()).unwrap();
            }
            lines.push(line);
        }
        lines
    });
    first_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("a first result");
    let sent = Instant::now();
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    let took = sent.elapsed();
    assert!(status.success(), "{status}");
    assert!(took < Duration::from_secs(2), "took {took:?}");
    let lines = reader.join().unwrap();
    assert!(!lines.is_empty());
    for line in &lines {
        let v: Value = serde_json::from_str(line).expect("every line whole");
        assert!(v["seq"].is_u64());
    }
}

/// A camera that sends corrupt frames may do so at its full rate: the log must get a line
/// when rejections start and a summary, not one line per frame, while the count of every
/// rejected frame reaches the final statistics and every good frame still comes out.
#[test]
fn a_run_of_corrupt_frames_is_logged_once_and_counted_whole() {
    use honeycombd::source::frame::{encode, PixelFormat, RawFrame};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("rec");
    let mut writer = honeycombd::source::recording::Writer::create(&dir).unwrap();
    let gray =
        image::GrayImage::from_fn(64, 48, |x, y| image::Luma([((x * 7 + y * 3) % 256) as u8]));
    let jpeg = encode(&gray, PixelFormat::Mjpeg);
    let corrupt = 5..35;
    for seq in 0..40u64 {
        let data = if corrupt.contains(&seq) {
            jpeg[..jpeg.len() / 2].to_vec()
        } else {
            jpeg.clone()
        };
        let frame = RawFrame {
            seq,
            timestamp_us: seq * 33_333,
            format: PixelFormat::Mjpeg,
            width: 64,
            height: 48,
            data,
        };
        writer.write(&frame, None).unwrap();
    }
    writer.finish().unwrap();
    let out = Command::new(BIN)
        .args(["replay", dir.to_str().unwrap(), "--json", "-"])
        .env("HONEYCOMBD_LOG", "info")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let seqs: Vec<u64> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<Value>(l).unwrap()["seq"]
                .as_u64()
                .unwrap()
        })
        .collect();
    let good: Vec<u64> = (0..40).filter(|s| !corrupt.contains(s)).collect();
    assert_eq!(seqs, good);
    let rejected_lines = stderr.lines().filter(|l| l.contains("rejected")).count();
    assert!(
        (1..=2).contains(&rejected_lines),
        "{rejected_lines} lines about rejected frames for one run of 30:\n{stderr}"
    );
    assert!(
        stderr.contains("30 frames rejected"),
        "the summary counts them all:\n{stderr}"
    );
    let last = stderr.lines().find(|l| l.contains("stopped:")).unwrap();
    assert!(last.contains("bad 30"), "{last}");
}

#[test]
fn replay_with_serial_opens_the_link_to_the_controller() {
    let recording = bundled_recordings()[0].clone();
    let pty = honeycombd::link::pty_pair().unwrap();
    let (stop, frames) = (Arc::new(AtomicBool::new(false)), Arc::new(Mutex::new(0u64)));
    let controller = {
        let (stop, frames) = (stop.clone(), frames.clone());
        let mut port = pty.controller;
        std::thread::spawn(move || {
            let options = honeycombd::link::sim::SimOptions::default();
            honeycombd::link::sim::run_controller(&mut port, &options, &stop, |event| {
                if let honeycombd::link::sim::Event::Frame(_) = event {
                    *frames.lock().unwrap() += 1;
                }
            })
        })
    };
    let child = Command::new(BIN)
        .arg("replay")
        .arg(&recording)
        .args(["--loop", "--realtime", "--serial"])
        .arg(&pty.path)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while *frames.lock().unwrap() == 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on the child this test spawned and has not reaped.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let out = child.wait_with_output().unwrap();
    stop.store(true, Ordering::Relaxed);
    controller.join().unwrap().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        *frames.lock().unwrap() > 0,
        "the controller heard nothing from `replay --serial`: {stderr}"
    );
    drop(pty.hold);
}
