//! `honeycombd eval` end to end: scoring detection files against truth files, and the
//! one-line errors (exit code 2) for a missing, corrupt or empty input; and the OpenCV
//! reference script's parameters against the `paper` recipe's defaults.

use serde_json::{json, Value};
use std::path::Path;
use std::process::{Command, Output};

fn honeycombd(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .args(args)
        .output()
        .expect("run honeycombd")
}

/// A 3 × 3 node grid with horizontal walls and a few vertical ones, well inside a 200 × 200
/// frame (so no border rule applies).
fn truth() -> Value {
    let mut nodes = Vec::new();
    let mut edges = Vec::new();
    for row in 0..3u32 {
        for col in 0..3u32 {
            let id = row * 3 + col;
            nodes.push(json!({"id": id, "x": 60.0 + 40.0 * col as f64, "y": 60.0 + 40.0 * row as f64, "degree": 3}));
            if col < 2 {
                edges.push(json!({"a": id, "b": id + 1}));
            }
            if row < 2 && (row + col) % 2 == 0 {
                edges.push(json!({"a": id, "b": id + 3}));
            }
        }
    }
    json!({"width": 200, "height": 200, "preset": "test", "seed": 1,
           "cell_size_px": 40.0, "wall_px": 2.0, "nodes": nodes, "edges": edges, "params": {}})
}

fn write(path: &Path, value: &Value) {
    std::fs::write(path, value.to_string()).unwrap();
}

fn stderr_line(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stderr).to_string();
    assert_eq!(text.trim_end().lines().count(), 1, "one line: {text}");
    text
}

