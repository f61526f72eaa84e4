//! Pixel → machine millimetre mapping: the `[calibration]` config section and the one
//! [`Mapping`] the daemon uses for it, shared between threads as a [`SharedMapping`] so the
//! controller can change the block height at run time. The protocol carries millimetres,
//! never pixels.
//!
//! Three forms, one of them per config:
//!
//! * **camera** (what `honeycombd calibrate` writes): a [`Camera`] (pinhole + Brown–Conrady
//!   distortion), the pose of the table board in the camera frame, optionally the machine
//!   frame, and `block_height_mm`. A node's pixel is undistorted into a ray, the ray meets
//!   the block's top face (the table plane raised by the block height) and the point's
//!   coordinates in the machine frame are the result; see `docs/calibration.md`.
//! * **scale** (the default): table x = origin x + mm_per_px · pixel x, table y = origin y +
//!   mm_per_px · pixel y (the table's axes run like the image's: x right, y down);
//! * **homography**: a 3×3 matrix from pixel to table mm.
//!
//! The scale and homography forms are a lens without distortion looking at a block of zero
//! height: they cannot follow the block height (the plane they map is fixed).

pub mod corners;
pub mod model;
pub mod solve;

use crate::recipe::detection::Detection;
use crate::validate::Invalid;
use model::{Camera, Pose};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// The `[calibration]` section of the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CalibrationConfig {
    /// Millimetres per pixel when no homography is given.
    pub mm_per_px: f64,
    /// Table position in mm of pixel (0, 0) when no homography is given.
    pub origin_mm: [f64; 2],
    /// Row-major 3×3 homography from pixel (x, y, 1) to table (X, Y, W), mm = (X/W, Y/W).
    pub homography: Option<[[f64; 3]; 3]>,
    /// The calibrated camera; with `table`, replaces the scale and the homography.
    pub camera: Option<Camera>,
    /// Pose of the table board in the camera frame (board → camera, millimetres).
    pub table: Option<Pose>,
    /// Where the table board lies in the machine's frame; without it, millimetres are in the
    /// board's own frame.
    pub machine: Option<MachineFrame>,
    /// Height of the block's top face above the table, where the nodes are, in mm.
    pub block_height_mm: f64,
    /// The reprojection RMS the calibration was made with, in pixels (`honeycombd calibrate`
    /// writes it), so the operator's view can show how good the calibration in use is.
    pub reprojection_rms_px: Option<f64>,
}

/// The machine frame, given by where the table board's origin (its first inner corner) is
/// in machine coordinates and the direction its x axis runs. The machine frame is
/// right-handed with z up, towards the camera, as a cutting table's is.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MachineFrame {
    /// Machine x, y in mm of the board's first inner corner.
    pub origin_mm: [f64; 2],
    /// Direction of the board's x axis in machine coordinates (any length but zero).
    pub x_axis: [f64; 2],
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            mm_per_px: 0.1,
            origin_mm: [0.0, 0.0],
            homography: None,
            camera: None,
            table: None,
            machine: None,
            block_height_mm: 0.0,
            reprojection_rms_px: None,
        }
    }
}

impl CalibrationConfig {
    pub fn validate(&self) -> Result<(), Invalid> {
        Mapping::new(self).map(|_| ())
    }

    /// The mapping this section describes; an error names the key when the homography is
    /// not finite or not invertible.
    pub fn calibration(&self) -> Result<Calibration, Invalid> {
        let h = self.homography.unwrap_or([
            [self.mm_per_px, 0.0, self.origin_mm[0]],
            [0.0, self.mm_per_px, self.origin_mm[1]],
            [0.0, 0.0, 1.0],
        ]);
        Calibration::new(h).map_err(|reason| Invalid::new("homography", reason))
    }

