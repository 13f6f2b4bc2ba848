//! `grid`: one uniform grid stored in a hash table, every sphere referenced from each cell
//! its (slightly widened) bounding box overlaps: the design of pbrt-v4's SPPM visible-point
//! grid, with exact cell keys instead of shared buckets, contiguous cell contents and a
//! 3D-DDA for segments.
//!
//! # Design
//!
//! * **Cell size** `h = grid_cell_scale * mean diameter` ([`BuildOptions::grid_cell_scale`],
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
//!   a compressed-sparse-row layout: each cell's references fill whole blocks of 8
//!   (centres, radii and input indices in lanes, 160 bytes), so a cell is one contiguous
//!   run tested 8 spheres at a time ([`super::simd`], bit-identical to the scalar tests)
//!   without indirection. The table is open-addressed with linear probing, 16-byte slots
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
//! temporary 8 or 16 bytes per reference). Memory: 20 bytes per reference plus the
//! padding of each cell to whole blocks (at most 140 bytes per cell), 16 bytes per table
//! slot, 160 per 8 huge spheres. `R` is about `n (1 + d / h)^3` for diameters `d`
//! (8 n when `d = h`), bounded as above. `covering` costs one probe plus the spheres of
//! one cell; `crossing` one probe per cell crossed (at most the sum of the resolutions)
//! plus the spheres referenced there. The uniform grid cannot adapt: dense clusters put
//! many spheres in one cell, sparse regions leave many empty cells on a segment's path.

use super::blocks::{Blocks, W};
use super::geom::{CrossingHit, Segment, clip64};
use super::morton::interleave;
use super::simd::Segment8;
use super::{BuildOptions, IndexError, IndexStats, QueryCounter, Sphere, SphereIndex, vec_bytes};
use crate::math::Vec3;
use crate::sampling::mix64;
use rayon::prelude::*;
use std::time::Instant;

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

/// A table slot: Morton key of the cell, its first reference and count.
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

/// Packs the references of every cell (`cells[c] = (key, first reference)`, the sphere of
/// each reference in `refs`) into whole blocks; returns the blocks and each cell's first
/// block.
fn pack_cells(spheres: &[Sphere], refs: &[u32], cells: &[(u64, u32)]) -> (Blocks, Vec<u32>) {
    let mut first = Vec::with_capacity(cells.len());
    // block `b` holds the references `starts[b] .. starts[b + 1]`
    let mut starts = Vec::with_capacity(refs.len() / W + cells.len() + 1);
    for (c, &(_, r0)) in cells.iter().enumerate() {
        let r1 = cells.get(c + 1).map_or(refs.len() as u32, |e| e.1);
        first.push(starts.len() as u32);
        starts.extend((r0..r1).step_by(W));
    }
    starts.push(refs.len() as u32);
    (Blocks::gather(spheres, refs, &starts), first)
}

/// Packs spheres `ids` into whole blocks.
fn pack_list(spheres: &[Sphere], ids: &[u32]) -> Blocks {
    let mut starts: Vec<u32> = (0..ids.len() as u32).step_by(W).collect();
    starts.push(ids.len() as u32);
    Blocks::gather(spheres, ids, &starts)
}

/// Outcome of one round of the cell-size choice.
enum Round {
    /// The lattice, the grid's spheres, their reference counts, raw bounds and max radius.
    Fits(Lattice, Vec<u32>, Vec<u32>, ([f64; 3], [f64; 3]), f32),
    /// Grow `h` by this factor.
    Grow(f64),
}

