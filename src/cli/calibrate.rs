//! `honeycombd calibrate`: the lens and the table from photographs of a chessboard. Prints
//! the reprojection RMS, each view's worst corner and the image regions that had no corner,
//! and writes the `[calibration]` section (TOML, ready for the config).

use crate::calib::corners::{find_grid, FoundGrid};
use crate::calib::solve::{calibrate, View};
use crate::calib::CalibrationConfig;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The board: `chessboard:COLSxROWS:SQUARE_MM`, COLS × ROWS inner corners.
    #[arg(long)]
    pub board: String,
    /// The view of the board lying flat on the table (default: the first frame); it must show
    /// the whole board.
    #[arg(long)]
    pub table: Option<PathBuf>,
    /// Write the `[calibration]` section here (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Board views, tilted in several directions, covering the image corners too.
    #[arg(required = true)]
    pub frames: Vec<PathBuf>,
}

/// A board given as `chessboard:COLSxROWS:SQUARE_MM`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSpec {
    pub cols: i32,
    pub rows: i32,
    pub square_mm: f64,
}

impl std::str::FromStr for BoardSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<BoardSpec, String> {
        let bad = || {
            format!("--board {s}: expected chessboard:COLSxROWS:SQUARE_MM, e.g. chessboard:9x6:25")
        };
        let rest = s.strip_prefix("chessboard:").ok_or_else(bad)?;
        let (size, square) = rest.split_once(':').ok_or_else(bad)?;
        let (c, r) = size.split_once('x').ok_or_else(bad)?;
        let cols: i32 = c.parse().map_err(|_| bad())?;
        let rows: i32 = r.parse().map_err(|_| bad())?;
        let square_mm: f64 = square.parse().map_err(|_| bad())?;
        if !(2..=100).contains(&cols) || !(2..=100).contains(&rows) {
            return Err(format!("--board {s}: 2..=100 inner corners per side"));
        }
        if !(square_mm.is_finite() && square_mm > 0.0) {
            return Err(format!(
                "--board {s}: the square size must be a positive number of mm"
            ));
        }
        Ok(BoardSpec {
            cols,
            rows,
            square_mm,
        })
    }
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let board: BoardSpec = args.board.parse().map_err(crate::input_error)?;
    let table_path = args.table.clone().unwrap_or_else(|| args.frames[0].clone());
    let mut paths = vec![table_path.clone()];
    paths.extend(args.frames.iter().filter(|p| **p != table_path).cloned());
    let mut size = None;
    let mut views = Vec::new();
    let mut names = Vec::new();
    for (k, path) in paths.iter().enumerate() {
        let image = super::read_image(path, &crate::daemon::config::Config::default())?;
        let dims = (image.width(), image.height());
        if *size.get_or_insert(dims) != dims {
            return Err(crate::input_error(format!(
                "{}: {}x{} pixels, the other views are {}x{}",
                path.display(),
                dims.0,
                dims.1,
                size.unwrap().0,
                size.unwrap().1
            )));
        }
        let grid = find_grid(&image);
        let found = grid.as_ref().map_or(0, |g| g.corners.len());
        let fits = |g: &FoundGrid| {
            (g.cols <= board.cols && g.rows <= board.rows)
                || (g.cols <= board.rows && g.rows <= board.cols)
        };
        let grid = match grid {
            // A grid larger than the board in another view is a labelling gone astray (the
            // grid grown along a diagonal); the table view decides whether the size is wrong.
            Some(g) if !fits(&g) && k > 0 => {
                eprintln!(
                    "{}: {}x{} corners labelled, more than the board has: skipped",
                    path.display(),
                    g.cols,
                    g.rows
                );
                continue;
            }
            Some(g) if !fits(&g) => {
                return Err(crate::input_error(format!(
                    "{}: a grid of {}x{} inner corners is seen, larger than the board's {}x{}",
                    path.display(),
                    g.cols,
                    g.rows,
                    board.cols,
                    board.rows
                )))
            }
            Some(g) if k == 0 => g.as_whole_board(board.cols, board.rows).ok_or_else(|| {
                crate::input_error(format!(
                    "{}: the table view must show the whole {}x{} board; {} of its {} corners \
                     were found",
                    path.display(),
                    board.cols,
                    board.rows,
                    g.corners.len(),
                    board.cols * board.rows
                ))
            })?,
            Some(g) if g.corners.len() >= 6 => g,
            _ if k == 0 => {
                return Err(crate::input_error(format!(
                    "{}: board not found in the table view ({found} corners found)",
                    path.display()
                )))
            }
            _ => {
                eprintln!(
                    "{}: board not found ({found} corners found), skipped",
                    path.display()
                );
                continue;
            }
        };
        views.push(View {
            board: grid
                .corners
                .iter()
                .map(|c| {
                    [
                        f64::from(c.i) * board.square_mm,
                        f64::from(c.j) * board.square_mm,
                    ]
                })
                .collect(),
            pixels: grid.corners.iter().map(|c| c.px).collect(),
        });
        names.push(path.clone());
    }
    let (width, height) = size.expect("at least one frame");
    let solution = calibrate(width, height, &views)
        .map_err(|e| crate::input_error(format!("calibration: {e}")))?;
    eprintln!(
        "{} views, {} corners, reprojection RMS {:.3} px",
        views.len(),
        views.iter().map(|v| v.board.len()).sum::<usize>(),
        solution.rms_px
    );
    for ((name, view), e) in names.iter().zip(&views).zip(&solution.per_view) {
        let p = view.pixels[e.worst];
        eprintln!(
            "  {}: {} corners, RMS {:.3} px, worst {:.3} px at ({:.1}, {:.1})",
            name.display(),
            view.board.len(),
            e.rms_px,
            e.worst_px,
            p[0],
            p[1]
        );
    }
    let empty = empty_regions(width, height, &views);
    if empty.is_empty() {
        eprintln!("every ninth of the image had corners");
    } else {
        eprintln!(
            "no corners in the {} of the image: add views there",
            empty.join(", ")
        );
    }
    let section = CalibrationConfig {
        camera: Some(solution.camera),
        table: Some(solution.poses[0]),
        ..CalibrationConfig::default()
    };
    section
        .validate()
        .map_err(|i| crate::input_error(format!("calibration: {i}")))?;
    let text = section_toml(&section, solution.rms_px, &names[0])?;
    match &args.out {
        Some(path) => write_file(path, &text)?,
        None => print!("{text}"),
    }
    Ok(())
}

