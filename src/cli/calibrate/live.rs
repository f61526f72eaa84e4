//! `calibrate --device`: the views from a live camera. The first frame that shows the whole
//! board is the table view; after it a frame is kept when the board is held still (seen alike
//! in two frames in a row, so a moving, blurred board is never kept) and is seen unlike in
//! every view kept so far ([`Chooser`]): elsewhere in the image, nearer or farther, or tilted
//! another way. Progress (views kept, which ninths of the image have had corners) is printed
//! as views are kept, until there are enough; Ctrl-C solves with the views kept so far.

use super::{empty_ninths, judge, view_of, Args, BoardSpec, Kept, Verdict, NINTHS};
use crate::calib::corners::FoundGrid;
use crate::source::camera::{Camera, CameraConfig};
use crate::source::{Next, Source};
use image::GrayImage;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Opens the camera with the config's `[camera]` settings on `device` and collects views.
pub fn capture(args: &Args, device: &Path, board: BoardSpec) -> anyhow::Result<Vec<Kept>> {
    let config = args.config.load()?;
    let camera = CameraConfig {
        device: device.to_path_buf(),
        ..config.camera.clone()
    };
    let mut source = Camera::open(&camera)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))?;
    }
    eprintln!(
        "calibrate: {} {}x{}: lay the {}x{} board flat on the table, whole in view (Ctrl-C \
         solves with the views kept so far)",
        device.display(),
        camera.width,
        camera.height,
        board.cols,
        board.rows
    );
    let kept = collect(
        &mut source,
        board,
        args.views as usize,
        &stop,
        |line: &str| eprintln!("{line}"),
    )?;
    let why = if stop.load(Ordering::Relaxed) {
        "stopped"
    } else {
        "enough views"
    };
    eprintln!("calibrate: {why}; solving with {} views", kept.len());
    Ok(kept)
}

/// Takes frames from `source` until the [`Chooser`] has enough views, the source ends or
/// `stop` is set, and returns the views kept (the table view first). `progress` gets one line
/// per view kept and, at most every few seconds, what the table view still lacks.
pub fn collect(
    source: &mut dyn Source,
    board: BoardSpec,
    views: usize,
    stop: &AtomicBool,
    mut progress: impl FnMut(&str),
) -> anyhow::Result<Vec<Kept>> {
    let mut chooser = Chooser::new(board, views);
    while !stop.load(Ordering::Relaxed) && !chooser.enough() {
        match source.next()? {
            Next::Frame(raw) => match raw.to_gray() {
                Ok(gray) => {
                    if let Some(line) = chooser.offer(gray)? {
                        progress(&line);
                    }
                }
                Err(e) => log::debug!("frame {}: {e}", raw.seq),
            },
            Next::Bad { .. } | Next::Idle => {}
            Next::End => break,
        }
    }
    Ok(chooser.kept)
}

/// Where and how a board is seen, in numbers that compare across views whatever the grid's
/// labels (a partial board's labels start wherever its grid was grown from): the centre of
/// its corners as a share of the image, the log of its corner spacing (near or far), and how
/// the spacing grows across the image in x and y (which way it is tilted).
type Look = [f64; 5];

/// A view is new when it differs from every kept one by at least this much: about a tenth
/// of the image in place, a tenth in size, or 6° of tilt.
const NOVEL: f64 = 0.1;
/// Two frames in a row this alike show a board held still.
const STILL: f64 = 0.01;
/// How often the table view's hint is repeated while it is not found.
const HINT_EVERY: Duration = Duration::from_secs(3);

/// Chooses the views to keep from frames in order (see the module doc).
pub struct Chooser {
    board: BoardSpec,
    wanted: usize,
    pub kept: Vec<Kept>,
    looks: Vec<Look>,
    /// The look of the last frame with the board, to tell a board held still.
    last: Option<Look>,
    size: Option<(u32, u32)>,
    hinted: Option<Instant>,
}

impl Chooser {
    pub fn new(board: BoardSpec, wanted: usize) -> Chooser {
        Chooser {
            board,
            wanted,
            kept: Vec::new(),
            looks: Vec::new(),
            last: None,
            size: None,
            hinted: None,
        }
    }

    /// Enough views: as many as wanted once every ninth of the image has had corners, or
    /// twice as many when some ninth never gets any.
    pub fn enough(&self) -> bool {
        let n = self.kept.len();
        n >= 2 * self.wanted || (n >= self.wanted && self.empty_ninths().is_empty())
    }

    fn empty_ninths(&self) -> Vec<usize> {
        let views: Vec<_> = self
            .kept
            .iter()
            .map(|k| view_of(&k.grid, self.board))
            .collect();
        let (w, h) = self.size.unwrap_or((1, 1));
        empty_ninths(w, h, &views)
    }