fn round(spheres: &[Sphere], n: usize, h: f64) -> Round {
    // spheres that stay in the grid, and their raw bounds
    let grid: Vec<u32> = (0..n as u32)
        .into_par_iter()
        .filter(|&i| (spheres[i as usize].radius as f64) < BIG_RATIO * h)
        .collect();
    if spheres.len() - grid.len() > BIG_CAP {
        return Round::Grow(1.25);
    }
    let id = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3], 0.0f32);
    let (lo, hi, r_max) = grid
        .par_iter()
        .map(|&i| {
            let s = &spheres[i as usize];
            let r = s.radius as f64;
            let c = s.center.to_array().map(|v| v as f64);
            (c.map(|v| v - r), c.map(|v| v + r), s.radius)
        })
        .reduce(
            || id,
            |a, b| {
                (
                    std::array::from_fn(|k| a.0[k].min(b.0[k])),
                    std::array::from_fn(|k| a.1[k].max(b.1[k])),
                    a.2.max(b.2),
                )
            },
        );
    if grid.is_empty() {
        let lat = Lattice {
            origin: [0.0; 3],
            h,
            inv_h: 1.0 / h,
            res: [1; 3],
            pad: 0.0,
        };
        return Round::Fits(lat, grid, Vec::new(), ([0.0; 3], [0.0; 3]), 0.0);
    }
    let ext = (0..3).fold(0.0f64, |m, a| m.max(hi[a] - lo[a]));
    let pad = ((ext + 2.0 * r_max as f64) / 16384.0).clamp(h / 65536.0, h / 16.0);
    let origin = lo.map(|v| v - pad);
    let res: [i64; 3] = std::array::from_fn(|a| {
        let cells = ((hi[a] + pad - origin[a]) / h).ceil();
        if cells >= 1.0 {
            cells.min(1e18) as i64
        } else {
            1
        }
    });
    let res_max = *res.iter().max().unwrap_or(&1);
    if res_max > RES_MAX {
        return Round::Grow((res_max as f64 / RES_MAX as f64 * 1.01).max(1.25));
    }
    let dense = res.iter().map(|&r| r as f64).product::<f64>();
    let dense_cap = 64.0 * n as f64 + 65536.0;
    if dense > dense_cap {
        return Round::Grow((dense / dense_cap).cbrt().max(1.25));
    }
    let lat = Lattice {
        origin,
        h,
        inv_h: 1.0 / h,
        res,
        pad,
    };
    let counts: Vec<u32> = grid
        .par_iter()
        .map(|&i| {
            let s = &spheres[i as usize];
            lat.count(s.center, s.radius) as u32
        })
        .collect();
    let refs: u64 = counts.par_iter().map(|&c| c as u64).sum();
    let ref_cap = (32.0 * n as f64 + 65536.0).min((1u64 << 31) as f64);
    if refs as f64 > ref_cap {
        return Round::Grow((refs as f64 / ref_cap).cbrt().clamp(1.25, 4.0));
    }
    Round::Fits(lat, grid, counts, (lo, hi), r_max)
}

/// A `(cell, sphere)` pair in the sort: one `u64` `(key << bits) | index` when both fit,
/// else a tuple. Both order by (Morton key, index).
trait Pair: Copy + Ord + Send + Sync + Default {
    fn make(key: u64, idx: u32, bits: u32) -> Self;
    fn key(self, bits: u32) -> u64;
    fn idx(self, bits: u32) -> u32;
}

impl Pair for u64 {
    #[inline(always)]
    fn make(key: u64, idx: u32, bits: u32) -> Self {
        key << bits | idx as u64
    }
    #[inline(always)]
    fn key(self, bits: u32) -> u64 {
        self >> bits
    }
    #[inline(always)]
    fn idx(self, bits: u32) -> u32 {
        (self & ((1u64 << bits) - 1)) as u32
    }
}

impl Pair for (u64, u32) {
    #[inline(always)]
    fn make(key: u64, idx: u32, _: u32) -> Self {
        (key, idx)
    }
    #[inline(always)]
    fn key(self, _: u32) -> u64 {
        self.0
    }
    #[inline(always)]
    fn idx(self, _: u32) -> u32 {
        self.1
    }
}

/// The references of the grid spheres sorted by (Morton key, index): the sphere index of
/// every reference, and each cell's key and first reference.
fn sorted_cells(
    spheres: &[Sphere],
    lat: &Lattice,
    grid: &[u32],
    counts: &[u32],
    n: usize,
) -> (Vec<u32>, Vec<(u64, u32)>) {
    let key_bits = 3 * (64 - (lat.res.iter().max().copied().unwrap_or(1) as u64).leading_zeros());
    let idx_bits = 64 - (n as u64).leading_zeros();
    if key_bits + idx_bits <= 64 {
        sorted_cells_as::<u64>(spheres, lat, grid, counts, idx_bits)
    } else {
        sorted_cells_as::<(u64, u32)>(spheres, lat, grid, counts, 0)
    }
}

