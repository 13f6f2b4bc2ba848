//! `hashtree`: multi-level hash tables over compact sphere blocks, exact for any radii.
//!
//! The paper (PAPER.md) overlays hash tables on selected levels of a kd-tree and keeps the
//! kd leaves as the unit of storage. This structure keeps both ideas and changes what
//! decides a level: the *size of the leaf's bounds*, so that every leaf is listed by at
//! most two cells per axis of its table, whatever the radii around it.
//!
//! # Structure
//!
//! * **Blocks (the leaves).** Spheres are grouped by radius class (a factor of 4 in
//!   radius, from the `f32` exponent) and each class is cut by *median splits*: along
//!   the longest axis of the part's box, the lower part the `8 * ceil(n / 16)` centres
//!   nearest to that side, down to parts of at most 8 (a kd-tree with leaves of 8, every
//!   leaf full but one per class). A part whose centres spread (along its widest axis)
//!   over more than the larger of `block_spread` times its smallest radius and
//!   `run_spread` times the median spread of the full parts is halved again: the second
//!   limit keeps blocks full in sparse sets (spacing above the radius, as the camera
//!   points of a reverse-mode volume map are; by the first limit alone those blocks held
//!   1.2 spheres and a map took 658 bytes per sphere). Median parts are compact where
//!   runs of 8 consecutive Morton codes, the rule before 2026-12-18
//!   ([`HashTreeParams::median_blocks`] `false`), straddle the curve's jumps: a point
//!   query tests 7.1 spheres per hit instead of 9.7 on uniform 1e6 and 9.0 instead of
//!   18.4 on the beam set (README, "The hashtree").
//!   A block is 8 lanes of centres and squared radii (`blocks.rs`, the layout the
//!   kd-tree uses too) with its *ball bounds*: the box of its balls, radii inflated by
//!   `2^-20` plus a margin of `2^-14` of the scene scale, rounded outward to `f32`.
//! * **Levels.** Level `l` is a regular grid of cubic cells of edge `w_l = w_0 *
//!   level_ratio^l` over the box of all bounds. A block lives on the first level whose
//!   cell edge is at least the largest edge of its bounds, so it overlaps at most 2 cells
//!   per axis (at most 8 cells) of its level. One quantiser per level and axis,
//!   `q(x) = floor((x - lo) * 64 / w_l)` clamped to `[0, 2^25)`, gives the cell
//!   (`q >> 6`) and a position inside the cell in 1/64ths of its edge; it is monotone, so
//!   a point inside a box is inside the quantised box, and every decision below is
//!   conservative by construction.
//! * **Sparse levels join coarser ones** ([`HashTreeParams::sparse_refs`]). Every
//!   segment runs one walk per level, so a level whose stored cells list few references
//!   costs its walk and its probes for little filtering: from the finest level up, a
//!   level whose cells hold fewer than 48 references on average gives its blocks to the
//!   next coarser occupied level, unless that level's cells would then hold more than
//!   128 (counted before it is built, see `merge_sparse`). A block on a coarser level
//!   than its size asks for still overlaps at most 2 cells per axis there. The sparse
//!   maps gain most: the shipped scenes' reverse-mode volume maps (camera points farther
//!   apart than their radii) go from 2-5 levels to one, their whole segments 1.4 to 3.4
//!   times faster (README, "The hashtree").
//! * **Cells** are stored sparsely in one open-addressing hash table keyed by
//!   `(level, cell)` (64-bit keys, linear probing, at most half full). A cell lists every
//!   block of its level whose bounds overlap it, in chunks of 16 *references*: per
//!   reference the block's bounds quantised to bytes over the window of cells `c - 1 ..
//!   c + 2` around the cell (so the whole box, not only its part inside the cell, is
//!   kept), 6 *face bits* (bit `2a` / `2a + 1`: the block is also listed by the neighbour
//!   cell at `-a` / `+a`) and the block index: 12 bytes. A cell's first chunk also
//!   keeps the union of the cell's byte boxes in its 16 spare bytes (no memory).
//!
//! # Queries
//!
//! * **`covering(p)`**: for each level that holds blocks, one probe of `p`'s cell, a
//!   byte-wise 16-lane comparison of `p`'s quantised position with the references'
//!   boxes, and the 8-lane sphere test of each block that passes. Every block is on one
//!   level and listed once per cell, so nothing is reported twice; candidate blocks are
//!   collected and prefetched in batches before they are tested.
//! * **`crossing(o, d, t_min, t_max)`** by the **block tree** (the default, see
//!   [`HashTreeParams::tree_cells`]): an 8-ary tree over the same blocks (`tree.rs`),
//!   built from the top by median splits of the blocks' centres, with the blocks laid out
//!   in its order. The segment is clipped to the box of all bounds by the kd-tree's slab
//!   test; each node's 8 child boxes are slab-tested at once, the met children of a group
//!   of nodes collected without a branch per child and prefetched before they are tested,
//!   and a met block's 8 spheres tested with its hits written without a branch per lane
//!   (`Blocks::crossing_list`). Every block is one node's child, so every hit is
//!   reported once. On the bench's 1e6 sets this is 1.1 to 2.8 times faster than the
//!   levels' walks below (short to whole segments), and faster on the shipped scenes'
//!   photon maps but for the short segments of a few sparse reverse maps (0.84 to 0.97
//!   of the levels' speed; README, "The hashtree"): a flat level cannot reject a region
//!   with one test, a tree node can.
//! * **`crossing(o, d, t_min, t_max)`** by the **levels** (`tree_cells = inf`, or
//!   chords shorter than `tree_cells` finest cells): the segment is clipped to the box of
//!   all bounds; on each level a 3-D DDA (Amanatides-Woo, in `f64` in the level's quantised space)
//!   visits the cells along it (skipping the coarse cells of `8^3` cells that hold no
//!   stored cell and, inside the others, probing only the cells their 512 occupancy bits
//!   mark as stored). A block's cells form a box and the DDA path is monotone
//!   along every axis, so the path meets the block's cells in one run of consecutive
//!   cells; the block is tested in the run's first cell only: entering a cell through a
//!   face, references whose face bit for that face is set were tested in the previous
//!   cell and are skipped (*de-duplication by faces*: no per-query memory, no pending
//!   hits). In the run's first cell the whole quantised box (which the window keeps) is
//!   tested against the segment, then the block's spheres. The box test is the `f32`
//!   slab test against the whole segment, 8 references per step; in a cell where the
//!   rest of the segment from the cell's entry spans at most 40 quanta (a segment's last
//!   cells, short segments) it is a *byte filter* instead: the chord from the entry to
//!   where it leaves the union of the cell's boxes (kept in the first chunk) is cut into
//!   2 pieces, each rounded outward to a byte box, and 16 references are compared with
//!   both by byte subtractions (no conversions; conservative: a run starts at this cell,
//!   so its block's hits lie beyond the entry). Hits are reported at once, each exactly
//!   once, level by level in DDA order.
//!
//! # Exactness
//!
//! Membership is decided by the canonical tests ([`super::geom`]) only. The point query
//! needs no margin (a point in a ball is in its bounds, hence in the quantised box of the
//! cell it falls in). For segments the canonical test decides with rounded arithmetic;
//! the margin of the bounds covers that error (and the `f64` DDA's, far smaller) for an
//! origin within about 80 scene diameters of the centre box, checked per query as the
//! kd-tree does (the block tree's boxes are the blocks' bounds and their unions, tested by
//! the kd-tree's own slab test, so the kd-tree's argument covers it unchanged); a hit
//! sphere's nearest segment point then lies inside its block's bounds
//! by the margin, so the DDA visits a cell listing the block, at or after the first cell
//! of the block's run, and the box test there passes: the slab test is padded by a
//! quarter of a quantum, the byte filter's pieces too (and rounded outward). A segment
//! from farther away is answered by testing every block once (exact, `O(n)`).
//!
//! # Memory and cost
//!
//! Sphere blocks: 160 bytes per 8 spheres (20 per sphere at full lanes). References: 12
//! bytes each, at most 8 per block and in practice 3-5, padded to 16 per cell. Hash
//! slots: 16 bytes each, at least 2 per cell. The block tree: 196 bytes per node, about
//! one node per 7 blocks (3.5 bytes per sphere). [`SphereIndex::stats`] counts every buffer
//! (the bench tables give 30-45 bytes per sphere). Build: a parallel sort of the spheres
//! and one of the references, `O(n log n)`, deterministic for any thread count. A point
//! query costs one probe per occupied level plus one byte comparison per 16 references of
//! its cells; a segment costs one 8-wide slab test per tree node whose box it meets (by
//! the levels: one probe per cell it crosses on each level).

