//! `honeycombd replay`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A recording directory, a directory of PNG/JPEG/PGM images, or one image.
    pub source: PathBuf,
    #[arg(long)]
    pub config: Option<PathBuf>,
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
    let _ = args;
    anyhow::bail!("`replay` is not implemented yet")
}
