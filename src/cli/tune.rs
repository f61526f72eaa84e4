//! `honeycombd tune`: reads a few unlabelled frames, picks the `graph` recipe's parameters
//! for them and writes the `[recipe.graph]` config section.

use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Unlabelled frames from the camera (PNG, JPEG or PGM).
    #[arg(required = true)]
    pub frames: Vec<PathBuf>,
    /// Write the tuned config section here (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Recipe to tune (only `graph` has tunable parameters).
    #[arg(long)]
    pub recipe: Option<String>,
    /// Config whose `[recipe.graph]` is the starting point.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    if let Some(r) = args.recipe.as_deref().filter(|r| *r != "graph") {
        return Err(crate::input_error(format!(
            "--recipe {r}: only the `graph` recipe can be tuned"
        )));
    }
    let config = crate::config::Config::load_or_default(args.config.as_ref())?;
    let mut frames = Vec::new();
    for path in &args.frames {
        let img = image::open(path)
            .map_err(|e| crate::input_error(format!("{}: cannot read image: {e}", path.display())))?
            .into_luma8();
        if img.width() == 0 || img.height() == 0 {
            return Err(crate::input_error(format!(
                "{}: zero-size image",
                path.display()
            )));
        }
        frames.push(img);
    }
    let base = config.recipe.graph.clone();
    let (best, steps) = crate::tune::tune(&frames, &base);
    for s in &steps {
        eprintln!(
            "tune: {} = {:<5} score {:>8.0} (good nodes {}, doubtful {})",
            s.key, s.value, s.quality.score, s.quality.good_nodes, s.quality.bad_nodes
        );
    }
    let text = crate::tune::config_section(&best);
    match &args.out {
        Some(path) => std::fs::write(path, &text)
            .map_err(|e| crate::input_error(format!("{}: cannot write: {e}", path.display())))?,
        None => print!("{text}"),
    }
    Ok(())
}
