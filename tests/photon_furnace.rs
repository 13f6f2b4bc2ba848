//! Volumetric furnace for the photon integrator (REFERENCES.md section 4.1): a closed
//! box whose black walls emit radiance `Le` (per channel), filled with a non-absorbing
//! medium (homogeneous with Henyey-Greenstein scattering, or the VDB smoke), seen by a
//! camera inside. The exact radiance is `Le` for every pixel; the photon estimate is
//! the transmitted wall emission plus the beam estimate of the in-scattered light (the
//! full fluence: all scattering orders), with density radii and the progressive loop.
//!
//! Tolerance: the image mean per channel within 1 % of `Le`. The batches are the passes
//! (independent photon sets and camera samples); the test also asserts that 5 batch
//! standard errors fit inside the 1 % (so the bound is met with margin, not by luck), and
//! that the mean is within `5 SE + 0.5 %` of `Le` (the 0.5 % allows for the kernel's
//! truncation where rays end obliquely on a wall).

mod photon_common;

use hashbeam::integrator::photon::{PhotonOptions, SingleScatter};
use hashbeam::math::{Ray, Vec3};
use hashbeam::sampling::{Rng, uniform_sphere};
use photon_common::{mean_se, passes, scene, scratch};

/// Rays per pass: origins spread over the inner box `[-0.8, 0.8]^3`, directions over
/// the sphere (a Halton-like lattice, the same every pass).
const RAYS: u32 = 1024;

fn furnace(name: &str, medium: &str, single: SingleScatter) {
    let le = [0.5f64, 1.0, 1.5];
    let json = format!(
        r#"{{
        "camera": {{"position": [0, 0, 0], "look_at": [0, 0, 1], "resolution": [1, 1], "medium": "m"}},
        "render": {{"max_depth": 100000}},
        "media": [{medium}],
        "shapes": [{{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1],
                     "emission": [{}, {}, {}], "two_sided": true,
                     "material": {{"type": "diffuse", "albedo": 0}}, "interior": "m"}}]
    }}"#,
        le[0], le[1], le[2]
    );
    let s = scene(&json);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 40_000;
    opts.single_scatter = single;
    opts.seed = 3;
    let rays: Vec<Ray> = (0..RAYS)
        .map(|i| {
            let mut r = Rng::keyed(&[99, i as u64]);
            let o = Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 1.6 - Vec3::splat(0.8);
            Ray::new(o, uniform_sphere(r.uniform2()))
        })
        .collect();
    let mut per_pass: Vec<[f64; 3]> = Vec::new();
    let mut scr = scratch();
    passes(&s, &opts, 1, 16, |pass, est, _| {
        let mut m = [0.0f64; 3];
        for (i, ray) in rays.iter().enumerate() {
            let mut rng = Rng::keyed(&[5, pass as u64, i as u64]);
            let l = est.li_from(ray, Some(0), &mut rng, &mut scr);
            for (mc, lc) in m.iter_mut().zip(l.to_array()) {
                *mc += lc as f64 / RAYS as f64;
            }
        }
        per_pass.push(m);
    });
    for c in 0..3 {
        let x: Vec<f64> = per_pass.iter().map(|m| m[c]).collect();
        let (m, se) = mean_se(&x);
        let rel = (m - le[c]) / le[c];
        eprintln!(
            "{name} channel {c}: {m:.5} vs {} ({:+.3} %, se {:.3} %)",
            le[c],
            100.0 * rel,
            100.0 * se / le[c]
        );
        assert!(
            5.0 * se < 0.01 * le[c],
            "{name}: noise too large for the bound"
        );
        assert!(rel.abs() < 0.01, "{name} channel {c}: {m} vs {}", le[c]);
        assert!(
            (m - le[c]).abs() < 5.0 * se + 0.002 * le[c],
            "{name} channel {c}: {m} vs {}",
            le[c]
        );
    }
}

const HOMOGENEOUS: &str = r#"{"name": "m", "type": "homogeneous", "sigma_s": [0.5, 1, 2],
    "phase": {"type": "hg", "g": 0.6}}"#;
const SMOKE: &str = r#"{"name": "m", "type": "grid", "file": "volumes/smoke.vdb", "grid": "density",
    "sigma_s": [4, 8, 12], "phase": {"type": "hg", "g": -0.3},
    "transform": {"translate": [-0.3, -1.2, 0.5]}}"#;

#[test]
fn homogeneous_furnace_photons() {
    furnace("homogeneous", HOMOGENEOUS, SingleScatter::Photons);
}

#[test]
fn homogeneous_furnace_nee() {
    furnace("homogeneous nee", HOMOGENEOUS, SingleScatter::Nee);
}

#[test]
fn vdb_smoke_furnace_photons() {
    furnace("smoke", SMOKE, SingleScatter::Photons);
}

#[test]
fn vdb_smoke_furnace_nee() {
    furnace("smoke nee", SMOKE, SingleScatter::Nee);
}
