//! Camera calibration from views of a planar board: the lens ([`Camera`]) and one pose per
//! view, by Zhang's method for the start and Levenberg–Marquardt on the reprojection error
//! for the rest, as OpenCV's `calibrateCamera` does.
//!
//! Start: a homography per view (normalized DLT); with the principal point at the image
//! centre, the focal lengths follow from the homographies' orthogonality constraints (the
//! closed form OpenCV's `initIntrinsicParams2D` uses, more robust than the full Zhang
//! solution when views are few); poses from the homographies; distortion zero.
//! Refinement: all of fx, fy, cx, cy, k1, k2, p1, p2, k3 and every view's pose at once. Each
//! residual depends on the 9 lens parameters and its own view's 6, so the normal equations
//! are accumulated 15 × 15 block by block and solved densely (a few hundred unknowns).

use super::model::{self, Camera, Pose};
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, Vector3};

/// One view: board points (mm, z = 0) and where their corners were found (pixels).
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub board: Vec<[f64; 2]>,
    pub pixels: Vec<[f64; 2]>,
}

/// The result: the lens, each view's pose (board → camera) and its reprojection errors.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    pub camera: Camera,
    pub poses: Vec<Pose>,
    /// Reprojection RMS over all corners, pixels.
    pub rms_px: f64,
    /// Per view: RMS and the worst corner (index into the view's points, error in pixels).
    pub per_view: Vec<ViewError>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewError {
    pub rms_px: f64,
    pub worst: usize,
    pub worst_px: f64,
}

/// Why a calibration cannot be made; the CLI prints it as the one-line error.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("{0} views with the board found, at least 3 are needed")]
    TooFewViews(usize),
    #[error(
        "the views are too alike (board normals at most {0:.1}° apart): the focal length \
         cannot be observed; tilt the board by 15° or more in some views"
    )]
    TooAlike(f64),
    #[error("the solution did not converge (reprojection RMS {0:.3} px)")]
    NoConvergence(f64),
}

/// Views whose board normals all lie within this angle of each other leave the focal
/// length unobservable.
const MIN_SPREAD_DEG: f64 = 8.0;

/// Calibrates a camera for `width` × `height` images from `views`.
pub fn calibrate(width: u32, height: u32, views: &[View]) -> Result<Solution, CalibrationError> {
    let views: Vec<&View> = views.iter().filter(|v| v.board.len() >= 4).collect();
    if views.len() < 3 {
        return Err(CalibrationError::TooFewViews(views.len()));
    }
    let cx = (f64::from(width) - 1.0) / 2.0;
    let cy = (f64::from(height) - 1.0) / 2.0;
    let homographies: Vec<Matrix3<f64>> = views.iter().map(|v| homography(v)).collect();
    let spread = normal_spread_deg(&homographies, cx, cy);
    let (fx, fy) = match focal_from_homographies(&homographies, cx, cy) {
        Some(f) if spread >= MIN_SPREAD_DEG => f,
        _ => return Err(CalibrationError::TooAlike(spread)),
    };
    let mut camera = Camera::pinhole(width, height, fx, fy, cx, cy);
    let mut poses: Vec<Pose> = homographies
        .iter()
        .map(|h| pose_from_homography(h, &camera))
        .collect();
    refine(&mut camera, &mut poses, &views);
    let per_view: Vec<ViewError> = views
        .iter()
        .zip(&poses)
        .map(|(v, p)| view_error(&camera, p, v))
        .collect();
    let total: usize = views.iter().map(|v| v.board.len()).sum();
    let sum_sq: f64 = views
        .iter()
        .zip(&per_view)
        .map(|(v, e)| e.rms_px * e.rms_px * v.board.len() as f64)
        .sum();
    let rms_px = (sum_sq / total as f64).sqrt();
    if !rms_px.is_finite() || rms_px > 5.0 || camera.check().is_err() {
        return Err(CalibrationError::NoConvergence(rms_px));
    }
    Ok(Solution {
        camera,
        poses,
        rms_px,
        per_view,
    })
}

