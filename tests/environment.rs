//! Environment lights (issue 16): a constant sky or a lat-long image, importance-sampled
//! for next-event estimation, emitting photons over the scene's bounding disk, seen by
//! rays that leave the scene (attenuated by the media they cross).
//!
//! The images are written by the tests themselves (small EXRs in a temporary folder).
//! Every case is listed in tests/README.md with its reference and tolerance.

mod common;

use common::photon::{PassRegions, compare, film_f64, mean_se, path_batches};
use common::{check_residuals, render_path, scene};
use hashbeam::film::{ExrMetadata, write_exr};
use hashbeam::integrator::photon::{self, PhotonOptions, SingleScatter};
use hashbeam::integrator::reverse::{self, ReverseOptions};
use hashbeam::light::{Environment, Light};
use hashbeam::math::{Mat3, Vec2, Vec3};
use hashbeam::sampling::{Rng, stream, uniform_sphere};
use hashbeam::scene::Scene;
use hashbeam::spectrum::Rgb;
use std::f64::consts::PI;
use std::path::{Path, PathBuf};

/// A small sky: a blue gradient over a dark ground, and a sun of `sun` radiance in the
/// `2 x 1` pixels at columns `sx, sx + 1` of row `sy`.
fn sky(w: u32, h: u32, sx: u32, sy: u32, sun: f32) -> Vec<Rgb> {
    let mut px = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        for x in 0..w {
            let v = (y as f32 + 0.5) / h as f32;
            let u = (x as f32 + 0.5) / w as f32;
            let l = if v < 0.5 {
                Rgb::new(0.3, 0.45, 0.8) * (1.2 - v) * (1.0 + 0.3 * (6.0 * u).sin())
            } else {
                Rgb::new(0.12, 0.1, 0.07)
            };
            px.push(if y == sy && (x == sx || x == sx + 1) {
                Rgb::new(sun, sun * 0.95, sun * 0.85)
            } else {
                l
            });
        }
    }
    px
}

/// Writes `px` as an EXR `name` in `dir` and returns its path.
fn write_map(dir: &Path, name: &str, w: u32, h: u32, px: &[Rgb]) -> PathBuf {
    let p = dir.join(name);
    write_exr(&p, w, h, px, &ExrMetadata::default()).unwrap();
    p
}

/// The mean and standard error of the mean of samples, per channel.
fn channel_stats(x: &[[f64; 3]]) -> [(f64, f64); 3] {
    std::array::from_fn(|c| {
        let n = x.len() as f64;
        let m = x.iter().map(|v| v[c]).sum::<f64>() / n;
        let var = x.iter().map(|v| (v[c] - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, (var / n).sqrt())
    })
}

fn rgb64(l: Rgb) -> [f64; 3] {
    [l.r as f64, l.g as f64, l.b as f64]
}

/// A white furnace: a diffuse sphere of albedo 1 resting on a diffuse disk of albedo 1,
/// under a constant sky `L`. Every point then sees `L` in every direction (the sky, or a
/// surface that reflects all of the `L` it receives), so every pixel is `L`.
const FURNACE: &str = r#"{
  "camera": {"position": [0, 1.2, 4.5], "look_at": [0, 0.7, 0], "fov": 30, "resolution": [16, 16]},
  "render": {"max_depth": 1000},
  "lights": [{"type": "environment", "radiance": [0.5, 1.0, 1.5]}],
  "materials": [{"name": "white", "type": "diffuse", "albedo": 1}],
  "shapes": [
    {"type": "sphere", "center": [0, 1, 0], "radius": 1, "material": "white"},
    {"type": "disk", "center": [0, 0, 0], "normal": [0, 1, 0], "radius": 4, "material": "white"}
  ]
}"#;

const FURNACE_L: [f64; 3] = [0.5, 1.0, 1.5];

