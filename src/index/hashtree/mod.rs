//! `hashtree`: the paper's tree of hash tables over the centre-split kd-tree.
//!
//! (Design, exactness argument and memory are documented in the section below; the
//! measured figures are in `README`/the bench output.)
//!
//! # Structure
//!
//! The centre-split tree of [`super::split`] gives, per level, a regular grid whose
//! cells are kd cells. A **table** is a sparse grid of the cells of one level `L` inside
//! one kd cell (its *core*, the cell of the table's root node), stored as a hash table
//! keyed by the cell's local linear index. Cells on the border of the core are extended
//! outward to the table's region (for the root table: to infinity), so every point of the
//! region falls in exactly one cell by clamping its coordinates.
//!
//! Every stored cell is one of the fill cases of PAPER.md 3.6:
//!
//! 1. a cell with no sphere anywhere near it is not stored (empty leaf);
//! 2. a cell holding an internal kd node (a sub-tree deeper than `L`) points to a **sub-table**
//!    rooted at that node, built the same way with its own level, recursively;
//! 3. a cell on the level of a non-empty leaf gets an entry with the leaf's spheres;
//! 4. a leaf above the level covers several cells: every cell its spheres' bounds
//!    overlap gets an entry.
//!
//! **Table levels** follow the paper's criterion, *maximal filling by terminal leaves within a
//! depth bound*: for a table whose core is a kd cell of level `C`, the level is the
//! `L` in `C+1 ..= C+D` (`D` = [`BuildOptions::table_depth`], or 16 when 0) that
//! maximises the number of spheres in leaves at or above `L` per table cell they need
//! (a leaf of level `d <= L` occupies `2^(L-d)` cells; a sub-tree crossing `L` needs one
//! cell for its sub-table). Deeper levels resolve more leaves directly but split shallow
//! leaves into more cells; the maximum is where the leaves of the region mostly are.
//!
//! **Buckets** hold 8 keys and 8 entry ids (64 bytes, one cache line). A probe hashes the
//! key (Fibonacci hashing), compares the 8 keys of the bucket at once (`u32x8` equality
//! and a move-mask), and moves to the next bucket only when the bucket is full.
//!
//! # Border spheres (the paper's gap) and exactness
//!
//! A cell lists **every sphere whose bounds overlap it**, not only the spheres whose
//! centres lie in it, with the sphere's data copied into the reference (columns
//! `cx, cy, cz, radius_sq, index, flags`, contiguous per cell, tested 8 at a time). The
//! bounds are the ball's box with the radius inflated by `2^-20` and by a margin of
//! `2^-14` of the scene scale. Cells and bounds are compared through the same monotone
//! quantiser, so a point inside a ball always lands in a cell that lists the ball.
//!
//! Every sphere is *introduced* in one table: the deepest table whose region holds its
//! whole bounds in a single cell that is a sub-table (starting from the root). There it
//! is either **big** (its bounds cover more than 64 cells of the level: it goes to
//! the table's short big list, tested once by every query entering the table) or
//! referenced by every cell of the table its bounds overlap. Where such a cell is a
//! sub-table, the reference is a *pass-through* reference used by segments, and the
//! sphere is also handed down to the sub-table as a *point-only* sphere (referenced by
//! the sub-cells it overlaps, or by the sub-table's point-only big list).
//!
//! * `covering` walks the chain of tables holding `p` (one probe per table), tests each
//!   table's big list and the final cell's list: each covering sphere is on exactly one
//!   list along the chain.
//! * `crossing` clips the segment to the bounds of all spheres, then runs a 3-D DDA
//!   (Amanatides-Woo, in `f64`) over the cells of the root table; in a sub-table cell it
//!   runs the sub-table's DDA over the part of the segment inside the cell, then goes on
//!   in the parent DDA. The sequence of cells of one table's DDA is face-connected and
//!   monotone along each axis, so the cells of a sphere's (box-shaped) range that it
//!   visits are consecutive: a sphere is tested **once**, in the first such cell, and
//!   reported if the canonical test says so. Each reference carries six *face bits*
//!   ("the neighbour across this face is also in the sphere's range"); entering a cell
//!   through a face, only references whose bit for that face is clear are tested. No
//!   per-query memory, no duplicates, whatever the rounding of the DDA.
//! * The margin makes sure a sphere accepted by the canonical test lies in a cell the
//!   DDA visits: the test's rounding moves its decision by at most about
//!   `2 * 2^-24 * |c - o|`, which the margin covers for origins within several hundred
//!   scene diameters of the data. A segment whose origin is farther away (the rounding
//!   bound is checked per query) is answered by a scan of one *home* reference per sphere:
//!   exact, `O(references)`.
//!
//! # Memory
//!
//! References dominate: 21 bytes each (`4 f32 + u32 + u8`), on average
//! `(1 + 2 r / w)^3`-ish per sphere for radius `r` and cell edge `w` on the sphere's
//! level, at most 64 per table a sphere reaches, plus one pass-through reference per
//! overlapped sub-table cell. Entries take 16 bytes, buckets 64 bytes per 8 slots
//! (at `table_load` slots per entry). [`SphereIndex::stats`] counts every buffer.
//!
//! # Complexity
//!
//! Build `O(n log n)` (sorts) plus `O(references)`. `covering`: one probe per table level
//! (usually one or two) and the final cell's list. `crossing`: one probe per visited cell
//! plus one test per sphere whose range the segment crosses.

