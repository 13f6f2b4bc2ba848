//! `hashtree`: the paper's tree of hash tables over the centre-split kd-tree, exact for any
//! radii.
//!
//! # Structure
//!
//! * **Tree and groups.** The centre-split tree of [`super::split`] with leaves of at most
//!   `leaf_factor * max_leaf` spheres ([`HashTreeParams::leaf_factor`], 4 by default).
//!   Each leaf's spheres, sorted by radius, form one or more *groups*: a new group starts
//!   where a radius exceeds twice the group's first radius plus the leaf's centre spread,
//!   so one huge sphere does not inflate the bounds of its small neighbours. A group is a
//!   contiguous slice of the sphere columns (`cx, cy, cz, radius_sq, index`) with *ball
//!   bounds*: the box of its balls, radii inflated by `2^-20` plus a margin of `2^-14` of
//!   the scene scale, rounded outward to `f32`.
//! * **Tables.** Every level of the split tree is a regular grid (kd cells), and one
//!   quantiser gives every level's cell of a point by shifts, so the levels nest exactly.
//!   A table is a sparse grid of the cells of one level `L` inside one kd cell (its
//!   *core*, the cell of the table's root node), stored as a hash table keyed by the
//!   cell's local index. Cells on the core's border extend outward to the table's
//!   region (for the root table: to infinity): every point of the region falls in
//!   exactly one cell by clamping.
//! * **The four fill cases** (PAPER.md 3.6), for each cell of `L` in the core:
//!   1. nothing near it: not stored;
//!   2. it holds an internal kd node whose sub-tree goes deeper and holds more than
//!      `absorb * leaf` spheres: the cell points to a **sub-table** rooted at that node
//!      (built the same way, with its own level, recursively; a smaller sub-tree is
//!      *absorbed*: its spheres stay in the cell);
//!   3. it is the cell of a non-empty leaf on level `L`: it lists the leaf's groups;
//!   4. a leaf above `L` covers several cells: each cell its groups overlap lists them.
//! * **Table levels: maximal filling by terminal leaves within a depth bound.** For a
//!   table whose core is on level `C`, `L` is the level in `C + 1 ..= C + D` (`D` =
//!   [`BuildOptions::table_depth`], or [`HashTreeParams::auto_table_depth`] = 16 when it
//!   is 0) that maximises the *filling*: spheres in leaves at or above `L` per cell they
//!   need on `L` (a leaf of level `d <= L` needs `2^(L-d)` cells, a sub-tree crossing `L`
//!   one cell). Deeper levels resolve more leaves directly but split the shallow ones
//!   into more cells; the maximum is where the region's leaves mostly are (uniform data:
//!   one table; clustered data: a root table on the background's level and one or two
//!   levels of sub-tables for the clusters). Fixed levels and depth bounds 6, 9 and 12
//!   were measured against it (`examples/index_quick.rs`); none was better overall.
//! * **Buckets** hold 8 keys and their cells in 96 bytes (`keys`, then `start` and
//!   `count` of the cell's references, or the sub-table). A probe hashes the key
//!   (Fibonacci hashing), compares the bucket's 8 keys at once (`wide::u32x8` equality and
//!   a move-mask) and goes on to the next bucket only when the bucket is full. A table
//!   has at least `table_load` slots per cell, and always one free slot.
//!
//! # Border spheres (the paper's gap)
//!
//! A cell lists **every group whose bounds overlap it**, not only the groups of the leaf
//! it belongs to: the query point or segment may reach a sphere whose centre lies in a
//! neighbouring leaf or in an empty cell. A reference carries a copy of its group's
//! bounds (so 8 references are bounds-tested by contiguous 8-wide loads), the group's
//! sphere range, its id and 6 *face bits* (bit `2a` / `2a + 1`: the neighbour cell at
//! `-a` / `+a` is a cell of the same table that lists the group too): 37 bytes.
//! Cells and bounds go through the same monotone quantiser, so a point inside a ball
//! always lands in a cell that lists the ball's group. A table lists every group
//! overlapping its region; in a case-2 cell the group is handed down to the sub-table.
//! A group whose bounds cover more than [`HashTreeParams::big_cells`] (512) cells of a
//! table's level goes to the table's **big list** instead (tested by every query that
//! enters the table); per table the threshold is lowered until the references fit a
//! budget of [`HashTreeParams::budget`] (32) per group, which bounds the memory.
//!
//! # Queries
//!
//! * **`covering(p)`** walks the chain of tables holding `p` (one probe each; usually one
//!   or two), tests the big lists on the way and the final cell's list: the bounds of 8
//!   references at once, then the spheres of each group whose bounds hold `p`, 8 at a
//!   time. Each covering sphere's group is on exactly one of these lists. The groups
//!   that pass are collected in batches of 16; a batch's sub-boxes and then the sphere
//!   blocks they select are prefetched before they are tested, so the misses of the
//!   chain reference -> group -> block overlap across groups (measured with
//!   `examples/ht_cmp.rs` on 1M spheres: the hashtree/kd-tree time ratio of point
//!   queries improved by 15-20% on every dataset).
//! * **`crossing(o, d, t_min, t_max)`** clips the segment to the bounds of all groups and
//!   runs a 3-D DDA (Amanatides-Woo, in `f64`) over the cells of the root table; in a
//!   case-2 cell it runs the sub-table's DDA over the part of the segment inside the cell
//!   (PAPER.md 4.2), then goes on in the parent DDA. Each cell owns a parameter interval
//!   of the segment, `[t at entry, t at exit)`, the first and last cells extended to
//!   `-inf` and `+inf`: the intervals partition the line.
//!   The DDA's cells in one table form a face-connected path that is monotone along each
//!   axis, so the cells of a group's (box-shaped) range that it visits, until it meets a
//!   case-2 cell, are consecutive: a **run**. A group is tested once per run, in the run's
//!   first cell: entering a cell through a face, only references whose face bit for that
//!   face is clear are tested (all of them in a pass's first cell). A hit is reported by
//!   the run whose interval holds `tc`, the canonical clamped parameter
//!   `clamp(t_proj, t_min, t_max)` (the point of the segment nearest the centre, which
//!   lies in the ball): at once if `tc` lies in the run's first cell; else, if the group's
//!   range in this table holds no case-2 cell, when `tc` is before the run's end (the
//!   first wall of the range ahead, computed by the same function as the DDA's walls);
//!   else it waits in a fixed buffer of pending hits until the DDA reaches `tc`'s cell
//!   along cells that list the group (a full buffer walks ahead instead). The groups a
//!   cell selects are tested in batches of 16 with the same prefetching as the point
//!   query (short segments: about 10% better ratio, long ones unchanged). Big lists are
//!   tested when a pass enters the table and report `tc` in the pass's interval. Every
//!   hit is reported exactly once: `tc` lies in exactly one cell, that cell lists the
//!   group (below), and exactly one run covers it. No per-query memory beyond a fixed
//!   stack buffer, whatever the rounding of the DDA.
//!
//! # Exactness
//!
//! Decisions use the canonical tests ([`super::geom`]); pruning and cells must only be
//! conservative. The canonical segment test decides with rounded arithmetic whose error
//! is at most about `2 * 2^-24 * |c - o|` in position, and the `f32` slab test of the
//! group bounds adds about `3 * 2^-24 * |bounds - o|`. The margin covers both for an
//! origin within about 80 scene diameters of the centre box (checked per query); a hit
//! then lies in a cell the DDA visits that lists its group, and in the bounds tested. A
//! segment from farther away is answered by testing every sphere once (exact, `O(n)`).
//! The point query needs no margin: a point inside a ball is inside its bounds.
//!
//! # Memory
//!
//! Sphere columns: 20 bytes per sphere. Groups: 80 bytes each (bounds, range, quantised
//! bounds). References: 37 bytes each; a group of cell size `w` and bounds of size `b`
//! is listed by about `(b / w + 1)^3` cells (measured: 26 per group on 1M clustered
//! spheres at the default options, 1.2 per sphere), at most
//! `max(budget * groups, big-list size)` per table. Buckets: 96 bytes per 8 slots.
//! Measured totals are 40-70 bytes per sphere (see the bench tables);
//! [`SphereIndex::stats`] counts every buffer.
//!
//! # Complexity
//!
//! Build `O(n log n)` (sorts) plus `O(references)`, parallel and deterministic. `covering`:
//! one probe per table level and one 8-wide bounds test per 8 references of the final
//! cell. `crossing`: one probe per visited cell, one bounds test per run start and one
//! test per sphere of each group whose bounds the segment meets.

