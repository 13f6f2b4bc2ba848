//! The density estimates' boundary bias (issue 15, item 1) and its correction
//! (`hashbeam::integrator::boundary`, `PhotonOptions::boundary_correction`).
//!
//! * `oblique_slab_single_scatter`: the beam estimate through a slab seen at 60 degrees
//!   from its normal, against the closed-form single-scattered radiance, corrected and
//!   uncorrected, each also against its exact mean at the finite radius (quadrature).
//! * `grazing_slab_single_scatter`: the same slab seen along rays parallel to its floor,
//!   close to it (the beam's side cuts), against the exact means at the radius.
//! * `reverse_grazing_slab_single_scatter`: the reverse integrator's camera points next
//!   to a slab's floor (its volume cut), against the exact means at the radius.
//! * `cornell_corners_match_path_tracer`: radiance at points next to the Cornell box's
//!   edges, photon integrator at 100 000 photons per pass against the path tracer.
//!
//! Each case is described in `tests/README.md` (setup, reference, tolerance).
mod common;

use common::photon::{PassRegions, gauss_legendre, mean_se, passes, scratch};
use common::scene;
use hashbeam::integrator::PathTracer;
use hashbeam::integrator::boundary::{Line, kernel_moments, linear_factor};
use hashbeam::integrator::kernel::Kernel;
use hashbeam::integrator::photon::{
    BoundaryParts, Estimator, PhotonMaps, PhotonOptions, RadiusMode, Terms, trace_pass,
};
use hashbeam::integrator::progressive::Cancel;
use hashbeam::integrator::reverse::{self, ReverseOptions};
use hashbeam::math::{Ray, Vec2, Vec3};
use hashbeam::sampling::Rng;
use hashbeam::scene::Scene;
use hashbeam::spectrum::Rgb;
use rayon::prelude::*;
use std::f64::consts::PI;
use std::path::Path;

/// View angle from the slab's normal.
const THETA_DEG: f64 = 60.0;
/// Kernel radius (mean free paths: `sigma_t = 1`).
const RADIUS: f64 = 0.1;

/// A slab `z in [0, 1]` (`sigma_s = sigma_t = 1`, isotropic), 4 x 2 wide, lit straight
/// from above by a directional light of irradiance 1.
fn slab_scene() -> hashbeam::scene::Scene {
    scene(
        r#"{
        "camera": {"position": [0, 0, 2], "look_at": [0, 0, 0], "resolution": [8, 8]},
        "media": [{"name": "slab", "type": "homogeneous", "sigma_a": 0, "sigma_s": 1}],
        "shapes": [{"type": "box", "min": [-2, -1, 0], "max": [2, 1, 1],
                    "material": {"type": "null"}, "interior": "slab"}],
        "lights": [{"type": "directional", "direction": [0, 0, -1], "irradiance": 1}]
    }"#,
    )
}

/// Single-scattered radiance leaving the top at `THETA` towards the viewer:
/// `L = E0 sigma_s / (4 pi) int_0^{1/mu} e^{-s} e^{-mu s} ds`
/// `  = (1 - e^{-(1 + mu) / mu}) / (4 pi (1 + mu))`.
fn slab_exact() -> f64 {
    let mu = THETA_DEG.to_radians().cos();
    (1.0 - (-(1.0 + mu) / mu).exp()) / (4.0 * PI * (1.0 + mu))
}

/// The beam estimate's exact mean at radius `RADIUS` (biweight), corrected or not: along
/// the ray (`t` from the top, depth `z = mu t`) the photon density `e^{-z}` is averaged
/// over the disk at `x(t)`; across the disk's direction `e1 = (cos, 0, sin)` (the only
/// one in which the depth varies) the biweight integrates to the chord weight
/// `16 / (5 pi) (1 - a^2)^{5/2}`, and the disk is clipped to `0 <= z <= 1`. The
/// corrected mean divides by the clipped chord weight's own integral (the kernel mass
/// inside the slab), here by the same quadrature: independent of the library's closed
/// form.
fn slab_mean_at_radius(corrected: bool) -> f64 {
    let (st, mu) = (THETA_DEG.to_radians().sin(), THETA_DEG.to_radians().cos());
    let len = 1.0 / mu;
    let chord = |a: f64| 16.0 / (5.0 * PI) * (1.0 - a * a).max(0.0).powf(2.5);
    gauss_legendre(0.0, len, 400, |t| {
        let z = 1.0 - mu * t; // height above the bottom
        // z + a r sin in [0, 1]
        let lo = ((-z) / (RADIUS * st)).max(-1.0);
        let hi = ((1.0 - z) / (RADIUS * st)).min(1.0);
        let dens = gauss_legendre(lo, hi, 8, |a| {
            chord(a) * (-(1.0 - (z + a * RADIUS * st))).exp()
        });
        let mass = if corrected {
            gauss_legendre(lo, hi, 8, chord)
        } else {
            1.0
        };
        (-t).exp() * dens / mass / (4.0 * PI)
    })
}

/// Rays entering the top at 60 degrees, spread over the slab (every one at least 0.5 from
/// the side faces, which the ray does not end on).
fn slab_rays() -> Vec<Ray> {
    let (st, ct) = (
        THETA_DEG.to_radians().sin() as f32,
        THETA_DEG.to_radians().cos() as f32,
    );
    let d = Vec3::new(st, 0.0, -ct);
    let mut v = Vec::new();
    for i in 0..12 {
        for j in 0..15 {
            let entry = Vec3::new(-1.5 + 0.1 * i as f32, -0.7 + 0.1 * j as f32, 1.0);
            v.push(Ray::new(entry - d * 0.5, d));
        }
    }
    v
}

/// Issue 15's oblique slab: corrected within 0.5 % of the closed form and within 4 SE of
/// its exact mean at the radius; uncorrected low by more than 3 SE, as its own exact mean
/// predicts.
/// Per variant `(boundary_correction, boundary_parts)`, the mean red radiance over `rays`
/// (paths starting in `medium`) of each of passes `1..=last`: every variant on the same
/// photons and maps, ray `j` of pass `p` with the random numbers keyed `[key, p, j]`.
fn slab_pass_means(
    s: &Scene,
    opts: &PhotonOptions,
    rays: &[Ray],
    last: u32,
    key: u64,
    medium: Option<u32>,
    variants: &[(bool, BoundaryParts)],
) -> Vec<Vec<f64>> {
    let mut out = vec![Vec::new(); variants.len()];
    passes(s, opts, 1, last, |pass, est, maps| {
        for ((corr, parts), out) in variants.iter().zip(&mut out) {
            let mut o = est.opts.clone();
            o.boundary_correction = *corr;
            o.boundary_parts = *parts;
            let e = Estimator {
                scene: s,
                maps,
                opts: &o,
            };
            let l: f64 = rays
                .par_iter()
                .enumerate()
                .map_init(scratch, |scr, (j, ray)| {
                    let mut rng = Rng::keyed(&[key, pass as u64, j as u64]);
                    e.li_from(ray, medium, &mut rng, scr).r as f64
                })
                .sum();
            out.push(l / rays.len() as f64);
        }
    });
    out
}

