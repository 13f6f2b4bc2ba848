//! Sphere data in blocks of 8 lanes: the one layout of every structure's sphere runs
//! ([`super::KdTree`] and [`super::Bvh`] leaves, [`super::HashTree`] groups,
//! [`super::HashGrid`] cells and its list of huge spheres).
//!
//! A [`Block`] holds the centres and squared radii of up to 8 spheres in lanes (128 bytes,
//! aligned to a 64-byte cache line, so one block is exactly two lines); the input index
//! of lane `k` of block `b` is `index[8 b + k]`, read only for a hit. A leaf (or a
//! hashtree sub-group, or a grid cell) is a run of whole blocks, so its spheres are
//! tested 8 at a time with aligned loads ([`super::simd`]) and no lane mask; unused lanes
//! hold a zero centre and a squared radius of `-1`, which no squared distance reaches,
//! and index `u32::MAX`.
//!
//! Measured against the previous column layout (`cx, cy, cz, radius_sq, index` as five
//! `Vec`s, leaves at any offset, so a leaf of 8 touched up to 10 cache lines): see the
//! kd-tree's module docs.
//!
//! Memory: 160 bytes per block (128 of lanes, 32 of indices); a run of `n` spheres takes
//! `ceil(n / 8)` blocks.

use super::geom::Segment;
use super::simd::{Segment8, covers8};
use super::{QueryCounter, Sphere, vec_bytes};
use crate::math::Vec3;
use rayon::prelude::*;
use wide::f32x8;

/// Lanes per block.
pub(crate) const W: usize = 8;

/// Centres and squared radii of up to 8 spheres.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C, align(64))]
pub(crate) struct Block {
    pub cx: [f32; W],
    pub cy: [f32; W],
    pub cz: [f32; W],
    pub r2: [f32; W],
}

/// An unused block: never hit.
const EMPTY: Block = Block {
    cx: [0.0; W],
    cy: [0.0; W],
    cz: [0.0; W],
    r2: [-1.0; W],
};

/// Blocks and the input index of every lane.
#[derive(Clone, Debug, Default)]
pub(crate) struct Blocks {
    pub blocks: Vec<Block>,
    /// `index[8 b + k]`: input index of lane `k` of block `b` (`u32::MAX`: unused).
    pub index: Vec<u32>,
}

impl Blocks {
    /// Block `b` of the result holds the spheres `ids[starts[b] .. starts[b + 1]]`
    /// (at most 8 each) in its first lanes.
    pub fn gather(spheres: &[Sphere], ids: &[u32], starts: &[u32]) -> Self {
        let nb = starts.len().saturating_sub(1);
        Self::assemble(ids, nb, |b| b, starts, |j| &spheres[ids[j] as usize])
    }

    /// As [`Blocks::gather`], with the spheres already in block order: `sorted[j]` is
    /// sphere `ids[j]` (sequential reads instead of one random read per sphere), and the
    /// blocks in the order `order`: block `b` of the result is block `order[b]` of
    /// `starts`.
    pub fn from_sorted(sorted: &[Sphere], ids: &[u32], starts: &[u32], order: &[u32]) -> Self {
        debug_assert_eq!(sorted.len(), ids.len());
        Self::assemble(
            ids,
            order.len(),
            |b| order[b] as usize,
            starts,
            |j| &sorted[j],
        )
    }