/// The ninths of the image (3 × 3) no corner of any view fell in, by name.
fn empty_regions(width: u32, height: u32, views: &[View]) -> Vec<&'static str> {
    const NAMES: [&str; 9] = [
        "top left",
        "top",
        "top right",
        "left",
        "middle",
        "right",
        "bottom left",
        "bottom",
        "bottom right",
    ];
    let mut seen = [false; 9];
    for p in views.iter().flat_map(|v| &v.pixels) {
        let cx = ((p[0] + 0.5) * 3.0 / f64::from(width)).clamp(0.0, 2.0) as usize;
        let cy = ((p[1] + 0.5) * 3.0 / f64::from(height)).clamp(0.0, 2.0) as usize;
        seen[cy * 3 + cx] = true;
    }
    (0..9).filter(|&k| !seen[k]).map(|k| NAMES[k]).collect()
}

fn section_toml(section: &CalibrationConfig, rms: f64, table: &Path) -> anyhow::Result<String> {
    // Only the camera form's keys: the scale form's defaults would only confuse a reader.
    #[derive(serde::Serialize)]
    struct Section<'a> {
        block_height_mm: f64,
        camera: &'a Option<crate::calib::model::Camera>,
        table: &'a Option<crate::calib::model::Pose>,
    }
    #[derive(serde::Serialize)]
    struct Wrapper<'a> {
        calibration: Section<'a>,
    }
    let body = toml::to_string(&Wrapper {
        calibration: Section {
            block_height_mm: section.block_height_mm,
            camera: &section.camera,
            table: &section.table,
        },
    })?;
    Ok(format!(
        "# Written by honeycombd calibrate: reprojection RMS {rms:.3} px; table view {}.\n\
         # Millimetres are in the table board's frame until [calibration.machine] is added\n\
         # (docs/calibration.md); set block_height_mm to the block's height.\n{body}",
        table.display()
    ))
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text)
        .map_err(|e| crate::input_error(format!("{}: cannot write: {e}", path.display())))
}
