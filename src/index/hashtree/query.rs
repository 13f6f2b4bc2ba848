//! The two queries of the tree of hash tables (see the parent module's docs).

use super::build::{group_range, hash};
use super::{Bucket, EMPTY, Group, HAS_SUB, HashTree, RefBlock, SUB, SUBS, Table};
use crate::index::QueryCounter;
use crate::index::blocks::W;
use crate::index::geom::{CrossingHit, Segment};
use crate::index::kdtree::{KdTree, Node, Slab, slab_error};
use crate::index::simd::Segment8;
use crate::math::Vec3;
use std::mem::MaybeUninit;
use wide::{f32x4, f32x8, u32x8};

/// All lanes.
const ALL: u32 = 0xff;

/// Groups a point query collects before it fetches their sub-boxes.
const POINT_BATCH: usize = 16;

/// Groups a segment query collects in a cell before it fetches their sub-boxes.
const SEG_BATCH: usize = 16;

/// Hints the cache to fetch the `lines` 64-byte lines from `r` (a prefetch never faults).
#[inline(always)]
fn prefetch_lines<T>(r: &T, lines: usize) {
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

/// `need` selector meaning "every reference is a run start" (first cell of a pass).
const NEED_ALL: u32 = 8;

/// Lanes of `rb` whose flag bit `bit` is clear (`bit = NEED_ALL`: all lanes).
#[inline(always)]
fn need_mask(rb: &RefBlock, bit: u32) -> u32 {
    if bit == NEED_ALL {
        return ALL;
    }
    let x = (!u64::from_le_bytes(rb.flags) >> bit) & 0x0101_0101_0101_0101;
    // gathers the low bit of every byte into one byte
    (x.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32
}

/// The lanes `0..left` of a block (all 8 when `left >= 8`).
#[inline(always)]
fn valid_mask(left: usize) -> u32 {
    if left >= 8 { ALL } else { (1u32 << left) - 1 }
}

/// Lanes of `rb` whose box holds `p` (`min <= p <= max` on every axis).
#[inline(always)]
fn contains8(rb: &RefBlock, p: Vec3) -> u32 {
    let mut m = f32x8::splat(0.0).simd_le(f32x8::splat(0.0));
    for a in 0..3 {
        let pa = f32x8::splat(p[a]);
        m = m & f32x8::from(rb.lo[a]).simd_le(pa) & pa.simd_le(f32x8::from(rb.hi[a]));
    }
    m.to_bitmask()
}

/// Sub-boxes of `g` that hold `p`.
#[inline(always)]
fn contains4(g: &Group, p: Vec3) -> u32 {
    let mut m = f32x4::splat(0.0).simd_le(f32x4::splat(0.0));
    for a in 0..3 {
        let pa = f32x4::splat(p[a]);
        m = m & f32x4::from(g.lo[a]).simd_le(pa) & pa.simd_le(f32x4::from(g.hi[a]));
    }
    m.to_bitmask() & ((1u32 << g.nblocks) - 1)
}

/// Lanes of `rb` whose box the segment meets within `[t0, t1]` (slab test with the
/// compare-and-select minima of [`KdTree::slab`], so both paths decide alike).
#[inline(always)]
fn slab8(rb: &RefBlock, s: &Slab, t0: f32, t1: f32) -> u32 {
    let mut lo = f32x8::splat(t0);
    let mut hi = f32x8::splat(t1);
    for a in 0..3 {
        let o = f32x8::splat(s.o[a]);
        let inv = f32x8::splat(s.inv[a]);
        let ta = (f32x8::from(rb.lo[a]) - o) * inv;
        let tb = (f32x8::from(rb.hi[a]) - o) * inv;
        lo = lo.fast_max(ta.fast_min(tb));
        hi = hi.fast_min(ta.fast_max(tb));
    }
    lo.simd_le(hi).to_bitmask()
}

/// Sub-boxes of `g` that the segment meets within `[t0, t1]` (as [`slab8`]).
#[inline(always)]
fn slab4(g: &Group, s: &Slab, t0: f32, t1: f32) -> u32 {
    let mut lo = f32x4::splat(t0);
    let mut hi = f32x4::splat(t1);
    for a in 0..3 {
        let o = f32x4::splat(s.o[a]);
        let inv = f32x4::splat(s.inv[a]);
        let ta = (f32x4::from(g.lo[a]) - o) * inv;
        let tb = (f32x4::from(g.hi[a]) - o) * inv;
        lo = lo.fast_max(ta.fast_min(tb));
        hi = hi.fast_min(ta.fast_max(tb));
    }
    lo.simd_le(hi).to_bitmask() & ((1u32 << g.nblocks) - 1)
}

/// Sub-box `j` of `g` as a node (for the scalar path).
#[inline(always)]
fn sub_node(g: &Group, j: usize) -> Node {
    Node {
        min: [g.lo[0][j], g.lo[1][j], g.lo[2][j]],
        a: 0,
        max: [g.hi[0][j], g.hi[1][j], g.hi[2][j]],
        b: 0,
    }
}

/// Spheres in block `j` of `g` (every block but the last is full).
#[inline(always)]
fn block_len(g: &Group, j: usize) -> u32 {
    (g.count - (j * W) as u32).min(W as u32)
}

/// Per-query terms of a segment.
struct Query<'s> {
    seg: &'s Segment,
    seg8: Segment8,
    slab: Slab,
    o: [f64; 3],
    d: [f64; 3],
    inv: [f64; 3],
    step: [i32; 3],
}

/// One table's pass: what hit decisions need.
struct PassCtx<'t> {
    t: &'t Table,
    /// Per axis: `lo + base * width - o`, so that the wall of local plane `j` lies at
    /// parameter `(wall0 + j * width) * inv` (see [`HashTree::wall`]).
    wall0: [f64; 3],
    /// The DDA stops before any wall at or beyond this parameter.
    t_exit: f64,
    /// Upper end of the pass's ownership interval.
    own_hi: f64,
}

