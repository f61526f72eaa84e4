//! Overlay images: what was found drawn over the grey frame as RGB, for `detect --overlay`,
//! the daemon's overlay sink and the operator's view. Before the block map has nodes, the
//! frame's [`Detection`]: segments green, walls between nodes (edges) blue, nodes red. Once it
//! has, the map ([`MapSnapshot`]): each node coloured by how long ago a frame last saw it
//! ([`age_colour`]: red in this frame, through orange and yellow to cyan for a part of the
//! block hidden for a while), walls blue when seen in this frame, else by their age too. When
//! the map did not take this frame (low confidence, or far from the map: the block moved),
//! the map is that many frames older, and this frame's own nodes are small white dots. A
//! legend in the bottom-left corner says what the colours mean, which map version is drawn
//! and what the map made of this frame, with a millimetre scale bar and the millimetres of
//! the node nearest the image centre when a calibration is given.

use crate::calib::{Mapping, SharedMapping};
use crate::map::{MapSnapshot, MapStatus};
use crate::recipe::detection::Detection;
use crate::sink::text::{draw_text, text_width, GLYPH_HEIGHT, GLYPH_WIDTH};
use crate::sink::{FrameResult, Sink};
use image::{GrayImage, Rgb, RgbImage};
use imageproc::drawing::{draw_filled_circle_mut, draw_hollow_circle_mut, draw_line_segment_mut};
use std::collections::HashMap;
use std::path::PathBuf;

/// Colour of Hough segments / fitted walls.
pub const SEGMENT: Rgb<u8> = Rgb([0, 255, 0]);
/// Colour of graph edges (walls between two nodes).
pub const EDGE: Rgb<u8> = Rgb([0, 128, 255]);
/// Colour of nodes.
pub const NODE: Rgb<u8> = Rgb([255, 0, 0]);

/// Map node colours by age: the first age (frames since a frame last saw the node) of each
/// bucket, its colour, and its name in the legend. Buckets rather than a gradient, so the
/// legend can name each colour and a glance tells "hidden for a while" from "seen now".
pub const AGES: [(u32, Rgb<u8>, &str); 4] = [
    (0, NODE, "now"),
    (1, Rgb([255, 150, 0]), "1-9"),
    (10, Rgb([255, 255, 0]), "10-99"),
    (100, Rgb([0, 230, 255]), "100+"),
];

/// The colour of a map node (or wall) last seen `age_frames` frames ago.
///
/// ```
/// use honeycombd::sink::overlay::{age_colour, NODE};
/// assert_eq!(age_colour(0), NODE);
/// assert_ne!(age_colour(0), age_colour(150));
/// assert_eq!(age_colour(150), age_colour(100));
/// ```
pub fn age_colour(age_frames: u32) -> Rgb<u8> {
    AGES.iter()
        .rev()
        .find(|a| age_frames >= a.0)
        .map_or(NODE, |a| a.1)
}

