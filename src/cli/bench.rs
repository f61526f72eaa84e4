//! `honeycombd bench`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Frames to time (default: synthetic 1280x960 and 1920x1080).
    pub frames: Vec<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`bench` is not implemented yet")
}