fn sorted_cells_as<P: Pair>(
    spheres: &[Sphere],
    lat: &Lattice,
    grid: &[u32],
    counts: &[u32],
    bits: u32,
) -> (Vec<u32>, Vec<(u64, u32)>) {
    // chunks of spheres and their disjoint output ranges
    const CH: usize = 4096;
    let total: usize = counts.iter().map(|&c| c as usize).sum();
    let mut pairs = vec![P::default(); total];
    {
        let mut rest: &mut [P] = &mut pairs;
        let mut jobs = Vec::with_capacity(grid.len().div_ceil(CH));
        for (sel, cnt) in grid.chunks(CH).zip(counts.chunks(CH)) {
            let len = cnt.iter().map(|&c| c as usize).sum();
            let (head, tail) = rest.split_at_mut(len);
            jobs.push((head, sel));
            rest = tail;
        }
        jobs.into_par_iter().for_each(|(out, sel)| {
            let mut k = 0;
            for &i in sel {
                let s = &spheres[i as usize];
                let (lo, hi) = lat.span(s.center, s.radius);
                for z in lo[2]..=hi[2] {
                    for y in lo[1]..=hi[1] {
                        for x in lo[0]..=hi[0] {
                            out[k] = P::make(cell_key([x, y, z]), i, bits);
                            k += 1;
                        }
                    }
                }
            }
        });
    }
    pairs.par_sort_unstable();
    let cells = (0..pairs.len())
        .into_par_iter()
        .filter(|&j| j == 0 || pairs[j].key(bits) != pairs[j - 1].key(bits))
        .map(|j| (pairs[j].key(bits), j as u32))
        .collect();
    let mut idx = Vec::with_capacity(pairs.len());
    idx.par_extend(pairs.par_iter().map(|p| p.idx(bits)));
    (idx, cells)
}

