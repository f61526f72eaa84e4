//! The camera model: a pinhole with Brown–Conrady lens distortion, and the rigid pose that
//! places a world frame (the table board's) in the camera frame.
//!
//! Names, order and conventions are OpenCV's, so numbers from `calibrateCamera`, `solvePnP`
//! or Kalibr's `pinhole-radtan` paste in unchanged:
//!
//! * camera frame: x right, y down, z forward along the optical axis;
//! * a point (X, Y, Z) in the camera frame has normalized coordinates x = X/Z, y = Y/Z;
//! * distortion (k1, k2, p1, p2, k3), with r² = x² + y²:
//!   x' = x·(1 + k1 r² + k2 r⁴ + k3 r⁶) + 2 p1 x y + p2 (r² + 2x²),
//!   y' = y·(1 + k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2y²) + 2 p2 x y;
//! * pixel u = fx·x' + cx, v = fy·y' + cy, pixel centres at integer coordinates ((0, 0) is
//!   the centre of the top-left pixel), as everywhere in honeycombd;
//! * a pose is world → camera, X_cam = R·X_world + t, R given as a Rodrigues vector (axis ×
//!   angle in radians), as `solvePnP`'s `rvec`, `tvec`.
//!
//! Undistortion is per point (Newton's method on the distortion polynomial, a few
//! microseconds a node), never an image remap: the frame path maps nodes, not pixels.

use serde::{Deserialize, Serialize};

/// A pinhole camera with Brown–Conrady distortion, for images of `width` × `height` pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Camera {
    /// Image size the intrinsics belong to; a camera delivering another size is refused.
    pub width: u32,
    pub height: u32,
    /// Focal lengths in pixels.
    pub fx: f64,
    pub fy: f64,
    /// Principal point in pixels.
    pub cx: f64,
    pub cy: f64,
    /// Radial distortion coefficients (OpenCV's k1, k2, k3).
    #[serde(default)]
    pub k1: f64,
    #[serde(default)]
    pub k2: f64,
    /// Tangential distortion coefficients (OpenCV's p1, p2).
    #[serde(default)]
    pub p1: f64,
    #[serde(default)]
    pub p2: f64,
    #[serde(default)]
    pub k3: f64,
}

/// Newton's method stops here (normalized units: 1e-12 of the focal length is far below a
/// thousandth of a pixel for any real lens).
const UNDISTORT_TOLERANCE: f64 = 1e-12;
const UNDISTORT_ITERATIONS: usize = 20;

