//! The synthetic renderer: its truth is consistent and accurate, seeds are reproducible,
//! every preset renders what it promises, and bad preset names are clear errors.

use honeycombd::tools::synth::{render, PRESETS};
use honeycombd::tools::truth::Truth;
use image::GrayImage;
use std::collections::HashMap;

/// Checks the truth's own rules; returns nothing, panics naming the frame on a violation.
fn check_truth(name: &str, image: &GrayImage, t: &Truth) {
    assert_eq!(
        (image.width(), image.height()),
        (t.width, t.height),
        "{name}"
    );
    let (w, h) = (f64::from(t.width), f64::from(t.height));
    assert!(!t.nodes.is_empty(), "{name}: no nodes");
    let mut by_id = HashMap::new();
    for (i, n) in t.nodes.iter().enumerate() {
        assert_eq!(n.id as usize, i, "{name}: ids are not 0..N");
        assert!(
            n.x >= 2.0 && n.x <= w - 3.0 && n.y >= 2.0 && n.y <= h - 3.0,
            "{name}: node {} at ({}, {}) outside the 2 px margin",
            n.id,
            n.x,
            n.y
        );
        assert!(
            (2..=3).contains(&n.degree),
            "{name}: node {} degree {}",
            n.id,
            n.degree
        );
        by_id.insert(n.id, *n);
    }
    let mut incident: HashMap<u32, u8> = HashMap::new();
    for e in &t.edges {
        assert!(
            by_id.contains_key(&e.a) && by_id.contains_key(&e.b),
            "{name}: edge {e:?}"
        );
        assert_ne!(e.a, e.b, "{name}: loop edge");
        *incident.entry(e.a).or_default() += 1;
        *incident.entry(e.b).or_default() += 1;
    }
    // Away from the borders every wall of a node is in `edges`, so the counts agree.
    let reach = 1.5 * t.cell_size_px;
    let mut inner = 0;
    for n in &t.nodes {
        let count = incident.get(&n.id).copied().unwrap_or(0);
        assert!(
            count <= n.degree,
            "{name}: node {} has {count} edges > degree",
            n.id
        );
        if n.x > reach && n.y > reach && n.x < w - reach && n.y < h - reach {
            assert_eq!(
                count, n.degree,
                "{name}: node {} at ({}, {})",
                n.id, n.x, n.y
            );
            inner += 1;
        }
    }
    assert!(inner * 2 > t.nodes.len(), "{name}: too few inner nodes");
    let nominal = t.params["cell_px"].as_f64().expect("cell_px in params");
    assert!(
        (t.cell_size_px / nominal - 1.0).abs() < 0.12,
        "{name}: cell_size_px {} vs nominal {nominal}",
        t.cell_size_px
    );
    // A hexagonal tiling has two nodes per cell and three walls per two nodes.
    let per_cell = w * h / (3f64.sqrt() / 2.0 * t.cell_size_px * t.cell_size_px);
    let ratio = t.nodes.len() as f64 / (2.0 * per_cell);
    assert!(
        (0.8..1.2).contains(&ratio),
        "{name}: {} nodes for {per_cell:.0} cells",
        t.nodes.len()
    );
    assert!(
        t.edges.len() as f64 > 1.35 * t.nodes.len() as f64,
        "{name}: too few edges"
    );
}

fn bilinear(img: &GrayImage, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let at = |dx: f64, dy: f64| {
        let px = (x0 + dx).clamp(0.0, f64::from(img.width() - 1)) as u32;
        let py = (y0 + dy).clamp(0.0, f64::from(img.height() - 1)) as u32;
        f64::from(img.get_pixel(px, py)[0])
    };
    let top = at(0.0, 0.0) * (1.0 - fx) + at(1.0, 0.0) * fx;
    let bottom = at(0.0, 1.0) * (1.0 - fx) + at(1.0, 1.0) * fx;
    top * (1.0 - fy) + bottom * fy
}

/// Signed offsets (pixels) of the grey-level ridge from the truth line at each wall's middle:
/// the centroid of the brightness above the local minimum across the wall.
fn ridge_offsets(img: &GrayImage, t: &Truth) -> Vec<f64> {
    let by_id: HashMap<u32, (f64, f64)> = t.nodes.iter().map(|n| (n.id, (n.x, n.y))).collect();
    let half = 2.0 * t.wall_px;
    let mut out = Vec::new();
    for e in &t.edges {
        let (ax, ay) = by_id[&e.a];
        let (bx, by) = by_id[&e.b];
        let len = (bx - ax).hypot(by - ay);
        let (nx, ny) = (-(by - ay) / len, (bx - ax) / len);
        let (mx, my) = ((ax + bx) / 2.0, (ay + by) / 2.0);
        // Average three profiles along the middle third of the wall against noise.
        let steps = 41;
        let mut profile = vec![0.0; steps];
        for along in [-0.15, 0.0, 0.15] {
            let (cx, cy) = (mx + along * (bx - ax), my + along * (by - ay));
            for (k, p) in profile.iter_mut().enumerate() {
                let s = -half + 2.0 * half * k as f64 / (steps - 1) as f64;
                *p += bilinear(img, cx + s * nx, cy + s * ny);
            }
        }
        let floor = profile.iter().cloned().fold(f64::INFINITY, f64::min);
        let (mut m0, mut m1) = (0.0, 0.0);
        for (k, p) in profile.iter().enumerate() {
            let s = -half + 2.0 * half * k as f64 / (steps - 1) as f64;
            m0 += p - floor;
            m1 += (p - floor) * s;
        }
        out.push(m1 / m0);
    }
    out
}

