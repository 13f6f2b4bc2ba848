//! Building the multi-level hash tables (see the parent module's docs).

use super::tree::BlockTree;
use super::{
    CH, COARSE_BITS, COARSE_KEY, Chunk, EMPTY_KEY, HashTree, HashTreeParams, Level, OCC_WORDS,
    Occupancy, Q_LIMIT, SUB_BITS, Slot,
};
use crate::index::blocks::{Blocks, W};
use crate::index::kdtree::{f32_down, f32_up};
use crate::index::morton::{interleave, morton};
use crate::index::split::Grid;
use crate::index::{BuildOptions, IndexError, IndexStats, Sphere, validate, vec_bytes};
use crate::math::{Aabb, Vec3};
use rayon::prelude::*;
use std::time::Instant;

/// Most levels (the level number takes 6 bits of a key).
const MAX_LEVELS: u32 = 63;

/// Cells per axis of the finest level at most (`2^19`, 19 bits of a key per axis).
const MAX_CELLS: f64 = (1u64 << 19) as f64;

/// A chunk with no reference.
const EMPTY_CHUNK: Chunk = Chunk {
    lo: [[u8::MAX; CH]; 3],
    hi: [[0; CH]; 3],
    face: [0; CH],
    union: [0; CH],
    block: [u32::MAX; CH],
};

/// The slot of a key (at least 3 bits of slots): the Fibonacci hash of the key of its
/// 2 x 2 x 2 tile picks a bucket of 8 slots and the cell's place in the tile the slot in
/// it, so the cells of one tile share two cache lines of slots (neighbouring queries reuse
/// them). A taken slot sends the probe to the same place of the next bucket.
#[inline(always)]
pub(crate) fn hash(key: u64, bits: u32) -> usize {
    const LOW: u64 = (1 << 38) | (1 << 19) | 1;
    let low = key & LOW;
    let place = ((low >> 36) | (low >> 18) | low) & 7;
    if bits <= 3 {
        return place as usize;
    }
    let tile = key & !LOW;
    let h = tile.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - (bits - 3));
    ((h << 3) | place) as usize
}

/// The key of cell `c` of level `level`.
#[inline(always)]
pub(crate) fn key(level: u32, c: [u64; 3]) -> u64 {
    ((level as u64) << 57) | (c[0] << 38) | (c[1] << 19) | c[2]
}

/// The quantised coordinate of `x` on a level: `floor((x - lo) * scale)` clamped to
/// `[0, Q_LIMIT)`. Monotone non-decreasing in `x` (NaN maps to 0).
#[inline(always)]
pub(crate) fn quant(x: f64, lo: f64, scale: f64) -> u64 {
    quant_scaled((x - lo) * scale)
}

/// `floor(v)` clamped to `[0, Q_LIMIT)` (NaN to 0): the quantiser on an already scaled
/// coordinate.
#[inline(always)]
pub(crate) fn quant_scaled(v: f64) -> u64 {
    floor_clamped(v, Q_LIMIT - 1)
}

/// `floor(v)` clamped to `[0, max]` (NaN to 0; `max < 2^53`). Clamped in `f64` before
/// the conversion, so that it is the one-instruction signed conversion and not the
/// branchy unsigned one (exact: the clamped value is an integer of at most `max`;
/// measured 2026-12-18: a point query on a reverse camera map 1598 to 1166
/// instructions, the quantiser and the directory cell both converted this way).
#[inline(always)]
fn floor_clamped(v: f64, max: u64) -> u64 {
    let v = v.floor();
    if v >= 0.0 {
        v.min(max as f64) as i64 as u64
    } else {
        0
    }
}

/// The directory cell of `x` along one axis: `floor((x - lo) * scale)` clamped to
/// `[0, n)` (monotone, so a point inside a box falls in one of the box's directory cells).
#[inline(always)]
pub(crate) fn dir_cell(x: f64, lo: f64, scale: f64, n: usize) -> usize {
    floor_clamped((x - lo) * scale, n as u64 - 1) as usize
}

/// The cell of a key (the inverse of [`key`] given the level).
#[inline(always)]
fn cell_of_key(k: u64) -> [u64; 3] {
    const M: u64 = (1 << 19) - 1;
    [(k >> 38) & M, (k >> 19) & M, k & M]
}

/// The bit of cell `c` in its coarse cell's [`Occupancy`] (`x` major).
#[inline(always)]
pub(crate) fn occupancy_bit(c: [u64; 3]) -> usize {
    let m = (1u64 << COARSE_BITS) - 1;
    (((c[0] & m) << (2 * COARSE_BITS)) | ((c[1] & m) << COARSE_BITS) | (c[2] & m)) as usize
}

/// The key of the coarse cell holding cell `c` of level `level`.
#[inline(always)]
pub(crate) fn coarse_key(level: u32, c: [u64; 3]) -> u64 {
    COARSE_KEY | key(level, c.map(|x| x >> COARSE_BITS))
}

/// Radius class of a sphere: a factor of 4 in radius (from the `f32` exponent).
#[inline]
fn radius_class(r: f32) -> u64 {
    ((r.to_bits() >> 23) >> 1) as u64
}