    /// Looks at one frame; a progress line when it was kept (or a hint is due). An error
    /// only for what cannot get better: a frame of another size, a board larger than given.
    pub fn offer(&mut self, gray: GrayImage) -> anyhow::Result<Option<String>> {
        let dims = (gray.width(), gray.height());
        if *self.size.get_or_insert(dims) != dims {
            return Err(crate::input_error(format!(
                "the camera changed its image size from {}x{} to {}x{}",
                self.size.unwrap().0,
                self.size.unwrap().1,
                dims.0,
                dims.1
            )));
        }
        if is_noise(&gray) {
            self.last = None;
            return Ok(None);
        }
        let table = self.kept.is_empty();
        let grid = crate::calib::corners::find_grid(&gray);
        let grid = match judge(grid, self.board, table) {
            Ok(Verdict::Use(grid)) => grid,
            Ok(Verdict::Skip(_)) => {
                self.last = None;
                return Ok(None);
            }
            // A larger grid than the board is a wrong --board, whatever the view.
            Err(e) if e.contains("larger than the board") => {
                return Err(crate::input_error(format!("calibration: {e}")));
            }
            Err(e) => {
                self.last = None;
                let due = self.hinted.is_none_or(|t| t.elapsed() >= HINT_EVERY);
                if !due {
                    return Ok(None);
                }
                self.hinted = Some(Instant::now());
                return Ok(Some(format!("waiting for the table view: {e}")));
            }
        };
        let look = look(&grid, dims);
        let still = self.last.is_some_and(|l| distance(&l, &look) < STILL);
        self.last = Some(look);
        if !still || self.looks.iter().any(|l| distance(l, &look) < NOVEL) {
            return Ok(None);
        }
        let name = format!("view_{:02}", self.kept.len());
        let corners = grid.corners.len();
        self.kept.push(Kept {
            name: name.clone(),
            image: gray,
            grid,
        });
        self.looks.push(look);
        let empty = self.empty_ninths();
        let missing = if empty.is_empty() {
            String::new()
        } else {
            let names: Vec<&str> = empty.iter().map(|&k| NINTHS[k]).collect();
            format!("; none yet in the {}", names.join(", "))
        };
        let what = if table {
            "the table view; now hold the board tilted 15-40° in different directions, \
             covering the image corners too"
                .to_string()
        } else {
            format!("{corners} corners")
        };
        Ok(Some(format!(
            "{name} kept ({what}): {} of {} views, corners in {} of 9 ninths{missing}",
            self.kept.len(),
            self.wanted,
            9 - empty.len()
        )))
    }
}

/// Whether a frame is noise rather than a picture (a capture device without signal shows
/// that): neighbouring pixels differ by more than this many grey levels on average, where a
/// board seen through a lens, sensor noise and all, differs by a few. Corner finding on
/// noise costs many times what it costs on a picture, for nothing.
const NOISE_MEAN_STEP: f64 = 30.0;

fn is_noise(gray: &GrayImage) -> bool {
    let (w, h) = (gray.width() as usize, gray.height() as usize);
    let raw = gray.as_raw();
    let (mut sum, mut n) = (0u64, 0u64);
    // Every fourth row is plenty to tell.
    for row in raw.chunks_exact(w.max(1)).take(h).step_by(4) {
        for pair in row.windows(2) {
            sum += u64::from(pair[0].abs_diff(pair[1]));
            n += 1;
        }
    }
    n > 0 && sum as f64 / n as f64 > NOISE_MEAN_STEP
}

/// The [`Look`] of a grid in a `width` × `height` image.
fn look(grid: &FoundGrid, (width, height): (u32, u32)) -> Look {
    let (w, h) = (f64::from(width), f64::from(height));
    let at: std::collections::HashMap<(i32, i32), [f64; 2]> =
        grid.corners.iter().map(|c| ((c.i, c.j), c.px)).collect();
    // Each corner's spacing: the mean distance to its grid neighbours.
    let mut samples = Vec::with_capacity(grid.corners.len());
    for c in &grid.corners {
        let near: Vec<f64> = [(1, 0), (-1, 0), (0, 1), (0, -1)]
            .iter()
            .filter_map(|(di, dj)| at.get(&(c.i + di, c.j + dj)))
            .map(|p| (p[0] - c.px[0]).hypot(p[1] - c.px[1]))
            .collect();
        if !near.is_empty() {
            let spacing = near.iter().sum::<f64>() / near.len() as f64;
            samples.push((c.px[0] / w - 0.5, c.px[1] / h - 0.5, spacing.ln()));
        }
    }
    let n = samples.len().max(1) as f64;
    let (mx, my, ms) = samples.iter().fold((0.0, 0.0, 0.0), |a, s| {
        (a.0 + s.0 / n, a.1 + s.1 / n, a.2 + s.2 / n)
    });
    // ln spacing ≈ ms + gx (x - mx) + gy (y - my), least squares; the ridge keeps a board
    // seen as a single row of corners from an undetermined gradient.
    let (mut sxx, mut sxy, mut syy, mut sxs, mut sys) = (1e-4, 0.0, 1e-4, 0.0, 0.0);
    for (x, y, s) in &samples {
        let (dx, dy, ds) = (x - mx, y - my, s - ms);
        sxx += dx * dx;
        sxy += dx * dy;
        syy += dy * dy;
        sxs += dx * ds;
        sys += dy * ds;
    }
    let det = sxx * syy - sxy * sxy;
    let gx = (syy * sxs - sxy * sys) / det;
    let gy = (sxx * sys - sxy * sxs) / det;
    // A tilt of θ changes the spacing across the board by about tan θ of its extent seen
    // from the camera: the gradients are scaled to be ~0.1 for 6°.
    [mx, my, ms, gx / 10.0, gy / 10.0]
}

fn distance(a: &Look, b: &Look) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_told_from_a_picture() {
        // A hash of the position: neighbours differ by ~85 grey levels on average.
        let noise = GrayImage::from_fn(64, 32, |x, y| {
            let h = (x.wrapping_mul(2_654_435_761) ^ y.wrapping_mul(40_503))
                .wrapping_mul(2_246_822_519);
            image::Luma([(h >> 24) as u8])
        });
        assert!(is_noise(&noise));
        // Squares of 8 pixels with a little noise of their own.
        let board = GrayImage::from_fn(64, 32, |x, y| {
            let v = if (x / 8 + y / 8) % 2 == 0 { 30 } else { 220 };
            image::Luma([v + ((x * 7 + y * 3) % 5) as u8])
        });
        assert!(!is_noise(&board));
    }
}