/// The cell a candidate is tested in, with the DDA state there.
struct CellCtx {
    c: [u32; 3],
    /// Parameters of the next wall per axis.
    next: [f64; 3],
    /// Ownership interval of the cell.
    lo: f64,
    hi: f64,
}

/// A hit whose `tc` lies beyond its run-start cell, waiting for the DDA to reach `tc`.
#[derive(Clone, Copy, Debug)]
struct Pending {
    tc: f64,
    lo: [u32; 3],
    hi: [u32; 3],
    hit: CrossingHit,
}

/// Capacity of the pending buffer (a full buffer resolves new hits by walking ahead).
const PENDING: usize = 64;

/// The pending hits of the current pass: a fixed array on the stack (no allocation, and
/// no initialisation cost: slots `0..n` are the only ones ever read).
struct Pend {
    items: [MaybeUninit<Pending>; PENDING],
    n: usize,
    cap: usize,
}

impl Pend {
    #[inline(always)]
    fn new(cap: usize) -> Self {
        Self {
            items: [const { MaybeUninit::uninit() }; PENDING],
            n: 0,
            cap: cap.min(PENDING),
        }
    }

    #[inline(always)]
    fn push(&mut self, p: Pending) -> bool {
        if self.n >= self.cap {
            return false;
        }
        self.items[self.n].write(p);
        self.n += 1;
        true
    }

    #[inline(always)]
    fn get(&self, k: usize) -> Pending {
        assert!(k < self.n);
        // SAFETY: slots below `n` were written by `push` (or moved there by
        // `swap_remove`, which only moves written slots).
        unsafe { self.items[k].assume_init() }
    }

    /// Removes slot `k` (`< n`), moving the last item into it.
    #[inline(always)]
    fn swap_remove(&mut self, k: usize) {
        debug_assert!(k < self.n);
        self.n -= 1;
        self.items[k] = self.items[self.n];
    }
}

