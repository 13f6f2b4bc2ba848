//! `kiddo`: the external point-query peer (the only user of the `kiddo` crate).
//!
//! What a Rust user would write instead of a sphere index: a `kiddo` 6
//! [`ImmutableKdTree`] over the sphere centres, a fixed-radius query at the *largest*
//! radius (`within` + `unsorted` + `visit`, squared Euclidean, no allocation), then the
//! canonical test ([`crate::index::geom::covers`]) with each candidate's own radius. The
//! query radius is padded by a relative 1e-5 so that no sphere the canonical test accepts
//! is lost to a different rounding of the distance inside `kiddo`: the result is the
//! exact brute-force set.
//!
//! The centres are handed to `kiddo` sorted by their Morton code (item = position in that
//! order, mapped back to the input index on output), so that the second test reads the
//! centre and radius of neighbouring candidates from neighbouring memory, as the
//! structures of [`crate::index`] do with their own leaf columns; in input order every
//! candidate would be a cache miss.
//!
//! Cost: build O(n log n); a query visits every centre within `r_max` of the point,
//! so with radii that vary (clustered data) most candidates fail the second test.
//! Memory: the tree (stems, leaf extents, leaf points and items) plus a column of
//! centre and squared radius (16 bytes per sphere) for the second test and the input
//! index of each item (4 bytes per sphere). `kiddo` does not
//! expose its leaf arena's allocation, so [`KiddoPoints::bytes`] counts the stems, leaf
//! extents and 16 bytes per point and item of its leaves: a lower bound (the arena's
//! alignment padding is not counted).

use crate::index::geom::covers;
use crate::index::{IndexError, QueryCounts, Sphere, validate};
use crate::math::Vec3;
use kiddo::traits::kd_tree::KdTreeAccessor;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use std::time::{Duration, Instant};

/// A `kiddo` kd-tree over the centres plus the radius filter.
pub struct KiddoPoints {
    tree: Option<ImmutableKdTree<f32, 3>>,
    /// `[cx, cy, cz, radius_sq]` per sphere, in Morton order (by item).
    spheres: Vec<[f32; 4]>,
    /// Input index of each item.
    input_index: Vec<u32>,
    /// Padded squared query radius (the largest radius squared).
    query_radius_sq: f32,
    bytes: usize,
    build_time: Duration,
}

impl KiddoPoints {
    /// Builds the tree over the centres of `spheres` (validated like [`crate::index::Index::build`]).
    ///
    /// # Errors
    /// Non-finite or negative sphere data; a construction failure inside `kiddo`
    /// (reported as [`IndexError::Option`]).
    pub fn build(spheres: &[Sphere]) -> Result<Self, IndexError> {
        validate(spheres)?;
        let t0 = Instant::now();
        let bounds = spheres.iter().fold(crate::math::Aabb::EMPTY, |mut b, s| {
            b.grow(s.center);
            b
        });
        let mut order: Vec<(u64, u32)> = spheres
            .iter()
            .enumerate()
            .map(|(i, s)| (super::streams::morton(s.center, &bounds), i as u32))
            .collect();
        order.sort_unstable();
        let input_index: Vec<u32> = order.iter().map(|o| o.1).collect();
        let sorted: Vec<Sphere> = input_index.iter().map(|&i| spheres[i as usize]).collect();
        let points: Vec<[f32; 3]> = sorted.iter().map(|s| s.center.to_array()).collect();
        let tree = if points.is_empty() {
            None
        } else {
            Some(
                ImmutableKdTree::<f32, 3>::new_from_slice(&points).map_err(|e| {
                    IndexError::Option {
                        option: "kiddo",
                        expected: "a buildable point set",
                        found: format!("{e:?}"),
                    }
                })?,
            )
        };
        let table: Vec<[f32; 4]> = sorted
            .iter()
            .map(|s| [s.center.x, s.center.y, s.center.z, s.radius * s.radius])
            .collect();
        let r_max_sq = table.iter().fold(0.0f32, |m, s| m.max(s[3]));
        let build_time = t0.elapsed();
        let tree_bytes = tree.as_ref().map_or(0, |t| {
            std::mem::size_of_val(t.stems())
                + t.leaf_count() * 2 * std::mem::size_of::<usize>()
                + t.size() * (3 * std::mem::size_of::<f32>() + std::mem::size_of::<u32>())
        });
        Ok(Self {
            tree,
            bytes: tree_bytes
                + table.capacity() * std::mem::size_of::<[f32; 4]>()
                + input_index.capacity() * std::mem::size_of::<u32>(),
            spheres: table,
            input_index,
            query_radius_sq: r_max_sq * (1.0 + 1e-5),
            build_time,
        })
    }

    /// Bytes held (a lower bound, see the module docs).
    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Wall time of the build.
    pub fn build_time(&self) -> Duration {
        self.build_time
    }

    /// Number of spheres.
    pub fn len(&self) -> usize {
        self.spheres.len()
    }

