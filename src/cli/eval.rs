//! `honeycombd eval`: scores a recipe, or detections made by another program, against the
//! ground truth of a directory of frames, with the metrics of [`crate::tools::eval`]; the
//! node error in millimetres too where the truth carries millimetres (a recipe's nodes are
//! mapped through the config's `[calibration]`).

use crate::recipe::detection::Detection;
use crate::recipe::Trace;
use crate::tools::eval::{self, ImageScore, Metrics};
use crate::tools::truth::Truth;
use serde::Serialize;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Directory of STEM.png with STEM.truth.json.
    #[arg(long)]
    pub truth_dir: PathBuf,
    #[command(flatten)]
    pub recipe: super::RecipeArg,
    #[command(flatten)]
    pub config: super::ConfigArg,
    /// Score the detection JSON files STEM.json in this directory (made by `detect --json` or
    /// another program) instead of running a recipe.
    #[arg(long, conflicts_with = "recipe")]
    pub detections: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One image's scores in the JSON report: the ratios and the counts behind them.
#[derive(Debug, Serialize)]
pub struct ImageReport {
    pub stem: String,
    #[serde(flatten)]
    pub metrics: Metrics,
    pub counts: ImageScore,
}

/// The whole `--json` output.
#[derive(Debug, Serialize)]
pub struct Report {
    /// The recipe that ran, or `detections:DIR`.
    pub source: String,
    pub images: Vec<ImageReport>,
    pub total: ImageReport,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let report = run(&args)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", table(&report));
    }
    Ok(())
}

/// Scores every truth file of the directory; the report the command prints.
pub fn run(args: &Args) -> anyhow::Result<Report> {
    let stems = truth_stems(&args.truth_dir)?;
    type DetectFn = Box<dyn FnMut(&str) -> anyhow::Result<Detection>>;
    // A recipe's nodes get their millimetres from the config's calibration, as the daemon's
    // do; detection files bring their own.
    let mut mapping = None;
    let (source, mut detect): (String, DetectFn) = match &args.detections {
        Some(dir) => {
            let dir = dir.clone();
            (
                format!("detections:{}", dir.display()),
                Box::new(move |stem: &str| load_detection(&dir.join(format!("{stem}.json")))),
            )
        }
        None => {
            let config = args.config.load()?;
            mapping = Some(config.mapping()?.current());
            let name = args
                .recipe
                .name
                .clone()
                .unwrap_or(config.recipe.name.clone());
            let mut detector = crate::recipe::detector(&config.recipe, Some(&name))?;
            let truth_dir = args.truth_dir.clone();
            let detect = move |stem: &str| {
                let path = truth_dir.join(format!("{stem}.png"));
                let gray = super::read_image(&path, &config)?;
                Ok(detector.detect(&gray, &mut Trace::default()))
            };
            (name, Box::new(detect))
        }
    };

    let mut images = Vec::new();
    let mut scores = Vec::new();
    for stem in &stems {
        let truth_path = args.truth_dir.join(format!("{stem}.truth.json"));
        let truth = Truth::load(&truth_path)?;
        let mut detection = detect(stem)?;
        if let Some(mapping) = mapping
            .as_ref()
            .filter(|_| !eval::nodes_mm(&truth).is_empty())
        {
            mapping
                .check_image_size(detection.width, detection.height)
                .map_err(|e| {
                    crate::input_error(format!(
                        "{stem}: the truth has millimetres, but the config's [calibration] cannot \
                     give them: {e}"
                    ))
                })?;
            mapping.fill_mm(&mut detection);
        }
        if (detection.width, detection.height) != (truth.width, truth.height) {
            return Err(crate::input_error(format!(
                "{stem}: detection is {}x{} but {} says {}x{}",
                detection.width,
                detection.height,
                truth_path.display(),
                truth.width,
                truth.height
            )));
        }
        let score = eval::score(&detection, &truth);
        images.push(image_report(stem, &score));
        scores.push(score);
    }
    let total = image_report("total", &eval::total(&scores));
    Ok(Report {
        source,
        images,
        total,
    })
}

