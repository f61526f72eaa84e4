//! `honeycombd bench`: time per frame of each recipe stage and of whole recipes, on one
//! thread, as median and p95 over many runs; then frames/s, drops and capture-to-sink latency
//! of the daemon's [`crate::pipeline`] replaying the largest frame at camera rate with 1 and N
//! workers; and the process's peak RSS. Figures are printed, never asserted: run it from a
//! release build.

use crate::config::Config;
use crate::frame::{PixelFormat, RawFrame};
use crate::pipeline::{Pipeline, Stats};
use crate::recipe::Trace;
use crate::source::{Next, Source, SourceCounters};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Frames to time (PNG/JPEG/PGM); default: synthetic `paper` 1280x960 and `hd`
    /// 1920x1080 frames from `honeycombd synth`.
    pub frames: Vec<PathBuf>,
    /// Recipes to time, in order.
    #[arg(long = "recipe", default_values = ["paper", "graph"])]
    pub recipes: Vec<String>,
    /// Timed runs per frame and recipe (after two untimed warm-up runs).
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..))]
    pub runs: u32,
    /// Frames replayed through the pipeline per worker count (0 skips the pipeline).
    #[arg(long, default_value_t = 600)]
    pub pipeline_frames: u64,
    /// Rate at which the replay offers frames, frames/s, like a camera.
    #[arg(long, default_value_t = 60.0)]
    pub pipeline_fps: f64,
    /// Worker counts to replay with.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 2])]
    pub workers: Vec<usize>,
    /// Config file; its `recipe.name` (default `graph`) runs in the pipeline.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print one JSON object per frame and recipe instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Synthetic frames timed when none are given: 1280x960 and 1920x1080.
pub const SYNTH_PRESETS: [&str; 2] = ["paper", "hd"];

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
    if frames.is_empty() {
        for preset in SYNTH_PRESETS {
            let (gray, _) = crate::synth::render(preset, 1)?;
            frames.push((format!("synth:{preset}:1"), gray));
        }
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
    let largest = frames
        .iter()
        .max_by_key(|(_, g)| g.width() as u64 * g.height() as u64);
    if let (Some((frame, gray)), true) = (largest, args.pipeline_frames > 0) {
        if !(args.pipeline_fps > 0.0 && args.pipeline_fps.is_finite()) {
            return Err(crate::input_error(format!(
                "--pipeline-fps {}: must be a positive rate",
                args.pipeline_fps
            )));
        }
        for &workers in &args.workers {
            let replay = replay(
                &config,
                gray,
                workers,
                args.pipeline_frames,
                args.pipeline_fps,
            )?;
            let line = PipelineFigures {
                frame: frame.clone(),
                recipe: config.recipe.name.clone(),
                offered_fps: args.pipeline_fps,
                workers,
                frames_in: replay.stats.frames_in,
                frames_out: replay.stats.frames_out,
                dropped: replay.stats.dropped,
                fps_out: replay.stats.frames_out as f64 / replay.seconds,
                capture_to_sink_p50_ms: replay.stats.capture_to_sink_ms.p50,
                capture_to_sink_p99_ms: replay.stats.capture_to_sink_ms.p99,
                peak_rss_kb: peak_rss_kb(),
            };
            if args.json {
                println!("{}", serde_json::to_string(&line)?);
            } else {
                println!(
                    "pipeline {} ({}) recipe {}, {} workers, offered {:.0} frames/s: {} in, {} out, {} dropped, {:.1} frames/s out, capture-to-sink p50 {:.1} ms p99 {:.1} ms",
                    line.frame,
                    format_args!("{}x{}", gray.width(), gray.height()),
                    line.recipe,
                    workers,
                    line.offered_fps,
                    line.frames_in,
                    line.frames_out,
                    line.dropped,
                    line.fps_out,
                    line.capture_to_sink_p50_ms,
                    line.capture_to_sink_p99_ms
                );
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

/// One pipeline replay's figures.
#[derive(Debug, Serialize)]
pub struct PipelineFigures {
    pub frame: String,
    pub recipe: String,
    pub offered_fps: f64,
    pub workers: usize,
    pub frames_in: u64,
    pub frames_out: u64,
    pub dropped: u64,
    /// Results delivered per second of the whole run.
    pub fps_out: f64,
    pub capture_to_sink_p50_ms: f64,
    pub capture_to_sink_p99_ms: f64,
    /// Peak RSS of the process after this replay.
    pub peak_rss_kb: Option<u64>,
}

/// A replay's final statistics and its duration.
pub struct Replay {
    pub stats: Stats,
    pub seconds: f64,
}

/// Runs the daemon's pipeline with `workers` workers and no sinks on `frames` copies of
/// `gray`, offered as GREY frames at `fps` like a camera would.
pub fn replay(
    config: &Config,
    gray: &image::GrayImage,
    workers: usize,
    frames: u64,
    fps: f64,
) -> anyhow::Result<Replay> {
    let recipe = config.recipe.clone();
    let mut pipeline_config = config.pipeline.clone();
    pipeline_config.workers = workers;
    // One interval for the whole run, so the final latency figures cover all of it.
    pipeline_config.stats_interval_s = 0.0;
    let pipeline = Pipeline {
        config: pipeline_config,
        make_detector: Box::new(move || crate::recipe::detector(&recipe, None)),
        sinks: Vec::new(),
        observer: Box::new(()),
        hooks: Default::default(),
    };
    let source = PacedSource {
        frame: RawFrame {
            seq: 0,
            timestamp_us: 0,
            format: PixelFormat::Grey,
            width: gray.width(),
            height: gray.height(),
            data: gray.as_raw().clone(),
        },
        left: frames,
        period: Duration::from_secs_f64(1.0 / fps),
        due: Instant::now(),
        started: Instant::now(),
    };
    let started = Instant::now();
    let stats = pipeline.run(Box::new(source), Arc::new(AtomicBool::new(false)))?;
    Ok(Replay {
        stats,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The same frame over and over at a fixed rate: a camera without the camera.
struct PacedSource {
    frame: RawFrame,
    left: u64,
    period: Duration,
    due: Instant,
    started: Instant,
}

impl Source for PacedSource {
    fn next(&mut self) -> anyhow::Result<Next> {
        if self.left == 0 {
            return Ok(Next::End);
        }
        let now = Instant::now();
        if self.due > now {
            std::thread::sleep(self.due - now);
        }
        self.due += self.period;
        self.left -= 1;
        let mut frame = self.frame.clone();
        self.frame.seq += 1;
        frame.timestamp_us = self.started.elapsed().as_micros() as u64;
        Ok(Next::Frame(frame))
    }

    fn state(&self) -> &'static str {
        "replay"
    }

    fn counters(&self) -> SourceCounters {
        SourceCounters::default()
    }
}
