//! The block's walls as solid geometry for ray casting: every wall of the 2D layout is a
//! thin vertical box (foil thickness × wall length × block depth), and a uniform grid over
//! the layout lists the boxes that reach each grid square, so a ray tests only the few walls
//! along its path.
//!
//! Coordinates are the table frame in millimetres, as a calibration board lying on the table
//! would define it in OpenCV: x and y on the table, z *into* the table, so the walls stand
//! between `z = top` (negative, the top face) and `z = 0` (the table or light panel).

pub(crate) type V3 = [f64; 3];

/// One wall as a box: its centre line from `a` along unit `u` for `len`, `half` thick on
/// either side.
#[derive(Debug, Clone, Copy)]
struct WallBox {
    a: [f64; 2],
    u: [f64; 2],
    len: f64,
    half: f64,
}

/// What a ray meets first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Surface {
    /// The cut top edge of a foil (the block's top face).
    Top,
    /// A vertical face of a foil.
    Face,
    /// The table or light panel under the block.
    Floor,
    /// Nothing: the ray leaves the block upwards.
    Sky,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Hit {
    pub surface: Surface,
    pub point: V3,
    /// Unit normal of the surface, on the side the ray came from.
    pub normal: V3,
    /// The wall hit (for `Top` and `Face`), its index in the layout.
    pub wall: usize,
    /// Position along the wall from its first node, mm (texture coordinate).
    pub along: f64,
}

/// The walls with their grid.
pub(crate) struct Walls {
    boxes: Vec<WallBox>,
    pub top: f64,
    origin: [f64; 2],
    square: f64,
    nx: usize,
    ny: usize,
    /// Grid square `i` lists `items[start[i]..start[i + 1]]`.
    start: Vec<u32>,
    items: Vec<u32>,
}

/// A tolerance in mm far below any feature (foils are 0.06 mm thick) and far above the
/// rounding error of coordinates of a few hundred mm.
const EPS: f64 = 1e-7;

