//! `honeycombd run`: the daemon — camera → pipeline → sinks, until SIGTERM.

use crate::daemon::config::Config;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Config file (default /etc/honeycombd/honeycombd.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let path = args
        .config
        .unwrap_or_else(|| PathBuf::from(crate::daemon::config::DEFAULT_PATH));
    let config = Config::load(&path)?;
    // A calibration for another image size would map every node wrongly: refuse it now.
    let mapping = config.mapping()?;
    mapping
        .current()
        .check_image_size(config.camera.width, config.camera.height)
        .map_err(|e| crate::input_error(format!("{}: {e}", path.display())))?;
    crate::daemon::logging::init(&config.logging);
    let notifier = crate::daemon::notify::Notifier::from_env()?;
    let stop = crate::daemon::stop_on_signal(notifier.clone())?;
    let camera = crate::source::camera::Camera::open_waiting(&config.camera)?;
    let sinks = crate::daemon::sinks_from_config(&config, &mapping)?;
    crate::daemon::serve(&config, &mapping, Box::new(camera), sinks, notifier, stop)?;
    Ok(())
}
