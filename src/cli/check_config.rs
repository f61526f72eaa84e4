//! `honeycombd check-config FILE`: validates a config without starting anything, and warns
//! about what is valid but will fail once running (an output whose directory is missing).

use crate::daemon::config::Config;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The config file to check.
    pub file: PathBuf,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = Config::load(&args.file)?;
    for warning in warnings(&config) {
        eprintln!("{}: warning: {warning}", args.file.display());
    }
    println!("{}: ok", args.file.display());
    Ok(())
}

/// What the daemon will run into: an output file whose directory does not exist (it does not
/// stop the daemon, but nothing is written there until the directory appears).
fn warnings(config: &Config) -> Vec<String> {
    let outputs = [
        ("output.json", config.output.json.as_str()),
        ("output.overlay", config.output.overlay.as_str()),
    ];
    outputs
        .into_iter()
        .filter(|(_, path)| !path.is_empty() && *path != "-")
        .filter_map(|(key, path)| {
            let dir = Path::new(path)
                .parent()
                .filter(|d| !d.as_os_str().is_empty())?;
            (!dir.is_dir()).then(|| {
                format!(
                    "key `{key}`: the directory {} does not exist, so `{path}` cannot be written",
                    dir.display()
                )
            })
        })
        .collect()
}
