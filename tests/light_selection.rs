//! Light selection for next-event estimation (`render.light_selection`, issue 14): the
//! spatial selector's importance is zero exactly where a light cannot contribute and
//! positive elsewhere (against brute geometric checks and the lights' own samplers), and
//! renders with `spatial` agree with renders with `power` within their combined standard
//! errors (the unbiasedness check), for the path tracer and the photon integrator.
//!
//! Statistics: each selection gives `K` independent batches (renders with keyed seeds,
//! or the photon integrator's passes); region means are compared with
//! `common::photon::compare` at `z = 5` combined standard errors and no bias allowance.

mod common;

use common::photon::{PassRegions, compare, film_f64, regions};
use common::scene;
use hashbeam::integrator::PathOptions;
use hashbeam::integrator::path::render;
use hashbeam::integrator::photon::{self, PhotonOptions};
use hashbeam::integrator::progressive::NoSink;
use hashbeam::light::{Light, LightContext, LightSelection, LightSelector};
use hashbeam::math::Vec3;
use hashbeam::sampling::Rng;
use hashbeam::scene::Scene;
use std::path::Path;

/// Floor and back wall in thin haze, lit by a narrow spot whose patch the camera sees
/// from outside its cone, a point light, a one-sided quad facing down (MIS with BSDF
/// sampling), a one-sided disk facing the wall, a two-sided quad, a one-sided sphere and
/// an emissive box (a mesh whose normals span the sphere).
const SPOT_SCENE: &str = r#"{
  "camera": {"position": [0, 1.6, 5.5], "look_at": [0, 0.6, 0], "fov": 50, "resolution": [24, 16],
             "medium": "haze"},
  "render": {"max_depth": 8},
  "media": [{"name": "haze", "type": "homogeneous", "sigma_a": 0.01, "sigma_s": 0.12,
             "phase": {"type": "hg", "g": 0.4}}],
  "medium": "haze",
  "materials": [{"name": "white", "type": "diffuse", "albedo": 0.7}],
  "shapes": [
    {"name": "floor", "type": "quad", "corner": [-4, 0, -2], "edge_u": [0, 0, 8], "edge_v": [8, 0, 0], "material": "white"},
    {"name": "wall", "type": "quad", "corner": [-4, 0, -2], "edge_u": [8, 0, 0], "edge_v": [0, 4, 0], "material": "white"},
    {"name": "panel", "type": "quad", "corner": [1.5, 2.5, -1.0], "edge_u": [1, 0, 0], "edge_v": [0, 0, 0.6],
     "emission": [2, 1.8, 1.5]},
    {"name": "wall lamp", "type": "disk", "center": [-3, 1.5, -1.9], "normal": [0, 0, 1], "radius": 0.15,
     "emission": [6, 5, 4]},
    {"name": "sign", "type": "quad", "corner": [3.8, 0.4, -1.5], "edge_u": [0, 0.6, 0], "edge_v": [0, 0, 0.8],
     "emission": [0.3, 0.6, 1.0], "two_sided": true},
    {"name": "bulb", "type": "sphere", "center": [-1.5, 2.2, 0.5], "radius": 0.08, "emission": [8, 7, 5]},
    {"name": "cube", "type": "box", "min": [2.4, 0, 0.8], "max": [2.7, 0.3, 1.1], "emission": [1, 0.4, 0.2]}
  ],
  "lights": [
    {"name": "sun", "type": "spot", "position": [-6, 12, 4], "look_at": [-0.5, 0, 0],
     "intensity": [4000, 3800, 3500], "cone_angle": 3, "falloff_start": 2.5},
    {"name": "lamp", "type": "point", "position": [2, 1.2, 1.5], "intensity": [0.8, 0.7, 0.6]}
  ]
}"#;

/// `scene` with its selector rebuilt for `mode`.
fn with_selection(mut s: Scene, mode: LightSelection) -> Scene {
    s.light_selector = LightSelector::new(&s.lights, s.geometry.shapes(), mode);
    s
}

/// `scenes/room.json` at `w x h` pixels.
fn room(w: u32, h: u32) -> Scene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/room.json");
    let mut s = Scene::load(&path).unwrap();
    s.camera = s.camera.clone().with_resolution(w, h);
    s
}

/// Path-tracer batches: region means of `k` renders of `spp` samples, seeds `seed + i`.
fn path_batches(s: &Scene, k: u32, spp: u32, block: u32, seed: u64) -> Vec<Vec<[f64; 3]>> {
    (0..k)
        .map(|i| {
            let mut opts = PathOptions::new(s, spp);
            opts.run.seed = seed + i as u64;
            let (film, st) = render(s, &opts, &mut NoSink).unwrap();
            assert_eq!(st.rejected, 0);
            regions(&film_f64(&film), s.camera.width, s.camera.height, block)
        })
        .collect()
}

/// The whole-image mean's relative standard error over the batches (the region means
/// averaged with equal weights: the regions tile the image).
fn image_rel_se(b: &[Vec<[f64; 3]>]) -> f64 {
    let m: Vec<f64> = b
        .iter()
        .map(|r| r.iter().flatten().sum::<f64>() / (3 * r.len()) as f64)
        .collect();
    let (mean, se) = common::photon::mean_se(&m);
    se / mean
}

