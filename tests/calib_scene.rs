//! Issue 13's end-to-end figure, on a scene of `honeycombd synth --scene` (exact truth):
//! `honeycombd calibrate` on its board views → `honeycombd replay` of its block recording →
//! the serial link over kernel ptys → `honeycombd controller-sim --json`, and the nodes the
//! controller holds against the truth in the table board's millimetres, over the whole
//! field. The same recording through the scale and the homography forms (fitted by least
//! squares to the table view's corners, as a person would) shows the error their geometry
//! predicts (a lens without distortion looking at a block of zero height), measured.
//!
//! The fast test holds floors on one small scene; `benches/calib_table.sh` runs the ignored
//! `table` test over several seeds at full size and prints the table of docs/results.md.

mod pty_bridge;
use pty_bridge::bridge;

use honeycombd::calib::corners::find_grid;
use honeycombd::calib::{CalibrationConfig, Mapping};
use honeycombd::link::pty_pair;
use honeycombd::recipe::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::synth::scene::Scene;
use honeycombd::tools::synth::scene3d::{render_block, View};
use nalgebra::{DMatrix, DVector};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_honeycombd");

fn run(args: &[&str]) -> (String, String) {
    let out = Command::new(BIN).args(args).output().unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    );
    assert!(out.status.success(), "{args:?}:\n{stdout}{stderr}");
    (stdout, stderr)
}

/// Plays `recording` through `config`'s calibration to `controller-sim --json` over ptys;
/// the nodes (x_mm, y_mm, degree) of the last map version the controller printed.
fn nodes_at_the_controller(recording: &Path, config: &Path) -> Vec<([f64; 2], u64)> {
    let daemon = pty_pair().unwrap();
    let controller = pty_pair().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let line = bridge(daemon.controller, controller.controller, Arc::clone(&stop));
    let mut sim = Command::new(BIN)
        .args(["controller-sim", "--json", "--port"])
        .arg(&controller.path)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = sim.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
            .collect::<Vec<String>>()
    });
    let replay = Command::new(BIN)
        .arg("replay")
        .arg(recording)
        .arg("--config")
        .arg(config)
        .arg("--serial")
        .arg(&daemon.path)
        .output()
        .unwrap();
    // The replay ends once the link has the last version acknowledged.
    std::thread::sleep(Duration::from_millis(200));
    let _ = sim.kill();
    let _ = sim.wait();
    stop.store(true, Ordering::Relaxed);
    line.join().unwrap();
    let lines = reader.join().unwrap();
    drop((daemon.hold, controller.hold));
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    // No map reaches the controller when the block map took no frame (low confidence):
    // the table says so, the fast test's floors fail on it.
    let Some(last) = lines.last() else {
        eprintln!(
            "{}: the controller received no map:\n{}",
            recording.display(),
            String::from_utf8_lossy(&replay.stderr)
        );
        return Vec::new();
    };
    let map: Value = serde_json::from_str(last).unwrap();
    map["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| {
            (
                [n["x_mm"].as_f64().unwrap(), n["y_mm"].as_f64().unwrap()],
                n["degree"].as_u64().unwrap(),
            )
        })
        .collect()
}

/// RMS and worst of a set of node errors, mm.
#[derive(Debug, Clone, Copy, Default)]
struct Error {
    rms: f64,
    worst: f64,
}

