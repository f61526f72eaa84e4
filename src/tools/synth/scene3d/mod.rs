//! The 3D mode of the renderer (`synth --preset 3d_*`): a honeycomb block as real geometry,
//! seen through the calibrated camera model ([`crate::calib::model`]) and ray-cast.
//!
//! It owns the 3D presets, the scene (walls from the 2D layout of [`super::lattice`] as
//! vertical foils of real thickness and depth, the table or light panel under them, the
//! lights), the shading of its materials and the truth of its frames. A frame is made so:
//!
//! 1. **layout**: the same glued, unevenly expanded ribbons as the 2D presets, in table
//!    millimetres; every wall becomes a vertical box of one foil's thickness (two for the
//!    bonded flats) from the top face down to the table ([`walls`]);
//! 2. **camera**: a [`Camera`] (pinhole + Brown–Conrady) at a [`Pose`] above the block,
//!    optionally tilted;
//! 3. **ray casting**: every pixel is the mean of N×N jittered rays over its area (the
//!    sensor's box footprint). A ray finds the first foil face or the floor; foil faces are
//!    metal mirrors (Schlick's Fresnel for aluminium, a surface wave and gloss on the normal,
//!    a rolled-foil texture) and reflect the next ray, up to two or three bounces; the table
//!    is lit by a key light and an overhead area light with soft shadows from the walls, the
//!    light panel glows;
//! 4. **top face**: the cut edges of the foils are thinner than a pixel, so instead of being
//!    sampled they are drawn analytically over the cast image (`raster::Layer` capsules
//!    between projected points of the edge, of the edge's projected width), which makes
//!    their centre lines exact; nothing can hide them, they are the highest surface;
//! 5. **lens and sensor**: natural vignetting (cos⁴), optical blur, read and shot noise in
//!    linear light, gamma, 8-bit quantisation and JPEG.
//!
//! Truth nodes are the projected top-face junctions, as for the 2D presets; the truth's
//! `params` add the nodes in table millimetres and the camera (model and pose).

mod texture;
mod walls;

use super::lattice::{Expansion, Lattice, Warp};
use super::raster::{self, Layer};
use super::rng::Rng;
use super::TruthGraph;
use crate::calib::model::{dot, Camera, Pose};
use crate::tools::truth::Truth;
use image::GrayImage;
use serde::Serialize;
use walls::{Hit, Surface, Walls, V3};

/// The 3D preset names, one per configuration of issue 15.
pub const PRESETS: &[&str] = &["3d_above", "3d_table", "3d_deep", "3d_tilt", "3d_blur"];

/// Image size when none is asked for.
pub const DEFAULT_SIZE: [u32; 2] = [1280, 960];

/// How the block is lit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Lighting {
    /// Room light: an overhead area light and a key light at an angle; the table is dark.
    Above,
    /// The block stands on a backlit panel in a dim room.
    LightTable,
}

/// Everything that varies between frames; written to the truth's `params`.
#[derive(Debug, Clone, Serialize)]
struct Params {
    width: u32,
    height: u32,
    lighting: Lighting,
    /// Nominal cell size and single-foil width in pixels at the image centre.
    cell_px: f64,
    foil_px: f64,
    foil_mm: f64,
    cell_mm: f64,
    /// Thickness of a bonded flat (two foils and the adhesive) in foils.
    double_factor: f64,
    depth_mm: f64,
    /// Distance from the camera to the top face along the optical axis.
    camera_distance_mm: f64,
    ribbon_deg: f64,
    expansion: f64,
    row_sigma: f64,
    row_corr: f64,
    flat_sigma: f64,
    /// Per-node jitter, displacement amplitude and wavelength, in cells.
    jitter: f64,
    disp_amp: f64,
    disp_wavelength: f64,
    /// Camera tilt from looking straight down, and the direction it leans to.
    tilt_deg: f64,
    tilt_azimuth_deg: f64,
    /// Distortion in OpenCV's terms.
    k1: f64,
    k2: f64,
    p1: f64,
    p2: f64,
    principal_offset: [f64; 2],
    /// fy / fx.
    aspect: f64,
    /// Key light: elevation above the table, azimuth, angular radius; its share of the light
    /// on a horizontal surface in the open, and the overhead area light's and the room's.
    key_elevation_deg: f64,
    key_azimuth_deg: f64,
    key_radius_deg: f64,
    key_share: f64,
    area_radius_deg: f64,
    area_share: f64,
    room_share: f64,
    table_albedo: f64,
    table_texture: f64,
    /// A face sheet bonded under the block (lit from above only): the cells' floor is
    /// rolled aluminium sheet of this albedo instead of the table.
    bottom_skin: Option<f64>,
    /// Light panel: unevenness (relative), and the room light relative to the panel.
    panel_unevenness: f64,
    room_on_table: f64,
    /// Cut foil edges: diffuse albedo and its variation from wall to wall and along a wall.
    edge_albedo: f64,
    edge_var: f64,
    /// Foil faces: mirror reflectance (haze and oxide below bare aluminium), diffuse part,
    /// surface wave and gloss (radians of normal tilt), brightness texture.
    foil_specular: f64,
    foil_diffuse: f64,
    foil_wave: f64,
    foil_gloss: f64,
    foil_texture: f64,
    bounces: usize,
    /// Grey level of the reference radiance (the panel, or a lit top edge) after gamma.
    reference_grey: f64,
    gamma: f64,
    psf_sigma: f64,
    /// Read noise (linear grey levels) and shot noise (variance per linear grey level).
    noise_sigma: f64,
    shot: f64,
    jpeg_quality: Option<u8>,
}

