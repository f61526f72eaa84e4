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
    /// Recipe to tune: `graph` (the default) or `paper`.
    #[command(flatten)]
    pub recipe: super::RecipeArg,
    /// Config whose `[recipe.graph]` is the starting point.
    #[command(flatten)]
    pub config: super::ConfigArg,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = args.config.load()?;
    let frames = args
        .frames
        .iter()
        .map(|path| super::read_image(path, &config))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let recipe = args.recipe.name.as_deref().unwrap_or("graph");
    let (text, steps) = match recipe {
        "graph" => {
            let (best, steps) = crate::tools::tune::tune(&frames, &config.recipe.graph);
            (crate::tools::tune::config_section("graph", &best), steps)
        }
        "paper" => {
            let (best, steps) =
                crate::tools::tune::tune_paper(&frames, &config.recipe.paper, &config.recipe.graph);
            (crate::tools::tune::config_section("paper", &best), steps)
        }
        other => {
            return Err(crate::input_error(format!(
                "--recipe {other}: only the `graph` and `paper` recipes can be tuned"
            )))
        }
    };
    for s in &steps {
        eprintln!(
            "tune: {} = {:<5} score {:>9.3} ({})",
            s.key, s.value, s.score, s.detail
        );
    }
    match &args.out {
        Some(path) => std::fs::write(path, &text)
            .map_err(|e| crate::input_error(format!("{}: cannot write: {e}", path.display())))?,
        None => print!("{text}"),
    }
    Ok(())
}