mod build;
mod query;
mod tree;

use super::blocks::Blocks;
use super::geom::CrossingHit;
use super::{BuildOptions, IndexError, IndexStats, PacketRay, QueryCounter, Sphere, SphereIndex};
use crate::math::Vec3;

/// References per chunk.
pub(crate) const CH: usize = 16;

/// Quantum bits per cell edge: a cell is `2^SUB_BITS` quanta wide.
pub(crate) const SUB_BITS: u32 = 6;

/// Largest quantised coordinate plus one (`2^25`: cells below `2^19` per axis).
pub(crate) const Q_LIMIT: u64 = 1 << 25;

/// Coarse cells (occupancy, for the segment DDA's skips) are `2^COARSE_BITS` cells per
/// axis.
pub(crate) const COARSE_BITS: u32 = 3;

/// Words of a coarse cell's occupancy bits (one bit per cell).
pub(crate) const OCC_WORDS: usize = (1 << (3 * COARSE_BITS)) / 64;

/// Which cells of a coarse cell are stored (bit [`build::occupancy_bit`]).
pub(crate) type Occupancy = [u64; OCC_WORDS];

/// Key bit of a coarse cell.
pub(crate) const COARSE_KEY: u64 = 1 << 63;

/// Empty hash slot.
pub(crate) const EMPTY_KEY: u64 = u64::MAX;

