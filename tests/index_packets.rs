//! Packet segment queries ([`SphereIndex::crossing_packet`]) against the brute-force
//! oracle, ray by ray: for every structure and every packet, the hits reported for lane
//! `k` must be exactly (same indices, bit-identical `t_proj` and `dist_sq`) the hits of the
//! brute-force `crossing` on ray `k`, each once. The kd-tree and the default
//! implementation must also keep the single query's order per ray; the hashtree's and
//! the kd-tree's 8-wide and scalar paths must report the same sequence.
//!
//! Sets: the five datasets and degenerate sets (empty, one sphere, equal centres, plane,
//! line, radii over nine orders of magnitude, zero radii). Packets: coherent camera
//! packets (8 neighbouring pixels of a tile), incoherent packets (random origins and
//! directions), and degenerate ones (one ray, none, more than 8 rays, NaN, zero length,
//! `t_min > t_max`, zero direction, infinite bounds, origins 1e2 to 1e5 scene sizes away,
//! mixed directions).

use hashbeam::datasets::Dataset;
use hashbeam::index::{
    BuildOptions, CrossingHit, HashTree, Index, IndexKind, KdTree, NoCount, PacketRay, QueryCounts,
    Sphere, SphereIndex,
};
use hashbeam::math::Vec3;
use hashbeam::sampling::{Rng, uniform_sphere};

fn sets() -> Vec<(String, Vec<Sphere>)> {
    let mut out: Vec<(String, Vec<Sphere>)> = [
        Dataset::Uniform,
        Dataset::Clustered,
        Dataset::Beam,
        Dataset::Plane,
        Dataset::Filament,
    ]
    .into_iter()
    .map(|d| (format!("{d:?}"), d.generate(20_000, 3)))
    .collect();
    let mut r = Rng::keyed(&[31]);
    out.push(("empty".into(), vec![]));
    out.push((
        "one".into(),
        vec![Sphere::new(Vec3::new(0.2, 0.3, 0.4), 0.1)],
    ));
    out.push((
        "equal-centres".into(),
        (0..600)
            .map(|i| Sphere::new(Vec3::splat(0.5), 0.01 + 0.001 * (i % 7) as f32))
            .collect(),
    ));
    out.push((
        "plane".into(),
        (0..1500)
            .map(|_| {
                Sphere::new(
                    Vec3::new(r.uniform(), r.uniform(), 0.25),
                    0.03 * r.uniform(),
                )
            })
            .collect(),
    ));
    out.push((
        "line".into(),
        (0..1500)
            .map(|_| Sphere::new(Vec3::new(r.uniform(), 0.5, 0.5), 0.02 * r.uniform()))
            .collect(),
    ));
    out.push((
        "radii-1e-6-to-1e3".into(),
        (0..1500)
            .map(|_| {
                let e = -6.0 + 9.0 * r.uniform();
                Sphere::new(
                    Vec3::new(r.uniform(), r.uniform(), r.uniform()),
                    10f32.powf(e),
                )
            })
            .collect(),
    ));
    out.push((
        "zero-radii".into(),
        (0..1500)
            .map(|i| {
                let c = Vec3::new(r.uniform(), r.uniform(), r.uniform());
                Sphere::new(c, if i % 2 == 0 { 0.0 } else { 0.05 })
            })
            .collect(),
    ));
    out
}

/// Coherent packets: 8 neighbouring pixels (a 4 x 2 patch of a tile) of a pinhole camera
/// outside the unit cube, segments of a random length along each ray.
fn camera_packets(r: &mut Rng, n: usize) -> Vec<Vec<PacketRay>> {
    let eye = Vec3::new(0.5, 0.5, -2.0);
    let res = 256.0f32;
    (0..n)
        .map(|_| {
            let (px, py) = (
                (r.uniform() * (res - 4.0)).floor(),
                (r.uniform() * (res - 2.0)).floor(),
            );
            let len = [0.02f32, 0.5, 10.0][(r.uniform() * 3.0) as usize % 3];
            let t0 = 1.5 + r.uniform() * 1.5;
            (0..8)
                .map(|k| {
                    let x = (px + (k % 4) as f32 + 0.5) / res - 0.5;
                    let y = (py + (k / 4) as f32 + 0.5) / res - 0.5;
                    let d = Vec3::new(x, y, 1.0).normalize();
                    PacketRay::new(eye, d, t0, t0 + len)
                })
                .collect()
        })
        .collect()
}