impl Error {
    fn of(errors: &[f64]) -> Error {
        Error {
            rms: (errors.iter().map(|e| e * e).sum::<f64>() / errors.len().max(1) as f64).sqrt(),
            worst: errors.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// How one calibration did on the scene's nodes.
#[derive(Debug, Clone, Copy, Default)]
struct FormFigures {
    /// The form applied to the true node pixels: the calibration's own error.
    predicted: Error,
    /// Every node the controller holds, each against the truth junction nearest to where
    /// the daemon saw it (through the form's pixel): what a knife would be sent to.
    sent: Error,
    /// Nodes the controller holds, and those with no truth junction within 0.3 cells.
    sent_nodes: usize,
    false_nodes: usize,
    /// The controller's junctions (degree 3): detection, map and link included.
    measured: Error,
    /// Truth nodes the controller has as junctions.
    matched: usize,
    /// The controller's nodes of degree 2 and 1 (at the image border, where walls leave
    /// the image, a node is placed from the walls in view).
    partial: Error,
    partials: usize,
    /// Sent nodes by the distance of their truth junction to the image border (closer than
    /// half a cell, where a wall, 0.58 cells long, may leave the image; half a cell to one
    /// cell; farther), junctions and nodes of degree 1-2 apart.
    by_border: [[(Error, usize); 2]; 3],
    /// Junctions in the image's corners (beyond 80 % of the half diagonal).
    corner_worst: f64,
    corners: usize,
}

struct TruthNode {
    px: [f64; 2],
    mm: [f64; 2],
}

struct SceneFigures {
    seed: u64,
    scene: Value,
    reprojection_rms_px: f64,
    truth_nodes: usize,
    cell_px: f64,
    camera: FormFigures,
    true_camera: FormFigures,
    homography: FormFigures,
    scale: FormFigures,
}

fn figures(
    calibration: &CalibrationConfig,
    nodes: &[TruthNode],
    at_controller: &[([f64; 2], u64)],
    size: [f64; 2],
    cell_px: f64,
) -> FormFigures {
    let mapping = Mapping::new(calibration).unwrap();
    let predicted: Vec<f64> = nodes
        .iter()
        .map(|n| {
            let (x, y) = mapping.to_mm(n.px[0], n.px[1]).unwrap();
            (x - n.mm[0]).hypot(y - n.mm[1])
        })
        .collect();
    let (centre, half_diagonal) = (
        [(size[0] - 1.0) / 2.0, (size[1] - 1.0) / 2.0],
        size[0].hypot(size[1]) / 2.0,
    );
    let border_band = |p: [f64; 2]| {
        let d = p[0]
            .min(p[1])
            .min(size[0] - 1.0 - p[0])
            .min(size[1] - 1.0 - p[1]);
        usize::from(d >= 0.5 * cell_px) + usize::from(d >= cell_px)
    };
    // Each controller node back to the pixel the daemon saw it at, through the same form,
    // and to the truth node there: the pairing cannot depend on how far off the mm are.
    let (mut sent, mut measured, mut partial, mut corner) = (vec![], vec![], vec![], vec![]);
    let mut by_border: [[Vec<f64>; 2]; 3] = Default::default();
    let mut false_nodes = 0;
    for &(m, degree) in at_controller {
        let nearest = mapping.to_px(m[0], m[1]).and_then(|(u, v)| {
            nodes
                .iter()
                .map(|n| ((n.px[0] - u).hypot(n.px[1] - v), n))
                .min_by(|a, b| a.0.total_cmp(&b.0))
        });
        let Some((_, n)) = nearest.filter(|(d, _)| *d < 0.3 * cell_px) else {
            false_nodes += 1;
            eprintln!(
                "no truth junction near the controller's node at {:.1}, {:.1} mm (pixel {:?}, \
                 degree {degree})",
                m[0],
                m[1],
                mapping.to_px(m[0], m[1])
            );
            continue;
        };
        let e = (m[0] - n.mm[0]).hypot(m[1] - n.mm[1]);
        sent.push(e);
        by_border[border_band(n.px)][usize::from(degree != 3)].push(e);
        if degree == 3 {
            measured.push(e);
            if (n.px[0] - centre[0]).hypot(n.px[1] - centre[1]) > 0.8 * half_diagonal {
                corner.push(e);
            }
        } else {
            partial.push(e);
        }
    }
    FormFigures {
        predicted: Error::of(&predicted),
        sent: Error::of(&sent),
        sent_nodes: at_controller.len(),
        false_nodes,
        measured: Error::of(&measured),
        matched: measured.len(),
        partial: Error::of(&partial),
        partials: partial.len(),
        by_border: by_border.map(|band| band.map(|e| (Error::of(&e), e.len()))),
        corner_worst: corner.iter().copied().fold(0.0, f64::max),
        corners: corner.len(),
    }
}

/// Least squares homography from pixels to mm (normalized DLT).
fn fit_homography(px: &[[f64; 2]], mm: &[[f64; 2]]) -> [[f64; 3]; 3] {
    let mut a = DMatrix::<f64>::zeros(2 * px.len(), 9);
    let (sp, sm) = (1e-3, 1e-2);
    for (k, (p, m)) in px.iter().zip(mm).enumerate() {
        let (x, y, u, v) = (p[0] * sp, p[1] * sp, m[0] * sm, m[1] * sm);
        a.row_mut(2 * k)
            .copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        a.row_mut(2 * k + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v]);
    }
    let eig = (a.transpose() * &a).symmetric_eigen();
    let h = eig.eigenvectors.column(eig.eigenvalues.imin()).into_owned();
    // Undo the scaling: H = diag(1/sm, 1/sm, 1) · Hn · diag(sp, sp, 1).
    let mut out = [[0.0; 3]; 3];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            let left = if r < 2 { 1.0 / sm } else { 1.0 };
            let right = if c < 2 { sp } else { 1.0 };
            *v = left * h[3 * r + c] * right / h[8];
        }
    }
    out
}

