//! `honeycombd synth`: writes synthetic frames of a preset with their truth files
//! (`STEM.png` and `STEM.truth.json`, `STEM = PRESET_SEED`) for seeds `seed..seed+count`.

use crate::source::frame::{PixelFormat, RawFrame};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// What kind of frame (clean, paper, parallax, stretched, small_cells, large_cells, hd,
    /// defects, backlit; ray-cast in 3D: 3d_above, 3d_table, 3d_deep, 3d_tilt, 3d_blur).
    #[arg(long)]
    pub preset: String,
    /// First seed; each seed is a different block, camera and lighting.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory to write into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// How many frames, with seeds `seed`, `seed + 1`, ...
    #[arg(long, default_value_t = 1)]
    pub count: u32,
    /// Write a recording in this camera pixel format (GREY, YUYV, MJPEG) instead of PNG
    /// files: the frames as a camera would deliver them at 30 frames/s, each with its truth.
    #[arg(long, value_name = "FORMAT")]
    pub recording: Option<String>,
    /// Image size of a 3D preset, e.g. 640x480 (default 1280x960; the camera sees more of
    /// the block, at the same scale).
    #[arg(long, value_name = "WxH")]
    pub size: Option<String>,
}

/// Frame spacing of synthetic recordings: a 30 frames/s camera.
const FRAME_INTERVAL_US: u64 = 33_333;

pub fn main(args: Args) -> anyhow::Result<()> {
    use crate::tools::synth::{scene3d, PRESETS};
    let three_d = scene3d::PRESETS.contains(&args.preset.as_str());
    if !three_d && !PRESETS.contains(&args.preset.as_str()) {
        // Same message as the library's, before any directory is created.
        crate::tools::synth::render(&args.preset, args.seed)?;
    }
    let size = match &args.size {
        None => None,
        Some(_) if !three_d => {
            return Err(crate::input_error(format!(
                "--size: only the 3D presets ({}) take a size; `{}` has its own",
                scene3d::PRESETS.join(", "),
                args.preset
            )))
        }
        Some(text) => Some(parse_size(text)?),
    };
    if args.count == 0 {
        return Err(crate::input_error("--count: must be at least 1"));
    }
    std::fs::create_dir_all(&args.out).map_err(|e| {
        crate::input_error(format!(
            "{}: cannot create directory: {e}",
            args.out.display()
        ))
    })?;
    let mut recording = match &args.recording {
        None => None,
        Some(name) => {
            let format = PixelFormat::from_name(name)
                .filter(|f| *f != PixelFormat::Rgb24)
                .ok_or_else(|| {
                    crate::input_error(format!(
                        "--recording {name}: not a camera format (GREY, YUYV, MJPEG)"
                    ))
                })?;
            Some((format, crate::source::recording::Writer::create(&args.out)?))
        }
    };
    for k in 0..u64::from(args.count) {
        let seed = args
            .seed
            .checked_add(k)
            .ok_or_else(|| crate::input_error(format!("--seed: {} + {k} overflows", args.seed)))?;
        let started = std::time::Instant::now();
        let (image, truth) = if three_d {
            scene3d::render(&args.preset, seed, size)?
        } else {
            crate::tools::synth::render(&args.preset, seed)?
        };
        let render_ms = started.elapsed().as_secs_f64() * 1e3;
        if let Some((format, writer)) = recording.as_mut() {
            let frame = RawFrame {
                seq: k,
                timestamp_us: k * FRAME_INTERVAL_US,
                format: *format,
                width: image.width(),
                height: image.height(),
                data: crate::source::frame::encode(&image, *format),
            };
            writer.write(&frame, Some(&truth))?;
            println!(
                "{}: frame {k} ({} seed {seed}): {} nodes, {} bytes",
                args.out.display(),
                args.preset,
                truth.nodes.len(),
                frame.data.len()
            );
            continue;
        }
        let stem = format!("{}_{seed}", args.preset);
        let png = args.out.join(format!("{stem}.png"));
        image
            .save(&png)
            .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", png.display()))?;
        let json = args.out.join(format!("{stem}.truth.json"));
        std::fs::write(&json, serde_json::to_string(&truth)?)
            .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", json.display()))?;
        println!(
            "{}: {} nodes, {} walls, cell {:.1} px, rendered in {render_ms:.0} ms",
            png.display(),
            truth.nodes.len(),
            truth.edges.len(),
            truth.cell_size_px
        );
    }
    if let Some((_, writer)) = recording {
        writer.finish()?;
    }
    Ok(())
}

/// `WxH` as two numbers; the renderer checks their range.
fn parse_size(text: &str) -> anyhow::Result<[u32; 2]> {
    let bad = || {
        crate::input_error(format!(
            "--size {text}: expected WIDTHxHEIGHT, e.g. 640x480"
        ))
    };
    let (w, h) = text.split_once(['x', 'X']).ok_or_else(bad)?;
    Ok([
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    ])
}
