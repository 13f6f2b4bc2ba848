//! Renders of small scenes against independent expectations (closed forms, quadrature
//! computed here, exact invariants), with tolerances from the estimator's noise.
//!
//! Each stochastic check compares every pixel's estimate with its own expectation
//! (the expectation is the average over the pixel's footprint, computed by midpoint
//! quadrature with an independent pinhole model) and requires the mean residual to lie
//! within 5 standard errors, the standard error estimated from the residuals' spread.

mod common;

use common::{check_residuals, render_path, scene};
use std::f64::consts::PI;

/// A camera looking straight down from `(0, h, 0)`, `up = -z`: raster `(px, py)` maps
/// to the plane point `(h sx, 0, -h sy)` (independent pinhole model).
fn down_camera_point(h: f64, fov_deg: f64, w: u32, hgt: u32, px: f64, py: f64) -> (f64, f64) {
    let tan = (fov_deg.to_radians() * 0.5).tan();
    let aspect = w as f64 / hgt as f64;
    let sx = (2.0 * px / w as f64 - 1.0) * tan * aspect;
    let sy = (1.0 - 2.0 * py / hgt as f64) * tan;
    (h * sx, -h * sy)
}

/// Footprint average of `f(x, z)` over pixel `(x, y)` by an `q x q` midpoint rule.
fn pixel_average(
    cam_h: f64,
    fov: f64,
    w: u32,
    h: u32,
    x: u32,
    y: u32,
    f: &dyn Fn(f64, f64) -> f64,
) -> f64 {
    let q = 24;
    let mut s = 0.0;
    for i in 0..q {
        for j in 0..q {
            let px = x as f64 + (i as f64 + 0.5) / q as f64;
            let py = y as f64 + (j as f64 + 0.5) / q as f64;
            let (wx, wz) = down_camera_point(cam_h, fov, w, h, px, py);
            s += f(wx, wz);
        }
    }
    s / (q * q) as f64
}

fn plane_scene(light: &str, fov: f64, res: u32) -> String {
    format!(
        r#"{{
        "camera": {{"position": [0, 5, 0], "look_at": [0, 0, 0], "up": [0, 0, -1], "fov": {fov}, "resolution": [{res}, {res}]}},
        "shapes": [{{"type": "quad", "corner": [-50, 0, -50], "edge_u": [0, 0, 100], "edge_v": [100, 0, 0],
                     "material": {{"type": "diffuse", "albedo": [0.2, 0.5, 0.8]}}}}],
        "lights": [{light}]
    }}"#
    )
}

/// Compares the three channels of a rendered plane with `albedo / pi * E(x, z)`.
fn check_plane(
    name: &str,
    json: &str,
    fov: f64,
    res: u32,
    spp: u32,
    irradiance: &dyn Fn(f64, f64) -> f64,
) {
    let s = scene(json);
    let film = render_path(&s, spp, 7, None);
    let albedo = [0.2, 0.5, 0.8];
    for (c, a) in albedo.iter().enumerate() {
        let mut est = Vec::new();
        let mut exp = Vec::new();
        for y in 0..res {
            for x in 0..res {
                est.push(film.pixel(x, y).to_array()[c] as f64);
                exp.push(a / PI * pixel_average(5.0, fov, res, res, x, y, irradiance));
            }
        }
        check_residuals(&format!("{name} channel {c}"), &est, &exp, 5.0, 2e-5);
    }
}

