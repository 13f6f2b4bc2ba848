//! Watertight ray-triangle intersection (Woop, Benthin, Wald: "Watertight Ray/Triangle
//! Intersection", JCGT 2013).
//!
//! The ray is sheared so that it becomes the +z axis; the triangle's vertices are
//! transformed the same way and the hit is decided by the signs of three 2D edge
//! functions. Edge functions of a shared edge are computed from the same two vertices
//! with the same operations, so neighbouring triangles agree on which side a ray passes:
//! no ray falls through a shared edge or vertex. Edge functions that evaluate to exactly
//! zero in `f32` are recomputed in `f64`, as the paper prescribes. A hit is accepted
//! only when `t` exceeds a bound on its rounding error (pbrt-v4 section 6.5.3), so a ray
//! that starts on the triangle (an offset of zero along an axis-aligned normal) does not
//! re-hit it.

use super::gamma;
use crate::math::{Ray, Vec2, Vec3};

/// Per-ray constants of the watertight test (axis permutation and shear).
#[derive(Clone, Copy, Debug)]
pub struct WatertightRay {
    o: Vec3,
    kx: usize,
    ky: usize,
    kz: usize,
    sx: f32,
    sy: f32,
    sz: f32,
}

impl WatertightRay {
    /// Precomputes the permutation and shear for `ray` (any non-zero direction).
    #[inline]
    pub fn new(ray: &Ray) -> Self {
        let d = ray.d;
        let ad = d.abs();
        let kz = if ad.x >= ad.y && ad.x >= ad.z {
            0
        } else if ad.y >= ad.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // keep the winding: swap when the dominant component is negative
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        let sz = 1.0 / d[kz];
        Self {
            o: ray.o,
            kx,
            ky,
            kz,
            sx: d[kx] * sz,
            sy: d[ky] * sz,
            sz,
        }
    }

    /// Intersects triangle `(p0, p1, p2)`: `Some((t, (b1, b2)))` with `t` in `(0, t_max)`,
    /// barycentrics of `p1` and `p2` (the weight of `p0` is `1 - b1 - b2`).
    #[inline]
    pub fn intersect(&self, p0: Vec3, p1: Vec3, p2: Vec3, t_max: f32) -> Option<(f32, Vec2)> {
        let (kx, ky, kz) = (self.kx, self.ky, self.kz);
        let a = p0 - self.o;
        let b = p1 - self.o;
        let c = p2 - self.o;
        // shear and scale the vertices
        let ax = a[kx] - self.sx * a[kz];
        let ay = a[ky] - self.sy * a[kz];
        let bx = b[kx] - self.sx * b[kz];
        let by = b[ky] - self.sy * b[kz];
        let cx = c[kx] - self.sx * c[kz];
        let cy = c[ky] - self.sy * c[kz];
        // scaled barycentric coordinates (edge functions)
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            // fall back to double precision on the edges
            let (ax, ay, bx, by, cx, cy) = (
                ax as f64, ay as f64, bx as f64, by as f64, cx as f64, cy as f64,
            );
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return None;
        }
        let det = u + v + w;
        if det == 0.0 {
            return None;
        }
        let az = self.sz * a[kz];
        let bz = self.sz * b[kz];
        let cz = self.sz * c[kz];
        let t_scaled = u * az + v * bz + w * cz;
        // t in (0, t_max), tested before the division (signs by det)
        if det < 0.0 {
            if t_scaled >= 0.0 || t_scaled <= t_max * det {
                return None;
            }
        } else if t_scaled <= 0.0 || t_scaled >= t_max * det {
            return None;
        }
        let inv_det = 1.0 / det;
        let t = t_scaled * inv_det;
        if !(t > 0.0 && t < t_max) {
            return None;
        }
        // t must be conservatively positive: bound its rounding error (pbrt-v4 6.5.3)
        let max_zt = az.abs().max(bz.abs()).max(cz.abs());
        let max_xt = ax.abs().max(bx.abs()).max(cx.abs());
        let max_yt = ay.abs().max(by.abs()).max(cy.abs());
        let delta_z = gamma(3) * max_zt;
        let delta_x = gamma(5) * (max_xt + max_zt);
        let delta_y = gamma(5) * (max_yt + max_zt);
        let delta_e = 2.0 * (gamma(2) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
        let max_e = u.abs().max(v.abs()).max(w.abs());
        let delta_t =
            3.0 * (gamma(3) * max_e * max_zt + delta_e * max_zt + delta_z * max_e) * inv_det.abs();
        if t <= delta_t {
            return None;
        }
        Some((t, Vec2::new(v * inv_det, w * inv_det)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::Rng;

    #[test]
    fn hits_inside_misses_outside() {
        let (p0, p1, p2) = (
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(0.0, 1.0, 0.0),
        );
        let r = Ray::new(Vec3::new(0.25, 0.25, 1.0), Vec3::new(0.0, 0.0, -1.0));
        let (t, b) = WatertightRay::new(&r).intersect(p0, p1, p2, 10.0).unwrap();
        assert!((t - 1.0).abs() < 1e-6);
        assert!((b - Vec2::new(0.25, 0.25)).length() < 1e-6);
        // behind the origin, and beyond t_max
        assert!(WatertightRay::new(&r).intersect(p0, p1, p2, 0.5).is_none());
        let back = Ray::new(r.o, -r.d);
        assert!(
            WatertightRay::new(&back)
                .intersect(p0, p1, p2, 10.0)
                .is_none()
        );
        let out = Ray::new(Vec3::new(0.75, 0.75, 1.0), r.d);
        assert!(
            WatertightRay::new(&out)
                .intersect(p0, p1, p2, 10.0)
                .is_none()
        );
    }

    /// A ray through the shared diagonal of two triangles hits exactly... at least one.
    #[test]
    fn shared_edge_is_watertight() {
        let q = [
            Vec3::new(-1.0, -1.0, 0.3),
            Vec3::new(1.0, -1.0, -0.2),
            Vec3::new(1.0, 1.0, 0.1),
            Vec3::new(-1.0, 1.0, 0.0),
        ];
        let mut rng = Rng::keyed(&[42]);
        for _ in 0..20_000 {
            // a point on the diagonal q0-q2, and a random origin above
            let s = rng.uniform();
            let target = q[0] + (q[2] - q[0]) * s;
            let o = Vec3::new(
                rng.uniform() * 4.0 - 2.0,
                rng.uniform() * 4.0 - 2.0,
                2.0 + rng.uniform(),
            );
            let r = Ray::new(o, target - o);
            let w = WatertightRay::new(&r);
            let h0 = w.intersect(q[0], q[1], q[2], 10.0).is_some();
            let h1 = w.intersect(q[0], q[2], q[3], 10.0).is_some();
            assert!(h0 || h1, "ray through the shared edge fell through");
        }
    }
}