/// Step 1: the sphere order, the spheres in that order and the blocks' first spheres in
/// it; by median splits ([`median_order`]) or as runs of the order by radius class, then
/// Morton code of the centre (ties by index).
fn block_order(
    spheres: &[Sphere],
    classes: bool,
    spread: f32,
    run_factor: f32,
    median: bool,
) -> (Vec<u32>, Vec<Sphere>, Vec<u32>) {
    if median {
        return median_order(spheres, classes, spread, run_factor);
    }
    let b = spheres.iter().fold(Aabb::EMPTY, |mut b, s| {
        b.grow(s.center);
        b
    });
    let mut keyed: Vec<(u64, u32)> = spheres
        .par_iter()
        .enumerate()
        .map(|(i, s)| {
            let class = if classes { radius_class(s.radius) } else { 0 };
            ((class << 57) | (morton(s.center, &b) >> 6), i as u32)
        })
        .collect();
    keyed.par_sort_unstable();
    let order: Vec<u32> = keyed.into_iter().map(|(_, i)| i).collect();
    // one random read per sphere; every later step reads them in order
    let sorted: Vec<Sphere> = order.par_iter().map(|&i| spheres[i as usize]).collect();
    // the typical spread of 8 consecutive centres: where the spheres are sparse (spacing
    // above the radius), blocks may spread as far as their neighbours do
    let mut runs: Vec<f32> = sorted
        .par_chunks(W)
        .map(|c| {
            let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
            for s in c {
                lo = lo.min(s.center);
                hi = hi.max(s.center);
            }
            (hi - lo).max_element()
        })
        .collect();
    let typical = median_or_zero(&mut runs);
    let run_lim = run_factor * typical;
    let mut starts = Vec::with_capacity(spheres.len() / W + 2);
    let mut prev_class = u64::MAX;
    let mut in_block = 0usize;
    let (mut lo, mut hi, mut r0) = (Vec3::ZERO, Vec3::ZERO, 0.0f32);
    for (j, s) in sorted.iter().enumerate() {
        let class = if classes { radius_class(s.radius) } else { 0 };
        let (nlo, nhi) = (lo.min(s.center), hi.max(s.center));
        // a block ends at 8 spheres, at a class change, or
        // where its centres would spread over more than `spread` times its first radius
        // along an axis (a jump of the Morton curve)
        if class != prev_class
            || in_block == W
            || (nhi - nlo).max_element() > (spread * r0).max(run_lim)
        {
            starts.push(j as u32);
            in_block = 0;
            prev_class = class;
            (lo, hi, r0) = (s.center, s.center, s.radius);
        } else {
            (lo, hi) = (nlo, nhi);
        }
        in_block += 1;
    }
    starts.push(spheres.len() as u32);
    (order, sorted, starts)
}

/// The median of `v` (the upper one of an even count; 0 when empty), reordering it.
fn median_or_zero(v: &mut [f32]) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    *v.select_nth_unstable_by(mid, f32::total_cmp).1
}

/// Blocks per parallel task where the build makes their references.
const SEQ_CHUNK: usize = 4096;

/// References sorted on one thread below this many (a parallel sort of a few thousand
/// costs more in its joins than it gains).
const SEQ_SORT: usize = 1 << 16;

/// Parts of at least this many spheres split their two halves across threads.
const PAR_MEDIAN: usize = 1 << 11;

/// Step 1 with median blocks ([`super::HashTreeParams::median_blocks`]): the spheres
/// grouped by radius class (in class order, stably), each class cut by median splits
/// into parts of at most 8 ([`median_split`]); then a part whose centres spread (along
/// its widest axis) over more than the larger of `spread` times its smallest radius and
/// `run_factor` times the median spread of the full parts is halved again until it does
/// not (or holds one sphere): the Morton rule's two limits, so that sparse spheres get
/// partial blocks as they do there. The order within a class is the splits' depth-first
/// order (neighbours in space are neighbours in memory). Returns what
/// [`block_order`] returns; deterministic for any thread count (every split is a total
/// order on the centres and indices, and `rayon::join` only runs halves side by side).
fn median_order(
    spheres: &[Sphere],
    classes: bool,
    spread: f32,
    run_factor: f32,
) -> (Vec<u32>, Vec<Sphere>, Vec<u32>) {
    // radius classes are 0..128 (the f32 exponent of a finite radius, halved)
    const CLASSES: usize = 128;
    let class_of = |s: &Sphere| {
        if classes {
            (radius_class(s.radius) as usize).min(CLASSES - 1)
        } else {
            0
        }
    };
    // a counting sort by class (stable: ties keep the input order)
    let mut first = [0usize; CLASSES];
    for s in spheres {
        first[class_of(s)] += 1;
    }
    let mut ranges = Vec::new();
    let mut at = 0usize;
    for f in first.iter_mut() {
        let n = *f;
        *f = at;
        if n > 0 {
            ranges.push(at..at + n);
        }
        at += n;
    }
    let mut pts = vec![
        Pt {
            c: Vec3::ZERO,
            r: 0.0,
            id: 0
        };
        spheres.len()
    ];
    for (i, s) in spheres.iter().enumerate() {
        let slot = &mut first[class_of(s)];
        pts[*slot] = Pt {
            c: s.center,
            r: s.radius,
            id: i as u32,
        };
        *slot += 1;
    }
    // median splits down to parts of at most 8, the classes side by side
    let mut pieces = Vec::with_capacity(ranges.len());
    let mut rest: &mut [Pt] = &mut pts;
    for range in &ranges {
        let (piece, tail) = rest.split_at_mut(range.len());
        pieces.push((range.start as u32, piece));
        rest = tail;
    }
    let per_class: Vec<Vec<Part>> = pieces
        .into_par_iter()
        .map(|(base, piece)| {
            let cell = piece
                .par_iter()
                .fold(
                    || Aabb::EMPTY,
                    |mut b, p| {
                        b.grow(p.c);
                        b
                    },
                )
                .reduce(|| Aabb::EMPTY, |x, y| x.union(&y));
            let mut parts = Vec::with_capacity(piece.len() / W + 2);
            median_split(piece, base, cell, &mut parts);
            parts
        })
        .collect();
    let parts: Vec<Part> = per_class.into_iter().flatten().collect();
    // the spread limits, then the parts that exceed them halved again
    let mut full: Vec<f32> = parts
        .iter()
        .filter(|p| p.len as usize == W)
        .map(|p| p.spread)
        .collect();
    let typical = median_or_zero(&mut full);
    let run_lim = run_factor * typical;
    let mut starts = Vec::with_capacity(parts.len() + 16);
    for p in &parts {
        if p.len == 1 || p.spread <= (spread * p.rmin).max(run_lim) {
            starts.push(p.start);
        } else {
            let (a, b) = (p.start as usize, (p.start + p.len) as usize);
            halve_spread(&mut pts[a..b], p.start, spread, run_lim, &mut starts);
        }
    }
    starts.push(spheres.len() as u32);
    let order: Vec<u32> = pts.par_iter().map(|p| p.id).collect();
    let sorted: Vec<Sphere> = pts.par_iter().map(|p| Sphere::new(p.c, p.r)).collect();
    (order, sorted, starts)
}