impl HashGrid {
    /// Builds the grid.
    ///
    /// # Errors
    /// [`IndexError::Option`] when `grid_cell_scale` or `table_load` is not finite and
    /// positive, and [`super::validate`]'s errors.
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        super::validate(spheres)?;
        for (option, v) in [
            ("grid_cell_scale", opts.grid_cell_scale),
            ("table_load", opts.table_load),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(IndexError::Option {
                    option,
                    expected: "a finite number > 0",
                    found: v.to_string(),
                });
            }
        }
        let t0 = Instant::now();
        let n = spheres.len();
        // mean diameter: fixed-size chunks summed in order (deterministic)
        let sum_d: f64 = spheres
            .par_chunks(65536)
            .map(|c| c.iter().map(|s| 2.0 * s.radius as f64).sum::<f64>())
            .collect::<Vec<f64>>()
            .iter()
            .sum();
        let mean_d = if n > 0 { sum_d / n as f64 } else { 0.0 };
        let (clo, chi) = spheres.iter().fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), s| (lo.min(s.center), hi.max(s.center)),
        );
        let c_ext = if n > 0 {
            (chi - clo).max_element() as f64
        } else {
            0.0
        };
        // at most BIG_CAP spheres may be huge: h > r_(BIG_CAP+1) / BIG_RATIO
        let r_big = if n > BIG_CAP {
            let mut r: Vec<f32> = spheres.par_iter().map(|s| s.radius).collect();
            let k = n - BIG_CAP - 1;
            *r.select_nth_unstable_by(k, f32::total_cmp).1 as f64
        } else {
            0.0
        };
        let mut h = (opts.grid_cell_scale as f64 * mean_d)
            .max(r_big / (BIG_RATIO - 0.5))
            .max(c_ext / 1048576.0);
        if !(h > 0.0 && h.is_finite()) {
            h = if c_ext > 0.0 { c_ext } else { 1.0 };
        }
        let mut rounds = 0;
        let (lat, grid, counts, (raw_lo, raw_hi), r_max) = loop {
            rounds += 1;
            match round(spheres, n, h) {
                Round::Fits(l, g, c, b, r) => break (l, g, c, b, r),
                Round::Grow(f) if rounds < 400 => h *= f,
                // unreachable in practice: h beyond the scene's extent always fits
                Round::Grow(_) => {
                    return Err(IndexError::Option {
                        option: "grid_cell_scale",
                        expected: "a cell size the grid can hold",
                        found: opts.grid_cell_scale.to_string(),
                    });
                }
            }
        };
        let big: Vec<u32> = (0..n as u32)
            .filter(|&i| (spheres[i as usize].radius as f64) >= BIG_RATIO * lat.h)
            .collect();
        let (refs, cell_list) = sorted_cells(spheres, &lat, &grid, &counts, n);
        drop(counts);
        drop(grid);
        let cells = cell_list.len();
        let (blocks, first) = pack_cells(spheres, &refs, &cell_list);
        let load = opts.table_load.max(1.25) as f64;
        let want = ((cells as f64 * load).ceil() as usize).max(cells + 1);
        let n_slots = want;
        let mut slots = vec![
            Slot {
                key: EMPTY,
                start: 0,
                len: 0
            };
            n_slots
        ];
        for (c, &(key, start)) in cell_list.iter().enumerate() {
            let end = cell_list.get(c + 1).map_or(refs.len(), |e| e.1 as usize);
            let mut j = home(key, n_slots);
            while slots[j].key != EMPTY {
                j = if j + 1 == n_slots { 0 } else { j + 1 };
            }
            slots[j] = Slot {
                key,
                start: first[c],
                len: (end - start as usize) as u32,
            };
        }
        let n_refs = refs.len();
        drop(cell_list);
        drop(first);
        drop(refs);
        let mut g = HashGrid {
            lat,
            dom_lo: raw_lo.map(|v| v - lat.pad),
            dom_hi: raw_hi.map(|v| v + lat.pad),
            r_max,
            slots,
            cells,
            blocks,
            big: pack_list(spheres, &big),
            big_len: big.len(),
            radius: spheres.iter().map(|s| s.radius).collect(),
            stats: IndexStats::default(),
        };
        let bytes = vec_bytes(&g.slots) + g.blocks.bytes() + g.big.bytes() + vec_bytes(&g.radius);
        let res = g.lat.res;
        g.stats = IndexStats {
            spheres: n,
            bytes,
            build_time: t0.elapsed(),
            depth: 0,
            nodes: cells,
            details: vec![
                ("cell_size", format!("{:.6e}", g.lat.h)),
                (
                    "cell_per_mean_diameter",
                    format!("{:.3}", if mean_d > 0.0 { g.lat.h / mean_d } else { 0.0 }),
                ),
                ("resolution", format!("{}x{}x{}", res[0], res[1], res[2])),
                ("cells", cells.to_string()),
                ("refs", n_refs.to_string()),
                (
                    "refs_per_sphere",
                    format!("{:.2}", n_refs as f64 / n.max(1) as f64),
                ),
                ("blocks", g.blocks.blocks.len().to_string()),
                ("huge_spheres", g.big_len.to_string()),
                ("slots", n_slots.to_string()),
                ("pad", format!("{:.3e}", g.lat.pad)),
                ("size_rounds", rounds.to_string()),
            ],
        };
        Ok(g)
    }

    /// References `(start, len)` of a cell, if stored.
    #[inline(always)]
    fn lookup(&self, cell: [i64; 3]) -> Option<(usize, usize)> {
        let key = cell_key(cell);
        let n = self.slots.len();
        let mut j = home(key, n);
        loop {
            let s = self.slots[j];
            if s.key == key {
                return Some((s.start as usize, s.len as usize));
            }
            if s.key == EMPTY {
                return None;
            }
            j = if j + 1 == n { 0 } else { j + 1 };
        }
    }

    /// The cell holding `p`, if inside the grid.
    #[inline(always)]
    fn cell_of(&self, p: Vec3) -> Option<[i64; 3]> {
        let mut c = [0i64; 3];
        for (a, ca) in c.iter_mut().enumerate() {
            let x = ((p[a] as f64 - self.lat.origin[a]) * self.lat.inv_h).floor();
            if !(x >= 0.0 && x < self.lat.res[a] as f64) {
                return None;
            }
            *ca = x as i64;
        }
        Some(c)
    }

    /// Calls `hit(hit, block, lane)` for each of the `len` references in the blocks from
    /// `start` that passes the canonical segment test (8-wide); the caller applies the
    /// dedup rule and counts.
    #[inline(always)]
    fn scan_segment(
        &self,
        start: usize,
        len: usize,
        seg: &Segment,
        s8: &Segment8,
        mut hit: impl FnMut(CrossingHit, usize, usize),
    ) {
        for b in start..start + len.div_ceil(W) {
            let (mut m, tp, ds) = self.blocks.test::<true>(b, seg, s8);
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                let h = CrossingHit {
                    index: self.blocks.index[b * W + k],
                    t_proj: tp[k],
                    dist_sq: ds[k],
                };
                hit(h, b, k);
            }
        }
    }

    /// Lowest cell of the widened box of the sphere in lane `k` of block `b` (the same
    /// [`Lattice::span`] as the build).
    #[inline(always)]
    fn lowest_cell(&self, b: usize, k: usize, index: u32) -> [i64; 3] {
        let r = self.radius[index as usize];
        self.lat.span(self.blocks.center(b, k), r).0
    }
}