/// The pose of a board seen by a known camera (as OpenCV's `solvePnP`): homography of the
/// undistorted points, then the same refinement with the lens held.
pub fn solve_pose(camera: &Camera, view: &View) -> Option<Pose> {
    if view.board.len() < 4 {
        return None;
    }
    let undistorted: Option<Vec<[f64; 2]>> = view
        .pixels
        .iter()
        .map(|&p| {
            camera
                .undistort(p)
                .map(|[x, y]| [camera.fx * x + camera.cx, camera.fy * y + camera.cy])
        })
        .collect();
    let flat = View {
        board: view.board.clone(),
        pixels: undistorted?,
    };
    let mut pose = pose_from_homography(&homography(&flat), camera);
    for _ in 0..30 {
        let (jtj, jtr, _) = normal_equations(camera, &pose, view, false);
        let a = SMatrix::<f64, 6, 6>::from_fn(|i, j| jtj[(9 + i, 9 + j)]);
        let b = SMatrix::<f64, 6, 1>::from_fn(|i, _| jtr[9 + i]);
        let delta = a.cholesky()?.solve(&(-b));
        pose = perturb_pose(&pose, |k| delta[k]);
        if delta.norm() < 1e-12 {
            break;
        }
    }
    Some(pose)
}

/// Normalized DLT homography from board (x, y) to pixel (u, v).
fn homography(v: &View) -> Matrix3<f64> {
    let norm = |pts: &[[f64; 2]]| {
        let n = pts.len() as f64;
        let m = pts
            .iter()
            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
        let d = pts
            .iter()
            .map(|p| (p[0] - m[0]).hypot(p[1] - m[1]))
            .sum::<f64>()
            / n;
        let s = std::f64::consts::SQRT_2 / d.max(1e-12);
        Matrix3::new(s, 0.0, -s * m[0], 0.0, s, -s * m[1], 0.0, 0.0, 1.0)
    };
    let (tb, tp) = (norm(&v.board), norm(&v.pixels));
    let mut a = DMatrix::<f64>::zeros(2 * v.board.len(), 9);
    for (k, (b, p)) in v.board.iter().zip(&v.pixels).enumerate() {
        let b = tb * Vector3::new(b[0], b[1], 1.0);
        let p = tp * Vector3::new(p[0], p[1], 1.0);
        let (x, y, u, w) = (b[0], b[1], p[0], p[1]);
        a.row_mut(2 * k)
            .copy_from_slice(&[-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u]);
        a.row_mut(2 * k + 1)
            .copy_from_slice(&[0.0, 0.0, 0.0, -x, -y, -1.0, w * x, w * y, w]);
    }
    // The null vector of A: the eigenvector of AᵀA with the least eigenvalue.
    let ata = a.transpose() * &a;
    let eig = ata.symmetric_eigen();
    let k = eig.eigenvalues.imin();
    let h = eig.eigenvectors.column(k);
    let hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let tp_inv = tp.try_inverse().unwrap_or_else(Matrix3::identity);
    let out = tp_inv * hn * tb;
    out / out[(2, 2)]
}

/// fx, fy with the principal point at (cx, cy), from every view's orthogonality constraints.
fn focal_from_homographies(hs: &[Matrix3<f64>], cx: f64, cy: f64) -> Option<(f64, f64)> {
    let t = Matrix3::new(1.0, 0.0, -cx, 0.0, 1.0, -cy, 0.0, 0.0, 1.0);
    let mut a = DMatrix::<f64>::zeros(2 * hs.len(), 2);
    let mut b = DVector::<f64>::zeros(2 * hs.len());
    for (k, h) in hs.iter().enumerate() {
        let h = t * h;
        let (h1, h2) = (h.column(0).into_owned(), h.column(1).into_owned());
        // The diagonals (h1 ± h2) are orthogonal too when |r1| = |r2|: better conditioned
        // than |r1|² = |r2|², as OpenCV uses them.
        let (d1, d2) = (h1 + h2, h1 - h2);
        for (row, (p, q)) in [(h1, h2), (d1, d2)].iter().enumerate() {
            let r = 2 * k + row;
            a[(r, 0)] = p[0] * q[0];
            a[(r, 1)] = p[1] * q[1];
            b[r] = -p[2] * q[2];
        }
    }
    let x = a.clone().svd(true, true).solve(&b, 1e-15).ok()?;
    (x[0] > 0.0 && x[1] > 0.0).then(|| (1.0 / x[0].sqrt(), 1.0 / x[1].sqrt()))
}