/// Pushes the first positions of the blocks of `part` (at `base`): itself when its
/// centres spread no farther than `spread` times its smallest radius or `run_lim`, or
/// when it holds one sphere; else its two halves along its widest axis, each checked
/// the same way.
fn halve_spread(part: &mut [Pt], base: u32, spread: f32, run_lim: f32, starts: &mut Vec<u32>) {
    let n = part.len();
    if n == 0 {
        return;
    }
    let cell = centre_box(part);
    let rmin = part.iter().fold(f32::INFINITY, |r, p| r.min(p.r));
    if n == 1 || cell.extent().max_element() <= (spread * rmin).max(run_lim) {
        starts.push(base);
        return;
    }
    let a = cell.longest_axis();
    let left = n / 2;
    select_on(part, left, a);
    let (l, r) = part.split_at_mut(left);
    halve_spread(l, base, spread, run_lim, starts);
    halve_spread(r, base + left as u32, spread, run_lim, starts);
}

/// Splits `pts` (at `base`; their centres inside `cell`) at the median along `cell`'s
/// longest axis, the lower part the `8 * ceil(n / 16)` nearest to that side (ties by
/// index), each part with its half of `cell`, down to parts of at most 8; pushes the
/// parts' first positions in order.
fn median_split(pts: &mut [Pt], base: u32, cell: Aabb, parts: &mut Vec<Part>) {
    let n = pts.len();
    if n == 0 {
        return;
    }
    if n <= W {
        parts.push(Part {
            start: base,
            len: n as u32,
            spread: centre_box(pts).extent().max_element(),
            rmin: pts.iter().fold(f32::INFINITY, |r, p| r.min(p.r)),
        });
        return;
    }
    let a = cell.longest_axis();
    let left = W * n.div_ceil(2 * W);
    select_on(pts, left, a);
    let cut = pts[left].c[a];
    let (mut lower, mut upper) = (cell, cell);
    lower.max[a] = cut;
    upper.min[a] = cut;
    let (l, r) = pts.split_at_mut(left);
    let rbase = base + left as u32;
    if n >= PAR_MEDIAN {
        let mut right = Vec::new();
        rayon::join(
            || median_split(l, base, lower, parts),
            || median_split(r, rbase, upper, &mut right),
        );
        parts.extend(right);
    } else {
        median_split(l, base, lower, parts);
        median_split(r, rbase, upper, parts);
    }
}

/// A leaf of the median splits: its first position and length, the largest extent of
/// its centres' box and its smallest radius (what the spread limits need).
#[derive(Clone, Copy)]
struct Part {
    start: u32,
    len: u32,
    spread: f32,
    rmin: f32,
}

/// A sphere while the median splits move it: centre, radius, index.
#[derive(Clone, Copy)]
struct Pt {
    c: Vec3,
    r: f32,
    id: u32,
}

/// Reorders `pts` so that its `k`-th element in the split order along axis `a`
/// ([`Pt::key`]) is at `k`, those before it not after it in that order and those after
/// not before (one monomorphised selection per axis: the coordinate read without a
/// branch, the order compared as one integer).
#[inline]
fn select_on(pts: &mut [Pt], k: usize, a: usize) {
    match a {
        0 => pts.select_nth_unstable_by_key(k, Pt::key::<0>),
        1 => pts.select_nth_unstable_by_key(k, Pt::key::<1>),
        _ => pts.select_nth_unstable_by_key(k, Pt::key::<2>),
    };
}

impl Pt {
    /// The order of the splits along axis `A`: by coordinate (`-0` as `0`), then index,
    /// as one integer (a total order: centres are finite). Measured 2026-12-18 against a
    /// comparison closure with two branches per call: the block order of a 49 000
    /// sphere map 5.5 to 4.1 ms on two threads.
    #[inline(always)]
    fn key<const A: usize>(&self) -> u64 {
        let x = match A {
            0 => self.c.x,
            1 => self.c.y,
            _ => self.c.z,
        };
        let b = (x + 0.0).to_bits();
        // IEEE order as unsigned order: negatives flipped, positives above them
        let ordered = if b >> 31 != 0 { !b } else { b | (1 << 31) };
        ((ordered as u64) << 32) | self.id as u64
    }
}