/// Least squares mm = origin + scale · pixel (the scale form: no rotation, no perspective).
fn fit_scale(px: &[[f64; 2]], mm: &[[f64; 2]]) -> (f64, [f64; 2]) {
    let mut a = DMatrix::<f64>::zeros(2 * px.len(), 3);
    let mut b = DVector::<f64>::zeros(2 * px.len());
    for (k, (p, m)) in px.iter().zip(mm).enumerate() {
        a.row_mut(2 * k).copy_from_slice(&[p[0], 1.0, 0.0]);
        a.row_mut(2 * k + 1).copy_from_slice(&[p[1], 0.0, 1.0]);
        b[2 * k] = m[0];
        b[2 * k + 1] = m[1];
    }
    let x = a.svd(true, true).solve(&b, 1e-12).unwrap();
    (x[0], [x[1], x[2]])
}

fn write_config(path: &Path, calibration: &CalibrationConfig) {
    #[derive(serde::Serialize)]
    struct Wrapper<'a> {
        calibration: &'a CalibrationConfig,
    }
    let text = toml::to_string(&Wrapper { calibration }).unwrap();
    std::fs::write(path, text).unwrap();
}

fn run_scene(seed: u64, size: &str, dir: &Path) -> SceneFigures {
    let scene_dir = dir.join(format!("scene_{seed}"));
    let s = scene_dir.to_str().unwrap();
    // A scene the bench wrote before is drawn again only when missing (it is the same).
    if !scene_dir.join("truth.json").exists() {
        let _ = std::fs::remove_dir_all(&scene_dir);
        run(&[
            "synth",
            "--scene",
            s,
            "--seed",
            &seed.to_string(),
            "--size",
            size,
        ]);
    }
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(scene_dir.join("truth.json")).unwrap())
            .unwrap();
    let scene = truth["scene"].clone();
    let board = scene["board"].as_str().unwrap().to_string();
    let height = scene["block_height_mm"].as_f64().unwrap();
    let dims = [
        scene["width"].as_f64().unwrap(),
        scene["height"].as_f64().unwrap(),
    ];
    let nodes: Vec<TruthNode> = truth["nodes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| TruthNode {
            px: [n["x_px"].as_f64().unwrap(), n["y_px"].as_f64().unwrap()],
            mm: [n["x_mm"].as_f64().unwrap(), n["y_mm"].as_f64().unwrap()],
        })
        .collect();
    let cell_px = truth["cell_size_px"].as_f64().unwrap();

    let mut views: Vec<PathBuf> = std::fs::read_dir(scene_dir.join("views"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    views.sort();
    let calibration_path = scene_dir.join("calibration.toml");
    let mut args: Vec<String> = vec![
        "calibrate".into(),
        "--board".into(),
        board.clone(),
        "--table".into(),
        scene_dir.join("table.png").display().to_string(),
        "--out".into(),
        calibration_path.display().to_string(),
    ];
    args.extend(views.iter().map(|p| p.display().to_string()));
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_, stderr) = run(&argv);
    let reprojection_rms_px: f64 = stderr
        .split("reprojection RMS ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no reprojection RMS in:\n{stderr}"));
    let text = std::fs::read_to_string(&calibration_path).unwrap();
    let mut camera: CalibrationConfig = toml::from_str::<toml::Value>(&text).unwrap()
        ["calibration"]
        .clone()
        .try_into()
        .unwrap();
    // The user's one edit: the block's height.
    camera.block_height_mm = height;

    // The flat forms from the table view's corners, as someone would fit them by hand.
    let spec: Vec<&str> = board
        .trim_start_matches("chessboard:")
        .split([':', 'x'])
        .collect();
    let (cols, rows, square): (i32, i32, f64) = (
        spec[0].parse().unwrap(),
        spec[1].parse().unwrap(),
        spec[2].parse().unwrap(),
    );
    let table = image::open(scene_dir.join("table.png")).unwrap().to_luma8();
    let grid = find_grid(&table)
        .and_then(|g| g.as_whole_board(cols, rows))
        .expect("the table view's board");
    let px: Vec<[f64; 2]> = grid.corners.iter().map(|c| c.px).collect();
    let mm: Vec<[f64; 2]> = grid
        .corners
        .iter()
        .map(|c| [f64::from(c.i) * square, f64::from(c.j) * square])
        .collect();
    let homography = CalibrationConfig {
        homography: Some(fit_homography(&px, &mm)),
        ..CalibrationConfig::default()
    };
    let (mm_per_px, origin_mm) = fit_scale(&px, &mm);
    let scale = CalibrationConfig {
        mm_per_px,
        origin_mm,
        ..CalibrationConfig::default()
    };
    let truth_camera: CalibrationConfig = toml::from_str::<toml::Value>(
        &std::fs::read_to_string(scene_dir.join("camera.toml")).unwrap(),
    )
    .unwrap()["calibration"]
        .clone()
        .try_into()
        .unwrap();

    let recording = scene_dir.join("block");
    let form = |name: &str, calibration: &CalibrationConfig| {
        let config = scene_dir.join(format!("config_{name}.toml"));
        write_config(&config, calibration);
        let at_controller = nodes_at_the_controller(&recording, &config);
        figures(calibration, &nodes, &at_controller, dims, cell_px)
    };
    SceneFigures {
        seed,
        reprojection_rms_px,
        truth_nodes: nodes.len(),
        cell_px,
        camera: form("camera", &camera),
        true_camera: form("true_camera", &truth_camera),
        homography: form("homography", &homography),
        scale: form("scale", &scale),
        scene,
    }
}

