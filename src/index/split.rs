//! The centre-split kd build shared by [`super::KdTree`] and [`super::HashTree`].
//!
//! # What it builds
//!
//! * The **root box** is the bounding box of the sphere centres.
//! * Level `l` of the tree splits every cell of level `l` through its centre along one
//!   axis: the longest axis of the level's cell (ties go to the lowest axis index, x before
//!   y before z). Because the root box is halved geometrically and every cell of a level
//!   is split along the same axis, all cells of one level are congruent and form a regular
//!   grid (`Grid`): the cell of level `l` holding a point is found by integer arithmetic,
//!   which is what lets the hash tables of the hashtree address kd cells directly.
//! * A centre is placed by one **quantiser** per axis (`Grid::quant`): the integer
//!   coordinate of the finest cell holding it, `floor((x - lo) * 2^bits / extent)`
//!   clamped to the grid. The cell of level `l` is a right shift of that integer, so the
//!   levels nest exactly (no rounding can put a point in a child that is not inside its
//!   parent). The per-sphere **code** interleaves the bits of the three quantised
//!   coordinates in split order (most significant = level 0); sorting spheres by
//!   `(code, original index)` puts them in tree order and every node is a contiguous range.
//! * A node is a **leaf** when it holds at most `max_leaf` spheres, when it is at
//!   `max_depth`, or when all its codes are equal (its centres fall in one finest cell, so
//!   no split can separate them). Otherwise it splits at the first level where its codes
//!   differ: levels where all its spheres fall on one side are not stored (a *chain*: the
//!   node records the level its chain starts at and the level it splits at), so every
//!   stored internal node has two non-empty children. Children are stored next to each
//!   other.
//!
//! # Bounds on degenerate input
//!
//! Depth is at most `min(max_depth, 48)` levels (48 keeps every quantised coordinate and
//! code exact in `u64` / `f64`; a larger `max_depth` is treated as 48). An axis along which
//! all centres are equal is never split, so planes and lines build 2-D and 1-D trees; all
//! centres equal builds a single leaf. Since every stored internal node has two non-empty
//! children, there are at most `2 * leaves - 1 <= 2n - 1` nodes whatever the input:
//! memory is `O(n)` (4 bytes of order per sphere and 16 bytes per node, plus 12 bytes per
//! sphere of codes while building).
//!
//! # Determinism and cost
//!
//! Codes are computed in parallel, sorted with `(code, index)` as a total order, and the
//! nodes are built one generation at a time in parallel with the children appended in
//! the order of their parents, so the tree is the same for any thread count.
//! Build time is `O(n log n)` (the sort) plus `O(n * depth)` for the codes.

use super::Sphere;
use crate::math::Vec3;
use rayon::prelude::*;

/// Largest supported number of levels.
pub(crate) const MAX_LEVELS: u32 = 48;

/// Relative inflation of every radius in the bounds used for pruning and for cell
/// references (`2^-20`, far above the `4.1 * 2^-24` the rounding analysis needs).
pub(crate) const RADIUS_INFLATE: f64 = 1.0 + 1.0 / (1u64 << 20) as f64;

/// Absolute margin added to every sphere's bounds, as a fraction of the scene scale
/// (`2^-14`); see [`Grid::margin`].
pub(crate) const MARGIN_FRACTION: f64 = 1.0 / (1u64 << 14) as f64;

/// Sentinel for "no child".
pub(crate) const NONE: u32 = u32::MAX;

/// The regular grids of all levels: per-axis quantiser and the split order.
#[derive(Clone, Debug)]
pub(crate) struct Grid {
    /// Lower corner of the root box (centre bounds).
    pub lo: [f64; 3],
    /// Extent of the root box per axis (`>= 0`).
    pub ext: [f64; 3],
    /// `2^bits / ext` per axis (0 for an axis that is never split).
    pub scale: [f64; 3],
    /// Number of splits of each axis over all levels (bits of the quantised coordinate).
    pub bits: [u32; 3],
    /// Number of levels (`<= MAX_LEVELS`).
    pub depth: u32,
    /// Axis split at level `l`, for `l < depth`.
    pub axis: Vec<u8>,
    /// Splits of each axis made by the levels above level `l`, for `l <= depth`.
    pub splits: Vec<[u32; 3]>,
    /// Absolute margin (world units) added to every sphere's bounds: `2^-14` of the scene
    /// scale (diameter of the centre box plus twice the largest radius), plus the smallest
    /// positive `f32` so that it is never zero.
    pub margin: f64,
    /// Scene scale: diameter of the centre box plus twice the largest radius.
    pub scale_len: f64,
}

