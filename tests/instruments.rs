//! Measuring instruments (issue 15): the orthographic camera, the sensors read by both
//! integrators, the photon tallies, and the standard errors the sensors report. Every
//! reference is a closed form or a 1D quadrature of one; tolerances come from the
//! estimators' own noise (see tests/README.md, "Measuring instruments").

mod common;

use common::{render_path, scene};
use hashbeam::integrator::Integrator;
use hashbeam::integrator::lightpath::LightPaths;
use hashbeam::integrator::measure::{MeasureOptions, Measurement, Reading, measure};
use hashbeam::integrator::progressive::{Cancel, NoSink};
use hashbeam::integrator::tally::tally_pass;
use hashbeam::scene::Scene;
use std::path::Path;

/// Reads the sensors of `s` with `integrator`: `units` samples (path) or passes
/// (photon, `photons` each).
fn read(s: &Scene, integrator: Integrator, units: u32, photons: u64, seed: u64) -> Measurement {
    let mut o = MeasureOptions::new(s, integrator, units);
    o.photon.photons = photons;
    o.run_mut().seed = seed;
    let m = measure(s, &o, &mut NoSink).unwrap_or_else(|e| panic!("{e}"));
    assert!(!m.cancelled);
    m
}

/// `|estimate - reference| <= k se + rel * reference` in every channel, and the standard
/// error below `max_rel_se` of the reference (so the check has power).
fn check(r: &Reading, want: f64, k: f64, rel: f64, max_rel_se: f64) {
    for c in 0..3 {
        let (e, se) = (r.estimate[c], r.std_error[c]);
        assert!(se.is_finite(), "{}: no standard error", r.name);
        assert!(
            (e - want).abs() <= k * se + rel * want.abs(),
            "{} channel {c}: {e} ± {se} vs {want}",
            r.name
        );
        assert!(
            se <= max_rel_se * want.abs(),
            "{} channel {c}: se {se} too large for {want}",
            r.name
        );
    }
}

// ---------------------------------------------------------------------------------
// Orthographic camera

/// An emitting quad seen by an orthographic camera of view width 2 on 8x8 pixels (a
/// pixel is a 0.25 square): the quad covers columns 1..=5 (1 and 5 half) and rows
/// 2..=5 (2 and 5 half), so pixel `(i, j)` has the closed-form coverage
/// `c = cx(i) cy(j)` and its mean is `Le c` with the binomial standard error
/// `Le sqrt(c (1 - c) / spp)`.
#[test]
fn orthographic_pixels_have_the_closed_form_coverage_of_an_emitting_quad() {
    let s = scene(
        r#"{
        "camera": {"type": "orthographic", "width": 2, "position": [0, 0, 5],
                   "look_at": [0, 0, 0], "resolution": [8, 8]},
        "shapes": [{"type": "quad", "corner": [-0.625, -0.375, 0], "edge_u": [1, 0, 0],
                    "edge_v": [0, 0.75, 0], "emission": 1.5, "two_sided": true}]
    }"#,
    );
    let spp = 256;
    let film = render_path(&s, spp, 3, None);
    let cover = |i: u32, lo: u32, hi: u32| -> f64 {
        if i == lo || i == hi {
            0.5
        } else if i > lo && i < hi {
            1.0
        } else {
            0.0
        }
    };
    let mut partial = 0;
    for j in 0..8 {
        for i in 0..8 {
            let c = cover(i, 1, 5) * cover(j, 2, 5);
            let want = 1.5 * c;
            let got = film.pixel(i, j).g as f64;
            let se = 1.5 * (c * (1.0 - c) / spp as f64).sqrt();
            if se == 0.0 {
                assert!(
                    (got - want).abs() <= 1e-5,
                    "pixel ({i}, {j}): {got} vs {want}"
                );
            } else {
                partial += 1;
                assert!(
                    (got - want).abs() <= 5.0 * se,
                    "pixel ({i}, {j}): {got} vs {want} ± {se}"
                );
            }
        }
    }
    assert_eq!(partial, 4 + 2 * 3 + 2 * 2, "edge and corner pixels");
}