    /// Where the table's normal vanishes in the image, the camera form's pinhole image of
    /// the table board's z axis (the principal point when the camera looks straight down):
    /// the walls' vertical faces of a tall block run toward it, so the graph recipe takes
    /// their top edges on the side away from it. `None` for the flat forms, or a camera whose
    /// axis lies in the table's plane.
    ///
    /// ```
    /// use honeycombd::calib::CalibrationConfig;
    /// use honeycombd::calib::model::{Camera, Pose};
    /// let mut c = CalibrationConfig::default();
    /// assert_eq!(c.vertical_vanishing_point(), None);
    /// c.camera = Some(Camera::pinhole(640, 480, 1000.0, 1000.0, 320.0, 240.0));
    /// // Leaning 0.1 rad about the camera's x axis: the table's normal vanishes below.
    /// c.table = Some(Pose { rvec: [0.1, 0.0, 0.0], tvec: [0.0, 0.0, 500.0] });
    /// let [x, y] = c.vertical_vanishing_point().unwrap();
    /// assert!((x - 320.0).abs() < 1e-9 && (y - (240.0 - 1000.0 * 0.1f64.tan())).abs() < 1e-9);
    /// ```
    pub fn vertical_vanishing_point(&self) -> Option<[f64; 2]> {
        let (camera, table) = (self.camera.as_ref()?, self.table.as_ref()?);
        let r = table.rotation();
        let z = [r[0][2], r[1][2], r[2][2]];
        if z[2].abs() < 1e-9 {
            return None;
        }
        Some([
            camera.fx * z[0] / z[2] + camera.cx,
            camera.fy * z[1] / z[2] + camera.cy,
        ])
    }

    /// Table position in mm of pixel position (x, y); for a section that passed `validate()`.
    /// Code mapping many points keeps the [`Calibration`] from [`Self::calibration`] instead.
    pub fn to_table(&self, x: f64, y: f64) -> (f64, f64) {
        match self.calibration() {
            Ok(c) => c.to_table(x, y),
            Err(_) => (f64::NAN, f64::NAN),
        }
    }
}

/// A validated pixel → table homography.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    h: [[f64; 3]; 3],
}

impl Calibration {
    /// Checks that `h` is finite and invertible (relative to its own scale, so a matrix in
    /// metres is as welcome as one in millimetres).
    pub fn new(h: [[f64; 3]; 3]) -> Result<Calibration, String> {
        if !h.iter().flatten().all(|v| v.is_finite()) {
            return Err("all nine entries must be finite numbers".into());
        }
        let scale = h.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let det = h[0][0] * (h[1][1] * h[2][2] - h[1][2] * h[2][1])
            - h[0][1] * (h[1][0] * h[2][2] - h[1][2] * h[2][0])
            + h[0][2] * (h[1][0] * h[2][1] - h[1][1] * h[2][0]);
        if scale == 0.0 || det.abs() <= 1e-12 * scale.powi(3) {
            return Err(format!("matrix is not invertible (determinant {det:e})"));
        }
        Ok(Calibration { h })
    }

    /// Table position in mm of pixel position (x, y). A point on the homography's horizon
    /// (W = 0) has no table position and maps to infinities.
    pub fn to_table(&self, x: f64, y: f64) -> (f64, f64) {
        let h = &self.h;
        let w = h[2][0] * x + h[2][1] * y + h[2][2];
        (
            (h[0][0] * x + h[0][1] * y + h[0][2]) / w,
            (h[1][0] * x + h[1][1] * y + h[1][2]) / w,
        )
    }
}

impl Calibration {
    /// Pixel position of table position (x, y) mm, through the inverse matrix.
    pub fn to_pixel(&self, x: f64, y: f64) -> (f64, f64) {
        let h = &self.h;
        // The adjugate: the inverse up to a scale, which the division removes.
        let inv = [
            [
                h[1][1] * h[2][2] - h[1][2] * h[2][1],
                h[0][2] * h[2][1] - h[0][1] * h[2][2],
                h[0][1] * h[1][2] - h[0][2] * h[1][1],
            ],
            [
                h[1][2] * h[2][0] - h[1][0] * h[2][2],
                h[0][0] * h[2][2] - h[0][2] * h[2][0],
                h[0][2] * h[1][0] - h[0][0] * h[1][2],
            ],
            [
                h[1][0] * h[2][1] - h[1][1] * h[2][0],
                h[0][1] * h[2][0] - h[0][0] * h[2][1],
                h[0][0] * h[1][1] - h[0][1] * h[1][0],
            ],
        ];
        Calibration { h: inv }.to_table(x, y)
    }
}

impl Default for Calibration {
    fn default() -> Self {
        CalibrationConfig::default()
            .calibration()
            .expect("the default calibration is valid")
    }
}

