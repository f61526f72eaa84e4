//! Synthetic views of a chessboard calibration target through the calibrated camera model
//! ([`crate::calib::model`]): every sample of every pixel is cast as a ray through the lens
//! model onto the board plane, so distortion, tilt and perspective are exact, and the truth
//! (corner pixels, camera, pose) comes from the same model the calibration estimates.

use super::raster;
use super::rng::Rng;
use crate::calib::model::{Camera, Pose};
use image::GrayImage;

/// A chessboard of `cols` × `rows` inner corners, squares of `square_mm`, with a white
/// margin of one square around the outer squares. Inner corner (i, j) is at board point
/// (i·square, j·square, 0): the origin is the first inner corner, x runs along the rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chessboard {
    pub cols: u32,
    pub rows: u32,
    pub square_mm: f64,
}

impl Chessboard {
    /// Board-frame position of inner corner (i, j).
    pub fn corner(&self, i: u32, j: u32) -> [f64; 3] {
        [
            f64::from(i) * self.square_mm,
            f64::from(j) * self.square_mm,
            0.0,
        ]
    }

    /// Reflectance at board point (x, y): dark and light squares, a light margin, and the
    /// darker table beyond it. Square (0, 0), the one left of and above corner (0, 0), is dark.
    fn reflectance(&self, x: f64, y: f64) -> f32 {
        let (sx, sy) = ((x / self.square_mm).floor(), (y / self.square_mm).floor());
        let (c, r) = (f64::from(self.cols), f64::from(self.rows));
        // Squares -1..=cols-1 across and -1..=rows-1 down, then one square of margin.
        if sx < -2.0 || sy < -2.0 || sx > c || sy > r {
            return TABLE;
        }
        if sx < -1.0 || sy < -1.0 || sx > c - 1.0 || sy > r - 1.0 {
            return LIGHT;
        }
        if (sx + sy).rem_euclid(2.0) == 0.0 {
            DARK
        } else {
            LIGHT
        }
    }
}

const DARK: f32 = 30.0;
const LIGHT: f32 = 215.0;
const TABLE: f32 = 95.0;

/// How one view is taken: the camera, the board's pose in it, and what the light and the
/// sensor add.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardView {
    pub camera: Camera,
    /// Board → camera.
    pub pose: Pose,
    /// Gaussian blur of the optics, pixels.
    pub blur_px: f64,
    /// Read noise, grey levels.
    pub noise: f64,
    /// Uneven light: brightness changes by ± this fraction across the image.
    pub light_gradient: f64,
    /// Samples per pixel along each axis (n² rays per pixel).
    pub supersample: u32,
}

/// Renders `view` of `board`; `seed` draws the light's direction, the noise and where in
/// each pixel its samples fall.
///
/// ```
/// use honeycombd::calib::model::{Camera, Pose};
/// use honeycombd::tools::synth::board::{render, BoardView, Chessboard};
/// let view = BoardView {
///     camera: Camera::pinhole(8, 8, 8.0, 8.0, 3.5, 3.5),
///     pose: Pose { rvec: [0.0; 3], tvec: [0.0, 0.0, 8.0] },
///     blur_px: 0.0, noise: 0.0, light_gradient: 0.0, supersample: 4,
/// };
/// // One-unit squares seen 8 units away by an 8-pixel focal length: 1 pixel each, corner
/// // (0, 0) on the principal point, between pixels 3 and 4.
/// let img = render(&Chessboard { cols: 2, rows: 2, square_mm: 1.0 }, &view, 1);
/// assert!(img.get_pixel(3, 3)[0] < 60 && img.get_pixel(4, 4)[0] < 60);
/// assert!(img.get_pixel(4, 3)[0] > 180 && img.get_pixel(3, 4)[0] > 180);
/// ```
pub fn render(board: &Chessboard, view: &BoardView, seed: u64) -> GrayImage {
    let cam = &view.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let r = view.pose.rotation();
    let centre = view.pose.camera_centre();
    let n = view.supersample.max(1);
    let step = 1.0 / f64::from(n);
    // Each sample jittered within its cell of the pixel's n × n grid: on a grid of fixed
    // sample points, an edge along a pixel row or column (the board lying square to the
    // image, as the table view does) moves in steps of 1/n px, a corner error of up to
    // 1/(2n) px shared by the whole row of corners — a tilt of the board to the solver.
    let mut jitter = Rng::new(seed ^ 0x6a09_e667_f3bc_c909);
    let mut canvas = vec![0f32; w * h];
    for (y, row) in canvas.chunks_mut(w).enumerate() {
        for (x, out) in row.iter_mut().enumerate() {
            let mut sum = 0.0f32;
            for sy in 0..n {
                for sx in 0..n {
                    // Sample centres spread over the pixel's square, (x ± 0.5, y ± 0.5).
                    let u = x as f64 - 0.5 + (f64::from(sx) + jitter.unit()) * step;
                    let v = y as f64 - 0.5 + (f64::from(sy) + jitter.unit()) * step;
                    sum += match cam.ray([u, v]) {
                        Some(ray) => {
                            let d = [
                                r[0][0] * ray[0] + r[1][0] * ray[1] + r[2][0] * ray[2],
                                r[0][1] * ray[0] + r[1][1] * ray[1] + r[2][1] * ray[2],
                                r[0][2] * ray[0] + r[1][2] * ray[1] + r[2][2] * ray[2],
                            ];
                            let t = -centre[2] / d[2];
                            if t > 0.0 {
                                board.reflectance(centre[0] + t * d[0], centre[1] + t * d[1])
                            } else {
                                TABLE
                            }
                        }
                        None => TABLE,
                    };
                }
            }
            *out = sum / (n * n) as f32;
        }
    }
    let mut rng = Rng::new(seed);
    let angle = rng.range(0.0, std::f64::consts::TAU);
    let (ga, gb) = (angle.cos(), angle.sin());
    let half = (w as f64).hypot(h as f64) / 2.0;
    for (i, p) in canvas.iter_mut().enumerate() {
        let (dx, dy) = (
            (i % w) as f64 - w as f64 / 2.0,
            (i / w) as f64 - h as f64 / 2.0,
        );
        *p *= (1.0 + view.light_gradient * (ga * dx + gb * dy) / half) as f32;
    }
    raster::gaussian_blur(&mut canvas, w, h, view.blur_px);
    raster::sensor_noise(&mut canvas, view.noise, 0.0, &mut rng);
    GrayImage::from_fn(cam.width, cam.height, |x, y| {
        image::Luma([canvas[y as usize * w + x as usize]
            .round()
            .clamp(0.0, 255.0) as u8])
    })
}

