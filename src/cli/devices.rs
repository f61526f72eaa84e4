//! `honeycombd devices`.

#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn main(args: Args) -> anyhow::Result<()> {
    let _ = args;
    anyhow::bail!("`devices` is not implemented yet")
}
