//! What `honeycombd calibrate` shows a person and how it picks views from a camera: the
//! overlay of found against reprojected corners (`--overlay DIR`), the `reprojection_rms_px`
//! key it writes, and the live loop (`--device`) choosing views from a stream of frames, here
//! a recording in a camera pixel format (the VM scenario `calibrate-live` runs it on vivid).

use honeycombd::calib::model::{Camera, Pose};
use honeycombd::calib::CalibrationConfig;
use honeycombd::cli::calibrate::live::collect;
use honeycombd::cli::calibrate::BoardSpec;
use honeycombd::source::frame::{encode, PixelFormat, RawFrame};
use honeycombd::source::recording::{Replay, ReplayOptions, Writer};
use honeycombd::tools::synth::board::{render, view_poses, BoardView, Chessboard};
use image::GrayImage;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;

const BOARD: Chessboard = Chessboard {
    cols: 9,
    rows: 6,
    square_mm: 30.0,
};

fn lens() -> Camera {
    Camera::pinhole(640, 480, 560.0, 561.0, 318.7, 243.1)
        .with_distortion([-0.3, 0.1, -0.0007, 0.0009, -0.02])
}

fn board_view(pose: &Pose, seed: u64) -> GrayImage {
    render(
        &BOARD,
        &BoardView {
            camera: lens(),
            pose: *pose,
            blur_px: 0.8,
            noise: 1.5,
            light_gradient: 0.25,
            supersample: 3,
        },
        seed,
    )
}

fn write_views(dir: &Path, poses: &[Pose]) -> Vec<PathBuf> {
    poses
        .iter()
        .enumerate()
        .map(|(k, pose)| {
            let path = dir.join(format!("view_{k:02}.png"));
            board_view(pose, 100 + k as u64).save(&path).unwrap();
            path
        })
        .collect()
}

#[test]
fn the_overlay_shows_found_and_reprojected_corners_and_the_rms_is_a_key() {
    let dir = tempfile::tempdir().unwrap();
    let poses = view_poses(&lens(), &BOARD, 10, 11);
    let paths = write_views(dir.path(), &poses);
    let overlays = dir.path().join("overlays");
    let out_path = dir.path().join("cal.toml");
    let out = Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["calibrate", "--board", "chessboard:9x6:30", "--overlay"])
        .arg(&overlays)
        .arg("--out")
        .arg(&out_path)
        .args(&paths)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // Each view's worst corner, and the regions without corners (or that all had some).
    assert!(stderr.contains("view_04: 54 corners, RMS"), "{stderr}");
    assert!(stderr.contains("worst"), "{stderr}");
    assert!(stderr.contains("ninth"), "{stderr}");

    // The RMS is a key of the section, and the config accepts it.
    let text = std::fs::read_to_string(&out_path).unwrap();
    let section: CalibrationConfig = toml::from_str::<toml::Value>(&text).unwrap()["calibration"]
        .clone()
        .try_into()
        .unwrap();
    let rms = section.reprojection_rms_px.unwrap();
    assert!(rms > 0.0 && rms < 0.2, "{rms}");
    assert!(
        stderr.contains(&format!("reprojection RMS {rms:.3} px")),
        "{stderr}"
    );
    section.validate().unwrap();

    // One overlay per view used (those skipped have none) and the coverage picture, the
    // frame's size. In a view's overlay, every true corner has the found cross's green and
    // the reprojection's red near it.
    for k in 0..paths.len() {
        let path = overlays.join(format!("view_{k:02}.overlay.png"));
        let used = stderr.contains(&format!("view_{k:02}: "));
        assert_eq!(path.exists(), used, "{}", path.display());
        if used {
            assert_eq!(image::open(&path).unwrap().width(), 640);
        }
    }
    let img = image::open(overlays.join("view_04.overlay.png"))
        .unwrap()
        .to_rgb8();
    img.save(Path::new(env!("CARGO_TARGET_TMPDIR")).join("calibrate_view_04.overlay.png"))
        .unwrap();
    let truth = honeycombd::tools::synth::board::true_corners(&BOARD, &lens(), &poses[4]);
    let near = |p: [f64; 2], colour: [u8; 3]| {
        (-4..=4).any(|dy: i32| {
            (-4..=4).any(|dx: i32| {
                let (x, y) = (p[0].round() as i32 + dx, p[1].round() as i32 + dy);
                (0..640).contains(&x)
                    && (0..480).contains(&y)
                    && img.get_pixel(x as u32, y as u32).0 == colour
            })
        })
    };
    let corners: Vec<[f64; 2]> = truth.into_iter().flatten().collect();
    assert_eq!(corners.len(), 54);
    for p in &corners {
        assert!(near(*p, [0, 255, 0]), "no found cross at {p:?}");
        assert!(near(*p, [255, 40, 40]), "no reprojection ring at {p:?}");
    }
    let coverage = image::open(overlays.join("coverage.png")).unwrap();
    assert_eq!((coverage.width(), coverage.height()), (640, 480));
    coverage
        .save(Path::new(env!("CARGO_TARGET_TMPDIR")).join("calibrate_coverage.png"))
        .unwrap();
}

