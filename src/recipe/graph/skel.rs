//! The skeleton graph of the `graph` recipe: traces the one-pixel skeleton into junction
//! clusters, ends and pixel chains between them, prunes spurs, merges junction clusters that
//! belong to one node, joins chains through nodes of degree two, and splits each chain at its
//! corners so that every piece is one straight wall.

use crate::recipe::vision::binary::{east, west, BitImage, BitIter};
use crate::recipe::vision::resize_zeroed;

const NONE: u32 = u32::MAX;

/// Free ends closer than this to the frame border are where the border cuts a wall
/// (the skeleton's frame is cleared, so they stop a pixel or two inside).
const BORDER_END_PX: f32 = 3.0;

/// A node of the skeleton graph before fitting: the centroid of its skeleton pixels.
#[derive(Debug, Clone, Copy, Default)]
pub struct SkelNode {
    pub x: f32,
    pub y: f32,
}

/// One straight wall of the skeleton graph: its end nodes and the range of its skeleton pixels
/// (ordered from `a` to `b`) in [`Topology::points`].
#[derive(Debug, Clone, Copy)]
pub struct SkelWall {
    pub a: u32,
    pub b: u32,
    pub start: u32,
    pub len: u32,
    /// False once the wall was joined into a longer one or lost its ends.
    pub alive: bool,
}

/// How the skeleton is simplified, in pixels.
#[derive(Debug, Clone, Copy)]
pub struct Simplify {
    /// Chains from a junction to a free end shorter than this are spurs.
    pub spur_len: f32,
    /// Junction clusters joined by a chain shorter than this are one node.
    pub merge_len: f32,
    /// A chain bends into a new wall where it leaves its chord by more than this.
    pub corner_tol: f32,
    /// Free ends facing another node or end across at most this gap are joined to it.
    pub gap_len: f32,
}

/// The traced and simplified skeleton graph, with reusable buffers.
#[derive(Debug, Default)]
pub struct Topology {
    pub nodes: Vec<SkelNode>,
    pub walls: Vec<SkelWall>,
    pub points: Vec<[f32; 2]>,
    // Scratch.
    /// Node id of each pixel marked in `labelled`, in pixel order: the id of pixel `p` is at
    /// its rank among the marked pixels (see `node_of`). Ranked rather than one entry per
    /// pixel because node pixels are a few thousand of two million: a per-pixel table held
    /// 8 MB per worker at 1920×1080 for them.
    label: Vec<u32>,
    /// Marked pixels in the words before each word of `labelled`.
    rank_base: Vec<u32>,
    /// Bit sets over the pixel numbers: node pixels, and chain pixels already traced. Bits
    /// rather than bytes so the per-pixel marks stay in cache.
    labelled: Vec<u64>,
    node_sum: Vec<[f64; 3]>,
    node_pixels: Vec<u32>,
    node_pixel_start: Vec<u32>,
    stack: Vec<u32>,
    visited: Vec<u64>,
    chain: Vec<u32>,
    edges: Vec<RawEdge>,
    parent: Vec<u32>,
    degree: Vec<u32>,
    adj_start: Vec<u32>,
    adj: Vec<u32>,
    /// Next free slot of each node's run in `adj` while it is filled.
    adj_fill: Vec<u32>,
    used: Vec<bool>,
    path: Vec<[f32; 2]>,
    split: Vec<usize>,
    /// Node grid of `bridge_gaps` and `merge_close_nodes`.
    grid: NodeGrid,
    merge_sums: Vec<[f32; 3]>,
    merged_walls: std::collections::HashSet<(u32, u32)>,
    /// Per node, the walls of a degree-two node (`join_collinear`).
    pair: Vec<[u32; 2]>,
    width: usize,
}

/// `v` emptied and refilled with `len` copies of `value`, keeping its allocation: the caller
/// puts it back when done, so the per-frame scratch is allocated once.
fn refilled<T: Clone>(v: &mut Vec<T>, len: usize, value: T) -> Vec<T> {
    let mut out = std::mem::take(v);
    out.clear();
    out.resize(len, value);
    out
}

/// The nodes of nonzero degree sorted into square cells, for finding the nodes near a point:
/// `head` holds the first node of each cell, `next` the next node in the same cell.
#[derive(Debug, Default)]
struct NodeGrid {
    head: Vec<u32>,
    next: Vec<u32>,
    cell: f32,
    columns: usize,
    rows: usize,
}

impl NodeGrid {
    /// Sorts the nodes with a wall into cells of `cell` pixels over a `width`×`height` frame.
    fn fill(&mut self, nodes: &[SkelNode], degree: &[u32], cell: f32, width: usize, height: usize) {
        self.cell = cell;
        self.columns = (width as f32 / cell) as usize + 1;
        self.rows = (height as f32 / cell) as usize + 1;
        self.head.clear();
        self.head.resize(self.columns * self.rows, NONE);
        self.next.clear();
        self.next.resize(nodes.len(), NONE);
        for (i, node) in nodes.iter().enumerate() {
            if degree[i] > 0 {
                let c = self.cell_index(*node);
                self.next[i] = self.head[c];
                self.head[c] = i as u32;
            }
        }
    }

    fn cell_of(&self, p: SkelNode) -> (usize, usize) {
        // Float-to-integer casts saturate, so a position left of or above the frame is cell 0.
        let cx = ((p.x / self.cell) as usize).min(self.columns - 1);
        let cy = ((p.y / self.cell) as usize).min(self.rows - 1);
        (cx, cy)
    }

