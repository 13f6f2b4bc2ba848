//! Exactness of every photon-sphere structure against the brute-force oracle, through the
//! public API: for both queries the sorted index sets must be equal, and for `crossing`
//! `t_proj` and `dist_sq` must agree within 1e-5 relative (they are computed by the same
//! canonical test, so in practice they agree bit for bit).
//!
//! Sets: uniform, clustered, beam, planar caustic, filament, and the degenerate sets of
//! the index contract (empty, one sphere, equal centres, plane, line, radii from 1e-6 to
//! 1e3 times the scene size, zero radii, one sphere holding everything). Queries: points
//! near centres, inside and outside the bounds; segments from inside and outside, axis
//! parallel, tangent, zero length, reversed, zero direction, unbounded, non-finite.

use hashbeam::datasets::Dataset;
use hashbeam::index::{BuildOptions, Index, IndexKind, Sphere, SphereIndex};
use hashbeam::math::Vec3;
use hashbeam::sampling::Rng;

fn close(a: f32, b: f32) -> bool {
    a == b || (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1e-30)
}

struct Case {
    name: String,
    spheres: Vec<Sphere>,
}

fn degenerate_cases() -> Vec<Case> {
    let mut r = Rng::keyed(&[11]);
    let mut cases = Vec::new();
    let mut push = |name: &str, spheres: Vec<Sphere>| {
        cases.push(Case {
            name: name.to_string(),
            spheres,
        })
    };
    push("empty", vec![]);
    push("one", vec![Sphere::new(Vec3::new(0.2, 0.3, 0.4), 0.1)]);
    push(
        "equal-centres",
        (0..600)
            .map(|i| Sphere::new(Vec3::splat(0.5), 0.01 + 0.001 * (i % 7) as f32))
            .collect(),
    );
    push(
        "plane",
        (0..1500)
            .map(|_| {
                Sphere::new(
                    Vec3::new(r.uniform(), r.uniform(), 0.25),
                    0.03 * r.uniform(),
                )
            })
            .collect(),
    );
    push(
        "line",
        (0..1500)
            .map(|_| Sphere::new(Vec3::new(r.uniform(), 0.5, 0.5), 0.02 * r.uniform()))
            .collect(),
    );
    push(
        "radii-1e-6-to-1e3",
        (0..1500)
            .map(|_| {
                let e = -6.0 + 9.0 * r.uniform();
                Sphere::new(
                    Vec3::new(r.uniform(), r.uniform(), r.uniform()),
                    10f32.powf(e),
                )
            })
            .collect(),
    );
    push(
        "zero-radii",
        (0..1500)
            .map(|i| {
                let c = Vec3::new(r.uniform(), r.uniform(), r.uniform());
                Sphere::new(c, if i % 2 == 0 { 0.0 } else { 0.05 })
            })
            .collect(),
    );
    let mut all = Dataset::Uniform.generate(1500, 5);
    all.push(Sphere::new(Vec3::splat(0.5), 10.0));
    push("one-holds-all", all);
    // Coordinates on a coarse lattice: many exact repeats and exact ties with cell walls.
    push(
        "lattice",
        (0..2000)
            .map(|_| {
                let q = |x: f32| (x * 8.0).floor() / 8.0;
                Sphere::new(
                    Vec3::new(q(r.uniform()), q(r.uniform()), q(r.uniform())),
                    0.125,
                )
            })
            .collect(),
    );
    cases
}

fn dataset_cases() -> Vec<Case> {
    Dataset::ALL
        .into_iter()
        .map(|d| Case {
            name: d.name().to_string(),
            spheres: d.generate(4000, 7),
        })
        .collect()
}

