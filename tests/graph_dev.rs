//! The `graph` recipe against the ground truth of the shared development set: node F1, node
//! RMS error and edge precision/recall per image, scored here with the matching rule of
//! `honeycombd eval` (one-to-one, greedy by distance, within max(2, 0.15·cell size); unmatched
//! detections near the border count neither way).

use honeycombd::recipe::detection::Detection;
use honeycombd::recipe::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use honeycombd::tools::truth::Truth;
use std::path::{Path, PathBuf};

mod common;
use common::dev_dir;

#[derive(Debug, Default, Clone, Copy)]
struct Score {
    tp: usize,
    fp: usize,
    fn_: usize,
    sq: f64,
    edge_tp: usize,
    edge_det: usize,
    edge_truth: usize,
}

impl Score {
    fn f1(&self) -> f64 {
        2.0 * self.tp as f64 / (2 * self.tp + self.fp + self.fn_).max(1) as f64
    }
    fn rms(&self) -> f64 {
        (self.sq / self.tp.max(1) as f64).sqrt()
    }
    fn edge_p(&self) -> f64 {
        self.edge_tp as f64 / self.edge_det.max(1) as f64
    }
    fn edge_r(&self) -> f64 {
        self.edge_tp as f64 / self.edge_truth.max(1) as f64
    }
}

