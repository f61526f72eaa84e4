//! Frames without a honeycomb: the `graph` recipe returns no or very few nodes, without panic.

use honeycombd::recipe::graph::{GraphDetector, GraphParams};
use honeycombd::recipe::{Detect, Trace};
use image::{GrayImage, Luma};

fn nodes(img: &GrayImage) -> usize {
    let det = GraphDetector::new(&GraphParams::default()).detect(img, &mut Trace::timings_only());
    assert_eq!(det.edges.len(), det.segments.len());
    det.nodes.len()
}

#[test]
fn blank_frame_has_no_nodes() {
    assert_eq!(nodes(&GrayImage::from_pixel(640, 480, Luma([120]))), 0);
}

#[test]
fn sensor_noise_has_few_nodes() {
    // Gaussian-like noise (sum of four uniforms) around mid grey, sigma about 12.
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 56) as i32
    };
    let img = GrayImage::from_fn(640, 480, |_, _| {
        let v = 128 + (next() + next() + next() + next() - 510) / 6;
        Luma([v.clamp(0, 255) as u8])
    });
    let n = nodes(&img);
    assert!(n <= 10, "{n} nodes in noise");
}

#[test]
fn hand_over_the_table_has_few_nodes() {
    // A bright, smoothly shaded palm with fingers over a dark table.
    let img = GrayImage::from_fn(640, 480, |x, y| {
        let (x, y) = (x as f64, y as f64);
        let palm = ((x - 320.0) / 120.0).powi(2) + ((y - 300.0) / 100.0).powi(2);
        let mut v = if palm < 1.0 {
            200.0 - 60.0 * palm
        } else {
            40.0
        };
        for k in 0..4 {
            let fx = 230.0 + 60.0 * k as f64;
            if (x - fx).abs() < 18.0 && y > 90.0 && y < 260.0 {
                v = 190.0 - 30.0 * ((x - fx) / 18.0).powi(2);
            }
        }
        Luma([v as u8])
    });
    let n = nodes(&img);
    assert!(n <= 10, "{n} nodes on a hand");
}

#[test]
fn tiny_and_degenerate_frames_do_not_panic() {
    for (w, h) in [(1, 1), (3, 3), (9, 9), (20, 1), (1, 20)] {
        assert_eq!(nodes(&GrayImage::new(w, h)), 0);
    }
}
