//! The subcommands: argument parsing and the glue from the library to files and terminals.
//! Each file owns one subcommand; its `main` returns an error for `main.rs` to print.

pub mod bench;
pub mod calibrate;
pub mod check_config;
pub mod controller_sim;
pub mod demo;
pub mod detect;
pub mod devices;
pub mod eval;
pub mod listen;
pub mod record;
pub mod replay;
pub mod run;
pub mod synth;
pub mod tune;

use crate::daemon::config::Config;
use std::path::PathBuf;

/// `--config FILE`, as every subcommand that reads the config takes it.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ConfigArg {
    /// Config file (default /etc/honeycombd/honeycombd.toml when it exists).
    #[arg(id = "config", long = "config", value_name = "FILE")]
    pub path: Option<PathBuf>,
}

impl ConfigArg {
    /// The given file, else the default path when it exists, else the defaults.
    pub fn load(&self) -> anyhow::Result<Config> {
        Config::load_or_default(self.path.as_ref())
    }
}

/// `--recipe NAME` of the tools that run one recipe.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RecipeArg {
    /// Recipe name (default: the config's `recipe.name`, `graph` unless set).
    #[arg(id = "recipe", long = "recipe", value_name = "NAME")]
    pub name: Option<String>,
}

/// `--baud RATE` of the tools that open a serial port, refused outside the range the
/// `[serial]` section allows.
#[derive(clap::Args, Debug, Clone)]
pub struct BaudArg {
    /// Line speed in bit/s.
    #[arg(id = "baud", long = "baud", value_name = "RATE", default_value_t = 115_200,
          value_parser = clap::value_parser!(u32).range(50..=12_000_000))]
    pub rate: u32,
}

/// An image file given on the command line, as grey: a bad file (or one over the config's
/// `pipeline.max_frame_pixels`) is an input error (exit 2) naming it.
pub fn read_image(path: &std::path::Path, config: &Config) -> anyhow::Result<image::GrayImage> {
    crate::source::gray::read_image(path, config.pipeline.max_frame_pixels)
        .map_err(crate::input_error)
}
