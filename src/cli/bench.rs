//! `honeycombd bench`: time per frame of each recipe stage and of whole recipes, on one
//! thread, as median and p95 over many runs; then the daemon's [`crate::daemon::pipeline`] replaying
//! each frame as a recording in camera formats (YUYV and MJPEG, so decoding is in the path)
//! with 1 and N workers: frames/s, drops, capture-to-sink latency, CPU per frame and resident
//! memory sampled during the run; and an overhead run that detects nothing, which leaves the
//! pipeline's own cost. Figures are printed, never asserted: run it from a release build.

use crate::daemon::config::Config;
use crate::daemon::pipeline::Pipeline;
use crate::recipe::{Detect, Trace};
use crate::sink::stats::Stats;
use crate::source::frame::{PixelFormat, RawFrame};
use crate::source::{Next, Source, SourceCounters};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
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
    /// Frames replayed through the pipeline per frame size, camera format and worker count
    /// (0 skips the pipeline). `--pipeline-frames 100000` is the long run that shows whether
    /// resident memory grows.
    #[arg(long, default_value_t = 300)]
    pub pipeline_frames: u64,
    /// Rate at which the replay offers frames, frames/s, like a camera; 0 offers them as fast
    /// as the workers take them (throughput, nothing dropped).
    #[arg(long, default_value_t = 60.0)]
    pub pipeline_fps: f64,
    /// Worker counts to replay with.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 2])]
    pub workers: Vec<usize>,
    /// Camera pixel formats the replayed recordings are stored in (decoding is in the path).
    #[arg(long, value_delimiter = ',', default_values = ["YUYV", "MJPEG"], value_parser = parse_format)]
    pub pipeline_formats: Vec<PixelFormat>,
    /// Frames of the overhead run per size and format: one worker that detects nothing, so
    /// what is left is reading, decoding, copies and channel hops (0 skips it).
    #[arg(long, default_value_t = 300)]
    pub overhead_frames: u64,
    /// Only the pipeline runs, no per-stage timing: the process then holds little besides
    /// the pipeline, so its memory figures are close to the daemon's.
    #[arg(long)]
    pub pipeline_only: bool,
    /// Config file; its `recipe.name` (default `graph`) runs in the pipeline.
    #[command(flatten)]
    pub config: super::ConfigArg,
    /// Print one JSON object per frame and recipe instead of a table.
    #[arg(long)]
    pub json: bool,
}