#[test]
fn oblique_slab_single_scatter() {
    let s = slab_scene();
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 1_000_000;
    opts.max_depth = 1; // photons stored at their first event only: single scattering
    opts.radius = RadiusMode::Fixed(RADIUS as f32);
    // alpha -> 1: the radius stays 0.1 in every pass (s_16^2 = 1 - 3e-6)
    opts.alpha = 0.999_999;
    opts.run.seed = 3;
    let variants = [
        (true, BoundaryParts::DEFAULT),
        (false, BoundaryParts::DEFAULT),
    ];
    let out = slab_pass_means(&s, &opts, &slab_rays(), 16, 5, s.camera.medium, &variants);
    let exact = slab_exact();
    let (m_on, se_on) = mean_se(&out[0]);
    let (m_off, se_off) = mean_se(&out[1]);
    let (e_on, e_off) = (slab_mean_at_radius(true), slab_mean_at_radius(false));
    eprintln!(
        "oblique slab: exact {exact:.6}; corrected {m_on:.6} ({:+.3} %, se {:.3} %, mean at r {:+.3} %); uncorrected {m_off:.6} ({:+.3} %, se {:.3} %, mean at r {:+.3} %)",
        100.0 * (m_on / exact - 1.0),
        100.0 * se_on / exact,
        100.0 * (e_on / exact - 1.0),
        100.0 * (m_off / exact - 1.0),
        100.0 * se_off / exact,
        100.0 * (e_off / exact - 1.0),
    );
    // the bound is meaningful: the noise is well below it
    assert!(3.0 * se_on < 0.005 * exact, "se {se_on}");
    assert!(
        (m_on - exact).abs() < 0.005 * exact,
        "corrected {m_on} vs exact {exact}"
    );
    assert!(
        (m_on - e_on).abs() < 4.0 * se_on,
        "corrected {m_on} vs its mean at r {e_on} (se {se_on})"
    );
    // the uncorrected estimate misses, by its predicted truncation
    assert!(
        exact - m_off > 3.0 * se_off,
        "uncorrected {m_off} not low (se {se_off})"
    );
    assert!(
        (m_off - e_off).abs() < 4.0 * se_off,
        "uncorrected {m_off} vs its mean at r {e_off} (se {se_off})"
    );
}

/// Height of the grazing rays above the slab's floor (mean free paths).
const GRAZE_Z: f64 = 0.04;
/// Length of the grazing rays in the slab (from `x = -1.5` to the face `x = 2`).
const GRAZE_LEN: f64 = 3.5;

/// The beam estimate's exact mean along a ray parallel to the slab's floor at height
/// `GRAZE_Z` (radius `RADIUS`, biweight), in the form of [`slab_mean_at_radius`]: the
/// disk is perpendicular to the floor, so the depth varies along its `z` axis with the
/// chord weight across it; clipped to `z >= 0`; the corrected mean divides by the
/// clipped chord weight's own integral. The density `e^{-(1 - z)}` does not depend on
/// `t`, so the `t` integral is `1 - e^{-len}`.
fn graze_mean_at_radius(corrected: bool) -> f64 {
    let dens = floor_cut_average(GRAZE_Z / RADIUS, corrected, |a| {
        (-(1.0 - (GRAZE_Z + a * RADIUS))).exp()
    });
    (1.0 - (-GRAZE_LEN).exp()) * dens / (4.0 * PI)
}

/// The biweight disk's average of `density(a)` over the part above a floor at `h`
/// radii below its centre, `a` the coordinate (in radii) along the disk's direction in
/// which the height varies: the chord weight `16 / (5 pi) (1 - a^2)^{5/2}` times the
/// density integrated over `a in [max(-h, -1), 1]` (Gauss-Legendre, 16 points), divided
/// by the chord weight's own integral there when `corrected` (the kernel mass inside).
fn floor_cut_average(h: f64, corrected: bool, density: impl Fn(f64) -> f64) -> f64 {
    let chord = |a: f64| 16.0 / (5.0 * PI) * (1.0 - a * a).max(0.0).powf(2.5);
    let lo = (-h).max(-1.0);
    let dens = gauss_legendre(lo, 1.0, 16, |a| chord(a) * density(a));
    let mass = if corrected {
        gauss_legendre(lo, 1.0, 16, chord)
    } else {
        1.0
    };
    dens / mass
}

/// Prints the corrected (`on`) and uncorrected (`off`) per-pass means of `name` against
/// `exact` and against their exact means at the radius (`e_on`, `e_off`), and checks
/// each within 4 SE of its mean at the radius and their paired difference above 3 SE.
fn check_against_means(name: &str, on: &[f64], off: &[f64], e_on: f64, e_off: f64, exact: f64) {
    let (m_on, se_on) = mean_se(on);
    let (m_off, se_off) = mean_se(off);
    let diff: Vec<f64> = on.iter().zip(off).map(|(a, b)| a - b).collect();
    let (m_d, se_d) = mean_se(&diff);
    eprintln!(
        "{name}: exact {exact:.6}; corrected {m_on:.6} ({:+.3} %, se {:.3} %, mean at r {:+.3} %); uncorrected {m_off:.6} ({:+.3} %, se {:.3} %, mean at r {:+.3} %); paired difference {:+.3} % (se {:.3} %)",
        100.0 * (m_on / exact - 1.0),
        100.0 * se_on / exact,
        100.0 * (e_on / exact - 1.0),
        100.0 * (m_off / exact - 1.0),
        100.0 * se_off / exact,
        100.0 * (e_off / exact - 1.0),
        100.0 * m_d / exact,
        100.0 * se_d / exact,
    );
    assert!(
        (m_on - e_on).abs() < 4.0 * se_on,
        "{name}: corrected {m_on} vs its mean at r {e_on} (se {se_on})"
    );
    assert!(
        (m_off - e_off).abs() < 4.0 * se_off,
        "{name}: uncorrected {m_off} vs its mean at r {e_off} (se {se_off})"
    );
    assert!(
        m_d > 3.0 * se_d,
        "{name}: the cut changed nothing: {m_d} (se {se_d})"
    );
}

/// Rays parallel to the slab's floor at height `GRAZE_Z`, starting inside the medium
/// (not on a boundary) at `x = -1.5` and running along `+x` to the side face `x = 2`
/// (perpendicular to them: no end cut), spread over `y in [-0.7, 0.7]` (at least 0.3
/// from the faces `y = +-1`).
fn graze_rays() -> Vec<Ray> {
    (0..90)
        .map(|j| {
            let y = -0.7 + 1.4 * j as f32 / 89.0;
            Ray::new(Vec3::new(-1.5, y, GRAZE_Z as f32), Vec3::X)
        })
        .collect()
}

