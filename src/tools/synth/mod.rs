//! Our own renderer of honeycomb frames with exact ground truth (`honeycombd synth`).
//!
//! It owns the presets (what kind of frame: `clean`, `paper`, `parallax`, ...), the model of
//! the block and camera, and the truth in the format of the shared evaluation set
//! ([`crate::tools::truth::Truth`]). A frame is built in stages, each from its own random stream:
//!
//! 1. **geometry** (`lattice`): glued corrugated ribbons expanded unevenly in any direction
//!    (per-row spacing, flat lengths, smooth displacement modes, a fan of the ribbon direction,
//!    node jitter), optionally one crushed cell and some torn-out walls;
//! 2. **camera** (`camera`): tilt, barrel distortion and the tall block's parallax, which
//!    shows the walls' inner faces and a shrunk, fainter copy of their bottom edges towards
//!    the frame borders;
//! 3. **drawing** (`raster`): table (or light panel when backlit) with texture and scratches,
//!    faces, bottom edges, then the top edges with analytic antialiasing, single or double
//!    foil thickness;
//! 4. **light and sensor**: illumination gradient, vignetting, low-frequency unevenness, glare,
//!    optical blur, read and shot noise, 8-bit quantisation and JPEG artefacts.
//!
//! Truth nodes are the projected node positions themselves: every wall is drawn as pieces
//! between projected points of its straight plane centre line, so the rendered centre lines
//! meet exactly there, after distortion.

pub mod board;
mod camera;
mod lattice;
mod raster;
mod rng;
pub mod scene;
pub mod scene3d;
pub mod sequence;

use crate::tools::truth::{Truth, TruthEdge, TruthNode};
use camera::Camera;
use image::GrayImage;
use lattice::{Crush, Expansion, Lattice, Warp};
use raster::Layer;
use rng::Rng;
use serde::Serialize;

/// The preset names `render` accepts, in the order of the shared evaluation set.
pub const PRESETS: &[&str] = &[
    "clean",
    "paper",
    "parallax",
    "stretched",
    "small_cells",
    "large_cells",
    "hd",
    "defects",
    "backlit",
];

/// Bright walls on a dark table, or a backlit block with dark walls on a bright panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
enum Polarity {
    Dark,
    Backlit,
}

/// Everything that varies between frames; written to the truth's `params`.
#[derive(Debug, Clone, Serialize)]
struct Params {
    width: u32,
    height: u32,
    /// Nominal flat-to-flat cell size, pixels.
    cell_px: f64,
    ribbon_deg: f64,
    expansion: f64,
    row_sigma: f64,
    row_corr: f64,
    flat_sigma: f64,
    /// Per-node jitter, in cells.
    jitter: f64,
    /// Smooth displacement: total amplitude and wavelength in cells.
    disp_amp: f64,
    disp_wavelength: f64,
    disp_modes: usize,
    disp_grad_max: f64,
    /// Ribbon-direction change (radians) across a half diagonal.
    fan: f64,
    wall_px: f64,
    double_factor: f64,
    /// Width of the visible inner-face strip at the frame corner (the tall block's parallax).
    parallax_corner_px: f64,
    /// Barrel distortion: relative inward displacement at the frame corner.
    distortion: f64,
    k2_ratio: f64,
    /// Relative scale change at the half diagonal from camera tilt, in x and y.
    tilt: [f64; 2],
    principal_offset: [f64; 2],
    polarity: Polarity,
    floor_level: f64,
    top_level: f64,
    top_var: f64,
    top_orient: f64,
    light_az_deg: f64,
    /// Face brightness at the top and bottom edge, as a fraction from floor to top level.
    face_rel: f64,
    face_bottom: f64,
    /// Bottom-edge line brightness, as a fraction from floor to top level.
    bottom_line: f64,
    floor_grain: f64,
    floor_lowfreq: f64,
    scratches: usize,
    illum_grad: f64,
    vignette: f64,
    illum_lowfreq: f64,
    /// Additive glare peak in grey levels (0: none), size relative to the diagonal.
    glare_amp: f64,
    glare_sigma: f64,
    glare_aspect: f64,
    /// Shape of the glare's fall-off: 1 is a Gaussian, larger is a flatter top with a
    /// sharper rim (a lamp's reflection on the foil edges).
    glare_flatness: f64,
    psf_sigma: f64,
    noise_sigma: f64,
    shot: f64,
    jpeg_quality: Option<u8>,
    missing_walls: usize,
    crushed: bool,
    /// Brightness variation along the top edges (uneven foil edges), relative.
    top_texture: f64,
    /// Linear motion blur length (0: none) and direction.
    motion_px: f64,
    motion_deg: f64,
    /// Spacing of a faint grid printed on the table (0: none), e.g. a cutting mat.
    table_grid_px: f64,
    /// Small bright chips and dust on the table, seen through the cells.
    clutter: usize,
    /// Dark glue seam between the two foils of a double wall: depth relative to the wall's
    /// contrast (0: none) and width relative to the double wall's.
    seam_depth: f64,
    seam_width: f64,
}

