//! Emissive media (source term `sigma_a * Le`, pbrt-v4's convention) against closed forms,
//! for the path tracer and the photon integrator:
//! * the absorbing-emitting slab: along a chord of length `d`, `L = Le (1 - exp(-sigma_a d))`
//!   (homogeneous; a grid medium on the constant `emission_cube.vdb` with constant,
//!   `scale` and `blackbody` emission must give the same);
//! * Kirchhoff equilibrium: an absorbing, scattering and emitting medium inside black
//!   walls of radiance `Le` has radiance `Le` everywhere, in every direction;
//! * the photon power an emissive medium emits, `4 pi sigma_a Le V` (a tally);
//! * the blackbody mapping against Planck's law computed here;
//! * the errors of bad emission fields, which name the field.
//!
//! Tolerances: the homogeneous slab is a closed form in both integrators (no noise): a
//! relative `f32` rounding bound of 1e-5. Stochastic cases compare the mean of
//! independent samples (or batches) with `Z = 5` standard errors estimated from them,
//! plus the stated rounding or kernel allowance.

mod common;

use common::photon::{mean_se, passes, scratch};
use common::scene;
use hashbeam::integrator::lightpath::{LightPaths, start_light_path};
use hashbeam::integrator::path::PathTracer;
use hashbeam::integrator::photon::PhotonOptions;
use hashbeam::math::{Ray, Vec3};
use hashbeam::sampling::{Rng, stream, uniform_sphere};
use hashbeam::spectrum::Rgb;
use hashbeam::spectrum::blackbody::{blackbody_rgb, cie_xyz, normalized};
use rayon::prelude::*;
use std::f64::consts::PI;
use std::path::Path;

const Z: f64 = 5.0;
const SIGMA_A: [f64; 3] = [0.8, 1.6, 3.0];
const LE: [f64; 3] = [1.0, 2.0, 3.0];

fn rng(case: u64, i: u64) -> Rng {
    Rng::keyed(&[stream::TEST, 0x656d_6974, case, i])
}

/// A homogeneous or grid medium description named `m` with `sigma_a` = [`SIGMA_A`] and
/// the given extra fields.
fn homogeneous(extra: &str) -> String {
    format!(
        r#"{{"name": "m", "type": "homogeneous", "sigma_a": [{}, {}, {}]{extra}}}"#,
        SIGMA_A[0], SIGMA_A[1], SIGMA_A[2]
    )
}

fn cube(extra: &str) -> String {
    format!(
        r#"{{"name": "m", "type": "grid", "file": "volumes/emission_cube.vdb", "grid": "density",
            "sigma_a": [{}, {}, {}]{extra}}}"#,
        SIGMA_A[0], SIGMA_A[1], SIGMA_A[2]
    )
}

