//! Single scattering of an isotropic point light in an infinite homogeneous medium
//! (REFERENCES.md 2 and 3), for the path tracer (`path`) and the photon integrator's
//! beam radiance estimate and its next-event alternative (`photon`).

mod common;

mod path {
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
    //! References (`tests/common/reference.rs`, checked in `references.rs`):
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
    use super::common;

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
}

mod photon {
    //! Single scattering of an isotropic point light in an infinite homogeneous medium,
    //! seen along camera rays (REFERENCES.md section 2, the "airlight" integral), for the
    //! photon integrator's beam radiance estimate and for its next-event alternative.
    //!
    //! Setup: camera at the origin inside the medium, light of intensity 1 W/sr at distance
    //! `D`, camera rays at angle `gamma` to the camera-light direction over `[0, t_max]`.
    //! Photons are limited to one event, so the
    //! volume map holds exactly the first-scatter photons and the estimate is the
    //! single-scattered radiance `L_ss`. By symmetry every ray on the cone of half angle
    //! By the spherical symmetry of a point light in an infinite medium, every ray whose
    //! apex lies at distance `D` from the light and which makes the angle `gamma` with the
    //! direction to it has the same `L_ss`; each pass averages the estimate over `RAYS` such
    //! rays with apexes spread over the sphere of radius `D` (so that they share few
    //! photons). Each is an ordinary camera-segment estimate (`Estimator::inscatter`, what
    //! the camera pass computes for every medium segment) over `[0, t_max]`; the medium is
    //! bounded by a black sphere of radius `D + t_max` about the light, which no segment
    //! reaches.
    //!
    //! References, both by composite Gauss-Legendre quadrature here:
    //! * `L_ss = int_0^t_max e^(-sigma_t t) sigma_s p(mu) I e^(-sigma_t d) / d^2 dt`
    //!   (checked against the closed-form values of REFERENCES.md 2.3 to 1e-9 relative for
    //!   the isotropic cases);
    //! * the expectation of the beam estimate at a fixed kernel radius `r` (the photon
    //!   scattering density `sigma_s I e^(-sigma_t d) / d^2` times phase, transmittance and
    //!   the biweight kernel, integrated over the cylinder of radius `r` about the ray): the
    //!   estimator's exact mean at finite radius, whose difference from `L_ss` is the kernel
    //!   bias (it falls like `r^2`).
    //!
    //! Statistics: passes are independent batches (new photons each); SE is the batch
    //! standard error of the pass mean. Checks: `|mean - L_ss| < 1 %` with `5 SE < 0.7 %`
    //! (the bound holds with margin, not by luck), and `|mean - E_r| < 5 SE` (the estimator
    //! is exact at its radius).
    use super::common;

    use common::photon::{gauss_legendre, mean_se, passes, scratch};
    use common::scene;
    use hashbeam::integrator::photon::{
        Estimator, PhotonOptions, RadiusMode, SingleScatter, progressive_scale_sq,
    };
    use hashbeam::math::{Frame, Ray, Vec3};
    use hashbeam::sampling::Rng;
    use rayon::prelude::*;
    use std::f64::consts::PI;

    /// Rays per pass.
    const RAYS: usize = 2048;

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