/// The pixel → machine-mm mapping of one `[calibration]` section at one block height.
/// Cheap to clone; build it once and keep it (a [`SharedMapping`] where the height changes).
#[derive(Debug, Clone, PartialEq)]
pub struct Mapping {
    form: Form,
    block_height_mm: f64,
    reprojection_rms_px: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
enum Form {
    Flat(Calibration),
    Camera(CameraMapping),
}

/// The camera form, with what every node needs computed once.
#[derive(Debug, Clone, PartialEq)]
struct CameraMapping {
    camera: Camera,
    table: Pose,
    /// R of `table` (board → camera).
    rotation: model::Matrix3,
    /// The camera centre in the board frame.
    centre: [f64; 3],
    /// +1 when the camera is on the board frame's +z side, −1 otherwise: "up" from the table.
    up: f64,
    machine: Option<MachineFrame>,
}

/// Highest block the mapping accepts, mm (a block taller than this is no honeycomb block).
pub const MAX_BLOCK_HEIGHT_MM: f64 = 1000.0;

impl Mapping {
    /// The mapping a section describes; the error names the key at fault.
    pub fn new(config: &CalibrationConfig) -> Result<Mapping, Invalid> {
        if let Some(rms) = config.reprojection_rms_px {
            if !(rms.is_finite() && rms >= 0.0) {
                return Err(Invalid::new(
                    "reprojection_rms_px",
                    format!("{rms} must be a finite number of pixels, 0 or more"),
                ));
            }
        }
        let default = CalibrationConfig::default();
        let flat_given = config.homography.is_some()
            || config.mm_per_px != default.mm_per_px
            || config.origin_mm != default.origin_mm;
        let form = match (config.camera, config.table) {
            (Some(camera), Some(table)) => {
                if flat_given {
                    return Err(Invalid::new(
                        "camera",
                        "give either `camera` and `table` or `mm_per_px`/`origin_mm` or \
                         `homography`, not two of them",
                    ));
                }
                camera.check().map_err(|r| Invalid::new("camera", r))?;
                if !table.rvec.iter().chain(&table.tvec).all(|v| v.is_finite()) {
                    return Err(Invalid::new(
                        "table",
                        "rvec and tvec must be finite numbers",
                    ));
                }
                if let Some(m) = config.machine {
                    let n = m.x_axis[0].hypot(m.x_axis[1]);
                    if !m.origin_mm.iter().all(|v| v.is_finite()) {
                        return Err(Invalid::new("machine.origin_mm", "must be finite numbers"));
                    }
                    if !(n.is_finite() && n > 0.0) {
                        return Err(Invalid::new(
                            "machine.x_axis",
                            format!("{:?} is not a direction", m.x_axis),
                        ));
                    }
                }
                let rotation = table.rotation();
                let centre = table.camera_centre();
                if centre[2].abs() < 1e-9 {
                    return Err(Invalid::new("table", "the camera lies in the table plane"));
                }
                Form::Camera(CameraMapping {
                    camera,
                    table,
                    rotation,
                    centre,
                    up: centre[2].signum(),
                    machine: config.machine,
                })
            }
            (Some(_), None) | (None, Some(_)) => {
                return Err(Invalid::new(
                    "table",
                    "`camera` and `table` go together (honeycombd calibrate writes both)",
                ));
            }
            (None, None) => {
                if config.machine.is_some() {
                    return Err(Invalid::new("machine", "needs `camera` and `table`"));
                }
                if config.block_height_mm != 0.0 {
                    return Err(Invalid::new(
                        "block_height_mm",
                        "needs `camera` and `table`: the scale and homography forms map a \
                         block of zero height",
                    ));
                }
                if config.homography.is_some()
                    && (config.mm_per_px != default.mm_per_px
                        || config.origin_mm != default.origin_mm)
                {
                    return Err(Invalid::new(
                        "homography",
                        "give either `homography` or `mm_per_px`/`origin_mm`, not both",
                    ));
                }
                if !(config.mm_per_px.is_finite() && config.mm_per_px > 0.0) {
                    return Err(Invalid::new(
                        "mm_per_px",
                        format!("{} must be a positive number", config.mm_per_px),
                    ));
                }
                if !config.origin_mm.iter().all(|v| v.is_finite()) {
                    return Err(Invalid::new("origin_mm", "must be finite numbers"));
                }
                Form::Flat(config.calibration()?)
            }
        };
        let mapping = Mapping {
            form,
            block_height_mm: 0.0,
            reprojection_rms_px: config.reprojection_rms_px,
        };
        let mapping = mapping
            .with_block_height_mm(config.block_height_mm)
            .map_err(|r| Invalid::new("block_height_mm", r))?;
        if let Some((u, v)) = mapping.first_unmapped_border_pixel() {
            return Err(Invalid::new(
                "camera",
                format!(
                    "pixel ({u}, {v}) of the image sees no point of the block's top face \
                     (distortion beyond its fold, or the table plane's horizon in view)"
                ),
            ));
        }
        Ok(mapping)
    }

