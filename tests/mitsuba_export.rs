//! Mitsuba 3 XML export (issue 14): every shipped scene that Mitsuba can render the same
//! way is exported, imported back with hashbeam's own importer, and the two built scenes
//! are compared (camera, shapes, materials, lights, media) to f32 rounding; the scenes
//! that cannot be expressed are refused naming the field, and `lenient` exports them
//! with one warning per refusal. Mitsuba itself never runs here (the render comparison
//! of an exported scene is scripts/mitsuba/compare.sh). See tests/README.md.

use hashbeam::camera::Projection;
use hashbeam::geometry::Shape;
use hashbeam::light::Light;
use hashbeam::material::Material;
use hashbeam::math::Vec3;
use hashbeam::medium::{Medium, Phase};
use hashbeam::scene::Scene;
use hashbeam::scene::mitsuba::export_mitsuba;
use hashbeam::spectrum::Rgb;
use std::path::{Path, PathBuf};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Relative tolerance of a value that went through a few f32 products (a transform
/// composed, `albedo * sigma_t`): 16 ulp.
const REL: f32 = 16.0 * f32::EPSILON;

fn close(a: f32, b: f32, scale: f32, what: &str) {
    let tol = REL * scale.max(a.abs()).max(b.abs()).max(1e-30);
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tolerance {tol})");
}

fn close_v(a: Vec3, b: Vec3, scale: f32, what: &str) {
    for i in 0..3 {
        close(a[i], b[i], scale, what);
    }
}

fn close_rgb(a: Rgb, b: Rgb, what: &str) {
    for (x, y) in [(a.r, b.r), (a.g, b.g), (a.b, b.b)] {
        close(x, y, 0.0, what);
    }
}

fn material_eq(a: &Material, b: &Material, what: &str) {
    match (a, b) {
        (Material::Diffuse { albedo: x }, Material::Diffuse { albedo: y }) => {
            close_rgb(*x, *y, what)
        }
        (Material::Mirror { reflectance: x }, Material::Mirror { reflectance: y }) => {
            close_rgb(*x, *y, what)
        }
        (Material::Dielectric { ior: i, tint: t }, Material::Dielectric { ior: j, tint: u }) => {
            close(*i, *j, 0.0, what);
            close_rgb(*t, *u, what);
        }
        (Material::Null, Material::Null) => {}
        _ => panic!("{what}: {a:?} vs {b:?}"),
    }
}

/// A fixed-seed point sequence in a box (a 64-bit LCG).
fn points(lo: Vec3, hi: Vec3, n: usize) -> Vec<Vec3> {
    let mut s: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut u = || {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| lo + (hi - lo) * Vec3::new(u(), u(), u()))
        .collect()
}

/// Media compared through their coefficients at fixed points (a grid: points over its
/// bounds, so that the `.vol` written beside the XML is compared voxel by voxel through
/// the trilinear lookups of both readers) and their phase functions.
fn medium_eq(a: &Medium, b: &Medium, what: &str) {
    match (a.phase(), b.phase()) {
        (Phase::Isotropic, Phase::Isotropic) => {}
        (Phase::HenyeyGreenstein { g }, Phase::HenyeyGreenstein { g: h }) => close(g, h, 0.0, what),
        (x, y) => panic!("{what}: phase {x:?} vs {y:?}"),
    }
    assert_eq!(a.density().is_some(), b.density().is_some(), "{what}: kind");
    let (lo, hi) = match a.bounds() {
        Some(bb) => {
            // a little beyond the grid too: both are 0 there
            let pad = bb.extent() * 0.02;
            (bb.min - pad, bb.max + pad)
        }
        None => (Vec3::splat(-1.0), Vec3::splat(1.0)),
    };
    let mut largest = 0.0f32;
    for p in points(lo, hi, 4000) {
        let (x, y) = (a.sigma_t(p), b.sigma_t(p));
        largest = largest.max(x.max_channel());
        let scale = a.sigma_t(p).max_channel().max(1e-6);
        for (u, v) in [(x.r, y.r), (x.g, y.g), (x.b, y.b)] {
            // trilinear weights computed from differently rounded positions: 1e-4 of
            // the coefficient's scale
            assert!(
                (u - v).abs() <= 1e-4 * scale.max(largest),
                "{what}: sigma_t at {p}: {u} vs {v}"
            );
        }
        let (s, t) = (a.sigma_s(p), b.sigma_s(p));
        assert!(
            (s.r - t.r).abs() <= 1e-4 * scale.max(largest),
            "{what}: sigma_s at {p}: {} vs {}",
            s.r,
            t.r
        );
    }
    assert!(largest > 0.0, "{what}: the comparison saw no medium");
}

fn medium_of(s: &Scene, i: Option<u32>) -> Option<&Medium> {
    i.map(|i| &s.media[i as usize])
}

