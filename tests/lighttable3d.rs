//! The `graph` recipe on ray-cast light-table frames (`synth` presets `3d_table`, `3d_deep`,
//! `3d_blur` odd seeds): faint sub-pixel foils on a bright panel and the bands of inner face
//! that perspective shows beside every top edge away from the centre. Floors hold what the
//! light-table path (outward step response, top edges fitted on the runs' outer edges) gives
//! on small frames of the development seeds; they are short of issue 15's targets (see
//! docs/results.md). Also: frames with no block or no sharp top face get a low confidence.

use honeycombd::map::Confidence;
use honeycombd::recipe::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::synth::scene3d::render;
use honeycombd::tools::truth::Truth;
use image::GrayImage;
use std::sync::OnceLock;

/// A 640×480 frame of `preset`, `seed` and its truth; the light-table frame of seed 11 is
/// rendered once for all tests.
fn frame(preset: &str, seed: u64) -> (GrayImage, Truth) {
    static TABLE_11: OnceLock<(GrayImage, Truth)> = OnceLock::new();
    if (preset, seed) == ("3d_table", 11) {
        return TABLE_11
            .get_or_init(|| render(preset, seed, Some([640, 480])).unwrap())
            .clone();
    }
    render(preset, seed, Some([640, 480])).unwrap()
}

/// The recipe's scores on a 640×480 frame of `preset`, `seed`.
fn detect_3d(preset: &str, seed: u64) -> eval::Metrics {
    let (gray, truth) = frame(preset, seed);
    let det = GraphDetector::new(&GraphParams::default()).detect(&gray, &mut Trace::default());
    let m = eval::score(&det, &truth).metrics();
    println!("{preset} {seed}: {m:?}");
    m
}

#[test]
fn light_table_frames_are_found_above_their_floors() {
    // (preset, seed, node F1, edge recall, node RMS px, |mean radial| px). Measured with the
    // top edges placed inside the runs' outer edges by the half width less each wall's own
    // band pull: 3d_table F1 0.997, R 0.983, RMS 0.443, radial -0.049; 3d_deep F1 0.995,
    // R 0.993, RMS 0.342, radial +0.132 (with one half width for every wall: RMS 0.761 and
    // 0.526, radial -0.617 and -0.326; the floors were RMS 0.9 and 0.65, radial 0.7 and 0.4).
    // With faint walls judged by their top-edge line (`fit::placement_residual`) and top
    // edges from steps without a ridge (`fit::step_edge`): 3d_table F1 0.997, R 0.995, RMS
    // 0.430, radial -0.044; 3d_deep F1 0.995, R 0.993, RMS 0.339, radial +0.133.
    let floors = [
        ("3d_table", 11, 0.99, 0.99, 0.47, 0.08),
        ("3d_deep", 11, 0.99, 0.985, 0.38, 0.16),
    ];
    for (preset, seed, f1, edge_r, rms, radial) in floors {
        let m = detect_3d(preset, seed);
        assert!(
            m.node_f1.unwrap() >= f1,
            "{preset} {seed}: node F1 {:?}",
            m.node_f1
        );
        assert!(
            m.edge_recall.unwrap() >= edge_r,
            "{preset} {seed}: edge R {:?}",
            m.edge_recall
        );
        assert!(
            m.node_rms_px.unwrap() <= rms,
            "{preset} {seed}: RMS {:?}",
            m.node_rms_px
        );
        let r = m.node_radial_px.unwrap();
        assert!(r.abs() <= radial, "{preset} {seed}: mean radial {r:.3} px");
    }
}

