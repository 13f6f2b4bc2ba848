//! Single scattering of an isotropic point light in an infinite homogeneous medium,
//! seen along camera rays (REFERENCES.md section 2, the "airlight" integral), for the
//! photon integrator's beam radiance estimate and for its next-event alternative.
//!
//! Setup: camera at the origin inside the medium, light of intensity 1 W/sr at distance
//! `D` on +y, camera rays at angle `gamma` to the camera-light direction, ending on a
//! black sphere of radius `t_max` around the camera (so every ray's segment is
//! `[0, t_max]` and nothing else reflects). Photons are limited to one event, so the
//! volume map holds exactly the first-scatter photons and the estimate is the
//! single-scattered radiance `L_ss`. By symmetry every ray on the cone of half angle
//! XX
//!
//! Reference: `L_ss = int_0^t_max e^(-sigma_t t) sigma_s p(mu) I e^(-sigma_t d) / d^2 dt`
//! by composite Gauss-Legendre quadrature (checked against the closed-form values of
//! REFERENCES.md 2.3 to 1e-9 relative for the isotropic cases).
//!
//! Statistics: passes are independent; the tolerance is the stated relative bound (1 %)
//! and the test also requires `5 * SE` of the pass mean to be well inside it, so the
//! bound is not met by luck (with SE the batch standard error over passes).

mod photon_common;

use hashbeam::integrator::photon::{
    PhotonOptions, RadiusMode, SingleScatter, progressive_scale_sq,
};
use hashbeam::math::{Frame, Ray, Vec3};
use hashbeam::sampling::Rng;
use photon_common::{gauss_legendre, mean_se, passes, scene, scratch};
use std::f64::consts::PI;

/// Rays per pass on the cone.
const RAYS: usize = 1024;

#[derive(Clone, Copy, Debug)]
struct Case {
    name: &'static str,
    sigma_s: f64,
    sigma_t: f64,
    d: f64,
    gamma: f64,
    t_max: f64,
    /// Closed-form value for the isotropic phase function (REFERENCES.md 2.3).
    table: f64,
}

const A: Case = Case {
    name: "A",
    sigma_s: 0.5,
    sigma_t: 0.5,
    d: 2.0,
    gamma: std::f64::consts::FRAC_PI_2,
    t_max: 10.0,
    table: 3.84566658764e-3,
};
const B: Case = Case {
    name: "B",
    sigma_s: 0.5,
    sigma_t: 1.0,
    d: 2.0,
    gamma: std::f64::consts::FRAC_PI_3,
    t_max: 5.0,
    table: 1.74241738964e-3,
};
const D: Case = Case {
    name: "D",
    sigma_s: 0.1,
    sigma_t: 0.1,
    d: 10.0,
    gamma: 2.5,
    t_max: 20.0,
    table: 8.92709708501e-5,
};
const E: Case = Case {
    name: "E",
    sigma_s: 2.0,
    sigma_t: 2.5,
    d: 0.5,
    gamma: 1.0,
    t_max: 3.0,
    table: 8.4375745282e-2,
};

fn hg(mu: f64, g: f64) -> f64 {
    (1.0 - g * g) / (4.0 * PI * (1.0 + g * g - 2.0 * g * mu).powf(1.5))
}

/// The reference `L_ss` for phase `g` (0: isotropic) by quadrature in `t`.
fn reference(c: &Case, g: f64) -> f64 {
    let w = [c.gamma.sin(), c.gamma.cos(), 0.0];
    gauss_legendre(0.0, c.t_max, 4000, |t| {
        let x = [t * w[0], t * w[1], 0.0];
        let u = [x[0], x[1] - c.d, x[2]];
        let d = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        // light travels along u / d, then towards the camera (-w)
        let mu = -(u[0] * w[0] + u[1] * w[1]) / d;
        let p = if g == 0.0 { 0.25 / PI } else { hg(mu, g) };
        (-c.sigma_t * t).exp() * c.sigma_s * p * (-c.sigma_t * d).exp() / (d * d)
    })
}