fn image_report(stem: &str, score: &ImageScore) -> ImageReport {
    ImageReport {
        stem: stem.to_string(),
        metrics: score.metrics(),
        counts: score.clone(),
    }
}

/// The stems of `DIR/STEM.truth.json`, sorted; an error when there are none.
fn truth_stems(dir: &Path) -> anyhow::Result<Vec<String>> {
    let entries = std::fs::read_dir(dir).map_err(|e| {
        crate::input_error(format!("{}: cannot read directory: {e}", dir.display()))
    })?;
    let mut stems = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| {
            crate::input_error(format!("{}: cannot read directory: {e}", dir.display()))
        })?;
        let name = entry.file_name();
        if let Some(stem) = name.to_str().and_then(|n| n.strip_suffix(".truth.json")) {
            stems.push(stem.to_string());
        }
    }
    if stems.is_empty() {
        return Err(crate::input_error(format!(
            "{}: no STEM.truth.json files",
            dir.display()
        )));
    }
    stems.sort();
    Ok(stems)
}

/// Reads a detection JSON file (our schema) and checks that its edges name its nodes.
pub fn load_detection(path: &Path) -> anyhow::Result<Detection> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| crate::input_error(format!("{}: cannot read: {e}", path.display())))?;
    let detection: Detection = serde_json::from_str(&text)
        .map_err(|e| crate::input_error(format!("{}: bad detection file: {e}", path.display())))?;
    let ids: HashSet<u32> = detection.nodes.iter().map(|n| n.id).collect();
    if ids.len() != detection.nodes.len() {
        return Err(crate::input_error(format!(
            "{}: bad detection file: node ids are not unique",
            path.display()
        )));
    }
    if let Some(e) = detection
        .edges
        .iter()
        .find(|e| !ids.contains(&e.a) || !ids.contains(&e.b))
    {
        return Err(crate::input_error(format!(
            "{}: bad detection file: edge {}-{} names a node that is not listed",
            path.display(),
            e.a,
            e.b
        )));
    }
    Ok(detection)
}

/// The report as an aligned text table, one row per image and a total.
pub fn table(report: &Report) -> String {
    let emits_edges = report.total.metrics.edge_precision.is_some();
    let mut out = format!("source: {}\n", report.source);
    let mut header = format!(
        "{:<20} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6}",
        "image", "node_P", "node_R", "F1", "rms", "p95", "radial"
    );
    if emits_edges {
        header += &format!(" {:>6} {:>6}", "edge_P", "edge_R");
    }
    header += &format!(" {:>8} {:>10}", "coverage", "false_line");
    let has_mm = report.total.metrics.node_rms_mm.is_some();
    if has_mm {
        header += &format!(" {:>7} {:>7}", "rms_mm", "max_mm");
    }
    header += "\n";
    out += &header;
    let cell = |v: Option<f64>, width: usize| match v {
        Some(v) => format!("{v:>width$.3}"),
        None => format!("{:>width$}", "-"),
    };
    for row in report.images.iter().chain(std::iter::once(&report.total)) {
        let m = &row.metrics;
        out += &format!(
            "{:<20} {} {} {} {} {} {}",
            row.stem,
            cell(m.node_precision, 6),
            cell(m.node_recall, 6),
            cell(m.node_f1, 6),
            cell(m.node_rms_px, 6),
            cell(m.node_p95_px, 6),
            cell(m.node_radial_px, 6)
        );
        if emits_edges {
            out += &format!(" {} {}", cell(m.edge_precision, 6), cell(m.edge_recall, 6));
        }
        out += &format!(
            " {} {}",
            cell(m.wall_coverage, 8),
            cell(m.false_line_rate, 10)
        );
        if has_mm {
            out += &format!(" {} {}", cell(m.node_rms_mm, 7), cell(m.node_worst_mm, 7));
        }
        out += "\n";
    }
    out
}