#[test]
fn a_tilted_light_table_frame_is_found_with_and_without_its_calibration() {
    // 3d_tilt seed 13: a light table seen 10° off straight down, so the bands' vanishing
    // point lies ~1000 px left of the frame (at 1280x960). Main before the vanishing point
    // took it at the frame centre: node F1 0.802 here (640x480), bottom edges taken for walls.
    let (gray, truth) = render("3d_tilt", 13, Some([640, 480])).unwrap();
    let score = |params: &GraphParams| {
        let det = GraphDetector::new(params).detect(&gray, &mut Trace::default());
        let m = eval::score(&det, &truth).metrics();
        println!("{:?}: {m:?}", params.vanishing_point);
        m
    };
    // Estimated from the frame's bands (measured: F1 0.985, RMS 0.400 px).
    let m = score(&GraphParams::default());
    assert!(m.node_f1.unwrap() >= 0.97, "estimated: F1 {:?}", m.node_f1);
    assert!(
        m.node_rms_px.unwrap() <= 0.45,
        "estimated: RMS {:?}",
        m.node_rms_px
    );
    // From the true camera, as a config with its [calibration] gives it (measured: F1
    // 0.993, RMS 0.404 px, radial -0.070 px).
    let toml = honeycombd::tools::synth::scene3d::truth_calibration_toml(&truth).unwrap();
    let config = honeycombd::daemon::config::Config::parse(&toml).unwrap();
    assert!(config.recipe.graph.vanishing_point.is_some());
    let m = score(&config.recipe.graph);
    assert!(m.node_f1.unwrap() >= 0.98, "calibrated: F1 {:?}", m.node_f1);
    assert!(
        m.node_rms_px.unwrap() <= 0.45,
        "calibrated: RMS {:?}",
        m.node_rms_px
    );
    assert!(
        m.node_radial_px.unwrap().abs() <= 0.1,
        "calibrated: radial {:?}",
        m.node_radial_px
    );
}

#[test]
fn a_deep_block_at_full_size_keeps_the_walls_beside_wide_bands() {
    // 3d_deep seed 12 at 1280x960: bands of inner face up to a cell wide in the corners,
    // whose mottled ridge scatters 1 px and more about walls whose top edges are straight,
    // and profiles that show the band's step but no ridge. Main before: node F1 0.950, edge
    // R 0.611, RMS 1.565 px; judged by the top edge's scatter: 0.964, 0.700, 1.281; with the
    // steps' top edges too (measured): F1 0.966, R 0.880, RMS 0.976 px.
    let (gray, truth) = render("3d_deep", 12, None).unwrap();
    let det = GraphDetector::new(&GraphParams::default()).detect(&gray, &mut Trace::default());
    let m = eval::score(&det, &truth).metrics();
    println!("3d_deep 12 (1280x960): {m:?}");
    assert!(m.node_f1.unwrap() >= 0.96, "node F1 {:?}", m.node_f1);
    assert!(m.edge_recall.unwrap() >= 0.86, "edge R {:?}", m.edge_recall);
    assert!(m.node_rms_px.unwrap() <= 1.05, "RMS {:?}", m.node_rms_px);
}

/// The map leaves out frames below this confidence (`[map] min_confidence`'s default).
const LOW: f64 = 0.5;

fn confidence_of(gray: &GrayImage) -> Confidence {
    let det = GraphDetector::new(&GraphParams::default()).detect(gray, &mut Trace::default());
    let c = Confidence::of(&det);
    println!("{} nodes, {c:?}", det.nodes.len());
    c
}

#[test]
fn a_light_table_frame_of_the_block_is_confident() {
    let (gray, _) = frame("3d_table", 11);
    assert!(confidence_of(&gray).value >= LOW);
}

#[test]
fn the_panel_alone_is_not_a_block() {
    // The light table's panel with nothing on it: grey ~238, uneven by a few levels, natural
    // vignetting toward the corners and sensor noise.
    let mut state = 7u32;
    let gray = GrayImage::from_fn(640, 480, |x, y| {
        state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
        let noise = ((state >> 16) % 7) as f64 - 3.0;
        let (dx, dy) = ((x as f64 - 319.5) / 900.0, (y as f64 - 239.5) / 900.0);
        let cos4 = (1.0 + dx * dx + dy * dy).powi(-2);
        let uneven = 3.0 * ((x as f64 / 97.0).sin() + (y as f64 / 71.0).cos());
        image::Luma([(238.0 * cos4 + uneven + noise).round().clamp(0.0, 255.0) as u8])
    });
    assert!(confidence_of(&gray).value < LOW);
}

#[test]
fn a_top_face_out_of_focus_is_not_trusted() {
    let (gray, _) = frame("3d_table", 11);
    let blurred = imageproc::filter::gaussian_blur_f32(&gray, 5.0);
    assert!(confidence_of(&blurred).value < LOW);
}

#[test]
fn foils_seen_from_the_side_are_not_a_block() {
    // A camera looking at the block from the side sees the foils as parallel dark bands on
    // the panel (the walls' faces), no cells: the graph has no three-wall nodes.
    let gray = GrayImage::from_fn(640, 480, |x, _| {
        let phase = (x as f64 / 14.0).fract();
        let v = if phase < 0.25 { 170.0 } else { 236.0 };
        image::Luma([v as u8])
    });
    assert!(confidence_of(&gray).value < LOW);
}
