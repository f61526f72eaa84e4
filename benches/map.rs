//! Block-map figures on synthetic sequences with exact truth, through the real detector
//! (issue 14's targets): the fused node RMS against the single-frame RMS after 30 frames of
//! sensor noise; the share of nodes that keep their id over 1000 noisy frames; nodes lost and
//! added while a gantry over 30 % of the view sweeps across; the confidence of honeycomb,
//! blurred-noise and mostly covered frames. `tests/block_map.rs` holds short versions.
//!
//! Run: `cargo bench --bench map` (`-- --frames 200` for a shorter id run; `--profile dev`
//! measures the same figures, only slower to run and quicker to build).

use honeycombd::calib::{CalibrationConfig, Mapping, SharedMapping};
use honeycombd::link::mapwire::{self, WireChange, WireMap};
use honeycombd::map::{BlockMap, Confidence, MapConfig, MapSnapshot};
use honeycombd::recipe::detection::Detection;
use honeycombd::recipe::{detector, Detect, RecipeConfig, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::synth::sequence::{noisy, occluder_sweep, Block, Scene};
use honeycombd::tools::truth::Truth;
use std::collections::HashMap;

fn new_map() -> BlockMap {
    map_with(&MapConfig::default())
}

fn map_with(config: &MapConfig) -> BlockMap {
    let mapping = Mapping::new(&CalibrationConfig::default()).expect("default calibration");
    BlockMap::new(config, SharedMapping::new(mapping))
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

/// Adds Gaussian noise of `sigma` grey levels to every pixel (frame `frame`'s own draw).
fn add_noise(img: &mut image::GrayImage, sigma: f64, frame: u64) {
    if sigma <= 0.0 {
        return;
    }
    let mut state = frame.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut unit = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for p in img.pixels_mut() {
        let (u, v) = (unit().max(1e-12), unit());
        let g = (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos();
        p[0] = (f64::from(p[0]) + sigma * g).round().clamp(0.0, 255.0) as u8;
    }
}

/// The map's accuracy on a still block after `frames` frames (see the table's header).
struct Accuracy {
    single: f64,
    fused: f64,
    fused_f1: f64,
    bias: f64,
    noise: f64,
    inner_single: f64,
    inner_fused: f64,
    nodes: Vec<NodeBias>,
}

/// One truth node's detections over the frames that found it.
struct NodeBias {
    /// Distance to the nearest frame border, in cells.
    border_cells: f64,
    /// The degree the detector gave it most often.
    degree: u8,
    /// Mean offset (detection - truth), pixels.
    bias: [f64; 2],
    /// Unit vector from the frame centre to the node.
    outward: [f64; 2],
    /// Unit vector along the node's wall nearest the lattice's commonest wall direction (the
    /// ribbon's bonded walls), pointing away from the node; zero without such a wall.
    stem: [f64; 2],
    /// The truth position's sub-pixel phase, x and y, in [0, 1) (0: on a pixel centre).
    phase: [f64; 2],
    /// Squared scatter about the mean, summed over the frames, and the frame count.
    scatter2: f64,
    frames: usize,
}

/// Prints the per-node bias of one sequence split by distance to the border, by degree
/// (inside a cell from the border) and with its signed radial part (+: away from the centre).
fn print_bias_split(label: &str, nodes: &[NodeBias]) {
    type Group = (&'static str, fn(&NodeBias) -> bool);
    let groups: [Group; 8] = [
        ("all", |_| true),
        ("border < 0.5 cell", |n| n.border_cells < 0.5),
        ("border 0.5-1 cell", |n| {
            (0.5..1.0).contains(&n.border_cells)
        }),
        ("border 1-2 cells", |n| (1.0..2.0).contains(&n.border_cells)),
        ("border > 2 cells", |n| n.border_cells >= 2.0),
        ("inner, degree 1", |n| {
            n.border_cells >= 1.0 && n.degree == 1
        }),
        ("inner, degree 2", |n| {
            n.border_cells >= 1.0 && n.degree == 2
        }),
        ("inner, degree 3", |n| {
            n.border_cells >= 1.0 && n.degree == 3
        }),
    ];
    for (name, pick) in groups {
        let picked: Vec<&NodeBias> = nodes.iter().filter(|n| pick(n)).collect();
        if picked.is_empty() {
            continue;
        }
        let k = picked.len() as f64;
        let bias2 = picked
            .iter()
            .map(|n| n.bias[0].powi(2) + n.bias[1].powi(2))
            .sum::<f64>();
        let (scatter2, frames) = picked
            .iter()
            .fold((0.0, 0usize), |(s, f), n| (s + n.scatter2, f + n.frames));
        let radial = picked
            .iter()
            .map(|n| n.bias[0] * n.outward[0] + n.bias[1] * n.outward[1])
            .collect::<Vec<_>>();
        let radial_mean = radial.iter().sum::<f64>() / k;
        let tangential2 = picked
            .iter()
            .zip(&radial)
            .map(|(n, r)| n.bias[0].powi(2) + n.bias[1].powi(2) - r * r)
            .sum::<f64>();
        let bias = (bias2 / k).sqrt();
        let noise = (scatter2 / frames.max(1) as f64).sqrt();
        println!(
            "| {label} | {name} | {} | {:.3} | {:.3} | {:.2} | {:+.3} | {:.3} | {:.1} |",
            picked.len(),
            bias,
            noise,
            bias / noise,
            radial_mean,
            (tangential2 / k).max(0.0).sqrt(),
            100.0 * bias2
                / nodes
                    .iter()
                    .map(|n| n.bias[0].powi(2) + n.bias[1].powi(2))
                    .sum::<f64>()
        );
    }
}

/// Each truth node's unit vector along its wall nearest the lattice's commonest wall direction
/// (10° bins over the truth walls, mod 180°): it tells the lattice's two kinds of junction
/// apart, whose Y shapes point opposite ways.
fn stem_directions(truth: &Truth) -> HashMap<u32, [f64; 2]> {
    let pos: HashMap<u32, [f64; 2]> = truth.nodes.iter().map(|n| (n.id, [n.x, n.y])).collect();
    let angle = |a: [f64; 2], b: [f64; 2]| {
        (b[1] - a[1])
            .atan2(b[0] - a[0])
            .rem_euclid(std::f64::consts::PI)
    };
    let mut bins = [0usize; 18];
    for e in &truth.edges {
        if let (Some(&a), Some(&b)) = (pos.get(&e.a), pos.get(&e.b)) {
            bins[((angle(a, b).to_degrees() / 10.0) as usize).min(17)] += 1;
        }
    }
    let mode = (0..18).max_by_key(|&i| bins[i]).unwrap_or(0);
    let common = (mode as f64 * 10.0 + 5.0).to_radians();
    let mut best: HashMap<u32, (f64, [f64; 2])> = HashMap::new();
    for e in &truth.edges {
        let (Some(&a), Some(&b)) = (pos.get(&e.a), pos.get(&e.b)) else {
            continue;
        };
        let d = (angle(a, b) - common).abs();
        let off = d.min(std::f64::consts::PI - d);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-9);
        let u = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        for (id, dir) in [(e.a, u), (e.b, [-u[0], -u[1]])] {
            let slot = best.entry(id).or_insert((f64::INFINITY, dir));
            if off < slot.0 {
                *slot = (off, dir);
            }
        }
    }
    best.into_iter().map(|(id, (_, dir))| (id, dir)).collect()
}

/// Prints the inner degree-3 nodes' mean bias along and across their stem (see
/// `stem_directions`): a junction estimator biased by the Y's shape shows as a mean along it.
fn print_stem_split(label: &str, nodes: &[NodeBias]) {
    let picked: Vec<&NodeBias> = nodes
        .iter()
        .filter(|n| n.border_cells >= 1.0 && n.degree == 3 && n.stem != [0.0, 0.0])
        .collect();
    let k = picked.len().max(1) as f64;
    let along = |n: &NodeBias| n.bias[0] * n.stem[0] + n.bias[1] * n.stem[1];
    let across = |n: &NodeBias| -n.bias[0] * n.stem[1] + n.bias[1] * n.stem[0];
    let mean_along = picked.iter().map(|n| along(n)).sum::<f64>() / k;
    let mean_across = picked.iter().map(|n| across(n)).sum::<f64>() / k;
    let bias2 = picked
        .iter()
        .map(|n| n.bias[0].powi(2) + n.bias[1].powi(2))
        .sum::<f64>()
        / k;
    let rest2 = picked
        .iter()
        .map(|n| (along(n) - mean_along).powi(2) + (across(n) - mean_across).powi(2))
        .sum::<f64>()
        / k;
    println!(
        "| {label} | {} | {:+.3} | {:+.3} | {:.3} | {:.3} |",
        picked.len(),
        mean_along,
        mean_across,
        bias2.sqrt(),
        rest2.sqrt()
    );
}

/// Prints the inner nodes' bias along each axis by the truth's sub-pixel phase on that axis:
/// an estimator that locks onto pixel centres gives a bias that follows the phase.
fn print_phase_split(label: &str, nodes: &[NodeBias]) {
    let inner: Vec<&NodeBias> = nodes.iter().filter(|n| n.border_cells >= 1.0).collect();
    let mut total2 = 0.0;
    let mut explained2 = 0.0;
    let mut cells = Vec::new();
    for axis in 0..2 {
        let mut sum = [0.0; 4];
        let mut count = [0usize; 4];
        for n in &inner {
            let q = ((n.phase[axis] * 4.0) as usize).min(3);
            sum[q] += n.bias[axis];
            count[q] += 1;
        }
        let mean: Vec<f64> = (0..4).map(|q| sum[q] / count[q].max(1) as f64).collect();
        for q in 0..4 {
            explained2 += count[q] as f64 * mean[q].powi(2);
        }
        total2 += inner.iter().map(|n| n.bias[axis].powi(2)).sum::<f64>();
        cells.push(mean);
    }
    for (axis, mean) in cells.iter().enumerate() {
        println!(
            "| {label} | {} | {:+.3} | {:+.3} | {:+.3} | {:+.3} | {:.0} |",
            ["x", "y"][axis],
            mean[0],
            mean[1],
            mean[2],
            mean[3],
            100.0 * explained2 / total2.max(1e-12)
        );
    }
}

fn accuracy(det: &mut dyn Detect, preset: &str, seed: u64, sigma: f64, frames: u64) -> Accuracy {
    let mut block = Block::new(preset, seed).expect("preset");
    let mut map = new_map();
    let mut single = eval::ImageScore::default();
    // Each truth node's offsets in the frames that found it within eval's radius.
    let mut offsets: HashMap<u32, Vec<[f64; 2]>> = HashMap::new();
    let mut degrees: HashMap<u32, [usize; 8]> = HashMap::new();
    let mut truth = None;
    for i in 0..frames {
        let (mut img, t) = block.render(&noisy(i)).expect("render");
        add_noise(&mut img, sigma, i + 1);
        let d = det.detect(&img, &mut Trace::timings_only());
        single.add(&eval::score(&d, &t));
        let r = eval::node_radius(&t);
        for tn in &t.nodes {
            let nearest = d
                .nodes
                .iter()
                .map(|n| {
                    let off = [n.x - tn.x, n.y - tn.y];
                    (off[0].hypot(off[1]), off, n.degree)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            if let Some((_, off, degree)) = nearest.filter(|(dist, _, _)| *dist <= r) {
                offsets.entry(tn.id).or_default().push(off);
                degrees.entry(tn.id).or_default()[usize::from(degree).min(7)] += 1;
            }
        }
        map.observe(&d);
        truth = Some(t);
    }
    let truth = truth.expect("frames");
    let (w, h) = (f64::from(truth.width), f64::from(truth.height));
    let margin = truth.cell_size_px;
    let inner =
        |x: f64, y: f64| x > margin && y > margin && x < w - 1.0 - margin && y < h - 1.0 - margin;
    let fused = eval::score(
        &map.snapshot().as_detection(truth.width, truth.height),
        &truth,
    );
    let (mut bias2, mut noise2, mut nodes, mut samples) = (0.0, 0.0, 0.0, 0.0);
    let (mut inner_single2, mut inner_samples) = (0.0, 0.0);
    let mut per_node = Vec::new();
    let centre = [0.5 * (w - 1.0), 0.5 * (h - 1.0)];
    let stems = stem_directions(&truth);
    for tn in &truth.nodes {
        let Some(v) = offsets.get(&tn.id) else {
            continue;
        };
        let k = v.len() as f64;
        let mean = [
            v.iter().map(|p| p[0]).sum::<f64>() / k,
            v.iter().map(|p| p[1]).sum::<f64>() / k,
        ];
        bias2 += mean[0].powi(2) + mean[1].powi(2);
        nodes += 1.0;
        let mut scatter2 = 0.0;
        for p in v {
            scatter2 += (p[0] - mean[0]).powi(2) + (p[1] - mean[1]).powi(2);
            samples += 1.0;
        }
        noise2 += scatter2;
        let (ox, oy) = (tn.x - centre[0], tn.y - centre[1]);
        let len = ox.hypot(oy).max(1e-9);
        let counts = degrees[&tn.id];
        let degree = (0..8).max_by_key(|&d| counts[d]).unwrap_or(0) as u8;
        per_node.push(NodeBias {
            border_cells: tn.x.min(tn.y).min(w - 1.0 - tn.x).min(h - 1.0 - tn.y) / margin,
            degree,
            bias: mean,
            outward: [ox / len, oy / len],
            stem: stems.get(&tn.id).copied().unwrap_or([0.0, 0.0]),
            phase: [tn.x - tn.x.floor(), tn.y - tn.y.floor()],
            scatter2,
            frames: v.len(),
        });
    }
    let r = eval::node_radius(&truth);
    for tn in truth.nodes.iter().filter(|n| inner(n.x, n.y)) {
        for p in offsets.get(&tn.id).into_iter().flatten() {
            inner_single2 += p[0].powi(2) + p[1].powi(2);
            inner_samples += 1.0;
        }
    }
    let (mut inner_fused2, mut inner_fused_n) = (0.0, 0.0);
    for tn in truth.nodes.iter().filter(|n| inner(n.x, n.y)) {
        let nearest = map
            .snapshot()
            .nodes
            .iter()
            .map(|n| (n.x_px - tn.x).hypot(n.y_px - tn.y))
            .fold(f64::INFINITY, f64::min);
        if nearest <= r {
            inner_fused2 += nearest.powi(2);
            inner_fused_n += 1.0;
        }
    }
    Accuracy {
        single: single.node_rms_px().unwrap_or(f64::NAN),
        fused: fused.node_rms_px().unwrap_or(f64::NAN),
        fused_f1: fused.node_f1().unwrap_or(f64::NAN),
        bias: (bias2 / nodes).sqrt(),
        noise: (noise2 / samples).sqrt(),
        inner_single: (inner_single2 / inner_samples).sqrt(),
        inner_fused: (inner_fused2 / inner_fused_n).sqrt(),
        nodes: per_node,
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let id_frames: u64 = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .map_or(1000, |v| v.parse().expect("--frames N"));
    // `--accuracy`: the fused-RMS tables only; `--only preset:seed,...` and
    // `--sigma a,b,...` narrow them (for quick runs while working on the detector).
    let accuracy_only = args.iter().any(|a| a == "--accuracy");
    let value_of = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
    };
    let sequences: Vec<(String, u64)> = value_of("--only").map_or_else(
        || {
            [("clean", 1), ("paper", 1), ("paper", 2), ("hd", 1)]
                .map(|(p, s)| (p.to_string(), s))
                .to_vec()
        },
        |v| {
            v.split(',')
                .map(|ps| {
                    let (p, s) = ps.split_once(':').expect("--only preset:seed");
                    (p.to_string(), s.parse().expect("--only preset:seed"))
                })
                .collect()
        },
    );
    let sigmas: Vec<f64> = value_of("--sigma").map_or(vec![0.0, 4.0, 8.0], |v| {
        v.split(',')
            .map(|x| x.parse().expect("--sigma a,b"))
            .collect()
    });
    let mut det = detector(&RecipeConfig::default(), None).expect("graph recipe");

    println!("fused node RMS after 30 frames of sensor noise (eval's matching), with extra");
    println!("Gaussian sensor noise sigma (grey levels) on top of the preset's own; bias: RMS of");
    println!("each truth node's mean offset over the frames, noise: RMS scatter about it; floor:");
    println!(
        "the ratio a perfect mean of 30 frames would reach, sqrt(bias^2 + noise^2/30) / single;"
    );
    println!("inner: nodes farther than a cell from the frame border");
    println!("| preset | seed | sigma | single RMS px | fused RMS px | ratio | fused F1 | bias px | noise px | floor | inner single | inner fused | inner ratio |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut splits = Vec::new();
    for (preset, seed) in &sequences {
        for &sigma in &sigmas {
            let a = accuracy(&mut *det, preset, *seed, sigma, 30);
            println!(
                "| {preset} | {seed} | {sigma} | {:.3} | {:.3} | {:.3} | {:.4} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |",
                a.single,
                a.fused,
                a.fused / a.single,
                a.fused_f1,
                a.bias,
                a.noise,
                (a.bias.powi(2) + a.noise.powi(2) / 30.0).sqrt() / a.single,
                a.inner_single,
                a.inner_fused,
                a.inner_fused / a.inner_single
            );
            splits.push((format!("{preset} {seed} σ{sigma}"), a.nodes));
        }
    }

    println!("\nper-node detector bias over the 30 frames: bias = RMS of the nodes' mean offsets,");
    println!("noise = RMS scatter about them, radial = mean signed radial part of the offset (+:");
    println!(
        "away from the frame centre), tangential = RMS of the rest, share = of the sequence's"
    );
    println!(
        "summed squared bias; degree = the one the detector gives most often; inner: > 1 cell"
    );
    println!("| sequence | nodes | count | bias px | noise px | bias/noise | radial px | tangential px | share % |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for (label, nodes) in &splits {
        print_bias_split(label, nodes);
    }
    println!("\ninner nodes' (> 1 cell from the border) bias along x by the truth's sub-pixel phase in x,");
    println!(
        "and along y by its phase in y (pixel locking shows as a sine over the phase); explained ="
    );
    println!("share of their summed squared bias that the per-quarter means account for");
    println!("| sequence | axis | phase 0-.25 | .25-.5 | .5-.75 | .75-1 | explained % |");
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for (label, nodes) in &splits {
        print_phase_split(label, nodes);
    }
    println!("\ninner degree-3 nodes' mean bias along their stem (the wall nearest the lattice's");
    println!(
        "commonest direction, + away from the node) and across it; bias: their RMS bias, rest:"
    );
    println!("its RMS once the two means are taken off");
    println!("| sequence | nodes | along px | across px | bias px | rest px |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (label, nodes) in &splits {
        print_stem_split(label, nodes);
    }
    if accuracy_only {
        return;
    }

    println!("\nids over {id_frames} noisy frames (paper 1):");
    let mut block = Block::new("paper", 1).expect("preset");
    let mut map = new_map();
    let mut first: HashMap<u32, u32> = HashMap::new();
    let mut changed = std::collections::HashSet::new();
    let mut truth = None;
    // Versions, moved, added and removed nodes, and change body bytes after frame 100.
    let mut settled = (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut published = WireMap::default();
    let mut moves_by_node: HashMap<u32, (u32, honeycombd::map::MapNode)> = HashMap::new();
    // The same frames through maps with other move tests, and the defaults: versions and
    // change bytes before frame 100 (settling) and after it (0 standard errors: the fixed
    // tolerance alone).
    let defaults = MapConfig::default();
    let variants = [
        ("defaults".to_string(), defaults.clone()),
        (
            "move_tolerance_mm 0.01 (the wire's unit)".to_string(),
            MapConfig {
                move_tolerance_mm: 0.01,
                ..defaults.clone()
            },
        ),
    ]
    .into_iter()
    .chain([0.0, 3.0, 4.0, 5.0].into_iter().map(|k| {
        (
            format!("move_standard_errors {k}"),
            MapConfig {
                move_standard_errors: k,
                ..defaults.clone()
            },
        )
    }));
    // Label, map, its last wire map, then versions and bytes before and after frame 100.
    type Variant = (String, BlockMap, WireMap, [usize; 4]);
    let mut by_config: Vec<Variant> = variants
        .map(|(label, config)| (label, map_with(&config), WireMap::default(), [0; 4]))
        .collect();
    for i in 0..id_frames {
        let (d, t) = detect(&mut *det, &mut block, &noisy(1000 + i));
        for (_, other, wire, counts) in &mut by_config {
            if let Some(update) = other.observe(&d).update {
                let next = WireMap::from_snapshot(&update.snapshot);
                if update.delta.is_some() {
                    let late = 2 * usize::from(i >= 100);
                    counts[late] += 1;
                    counts[late + 1] += mapwire::encode_change(&WireChange::between(wire, &next))
                        .expect("sorted")
                        .len();
                }
                *wire = next;
            }
        }
        if let Some(update) = map.observe(&d).update {
            let wire = WireMap::from_snapshot(&update.snapshot);
            // Past the first 100 frames the map has settled: what a still block costs.
            if let (true, Some(delta)) = (i >= 100, &update.delta) {
                for n in &delta.moved_nodes {
                    moves_by_node.entry(n.id).or_insert((0, *n)).0 += 1;
                }
                settled.0 += 1;
                settled.1 += delta.moved_nodes.len();
                settled.2 += delta.added_nodes.len();
                settled.3 += delta.removed_nodes.len();
                let change = WireChange::between(&published, &wire);
                settled.4 += mapwire::encode_change(&change).expect("sorted").len();
            }
            published = wire;
        }
        for (tn, id) in ids_by_truth(map.snapshot(), &t) {
            if *first.entry(tn).or_insert(id) != id {
                changed.insert(tn);
            }
        }
        truth = Some(t);
    }
    let truth = truth.expect("frames");
    // A node that left the map and never came back keeps no id either.
    let at_end = ids_by_truth(map.snapshot(), &truth);
    let kept = first
        .iter()
        .filter(|(t, id)| !changed.contains(*t) && at_end.get(*t) == Some(*id))
        .count();
    println!(
        "truth nodes {}, with an id {}, with the same id at the end {} ({:.3} %), map id {} version {}",
        truth.nodes.len(),
        first.len(),
        kept,
        100.0 * kept as f64 / first.len().max(1) as f64,
        map.snapshot().map_id,
        map.snapshot().version
    );
    println!(
        "frames 100..{id_frames}: {} versions, nodes moved {}, added {}, removed {}, change bodies {} bytes ({:.1} a frame)",
        settled.0,
        settled.1,
        settled.2,
        settled.3,
        settled.4,
        settled.4 as f64 / id_frames.saturating_sub(100).max(1) as f64
    );
    let mut most: Vec<_> = moves_by_node.values().collect();
    most.sort_by_key(|m| std::cmp::Reverse(m.0));
    println!("  nodes moved: {}; most often:", most.len());
    for (count, n) in most.iter().take(12) {
        let now = map.snapshot().nodes.iter().find(|m| m.id == n.id);
        println!("    {count} times: {n:?} now {now:?}");
    }
    for (label, _, _, [early, early_bytes, late, late_bytes]) in &by_config {
        println!(
            "  {label}: frames 0..100 {early} versions, change bodies {early_bytes} bytes; after: {late} versions, {late_bytes} bytes ({:.1} a frame)",
            *late_bytes as f64 / id_frames.saturating_sub(100).max(1) as f64
        );
    }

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
            &Scene {
                frame: 3000 + i,
                ..occluder_sweep(i, 60, w, h, 0.3)
            },
        );
        let seen = map.observe(&d);
        *statuses.entry(format!("{:?}", seen.status)).or_default() += 1;
        let occluder = occluder_sweep(i, 60, w, h, 0.3).occluder;
        for n in seen
            .update
            .iter()
            .flat_map(|u| u.delta.iter())
            .flat_map(|d| &d.added_nodes)
        {
            let near = truth
                .nodes
                .iter()
                .map(|t| (t.x - n.x_px).hypot(t.y - n.y_px))
                .fold(f64::INFINITY, f64::min);
            println!("  sweep frame {i}: added {n:?}, nearest truth node {near:.2} px, occluder {occluder:?}");
        }
        for id in seen
            .update
            .iter()
            .flat_map(|u| u.delta.iter())
            .flat_map(|d| &d.removed_nodes)
        {
            println!("  sweep frame {i}: removed {id}");
        }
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

    println!("\nthe block nudged by (3, 2) px (0.36 mm) after the sweep (paper 1):");
    let settled_map = map.snapshot().clone();
    for i in 0..6 {
        let scene = Scene {
            frame: 4000 + i,
            shift_px: [3.0, 2.0],
            ..Scene::default()
        };
        let (d, _) = detect(&mut *det, &mut block, &scene);
        let seen = map.observe(&d);
        let moved = seen
            .update
            .as_ref()
            .and_then(|u| u.delta.as_ref())
            .map_or(0, |d| d.moved_nodes.len());
        let mut shifts: Vec<f64> = map
            .snapshot()
            .nodes
            .iter()
            .filter_map(|n| {
                let b = settled_map.nodes.iter().find(|m| m.id == n.id)?;
                Some((n.x_px - b.x_px - 3.0).hypot(n.y_px - b.y_px - 2.0))
            })
            .collect();
        shifts.sort_by(f64::total_cmp);
        let within = shifts.iter().filter(|&&s| s < 0.5).count();
        println!(
            "frame {i}: {:?}, version {}, nodes moved {moved}, published nodes within 0.5 px of the nudge {within} of {}",
            seen.status,
            map.snapshot().version,
            shifts.len()
        );
    }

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
