//! Mitsuba 3 XML import (issue 16): the shipped scenes render with the photon integrator
//! and agree with the path tracer; the medium scenes agree with their hand-written JSON
//! equivalents; each mapped element against its closed form; each class of unsupported
//! input is an error naming the file, line and element. Mitsuba itself is never run here
//! (the comparison with Mitsuba's renders is scripts/mitsuba/compare.sh). See
//! tests/README.md for setups, references and tolerances.

mod common;

use common::photon::{PassRegions, compare, film_f64, regions};
use common::render_path;
use hashbeam::camera::PixelFilter;
use hashbeam::film::{ExrMetadata, write_exr};
use hashbeam::geometry::Shape;
use hashbeam::integrator::PathOptions;
use hashbeam::integrator::path::render;
use hashbeam::integrator::photon::{self, PhotonOptions};
use hashbeam::integrator::progressive::NoSink;
use hashbeam::light::{Environment, Light};
use hashbeam::material::Material;
use hashbeam::math::{Aabb, UVec3, Vec2, Vec3};
use hashbeam::scene::{LoadOptions, Scene};
use hashbeam::spectrum::Rgb;
use hashbeam::volume::vol::{VolGrid, write_vol};
use std::path::{Path, PathBuf};

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn defines(d: &[(&str, &str)]) -> LoadOptions {
    LoadOptions {
        defines: d
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect(),
        lenient: false,
    }
}

fn load(p: &Path, d: &[(&str, &str)]) -> Scene {
    let (s, w) = Scene::load_with(p, &defines(d)).unwrap_or_else(|e| panic!("{e}"));
    assert!(w.is_empty(), "{w:?}");
    s
}

/// Writes `xml` as `name` in a fresh temporary directory; returns the directory (kept
/// alive by the caller) and the path.
fn write_xml(name: &str, xml: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(name);
    std::fs::write(&p, xml).unwrap();
    (dir, p)
}

/// A scene with `body` inside `<scene>` after a minimal sensor.
fn with_sensor(body: &str) -> String {
    format!(
        r#"<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <film type="hdrfilm"><integer name="width" value="8"/><integer name="height" value="8"/></film>
    </sensor>
{body}
</scene>"#
    )
}

fn import_err(body: &str) -> (String, PathBuf) {
    let (_d, p) = write_xml("bad.xml", &with_sensor(body));
    let e = Scene::load(&p).map(|_| ()).unwrap_err().to_string();
    (e, p)
}

/// Batches of path-traced region means with seeds `seed0 + k`.
fn path_batches(s: &Scene, k: u32, spp: u32, block: u32, seed0: u64) -> Vec<Vec<[f64; 3]>> {
    (0..k)
        .map(|i| {
            let mut opts = PathOptions::new(s, spp);
            opts.run.seed = seed0 + i as u64;
            let (film, st) = render(s, &opts, &mut NoSink).unwrap();
            assert_eq!(st.rejected, 0);
            regions(&film_f64(&film), s.camera.width, s.camera.height, block)
        })
        .collect()
}

fn photon_batches(s: &Scene, opts: &PhotonOptions, block: u32) -> Vec<Vec<[f64; 3]>> {
    let mut passes = PassRegions::new(s.camera.width, s.camera.height, block);
    let mut on_pass = |r: &photon::PassReport| {
        passes.push(r.film, r.pass);
        Ok(())
    };
    let res = photon::render(s, opts, &mut on_pass).unwrap();
    assert_eq!(res.stats.rejected, 0);
    passes.out
}

fn photon_matches_path(file: &str, photons: u64) {
    let s = load(&repo(file), &[("res", "32")]);
    let pt = path_batches(&s, 16, 64, 8, 1000);
    let mut opts = PhotonOptions::new(&s);
    opts.photons = photons;
    opts.run.passes = 16;
    opts.pass_spp = 4;
    opts.run.seed = 7;
    let ph = photon_batches(&s, &opts, 8);
    // 2 % of the path mean: the photon kernel's bias (small, not zero)
    compare(file, "photon", &pt, &ph, 5.0, 0.02);
}

#[test]
fn cbox_photon_matches_path() {
    photon_matches_path("scenes/mitsuba/cbox.xml", 50_000);
}

#[test]
fn simple_photon_matches_path() {
    photon_matches_path("scenes/mitsuba/simple.xml", 50_000);
}

