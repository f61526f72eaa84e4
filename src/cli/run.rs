//! `honeycombd run`.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Config file (default /etc/honeycombd/honeycombd.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`run` is not implemented yet")
}