impl Grid {
    /// The grid of a root box `[lo, hi]` with at most `max_depth` levels.
    pub fn new(lo: Vec3, hi: Vec3, r_max: f32, max_depth: u32) -> Self {
        let lo64 = [lo.x as f64, lo.y as f64, lo.z as f64];
        let hi64 = [hi.x as f64, hi.y as f64, hi.z as f64];
        let ext = [
            (hi64[0] - lo64[0]).max(0.0),
            (hi64[1] - lo64[1]).max(0.0),
            (hi64[2] - lo64[2]).max(0.0),
        ];
        let mut cur = ext;
        let mut splits = [0u32; 3];
        let mut axis = Vec::new();
        let mut all = vec![splits];
        for _ in 0..max_depth.min(MAX_LEVELS) {
            // longest axis of this level's cell, ties to the lowest index
            let mut a = 0;
            for b in 1..3 {
                if cur[b] > cur[a] {
                    a = b;
                }
            }
            if cur[a] <= 0.0 {
                break;
            }
            axis.push(a as u8);
            splits[a] += 1;
            cur[a] *= 0.5;
            all.push(splits);
        }
        let bits = splits;
        let scale = std::array::from_fn(|a| {
            if bits[a] > 0 {
                (1u64 << bits[a]) as f64 / ext[a]
            } else {
                0.0
            }
        });
        let diam = (ext[0] * ext[0] + ext[1] * ext[1] + ext[2] * ext[2]).sqrt();
        let scale_len = diam + 2.0 * r_max as f64;
        Self {
            lo: lo64,
            ext,
            scale,
            bits,
            depth: axis.len() as u32,
            axis,
            splits: all,
            margin: MARGIN_FRACTION * scale_len + f32::MIN_POSITIVE as f64,
            scale_len,
        }
    }

    /// Quantised coordinate of `x` on axis `a` at the finest level, clamped to the grid
    /// (cells at the border extend to infinity). Monotone non-decreasing in `x`.
    #[inline(always)]
    pub fn quant(&self, a: usize, x: f64) -> u64 {
        let v = ((x - self.lo[a]) * self.scale[a]).floor();
        let max = (1u64 << self.bits[a]) - 1;
        if v >= 0.0 {
            // `as` saturates; the min keeps the top border cell closed
            (v as u64).min(max)
        } else {
            0
        }
    }

    /// Right shift turning a finest coordinate of axis `a` into one of level `level`.
    #[cfg(test)]
    #[inline(always)]
    pub fn shift(&self, a: usize, level: u32) -> u32 {
        self.bits[a] - self.splits[level as usize][a]
    }

    /// Cell edge of level `level` along axis `a` (world units).
    #[cfg(test)]
    #[inline]
    pub fn width(&self, a: usize, level: u32) -> f64 {
        self.ext[a] / (1u64 << self.splits[level as usize][a]) as f64
    }

    /// The interleaved code of a centre (bit `depth - 1 - l` holds level `l`'s side).
    pub fn code(&self, c: Vec3) -> u64 {
        let q = [
            self.quant(0, c.x as f64),
            self.quant(1, c.y as f64),
            self.quant(2, c.z as f64),
        ];
        let mut code = 0u64;
        for l in 0..self.depth as usize {
            let a = self.axis[l] as usize;
            let j = self.splits[l][a];
            let bit = (q[a] >> (self.bits[a] - 1 - j)) & 1;
            code |= bit << (self.depth as usize - 1 - l);
        }
        code
    }

    /// Bounds of a sphere as used for pruning and cell references: the box of the ball of
    /// radius `r * (1 + 2^-20) + margin`, in `f64`.
    #[inline(always)]
    pub fn ball_box(&self, c: Vec3, r: f32) -> ([f64; 3], [f64; 3]) {
        let e = r as f64 * RADIUS_INFLATE + self.margin;
        (
            [c.x as f64 - e, c.y as f64 - e, c.z as f64 - e],
            [c.x as f64 + e, c.y as f64 + e, c.z as f64 + e],
        )
    }
}