/// The largest angle between two views' board normals, from the homographies with a rough
/// focal length (the image diagonal): enough to tell flat sets from tilted ones.
fn normal_spread_deg(hs: &[Matrix3<f64>], cx: f64, cy: f64) -> f64 {
    let f = 2.0 * cx.hypot(cy);
    let cam = Camera::pinhole(1, 1, f, f, cx, cy);
    let normals: Vec<[f64; 3]> = hs
        .iter()
        .map(|h| {
            let r = pose_from_homography(h, &cam).rotation();
            [r[0][2], r[1][2], r[2][2]]
        })
        .collect();
    let mut worst = 0.0f64;
    for a in &normals {
        for b in &normals {
            worst = worst.max(model::dot(*a, *b).clamp(-1.0, 1.0).acos().to_degrees());
        }
    }
    worst
}

fn pose_from_homography(h: &Matrix3<f64>, cam: &Camera) -> Pose {
    let k_inv = Matrix3::new(
        1.0 / cam.fx,
        0.0,
        -cam.cx / cam.fx,
        0.0,
        1.0 / cam.fy,
        -cam.cy / cam.fy,
        0.0,
        0.0,
        1.0,
    );
    let m = k_inv * h;
    let mut lambda = 1.0 / m.column(0).norm();
    // The board is in front of the camera.
    if m[(2, 2)] * lambda < 0.0 {
        lambda = -lambda;
    }
    let r1 = m.column(0) * lambda;
    let r2 = m.column(1) * lambda;
    let r3 = r1.cross(&r2);
    let t = m.column(2) * lambda;
    let r = Matrix3::from_columns(&[r1, r2, r3]);
    // The nearest rotation.
    let svd = r.svd(true, true);
    let (u, vt) = (svd.u.unwrap(), svd.v_t.unwrap());
    let mut rot = u * vt;
    if rot.determinant() < 0.0 {
        rot = -rot;
    }
    let rm = [0, 1, 2].map(|i| [rot[(i, 0)], rot[(i, 1)], rot[(i, 2)]]);
    Pose::from_rotation(&rm, [t[0], t[1], t[2]])
}

/// Lens parameters in LM order.
fn lens_params(c: &Camera) -> [f64; 9] {
    [c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2, c.k3]
}

fn with_lens(c: &Camera, p: impl Fn(usize) -> f64) -> Camera {
    Camera {
        fx: c.fx + p(0),
        fy: c.fy + p(1),
        cx: c.cx + p(2),
        cy: c.cy + p(3),
        k1: c.k1 + p(4),
        k2: c.k2 + p(5),
        p1: c.p1 + p(6),
        p2: c.p2 + p(7),
        k3: c.k3 + p(8),
        ..*c
    }
}

fn perturb_pose(p: &Pose, d: impl Fn(usize) -> f64) -> Pose {
    Pose {
        rvec: [p.rvec[0] + d(0), p.rvec[1] + d(1), p.rvec[2] + d(2)],
        tvec: [p.tvec[0] + d(3), p.tvec[1] + d(4), p.tvec[2] + d(5)],
    }
}