/// Sixteen references of one cell: byte boxes, face bits and block indices (192 bytes,
/// three cache lines: the boxes, then the face bits and the first 8 block indices, then
/// the other 8).
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct Chunk {
    /// Lower corner per axis, in quanta from the window's origin (cell `c - 1`).
    pub lo: [[u8; CH]; 3],
    /// Upper corner (inclusive quantum).
    pub hi: [[u8; CH]; 3],
    /// Face bits per lane.
    pub face: [u8; CH],
    /// In a cell's first chunk: the union of all the cell's byte boxes (bytes 0-2 its
    /// lower corner, 3-5 its upper one; the segment filter clips to it); zero elsewhere.
    pub union: [u8; CH],
    /// Block per lane.
    pub block: [u32; CH],
}

/// A hash slot: a cell's key and its references.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(C)]
pub(crate) struct Slot {
    pub key: u64,
    /// First chunk.
    pub chunk: u32,
    /// References.
    pub count: u32,
}

/// One level: its quantiser.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Level {
    /// Level number (part of the key).
    pub id: u32,
    /// Quanta per world unit (`64 / cell edge`).
    pub scale: f64,
    /// `1 / scale`.
    pub inv_scale: f64,
    /// Blocks on the level.
    pub blocks: u32,
    /// The box of the level's block bounds (points outside skip the level; segments are
    /// clipped to it).
    pub lo: [f64; 3],
    pub hi: [f64; 3],
}