    /// The first pixel on the image border (every 8th) that [`Self::to_mm`] cannot map.
    /// Distortion and the plane's horizon only get worse outwards, so a clean border means
    /// every node inside maps.
    fn first_unmapped_border_pixel(&self) -> Option<(u32, u32)> {
        let c = self.camera()?;
        let (w, h) = (c.width - 1, c.height - 1);
        let top_bottom = (0..=w).step_by(8).chain([w]).flat_map(|u| [(u, 0), (u, h)]);
        let sides = (0..=h).step_by(8).chain([h]).flat_map(|v| [(0, v), (w, v)]);
        top_bottom
            .chain(sides)
            .find(|&(u, v)| self.to_mm(f64::from(u), f64::from(v)).is_none())
    }

    /// The block height in use, mm (always 0 for the scale and homography forms).
    pub fn block_height_mm(&self) -> f64 {
        self.block_height_mm
    }

    /// The same calibration with the block's top face at `height_mm` above the table.
    /// Refused (with the reason) when not finite, outside 0..=[`MAX_BLOCK_HEIGHT_MM`], at or
    /// above the camera, or for a form that has no camera model.
    pub fn with_block_height_mm(&self, height_mm: f64) -> Result<Mapping, String> {
        if !height_mm.is_finite() || !(0.0..=MAX_BLOCK_HEIGHT_MM).contains(&height_mm) {
            return Err(format!(
                "{height_mm} mm is out of range 0..={MAX_BLOCK_HEIGHT_MM}"
            ));
        }
        match &self.form {
            Form::Flat(_) if height_mm != 0.0 => Err(
                "the scale and homography forms map a block of zero height; calibrate the \
                 camera (honeycombd calibrate) to follow the block height"
                    .into(),
            ),
            Form::Camera(c) if height_mm >= c.centre[2].abs() => Err(format!(
                "{height_mm} mm is at or above the camera ({:.1} mm above the table)",
                c.centre[2].abs()
            )),
            _ => Ok(Mapping {
                block_height_mm: height_mm,
                ..self.clone()
            }),
        }
    }

    /// The reprojection RMS the calibration was made with, px, when the config gives it.
    pub fn reprojection_rms_px(&self) -> Option<f64> {
        self.reprojection_rms_px
    }

    /// The camera model, for the camera form.
    pub fn camera(&self) -> Option<&Camera> {
        match &self.form {
            Form::Camera(c) => Some(&c.camera),
            Form::Flat(_) => None,
        }
    }

    /// Refuses a camera delivering another image size than the one calibrated, naming both.
    /// The flat forms carry no size and accept any.
    pub fn check_image_size(&self, width: u32, height: u32) -> Result<(), String> {
        match self.camera() {
            Some(c) if (c.width, c.height) != (width, height) => Err(format!(
                "the calibration was made for {}x{} images, the camera delivers {width}x{height}",
                c.width, c.height
            )),
            _ => Ok(()),
        }
    }

    /// Machine position in mm of a point at pixel (x, y) on the block's top face; `None`
    /// where the pixel sees no point of that plane (above the horizon, or outside the lens
    /// model's range).
    ///
    /// ```
    /// use honeycombd::calib::{CalibrationConfig, Mapping};
    /// let scale = CalibrationConfig { mm_per_px: 0.5, ..CalibrationConfig::default() };
    /// assert_eq!(Mapping::new(&scale).unwrap().to_mm(10.0, 4.0), Some((5.0, 2.0)));
    /// ```
    pub fn to_mm(&self, x_px: f64, y_px: f64) -> Option<(f64, f64)> {
        match &self.form {
            Form::Flat(h) => {
                let (x, y) = h.to_table(x_px, y_px);
                (x.is_finite() && y.is_finite()).then_some((x, y))
            }
            Form::Camera(c) => {
                let ray = c.camera.ray([x_px, y_px])?;
                let d = model::mul_transposed(&c.rotation, ray);
                let z = c.up * self.block_height_mm;
                let t = (z - c.centre[2]) / d[2];
                if !(t.is_finite() && t > 0.0) {
                    return None;
                }
                let board = [c.centre[0] + t * d[0], c.centre[1] + t * d[1]];
                Some(c.board_to_machine(board))
            }
        }
    }

