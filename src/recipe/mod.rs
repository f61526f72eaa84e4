//! Recipes: sequences of stages, with unioned branches, that turn a grey frame into a
//! [`Detection`]. `paper` (the published sequence) and `graph` (the wall/node graph, the
//! default) are built in; more can be described in the config (`[recipe.custom.NAME]`) without
//! recompiling. This module owns the `[recipe]` config section, the stage language and its
//! validation, and [`StageDetector`], which runs a stage list with reusable buffers.

pub mod detection;
pub mod graph;
pub mod vision;

pub use detection::{Detect, Trace};

use crate::recipe::detection::{segments_image, Detection, Segment};
use crate::recipe::vision::binary::BitImage;
use crate::recipe::vision::hough::{Hough, HoughParams};
use crate::recipe::vision::morphology::{self, Morphology};
use crate::recipe::vision::thinning::{self, Thinning};
use crate::recipe::vision::threshold::{self, Polarity};
use crate::validate::{check_range, Invalid};
use image::GrayImage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

/// The `[recipe]` section of the config.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecipeConfig {
    /// Which recipe runs: `graph`, `paper`, or a name from `[recipe.custom.NAME]`.
    pub name: String,
    /// Parameters of the `graph` recipe.
    pub graph: crate::recipe::graph::GraphParams,
    /// Parameters of the `paper` recipe.
    pub paper: PaperParams,
    /// User recipes by name.
    pub custom: BTreeMap<String, CustomRecipe>,
}

impl Default for RecipeConfig {
    fn default() -> Self {
        RecipeConfig {
            name: "graph".into(),
            graph: crate::recipe::graph::GraphParams::default(),
            paper: PaperParams::default(),
            custom: BTreeMap::new(),
        }
    }
}

/// Names that `[recipe.custom.NAME]` may not take.
const BUILT_IN: [&str; 2] = ["graph", "paper"];

impl RecipeConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        self.graph
            .validate()
            .map_err(|i| Invalid::new(format!("graph.{}", i.key), i.reason))?;
        self.paper
            .validate()
            .map_err(|i| Invalid::new(format!("paper.{}", i.key), i.reason))?;
        for (name, recipe) in &self.custom {
            if BUILT_IN.contains(&name.as_str()) {
                return Err(Invalid::new(
                    format!("custom.{name}"),
                    "is a built-in recipe name; choose another",
                ));
            }
            validate_stages(&recipe.stages)
                .map_err(|i| Invalid::new(format!("custom.{name}.stages{}", i.key), i.reason))?;
        }
        let known = BUILT_IN.contains(&self.name.as_str()) || self.custom.contains_key(&self.name);
        if !known {
            return Err(Invalid::new(
                "name",
                format!(
                    "unknown recipe `{}` (known: {})",
                    self.name,
                    self.names().join(", ")
                ),
            ));
        }
        Ok(())
    }

    /// Every recipe name that [`detector`] accepts.
    pub fn names(&self) -> Vec<String> {
        BUILT_IN
            .iter()
            .map(|s| s.to_string())
            .chain(self.custom.keys().cloned())
            .collect()
    }
}

/// Parameters of the `paper` recipe (`[recipe.paper]`): grayscale → static threshold → three
/// branches {skeleton; dilate 5×5 → erode 3×3 → skeleton; dilate 5×5 → erode 3×3 twice →
/// skeleton} → union → probabilistic Hough.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PaperParams {
    /// Static threshold level (`cv2.threshold(gray, level, 255, ...)`).
    pub level: u8,
    /// `bright`: walls brighter than `level` (`THRESH_BINARY`); `dark`: walls at or below it
    /// (`THRESH_BINARY_INV`).
    pub polarity: Polarity,
    /// Erosion steps (3×3) after the 5×5 dilation in the second and third branch: 1 and 2 in
    /// the published method, which must be re-tuned per camera (`honeycombd tune --recipe
    /// paper` does it).
    pub erode_iterations: [u32; 2],
    /// `cv2.HoughLinesP` parameters.
    pub hough: HoughParams,
}

/// The defaults were picked on the shared dev set (`../shared/eval/dev`) by wall coverage:
/// walls there are 1.5–4 px wide and 10–60 px long, so short segments and generous gaps
/// cover most of what the union of skeletons offers.
impl Default for PaperParams {
    fn default() -> Self {
        PaperParams {
            level: 110,
            polarity: Polarity::Bright,
            erode_iterations: [1, 2],
            hough: HoughParams::default(),
        }
    }
}

