//! The beam radiance estimate's 8-lane batches (`beam_estimate`, issues 11 and 14)
//! against the canonical scalar pieces they stand for: `Phase::eval8` is bit-identical
//! to `Phase::eval`, `Transmittance::eval8` is identical to `eval` for recorded tracks and
//! within 4 ulps for homogeneous media (a vectorised `exp`), and the whole sum agrees with
//! the scalar loop `sum += power * track.eval(t) * (beam_weight * phase.eval)` within the
//! rounding bound of the two summation orders plus the `exp`'s ulps.

use hashbeam::index::{BuildOptions, CrossingHit, IndexKind};
use hashbeam::integrator::boundary::BeamCuts;
use hashbeam::integrator::photon::estimate::{beam_estimate, beam_weight};
use hashbeam::integrator::photon::{Kernel, MapKey, MapKind, Photon, PhotonMap, RadiusMode};
use hashbeam::math::{Ray, Vec3};
use hashbeam::medium::{Medium, Phase, Transmittance};
use hashbeam::sampling::Rng;
use hashbeam::spectrum::Rgb;
use std::sync::atomic::AtomicBool;
use wide::f32x8;

/// A uniformly distributed unit vector.
fn unit(rng: &mut Rng) -> Vec3 {
    let z = 1.0 - 2.0 * rng.uniform();
    let phi = std::f32::consts::TAU * rng.uniform();
    let s = (1.0 - z * z).max(0.0).sqrt();
    Vec3::new(s * phi.cos(), s * phi.sin(), z)
}

/// The distance in units in the last place between two finite non-negative floats.
fn ulps(a: f32, b: f32) -> u32 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
}

fn lanes(v: [Vec3; 8]) -> [f32x8; 3] {
    [
        f32x8::new(v.map(|d| d.x)),
        f32x8::new(v.map(|d| d.y)),
        f32x8::new(v.map(|d| d.z)),
    ]
}

#[test]
fn phase_lanes_are_bit_identical_to_eval() {
    let mut rng = Rng::keyed(&[11, 1]);
    let phases = [-0.95f32, -0.5, -1e-4, 0.0, 1e-4, 0.2, 0.5, 0.9, 0.999]
        .map(|g| Phase::henyey_greenstein(g).unwrap());
    for phase in phases.iter().copied().chain([Phase::Isotropic]) {
        for _ in 0..2000 {
            let wo = unit(&mut rng);
            let mut wi = [Vec3::ZERO; 8];
            for (k, w) in wi.iter_mut().enumerate() {
                // some lanes exactly forward and backward (mu = +-1, the clamp's ends)
                *w = match k {
                    0 => -wo,
                    1 => wo,
                    _ => unit(&mut rng),
                };
            }
            let got = phase.eval8(wo, lanes(wi)).to_array();
            for k in 0..8 {
                let want = phase.eval(wo, wi[k]);
                assert_eq!(
                    got[k].to_bits(),
                    want.to_bits(),
                    "{phase:?} lane {k}: {} vs {want}",
                    got[k]
                );
            }
        }
    }
}

#[test]
fn homogeneous_transmittance_lanes_within_4_ulps() {
    let mut rng = Rng::keyed(&[11, 2]);
    let ray = Ray::new(Vec3::ZERO, Vec3::X);
    // grey and coloured media (one channel clear), optical depths up to 80 over the track
    let media = [
        (Rgb::splat(0.01), Rgb::splat(0.2), 40.0),
        (Rgb::new(0.5, 0.0, 0.1), Rgb::new(1.5, 0.0, 3.0), 20.0),
        (Rgb::splat(0.0015), Rgb::splat(0.08), 1000.0),
    ];
    let mut worst = 0;
    for (sa, ss, t_max) in media {
        let m = Medium::homogeneous(sa, ss, Phase::Isotropic).unwrap();
        let mut track = Transmittance::new();
        m.transmittance_track(&ray, t_max, &mut rng, &mut track);
        for _ in 0..20_000 {
            // a few lanes past the ends: clamped like eval
            let t = [0; 8].map(|_| (1.2 * rng.uniform() - 0.1) * t_max);
            let got = track.eval8(f32x8::new(t));
            for (k, &t) in t.iter().enumerate() {
                let want = track.eval(t);
                for (c, w) in [want.r, want.g, want.b].into_iter().enumerate() {
                    let g = got[c].to_array()[k];
                    if w == 1.0 && sa[c] + ss[c] == 0.0 {
                        assert_eq!(g, 1.0, "a clear channel is exactly 1");
                    }
                    let u = ulps(g, w);
                    worst = worst.max(u);
                    assert!(u <= 4, "t {t} channel {c}: {g} vs {w}, {u} ulps");
                }
            }
        }
    }
    eprintln!("homogeneous eval8: worst {worst} ulps");
}