impl Params {
    fn for_preset(preset: &str, seed: u64, size: [u32; 2]) -> anyhow::Result<Params> {
        if !PRESETS.contains(&preset) {
            return Err(crate::input_error(format!(
                "unknown 3D synth preset `{preset}`; the 3D presets are {}",
                PRESETS.join(", ")
            )));
        }
        let r = &mut Rng::stream(preset, seed, "params");
        let cell_px = r.range(15f64.ln(), 60f64.ln()).exp();
        let foil_px = r.range(0.4, 0.8);
        let foil_mm = r.range(0.06, 0.10);
        let mm_per_px = foil_mm / foil_px;
        let lighting = match preset {
            "3d_above" => Lighting::Above,
            "3d_table" | "3d_deep" => Lighting::LightTable,
            // The tilted and blurred configurations come in both lights, by seed.
            _ if seed.is_multiple_of(2) => Lighting::Above,
            _ => Lighting::LightTable,
        };
        let axis = if r.chance(0.5) { 0.0 } else { 90.0 };
        let mut p = Params {
            width: size[0],
            height: size[1],
            lighting,
            cell_px,
            foil_px,
            foil_mm,
            cell_mm: cell_px * mm_per_px,
            double_factor: r.range(2.0, 2.3),
            depth_mm: r.range(10.0, 25.0),
            camera_distance_mm: r.range(400.0, 900.0),
            ribbon_deg: axis + r.range(-20.0, 20.0),
            expansion: r.range(0.9, 1.05),
            row_sigma: r.range(0.03, 0.08),
            row_corr: r.range(0.3, 0.7),
            flat_sigma: r.range(0.03, 0.06),
            jitter: r.range(0.008, 0.015),
            disp_amp: r.range(0.05, 0.12),
            disp_wavelength: r.range(5.0, 10.0),
            tilt_deg: r.range(0.0, 1.0),
            tilt_azimuth_deg: r.range(0.0, 360.0),
            k1: r.range(-0.25, 0.05),
            k2: r.range(-0.1, 0.1),
            p1: r.range(-3e-4, 3e-4),
            p2: r.range(-3e-4, 3e-4),
            principal_offset: [
                r.range(-0.01, 0.01) * f64::from(size[0]),
                r.range(-0.01, 0.01) * f64::from(size[1]),
            ],
            aspect: 1.0 + r.range(-0.002, 0.002),
            key_elevation_deg: r.range(35.0, 65.0),
            key_azimuth_deg: r.range(0.0, 360.0),
            key_radius_deg: r.range(1.5, 4.0),
            key_share: r.range(0.45, 0.65),
            area_radius_deg: r.range(20.0, 35.0),
            area_share: 0.0,
            room_share: r.range(0.05, 0.12),
            table_albedo: r.range(0.06, 0.2),
            table_texture: r.range(0.1, 0.25),
            panel_unevenness: r.range(0.02, 0.05),
            room_on_table: r.range(0.08, 0.15),
            edge_albedo: r.range(0.55, 0.85),
            edge_var: r.range(0.05, 0.12),
            foil_specular: r.range(0.6, 0.85),
            foil_diffuse: r.range(0.04, 0.12),
            foil_wave: r.range(0.01, 0.04),
            foil_gloss: r.range(0.01, 0.03),
            foil_texture: r.range(0.05, 0.15),
            bounces: 2,
            reference_grey: r.range(205.0, 230.0),
            gamma: r.range(2.0, 2.4),
            psf_sigma: r.range(0.6, 0.85),
            noise_sigma: r.range(1.0, 2.0),
            shot: r.range(0.2, 0.4),
            jpeg_quality: r.chance(0.5).then(|| r.range(85.0, 95.0) as u8),
            bottom_skin: None,
        };
        // Drawn last, so the other values of a seed stay what they were without it.
        if lighting == Lighting::Above && r.chance(0.3) {
            p.bottom_skin = Some(r.range(0.3, 0.5));
        }
        // A white horizontal surface in the open gets exactly 1.
        let key_cos = p.key_elevation_deg.to_radians().sin();
        p.area_share = 1.0 - p.key_share * key_cos - p.room_share;
        if lighting == Lighting::LightTable {
            p.reference_grey = r.range(236.0, 244.0);
            p.bounces = 3;
        }
        match preset {
            "3d_deep" => p.depth_mm = 40.0,
            "3d_tilt" => p.tilt_deg = 10.0,
            "3d_blur" => p.psf_sigma = r.range(1.4, 2.2),
            _ => {}
        }
        Ok(p)
    }
}