fn bounds(spheres: &[Sphere]) -> (Vec3, Vec3) {
    if spheres.is_empty() {
        return (Vec3::ZERO, Vec3::ONE);
    }
    let mut lo = Vec3::splat(f32::INFINITY);
    let mut hi = Vec3::splat(f32::NEG_INFINITY);
    for s in spheres {
        lo = lo.min(s.center);
        hi = hi.max(s.center);
    }
    let pad = (hi - lo).max_element().max(1e-3) * 0.25;
    (lo - Vec3::splat(pad), hi + Vec3::splat(pad))
}

fn random_point(r: &mut Rng, lo: Vec3, hi: Vec3) -> Vec3 {
    lo + (hi - lo) * Vec3::new(r.uniform(), r.uniform(), r.uniform())
}

fn random_dir(r: &mut Rng) -> Vec3 {
    hashbeam::sampling::uniform_sphere(r.uniform2())
}

fn point_queries(spheres: &[Sphere], n: usize, seed: u64) -> Vec<Vec3> {
    let mut r = Rng::keyed(&[seed, 1]);
    let (lo, hi) = bounds(spheres);
    (0..n)
        .map(|i| match i % 4 {
            // near a sphere's surface or centre
            0 | 1 if !spheres.is_empty() => {
                let s = spheres[r.below(spheres.len() as u32) as usize];
                s.center + random_dir(&mut r) * s.radius * (r.uniform() * 1.2)
            }
            // exactly on a centre
            2 if !spheres.is_empty() => spheres[r.below(spheres.len() as u32) as usize].center,
            _ => random_point(&mut r, lo, hi),
        })
        .collect()
}

type SegQ = (Vec3, Vec3, f32, f32);

fn segment_queries(spheres: &[Sphere], n: usize, seed: u64) -> Vec<SegQ> {
    let mut r = Rng::keyed(&[seed, 2]);
    let (lo, hi) = bounds(spheres);
    let ext = (hi - lo).max_element();
    let axes = [Vec3::X, Vec3::Y, Vec3::Z, -Vec3::X, -Vec3::Y, -Vec3::Z];
    (0..n)
        .map(|i| {
            let o = random_point(&mut r, lo, hi);
            let len = ext * [0.02, 0.25, 1.5][i % 3];
            match i % 12 {
                // axis-parallel, unit direction
                0 | 1 => (o, axes[r.below(6) as usize], 0.0, len),
                // non-unit direction, from outside the bounds
                2 => {
                    let d = random_dir(&mut r);
                    (o - d * ext, d * 3.0, 0.0, (ext * 2.0 + len) / 3.0)
                }
                // tangent to a sphere
                3 if !spheres.is_empty() => {
                    let s = spheres[r.below(spheres.len() as u32) as usize];
                    let d = random_dir(&mut r);
                    let n = d.any_orthonormal_vector();
                    let p = s.center + n * s.radius;
                    (p - d * len * 0.5, d, 0.0, len)
                }
                // zero-length segment
                4 => (o, random_dir(&mut r), 0.3, 0.3),
                // reversed bounds: nothing
                5 => (o, random_dir(&mut r), 1.0, 0.5),
                // zero direction: the point o
                6 => (o, Vec3::ZERO, 0.0, 1.0),
                // unbounded ray and line
                7 => (o, random_dir(&mut r), 0.0, f32::INFINITY),
                8 => (o, random_dir(&mut r), f32::NEG_INFINITY, f32::INFINITY),
                // negative t range
                9 => (o, random_dir(&mut r), -len, 0.0),
                _ => (o, random_dir(&mut r) * (0.5 + r.uniform()), 0.0, len),
            }
        })
        .collect()
}