impl PaperParams {
    pub fn validate(&self) -> Result<(), Invalid> {
        for (i, &n) in self.erode_iterations.iter().enumerate() {
            check_range(&format!("erode_iterations[{i}]"), n, 1, 20)?;
        }
        validate_hough(&self.hough).map_err(|i| i.within("hough"))
    }

    /// The published sequence as a stage list.
    pub fn stages(&self) -> Vec<Stage> {
        let (dilate, erode) = (
            Stage::Dilate {
                k: 5,
                iterations: 1,
            },
            |iterations| Stage::Erode { k: 3, iterations },
        );
        vec![
            Stage::Threshold {
                level: self.level,
                polarity: self.polarity,
            },
            Stage::Branches {
                branches: vec![
                    vec![Stage::Skeleton],
                    vec![
                        dilate.clone(),
                        erode(self.erode_iterations[0]),
                        Stage::Skeleton,
                    ],
                    vec![dilate, erode(self.erode_iterations[1]), Stage::Skeleton],
                ],
            },
            Stage::Hough(self.hough),
        ]
    }
}

/// A user recipe: `[recipe.custom.NAME]` with `stages = [ { op = "...", ... }, ... ]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CustomRecipe {
    pub stages: Vec<Stage>,
}

fn one() -> u32 {
    1
}

/// One stage of a recipe, as written in the config (`op` names it). Stages take the grey
/// frame or the previous stage's binary image; `branches` runs each branch on the same input
/// and unions their results; `hough` turns the binary image into segments and ends a recipe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case", deny_unknown_fields)]
pub enum Stage {
    /// Static threshold: grey → binary.
    Threshold {
        level: u8,
        #[serde(default)]
        polarity: Polarity,
    },
    /// Otsu's automatic threshold: grey → binary.
    Otsu {
        #[serde(default)]
        polarity: Polarity,
    },
    /// Threshold against the mean of a `block`×`block` window: grey → binary.
    Adaptive {
        block: u32,
        #[serde(default)]
        offset: i32,
        #[serde(default)]
        polarity: Polarity,
    },
    /// Canny edges with hysteresis thresholds: grey → binary.
    Canny { low: f32, high: f32 },
    /// Dilation with a k×k square: binary → binary.
    Dilate {
        k: u32,
        #[serde(default = "one")]
        iterations: u32,
    },
    /// Erosion with a k×k square: binary → binary.
    Erode {
        k: u32,
        #[serde(default = "one")]
        iterations: u32,
    },
    /// Morphological skeleton (the published open/subtract/erode loop): binary → binary.
    Skeleton,
    /// One-pixel thinning (Guo–Hall): binary → binary.
    Thin,
    /// Runs every branch on this stage's input and unions their (binary) results.
    Branches { branches: Vec<Vec<Stage>> },
    /// Probabilistic Hough transform: binary → segments. Must be the last stage.
    Hough(HoughParams),
}

/// What flows between stages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Gray,
    Binary,
    Segments,
}

impl Stage {
    /// The `op` name, as in the config.
    pub fn op(&self) -> &'static str {
        match self {
            Stage::Threshold { .. } => "threshold",
            Stage::Otsu { .. } => "otsu",
            Stage::Adaptive { .. } => "adaptive",
            Stage::Canny { .. } => "canny",
            Stage::Dilate { .. } => "dilate",
            Stage::Erode { .. } => "erode",
            Stage::Skeleton => "skeleton",
            Stage::Thin => "thin",
            Stage::Branches { .. } => "branches",
            Stage::Hough(_) => "hough",
        }
    }

    /// Checks parameter ranges; the key is relative to the stage.
    fn validate_params(&self) -> Result<(), Invalid> {
        match self {
            Stage::Adaptive { block, offset, .. } => {
                check_range("block", *block, 3, 255)?;
                if block % 2 == 0 {
                    return Err(Invalid::new("block", format!("{block} must be odd")));
                }
                check_range("offset", *offset, -255, 255)
            }
            Stage::Canny { low, high } => {
                check_range("low", *low, 0.0, 2000.0)?;
                check_range("high", *high, *low, 2000.0)
            }
            Stage::Dilate { k, iterations } | Stage::Erode { k, iterations } => {
                check_range("k", *k, 1, morphology::MAX_KERNEL)?;
                if k % 2 == 0 {
                    return Err(Invalid::new("k", format!("{k} must be odd")));
                }
                check_range("iterations", *iterations, 1, 100)
            }
            Stage::Hough(p) => validate_hough(p),
            _ => Ok(()),
        }
    }
}