/// Reprojection residual of one corner (pixels); far off behind the camera.
fn residual(cam: &Camera, pose: &Pose, b: [f64; 2], px: [f64; 2]) -> [f64; 2] {
    match cam.project(pose.to_camera([b[0], b[1], 0.0])) {
        Some(p) => [p[0] - px[0], p[1] - px[1]],
        None => [1e6, 1e6],
    }
}

/// JᵀJ (15 × 15: lens then pose), Jᵀr and Σr² of one view, by central differences.
fn normal_equations(
    cam: &Camera,
    pose: &Pose,
    view: &View,
    with_lens_columns: bool,
) -> (SMatrix<f64, 15, 15>, SMatrix<f64, 15, 1>, f64) {
    let lens = lens_params(cam);
    let steps: [f64; 15] = std::array::from_fn(|k| match k {
        0..=3 => 1e-6 * lens[k].abs().max(1.0),
        4..=8 => 1e-7,
        9..=11 => 1e-7,
        _ => 1e-6 * pose.tvec[k - 12].abs().max(1.0),
    });
    let mut jtj = SMatrix::<f64, 15, 15>::zeros();
    let mut jtr = SMatrix::<f64, 15, 1>::zeros();
    let mut ss = 0.0;
    // The perturbed models, made once per view rather than once per corner.
    let variants: Vec<(Camera, Pose, Camera, Pose)> = (0..15)
        .map(|k| {
            let h = steps[k];
            let one = |s: f64| move |i: usize| if i == k { s } else { 0.0 };
            let idx = |s: f64| move |i: usize| if i + 9 == k { s } else { 0.0 };
            if k < 9 {
                (
                    with_lens(cam, one(h)),
                    *pose,
                    with_lens(cam, one(-h)),
                    *pose,
                )
            } else {
                (
                    *cam,
                    perturb_pose(pose, idx(h)),
                    *cam,
                    perturb_pose(pose, idx(-h)),
                )
            }
        })
        .collect();
    for (&b, &px) in view.board.iter().zip(&view.pixels) {
        let r = residual(cam, pose, b, px);
        let mut j = SMatrix::<f64, 2, 15>::zeros();
        for (k, (c1, p1, c2, p2)) in variants.iter().enumerate() {
            if k < 9 && !with_lens_columns {
                continue;
            }
            let plus = residual(c1, p1, b, px);
            let minus = residual(c2, p2, b, px);
            j[(0, k)] = (plus[0] - minus[0]) / (2.0 * steps[k]);
            j[(1, k)] = (plus[1] - minus[1]) / (2.0 * steps[k]);
        }
        let rv = SMatrix::<f64, 2, 1>::new(r[0], r[1]);
        jtj += j.transpose() * j;
        jtr += j.transpose() * rv;
        ss += r[0] * r[0] + r[1] * r[1];
    }
    (jtj, jtr, ss)
}

/// The corner noise the priors are weighed against, pixels (what the detector reaches on
/// a sharp board; see `docs/calibration.md`).
const PRIOR_NOISE_PX: f64 = 0.1;

/// Weak priors on the lens parameters (LM order; `None`: none): what a lens is before the
/// views say otherwise. The principal point near the image centre (σ 5 % of the image),
/// distortion near none (σ 1 for k1..k3, 0.005 for p1, p2). Where the views determine a
/// parameter they outweigh its prior by far; where they cannot — k2, k3 and the decentring
/// terms of a long lens, whose corners are a few hundredths of the focal length off axis —
/// the prior keeps it from wandering off with the noise and dragging the principal point and
/// the table pose's tilt with it, which moves the camera centre sideways and every node of a
/// raised top face by (block height / camera height) × that shift.
fn lens_prior(width: u32, height: u32) -> [(f64, Option<f64>); 9] {
    let (w, h) = (f64::from(width), f64::from(height));
    [
        (0.0, None),
        (0.0, None),
        ((w - 1.0) / 2.0, Some(0.05 * w)),
        ((h - 1.0) / 2.0, Some(0.05 * h)),
        (0.0, Some(1.0)),
        (0.0, Some(1.0)),
        (0.0, Some(0.005)),
        (0.0, Some(0.005)),
        (0.0, Some(1.0)),
    ]
}

