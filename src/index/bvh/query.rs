//! The hierarchy's queries (see the parent module's docs): leaf tests over whole blocks,
//! the point descent and the ordered segment traversal.

use super::{Bvh, LEAF, Node4, STACK};
use crate::index::QueryCounter;
use crate::index::blocks::W;
use crate::index::geom::{CrossingHit, Segment, clip64};
use crate::index::simd::Segment8;
use crate::math::Vec3;
use wide::f32x4;

impl Bvh {
    /// Tests the leaf (`first` block, `count` spheres) against `p`.
    #[inline(always)]
    pub(super) fn leaf_covering<C: QueryCounter, F: FnMut(u32)>(
        &self,
        first: u32,
        count: u32,
        p: Vec3,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.visit(1);
        let nb = (count as usize).div_ceil(W);
        self.blocks
            .covering::<true, C, F>(first as usize, nb, count, p, counter, f);
    }

    /// Tests the leaf (`first` block, `count` spheres) against the segment.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn leaf_crossing<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        first: u32,
        count: u32,
        seg: &Segment,
        s8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.visit(1);
        let nb = (count as usize).div_ceil(W);
        self.blocks
            .crossing::<true, C, F>(first as usize, nb, count, seg, s8, counter, f);
    }

    /// Calls `leaf(first, count, counter)` for every leaf whose box contains `p`.
    #[inline(always)]
    pub(super) fn point_leaves<C: QueryCounter>(
        &self,
        p: Vec3,
        counter: &mut C,
        mut leaf: impl FnMut(u32, u32, &mut C),
    ) {
        let Some(root) = self.root else {
            return;
        };
        if !self.root_box.contains(p) {
            return;
        }
        if root.1 & LEAF != 0 {
            leaf(root.0, root.1 & !LEAF, counter);
            return;
        }
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut i = root.0 as usize;
        loop {
            let nd = &self.nodes[i];
            counter.visit(1);
            let mut m = nd.contains(p);
            let mut next = None;
            while m != 0 {
                let c = m.trailing_zeros() as usize;
                m &= m - 1;
                if nd.meta[c] & LEAF != 0 {
                    leaf(nd.child[c], nd.meta[c] & !LEAF, counter);
                } else if next.is_none() {
                    next = Some(nd.child[c]);
                } else {
                    debug_assert!(sp < stack.len());
                    stack[sp] = nd.child[c];
                    sp += 1;
                }
            }
            match next {
                Some(n) => i = n as usize,
                None if sp > 0 => {
                    sp -= 1;
                    i = stack[sp] as usize;
                }
                None => break,
            }
        }
    }

    /// The ordered traversal of [`SphereIndex::crossing_counted`](crate::index::SphereIndex::crossing_counted)
    /// for a non-empty tree with root reference `root` and a non-zero direction
    /// (module docs: widened slab tests on a power-of-two scaled direction, nearest
    /// child first).
    pub(super) fn ordered_crossing<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        seg: &Segment,
        s8: &Segment8,
        root: (u32, u32),
        counter: &mut C,
        f: &mut F,
    ) {
        let o = seg.o;
        let o64 = [o.x as f64, o.y as f64, o.z as f64];
        let lo64 = self.root_box.min.to_array().map(|v| v as f64);
        let hi64 = self.root_box.max.to_array().map(|v| v as f64);
        // M: largest per-axis distance from o to the root box; E bounds the canonical
        // test's reach outside a ball (module docs).
        let m = (0..3).fold(0.0f64, |m, a| {
            m.max((o64[a] - lo64[a]).abs())
                .max((o64[a] - hi64[a]).abs())
        });
        let big_e = (m + 2.0 * self.r_max as f64) * (1.0 / 1048576.0);
        let e64 = 2.0 * big_e + 1e-30;
        let e = (e64 * (1.0 + 1.0 / 1048576.0)) as f32;
        // direction scaled by a power of two so that max |d'_a| is in [1, 2)
        let d = seg.d;
        let dmax = d.abs().max_element();
        let lambda = f32::from_bits(dmax.to_bits() & 0x7f80_0000);
        if lambda == 0.0 {
            return;
        }
        let dp = d / lambda;
        let dp64 = [dp.x as f64, dp.y as f64, dp.z as f64];
        let l64 = lambda as f64;
        let wlo = lo64.map(|v| v - e64);
        let whi = hi64.map(|v| v + e64);
        let Some((s0, s1)) = clip64(
            o64,
            dp64,
            wlo,
            whi,
            seg.t_min as f64 * l64,
            seg.t_max as f64 * l64,
        ) else {
            return;
        };
        counter.visit(1);
        if root.1 & LEAF != 0 {
            self.leaf_crossing(root.0, root.1 & !LEAF, seg, s8, counter, f);
            return;
        }
        let s0 = (s0 - (s0.abs() + 1e-30) * (1.0 / 4194304.0)) as f32;
        let s1 = (s1 + (s1.abs() + 1e-30) * (1.0 / 4194304.0)) as f32;
        let inv = Vec3::ONE / dp;
        let (ox, oy, oz) = (f32x4::splat(o.x), f32x4::splat(o.y), f32x4::splat(o.z));
        let (ix, iy, iz) = (
            f32x4::splat(inv.x),
            f32x4::splat(inv.y),
            f32x4::splat(inv.z),
        );
        let (e4, s0_4, s1_4) = (f32x4::splat(e), f32x4::splat(s0), f32x4::splat(s1));
        // entry parameters of the four children (widened slab test) and the crossed mask
        let slab = |nd: &Node4| -> (u32, [f32; 4]) {
            let axis = |lo: [f32; 4], hi: [f32; 4], o: f32x4, inv: f32x4| {
                let t_lo = ((f32x4::new(lo) - o) - e4) * inv;
                let t_hi = ((f32x4::new(hi) - o) + e4) * inv;
                (t_lo.min(t_hi), t_lo.max(t_hi))
            };
            let (nx, fx) = axis(nd.min_x, nd.max_x, ox, ix);
            let (ny, fy) = axis(nd.min_y, nd.max_y, oy, iy);
            let (nz, fz) = axis(nd.min_z, nd.max_z, oz, iz);
            let tn = s0_4.max(nx).max(ny).max(nz);
            let tf = s1_4.min(fx).min(fy).min(fz);
            (tn.simd_le(tf).to_bitmask() & nd.valid(), tn.to_array())
        };
        let mut stack = [0u32; STACK];
        let mut sp = 0usize;
        let mut i = root.0 as usize;
        loop {
            let nd = &self.nodes[i];
            counter.visit(1);
            let (mut m, tn) = slab(nd);
            // crossed children by entry parameter, nearest first
            let mut order = [0usize; 4];
            let mut n = 0;
            while m != 0 {
                let c = m.trailing_zeros() as usize;
                m &= m - 1;
                let mut k = n;
                while k > 0 && tn[order[k - 1]] > tn[c] {
                    order[k] = order[k - 1];
                    k -= 1;
                }
                order[k] = c;
                n += 1;
            }
            let mut next = None;
            // far interior children are pushed first, so they pop last
            for &c in order[..n].iter().rev() {
                if nd.meta[c] & LEAF == 0
                    && let Some(prev) = next.replace(nd.child[c])
                {
                    debug_assert!(sp < stack.len());
                    stack[sp] = prev;
                    sp += 1;
                }
            }
            for &c in &order[..n] {
                if nd.meta[c] & LEAF != 0 {
                    self.leaf_crossing(nd.child[c], nd.meta[c] & !LEAF, seg, s8, counter, f);
                }
            }
            match next {
                Some(n) => i = n as usize,
                None if sp > 0 => {
                    sp -= 1;
                    i = stack[sp] as usize;
                }
                None => break,
            }
        }
    }
}