fn parse_format(name: &str) -> Result<PixelFormat, String> {
    PixelFormat::from_name(name)
        .ok_or_else(|| format!("`{name}` is not one of GREY, YUYV, MJPEG, RGB24"))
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
) -> (crate::recipe::detection::Detection, Vec<(String, Spread)>) {
    let mut trace = Trace::timings_only();
    for _ in 0..2 {
        trace.timings_ms.clear();
        detector.detect(gray, &mut trace);
    }
    let mut detection = crate::recipe::detection::Detection::default();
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

/// A kB figure of /proc/self/status, such as `VmRSS:` or `VmHWM:`.
fn status_kb(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Peak resident set size of this process, kB (`VmHWM`).
pub fn peak_rss_kb() -> Option<u64> {
    status_kb("VmHWM:")
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if cfg!(debug_assertions) {
        eprintln!("honeycombd bench: this is a debug build; figures mean little (use --release)");
    }
    let config = args.config.load()?;
    if !(args.pipeline_fps >= 0.0 && args.pipeline_fps.is_finite()) {
        return Err(crate::input_error(format!(
            "--pipeline-fps {}: must be a rate of 0 (as fast as possible) or more",
            args.pipeline_fps
        )));
    }
    let mut frames = Vec::new();
    for path in &args.frames {
        frames.push((
            path.display().to_string(),
            super::read_image(path, &config)?,
        ));
    }
    if frames.is_empty() {
        for preset in SYNTH_PRESETS {
            let (gray, _) = crate::tools::synth::render(preset, 1)?;
            frames.push((format!("synth:{preset}:1"), gray));
        }
    }
    if !args.pipeline_only {
        let mut detectors = Vec::new();
        for name in &args.recipes {
            detectors.push((
                name.clone(),
                crate::recipe::detector(&config.recipe, Some(name))?,
            ));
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
    }
    if args.pipeline_frames > 0 {
        // Each frame becomes a one-frame recording per camera format, so the replay reads
        // the camera's bytes from a file and decodes them, as a live frame would be.
        let scratch = tempfile_dir()?;
        let mut recordings = Vec::new();
        for (frame, gray) in &frames {
            for &format in &args.pipeline_formats {
                let dir = scratch.join(format!("{}-{}", recordings.len(), format.name()));
                let bytes = write_recording(&dir, gray, format)?;
                recordings.push(Recorded {
                    frame: frame.clone(),
                    width: gray.width(),
                    height: gray.height(),
                    format,
                    dir,
                    bytes,
                });
            }
        }
        drop(frames);
        let fps = (args.pipeline_fps > 0.0).then_some(args.pipeline_fps);
        let runs = args
            .workers
            .iter()
            .map(|&w| (Some(w), args.pipeline_frames))
            .chain((args.overhead_frames > 0).then_some((None, args.overhead_frames)));
        let runs: Vec<(Option<usize>, u64)> = runs.collect();
        for rec in &recordings {
            for &(workers, count) in &runs {
                let run = replay_recording(&config, &rec.dir, workers, count, fps)?;
                let line = PipelineFigures {
                    frame: rec.frame.clone(),
                    width: rec.width,
                    height: rec.height,
                    format: rec.format.name(),
                    recipe: match workers {
                        Some(_) => config.recipe.name.clone(),
                        None => "none".into(),
                    },
                    offered_fps: args.pipeline_fps,
                    workers: workers.unwrap_or(1),
                    frames_in: run.stats.frames_in,
                    frames_out: run.stats.frames_out,
                    dropped: run.stats.dropped,
                    bad: run.stats.bad,
                    fps_out: run.stats.frames_out as f64 / run.seconds,
                    capture_to_sink_p50_ms: run.stats.capture_to_sink_ms.p50,
                    capture_to_sink_p99_ms: run.stats.capture_to_sink_ms.p99,
                    decode_p50_ms: run.stats.decode_ms.p50,
                    frame_bytes: rec.bytes,
                    cpu_ms_per_result: run.cpu_seconds * 1e3 / run.stats.frames_out.max(1) as f64,
                    rss_kb: run.rss,
                };
                if args.json {
                    println!("{}", serde_json::to_string(&line)?);
                } else {
                    println!("{}", line.text());
                }
            }
        }
        let _ = std::fs::remove_dir_all(&scratch);
    }
    match peak_rss_kb() {
        Some(kb) if !args.json => println!(
            "peak RSS of the bench process: {:.1} MB",
            kb as f64 / 1024.0
        ),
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
    pub width: u32,
    pub height: u32,
    /// The camera pixel format the frames were recorded in.
    pub format: &'static str,
    /// `none` for the overhead run: decode, copies and channel hops without detection.
    pub recipe: String,
    /// Frames/s the replay offered, as a camera would; 0 means as fast as the workers take them.
    pub offered_fps: f64,
    pub workers: usize,
    pub frames_in: u64,
    pub frames_out: u64,
    pub dropped: u64,
    pub bad: u64,
    /// Results delivered per second of the whole run.
    pub fps_out: f64,
    pub capture_to_sink_p50_ms: f64,
    pub capture_to_sink_p99_ms: f64,
    pub decode_p50_ms: f64,
    /// Bytes of one recorded frame (MJPEG: compressed), what reading and decoding work on.
    pub frame_bytes: u64,
    /// CPU time (every thread, user + system) per result delivered: reading the frame file,
    /// decoding, detection, channel hops, ordering (and reading frames that were dropped).
    pub cpu_ms_per_result: f64,
    pub rss_kb: RssFigures,
}

impl PipelineFigures {
    fn text(&self) -> String {
        let offered = if self.offered_fps > 0.0 {
            format!("offered {:.0} frames/s", self.offered_fps)
        } else {
            "as fast as possible".to_string()
        };
        let mb = |kb: u64| kb as f64 / 1024.0;
        format!(
            "pipeline {} {}x{} {} ({} kB/frame) recipe {}, workers {}, {offered}: {} in, {} out, {} dropped, {} bad, {:.1} frames/s out, capture-to-sink p50 {:.1} ms p99 {:.1} ms, decode p50 {:.2} ms, CPU {:.2} ms/result; RSS {:.1} MB after warm-up, {:.1} MB at the end (growth {:+.1} MB), peak {:.1} MB",
            self.frame,
            self.width,
            self.height,
            self.format,
            self.frame_bytes / 1024,
            self.recipe,
            self.workers,
            self.frames_in,
            self.frames_out,
            self.dropped,
            self.bad,
            self.fps_out,
            self.capture_to_sink_p50_ms,
            self.capture_to_sink_p99_ms,
            self.decode_p50_ms,
            self.cpu_ms_per_result,
            mb(self.rss_kb.after_warm_up),
            mb(self.rss_kb.end),
            mb(self.rss_kb.end) - mb(self.rss_kb.after_warm_up),
            mb(self.rss_kb.peak),
        )
    }
}

/// Resident memory during one replay, kB, sampled every 100 ms. Windows are compared by
/// their largest sample, which the dips of frames in flight and of the final teardown do not
/// hide: growth is `end - after_warm_up`.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct RssFigures {
    /// The second tenth of the run, once buffers, thread stacks and allocator arenas exist.
    pub after_warm_up: u64,
    /// The last fifth of the run.
    pub end: u64,
    /// The kernel's peak resident set (VmHWM, reset before the run), or the largest sample
    /// when that cannot be reset.
    pub peak: u64,
}

/// A replay's final statistics, duration, CPU time and memory.
pub struct Replay {
    pub stats: Stats,
    pub seconds: f64,
    pub cpu_seconds: f64,
    pub rss: RssFigures,
}

/// A fresh directory under the system's temporary folder.
fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("honeycombd-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|e| anyhow::anyhow!("{}: cannot create: {e}", dir.display()))?;
    Ok(dir)
}

/// A frame of the bench stored as a one-frame recording in one camera format.
struct Recorded {
    frame: String,
    width: u32,
    height: u32,
    format: PixelFormat,
    dir: PathBuf,
    /// Bytes of the stored frame.
    bytes: u64,
}

/// A one-frame recording of `gray` encoded as a camera sending `format` would; returns the
/// frame's size in bytes.
fn write_recording(
    dir: &Path,
    gray: &image::GrayImage,
    format: PixelFormat,
) -> anyhow::Result<u64> {
    let mut writer = crate::source::recording::Writer::create(dir)?;
    let frame = RawFrame {
        seq: 0,
        timestamp_us: 0,
        format,
        width: gray.width(),
        height: gray.height(),
        data: crate::source::frame::encode(gray, format),
    };
    writer.write(&frame, None)?;
    writer.finish()?;
    Ok(frame.data.len() as u64)
}

/// Resident set size of this process now, kB (`VmRSS`).
fn rss_kb() -> u64 {
    status_kb("VmRSS:").unwrap_or(0)
}

/// The largest of the samples from fraction `from` to `to` of the run (at least one sample).
fn window_max(samples: &[u64], from: f64, to: f64) -> u64 {
    let n = samples.len();
    let start = ((n as f64 * from) as usize).min(n.saturating_sub(1));
    let end = ((n as f64 * to).ceil() as usize).clamp(start + 1, n.max(1));
    samples
        .get(start..end)
        .and_then(|w| w.iter().max())
        .copied()
        .unwrap_or(0)
}

/// User + system CPU time of the whole process so far, seconds.
fn cpu_seconds() -> f64 {
    // SAFETY: getrusage writes one rusage struct, which is plain data.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// Runs the daemon's pipeline, with no sinks, on `frames` frames of the looped recording in
/// `dir`: offered at `fps` like a camera (dropping what the workers cannot take), or as fast
/// as the workers take them when `fps` is `None`. `workers: None` runs one worker with no
/// detection at all, which leaves the pipeline's own cost per frame.
pub fn replay_recording(
    config: &Config,
    dir: &Path,
    workers: Option<usize>,
    frames: u64,
    fps: Option<f64>,
) -> anyhow::Result<Replay> {
    let recipe = config.recipe.clone();
    let mut pipeline_config = config.pipeline.clone();
    pipeline_config.workers = workers.unwrap_or(1);
    // One interval for the whole run, so the final latency figures cover all of it.
    pipeline_config.stats_interval_s = 0.0;
    let make_detector: Box<dyn Fn() -> anyhow::Result<Box<dyn Detect>> + Send + Sync> =
        match workers {
            Some(_) => Box::new(move || crate::recipe::detector(&recipe, None)),
            None => Box::new(|| Ok(Box::new(NoDetection) as Box<dyn Detect>)),
        };
    let pipeline = Pipeline {
        config: pipeline_config,
        make_detector,
        sinks: Vec::new(),
        observer: Box::new(()),
        hooks: Default::default(),
        map: crate::map::BlockMap::new(&config.map, config.mapping()?),
    };
    let replay = crate::source::recording::Replay::open(
        dir,
        crate::source::recording::ReplayOptions {
            realtime: false,
            looping: true,
            max_frame_pixels: config.pipeline.max_frame_pixels,
        },
    )?;
    let source = Paced {
        replay,
        left: frames,
        period: fps.map(|f| Duration::from_secs_f64(1.0 / f)),
        due: Instant::now(),
    };
    // Memory freed by earlier runs goes back to the system first, so this run's figures are
    // its own. SAFETY: malloc_trim only releases free heap pages.
    #[cfg(target_env = "gnu")]
    unsafe {
        libc::malloc_trim(0);
    }
    // The kernel's peak (VmHWM) restarts from the current RSS, so after the run it is this
    // run's peak, spikes between two samples included.
    let hwm_reset = std::fs::write("/proc/self/clear_refs", "5").is_ok();
    // Memory is sampled on a thread of its own while the pipeline runs.
    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let done = done.clone();
        std::thread::spawn(move || {
            let mut samples = vec![rss_kb()];
            while !done.load(Ordering::Relaxed) {
                samples.push(rss_kb());
                std::thread::sleep(Duration::from_millis(100));
            }
            samples
        })
    };
    let (started, cpu_start) = (Instant::now(), cpu_seconds());
    let result = pipeline.run(Box::new(source), Arc::new(AtomicBool::new(false)));
    let (seconds, cpu) = (started.elapsed().as_secs_f64(), cpu_seconds() - cpu_start);
    done.store(true, Ordering::Relaxed);
    let samples = sampler
        .join()
        .map_err(|_| anyhow::anyhow!("the RSS sampler panicked"))?;
    Ok(Replay {
        stats: result?,
        seconds,
        cpu_seconds: cpu,
        rss: RssFigures {
            after_warm_up: window_max(&samples, 0.1, 0.2),
            end: window_max(&samples, 0.8, 1.0),
            peak: samples
                .iter()
                .copied()
                .chain(peak_rss_kb().filter(|_| hwm_reset))
                .max()
                .unwrap_or(0),
        },
    })
}

/// The detector of the overhead run: finds nothing, costs nothing.
struct NoDetection;

impl Detect for NoDetection {
    fn detect(
        &mut self,
        gray: &image::GrayImage,
        _trace: &mut Trace,
    ) -> crate::recipe::detection::Detection {
        crate::recipe::detection::Detection {
            width: gray.width(),
            height: gray.height(),
            ..Default::default()
        }
    }
}

/// A looped recording cut to a number of frames and, optionally, offered at a fixed rate like
/// a camera: then it is live, and the pipeline drops what the workers cannot take.
struct Paced {
    replay: crate::source::recording::Replay,
    left: u64,
    period: Option<Duration>,
    due: Instant,
}

impl Source for Paced {
    fn next(&mut self) -> anyhow::Result<Next> {
        if self.left == 0 {
            return Ok(Next::End);
        }
        if let Some(period) = self.period {
            let now = Instant::now();
            if self.due > now {
                std::thread::sleep(self.due - now);
            }
            self.due += period;
        }
        let next = self.replay.next()?;
        if matches!(next, Next::Frame(_) | Next::Bad { .. }) {
            self.left -= 1;
        }
        Ok(next)
    }

    fn state(&self) -> crate::source::SourceState {
        crate::source::SourceState::Replay
    }

    fn counters(&self) -> SourceCounters {
        self.replay.counters()
    }

    fn is_live(&self) -> bool {
        self.period.is_some()
    }
}
