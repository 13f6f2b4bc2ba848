//! `grid`: one uniform grid stored in a hash table, every sphere referenced from each cell
//! its (slightly widened) bounding box overlaps: the design of pbrt-v4's SPPM visible-point
//! grid, with exact cell keys instead of shared buckets, contiguous cell contents and a
//! 3D-DDA for segments.
//!
//! # Design
//!
//! * **Cell size** `h = grid_cell_scale * mean diameter` ([`super::BuildOptions::grid_cell_scale`],
//!   default 1), then raised where needed to keep the structure bounded (below). pbrt-v4
//!   uses the largest radius; the mean suits density-adaptive radii, whose spread is wide.
//! * **Huge spheres** (`r >= 32 h`, which would span more than 66 cells per axis) are kept
//!   out of the grid in a separate list that every query tests, so that a few spheres far
//!   larger than the rest neither stretch the grid's box nor flood its cells; `h` is
//!   raised first so that at most 64 spheres are huge. Every other sphere spans at most
//!   66 cells per axis; large but not huge spheres (isolated photons with k-NN radii) stay
//!   in the grid, where they cost references but no per-query tests.
//! * **Bounds on degenerate input**: `h` is multiplied (by at least 1.25, more when a cap
//!   is far off) until the grid has at most `2^21 - 1` cells per axis (keys are 63-bit
//!   Morton codes), at most `64 n + 2^16` cells in its bounding box (this bounds the
//!   DDA's steps), and at most `min(32 n + 2^16, 2^31)` references. Once `h` exceeds
//!   the scene's extent every sphere overlaps at most 8 cells, so the loop ends (it is
//!   also capped at 400 rounds). Equal centres, planes, lines, zero radii, radii from
//!   `1e-6` to `1e3` times the scene and one sphere holding everything all build within
//!   these bounds.
//! * **Rounding**: each sphere's box is widened by
//!   `pad = clamp(2^-14 (D + 2 r_max), h 2^-16, h / 16)` (`D` the grid's extent, `r_max` its
//!   largest radius) before its cell range is computed in `f64`. The canonical tests can
//!   accept a point outside a ball by at most about `u (3 M + 4 r)` per axis
//!   (`u = 2^-24`, `M` the largest per-axis distance from the query origin to the grid's
//!   box); the query computes `E = 2^-20 (M + 2 r_max)`, a bound with a margin of about 5.
//! * **Storage**: cells sorted by Morton code (neighbouring cells are near in memory) in
//!   a compressed-sparse-row layout: each cell's references fill whole blocks of the
//!   layout every structure shares (`blocks.rs`: centres and squared radii in 8
//!   lanes, 128 bytes on two cache lines, padding lanes with a squared radius of `-1`,
//!   input indices in a separate column), so a cell is one contiguous run tested 8
//!   spheres at a time ([`super::simd`], bit-identical to the scalar tests) without
//!   indirection. The far-origin dedup recomputes a sphere's cell span from its radius,
//!   which it reads from a per-sphere radius column (`sqrt(r^2)` need not give `r` back). The table is open-addressed with linear probing, 16-byte slots
//!   (Morton key, first block, count), `max(table_load, 1.25) * cells` slots (at least
//!   one free), hashed with SplitMix64 and mapped onto the table by multiply-shift. The DDA probes the next cell before testing the current one,
//!   so the probe's cache miss overlaps the tests.
//! * **`covering(p)`**: the huge list, then the one cell holding `p`.
//! * **`crossing`**: the huge list, then the segment clipped (in `f64`) to the grid's box
//!   and an Amanatides-Woo DDA in `f64` over the cells it crosses. Each step covers a
//!   parameter interval `[t_enter, t_exit)` (the first open below, the last closed and
//!   open above), and the intervals partition the clipped segment. **Dedup rule**: a
//!   sphere that passes the canonical test in a visited cell is reported only if its
//!   `tc = clamp(t_proj, t_min, t_max)` (the parameter of the segment point nearest its
//!   centre, computed as in the canonical test) lies in that step's interval. That point
//!   lies in the ball up to `E`, so when `E <= pad / 2` (origins within about 32 grid
//!   extents, or `2^15` cells, of the grid) the step's cell references the sphere and the
//!   sphere is reported exactly once, with no per-query state. Farther origins use a
//!   widened DDA: each step visits the cells within `e = ceil(E / h) + 1` of its cell
//!   (clipped to the grid, on the box widened by `E`), and a sphere found in several of
//!   them is reported from the first cell of that box it overlaps (the
//!   componentwise maximum of its own lowest cell and the box's lowest cell). When
//!   `e > 2` every reference is scanned once and a sphere is reported from its lowest
//!   cell only. A zero direction is a point query.
//!
//! # Complexity and memory
//!
//! Build O(n + R log R) for `R` references (sorting the `(cell, sphere)` pairs; a
//! temporary 8 or 16 bytes per reference). Memory: 20 bytes per reference (16 of lanes,
//! 4 of index) plus the padding of each cell to whole blocks (at most 140 bytes per cell),
//! 16 bytes per table slot, 160 per 8 huge spheres and 4 per sphere for the radius
//! column: 343 bytes per sphere on 1e6 clustered spheres. `R` is about `n (1 + d / h)^3` for diameters `d`
//! (8 n when `d = h`), bounded as above. `covering` costs one probe plus the spheres of
//! one cell; `crossing` one probe per cell crossed (at most the sum of the resolutions)
//! plus the spheres referenced there. The uniform grid cannot adapt: dense clusters put
//! many spheres in one cell, sparse regions leave many empty cells on a segment's path.