fn header() -> String {
    "| seed | size | mm/px | camera mm | tilt ° | k1 | block mm | views | reproj px | \
     calibrated, predicted: RMS / worst mm | calibrated, every node sent: RMS / worst mm (sent, \
     false) | junctions (degree 3): RMS / worst mm (matched / truth; corner nodes: worst) | \
     degree 1-2: RMS / worst mm (count) | true camera, every node sent: RMS / worst mm | \
     homography: predicted, measured RMS / worst mm | scale: predicted, measured RMS / worst mm |\n\
     |---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
        .to_string()
}

fn error(e: Error) -> String {
    format!("{:.3} / {:.3}", e.rms, e.worst)
}

/// An error over `count` nodes, or a dash for none.
fn counted(e: Error, count: usize) -> String {
    match count {
        0 => "–".to_string(),
        _ => format!("{} ({count})", error(e)),
    }
}

/// Every node the controller holds, or that it holds none.
fn sent(f: &FormFigures) -> String {
    match f.sent_nodes {
        0 => "no map at the controller".to_string(),
        _ => error(f.sent),
    }
}

fn row(f: &SceneFigures) -> String {
    let s = &f.scene;
    let g = |k: &str| s[k].as_f64().unwrap_or(f64::NAN);
    let c = &f.camera;
    format!(
        "| {} | {}x{} | {:.3} | {:.0} | {:.1} | {:.3} | {:.1} | {} | {:.3} | {} | {} ({}, {}) | \
         {} ({} / {}; {} corner nodes: {:.3}) | {} | {} | {}, {} | {}, {} |",
        f.seed,
        g("width"),
        g("height"),
        g("mm_per_px"),
        g("camera_height_mm"),
        g("tilt_deg"),
        s["camera"]["k1"].as_f64().unwrap_or(f64::NAN),
        g("block_height_mm"),
        s["view_poses"].as_array().map_or(0, Vec::len),
        f.reprojection_rms_px,
        error(c.predicted),
        sent(c),
        c.sent_nodes,
        c.false_nodes,
        if c.matched == 0 {
            "–".to_string()
        } else {
            error(c.measured)
        },
        c.matched,
        f.truth_nodes,
        c.corners,
        c.corner_worst,
        counted(c.partial, c.partials),
        sent(&f.true_camera),
        error(f.homography.predicted),
        sent(&f.homography),
        error(f.scale.predicted),
        sent(&f.scale),
    )
}

fn border_header() -> String {
    "| seed | cell px | under ½ cell from the border: junctions | degree 1-2 | ½ to 1 cell: \
     junctions | degree 1-2 | farther: junctions | degree 1-2 |\n|---|---|---|---|---|---|---|---|"
        .to_string()
}

/// Every node sent through the calibration, by its truth junction's distance to the image
/// border and its degree: RMS / worst mm (count).
fn border_row(f: &SceneFigures) -> String {
    let bands = f
        .camera
        .by_border
        .iter()
        .flatten()
        .map(|&(e, n)| counted(e, n))
        .collect::<Vec<_>>()
        .join(" | ");
    format!("| {} | {:.1} | {bands} |", f.seed, f.cell_px)
}