    /// Block `b` holds spheres `at(j)` for `j` in `starts[o] .. starts[o + 1]`, `o =
    /// of(b)`, lane `k` of it with index `ids[starts[o] + k]`.
    fn assemble<'a>(
        ids: &[u32],
        nb: usize,
        of: impl Fn(usize) -> usize + Sync,
        starts: &[u32],
        at: impl Fn(usize) -> &'a Sphere + Sync,
    ) -> Self {
        let mut blocks = Vec::with_capacity(nb);
        (0..nb)
            .into_par_iter()
            .map(|b| {
                let o = of(b);
                let (j0, j1) = (starts[o] as usize, starts[o + 1] as usize);
                debug_assert!(j1 - j0 <= W);
                let mut blk = EMPTY;
                for (k, j) in (j0..j1).enumerate() {
                    let s = at(j);
                    blk.cx[k] = s.center.x;
                    blk.cy[k] = s.center.y;
                    blk.cz[k] = s.center.z;
                    blk.r2[k] = s.radius * s.radius;
                }
                blk
            })
            .collect_into_vec(&mut blocks);
        let mut index = Vec::with_capacity(nb * W);
        (0..nb * W)
            .into_par_iter()
            .map(|j| {
                let (b, k) = (j / W, j % W);
                let o = of(b);
                let s = starts[o] as usize + k;
                if s < starts[o + 1] as usize {
                    ids[s]
                } else {
                    u32::MAX
                }
            })
            .collect_into_vec(&mut index);
        Self { blocks, index }
    }

    /// Bytes held.
    pub fn bytes(&self) -> usize {
        vec_bytes(&self.blocks) + vec_bytes(&self.index)
    }

    /// The segment test of block `b`: hit mask, `t_proj` and `dist_sq` per lane (8-wide
    /// or one lane at a time: same results).
    #[cfg(test)]
    #[inline(always)]
    pub fn test<const SIMD: bool>(
        &self,
        b: usize,
        seg: &Segment,
        seg8: &Segment8,
    ) -> (u32, [f32; W], [f32; W]) {
        self.blocks[b].test::<SIMD>(seg, seg8)
    }

    /// Blocks `b0 .. b0 + nb` with the input indices of their lanes (one bounds check
    /// for the run, none per block).
    #[inline(always)]
    fn run(&self, b0: usize, nb: usize) -> impl Iterator<Item = (&Block, &[u32; W])> {
        let (index, _) = self.index[b0 * W..(b0 + nb) * W].as_chunks::<W>();
        self.blocks[b0..b0 + nb].iter().zip(index)
    }

    /// Reports the spheres of blocks `b0 .. b0 + nb` that cover `p`; `count` spheres are
    /// counted as tested.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn covering<const SIMD: bool, C: QueryCounter, F: FnMut(u32)>(
        &self,
        b0: usize,
        nb: usize,
        count: u32,
        p: Vec3,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.test(count);
        for (blk, ids) in self.run(b0, nb) {
            let mut m = blk.covers::<SIMD>(p);
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                counter.hit();
                // `k < W` (an 8-bit mask): the `&` only spares the bounds check
                f(ids[k & (W - 1)]);
            }
        }
    }

    /// Calls `hit(hit, block, lane)` for every lane of blocks `b0 .. b0 + nb` that meets
    /// `seg` (the canonical test, 8-wide or one lane at a time); counts nothing.
    #[inline(always)]
    pub fn scan_segment<const SIMD: bool>(
        &self,
        b0: usize,
        nb: usize,
        seg: &Segment,
        seg8: &Segment8,
        mut hit: impl FnMut(super::CrossingHit, &Block, usize),
    ) {
        for (blk, ids) in self.run(b0, nb) {
            let (mut m, tp, ds) = blk.test::<SIMD>(seg, seg8);
            while m != 0 {
                let k = m.trailing_zeros() as usize;
                m &= m - 1;
                let k = k & (W - 1);
                let h = super::CrossingHit {
                    index: ids[k],
                    t_proj: tp[k],
                    dist_sq: ds[k],
                };
                hit(h, blk, k);
            }
        }
    }

    /// Reports the spheres of blocks `b0 .. b0 + nb` that meet `seg`; `count` spheres are
    /// counted as tested.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn crossing<const SIMD: bool, C: QueryCounter, F: FnMut(super::CrossingHit)>(
        &self,
        b0: usize,
        nb: usize,
        count: u32,
        seg: &Segment,
        seg8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        counter.test(count);
        self.scan_segment::<SIMD>(b0, nb, seg, seg8, |h, _, _| {
            counter.hit();
            f(h)
        });
    }

    /// Reports the spheres of the blocks `list` that meet `seg`, block by block and lane
    /// by lane (the order of [`Blocks::crossing`] over each block in turn); 8 spheres per
    /// block are counted as tested. A block's hits are written to a buffer without a
    /// branch per lane and reported from there, up to 64 at a time.
    #[inline(always)]
    pub fn crossing_list<const SIMD: bool, C: QueryCounter, F: FnMut(super::CrossingHit)>(
        &self,
        list: &[u32],
        seg: &Segment,
        seg8: &Segment8,
        counter: &mut C,
        f: &mut F,
    ) {
        const HITS: usize = 64;
        let none = super::CrossingHit {
            index: 0,
            t_proj: 0.0,
            dist_sq: 0.0,
        };
        let mut buf = [none; HITS + W];
        let mut n = 0usize;
        counter.test((list.len() * W) as u32);
        for &b in list {
            let b = b as usize;
            let (ids, _) = self.index[b * W..b * W + W].as_chunks::<W>();
            let (m, tp, ds) = self.blocks[b].test_with::<SIMD, false>(seg, seg8);
            for k in 0..W {
                buf[n] = super::CrossingHit {
                    index: ids[0][k],
                    t_proj: tp[k],
                    dist_sq: ds[k],
                };
                n += ((m >> k) & 1) as usize;
            }
            if n >= HITS {
                for h in &buf[..n] {
                    counter.hit();
                    f(*h);
                }
                n = 0;
            }
        }
        for h in &buf[..n] {
            counter.hit();
            f(*h);
        }
    }
}