mod build;
mod query;

use super::geom::CrossingHit;
use super::kdtree::{Columns, Node};
use super::split::Grid;
use super::{BuildOptions, IndexError, IndexStats, QueryCounter, Sphere, SphereIndex};
use crate::math::Vec3;

/// Flag bit of a reference: the group's range in this table holds a sub-table cell, so a
/// run may end early (bits `2a` / `2a + 1` are the face bits).
pub(crate) const HAS_SUB: u8 = 1 << 6;

/// Empty key slot.
pub(crate) const EMPTY: u32 = u32::MAX;

/// `Bucket::count` of a case-2 cell: `Bucket::start` is then its sub-table.
pub(crate) const SUB: u32 = u32::MAX;

/// A bucket: 8 keys and their cells, in one 96-byte block: a cell is its references
/// `start .. start + count` (cases 1, 3, 4), or `count == SUB` and `start` is its
/// sub-table (case 2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C, align(32))]
pub(crate) struct Bucket {
    pub keys: [u32; 8],
    pub start: [u32; 8],
    pub count: [u32; 8],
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
    /// First bucket.
    pub bucket_start: u32,
    /// log2 of the bucket count.
    pub bucket_bits: u32,
    /// Big list: references `big_start .. big_start + big_count`.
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
    /// References: the group's first sphere (padded with 8 entries).
    ref_start: Vec<u32>,
    /// References: the group's number of spheres (padded).
    ref_len: Vec<u32>,
    /// References: group id (padded).
    refs: Vec<u32>,
    /// References: the group's bounds, columns `min x, y, z, max x, y, z` (a copy per
    /// reference so that 8 references are tested by contiguous loads; padded).
    ref_bounds: [Vec<f32>; 6],
    /// References: face bits (bit `2a` / `2a + 1`: the neighbour at `-a` / `+a` is a
    /// cell of the same table that lists the group too; padded).
    ref_flags: Vec<u8>,
    /// Groups: a contiguous range of spheres (a kd leaf, or part of one, split by radius)
    /// with its ball bounds.
    groups: Vec<Node>,
    /// Finest quantised coordinates of each group's bounds: `[lo; 3]`, `[hi; 3]`.
    group_q: Vec<[u64; 6]>,
    /// Sphere columns in group order.
    cols: Columns,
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

impl HashTree {
    /// Per table: `(nesting, core level, level, stored cells, big-list length,
    /// references)`, in table order (for measurements).
    #[doc(hidden)]
    pub fn table_summary(&self) -> Vec<(u32, u32, u32, usize, u32, u64)> {
        let mut cells = vec![0usize; self.tables.len()];
        let mut refs = vec![0u64; self.tables.len()];
        for (ti, t) in self.tables.iter().enumerate() {
            for b in &self.buckets[t.bucket_start as usize..][..1usize << t.bucket_bits] {
                for k in 0..8 {
                    if b.keys[k] != EMPTY {
                        cells[ti] += 1;
                        if b.count[k] != SUB {
                            refs[ti] += b.count[k] as u64;
                        }
                    }
                }
            }
        }
        self.tables
            .iter()
            .enumerate()
            .map(|(i, t)| (t.nesting, t.core_level, t.level, cells[i], t.big_count, refs[i]))
            .collect()
    }
}
