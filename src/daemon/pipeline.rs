//! The thread pipeline: capture thread → bounded queue → detection workers → a stage that
//! restores frame order → sinks, with drop counting and per-stage latency statistics.
//!
//! The capture thread never blocks on the workers: when the queue is full it takes the oldest
//! waiting frame back out, counts it as dropped and tells the ordering stage, so the newest
//! frame always gets through and the ordering stage never waits for a frame that will not
//! come. Grey image buffers travel with the results and come back to the workers through a
//! small pool, so the steady state decodes into buffers that already exist.

use crate::map::{BlockMap, MapStatus};
use crate::recipe::{Detect, Trace};
use crate::sink::stats::{Percentiles, Stats};
use crate::sink::{FrameResult, Sink};
use crate::source::frame::{Decoder, RawFrame};
use crate::source::{Next, Source, SourceCounters, SourceState};
use crate::validate::{check_range, Invalid};
use crossbeam_channel::{bounded, unbounded, Receiver, Sender, TryRecvError, TrySendError};
use image::GrayImage;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

/// The `[pipeline]` section of the config.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PipelineConfig {
    /// Detection worker threads; 0 means one per core.
    pub workers: usize,
    /// Frames waiting for a worker before the oldest is dropped. One by default: the
    /// controller wants the newest frame, and each waiting 1920×1080 YUYV frame holds 4 MB
    /// and adds a frame time of latency.
    pub queue: usize,
    /// Seconds between statistics log lines (0 = never).
    pub stats_interval_s: f64,
    /// Frames (and image files) of more pixels are refused before they are decoded.
    pub max_frame_pixels: u64,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            workers: 0,
            queue: 1,
            stats_interval_s: 10.0,
            max_frame_pixels: crate::source::frame::DEFAULT_MAX_FRAME_PIXELS,
        }
    }
}

impl PipelineConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        check_range("workers", self.workers, 0, 256)?;
        check_range("queue", self.queue, 1, 64)?;
        check_range("stats_interval_s", self.stats_interval_s, 0.0, 86400.0)?;
        check_range("max_frame_pixels", self.max_frame_pixels, 1, 1_000_000_000)?;
        Ok(())
    }

    /// The number of worker threads to start.
    pub fn worker_count(&self) -> usize {
        if self.workers == 0 {
            thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            self.workers
        }
    }
}

/// Hooks that tests use to make a worker slow or the source stall, read from the environment
/// (`HONEYCOMBD_TEST_SLOW_WORKER_MS`, `HONEYCOMBD_TEST_STALL_AFTER_FRAMES`) so the real binary
/// can be tested end to end.
#[derive(Debug, Clone, Copy, Default)]
pub struct TestHooks {
    pub slow_worker: Option<Duration>,
    pub stall_after_frames: Option<u64>,
}

impl TestHooks {
    pub fn from_env() -> TestHooks {
        let number = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<u64>().ok());
        TestHooks {
            slow_worker: number("HONEYCOMBD_TEST_SLOW_WORKER_MS").map(Duration::from_millis),
            stall_after_frames: number("HONEYCOMBD_TEST_STALL_AFTER_FRAMES"),
        }
    }
}

/// Called by the ordering thread: after every delivered result (for the watchdog) and at
/// every statistics interval.
pub trait Observer: Send {
    fn result_delivered(&mut self) {}
    fn statistics(&mut self, _stats: &Stats) {}
}

/// No observer.
impl Observer for () {}

/// Everything one pipeline run needs.
pub struct Pipeline {
    pub config: PipelineConfig,
    /// Makes one detector per worker.
    pub make_detector: Box<dyn Fn() -> anyhow::Result<Box<dyn Detect>> + Send + Sync>,
    pub sinks: Vec<Box<dyn Sink>>,
    pub observer: Box<dyn Observer>,
    pub hooks: TestHooks,
    /// Every result goes through the block map, in frame order, before the sinks.
    pub map: BlockMap,
}

/// A frame on its way to a worker, numbered by the capture thread in the order taken.
struct Queued {
    order: u64,
    entered: Instant,
    frame: RawFrame,
}