/// Frames as a camera delivers them while someone calibrates: each pose held still for a
/// few frames, with frames between poses where the board is out of view.
fn write_recording(dir: &Path, poses: &[Pose], hold: usize) {
    let mut writer = Writer::create(dir).unwrap();
    let blank = GrayImage::from_pixel(640, 480, image::Luma([120]));
    let mut seq = 0u64;
    for (k, pose) in poses.iter().enumerate() {
        let still = board_view(pose, 500 + k as u64);
        for frame in std::iter::repeat_n(&still, hold).chain([&blank]) {
            writer
                .write(
                    &RawFrame {
                        seq,
                        timestamp_us: seq * 33_333,
                        format: PixelFormat::Grey,
                        width: 640,
                        height: 480,
                        data: encode(frame, PixelFormat::Grey),
                    },
                    None,
                )
                .unwrap();
            seq += 1;
        }
    }
    writer.finish().unwrap();
}

#[test]
fn the_live_loop_keeps_each_still_new_view_once_and_its_views_calibrate() {
    let dir = tempfile::tempdir().unwrap();
    // Nine poses, the table view first; the fourth pose comes again at the end: seen before,
    // so not kept twice.
    let mut poses = view_poses(&lens(), &BOARD, 9, 21);
    poses.push(poses[3]);
    write_recording(dir.path(), &poses, 3);
    let mut source = Replay::open(dir.path(), ReplayOptions::default()).unwrap();
    let board = BoardSpec {
        cols: 9,
        rows: 6,
        square_mm: 30.0,
    };
    let mut lines = Vec::new();
    let kept = collect(
        &mut source,
        board,
        20,
        &AtomicBool::new(false),
        |l: &str| lines.push(l.to_string()),
    )
    .unwrap();
    for l in &lines {
        eprintln!("{l}");
    }
    // The table view first, whole; then views of the other poses, each once.
    assert!(
        kept[0].grid.corners.len() == 54,
        "{}",
        kept[0].grid.corners.len()
    );
    assert!(
        lines[0].contains("view_00 kept (the table view"),
        "{lines:?}"
    );
    assert!(
        lines
            .last()
            .unwrap()
            .contains(&format!("{} of 20 views", kept.len())),
        "{lines:?}"
    );
    assert!(lines.iter().all(|l| l.contains("ninths")), "{lines:?}");
    assert!(
        (7..=9).contains(&kept.len()),
        "{} views kept of 9 poses: {lines:?}",
        kept.len()
    );
    // The views kept calibrate the lens as well as the files do.
    let views: Vec<_> = kept
        .iter()
        .map(|k| honeycombd::calib::solve::View {
            board: k
                .grid
                .corners
                .iter()
                .map(|c| [f64::from(c.i) * 30.0, f64::from(c.j) * 30.0])
                .collect(),
            pixels: k.grid.corners.iter().map(|c| c.px).collect(),
        })
        .collect();
    let solution = honeycombd::calib::solve::calibrate(640, 480, &views).unwrap();
    eprintln!(
        "{} views kept, reprojection RMS {:.3} px, fx {:.1} (true 560.0), k1 {:.3} (true -0.3)",
        kept.len(),
        solution.rms_px,
        solution.camera.fx,
        solution.camera.k1
    );
    assert!(solution.rms_px < 0.15, "{}", solution.rms_px);
    assert!(
        (solution.camera.fx - 560.0).abs() < 5.0,
        "{}",
        solution.camera.fx
    );
}

#[test]
fn the_live_loop_stops_when_it_has_enough() {
    let dir = tempfile::tempdir().unwrap();
    let poses = view_poses(&lens(), &BOARD, 9, 21);
    write_recording(dir.path(), &poses, 3);
    let mut source = Replay::open(dir.path(), ReplayOptions::default()).unwrap();
    let board = BoardSpec {
        cols: 9,
        rows: 6,
        square_mm: 30.0,
    };
    // Three views wanted: once three are kept and every ninth has had corners, or at six.
    let kept = collect(&mut source, board, 3, &AtomicBool::new(false), |_: &str| {}).unwrap();
    assert!((3..=6).contains(&kept.len()), "{}", kept.len());
    // It stopped with frames left, not at the end of the recording.
    use honeycombd::source::Source;
    assert!(matches!(
        source.next().unwrap(),
        honeycombd::source::Next::Frame(_)
    ));
}

#[test]
fn a_missing_camera_is_a_one_line_error() {
    let out = Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args([
            "calibrate",
            "--board",
            "chessboard:9x6:30",
            "--device",
            "/nonexistent/video9",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(stderr.contains("/nonexistent/video9"), "{stderr}");
}