impl Camera {
    /// A camera without distortion.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Camera {
        Camera {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        }
    }

    /// The distortion coefficients in OpenCV's order (k1, k2, p1, p2, k3).
    pub fn distortion(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Sets the distortion coefficients from OpenCV's order (k1, k2, p1, p2, k3).
    pub fn with_distortion(self, [k1, k2, p1, p2, k3]: [f64; 5]) -> Camera {
        Camera {
            k1,
            k2,
            p1,
            p2,
            k3,
            ..self
        }
    }

    /// All parameters finite, focal lengths positive and the size not zero; names the first
    /// field that is not.
    pub fn check(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "image size {}x{} is empty",
                self.width, self.height
            ));
        }
        let fields = [
            ("fx", self.fx),
            ("fy", self.fy),
            ("cx", self.cx),
            ("cy", self.cy),
            ("k1", self.k1),
            ("k2", self.k2),
            ("p1", self.p1),
            ("p2", self.p2),
            ("k3", self.k3),
        ];
        if let Some((name, v)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(format!("{name} = {v} is not a finite number"));
        }
        if !(self.fx > 0.0 && self.fy > 0.0) {
            return Err(format!(
                "focal lengths fx = {}, fy = {} must be positive",
                self.fx, self.fy
            ));
        }
        Ok(())
    }

    /// Distorted normalized coordinates of undistorted normalized (x, y).
    pub fn distort(&self, [x, y]: [f64; 2]) -> [f64; 2] {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        [
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        ]
    }

    /// [`Self::distort`] and its Jacobian ∂(x', y')/∂(x, y), row-major.
    fn distort_with_jacobian(&self, [x, y]: [f64; 2]) -> ([f64; 2], [[f64; 2]; 2]) {
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let d_radial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3);
        let cross = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        (
            self.distort([x, y]),
            [
                [
                    radial + 2.0 * x * x * d_radial + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
                    cross,
                ],
                [
                    cross,
                    radial + 2.0 * y * y * d_radial + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
                ],
            ],
        )
    }

    /// Pixel of undistorted normalized coordinates (x, y).
    pub fn normalized_to_pixel(&self, xy: [f64; 2]) -> [f64; 2] {
        let [xd, yd] = self.distort(xy);
        [self.fx * xd + self.cx, self.fy * yd + self.cy]
    }

    /// Pixel where a point in the camera frame is seen; `None` behind or on the camera plane.
    ///
    /// ```
    /// use honeycombd::calib::model::Camera;
    /// let cam = Camera::pinhole(640, 480, 500.0, 500.0, 319.5, 239.5);
    /// assert_eq!(cam.project([0.1, -0.2, 1.0]), Some([369.5, 139.5]));
    /// assert_eq!(cam.project([0.0, 0.0, -1.0]), None);
    /// ```
    pub fn project(&self, [x, y, z]: [f64; 3]) -> Option<[f64; 2]> {
        (z > 0.0).then(|| self.normalized_to_pixel([x / z, y / z]))
    }

    /// Undistorted normalized coordinates (x, y), the ray (x, y, 1), of pixel (u, v);
    /// `None` where the distortion polynomial has no inverse (beyond its fold, far outside
    /// the image for a real lens).
    ///
    /// ```
    /// use honeycombd::calib::model::Camera;
    /// let cam = Camera::pinhole(640, 480, 500.0, 500.0, 319.5, 239.5)
    ///     .with_distortion([-0.25, 0.08, 0.001, -0.0005, 0.0]);
    /// let [u, v] = cam.project([0.3, 0.2, 1.0]).unwrap();
    /// let [x, y] = cam.undistort([u, v]).unwrap();
    /// assert!((x - 0.3).abs() < 1e-12 && (y - 0.2).abs() < 1e-12);
    /// ```
    pub fn undistort(&self, [u, v]: [f64; 2]) -> Option<[f64; 2]> {
        let target = [(u - self.cx) / self.fx, (v - self.cy) / self.fy];
        // Newton from the distorted point: the polynomial is smooth and, inside its fold,
        // monotonic, so this converges in 3–6 steps where OpenCV's fixed-point iteration
        // needs many more and can diverge for strong barrel distortion in the corners.
        let mut p = target;
        for _ in 0..UNDISTORT_ITERATIONS {
            let (d, [[a, b], [c, e]]) = self.distort_with_jacobian(p);
            let rx = d[0] - target[0];
            let ry = d[1] - target[1];
            if rx.abs().max(ry.abs()) < UNDISTORT_TOLERANCE {
                return Some(p);
            }
            let det = a * e - b * c;
            if det.abs() < 1e-12 || !det.is_finite() {
                return None;
            }
            p = [
                p[0] - (e * rx - b * ry) / det,
                p[1] - (a * ry - c * rx) / det,
            ];
        }
        let d = self.distort(p);
        ((d[0] - target[0]).abs().max((d[1] - target[1]).abs()) < 1e3 * UNDISTORT_TOLERANCE)
            .then_some(p)
    }

    /// The ray through pixel (u, v) in the camera frame, (x, y, 1); see [`Self::undistort`].
    pub fn ray(&self, uv: [f64; 2]) -> Option<[f64; 3]> {
        self.undistort(uv).map(|[x, y]| [x, y, 1.0])
    }
}

/// A rigid transform from a world frame to the camera frame: X_cam = R·X_world + t, with R
/// the rotation of the Rodrigues vector `rvec` (OpenCV's `solvePnP` output as it is).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    /// Rotation axis × angle in radians.
    pub rvec: [f64; 3],
    /// Translation, in the world frame's length unit (millimetres throughout honeycombd).
    pub tvec: [f64; 3],
}

pub type Matrix3 = [[f64; 3]; 3];

impl Pose {
    pub const IDENTITY: Pose = Pose {
        rvec: [0.0; 3],
        tvec: [0.0; 3],
    };

    /// The pose of rotation matrix `r` (orthonormal, det +1) and translation `t`.
    pub fn from_rotation(r: &Matrix3, t: [f64; 3]) -> Pose {
        Pose {
            rvec: rodrigues_from_matrix(r),
            tvec: t,
        }
    }

    /// R, row-major.
    pub fn rotation(&self) -> Matrix3 {
        rodrigues_to_matrix(self.rvec)
    }

