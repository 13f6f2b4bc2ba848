//! The two queries of the tree of hash tables (see the parent module's docs).

use super::build::hash;
use super::{EMPTY, HOME, HashTree, Refs, Table};
use crate::index::QueryCounter;
use crate::index::geom::{CrossingHit, Segment, covers};
use crate::index::kdtree::dist_to_box;
use crate::index::simd::{Segment8, covers8};
use crate::index::split::NONE;
use crate::math::Vec3;
use wide::{f32x8, u32x8};

/// All lanes.
const ALL: u32 = 0xff;

/// `need` selector meaning "test every reference" (first cell of a pass, big lists).
const NEED_ALL: u32 = 8;

#[inline(always)]
fn load(v: &[f32], i: usize) -> f32x8 {
    let a: [f32; 8] = v[i..i + 8].try_into().unwrap_or([0.0; 8]);
    f32x8::from(a)
}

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

/// Lanes `i..i + 8` with the home flag.
#[inline(always)]
fn home_mask(flags: &[u8], i: usize) -> u32 {
    let b: [u8; 8] = flags[i..i + 8].try_into().unwrap_or([0; 8]);
    let x = (u64::from_le_bytes(b) >> 6) & 0x0101_0101_0101_0101;
    (x.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u32
}

#[inline(always)]
fn valid_mask(left: usize) -> u32 {
    if left >= 8 { ALL } else { (1u32 << left) - 1 }
}

impl Refs {
    /// Reports the references `start..start + count` that cover `p`.
    #[inline(always)]
    fn covering<const SIMD: bool, C: QueryCounter, F: FnMut(u32)>(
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
                let mut m = covers8(
                    p,
                    load(&self.cx, i),
                    load(&self.cy, i),
                    load(&self.cz, i),
                    load(&self.radius_sq, i),
                ) & valid_mask(end - i);
                while m != 0 {
                    let k = m.trailing_zeros() as usize;
                    m &= m - 1;
                    counter.hit();
                    f(self.index[i + k]);
                }
                i += 8;
            }
        } else {
            for i in start..end {
                let c = Vec3::new(self.cx[i], self.cy[i], self.cz[i]);
                if covers(p, c, self.radius_sq[i]) {
                    counter.hit();
                    f(self.index[i]);
                }
            }
        }
    }

    /// Reports the references `start..start + count` that meet `seg`, testing only those
    /// selected by `need` (a flag bit that must be clear, or [`NEED_ALL`]); `home`
    /// selects the home references instead.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn crossing<const SIMD: bool, const HOME_ONLY: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        start: usize,
        count: usize,
        need: u32,
        seg: &Segment,
        seg8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        let end = start + count;
        if SIMD {
            let mut i = start;
            while i < end {
                let sel = if HOME_ONLY {
                    home_mask(&self.flags, i)
                } else {
                    need_mask(&self.flags, i, need)
                } & valid_mask(end - i);
                if sel != 0 {
                    counter.test(sel.count_ones());
                    let (m, tp, ds) = seg8.test(
                        load(&self.cx, i),
                        load(&self.cy, i),
                        load(&self.cz, i),
                        load(&self.radius_sq, i),
                    );
                    let mut m = m & sel;
                    while m != 0 {
                        let k = m.trailing_zeros() as usize;
                        m &= m - 1;
                        counter.hit();
                        f(CrossingHit {
                            index: self.index[i + k],
                            t_proj: tp[k],
                            dist_sq: ds[k],
                        });
                    }
                }
                i += 8;
            }
        } else {
            for i in start..end {
                let fl = self.flags[i] as u32;
                let take = if HOME_ONLY {
                    fl & HOME as u32 != 0
                } else {
                    need == NEED_ALL || (fl >> need) & 1 == 0
                };
                if !take {
                    continue;
                }
                counter.test(1);
                let c = Vec3::new(self.cx[i], self.cy[i], self.cz[i]);
                if let Some((t_proj, dist_sq)) = seg.test(c, self.radius_sq[i]) {
                    counter.hit();
                    f(CrossingHit {
                        index: self.index[i],
                        t_proj,
                        dist_sq,
                    });
                }
            }
        }
    }
}

/// Per-query terms of a segment's DDA.
struct Dda {
    o: [f64; 3],
    d: [f64; 3],
    inv: [f64; 3],
}

impl HashTree {
    /// Entry id of `key` in table `t`, probing 8 keys at once (`SIMD`) or one by one.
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