/// Whether light `light` can send anything to `ctx`, by brute force: the light's own
/// sampler from 256 stratified numbers (a delta light's one direction), a sample
/// counting when its radiance is not black, its pdf positive and, on a surface, its
/// direction off the tangent plane; `false` can only miss an area light's region of
/// measure below 1/256 of its area, so it is used for "positive where it contributes".
fn contributes(s: &Scene, light: &Light, ctx: &LightContext) -> bool {
    let shapes = s.geometry.shapes();
    (0..256).any(|k| {
        let u = hashbeam::math::Vec2::new(
            ((k % 16) as f32 + 0.5) / 16.0,
            ((k / 16) as f32 + 0.5) / 16.0,
        );
        light.sample_li(shapes, ctx.p, u).is_some_and(|ls| {
            !ls.li.is_black() && ls.pdf > 0.0 && ctx.n.is_none_or(|n| n.dot(ls.wi) != 0.0)
        })
    })
}

/// The selector's zeros are the lights' zeros: at random points of the spot scene (half
/// on surfaces with a random normal), every light whose own sampler finds light there
/// (brute force, [`contributes`]) has positive importance, and every light with zero
/// importance sends nothing from any of 4096 stratified samples (so next-event
/// estimation loses nothing). The exact geometric zeros are checked apart, away from
/// their boundaries by a 1e-3 margin: outside the spot's cone (the angle from its axis,
/// in f64) the spot's importance is 0 and inside it positive; behind the one-sided panel
/// and wall lamp (the signed distance to their plane) theirs is 0, in front positive.
/// Each category must occur often enough (counts asserted) that the test can fail.
#[test]
fn zero_exactly_where_a_light_cannot_contribute() {
    let s = scene(SPOT_SCENE);
    let sel = LightSelector::new(&s.lights, s.geometry.shapes(), LightSelection::Spatial);
    let find = |name: &str| {
        s.shapes
            .iter()
            .position(|i| i.name == name)
            .and_then(|k| s.shapes[k].light)
            .unwrap() as usize
    };
    let (panel, wall_lamp) = (find("panel"), find("wall lamp"));
    let spot = 0usize; // the `lights` entries come first
    let mut rng = Rng::keyed(&[41]);
    let (mut spot_in, mut spot_out, mut behind, mut front, mut zeros) = (0, 0, 0, 0, 0);
    for j in 0..4000 {
        // a quarter in a 2 m cube around the spot's aim point (its patch: 0.75 m radius)
        let u = rng.uniform2();
        let p = if j % 4 == 0 {
            Vec3::new(-1.5 + 2.0 * u.x, 2.0 * u.y, -1.0 + 2.0 * rng.uniform())
        } else {
            Vec3::new(8.0 * u.x - 4.0, 4.0 * u.y, 8.0 * rng.uniform() - 3.0)
        };
        let n = (rng.uniform() < 0.5).then(|| {
            let w = hashbeam::sampling::uniform_sphere(rng.uniform2());
            w.normalize()
        });
        let ctx = LightContext {
            p,
            n,
            skip_positional: false,
        };
        for (i, light) in s.lights.iter().enumerate() {
            let imp = sel.importance(&ctx, i);
            if contributes(&s, light, &ctx) {
                assert!(
                    imp > 0.0,
                    "light {i} contributes at {ctx:?} but has importance 0"
                );
            }
            if imp == 0.0 {
                zeros += 1;
                let shapes = s.geometry.shapes();
                for k in 0..4096 {
                    let u = hashbeam::math::Vec2::new(
                        ((k % 64) as f32 + 0.5) / 64.0,
                        ((k / 64) as f32 + 0.5) / 64.0,
                    );
                    if let Some(ls) = light.sample_li(shapes, p, u) {
                        let cos = n.map_or(1.0, |n| n.dot(ls.wi).abs());
                        assert!(
                            ls.li.is_black() || cos == 0.0,
                            "light {i} has importance 0 at {ctx:?} but sends {:?}",
                            ls.li
                        );
                    }
                }
            }
        }
        // the spot's cone, in f64
        if let Light::Spot {
            position,
            frame,
            cos_total,
            ..
        } = &s.lights[spot]
        {
            let d = p - *position;
            let (dx, dy, dz) = (d.x as f64, d.y as f64, d.z as f64);
            let len = (dx * dx + dy * dy + dz * dz).sqrt();
            let a = frame.n;
            let cos = (dx * a.x as f64 + dy * a.y as f64 + dz * a.z as f64) / len;
            let cos_on_n = n.map_or(1.0, |n| {
                ((dx * n.x as f64 + dy * n.y as f64 + dz * n.z as f64) / len).abs()
            });
            let imp = sel.importance(&ctx, spot);
            if cos < *cos_total as f64 - 1e-3 {
                assert_eq!(imp, 0.0, "spot outside its cone at {p:?}");
                spot_out += 1;
            } else if cos > *cos_total as f64 + 1e-3 && cos_on_n > 1e-3 {
                assert!(imp > 0.0, "spot inside its cone at {p:?}");
                spot_in += 1;
            }
        } else {
            panic!("light 0 is the spot");
        }
        // behind or in front of the one-sided flat emitters
        for (li, c, nl) in [
            (panel, Vec3::new(1.5, 2.5, -1.0), -Vec3::Y),
            (wall_lamp, Vec3::new(-3.0, 1.5, -1.9), Vec3::Z),
        ] {
            let side = (p - c).dot(nl);
            let imp = sel.importance(&ctx, li);
            if side < -1e-3 {
                assert_eq!(imp, 0.0, "light {li} behind at {p:?}");
                behind += 1;
            } else if side > 1e-3 {
                assert!(imp > 0.0, "light {li} in front at {p:?}");
                front += 1;
            }
        }
    }
    eprintln!(
        "spot inside {spot_in}, outside {spot_out}; behind {behind}, in front {front}; zero importances {zeros}"
    );
    assert!(spot_in >= 50 && spot_out >= 1000 && behind >= 1000 && front >= 1000);
}

