//! honeycombd finds the cell walls and the nodal points of an aluminium honeycomb block in
//! camera frames and sends the nodes, in table millimetres, to the cutting controller.
//!
//! # Brief overview
//!
//! The principal types have the same shape as a search tool's reader, matcher and sink:
//!
//! * a **source** yields [`frame::RawFrame`]s, in the camera's own pixel format, from a live
//!   V4L2 camera ([`camera`]) or from a recording or image files ([`recording`]);
//! * a **recipe** ([`recipe::Detect`]) turns the grey frame into a [`detection::Detection`]:
//!   nodes, walls between them and line segments. `paper` is the published sequence of
//!   morphology and probabilistic Hough; `graph` ([`graph`]) builds the wall/node graph with
//!   sub-pixel nodes and is the default;
//! * **sinks** ([`sinks`]) receive the results: the serial link to the controller
//!   ([`link`]), JSON lines, overlay images.
//!
//! [`pipeline`] joins them on worker threads with bounded channels that never block the
//! camera. The stages themselves are plain functions over images in [`vision`].
//!
//! Pixel convention everywhere: pixel centres at integer coordinates, (0,0) is the centre of
//! the top-left pixel, x right, y down.

pub mod calibration;
pub mod camera;
pub mod cli;
pub mod config;
pub mod daemon;
pub mod detection;
pub mod eval;
pub mod frame;
pub mod graph;
pub mod link;
pub mod logging;
pub mod notify;
pub mod overlay;
pub mod pipeline;
pub mod protocol;
pub mod recipe;
pub mod recording;
pub mod sinks;
pub mod source;
pub mod synth;
pub mod truth;
pub mod tune;
pub mod vision;

/// Errors that come from bad input (a file, a config value, a frame): the CLI prints them as
/// one line and exits with code 2, unlike internal failures (code 1).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct InputError(pub String);

/// Shorthand for returning an [`InputError`] wrapped in `anyhow`.
pub fn input_error(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(InputError(msg.into()))
}