impl HashTree {
    /// The cell of `key` in table `t` (its first reference block, or [`SUB`]` | table`),
    /// comparing the 8 keys of a bucket at once (`SIMD`) or one by one.
    #[inline(always)]
    fn probe<const SIMD: bool, C: QueryCounter>(
        &self,
        t: &Table,
        key: u32,
        counter: &mut C,
    ) -> Option<u32> {
        let mask = (1u32 << t.bucket_bits) - 1;
        let mut b = hash(key, t.bucket_bits);
        loop {
            counter.visit(1);
            let bucket = &self.buckets[(t.bucket_start + b) as usize];
            if SIMD {
                let m = u32x8::from(bucket.keys)
                    .simd_eq(u32x8::splat(key))
                    .to_bitmask();
                if m != 0 {
                    return Some(bucket.vals[m.trailing_zeros() as usize]);
                }
            } else if let Some(k) = bucket.keys.iter().position(|&x| x == key) {
                return Some(bucket.vals[k]);
            }
            if bucket.keys[7] == EMPTY {
                return None;
            }
            b = (b + 1) & mask;
        }
    }

    /// Hints the cache to fetch the home bucket of `key` in table `t`.
    #[inline(always)]
    fn prefetch(&self, t: &Table, key: u32) {
        let i = (t.bucket_start + hash(key, t.bucket_bits)) as usize;
        if let Some(b) = self.buckets.get(i) {
            #[cfg(all(target_arch = "x86_64", target_feature = "sse"))]
            // SAFETY: a prefetch never faults and has no architectural effect; the
            // pointer comes from a live reference.
            unsafe {
                use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
                _mm_prefetch::<_MM_HINT_T0>(b as *const Bucket as *const i8);
            }
            #[cfg(not(all(target_arch = "x86_64", target_feature = "sse")))]
            let _ = b;
        }
    }

    #[inline(always)]
    fn local(t: &Table, a: usize, level_coord: u64) -> u32 {
        if level_coord <= t.base[a] {
            0
        } else {
            (level_coord - t.base[a]).min(t.dims_m1[a] as u64) as u32
        }
    }

    #[inline(always)]
    fn key(t: &Table, c: [u32; 3]) -> u32 {
        c[0] << t.key_shift[0] | c[1] << t.key_shift[1] | c[2] << t.key_shift[2]
    }