/// Checks batches of region means against `FURNACE_L`: every region and channel within
/// `5 se + b L`, with `5 se` below `power L` (so that the check sees a bias of that
/// size); prints the largest relative deviation and standard error.
fn check_furnace(name: &str, batches: &[Vec<[f64; 3]>], b: f64, power: f64) {
    let (mut worst, mut worst_se, mut sum) = (0.0f64, 0.0f64, 0.0f64);
    let n = batches[0].len();
    for r in 0..n {
        for (c, &want) in FURNACE_L.iter().enumerate() {
            let x: Vec<f64> = batches.iter().map(|v| v[r][c]).collect();
            let (m, se) = mean_se(&x);
            worst = worst.max((m - want).abs() / want);
            worst_se = worst_se.max(se / want);
            sum += (m - want) / want;
            assert!(
                (m - want).abs() <= 5.0 * se + b * want,
                "{name}: region {r} channel {c}: {m} vs {want} (se {se})"
            );
            assert!(
                5.0 * se < power * want,
                "{name}: noise too large for the bound"
            );
        }
    }
    eprintln!(
        "{name}: largest relative deviation {:.3} %, mean {:+.3} %, largest relative se {:.3} %",
        100.0 * worst,
        100.0 * sum / (3 * n) as f64,
        100.0 * worst_se
    );
}

/// The path tracer: 8 renders of 16 spp, 8 x 8-pixel regions, within 5 standard errors
/// (5 se below 5 % of `L`).
#[test]
fn white_furnace_path() {
    let s = scene(FURNACE);
    let b = path_batches(&s, 8, 16, 8);
    check_furnace("furnace, path", &b, 1e-4, 0.05);
}

/// The photon integrator: direct light by next-event estimation, the interreflections
/// between the ball and the floor from the global map (32 passes of 200 000 photons, 16
/// camera samples per pixel per pass). Its kernel bias (the density estimate near the
/// contact point, where the irradiance changes over a kernel width) is allowed 2 % of `L`
/// per 8 x 8-pixel region on top of 5 standard errors (5 se itself must stay below 5 %).
#[test]
fn white_furnace_photon() {
    let s = scene(FURNACE);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 200_000;
    opts.run.passes = 32;
    opts.pass_spp = 16;
    opts.run.seed = 4;
    let mut passes = PassRegions::new(16, 16, 8);
    let mut on_pass = |r: &photon::PassReport| {
        passes.push(r.film, r.pass);
        Ok(())
    };
    let res = photon::render(&s, &opts, &mut on_pass).unwrap();
    assert_eq!(res.stats.rejected, 0);
    check_furnace("furnace, photon", &passes.out, 0.02, 0.05);
}

/// Irradiance at a point with normal +y under a map with a sun, by next-event
/// estimation only, with the environment's importance sampling and with uniform sphere
/// sampling (`L cos 4 pi`). The reference is the map's cosine-weighted integral from the
/// pixels: per pixel of the upper half (the horizon is a row boundary),
/// `L (2 pi / w) (sin^2 theta_1 - sin^2 theta_0) / 2`, exact for the piecewise-constant
/// map. Both means lie within 5 standard errors of it and of each other, and the
/// importance-sampled variance is at least 10 times lower (measured: printed).
#[test]
fn importance_sampling_beats_uniform_on_a_sun() {
    let (w, h) = (64u32, 32u32);
    let px = sky(w, h, 20, 5, 3000.0);
    let env = Environment::image(w, h, px.clone(), Mat3::IDENTITY).unwrap();
    let mut reference = [0.0f64; 3];
    for y in 0..h / 2 {
        let t0 = PI * y as f64 / h as f64;
        let t1 = PI * (y + 1) as f64 / h as f64;
        let k = 2.0 * PI / w as f64 * (t1.sin().powi(2) - t0.sin().powi(2)) / 2.0;
        for x in 0..w {
            let l = rgb64(px[(y * w + x) as usize]);
            for c in 0..3 {
                reference[c] += k * l[c];
            }
        }
    }
    let n = 400_000;
    let mut rng = Rng::keyed(&[stream::TEST, 16, 1]);
    let is: Vec<[f64; 3]> = (0..n)
        .map(|_| match env.sample_li(Vec3::ZERO, rng.uniform2()) {
            Some(ls) if ls.pdf > 0.0 => {
                let k = ls.wi.y.max(0.0) as f64 / ls.pdf as f64;
                rgb64(ls.li).map(|c| c * k)
            }
            _ => [0.0; 3],
        })
        .collect();
    let mut rng = Rng::keyed(&[stream::TEST, 16, 2]);
    let un: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            let wi = uniform_sphere(rng.uniform2());
            let k = wi.y.max(0.0) as f64 * 4.0 * PI;
            rgb64(env.le(wi)).map(|c| c * k)
        })
        .collect();
    let (a, b) = (channel_stats(&is), channel_stats(&un));
    for c in 0..3 {
        let ((mi, si), (mu, su)) = (a[c], b[c]);
        let ratio = (su / si).powi(2);
        eprintln!(
            "channel {c}: reference {:.4}, importance {mi:.4} (se {si:.2e}), uniform {mu:.4} (se {su:.2e}), variance ratio {ratio:.1}",
            reference[c]
        );
        assert!((mi - reference[c]).abs() <= 5.0 * si + 1e-5 * reference[c]);
        assert!((mu - reference[c]).abs() <= 5.0 * su + 1e-5 * reference[c]);
        assert!((mi - mu).abs() <= 5.0 * (si * si + su * su).sqrt());
        assert!(ratio > 10.0, "importance sampling is not better: {ratio}");
    }
}