/// The ranges of the Hough stage's settings (the stage itself, in [`vision`], knows nothing of
/// configuration).
fn validate_hough(p: &HoughParams) -> Result<(), Invalid> {
    check_range("rho", p.rho, 0.1, 100.0)?;
    check_range("theta_deg", p.theta_deg, 0.05, 45.0)?;
    check_range("threshold", p.threshold, 1, 100_000)?;
    check_range("min_line_length", p.min_line_length, 0, 100_000)?;
    check_range("max_line_gap", p.max_line_gap, 0, 10_000)?;
    Ok(())
}

/// Validates a stage list that starts from the grey frame and must end with `hough`. Keys
/// are index paths like `[1].branches[0][2].k`.
pub fn validate_stages(stages: &[Stage]) -> Result<(), Invalid> {
    match chain_kind(stages, Kind::Gray, "")? {
        Kind::Segments => Ok(()),
        _ => Err(Invalid::new(
            "",
            "a recipe must end with a `hough` stage (it produces the segments)",
        )),
    }
}

fn chain_kind(stages: &[Stage], mut kind: Kind, prefix: &str) -> Result<Kind, Invalid> {
    if stages.is_empty() {
        return Err(Invalid::new(prefix, "needs at least one stage"));
    }
    for (i, stage) in stages.iter().enumerate() {
        let key = format!("{prefix}[{i}]");
        stage
            .validate_params()
            .map_err(|e| Invalid::new(format!("{key}.{}", e.key), e.reason))?;
        let wrong = |wants: &str| {
            Err(Invalid::new(
                format!("{key}.op"),
                format!(
                    "`{}` needs {wants} input but gets {}",
                    stage.op(),
                    match kind {
                        Kind::Gray => "the grey frame",
                        Kind::Binary => "a binary image",
                        Kind::Segments => "segments (nothing may follow `hough`)",
                    }
                ),
            ))
        };
        kind = match (stage, kind) {
            (
                Stage::Threshold { .. }
                | Stage::Otsu { .. }
                | Stage::Adaptive { .. }
                | Stage::Canny { .. },
                Kind::Gray,
            ) => Kind::Binary,
            (
                Stage::Threshold { .. }
                | Stage::Otsu { .. }
                | Stage::Adaptive { .. }
                | Stage::Canny { .. },
                _,
            ) => {
                return wrong("the grey frame as");
            }
            (
                Stage::Dilate { .. } | Stage::Erode { .. } | Stage::Skeleton | Stage::Thin,
                Kind::Binary,
            ) => Kind::Binary,
            (Stage::Hough(_), Kind::Binary) => Kind::Segments,
            (Stage::Branches { branches }, Kind::Gray | Kind::Binary) => {
                if branches.is_empty() {
                    return Err(Invalid::new(
                        format!("{key}.branches"),
                        "needs at least one branch",
                    ));
                }
                for (b, branch) in branches.iter().enumerate() {
                    let bkey = format!("{key}.branches[{b}]");
                    if chain_kind(branch, kind, &bkey)? != Kind::Binary {
                        return Err(Invalid::new(bkey, "a branch must end with a binary image"));
                    }
                }
                Kind::Binary
            }
            _ => return wrong("a binary image as"),
        };
    }
    Ok(kind)
}

/// Builds the detector for the recipe `name` (or the config's `recipe.name`).
pub fn detector(config: &RecipeConfig, name: Option<&str>) -> anyhow::Result<Box<dyn Detect>> {
    let name = name.unwrap_or(&config.name);
    match name {
        "graph" => Ok(Box::new(crate::recipe::graph::GraphDetector::new(
            &config.graph,
        ))),
        "paper" => Ok(Box::new(StageDetector::new(&config.paper.stages()))),
        other => match config.custom.get(other) {
            Some(recipe) => {
                validate_stages(&recipe.stages).map_err(|i| {
                    crate::input_error(format!(
                        "recipe `{other}`: key `recipe.custom.{other}.stages{}`: {}",
                        i.key, i.reason
                    ))
                })?;
                Ok(Box::new(StageDetector::new(&recipe.stages)))
            }
            None => Err(crate::input_error(format!(
                "unknown recipe `{other}` (known: {})",
                config.names().join(", ")
            ))),
        },
    }
}