#[test]
fn synth_scene_calibrate_replay_link_controller_in_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    let f = run_scene(1, "640x480", dir.path());
    eprintln!("{}\n{}", header(), row(&f));
    eprintln!("{}\n{}", border_header(), border_row(&f));
    // Floors from the measured figures (docs/calibration.md), with room for the machine's
    // noise but none for a lost term of the geometry. The targets are 0.1 mm RMS and
    // 0.3 mm worst; the true camera meets them on this scene, the calibrated one not yet.
    assert!(f.reprojection_rms_px <= 0.07, "{}", f.reprojection_rms_px);
    assert!(f.camera.matched * 10 >= f.truth_nodes * 9, "{}", row(&f));
    assert!(f.true_camera.measured.rms <= 0.08, "{}", row(&f));
    assert!(f.true_camera.measured.worst <= 0.2, "{}", row(&f));
    assert!(f.camera.predicted.rms <= 0.13, "{:?}", f.camera.predicted);
    assert!(f.camera.measured.rms <= 0.15, "{}", row(&f));
    assert!(f.camera.measured.worst <= 0.3, "{}", row(&f));
    // Every node sent, the border's included (measured 0.123 / 0.219 mm, 7 of 716 with no
    // truth junction near).
    assert!(f.camera.sent.rms <= 0.15, "{}", row(&f));
    assert!(f.camera.sent.worst <= 0.3, "{}", row(&f));
    assert!(
        f.camera.false_nodes * 50 <= f.camera.sent_nodes,
        "{}",
        row(&f)
    );
    assert!(f.camera.corners > 20, "{}", row(&f));
    // The flat forms are off by what their geometry leaves out (here mostly the block's
    // 31 mm: 2.6 % of the distance from the point under the camera), far more than the
    // camera form.
    assert!(f.homography.predicted.rms > 2.0, "{}", row(&f));
    assert!(
        f.homography.measured.rms > 10.0 * f.camera.measured.rms,
        "{}",
        row(&f)
    );
    assert!(
        f.scale.measured.rms > 10.0 * f.camera.measured.rms,
        "{}",
        row(&f)
    );
}

/// Scene 6's block at 640×480, without the calibration: a face sheet under 12.5 mm cells of a
/// 12 mm block, lit by a key light, so the walls' shadows on the bright sheet are dark bands
/// of 8-15 px beside thin bright top edges. Voting the polarity at the ridge distance (5 px)
/// took the shadows for dark walls (main before: node F1 0.34, RMS 4.3 px); voting at the
/// reach of a top edge finds the bright walls (F1 0.676, RMS 1.79 px); the walls that show
/// only as the fall from the lit sheet into their shadow are found by that fall and placed on
/// its bright shoulder (`ridge::add_shadow_steps`, `fit::shadow_shoulder`: F1 0.925, RMS
/// 0.635 px), with a profile every pixel up to a pixel from the end nodes
/// (`fit::SHADOW_TRIM_PX`; measured: F1 0.925, RMS 0.523 px). Floors a little below the
/// measured figures, still short of issue 15's targets (F1 0.995, RMS 0.3 px;
/// docs/results.md).
#[test]
fn a_face_sheet_lit_from_above_has_bright_walls() {
    let scene = Scene::draw(6, [640, 480]).unwrap();
    let view = View {
        camera: scene.camera,
        pose: scene.table,
    };
    let (gray, truth) = render_block("3d_above", 6, &view, scene.block_height_mm, 0).unwrap();
    let det = GraphDetector::new(&GraphParams::default()).detect(&gray, &mut Trace::default());
    let m = eval::score(&det, &truth).metrics();
    println!("scene 6 block, 640x480: {m:?}");
    assert!(m.node_f1.unwrap() >= 0.9, "{m:?}");
    assert!(m.node_rms_px.unwrap() <= 0.56, "{m:?}");
}

/// `benches/calib_table.sh`: CALIB_SEEDS (e.g. "1 2 3 4 5") at CALIB_SIZE (default
/// 1280x960), one table row per seed; the scenes stay in target/calib-scenes/SIZE/.
#[test]
#[ignore]
fn table() {
    let seeds: Vec<u64> = std::env::var("CALIB_SEEDS")
        .unwrap_or_else(|_| "1 2 3".into())
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    let size = std::env::var("CALIB_SIZE").unwrap_or_else(|_| "1280x960".into());
    // Kept for benches/calib_opencv.sh, which calibrates the same scenes with OpenCV.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("target/calib-scenes")
        .join(&size);
    std::fs::create_dir_all(&dir).unwrap();
    println!("{}", header());
    let mut scenes = Vec::new();
    for seed in seeds {
        let f = run_scene(seed, &size, &dir);
        println!("{}", row(&f));
        scenes.push(f);
    }
    println!("\n{}", border_header());
    for f in &scenes {
        println!("{}", border_row(f));
    }
}