/// The emission variants that all mean `Le` = [`LE`] on the cube (flame = 0.5).
fn grid_variants() -> Vec<(&'static str, String)> {
    let bb = blackbody_rgb(6500.0);
    vec![
        ("grid constant", cube(r#", "emission": [1, 2, 3]"#)),
        (
            "grid flame scale",
            cube(r#", "emission": [2, 4, 6], "emission_grid": "flame", "emission_mode": "scale""#),
        ),
        (
            "grid temperature blackbody",
            cube(&format!(
                r#", "emission": [{}, {}, {}], "emission_grid": "temperature", "emission_mode": "blackbody""#,
                LE[0] / bb.r as f64,
                LE[1] / bb.g as f64,
                LE[2] / bb.b as f64
            )),
        ),
    ]
}

// ------------------------------------------------------------------------------------
// The slab

/// A slab `z in [0.3, 0.8]` (d = 0.5), `x, y in [0.1, 1.05]`, inside the cube's active
/// box `[0, 1.15]^3`, the camera in vacuum; rays from `(0.575, 0.575, 1.0)` downwards at
/// angles up to 30 degrees cross it top to bottom, chord `0.5 / cos(theta)`.
fn slab(medium: &str) -> hashbeam::scene::Scene {
    scene(&format!(
        r#"{{
        "camera": {{"position": [0.575, 0.575, 2], "look_at": [0.575, 0.575, 0], "resolution": [1, 1]}},
        "media": [{medium}],
        "shapes": [{{"type": "box", "min": [0.1, 0.1, 0.3], "max": [1.05, 1.05, 0.8],
                     "material": {{"type": "null"}}, "interior": "m"}}]
    }}"#
    ))
}

/// Slab rays and their chord lengths.
fn slab_rays(n: u64) -> Vec<(Ray, f64)> {
    (0..n)
        .map(|i| {
            let mut r = rng(1, i);
            let cos_max = (30.0f64).to_radians().cos();
            let c = 1.0 - r.uniform_f64() * (1.0 - cos_max);
            let phi = 2.0 * PI * r.uniform_f64();
            let s = (1.0 - c * c).sqrt();
            let d = Vec3::new((s * phi.cos()) as f32, (s * phi.sin()) as f32, -c as f32);
            (Ray::new(Vec3::new(0.575, 0.575, 1.0), d), 0.5 / c)
        })
        .collect()
}

fn slab_reference(chord: f64) -> [f64; 3] {
    [0, 1, 2].map(|c| LE[c] * (1.0 - (-SIGMA_A[c] * chord).exp()))
}

/// Checks per-ray estimates (`samples` each, from `li`) against the closed form: the
/// residuals of the per-ray means are independent, their spread gives the standard
/// error of their mean, which must be within `Z` of 0 plus `rel` of the reference mean.
fn check_slab(name: &str, samples: u32, rel: f64, li: impl Fn(&Ray, &mut Rng) -> Rgb + Sync) {
    let rays = slab_rays(256);
    let res: Vec<([f64; 3], [f64; 3])> = rays
        .par_iter()
        .enumerate()
        .map(|(i, (ray, chord))| {
            let mut r = rng(2, i as u64);
            let mut m = [0.0f64; 3];
            for _ in 0..samples {
                let l = li(ray, &mut r);
                for (mc, lc) in m.iter_mut().zip(l.to_array()) {
                    *mc += lc as f64 / samples as f64;
                }
            }
            (m, slab_reference(*chord))
        })
        .collect();
    for c in 0..3 {
        let resid: Vec<f64> = res.iter().map(|(m, r)| m[c] - r[c]).collect();
        let ref_mean = res.iter().map(|(_, r)| r[c]).sum::<f64>() / res.len() as f64;
        let (m, se) = mean_se(&resid);
        eprintln!("{name} channel {c}: mean residual {m:.3e} (se {se:.2e}) of {ref_mean:.4}");
        assert!(
            m.abs() <= Z * se + rel * ref_mean,
            "{name} channel {c}: mean residual {m} > {Z} x {se} + {rel} x {ref_mean}"
        );
    }
}

#[test]
fn slab_path_tracer_homogeneous_is_the_closed_form() {
    let s = slab(&homogeneous(r#", "emission": [1, 2, 3]"#));
    let pt = PathTracer::new(8);
    // closed form per walk: every sample equals the reference up to rounding
    check_slab("path homogeneous", 4, 1e-5, |ray, r| pt.li(&s, ray, r));
}

#[test]
fn slab_path_tracer_grid_matches_the_closed_form() {
    for (name, medium) in grid_variants() {
        let s = slab(&medium);
        let pt = PathTracer::new(8);
        check_slab(&format!("path {name}"), 64, 1e-5, |ray, r| {
            pt.li(&s, ray, r)
        });
    }
}

/// The photon integrator's camera side on the slab (no scattering: no photons are
/// stored, the image is the emission its transmittance track collects).
fn photon_slab(name: &str, medium: &str, samples: u32) {
    let s = slab(medium);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 1000;
    passes(&s, &opts, 1, 1, |_, est, _| {
        check_slab(name, samples, 1e-5, |ray, r| {
            let mut sc = scratch();
            est.li_from(ray, None, r, &mut sc)
        });
    });
}

#[test]
fn slab_photon_homogeneous_is_the_closed_form() {
    photon_slab(
        "photon homogeneous",
        &homogeneous(r#", "emission": [1, 2, 3]"#),
        4,
    );
}

#[test]
fn slab_photon_grid_matches_the_closed_form() {
    for (name, medium) in grid_variants() {
        photon_slab(&format!("photon {name}"), &medium, 64);
    }
}

// ------------------------------------------------------------------------------------
// Kirchhoff equilibrium

/// Black walls of radiance [`LE`] around the medium (a box `[0.1, 1.05]^3`, inside the
/// cube's active box), the camera inside.
fn kirchhoff(medium: &str) -> hashbeam::scene::Scene {
    scene(&format!(
        r#"{{
        "camera": {{"position": [0.5, 0.5, 0.5], "look_at": [0.5, 0.5, 0], "resolution": [1, 1], "medium": "m"}},
        "render": {{"max_depth": 100000}},
        "media": [{medium}],
        "shapes": [{{"type": "box", "min": [0.1, 0.1, 0.1], "max": [1.05, 1.05, 1.05],
                     "emission": [{}, {}, {}], "two_sided": true,
                     "material": {{"type": "diffuse", "albedo": 0}}, "interior": "m"}}]
    }}"#,
        LE[0], LE[1], LE[2]
    ))
}

const SCATTER: &str = r#", "sigma_s": [2.0, 1.0, 0.5], "phase": {"type": "hg", "g": 0.5}"#;

/// Rays from points uniform in `[0.2, 0.95]^3`, directions uniform (fixed numbers).
fn inner_rays(n: u32) -> Vec<Ray> {
    (0..n)
        .map(|i| {
            let mut r = rng(3, i as u64);
            let o = Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 0.75 + Vec3::splat(0.2);
            Ray::new(o, uniform_sphere(r.uniform2()))
        })
        .collect()
}

fn kirchhoff_media() -> Vec<(&'static str, String)> {
    let mut v = vec![(
        "homogeneous",
        homogeneous(&format!(r#", "emission": [1, 2, 3]{SCATTER}"#)),
    )];
    let bb = blackbody_rgb(6500.0);
    v.push((
        "grid flame scale",
        cube(&format!(
            r#", "emission": [2, 4, 6], "emission_grid": "flame", "emission_mode": "scale"{SCATTER}"#
        )),
    ));
    v.push((
        "grid temperature blackbody",
        cube(&format!(
            r#", "emission": [{}, {}, {}], "emission_grid": "temperature", "emission_mode": "blackbody"{SCATTER}"#,
            LE[0] / bb.r as f64,
            LE[1] / bb.g as f64,
            LE[2] / bb.b as f64
        )),
    ));
    v
}

/// Path tracer: every sample is an unbiased estimate of `Le`; the mean of 65536 rays
/// within `Z` standard errors (from the samples) plus 1e-5 for rounding.
#[test]
fn kirchhoff_path_tracer_gives_le_everywhere() {
    for (name, medium) in kirchhoff_media() {
        let s = kirchhoff(&medium);
        let pt = PathTracer::new(100_000);
        let rays = inner_rays(65536);
        let l: Vec<[f64; 3]> = rays
            .par_iter()
            .enumerate()
            .map(|(i, ray)| {
                let mut r = rng(4, i as u64);
                pt.li(&s, ray, &mut r).to_array().map(|v| v as f64)
            })
            .collect();
        for c in 0..3 {
            let x: Vec<f64> = l.iter().map(|v| v[c]).collect();
            let (m, se) = mean_se(&x);
            eprintln!(
                "kirchhoff path {name} channel {c}: {m:.5} vs {} (se {se:.2e})",
                LE[c]
            );
            // power: the tolerance sees a 5 % bias
            assert!(Z * se < 0.05 * LE[c], "{name}: too noisy for the bound");
            assert!(
                (m - LE[c]).abs() <= Z * se + 1e-5 * LE[c],
                "{name} channel {c}: {m} vs {}",
                LE[c]
            );
        }
    }
}

/// Photon integrator: the camera estimate (emission seen directly + transmitted wall
/// emission + the beam estimate of light scattered at least once, photons from the
/// walls and from the medium) over 16 passes of 200 000 photons; batches are the passes. Tolerance: `Z`
/// batch standard errors plus 0.5 % for the kernel's truncation at the walls (as
/// tests/photon_furnace.rs, which measures it there at 0.2-0.5 %).
#[test]
fn kirchhoff_photon_gives_le_everywhere() {
    for (name, medium) in kirchhoff_media() {
        let s = kirchhoff(&medium);
        let mut opts = PhotonOptions::new(&s);
        opts.photons = 200_000;
        opts.run.seed = 7;
        let rays = inner_rays(4096);
        let mut per_pass: Vec<[f64; 3]> = Vec::new();
        passes(&s, &opts, 1, 16, |pass, est, _| {
            let l: Vec<[f32; 3]> = rays
                .par_iter()
                .enumerate()
                .map_init(scratch, |scr, (i, ray)| {
                    let mut r = Rng::keyed(&[5, pass as u64, i as u64]);
                    est.li_from(ray, Some(0), &mut r, scr).to_array()
                })
                .collect();
            let mut m = [0.0f64; 3];
            for v in &l {
                for (mc, lc) in m.iter_mut().zip(v) {
                    *mc += *lc as f64 / rays.len() as f64;
                }
            }
            per_pass.push(m);
        });
        for c in 0..3 {
            let x: Vec<f64> = per_pass.iter().map(|m| m[c]).collect();
            let (m, se) = mean_se(&x);
            eprintln!(
                "kirchhoff photon {name} channel {c}: {m:.5} vs {} ({:+.3} %, se {:.3} %)",
                LE[c],
                100.0 * (m - LE[c]) / LE[c],
                100.0 * se / LE[c]
            );
            // power: the tolerance sees a 3 % bias
            assert!(
                Z * se < 0.03 * LE[c],
                "{name}: noise too large for the bound"
            );
            assert!(
                (m - LE[c]).abs() <= Z * se + 0.005 * LE[c],
                "{name} channel {c}: {m} vs {}",
                LE[c]
            );
        }
    }
}

// ------------------------------------------------------------------------------------
// Photon emission from the medium

/// The photon power emitted per pass, summed over the paths, is an unbiased estimate of
/// the medium's emitted power `4 pi int sigma_a Le dV`: a homogeneous medium inside a
/// null sphere of radius 0.4 (sampled in the sphere's box, points outside rejected by
/// point location: `V = 4/3 pi r^3`) and the grid cube inside a null box. The mean of
/// the per-path powers within `Z` standard errors of it.
#[test]
fn photon_power_of_an_emissive_medium_is_4_pi_sigma_a_le_v() {
    let sphere = |m: &str| {
        scene(&format!(
            r#"{{
            "camera": {{"position": [0.5, 0.5, 3], "look_at": [0.5, 0.5, 0]}},
            "media": [{m}],
            "shapes": [{{"type": "sphere", "center": [0.6, 0.55, 0.5], "radius": 0.4,
                         "material": {{"type": "null"}}, "interior": "m"}}]
        }}"#
        ))
    };
    let boxed = |m: &str| {
        scene(&format!(
            r#"{{
            "camera": {{"position": [0.5, 0.5, 3], "look_at": [0.5, 0.5, 0]}},
            "media": [{m}],
            "shapes": [{{"type": "box", "min": [0.1, 0.2, 0.3], "max": [1.05, 0.9, 0.8],
                         "material": {{"type": "null"}}, "interior": "m"}}]
        }}"#
        ))
    };
    let r = 0.4f64;
    let v_box = 0.95 * 0.7 * 0.5;
    let cases = [
        (
            "homogeneous sphere",
            sphere(&homogeneous(r#", "emission": [1, 2, 3], "sigma_s": 1"#)),
            4.0 / 3.0 * PI * r.powi(3),
        ),
        (
            "grid flame in a box",
            boxed(&cube(
                r#", "emission": [2, 4, 6], "emission_grid": "flame""#,
            )),
            v_box,
        ),
    ];
    for (name, s, volume) in cases {
        assert_eq!(s.volume_emitters.len(), 1);
        let count = 200_000u64;
        let paths = LightPaths {
            count,
            seed: 11,
            max_depth: 8,
        };
        let powers: Vec<[f64; 3]> = (0..count)
            .into_par_iter()
            .map(|i| {
                let mut r = Rng::keyed(&[11, stream::PHOTON, 1, i]);
                match start_light_path(&s, &paths, &mut r) {
                    Some(st) => {
                        assert_eq!(st.medium, Some(0));
                        st.power.to_array().map(|v| v as f64 * count as f64)
                    }
                    None => [0.0; 3],
                }
            })
            .collect();
        for c in 0..3 {
            let x: Vec<f64> = powers.iter().map(|p| p[c]).collect();
            let (m, se) = mean_se(&x);
            let expected = 4.0 * PI * SIGMA_A[c] * LE[c] * volume;
            eprintln!("{name} channel {c}: {m:.5} vs {expected:.5} (se {se:.2e})");
            assert!(se < 0.01 * expected, "{name}: too noisy");
            assert!(
                (m - expected).abs() <= Z * se + 1e-5 * expected,
                "{name} channel {c}: {m} vs {expected}"
            );
        }
    }
}

// ------------------------------------------------------------------------------------
// Blackbody

/// Planck's law here, with CODATA constants (W / (sr m^3)).
fn planck(lambda_nm: f64, t: f64) -> f64 {
    let (h, c, k) = (6.626_070_15e-34, 299_792_458.0, 1.380_649e-23);
    let l = lambda_nm * 1e-9;
    2.0 * h * c * c / l.powi(5) / ((h * c / (l * k * t)).exp() - 1.0)
}

/// The peak of Planck's law by golden-section search (not Wien's law).
fn planck_peak(t: f64) -> f64 {
    let (mut a, mut b) = (1e5 / t, 1e7 / t);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..200 {
        let (x1, x2) = (b - g * (b - a), a + g * (b - a));
        if planck(x1, t) < planck(x2, t) {
            a = x1;
        } else {
            b = x2;
        }
    }
    planck(0.5 * (a + b), t)
}

/// The normalised spectrum against Planck's law divided by its searched peak, at many
/// wavelengths and temperatures. Tolerance: the renderer uses pbrt-v4's constants, which
/// differ from CODATA's by about 1e-7 relative in `c2 = h c / k`; through
/// `exp(c2 / (lambda T))` that is a relative difference of about `1e-7 x` with
/// `x = c2 / (lambda T)`, so the bound is `1e-6 max(1, x)` (10x margin).
#[test]
fn blackbody_spectrum_is_normalised_planck() {
    let c2 = 6.626_070_15e-34 * 299_792_458.0 / 1.380_649e-23;
    for t in [500.0, 1000.0, 1800.0, 2856.0, 6500.0, 20_000.0] {
        let peak = planck_peak(t);
        for l in (360..=830).step_by(10) {
            let l = l as f64;
            let a = normalized(l, t);
            let b = planck(l, t) / peak;
            let x = c2 / (l * 1e-9 * t);
            assert!(
                (a - b).abs() <= 1e-6 * x.max(1.0) * b,
                "{t} K {l} nm: {a} vs {b}"
            );
        }
    }
}

/// The RGB mapping: Planck's law computed here, integrated against the colour matching
/// functions (the one shared datum) and converted with the sRGB matrix written here,
/// gives the same channel ratios `r / g`, `b / g` as `blackbody_rgb` (1e-3 relative:
/// the table's interpolation), and the ratio of two temperatures' green channels (the
/// normalisation); then the chromaticity of 2856 K is CIE illuminant A's (0.44757,
/// 0.40745) within 0.003 (the colour matching functions' fit).
#[test]
fn blackbody_rgb_follows_planck() {
    let m = [
        [3.240_454_2, -1.537_138_5, -0.498_531_4],
        [-0.969_266_0, 1.876_010_8, 0.041_556_0],
        [0.055_643_4, -0.204_025_9, 1.057_225_2],
    ];
    let rgb_of = |t: f64| {
        let peak = planck_peak(t);
        let (mut xyz, mut yint) = ([0.0f64; 3], 0.0);
        for l in 360..=830 {
            let c = cie_xyz(l as f64);
            let b = planck(l as f64, t) / peak;
            for k in 0..3 {
                xyz[k] += b * c[k];
            }
            yint += c[1];
        }
        let xyz = xyz.map(|v| v / yint);
        let rgb = m.map(|row| row[0] * xyz[0] + row[1] * xyz[1] + row[2] * xyz[2]);
        (rgb, xyz)
    };
    let temps = [1000.0, 1500.0, 2000.0, 3000.0, 5000.0, 6500.0, 10_000.0];
    for &t in &temps {
        let (r, _) = rgb_of(t);
        let b = blackbody_rgb(t as f32);
        let rel = |a: f64, e: f64| ((a - e) / e).abs();
        assert!(
            rel(b.r as f64 / b.g as f64, r[0] / r[1]) < 1e-3,
            "{t}: r/g {b:?} vs {r:?}"
        );
        // blue is out of gamut (negative, clamped to 0) below about 2000 K
        let blue = r[2].max(0.0) / r[1];
        let got = b.b as f64 / b.g as f64;
        assert!(
            (got - blue).abs() <= 2e-3 * blue + 1e-6,
            "{t}: b/g {b:?} vs {r:?}"
        );
        let (r2, _) = rgb_of(2.0 * t);
        let b2 = blackbody_rgb(2.0 * t as f32);
        assert!(
            rel(b2.g as f64 / b.g as f64, r2[1] / r[1]) < 1e-3,
            "{t}: g(2T)/g(T)"
        );
    }
    let bb = blackbody_rgb(2856.0);
    // back to XYZ with the inverse matrix (sRGB to XYZ, D65)
    let inv = [
        [0.412_456_4, 0.357_576_1, 0.180_437_5],
        [0.212_672_9, 0.715_152_2, 0.072_175_0],
        [0.019_333_9, 0.119_192_0, 0.950_304_1],
    ];
    let v = [bb.r as f64, bb.g as f64, bb.b as f64];
    let xyz = inv.map(|row| row[0] * v[0] + row[1] * v[1] + row[2] * v[2]);
    let s = xyz[0] + xyz[1] + xyz[2];
    let (x, y) = (xyz[0] / s, xyz[1] / s);
    eprintln!("2856 K chromaticity ({x:.5}, {y:.5})");
    assert!(
        (x - 0.44757).abs() < 0.003 && (y - 0.40745).abs() < 0.003,
        "({x}, {y})"
    );
    // hotter is less red
    for w in temps.windows(2) {
        let (a, b) = (blackbody_rgb(w[0] as f32), blackbody_rgb(w[1] as f32));
        assert!(b.g / b.r > a.g / a.r, "{w:?}");
    }
}

// ------------------------------------------------------------------------------------
// Errors

fn err(json_medium: &str) -> String {
    let json = format!(
        r#"{{"camera": {{"position": [0, 0, 3], "look_at": [0, 0, 0]}}, "media": [{json_medium}]}}"#
    );
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("test.json");
    match hashbeam::scene::Scene::from_json(&json, &file) {
        Ok(_) => panic!("accepted: {json_medium}"),
        Err(e) => e.to_string(),
    }
}

fn check_err(json_medium: &str, parts: &[&str]) {
    let msg = err(json_medium);
    eprintln!("{msg}");
    assert!(msg.contains("test.json"), "no file: {msg}");
    for p in parts {
        assert!(msg.contains(p), "message lacks `{p}`: {msg}");
    }
}

#[test]
fn bad_emission_fields_name_the_field() {
    check_err(
        &homogeneous(r#", "emission": [1, -2, 3]"#),
        &["media[0].emission", "-2"],
    );
    check_err(
        r#"{"name": "m", "type": "homogeneous", "sigma_s": 1, "emission": 1}"#,
        &["media[0].emission", "sigma_a"],
    );
    check_err(
        &homogeneous(r#", "emission": 1, "emission_grid": "flame""#),
        &["media[0].emission_grid"],
    );
    check_err(
        &cube(r#", "emission_grid": "heat""#),
        &["media[0].emission_grid", "heat"],
    );
    check_err(
        &cube(r#", "emission_mode": "blackbody""#),
        &["media[0].emission_mode"],
    );
    check_err(
        &cube(r#", "emission_grid": "flame", "emission_mode": "kelvin""#),
        &["emission_mode"],
    );
}

/// The reverse photon integrator does not collect volume emission: it refuses, naming
/// the emissive medium's field.
#[test]
fn reverse_refuses_emissive_media() {
    use hashbeam::integrator::progressive::NoSink;
    use hashbeam::integrator::reverse::{ReverseOptions, render};
    let s = slab(&homogeneous(r#", "emission": [1, 2, 3]"#));
    let opts = ReverseOptions::new(&s);
    let e = render(&s, &opts, &mut NoSink)
        .err()
        .expect("refused")
        .to_string();
    assert!(
        e.contains("media[0].emission") && e.contains("reverse"),
        "{e}"
    );
}

/// `hashbeam info` on the shipped fire scene names the medium's emission (the grid, the
/// mode, the scale) and lists the emissive medium among the photon sources with its
/// selection probability; the lights show both their next-event and photon
/// probabilities.
#[test]
fn info_reports_the_emission_and_the_photon_sources() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_hashbeam"))
        .args(["info", root.join("scenes/fire.json").to_str().unwrap()])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}");
    assert!(
        out.contains("emits Le = blackbody of grid `temperature` (kelvin)"),
        "{out}"
    );
    assert!(out.contains("volume emitters 1"), "{out}");
    assert!(
        out.contains("medium `fire`") && out.contains("(photons)"),
        "{out}"
    );
    assert!(out.contains("(next-event)"), "{out}");
}