/// A stage with its trace name, its output buffer and, for `branches`, the branch chains.
#[derive(Debug)]
struct Step {
    stage: Stage,
    name: String,
    out: BitImage,
    branches: Vec<Vec<Step>>,
}

fn build_steps(stages: &[Stage], prefix: &str) -> Vec<Step> {
    stages
        .iter()
        .enumerate()
        .map(|(i, stage)| {
            let name = format!("{prefix}{:02}_{}", i + 1, stage.op());
            let branches = match stage {
                Stage::Branches { branches } => branches
                    .iter()
                    .enumerate()
                    .map(|(b, chain)| {
                        build_steps(chain, &format!("{prefix}{:02}_b{}_", i + 1, b + 1))
                    })
                    .collect(),
                _ => Vec::new(),
            };
            let name = match stage {
                Stage::Branches { .. } => format!("{prefix}{:02}_union", i + 1),
                _ => name,
            };
            Step {
                stage: stage.clone(),
                name,
                out: BitImage::default(),
                branches,
            }
        })
        .collect()
}

/// Scratch shared by all steps of a detector.
#[derive(Debug, Default)]
struct Scratch {
    morphology: Morphology,
    thinning: Thinning,
    hough: Hough,
    column_sums: Vec<u32>,
}

/// Runs a validated stage list (the `paper` recipe or a custom one). Every stage's output
/// buffer lives as long as the detector, so frames after the first allocate nothing.
#[derive(Debug)]
pub struct StageDetector {
    steps: Vec<Step>,
    scratch: Scratch,
    segments: Vec<Segment>,
}

