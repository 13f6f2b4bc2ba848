//! The photon integrator's equiangular single scattering for point and spot lights
//! (`SingleScatter::Nee`) picks its light with the scene's `LightSelector`
//! (`LightSelector::sample_segment`, issue 14): by power, or spatially by each point or
//! spot light's `I \int dt / d^2` along the camera segment.
//!
//! Setup: an infinite homogeneous medium (the global medium inside a black sphere of
//! radius 30 that no segment nor shadow ray reaches), isotropic phase, one camera
//! segment `[0, 4]` along +x from the origin, a dim point lamp near it (`I = 1` at
//! distance 0.5) and a bright light far from it (`I = 2000` at distance 12: a point
//! light, or a spot aimed at the segment whose full-intensity cone covers all of it).
//! Power gives the lamp 1/2001 of the choices although it sends the segment more light
//! than the bright one; the spatial choice gives it about 6 %.
//!
//! Reference: `L_ss = sum_lights int_0^4 e^(-sigma_t t) sigma_s / (4 pi) I
//! e^(-sigma_t d) / d^2 dt` by composite Gauss-Legendre quadrature (2000 panels of 8
//! points; the integrands are smooth, `d >= 0.5`). Estimates: `N = 2^18` independent
//! samples of `Estimator::inscatter` (one photon pass of one photon with `max_depth 1`:
//! the volume map is empty, so the estimate is the equiangular part alone), keyed
//! seeds; checks: each selection's mean within 4 standard errors (estimated from the
//! samples) of the reference, the spatial one's standard error under 1 % of it (the
//! check can see a 4 % bias), and the spatial variance under a tenth (far point light;
//! measured 1/128) or half (far spot, whose power counts its cone only, so power gives
//! the lamp 0.75 % of the choices; measured 1/7.8) of the power variance (printed).

mod common;

use common::photon::{gauss_legendre, mean_se, passes, scratch};
use common::scene;
use hashbeam::integrator::photon::{PhotonOptions, RadiusMode, SingleScatter};
use hashbeam::light::LightSelection;
use hashbeam::math::{Ray, Vec3};
use hashbeam::sampling::Rng;
use rayon::prelude::*;
use std::f64::consts::PI;

const SIGMA_S: f64 = 0.2;
const SIGMA_A: f64 = 0.05;
const LEN: f64 = 4.0;
const N: usize = 1 << 18;
/// (position, intensity) of the dim lamp and of the bright far light.
const NEAR: ([f64; 3], f64) = ([2.0, 0.5, 0.0], 1.0);
const FAR: ([f64; 3], f64) = ([2.0, 12.0, 0.0], 2000.0);

fn scene_json(far_spot: bool, selection: LightSelection) -> String {
    let ([nx, ny, nz], ni) = NEAR;
    let ([fx, fy, fz], fi) = FAR;
    let far = if far_spot {
        // aimed at the segment's middle: the segment is within 9.5 degrees of the axis,
        // inside the full-intensity cone of 20 degrees
        format!(
            r#"{{"type": "spot", "position": [{fx}, {fy}, {fz}], "look_at": [2, 0, 0],
                "intensity": {fi}, "cone_angle": 30, "falloff_start": 20}}"#
        )
    } else {
        format!(r#"{{"type": "point", "position": [{fx}, {fy}, {fz}], "intensity": {fi}}}"#)
    };
    format!(
        r#"{{
        "camera": {{"position": [0, 0, 0], "look_at": [1, 0, 0], "resolution": [1, 1]}},
        "media": [{{"name": "m", "type": "homogeneous", "sigma_a": {SIGMA_A},
                    "sigma_s": {SIGMA_S}, "phase": {{"type": "isotropic"}}}}],
        "medium": "m",
        "materials": [{{"name": "black", "type": "diffuse", "albedo": 0}}],
        "shapes": [{{"type": "sphere", "center": [0, 0, 0], "radius": 30, "material": "black"}}],
        "lights": [
            {{"type": "point", "position": [{nx}, {ny}, {nz}], "intensity": {ni}}},
            {far}
        ],
        "render": {{"light_selection": "{}"}}
    }}"#,
        selection.name()
    )
}

/// `L_ss` along the segment by quadrature (both lights at full intensity).
fn reference() -> f64 {
    let sigma_t = SIGMA_S + SIGMA_A;
    gauss_legendre(0.0, LEN, 2000, |t| {
        [NEAR, FAR]
            .iter()
            .map(|&([x, y, z], i)| {
                let d2 = (x - t).powi(2) + y * y + z * z;
                (-sigma_t * t).exp() * SIGMA_S / (4.0 * PI) * i * (-sigma_t * d2.sqrt()).exp() / d2
            })
            .sum()
    })
}

