//! `bvh`: a bounding-volume hierarchy over the spheres' bounding boxes, built with binned
//! SAH (the choice of the BRE paper, SmallUPBP and Embree), traversed with a fixed stack.
//!
//! # Design
//!
//! * **Primitive boxes**: sphere `i` is bounded by `[c - r - δ, c + r + δ]` with
//!   `δ = 2^-20 (|c|_∞ + r)`, which holds every point the canonical `covers` test can
//!   accept despite rounding (its acceptance region is at most `r (1 + 4u) + u |c|` from
//!   `c` per axis, `u = 2^-24`), so pruning by boxes never loses a sphere.
//! * **Build**: top-down binned SAH. Per node, the centres are binned into 16 bins along
//!   each of the three axes (bin counts, box bounds and centre bounds per bin); the 45
//!   candidate planes are scored by `area(L) n_L + area(R) n_R` (ties: the more balanced
//!   split, then the first axis / plane), and the spheres are partitioned in place. A node
//!   becomes a leaf when it holds at most [`BuildOptions::max_leaf`] spheres or reaches the
//!   depth bound. When the remaining depth budget gets tight
//!   (`depth + ceil(log2(n / max_leaf)) >= depth bound`), when all centres coincide, or when
//!   no plane separates the centres, the node is split at the object median of its longest
//!   centre axis (ties by sphere index) instead, so leaves respect `max_leaf` whenever
//!   `max_depth >= log2(n / max_leaf)`.
//! * **Parallel and deterministic**: nodes with at least 2^16 spheres bin in parallel
//!   (bin counts are sums, bounds are min/max: independent of the reduction order), nodes
//!   with at least 2^17 build their two children with `rayon::join`, each into its own
//!   node vector that the parent appends (child links are offsets relative to the node, so
//!   appending needs no fix-up). Partitions and median selections are sequential per
//!   node. The tree, and so the hit order, is the same for any thread count.
//! * **Layout**: the binary tree is built with 32-byte nodes and then collapsed into a
//!   4-wide tree (Embree's BVH4 idea): each node takes its two children and, while it has
//!   fewer than four, replaces its interior child of largest surface area by that child's
//!   children. A 4-wide node (128 bytes, two cache lines) holds its children's boxes in
//!   lanes, tested 4 at a time with `wide::f32x4`, and per child either a node index or a
//!   leaf's first block and sphere count; the root's box and reference sit in the
//!   structure. Nodes are depth-first in one `Vec`. Each leaf's spheres fill whole blocks
//!   of 8 (centres, squared radii and input indices in lanes, 160 bytes) in tree order, so
//!   a leaf is one contiguous run tested 8 at a time ([`super::simd::covers8`],
//!   [`super::simd::Segment8`], bit-identical to the scalar tests). On 1e6 clustered
//!   spheres the 4-wide tree answers both queries about 1.5 to 2 times faster than the
//!   binary one with child boxes in the parent (measured with `examples/index_baselines`).
//! * **`covering(p)`**: descend every child whose box contains `p` (exact comparisons).
//! * **`crossing`**: ordered traversal (crossed children by entry parameter: leaves tested
//!   nearest first, the nearest interior child descended, the others stacked) with a slab
//!   test of each child box, widened per query by `e = 2 E` where
//!   `E = 2^-20 (M + 2 r_max)`, `M` is the largest per-axis distance from the origin to the
//!   root box and `r_max` the largest radius. `E` bounds, with a margin of about 5, how far
//!   outside a ball the canonical segment test can accept a point (its rounding errors are
//!   relative to `|c - o|` and `|t d|`, both at most about `M + r`) and the slab test's own
//!   rounding, so the widened test is conservative for origins at any distance. The slab
//!   test runs on the direction scaled by a power of two (`max |d_a|` in `[1, 2)`, exact),
//!   and the parameter range is first clipped to the widened root box in `f64`, so huge or
//!   tiny directions and infinite `t_min` / `t_max` do not overflow. A zero direction is a
//!   point query at `o`.
//!
//! # Complexity and memory
//!
//! Build O(n log n) (each level bins and partitions its spheres once), plus a temporary
//! 20 bytes per sphere (centre, box half-size and index, permuted in place) and 32 per
//! build node. The structure holds at most `leaves - 1` 4-wide nodes (about half of
//! that on clustered data, where many nodes end with two leaves) of 128 bytes and one 160-byte block per leaf of up to 8 spheres:
//! about 39 bytes per sphere at the default `max_leaf = 8` (mean leaf about 5.7 on
//! clustered data). The binary depth is at
//! most `min(max_depth, 60)`, so the 4-wide tree is no deeper and the traversal stack
//! (3 entries per level) has a fixed size. Queries cost
//! O(log n + k) nodes on well-separated data and degrade towards O(n) when many boxes
//! overlap the query (one sphere holding everything costs one extra leaf per query).

