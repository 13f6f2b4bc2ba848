//! `brute`: a linear scan over all spheres, the oracle of the other structures.
//!
//! Build O(n), memory 16 bytes per sphere (four `f32` columns), each query O(n).

use super::geom::{CrossingHit, Segment, covers};
use super::{BuildOptions, IndexError, IndexStats, QueryCounter, Sphere, SphereIndex, vec_bytes};
use crate::math::Vec3;
use std::time::Instant;

/// Linear scan over columns of centres and squared radii.
pub struct BruteForce {
    cx: Vec<f32>,
    cy: Vec<f32>,
    cz: Vec<f32>,
    radius_sq: Vec<f32>,
    stats: IndexStats,
}

impl BruteForce {
    /// Copies the spheres into columns.
    ///
    /// # Errors
    /// None beyond [`super::validate`]'s (done by [`super::Index::build`]).
    pub fn build(spheres: &[Sphere], _opts: &BuildOptions) -> Result<Self, IndexError> {
        super::validate(spheres)?;
        let t0 = Instant::now();
        let cx = spheres.iter().map(|s| s.center.x).collect();
        let cy = spheres.iter().map(|s| s.center.y).collect();
        let cz = spheres.iter().map(|s| s.center.z).collect();
        let radius_sq = spheres.iter().map(|s| s.radius * s.radius).collect();
        let mut b = BruteForce {
            cx,
            cy,
            cz,
            radius_sq,
            stats: IndexStats::default(),
        };
        b.stats = IndexStats {
            spheres: spheres.len(),
            bytes: vec_bytes(&b.cx) + vec_bytes(&b.cy) + vec_bytes(&b.cz) + vec_bytes(&b.radius_sq),
            build_time: t0.elapsed(),
            depth: 0,
            nodes: 1,
            details: Vec::new(),
        };
        Ok(b)
    }
}

impl SphereIndex for BruteForce {
    fn covering_counted<C: QueryCounter, F: FnMut(u32)>(&self, p: Vec3, counter: &mut C, mut f: F) {
        if !p.is_finite() {
            return;
        }
        counter.visit(1);
        counter.test(self.cx.len() as u32);
        for i in 0..self.cx.len() {
            let c = Vec3::new(self.cx[i], self.cy[i], self.cz[i]);
            if covers(p, c, self.radius_sq[i]) {
                counter.hit();
                f(i as u32);
            }
        }
    }

    fn crossing_counted<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        mut f: F,
    ) {
        let Some(seg) = Segment::new(origin, dir, t_min, t_max) else {
            return;
        };
        counter.visit(1);
        counter.test(self.cx.len() as u32);
        for i in 0..self.cx.len() {
            let c = Vec3::new(self.cx[i], self.cy[i], self.cz[i]);
            if let Some((t_proj, dist_sq)) = seg.test(c, self.radius_sq[i]) {
                counter.hit();
                f(CrossingHit {
                    index: i as u32,
                    t_proj,
                    dist_sq,
                });
            }
        }
    }

    fn stats(&self) -> &IndexStats {
        &self.stats
    }
}
