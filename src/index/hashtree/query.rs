//! The two queries of the multi-level hash tables (see the parent module's docs).

use super::build::{coarse_key, dir_cell, hash, key, occupancy_bit, quant, quant_scaled};
use super::tree::TreeSlab;
use super::{
    CH, COARSE_BITS, Chunk, EMPTY_KEY, HashTree, Level, Occupancy, Q_LIMIT, SUB_BITS, Slot,
};
use crate::index::blocks::W;
use crate::index::geom::{CrossingHit, Line64, Segment};
use crate::index::kdtree::{KdTree, Node, Slab, slab_error};
use crate::index::simd::Segment8;
use crate::index::{PACKET, PacketRay, QueryCounter};
use crate::math::Vec3;
use wide::{f32x8, u8x16};

/// Candidate blocks collected (and prefetched) before they are tested.
const BATCH: usize = 32;

/// Padding of a reference's byte box in the segment test (quanta): covers the rounding
/// of the local frame by orders of magnitude.
const PAD: f32 = 0.25;

/// "Entered through no face": the first cell of a level's pass tests every reference.
const NO_FACE: u32 = 8;

/// Largest cell coordinate.
const CELL_MAX: u64 = (Q_LIMIT - 1) >> SUB_BITS;

/// Hints the cache to fetch `lines` 64-byte lines from `r` (a prefetch never faults).
///
/// The crate's one `unsafe` block: `_mm_prefetch` is an `unsafe` intrinsic although it
/// only hints the cache; batching the dependent loads of a query with it is what the
/// hashtree's point query gains over plain loads (see the module docs).
#[inline(always)]
#[allow(unsafe_code)]
pub(crate) fn prefetch_lines<T>(r: &T, lines: usize) {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
    for l in 0..lines {
        // SAFETY: a prefetch never faults and has no architectural effect; the address is
        // only computed (wrapping), never dereferenced.
        unsafe {
            use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
            let ptr = (r as *const T as *const i8).wrapping_add(64 * l);
            _mm_prefetch::<_MM_HINT_T0>(ptr);
        }
    }
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse")))]
    let _ = (r, lines);
}

/// The lanes `0..left` of a chunk (all when `left >= CH`).
#[inline(always)]
fn valid_mask(left: usize) -> u32 {
    if left >= CH {
        (1u32 << CH) - 1
    } else {
        (1u32 << left) - 1
    }
}

/// Lanes of `ch` whose byte box holds the byte position `s` (16-wide or one lane at a
/// time: integer comparisons, the same result).
#[inline(always)]
fn point_mask<const SIMD: bool>(ch: &Chunk, s: [u8; 3]) -> u32 {
    if SIMD {
        let mut ok = u8x16::splat(0).simd_eq(u8x16::splat(0));
        for (a, &sa) in s.iter().enumerate() {
            let p = u8x16::splat(sa);
            let lo = u8x16::from(ch.lo[a]);
            let hi = u8x16::from(ch.hi[a]);
            ok = ok & lo.max(p).simd_eq(p) & hi.min(p).simd_eq(p);
        }
        ok.to_bitmask()
    } else {
        let mut m = 0;
        for l in 0..CH {
            if (0..3).all(|a| ch.lo[a][l] <= s[a] && s[a] <= ch.hi[a][l]) {
                m |= 1 << l;
            }
        }
        m
    }
}

/// Lanes of `ch` whose face bit `bit` is clear (`NO_FACE`: all).
#[inline(always)]
fn need_mask<const SIMD: bool>(ch: &Chunk, bit: u32) -> u32 {
    if bit == NO_FACE {
        return (1u32 << CH) - 1;
    }
    if SIMD {
        let b = u8x16::splat(1 << bit);
        (u8x16::from(ch.face) & b)
            .simd_eq(u8x16::splat(0))
            .to_bitmask()
    } else {
        (0..CH)
            .filter(|&l| ch.face[l] & (1 << bit) == 0)
            .fold(0, |m, l| m | 1 << l)
    }
}

/// A segment in one cell's byte frame: position at the cell's entry, direction, and the
/// parameter range relative to the entry.
#[derive(Clone, Copy)]
struct Local {
    o: [f32; 3],
    inv: [f32; 3],
    u0: f32,
    u1: f32,
}

/// A level's DDA frame for one segment: its origin and direction in the level's quantised
/// space and its clipped parameter range.
struct Frame {
    go: [f64; 3],
    dq: [f64; 3],
    dl: [f32; 3],
    /// The largest `|dl|`.
    dmax: f32,
    linv: [f32; 3],
    t0: f64,
    t1: f64,
}

