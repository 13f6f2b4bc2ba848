//! Radius from local photon density (the paper's build step 3, Jensen's k-nearest
//! photons): every centre gets the radius of the smallest closed ball around it that holds
//! its `k` nearest centres, *itself included*, clamped to `[r_min, r_max]`.
//!
//! # Convention
//!
//! For centre `c_i` the radius is `d_k(i)`, the `k`-th smallest of the distances
//! `|c_i - c_j|` over all `j` (including `j = i`, whose distance is 0). So `k = 1` gives 0
//! (then `r_min`), `k = 2` the nearest-neighbour distance, and the ball of radius `d_k`
//! holds at least `k` centres (more on ties). Equal centres count once each: `k` copies
//! of one point give radius 0. When `k > n` the `n`-th distance (the farthest centre) is
//! used, so a set smaller than `k` gets balls holding all of it.
//!
//! # Design, complexity, memory
//!
//! The crate's [`KdTree`] over the centres as points (radius 0, leaves of 64; built
//! once, O(n log n), 20 bytes per centre in 8-lane blocks plus a 16-byte sort key and a
//! 4-byte order per centre during the call), then one exact `k`-nearest query per
//! centre (`KdTree::kth_nearest_sq`: nearest child first, a max-heap of the `k` best,
//! 8 distances per step) on the rayon pool, O(n k log n) in all. The queries run in
//! Morton order of the centres ([`super::morton::morton_order`], 21 bits per axis over
//! their bounds; a 10-bit lattice of its own before 2026-12-18, the same radii), so that
//! consecutive queries touch the same leaves: about 3x faster than input order on
//! shuffled photons.
//!
//! Each query is *bounded* (inclusive), which prunes the search from its first leaf
//! instead of after `k` candidates: by `r_max` (a centre with fewer than `k` centres
//! within `r_max` gets `r_max`, as the clamp would give it), and first by a *guess*,
//! 1.3 times the radius of the previous centre in Morton order (neighbours
//! in that order have similar densities). A bounded query that finds `k` centres has
//! found the `k` nearest (every nearer centre is within the bound too), so its largest
//! distance is `d_k` exactly; one that finds fewer is repeated with the `r_max` bound.
//! The queries are cut into fixed chunks of 256 consecutive centres, each chunk's
//! first query starting from `r_max`, so the guesses do not depend on the thread count,
//! and the result does not depend on the guesses at all.
//!
//! Against kiddo 6's `ImmutableKdTree` with unbounded `nearest_n` queries in the same
//! order (what this module used before 2026-12-18; `simd` feature on), one thread, the
//! radii bit-identical: 1.6x to 1.9x faster on the shipped scenes' largest volume maps,
//! 3.2x to 4.3x on their largest surface maps, 1.6x and 1.8x on uniform and clustered
//! 1e6 (`examples/density_radii.rs`; README, "Photon mapping").
//!
//! Distances are `dx^2 + dy^2 + dz^2` in `f32` (in that order); the `k`-th value of an
//! exact k-NN query does not depend on how ties are broken nor on the thread that ran
//! it, so the result is deterministic. The only allocations per call are the tree and a
//! heap of `k` per chunk (this is a build step, not a hot query).

use super::morton::morton_order_until;
use super::split::SplitTree;
use super::{BuildOptions, DensityRadius, IndexError, KdTree, Sphere};
use crate::math::Vec3;
use crate::par::map_until;
use rayon::prelude::*;
use std::collections::BinaryHeap;
use std::sync::atomic::{AtomicBool, Ordering};

/// Leaf size of the neighbour search's kd-tree (measured on the shipped scenes' maps,
/// 2026-12-18: 32 and 64 within the noise of each other, 16 and 8 slower).
const LEAF: usize = 64;

/// Consecutive centres (in Morton order) whose queries share one chain of guesses.
const CHUNK: usize = 256;

/// A query's first bound over the previous centre's radius (measured on the shipped
/// scenes' maps: 1.1 to 1.6 within a few per cent of each other, 2 slower).
const GUESS_GROWTH: f32 = 1.3;

