//! Volumetric furnace for the photon integrator (REFERENCES.md section 4.1): a closed
//! box whose black walls emit radiance `Le` (per channel), filled with a non-absorbing
//! medium (homogeneous with Henyey-Greenstein scattering, or the VDB smoke), so the
//! radiance is `Le` at every point in every direction. Each pass estimates it along
//! `RAYS` rays from points inside the box (`Estimator::li_from`, the camera-path
//! estimator: transmitted wall emission plus the beam estimate of the in-scattered light
//! of all orders, density radii, progressive radii), with both ways of counting single
//! scattering.
//!
//! Tolerance: the mean per channel within 1 % of `Le`. The batches are the passes
//! (independent photon sets, the same rays); the test also asserts that 5 batch standard
//! errors fit inside the 1 % (the bound holds with margin, not by luck), and that the
//! mean is within `5 SE + 0.5 %` of `Le`: the 0.5 % is the kernel's truncation at the
//! walls (photons exist on one side only, so where a ray ends obliquely on a wall its
//! last kernel widths see fewer photons; measured here as -0.2 %, -0.3 %, -0.5 % for
//! k = 4, 16, 64 neighbours in the red channel, linear in the radius as it should be).

mod common;

use common::photon::{mean_se, passes, scratch};
use common::scene;
use hashbeam::integrator::photon::{PhotonOptions, SingleScatter};
use hashbeam::math::{Ray, Vec3};
use hashbeam::sampling::{Rng, uniform_sphere};
use rayon::prelude::*;

/// Rays per pass: origins uniform in the inner box `[-0.8, 0.8]^3`, directions uniform
/// over the sphere (fixed keyed random numbers, the same every pass).
const RAYS: u32 = 8192;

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
    opts.photons = 200_000;
    opts.single_scatter = single;
    opts.run.seed = 3;
    let rays: Vec<Ray> = (0..RAYS)
        .map(|i| {
            let mut r = Rng::keyed(&[99, i as u64]);
            let o = Vec3::new(r.uniform(), r.uniform(), r.uniform()) * 1.6 - Vec3::splat(0.8);
            Ray::new(o, uniform_sphere(r.uniform2()))
        })
        .collect();
    let mut per_pass: Vec<[f64; 3]> = Vec::new();
    passes(&s, &opts, 1, 16, |pass, est, _| {
        let l: Vec<[f32; 3]> = rays
            .par_iter()
            .enumerate()
            .map_init(scratch, |scr, (i, ray)| {
                let mut rng = Rng::keyed(&[5, pass as u64, i as u64]);
                est.li_from(ray, Some(0), &mut rng, scr).to_array()
            })
            .collect();
        let mut m = [0.0f64; 3];
        for v in &l {
            for (mc, lc) in m.iter_mut().zip(v) {
                *mc += *lc as f64 / RAYS as f64;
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

const HOMOGENEOUS: &str = r#"{"name": "m", "type": "homogeneous", "sigma_s": [1, 1.5, 2],
    "phase": {"type": "hg", "g": 0.6}}"#;
const SMOKE: &str = r#"{"name": "m", "type": "grid", "file": "volumes/smoke.vdb", "grid": "density",
    "sigma_s": [3, 3.5, 4], "phase": {"type": "hg", "g": -0.3},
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