/// A diffuse plane under a point light: `E = I cos(theta) / r^2`. The only noise is the
/// pixel jitter.
#[test]
fn point_light_over_diffuse_plane() {
    let (lx, ly, lz, i) = (1.5, 1.0, 0.5, 5.0);
    let json = plane_scene(
        &format!(r#"{{"type": "point", "position": [{lx}, {ly}, {lz}], "intensity": {i}}}"#),
        30.0,
        12,
    );
    let e = move |x: f64, z: f64| {
        let (dx, dy, dz) = (lx - x, ly, lz - z);
        let r2 = dx * dx + dy * dy + dz * dz;
        i * (dy / r2.sqrt()) / r2
    };
    check_plane("point", &json, 30.0, 12, 16, &e);
}

/// A spot light pointing down: `E = I smoothstep(cos_total, cos_start, cos_axis)
/// cos(theta) / r^2`, covering the inside, the falloff ring and the dark outside.
#[test]
fn spot_light_over_diffuse_plane() {
    let (ly, i, cone, start) = (2.0, 3.0, 25.0f64, 15.0f64);
    let json = plane_scene(
        &format!(
            r#"{{"type": "spot", "position": [0, {ly}, 0], "direction": [0, -1, 0], "intensity": {i},
                "cone_angle": {cone}, "falloff_start": {start}}}"#
        ),
        20.0,
        16,
    );
    let (ct, cs) = (cone.to_radians().cos(), start.to_radians().cos());
    let e = move |x: f64, z: f64| {
        let r2 = x * x + ly * ly + z * z;
        let cos = ly / r2.sqrt();
        let t = ((cos - ct) / (cs - ct)).clamp(0.0, 1.0);
        i * t * t * (3.0 - 2.0 * t) * cos / r2
    };
    check_plane("spot", &json, 20.0, 16, 16, &e);
}

/// A directional light: `E = E0 cos(theta)` everywhere (no noise at all).
#[test]
fn directional_light_over_diffuse_plane() {
    let d = [-0.3f64, -1.0, 0.2];
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let e0 = 2.0;
    let json = plane_scene(
        &format!(
            r#"{{"type": "directional", "direction": [{}, {}, {}], "irradiance": {e0}}}"#,
            d[0], d[1], d[2]
        ),
        30.0,
        8,
    );
    let e = move |_x: f64, _z: f64| e0 * (-d[1] / n);
    check_plane("directional", &json, 30.0, 8, 4, &e);
}

/// A diffuse plane under a one-sided emissive disk parallel to it, at height `h`:
/// `E(rho) = pi L / 2 (1 - (h^2 + rho^2 - R^2) / sqrt((h^2 + R^2 + rho^2)^2 - 4 R^2 rho^2))`
/// (the classic parallel-disk form factor). Lit by MIS of light and BSDF sampling.
#[test]
fn disk_area_light_over_diffuse_plane() {
    let (h, r, l) = (1.0f64, 0.6f64, 4.0f64);
    // the camera (height 5) sees the plane around the origin through the disk's hole:
    // the disk is at height 1, centred at (1.2, 1, 0), off the view cone
    let (cx, cz) = (1.2, 0.0);
    let json = plane_scene("", 10.0, 16);
    let json = json.replace(
        r#""shapes": ["#,
        &format!(
            r#""shapes": [{{"type": "disk", "center": [{cx}, {h}, {cz}], "normal": [0, -1, 0], "radius": {r}, "emission": {l}}},"#
        ),
    );
    let e = move |x: f64, z: f64| {
        let rho2 = (x - cx).powi(2) + (z - cz).powi(2);
        let a = h * h + rho2 - r * r;
        let b = ((h * h + r * r + rho2).powi(2) - 4.0 * r * r * rho2).sqrt();
        PI * l / 2.0 * (1.0 - a / b)
    };
    check_plane("disk", &json, 10.0, 16, 64, &e);
}

/// A diffuse plane under an emissive sphere entirely above its horizon:
/// `E = pi L (R / d)^2 cos(theta)` (a uniform sphere acts like a point of intensity
/// `pi R^2 L` for irradiance). Lit by cone sampling of the sphere and BSDF sampling.
#[test]
fn sphere_area_light_over_diffuse_plane() {
    let (cx, cy, cz, r, l) = (0.8f64, 1.2f64, 0.3f64, 0.4f64, 3.0f64);
    let json = plane_scene("", 10.0, 16).replace(
        r#""shapes": ["#,
        &format!(
            r#""shapes": [{{"type": "sphere", "center": [{cx}, {cy}, {cz}], "radius": {r}, "emission": {l}}},"#
        ),
    );
    let e = move |x: f64, z: f64| {
        let d2 = (x - cx).powi(2) + cy * cy + (z - cz).powi(2);
        PI * l * r * r / d2 * (cy / d2.sqrt())
    };
    check_plane("sphere", &json, 10.0, 16, 32, &e);
}

