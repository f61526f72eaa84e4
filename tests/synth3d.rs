//! The 3D renderer: rays land where the camera model projects (points at known 3D positions
//! are found again within 0.1 px), its truth is consistent in pixels and in table mm, its
//! frames look like the block in its light, seeds are reproducible, and the CLI refuses bad
//! sizes with one line.

use honeycombd::calib::model::{Camera, Pose};
use honeycombd::tools::synth::scene3d::{render, render_points, View, PRESETS};
use honeycombd::tools::truth::Truth;
use image::GrayImage;

/// A tilted camera with barrel distortion and decentring, 500 mm above the table.
fn tilted_view() -> View {
    let camera = Camera {
        width: 320,
        height: 240,
        fx: 2400.0,
        fy: 2404.0,
        cx: 163.2,
        cy: 117.9,
        k1: -0.3,
        k2: 0.1,
        p1: 4e-4,
        p2: -3e-4,
        k3: 0.0,
    };
    let tilt = 10f64.to_radians();
    let rvec = [tilt * 0.6, tilt * 0.8, 0.0];
    View {
        camera,
        pose: Pose {
            rvec,
            tvec: [1.5, -2.0, 500.0],
        },
    }
}

#[test]
fn points_at_known_3d_positions_are_found_within_a_tenth_of_a_pixel() {
    let view = tilted_view();
    // Points on the table, on a 40 mm block's top face and between, across the field.
    let mut points = Vec::new();
    for (i, (u, v)) in [
        (0.15, 0.2),
        (0.5, 0.5),
        (0.85, 0.15),
        (0.2, 0.8),
        (0.8, 0.85),
        (0.55, 0.25),
    ]
    .iter()
    .enumerate()
    {
        let z = -40.0 * (i as f64 / 5.0);
        // Find the table point seen at (u, v) of the image at height z by bisection on x, y.
        let target = [u * 319.0, v * 239.0];
        let mut p = [0.0, 0.0];
        for _ in 0..60 {
            let got = view.project([p[0], p[1], z]).unwrap();
            // About 0.2 mm per pixel; a damped step converges for this mild camera.
            p[0] += 0.15 * (target[0] - got[0]);
            p[1] += 0.15 * (target[1] - got[1]);
        }
        points.push([p[0] + 0.013 * i as f64, p[1] - 0.007 * i as f64, z]);
    }
    let image = render_points(&view, &points, 0.5);
    let mut worst = 0.0f64;
    for q in &points {
        let want = view.project(*q).unwrap();
        let (mut m0, mut mx, mut my) = (0.0, 0.0, 0.0);
        let (cx, cy) = (want[0].round() as i64, want[1].round() as i64);
        for y in cy - 7..=cy + 7 {
            for x in cx - 7..=cx + 7 {
                let v = f64::from(image.get_pixel(x as u32, y as u32)[0]);
                m0 += v;
                mx += v * x as f64;
                my += v * y as f64;
            }
        }
        assert!(m0 > 255.0 * 5.0, "point {q:?} not rendered near {want:?}");
        let got = [mx / m0, my / m0];
        let err = (got[0] - want[0]).hypot(got[1] - want[1]);
        assert!(
            err < 0.1,
            "point {q:?}: found at {got:?}, projected at {want:?} ({err:.3} px)"
        );
        worst = worst.max(err);
    }
    println!("worst distance between found and projected point: {worst:.4} px");
}

fn camera_of(t: &Truth) -> (Camera, Pose) {
    let c = &t.params["camera"];
    (
        serde_json::from_value(c["camera"].clone()).unwrap(),
        serde_json::from_value(c["pose"].clone()).unwrap(),
    )
}

fn check_truth(name: &str, image: &GrayImage, t: &Truth) {
    assert_eq!(
        (image.width(), image.height()),
        (t.width, t.height),
        "{name}"
    );
    assert!(t.nodes.len() > 30, "{name}: {} nodes", t.nodes.len());
    for (i, n) in t.nodes.iter().enumerate() {
        assert_eq!(n.id as usize, i, "{name}");
        assert!(n.degree == 3, "{name}: node {i} degree {}", n.degree);
    }
    assert!(t.edges.len() > t.nodes.len(), "{name}");
    // The table-mm nodes at the top face project onto the pixel nodes through the camera.
    let (camera, pose) = camera_of(t);
    let z = t.params["top_z_mm"].as_f64().unwrap();
    let mm: Vec<[f64; 2]> = serde_json::from_value(t.params["nodes_mm"].clone()).unwrap();
    assert_eq!(mm.len(), t.nodes.len(), "{name}");
    for (n, q) in t.nodes.iter().zip(&mm) {
        let px = camera.project(pose.to_camera([q[0], q[1], z])).unwrap();
        assert!(
            (px[0] - n.x).abs() < 1e-3 && (px[1] - n.y).abs() < 1e-3,
            "{name}: node {} at ({}, {}) but its mm position projects to {px:?}",
            n.id,
            n.x,
            n.y
        );
    }
    let foil = t.wall_px;
    assert!((0.4..=0.8).contains(&foil), "{name}: foil {foil} px");
    assert!(
        (12.0..=70.0).contains(&t.cell_size_px),
        "{name}: cell {} px",
        t.cell_size_px
    );
}