mod build;
mod query;

use super::blocks::Blocks;
use super::geom::CrossingHit;
use super::kdtree::Node;
use super::split::Grid;
use super::{BuildOptions, IndexError, IndexStats, QueryCounter, Sphere, SphereIndex};
use crate::math::Vec3;

/// Flag bit of a reference: the group's range in this table holds a sub-table cell, so a
/// run may end early (bits `2a` / `2a + 1` are the face bits).
pub(crate) const HAS_SUB: u8 = 1 << 6;

/// Empty key slot.
pub(crate) const EMPTY: u32 = u32::MAX;

/// Bit of [`Bucket::vals`] marking a case-2 cell: the other bits are its sub-table.
pub(crate) const SUB: u32 = 1 << 31;

/// Largest number of blocks (sub-boxes) of a group.
pub(crate) const SUBS: usize = 4;

/// A bucket: 8 keys and their cells in one 64-byte line. `vals[k]` is the first
/// [`RefBlock`] of the cell's references (cases 1, 3, 4), or [`SUB`]` | table` for a
/// case-2 cell.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(64))]
pub(crate) struct Bucket {
    pub keys: [u32; 8],
    pub vals: [u32; 8],
}

/// Eight references of one cell (or big list) in lanes, 256 bytes (four cache lines):
/// the first line holds the face bits and group ids (all that a cell entered through a
/// face needs to find its run starts), the other three the copied group bounds.
/// A cell's references fill whole blocks; `count` (in its first block) is their number.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct RefBlock {
    /// Face bits and [`HAS_SUB`] per lane.
    pub flags: [u8; 8],
    /// References of the cell (valid in the cell's first block).
    pub count: u32,
    pub _pad: [u32; 5],
    /// Group per lane.
    pub group: [u32; 8],
    /// The group's bounds per lane, per axis.
    pub lo: [[f32; 8]; 3],
    pub hi: [[f32; 8]; 3],
}

