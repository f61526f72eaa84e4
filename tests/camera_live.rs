//! Live capture against whatever V4L2 capture device this machine has (a USB camera, or the
//! kernel's vivid driver in the VM tests). Without one, each test prints that it skipped.

use honeycombd::source::camera::{query_formats, Camera, CameraConfig};
use honeycombd::source::frame::{Decoder, PixelFormat};
use honeycombd::source::{Next, Source};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The first capture device with a format honeycombd decodes at a discrete size:
/// (path, format, width, height, every fourcc it offers).
fn capture_device() -> Option<(PathBuf, PixelFormat, u32, u32, Vec<String>)> {
    let mut nodes: Vec<PathBuf> = std::fs::read_dir("/dev")
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("video"))
        })
        .collect();
    nodes.sort();
    for path in nodes {
        let Ok(device) = v4l::Device::with_path(&path) else {
            continue;
        };
        let Ok(caps) = device.query_caps() else {
            continue;
        };
        if !caps
            .capabilities
            .contains(v4l::capability::Flags::VIDEO_CAPTURE)
        {
            continue;
        }
        let offers = query_formats(&device).unwrap_or_default();
        let fourccs: Vec<String> = offers.iter().map(|o| o.fourcc.clone()).collect();
        for offer in &offers {
            let Some(format) =
                PixelFormat::from_fourcc(offer.fourcc.as_bytes().try_into().unwrap_or_default())
            else {
                continue;
            };
            let size = offer.sizes.iter().find_map(|(s, _)| {
                let (w, h) = s.split_once('x')?;
                Some((w.parse().ok()?, h.parse().ok()?))
            });
            if let Some((w, h)) = size {
                return Some((path, format, w, h, fourccs));
            }
        }
    }
    None
}

#[test]
fn streams_decodable_frames_from_a_live_device() {
    let Some((device, format, width, height, _)) = capture_device() else {
        println!("skipped: no V4L2 capture device (/dev/video*) on this machine");
        return;
    };
    println!(
        "testing {} with {format} {width}x{height}",
        device.display()
    );
    let config = CameraConfig {
        device: device.clone(),
        format: format.name().into(),
        width,
        height,
        fps: 30,
        ..Default::default()
    };
    let mut camera = Camera::open(&config).unwrap();
    assert_eq!(camera.state().to_string(), "streaming");
    let mut decoder = Decoder::new();
    let mut gray = image::GrayImage::new(0, 0);
    let mut last_seq = None;
    let mut good = 0;
    let deadline = Instant::now() + Duration::from_secs(20);
    while good < 10 {
        assert!(Instant::now() < deadline, "no 10 frames in 20 s");
        match camera.next().unwrap() {
            Next::Frame(frame) => {
                assert!(last_seq.is_none_or(|s| frame.seq > s), "seq must increase");
                last_seq = Some(frame.seq);
                decoder.decode(&frame, &mut gray).unwrap();
                assert_eq!(gray.dimensions(), (width, height));
                good += 1;
            }
            Next::Bad { .. } | Next::Idle => {}
            Next::End => panic!("a camera does not end"),
        }
    }
    // The first frame after stream-on is always dropped as bad.
    assert!(camera.counters().bad >= 1);
}

#[test]
fn a_format_the_device_lacks_is_an_error_listing_what_it_offers() {
    let Some((device, _, width, height, fourccs)) = capture_device() else {
        println!("skipped: no V4L2 capture device (/dev/video*) on this machine");
        return;
    };
    let Some(missing) = PixelFormat::ALL.into_iter().find(|f| {
        !fourccs.iter().any(|o| {
            PixelFormat::from_fourcc(o.as_bytes().try_into().unwrap_or_default()) == Some(*f)
        })
    }) else {
        println!(
            "skipped: {} offers every format honeycombd knows",
            device.display()
        );
        return;
    };
    let config = CameraConfig {
        device,
        format: missing.name().into(),
        width,
        height,
        ..Default::default()
    };
    let err = format!("{:#}", Camera::open(&config).err().unwrap());
    assert!(err.contains(&format!("does not offer {missing}")), "{err}");
    for fourcc in &fourccs {
        assert!(err.contains(fourcc.as_str()), "{err}");
    }
}