const SLAB: &str = r#"
    "media": [{"name": "ink", "type": "homogeneous", "sigma_a": [0.7, 0.3, 1.1], "sigma_s": 0}],
    "shapes": [
        {"type": "box", "min": [-3, -3, 1], "max": [3, 3, 2], "material": {"type": "null"},
         "interior": "ink"},
        {"type": "quad", "corner": [-4, -4, 0], "edge_u": [8, 0, 0], "edge_v": [0, 8, 0],
         "emission": 2, "two_sided": true}
    ]"#;

/// The per-sample estimator of `Le T_c` through a purely absorbing homogeneous medium:
/// the free flight escapes with probability `P = mean_c T_c` and then weighs `T_c / P`,
/// so a sample is `Le T_c / P` or 0 and its variance `(Le T_c)^2 (1 / P - 1)`.
fn slab_sample_se(le: f64, sig: [f64; 3], d: f64, c: usize, n: f64) -> f64 {
    let t = sig.map(|s| (-s * d).exp());
    let p = (t[0] + t[1] + t[2]) / 3.0;
    le * t[c] * ((1.0 / p - 1.0) / n).sqrt()
}

const SIG: [f64; 3] = [0.7, 0.3, 1.1];

/// Parallel rays through a uniform slab (thickness `d = 1`, purely absorbing, RGB
/// `sigma_t`) onto an emitter of radiance `Le = 2`: every pixel's mean is
/// `Le exp(-sigma_t d)`; each pixel within 5 standard errors of the exact per-sample
/// variance ([`slab_sample_se`]) and the mean over all 48 pixels within 5 of its own
/// (about 1 % here). The same slab seen by a perspective camera is darker at the
/// corners (longer paths: 24 % in the red channel), so the test sees the projection.
#[test]
fn orthographic_rays_see_the_same_transmittance_through_a_slab() {
    let want = SIG.map(|s| 2.0 * (-s).exp());
    let spp = 256;
    let ortho = scene(&format!(
        r#"{{"camera": {{"type": "orthographic", "width": 4, "position": [0, 0, 5],
              "look_at": [0, 0, 0], "resolution": [8, 6]}}, {SLAB}}}"#
    ));
    let film = render_path(&ortho, spp, 1, None);
    let mut sum = [0.0f64; 3];
    for j in 0..6 {
        for i in 0..8 {
            let p = film.pixel(i, j).to_array();
            for c in 0..3 {
                let se = slab_sample_se(2.0, SIG, 1.0, c, spp as f64);
                let v = p[c] as f64;
                sum[c] += v;
                assert!(
                    (v - want[c]).abs() <= 5.0 * se,
                    "pixel ({i}, {j}) {c}: {v} vs {}",
                    want[c]
                );
            }
        }
    }
    for c in 0..3 {
        let se = slab_sample_se(2.0, SIG, 1.0, c, 48.0 * spp as f64);
        let mean = sum[c] / 48.0;
        assert!(
            (mean - want[c]).abs() <= 5.0 * se,
            "mean {c}: {mean} vs {}",
            want[c]
        );
        assert!(5.0 * se < 0.05 * want[c]);
    }
    let persp = scene(&format!(
        r#"{{"camera": {{"fov": 60, "position": [0, 0, 5], "look_at": [0, 0, 0],
              "resolution": [8, 6]}}, {SLAB}}}"#
    ));
    let film = render_path(&persp, spp, 1, None);
    let corners: f64 = [(0, 0), (7, 0), (0, 5), (7, 5)]
        .iter()
        .map(|&(i, j)| film.pixel(i, j).r as f64)
        .sum::<f64>()
        / 4.0;
    assert!(
        corners < 0.9 * want[0],
        "perspective corners {corners} vs {}",
        want[0]
    );
}

// ---------------------------------------------------------------------------------
// Sensors