/// Grey level at a sub-pixel position, bilinear.
fn at(image: &GrayImage, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let g = |i: f64, j: f64| f64::from(image.get_pixel(i as u32, j as u32)[0]);
    let top = g(x0, y0) * (1.0 - fx) + g(x0 + 1.0, y0) * fx;
    let bottom = g(x0, y0 + 1.0) * (1.0 - fx) + g(x0 + 1.0, y0 + 1.0) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Median, over the walls within `radius` of the image centre, of the grey at the wall's
/// midpoint minus the grey a third of a cell to either side (the cell's inside).
fn wall_contrast(image: &GrayImage, t: &Truth, radius: f64) -> f64 {
    let c = [f64::from(t.width) / 2.0, f64::from(t.height) / 2.0];
    let mut contrasts: Vec<f64> = t
        .edges
        .iter()
        .filter_map(|e| {
            let (a, b) = (t.nodes[e.a as usize], t.nodes[e.b as usize]);
            let m = [(a.x + b.x) / 2.0, (a.y + b.y) / 2.0];
            if (m[0] - c[0]).hypot(m[1] - c[1]) > radius {
                return None;
            }
            let len = (b.x - a.x).hypot(b.y - a.y);
            let n = [-(b.y - a.y) / len, (b.x - a.x) / len];
            let off = t.cell_size_px / 3.0;
            let side = |s: f64| at(image, m[0] + s * off * n[0], m[1] + s * off * n[1]);
            Some(at(image, m[0], m[1]) - (side(1.0) + side(-1.0)) / 2.0)
        })
        .collect();
    assert!(
        contrasts.len() >= 5,
        "{} walls near the centre",
        contrasts.len()
    );
    contrasts.sort_by(f64::total_cmp);
    contrasts[contrasts.len() / 2]
}

#[test]
fn every_preset_renders_consistent_truth() {
    for preset in PRESETS {
        let (image, t) = render(preset, 3, Some([320, 240])).unwrap();
        check_truth(preset, &image, &t);
    }
}

#[test]
fn the_light_table_shows_faint_dark_foils_on_a_bright_panel() {
    let (image, t) = render("3d_table", 11, Some([640, 480])).unwrap();
    let mut grey: Vec<u8> = image.as_raw().clone();
    grey.sort_unstable();
    let panel = f64::from(grey[grey.len() * 3 / 4]);
    assert!((225.0..=250.0).contains(&panel), "panel at {panel}");
    let contrast = wall_contrast(&image, &t, 120.0);
    assert!(
        (-80.0..=-5.0).contains(&contrast),
        "foils near the centre {contrast} grey levels from the panel"
    );
}

#[test]
fn lit_from_above_the_foil_edges_are_bright_on_a_darker_table() {
    let (image, t) = render("3d_above", 12, Some([640, 480])).unwrap();
    let contrast = wall_contrast(&image, &t, 120.0);
    assert!(
        contrast > 20.0,
        "foils near the centre only {contrast} above the cells"
    );
}

#[test]
fn a_seed_gives_the_same_frame_and_another_seed_another_block() {
    let (a, ta) = render("3d_tilt", 5, Some([160, 120])).unwrap();
    let (b, tb) = render("3d_tilt", 5, Some([160, 120])).unwrap();
    assert_eq!(a, b);
    assert_eq!(ta, tb);
    let (_, tc) = render("3d_tilt", 6, Some([160, 120])).unwrap();
    assert_ne!(ta.nodes, tc.nodes);
}

#[test]
fn cli_writes_3d_frames_and_refuses_bad_sizes_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_honeycombd"))
            .args(["synth", "--out"])
            .arg(dir.path())
            .args(extra)
            .output()
            .unwrap()
    };
    let ok = run(&["--preset", "3d_table", "--seed", "4", "--size", "96x64"]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let t = Truth::load(&dir.path().join("3d_table_4.truth.json")).unwrap();
    assert_eq!((t.width, t.height), (96, 64));
    assert!(dir.path().join("3d_table_4.png").exists());
    for (args, word) in [
        (vec!["--preset", "3d_table", "--size", "8x8"], "8x8"),
        (vec!["--preset", "3d_table", "--size", "wide"], "wide"),
        (vec!["--preset", "clean", "--size", "64x64"], "--size"),
        (vec!["--preset", "3d_glossy"], "3d_glossy"),
    ] {
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(word), "{args:?}: {err}");
    }
}