impl Frame {
    /// The segment in the byte frame of cell `c`, entered at `t_in`.
    #[inline(always)]
    fn local(&self, c: [u64; 3], t_in: f64) -> Local {
        let cw = (1u64 << SUB_BITS) as f64;
        Local {
            o: std::array::from_fn(|a| {
                (self.go[a] + t_in * self.dq[a] - (c[a] as f64 - 1.0) * cw) as f32
            }),
            inv: self.linv,
            u0: (self.t0 - t_in) as f32,
            u1: (self.t1 - t_in) as f32,
        }
    }
}

#[inline(always)]
fn min(a: f32, b: f32) -> f32 {
    if a < b { a } else { b }
}

#[inline(always)]
fn max(a: f32, b: f32) -> f32 {
    if a > b { a } else { b }
}

/// Eight bytes of a lane row as `f32`s (exact).
#[inline(always)]
fn bytes8(b: &[u8; CH], half: usize) -> [f32; 8] {
    std::array::from_fn(|k| b[half * 8 + k] as f32)
}

/// Lanes of `ch` whose padded byte box the segment meets (8-wide or scalar: the same
/// IEEE operations in the same order).
#[inline(always)]
fn slab_mask<const SIMD: bool>(ch: &Chunk, l: &Local) -> u32 {
    let mut m = 0u32;
    for half in 0..CH / 8 {
        if SIMD {
            let mut lo_t = f32x8::splat(l.u0);
            let mut hi_t = f32x8::splat(l.u1);
            for a in 0..3 {
                let o = f32x8::splat(l.o[a]);
                let inv = f32x8::splat(l.inv[a]);
                let lo = f32x8::from(bytes8(&ch.lo[a], half)) - f32x8::splat(PAD);
                let hi = f32x8::from(bytes8(&ch.hi[a], half)) + f32x8::splat(1.0 + PAD);
                let ta = (lo - o) * inv;
                let tb = (hi - o) * inv;
                lo_t = lo_t.fast_max(ta.fast_min(tb));
                hi_t = hi_t.fast_min(ta.fast_max(tb));
            }
            m |= lo_t.simd_le(hi_t).to_bitmask() << (8 * half);
        } else {
            for k in 0..8 {
                let j = half * 8 + k;
                let mut lo_t = l.u0;
                let mut hi_t = l.u1;
                for a in 0..3 {
                    let lo = ch.lo[a][j] as f32 - PAD;
                    let hi = ch.hi[a][j] as f32 + (1.0 + PAD);
                    let ta = (lo - l.o[a]) * l.inv[a];
                    let tb = (hi - l.o[a]) * l.inv[a];
                    lo_t = max(lo_t, min(ta, tb));
                    hi_t = min(hi_t, max(ta, tb));
                }
                if lo_t <= hi_t {
                    m |= 1 << j;
                }
            }
        }
    }
    m
}

/// Pieces of the segment's chord in a cell's byte frame ([`Pieces`]; at most 4).
const PIECES: usize = 2;

/// A cell where the rest of the segment from its entry spans at most this many quanta
/// along every axis tests its references with the byte filter ([`Pieces`]), any other
/// cell with the `f32` slab test ([`slab_mask`]): on a longer chord the pieces' boxes
/// pass too many false candidates (README, "The hashtree").
const SHORT: f32 = 40.0;

/// The segment's chord through a cell's byte frame, from the cell's entry to where it
/// leaves the union of the cell's byte boxes, cut into [`PIECES`] pieces of equal
/// parameter length, each as the byte box that holds it (padded by [`PAD`], rounded
/// outward): a reference whose box meets the segment beyond the entry meets one of them.
struct Pieces {
    lo: [[u8; 3]; PIECES],
    hi: [[u8; 3]; PIECES],
}

