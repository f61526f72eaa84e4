//! A frame's confidence: how much its detection looks like a honeycomb seen whole. This
//! module owns [`Confidence`] and what it measures; the map uses it to keep frames of
//! noise, of a hand over the table or of a mostly covered view out of the map.
//!
//! Each part is a share in 0..=1 of what a honeycomb must show, measured on the nodes and
//! walls whose whole neighbourhood is in the view (farther than a wall length from the frame
//! border, where walls are cut):
//!
//! * **degree 3**: nodes where three walls meet, among all nodes (noise and clutter make
//!   wall ends and crossings);
//! * **lengths**: walls within a factor of two of the frame's median wall length;
//! * **angles**: three-wall nodes whose walls leave at roughly even angles (no gap under 60°
//!   or over 180°; an expanded cell is far from regular, a noise junction is anything);
//! * **coverage**: squares of two wall lengths across the view that hold a three-wall node,
//!   so a view mostly hidden by the gantry or an arm scores low.
//!
//! The confidence is the smallest part: one failed property is enough to doubt the frame.

use crate::recipe::detection::Detection;
use serde::Serialize;

/// The parts of a frame's confidence and their minimum.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Confidence {
    pub value: f64,
    pub degree3: f64,
    pub lengths: f64,
    pub angles: f64,
    pub coverage: f64,
}

impl Confidence {
    /// The confidence of `detection` (0 for a frame without walls).
    ///
    /// ```
    /// use honeycombd::map::Confidence;
    /// use honeycombd::recipe::detection::{Detection, Edge, Node};
    /// // A single star of three walls is a honeycomb's shape, but covers nothing of the view.
    /// let node = |id, x, y, degree| Node { id, x, y, degree, x_mm: None, y_mm: None };
    /// let star = Detection {
    ///     width: 200,
    ///     height: 200,
    ///     nodes: vec![node(0, 100.0, 100.0, 3), node(1, 120.0, 100.0, 1),
    ///                 node(2, 90.0, 117.3, 1), node(3, 90.0, 82.7, 1)],
    ///     edges: vec![Edge { a: 0, b: 1 }, Edge { a: 0, b: 2 }, Edge { a: 0, b: 3 }],
    ///     segments: vec![],
    /// };
    /// let c = Confidence::of(&star);
    /// assert_eq!((c.lengths, c.angles), (1.0, 1.0));
    /// assert!(c.coverage < 0.1 && c.value == c.coverage.min(c.degree3));
    /// assert_eq!(Confidence::of(&Detection::default()).value, 0.0);
    /// ```
    pub fn of(detection: &Detection) -> Confidence {
        let mut lengths: Vec<f64> = Vec::with_capacity(detection.edges.len());
        let index = NodeIndex::new(detection);
        for e in &detection.edges {
            if let (Some(a), Some(b)) = (index.get(e.a), index.get(e.b)) {
                lengths.push((a.x - b.x).hypot(a.y - b.y));
            }
        }
        if lengths.is_empty() {
            return Confidence::default();
        }
        let mid = lengths.len() / 2;
        let wall = *lengths.select_nth_unstable_by(mid, f64::total_cmp).1;
        let (w, h) = (f64::from(detection.width), f64::from(detection.height));
        let inside =
            |x: f64, y: f64| x > wall && y > wall && x < w - 1.0 - wall && y < h - 1.0 - wall;

        // Wall directions out of every node, for the angle test.
        let mut directions: Vec<[f64; 3]> = vec![[f64::NAN; 3]; index.len()];
        let mut filled = vec![0u8; index.len()];
        let (mut walls, mut even_walls) = (0usize, 0usize);
        for e in &detection.edges {
            let (Some(a), Some(b)) = (index.slot(e.a), index.slot(e.b)) else {
                continue;
            };
            let (na, nb) = (&detection.nodes[a], &detection.nodes[b]);
            if inside(na.x, na.y) && inside(nb.x, nb.y) {
                walls += 1;
                let len = (na.x - nb.x).hypot(na.y - nb.y);
                even_walls += usize::from(len >= 0.5 * wall && len <= 2.0 * wall);
            }
            for (from, to) in [(a, b), (b, a)] {
                let (p, q) = (&detection.nodes[from], &detection.nodes[to]);
                if filled[from] < 3 {
                    directions[from][filled[from] as usize] = (q.y - p.y).atan2(q.x - p.x);
                }
                filled[from] = filled[from].saturating_add(1);
            }
        }

        let cell = 2.0 * wall;
        let (cols, rows) = (
            (((w - 2.0 * wall) / cell).ceil().max(1.0)) as usize,
            (((h - 2.0 * wall) / cell).ceil().max(1.0)) as usize,
        );
        let mut covered = vec![false; cols * rows];
        let (mut nodes, mut three, mut even) = (0usize, 0usize, 0usize);
        for (i, n) in detection.nodes.iter().enumerate() {
            if !inside(n.x, n.y) || filled[i] == 0 {
                continue;
            }
            nodes += 1;
            if filled[i] != 3 {
                continue;
            }
            three += 1;
            let mut d = directions[i];
            d.sort_by(f64::total_cmp);
            let gaps = [
                d[1] - d[0],
                d[2] - d[1],
                std::f64::consts::TAU - (d[2] - d[0]),
            ];
            let (lo, hi) = (60f64.to_radians(), 180f64.to_radians());
            even += usize::from(gaps.iter().all(|g| *g >= lo && *g <= hi));
            let col = (((n.x - wall) / cell) as usize).min(cols - 1);
            let row = (((n.y - wall) / cell) as usize).min(rows - 1);
            covered[row * cols + col] = true;
        }
        let share = |part: usize, whole: usize| {
            if whole == 0 {
                0.0
            } else {
                part as f64 / whole as f64
            }
        };
        let degree3 = share(three, nodes);
        let lengths = share(even_walls, walls);
        let angles = share(even, three);
        let coverage = share(covered.iter().filter(|c| **c).count(), covered.len());
        Confidence {
            value: degree3.min(lengths).min(angles).min(coverage),
            degree3,
            lengths,
            angles,
            coverage,
        }
    }
}

/// Node ids to positions in the detection's node list (ids are usually the positions).
struct NodeIndex<'a> {
    nodes: &'a [crate::recipe::detection::Node],
    by_id: Option<std::collections::HashMap<u32, usize>>,
}

impl<'a> NodeIndex<'a> {
    fn new(detection: &'a Detection) -> NodeIndex<'a> {
        let dense = detection
            .nodes
            .iter()
            .enumerate()
            .all(|(i, n)| n.id as usize == i);
        NodeIndex {
            nodes: &detection.nodes,
            by_id: (!dense).then(|| {
                detection
                    .nodes
                    .iter()
                    .enumerate()
                    .map(|(i, n)| (n.id, i))
                    .collect()
            }),
        }
    }

    fn len(&self) -> usize {
        self.nodes.len()
    }

    fn slot(&self, id: u32) -> Option<usize> {
        match &self.by_id {
            None => ((id as usize) < self.nodes.len()).then_some(id as usize),
            Some(map) => map.get(&id).copied(),
        }
    }

    fn get(&self, id: u32) -> Option<&'a crate::recipe::detection::Node> {
        self.slot(id).map(|i| &self.nodes[i])
    }
}
