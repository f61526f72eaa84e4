//! The daemon's assembly: config → sinks → pipeline, with the signal handling and the
//! systemd notifications that `run` (live camera) and `replay` (recording) share, so both
//! go through exactly the same code after the source is open.

pub mod config;
pub mod logging;
pub mod notify;
pub mod pipeline;

use crate::calib::SharedMapping;
use crate::daemon::config::Config;
use crate::daemon::notify::Notifier;
use crate::daemon::pipeline::{Observer, Pipeline, TestHooks};
use crate::link::SerialSink;
use crate::recipe::detection::{Detect, Detection, Trace};
use crate::sink::stats::Stats;
use crate::sink::{JsonSink, LinkSink, OverlaySink, Sink};
use crate::source::Source;
use crate::view::ViewSink;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Sends `READY=1` with the first result that reaches the sinks and `WATCHDOG=1` with every
/// later one (rate-limited by the notifier), so a stalled camera or a dead worker stops the
/// pings and systemd restarts the service.
///
/// READY waits for a result rather than for the camera to open: a daemon started without
/// its camera (unplugged, driver not loaded, a device class not granted yet) is then not
/// ready, `systemctl start` waits, and `TimeoutStartSec=` fails the start so `Restart=` tries
/// again with a fresh start, which is also when systemd grants device classes whose driver
/// has loaded since. Ready without a camera would instead count as running while nothing is
/// detected, until the watchdog, which only runs once ready, kills it.
struct NotifyObserver {
    notifier: Notifier,
    ready: bool,
}

impl Observer for NotifyObserver {
    fn result_delivered(&mut self) {
        if !self.ready {
            self.notifier.ready();
            self.ready = true;
        }
        self.notifier.watchdog();
    }

    fn statistics(&mut self, stats: &Stats) {
        self.notifier.status(&stats.summary());
    }
}

/// The stop flag set by SIGINT/SIGTERM. The first signal asks for an orderly stop (finish the
/// frames in flight, flush the sinks); the process exits 0 once that is done.
pub fn stop_on_signal(notifier: Notifier) -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if !flag.swap(true, Ordering::SeqCst) {
            notifier.stopping();
        }
    })
    .map_err(|e| anyhow::anyhow!("cannot install the signal handler: {e}"))?;
    Ok(stop)
}

/// The sinks the config asks for, in the order they receive each result. `mapping` is the
/// one [`Config::mapping`] made, shared with [`serve`].
pub fn sinks_from_config(
    config: &Config,
    mapping: &SharedMapping,
) -> anyhow::Result<Vec<Box<dyn Sink>>> {
    let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
    let mut link = None;
    if config.serial.enabled() {
        let serial = SerialSink::start(&config.serial, mapping)?;
        link = Some(serial.monitor());
        sinks.push(Box::new(LinkSink::new(serial)));
    }
    if config.http.enabled() {
        sinks.push(Box::new(ViewSink::start(
            &config.http,
            link,
            Some(mapping.clone()),
        )?));
    }
    if !config.output.json.is_empty() {
        sinks.push(Box::new(JsonSink::open(&config.output.json)?));
    }
    if !config.output.overlay.is_empty() {
        sinks.push(Box::new(OverlaySink::new(
            &config.output.overlay,
            config.output.overlay_every,
            Some(mapping.clone()),
        )));
    }
    Ok(sinks)
}

/// Runs `source` through the pipeline into `sinks` until the source ends or a signal arrives.
/// `READY=1` goes out with the first result (see [`NotifyObserver`]); `STATUS=` lines go out
/// from the start, so `systemctl status` shows what a daemon that is not ready waits for.
/// Every node leaves the workers with its millimetres from `mapping` (at the block height in
/// use when its frame was detected).
pub fn serve(
    config: &Config,
    mapping: &SharedMapping,
    source: Box<dyn Source>,
    sinks: Vec<Box<dyn Sink>>,
    notifier: Notifier,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<Stats> {
    let recipe = config.recipe.clone();
    // Build one detector up front so a bad recipe fails before READY=1.
    crate::recipe::detector(&recipe, None)?;
    let pipeline = Pipeline {
        config: config.pipeline.clone(),
        make_detector: {
            let mapping = mapping.clone();
            Box::new(move || {
                Ok(Box::new(Mapped {
                    detector: crate::recipe::detector(&recipe, None)?,
                    mapping: mapping.clone(),
                }) as Box<dyn Detect>)
            })
        },
        sinks,
        observer: Box::new(NotifyObserver {
            notifier: notifier.clone(),
            ready: false,
        }),
        hooks: TestHooks::from_env(),
        map: crate::map::BlockMap::new(&config.map, mapping.clone()),
    };
    log::info!(
        "started: recipe {}, {} workers, source {}",
        config.recipe.name,
        config.pipeline.worker_count(),
        source.state()
    );
    let stats = pipeline.run(source, stop)?;
    notifier.stopping();
    log::info!("stopped: {}", stats.summary());
    Ok(stats)
}

/// A recipe's detector whose nodes carry their millimetres, so every sink (JSON lines, the
/// overlay, the link) shows the same ones.
struct Mapped {
    detector: Box<dyn Detect>,
    mapping: SharedMapping,
}

impl Detect for Mapped {
    fn detect(&mut self, gray: &image::GrayImage, trace: &mut Trace) -> Detection {
        let mut detection = self.detector.detect(gray, trace);
        self.mapping.current().fill_mm(&mut detection);
        detection
    }
}