use super::blocks::{Blocks, W};
use super::geom::{CrossingHit, Segment, clip64};
use super::simd::Segment8;
use super::{BuildOptions, IndexError, IndexStats, QueryCounter, Sphere, SphereIndex, vec_bytes};
use crate::math::{Aabb, Vec3};
use glam::Vec3A;
use rayon::prelude::*;
use std::time::Instant;
use wide::f32x4;

/// SAH bins per axis.
const BINS: usize = 16;
/// Hard depth bound (the traversal stack has 64 entries).
const DEPTH_CAP: u32 = 60;
/// Nodes with at least this many spheres bin and compute bounds in parallel.
const PAR_BIN: usize = 1 << 16;
/// Nodes with at least this many spheres build their children in parallel.
const PAR_JOIN: usize = 1 << 17;
/// Traversal stack entries: a 4-wide node pushes at most 3 children per level.
const STACK: usize = 3 * DEPTH_CAP as usize + 4;
/// Leaf flag in [`Node::b`].
const LEAF: u32 = 1 << 31;

/// A node: its box, and `a` / `b` meaning (right-child offset, split axis) for an interior
/// node or (first sphere, `LEAF | count`) for a leaf.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(32))]
struct Node {
    min: [f32; 3],
    a: u32,
    max: [f32; 3],
    b: u32,
}

/// Lanes of an empty child slot.
const NO_CHILD: u32 = u32::MAX;

/// A 4-wide traversal node (128 bytes, two cache lines): the boxes of up to four children
/// in lanes, and per child either a node index (`meta = 0`), a leaf's first block and
/// `LEAF | count`, or nothing (`meta = NO_CHILD`). The four boxes are tested at once.
#[derive(Clone, Copy, Debug)]
#[repr(C, align(64))]
struct Node4 {
    min_x: [f32; 4],
    min_y: [f32; 4],
    min_z: [f32; 4],
    max_x: [f32; 4],
    max_y: [f32; 4],
    max_z: [f32; 4],
    child: [u32; 4],
    meta: [u32; 4],
}

impl Node4 {
    /// Bit `c` set when child `c` exists.
    #[inline(always)]
    fn valid(&self) -> u32 {
        (0..4).fold(0, |m, c| m | ((self.meta[c] != NO_CHILD) as u32) << c)
    }

    /// Bit `c` set when child `c`'s box contains `p`.
    #[inline(always)]
    fn contains(&self, p: Vec3) -> u32 {
        let (x, y, z) = (f32x4::splat(p.x), f32x4::splat(p.y), f32x4::splat(p.z));
        let inside = x.simd_ge(f32x4::new(self.min_x))
            & y.simd_ge(f32x4::new(self.min_y))
            & z.simd_ge(f32x4::new(self.min_z))
            & x.simd_le(f32x4::new(self.max_x))
            & y.simd_le(f32x4::new(self.max_y))
            & z.simd_le(f32x4::new(self.max_z));
        inside.to_bitmask() & self.valid()
    }
}

/// Turns the binary build tree (depth-first, leaves holding their first block) into
/// 4-wide traversal nodes: each node takes its two children and, while it has fewer than
/// four, replaces its interior child of largest surface area by that child's children
/// (the usual collapse of a binary SAH tree). Returns the nodes (depth-first) and the
/// root's reference `(child, meta)`.
fn collapse(old: &[Node]) -> (Vec<Node4>, (u32, u32)) {
    let interior = |j: usize| old[j].b & LEAF == 0;
    let kids = |j: usize| [j + 1, j + old[j].a as usize];
    let area = |j: usize| {
        Aabb {
            min: Vec3::from_array(old[j].min),
            max: Vec3::from_array(old[j].max),
        }
        .area()
    };
    fn emit(
        old: &[Node],
        j: usize,
        out: &mut Vec<Node4>,
        interior: &dyn Fn(usize) -> bool,
        kids: &dyn Fn(usize) -> [usize; 2],
        area: &dyn Fn(usize) -> f32,
    ) -> u32 {
        let mut ch: Vec<usize> = kids(j).to_vec();
        while ch.len() < 4 {
            // the interior child of largest area (first on ties)
            let pick =
                (0..ch.len())
                    .filter(|&c| interior(ch[c]))
                    .fold(None, |best: Option<usize>, c| match best {
                        Some(b) if area(ch[b]) >= area(ch[c]) => Some(b),
                        _ => Some(c),
                    });
            let Some(c) = pick else { break };
            let [l, r] = kids(ch[c]);
            ch[c] = l;
            ch.insert(c + 1, r);
        }
        let me = out.len();
        out.push(Node4 {
            min_x: [f32::INFINITY; 4],
            min_y: [f32::INFINITY; 4],
            min_z: [f32::INFINITY; 4],
            max_x: [f32::NEG_INFINITY; 4],
            max_y: [f32::NEG_INFINITY; 4],
            max_z: [f32::NEG_INFINITY; 4],
            child: [0; 4],
            meta: [NO_CHILD; 4],
        });
        for (c, &k) in ch.iter().enumerate() {
            let (child, meta) = if interior(k) {
                (emit(old, k, out, interior, kids, area), 0)
            } else {
                (old[k].a, old[k].b)
            };
            let nd = &mut out[me];
            nd.min_x[c] = old[k].min[0];
            nd.min_y[c] = old[k].min[1];
            nd.min_z[c] = old[k].min[2];
            nd.max_x[c] = old[k].max[0];
            nd.max_y[c] = old[k].max[1];
            nd.max_z[c] = old[k].max[2];
            nd.child[c] = child;
            nd.meta[c] = meta;
        }
        me as u32
    }
    let mut out = Vec::new();
    if old.is_empty() {
        return (out, (0, LEAF));
    }
    if !interior(0) {
        return (out, (old[0].a, old[0].b));
    }
    let root = emit(old, 0, &mut out, &interior, &kids, &area);
    out.shrink_to_fit();
    (out, (root, 0))
}

