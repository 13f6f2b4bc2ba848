//! The grid's queries (see the parent module's docs): cell lookup, the canonical segment
//! test over a cell's blocks, the Amanatides-Woo DDA and the three segment paths with
//! their dedup rules.

use super::{E_FACTOR, EMPTY, HashGrid, Lattice, cell_key, home};
use crate::index::QueryCounter;
use crate::index::blocks::{Block, W};
use crate::index::geom::{CrossingHit, Segment, clip64};
use crate::index::simd::Segment8;
use crate::math::Vec3;

impl HashGrid {
    /// References `(start, len)` of a cell, if stored.
    #[inline(always)]
    pub(super) fn lookup(&self, cell: [i64; 3]) -> Option<(usize, usize)> {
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
    pub(super) fn cell_of(&self, p: Vec3) -> Option<[i64; 3]> {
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

    /// Lowest cell of the widened box of sphere `index`, in lane `k` of `blk` (the same
    /// [`Lattice::span`] as the build).
    #[inline(always)]
    fn lowest_cell(&self, blk: &Block, k: usize, index: u32) -> [i64; 3] {
        let r = self.radius[index as usize];
        self.lat.span(blk.center(k), r).0
    }

    /// [`Blocks::scan_segment`](crate::index::blocks::Blocks::scan_segment) over the `len`
    /// references of a cell from block `start` (8-wide).
    #[inline(always)]
    fn scan_cell(
        &self,
        start: usize,
        len: usize,
        seg: &Segment,
        s8: &Segment8,
        hit: impl FnMut(CrossingHit, &Block, usize),
    ) {
        self.blocks
            .scan_segment::<true>(start, len.div_ceil(W), seg, s8, hit);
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

impl HashGrid {
    /// The grid part of [`SphereIndex::crossing_counted`](crate::index::SphereIndex::crossing_counted)
    /// (the huge list is the caller's): a point query for a zero direction, else the
    /// DDA, the widened DDA or the full scan, by the origin's distance (module docs).
    pub(super) fn grid_crossing<C: QueryCounter, F: FnMut(CrossingHit)>(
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
                    self.scan_cell(start, len, seg, s8, |h, _, _| {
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
                self.scan_cell(start, len, seg, s8, |h, blk, k| {
                    if cell_key(self.lowest_cell(blk, k, h.index)) == s.key {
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
                        self.scan_cell(start, len, seg, s8, |h, blk, k| {
                            if !st.owns(tc_of(h.t_proj)) {
                                return;
                            }
                            // report from the first cell of this box the sphere overlaps
                            let lo = self.lowest_cell(blk, k, h.index);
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