/// `fog.xml` by hand: Mitsuba's cube, rectangles and transforms written out as hashbeam
/// shapes, `sigma_s = albedo sigma_t`, `sigma_a = (1 - albedo) sigma_t`, max_depth 8 -> 7;
/// the emitter without a BSDF is black diffuse (Mitsuba's default for emitters).
const FOG_JSON: &str = r#"{
  "camera": {"position": [0, 1, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov": 45, "resolution": [32, 32]},
  "render": {"max_depth": 7},
  "media": [{"name": "fog", "type": "homogeneous", "sigma_s": [1.35, 1.2, 0.9], "sigma_a": [0.15, 0.3, 0.6],
             "phase": {"type": "hg", "g": 0.3}}],
  "shapes": [
    {"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "transform": {"rotate": [0, 30, 0], "scale": 0.8},
     "material": {"type": "null"}, "interior": "fog", "exterior": "vacuum"},
    {"type": "quad", "corner": [-3, -1, 3], "edge_u": [6, 0, 0], "edge_v": [0, 0, -6],
     "material": {"type": "diffuse", "albedo": 0.6}},
    {"type": "quad", "corner": [-0.6, 2.5, -0.6], "edge_u": [1.2, 0, 0], "edge_v": [0, 0, 1.2],
     "material": {"type": "diffuse", "albedo": 0}, "emission": 8}
  ],
  "lights": [{"type": "point", "position": [2, 1.5, 2], "intensity": [6, 5, 4]}]
}"#;

#[test]
fn fog_xml_matches_json() {
    let xml = load(&repo("scenes/mitsuba/fog.xml"), &[("res", "32")]);
    let json = common::scene(FOG_JSON);
    assert_eq!(xml.settings.max_depth, 7);
    let a = path_batches(&xml, 12, 32, 8, 100);
    let b = path_batches(&json, 12, 32, 8, 500);
    compare("fog.xml vs json", "xml", &b, &a, 5.0, 0.0);
}

/// The density field of scripts/mitsuba/compare.py's `write_vol`, zero at the faces.
fn smoke_vol(path: &Path) {
    let n = 16u32;
    let mut values = Vec::new();
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let c = |v: u32| (v as f64 + 0.5) / n as f64;
                let (x, y, z) = (c(i), c(j), c(k));
                let r2 = (x - 0.5).powi(2) + (y - 0.45).powi(2) + (z - 0.5).powi(2);
                let edge = [i, j, k].iter().any(|&v| v == 0 || v == n - 1);
                let d = (1.0 - r2 / 0.2).max(0.0).powi(2) * (1.0 + 0.5 * (9.0 * x).sin());
                values.push(if edge { 0.0 } else { d as f32 });
            }
        }
    }
    let g = VolGrid {
        dims: UVec3::splat(n),
        bounds: Aabb {
            min: Vec3::ZERO,
            max: Vec3::ONE,
        },
        values,
    };
    write_vol(path, &g).unwrap();
}

#[test]
fn smoke_xml_matches_json() {
    let dir = tempfile::tempdir().unwrap();
    let vol = dir.path().join("smoke.vol");
    smoke_vol(&vol);
    let xml = load(
        &repo("scenes/mitsuba/smoke.xml"),
        &[("res", "32"), ("volfile", vol.to_str().unwrap())],
    );
    assert_eq!(xml.camera.filter, PixelFilter::Tent { radius: 1.0 });
    // the same by hand: the .vol in its file box [0, 1]^3, placed as gridvolume's to_world
    let json = format!(
        r#"{{
  "camera": {{"position": [1, 1.5, 4.5], "look_at": [0, -0.2, 0], "fov": 40, "resolution": [32, 32],
             "filter": {{"type": "tent"}}}},
  "render": {{"max_depth": 7}},
  "media": [{{"name": "smoke", "type": "grid", "file": "{}", "density_scale": 4,
             "sigma_s": [0.95, 0.9, 0.8], "sigma_a": [0.05, 0.1, 0.2], "phase": {{"type": "isotropic"}},
             "transform": {{"translate": [-1, -0.9, -1], "scale": 2}}}}],
  "shapes": [
    {{"type": "box", "min": [-1, -0.9, -1], "max": [1, 1.1, 1], "material": {{"type": "null"}},
     "interior": "smoke", "exterior": "vacuum"}},
    {{"type": "quad", "corner": [-3, -1, 3], "edge_u": [6, 0, 0], "edge_v": [0, 0, -6],
     "material": {{"type": "diffuse", "albedo": [0.5, 0.55, 0.6]}}}}
  ],
  "lights": [
    {{"type": "spot", "position": [-2, 3, 2], "look_at": [0, 0, 0], "intensity": [40, 36, 30],
      "cone_angle": 40, "falloff_start": 39}},
    {{"type": "directional", "direction": [0.3, -1, -0.4], "irradiance": [0.8, 0.8, 1.0]}}
  ]
}}"#,
        vol.display()
    );
    let json = Scene::from_json(&json, &dir.path().join("smoke.json")).unwrap();
    let a = path_batches(&xml, 12, 32, 8, 100);
    let b = path_batches(&json, 12, 32, 8, 500);
    compare("smoke.xml vs json", "xml", &b, &a, 5.0, 0.0);
}