/// The box of the centres of `pts`.
fn centre_box(pts: &[Pt]) -> Aabb {
    pts.iter().fold(Aabb::EMPTY, |mut b, p| {
        b.grow(p.c);
        b
    })
}

/// Step 2: each block's ball bounds, rounded outward to `f32` (`[lo; 3]`, `[hi; 3]`).
fn block_bounds(grid: &Grid, sorted: &[Sphere], starts: &[u32]) -> Vec<[f32; 6]> {
    (0..starts.len() - 1)
        .into_par_iter()
        .map(|b| {
            let mut lo = [f64::INFINITY; 3];
            let mut hi = [f64::NEG_INFINITY; 3];
            for s in &sorted[starts[b] as usize..starts[b + 1] as usize] {
                let (l, h) = grid.ball_box(s.center, s.radius);
                for a in 0..3 {
                    lo[a] = lo[a].min(l[a]);
                    hi[a] = hi[a].max(h[a]);
                }
            }
            let l = lo.map(f32_down);
            let h = hi.map(f32_up);
            [l[0], l[1], l[2], h[0], h[1], h[2]]
        })
        .collect()
}

/// One reference before it is placed in a chunk (32 bytes: the build sorts millions).
#[derive(Clone, Copy)]
struct Ref {
    /// Sort key: level, then the Morton code of the cell.
    order: u64,
    /// The cell's key (level and cell, see [`key`]).
    key: u64,
    block: u32,
    lo: [u8; 3],
    hi: [u8; 3],
    face: u8,
}

/// The levels' geometry: finest cell edge and ratio.
struct Ladder {
    lo: [f64; 3],
    w0: f64,
    ratio: f64,
}

impl Ladder {
    fn scale(&self, level: u32) -> f64 {
        (1u64 << SUB_BITS) as f64 / (self.w0 * self.ratio.powi(level as i32))
    }

    /// Quantised box of `bb` on `level` and its cell range per axis.
    fn cells(&self, bb: &[f32; 6], level: u32) -> ([u64; 3], [u64; 3]) {
        let s = self.scale(level);
        let ql = std::array::from_fn(|a| quant(bb[a] as f64, self.lo[a], s));
        let qh = std::array::from_fn(|a| quant(bb[a + 3] as f64, self.lo[a], s));
        (ql, qh)
    }

    /// The first level on which `bb` spans at most 2 cells per axis (from the one its
    /// size asks for; rounding can only move it up).
    fn level_of(&self, bb: &[f32; 6], factor: f64) -> u32 {
        let e = (0..3)
            .map(|a| bb[a + 3] as f64 - bb[a] as f64)
            .fold(0.0f64, f64::max)
            * factor;
        let mut l = if e > self.w0 {
            ((e / self.w0).ln() / self.ratio.ln()).ceil().max(0.0) as u32
        } else {
            0
        }
        .min(MAX_LEVELS - 1);
        while l < MAX_LEVELS - 1 {
            let (ql, qh) = self.cells(bb, l);
            if (0..3).all(|a| (qh[a] >> SUB_BITS) - (ql[a] >> SUB_BITS) <= 1) {
                break;
            }
            l += 1;
        }
        l
    }
}

/// Step 3b: a level holding less than `share` of the blocks gives them to the next
/// occupied coarser level (every point query probes every level; a block on a coarser
/// level than it needs is still listed by at most 2 cells per axis).
fn merge_levels(level_of: &mut [u32], share: f64) {
    let mut per = [0usize; MAX_LEVELS as usize];
    for &l in level_of.iter() {
        per[l as usize] += 1;
    }
    let min = (share * level_of.len() as f64).ceil() as usize;
    let mut to: [u32; MAX_LEVELS as usize] = std::array::from_fn(|l| l as u32);
    let occupied: Vec<u32> = (0..MAX_LEVELS).filter(|&l| per[l as usize] > 0).collect();
    let mut carry = 0usize;
    for (j, &l) in occupied.iter().enumerate() {
        carry += per[l as usize];
        if carry < min && j + 1 < occupied.len() {
            // lifted to the next occupied level (with what it carries)
            to[l as usize] = occupied[j + 1];
        } else {
            carry = 0;
        }
    }
    // resolve chains of lifts
    for l in (0..MAX_LEVELS as usize).rev() {
        let t = to[l] as usize;
        if t != l {
            to[l] = to[t];
        }
    }
    for l in level_of.iter_mut() {
        *l = to[*l as usize];
    }
}

/// The references of the blocks whose level `keep` accepts, each on the level `keep`
/// returns, in block order (parallel over runs of [`SEQ_CHUNK`] blocks).
fn make_refs(
    ladder: &Ladder,
    bounds: &[[f32; 6]],
    level_of: &[u32],
    keep: impl Fn(u32) -> Option<u32> + Sync,
) -> Vec<Ref> {
    bounds
        .par_chunks(SEQ_CHUNK)
        .enumerate()
        .map(|(j, part)| {
            let mut v = Vec::with_capacity(part.len() * 4);
            for (k, bb) in part.iter().enumerate() {
                let b = j * SEQ_CHUNK + k;
                if let Some(l) = keep(level_of[b]) {
                    block_refs(ladder, bb, l, b as u32, &mut v);
                }
            }
            v
        })
        .flatten_iter()
        .collect()
}