    /// World point → camera frame.
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        add(mul(&self.rotation(), p), self.tvec)
    }

    /// Camera-frame point → world frame.
    pub fn to_world(&self, p: [f64; 3]) -> [f64; 3] {
        mul_transposed(&self.rotation(), sub(p, self.tvec))
    }

    /// The opposite transform (camera → world, as a pose of the camera in the world).
    pub fn inverse(&self) -> Pose {
        let r = self.rotation();
        Pose {
            rvec: [-self.rvec[0], -self.rvec[1], -self.rvec[2]],
            tvec: mul_transposed(&r, [-self.tvec[0], -self.tvec[1], -self.tvec[2]]),
        }
    }

    /// `self` after `first`: X ↦ self(first(X)).
    pub fn after(&self, first: &Pose) -> Pose {
        let r = matmul(&self.rotation(), &first.rotation());
        Pose::from_rotation(&r, add(mul(&self.rotation(), first.tvec), self.tvec))
    }

    /// The camera's centre in the world frame.
    pub fn camera_centre(&self) -> [f64; 3] {
        self.to_world([0.0; 3])
    }
}

/// Rotation matrix of a Rodrigues vector (axis × angle).
pub fn rodrigues_to_matrix(r: [f64; 3]) -> Matrix3 {
    let theta = norm(r);
    // Below this angle the series terms are exact to rounding.
    let (a, b) = if theta < 1e-8 {
        (1.0, 0.5)
    } else {
        (theta.sin() / theta, (1.0 - theta.cos()) / (theta * theta))
    };
    let [x, y, z] = r;
    let k = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]];
    let kk = matmul(&k, &k);
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = f64::from(u8::from(i == j)) + a * k[i][j] + b * kk[i][j];
        }
    }
    m
}