/// The grey frame as RGB with `detection` drawn on it: segments, then edges between their
/// nodes, then nodes (radius 2) on top. Coordinates are pixel centres; anything outside the
/// frame is clipped.
///
/// ```
/// use imageproc::gray_image;
/// use honeycombd::recipe::detection::{Detection, Node, Segment};
/// use honeycombd::sink::overlay::{draw, NODE, SEGMENT};
/// let gray = gray_image!(
///     9, 9, 9, 9, 9, 9, 9;
///     9, 9, 9, 9, 9, 9, 9;
///     9, 9, 9, 9, 9, 9, 9);
/// let det = Detection {
///     width: 7, height: 3,
///     segments: vec![Segment { x1: 0.0, y1: 0.0, x2: 6.0, y2: 0.0 }],
///     nodes: vec![Node { id: 0, x: 5.0, y: 2.0, degree: 3, x_mm: None, y_mm: None }],
///     ..Detection::default()
/// };
/// let rgb = draw(&gray, &det);
/// assert_eq!(*rgb.get_pixel(0, 0), SEGMENT);
/// assert_eq!(*rgb.get_pixel(5, 2), NODE);
/// assert_eq!(*rgb.get_pixel(0, 2), image::Rgb([9, 9, 9]));
/// ```
pub fn draw(gray: &GrayImage, detection: &Detection) -> RgbImage {
    let mut rgb = to_rgb(gray);
    for s in &detection.segments {
        draw_line_segment_mut(
            &mut rgb,
            (s.x1 as f32, s.y1 as f32),
            (s.x2 as f32, s.y2 as f32),
            SEGMENT,
        );
    }
    // Nodes by id: ids are usually 0..n in order, but the schema does not promise it.
    let by_id: HashMap<u32, (f64, f64)> =
        detection.nodes.iter().map(|n| (n.id, (n.x, n.y))).collect();
    for e in &detection.edges {
        if let (Some(a), Some(b)) = (by_id.get(&e.a), by_id.get(&e.b)) {
            draw_line_segment_mut(
                &mut rgb,
                (a.0 as f32, a.1 as f32),
                (b.0 as f32, b.1 as f32),
                EDGE,
            );
        }
    }
    for n in &detection.nodes {
        draw_filled_circle_mut(&mut rgb, (n.x.round() as i32, n.y.round() as i32), 2, NODE);
    }
    rgb
}

/// The grey frame as RGB, to draw on.
pub fn to_rgb(gray: &GrayImage) -> RgbImage {
    RgbImage::from_fn(gray.width(), gray.height(), |x, y| {
        let v = gray.get_pixel(x, y).0[0];
        Rgb([v, v, v])
    })
}

/// What an overlay with a legend shows of one frame.
#[derive(Clone, Copy)]
pub struct Scene<'a> {
    pub detection: &'a Detection,
    /// The block map as of this frame; drawn instead of the detection once it has nodes.
    pub map: Option<&'a MapSnapshot>,
    /// What the map made of this frame.
    pub map_status: Option<MapStatus>,
    /// Frames since the map last took one in (0 when it took this one): the map's ages
    /// count fused frames, and a block the map does not see now was not seen in these either.
    pub unfused_frames: u32,
    /// The calibration, for the scale bar and the millimetres of the node nearest the centre.
    pub mapping: Option<&'a Mapping>,
}

/// The frame with the map (or, before the map has nodes, the detection) and the legend; see
/// the module doc.
pub fn draw_scene(gray: &GrayImage, scene: &Scene) -> RgbImage {
    let map = scene.map.filter(|m| !m.nodes.is_empty());
    let mut rgb = match map {
        None => draw(gray, scene.detection),
        Some(map) => {
            let mut rgb = to_rgb(gray);
            draw_map(&mut rgb, map, scene.unfused_frames);
            if scene.unfused_frames > 0 {
                // Where this frame, which the map did not take, has its nodes.
                for n in &scene.detection.nodes {
                    let centre = (n.x.round() as i32, n.y.round() as i32);
                    draw_filled_circle_mut(&mut rgb, centre, 1, WHITE);
                }
            }
            rgb
        }
    };
    if let Some(mapping) = scene.mapping {
        label_centre_node(&mut rgb, scene, map, mapping);
    }
    let legend = scene_legend(&rgb, scene, map);
    draw_legend(&mut rgb, &legend);
    rgb
}

/// Font scale for an image width: legible on a 640-pixel frame and on a 1920-pixel one shown
/// half size in a browser.
pub fn text_scale(width: u32) -> u32 {
    (width / 640).clamp(1, 4)
}

