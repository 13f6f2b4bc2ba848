//! Renders with participating media against independent expectations: Beer-Lambert
//! transmittance through nested homogeneous media and through a real OpenVDB grid
//! (closed-form optical depth of its affine field), single scattering against a 1D
//! quadrature computed here, and furnaces in which a non-absorbing medium (homogeneous
//! or the VDB smoke) inside walls of uniform radiance must leave the radiance unchanged.
//! Tolerances: the mean residual over the pixels within 5 standard errors (see
//! `common::check_residuals`).

mod common;

use common::{check_residuals, render_path};
use hashbeam::scene::Scene;
use std::f64::consts::PI;
use std::path::Path;

/// Scenes here reference `volumes/` relative to the repository root.
fn scene(json: &str) -> Scene {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("test.json");
    Scene::from_json(json, &file).unwrap_or_else(|e| panic!("{e}"))
}

/// Unit direction of raster point `(px, py)` for a camera with axes `right`, `up` and
/// viewing direction `fwd` (independent pinhole model).
fn ray_dir(
    right: [f64; 3],
    up: [f64; 3],
    fwd: [f64; 3],
    fov: f64,
    res: u32,
    px: f64,
    py: f64,
) -> [f64; 3] {
    let tan = (fov.to_radians() * 0.5).tan();
    let sx = (2.0 * px / res as f64 - 1.0) * tan;
    let sy = (1.0 - 2.0 * py / res as f64) * tan;
    let d: Vec<f64> = (0..3)
        .map(|i| sx * right[i] + sy * up[i] + fwd[i])
        .collect();
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    [d[0] / n, d[1] / n, d[2] / n]
}

/// Pixel footprint average of `f(direction)` by a `q x q` midpoint rule.
fn footprint(
    q: u32,
    res: u32,
    x: u32,
    y: u32,
    dir: &dyn Fn(f64, f64) -> [f64; 3],
    f: &dyn Fn([f64; 3]) -> f64,
) -> f64 {
    let mut s = 0.0;
    for i in 0..q {
        for j in 0..q {
            let px = x as f64 + (i as f64 + 0.5) / q as f64;
            let py = y as f64 + (j as f64 + 0.5) / q as f64;
            let _ = res;
            s += f(dir(px, py));
        }
    }
    s / (q * q) as f64
}

fn check_channels(
    name: &str,
    film: &hashbeam::film::Film,
    res: u32,
    expected: &dyn Fn(u32, u32, usize) -> f64,
) {
    for c in 0..3 {
        let mut est = Vec::new();
        let mut exp = Vec::new();
        for y in 0..res {
            for x in 0..res {
                est.push(film.pixel(x, y).to_array()[c] as f64);
                exp.push(expected(x, y, c));
            }
        }
        check_residuals(&format!("{name} channel {c}"), &est, &exp, 5.0, 1e-4);
    }
}

/// An emitter seen through a box of absorbing fog in absorbing global haze:
/// `L = Le exp(-(sigma_haze 5 + sigma_fog 1) / |d_z|)` (nested media: the box's exterior
/// defaults to the global medium).
#[test]
fn beer_lambert_through_nested_homogeneous_media() {
    let (haze, fog, le) = (0.05f64, [0.3f64, 0.6, 1.2], [1.0f64, 2.0, 3.0]);
    let (res, fov) = (10u32, 8.0f64);
    let json = format!(
        r#"{{
        "camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0], "fov": {fov}, "resolution": [{res}, {res}]}},
        "media": [
          {{"name": "haze", "type": "homogeneous", "sigma_a": {haze}}},
          {{"name": "fog", "type": "homogeneous", "sigma_a": [{}, {}, {}]}}
        ],
        "medium": "haze",
        "shapes": [
          {{"type": "quad", "corner": [-3, -3, -1], "edge_u": [6, 0, 0], "edge_v": [0, 6, 0], "emission": [{}, {}, {}]}},
          {{"type": "box", "min": [-2, -2, -0.5], "max": [2, 2, 0.5], "material": {{"type": "null"}}, "interior": "fog"}}
        ]
    }}"#,
        fog[0], fog[1], fog[2], le[0], le[1], le[2]
    );
    let s = scene(&json);
    let film = render_path(&s, 32, 5, None);
    let dir = |px: f64, py: f64| {
        ray_dir(
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, -1.0],
            fov,
            res,
            px,
            py,
        )
    };
    check_channels("nested beer-lambert", &film, res, &|x, y, c| {
        le[c]
            * footprint(6, res, x, y, &dir, &|d| {
                (-(haze * 5.0 + fog[c]) / d[2].abs()).exp()
            })
    });
}