/// Binned-SAH bounding-volume hierarchy; see the module docs.
pub struct Bvh {
    nodes: Vec<Node4>,
    root: Option<(u32, u32)>,
    root_box: Aabb,
    /// The leaves' spheres in whole blocks, leaves in tree order.
    blocks: Blocks,
    r_max: f32,
    stats: IndexStats,
}

/// One SAH bin: box bounds, centre bounds (16-byte lanes, so that the binning loop's
/// stores forward to its loads) and count.
#[derive(Clone, Copy)]
struct Bin {
    bmin: Vec3A,
    bmax: Vec3A,
    cmin: Vec3A,
    cmax: Vec3A,
    count: u32,
}

const EMPTY_BIN: Bin = Bin {
    bmin: Vec3A::INFINITY,
    bmax: Vec3A::NEG_INFINITY,
    cmin: Vec3A::INFINITY,
    cmax: Vec3A::NEG_INFINITY,
    count: 0,
};

type Bins = [[Bin; BINS]; 3];

fn merge_bin(a: &Bin, b: &Bin) -> Bin {
    Bin {
        bmin: a.bmin.min(b.bmin),
        bmax: a.bmax.max(b.bmax),
        cmin: a.cmin.min(b.cmin),
        cmax: a.cmax.max(b.cmax),
        count: a.count + b.count,
    }
}

impl Bin {
    fn bounds(&self) -> Aabb {
        Aabb {
            min: self.bmin.into(),
            max: self.bmax.into(),
        }
    }

    fn cbounds(&self) -> Aabb {
        Aabb {
            min: self.cmin.into(),
            max: self.cmax.into(),
        }
    }
}

/// A sphere during the build: centre, box half-size `r + δ`, input index. The build
/// permutes these records in place, so every pass over a node streams through memory.
#[derive(Clone, Copy, Debug)]
struct Prim {
    c: Vec3,
    h: f32,
    idx: u32,
}

impl Prim {
    #[inline(always)]
    fn bounds(&self) -> Aabb {
        let h = Vec3::splat(self.h);
        Aabb {
            min: self.c - h,
            max: self.c + h,
        }
    }
}

struct Ctx {
    max_leaf: usize,
    depth_max: u32,
}

/// How a node's spheres are split: the left count, and both sides' box and centre bounds.
struct Split {
    mid: usize,
    axis: u32,
    left: (Aabb, Aabb),
    right: (Aabb, Aabb),
}

/// Build record of sphere `i`: its box is widened by `δ = 2^-20 (|c|_∞ + r)` for rounding
/// (module docs).
fn prim(i: usize, s: &Sphere) -> Prim {
    let delta = (s.center.abs().max_element() + s.radius) * (1.0 / 1048576.0);
    Prim {
        c: s.center,
        h: s.radius + delta,
        idx: i as u32,
    }
}

/// `ceil(log2(x))` for `x >= 1`.
fn ceil_log2(x: usize) -> u32 {
    usize::BITS - x.saturating_sub(1).leading_zeros()
}

impl Ctx {
    /// Box bounds and centre bounds of `prims`.
    fn bounds(&self, prims: &[Prim]) -> (Aabb, Aabb) {
        let one = |acc: (Aabb, Aabb), p: &Prim| {
            let mut cb = acc.1;
            cb.grow(p.c);
            (acc.0.union(&p.bounds()), cb)
        };
        let join = |a: (Aabb, Aabb), b: (Aabb, Aabb)| (a.0.union(&b.0), a.1.union(&b.1));
        if prims.len() >= PAR_BIN {
            prims
                .par_chunks(8192)
                .map(|ch| ch.iter().fold((Aabb::EMPTY, Aabb::EMPTY), one))
                .reduce(|| (Aabb::EMPTY, Aabb::EMPTY), join)
        } else {
            prims.iter().fold((Aabb::EMPTY, Aabb::EMPTY), one)
        }
    }