    fn cell_index(&self, p: SkelNode) -> usize {
        let (cx, cy) = self.cell_of(p);
        cy * self.columns + cx
    }

    /// Calls `visit` with every node in the cell of `p` and the eight cells around it: all
    /// nodes within one cell size of `p`, and some farther ones.
    fn for_each_near(&self, p: SkelNode, mut visit: impl FnMut(u32)) {
        let (cx, cy) = self.cell_of(p);
        for gy in cy.saturating_sub(1)..(cy + 2).min(self.rows) {
            for gx in cx.saturating_sub(1)..(cx + 2).min(self.columns) {
                let mut m = self.head[gy * self.columns + gx];
                while m != NONE {
                    visit(m);
                    m = self.next[m as usize];
                }
            }
        }
    }
}

/// Neighbour offsets of a pixel number in the order N, NE, E, SE, S, SW, W, NW.
fn neighbour_offsets(stride: usize) -> [isize; 8] {
    let w = stride as isize;
    [-w, -w + 1, 1, w + 1, w, w - 1, -1, -w - 1]
}

#[inline]
fn is_set(words: &[u64], p: usize) -> bool {
    (words[p / 64] >> (p % 64)) & 1 == 1
}

/// The 8-neighbour pattern of pixel `p` as a byte, bit i = neighbour i of
/// [`neighbour_offsets`]. Away from word edges the three bits of each row come with one shift.
#[inline(always)]
fn pattern(words: &[u64], offs: &[isize; 8], p: usize) -> u8 {
    // The stride is positive: an unsigned division is a shift.
    let wpr = offs[4] as usize / 64;
    let (wi, b) = (p / 64, p % 64);
    if (1..63).contains(&b) {
        let triple = |w: u64| ((w >> (b - 1)) & 7) as usize;
        let rows = triple(words[wi - wpr]) | triple(words[wi]) << 3 | triple(words[wi + wpr]) << 6;
        return PATTERN[rows];
    }
    let mut m = 0u8;
    for (i, &o) in offs.iter().enumerate() {
        m |= (is_set(words, (p as isize + o) as usize) as u8) << i;
    }
    m
}

/// [`pattern`] of a 3×3 block given as bits (west, centre, east) of the row above (bits 0–2),
/// the pixel's row (3–5) and the row below (6–8); the sources are the block bits of the
/// neighbours N, NE, E, SE, S, SW, W, NW.
static PATTERN: [u8; 512] = gather_bits([1, 2, 5, 8, 7, 6, 3, 0]);

/// For each index below `N`, its bits `sources[0..8]` gathered into bits 0–7.
const fn gather_bits<const N: usize>(sources: [usize; 8]) -> [u8; N] {
    let mut table = [0u8; N];
    let mut index = 0;
    while index < N {
        let mut k = 0;
        while k < 8 {
            table[index] |= (((index >> sources[k]) & 1) as u8) << k;
            k += 1;
        }
        index += 1;
    }
    table
}

/// The order in which a chain's trace looks at the neighbours of [`neighbour_offsets`]:
/// the 4-neighbours N, E, S, W first, then the diagonals.
const TRACE_ORDER: [usize; 8] = [0, 2, 4, 6, 1, 3, 5, 7];

/// A [`pattern`] with its bits reordered: bit j is neighbour `TRACE_ORDER[j]`.
static TRACE_ORDERED: [u8; 256] = gather_bits(TRACE_ORDER);

/// Of the pixels in `word` (word `i` of a packed row between the rows `above` and `below`),
/// those with exactly two 8-neighbours: the inside of a chain, which the junction search skips.
#[inline]
fn two_neighbours(above: &[u64], row: &[u64], below: &[u64], i: usize) -> u64 {
    let planes = [
        above[i],
        east(above, i, false, u64::MAX),
        east(row, i, false, u64::MAX),
        east(below, i, false, u64::MAX),
        below[i],
        west(below, i, false),
        west(row, i, false),
        west(above, i, false),
    ];
    // A saturating bit-sliced counter: exactly one, exactly two, three or more.
    let (mut one, mut two, mut many) = (0u64, 0u64, 0u64);
    for p in planes {
        many |= two & p;
        two = (two & !p) | (one & p);
        one = (one & !p) | (!(one | two | many) & p);
    }
    row[i] & two
}

#[derive(Debug, Clone, Copy)]
struct RawEdge {
    a: u32,
    b: u32,
    start: u32,
    len: u32,
    alive: bool,
}

impl Topology {
    /// Builds the graph of a one-pixel skeleton (frame clear) and simplifies it.
    pub fn build(&mut self, skel: &BitImage, s: &Simplify) {
        let (width, height) = (skel.width() as usize, skel.height() as usize);
        self.trace(skel);
        self.simplify(s, width, height);
        self.make_walls(s);
        self.bridge_gaps(s, width, height);
    }

    fn find(&mut self, mut n: u32) -> u32 {
        while self.parent[n as usize] != n {
            let p = self.parent[n as usize];
            self.parent[n as usize] = self.parent[p as usize];
            n = p;
        }
        n
    }