/// Checks the parameters of a [`DensityRadius`].
///
/// # Errors
/// [`IndexError::Option`] naming the field: `k >= 1`; `r_min` finite and `>= 0`;
/// `r_max >= r_min` (`r_max` may be `+inf`: no upper clamp).
pub fn validate_density(opt: &DensityRadius) -> Result<(), IndexError> {
    if opt.k == 0 {
        return Err(IndexError::Option {
            option: "density_radius.k",
            expected: "an integer >= 1",
            found: opt.k.to_string(),
        });
    }
    if !(opt.r_min.is_finite() && opt.r_min >= 0.0) {
        return Err(IndexError::Option {
            option: "density_radius.r_min",
            expected: "a finite radius >= 0",
            found: opt.r_min.to_string(),
        });
    }
    if opt.r_max.is_nan() || opt.r_max < opt.r_min {
        return Err(IndexError::Option {
            option: "density_radius.r_max",
            expected: "a radius >= r_min (or inf)",
            found: opt.r_max.to_string(),
        });
    }
    Ok(())
}

/// The radius of the ball around each centre holding its `opt.k` nearest centres
/// (itself included; see the module docs for the convention), clamped to
/// `[opt.r_min, opt.r_max]`. Parallel and deterministic; `result[i]` belongs to
/// `centers[i]`.
///
/// # Errors
/// [`IndexError::Option`] for bad parameters ([`validate_density`]),
/// [`IndexError::NonFinite`] naming the first non-finite centre,
/// [`IndexError::TooMany`] beyond `u32` addressing.
pub fn density_radii(centers: &[Vec3], opt: &DensityRadius) -> Result<Vec<f32>, IndexError> {
    density_radii_until(centers, opt, &AtomicBool::new(false))
}

/// [`density_radii`], stopping early once `stop` is set (checked before the tree build,
/// after it and before every neighbour query, so a caller's cancel takes effect within
/// microseconds of the current step): the radii of the centres not queried are then 0,
/// and the caller is expected to drop the result (the photon integrator drops the
/// pass).
///
/// # Errors
/// As [`density_radii`].
pub fn density_radii_until(
    centers: &[Vec3],
    opt: &DensityRadius,
    stop: &AtomicBool,
) -> Result<Vec<f32>, IndexError> {
    validate_density(opt)?;
    let max = u32::MAX as usize - 1;
    if centers.len() > max {
        return Err(IndexError::TooMany {
            count: centers.len(),
            max,
        });
    }
    if let Some((index, c)) = centers.iter().enumerate().find(|(_, c)| !c.is_finite()) {
        let value = c
            .to_array()
            .into_iter()
            .find(|v| !v.is_finite())
            .unwrap_or(f32::NAN);
        return Err(IndexError::NonFinite {
            index,
            field: "center",
            value,
        });
    }
    if centers.is_empty() {
        return Ok(Vec::new());
    }
    // a stop before the queries skips the tree build too (the radii are then unusable)
    let stopped = || stop.load(Ordering::Relaxed);
    if stopped() {
        return Ok(vec![0.0; centers.len()]);
    }
    // the arrays written in steps that read the flag ([`crate::par`])
    // the centres as points (radius 0) in the crate's kd-tree, leaves of LEAF
    let Some(spheres) = map_until(centers, stop, |&c| Sphere::new(c, 0.0)) else {
        return Ok(vec![0.0; centers.len()]);
    };
    // the kd-tree's build in its steps, the flag read between them (on a map of 2.26
    // million photons the sort alone took a few tenths of a second, more under load)
    let (grid, codes, order) = SplitTree::sorted_codes(&spheres, BuildOptions::default().max_depth);
    if stopped() {
        return Ok(vec![0.0; centers.len()]);
    }
    let split = SplitTree::from_codes(grid, &codes, order, LEAF);
    drop(codes);
    if stopped() {
        return Ok(vec![0.0; centers.len()]);
    }
    let tree = KdTree::from_split(&spheres, &split);
    drop((spheres, split));
    if stopped() {
        return Ok(vec![0.0; centers.len()]);
    }
    let k = opt.k.min(centers.len()).max(1);
    // query in Morton order of the centres (neighbouring queries touch the same leaves)
    let Some(order) = morton_order_until(centers.len(), |i| centers[i], stop) else {
        return Ok(vec![0.0; centers.len()]);
    };
    let mut radii = vec![0.0f32; centers.len()];
    let tree = &tree;
    let sorted: Vec<f32> = order
        .par_chunks(CHUNK)
        .flat_map_iter(|chunk| {
            let mut prev = opt.r_max;
            let mut heap = BinaryHeap::with_capacity(k);
            chunk.iter().map(move |&i| {
                if stopped() {
                    return 0.0;
                }
                let p = centers[i as usize];
                let guess = (prev * GUESS_GROWTH).min(opt.r_max);
                let mut kth = |bound: f32| tree.kth_nearest_sq(p, k, bound * bound, &mut heap);
                let dist_sq = kth(guess).or_else(|| {
                    if guess < opt.r_max {
                        kth(opt.r_max)
                    } else {
                        None
                    }
                });
                // fewer than k within r_max: d_k > r_max, clamped to r_max
                let r = dist_sq.map_or(opt.r_max, |d| d.sqrt().max(opt.r_min).min(opt.r_max));
                prev = r;
                r
            })
        })
        .collect();
    for (&i, r) in order.iter().zip(sorted) {
        radii[i as usize] = r;
    }
    Ok(radii)
}