/// One DDA step: a cell and the parameter interval `[te, tx)` the segment spends in it
/// (`first`: open below; `last`: closed, and open above).
#[derive(Clone, Copy, Debug)]
struct Step {
    cell: [i64; 3],
    te: f64,
    tx: f64,
    first: bool,
    last: bool,
}

impl Step {
    /// True when parameter `tc` belongs to this step (the dedup rule).
    #[inline(always)]
    fn owns(&self, tc: f64) -> bool {
        (self.first || tc >= self.te) && (self.last || tc < self.tx)
    }
}

/// Amanatides-Woo traversal, in `f64`, of the lattice cells in `[lo, hi]` crossed by
/// `o + t d`, `t in [t0, t1]`. Step boundaries are computed from the cell walls (no drift)
/// and forced non-decreasing, so the steps' intervals partition `[t0, t1]`.
struct Dda {
    origin: [f64; 3],
    h: f64,
    o: [f64; 3],
    inv: [f64; 3],
    step: [i64; 3],
    cell: [i64; 3],
    tn: [f64; 3],
    te: f64,
    t1: f64,
    lo: [i64; 3],
    hi: [i64; 3],
    first: bool,
    done: bool,
}

impl Dda {
    fn new(
        lat: &Lattice,
        o: [f64; 3],
        d: [f64; 3],
        t0: f64,
        t1: f64,
        lo: [i64; 3],
        hi: [i64; 3],
    ) -> Self {
        let mut dda = Dda {
            origin: lat.origin,
            h: lat.h,
            o,
            inv: [0.0; 3],
            step: [0; 3],
            cell: [0; 3],
            tn: [f64::INFINITY; 3],
            te: t0,
            t1,
            lo,
            hi,
            first: true,
            done: false,
        };
        for a in 0..3 {
            let q = o[a] + t0 * d[a];
            let c = ((q - lat.origin[a]) * lat.inv_h).floor();
            dda.cell[a] = c.max(lo[a] as f64).min(hi[a] as f64) as i64;
            if d[a] != 0.0 {
                dda.step[a] = if d[a] > 0.0 { 1 } else { -1 };
                dda.inv[a] = 1.0 / d[a];
            }
            dda.tn[a] = dda.wall(a, dda.cell[a]);
        }
        dda
    }

    /// Parameter where the segment leaves cell `c` along axis `a`.
    #[inline(always)]
    fn wall(&self, a: usize, c: i64) -> f64 {
        match self.step[a] {
            1 => (self.origin[a] + (c + 1) as f64 * self.h - self.o[a]) * self.inv[a],
            -1 => (self.origin[a] + c as f64 * self.h - self.o[a]) * self.inv[a],
            _ => f64::INFINITY,
        }
    }

