//! `honeycombd demo`: the whole product on a machine with no camera and no controller — a
//! bundled recording, looped at its recorded rate → the pipeline → the serial link over a
//! kernel pseudo-terminal pair → the reference controller on a thread of this process, which
//! prints what it receives; and the operator's view on localhost, for a minute (or until
//! Ctrl-C): the README's first command must end by itself, with its figures printed.

use crate::daemon::config::Config;
use crate::daemon::notify::Notifier;
use crate::daemon::serve;
use crate::link::sim::{run_controller, summary, Event, SimOptions};
use crate::link::{pty_pair, SerialSink};
use crate::sink::OverlaySink;
use crate::sink::{LinkSink, Sink};
use crate::source::recording::{Replay, ReplayOptions};
use crate::view::ViewSink;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The recording the demo plays when none is given.
const DEFAULT_RECORDING: &str = "recordings/paper-mjpeg";

/// Where the demo serves the view unless the config says otherwise; when the port is taken
/// any free port is used instead, and printed.
const DEFAULT_VIEW: &str = "127.0.0.1:8080";

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recording to play (default: the bundled `recordings/paper-mjpeg`).
    #[arg(long)]
    pub source: Option<PathBuf>,
    /// Overlay image with walls and nodes drawn, rewritten every 30 frames.
    #[arg(long, default_value = "demo-overlay.png")]
    pub overlay: PathBuf,
    /// Config file for recipe, pipeline and calibration (the serial port is the demo's own).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds the recording loops before the demo stops and prints its figures; 0 runs
    /// until Ctrl-C.
    #[arg(long, default_value_t = 60)]
    pub seconds: u64,
}

/// The view on the configured address, or on any free port of the same address when that
/// port is taken (another demo may be running).
fn start_view(
    config: &Config,
    link: crate::link::LinkMonitor,
    mapping: &crate::calib::SharedMapping,
) -> anyhow::Result<ViewSink> {
    match ViewSink::start(&config.http, Some(link.clone()), Some(mapping.clone())) {
        Ok(view) => Ok(view),
        Err(e) if e.to_string().contains("in use") => {
            let mut any = config
                .http
                .address()
                .map_err(|i| crate::input_error(i.to_string()))?;
            any.set_port(0);
            ViewSink::start_on(&config.http, any, Some(link), Some(mapping.clone()))
        }
        Err(e) => Err(e),
    }
}

/// The bundled recording, found from the working directory or, for an installed binary run
/// elsewhere, from the source tree it was built from.
fn default_recording() -> PathBuf {
    let here = Path::new(DEFAULT_RECORDING);
    if here.exists() {
        here.to_path_buf()
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_RECORDING)
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    crate::daemon::logging::init(&config.logging);
    // Figures reach the view at the statistics interval: every second, so the page is live.
    config.pipeline.stats_interval_s = config.pipeline.stats_interval_s.min(1.0);
    if config.http.listen.is_empty() {
        config.http.listen = DEFAULT_VIEW.into();
    }
    let source_path = args.source.unwrap_or_else(default_recording);
    let source = Replay::open(
        &source_path,
        ReplayOptions {
            realtime: true,
            looping: true,
            ..ReplayOptions::default()
        },
    )?;
    let frames = source.len();

    let mut pty = pty_pair()?;
    config.serial.port = pty.path.display().to_string();
    println!(
        "demo: {} ({frames} frames) → recipe {} → serial link on {} → reference controller",
        source_path.display(),
        config.recipe.name,
        pty.path.display()
    );

    let controller_stop = Arc::new(AtomicBool::new(false));
    let controller = {
        let stop = controller_stop.clone();
        std::thread::spawn(move || {
            run_controller(
                &mut pty.controller,
                &SimOptions::default(),
                &stop,
                |event| {
                    if let Event::Map { map, whole } = event {
                        println!("controller: {}", summary(map, whole));
                    }
                },
            )
        })
    };

    let mapping = config.mapping()?;
    let link = SerialSink::start(&config.serial, &mapping)?;
    let view = start_view(&config, link.monitor(), &mapping)?;
    println!(
        "view: http://{}/ (the recording loops {})",
        view.addr(),
        match args.seconds {
            0 => "until Ctrl-C".to_string(),
            s => format!("for {s} s, or until Ctrl-C"),
        }
    );
    let sinks: Vec<Box<dyn Sink>> = vec![
        Box::new(LinkSink::new(link)),
        Box::new(view),
        // Once a second at the recording's 30 frames/s: a PNG per frame would cost a core.
        Box::new(OverlaySink::new(&args.overlay, 30, Some(mapping.clone()))),
    ];
    let stop = crate::daemon::stop_on_signal(Notifier::default())?;
    if args.seconds > 0 {
        let stop = stop.clone();
        let seconds = args.seconds;
        std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_secs(seconds));
            stop.store(true, Ordering::SeqCst);
        });
    }
    let stats = serve(
        &config,
        &mapping,
        Box::new(source),
        sinks,
        Notifier::default(),
        stop,
    )?;

    controller_stop.store(true, Ordering::Relaxed);
    let sim = controller
        .join()
        .map_err(|_| anyhow::anyhow!("controller thread panicked"))??;
    drop(pty.hold);
    println!(
        "pipeline: {} frames in, {} results out, {} dropped, {} bad, capture-to-sink p50 {:.1} ms p99 {:.1} ms",
        stats.frames_in,
        stats.frames_out,
        stats.dropped,
        stats.bad,
        stats.capture_to_sink_ms.p50,
        stats.capture_to_sink_ms.p99
    );
    println!(
        "controller: {} frames, {} map versions ({} whole), {} damaged, {} repeats, {} ACKs sent",
        sim.frames, sim.versions, sim.whole_maps, sim.damaged, sim.repeats, sim.acks_sent
    );
    println!("overlay: {}", args.overlay.display());
    Ok(())
}
