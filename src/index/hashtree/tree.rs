//! The block tree: an 8-ary tree over the hashtree's blocks, walked by long segments.
//!
//! A flat level of cells cannot reject a region with one test: a whole segment reads every
//! reference of every cell it crosses (README, "The hashtree"). The tree can: a node holds
//! the ball bounds of up to 8 children (blocks, or nodes) in lanes, and one 8-wide slab
//! test decides which children the segment meets. Every block is a child of exactly one
//! node, so a block is reached at most once per query: no de-duplication is needed.
//!
//! * **Build**: from the top, by median splits of the blocks' box centres: a part of
//!   `n > 8` blocks is cut into `ceil(n / cap)` children of `cap` blocks each (the last
//!   one the rest), `cap` the largest power of 8 below `n`, by binary splits along the
//!   longest axis of the centres' box; a part of at most 8 blocks is a *bottom node*
//!   whose children are its blocks.
//! * **Layout**: nodes in breadth-first order, so the children of a node are consecutive
//!   (one `u32` per node names the first); the blocks are renumbered in the order of the
//!   bottom nodes (the caller permutes its blocks, see [`BlockTree::build`]), so a bottom
//!   node's blocks are consecutive too. A node is its 8 boxes in lanes, 192 bytes (three
//!   cache lines).
//! * **Walk**: level by level in groups: the met children of nodes are collected (without
//!   a branch per child), up to [`FRONT`] of them, then prefetched and tested together,
//!   which keeps several node loads in flight.
//!
//! Exactness: the children's boxes are the blocks' ball bounds (or unions of them), with
//! the margin of the kd-tree's, and the slab test is the kd-tree's ([`KdTree::slab`],
//! lane by lane), so the kd-tree's argument holds unchanged (module docs of
//! [`super::super::kdtree`]). Unused lanes hold the box `[+inf, +inf]`, which no segment
//! with a finite parameter interval meets.
//!
//! Memory: 196 bytes per node, one node per 8 blocks and a seventh more above them: about
//! 3.5 bytes per sphere at full blocks.

use super::query::prefetch_lines;
use crate::index::kdtree::{KdTree, Node, Slab};
use crate::index::{QueryCounter, vec_bytes};
use rayon::prelude::*;
use wide::f32x8;

/// Children per node.
pub(crate) const ARITY: usize = 8;

/// Tag of a bottom node's first child (its children are blocks).
const BOTTOM: u32 = 1 << 31;

/// Children a level of the walk collects before it descends.
const FRONT: usize = 64;

/// The ball bounds of up to eight children, in lanes.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct Node8 {
    pub lo: [[f32; ARITY]; 3],
    pub hi: [[f32; ARITY]; 3],
}

const EMPTY_NODE: Node8 = Node8 {
    lo: [[f32::INFINITY; ARITY]; 3],
    hi: [[f32::INFINITY; ARITY]; 3],
};

/// The tree (empty for no blocks); node 0 is the root.
#[derive(Clone, Debug, Default)]
pub(crate) struct BlockTree {
    pub nodes: Vec<Node8>,
    /// Per node, its first child: a node, or `BOTTOM | block` (lane `k` is child
    /// `first + k`).
    pub first: Vec<u32>,
    /// Levels of nodes.
    pub depth: u32,
}

/// The union of boxes `[lo; 3], [hi; 3]`.
fn union(bs: impl Iterator<Item = [f32; 6]>) -> [f32; 6] {
    let mut u = [
        f32::INFINITY,
        f32::INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
        f32::NEG_INFINITY,
    ];
    for b in bs {
        for a in 0..3 {
            u[a] = u[a].min(b[a]);
            u[a + 3] = u[a + 3].max(b[a + 3]);
        }
    }
    u
}

/// A part of the build: `ids[lo..hi]`, its box and its children (none: a bottom node).
struct Part {
    lo: usize,
    hi: usize,
    bb: [f32; 6],
    kids: Vec<Part>,
}

