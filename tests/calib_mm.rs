//! Millimetres where a person looks: `detect --json` gives every node its machine x_mm, y_mm
//! through the config's calibration (the camera form, at the configured block height), and
//! refuses a calibration made for another image size, naming both sizes.

use honeycombd::calib::{CalibrationConfig, Mapping};
use image::{GrayImage, Luma};
use std::process::Command;

/// Bright 3-px walls: two horizontal and two vertical lines, four degree-4 junctions.
fn grid() -> GrayImage {
    GrayImage::from_fn(200, 150, |x, y| {
        let wall = [40, 110].iter().any(|&c| (c - 1..=c + 1).contains(&y))
            && (10..190).contains(&x)
            || [60, 140].iter().any(|&c| (c - 1..=c + 1).contains(&x)) && (10..140).contains(&y);
        Luma([if wall { 220 } else { 25 }])
    })
}

const CAMERA_CONFIG: &str = "
[calibration]
block_height_mm = 30.0
[calibration.camera]
width = 200
height = 150
fx = 400.0
fy = 402.0
cx = 99.0
cy = 76.0
k1 = -0.2
k2 = 0.05
p1 = 0.001
p2 = -0.0005
[calibration.table]
rvec = [0.05, -0.04, 1.2]
tvec = [-20.0, 15.0, 600.0]
[calibration.machine]
origin_mm = [400.0, 250.0]
x_axis = [0.0, -1.0]
";

fn detect(dir: &std::path::Path, config: &str) -> std::process::Output {
    let image = dir.join("grid.png");
    grid().save(&image).unwrap();
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, config).unwrap();
    Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["detect", "--json", "-", "--config"])
        .arg(&cfg)
        .arg(&image)
        .output()
        .unwrap()
}

#[test]
fn detect_json_carries_machine_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    let out = detect(dir.path(), CAMERA_CONFIG);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let config: toml::Value = toml::from_str(CAMERA_CONFIG).unwrap();
    let calibration: CalibrationConfig = config["calibration"].clone().try_into().unwrap();
    let mapping = Mapping::new(&calibration).unwrap();
    let nodes = json["nodes"].as_array().unwrap();
    assert!(nodes.len() >= 4, "{json}");
    for n in nodes {
        let (x, y) = (n["x"].as_f64().unwrap(), n["y"].as_f64().unwrap());
        let (mx, my) = mapping.to_mm(x, y).unwrap();
        assert!((n["x_mm"].as_f64().unwrap() - mx).abs() < 1e-9, "{n}");
        assert!((n["y_mm"].as_f64().unwrap() - my).abs() < 1e-9, "{n}");
        // Near the machine origin: the board is 600 mm away, the image spans ~300 mm.
        assert!(
            (mx - 400.0).abs() < 400.0 && (my - 250.0).abs() < 400.0,
            "{n}"
        );
    }
}

#[test]
fn a_calibration_for_another_image_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = detect(
        dir.path(),
        &CAMERA_CONFIG.replace("width = 200", "width = 1920"),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("1920x150") && stderr.contains("200x150"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
}

#[test]
fn replay_refuses_a_calibration_for_another_size_before_the_first_frame() {
    // The bundled recording is 1280x960; the calibration says 200x150.
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, CAMERA_CONFIG).unwrap();
    let json = dir.path().join("results.jsonl");
    let out = Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["replay", "--config"])
        .arg(&cfg)
        .arg("--json")
        .arg(&json)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/recordings/paper-mjpeg"
        ))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("200x150") && stderr.contains("1280x960") && stderr.contains("paper-mjpeg"),
        "{stderr}"
    );
    assert_eq!(stderr.trim_end().lines().count(), 1, "{stderr}");
    assert!(!json.exists(), "a result was written");
}

#[test]
fn non_finite_numbers_in_the_calibration_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    for (from, to, says) in [
        ("k1 = -0.2", "k1 = nan", "k1"),
        ("fx = 400.0", "fx = inf", "fx"),
        (
            "block_height_mm = 30.0",
            "block_height_mm = -inf",
            "block_height_mm",
        ),
        (
            "tvec = [-20.0, 15.0, 600.0]",
            "tvec = [-20.0, nan, 600.0]",
            "table",
        ),
    ] {
        let config = CAMERA_CONFIG.replace(from, to);
        assert_ne!(config, CAMERA_CONFIG, "{from}");
        let out = detect(dir.path(), &config);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{to}: {stderr}");
        assert_eq!(stderr.trim_end().lines().count(), 1, "{to}: {stderr}");
        assert!(
            stderr.contains(says) && !stderr.contains("panicked"),
            "{to}: {stderr}"
        );
    }
}
