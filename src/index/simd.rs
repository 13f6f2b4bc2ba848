//! 8-wide (`wide::f32x8`) twins of the canonical tests in [`super::geom`]. Each performs
//! the same IEEE-754 operations in the same order as the scalar version (no fused
//! multiply-add), so both paths decide membership identically; `tests` compares them.

use super::geom::Segment;
use crate::math::Vec3;
use wide::f32x8;

/// Bit `k` of the result is set when lane `k`'s ball covers `p`.
#[inline(always)]
pub fn covers8(p: Vec3, cx: f32x8, cy: f32x8, cz: f32x8, radius_sq: f32x8) -> u32 {
    let dx = f32x8::splat(p.x) - cx;
    let dy = f32x8::splat(p.y) - cy;
    let dz = f32x8::splat(p.z) - cz;
    let d2 = dx * dx + dy * dy + dz * dz;
    d2.simd_le(radius_sq).to_bitmask()
}

/// Precomputed broadcast terms of a [`Segment`] for 8-wide tests.
#[derive(Clone, Copy, Debug)]
pub struct Segment8 {
    ox: f32x8,
    oy: f32x8,
    oz: f32x8,
    dx: f32x8,
    dy: f32x8,
    dz: f32x8,
    inv_dd: f32x8,
    t_min: f32x8,
    t_max: f32x8,
}

impl Segment8 {
    /// Broadcasts a segment.
    #[inline]
    pub fn new(s: &Segment) -> Self {
        Self {
            ox: f32x8::splat(s.o.x),
            oy: f32x8::splat(s.o.y),
            oz: f32x8::splat(s.o.z),
            dx: f32x8::splat(s.d.x),
            dy: f32x8::splat(s.d.y),
            dz: f32x8::splat(s.d.z),
            inv_dd: f32x8::splat(s.inv_dd),
            t_min: f32x8::splat(s.t_min),
            t_max: f32x8::splat(s.t_max),
        }
    }

    /// Tests 8 balls; returns the hit mask and, per lane, `t_proj` and `dist_sq`
    /// (meaningful only where the mask bit is set).
    #[inline(always)]
    pub fn test(
        &self,
        cx: f32x8,
        cy: f32x8,
        cz: f32x8,
        radius_sq: f32x8,
    ) -> (u32, [f32; 8], [f32; 8]) {
        self.test_with::<true>(cx, cy, cz, radius_sq)
    }

    /// [`Segment8::test`] with or without (`EARLY = false`) its early return when no lane
    /// hits (a branch that a caller writing hits without branches does without); the
    /// same values in the lanes that hit.
    #[inline(always)]
    pub fn test_with<const EARLY: bool>(
        &self,
        cx: f32x8,
        cy: f32x8,
        cz: f32x8,
        radius_sq: f32x8,
    ) -> (u32, [f32; 8], [f32; 8]) {
        let ocx = cx - self.ox;
        let ocy = cy - self.oy;
        let ocz = cz - self.oz;
        let t_proj = (ocx * self.dx + ocy * self.dy + ocz * self.dz) * self.inv_dd;
        let tc = t_proj.max(self.t_min).min(self.t_max);
        let px = tc * self.dx - ocx;
        let py = tc * self.dy - ocy;
        let pz = tc * self.dz - ocz;
        let mask = (px * px + py * py + pz * pz)
            .simd_le(radius_sq)
            .to_bitmask();
        if EARLY && mask == 0 {
            return (0, [0.0; 8], [0.0; 8]);
        }
        let lx = t_proj * self.dx - ocx;
        let ly = t_proj * self.dy - ocy;
        let lz = t_proj * self.dz - ocz;
        let dist_sq = lx * lx + ly * ly + lz * lz;
        (mask, t_proj.to_array(), dist_sq.to_array())
    }
}

#[cfg(test)]
mod tests {
    use super::super::geom::covers;
    use super::*;
    use crate::sampling::Rng;

    fn v(r: &mut Rng, s: f32) -> f32 {
        (r.uniform() - 0.5) * s
    }

    #[test]
    fn simd_matches_scalar_bit_for_bit() {
        let mut r = Rng::keyed(&[42]);
        for round in 0..20_000 {
            let scale = [1e-3f32, 1.0, 1e3][round % 3];
            let cx: [f32; 8] = std::array::from_fn(|_| v(&mut r, scale));
            let cy: [f32; 8] = std::array::from_fn(|_| v(&mut r, scale));
            let cz: [f32; 8] = std::array::from_fn(|_| v(&mut r, scale));
            let rs: [f32; 8] = std::array::from_fn(|_| (r.uniform() * scale * 0.3).powi(2));
            let p = Vec3::new(v(&mut r, scale), v(&mut r, scale), v(&mut r, scale));
            let m = covers8(
                p,
                f32x8::from(cx),
                f32x8::from(cy),
                f32x8::from(cz),
                f32x8::from(rs),
            );
            for k in 0..8 {
                let c = Vec3::new(cx[k], cy[k], cz[k]);
                assert_eq!(m >> k & 1 == 1, covers(p, c, rs[k]));
            }
            let d = Vec3::new(v(&mut r, 1.0), v(&mut r, 1.0), v(&mut r, 1.0));
            let t0 = v(&mut r, 2.0 * scale);
            let seg = Segment::new(p, d, t0, t0 + r.uniform() * 2.0 * scale).unwrap();
            let (m, tp, ds) = Segment8::new(&seg).test(
                f32x8::from(cx),
                f32x8::from(cy),
                f32x8::from(cz),
                f32x8::from(rs),
            );
            // without the early return: the same mask and the same values where it hits
            let (mf, tpf, dsf) = Segment8::new(&seg).test_with::<false>(
                f32x8::from(cx),
                f32x8::from(cy),
                f32x8::from(cz),
                f32x8::from(rs),
            );
            assert_eq!(m, mf);
            for k in 0..8 {
                let c = Vec3::new(cx[k], cy[k], cz[k]);
                match seg.test(c, rs[k]) {
                    Some((t, dsq)) => {
                        assert!(m >> k & 1 == 1);
                        assert_eq!(t.to_bits(), tp[k].to_bits());
                        assert_eq!(dsq.to_bits(), ds[k].to_bits());
                        assert_eq!(t.to_bits(), tpf[k].to_bits());
                        assert_eq!(dsq.to_bits(), dsf[k].to_bits());
                    }
                    None => assert!(m >> k & 1 == 0),
                }
            }
        }
    }
}
