//! `honeycombd replay SOURCE`: a recording, an image directory or one image through the same
//! pipeline and sinks as the live daemon. Flags override the config.

use crate::source::recording::{Replay, ReplayOptions};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A recording directory, a directory of PNG/JPEG/PGM images, or one image.
    pub source: PathBuf,
    #[command(flatten)]
    pub config: super::ConfigArg,
    /// Write JSON lines here (`-` for stdout).
    #[arg(long)]
    pub json: Option<String>,
    /// Send nodes to the controller on this serial port.
    #[arg(long)]
    pub serial: Option<PathBuf>,
    /// Keep the recorded frame timing.
    #[arg(long)]
    pub realtime: bool,
    /// Start again at the end.
    #[arg(long = "loop")]
    pub looping: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let mut config = args.config.load()?;
    if let Some(json) = args.json {
        config.output.json = json;
    }
    if let Some(port) = args.serial {
        config.serial.port = port.display().to_string();
    }
    crate::daemon::logging::init(&config.logging);
    let notifier = crate::daemon::notify::Notifier::from_env()?;
    let stop = crate::daemon::stop_on_signal(notifier.clone())?;
    let source = Replay::open(
        &args.source,
        ReplayOptions {
            realtime: args.realtime,
            looping: args.looping,
            max_frame_pixels: config.pipeline.max_frame_pixels,
        },
    )?;
    let mapping = config.mapping()?;
    // As `run` does for the camera: a calibration for another image size would map every node
    // wrongly, so refuse it before the first frame.
    if let Some((width, height)) = source.recorded_size() {
        mapping
            .current()
            .check_image_size(width, height)
            .map_err(|e| crate::input_error(format!("{}: {e}", args.source.display())))?;
    }
    let sinks = crate::daemon::sinks_from_config(&config, &mapping)?;
    crate::daemon::serve(&config, &mapping, Box::new(source), sinks, notifier, stop)?;
    Ok(())
}
