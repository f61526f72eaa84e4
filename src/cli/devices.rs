//! `honeycombd devices`: the V4L2 devices of this machine with their driver, card, stable
//! links, capture formats with sizes and frame rates, and controls with ranges and values.

use crate::source::camera::{query_controls, query_formats};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Only these devices (default: every /dev/video*).
    pub devices: Vec<PathBuf>,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let named = !args.devices.is_empty();
    let devices = if named { args.devices } else { video_nodes() };
    if devices.is_empty() {
        println!("no V4L2 devices (/dev/video*)");
        return Ok(());
    }
    // A node found by the scan that cannot be described is a line of the listing; a device
    // the user named that is no camera is bad input, reported once the others are listed.
    let mut failures = Vec::new();
    for path in devices {
        match describe(&path) {
            Ok(text) => print!("{text}"),
            Err(line) if named => failures.push(line),
            Err(line) => print!("{line}\n\n"),
        }
    }
    match failures.len() {
        0 => Ok(()),
        1 => Err(crate::input_error(failures.remove(0))),
        n => Err(crate::input_error(format!(
            "{n} devices failed; first: {}",
            failures[0]
        ))),
    }
}

/// `/dev/video*` in numeric order.
fn video_nodes() -> Vec<PathBuf> {
    let mut nodes: Vec<(u32, PathBuf)> = std::fs::read_dir("/dev")
        .map(|dir| {
            dir.filter_map(|e| e.ok())
                .filter_map(|e| {
                    let name = e.file_name().to_string_lossy().into_owned();
                    let n = name.strip_prefix("video")?.parse().ok()?;
                    Some((n, e.path()))
                })
                .collect()
        })
        .unwrap_or_default();
    nodes.sort();
    nodes.into_iter().map(|(_, p)| p).collect()
}

/// Links in /dev/v4l/by-id and by-path that point at `path`.
fn stable_links(path: &Path) -> Vec<PathBuf> {
    let Ok(target) = std::fs::canonicalize(path) else {
        return Vec::new();
    };
    let mut links = Vec::new();
    for dir in ["/dev/v4l/by-id", "/dev/v4l/by-path"] {
        for entry in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            if std::fs::canonicalize(entry.path()).is_ok_and(|t| t == target) {
                links.push(entry.path());
            }
        }
    }
    links.sort();
    links
}

/// The text block for one device, or the one line saying why it cannot be described.
fn describe(path: &Path) -> Result<String, String> {
    use std::fmt::Write;
    let mut out = String::new();
    let device = match v4l::Device::with_path(path) {
        Ok(d) => d,
        Err(e) => return Err(format!("{}: cannot open: {e}", path.display())),
    };
    let caps = match device.query_caps() {
        Ok(c) => c,
        Err(e) => return Err(format!("{}: not a V4L2 device: {e}", path.display())),
    };
    let _ = writeln!(
        out,
        "{}: {} (driver {}, bus {})",
        path.display(),
        caps.card,
        caps.driver,
        caps.bus
    );
    for link in stable_links(path) {
        let _ = writeln!(out, "  link: {}", link.display());
    }
    let capture = caps
        .capabilities
        .contains(v4l::capability::Flags::VIDEO_CAPTURE);
    let _ = writeln!(out, "  capabilities: {}", caps.capabilities);
    if !capture {
        let _ = writeln!(out, "  not a single-plane capture device\n");
        return Ok(out);
    }
    match query_formats(&device) {
        Ok(formats) => {
            let _ = writeln!(out, "  formats:");
            for f in formats {
                let usable = crate::source::frame::PixelFormat::from_fourcc(
                    f.fourcc.as_bytes().try_into().unwrap_or_default(),
                )
                .map(|p| format!(" = {p}"))
                .unwrap_or_else(|| " (not decoded by honeycombd)".into());
                let _ = writeln!(out, "    {} {}{usable}", f.fourcc, f.description);
                for (size, rates) in f.sizes {
                    if rates.is_empty() {
                        let _ = writeln!(out, "      {size}");
                    } else {
                        let _ = writeln!(out, "      {size} @ {} fps", rates.join(", "));
                    }
                }
            }
        }
        Err(e) => {
            let _ = writeln!(out, "  formats: cannot list: {e}");
        }
    }
    let controls = query_controls(device.handle().fd());
    let _ = writeln!(out, "  controls (config name: value, range, default):");
    for c in controls {
        let value = c.value.map(|v| v.to_string()).unwrap_or_else(|| "?".into());
        let mut flags = String::new();
        if c.read_only {
            flags.push_str(" read-only");
        }
        if c.inactive {
            flags.push_str(" inactive");
        }
        let _ = write!(
            out,
            "    {}: {value} ({} {}..={} step {}, default {}){flags}",
            c.name, c.kind, c.minimum, c.maximum, c.step, c.default
        );
        if !c.menu.is_empty() {
            let items: Vec<String> = c.menu.iter().map(|(i, n)| format!("{i}={n}")).collect();
            let _ = write!(out, " [{}]", items.join(", "));
        }
        out.push('\n');
    }
    out.push('\n');
    Ok(out)
}