/// A camera model at a pose: what the renderer sees through and what its truth is in.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct View {
    pub camera: Camera,
    /// Table frame → camera frame.
    pub pose: Pose,
}

impl View {
    /// Pixel where a table-frame point (mm) is seen.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        self.camera.project(self.pose.to_camera(p))
    }

    fn eye(&self) -> Eye {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let mut corners = Vec::with_capacity((w + 1) * (h + 1));
        for j in 0..=h {
            for i in 0..=w {
                let uv = [i as f64 - 0.5, j as f64 - 0.5];
                let ray = self.camera.undistort(uv).unwrap_or([f64::NAN; 2]);
                corners.push(ray);
            }
        }
        Eye {
            camera: self.camera,
            rotation: self.pose.rotation(),
            centre: self.pose.camera_centre(),
            corners,
        }
    }
}

/// [`View`] with its rotation and centre computed once, and the undistorted rays of the
/// pixel corners, for many rays.
struct Eye {
    camera: Camera,
    rotation: crate::calib::model::Matrix3,
    centre: V3,
    /// Undistorted normalized coordinates at pixel corners `(i − ½, j − ½)`, row by row.
    corners: Vec<[f64; 2]>,
}

impl Eye {
    /// The ray through pixel position `px`: origin and unit direction in the table frame,
    /// and the cosine of its angle to the optical axis. Within the image the undistorted
    /// coordinates are interpolated between the pixel's corners: across one pixel the
    /// lens's undistortion is linear to far below a thousandth of a pixel, and Newton's
    /// method per ray would cost more than the ray.
    fn ray(&self, px: [f64; 2]) -> Option<(V3, V3, f64)> {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let (fx, fy) = (px[0] + 0.5, px[1] + 0.5);
        let (i, j) = (fx.floor(), fy.floor());
        let interpolated = (i >= 0.0 && j >= 0.0 && (i as usize) < w && (j as usize) < h)
            .then(|| {
                let (i, j, tx, ty) = (i as usize, j as usize, fx - i, fy - j);
                let at = |a: usize, b: usize| self.corners[b * (w + 1) + a];
                let (p00, p10, p01, p11) = (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1));
                let mix = |k: usize| {
                    let top = p00[k] + (p10[k] - p00[k]) * tx;
                    let bottom = p01[k] + (p11[k] - p01[k]) * tx;
                    top + (bottom - top) * ty
                };
                [mix(0), mix(1)]
            })
            .filter(|c| c[0].is_finite() && c[1].is_finite());
        let c = match interpolated {
            Some(c) => c,
            None => self.camera.undistort(px)?,
        };
        let len = (c[0] * c[0] + c[1] * c[1] + 1.0).sqrt();
        let d = crate::calib::model::mul_transposed(&self.rotation, [c[0], c[1], 1.0]);
        Some((self.centre, [d[0] / len, d[1] / len, d[2] / len], 1.0 / len))
    }
}

/// Renders frame `seed` of 3D preset `preset` at `size` (default [`DEFAULT_SIZE`]) and its
/// truth. The same arguments give the same bytes on every machine, whatever the threads.
pub fn render(
    preset: &str,
    seed: u64,
    size: Option<[u32; 2]>,
) -> anyhow::Result<(GrayImage, Truth)> {
    let size = size.unwrap_or(DEFAULT_SIZE);
    if size[0] < 16 || size[1] < 16 || size[0] > 8192 || size[1] > 8192 {
        return Err(crate::input_error(format!(
            "--size {}x{}: each side must be 16 to 8192 pixels",
            size[0], size[1]
        )));
    }
    let p = Params::for_preset(preset, seed, size)?;
    let view = make_view(&p);
    render_params(preset, seed, &p, &view, 0)
}