fn check(kind: IndexKind, case: &Case, opts: &BuildOptions, queries: usize) {
    let oracle = Index::build(IndexKind::Brute, &case.spheres, opts).unwrap();
    let idx = Index::build(kind, &case.spheres, opts)
        .unwrap_or_else(|e| panic!("{kind} on {}: build failed: {e}", case.name));
    for (qi, p) in point_queries(&case.spheres, queries, 3)
        .into_iter()
        .enumerate()
    {
        let want = oracle.covering_vec(p);
        let mut got = Vec::new();
        idx.covering(p, |i| got.push(i));
        let n = got.len();
        got.sort_unstable();
        got.dedup();
        assert_eq!(
            n,
            got.len(),
            "{kind} on {}: point query {qi} reported a sphere twice",
            case.name
        );
        assert_eq!(
            got, want,
            "{kind} on {}: point query {qi} at {p:?}",
            case.name
        );
    }
    for (qi, (o, d, t0, t1)) in segment_queries(&case.spheres, queries, 4)
        .into_iter()
        .enumerate()
    {
        let want = oracle.crossing_vec(o, d, t0, t1);
        let mut got = Vec::new();
        idx.crossing(o, d, t0, t1, |h| got.push(h));
        got.sort_by_key(|h| h.index);
        let before = got.len();
        got.dedup_by_key(|h| h.index);
        assert_eq!(
            before,
            got.len(),
            "{kind} on {}: segment {qi} reported a sphere twice",
            case.name
        );
        let gi: Vec<u32> = got.iter().map(|h| h.index).collect();
        let wi: Vec<u32> = want.iter().map(|h| h.index).collect();
        assert_eq!(
            gi, wi,
            "{kind} on {}: segment {qi} ({o:?} + t {d:?}, t in [{t0}, {t1}])",
            case.name
        );
        for (g, w) in got.iter().zip(&want) {
            assert!(
                close(g.t_proj, w.t_proj) && close(g.dist_sq, w.dist_sq),
                "{kind} on {}: segment {qi}: sphere {}: {g:?} vs {w:?}",
                case.name,
                g.index
            );
        }
    }
    // Non-finite queries report nothing.
    let nan = f32::NAN;
    let mut n = 0;
    idx.covering(Vec3::new(nan, 0.0, 0.0), |_| n += 1);
    idx.covering(Vec3::splat(f32::INFINITY), |_| n += 1);
    idx.crossing(Vec3::new(0.5, nan, 0.5), Vec3::X, 0.0, 1.0, |_| n += 1);
    idx.crossing(Vec3::splat(0.5), Vec3::new(nan, 1.0, 0.0), 0.0, 1.0, |_| {
        n += 1
    });
    idx.crossing(Vec3::splat(0.5), Vec3::X, nan, 1.0, |_| n += 1);
    idx.crossing(
        Vec3::splat(0.5),
        Vec3::new(f32::INFINITY, 0.0, 0.0),
        0.0,
        1.0,
        |_| n += 1,
    );
    assert_eq!(
        n, 0,
        "{kind} on {}: non-finite query reported hits",
        case.name
    );
}

fn option_sets() -> Vec<BuildOptions> {
    vec![
        BuildOptions::default(),
        BuildOptions {
            max_leaf: 1,
            max_depth: 12,
            table_load: 0.5,
            grid_cell_scale: 0.3,
            ..BuildOptions::default()
        },
        BuildOptions {
            max_leaf: 64,
            grid_cell_scale: 4.0,
            ..BuildOptions::default()
        },
    ]
}

fn check_all(kind: IndexKind) {
    for case in dataset_cases() {
        for opts in option_sets() {
            check(kind, &case, &opts, 1500);
        }
    }
    for case in degenerate_cases() {
        check(kind, &case, &BuildOptions::default(), 800);
    }
}

macro_rules! exact {
    ($name:ident, $kind:expr) => {
        #[test]
        fn $name() {
            check_all($kind);
        }
    };
}

exact!(exact_kdtree, IndexKind::Kdtree);
exact!(exact_grid, IndexKind::Grid);
exact!(exact_bvh, IndexKind::Bvh);
exact!(exact_hashtree, IndexKind::Hashtree);

