//! Bad input as a new user gives it, through the real binary: every case ends in one line
//! naming the file, key or value, with the exit code of the README's table (2 for bad input,
//! 1 for an output that fails while running), never a panic, an abort or a hang.

use honeycombd::source::frame::{encode, PixelFormat, RawFrame};
use honeycombd::source::recording::Writer;
use image::{GrayImage, Luma};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

/// Runs the binary with no config of the machine's and a time limit, so a hang fails the test.
fn honeycombd(args: &[&str]) -> Output {
    let mut child = Command::new(BIN)
        .args(args)
        .env_remove("NOTIFY_SOCKET")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
    std::thread::spawn(move || {
        if done_rx.recv_timeout(Duration::from_secs(60)).is_err() {
            // SAFETY: kill has no memory effects; the pid is our own child.
            unsafe { libc::kill(pid, libc::SIGKILL) };
        }
    });
    let _ = &mut child;
    let out = child.wait_with_output().unwrap();
    let _ = done_tx.send(());
    out
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Exit code `code`, one line on stderr containing every one of `names`, no panic.
fn assert_fails(out: &Output, code: i32, names: &[&str]) {
    let text = stderr(out);
    assert_eq!(out.status.code(), Some(code), "{text}");
    let last = text.trim_end().lines().last().unwrap_or_default();
    for name in names {
        assert!(last.contains(name), "`{name}` not named in: {text}");
    }
    assert!(
        !text.contains("panicked") && !text.contains("backtrace"),
        "{text}"
    );
}

fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A small frame with walls, so detection finds something.
fn grid() -> GrayImage {
    GrayImage::from_fn(120, 90, |x, y| {
        let wall = y % 30 < 3 || x % 40 < 3;
        Luma([if wall { 220 } else { 25 }])
    })
}

fn jpeg_bytes(img: &GrayImage) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 90)
        .encode_image(img)
        .unwrap();
    bytes
}

/// A recording of `seqs.len()` small YUYV frames with the given sequence numbers.
fn recording(dir: &Path, seqs: &[u64]) -> PathBuf {
    let path = dir.join("recording");
    let mut writer = Writer::create(&path).unwrap();
    for (i, &seq) in seqs.iter().enumerate() {
        let frame = RawFrame {
            seq,
            timestamp_us: i as u64 * 33_333,
            format: PixelFormat::Yuyv,
            width: 120,
            height: 90,
            data: encode(&grid(), PixelFormat::Yuyv),
        };
        writer.write(&frame, None).unwrap();
    }
    writer.finish().unwrap();
    path
}

/// The CRC of a PNG chunk (type and data), as the format defines it.
fn png_crc(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                0xEDB8_8320 ^ (crc >> 1)
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

/// A well-formed PNG whose header says `width`×`height` (its pixel data is a small image's,
/// so only a decoder that believes the header allocates the full size).
fn png_claiming(width: u32, height: u32) -> Vec<u8> {
    let mut bytes = Vec::new();
    grid()
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    // Signature (8), IHDR length (4), "IHDR" (4), width, height, 5 more bytes, CRC.
    bytes[16..20].copy_from_slice(&width.to_be_bytes());
    bytes[20..24].copy_from_slice(&height.to_be_bytes());
    let crc = png_crc(&bytes[12..29]);
    bytes[29..33].copy_from_slice(&crc.to_be_bytes());
    bytes
}

#[test]
fn a_frame_over_the_pixel_limit_is_refused_before_decoding_even_with_little_memory() {
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.png");
    std::fs::write(&big, png_claiming(20_000, 20_000)).unwrap();
    // Under a 1 GB address-space limit, a decoder that allocated the frame would abort.
    let started = Instant::now();
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 1000000; exec {BIN} detect {}",
            big.display()
        ))
        .output()
        .unwrap();
    assert_fails(&out, 2, &["big.png", "20000x20000", "max_frame_pixels"]);
    assert!(started.elapsed() < Duration::from_secs(10));
    // The limit is the config's.
    let config = dir.path().join("small.toml");
    std::fs::write(&config, "[pipeline]\nmax_frame_pixels = 100\n").unwrap();
    let small = dir.path().join("small.png");
    grid().save(&small).unwrap();
    let out = honeycombd(&["detect", "--config", path_str(&config), path_str(&small)]);
    assert_fails(&out, 2, &["small.png", "120x90", "max_frame_pixels"]);
    // The same rule in a replay: every frame over the limit, so the replay fails.
    let out = honeycombd(&["replay", path_str(&big)]);
    assert_fails(&out, 2, &["big.png"]);
}

#[test]
fn a_truncated_jpeg_is_bad_input_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = jpeg_bytes(&grid());
    bytes.truncate(bytes.len() / 2);
    let cut = dir.path().join("cut.jpg");
    std::fs::write(&cut, bytes).unwrap();
    for args in [vec!["detect"], vec!["tune"], vec!["replay"]] {
        let mut args = args;
        args.push(path_str(&cut));
        let out = honeycombd(&args);
        assert_fails(&out, 2, &["cut.jpg"]);
        assert!(out.stdout.is_empty(), "{args:?} wrote partial output");
    }
}

#[test]
fn a_source_whose_every_frame_is_bad_stops_with_an_error_instead_of_spinning() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("text.png");
    std::fs::write(&text, "not an image at all\n").unwrap();
    let started = Instant::now();
    let out = honeycombd(&["replay", path_str(&text), "--loop"]);
    assert_fails(&out, 2, &["text.png"]);
    assert!(started.elapsed() < Duration::from_secs(10));
    // Without --loop too: no result at all is not a success.
    let out = honeycombd(&["replay", path_str(&text)]);
    assert_fails(&out, 2, &["text.png"]);
}