    /// Traces the skeleton into junction clusters, ends and chains. Pixels are numbered
    /// `y * stride + x` with the packed row's stride (a multiple of 64), so a pixel's bit is
    /// bit `p % 64` of word `p / 64`. Only skeleton pixels are visited; their marks are bit
    /// sets like the skeleton's, and node ids are read only where a node mark is set.
    fn trace(&mut self, skel: &BitImage) {
        let stride = skel.words_per_row() * 64;
        self.width = stride;
        for marks in [&mut self.labelled, &mut self.visited] {
            resize_zeroed(marks, skel.words().len());
        }
        let offs = neighbour_offsets(stride);
        let words = skel.words();
        self.node_sum.clear();
        self.node_pixels.clear();
        self.node_pixel_start.clear();
        self.chain.clear();
        self.edges.clear();
        let count = |p: usize| pattern(words, &offs, p).count_ones();
        let wpr = skel.words_per_row();
        // Junction clusters: 8-connected groups of pixels with three or more neighbours. The
        // frame is clear, so only rows 1..h-1 hold pixels and every pixel has rows around it.
        for (i, &word) in words.iter().enumerate() {
            if word == 0 {
                continue;
            }
            let (y, k) = (i / wpr, i % wpr);
            let (above, row, below) = (
                &words[(y - 1) * wpr..y * wpr],
                &words[y * wpr..(y + 1) * wpr],
                &words[(y + 1) * wpr..(y + 2) * wpr],
            );
            for b in BitIter(word & !two_neighbours(above, row, below, k)) {
                let p = i * 64 + b as usize;
                if is_set(&self.labelled, p) {
                    continue;
                }
                let c = count(p);
                self.node_pixel_start.push(self.node_pixels.len() as u32);
                let mut sum = [0f64; 3];
                self.mark_node(p);
                if c >= 3 {
                    self.stack.clear();
                    self.stack.push(p as u32);
                    while let Some(q) = self.stack.pop() {
                        let q = q as usize;
                        self.node_pixels.push(q as u32);
                        sum[0] += (q % stride) as f64;
                        sum[1] += (q / stride) as f64;
                        sum[2] += 1.0;
                        for &o in &offs {
                            let r = (q as isize + o) as usize;
                            if is_set(words, r) && !is_set(&self.labelled, r) && count(r) >= 3 {
                                self.mark_node(r);
                                self.stack.push(r as u32);
                            }
                        }
                    }
                } else {
                    // An end (one neighbour) or an isolated pixel (none).
                    self.node_pixels.push(p as u32);
                    sum = [(p % stride) as f64, (p / stride) as f64, 1.0];
                }
                self.node_sum.push(sum);
            }
        }
        self.node_pixel_start.push(self.node_pixels.len() as u32);
        self.index_labels();
        // Chains from every node pixel to the next node.
        let node_count = self.node_sum.len();
        for id in 0..node_count as u32 {
            let (s, e) = (
                self.node_pixel_start[id as usize] as usize,
                self.node_pixel_start[id as usize + 1] as usize,
            );
            for i in s..e {
                let p = self.node_pixels[i] as usize;
                for &o in &offs {
                    let q = (p as isize + o) as usize;
                    if !is_set(words, q) {
                        continue;
                    }
                    let lq = self.node_of(q);
                    if lq == id {
                        continue;
                    }
                    if lq != NONE {
                        // Two nodes touching: an edge without chain pixels, made once.
                        if id < lq
                            && !self
                                .edges
                                .iter()
                                .rev()
                                .take(8)
                                .any(|e| e.len == 0 && e.a == id && e.b == lq)
                        {
                            self.edges.push(RawEdge {
                                a: id,
                                b: lq,
                                start: self.chain.len() as u32,
                                len: 0,
                                alive: true,
                            });
                        }
                        continue;
                    }
                    if is_set(&self.visited, q) {
                        continue;
                    }
                    self.trace_chain(words, &offs, id, p, q);
                }
            }
        }
        self.nodes.clear();
        self.nodes.extend(self.node_sum.iter().map(|s| SkelNode {
            x: (s[0] / s[2]) as f32,
            y: (s[1] / s[2]) as f32,
        }));
    }

    fn mark_node(&mut self, p: usize) {
        self.labelled[p / 64] |= 1 << (p % 64);
    }

    /// The rank of marked pixel `p` among the marked pixels in pixel order.
    #[inline]
    fn rank(&self, p: usize) -> usize {
        let below = (1u64 << (p % 64)) - 1;
        self.rank_base[p / 64] as usize + (self.labelled[p / 64] & below).count_ones() as usize
    }

    /// Fills the ranked node ids once every node pixel is marked.
    fn index_labels(&mut self) {
        self.rank_base.clear();
        let mut total = 0u32;
        for &word in &self.labelled {
            self.rank_base.push(total);
            total += word.count_ones();
        }
        self.label.clear();
        self.label.resize(total as usize, NONE);
        for id in 0..self.node_pixel_start.len() - 1 {
            let (s, e) = (
                self.node_pixel_start[id] as usize,
                self.node_pixel_start[id + 1] as usize,
            );
            for i in s..e {
                let rank = self.rank(self.node_pixels[i] as usize);
                self.label[rank] = id as u32;
            }
        }
    }

    /// The node id of pixel `p`, or `NONE` for a chain pixel.
    #[inline]
    fn node_of(&self, p: usize) -> u32 {
        if is_set(&self.labelled, p) {
            self.label[self.rank(p)]
        } else {
            NONE
        }
    }

