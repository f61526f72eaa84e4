//! The geometry of the block's top surface in the plane: nodes, walls and cells of a
//! honeycomb expanded from glued corrugated ribbons, before the camera sees it.
//!
//! Plane coordinates are pixels at the image centre, relative to the principal point.
//! Each ribbon is a trapezoidal wave; its flats are glued to the neighbouring ribbons'
//! flats, so every flat is a double wall parallel to the ribbon and the slants are single.
//! Bond line `j` holds flats `m` with a left (`side` 0) and a right (`side` 1) end node.

use super::rng::Rng;

/// A wall between two node indices.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Wall {
    pub a: usize,
    pub b: usize,
    /// Two glued foils (a flat parallel to the ribbon) rather than one.
    pub double: bool,
    /// Torn out: not drawn, not in the truth, and its nodes lose one degree.
    pub missing: bool,
}

/// Nodes, walls and cells (each cell as its six node indices in order around it).
pub(crate) struct Lattice {
    pub nodes: Vec<[f64; 2]>,
    pub walls: Vec<Wall>,
    pub cells: Vec<[usize; 6]>,
}

/// How the ribbons were expanded.
pub(crate) struct Expansion {
    /// Nominal flat-to-flat cell size.
    pub cell_px: f64,
    /// Ribbon direction, radians from the x axis.
    pub ribbon_rad: f64,
    /// Row spacing relative to a regular hexagon of the same area (< 1: under-expanded).
    pub expansion: f64,
    /// Relative standard deviation of each row's spacing (rows are pulled unevenly)...
    pub row_sigma: f64,
    /// ...correlated from row to row like this (AR(1) coefficient).
    pub row_corr: f64,
    /// Relative standard deviation of each flat's length.
    pub flat_sigma: f64,
    /// Half-size of the square, centred on the principal point, that must be covered.
    pub extent: f64,
}

impl Lattice {
    /// Lays out the ribbons with irregular row spacing and flat lengths. Positions are still
    /// on a straight lattice; [`Warp`] bends them.
    pub(crate) fn expand(e: &Expansion, rng: &mut Rng) -> Lattice {
        let sqrt3 = 3f64.sqrt();
        let area = sqrt3 / 2.0 * e.cell_px * e.cell_px;
        let row_h = e.expansion * e.cell_px / 2.0;
        let period = area / row_h;
        let flat = period / 3.0;
        let range = e.extent + 2.0 * e.cell_px;

        // Row spacings as a stationary AR(1) sequence, never below 40 % of nominal.
        let half_rows = (range / (0.4 * row_h)).ceil() as i64 + 2;
        let n_rows = (2 * half_rows + 1) as usize;
        let innovation = (1.0 - e.row_corr * e.row_corr).sqrt();
        let mut z = rng.normal();
        let mut spacing = Vec::with_capacity(n_rows);
        for _ in 0..n_rows {
            spacing.push(row_h * (1.0 + e.row_sigma * z).max(0.4));
            z = e.row_corr * z + innovation * rng.normal();
        }
        let mut line_v = vec![0.0; n_rows];
        let mid = half_rows as usize;
        for k in mid + 1..n_rows {
            line_v[k] = line_v[k - 1] + spacing[k - 1];
        }
        for k in (0..mid).rev() {
            line_v[k] = line_v[k + 1] - spacing[k];
        }
        let first = line_v.iter().position(|v| *v >= -range).unwrap_or(0);
        let last = line_v
            .iter()
            .rposition(|v| *v <= range)
            .unwrap_or(n_rows - 1);
        let rows = last + 1 - first;
        let m_lo = -((range / period).ceil() as i64) - 2;
        let n_m = (2 * (-m_lo) + 1) as usize;

        // A random phase so that the principal point falls anywhere in a cell.
        let phase_u = rng.unit() * period;
        let (sin, cos) = e.ribbon_rad.sin_cos();
        let mut nodes = Vec::with_capacity(rows * n_m * 2);
        for r in 0..rows {
            let k = first + r;
            let j = k as i64 - half_rows;
            let offset = if j.rem_euclid(2) == 1 {
                period / 2.0
            } else {
                0.0
            };
            let v = line_v[k];
            for mi in 0..n_m {
                let m = m_lo + mi as i64;
                let centre = offset + period * m as f64 + flat / 2.0 + phase_u;
                let half = flat * (1.0 + e.flat_sigma * rng.normal()).clamp(0.5, 1.5) / 2.0;
                for u in [centre - half, centre + half] {
                    nodes.push([u * cos - v * sin, u * sin + v * cos]);
                }
            }
        }

        let index = |r: usize, mi: usize, side: usize| (r * n_m + mi) * 2 + side;
        let mut walls = Vec::with_capacity(nodes.len() * 3 / 2);
        let mut cells = Vec::new();
        for r in 0..rows {
            let j = (first + r) as i64 - half_rows;
            let shift = j.rem_euclid(2) as usize;
            for mi in 0..n_m {
                walls.push(Wall {
                    a: index(r, mi, 0),
                    b: index(r, mi, 1),
                    double: true,
                    missing: false,
                });
                let mj = mi + shift;
                if mj >= n_m {
                    continue;
                }
                // Every slant runs from a flat's right end to the next line's left end.
                for nr in [r.wrapping_sub(1), r + 1] {
                    if nr < rows {
                        walls.push(Wall {
                            a: index(r, mi, 1),
                            b: index(nr, mj, 0),
                            double: false,
                            missing: false,
                        });
                    }
                }
                if r >= 1 && r + 1 < rows && mi + 1 < n_m {
                    cells.push([
                        index(r, mi, 1),
                        index(r - 1, mj, 0),
                        index(r - 1, mj, 1),
                        index(r, mi + 1, 0),
                        index(r + 1, mj, 1),
                        index(r + 1, mj, 0),
                    ]);
                }
            }
        }
        Lattice {
            nodes,
            walls,
            cells,
        }
    }
}