/// A radiance meter looking at the emitter through the slab, along the normal and at
/// 30 degrees to it: `Le exp(-sigma_t d / cos)`, both integrators (path tracer: within
/// 4.5 reported standard errors, below 3 % of the value; the photon integrator's
/// transmittance is exact in homogeneous media: rounding tolerance, zero error).
#[test]
fn radiance_meter_sees_the_slab_transmittance() {
    let s = scene(&format!(
        r#"{{"camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0]}}, {SLAB},
            "sensors": [
              {{"name": "normal", "type": "radiance", "position": [0, 0, 3], "direction": [0, 0, -1]}},
              {{"name": "oblique", "type": "radiance", "position": [0, 0, 3],
                "direction": [0.5, 0, -0.8660254]}}
            ]}}"#
    ));
    for (integrator, units) in [(Integrator::Path, 4000), (Integrator::Photon, 4)] {
        let m = read(&s, integrator, units, 2000, 7);
        for (r, cos) in m.readings.iter().zip([1.0f64, 0.866_025_4]) {
            for (c, sig) in SIG.into_iter().enumerate() {
                let want = 2.0 * (-sig / cos).exp();
                let (e, se) = (r.estimate[c], r.std_error[c]);
                assert!(
                    (e - want).abs() <= 4.5 * se + 1e-5 * want && se <= 0.03 * want,
                    "{integrator} {}: {e} ± {se} vs {want}",
                    r.name
                );
                if integrator == Integrator::Photon {
                    assert!(se <= 1e-6 * want, "{integrator}: exact transmittance");
                }
            }
        }
    }
}

/// A point light of intensity `I = 3` at height `h = 1` above a disk patch of radius
/// `R = 0.5` facing it: the irradiance averaged over the patch is
/// `1/(pi R^2) int I cos / r^2 dA = 2 I (1 - h / sqrt(h^2 + R^2)) / R^2`; the same patch
/// facing away reads 0 exactly.
#[test]
fn irradiance_meter_from_a_point_light() {
    let s = scene(
        r#"{"camera": {"position": [0, -3, 1], "look_at": [0, 0, 0]},
            "lights": [{"type": "point", "position": [0, 0, 1], "intensity": 3}],
            "sensors": [
              {"name": "up", "type": "irradiance", "center": [0, 0, 0], "normal": [0, 0, 1], "radius": 0.5},
              {"name": "down", "type": "irradiance", "center": [0, 0, 0], "normal": [0, 0, -1], "radius": 0.5}
            ]}"#,
    );
    let (i, h, r) = (3.0f64, 1.0f64, 0.5f64);
    let want = 2.0 * i * (1.0 - h / (h * h + r * r).sqrt()) / (r * r);
    for (integrator, units) in [(Integrator::Path, 4000), (Integrator::Photon, 16)] {
        let m = read(&s, integrator, units, 20_000, 11);
        check(&m.readings[0], want, 4.5, 1e-5, 0.02);
        assert_eq!(m.readings[1].estimate, [0.0; 3], "{integrator}: back side");
    }
}

/// The same light above a square patch of side `2a = 1` (a parallelogram sensor, its
/// edges in the order that puts the front normal up): `int I cos / r^2 dA = I Omega`, the
/// square's solid angle from the light `Omega = 4 asin(a^2 / (a^2 + h^2))`, so the mean
/// irradiance is `I Omega / (2a)^2`; a sheared parallelogram of the same corners' plane
/// with its edges swapped faces away and reads 0.
#[test]
fn irradiance_meter_on_a_parallelogram_patch() {
    let s = scene(
        r#"{"camera": {"position": [0, -3, 1], "look_at": [0, 0, 0]},
            "lights": [{"type": "point", "position": [0, 0, 1], "intensity": 3}],
            "sensors": [
              {"type": "irradiance", "corner": [-0.5, -0.5, 0], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0]},
              {"type": "irradiance", "corner": [-0.5, -0.5, 0], "edge_u": [0.2, 1, 0], "edge_v": [1, 0, 0]}
            ]}"#,
    );
    let (i, h, a) = (3.0f64, 1.0f64, 0.5f64);
    let omega = 4.0 * (a * a / (a * a + h * h)).asin();
    let want = i * omega / (4.0 * a * a);
    for (integrator, units) in [(Integrator::Path, 4000), (Integrator::Photon, 16)] {
        let m = read(&s, integrator, units, 20_000, 13);
        check(&m.readings[0], want, 4.5, 1e-5, 0.02);
        assert_eq!(m.readings[1].estimate, [0.0; 3], "{integrator}: back side");
    }
}

