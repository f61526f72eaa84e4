//! `honeycombd record`: frames from a camera, stored in its own pixel format as a recording
//! (see `recording.rs`) that `replay` reads back through the same decoding as live capture.
//! SIGINT or SIGTERM ends a recording early but whole: the frame being written is finished,
//! the index is synced and the exit status is 0.

use crate::source::camera::Camera;
use crate::source::recording::Writer;
use crate::source::{Next, Source};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Camera device (overrides `camera.device` of the config).
    #[arg(long)]
    pub device: PathBuf,
    /// Number of good frames to record (SIGINT/SIGTERM stops earlier, keeping what is recorded).
    #[arg(long)]
    pub frames: u32,
    /// Recording directory to create.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub config: super::ConfigArg,
}

/// Giving up when the camera delivers nothing for this long keeps `record` from hanging on a
/// dead device.
const NO_FRAME_LIMIT: Duration = Duration::from_secs(10);

pub fn main(args: Args) -> anyhow::Result<()> {
    if args.frames == 0 {
        return Err(crate::input_error("--frames: must be at least 1"));
    }
    let all = args.config.load()?;
    crate::daemon::logging::init(&all.logging);
    let mut config = all.camera;
    config.device = args.device.clone();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst))
        .map_err(|e| anyhow::anyhow!("cannot install the signal handler: {e}"))?;
    let mut camera = Camera::open(&config)?;
    let mut writer = Writer::create(&args.out)?;
    let mut last_frame = Instant::now();
    // `next()` returns within the dequeue timeout (at most a second), so a signal is seen
    // in time to stop well within systemd's or a user's patience.
    while writer.frames() < args.frames as u64 && !stop.load(Ordering::SeqCst) {
        match camera.next()? {
            Next::Frame(frame) => {
                writer.write(&frame, None)?;
                last_frame = Instant::now();
            }
            Next::End => break,
            Next::Bad { .. } | Next::Idle => {
                if last_frame.elapsed() > NO_FRAME_LIMIT {
                    anyhow::bail!(
                        "{}: no good frame for {} s (camera {}), {} recorded in {}",
                        args.device.display(),
                        NO_FRAME_LIMIT.as_secs(),
                        camera.state(),
                        writer.frames(),
                        args.out.display()
                    );
                }
            }
        }
    }
    let frames = writer.frames();
    writer.finish()?;
    let c = camera.counters();
    let stopped = if stop.load(Ordering::SeqCst) {
        format!(", stopped by a signal before {}", args.frames)
    } else {
        String::new()
    };
    eprintln!(
        "recorded {frames} {} frames of {}x{} into {} ({} skipped as stale, {} bad{stopped})",
        config.format,
        config.width,
        config.height,
        args.out.display(),
        c.skipped,
        c.bad
    );
    Ok(())
}
