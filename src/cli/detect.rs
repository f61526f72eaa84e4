//! `honeycombd detect`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// PNG, JPEG or PGM images.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    /// Recipe name (default from the config: `graph`).
    #[arg(long)]
    pub recipe: Option<String>,
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the JSON here (`-` for stdout).
    #[arg(long)]
    pub json: Option<String>,
    /// Draw the result on the frame and write it here (PNG).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Write every intermediate stage image into this directory.
    #[arg(long)]
    pub stages: Option<PathBuf>,
    /// Add per-stage times (`timings_ms`) to the JSON.
    #[arg(long)]
    pub timings: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`detect` is not implemented yet")
}