/// One sinusoidal mode of the smooth displacement field.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Mode {
    /// Wave vector (radians per pixel).
    pub k: [f64; 2],
    /// Displacement amplitude vector (pixels).
    pub amp: [f64; 2],
    pub phase: f64,
}

/// Smooth bending of the expanded block: sinusoidal displacement modes, a slow fan of the
/// ribbon direction, and optionally one crushed cell.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Warp {
    pub modes: Vec<Mode>,
    /// Ribbon rotation (radians) per half-diagonal along `fan_dir`.
    pub fan: f64,
    pub fan_dir: [f64; 2],
    pub half_diag: f64,
    pub crush: Option<Crush>,
}

/// A cell squashed along `dir`: points near `centre` move towards the line through it, with
/// a Gaussian falloff of `radius` pixels; `strength` < 1 keeps the mapping one-to-one.
#[derive(Debug, Clone, serde::Serialize)]
pub(crate) struct Crush {
    pub centre: [f64; 2],
    pub dir: [f64; 2],
    pub radius: f64,
    pub strength: f64,
}

impl Warp {
    /// Random modes of about `wavelength` pixels with total amplitude `amp` pixels, scaled down
    /// so that the displacement gradient stays below `grad_max` (no folded cells).
    pub(crate) fn random(
        rng: &mut Rng,
        n_modes: usize,
        amp: f64,
        wavelength: f64,
        grad_max: f64,
    ) -> Warp {
        let mut modes = Vec::with_capacity(n_modes);
        for _ in 0..n_modes {
            let dir = rng.range(0.0, std::f64::consts::TAU);
            let lambda = wavelength * rng.range(0.6, 1.6);
            let kk = std::f64::consts::TAU / lambda;
            let a_dir = rng.range(0.0, std::f64::consts::TAU);
            let a = amp / n_modes as f64 * rng.range(0.5, 1.5);
            modes.push(Mode {
                k: [kk * dir.cos(), kk * dir.sin()],
                amp: [a * a_dir.cos(), a * a_dir.sin()],
                phase: rng.range(0.0, std::f64::consts::TAU),
            });
        }
        let grad: f64 = modes
            .iter()
            .map(|m| m.k[0].hypot(m.k[1]) * m.amp[0].hypot(m.amp[1]))
            .sum();
        if grad > grad_max {
            for m in &mut modes {
                m.amp[0] *= grad_max / grad;
                m.amp[1] *= grad_max / grad;
            }
        }
        Warp {
            modes,
            fan: 0.0,
            fan_dir: [1.0, 0.0],
            half_diag: 1.0,
            crush: None,
        }
    }

    /// The largest displacement the modes can cause.
    pub(crate) fn max_shift(&self) -> f64 {
        self.modes.iter().map(|m| m.amp[0].hypot(m.amp[1])).sum()
    }