/// Single scattering (max_depth 1) in a slab of Henyey-Greenstein fog lit by a
/// directional light, seen against a black background:
/// `L = int sigma_s E p_HG(mu) exp(-sigma_t s_cam) exp(-sigma_t s_light) dt` along the
/// camera ray, by Simpson's rule here.
#[test]
fn single_scattering_matches_quadrature() {
    let (sa, ss, g, e) = ([0.05f64, 0.1, 0.2], [0.4f64, 0.3, 0.2], 0.4f64, 2.0f64);
    let wl = {
        let n = (0.25f64 + 1.0).sqrt();
        [0.5 / n, 0.0, -1.0 / n]
    };
    let (res, fov) = (8u32, 4.0f64);
    let json = format!(
        r#"{{
        "camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0], "fov": {fov}, "resolution": [{res}, {res}]}},
        "render": {{"max_depth": 1}},
        "media": [{{"name": "fog", "type": "homogeneous", "sigma_a": [{}, {}, {}], "sigma_s": [{}, {}, {}],
                    "phase": {{"type": "hg", "g": {g}}}}}],
        "shapes": [{{"type": "box", "min": [-20, -20, -0.5], "max": [20, 20, 0.5], "material": {{"type": "null"}},
                     "interior": "fog"}}],
        "lights": [{{"type": "directional", "direction": [0.5, 0, -1], "irradiance": {e}}}]
    }}"#,
        sa[0], sa[1], sa[2], ss[0], ss[1], ss[2]
    );
    let s = scene(&json);
    let film = render_path(&s, 128, 9, None);
    let dir = |px: f64, py: f64| {
        ray_dir(
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, -1.0],
            fov,
            res,
            px,
            py,
        )
    };
    let radiance = |d: [f64; 3], c: usize| {
        let st = sa[c] + ss[c];
        let (t0, t1) = ((0.5 - 5.0) / d[2], (-0.5 - 5.0) / d[2]);
        let mu = -(d[0] * wl[0] + d[1] * wl[1] + d[2] * wl[2]);
        let phase = (1.0 - g * g) / (4.0 * PI * (1.0 + g * g - 2.0 * g * mu).powf(1.5));
        let f = |t: f64| {
            let z = 5.0 + t * d[2];
            let s_light = (0.5 - z) / wl[2].abs();
            ss[c] * e * phase * (-st * (t - t0)).exp() * (-st * s_light).exp()
        };
        let n = 200;
        let h = (t1 - t0) / n as f64;
        let mut acc = f(t0) + f(t1);
        for i in 1..n {
            acc += f(t0 + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        acc * h / 3.0
    };
    check_channels("single scattering", &film, res, &|x, y, c| {
        footprint(3, res, x, y, &dir, &|d| radiance(d, c))
    });
}

/// Walls of uniform radiance `Le` (black, both sides emitting) around a purely
/// scattering medium: the radiance is `Le` everywhere (the RTE's loss and in-scattering
/// cancel), whatever the medium. The camera sits inside the medium.
fn furnace(medium: &str, box_lo: f64, box_hi: f64, camera: [f64; 3], spp: u32) {
    let le = [0.5f64, 1.0, 1.5];
    let json = format!(
        r#"{{
        "camera": {{"position": [{}, {}, {}], "look_at": [0, 0.1, 0], "fov": 80, "resolution": [16, 16], "medium": "m"}},
        "render": {{"max_depth": 100000}},
        "media": [{medium}],
        "shapes": [{{"type": "box", "min": [{box_lo}, {box_lo}, {box_lo}], "max": [{box_hi}, {box_hi}, {box_hi}],
                     "emission": [{}, {}, {}], "two_sided": true, "material": {{"type": "diffuse", "albedo": 0}},
                     "interior": "m"}}]
    }}"#,
        camera[0], camera[1], camera[2], le[0], le[1], le[2]
    );
    let s = scene(&json);
    let film = render_path(&s, spp, 2, None);
    check_channels("furnace", &film, 16, &|_, _, c| le[c]);
}

/// Henyey-Greenstein at `g = +-0.99999` (issue 13, class 6): the path tracer used to drop
/// most samples as non-finite; now none (`render_path` asserts zero rejected samples) and
/// the furnace holds.
#[test]
fn extreme_hg_furnace_keeps_the_wall_radiance() {
    for g in [0.99999, -0.99999, 0.9999] {
        furnace(
            &format!(
                r#"{{"name": "m", "type": "homogeneous", "sigma_s": [0.5, 1, 2], "phase": {{"type": "hg", "g": {g}}}}}"#
            ),
            -1.0,
            1.0,
            [0.2, -0.3, 0.5],
            16,
        );
    }
}