    /// True when built over no spheres.
    pub fn is_empty(&self) -> bool {
        self.spheres.is_empty()
    }

    /// Calls `f(i)` for every sphere whose closed ball holds `p` (the exact set).
    #[inline]
    pub fn covering<F: FnMut(u32)>(&self, p: Vec3, mut f: F) {
        let Some(tree) = &self.tree else { return };
        if !p.is_finite() {
            return;
        }
        let (spheres, input) = (&self.spheres, &self.input_index);
        tree.query(&p.to_array())
            .within::<SquaredEuclidean<f32>>(self.query_radius_sq)
            .unsorted()
            .visit(|hit| {
                let s = spheres[hit.item as usize];
                if covers(p, Vec3::new(s[0], s[1], s[2]), s[3]) {
                    f(input[hit.item as usize]);
                }
            });
    }

    /// [`KiddoPoints::covering`] counting the candidates `kiddo` returns as `tested`
    /// (its own leaf scans are not visible) and the hits.
    pub fn covering_counted<F: FnMut(u32)>(&self, p: Vec3, counts: &mut QueryCounts, mut f: F) {
        let Some(tree) = &self.tree else { return };
        if !p.is_finite() {
            return;
        }
        let (spheres, input) = (&self.spheres, &self.input_index);
        counts.visited += 1;
        tree.query(&p.to_array())
            .within::<SquaredEuclidean<f32>>(self.query_radius_sq)
            .unsorted()
            .visit(|hit| {
                counts.tested += 1;
                let s = spheres[hit.item as usize];
                if covers(p, Vec3::new(s[0], s[1], s[2]), s[3]) {
                    counts.hits += 1;
                    f(input[hit.item as usize]);
                }
            });
    }

    /// Sorted indices of the spheres covering `p` (allocates: for verification).
    pub fn covering_vec(&self, p: Vec3) -> Vec<u32> {
        let mut v = Vec::new();
        self.covering(p, |i| v.push(i));
        v.sort_unstable();
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::datasets::Dataset;
    use crate::index::{BuildOptions, Index, IndexKind, SphereIndex};
    use crate::sampling::Rng;

    #[test]
    fn matches_brute_force() {
        for d in [Dataset::Uniform, Dataset::Clustered, Dataset::Plane] {
            let spheres = d.generate(4000, 3);
            let k = KiddoPoints::build(&spheres).unwrap();
            let b = Index::build(IndexKind::Brute, &spheres, &BuildOptions::default()).unwrap();
            let mut r = Rng::keyed(&[5]);
            let mut hits = 0;
            for i in 0..600 {
                let s = spheres[i * 6];
                let p = s.center + Vec3::new(r.normal(), r.normal(), r.normal()) * s.radius * 0.6;
                let want = b.covering_vec(p);
                hits += want.len();
                assert_eq!(k.covering_vec(p), want, "{d} query {i}");
            }
            assert!(hits > 600, "{d}: too few hits ({hits}) to test anything");
        }
    }

    #[test]
    fn degenerate_sets() {
        let mut r = Rng::keyed(&[6]);
        let sets: Vec<Vec<Sphere>> = vec![
            (0..1000)
                .map(|i| Sphere::new(Vec3::splat(0.5), 0.01 + 0.001 * (i % 7) as f32))
                .collect(),
            (0..2000)
                .map(|_| Sphere::new(Vec3::new(r.uniform(), 0.5, 0.5), 0.02 * r.uniform()))
                .collect(),
            (0..2000)
                .map(|i| {
                    let c = Vec3::new(r.uniform(), r.uniform(), 0.25);
                    Sphere::new(c, if i % 2 == 0 { 0.0 } else { 0.05 })
                })
                .collect(),
        ];
        for (n, spheres) in sets.iter().enumerate() {
            let k = KiddoPoints::build(spheres).unwrap();
            let b = Index::build(IndexKind::Brute, spheres, &BuildOptions::default()).unwrap();
            for s in spheres.iter().step_by(7) {
                let p = s.center + Vec3::new(0.003, -0.002, 0.0);
                assert_eq!(k.covering_vec(p), b.covering_vec(p), "set {n}");
                assert_eq!(
                    k.covering_vec(s.center),
                    b.covering_vec(s.center),
                    "set {n}"
                );
            }
        }
    }

    #[test]
    fn empty_and_non_finite() {
        let k = KiddoPoints::build(&[]).unwrap();
        assert!(k.covering_vec(Vec3::ZERO).is_empty());
        let k = KiddoPoints::build(&[Sphere::new(Vec3::ZERO, 1.0)]).unwrap();
        assert_eq!(k.covering_vec(Vec3::ZERO), vec![0]);
        assert!(k.covering_vec(Vec3::new(f32::NAN, 0.0, 0.0)).is_empty());
        assert!(KiddoPoints::build(&[Sphere::new(Vec3::ZERO, f32::NAN)]).is_err());
    }
}
