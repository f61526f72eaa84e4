//! `honeycombd check-config FILE`: validates a config without starting anything.

use crate::daemon::config::Config;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The config file to check.
    pub file: PathBuf,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    Config::load(&args.file)?;
    println!("{}: ok", args.file.display());
    Ok(())
}
