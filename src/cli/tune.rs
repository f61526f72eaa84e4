//! `honeycombd tune`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Unlabelled frames from the camera.
    #[arg(required = true)]
    pub frames: Vec<PathBuf>,
    /// Write the tuned config section here (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub recipe: Option<String>,
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`tune` is not implemented yet")
}
