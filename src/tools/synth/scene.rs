//! One consistent calibration scene (`honeycombd synth --scene DIR --seed N`): a camera drawn
//! per seed over the ranges of issue 13, the chessboard views a calibration needs, the view of
//! the board lying on the table, a still honeycomb block standing on the same table filmed
//! through the same camera (a recording, so `replay` runs it), and the truth in the table
//! board's millimetres — everything from one camera model, so a calibration made from the
//! views can be checked node by node against where the block really is.
//!
//! The world frame is the table board's (origin at its first inner corner, x along its rows,
//! y along its columns, z into the table, away from the camera: OpenCV's board frame seen
//! from above). It is the frame `honeycombd calibrate` reports millimetres in when no machine
//! frame is configured, so the truth needs no conversion.

use super::board::{self, BoardView, Chessboard};
use super::rng::Rng;
use super::scene3d::{self, View};
use crate::calib::model::{mul_transposed, rodrigues_to_matrix, Camera, Pose};
use crate::calib::{CalibrationConfig, Mapping};
use serde::Serialize;
use std::path::Path;

/// Image size when none is asked for.
pub const DEFAULT_SIZE: [u32; 2] = [1280, 960];
/// Frames of the block in the recording: the block map confirms a node after 3.
pub const BLOCK_FRAMES: u64 = 4;
/// The 3D preset whose block, light and sensor the block frames use (lit from above).
const BLOCK_PRESET: &str = "3d_above";

/// Everything drawn for one seed; written to `truth.json` (with the nodes).
#[derive(Debug, Clone, Serialize)]
pub struct Scene {
    pub seed: u64,
    pub width: u32,
    pub height: u32,
    /// The true camera and the table board's pose in it (board → camera).
    pub camera: Camera,
    pub table: Pose,
    /// The scale on the table along the optical axis, and the camera's height above it.
    pub mm_per_px: f64,
    pub camera_height_mm: f64,
    /// Angle of the optical axis from the table's normal, and the direction it leans to.
    pub tilt_deg: f64,
    pub tilt_azimuth_deg: f64,
    /// Height of the block's top face above the table.
    pub block_height_mm: f64,
    /// `chessboard:COLSxROWS:SQUARE_MM`, as `honeycombd calibrate --board` takes it.
    pub board: String,
    #[serde(skip)]
    pub chessboard: Chessboard,
    /// The board views (poses board → camera); the table view comes on top of these.
    pub view_poses: Vec<Pose>,
    pub blur_px: f64,
    pub noise: f64,
    pub light_gradient: f64,
}

