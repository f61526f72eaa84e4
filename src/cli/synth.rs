//! `honeycombd synth`: writes synthetic frames of a preset with their truth files
//! (`STEM.png` and `STEM.truth.json`, `STEM = PRESET_SEED`) for seeds `seed..seed+count`,
//! or with `--scene DIR` one calibration scene (board views, table view, block recording,
//! truth and the true camera; `docs/synth.md`).

use crate::source::frame::{PixelFormat, RawFrame};
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// What kind of frame (clean, paper, parallax, stretched, small_cells, large_cells, hd,
    /// defects, backlit; ray-cast in 3D: 3d_above, 3d_table, 3d_deep, 3d_tilt, 3d_blur).
    #[arg(long, required_unless_present = "scene", conflicts_with = "scene")]
    pub preset: Option<String>,
    /// First seed; each seed is a different block, camera and lighting.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Directory to write into (created if missing).
    #[arg(long, required_unless_present = "scene", conflicts_with = "scene")]
    pub out: Option<PathBuf>,
    /// Write one calibration scene of seed `--seed` into this directory instead: board
    /// views, the table view, a recording of a block on the table through the same camera,
    /// the truth in the table board's millimetres and the true camera.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["count", "recording"])]
    pub scene: Option<PathBuf>,
    /// How many frames, with seeds `seed`, `seed + 1`, ... (with `--still`, frames of block
    /// `seed`).
    #[arg(long, default_value_t = 1)]
    pub count: u32,
    /// Frames of one block lying still on the table, each with its own sensor noise: what a
    /// camera over a block being cut sees, and what the block map fuses.
    #[arg(long, conflicts_with = "scene")]
    pub still: bool,
    /// With `--still`: a gantry hiding this fraction of the view's width crosses it once over
    /// the frames (entering after the first frame, gone by the last), so the map keeps the
    /// nodes it hides.
    #[arg(long, value_name = "FRACTION", requires = "still")]
    pub gantry: Option<f64>,
    /// Write a recording in this camera pixel format (GREY, YUYV, MJPEG) instead of PNG
    /// files: the frames as a camera would deliver them at 30 frames/s, each with its truth.
    #[arg(long, value_name = "FORMAT")]
    pub recording: Option<String>,
    /// Image size of a 3D preset or a scene, e.g. 640x480 (default 1280x960; a 3D preset's
    /// camera sees more of the block, at the same scale).
    #[arg(long, value_name = "WxH")]
    pub size: Option<String>,
}

/// Frame spacing of synthetic recordings: a 30 frames/s camera.
const FRAME_INTERVAL_US: u64 = 33_333;

