//! `honeycombd run`: the daemon — camera → pipeline → sinks, until SIGTERM.

use crate::config::Config;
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
        .unwrap_or_else(|| PathBuf::from(crate::config::DEFAULT_PATH));
    let config = Config::load(&path)?;
    crate::logging::init(&config.logging);
    let notifier = crate::notify::Notifier::from_env()?;
    let stop = crate::daemon::stop_on_signal(notifier.clone())?;
    let camera = crate::camera::Camera::open_waiting(&config.camera)?;
    let sinks = crate::daemon::sinks_from_config(&config)?;
    crate::daemon::serve(&config, Box::new(camera), sinks, notifier, stop)?;
    Ok(())
}
