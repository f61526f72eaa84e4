//! Recordings: write with `recording::Writer`, read back with `recording::Replay`, in the
//! camera formats; corrupt frames, truncated indexes and missing files.

use honeycombd::source::frame::{encode, PixelFormat, RawFrame};
use honeycombd::source::recording::{Replay, ReplayOptions, Writer, INDEX_FILE};
use honeycombd::source::{Next, Source};
use honeycombd::tools::truth::{Truth, TruthNode};
use image::GrayImage;
use std::path::Path;
use std::time::{Duration, Instant};

const W: u32 = 96;
const H: u32 = 64;

/// Dark walls on a light background, shifted per frame so frames differ.
fn frame_image(k: u32) -> GrayImage {
    GrayImage::from_fn(W, H, |x, y| {
        let wall = (x + 3 * k) % 24 < 3 || (y + 2 * k) % 20 < 2;
        image::Luma([if wall { 40 } else { 200 - (x % 7) as u8 * 5 }])
    })
}

fn truth(k: u32) -> Truth {
    Truth {
        width: W,
        height: H,
        preset: "test".into(),
        seed: k as u64,
        cell_size_px: 24.0,
        wall_px: 3.0,
        nodes: vec![TruthNode {
            id: 0,
            x: k as f64,
            y: 2.5,
            degree: 3,
        }],
        edges: vec![],
        params: serde_json::Value::Null,
    }
}

/// Writes `n` frames 50 ms apart with truth, returning the source images.
fn write_recording(dir: &Path, format: PixelFormat, n: u32) -> Vec<GrayImage> {
    let mut writer = Writer::create(dir).unwrap();
    let images: Vec<GrayImage> = (0..n).map(frame_image).collect();
    for (k, img) in images.iter().enumerate() {
        let frame = RawFrame {
            seq: k as u64,
            timestamp_us: 1_000_000 + k as u64 * 50_000,
            format,
            width: W,
            height: H,
            data: encode(img, format),
        };
        writer.write(&frame, Some(&truth(k as u32))).unwrap();
    }
    assert_eq!(writer.frames(), n as u64);
    writer.finish().unwrap();
    images
}

/// Every poll of a finite replay until `End`.
fn drain(replay: &mut Replay) -> Vec<Next> {
    let mut out = Vec::new();
    loop {
        match replay.next().unwrap() {
            Next::End => return out,
            Next::Idle => {}
            other => out.push(other),
        }
    }
}

fn frames(nexts: Vec<Next>) -> Vec<RawFrame> {
    nexts
        .into_iter()
        .map(|n| match n {
            Next::Frame(f) => f,
            other => panic!("expected a frame, got {other:?}"),
        })
        .collect()
}

fn error_of(path: &Path) -> String {
    format!(
        "{:#}",
        Replay::open(path, ReplayOptions::default()).unwrap_err()
    )
}

#[test]
fn yuyv_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    let images = write_recording(dir.path(), PixelFormat::Yuyv, 4);
    let mut replay = Replay::open(dir.path(), ReplayOptions::default()).unwrap();
    assert_eq!(replay.len(), 4);
    let got = frames(drain(&mut replay));
    assert_eq!(got.len(), 4);
    for (k, (frame, img)) in got.iter().zip(&images).enumerate() {
        assert_eq!(frame.seq, k as u64);
        assert_eq!(frame.timestamp_us, 1_000_000 + k as u64 * 50_000);
        assert_eq!(frame.format, PixelFormat::Yuyv);
        assert_eq!(frame.data.len(), (W * H * 2) as usize);
        assert_eq!(&frame.to_gray().unwrap(), img);
    }
    assert_eq!(replay.state().to_string(), "ended");
    assert_eq!(replay.counters().bad, 0);
}

#[test]
fn mjpeg_round_trip_keeps_the_camera_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let images = write_recording(dir.path(), PixelFormat::Mjpeg, 3);
    let got = frames(drain(
        &mut Replay::open(dir.path(), ReplayOptions::default()).unwrap(),
    ));
    assert_eq!(got.len(), 3);
    for (frame, img) in got.iter().zip(&images) {
        // The replayed bytes are the encoded bytes, so they decode to the same image...
        assert_eq!(frame.data, encode(img, PixelFormat::Mjpeg));
        let decoded = frame.to_gray().unwrap();
        // ...which is the source up to JPEG loss.
        let mean_error = decoded
            .as_raw()
            .iter()
            .zip(img.as_raw())
            .map(|(&a, &b)| a.abs_diff(b) as f64)
            .sum::<f64>()
            / (W * H) as f64;
        assert!(mean_error < 3.0, "mean error {mean_error}");
    }
}