    #[inline(always)]
    fn next_step(&mut self) -> Option<Step> {
        if self.done {
            return None;
        }
        let tn = self.tn;
        let a = if tn[0] <= tn[1] && tn[0] <= tn[2] {
            0
        } else if tn[1] <= tn[2] {
            1
        } else {
            2
        };
        let mut tx = tn[a].max(self.te);
        let nc = self.cell[a] + self.step[a];
        let last = tx >= self.t1 || nc < self.lo[a] || nc > self.hi[a];
        if last {
            tx = self.t1;
        }
        let st = Step {
            cell: self.cell,
            te: self.te,
            tx,
            first: self.first,
            last,
        };
        if last {
            self.done = true;
        } else {
            self.cell[a] = nc;
            self.te = tx;
            self.tn[a] = self.wall(a, nc);
            self.first = false;
        }
        Some(st)
    }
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

impl HashGrid {
    fn grid_crossing<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        seg: &Segment,
        s8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        if seg.is_point() {
            let Some(cell) = self.cell_of(seg.o) else {
                return;
            };
            counter.visit(1);
            if let Some((start, len)) = self.lookup(cell) {
                let nb = len.div_ceil(W);
                self.blocks
                    .crossing::<true, C, F>(start, nb, len as u32, seg, s8, counter, f);
            }
            return;
        }
        let o = seg.o.to_array().map(|v| v as f64);
        let d = seg.d.to_array().map(|v| v as f64);
        let m = (0..3).fold(0.0f64, |m, a| {
            m.max((o[a] - self.dom_lo[a]).abs())
                .max((o[a] - self.dom_hi[a]).abs())
        });
        let big_e = (m + 2.0 * self.r_max as f64) * E_FACTOR;
        let lat = &self.lat;
        let top = lat.res.map(|r| r - 1);
        let (tmin, tmax) = (seg.t_min, seg.t_max);
        // the canonical tc of a hit, as in `Segment::test`
        let tc_of = |tp: f32| tp.max(tmin).min(tmax) as f64;
        if big_e <= 0.5 * lat.pad {
            let Some((t0, t1)) = clip64(o, d, self.dom_lo, self.dom_hi, tmin as f64, tmax as f64)
            else {
                return;
            };
            let mut dda = Dda::new(lat, o, d, t0, t1, [0; 3], top);
            // the next cell's probe is issued before this cell's spheres are tested
            let mut cur = dda.next_step();
            let mut cur_slot = cur.and_then(|s| self.lookup(s.cell));
            while let Some(st) = cur {
                let nxt = dda.next_step();
                let nxt_slot = nxt.and_then(|s| self.lookup(s.cell));
                counter.visit(1);
                if let Some((start, len)) = cur_slot {
                    counter.test(len as u32);
                    self.scan_segment(start, len, seg, s8, |h, _, _| {
                        if st.owns(tc_of(h.t_proj)) {
                            counter.hit();
                            f(h);
                        }
                    });
                }
                cur = nxt;
                cur_slot = nxt_slot;
            }
            return;
        }
        let ec = (big_e / lat.h).ceil() + 1.0;
        if ec > 2.0 {
            // origin far away: scan every reference once, report from the lowest cell
            for s in self.slots.iter().filter(|s| s.key != EMPTY) {
                counter.visit(1);
                counter.test(s.len);
                let (start, len) = (s.start as usize, s.len as usize);
                self.scan_segment(start, len, seg, s8, |h, b, k| {
                    if cell_key(self.lowest_cell(b, k, h.index)) == s.key {
                        counter.hit();
                        f(h);
                    }
                });
            }
            return;
        }
        // widened DDA: each step visits the cells within `ec` of its cell
        let ec = ec as i64;
        let wlo = self.dom_lo.map(|v| v - big_e);
        let whi = self.dom_hi.map(|v| v + big_e);
        let Some((t0, t1)) = clip64(o, d, wlo, whi, tmin as f64, tmax as f64) else {
            return;
        };
        let mut dda = Dda::new(lat, o, d, t0, t1, [-ec; 3], top.map(|t| t + ec));
        while let Some(st) = dda.next_step() {
            let cell = st.cell;
            let blo: [i64; 3] = std::array::from_fn(|a| (cell[a] - ec).max(0));
            let bhi: [i64; 3] = std::array::from_fn(|a| (cell[a] + ec).min(top[a]));
            for z in blo[2]..=bhi[2] {
                for y in blo[1]..=bhi[1] {
                    for x in blo[0]..=bhi[0] {
                        counter.visit(1);
                        let Some((start, len)) = self.lookup([x, y, z]) else {
                            continue;
                        };
                        counter.test(len as u32);
                        self.scan_segment(start, len, seg, s8, |h, b, k| {
                            if !st.owns(tc_of(h.t_proj)) {
                                return;
                            }
                            // report from the first cell of this box the sphere overlaps
                            let lo = self.lowest_cell(b, k, h.index);
                            let own: [i64; 3] = std::array::from_fn(|a| lo[a].max(blo[a]));
                            if own == [x, y, z] {
                                counter.hit();
                                f(h);
                            }
                        });
                    }
                }
            }
        }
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

    fn ids(v: Vec<CrossingHit>) -> Vec<u32> {
        v.into_iter().map(|h| h.index).collect()
    }

