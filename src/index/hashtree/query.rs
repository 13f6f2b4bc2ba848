//! The two queries of the tree of hash tables (see the parent module's docs).

use super::build::hash;
use super::{EMPTY, HashTree, Table};
use crate::index::QueryCounter;
use crate::index::geom::{CrossingHit, Segment, covers};
use crate::index::kdtree::dist_to_box;
use crate::index::simd::{Segment8, covers8};
use crate::index::split::NONE;
use crate::math::Vec3;
use wide::{f32x8, u32x8};

/// All lanes.
const ALL: u32 = 0xff;

/// `need` selector meaning "every reference is a run start" (first cell of a pass).
const NEED_ALL: u32 = 8;

/// Lanes `i..i + 8` whose flag bit `bit` is clear (`bit = NEED_ALL`: all lanes).
#[inline(always)]
fn need_mask(flags: &[u8], i: usize, bit: u32) -> u32 {
    if bit == NEED_ALL {
        return ALL;
    }
    let b: [u8; 8] = flags[i..i + 8].try_into().unwrap_or([0xff; 8]);
    let x = (!u64::from_le_bytes(b) >> bit) & 0x0101_0101_0101_0101;
    // gathers the low bit of every byte into one byte
    (x.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32
}

#[inline(always)]
fn valid_mask(left: usize) -> u32 {
    if left >= 8 { ALL } else { (1u32 << left) - 1 }
}

/// Per-query terms of a segment.
struct Query<'s> {
    seg: &'s Segment,
    seg8: Segment8,
    o: [f64; 3],
    d: [f64; 3],
    inv: [f64; 3],
    step: [i32; 3],
}

/// One table's pass: what hit decisions need.
struct PassCtx<'t> {
    t: &'t Table,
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

/// The pending hits of the current pass (a fixed array: no allocation).
struct Pend {
    items: [Pending; PENDING],
    n: usize,
}

impl HashTree {
    /// Gathers 8 spheres (tree positions `pos`) into lanes: centre and squared radius.
    #[inline(always)]
    fn gather(&self, pos: &[u32; 8]) -> (f32x8, f32x8, f32x8, f32x8) {
        let s: [[f32; 4]; 8] = std::array::from_fn(|k| {
            self.data
                .get(pos[k] as usize)
                .copied()
                .unwrap_or([f32::NAN, f32::NAN, f32::NAN, 0.0])
        });
        let col = |j: usize| f32x8::from(std::array::from_fn::<f32, 8, _>(|k| s[k][j]));
        let r = col(3);
        (col(0), col(1), col(2), r * r)
    }

    #[inline(always)]
    fn sphere(&self, pos: u32) -> (Vec3, f32) {
        let s = self.data[pos as usize];
        (Vec3::new(s[0], s[1], s[2]), s[3])
    }

    /// Entry id of `key` in table `t`, comparing the 8 keys of a bucket at once (`SIMD`)
    /// or one by one.
    #[inline(always)]
    fn probe<const SIMD: bool, C: QueryCounter>(&self, t: &Table, key: u32, counter: &mut C) -> Option<u32> {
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

    /// Reports the references `start..start + count` that cover `p`.
    #[inline(always)]
    fn test_points<const SIMD: bool, C: QueryCounter, F: FnMut(u32)>(
        &self,
        start: usize,
        count: usize,
        p: Vec3,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.test(count as u32);
        let end = start + count;
        if SIMD {
            let mut i = start;
            while i < end {
                let pos: [u32; 8] = self.ref_pos[i..i + 8].try_into().unwrap_or([u32::MAX; 8]);
                let (cx, cy, cz, rsq) = self.gather(&pos);
                let mut m = covers8(p, cx, cy, cz, rsq) & valid_mask(end - i);
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    counter.hit();
                    f(self.index[pos[k] as usize]);
                }
                i += 8;
            }
        } else {
            for i in start..end {
                let pos = self.ref_pos[i];
                let (c, r) = self.sphere(pos);
                if covers(p, c, r * r) {
                    counter.hit();
                    f(self.index[pos as usize]);
                }
            }
        }
    }