/// Renders the block of 3D preset `preset`, seed `seed`, `height_mm` tall on the table, seen
/// through `view` instead of the preset's own camera (a calibration scene's camera, whose
/// table frame is the table board's: the block stands on z = 0, z points away from the
/// camera). Cell and foil keep the preset's size in pixels at the top face, so their
/// millimetres follow the camera's scale. `frame` draws only the sensor noise: frames 0, 1, …
/// of one seed are one still block filmed frame after frame.
pub fn render_block(
    preset: &str,
    seed: u64,
    view: &View,
    height_mm: f64,
    frame: u64,
) -> anyhow::Result<(GrayImage, Truth)> {
    let cam = &view.camera;
    let mut p = Params::for_preset(preset, seed, [cam.width, cam.height])?;
    let centre = view.pose.camera_centre();
    let r = view.pose.rotation();
    // The optical axis in the table frame, and how far along it the top face is.
    let axis = [r[2][0], r[2][1], r[2][2]];
    let distance = (-height_mm - centre[2]) / axis[2];
    let mm_per_px = distance / cam.fx;
    p.depth_mm = height_mm;
    p.camera_distance_mm = distance;
    p.foil_mm = p.foil_px * mm_per_px;
    p.cell_mm = p.cell_px * mm_per_px;
    p.tilt_deg = axis[2].clamp(-1.0, 1.0).acos().to_degrees();
    p.tilt_azimuth_deg = axis[1].atan2(axis[0]).to_degrees();
    [p.k1, p.k2, p.p1, p.p2] = [cam.k1, cam.k2, cam.p1, cam.p2];
    p.principal_offset = [
        cam.cx - (f64::from(cam.width) - 1.0) / 2.0,
        cam.cy - (f64::from(cam.height) - 1.0) / 2.0,
    ];
    p.aspect = cam.fy / cam.fx;
    render_params(preset, seed, &p, view, frame)
}

fn render_params(
    preset: &str,
    seed: u64,
    p: &Params,
    view: &View,
    frame: u64,
) -> anyhow::Result<(GrayImage, Truth)> {
    let p = p.clone();
    let view = *view;
    let eye = view.eye();
    let (layout, lattice) = make_layout(&p, &eye, &mut Rng::stream(preset, seed, "geometry"));
    let top = -p.depth_mm;
    let thickness = |double: bool| p.foil_mm * if double { p.double_factor } else { 1.0 };
    let boxes: Vec<(usize, usize, f64)> = lattice
        .walls
        .iter()
        .map(|w| (w.a, w.b, thickness(w.double)))
        .collect();
    let scene = Scene::new(&p, Walls::new(&layout, &boxes, top), seed);
    let (w, h) = (p.width as usize, p.height as usize);
    let mut canvas = sample_image(&eye, w, h, texture::key(seed, 1), |o, d, rng, past_top| {
        scene.primary(o, d, rng, past_top)
    });

    // The top face over the cast image.
    let mut layer = Layer::new(w, h);
    let mut wall_rng = Rng::stream(preset, seed, "walls");
    for (i, wall) in lattice.walls.iter().enumerate() {
        let (a, b) = (layout[wall.a], layout[wall.b]);
        let (Some(pa), Some(pb)) = (
            view.project([a[0], a[1], top]),
            view.project([b[0], b[1], top]),
        ) else {
            continue;
        };
        let reach = 4.0;
        if pa[0].max(pb[0]) < -reach
            || pa[1].max(pb[1]) < -reach
            || pa[0].min(pb[0]) > w as f64 + reach
            || pa[1].min(pb[1]) > h as f64 + reach
        {
            continue;
        }
        let factor = 1.0 + p.edge_var * wall_rng.normal();
        let half = thickness(wall.double) / 2.0;
        let len = (pb[0] - pa[0]).hypot(pb[1] - pa[1]);
        let pieces = (len / 6.0).ceil().max(1.0) as usize;
        let dir = [b[0] - a[0], b[1] - a[1]];
        let wall_len = dir[0].hypot(dir[1]).max(1e-12);
        let n = [-dir[1] / wall_len, dir[0] / wall_len];
        let at = |t: f64| [a[0] + t * dir[0], a[1] + t * dir[1]];
        let mut prev = pa;
        for k in 1..=pieces {
            let t = k as f64 / pieces as f64;
            let next = if k == pieces {
                pb
            } else {
                match view.project([at(t)[0], at(t)[1], top]) {
                    Some(q) => q,
                    None => break,
                }
            };
            // The edge's projected width across the piece.
            let m = at(t - 0.5 / pieces as f64);
            let (Some(q0), Some(q1)) = (
                view.project([m[0] - half * n[0], m[1] - half * n[1], top]),
                view.project([m[0] + half * n[0], m[1] + half * n[1], top]),
            ) else {
                break;
            };
            let (ex, ey) = (next[0] - prev[0], next[1] - prev[1]);
            let el = ex.hypot(ey).max(1e-12);
            let width = ((q1[0] - q0[0]) * ey - (q1[1] - q0[1]) * ex).abs() / el;
            let along = wall_len * (t - 0.5 / pieces as f64);
            let value = scene.top_edge(i, along) * factor;
            layer.capsule(prev, next, width, value as f32);
            prev = next;
        }
    }
    layer.composite_onto(&mut canvas);

    let sensor = match frame {
        0 => Rng::stream(preset, seed, "sensor"),
        k => Rng::stream(preset, seed, &format!("sensor {k}")),
    };
    lens_and_sensor(&p, &eye, &mut canvas, &mut { sensor });
    let mut image = GrayImage::from_fn(p.width, p.height, |x, y| {
        image::Luma([canvas[y as usize * w + x as usize]
            .round()
            .clamp(0.0, 255.0) as u8])
    });
    if let Some(q) = p.jpeg_quality {
        image = super::jpeg_roundtrip(&image, q)?;
    }
    let truth = make_truth(preset, seed, &p, &view, &layout, &lattice)?;
    Ok((image, truth))
}