    /// Origins near, far (widened DDA) and very far (full scan), directions tiny and huge:
    /// all three segment paths against the oracle, with no duplicates.
    #[test]
    fn all_segment_paths_match_brute() {
        let s = Dataset::Clustered.generate(3000, 4);
        let g = HashGrid::build(&s, &BuildOptions::default()).unwrap();
        let oracle = brute(&s);
        let mut r = Rng::keyed(&[98]);
        for q in 0..4000 {
            let target = s[r.below(s.len() as u32) as usize].center;
            let dir = crate::sampling::uniform_sphere(r.uniform2());
            let dist = [1e-3f32, 10.0, 300.0, 3e3, 1e5, 3e6][q % 6];
            let scale = [1e-20f32, 1.0, 1e15, 3e-7][q / 6 % 4];
            let o = target - dir * dist;
            let d = dir * scale;
            let t1 = 2.0 * dist / scale;
            let mut got: Vec<u32> = Vec::new();
            g.crossing(o, d, 0.0, t1, |h| got.push(h.index));
            let n = got.len();
            got.sort_unstable();
            got.dedup();
            assert_eq!(n, got.len(), "query {q}: duplicates");
            assert_eq!(
                got,
                ids(oracle.crossing_vec(o, d, 0.0, t1)),
                "query {q}: {o:?} {d:?}"
            );
        }
    }

    #[test]
    fn caps_bound_degenerate_sets() {
        let mut r = Rng::keyed(&[5]);
        // tiny radii in a big box: the dense-cell cap raises h
        let tiny: Vec<Sphere> = (0..2000)
            .map(|_| Sphere::new(Vec3::new(r.uniform(), r.uniform(), r.uniform()), 1e-6))
            .collect();
        // many huge spheres: the huge list stays at 64, references bounded
        let mut huge: Vec<Sphere> = (0..2000)
            .map(|i| {
                let c = Vec3::new(r.uniform(), r.uniform(), r.uniform());
                Sphere::new(c, if i % 3 == 0 { 1e3 } else { 1e-3 })
            })
            .collect();
        huge.push(Sphere::new(Vec3::ZERO, 0.0));
        let zero = vec![Sphere::new(Vec3::splat(-3.0), 0.0); 100];
        for set in [&tiny, &huge, &zero] {
            for scale in [1e-3f32, 1.0, 1e3] {
                let o = BuildOptions {
                    grid_cell_scale: scale,
                    ..BuildOptions::default()
                };
                let g = HashGrid::build(set, &o).unwrap();
                let n = set.len();
                let refs: usize = g
                    .stats()
                    .details
                    .iter()
                    .find(|d| d.0 == "refs")
                    .map_or(usize::MAX, |d| d.1.parse().unwrap());
                assert!(refs <= 32 * n + 65536, "{:?}", g.stats());
                assert!(g.big_len <= BIG_CAP);
                let dense: f64 = g.lat.res.iter().map(|&r| r as f64).product();
                assert!(dense <= 64.0 * n as f64 + 65536.0);
                let oracle = brute(set);
                for i in 0..300 {
                    // half the points exactly on centres, so that tiny spheres are hit
                    let p = if i % 2 == 0 {
                        set[r.below(set.len() as u32) as usize].center
                    } else {
                        Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 2.0 - 0.5
                    };
                    assert_eq!(g.covering_vec(p), oracle.covering_vec(p));
                    let d = crate::sampling::uniform_sphere(r.uniform2());
                    assert_eq!(
                        ids(g.crossing_vec(p, d, -1.0, 2.0)),
                        ids(oracle.crossing_vec(p, d, -1.0, 2.0))
                    );
                }
            }
        }
    }

    #[test]
    fn thread_count_gives_the_same_grid() {
        let s = Dataset::Clustered.generate(200_000, 2);
        let run = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| {
                    let g = HashGrid::build(&s, &BuildOptions::default()).unwrap();
                    let slots: Vec<(u64, u32, u32)> =
                        g.slots.iter().map(|s| (s.key, s.start, s.len)).collect();
                    (slots, g.blocks.index.clone(), g.lat.h.to_bits())
                })
        };
        assert!(run(1) == run(2));
    }

    #[test]
    fn rejects_bad_options() {
        for o in [
            BuildOptions {
                grid_cell_scale: 0.0,
                ..BuildOptions::default()
            },
            BuildOptions {
                table_load: f32::NAN,
                ..BuildOptions::default()
            },
        ] {
            assert!(matches!(
                HashGrid::build(&[], &o),
                Err(IndexError::Option { .. })
            ));
        }
    }
}
