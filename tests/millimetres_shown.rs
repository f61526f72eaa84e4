//! Millimetres where a person reads them: `controller-sim`'s text and `listen` print each
//! node a map version brought with its x_mm, y_mm (real binaries on kernel ptys, the frames
//! written as the daemon sends them), and `eval` scores nodes in millimetres against a 3D
//! synthetic scene's truth through the config's calibration.

use honeycombd::calib::CalibrationConfig;
use honeycombd::link::mapwire::{Transfer, WireMap, WireNode};
use honeycombd::link::protocol::{encode, Message, MAX_CHUNK_DATA};
use honeycombd::link::pty_pair;
use honeycombd::link::sim::testmap;
use std::collections::BTreeMap;
use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

/// The frames of a whole map v1 and of its change to v2, in chunks, as the daemon sends them.
fn map_frames(v1: &WireMap, v2: &WireMap) -> Vec<u8> {
    let mut bytes = Vec::new();
    let mut seq = 1u16;
    for mut transfer in [
        Transfer::whole(v1).unwrap(),
        Transfer::change(v1, v2).unwrap(),
    ] {
        while !transfer.is_done() {
            let chunk = transfer.chunk(MAX_CHUNK_DATA);
            transfer.acked += chunk.data.len();
            bytes.extend(encode(seq, &Message::Map(chunk)).unwrap());
            seq += 1;
        }
    }
    bytes
}

