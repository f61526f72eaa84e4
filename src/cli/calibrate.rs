//! `honeycombd calibrate`: the lens and the table from photographs of a chessboard, or from a
//! live camera ([`live`]). Prints the reprojection RMS, each view's worst corner and the image
//! regions that had no corner, writes the `[calibration]` section (TOML, ready for the config)
//! and, with `--overlay DIR`, a picture per view of the corners found against where the
//! solution puts them, and one of where all views had corners.

pub mod live;

use crate::calib::corners::{find_grid, FoundGrid};
use crate::calib::solve::{calibrate, Solution, View};
use crate::calib::CalibrationConfig;
use crate::sink::overlay::{self, Span, WHITE};
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_cross_mut, draw_hollow_circle_mut, draw_line_segment_mut};
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The board: `chessboard:COLSxROWS:SQUARE_MM`, COLS × ROWS inner corners.
    #[arg(long)]
    pub board: String,
    /// The view of the board lying flat on the table (default: the first frame); it must show
    /// the whole board.
    #[arg(long, conflicts_with = "device")]
    pub table: Option<PathBuf>,
    /// Write the `[calibration]` section here (default: stdout).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write VIEW.overlay.png for each view (corners found green, where the solution
    /// reprojects them red, the error magnified in yellow) and coverage.png into DIR.
    #[arg(long, value_name = "DIR")]
    pub overlay: Option<PathBuf>,
    /// Calibrate from this camera instead of files (the config's `[camera]` settings): the
    /// first frame showing the whole board is the table view, then a frame is kept whenever
    /// the board, held still, is seen unlike in the views kept so far.
    #[arg(long, value_name = "DEV", conflicts_with = "frames")]
    pub device: Option<PathBuf>,
    /// With `--device`: views to keep (the table view included) before solving, once every
    /// ninth of the image has had corners (Ctrl-C solves with the views kept so far).
    #[arg(long, value_name = "N", default_value_t = 15,
          value_parser = clap::value_parser!(u32).range(3..=100))]
    pub views: u32,
    #[command(flatten)]
    pub config: super::ConfigArg,
    /// Board views, tilted in several directions, covering the image corners too.
    #[arg(required_unless_present = "device")]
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

/// A view the calibration uses: its name (a file's stem, or `view_NN` from a camera), the
/// frame and the board's corners in it (board labels in the table view's frame for that one).
pub struct Kept {
    pub name: String,
    pub image: GrayImage,
    pub grid: FoundGrid,
}

pub fn main(args: Args) -> anyhow::Result<()> {
    let board: BoardSpec = args.board.parse().map_err(crate::input_error)?;
    if let Some(dir) = &args.overlay {
        std::fs::create_dir_all(dir).map_err(|e| {
            crate::input_error(format!("{}: cannot create directory: {e}", dir.display()))
        })?;
    }
    let kept = match &args.device {
        Some(device) => live::capture(&args, device, board)?,
        None => from_files(&args, board)?,
    };
    solve_and_write(&args, board, &kept)
}

/// What became of a grid found in a view (`table`: the table view).
pub enum Verdict {
    Use(FoundGrid),
    /// Not usable, and why (the view is skipped).
    Skip(String),
}