impl Block {
    /// Centre of lane `k`.
    #[inline(always)]
    pub fn center(&self, k: usize) -> Vec3 {
        Vec3::new(self.cx[k], self.cy[k], self.cz[k])
    }

    /// The four lane vectors.
    #[inline(always)]
    pub fn lanes(&self) -> (f32x8, f32x8, f32x8, f32x8) {
        (
            f32x8::from(self.cx),
            f32x8::from(self.cy),
            f32x8::from(self.cz),
            f32x8::from(self.r2),
        )
    }

    /// Lanes that cover `p` (8-wide, or one lane at a time: same result).
    #[inline(always)]
    pub fn covers<const SIMD: bool>(&self, p: Vec3) -> u32 {
        if SIMD {
            let (cx, cy, cz, r2) = self.lanes();
            return covers8(p, cx, cy, cz, r2);
        }
        let mut m = 0;
        for k in 0..W {
            if super::geom::covers(p, self.center(k), self.r2[k]) {
                m |= 1 << k;
            }
        }
        m
    }

    /// The segment test: hit mask, `t_proj` and `dist_sq` per lane (8-wide or one lane at
    /// a time: same results).
    #[inline(always)]
    pub fn test<const SIMD: bool>(
        &self,
        seg: &Segment,
        seg8: &Segment8,
    ) -> (u32, [f32; W], [f32; W]) {
        self.test_with::<SIMD, true>(seg, seg8)
    }

    /// [`Block::test`], with (`EARLY`) or without the 8-wide path's early return when no
    /// lane hits (for callers that write hits without branches); the same results in the
    /// lanes that hit.
    #[inline(always)]
    pub fn test_with<const SIMD: bool, const EARLY: bool>(
        &self,
        seg: &Segment,
        seg8: &Segment8,
    ) -> (u32, [f32; W], [f32; W]) {
        if SIMD {
            let (cx, cy, cz, r2) = self.lanes();
            return seg8.test_with::<EARLY>(cx, cy, cz, r2);
        }
        let mut m = 0u32;
        let mut tp = [0.0f32; W];
        let mut ds = [0.0f32; W];
        for k in 0..W {
            if let Some((t, d)) = seg.test(self.center(k), self.r2[k]) {
                m |= 1 << k;
                tp[k] = t;
                ds[k] = d;
            }
        }
        (m, tp, ds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_is_two_lines_and_padding_never_hits() {
        assert_eq!(std::mem::size_of::<Block>(), 128);
        assert_eq!(std::mem::align_of::<Block>(), 64);
        let s = vec![Sphere::new(Vec3::new(0.5, 0.0, 0.0), 1.0); 3];
        let b = Blocks::gather(&s, &[2, 0, 1], &[0, 3]);
        assert_eq!(
            b.index,
            vec![2, 0, 1, u32::MAX, u32::MAX, u32::MAX, u32::MAX, 0xffff_ffff]
        );
        // the origin is inside the three balls and at distance 0 of the padding centres
        assert_eq!(b.blocks[0].covers::<true>(Vec3::ZERO), 0b111);
        assert_eq!(b.blocks[0].covers::<false>(Vec3::ZERO), 0b111);
        let seg = Segment::new(Vec3::ZERO, Vec3::X, -1.0, 1.0).unwrap();
        let (m, _, _) = b.test::<true>(0, &seg, &Segment8::new(&seg));
        assert_eq!(m, 0b111);
    }
}
