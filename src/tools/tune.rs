//! `honeycombd tune`: picks a recipe's parameters for a new camera from a few *unlabelled*
//! frames, so nobody re-calibrates by hand. Each candidate parameter set is run on the frames
//! and judged without ground truth; the search is a coordinate descent over the parameters
//! that depend on the camera. `graph` is judged by the plausibility of the graph it finds
//! (ridge distance, threshold, spur and gap lengths); `paper` (threshold, polarity, erosion
//! steps, Hough settings) by how well its segments cover the walls the graph recipe finds.

use crate::recipe::detection::Detection;
use crate::recipe::graph::{GraphDetector, GraphParams};
use crate::recipe::vision::threshold::Polarity;
use crate::recipe::{Detect, PaperParams, StageDetector, Trace};
use crate::tools::eval;
use crate::tools::truth::{Truth, TruthEdge, TruthNode};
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

/// One step of the search: a parameter name, its value and the score it gave.
#[derive(Debug, Clone)]
pub struct Step {
    pub key: &'static str,
    pub value: f64,
    pub score: f64,
    /// What the score is made of, for the log.
    pub detail: String,
}

/// One parameter that the search moves, the values it tries, and how to set it.
struct Axis<P> {
    key: &'static str,
    values: Vec<f64>,
    set: fn(&mut P, f64),
}

/// A candidate's score, and the least gain over it that counts as better.
struct Judged {
    score: f64,
    significant_gain: f64,
    detail: String,
}

