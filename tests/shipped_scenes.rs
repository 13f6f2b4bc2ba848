//! The shipped scenes (scenes/*.json, documented in scenes/README.md): each loads,
//! renders a small image with finite, non-black pixels and no rejected samples, the
//! same bit for bit on 1 and 2 threads, with the path tracer and (the five that ask for
//! it in their `render` block, each leaving its per-pass counts to the automatic
//! balance) with the photon integrator and the block's settings;
//! the light guide's mesh is closed and its grooves reflect totally (the physics the
//! scene is built on).

mod common;

use common::render_path;
use hashbeam::geometry::Shape;
use hashbeam::integrator::photon::balance::Auto;
use hashbeam::integrator::photon::{self, PhotonOptions, RadiusMode, SingleScatter};
use hashbeam::integrator::progressive::NoSink;
use hashbeam::material::Material;
use hashbeam::scene::{Integrator, Scene, SingleScatterName};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

const SCENES: [&str; 6] = [
    "fire.json",
    "cornell.json",
    "cornell_fog.json",
    "room.json",
    "light_guide.json",
    "smoke.json",
];

fn path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenes")
        .join(name)
}

#[test]
fn every_scene_file_is_listed() {
    let mut found: Vec<String> =
        std::fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".json"))
            .collect();
    found.sort();
    let mut listed = SCENES.map(String::from).to_vec();
    listed.sort();
    assert_eq!(found, listed);
}

#[test]
fn shipped_scenes_render_small_and_thread_independent() {
    for name in SCENES {
        let mut s = Scene::load(&path(name)).unwrap_or_else(|e| panic!("{e}"));
        assert!(!s.lights.is_empty(), "{name}");
        s.camera = s.camera.clone().with_resolution(24, 16);
        // render_path asserts no rejected (non-finite) samples
        let a = render_path(&s, 2, 5, Some(1));
        let b = render_path(&s, 2, 5, Some(2));
        let (ia, ib) = (a.image(), b.image());
        assert!(
            ia.iter()
                .zip(&ib)
                .all(|(x, y)| x.to_array().map(f32::to_bits) == y.to_array().map(f32::to_bits)),
            "{name}: 1 and 2 threads differ"
        );
        let lit = ia.iter().filter(|p| p.max_channel() > 0.0).count();
        assert!(
            lit > ia.len() / 4,
            "{name}: only {lit} of {} pixels lit",
            ia.len()
        );
    }
}

/// The photon integrator on the scene's own settings (as `hashbeam render` applies
/// them), with fewer photons and one pass so the test stays small.
fn render_photon(s: &Scene, threads: usize) -> Vec<hashbeam::spectrum::Rgb> {
    let set = &s.settings;
    let mut o = PhotonOptions::from_scene(s);
    // every shipped photon scene but fire leaves both per-pass counts to the automatic
    // balance (the defaults a user gets, issue 14): `hashbeam render` resolves it. fire
    // sets its own: there the balance's split took twice the CPU time for the same noise
    // (its photons, traced through the emissive grid, cost more than the balance's
    // weights say; README, "Scenes")
    let fire = s.file.ends_with("fire.json");
    assert_eq!(
        set.photons.is_none() && set.pass_spp.is_none(),
        !fire,
        "{:?}: a shipped scene other than fire sets its photons or pass_spp, or fire does not",
        s.file
    );
    assert_eq!(
        o.auto,
        Auto {
            photons: !fire,
            pass_spp: !fire
        }
    );
    o.auto = Auto::default();
    // the scene's block reaches the options
    if let Some(n) = set.photons {
        assert_eq!(o.photons, n);
    }
    if let Some(n) = set.passes {
        assert_eq!(o.run.passes, n);
    }
    assert_eq!(o.pass_spp, set.pass_spp.unwrap_or(1));
    if let Some(fg) = set.final_gather {
        assert_eq!(o.final_gather, fg);
    }
    if let Some(m) = set.single_scatter {
        let want = match m {
            SingleScatterName::Photons => SingleScatter::Photons,
            SingleScatterName::Nee => SingleScatter::Nee,
        };
        assert_eq!(o.single_scatter, want);
    }
    if let RadiusMode::Density { k, r_max } = o.radius {
        if let Some(want) = set.k {
            assert_eq!(k, want as usize);
        }
        if let Some(want) = set.r_max {
            assert_eq!(r_max, want);
        }
    } else {
        panic!("density radii expected");
    }
    o.photons = 20_000;
    o.run.passes = 1;
    o.run.threads = Some(threads);
    o.validate().unwrap();
    let out = photon::render(s, &o, &mut NoSink).unwrap();
    assert_eq!(out.stats.rejected, 0);
    out.film.image()
}

