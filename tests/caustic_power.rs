//! A caustic whose power is known: a spot light whose whole cone falls on a glass ball
//! above a diffuse floor (REFERENCES / issue 6 case 5). Every photon reaching the floor
//! has only specular events behind it, so the floor's caustic map holds all the light
//! the glass sends to the floor.
//!
//! Reference: an independent tracer here (double precision, its own sphere
//! intersection, Snell refraction and unpolarised Fresnel), integrating over the spot's
//! cone with a midpoint rule in solid angle and *splitting* deterministically at every
//! interface (reflected and refracted branches weighted by Fresnel, 24 interactions
//! deep), so it has no Monte Carlo noise. It gives the power reaching the floor, in all
//! and inside discs about the axis.
//!
//! Checks: (1) kernel-free: the summed power of the caustic photons equals the reference
//! within 1 % and 5 batch standard errors (batches = passes); (2) the caustic radiance
//! estimate is consistent with it: integrated over a disc, the irradiance
//! `pi L / albedo` from the estimator gives the reference power in the disc (tolerance:
//! 5 SE plus a kernel allowance, the power within one kernel radius of the disc edge).

mod common;

use common::photon::{mean_se, passes, scratch};
use common::scene;
use hashbeam::integrator::photon::{MapKind, PhotonOptions, RadiusMode};
use hashbeam::math::{Ray, Vec3};
use std::f64::consts::PI;

const IOR: f64 = 1.5;
const LIGHT_Y: f64 = 3.0;
const BALL_Y: f64 = 1.0;
const BALL_R: f64 = 0.5;
const CONE_DEG: f64 = 12.0;
const INTENSITY: f64 = 10.0;
const FLOOR_HALF: f64 = 20.0;
const ALBEDO: f64 = 0.5;

fn json() -> String {
    format!(
        r#"{{
        "camera": {{"position": [0, 1, 6], "look_at": [0, 0.5, 0], "resolution": [1, 1]}},
        "materials": [{{"name": "floor", "type": "diffuse", "albedo": {ALBEDO}}},
                      {{"name": "glass", "type": "dielectric", "ior": {IOR}}}],
        "shapes": [
          {{"name": "floor", "type": "quad", "corner": [-{FLOOR_HALF}, 0, -{FLOOR_HALF}],
            "edge_u": [0, 0, {w}], "edge_v": [{w}, 0, 0], "material": "floor"}},
          {{"name": "ball", "type": "sphere", "center": [0, {BALL_Y}, 0], "radius": {BALL_R},
            "material": "glass"}}
        ],
        "lights": [{{"type": "spot", "position": [0, {LIGHT_Y}, 0], "direction": [0, -1, 0],
                     "intensity": {INTENSITY}, "cone_angle": {CONE_DEG}, "falloff_start": {CONE_DEG}}}]
    }}"#,
        w = 2.0 * FLOOR_HALF
    )
}

type V = [f64; 3];
fn add(a: V, b: V) -> V {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn mul(a: V, s: f64) -> V {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V, b: V) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: V) -> V {
    mul(a, 1.0 / dot(a, a).sqrt())
}

fn fresnel(cos_i: f64, eta: f64) -> f64 {
    // eta = n_t / n_i, cos_i > 0
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    let rp = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    0.5 * (rs * rs + rp * rp)
}

/// Power reaching the floor from a ray (origin `o`, unit `d`, power `w`) outside or
/// inside the ball, split at each interface; `hit(x, z, w)` records floor arrivals.
fn trace(o: V, d: V, w: f64, inside: bool, depth: u32, hit: &mut dyn FnMut(f64, f64, f64)) {
    if w < 1e-12 || depth > 24 {
        return;
    }
    let c = [0.0, BALL_Y, 0.0];
    let oc = add(o, mul(c, -1.0));
    let b = dot(oc, d);
    let disc = b * b - (dot(oc, oc) - BALL_R * BALL_R);
    let t_ball = if disc > 0.0 {
        let s = disc.sqrt();
        let t = if inside { -b + s } else { -b - s };
        (t > 1e-9).then_some(t)
    } else {
        None
    };
    match t_ball {
        Some(t) => {
            let p = add(o, mul(d, t));
            let mut n = norm(add(p, mul(c, -1.0)));
            let eta = if inside {
                n = mul(n, -1.0);
                1.0 / IOR
            } else {
                IOR
            };
            let cos_i = -dot(d, n);
            let f = fresnel(cos_i, eta);
            let r = add(d, mul(n, 2.0 * cos_i));
            trace(p, r, w * f, inside, depth + 1, hit);
            if f < 1.0 {
                let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
                let cos_t = (1.0 - sin2_t).sqrt();
                let t_dir = add(mul(d, 1.0 / eta), mul(n, cos_i / eta - cos_t));
                trace(p, norm(t_dir), w * (1.0 - f), !inside, depth + 1, hit);
            }
        }
        None if !inside && d[1] < 0.0 => {
            let t = -o[1] / d[1];
            let (x, z) = (o[0] + t * d[0], o[2] + t * d[2]);
            if x.abs() < FLOOR_HALF && z.abs() < FLOOR_HALF {
                hit(x, z, w);
            }
        }
        None => {}
    }
}

