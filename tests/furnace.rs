//! Furnaces and closed enclosures whose radiance is known exactly (REFERENCES.md 4),
//! for the path tracer (`path`) and the photon integrator (`photon`).

mod common;

mod path {
    //! Issue 6, cases 4 and 5 (path tracer side): closed enclosures whose radiance is known
    //! exactly everywhere (REFERENCES.md 4.1 and 4.2), probed by the path tracer along rays
    //! from random points in random directions (not only from a camera), all of which must
    //! return the expected radiance.
    //!
    //! `tests/media_renders.rs` already renders two furnaces through the camera (a
    //! homogeneous HG medium, sigma_s up to 2, and the VDB smoke, both filling the
    //! enclosure, camera inside). The cases here extend them:
    //!
    //! | case | what it adds | expected |
    //! |---|---|---|
    //! | thick homogeneous | optical thickness 16 across (about 10 scattering events per path), backward HG | `L_w` |
    //! | VDB in a null box | chromatic albedo-1 smoke (spectral tracking weights), HG g = 0.9, rays start in vacuum and enter through null surfaces | `L_w` |
    //! | Kirchhoff walls | diffuse walls of albedo rho emitting `(1 - rho) L_w` around an albedo-1 medium (REFERENCES 4.2): surface scattering, Russian roulette, MIS on reflecting emitters | `L_w` |
    //! | glass sphere with fog | a dielectric sphere holding its own albedo-1 medium inside the fog of the enclosure | `L_w` outside, `n^2 L_w` inside (radiance over n^2 is invariant) |
    //! | point light in a sphere | REFERENCES 4.2: a point light at the centre of a diffuse sphere (albedo rho) with an albedo-1 shell of fog around the light | wall radiance `rho I / ((1 - rho) pi R^2)` |
    //!
    //! Media do not emit in hashbeam (scenes/README.md), so REFERENCES 4.2's thermal
    //! variant with volume emission `sigma_a L_w` is not testable and is skipped.
    //!
    //! The path tracer combines next-event estimation and BSDF/phase sampling by MIS, so
    //! no per-path estimate is exactly `L_w` here (the exact-equality furnaces of
    //! `tests/surface_renders.rs` have no medium and albedo 0): every case is statistical.
    //! `K = 64` batches with keyed seeds, accepted when `|mean - L| <= t_{63, alpha}
    //! s_K / sqrt(K)` with `alpha = 1e-5` per check (t = 4.82; 18 checks, family-wise rate
    //! below 2e-4), and each tolerance must be below 1 % of `L` (the test sees a 1 % bias;
    //! most reach 0.1-0.5 %).
    use super::common;

    use common::reference::Batches;
    use hashbeam::integrator::PathTracer;
    use hashbeam::math::{Ray, Vec3};
    use hashbeam::sampling::{Rng, stream, uniform_sphere};
    use hashbeam::scene::Scene;
    use rayon::prelude::*;
    use std::f64::consts::PI;
    use std::path::Path;

    const K: usize = 64;
    const ALPHA: f64 = 1e-5;
    /// Largest accepted tolerance, relative to the expected radiance.
    const MAX_REL_TOL: f64 = 1e-2;

    /// Scenes reference `volumes/` relative to the repository root.
    fn scene(json: &str) -> Scene {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("furnace.json");
        Scene::from_json(json, &file).unwrap_or_else(|e| panic!("{e}"))
    }

    /// `K` batch means per channel of the path tracer along `n` rays per batch from
    /// `ray(rng)`; the rays start in the camera's medium.
    fn estimate(
        scene: &Scene,
        key: u64,
        n: usize,
        ray: impl Fn(&mut Rng) -> Ray + Sync,
    ) -> [Batches; 3] {
        let integrator = PathTracer::new(scene.settings.max_depth);
        let means: Vec<[f64; 3]> = (0..K as u64)
            .into_par_iter()
            .map(|b| {
                let mut rng = Rng::keyed(&[stream::TEST, 0x4655_524e, key, b]);
                let mut sum = [0.0f64; 3];
                for _ in 0..n {
                    let r = ray(&mut rng);
                    let l = integrator.li(scene, &r, &mut rng).to_array();
                    for c in 0..3 {
                        sum[c] += l[c] as f64;
                    }
                }
                sum.map(|s| s / n as f64)
            })
            .collect();
        [0, 1, 2].map(|c| Batches::new(means.iter().map(|m| m[c]).collect()))
    }

