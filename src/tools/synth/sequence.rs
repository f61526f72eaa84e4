//! Frames of one block over time, with exact truth: what the block map is measured on. This
//! module owns [`Scene`], how one frame of a sequence differs from the still block that
//! [`super::render`] draws (another frame's sensor noise, the block moved on the table, a
//! part of the machine hiding some of it), and the sequences the map's tests and benchmark
//! use ([`noisy`], [`occluder_sweep`]).
//!
//! A new block is another seed; the table, the light and the camera stay as the seed has them,
//! so a scene changes only what it names.

use super::Drawn;
use crate::tools::truth::Truth;
use image::GrayImage;
use serde::Serialize;

/// How one frame differs from the still block; the default is [`super::render`]'s frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Scene {
    /// Which frame's sensor noise (read and shot noise); 0 is [`super::render`]'s.
    pub frame: u64,
    /// The block's displacement on the table, in pixels at the image centre (x right, y down).
    pub shift_px: [f64; 2],
    /// A part of the machine between the camera and the block (a knife head, the gantry):
    /// the rectangle `[x0, y0, x1, y1]` of the image it hides, in pixels.
    pub occluder: Option<[f64; 4]>,
}

/// One block over a sequence: drawn once for each place it lies on the table, so a frame
/// costs only what changes (the occluder, the light and the sensor).
pub struct Block {
    preset: String,
    seed: u64,
    drawn: Option<([f64; 2], Drawn)>,
}

impl Block {
    /// Block `seed` of `preset`; an unknown preset is an error here, not at the first frame.
    pub fn new(preset: &str, seed: u64) -> anyhow::Result<Block> {
        super::Params::for_preset(preset, seed)?;
        Ok(Block {
            preset: preset.to_string(),
            seed,
            drawn: None,
        })
    }

    /// The frame `scene` describes, and its truth, as [`render`] gives them.
    pub fn render(&mut self, scene: &Scene) -> anyhow::Result<(GrayImage, Truth)> {
        if self.drawn.as_ref().is_none_or(|d| d.0 != scene.shift_px) {
            let drawn = Drawn::new(&self.preset, self.seed, scene.shift_px)?;
            self.drawn = Some((scene.shift_px, drawn));
        }
        let drawn = &self.drawn.as_ref().expect("drawn above").1;
        let (image, mut truth) = drawn.finish(scene.occluder, scene.frame)?;
        if *scene != Scene::default() {
            truth.params["scene"] = serde_json::to_value(scene)?;
        }
        Ok((image, truth))
    }
}

/// Frame `scene` of block `seed` of `preset` and its truth: every node of the block in the
/// view, hidden or not (the scene is in the truth's `params.scene`).
///
/// ```
/// use honeycombd::tools::synth::sequence::{render, Scene};
/// let still = render("small_cells", 3, &Scene::default()).unwrap();
/// assert_eq!(still.0, honeycombd::tools::synth::render("small_cells", 3).unwrap().0);
/// let next = render("small_cells", 3, &Scene { frame: 1, ..Scene::default() }).unwrap();
/// assert_ne!(next.0, still.0); // other sensor noise
/// assert_eq!(next.1.nodes, still.1.nodes); // over the same block
/// let mut block = honeycombd::tools::synth::sequence::Block::new("small_cells", 3).unwrap();
/// assert_eq!(block.render(&Scene { frame: 1, ..Scene::default() }).unwrap().0, next.0);
/// ```
pub fn render(preset: &str, seed: u64, scene: &Scene) -> anyhow::Result<(GrayImage, Truth)> {
    Block::new(preset, seed)?.render(scene)
}

/// Frame `i` of a still block under sensor noise alone.
pub fn noisy(i: u64) -> Scene {
    Scene {
        frame: i,
        ..Scene::default()
    }
}

/// Frame `i` of `n` of a gantry sweeping across the view: a band over the whole height and
/// `fraction` of the width, entering at the left and leaving at the right, so every part
/// of the view is hidden for a while and no frame shows more than `1 - fraction` of it.
pub fn occluder_sweep(i: u64, n: u64, width: u32, height: u32, fraction: f64) -> Scene {
    let band = fraction * f64::from(width);
    let travel = f64::from(width) + band;
    let x0 = -band + travel * i as f64 / (n.max(2) - 1) as f64;
    Scene {
        frame: i,
        occluder: Some([x0, -1.0, x0 + band, f64::from(height)]),
        ..Scene::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_moved_block_moves_its_truth_and_the_occluder_hides_only_its_rectangle() {
        let (still, truth) = render("small_cells", 4, &Scene::default()).unwrap();
        let moved = Scene {
            shift_px: [7.0, -3.0],
            ..Scene::default()
        };
        let (_, moved_truth) = render("small_cells", 4, &moved).unwrap();
        // The node nearest the image centre moves by the shift (the distortion is tiny there).
        let centre = |t: &Truth| {
            let (cx, cy) = (f64::from(t.width) / 2.0, f64::from(t.height) / 2.0);
            *t.nodes
                .iter()
                .min_by(|a, b| {
                    let d = |n: &&crate::tools::truth::TruthNode| (n.x - cx).hypot(n.y - cy);
                    d(a).total_cmp(&d(b))
                })
                .unwrap()
        };
        let a = centre(&truth);
        let nearest = moved_truth
            .nodes
            .iter()
            .map(|n| ((n.x - a.x - 7.0).hypot(n.y - a.y + 3.0), n))
            .min_by(|p, q| p.0.total_cmp(&q.0))
            .unwrap();
        assert!(nearest.0 < 0.05, "{:?}", nearest);

        let hidden = Scene {
            occluder: Some([100.0, 50.0, 300.0, 250.0]),
            ..Scene::default()
        };
        let (img, _) = render("small_cells", 4, &hidden).unwrap();
        let region = |img: &GrayImage, x0: u32, y0: u32| {
            let v: Vec<f64> = (y0..y0 + 40)
                .flat_map(|y| (x0..x0 + 40).map(move |x| (x, y)))
                .map(|(x, y)| f64::from(img.get_pixel(x, y)[0]))
                .collect();
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        // Inside: a flat part with sensor noise only; outside: the same frame as before.
        assert!(region(&img, 180, 130) < 0.3 * region(&still, 180, 130));
        assert_eq!(img.get_pixel(400, 400), still.get_pixel(400, 400));
    }
}