    /// Walks the chain of tables holding `p`: `list(start, count)` for every big list and
    /// the final cell's list.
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
            let Some(e) = self.probe::<SIMD, C>(t, Self::key(t, c), counter) else {
                return;
            };
            let e = self.entries[e as usize];
            if e.sub == NONE {
                list(e.start as usize, e.count as usize, counter);
                return;
            }
            ti = e.sub as usize;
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
        self.point_walk::<SIMD, C>(p, counter, |start, count, counter| {
            self.test_points::<SIMD, C, F>(start, count, p, counter, &mut f)
        });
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
            self.point_walk::<SIMD, C>(seg.o, counter, |start, count, counter| {
                for i in start..start + count {
                    let pos = self.ref_pos[i];
                    let (c, r) = self.sphere(pos);
                    counter.test(1);
                    if let Some((t_proj, dist_sq)) = seg.test(c, r * r) {
                        counter.hit();
                        f(CrossingHit {
                            index: self.index[pos as usize],
                            t_proj,
                            dist_sq,
                        });
                    }
                }
            });
            return;
        }
        // rounding bound of the canonical test (and the f64 DDA), checked against the margin
        let g = &self.grid;
        let u = f32::EPSILON as f64 * 0.5;
        let mag = origin.abs().max_element() as f64 + g.magnitude + g.scale_len;
        let err = 2.0001 * u * (dist_to_box(origin, g.lo, g.ext) + g.scale_len) + mag * 2f64.powi(-44);
        if err > 0.5 * g.margin {
            // too far for the margin: scan every sphere once
            counter.visit(1);
            counter.test((self.data.len() - 1) as u32);
            for pos in 0..self.data.len() as u32 - 1 {
                let (c, r) = self.sphere(pos);
                if let Some((t_proj, dist_sq)) = seg.test(c, r * r) {
                    counter.hit();
                    f(CrossingHit {
                        index: self.index[pos as usize],
                        t_proj,
                        dist_sq,
                    });
                }
            }
            return;
        }
        let d = [dir.x as f64, dir.y as f64, dir.z as f64];
        let q = Query {
            seg: &seg,
            seg8,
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
        if !(t0 <= t1) {
            return;
        }
        let mut pend = Pend {
            items: [Pending {
                tc: 0.0,
                lo: [0; 3],
                hi: [0; 3],
                hit: CrossingHit {
                    index: 0,
                    t_proj: 0.0,
                    dist_sq: 0.0,
                },
            }; PENDING],
            n: 0,
        };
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
    /// border). The DDA and the resolution of pending hits use this one function.
    #[inline(always)]
    fn wall(&self, t: &Table, q: &Query, a: usize, ca: u32) -> f64 {
        let j = match q.step[a] {
            1 if ca < t.dims_m1[a] => ca as u64 + 1,
            -1 if ca > 0 => ca as u64,
            _ => return f64::INFINITY,
        };
        let x = self.grid.lo[a] + (t.base[a] + j) as f64 * t.width[a];
        (x - q.o[a]) * q.inv[a]
    }

    /// The sphere's range of cells in table `t`.
    #[inline(always)]
    fn range(&self, t: &Table, pos: u32) -> ([u32; 3], [u32; 3]) {
        let g = &self.grid;
        let (c, r) = self.sphere(pos);
        let (blo, bhi) = g.ball_box(c, r);
        let mut lo = [0u32; 3];
        let mut hi = [0u32; 3];
        for a in 0..3 {
            lo[a] = Self::local(t, a, g.quant(a, blo[a]) >> t.shift[a]);
            hi[a] = Self::local(t, a, g.quant(a, bhi[a]) >> t.shift[a]);
        }
        (lo, hi)
    }

    /// Decides a hit found in its run-start cell (see the module docs): reported at once
    /// when `tc` falls in this cell, dropped when before it, else kept pending until the
    /// DDA reaches the cell of `tc` along cells of this table that list the sphere.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn decide<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        q: &Query,
        p: &PassCtx,
        cell: &CellCtx,
        pos: u32,
        t_proj: f32,
        dist_sq: f32,
        pend: &mut Pend,
        counter: &mut C,
        f: &mut F,
    ) {
        let tc = t_proj.max(q.seg.t_min).min(q.seg.t_max) as f64;
        if tc < cell.lo {
            return;
        }
        let hit = CrossingHit {
            index: self.index[pos as usize],
            t_proj,
            dist_sq,
        };
        if tc < cell.hi {
            counter.hit();
            f(hit);
            return;
        }
        if cell.hi >= p.own_hi {
            // the last cell of the pass (or a big list): tc lies beyond the pass
            return;
        }
        let (lo, hi) = self.range(p.t, pos);
        if pend.n < PENDING {
            pend.items[pend.n] = Pending { tc, lo, hi, hit };
            pend.n += 1;
            return;
        }
        // buffer full: walk ahead along the DDA to the cell of tc
        let t = p.t;
        let mut c = cell.c;
        let mut next = cell.next;
        loop {
            let tn = next[0].min(next[1]).min(next[2]);
            if !(tn < p.t_exit) {
                return;
            }
            let a = Self::axis_of(&next, tn);
            c[a] = (c[a] as i64 + q.step[a] as i64) as u32;
            if c[a] < lo[a] || c[a] > hi[a] {
                return;
            }
            match self.probe::<SIMD, C>(t, Self::key(t, c), counter) {
                Some(e) if self.entries[e as usize].sub == NONE => {}
                _ => return,
            }
            next[a] = self.wall(t, q, a, c[a]);
            let tn2 = next[0].min(next[1]).min(next[2]);
            let cell_hi = if tn2 < p.t_exit { tn2 } else { p.own_hi };
            if tc < cell_hi {
                counter.hit();
                f(hit);
                return;
            }
        }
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

    /// Tests the references `start..start + count` selected by `need` against the segment.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn test_cell<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        q: &Query,
        p: &PassCtx,
        cell: &CellCtx,
        start: usize,
        count: usize,
        need: u32,
        pend: &mut Pend,
        counter: &mut C,
        f: &mut F,
    ) {
        let end = start + count;
        if SIMD {
            // compact the run starts, then test them 8 at a time
            let mut buf = [0u32; 16];
            let mut nb = 0usize;
            let mut i = start;
            let mut flush = |buf: &[u32; 16], nb: usize, pend: &mut Pend, counter: &mut C| {
                let mut pos = [u32::MAX; 8];
                pos[..nb].copy_from_slice(&buf[..nb]);
                counter.test(nb as u32);
                let (cx, cy, cz, rsq) = self.gather(&pos);
                let (m, tp, ds) = q.seg8.test(cx, cy, cz, rsq);
                let mut m = m & valid_mask(nb);
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    self.decide::<SIMD, C, F>(q, p, cell, pos[k], tp[k], ds[k], pend, counter, f);
                }
            };
            while i < end {
                let mut m = need_mask(&self.ref_flags, i, need) & valid_mask(end - i);
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    buf[nb] = self.ref_pos[i + k];
                    nb += 1;
                }
                if nb >= 8 {
                    flush(&buf, 8, pend, counter);
                    buf.copy_within(8..16, 0);
                    nb -= 8;
                }
                i += 8;
            }
            if nb > 0 {
                flush(&buf, nb, pend, counter);
            }
        } else {
            for i in start..end {
                if need != NEED_ALL && (self.ref_flags[i] >> need) & 1 == 1 {
                    continue;
                }
                counter.test(1);
                let pos = self.ref_pos[i];
                let (c, r) = self.sphere(pos);
                if let Some((t_proj, dist_sq)) = q.seg.test(c, r * r) {
                    self.decide::<SIMD, C, F>(q, p, cell, pos, t_proj, dist_sq, pend, counter, f);
                }
            }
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
        let p = PassCtx { t, t_exit, own_hi };
        // start cell: the point at t_enter, clamped into the table
        let mut c = [0u32; 3];
        for a in 0..3 {
            let x = q.o[a] + t_enter * q.d[a];
            c[a] = Self::local(t, a, g.quant(a, x) >> t.shift[a]);
        }
        let mut next = [0.0f64; 3];
        for a in 0..3 {
            next[a] = self.wall(t, q, a, c[a]);
        }
        debug_assert_eq!(pend.n, 0);
        if t.big_count > 0 {
            // big spheres: the pass is their run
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
            let last = !(tn < t_exit);
            let hi = if last { own_hi } else { tn };
            let e = self
                .probe::<SIMD, C>(t, Self::key(t, c), counter)
                .map(|e| self.entries[e as usize]);
            let leaf = matches!(e, Some(e) if e.sub == NONE);
            // pending hits: still in the sphere's run here? owned here?
            if pend.n > 0 {
                let a = step_axis;
                let mut k = 0;
                while k < pend.n {
                    let it = pend.items[k];
                    let keep = leaf && c[a] >= it.lo[a] && c[a] <= it.hi[a];
                    if keep && it.tc >= hi {
                        k += 1;
                        continue;
                    }
                    if keep {
                        counter.hit();
                        f(it.hit);
                    }
                    pend.n -= 1;
                    pend.items[k] = pend.items[pend.n];
                }
            }
            if let Some(e) = e {
                if e.sub == NONE {
                    let cell = CellCtx { c, next, lo, hi };
                    self.test_cell::<SIMD, C, F>(
                        q,
                        &p,
                        &cell,
                        e.start as usize,
                        e.count as usize,
                        need,
                        pend,
                        counter,
                        f,
                    );
                } else {
                    self.pass::<SIMD, C, F>(
                        e.sub as usize,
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
            next[a] = self.wall(t, q, a, c[a]);
            t_cur = tn;
            lo = tn;
        }
        // what is still pending lies beyond the pass: owned elsewhere
        pend.n = 0;
    }
}