/// Reference: total floor power and power inside the discs of `radii`.
fn reference(radii: &[f64]) -> (f64, Vec<f64>) {
    let cos_max = CONE_DEG.to_radians().cos();
    let (nu, nphi) = (400, 400);
    let d_omega = 2.0 * PI * (1.0 - cos_max) / (nu * nphi) as f64;
    let mut total = 0.0;
    let mut inside = vec![0.0; radii.len()];
    for i in 0..nu {
        let cos_t = 1.0 - (i as f64 + 0.5) / nu as f64 * (1.0 - cos_max);
        let sin_t = (1.0 - cos_t * cos_t).sqrt();
        for j in 0..nphi {
            let phi = 2.0 * PI * (j as f64 + 0.5) / nphi as f64;
            let d = [sin_t * phi.cos(), -cos_t, sin_t * phi.sin()];
            trace(
                [0.0, LIGHT_Y, 0.0],
                d,
                INTENSITY * d_omega,
                false,
                0,
                &mut |x, z, w| {
                    total += w;
                    let rho = (x * x + z * z).sqrt();
                    for (k, r) in radii.iter().enumerate() {
                        if rho < *r {
                            inside[k] += w;
                        }
                    }
                },
            );
        }
    }
    (total, inside)
}

#[test]
fn caustic_power_is_conserved_and_the_estimate_integrates_to_it() {
    let disc = 0.6f64;
    let r = 0.05f64;
    let (p_ref, p_in) = reference(&[disc, disc - r, disc + r]);
    let emitted = INTENSITY * 2.0 * PI * (1.0 - CONE_DEG.to_radians().cos());
    eprintln!(
        "emitted {emitted:.6} W, reference on the floor {p_ref:.6} W, in r < {disc}: {:.6}",
        p_in[0]
    );
    let s = scene(&json());
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 100_000;
    // a fixed radius, resolved by the integration grid below (5 points per radius)
    opts.radius = RadiusMode::Fixed(r as f32);
    opts.alpha = 0.999;
    opts.run.seed = 1;
    let floor = 0u32;
    let (mut tally, mut tally_disc, mut integral) = (Vec::new(), Vec::new(), Vec::new());
    // irradiance integral over the disc: midpoint rule on a square grid of the floor
    let n = 120;
    let h = 2.0 * disc / n as f64;
    let mut scr = scratch();
    passes(&s, &opts, 1, 8, |_, est, maps| {
        let m = maps.caustic(floor).expect("a caustic map on the floor");
        assert_eq!(m.key.kind, MapKind::Caustic);
        tally.push(m.power.iter().map(|p| p.r as f64).sum::<f64>());
        tally_disc.push(
            m.position
                .iter()
                .zip(&m.power)
                .filter(|(x, _)| ((x.x * x.x + x.z * x.z) as f64).sqrt() < disc)
                .map(|(_, p)| p.r as f64)
                .sum::<f64>(),
        );
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let x = -disc + (i as f64 + 0.5) * h;
                let z = -disc + (j as f64 + 0.5) * h;
                if x * x + z * z >= disc * disc {
                    continue;
                }
                let ray = Ray::new(Vec3::new(x as f32, 0.01, z as f32), -Vec3::Y);
                let hit = s.intersect(&ray, f32::INFINITY).unwrap();
                assert_eq!(hit.shape, floor);
                let l = est.surface(Some(m), &hit, Vec3::Y, s.material(&hit), &mut scr);
                sum += l.r as f64 * PI / ALBEDO * h * h;
            }
        }
        integral.push(sum);
    });
    let (t, t_se) = mean_se(&tally);
    eprintln!(
        "caustic photon power {t:.6} (se {t_se:.2e}) vs {p_ref:.6}: {:+.3} %",
        100.0 * (t / p_ref - 1.0)
    );
    assert!(5.0 * t_se < 0.01 * p_ref);
    assert!((t - p_ref).abs() < 0.01 * p_ref);
    assert!((t - p_ref).abs() < 5.0 * t_se + 1e-4 * p_ref);
    let (td, td_se) = mean_se(&tally_disc);
    let (e, e_se) = mean_se(&integral);
    eprintln!(
        "in the disc: photons {td:.6} (se {td_se:.2e}), reference {:.6}, radiance integral {e:.6} (se {e_se:.2e})",
        p_in[0]
    );
    assert!((td - p_in[0]).abs() < 5.0 * td_se + 1e-3 * p_in[0]);
    // the kernel moves at most the power within one radius of the edge across it
    let edge = p_in[2] - p_in[1];
    eprintln!("edge allowance {edge:.6}");
    assert!((e - p_in[0]).abs() < 5.0 * e_se + edge + 2e-3 * p_in[0]);
}
