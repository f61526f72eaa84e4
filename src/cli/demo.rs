//! `honeycombd demo`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Recording to play (default: the bundled one).
    #[arg(long)]
    pub source: Option<PathBuf>,
    /// Overlay image to write.
    #[arg(long, default_value = "demo-overlay.png")]
    pub overlay: PathBuf,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`demo` is not implemented yet")
}
