//! Tools the VM test scenarios need and busybox lacks:
//!
//! * `vmhelper raw GREY|YUYV OUT IN.png...` writes the frames of 8-bit grey PNG files as raw
//!   V4L2 buffers, one after the other, for `v4l2-ctl --stream-from` on vivid's output device;
//! * `vmhelper crop WIDTH HEIGHT IN.png OUT.png` writes the centre of an 8-bit grey PNG: the
//!   VM emulates the CPU, so the live scenario works on a part of the synthetic frame;
//! * `vmhelper board OUT.png FX RX RY RZ U V Z` draws a 9x6 chessboard (30 mm squares) on a
//!   640x480 grey frame as a pinhole camera of focal length FX sees it turned by the
//!   Rodrigues rotation (RX, RY, RZ) (radians), its centre at pixel (U, V) and Z mm away, for
//!   `calibrate --device`;
//! * `vmhelper match REF RUN [--tol PX] [--min-frames N] [--min-distinct N]` checks that every
//!   detection in RUN (the daemon's JSON lines) has the same nodes as one of the detections in
//!   REF (`honeycombd detect` on the frames that were looped): same count, each node within
//!   PX pixels of its counterpart, and that at least N different reference frames were seen
//!   (the picture did change). It prints one line saying what it found, and exits 1 on a
//!   mismatch.
//!
//! A detection is any JSON object with a `nodes` array of objects with `x` and `y`, wherever it
//! sits in the file, so the check does not depend on how a command wraps its results.

use serde_json::Value;
use std::io::Write;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.first().map(String::as_str) {
        Some("raw") => raw(&args[1..]),
        Some("crop") => crop(&args[1..]),
        Some("match") => match_nodes(&args[1..]),
        Some("board") => board(&args[1..]),
        _ => Err("usage: vmhelper raw GREY|YUYV OUT IN.png... | vmhelper crop W H IN.png OUT.png | vmhelper board OUT.png FX RX RY RZ U V Z | vmhelper match REF RUN [--tol PX] [--min-frames N] [--min-distinct N]".into()),
    };
    match result {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(line) => {
            println!("{line}");
            ExitCode::FAILURE
        }
    }
}

fn raw(args: &[String]) -> Result<String, String> {
    let [format, out, inputs @ ..] = args else {
        return Err("usage: vmhelper raw GREY|YUYV OUT IN.png...".into());
    };
    if inputs.is_empty() {
        return Err("vmhelper raw: no input PNG files".into());
    }
    let yuyv = match format.as_str() {
        "GREY" => false,
        "YUYV" => true,
        other => {
            return Err(format!(
                "vmhelper raw: format {other} is neither GREY nor YUYV"
            ))
        }
    };
    let mut sink = std::io::BufWriter::new(
        std::fs::File::create(out).map_err(|e| format!("{out}: cannot create: {e}"))?,
    );
    let mut size = (0, 0);
    for path in inputs {
        let (width, height, grey) = read_grey_png(path)?;
        if size != (0, 0) && size != (width, height) {
            return Err(format!(
                "{path}: {width}x{height}, but the first frame is {}x{}",
                size.0, size.1
            ));
        }
        size = (width, height);
        let written = if yuyv {
            // Y0 U Y1 V with neutral chroma: the grey image is exactly the Y plane.
            let packed: Vec<u8> = grey.iter().flat_map(|&y| [y, 128]).collect();
            sink.write_all(&packed)
        } else {
            sink.write_all(&grey)
        };
        written.map_err(|e| format!("{out}: cannot write: {e}"))?;
    }
    sink.flush()
        .map_err(|e| format!("{out}: cannot write: {e}"))?;
    Ok(format!(
        "{} {format} frames of {}x{} written to {out}",
        inputs.len(),
        size.0,
        size.1
    ))
}

fn crop(args: &[String]) -> Result<String, String> {
    let [width, height, input, output] = args else {
        return Err("usage: vmhelper crop WIDTH HEIGHT IN.png OUT.png".into());
    };
    let width: u32 = width.parse().map_err(|e| format!("WIDTH {width}: {e}"))?;
    let height: u32 = height
        .parse()
        .map_err(|e| format!("HEIGHT {height}: {e}"))?;
    let (full_width, full_height, grey) = read_grey_png(input)?;
    if width == 0 || height == 0 || width > full_width || height > full_height {
        return Err(format!(
            "{input}: {full_width}x{full_height} has no {width}x{height} part"
        ));
    }
    let (left, top) = ((full_width - width) / 2, (full_height - height) / 2);
    let part: Vec<u8> = (top..top + height)
        .flat_map(|y| {
            let start = (y * full_width + left) as usize;
            grey[start..start + width as usize].iter().copied()
        })
        .collect();
    write_grey_png(output, width, height, &part)?;
    Ok(format!(
        "{output}: {width}x{height} from ({left}, {top}) of {input}"
    ))
}