impl Walls {
    /// Boxes for walls `(a, b, thickness)` between layout points, standing from `top` to the
    /// table; each box is lengthened by its half thickness at both ends so that the three
    /// walls of a node close the corner between them.
    pub(crate) fn new(nodes: &[[f64; 2]], walls: &[(usize, usize, f64)], top: f64) -> Walls {
        let boxes: Vec<WallBox> = walls
            .iter()
            .map(|&(a, b, thickness)| {
                let (p, q) = (nodes[a], nodes[b]);
                let d = [q[0] - p[0], q[1] - p[1]];
                let len = d[0].hypot(d[1]).max(1e-9);
                let u = [d[0] / len, d[1] / len];
                let half = thickness / 2.0;
                WallBox {
                    a: [p[0] - half * u[0], p[1] - half * u[1]],
                    u,
                    len: len + 2.0 * half,
                    half,
                }
            })
            .collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut total = 0.0;
        for b in &boxes {
            for p in [b.a, b.end()] {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            total += b.len;
        }
        // Squares about half a wall long: a square holds a handful of walls.
        let square = (0.5 * total / boxes.len().max(1) as f64).max(0.05);
        let origin = [lo[0] - square, lo[1] - square];
        let nx = (((hi[0] - origin[0]) / square).ceil() as usize + 1).max(1);
        let ny = (((hi[1] - origin[1]) / square).ceil() as usize + 1).max(1);
        let cells_of = |b: &WallBox| {
            let e = b.end();
            let r = b.half + EPS;
            let x0 = ((b.a[0].min(e[0]) - r - origin[0]) / square)
                .floor()
                .max(0.0) as usize;
            let y0 = ((b.a[1].min(e[1]) - r - origin[1]) / square)
                .floor()
                .max(0.0) as usize;
            let x1 = (((b.a[0].max(e[0]) + r - origin[0]) / square) as usize).min(nx - 1);
            let y1 = (((b.a[1].max(e[1]) + r - origin[1]) / square) as usize).min(ny - 1);
            (x0, y0, x1, y1)
        };
        let mut count = vec![0u32; nx * ny + 1];
        for b in &boxes {
            let (x0, y0, x1, y1) = cells_of(b);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    count[y * nx + x + 1] += 1;
                }
            }
        }
        for i in 1..count.len() {
            count[i] += count[i - 1];
        }
        let start = count.clone();
        let mut fill = count;
        let mut items = vec![0u32; start[nx * ny] as usize];
        for (i, b) in boxes.iter().enumerate() {
            let (x0, y0, x1, y1) = cells_of(b);
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let c = y * nx + x;
                    items[fill[c] as usize] = i as u32;
                    fill[c] += 1;
                }
            }
        }
        Walls {
            boxes,
            top,
            origin,
            square,
            nx,
            ny,
            start,
            items,
        }
    }

    /// Calls `visit(box index)` for the walls of every grid square the segment `p0 → p1`
    /// (layout coordinates) crosses, in order from `p0`, with the ray parameter fraction at
    /// which the segment leaves that square; stops when `visit` returns false.
    fn walk(&self, p0: [f64; 2], p1: [f64; 2], mut visit: impl FnMut(&[u32], f64) -> bool) {
        let g = |p: [f64; 2]| {
            [
                (p[0] - self.origin[0]) / self.square,
                (p[1] - self.origin[1]) / self.square,
            ]
        };
        let (a, b) = (g(p0), g(p1));
        let d = [b[0] - a[0], b[1] - a[1]];
        // Clip the segment to the grid.
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for k in 0..2 {
            let size = if k == 0 { self.nx } else { self.ny } as f64;
            if d[k].abs() < 1e-15 {
                if a[k] < 0.0 || a[k] >= size {
                    return;
                }
            } else {
                let (ta, tb) = ((0.0 - a[k]) / d[k], (size - a[k]) / d[k]);
                t0 = t0.max(ta.min(tb));
                t1 = t1.min(ta.max(tb));
            }
        }
        if t0 > t1 {
            return;
        }
        let start = [a[0] + t0 * d[0], a[1] + t0 * d[1]];
        let mut cell = [
            (start[0].floor().max(0.0) as usize).min(self.nx - 1),
            (start[1].floor().max(0.0) as usize).min(self.ny - 1),
        ];
        let mut step = [0isize; 2];
        let mut t_next = [f64::INFINITY; 2];
        let mut t_delta = [f64::INFINITY; 2];
        for k in 0..2 {
            if d[k] > 1e-15 {
                step[k] = 1;
                t_next[k] = ((cell[k] + 1) as f64 - a[k]) / d[k];
                t_delta[k] = 1.0 / d[k];
            } else if d[k] < -1e-15 {
                step[k] = -1;
                t_next[k] = (cell[k] as f64 - a[k]) / d[k];
                t_delta[k] = -1.0 / d[k];
            }
        }
        loop {
            let c = cell[1] * self.nx + cell[0];
            let list = &self.items[self.start[c] as usize..self.start[c + 1] as usize];
            let leave = t_next[0].min(t_next[1]);
            if !visit(list, leave.min(t1)) || leave >= t1 {
                return;
            }
            let k = usize::from(t_next[1] < t_next[0]);
            let next = cell[k] as isize + step[k];
            let size = if k == 0 { self.nx } else { self.ny };
            if next < 0 || next as usize >= size {
                return;
            }
            cell[k] = next as usize;
            t_next[k] += t_delta[k];
        }
    }

    /// The ray's parameters where it enters and leaves the layer of the block, `z` between
    /// `top` and 0, from `s_min` on; `None` when it misses the layer.
    fn layer_span(&self, o: V3, d: V3, s_min: f64) -> Option<(f64, f64)> {
        if d[2].abs() < 1e-15 {
            return (o[2] >= self.top && o[2] <= 0.0).then_some((s_min, s_min + 1e4));
        }
        let (sa, sb) = ((self.top - o[2]) / d[2], -o[2] / d[2]);
        let (s0, s1) = (sa.min(sb).max(s_min), sa.max(sb));
        (s0 <= s1).then_some((s0, s1))
    }

    /// The first surface ray `o + s d` (unit `d`) meets for `s > s_min`.
    pub(crate) fn trace(&self, o: V3, d: V3, s_min: f64) -> Hit {
        let mut best: Option<(f64, usize, u8, f64)> = None;
        if let Some((s0, s1)) = self.layer_span(o, d, s_min) {
            let at = |s: f64| [o[0] + s * d[0], o[1] + s * d[1]];
            let span = s1 - s0;
            self.walk(at(s0), at(s1), |list, leave| {
                for &i in list {
                    if let Some((s, axis, along)) = self.boxes[i as usize].enter(o, d, self.top) {
                        if s > s_min && best.is_none_or(|b| s < b.0) {
                            best = Some((s, i as usize, axis, along));
                        }
                    }
                }
                // A hit inside the squares walked so far cannot be beaten by a later square.
                best.is_none_or(|b| b.0 > s0 + leave * span + EPS)
            });
        }
        let point = |s: f64| [o[0] + s * d[0], o[1] + s * d[1], o[2] + s * d[2]];
        match best {
            Some((s, i, axis, along)) => {
                let b = &self.boxes[i];
                let normal = match axis {
                    2 => [0.0, 0.0, -d[2].signum()],
                    1 => {
                        let n = [-b.u[1], b.u[0]];
                        let sign = -(d[0] * n[0] + d[1] * n[1]).signum();
                        [sign * n[0], sign * n[1], 0.0]
                    }
                    _ => {
                        let sign = -(d[0] * b.u[0] + d[1] * b.u[1]).signum();
                        [sign * b.u[0], sign * b.u[1], 0.0]
                    }
                };
                Hit {
                    surface: if axis == 2 {
                        Surface::Top
                    } else {
                        Surface::Face
                    },
                    point: point(s),
                    normal,
                    wall: i,
                    along: along - b.half,
                }
            }
            None if d[2] > 0.0 => {
                let s = (-o[2] / d[2]).max(s_min);
                Hit {
                    surface: Surface::Floor,
                    point: point(s),
                    normal: [0.0, 0.0, -1.0],
                    wall: usize::MAX,
                    along: 0.0,
                }
            }
            None => Hit {
                surface: Surface::Sky,
                point: o,
                normal: [0.0, 0.0, -1.0],
                wall: usize::MAX,
                along: 0.0,
            },
        }
    }

    /// How much of a round light of angular radius `atan(tan_radius)` in unit direction `l`
    /// (pointing up, `l.z < 0`) the point `p` sees past the walls, from 0 to 1: the smallest
    /// angular clearance of the ray over the top edges it passes, as a linear penumbra.
    /// Deterministic and smooth, so shadows need no sampling noise.
    pub(crate) fn light_visible(&self, p: V3, l: V3, tan_radius: f64) -> f64 {
        if l[2] >= -1e-9 {
            return 0.0;
        }
        // Up to where the ray is a full penumbra above the top face.
        let s_top = (self.top - p[2]) / l[2];
        let horizontal = l[0].hypot(l[1]);
        let s_end = s_top * (1.0 + 2.0 * tan_radius) + self.square;
        let end = [p[0] + s_end * l[0], p[1] + s_end * l[1]];
        let mut visible = 1.0f64;
        self.walk([p[0], p[1]], end, |list, _| {
            for &i in list {
                let b = &self.boxes[i as usize];
                let n = [-b.u[1], b.u[0]];
                let rel = [p[0] - b.a[0], p[1] - b.a[1]];
                let (pn, dn) = (rel[0] * n[0] + rel[1] * n[1], l[0] * n[0] + l[1] * n[1]);
                if dn.abs() < 1e-12 {
                    continue;
                }
                // Where the ray crosses the wall's mid-plane; the point's own wall is behind.
                let s = -pn / dn;
                if s <= b.half / dn.abs() + EPS {
                    continue;
                }
                let along = rel[0] * b.u[0] + rel[1] * b.u[1] + s * (l[0] * b.u[0] + l[1] * b.u[1]);
                if along < 0.0 || along > b.len {
                    continue;
                }
                // Height of the ray above the top edge there, as an angle seen from p.
                let above = self.top - (p[2] + s * l[2]);
                let angle = above * horizontal / s;
                visible = visible.min((0.5 + angle / (2.0 * tan_radius)).clamp(0.0, 1.0));
            }
            visible > 0.0
        });
        visible
    }
}