/// The beam's side cuts (`BoundaryParts::beam_sides`): rays grazing the slab's floor at
/// 0.4 radii, inside the medium, which they neither start nor end on. Corrected within 4
/// SE of its exact mean at the radius (quadrature, with the floor's cut); uncorrected and
/// corrected without the side cuts equal (bit for bit: nothing else cuts these disks),
/// within 4 SE of the uncut mean at the radius, and below the corrected one by more than
/// 3 SE of the paired difference.
#[test]
fn grazing_slab_single_scatter() {
    let s = slab_scene();
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 1_000_000;
    opts.max_depth = 1;
    opts.radius = RadiusMode::Fixed(RADIUS as f32);
    opts.alpha = 0.999_999;
    opts.run.seed = 4;
    let rays = graze_rays();
    let no_sides = BoundaryParts {
        beam_sides: false,
        ..BoundaryParts::DEFAULT
    };
    let variants = [
        (true, BoundaryParts::DEFAULT),
        (false, BoundaryParts::DEFAULT),
        (true, no_sides),
    ];
    // the camera is in the slab's medium
    let out = slab_pass_means(&s, &opts, &rays, 32, 6, Some(0), &variants);
    let (e_on, e_off) = (graze_mean_at_radius(true), graze_mean_at_radius(false));
    let exact = (-(1.0 - GRAZE_Z)).exp() * (1.0 - (-GRAZE_LEN).exp()) / (4.0 * PI);
    assert_eq!(
        out[1], out[2],
        "without the side cuts nothing should cut these disks"
    );
    check_against_means("grazing slab", &out[0], &out[1], e_on, e_off, exact);
}

/// The reverse integrator's volume cut (`BeamCuts::weight_about`): a slab `x in [-2, 8]`,
/// `y in [-1, 1]`, `z in [0, 1]` (`sigma_s = sigma_t = 1`, isotropic) lit by a directional
/// light at 60 degrees from the vertical (irradiance 1 across the beam); the camera inside
/// the medium at height `GRAZE_Z`, looking along `+x` with a 0.2 degree field (16 x 16),
/// so every camera point lies along the floor at that height.
fn reverse_graze_scene() -> Scene {
    let (s60, c60) = (60f64.to_radians().sin(), 60f64.to_radians().cos());
    let mut s = scene(&format!(
        r#"{{
        "camera": {{"position": [0, 0, {z}], "look_at": [1, 0, {z}], "fov": 0.2, "resolution": [16, 16]}},
        "media": [{{"name": "slab", "type": "homogeneous", "sigma_a": 0, "sigma_s": 1}}],
        "shapes": [{{"type": "box", "min": [-2, -1, 0], "max": [8, 1, 1],
                    "material": {{"type": "null"}}, "interior": "slab"}}],
        "lights": [{{"type": "directional", "direction": [{s60}, 0, {mc60}], "irradiance": 1}}]
    }}"#,
        z = GRAZE_Z,
        mc60 = -c60,
    ));
    s.camera.medium = Some(0);
    s
}

/// The reverse estimate's exact mean at radius `RADIUS` (biweight) for
/// [`reverse_graze_scene`]: a camera point at distance `t` (density `e^{-t}`, weight 1)
/// gathers the direct beam's fluence `e^{-2 (1 - z)}` (optical depth `(1 - z) / cos 60`
/// from the top) over its disk perpendicular to the light, in which the height varies as
/// `GRAZE_Z + a r sin 60` along `(cos 60, 0, sin 60)`: the chord weight across it, clipped
/// at the floor `z = 0`, divided by the clipped chord weight's own integral when
/// corrected; times `1 / (4 pi)` and `1 - e^{-8}` (the camera ray's length in the slab).
/// Every camera point is more than a radius plus its light's path from the faces other than
/// the floor (light enters the top at `x >= -1.77`), except within a radius of `x = 8`,
/// which holds `e^{-7.9}` of the weight.
fn reverse_graze_mean(corrected: bool) -> f64 {
    let s60 = 60f64.to_radians().sin();
    let dens = floor_cut_average(GRAZE_Z / (RADIUS * s60), corrected, |a| {
        (-2.0 * (1.0 - (GRAZE_Z + a * RADIUS * s60))).exp()
    });
    (1.0 - (-8.0f64).exp()) * dens / (4.0 * PI)
}

/// The reverse integrator's volume points next to a medium box's floor (camera points
/// at 0.4 radii above it, light at 60 degrees): corrected within 4 SE of its exact mean
/// at the radius (quadrature with the floor's cut about the camera point), uncorrected
/// within 4 SE of the uncut mean, the paired difference above 3 SE.
#[test]
fn reverse_grazing_slab_single_scatter() {
    let s = reverse_graze_scene();
    let mut opts = ReverseOptions::new(&s);
    opts.light_paths = 1_000_000;
    opts.run.passes = 64;
    opts.pass_spp = 16;
    opts.max_depth = 1; // light paths end at their first event: single scattering
    opts.alpha = 0.999_999; // the radius stays put over the passes
    // every camera point nearer than `near`: the radius is `pixel_radius near theta`
    opts.near = 10.0;
    opts.pixel_radius = RADIUS as f32 / (opts.near * reverse::pixel_angle(&s));
    opts.run.seed = 11;
    let run = |corrected: bool| -> Vec<f64> {
        let mut o = opts.clone();
        o.boundary_correction = corrected;
        let mut regions = PassRegions::new(16, 16, 16);
        let mut on_pass = |r: &reverse::PassReport| {
            regions.push(r.film, r.pass);
            Ok(())
        };
        reverse::render(&s, &o, &mut on_pass).unwrap();
        regions.out.iter().map(|p| p[0][0]).collect()
    };
    let (on, off) = (run(true), run(false));
    let (e_on, e_off) = (reverse_graze_mean(true), reverse_graze_mean(false));
    let exact = (1.0 - (-8.0f64).exp()) * (-2.0 * (1.0 - GRAZE_Z)).exp() / (4.0 * PI);
    let se_on = mean_se(&on).1;
    assert!(
        3.0 * se_on < 0.02 * exact,
        "se {se_on} too large for the test"
    );
    check_against_means("reverse grazing slab", &on, &off, e_on, e_off, exact);
}

/// Target points next to the Cornell box's back edges, in groups of 48: `(name, points)`.
fn corner_targets() -> Vec<(&'static str, Vec<Vec3>)> {
    edge_targets(0.004, 48)
}

/// The groups of [`corner_targets`] at distance `d` from the edges, `n` points each.
fn edge_targets(d: f32, n: usize) -> Vec<(&'static str, Vec<Vec3>)> {
    let along = |i: usize| -0.94 + 1.88 * (i as f32 + 0.5) / n as f32;
    vec![
        (
            "floor by the back wall",
            (0..n).map(|i| Vec3::new(along(i), 0.0, -1.0 + d)).collect(),
        ),
        (
            "back wall by the floor",
            (0..n).map(|i| Vec3::new(along(i), d, -1.0)).collect(),
        ),
        (
            "left wall by the back wall",
            (0..n)
                .map(|i| Vec3::new(-1.0, 1.0 + along(i), -1.0 + d))
                .collect(),
        ),
        (
            "back wall by the left wall",
            (0..n)
                .map(|i| Vec3::new(-1.0 + d, 1.0 + along(i), -1.0))
                .collect(),
        ),
        (
            "ceiling by the back wall",
            (0..n).map(|i| Vec3::new(along(i), 2.0, -1.0 + d)).collect(),
        ),
    ]
}