#[test]
fn vol_cells_are_cell_centred_and_clamped() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.vol");
    // 2 x 1 x 1 cells in the box [2, 4] x [0, 1] x [0, 1]
    let g = VolGrid {
        dims: UVec3::new(2, 1, 1),
        bounds: Aabb {
            min: Vec3::new(2.0, 0.0, 0.0),
            max: Vec3::new(4.0, 1.0, 1.0),
        },
        values: vec![1.0, 3.0],
    };
    write_vol(&p, &g).unwrap();
    use hashbeam::math::Mat4;
    use hashbeam::volume::DensityGrid;
    use hashbeam::volume::vol::VolPlacement;
    let d = DensityGrid::from_vol(&p, VolPlacement::FileBounds, Mat4::IDENTITY).unwrap();
    let at = |x: f32| d.density(Vec3::new(x, 0.5, 0.5));
    // cell centres at x = 2.5 and 3.5; linear between; clamped out to the faces
    assert!((at(2.5) - 1.0).abs() < 1e-6);
    assert!((at(3.5) - 3.0).abs() < 1e-6);
    assert!((at(3.0) - 2.0).abs() < 1e-5);
    assert!((at(2.1) - 1.0).abs() < 1e-6 && (at(3.9) - 3.0).abs() < 1e-6);
    assert_eq!(at(5.0), 0.0);
    // Mitsuba's placement: the unit cube, whatever the file's box
    let u = DensityGrid::from_vol(&p, VolPlacement::UnitCube, Mat4::IDENTITY).unwrap();
    assert!((u.density(Vec3::new(0.25, 0.5, 0.5)) - 1.0).abs() < 1e-6);
    assert!((u.density(Vec3::new(0.75, 0.5, 0.5)) - 3.0).abs() < 1e-6);
    // a truncated file names the file
    std::fs::write(&p, b"VOL\x03\x01\x00").unwrap();
    let e = VolGrid::read(&p).unwrap_err().to_string();
    assert!(e.contains("g.vol") && e.contains("48-byte"), "{e}");
}

#[test]
fn transforms_compose_in_mitsuba_order() {
    // scale then translate: the sphere's centre moves by the translation only
    let (_d, p) = write_xml(
        "t.xml",
        &with_sensor(
            r#"
    <shape type="sphere"><transform name="to_world"><scale value="2"/><translate x="1"/></transform></shape>
    <shape type="sphere"><transform name="to_world"><translate x="1"/><scale value="2"/></transform></shape>
    <emitter type="point"><transform name="to_world"><translate x="1"/><rotate z="1" angle="90"/></transform></emitter>
    <emitter type="point"><transform name="to_world"><rotate z="1" angle="90"/><translate x="1"/></transform></emitter>
    <shape type="sphere"><transform name="to_world">
        <matrix value="1 0 0 5  0 1 0 6  0 0 1 7  0 0 0 1"/><scale value="3"/></transform></shape>"#,
        ),
    );
    let s = load(&p, &[]);
    let spheres: Vec<(Vec3, f32)> = s
        .geometry
        .shapes()
        .iter()
        .map(|sh| match sh {
            Shape::Sphere(sp) => (sp.center, sp.radius),
            other => panic!("{other:?}"),
        })
        .collect();
    let close = |a: Vec3, b: Vec3| (a - b).length() < 1e-5;
    assert!(close(spheres[0].0, Vec3::new(1.0, 0.0, 0.0)) && spheres[0].1 == 2.0);
    assert!(close(spheres[1].0, Vec3::new(2.0, 0.0, 0.0)) && spheres[1].1 == 2.0);
    assert!(close(spheres[2].0, Vec3::new(15.0, 18.0, 21.0)) && (spheres[2].1 - 3.0).abs() < 1e-6);
    let pos: Vec<Vec3> = s
        .lights
        .iter()
        .map(|l| match l {
            Light::Point { position, .. } => *position,
            other => panic!("{other:?}"),
        })
        .collect();
    // translate then rotate: (1, 0, 0) turned to (0, 1, 0); rotate then translate: (1, 0, 0)
    assert!(close(pos[0], Vec3::new(0.0, 1.0, 0.0)), "{}", pos[0]);
    assert!(close(pos[1], Vec3::new(1.0, 0.0, 0.0)), "{}", pos[1]);
}

fn fov_y_of(axis: &str, w: u32, h: u32) -> f32 {
    let xml = format!(
        r#"<scene version="3.0.0"><sensor type="perspective">
        <float name="fov" value="60"/><string name="fov_axis" value="{axis}"/>
        <film type="hdrfilm"><integer name="width" value="{w}"/><integer name="height" value="{h}"/></film>
    </sensor></scene>"#
    );
    let (_d, p) = write_xml("fov.xml", &xml);
    load(&p, &[]).camera.fov_y
}