    /// Modes and fan, without the crush (which is placed on a cell after these).
    pub(crate) fn bend(&self, p: [f64; 2]) -> [f64; 2] {
        let mut q = p;
        for m in &self.modes {
            let s = (m.k[0] * p[0] + m.k[1] * p[1] + m.phase).sin();
            q[0] += m.amp[0] * s;
            q[1] += m.amp[1] * s;
        }
        if self.fan != 0.0 {
            let along = (q[0] * self.fan_dir[0] + q[1] * self.fan_dir[1]) / self.half_diag;
            let (s, c) = (self.fan * along).sin_cos();
            q = [c * q[0] - s * q[1], s * q[0] + c * q[1]];
        }
        q
    }

    pub(crate) fn crush(&self, p: [f64; 2]) -> [f64; 2] {
        let Some(c) = &self.crush else { return p };
        let d = [p[0] - c.centre[0], p[1] - c.centre[1]];
        let along = d[0] * c.dir[0] + d[1] * c.dir[1];
        let fall = (-(d[0] * d[0] + d[1] * d[1]) / (2.0 * c.radius * c.radius)).exp();
        let pull = c.strength * along * fall;
        [p[0] - pull * c.dir[0], p[1] - pull * c.dir[1]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn regular() -> Lattice {
        let e = Expansion {
            cell_px: 40.0,
            ribbon_rad: 0.3,
            expansion: 1.0,
            row_sigma: 0.0,
            row_corr: 0.0,
            flat_sigma: 0.0,
            extent: 200.0,
        };
        Lattice::expand(&e, &mut Rng::new(3))
    }

    fn shoelace(l: &Lattice, cell: &[usize; 6]) -> f64 {
        let mut a = 0.0;
        for i in 0..6 {
            let p = l.nodes[cell[i]];
            let q = l.nodes[cell[(i + 1) % 6]];
            a += p[0] * q[1] - q[0] * p[1];
        }
        a / 2.0
    }

    #[test]
    fn regular_expansion_gives_regular_hexagons() {
        let l = regular();
        // Every wall of a regular hexagon of flat-to-flat size 40 has length 40/sqrt(3).
        let side = 40.0 / 3f64.sqrt();
        for w in &l.walls {
            let (p, q) = (l.nodes[w.a], l.nodes[w.b]);
            let len = (p[0] - q[0]).hypot(p[1] - q[1]);
            assert!((len - side).abs() < 1e-9, "wall length {len}");
        }
        assert!(!l.cells.is_empty());
        for c in &l.cells {
            // Counter-clockwise in x-right/y-down is a positive shoelace sum... either way the
            // magnitude must be the hexagon's area and the sign the same for all cells.
            let a = shoelace(&l, c);
            assert!(
                (a.abs() - 3f64.sqrt() / 2.0 * 1600.0).abs() < 1e-6,
                "area {a}"
            );
            assert!(a > 0.0);
        }
    }

    #[test]
    fn every_inner_node_has_three_walls_one_double() {
        let l = regular();
        let mut degree = vec![0; l.nodes.len()];
        let mut doubles = vec![0; l.nodes.len()];
        for w in &l.walls {
            for n in [w.a, w.b] {
                degree[n] += 1;
                doubles[n] += usize::from(w.double);
            }
        }
        let inner: Vec<usize> = (0..l.nodes.len())
            .filter(|&n| l.nodes[n][0].hypot(l.nodes[n][1]) < 150.0)
            .collect();
        assert!(inner.len() > 50);
        for n in inner {
            assert_eq!(degree[n], 3, "node {n}");
            assert_eq!(doubles[n], 1, "node {n}");
        }
    }

    #[test]
    fn crush_is_one_to_one_and_squashes() {
        let w = Warp {
            modes: vec![],
            fan: 0.0,
            fan_dir: [1.0, 0.0],
            half_diag: 1.0,
            crush: Some(Crush {
                centre: [0.0, 0.0],
                dir: [1.0, 0.0],
                radius: 40.0,
                strength: 0.8,
            }),
        };
        let mut last = f64::NEG_INFINITY;
        for i in -200..=200 {
            let x = w.crush([i as f64, 5.0])[0];
            assert!(x > last, "folds at {i}");
            last = x;
        }
        assert!(
            (w.crush([10.0, 0.0])[0] - 10.0 * (1.0 - 0.8 * (-100.0f64 / 3200.0).exp())).abs()
                < 1e-9
        );
    }
}
