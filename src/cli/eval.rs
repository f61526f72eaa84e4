//! `honeycombd eval`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Directory of STEM.png with STEM.truth.json.
    #[arg(long)]
    pub truth_dir: PathBuf,
    #[arg(long)]
    pub recipe: Option<String>,
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`eval` is not implemented yet")
}