#[test]
fn fov_axes_convert_to_the_vertical_angle() {
    let t = 30f64.to_radians().tan();
    let deg = |tan_half: f64| (2.0 * tan_half.atan()).to_degrees() as f32;
    let wide = [
        ("x", deg(t * 32.0 / 64.0)),
        ("y", 60.0),
        (
            "diagonal",
            deg(t * 32.0 / (64.0f64 * 64.0 + 32.0 * 32.0).sqrt()),
        ),
        ("smaller", 60.0),
        ("larger", deg(t * 32.0 / 64.0)),
    ];
    for (axis, want) in wide {
        let got = fov_y_of(axis, 64, 32);
        assert!((got - want).abs() < 1e-3, "{axis}: {got} vs {want}");
    }
    // a tall image: the smaller axis is x
    assert!((fov_y_of("smaller", 32, 64) - deg(t * 2.0)).abs() < 1e-3);
    assert!((fov_y_of("larger", 32, 64) - 60.0).abs() < 1e-3);
    // the look-at frame: Mitsuba's +x is the image's left, so the image's right edge looks
    // towards +x for a camera looking down -z with y up
    let (_d, p) = write_xml(
        "cam.xml",
        r#"<scene version="3.0.0"><sensor type="perspective"><float name="fov" value="60"/>
        <transform name="to_world"><lookat origin="0, 0, 0" target="0, 0, -1" up="0, 1, 0"/></transform>
        <film type="hdrfilm"><integer name="width" value="16"/><integer name="height" value="16"/></film>
        </sensor></scene>"#,
    );
    let c = load(&p, &[]).camera;
    assert!(c.generate_ray(16.0, 8.0).d.x > 0.4);
    assert!(c.generate_ray(8.0, 0.0).d.y > 0.4);
    assert!((c.forward() - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-6);
}

fn dielectric_ior(bsdf: &str) -> std::result::Result<f32, String> {
    let (_d, p) = write_xml(
        "ior.xml",
        &with_sensor(&format!(r#"<shape type="sphere">{bsdf}</shape>"#)),
    );
    let s = Scene::load(&p).map_err(|e| e.to_string())?;
    match s.materials.last() {
        Some(Material::Dielectric { ior, .. }) => Ok(*ior),
        other => panic!("{other:?}"),
    }
}

#[test]
fn ior_presets_and_defaults() {
    let air = 1.000277f32;
    let cases = [
        (r#"<bsdf type="dielectric"/>"#, 1.5046 / air),
        (
            r#"<bsdf type="dielectric"><string name="int_ior" value="water"/><string name="ext_ior" value="air"/></bsdf>"#,
            1.333 / air,
        ),
        (
            r#"<bsdf type="dielectric"><string name="int_ior" value="diamond"/><string name="ext_ior" value="vacuum"/></bsdf>"#,
            2.419,
        ),
        (
            r#"<bsdf type="dielectric"><float name="int_ior" value="1.7"/><float name="ext_ior" value="1.2"/></bsdf>"#,
            1.7 / 1.2,
        ),
    ];
    for (bsdf, want) in cases {
        let got = dielectric_ior(bsdf).unwrap();
        assert!((got - want).abs() < 1e-6, "{bsdf}: {got} vs {want}");
    }
    let e = dielectric_ior(
        r#"<bsdf type="dielectric"><string name="int_ior" value="unobtainium"/></bsdf>"#,
    )
    .unwrap_err();
    assert!(
        e.contains("ior.xml:") && e.contains("unobtainium") && e.contains("bk7"),
        "{e}"
    );
}

fn max_depth_of(integrator: &str) -> std::result::Result<u32, String> {
    let (_d, p) = write_xml("d.xml", &with_sensor(integrator));
    Scene::load(&p)
        .map(|s| s.settings.max_depth)
        .map_err(|e| e.to_string())
}

#[test]
fn max_depth_counts_vertices_in_mitsuba() {
    let depth = |t: &str, d: i64| {
        max_depth_of(&format!(
            r#"<integrator type="{t}"><integer name="max_depth" value="{d}"/></integrator>"#
        ))
    };
    assert_eq!(depth("path", 6).unwrap(), 5);
    assert_eq!(depth("volpath", 1).unwrap(), 0);
    assert_eq!(depth("volpathmis", 2).unwrap(), 1);
    assert_eq!(depth("path", -1).unwrap(), u32::MAX);
    assert_eq!(
        max_depth_of(r#"<integrator type="path"/>"#).unwrap(),
        u32::MAX
    );
    assert_eq!(max_depth_of("").unwrap(), u32::MAX);
    assert_eq!(max_depth_of(r#"<integrator type="direct"/>"#).unwrap(), 1);
    let e = depth("path", 0).unwrap_err();
    assert!(
        e.contains("d.xml:") && e.contains("max_depth") && e.contains("found 0"),
        "{e}"
    );
}

#[test]
fn defaults_parameters_and_dash_d() {
    let xml = r#"<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="w" value="24"/>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <sampler type="independent"><integer name="sample_count" value="$spp"/></sampler>
        <film type="hdrfilm"><integer name="width" value="$w"/><integer name="height" value="8"/></film>
    </sensor>
</scene>"#;
    let (d, p) = write_xml("p.xml", xml);
    let s = load(&p, &[]);
    assert_eq!((s.settings.spp, s.camera.width), (16, 24));
    let s = load(&p, &[("spp", "3"), ("w", "10"), ("spp", "5")]);
    assert_eq!((s.settings.spp, s.camera.width), (5, 10));
    // an undefined parameter names it, the file and the line
    std::fs::write(&p, xml.replace("$w", "$width")).unwrap();
    let e = Scene::load(&p).map(|_| ()).unwrap_err().to_string();
    assert!(
        e.contains("p.xml:7:") && e.contains("$width") && e.contains("-D width="),
        "{e}"
    );
    // -D is for Mitsuba scenes only
    let j = d.path().join("a.json");
    std::fs::write(
        &j,
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0]}}"#,
    )
    .unwrap();
    let e = Scene::load_with(&j, &defines(&[("spp", "4")]))
        .map(|_| ())
        .unwrap_err()
        .to_string();
    assert!(e.contains("-D") && e.contains("JSON"), "{e}");
}

#[test]
fn include_and_refs() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("mats.xml"),
        r#"<scene version="3.0.0"><bsdf type="diffuse" id="red"><rgb name="reflectance" value="0.8 0.1 0.1"/></bsdf></scene>"#,
    )
    .unwrap();
    let main = dir.path().join("main.xml");
    std::fs::write(
        &main,
        with_sensor(
            r#"<include filename="mats.xml"/>
    <shape type="sphere" id="ball"><ref id="red"/></shape>"#,
        ),
    )
    .unwrap();
    let s = load(&main, &[]);
    assert_eq!(s.shapes[0].name, "ball");
    let m = &s.materials[s.shapes[0].material as usize];
    assert!(
        matches!(m, Material::Diffuse { albedo } if (albedo.r - 0.8).abs() < 1e-6 && (albedo.g - 0.1).abs() < 1e-6),
        "{m:?}"
    );
}

/// The filtered profile of a step: the fraction of the filter's mass left of `t`
/// (pixel units from the pixel centre to the edge).
fn tent_cdf(t: f64) -> f64 {
    if t <= -1.0 {
        0.0
    } else if t < 0.0 {
        (1.0 + t).powi(2) / 2.0
    } else if t < 1.0 {
        1.0 - (1.0 - t).powi(2) / 2.0
    } else {
        1.0
    }
}

fn gaussian_cdf(t: f64, sigma: f64, r: f64) -> f64 {
    let f =
        |x: f64| (-x * x / (2.0 * sigma * sigma)).exp() - (-r * r / (2.0 * sigma * sigma)).exp();
    let total = common::photon::gauss_legendre(-r, r, 64, f);
    let t = t.clamp(-r, r);
    common::photon::gauss_legendre(-r, t, 64, f) / total
}

/// A sharp vertical edge (an emitter covering the left half of the view) rendered with
/// `filter`: each pixel's value against the filter's closed-form step response, within 5
/// binomial standard errors.
fn edge_profile(filter: &str, cdf: impl Fn(f64) -> f64) {
    let json = format!(
        r#"{{"camera": {{"position": [0, 0, 0], "look_at": [0, 0, -1], "fov": 90, "resolution": [16, 2],
            "filter": {filter}}},
          "render": {{"max_depth": 0}},
          "shapes": [{{"type": "quad", "corner": [-100, -100, -1], "edge_u": [100, 0, 0], "edge_v": [0, 200, 0],
                       "emission": 1}}]}}"#
    );
    let s = common::scene(&json);
    let spp = 4096;
    let film = render_path(&s, spp, 3, None);
    let img = film_f64(&film);
    let mut informative = 0;
    for y in 0..2 {
        for x in 0..16 {
            let p = cdf(8.0 - (x as f64 + 0.5));
            let got = img[y * 16 + x][0];
            let tol = 5.0 * (p * (1.0 - p) / spp as f64).sqrt() + 1e-6;
            assert!(
                (got - p).abs() <= tol,
                "{filter}: pixel {x}: {got} vs {p} (tol {tol})"
            );
            if p > 0.01 && p < 0.99 {
                informative += 1;
            }
        }
    }
    assert!(
        informative >= 4,
        "{filter}: the edge must blur over several pixels"
    );
}