    /// Bin of centre `c` along `axis`, with `k = BINS (1 - 2^-20) / extent`.
    #[inline(always)]
    fn bin_of(c: f32, lo: f32, k: f32) -> usize {
        (((c - lo) * k) as usize).min(BINS - 1)
    }

    fn bin(&self, prims: &[Prim], lo: Vec3, k: Vec3) -> Bins {
        let fill = |ch: &[Prim]| {
            let mut bins = [[EMPTY_BIN; BINS]; 3];
            for p in ch {
                let c = Vec3A::from(p.c);
                let h = Vec3A::splat(p.h);
                let (bl, bh) = (c - h, c + h);
                for a in 0..3 {
                    if k[a] > 0.0 {
                        let bin = &mut bins[a][Self::bin_of(p.c[a], lo[a], k[a])];
                        bin.count += 1;
                        bin.bmin = bin.bmin.min(bl);
                        bin.bmax = bin.bmax.max(bh);
                        bin.cmin = bin.cmin.min(c);
                        bin.cmax = bin.cmax.max(c);
                    }
                }
            }
            bins
        };
        let merge = |x: Bins, y: Bins| -> Bins {
            std::array::from_fn(|a| std::array::from_fn(|j| merge_bin(&x[a][j], &y[a][j])))
        };
        if prims.len() >= PAR_BIN {
            prims
                .par_chunks(8192)
                .map(fill)
                .reduce(|| [[EMPTY_BIN; BINS]; 3], merge)
        } else {
            fill(prims)
        }
    }

    /// Chooses and performs the split of a node with centre bounds `cb`, or `None` when the
    /// node must be a leaf.
    fn split(&self, prims: &mut [Prim], cb: &Aabb, depth: u32) -> Option<Split> {
        let n = prims.len();
        if depth >= self.depth_max && n < LEAF as usize {
            return None;
        }
        if n <= self.max_leaf {
            return None;
        }
        let need = ceil_log2(n.div_ceil(self.max_leaf));
        let ext = cb.extent();
        if depth + need < self.depth_max
            && ext.max_element() > 0.0
            && let Some(s) = self.sah_split(prims, cb)
        {
            return Some(s);
        }
        Some(self.median_split(prims, cb))
    }

    fn sah_split(&self, prims: &mut [Prim], cb: &Aabb) -> Option<Split> {
        let ext = cb.extent();
        let scale = BINS as f32 * (1.0 - 1.0 / 1048576.0);
        let k = Vec3::from_array(std::array::from_fn(|a| {
            if ext[a] > 0.0 { scale / ext[a] } else { 0.0 }
        }));
        // an extent so small that k overflows cannot be binned on that axis
        let k = Vec3::select(k.is_finite_mask(), k, Vec3::ZERO);
        let bins = self.bin(prims, cb.min, k);
        let n = prims.len() as u64;
        // best: (cost, imbalance, axis, last bin of the left side)
        let mut best: Option<(f32, u64, usize, usize)> = None;
        for a in 0..3 {
            if k[a] <= 0.0 {
                continue;
            }
            let b = &bins[a];
            let mut right_area = [0.0f32; BINS];
            let mut acc = EMPTY_BIN;
            for j in (1..BINS).rev() {
                acc = merge_bin(&acc, &b[j]);
                right_area[j] = acc.bounds().area();
            }
            let mut left = EMPTY_BIN;
            for j in 0..BINS - 1 {
                left = merge_bin(&left, &b[j]);
                let nl = left.count as u64;
                let nr = n - nl;
                if nl == 0 || nr == 0 {
                    continue;
                }
                let cost = left.bounds().area() * nl as f32 + right_area[j + 1] * nr as f32;
                let imbalance = nl.abs_diff(nr);
                let better = match best {
                    None => true,
                    Some((c, im, _, _)) => cost < c || (cost == c && imbalance < im),
                };
                if better {
                    best = Some((cost, imbalance, a, j));
                }
            }
        }
        let (_, _, axis, last) = best?;
        let (lo, ka) = (cb.min[axis], k[axis]);
        // in-place partition: bins 0..=last to the left
        let mut mid = 0;
        for j in 0..prims.len() {
            if Self::bin_of(prims[j].c[axis], lo, ka) <= last {
                prims.swap(mid, j);
                mid += 1;
            }
        }
        let b = &bins[axis];
        let l = b[..=last].iter().fold(EMPTY_BIN, |x, y| merge_bin(&x, y));
        let r = b[last + 1..]
            .iter()
            .fold(EMPTY_BIN, |x, y| merge_bin(&x, y));
        debug_assert_eq!(mid, l.count as usize);
        Some(Split {
            mid,
            axis: axis as u32,
            left: (l.bounds(), l.cbounds()),
            right: (r.bounds(), r.cbounds()),
        })
    }