/// Ribbon direction near the image axes (as blocks are usually laid on the table) or any.
fn ribbon_near_axis(r: &mut Rng) -> f64 {
    let axis = if r.chance(0.5) { 0.0 } else { 90.0 };
    axis + r.range(-20.0, 20.0)
}

impl Params {
    /// Moderate conditions; the presets change what they are about.
    fn base(r: &mut Rng) -> Params {
        Params {
            width: 1280,
            height: 960,
            cell_px: r.range(38.0, 44.0),
            ribbon_deg: ribbon_near_axis(r),
            expansion: r.range(0.9, 1.05),
            row_sigma: r.range(0.03, 0.06),
            row_corr: r.range(0.3, 0.7),
            flat_sigma: r.range(0.03, 0.05),
            jitter: r.range(0.008, 0.015),
            disp_amp: r.range(0.05, 0.1),
            disp_wavelength: r.range(5.0, 10.0),
            disp_modes: 4,
            disp_grad_max: 0.4,
            fan: 0.0,
            wall_px: r.range(2.1, 2.8),
            double_factor: r.range(1.5, 1.9),
            parallax_corner_px: r.range(2.0, 4.0),
            distortion: r.range(0.004, 0.012),
            k2_ratio: r.range(0.2, 0.35),
            tilt: [r.range(-0.008, 0.008), r.range(-0.008, 0.008)],
            principal_offset: [r.range(-2.0, 2.0), r.range(-2.0, 2.0)],
            polarity: Polarity::Dark,
            floor_level: r.range(25.0, 50.0),
            top_level: r.range(180.0, 235.0),
            top_var: r.range(0.03, 0.08),
            top_orient: r.range(0.05, 0.12),
            light_az_deg: r.range(0.0, 360.0),
            face_rel: r.range(0.35, 0.55),
            face_bottom: r.range(0.05, 0.15),
            bottom_line: r.range(0.1, 0.22),
            floor_grain: r.range(0.7, 2.0),
            floor_lowfreq: r.range(3.0, 8.0),
            scratches: 3 + r.below(10),
            illum_grad: r.range(0.05, 0.15),
            vignette: r.range(0.05, 0.2),
            illum_lowfreq: r.range(0.03, 0.08),
            // Room light reflected by the block now and then, even on good frames.
            glare_amp: if r.chance(0.35) {
                r.range(30.0, 90.0)
            } else {
                0.0
            },
            glare_sigma: r.range(0.07, 0.13),
            glare_aspect: r.range(1.0, 1.8),
            glare_flatness: r.range(1.0, 3.0),
            psf_sigma: r.range(0.7, 0.9),
            noise_sigma: r.range(3.0, 5.0),
            shot: 0.25,
            jpeg_quality: r.chance(0.5).then(|| r.range(85.0, 93.0) as u8),
            missing_walls: 0,
            crushed: false,
            top_texture: r.range(0.02, 0.08),
            motion_px: 0.0,
            motion_deg: r.range(0.0, 180.0),
            table_grid_px: 0.0,
            clutter: 0,
            // Up to 1: the two foils show as separate lines with the floor between them.
            seam_depth: if r.chance(0.6) {
                r.range(0.3, 1.0)
            } else {
                0.0
            },
            seam_width: r.range(0.22, 0.35),
        }
    }

    /// Factory-photo quality: uneven light, glare, noise, JPEG, mild blur, irregular expansion.
    fn paperlike(p: &mut Params, r: &mut Rng) {
        p.cell_px = r.range(35.0, 46.0);
        p.expansion = r.range(0.88, 1.0);
        p.row_sigma = r.range(0.05, 0.07);
        p.disp_amp = r.range(0.08, 0.12);
        p.parallax_corner_px = r.range(2.5, 4.0);
        p.distortion = r.range(0.006, 0.01);
        p.illum_grad = r.range(0.2, 0.35);
        p.vignette = r.range(0.2, 0.35);
        p.illum_lowfreq = r.range(0.08, 0.14);
        p.glare_amp = r.range(80.0, 130.0);
        p.floor_grain = r.range(2.0, 2.8);
        p.floor_lowfreq = r.range(8.0, 13.0);
        p.scratches = 10 + r.below(16);
        p.psf_sigma = r.range(0.9, 1.1);
        p.noise_sigma = r.range(6.0, 9.0);
        p.jpeg_quality = Some(r.range(60.0, 80.0) as u8);
        // Now and then the table or the camera moves during the exposure.
        p.motion_px = if r.chance(0.4) {
            r.range(1.0, 2.5)
        } else {
            0.0
        };
        p.table_grid_px = if r.chance(0.3) {
            r.range(40.0, 120.0)
        } else {
            0.0
        };
        p.clutter = r.below(4);
    }