#[test]
fn recorded_transmittance_lanes_are_identical() {
    let mut rng = Rng::keyed(&[11, 3]);
    let mut steps = Vec::new();
    let (mut t, mut tr) = (0.0f32, Rgb::WHITE);
    for _ in 0..40 {
        t += rng.uniform() * 0.3;
        tr = tr * Rgb::new(rng.uniform(), rng.uniform(), rng.uniform()) * 1.5;
        steps.push((t, tr));
    }
    let track = Transmittance::from_steps(steps.clone(), t + 0.5);
    for _ in 0..5000 {
        // t exactly on steps too (eval's strict `t_i < t`)
        let t8 = [0; 8].map(|_| {
            if rng.uniform() < 0.2 {
                steps[rng.below(steps.len() as u32) as usize].0
            } else {
                (rng.uniform() * 1.2 - 0.1) * (t + 0.5)
            }
        });
        let got = track.eval8(f32x8::new(t8));
        for (k, &t) in t8.iter().enumerate() {
            let w = track.eval(t);
            let g = Rgb::new(
                got[0].to_array()[k],
                got[1].to_array()[k],
                got[2].to_array()[k],
            );
            assert_eq!(g, w, "t {t}");
        }
    }
}

/// A volume map of `n` photons in the unit cube, fixed radius `r`, brute-force index.
fn map(n: usize, r: f32, rng: &mut Rng) -> PhotonMap {
    let key = MapKey {
        kind: MapKind::Volume,
        owner: 0,
    };
    let photons: Vec<Photon> = (0..n)
        .map(|_| Photon {
            p: Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()),
            dir: unit(rng),
            power: Rgb::new(rng.uniform(), rng.uniform(), rng.uniform()) * 1e-3,
            normal: Vec3::ZERO,
            key,
        })
        .collect();
    let stop = AtomicBool::new(false);
    PhotonMap::build(
        key,
        &photons,
        RadiusMode::Fixed(r),
        1.0,
        IndexKind::Brute,
        &BuildOptions::default(),
        &[],
        &stop,
    )
    .unwrap()
}

/// The hits of the line `o + t d` among `map`'s spheres, reached or nearly (some just
/// outside their radius, whose kernel weight is 0), in a shuffled order.
fn hits(map: &PhotonMap, o: Vec3, d: Vec3, rng: &mut Rng) -> Vec<CrossingHit> {
    let mut out = Vec::new();
    for (i, &x) in map.position.iter().enumerate() {
        let t_proj = (x - o).dot(d);
        let dist_sq = (x - (o + d * t_proj)).length_squared();
        if dist_sq <= 1.1 * map.radius_sq[i] {
            out.push(CrossingHit {
                index: i as u32,
                t_proj,
                dist_sq,
            });
        }
    }
    for k in (1..out.len()).rev() {
        out.swap(k, rng.below(k as u32 + 1) as usize);
    }
    out
}