/// Checks a grid found in a view against the board: the table view must show the whole
/// board (labelled in the board's frame); another view needs 6 corners; a grid larger than
/// the board is an error in the table view (the board size is wrong) and skipped elsewhere
/// (a labelling gone astray, the grid grown along a diagonal).
pub fn judge(grid: Option<FoundGrid>, board: BoardSpec, table: bool) -> Result<Verdict, String> {
    let found = grid.as_ref().map_or(0, |g| g.corners.len());
    let fits = |g: &FoundGrid| {
        (g.cols <= board.cols && g.rows <= board.rows)
            || (g.cols <= board.rows && g.rows <= board.cols)
    };
    Ok(match grid {
        Some(g) if !fits(&g) && !table => Verdict::Skip(format!(
            "{}x{} corners labelled, more than the board has",
            g.cols, g.rows
        )),
        Some(g) if !fits(&g) => {
            return Err(format!(
                "a grid of {}x{} inner corners is seen, larger than the board's {}x{}",
                g.cols, g.rows, board.cols, board.rows
            ))
        }
        Some(g) if table => match g.as_whole_board(board.cols, board.rows) {
            Some(whole) => Verdict::Use(whole),
            None => {
                let whole = g.corners.len() == (g.cols * g.rows) as usize;
                let (a, b) = if (g.cols >= g.rows) == (board.cols >= board.rows) {
                    (g.cols, g.rows)
                } else {
                    (g.rows, g.cols)
                };
                if whole && (a, b) != (board.cols, board.rows) {
                    return Err(format!(
                        "the table view shows a board of {a}x{b} inner corners, not the {}x{} \
                         of --board: check --board, or show the whole board",
                        board.cols, board.rows
                    ));
                }
                return Err(format!(
                    "the table view must show the whole {}x{} board; {} of its {} corners \
                     were found",
                    board.cols,
                    board.rows,
                    g.corners.len(),
                    board.cols * board.rows
                ));
            }
        },
        Some(g) if g.corners.len() >= 6 => Verdict::Use(g),
        _ if table => {
            return Err(format!(
                "board not found in the table view ({found} corners found)"
            ))
        }
        _ => Verdict::Skip(format!("board not found ({found} corners found)")),
    })
}

fn from_files(args: &Args, board: BoardSpec) -> anyhow::Result<Vec<Kept>> {
    let config = args.config.load()?;
    let table_path = args.table.clone().unwrap_or_else(|| args.frames[0].clone());
    let mut paths = vec![table_path.clone()];
    paths.extend(args.frames.iter().filter(|p| **p != table_path).cloned());
    let mut size = None;
    let mut kept = Vec::new();
    for (k, path) in paths.iter().enumerate() {
        let image = super::read_image(path, &config)?;
        let dims = (image.width(), image.height());
        let first = *size.get_or_insert(dims);
        if first != dims {
            return Err(crate::input_error(format!(
                "{}: {}x{} pixels, the other views are {}x{}",
                path.display(),
                dims.0,
                dims.1,
                first.0,
                first.1
            )));
        }
        let verdict = judge(find_grid(&image), board, k == 0)
            .map_err(|e| crate::input_error(format!("{}: {e}", path.display())))?;
        match verdict {
            Verdict::Use(grid) => kept.push(Kept {
                name: path
                    .file_stem()
                    .map_or_else(|| format!("view_{k:02}"), |s| s.to_string_lossy().into()),
                image,
                grid,
            }),
            Verdict::Skip(why) => eprintln!("{}: {why}: skipped", path.display()),
        }
    }
    Ok(kept)
}

/// The calibration's view of a kept grid: board points in mm, pixels.
fn view_of(grid: &FoundGrid, board: BoardSpec) -> View {
    View {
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
    }
}