/// The map's walls, then its nodes on top, coloured by age (`unfused` frames older than the
/// snapshot says).
fn draw_map(rgb: &mut RgbImage, map: &MapSnapshot, unfused: u32) {
    let radius = 1 + text_scale(rgb.width()) as i32;
    let by_id: HashMap<u32, (f32, f32)> = map
        .nodes
        .iter()
        .map(|n| (n.id, (n.x_px as f32, n.y_px as f32)))
        .collect();
    for w in &map.walls {
        if let (Some(&a), Some(&b)) = (by_id.get(&w.a), by_id.get(&w.b)) {
            let colour = match w.age_frames.saturating_add(unfused) {
                0 => EDGE,
                age => age_colour(age),
            };
            draw_line_segment_mut(rgb, a, b, colour);
        }
    }
    // Oldest first, so where nodes crowd the freshly seen ones stay visible.
    let mut nodes: Vec<_> = map.nodes.iter().collect();
    nodes.sort_by_key(|n| std::cmp::Reverse(n.age_frames));
    for n in nodes {
        let centre = (n.x_px.round() as i32, n.y_px.round() as i32);
        let age = n.age_frames.saturating_add(unfused);
        draw_filled_circle_mut(rgb, centre, radius, age_colour(age));
    }
}

/// Rings the node nearest the image centre and writes its millimetres beside it: a point to
/// check the calibration against with a ruler.
fn label_centre_node(
    rgb: &mut RgbImage,
    scene: &Scene,
    map: Option<&MapSnapshot>,
    mapping: &Mapping,
) {
    let scale = text_scale(rgb.width());
    let (cx, cy) = (
        f64::from(rgb.width().saturating_sub(1)) / 2.0,
        f64::from(rgb.height().saturating_sub(1)) / 2.0,
    );
    let points: Vec<(f64, f64)> = match map {
        Some(m) => m.nodes.iter().map(|n| (n.x_px, n.y_px)).collect(),
        None => scene.detection.nodes.iter().map(|n| (n.x, n.y)).collect(),
    };
    let Some(&(x, y)) = points
        .iter()
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .min_by(|a, b| {
            (a.0 - cx)
                .hypot(a.1 - cy)
                .total_cmp(&(b.0 - cx).hypot(b.1 - cy))
        })
    else {
        return;
    };
    // The mapping of the position drawn, so the label and the scale bar agree.
    let Some((x_mm, y_mm)) = mapping.to_mm(x, y) else {
        return;
    };
    let ring = 4 * scale as i32 + 2;
    let centre = (x.round() as i32, y.round() as i32);
    draw_hollow_circle_mut(rgb, centre, ring, WHITE);
    let text = format!("{x_mm:.1}, {y_mm:.1} mm");
    let (tx, ty) = (
        i64::from(centre.0 + ring + 2),
        i64::from(centre.1) - i64::from(GLYPH_HEIGHT * scale / 2),
    );
    let pad = i64::from(scale);
    darken(
        rgb,
        tx - pad,
        ty - pad,
        i64::from(text_width(&text, scale)) + 2 * pad,
        i64::from(GLYPH_HEIGHT * scale) + 2 * pad,
    );
    draw_text(rgb, tx, ty, scale, &text, WHITE);
}

pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);

/// One piece of a legend row.
pub enum Span {
    Text(String),
    /// A square of this colour, as high as the text.
    Swatch(Rgb<u8>),
    /// A scale bar this many pixels long.
    Bar(u32),
}