/// The multi-level hash tables (see the module docs).
#[derive(Clone, Debug)]
pub struct HashTree {
    /// The box of all bounds, as `f64`: its lower corner is the origin of every level's
    /// quantiser and of the directory; segments are clipped to it.
    clip_lo: [f64; 3],
    clip_hi: [f64; 3],
    /// Occupied levels, finest first.
    levels: Vec<Level>,
    slots: Vec<Slot>,
    slot_bits: u32,
    chunks: Vec<Chunk>,
    /// Per stored coarse cell (its slot's `chunk`), which of its cells are stored: the
    /// segment walk probes only those.
    occupancy: Vec<Occupancy>,
    blocks: Blocks,
    /// The 8-ary tree over the blocks (long segments walk it instead of the levels).
    tree: tree::BlockTree,
    /// Segments whose chord inside the box of all bounds is at least this long (world
    /// units) walk the tree ([`HashTreeParams::tree_cells`]).
    tree_chord: f32,
    /// Directory: a dense `dir_n^3` grid over the box of all bounds; bit `l` of a cell's
    /// mask is set when a block of level `l` overlaps it (a point query probes only
    /// those levels).
    dir: Vec<u64>,
    dir_n: u32,
    dir_scale: [f64; 3],
    /// Centre box and scale for the per-query rounding bound.
    c_lo: [f64; 3],
    c_ext: [f64; 3],
    scale_len: f64,
    margin: f64,
    stats: IndexStats,
}

/// Tuning knobs of the build (defaults in [`HashTreeParams::default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HashTreeParams {
    /// Ratio of consecutive levels' cell edges (`> 1`; default 2).
    pub level_ratio: f64,
    /// A block lives on the first level whose cell edge is at least `cell_factor` times
    /// the largest edge of its bounds (`>= 1`, default 1: at most 2 cells per axis).
    pub cell_factor: f64,
    /// Spheres are first grouped by radius class (factor 4); false: one group.
    pub radius_classes: bool,
    /// A block's centres spread over at most `block_spread` times its smallest radius
    /// (median blocks; Morton runs: its first radius) along an axis (default 2; `inf`:
    /// always 8 spheres) ...
    pub block_spread: f64,
    /// ... or, if that is larger, `run_spread` times the median spread of the full
    /// blocks (median blocks) or of runs of 8 consecutive centres (Morton runs)
    /// (default 2; 0: the radius rule alone).
    pub run_spread: f64,
    /// A level with less than this share of the blocks is merged into the next coarser
    /// occupied one (default 0.03; 0: every level kept).
    pub min_level_share: f64,
    /// Blocks by median splits within each radius class (along the longest axis of the
    /// part's box, the lower part a multiple of 8, down to 8 spheres; a part that spreads
    /// past the `block_spread` / `run_spread` limits is halved further) instead of runs
    /// of the Morton order (default true).
    pub median_blocks: bool,
    /// A level whose stored cells hold fewer than this many references on average gives
    /// its blocks to the next coarser occupied level, finest first (default 48; 0: off)
    /// ...
    pub sparse_refs: f64,
    /// ... if that level's cells then hold at most this many on average (default 128).
    pub sparse_cap: f64,
    /// Segments whose chord inside the box of all bounds spans at least this many cell
    /// edges of the finest occupied level walk the block tree instead of the levels
    /// (default 0: every segment, the fastest for every segment length on the bench's
    /// sets and the shipped scenes' maps but short ones on a few sparse maps; `inf`:
    /// none, the rule before 2026-12-18 evening).
    pub tree_cells: f64,
}

impl Default for HashTreeParams {
    fn default() -> Self {
        Self {
            level_ratio: 2.0,
            cell_factor: 1.0,
            radius_classes: true,
            block_spread: 2.0,
            run_spread: 2.0,
            min_level_share: 0.03,
            median_blocks: true,
            sparse_refs: 48.0,
            sparse_cap: 128.0,
            tree_cells: 0.0,
        }
    }
}

impl HashTree {
    /// Builds the structure with the default [`HashTreeParams`].
    ///
    /// # Errors
    /// Non-finite or negative sphere data, a `table_load` outside `(0, 64]` (slots per
    /// stored cell; every probe sequence keeps a free slot whatever the load).
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        Self::build_with(spheres, opts, &HashTreeParams::default())
    }

    /// Builds the structure with explicit tuning parameters (for measurements).
    ///
    /// # Errors
    /// As [`HashTree::build`]; parameters out of range too.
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
mod tests;