    /// Walks the chain of tables holding `p`: `list(first block, count)` for every big
    /// list and the final cell's list (of references).
    #[inline(always)]
    fn point_walk<const SIMD: bool, C: QueryCounter>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut list: impl FnMut(usize, usize, &mut C),
    ) {
        let g = &self.grid;
        let q = [
            g.quant(0, p.x as f64),
            g.quant(1, p.y as f64),
            g.quant(2, p.z as f64),
        ];
        let mut ti = 0usize;
        loop {
            let t = &self.tables[ti];
            if t.big_count > 0 {
                list(t.big_start as usize, t.big_count as usize, counter);
            }
            let c = std::array::from_fn(|a| Self::local(t, a, q[a] >> t.shift[a]));
            let Some(v) = self.probe::<SIMD, C>(t, Self::key(t, c), counter) else {
                return;
            };
            if v & SUB == 0 {
                list(v as usize, self.refs[v as usize].count as usize, counter);
                return;
            }
            ti = (v & !SUB) as usize;
        }
    }

    /// Calls `group(g)` for every group of references `b0 ..` (`count` of them) whose
    /// bounds hold `p`, in reference order.
    #[inline(always)]
    fn point_list<const SIMD: bool, C: QueryCounter>(
        &self,
        b0: usize,
        count: usize,
        p: Vec3,
        counter: &mut C,
        mut group: impl FnMut(u32, &mut C),
    ) {
        counter.visit(count as u32);
        for j in 0..count.div_ceil(W) {
            let rb = &self.refs[b0 + j];
            if SIMD {
                let mut m = contains8(rb, p) & valid_mask(count - j * W);
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    group(rb.group[k], counter);
                }
            } else {
                for k in 0..(count - j * W).min(W) {
                    let gi = rb.group[k] as usize;
                    if KdTree::contains(&self.bounds[gi], p) {
                        group(gi as u32, counter);
                    }
                }
            }
        }
    }

    /// Sub-boxes of `g` that hold `p` (8-wide or scalar: the same).
    #[inline(always)]
    fn point_subs<const SIMD: bool>(g: &Group, p: Vec3) -> u32 {
        if SIMD {
            contains4(g, p)
        } else {
            (0..g.nblocks as usize)
                .filter(|&j| KdTree::contains(&sub_node(g, j), p))
                .fold(0, |m, j| m | 1 << j)
        }
    }

    /// [`crate::index::SphereIndex::covering_counted`] on the 8-wide (`SIMD = true`) or
    /// the scalar path (scalar probes and sphere tests); both report the same spheres in
    /// the same order.
    pub fn covering_with<const SIMD: bool, C: QueryCounter, F: FnMut(u32)>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut f: F,
    ) {
        if self.empty || !p.is_finite() {
            return;
        }
        self.point_blocks::<SIMD, C>(p, counter, |b, len, counter| {
            self.blocks
                .covering::<SIMD, C, F>(b, 1, len, p, counter, &mut f);
        });
    }

    /// Calls `blk(block, spheres, counter)` for every sphere block of the groups listed for
    /// `p` whose sub-box holds `p`, in reference order. Groups are collected in batches of
    /// [`POINT_BATCH`] and their sub-boxes and blocks prefetched a batch at a time, so the
    /// cache misses of a batch overlap instead of forming one dependent chain per group.
    #[inline(always)]
    fn point_blocks<const SIMD: bool, C: QueryCounter>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut blk: impl FnMut(usize, u32, &mut C),
    ) {
        self.point_walk::<SIMD, C>(p, counter, |b0, count, counter| {
            let mut gs = [0u32; POINT_BATCH];
            let mut ng = 0usize;
            self.point_list::<SIMD, C>(b0, count, p, counter, |gi, counter| {
                prefetch_lines(&self.groups[gi as usize], 2);
                gs[ng] = gi;
                ng += 1;
                if ng == POINT_BATCH {
                    self.point_batch::<SIMD, C>(&gs, p, counter, &mut blk);
                    ng = 0;
                }
            });
            self.point_batch::<SIMD, C>(&gs[..ng], p, counter, &mut blk);
        });
    }

    /// The sub-box tests of a batch of groups, then `blk` for the blocks they select.
    #[inline(always)]
    fn point_batch<const SIMD: bool, C: QueryCounter>(
        &self,
        gs: &[u32],
        p: Vec3,
        counter: &mut C,
        blk: &mut impl FnMut(usize, u32, &mut C),
    ) {
        let mut bs = [(0u32, 0u32); POINT_BATCH * SUBS];
        let mut nb = 0usize;
        for &gi in gs {
            let g = &self.groups[gi as usize];
            let mut m = Self::point_subs::<SIMD>(g, p);
            counter.visit(g.nblocks);
            while m != 0 {
                let j = m.trailing_zeros() as usize;
                m &= m - 1;
                let b = g.block as usize + j;
                prefetch_lines(&self.blocks.blocks[b], 2);
                bs[nb] = (b as u32, block_len(g, j));
                nb += 1;
            }
        }
        for &(b, len) in &bs[..nb] {
            blk(b as usize, len, counter);
        }
    }

    /// [`crate::index::SphereIndex::crossing_counted`] on the 8-wide (`SIMD = true`) or
    /// the scalar path; both report the same hits in the same order.
    pub fn crossing_with<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        mut f: F,
    ) {
        if self.empty {
            return;
        }
        let Some(seg) = Segment::new(origin, dir, t_min, t_max) else {
            return;
        };
        let seg8 = Segment8::new(&seg);
        if seg.is_point() {
            // the point `o`: the point walk finds every ball that can hold it
            self.point_blocks::<SIMD, C>(seg.o, counter, |b, len, counter| {
                self.blocks
                    .crossing::<SIMD, C, F>(b, 1, len, &seg, &seg8, counter, &mut f);
            });
            return;
        }
        let g = &self.grid;
        if slab_error(origin, g.lo, g.ext, g.scale_len) > 0.5 * g.margin {
            // too far for the margin: test every sphere once
            counter.visit(1);
            let nb = self.blocks.blocks.len();
            let n = self.stats.spheres as u32;
            self.blocks
                .crossing::<SIMD, C, F>(0, nb, n, &seg, &seg8, counter, &mut f);
            return;
        }
        let d = [dir.x as f64, dir.y as f64, dir.z as f64];
        let q = Query {
            seg: &seg,
            seg8,
            slab: Slab {
                o: origin.to_array(),
                inv: [1.0 / dir.x, 1.0 / dir.y, 1.0 / dir.z],
                pad: [0.0; 3],
            },
            o: [origin.x as f64, origin.y as f64, origin.z as f64],
            d,
            inv: d.map(|x| 1.0 / x),
            step: d.map(|x| {
                if x > 0.0 {
                    1
                } else if x < 0.0 {
                    -1
                } else {
                    0
                }
            }),
        };
        // clip to the bounds of all spheres
        let mut t0 = seg.t_min as f64;
        let mut t1 = seg.t_max as f64;
        for a in 0..3 {
            if q.d[a] == 0.0 {
                if q.o[a] < self.clip_lo[a] || q.o[a] > self.clip_hi[a] {
                    return;
                }
                continue;
            }
            let ta = (self.clip_lo[a] - q.o[a]) * q.inv[a];
            let tb = (self.clip_hi[a] - q.o[a]) * q.inv[a];
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        let meets = t0 <= t1;
        if !meets {
            // also when a bound is NaN
            return;
        }
        let mut pend = Pend::new(self.pending_cap);
        self.pass::<SIMD, C, F>(
            0,
            &q,
            t0,
            t1,
            f64::NEG_INFINITY,
            f64::INFINITY,
            &mut pend,
            counter,
            &mut f,
        );
    }

    /// Parameter of the wall of cell `ca` ahead along axis `a` (infinite at the core's
    /// border). The DDA, the run ends and the resolution of pending hits all use this one
    /// function, so they agree exactly on where a cell ends.
    #[inline(always)]
    fn wall(p: &PassCtx, q: &Query, a: usize, ca: u32) -> f64 {
        let j = match q.step[a] {
            1 if ca < p.t.dims_m1[a] => ca + 1,
            -1 if ca > 0 => ca,
            _ => return f64::INFINITY,
        };
        (p.wall0[a] + j as f64 * p.t.width[a]) * q.inv[a]
    }

    /// The cell range of group `gi` in table `t` (as the build computed it).
    #[inline(always)]
    fn range(&self, t: &Table, gi: u32) -> ([u32; 3], [u32; 3]) {
        let (glo, ghi) = group_range(&self.group_q[gi as usize], t.shift);
        (
            std::array::from_fn(|a| Self::local(t, a, glo[a])),
            std::array::from_fn(|a| Self::local(t, a, ghi[a])),
        )
    }

    /// The axis whose wall is crossed at `tn` (ties: x before y before z).
    #[inline(always)]
    fn axis_of(next: &[f64; 3], tn: f64) -> usize {
        if next[0] == tn {
            0
        } else if next[1] == tn {
            1
        } else {
            2
        }
    }

    /// The end of a group's run in the current table when its range holds no sub-table
    /// cell: the first wall of the range ahead (or the pass's end).
    #[inline(always)]
    fn run_end(&self, q: &Query, p: &PassCtx, gi: u32) -> f64 {
        let (lo, hi) = self.range(p.t, gi);
        let mut end = p.own_hi;
        for a in 0..3 {
            let w = match q.step[a] {
                1 => Self::wall(p, q, a, hi[a]),
                -1 => Self::wall(p, q, a, lo[a]),
                _ => f64::INFINITY,
            };
            if w < p.t_exit && w < end {
                end = w;
            }
        }
        end
    }

    /// A hit of a group whose range holds a sub-table cell, with `tc` beyond its run-start
    /// cell: kept pending until the DDA reaches the cell of `tc` along cells of this
    /// table that list the group (or resolved by walking ahead when the buffer is full).
    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    #[cold]
    fn defer<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        q: &Query,
        p: &PassCtx,
        cell: &CellCtx,
        gi: u32,
        tc: f64,
        hit: CrossingHit,
        pend: &mut Pend,
        counter: &mut C,
        f: &mut F,
    ) {
        let (lo, hi) = self.range(p.t, gi);
        if pend.push(Pending { tc, lo, hi, hit }) {
            return;
        }
        // buffer full: walk ahead along the DDA to the cell of tc
        let t = p.t;
        let mut c = cell.c;
        let mut next = cell.next;
        loop {
            let tn = next[0].min(next[1]).min(next[2]);
            if tn >= p.t_exit || tn.is_nan() {
                return;
            }
            let a = Self::axis_of(&next, tn);
            c[a] = (c[a] as i64 + q.step[a] as i64) as u32;
            if c[a] < lo[a] || c[a] > hi[a] {
                return;
            }
            match self.probe::<SIMD, C>(t, Self::key(t, c), counter) {
                Some(v) if v & SUB == 0 => {}
                _ => return,
            }
            next[a] = Self::wall(p, q, a, c[a]);
            let tn2 = next[0].min(next[1]).min(next[2]);
            let cell_hi = if tn2 < p.t_exit { tn2 } else { p.own_hi };
            if tc < cell_hi {
                counter.hit();
                f(hit);
                return;
            }
        }
    }

    /// Tests a batch of groups `(group, flags)` found at their run starts: their
    /// sub-boxes, then the blocks of those the segment meets; reports the hits the runs
    /// own: `tc` in this cell, or beyond it but before the run's end (see the module
    /// docs). The sub-boxes and then the blocks of the whole batch are prefetched before
    /// they are tested, so their cache misses overlap; hits come in group order.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn test_groups<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        q: &Query,
        p: &PassCtx,
        cell: &CellCtx,
        gs: &[(u32, u8)],
        pend: &mut Pend,
        counter: &mut C,
        f: &mut F,
    ) {
        let (t_min, t_max) = (q.seg.t_min, q.seg.t_max);
        // (block, spheres, batch entry)
        let mut bs = [(0u32, 0u8, 0u8); SEG_BATCH * SUBS];
        let mut nb = 0usize;
        for (i, &(gi, _)) in gs.iter().enumerate() {
            let g = &self.groups[gi as usize];
            let mut subs = if SIMD {
                slab4(g, &q.slab, t_min, t_max)
            } else {
                (0..g.nblocks as usize)
                    .filter(|&j| {
                        let (a, b) = KdTree::slab::<false>(&sub_node(g, j), &q.slab, t_min, t_max);
                        a <= b
                    })
                    .fold(0, |m, j| m | 1 << j)
            };
            counter.visit(g.nblocks);
            while subs != 0 {
                let j = subs.trailing_zeros() as usize;
                subs &= subs - 1;
                let b = g.block as usize + j;
                prefetch_lines(&self.blocks.blocks[b], 2);
                bs[nb] = (b as u32, block_len(g, j) as u8, i as u8);
                nb += 1;
            }
        }
        let mut run_end = [f64::NAN; SEG_BATCH];
        for &(b, len, i) in &bs[..nb] {
            let (b, i) = (b as usize, i as usize);
            let (gi, flags) = gs[i];
            counter.test(len as u32);
            let (mut m, tp, ds) = self.blocks.test::<SIMD>(b, q.seg, &q.seg8);
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                let tc = tp[k].max(t_min).min(t_max) as f64;
                if tc < cell.lo {
                    continue;
                }
                let hit = CrossingHit {
                    index: self.blocks.index[b * W + k],
                    t_proj: tp[k],
                    dist_sq: ds[k],
                };
                if tc < cell.hi {
                    counter.hit();
                    f(hit);
                } else if cell.hi < p.own_hi {
                    if flags & HAS_SUB == 0 {
                        if run_end[i].is_nan() {
                            run_end[i] = self.run_end(q, p, gi);
                        }
                        if tc < run_end[i] {
                            counter.hit();
                            f(hit);
                        }
                    } else {
                        self.defer::<SIMD, C, F>(q, p, cell, gi, tc, hit, pend, counter, f);
                    }
                }
            }
        }
    }

    /// Tests the groups of the references `count` from block `b0` selected by `need`:
    /// the segment against the group's bounds (8 groups at a time on the SIMD path), then
    /// (in batches of [`SEG_BATCH`]) against their sub-boxes and spheres.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn test_cell<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        q: &Query,
        p: &PassCtx,
        cell: &CellCtx,
        b0: usize,
        count: usize,
        need: u32,
        pend: &mut Pend,
        counter: &mut C,
        f: &mut F,
    ) {
        let (t_min, t_max) = (q.seg.t_min, q.seg.t_max);
        let mut gs = [(0u32, 0u8); SEG_BATCH];
        let mut ng = 0usize;
        for j in 0..count.div_ceil(W) {
            let rb = &self.refs[b0 + j];
            let need_m = need_mask(rb, need) & valid_mask(count - j * W);
            if need_m == 0 {
                continue;
            }
            counter.visit(need_m.count_ones());
            let mut m = if SIMD {
                slab8(rb, &q.slab, t_min, t_max) & need_m
            } else {
                let mut m = 0;
                for k in 0..W {
                    if need_m >> k & 1 == 1 {
                        let nd = &self.bounds[rb.group[k] as usize];
                        let (a, b) = KdTree::slab::<false>(nd, &q.slab, t_min, t_max);
                        if a <= b {
                            m |= 1 << k;
                        }
                    }
                }
                m
            };
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                let gi = rb.group[k];
                prefetch_lines(&self.groups[gi as usize], 2);
                gs[ng] = (gi, rb.flags[k]);
                ng += 1;
                if ng == SEG_BATCH {
                    self.test_groups::<SIMD, C, F>(q, p, cell, &gs, pend, counter, f);
                    ng = 0;
                }
            }
        }
        if ng > 0 {
            self.test_groups::<SIMD, C, F>(q, p, cell, &gs[..ng], pend, counter, f);
        }
    }

    /// One table's DDA over `[t_enter, t_exit]`; `[own_lo, own_hi)` is the ownership
    /// interval of the pass (its parent cell's).
    #[allow(clippy::too_many_arguments)]
    fn pass<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        ti: usize,
        q: &Query,
        t_enter: f64,
        t_exit: f64,
        own_lo: f64,
        own_hi: f64,
        pend: &mut Pend,
        counter: &mut C,
        f: &mut F,
    ) {
        let g = &self.grid;
        let t = &self.tables[ti];
        // clip to the bounds of the groups the table lists: no hit lies outside them (the
        // root pass is clipped to the same box already)
        let (mut t_enter, mut t_exit) = (t_enter, t_exit);
        if ti != 0 {
            for a in 0..3 {
                if q.d[a] == 0.0 {
                    if q.o[a] < t.clip_lo[a] || q.o[a] > t.clip_hi[a] {
                        return;
                    }
                    continue;
                }
                let ta = (t.clip_lo[a] - q.o[a]) * q.inv[a];
                let tb = (t.clip_hi[a] - q.o[a]) * q.inv[a];
                t_enter = t_enter.max(ta.min(tb));
                t_exit = t_exit.min(ta.max(tb));
            }
            let meets = t_enter <= t_exit;
            if !meets {
                return;
            }
        }
        let p = PassCtx {
            t,
            wall0: std::array::from_fn(|a| g.lo[a] + t.base[a] as f64 * t.width[a] - q.o[a]),
            t_exit,
            own_hi,
        };
        // start cell: the point at t_enter, clamped into the table
        let c0: [u32; 3] = std::array::from_fn(|a| {
            let x = q.o[a] + t_enter * q.d[a];
            Self::local(t, a, g.quant(a, x) >> t.shift[a])
        });
        let mut c = c0;
        let mut next = [0.0f64; 3];
        for a in 0..3 {
            next[a] = Self::wall(&p, q, a, c[a]);
        }
        debug_assert_eq!(pend.n, 0);
        if t.big_count > 0 {
            // big groups: the pass is their run
            let cell = CellCtx {
                c,
                next,
                lo: own_lo,
                hi: own_hi,
            };
            self.test_cell::<SIMD, C, F>(
                q,
                &p,
                &cell,
                t.big_start as usize,
                t.big_count as usize,
                NEED_ALL,
                pend,
                counter,
                f,
            );
            debug_assert_eq!(pend.n, 0);
        }
        let mut need = NEED_ALL;
        let mut step_axis = 0usize;
        let mut t_cur = t_enter;
        let mut lo = own_lo;
        loop {
            let tn = next[0].min(next[1]).min(next[2]);
            let last = tn >= t_exit || tn.is_nan();
            let hi = if last { own_hi } else { tn };
            let e = self.probe::<SIMD, C>(t, Self::key(t, c), counter);
            let leaf = matches!(e, Some(v) if v & SUB == 0);
            if !last {
                // the next cell's bucket, while this one is processed
                let a = Self::axis_of(&next, tn);
                let mut cn = c;
                cn[a] = (cn[a] as i64 + q.step[a] as i64) as u32;
                self.prefetch(t, Self::key(t, cn));
            }
            // pending hits: still in the group's run here? owned here?
            if pend.n > 0 {
                let a = step_axis;
                let mut k = 0;
                while k < pend.n {
                    let it = pend.get(k);
                    let keep = leaf && c[a] >= it.lo[a] && c[a] <= it.hi[a];
                    if keep && it.tc >= hi {
                        k += 1;
                        continue;
                    }
                    if keep {
                        counter.hit();
                        f(it.hit);
                    }
                    pend.swap_remove(k);
                }
            }
            if let Some(v) = e {
                if v & SUB == 0 {
                    let cell = CellCtx { c, next, lo, hi };
                    self.test_cell::<SIMD, C, F>(
                        q,
                        &p,
                        &cell,
                        v as usize,
                        self.refs[v as usize].count as usize,
                        need,
                        pend,
                        counter,
                        f,
                    );
                } else {
                    self.pass::<SIMD, C, F>(
                        (v & !SUB) as usize,
                        q,
                        t_cur,
                        tn.min(t_exit),
                        lo,
                        hi,
                        pend,
                        counter,
                        f,
                    );
                }
            }
            if last {
                break;
            }
            let a = Self::axis_of(&next, tn);
            if q.step[a] > 0 {
                c[a] += 1;
                // entered through the low face: the -a neighbour is the cell we left
                need = 2 * a as u32;
            } else {
                c[a] -= 1;
                need = 2 * a as u32 + 1;
            }
            step_axis = a;
            next[a] = Self::wall(&p, q, a, c[a]);
            t_cur = tn;
            lo = tn;
        }
        // what is still pending lies beyond the pass: owned elsewhere
        pend.n = 0;
    }
}