/// The legend of a scene: the map drawn and what became of this frame, the colours, the
/// scale bar.
fn scene_legend(rgb: &RgbImage, scene: &Scene, map: Option<&MapSnapshot>) -> Vec<Vec<Span>> {
    let mut rows: Vec<Vec<Span>> = Vec::new();
    match map {
        Some(m) => {
            let frame = match scene.map_status {
                Some(MapStatus::LowConfidence) => ", this frame not used: low confidence",
                Some(MapStatus::FarFromMap) => ", this frame not used: far from the map",
                Some(MapStatus::NewMap) => ", new map",
                _ => "",
            };
            rows.push(vec![Span::Text(format!(
                "map {} v{}: {} nodes, {} walls{frame}",
                m.map_id,
                m.version,
                m.nodes.len(),
                m.walls.len()
            ))]);
            let mut ages = vec![Span::Text("last seen".into())];
            for (_, colour, name) in AGES {
                ages.push(Span::Swatch(colour));
                ages.push(Span::Text(name.into()));
            }
            ages.push(Span::Text("frames ago".into()));
            if scene.unfused_frames > 0 {
                ages.push(Span::Swatch(WHITE));
                ages.push(Span::Text("this frame".into()));
            }
            rows.push(ages);
        }
        None => {
            let what = match scene.map_status {
                Some(_) => "no block map yet: this frame's",
                None => "found:",
            };
            rows.push(vec![
                Span::Text(what.into()),
                Span::Swatch(NODE),
                Span::Text("nodes".into()),
                Span::Swatch(EDGE),
                Span::Text("walls".into()),
            ]);
        }
    }
    let bar = scene
        .mapping
        .and_then(|m| scale_bar(m, rgb.width(), rgb.height()));
    if let Some((bar_px, bar_mm)) = bar {
        rows.push(vec![
            Span::Bar(bar_px),
            Span::Text(format!("{bar_mm} mm (image centre)")),
        ]);
    }
    rows
}

/// Draws `rows` of text, colour swatches and scale bars in white, in a darkened box in the
/// bottom-left corner, at the text scale of the image's width.
pub fn draw_legend(rgb: &mut RgbImage, rows: &[Vec<Span>]) {
    let (_, height) = legend_size(rgb.width(), rows);
    let pad = i64::from(3 * text_scale(rgb.width()));
    let top = i64::from(rgb.height()) - i64::from(height) - pad;
    draw_legend_at(rgb, rows, pad, top);
}

/// As [`draw_legend`], in whichever corner of the image covers the fewest of `points`
/// (pixels), so the legend hides as little as possible of what the picture is about.
pub fn draw_legend_avoiding(rgb: &mut RgbImage, rows: &[Vec<Span>], points: &[[f64; 2]]) {
    let (w, h) = legend_size(rgb.width(), rows);
    let pad = i64::from(3 * text_scale(rgb.width()));
    let (right, bottom) = (
        i64::from(rgb.width()) - i64::from(w) - pad,
        i64::from(rgb.height()) - i64::from(h) - pad,
    );
    let covered = |&(x, y): &(i64, i64)| {
        points
            .iter()
            .filter(|p| {
                let (px, py) = (p[0].round() as i64, p[1].round() as i64);
                (x..x + i64::from(w)).contains(&px) && (y..y + i64::from(h)).contains(&py)
            })
            .count()
    };
    let corners = [(pad, bottom), (pad, pad), (right, pad), (right, bottom)];
    let (x, y) = corners
        .into_iter()
        .min_by_key(covered)
        .expect("four corners");
    draw_legend_at(rgb, rows, x, y);
}

/// Width and height of the legend box of `rows` in an image `width` wide.
fn legend_size(width: u32, rows: &[Vec<Span>]) -> (u32, u32) {
    let scale = text_scale(width);
    let gap = GLYPH_WIDTH * scale;
    let pad = 3 * scale;
    let row_width = |r: &Vec<Span>| {
        r.iter().map(|s| span_width(s, scale)).sum::<u32>() + gap * r.len().saturating_sub(1) as u32
    };
    (
        rows.iter().map(row_width).max().unwrap_or(0) + 2 * pad,
        rows.len() as u32 * row_height(scale) + 2 * pad,
    )
}

fn span_width(span: &Span, scale: u32) -> u32 {
    match span {
        Span::Text(t) => text_width(t, scale),
        Span::Swatch(_) => GLYPH_HEIGHT * scale,
        Span::Bar(px) => *px,
    }
}

fn row_height(scale: u32) -> u32 {
    (GLYPH_HEIGHT + 3) * scale
}

