//! `kdtree`: the paper's baseline, a centre-split kd-tree with per-node sphere bounds.
//!
//! # Design
//!
//! * **Tree**: the centre-split tree of [`super::split`] (geometric halving along the
//!   longest axis of each level's cell, leaves of at most `max_leaf` spheres). Levels on
//!   which a node's spheres all fall on one side are not stored, so every internal node
//!   has two non-empty children.
//! * **Nodes**: 32 bytes each, in one `Vec`, 32-byte aligned: the node's *ball bounds*
//!   (the box of its spheres' balls, rounded outward to `f32`, each radius inflated by
//!   `2^-20` and a margin of `2^-14` of the scene scale, see below) and two `u32`s: for an
//!   internal node the index of its first child (the second child is next to it, so the
//!   pair shares one 64-byte line), for a leaf the range of its spheres. Nodes are in
//!   depth-first order with sibling pairs adjacent.
//! * **Leaf data**: columns `cx, cy, cz, radius_sq, index` permuted into tree order, so a
//!   leaf is a contiguous slice, tested 8 at a time with [`super::simd`] (or one at a time
//!   by the scalar path: same results).
//! * **Queries**: root-to-leaf traversal with a fixed-size stack array (no allocation):
//!   a child is visited when `p` lies in its ball bounds (`covering`) or when the segment
//!   meets them by the slab test (`crossing`; the segment is first clipped to the root
//!   bounds). Both children of a node are tested together, from the parent.
//! * **Neighbours** (crate-internal, for the density radii: [`super::density`]): over
//!   radius-0 spheres, `kth_nearest_sq` finds the `k`-th nearest centre within a bound,
//!   nearest child first, skipping a node whose bounds are farther than the current
//!   `k`-th distance.
//!
//! # Exactness
//!
//! Pruning is conservative: a point in a ball lies in its (inflated, outward-rounded) box,
//! so `covering` needs no margin. For `crossing`, the canonical test decides with rounded
//! arithmetic whose error is at most about `2 * 2^-24 * |c - o|` in position; the margin
//! covers that and the `f32` slab-test rounding for any origin within about 80 scene
//! diameters of the centre box (checked per query). A segment whose origin is farther
//! away is traversed with the slab intervals widened by a per-query pad computed from its
//! distance (exact, a little slower).
//!
//! # Complexity and memory
//!
//! Build `O(n log n)` (the split's sort). A query costs `O(depth + nodes whose bounds
//! contain the query + their spheres)`. Memory: 20 bytes per sphere (+ 7 padding
//! entries) and 32 bytes per node, with at most `2 * leaves - 1` nodes
//! (about `2n / max_leaf * 32` bytes at the default leaf size).

use super::blocks::{Blocks, W};
use super::geom::{CrossingHit, Segment};
use super::simd::Segment8;
use super::split::{NONE, SplitTree};
use super::{
    BuildOptions, IndexError, IndexStats, PACKET, PacketRay, QueryCounter, Sphere, SphereIndex,
    vec_bytes,
};
use crate::math::Vec3;
use rayon::prelude::*;
use std::time::Instant;
use wide::f32x8;

/// One node: ball bounds and either two children or a leaf range.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(32))]
pub(crate) struct Node {
    /// Lower corner of the ball bounds.
    pub min: [f32; 3],
    /// Internal: first child. Leaf: first block of its spheres.
    pub a: u32,
    /// Upper corner of the ball bounds.
    pub max: [f32; 3],
    /// Internal: 0. Leaf: number of spheres (`>= 1`).
    pub b: u32,
}

/// Traversal stack size: at most one pending sibling per stored level.
const STACK: usize = 64;

/// Largest `f32` not above `x`.
#[inline]
pub(crate) fn f32_down(x: f64) -> f32 {
    let v = x as f32;
    if v as f64 > x { v.next_down() } else { v }
}

/// Smallest `f32` not below `x`.
#[inline]
pub(crate) fn f32_up(x: f64) -> f32 {
    let v = x as f32;
    if (v as f64) < x { v.next_up() } else { v }
}