impl BlockTree {
    /// The tree over blocks with ball bounds `bounds`, and the blocks' new order: block
    /// `j` of the tree is block `order[j]` of `bounds` (the caller permutes its blocks
    /// so).
    pub fn build(bounds: &[[f32; 6]]) -> (Self, Vec<u32>) {
        if bounds.is_empty() {
            return (Self::default(), Vec::new());
        }
        let cent: Vec<[f32; 3]> = bounds
            .par_iter()
            .map(|b| std::array::from_fn(|a| 0.5 * b[a] + 0.5 * b[a + 3]))
            .collect();
        let mut ids: Vec<u32> = (0..bounds.len() as u32).collect();
        let root = split(&mut ids, &cent, bounds, 0);
        // breadth-first: the children of a node are given consecutive indices
        let mut nodes = vec![EMPTY_NODE];
        let mut first = vec![0u32];
        let mut order = Vec::with_capacity(bounds.len());
        let mut queue = std::collections::VecDeque::new();
        queue.push_back((&root, 0usize, 1u32));
        let mut depth = 0;
        while let Some((p, at, d)) = queue.pop_front() {
            depth = depth.max(d);
            let nd = &mut nodes[at];
            if p.kids.is_empty() {
                first[at] = BOTTOM | order.len() as u32;
                for (k, &b) in ids[p.lo..p.hi].iter().enumerate() {
                    set_lane(nd, k, &bounds[b as usize]);
                    order.push(b);
                }
            } else {
                let f = first.len();
                first[at] = f as u32;
                for (k, kid) in p.kids.iter().enumerate() {
                    set_lane(nd, k, &kid.bb);
                }
                for (k, kid) in p.kids.iter().enumerate() {
                    nodes.push(EMPTY_NODE);
                    first.push(0);
                    queue.push_back((kid, f + k, d + 1));
                }
            }
        }
        nodes.shrink_to_fit();
        first.shrink_to_fit();
        (
            Self {
                nodes,
                first,
                depth,
            },
            order,
        )
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        vec_bytes(&self.nodes) + vec_bytes(&self.first)
    }
}

fn set_lane(nd: &mut Node8, k: usize, bb: &[f32; 6]) {
    for a in 0..3 {
        nd.lo[a][k] = bb[a];
        nd.hi[a][k] = bb[a + 3];
    }
}

/// The part `ids` (at `base` of the whole list) and its children.
fn split(ids: &mut [u32], cent: &[[f32; 3]], bounds: &[[f32; 6]], base: usize) -> Part {
    let n = ids.len();
    if n <= ARITY {
        return Part {
            lo: base,
            hi: base + n,
            bb: union(ids.iter().map(|&b| bounds[b as usize])),
            kids: Vec::new(),
        };
    }
    let mut cap = ARITY;
    while cap * ARITY < n {
        cap *= ARITY;
    }
    let mut lens = Vec::with_capacity(ARITY);
    cut(ids, n.div_ceil(cap), cap, cent, &mut lens);
    let mut slices = Vec::with_capacity(lens.len());
    let mut rest: &mut [u32] = ids;
    let mut at = base;
    for &len in &lens {
        let (a, b) = rest.split_at_mut(len);
        slices.push((a, at));
        rest = b;
        at += len;
    }
    let kids: Vec<Part> = if n > 4096 {
        slices
            .into_par_iter()
            .map(|(sl, b)| split(sl, cent, bounds, b))
            .collect()
    } else {
        slices
            .into_iter()
            .map(|(sl, b)| split(sl, cent, bounds, b))
            .collect()
    };
    Part {
        lo: base,
        hi: base + n,
        bb: union(kids.iter().map(|k| k.bb)),
        kids,
    }
}

/// Cuts `ids` into `k` parts of `cap` (the last one the rest), appending their lengths.
fn cut(ids: &mut [u32], k: usize, cap: usize, cent: &[[f32; 3]], out: &mut Vec<usize>) {
    if k <= 1 {
        out.push(ids.len());
        return;
    }
    let kl = k.div_ceil(2);
    let left = kl * cap;
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in ids.iter() {
        for a in 0..3 {
            lo[a] = lo[a].min(cent[i as usize][a]);
            hi[a] = hi[a].max(cent[i as usize][a]);
        }
    }
    let mut ax = 0;
    for a in 1..3 {
        if hi[a] - lo[a] > hi[ax] - lo[ax] {
            ax = a;
        }
    }
    // ties by block: the same tree for any thread count and sort
    ids.select_nth_unstable_by(left, |&x, &y| {
        cent[x as usize][ax]
            .total_cmp(&cent[y as usize][ax])
            .then(x.cmp(&y))
    });
    let (l, r) = ids.split_at_mut(left);
    cut(l, kl, cap, cent, out);
    cut(r, k - kl, cap, cent, out);
}

/// Per-query terms of the 8-lane slab test of one segment against a node's 8 boxes.
pub(crate) struct TreeSlab {
    o: [f32x8; 3],
    inv: [f32x8; 3],
    t0: f32x8,
    t1: f32x8,
    s: Slab,
    t: (f32, f32),
}

impl TreeSlab {
    /// The terms of `s` over `[t0, t1]` (finite; the near path: no pad).
    pub fn new(s: Slab, t0: f32, t1: f32) -> Self {
        Self {
            o: s.o.map(f32x8::splat),
            inv: s.inv.map(f32x8::splat),
            t0: f32x8::splat(t0),
            t1: f32x8::splat(t1),
            s,
            t: (t0, t1),
        }
    }