/// The legend box with its top-left corner at (`left`, `top`).
fn draw_legend_at(rgb: &mut RgbImage, rows: &[Vec<Span>], left: i64, top: i64) {
    let scale = text_scale(rgb.width());
    let (width, height) = legend_size(rgb.width(), rows);
    // One character's width between the pieces of a row.
    let gap = GLYPH_WIDTH * scale;
    let glyph_h = i64::from(GLYPH_HEIGHT * scale);
    let pad = 3 * scale;
    darken(rgb, left, top, i64::from(width), i64::from(height));
    let s = i64::from(scale);
    for (k, row) in rows.iter().enumerate() {
        let y = top + i64::from(pad + k as u32 * row_height(scale));
        let mut x = left + i64::from(pad);
        for span in row {
            match span {
                Span::Text(t) => draw_text(rgb, x, y, scale, t, WHITE),
                Span::Swatch(c) => fill(rgb, x, y, glyph_h, glyph_h, *c),
                Span::Bar(px) => {
                    // A bar with end ticks, as on a map.
                    let px = i64::from(*px);
                    fill(rgb, x, y + glyph_h / 2 - s, px, 2 * s, WHITE);
                    fill(rgb, x, y, s, glyph_h, WHITE);
                    fill(rgb, x + px - s, y, s, glyph_h, WHITE);
                }
            }
            x += i64::from(span_width(span, scale) + gap);
        }
    }
}

/// A round length in mm and its length in pixels at the image centre (horizontally), about a
/// sixth of the image wide; `None` where the calibration maps no point there.
fn scale_bar(mapping: &Mapping, width: u32, height: u32) -> Option<(u32, f64)> {
    let (cx, cy) = (
        f64::from(width.saturating_sub(1)) / 2.0,
        f64::from(height.saturating_sub(1)) / 2.0,
    );
    let reach = f64::from(width) / 8.0;
    let a = mapping.to_mm(cx - reach, cy)?;
    let b = mapping.to_mm(cx + reach, cy)?;
    let mm_per_px = (a.0 - b.0).hypot(a.1 - b.1) / (2.0 * reach);
    if !(mm_per_px.is_finite() && mm_per_px > 0.0) {
        return None;
    }
    let target_mm = mm_per_px * f64::from(width) / 6.0;
    let mm = [
        1000.0, 500.0, 200.0, 100.0, 50.0, 20.0, 10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1,
    ]
    .into_iter()
    .find(|&l| l <= target_mm)?;
    Some(((mm / mm_per_px).round() as u32, mm))
}

/// Fills a rectangle, clipped to the image.
fn fill(rgb: &mut RgbImage, x: i64, y: i64, w: i64, h: i64, colour: Rgb<u8>) {
    for_each_in(rgb, x, y, w, h, |p| *p = colour);
}

/// Darkens a rectangle to a third, so white text reads on any frame.
fn darken(rgb: &mut RgbImage, x: i64, y: i64, w: i64, h: i64) {
    for_each_in(rgb, x, y, w, h, |p| p.0 = p.0.map(|v| v / 3));
}

fn for_each_in(
    rgb: &mut RgbImage,
    x: i64,
    y: i64,
    w: i64,
    h: i64,
    mut f: impl FnMut(&mut Rgb<u8>),
) {
    let (iw, ih) = (i64::from(rgb.width()), i64::from(rgb.height()));
    for yy in y.max(0)..(y + h).min(ih) {
        for xx in x.max(0)..(x + w).min(iw) {
            f(rgb.get_pixel_mut(xx as u32, yy as u32));
        }
    }
}

/// Counts the frames since the map last took one in, for [`Scene::unfused_frames`]; sinks
/// see every frame in order, so they can.
#[derive(Debug, Default, Clone, Copy)]
pub struct Unfused(u32);

impl Unfused {
    /// The count after a frame with this status.
    pub fn next(&mut self, status: MapStatus) -> u32 {
        self.0 = match status {
            MapStatus::Fused | MapStatus::NewMap => 0,
            MapStatus::LowConfidence | MapStatus::FarFromMap => self.0.saturating_add(1),
        };
        self.0
    }
}

