//! Block-map figures on synthetic sequences with exact truth, through the real detector
//! (issue 14's targets): the fused node RMS against the single-frame RMS after 30 frames of
//! sensor noise; the share of nodes that keep their id over 1000 noisy frames; nodes lost and
//! added while a gantry over 30 % of the view sweeps across; the confidence of honeycomb,
//! blurred-noise and mostly covered frames. `tests/block_map.rs` holds short versions.
//!
//! Run: `cargo bench --bench map` (`-- --frames 200` for a shorter id run).

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::map::{BlockMap, Confidence, MapConfig, MapSnapshot};
use honeycombd::recipe::detection::Detection;
use honeycombd::recipe::{detector, Detect, RecipeConfig, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::synth::sequence::{noisy, occluder_sweep, Block, Scene};
use honeycombd::tools::truth::Truth;
use std::collections::HashMap;

fn new_map() -> BlockMap {
    let mapping = Mapping::new(&CalibrationConfig::default()).expect("default calibration");
    BlockMap::new(&MapConfig::default(), SharedMapping::new(mapping))
}

fn detect(det: &mut dyn Detect, block: &mut Block, scene: &Scene) -> (Detection, Truth) {
    let (img, truth) = block.render(scene).expect("render");
    (det.detect(&img, &mut Trace::timings_only()), truth)
}

/// The map id of each truth node within eval's radius.
fn ids_by_truth(map: &MapSnapshot, truth: &Truth) -> HashMap<u32, u32> {
    let r = eval::node_radius(truth);
    truth
        .nodes
        .iter()
        .filter_map(|t| {
            map.nodes
                .iter()
                .map(|n| ((n.x_px - t.x).hypot(n.y_px - t.y), n.id))
                .filter(|(d, _)| *d <= r)
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(_, id)| (t.id, id))
        })
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let id_frames: u64 = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .map_or(1000, |v| v.parse().expect("--frames N"));
    let mut det = detector(&RecipeConfig::default(), None).expect("graph recipe");

    println!("fused node RMS after 30 frames of sensor noise (eval's matching):");
    println!("| preset | seed | single-frame RMS px | fused RMS px | ratio | fused F1 |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (preset, seed) in [("clean", 1), ("paper", 1), ("paper", 2), ("hd", 1)] {
        let mut block = Block::new(preset, seed).expect("preset");
        let mut map = new_map();
        let mut single = eval::ImageScore::default();
        let mut truth = None;
        for i in 0..30 {
            let (d, t) = detect(&mut *det, &mut block, &noisy(i));
            single.add(&eval::score(&d, &t));
            map.observe(&d);
            truth = Some(t);
        }
        let truth = truth.expect("30 frames");
        let fused = eval::score(
            &map.snapshot().as_detection(truth.width, truth.height),
            &truth,
        );
        let (s, f) = (
            single.node_rms_px().unwrap_or(f64::NAN),
            fused.node_rms_px().unwrap_or(f64::NAN),
        );
        println!(
            "| {preset} | {seed} | {s:.4} | {f:.4} | {:.3} | {:.4} |",
            f / s,
            fused.node_f1().unwrap_or(f64::NAN)
        );
    }

    println!("\nids over {id_frames} noisy frames (paper 1):");
    let mut block = Block::new("paper", 1).expect("preset");
    let mut map = new_map();
    let mut first: HashMap<u32, u32> = HashMap::new();
    let mut changed = std::collections::HashSet::new();
    let mut truth = None;
    for i in 0..id_frames {
        let (d, t) = detect(&mut *det, &mut block, &noisy(1000 + i));
        map.observe(&d);
        for (tn, id) in ids_by_truth(map.snapshot(), &t) {
            if *first.entry(tn).or_insert(id) != id {
                changed.insert(tn);
            }
        }
        truth = Some(t);
    }
    let truth = truth.expect("frames");
    let kept = first.len() - changed.len();
    println!(
        "truth nodes {}, with an id {}, kept their id {} ({:.3} %), map id {} version {}",
        truth.nodes.len(),
        first.len(),
        kept,
        100.0 * kept as f64 / first.len().max(1) as f64,
        map.snapshot().map_id,
        map.snapshot().version
    );

    println!("\na gantry over 30 % of the view sweeping across (paper 1, 60 frames):");
    let mut map = new_map();
    for i in 0..30 {
        let (d, _) = detect(&mut *det, &mut block, &noisy(2000 + i));
        map.observe(&d);
    }
    let before = map.snapshot().clone();
    let ids_before = ids_by_truth(&before, &truth);
    let mut statuses: HashMap<String, u32> = HashMap::new();
    let (w, h) = (truth.width, truth.height);
    for i in 0..60 {
        let (d, _) = detect(
            &mut *det,
            &mut block,
            &occluder_sweep(3000 + i, 60, w, h, 0.3),
        );
        let seen = map.observe(&d);
        *statuses.entry(format!("{:?}", seen.status)).or_default() += 1;
    }
    let after = map.snapshot().clone();
    let ids_after = ids_by_truth(&after, &truth);
    let lost = ids_before
        .iter()
        .filter(|(t, id)| ids_after.get(t) != Some(id))
        .count();
    let false_before = eval::score(&before.as_detection(w, h), &truth).nodes_false;
    let false_after = eval::score(&after.as_detection(w, h), &truth).nodes_false;
    println!(
        "map nodes {} -> {} (map {} -> {}), truth nodes lost or renamed {lost}, false nodes {false_before} -> {false_after}, frames {statuses:?}",
        before.nodes.len(),
        after.nodes.len(),
        before.map_id,
        after.map_id
    );

    println!(
        "\nconfidence (min_confidence {}):",
        MapConfig::default().min_confidence
    );
    let report = |name: &str, d: &Detection| {
        let c = Confidence::of(d);
        println!(
            "{name}: {:.3} (degree-3 {:.3}, lengths {:.3}, angles {:.3}, coverage {:.3}), {} nodes",
            c.value,
            c.degree3,
            c.lengths,
            c.angles,
            c.coverage,
            d.nodes.len()
        );
    };
    for preset in honeycombd::tools::synth::PRESETS {
        for seed in [500, 501] {
            let mut block = Block::new(preset, seed).expect("preset");
            let (d, _) = detect(&mut *det, &mut block, &Scene::default());
            report(&format!("{preset} {seed}"), &d);
        }
    }
    for fraction in [0.3, 0.5, 0.7, 0.9] {
        let mut block = Block::new("paper", 1).expect("preset");
        let scene = occluder_sweep(1, 3, w, h, fraction);
        let (d, _) = detect(&mut *det, &mut block, &scene);
        report(&format!("paper 1, {:.0} % covered", fraction * 100.0), &d);
    }
    let mut noise = image::GrayImage::new(1280, 960);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    for p in noise.pixels_mut() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        p[0] = (state >> 56) as u8;
    }
    for sigma in [1.0, 2.0, 3.0] {
        let blurred = imageproc::filter::gaussian_blur_f32(&noise, sigma);
        let d = det.detect(&blurred, &mut Trace::timings_only());
        report(&format!("noise blurred sigma {sigma}"), &d);
    }
}