fn write_grey_png(output: &str, width: u32, height: u32, grey: &[u8]) -> Result<(), String> {
    let file =
        std::fs::File::create(output).map_err(|e| format!("{output}: cannot create: {e}"))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    encoder
        .write_header()
        .and_then(|mut writer| writer.write_image_data(grey))
        .map_err(|e| format!("{output}: cannot write: {e}"))
}

fn board(args: &[String]) -> Result<String, String> {
    const USAGE: &str = "usage: vmhelper board OUT.png FX RX RY RZ U V Z";
    let [output, numbers @ ..] = args else {
        return Err(USAGE.into());
    };
    let v: Vec<f64> = numbers
        .iter()
        .map(|n| n.parse().map_err(|e| format!("{n}: {e}")))
        .collect::<Result<_, String>>()?;
    let [fx, rx, ry, rz, u0, v0, z0] = v[..] else {
        return Err(USAGE.into());
    };
    // Rodrigues: R = I cos θ + (1 − cos θ) k kᵀ + sin θ [k]×.
    let theta = (rx * rx + ry * ry + rz * rz).sqrt();
    let k = if theta > 0.0 {
        [rx / theta, ry / theta, rz / theta]
    } else {
        [1.0, 0.0, 0.0]
    };
    let (c, s) = (theta.cos(), theta.sin());
    let cross = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]];
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            let eye = if i == j { c } else { 0.0 };
            r[i][j] = eye + (1.0 - c) * k[i] * k[j] + s * cross[i][j];
        }
    }
    let (width, height, square, cols, rows) = (640u32, 480u32, 30.0, 9.0, 6.0);
    let (cx, cy) = (f64::from(width - 1) / 2.0, f64::from(height - 1) / 2.0);
    // t puts the board's centre (between its inner corners) on the ray through (U, V) at Z.
    let middle = [
        (cols - 1.0) * square / 2.0,
        (rows - 1.0) * square / 2.0,
        0.0,
    ];
    let ray = [(u0 - cx) / fx * z0, (v0 - cy) / fx * z0, z0];
    let t: Vec<f64> = (0..3)
        .map(|i| ray[i] - (0..3).map(|j| r[i][j] * middle[j]).sum::<f64>())
        .collect();
    // The camera centre in the board frame, −Rᵀt.
    let centre: Vec<f64> = (0..3)
        .map(|j| -(0..3).map(|i| r[i][j] * t[i]).sum::<f64>())
        .collect();
    let shade = |u: f64, v: f64| -> f64 {
        let ray = [(u - cx) / fx, (v - cy) / fx, 1.0];
        let d: Vec<f64> = (0..3)
            .map(|j| (0..3).map(|i| r[i][j] * ray[i]).sum::<f64>())
            .collect();
        let along = -centre[2] / d[2];
        if !(along.is_finite() && along > 0.0) {
            return 100.0;
        }
        let (bx, by) = (centre[0] + along * d[0], centre[1] + along * d[1]);
        let (qx, qy) = (bx / square, by / square);
        // Squares from −1 to cols (rows) around the inner corners, a white margin of half a
        // square, then the table.
        if qx < -1.5 || qy < -1.5 || qx > cols + 0.5 || qy > rows + 0.5 {
            100.0
        } else if qx < -1.0 || qy < -1.0 || qx > cols || qy > rows {
            220.0
        } else if (qx.floor() + qy.floor()) as i64 % 2 == 0 {
            30.0
        } else {
            220.0
        }
    };
    let n = 3;
    let grey: Vec<u8> = (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| {
            let mut sum = 0.0;
            for a in 0..n {
                for b in 0..n {
                    let du = (f64::from(a) + 0.5) / f64::from(n) - 0.5;
                    let dv = (f64::from(b) + 0.5) / f64::from(n) - 0.5;
                    sum += shade(f64::from(x) + du, f64::from(y) + dv);
                }
            }
            (sum / f64::from(n * n)).round() as u8
        })
        .collect();
    write_grey_png(output, width, height, &grey)?;
    Ok(format!(
        "{output}: 9x6 board turned ({rx}, {ry}, {rz}), centre at ({u0}, {v0}), {z0} mm away"
    ))
}

/// Reads an 8-bit grey PNG; anything else is refused, because converting colour here could
/// give other grey values than the daemon's own decoding of the same file.
fn read_grey_png(path: &str) -> Result<(u32, u32, Vec<u8>), String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{path}: cannot open: {e}"))?;
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("{path}: not a PNG: {e}"))?;
    let (color, depth) = reader.output_color_type();
    if color != png::ColorType::Grayscale || depth != png::BitDepth::Eight {
        return Err(format!(
            "{path}: {color:?} {depth:?} PNG, expected 8-bit grey"
        ));
    }
    let mut buf = vec![0; reader.output_buffer_size().ok_or("PNG too large")?];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("{path}: corrupt PNG: {e}"))?;
    let row = info.line_size;
    let width = info.width as usize;
    let grey = buf
        .chunks_exact(row)
        .take(info.height as usize)
        .flat_map(|line| line[..width].iter().copied())
        .collect();
    Ok((info.width, info.height, grey))
}