    fn trace_chain(&mut self, words: &[u64], offs: &[isize; 8], from: u32, p: usize, q: usize) {
        let start = self.chain.len();
        let (mut prev, mut cur) = (p, q);
        let end = loop {
            self.visited[cur / 64] |= 1 << (cur % 64);
            self.chain.push(cur as u32);
            let steps = self.chain.len() - start;
            let mut next = NONE as usize;
            let mut reached = NONE;
            // 4-neighbours first so a diagonal shortcut never skips a chain pixel; only the
            // set neighbours (two, inside a chain) are visited.
            let mut around = TRACE_ORDERED[pattern(words, offs, cur) as usize];
            while around != 0 {
                let k = TRACE_ORDER[around.trailing_zeros() as usize];
                around &= around - 1;
                let r = (cur as isize + offs[k]) as usize;
                if r == prev {
                    continue;
                }
                let lr = self.node_of(r);
                if lr != NONE {
                    if lr != from || steps >= 3 {
                        reached = lr;
                        break;
                    }
                } else if !is_set(&self.visited, r) && next == NONE as usize {
                    next = r;
                }
            }
            if reached != NONE {
                break reached;
            }
            if next == NONE as usize {
                break NONE;
            }
            prev = cur;
            cur = next;
        };
        if end == NONE {
            // A chain that runs into itself without a node: not a wall.
            return;
        }
        self.edges.push(RawEdge {
            a: from,
            b: end,
            start: start as u32,
            len: (self.chain.len() - start) as u32,
            alive: true,
        });
    }

    fn edge_length(&self, e: &RawEdge) -> f32 {
        let (a, b) = (self.nodes[e.a as usize], self.nodes[e.b as usize]);
        let chord = ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt();
        chord.max(e.len as f32)
    }

    fn recount_degrees(&mut self) {
        self.degree.clear();
        self.degree.resize(self.nodes.len(), 0);
        for i in 0..self.edges.len() {
            let e = self.edges[i];
            if !e.alive {
                continue;
            }
            let (a, b) = (self.find(e.a), self.find(e.b));
            self.degree[a as usize] += 1;
            self.degree[b as usize] += 1;
        }
    }

    fn simplify(&mut self, s: &Simplify, width: usize, height: usize) {
        // A chain that runs into the frame border is a wall the border cuts, not a spur:
        // without it a junction a few pixels inside the border loses that wall and is
        // placed as the end of another, pixels short.
        let (xmax, ymax) = (
            width as f32 - 1.0 - BORDER_END_PX,
            height as f32 - 1.0 - BORDER_END_PX,
        );
        let at_border =
            |n: SkelNode| n.x < BORDER_END_PX || n.y < BORDER_END_PX || n.x > xmax || n.y > ymax;
        self.parent.clear();
        self.parent.extend(0..self.nodes.len() as u32);
        // Spurs go first, in a few rounds: removing one can expose the next.
        for _ in 0..3 {
            self.recount_degrees();
            let mut removed = false;
            for i in 0..self.edges.len() {
                let e = self.edges[i];
                if !e.alive {
                    continue;
                }
                let (a, b) = (self.find(e.a), self.find(e.b));
                let (da, db) = (self.degree[a as usize], self.degree[b as usize]);
                let len = self.edge_length(&e);
                let spur = (da == 1 && db >= 3 && !at_border(self.nodes[a as usize]))
                    || (db == 1 && da >= 3 && !at_border(self.nodes[b as usize]));
                let speck = da == 1 && db == 1;
                if (spur || speck) && len < s.spur_len {
                    self.edges[i].alive = false;
                    self.degree[a as usize] -= 1;
                    self.degree[b as usize] -= 1;
                    removed = true;
                }
            }
            if !removed {
                break;
            }
        }
        // Junction clusters joined by a short chain are one node (a thick or glued wall
        // thins into two close branch points).
        self.recount_degrees();
        for i in 0..self.edges.len() {
            let e = self.edges[i];
            if !e.alive {
                continue;
            }
            let (a, b) = (self.find(e.a), self.find(e.b));
            if a == b {
                if self.edge_length(&e) < 3.0 * s.merge_len {
                    self.edges[i].alive = false;
                }
                continue;
            }
            if self.degree[a as usize] >= 3
                && self.degree[b as usize] >= 3
                && self.edge_length(&e) < s.merge_len
            {
                self.edges[i].alive = false;
                let total = self.degree[a as usize] + self.degree[b as usize] - 2;
                self.parent[b as usize] = a;
                self.degree[a as usize] = total;
                // Merged position: weighted by pixel count, refined later by the wall fit.
                let (sa, sb) = (self.node_sum[a as usize], self.node_sum[b as usize]);
                let sum = [sa[0] + sb[0], sa[1] + sb[1], sa[2] + sb[2]];
                self.node_sum[a as usize] = sum;
                self.nodes[a as usize] = SkelNode {
                    x: (sum[0] / sum[2]) as f32,
                    y: (sum[1] / sum[2]) as f32,
                };
            }
        }
        for i in 0..self.edges.len() {
            let (a, b) = (self.edges[i].a, self.edges[i].b);
            self.edges[i].a = self.find(a);
            self.edges[i].b = self.find(b);
            if self.edges[i].a == self.edges[i].b {
                self.edges[i].alive = false;
            }
        }
        self.recount_degrees();
    }