    fn median_split(&self, prims: &mut [Prim], cb: &Aabb) -> Split {
        let mid = prims.len() / 2;
        let axis = cb.longest_axis();
        if cb.extent()[axis] > 0.0 {
            prims.select_nth_unstable_by(mid, |x, y| {
                x.c[axis].total_cmp(&y.c[axis]).then(x.idx.cmp(&y.idx))
            });
        }
        let (l, r) = prims.split_at(mid);
        Split {
            mid,
            axis: axis as u32,
            left: self.bounds(l),
            right: self.bounds(r),
        }
    }

    /// Builds the subtree over `prims` (whose first element sits at `base` in tree order)
    /// into `out`; returns its depth.
    fn build(
        &self,
        prims: &mut [Prim],
        base: usize,
        bounds: (Aabb, Aabb),
        depth: u32,
        out: &mut Vec<Node>,
    ) -> u32 {
        let (bx, cb) = bounds;
        let n = prims.len();
        let Some(split) = self.split(prims, &cb, depth) else {
            out.push(Node {
                min: bx.min.to_array(),
                a: base as u32,
                max: bx.max.to_array(),
                b: LEAF | n as u32,
            });
            return depth;
        };
        let me = out.len();
        out.push(Node {
            min: bx.min.to_array(),
            a: 0,
            max: bx.max.to_array(),
            b: split.axis,
        });
        let (lp, rp) = prims.split_at_mut(split.mid);
        let rbase = base + split.mid;
        if n >= PAR_JOIN {
            let ((lv, ld), (rv, rd)) = rayon::join(
                || {
                    let mut v = Vec::new();
                    let d = self.build(lp, base, split.left, depth + 1, &mut v);
                    (v, d)
                },
                || {
                    let mut v = Vec::new();
                    let d = self.build(rp, rbase, split.right, depth + 1, &mut v);
                    (v, d)
                },
            );
            out[me].a = 1 + lv.len() as u32;
            out.extend_from_slice(&lv);
            out.extend_from_slice(&rv);
            ld.max(rd)
        } else {
            let ld = self.build(lp, base, split.left, depth + 1, out);
            out[me].a = (out.len() - me) as u32;
            let rd = self.build(rp, rbase, split.right, depth + 1, out);
            ld.max(rd)
        }
    }
}

/// Replaces each leaf's first sphere by its first block and packs the leaves' spheres
/// (in tree order in `prims`) into whole blocks.
fn pack_leaves(nodes: &mut [Node], prims: &[Prim], spheres: &[Sphere]) -> Blocks {
    let mut ids = Vec::with_capacity(prims.len());
    // block `b` holds the spheres `ids[starts[b] .. starts[b + 1]]`
    let mut starts = Vec::with_capacity(prims.len() / W + 2);
    for nd in nodes.iter_mut().filter(|nd| nd.b & LEAF != 0) {
        let (first, count) = (nd.a as usize, (nd.b & !LEAF) as usize);
        nd.a = starts.len() as u32;
        let r0 = ids.len() as u32;
        starts.extend((r0..r0 + count as u32).step_by(W));
        ids.extend(prims[first..first + count].iter().map(|p| p.idx));
    }
    starts.push(ids.len() as u32);
    Blocks::gather(spheres, &ids, &starts)
}

