//! The density estimates' boundary bias (issue 15, item 1) and its correction
//! (`hashbeam::integrator::boundary`, `PhotonOptions::boundary_correction`).
//!
//! * `oblique_slab_single_scatter`: the beam estimate through a slab seen at 60 degrees
//!   from its normal, against the closed-form single-scattered radiance, corrected and
//!   uncorrected, each also against its exact mean at the finite radius (quadrature).
//! * `cornell_corners_match_path_tracer`: radiance at points next to the Cornell box's
//!   edges, photon integrator at 100 000 photons per pass against the path tracer.
//!
//! Each case is described in `tests/README.md` (setup, reference, tolerance).
mod common;

use common::photon::{gauss_legendre, mean_se, passes, scratch};
use common::scene;
use hashbeam::integrator::PathTracer;
use hashbeam::integrator::photon::{Estimator, PhotonOptions, RadiusMode};
use hashbeam::math::{Ray, Vec3};
use hashbeam::sampling::Rng;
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
    let rays = slab_rays();
    let (mut on, mut off) = (Vec::new(), Vec::new());
    passes(&s, &opts, 1, 16, |pass, est, maps| {
        for (corr, out) in [(true, &mut on), (false, &mut off)] {
            let mut o = est.opts.clone();
            o.boundary_correction = corr;
            let e = Estimator {
                scene: &s,
                maps,
                opts: &o,
            };
            let l: f64 = rays
                .par_iter()
                .enumerate()
                .map_init(scratch, |scr, (j, ray)| {
                    let mut rng = Rng::keyed(&[5, pass as u64, j as u64]);
                    e.li(ray, &mut rng, scr).r as f64
                })
                .sum();
            out.push(l / rays.len() as f64);
        }
    });
    let exact = slab_exact();
    let (m_on, se_on) = mean_se(&on);
    let (m_off, se_off) = mean_se(&off);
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

/// Target points next to the Cornell box's back edges, in groups: `(name, points)`.
fn corner_targets() -> Vec<(&'static str, Vec<Vec3>)> {
    let d = 0.004; // from the edge
    let n = 48;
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

/// Radiance towards the camera of `scenes/cornell.json` (emptied) at points within 0.004 of its back
/// edges: the photon integrator (100 000 photons per pass, default radii, 96 passes;
/// corrected and uncorrected) against the path tracer: the mean over the groups within
/// 1 %, each group within 1 % + 3 SE, the uncorrected mean low by more than 1 % + 3 SE.
#[test]
#[ignore = "slow (about 2 minutes on two busy cores): cargo test --release --test boundary_bias -- --ignored"]
fn cornell_corners_match_path_tracer() {
    let s = empty_cornell();
    let eye = s.camera.position;
    let groups = corner_targets();
    let rays: Vec<(usize, Ray)> = groups
        .iter()
        .enumerate()
        .flat_map(|(g, (_, pts))| {
            pts.iter()
                .map(move |&p| (g, Ray::new(eye, (p - eye).normalize())))
        })
        .collect();
    let ng = groups.len();
    let group_means = |v: &[f64]| -> Vec<f64> {
        let mut sum = vec![0.0; ng];
        let mut cnt = vec![0.0; ng];
        for ((g, _), x) in rays.iter().zip(v) {
            sum[*g] += x;
            cnt[*g] += 1.0;
        }
        sum.iter().zip(&cnt).map(|(s, c)| s / c).collect()
    };
    let lum = |c: hashbeam::spectrum::Rgb| (c.r + c.g + c.b) as f64 / 3.0;
    // path tracer: batches of spp samples per ray
    let tracer = PathTracer::new(s.settings.max_depth);
    let (batches, spp) = (8u64, 768u64);
    let pt: Vec<Vec<f64>> = (0..batches)
        .map(|b| {
            let v: Vec<f64> = rays
                .par_iter()
                .enumerate()
                .map(|(j, (_, ray))| {
                    let mut rng = Rng::keyed(&[17, b, j as u64]);
                    (0..spp)
                        .map(|_| lum(tracer.li(&s, ray, &mut rng)))
                        .sum::<f64>()
                        / spp as f64
                })
                .collect();
            group_means(&v)
        })
        .collect();
    // photon passes (radii shrink as in a render), with and without the correction (its
    // map radii and its weights)
    let run = |corr: bool| -> Vec<Vec<f64>> {
        let mut opts = PhotonOptions::new(&s);
        opts.photons = 100_000;
        opts.run.seed = 9;
        opts.boundary_correction = corr;
        let mut out = Vec::new();
        passes(&s, &opts, 1, 96, |pass, e, _| {
            let v: Vec<f64> = rays
                .par_iter()
                .enumerate()
                .map_init(scratch, |scr, (j, (_, ray))| {
                    let mut rng = Rng::keyed(&[23, pass as u64, j as u64]);
                    lum(e.li(ray, &mut rng, scr))
                })
                .collect();
            out.push(group_means(&v));
        });
        out
    };
    let (on, off) = (run(true), run(false));
    // relative differences per group, then pooled over the groups (independent points)
    let rel = |v: &[Vec<f64>], g: usize, mp: f64| -> (f64, f64) {
        let (m, se) = mean_se(&v.iter().map(|x| x[g]).collect::<Vec<f64>>());
        (m / mp - 1.0, se / mp)
    };
    let (mut pool1, mut pool0) = ((0.0, 0.0), (0.0, 0.0));
    for (g, (name, _)) in groups.iter().enumerate() {
        let (mp, sp) = mean_se(&pt.iter().map(|x| x[g]).collect::<Vec<f64>>());
        let sp = sp / mp;
        let (r1, s1) = rel(&on, g, mp);
        let (r0, s0) = rel(&off, g, mp);
        let (se1, se0) = ((sp * sp + s1 * s1).sqrt(), (sp * sp + s0 * s0).sqrt());
        eprintln!(
            "{name}: path {mp:.5} (se {:.2} %), corrected {:+.2} % (se {:.2} %), uncorrected {:+.2} % (se {:.2} %)",
            100.0 * sp,
            100.0 * r1,
            100.0 * s1,
            100.0 * r0,
            100.0 * s0,
        );
        assert!(
            r1.abs() < 0.01 + 3.0 * se1,
            "{name}: corrected {:+.2} % (se {:.2} %)",
            100.0 * r1,
            100.0 * se1
        );
        pool1 = (pool1.0 + r1, pool1.1 + se1 * se1);
        pool0 = (pool0.0 + r0, pool0.1 + se0 * se0);
    }
    let n = groups.len() as f64;
    let (r1, se1) = (pool1.0 / n, pool1.1.sqrt() / n);
    let (r0, se0) = (pool0.0 / n, pool0.1.sqrt() / n);
    eprintln!(
        "pooled: corrected {:+.2} % (se {:.2} %), uncorrected {:+.2} % (se {:.2} %)",
        100.0 * r1,
        100.0 * se1,
        100.0 * r0,
        100.0 * se0
    );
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
