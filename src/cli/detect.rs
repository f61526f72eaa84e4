//! `honeycombd detect`: runs a recipe on image files and writes the detection JSON (see
//! `docs/json.md`), optionally with stage timings, every intermediate stage image and an
//! overlay of the result.

use crate::recipe::{self, Trace};
use anyhow::Context;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// PNG, JPEG or PGM images.
    #[arg(required = true)]
    pub images: Vec<PathBuf>,
    #[command(flatten)]
    pub recipe: super::RecipeArg,
    #[command(flatten)]
    pub config: super::ConfigArg,
    /// Write the JSON here (`-` for stdout, the default).
    #[arg(long)]
    pub json: Option<String>,
    /// Draw the result on the frame and write it here (PNG). With several images, each is
    /// written as PATH-STEM.png beside it.
    #[arg(long)]
    pub overlay: Option<PathBuf>,
    /// Write every intermediate stage image into this directory as STEM.STAGE.png.
    #[arg(long)]
    pub stages: Option<PathBuf>,
    /// Add per-stage times (`timings_ms`) to the JSON.
    #[arg(long)]
    pub timings: bool,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let config = args.config.load()?;
    let mut detector = recipe::detector(&config.recipe, args.recipe.name.as_deref())?;
    let mapping = config.mapping()?.current();
    if let Some(overlay) = args.overlay.as_ref().filter(|p| p.is_dir()) {
        return Err(crate::input_error(format!(
            "--overlay {}: is a directory; give the PNG file to write",
            overlay.display()
        )));
    }
    if let Some(dir) = &args.stages {
        std::fs::create_dir_all(dir).map_err(|e| {
            crate::input_error(format!(
                "{}: cannot create stages directory: {e}",
                dir.display()
            ))
        })?;
    }
    let several = args.images.len() > 1;
    let mut results = Vec::new();
    let mut failures = Vec::new();
    for path in &args.images {
        let gray = match super::read_image(path, &config) {
            Ok(g) => g,
            Err(e) => {
                failures.push(e);
                continue;
            }
        };
        let mut trace = Trace {
            collect_images: args.stages.is_some(),
            collect_timings: args.timings,
            ..Trace::default()
        };
        let started = Instant::now();
        if let Err(e) = mapping.check_image_size(gray.width(), gray.height()) {
            failures.push(crate::input_error(format!("{}: {e}", path.display())));
            continue;
        }
        let mut detection = detector.detect(&gray, &mut trace);
        mapping.fill_mm(&mut detection);
        let total_ms = started.elapsed().as_secs_f64() * 1e3;

        let mut object = serde_json::to_value(&detection)?;
        let map = object
            .as_object_mut()
            .expect("a detection serialises to an object");
        map.insert("image".into(), path.display().to_string().into());
        if args.timings {
            let mut timings = serde_json::Map::new();
            for (stage, ms) in &trace.timings_ms {
                timings.insert(stage.clone(), rounded(*ms));
            }
            timings.insert("total".into(), rounded(total_ms));
            map.insert("timings_ms".into(), timings.into());
        }
        results.push(object);

        let stem = path
            .file_stem()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        if let Some(dir) = &args.stages {
            for (stage, img) in &trace.images {
                let out = dir.join(format!("{stem}.{stage}.png"));
                img.save(&out).map_err(|e| {
                    crate::input_error(format!("{}: cannot write: {e}", out.display()))
                })?;
            }
        }
        if let Some(overlay) = &args.overlay {
            let out = if several {
                beside(overlay, &stem)
            } else {
                overlay.clone()
            };
            let scene = crate::sink::overlay::Scene {
                detection: &detection,
                map: None,
                map_status: None,
                unfused_frames: 0,
                mapping: Some(&mapping),
            };
            crate::sink::overlay::draw_scene(&gray, &scene)
                .save(&out)
                .map_err(|e| {
                    crate::input_error(format!("{}: cannot write overlay: {e}", out.display()))
                })?;
        }
    }

    // Whatever was detected is written even when some images failed; the failure follows.
    if !results.is_empty() || failures.is_empty() {
        let json = if several {
            serde_json::Value::Array(results)
        } else {
            results.pop().unwrap_or_default()
        };
        write_json(args.json.as_deref(), &json)?;
    }
    match failures.len() {
        0 => Ok(()),
        1 => Err(failures.remove(0)),
        n => {
            let first = failures.remove(0);
            Err(crate::input_error(format!(
                "{n} images failed; first: {first:#}"
            )))
        }
    }
}

/// Milliseconds to three decimals: timings are noisy below a microsecond anyway.
fn rounded(ms: f64) -> serde_json::Value {
    ((ms * 1e3).round() / 1e3).into()
}

/// `overlay.png` + `clean_1` → `overlay-clean_1.png`.
fn beside(path: &Path, stem: &str) -> PathBuf {
    let base = path.file_stem().unwrap_or_default().to_string_lossy();
    path.with_file_name(format!("{base}-{stem}.png"))
}

fn write_json(target: Option<&str>, json: &serde_json::Value) -> anyhow::Result<()> {
    let mut text = serde_json::to_string(json)?;
    text.push('\n');
    match target {
        None | Some("-") => {
            let mut out = std::io::stdout().lock();
            out.write_all(text.as_bytes())
                .context("writing JSON to stdout")?;
        }
        Some(path) => {
            // A path that cannot be created is a bad value (exit 2); a file that then cannot
            // be written (a full disk) fails like stdout does (exit 1).
            let mut file = std::fs::File::create(path)
                .map_err(|e| crate::input_error(format!("{path}: cannot create: {e}")))?;
            file.write_all(text.as_bytes())
                .with_context(|| format!("{path}: cannot write JSON"))?;
        }
    }
    Ok(())
}