/// What a worker (or the capture thread, for drops) tells the ordering stage.
enum Outcome {
    Done {
        order: u64,
        result: FrameResult,
        timing: Timing,
    },
    /// No result will come for this order number; `bad` (the frame's seq and why) says it
    /// was rejected, otherwise it was dropped.
    Gone {
        order: u64,
        bad: Option<(u64, String)>,
    },
}

impl Outcome {
    fn order(&self) -> u64 {
        match self {
            Outcome::Done { order, .. } | Outcome::Gone { order, .. } => *order,
        }
    }
}

/// When a frame entered the pipeline and how long a worker spent on it.
struct Timing {
    entered: Instant,
    queue_wait_ms: f64,
    decode_ms: f64,
    detect_ms: f64,
}

/// Counters the capture thread updates while the ordering thread reads them.
#[derive(Default)]
struct Shared {
    frames_in: AtomicU64,
    dropped: AtomicU64,
    bad: AtomicU64,
    source: Mutex<(SourceCounters, SourceState)>,
    rejections: Mutex<Rejections>,
}

impl Shared {
    /// Counts a rejected frame (from the source or the decoder) and logs it when it starts a
    /// run of rejections; the rest of the run is summarised by [`Rejections::summary`].
    fn reject(&self, seq: u64, reason: &str) {
        self.bad.fetch_add(1, Ordering::Relaxed);
        let mut r = self.rejections.lock().unwrap();
        if r.since_summary == 0 && !r.rejecting {
            log::warn!(
                "frame {seq} rejected: {reason} (further rejections are counted and summarised)"
            );
        } else {
            log::debug!("frame {seq} rejected: {reason}");
        }
        r.rejecting = true;
        r.since_summary += 1;
        r.last_reason.clear();
        r.last_reason.push_str(reason);
    }
}

/// The bad-frame log's state: a camera that sends corrupt frames may do so thirty times a
/// second, so the log gets one line when rejections start, one summary per interval while
/// they go on, and one line when they have stopped, never one line per frame. The counts
/// themselves are in [`Stats::bad`] for the statistics line, STATUS and the sinks.
#[derive(Default)]
struct Rejections {
    /// Some frame was rejected in this interval or the one before.
    rejecting: bool,
    since_summary: u64,
    last_reason: String,
}

impl Rejections {
    /// The interval's line, if there is one to say: how many were rejected and the last
    /// reason, or that rejections have stopped.
    fn summary(&mut self, seconds: f64, total: u64) -> Option<(log::Level, String)> {
        let line = match (self.rejecting, self.since_summary) {
            (false, _) => None,
            (true, 0) => {
                self.rejecting = false;
                Some((
                    log::Level::Info,
                    format!("no frame rejected in the last {seconds:.0} s ({total} in all)"),
                ))
            }
            (true, n) => Some((
                log::Level::Warn,
                format!(
                    "{n} frames rejected in the last {seconds:.0} s ({total} in all), the last: {}",
                    self.last_reason
                ),
            )),
        };
        self.since_summary = 0;
        line
    }
}

/// A ring of the last latencies of one stage: fixed size, so recording is allocation-free.
struct LatencyRing {
    values: Vec<f64>,
    next: usize,
    filled: bool,
    scratch: Vec<f64>,
}

impl LatencyRing {
    fn new(capacity: usize) -> LatencyRing {
        LatencyRing {
            values: vec![0.0; capacity],
            next: 0,
            filled: false,
            scratch: Vec::with_capacity(capacity),
        }
    }

    fn push(&mut self, value: f64) {
        self.values[self.next] = value;
        self.next = (self.next + 1) % self.values.len();
        self.filled |= self.next == 0;
    }

