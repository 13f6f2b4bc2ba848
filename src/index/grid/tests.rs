//! Unit tests of the grid: every segment path (near, widened, far scan) and degenerate
//! input against the brute-force oracle, the caps, determinism and option checks.

use super::*;
use crate::datasets::Dataset;
use crate::index::brute::BruteForce;
use crate::index::{BuildOptions, IndexError, Sphere};
use crate::sampling::Rng;

fn brute(s: &[Sphere]) -> BruteForce {
    BruteForce::build(s, &BuildOptions::default()).unwrap()
}

fn ids(v: Vec<CrossingHit>) -> Vec<u32> {
    v.into_iter().map(|h| h.index).collect()
}

/// Origins near, far (widened DDA) and very far (full scan), directions tiny and huge:
/// all three segment paths against the oracle, with no duplicates.
#[test]
fn all_segment_paths_match_brute() {
    let s = Dataset::Clustered.generate(3000, 4);
    let g = HashGrid::build(&s, &BuildOptions::default()).unwrap();
    let oracle = brute(&s);
    let mut r = Rng::keyed(&[98]);
    for q in 0..4000 {
        let target = s[r.below(s.len() as u32) as usize].center;
        let dir = crate::sampling::uniform_sphere(r.uniform2());
        let dist = [1e-3f32, 10.0, 300.0, 3e3, 1e5, 3e6][q % 6];
        let scale = [1e-20f32, 1.0, 1e15, 3e-7][q / 6 % 4];
        let o = target - dir * dist;
        let d = dir * scale;
        let t1 = 2.0 * dist / scale;
        let mut got: Vec<u32> = Vec::new();
        g.crossing(o, d, 0.0, t1, |h| got.push(h.index));
        let n = got.len();
        got.sort_unstable();
        got.dedup();
        assert_eq!(n, got.len(), "query {q}: duplicates");
        assert_eq!(
            got,
            ids(oracle.crossing_vec(o, d, 0.0, t1)),
            "query {q}: {o:?} {d:?}"
        );
    }
}

#[test]
fn caps_bound_degenerate_sets() {
    let mut r = Rng::keyed(&[5]);
    // tiny radii in a big box: the dense-cell cap raises h
    let tiny: Vec<Sphere> = (0..2000)
        .map(|_| Sphere::new(Vec3::new(r.uniform(), r.uniform(), r.uniform()), 1e-6))
        .collect();
    // many huge spheres: the huge list stays at 64, references bounded
    let mut huge: Vec<Sphere> = (0..2000)
        .map(|i| {
            let c = Vec3::new(r.uniform(), r.uniform(), r.uniform());
            Sphere::new(c, if i % 3 == 0 { 1e3 } else { 1e-3 })
        })
        .collect();
    huge.push(Sphere::new(Vec3::ZERO, 0.0));
    let zero = vec![Sphere::new(Vec3::splat(-3.0), 0.0); 100];
    for set in [&tiny, &huge, &zero] {
        for scale in [1e-3f32, 1.0, 1e3] {
            let o = BuildOptions {
                grid_cell_scale: scale,
                ..BuildOptions::default()
            };
            let g = HashGrid::build(set, &o).unwrap();
            let n = set.len();
            let refs: usize = g
                .stats()
                .details
                .iter()
                .find(|d| d.0 == "refs")
                .map_or(usize::MAX, |d| d.1.parse().unwrap());
            assert!(refs <= 32 * n + 65536, "{:?}", g.stats());
            assert!(g.big_len <= BIG_CAP);
            let dense: f64 = g.lat.res.iter().map(|&r| r as f64).product();
            assert!(dense <= 64.0 * n as f64 + 65536.0);
            let oracle = brute(set);
            for i in 0..300 {
                // half the points exactly on centres, so that tiny spheres are hit
                let p = if i % 2 == 0 {
                    set[r.below(set.len() as u32) as usize].center
                } else {
                    Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 2.0 - 0.5
                };
                assert_eq!(g.covering_vec(p), oracle.covering_vec(p));
                let d = crate::sampling::uniform_sphere(r.uniform2());
                assert_eq!(
                    ids(g.crossing_vec(p, d, -1.0, 2.0)),
                    ids(oracle.crossing_vec(p, d, -1.0, 2.0))
                );
            }
        }
    }
}

#[test]
fn thread_count_gives_the_same_grid() {
    let s = Dataset::Clustered.generate(200_000, 2);
    let run = |t| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap()
            .install(|| {
                let g = HashGrid::build(&s, &BuildOptions::default()).unwrap();
                let slots: Vec<(u64, u32, u32)> =
                    g.slots.iter().map(|s| (s.key, s.start, s.len)).collect();
                (slots, g.blocks.index.clone(), g.lat.h.to_bits())
            })
    };
    assert!(run(1) == run(2));
}

#[test]
fn rejects_bad_options() {
    for o in [
        BuildOptions {
            grid_cell_scale: 0.0,
            ..BuildOptions::default()
        },
        BuildOptions {
            table_load: f32::NAN,
            ..BuildOptions::default()
        },
    ] {
        assert!(matches!(
            HashGrid::build(&[], &o),
            Err(IndexError::Option { .. })
        ));
    }
}