/// The environment's solid-angle density: `pdf` agrees with every sample's pdf, its
/// integral over the sphere is 1 (uniform-sphere estimate of `4 pi pdf`, 5 standard
/// errors), and the mean photon power weight is the light's power `pi R^2 int L`
/// (5 standard errors); a rotation turns the sky: `le(R d)` of the rotated map is
/// `le(d)` of the unrotated one.
#[test]
fn environment_pdf_power_and_rotation() {
    let (w, h) = (32u32, 16u32);
    let px = sky(w, h, 9, 3, 500.0);
    let mut env = Environment::image(w, h, px.clone(), Mat3::IDENTITY).unwrap();
    env.set_bounds(Vec3::new(0.5, 1.0, -2.0), 3.0);
    let mut rng = Rng::keyed(&[stream::TEST, 16, 3]);
    for _ in 0..20_000 {
        let ls = env.sample_li(Vec3::ZERO, rng.uniform2()).unwrap();
        let p = env.pdf(ls.wi);
        assert!((p - ls.pdf).abs() <= 2e-3 * ls.pdf, "{p} vs {}", ls.pdf);
    }
    let n = 200_000;
    let x: Vec<f64> = (0..n)
        .map(|_| env.pdf(uniform_sphere(rng.uniform2())) as f64 * 4.0 * PI)
        .collect();
    let (m, se) = mean_se(&x);
    assert!((m - 1.0).abs() <= 5.0 * se, "pdf integral {m} (se {se})");
    let pw: Vec<[f64; 3]> = (0..n)
        .map(
            |_| match env.sample_emission(rng.uniform2(), rng.uniform2()) {
                Some(e) => rgb64(e.power),
                None => [0.0; 3],
            },
        )
        .collect();
    let want = rgb64(env.power());
    let st = channel_stats(&pw);
    for c in 0..3 {
        let (m, se) = st[c];
        assert!(
            (m - want[c]).abs() <= 5.0 * se,
            "power {m} vs {} (se {se})",
            want[c]
        );
    }
    // the power from the pixels directly: pi R^2 sum L dOmega
    let mut direct = 0.0f64;
    for y in 0..h {
        let dw = 2.0 * PI / w as f64
            * ((PI * y as f64 / h as f64).cos() - (PI * (y + 1) as f64 / h as f64).cos());
        for x in 0..w {
            direct += px[(y * w + x) as usize].r as f64 * dw;
        }
    }
    assert!((want[0] - PI * 9.0 * direct).abs() <= 1e-4 * want[0]);
    let rot = Mat3::from_rotation_y(0.7) * Mat3::from_rotation_x(-0.4);
    let turned = Environment::image(w, h, px, rot).unwrap();
    for _ in 0..1000 {
        let d = uniform_sphere(rng.uniform2());
        assert_eq!(turned.le(rot * d), env.le(d));
        assert!((turned.pdf(rot * d) - env.pdf(d)).abs() <= 1e-3 * env.pdf(d).max(1e-3));
    }
}