    /// Local key of the cell holding the point of finest coordinates `q` in table `t`.
    #[inline(always)]
    fn key_of(t: &Table, q: [u64; 3]) -> u32 {
        let mut key = 0u32;
        for a in 0..3 {
            let v = q[a] >> t.shift[a];
            let c = if v <= t.base[a] {
                0
            } else {
                (v - t.base[a]).min(t.dims_m1[a] as u64) as u32
            };
            key |= c << t.key_shift[a];
        }
        key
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
            if t.big_all > 0 {
                list(t.big_start as usize, t.big_all as usize, counter);
            }
            let Some(e) = self.probe::<SIMD, C>(t, Self::key_of(t, q), counter) else {
                return;
            };
            let e = self.entries[e as usize];
            if e.sub == NONE {
                list(e.start as usize, e.n_all as usize, counter);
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
            self.refs.covering::<SIMD, C, F>(start, count, p, counter, &mut f)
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
                self.refs
                    .crossing::<SIMD, false, C, F>(start, count, NEED_ALL, &seg, &seg8, counter, &mut f)
            });
            return;
        }
        // rounding bound of the canonical test (and the f64 DDA), checked against the margin
        let g = &self.grid;
        let u = f32::EPSILON as f64 * 0.5;
        let mag = origin.abs().max_element() as f64 + g.magnitude + g.scale_len;
        let err = 2.0001 * u * (dist_to_box(origin, g.lo, g.ext) + g.scale_len) + mag * 2f64.powi(-44);
        if err > 0.5 * g.margin {
            // too far for the margin: scan one home reference per sphere
            let n = self.refs.index.len() - 7;
            counter.visit(1);
            self.refs
                .crossing::<SIMD, true, C, F>(0, n, 0, &seg, &seg8, counter, &mut f);
            return;
        }
        let dda = Dda {
            o: [origin.x as f64, origin.y as f64, origin.z as f64],
            d: [dir.x as f64, dir.y as f64, dir.z as f64],
            inv: [1.0 / dir.x as f64, 1.0 / dir.y as f64, 1.0 / dir.z as f64],
        };
        // clip to the bounds of all spheres
        let mut t0 = seg.t_min as f64;
        let mut t1 = seg.t_max as f64;
        for a in 0..3 {
            if dda.d[a] == 0.0 {
                if dda.o[a] < self.clip_lo[a] || dda.o[a] > self.clip_hi[a] {
                    return;
                }
                continue;
            }
            let ta = (self.clip_lo[a] - dda.o[a]) * dda.inv[a];
            let tb = (self.clip_hi[a] - dda.o[a]) * dda.inv[a];
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        if !(t0 <= t1) {
            return;
        }
        self.pass::<SIMD, C, F>(0, &dda, t0, t1, &seg, &seg8, counter, &mut f);
    }

    /// One table's DDA over the parameter interval `[t_enter, t_exit]`.
    #[allow(clippy::too_many_arguments)]
    fn pass<const SIMD: bool, C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        ti: usize,
        dda: &Dda,
        t_enter: f64,
        t_exit: f64,
        seg: &Segment,
        seg8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        let g = &self.grid;
        let t = &self.tables[ti];
        if t.big_seg > 0 {
            self.refs.crossing::<SIMD, false, C, F>(
                t.big_start as usize,
                t.big_seg as usize,
                NEED_ALL,
                seg,
                seg8,
                counter,
                f,
            );
        }
        // start cell: the point at t_enter, clamped into the table
        let mut c = [0u32; 3];
        let mut step = [0i32; 3];
        let mut next = [f64::INFINITY; 3];
        for a in 0..3 {
            let x = dda.o[a] + t_enter * dda.d[a];
            let v = g.quant(a, x) >> t.shift[a];
            c[a] = if v <= t.base[a] {
                0
            } else {
                (v - t.base[a]).min(t.dims_m1[a] as u64) as u32
            };
            step[a] = if dda.d[a] > 0.0 {
                1
            } else if dda.d[a] < 0.0 {
                -1
            } else {
                0
            };
        }
        let plane_t = |a: usize, ca: u32, s: i32| -> f64 {
            // the next cell wall in the direction of travel, if inside the core
            let j = if s > 0 {
                if ca >= t.dims_m1[a] {
                    return f64::INFINITY;
                }
                ca as u64 + 1
            } else if s < 0 {
                if ca == 0 {
                    return f64::INFINITY;
                }
                ca as u64
            } else {
                return f64::INFINITY;
            };
            let x = g.lo[a] + (t.base[a] + j) as f64 * t.width[a];
            (x - dda.o[a]) * dda.inv[a]
        };
        for a in 0..3 {
            next[a] = plane_t(a, c[a], step[a]);
        }
        let mut need = NEED_ALL;
        let mut t_cur = t_enter;
        loop {
            let tn = next[0].min(next[1]).min(next[2]);
            let key = c[0] << t.key_shift[0] | c[1] << t.key_shift[1] | c[2] << t.key_shift[2];
            if let Some(e) = self.probe::<SIMD, C>(t, key, counter) {
                let e = self.entries[e as usize];
                if e.n_seg > 0 {
                    self.refs.crossing::<SIMD, false, C, F>(
                        e.start as usize,
                        e.n_seg as usize,
                        need,
                        seg,
                        seg8,
                        counter,
                        f,
                    );
                }
                if e.sub != NONE {
                    self.pass::<SIMD, C, F>(
                        e.sub as usize,
                        dda,
                        t_cur,
                        tn.min(t_exit),
                        seg,
                        seg8,
                        counter,
                        f,
                    );
                }
            }
            if !(tn < t_exit) {
                break;
            }
            let a = if next[0] == tn {
                0
            } else if next[1] == tn {
                1
            } else {
                2
            };
            if step[a] > 0 {
                c[a] += 1;
                // entered through the low face: the -a neighbour is the cell we left
                need = 2 * a as u32;
            } else {
                c[a] -= 1;
                need = 2 * a as u32 + 1;
            }
            next[a] = plane_t(a, c[a], step[a]);
            t_cur = tn;
        }
    }
}