impl Scene {
    /// The scene of `seed` at `size` pixels: scale 0.1–0.4 mm per pixel on the table, camera
    /// 0.5–1.5 m up and tilted up to 10°, k1 −0.35…+0.1 with k2, p1, p2 non-zero and a small
    /// k3, a block of 0–40 mm (0 mm on seeds 7, 14, …), 10–20 board views. A lens whose distortion folds inside the
    /// image is drawn again (such a lens is refused by the calibration, and is no lens).
    pub fn draw(seed: u64, size: [u32; 2]) -> anyhow::Result<Scene> {
        let [width, height] = size;
        if !(64..=8192).contains(&width) || !(64..=8192).contains(&height) {
            return Err(crate::input_error(format!(
                "--size {width}x{height}: each side must be 64 to 8192 pixels for a scene"
            )));
        }
        let r = &mut Rng::stream("scene", seed, "camera");
        let mm_per_px = r.range(0.1, 0.4);
        let camera_height_mm = r.range(500.0, 1500.0);
        let tilt_deg = r.range(0.0, 10.0);
        let tilt_azimuth_deg = r.range(0.0, 360.0);
        // Every seventh seed lays a block of no height (a printed sheet, or a block cut
        // down to the table): the issue's range starts at 0 mm, which a uniform draw almost
        // never gives. The draw is made anyway, so the seed's other values stay as they were.
        let drawn_height_mm = r.range(0.0, 40.0);
        let block_height_mm = if seed.is_multiple_of(7) {
            0.0
        } else {
            drawn_height_mm
        };
        let fx = camera_height_mm / mm_per_px;
        let (w, h) = (f64::from(width), f64::from(height));
        let signed = |r: &mut Rng, lo: f64, hi: f64| {
            let v = r.range(lo, hi);
            if r.chance(0.5) {
                v
            } else {
                -v
            }
        };
        let mut camera = Camera::pinhole(
            width,
            height,
            fx,
            fx * (1.0 + r.range(-0.003, 0.003)),
            (w - 1.0) / 2.0 + r.range(-0.02, 0.02) * w,
            (h - 1.0) / 2.0 + r.range(-0.02, 0.02) * h,
        );
        let (tilt, az) = (tilt_deg.to_radians(), tilt_azimuth_deg.to_radians());
        let rotation = rodrigues_to_matrix([tilt * az.cos(), tilt * az.sin(), 0.0]);
        // The board: 9 x 6 inner corners, spanning 60 % of the table's width in the image.
        let (cols, rows) = (9u32, 6u32);
        let field_mm = w * mm_per_px;
        let square_mm = (0.6 * field_mm / f64::from(cols + 1) * 2.0).round() / 2.0;
        let chessboard = Chessboard {
            cols,
            rows,
            square_mm,
        };
        // The optical axis meets the table at the board's middle.
        let middle = [
            f64::from(cols - 1) * square_mm / 2.0,
            f64::from(rows - 1) * square_mm / 2.0,
            0.0,
        ];
        let axis = mul_transposed(&rotation, [0.0, 0.0, 1.0]);
        let along = camera_height_mm / axis[2];
        let centre = [0, 1, 2].map(|k| middle[k] - along * axis[k]);
        let rc = crate::calib::model::mul(&rotation, centre);
        let table = Pose::from_rotation(&rotation, [-rc[0], -rc[1], -rc[2]]);
        for attempt in 0.. {
            camera = camera.with_distortion([
                r.range(-0.35, 0.1),
                signed(r, 0.02, 0.15),
                signed(r, 2e-4, 1.5e-3),
                signed(r, 2e-4, 1.5e-3),
                r.range(-0.05, 0.05),
            ]);
            let config = CalibrationConfig {
                camera: Some(camera),
                table: Some(table),
                block_height_mm,
                ..CalibrationConfig::default()
            };
            if Mapping::new(&config).is_ok() && monotonic_to_the_corners(&camera) {
                break;
            }
            if attempt == 100 {
                anyhow::bail!("scene {seed}: no lens without a fold in 100 draws");
            }
        }
        let views = 10 + r.below(11);
        let view_poses = board::view_poses(&camera, &chessboard, views, seed);
        Ok(Scene {
            seed,
            width,
            height,
            camera,
            table,
            mm_per_px,
            camera_height_mm,
            tilt_deg,
            tilt_azimuth_deg,
            block_height_mm,
            board: format!("chessboard:{cols}x{rows}:{square_mm}"),
            chessboard,
            view_poses,
            blur_px: r.range(0.5, 1.2),
            noise: r.range(0.5, 2.5),
            light_gradient: r.range(0.0, 0.3),
        })
    }

    fn board_view(&self, pose: Pose) -> BoardView {
        BoardView {
            camera: self.camera,
            pose,
            blur_px: self.blur_px,
            noise: self.noise,
            light_gradient: self.light_gradient,
            supersample: 3,
        }
    }

    /// The true `[calibration]` section (camera form, at the block's height).
    pub fn calibration(&self) -> CalibrationConfig {
        CalibrationConfig {
            camera: Some(self.camera),
            table: Some(self.table),
            block_height_mm: self.block_height_mm,
            ..CalibrationConfig::default()
        }
    }
}

/// The distorted radius grows with the undistorted one out to beyond the image's corners:
/// past the fold the image would show the same ray twice.
fn monotonic_to_the_corners(camera: &Camera) -> bool {
    let corner = [
        (0.0 - camera.cx) / camera.fx,
        (0.0 - camera.cy) / camera.fy,
        (f64::from(camera.width) - camera.cx) / camera.fx,
        (f64::from(camera.height) - camera.cy) / camera.fy,
    ]
    .iter()
    .fold(0.0f64, |m, v| m.max(v.abs()));
    let reach = 1.5 * corner * std::f64::consts::SQRT_2;
    let radius = |r: f64| {
        let r2 = r * r;
        r * (1.0 + r2 * (camera.k1 + r2 * (camera.k2 + r2 * camera.k3)))
    };
    (1..=100).all(|k| {
        let r = reach * f64::from(k) / 100.0;
        radius(r) > radius(r - reach / 100.0)
    })
}

/// What [`write`] wrote, for the command's summary line, and the block frames with their
/// truth, for the caller to record into `block/` as camera frames (recordings are the
/// source layer's, which this module does not reach into).
#[derive(Debug, Clone)]
pub struct Written {
    pub scene: Scene,
    pub nodes: usize,
    pub block_frames: Vec<(image::GrayImage, crate::tools::truth::Truth)>,
}