/// The lat-long convention (Mitsuba's): the image centre is +z, `u = 0.25` is +x, the top
/// row is +y.
#[test]
fn lat_long_convention() {
    let c = |u: f32, v: f32| Environment::uv_to_direction(Vec2::new(u, v));
    assert!((c(0.5, 0.5) - Vec3::Z).length() < 1e-6);
    assert!((c(0.25, 0.5) - Vec3::X).length() < 1e-6);
    assert!((c(0.75, 0.5) + Vec3::X).length() < 1e-6);
    assert!((c(0.0, 0.5) + Vec3::Z).length() < 1e-6);
    assert!((c(0.3, 0.0) - Vec3::Y).length() < 1e-6);
    let mut rng = Rng::keyed(&[stream::TEST, 16, 4]);
    for _ in 0..1000 {
        let uv = rng.uniform2();
        let back = Environment::direction_to_uv(Environment::uv_to_direction(uv));
        assert!((back - uv).abs().max_element() < 1e-4, "{uv:?} -> {back:?}");
    }
}

/// A small scene lit only by an environment map with a sun: a floor, a box and a ball;
/// in a global haze when `haze`.
fn map_scene(dir: &Path, haze: bool) -> Scene {
    let (w, h) = (32u32, 16u32);
    let map = write_map(dir, "sky.exr", w, h, &sky(w, h, 11, 4, 400.0));
    let json = format!(
        r#"{{
  "camera": {{"position": [0, 2.2, 5], "look_at": [0, 0.5, 0], "fov": 40, "resolution": [16, 16]}},
  "render": {{"max_depth": 16}},{}
  "lights": [{{"type": "environment", "file": "{}", "scale": 0.5,
               "transform": {{"rotate": [0, 30, 0]}}}}],
  "materials": [
    {{"name": "floor", "type": "diffuse", "albedo": [0.6, 0.55, 0.5]}},
    {{"name": "red", "type": "diffuse", "albedo": [0.7, 0.2, 0.15]}}
  ],
  "shapes": [
    {{"type": "quad", "corner": [-2.5, 0, -2.5], "edge_u": [0, 0, 5], "edge_v": [5, 0, 0], "material": "floor"}},
    {{"type": "box", "min": [-1.4, 0, -1.0], "max": [-0.4, 1.2, 0.0], "material": "red"}},
    {{"type": "sphere", "center": [0.8, 0.6, 0.3], "radius": 0.6, "material": "floor"}}
  ]
}}"#,
        if haze {
            r#"
  "medium": "haze",
  "media": [{"name": "haze", "type": "homogeneous", "sigma_a": 0.02, "sigma_s": [0.1, 0.12, 0.15],
             "phase": {"type": "hg", "g": 0.5}}],"#
        } else {
            ""
        },
        map.display()
    );
    Scene::from_json(&json, &dir.join("env.json")).unwrap_or_else(|e| panic!("{e}"))
}

/// The path tracer and the photon integrator agree on the map-lit scene: region means
/// (4 x 4 pixels) within 5 combined standard errors plus 3 % of the path mean for the
/// photon estimate's kernel bias (the comparison helper of tests/photon_vs_path.rs);
/// path 16 renders x 32 spp, photon 16 passes x 100 000 photons x 8 spp.
fn path_and_photon_agree(name: &str, haze: bool, single: SingleScatter) {
    let dir = tempfile::tempdir().unwrap();
    let s = map_scene(dir.path(), haze);
    assert!(matches!(
        s.lights[s.environment.unwrap() as usize],
        Light::Environment(_)
    ));
    let pt = path_batches(&s, 16, 32, 4);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = 100_000;
    opts.run.passes = 16;
    opts.pass_spp = 8;
    opts.run.seed = 8;
    opts.single_scatter = single;
    let mut passes = PassRegions::new(16, 16, 4);
    let mut on_pass = |r: &photon::PassReport| {
        passes.push(r.film, r.pass);
        Ok(())
    };
    let res = photon::render(&s, &opts, &mut on_pass).unwrap();
    assert_eq!(res.stats.rejected, 0);
    compare(name, "photon", &pt, &passes.out, 5.0, 0.03);
}