/// `scenes/cornell.json` without the tall box and the glass ball (which would hide most
/// of the floor's back edge and add caustic noise): the empty room and its light.
fn empty_cornell() -> hashbeam::scene::Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell.json");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["shapes"]
        .as_array_mut()
        .unwrap()
        .retain(|sh| !matches!(sh["name"].as_str(), Some("tall box" | "glass ball")));
    hashbeam::scene::Scene::from_json(&v.to_string(), &path).unwrap()
}

/// Camera rays of `s` towards the target points of `groups` whose first surface other
/// than a null (medium boundary) surface is the target itself (within 1e-3): in
/// cornell_fog the tall box hides part of the floor's back edge. `(group, ray)`.
fn corner_rays(s: &Scene, groups: &[(&'static str, Vec<Vec3>)]) -> Vec<(usize, Ray)> {
    let eye = s.camera.position;
    let mut out = Vec::new();
    for (g, (_, pts)) in groups.iter().enumerate() {
        for &p in pts {
            let ray = Ray::new(eye, (p - eye).normalize());
            let mut r = ray;
            let seen = loop {
                match s.intersect(&r, f32::INFINITY) {
                    Some(h) if s.material(&h).is_null() => r = h.spawn(r.d),
                    Some(h) => break (h.p - p).length() < 1e-3,
                    None => break false,
                }
            };
            if seen {
                out.push((g, ray));
            }
        }
    }
    out
}

/// Mean over each group's rays of the per-ray values `v` (in the order of `rays`).
fn group_means(rays: &[(usize, Ray)], ng: usize, v: &[f64]) -> Vec<f64> {
    let mut sum = vec![0.0; ng];
    let mut cnt = vec![0.0; ng];
    for ((g, _), x) in rays.iter().zip(v) {
        sum[*g] += x;
        cnt[*g] += 1.0;
    }
    sum.iter().zip(&cnt).map(|(s, c)| s / c).collect()
}

/// Luminance as the mean of the channels.
fn lum(c: Rgb) -> f64 {
    (c.r + c.g + c.b) as f64 / 3.0
}

/// The path tracer's group means in `batches` independent batches of `spp` samples per
/// ray: `[batch][group]`.
fn path_reference(
    s: &Scene,
    rays: &[(usize, Ray)],
    ng: usize,
    batches: u64,
    spp: impl Fn(usize) -> u64 + Sync,
) -> Vec<Vec<f64>> {
    let tracer = PathTracer::new(s.settings.max_depth);
    (0..batches)
        .map(|b| {
            let v: Vec<f64> = rays
                .par_iter()
                .enumerate()
                .map(|(j, (g, ray))| {
                    let mut rng = Rng::keyed(&[17, b, j as u64]);
                    let n = spp(*g);
                    (0..n)
                        .map(|_| lum(tracer.li(s, ray, &mut rng)))
                        .sum::<f64>()
                        / n as f64
                })
                .collect();
            group_means(rays, ng, &v)
        })
        .collect()
}

/// One way of estimating: the correction on or off, its parts, the terms summed.
#[derive(Clone, Copy, Debug)]
struct Variant {
    name: &'static str,
    correction: bool,
    parts: BoundaryParts,
    terms: Terms,
}

impl Variant {
    const fn new(name: &'static str, correction: bool, parts: BoundaryParts) -> Self {
        Variant {
            name,
            correction,
            parts,
            terms: Terms::ALL,
        }
    }

    /// Whether its maps are built with the radii shrunk near face edges.
    fn shrink(&self) -> bool {
        self.correction && self.parts.shrink
    }
}

/// Parts of the correction by name: `b` beam start, `e` beam end (the medium box's side
/// planes with either), `f` faces, `s` shrink (the default weights: local-linear surface,
/// mass-renormalised beam kernels).
const fn parts(b: bool, e: bool, f: bool, s: bool) -> BoundaryParts {
    BoundaryParts {
        beam_start: b,
        beam_end: e,
        beam_sides: b || e,
        faces: f,
        shrink: s,
        ..BoundaryParts::DEFAULT
    }
}

/// `p` with local-linear weights (beam and surface).
const fn linear(p: BoundaryParts) -> BoundaryParts {
    BoundaryParts {
        beam_linear: true,
        faces_linear: true,
        ..p
    }
}

/// `p` with mass-renormalised weights (beam and surface: the default before 2026-12-17).
const fn renorm(p: BoundaryParts) -> BoundaryParts {
    BoundaryParts {
        beam_linear: false,
        faces_linear: false,
        ..p
    }
}

/// The photon integrator at `photons` per pass (default radii, shrinking as in a render,
/// seed 9), passes `1..=passes`, every variant on the same photons and the same camera
/// random numbers (their differences are paired): `[variant][pass][group]`.
fn photon_variants(
    s: &Scene,
    rays: &[(usize, Ray)],
    ng: usize,
    photons: u64,
    passes: u32,
    variants: &[Variant],
) -> Vec<Vec<Vec<f64>>> {
    let mut opts = PhotonOptions::new(s);
    opts.photons = photons;
    opts.run.seed = 9;
    let settings = opts.trace_settings();
    let mut out = vec![Vec::new(); variants.len()];
    for pass in 1..=passes {
        let (ph, _) = trace_pass(s, &settings, pass, false, &Cancel::new()).unwrap();
        // the maps with and without the radius shrink, each built only if a variant uses it
        let build = |shrink: bool| {
            variants.iter().any(|v| v.shrink() == shrink).then(|| {
                let mut o = opts.clone();
                o.boundary_correction = shrink;
                PhotonMaps::build(s, &ph, &o, pass).unwrap().unwrap()
            })
        };
        let (plain, shrunk) = (build(false), build(true));
        for (v, out) in variants.iter().zip(&mut out) {
            let mut o = opts.clone();
            o.boundary_correction = v.correction;
            o.boundary_parts = v.parts;
            o.terms = v.terms;
            let maps = if v.shrink() { &shrunk } else { &plain };
            let e = Estimator {
                scene: s,
                maps: maps.as_ref().unwrap(),
                opts: &o,
            };
            let l: Vec<f64> = rays
                .par_iter()
                .enumerate()
                .map_init(scratch, |scr, (j, (_, ray))| {
                    let mut rng = Rng::keyed(&[23, pass as u64, j as u64]);
                    lum(e.li(ray, &mut rng, scr))
                })
                .collect();
            out.push(group_means(rays, ng, &l));
        }
    }
    out
}

/// Mean and standard error over the passes (or batches) of group `g`.
fn group_mean_se(v: &[Vec<f64>], g: usize) -> (f64, f64) {
    mean_se(&v.iter().map(|x| x[g]).collect::<Vec<f64>>())
}

/// One group's photon estimate against the path tracer: relative differences of the
/// corrected and uncorrected runs and their standard errors (the path tracer's and the
/// passes', combined).
struct GroupDiff {
    on: f64,
    se_on: f64,
    off: f64,
    se_off: f64,
}

/// Per group of `groups`: the corrected (`on`) and uncorrected (`off`) photon runs
/// (`[pass][group]`) against the path reference (`[batch][group]`), printed.
fn corner_table(
    groups: &[(&'static str, Vec<Vec3>)],
    pt: &[Vec<f64>],
    on: &[Vec<f64>],
    off: &[Vec<f64>],
) -> Vec<GroupDiff> {
    let rel = |v: &[Vec<f64>], g: usize, mp: f64| -> (f64, f64) {
        let (m, se) = group_mean_se(v, g);
        (m / mp - 1.0, se / mp)
    };
    let mut out = Vec::new();
    for (g, (name, _)) in groups.iter().enumerate() {
        let (mp, sp) = group_mean_se(pt, g);
        let sp = sp / mp;
        let (r1, s1) = rel(on, g, mp);
        let (r0, s0) = rel(off, g, mp);
        eprintln!(
            "{name}: path {mp:.5} (se {:.2} %), corrected {:+.2} % (se {:.2} %), uncorrected {:+.2} % (se {:.2} %)",
            100.0 * sp,
            100.0 * r1,
            100.0 * s1,
            100.0 * r0,
            100.0 * s0,
        );
        out.push(GroupDiff {
            on: r1,
            se_on: (sp * sp + s1 * s1).sqrt(),
            off: r0,
            se_off: (sp * sp + s0 * s0).sqrt(),
        });
    }
    out
}

/// Issue 15's acceptance, "within 1 %", on the point estimates: at 384 passes and more
/// every group's corrected mean lies within 1 % of the path tracer's (on top of each
/// test's own `1 % + 3 se` bound at every scale).
fn strict_at_passes(groups: &[(&'static str, Vec<Vec3>)], t: &[GroupDiff], passes: u32) {
    if passes < 384 {
        return;
    }
    for ((name, _), r) in groups.iter().zip(t) {
        assert!(
            r.on.abs() < 0.01,
            "{name}: corrected {:+.2} % (se {:.2} %) not within 1 % at {passes} passes",
            100.0 * r.on,
            100.0 * r.se_on
        );
    }
}

/// The mean over the groups (independent points) of the corrected and uncorrected
/// differences, with their standard errors, printed: `(on, se_on, off, se_off)`.
fn pooled(t: &[GroupDiff]) -> (f64, f64, f64, f64) {
    let n = t.len() as f64;
    let r1 = t.iter().map(|r| r.on).sum::<f64>() / n;
    let r0 = t.iter().map(|r| r.off).sum::<f64>() / n;
    let se1 = t.iter().map(|r| r.se_on * r.se_on).sum::<f64>().sqrt() / n;
    let se0 = t.iter().map(|r| r.se_off * r.se_off).sum::<f64>().sqrt() / n;
    eprintln!(
        "pooled: corrected {:+.2} % (se {:.2} %), uncorrected {:+.2} % (se {:.2} %)",
        100.0 * r1,
        100.0 * se1,
        100.0 * r0,
        100.0 * se0
    );
    (r1, se1, r0, se0)
}

/// Radiance towards the camera of `scenes/cornell.json` (emptied) at points within 0.004 of its back
/// edges: the photon integrator (100 000 photons per pass, default radii; corrected and
/// uncorrected) against the path tracer: the mean over the groups within
/// 1 %, each group within 1 % + 3 SE, the uncorrected mean low by more than 1 % + 3 SE;
/// at 384 passes (`HB_SCALE=2`) and more each group's point estimate within 1 %
/// ([`strict_at_passes`]). 192 passes and 16 path batches; `HB_SCALE=k` multiplies both
/// by `k` (the first ones unchanged). The mass-renormalised surface weights (the default until 2026-12-17)
/// are printed too, on the same photons.
#[test]
#[ignore = "slow (about 5 minutes on two busy cores): cargo test --release --test boundary_bias cornell_corners -- --ignored"]
fn cornell_corners_match_path_tracer() {
    let s = empty_cornell();
    let groups = corner_targets();
    let ng = groups.len();
    let rays = corner_rays(&s, &groups);
    assert_eq!(rays.len(), ng * groups[0].1.len(), "every target is seen");
    let scale = env_or("SCALE", 1).max(1);
    // 192 passes and 16 path batches at scale 1 (96 and 8 until 2026-12-17: the
    // local-linear surface weights' noise needs the passes for the pooled se bound)
    let pt = path_reference(&s, &rays, ng, 16 * scale, |_| 768);
    let variants = [
        Variant::new("corrected", true, BoundaryParts::DEFAULT),
        Variant::new("uncorrected", false, BoundaryParts::DEFAULT),
        Variant::new("renormalised", true, renorm(BoundaryParts::DEFAULT)),
    ];
    let passes = 192 * scale as u32;
    let v = photon_variants(&s, &rays, ng, 100_000, passes, &variants);
    // printed only: the mass-renormalised surface weights (the default until
    // 2026-12-17) as "corrected", for their bias and noise
    eprintln!("mass-renormalised surface weights:");
    corner_table(&groups, &pt, &v[2], &v[1]);
    eprintln!("default (local-linear surface weights):");
    let t = corner_table(&groups, &pt, &v[0], &v[1]);
    for (g, (name, _)) in groups.iter().enumerate() {
        let r = &t[g];
        assert!(
            r.on.abs() < 0.01 + 3.0 * r.se_on,
            "{name}: corrected {:+.2} % (se {:.2} %)",
            100.0 * r.on,
            100.0 * r.se_on
        );
    }
    strict_at_passes(&groups, &t, passes);
    let (r1, se1, r0, se0) = pooled(&t);
    assert!(
        3.0 * se1 < 0.0125,
        "pooled se {se1} too large for the bound"
    );
    assert!(r1.abs() < 0.01, "pooled corrected {:+.2} %", 100.0 * r1);
    // the test can fail: without the correction the edges are dark
    assert!(
        r0 < -0.01 - 3.0 * se0,
        "pooled uncorrected {:+.2} %",
        100.0 * r0
    );
}

/// Radiance towards the camera of `scenes/cornell_fog.json` (as shipped: fog box inset
/// 0.001 from the walls, tall box, glass ball) at the points of [`corner_targets`] that
/// the camera sees (the tall box hides part of the floor's back edge): the photon
/// integrator (100 000 photons per pass, default radii, 96 passes) against the path
/// tracer. Every group corrected within 1 % + 3 SE (the SE of both, each group's below
/// 1 %); every group uncorrected low by more than 1 % + 3 SE (the test can fail); at
/// `HB_SCALE=4` (384 passes) and more every group's point estimate within 1 %
/// ([`strict_at_passes`]; before the beam's side cuts the back wall by the floor read
/// -1.05 %, se 0.53 %, there), tests/README.md. `HB_SCALE=k` multiplies the passes and the path tracer's batches by `k` (standard
/// errors shrink by `sqrt(k)`; `k = 4` takes about 30 minutes on two cores).
#[test]
#[ignore = "slow (about 9 minutes on two busy cores): cargo test --release --test boundary_bias cornell_fog -- --ignored"]
fn cornell_fog_corners_match_path_tracer() {
    let s = common::photon::cornell_fog(32);
    let groups = corner_targets();
    let ng = groups.len();
    let rays = corner_rays(&s, &groups);
    let scale = env_or("SCALE", 1).max(1);
    // the two floor-edge groups (half hidden, caustic paths) get four times the samples
    let pt = path_reference(
        &s,
        &rays,
        ng,
        // 16 batches at scale 1 (8 until 2026-12-17: the local-linear surface weights'
        // noise needs the path tracer's share of the se below the bound)
        16 * scale,
        |g| {
            if g < 2 { 8192 } else { 2048 }
        },
    );
    let variants = [
        Variant::new("corrected", true, BoundaryParts::DEFAULT),
        Variant::new("uncorrected", false, BoundaryParts::DEFAULT),
        Variant::new("renormalised", true, renorm(BoundaryParts::DEFAULT)),
    ];
    let v = photon_variants(&s, &rays, ng, 100_000, 96 * scale as u32, &variants);
    // printed only: the mass-renormalised surface weights (the default until
    // 2026-12-17) as "corrected", for their bias and noise
    eprintln!("mass-renormalised surface weights:");
    corner_table(&groups, &pt, &v[2], &v[1]);
    eprintln!("default (local-linear surface weights):");
    let t = corner_table(&groups, &pt, &v[0], &v[1]);
    pooled(&t);
    strict_at_passes(&groups, &t, 96 * scale as u32);
    for (g, (name, _)) in groups.iter().enumerate() {
        let r = &t[g];
        assert!(
            r.se_on < 0.01,
            "{name}: se {} too large for the bound",
            r.se_on
        );
        assert!(
            r.on.abs() < 0.01 + 3.0 * r.se_on,
            "{name}: corrected {:+.2} % (se {:.2} %)",
            100.0 * r.on,
            100.0 * r.se_on
        );
        assert!(
            r.off < -0.01 - 3.0 * r.se_off,
            "{name}: uncorrected {:+.2} % (se {:.2} %)",
            100.0 * r.off,
            100.0 * r.se_off
        );
    }
}

/// `render.boundary_correction` is read into both integrators' options (default on), and
/// a wrong type is a user error naming the field, its line and what was expected.
#[test]
fn boundary_correction_setting_is_read() {
    use hashbeam::integrator::reverse::ReverseOptions;
    use hashbeam::scene::Scene;
    let cam = r#""camera": {"position": [0, 0, 2], "look_at": [0, 0, 0]}"#;
    let load = |render: &str| {
        Scene::from_json(
            &format!(r#"{{{cam}, "render": {render}}}"#),
            Path::new("test.json"),
        )
    };
    let off = load(r#"{"boundary_correction": false}"#).unwrap();
    assert_eq!(off.settings.boundary_correction, Some(false));
    assert!(!PhotonOptions::from_scene(&off).boundary_correction);
    assert!(!ReverseOptions::from_scene(&off).boundary_correction);
    let default = load("{}").unwrap();
    assert_eq!(default.settings.boundary_correction, None);
    assert!(PhotonOptions::from_scene(&default).boundary_correction);
    assert!(ReverseOptions::from_scene(&default).boundary_correction);
    let e = load(r#"{"boundary_correction": 1}"#)
        .unwrap_err()
        .to_string();
    for want in [
        "test.json:1:",
        "render.boundary_correction",
        "invalid type: integer `1`",
        "a boolean",
    ] {
        assert!(e.contains(want), "`{want}` not in: {e}");
    }
}

/// `HB_<name>` from the environment, else `default` (for the diagnostic runs).
fn env_or(name: &str, default: u64) -> u64 {
    std::env::var(format!("HB_{name}"))
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The path reference of `corner_parts_cornell_fog`, cached in the file `HB_PT_CACHE`
/// when that is set (diagnostic runs reuse one reference).
fn path_reference_cached(
    s: &Scene,
    rays: &[(usize, Ray)],
    ng: usize,
    batches: u64,
    spp: u64,
) -> Vec<Vec<f64>> {
    let cache = std::env::var("HB_PT_CACHE").ok();
    if let Some(text) = cache.as_ref().and_then(|c| std::fs::read_to_string(c).ok()) {
        return text
            .lines()
            .map(|l| l.split(' ').map(|x| x.parse().unwrap()).collect())
            .collect();
    }
    let pt = path_reference(s, rays, ng, batches, |_| spp);
    if let Some(c) = cache {
        let text: Vec<String> = pt
            .iter()
            .map(|b| {
                b.iter()
                    .map(|x| format!("{x:e}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect();
        std::fs::write(c, text.join("\n")).unwrap();
    }
    pt
}

/// The diagnostic tables' common part: `variants` over `HB_PASSES` passes (default 8) of
/// 100 000 photons, each group's path reference and every variant's mean (its standard
/// error over the passes) and its paired difference from the uncorrected run of the same
/// terms, printed; the runs returned (`[variant][pass][group]`).
fn parts_table(
    s: &Scene,
    groups: &[(&'static str, Vec<Vec3>)],
    rays: &[(usize, Ray)],
    pt: &[Vec<f64>],
    variants: &[Variant],
) -> Vec<Vec<Vec<f64>>> {
    let ng = groups.len();
    let t0 = std::time::Instant::now();
    let passes = env_or("PASSES", 8) as u32;
    let v = photon_variants(s, rays, ng, 100_000, passes, variants);
    eprintln!("photon {passes} passes {:.1} s", t0.elapsed().as_secs_f64());
    for (g, (name, _)) in groups.iter().enumerate() {
        let n = rays.iter().filter(|r| r.0 == g).count();
        let (mp, sp) = group_mean_se(pt, g);
        eprintln!(
            "{name} ({n} rays): path {mp:.5} (se {:.2} %)",
            100.0 * sp / mp
        );
        for (k, var) in variants.iter().enumerate() {
            let (m, se) = group_mean_se(&v[k], g);
            // paired with the uncorrected run of the same terms
            let base = variants
                .iter()
                .position(|u| !u.correction && u.terms == var.terms)
                .unwrap_or(0);
            let d: Vec<f64> = v[k]
                .iter()
                .zip(&v[base])
                .map(|(a, b)| a[g] - b[g])
                .collect();
            let (md, sd) = mean_se(&d);
            eprintln!(
                "  {:<20} {:+7.2} % of path (se {:.2} %)   minus uncorrected {:+7.2} % (se {:.2} %)",
                var.name,
                100.0 * (m / mp - if var.terms == Terms::ALL { 1.0 } else { 0.0 }),
                100.0 * se / mp,
                100.0 * md / mp,
                100.0 * sd / mp,
            );
        }
    }
    v
}

/// Diagnostic: the cornell_fog corner groups with each part of the correction on and
/// off, and the beam and surface-map terms apart, against the path tracer. Prints a
/// table (`HB_PASSES`, default 8, `HB_PT_SPP`, `HB_PT_CACHE`, `HB_FAR_MM`) and checks
/// the switches: the beam cuts act on the beam term only and the face cuts and the
/// shrink on the surface maps' term only, so in every pass the whole correction's change
/// is the sum of the two parts' changes (to rounding), and the beam and surface terms
/// never exceed the whole.
#[test]
#[ignore = "diagnostic table (a minute; 24 passes: 3 minutes): HB_PASSES=24 cargo test --release --test boundary_bias corner_parts -- --ignored --nocapture"]
fn corner_parts_cornell_fog() {
    let s = common::photon::cornell_fog(32);
    let mut groups = corner_targets();
    // the same groups 0.15 from the edges (beyond the kernels' reach: the interior bias)
    let far = env_or("FAR_MM", 0) as f32 * 1e-3;
    if far > 0.0 {
        groups.extend(
            edge_targets(far, 48)
                .into_iter()
                .map(|(_, p)| ("  (far)", p)),
        );
    }
    let ng = groups.len();
    let rays = corner_rays(&s, &groups);
    let t0 = std::time::Instant::now();
    let pt = path_reference_cached(&s, &rays, ng, 8, env_or("PT_SPP", 64));
    eprintln!("path reference {:.1} s", t0.elapsed().as_secs_f64());
    let split = |name, correction, terms| Variant {
        name,
        correction,
        parts: BoundaryParts::DEFAULT,
        terms,
    };
    let beam = Terms {
        beam: true,
        surface: false,
        rest: false,
    };
    let surface = Terms {
        beam: false,
        surface: true,
        rest: false,
    };
    let variants = [
        Variant::new("uncorrected", false, BoundaryParts::DEFAULT),
        Variant::new("corrected", true, BoundaryParts::DEFAULT),
        Variant::new("corrected, renorm", true, renorm(BoundaryParts::DEFAULT)),
        Variant::new("corrected, linear", true, linear(BoundaryParts::DEFAULT)),
        Variant::new(
            "corrected, no sides",
            true,
            BoundaryParts {
                beam_sides: false,
                ..BoundaryParts::DEFAULT
            },
        ),
        Variant::new("beam only", true, parts(true, true, false, false)),
        Variant::new("faces+shrink", true, parts(false, false, true, true)),
        Variant::new(
            "faces+shrink, renorm",
            true,
            renorm(parts(false, false, true, true)),
        ),
        Variant::new("faces", true, parts(false, false, true, false)),
        split("uncorr surface term", false, surface),
        split("corr surface term", true, surface),
        Variant {
            terms: surface,
            ..Variant::new("corr renorm surface", true, renorm(BoundaryParts::DEFAULT))
        },
        split("uncorr beam term", false, beam),
        split("corr beam term", true, beam),
        Variant {
            terms: beam,
            ..Variant::new("corr lin beam", true, linear(BoundaryParts::DEFAULT))
        },
    ];
    let v = parts_table(&s, &groups, &rays, &pt, &variants);
    let at = |name: &str| variants.iter().position(|v| v.name == name).unwrap();
    let (unc, all, beam_only, faces) = (
        at("uncorrected"),
        at("corrected"),
        at("beam only"),
        at("faces+shrink"),
    );
    let (t_beam, t_surf) = (at("corr beam term"), at("corr surface term"));
    let mps: Vec<f64> = (0..ng).map(|g| group_mean_se(&pt, g).0).collect();
    for (p, whole) in v[all].iter().enumerate() {
        for (g, &mp) in mps.iter().enumerate() {
            let d = |k: usize| v[k][p][g] - v[unc][p][g];
            let gap = d(all) - d(beam_only) - d(faces);
            assert!(
                gap.abs() < 1e-4 * mp,
                "group {g} pass {p}: parts not additive, {gap}"
            );
            let rest = whole[g] - v[t_beam][p][g] - v[t_surf][p][g];
            assert!(
                rest > -1e-4 * mp,
                "group {g} pass {p}: terms exceed the whole, {rest}"
            );
        }
    }
}

/// Diagnostic: the empty Cornell box's corner groups ([`empty_cornell`], as
/// `cornell_corners_match_path_tracer`) with each surface part of the correction on and
/// off (face cuts, radius shrink, local-linear weights), against the path tracer. Prints a
/// table (`HB_PASSES`, default 8, `HB_POINTS` per group, default 48, `HB_PT_SPP`,
/// default 768, `HB_PT_BATCHES`, default 8, `HB_PT_CACHE`, `HB_FAR_MM`) and checks that the uncorrected run does not change when
/// only the (unused) beam cuts are on: the scene has no medium.
#[test]
#[ignore = "diagnostic table (a minute): HB_PASSES=32 cargo test --release --test boundary_bias corner_parts_cornell -- --ignored --nocapture"]
fn corner_parts_cornell() {
    let s = empty_cornell();
    let points = env_or("POINTS", 48) as usize;
    let mut groups = edge_targets(0.004, points);
    let far = env_or("FAR_MM", 0) as f32 * 1e-3;
    if far > 0.0 {
        groups.extend(
            edge_targets(far, points)
                .into_iter()
                .map(|(_, p)| ("  (far)", p)),
        );
    }
    let ng = groups.len();
    let rays = corner_rays(&s, &groups);
    let t0 = std::time::Instant::now();
    let pt = path_reference_cached(
        &s,
        &rays,
        ng,
        env_or("PT_BATCHES", 8),
        env_or("PT_SPP", 768),
    );
    eprintln!("path reference {:.1} s", t0.elapsed().as_secs_f64());
    let variants = [
        Variant::new("uncorrected", false, BoundaryParts::DEFAULT),
        Variant::new("corrected", true, BoundaryParts::DEFAULT),
        Variant::new("corrected, renorm", true, renorm(BoundaryParts::DEFAULT)),
        Variant::new("faces", true, parts(false, false, true, false)),
        Variant::new(
            "faces, renorm",
            true,
            renorm(parts(false, false, true, false)),
        ),
        Variant::new("shrink", true, parts(false, false, false, true)),
        Variant::new("beam cuts only", true, parts(true, true, false, false)),
    ];
    let v = parts_table(&s, &groups, &rays, &pt, &variants);
    // no medium: the beam cuts change nothing
    assert_eq!(v[0], v[6], "beam cuts moved a scene without media");
}

/// 2D midpoint quadrature over the unit disk inside `lines` of `K(|y|^2) g(y)`: the
/// independent reference of the closed-form moments.
fn disk_quadrature(kernel: Kernel, lines: &[Line], n: usize, g: impl Fn(f64, f64) -> f64) -> f64 {
    let h = 2.0 / n as f64;
    let mut s = 0.0f64;
    for i in 0..n {
        let x = -1.0 + (i as f64 + 0.5) * h;
        for j in 0..n {
            let y = -1.0 + (j as f64 + 0.5) * h;
            let u = x * x + y * y;
            if u > 1.0
                || lines
                    .iter()
                    .any(|l| l.n.x as f64 * x + l.n.y as f64 * y > l.h as f64)
            {
                continue;
            }
            s += kernel.eval(u as f32) as f64 * g(x, y);
        }
    }
    s * h * h
}

/// Line sets of the moment tests: one line at several distances, strips, corners, a
/// small parallelogram.
fn moment_cases() -> Vec<Vec<Line>> {
    let line = |a: f64, h: f32| Line {
        n: Vec2::new(a.cos() as f32, a.sin() as f32),
        h,
    };
    vec![
        vec![line(0.7, 0.0)],
        vec![line(0.7, 0.05)],
        vec![line(-2.0, 0.4)],
        vec![line(1.0, 0.9)],
        vec![line(0.0, 0.3), line(PI, 0.4)],
        vec![line(0.0, 0.2), line(0.5 * PI, 0.1)],
        vec![line(0.3, 0.05), line(0.3 + 0.5 * PI, 0.02)],
        vec![line(0.0, 0.6), line(0.3, 0.5)],
        vec![
            line(0.1, 0.3),
            line(0.1 + 0.5 * PI, 0.6),
            line(0.1 + PI, 0.5),
            line(0.1 + 1.5 * PI, 0.2),
        ],
    ]
}

/// `kernel_moments` (closed form) against 2D quadrature: mass, first and second moments.
#[test]
fn kernel_moments_match_quadrature() {
    for l in &moment_cases() {
        for k in [Kernel::Constant, Kernel::Biweight] {
            let m = kernel_moments(k, l);
            let n = 1200;
            let q = [
                disk_quadrature(k, l, n, |_, _| 1.0),
                disk_quadrature(k, l, n, |x, _| x),
                disk_quadrature(k, l, n, |_, y| y),
                disk_quadrature(k, l, n, |x, _| x * x),
                disk_quadrature(k, l, n, |x, y| x * y),
                disk_quadrature(k, l, n, |_, y| y * y),
            ];
            let got = [m.m0, m.m1.x, m.m1.y, m.m2[0], m.m2[1], m.m2[2]];
            for (i, (a, b)) in got.iter().zip(&q).enumerate() {
                assert!(
                    (a - b).abs() < 5e-4,
                    "{k} {l:?} moment {i}: {a} vs quadrature {b}"
                );
            }
        }
    }
}

/// The local-linear factor has zeroth moment 1 and first moment 0 over the inside part
/// (2D quadrature), and is exactly 1 when no line meets the disk.
#[test]
fn linear_factor_has_unit_mass_and_no_first_moment() {
    for l in &moment_cases() {
        for k in [Kernel::Constant, Kernel::Biweight] {
            let f = |x: f64, y: f64| linear_factor(k, l, Vec2::new(x as f32, y as f32)) as f64;
            let n = 600;
            let m0 = disk_quadrature(k, l, n, f);
            let mx = disk_quadrature(k, l, n, |x, y| f(x, y) * x);
            let my = disk_quadrature(k, l, n, |x, y| f(x, y) * y);
            assert!((m0 - 1.0).abs() < 5e-3, "{k} {l:?}: mass {m0}");
            assert!(
                mx.abs() < 5e-3 && my.abs() < 5e-3,
                "{k} {l:?}: first moment {mx} {my}"
            );
        }
    }
    let far = [Line { n: Vec2::X, h: 1.2 }];
    assert_eq!(
        linear_factor(Kernel::Biweight, &far, Vec2::new(0.3, -0.2)),
        1.0
    );
}

/// The correction's cost per pass on cornell_fog (100 000 photons, a 64 x 64 image of
/// one sample per pixel), on and off interleaved on the same photons: map builds (the
/// radius shrink) and the camera pass (the cut weights). Prints the times; asserts that
/// the corrected images are brighter than the uncorrected one (the edges), so that what
/// was timed did its work.
#[test]
#[ignore = "timing (about a minute): cargo test --release --test boundary_bias correction_cost -- --ignored --nocapture"]
fn correction_cost() {
    use std::time::Instant;
    let s = common::photon::cornell_fog(64);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 100_000;
    opts.run.seed = 9;
    let settings = opts.trace_settings();
    let rays: Vec<Ray> = (0..64 * 64)
        .map(|i| {
            s.camera
                .generate_ray((i % 64) as f32 + 0.5, (i / 64) as f32 + 0.5)
        })
        .collect();
    let configs = [
        ("off", false, BoundaryParts::DEFAULT),
        ("on, renormalised", true, renorm(BoundaryParts::DEFAULT)),
        ("on (default: linear faces)", true, BoundaryParts::DEFAULT),
        (
            "on, linear beam and faces",
            true,
            linear(BoundaryParts::DEFAULT),
        ),
    ];
    let (mut build, mut camera) = (vec![Vec::new(); 4], vec![Vec::new(); 4]);
    let mut sums = [0.0f64; 4];
    let passes = env_or("PASSES", 8) as u32;
    for pass in 1..=passes {
        let (ph, _) = trace_pass(&s, &settings, pass, false, &Cancel::new()).unwrap();
        // alternate the order from pass to pass
        let mut order: Vec<usize> = (0..configs.len()).collect();
        if pass % 2 == 0 {
            order.reverse();
        }
        for k in order {
            let (_, corr, parts) = configs[k];
            let mut o = opts.clone();
            o.boundary_correction = corr;
            o.boundary_parts = parts;
            let t = Instant::now();
            let maps = PhotonMaps::build(&s, &ph, &o, pass).unwrap().unwrap();
            build[k].push(t.elapsed().as_secs_f64());
            let e = Estimator {
                scene: &s,
                maps: &maps,
                opts: &o,
            };
            let t = Instant::now();
            let sum: f64 = rays
                .par_iter()
                .enumerate()
                .map_init(scratch, |scr, (j, ray)| {
                    let mut rng = Rng::keyed(&[29, pass as u64, j as u64]);
                    lum(e.li(ray, &mut rng, scr))
                })
                .sum();
            camera[k].push(t.elapsed().as_secs_f64());
            sums[k] += sum;
        }
    }
    for (k, (name, _, _)) in configs.iter().enumerate() {
        let (b, sb) = mean_se(&build[k]);
        let (c, sc) = mean_se(&camera[k]);
        eprintln!(
            "{name}: map build {:.1} ms (se {:.1}), camera pass {:.1} ms (se {:.1})",
            1e3 * b,
            1e3 * sb,
            1e3 * c,
            1e3 * sc
        );
    }
    // what was timed did its work: the corrected image is brighter (its edges)
    assert!(sums.iter().all(|x| x.is_finite()), "{sums:?}");
    assert!(sums[1..].iter().all(|&x| x > sums[0]), "{sums:?}");
}