#[test]
fn homogeneous_furnace_keeps_the_wall_radiance() {
    furnace(
        r#"{"name": "m", "type": "homogeneous", "sigma_s": [0.5, 1, 2], "phase": {"type": "hg", "g": 0.6}}"#,
        -1.0,
        1.0,
        [0.2, -0.3, 0.5],
        16,
    );
}

#[test]
fn vdb_smoke_furnace_keeps_the_wall_radiance() {
    furnace(
        r#"{"name": "m", "type": "grid", "file": "volumes/smoke.vdb", "grid": "density", "sigma_s": [4, 8, 12],
            "phase": {"type": "hg", "g": -0.3}, "transform": {"translate": [-0.3, -1.2, 0.5]}}"#,
        -1.0,
        1.0,
        [0.0, 0.0, 0.95],
        16,
    );
}

/// An emitter seen through the ramp VDB (the affine field `alpha + beta . (x - origin)`
/// that OpenVDB wrote, see volumes/expected.json) as the global medium, absorbing only:
/// `L = Le exp(-sigma_a tau)`, `tau` the optical depth of the exact trilinear field
/// (the affine field on the active box, falling linearly to 0 over the one-voxel shell
/// around it), integrated here piecewise with Simpson's rule (exact for its quadratics).
#[test]
fn beer_lambert_through_a_vdb_grid() {
    let (sa, le) = ([0.3f64, 0.6, 0.9], [1.0f64, 2.0, 3.0]);
    let (res, fov) = (8u32, 2.0f64);
    let json = format!(
        r#"{{
        "camera": {{"position": [5, 0, 0], "look_at": [0, 0, 0], "fov": {fov}, "resolution": [{res}, {res}]}},
        "media": [{{"name": "ramp", "type": "grid", "file": "volumes/ramp.vdb", "grid": "density",
                    "sigma_a": [{}, {}, {}]}}],
        "medium": "ramp",
        "shapes": [{{"type": "quad", "corner": [-2, -2, -2], "edge_u": [0, 4, 0], "edge_v": [0, 0, 4],
                     "emission": [{}, {}, {}]}}]
    }}"#,
        sa[0], sa[1], sa[2], le[0], le[1], le[2]
    );
    let s = scene(&json);
    let film = render_path(&s, 64, 4, None);
    // the field from volumes/expected.json
    let (alpha, beta, origin, h) = (0.2, [0.8, 0.1, -0.05], [-1.0, -1.15, -1.15], 0.1);
    let (x_lo, x_hi) = (-1.0, 1.3);
    let field = |p: [f64; 3]| alpha + (0..3).map(|i| beta[i] * (p[i] - origin[i])).sum::<f64>();
    let density = |p: [f64; 3]| {
        // rays stay well inside the y and z extent; only the x shell matters
        if p[0] < x_lo - h || p[0] > x_hi + h {
            0.0
        } else if p[0] < x_lo {
            field([x_lo, p[1], p[2]]) * (p[0] - (x_lo - h)) / h
        } else if p[0] > x_hi {
            field([x_hi, p[1], p[2]]) * ((x_hi + h) - p[0]) / h
        } else {
            field(p)
        }
    };
    let tau = |d: [f64; 3]| {
        let o = [5.0, 0.0, 0.0];
        // breakpoints where the ray crosses the x planes of the box and shell
        let ts: Vec<f64> = [x_hi + h, x_hi, x_lo, x_lo - h]
            .iter()
            .map(|x| (x - o[0]) / d[0])
            .collect();
        let at = |t: f64| density([o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]);
        let mut acc = 0.0;
        for w in ts.windows(2) {
            let (a, b) = (w[0], w[1]);
            acc += (b - a) / 6.0
                * (at(a + 1e-9 * (b - a)) + 4.0 * at(0.5 * (a + b)) + at(b - 1e-9 * (b - a)));
        }
        acc
    };
    let dir = |px: f64, py: f64| {
        ray_dir(
            [0.0, 0.0, -1.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            fov,
            res,
            px,
            py,
        )
    };
    check_channels("vdb beer-lambert", &film, res, &|x, y, c| {
        le[c] * footprint(4, res, x, y, &dir, &|d| (-sa[c] * tau(d)).exp())
    });
}