/// The scalar oracle: the loop `beam_estimate` batches, and the sum of the terms' sizes.
#[allow(clippy::too_many_arguments)]
fn scalar(
    map: &PhotonMap,
    kernel: Kernel,
    phase: Phase,
    d: Vec3,
    len: f32,
    cuts: &BeamCuts,
    hits: &[CrossingHit],
    track: &Transmittance,
) -> (Rgb, Rgb, usize) {
    let (mut sum, mut abs, mut n) = (Rgb::BLACK, Rgb::BLACK, 0);
    for h in hits {
        let w = beam_weight(map, kernel, h, len, cuts);
        if w == 0.0 {
            continue;
        }
        let i = h.index as usize;
        let term = map.power[i] * track.eval(h.t_proj) * (w * phase.eval(-d, -map.dir[i]));
        sum += term;
        abs += term.map(f32::abs);
        n += 1;
    }
    (sum, abs, n)
}

#[test]
fn beam_estimate_matches_the_scalar_sum() {
    let mut rng = Rng::keyed(&[11, 4]);
    let map = map(4000, 0.06, &mut rng);
    let phases = [Phase::Isotropic, Phase::henyey_greenstein(0.7).unwrap()];
    let mut grid_steps = Vec::new();
    let mut tr = Rgb::WHITE;
    for k in 0..30 {
        tr *= Rgb::new(0.9, 0.8, 0.95);
        grid_steps.push((0.06 * k as f32, tr));
    }
    let (mut cases, mut hits_seen, mut worst) = (0, 0, 0.0f64);
    for case in 0..300 {
        let o = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * 0.2 - Vec3::splat(0.1);
        let d = (Vec3::splat(0.5) + unit(&mut rng) * 0.3 - o).normalize();
        let len = 0.3 + 1.4 * rng.uniform();
        // tilted planes at both ends (renormalised kernels, photons beyond a cut) or none
        let cuts = if case % 3 == 0 {
            BeamCuts::NONE
        } else {
            let tilt = |rng: &mut Rng| (d + unit(rng) * 0.6).normalize();
            let (n0, n1) = (tilt(&mut rng), tilt(&mut rng));
            BeamCuts::new(o, d, Some((o, n0)), Some((o + d * len, n1)))
        };
        let track = match case % 4 {
            0 => Transmittance::from_steps(grid_steps.clone(), len),
            k => {
                let sigma = [Rgb::splat(0.7), Rgb::new(0.2, 1.0, 0.0), Rgb::splat(3.0)][k - 1];
                let m = Medium::homogeneous(Rgb::BLACK, sigma, Phase::Isotropic).unwrap();
                let mut t = Transmittance::new();
                m.transmittance_track(&Ray::new(o, d), len, &mut rng, &mut t);
                t
            }
        };
        let kernel = [Kernel::Biweight, Kernel::Constant][case % 2];
        let phase = phases[(case / 2) % 2];
        let hits = hits(&map, o, d, &mut rng);
        let got = beam_estimate(&map, kernel, phase, d, len, &cuts, &hits, &track);
        let (want, abs, n) = scalar(&map, kernel, phase, d, len, &cuts, &hits, &track);
        // rounding bound: the scalar loop's recursive sum (n - 1 additions), the lanes'
        // sums (n / 8) and their reduction (3), each at most eps of the sum of |terms|,
        // plus 4 ulps of the exp per term (homogeneous tracks; 0 for recorded ones)
        let ulps_exp = if case % 4 == 0 { 0 } else { 4 };
        let bound = (n + n / 8 + 3 + ulps_exp + 1) as f64 * f32::EPSILON as f64;
        for c in 0..3 {
            let (g, w, a) = (got[c] as f64, want[c] as f64, abs[c] as f64);
            assert!(
                (g - w).abs() <= bound * a,
                "case {case} channel {c}: {g} vs {w} (n {n})"
            );
            if a > 0.0 {
                worst = worst.max((g - w).abs() / (a * f32::EPSILON as f64));
            }
        }
        if n > 0 {
            cases += 1;
        }
        hits_seen += n;
    }
    assert!(
        cases > 250 && hits_seen > 10_000,
        "{cases} cases, {hits_seen} hits"
    );
    eprintln!(
        "beam_estimate: {cases} cases, {hits_seen} weighted hits, worst {worst:.2} eps x sum |terms|"
    );
}