    /// Lanes of `nd` whose box the segment meets: per lane the IEEE operations of
    /// [`KdTree::slab`] (`fast_min` / `fast_max` are its compare-and-select), 8-wide or
    /// one lane at a time.
    #[inline(always)]
    pub fn meets<const SIMD: bool>(&self, nd: &Node8) -> u32 {
        if SIMD {
            let mut lo = self.t0;
            let mut hi = self.t1;
            for a in 0..3 {
                let ta = (f32x8::from(nd.lo[a]) - self.o[a]) * self.inv[a];
                let tb = (f32x8::from(nd.hi[a]) - self.o[a]) * self.inv[a];
                lo = lo.fast_max(ta.fast_min(tb));
                hi = hi.fast_min(ta.fast_max(tb));
            }
            return lo.simd_le(hi).to_bitmask();
        }
        let mut m = 0;
        for k in 0..ARITY {
            let n = Node {
                min: std::array::from_fn(|a| nd.lo[a][k]),
                a: 0,
                max: std::array::from_fn(|a| nd.hi[a][k]),
                b: 0,
            };
            let (lo, hi) = KdTree::slab::<false>(&n, &self.s, self.t.0, self.t.1);
            if lo <= hi {
                m |= 1 << k;
            }
        }
        m
    }
}

/// Met blocks collected before they are handed on.
const LEAVES: usize = 32;

/// The walk's two buffers: nodes of the next level and met blocks.
struct Found {
    blocks: [u32; LEAVES + ARITY],
    n: usize,
}

impl BlockTree {
    /// Calls `leaves(blocks)` with the blocks whose bounds the segment of `ts` meets, in
    /// runs of up to [`LEAVES`] and a fixed order (see the module docs); every node
    /// entered is counted as one visit.
    #[inline(always)]
    pub fn walk<const SIMD: bool, C: QueryCounter>(
        &self,
        ts: &TreeSlab,
        counter: &mut C,
        mut leaves: impl FnMut(&[u32], &mut C),
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let mut found = Found {
            blocks: [0; LEAVES + ARITY],
            n: 0,
        };
        self.descend::<SIMD, C, _>(&[0], ts, counter, &mut found, &mut leaves);
        if found.n > 0 {
            leaves(&found.blocks[..found.n], counter);
        }
    }