impl Pieces {
    /// The pieces of `l` (direction `d`, reciprocal `l.inv`) clipped to `union` (`lo`,
    /// then `hi` corner); `None` when the chord misses it.
    #[inline(always)]
    fn new(l: &Local, d: &[f32; 3], union: &[u8; CH]) -> Option<Self> {
        let mut ua = max(l.u0, 0.0);
        let mut ub = l.u1;
        for a in 0..3 {
            let lo = union[a] as f32 - PAD;
            let hi = union[3 + a] as f32 + (1.0 + PAD);
            if !l.inv[a].is_finite() {
                // parallel (or too slow to move by a quantum): inside the slab or never
                if !(lo <= l.o[a] && l.o[a] <= hi) {
                    return None;
                }
            } else {
                let ta = (lo - l.o[a]) * l.inv[a];
                let tb = (hi - l.o[a]) * l.inv[a];
                ua = max(ua, min(ta, tb));
                ub = min(ub, max(ta, tb));
            }
        }
        // (never NaN: `inv` is finite here and the frame is)
        if ua > ub {
            return None;
        }
        // lanes 0..4: the pieces' lower corners, 4..8: their upper ones (piece `k % 4`,
        // the last one repeated beyond `PIECES`); a piece runs from `u_a` to `u_b`, where
        // the next starts (the same expression), the last ends at `ub` exactly
        let step = (ub - ua) * (1.0 / PIECES as f32);
        let j: [f32; 8] = std::array::from_fn(|k| (k % 4).min(PIECES - 1) as f32);
        let j = f32x8::from(j);
        let lower =
            f32x8::from([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]).simd_lt(f32x8::splat(4.0));
        let last = j.simd_eq(f32x8::splat((PIECES - 1) as f32));
        let u_a = f32x8::splat(ua) + f32x8::splat(step) * j;
        let u_b = last.select(
            f32x8::splat(ub),
            f32x8::splat(ua) + f32x8::splat(step) * (j + f32x8::splat(1.0)),
        );
        let mut p = Pieces {
            lo: [[0; 3]; PIECES],
            hi: [[0; 3]; PIECES],
        };
        for (a, &da) in d.iter().enumerate() {
            let o = f32x8::splat(l.o[a]);
            let da = f32x8::splat(da);
            let pa = o + u_a * da;
            let pb = o + u_b * da;
            let v = lower.select(
                pa.fast_min(pb) - f32x8::splat(PAD),
                pa.fast_max(pb) + f32x8::splat(PAD),
            );
            // finite (the chord is), so clamping before the conversion is exact
            let q = v
                .floor()
                .fast_clamp(f32x8::splat(0.0), f32x8::splat(255.0))
                .fast_trunc_int()
                .to_array();
            for k in 0..PIECES {
                p.lo[k][a] = q[k] as u8;
                p.hi[k][a] = q[4 + k] as u8;
            }
        }
        Some(p)
    }

    /// Lanes of `ch` whose byte box meets some piece (16-wide or one lane at a time:
    /// integer comparisons, the same result).
    #[inline(always)]
    fn mask<const SIMD: bool>(&self, ch: &Chunk) -> u32 {
        if SIMD {
            let lo: [u8x16; 3] = std::array::from_fn(|a| u8x16::from(ch.lo[a]));
            let hi: [u8x16; 3] = std::array::from_fn(|a| u8x16::from(ch.hi[a]));
            // per lane: zero where the box meets the piece (lo <= piece hi, piece lo <= hi)
            let mut miss = u8x16::splat(u8::MAX);
            for j in 0..PIECES {
                let mut d = u8x16::splat(0);
                for a in 0..3 {
                    d = d
                        | lo[a].saturating_sub(u8x16::splat(self.hi[j][a]))
                        | u8x16::splat(self.lo[j][a]).saturating_sub(hi[a]);
                }
                miss = miss.min(d);
            }
            miss.simd_eq(u8x16::splat(0)).to_bitmask()
        } else {
            let mut m = 0;
            for l in 0..CH {
                if (0..PIECES).any(|j| {
                    (0..3).all(|a| ch.lo[a][l] <= self.hi[j][a] && self.lo[j][a] <= ch.hi[a][l])
                }) {
                    m |= 1 << l;
                }
            }
            m
        }
    }
}

/// Candidate blocks waiting for their test, prefetched as they arrive.
struct Batch {
    b: [u32; BATCH],
    n: usize,
}

impl Batch {
    #[inline(always)]
    fn new() -> Self {
        Self {
            b: [0; BATCH],
            n: 0,
        }
    }
}

/// How a segment query is answered ([`HashTree::route`]).
enum Route {
    /// It misses the box of all bounds: no hits.
    Miss,
    /// By the block tree, with these slab terms over this parameter range.
    Tree(Slab, f32, f32),
    /// By the levels' walks.
    Levels,
}

/// Cell visits a packet collects before it probes them (32 bytes each; a full buffer is
/// probed and refilled, so a cell may be probed again, never a ray tested twice).
const VISITS: usize = 256;