#[test]
fn every_preset_renders_consistent_truth() {
    for preset in PRESETS {
        let (image, truth) = render(preset, 1).unwrap();
        check_truth(&format!("{preset}_1"), &image, &truth);
        assert_eq!(truth.preset, *preset);
        assert_eq!(truth.seed, 1);
    }
}

#[test]
fn presets_have_their_sizes() {
    let cell = |p: &str| render(p, 2).unwrap().1.cell_size_px;
    assert!((14.5..=18.5).contains(&cell("small_cells")));
    assert!((88.0..=122.0).contains(&cell("large_cells")));
    let (hd, truth) = render("hd", 2).unwrap();
    assert_eq!(hd.dimensions(), (1920, 1080));
    assert!((40.0..=50.0).contains(&truth.cell_size_px));
}

#[test]
fn truth_lies_on_the_rendered_walls() {
    let (image, truth) = render("clean", 4).unwrap();
    let offsets = ridge_offsets(&image, &truth);
    let rms = (offsets.iter().map(|o| o * o).sum::<f64>() / offsets.len() as f64).sqrt();
    let mean = offsets.iter().sum::<f64>() / offsets.len() as f64;
    assert!(
        rms < 0.12,
        "ridge RMS offset {rms:.3} px over {} walls",
        offsets.len()
    );
    assert!(mean.abs() < 0.02, "ridge mean offset {mean:.3} px");
}

#[test]
fn same_seed_same_bytes_other_seed_other_frame() {
    let (a, ta) = render("paper", 11).unwrap();
    let (b, tb) = render("paper", 11).unwrap();
    assert_eq!(a.as_raw(), b.as_raw());
    assert_eq!(
        serde_json::to_string(&ta).unwrap(),
        serde_json::to_string(&tb).unwrap()
    );
    let (c, tc) = render("paper", 12).unwrap();
    assert_ne!(a.as_raw(), c.as_raw());
    assert_ne!(ta.nodes[0], tc.nodes[0]);
}

#[test]
fn backlit_walls_are_dark_on_bright() {
    // Grey level at wall middles against cell centres (node triples' centroids are inside
    // cells only for the cell's own nodes, so use a point off each wall instead).
    let contrast = |preset: &str| {
        let (img, t) = render(preset, 5).unwrap();
        let by_id: HashMap<u32, (f64, f64)> = t.nodes.iter().map(|n| (n.id, (n.x, n.y))).collect();
        let (mut on, mut off) = (0.0, 0.0);
        for e in &t.edges {
            let (ax, ay) = by_id[&e.a];
            let (bx, by) = by_id[&e.b];
            let len = (bx - ax).hypot(by - ay);
            let (mx, my) = ((ax + bx) / 2.0, (ay + by) / 2.0);
            let d = 0.25 * t.cell_size_px;
            on += bilinear(&img, mx, my);
            off += bilinear(&img, mx - d * (by - ay) / len, my + d * (bx - ax) / len);
        }
        (on - off) / t.edges.len() as f64
    };
    let backlit = contrast("backlit");
    let clean = contrast("clean");
    assert!(backlit < -80.0, "backlit wall minus cell {backlit:.1}");
    assert!(clean > 80.0, "clean wall minus cell {clean:.1}");
}

#[test]
fn defects_have_degree_two_nodes_and_a_crushed_cell() {
    let (_, t) = render("defects", 1).unwrap();
    let twos = t.nodes.iter().filter(|n| n.degree == 2).count();
    let missing = t.params["missing_wall_midpoints_px"]
        .as_array()
        .unwrap()
        .len();
    assert!((5..=8).contains(&missing));
    assert_eq!(twos, 2 * missing);
    assert!(t.params["crush"].is_object());
    let (_, clean) = render("clean", 1).unwrap();
    assert!(clean.nodes.iter().all(|n| n.degree == 3));
}

#[test]
fn unknown_preset_is_a_clear_input_error() {
    let err = render("glossy", 1).unwrap_err();
    assert!(err.downcast_ref::<honeycombd::InputError>().is_some());
    let msg = err.to_string();
    assert!(msg.contains("glossy"), "{msg}");
    for p in PRESETS {
        assert!(msg.contains(p), "{msg}");
    }
}