#[test]
fn path_and_photon_agree_under_an_environment_map() {
    path_and_photon_agree("environment map", false, SingleScatter::Photons);
}

/// The same in a global haze: the sky's photons cross the haze (the bounding disk covers
/// the medium's box), single scattering from the volume map, escaping rays attenuated.
/// The photon estimate is about 2 % low here (mean over the regions), the beam estimate's
/// truncation where the haze's box ends: the camera sits on its face, so the first
/// kernel width of every camera ray sees photons on one side only (with single scattering
/// by NEE, below, the mean difference is -0.4 %); inside the 3 % allowance.
#[test]
fn path_and_photon_agree_in_haze_under_an_environment_map() {
    path_and_photon_agree("environment map, haze", true, SingleScatter::Photons);
}

/// The same with single scattering by next-event estimation along the camera segments
/// (the sky's light sampled from points in the haze, through its shadow rays).
#[test]
fn path_and_photon_agree_in_haze_with_nee() {
    path_and_photon_agree("environment map, haze, nee", true, SingleScatter::Nee);
}

/// The reverse integrator against the path tracer on the same scene (no haze): its
/// camera points gather the sky's light paths; region means within 5 combined standard
/// errors plus 6 % (the kernel allowance of tests/reverse.rs).
#[test]
fn path_and_reverse_agree_under_an_environment_map() {
    let dir = tempfile::tempdir().unwrap();
    let s = map_scene(dir.path(), false);
    let pt = path_batches(&s, 16, 32, 4);
    let mut opts = ReverseOptions::new(&s);
    opts.light_paths = 100_000;
    opts.run.passes = 16;
    opts.pass_spp = 8;
    opts.pixel_radius = 1.0;
    opts.run.seed = 10;
    let mut passes = PassRegions::new(16, 16, 4);
    let mut on_pass = |r: &reverse::PassReport| {
        passes.push(r.film, r.pass);
        Ok(())
    };
    let res = reverse::render(&s, &opts, &mut on_pass).unwrap();
    assert_eq!(res.stats.rejected, 0);
    compare("environment map", "reverse", &pt, &passes.out, 5.0, 0.06);
}

/// Same seed, same image at 1 and 2 threads, for the path tracer and the photon
/// integrator on the map-lit scene (bit for bit).
#[test]
fn environment_render_is_thread_count_independent() {
    let dir = tempfile::tempdir().unwrap();
    let s = map_scene(dir.path(), false);
    let a = render_path(&s, 4, 9, Some(1));
    let b = render_path(&s, 4, 9, Some(2));
    assert_eq!(a.image(), b.image(), "path tracer");
    let photon_image = |threads| {
        let mut opts = PhotonOptions::new(&s);
        opts.photons = 20_000;
        opts.run.passes = 2;
        opts.run.seed = 9;
        opts.run.threads = Some(threads);
        photon::render(&s, &opts, &mut hashbeam::integrator::progressive::NoSink)
            .unwrap()
            .film
            .image()
    };
    assert_eq!(photon_image(1), photon_image(2), "photon");
}