/// One ray's visit of one cell in a packet query: the cell's key, the ray's lane, the
/// face it entered through and its byte frame there.
#[derive(Clone, Copy)]
struct Visit {
    key: u64,
    lane: u8,
    entry: u8,
    l: Local,
}

/// Candidate blocks of a packet, with the mask of the rays each is tested for.
struct PacketBatch {
    b: [(u32, u32); BATCH],
    n: usize,
}

impl HashTree {
    /// [`crate::index::SphereIndex::crossing_packet_counted`] on the SIMD (`SIMD = true`)
    /// or the scalar path; both report the same hits in the same order.
    ///
    /// Rays are taken [`PACKET`] at a time. Each ray's level DDA is the single query's
    /// (the same cells, the same entry faces, so the same per-ray face-bit rule); the
    /// visits of all rays of a packet on a level are collected, sorted by cell, and each
    /// cell is probed once. For each of its chunks the byte boxes are slab-tested (16
    /// references at a time) against every ray visiting it, giving per reference the
    /// mask of the rays it passes for; each such block is then tested once per ray of
    /// its mask with the canonical 8-sphere test. Per ray the hits are exactly those of
    /// [`crate::index::SphereIndex::crossing`]; their order within a ray is by level,
    /// then cell key, then reference (deterministic, not the single query's DDA order).
    /// Rays whose segment is a point, whose origin is too far for the margin or whose
    /// chord walks the block tree ([`super::HashTreeParams::tree_cells`]: by default
    /// every segment) take the single query's paths.
    pub fn crossing_packet_with<const SIMD: bool, C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        counter: &mut C,
        mut f: F,
    ) {
        if self.levels.is_empty() {
            return;
        }
        for (pi, packet) in rays.chunks(PACKET).enumerate() {
            self.packet8::<SIMD, C, F>(packet, pi * PACKET, counter, &mut f);
        }
    }

    /// One packet of at most [`PACKET`] rays; lane `k` is reported as `base + k`.
    #[inline(always)]
    fn packet8<const SIMD: bool, C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        base: usize,
        counter: &mut C,
        f: &mut F,
    ) {
        let mut segs: [Option<(Segment, Segment8)>; PACKET] = [None; PACKET];
        // per live lane: origin, direction and clipped range in f64
        let mut geo = [(Line64::new(Vec3::ZERO, Vec3::ZERO), 0.0f64, 0.0f64); PACKET];
        for (k, r) in rays.iter().enumerate() {
            let Some(seg) = Segment::new(r.origin, r.dir, r.t_min, r.t_max) else {
                continue;
            };
            if seg.is_point()
                || slab_error(r.origin, self.c_lo, self.c_ext, self.scale_len) > 0.5 * self.margin
            {
                self.crossing_with::<SIMD, C, _>(r.origin, r.dir, r.t_min, r.t_max, counter, |h| {
                    f(base + k, h)
                });
                continue;
            }
            match self.route(&seg) {
                Route::Miss => continue,
                Route::Tree(sl, t0, t1) => {
                    let seg8 = Segment8::new(&seg);
                    self.tree_crossing::<SIMD, C, _>(sl, t0, t1, &seg, &seg8, counter, &mut |h| {
                        f(base + k, h)
                    });
                    continue;
                }
                Route::Levels => {}
            }
            let line = Line64::new(r.origin, r.dir);
            let Some((t0, t1)) = line.clip(
                self.clip_lo,
                self.clip_hi,
                seg.t_min as f64,
                seg.t_max as f64,
            ) else {
                continue;
            };
            geo[k] = (line, t0, t1);
            segs[k] = Some((seg, Segment8::new(&seg)));
        }
        if segs.iter().all(|x| x.is_none()) {
            return;
        }
        let mut test = |b: usize, mut m: u32, counter: &mut C| {
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                if let Some((seg, seg8)) = &segs[k & (PACKET - 1)] {
                    self.blocks.crossing::<SIMD, C, _>(
                        b,
                        1,
                        W as u32,
                        seg,
                        seg8,
                        counter,
                        &mut |h| f(base + k, h),
                    );
                }
            }
        };
        let mut batch = PacketBatch {
            b: [(0, 0); BATCH],
            n: 0,
        };
        let empty = Visit {
            key: 0,
            lane: 0,
            entry: 0,
            l: Local {
                o: [0.0; 3],
                inv: [0.0; 3],
                u0: 0.0,
                u1: 0.0,
            },
        };
        let mut visits = [empty; VISITS];
        for lv in &self.levels {
            let mut n = 0usize;
            for k in 0..PACKET {
                if segs[k].is_none() {
                    continue;
                }
                let (line, t0, t1) = geo[k];
                self.level_walk(
                    lv,
                    &line,
                    t0,
                    t1,
                    counter,
                    |key, entry, fr, c, t_in, counter| {
                        if n == VISITS {
                            self.probe_visits::<SIMD, C>(
                                &mut visits,
                                &mut batch,
                                counter,
                                &mut test,
                            );
                            n = 0;
                        }
                        visits[n] = Visit {
                            key,
                            lane: k as u8,
                            entry: entry as u8,
                            l: fr.local(c, t_in),
                        };
                        n += 1;
                    },
                );
            }
            self.probe_visits::<SIMD, C>(&mut visits[..n], &mut batch, counter, &mut test);
        }
        for &(b, m) in &batch.b[..batch.n] {
            test(b as usize, m, counter);
        }
    }

    /// Probes the cells of `visits` (sorted here by cell, then lane), each once, and adds
    /// every reference that starts a run and meets the segment of some visiting ray to
    /// the batch, with the mask of those rays.
    #[inline(always)]
    fn probe_visits<const SIMD: bool, C: QueryCounter>(
        &self,
        visits: &mut [Visit],
        batch: &mut PacketBatch,
        counter: &mut C,
        test: &mut impl FnMut(usize, u32, &mut C),
    ) {
        visits.sort_unstable_by_key(|v| (v.key, v.lane));
        let mut i = 0;
        while i < visits.len() {
            let key = visits[i].key;
            let mut j = i + 1;
            while j < visits.len() && visits[j].key == key {
                j += 1;
            }
            let group = &visits[i..j];
            i = j;
            counter.visit(1);
            let Some(slot) = self.find(key) else {
                continue;
            };
            let (c0, count) = (slot.chunk as usize, slot.count as usize);
            for q in 0..count.div_ceil(CH) {
                let ch = &self.chunks[c0 + q];
                let valid = valid_mask(count - q * CH);
                let mut rays = [0u32; CH];
                let mut any = 0u32;
                for v in group {
                    let mut m = need_mask::<SIMD>(ch, v.entry as u32) & valid;
                    if m != 0 {
                        m &= slab_mask::<SIMD>(ch, &v.l);
                    }
                    any |= m;
                    while m != 0 {
                        let r = m.trailing_zeros() as usize;
                        m &= m - 1;
                        rays[r & (CH - 1)] |= 1 << v.lane;
                    }
                }
                while any != 0 {
                    let r = any.trailing_zeros() as usize;
                    any &= any - 1;
                    let b = ch.block[r & (CH - 1)];
                    prefetch_lines(&self.blocks.blocks[b as usize], 2);
                    prefetch_lines(&self.blocks.index[b as usize * W], 1);
                    batch.b[batch.n] = (b, rays[r & (CH - 1)]);
                    batch.n += 1;
                    if batch.n == BATCH {
                        for &(b, m) in &batch.b[..batch.n] {
                            test(b as usize, m, counter);
                        }
                        batch.n = 0;
                    }
                }
            }
        }
    }

    /// Pushes every reference of the cell's `count` references from chunk `c0` that
    /// starts a run (its face bit for `entry` clear) and passes `mask`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn cell_refs<const SIMD: bool, C: QueryCounter>(
        &self,
        c0: usize,
        count: usize,
        entry: u32,
        batch: &mut Batch,
        counter: &mut C,
        test: &mut impl FnMut(usize, &mut C),
        mask: impl Fn(&Chunk) -> u32,
    ) {
        for j in 0..count.div_ceil(CH) {
            let ch = &self.chunks[c0 + j];
            let mut m = need_mask::<SIMD>(ch, entry) & valid_mask(count - j * CH);
            if m != 0 {
                m &= mask(ch);
            }
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                self.push(batch, ch.block[k], counter, test);
            }
        }
    }

    /// The slot of `key`, if the cell is stored.
    #[inline(always)]
    fn find(&self, key: u64) -> Option<&Slot> {
        let mask = self.slots.len() - 1;
        let mut h = hash(key, self.slot_bits);
        loop {
            let s = &self.slots[h];
            if s.key == key {
                return Some(s);
            }
            if s.key == EMPTY_KEY {
                return None;
            }
            h = (h + 8) & mask;
        }
    }

    /// Adds block `b` to the batch; a full batch is tested by `test`.
    #[inline(always)]
    fn push<C: QueryCounter>(
        &self,
        batch: &mut Batch,
        b: u32,
        counter: &mut C,
        test: &mut impl FnMut(usize, &mut C),
    ) {
        prefetch_lines(&self.blocks.blocks[b as usize], 2);
        prefetch_lines(&self.blocks.index[b as usize * W], 1);
        batch.b[batch.n] = b;
        batch.n += 1;
        if batch.n == BATCH {
            self.flush(batch, counter, test);
        }
    }

    #[inline(always)]
    fn flush<C: QueryCounter>(
        &self,
        batch: &mut Batch,
        counter: &mut C,
        test: &mut impl FnMut(usize, &mut C),
    ) {
        for &b in &batch.b[..batch.n] {
            test(b as usize, counter);
        }
        batch.n = 0;
    }

    /// Calls `test(block)` for every block listed for `p` whose byte box holds `p`.
    #[inline(always)]
    fn point_blocks<const SIMD: bool, C: QueryCounter>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut test: impl FnMut(usize, &mut C),
    ) {
        let pd = [p.x as f64, p.y as f64, p.z as f64];
        // outside the box of all bounds: no ball holds `p` (also rejects NaN)
        if !(0..3).all(|a| self.clip_lo[a] <= pd[a] && pd[a] <= self.clip_hi[a]) {
            return;
        }
        let dn = self.dir_n as usize;
        let dc: [usize; 3] =
            std::array::from_fn(|a| dir_cell(pd[a], self.clip_lo[a], self.dir_scale[a], dn));
        let present = self.dir[(dc[0] * dn + dc[1]) * dn + dc[2]];
        let mut batch = Batch::new();
        for lv in &self.levels {
            if present & (1 << lv.id) == 0
                || !(0..3).all(|a| lv.lo[a] <= pd[a] && pd[a] <= lv.hi[a])
            {
                continue;
            }
            let q: [u64; 3] = std::array::from_fn(|a| quant(pd[a], self.clip_lo[a], lv.scale));
            let c = q.map(|x| x >> SUB_BITS);
            // the position in the window that starts at cell c - 1
            let s = q.map(|x| ((x & ((1 << SUB_BITS) - 1)) + (1 << SUB_BITS)) as u8);
            counter.visit(1);
            let Some(slot) = self.find(key(lv.id, c)) else {
                continue;
            };
            let (c0, count) = (slot.chunk as usize, slot.count as usize);
            for j in 0..count.div_ceil(CH) {
                let ch = &self.chunks[c0 + j];
                let mut m = point_mask::<SIMD>(ch, s) & valid_mask(count - j * CH);
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    self.push(&mut batch, ch.block[k], counter, &mut test);
                }
            }
        }
        self.flush(&mut batch, counter, &mut test);
    }

    /// [`crate::index::SphereIndex::covering_counted`] on the SIMD (`SIMD = true`) or the
    /// scalar path; both report the same spheres in the same order.
    pub fn covering_with<const SIMD: bool, C: QueryCounter, F: FnMut(u32)>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut f: F,
    ) {
        if self.levels.is_empty() || !p.is_finite() {
            return;
        }
        self.point_blocks::<SIMD, C>(p, counter, |b, counter| {
            self.blocks
                .covering::<SIMD, C, F>(b, 1, W as u32, p, counter, &mut f)
        });
    }

    /// [`crate::index::SphereIndex::crossing_counted`] on the SIMD (`SIMD = true`) or the
    /// scalar path; both report the same hits in the same order.
    pub fn crossing_with<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        mut f: F,
    ) {
        if self.levels.is_empty() {
            return;
        }
        let Some(seg) = Segment::new(origin, dir, t_min, t_max) else {
            return;
        };
        let seg8 = Segment8::new(&seg);
        let mut test = |b: usize, counter: &mut C| {
            self.blocks
                .crossing::<SIMD, C, F>(b, 1, W as u32, &seg, &seg8, counter, &mut f)
        };
        if seg.is_point() {
            // the point `o`: every ball that can hold it is found by the point query
            self.point_blocks::<SIMD, C>(seg.o, counter, test);
            return;
        }
        if slab_error(origin, self.c_lo, self.c_ext, self.scale_len) > 0.5 * self.margin {
            // too far for the margin: test every sphere once
            counter.visit(1);
            let n = self.stats.spheres as u32;
            let nb = self.blocks.blocks.len();
            self.blocks
                .crossing::<SIMD, C, F>(0, nb, n, &seg, &seg8, counter, &mut f);
            return;
        }
        match self.route(&seg) {
            Route::Miss => return,
            Route::Tree(sl, t0, t1) => {
                self.tree_crossing::<SIMD, C, F>(sl, t0, t1, &seg, &seg8, counter, &mut f);
                return;
            }
            Route::Levels => {}
        }
        let line = Line64::new(origin, dir);
        let Some((t0, t1)) = line.clip(
            self.clip_lo,
            self.clip_hi,
            seg.t_min as f64,
            seg.t_max as f64,
        ) else {
            return;
        };
        let mut batch = Batch::new();
        for lv in &self.levels {
            self.level_walk(
                lv,
                &line,
                t0,
                t1,
                counter,
                |k, entry, fr, c, t_in, counter| {
                    counter.visit(1);
                    let Some(slot) = self.find(k) else {
                        return;
                    };
                    let l = fr.local(c, t_in);
                    let (c0, count) = (slot.chunk as usize, slot.count as usize);
                    if l.u1 * fr.dmax <= SHORT {
                        let Some(p) = Pieces::new(&l, &fr.dl, &self.chunks[c0].union) else {
                            return;
                        };
                        self.cell_refs::<SIMD, C>(
                            c0,
                            count,
                            entry,
                            &mut batch,
                            counter,
                            &mut test,
                            |ch| p.mask::<SIMD>(ch),
                        );
                    } else {
                        self.cell_refs::<SIMD, C>(
                            c0,
                            count,
                            entry,
                            &mut batch,
                            counter,
                            &mut test,
                            |ch| slab_mask::<SIMD>(ch, &l),
                        );
                    }
                },
            );
        }
        self.flush(&mut batch, counter, &mut test);
    }

    /// The block tree's answer for a segment routed to it ([`HashTree::route`]): the met
    /// blocks in runs, each run prefetched, then tested with branch-free hit writes.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn tree_crossing<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        sl: Slab,
        t0: f32,
        t1: f32,
        seg: &Segment,
        seg8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        let ts = TreeSlab::new(sl, t0, t1);
        self.tree.walk::<SIMD, C>(&ts, counter, |bs, counter| {
            for &b in bs {
                prefetch_lines(&self.blocks.blocks[b as usize], 2);
                prefetch_lines(&self.blocks.index[b as usize * W], 1);
            }
            self.blocks
                .crossing_list::<SIMD, C, F>(bs, seg, seg8, counter, f);
        });
    }

    /// How a segment (not a point, origin near enough for the margin) is answered: its
    /// chord in the box of all bounds (clipped by the kd-tree's slab test) walks the
    /// block tree when it is at least [`HashTree::tree_chord`] long, else the levels.
    #[inline(always)]
    fn route(&self, seg: &Segment) -> Route {
        if !self.tree_chord.is_finite() {
            return Route::Levels;
        }
        let (o, d) = (seg.o, seg.d);
        let s = Slab {
            o: o.to_array(),
            inv: [1.0 / d.x, 1.0 / d.y, 1.0 / d.z],
            pad: [0.0; 3],
        };
        let root = Node {
            min: self.clip_lo.map(|x| x as f32),
            a: 0,
            max: self.clip_hi.map(|x| x as f32),
            b: 0,
        };
        let (t0, t1) = KdTree::slab::<false>(&root, &s, seg.t_min, seg.t_max);
        let meets = t0 <= t1;
        if !meets {
            // also when a bound is NaN
            return Route::Miss;
        }
        if (t1 - t0) * d.length() >= self.tree_chord {
            Route::Tree(s, t0, t1)
        } else {
            Route::Levels
        }
    }

    /// One level's DDA over `[t0, t1]`: calls `cell(key, entry, frame, c, t_in)` for every
    /// cell it visits in an occupied coarse cell (`entry`: the face it entered through,
    /// `NO_FACE` for the first cell of a run), in DDA order. The one walk of both the
    /// single and the packet segment query.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn level_walk<C: QueryCounter>(
        &self,
        lv: &Level,
        line: &Line64,
        t0: f64,
        t1: f64,
        counter: &mut C,
        mut cell: impl FnMut(u64, u32, &Frame, [u64; 3], f64, &mut C),
    ) {
        let Some((t0, t1)) = line.clip(lv.lo, lv.hi, t0, t1) else {
            return;
        };
        let s = lv.scale;
        let go: [f64; 3] = std::array::from_fn(|a| (line.o[a] - self.clip_lo[a]) * s);
        let dq: [f64; 3] = line.d.map(|x| x * s);
        // no division per level: the query's reciprocals scaled
        let inv = line.inv.map(|x| x * lv.inv_scale);
        let cell_of = |a: usize, t: f64| -> u64 { quant_scaled(go[a] + t * dq[a]) >> SUB_BITS };
        let mut c: [u64; 3] = std::array::from_fn(|a| cell_of(a, t0));
        let cw = (1u64 << SUB_BITS) as f64;
        // the parameter of the next wall along `a` of the cell `c` of `size` cells
        let wall = |a: usize, c: u64, size: u64| -> f64 {
            if dq[a] > 0.0 {
                ((c + 1) as f64 * size as f64 * cw - go[a]) * inv[a]
            } else if dq[a] < 0.0 {
                (c as f64 * size as f64 * cw - go[a]) * inv[a]
            } else {
                f64::INFINITY
            }
        };
        let mut next: [f64; 3] = std::array::from_fn(|a| wall(a, c[a], 1));
        let dl = dq.map(|x| x as f32);
        let frame = Frame {
            go,
            dq,
            dl,
            dmax: dl.iter().fold(0.0f32, |m, x| max(m, x.abs())),
            linv: inv.map(|x| x as f32),
            t0,
            t1,
        };
        let mut t_in = t0;
        let mut entry = NO_FACE;
        let mut cur_coarse = EMPTY_KEY;
        let mut occupied: Option<&Occupancy> = None;
        // the walk may have left its coarse cell (a step across a coarse boundary, a skip)
        let mut fresh = true;
        let cm = (1u64 << COARSE_BITS) - 1;
        'walk: loop {
            // (every way to the next iteration sets `fresh` again)
            if fresh {
                let ck = coarse_key(lv.id, c);
                if ck != cur_coarse {
                    cur_coarse = ck;
                    counter.visit(1);
                    occupied = self.find(ck).map(|s| &self.occupancy[s.chunk as usize]);
                }
            }
            let Some(occ) = occupied else {
                // no stored cell in this coarse cell: go on from where the segment leaves
                // it. Its cells list nothing, so no run crosses it, and the cell where the
                // walk resumes starts fresh (every reference tested); coordinates never
                // move back, so no cell is visited twice.
                let cc = c.map(|x| x >> COARSE_BITS);
                let size = 1u64 << COARSE_BITS;
                let nw: [f64; 3] = std::array::from_fn(|a| wall(a, cc[a], size));
                let mut a = 0;
                if nw[1] < nw[a] {
                    a = 1;
                }
                if nw[2] < nw[a] {
                    a = 2;
                }
                let tn = nw[a];
                if tn.is_nan() || tn > t1 {
                    break;
                }
                let mut nc = c;
                for b in 0..3 {
                    if b == a {
                        if dq[a] > 0.0 {
                            nc[a] = (cc[a] + 1) << COARSE_BITS;
                            if nc[a] > CELL_MAX {
                                break 'walk;
                            }
                        } else {
                            if cc[a] == 0 {
                                break 'walk;
                            }
                            nc[a] = (cc[a] << COARSE_BITS) - 1;
                        }
                    } else if dq[b] > 0.0 {
                        nc[b] = cell_of(b, tn).max(c[b]);
                    } else if dq[b] < 0.0 {
                        nc[b] = cell_of(b, tn).min(c[b]);
                    }
                }
                c = nc;
                next = std::array::from_fn(|a| wall(a, c[a], 1));
                t_in = tn.max(t_in);
                entry = NO_FACE;
                fresh = true;
                continue;
            };
            let i = occupancy_bit(c);
            if (occ[i / 64] >> (i % 64)) & 1 != 0 {
                cell(key(lv.id, c), entry, &frame, c, t_in, counter);
            }
            // (entering from a cell that is not stored needs no care: no block is listed
            // there, so no reference of the next cell has the face bit of that face)
            // the next wall
            let mut a = 0;
            if next[1] < next[a] {
                a = 1;
            }
            if next[2] < next[a] {
                a = 2;
            }
            let tn = next[a];
            if tn.is_nan() || tn > t1 {
                break;
            }
            if dq[a] > 0.0 {
                if c[a] >= CELL_MAX {
                    break;
                }
                c[a] += 1;
                entry = 2 * a as u32;
                fresh = c[a] & cm == 0;
            } else {
                if c[a] == 0 {
                    break;
                }
                c[a] -= 1;
                entry = 2 * a as u32 + 1;
                fresh = c[a] & cm == cm;
            }
            next[a] = wall(a, c[a], 1);
            t_in = tn.max(t_in);
        }
    }
}