/// Non-finite and negative sphere data is rejected with the first bad index, by every kind.
#[test]
fn bad_sphere_data_is_rejected() {
    for kind in IndexKind::ALL {
        let mut s = Dataset::Uniform.generate(100, 1);
        s[17].center.y = f32::NAN;
        s[40].radius = f32::INFINITY;
        let e = Index::build(kind, &s, &BuildOptions::default())
            .err()
            .unwrap();
        assert!(e.to_string().contains("17"), "{kind}: {e}");
        let mut s = Dataset::Uniform.generate(100, 1);
        s[3].radius = -1.0;
        let e = Index::build(kind, &s, &BuildOptions::default())
            .err()
            .unwrap();
        assert!(e.to_string().contains("sphere 3"), "{kind}: {e}");
    }
}

/// Same input, same structure and hit order, for 1 and 2 threads.
#[test]
fn hit_order_independent_of_threads() {
    let spheres = Dataset::Clustered.generate(50_000, 9);
    let pts = point_queries(&spheres, 300, 5);
    let segs = segment_queries(&spheres, 300, 6);
    for kind in IndexKind::ALL {
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let idx = Index::build(kind, &spheres, &BuildOptions::default()).unwrap();
                let mut out: Vec<u32> = Vec::new();
                for &p in &pts {
                    idx.covering(p, |i| out.push(i));
                }
                for &(o, d, a, b) in &segs {
                    idx.crossing(o, d, a, b, |h| out.push(h.index));
                }
                (out, idx.stats().bytes)
            })
        };
        assert_eq!(run(1), run(2), "{kind}: result depends on the thread count");
    }
}

mod props {
    use super::*;
    use proptest::prelude::*;

    fn sphere() -> impl Strategy<Value = Sphere> {
        (
            prop::array::uniform3(-1.0f32..1.0),
            prop_oneof![Just(0.0f32), 0.0f32..0.3, 0.0f32..3.0],
        )
            .prop_map(|(c, r)| Sphere::new(Vec3::from_array(c), r))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]
        #[test]
        fn random_sets_match_brute(
            spheres in prop::collection::vec(sphere(), 0..300),
            pts in prop::collection::vec(prop::array::uniform3(-1.5f32..1.5), 1..40),
            dirs in prop::collection::vec(prop::array::uniform3(-1.0f32..1.0), 1..40),
            leaf in 1usize..20,
        ) {
            let opts = BuildOptions { max_leaf: leaf, ..BuildOptions::default() };
            let oracle = Index::build(IndexKind::Brute, &spheres, &opts).unwrap();
            for kind in IndexKind::ALL {
                let idx = Index::build(kind, &spheres, &opts).unwrap();
                for p in &pts {
                    let p = Vec3::from_array(*p);
                    prop_assert_eq!(idx.covering_vec(p), oracle.covering_vec(p), "{} point {:?}", kind, p);
                }
                for (p, d) in pts.iter().zip(&dirs) {
                    let (o, d) = (Vec3::from_array(*p), Vec3::from_array(*d));
                    let a: Vec<u32> = idx.crossing_vec(o, d, 0.0, 2.0).iter().map(|h| h.index).collect();
                    let b: Vec<u32> = oracle.crossing_vec(o, d, 0.0, 2.0).iter().map(|h| h.index).collect();
                    prop_assert_eq!(a, b, "{} segment {:?} {:?}", kind, o, d);
                }
            }
        }
    }
}

// ------------------------------------------------------------------------------------
// Extreme sphere sets (issue 13, class 5): every structure is exact on what it accepts,
// or refuses the set with an error naming the value and the supported range.