/// Rewrites one PNG every N results. Written to a temporary name and renamed, so a viewer
/// never shows a half-written image.
pub struct OverlaySink {
    path: PathBuf,
    every: u32,
    count: u32,
    mapping: Option<SharedMapping>,
    unfused: Unfused,
}

impl OverlaySink {
    /// `mapping` is the daemon's calibration, for the legend's millimetres.
    pub fn new(
        path: impl Into<PathBuf>,
        every: u32,
        mapping: Option<SharedMapping>,
    ) -> OverlaySink {
        OverlaySink {
            path: path.into(),
            every: every.max(1),
            count: 0,
            mapping,
            unfused: Unfused::default(),
        }
    }
}

impl Sink for OverlaySink {
    fn accept(&mut self, result: &FrameResult) -> anyhow::Result<()> {
        let unfused_frames = self.unfused.next(result.map_status);
        let due = self.count.is_multiple_of(self.every);
        self.count = self.count.wrapping_add(1);
        if !due {
            return Ok(());
        }
        let mapping = self.mapping.as_ref().map(|m| m.current());
        let image = draw_scene(
            &result.gray,
            &Scene {
                detection: &result.detection,
                map: Some(&result.map),
                map_status: Some(result.map_status),
                unfused_frames,
                mapping: mapping.as_deref(),
            },
        );
        let tmp = self.path.with_extension("png.tmp");
        image
            .save_with_format(&tmp, image::ImageFormat::Png)
            .map_err(|e| anyhow::anyhow!("{}: cannot write overlay: {e}", tmp.display()))?;
        std::fs::rename(&tmp, &self.path)
            .map_err(|e| anyhow::anyhow!("{}: cannot write overlay: {e}", self.path.display()))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::recipe::detection::{Edge, Node};

    #[test]
    fn edges_join_their_nodes_and_out_of_frame_parts_are_clipped() {
        let gray = GrayImage::from_pixel(40, 20, image::Luma([50]));
        let det = Detection {
            width: 40,
            height: 20,
            nodes: vec![
                Node {
                    id: 7,
                    x: 5.0,
                    y: 10.0,
                    degree: 3,
                    x_mm: None,
                    y_mm: None,
                },
                Node {
                    id: 3,
                    x: 35.0,
                    y: 10.0,
                    degree: 3,
                    x_mm: None,
                    y_mm: None,
                },
                Node {
                    id: 9,
                    x: 100.0,
                    y: -50.0,
                    degree: 1,
                    x_mm: None,
                    y_mm: None,
                },
            ],
            edges: vec![
                Edge { a: 7, b: 3 },
                Edge { a: 3, b: 9 },
                Edge { a: 3, b: 42 },
            ],
            segments: vec![],
        };
        let rgb = draw(&gray, &det);
        assert_eq!(rgb.dimensions(), (40, 20));
        // Between the nodes the edge colour, away from everything the frame.
        assert_eq!(*rgb.get_pixel(20, 10), EDGE);
        assert_eq!(*rgb.get_pixel(5, 10), NODE);
        assert_eq!(*rgb.get_pixel(20, 2), Rgb([50, 50, 50]));
    }

    fn map_node(id: u32, x: f64, y: f64, age_frames: u32) -> crate::map::MapNode {
        crate::map::MapNode {
            id,
            x_px: x,
            y_px: y,
            x_mm: x * 0.5,
            y_mm: y * 0.5,
            degree: 3,
            seen: 40,
            age_frames,
        }
    }

    #[test]
    fn map_nodes_are_coloured_by_age_and_the_legend_names_the_map() {
        // A node seen in this frame, one hidden for 5 frames, one for 50 and one for 500,
        // in a frame wide enough for the legend below them.
        let gray = GrayImage::from_pixel(640, 240, image::Luma([90]));
        let map = MapSnapshot {
            map_id: 2,
            version: 7,
            nodes: vec![
                map_node(0, 100.0, 40.0, 0),
                map_node(1, 200.0, 40.0, 5),
                map_node(2, 300.0, 40.0, 50),
                map_node(3, 400.0, 40.0, 500),
            ],
            walls: vec![
                crate::map::MapWall {
                    a: 0,
                    b: 1,
                    seen: 40,
                    age_frames: 0,
                },
                crate::map::MapWall {
                    a: 2,
                    b: 3,
                    seen: 40,
                    age_frames: 50,
                },
            ],
        };
        // The frame's own detection is not drawn once the map has nodes.
        let detection = Detection {
            width: 640,
            height: 240,
            nodes: vec![Node {
                id: 0,
                x: 150.0,
                y: 100.0,
                degree: 3,
                x_mm: None,
                y_mm: None,
            }],
            ..Detection::default()
        };
        let scene = Scene {
            detection: &detection,
            map: Some(&map),
            map_status: Some(MapStatus::Fused),
            unfused_frames: 0,
            mapping: None,
        };
        let rgb = draw_scene(&gray, &scene);
        assert_eq!(*rgb.get_pixel(100, 40), NODE);
        assert_eq!(*rgb.get_pixel(200, 40), AGES[1].1);
        assert_eq!(*rgb.get_pixel(300, 40), AGES[2].1);
        assert_eq!(*rgb.get_pixel(400, 40), AGES[3].1);
        assert_ne!(AGES[3].1, NODE);
        // A wall seen now is blue, an old one has its age's colour.
        assert_eq!(*rgb.get_pixel(150, 40), EDGE);
        assert_eq!(*rgb.get_pixel(350, 40), AGES[2].1);
        assert_eq!(*rgb.get_pixel(150, 100), Rgb([90, 90, 90]));
        // The legend: a darkened box at the bottom left with white text and every age swatch.
        let legend: Vec<Rgb<u8>> = (150..240)
            .flat_map(|y| (0..640).map(move |x| (x, y)))
            .map(|(x, y)| *rgb.get_pixel(x, y))
            .collect();
        assert!(legend.contains(&Rgb([30, 30, 30])));
        assert!(legend.contains(&WHITE));
        for (_, colour, _) in AGES {
            assert!(legend.contains(&colour), "{colour:?}");
        }
        // A frame the map did not take: 20 frames later the fresh node is 10-99 frames old,
        // and this frame's own node is drawn where it is, in white.
        let rgb = draw_scene(
            &gray,
            &Scene {
                map_status: Some(MapStatus::FarFromMap),
                unfused_frames: 20,
                ..scene
            },
        );
        assert_eq!(*rgb.get_pixel(100, 40), AGES[2].1);
        assert_eq!(*rgb.get_pixel(400, 40), AGES[3].1);
        assert_eq!(*rgb.get_pixel(150, 40), AGES[2].1);
        assert_eq!(*rgb.get_pixel(150, 100), WHITE);
    }

    #[test]
    fn frames_the_map_left_out_are_counted_until_it_takes_one() {
        let mut unfused = Unfused::default();
        assert_eq!(unfused.next(MapStatus::Fused), 0);
        assert_eq!(unfused.next(MapStatus::LowConfidence), 1);
        assert_eq!(unfused.next(MapStatus::FarFromMap), 2);
        assert_eq!(unfused.next(MapStatus::NewMap), 0);
    }

    #[test]
    fn the_scale_bar_is_a_round_length_at_the_centre() {
        let mapping = Mapping::new(&crate::calib::CalibrationConfig {
            mm_per_px: 0.25,
            ..crate::calib::CalibrationConfig::default()
        })
        .unwrap();
        // A sixth of 1280 px is 53 mm at 0.25 mm/px: the bar is 50 mm, 200 px.
        assert_eq!(scale_bar(&mapping, 1280, 960), Some((200, 50.0)));
    }
}
