//! Query streams of the benchmarks: deterministic, exact counts, shuffled = a
//! permutation of coherent, segments inside the data's bounds with the stated lengths,
//! coherent order really coherent, and no hang or panic on degenerate sets.

use hashbeam::bench::streams::{QueryStreams, SegmentLength, morton};
use hashbeam::datasets::Dataset;
use hashbeam::index::Sphere;
use hashbeam::math::{Aabb, Vec3};

fn sorted_points(v: &[Vec3]) -> Vec<[u32; 3]> {
    let mut k: Vec<[u32; 3]> = v.iter().map(|p| p.to_array().map(f32::to_bits)).collect();
    k.sort_unstable();
    k
}

#[test]
fn deterministic_and_seeded() {
    let s = Dataset::Clustered.generate(5000, 2);
    let a = QueryStreams::generate(&s, 3000, 7);
    let b = QueryStreams::generate(&s, 3000, 7);
    assert_eq!(a, b);
    let c = QueryStreams::generate(&s, 3000, 8);
    assert_ne!(a.points.coherent, c.points.coherent);
    assert_ne!(a.segments[0].coherent, c.segments[0].coherent);
}

#[test]
fn counts_permutations_and_lengths() {
    for d in Dataset::ALL {
        let s = d.generate(8000, 1);
        let q = QueryStreams::generate(&s, 2500, 3);
        assert_eq!(q.points.len(), 2500, "{d}");
        assert_eq!(
            sorted_points(&q.points.coherent),
            sorted_points(&q.points.shuffled),
            "{d}: shuffled points are not a permutation"
        );
        assert_ne!(q.points.coherent, q.points.shuffled);
        let bounds = s.iter().fold(Aabb::EMPTY, |b, x| b.union(&x.bounds()));
        let pad = 1e-3 * bounds.extent().length();
        for len in SegmentLength::ALL {
            let st = q.segments(len);
            assert_eq!(st.len(), 2500);
            let key = |v: &[hashbeam::bench::SegmentQuery]| {
                let mut k: Vec<[u32; 4]> = v
                    .iter()
                    .map(|x| {
                        [
                            x.dir.x.to_bits(),
                            x.dir.y.to_bits(),
                            x.t_min.to_bits(),
                            x.t_max.to_bits(),
                        ]
                    })
                    .collect();
                k.sort_unstable();
                k
            };
            assert_eq!(key(&st.coherent), key(&st.shuffled), "{d} {len:?}");
            let target = q.info.lengths[len as usize];
            for x in &st.coherent {
                assert!((x.dir.length() - 1.0).abs() < 1e-5);
                assert!(x.t_min <= x.t_max && x.t_min >= 0.0);
                if len != SegmentLength::Whole {
                    assert!(x.length() <= target * 1.0001, "{d} {len:?}: {}", x.length());
                }
                for t in [x.t_min, x.t_max] {
                    let p = x.origin + x.dir * t;
                    assert!(
                        bounds.dist_sq(p) <= pad * pad,
                        "{d} {len:?}: end {p} outside"
                    );
                }
            }
        }
        // lengths ordered as named
        let m = q.info.mean_lengths;
        assert!(m[0] < m[1] && m[1] < m[2], "{d}: {m:?}");
    }
}

#[test]
fn points_are_photon_like() {
    // on the plane the points stay on the plane (surface points)
    let s = Dataset::Plane.generate(6000, 4);
    let q = QueryStreams::generate(&s, 2000, 1);
    assert_eq!(q.info.flat_axes, vec![2]);
    assert!(q.points.coherent.iter().all(|p| p.z == 0.5));
    // elsewhere they lie near stored photons: most inside some sphere
    let s = Dataset::Uniform.generate(6000, 4);
    let q = QueryStreams::generate(&s, 2000, 1);
    let inside = q
        .points
        .coherent
        .iter()
        .filter(|p| s.iter().any(|x| (**p - x.center).length() <= x.radius))
        .count();
    assert!(
        inside > 1900,
        "only {inside} of 2000 points inside a sphere"
    );
}

#[test]
fn coherent_order_is_coherent() {
    let s = Dataset::Uniform.generate(20_000, 1);
    let q = QueryStreams::generate(&s, 4000, 1);
    let b = Aabb::from_corners(
        Vec3::from_array(q.info.bounds_min),
        Vec3::from_array(q.info.bounds_max),
    );
    // points: Morton order
    let codes: Vec<u64> = q.points.coherent.iter().map(|p| morton(*p, &b)).collect();
    assert!(codes.windows(2).all(|w| w[0] <= w[1]));
    // segments: consecutive rays are far closer in tile order than shuffled
    let step = |v: &[hashbeam::bench::SegmentQuery]| -> f32 {
        v.windows(2)
            .map(|w| (w[0].dir - w[1].dir).length())
            .sum::<f32>()
            / v.len() as f32
    };
    let st = q.segments(SegmentLength::Quarter);
    let (c, sh) = (step(&st.coherent), step(&st.shuffled));
    assert!(c * 5.0 < sh, "tile order step {c} vs shuffled {sh}");
}

#[test]
fn degenerate_sets() {
    for s in [
        vec![],
        vec![Sphere::new(Vec3::splat(0.3), 0.0)],
        (0..100)
            .map(|i| Sphere::new(Vec3::new(i as f32, 0.0, 0.0), 0.0))
            .collect(),
    ] {
        let q = QueryStreams::generate(&s, 500, 1);
        assert_eq!(q.points.len(), 500);
        for len in SegmentLength::ALL {
            assert_eq!(q.segments(len).len(), 500);
            assert!(q.segments(len).coherent.iter().all(|x| x.t_min <= x.t_max));
        }
    }
    let q = QueryStreams::generate(&Dataset::Uniform.generate(100, 1), 0, 1);
    assert!(q.points.is_empty() && q.segments(SegmentLength::Whole).is_empty());
}