fn extreme_cases() -> Vec<Case> {
    let mut r = Rng::keyed(&[13, 5]);
    let mut cases = Vec::new();
    let mut u = move || r.uniform();
    let mut push = |name: &str, spheres: Vec<Sphere>| {
        cases.push(Case {
            name: name.to_string(),
            spheres,
        })
    };
    let v = |u: &mut dyn FnMut() -> f32, a: f32, b: f32| {
        Vec3::new(a + (b - a) * u(), a + (b - a) * u(), a + (b - a) * u())
    };
    push(
        "near-f32-max",
        (0..300)
            .map(|i| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                Sphere::new(v(&mut u, 3.0e38, 3.4e38) * s, 1e36 + 1e37 * u())
            })
            .collect(),
    );
    push(
        "radii-1e30-and-1e-38",
        (0..600)
            .map(|i| Sphere::new(v(&mut u, 0.0, 1.0), if i % 2 == 0 { 1e30 } else { 1e-38 }))
            .collect(),
    );
    push(
        "denormal",
        (0..600)
            .map(|_| Sphere::new(v(&mut u, -1e-39, 1e-39), 1e-41 + 1e-40 * u()))
            .collect(),
    );
    push(
        "far-out-centres",
        (0..600)
            .map(|_| Sphere::new(v(&mut u, 1e30, 1e30 + 1e25), 1e23 * u()))
            .collect(),
    );
    push(
        "all-radius-0",
        (0..600)
            .map(|_| {
                let q = |x: f32| (x * 4.0).floor() / 4.0;
                Sphere::new(Vec3::new(q(u()), q(u()), q(u())), 0.0)
            })
            .collect(),
    );
    push(
        "huge-and-tiny-radii",
        (0..600)
            .map(|i| {
                Sphere::new(
                    v(&mut u, -1.0, 1.0),
                    [3e38, 1e-30, 0.1, 0.0][i % 4] * (0.5 + 0.6 * u()),
                )
            })
            .collect(),
    );
    // the edges of the supported range [1e-18, 1e18]
    push(
        "range-edge-far",
        (0..600)
            .map(|i| {
                let s = if i % 2 == 0 { 1.0 } else { -1.0 };
                Sphere::new(
                    v(&mut u, 0.5e18, 1e18) * s,
                    [
                        1e18 * (0.5 + 0.5 * u()),
                        1e-18 * (1.0 + u()),
                        1e12 * u(),
                        0.0,
                    ][i % 4],
                )
            })
            .collect(),
    );
    push(
        "range-edge-tiny",
        (0..600)
            .map(|i| {
                Sphere::new(
                    v(&mut u, 1e-18, 1e-16),
                    [1e-18, 1e-17, 0.0, 1e-16][i % 4] * (1.0 + u()),
                )
            })
            .collect(),
    );
    push(
        "range-edge-mixed",
        (0..600)
            .map(|i| {
                Sphere::new(
                    v(&mut u, -1.0, 1.0) * [1.0, 1e6, 1e17][i % 3],
                    [1e18 * (0.5 + 0.5 * u()), 1e-18 * (1.0 + u()), 0.5, 0.0, 1e9][i % 5],
                )
            })
            .collect(),
    );
    push(
        "1e6-equal-centres",
        (0..1_000_000)
            .map(|i| Sphere::new(Vec3::new(0.25, -0.5, 0.75), 0.1 + 0.01 * (i % 3) as f32))
            .collect(),
    );
    cases
}