fn score(det: &Detection, truth: &Truth) -> Score {
    let r = (0.15 * truth.cell_size_px).max(2.0);
    let mut pairs = Vec::new();
    for (i, d) in det.nodes.iter().enumerate() {
        for (j, t) in truth.nodes.iter().enumerate() {
            let dd = (d.x - t.x).powi(2) + (d.y - t.y).powi(2);
            if dd <= r * r {
                pairs.push((dd, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
    let mut det_match = vec![usize::MAX; det.nodes.len()];
    let mut truth_match = vec![usize::MAX; truth.nodes.len()];
    let mut s = Score::default();
    for (dd, i, j) in pairs {
        if det_match[i] == usize::MAX && truth_match[j] == usize::MAX {
            det_match[i] = j;
            truth_match[j] = i;
            s.tp += 1;
            s.sq += dd;
        }
    }
    let (w, h) = (truth.width as f64, truth.height as f64);
    for (i, d) in det.nodes.iter().enumerate() {
        if det_match[i] != usize::MAX {
            continue;
        }
        let near_border = d.x < 2.0 + r || d.y < 2.0 + r || d.x > w - 3.0 - r || d.y > h - 3.0 - r;
        if !near_border {
            s.fp += 1;
        }
    }
    s.fn_ = truth.nodes.len() - s.tp;
    let id_index: std::collections::HashMap<u32, usize> = truth
        .nodes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.id, i))
        .collect();
    let truth_edges: std::collections::HashSet<(usize, usize)> = truth
        .edges
        .iter()
        .map(|e| {
            let (a, b) = (id_index[&e.a], id_index[&e.b]);
            (a.min(b), a.max(b))
        })
        .collect();
    s.edge_truth = truth_edges.len();
    for e in &det.edges {
        let (a, b) = (det_match[e.a as usize], det_match[e.b as usize]);
        if a != usize::MAX && b != usize::MAX {
            s.edge_det += 1;
            if truth_edges.contains(&(a.min(b), a.max(b))) {
                s.edge_tp += 1;
            }
        } else {
            // Edges to a node that is not in the truth only count when away from the border.
            let touches_border = [e.a, e.b].iter().any(|&n| {
                let d = det.nodes[n as usize];
                let m = 2.0 + r;
                d.x < m || d.y < m || d.x > w - 1.0 - m || d.y > h - 1.0 - m
            });
            if !touches_border {
                s.edge_det += 1;
            }
        }
    }
    s
}

fn run(stem: &str, dir: &Path, params: &GraphParams) -> (Score, Detection) {
    let img = image::open(dir.join(format!("{stem}.png")))
        .unwrap()
        .into_luma8();
    let truth = Truth::load(&dir.join(format!("{stem}.truth.json"))).unwrap();
    let mut det = GraphDetector::new(params);
    let mut trace = Trace {
        collect_images: std::env::var_os("GRAPH_DUMP").is_some(),
        ..Trace::default()
    };
    let d = det.detect(&img, &mut trace);
    if let Some(dump) = std::env::var_os("GRAPH_DUMP") {
        let dump = PathBuf::from(dump);
        std::fs::create_dir_all(&dump).unwrap();
        for (name, im) in &trace.images {
            im.save(dump.join(format!("{stem}_{name}.png"))).unwrap();
        }
        std::fs::write(
            dump.join(format!("{stem}.json")),
            serde_json::to_string(&d).unwrap(),
        )
        .unwrap();
    }
    (score(&d, &truth), d)
}

#[test]
fn dev_set_meets_the_targets() {
    let Some(dir) = dev_dir() else {
        eprintln!("shared dev set not found; skipped");
        return;
    };
    let mut stems: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| {
            let name = e.unwrap().file_name().into_string().unwrap();
            name.strip_suffix(".truth.json").map(str::to_string)
        })
        .collect();
    stems.sort();
    if let Ok(only) = std::env::var("GRAPH_ONLY") {
        stems.retain(|s| s.contains(&only));
    }
    let params = GraphParams::default();
    let mut worst = Vec::new();
    for stem in &stems {
        let (s, _) = run(stem, &dir, &params);
        println!(
            "{stem:16} F1 {:.4} (tp {} fp {} fn {}) rms {:.3} edge P {:.4} R {:.4}",
            s.f1(),
            s.tp,
            s.fp,
            s.fn_,
            s.rms(),
            s.edge_p(),
            s.edge_r()
        );
        worst.push((stem.clone(), s));
    }
    // The targets (node F1 0.995, RMS 0.5 px, edge precision and recall 0.99) on
    // every frame, with the RMS floor a little inside the target.
    for (stem, s) in &worst {
        let (f1, edges) = (0.995, 0.99);
        assert!(s.f1() >= f1, "{stem}: node F1 {:.4}", s.f1());
        assert!(s.rms() <= 0.48, "{stem}: node RMS {:.3}", s.rms());
        assert!(s.edge_p() >= edges, "{stem}: edge P {:.4}", s.edge_p());
        assert!(s.edge_r() >= edges, "{stem}: edge R {:.4}", s.edge_r());
    }
}

#[test]
fn a_reused_detector_learns_the_ridge_distance_and_detects_as_a_fresh_one() {
    let Some(dir) = dev_dir() else {
        eprintln!("shared dev set not found; skipped");
        return;
    };
    let params = GraphParams::default();
    let mut reused = GraphDetector::new(&params);
    // Small cells want another ridge distance than the configured one, and large cells a
    // third: the detector must follow the block it sees, frame by frame.
    let order = [
        "small_cells_1",
        "small_cells_2",
        "large_cells_1",
        "small_cells_1",
    ];
    let mut passes = Vec::new();
    for stem in order {
        let img = image::open(dir.join(format!("{stem}.png")))
            .unwrap()
            .into_luma8();
        let mut trace = Trace::timings_only();
        let got = reused.detect(&img, &mut trace);
        let fresh = GraphDetector::new(&params).detect(&img, &mut Trace::default());
        assert_eq!(
            serde_json::to_string(&got).unwrap(),
            serde_json::to_string(&fresh).unwrap(),
            "{stem}: the reused detector's result differs from a fresh one's"
        );
        passes.push(
            trace
                .timings_ms
                .iter()
                .any(|(name, _)| name == "first_pass"),
        );
    }
    // Two passes on the first frame and on each change of cell size; one on a frame whose
    // cells are those of the frame before.
    assert_eq!(passes, [true, false, true, true], "{order:?}");
}
