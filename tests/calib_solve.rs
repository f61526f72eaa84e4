//! Calibration on synthetic board views with exact truth: corners found in rendered images
//! (partial boards included), the lens and poses solved, compared with the true camera.

use honeycombd::calib::corners::find_grid;
use honeycombd::calib::model::Camera;
use honeycombd::calib::solve::{calibrate, View};
use honeycombd::tools::synth::board::{render, true_corners, view_poses, BoardView, Chessboard};

fn lens() -> Camera {
    Camera::pinhole(640, 480, 520.0, 522.0, 322.3, 236.8)
        .with_distortion([-0.28, 0.09, 0.0008, -0.0006, -0.01])
}

#[test]
fn clean_views_give_the_true_lens() {
    let cam = lens();
    let board = Chessboard {
        cols: 9,
        rows: 6,
        square_mm: 25.0,
    };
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