mod build;
mod query;

use super::blocks::{Blocks, W};
use super::geom::{CrossingHit, Segment};
use super::morton::interleave;
use super::simd::Segment8;
use super::{IndexStats, QueryCounter, SphereIndex};
use crate::math::Vec3;
use crate::sampling::mix64;

/// At most this many spheres are kept out of the grid.
const BIG_CAP: usize = 64;
/// A sphere with `r >= BIG_RATIO * h` would span more than 66 cells per axis.
const BIG_RATIO: f64 = 32.0;
/// Largest resolution per axis (21-bit Morton coordinates).
const RES_MAX: i64 = (1 << 21) - 1;
/// Marks a free table slot (no Morton code of 21-bit coordinates reaches it).
const EMPTY: u64 = u64::MAX;
/// `2^-20`: the factor of the per-query rounding bound `E`.
const E_FACTOR: f64 = 1.0 / 1048576.0;

/// A table slot: Morton key of the cell, its first block and its reference count.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
struct Slot {
    key: u64,
    start: u32,
    len: u32,
}

/// Home slot of `key` in a table of `n` slots (SplitMix64, then multiply-shift onto
/// `0..n`, so any table size works).
#[inline(always)]
fn home(key: u64, n: usize) -> usize {
    ((mix64(key) as u128 * n as u128) >> 64) as usize
}

/// Morton key of a cell (coordinates in `0..2^21`).
#[inline(always)]
fn cell_key(c: [i64; 3]) -> u64 {
    interleave(c.map(|v| v as u64))
}

/// The lattice: origin, cell size, resolution and the widening pad.
#[derive(Clone, Copy, Debug)]
struct Lattice {
    origin: [f64; 3],
    h: f64,
    inv_h: f64,
    res: [i64; 3],
    pad: f64,
}

impl Lattice {
    /// Cell index along `a` of coordinate `x`, clamped to the grid.
    #[inline(always)]
    fn coord(&self, a: usize, x: f64) -> i64 {
        let c = ((x - self.origin[a]) * self.inv_h).floor();
        (c.max(0.0) as i64).min(self.res[a] - 1)
    }

    /// Lowest and highest cells overlapped by the widened box of a sphere (the one formula
    /// used by the build and by the queries' dedup).
    #[inline(always)]
    fn span(&self, c: Vec3, r: f32) -> ([i64; 3], [i64; 3]) {
        let r = r as f64 + self.pad;
        let lo = std::array::from_fn(|a| self.coord(a, c[a] as f64 - r));
        let hi = std::array::from_fn(|a| self.coord(a, c[a] as f64 + r));
        (lo, hi)
    }

    /// Number of cells overlapped by the widened box of a sphere.
    fn count(&self, c: Vec3, r: f32) -> u64 {
        let (lo, hi) = self.span(c, r);
        (0..3).map(|a| (hi[a] - lo[a] + 1) as u64).product()
    }
}

/// Uniform grid in a hash table; see the module docs.
pub struct HashGrid {
    lat: Lattice,
    dom_lo: [f64; 3],
    dom_hi: [f64; 3],
    /// Largest radius of a sphere in the grid.
    r_max: f32,
    slots: Vec<Slot>,
    cells: usize,
    /// The references of every cell, in whole blocks, cells in Morton order.
    blocks: Blocks,
    /// The huge spheres, in whole blocks.
    big: Blocks,
    big_len: usize,
    /// Radius of every input sphere (the far-origin dedup recomputes a sphere's cells).
    radius: Vec<f32>,
    stats: IndexStats,
}

impl SphereIndex for HashGrid {
    fn covering_counted<C: QueryCounter, F: FnMut(u32)>(&self, p: Vec3, counter: &mut C, mut f: F) {
        if !p.is_finite() {
            return;
        }
        if self.big_len > 0 {
            counter.visit(1);
            let nb = self.big_len.div_ceil(W);
            let n = self.big_len as u32;
            self.big
                .covering::<true, C, F>(0, nb, n, p, counter, &mut f);
        }
        if self.cells == 0 {
            return;
        }
        let Some(cell) = self.cell_of(p) else {
            return;
        };
        counter.visit(1);
        if let Some((start, len)) = self.lookup(cell) {
            let nb = len.div_ceil(W);
            self.blocks
                .covering::<true, C, F>(start, nb, len as u32, p, counter, &mut f);
        }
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
        let s8 = Segment8::new(&seg);
        if self.big_len > 0 {
            counter.visit(1);
            let nb = self.big_len.div_ceil(W);
            let n = self.big_len as u32;
            self.big
                .crossing::<true, C, F>(0, nb, n, &seg, &s8, counter, &mut f);
        }
        if self.cells > 0 {
            self.grid_crossing(&seg, &s8, counter, &mut f);
        }
    }

    fn stats(&self) -> &IndexStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests;