/// The camera: focal length from the foil's size in pixels at the given distance, the
/// optical axis through the layout's origin on the top face.
fn make_view(p: &Params) -> View {
    let mm_per_px = p.foil_mm / p.foil_px;
    let fx = p.camera_distance_mm / mm_per_px;
    let camera = Camera {
        width: p.width,
        height: p.height,
        fx,
        fy: fx * p.aspect,
        cx: (f64::from(p.width) - 1.0) / 2.0 + p.principal_offset[0],
        cy: (f64::from(p.height) - 1.0) / 2.0 + p.principal_offset[1],
        k1: p.k1,
        k2: p.k2,
        p1: p.p1,
        p2: p.p2,
        k3: 0.0,
    };
    let (tilt, az) = (p.tilt_deg.to_radians(), p.tilt_azimuth_deg.to_radians());
    let rvec = [tilt * az.cos(), tilt * az.sin(), 0.0];
    let r = crate::calib::model::rodrigues_to_matrix(rvec);
    // t = (0, 0, distance) − R · (0, 0, top): the top-face origin is on the axis.
    let top = -p.depth_mm;
    let tvec = [
        -r[0][2] * top,
        -r[1][2] * top,
        p.camera_distance_mm - r[2][2] * top,
    ];
    View {
        camera,
        pose: Pose { rvec, tvec },
    }
}

/// The 2D layout in table mm: the lattice, bent and jittered, covering all the table the
/// camera sees (the table level is seen wider than the top face).
fn make_layout(p: &Params, eye: &Eye, rng: &mut Rng) -> (Vec<[f64; 2]>, Lattice) {
    let (w, h) = (f64::from(p.width), f64::from(p.height));
    let mut extent = 0.0f64;
    for (x, y) in [
        (0.0, 0.0),
        (w, 0.0),
        (0.0, h),
        (w, h),
        (w / 2.0, 0.0),
        (w / 2.0, h),
        (0.0, h / 2.0),
        (w, h / 2.0),
    ] {
        if let Some((o, d, _)) = eye.ray([x - 0.5, y - 0.5]) {
            for z in [-p.depth_mm, 0.0] {
                if d[2] > 0.0 {
                    let s = (z - o[2]) / d[2];
                    extent = extent
                        .max((o[0] + s * d[0]).abs())
                        .max((o[1] + s * d[1]).abs());
                }
            }
        }
    }
    let warp = Warp::random(
        rng,
        4,
        p.disp_amp * p.cell_mm,
        p.disp_wavelength * p.cell_mm,
        0.4,
    );
    let lattice = Lattice::expand(
        &Expansion {
            cell_px: p.cell_mm,
            ribbon_rad: p.ribbon_deg.to_radians(),
            expansion: p.expansion,
            row_sigma: p.row_sigma,
            row_corr: p.row_corr,
            flat_sigma: p.flat_sigma,
            extent: extent + warp.max_shift() + p.cell_mm,
        },
        rng,
    );
    let layout = lattice
        .nodes
        .iter()
        .map(|&q| {
            let b = warp.bend(q);
            [
                b[0] + p.jitter * p.cell_mm * rng.normal(),
                b[1] + p.jitter * p.cell_mm * rng.normal(),
            ]
        })
        .collect();
    (layout, lattice)
}

/// What one ray of a pixel saw: its radiance (`None` where it meets what is drawn over the
/// image afterwards) and which surface, so that pixels where the rays disagree get more.
struct Seen {
    radiance: Option<f64>,
    surface: u64,
}

/// Rays per pixel side at first, and where those saw more than one surface.
const COARSE: usize = 2;
const FINE: usize = 4;