impl Bvh {
    /// Builds the hierarchy.
    ///
    /// # Errors
    /// [`IndexError::Option`] when `max_leaf` is 0, and [`super::validate`]'s errors.
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        super::validate(spheres)?;
        if opts.max_leaf == 0 {
            return Err(IndexError::Option {
                option: "max_leaf",
                expected: "an integer >= 1",
                found: "0".into(),
            });
        }
        let t0 = Instant::now();
        let n = spheres.len();
        let depth_max = opts.max_depth.min(DEPTH_CAP);
        let ctx = Ctx {
            max_leaf: opts.max_leaf,
            depth_max,
        };
        let mut prims: Vec<Prim> = spheres
            .par_iter()
            .enumerate()
            .map(|(i, s)| prim(i, s))
            .collect();
        let mut nodes = Vec::new();
        let mut depth = 0;
        if n > 0 {
            let b = ctx.bounds(&prims);
            depth = ctx.build(&mut prims, 0, b, 0, &mut nodes);
        }
        let blocks = pack_leaves(&mut nodes, &prims, spheres);
        drop(prims);
        let root_box = nodes.first().map_or(Aabb::EMPTY, |r| Aabb {
            min: Vec3::from_array(r.min),
            max: Vec3::from_array(r.max),
        });
        let leaves: Vec<u32> = nodes
            .iter()
            .filter(|nd| nd.b & LEAF != 0)
            .map(|nd| nd.b & !LEAF)
            .collect();
        let (tnodes, root) = if nodes.is_empty() {
            (Vec::new(), None)
        } else {
            let (t, r) = collapse(&nodes);
            (t, Some(r))
        };
        drop(nodes);
        let r_max = spheres.iter().fold(0.0f32, |m, s| m.max(s.radius));
        let max_leaf_seen = leaves.iter().copied().max().unwrap_or(0);
        let mut bvh = Bvh {
            nodes: tnodes,
            root,
            root_box,
            blocks,
            r_max,
            stats: IndexStats::default(),
        };
        bvh.stats = IndexStats {
            spheres: n,
            bytes: vec_bytes(&bvh.nodes) + bvh.blocks.bytes(),
            build_time: t0.elapsed(),
            depth,
            nodes: bvh.nodes.len(),
            details: vec![
                ("leaves", leaves.len().to_string()),
                (
                    "mean_leaf",
                    format!("{:.2}", n as f64 / leaves.len().max(1) as f64),
                ),
                ("max_leaf_seen", max_leaf_seen.to_string()),
                ("depth_bound", depth_max.to_string()),
                ("bins", BINS.to_string()),
            ],
        };
        Ok(bvh)
    }

    /// Tests the leaf (`first` block, `count` spheres) against `p`.
    #[inline(always)]
    fn leaf_covering<C: QueryCounter, F: FnMut(u32)>(
        &self,
        first: u32,
        count: u32,
        p: Vec3,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.visit(1);
        let nb = (count as usize).div_ceil(W);
        self.blocks
            .covering::<true, C, F>(first as usize, nb, count, p, counter, f);
    }

    /// Tests the leaf (`first` block, `count` spheres) against the segment.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn leaf_crossing<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        first: u32,
        count: u32,
        seg: &Segment,
        s8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.visit(1);
        let nb = (count as usize).div_ceil(W);
        self.blocks
            .crossing::<true, C, F>(first as usize, nb, count, seg, s8, counter, f);
    }

    /// Calls `leaf(first, count, counter)` for every leaf whose box contains `p`.
    #[inline(always)]
    fn point_leaves<C: QueryCounter>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut leaf: impl FnMut(u32, u32, &mut C),
    ) {
        let Some(root) = self.root else {
            return;
        };
        if !self.root_box.contains(p) {
            return;
        }
        if root.1 & LEAF != 0 {
            leaf(root.0, root.1 & !LEAF, counter);
            return;
        }
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut i = root.0 as usize;
        loop {
            let nd = &self.nodes[i];
            counter.visit(1);
            let mut m = nd.contains(p);
            let mut next = None;
            while m != 0 {
                let c = m.trailing_zeros() as usize;
                m &= m - 1;
                if nd.meta[c] & LEAF != 0 {
                    leaf(nd.child[c], nd.meta[c] & !LEAF, counter);
                } else if next.is_none() {
                    next = Some(nd.child[c]);
                } else {
                    debug_assert!(sp < stack.len());
                    stack[sp] = nd.child[c];
                    sp += 1;
                }
            }
            match next {
                Some(n) => i = n as usize,
                None if sp > 0 => {
                    sp -= 1;
                    i = stack[sp] as usize;
                }
                None => break,
            }
        }
    }
}

impl SphereIndex for Bvh {
    fn covering_counted<C: QueryCounter, F: FnMut(u32)>(&self, p: Vec3, counter: &mut C, mut f: F) {
        if !p.is_finite() {
            return;
        }
        self.point_leaves(p, counter, |first, count, c| {
            self.leaf_covering(first, count, p, c, &mut f)
        });
    }