/// Writes the scene of `seed` into `dir`: `views/view_NN.png` (the board views), `table.png`
/// (the board on the table), `truth.json` (the scene's parameters and the top-face nodes
/// in pixels and table-board millimetres) and `camera.toml` (the true `[calibration]`); it
/// returns the [`BLOCK_FRAMES`] frames of the block, which `synth --scene` records into
/// `block/` as GREY frames.
pub fn write(dir: &Path, seed: u64, size: [u32; 2]) -> anyhow::Result<Written> {
    let scene = Scene::draw(seed, size)?;
    let views_dir = dir.join("views");
    std::fs::create_dir_all(&views_dir)
        .map_err(|e| crate::input_error(format!("{}: cannot create: {e}", views_dir.display())))?;
    let save = |image: &image::GrayImage, path: &Path| {
        image
            .save(path)
            .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", path.display()))
    };
    let table_image = board::render(
        &scene.chessboard,
        &scene.board_view(scene.table),
        seed.wrapping_mul(1000),
    );
    save(&table_image, &dir.join("table.png"))?;
    for (k, pose) in scene.view_poses.iter().enumerate() {
        let image = board::render(
            &scene.chessboard,
            &scene.board_view(*pose),
            seed.wrapping_mul(1000) + 1 + k as u64,
        );
        save(&image, &views_dir.join(format!("view_{k:02}.png")))?;
    }
    let view = View {
        camera: scene.camera,
        pose: scene.table,
    };
    let block_frames = (0..BLOCK_FRAMES)
        .map(|frame| scene3d::render_block(BLOCK_PRESET, seed, &view, scene.block_height_mm, frame))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let truth = &block_frames[0].1;
    let nodes_mm = truth.params["nodes_mm"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let nodes: Vec<serde_json::Value> = truth
        .nodes
        .iter()
        .map(|n| {
            let mm = &nodes_mm[n.id as usize];
            serde_json::json!({
                "id": n.id, "x_px": n.x, "y_px": n.y, "degree": n.degree,
                "x_mm": mm[0], "y_mm": mm[1],
            })
        })
        .collect();
    let text = serde_json::to_string_pretty(&serde_json::json!({
        "scene": &scene,
        "cell_size_px": truth.cell_size_px,
        "nodes": nodes,
    }))?;
    std::fs::write(dir.join("truth.json"), text)?;
    let toml = scene3d::calibration_toml(&view, scene.block_height_mm)?;
    std::fs::write(
        dir.join("camera.toml"),
        format!(
            "# The true camera of synth scene {seed} (honeycombd synth --scene), millimetres in\n\
             # the table board's frame, at the block's height.\n{toml}"
        ),
    )?;
    Ok(Written {
        nodes: nodes.len(),
        scene,
        block_frames,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scenes_cover_the_issue_ranges_and_their_lens_never_folds() {
        let scenes: Vec<Scene> = (1..=40)
            .map(|s| Scene::draw(s, [640, 480]).unwrap())
            .collect();
        for s in &scenes {
            assert!((0.1..=0.4).contains(&s.mm_per_px), "{}", s.mm_per_px);
            assert!((500.0..=1500.0).contains(&s.camera_height_mm));
            assert!(s.tilt_deg <= 10.0 && (0.0..=40.0).contains(&s.block_height_mm));
            assert!((10..=20).contains(&s.view_poses.len()));
            let c = s.camera;
            assert!((-0.35..=0.1).contains(&c.k1) && c.k2 != 0.0 && c.p1 != 0.0 && c.p2 != 0.0);
            assert!(monotonic_to_the_corners(&c));
            // The table view's camera is the height drawn above the table.
            let z = -s.table.camera_centre()[2];
            assert!((z - s.camera_height_mm).abs() < 1e-6, "{z}");
        }
        let lowest = scenes
            .iter()
            .map(|s| s.block_height_mm)
            .fold(40.0, f64::min);
        let highest = scenes.iter().map(|s| s.block_height_mm).fold(0.0, f64::max);
        assert!(lowest == 0.0 && highest > 35.0, "{lowest} {highest}");
        let strongest = scenes.iter().map(|s| s.camera.k1).fold(0.0, f64::min);
        assert!(strongest < -0.25, "{strongest}");
        // The whole table board is in the table view, with room to spare.
        for s in &scenes {
            let corners = board::true_corners(&s.chessboard, &s.camera, &s.table);
            assert!(corners.iter().all(|c| c.is_some()), "seed {}", s.seed);
        }
    }
}
