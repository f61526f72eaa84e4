//! `honeycombd controller-sim`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long)]
    pub port: PathBuf,
    /// One JSON line per complete result.
    #[arg(long)]
    pub json: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`controller-sim` is not implemented yet")
}