type Nodes = Vec<(f64, f64)>;

/// Every object with a `nodes` array, in document order.
fn detections(value: &Value, found: &mut Vec<Nodes>) {
    match value {
        Value::Object(map) => {
            if let Some(Value::Array(nodes)) = map.get("nodes") {
                let points = nodes
                    .iter()
                    .filter_map(|n| Some((n.get("x")?.as_f64()?, n.get("y")?.as_f64()?)))
                    .collect();
                found.push(points);
            } else {
                map.values().for_each(|v| detections(v, found));
            }
        }
        Value::Array(items) => items.iter().for_each(|v| detections(v, found)),
        _ => {}
    }
}

/// Detections of a JSON file or of a JSON-lines file.
fn read_detections(path: &str) -> Result<Vec<Nodes>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{path}: cannot read: {e}"))?;
    let mut found = Vec::new();
    if let Ok(value) = serde_json::from_str::<Value>(&text) {
        detections(&value, &mut found);
        return Ok(found);
    }
    for (n, line) in text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
    {
        let value: Value =
            serde_json::from_str(line).map_err(|e| format!("{path}:{}: not JSON: {e}", n + 1))?;
        detections(&value, &mut found);
    }
    Ok(found)
}

/// The largest distance from a node of `a` to its nearest unused node of `b`, or `None` when
/// the counts differ.
fn worst_offset(a: &Nodes, b: &Nodes) -> Option<f64> {
    if a.len() != b.len() {
        return None;
    }
    let mut used = vec![false; b.len()];
    let mut worst: f64 = 0.0;
    for &(x, y) in a {
        let (best, d) = b
            .iter()
            .enumerate()
            .filter(|(i, _)| !used[*i])
            .map(|(i, &(bx, by))| (i, ((bx - x).powi(2) + (by - y).powi(2)).sqrt()))
            .min_by(|p, q| p.1.total_cmp(&q.1))?;
        used[best] = true;
        worst = worst.max(d);
    }
    Some(worst)
}

fn match_nodes(args: &[String]) -> Result<String, String> {
    let [reference, run, options @ ..] = args else {
        return Err(
            "usage: vmhelper match REF RUN [--tol PX] [--min-frames N] [--min-distinct N]".into(),
        );
    };
    let mut tol = 0.5;
    let mut min_frames = 1;
    let mut min_distinct = 1;
    let mut rest = options.iter();
    while let Some(option) = rest.next() {
        let mut value = |name: &str| rest.next().ok_or(format!("{name} needs a value")).cloned();
        match option.as_str() {
            "--tol" => tol = value("--tol")?.parse().map_err(|e| format!("--tol: {e}"))?,
            "--min-frames" => {
                min_frames = value("--min-frames")?
                    .parse()
                    .map_err(|e| format!("--min-frames: {e}"))?
            }
            "--min-distinct" => {
                min_distinct = value("--min-distinct")?
                    .parse()
                    .map_err(|e| format!("--min-distinct: {e}"))?
            }
            other => return Err(format!("unknown option {other}")),
        }
    }
    let refs = read_detections(reference)?;
    if refs.is_empty() || refs.iter().all(|r| r.is_empty()) {
        return Err(format!("{reference}: no reference nodes"));
    }
    let live = read_detections(run)?;
    if live.len() < min_frames {
        return Err(format!(
            "{run}: {} frames with nodes, expected at least {min_frames}",
            live.len()
        ));
    }
    let mut seen = vec![0usize; refs.len()];
    let mut worst: f64 = 0.0;
    for (n, nodes) in live.iter().enumerate() {
        let best = refs
            .iter()
            .enumerate()
            .filter_map(|(i, r)| Some((i, worst_offset(nodes, r)?)))
            .min_by(|p, q| p.1.total_cmp(&q.1));
        match best {
            Some((i, d)) if d <= tol => {
                seen[i] += 1;
                worst = worst.max(d);
            }
            Some((i, d)) => {
                return Err(format!(
                    "live frame {n}: {} nodes like reference frame {i}, but a node is {d:.2} px off (> {tol})",
                    nodes.len()
                ))
            }
            None => {
                let counts: Vec<usize> = refs.iter().map(Vec::len).collect();
                return Err(format!(
                    "live frame {n}: {} nodes, the reference frames have {counts:?}",
                    nodes.len()
                ));
            }
        }
    }
    let distinct = seen.iter().filter(|&&s| s > 0).count();
    if distinct < min_distinct {
        return Err(format!(
            "the {} live frames show only {distinct} of the {} reference frames (seen {seen:?} times), expected at least {min_distinct}",
            live.len(),
            refs.len()
        ));
    }
    let nodes: Vec<usize> = refs.iter().map(Vec::len).collect();
    Ok(format!(
        "{} live frames match the {} reference frames ({nodes:?} nodes, each seen {seen:?} times), worst offset {worst:.3} px",
        live.len(),
        refs.len()
    ))
}