/// Per-pixel means of jittered rays over each pixel's area (the sensor's box footprint,
/// centred on the integer pixel coordinates), on all cores: 2×2 rays, and 4×4 more in pixels
/// where those saw different surfaces (an edge), so the cost goes where the edges are. A
/// pixel where every ray meets what is drawn over the image asks once more, for its centre
/// ray, with the last argument of `value` true (see past the top face).
fn sample_image(
    eye: &Eye,
    width: usize,
    height: usize,
    key: u64,
    value: impl Fn(V3, V3, &mut Rng, bool) -> Seen + Sync,
) -> Vec<f32> {
    let mut out = vec![0.0f32; width * height];
    let rows_per_chunk = 4;
    let chunks = std::sync::Mutex::new(out.chunks_mut(width * rows_per_chunk).enumerate());
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(16);
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| loop {
                let Some((c, chunk)) = chunks.lock().map(|mut it| it.next()).ok().flatten() else {
                    return;
                };
                for (i, px) in chunk.iter_mut().enumerate() {
                    let index = c * width * rows_per_chunk + i;
                    let (x, y) = ((index % width) as f64, (index / width) as f64);
                    let mut rng =
                        Rng::new(key ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
                    let (mut sum, mut count) = (0.0, 0usize);
                    let mut first: Option<u64> = None;
                    let mut edge = false;
                    for n in [COARSE, FINE] {
                        for sy in 0..n {
                            for sx in 0..n {
                                let u = x - 0.5 + (sx as f64 + rng.unit()) / n as f64;
                                let v = y - 0.5 + (sy as f64 + rng.unit()) / n as f64;
                                let Some((o, d, _)) = eye.ray([u, v]) else {
                                    continue;
                                };
                                let seen = value(o, d, &mut rng, false);
                                edge |= *first.get_or_insert(seen.surface) != seen.surface;
                                if let Some(l) = seen.radiance {
                                    sum += l;
                                    count += 1;
                                }
                            }
                        }
                        if !edge {
                            break;
                        }
                    }
                    if count == 0 {
                        if let Some((o, d, _)) = eye.ray([x, y]) {
                            sum = value(o, d, &mut rng, true).radiance.unwrap_or(0.0);
                        }
                        count = 1;
                    }
                    *px = (sum / count as f64) as f32;
                }
            });
        }
    });
    out
}

/// The lit scene: walls, lights and materials.
struct Scene<'a> {
    p: &'a Params,
    walls: Walls,
    key_dir: V3,
    key_tan: f64,
    area_tan: f64,
    textures: [u64; 5],
}