/// Runs `tool` on a pty, writes `bytes` into the line, and returns what it printed.
fn run_tool(args: &[&str], bytes: &[u8]) -> String {
    let mut pty = pty_pair().unwrap();
    let mut child = Command::new(BIN)
        .args(args)
        .arg("--port")
        .arg(&pty.path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Give the tool time to open the port before anything is written.
    std::thread::sleep(Duration::from_millis(300));
    pty.controller.write_all(bytes).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let _ = child.kill();
    let mut out = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    let _ = child.wait();
    drop(pty);
    out
}

/// The node lines printed: id → (what, x_mm, y_mm), per map version in order.
fn node_lines(out: &str) -> Vec<BTreeMap<u32, (String, f64, f64)>> {
    let mut versions = Vec::new();
    for line in out.lines() {
        if line.contains("): ") && line.contains("map 5 v") {
            versions.push(BTreeMap::new());
            continue;
        }
        let words: Vec<&str> = line.split_whitespace().collect();
        let Some(k) = words.iter().position(|w| *w == "node") else {
            continue;
        };
        let id: u32 = words[k + 1].parse().unwrap();
        let rest = &words[k + 2..];
        let what = if rest[0] == "x_mm" { "" } else { rest[0] };
        let number = |key: &str| -> f64 {
            let i = rest.iter().position(|w| *w == key).unwrap();
            rest[i + 1].parse().unwrap()
        };
        let entry = if what == "removed" {
            (what.to_string(), f64::NAN, f64::NAN)
        } else {
            (what.to_string(), number("x_mm"), number("y_mm"))
        };
        versions
            .last_mut()
            .expect("node lines follow a map line")
            .insert(id, entry);
    }
    versions
}

fn check_node_lines(out: &str, v1: &WireMap, v2: &WireMap) {
    let versions = node_lines(out);
    assert_eq!(versions.len(), 2, "{out}");
    // Version 1 came whole: every node, at its millimetres.
    assert_eq!(versions[0].len(), v1.nodes.len(), "{out}");
    for n in &v1.nodes {
        let (what, x, y) = &versions[0][&n.id];
        assert_eq!(what, "");
        assert!((x - n.x_mm()).abs() < 1e-9 && (y - n.y_mm()).abs() < 1e-9);
    }
    // Version 2 came as a change: exactly the nodes it added or moved, at their new place.
    let before: BTreeMap<u32, &WireNode> = v1.nodes.iter().map(|n| (n.id, n)).collect();
    let mut expected = BTreeMap::new();
    for n in &v2.nodes {
        match before.get(&n.id) {
            None => {
                expected.insert(n.id, "added");
            }
            Some(old) if *old != n => {
                expected.insert(n.id, "moved");
            }
            _ => {}
        }
    }
    assert!(
        expected.values().any(|w| *w == "moved"),
        "the test change moves nodes"
    );
    let got: BTreeMap<u32, &str> = versions[1]
        .iter()
        .map(|(id, (what, _, _))| (*id, what.as_str()))
        .collect();
    assert_eq!(got, expected, "{out}");
    for n in v2.nodes.iter().filter(|n| expected.contains_key(&n.id)) {
        let (_, x, y) = &versions[1][&n.id];
        assert!((x - n.x_mm()).abs() < 1e-9 && (y - n.y_mm()).abs() < 1e-9);
    }
}

fn two_versions() -> (WireMap, WireMap) {
    let s1 = testmap::honeycomb(5, 40, 9);
    let s2 = testmap::evolve(&s1, &mut testmap::Rng(4));
    (WireMap::from_snapshot(&s1), WireMap::from_snapshot(&s2))
}

#[test]
fn controller_sim_prints_each_node_it_receives_in_millimetres() {
    let (v1, v2) = two_versions();
    let out = run_tool(&["controller-sim"], &map_frames(&v1, &v2));
    check_node_lines(&out, &v1, &v2);
}

#[test]
fn listen_prints_each_node_it_follows_in_millimetres() {
    let (v1, v2) = two_versions();
    let out = run_tool(&["listen"], &map_frames(&v1, &v2));
    check_node_lines(&out, &v1, &v2);
}

/// `eval` on 3D synthetic frames of a 25 mm block: with the true camera in the config and the
/// block's height, the node error in mm is the pixel error at the scene's scale; with the
/// block height left at 0 (the top face read as if it lay on the table) it grows as the
/// geometry says, by the block height over the camera's height times the distance from the
/// point under the camera.
#[test]
fn eval_reports_node_error_in_millimetres_through_the_calibration() {
    use honeycombd::tools::synth::scene3d;
    let dir = tempfile::tempdir().unwrap();
    let (image, truth) = scene3d::render("3d_above", 3, Some([640, 480])).unwrap();
    image.save(dir.path().join("scene.png")).unwrap();
    std::fs::write(
        dir.path().join("scene.truth.json"),
        serde_json::to_string(&truth).unwrap(),
    )
    .unwrap();
    let view = scene3d::View {
        camera: serde_json::from_value(truth.params["camera"]["camera"].clone()).unwrap(),
        pose: serde_json::from_value(truth.params["camera"]["pose"].clone()).unwrap(),
    };
    let height = -truth.params["top_z_mm"].as_f64().unwrap();
    assert!(height > 5.0, "{height}");
    let eval = |block_height_mm: f64| {
        let section = CalibrationConfig {
            camera: Some(view.camera),
            table: Some(view.pose),
            block_height_mm,
            ..CalibrationConfig::default()
        };
        let mut wrapper = toml::Table::new();
        wrapper.insert(
            "calibration".into(),
            toml::Value::try_from(&section).unwrap(),
        );
        let config = dir.path().join(format!("h{block_height_mm}.toml"));
        std::fs::write(&config, toml::to_string(&wrapper).unwrap()).unwrap();
        let out = Command::new(BIN)
            .args(["eval", "--json", "--recipe", "graph", "--truth-dir"])
            .arg(dir.path())
            .arg("--config")
            .arg(&config)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let total = report["total"].clone();
        (
            total["node_rms_px"].as_f64().unwrap(),
            total["node_rms_mm"].as_f64().unwrap(),
            total["node_worst_mm"].as_f64().unwrap(),
        )
    };
    let (rms_px, rms_mm, worst_mm) = eval(height);
    // The scene's scale at the top face: the camera's distance over the focal length.
    let centre = view.pose.camera_centre();
    let distance = centre[2].abs() - height;
    let mm_per_px = distance / view.camera.fx;
    eprintln!(
        "block {height:.1} mm, camera {:.0} mm up, {mm_per_px:.3} mm/px: node rms {rms_px:.3} px, \
         {rms_mm:.3} mm, worst {worst_mm:.3} mm",
        centre[2].abs()
    );
    assert!(
        rms_mm <= 1.3 * rms_px * mm_per_px + 0.01,
        "{rms_mm} mm for {rms_px} px at {mm_per_px} mm/px"
    );
    let (_, flat_rms_mm, _) = eval(0.0);
    // Reading the top face on the table plane moves a node at r mm from the point under the
    // camera by r·h/(H−h): the RMS of that over the truth nodes.
    let nodes_mm: Vec<[f64; 2]> = serde_json::from_value(truth.params["nodes_mm"].clone()).unwrap();
    let under = table_point_under(&view.pose);
    let predicted = (nodes_mm
        .iter()
        .map(|p| ((p[0] - under[0]).hypot(p[1] - under[1]) * height / distance).powi(2))
        .sum::<f64>()
        / nodes_mm.len() as f64)
        .sqrt();
    eprintln!("block height 0: rms {flat_rms_mm:.3} mm, geometry predicts {predicted:.3} mm");
    assert!(flat_rms_mm > 3.0 * rms_mm, "{flat_rms_mm} vs {rms_mm}");
    assert!(
        (flat_rms_mm - predicted).abs() <= 0.15 * predicted + 2.0 * rms_mm,
        "{flat_rms_mm} mm, predicted {predicted} mm"
    );
}

/// The table point straight below the camera centre.
fn table_point_under(pose: &honeycombd::calib::model::Pose) -> [f64; 2] {
    let c = pose.camera_centre();
    [c[0], c[1]]
}