#[test]
fn tent_filter_matches_the_closed_form_edge_profile() {
    edge_profile(r#"{"type": "tent"}"#, tent_cdf);
    edge_profile(r#"{"type": "tent", "radius": 2}"#, |t| tent_cdf(t / 2.0));
}

#[test]
fn gaussian_filter_matches_the_quadrature_edge_profile() {
    edge_profile(r#"{"type": "gaussian", "stddev": 0.8}"#, |t| {
        gaussian_cdf(t, 0.8, 3.2)
    });
}

#[test]
fn box_filter_default_is_the_pixel() {
    assert_eq!(PixelFilter::default(), PixelFilter::Box { radius: 0.5 });
    // radius 1.5: the step response is linear over 3 pixels
    edge_profile(r#"{"type": "box", "radius": 1.5}"#, |t| {
        ((t + 1.5) / 3.0).clamp(0.0, 1.0)
    });
}

#[test]
fn ply_meshes_and_smooth_normals() {
    let s = load(&repo("scenes/mitsuba/simple.xml"), &[("res", "8")]);
    assert_eq!(s.geometry.triangle_count(), 2256);
    match &s.geometry.shapes()[0] {
        // Mitsuba's default: vertex normals computed for a file without normals
        Shape::Mesh(m) => assert_eq!(m.normals.len(), m.positions.len()),
        other => panic!("{other:?}"),
    }
}