impl WallBox {
    fn end(&self) -> [f64; 2] {
        [
            self.a[0] + self.len * self.u[0],
            self.a[1] + self.len * self.u[1],
        ]
    }

    /// Where ray `o + s d` enters the box: the parameter, the axis of the entry face (0 along
    /// the wall, 1 across it, 2 the top) and the position along the wall there.
    fn enter(&self, o: V3, d: V3, top: f64) -> Option<(f64, u8, f64)> {
        let n = [-self.u[1], self.u[0]];
        let rel = [o[0] - self.a[0], o[1] - self.a[1]];
        let pos = [
            rel[0] * self.u[0] + rel[1] * self.u[1],
            rel[0] * n[0] + rel[1] * n[1],
            o[2],
        ];
        let dir = [
            d[0] * self.u[0] + d[1] * self.u[1],
            d[0] * n[0] + d[1] * n[1],
            d[2],
        ];
        let bounds = [(0.0, self.len), (-self.half, self.half), (top, 0.0)];
        let (mut s_in, mut s_out, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0u8);
        for k in 0..3 {
            let (lo, hi) = bounds[k];
            if dir[k].abs() < 1e-15 {
                if pos[k] < lo || pos[k] > hi {
                    return None;
                }
                continue;
            }
            let (a, b) = ((lo - pos[k]) / dir[k], (hi - pos[k]) / dir[k]);
            let (near, far) = (a.min(b), a.max(b));
            if near > s_in {
                s_in = near;
                axis = k as u8;
            }
            s_out = s_out.min(far);
        }
        (s_in <= s_out && s_in > 0.0).then_some((s_in, axis, pos[0] + s_in * dir[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two walls crossing the origin along x and along y, 0.1 mm thick, 10 mm deep.
    fn cross() -> Walls {
        let nodes = [[-5.0, 0.0], [5.0, 0.0], [0.0, -5.0], [0.0, 5.0]];
        Walls::new(&nodes, &[(0, 1, 0.1), (2, 3, 0.1)], -10.0)
    }

    #[test]
    fn a_ray_from_above_meets_the_top_face_sides_or_the_table() {
        let w = cross();
        let down = [0.0, 0.0, 1.0];
        let top = w.trace([2.0, 0.02, -100.0], down, 0.0);
        assert_eq!(top.surface, Surface::Top);
        assert!((top.point[2] + 10.0).abs() < 1e-12 && top.wall == 0);
        assert_eq!(
            w.trace([2.0, 1.0, -100.0], down, 0.0).surface,
            Surface::Floor
        );
        // A slanted ray towards -y meets the +y side of the x-wall below its top edge.
        let d = [0.0, -0.6, 0.8];
        let face = w.trace([2.0, 3.0, -13.0], d, 0.0);
        assert_eq!(face.surface, Surface::Face);
        assert!((face.point[1] - 0.05).abs() < 1e-9, "{:?}", face.point);
        assert!((face.normal[1] - 1.0).abs() < 1e-12);
        assert!((face.along - 7.0).abs() < 1e-9);
        let up = w.trace([2.0, 3.0, -13.0], [0.0, 0.0, -1.0], 0.0);
        assert_eq!(up.surface, Surface::Sky);
    }

    #[test]
    fn light_visibility_falls_off_across_the_shadow_edge() {
        let w = cross();
        // Light 45 degrees up towards -y: a point at y = 5 on the table sees it just past the
        // top edge of the x-wall (10 mm high, 5 mm away): half the light's disc.
        let l = [
            0.0,
            -std::f64::consts::FRAC_1_SQRT_2,
            -std::f64::consts::FRAC_1_SQRT_2,
        ];
        let at = |y: f64| w.light_visible([2.0, y, 0.0], l, 0.05);
        assert!((at(10.0) - 0.5).abs() < 0.02, "{}", at(10.0));
        assert_eq!(at(14.0), 1.0);
        assert_eq!(at(6.0), 0.0);
        assert!(at(9.5) < at(10.0) && at(10.0) < at(10.5));
    }
}
