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
//!   becomes a leaf when it holds at most [`super::BuildOptions::max_leaf`] spheres or reaches the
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
//!   of the layout every structure shares (`blocks.rs`: centres and squared radii
//!   in 8 lanes, 128 bytes on two cache lines, padding lanes with a squared radius of
//!   `-1`, input indices in a separate column) in tree order, so a leaf is one contiguous
//!   run tested 8 at a time ([`super::simd::covers8`],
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
//! that on clustered data, where many nodes end with two leaves) of 128 bytes and, per
//! leaf, `ceil(count / 8)` blocks of 160 bytes (128 of lanes, 32 of the index column):
//! on 1e6 clustered spheres 39 bytes per sphere at the default `max_leaf = 8` (mean leaf
//! about 5.7) and 23 at the tuned `max_leaf = 64`. The binary depth is at most
//! `min(max_depth, 60)`, so the 4-wide tree is no deeper and the traversal stack
//! (3 entries per level) has a fixed size. Queries cost
//! O(log n + k) nodes on well-separated data and degrade towards O(n) when many boxes
//! overlap the query (one sphere holding everything costs one extra leaf per query).

mod build;
mod query;

use super::blocks::Blocks;
use super::geom::{CrossingHit, Segment};
use super::simd::Segment8;
use super::{IndexStats, QueryCounter, SphereIndex};
use crate::math::{Aabb, Vec3};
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
/// Leaf flag in a build node's `b` and in a 4-wide node's `meta`.
const LEAF: u32 = 1 << 31;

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
        self.ordered_crossing(&seg, &s8, root, counter, &mut f);
    }

    fn stats(&self) -> &IndexStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests;
