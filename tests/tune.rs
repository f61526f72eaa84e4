//! `tune` against ground truth: parameters tuned on an unlabelled frame are at least as good
//! as the defaults on that condition, and the written section is a valid config.

use honeycombd::daemon::config::Config;
use honeycombd::recipe::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use honeycombd::tools::eval;
use honeycombd::tools::truth::Truth;

mod common;
use common::dev_dir;

fn node_f1(params: &GraphParams, img: &image::GrayImage, truth: &Truth) -> f64 {
    let det = GraphDetector::new(params).detect(img, &mut Trace::timings_only());
    eval::score(&det, truth).node_f1().unwrap_or(0.0)
}

/// Tunes on `img` alone from the defaults: the tuned parameters, and node F1 against `truth`
/// with the defaults and with them.
fn tune_and_score(img: &image::GrayImage, truth: &Truth) -> (GraphParams, f64, f64) {
    let defaults = GraphParams::default();
    let (tuned, _) = honeycombd::tools::tune::tune(std::slice::from_ref(img), &defaults);
    let (f_default, f_tuned) = (node_f1(&defaults, img, truth), node_f1(&tuned, img, truth));
    (tuned, f_default, f_tuned)
}

#[test]
fn tuned_parameters_are_at_least_as_good_as_the_defaults() {
    let Some(dir) = dev_dir() else {
        eprintln!("shared dev set not found; skipped");
        return;
    };
    // large_cells_2: glued double walls with a seam; clean_1: an easy frame.
    for stem in ["large_cells_2", "clean_1"] {
        let img = image::open(dir.join(format!("{stem}.png")))
            .unwrap()
            .into_luma8();
        let truth = Truth::load(&dir.join(format!("{stem}.truth.json"))).unwrap();
        let (tuned, f_default, f_tuned) = tune_and_score(&img, &truth);
        println!("{stem}: node F1 default {f_default:.4}, tuned {f_tuned:.4} ({tuned:?})");
        assert!(
            f_tuned >= f_default - 0.002,
            "{stem}: {f_tuned} < {f_default}"
        );
        let section = honeycombd::tools::tune::config_section("graph", &tuned);
        let config = Config::parse(&section).unwrap();
        assert_eq!(config.recipe.graph, tuned);
    }
}

#[test]
fn tune_keeps_the_light_table_working_without_a_person() {
    // Faint sub-pixel foils on a backlit panel (3d_table seed 11, 640x480): the graph recipe
    // picks the dark polarity and the light-table path by itself, so what tune must not do is
    // trade them away for a plausible-looking graph of band outlines. Measured: defaults kept,
    // node F1 0.970 both ways.
    let (img, truth) =
        honeycombd::tools::synth::scene3d::render("3d_table", 11, Some([640, 480])).unwrap();
    let (tuned, f_default, f_tuned) = tune_and_score(&img, &truth);
    println!("3d_table 11: node F1 default {f_default:.4}, tuned {f_tuned:.4} ({tuned:?})");
    assert!(f_tuned >= f_default - 0.002, "{f_tuned} < {f_default}");
    assert!(f_tuned >= 0.95, "tuned F1 {f_tuned}");
}

#[test]
fn quality_prefers_a_honeycomb_to_nothing() {
    let blank = image::GrayImage::from_pixel(320, 240, image::Luma([90]));
    let q = honeycombd::tools::tune::evaluate(&[blank], &GraphParams::default());
    assert_eq!(q.good_nodes, 0);
    assert!(q.score <= 0.0);
}

/// The part of a frame and its truth inside `w`×`h` pixels from (`x0`, `y0`).
fn crop(
    img: &image::GrayImage,
    truth: &Truth,
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
) -> (image::GrayImage, Truth) {
    let part = image::imageops::crop_imm(img, x0, y0, w, h).to_image();
    let inside =
        |x: f64, y: f64| (2.0..=w as f64 - 3.0).contains(&x) && (2.0..=h as f64 - 3.0).contains(&y);
    let nodes: Vec<_> = truth
        .nodes
        .iter()
        .map(|n| honeycombd::tools::truth::TruthNode {
            x: n.x - x0 as f64,
            y: n.y - y0 as f64,
            ..*n
        })
        .filter(|n| inside(n.x, n.y))
        .collect();
    let kept: std::collections::HashSet<u32> = nodes.iter().map(|n| n.id).collect();
    let edges = truth
        .edges
        .iter()
        .filter(|e| kept.contains(&e.a) && kept.contains(&e.b))
        .copied()
        .collect();
    let t = Truth {
        width: w,
        height: h,
        nodes,
        edges,
        ..truth.clone()
    };
    (part, t)
}

#[test]
fn tuned_paper_recipe_finds_the_walls_of_a_backlit_block() {
    // The published recipe with its defaults sees a backlit block's bright panel as walls;
    // tuned on other unlabelled frames, it must find most walls of a held-out frame.
    let frame = |seed| {
        let (img, truth) = honeycombd::tools::synth::render("backlit", seed).unwrap();
        crop(&img, &truth, 400, 300, 480, 360)
    };
    let tuning: Vec<_> = [11, 12].into_iter().map(|s| frame(s).0).collect();
    let (held_out, truth) = frame(13);
    let defaults = honeycombd::recipe::PaperParams::default();
    let (tuned, _) =
        honeycombd::tools::tune::tune_paper(&tuning, &defaults, &GraphParams::default());
    let coverage = |p: &honeycombd::recipe::PaperParams| {
        let det = honeycombd::recipe::StageDetector::new(&p.stages())
            .detect(&held_out, &mut Trace::default());
        let m = eval::score(&det, &truth).metrics();
        (m.wall_coverage.unwrap(), m.false_line_rate.unwrap())
    };
    let (before, after) = (coverage(&defaults), coverage(&tuned));
    println!("backlit: paper coverage/false-line default {before:?}, tuned {after:?} ({tuned:?})");
    assert!(after.0 > before.0 + 0.3, "{before:?} -> {after:?}");
    assert!(after.1 < 0.1, "{after:?}");
    let section = honeycombd::tools::tune::config_section("paper", &tuned);
    assert_eq!(Config::parse(&section).unwrap().recipe.paper, tuned);
}