    fn percentiles(&mut self) -> Percentiles {
        let n = if self.filled {
            self.values.len()
        } else {
            self.next
        };
        if n == 0 {
            return Percentiles::default();
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(&self.values[..n]);
        self.scratch.sort_by(|a, b| a.total_cmp(b));
        let at = |q: f64| self.scratch[((n - 1) as f64 * q).round() as usize];
        Percentiles {
            p50: at(0.5),
            p99: at(0.99),
        }
    }
}

impl Pipeline {
    /// Runs until the source ends or `stop` is set, then finishes the frames in flight, flushes
    /// the sinks and returns the final figures.
    pub fn run(self, source: Box<dyn Source>, stop: Arc<AtomicBool>) -> anyhow::Result<Stats> {
        let Pipeline {
            config,
            make_detector,
            sinks,
            observer,
            hooks,
            map,
        } = self;
        let workers = config.worker_count();
        let (frame_tx, frame_rx) = bounded::<Queued>(config.queue);
        let (outcome_tx, outcome_rx) = unbounded::<Outcome>();
        let (pool_tx, pool_rx) = gray_pool(workers)?;
        let shared = Arc::new(Shared::default());
        let detectors = (0..workers)
            .map(|_| make_detector())
            .collect::<anyhow::Result<Vec<_>>>()?;

        let capture = {
            let (frame_rx, outcome_tx) = (frame_rx.clone(), outcome_tx.clone());
            let (shared, stop) = (shared.clone(), stop.clone());
            thread::Builder::new()
                .name("capture".into())
                .spawn(move || {
                    capture_loop(source, frame_tx, frame_rx, outcome_tx, shared, stop, hooks)
                })?
        };
        let worker_threads = spawn_workers(
            detectors,
            config.max_frame_pixels,
            &frame_rx,
            &outcome_tx,
            (&pool_tx, &pool_rx),
            hooks,
        )?;
        // Only the threads hold these now, so the outcome channel disconnects when they end.
        drop((frame_rx, outcome_tx, pool_rx));

        let mut stage = OrderingStage::new(&config, workers, sinks, observer, shared, pool_tx);
        stage.map = Some(map);
        stage.run(&outcome_rx);

        let capture_result = capture
            .join()
            .map_err(|_| anyhow::anyhow!("capture thread panicked"))?;
        for w in worker_threads {
            w.join()
                .map_err(|_| anyhow::anyhow!("detection worker panicked"))?;
        }
        stage.finish(capture_result)
    }
}

/// A fixed set of grey buffers circulates between workers and sinks, and a worker waits for
/// one before decoding. So a sink that blocks (a full pipe, a slow disk) stalls the workers,
/// the queue fills and capture drops frames: memory stays bounded.
fn gray_pool(workers: usize) -> anyhow::Result<(Sender<GrayImage>, Receiver<GrayImage>)> {
    let buffers = 2 * workers + 2;
    let (pool_tx, pool_rx) = bounded::<GrayImage>(buffers);
    for _ in 0..buffers {
        pool_tx.send(GrayImage::new(0, 0))?;
    }
    Ok((pool_tx, pool_rx))
}

fn spawn_workers(
    detectors: Vec<Box<dyn Detect>>,
    max_frame_pixels: u64,
    frame_rx: &Receiver<Queued>,
    outcome_tx: &Sender<Outcome>,
    (pool_tx, pool_rx): (&Sender<GrayImage>, &Receiver<GrayImage>),
    hooks: TestHooks,
) -> anyhow::Result<Vec<thread::JoinHandle<()>>> {
    let mut threads = Vec::with_capacity(detectors.len());
    for (i, mut detector) in detectors.into_iter().enumerate() {
        let (frame_rx, outcome_tx) = (frame_rx.clone(), outcome_tx.clone());
        let (pool_tx, pool_rx) = (pool_tx.clone(), pool_rx.clone());
        threads.push(
            thread::Builder::new()
                .name(format!("worker-{i}"))
                .spawn(move || {
                    let mut decoder = Decoder::with_max_pixels(max_frame_pixels);
                    // Take a buffer before a frame: while the sinks hold every buffer, frames
                    // stay in the queue, where capture can still drop the oldest.
                    while let Ok(gray) = pool_rx.recv() {
                        let Ok(queued) = frame_rx.recv() else { break };
                        let outcome =
                            work(&mut *detector, &mut decoder, queued, gray, &pool_tx, hooks);
                        if outcome_tx.send(outcome).is_err() {
                            break;
                        }
                    }
                })?,
        );
    }
    Ok(threads)
}

/// Puts the workers' outcomes back in capture order: an outcome that arrives before earlier
/// ones waits here until they have come.
#[derive(Default)]
struct Orderer {
    next: u64,
    waiting: BTreeMap<u64, Outcome>,
}

impl Orderer {
    fn insert(&mut self, outcome: Outcome) {
        self.waiting.insert(outcome.order(), outcome);
    }