/// An irradiance meter on a named shape (`"shape"`, Mitsuba's irradiancemeter attached
/// to a shape): the patch is the whole of the shape, found through its transform. A
/// unit-square quad made in the xy-plane and rotated by -90 degrees about x (its normal
/// +z turned to +y) and moved up by 2, under a point light 1 above its centre, reads the
/// closed form of the parallelogram test; its back (`"side": "back"`) sees only the
/// quad's own underside and reads 0 exactly. In a second scene a black disk shape of
/// radius 0.5, 1 below a point light, with the patch lifted by an explicit `offset` of
/// 0.001 (so `h = 0.999`), reads the disk formula of `irradiance_meter_from_a_point_light`.
#[test]
fn irradiance_meter_on_a_named_shape() {
    let s = scene(
        r#"{"camera": {"position": [0, 2, 4], "look_at": [0, 2, 0]},
            "shapes": [
              {"name": "tile", "type": "quad", "corner": [-0.5, -0.5, 0], "edge_u": [1, 0, 0],
               "edge_v": [0, 1, 0], "material": {"type": "diffuse", "albedo": 0},
               "transform": {"rotate": [-90, 0, 0], "translate": [0, 2, 0]}}
            ],
            "lights": [{"type": "point", "position": [0, 3, 0], "intensity": 3}],
            "sensors": [
              {"name": "front", "type": "irradiance", "shape": "tile"},
              {"name": "back", "type": "irradiance", "shape": "tile", "side": "back"}
            ]}"#,
    );
    let (i, h, a) = (3.0f64, 1.0f64, 0.5f64);
    let omega = 4.0 * (a * a / (a * a + h * h)).asin();
    let want = i * omega / (4.0 * a * a);
    let d = r#"{"camera": {"position": [0, 0, 4], "look_at": [0, 0, 0]},
            "shapes": [
              {"name": "plate", "type": "disk", "center": [0, 0, 0], "normal": [0, 0, 1],
               "radius": 0.5, "material": {"type": "diffuse", "albedo": 0}}
            ],
            "lights": [{"type": "point", "position": [0, 0, 1], "intensity": 3}],
            "sensors": [{"name": "plate", "type": "irradiance", "shape": "plate", "offset": 0.001}]}"#;
    let disk = scene(d);
    let (r, h_disk) = (0.5f64, 1.0f64 - 0.001);
    let want_disk = 2.0 * i * (1.0 - h_disk / (h_disk * h_disk + r * r).sqrt()) / (r * r);
    for (integrator, units) in [(Integrator::Path, 4000), (Integrator::Photon, 16)] {
        let m = read(&s, integrator, units, 20_000, 17);
        check(&m.readings[0], want, 4.5, 1e-5, 0.02);
        assert_eq!(m.readings[1].estimate, [0.0; 3], "{integrator}: back side");
        let m = read(&disk, integrator, units, 20_000, 19);
        check(&m.readings[0], want_disk, 4.5, 1e-5, 0.02);
    }
}