pub fn main(args: Args) -> anyhow::Result<()> {
    use crate::tools::synth::{scene, scene3d, PRESETS};
    if let Some(dir) = &args.scene {
        let size = match &args.size {
            Some(text) => parse_size(text)?,
            None => scene::DEFAULT_SIZE,
        };
        if dir.join("block").exists() {
            return Err(crate::input_error(format!(
                "{}: already holds a scene; give an empty or new directory",
                dir.display()
            )));
        }
        let started = std::time::Instant::now();
        let written = scene::write(dir, args.seed, size)?;
        let mut block = crate::source::recording::Writer::create(&dir.join("block"))?;
        for (k, (image, truth)) in (0..).zip(&written.block_frames) {
            record(&mut block, PixelFormat::Grey, k, image, truth)?;
        }
        block.finish()?;
        let s = &written.scene;
        println!(
            "{}: scene {}: {}x{}, {:.3} mm/px, camera {:.0} mm up, tilt {:.1}°, k1 {:.3}, \
             block {:.1} mm, {} views of {}, {} frames of {} nodes, {:.1} s",
            dir.display(),
            s.seed,
            s.width,
            s.height,
            s.mm_per_px,
            s.camera_height_mm,
            s.tilt_deg,
            s.camera.k1,
            s.block_height_mm,
            s.view_poses.len(),
            s.board,
            scene::BLOCK_FRAMES,
            written.nodes,
            started.elapsed().as_secs_f64()
        );
        return Ok(());
    }
    let (Some(preset), Some(out)) = (args.preset.clone(), args.out.clone()) else {
        return Err(crate::input_error(
            "give --preset NAME and --out DIR, or --scene DIR",
        ));
    };
    let three_d = scene3d::PRESETS.contains(&preset.as_str());
    if !three_d && !PRESETS.contains(&preset.as_str()) {
        // Same message as the library's, before any directory is created.
        crate::tools::synth::render(&preset, args.seed)?;
    }
    let size = match &args.size {
        None => None,
        Some(_) if !three_d => {
            return Err(crate::input_error(format!(
                "--size: only the 3D presets ({}) take a size; `{}` has its own",
                scene3d::PRESETS.join(", "),
                preset
            )))
        }
        Some(text) => Some(parse_size(text)?),
    };
    if args.count == 0 {
        return Err(crate::input_error("--count: must be at least 1"));
    }
    if args.still && three_d {
        return Err(crate::input_error(format!(
            "--still: only the drawn presets ({}) make still sequences",
            PRESETS.join(", ")
        )));
    }
    if let Some(fraction) = args.gantry {
        if !(0.0..=0.9).contains(&fraction) {
            return Err(crate::input_error(format!(
                "--gantry {fraction}: a fraction of the view's width from 0 to 0.9"
            )));
        }
    }
    let mut still = match args.still {
        true => Some((
            crate::tools::synth::sequence::Block::new(&preset, args.seed)?,
            (0, 0),
        )),
        false => None,
    };
    std::fs::create_dir_all(&out).map_err(|e| {
        crate::input_error(format!("{}: cannot create directory: {e}", out.display()))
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
            Some((format, crate::source::recording::Writer::create(&out)?))
        }
    };
    for k in 0..u64::from(args.count) {
        // A still sequence is one block: every frame is of seed `--seed`.
        let seed = match still {
            Some(_) => args.seed,
            None => args.seed.checked_add(k).ok_or_else(|| {
                crate::input_error(format!("--seed: {} + {k} overflows", args.seed))
            })?,
        };
        let started = std::time::Instant::now();
        let (image, truth) = if let Some((block, size)) = still.as_mut() {
            let frame = block.render(&still_scene(k, args.count, args.gantry, *size))?;
            *size = (frame.0.width(), frame.0.height());
            frame
        } else if three_d {
            scene3d::render(&preset, seed, size)?
        } else {
            crate::tools::synth::render(&preset, seed)?
        };
        let render_ms = started.elapsed().as_secs_f64() * 1e3;
        if let Some((format, writer)) = recording.as_mut() {
            let bytes = record(writer, *format, k, &image, &truth)?;
            println!(
                "{}: frame {k} ({} seed {seed}): {} nodes, {} bytes",
                out.display(),
                preset,
                truth.nodes.len(),
                bytes
            );
            continue;
        }
        let stem = match still {
            Some(_) => format!("{preset}_{seed}_frame{k}"),
            None => format!("{preset}_{seed}"),
        };
        let png = out.join(format!("{stem}.png"));
        image
            .save(&png)
            .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", png.display()))?;
        if three_d {
            // The true camera beside the frame, so `--config STEM.camera.toml` gives the
            // recipe what a calibration would.
            let toml = out.join(format!("{stem}.camera.toml"));
            std::fs::write(&toml, scene3d::truth_calibration_toml(&truth)?)
                .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", toml.display()))?;
        }
        let json = out.join(format!("{stem}.truth.json"));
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

/// Appends `image` to `writer` as frame `k` of a camera delivering `format` at 30 frames/s,
/// with its truth; returns the frame's size in bytes.
fn record(
    writer: &mut crate::source::recording::Writer,
    format: PixelFormat,
    k: u64,
    image: &image::GrayImage,
    truth: &crate::tools::truth::Truth,
) -> anyhow::Result<usize> {
    let frame = RawFrame {
        seq: k,
        timestamp_us: k * FRAME_INTERVAL_US,
        format,
        width: image.width(),
        height: image.height(),
        data: crate::source::frame::encode(image, format),
    };
    writer.write(&frame, Some(truth))?;
    Ok(frame.data.len())
}

/// Frame `k` of `count` of a still block, under a gantry crossing the view if asked; the
/// first frame is always clear, and gives the view's `size` for the rest.
fn still_scene(
    k: u64,
    count: u32,
    gantry: Option<f64>,
    (width, height): (u32, u32),
) -> crate::tools::synth::sequence::Scene {
    use crate::tools::synth::sequence::{noisy, occluder_sweep};
    match gantry {
        Some(fraction) if fraction > 0.0 && k > 0 => {
            occluder_sweep(k, u64::from(count), width, height, fraction)
        }
        _ => noisy(k),
    }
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