/// `N` samples of the segment's single scattering (red channel; the medium is grey).
fn samples(far_spot: bool, selection: LightSelection) -> Vec<f64> {
    let s = scene(&scene_json(far_spot, selection));
    assert_eq!(s.light_selector.mode(), selection);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 1;
    opts.max_depth = 1;
    opts.radius = RadiusMode::Fixed(0.1);
    opts.single_scatter = SingleScatter::Nee;
    opts.run.seed = 5;
    let ray = Ray::new(Vec3::ZERO, Vec3::X);
    let mut out = Vec::new();
    passes(&s, &opts, 1, 1, |_, est, _| {
        out = (0..N)
            .into_par_iter()
            .map_init(scratch, |scr, j| {
                let mut rng = Rng::keyed(&[23, far_spot as u64, j as u64]);
                est.inscatter(&ray, 0, LEN as f32, &mut rng, scr).r as f64
            })
            .collect();
    });
    out
}

#[test]
fn spatial_and_power_selection_agree_and_spatial_is_less_noisy() {
    let l_ss = reference();
    for far_spot in [false, true] {
        let mut var = Vec::new();
        for sel in [LightSelection::Power, LightSelection::Spatial] {
            let x = samples(far_spot, sel);
            let (m, se) = mean_se(&x);
            let v = se * se * N as f64;
            eprintln!(
                "far {}, {}: mean {m:.6e} (se {:.3} %, variance {v:.3e}) vs {l_ss:.6e} ({:+.3} %)",
                if far_spot { "spot" } else { "point" },
                sel.name(),
                100.0 * se / l_ss,
                100.0 * (m / l_ss - 1.0)
            );
            assert!(
                (m - l_ss).abs() < 4.0 * se,
                "far spot {far_spot}, {}: mean {m:e}, se {se:e}, reference {l_ss:e}",
                sel.name()
            );
            if sel == LightSelection::Spatial {
                assert!(se < 0.01 * l_ss, "far spot {far_spot}: se {se:e}");
            }
            var.push(v);
        }
        eprintln!(
            "far {}: variance power / spatial = {:.1}",
            if far_spot { "spot" } else { "point" },
            var[0] / var[1]
        );
        // measured (seeds here): 128x less variance (point), 7.8x (spot, whose power,
        // and so its share by power, is that of its cone only); asserted: 10x and 2x
        let gain = if far_spot { 2.0 } else { 10.0 };
        assert!(var[1] * gain < var[0], "far spot {far_spot}: {var:?}");
    }
}

/// The segment selector's pmf is the probability its sampler returns, sums to 1 over
/// the lights, and gives an area light (lit by the other part of the estimate) nothing
/// under spatial selection; by power it is the power pmf, the same for every segment.
#[test]
fn segment_pmf_is_the_sampled_probability() {
    let json = scene_json(false, LightSelection::Spatial).replace(
        r#""lights": ["#,
        r#""lights": [{"type": "directional", "direction": [0, -1, 0], "irradiance": 1},"#,
    );
    let mut s = scene(&json);
    s.light_selector.set_mode(LightSelection::Spatial);
    let n = s.lights.len();
    assert_eq!(n, 3);
    let mut rng = Rng::keyed(&[3]);
    for k in 0..200 {
        let o = Vec3::new(
            rng.uniform() * 8.0 - 4.0,
            rng.uniform() * 8.0 - 4.0,
            rng.uniform() * 8.0 - 4.0,
        );
        let d = Vec3::new(
            rng.uniform() - 0.5,
            rng.uniform() - 0.5,
            rng.uniform() - 0.5,
        )
        .normalize();
        let ray = Ray::new(o, d);
        let len = if k % 10 == 0 {
            f32::INFINITY
        } else {
            rng.uniform() * 6.0 + 1e-3
        };
        let pmf: Vec<f32> = (0..n)
            .map(|i| s.light_selector.pmf_segment(&ray, len, i))
            .collect();
        assert_eq!(pmf[0], 0.0, "the directional light is not chosen: {pmf:?}");
        assert!(pmf[1] > 0.0 && pmf[2] > 0.0, "{pmf:?}");
        assert!((pmf.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{pmf:?}");
        for _ in 0..8 {
            let (i, p) = s
                .light_selector
                .sample_segment(&ray, len, rng.uniform())
                .unwrap();
            assert!((p - pmf[i]).abs() <= 1e-6 * pmf[i], "{i}: {p} vs {pmf:?}");
        }
    }
    s.light_selector.set_mode(LightSelection::Power);
    let ray = Ray::new(Vec3::ZERO, Vec3::X);
    for i in 0..n {
        assert_eq!(
            s.light_selector.pmf_segment(&ray, 4.0, i),
            s.light_sampler.pmf(i)
        );
    }
}