/// `honeycombd synth ARGS --out OUT`.
fn synth_cli(args: &[&str], out: &std::path::Path) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_honeycombd"))
        .arg("synth")
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

#[test]
fn cli_writes_png_and_truth_for_each_seed() {
    let dir = tempfile::tempdir().unwrap();
    let status = synth_cli(
        &["--preset", "small_cells", "--seed", "7", "--count", "2"],
        dir.path(),
    );
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    for seed in [7, 8] {
        let stem = format!("small_cells_{seed}");
        let img = image::open(dir.path().join(format!("{stem}.png")))
            .unwrap()
            .into_luma8();
        let truth = Truth::load(&dir.path().join(format!("{stem}.truth.json"))).unwrap();
        let (expected, expected_truth) = render("small_cells", seed).unwrap();
        assert_eq!(img.as_raw(), expected.as_raw());
        assert_eq!(truth.nodes.len(), expected_truth.nodes.len());
    }
    let bad = synth_cli(&["--preset", "nope"], &dir.path().join("never"));
    assert_eq!(bad.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("nope") && stderr.contains("backlit"),
        "{stderr}"
    );
    assert!(!dir.path().join("never").exists());
}

#[test]
fn parallax_truth_is_on_the_top_edges_not_the_bottom_copy() {
    let (img, t) = render("parallax", 1).unwrap();
    let cam = &t.params["camera"];
    let principal = [
        cam["principal"][0].as_f64().unwrap(),
        cam["principal"][1].as_f64().unwrap(),
    ];
    let shrink = cam["bottom_shrink"].as_f64().unwrap();
    let half_diag = f64::from(t.width).hypot(f64::from(t.height)) / 2.0;
    let (mut top, mut bottom, mut n) = (0.0, 0.0, 0);
    for node in &t.nodes {
        let (dx, dy) = (node.x - principal[0], node.y - principal[1]);
        if dx.hypot(dy) < 0.8 * half_diag {
            continue;
        }
        // The bottom edges are the top edges shrunk about the point below the camera.
        let (gx, gy) = (
            principal[0] + dx * (1.0 - shrink),
            principal[1] + dy * (1.0 - shrink),
        );
        assert!(dx.hypot(dy) * shrink > 6.0, "parallax too small to test");
        top += bilinear(&img, node.x, node.y);
        bottom += bilinear(&img, gx, gy);
        n += 1;
    }
    assert!(n > 20, "{n} corner nodes");
    let (top, bottom) = (top / n as f64, bottom / n as f64);
    assert!(
        top > bottom + 50.0,
        "top nodes {top:.0}, bottom-copy nodes {bottom:.0}"
    );
}

#[test]
fn a_still_sequence_is_one_block_under_new_noise_and_the_gantry_hides_a_band() {
    let dir = tempfile::tempdir().unwrap();
    let out = synth_cli(
        &[
            "--preset",
            "small_cells",
            "--seed",
            "7",
            "--count",
            "3",
            "--still",
            "--gantry",
            "0.3",
        ],
        dir.path(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let frame = |k: u32| {
        let stem = dir.path().join(format!("small_cells_7_frame{k}"));
        let image = image::open(stem.with_extension("png")).unwrap().to_luma8();
        let truth: Truth = serde_json::from_str(
            &std::fs::read_to_string(stem.with_extension("truth.json")).unwrap(),
        )
        .unwrap();
        (image, truth)
    };
    let (first, first_truth) = frame(0);
    let (middle, middle_truth) = frame(1);
    let (last, _) = frame(2);
    // One block: the same truth in every frame, but each frame its own sensor noise.
    assert_eq!(first_truth.nodes, middle_truth.nodes);
    assert_ne!(first.as_raw(), last.as_raw());
    // Midway the gantry covers the view's centre: a flat band where the first frame has walls.
    let spread = |img: &GrayImage, x0: u32| {
        let column: Vec<f64> = (0..img.height())
            .map(|y| f64::from(img.get_pixel(x0, y)[0]))
            .collect();
        let mean = column.iter().sum::<f64>() / column.len() as f64;
        (column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / column.len() as f64).sqrt()
    };
    let centre = first.width() / 2;
    assert!(
        spread(&middle, centre) < 0.5 * spread(&first, centre),
        "gantry {:.1} vs open {:.1}",
        spread(&middle, centre),
        spread(&first, centre)
    );
}

#[test]
fn a_still_sequence_refuses_the_3d_presets_and_a_gantry_wider_than_the_view() {
    for args in [
        &["--preset", "3d_table", "--still"][..],
        &["--preset", "paper", "--still", "--gantry", "1.5"][..],
        &["--preset", "paper", "--still", "--gantry", "NaN"][..],
    ] {
        let out = synth_cli(args, std::path::Path::new("/nonexistent/never-made"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains("--still") || err.contains("--gantry"), "{err}");
    }
}