#[derive(Clone, Copy)]
enum Input<'a> {
    Gray(&'a GrayImage),
    Bits(&'a BitImage),
}

impl StageDetector {
    /// A detector for `stages`, which must pass [`validate_stages`].
    pub fn new(stages: &[Stage]) -> StageDetector {
        StageDetector {
            steps: build_steps(stages, ""),
            scratch: Scratch::default(),
            segments: Vec::new(),
        }
    }
}

impl Detect for StageDetector {
    fn detect(&mut self, gray: &GrayImage, trace: &mut Trace) -> Detection {
        run_chain(
            &mut self.steps,
            Input::Gray(gray),
            &mut self.scratch,
            &mut self.segments,
            trace,
        );
        Detection {
            width: gray.width(),
            height: gray.height(),
            nodes: Vec::new(),
            edges: Vec::new(),
            segments: self.segments.clone(),
        }
    }
}

/// Runs a chain; its result is the last step's `out` (or `segments` after `hough`).
fn run_chain(
    steps: &mut [Step],
    input: Input<'_>,
    s: &mut Scratch,
    segments: &mut Vec<Segment>,
    trace: &mut Trace,
) {
    for i in 0..steps.len() {
        let (before, rest) = steps.split_at_mut(i);
        let step_input = match before.last() {
            Some(prev) => Input::Bits(&prev.out),
            None => input,
        };
        run_step(&mut rest[0], step_input, s, segments, trace);
    }
}

fn run_step(
    step: &mut Step,
    input: Input<'_>,
    s: &mut Scratch,
    segments: &mut Vec<Segment>,
    trace: &mut Trace,
) {
    let Step {
        stage,
        name,
        out,
        branches,
    } = step;
    if let Stage::Branches { .. } = stage {
        for chain in branches.iter_mut() {
            run_chain(chain, input, s, segments, trace);
        }
        let started = Instant::now();
        let mut results = branches
            .iter()
            .filter_map(|chain| chain.last().map(|step| &step.out));
        if let Some(first) = results.next() {
            out.copy_from(first);
            for other in results {
                out.or_assign(other);
            }
        }
        trace.time(name, started);
        trace.image(name, || out.to_gray());
        return;
    }
    let started = Instant::now();
    match (stage, input) {
        (Stage::Threshold { level, polarity }, Input::Gray(g)) => {
            threshold::threshold_into(g, *level, *polarity, out)
        }
        (Stage::Otsu { polarity }, Input::Gray(g)) => {
            threshold::threshold_into(g, threshold::otsu_level(g), *polarity, out)
        }
        (
            Stage::Adaptive {
                block,
                offset,
                polarity,
            },
            Input::Gray(g),
        ) => threshold::adaptive_threshold_into(
            g,
            *block,
            *offset,
            *polarity,
            out,
            &mut s.column_sums,
        ),
        (Stage::Canny { low, high }, Input::Gray(g)) => {
            crate::recipe::vision::canny::canny_into(g, *low, *high, out)
        }
        (Stage::Dilate { k, iterations }, Input::Bits(b)) => {
            morphology::dilate(b, *k, *iterations, out, &mut s.morphology)
        }
        (Stage::Erode { k, iterations }, Input::Bits(b)) => {
            morphology::erode(b, *k, *iterations, out, &mut s.morphology)
        }
        (Stage::Skeleton, Input::Bits(b)) => morphology::skeleton(b, out, &mut s.morphology),
        (Stage::Thin, Input::Bits(b)) => thinning::thin_into(b, out, &mut s.thinning),
        (Stage::Hough(p), Input::Bits(b)) => {
            s.hough.segments(b, p, segments);
            trace.time(name, started);
            let (w, h) = b.dimensions();
            trace.image(&name.replace("hough", "segments"), || {
                segments_image(w, h, segments)
            });
            return;
        }
        // validate_stages rules these out; an unvalidated list yields an empty image.
        _ => out.clear(),
    }
    trace.time(name, started);
    trace.image(name, || out.to_gray());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::daemon::config::Config;

    #[test]
    fn paper_recipe_is_built_in_with_defaults() {
        let config = RecipeConfig::default();
        let stages = config.paper.stages();
        validate_stages(&stages).unwrap();
        assert_eq!(stages.len(), 3);
        let steps = build_steps(&stages, "");
        let names: Vec<_> = steps.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["01_threshold", "02_union", "03_hough"]);
        assert_eq!(steps[1].branches[2][1].name, "02_b3_02_erode");
        assert!(detector(&config, Some("paper")).is_ok());
    }

    #[test]
    fn paper_recipe_finds_the_walls_of_a_drawn_grid() {
        // Bright 3-px lines on a dark background: a horizontal and a vertical wall.
        let gray = GrayImage::from_fn(160, 120, |x, y| {
            let on = (58..61).contains(&y) && (10..150).contains(&x)
                || (78..81).contains(&x) && (10..110).contains(&y);
            image::Luma([if on { 220 } else { 30 }])
        });
        let mut det = StageDetector::new(&PaperParams::default().stages());
        let mut trace = Trace {
            collect_images: true,
            collect_timings: true,
            ..Trace::default()
        };
        let d = det.detect(&gray, &mut trace);
        assert_eq!((d.width, d.height), (160, 120));
        // Crossing walls break the skeleton at the crossing, so a wall may come in pieces:
        // add up the extent of the segments lying on each wall.
        let on_row = |s: &&Segment| (s.y1 - 59.0).abs() <= 1.0 && (s.y2 - 59.0).abs() <= 1.0;
        let on_column = |s: &&Segment| (s.x1 - 79.0).abs() <= 1.0 && (s.x2 - 79.0).abs() <= 1.0;
        let horizontal: f64 = d
            .segments
            .iter()
            .filter(on_row)
            .map(|s| (s.x1 - s.x2).abs())
            .sum();
        let vertical: f64 = d
            .segments
            .iter()
            .filter(on_column)
            .map(|s| (s.y1 - s.y2).abs())
            .sum();
        assert!(horizontal >= 110.0 && vertical >= 80.0, "{:?}", d.segments);
        let names: Vec<_> = trace.images.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "01_threshold",
                "02_b1_01_skeleton",
                "02_b2_01_dilate",
                "02_b2_02_erode",
                "02_b2_03_skeleton",
                "02_b3_01_dilate",
                "02_b3_02_erode",
                "02_b3_03_skeleton",
                "02_union",
                "03_segments"
            ]
        );
        assert_eq!(trace.timings_ms.len(), 10);
        // The threshold image is exactly the walls.
        let thresholded = &trace.images[0].1;
        assert_eq!(
            thresholded.pixels().filter(|p| p.0[0] == 255).count(),
            140 * 3 + 100 * 3 - 9
        );
        // Steady state: a second frame gives the same result.
        let again = det.detect(&gray, &mut Trace::timings_only());
        assert_eq!(again, d);
    }

    #[test]
    fn custom_recipes_parse_from_toml_and_run() {
        let text = r#"
[recipe]
name = "mine"
[recipe.custom.mine]
stages = [
  { op = "otsu" },
  { op = "branches", branches = [[{ op = "thin" }], [{ op = "dilate", k = 3 }, { op = "skeleton" }]] },
  { op = "hough", threshold = 20, min_line_length = 30, max_line_gap = 2 },
]
"#;
        let config = Config::parse(text).unwrap();
        let recipe = &config.recipe.custom["mine"];
        assert_eq!(recipe.stages.len(), 3);
        assert_eq!(
            recipe.stages[2],
            Stage::Hough(HoughParams {
                threshold: 20,
                min_line_length: 30,
                max_line_gap: 2,
                ..HoughParams::default()
            })
        );
        let gray = GrayImage::from_fn(100, 60, |x, y| {
            image::Luma([if (29..32).contains(&y) && x > 5 && x < 95 {
                200
            } else {
                20
            }])
        });
        let mut det = detector(&config.recipe, None).unwrap();
        let d = det.detect(&gray, &mut Trace::timings_only());
        assert!(
            d.segments.iter().any(|s| (s.x1 - s.x2).abs() >= 70.0),
            "{:?}",
            d.segments
        );
    }

    #[test]
    fn bad_recipes_are_named_with_their_key_path() {
        let cases = [
            (
                r#"stages = [{ op = "sharpen" }]"#,
                "recipe.custom.x.stages[0]",
                "sharpen",
            ),
            (
                r#"stages = [{ op = "threshold", level = 100 }, { op = "dilate", k = 4 }, { op = "hough" }]"#,
                "recipe.custom.x.stages[1].k",
                "odd",
            ),
            (
                r#"stages = [{ op = "threshold", level = 300 }, { op = "hough" }]"#,
                "recipe.custom.x.stages[0]",
                "300",
            ),
            (
                r#"stages = [{ op = "threshold", level = 100 }]"#,
                "recipe.custom.x.stages",
                "hough",
            ),
            (
                r#"stages = [{ op = "skeleton" }, { op = "hough" }]"#,
                "recipe.custom.x.stages[0].op",
                "grey",
            ),
            (
                r#"stages = [{ op = "threshold", level = 9 }, { op = "branches", branches = [[{ op = "erode", k = 3, iterations = 0 }]] }, { op = "hough" }]"#,
                "recipe.custom.x.stages[1].branches[0][0].iterations",
                "out of range",
            ),
            (
                r#"stages = [{ op = "threshold", level = 9, size = 3 }, { op = "hough" }]"#,
                "recipe.custom.x.stages[0]",
                "size",
            ),
            (
                r#"stages = [{ op = "threshold", level = 9 }, { op = "hough", theta_deg = 0 }]"#,
                "recipe.custom.x.stages[1].theta_deg",
                "out of range",
            ),
        ];
        for (body, key, word) in cases {
            let err = Config::parse(&format!("[recipe.custom.x]\n{body}\n")).unwrap_err();
            assert!(err.contains(key), "{body}: {err}");
            assert!(err.contains(word), "{body}: {err}");
        }
        let err = Config::parse("[recipe]\nname = \"nope\"\n").unwrap_err();
        assert!(err.contains("recipe.name") && err.contains("nope"), "{err}");
        let err = Config::parse("[recipe.custom.paper]\nstages = [{ op = \"threshold\", level = 9 }, { op = \"hough\" }]\n").unwrap_err();
        assert!(err.contains("recipe.custom.paper"), "{err}");
        let err = Config::parse("[recipe.paper.hough]\nmin_line_length = -1\n").unwrap_err();
        assert!(err.contains("recipe.paper.hough.min_line_length"), "{err}");
    }

    #[test]
    fn unknown_recipe_name_is_an_input_error() {
        let err = detector(&RecipeConfig::default(), Some("fancy"))
            .err()
            .unwrap();
        assert!(err.downcast_ref::<crate::InputError>().is_some());
        assert!(err.to_string().contains("fancy"), "{err}");
    }

    #[test]
    fn bad_hough_parameters_are_named() {
        let p = HoughParams {
            theta_deg: 0.0,
            ..HoughParams::default()
        };
        assert_eq!(validate_hough(&p).unwrap_err().key, "theta_deg");
    }
}
