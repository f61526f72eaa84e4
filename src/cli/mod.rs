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

/// An image file given on the command line, as grey: a bad file is an input error (exit 2)
/// naming it.
pub fn read_image(path: &std::path::Path) -> anyhow::Result<image::GrayImage> {
    crate::source::gray::read_image(path).map_err(crate::input_error)
}