/// Every error names the file, a line and the element, and says what is supported.
fn assert_names(e: &str, p: &Path, element: &str, alternative: &str) {
    let f = p.display().to_string();
    assert!(e.starts_with(&format!("{f}:")), "{e}");
    let line = e[f.len() + 1..].split(':').next().unwrap();
    assert!(line.parse::<u32>().is_ok(), "no line: {e}");
    assert!(e.contains(element), "element {element}: {e}");
    assert!(e.contains(alternative), "alternative {alternative}: {e}");
}

#[test]
fn unsupported_inputs_name_file_line_and_element() {
    let cases = [
        // rough BSDF
        (
            r#"<shape type="sphere"><bsdf type="roughconductor"/></shape>"#,
            r#"<bsdf type="roughconductor">"#,
            r#"<bsdf type="conductor">"#,
        ),
        // texture
        (
            r#"<shape type="sphere"><bsdf type="diffuse"><texture type="bitmap" name="reflectance"/></bsdf></shape>"#,
            r#"<texture type="bitmap" name="reflectance">"#,
            "<rgb>",
        ),
        // spectral-only
        (
            r#"<shape type="sphere"><bsdf type="diffuse"><spectrum name="reflectance" value="400:0.1, 700:0.9"/></bsdf></shape>"#,
            r#"<spectrum name="reflectance">"#,
            "spectral-only",
        ),
        // unknown plugins
        (
            r#"<shape type="cylinder"/>"#,
            r#"<shape type="cylinder">"#,
            r#"<shape type="obj">"#,
        ),
        (
            r#"<integrator type="aov"/>"#,
            r#"<integrator type="aov">"#,
            r#"<integrator type="path">"#,
        ),
        (
            r#"<shape type="sphere"><bsdf type="plastic"/></shape>"#,
            r#"<bsdf type="plastic">"#,
            r#"<bsdf type="diffuse">"#,
        ),
        // conductor preset
        (
            r#"<shape type="sphere"><bsdf type="conductor"><string name="material" value="Au"/></bsdf></shape>"#,
            r#"<string name="material">"#,
            "specular_reflectance",
        ),
        // unknown parameter
        (
            r#"<shape type="sphere"><float name="radiuss" value="2"/></shape>"#,
            r#"<float name="radiuss">"#,
            "radius",
        ),
        // non-uniform sphere
        (
            r#"<shape type="sphere"><transform name="to_world"><scale x="1" y="2" z="1"/></transform></shape>"#,
            r#"<transform name="to_world">"#,
            "use a mesh",
        ),
        // environment lights: a missing image, a rotated constant, an unknown filter
        (
            r#"<emitter type="envmap"><float name="scale" value="2"/></emitter>"#,
            r#"<emitter type="envmap">"#,
            "filename",
        ),
        (
            r#"<emitter type="constant"><transform name="to_world"><rotate y="1" angle="90"/></transform></emitter>"#,
            r#"<emitter type="constant">"#,
            "to_world",
        ),
        (
            r#"<emitter type="envmap"><string name="filename" value="sky.exr"/><string name="filter_type" value="nearest"/></emitter>"#,
            r#"<string name="filter_type">"#,
            "mis_compensation",
        ),
        // an unknown reference
        (
            r#"<shape type="sphere"><ref id="nope"/></shape>"#,
            r#"<ref id="nope">"#,
            "expected the id",
        ),
    ];
    for (body, element, alt) in cases {
        let (e, p) = import_err(body);
        assert_names(&e, &p, element, alt);
    }
    // orthographic: `fov` is refused, and so is a to_world scaled differently along x and y
    for (sensor, element, alt) in [
        (
            r#"<sensor type="orthographic"><float name="fov" value="40"/></sensor>"#,
            r#"<sensor type="orthographic">"#,
            "fov",
        ),
        (
            r#"<sensor type="orthographic"><transform name="to_world"><scale x="2" y="1" z="1"/></transform></sensor>"#,
            r#"<transform name="to_world">"#,
            "same scale along x and y",
        ),
    ] {
        let (_d, p) = write_xml(
            "o.xml",
            &format!(r#"<scene version="3.0.0">{sensor}</scene>"#),
        );
        let e = Scene::load(&p).map(|_| ()).unwrap_err().to_string();
        assert_names(&e, &p, element, alt);
    }
    // XML syntax errors carry the parser's position
    let (_d, p) = write_xml(
        "s.xml",
        "<scene version=\"3.0.0\">\n  <shape type=\"sphere\">\n</scene>",
    );
    let e = Scene::load(&p).map(|_| ()).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}:3:", p.display())) && e.contains("XML syntax"),
        "{e}"
    );
}