/// Checks the options every tree uses.
pub(crate) fn check_options(opts: &BuildOptions) -> Result<(), IndexError> {
    if opts.max_leaf == 0 || opts.max_leaf > u32::MAX as usize {
        return Err(IndexError::Option {
            option: "max_leaf",
            expected: "an integer in 1..=4294967295",
            found: opts.max_leaf.to_string(),
        });
    }
    Ok(())
}

/// Squared-distance-free scale of a query's rounding: distance from `o` to the centre box.
#[inline]
pub(crate) fn dist_to_box(o: Vec3, lo: [f64; 3], ext: [f64; 3]) -> f64 {
    let mut s = 0.0f64;
    for a in 0..3 {
        let x = o[a] as f64;
        let d = (lo[a] - x).max(x - (lo[a] + ext[a])).max(0.0);
        s += d * d;
    }
    s.sqrt()
}

/// Bound on the position error (world units) of the canonical segment test plus the
/// `f32` slab test for a segment from `o`: `6 * 2^-24 * (distance from o to the centre box
/// + scene scale)`. Pruning by bounds inflated by `margin` is exact while this is at most
/// `margin / 2`.
#[inline]
pub(crate) fn slab_error(o: Vec3, lo: [f64; 3], ext: [f64; 3], scale_len: f64) -> f64 {
    let u = f32::EPSILON as f64 * 0.5;
    6.0 * u * (dist_to_box(o, lo, ext) + scale_len)
}

/// The centre-split kd-tree with ball bounds (see the module docs).
#[derive(Clone, Debug)]
pub struct KdTree {
    nodes: Vec<Node>,
    blocks: Blocks,
    /// Centre box (for the per-query rounding bound).
    lo: [f64; 3],
    ext: [f64; 3],
    scale_len: f64,
    margin: f64,
    stats: IndexStats,
}

/// Per-query terms of the slab test.
pub(crate) struct Slab {
    pub o: [f32; 3],
    pub inv: [f32; 3],
    /// Widening of each axis' interval (parameter units); 0 on the fast path.
    pub pad: [f32; 3],
}