/// `spheres` with every radius replaced by [`density_radii`] of their centres.
///
/// # Errors
/// As [`density_radii`].
pub fn with_density_radii(
    spheres: &[super::Sphere],
    opt: &DensityRadius,
) -> Result<Vec<super::Sphere>, IndexError> {
    let centers: Vec<Vec3> = spheres.iter().map(|s| s.center).collect();
    let radii = density_radii(&centers, opt)?;
    Ok(centers
        .into_iter()
        .zip(radii)
        .map(|(c, r)| super::Sphere::new(c, r))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampling::Rng;

    /// The k-th smallest distance by sorting all n distances.
    fn brute(centers: &[Vec3], opt: &DensityRadius) -> Vec<f32> {
        centers
            .iter()
            .map(|&c| {
                let mut d: Vec<f32> = centers.iter().map(|&q| (q - c).length_squared()).collect();
                d.sort_by(f32::total_cmp);
                let k = opt.k.min(d.len());
                d[k - 1].sqrt().clamp(opt.r_min, opt.r_max)
            })
            .collect()
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() <= 1e-5 * a.abs().max(b.abs()) + 1e-30
    }

    fn check(centers: &[Vec3], opt: DensityRadius) {
        let got = density_radii(centers, &opt).unwrap();
        let want = brute(centers, &opt);
        assert_eq!(got.len(), want.len());
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(close(*g, *w), "centre {i}: {g} vs {w} ({opt:?})");
        }
    }

    #[test]
    fn matches_brute_force_knn() {
        let mut r = Rng::keyed(&[7, 1]);
        let uniform: Vec<Vec3> = (0..700)
            .map(|_| Vec3::new(r.uniform(), r.uniform(), r.uniform()))
            .collect();
        // clustered with exact duplicates and a plane
        let mut mixed: Vec<Vec3> = (0..400)
            .map(|_| Vec3::new(r.normal(), r.normal(), r.normal()) * 0.01 + Vec3::splat(0.5))
            .collect();
        mixed.extend((0..100).map(|i| Vec3::new(0.1, 0.2, 0.3 + (i % 5) as f32 * 0.01)));
        mixed.extend((0..200).map(|_| Vec3::new(r.uniform(), r.uniform(), 0.9)));
        for k in [1, 2, 16, 50] {
            let opt = DensityRadius {
                k,
                r_min: 0.0,
                r_max: f32::INFINITY,
            };
            check(&uniform, opt);
            check(&mixed, opt);
        }
        check(
            &mixed,
            DensityRadius {
                k: 16,
                r_min: 0.004,
                r_max: 0.05,
            },
        );
    }

    /// The bounded neighbour query itself, against sorted distances: `Some(d_k^2)`
    /// exactly when at least `k` centres lie within the bound (inclusive: a bound equal
    /// to `d_k` finds it), `None` below it.
    #[test]
    fn bounded_kth_nearest_matches_sorted_distances() {
        let mut r = Rng::keyed(&[7, 2]);
        let mut pts: Vec<Vec3> = (0..300)
            .map(|_| Vec3::new(r.normal(), r.normal(), r.normal()) * 0.02 + Vec3::splat(0.3))
            .collect();
        pts.extend((0..300).map(|_| Vec3::new(r.uniform(), r.uniform(), r.uniform())));
        pts.extend((0..20).map(|_| Vec3::splat(0.7)));
        // near the origin, where a block's unused lanes (centre 0) would be counted
        pts.extend((0..45).map(|_| Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 0.05));
        let spheres: Vec<Sphere> = pts.iter().map(|&c| Sphere::new(c, 0.0)).collect();
        let opts = BuildOptions {
            max_leaf: LEAF,
            ..BuildOptions::default()
        };
        let tree = KdTree::build(&spheres, &opts).unwrap();
        let mut heap = BinaryHeap::new();
        let mut checked = [0usize; 2];
        for (i, &p) in pts.iter().enumerate().step_by(7) {
            let mut d: Vec<f32> = pts
                .iter()
                .map(|&q| {
                    let e = q - p;
                    e.x * e.x + e.y * e.y + e.z * e.z
                })
                .collect();
            d.sort_by(f32::total_cmp);
            for k in [1, 5, 16, 40] {
                let dk = d[k - 1];
                // at d_k (inclusive), above it, unbounded: found, and exactly d_k
                for bound_sq in [dk, dk * 1.5 + 1e-12, f32::INFINITY] {
                    let got = tree.kth_nearest_sq(p, k, bound_sq, &mut heap);
                    assert_eq!(got, Some(dk), "point {i}, k {k}, bound {bound_sq}");
                    checked[0] += 1;
                }
                // below it: fewer than k within the bound
                if dk > 0.0 {
                    let below = dk.next_down();
                    assert_eq!(tree.kth_nearest_sq(p, k, below, &mut heap), None);
                    checked[1] += 1;
                }
            }
        }
        assert!(checked[0] > 1000 && checked[1] > 200, "{checked:?}");
    }

    #[test]
    fn degenerate_inputs() {
        let opt = DensityRadius {
            k: 16,
            r_min: 0.001,
            r_max: 1.0,
        };
        assert!(density_radii(&[], &opt).unwrap().is_empty());
        // one centre, k > n: its own distance 0, clamped up
        assert_eq!(density_radii(&[Vec3::ONE], &opt).unwrap(), vec![0.001]);
        // all centres equal
        let same = vec![Vec3::splat(0.25); 1000];
        assert!(
            density_radii(&same, &opt)
                .unwrap()
                .iter()
                .all(|&r| r == 0.001)
        );
        // k > n uses the farthest centre
        let few = [Vec3::ZERO, Vec3::X, Vec3::new(3.0, 0.0, 0.0)];
        let big = DensityRadius {
            k: 10,
            r_min: 0.0,
            r_max: 100.0,
        };
        assert_eq!(density_radii(&few, &big).unwrap(), vec![3.0, 2.0, 3.0]);
        // a line of points
        let line: Vec<Vec3> = (0..500)
            .map(|i| Vec3::new(i as f32 * 0.01, 0.0, 0.0))
            .collect();
        check(&line, big);
    }

    #[test]
    fn bad_input_is_rejected() {
        let ok = DensityRadius {
            k: 4,
            r_min: 0.0,
            r_max: 1.0,
        };
        let e = density_radii(&[Vec3::ZERO, Vec3::new(0.0, f32::NAN, 0.0)], &ok).unwrap_err();
        assert!(e.to_string().contains("sphere 1"), "{e}");
        for bad in [
            DensityRadius { k: 0, ..ok },
            DensityRadius { r_min: -1.0, ..ok },
            DensityRadius {
                r_max: 0.5,
                r_min: 0.6,
                ..ok
            },
            DensityRadius {
                r_max: f32::NAN,
                ..ok
            },
        ] {
            assert!(matches!(
                density_radii(&[Vec3::ZERO], &bad),
                Err(IndexError::Option { .. })
            ));
        }
    }

    /// `Index::build_with_radii` returns the k-NN radii and builds over them.
    #[test]
    fn index_builds_over_density_radii() {
        use crate::index::{BuildOptions, Index, IndexKind, Sphere, SphereIndex};
        let mut r = Rng::keyed(&[7, 3]);
        let spheres: Vec<Sphere> = (0..2000)
            .map(|_| Sphere::new(Vec3::new(r.normal(), r.normal(), r.normal()) * 0.1, 0.0))
            .collect();
        let dr = DensityRadius {
            k: 16,
            r_min: 1e-3,
            r_max: 0.2,
        };
        let opts = BuildOptions {
            density_radius: Some(dr),
            ..BuildOptions::default()
        };
        let centers: Vec<Vec3> = spheres.iter().map(|s| s.center).collect();
        let want = density_radii(&centers, &dr).unwrap();
        let adjusted: Vec<Sphere> = centers
            .iter()
            .zip(&want)
            .map(|(&c, &r)| Sphere::new(c, r))
            .collect();
        let oracle = Index::build(IndexKind::Brute, &adjusted, &BuildOptions::default()).unwrap();
        for kind in [IndexKind::Brute, IndexKind::Grid, IndexKind::Bvh] {
            let (idx, radii) = Index::build_with_radii(kind, &spheres, &opts).unwrap();
            assert_eq!(radii.as_deref(), Some(&want[..]));
            let plain = Index::build(kind, &spheres, &opts).unwrap();
            for _ in 0..200 {
                let p = Vec3::new(r.normal(), r.normal(), r.normal()) * 0.1;
                assert_eq!(idx.covering_vec(p), oracle.covering_vec(p), "{kind}");
                assert_eq!(plain.covering_vec(p), oracle.covering_vec(p), "{kind}");
            }
        }
        let (_, none) =
            Index::build_with_radii(IndexKind::Grid, &spheres, &BuildOptions::default()).unwrap();
        assert!(none.is_none());
    }

    #[test]
    fn a_set_stop_flag_ends_the_neighbour_queries() {
        let mut r = Rng::keyed(&[7, 4]);
        let centers: Vec<Vec3> = (0..20_000)
            .map(|_| Vec3::new(r.uniform(), r.uniform(), r.uniform()))
            .collect();
        let opt = DensityRadius {
            k: 16,
            r_min: 0.0,
            r_max: f32::INFINITY,
        };
        // not set: the same radii as the plain call
        let plain = density_radii(&centers, &opt).unwrap();
        let never = density_radii_until(&centers, &opt, &AtomicBool::new(false)).unwrap();
        assert_eq!(plain, never);
        assert!(plain.iter().all(|&x| x > 0.0));
        // set before the call: no query runs, every radius is 0 (the caller drops them)
        let stopped = density_radii_until(&centers, &opt, &AtomicBool::new(true)).unwrap();
        assert!(stopped.iter().all(|&x| x == 0.0));
    }

    #[test]
    fn thread_count_does_not_matter() {
        let mut r = Rng::keyed(&[7, 2]);
        let c: Vec<Vec3> = (0..20_000)
            .map(|_| Vec3::new(r.normal(), r.normal(), r.uniform()))
            .collect();
        let opt = DensityRadius {
            k: 16,
            r_min: 0.0,
            r_max: 10.0,
        };
        let run = |t| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| density_radii(&c, &opt).unwrap())
        };
        assert_eq!(run(1), run(2));
    }
}