#[test]
fn truth_is_found_for_every_frame_and_every_loop() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Grey, 3);
    let replay = Replay::open(
        dir.path(),
        ReplayOptions {
            looping: true,
            ..Default::default()
        },
    )
    .unwrap();
    for seq in 0..7u64 {
        let t = replay.truth(seq).unwrap().expect("truth present");
        assert_eq!(t.seed, seq % 3);
    }
}

#[test]
fn looping_keeps_seq_and_timestamps_increasing() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Grey, 3);
    let mut replay = Replay::open(
        dir.path(),
        ReplayOptions {
            looping: true,
            ..Default::default()
        },
    )
    .unwrap();
    let mut seqs = Vec::new();
    let mut times = Vec::new();
    while seqs.len() < 8 {
        if let Next::Frame(f) = replay.next().unwrap() {
            seqs.push(f.seq);
            times.push(f.timestamp_us);
        }
    }
    assert_eq!(seqs, (0..8).collect::<Vec<u64>>());
    assert!(times.windows(2).all(|w| w[1] > w[0]), "{times:?}");
    // One frame interval (50 ms) between the last frame of a loop and the first of the next.
    assert_eq!(times[3] - times[2], 50_000);
}

#[test]
fn realtime_keeps_the_recorded_timing() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Grey, 4);
    let mut replay = Replay::open(
        dir.path(),
        ReplayOptions {
            realtime: true,
            ..Default::default()
        },
    )
    .unwrap();
    let started = Instant::now();
    assert_eq!(frames(drain(&mut replay)).len(), 4);
    // Frames are 50 ms apart: the last one is due 150 ms after the first.
    assert!(started.elapsed() >= Duration::from_millis(150));
}

#[test]
fn a_truncated_mjpeg_frame_is_bad_and_the_rest_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let mut writer = Writer::create(dir.path()).unwrap();
    for k in 0..4u32 {
        let mut data = encode(&frame_image(k), PixelFormat::Mjpeg);
        if k == 1 {
            // What a camera delivers when a USB transfer is cut short.
            data.truncate(data.len() * 2 / 3);
        }
        let frame = RawFrame {
            seq: k as u64,
            timestamp_us: k as u64 * 33_000,
            format: PixelFormat::Mjpeg,
            width: W,
            height: H,
            data,
        };
        writer.write(&frame, None).unwrap();
    }
    writer.finish().unwrap();
    let mut replay = Replay::open(dir.path(), ReplayOptions::default()).unwrap();
    let got = drain(&mut replay);
    assert_eq!(got.len(), 4);
    assert!(
        matches!(&got[1], Next::Bad { seq: 1, reason } if reason.contains("00000001.mjpeg") && reason.contains("truncated")),
        "{:?}",
        got[1]
    );
    for k in [0, 2, 3] {
        match &got[k] {
            Next::Frame(f) => assert!(f.to_gray().is_ok()),
            other => panic!("frame {k}: {other:?}"),
        }
    }
    assert_eq!(replay.counters().bad, 1);
}

#[test]
fn a_yuyv_frame_of_the_wrong_size_is_bad() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Yuyv, 3);
    // Rewrite frame 2's file shorter; the index still names its recorded size.
    let path = dir.path().join("00000002.yuyv");
    let short = std::fs::read(&path).unwrap()[..1000].to_vec();
    std::fs::write(&path, short).unwrap();
    let mut replay = Replay::open(dir.path(), ReplayOptions::default()).unwrap();
    let got = drain(&mut replay);
    assert!(matches!(&got[0], Next::Frame(_)));
    assert!(matches!(&got[1], Next::Frame(_)));
    match &got[2] {
        Next::Bad { seq: 2, reason } => {
            assert!(reason.contains("1000 bytes"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(replay.counters().bad, 1);
}

#[test]
fn a_truncated_index_is_an_error_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Grey, 3);
    let index = dir.path().join(INDEX_FILE);
    let text = std::fs::read_to_string(&index).unwrap();
    std::fs::write(&index, &text[..text.len() - 10]).unwrap();
    let err = error_of(dir.path());
    assert!(err.contains("index.tsv line 5"), "{err}");
    assert!(err.contains("truncated"), "{err}");
}

#[test]
fn a_missing_frame_file_is_an_error_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Mjpeg, 3);
    std::fs::remove_file(dir.path().join("00000001.mjpeg")).unwrap();
    let err = error_of(dir.path());
    assert!(err.contains("00000001.mjpeg"), "{err}");
    assert!(err.contains("missing frame file"), "{err}");
    assert!(err.contains("index.tsv line 4"), "{err}");
}