    /// The mean of the beam estimate at fixed radius `r` (biweight kernel) along one ray of
    /// case `c`: the photon scattering density times phase and transmittance, weighted by
    /// the kernel over the cylinder of radius `r` about `[0, t_max]` (cylindrical
    /// coordinates: Gauss-Legendre in `t` and in the distance `rho`, the periodic trapezoid
    /// rule in the angle).
    fn blurred(c: &Case, g: f64, r: f64) -> f64 {
        // light at the origin, apex at (0, D, 0) wlog, ray in the x-y plane
        let a = [0.0, c.d, 0.0];
        let w = [c.gamma.sin(), -c.gamma.cos(), 0.0];
        let e1 = [c.gamma.cos(), c.gamma.sin(), 0.0];
        let e2 = [0.0, 0.0, 1.0];
        let big = c.d + c.t_max;
        let n_psi = 16;
        gauss_legendre(0.0, c.t_max, 100, |t| {
            gauss_legendre(0.0, r, 2, |rho| {
                let u = rho * rho / (r * r);
                let k = 3.0 / PI * (1.0 - u) * (1.0 - u) / (r * r);
                let mut sum = 0.0;
                for j in 0..n_psi {
                    let psi = 2.0 * PI * (j as f64 + 0.5) / n_psi as f64;
                    let (cs, sn) = (psi.cos(), psi.sin());
                    let x: Vec<f64> = (0..3)
                        .map(|i| a[i] + t * w[i] + rho * (cs * e1[i] + sn * e2[i]))
                        .collect();
                    let d = (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt();
                    if d >= big {
                        continue;
                    }
                    let mu = -(x[0] * w[0] + x[1] * w[1] + x[2] * w[2]) / d;
                    let p = if g == 0.0 { 0.25 / PI } else { hg(mu, g) };
                    sum += c.sigma_s * (-c.sigma_t * d).exp() / (d * d) * p;
                }
                (-c.sigma_t * t).exp() * k * rho * sum * 2.0 * PI / n_psi as f64
            })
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

    /// Per-pass estimates of `L_ss` (mean over the rays), one series per phase parameter in
    /// `gs`: the photons are traced once in the scene of `gs[0]` and the same maps are
    /// queried under every phase function (the phase function does not move photons that
    /// stop at their first event, so this is exact for `depth = 1`; with more events every
    /// `g` gets its own photons).
    #[allow(clippy::too_many_arguments)]
    fn run(
        c: &Case,
        gs: &[f64],
        photons: u64,
        n_passes: u32,
        radius: f32,
        alpha: f32,
        mode: SingleScatter,
        depth: u32,
    ) -> Vec<Vec<f64>> {
        let scenes: Vec<_> = gs.iter().map(|&g| scene(&scene_json(c, g))).collect();
        let mut out = vec![Vec::new(); gs.len()];
        let rays = rays(c);
        let shared = depth == 1;
        for (k, sc) in scenes.iter().enumerate() {
            if shared && k > 0 {
                break;
            }
            let mut opts = PhotonOptions::new(sc);
            opts.photons = photons;
            opts.max_depth = depth;
            opts.radius = RadiusMode::Fixed(radius);
            opts.alpha = alpha;
            opts.single_scatter = mode;
            opts.run.seed = 11;
            passes(sc, &opts, 1, n_passes, |pass, est, maps| {
                let targets: Vec<usize> = if shared {
                    (0..gs.len()).collect()
                } else {
                    vec![k]
                };
                for t in targets {
                    let e = Estimator {
                        scene: &scenes[t],
                        maps,
                        opts: est.opts,
                    };
                    let l: Vec<f64> = rays
                        .par_iter()
                        .enumerate()
                        .map_init(scratch, |scr, (j, ray)| {
                            let mut rng = Rng::keyed(&[7, pass as u64, j as u64]);
                            e.inscatter(ray, 0, c.t_max as f32, &mut rng, scr).r as f64
                        })
                        .collect();
                    out[t].push(l.iter().sum::<f64>() / RAYS as f64);
                }
            });
        }
        out
    }

    /// The quadrature here against REFERENCES 2.3's closed-form values (isotropic) and
    /// against the shared references of `tests/common/reference.rs` (the same integral in
    /// the angle variable, isotropic and HG).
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
            let a = common::reference::Airlight {
                sigma_s: c.sigma_s,
                sigma_t: c.sigma_t,
                d: c.d,
                gamma: c.gamma,
                t_max: c.t_max,
                i0: 1.0,
            };
            let theta = common::reference::airlight_theta(&a, |mu| common::reference::hg(0.5, mu));
            let q = reference(&c, 0.5);
            assert!(
                ((q - theta) / theta).abs() < 1e-8,
                "case {} HG: {q:e} vs {theta:e}",
                c.name
            );
        }
    }

    /// The radius of pass `i` for a first radius `r0` and `alpha`.
    fn pass_radius(r0: f64, alpha: f32, i: u32) -> f64 {
        r0 * progressive_scale_sq(i, alpha).sqrt()
    }

    /// The beam estimate of case `c` (isotropic and HG `g = 0.5`) against `L_ss` and
    /// against its exact mean at the radii used (default `alpha`, first radius `r0` of
    /// 0.1-0.15 mean free paths). The bound: `|mean - L_ss| < 1 %`, and it must hold with
    /// margin: `|E_r - L_ss| + 4.5 SE < 1 %` (so that a reseed fails with probability about
    /// 1e-5); and `|mean - E_r| < 5 SE` (exactness at the radius).
    fn check_case(c: &Case, r0: f64, photons: u64, n_passes: u32) {
        let alpha = 2.0 / 3.0;
        let gs = [0.0, 0.5];
        let x = run(
            c,
            &gs,
            photons,
            n_passes,
            r0 as f32,
            alpha,
            SingleScatter::Photons,
            1,
        );
        for (k, &g) in gs.iter().enumerate() {
            let (m, se) = mean_se(&x[k]);
            let l_ss = reference(c, g);
            let e_r: f64 = (1..=n_passes)
                .map(|i| blurred(c, g, pass_radius(r0, alpha, i)))
                .sum::<f64>()
                / n_passes as f64;
            eprintln!(
                "case {} g {g}: estimate {m:.6e} (se {:.3} %), L_ss {l_ss:.6e} ({:+.3} %), mean at the radii {e_r:.6e} (bias {:+.3} %)",
                c.name,
                100.0 * se / l_ss,
                100.0 * (m / l_ss - 1.0),
                100.0 * (e_r / l_ss - 1.0)
            );
            assert!(
                (e_r - l_ss).abs() + 4.5 * se < 0.01 * l_ss,
                "case {} g {g}: bias and noise too large for the bound",
                c.name
            );
            assert!(
                (m - l_ss).abs() < 0.01 * l_ss,
                "case {} g {g}: {m} vs {l_ss}",
                c.name
            );
            assert!(
                (m - e_r).abs() < 5.0 * se,
                "case {} g {g}: {m} vs E_r {e_r}",
                c.name
            );
        }
    }

    #[test]
    fn beam_estimate_case_a() {
        check_case(&A, 0.2, 200_000, 40);
    }

    #[test]
    fn beam_estimate_case_b() {
        check_case(&B, 0.15, 300_000, 40);
    }

    #[test]
    fn beam_estimate_case_d() {
        check_case(&D, 1.0, 200_000, 40);
    }

    #[test]
    fn beam_estimate_case_e() {
        check_case(&E, 0.04, 200_000, 40);
    }

    /// As passes shrink the radius, the error falls with the kernel bias: with a large
    /// first radius (case B, one mean free path, where the bias is about 10 %) and
    /// `alpha = 0.3` (radii fall like `i^-0.35`), each quarter of the passes has the error
    /// the fixed-radius quadrature predicts for its radii (within 5 SE), and the first
    /// quarter's error exceeds the last one's by more than 3 standard errors of the
    /// difference (about 7 are expected: the error falls).
    #[test]
    fn error_falls_as_passes_shrink_the_radius() {
        let (r0, alpha, n) = (1.0, 0.3f32, 32u32);
        let x = run(
            &B,
            &[0.0],
            50_000,
            n,
            r0 as f32,
            alpha,
            SingleScatter::Photons,
            1,
        )
        .remove(0);
        let l_ss = reference(&B, 0.0);
        let q = (n / 4) as usize;
        let mut errs = Vec::new();
        for k in 0..4 {
            let block = &x[k * q..(k + 1) * q];
            let (m, se) = mean_se(block);
            let predicted: f64 = (k * q..(k + 1) * q)
                .map(|i| blurred(&B, 0.0, pass_radius(r0, alpha, i as u32 + 1)) - l_ss)
                .sum::<f64>()
                / q as f64;
            eprintln!(
                "passes {}-{}: radius {:.3}..{:.3}, error {:+.3} % (se {:.3} %), predicted bias {:+.3} %",
                k * q + 1,
                (k + 1) * q,
                pass_radius(r0, alpha, (k * q) as u32 + 1),
                pass_radius(r0, alpha, ((k + 1) * q) as u32),
                100.0 * (m - l_ss) / l_ss,
                100.0 * se / l_ss,
                100.0 * predicted / l_ss
            );
            assert!(((m - l_ss) - predicted).abs() < 5.0 * se, "block {k}");
            errs.push((m - l_ss, se));
        }
        let (e0, s0) = errs[0];
        let (e3, s3) = errs[3];
        assert!(e0 - e3 > 3.0 * (s0 * s0 + s3 * s3).sqrt(), "{errs:?}");
    }

    /// Single scattering by next-event estimation instead of photons (`SingleScatter::Nee`):
    /// with one event per photon the volume map is empty and the estimate is the
    /// equiangular NEE along the segment, unbiased: within 5 SE of `L_ss`, every case.
    #[test]
    fn nee_single_scattering_matches_the_airlight() {
        for c in [A, B, D, E] {
            let gs = [0.0, 0.5];
            let x = run(&c, &gs, 1, 16, 0.1, 2.0 / 3.0, SingleScatter::Nee, 1);
            for (k, &g) in gs.iter().enumerate() {
                let (m, se) = mean_se(&x[k]);
                let l_ss = reference(&c, g);
                eprintln!(
                    "nee case {} g {g}: {m:.6e} (se {:.3} %) vs {l_ss:.6e} ({:+.3} %)",
                    c.name,
                    100.0 * se / l_ss,
                    100.0 * (m / l_ss - 1.0)
                );
                assert!(
                    (m - l_ss).abs() < 5.0 * se + 1e-6 * l_ss,
                    "case {} g {g}",
                    c.name
                );
                assert!((m - l_ss).abs() < 0.01 * l_ss, "case {} g {g}", c.name);
            }
        }
    }

    /// Both ways of counting single scattering agree with multiple scattering on (case E,
    /// albedo 0.8, all orders): photons-with-first-scatter minus NEE-plus-later-photons
    /// equals the kernel bias of the single-scatter part (the quadrature's `E_r - L_ss`)
    /// within 5 standard errors of the difference.
    #[test]
    fn photon_and_nee_single_scattering_agree() {
        let (r0, n) = (0.04, 24u32);
        let alpha = 2.0 / 3.0;
        let ph = run(
            &E,
            &[0.5],
            50_000,
            n,
            r0 as f32,
            alpha,
            SingleScatter::Photons,
            64,
        )
        .remove(0);
        let ne = run(
            &E,
            &[0.5],
            50_000,
            n,
            r0 as f32,
            alpha,
            SingleScatter::Nee,
            64,
        )
        .remove(0);
        let (mp, sp) = mean_se(&ph);
        let (mn, sn) = mean_se(&ne);
        let l_ss = reference(&E, 0.5);
        let bias: f64 = (1..=n)
            .map(|i| blurred(&E, 0.5, pass_radius(r0, alpha, i)))
            .sum::<f64>()
            / n as f64
            - l_ss;
        let se = (sp * sp + sn * sn).sqrt();
        eprintln!(
            "all orders, case E g 0.5: photons {mp:.6e} (se {sp:.2e}), nee {mn:.6e} (se {sn:.2e}), single-scatter kernel bias {bias:.2e}, single scatter {l_ss:.6e}"
        );
        assert!((mp - mn - bias).abs() < 5.0 * se, "{mp} vs {mn}");
        assert!(mp > 1.2 * l_ss, "multiple scattering is counted");
    }
}