    /// The next outcome in capture order, once it has arrived.
    fn pop(&mut self) -> Option<Outcome> {
        let outcome = self.waiting.remove(&self.next)?;
        self.next += 1;
        Some(outcome)
    }
}

/// A sink's failures. A side output that fails (a removed directory, a full disk) must not
/// stop detection or the serial link, nor fill the log at the frame rate: its first failure
/// is logged, the rest are counted, and it is tried again with every result, so it recovers
/// by itself once the cause is gone. The run's result reports what was not written.
#[derive(Default)]
struct SinkFailures {
    /// Results this sink failed on, in the whole run.
    count: u64,
    /// Whether the last attempt failed (so a recovery is logged once, too).
    failing: bool,
    first: Option<anyhow::Error>,
}

impl SinkFailures {
    fn record(&mut self, outcome: anyhow::Result<()>) {
        match outcome {
            Ok(()) if self.failing => {
                self.failing = false;
                log::info!(
                    "output works again ({} results not written so far)",
                    self.count
                );
            }
            Ok(()) => {}
            Err(e) => {
                self.count += 1;
                if !self.failing {
                    log::error!(
                        "{e:#} (detection goes on; the output is retried with every result and its failures are counted)"
                    );
                    self.failing = true;
                }
                self.first.get_or_insert(e);
            }
        }
    }
}

/// The pipeline's last stage, on the calling thread: [`Orderer`] restores frame order,
/// [`OrderingStage::deliver`] hands each result to the sinks, and the statistics and
/// rejection summaries go out at their intervals.
struct OrderingStage {
    orderer: Orderer,
    map: Option<BlockMap>,
    sinks: Vec<Box<dyn Sink>>,
    /// One per sink, in the same order.
    failures: Vec<SinkFailures>,
    observer: Box<dyn Observer>,
    shared: Arc<Shared>,
    /// Where delivered grey buffers go back to the workers.
    pool: Sender<GrayImage>,
    /// Queue wait, decode, detect and capture-to-sink latencies.
    rings: [LatencyRing; 4],
    stats: Stats,
    started: Instant,
    stats_interval: Option<Duration>,
    interval_start: Instant,
    /// frames_in and frames_out when the interval started, for its rates.
    at_interval: (u64, u64),
    rejection_interval: Duration,
    rejections_start: Instant,
}

impl OrderingStage {
    fn new(
        config: &PipelineConfig,
        workers: usize,
        sinks: Vec<Box<dyn Sink>>,
        observer: Box<dyn Observer>,
        shared: Arc<Shared>,
        pool: Sender<GrayImage>,
    ) -> OrderingStage {
        let stats_interval = (config.stats_interval_s > 0.0)
            .then(|| Duration::from_secs_f64(config.stats_interval_s));
        OrderingStage {
            orderer: Orderer::default(),
            map: None,
            failures: sinks.iter().map(|_| SinkFailures::default()).collect(),
            sinks,
            observer,
            shared,
            pool,
            rings: [(); 4].map(|_| LatencyRing::new(1024)),
            stats: Stats {
                workers,
                ..Stats::default()
            },
            started: Instant::now(),
            stats_interval,
            interval_start: Instant::now(),
            at_interval: (0, 0),
            // Rejections are summarised at the statistics interval, or every 10 s when there
            // are no statistics lines, so they are never silent.
            rejection_interval: stats_interval.unwrap_or(Duration::from_secs(10)),
            rejections_start: Instant::now(),
        }
    }

    /// Takes outcomes until every worker and the capture thread have ended.
    fn run(&mut self, outcomes: &Receiver<Outcome>) {
        loop {
            let timeout = self
                .stats_interval
                .map(|i| i.saturating_sub(self.interval_start.elapsed()))
                .unwrap_or(Duration::from_millis(500));
            match outcomes.recv_timeout(timeout) {
                Ok(outcome) => {
                    self.orderer.insert(outcome);
                    while let Some(outcome) = self.orderer.pop() {
                        self.take(outcome);
                    }
                }
                Err(crossbeam_channel::RecvTimeoutError::Timeout) => {}
                Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
            }
            self.report_if_due();
        }
    }