#[test]
fn record_stores_frames_that_replay_decodes() {
    let Some((device, format, width, height, _)) = capture_device() else {
        println!("skipped: no V4L2 capture device (/dev/video*) on this machine");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("camera.toml");
    std::fs::write(
        &config,
        format!("[camera]\nformat = \"{format}\"\nwidth = {width}\nheight = {height}\n"),
    )
    .unwrap();
    let out = dir.path().join("rec");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["record", "--frames", "5", "--device"])
        .arg(&device)
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&config)
        .status()
        .unwrap();
    assert!(status.success());
    let mut replay = honeycombd::source::recording::Replay::open(&out, Default::default()).unwrap();
    let mut frames = 0;
    while let Next::Frame(frame) = replay.next().unwrap() {
        assert_eq!(frame.format, format);
        assert_eq!(frame.to_gray().unwrap().dimensions(), (width, height));
        frames += 1;
    }
    assert_eq!(frames, 5);
}

/// User + system CPU time of a process so far, in clock ticks (1/100 s on Linux).
fn cpu_ticks(pid: u32) -> u64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // The fields after the command name, which is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // utime and stime are fields 14 and 15 of the whole line, 12 and 13 after the name.
    fields[11].parse::<u64>().unwrap() + fields[12].parse::<u64>().unwrap()
}

/// `honeycombd run` started before its camera exists (driver not loaded yet, camera
/// unplugged) must not fail: it waits with the re-open back-off, logs one line per change of
/// why it cannot open the device (not there; there but not a camera), does not spin, and
/// SIGTERM still ends it with status 0 within 2 s. This needs no camera, so it always runs;
/// the VM test `late-device` shows the same daemon streaming once vivid appears.
#[test]
fn run_waits_for_a_camera_that_is_not_there_yet_without_spinning() {
    use std::io::Read;
    let dir = tempfile::tempdir().unwrap();
    let device = dir.path().join("video-late");
    let config = dir.path().join("late.toml");
    std::fs::write(
        &config,
        format!(
            "[camera]\ndevice = \"{}\"\nreopen_min_ms = 50\nreopen_max_ms = 200\n\n[pipeline]\nstats_interval_s = 0.5\n",
            device.display()
        ),
    )
    .unwrap();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["run", "--config"])
        .arg(&config)
        .env("HONEYCOMBD_LOG", "info")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let log = std::thread::spawn(move || {
        let mut text = String::new();
        stderr.read_to_string(&mut text).unwrap();
        text
    });
    std::thread::sleep(Duration::from_millis(700));
    assert!(
        child.try_wait().unwrap().is_none(),
        "run exited while its camera was missing: {:?}",
        child.wait_with_output()
    );
    let ticks = cpu_ticks(child.id());
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_ticks(child.id()) - ticks;
    // A busy retry loop burns 200 ticks in 2 s; sleeping between attempts costs next to none.
    assert!(used <= 20, "{used} CPU ticks in 2 s while waiting");
    // Something appears at the path, but it is no camera: a new reason, logged once.
    std::fs::write(&device, b"not a camera").unwrap();
    std::thread::sleep(Duration::from_millis(1000));
    assert!(child.try_wait().unwrap().is_none(), "run exited");
    let sent = Instant::now();
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    let took = sent.elapsed();
    let log = log.join().unwrap();
    assert_eq!(status.code(), Some(0), "{log}");
    assert!(took < Duration::from_secs(2), "took {took:?}: {log}");
    let count = |needle: &str| log.lines().filter(|l| l.contains(needle)).count();
    assert_eq!(count("not there yet"), 1, "{log}");
    assert_eq!(count("not a V4L2 device"), 1, "{log}");
    assert!(count("camera reopening") >= 2, "statistics go on: {log}");
    assert!(count("stopped:") == 1 && !log.contains("panicked"), "{log}");
}