/// A group's blocks and their ball bounds (the *sub-boxes*, tested 4 at a time).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct Group {
    /// Sub-box `j` is `[lo[a][j], hi[a][j]]` per axis (`j < nblocks`).
    pub lo: [[f32; SUBS]; 3],
    pub hi: [[f32; SUBS]; 3],
    /// First block.
    pub block: u32,
    /// Blocks (`1..=SUBS`).
    pub nblocks: u32,
    /// Spheres (every block but the last is full).
    pub count: u32,
}

/// One hash table: a sparse grid of one level's cells inside a kd cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Table {
    /// Finest quantised coordinate `>> shift` = this level's coordinate.
    pub shift: [u32; 3],
    /// Level coordinate of the core's first cell.
    pub base: [u64; 3],
    /// Cells per axis minus one (clamp bound).
    pub dims_m1: [u32; 3],
    /// Bit offset of each local coordinate in the key.
    pub key_shift: [u32; 3],
    /// Cell edge per axis (world units).
    pub width: [f64; 3],
    /// Bounds of every group the table lists (a pass is clipped to them).
    pub clip_lo: [f64; 3],
    pub clip_hi: [f64; 3],
    /// First bucket.
    pub bucket_start: u32,
    /// log2 of the bucket count.
    pub bucket_bits: u32,
    /// Big list: `big_count` references from reference block `big_start`.
    pub big_start: u32,
    pub big_count: u32,
    /// kd level of the cells.
    pub level: u32,
    /// kd level of the core.
    pub core_level: u32,
    /// Nesting depth (root = 0).
    pub nesting: u32,
}

