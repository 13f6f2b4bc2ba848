//! Building the grid (see the parent module's docs for the design): the cell size is
//! chosen in rounds against the caps, the `(cell, sphere)` references are sorted by
//! Morton key, packed into whole blocks per cell, and the cells entered in the table.

use super::{BIG_CAP, BIG_RATIO, EMPTY, HashGrid, Lattice, RES_MAX, Slot, cell_key, home};
use crate::index::blocks::{Blocks, W};
use crate::index::{BuildOptions, IndexError, IndexStats, Sphere, vec_bytes};
use crate::math::Vec3;
use rayon::prelude::*;
use std::time::Instant;

/// A lattice that fits the caps, with what the rest of the build needs from its round.
struct Sizing {
    lat: Lattice,
    /// The spheres that stay in the grid (not huge).
    grid: Vec<u32>,
    /// Cells referenced by each of `grid`.
    counts: Vec<u32>,
    /// Raw bounds of the grid's balls (before the pad).
    raw: ([f64; 3], [f64; 3]),
    /// Largest radius in the grid.
    r_max: f32,
    /// Rounds taken.
    rounds: u32,
}

impl HashGrid {
    /// Builds the grid.
    ///
    /// # Errors
    /// [`IndexError::Option`] when `grid_cell_scale` or `table_load` is not finite and
    /// positive, and [`crate::index::validate`]'s errors.
    pub fn build(spheres: &[Sphere], opts: &BuildOptions) -> Result<Self, IndexError> {
        crate::index::validate(spheres)?;
        check_options(opts)?;
        let t0 = Instant::now();
        let n = spheres.len();
        let mean_d = mean_diameter(spheres);
        let h = first_cell_size(spheres, opts, mean_d);
        let Sizing {
            lat,
            grid,
            counts,
            raw: (raw_lo, raw_hi),
            r_max,
            rounds,
        } = choose_lattice(spheres, h, opts)?;
        let big: Vec<u32> = (0..n as u32)
            .filter(|&i| (spheres[i as usize].radius as f64) >= BIG_RATIO * lat.h)
            .collect();
        let (refs, cell_list) = sorted_cells(spheres, &lat, &grid, &counts, n);
        drop(counts);
        drop(grid);
        let (blocks, first) = pack_cells(spheres, &refs, &cell_list);
        let slots = fill_table(&cell_list, &first, refs.len(), opts.table_load);
        let (n_refs, cells) = (refs.len(), cell_list.len());
        drop((refs, cell_list, first));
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
        g.stats = g.build_stats(n, mean_d, n_refs, rounds, t0);
        Ok(g)
    }

    /// What the grid reports about itself.
    fn build_stats(
        &self,
        n: usize,
        mean_d: f64,
        n_refs: usize,
        rounds: u32,
        t0: Instant,
    ) -> IndexStats {
        let bytes = vec_bytes(&self.slots)
            + self.blocks.bytes()
            + self.big.bytes()
            + vec_bytes(&self.radius);
        let (lat, res) = (&self.lat, self.lat.res);
        IndexStats {
            spheres: n,
            bytes,
            build_time: t0.elapsed(),
            depth: 0,
            nodes: self.cells,
            details: vec![
                ("cell_size", format!("{:.6e}", lat.h)),
                (
                    "cell_per_mean_diameter",
                    format!("{:.3}", if mean_d > 0.0 { lat.h / mean_d } else { 0.0 }),
                ),
                ("resolution", format!("{}x{}x{}", res[0], res[1], res[2])),
                ("cells", self.cells.to_string()),
                ("refs", n_refs.to_string()),
                (
                    "refs_per_sphere",
                    format!("{:.2}", n_refs as f64 / n.max(1) as f64),
                ),
                ("blocks", self.blocks.blocks.len().to_string()),
                ("huge_spheres", self.big_len.to_string()),
                ("slots", self.slots.len().to_string()),
                ("pad", format!("{:.3e}", lat.pad)),
                ("size_rounds", rounds.to_string()),
            ],
        }
    }
}

/// `grid_cell_scale` and `table_load` must be finite and positive.
fn check_options(opts: &BuildOptions) -> Result<(), IndexError> {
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
    Ok(())
}