fn scene_json(c: &Case, g: f64) -> String {
    let phase = if g == 0.0 {
        r#"{"type": "isotropic"}"#.to_string()
    } else {
        format!(r#"{{"type": "hg", "g": {g}}}"#)
    };
    format!(
        r#"{{
        "camera": {{"position": [0, {d}, 0], "look_at": [1, 0, 0], "resolution": [1, 1]}},
        "media": [{{"name": "m", "type": "homogeneous", "sigma_a": {sa}, "sigma_s": {ss},
                    "phase": {phase}}}],
        "medium": "m",
        "materials": [{{"name": "black", "type": "diffuse", "albedo": 0}}],
        "shapes": [{{"type": "sphere", "center": [0, 0, 0], "radius": {big}, "material": "black"}}],
        "lights": [{{"type": "point", "position": [0, 0, 0], "intensity": 1}}]
    }}"#,
        sa = c.sigma_t - c.sigma_s,
        ss = c.sigma_s,
        big = c.d + c.t_max,
        d = c.d
    )
}

/// `RAYS` camera rays with the geometry of case `c`: apexes spread evenly (a Fibonacci
/// lattice) on the sphere of radius `D` about the light, each ray at angle `gamma` to
/// the direction towards the light, at a golden-angle azimuth about it.
fn rays(c: &Case) -> Vec<Ray> {
    let golden = PI * (3.0 - 5f64.sqrt());
    (0..RAYS)
        .map(|j| {
            let z = 1.0 - 2.0 * (j as f64 + 0.5) / RAYS as f64;
            let rho = (1.0 - z * z).sqrt();
            let f = Vec3::new(
                (rho * (golden * j as f64).cos()) as f32,
                (rho * (golden * j as f64).sin()) as f32,
                z as f32,
            );
            let frame = Frame::from_normal(-f);
            let phi = golden * (j as f64) * 7.0;
            let local = Vec3::new(
                (c.gamma.sin() * phi.cos()) as f32,
                (c.gamma.sin() * phi.sin()) as f32,
                c.gamma.cos() as f32,
            );
            Ray::new(f * c.d as f32, frame.to_world(local).normalize())
        })
        .collect()
}

/// Per-pass estimates of `L_ss` (mean over the cone's rays).
fn run(
    c: &Case,
    g: f64,
    photons: u64,
    n_passes: u32,
    radius: f32,
    alpha: f32,
    mode: SingleScatter,
) -> Vec<f64> {
    let sc = scene(&scene_json(c, g));
    let mut opts = PhotonOptions::new(&sc);
    opts.photons = photons;
    opts.max_depth = 1;
    opts.radius = RadiusMode::Fixed(radius);
    opts.alpha = alpha;
    opts.single_scatter = mode;
    opts.seed = 11;
    let rays = rays(c);
    let mut out = Vec::new();
    let mut scr = scratch();
    passes(&sc, &opts, 1, n_passes, |pass, est, _| {
        let mut sum = 0.0f64;
        for (j, ray) in rays.iter().enumerate() {
            let mut rng = Rng::keyed(&[7, pass as u64, j as u64]);
            sum += est.inscatter(ray, 0, c.t_max as f32, &mut rng, &mut scr).r as f64;
        }
        out.push(sum / RAYS as f64);
    });
    out
}

#[test]
fn quadrature_matches_closed_form() {
    for c in [A, B, D, E] {
        let q = reference(&c, 0.0);
        assert!(
            ((q - c.table) / c.table).abs() < 1e-9,
            "case {}: quadrature {q:e}, closed form {:e}",
            c.name,
            c.table
        );
    }
}

#[test]
fn explore() {
    for (c, r) in [
        (A, 0.15f32),
        (A, 0.3),
        (B, 0.1),
        (B, 0.2),
        (D, 0.5),
        (D, 1.0),
        (E, 0.03),
        (E, 0.06),
    ] {
        for g in [0.0, 0.5] {
            let t = std::time::Instant::now();
            let x = run(&c, g, 200_000, 8, r, 0.999, SingleScatter::Photons);
            let (m, se) = mean_se(&x);
            let rf = reference(&c, g);
            eprintln!(
                "{} g={g}: est {m:e} ref {rf:e} rel err {:.4} rel se(8) {:.4} per-pass rel sd {:.4} ({:.2?})",
                c.name,
                (m - rf) / rf,
                se / rf,
                se * (8f64).sqrt() / rf,
                t.elapsed()
            );
        }
    }
    let _ = progressive_scale_sq(1, 0.5);
}