    fn for_preset(preset: &str, seed: u64) -> anyhow::Result<Params> {
        let mut r = Rng::stream(preset, seed, "params");
        let mut p = Params::base(&mut r);
        let r = &mut r;
        match preset {
            "clean" => {
                p.cell_px = r.range(38.0, 42.0);
                p.expansion = r.range(0.95, 1.0);
                p.row_sigma = 0.02;
                p.disp_amp = r.range(0.02, 0.04);
                p.parallax_corner_px = r.range(0.0, 0.8);
                p.distortion = r.range(0.001, 0.002);
                p.tilt = [0.0, 0.0];
                p.glare_amp = 0.0;
                p.illum_grad = r.range(0.0, 0.05);
                p.vignette = r.range(0.0, 0.05);
                p.illum_lowfreq = 0.01;
                p.psf_sigma = r.range(0.6, 0.7);
                p.noise_sigma = r.range(1.5, 2.5);
                p.jpeg_quality = None;
                p.scratches = 2 + r.below(3);
                p.floor_grain = r.range(0.6, 1.2);
            }
            "paper" => Params::paperlike(&mut p, r),
            "parallax" => {
                p.cell_px = r.range(40.0, 44.0);
                p.ribbon_deg = r.range(0.0, 180.0);
                p.parallax_corner_px = r.range(8.0, 12.0);
                p.distortion = r.range(0.015, 0.025);
                p.noise_sigma = r.range(4.0, 5.0);
            }
            "stretched" => {
                p.cell_px = r.range(42.0, 48.0);
                p.ribbon_deg = r.range(0.0, 180.0);
                p.expansion = r.range(0.85, 1.1);
                p.row_sigma = r.range(0.15, 0.18);
                p.disp_amp = r.range(0.18, 0.22);
                p.disp_grad_max = 0.3;
                p.fan = r.range(0.3, 0.5);
            }
            "small_cells" => {
                p.cell_px = r.range(15.0, 18.0);
                p.ribbon_deg = r.range(0.0, 180.0);
                p.wall_px = r.range(1.5, 2.0);
                p.double_factor = r.range(1.45, 1.7);
                p.psf_sigma = r.range(0.45, 0.55);
                p.parallax_corner_px = r.range(1.2, 2.0);
            }
            "large_cells" => {
                p.width = 1920;
                p.height = 1080;
                p.cell_px = r.range(90.0, 120.0);
                p.wall_px = r.range(3.0, 4.0);
                p.psf_sigma = r.range(0.9, 1.2);
                p.jpeg_quality = Some(r.range(88.0, 93.0) as u8);
                // At this scale the glue seam of every double wall is resolved.
                p.double_factor = r.range(2.0, 2.6);
                p.seam_depth = r.range(0.6, 1.0);
                p.seam_width = r.range(0.3, 0.45);
            }
            "hd" => {
                p.width = 1920;
                p.height = 1080;
                p.cell_px = r.range(43.0, 47.0);
                p.wall_px = r.range(2.4, 3.0);
            }
            "defects" => {
                Params::paperlike(&mut p, r);
                p.missing_walls = 5 + r.below(4);
                p.crushed = true;
            }
            "backlit" => {
                p.polarity = Polarity::Backlit;
                p.ribbon_deg = r.range(0.0, 180.0);
                p.floor_level = r.range(228.0, 242.0);
                p.top_level = r.range(55.0, 85.0);
                p.face_rel = r.range(0.6, 0.8);
                p.face_bottom = r.range(0.2, 0.4);
                p.bottom_line = r.range(0.15, 0.25);
                p.floor_lowfreq = r.range(3.0, 6.0);
                p.scratches = 0;
                p.glare_amp = if r.chance(0.5) {
                    r.range(15.0, 35.0)
                } else {
                    0.0
                };
                p.noise_sigma = r.range(4.0, 5.5);
            }
            _ => {
                return Err(crate::input_error(format!(
                    "unknown synth preset `{preset}`; the presets are {}, and in 3D {}",
                    PRESETS.join(", "),
                    scene3d::PRESETS.join(", ")
                )))
            }
        }
        Ok(p)
    }
}

/// Renders frame `seed` of `preset` and its exact truth. The same preset and seed give the
/// same bytes on every machine and version (the random numbers are our own, see `rng`).
/// The 3D presets ([`scene3d::PRESETS`]) render at their default size here.
///
/// ```
/// let (image, truth) = honeycombd::tools::synth::render("small_cells", 3).unwrap();
/// assert_eq!((image.width(), image.height()), (truth.width, truth.height));
/// assert!(truth.nodes.len() > 1000 && (14.0..19.0).contains(&truth.cell_size_px));
/// assert!(honeycombd::tools::synth::render("no_such_preset", 1).is_err());
/// ```
pub fn render(preset: &str, seed: u64) -> anyhow::Result<(GrayImage, Truth)> {
    if scene3d::PRESETS.contains(&preset) {
        return scene3d::render(preset, seed, None);
    }
    Drawn::new(preset, seed, [0.0, 0.0])?.finish(None, 0)
}