/// Sorts references by level and cell (Morton order), then block.
fn sort_refs(refs: &mut [Ref]) {
    if refs.len() < SEQ_SORT {
        refs.sort_unstable_by_key(|r| (r.order, r.block));
    } else {
        refs.par_sort_unstable_by_key(|r| (r.order, r.block));
    }
}

/// One level's part of the sorted references: its level and its range.
#[derive(Clone, Copy)]
struct LevelSpan {
    level: u32,
    start: usize,
    end: usize,
}

/// The levels of sorted references, finest first.
fn level_spans(refs: &[Ref]) -> Vec<LevelSpan> {
    let mut out: Vec<LevelSpan> = Vec::new();
    for (j, r) in refs.iter().enumerate() {
        let l = (r.key >> 57) as u32;
        match out.last_mut() {
            Some(s) if s.level == l => s.end = j + 1,
            _ => out.push(LevelSpan {
                level: l,
                start: j,
                end: j + 1,
            }),
        }
    }
    out
}

/// The Morton code part of a reference's sort key.
const CODE_MASK: u64 = (1 << 57) - 1;

/// Step 4b ([`HashTreeParams::sparse_refs`]): levels whose stored cells hold few
/// references give their blocks to coarser levels. From the finest level up: a level
/// whose cells hold fewer than `t` references on average joins the next coarser occupied
/// level if that level's cells would then hold at most `cap` on average (else it stays),
/// and the joined level is the next one checked. A join is judged without building it:
/// the moved blocks' references on the coarser level are counted from their bounds, its
/// cells estimated as the union of its cells and the moved cells' ancestors (exact for
/// the default level ratio 2, a deterministic estimate otherwise: only the choice of
/// levels depends on it). Then the moved blocks' references are made once, sorted and
/// merged into the others (sorted `refs` stay sorted).
fn merge_sparse(
    ladder: &Ladder,
    bounds: &[[f32; 6]],
    level_of: &mut [u32],
    refs: &mut Vec<Ref>,
    t: f64,
    cap: f64,
) {
    // per occupied level: its id, references and distinct cell codes (sorted)
    let mut lv: Vec<(u32, usize, Vec<u64>)> = level_spans(refs)
        .iter()
        .map(|s| {
            let mut codes: Vec<u64> = refs[s.start..s.end]
                .iter()
                .map(|r| r.order & CODE_MASK)
                .collect();
            codes.dedup();
            (s.level, s.end - s.start, codes)
        })
        .collect();
    let mut map: [u32; MAX_LEVELS as usize] = std::array::from_fn(|l| l as u32);
    let mut j = 0;
    while j + 1 < lv.len() {
        let (from, to) = (lv[j].0, lv[j + 1].0);
        if lv[j].1 as f64 >= t * lv[j].2.len() as f64 {
            j += 1;
            continue;
        }
        let extra: usize = bounds
            .par_iter()
            .zip(level_of.par_iter())
            .filter(|&(_, &l)| map[l as usize] == from)
            .map(|(bb, _)| {
                let (ql, qh) = ladder.cells(bb, to);
                (0..3)
                    .map(|a| ((qh[a] >> SUB_BITS) - (ql[a] >> SUB_BITS) + 1) as usize)
                    .product::<usize>()
            })
            .sum();
        // a cell's ancestor `d` levels up: its Morton code without the last 3d bits
        let shift = (3 * (to - from)).min(63);
        let mut cells: Vec<u64> = lv[j].2.iter().map(|c| c >> shift).collect();
        cells.dedup();
        cells.extend_from_slice(&lv[j + 1].2);
        cells.sort_unstable();
        cells.dedup();
        let joined = lv[j + 1].1 + extra;
        if joined as f64 > cap * cells.len() as f64 {
            j += 1;
            continue;
        }
        for m in map.iter_mut() {
            if *m == from {
                *m = to;
            }
        }
        lv[j + 1].1 = joined;
        lv[j + 1].2 = cells;
        lv.remove(j);
    }
    if map.iter().enumerate().all(|(l, &m)| m == l as u32) {
        return;
    }
    let moved_level = |l: u32| (map[l as usize] != l).then_some(map[l as usize]);
    let mut moved = make_refs(ladder, bounds, level_of, moved_level);
    sort_refs(&mut moved);
    let stay: Vec<Ref> = refs
        .iter()
        .filter(|r| moved_level((r.key >> 57) as u32).is_none())
        .copied()
        .collect();
    *refs = merge_sorted(&stay, &moved);
    level_of.par_iter_mut().for_each(|l| *l = map[*l as usize]);
}

/// The union of two sequences sorted by (order, block), sorted.
fn merge_sorted(a: &[Ref], b: &[Ref]) -> Vec<Ref> {
    let mut out = Vec::with_capacity(a.len() + b.len());
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        if (b[j].order, b[j].block) < (a[i].order, a[i].block) {
            out.push(b[j]);
            j += 1;
        } else {
            out.push(a[i]);
            i += 1;
        }
    }
    out.extend_from_slice(&a[i..]);
    out.extend_from_slice(&b[j..]);
    out
}