/// The fields of an irradiance meter on a shape are checked, naming the field: an
/// unknown name (the known ones listed), a name two shapes share, a shape with no one
/// flat patch (a box, a sphere), a negative offset, and a field of another patch kind.
#[test]
fn irradiance_meter_on_a_shape_fields_are_checked() {
    let sensor = |s: &str| {
        err(&format!(
            r#"{{"camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0]}},
                "shapes": [
                  {{"name": "a", "type": "quad", "corner": [0, 0, 0], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0], "material": {{"type": "diffuse"}}}},
                  {{"name": "twin", "type": "quad", "corner": [0, 0, 1], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0], "material": {{"type": "diffuse"}}}},
                  {{"name": "twin", "type": "quad", "corner": [0, 0, 2], "edge_u": [1, 0, 0], "edge_v": [0, 1, 0], "material": {{"type": "diffuse"}}}},
                  {{"name": "crate", "type": "box", "min": [3, 3, 3], "max": [4, 4, 4], "material": {{"type": "diffuse"}}}},
                  {{"name": "ball", "type": "sphere", "center": [-3, 0, 0], "radius": 1, "material": {{"type": "diffuse"}}}}
                ],
                "sensors": [{s}]}}"#
        ))
    };
    let e = sensor(r#"{"type": "irradiance", "shape": "b"}"#);
    assert!(
        e.contains("sensors[0].shape") && e.contains("`b`") && e.contains("crate"),
        "{e}"
    );
    let e = sensor(r#"{"type": "irradiance", "shape": "twin"}"#);
    assert!(
        e.contains("sensors[0].shape") && e.contains("exactly one") && e.contains("2 shapes"),
        "{e}"
    );
    let e = sensor(r#"{"type": "irradiance", "shape": "crate"}"#);
    assert!(
        e.contains("sensors[0].shape") && e.contains("quad or disk") && e.contains("box"),
        "{e}"
    );
    let e = sensor(r#"{"type": "irradiance", "shape": "ball"}"#);
    assert!(
        e.contains("sensors[0].shape") && e.contains("sphere"),
        "{e}"
    );
    let e = sensor(r#"{"type": "irradiance", "shape": "a", "offset": -1}"#);
    assert!(e.contains("sensors[0].offset") && e.contains(">= 0"), "{e}");
    let e = sensor(r#"{"type": "irradiance", "shape": "a", "radius": 1}"#);
    assert!(
        e.contains("sensors[0].radius") && e.contains("on a shape"),
        "{e}"
    );
    let e = sensor(
        r#"{"type": "irradiance", "center": [0, 0, 0], "normal": [0, 0, 1], "radius": 1, "side": "back"}"#,
    );
    assert!(e.contains("sensors[0].side"), "{e}");
}

/// An isotropic point source of power `Phi = 4 pi I` (`I = 2`) in a purely absorbing
/// medium (`sigma_a = 0.5`, filling the scene): the fluence is
/// `Phi exp(-sigma_t s) / (4 pi s^2)`; a probe ball of radius `rho = 0.25` at `r = 1.5`
/// reads its average over the ball, `1/V int f(s) A(s) ds` with
/// `A(s) = pi s (rho^2 - (r - s)^2) / r` the area of the sphere of radius `s` about the
/// source inside the ball (Gauss-Legendre quadrature).
#[test]
fn fluence_meter_of_a_point_source_in_an_absorbing_medium() {
    let s = scene(
        r#"{"camera": {"position": [0, 0, 3], "look_at": [0, 0, 0]},
            "media": [{"name": "ink", "type": "homogeneous", "sigma_a": 0.5, "sigma_s": 0}],
            "medium": "ink",
            "lights": [{"type": "point", "position": [0, 0, 0], "intensity": 2}],
            "sensors": [{"name": "probe", "type": "fluence", "center": [1.5, 0, 0], "radius": 0.25}]}"#,
    );
    assert_eq!(
        s.sensors[0].medium,
        Some(0),
        "the probe is in the global medium"
    );
    let (i, sig, r, rho) = (2.0f64, 0.5f64, 1.5f64, 0.25f64);
    let v = 4.0 / 3.0 * std::f64::consts::PI * rho.powi(3);
    let f = |x: f64| i * (-sig * x).exp() / (x * x);
    let area = |x: f64| std::f64::consts::PI * x * (rho * rho - (r - x) * (r - x)) / r;
    let want = common::photon::gauss_legendre(r - rho, r + rho, 64, |x| f(x) * area(x)) / v;
    // the ball average differs from the centre's fluence: the test sees the geometry
    assert!((want - f(r)).abs() > 1e-3 * want);
    for (integrator, units) in [(Integrator::Path, 4000), (Integrator::Photon, 16)] {
        let m = read(&s, integrator, units, 50_000, 5);
        check(&m.readings[0], want, 4.5, 1e-5, 0.03);
    }
}

/// The reported standard errors are right: over 40 seeds the spread of the estimates
/// matches the root mean square of the reported standard errors (ratio in [0.7, 1.4]:
/// about 3 sigma of the ratio's sampling error for 40 seeds; a standard error wrong by
/// 2x fails), for the path tracer (samples as batches) and the photon integrator
/// (passes as batches).
#[test]
fn standard_errors_match_the_spread_over_seeds() {
    let s = scene(
        r#"{"camera": {"position": [0, -3, 1], "look_at": [0, 0, 0]},
            "lights": [{"type": "point", "position": [0, 0, 1], "intensity": 3}],
            "sensors": [{"type": "irradiance", "center": [0, 0, 0], "normal": [0, 0, 1], "radius": 0.5}]}"#,
    );
    for (integrator, units) in [(Integrator::Path, 100), (Integrator::Photon, 8)] {
        let seeds = 40;
        let mut est = Vec::new();
        let mut se2 = 0.0;
        for seed in 0..seeds {
            let m = read(&s, integrator, units, 2000, 1000 + seed);
            est.push(m.readings[0].estimate[1]);
            se2 += m.readings[0].std_error[1].powi(2);
        }
        let n = seeds as f64;
        let mean = est.iter().sum::<f64>() / n;
        let sd = (est.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let ratio = sd / (se2 / n).sqrt();
        assert!(
            (0.7..=1.4).contains(&ratio),
            "{integrator}: spread {sd} vs reported {} (ratio {ratio})",
            (se2 / n).sqrt()
        );
    }
}

/// Readings do not depend on the thread count.
#[test]
fn readings_are_the_same_for_any_thread_count() {
    let s = scene(
        r#"{"camera": {"position": [0, -3, 1], "look_at": [0, 0, 0]},
            "media": [{"name": "fog", "type": "homogeneous", "sigma_a": 0.1, "sigma_s": 0.4}],
            "medium": "fog",
            "lights": [{"type": "point", "position": [0, 0, 1], "intensity": 3}],
            "shapes": [{"type": "quad", "corner": [-2, -2, -0.5], "edge_u": [4, 0, 0],
                        "edge_v": [0, 4, 0], "material": {"type": "diffuse", "albedo": 0.5}}],
            "sensors": [
              {"type": "irradiance", "center": [0, 0, 0], "normal": [0, 0, 1], "radius": 0.5},
              {"type": "fluence", "center": [0.5, 0, 0.5], "radius": 0.3},
              {"type": "radiance", "position": [0, 0, 0.5], "direction": [0, 0, -1]}
            ]}"#,
    );
    for (integrator, units) in [(Integrator::Path, 64), (Integrator::Photon, 3)] {
        let mut o = MeasureOptions::new(&s, integrator, units);
        o.photon.photons = 5000;
        let mut a = o.clone();
        a.run_mut().threads = Some(1);
        let mut b = o;
        b.run_mut().threads = Some(3);
        let ra = measure(&s, &a, &mut NoSink).unwrap().readings;
        let rb = measure(&s, &b, &mut NoSink).unwrap().readings;
        assert_eq!(ra, rb, "{integrator}");
        assert!(
            ra.iter().all(|r| r.estimate[0] > 0.0),
            "{integrator}: {ra:?}"
        );
    }
}

// ---------------------------------------------------------------------------------
// Photon tallies

/// Batch mean and its standard error of per-pass fractions.
fn mean_se(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (v / n).sqrt())
}

/// A point light at the centre of a purely absorbing sphere (`sigma_t = 1.3`, `R = 1`):
/// the fraction of photons absorbed in it is `1 - exp(-sigma_t R)`, and none scatters.
#[test]
fn tally_absorbed_fraction_in_an_absorbing_sphere() {
    let s = scene(
        r#"{"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
            "media": [{"name": "ink", "type": "homogeneous", "sigma_a": 1.3, "sigma_s": 0}],
            "shapes": [{"type": "sphere", "radius": 1, "material": {"type": "null"}, "interior": "ink"}],
            "lights": [{"type": "point", "position": [0, 0, 0], "intensity": 1}]}"#,
    );
    let paths = LightPaths {
        count: 20_000,
        seed: 2,
        max_depth: 64,
    };
    let mut frac = Vec::new();
    for pass in 1..=8 {
        let t = tally_pass(&s, &paths, pass, &Cancel::new()).unwrap();
        assert_eq!(t.media[0].collisions.events, 0);
        frac.push(t.media[0].absorbed.events as f64 / t.paths as f64);
    }
    let (m, se) = mean_se(&frac);
    let want = 1.0 - (-1.3f64).exp();
    assert!((m - want).abs() <= 4.5 * se, "{m} ± {se} vs {want}");
    assert!(se < 0.005 * want);
}

/// A grey scattering medium of albedo `a = 0.6` (`sigma_t = 1`) filling a sphere of 30
/// mean free paths around a point light (an infinite medium for a photon that collides
/// `1 / (1 - a) = 2.5` times on average): the mean number of scattering events per
/// photon is `a / (1 - a) = 1.5`, and every photon is absorbed in it.
#[test]
fn tally_mean_scattering_events_in_an_infinite_medium() {
    let s = scene(
        r#"{"camera": {"position": [0, 0, 50], "look_at": [0, 0, 0]},
            "media": [{"name": "fog", "type": "homogeneous", "sigma_a": 0.4, "sigma_s": 0.6}],
            "shapes": [{"type": "sphere", "radius": 30, "material": {"type": "null"}, "interior": "fog"}],
            "lights": [{"type": "point", "position": [0, 0, 0], "intensity": 1}]}"#,
    );
    let paths = LightPaths {
        count: 20_000,
        seed: 4,
        max_depth: 100_000,
    };
    let mut per_photon = Vec::new();
    for pass in 1..=8 {
        let t = tally_pass(&s, &paths, pass, &Cancel::new()).unwrap();
        let m = &t.media[0];
        assert_eq!(m.absorbed.events, t.paths, "every photon is absorbed");
        assert_eq!(m.roulette, t.paths, "absorbed at a collision");
        per_photon.push(m.scattered() as f64 / t.paths as f64);
    }
    let (m, se) = mean_se(&per_photon);
    let want = 0.6 / 0.4;
    assert!((m - want).abs() <= 4.5 * se, "{m} ± {se} vs {want}");
    assert!(se < 0.01 * want);
}

