//! Issue 6, case 3 (path tracer side): single scattering of an isotropic point light in
//! an infinite homogeneous medium, seen along one camera ray (REFERENCES.md 2 and 3).
//!
//! The path tracer runs with the scene's `render.max_depth = 1` (one scattering event:
//! next-event estimation to the light at the first real collision, nothing after), on
//! the exact ray from the camera at the origin along +z. The medium is the global
//! medium; the ray ends on a black (albedo 0) quad at `z = t_max`, and the scene's box
//! (camera, light, quad) is convex, so every shadow segment lies in the medium:
//! inside that box the medium is the infinite one of REFERENCES 2.1.
//!
//! References (`tests/common/reference.rs`, checked in `validation_reference.rs`):
//! isotropic cases by the closed form of Sun et al. (REFERENCES 2.2, `F` difference by
//! quadrature in `xi`), Henyey-Greenstein cases by quadrature in the angle `theta` with
//! `p(-sin theta)` in the integrand (REFERENCES 3), the light behind the camera
//! (`gamma = pi`) by the `E_2` formula (isotropic) or quadrature in `t` (HG); chromatic
//! coefficients channel by channel. All to better than 1e-11 relative.
//!
//! Estimate: `K = 64` batches of `N = 16384` samples with keyed seeds; accept when
//! `|mean - L| <= t_{63, alpha} s_K / sqrt(K)` with `alpha = 1e-5` per check (t = 4.82);
//! with the 13 checks here the family-wise false-alarm rate is below 1.3e-4 (Sidak). Each
//! check also asserts that its tolerance is below 1 % of `L` (the test can see a 1 %
//! bias) and, for HG, that flipping the sign of `g` would move the reference by more
//! than three tolerances (the test can see a sign slip).

mod common;

use common::reference::{
    Airlight, Batches, ISOTROPIC, airlight_behind, airlight_iso, airlight_t, airlight_theta, hg,
};
use hashbeam::integrator::PathTracer;
use hashbeam::math::{Ray, Vec3};
use hashbeam::sampling::{Rng, stream};
use hashbeam::scene::Scene;
use rayon::prelude::*;
use std::f64::consts::{FRAC_PI_2, PI};
use std::path::Path;

const K: usize = 64;
const N: usize = 16384;
const ALPHA: f64 = 1e-5;

#[derive(Clone, Copy, Debug)]
enum PhaseKind {
    Iso,
    Hg(f64),
}

#[derive(Clone, Copy, Debug)]
struct Case {
    name: &'static str,
    sigma_a: [f64; 3],
    sigma_s: [f64; 3],
    phase: PhaseKind,
    d: f64,
    gamma: f64,
    /// `f64::INFINITY` for REFERENCES' case H; rendered with [`FAR`].
    t_max: f64,
}

/// Where the segment of an "infinite" case ends: `exp(-2 sigma_t FAR)` is below 1e-30
/// of the integrand for the cases here, and the reference uses the same finite `t_max`.
const FAR: f64 = 30.0;

fn grey(
    case: &'static str,
    ss: f64,
    st: f64,
    phase: PhaseKind,
    d: f64,
    gamma: f64,
    t_max: f64,
) -> Case {
    Case {
        name: case,
        sigma_a: [st - ss; 3],
        sigma_s: [ss; 3],
        phase,
        d,
        gamma,
        t_max,
    }
}

fn cases() -> Vec<Case> {
    use PhaseKind::{Hg, Iso};
    let h = f64::INFINITY;
    vec![
        // REFERENCES 2.3: A, B, D, E and H
        grey("A", 0.5, 0.5, Iso, 2.0, FRAC_PI_2, 10.0),
        grey("B", 0.5, 1.0, Iso, 2.0, PI / 3.0, 5.0),
        grey("D", 0.1, 0.1, Iso, 10.0, 2.5, 20.0),
        grey("E", 2.0, 2.5, Iso, 0.5, 1.0, 3.0),
        grey("H", 0.7, 1.3, Iso, 0.8, PI, h),
        // the same geometries with Henyey-Greenstein phase functions
        grey("A hg 0.5", 0.5, 0.5, Hg(0.5), 2.0, FRAC_PI_2, 10.0),
        grey("B hg 0.8", 0.5, 1.0, Hg(0.8), 2.0, PI / 3.0, 5.0),
        grey("D hg -0.3", 0.1, 0.1, Hg(-0.3), 10.0, 2.5, 20.0),
        // E's coefficients with the light further behind (at E's own angle the
        // in-scattering comes from near 90 degrees, where HG cannot tell g from -g)
        grey("E' hg 0.6", 2.0, 2.5, Hg(0.6), 0.5, 2.2, 3.0),
        grey("H hg -0.5", 0.7, 1.3, Hg(-0.5), 0.8, PI, h),
        // chromatic coefficients (the free-flight sampler mixes the channels)
        Case {
            name: "B chromatic hg 0.3",
            sigma_a: [0.2, 0.05, 0.0],
            sigma_s: [0.3, 0.5, 0.8],
            phase: Hg(0.3),
            d: 2.0,
            gamma: PI / 3.0,
            t_max: 5.0,
        },
    ]
}