#[test]
fn lenient_substitutes_with_one_warning_each() {
    let (_d, p) = write_xml(
        "l.xml",
        &with_sensor(
            r#"<shape type="sphere"><bsdf type="roughconductor"><float name="alpha" value="0.1"/></bsdf></shape>
    <shape type="sphere"><bsdf type="roughplastic"><rgb name="diffuse_reflectance" value="0.2 0.3 0.4"/></bsdf></shape>"#,
        ),
    );
    assert!(Scene::load(&p).is_err());
    let opts = LoadOptions {
        defines: Vec::new(),
        lenient: true,
    };
    let (s, w) = Scene::load_with(&p, &opts).unwrap();
    assert_eq!(w.len(), 2, "{w:?}");
    assert!(
        w[0].contains("l.xml:") && w[0].contains("roughconductor") && w[0].contains("conductor")
    );
    assert!(
        matches!(s.materials[0], Material::Mirror { .. }),
        "{:?}",
        s.materials[0]
    );
    assert!(
        matches!(s.materials[1], Material::Diffuse { albedo } if (albedo.b - 0.4).abs() < 1e-6),
        "{:?}",
        s.materials[1]
    );
}

#[test]
fn cli_takes_dash_d_lenient_and_the_integrator_flag() {
    let bin = env!("CARGO_BIN_EXE_hashbeam");
    let cbox = repo("scenes/mitsuba/cbox.xml");
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let o = std::process::Command::new(bin).args(args).output().unwrap();
        let text =
            String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr);
        (o.status.success(), text)
    };
    let (ok, text) = run(&[
        "info",
        cbox.to_str().unwrap(),
        "-D",
        "res=24",
        "-D",
        "spp=3",
    ]);
    assert!(
        ok && text.contains("24x24") && text.contains("3 spp"),
        "{text}"
    );
    let out = dir.path().join("c.exr");
    for integrator in ["photon", "reverse", "path"] {
        let mut args = vec!["render", cbox.to_str().unwrap(), "-D", "res=16", "-o"];
        args.push(out.to_str().unwrap());
        args.extend(["--force", "--integrator", integrator]);
        if integrator != "path" {
            args.extend(["--passes", "1", "--photons", "2000"]);
        } else {
            args.extend(["--spp", "2"]);
        }
        let (ok, text) = run(&args);
        assert!(
            ok && text.contains("16x16") && out.exists(),
            "{integrator}: {text}"
        );
    }
    let bad = dir.path().join("bad.xml");
    std::fs::write(
        &bad,
        with_sensor(r#"<shape type="sphere"><bsdf type="roughplastic"/></shape>"#),
    )
    .unwrap();
    let (ok, text) = run(&["info", bad.to_str().unwrap()]);
    assert!(
        !ok && text.contains("bad.xml:") && text.contains("--lenient"),
        "{text}"
    );
    let (ok, text) = run(&["info", bad.to_str().unwrap(), "--lenient"]);
    assert!(ok && text.matches("warning").count() == 1, "{text}");
}

#[test]
fn referenced_files_of_a_mitsuba_scene() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("inc.xml"), r#"<scene version="3.0.0"/>"#).unwrap();
    let main = dir.path().join("main.xml");
    std::fs::write(
        &main,
        with_sensor(r#"<include filename="inc.xml"/><shape type="ply"><string name="filename" value="$m"/></shape>"#),
    )
    .unwrap();
    let teapot = repo("scenes/mitsuba/meshes/teapot.ply");
    let opts = defines(&[("m", teapot.to_str().unwrap())]);
    let files = hashbeam::scene::referenced_files_with(&main, &opts).unwrap();
    let written: Vec<&str> = files.iter().map(|f| f.written.as_str()).collect();
    assert_eq!(written, ["inc.xml", teapot.to_str().unwrap()]);
    assert!(hashbeam::scene::scene_digest_with(&main, &opts).is_ok());
}