/// Rays that leave through a global absorbing medium see the sky attenuated by the
/// medium between the camera and the end of the medium's box: `L exp(-sigma_a d)` with
/// `d` where the pixel's centre ray leaves `Scene::world_bounds` (the field of view is
/// 2 degrees, so `d` varies by under 2e-4 over a pixel). Path, photon and reverse
/// integrators; per-pixel residuals within 5 standard errors plus 5e-4.
#[test]
fn escaping_rays_see_the_sky_through_the_medium() {
    let json = r#"{
      "camera": {"position": [0, 0, 0], "look_at": [0.1, 0.05, 1], "fov": 2, "resolution": [4, 4]},
      "medium": "haze",
      "media": [{"name": "haze", "type": "homogeneous", "sigma_a": [0.1, 0.2, 0.3]}],
      "lights": [{"type": "environment", "radiance": [1, 2, 3]}],
      "shapes": [
        {"type": "sphere", "center": [3, 3, 3], "radius": 0.1, "material": {"type": "diffuse", "albedo": 0}},
        {"type": "sphere", "center": [-3, -3, -3], "radius": 0.1, "material": {"type": "diffuse", "albedo": 0}}
      ]
    }"#;
    let s = scene(json);
    let sigma = [0.1f64, 0.2, 0.3];
    let radiance = [1.0f64, 2.0, 3.0];
    let wb = s.world_bounds;
    let mut expected = Vec::new();
    for y in 0..4 {
        for x in 0..4 {
            let r = s.camera.generate_ray(x as f32 + 0.5, y as f32 + 0.5);
            let (_, t1) = wb.clip(r.o, r.d.recip(), 0.0, f32::INFINITY).unwrap();
            let d = t1 as f64;
            expected.push(std::array::from_fn::<f64, 3, _>(|c| {
                radiance[c] * (-sigma[c] * d).exp()
            }));
        }
    }
    let check = |name: &str, img: Vec<[f64; 3]>| {
        for c in 0..3 {
            let est: Vec<f64> = img.iter().map(|p| p[c]).collect();
            let exp: Vec<f64> = expected.iter().map(|p| p[c]).collect();
            check_residuals(name, &est, &exp, 5.0, 5e-4);
        }
    };
    check("path", film_f64(&render_path(&s, 8, 1, None)));
    let mut po = PhotonOptions::new(&s);
    po.photons = 2_000;
    po.run.passes = 2;
    let ph = photon::render(&s, &po, &mut hashbeam::integrator::progressive::NoSink).unwrap();
    check("photon", film_f64(&ph.film));
    let mut ro = ReverseOptions::new(&s);
    ro.light_paths = 2_000;
    ro.run.passes = 2;
    let rv = reverse::render(&s, &ro, &mut hashbeam::integrator::progressive::NoSink).unwrap();
    check("reverse", film_f64(&rv.film));
}

/// A Radiance `.hdr` map (written with the `image` crate's encoder) loads like the EXR
/// of the same pixels: every direction's radiance within the RGBE format's rounding (a
/// shared 8-bit exponent: under 1 % of the largest channel).
#[cfg(feature = "hdr")]
#[test]
fn radiance_hdr_map_matches_exr() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (w, h) = (16u32, 8u32);
    let px = sky(w, h, 5, 2, 50.0);
    let exr = write_map(dir, "sky.exr", w, h, &px);
    let hdr = dir.join("sky.hdr");
    let data: Vec<image::Rgb<f32>> = px.iter().map(|p| image::Rgb(p.to_array())).collect();
    let f = std::io::BufWriter::new(std::fs::File::create(&hdr).unwrap());
    image::codecs::hdr::HdrEncoder::new(f)
        .encode(&data, w as usize, h as usize)
        .unwrap();
    let load = |p: &Path| {
        let json = format!(
            r#"{{"camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0]}},
                "lights": [{{"type": "environment", "file": "{}"}}]}}"#,
            p.display()
        );
        Scene::from_json(&json, &dir.join("env.json")).unwrap_or_else(|e| panic!("{e}"))
    };
    let (a, b) = (load(&exr), load(&hdr));
    let (ea, eb) = (a.environment().unwrap().1, b.environment().unwrap().1);
    let mut rng = Rng::keyed(&[stream::TEST, 16, 5]);
    for _ in 0..2000 {
        let d = uniform_sphere(rng.uniform2());
        let (la, lb) = (ea.le(d), eb.le(d));
        let diff = la
            .to_array()
            .iter()
            .zip(lb.to_array())
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(diff <= 0.01 * la.max_channel(), "{la:?} vs {lb:?}");
    }
}

/// The error of a scene with one environment light `light` (JSON), reported as
/// `dir/env.json`.
fn env_error(dir: &Path, light: &str) -> String {
    let json = format!(
        r#"{{"camera": {{"position": [0, 0, 5], "look_at": [0, 0, 0]}},
            "lights": [{light}],
            "shapes": [{{"type": "sphere", "material": {{"type": "diffuse"}}}}]}}"#
    );
    match Scene::from_json(&json, &dir.join("env.json")) {
        Ok(_) => panic!("accepted a bad environment: {light}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(!msg.contains('\n'), "not one line: {msg}");
            assert!(msg.contains("env.json"), "no scene file: {msg}");
            msg
        }
    }
}

fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message lacks `{p}`: {msg}");
    }
}