/// The true pixel of every inner corner, row by row (j outer, i inner); `None` where it is
/// behind the camera or outside the image.
pub fn true_corners(board: &Chessboard, camera: &Camera, pose: &Pose) -> Vec<Option<[f64; 2]>> {
    let (w, h) = (f64::from(camera.width), f64::from(camera.height));
    (0..board.rows)
        .flat_map(|j| (0..board.cols).map(move |i| (i, j)))
        .map(|(i, j)| {
            camera
                .project(pose.to_camera(board.corner(i, j)))
                .filter(|p| p[0] >= -0.5 && p[1] >= -0.5 && p[0] < w - 0.5 && p[1] < h - 0.5)
        })
        .collect()
}

/// `count` poses of `board` for a calibration set: the board's middle anywhere in the image
/// (so boards near the border are cut by it, where distortion is decided), 0.8–1.3 times the
/// distance at which it spans half the image width, tilted 10–40° about a random in-plane
/// axis and turned up to ±30° in its plane; the first is nearly flat (tilt under 5°), as the
/// table view is.
pub fn view_poses(camera: &Camera, board: &Chessboard, count: usize, seed: u64) -> Vec<Pose> {
    use crate::calib::model::{matmul, rodrigues_to_matrix};
    let mut rng = Rng::new(seed);
    let size = f64::from(board.cols + 1) * board.square_mm;
    let half_width_distance = camera.fx * size / (0.5 * f64::from(camera.width));
    let middle = [
        f64::from(board.cols - 1) * board.square_mm / 2.0,
        f64::from(board.rows - 1) * board.square_mm / 2.0,
        0.0,
    ];
    (0..count)
        .map(|k| {
            let (u, v) = if k == 0 {
                (camera.cx, camera.cy)
            } else {
                (
                    rng.range(0.1, 0.9) * f64::from(camera.width),
                    rng.range(0.1, 0.9) * f64::from(camera.height),
                )
            };
            let z = half_width_distance * rng.range(0.8, 1.3);
            let tilt = if k == 0 {
                rng.range(0.0, 5.0)
            } else {
                rng.range(10.0, 40.0)
            }
            .to_radians();
            let axis = rng.range(0.0, std::f64::consts::TAU);
            let spin = rng.range(-30.0, 30.0).to_radians();
            let r = matmul(
                &rodrigues_to_matrix([tilt * axis.cos(), tilt * axis.sin(), 0.0]),
                &rodrigues_to_matrix([0.0, 0.0, spin]),
            );
            let ray = camera.ray([u, v]).unwrap_or([0.0, 0.0, 1.0]);
            let at = [ray[0] * z, ray[1] * z, z];
            let rm = crate::calib::model::mul(&r, middle);
            Pose::from_rotation(&r, [at[0] - rm[0], at[1] - rm[1], at[2] - rm[2]])
        })
        .collect()
}