#[test]
fn sequence_numbers_never_wrap_under_loop() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path(), &[u64::MAX - 1, u64::MAX]);
    let out = honeycombd(&["replay", path_str(&rec), "--loop", "--json", "-"]);
    assert_fails(&out, 2, &["u64"]);
    let seqs: Vec<u64> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["seq"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(seqs, vec![u64::MAX - 1, u64::MAX]);
}

#[test]
fn not_a_number_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    for (section, key) in [
        ("recipe.graph", "threshold_scale"),
        ("pipeline", "stats_interval_s"),
        ("serial", "max_rate_hz"),
        ("calibration", "mm_per_px"),
    ] {
        for value in ["nan", "inf"] {
            let config = dir.path().join("nan.toml");
            std::fs::write(&config, format!("[{section}]\n{key} = {value}\n")).unwrap();
            let out = honeycombd(&["check-config", path_str(&config)]);
            assert_fails(&out, 2, &["nan.toml", &format!("{section}.{key}")]);
        }
    }
}

#[test]
fn exit_codes_and_messages_follow_the_readme_table() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.png");
    grid().save(&good).unwrap();

    // An output that fails while writing is exit 1 and named, on stdout or in a file alike.
    let full = std::fs::File::create("/dev/full").unwrap();
    let out = Command::new(BIN)
        .args(["detect", path_str(&good)])
        .stdout(full)
        .output()
        .unwrap();
    assert_fails(&out, 1, &["stdout"]);
    let out = honeycombd(&["detect", path_str(&good), "--json", "/dev/full"]);
    assert_fails(&out, 1, &["/dev/full"]);
    // An output path that cannot be created is a bad value: exit 2.
    let out = honeycombd(&[
        "detect",
        path_str(&good),
        "--json",
        "/nonexistent/dir/x.json",
    ]);
    assert_fails(&out, 2, &["/nonexistent/dir/x.json"]);
    // An overlay path that is a directory.
    let out = honeycombd(&["detect", path_str(&good), "--overlay", path_str(dir.path())]);
    assert_fails(&out, 2, &["--overlay", "directory"]);

    // A device is not "no such file".
    let out = honeycombd(&["replay", "/dev/null"]);
    assert_fails(&out, 2, &["/dev/null", "not"]);
    assert!(!stderr(&out).contains("no such file"), "{}", stderr(&out));

    // A directory named as a frame file is not "missing".
    let rec = recording(dir.path(), &[0, 1]);
    let index = rec.join("index.tsv");
    let text = std::fs::read_to_string(&index).unwrap();
    let first_file = text
        .lines()
        .nth(2)
        .unwrap()
        .split('\t')
        .nth(5)
        .unwrap()
        .to_string();
    std::fs::remove_file(rec.join(&first_file)).unwrap();
    std::fs::create_dir(rec.join(&first_file)).unwrap();
    let out = honeycombd(&["replay", path_str(&rec)]);
    assert_fails(&out, 2, &[&first_file, "not a regular file"]);
    assert!(!stderr(&out).contains("missing"), "{}", stderr(&out));

    // A negative count names the allowed range.
    let config = dir.path().join("workers.toml");
    std::fs::write(&config, "[pipeline]\nworkers = -1\n").unwrap();
    let out = honeycombd(&["check-config", path_str(&config)]);
    assert_fails(&out, 2, &["pipeline.workers", "0..=256"]);

    // A device that is no camera, named to `devices` or `record`.
    let recorded = dir.path().join("r");
    for args in [
        vec!["devices", "/dev/null"],
        vec![
            "record",
            "--device",
            "/dev/null",
            "--frames",
            "1",
            "--out",
            path_str(&recorded),
        ],
    ] {
        let out = honeycombd(&args);
        assert_fails(&out, 2, &["/dev/null", "not a V4L2 device"]);
    }

    // The tools refuse the baud rates the config refuses.
    for tool in ["controller-sim", "listen"] {
        let out = honeycombd(&[tool, "--port", "/dev/null", "--baud", "0"]);
        assert_fails(&out, 2, &["--baud", "0"]);
    }
}

#[test]
fn check_config_warns_about_an_output_directory_that_does_not_exist() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("out.toml");
    std::fs::write(
        &config,
        "[output]\njson = \"/nonexistent/a/results.jsonl\"\noverlay = \"/nonexistent/b/o.png\"\n",
    )
    .unwrap();
    let out = honeycombd(&["check-config", path_str(&config)]);
    let text = stderr(&out);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(
        text.contains("output.json") && text.contains("/nonexistent/a"),
        "{text}"
    );
    assert!(
        text.contains("output.overlay") && text.contains("/nonexistent/b"),
        "{text}"
    );
}

#[test]
fn a_failing_json_output_is_logged_once_and_detection_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let rec = recording(dir.path(), &(0..12).collect::<Vec<_>>());
    let out = honeycombd(&["replay", path_str(&rec), "--json", "/dev/full"]);
    let text = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert_eq!(
        text.lines().filter(|l| l.contains("/dev/full")).count(),
        2,
        "the first failure and the final error, nothing per frame: {text}"
    );
    // Every frame was still detected, and the message says none of the results got out.
    assert!(text.contains("12 of 12 results not written"), "{text}");
}