/// Step 4: the references of one block (at most 8).
fn block_refs(ladder: &Ladder, bb: &[f32; 6], level: u32, block: u32, out: &mut Vec<Ref>) {
    let (ql, qh) = ladder.cells(bb, level);
    let cl: [u64; 3] = std::array::from_fn(|a| ql[a] >> SUB_BITS);
    let chh: [u64; 3] = std::array::from_fn(|a| qh[a] >> SUB_BITS);
    for x in cl[0]..=chh[0] {
        for y in cl[1]..=chh[1] {
            for z in cl[2]..=chh[2] {
                let c = [x, y, z];
                let mut lo = [0u8; 3];
                let mut hi = [0u8; 3];
                let mut face = 0u8;
                for a in 0..3 {
                    // the window starts at cell c - 1
                    let base = (c[a] as i64 - 1) << SUB_BITS;
                    lo[a] = (ql[a] as i64 - base).clamp(0, 255) as u8;
                    hi[a] = (qh[a] as i64 - base).clamp(0, 255) as u8;
                    if cl[a] < c[a] {
                        face |= 1 << (2 * a);
                    }
                    if chh[a] > c[a] {
                        face |= 1 << (2 * a + 1);
                    }
                }
                out.push(Ref {
                    order: ((level as u64) << 57) | interleave(c),
                    key: key(level, c),
                    block,
                    lo,
                    hi,
                    face,
                });
            }
        }
    }
}

/// Checks the options and parameters this structure uses.
fn check(opts: &BuildOptions, params: &HashTreeParams) -> Result<(), IndexError> {
    if !(opts.table_load.is_finite() && opts.table_load > 0.0 && opts.table_load <= 64.0) {
        return Err(IndexError::Option {
            option: "table_load",
            expected: "a number in (0, 64]",
            found: opts.table_load.to_string(),
        });
    }
    if !(params.level_ratio.is_finite() && params.level_ratio > 1.0 && params.level_ratio <= 16.0) {
        return Err(IndexError::Option {
            option: "level_ratio",
            expected: "a number in (1, 16]",
            found: params.level_ratio.to_string(),
        });
    }
    if !(params.cell_factor.is_finite() && (1.0..=64.0).contains(&params.cell_factor)) {
        return Err(IndexError::Option {
            option: "cell_factor",
            expected: "a number in [1, 64]",
            found: params.cell_factor.to_string(),
        });
    }
    if !(params.sparse_refs.is_finite() && params.sparse_refs >= 0.0) {
        return Err(IndexError::Option {
            option: "sparse_refs",
            expected: "a finite number >= 0",
            found: params.sparse_refs.to_string(),
        });
    }
    if params.sparse_cap.is_nan() || params.sparse_cap <= 0.0 {
        return Err(IndexError::Option {
            option: "sparse_cap",
            expected: "a number > 0 (inf: no cap)",
            found: params.sparse_cap.to_string(),
        });
    }
    if params.tree_cells.is_nan() || params.tree_cells < 0.0 {
        return Err(IndexError::Option {
            option: "tree_cells",
            expected: "a number >= 0 (inf: never the tree)",
            found: params.tree_cells.to_string(),
        });
    }
    Ok(())
}

/// The wall time of each build step (for the build details: where a build's time goes).
struct Steps {
    last: Instant,
    done: Vec<(&'static str, f64)>,
}

impl Steps {
    fn new(start: Instant) -> Self {
        Self {
            last: start,
            done: Vec::new(),
        }
    }

    /// Ends step `name`.
    fn lap(&mut self, name: &'static str) {
        let t = Instant::now();
        self.done.push((name, (t - self.last).as_secs_f64() * 1e3));
        self.last = t;
    }
}

impl std::fmt::Display for Steps {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (j, (name, ms)) in self.done.iter().enumerate() {
            let sep = if j == 0 { "" } else { ", " };
            write!(f, "{sep}{name} {ms:.2}")?;
        }
        Ok(())
    }
}