/// One stored node: a contiguous range of spheres in tree order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct SplitNode {
    /// First sphere (tree order).
    pub start: u32,
    /// Number of spheres (`>= 1`, except for the root of an empty set).
    pub count: u32,
    /// Level of the cell where the node's chain starts (its parent split at `chain - 1`).
    pub chain: u8,
    /// Leaf: its level. Internal: the level it splits at (its cell on that level holds all
    /// its spheres; the children are cells of level `level + 1`).
    pub level: u8,
    /// Index of the first child (the second is next to it), or [`NONE`] for a leaf.
    pub child: u32,
}

impl SplitNode {
    /// True for a leaf.
    #[inline]
    pub fn is_leaf(&self) -> bool {
        self.child == NONE
    }
}

/// The centre-split tree over a sphere set.
#[derive(Clone, Debug)]
pub(crate) struct SplitTree {
    /// The level grids.
    pub grid: Grid,
    /// Original index of the sphere at each tree position.
    pub order: Vec<u32>,
    /// Nodes, one generation after the other, children adjacent; root at 0.
    pub nodes: Vec<SplitNode>,
    /// Number of leaves on each level (`depth + 1` entries).
    pub leaves_per_level: Vec<u32>,
}

/// Leaves of more than this many spheres split their work across threads.
const PAR_MIN: usize = 4096;

impl SplitTree {
    /// Builds the tree. `spheres` must be validated (finite, radii `>= 0`).
    pub fn build(spheres: &[Sphere], max_leaf: usize, max_depth: u32) -> Self {
        let (grid, codes, order) = Self::sorted_codes(spheres, max_depth);
        Self::from_codes(grid, &codes, order, max_leaf)
    }

    /// The build's first step, the longer one (a parallel sort): the grid and the
    /// spheres' codes in tree order with their original indices. A caller that may be
    /// stopped (the density radii of a photon map) checks its flag between the steps.
    pub fn sorted_codes(spheres: &[Sphere], max_depth: u32) -> (Grid, Vec<u64>, Vec<u32>) {
        let n = spheres.len();
        let (lo, hi, r_max) = spheres
            .par_iter()
            .fold(
                || {
                    (
                        Vec3::splat(f32::INFINITY),
                        Vec3::splat(f32::NEG_INFINITY),
                        0.0f32,
                    )
                },
                |(lo, hi, r), s| (lo.min(s.center), hi.max(s.center), r.max(s.radius)),
            )
            .reduce(
                || {
                    (
                        Vec3::splat(f32::INFINITY),
                        Vec3::splat(f32::NEG_INFINITY),
                        0.0f32,
                    )
                },
                |a, b| (a.0.min(b.0), a.1.max(b.1), a.2.max(b.2)),
            );
        let (lo, hi) = if n == 0 {
            (Vec3::ZERO, Vec3::ZERO)
        } else {
            (lo, hi)
        };
        let grid = Grid::new(lo, hi, r_max, max_depth);

        // codes, sorted with the original index as tie-break: a total order
        let mut keyed: Vec<(u64, u32)> = spheres
            .par_iter()
            .enumerate()
            .map(|(i, s)| (grid.code(s.center), i as u32))
            .collect();
        keyed.par_sort_unstable();
        let (codes, order): (Vec<u64>, Vec<u32>) = keyed.into_par_iter().unzip();
        (grid, codes, order)
    }

    /// The build's second step: the nodes over sorted codes.
    pub fn from_codes(grid: Grid, codes: &[u64], order: Vec<u32>, max_leaf: usize) -> Self {
        let nodes = build_nodes(codes, grid.depth, max_leaf.max(1));
        let mut leaves_per_level = vec![0u32; grid.depth as usize + 1];
        for nd in &nodes {
            if nd.is_leaf() && nd.count > 0 {
                leaves_per_level[nd.level as usize] += 1;
            }
        }
        Self {
            grid,
            order,
            nodes,
            leaves_per_level,
        }
    }