/// A block drawn on the table, before what changes from frame to frame (what hides it, the
/// light and the sensor), with its truth; a sequence draws it once.
struct Drawn {
    preset: String,
    seed: u64,
    p: Params,
    canvas: Vec<f32>,
    truth: Truth,
}

impl Drawn {
    fn new(preset: &str, seed: u64, shift_px: [f64; 2]) -> anyhow::Result<Drawn> {
        let p = Params::for_preset(preset, seed)?;
        let (w, h) = (p.width as usize, p.height as usize);
        let half_diag = (w as f64).hypot(h as f64) / 2.0;
        let cam = Camera {
            principal: [
                (w as f64 - 1.0) / 2.0 + p.principal_offset[0],
                (h as f64 - 1.0) / 2.0 + p.principal_offset[1],
            ],
            tilt: [p.tilt[0] / half_diag, p.tilt[1] / half_diag],
            k1: -p.distortion * (1.0 - p.k2_ratio),
            k2: -p.distortion * p.k2_ratio,
            norm_radius: half_diag,
            bottom_shrink: p.parallax_corner_px / half_diag,
        };
        let mut geometry = build_geometry(&p, &cam, &mut Rng::stream(preset, seed, "geometry"));
        geometry.shift(shift_px);
        let canvas = draw(
            &p,
            &cam,
            &geometry,
            &mut Rng::stream(preset, seed, "drawing"),
        );
        let truth = make_truth(preset, seed, &p, &geometry)?;
        Ok(Drawn {
            preset: preset.to_string(),
            seed,
            p,
            canvas,
            truth,
        })
    }

    /// The frame with `occluder` (`[x0, y0, x1, y1]`, pixels) hiding part of it and the
    /// sensor noise of frame `frame` (0 is [`render`]'s).
    fn finish(&self, occluder: Option<[f64; 4]>, frame: u64) -> anyhow::Result<(GrayImage, Truth)> {
        let p = &self.p;
        let w = p.width as usize;
        let mut canvas = self.canvas.clone();
        if let Some(rect) = occluder {
            hide(p, rect, &mut canvas);
        }
        let mut noise = if frame == 0 {
            Rng::stream(&self.preset, self.seed, "sensor")
        } else {
            Rng::stream(&self.preset, self.seed, &format!("sensor {frame}"))
        };
        light_and_sensor(p, &mut canvas, &mut noise);
        let mut image = GrayImage::from_fn(p.width, p.height, |x, y| {
            image::Luma([canvas[y as usize * w + x as usize]
                .round()
                .clamp(0.0, 255.0) as u8])
        });
        if let Some(q) = p.jpeg_quality {
            image = jpeg_roundtrip(&image, q)?;
        }
        Ok((image, self.truth.clone()))
    }
}

/// Paints a part of the machine over the drawn block: matte, lit like the rest of the frame
/// (light and sensor come after), with antialiased borders.
fn hide(p: &Params, [x0, y0, x1, y1]: [f64; 4], canvas: &mut [f32]) {
    let value = (p.floor_level + 0.45 * (p.top_level - p.floor_level)) as f32;
    let (w, h) = (p.width as usize, p.height as usize);
    let cover = |v: f64, lo: f64, hi: f64| (v - lo + 0.5).min(hi - v + 0.5).clamp(0.0, 1.0);
    for y in 0..h {
        let cy = cover(y as f64, y0, y1);
        if cy == 0.0 {
            continue;
        }
        for x in 0..w {
            let c = (cy * cover(x as f64, x0, x1)) as f32;
            let px = &mut canvas[y * w + x];
            *px += c * (value - *px);
        }
    }
}

/// The block as the camera sees it: plane and image positions of every node.
struct Geometry {
    lattice: Lattice,
    plane: Vec<[f64; 2]>,
    top: Vec<[f64; 2]>,
    bottom: Vec<[f64; 2]>,
    warp: Warp,
    camera: Camera,
}

impl Geometry {
    /// Moves the block on the table by `shift_px` (pixels at the image centre).
    fn shift(&mut self, shift_px: [f64; 2]) {
        if shift_px == [0.0, 0.0] {
            return;
        }
        for (i, q) in self.plane.iter_mut().enumerate() {
            q[0] += shift_px[0];
            q[1] += shift_px[1];
            self.top[i] = self.camera.project(*q);
            self.bottom[i] = self.camera.project_bottom(*q);
        }
    }

    fn camera_at(&self, q: [f64; 2]) -> [f64; 2] {
        let m = self.camera.project(q);
        [(m[0] * 1e4).round() / 1e4, (m[1] * 1e4).round() / 1e4]
    }
}

