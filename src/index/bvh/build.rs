//! Building the hierarchy (see the parent module's docs for the design): binned SAH over
//! the spheres' widened boxes, the leaves packed into whole blocks, and the binary tree
//! collapsed into 4-wide nodes.

use super::{BINS, Bvh, DEPTH_CAP, LEAF, NO_CHILD, Node4, PAR_BIN, PAR_JOIN};
use crate::index::blocks::{Blocks, W};
use crate::index::{BuildOptions, IndexError, IndexStats, Sphere, vec_bytes};
use crate::math::{Aabb, Vec3};
use glam::Vec3A;
use rayon::prelude::*;
use std::time::Instant;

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
pub(super) fn ceil_log2(x: usize) -> u32 {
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
    /// [`IndexError::Option`] when `max_leaf` is 0, and [`crate::index::validate`]'s errors.
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        crate::index::validate(spheres)?;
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
}