    /// Tests `nodes` and goes on with the children they meet.
    fn descend<const SIMD: bool, C: QueryCounter, L: FnMut(&[u32], &mut C)>(
        &self,
        nodes: &[u32],
        ts: &TreeSlab,
        counter: &mut C,
        found: &mut Found,
        leaves: &mut L,
    ) {
        for &j in nodes {
            prefetch_lines(&self.nodes[j as usize], 3);
        }
        counter.visit(nodes.len() as u32);
        let mut front = [0u32; FRONT + ARITY];
        let mut n = 0usize;
        for &j in nodes {
            let nd = &self.nodes[j as usize];
            let f = self.first[j as usize];
            let m = ts.meets::<SIMD>(nd);
            // the met children, without a branch per child: blocks or nodes
            let (buf, at) = if f & BOTTOM != 0 {
                (&mut found.blocks[..], &mut found.n)
            } else {
                (&mut front[..], &mut n)
            };
            let c0 = f & !BOTTOM;
            for k in 0..ARITY {
                buf[*at] = c0 + k as u32;
                *at += ((m >> k) & 1) as usize;
            }
            if found.n >= LEAVES {
                leaves(&found.blocks[..found.n], counter);
                found.n = 0;
            }
            if n >= FRONT {
                self.descend::<SIMD, C, L>(&front[..n], ts, counter, found, leaves);
                n = 0;
            }
        }
        if n > 0 {
            self.descend::<SIMD, C, L>(&front[..n], ts, counter, found, leaves);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::index::NoCount;
    use crate::math::Vec3;
    use crate::sampling::{Rng, uniform_sphere};

    /// Random boxes: clustered centres, sizes over two orders of magnitude.
    fn boxes(n: usize, seed: u64) -> Vec<[f32; 6]> {
        let mut r = Rng::keyed(&[seed, 5]);
        (0..n)
            .map(|i| {
                let c = if i % 3 == 0 {
                    [r.uniform() * 10.0, r.uniform() * 10.0, r.uniform() * 10.0]
                } else {
                    [
                        3.0 + r.uniform(),
                        5.0 + 0.1 * r.uniform(),
                        r.uniform() * 10.0,
                    ]
                };
                let h = 0.005 + 0.5 * r.uniform() * r.uniform();
                [c[0] - h, c[1] - h, c[2] - h, c[0] + h, c[1] + h, c[2] + h]
            })
            .collect()
    }

    fn walked<const SIMD: bool>(t: &BlockTree, ts: &TreeSlab) -> Vec<u32> {
        let mut out = Vec::new();
        t.walk::<SIMD, _>(ts, &mut NoCount, |bs, _| out.extend_from_slice(bs));
        out
    }

    /// Every block is one bottom node's child, in the new order; every lane's box holds
    /// its children's boxes; the walk reports exactly the blocks whose box the kd-tree's
    /// slab test meets (brute force over all boxes), each once, SIMD = scalar.
    #[test]
    fn the_walk_finds_exactly_the_met_boxes() {
        for n in [1, 7, 8, 9, 64, 65, 1000, 5003] {
            let bs = boxes(n, n as u64);
            let (t, order) = BlockTree::build(&bs);
            let mut seen = order.clone();
            seen.sort_unstable();
            assert_eq!(seen, (0..n as u32).collect::<Vec<_>>(), "n = {n}");
            let new: Vec<[f32; 6]> = order.iter().map(|&b| bs[b as usize]).collect();
            // lane boxes: a bottom lane is its block's box, an inner lane the union
            // of its child's lanes
            let mut blocks_seen = 0;
            for (j, nd) in t.nodes.iter().enumerate() {
                let f = t.first[j];
                for k in 0..ARITY {
                    if nd.lo[0][k] == f32::INFINITY {
                        continue;
                    }
                    let lane: [f32; 6] = [
                        nd.lo[0][k],
                        nd.lo[1][k],
                        nd.lo[2][k],
                        nd.hi[0][k],
                        nd.hi[1][k],
                        nd.hi[2][k],
                    ];
                    let want = if f & BOTTOM != 0 {
                        blocks_seen += 1;
                        new[((f & !BOTTOM) + k as u32) as usize]
                    } else {
                        let c = &t.nodes[(f + k as u32) as usize];
                        union(
                            (0..ARITY)
                                .filter(|&l| c.lo[0][l] != f32::INFINITY)
                                .map(|l| {
                                    [
                                        c.lo[0][l], c.lo[1][l], c.lo[2][l], c.hi[0][l], c.hi[1][l],
                                        c.hi[2][l],
                                    ]
                                }),
                        )
                    };
                    assert_eq!(lane, want, "n = {n}, node {j}, lane {k}");
                }
            }
            assert_eq!(blocks_seen, n);
            let mut r = Rng::keyed(&[n as u64, 9]);
            let mut met = 0;
            for i in 0..400 {
                let o = Vec3::new(
                    r.uniform() * 14.0 - 2.0,
                    r.uniform() * 14.0 - 2.0,
                    r.uniform() * 14.0 - 2.0,
                );
                let mut d = uniform_sphere(r.uniform2());
                if i % 4 == 0 {
                    // axis-parallel: zero components, infinite reciprocals
                    d = [Vec3::X, Vec3::Y, Vec3::Z][i % 3] * if i % 8 == 0 { -1.0 } else { 1.0 };
                }
                let (t0, t1) = (-r.uniform() * 3.0, r.uniform() * 12.0);
                let s = Slab {
                    o: o.to_array(),
                    inv: [1.0 / d.x, 1.0 / d.y, 1.0 / d.z],
                    pad: [0.0; 3],
                };
                let want: Vec<u32> = (0..n as u32)
                    .filter(|&b| {
                        let bb = new[b as usize];
                        let nd = Node {
                            min: [bb[0], bb[1], bb[2]],
                            a: 0,
                            max: [bb[3], bb[4], bb[5]],
                            b: 0,
                        };
                        let (lo, hi) = KdTree::slab::<false>(&nd, &s, t0, t1);
                        lo <= hi
                    })
                    .collect();
                let ts = TreeSlab::new(
                    Slab {
                        o: s.o,
                        inv: s.inv,
                        pad: s.pad,
                    },
                    t0,
                    t1,
                );
                let a = walked::<true>(&t, &ts);
                assert_eq!(a, walked::<false>(&t, &ts), "n = {n}: SIMD and scalar");
                let mut got = a.clone();
                got.sort_unstable();
                assert_eq!(got, want, "n = {n}, segment {i}");
                met += want.len();
            }
            assert!(met > 0, "n = {n}: no segment met a box");
        }
    }

    #[test]
    fn empty_and_deep_trees() {
        let (t, order) = BlockTree::build(&[]);
        assert!(t.nodes.is_empty() && order.is_empty());
        let (t, _) = BlockTree::build(&boxes(100_000, 3));
        // 8^5 < 100 000 <= 8^6 blocks: six levels of nodes
        assert_eq!(t.depth, 6);
        assert_eq!(t.nodes.len(), t.first.len());
    }
}