/// Queries that stay finite on extreme sets: centres, points near them at the scale of
/// their radii, midpoints of two centres (halves first, no overflow); segments between
/// two centres (direction `c_j / 2 - c_i / 2`), through a centre, tangent to a ball.
fn extreme_queries(spheres: &[Sphere], n: usize, seed: u64) -> (Vec<Vec3>, Vec<SegQ>) {
    let mut r = Rng::keyed(&[seed, 9]);
    let pick = |r: &mut Rng| spheres[r.below(spheres.len() as u32) as usize];
    let mut points = Vec::new();
    let mut segs = Vec::new();
    for i in 0..n {
        let (a, b) = (pick(&mut r), pick(&mut r));
        let d = random_dir(&mut r);
        points.push(match i % 4 {
            0 => a.center,
            1 => a.center + d * (a.radius * (r.uniform() * 1.2)),
            2 => a.center * 0.5 + b.center * 0.5,
            _ => a.center + d * (a.radius * (1.0 + 1e-6 * (r.uniform() - 0.5))),
        });
        let half = b.center * 0.5 - a.center * 0.5;
        segs.push(match i % 5 {
            0 => (a.center, half, 0.0, 2.0),
            1 => (a.center, half, -1.0, 3.0),
            2 => (a.center - d * a.radius, d, 0.0, 2.0 * a.radius),
            3 => {
                let nrm = d.any_orthonormal_vector();
                (
                    a.center + nrm * a.radius - d * a.radius,
                    d,
                    0.0,
                    2.0 * a.radius,
                )
            }
            _ => (
                a.center * 0.5 + b.center * 0.5,
                d,
                f32::NEG_INFINITY,
                f32::INFINITY,
            ),
        });
    }
    (points, segs)
}

fn check_extreme(kind: IndexKind, case: &Case, queries: usize) -> Result<(), String> {
    let opts = BuildOptions::tuned(kind);
    let oracle = match Index::build(IndexKind::Brute, &case.spheres, &opts) {
        Ok(o) => o,
        Err(e) => {
            // refused by the shared validation: every kind refuses the same set
            assert!(Index::build(kind, &case.spheres, &opts).is_err());
            let msg = e.to_string();
            assert!(
                msg.contains("supported range") && msg.contains("sphere"),
                "{}: refusal without value and range: {msg}",
                case.name
            );
            println!("{kind} on {}: refused: {msg}", case.name);
            return Ok(());
        }
    };
    let idx = match Index::build(kind, &case.spheres, &opts) {
        Ok(i) => i,
        Err(e) => {
            // a refusal must say which value and what range
            let msg = e.to_string();
            assert!(
                msg.contains("supported") && msg.contains("sphere"),
                "{kind} on {}: refusal without value and range: {msg}",
                case.name
            );
            println!("{kind} on {}: refused: {msg}", case.name);
            return Ok(());
        }
    };
    let (points, segs) = extreme_queries(&case.spheres, queries, 21);
    let mut bad = 0;
    let mut first = String::new();
    for (qi, p) in points.iter().enumerate() {
        let want = oracle.covering_vec(*p);
        let mut got = Vec::new();
        idx.covering(*p, |i| got.push(i));
        got.sort_unstable();
        if got != want {
            bad += 1;
            if first.is_empty() {
                first = format!("point {qi} {p:?}: {} vs {} hits", got.len(), want.len());
            }
        }
    }
    for (qi, &(o, d, t0, t1)) in segs.iter().enumerate() {
        let want = oracle.crossing_vec(o, d, t0, t1);
        let mut got = Vec::new();
        idx.crossing(o, d, t0, t1, |h| got.push(h));
        got.sort_by_key(|h| h.index);
        let gi: Vec<u32> = got.iter().map(|h| h.index).collect();
        let wi: Vec<u32> = want.iter().map(|h| h.index).collect();
        if gi != wi {
            bad += 1;
            if first.is_empty() {
                first = format!(
                    "segment {qi} ({o:?} + t {d:?}, [{t0}, {t1}]): {} vs {} hits",
                    gi.len(),
                    wi.len()
                );
            }
        }
    }
    if bad > 0 {
        return Err(format!(
            "{kind} on {}: {bad} wrong queries, first {first}",
            case.name
        ));
    }
    Ok(())
}

#[test]
fn extreme_sets_exact_or_refused() {
    let mut failures = Vec::new();
    for case in extreme_cases() {
        let q = if case.spheres.len() > 100_000 {
            40
        } else {
            400
        };
        for kind in [
            IndexKind::Kdtree,
            IndexKind::Grid,
            IndexKind::Bvh,
            IndexKind::Hashtree,
        ] {
            if let Err(e) = check_extreme(kind, &case, q) {
                failures.push(e);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