fn build_geometry(p: &Params, cam: &Camera, rng: &mut Rng) -> Geometry {
    let (w, h) = (f64::from(p.width), f64::from(p.height));
    let half_diag = w.hypot(h) / 2.0;
    let mut warp = Warp::random(
        rng,
        p.disp_modes,
        p.disp_amp * p.cell_px,
        p.disp_wavelength * p.cell_px,
        p.disp_grad_max,
    );
    let fan_angle = rng.range(0.0, std::f64::consts::TAU);
    warp.fan = p.fan;
    warp.fan_dir = [fan_angle.cos(), fan_angle.sin()];
    warp.half_diag = half_diag;
    // Barrel distortion and tilt show more of the plane than the image size; the warp moves
    // lattice points by at most its amplitude (the fan only rotates about the centre).
    let extent = half_diag * (1.0 + p.distortion + p.tilt[0].abs() + p.tilt[1].abs())
        + p.principal_offset[0].hypot(p.principal_offset[1])
        + warp.max_shift()
        + p.cell_px;
    let mut lattice = Lattice::expand(
        &Expansion {
            cell_px: p.cell_px,
            ribbon_rad: p.ribbon_deg.to_radians(),
            expansion: p.expansion,
            row_sigma: p.row_sigma,
            row_corr: p.row_corr,
            flat_sigma: p.flat_sigma,
            extent,
        },
        rng,
    );
    let mut plane: Vec<[f64; 2]> = lattice.nodes.iter().map(|&q| warp.bend(q)).collect();
    let in_image = |q: [f64; 2], margin: f64| {
        let m = cam.project(q);
        m[0] >= margin && m[1] >= margin && m[0] <= w - 1.0 - margin && m[1] <= h - 1.0 - margin
    };

    if p.crushed {
        // Crush a cell well inside the frame so that its neighbours are all visible.
        let inner: Vec<usize> = (0..lattice.cells.len())
            .filter(|&c| {
                let centre = centroid(&plane, &lattice.cells[c]);
                in_image(centre, 0.25 * w.min(h))
            })
            .collect();
        if !inner.is_empty() {
            let centre = centroid(&plane, &lattice.cells[inner[rng.below(inner.len())]]);
            let dir = rng.range(0.0, std::f64::consts::PI);
            warp.crush = Some(Crush {
                centre,
                dir: [dir.cos(), dir.sin()],
                radius: p.cell_px * rng.range(0.9, 1.2),
                strength: rng.range(0.7, 0.85),
            });
            plane.iter_mut().for_each(|q| *q = warp.crush(*q));
        }
    }
    for q in plane.iter_mut() {
        q[0] += p.jitter * p.cell_px * rng.normal();
        q[1] += p.jitter * p.cell_px * rng.normal();
    }

    if p.missing_walls > 0 {
        // Tear out walls far from the crush and from each other, so every node keeps two.
        let mut touched = vec![false; plane.len()];
        let far_from_crush = |q: [f64; 2]| {
            warp.crush
                .as_ref()
                .is_none_or(|c| (q[0] - c.centre[0]).hypot(q[1] - c.centre[1]) > 3.0 * p.cell_px)
        };
        let mut candidates: Vec<usize> = (0..lattice.walls.len())
            .filter(|&i| {
                let wall = lattice.walls[i];
                in_image(plane[wall.a], p.cell_px)
                    && in_image(plane[wall.b], p.cell_px)
                    && far_from_crush(plane[wall.a])
            })
            .collect();
        let mut torn = 0;
        while torn < p.missing_walls && !candidates.is_empty() {
            let i = candidates.swap_remove(rng.below(candidates.len()));
            let wall = &mut lattice.walls[i];
            if touched[wall.a] || touched[wall.b] {
                continue;
            }
            wall.missing = true;
            touched[wall.a] = true;
            touched[wall.b] = true;
            torn += 1;
        }
    }

    let top = plane.iter().map(|&q| cam.project(q)).collect();
    let bottom = plane.iter().map(|&q| cam.project_bottom(q)).collect();
    Geometry {
        lattice,
        plane,
        top,
        bottom,
        warp,
        camera: cam.clone(),
    }
}

fn centroid(points: &[[f64; 2]], cell: &[usize; 6]) -> [f64; 2] {
    let mut c = [0.0; 2];
    for &n in cell {
        c[0] += points[n][0] / 6.0;
        c[1] += points[n][1] / 6.0;
    }
    c
}