/// The tree of hash tables (see the module docs).
#[derive(Clone, Debug)]
pub struct HashTree {
    grid: Grid,
    tables: Vec<Table>,
    buckets: Vec<Bucket>,
    /// References, cell by cell in whole blocks.
    refs: Vec<RefBlock>,
    /// Groups: their blocks and sub-boxes.
    groups: Vec<Group>,
    /// Bounds of each group (the union of its sub-boxes; `a` = first block, `b` =
    /// spheres): the scalar path's bounds tests.
    bounds: Vec<Node>,
    /// Finest quantised coordinates of each group's bounds: `[lo; 3]`, `[hi; 3]`.
    group_q: Vec<[u64; 6]>,
    /// Sphere data in blocks of 8, group by group.
    blocks: Blocks,
    /// Bounds of every sphere's inflated box: segments are clipped to it.
    clip_lo: [f64; 3],
    clip_hi: [f64; 3],
    empty: bool,
    /// Capacity of the pending buffer of a segment query.
    pending_cap: usize,
    stats: IndexStats,
}

/// Internal tuning knobs of the build (defaults in [`HashTreeParams::default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HashTreeParams {
    /// A sphere whose bounds overlap more than this many cells of a table's level goes
    /// to the table's big list.
    pub big_cells: u64,
    /// Depth bound of a table when [`BuildOptions::table_depth`] is 0.
    pub auto_table_depth: u32,
    /// Fixed table level offset (levels below the core) instead of the filling
    /// criterion; 0 = use the criterion.
    pub fixed_levels: u32,
    /// A sub-tree crossing a table's level with at most `absorb * max_leaf` spheres
    /// stays in its cell instead of getting a sub-table.
    pub absorb: u32,
    /// Reference budget of a table, per group overlapping it: when the groups' cell
    /// counts would exceed it, the big-list threshold of that table is lowered.
    pub budget: u32,
    /// The hashtree's kd leaves (its groups) hold up to `leaf_factor * max_leaf` spheres:
    /// its bounds tests run 8 groups at a time and each group is one contiguous slice,
    /// so larger groups than the kd-tree's pay off (measured: 4, i.e. 32 at the default
    /// `max_leaf`).
    pub leaf_factor: u32,
    /// Capacity (at most 64) of a segment query's buffer of pending hits; when it is full,
    /// a hit is resolved by walking ahead along the DDA instead (same result, slower).
    pub pending: usize,
}

impl Default for HashTreeParams {
    fn default() -> Self {
        Self {
            big_cells: 512,
            auto_table_depth: 16,
            fixed_levels: 0,
            absorb: 4,
            budget: 32,
            leaf_factor: 4,
            pending: 64,
        }
    }
}

impl HashTree {
    /// Builds the structure with the default [`HashTreeParams`].
    ///
    /// # Errors
    /// Non-finite or negative sphere data, `max_leaf == 0`, a `table_load` that is not a
    /// positive finite number, `table_depth > 31`, or more than `2^31 - 1` spheres.
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        Self::build_with(spheres, opts, &HashTreeParams::default())
    }

    /// Builds the structure with explicit tuning parameters (for measurements).
    ///
    /// # Errors
    /// As [`HashTree::build`]; `big_cells == 0` is rejected too.
    pub fn build_with(
        spheres: &[Sphere],
        opts: &BuildOptions,
        params: &HashTreeParams,
    ) -> Result<Self, IndexError> {
        build::build(spheres, opts, params)
    }
}

impl SphereIndex for HashTree {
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
mod tests;