/// Incoherent and degenerate packets.
fn odd_packets(r: &mut Rng) -> Vec<Vec<PacketRay>> {
    let mut out = Vec::new();
    let random = |r: &mut Rng| {
        let o = Vec3::new(
            r.uniform() * 1.4 - 0.2,
            r.uniform() * 1.4 - 0.2,
            r.uniform() * 1.4 - 0.2,
        );
        PacketRay::new(o, uniform_sphere(r.uniform2()), 0.0, r.uniform() * 0.8)
    };
    for _ in 0..60 {
        out.push((0..8).map(|_| random(r)).collect());
    }
    out.push(vec![]);
    out.push(vec![random(r)]);
    out.push((0..13).map(|_| random(r)).collect());
    let base = random(r);
    let nan = f32::NAN;
    let inf = f32::INFINITY;
    let c = Vec3::splat(0.5);
    out.push(vec![
        base,
        PacketRay::new(Vec3::new(nan, 0.5, 0.5), Vec3::X, 0.0, 1.0),
        PacketRay::new(c, Vec3::new(0.0, nan, 1.0), 0.0, 1.0),
        PacketRay::new(c, Vec3::X, nan, 1.0),
        PacketRay::new(c, Vec3::X, 0.3, 0.3),
        PacketRay::new(c, Vec3::X, 0.5, 0.2),
        PacketRay::new(c, Vec3::ZERO, -inf, inf),
        PacketRay::new(c, Vec3::Y, -inf, inf),
    ]);
    out.push(vec![
        PacketRay::new(Vec3::new(-0.5, 0.5, 0.5), Vec3::X, 0.0, inf),
        PacketRay::new(Vec3::new(inf, 0.5, 0.5), Vec3::X, 0.0, 1.0),
        PacketRay::new(c, Vec3::new(1.0, 1.0, 0.0), -1.0, 1.0),
        PacketRay::new(c, Vec3::new(0.0, 0.0, -3.0), 0.0, 0.2),
        PacketRay::new(c, Vec3::new(1e-30, 1.0, 0.0), -2.0, 2.0),
    ]);
    // far origins: the kd-tree's padded slabs and the hashtree's scan, mixed with near
    let far: Vec<PacketRay> = (0..8)
        .map(|i| {
            let target = Vec3::new(r.uniform(), r.uniform(), r.uniform());
            let d = uniform_sphere(r.uniform2());
            let dist = [0.0f32, 1e2, 1e3, 1e5][i % 4];
            PacketRay::new(target - d * dist, d, 0.0, 2.0 * dist + 0.5)
        })
        .collect();
    out.push(far);
    out
}

fn brute_lane(bf: &Index, r: &PacketRay) -> Vec<CrossingHit> {
    bf.crossing_vec(r.origin, r.dir, r.t_min, r.t_max)
}

fn bits(h: &[CrossingHit]) -> Vec<(u32, u32, u32)> {
    h.iter()
        .map(|h| (h.index, h.t_proj.to_bits(), h.dist_sq.to_bits()))
        .collect()
}

#[test]
fn packets_match_brute_force_per_ray() {
    let mut r = Rng::keyed(&[2026, 12, 17]);
    for (name, spheres) in sets() {
        let bf = Index::build(IndexKind::Brute, &spheres, &BuildOptions::default()).unwrap();
        let mut packets = camera_packets(&mut r, 150);
        packets.extend(odd_packets(&mut r));
        for kind in IndexKind::ALL {
            let ix = Index::build(kind, &spheres, &BuildOptions::tuned(kind)).unwrap();
            for (pi, p) in packets.iter().enumerate() {
                let mut got: Vec<Vec<CrossingHit>> = vec![Vec::new(); p.len()];
                let mut counts = QueryCounts::default();
                ix.crossing_packet_counted(p, &mut counts, |lane, h| got[lane].push(h));
                let mut total = 0;
                for (k, ray) in p.iter().enumerate() {
                    // the single query's order, for the structures that keep it
                    if kind != IndexKind::Hashtree {
                        let mut single = Vec::new();
                        ix.crossing(ray.origin, ray.dir, ray.t_min, ray.t_max, |h| {
                            single.push(h)
                        });
                        assert_eq!(
                            bits(&got[k]),
                            bits(&single),
                            "{name} {kind} packet {pi} lane {k}: order"
                        );
                    }
                    let mut g = got[k].clone();
                    g.sort_unstable_by_key(|h| h.index);
                    let want = brute_lane(&bf, ray);
                    assert_eq!(bits(&g), bits(&want), "{name} {kind} packet {pi} lane {k}");
                    total += want.len() as u64;
                }
                assert_eq!(counts.hits, total, "{name} {kind} packet {pi}: hit counter");
            }
        }
    }
}

#[test]
fn simd_and_scalar_packets_agree() {
    let mut r = Rng::keyed(&[99]);
    for d in [Dataset::Clustered, Dataset::Uniform] {
        let s = d.generate(30_000, 5);
        let kd = KdTree::build(&s, &BuildOptions::tuned(IndexKind::Kdtree)).unwrap();
        let ht = HashTree::build(&s, &BuildOptions::tuned(IndexKind::Hashtree)).unwrap();
        let mut packets = camera_packets(&mut r, 200);
        packets.extend(odd_packets(&mut r));
        for p in &packets {
            let (mut a, mut b) = (Vec::new(), Vec::new());
            kd.crossing_packet_with::<true, _, _>(p, &mut NoCount, |k, h| a.push((k, h)));
            kd.crossing_packet_with::<false, _, _>(p, &mut NoCount, |k, h| b.push((k, h)));
            assert_eq!(a, b, "{d:?} kdtree");
            let (mut a, mut b) = (Vec::new(), Vec::new());
            ht.crossing_packet_with::<true, _, _>(p, &mut NoCount, |k, h| a.push((k, h)));
            ht.crossing_packet_with::<false, _, _>(p, &mut NoCount, |k, h| b.push((k, h)));
            assert_eq!(a, b, "{d:?} hashtree");
            // deterministic: a second call reports the same sequence
            let mut c = Vec::new();
            ht.crossing_packet(p, |k, h| c.push((k, h)));
            assert_eq!(a, c, "{d:?} hashtree repeat");
        }
    }
}