impl<'a> Scene<'a> {
    fn new(p: &'a Params, walls: Walls, seed: u64) -> Scene<'a> {
        let (e, a) = (
            p.key_elevation_deg.to_radians(),
            p.key_azimuth_deg.to_radians(),
        );
        Scene {
            p,
            walls,
            key_dir: [e.cos() * a.cos(), e.cos() * a.sin(), -e.sin()],
            key_tan: p.key_radius_deg.to_radians().tan(),
            area_tan: p.area_radius_deg.to_radians().tan(),
            textures: [3, 4, 5, 6, 7].map(|k| texture::key(seed, k)),
        }
    }

    fn primary(&self, o: V3, d: V3, rng: &mut Rng, past_top: bool) -> Seen {
        let s_min = if past_top && d[2] > 0.0 {
            (self.walls.top - o[2]) / d[2] + 1e-6
        } else {
            0.0
        };
        let hit = self.walls.trace(o, d, s_min);
        let surface = (hit.surface as u64) | ((hit.wall as u64).wrapping_add(1) << 2);
        if hit.surface == Surface::Top && !past_top {
            return Seen {
                radiance: None,
                surface,
            };
        }
        Seen {
            radiance: Some(self.radiance(&hit, d, 0, rng)),
            surface,
        }
    }

    fn radiance(&self, hit: &Hit, d: V3, bounce: usize, rng: &mut Rng) -> f64 {
        match hit.surface {
            Surface::Sky => match self.p.lighting {
                Lighting::Above => self.p.room_share,
                Lighting::LightTable => self.p.room_on_table,
            },
            Surface::Floor => self.floor(hit.point, rng),
            Surface::Top => self.top_edge(hit.wall, hit.along),
            Surface::Face => self.face(hit, d, bounce, rng),
        }
    }

    /// The table lit from above, or the glowing panel.
    fn floor(&self, q: V3, rng: &mut Rng) -> f64 {
        let p = self.p;
        match p.lighting {
            Lighting::Above => {
                let albedo = p.bottom_skin.unwrap_or(p.table_albedo)
                    * (1.0
                        + p.table_texture
                            * texture::fractal(self.textures[0], q[0] / 2.0, q[1] / 2.0));
                let key = p.key_share
                    * -self.key_dir[2]
                    * self.walls.light_visible(q, self.key_dir, self.key_tan);
                // The overhead light is too wide for one soft shadow: each ray looks at a
                // random part of it (uniform over its disc), so a pixel's rays average it.
                let (r, a) = (
                    self.area_tan * rng.unit().sqrt(),
                    rng.range(0.0, std::f64::consts::TAU),
                );
                let l = [r * a.cos(), r * a.sin(), -1.0];
                let len = dot(l, l).sqrt();
                let l = l.map(|c| c / len);
                let seen = self.walls.light_visible(q, l, self.area_tan / 4.0);
                albedo * (key + (p.area_share + p.room_share) * seen)
            }
            Lighting::LightTable => {
                1.0 + p.panel_unevenness
                    * texture::noise(self.textures[0], q[0] / 60.0, q[1] / 60.0)
                    + 0.01 * texture::noise(self.textures[1], q[0] / 0.7, q[1] / 0.7)
            }
        }
    }

    /// A cut foil edge of wall `wall`, `along` mm from its first node.
    fn top_edge(&self, wall: usize, along: f64) -> f64 {
        let p = self.p;
        let texture =
            1.0 + p.edge_var * texture::noise(self.textures[2] ^ wall as u64, along / 0.6, 0.0);
        let light = match p.lighting {
            Lighting::Above => 1.0,
            Lighting::LightTable => p.room_on_table,
        };
        p.edge_albedo * texture * light
    }

    /// A foil face: mirror reflection of the next surface along the reflected ray, plus a
    /// little diffuse light.
    fn face(&self, hit: &Hit, d: V3, bounce: usize, rng: &mut Rng) -> f64 {
        let p = self.p;
        let n = hit.normal;
        let depth = hit.point[2] - self.walls.top;
        let diffuse = p.foil_diffuse * self.face_irradiance(hit.point, n, depth);
        if bounce >= p.bounces {
            return diffuse;
        }
        // Rolled foil: streaks along the wall, so the normal varies faster with depth.
        let tangent = [-n[1], n[0], 0.0];
        let key = self.textures[3] ^ (hit.wall as u64).wrapping_mul(0x2545_F491_4F6C_DD1D);
        let (u, z) = (hit.along, depth);
        let wave_t =
            p.foil_wave * texture::noise(key, u / 1.5, z / 0.5) + p.foil_gloss * rng.normal();
        let wave_z =
            p.foil_wave * texture::noise(key ^ 1, u / 2.5, z / 0.3) + p.foil_gloss * rng.normal();
        let mut m = [
            n[0] + wave_t * tangent[0],
            n[1] + wave_t * tangent[1],
            wave_z,
        ];
        let len = dot(m, m).sqrt();
        m = m.map(|c| c / len);
        let reflect = |m: V3| {
            let k = 2.0 * dot(d, m);
            [d[0] - k * m[0], d[1] - k * m[1], d[2] - k * m[2]]
        };
        let mut r = reflect(m);
        if dot(r, n) <= 1e-6 {
            m = n;
            r = reflect(n);
        }
        let cos = (-dot(d, m)).clamp(0.0, 1.0);
        // Schlick's approximation with aluminium's normal reflectance.
        let fresnel = 0.91 + 0.09 * (1.0 - cos).powi(5);
        let shade = 1.0 + p.foil_texture * texture::noise(key ^ 2, u / 0.8, z / 0.2);
        let origin = [
            hit.point[0] + 1e-6 * n[0],
            hit.point[1] + 1e-6 * n[1],
            hit.point[2],
        ];
        let next = self.walls.trace(origin, r, 0.0);
        let mirrored = self.radiance(&next, r, bounce + 1, rng);
        p.foil_specular * fresnel * shade * mirrored + diffuse
    }

    /// Light on a vertical face `depth` mm below the top face, facing `n`: the key light
    /// past the walls, and the sky or panel seen through the cell opening (the view factor
    /// of a strip a cell wide at that distance).
    fn face_irradiance(&self, q: V3, n: V3, depth: f64) -> f64 {
        let p = self.p;
        let opening = |dist: f64| 0.5 * (1.0 - dist / dist.hypot(p.cell_mm));
        match p.lighting {
            Lighting::Above => {
                let cos = dot(n, self.key_dir).max(0.0);
                let key = if cos > 0.0 {
                    p.key_share * cos * self.walls.light_visible(q, self.key_dir, self.key_tan)
                } else {
                    0.0
                };
                key + (p.area_share + p.room_share) * opening(depth)
            }
            Lighting::LightTable => opening(-q[2]) + p.room_on_table * opening(depth),
        }
    }
}

/// Vignetting, exposure, blur, noise, gamma: linear radiance in, grey levels out, in place.
fn lens_and_sensor(p: &Params, eye: &Eye, canvas: &mut [f32], rng: &mut Rng) {
    let (w, h) = (p.width as usize, p.height as usize);
    let reference = match p.lighting {
        Lighting::Above => p.edge_albedo,
        Lighting::LightTable => 1.0,
    };
    // Linear grey levels at which the reference radiance comes out at `reference_grey`.
    let gain = 255.0 * (p.reference_grey / 255.0).powf(p.gamma) / reference;
    // The optical axis has cos 1; natural vignetting goes with cos⁴ of the ray's angle.
    let axis_cos = eye.ray([eye.camera.cx, eye.camera.cy]).map_or(1.0, |r| r.2);
    for y in 0..h {
        for x in 0..w {
            let cos = eye.ray([x as f64, y as f64]).map_or(1.0, |r| r.2) / axis_cos;
            let i = y * w + x;
            canvas[i] = (f64::from(canvas[i]) * gain * cos.powi(4)) as f32;
        }
    }
    raster::gaussian_blur(canvas, w, h, p.psf_sigma);
    raster::sensor_noise(canvas, p.noise_sigma, p.shot, rng);
    let inverse = 1.0 / p.gamma;
    for v in canvas.iter_mut() {
        *v = (255.0 * (f64::from(*v).max(0.0) / 255.0).powf(inverse)) as f32;
    }
}

/// The truth: the top-face junctions in pixels, and in table mm with the camera in
/// `params` (`nodes_mm[i]` is node `i`'s (x, y) at `top_z_mm`).
fn make_truth(
    preset: &str,
    seed: u64,
    p: &Params,
    view: &View,
    layout: &[[f64; 2]],
    lattice: &Lattice,
) -> anyhow::Result<Truth> {
    let top = -p.depth_mm;
    let image: Vec<[f64; 2]> = layout
        .iter()
        .map(|q| view.project([q[0], q[1], top]).unwrap_or([f64::NAN; 2]))
        .collect();
    let graph = TruthGraph::new(p.width, p.height, &image, lattice);
    let round = |v: f64| (v * 1e6).round() / 1e6;
    let mut nodes_mm = vec![[0.0; 2]; graph.nodes.len()];
    for (n, &id) in graph.ids.iter().enumerate() {
        if id != u32::MAX {
            nodes_mm[id as usize] = [round(layout[n][0]), round(layout[n][1])];
        }
    }
    let mut params = serde_json::to_value(p)?;
    params["camera"] = serde_json::to_value(view)?;
    params["top_z_mm"] = serde_json::to_value(top)?;
    params["nodes_mm"] = serde_json::to_value(nodes_mm)?;
    Ok(Truth {
        width: p.width,
        height: p.height,
        preset: preset.to_string(),
        seed,
        cell_size_px: graph.cell_size_px,
        wall_px: (p.foil_px * 1e4).round() / 1e4,
        nodes: graph.nodes,
        edges: graph.edges,
        params,
    })
}

/// The `[calibration]` section of the camera form (only its keys, as `honeycombd calibrate`
/// writes them) for a block of `block_height_mm` seen through `view`: the true camera of a
/// frame, for `--config`.
pub fn calibration_toml(view: &View, block_height_mm: f64) -> anyhow::Result<String> {
    #[derive(Serialize)]
    struct Section {
        block_height_mm: f64,
        camera: Camera,
        table: Pose,
    }
    #[derive(Serialize)]
    struct Wrapper {
        calibration: Section,
    }
    Ok(toml::to_string(&Wrapper {
        calibration: Section {
            block_height_mm,
            camera: view.camera,
            table: view.pose,
        },
    })?)
}

/// [`calibration_toml`] of the camera and block that a 3D preset's truth records.
pub fn truth_calibration_toml(truth: &Truth) -> anyhow::Result<String> {
    let view: ViewRecord = serde_json::from_value(truth.params["camera"].clone())?;
    let top = truth.params["top_z_mm"]
        .as_f64()
        .ok_or_else(|| anyhow::anyhow!("truth params: no top_z_mm"))?;
    calibration_toml(
        &View {
            camera: view.camera,
            pose: view.pose,
        },
        -top,
    )
}

/// A [`View`] as the truth's `params` hold it.
#[derive(serde::Deserialize)]
struct ViewRecord {
    camera: Camera,
    pose: Pose,
}

/// Renders small white horizontal discs of `radius_mm` at table-frame `points` on black,
/// through `view`, with the renderer's own rays and pixel sampling: the check that what is
/// cast lands where [`View::project`] says.
///
/// ```
/// use honeycombd::calib::model::{Camera, Pose};
/// use honeycombd::tools::synth::scene3d::{render_points, View};
/// // 0.1 mm per pixel at 100 mm: a disc of radius 0.2 mm is 4 px across, centred on (3, 3).
/// let view = View {
///     camera: Camera::pinhole(7, 7, 1000.0, 1000.0, 3.0, 3.0),
///     pose: Pose { rvec: [0.0; 3], tvec: [0.0, 0.0, 100.0] },
/// };
/// let image = render_points(&view, &[[0.0, 0.0, 0.0]], 0.2);
/// assert_eq!(image.get_pixel(3, 3)[0], 255);
/// assert_eq!(image.get_pixel(0, 0)[0], 0);
/// let rim = image.get_pixel(5, 3)[0]; // the disc's edge runs through this pixel's centre
/// assert!(rim > 60 && rim < 195, "{rim}");
/// ```
pub fn render_points(view: &View, points: &[[f64; 3]], radius_mm: f64) -> GrayImage {
    let eye = view.eye();
    let (w, h) = (view.camera.width as usize, view.camera.height as usize);
    let canvas = sample_image(&eye, w, h, 0, |o, d, _, _| {
        let hit = points.iter().any(|q| {
            if d[2].abs() < 1e-12 {
                return false;
            }
            let s = (q[2] - o[2]) / d[2];
            let (x, y) = (o[0] + s * d[0] - q[0], o[1] + s * d[1] - q[1]);
            s > 0.0 && x * x + y * y <= radius_mm * radius_mm
        });
        Seen {
            radiance: Some(if hit { 255.0 } else { 0.0 }),
            surface: u64::from(hit),
        }
    });
    GrayImage::from_fn(w as u32, h as u32, |x, y| {
        image::Luma([canvas[y as usize * w + x as usize].round() as u8])
    })
}