/// Solves, reports, writes the overlays and the section; the first view is the table view.
fn solve_and_write(args: &Args, board: BoardSpec, kept: &[Kept]) -> anyhow::Result<()> {
    let first = kept
        .first()
        .ok_or_else(|| crate::input_error("calibration: no view with the board kept"))?;
    let (width, height) = (first.image.width(), first.image.height());
    let views: Vec<View> = kept.iter().map(|k| view_of(&k.grid, board)).collect();
    let solution = calibrate(width, height, &views)
        .map_err(|e| crate::input_error(format!("calibration: {e}")))?;
    eprintln!(
        "{} views, {} corners, reprojection RMS {:.3} px",
        views.len(),
        views.iter().map(|v| v.board.len()).sum::<usize>(),
        solution.rms_px
    );
    for ((k, view), e) in kept.iter().zip(&views).zip(&solution.per_view) {
        let p = view.pixels[e.worst];
        eprintln!(
            "  {}: {} corners, RMS {:.3} px, worst {:.3} px at ({:.1}, {:.1})",
            k.name,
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
        // Four decimals: a tenth of a thousandth of a pixel is far below what it tells.
        reprojection_rms_px: Some((solution.rms_px * 1e4).round() / 1e4),
        ..CalibrationConfig::default()
    };
    section
        .validate()
        .map_err(|i| crate::input_error(format!("calibration: {i}")))?;
    if let Some(dir) = &args.overlay {
        write_overlays(dir, kept, &views, &solution)?;
    }
    let text = section_toml(&section, &first.name)?;
    match &args.out {
        Some(path) => write_file(path, &text)?,
        None => print!("{text}"),
    }
    Ok(())
}

/// Errors are drawn this many times their size, so a tenth of a pixel shows.
const ERROR_MAGNIFICATION: f64 = 50.0;
const FOUND: Rgb<u8> = Rgb([0, 255, 0]);
const REPROJECTED: Rgb<u8> = Rgb([255, 40, 40]);
const ERROR: Rgb<u8> = Rgb([255, 255, 0]);

/// Where the solution puts each of a view's board points, pixels (NaN behind the camera).
fn reprojected(solution: &Solution, k: usize, view: &View) -> Vec<[f64; 2]> {
    let pose = &solution.poses[k];
    view.board
        .iter()
        .map(|b| {
            solution
                .camera
                .project(pose.to_camera([b[0], b[1], 0.0]))
                .unwrap_or([f64::NAN; 2])
        })
        .collect()
}

/// VIEW.overlay.png for each view and coverage.png (see [`Args::overlay`]).
fn write_overlays(
    dir: &Path,
    kept: &[Kept],
    views: &[View],
    solution: &Solution,
) -> anyhow::Result<()> {
    for (k, (kept, view)) in kept.iter().zip(views).enumerate() {
        let rgb = view_overlay(
            kept,
            view,
            &reprojected(solution, k, view),
            &solution.per_view[k],
        );
        save(&rgb, &dir.join(format!("{}.overlay.png", kept.name)))?;
    }
    let first = &kept[0].image;
    let rgb = coverage_overlay(first, views);
    save(&rgb, &dir.join("coverage.png"))
}

fn save(rgb: &RgbImage, path: &Path) -> anyhow::Result<()> {
    rgb.save(path)
        .map_err(|e| crate::input_error(format!("{}: cannot write: {e}", path.display())))
}

/// One view: each corner found (green cross), where the solution reprojects it (red ring),
/// the error between them magnified (yellow), the worst corner ringed in white, a legend.
pub fn view_overlay(
    kept: &Kept,
    view: &View,
    reprojected: &[[f64; 2]],
    error: &crate::calib::solve::ViewError,
) -> RgbImage {
    let mut rgb = overlay::to_rgb(&kept.image);
    let scale = overlay::text_scale(rgb.width()) as i32;
    for (found, re) in view.pixels.iter().zip(reprojected) {
        let tip = [
            found[0] + ERROR_MAGNIFICATION * (re[0] - found[0]),
            found[1] + ERROR_MAGNIFICATION * (re[1] - found[1]),
        ];
        if tip.iter().all(|v| v.is_finite()) {
            draw_line_segment_mut(
                &mut rgb,
                (found[0] as f32, found[1] as f32),
                (tip[0] as f32, tip[1] as f32),
                ERROR,
            );
        }
        let at = |p: &[f64; 2]| (p[0].round() as i32, p[1].round() as i32);
        draw_cross_mut(&mut rgb, FOUND, at(found).0, at(found).1);
        if re.iter().all(|v| v.is_finite()) {
            draw_hollow_circle_mut(&mut rgb, at(re), 2 + scale, REPROJECTED);
        }
    }
    let worst = view.pixels[error.worst];
    draw_hollow_circle_mut(
        &mut rgb,
        (worst[0].round() as i32, worst[1].round() as i32),
        6 + 4 * scale,
        WHITE,
    );
    let rows = vec![
        vec![Span::Text(format!(
            "{}: {} corners, rms {:.3} px, worst {:.3} px at ({:.1}, {:.1}) ringed",
            kept.name,
            view.pixels.len(),
            error.rms_px,
            error.worst_px,
            worst[0],
            worst[1]
        ))],
        vec![
            Span::Swatch(FOUND),
            Span::Text("found".into()),
            Span::Swatch(REPROJECTED),
            Span::Text("reprojected".into()),
            Span::Swatch(ERROR),
            Span::Text(format!("error x{ERROR_MAGNIFICATION}")),
        ],
    ];
    overlay::draw_legend_avoiding(&mut rgb, &rows, &view.pixels);
    rgb
}

/// Every view's corners over the table view, the image cut in ninths and the ninths without
/// a corner crossed out: where views are still missing.
fn coverage_overlay(table: &GrayImage, views: &[View]) -> RgbImage {
    let mut rgb = overlay::to_rgb(table);
    let (w, h) = (rgb.width() as f32, rgb.height() as f32);
    for k in 1..3 {
        let (x, y) = (w * k as f32 / 3.0 - 0.5, h * k as f32 / 3.0 - 0.5);
        draw_line_segment_mut(&mut rgb, (x, 0.0), (x, h), WHITE);
        draw_line_segment_mut(&mut rgb, (0.0, y), (w, y), WHITE);
    }
    for p in views.iter().flat_map(|v| &v.pixels) {
        draw_cross_mut(&mut rgb, FOUND, p[0].round() as i32, p[1].round() as i32);
    }
    let empty = empty_ninths(table.width(), table.height(), views);
    for &k in &empty {
        let (x0, y0) = (w * (k % 3) as f32 / 3.0, h * (k / 3) as f32 / 3.0);
        let (x1, y1) = (x0 + w / 3.0 - 1.0, y0 + h / 3.0 - 1.0);
        draw_line_segment_mut(&mut rgb, (x0, y0), (x1, y1), REPROJECTED);
        draw_line_segment_mut(&mut rgb, (x0, y1), (x1, y0), REPROJECTED);
    }
    let text = if empty.is_empty() {
        format!(
            "{} views: every ninth of the image had corners",
            views.len()
        )
    } else {
        format!(
            "{} views: no corners in the crossed-out ninths, add views there",
            views.len()
        )
    };
    overlay::draw_legend(&mut rgb, &[vec![Span::Swatch(FOUND), Span::Text(text)]]);
    rgb
}

/// The ninths of the image (3 × 3, row by row from the top left) no corner of any view fell
/// in.
fn empty_ninths(width: u32, height: u32, views: &[View]) -> Vec<usize> {
    let mut seen = [false; 9];
    for p in views.iter().flat_map(|v| &v.pixels) {
        seen[ninth(width, height, *p)] = true;
    }
    (0..9).filter(|&k| !seen[k]).collect()
}

/// The ninth (3 × 3, row by row from the top left) pixel `p` lies in.
fn ninth(width: u32, height: u32, p: [f64; 2]) -> usize {
    let cx = ((p[0] + 0.5) * 3.0 / f64::from(width)).clamp(0.0, 2.0) as usize;
    let cy = ((p[1] + 0.5) * 3.0 / f64::from(height)).clamp(0.0, 2.0) as usize;
    cy * 3 + cx
}

/// Names of the ninths, as [`ninth`] numbers them.
const NINTHS: [&str; 9] = [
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

/// The ninths no corner of any view fell in, by name.
fn empty_regions(width: u32, height: u32, views: &[View]) -> Vec<&'static str> {
    empty_ninths(width, height, views)
        .into_iter()
        .map(|k| NINTHS[k])
        .collect()
}

fn section_toml(section: &CalibrationConfig, table: &str) -> anyhow::Result<String> {
    // Only the camera form's keys: the scale form's defaults would only confuse a reader.
    #[derive(serde::Serialize)]
    struct Section<'a> {
        block_height_mm: f64,
        reprojection_rms_px: Option<f64>,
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
            reprojection_rms_px: section.reprojection_rms_px,
            camera: &section.camera,
            table: &section.table,
        },
    })?;
    Ok(format!(
        "# Written by honeycombd calibrate; table view {table}.\n\
         # Millimetres are in the table board's frame until [calibration.machine] is added\n\
         # (docs/calibration.md); set block_height_mm to the block's height.\n{body}"
    ))
}

fn write_file(path: &Path, text: &str) -> anyhow::Result<()> {
    std::fs::write(path, text)
        .map_err(|e| crate::input_error(format!("{}: cannot write: {e}", path.display())))
}