#[test]
fn shipped_photon_scenes_render_small_and_thread_independent() {
    for name in SCENES {
        let mut s = Scene::load(&path(name)).unwrap_or_else(|e| panic!("{e}"));
        if name == "cornell.json" {
            assert_eq!(s.settings.integrator, Integrator::Path);
            continue;
        }
        assert_eq!(s.settings.integrator, Integrator::Photon, "{name}");
        s.camera = s.camera.clone().with_resolution(24, 16);
        let (a, b) = (render_photon(&s, 1), render_photon(&s, 2));
        assert!(
            a.iter()
                .zip(&b)
                .all(|(x, y)| x.to_array().map(f32::to_bits) == y.to_array().map(f32::to_bits)),
            "{name}: 1 and 2 threads differ"
        );
        assert!(a.iter().all(|p| p.is_finite()), "{name}");
        let lit = a.iter().filter(|p| p.max_channel() > 0.0).count();
        assert!(
            lit > a.len() / 4,
            "{name}: only {lit} of {} pixels lit",
            a.len()
        );
    }
}

/// The light guide bar is closed (every edge shared by exactly two triangles, wound
/// consistently, so rays inside never leak through cracks), acrylic (IOR 1.49) with
/// vacuum inside, and light running along the bar meets every groove facet beyond the
/// critical angle, so the grooves extract it by total internal reflection.
#[test]
fn light_guide_is_closed_and_its_grooves_reflect_totally() {
    let s = Scene::load(&path("light_guide.json")).unwrap();
    let i = s
        .shapes
        .iter()
        .position(|info| info.name == "light guide")
        .unwrap();
    let Shape::Mesh(mesh) = &s.geometry.shapes()[i] else {
        panic!("the light guide is not a mesh");
    };
    let Material::Dielectric { ior, .. } = s.materials[s.shapes[i].material as usize] else {
        panic!("the light guide is not a dielectric");
    };
    assert_eq!(ior, 1.49);
    let iface = s.shapes[i].media.unwrap();
    assert_eq!(
        iface.interior, None,
        "light travels in vacuum inside the acrylic"
    );
    assert_eq!(iface.exterior, s.global_medium);
    // closedness by position (the loader may split vertices)
    let key = |v: hashbeam::math::Vec3| v.to_array().map(f32::to_bits);
    let mut ids = HashMap::new();
    let id: Vec<usize> = mesh
        .positions
        .iter()
        .map(|p| {
            let n = ids.len();
            *ids.entry(key(*p)).or_insert(n)
        })
        .collect();
    let mut edges: HashMap<(usize, usize), u32> = HashMap::new();
    for t in &mesh.indices {
        for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            *edges.entry((id[a as usize], id[b as usize])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &edges {
        assert_eq!(n, 1, "edge {a}-{b} used {n} times in one direction");
        assert_eq!(edges.get(&(b, a)), Some(&1), "edge {a}-{b} is open");
    }
    // groove facets: normals with both x and y components; light along +-x hits them
    // at incidence acos(|n_x|), which must exceed asin(1 / 1.49) = 42.2 degrees
    let critical = (1.0f32 / ior).asin();
    let mut grooves = 0;
    for t in 0..mesh.triangle_count() as u32 {
        let [a, b, c] = mesh.vertices(t);
        let n = (b - a).cross(c - a).normalize();
        if n.x.abs() > 1e-3 && n.y.abs() > 1e-3 {
            grooves += 1;
            assert!(n.y < 0.0, "groove facets face down (into the notch)");
            assert!(
                n.x.abs().acos() > critical,
                "facet {t} does not reflect totally"
            );
        }
    }
    assert_eq!(grooves, 40, "ten grooves, two facets of two triangles each");
}