fn media_eq(a: Option<&Medium>, b: Option<&Medium>, what: &str) {
    match (a, b) {
        (None, None) => {}
        (Some(x), Some(y)) => medium_eq(x, y, what),
        _ => panic!("{what}: one side has a medium, the other not"),
    }
}

/// The two built scenes agree: camera, every shape (geometry, material, emission,
/// media), every light, to f32 rounding.
fn scenes_agree(a: &Scene, b: &Scene, name: &str) {
    let size = a.bounds().extent().max_element();
    // camera
    let (ca, cb) = (&a.camera, &b.camera);
    assert_eq!(
        (ca.width, ca.height),
        (cb.width, cb.height),
        "{name}: resolution"
    );
    close_v(
        ca.position,
        cb.position,
        size,
        &format!("{name}: camera position"),
    );
    for i in 0..3 {
        close_v(
            ca.rotation.col(i),
            cb.rotation.col(i),
            1.0,
            &format!("{name}: camera frame"),
        );
    }
    match (ca.projection, cb.projection) {
        (Projection::Perspective, Projection::Perspective) => {
            close(ca.fov_y, cb.fov_y, 0.0, &format!("{name}: fov"))
        }
        (Projection::Orthographic { width: x }, Projection::Orthographic { width: y }) => {
            close(x, y, 0.0, &format!("{name}: view width"))
        }
        (x, y) => panic!("{name}: projection {x:?} vs {y:?}"),
    }
    assert_eq!(ca.filter, cb.filter, "{name}: pixel filter");
    media_eq(
        medium_of(a, ca.medium),
        medium_of(b, cb.medium),
        &format!("{name}: camera medium"),
    );
    assert_eq!(
        a.settings.max_depth, b.settings.max_depth,
        "{name}: max_depth"
    );
    assert_eq!(a.settings.spp, b.settings.spp, "{name}: spp");
    // shapes
    let (ga, gb) = (a.geometry.shapes(), b.geometry.shapes());
    assert_eq!(ga.len(), gb.len(), "{name}: shape count");
    for i in 0..ga.len() {
        let what = format!("{name}: shape {i} ({})", a.shapes[i].name);
        match (&ga[i], &gb[i]) {
            (Shape::Mesh(x), Shape::Mesh(y)) => {
                assert_eq!(x.triangle_count(), y.triangle_count(), "{what}: triangles");
                assert_eq!(x.has_normals(), y.has_normals(), "{what}: vertex normals");
                for t in 0..x.triangle_count() as u32 {
                    let (p, q) = (x.vertices(t), y.vertices(t));
                    for k in 0..3 {
                        close_v(p[k], q[k], size, &format!("{what}: triangle {t}"));
                    }
                }
            }
            (Shape::Sphere(x), Shape::Sphere(y)) => {
                close_v(x.center, y.center, size, &what);
                close(x.radius, y.radius, 0.0, &what);
            }
            (Shape::Disk(x), Shape::Disk(y)) => {
                close_v(x.center, y.center, size, &what);
                close_v(x.normal, y.normal, 1.0, &what);
                close(x.radius, y.radius, 0.0, &what);
            }
            (x, y) => panic!("{what}: {x:?} vs {y:?}"),
        }
        let (sa, sb) = (&a.shapes[i], &b.shapes[i]);
        material_eq(
            &a.materials[sa.material as usize],
            &b.materials[sb.material as usize],
            &what,
        );
        match (sa.light, sb.light) {
            (None, None) => {}
            (Some(x), Some(y)) => match (&a.lights[x as usize], &b.lights[y as usize]) {
                (
                    Light::Area {
                        radiance: r,
                        two_sided: t,
                        ..
                    },
                    Light::Area {
                        radiance: s,
                        two_sided: u,
                        ..
                    },
                ) => {
                    close_rgb(*r, *s, &what);
                    assert_eq!(t, u, "{what}: two_sided");
                }
                _ => panic!("{what}: emission"),
            },
            _ => panic!("{what}: one emits, the other not"),
        }
        match (sa.media, sb.media) {
            (None, None) => {}
            (Some(x), Some(y)) => {
                media_eq(medium_of(a, x.interior), medium_of(b, y.interior), &what);
                media_eq(medium_of(a, x.exterior), medium_of(b, y.exterior), &what);
            }
            _ => panic!("{what}: one changes the medium, the other not"),
        }
    }
    // lights (the area lights were compared with their shapes)
    assert_eq!(a.lights.len(), b.lights.len(), "{name}: light count");
    for (i, (x, y)) in a.lights.iter().zip(&b.lights).enumerate() {
        let what = format!("{name}: light {i}");
        match (x, y) {
            (
                Light::Point {
                    position: p,
                    intensity: e,
                },
                Light::Point {
                    position: q,
                    intensity: f,
                },
            ) => {
                close_v(*p, *q, size, &what);
                close_rgb(*e, *f, &what);
            }
            (
                Light::Spot {
                    position: p,
                    frame: fa,
                    intensity: e,
                    cos_total: c,
                    cos_falloff_start: s,
                },
                Light::Spot {
                    position: q,
                    frame: fb,
                    intensity: f,
                    cos_total: d,
                    cos_falloff_start: t,
                },
            ) => {
                close_v(*p, *q, size, &what);
                close_v(fa.n, fb.n, 1.0, &what);
                close_rgb(*e, *f, &what);
                // through acos and back: 2 ulp of the angle
                assert!(
                    (c - d).abs() <= 1e-6 && (s - t).abs() <= 1e-6,
                    "{what}: cone"
                );
            }
            (
                Light::Directional {
                    direction: p,
                    irradiance: e,
                    ..
                },
                Light::Directional {
                    direction: q,
                    irradiance: f,
                    ..
                },
            ) => {
                close_v(*p, *q, 1.0, &what);
                close_rgb(*e, *f, &what);
            }
            (Light::Environment(p), Light::Environment(q)) => {
                for d in points(Vec3::splat(-1.0), Vec3::ONE, 64) {
                    let d = d.normalize_or(Vec3::Y);
                    close_rgb(p.le(d), q.le(d), &what);
                }
            }
            (Light::Area { .. }, Light::Area { .. }) => {}
            _ => panic!("{what}: {x:?} vs {y:?}"),
        }
    }
}