// ---------------------------------------------------------------------------------
// Scene-file and option errors

fn err(json: &str) -> String {
    match Scene::from_json(json, Path::new("e.json")) {
        Ok(_) => panic!("accepted: {json}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn camera_and_sensor_fields_are_checked() {
    let cam = |c: &str| {
        err(&format!(
            r#"{{"camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0], {c}}}}}"#
        ))
    };
    let e = cam(r#""type": "orthographic", "width": 2, "fov": 30"#);
    assert!(
        e.contains("camera.fov") && e.contains("orthographic"),
        "{e}"
    );
    let e = cam(r#""width": 2"#);
    assert!(
        e.contains("camera.width") && e.contains("perspective"),
        "{e}"
    );
    let e = cam(r#""type": "orthographic""#);
    assert!(e.contains("camera.width") && e.contains("missing"), "{e}");
    let e = cam(r#""type": "orthographic", "width": -1"#);
    assert!(e.contains("camera.width") && e.contains("-1"), "{e}");
    let e = cam(r#""type": "fisheye""#);
    assert!(e.contains("fisheye") && e.contains("e.json:1:"), "{e}");
    let sensor = |s: &str| {
        err(&format!(
            r#"{{"camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0]}}, "sensors": [{s}]}}"#
        ))
    };
    let e = sensor(r#"{"type": "radiance", "position": [0, 0, 0]}"#);
    assert!(
        e.contains("sensors[0].direction") && e.contains("missing"),
        "{e}"
    );
    let e = sensor(
        r#"{"type": "radiance", "position": [0, 0, 0], "direction": [0, 0, 1], "radius": 1}"#,
    );
    assert!(
        e.contains("sensors[0].radius") && e.contains("radiance"),
        "{e}"
    );
    let e = sensor(r#"{"type": "fluence", "center": [0, 0, 0], "radius": 0}"#);
    assert!(e.contains("sensors[0].radius") && e.contains("> 0"), "{e}");
    let e =
        sensor(r#"{"type": "irradiance", "center": [0, 0, 0], "normal": [0, 0, 0], "radius": 1}"#);
    assert!(
        e.contains("sensors[0].normal") && e.contains("non-zero"),
        "{e}"
    );
    let e = sensor(r#"{"type": "fluence", "center": [0, 0, 0], "radius": 1, "medium": "fog"}"#);
    assert!(e.contains("sensors[0].medium") && e.contains("fog"), "{e}");
}

#[test]
fn measure_refuses_what_it_cannot_do() {
    let plain = scene(r#"{"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]}}"#);
    let o = MeasureOptions::new(&plain, Integrator::Path, 8);
    let e = measure(&plain, &o, &mut NoSink).unwrap_err().to_string();
    assert!(e.contains("sensors") && e.contains("none"), "{e}");
    let s = scene(
        r#"{"camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]},
            "sensors": [{"type": "fluence", "center": [0, 0, 0], "radius": 1}]}"#,
    );
    let o = MeasureOptions::new(&s, Integrator::Photon, 1);
    let e = measure(&s, &o, &mut NoSink).unwrap_err().to_string();
    assert!(
        e.contains("run.passes") && e.contains("standard error"),
        "{e}"
    );
    let o = MeasureOptions::new(&s, Integrator::Reverse, 8);
    let e = measure(&s, &o, &mut NoSink).unwrap_err().to_string();
    assert!(e.contains("integrator") && e.contains("reverse"), "{e}");
}

/// The README's example scene measures with both integrators, and they agree: within
/// 5 combined standard errors plus 10 % (the photon radiance meter's kernel bias; the
/// irradiance and fluence tallies are unbiased).
#[test]
fn shipped_meters_scene_measures() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/instruments/meters.json");
    let s = Scene::load(&file).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(s.sensors.len(), 3);
    let a = read(&s, Integrator::Path, 400, 0, 1);
    let b = read(&s, Integrator::Photon, 8, 20_000, 1);
    for (x, y) in a.readings.iter().zip(&b.readings) {
        for c in 0..3 {
            let (e1, s1, e2, s2) = (x.estimate[c], x.std_error[c], y.estimate[c], y.std_error[c]);
            assert!(
                e1 > 0.0 && e2 > 0.0 && s1.is_finite() && s2.is_finite(),
                "{x:?} {y:?}"
            );
            let tol = 5.0 * (s1 * s1 + s2 * s2).sqrt() + 0.1 * e1;
            assert!(
                (e1 - e2).abs() <= tol,
                "{}: path {e1} ± {s1}, photon {e2} ± {s2}",
                x.name
            );
        }
    }
}

/// `hashbeam measure` end to end: the table on stdout, the JSON written by `-o` (one
/// reading per sensor with estimate and standard error), and the flags of the other
/// integrator refused, naming the flag.
#[test]
fn measure_cli_prints_and_writes_the_readings() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.json");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/instruments/meters.json");
    let run = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_hashbeam"))
            .arg("measure")
            .arg(&scene)
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&[
        "--samples",
        "50",
        "--seed",
        "3",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    for name in ["eye", "floor", "probe", "50 batches (path), seed 3"] {
        assert!(stdout.contains(name), "{stdout}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let r = v["readings"].as_array().unwrap();
    assert_eq!(r.len(), 3);
    assert_eq!(r[1]["kind"], "irradiance");
    assert_eq!(r[2]["batches"], 50);
    assert!(r[0]["std_error"][0].as_f64().unwrap() > 0.0);
    let o = run(&["--integrator", "photon", "--samples", "8"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && e.contains("--samples"), "{e}");
    let o = run(&[
        "--passes",
        "1",
        "--integrator",
        "photon",
        "--photons",
        "100",
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("--passes") && e.contains("at least 2"),
        "{e}"
    );
}

/// The reverse photon integrator's radius rule follows a pixel's angular size, which an
/// orthographic camera does not have: such a scene is refused naming `camera.type`.
#[test]
fn reverse_refuses_an_orthographic_camera() {
    use hashbeam::integrator::reverse::{self, ReverseOptions};
    let s = scene(
        r#"{
        "camera": {"type": "orthographic", "width": 2, "position": [0, 0, 5],
                   "look_at": [0, 0, 0], "resolution": [8, 8]},
        "shapes": [{"type": "quad", "corner": [-0.5, -0.5, 0], "edge_u": [1, 0, 0],
                    "edge_v": [0, 1, 0], "material": {"type": "diffuse", "albedo": 0.5}}],
        "lights": [{"type": "point", "position": [0, 0, 2], "intensity": 1}]
    }"#,
    );
    let opts = ReverseOptions::new(&s);
    let Err(e) = reverse::render(&s, &opts, &mut NoSink) else {
        panic!("an orthographic camera was accepted by the reverse integrator");
    };
    let e = e.to_string();
    assert!(
        e.contains("camera.type") && e.contains("orthographic"),
        "{e}"
    );
}