    /// Walks chains through nodes of degree two and splits the joined pixel paths at corners.
    fn make_walls(&mut self, s: &Simplify) {
        let n = self.nodes.len();
        self.adj_start.clear();
        self.adj_start.resize(n + 1, 0);
        for e in self.edges.iter().filter(|e| e.alive) {
            self.adj_start[e.a as usize + 1] += 1;
            self.adj_start[e.b as usize + 1] += 1;
        }
        for i in 0..n {
            self.adj_start[i + 1] += self.adj_start[i];
        }
        self.adj.clear();
        self.adj.resize(self.adj_start[n] as usize, 0);
        self.adj_fill.clear();
        self.adj_fill.extend_from_slice(&self.adj_start[..n]);
        for (i, e) in self.edges.iter().enumerate().filter(|(_, e)| e.alive) {
            for v in [e.a, e.b] {
                self.adj[self.adj_fill[v as usize] as usize] = i as u32;
                self.adj_fill[v as usize] += 1;
            }
        }
        self.used.clear();
        self.used.resize(self.edges.len(), false);
        self.walls.clear();
        self.points.clear();
        for first in 0..self.edges.len() {
            if !self.edges[first].alive || self.used[first] {
                continue;
            }
            let e = self.edges[first];
            let start = if self.degree[e.a as usize] != 2 {
                e.a
            } else if self.degree[e.b as usize] != 2 {
                e.b
            } else {
                continue; // inside a path; reached from its end (or an isolated ring)
            };
            let end = self.walk_path(start, first as u32);
            self.split_path(start, end, s);
        }
    }

    /// Collects the pixel path from `start` along `edge` through degree-two nodes into
    /// `self.path` and returns the node where it ends.
    fn walk_path(&mut self, start: u32, edge: u32) -> u32 {
        self.path.clear();
        let w = self.width;
        let xy = |p: u32| [(p as usize % w) as f32, (p as usize / w) as f32];
        let (mut node, mut edge) = (start, edge);
        loop {
            self.used[edge as usize] = true;
            let e = self.edges[edge as usize];
            let chain = &self.chain[e.start as usize..(e.start + e.len) as usize];
            let forward = e.a == node;
            if forward {
                self.path.extend(chain.iter().map(|&p| xy(p)));
            } else {
                self.path.extend(chain.iter().rev().map(|&p| xy(p)));
            }
            node = if forward { e.b } else { e.a };
            if self.degree[node as usize] != 2 || node == start {
                return node;
            }
            let c = self.nodes[node as usize];
            self.path.push([c.x, c.y]);
            let (s, t) = (
                self.adj_start[node as usize] as usize,
                self.adj_start[node as usize + 1] as usize,
            );
            match self.adj[s..t].iter().find(|&&x| !self.used[x as usize]) {
                Some(&next) => edge = next,
                None => return node,
            }
        }
    }

    /// Splits the path in `self.path` between nodes `a` and `b` at its corners
    /// (Douglas–Peucker) and appends one wall per straight piece.
    fn split_path(&mut self, a: u32, b: u32, s: &Simplify) {
        let na = self.nodes[a as usize];
        let nb = self.nodes[b as usize];
        let base = self.points.len();
        self.points.push([na.x, na.y]);
        self.points.extend_from_slice(&self.path);
        self.points.push([nb.x, nb.y]);
        let last = self.points.len() - base - 1;
        self.split.clear();
        self.split.push(0);
        self.split.push(last);
        // Iterative Douglas–Peucker over (from, to) index pairs.
        self.stack.clear();
        self.stack.push(0);
        self.stack.push(last as u32);
        let min_piece = 2.0 * s.corner_tol;
        while let Some(to) = self.stack.pop() {
            let from = self.stack.pop().unwrap() as usize;
            let to = to as usize;
            if to <= from + 1 {
                continue;
            }
            let p = self.points[base + from];
            let q = self.points[base + to];
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            let chord = (dx * dx + dy * dy).sqrt();
            let (mut far, mut far_d) = (0usize, 0f32);
            for k in from + 1..to {
                let r = self.points[base + k];
                let d = if chord > 1e-3 {
                    ((r[0] - p[0]) * dy - (r[1] - p[1]) * dx).abs() / chord
                } else {
                    ((r[0] - p[0]).powi(2) + (r[1] - p[1]).powi(2)).sqrt()
                };
                if d > far_d {
                    far_d = d;
                    far = k;
                }
            }
            if far_d <= s.corner_tol {
                continue;
            }
            let r = self.points[base + far];
            let dist = |u: [f32; 2]| ((u[0] - r[0]).powi(2) + (u[1] - r[1]).powi(2)).sqrt();
            if dist(p) < min_piece || dist(q) < min_piece {
                continue;
            }
            self.split.push(far);
            self.stack.push(from as u32);
            self.stack.push(far as u32);
            self.stack.push(far as u32);
            self.stack.push(to as u32);
        }
        self.split.sort_unstable();
        let mut prev_node = a;
        for i in 1..self.split.len() {
            let (i0, i1) = (self.split[i - 1], self.split[i]);
            let node = if i1 == last {
                b
            } else {
                let r = self.points[base + i1];
                self.nodes.push(SkelNode { x: r[0], y: r[1] });
                self.nodes.len() as u32 - 1
            };
            self.walls.push(SkelWall {
                a: prev_node,
                b: node,
                start: (base + i0 + 1) as u32,
                len: (i1 - i0).saturating_sub(1) as u32,
                alive: true,
            });
            prev_node = node;
        }
    }