fn reference(c: &Case, ch: usize, g_sign: f64) -> f64 {
    let a = Airlight {
        sigma_s: c.sigma_s[ch],
        sigma_t: c.sigma_s[ch] + c.sigma_a[ch],
        d: c.d,
        gamma: c.gamma,
        t_max: if c.t_max.is_infinite() { FAR } else { c.t_max },
        i0: 1.0,
    };
    let on_axis = c.gamma >= PI;
    match c.phase {
        PhaseKind::Iso if on_axis => airlight_behind(a.sigma_s, a.sigma_t, 1.0, a.d, a.t_max),
        PhaseKind::Iso => airlight_iso(&a),
        PhaseKind::Hg(g) if on_axis => airlight_t(&a, |mu| hg(g_sign * g, mu)),
        PhaseKind::Hg(g) => airlight_theta(&a, |mu| hg(g_sign * g, mu)),
    }
}

fn scene(c: &Case) -> Scene {
    let phase = match c.phase {
        PhaseKind::Iso => r#"{"type": "isotropic"}"#.to_string(),
        PhaseKind::Hg(g) => format!(r#"{{"type": "hg", "g": {g}}}"#),
    };
    let t_max = if c.t_max.is_infinite() { FAR } else { c.t_max };
    let (lx, lz) = (c.d * c.gamma.sin(), c.d * c.gamma.cos());
    let w = c.d + 1.0;
    let json = format!(
        r#"{{
        "camera": {{"position": [0, 0, 0], "look_at": [0, 0, 1], "resolution": [1, 1]}},
        "render": {{"max_depth": 1}},
        "media": [{{"name": "m", "type": "homogeneous", "sigma_a": [{}, {}, {}],
                    "sigma_s": [{}, {}, {}], "phase": {phase}}}],
        "medium": "m",
        "shapes": [{{"type": "quad", "corner": [{}, {}, {t_max}], "edge_u": [{}, 0, 0], "edge_v": [0, {}, 0],
                     "material": {{"type": "diffuse", "albedo": 0}}}}],
        "lights": [{{"type": "point", "position": [{lx}, 0, {lz}], "intensity": 1}}]
    }}"#,
        c.sigma_a[0],
        c.sigma_a[1],
        c.sigma_a[2],
        c.sigma_s[0],
        c.sigma_s[1],
        c.sigma_s[2],
        -w,
        -w,
        2.0 * w,
        2.0 * w,
    );
    Scene::from_json(&json, Path::new("single_scatter.json")).unwrap_or_else(|e| panic!("{e}"))
}

/// `K` batch means per channel of the path tracer's estimate along the +z ray.
fn estimate(scene: &Scene, case_index: u64) -> [Batches; 3] {
    let integrator = PathTracer::new(scene.settings.max_depth);
    let ray = Ray::new(Vec3::ZERO, Vec3::Z);
    let means: Vec<[f64; 3]> = (0..K as u64)
        .into_par_iter()
        .map(|b| {
            let mut rng = Rng::keyed(&[stream::TEST, 0x5353, case_index, b]);
            let mut sum = [0.0f64; 3];
            for _ in 0..N {
                let l = integrator.li(scene, &ray, &mut rng).to_array();
                for c in 0..3 {
                    sum[c] += l[c] as f64;
                }
            }
            sum.map(|s| s / N as f64)
        })
        .collect();
    [0, 1, 2].map(|c| Batches::new(means.iter().map(|m| m[c]).collect()))
}

#[test]
fn path_tracer_single_scattering_matches_the_airlight_integral() {
    for (i, c) in cases().iter().enumerate() {
        let s = scene(c);
        assert_eq!(s.settings.max_depth, 1);
        let est = estimate(&s, i as u64);
        let chromatic = c.sigma_s[0] != c.sigma_s[1] || c.sigma_a[0] != c.sigma_a[1];
        let channels: &[usize] = if chromatic { &[0, 1, 2] } else { &[0] };
        for &ch in channels {
            let want = reference(c, ch, 1.0);
            let name = format!("case {} channel {ch}", c.name);
            est[ch].check(&name, want, ALPHA, 1e-11 * want);
            let tol = est[ch].tolerance(ALPHA, 0.0);
            assert!(
                tol < 0.01 * want,
                "{name}: tolerance {tol} is not below 1 % of {want}"
            );
            if let PhaseKind::Hg(_) = c.phase {
                let flipped = reference(c, ch, -1.0);
                assert!(
                    (flipped - want).abs() > 3.0 * tol,
                    "{name}: a sign slip in g ({flipped}) would pass"
                );
            }
        }
        if !chromatic {
            // a grey medium: the channels are the same samples
            assert_eq!(est[0].means, est[2].means, "{}", c.name);
        }
    }
}

/// The isotropic references agree with the same integral by quadrature in `t` (an
/// independent route), so the closed forms are applied to the geometry rendered here.
#[test]
fn rendered_geometry_matches_the_t_quadrature() {
    for c in cases() {
        if let PhaseKind::Iso = c.phase {
            let a = Airlight {
                sigma_s: c.sigma_s[0],
                sigma_t: c.sigma_s[0] + c.sigma_a[0],
                d: c.d,
                gamma: c.gamma,
                t_max: if c.t_max.is_infinite() { FAR } else { c.t_max },
                i0: 1.0,
            };
            let t = airlight_t(&a, |_| ISOTROPIC);
            let r = reference(&c, 0, 1.0);
            assert!(((t - r) / r).abs() < 1e-10, "{}: {t} vs {r}", c.name);
        }
    }
}