fn out_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hashbeam-export-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn round_trip(json: &Path, lenient: bool, dir: &Path) -> Vec<String> {
    let stem = json.file_stem().unwrap().to_string_lossy().into_owned();
    let xml = dir.join(format!("{stem}.xml"));
    let done = export_mitsuba(json, &xml, lenient).unwrap_or_else(|e| panic!("{stem}: {e}"));
    let a = Scene::load(json).unwrap();
    let b = Scene::load(&xml).unwrap_or_else(|e| panic!("{stem}: re-import: {e}"));
    scenes_agree(&a, &b, &stem);
    done.notes
}

/// The shipped scenes Mitsuba can render the same way: exported, imported back, equal.
#[test]
fn shipped_scenes_round_trip() {
    let dir = out_dir("shipped");
    for s in ["cornell", "cornell_fog"] {
        let notes = round_trip(&repo(&format!("scenes/{s}.json")), false, &dir);
        assert!(
            notes.iter().all(|n| !n.contains("warning")),
            "{s}: {notes:?}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The shipped scenes that are refused in strict mode, each naming its first field;
/// with `lenient` they export with one warning per refusal, and the rest of the scene
/// (grid medium through its `.vol`, meshes by path, disks, spheres, boxes, spots with
/// their angles) still round-trips exactly.
#[test]
fn refused_scenes_name_the_field_and_lenient_round_trips() {
    let dir = out_dir("refused");
    let cases = [
        ("smoke", "lights[0].falloff_start", 1),
        ("room", "lights[0].falloff_start", 4),
        ("fire", "media[0].emission_grid", 0),
        ("light_guide", "`medium`", 0),
    ];
    for (s, field, warnings) in cases {
        let json = repo(&format!("scenes/{s}.json"));
        let e = export_mitsuba(&json, &dir.join(format!("{s}.xml")), false)
            .err()
            .unwrap_or_else(|| panic!("{s}: exported in strict mode"))
            .to_string();
        assert!(
            e.contains(&format!("{s}.json")) && e.contains(field),
            "{s}: {e}"
        );
        if warnings > 0 {
            let notes = round_trip(&json, true, &dir);
            let n = notes.iter().filter(|n| n.starts_with("warning")).count();
            assert_eq!(n, warnings, "{s}: {notes:?}");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Hand-written scenes for the elements the shipped ones lack: an orthographic camera
/// with a tent filter, a mirror, a tinted dielectric, a point and a directional light,
/// a constant environment, a flipped quad, a disk, an isotropic medium, a camera medium.
#[test]
fn other_elements_round_trip() {
    let dir = out_dir("elements");
    let json = dir.join("elements.json");
    std::fs::write(
        &json,
        r#"{
  "camera": { "type": "orthographic", "width": 3, "position": [0.5, 1, 4], "look_at": [0, 0.8, 0],
              "resolution": [40, 30], "filter": { "type": "tent", "radius": 1.5 }, "medium": "air" },
  "render": { "spp": 8, "max_depth": 5 },
  "media": [ { "name": "air", "type": "homogeneous", "sigma_a": [0.01, 0.02, 0.03], "sigma_s": 0.05 } ],
  "materials": [ { "name": "m", "type": "mirror", "reflectance": [0.9, 0.8, 0.7] },
                 { "name": "g", "type": "dielectric", "ior": 1.33, "tint": [0.9, 1, 0.8] } ],
  "shapes": [
    { "type": "quad", "corner": [-1, 0, -1], "edge_u": [2, 0, 0], "edge_v": [0, 0, 2], "material": "m",
      "flip_normals": true, "transform": { "rotate": [10, 20, 30], "scale": [1, 2, 0.5] } },
    { "type": "disk", "center": [0, 1, 0], "normal": [0.3, 1, 0.2], "radius": 0.4, "material": "g",
      "transform": { "rotate": [0, 45, 0], "scale": 2 } },
    { "type": "box", "min": [-0.2, 0, -0.2], "max": [0.2, 0.5, 0.3], "material": "g", "flip_normals": true }
  ],
  "lights": [
    { "type": "point", "position": [0, 2, 1], "intensity": [3, 2, 1] },
    { "type": "directional", "direction": [0.2, -1, 0.1], "irradiance": 0.7 },
    { "type": "environment", "radiance": [0.1, 0.2, 0.3] },
    { "type": "spot", "position": [1, 2, 1], "look_at": [0, 0, 0], "intensity": 5, "cone_angle": 25, "falloff_start": 25 }
  ]
}"#,
    )
    .unwrap();
    let notes = round_trip(&json, false, &dir);
    assert!(notes.is_empty(), "{notes:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Each refusal names the scene file and the field; `lenient` turns it into a warning.
#[test]
fn refusals_name_the_field() {
    let dir = out_dir("refusals");
    let base = |extra_shape: &str, lights: &str, camera: &str| {
        format!(
            r#"{{ "camera": {{ "position": [0, 0, 3], "look_at": [0, 0, 0] {camera} }},
  "materials": [ {{ "name": "w", "type": "diffuse", "albedo": 0.5 }} ],
  "shapes": [ {{ "type": "sphere", "radius": 0.5, "material": "w" }} {extra_shape} ],
  "lights": [ {lights} ] }}"#
        )
    };
    let cases = [
        (
            base(
                r#", { "type": "quad", "corner": [0,0,0], "edge_u": [1,0,0], "edge_v": [0,1,0], "emission": 1, "two_sided": true, "material": "w" }"#,
                "",
                "",
            ),
            "shapes[1].two_sided",
        ),
        (
            base(
                "",
                r#"{ "type": "spot", "position": [0, 2, 0], "look_at": [0, 0, 0], "cone_angle": 30, "falloff_start": 20, "intensity": 1 }"#,
                "",
            ),
            "lights[0].falloff_start",
        ),
        (
            base("", r#"{ "type": "environment", "file": "sky.exr" }"#, ""),
            "lights[0].file",
        ),
        (
            base(
                "",
                "",
                r#", "filter": { "type": "gaussian", "stddev": 0.5, "radius": 1 }"#,
            ),
            "camera.filter.radius",
        ),
        (
            base("", "", r#", "filter": { "type": "box", "radius": 1 }"#),
            "camera.filter.radius",
        ),
        (
            base(
                r#", { "type": "box", "min": [0,0,0], "max": [1,1,1], "transform": { "scale": [-1, 1, 1] }, "material": "w" }"#,
                "",
                "",
            ),
            "shapes[1].transform",
        ),
    ];
    // the environment image must exist for the scene to load
    let sky = dir.join("sky.exr");
    hashbeam::film::write_exr(
        &sky,
        4,
        2,
        &[Rgb::new(1.0, 1.0, 1.0); 8],
        &Default::default(),
    )
    .unwrap();
    for (i, (text, field)) in cases.iter().enumerate() {
        let json = dir.join(format!("case{i}.json"));
        std::fs::write(&json, text).unwrap();
        let xml = dir.join(format!("case{i}.xml"));
        let e = export_mitsuba(&json, &xml, false)
            .err()
            .unwrap_or_else(|| panic!("case {i} ({field}) exported"))
            .to_string();
        assert!(
            e.contains(&format!("case{i}.json")) && e.contains(&format!("`{field}`")),
            "case {i}: {e}"
        );
        let done = export_mitsuba(&json, &xml, true).unwrap();
        assert_eq!(
            done.notes
                .iter()
                .filter(|n| n.contains(&format!("`{field}`")))
                .count(),
            1,
            "case {i}: {:?}",
            done.notes
        );
        Scene::load(&xml).unwrap_or_else(|e| panic!("case {i}: lenient export re-import: {e}"));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The input must be JSON: a Mitsuba scene is an argument error.
#[test]
fn xml_input_is_refused() {
    let dir = out_dir("xml");
    let e = export_mitsuba(&repo("scenes/mitsuba/fog.xml"), &dir.join("x.xml"), false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("JSON") && e.contains("fog.xml"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
