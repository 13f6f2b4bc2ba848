//! 3D-DDA (Amanatides & Woo 1987) over a uniform grid of cubic cells: the cells a ray
//! segment crosses, in order, each with its parameter interval.
//!
//! The grid has `dims` cells of side `cell` from `origin`. The ray `o + t d` need not have
//! a unit direction: the intervals are in the caller's `t`, so a ray moved into index
//! space with an unnormalised direction keeps world-unit parameters. The intervals tile
//! the part of `[t0, t1]` inside the grid without gaps or overlaps; cells touched only at
//! a single point may be skipped. O(1) memory, O(cells crossed) time, no allocation.

use crate::math::{Aabb, IVec3, Vec3};

/// Iterator over `(cell, t_enter, t_exit)` of the cells a segment crosses.
#[derive(Clone, Debug)]
pub struct Dda {
    cell: IVec3,
    step: IVec3,
    dims: IVec3,
    t_next: Vec3,
    t_delta: Vec3,
    t: f32,
    t_end: f32,
    done: bool,
}

impl Dda {
    /// Starts a walk of `o + t d`, `t` in `[t0, t1]`, through the grid; `None` when the
    /// segment misses it (or `dims` has an empty axis).
    pub fn new(
        o: Vec3,
        d: Vec3,
        t0: f32,
        t1: f32,
        origin: Vec3,
        cell: f32,
        dims: IVec3,
    ) -> Option<Dda> {
        if dims.cmple(IVec3::ZERO).any() || cell.is_nan() || cell <= 0.0 {
            return None;
        }
        let bounds = Aabb {
            min: origin,
            max: origin + dims.as_vec3() * cell,
        };
        let (ta, tb) = bounds.clip(o, d.recip(), t0, t1)?;
        if tb.is_nan() || tb <= ta {
            return None;
        }
        let p = o + d * ta;
        let rel = (p - origin) / cell;
        let c = rel.floor().as_ivec3().clamp(IVec3::ZERO, dims - IVec3::ONE);
        let mut step = IVec3::ZERO;
        let mut t_next = Vec3::splat(f32::INFINITY);
        let mut t_delta = Vec3::splat(f32::INFINITY);
        for a in 0..3 {
            if d[a] > 0.0 {
                step[a] = 1;
                let edge = origin[a] + (c[a] + 1) as f32 * cell;
                t_next[a] = ta + (edge - p[a]) / d[a];
                t_delta[a] = cell / d[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                let edge = origin[a] + c[a] as f32 * cell;
                t_next[a] = ta + (edge - p[a]) / d[a];
                t_delta[a] = -cell / d[a];
            }
        }
        Some(Dda {
            cell: c,
            step,
            dims,
            t_next,
            t_delta,
            t: ta,
            t_end: tb,
            done: false,
        })
    }
}

impl Iterator for Dda {
    type Item = (IVec3, f32, f32);

    #[inline]
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        // the axis whose boundary comes first
        let a = if self.t_next.x <= self.t_next.y && self.t_next.x <= self.t_next.z {
            0
        } else if self.t_next.y <= self.t_next.z {
            1
        } else {
            2
        };
        let exit = self.t_next[a].min(self.t_end);
        let item = (self.cell, self.t, exit.max(self.t));
        if exit >= self.t_end {
            self.done = true;
        } else {
            self.cell[a] += self.step[a];
            self.t_next[a] += self.t_delta[a];
            self.t = exit.max(self.t);
            if self.cell[a] < 0 || self.cell[a] >= self.dims[a] {
                self.done = true;
            }
        }
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_tile_the_clipped_segment() {
        let dims = IVec3::new(4, 3, 5);
        let origin = Vec3::new(-1.0, 0.5, 2.0);
        let cell = 0.7;
        let mut rng = crate::sampling::Rng::keyed(&[11]);
        for _ in 0..2000 {
            let o = Vec3::new(
                rng.uniform() * 6.0 - 3.0,
                rng.uniform() * 6.0 - 2.0,
                rng.uniform() * 6.0,
            );
            let d = crate::sampling::uniform_sphere(rng.uniform2()) * (0.5 + rng.uniform());
            let Some(dda) = Dda::new(o, d, 0.0, 10.0, origin, cell, dims) else {
                continue;
            };
            let mut last: Option<f32> = None;
            for (c, ta, tb) in dda {
                assert!(c.cmpge(IVec3::ZERO).all() && c.cmplt(dims).all());
                assert!(tb >= ta);
                if let Some(l) = last {
                    assert!((ta - l).abs() < 1e-5, "gap {l} -> {ta}");
                }
                last = Some(tb);
                // the midpoint lies in the reported cell
                let m = o + d * (0.5 * (ta + tb));
                let rel = (m - origin) / cell;
                if tb - ta > 1e-4 {
                    let mc = rel.floor().as_ivec3();
                    assert!((mc - c).abs().max_element() <= 0, "cell {c} mid {mc}");
                }
            }
        }
    }
}