/// Two rounds of coordinate descent from `base`: each parameter in turn set to the value
/// with the best score while the others stay fixed. A change is kept only when it beats the
/// best so far by its significant gain, so `base` wins ties and near-ties.
fn descend<P: Clone + PartialEq>(
    base: &P,
    axes: &[Axis<P>],
    judge: impl Fn(&P) -> Judged,
) -> (P, Vec<Step>) {
    let mut best = base.clone();
    let mut best_j = judge(&best);
    let mut steps = Vec::new();
    for _round in 0..2 {
        let mut changed = false;
        for axis in axes {
            for &v in &axis.values {
                let mut cand = best.clone();
                (axis.set)(&mut cand, v);
                if cand == best {
                    continue;
                }
                let j = judge(&cand);
                let better = j.score > best_j.score + best_j.significant_gain;
                steps.push(Step {
                    key: axis.key,
                    value: v,
                    score: j.score,
                    detail: j.detail.clone(),
                });
                if better {
                    best = cand;
                    best_j = j;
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

/// The `graph` parameters that depend on the camera and the values tried for each.
fn graph_axes() -> Vec<Axis<GraphParams>> {
    vec![
        Axis {
            key: "ridge_radius_px",
            values: vec![2.0, 3.0, 4.0, 5.0, 6.0, 8.0],
            set: |p, v| p.ridge_radius_px = v as u32,
        },
        Axis {
            key: "threshold_scale",
            values: vec![0.6, 0.8, 1.0, 1.25, 1.6],
            set: |p, v| p.threshold_scale = v,
        },
        Axis {
            key: "spur_len",
            values: vec![1.5, 2.5, 4.0],
            set: |p, v| p.spur_len = v,
        },
        Axis {
            key: "gap_len",
            values: vec![2.0, 3.0, 5.0],
            set: |p, v| p.gap_len = v,
        },
    ]
}

/// Picks `graph` parameters for `frames`, starting from `base`, by the total [`Quality`].
/// Near the optimum many settings find the same walls and their scores differ by a node or
/// two that come and go with pixel noise; following such differences would move parameters
/// for nothing (on held-out frames it made nodes less precise, which the score does not
/// see), so a gain must be 0.2 % of the good nodes, and at least 3.
pub fn tune(frames: &[GrayImage], base: &GraphParams) -> (GraphParams, Vec<Step>) {
    descend(base, &graph_axes(), |params| {
        let q = evaluate(frames, params);
        Judged {
            score: q.score,
            significant_gain: (0.002 * q.good_nodes as f64).max(3.0),
            detail: format!("good nodes {}, doubtful {}", q.good_nodes, q.bad_nodes),
        }
    })
}

/// The `paper` parameters worth moving per camera: polarity, threshold level, the erosion
/// steps of the two dilated branches, and the Hough transform's votes, gap and length.
fn paper_axes() -> Vec<Axis<PaperParams>> {
    vec![
        Axis {
            key: "polarity",
            values: vec![0.0, 1.0],
            set: |p, v| {
                p.polarity = if v == 0.0 {
                    Polarity::Bright
                } else {
                    Polarity::Dark
                }
            },
        },
        Axis {
            key: "level",
            values: (1..12).map(|i| f64::from(i * 20 + 10)).collect(),
            set: |p, v| p.level = v as u8,
        },
        Axis {
            key: "erode_iterations[0]",
            values: vec![1.0, 2.0, 3.0],
            set: |p, v| p.erode_iterations[0] = v as u32,
        },
        Axis {
            key: "erode_iterations[1]",
            values: vec![1.0, 2.0, 3.0, 4.0],
            set: |p, v| p.erode_iterations[1] = v as u32,
        },
        Axis {
            key: "hough.threshold",
            values: vec![8.0, 12.0, 20.0, 30.0],
            set: |p, v| p.hough.threshold = v as u32,
        },
        Axis {
            key: "hough.max_line_gap",
            values: vec![3.0, 6.0, 10.0],
            set: |p, v| p.hough.max_line_gap = v as u32,
        },
        Axis {
            key: "hough.min_line_length",
            values: vec![4.0, 8.0, 15.0],
            set: |p, v| p.hough.min_line_length = v as u32,
        },
    ]
}

/// The walls that the `graph` recipe finds in a frame, as a truth to score another recipe
/// against. No labels are involved: the graph recipe is the teacher.
pub fn graph_as_truth(det: &Detection) -> Truth {
    Truth {
        width: det.width,
        height: det.height,
        preset: String::new(),
        seed: 0,
        // Only the wall metrics are used: the tolerances fall to their 2 px floors.
        cell_size_px: 0.0,
        wall_px: 0.0,
        nodes: det
            .nodes
            .iter()
            .map(|n| TruthNode {
                id: n.id,
                x: n.x,
                y: n.y,
                degree: n.degree,
            })
            .collect(),
        edges: det
            .edges
            .iter()
            .map(|e| TruthEdge { a: e.a, b: e.b })
            .collect(),
        params: serde_json::Value::Null,
    }
}

/// Picks `paper` parameters for `frames`, starting from `base`. The published method has no
/// way to judge itself (it yields loose segments), so the walls that the `graph` recipe
/// (with `graph`) finds in the same frames stand in for the truth: the score is the share of
/// those walls that the segments cover minus the share of segment length that lies on none.
/// A gain must be at least 0.002.
pub fn tune_paper(
    frames: &[GrayImage],
    base: &PaperParams,
    graph: &GraphParams,
) -> (PaperParams, Vec<Step>) {
    let mut teacher = GraphDetector::new(graph);
    let truths: Vec<Truth> = frames
        .iter()
        .map(|f| graph_as_truth(&teacher.detect(f, &mut Trace::default())))
        .collect();
    descend(base, &paper_axes(), |params| {
        let mut detector = StageDetector::new(&params.stages());
        let scores: Vec<_> = frames
            .iter()
            .zip(&truths)
            .map(|(f, t)| eval::score(&detector.detect(f, &mut Trace::default()), t))
            .collect();
        let m = eval::total(&scores).metrics();
        let (coverage, false_rate) = (
            m.wall_coverage.unwrap_or(0.0),
            m.false_line_rate.unwrap_or(1.0),
        );
        Judged {
            score: coverage - false_rate,
            significant_gain: 0.002,
            detail: format!("wall coverage {coverage:.3}, false-line rate {false_rate:.3}"),
        }
    })
}

/// The `[recipe.NAME]` section holding `params`, as TOML text.
pub fn config_section(recipe: &str, params: &impl serde::Serialize) -> String {
    let params = toml::Table::try_from(params).expect("parameters serialise");
    let mut root = toml::Table::new();
    root.insert(
        "recipe".into(),
        toml::Table::from_iter([(recipe.to_string(), params.into())]).into(),
    );
    format!("# Written by `honeycombd tune`.\n{root}")
}