    /// Joins every free end that faces another node across a short gap to that node (walls
    /// that the binarisation broke near a junction or in glare), then joins the two walls of
    /// every node of degree two that are nearly collinear into one wall.
    fn bridge_gaps(&mut self, s: &Simplify, width: usize, height: usize) {
        self.wall_degrees();
        if s.gap_len > 0.0 {
            // Grid of nodes with cells of the gap length.
            let mut grid = std::mem::take(&mut self.grid);
            grid.fill(&self.nodes, &self.degree, s.gap_len.max(1.0), width, height);
            let cos_max = 40f32.to_radians().cos();
            for wi in 0..self.walls.len() {
                for end_is_a in [true, false] {
                    let w = self.walls[wi];
                    if !w.alive {
                        continue;
                    }
                    let (e, other) = if end_is_a { (w.a, w.b) } else { (w.b, w.a) };
                    if self.degree[e as usize] != 1 {
                        continue;
                    }
                    let (pe, po) = (self.nodes[e as usize], self.nodes[other as usize]);
                    let (ux, uy) = (pe.x - po.x, pe.y - po.y);
                    let ul = (ux * ux + uy * uy).sqrt();
                    if ul < 1e-3 {
                        continue;
                    }
                    let (ux, uy) = (ux / ul, uy / ul);
                    let mut best = (f32::MAX, NONE);
                    grid.for_each_near(pe, |cand| {
                        if cand == e || cand == other || self.degree[cand as usize] == 0 {
                            return;
                        }
                        let pm = self.nodes[cand as usize];
                        let (dx, dy) = (pm.x - pe.x, pm.y - pe.y);
                        let dist = (dx * dx + dy * dy).sqrt();
                        if dist > s.gap_len {
                            return;
                        }
                        let cos = if dist < 1.5 {
                            1.0
                        } else {
                            (dx * ux + dy * uy) / dist
                        };
                        if cos < cos_max {
                            return;
                        }
                        let cost = dist * (2.0 - cos);
                        if cost < best.0 {
                            best = (cost, cand);
                        }
                    });
                    if best.1 != NONE {
                        let m = best.1;
                        if end_is_a {
                            self.walls[wi].a = m;
                        } else {
                            self.walls[wi].b = m;
                        }
                        self.degree[e as usize] = 0;
                        self.degree[m as usize] += 1;
                    }
                }
            }
            self.grid = grid;
        }
        self.merge_close_nodes(s, width, height);
        self.join_collinear(s);
    }

    /// Makes a free end and a node closer than the merge length one node: a junction that
    /// thinning split into pieces joined by no short chain, or a wall end left beside the
    /// junction it belongs to. Walls between merged nodes vanish, and a wall that the merge doubles (the two
    /// foils of a glued wall thinned apart) is kept once.
    fn merge_close_nodes(&mut self, s: &Simplify, width: usize, height: usize) {
        let r = s.merge_len;
        if r <= 0.0 {
            return;
        }
        self.wall_degrees();
        let n = self.nodes.len();
        let mut grid = std::mem::take(&mut self.grid);
        grid.fill(&self.nodes, &self.degree, r, width, height);
        self.parent.clear();
        self.parent.extend(0..n as u32);
        let mut merged = false;
        for i in 0..n {
            if self.degree[i] == 0 {
                continue;
            }
            let pi = self.nodes[i];
            grid.for_each_near(pi, |cand| {
                let cand = cand as usize;
                // Only free ends: junctions and corners this close are left to the chain-based
                // merge of `simplify`, as small cells have real walls barely longer.
                if cand <= i || (self.degree[i] != 1 && self.degree[cand] != 1) {
                    return;
                }
                let pm = self.nodes[cand];
                if (pm.x - pi.x).powi(2) + (pm.y - pi.y).powi(2) < r * r {
                    let (ra, rb) = (self.find(i as u32), self.find(cand as u32));
                    if ra != rb {
                        self.parent[rb as usize] = ra;
                        merged = true;
                    }
                }
            });
        }
        self.grid = grid;
        if !merged {
            return;
        }
        // A merged node sits at the mean of its members; the wall fit refines it.
        let mut sums = refilled(&mut self.merge_sums, n, [0f32; 3]);
        for i in 0..n {
            if self.degree[i] > 0 {
                let root = self.find(i as u32) as usize;
                let p = self.nodes[i];
                sums[root][0] += p.x;
                sums[root][1] += p.y;
                sums[root][2] += 1.0;
            }
        }
        for (node, sum) in self.nodes.iter_mut().zip(&sums) {
            if sum[2] > 1.0 {
                *node = SkelNode {
                    x: sum[0] / sum[2],
                    y: sum[1] / sum[2],
                };
            }
        }
        self.merge_sums = sums;
        let mut seen = std::mem::take(&mut self.merged_walls);
        seen.clear();
        for wi in 0..self.walls.len() {
            if !self.walls[wi].alive {
                continue;
            }
            let (a, b) = (self.find(self.walls[wi].a), self.find(self.walls[wi].b));
            let w = &mut self.walls[wi];
            w.a = a;
            w.b = b;
            if a == b || !seen.insert((a.min(b), a.max(b))) {
                w.alive = false;
            }
        }
        self.merged_walls = seen;
        self.wall_degrees();
    }

    fn wall_degrees(&mut self) {
        self.degree.clear();
        self.degree.resize(self.nodes.len(), 0);
        for w in self.walls.iter().filter(|w| w.alive) {
            self.degree[w.a as usize] += 1;
            self.degree[w.b as usize] += 1;
        }
    }