/// Table, faces, bottom edges and top edges, in grey levels before light and sensor.
fn draw(p: &Params, cam: &Camera, g: &Geometry, rng: &mut Rng) -> Vec<f32> {
    let (w, h) = (p.width as usize, p.height as usize);
    let (wf, hf) = (w as f64, h as f64);
    let floor = p.floor_level as f32;
    let top = p.top_level as f32;
    let low = raster::value_noise(w, h, wf / 5.0, rng);
    let mid = raster::value_noise(w, h, p.cell_px.max(8.0) / 2.0, rng);
    let lowfreq = p.floor_lowfreq as f32;
    let mut canvas: Vec<f32> = low
        .iter()
        .zip(&mid)
        .map(|(l, m)| {
            floor + lowfreq * l + 0.4 * lowfreq * m + (p.floor_grain * rng.normal()) as f32
        })
        .collect();

    let mut layer = Layer::new(w, h);
    for _ in 0..p.scratches {
        let a = [rng.range(0.0, wf), rng.range(0.0, hf)];
        let len = rng.range(30.0, 250.0);
        let dir = rng.range(0.0, std::f64::consts::TAU);
        let b = [a[0] + len * dir.cos(), a[1] + len * dir.sin()];
        let amp = rng.range(3.0, 9.0) * if rng.chance(0.5) { 1.0 } else { -1.0 };
        layer.capsule(a, b, rng.range(0.6, 1.4), floor + amp as f32);
    }
    for _ in 0..p.clutter {
        let a = [rng.range(0.0, wf), rng.range(0.0, hf)];
        let len = rng.range(0.0, 6.0);
        let dir = rng.range(0.0, std::f64::consts::TAU);
        let b = [a[0] + len * dir.cos(), a[1] + len * dir.sin()];
        let value = floor + (top - floor) * rng.range(0.2, 0.5) as f32;
        layer.capsule(a, b, rng.range(2.0, 6.0), value);
    }
    layer.composite_onto(&mut canvas);
    if p.table_grid_px > 0.0 {
        let angle = rng.range(0.0, std::f64::consts::FRAC_PI_2);
        let amplitude = rng.range(3.0, 8.0) as f32;
        raster::grid_lines(&mut canvas, w, h, p.table_grid_px, angle, amplitude);
    }

    // A wall is drawn when some of it can reach the frame.
    let visible = |a: [f64; 2], b: [f64; 2], reach: f64| {
        a[0].max(b[0]) >= -reach
            && a[1].max(b[1]) >= -reach
            && a[0].min(b[0]) <= wf - 1.0 + reach
            && a[1].min(b[1]) <= hf - 1.0 + reach
    };
    let walls: Vec<_> = g
        .lattice
        .walls
        .iter()
        .filter(|wall| !wall.missing && visible(g.top[wall.a], g.top[wall.b], 8.0))
        .collect();

    // Inner faces and bottom edges, where the parallax moves them out from under the top edge.
    if cam.bottom_shrink > 0.0 {
        let face_top = floor + (top - floor) * p.face_rel as f32;
        let face_bottom = floor + (top - floor) * p.face_bottom as f32;
        let light = p.light_az_deg.to_radians();
        let mut bottom_lines = Vec::new();
        for wall in &walls {
            let (ta, tb) = (g.top[wall.a], g.top[wall.b]);
            let (ba, bb) = (g.bottom[wall.a], g.bottom[wall.b]);
            let dir = [tb[0] - ta[0], tb[1] - ta[1]];
            let len = dir[0].hypot(dir[1]).max(1e-9);
            let normal = [-dir[1] / len, dir[0] / len];
            let shift = [
                (ba[0] + bb[0] - ta[0] - tb[0]) / 2.0,
                (ba[1] + bb[1] - ta[1] - tb[1]) / 2.0,
            ];
            let across = shift[0] * normal[0] + shift[1] * normal[1];
            if across.abs() < 0.3 {
                continue;
            }
            // Faces turned towards the light are brighter.
            let facing = (shift[1].atan2(shift[0]) - light).cos() as f32;
            let lit = 1.0 + 0.25 * facing;
            layer.face(ta, tb, ba, bb, face_top * lit, face_bottom * lit);
            bottom_lines.push((ba, bb, wall.double));
        }
        layer.composite_onto(&mut canvas);
        let line_value = floor + (top - floor) * p.bottom_line as f32;
        for (a, b, double) in bottom_lines {
            let width = p.wall_px * if double { p.double_factor } else { 1.0 };
            layer.capsule(a, b, width * (1.0 - cam.bottom_shrink), line_value);
        }
        layer.composite_onto(&mut canvas);
    }

    let texture = raster::value_noise(w, h, (p.cell_px / 4.0).max(3.0), rng);
    // Top edges: pieces between projected points of the straight plane wall, short enough
    // that the distortion's curvature within a piece is far below a hundredth of a pixel.
    let light = p.light_az_deg.to_radians();
    for wall in &walls {
        let (qa, qb) = (g.plane[wall.a], g.plane[wall.b]);
        let (ta, tb) = (g.top[wall.a], g.top[wall.b]);
        let angle = (tb[1] - ta[1]).atan2(tb[0] - ta[0]);
        let mut value = p.top_level
            * (1.0 + p.top_orient * (2.0 * (angle - light)).cos())
            * (1.0 + p.top_var * rng.normal());
        let width = if wall.double {
            value *= 1.04;
            p.wall_px * p.double_factor
        } else {
            p.wall_px
        };
        let len = (tb[0] - ta[0]).hypot(tb[1] - ta[1]);
        let pieces = (len / 12.0).ceil().max(1.0) as usize;
        let mut prev = ta;
        for i in 1..=pieces {
            let t = i as f64 / pieces as f64;
            let next = if i == pieces {
                tb
            } else {
                cam.project([qa[0] + t * (qb[0] - qa[0]), qa[1] + t * (qb[1] - qa[1])])
            };
            layer.capsule(prev, next, width, value as f32);
            prev = next;
        }
    }
    layer.modulate(&texture, p.top_texture as f32);
    layer.composite_onto(&mut canvas);

    if p.seam_depth > 0.0 {
        // The seam runs along the glued flat and opens out where the foils part at the nodes.
        let width = p.wall_px * p.double_factor;
        let seam = floor + (top - floor) * (1.0 - p.seam_depth) as f32;
        for wall in walls.iter().filter(|w| w.double) {
            let (qa, qb) = (g.plane[wall.a], g.plane[wall.b]);
            let len = (qb[0] - qa[0]).hypot(qb[1] - qa[1]).max(1e-9);
            let margin = (0.6 * width / len).min(0.45);
            let pieces = (len / 12.0).ceil().max(1.0) as usize;
            let at =
                |t: f64| cam.project([qa[0] + t * (qb[0] - qa[0]), qa[1] + t * (qb[1] - qa[1])]);
            let mut prev = at(margin);
            for i in 1..=pieces {
                let next = at(margin + (1.0 - 2.0 * margin) * i as f64 / pieces as f64);
                layer.capsule(prev, next, width * p.seam_width, seam);
                prev = next;
            }
        }
        layer.composite_onto(&mut canvas);
    }
    canvas
}