/// Renders of the spot scene with the path tracer (max depth 8): `spatial` and `power`
/// agree region by region (4 x 4 px regions, 16 batches of 128 spp each, seeds apart),
/// within 5 combined standard errors. Power: the whole image's combined relative
/// standard error must stay below 3 %, so that a bias of 15 % of the image mean (a lost
/// light or a wrong MIS weight on one) would exceed 5 of them. (The batch means are
/// heavy-tailed, small bright emitters found by BSDF sampling: the estimated standard
/// errors vary by 2x between seeds.)
#[test]
fn spot_scene_spatial_matches_power() {
    let s = scene(SPOT_SCENE);
    let power = path_batches(&with_selection(s, LightSelection::Power), 16, 128, 4, 100);
    let s = scene(SPOT_SCENE);
    let spatial = path_batches(&with_selection(s, LightSelection::Spatial), 16, 128, 4, 200);
    let (se_p, se_s) = (image_rel_se(&power), image_rel_se(&spatial));
    eprintln!("spot scene: whole-image relative se: power {se_p:.4}, spatial {se_s:.4}");
    compare("spot scene", "spatial", &power, &spatial, 5.0, 0.0);
    assert!((se_p * se_p + se_s * se_s).sqrt() < 0.03);
}

/// `scenes/room.json` at 36 x 24 with the path tracer (the scene's max depth 32):
/// `spatial` and `power` agree region by region (12 x 12 px regions, 12 batches of 48
/// spp, seeds apart) within 5 combined standard errors.
#[test]
fn room_path_spatial_matches_power() {
    let power = path_batches(
        &with_selection(room(36, 24), LightSelection::Power),
        12,
        48,
        12,
        300,
    );
    let spatial = path_batches(
        &with_selection(room(36, 24), LightSelection::Spatial),
        12,
        48,
        12,
        400,
    );
    let (se_p, se_s) = (image_rel_se(&power), image_rel_se(&spatial));
    eprintln!("room path: whole-image relative se: power {se_p:.4}, spatial {se_s:.4}");
    compare("room path", "spatial", &power, &spatial, 5.0, 0.0);
    assert!(se_p < 0.05 && se_s < 0.05);
}

/// `scenes/room.json` at 36 x 24 with the photon integrator (its `render` block's k and
/// r_max, 16 passes of 20 000 photons and 2 spp): the passes are the batches, and both
/// selections trace the same photons (photon emission keeps selection by power; same
/// seed), so the two differ only in their direct light, and the combined standard
/// error (5 of them per region) over-covers their difference.
#[test]
fn room_photon_spatial_matches_power() {
    let batches = |mode| {
        let s = with_selection(room(36, 24), mode);
        let mut opts = PhotonOptions::new(&s);
        opts.photons = 20_000;
        opts.run.passes = 16;
        opts.pass_spp = 2;
        opts.run.seed = 9;
        let mut passes = PassRegions::new(36, 24, 12);
        let mut on_pass = |r: &photon::PassReport| {
            passes.push(r.film, r.pass);
            Ok(())
        };
        let res = photon::render(&s, &opts, &mut on_pass).unwrap();
        assert_eq!(res.stats.rejected, 0);
        passes.out
    };
    let power = batches(LightSelection::Power);
    let spatial = batches(LightSelection::Spatial);
    eprintln!(
        "room photon: whole-image relative se: power {:.4}, spatial {:.4}",
        image_rel_se(&power),
        image_rel_se(&spatial)
    );
    compare("room photon", "spatial", &power, &spatial, 5.0, 0.0);
}

/// Spatial selection keeps images independent of the thread count: the spot scene at 1
/// and 3 threads, bit for bit.
#[test]
fn spatial_selection_is_thread_independent() {
    let s = with_selection(scene(SPOT_SCENE), LightSelection::Spatial);
    let a = common::render_path(&s, 8, 7, Some(1));
    let b = common::render_path(&s, 8, 7, Some(3));
    assert!(
        a.sums() == b.sums(),
        "images differ between 1 and 3 threads"
    );
}