    /// Joins the two walls at nodes of degree two when they are nearly collinear (a wall broken
    /// by a gap, or split at a false corner): such a node is not a node.
    fn join_collinear(&mut self, s: &Simplify) {
        let _ = s;
        let n = self.nodes.len();
        for w in self.walls.iter_mut() {
            if w.alive && w.a == w.b {
                w.alive = false;
            }
        }
        self.wall_degrees();
        // Per node, the (at most two) walls of degree-two nodes.
        let mut pair = refilled(&mut self.pair, n, [NONE; 2]);
        for (i, w) in self.walls.iter().enumerate() {
            if !w.alive {
                continue;
            }
            for v in [w.a, w.b] {
                if self.degree[v as usize] == 2 {
                    let slot = &mut pair[v as usize];
                    if slot[0] == NONE {
                        slot[0] = i as u32;
                    } else {
                        slot[1] = i as u32;
                    }
                }
            }
        }
        let cos_min = 20f32.to_radians().cos();
        for v in 0..n as u32 {
            let [w1, w2] = pair[v as usize];
            if w1 == NONE || w2 == NONE || w1 == w2 {
                continue;
            }
            let (a, b) = (self.walls[w1 as usize], self.walls[w2 as usize]);
            // Far ends, seen from v.
            let fa = if a.a == v { a.b } else { a.a };
            let fb = if b.a == v { b.b } else { b.a };
            if fa == fb || fa == v || fb == v {
                continue;
            }
            let (pv, pa, pb) = (
                self.nodes[v as usize],
                self.nodes[fa as usize],
                self.nodes[fb as usize],
            );
            let (ax, ay) = (pv.x - pa.x, pv.y - pa.y);
            let (bx, by) = (pb.x - pv.x, pb.y - pv.y);
            let cos = (ax * bx + ay * by)
                / ((ax * ax + ay * ay).sqrt() * (bx * bx + by * by).sqrt()).max(1e-6);
            if cos < cos_min {
                continue;
            }
            // New wall fa → fb: a's points toward v, v itself, b's points away from v.
            let start = self.points.len();
            let a_pts = a.start as usize..(a.start + a.len) as usize;
            if a.b == v {
                self.points.extend_from_within(a_pts);
            } else {
                for k in a_pts.rev() {
                    self.points.push(self.points[k]);
                }
            }
            self.points.push([pv.x, pv.y]);
            let b_pts = b.start as usize..(b.start + b.len) as usize;
            if b.a == v {
                self.points.extend_from_within(b_pts);
            } else {
                for k in b_pts.rev() {
                    self.points.push(self.points[k]);
                }
            }
            let joined = self.walls.len() as u32;
            self.walls.push(SkelWall {
                a: fa,
                b: fb,
                start: start as u32,
                len: (self.points.len() - start) as u32,
                alive: true,
            });
            self.walls[w1 as usize].alive = false;
            self.walls[w2 as usize].alive = false;
            // The far ends now hold the joined wall where they held the old ones.
            for (far, old) in [(fa, w1), (fb, w2)] {
                for slot in pair[far as usize].iter_mut() {
                    if *slot == old {
                        *slot = joined;
                    }
                }
            }
            pair[v as usize] = [NONE; 2];
        }
        self.pair = pair;
        self.wall_degrees();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The simplification the detector uses for walls one pixel thick.
    const THIN_WALLS: Simplify = Simplify {
        spur_len: 4.5,
        merge_len: 2.5,
        corner_tol: 1.5,
        gap_len: 5.0,
    };

    /// A skeleton drawn as rows of text (`#` set), on a cleared one-pixel frame.
    fn skeleton(rows: &[&str]) -> BitImage {
        let mut img = BitImage::new(rows[0].len() as u32 + 2, rows.len() as u32 + 2);
        for (y, row) in rows.iter().enumerate() {
            for (x, c) in row.chars().enumerate() {
                img.set(x as u32 + 1, y as u32 + 1, c == '#');
            }
        }
        img
    }

    /// The live walls of a built topology as their end points (in image pixels), each end
    /// with its degree, sorted so that tests can compare them.
    fn walls(topo: &Topology) -> Vec<[(f32, f32, usize); 2]> {
        let mut degree = vec![0usize; topo.nodes.len()];
        for w in topo.walls.iter().filter(|w| w.alive) {
            degree[w.a as usize] += 1;
            degree[w.b as usize] += 1;
        }
        let end = |n: u32| {
            let p = topo.nodes[n as usize];
            (p.x, p.y, degree[n as usize])
        };
        let mut out: Vec<_> = topo
            .walls
            .iter()
            .filter(|w| w.alive)
            .map(|w| {
                let (a, b) = (end(w.a), end(w.b));
                if (a.0, a.1) <= (b.0, b.1) {
                    [a, b]
                } else {
                    [b, a]
                }
            })
            .collect();
        out.sort_by(|p, q| p.partial_cmp(q).unwrap());
        out
    }

    fn built(rows: &[&str]) -> Topology {
        let mut topo = Topology::default();
        topo.build(&skeleton(rows), &THIN_WALLS);
        topo
    }

    fn near(p: (f32, f32, usize), x: f32, y: f32, tol: f32) -> bool {
        (p.0 - x).hypot(p.1 - y) <= tol
    }

    #[test]
    fn a_y_is_one_junction_of_three_walls() {
        let topo = built(&[
            "#.........#", //
            ".#.......#.", //
            "..#.....#..", //
            "...#...#...", //
            "....#.#....", //
            ".....#.....", //
            ".....#.....", //
            ".....#.....", //
            ".....#.....", //
            ".....#.....", //
            ".....#.....", //
            ".....#.....", //
            ".....#.....", //
        ]);
        let walls = walls(&topo);
        assert_eq!(walls.len(), 3, "{walls:?}");
        // Every wall runs from a free end to the one junction, which sits where the arms meet
        // (pixel (5, 5) of the drawing is (6, 6) in the framed image).
        for [p, q] in &walls {
            let (end, junction) = if p.2 == 1 { (p, q) } else { (q, p) };
            assert_eq!((end.2, junction.2), (1, 3), "{walls:?}");
            assert!(near(*junction, 6.0, 6.0, 1.0), "{junction:?}");
        }
        let ends: Vec<_> = walls
            .iter()
            .map(|[p, q]| if p.2 == 1 { *p } else { *q })
            .collect();
        for (x, y) in [(1.0, 1.0), (11.0, 1.0), (6.0, 13.0)] {
            assert!(
                ends.iter().any(|&e| near(e, x, y, 1.0)),
                "no end at ({x}, {y}): {ends:?}"
            );
        }
    }

    #[test]
    fn a_short_spur_is_pruned_and_a_long_stem_is_a_wall() {
        // A stem of two pixels is shorter than the spur length: the T is one straight wall.
        let spur = built(&[
            "##################", //
            ".........#........", //
            ".........#........", //
        ]);
        let walls_spur = walls(&spur);
        assert_eq!(walls_spur.len(), 1, "{walls_spur:?}");
        let [a, b] = walls_spur[0];
        assert!(
            near(a, 1.0, 1.0, 0.5) && near(b, 18.0, 1.0, 0.5),
            "{a:?} {b:?}"
        );
        assert_eq!((a.2, b.2), (1, 1));
        // A stem of eight pixels is a wall: three walls at a junction of degree three.
        let stem = built(&[
            "##################", //
            ".........#........", //
            ".........#........", //
            ".........#........", //
            ".........#........", //
            ".........#........", //
            ".........#........", //
            ".........#........", //
            ".........#........", //
        ]);
        let walls_stem = walls(&stem);
        assert_eq!(walls_stem.len(), 3, "{walls_stem:?}");
        let junctions: Vec<_> = walls_stem.iter().flatten().filter(|p| p.2 == 3).collect();
        assert_eq!(junctions.len(), 3, "one junction shared by the three walls");
        assert!(near(*junctions[0], 10.0, 1.5, 1.0), "{junctions:?}");
    }

    #[test]
    fn an_l_corner_splits_into_two_walls() {
        let topo = built(&[
            ".##############", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
            "#..............", //
        ]);
        let walls = walls(&topo);
        assert_eq!(walls.len(), 2, "{walls:?}");
        // The corner is a node of degree two where both walls end; the far ends are free.
        let corners: Vec<_> = walls.iter().flatten().filter(|p| p.2 == 2).collect();
        assert_eq!(corners.len(), 2, "{walls:?}");
        assert!(near(*corners[0], 1.5, 1.5, 1.0), "{corners:?}");
        let ends: Vec<_> = walls.iter().flatten().filter(|p| p.2 == 1).collect();
        assert!(ends.iter().any(|e| near(**e, 15.0, 1.0, 0.5)), "{ends:?}");
        assert!(ends.iter().any(|e| near(**e, 1.0, 11.0, 0.5)), "{ends:?}");
    }

    #[test]
    fn a_short_gap_is_bridged_and_a_long_one_is_not() {
        // Three missing pixels (ends four apart, within the gap length): one wall.
        let short = walls(&built(&["#############...#############"]));
        assert_eq!(short.len(), 1, "{short:?}");
        let [a, b] = short[0];
        assert!(
            near(a, 1.0, 1.0, 0.5) && near(b, 29.0, 1.0, 0.5),
            "{a:?} {b:?}"
        );
        // Eight missing pixels: two walls with free ends facing each other.
        let long = walls(&built(&["#############........#############"]));
        assert_eq!(long.len(), 2, "{long:?}");
        assert!(long.iter().flatten().all(|p| p.2 == 1), "{long:?}");
    }

    #[test]
    fn trace_ordered_patterns_list_the_set_neighbours_in_trace_order() {
        for (around, &ordered) in TRACE_ORDERED.iter().enumerate() {
            let mut listed = Vec::new();
            let mut bits = ordered;
            while bits != 0 {
                listed.push(TRACE_ORDER[bits.trailing_zeros() as usize]);
                bits &= bits - 1;
            }
            let want: Vec<usize> = [0, 2, 4, 6, 1, 3, 5, 7]
                .into_iter()
                .filter(|&k| (around >> k) & 1 == 1)
                .collect();
            assert_eq!(listed, want, "pattern {around:08b}");
        }
    }

    #[test]
    fn packed_patterns_and_chain_masks_match_pixel_lookups() {
        // Random pixels on a frame-cleared 200×6 image, so words edges are crossed.
        let (w, h) = (200u32, 6u32);
        let mut img = BitImage::new(w, h);
        let mut state = 99u32;
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                img.set(x, y, (state >> 16).is_multiple_of(3));
            }
        }
        let wpr = img.words_per_row();
        let offs = neighbour_offsets(wpr * 64);
        let words = img.words();
        for y in 1..h as usize - 1 {
            for x in 1..w as usize - 1 {
                let p = y * wpr * 64 + x;
                let mut want = 0u8;
                for (k, &o) in offs.iter().enumerate() {
                    want |= (is_set(words, (p as isize + o) as usize) as u8) << k;
                }
                assert_eq!(pattern(words, &offs, p), want, "({x},{y})");
                let rows = |r: usize| &words[r * wpr..(r + 1) * wpr];
                let two = two_neighbours(rows(y - 1), rows(y), rows(y + 1), x / 64);
                let centre = img.get(x as u32, y as u32);
                assert_eq!((two >> (x % 64)) & 1 == 1, centre && want.count_ones() == 2);
            }
        }
    }
}