#[test]
fn malformed_index_lines_are_named() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Grey, 2);
    let index = dir.path().join(INDEX_FILE);
    let good = std::fs::read_to_string(&index).unwrap();
    for (bad, expect) in [
        (
            good.replace("\tGREY\t", "\tNV12\t"),
            "unknown pixel format `NV12`",
        ),
        (
            good.replace("\t96\t", "\tninety\t"),
            "field `width`: `ninety`",
        ),
        (
            good.replace("# honeycombd recording 1", "# honeycombd recording 9"),
            "unsupported version",
        ),
        (
            good.replacen("00000001.grey", "../etc/passwd", 1),
            "not a file name inside",
        ),
        (
            good.replace("\n1\t", "\n0\t"),
            "seq 0 does not follow seq 0",
        ),
    ] {
        std::fs::write(&index, &bad).unwrap();
        let err = error_of(dir.path());
        assert!(err.contains(expect), "want `{expect}` in: {err}");
        assert!(err.contains("index.tsv line"), "{err}");
    }
}

#[test]
fn writer_refuses_an_existing_recording() {
    let dir = tempfile::tempdir().unwrap();
    write_recording(dir.path(), PixelFormat::Grey, 1);
    let err = Writer::create(dir.path()).unwrap_err();
    assert!(format!("{err:#}").contains("index.tsv"), "{err:#}");
}

#[test]
fn image_directories_and_single_images_replay_as_grey_frames() {
    let dir = tempfile::tempdir().unwrap();
    for k in 0..3u32 {
        frame_image(k)
            .save(dir.path().join(format!("img_{k}.png")))
            .unwrap();
    }
    std::fs::write(
        dir.path().join("img_1.truth.json"),
        serde_json::to_string(&truth(7)).unwrap(),
    )
    .unwrap();
    // Not an image: ignored. A corrupt image: a bad frame.
    std::fs::write(dir.path().join("notes.txt"), "hello").unwrap();
    std::fs::write(dir.path().join("img_9.png"), "not a png").unwrap();
    let mut replay = Replay::open(dir.path(), ReplayOptions::default()).unwrap();
    assert_eq!(replay.len(), 4);
    let got = drain(&mut replay);
    for (k, next) in got.iter().take(3).enumerate() {
        match next {
            Next::Frame(f) => {
                assert_eq!(f.seq, k as u64);
                assert_eq!(f.format, PixelFormat::Grey);
                assert_eq!(f.to_gray().unwrap(), frame_image(k as u32));
            }
            other => panic!("{other:?}"),
        }
    }
    assert!(matches!(&got[3], Next::Bad { seq: 3, reason } if reason.contains("img_9.png")));
    assert_eq!(replay.truth(1).unwrap().unwrap().seed, 7);
    assert!(replay.truth(0).unwrap().is_none());

    let single = Replay::open(&dir.path().join("img_2.png"), ReplayOptions::default()).unwrap();
    assert_eq!(single.len(), 1);
    let err = error_of(&dir.path().join("notes.txt"));
    assert!(err.contains("notes.txt"), "{err}");
    let err = error_of(&dir.path().join("nothing_here"));
    assert!(err.contains("no such file"), "{err}");
}

#[test]
fn record_from_a_missing_device_is_one_clear_line_with_exit_code_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args([
            "record",
            "--device",
            "/dev/video-missing",
            "--frames",
            "3",
            "--out",
        ])
        .arg(dir.path().join("rec"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("/dev/video-missing: cannot open"),
        "{stderr}"
    );
    // Nothing is created for a recording that could not start.
    assert!(!dir.path().join("rec").exists());
}