/// Rodrigues vector of a rotation matrix, angle in [0, π].
pub fn rodrigues_from_matrix(m: &Matrix3) -> [f64; 3] {
    let cos = ((m[0][0] + m[1][1] + m[2][2] - 1.0) / 2.0).clamp(-1.0, 1.0);
    let theta = cos.acos();
    let w = [m[2][1] - m[1][2], m[0][2] - m[2][0], m[1][0] - m[0][1]];
    if theta < 1e-8 {
        return [w[0] / 2.0, w[1] / 2.0, w[2] / 2.0];
    }
    if theta < std::f64::consts::PI - 1e-6 {
        let s = theta / (2.0 * theta.sin());
        return [w[0] * s, w[1] * s, w[2] * s];
    }
    // Near π the antisymmetric part vanishes: the axis is the column of R + I with the
    // largest diagonal, signed to agree with what is left of the antisymmetric part.
    let i = (0..3)
        .max_by(|&a, &b| m[a][a].total_cmp(&m[b][b]))
        .unwrap_or(0);
    let mut axis = [0.0; 3];
    for (j, a) in axis.iter_mut().enumerate() {
        *a = m[j][i] + f64::from(u8::from(i == j));
    }
    let n = norm(axis);
    let sign = if dot(axis, w) < 0.0 { -1.0 } else { 1.0 };
    axis.map(|a| sign * a / n * theta)
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
pub(crate) fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
pub(crate) fn mul(m: &Matrix3, v: [f64; 3]) -> [f64; 3] {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
pub(crate) fn mul_transposed(m: &Matrix3, v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
        m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
        m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
    ]
}
pub(crate) fn matmul(a: &Matrix3, b: &Matrix3) -> Matrix3 {
    let mut m = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wide-angle 1920×1080 lens with strong barrel distortion and some decentring.
    fn barrel() -> Camera {
        Camera::pinhole(1920, 1080, 1400.0, 1395.0, 962.3, 537.8)
            .with_distortion([-0.35, 0.12, 0.0012, -0.0008, -0.02])
    }

    #[test]
    fn projection_and_rotation_match_opencv() {
        // cv2.projectPoints([[0.3, -0.2, 1], [-0.5, 0.35, 1]], 0, 0, K, dist) with the camera
        // of `barrel()`, and cv2.Rodrigues([0.1, -0.3, 2.0]) (OpenCV 5.1).
        let cam = barrel();
        for (p, want) in [
            ([0.3, -0.2, 1.0], [1363.4745051999998, 271.4264072599999]),
            ([-0.5, 0.35, 1.0], [341.06538884374993, 971.4437092814843]),
        ] {
            let got = cam.project(p).unwrap();
            assert!((got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9);
        }
        let want = [
            [
                -0.43509937977759466,
                -0.8981776535604648,
                -0.06297167904518997,
            ],
            [0.8771248509231405, -0.4070289762611625, -0.2549105889853314],
            [0.20332369662735084, -0.1661454637611512, 0.9649119956044601],
        ];
        let got = rodrigues_to_matrix([0.1, -0.3, 2.0]);
        for i in 0..3 {
            for j in 0..3 {
                assert!((got[i][j] - want[i][j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn undistort_inverts_project_over_the_whole_image() {
        for cam in [
            barrel(),
            barrel().with_distortion([0.1, -0.05, -0.002, 0.001, 0.01]),
            barrel().with_distortion([0.0; 5]),
        ] {
            for v in (0..=1080).step_by(60) {
                for u in (0..=1920).step_by(60) {
                    let [u, v] = [u as f64 - 0.5, v as f64 - 0.5];
                    let ray = cam.ray([u, v]).expect("every pixel has a ray");
                    let back = cam.project(ray).unwrap();
                    assert!(
                        (back[0] - u).abs() < 1e-8 && (back[1] - v).abs() < 1e-8,
                        "{cam:?} ({u}, {v}) -> {back:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn beyond_the_fold_there_is_no_ray() {
        // k1 = -0.5 folds at r = 1/sqrt(3·0.5) ≈ 0.816, distorted radius ≈ 0.544: a pixel at
        // distorted radius 0.7 has no undistorted point.
        let cam = Camera::pinhole(100, 100, 100.0, 100.0, 0.0, 0.0)
            .with_distortion([-0.5, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(cam.undistort([70.0, 0.0]), None);
        assert!(cam.undistort([50.0, 0.0]).is_some());
    }

    #[test]
    fn check_names_the_bad_field() {
        let mut cam = barrel();
        assert_eq!(cam.check(), Ok(()));
        cam.k2 = f64::NAN;
        assert!(cam.check().unwrap_err().starts_with("k2 = NaN"));
        cam.k2 = 0.0;
        cam.fy = -1.0;
        assert!(cam.check().unwrap_err().contains("positive"));
    }

    #[test]
    fn rodrigues_round_trips_including_half_turns() {
        for r in [
            [0.0, 0.0, 0.0],
            [1e-10, -2e-10, 0.0],
            [0.3, -0.2, 0.1],
            [0.0, 0.0, std::f64::consts::PI],
            [
                std::f64::consts::PI / 2f64.sqrt(),
                -std::f64::consts::PI / 2f64.sqrt(),
                0.0,
            ],
            [2.0, 1.0, -0.5],
        ] {
            let m = rodrigues_to_matrix(r);
            // orthonormal
            let mt_m = matmul(&m, &[0, 1, 2].map(|i| [m[0][i], m[1][i], m[2][i]]));
            for (i, row) in mt_m.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    assert!((v - f64::from(u8::from(i == j))).abs() < 1e-12);
                }
            }
            let back = rodrigues_to_matrix(rodrigues_from_matrix(&m));
            for i in 0..3 {
                for j in 0..3 {
                    assert!((back[i][j] - m[i][j]).abs() < 1e-9, "{r:?}");
                }
            }
        }
        // A quarter turn about z takes x to y.
        let m = rodrigues_to_matrix([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        let p = mul(&m, [1.0, 0.0, 0.0]);
        assert!((p[0]).abs() < 1e-15 && (p[1] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn pose_transforms_invert_and_compose() {
        let a = Pose {
            rvec: [0.1, -0.3, 2.0],
            tvec: [-120.0, 40.0, 1000.0],
        };
        let b = Pose {
            rvec: [-0.5, 0.2, 0.0],
            tvec: [3.0, 2.0, -1.0],
        };
        let p = [12.0, -7.0, 30.0];
        let c = a.to_camera(p);
        let w = a.to_world(c);
        let via_inverse = a.inverse().to_camera(c);
        let composed = a.after(&b).to_camera(p);
        let stepwise = a.to_camera(b.to_camera(p));
        for i in 0..3 {
            assert!((w[i] - p[i]).abs() < 1e-9);
            assert!((via_inverse[i] - p[i]).abs() < 1e-9);
            assert!((composed[i] - stepwise[i]).abs() < 1e-9);
        }
        // The camera centre maps to the camera frame's origin.
        let o = a.to_camera(a.camera_centre());
        assert!(norm(o) < 1e-9);
    }
}
