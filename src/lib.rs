//! honeycombd finds the cell walls and the nodal points of an aluminium honeycomb block in
//! camera frames and sends the nodes, in table millimetres, to the cutting controller.
//!
//! # Brief overview
//!
//! The principal types have the same shape as a search tool's reader, matcher and sink:
//!
//! * a **source** ([`source`]) yields [`RawFrame`](source::frame::RawFrame)s, in the camera's
//!   own pixel format, from a live V4L2 camera ([`source::camera`]) or from a recording or
//!   image files ([`source::recording`]);
//! * a **recipe** ([`recipe`]) turns the grey frame into a
//!   [`Detection`](recipe::detection::Detection): nodes, walls between them and line segments.
//!   `paper` is the published sequence of morphology and probabilistic Hough; `graph`
//!   ([`recipe::graph`]) builds the wall/node graph with sub-pixel nodes and is the default.
//!   The image functions both are made of are in [`recipe::vision`], a leaf library;
//! * **sinks** ([`sink`]) receive the results in frame order: the serial link to the
//!   controller ([`link`]), JSON lines, overlay images.
//!
//! # A frame's way
//!
//! 1. [`Source::next`](source::Source::next) returns a [`RawFrame`](source::frame::RawFrame)
//!    (YUYV, MJPEG, GREY or RGB24 bytes, a sequence number, a capture time);
//! 2. the capture thread of [`Pipeline`](daemon::pipeline::Pipeline) puts it on a bounded
//!    queue that never blocks the camera (the oldest waiting frame is dropped instead);
//! 3. a worker decodes it to grey ([`source::frame::Decoder`]) and runs the recipe's
//!    [`Detect`](recipe::Detect) on it;
//! 4. the ordering stage of the pipeline puts the results back in frame order as
//!    [`FrameResult`](sink::FrameResult)s and hands each to every [`Sink`](sink::Sink);
//! 5. [`LinkSink`](sink::LinkSink) passes each new version of the block map ([`map`]) to the
//!    serial link's own thread ([`link::SerialSink`]), which delivers it whole once and then
//!    as changes over protocol version 2 ([`link::protocol`], [`link::mapwire`]);
//!    [`JsonSink`](sink::JsonSink) and [`OverlaySink`](sink::OverlaySink) write files; [`ViewSink`](view::ViewSink) posts each
//!    result for the operator's [`view`] (live page, MJPEG, metrics), served from its threads.
//!
//! [`daemon`] assembles this from the config ([`daemon::config`]) for `run`, `replay` and
//! `demo`, with systemd notification and logging; [`tools`] holds what works around
//! detection (ground truth, evaluation, synthetic frames, tuning), and [`cli`] the
//! subcommands. [`validate`], [`error`] and [`backoff`] are the leaves every module may use.
//!
//! Pixel convention everywhere: pixel centres at integer coordinates, (0,0) is the centre of
//! the top-left pixel, x right, y down.

pub mod backoff;
pub mod calib;
pub mod cli;
pub mod daemon;
pub mod error;
pub mod link;
pub mod map;
pub mod recipe;
pub mod sink;
pub mod source;
pub mod tools;
pub mod validate;
pub mod view;

pub use error::{input_error, InputError};