#[test]
fn detection_files_are_scored_against_truth() {
    let truth_dir = tempfile::tempdir().unwrap();
    let det_dir = tempfile::tempdir().unwrap();
    let t = truth();
    write(&truth_dir.path().join("a.truth.json"), &t);
    write(&truth_dir.path().join("b.truth.json"), &t);
    // a: the truth itself (nodes and edges); b: the walls as segments, one wall missing,
    // plus one node 3 px off.
    let mut a = t.clone();
    a.as_object_mut().unwrap().remove("cell_size_px");
    a["segments"] = json!([]);
    write(&det_dir.path().join("a.json"), &a);
    let node = |id: u64| t["nodes"][id as usize].clone();
    let segments: Vec<Value> = t["edges"].as_array().unwrap()[1..]
        .iter()
        .map(|e| {
            let (p, q) = (
                node(e["a"].as_u64().unwrap()),
                node(e["b"].as_u64().unwrap()),
            );
            json!({"x1": p["x"], "y1": p["y"], "x2": q["x"], "y2": q["y"]})
        })
        .collect();
    let b = json!({"width": 200, "height": 200,
                   "nodes": [{"id": 0, "x": 63.0, "y": 60.0}], "edges": [], "segments": segments});
    write(&det_dir.path().join("b.json"), &b);

    let out = honeycombd(&[
        "eval",
        "--truth-dir",
        truth_dir.path().to_str().unwrap(),
        "--detections",
        det_dir.path().to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    let walls = t["edges"].as_array().unwrap().len() as f64;
    let images = report["images"].as_array().unwrap();
    assert_eq!(images[0]["stem"], "a");
    assert_eq!(images[0]["wall_coverage"], 1.0);
    assert_eq!(images[0]["node_f1"], 1.0);
    assert_eq!(images[0]["edge_recall"], 1.0);
    assert_eq!(images[1]["wall_coverage"], (walls - 1.0) / walls);
    assert_eq!(images[1]["node_recall"], 1.0 / 9.0);
    assert_eq!(images[1]["node_rms_px"], 3.0);
    assert_eq!(images[1]["edge_recall"], Value::Null);
    assert_eq!(
        report["total"]["wall_coverage"],
        (2.0 * walls - 1.0) / (2.0 * walls)
    );
    assert_eq!(report["total"]["node_recall"], 10.0 / 18.0);

    // The table has a row per image and a total.
    let out = honeycombd(&[
        "eval",
        "--truth-dir",
        truth_dir.path().to_str().unwrap(),
        "--detections",
        det_dir.path().to_str().unwrap(),
    ]);
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.lines().any(|l| l.starts_with("total")), "{table}");
    assert!(table.lines().any(|l| l.starts_with("b ")), "{table}");
}

#[test]
fn empty_directory_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = honeycombd(&["eval", "--truth-dir", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = stderr_line(&out);
    assert!(err.contains("no STEM.truth.json"), "{err}");
    let missing = dir.path().join("nope");
    let out = honeycombd(&["eval", "--truth-dir", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr_line(&out).contains("nope"));
}

#[test]
fn corrupt_truth_and_detection_files_are_named() {
    let truth_dir = tempfile::tempdir().unwrap();
    let det_dir = tempfile::tempdir().unwrap();
    let args = |truth: &Path, det: &Path| {
        honeycombd(&[
            "eval",
            "--truth-dir",
            truth.to_str().unwrap(),
            "--detections",
            det.to_str().unwrap(),
        ])
    };
    std::fs::write(truth_dir.path().join("x.truth.json"), "{\"width\": 20").unwrap();
    let out = args(truth_dir.path(), det_dir.path());
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr_line(&out).contains("x.truth.json"));

    write(&truth_dir.path().join("x.truth.json"), &truth());
    let out = args(truth_dir.path(), det_dir.path());
    assert_eq!(out.status.code(), Some(2), "missing detection file");
    assert!(stderr_line(&out).contains("x.json"));

    let bad_edge = json!({"width": 200, "height": 200, "nodes": [{"id": 1, "x": 5.0, "y": 5.0}],
                          "edges": [{"a": 1, "b": 2}], "segments": []});
    write(&det_dir.path().join("x.json"), &bad_edge);
    let out = args(truth_dir.path(), det_dir.path());
    assert_eq!(out.status.code(), Some(2));
    let err = stderr_line(&out);
    assert!(err.contains("x.json") && err.contains("1-2"), "{err}");

    let wrong_size = json!({"width": 100, "height": 200, "nodes": [], "edges": [], "segments": []});
    write(&det_dir.path().join("x.json"), &wrong_size);
    let out = args(truth_dir.path(), det_dir.path());
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr_line(&out).contains("100x200"));
}

#[test]
fn missing_image_beside_truth_is_named() {
    let truth_dir = tempfile::tempdir().unwrap();
    write(&truth_dir.path().join("lonely.truth.json"), &truth());
    let out = honeycombd(&[
        "eval",
        "--truth-dir",
        truth_dir.path().to_str().unwrap(),
        "--recipe",
        "graph",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr_line(&out).contains("lonely.png"));
}

#[test]
fn opencv_reference_uses_the_paper_defaults() {
    let script = include_str!("../benches/opencv_reference.py");
    let constant = |name: &str| -> String {
        let prefix = format!("{name} = ");
        script
            .lines()
            .find_map(|l| l.strip_prefix(&prefix))
            .unwrap_or_else(|| panic!("{name} not in opencv_reference.py"))
            .trim()
            .trim_matches('"')
            .to_string()
    };
    let number = |name: &str| constant(name).parse::<f64>().unwrap();
    let paper = honeycombd::recipe::PaperParams::default();
    assert_eq!(number("LEVEL"), f64::from(paper.level));
    let polarity = serde_json::to_value(paper.polarity).unwrap();
    assert_eq!(constant("POLARITY"), polarity.as_str().unwrap());
    assert_eq!(number("HOUGH_RHO"), paper.hough.rho);
    assert_eq!(number("HOUGH_THETA_DEG"), paper.hough.theta_deg);
    assert_eq!(number("HOUGH_THRESHOLD"), f64::from(paper.hough.threshold));
    assert_eq!(
        number("HOUGH_MIN_LINE_LENGTH"),
        f64::from(paper.hough.min_line_length)
    );
    assert_eq!(
        number("HOUGH_MAX_LINE_GAP"),
        f64::from(paper.hough.max_line_gap)
    );
}