/// Builds the structure (see the parent module's docs).
pub(crate) fn build(
    spheres: &[Sphere],
    opts: &BuildOptions,
    params: &HashTreeParams,
) -> Result<HashTree, IndexError> {
    validate(spheres)?;
    check(opts, params)?;
    let t0 = Instant::now();
    let mut steps = Steps::new(t0);
    let n = spheres.len();
    let (mut clo, mut chi, mut rmax) = (
        Vec3::splat(f32::INFINITY),
        Vec3::splat(f32::NEG_INFINITY),
        0.0f32,
    );
    for s in spheres {
        clo = clo.min(s.center);
        chi = chi.max(s.center);
        rmax = rmax.max(s.radius);
    }
    if n == 0 {
        clo = Vec3::ZERO;
        chi = Vec3::ZERO;
    }
    let grid = Grid::new(clo, chi, rmax, 0);
    let (order, sorted, starts) = block_order(
        spheres,
        params.radius_classes,
        params.block_spread as f32,
        params.run_spread as f32,
        params.median_blocks,
    );
    steps.lap("order");
    let bounds = block_bounds(&grid, &sorted, &starts);
    // the block tree; the blocks are laid out in its order
    let (tree, tree_order) = BlockTree::build(&bounds);
    let bounds: Vec<[f32; 6]> = tree_order.par_iter().map(|&b| bounds[b as usize]).collect();
    let blocks = Blocks::from_sorted(&sorted, &order, &starts, &tree_order);
    drop((order, sorted, tree_order));
    steps.lap("blocks and tree");
    // the box of all bounds
    let mut blo = [f64::INFINITY; 3];
    let mut bhi = [f64::NEG_INFINITY; 3];
    for bb in &bounds {
        for a in 0..3 {
            blo[a] = blo[a].min(bb[a] as f64);
            bhi[a] = bhi[a].max(bb[a + 3] as f64);
        }
    }
    if n == 0 {
        blo = [0.0; 3];
        bhi = [0.0; 3];
    }
    let max_ext = (0..3).map(|a| bhi[a] - blo[a]).fold(0.0f64, f64::max);
    // Step 3: the ladder of levels and each block's level
    let min_e = bounds
        .iter()
        .map(|bb| {
            (0..3)
                .map(|a| bb[a + 3] as f64 - bb[a] as f64)
                .fold(0.0f64, f64::max)
        })
        .fold(f64::INFINITY, f64::min);
    let w0 = (min_e * params.cell_factor)
        .max(max_ext / MAX_CELLS)
        .max(f64::MIN_POSITIVE * 1e10);
    let ladder = Ladder {
        lo: blo,
        w0,
        ratio: params.level_ratio,
    };
    let mut level_of: Vec<u32> = bounds
        .par_iter()
        .map(|bb| ladder.level_of(bb, params.cell_factor))
        .collect();
    merge_levels(&mut level_of, params.min_level_share);
    steps.lap("levels");
    // Step 4: references, sorted by level and cell (Morton order), then block
    let mut refs = make_refs(&ladder, &bounds, &level_of, Some);
    sort_refs(&mut refs);
    if params.sparse_refs > 0.0 {
        merge_sparse(
            &ladder,
            &bounds,
            &mut level_of,
            &mut refs,
            params.sparse_refs,
            params.sparse_cap,
        );
    }
    steps.lap("refs");
    // Step 5: cells and their chunks
    let mut cells: Vec<(u64, u32, u32)> = Vec::new(); // key, first ref, count
    let mut coarse: Vec<u64> = Vec::new();
    // per coarse cell, which of its cells are stored
    let mut occupancy: Vec<Occupancy> = Vec::new();
    for (j, r) in refs.iter().enumerate() {
        match cells.last_mut() {
            Some(c) if c.0 == r.key => c.2 += 1,
            _ => {
                cells.push((r.key, j as u32, 1));
                // cells are in Morton order: a coarse cell's cells are consecutive
                let cell = cell_of_key(r.key);
                let ck = coarse_key((r.key >> 57) as u32, cell);
                if coarse.last() != Some(&ck) {
                    coarse.push(ck);
                    occupancy.push([0; OCC_WORDS]);
                }
                let i = occupancy_bit(cell);
                if let Some(o) = occupancy.last_mut() {
                    o[i / 64] |= 1 << (i % 64);
                }
            }
        }
    }
    let mut first_chunk = Vec::with_capacity(cells.len() + 1);
    let mut nch = 0u32;
    for c in &cells {
        first_chunk.push(nch);
        nch += c.2.div_ceil(CH as u32);
    }
    let mut chunks = vec![EMPTY_CHUNK; nch as usize];
    {
        let mut rest: &mut [Chunk] = &mut chunks;
        let mut parts = Vec::with_capacity(cells.len());
        for c in &cells {
            let (a, b) = rest.split_at_mut(c.2.div_ceil(CH as u32) as usize);
            parts.push(a);
            rest = b;
        }
        parts
            .into_par_iter()
            .zip(cells.par_iter())
            .for_each(|(part, c)| {
                for (k, r) in refs[c.1 as usize..(c.1 + c.2) as usize].iter().enumerate() {
                    let ch = &mut part[k / CH];
                    let l = k % CH;
                    for a in 0..3 {
                        ch.lo[a][l] = r.lo[a];
                        ch.hi[a][l] = r.hi[a];
                    }
                    ch.face[l] = r.face;
                    ch.block[l] = r.block;
                }
                let mut u = [u8::MAX, u8::MAX, u8::MAX, 0, 0, 0];
                for r in &refs[c.1 as usize..(c.1 + c.2) as usize] {
                    for a in 0..3 {
                        u[a] = u[a].min(r.lo[a]);
                        u[3 + a] = u[3 + a].max(r.hi[a]);
                    }
                }
                part[0].union[..6].copy_from_slice(&u);
            });
    }
    let nrefs = refs.len();
    drop(refs);
    steps.lap("cells");
    // Step 6: the hash table
    // A probe stays on its place in the tile (one slot of each bucket of 8), so every place
    // must keep a free slot: buckets >= the most keys on one place, times the load.
    let mut per_place = [0usize; 8];
    for k in cells.iter().map(|c| c.0).chain(coarse.iter().copied()) {
        per_place[hash(k, 3)] += 1;
    }
    let most = per_place.iter().copied().max().unwrap_or(0);
    let buckets = ((most as f64 * opts.table_load as f64).ceil() as usize).max(most + 1);
    let slot_bits = (8 * buckets).next_power_of_two().trailing_zeros().max(3);
    let mut slots = vec![
        Slot {
            key: EMPTY_KEY,
            chunk: 0,
            count: 0
        };
        1usize << slot_bits
    ];
    let mask = slots.len() - 1;
    let entries = cells
        .iter()
        .zip(&first_chunk)
        .map(|(c, &fc)| (c.0, fc, c.2))
        .chain(coarse.iter().enumerate().map(|(i, &k)| (k, i as u32, 0)));
    for (key, chunk, count) in entries {
        let mut h = hash(key, slot_bits);
        while slots[h].key != EMPTY_KEY {
            h = (h + 8) & mask;
        }
        slots[h] = Slot { key, chunk, count };
    }
    // occupied levels, finest first
    let mut per_level = vec![0u32; MAX_LEVELS as usize];
    for &l in &level_of {
        per_level[l as usize] += 1;
    }
    let mut boxes = vec![([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]); MAX_LEVELS as usize];
    for (bb, &l) in bounds.iter().zip(&level_of) {
        let b = &mut boxes[l as usize];
        for a in 0..3 {
            b.0[a] = b.0[a].min(bb[a] as f64);
            b.1[a] = b.1[a].max(bb[a + 3] as f64);
        }
    }
    let levels: Vec<Level> = (0..MAX_LEVELS)
        .filter(|&l| per_level[l as usize] > 0)
        .map(|l| Level {
            id: l,
            scale: ladder.scale(l),
            inv_scale: 1.0 / ladder.scale(l),
            blocks: per_level[l as usize],
            lo: boxes[l as usize].0,
            hi: boxes[l as usize].1,
        })
        .collect();
    // Step 7: the directory of levels
    steps.lap("table and levels");
    let nb = bounds.len();
    let dir_n = ((nb as f64 / 2.0).cbrt().round() as u32).clamp(1, 32);
    let dir_scale: [f64; 3] = std::array::from_fn(|a| {
        let e = bhi[a] - blo[a];
        if e > 0.0 { dir_n as f64 / e } else { 0.0 }
    });
    let dn = dir_n as usize;
    let dir: Vec<u64> = bounds
        .par_iter()
        .zip(level_of.par_iter())
        .fold(
            || vec![0u64; dn * dn * dn],
            |mut d, (bb, &l)| {
                let lo: [usize; 3] =
                    std::array::from_fn(|a| dir_cell(bb[a] as f64, blo[a], dir_scale[a], dn));
                let hi: [usize; 3] =
                    std::array::from_fn(|a| dir_cell(bb[a + 3] as f64, blo[a], dir_scale[a], dn));
                for x in lo[0]..=hi[0] {
                    for y in lo[1]..=hi[1] {
                        for z in lo[2]..=hi[2] {
                            d[(x * dn + y) * dn + z] |= 1 << l;
                        }
                    }
                }
                d
            },
        )
        .reduce(
            || vec![0u64; dn * dn * dn],
            |mut a, b| {
                for (x, y) in a.iter_mut().zip(b) {
                    *x |= y;
                }
                a
            },
        );
    steps.lap("directory");
    let tree_chord = match levels.first() {
        Some(l) if params.tree_cells.is_finite() => {
            (params.tree_cells * (1u64 << SUB_BITS) as f64 * l.inv_scale) as f32
        }
        _ => f32::INFINITY,
    };
    let bytes = vec_bytes(&dir)
        + tree.bytes()
        + vec_bytes(&slots)
        + vec_bytes(&occupancy)
        + vec_bytes(&chunks)
        + blocks.bytes()
        + levels.capacity() * std::mem::size_of::<Level>();
    let level_list = levels
        .iter()
        .map(|l| format!("{}:{}", l.id, l.blocks))
        .collect::<Vec<_>>()
        .join(" ");
    // per level: stored cells, references and stored coarse cells
    let mut per_cells = vec![(0usize, 0usize, 0usize); MAX_LEVELS as usize];
    for c in &cells {
        let l = (c.0 >> 57) as usize;
        per_cells[l].0 += 1;
        per_cells[l].1 += c.2 as usize;
    }
    for &k in &coarse {
        per_cells[((k >> 57) & 63) as usize].2 += 1;
    }
    let cell_list = levels
        .iter()
        .map(|l| {
            let (c, r, k) = per_cells[l.id as usize];
            format!("{}:{c}/{r}/{k}", l.id)
        })
        .collect::<Vec<_>>()
        .join(" ");
    let stats = IndexStats {
        spheres: n,
        bytes,
        build_time: t0.elapsed(),
        depth: levels.len() as u32,
        nodes: cells.len(),
        details: vec![
            ("blocks", nb.to_string()),
            (
                "lane occupancy",
                format!("{:.2}", n as f64 / (nb * W).max(1) as f64),
            ),
            ("levels (level:blocks)", level_list),
            ("cells", cells.len().to_string()),
            (
                "tree nodes / depth",
                format!("{} / {}", tree.nodes.len(), tree.depth),
            ),
            ("level:cells/references/coarse cells", cell_list),
            (
                "references per block",
                format!("{:.2}", nrefs as f64 / nb.max(1) as f64),
            ),
            (
                "references per cell",
                format!("{:.1}", nrefs as f64 / cells.len().max(1) as f64),
            ),
            ("build steps (ms)", steps.to_string()),
            (
                "chunk occupancy",
                format!("{:.2}", nrefs as f64 / (chunks.len() * CH).max(1) as f64),
            ),
        ],
    };
    Ok(HashTree {
        clip_lo: blo,
        clip_hi: bhi,
        levels,
        slots,
        slot_bits,
        chunks,
        occupancy,
        blocks,
        tree,
        tree_chord,
        dir,
        dir_n,
        dir_scale,
        c_lo: grid.lo,
        c_ext: grid.ext,
        scale_len: grid.scale_len,
        margin: grid.margin,
        stats,
    })
}