    fn check(name: &str, est: &[Batches; 3], want: [f64; 3]) {
        for c in 0..3 {
            let label = format!("{name} channel {c}");
            est[c].check(&label, want[c], ALPHA, 1e-6 * want[c]);
            let tol = est[c].tolerance(ALPHA, 0.0);
            assert!(
                tol < MAX_REL_TOL * want[c],
                "{label}: tolerance {tol} is not below {MAX_REL_TOL} of {}",
                want[c]
            );
        }
    }

    /// A point uniform in the box `[-h, h]^3` outside the ball (`|p| > r_out`) or box
    /// (`max |p_i| > b_out`) it must avoid.
    fn point_in(rng: &mut Rng, h: f32, avoid: impl Fn(Vec3) -> bool) -> Vec3 {
        loop {
            let p =
                Vec3::new(rng.uniform(), rng.uniform(), rng.uniform()) * (2.0 * h) - Vec3::splat(h);
            if !avoid(p) {
                return p;
            }
        }
    }

    fn random_ray(rng: &mut Rng, h: f32, avoid: impl Fn(Vec3) -> bool) -> Ray {
        let o = point_in(rng, h, avoid);
        Ray::new(o, uniform_sphere(rng.uniform2()))
    }

    const LE: [f64; 3] = [0.5, 1.0, 1.5];

