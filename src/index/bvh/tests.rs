//! Unit tests of the hierarchy: depth and leaf bounds on degenerate input, extreme radii,
//! far origins and extreme directions against the brute-force oracle, determinism and
//! option checks.

use super::build::ceil_log2;
use super::*;
use crate::datasets::Dataset;
use crate::index::brute::BruteForce;
use crate::index::{BuildOptions, Sphere};
use crate::sampling::Rng;

fn brute(s: &[Sphere]) -> BruteForce {
    BruteForce::build(s, &BuildOptions::default()).unwrap()
}

#[test]
fn depth_and_leaf_bounds_hold_on_degenerate_sets() {
    let same = vec![Sphere::new(Vec3::splat(0.5), 0.1); 5000];
    let line: Vec<Sphere> = (0..5000)
        .map(|i| Sphere::new(Vec3::new(i as f32 * 1e-3, 0.0, 0.0), 0.0))
        .collect();
    // exponentially spaced centres: SAH alone would build a deep chain
    let expo: Vec<Sphere> = (0..3000)
        .map(|i| Sphere::new(Vec3::new(1.01f32.powi(i), 0.0, 0.0), 0.5))
        .collect();
    for set in [&same, &line, &expo] {
        for (leaf, depth) in [(8, 40), (1, 12), (4, 64)] {
            let o = BuildOptions {
                max_leaf: leaf,
                max_depth: depth,
                ..BuildOptions::default()
            };
            let b = Bvh::build(set, &o).unwrap();
            let st = b.stats();
            assert!(st.depth <= depth.min(DEPTH_CAP), "{st:?}");
            let bound = ceil_log2(set.len().div_ceil(leaf));
            if bound <= depth.min(DEPTH_CAP) {
                let seen: usize = st.details[2].1.parse().unwrap();
                assert!(seen <= leaf, "{st:?}");
            }
            let oracle = brute(set);
            for p in [
                Vec3::splat(0.5),
                Vec3::new(2.0, 0.0, 0.0),
                Vec3::new(0.1, 0.3, 0.0),
            ] {
                assert_eq!(b.covering_vec(p), oracle.covering_vec(p));
            }
        }
    }
}

/// Radii from 1e-6 to 1e3 times the scene, planes and zero radii, both queries.
#[test]
fn extreme_radii_match_brute() {
    let mut r = Rng::keyed(&[97]);
    let mut u = || Vec3::new(r.uniform(), r.uniform(), r.uniform());
    let tiny: Vec<Sphere> = (0..2000).map(|_| Sphere::new(u(), 1e-6)).collect();
    let huge: Vec<Sphere> = (0..500).map(|_| Sphere::new(u(), 1e3)).collect();
    let flat: Vec<Sphere> = (0..2000)
        .map(|i| {
            let c = u();
            Sphere::new(
                Vec3::new(c.x, c.y, 0.5),
                if i % 2 == 0 { 0.0 } else { 0.02 },
            )
        })
        .collect();
    let mut q = Rng::keyed(&[96]);
    for set in [&tiny, &huge, &flat] {
        let b = Bvh::build(set, &BuildOptions::default()).unwrap();
        let oracle = brute(set);
        for i in 0..1000 {
            // half the points exactly on centres, so that tiny spheres are hit
            let p = if i % 2 == 0 {
                set[q.below(set.len() as u32) as usize].center
            } else {
                Vec3::new(q.uniform(), q.uniform(), q.uniform())
            };
            assert_eq!(b.covering_vec(p), oracle.covering_vec(p));
            let d = crate::sampling::uniform_sphere(q.uniform2());
            let o = p - d * 0.5;
            let got: Vec<u32> = b
                .crossing_vec(o, d, 0.0, 1.0)
                .iter()
                .map(|h| h.index)
                .collect();
            let want: Vec<u32> = oracle
                .crossing_vec(o, d, 0.0, 1.0)
                .iter()
                .map(|h| h.index)
                .collect();
            assert_eq!(got, want);
        }
    }
}

#[test]
fn far_origins_and_extreme_directions_match_brute() {
    let s = Dataset::Clustered.generate(3000, 4);
    let b = Bvh::build(&s, &BuildOptions::default()).unwrap();
    let oracle = brute(&s);
    let mut r = Rng::keyed(&[99]);
    for q in 0..3000 {
        let target = s[r.below(s.len() as u32) as usize].center;
        let dir = crate::sampling::uniform_sphere(r.uniform2());
        let dist = [1e-3f32, 10.0, 1e3, 1e5, 3e6][q % 5];
        let scale = [1e-20f32, 1.0, 1e15, 3e-7][q / 5 % 4];
        let o = target - dir * dist;
        let d = dir * scale;
        let t1 = 2.0 * dist / scale;
        let a: Vec<u32> = b
            .crossing_vec(o, d, 0.0, t1)
            .iter()
            .map(|h| h.index)
            .collect();
        let w: Vec<u32> = oracle
            .crossing_vec(o, d, 0.0, t1)
            .iter()
            .map(|h| h.index)
            .collect();
        assert_eq!(a, w, "query {q}: o {o:?} d {d:?}");
    }
}

#[test]
fn thread_count_gives_the_same_tree() {
    let s = Dataset::Clustered.generate(300_000, 2);
    let run = |t| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| {
                let b = Bvh::build(&s, &BuildOptions::default()).unwrap();
                let nodes: Vec<Vec<u32>> = b
                    .nodes
                    .iter()
                    .map(|n| {
                        let f = [n.min_x, n.min_y, n.min_z, n.max_x, n.max_y, n.max_z];
                        let mut w: Vec<u32> = f.iter().flatten().map(|v| v.to_bits()).collect();
                        w.extend(n.child);
                        w.extend(n.meta);
                        w
                    })
                    .collect();
                (nodes, b.blocks.index.clone())
            })
    };
    assert!(run(1) == run(2));
}

#[test]
fn rejects_zero_leaf() {
    let o = BuildOptions {
        max_leaf: 0,
        ..BuildOptions::default()
    };
    assert!(Bvh::build(&[], &o).is_err());
}
