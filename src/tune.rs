//! `honeycombd tune`: picks the `graph` recipe's parameters for a new camera from a few
//! *unlabelled* frames. Each candidate parameter set is run on the frames and judged by an
//! internal quality score of the graph it finds; the search is a coordinate descent over the
//! parameters that depend on the camera (ridge distance, threshold, spur and gap lengths).

use crate::detection::Detection;
use crate::graph::{GraphDetector, GraphParams};
use crate::recipe::{Detect, Trace};
use image::GrayImage;

/// How plausible a detected graph is as a honeycomb, without ground truth.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Quality {
    /// Interior nodes that look like honeycomb nodes: three walls of typical length meeting
    /// at wide angles.
    pub good_nodes: usize,
    /// Other interior nodes (ends, corners, clutter, crowded junctions).
    pub bad_nodes: usize,
    /// `good_nodes - 2·bad_nodes`: more real nodes is better, each doubtful one costs more
    /// than a real one gains, so clutter never pays.
    pub score: f64,
}

/// Scores one detection. Nodes within 1.2 median wall lengths of the frame border are left
/// out: walls leaving the frame end there legitimately.
pub fn quality(det: &Detection) -> Quality {
    let n = det.nodes.len();
    let length = |a: u32, b: u32| {
        let (p, q) = (det.nodes[a as usize], det.nodes[b as usize]);
        ((p.x - q.x).powi(2) + (p.y - q.y).powi(2)).sqrt()
    };
    let mut lengths: Vec<f64> = det.edges.iter().map(|e| length(e.a, e.b)).collect();
    if lengths.is_empty() {
        return Quality::default();
    }
    lengths.sort_by(|a, b| a.total_cmp(b));
    let typical = lengths[lengths.len() / 2];
    let margin = 1.2 * typical + 2.0;
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    for e in &det.edges {
        adj[e.a as usize].push(e.b);
        adj[e.b as usize].push(e.a);
    }
    let (w, h) = (det.width as f64, det.height as f64);
    let mut q = Quality::default();
    for (i, node) in det.nodes.iter().enumerate() {
        if node.x < margin || node.y < margin || node.x > w - margin || node.y > h - margin {
            continue;
        }
        let walls = &adj[i];
        let good = walls.len() == 3 && {
            let typical_lengths = walls.iter().all(|&m| {
                let l = length(i as u32, m);
                l >= 0.35 * typical && l <= 2.5 * typical
            });
            let mut angles: Vec<f64> = walls
                .iter()
                .map(|&m| {
                    let o = det.nodes[m as usize];
                    (o.y - node.y).atan2(o.x - node.x)
                })
                .collect();
            angles.sort_by(|a, b| a.total_cmp(b));
            let gaps = [
                angles[1] - angles[0],
                angles[2] - angles[1],
                angles[0] + std::f64::consts::TAU - angles[2],
            ];
            typical_lengths && gaps.iter().all(|&g| g >= 70f64.to_radians())
        };
        if good {
            q.good_nodes += 1;
        } else {
            q.bad_nodes += 1;
        }
    }
    q.score = q.good_nodes as f64 - 2.0 * q.bad_nodes as f64;
    q
}

/// The total quality of `params` on `frames`.
pub fn evaluate(frames: &[GrayImage], params: &GraphParams) -> Quality {
    let mut detector = GraphDetector::new(params);
    let mut total = Quality::default();
    for frame in frames {
        let q = quality(&detector.detect(frame, &mut Trace::default()));
        total.good_nodes += q.good_nodes;
        total.bad_nodes += q.bad_nodes;
        total.score += q.score;
    }
    total
}

/// One step of the search: a parameter name, its value and the quality it gave.
#[derive(Debug, Clone)]
pub struct Step {
    pub key: &'static str,
    pub value: f64,
    pub quality: Quality,
}

type Setter = fn(&mut GraphParams, f64);

/// The parameters that depend on the camera and the values tried for each.
fn axes() -> Vec<(&'static str, Vec<f64>, Setter)> {
    vec![
        (
            "ridge_radius_px",
            vec![2.0, 3.0, 4.0, 5.0, 6.0, 8.0],
            |p, v| p.ridge_radius_px = v as u32,
        ),
        ("threshold_scale", vec![0.6, 0.8, 1.0, 1.25, 1.6], |p, v| {
            p.threshold_scale = v
        }),
        ("spur_len", vec![1.5, 2.5, 4.0], |p, v| p.spur_len = v),
        ("gap_len", vec![2.0, 3.0, 5.0], |p, v| p.gap_len = v),
    ]
}

/// The least gain in score that counts as better. Near the optimum many settings find the
/// same walls and their scores differ by a node or two that come and go with pixel noise;
/// following such differences would move parameters for nothing (and on held-out frames it
/// made nodes less precise, which the score does not see).
fn significant_gain(q: &Quality) -> f64 {
    (0.002 * q.good_nodes as f64).max(3.0)
}

/// Picks parameters for `frames`, starting from `base`: two rounds of coordinate descent, each
/// parameter set to the value with the best total [`Quality`] while the others stay fixed.
/// A change is kept only when it improves the score by a [`significant_gain`], so `base`
/// wins ties and near-ties. Returns the chosen parameters and the steps tried.
pub fn tune(frames: &[GrayImage], base: &GraphParams) -> (GraphParams, Vec<Step>) {
    let mut best = base.clone();
    let mut best_q = evaluate(frames, &best);
    let mut steps = Vec::new();
    for _round in 0..2 {
        let mut changed = false;
        for (key, values, set) in axes() {
            for v in values {
                let mut cand = best.clone();
                set(&mut cand, v);
                if cand == best {
                    continue;
                }
                let q = evaluate(frames, &cand);
                steps.push(Step {
                    key,
                    value: v,
                    quality: q,
                });
                if q.score > best_q.score + significant_gain(&best_q) {
                    best = cand;
                    best_q = q;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    (best, steps)
}

/// The `[recipe.graph]` section for `params`, as TOML text.
pub fn config_section(params: &GraphParams) -> String {
    #[derive(serde::Serialize)]
    struct Recipe<'a> {
        graph: &'a GraphParams,
    }
    #[derive(serde::Serialize)]
    struct Root<'a> {
        recipe: Recipe<'a>,
    }
    let body = toml::to_string(&Root {
        recipe: Recipe { graph: params },
    })
    .expect("parameters serialise");
    format!("# Written by `honeycombd tune`.\n{body}")
}