/// The priors' share of the cost, in the units of the squared reprojection residuals.
fn prior_cost(cam: &Camera) -> f64 {
    let lens = lens_params(cam);
    lens_prior(cam.width, cam.height)
        .iter()
        .zip(lens)
        .filter_map(|(&(mean, sigma), v)| sigma.map(|s| ((v - mean) * PRIOR_NOISE_PX / s).powi(2)))
        .sum()
}

fn total_cost(cam: &Camera, poses: &[Pose], views: &[&View]) -> f64 {
    prior_cost(cam) + reprojection_cost(cam, poses, views)
}

fn reprojection_cost(cam: &Camera, poses: &[Pose], views: &[&View]) -> f64 {
    views
        .iter()
        .zip(poses)
        .map(|(v, p)| {
            v.board
                .iter()
                .zip(&v.pixels)
                .map(|(&b, &px)| {
                    let r = residual(cam, p, b, px);
                    r[0] * r[0] + r[1] * r[1]
                })
                .sum::<f64>()
        })
        .sum()
}

/// Levenberg–Marquardt over the lens and every pose.
fn refine(cam: &mut Camera, poses: &mut [Pose], views: &[&View]) {
    let n = 9 + 6 * poses.len();
    let mut lambda = 1e-3;
    let mut cost = total_cost(cam, poses, views);
    for _ in 0..200 {
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut g = DVector::<f64>::zeros(n);
        for (v, (view, pose)) in views.iter().zip(poses.iter()).enumerate() {
            let (jtj, jtr, _) = normal_equations(cam, pose, view, true);
            let idx = |k: usize| if k < 9 { k } else { 9 + 6 * v + (k - 9) };
            for r in 0..15 {
                g[idx(r)] += jtr[r];
                for c in 0..15 {
                    a[(idx(r), idx(c))] += jtj[(r, c)];
                }
            }
        }
        let lens = lens_params(cam);
        for (k, &(mean, sigma)) in lens_prior(cam.width, cam.height).iter().enumerate() {
            if let Some(sigma) = sigma {
                let w2 = (PRIOR_NOISE_PX / sigma).powi(2);
                a[(k, k)] += w2;
                g[k] += w2 * (lens[k] - mean);
            }
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = a.clone();
            for k in 0..n {
                damped[(k, k)] += lambda * a[(k, k)].max(1e-12);
            }
            let Some(ch) = damped.cholesky() else {
                lambda *= 10.0;
                continue;
            };
            let delta = ch.solve(&(-&g));
            let new_cam = with_lens(cam, |k| delta[k]);
            let new_poses: Vec<Pose> = poses
                .iter()
                .enumerate()
                .map(|(v, p)| perturb_pose(p, |k| delta[9 + 6 * v + k]))
                .collect();
            let new_cost = total_cost(&new_cam, &new_poses, views);
            if new_cost.is_finite() && new_cost < cost {
                let gain = (cost - new_cost) / cost.max(1e-300);
                *cam = new_cam;
                poses.copy_from_slice(&new_poses);
                cost = new_cost;
                lambda = (lambda / 10.0).max(1e-12);
                improved = gain > 1e-12;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
}

fn view_error(cam: &Camera, pose: &Pose, v: &View) -> ViewError {
    let errs: Vec<f64> = v
        .board
        .iter()
        .zip(&v.pixels)
        .map(|(&b, &px)| {
            let r = residual(cam, pose, b, px);
            r[0].hypot(r[1])
        })
        .collect();
    let (worst, worst_px) = errs
        .iter()
        .copied()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .unwrap_or((0, 0.0));
    let rms_px = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len().max(1) as f64).sqrt();
    ViewError {
        rms_px,
        worst,
        worst_px,
    }
}
