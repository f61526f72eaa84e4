//! `tune` against ground truth: parameters tuned on an unlabelled frame are at least as good
//! as the defaults on that condition, and the written section is a valid config.

use honeycombd::config::Config;
use honeycombd::eval;
use honeycombd::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use honeycombd::truth::Truth;
use std::path::{Path, PathBuf};

fn dev_dir() -> Option<PathBuf> {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    [
        here.join("../shared/eval/dev"),
        PathBuf::from("/work/shared/eval/dev"),
    ]
    .into_iter()
    .find(|p| p.join("README.md").exists())
}

fn node_f1(params: &GraphParams, img: &image::GrayImage, truth: &Truth) -> f64 {
    let det = GraphDetector::new(params).detect(img, &mut Trace::timings_only());
    eval::score(&det, truth).node_f1().unwrap_or(0.0)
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
        let defaults = GraphParams::default();
        let (tuned, _) = honeycombd::tune::tune(std::slice::from_ref(&img), &defaults);
        let (f_default, f_tuned) = (
            node_f1(&defaults, &img, &truth),
            node_f1(&tuned, &img, &truth),
        );
        println!("{stem}: node F1 default {f_default:.4}, tuned {f_tuned:.4} ({tuned:?})");
        assert!(
            f_tuned >= f_default - 0.002,
            "{stem}: {f_tuned} < {f_default}"
        );
        let section = honeycombd::tune::config_section(&tuned);
        let config = Config::parse(&section).unwrap();
        assert_eq!(config.recipe.graph, tuned);
    }
}

#[test]
fn quality_prefers_a_honeycomb_to_nothing() {
    let blank = image::GrayImage::from_pixel(320, 240, image::Luma([90]));
    let q = honeycombd::tune::evaluate(&[blank], &GraphParams::default());
    assert_eq!(q.good_nodes, 0);
    assert!(q.score <= 0.0);
}