    /// Sets every node's `x_mm`, `y_mm` (left `None` for a pixel that maps nowhere).
    pub fn fill_mm(&self, detection: &mut Detection) {
        for n in &mut detection.nodes {
            let mm = self.to_mm(n.x, n.y);
            n.x_mm = mm.map(|m| m.0);
            n.y_mm = mm.map(|m| m.1);
        }
    }

    /// Pixel where the block's top face point at machine (x, y) mm is seen (the inverse of
    /// [`Self::to_mm`], for drawing); `None` behind the camera or not invertible.
    pub fn to_px(&self, x_mm: f64, y_mm: f64) -> Option<(f64, f64)> {
        match &self.form {
            Form::Flat(h) => {
                let (x, y) = h.to_pixel(x_mm, y_mm);
                (x.is_finite() && y.is_finite()).then_some((x, y))
            }
            Form::Camera(c) => {
                let [bx, by] = c.machine_to_board([x_mm, y_mm]);
                let p = c.table.to_camera([bx, by, c.up * self.block_height_mm]);
                c.camera.project(p).map(|[u, v]| (u, v))
            }
        }
    }
}

impl CameraMapping {
    /// Machine (or board, without a machine frame) x, y of board x, y. The board's z points
    /// away from the camera when `up` is −1 (OpenCV's board frame seen from above), so its y
    /// axis is the machine's x-axis direction turned by −90° then, +90° otherwise.
    fn board_to_machine(&self, [bx, by]: [f64; 2]) -> (f64, f64) {
        match self.machine {
            None => (bx, by),
            Some(m) => {
                let [ux, uy] = unit(m.x_axis);
                let [vx, vy] = [-self.up * uy, self.up * ux];
                (
                    m.origin_mm[0] + bx * ux + by * vx,
                    m.origin_mm[1] + bx * uy + by * vy,
                )
            }
        }
    }

    fn machine_to_board(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        match self.machine {
            None => [x, y],
            Some(m) => {
                let [ux, uy] = unit(m.x_axis);
                let [vx, vy] = [-self.up * uy, self.up * ux];
                let (dx, dy) = (x - m.origin_mm[0], y - m.origin_mm[1]);
                // u and v are orthonormal: the inverse is the transpose.
                [dx * ux + dy * uy, dx * vx + dy * vy]
            }
        }
    }
}

fn unit([x, y]: [f64; 2]) -> [f64; 2] {
    let n = x.hypot(y);
    [x / n, y / n]
}

/// A [`Mapping`] shared between threads whose block height can change at run time (the
/// controller's set-height message): readers take the current one with [`Self::current`]
/// (an `Arc` clone under a short lock, so a reader keeps one consistent mapping for a whole
/// frame), a writer replaces it with [`Self::set_block_height_mm`]. Clones share the same
/// mapping.
#[derive(Debug, Clone)]
pub struct SharedMapping(Arc<Mutex<Arc<Mapping>>>);

impl SharedMapping {
    pub fn new(mapping: Mapping) -> SharedMapping {
        SharedMapping(Arc::new(Mutex::new(Arc::new(mapping))))
    }