/// Uneven light, glare, optical blur and sensor noise, in place.
fn light_and_sensor(p: &Params, canvas: &mut [f32], rng: &mut Rng) {
    let (w, h) = (p.width as usize, p.height as usize);
    let (cx, cy) = ((w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0);
    let half_diag = (w as f64).hypot(h as f64) / 2.0;
    let low = raster::value_noise(w, h, w as f64 / 3.0, rng);
    let grad_dir = rng.range(0.0, std::f64::consts::TAU);
    let (gx, gy) = (grad_dir.cos(), grad_dir.sin());
    let glare_at = [
        rng.range(0.1, 0.9) * w as f64,
        rng.range(0.1, 0.9) * h as f64,
    ];
    let glare_angle = rng.range(0.0, std::f64::consts::PI);
    let (sa, ca) = glare_angle.sin_cos();
    let sigma_a = p.glare_sigma * 2.0 * half_diag;
    let sigma_b = sigma_a / p.glare_aspect;
    for y in 0..h {
        let dy = y as f64 - cy;
        for x in 0..w {
            let dx = x as f64 - cx;
            let i = y * w + x;
            let r2 = (dx * dx + dy * dy) / (half_diag * half_diag);
            let illum = (1.0 + p.illum_grad * (gx * dx + gy * dy) / half_diag)
                * (1.0 - p.vignette * r2)
                * (1.0 + p.illum_lowfreq * f64::from(low[i]));
            let mut v = f64::from(canvas[i]) * illum;
            if p.glare_amp > 0.0 {
                let (ex, ey) = (x as f64 - glare_at[0], y as f64 - glare_at[1]);
                let (u, t) = (ca * ex + sa * ey, -sa * ex + ca * ey);
                let q = u * u / (sigma_a * sigma_a) + t * t / (sigma_b * sigma_b);
                v += p.glare_amp * (-0.5 * q.powf(p.glare_flatness)).exp();
            }
            canvas[i] = v as f32;
        }
    }
    raster::motion_blur(canvas, w, h, p.motion_px, p.motion_deg.to_radians());
    raster::gaussian_blur(canvas, w, h, p.psf_sigma);
    raster::sensor_noise(canvas, p.noise_sigma, p.shot, rng);
}

/// Encodes and decodes the frame as baseline JPEG at `quality`, as a camera's MJPEG stream
/// or a factory photo would have it.
///
/// ```
/// use imageproc::gray_image;
/// let img = gray_image!(
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200;
///     10, 10, 200, 200, 10, 10, 200, 200);
/// let out = honeycombd::tools::synth::jpeg_roundtrip(&img, 50).unwrap();
/// assert_eq!(out.dimensions(), (8, 8));
/// assert_ne!(out, img); // ringing at the sharp edges
/// assert!(out.get_pixel(2, 3)[0] > 150 && out.get_pixel(0, 3)[0] < 60);
/// ```
pub fn jpeg_roundtrip(image: &GrayImage, quality: u8) -> anyhow::Result<GrayImage> {
    let mut bytes = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality).encode(
        image.as_raw(),
        image.width(),
        image.height(),
        image::ExtendedColorType::L8,
    )?;
    Ok(image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)?.into_luma8())
}

