//! The canonical sphere tests. Every structure decides membership with exactly these
//! functions (or their 8-wide twins in [`super::simd`], which perform the same IEEE
//! operations in the same order), so all structures return bit-identical results and the
//! brute-force scan is a true oracle.

use crate::math::Vec3;

/// True when `p` lies in the closed ball (`|p - c|^2 <= r^2`).
#[inline(always)]
pub fn covers(p: Vec3, c: Vec3, radius_sq: f32) -> bool {
    let dx = p.x - c.x;
    let dy = p.y - c.y;
    let dz = p.z - c.z;
    dx * dx + dy * dy + dz * dz <= radius_sq
}

/// One hit of a segment query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrossingHit {
    /// Index of the sphere in the input slice.
    pub index: u32,
    /// Ray parameter of the centre's orthogonal projection on the line `o + t d`
    /// (in units of `|d|`: the point is `o + t_proj * d`). It may lie outside
    /// `[t_min, t_max]` when the ball reaches the segment but its centre projects beyond
    /// an end; the beam estimate checks both ends.
    pub t_proj: f32,
    /// Squared distance from the centre to the (infinite) line.
    pub dist_sq: f32,
}

/// A validated segment `{o + t d : t in [t_min, t_max]}` with its precomputed terms.
///
/// Built by [`Segment::new`], which returns `None` for an empty segment
/// (`t_min > t_max`) or non-finite input (NaN anywhere, infinite `o` or `d`).
/// Infinite `t_min` / `t_max` are allowed (a ray or a line). A zero `d` makes the segment
/// the single point `o`; then `t_proj` is 0.
#[derive(Clone, Copy, Debug)]
pub struct Segment {
    /// Origin.
    pub o: Vec3,
    /// Direction (any length).
    pub d: Vec3,
    /// `1 / |d|^2`, or 0 for a zero direction.
    pub inv_dd: f32,
    /// Start parameter.
    pub t_min: f32,
    /// End parameter.
    pub t_max: f32,
}

impl Segment {
    /// Validates and precomputes; `None` means the query reports nothing.
    #[inline]
    pub fn new(o: Vec3, d: Vec3, t_min: f32, t_max: f32) -> Option<Self> {
        if !(o.is_finite() && d.is_finite()) || t_min.is_nan() || t_max.is_nan() || t_min > t_max {
            return None;
        }
        let dd = d.x * d.x + d.y * d.y + d.z * d.z;
        if !dd.is_finite() {
            return None;
        }
        let inv_dd = if dd > 0.0 { 1.0 / dd } else { 0.0 };
        // A zero direction with infinite bounds is still the point `o`.
        let (t_min, t_max) = if dd > 0.0 { (t_min, t_max) } else { (0.0, 0.0) };
        Some(Self {
            o,
            d,
            inv_dd,
            t_min,
            t_max,
        })
    }

    /// True when the direction is zero (the segment is the point `o`).
    #[inline]
    pub fn is_point(&self) -> bool {
        self.inv_dd == 0.0
    }

    /// The canonical test: `Some((t_proj, dist_sq))` when the closed ball of centre `c`
    /// and squared radius `radius_sq` meets the segment.
    #[inline(always)]
    pub fn test(&self, c: Vec3, radius_sq: f32) -> Option<(f32, f32)> {
        let (o, d) = (self.o, self.d);
        let ocx = c.x - o.x;
        let ocy = c.y - o.y;
        let ocz = c.z - o.z;
        let t_proj = (ocx * d.x + ocy * d.y + ocz * d.z) * self.inv_dd;
        let tc = t_proj.max(self.t_min).min(self.t_max);
        let px = tc * d.x - ocx;
        let py = tc * d.y - ocy;
        let pz = tc * d.z - ocz;
        if px * px + py * py + pz * pz <= radius_sq {
            let lx = t_proj * d.x - ocx;
            let ly = t_proj * d.y - ocy;
            let lz = t_proj * d.z - ocz;
            Some((t_proj, lx * lx + ly * ly + lz * lz))
        } else {
            None
        }
    }

    /// The point at parameter `t`.
    #[inline]
    pub fn at(&self, t: f32) -> Vec3 {
        self.o + self.d * t
    }
}

/// Parameter interval of `o + t d` inside `[lo, hi]` intersected with `[t0, t1]`, in `f64`
/// (a zero component is parallel: inside the slab or empty).
pub(crate) fn clip64(
    o: [f64; 3],
    d: [f64; 3],
    lo: [f64; 3],
    hi: [f64; 3],
    t0: f64,
    t1: f64,
) -> Option<(f64, f64)> {
    Line64::from_f64(o, d).clip(lo, hi, t0, t1)
}

/// A segment's line in `f64` with the reciprocals of its direction, computed once per
/// query for the structures that clip it to several boxes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Line64 {
    pub o: [f64; 3],
    pub d: [f64; 3],
    /// `1 / d` per axis (infinite where `d` is zero; never used there).
    pub inv: [f64; 3],
}

impl Line64 {
    /// The line `o + t d`.
    #[inline(always)]
    pub fn new(o: Vec3, d: Vec3) -> Self {
        Self::from_f64(
            [o.x as f64, o.y as f64, o.z as f64],
            [d.x as f64, d.y as f64, d.z as f64],
        )
    }

    #[inline(always)]
    fn from_f64(o: [f64; 3], d: [f64; 3]) -> Self {
        Self {
            o,
            d,
            inv: d.map(|x| 1.0 / x),
        }
    }

    /// `[t0, t1]` clipped to the box `[lo, hi]` (slab test; an axis with `d = 0` keeps the
    /// range when `o` is inside the slab), or `None` when nothing is left.
    #[inline(always)]
    pub fn clip(&self, lo: [f64; 3], hi: [f64; 3], t0: f64, t1: f64) -> Option<(f64, f64)> {
        let (mut a, mut b) = (t0, t1);
        for k in 0..3 {
            if self.d[k] == 0.0 {
                if self.o[k] < lo[k] || self.o[k] > hi[k] {
                    return None;
                }
                continue;
            }
            let ta = (lo[k] - self.o[k]) * self.inv[k];
            let tb = (hi[k] - self.o[k]) * self.inv[k];
            a = a.max(ta.min(tb));
            b = b.min(ta.max(tb));
        }
        (a <= b).then_some((a, b))
    }
}
