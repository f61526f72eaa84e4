//! `honeycombd detect` as a user runs it: JSON shape, several images, stage images, overlay,
//! timings, and bad input (exit code 2, the file named, no panic).

use image::{GrayImage, Luma};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn honeycombd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(args)
        .output()
        .expect("run honeycombd")
}

/// Bright 3-px walls on a dark background: two horizontal and two vertical lines.
fn grid(dir: &Path, name: &str) -> PathBuf {
    let img = GrayImage::from_fn(200, 150, |x, y| {
        let wall = [40, 110].iter().any(|&c| (c - 1..=c + 1).contains(&y))
            && (10..190).contains(&x)
            || [60, 140].iter().any(|&c| (c - 1..=c + 1).contains(&x)) && (10..140).contains(&y);
        Luma([if wall { 220 } else { 25 }])
    });
    let path = dir.join(name);
    img.save(&path).unwrap();
    path
}

fn stdout_json(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

fn assert_bad_input(out: &Output, file: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(file), "{stderr}");
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn one_image_gives_one_object_with_the_schema_keys() {
    let dir = tempfile::tempdir().unwrap();
    let img = grid(dir.path(), "grid.png");
    let json = stdout_json(&honeycombd(&[
        "detect",
        "--recipe",
        "paper",
        img.to_str().unwrap(),
    ]));
    assert_eq!(json["width"], 200);
    assert_eq!(json["height"], 150);
    assert!(json["nodes"].as_array().unwrap().is_empty());
    assert!(json["edges"].as_array().unwrap().is_empty());
    let segments = json["segments"].as_array().unwrap();
    // Each of the four walls is covered by segments on its centre line (crossings break the
    // skeleton, so a wall may come in pieces: add up their extents).
    for (horizontal, c, needed) in [
        (true, 40.0, 120.0),
        (true, 110.0, 120.0),
        (false, 60.0, 100.0),
        (false, 140.0, 100.0),
    ] {
        let covered: f64 = segments
            .iter()
            .map(|s| {
                let v = |k: &str| s[k].as_f64().unwrap();
                let (x1, y1, x2, y2) = (v("x1"), v("y1"), v("x2"), v("y2"));
                if horizontal && (y1 - c).abs() <= 1.0 && (y2 - c).abs() <= 1.0 {
                    (x1 - x2).abs()
                } else if !horizontal && (x1 - c).abs() <= 1.0 && (x2 - c).abs() <= 1.0 {
                    (y1 - y2).abs()
                } else {
                    0.0
                }
            })
            .sum();
        assert!(
            covered >= needed,
            "wall {horizontal} {c}: {covered} px in {segments:?}"
        );
    }
    assert!(json.get("timings_ms").is_none());
}

#[test]
fn several_images_give_an_array_and_timings_name_every_stage() {
    let dir = tempfile::tempdir().unwrap();
    let a = grid(dir.path(), "a.png");
    let b = grid(dir.path(), "b.pgm");
    let out_json = dir.path().join("out.json");
    let out = honeycombd(&[
        "detect",
        "--recipe",
        "paper",
        "--timings",
        "--json",
        out_json.to_str().unwrap(),
        a.to_str().unwrap(),
        b.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap();
    let array = json.as_array().expect("an array for several images");
    assert_eq!(array.len(), 2);
    assert_eq!(array[0]["image"], a.to_str().unwrap());
    assert_eq!(array[1]["image"], b.to_str().unwrap());
    assert_eq!(array[0]["segments"], array[1]["segments"]);
    let timings = array[0]["timings_ms"].as_object().unwrap();
    for stage in [
        "01_threshold",
        "02_b1_01_skeleton",
        "02_b3_02_erode",
        "02_union",
        "03_hough",
        "total",
    ] {
        assert!(
            timings[stage].as_f64().unwrap() >= 0.0,
            "{stage} in {timings:?}"
        );
    }
    let sum: f64 = timings
        .iter()
        .filter(|(k, _)| *k != "total")
        .map(|(_, v)| v.as_f64().unwrap())
        .sum();
    assert!(
        timings["total"].as_f64().unwrap() >= sum * 0.9,
        "{timings:?}"
    );
}

#[test]
fn stages_and_overlay_are_written_as_png() {
    let dir = tempfile::tempdir().unwrap();
    let img = grid(dir.path(), "grid.png");
    let stages = dir.path().join("stages");
    let overlay = dir.path().join("overlay.png");
    let out = honeycombd(&[
        "detect",
        "--recipe",
        "paper",
        "--stages",
        stages.to_str().unwrap(),
        "--overlay",
        overlay.to_str().unwrap(),
        img.to_str().unwrap(),
    ]);
    stdout_json(&out);
    for stage in [
        "01_threshold",
        "02_b1_01_skeleton",
        "02_b2_01_dilate",
        "02_b2_02_erode",
        "02_b2_03_skeleton",
        "02_b3_03_skeleton",
        "02_union",
        "03_segments",
    ] {
        let path = stages.join(format!("grid.{stage}.png"));
        let img = image::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!((img.width(), img.height()), (200, 150));
    }
    // The threshold image is the walls exactly.
    let threshold = image::open(stages.join("grid.01_threshold.png"))
        .unwrap()
        .into_luma8();
    assert_eq!(threshold.get_pixel(100, 40).0[0], 255);
    assert_eq!(threshold.get_pixel(100, 70).0[0], 0);
    let rgb = image::open(&overlay).unwrap().into_rgb8();
    assert_eq!(rgb.dimensions(), (200, 150));
    assert_eq!(
        rgb.get_pixel(100, 40).0,
        [0, 255, 0],
        "a segment drawn over the wall"
    );
}

#[test]
fn bad_images_exit_2_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.png");
    assert_bad_input(
        &honeycombd(&["detect", "--recipe", "paper", missing.to_str().unwrap()]),
        "missing.png",
    );

    let empty = dir.path().join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    assert_bad_input(
        &honeycombd(&["detect", "--recipe", "paper", empty.to_str().unwrap()]),
        "empty.png",
    );

    let good = grid(dir.path(), "good.png");
    let bytes = std::fs::read(&good).unwrap();
    let truncated = dir.path().join("truncated.png");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    assert_bad_input(
        &honeycombd(&["detect", "--recipe", "paper", truncated.to_str().unwrap()]),
        "truncated.png",
    );

    let text = dir.path().join("notes.png");
    std::fs::write(&text, b"this is not an image at all").unwrap();
    assert_bad_input(
        &honeycombd(&["detect", "--recipe", "paper", text.to_str().unwrap()]),
        "notes.png",
    );

    // A PGM header claiming zero width.
    let zero = dir.path().join("zero.pgm");
    std::fs::write(&zero, b"P5\n0 10\n255\n").unwrap();
    assert_bad_input(
        &honeycombd(&["detect", "--recipe", "paper", zero.to_str().unwrap()]),
        "zero.pgm",
    );

    // With a good image first, its result is still written before the error.
    let out = honeycombd(&[
        "detect",
        "--recipe",
        "paper",
        good.to_str().unwrap(),
        truncated.to_str().unwrap(),
    ]);
    assert_bad_input(&out, "truncated.png");
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 1);
}

#[test]
fn bad_recipes_exit_2_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let img = grid(dir.path(), "grid.png");
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "[recipe.custom.mine]\nstages = [{ op = \"threshold\", level = 100 }, { op = \"erode\", k = 100 }, { op = \"hough\" }]\n").unwrap();
    let out = honeycombd(&[
        "detect",
        "--config",
        config.to_str().unwrap(),
        "--recipe",
        "mine",
        img.to_str().unwrap(),
    ]);
    assert_bad_input(&out, "c.toml");
    assert!(String::from_utf8_lossy(&out.stderr).contains("recipe.custom.mine.stages[1].k"));

    std::fs::write(
        &config,
        "[recipe.custom.mine]\nstages = [{ op = \"blur\" }, { op = \"hough\" }]\n",
    )
    .unwrap();
    let out = honeycombd(&[
        "detect",
        "--config",
        config.to_str().unwrap(),
        "--recipe",
        "mine",
        img.to_str().unwrap(),
    ]);
    assert_bad_input(&out, "c.toml");
    assert!(String::from_utf8_lossy(&out.stderr).contains("blur"));

    let out = honeycombd(&["detect", "--recipe", "nonesuch", img.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nonesuch"));
}

#[test]
fn custom_recipe_from_config_runs() {
    let dir = tempfile::tempdir().unwrap();
    let img = grid(dir.path(), "grid.png");
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        "[recipe]\nname = \"thin\"\n[recipe.custom.thin]\nstages = [{ op = \"otsu\" }, { op = \"thin\" }, { op = \"hough\", threshold = 30, min_line_length = 60 }]\n",
    )
    .unwrap();
    let json = stdout_json(&honeycombd(&[
        "detect",
        "--config",
        config.to_str().unwrap(),
        img.to_str().unwrap(),
    ]));
    let segments = json["segments"].as_array().unwrap();
    assert!(segments.len() >= 4 && segments.len() <= 12, "{segments:?}");
}

#[test]
fn a_reader_that_goes_away_ends_the_tool_quietly() {
    use std::os::fd::{FromRawFd, OwnedFd};
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let image = grid(dir.path(), "grid.png");
    // Like `honeycombd detect ... | head -c 0`: the pipe's only reader is closed before the
    // tool starts, so its first write must meet a broken pipe (closing it after spawn raced
    // a fast child that had already written into the pipe buffer).
    let mut fds = [0; 2];
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    let (reader, writer) = unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(["detect", "--json", "-"])
        .arg(&image)
        .stdout(Stdio::from(writer))
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{stderr}");
}