impl KdTree {
    /// Builds the tree.
    ///
    /// # Errors
    /// Non-finite or negative sphere data ([`super::validate`]), `max_leaf == 0`.
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        super::validate(spheres)?;
        check_options(opts)?;
        let t0 = Instant::now();
        let tree = SplitTree::build(spheres, opts.max_leaf, opts.max_depth);
        let mut kd = Self::from_split(spheres, &tree);
        kd.stats.build_time = t0.elapsed();
        Ok(kd)
    }

    /// The kd-tree over an already built split tree.
    pub(crate) fn from_split(spheres: &[Sphere], tree: &SplitTree) -> Self {
        let g = &tree.grid;
        let sn = &tree.nodes;
        let mut nodes = Vec::new();
        let n = spheres.len();
        if n > 0 {
            // ball bounds of every split node (leaves in parallel, internal bottom-up)
            let empty = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
            let union = |a: ([f64; 3], [f64; 3]), b: ([f64; 3], [f64; 3])| {
                (
                    std::array::from_fn(|k| a.0[k].min(b.0[k])),
                    std::array::from_fn(|k| a.1[k].max(b.1[k])),
                )
            };
            let mut bounds: Vec<([f64; 3], [f64; 3])> = sn
                .par_iter()
                .map(|nd| {
                    if !nd.is_leaf() {
                        return empty;
                    }
                    let mut b = empty;
                    for i in nd.start..nd.start + nd.count {
                        let s = spheres[tree.order[i as usize] as usize];
                        b = union(b, g.ball_box(s.center, s.radius));
                    }
                    b
                })
                .collect();
            for i in (0..sn.len()).rev() {
                if !sn[i].is_leaf() {
                    let c = sn[i].child as usize;
                    bounds[i] = union(bounds[c], bounds[c + 1]);
                }
            }
            let make = |i: usize| -> Node {
                let (lo, hi) = bounds[i];
                let nd = sn[i];
                let (a, b) = if nd.is_leaf() {
                    (nd.start, nd.count)
                } else {
                    (NONE, 0)
                };
                Node {
                    min: lo.map(f32_down),
                    a,
                    max: hi.map(f32_up),
                    b,
                }
            };
            // depth-first relayout, sibling pairs adjacent
            nodes.reserve_exact(sn.len());
            nodes.push(make(0));
            let mut stack = vec![(0usize, 0usize)]; // (split index, new index)
            while let Some((si, ni)) = stack.pop() {
                let nd = sn[si];
                if nd.is_leaf() {
                    continue;
                }
                let c = nodes.len();
                nodes[ni].a = c as u32;
                nodes.push(make(nd.child as usize));
                nodes.push(make(nd.child as usize + 1));
                // right pushed first so the left subtree is laid out first
                stack.push((nd.child as usize + 1, c + 1));
                stack.push((nd.child as usize, c));
            }
        }
        // leaf data: each leaf's spheres in whole blocks of 8, leaves in tree order (the
        // leaf ranges tile `order`, so a leaf's last block ends where the next one starts)
        let mut leaf_ids: Vec<usize> = (0..nodes.len()).filter(|&i| nodes[i].b > 0).collect();
        leaf_ids.sort_unstable_by_key(|&i| nodes[i].a);
        let mut starts: Vec<u32> = Vec::with_capacity(n / 4 + 2);
        for i in leaf_ids {
            let nd = &mut nodes[i];
            let first = starts.len() as u32;
            for j in (0..nd.b).step_by(W) {
                starts.push(nd.a + j);
            }
            nd.a = first;
        }
        starts.push(n as u32);
        let blocks = Blocks::gather(spheres, &tree.order, &starts);
        drop(starts);
        let leaves = nodes.iter().filter(|x| x.b > 0).count();
        let bytes = vec_bytes(&nodes) + blocks.bytes();
        let stats = IndexStats {
            spheres: n,
            bytes,
            build_time: Default::default(),
            depth: tree.max_leaf_level(),
            nodes: nodes.len(),
            details: vec![
                ("leaves", leaves.to_string()),
                ("levels", tree.grid.depth.to_string()),
                (
                    "mean leaf size",
                    format!("{:.2}", n as f64 / leaves.max(1) as f64),
                ),
                ("node bytes", std::mem::size_of::<Node>().to_string()),
                (
                    "lane occupancy",
                    format!("{:.2}", n as f64 / (blocks.blocks.len() * W).max(1) as f64),
                ),
            ],
        };
        Self {
            nodes,
            blocks,
            lo: g.lo,
            ext: g.ext,
            scale_len: g.scale_len,
            margin: g.margin,
            stats,
        }
    }

    #[inline(always)]
    pub(crate) fn contains(nd: &Node, p: Vec3) -> bool {
        nd.min[0] <= p.x
            && p.x <= nd.max[0]
            && nd.min[1] <= p.y
            && p.y <= nd.max[1]
            && nd.min[2] <= p.z
            && p.z <= nd.max[2]
    }

    /// Visits every leaf whose bounds contain `p`.
    #[inline(always)]
    fn point_walk<C: QueryCounter>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut leaf: impl FnMut(usize, usize, &mut C),
    ) {
        let nodes = &self.nodes[..];
        if nodes.is_empty() {
            return;
        }
        counter.visit(1);
        if !Self::contains(&nodes[0], p) {
            return;
        }
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut cur = 0usize;
        loop {
            let nd = &nodes[cur];
            if nd.b != 0 {
                leaf(nd.a as usize, nd.b as usize, counter);
            } else {
                let c = nd.a as usize;
                counter.visit(2);
                let in0 = Self::contains(&nodes[c], p);
                let in1 = Self::contains(&nodes[c + 1], p);
                if in0 {
                    if in1 && sp < STACK {
                        stack[sp] = (c + 1) as u32;
                        sp += 1;
                    }
                    cur = c;
                    continue;
                } else if in1 {
                    cur = c + 1;
                    continue;
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            cur = stack[sp] as usize;
        }
    }

    /// The squared distance (in `f32`, `dx^2 + dy^2 + dz^2` in that order) from `p` to
    /// its `k`-th nearest centre among those within squared distance `bound_sq`
    /// (inclusive), or `None` when fewer than `k` are (`k >= 1`). `heap` is the caller's
    /// scratch (cleared here). The density radii's neighbour search
    /// ([`super::density`]); exact: a node is skipped only when its bounds (which hold
    /// its centres) are farther than the current `k`-th distance, and rounding is
    /// monotone, so a box's rounded distance never exceeds that of a centre inside it.
    pub(crate) fn kth_nearest_sq(
        &self,
        p: Vec3,
        k: usize,
        bound_sq: f32,
        heap: &mut std::collections::BinaryHeap<u32>,
    ) -> Option<f32> {
        // squared distances are >= 0 (or +inf), whose bit patterns order as the values
        heap.clear();
        let nodes = &self.nodes[..];
        if nodes.is_empty() || k == 0 {
            return None;
        }
        let box_d2 = |nd: &Node| -> f32 {
            let mut s = 0.0f32;
            for a in 0..3 {
                let d = (nd.min[a] - p[a]).max(p[a] - nd.max[a]).max(0.0);
                s += d * d;
            }
            s
        };
        let px = f32x8::splat(p.x);
        let py = f32x8::splat(p.y);
        let pz = f32x8::splat(p.z);
        let mut worst = bound_sq;
        let mut stack = [(0u32, 0.0f32); STACK];
        let mut sp = 0usize;
        let mut cur = (0usize, box_d2(&nodes[0]));
        loop {
            let (i, d2) = cur;
            if d2 <= worst {
                let nd = &nodes[i];
                if nd.b != 0 {
                    let b0 = nd.a as usize;
                    for blk in &self.blocks.blocks[b0..b0 + (nd.b as usize).div_ceil(W)] {
                        let dx = f32x8::from(blk.cx) - px;
                        let dy = f32x8::from(blk.cy) - py;
                        let dz = f32x8::from(blk.cz) - pz;
                        let d = dx * dx + dy * dy + dz * dz;
                        // used lanes (r2 >= 0; padding holds -1) within the k-th distance
                        let mut m = (d.simd_le(f32x8::splat(worst))
                            & f32x8::from(blk.r2).simd_ge(f32x8::splat(0.0)))
                        .to_bitmask();
                        let d = d.to_array();
                        while m != 0 {
                            let l = m.trailing_zeros() as usize;
                            m &= m - 1;
                            let bits = d[l].to_bits();
                            if heap.len() < k {
                                heap.push(bits);
                            } else if bits < *heap.peek().unwrap_or(&u32::MAX) {
                                heap.pop();
                                heap.push(bits);
                            } else {
                                continue;
                            }
                            if heap.len() == k {
                                worst = worst.min(f32::from_bits(*heap.peek().unwrap_or(&0)));
                            }
                        }
                    }
                } else {
                    // nearer child first, the other pending
                    let c = nd.a as usize;
                    let (d0, d1) = (box_d2(&nodes[c]), box_d2(&nodes[c + 1]));
                    let (near, far) = if d0 <= d1 {
                        ((c, d0), (c + 1, d1))
                    } else {
                        ((c + 1, d1), (c, d0))
                    };
                    if far.1 <= worst && sp < STACK {
                        stack[sp] = (far.0 as u32, far.1);
                        sp += 1;
                    }
                    cur = near;
                    continue;
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            cur = (stack[sp].0 as usize, stack[sp].1);
        }
        (heap.len() == k).then(|| f32::from_bits(*heap.peek().unwrap_or(&0)))
    }

    /// The parameter interval of the segment inside `nd`'s bounds, within `[t0, t1]`.
    ///
    /// Uses compare-and-select minima (one instruction each); a NaN can only appear as
    /// `0 * inf` for a segment parallel to an axis whose origin lies exactly on a bounds
    /// plane, and the margin makes either answer safe there (no sphere inside the bounds
    /// can be hit by such a segment).
    #[inline(always)]
    pub(crate) fn slab<const FAR: bool>(nd: &Node, s: &Slab, t0: f32, t1: f32) -> (f32, f32) {
        #[inline(always)]
        fn min(a: f32, b: f32) -> f32 {
            if a < b { a } else { b }
        }
        #[inline(always)]
        fn max(a: f32, b: f32) -> f32 {
            if a > b { a } else { b }
        }
        let mut lo = t0;
        let mut hi = t1;
        for a in 0..3 {
            let ta = (nd.min[a] - s.o[a]) * s.inv[a];
            let tb = (nd.max[a] - s.o[a]) * s.inv[a];
            if FAR {
                lo = max(lo, min(ta, tb) - s.pad[a]);
                hi = min(hi, max(ta, tb) + s.pad[a]);
            } else {
                lo = max(lo, min(ta, tb));
                hi = min(hi, max(ta, tb));
            }
        }
        (lo, hi)
    }

    /// Visits every leaf whose bounds the segment meets.
    #[inline(always)]
    fn segment_walk<const FAR: bool, C: QueryCounter>(
        &self,
        s: &Slab,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        mut leaf: impl FnMut(usize, usize, &mut C),
    ) {
        let nodes = &self.nodes[..];
        counter.visit(1);
        let (t0, t1) = Self::slab::<FAR>(&nodes[0], s, t_min, t_max);
        let meets = t0 <= t1;
        if !meets {
            // also when a bound is NaN
            return;
        }
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut cur = 0usize;
        loop {
            let nd = &nodes[cur];
            if nd.b != 0 {
                leaf(nd.a as usize, nd.b as usize, counter);
            } else {
                let c = nd.a as usize;
                counter.visit(2);
                let (a0, a1) = Self::slab::<FAR>(&nodes[c], s, t0, t1);
                let (b0, b1) = Self::slab::<FAR>(&nodes[c + 1], s, t0, t1);
                let in0 = a0 <= a1;
                let in1 = b0 <= b1;
                if in0 {
                    if in1 && sp < STACK {
                        stack[sp] = (c + 1) as u32;
                        sp += 1;
                    }
                    cur = c;
                    continue;
                } else if in1 {
                    cur = c + 1;
                    continue;
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            cur = stack[sp] as usize;
        }
    }

    /// [`SphereIndex::covering_counted`] on the 8-wide (`SIMD = true`) or the scalar path;
    /// both report the same spheres in the same order.
    pub fn covering_with<const SIMD: bool, C: QueryCounter, F: FnMut(u32)>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut f: F,
    ) {
        if !p.is_finite() {
            return;
        }
        self.point_walk(p, counter, |b0, count, counter| {
            self.blocks.covering::<SIMD, C, F>(
                b0,
                count.div_ceil(W),
                count as u32,
                p,
                counter,
                &mut f,
            )
        });
    }

    /// [`SphereIndex::crossing_counted`] on the 8-wide (`SIMD = true`) or the scalar path;
    /// both report the same hits in the same order.
    pub fn crossing_with<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        mut f: F,
    ) {
        let Some(seg) = Segment::new(origin, dir, t_min, t_max) else {
            return;
        };
        if self.nodes.is_empty() {
            return;
        }
        let seg8 = Segment8::new(&seg);
        let mut leaf = |b0: usize, count: usize, counter: &mut C| {
            self.blocks.crossing::<SIMD, C, F>(
                b0,
                count.div_ceil(W),
                count as u32,
                &seg,
                &seg8,
                counter,
                &mut f,
            )
        };
        if seg.is_point() {
            // the segment is the point `o`: the point walk is conservative for it
            self.point_walk(seg.o, counter, leaf);
            return;
        }
        let (s, far) = self.slab_terms(origin, dir);
        if far {
            self.segment_walk::<true, C>(&s, seg.t_min, seg.t_max, counter, &mut leaf);
        } else {
            self.segment_walk::<false, C>(&s, seg.t_min, seg.t_max, counter, &mut leaf);
        }
    }

    /// The slab-test terms of a segment from `origin` along `dir` (finite, non-zero), and
    /// whether its origin is too far for the margin: then the intervals are widened by a
    /// pad of `16 / 6` times the rounding bound ([`slab_error`]) in parameter units,
    /// otherwise the pad is 0 (the fast path).
    #[inline]
    fn slab_terms(&self, origin: Vec3, dir: Vec3) -> (Slab, bool) {
        let inv = [1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z];
        let err = slab_error(origin, self.lo, self.ext, self.scale_len);
        let far = err > 0.5 * self.margin;
        let pad = if far {
            let pad = (16.0 / 6.0 * err) as f32;
            inv.map(|i| pad * i.abs())
        } else {
            [0.0; 3]
        };
        let s = Slab {
            o: origin.to_array(),
            inv,
            pad,
        };
        (s, far)
    }
}

/// Per-packet terms of the 8-lane slab test (lane `k`: ray `k` of the packet).
struct Slab8 {
    o: [f32x8; 3],
    inv: [f32x8; 3],
    pad: [f32x8; 3],
    t0: f32x8,
    t1: f32x8,
}

impl Slab8 {
    /// Lanes whose ray meets `nd`'s bounds within its `[t0, t1]`: per lane the same IEEE
    /// operations as [`KdTree::slab`] with `FAR = true` (a pad of 0 gives the near path's
    /// values exactly; `fast_min` / `fast_max` are the same compare-and-select), 8-wide or
    /// one lane at a time.
    #[inline(always)]
    fn meets<const SIMD: bool>(&self, nd: &Node) -> u32 {
        if SIMD {
            let mut lo = self.t0;
            let mut hi = self.t1;
            for a in 0..3 {
                let ta = (f32x8::splat(nd.min[a]) - self.o[a]) * self.inv[a];
                let tb = (f32x8::splat(nd.max[a]) - self.o[a]) * self.inv[a];
                lo = lo.fast_max(ta.fast_min(tb) - self.pad[a]);
                hi = hi.fast_min(ta.fast_max(tb) + self.pad[a]);
            }
            return lo.simd_le(hi).to_bitmask();
        }
        let (o, inv, pad) = (
            self.o.map(|v| v.to_array()),
            self.inv.map(|v| v.to_array()),
            self.pad.map(|v| v.to_array()),
        );
        let (t0, t1) = (self.t0.to_array(), self.t1.to_array());
        let mut m = 0;
        for k in 0..PACKET {
            let s = Slab {
                o: std::array::from_fn(|a| o[a][k]),
                inv: std::array::from_fn(|a| inv[a][k]),
                pad: std::array::from_fn(|a| pad[a][k]),
            };
            let (lo, hi) = KdTree::slab::<true>(nd, &s, t0[k], t1[k]);
            if lo <= hi {
                m |= 1 << k;
            }
        }
        m
    }
}

impl KdTree {
    /// [`SphereIndex::crossing_packet_counted`] on the 8-wide (`SIMD = true`) or the scalar
    /// path; both report the same hits in the same order.
    ///
    /// Rays are taken [`PACKET`] at a time. One depth-first traversal serves the packet:
    /// a node's two children are slab-tested against the 8 rays at once (one ray per
    /// lane, each with its own far-origin pad) and a child is entered with the mask of
    /// the active rays that meet it, so every ray enters exactly the nodes its single
    /// query enters, in the same order; a leaf's blocks are then tested for each ray of
    /// the mask with the canonical 8-sphere test. Per ray the hits, and their order, are
    /// those of [`SphereIndex::crossing`]. Rays whose segment is a point (zero
    /// direction) take the single query's point walk.
    pub fn crossing_packet_with<const SIMD: bool, C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        counter: &mut C,
        mut f: F,
    ) {
        if self.nodes.is_empty() {
            return;
        }
        for (pi, packet) in rays.chunks(PACKET).enumerate() {
            self.packet8::<SIMD, C, F>(packet, pi * PACKET, counter, &mut f);
        }
    }

    /// One packet of at most [`PACKET`] rays; lane `k` is reported as `base + k`.
    #[inline(always)]
    fn packet8<const SIMD: bool, C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        base: usize,
        counter: &mut C,
        f: &mut F,
    ) {
        let mut segs: [Option<(Segment, Segment8)>; PACKET] = [None; PACKET];
        let mut o = [[0.0f32; PACKET]; 3];
        let mut inv = [[0.0f32; PACKET]; 3];
        let mut pad = [[0.0f32; PACKET]; 3];
        let mut t0 = [1.0f32; PACKET];
        let mut t1 = [0.0f32; PACKET];
        for (k, r) in rays.iter().enumerate() {
            let Some(seg) = Segment::new(r.origin, r.dir, r.t_min, r.t_max) else {
                continue;
            };
            if seg.is_point() {
                self.crossing_with::<SIMD, C, _>(r.origin, r.dir, r.t_min, r.t_max, counter, |h| {
                    f(base + k, h)
                });
                continue;
            }
            let (sl, _) = self.slab_terms(r.origin, r.dir);
            for a in 0..3 {
                o[a][k] = sl.o[a];
                inv[a][k] = sl.inv[a];
                pad[a][k] = sl.pad[a];
            }
            t0[k] = seg.t_min;
            t1[k] = seg.t_max;
            segs[k] = Some((seg, Segment8::new(&seg)));
        }
        let mut s = Slab8 {
            o: o.map(f32x8::from),
            inv: inv.map(f32x8::from),
            pad: pad.map(f32x8::from),
            t0: f32x8::from(t0),
            t1: f32x8::from(t1),
        };
        let live = segs
            .iter()
            .enumerate()
            .fold(0u32, |m, (k, x)| if x.is_some() { m | 1 << k } else { m });
        if live == 0 {
            return;
        }
        let nodes = &self.nodes[..];
        counter.visit(1);
        // the root clip, per lane (as the single query's first slab test)
        let root = &nodes[0];
        let (mut c0, mut c1) = ([1.0f32; PACKET], [0.0f32; PACKET]);
        let mut active = 0u32;
        for k in 0..PACKET {
            if live >> k & 1 == 0 {
                continue;
            }
            let sl = Slab {
                o: std::array::from_fn(|a| o[a][k]),
                inv: std::array::from_fn(|a| inv[a][k]),
                pad: std::array::from_fn(|a| pad[a][k]),
            };
            let (lo, hi) = if pad[0][k] == 0.0 && pad[1][k] == 0.0 && pad[2][k] == 0.0 {
                Self::slab::<false>(root, &sl, t0[k], t1[k])
            } else {
                Self::slab::<true>(root, &sl, t0[k], t1[k])
            };
            if lo <= hi {
                active |= 1 << k;
                (c0[k], c1[k]) = (lo, hi);
            }
        }
        if active == 0 {
            return;
        }
        s.t0 = f32x8::from(c0);
        s.t1 = f32x8::from(c1);
        let mut stack = [(0u32, 0u32); STACK];
        let mut sp = 0usize;
        let (mut cur, mut mask) = (0usize, active);
        loop {
            let nd = &nodes[cur];
            if nd.b != 0 {
                let (b0, count) = (nd.a as usize, nd.b as usize);
                let mut m = mask;
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    if let Some((seg, seg8)) = &segs[k & (PACKET - 1)] {
                        self.blocks.crossing::<SIMD, C, _>(
                            b0,
                            count.div_ceil(W),
                            count as u32,
                            seg,
                            seg8,
                            counter,
                            &mut |h| f(base + k, h),
                        );
                    }
                }
            } else {
                let c = nd.a as usize;
                counter.visit(2);
                let m0 = mask & s.meets::<SIMD>(&nodes[c]);
                let m1 = mask & s.meets::<SIMD>(&nodes[c + 1]);
                if m0 != 0 {
                    if m1 != 0 && sp < STACK {
                        stack[sp] = ((c + 1) as u32, m1);
                        sp += 1;
                    }
                    (cur, mask) = (c, m0);
                    continue;
                } else if m1 != 0 {
                    (cur, mask) = (c + 1, m1);
                    continue;
                }
            }
            if sp == 0 {
                break;
            }
            sp -= 1;
            (cur, mask) = (stack[sp].0 as usize, stack[sp].1);
        }
    }
}

