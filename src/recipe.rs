//! Recipes: sequences of stages, with unioned branches, that turn a grey frame into a
//! [`Detection`]. `paper` (the published sequence) and `graph` (the wall/node graph, the
//! default) are built in; more can be described in the config without recompiling.

use crate::config::Invalid;
use crate::detection::Detection;
use image::GrayImage;
use serde::{Deserialize, Serialize};

/// The `[recipe]` section of the config.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecipeConfig {
    /// Which recipe runs: `graph`, `paper`, or a name from `[recipe.custom.NAME]`.
    pub name: String,
    /// Parameters of the `graph` recipe.
    pub graph: crate::graph::GraphParams,
}

impl Default for RecipeConfig {
    fn default() -> Self {
        RecipeConfig {
            name: "graph".into(),
            graph: crate::graph::GraphParams::default(),
        }
    }
}

impl RecipeConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.graph
            .validate()
            .map_err(|i| Invalid::new(format!("graph.{}", i.key), i.reason))
    }
}

/// What a recipe run records besides its result, for `detect --stages` and `--timings`.
/// Collecting images costs time, so a recipe asks [`Trace::wants_images`] first.
#[derive(Debug, Default)]
pub struct Trace {
    /// Collect stage images (only when a user asked for them).
    pub collect_images: bool,
    /// Stage images in the order they were made, with a file-name-safe stage name.
    pub images: Vec<(String, GrayImage)>,
    /// Milliseconds per stage, in order, excluding image decoding.
    pub timings_ms: Vec<(String, f64)>,
}

impl Trace {
    /// A trace that records only timings.
    pub fn timings_only() -> Trace {
        Trace::default()
    }

    pub fn wants_images(&self) -> bool {
        self.collect_images
    }

    /// Records a stage image; `make` runs only when images are wanted.
    pub fn image(&mut self, stage: &str, make: impl FnOnce() -> GrayImage) {
        if self.collect_images {
            self.images.push((stage.to_string(), make()));
        }
    }

    /// Records how long a stage took.
    pub fn time(&mut self, stage: &str, started: std::time::Instant) {
        self.timings_ms
            .push((stage.to_string(), started.elapsed().as_secs_f64() * 1e3));
    }
}

/// A recipe instance with its own scratch buffers: one per worker thread, reused across frames
/// so the steady state allocates nothing.
pub trait Detect: Send {
    fn detect(&mut self, gray: &GrayImage, trace: &mut Trace) -> Detection;
}

/// Builds the detector for the recipe `name` (or the config's `recipe.name`).
pub fn detector(config: &RecipeConfig, name: Option<&str>) -> anyhow::Result<Box<dyn Detect>> {
    let name = name.unwrap_or(&config.name);
    match name {
        "graph" => Ok(Box::new(crate::graph::GraphDetector::new(&config.graph))),
        other => Err(crate::input_error(format!(
            "unknown recipe `{other}` (built in: graph, paper)"
        ))),
    }
}