/// `constant` and `envmap` become hashbeam's environment light: the constant's
/// `radiance`; the envmap's image (Mitsuba's lat-long convention, which hashbeam's
/// environment uses), times `scale`, rotated by `to_world`. Checked by looking up the
/// radiance of the imported light in the direction of a bright pixel, before and after
/// a rotation of 90 degrees about +y, against the image written here.
#[test]
fn environment_emitters_map_onto_the_environment_light() {
    let (_d, p) = write_xml(
        "c.xml",
        &with_sensor(
            r#"<emitter type="constant"><rgb name="radiance" value="0.5, 1, 2"/></emitter>"#,
        ),
    );
    let s = Scene::load(&p).unwrap();
    let (_, env) = s.environment().expect("an environment light");
    for d in [Vec3::Y, Vec3::X, Vec3::new(0.3, -0.5, 0.8).normalize()] {
        assert_eq!(env.le(d), Rgb::new(0.5, 1.0, 2.0));
    }

    // an 8 x 4 map, black but for one pixel (column 5, row 1)
    let dir = tempfile::tempdir().unwrap();
    let (w, h, col, row) = (8u32, 4u32, 5u32, 1u32);
    let mut px = vec![Rgb::new(0.0, 0.0, 0.0); (w * h) as usize];
    px[(row * w + col) as usize] = Rgb::new(3.0, 2.0, 1.0);
    write_exr(
        &dir.path().join("sky.exr"),
        w,
        h,
        &px,
        &ExrMetadata::default(),
    )
    .unwrap();
    let local = Environment::uv_to_direction(Vec2::new(
        (col as f32 + 0.5) / w as f32,
        (row as f32 + 0.5) / h as f32,
    ));
    for (rotate, world) in [
        ("", local),
        (
            r#"<transform name="to_world"><rotate y="1" angle="90"/></transform>"#,
            // +90 degrees about +y: (x, y, z) -> (z, y, -x)
            Vec3::new(local.z, local.y, -local.x),
        ),
    ] {
        let xml = dir.path().join("e.xml");
        std::fs::write(
            &xml,
            with_sensor(&format!(
                r#"<emitter type="envmap"><string name="filename" value="sky.exr"/><float name="scale" value="2"/>{rotate}</emitter>"#
            )),
        )
        .unwrap();
        let s = Scene::load(&xml).unwrap();
        let (_, env) = s.environment().expect("an environment light");
        let l = env.le(world);
        assert!(
            (l.r - 6.0).abs() < 1e-5 && (l.g - 4.0).abs() < 1e-5 && (l.b - 2.0).abs() < 1e-5,
            "{rotate}: {l:?}"
        );
        // the opposite direction is black
        assert_eq!(env.le(-world), Rgb::new(0.0, 0.0, 0.0));
    }
}

/// Mitsuba's `orthographic` sensor becomes hashbeam's orthographic camera: film x in
/// [-1, 1] of camera space, so the view width is twice to_world's scale; every ray has
/// the view direction, and the right edge of the image starts `width / 2` to the right
/// of the axis (Mitsuba's camera x points to the image's left: the same flip as for
/// its perspective sensor).
#[test]
fn orthographic_sensor_maps_onto_the_orthographic_camera() {
    let (_d, p) = write_xml(
        "o.xml",
        r#"<scene version="3.0.0">
    <sensor type="orthographic">
        <transform name="to_world">
            <scale value="1.5"/>
            <lookat origin="0, 0, 5" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <film type="hdrfilm"><integer name="width" value="40"/><integer name="height" value="20"/></film>
    </sensor>
</scene>"#,
    );
    let s = Scene::load(&p).unwrap();
    let c = &s.camera;
    // width 3: the right edge 1.5 to the right (+x seen looking down -z), the top 0.75 up
    let r = c.generate_ray(40.0, 0.0);
    assert!(
        (r.o - Vec3::new(1.5, 0.75, 5.0)).length() < 1e-4,
        "{:?}",
        r.o
    );
    assert!(
        (r.d - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-5,
        "{:?}",
        r.d
    );
    let r = c.generate_ray(0.0, 20.0);
    assert!(
        (r.o - Vec3::new(-1.5, -0.75, 5.0)).length() < 1e-4,
        "{:?}",
        r.o
    );
    assert!(
        (r.d - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-5,
        "{:?}",
        r.d
    );
}
