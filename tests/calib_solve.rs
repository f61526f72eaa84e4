//! Calibration on synthetic board views with exact truth: corners found in rendered images
//! (partial boards included), the lens and poses solved, compared with the true camera.

use honeycombd::calib::corners::find_grid;
use honeycombd::calib::model::{rodrigues_to_matrix, Camera, Pose};
use honeycombd::calib::solve::{calibrate, View};
use honeycombd::tools::synth::board::{render, true_corners, view_poses, BoardView, Chessboard};

/// 9 × 6 inner corners of 25 mm.
fn board() -> Chessboard {
    Chessboard {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    }
}

fn lens() -> Camera {
    Camera::pinhole(640, 480, 520.0, 522.0, 322.3, 236.8)
        .with_distortion([-0.28, 0.09, 0.0008, -0.0006, -0.01])
}

#[test]
fn clean_views_give_the_true_lens() {
    let cam = lens();
    let board = board();
    let poses = view_poses(&cam, &board, 12, 7);
    let mut views = Vec::new();
    let mut corner_err = Vec::new();
    for (k, pose) in poses.iter().enumerate() {
        let img = render(
            &board,
            &BoardView {
                camera: cam,
                pose: *pose,
                blur_px: 0.7,
                noise: 1.0,
                light_gradient: 0.2,
                supersample: 3,
            },
            k as u64,
        );
        let Some(grid) = find_grid(&img) else {
            eprintln!("view {k}: no grid");
            continue;
        };
        let truth = true_corners(&board, &cam, pose);
        let fits = (grid.cols <= 9 && grid.rows <= 6) || (grid.cols <= 6 && grid.rows <= 9);
        if !fits {
            eprintln!(
                "view {k}: {}x{} grid is larger than the board",
                grid.cols, grid.rows
            );
            continue;
        }
        // Compare each found corner with the nearest true one.
        for c in &grid.corners {
            let d = truth
                .iter()
                .flatten()
                .map(|t| (t[0] - c.px[0]).hypot(t[1] - c.px[1]))
                .fold(f64::MAX, f64::min);
            corner_err.push(d);
        }
        eprintln!(
            "view {k}: {}x{} grid, {} corners of {} visible",
            grid.cols,
            grid.rows,
            grid.corners.len(),
            truth.iter().flatten().count()
        );
        views.push(View {
            board: grid
                .corners
                .iter()
                .map(|c| [f64::from(c.i) * 25.0, f64::from(c.j) * 25.0])
                .collect(),
            pixels: grid.corners.iter().map(|c| c.px).collect(),
        });
    }
    let rms = (corner_err.iter().map(|e| e * e).sum::<f64>() / corner_err.len() as f64).sqrt();
    let worst = corner_err.iter().copied().fold(0.0, f64::max);
    eprintln!("corner error vs truth: rms {rms:.4} px, worst {worst:.4} px");
    let sol = calibrate(640, 480, &views).unwrap();
    eprintln!("{:?} rms {:.4}", sol.camera, sol.rms_px);
    assert!(rms < 0.1 && worst < 0.5);
    assert!(sol.rms_px < 0.1);
    assert!(
        (sol.camera.fx - cam.fx).abs() / cam.fx < 0.005,
        "{:?}",
        sol.camera
    );
}