/// Bad environment input: each error names the scene file, the field and, for images,
/// the image file, what was expected and what was found.
#[test]
fn environment_errors_name_file_and_field() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let missing = dir.join("missing.exr");
    let m = env_error(
        dir,
        &format!(
            r#"{{"type": "environment", "file": "{}"}}"#,
            missing.display()
        ),
    );
    assert_has(&m, &["lights[0].file", "missing.exr"]);
    let bad = dir.join("bad.exr");
    std::fs::write(&bad, b"not an exr file at all").unwrap();
    let m = env_error(
        dir,
        &format!(r#"{{"type": "environment", "file": "{}"}}"#, bad.display()),
    );
    assert_has(&m, &["lights[0].file", "bad.exr", "EXR"]);
    let bad_hdr = dir.join("bad.hdr");
    std::fs::write(&bad_hdr, b"#?RADIANCE\nnonsense").unwrap();
    let m = env_error(
        dir,
        &format!(
            r#"{{"type": "environment", "file": "{}"}}"#,
            bad_hdr.display()
        ),
    );
    assert_has(&m, &["lights[0].file", "bad.hdr", "Radiance HDR"]);
    let square = write_map(dir, "square.exr", 8, 8, &vec![Rgb::WHITE; 64]);
    let m = env_error(
        dir,
        &format!(
            r#"{{"type": "environment", "file": "{}"}}"#,
            square.display()
        ),
    );
    assert_has(&m, &["square.exr", "width is twice its height", "8 x 8"]);
    let mut px = vec![Rgb::WHITE; 32];
    px[11] = Rgb::new(1.0, -2.0, 1.0);
    let neg = write_map(dir, "negative.exr", 8, 4, &px);
    let m = env_error(
        dir,
        &format!(r#"{{"type": "environment", "file": "{}"}}"#, neg.display()),
    );
    assert_has(
        &m,
        &["negative.exr", "finite radiance >= 0", "-2", "(3, 1)"],
    );
    px[11] = Rgb::new(f32::NAN, 1.0, 1.0);
    let nan = write_map(dir, "nan.exr", 8, 4, &px);
    let m = env_error(
        dir,
        &format!(r#"{{"type": "environment", "file": "{}"}}"#, nan.display()),
    );
    assert_has(&m, &["nan.exr", "NaN"]);
    let m = env_error(dir, r#"{"type": "environment", "radiance": [1, -1, 1]}"#);
    assert_has(&m, &["lights[0].radiance", ">= 0", "[1, -1, 1]"]);
    let m = env_error(
        dir,
        r#"{"type": "environment", "radiance": 1, "scale": -2}"#,
    );
    assert_has(&m, &["lights[0].scale", ">= 0", "-2"]);
    let m = env_error(dir, r#"{"type": "environment"}"#);
    assert_has(&m, &["lights[0].radiance", "missing"]);
    let m = env_error(
        dir,
        &format!(
            r#"{{"type": "environment", "radiance": 1, "file": "{}"}}"#,
            square.display()
        ),
    );
    assert_has(&m, &["lights[0].file", "either `radiance` or `file`"]);
    let m = env_error(
        dir,
        &format!(
            r#"{{"type": "environment", "file": "{}", "transform": {{"scale": 2}}}}"#,
            neg.display()
        ),
    );
    assert_has(&m, &["lights[0].transform", "rotation only"]);
    let m = env_error(
        dir,
        r#"{"type": "environment", "radiance": 1, "medium": "fog"}"#,
    );
    assert_has(&m, &["lights[0].medium", "environment light"]);
    let txt = dir.join("sky.png");
    std::fs::write(&txt, b"x").unwrap();
    let m = env_error(
        dir,
        &format!(r#"{{"type": "environment", "file": "{}"}}"#, txt.display()),
    );
    assert_has(&m, &["sky.png", "`.exr`", "`.hdr`"]);
    let m = env_error(
        dir,
        r#"{"type": "environment", "radiance": 1}, {"type": "environment", "radiance": 2}"#,
    );
    assert_has(
        &m,
        &[
            "lights[1].type",
            "at most one environment light",
            "lights[0]",
        ],
    );
}