/// The truth file: the graph ([`TruthGraph`]) and everything sampled for the frame.
fn make_truth(preset: &str, seed: u64, p: &Params, g: &Geometry) -> anyhow::Result<Truth> {
    let (w, h) = (f64::from(p.width), f64::from(p.height));
    let graph = TruthGraph::new(p.width, p.height, &g.top, &g.lattice);
    let round = |v: f64| (v * 1e4).round() / 1e4;
    let mut params = serde_json::to_value(p)?;
    let missing: Vec<[f64; 2]> = g
        .lattice
        .walls
        .iter()
        .filter(|w| w.missing)
        .map(|w| {
            let (a, b) = (g.top[w.a], g.top[w.b]);
            [round((a[0] + b[0]) / 2.0), round((a[1] + b[1]) / 2.0)]
        })
        .collect();
    params["missing_wall_midpoints_px"] = serde_json::to_value(missing)?;
    params["crush"] = serde_json::to_value(&g.warp.crush)?;
    if let Some(c) = &g.warp.crush {
        params["crush_centre_px"] = serde_json::to_value(g.camera_at(c.centre))?;
    }
    params["camera"] = serde_json::to_value(&g.camera)?;
    params["cells_in_image"] = serde_json::to_value(
        g.lattice
            .cells
            .iter()
            .filter(|c| {
                let m = centroid(&g.top, c);
                m[0] >= 0.0 && m[1] >= 0.0 && m[0] <= w - 1.0 && m[1] <= h - 1.0
            })
            .count(),
    )?;
    Ok(Truth {
        width: p.width,
        height: p.height,
        preset: preset.to_string(),
        seed,
        cell_size_px: graph.cell_size_px,
        wall_px: round(p.wall_px),
        nodes: graph.nodes,
        edges: graph.edges,
        params,
    })
}

/// The graph part of a truth file: listed nodes (2 px inside the frame), their real degree,
/// walls with both nodes listed, and the cell size from the median cell area near the centre.
pub(crate) struct TruthGraph {
    pub nodes: Vec<TruthNode>,
    pub edges: Vec<TruthEdge>,
    pub cell_size_px: f64,
    /// The truth id of each lattice node, `u32::MAX` for nodes not listed.
    pub ids: Vec<u32>,
}

impl TruthGraph {
    /// `top` holds the image position of every lattice node.
    pub(crate) fn new(width: u32, height: u32, top: &[[f64; 2]], lattice: &Lattice) -> TruthGraph {
        let (w, h) = (f64::from(width), f64::from(height));
        let mut degree = vec![0u8; top.len()];
        for wall in lattice.walls.iter().filter(|w| !w.missing) {
            degree[wall.a] += 1;
            degree[wall.b] += 1;
        }
        let round = |v: f64| (v * 1e4).round() / 1e4;
        let mut ids = vec![u32::MAX; top.len()];
        let mut nodes = Vec::new();
        for (n, q) in top.iter().enumerate() {
            if q[0] >= 2.0 && q[0] <= w - 3.0 && q[1] >= 2.0 && q[1] <= h - 3.0 {
                ids[n] = nodes.len() as u32;
                nodes.push(TruthNode {
                    id: ids[n],
                    x: round(q[0]),
                    y: round(q[1]),
                    degree: degree[n],
                });
            }
        }
        let edges = lattice
            .walls
            .iter()
            .filter(|wall| !wall.missing && ids[wall.a] != u32::MAX && ids[wall.b] != u32::MAX)
            .map(|wall| TruthEdge {
                a: ids[wall.a],
                b: ids[wall.b],
            })
            .collect();

        // Median area of the cells whose centre is nearest the image centre.
        let centre = [(w - 1.0) / 2.0, (h - 1.0) / 2.0];
        let mut near: Vec<(f64, f64)> = lattice
            .cells
            .iter()
            .map(|cell| {
                let c = centroid(top, cell);
                let mut area = 0.0;
                for i in 0..6 {
                    let (a, b) = (top[cell[i]], top[cell[(i + 1) % 6]]);
                    area += a[0] * b[1] - b[0] * a[1];
                }
                ((c[0] - centre[0]).hypot(c[1] - centre[1]), area.abs() / 2.0)
            })
            .collect();
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        let radius = 0.25 * w.min(h);
        let count = near.iter().take_while(|c| c.0 <= radius).count().max(7);
        let mut areas: Vec<f64> = near.iter().take(count).map(|c| c.1).collect();
        areas.sort_by(f64::total_cmp);
        let median = areas[areas.len() / 2];
        TruthGraph {
            nodes,
            edges,
            cell_size_px: round((2.0 * median / 3f64.sqrt()).sqrt()),
            ids,
        }
    }
}