    fn crossing_counted<C: QueryCounter, F: FnMut(CrossingHit)>(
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
        let Some(root) = self.root else {
            return;
        };
        let s8 = Segment8::new(&seg);
        if seg.is_point() {
            self.point_leaves(seg.o, counter, |first, count, c| {
                self.leaf_crossing(first, count, &seg, &s8, c, &mut f)
            });
            return;
        }
        let o = seg.o;
        let o64 = [o.x as f64, o.y as f64, o.z as f64];
        let lo64 = self.root_box.min.to_array().map(|v| v as f64);
        let hi64 = self.root_box.max.to_array().map(|v| v as f64);
        // M: largest per-axis distance from o to the root box; E bounds the canonical
        // test's reach outside a ball (module docs).
        let m = (0..3).fold(0.0f64, |m, a| {
            m.max((o64[a] - lo64[a]).abs())
                .max((o64[a] - hi64[a]).abs())
        });
        let big_e = (m + 2.0 * self.r_max as f64) * (1.0 / 1048576.0);
        let e64 = 2.0 * big_e + 1e-30;
        let e = (e64 * (1.0 + 1.0 / 1048576.0)) as f32;
        // direction scaled by a power of two so that max |d'_a| is in [1, 2)
        let d = seg.d;
        let dmax = d.abs().max_element();
        let lambda = f32::from_bits(dmax.to_bits() & 0x7f80_0000);
        if lambda == 0.0 {
            return;
        }
        let dp = d / lambda;
        let dp64 = [dp.x as f64, dp.y as f64, dp.z as f64];
        let l64 = lambda as f64;
        let wlo = lo64.map(|v| v - e64);
        let whi = hi64.map(|v| v + e64);
        let Some((s0, s1)) = clip64(
            o64,
            dp64,
            wlo,
            whi,
            seg.t_min as f64 * l64,
            seg.t_max as f64 * l64,
        ) else {
            return;
        };
        counter.visit(1);
        if root.1 & LEAF != 0 {
            self.leaf_crossing(root.0, root.1 & !LEAF, &seg, &s8, counter, &mut f);
            return;
        }
        let s0 = (s0 - (s0.abs() + 1e-30) * (1.0 / 4194304.0)) as f32;
        let s1 = (s1 + (s1.abs() + 1e-30) * (1.0 / 4194304.0)) as f32;
        let inv = Vec3::ONE / dp;
        let (ox, oy, oz) = (f32x4::splat(o.x), f32x4::splat(o.y), f32x4::splat(o.z));
        let (ix, iy, iz) = (
            f32x4::splat(inv.x),
            f32x4::splat(inv.y),
            f32x4::splat(inv.z),
        );
        let (e4, s0_4, s1_4) = (f32x4::splat(e), f32x4::splat(s0), f32x4::splat(s1));
        // entry parameters of the four children (widened slab test) and the crossed mask
        let slab = |nd: &Node4| -> (u32, [f32; 4]) {
            let axis = |lo: [f32; 4], hi: [f32; 4], o: f32x4, inv: f32x4| {
                let t_lo = ((f32x4::new(lo) - o) - e4) * inv;
                let t_hi = ((f32x4::new(hi) - o) + e4) * inv;
                (t_lo.min(t_hi), t_lo.max(t_hi))
            };
            let (nx, fx) = axis(nd.min_x, nd.max_x, ox, ix);
            let (ny, fy) = axis(nd.min_y, nd.max_y, oy, iy);
            let (nz, fz) = axis(nd.min_z, nd.max_z, oz, iz);
            let tn = s0_4.max(nx).max(ny).max(nz);
            let tf = s1_4.min(fx).min(fy).min(fz);
            (tn.simd_le(tf).to_bitmask() & nd.valid(), tn.to_array())
        };
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut i = root.0 as usize;
        loop {
            let nd = &self.nodes[i];
            counter.visit(1);
            let (mut m, tn) = slab(nd);
            // crossed children by entry parameter, nearest first
            let mut order = [0usize; 4];
            let mut n = 0;
            while m != 0 {
                let c = m.trailing_zeros() as usize;
                m &= m - 1;
                let mut k = n;
                while k > 0 && tn[order[k - 1]] > tn[c] {
                    order[k] = order[k - 1];
                    k -= 1;
                }
                order[k] = c;
                n += 1;
            }
            let mut next = None;
            // far interior children are pushed first, so they pop last
            for &c in order[..n].iter().rev() {
                if nd.meta[c] & LEAF == 0
                    && let Some(prev) = next.replace(nd.child[c])
                {
                    debug_assert!(sp < stack.len());
                    stack[sp] = prev;
                    sp += 1;
                }
            }
            for &c in &order[..n] {
                if nd.meta[c] & LEAF != 0 {
                    self.leaf_crossing(nd.child[c], nd.meta[c] & !LEAF, &seg, &s8, counter, &mut f);
                }
            }
            match next {
                Some(n) => i = n as usize,
                None if sp > 0 => {
                    sp -= 1;
                    i = stack[sp] as usize;
                }
                None => break,
            }
        }
    }

    fn stats(&self) -> &IndexStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::Dataset;
    use crate::index::brute::BruteForce;
    use crate::sampling::Rng;

    fn brute(s: &[Sphere]) -> BruteForce {
        BruteForce::build(s, &BuildOptions::default()).unwrap()
    }