    /// The black enclosure `[-1, 1]^3` emitting `LE` on both sides, `interior` filling it.
    fn enclosure(interior: &str) -> String {
        format!(
            r#"{{"name": "walls", "type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "emission": [{}, {}, {}],
                "two_sided": true, "material": {{"type": "diffuse", "albedo": 0}}{interior}}}"#,
            LE[0], LE[1], LE[2]
        )
    }

    #[test]
    fn optically_thick_homogeneous_furnace() {
        let json = format!(
            r#"{{
            "camera": {{"position": [0, 0, 0], "look_at": [0, 0, -1], "medium": "m"}},
            "render": {{"max_depth": 100000}},
            "media": [{{"name": "m", "type": "homogeneous", "sigma_s": 8, "phase": {{"type": "hg", "g": -0.5}}}}],
            "shapes": [{}]
        }}"#,
            enclosure(r#", "interior": "m""#)
        );
        let s = scene(&json);
        let est = estimate(&s, 1, 1024, |rng| random_ray(rng, 0.95, |_| false));
        check("thick homogeneous", &est, LE);
    }

    #[test]
    fn chromatic_vdb_smoke_in_a_null_box_entered_from_vacuum() {
        // smoke.vdb is centred at (0.3, 1.2, -0.5) (radius about 1.1 with its padding):
        // scaled by 0.45 and moved to the origin it fits the null box [-0.55, 0.55]^3
        let json = format!(
            r#"{{
            "camera": {{"position": [0, 0, 0.9], "look_at": [0, 0, 0]}},
            "render": {{"max_depth": 100000}},
            "media": [{{"name": "smoke", "type": "grid", "file": "volumes/smoke.vdb", "grid": "density",
                        "sigma_s": [6, 10, 16], "phase": {{"type": "hg", "g": 0.9}},
                        "transform": {{"scale": 0.45, "translate": [-0.135, -0.54, 0.225]}}}}],
            "shapes": [{},
              {{"type": "box", "min": [-0.55, -0.55, -0.55], "max": [0.55, 0.55, 0.55], "material": {{"type": "null"}},
                "interior": "smoke"}}]
        }}"#,
            enclosure("")
        );
        let s = scene(&json);
        let b = s.media[0].bounds().unwrap();
        assert!(
            b.min.min_element() > -0.55 && b.max.max_element() < 0.55,
            "{b:?}"
        );
        let est = estimate(&s, 2, 8192, |rng| {
            random_ray(rng, 0.95, |p| p.abs().max_element() < 0.6)
        });
        check("vdb in a null box", &est, LE);
    }

    #[test]
    fn kirchhoff_walls_around_a_scattering_medium() {
        // walls of albedo rho emitting (1 - rho) L_w: L = L_w = 1 in every channel
        let rho = [0.2f64, 0.5, 0.8];
        let json = format!(
            r#"{{
            "camera": {{"position": [0, 0, 0], "look_at": [0, 0, -1], "medium": "m"}},
            "render": {{"max_depth": 100000}},
            "media": [{{"name": "m", "type": "homogeneous", "sigma_s": 1.5}}],
            "shapes": [{{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "emission": [{}, {}, {}],
                         "two_sided": true, "material": {{"type": "diffuse", "albedo": [{}, {}, {}]}},
                         "interior": "m"}}]
        }}"#,
            1.0 - rho[0],
            1.0 - rho[1],
            1.0 - rho[2],
            rho[0],
            rho[1],
            rho[2]
        );
        let s = scene(&json);
        let est = estimate(&s, 3, 4096, |rng| random_ray(rng, 0.95, |_| false));
        check("kirchhoff walls", &est, [1.0; 3]);
    }

    /// A dielectric sphere (IOR 1.5) holding medium `inner`, in the enclosure's medium
    /// `outer`: radiance `L_w` outside and `n^2 L_w` inside.
    fn glass_scene(camera_medium: &str) -> Scene {
        let json = format!(
            r#"{{
            "camera": {{"position": [0, 0, 0.9], "look_at": [0, 0, 0], "medium": "{camera_medium}"}},
            "render": {{"max_depth": 100000}},
            "media": [{{"name": "outer", "type": "homogeneous", "sigma_s": 1, "phase": {{"type": "hg", "g": 0.3}}}},
                      {{"name": "inner", "type": "homogeneous", "sigma_s": 3}}],
            "shapes": [{},
              {{"type": "sphere", "radius": 0.5, "material": {{"type": "dielectric", "ior": 1.5}},
                "interior": "inner", "exterior": "outer"}}]
        }}"#,
            enclosure(r#", "interior": "outer""#)
        );
        scene(&json)
    }

    #[test]
    fn glass_sphere_with_fog_inside_a_foggy_furnace() {
        let s = glass_scene("outer");
        let est = estimate(&s, 4, 1024, |rng| {
            random_ray(rng, 0.95, |p| p.length() < 0.52)
        });
        check("glass sphere, rays outside", &est, LE);
        let s = glass_scene("inner");
        let est = estimate(&s, 5, 1024, |rng| {
            // a point uniform in the ball of radius 0.48
            let p = point_in(rng, 0.48, |p| p.length() >= 0.48);
            Ray::new(p, uniform_sphere(rng.uniform2()))
        });
        check("glass sphere, rays inside", &est, LE.map(|l| 2.25 * l));
    }

    #[test]
    fn point_light_in_a_diffuse_sphere_with_a_fog_shell() {
        // REFERENCES 4.2: power Phi = 4 pi I, all absorbed by the wall at last, so
        // E = Phi / ((1 - rho) 4 pi R^2) and L_wall = rho E / pi. The albedo-1 fog fills
        // the shell 0.3 < r < 0.6 (spherically symmetric; kept 0.3 away from the light so
        // next-event estimation from the fog has finite variance, REFERENCES 8.7)
        let (rho, i, r) = ([0.3f64, 0.5, 0.7], PI, 1.0f64);
        let json = format!(
            r#"{{
            "camera": {{"position": [0, 0, 0.8], "look_at": [0, 0, 1]}},
            "render": {{"max_depth": 100000}},
            "media": [{{"name": "fog", "type": "homogeneous", "sigma_s": 2, "phase": {{"type": "hg", "g": 0.4}}}}],
            "shapes": [
              {{"type": "sphere", "radius": {r}, "material": {{"type": "diffuse", "albedo": [{}, {}, {}]}}}},
              {{"type": "sphere", "radius": 0.6, "material": {{"type": "null"}}, "interior": "fog", "exterior": "vacuum"}},
              {{"type": "sphere", "radius": 0.3, "material": {{"type": "null"}}, "interior": "vacuum", "exterior": "fog"}}
            ],
            "lights": [{{"type": "point", "position": [0, 0, 0], "intensity": {i}}}]
        }}"#,
            rho[0], rho[1], rho[2]
        );
        let s = scene(&json);
        // rays from the vacuum gap 0.65 < |p| < 0.95 pointing outwards (p . d > 0) never
        // enter the fog: they see the wall directly
        let est = estimate(&s, 6, 12288, |rng| {
            let p = point_in(rng, 0.95, |p| p.length() < 0.65 || p.length() > 0.95);
            let mut d = uniform_sphere(rng.uniform2());
            if d.dot(p) < 0.0 {
                d = -d;
            }
            Ray::new(p, d)
        });
        let want = rho.map(|a| a * i / ((1.0 - a) * PI * r * r));
        check("point light in a sphere", &est, want);
    }
}

mod photon {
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
    use super::common;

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
}