/// A closed box whose walls emit `Le` (both sides) with diffuse albedo `a`, and an
/// emissive sphere with the same `Le` and `a` inside: the radiance is `Le / (1 - a)`
/// everywhere (L = Le + a L). Tests area-light sampling of meshes and spheres, MIS and
/// Russian roulette together.
#[test]
fn furnace_box_gives_le_over_one_minus_albedo() {
    let (le, a) = (0.8f64, 0.6f64);
    let json = format!(
        r#"{{
        "camera": {{"position": [0.3, -0.2, 0.8], "look_at": [0, 0, 0], "fov": 90, "resolution": [24, 24]}},
        "materials": [{{"name": "m", "type": "diffuse", "albedo": {a}}}],
        "shapes": [
          {{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "material": "m", "emission": {le}, "two_sided": true}},
          {{"type": "sphere", "center": [-0.3, 0.2, -0.2], "radius": 0.4, "material": "m", "emission": {le}}}
        ]
    }}"#
    );
    let s = scene(&json);
    let film = render_path(&s, 48, 3, None);
    let want = le / (1.0 - a);
    let est: Vec<f64> = film.image().iter().map(|p| p.average() as f64).collect();
    let exp = vec![want; est.len()];
    check_residuals("furnace", &est, &exp, 5.0, 1e-5);
}

/// Albedo 0: every pixel is exactly the wall radiance; a mirror sphere shows
/// `reflectance * Le` (a convex mirror sees only walls: no Russian roulette happens
/// before the wall), a glass sphere `Le` (the `eta^2` factors of entering and leaving
/// cancel, and `eta_scale` keeps Russian roulette off).
#[test]
fn black_furnace_is_exact_through_mirror_and_glass() {
    let le = [0.5f32, 1.0, 2.0];
    for (sphere, inner) in [
        (r#"{"type": "mirror", "reflectance": 0.75}"#, 0.75f32),
        (r#"{"type": "dielectric", "ior": 1.33}"#, 1.0),
    ] {
        let json = format!(
            r#"{{
            "camera": {{"position": [0, 0, 0.9], "look_at": [0, 0, 0], "fov": 70, "resolution": [20, 20]}},
            "shapes": [
              {{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "emission": [0.5, 1.0, 2.0], "two_sided": true,
               "material": {{"type": "diffuse", "albedo": 0}}}},
              {{"type": "sphere", "center": [0.1, 0, 0], "radius": 0.4, "material": {sphere}}}
            ]
        }}"#
        );
        let s = scene(&json);
        let film = render_path(&s, 8, 1, None);
        let (mut on, mut off) = (0, 0);
        for p in film.image() {
            let p = p.to_array();
            let ratio = p[0] / le[0];
            for c in 0..3 {
                // every sample of a pixel is the same multiple of Le, so the mean is too
                assert!((p[c] / le[c] - ratio).abs() < 1e-5, "{p:?}");
            }
            if (ratio - 1.0).abs() < 1e-4 {
                off += 1;
            } else if (ratio - inner).abs() < 1e-4 {
                on += 1;
            } else {
                // a pixel on the silhouette mixes both; nothing else is allowed
                assert!(
                    ratio > inner - 1e-4 && ratio < 1.0 + 1e-4,
                    "{sphere}: {p:?}"
                );
            }
        }
        assert!(off > 100, "{sphere}: {on} on the sphere, {off} off");
        if inner != 1.0 {
            assert!(on > 20, "{sphere}: {on} on the sphere");
        }
    }
}

/// The image is the same, bit for bit, on 1 and 2 threads (with and without media).
#[test]
fn image_is_thread_count_independent() {
    for name in ["cornell.json", "cornell_fog.json"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenes")
            .join(name);
        let mut s = hashbeam::scene::Scene::load(&path).unwrap();
        s.camera = s.camera.clone().with_resolution(40, 40);
        let a = render_path(&s, 3, 11, Some(1));
        let b = render_path(&s, 3, 11, Some(2));
        let (ia, ib) = (a.image(), b.image());
        assert!(
            ia.iter()
                .zip(&ib)
                .all(|(x, y)| x.to_array().map(f32::to_bits) == y.to_array().map(f32::to_bits)),
            "{name}"
        );
        // and the seed matters
        let c = render_path(&s, 3, 12, Some(2));
        assert!(ia != c.image(), "{name}");
    }
}