    #[test]
    fn depth_and_leaf_bounds_hold_on_degenerate_sets() {
        let same = vec![Sphere::new(Vec3::splat(0.5), 0.1); 5000];
        let line: Vec<Sphere> = (0..5000)
            .map(|i| Sphere::new(Vec3::new(i as f32 * 1e-3, 0.0, 0.0), 0.0))
            .collect();
        // exponentially spaced centres: SAH alone would build a deep chain
        let expo: Vec<Sphere> = (0..3000)
            .map(|i| Sphere::new(Vec3::new(1.01f32.powi(i), 0.0, 0.0), 0.5))
            .collect();
        for set in [&same, &line, &expo] {
            for (leaf, depth) in [(8, 40), (1, 12), (4, 64)] {
                let o = BuildOptions {
                    max_leaf: leaf,
                    max_depth: depth,
                    ..BuildOptions::default()
                };
                let b = Bvh::build(set, &o).unwrap();
                let st = b.stats();
                assert!(st.depth <= depth.min(DEPTH_CAP), "{st:?}");
                let bound = ceil_log2(set.len().div_ceil(leaf));
                if bound <= depth.min(DEPTH_CAP) {
                    let seen: usize = st.details[2].1.parse().unwrap();
                    assert!(seen <= leaf, "{st:?}");
                }
                let oracle = brute(set);
                for p in [
                    Vec3::splat(0.5),
                    Vec3::new(2.0, 0.0, 0.0),
                    Vec3::new(0.1, 0.3, 0.0),
                ] {
                    assert_eq!(b.covering_vec(p), oracle.covering_vec(p));
                }
            }
        }
    }

    /// Radii from 1e-6 to 1e3 times the scene, planes and zero radii, both queries.
    #[test]
    fn extreme_radii_match_brute() {
        let mut r = Rng::keyed(&[97]);
        let mut u = || Vec3::new(r.uniform(), r.uniform(), r.uniform());
        let tiny: Vec<Sphere> = (0..2000).map(|_| Sphere::new(u(), 1e-6)).collect();
        let huge: Vec<Sphere> = (0..500).map(|_| Sphere::new(u(), 1e3)).collect();
        let flat: Vec<Sphere> = (0..2000)
            .map(|i| {
                let c = u();
                Sphere::new(
                    Vec3::new(c.x, c.y, 0.5),
                    if i % 2 == 0 { 0.0 } else { 0.02 },
                )
            })
            .collect();
        let mut q = Rng::keyed(&[96]);
        for set in [&tiny, &huge, &flat] {
            let b = Bvh::build(set, &BuildOptions::default()).unwrap();
            let oracle = brute(set);
            for i in 0..1000 {
                // half the points exactly on centres, so that tiny spheres are hit
                let p = if i % 2 == 0 {
                    set[q.below(set.len() as u32) as usize].center
                } else {
                    Vec3::new(q.uniform(), q.uniform(), q.uniform())
                };
                assert_eq!(b.covering_vec(p), oracle.covering_vec(p));
                let d = crate::sampling::uniform_sphere(q.uniform2());
                let o = p - d * 0.5;
                let got: Vec<u32> = b
                    .crossing_vec(o, d, 0.0, 1.0)
                    .iter()
                    .map(|h| h.index)
                    .collect();
                let want: Vec<u32> = oracle
                    .crossing_vec(o, d, 0.0, 1.0)
                    .iter()
                    .map(|h| h.index)
                    .collect();
                assert_eq!(got, want);
            }
        }
    }

    #[test]
    fn far_origins_and_extreme_directions_match_brute() {
        let s = Dataset::Clustered.generate(3000, 4);
        let b = Bvh::build(&s, &BuildOptions::default()).unwrap();
        let oracle = brute(&s);
        let mut r = Rng::keyed(&[99]);
        for q in 0..3000 {
            let target = s[r.below(s.len() as u32) as usize].center;
            let dir = crate::sampling::uniform_sphere(r.uniform2());
            let dist = [1e-3f32, 10.0, 1e3, 1e5, 3e6][q % 5];
            let scale = [1e-20f32, 1.0, 1e15, 3e-7][q / 5 % 4];
            let o = target - dir * dist;
            let d = dir * scale;
            let t1 = 2.0 * dist / scale;
            let a: Vec<u32> = b
                .crossing_vec(o, d, 0.0, t1)
                .iter()
                .map(|h| h.index)
                .collect();
            let w: Vec<u32> = oracle
                .crossing_vec(o, d, 0.0, t1)
                .iter()
                .map(|h| h.index)
                .collect();
            assert_eq!(a, w, "query {q}: o {o:?} d {d:?}");
        }
    }

    #[test]
    fn thread_count_gives_the_same_tree() {
        let s = Dataset::Clustered.generate(300_000, 2);
        let run = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| {
                    let b = Bvh::build(&s, &BuildOptions::default()).unwrap();
                    let nodes: Vec<Vec<u32>> = b
                        .nodes
                        .iter()
                        .map(|n| {
                            let f = [n.min_x, n.min_y, n.min_z, n.max_x, n.max_y, n.max_z];
                            let mut w: Vec<u32> = f.iter().flatten().map(|v| v.to_bits()).collect();
                            w.extend(n.child);
                            w.extend(n.meta);
                            w
                        })
                        .collect();
                    (nodes, b.blocks.index.clone())
                })
        };
        assert!(run(1) == run(2));
    }

    #[test]
    fn rejects_zero_leaf() {
        let o = BuildOptions {
            max_leaf: 0,
            ..BuildOptions::default()
        };
        assert!(Bvh::build(&[], &o).is_err());
    }
}