/// The labels of every grid found are the board's own up to a turn or a mirror and an
/// offset, on views turned any way in their plane (a person holds the board at 45° as
/// readily as square) and tilted up to 50°: a grid grown along a diagonal is sheared, labels
/// no rigid board has, and its view would be skipped or, worse, bend the lens (before the
/// axes were told from diagonals by the squares' colours, the 160° view gave a 14×6 grid of
/// 54 corners).
#[test]
fn grids_are_labelled_as_the_board_at_any_turn() {
    let cam = lens();
    let board = board();
    let matmul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
        let mut m = [[0.0; 3]; 3];
        for (r, row) in m.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| a[r][k] * b[k][c]).sum();
            }
        }
        m
    };
    let middle = [4.0 * 25.0, 2.5 * 25.0, 0.0];
    let distance = cam.fx * 250.0 / 320.0;
    // Turns from 10° to 330° in steps of 40°, and the pose that showed the shear (160°,
    // tilted 40°): ten views keep the test to a few seconds.
    let views: Vec<u32> = (1..36).step_by(4).chain([16]).collect();
    let (mut found, mut sheared) = (0u32, Vec::new());
    for &k in &views {
        let kf = f64::from(k);
        let spin = (kf * 10.0).to_radians();
        let tilt = (10.0 + (kf * 7.0) % 41.0).to_radians();
        let axis = (kf * 37.0).to_radians();
        let r = matmul(
            rodrigues_to_matrix([tilt * axis.cos(), tilt * axis.sin(), 0.0]),
            rodrigues_to_matrix([0.0, 0.0, spin]),
        );
        let (u, v) = (
            640.0 * (0.2 + 0.6 * ((kf * 0.618) % 1.0)),
            480.0 * (0.2 + 0.6 * ((kf * 0.382) % 1.0)),
        );
        let z = distance * (0.9 + 0.4 * ((kf * 0.29) % 1.0));
        let ray = cam.ray([u, v]).unwrap();
        let rm: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|j| r[i][j] * middle[j]).sum())
            .collect();
        let pose = Pose::from_rotation(&r, [ray[0] * z - rm[0], ray[1] * z - rm[1], z - rm[2]]);
        let img = render(
            &board,
            &BoardView {
                camera: cam,
                pose,
                blur_px: 0.7,
                noise: 1.0,
                light_gradient: 0.2,
                supersample: 3,
            },
            100 + u64::from(k),
        );
        let truth = true_corners(&board, &cam, &pose);
        let Some(grid) = find_grid(&img) else {
            continue;
        };
        // Each corner's true label (i, j), by the nearest true corner.
        let labels: Vec<([i32; 2], [i32; 2])> = grid
            .corners
            .iter()
            .filter_map(|c| {
                let (n, d) = truth
                    .iter()
                    .enumerate()
                    .filter_map(|(n, t)| t.map(|t| (n, (t[0] - c.px[0]).hypot(t[1] - c.px[1]))))
                    .min_by(|a, b| a.1.total_cmp(&b.1))?;
                (d < 1.0).then_some(([c.i, c.j], [(n % 9) as i32, (n / 9) as i32]))
            })
            .collect();
        // The eight turns and mirrors of the lattice; one of them, with one offset, must
        // take every found label to its true one.
        let isometries: [[i32; 4]; 8] = [
            [1, 0, 0, 1],
            [-1, 0, 0, 1],
            [1, 0, 0, -1],
            [-1, 0, 0, -1],
            [0, 1, 1, 0],
            [0, -1, 1, 0],
            [0, 1, -1, 0],
            [0, -1, -1, 0],
        ];
        let rigid = isometries.iter().any(|m| {
            let map = |l: [i32; 2]| [m[0] * l[0] + m[1] * l[1], m[2] * l[0] + m[3] * l[1]];
            let (first, true_first) = (map(labels[0].0), labels[0].1);
            let offset = [true_first[0] - first[0], true_first[1] - first[1]];
            labels.iter().all(|&(l, t)| {
                let p = map(l);
                [p[0] + offset[0], p[1] + offset[1]] == t
            })
        });
        let visible = truth.iter().flatten().count();
        eprintln!(
            "view {k}: spin {:.0}°, tilt {:.0}°: {}x{} grid, {} of {visible} corners{}",
            spin.to_degrees(),
            tilt.to_degrees(),
            grid.cols,
            grid.rows,
            grid.corners.len(),
            if rigid { "" } else { ", SHEARED labels" }
        );
        assert_eq!(
            labels.len(),
            grid.corners.len(),
            "view {k}: a corner off the board"
        );
        if rigid {
            found += u32::from(grid.corners.len() * 10 >= visible * 9);
        } else {
            sheared.push(k);
        }
    }
    assert!(sheared.is_empty(), "views with sheared labels: {sheared:?}");
    assert!(
        found as usize * 10 >= views.len() * 9,
        "{found} of {} views found whole",
        views.len()
    );
}