/// Mean sphere diameter (0 for no spheres): fixed-size chunks summed in order, so the
/// result does not depend on the thread count.
fn mean_diameter(spheres: &[Sphere]) -> f64 {
    let sum_d: f64 = spheres
        .par_chunks(65536)
        .map(|c| c.iter().map(|s| 2.0 * s.radius as f64).sum::<f64>())
        .collect::<Vec<f64>>()
        .iter()
        .sum();
    if spheres.is_empty() {
        0.0
    } else {
        sum_d / spheres.len() as f64
    }
}

/// The first cell size tried: `grid_cell_scale` times the mean diameter, raised so that
/// at most [`BIG_CAP`] spheres are huge (`h > r_(BIG_CAP + 1) / BIG_RATIO`) and the
/// centres' extent spans at most `2^20` cells; the extent (or 1) when that is not a
/// positive finite number.
fn first_cell_size(spheres: &[Sphere], opts: &BuildOptions, mean_d: f64) -> f64 {
    let n = spheres.len();
    let (clo, chi) = spheres.iter().fold(
        (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
        |(lo, hi), s| (lo.min(s.center), hi.max(s.center)),
    );
    let c_ext = if n > 0 {
        (chi - clo).max_element() as f64
    } else {
        0.0
    };
    let r_big = if n > BIG_CAP {
        let mut r: Vec<f32> = spheres.par_iter().map(|s| s.radius).collect();
        let k = n - BIG_CAP - 1;
        *r.select_nth_unstable_by(k, f32::total_cmp).1 as f64
    } else {
        0.0
    };
    let h = (opts.grid_cell_scale as f64 * mean_d)
        .max(r_big / (BIG_RATIO - 0.5))
        .max(c_ext / 1048576.0);
    if h > 0.0 && h.is_finite() {
        h
    } else if c_ext > 0.0 {
        c_ext
    } else {
        1.0
    }
}

/// Grows the cell size from `h` until a [`round`] fits every cap (module docs); at most
/// 400 rounds.
///
/// # Errors
/// [`IndexError::Option`] (`grid_cell_scale`) if no size fits in 400 rounds, which
/// cannot happen in practice: a cell larger than the scene always fits.
fn choose_lattice(
    spheres: &[Sphere],
    mut h: f64,
    opts: &BuildOptions,
) -> Result<Sizing, IndexError> {
    let mut rounds = 0;
    loop {
        rounds += 1;
        match round(spheres, h) {
            Round::Fits(sizing) => return Ok(Sizing { rounds, ..sizing }),
            Round::Grow(f) if rounds < 400 => h *= f,
            Round::Grow(_) => {
                return Err(IndexError::Option {
                    option: "grid_cell_scale",
                    expected: "a cell size the grid can hold",
                    found: opts.grid_cell_scale.to_string(),
                });
            }
        }
    }
}

/// The open-addressed table of the cells (`cells[c] = (key, first reference)`, `first[c]`
/// its first block, `n_refs` references in all): `max(load, 1.25) * cells` slots, at
/// least one free, linear probing from [`home`].
fn fill_table(cells: &[(u64, u32)], first: &[u32], n_refs: usize, load: f32) -> Vec<Slot> {
    let load = load.max(1.25) as f64;
    let n_slots = ((cells.len() as f64 * load).ceil() as usize).max(cells.len() + 1);
    let free = Slot {
        key: EMPTY,
        start: 0,
        len: 0,
    };
    let mut slots = vec![free; n_slots];
    for (c, &(key, start)) in cells.iter().enumerate() {
        let end = cells.get(c + 1).map_or(n_refs, |e| e.1 as usize);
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
    slots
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
    /// The lattice fits (`rounds` is left 0).
    Fits(Sizing),
    /// Grow `h` by this factor.
    Grow(f64),
}

/// One round of the cell-size choice at cell size `h`: the huge spheres, the lattice
/// over the others' bounds and their reference counts, checked against the caps of the
/// module docs (at most [`BIG_CAP`] huge spheres, [`RES_MAX`] cells per axis,
/// `64 n + 2^16` cells in the box, `min(32 n + 2^16, 2^31)` references).
fn round(spheres: &[Sphere], h: f64) -> Round {
    let n = spheres.len();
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
        return Round::Fits(Sizing {
            lat,
            grid,
            counts: Vec::new(),
            raw: ([0.0; 3], [0.0; 3]),
            r_max: 0.0,
            rounds: 0,
        });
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
    Round::Fits(Sizing {
        lat,
        grid,
        counts,
        raw: (lo, hi),
        r_max,
        rounds: 0,
    })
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