    /// Deepest level holding a leaf.
    pub fn max_leaf_level(&self) -> u32 {
        self.leaves_per_level
            .iter()
            .rposition(|&c| c > 0)
            .unwrap_or(0) as u32
    }
}

/// Decides one node: a leaf, or the level it splits at and the first index of its
/// second child.
fn split_node(
    codes: &[u64],
    start: usize,
    end: usize,
    chain: u32,
    depth: u32,
    max_leaf: usize,
) -> Option<(u32, usize)> {
    let count = end - start;
    if count <= max_leaf || chain >= depth {
        return None;
    }
    let diff = codes[start] ^ codes[end - 1];
    if diff == 0 {
        return None;
    }
    // codes share the bits of levels < chain; the first differing bit is the split level
    let level = diff.leading_zeros() - (64 - depth);
    debug_assert!(level >= chain && level < depth);
    let bit = depth - 1 - level;
    let mid = start + codes[start..end].partition_point(|c| (c >> bit) & 1 == 0);
    debug_assert!(mid > start && mid < end);
    Some((level, mid))
}

/// Builds the nodes one generation at a time (parallel within a generation).
fn build_nodes(codes: &[u64], depth: u32, max_leaf: usize) -> Vec<SplitNode> {
    let n = codes.len();
    let mut nodes: Vec<SplitNode> = Vec::new();
    // (start, count, chain) of the current generation
    let mut generation: Vec<(u32, u32, u32)> = vec![(0, n as u32, 0)];
    while !generation.is_empty() {
        let decide = |&(s, c, ch): &(u32, u32, u32)| {
            split_node(codes, s as usize, (s + c) as usize, ch, depth, max_leaf)
        };
        let decisions: Vec<Option<(u32, usize)>> = if generation.len() * max_leaf >= PAR_MIN {
            generation.par_iter().map(decide).collect()
        } else {
            generation.iter().map(decide).collect()
        };
        let base = nodes.len() + generation.len();
        let mut next = Vec::new();
        for (&(s, c, ch), dec) in generation.iter().zip(&decisions) {
            match *dec {
                None => nodes.push(SplitNode {
                    start: s,
                    count: c,
                    chain: ch as u8,
                    level: ch as u8,
                    child: NONE,
                }),
                Some((level, mid)) => {
                    nodes.push(SplitNode {
                        start: s,
                        count: c,
                        chain: ch as u8,
                        level: level as u8,
                        child: (base + next.len()) as u32,
                    });
                    let mid = mid as u32;
                    next.push((s, mid - s, level + 1));
                    next.push((mid, s + c - mid, level + 1));
                }
            }
        }
        generation = next;
    }
    nodes
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::Dataset;

    fn check_invariants(t: &SplitTree, spheres: &[Sphere], max_leaf: usize) {
        let g = &t.grid;
        let codes: Vec<u64> = t
            .order
            .iter()
            .map(|&i| g.code(spheres[i as usize].center))
            .collect();
        // order is a permutation
        let mut seen = vec![false; spheres.len()];
        for &i in &t.order {
            assert!(!seen[i as usize]);
            seen[i as usize] = true;
        }
        assert!(codes.windows(2).all(|w| w[0] <= w[1]));
        // every node: children partition it, split by the level's bit; leaves obey max_leaf
        let mut leaf_total = 0u64;
        for nd in &t.nodes {
            let r = nd.start as usize..(nd.start + nd.count) as usize;
            if nd.is_leaf() {
                leaf_total += nd.count as u64;
                let c = &codes[r.clone()];
                assert!(
                    nd.count as usize <= max_leaf
                        || nd.level as u32 >= g.depth
                        || c.first() == c.last()
                );
                continue;
            }
            let (a, b) = (t.nodes[nd.child as usize], t.nodes[nd.child as usize + 1]);
            assert_eq!(a.start, nd.start);
            assert_eq!(a.start + a.count, b.start);
            assert_eq!(b.start + b.count, nd.start + nd.count);
            assert!(a.count > 0 && b.count > 0);
            assert_eq!(a.chain, nd.level + 1);
            assert_eq!(b.chain, nd.level + 1);
            assert!(nd.level >= nd.chain);
            let bit = g.depth - 1 - nd.level as u32;
            for i in r {
                let side = (codes[i] >> bit) & 1;
                assert_eq!(side == 1, i >= b.start as usize);
            }
        }
        assert_eq!(leaf_total, spheres.len() as u64);
        assert!(t.nodes.len() <= 2 * spheres.len().max(1));
        let leaves = t.nodes.iter().filter(|n| n.is_leaf()).count();
        assert_eq!(t.leaves_per_level.iter().sum::<u32>() as usize, leaves);
    }

    #[test]
    fn split_invariants_on_datasets() {
        for d in Dataset::ALL {
            let s = d.generate(5000, 3);
            for leaf in [1, 8, 33] {
                let t = SplitTree::build(&s, leaf, 40);
                check_invariants(&t, &s, leaf);
            }
        }
    }

    #[test]
    fn levels_are_regular_grids() {
        // The cell of a centre on level l is the prefix of its quantised coordinates; the
        // split plane of a node is the centre of its cell.
        let s = Dataset::Uniform.generate(3000, 1);
        let t = SplitTree::build(&s, 4, 40);
        let g = &t.grid;
        for nd in t.nodes.iter().filter(|n| !n.is_leaf()) {
            let l = nd.level as u32;
            let a = g.axis[l as usize] as usize;
            let first = s[t.order[nd.start as usize] as usize].center;
            let cell = g.quant(a, first[a] as f64) >> g.shift(a, l);
            let w = g.width(a, l);
            let plane = g.lo[a] + (cell as f64 + 0.5) * w;
            for i in nd.start..nd.start + nd.count {
                let c = s[t.order[i as usize] as usize].center[a] as f64;
                assert_eq!(g.quant(a, c) >> g.shift(a, l), cell);
                let right = (g.quant(a, c) >> (g.shift(a, l) - 1)) & 1 == 1;
                // the sphere's side agrees with the plane through the cell centre
                if (c - plane).abs() > 1e-9 {
                    assert_eq!(right, c > plane);
                }
            }
        }
        // congruent cells: each level's split axis is the longest one of its cell
        for l in 0..g.depth as usize {
            let w: [f64; 3] = std::array::from_fn(|a| g.width(a, l as u32));
            let a = g.axis[l] as usize;
            assert!(w.iter().all(|&x| x <= w[a]));
        }
    }

    #[test]
    fn degenerate_depth_and_memory_bounded() {
        // all equal: one leaf
        let s = vec![Sphere::new(Vec3::splat(0.25), 0.1); 1_000_000];
        let t = SplitTree::build(&s, 8, 40);
        assert_eq!(t.nodes.len(), 1);
        assert_eq!(t.grid.depth, 0);
        // two distinct points, many copies: one split, two leaves
        let mut s2 = vec![Sphere::new(Vec3::ZERO, 0.1); 5000];
        s2.extend(vec![Sphere::new(Vec3::ONE, 0.1); 5000]);
        let t = SplitTree::build(&s2, 8, 40);
        assert_eq!(t.nodes.len(), 3);
        // a line: only x is split; depth bounded by max_depth
        let s3: Vec<Sphere> = (0..20_000)
            .map(|i| Sphere::new(Vec3::new(i as f32 * 1e-3, 2.0, 2.0), 0.01))
            .collect();
        let t = SplitTree::build(&s3, 1, 12);
        assert!(t.grid.bits[1] == 0 && t.grid.bits[2] == 0);
        assert!(t.max_leaf_level() <= 12);
        check_invariants(&t, &s3, 1);
        // huge max_depth is capped
        let t = SplitTree::build(&s3, 1, 1000);
        assert!(t.grid.depth <= MAX_LEVELS);
        check_invariants(&t, &s3, 1);
        // empty
        let t = SplitTree::build(&[], 8, 40);
        assert_eq!(t.nodes.len(), 1);
        assert_eq!(t.nodes[0].count, 0);
    }

    #[test]
    fn same_tree_for_any_thread_count() {
        let s = Dataset::Clustered.generate(60_000, 2);
        let run = |k| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(k)
                .build()
                .unwrap()
                .install(|| {
                    let t = SplitTree::build(&s, 8, 40);
                    (t.order, t.nodes)
                })
        };
        assert_eq!(run(1), run(2));
    }
}