    /// One outcome in frame order: a rejection is counted, a result delivered.
    fn take(&mut self, outcome: Outcome) {
        match outcome {
            Outcome::Gone {
                bad: Some((seq, reason)),
                ..
            } => self.shared.reject(seq, &reason),
            Outcome::Gone { bad: None, .. } => {}
            Outcome::Done { result, timing, .. } => self.deliver(result, timing),
        }
    }

    /// The hand-off to the sinks: every result, in frame order, goes to each sink here; then
    /// the watchdog hears of it and its grey buffer goes back to the workers.
    fn deliver(&mut self, mut result: FrameResult, timing: Timing) {
        result.latency_ms = timing.entered.elapsed().as_secs_f64() * 1e3;
        self.rings[0].push(timing.queue_wait_ms);
        self.rings[1].push(timing.decode_ms);
        self.rings[2].push(timing.detect_ms);
        self.rings[3].push(result.latency_ms);
        if let Some(map) = &mut self.map {
            let seen = map.observe(&result.detection);
            match seen.status {
                MapStatus::LowConfidence => {
                    self.stats.low_confidence += 1;
                    log::debug!(
                        "frame {} low confidence {:.2} ({:?}): left out of the map",
                        result.seq,
                        seen.confidence.value,
                        seen.confidence
                    );
                }
                MapStatus::FarFromMap => {
                    self.stats.far_from_map += 1;
                    log::debug!(
                        "frame {} far from map {}",
                        result.seq,
                        map.snapshot().map_id
                    );
                }
                MapStatus::NewMap => log::info!(
                    "new map {} (a new block, or the block moved)",
                    map.snapshot().map_id
                ),
                MapStatus::Fused => {}
            }
            let snapshot = map.snapshot();
            (self.stats.map_id, self.stats.map_version) = (snapshot.map_id, snapshot.version);
            self.stats.map_nodes = snapshot.nodes.len();
            result.confidence = seen.confidence.value;
            result.map_status = seen.status;
            result.map_update = seen.update;
            result.map = snapshot.clone();
        }
        for (sink, failures) in self.sinks.iter_mut().zip(&mut self.failures) {
            failures.record(sink.accept(&result));
        }
        self.stats.frames_out += 1;
        self.observer.result_delivered();
        let gray = std::mem::replace(&mut result.gray, GrayImage::new(0, 0));
        let _ = self.pool.try_send(gray);
    }

    /// The statistics line and the rejection summary, when their intervals are over.
    fn report_if_due(&mut self) {
        if let Some(interval) = self.stats_interval {
            if self.interval_start.elapsed() >= interval {
                self.refresh(self.interval_start, self.at_interval);
                log::info!("{}", self.stats.summary());
                for sink in self.sinks.iter_mut() {
                    sink.statistics(&self.stats);
                }
                self.observer.statistics(&self.stats);
                self.interval_start = Instant::now();
                self.at_interval = (self.stats.frames_in, self.stats.frames_out);
            }
        }
        if self.rejections_start.elapsed() >= self.rejection_interval {
            self.summarise_rejections();
            self.rejections_start = Instant::now();
        }
    }

    fn summarise_rejections(&self) {
        let total = self.shared.bad.load(Ordering::Relaxed);
        let since = self.rejections_start.elapsed().as_secs_f64();
        let line = self.shared.rejections.lock().unwrap().summary(since, total);
        if let Some((level, line)) = line {
            log::log!(level, "{line}");
        }
    }

    /// Updates the figures: counts from the capture thread, rates since `since` counted from
    /// `base` (frames in, frames out), latency percentiles.
    fn refresh(&mut self, since: Instant, base: (u64, u64)) {
        let shared = &self.shared;
        let stats = &mut self.stats;
        let (counters, state) = *shared.source.lock().unwrap();
        stats.frames_in = shared.frames_in.load(Ordering::Relaxed);
        stats.dropped = shared.dropped.load(Ordering::Relaxed);
        stats.bad = shared.bad.load(Ordering::Relaxed);
        stats.unwritten = self.failures.iter().map(|f| f.count).sum();
        stats.source = counters;
        stats.source_state = state;
        let seconds = since.elapsed().as_secs_f64().max(1e-9);
        stats.fps_in = (stats.frames_in - base.0) as f64 / seconds;
        stats.fps_out = (stats.frames_out - base.1) as f64 / seconds;
        stats.queue_wait_ms = self.rings[0].percentiles();
        stats.decode_ms = self.rings[1].percentiles();
        stats.detect_ms = self.rings[2].percentiles();
        stats.capture_to_sink_ms = self.rings[3].percentiles();
    }