    /// The mapping in use now.
    pub fn current(&self) -> Arc<Mapping> {
        Arc::clone(&self.0.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// The block height in use now, mm.
    pub fn block_height_mm(&self) -> f64 {
        self.current().block_height_mm()
    }

    /// Moves the top face to `height_mm` for every holder; the old height stays in use when
    /// it is refused (reason as [`Mapping::with_block_height_mm`]).
    pub fn set_block_height_mm(&self, height_mm: f64) -> Result<(), String> {
        let mut guard = self.0.lock().unwrap_or_else(|e| e.into_inner());
        *guard = Arc::new(guard.with_block_height_mm(height_mm)?);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_scale_and_offset() {
        let c = CalibrationConfig {
            mm_per_px: 0.05,
            origin_mm: [10.0, -20.0],
            ..CalibrationConfig::default()
        };
        c.validate().unwrap();
        let (x, y) = c.calibration().unwrap().to_table(100.0, 200.0);
        assert!(
            (x - 15.0).abs() < 1e-12 && (y + 10.0).abs() < 1e-12,
            "{x} {y}"
        );
    }

    #[test]
    fn homography_applies_perspective_division() {
        let c = CalibrationConfig {
            homography: Some([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 4.0]]),
            ..CalibrationConfig::default()
        };
        c.validate().unwrap();
        assert_eq!(c.calibration().unwrap().to_table(4.0, 8.0), (2.0, 4.0));
    }

    #[test]
    fn singular_or_non_finite_matrix_is_refused_with_its_key() {
        for h in [
            [[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]],
            [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            [[0.0; 3]; 3],
        ] {
            let c = CalibrationConfig {
                homography: Some(h),
                ..CalibrationConfig::default()
            };
            assert_eq!(c.validate().unwrap_err().key, "homography");
        }
    }

    #[test]
    fn both_forms_at_once_is_refused() {
        let c = CalibrationConfig {
            mm_per_px: 0.2,
            homography: Some([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            ..CalibrationConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "homography");
    }

    #[test]
    fn bad_scale_is_refused_and_height_needs_a_camera() {
        let c = CalibrationConfig {
            block_height_mm: 20.0,
            ..CalibrationConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "block_height_mm");
        let c = CalibrationConfig {
            mm_per_px: 0.0,
            ..CalibrationConfig::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "mm_per_px");
    }

    /// A camera 1000 mm above a board lying flat, looking straight down, board x along the
    /// image's x: OpenCV's board frame then has z into the table.
    fn overhead(k1: f64) -> CalibrationConfig {
        CalibrationConfig {
            camera: Some(
                Camera::pinhole(1920, 1080, 2000.0, 2000.0, 959.5, 539.5)
                    .with_distortion([k1, 0.02, 0.0005, -0.0003, 0.0]),
            ),
            table: Some(Pose {
                rvec: [0.0; 3],
                tvec: [-100.0, -50.0, 1000.0],
            }),
            ..CalibrationConfig::default()
        }
    }

    #[test]
    fn camera_form_intersects_the_top_face() {
        let mut config = overhead(-0.2);
        let flat = Mapping::new(&config).unwrap();
        config.block_height_mm = 40.0;
        let raised = Mapping::new(&config).unwrap();
        let cam = config.camera.unwrap();
        // The point 150 mm right of the board origin, on the top face 40 mm up, i.e. 960 mm
        // from the camera, seen where the model projects it.
        let p = [150.0, 30.0, -40.0];
        let [u, v] = cam.project(config.table.unwrap().to_camera(p)).unwrap();
        let (x, y) = raised.to_mm(u, v).unwrap();
        assert!(
            (x - 150.0).abs() < 1e-9 && (y - 30.0).abs() < 1e-9,
            "{x} {y}"
        );
        // The same pixel read on the table plane is farther out by the ratio of distances.
        let (fx, fy) = flat.to_mm(u, v).unwrap();
        let scale = 1000.0 / 960.0;
        assert!((fx - (100.0 + 50.0 * scale)).abs() < 1e-9, "{fx}");
        assert!((fy - (50.0 - 20.0 * scale)).abs() < 1e-9, "{fy}");
        // to_px inverts to_mm at both heights.
        for m in [&flat, &raised] {
            let (bu, bv) = m.to_px(x, y).unwrap();
            let (rx, ry) = m.to_mm(bu, bv).unwrap();
            assert!((rx - x).abs() < 1e-9 && (ry - y).abs() < 1e-9);
        }
    }

    #[test]
    fn machine_frame_turns_and_moves_the_board_frame() {
        let mut config = overhead(0.0);
        let board = Mapping::new(&config).unwrap();
        // Board x runs along machine +y; the machine's z is up, the board's down, so board y
        // runs along machine +x.
        config.machine = Some(MachineFrame {
            origin_mm: [500.0, 200.0],
            x_axis: [0.0, 2.0],
        });
        let machine = Mapping::new(&config).unwrap();
        let (u, v) = board.to_px(10.0, 3.0).unwrap();
        let (x, y) = machine.to_mm(u, v).unwrap();
        assert!(
            (x - 503.0).abs() < 1e-9 && (y - 210.0).abs() < 1e-9,
            "{x} {y}"
        );
        let (bu, bv) = machine.to_px(503.0, 210.0).unwrap();
        assert!((bu - u).abs() < 1e-9 && (bv - v).abs() < 1e-9);
    }

    #[test]
    fn shared_mapping_changes_height_for_every_clone() {
        let shared = SharedMapping::new(Mapping::new(&overhead(-0.1)).unwrap());
        let other = shared.clone();
        let before = other.current();
        shared.set_block_height_mm(25.0).unwrap();
        assert_eq!(other.block_height_mm(), 25.0);
        // A reader that took the mapping before keeps a consistent one.
        assert_eq!(before.block_height_mm(), 0.0);
        for bad in [f64::NAN, -1.0, 1000.0, 5000.0] {
            assert!(shared.set_block_height_mm(bad).is_err(), "{bad}");
        }
        assert_eq!(other.block_height_mm(), 25.0);
        let flat = SharedMapping::new(Mapping::new(&CalibrationConfig::default()).unwrap());
        assert!(flat
            .set_block_height_mm(10.0)
            .unwrap_err()
            .contains("zero height"));
        assert!(flat.set_block_height_mm(0.0).is_ok());
    }

    #[test]
    fn image_size_must_be_the_calibrated_one() {
        let m = Mapping::new(&overhead(0.0)).unwrap();
        assert!(m.check_image_size(1920, 1080).is_ok());
        let e = m.check_image_size(1280, 960).unwrap_err();
        assert!(e.contains("1920x1080") && e.contains("1280x960"), "{e}");
        let flat = Mapping::new(&CalibrationConfig::default()).unwrap();
        assert!(flat.check_image_size(1280, 960).is_ok());
    }

    #[test]
    fn homography_to_px_inverts_to_mm() {
        let c = CalibrationConfig {
            homography: Some([[0.2, 0.01, 5.0], [-0.02, 0.19, 7.0], [1e-5, 2e-5, 1.0]]),
            ..CalibrationConfig::default()
        };
        let m = Mapping::new(&c).unwrap();
        let (x, y) = m.to_mm(300.0, 400.0).unwrap();
        let (u, v) = m.to_px(x, y).unwrap();
        assert!((u - 300.0).abs() < 1e-9 && (v - 400.0).abs() < 1e-9);
    }

    #[test]
    fn mixed_or_partial_forms_are_refused_with_their_key() {
        let mut c = overhead(-0.9);
        c.camera.as_mut().unwrap().k2 = 0.0;
        let e = c.validate().unwrap_err();
        assert!(e.key == "camera" && e.reason.contains("fold"), "{e}");
        let mut c = overhead(0.0);
        c.mm_per_px = 0.2;
        assert_eq!(c.validate().unwrap_err().key, "camera");
        let mut c = overhead(0.0);
        c.table = None;
        assert_eq!(c.validate().unwrap_err().key, "table");
        let mut c = overhead(0.0);
        c.camera.as_mut().unwrap().k1 = f64::INFINITY;
        let e = c.validate().unwrap_err();
        assert!(e.key == "camera" && e.reason.contains("k1"), "{e}");
        let mut c = overhead(0.0);
        c.machine = Some(MachineFrame {
            origin_mm: [0.0, 0.0],
            x_axis: [0.0, 0.0],
        });
        assert_eq!(c.validate().unwrap_err().key, "machine.x_axis");
    }

    #[test]
    fn reprojection_rms_is_kept_through_height_changes_and_must_be_finite() {
        let mut c = overhead(0.0);
        c.reprojection_rms_px = Some(0.052);
        let m = Mapping::new(&c).unwrap();
        assert_eq!(m.reprojection_rms_px(), Some(0.052));
        let raised = m.with_block_height_mm(20.0).unwrap();
        assert_eq!(raised.reprojection_rms_px(), Some(0.052));
        for bad in [f64::NAN, f64::INFINITY, -0.1] {
            c.reprojection_rms_px = Some(bad);
            let e = c.validate().unwrap_err();
            assert_eq!(e.key, "reprojection_rms_px", "{bad}");
        }
        assert_eq!(
            Mapping::new(&CalibrationConfig::default())
                .unwrap()
                .reprojection_rms_px(),
            None
        );
    }
}