impl SphereIndex for KdTree {
    #[inline]
    fn crossing_packet_counted<C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        counter: &mut C,
        f: F,
    ) {
        self.crossing_packet_with::<true, C, F>(rays, counter, f)
    }

    #[inline]
    fn covering_counted<C: QueryCounter, F: FnMut(u32)>(&self, p: Vec3, counter: &mut C, f: F) {
        self.covering_with::<true, C, F>(p, counter, f)
    }

    #[inline]
    fn crossing_counted<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        f: F,
    ) {
        self.crossing_with::<true, C, F>(origin, dir, t_min, t_max, counter, f)
    }

    fn stats(&self) -> &IndexStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::Dataset;
    use crate::index::{BruteForce, NoCount, QueryCounts};
    use crate::sampling::{Rng, uniform_sphere};

    #[test]
    fn node_is_32_bytes() {
        assert_eq!(std::mem::size_of::<Node>(), 32);
        assert_eq!(std::mem::align_of::<Node>(), 32);
    }

    #[test]
    fn simd_and_scalar_paths_agree() {
        let s = Dataset::Clustered.generate(20_000, 4);
        let kd = KdTree::build(&s, &BuildOptions::default()).unwrap();
        let mut r = Rng::keyed(&[77]);
        for _ in 0..3000 {
            let p = Vec3::new(r.uniform(), r.uniform(), r.uniform());
            let d = uniform_sphere(r.uniform2());
            let mut a = Vec::new();
            let mut b = Vec::new();
            kd.covering_with::<true, _, _>(p, &mut NoCount, |i| a.push(i));
            kd.covering_with::<false, _, _>(p, &mut NoCount, |i| b.push(i));
            assert_eq!(a, b);
            let mut a = Vec::new();
            let mut b = Vec::new();
            kd.crossing_with::<true, _, _>(p, d, 0.0, 0.3, &mut NoCount, |h| a.push(h));
            kd.crossing_with::<false, _, _>(p, d, 0.0, 0.3, &mut NoCount, |h| b.push(h));
            assert_eq!(a, b);
        }
    }

    #[test]
    fn far_origins_are_exact() {
        // origins thousands of scene diameters away use the widened slab test
        let s = Dataset::Uniform.generate(5000, 8);
        let kd = KdTree::build(&s, &BuildOptions::default()).unwrap();
        let bf = BruteForce::build(&s, &BuildOptions::default()).unwrap();
        let mut r = Rng::keyed(&[5]);
        for i in 0..2000 {
            let target = Vec3::new(r.uniform(), r.uniform(), r.uniform());
            let d = uniform_sphere(r.uniform2());
            let far = [1e2f32, 1e3, 1e4, 1e5][i % 4];
            let o = target - d * far;
            let want = bf.crossing_vec(o, d, 0.0, 2.0 * far);
            let got = kd.crossing_vec(o, d, 0.0, 2.0 * far);
            assert_eq!(want, got, "origin at distance {far}");
        }
    }

    #[test]
    fn counters_count_and_empty_input() {
        let s = Dataset::Uniform.generate(10_000, 2);
        let kd = KdTree::build(&s, &BuildOptions::default()).unwrap();
        let mut c = QueryCounts::default();
        let mut n = 0;
        kd.covering_counted(s[5].center, &mut c, |_| n += 1);
        assert_eq!(c.hits, n);
        assert!(c.tested >= c.hits && c.visited > 0);
        let e = KdTree::build(&[], &BuildOptions::default()).unwrap();
        assert!(e.covering_vec(Vec3::ZERO).is_empty());
        assert!(e.crossing_vec(Vec3::ZERO, Vec3::X, 0.0, 1.0).is_empty());
        assert!(
            KdTree::build(
                &s,
                &BuildOptions {
                    max_leaf: 0,
                    ..Default::default()
                }
            )
            .is_err()
        );
    }
}
