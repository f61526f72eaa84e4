//! `honeycombd bench`: time per frame of each recipe stage and of whole recipes, on one
//! thread, as median and p95 over many runs, and the process's peak RSS. Figures are printed,
//! never asserted: run it from a release build.

use crate::config::Config;
use crate::recipe::Trace;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Frames to time (PNG/JPEG/PGM).
    #[arg(required = true)]
    pub frames: Vec<PathBuf>,
    /// Recipes to time, in order.
    #[arg(long = "recipe", default_values = ["paper", "graph"])]
    pub recipes: Vec<String>,
    /// Timed runs per frame and recipe (after two untimed warm-up runs).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..))]
    pub runs: u32,
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print one JSON object per frame and recipe instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Median and 95th percentile (nearest rank) of a stage's times.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    pub median: f64,
    pub p95: f64,
}

impl Spread {
    /// The spread of `values` (sorted in place); `None` when empty.
    pub fn of(values: &mut [f64]) -> Option<Spread> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let n = values.len();
        let median = if n % 2 == 1 {
            values[n / 2]
        } else {
            (values[n / 2 - 1] + values[n / 2]) / 2.0
        };
        let rank = (0.95 * n as f64).ceil() as usize;
        Some(Spread {
            median,
            p95: values[rank.max(1) - 1],
        })
    }
}

/// One frame timed with one recipe.
#[derive(Debug, Serialize)]
pub struct FrameTiming {
    pub frame: String,
    pub recipe: String,
    pub width: u32,
    pub height: u32,
    pub runs: u32,
    pub segments: usize,
    pub nodes: usize,
    pub edges: usize,
    /// Per stage in recipe order (the recipe's own timings), then `total`: the whole
    /// `detect` call as the caller sees it.
    pub stages_ms: Vec<(String, Spread)>,
}

/// Times `recipe` on `gray`: two warm-up runs, then `runs` timed ones.
pub fn time_recipe(
    detector: &mut dyn crate::recipe::Detect,
    gray: &image::GrayImage,
    runs: u32,
) -> (crate::detection::Detection, Vec<(String, Spread)>) {
    let mut trace = Trace::timings_only();
    for _ in 0..2 {
        trace.timings_ms.clear();
        detector.detect(gray, &mut trace);
    }
    let mut detection = crate::detection::Detection::default();
    let mut order: Vec<String> = Vec::new();
    let mut samples: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut totals = Vec::with_capacity(runs as usize);
    for _ in 0..runs {
        trace.timings_ms.clear();
        let started = Instant::now();
        detection = detector.detect(gray, &mut trace);
        totals.push(started.elapsed().as_secs_f64() * 1e3);
        // A stage that runs more than once per frame (one per branch) is summed per run.
        let mut this_run: BTreeMap<&str, f64> = BTreeMap::new();
        for (stage, ms) in &trace.timings_ms {
            if !order.contains(stage) {
                order.push(stage.clone());
            }
            *this_run.entry(stage).or_default() += ms;
        }
        for (stage, ms) in this_run {
            samples.entry(stage.to_string()).or_default().push(ms);
        }
    }
    let mut stages: Vec<(String, Spread)> = order
        .into_iter()
        .filter_map(|stage| {
            let spread = Spread::of(samples.get_mut(&stage)?)?;
            Some((stage, spread))
        })
        .collect();
    if let Some(total) = Spread::of(&mut totals) {
        stages.push(("total".into(), total));
    }
    (detection, stages)
}

/// Peak resident set size of this process, kB (`VmHWM` in /proc/self/status).
pub fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if cfg!(debug_assertions) {
        eprintln!("honeycombd bench: this is a debug build; figures mean little (use --release)");
    }
    let config = Config::load_or_default(args.config.as_ref())?;
    let mut detectors = Vec::new();
    for name in &args.recipes {
        detectors.push((
            name.clone(),
            crate::recipe::detector(&config.recipe, Some(name))?,
        ));
    }
    let mut frames = Vec::new();
    for path in &args.frames {
        frames.push((path.display().to_string(), super::eval::read_gray(path)?));
    }
    for (frame, gray) in &frames {
        for (recipe, detector) in &mut detectors {
            let (detection, stages_ms) = time_recipe(detector.as_mut(), gray, args.runs);
            let timing = FrameTiming {
                frame: frame.clone(),
                recipe: recipe.clone(),
                width: gray.width(),
                height: gray.height(),
                runs: args.runs,
                segments: detection.segments.len(),
                nodes: detection.nodes.len(),
                edges: detection.edges.len(),
                stages_ms,
            };
            if args.json {
                println!("{}", json_line(&timing));
            } else {
                print!("{}", table(&timing));
            }
        }
    }
    match peak_rss_kb() {
        Some(kb) if !args.json => println!("peak RSS: {:.1} MB", kb as f64 / 1024.0),
        Some(kb) => println!("{{\"peak_rss_kb\":{kb}}}"),
        None => {}
    }
    Ok(())
}

/// The timing as one JSON object, stages as an object in recipe order.
fn json_line(t: &FrameTiming) -> String {
    let mut stages = serde_json::Map::new();
    for (stage, spread) in &t.stages_ms {
        stages.insert(
            stage.clone(),
            serde_json::to_value(spread).expect("plain numbers"),
        );
    }
    let mut value = serde_json::to_value(t).expect("plain data");
    value["stages_ms"] = serde_json::Value::Object(stages);
    value.to_string()
}

fn table(t: &FrameTiming) -> String {
    let mut out = format!(
        "{} ({}x{}) recipe {}: {} runs, {} segments, {} nodes, {} edges\n",
        t.frame, t.width, t.height, t.recipe, t.runs, t.segments, t.nodes, t.edges
    );
    out += &format!("  {:<24} {:>10} {:>10}\n", "stage", "median ms", "p95 ms");
    for (stage, s) in &t.stages_ms {
        out += &format!("  {:<24} {:>10.3} {:>10.3}\n", stage, s.median, s.p95);
    }
    out
}