    /// After the threads have ended: the last rejection summary, the final figures (rates
    /// over the whole run) to every sink, the sinks flushed.
    fn finish(mut self, capture_result: anyhow::Result<()>) -> anyhow::Result<Stats> {
        if self.shared.rejections.lock().unwrap().since_summary > 0 {
            self.summarise_rejections();
        }
        self.refresh(self.started, (0, 0));
        let mut first_error = None;
        for (sink, failures) in self.sinks.iter_mut().zip(&mut self.failures) {
            sink.statistics(&self.stats);
            let finished = sink.finish();
            if let Some(e) = failures.first.take() {
                first_error.get_or_insert(e.context(format!(
                    "{} of {} results not written",
                    failures.count, self.stats.frames_out
                )));
            }
            if let Err(e) = finished {
                first_error.get_or_insert(e);
            }
        }
        capture_result?;
        match first_error {
            Some(e) => Err(e),
            None => Ok(self.stats),
        }
    }
}

fn capture_loop(
    mut source: Box<dyn Source>,
    frame_tx: Sender<Queued>,
    frame_rx: Receiver<Queued>,
    outcome_tx: Sender<Outcome>,
    shared: Arc<Shared>,
    stop: Arc<AtomicBool>,
    hooks: TestHooks,
) -> anyhow::Result<()> {
    let mut order = 0u64;
    let mut taken = 0u64;
    let live = source.is_live();
    let publish = |source: &dyn Source| {
        *shared.source.lock().unwrap() = (source.counters(), source.state());
    };
    while !stop.load(Ordering::Relaxed) {
        if hooks.stall_after_frames.is_some_and(|n| taken >= n) {
            // The test hook's stalled camera: alive, but no frame ever comes.
            thread::sleep(Duration::from_millis(50));
            continue;
        }
        let next = source.next();
        publish(&*source);
        match next? {
            Next::Frame(frame) => {
                taken += 1;
                shared.frames_in.fetch_add(1, Ordering::Relaxed);
                let mut queued = Queued {
                    order,
                    entered: Instant::now(),
                    frame,
                };
                order += 1;
                if !live {
                    if frame_tx.send(queued).is_err() {
                        return Ok(());
                    }
                    continue;
                }
                // Never make a live source wait: make room by dropping the oldest waiting frame.
                loop {
                    match frame_tx.try_send(queued) {
                        Ok(()) => break,
                        Err(TrySendError::Full(back)) => {
                            queued = back;
                            match frame_rx.try_recv() {
                                Ok(oldest) => {
                                    shared.dropped.fetch_add(1, Ordering::Relaxed);
                                    let _ = outcome_tx.send(Outcome::Gone {
                                        order: oldest.order,
                                        bad: None,
                                    });
                                }
                                Err(TryRecvError::Empty) => {}
                                Err(TryRecvError::Disconnected) => return Ok(()),
                            }
                        }
                        Err(TrySendError::Disconnected(_)) => return Ok(()),
                    }
                }
            }
            Next::Bad { seq, reason } => shared.reject(seq, &reason),
            Next::Idle => {}
            Next::End => break,
        }
    }
    publish(&*source);
    Ok(())
}

fn work(
    detector: &mut dyn Detect,
    decoder: &mut Decoder,
    queued: Queued,
    mut gray: GrayImage,
    pool: &Sender<GrayImage>,
    hooks: TestHooks,
) -> Outcome {
    let queue_wait_ms = queued.entered.elapsed().as_secs_f64() * 1e3;
    let Queued {
        order,
        entered,
        frame,
    } = queued;
    let (seq, timestamp_us) = (frame.seq, frame.timestamp_us);
    let t = Instant::now();
    let decoded = decoder.decode(&frame, &mut gray);
    // The camera's bytes (4 MB for a 1920x1080 YUYV frame) are not needed once decoded: freed
    // before detection, so each worker holds one frame's memory at a time, not two.
    drop(frame);
    if let Err(e) = decoded {
        let _ = pool.try_send(gray);
        return Outcome::Gone {
            order,
            bad: Some((seq, e.to_string())),
        };
    }
    let decode_ms = t.elapsed().as_secs_f64() * 1e3;
    let t = Instant::now();
    let detection = detector.detect(&gray, &mut Trace::default());
    if let Some(delay) = hooks.slow_worker {
        thread::sleep(delay);
    }
    let detect_ms = t.elapsed().as_secs_f64() * 1e3;
    Outcome::Done {
        order,
        timing: Timing {
            entered,
            queue_wait_ms,
            decode_ms,
            detect_ms,
        },
        result: FrameResult {
            seq,
            timestamp_us,
            detection,
            gray,
            latency_ms: 0.0,
            // The ordering stage fills these in from the block map, in frame order.
            confidence: 0.0,
            map_status: MapStatus::LowConfidence,
            map_update: None,
            map: Default::default(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test_mapping() -> crate::calib::SharedMapping {
        let mapping = crate::calib::Mapping::new(&Default::default()).expect("default mapping");
        crate::calib::SharedMapping::new(mapping)
    }
    use crate::recipe::detection::Detection;
    use crate::source::frame::PixelFormat;

    /// Frames made in memory, one every `interval`, each a grey frame whose first pixel holds
    /// its sequence number so a result can be traced back to its frame.
    struct MemorySource {
        next: u64,
        count: u64,
        interval: Duration,
    }

    impl Source for MemorySource {
        fn next(&mut self) -> anyhow::Result<Next> {
            if self.next == self.count {
                return Ok(Next::End);
            }
            thread::sleep(self.interval);
            let seq = self.next;
            self.next += 1;
            let mut data = vec![0u8; 16 * 8];
            data[0] = seq as u8;
            Ok(Next::Frame(RawFrame {
                seq,
                timestamp_us: seq * 1000,
                format: PixelFormat::Grey,
                width: 16,
                height: 8,
                data,
            }))
        }
        fn state(&self) -> SourceState {
            SourceState::Replay
        }
        fn counters(&self) -> SourceCounters {
            SourceCounters::default()
        }
    }

    /// Reports the first pixel of each frame as the detection's width, so the test sees which
    /// frame a result came from.
    struct FirstPixel;
    impl Detect for FirstPixel {
        fn detect(&mut self, gray: &GrayImage, _trace: &mut Trace) -> Detection {
            Detection {
                width: gray.as_raw()[0] as u32,
                ..Detection::default()
            }
        }
    }

    struct Collect(Arc<Mutex<Vec<(u64, u32)>>>);
    impl Sink for Collect {
        fn accept(&mut self, r: &FrameResult) -> anyhow::Result<()> {
            self.0.lock().unwrap().push((r.seq, r.detection.width));
            Ok(())
        }
    }

    fn run(
        count: u64,
        interval_ms: u64,
        workers: usize,
        slow_ms: Option<u64>,
    ) -> (Stats, Vec<(u64, u32)>) {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let pipeline = Pipeline {
            config: PipelineConfig {
                workers,
                queue: 2,
                stats_interval_s: 0.0,
                ..PipelineConfig::default()
            },
            make_detector: Box::new(|| Ok(Box::new(FirstPixel) as Box<dyn Detect>)),
            sinks: vec![Box::new(Collect(seen.clone()))],
            observer: Box::new(()),
            map: BlockMap::new(&Default::default(), test_mapping()),
            hooks: TestHooks {
                slow_worker: slow_ms.map(Duration::from_millis),
                stall_after_frames: None,
            },
        };
        let source = MemorySource {
            next: 0,
            count,
            interval: Duration::from_millis(interval_ms),
        };
        let stats = pipeline
            .run(Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap();
        let seen = seen.lock().unwrap().clone();
        (stats, seen)
    }

    #[test]
    fn results_arrive_in_frame_order_and_none_is_lost() {
        let (stats, seen) = run(60, 1, 4, None);
        assert_eq!(stats.frames_in, 60);
        assert_eq!(stats.frames_out as usize, seen.len());
        assert_eq!(stats.frames_out + stats.dropped, 60);
        assert!(seen.windows(2).all(|w| w[0].0 < w[1].0), "{seen:?}");
        assert!(seen.iter().all(|&(seq, first)| seq as u32 % 256 == first));
    }

    #[test]
    fn slow_workers_make_capture_drop_the_oldest_frames() {
        // Workers need 30 ms per frame, the source delivers every 2 ms: most frames must be
        // dropped, every frame is accounted for, and the newest frame still gets through.
        let (stats, seen) = run(80, 2, 1, Some(30));
        assert_eq!(stats.frames_in, 80);
        assert!(stats.dropped > 40, "dropped only {}", stats.dropped);
        assert_eq!(stats.frames_out + stats.dropped, 80);
        assert_eq!(
            seen.last().unwrap().0,
            79,
            "the last frame must not be dropped"
        );
        assert!(seen.windows(2).all(|w| w[0].0 < w[1].0));
    }

    #[test]
    fn a_failing_sink_is_retried_and_stops_neither_detection_nor_the_other_sinks() {
        /// Fails on frames 2 to 5, as an output whose directory is gone for a while.
        struct Flaky(Arc<Mutex<Vec<u64>>>);
        impl Sink for Flaky {
            fn accept(&mut self, r: &FrameResult) -> anyhow::Result<()> {
                if (2..6).contains(&r.seq) {
                    anyhow::bail!("flaky.json: cannot write");
                }
                self.0.lock().unwrap().push(r.seq);
                Ok(())
            }
        }
        let (seen, written) = (
            Arc::new(Mutex::new(Vec::new())),
            Arc::new(Mutex::new(Vec::new())),
        );
        let pipeline = Pipeline {
            config: PipelineConfig {
                workers: 2,
                queue: 64,
                stats_interval_s: 0.0,
                ..PipelineConfig::default()
            },
            make_detector: Box::new(|| Ok(Box::new(FirstPixel) as Box<dyn Detect>)),
            sinks: vec![
                Box::new(Flaky(written.clone())),
                Box::new(Collect(seen.clone())),
            ],
            map: BlockMap::new(&Default::default(), test_mapping()),
            observer: Box::new(()),
            hooks: TestHooks::default(),
        };
        let source = MemorySource {
            next: 0,
            count: 10,
            interval: Duration::ZERO,
        };
        let err = pipeline
            .run(Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap_err();
        assert_eq!(
            format!("{err:#}"),
            "4 of 10 results not written: flaky.json: cannot write"
        );
        assert_eq!(
            seen.lock().unwrap().len(),
            10,
            "the other sink got every result"
        );
        assert_eq!(*written.lock().unwrap(), vec![0, 1, 6, 7, 8, 9]);
    }

    #[test]
    fn corrupt_frames_are_counted_and_the_rest_go_on() {
        struct Truncating(MemorySource);
        impl Source for Truncating {
            fn next(&mut self) -> anyhow::Result<Next> {
                let next = self.0.next()?;
                Ok(match next {
                    Next::Frame(mut f) if f.seq == 3 => {
                        f.data.truncate(10);
                        Next::Frame(f)
                    }
                    other => other,
                })
            }
            fn state(&self) -> SourceState {
                SourceState::Replay
            }
            fn counters(&self) -> SourceCounters {
                SourceCounters::default()
            }
        }
        let seen = Arc::new(Mutex::new(Vec::new()));
        let pipeline = Pipeline {
            config: PipelineConfig {
                workers: 2,
                queue: 64,
                stats_interval_s: 0.0,
                ..PipelineConfig::default()
            },
            make_detector: Box::new(|| Ok(Box::new(FirstPixel) as Box<dyn Detect>)),
            sinks: vec![Box::new(Collect(seen.clone()))],
            observer: Box::new(()),
            hooks: TestHooks::default(),
            map: BlockMap::new(&Default::default(), test_mapping()),
        };
        let source = Truncating(MemorySource {
            next: 0,
            count: 10,
            interval: Duration::ZERO,
        });
        let stats = pipeline
            .run(Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap();
        let seqs: Vec<u64> = seen.lock().unwrap().iter().map(|s| s.0).collect();
        assert_eq!(seqs, vec![0, 1, 2, 4, 5, 6, 7, 8, 9]);
        assert_eq!(stats.bad, 1);
    }
}
