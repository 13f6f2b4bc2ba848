//! Bad scene input: every case must give an error (never a panic) whose message names
//! the file, the field path or the line and column, what was expected and what was
//! found.

use hashbeam::scene::Scene;
use std::path::{Path, PathBuf};

const CAM: &str = r#""camera": {"position": [0, 0, 5], "look_at": [0, 0, 0]}"#;

fn err_at(json: &str, file: &Path) -> String {
    match Scene::from_json(json, file) {
        Ok(_) => panic!("accepted a bad scene: {json}"),
        Err(e) => e.to_string(),
    }
}

/// Asserts the error of `json` (reported as `test.json`) contains every part.
fn check(json: &str, parts: &[&str]) {
    let msg = err_at(json, Path::new("test.json"));
    assert!(
        msg.starts_with("test.json"),
        "message does not start with the file: {msg}"
    );
    for p in parts {
        assert!(msg.contains(p), "message lacks `{p}`: {msg}");
    }
    assert!(!msg.contains('\n'), "message is not one line: {msg}");
}

fn with(body: &str) -> String {
    format!("{{{CAM}, {body}}}")
}

#[test]
fn json_syntax_error_has_line_and_column() {
    check(
        "{\n  \"camera\": {\"position\": [0, 0, 1],, }\n}",
        &["test.json:2:", "JSON syntax", "found `,`"],
    );
}

#[test]
fn truncated_file() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0,"#,
        &["test.json:1:", "EOF while parsing"],
    );
}

#[test]
fn trailing_characters() {
    check(
        &format!("{{{CAM}}} extra"),
        &["test.json:1:", "trailing characters"],
    );
}

#[test]
fn unknown_top_level_field() {
    check(
        &with(r#""shapez": []"#),
        &[
            "test.json:1:",
            "unknown field `shapez`",
            "expected one of",
            "`shapes`",
        ],
    );
}

#[test]
fn unknown_camera_field() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "fovv": 30}}"#,
        &[
            "test.json:1:",
            "camera.fovv",
            "unknown field `fovv`",
            "`fov`",
        ],
    );
}

#[test]
fn missing_camera() {
    check(
        r#"{"shapes": []}"#,
        &["test.json:1:", "missing field `camera`"],
    );
}

#[test]
fn wrong_type_of_a_number() {
    check(
        &with(
            r#""shapes": [{"type": "sphere", "radius": "big", "material": {"type": "diffuse"}}]"#,
        ),
        &[
            "test.json:1:",
            "shapes[0].radius",
            "invalid type: string \"big\"",
            "expected f32",
        ],
    );
}

#[test]
fn unknown_shape_type() {
    check(
        &with(r#""shapes": [{"type": "spehre"}]"#),
        &[
            "test.json:1:",
            "shapes[0].type",
            "unknown variant `spehre`",
            "`sphere`",
        ],
    );
}

#[test]
fn unknown_material_type() {
    check(
        &with(r#""materials": [{"name": "g", "type": "glass"}]"#),
        &[
            "materials[0].type",
            "unknown variant `glass`",
            "`dielectric`",
        ],
    );
}

#[test]
fn rgb_with_two_components() {
    check(
        &with(
            r#""shapes": [{"type": "sphere", "material": {"type": "diffuse", "albedo": [1, 0.5]}}]"#,
        ),
        &[
            "test.json:1:",
            "shapes[0].material.albedo",
            "invalid length 2",
            "3 numbers",
        ],
    );
}

#[test]
fn unknown_material_name_lists_the_known_ones() {
    check(
        &with(
            r#""materials": [{"name": "white", "type": "diffuse"}, {"name": "red", "type": "diffuse"}],
                "shapes": [{"type": "sphere", "material": "whit"}]"#,
        ),
        &["shapes[0].material", "`white`, `red`", "found `whit`"],
    );
}

#[test]
fn material_name_without_materials() {
    check(
        &with(r#""shapes": [{"type": "sphere", "material": "white"}]"#),
        &["shapes[0].material", "there are none", "`white`"],
    );
}

#[test]
fn duplicate_material_name() {
    check(
        &with(
            r#""materials": [{"name": "w", "type": "diffuse"}, {"name": "w", "type": "mirror"}]"#,
        ),
        &[
            "materials[1].name",
            "not used by an earlier material",
            "`w` again",
        ],
    );
}

#[test]
fn albedo_above_one() {
    check(
        &with(r#""materials": [{"name": "w", "type": "diffuse", "albedo": [0.5, 1.5, 0.5]}]"#),
        &["materials[0].albedo", "[0, 1]", "[0.5, 1.5, 0.5]"],
    );
}

#[test]
fn negative_emission() {
    check(
        &with(r#""shapes": [{"type": "sphere", "emission": -1}]"#),
        &["shapes[0].emission", ">= 0", "[-1, -1, -1]"],
    );
}

#[test]
fn non_positive_ior() {
    check(
        &with(r#""materials": [{"name": "g", "type": "dielectric", "ior": 0}]"#),
        &["materials[0].ior", "> 0", "found 0"],
    );
}

#[test]
fn field_of_another_material_type() {
    check(
        &with(r#""materials": [{"name": "m", "type": "mirror", "albedo": 0.5}]"#),
        &[
            "materials[0].albedo",
            "mirror material",
            "`reflectance`",
            "found `albedo`",
        ],
    );
}

#[test]
fn field_of_another_shape_type() {
    check(
        &with(r#""shapes": [{"type": "quad", "radius": 1, "material": {"type": "diffuse"}}]"#),
        &["shapes[0].radius", "quad", "`corner`", "found `radius`"],
    );
}

#[test]
fn negative_radius() {
    check(
        &with(r#""shapes": [{"type": "sphere", "radius": -1, "material": {"type": "diffuse"}}]"#),
        &["shapes[0].radius", "radius > 0", "found -1"],
    );
}

#[test]
fn sphere_with_non_uniform_scale() {
    check(
        &with(
            r#""shapes": [{"type": "sphere", "material": {"type": "diffuse"}, "transform": {"scale": [1, 2, 1]}}]"#,
        ),
        &[
            "shapes[0].transform",
            "uniform scale for a sphere",
            "axis scales 1, 2, 1",
        ],
    );
}

#[test]
fn shape_without_material() {
    check(
        &with(r#""shapes": [{"type": "sphere"}]"#),
        &[
            "shapes[0].material",
            "a material name or an inline material",
            "missing",
        ],
    );
}

#[test]
fn box_with_min_not_below_max() {
    check(
        &with(
            r#""shapes": [{"type": "box", "min": [0, 0, 0], "max": [1, 0, 1], "material": {"type": "diffuse"}}]"#,
        ),
        &["shapes[0].max", "greater than `min`", "[1, 0, 1]"],
    );
}

#[test]
fn quad_with_parallel_edges() {
    check(
        &with(
            r#""shapes": [{"type": "quad", "corner": [0, 0, 0], "edge_u": [1, 0, 0], "edge_v": [2, 0, 0],
                 "material": {"type": "diffuse"}}]"#,
        ),
        &[
            "shapes[0].edge_v",
            "not parallel",
            "[1, 0, 0] and [2, 0, 0]",
        ],
    );
}

#[test]
fn quad_missing_an_edge() {
    check(
        &with(
            r#""shapes": [{"type": "quad", "corner": [0, 0, 0], "edge_u": [1, 0, 0], "material": {"type": "diffuse"}}]"#,
        ),
        &["shapes[0].edge_v", "an edge vector", "missing"],
    );
}

#[test]
fn zero_resolution() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "resolution": [0, 10]}}"#,
        &["camera.resolution", "width in 1..=32768", "[0, 10]"],
    );
}

#[test]
fn negative_resolution_is_a_type_error() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "resolution": [-3, 10]}}"#,
        &["test.json:1:", "camera.resolution[0]", "-3", "expected u32"],
    );
}

#[test]
fn number_overflowing_f32() {
    check(
        r#"{"camera": {"position": [0, 0, 1e39], "look_at": [0, 0, 0]}}"#,
        &["camera.position", "finite", "inf"],
    );
}

#[test]
fn field_of_view_out_of_range() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "fov": 180}}"#,
        &["camera.fov", "(0, 180)", "found 180"],
    );
}

#[test]
fn camera_up_parallel_to_view() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [0, 0, 0], "up": [0, 0, 2]}}"#,
        &["camera.up", "not parallel", "[0, 0, 1]"],
    );
}

#[test]
fn camera_matrix_and_position() {
    check(
        r#"{"camera": {"position": [0, 0, 1], "matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}}"#,
        &["camera.matrix", "either `matrix` or `position`", "both"],
    );
}

#[test]
fn matrix_with_fifteen_numbers() {
    check(
        r#"{"camera": {"matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0]}}"#,
        &["camera.matrix", "16 numbers", "15 numbers"],
    );
}

#[test]
fn non_affine_shape_matrix() {
    check(
        &with(
            r#""shapes": [{"type": "box", "min": [0, 0, 0], "max": [1, 1, 1], "material": {"type": "diffuse"},
                 "transform": {"matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]}}]"#,
        ),
        &["shapes[0].transform.matrix", "affine", "[0, 0, 1, 1]"],
    );
}

#[test]
fn zero_scale() {
    check(
        &with(
            r#""shapes": [{"type": "box", "min": [0, 0, 0], "max": [1, 1, 1], "material": {"type": "diffuse"},
                 "transform": {"scale": [1, 0, 1]}}]"#,
        ),
        &["shapes[0].transform.scale", "non-zero", "[1, 0, 1]"],
    );
}

#[test]
fn point_light_without_intensity() {
    check(
        &with(r#""lights": [{"type": "point", "position": [0, 1, 0]}]"#),
        &["lights[0].intensity", "W/sr", "missing"],
    );
}

#[test]
fn spot_falloff_outside_the_cone() {
    check(
        &with(
            r#""lights": [{"type": "spot", "position": [0, 1, 0], "direction": [0, -1, 0], "intensity": 1,
                 "cone_angle": 20, "falloff_start": 30}]"#,
        ),
        &[
            "lights[0].falloff_start",
            "[0, cone_angle = 20]",
            "found 30",
        ],
    );
}

#[test]
fn directional_light_with_zero_direction() {
    check(
        &with(r#""lights": [{"type": "directional", "direction": [0, 0, 0], "irradiance": 1}]"#),
        &["lights[0].direction", "non-zero direction", "[0, 0, 0]"],
    );
}

#[test]
fn two_sided_without_emission() {
    check(
        &with(
            r#""shapes": [{"type": "sphere", "material": {"type": "diffuse"}, "two_sided": true}]"#,
        ),
        &[
            "shapes[0].two_sided",
            "together with `emission`",
            "no `emission`",
        ],
    );
}

#[test]
fn zero_samples_per_pixel() {
    check(
        &with(r#""render": {"spp": 0}"#),
        &["render.spp", "at least 1", "found 0"],
    );
}

#[test]
fn unknown_integrator_lists_the_known_ones() {
    check(
        &with(r#""render": {"integrator": "bdpt"}"#),
        &[
            "test.json:1:",
            "render.integrator",
            "unknown variant `bdpt`",
            "`path`",
            "`photon`",
            "`reverse`",
        ],
    );
}

#[test]
fn unknown_render_field() {
    check(
        &with(r#""render": {"passess": 4}"#),
        &[
            "test.json:1:",
            "render.passess",
            "unknown field `passess`",
            "`passes`",
        ],
    );
}

#[test]
fn zero_photon_passes_photons_and_pass_samples() {
    check(
        &with(r#""render": {"integrator": "photon", "passes": 0}"#),
        &["render.passes", "at least 1 pass", "found 0"],
    );
    check(
        &with(r#""render": {"photons": 0}"#),
        &["render.photons", "1..=4294967295", "found 0"],
    );
    check(
        &with(r#""render": {"photons": 4294967296}"#),
        &["render.photons", "1..=4294967295", "found 4294967296"],
    );
    check(
        &with(r#""render": {"pass_spp": 0}"#),
        &["render.pass_spp", "at least 1", "found 0"],
    );
}

#[test]
fn negative_photon_count_is_a_type_error() {
    check(
        &with(r#""render": {"photons": -5}"#),
        &[
            "test.json:1:",
            "render.photons",
            "invalid value: integer `-5`",
        ],
    );
}

#[test]
fn bad_density_radius_settings() {
    check(
        &with(r#""render": {"k": 0}"#),
        &["render.k", "at least 1 neighbour", "found 0"],
    );
    check(
        &with(r#""render": {"r_max": -0.5}"#),
        &["render.r_max", "a finite radius > 0", "found -0.5"],
    );
    check(
        &with(r#""render": {"r_max": 0}"#),
        &["render.r_max", "a finite radius > 0", "found 0"],
    );
}

#[test]
fn unknown_single_scatter_and_wrong_final_gather_type() {
    check(
        &with(r#""render": {"single_scatter": "photon"}"#),
        &[
            "test.json:1:",
            "render.single_scatter",
            "unknown variant `photon`",
            "`photons`",
            "`nee`",
        ],
    );
    check(
        &with(r#""render": {"final_gather": 1}"#),
        &[
            "test.json:1:",
            "render.final_gather",
            "invalid type: integer `1`",
            "a boolean",
        ],
    );
}

/// The render block's fields reach the scene's settings; absent ones stay unset (the
/// integrator's defaults apply) and the integrator defaults to the path tracer.
#[test]
fn render_block_settings_are_read() {
    use hashbeam::scene::{Integrator, SingleScatterName};
    let s = Scene::from_json(
        &with(
            r#""render": {"integrator": "photon", "passes": 7, "photons": 12345, "pass_spp": 3,
                "final_gather": true, "single_scatter": "nee", "k": 24, "r_max": 0.3,
                "spp": 9, "max_depth": 5}"#,
        ),
        Path::new("test.json"),
    )
    .unwrap();
    let r = s.settings;
    assert_eq!(r.integrator, Integrator::Photon);
    assert_eq!(
        (r.passes, r.photons, r.pass_spp, r.final_gather),
        (Some(7), Some(12345), Some(3), Some(true))
    );
    assert_eq!(r.single_scatter, Some(SingleScatterName::Nee));
    assert_eq!(
        (r.k, r.r_max, r.spp, r.max_depth),
        (Some(24), Some(0.3), 9, 5)
    );
    let rev = Scene::from_json(
        &with(r#""render": {"integrator": "reverse"}"#),
        Path::new("test.json"),
    )
    .unwrap();
    assert_eq!(rev.settings.integrator, Integrator::Reverse);
    let d = Scene::from_json(&with(r#""render": {}"#), Path::new("test.json"))
        .unwrap()
        .settings;
    assert_eq!(d.integrator, Integrator::Path);
    assert_eq!(
        (
            d.passes,
            d.photons,
            d.pass_spp,
            d.final_gather,
            d.single_scatter,
            d.k,
            d.r_max
        ),
        (None, None, None, None, None, None, None)
    );
}

fn temp_scene(files: &[(&str, &[u8])]) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    for (name, data) in files {
        std::fs::write(dir.path().join(name), data).unwrap();
    }
    let scene = dir.path().join("scene.json");
    (dir, scene)
}

#[test]
fn missing_obj_file() {
    let (_d, scene) = temp_scene(&[]);
    let msg = err_at(
        &with(
            r#""shapes": [{"type": "mesh", "file": "nope.obj", "material": {"type": "diffuse"}}]"#,
        ),
        &scene,
    );
    assert!(msg.contains("scene.json: field `shapes[0].file`"), "{msg}");
    assert!(
        msg.contains("nope.obj") && msg.contains("No such file"),
        "{msg}"
    );
}

#[test]
fn malformed_obj_names_its_line() {
    let (_d, scene) = temp_scene(&[("bad.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x\n")]);
    let msg = err_at(
        &with(
            r#""shapes": [{"type": "mesh", "file": "bad.obj", "material": {"type": "diffuse"}}]"#,
        ),
        &scene,
    );
    assert!(msg.contains("scene.json: field `shapes[0].file`"), "{msg}");
    assert!(msg.contains("bad.obj:4:"), "{msg}");
    assert!(msg.contains("expected a valid OBJ statement"), "{msg}");
}

#[test]
fn obj_without_faces() {
    let (_d, scene) = temp_scene(&[("empty.obj", b"v 0 0 0\nv 1 0 0\n")]);
    let msg = err_at(
        &with(
            r#""shapes": [{"type": "mesh", "file": "empty.obj", "material": {"type": "diffuse"}}]"#,
        ),
        &scene,
    );
    assert!(
        msg.contains("empty.obj")
            && msg.contains("at least one face")
            && msg.contains("found none"),
        "{msg}"
    );
}

#[test]
fn obj_face_index_out_of_range() {
    let (_d, scene) = temp_scene(&[("oob.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")]);
    let msg = err_at(
        &with(
            r#""shapes": [{"type": "mesh", "file": "oob.obj", "material": {"type": "diffuse"}}]"#,
        ),
        &scene,
    );
    assert!(
        msg.contains("oob.obj") && msg.contains("shapes[0].file"),
        "{msg}"
    );
}

#[test]
fn scene_file_not_utf8_or_missing() {
    let (_d, scene) = temp_scene(&[("scene.json", b"{\"camera\": \xff}")]);
    let msg = Scene::load(&scene).unwrap_err().to_string();
    assert!(
        msg.contains("scene.json") && msg.contains("UTF-8") && msg.contains("offset 11"),
        "{msg}"
    );
    let msg = Scene::load(Path::new("/nonexistent/x.json"))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("/nonexistent/x.json") && msg.contains("No such file"),
        "{msg}"
    );
}

#[test]
fn obj_loads_with_normals_relative_to_the_scene() {
    // the positive case next to the failures: a quad with normals loads and is found
    let obj = b"v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//1 4//1\n";
    let (_d, scene) = temp_scene(&[("q.obj", obj)]);
    let s = Scene::from_json(
        &with(
            r#""shapes": [{"type": "mesh", "file": "q.obj", "material": {"type": "diffuse"},
                 "transform": {"translate": [0, 0, 1]}}]"#,
        ),
        &scene,
    )
    .unwrap();
    assert_eq!(s.geometry.triangle_count(), 2);
    let b = s.bounds();
    assert_eq!((b.min.z, b.max.z), (1.0, 1.0));
}

// ---- media ----

fn media(body: &str) -> String {
    with(&format!(r#""media": [{body}]"#))
}

#[test]
fn sigma_beyond_the_f32_range_is_refused() {
    check(
        &media(r#"{"name": "f", "type": "homogeneous", "sigma_s": 3e38}"#),
        &[
            "media[0].sigma_s",
            "<= 1e30",
            "300000000000000000000000000000000000000",
        ],
    );
}

#[test]
fn negative_sigma() {
    check(
        &media(r#"{"name": "f", "type": "homogeneous", "sigma_s": [1, -1, 0]}"#),
        &["media[0].sigma_s", ">= 0", "[1, -1, 0]"],
    );
}

#[test]
fn hg_g_out_of_range() {
    check(
        &media(
            r#"{"name": "f", "type": "homogeneous", "sigma_s": 1, "phase": {"type": "hg", "g": 1}}"#,
        ),
        &["media[0].phase.g", "(-1, 1)", "found 1"],
    );
}

#[test]
fn g_on_an_isotropic_phase() {
    check(
        &media(
            r#"{"name": "f", "type": "homogeneous", "sigma_s": 1, "phase": {"type": "isotropic", "g": 0.5}}"#,
        ),
        &["media[0].phase.g", "no `g` for an isotropic", "`g`"],
    );
}

#[test]
fn unknown_phase_type() {
    check(
        &media(
            r#"{"name": "f", "type": "homogeneous", "sigma_s": 1, "phase": {"type": "rayleigh"}}"#,
        ),
        &[
            "test.json:1:",
            "media[0].phase.type",
            "unknown variant `rayleigh`",
            "`hg`",
        ],
    );
}

#[test]
fn medium_that_does_nothing() {
    check(
        &media(r#"{"name": "f", "type": "homogeneous"}"#),
        &["media[0].sigma_s", "above 0", "both zero"],
    );
}

#[test]
fn grid_field_on_a_homogeneous_medium() {
    check(
        &media(r#"{"name": "f", "type": "homogeneous", "sigma_s": 1, "file": "x.vdb"}"#),
        &["media[0].file", "homogeneous medium", "found `file`"],
    );
}

#[test]
fn duplicate_and_reserved_medium_names() {
    check(
        &media(
            r#"{"name": "f", "type": "homogeneous", "sigma_s": 1}, {"name": "f", "type": "homogeneous", "sigma_s": 2}"#,
        ),
        &[
            "media[1].name",
            "not used by an earlier medium",
            "`f` again",
        ],
    );
    check(
        &media(r#"{"name": "vacuum", "type": "homogeneous", "sigma_s": 1}"#),
        &["media[0].name", "reserved", "`vacuum`"],
    );
}

#[test]
fn unknown_medium_names_list_the_known_ones() {
    let m = r#""media": [{"name": "fog", "type": "homogeneous", "sigma_s": 1}]"#;
    check(
        &with(&format!(
            r#"{m}, "shapes": [{{"type": "sphere", "material": {{"type": "null"}}, "interior": "fgo"}}]"#
        )),
        &["shapes[0].interior", "`fog`, `vacuum`", "found `fgo`"],
    );
    check(
        &with(&format!(r#"{m}, "medium": "hze""#)),
        &["field `medium`", "`fog`", "found `hze`"],
    );
    check(
        &format!(
            r#"{{"camera": {{"position": [0, 0, 1], "look_at": [0, 0, 0], "medium": "smoke"}}, {m}}}"#
        ),
        &["camera.medium", "`fog`", "found `smoke`"],
    );
}

#[test]
fn negative_density_scale() {
    check(
        &media(
            r#"{"name": "s", "type": "grid", "file": "volumes/ramp.vdb", "sigma_s": 1, "density_scale": -2}"#,
        ),
        &["media[0].density_scale", "> 0", "found -2"],
    );
}

fn vdb_error(grid_json: &str, extra: &[(&str, &[u8])]) -> String {
    let ramp = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/volumes/ramp.vdb")).unwrap();
    let mut files: Vec<(&str, &[u8])> = vec![("ramp.vdb", &ramp)];
    files.extend_from_slice(extra);
    let (_d, scene) = temp_scene(&files);
    err_at(&media(grid_json), &scene)
}

#[test]
fn missing_vdb_file() {
    let msg = vdb_error(
        r#"{"name": "s", "type": "grid", "file": "nope.vdb", "sigma_s": 1}"#,
        &[],
    );
    assert!(
        msg.contains("scene.json: field `media[0].file`") && msg.contains("nope.vdb"),
        "{msg}"
    );
    assert!(msg.contains("No such file"), "{msg}");
}

#[test]
fn unknown_grid_name_lists_the_grids() {
    let msg = vdb_error(
        r#"{"name": "s", "type": "grid", "file": "ramp.vdb", "grid": "dens", "sigma_s": 1}"#,
        &[],
    );
    assert!(
        msg.contains("media[0].file") && msg.contains("ramp.vdb"),
        "{msg}"
    );
    assert!(
        msg.contains("no grid named `dens`")
            && msg.contains("`density`")
            && msg.contains("`tiles`"),
        "{msg}"
    );
}

#[test]
fn grid_of_the_wrong_type() {
    let msg = vdb_error(
        r#"{"name": "s", "type": "grid", "file": "ramp.vdb", "grid": "velocity", "sigma_s": 1}"#,
        &[],
    );
    assert!(
        msg.contains("media[0].file") && msg.contains("`velocity`"),
        "{msg}"
    );
    assert!(
        msg.contains("vec3s") && msg.contains("expected a scalar float grid"),
        "{msg}"
    );
}

#[test]
fn truncated_vdb_file() {
    let ramp = std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/volumes/ramp.vdb")).unwrap();
    let cut = &ramp[..3000];
    let msg = vdb_error(
        r#"{"name": "s", "type": "grid", "file": "cut.vdb", "sigma_s": 1}"#,
        &[("cut.vdb", cut)],
    );
    assert!(
        msg.contains("media[0].file") && msg.contains("cut.vdb"),
        "{msg}"
    );
    assert!(
        msg.contains("truncated") && msg.contains("3000 bytes"),
        "{msg}"
    );
}

#[test]
fn media_load_and_nest() {
    // the positive case: a grid medium inside a box in global haze
    let json = with(
        r#""media": [{"name": "haze", "type": "homogeneous", "sigma_s": 0.1},
                     {"name": "smoke", "type": "grid", "file": "volumes/smoke.vdb", "sigma_s": 5, "phase": {"type": "hg", "g": 0.2}}],
           "medium": "haze",
           "shapes": [{"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1], "material": {"type": "null"}, "interior": "smoke"},
                      {"type": "sphere", "material": {"type": "dielectric"}, "interior": "vacuum"}]"#,
    );
    let s = Scene::from_json(&json, &Path::new(env!("CARGO_MANIFEST_DIR")).join("t.json")).unwrap();
    assert_eq!(s.media.len(), 2);
    assert_eq!(s.global_medium, Some(0));
    assert_eq!(s.camera.medium, Some(0));
    let b = s.shapes[0].media.unwrap();
    assert_eq!((b.interior, b.exterior), (Some(1), Some(0)));
    let g = s.shapes[1].media.unwrap();
    assert_eq!((g.interior, g.exterior), (None, Some(0)));
}

/// `volumes/smoke.vdb` with `edit` applied to the bytes of its `density_half` grid's
/// `is_saved_as_half_float` metadata entry (key, type, size, value).
fn smoke_with_half_flag(edit: impl Fn(&mut [u8])) -> Vec<u8> {
    let mut smoke =
        std::fs::read(concat!(env!("CARGO_MANIFEST_DIR"), "/volumes/smoke.vdb")).unwrap();
    let key = b"is_saved_as_half_float";
    let at = smoke
        .windows(key.len())
        .position(|w| w == key)
        .expect("smoke.vdb has the half-float flag");
    // key, then `\x04\0\0\0bool`, then the size `\x01\0\0\0`, then the value byte
    assert_eq!(
        &smoke[at + key.len()..at + key.len() + 8],
        b"\x04\0\0\0bool"
    );
    assert_eq!(smoke[at + key.len() + 12], 1);
    edit(&mut smoke[at..at + key.len() + 13]);
    smoke
}

#[test]
fn vdb_half_float_flag_disagreeing_with_the_grid_type() {
    // once a SIGSEGV inside Blosc: vdb-rs sized its buffers from the flag, not the type
    let key_len = b"is_saved_as_half_float".len();
    let flipped = smoke_with_half_flag(|e| e[key_len + 12] = 0);
    let renamed = smoke_with_half_flag(|e| e[key_len - 1] = b'X');
    for (name, bytes) in [("flipped.vdb", &flipped), ("renamed.vdb", &renamed)] {
        let msg = vdb_error(
            &format!(
                r#"{{"name": "s", "type": "grid", "file": "{name}", "grid": "density_half", "sigma_s": 1}}"#
            ),
            &[(name, bytes)],
        );
        assert!(msg.contains("media[0].file") && msg.contains(name), "{msg}");
        assert!(
            msg.contains("`density_half`")
                && msg.contains("is_saved_as_half_float")
                && msg.contains("is missing or false")
                && msg.contains("half floats"),
            "{msg}"
        );
        // the full-precision grid of the same file still reads
        let json = media(&format!(
            r#"{{"name": "s", "type": "grid", "file": "{name}", "grid": "density", "sigma_s": 1}}"#
        ));
        let (_d, scene) = temp_scene(&[(name, bytes)]);
        Scene::from_json(&json, &scene).unwrap_or_else(|e| panic!("{e}"));
    }
}

fn obj_error(obj: &[u8]) -> String {
    let (_d, scene) = temp_scene(&[("m.obj", obj)]);
    err_at(
        &with(r#""shapes": [{"type": "mesh", "file": "m.obj", "material": {"type": "diffuse"}}]"#),
        &scene,
    )
}

#[test]
fn obj_face_with_a_missing_normal_names_its_line() {
    let msg = obj_error(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf 1//1 2//1 3//7\n");
    assert!(
        msg.contains("shapes[0].file") && msg.contains("m.obj:5:"),
        "{msg}"
    );
    assert!(
        msg.contains("`3//7`") && msg.contains("normal 7") && msg.contains("1..=1"),
        "{msg}"
    );
    // no `vn` at all, and a texture coordinate that does not exist
    let msg = obj_error(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n");
    assert!(
        msg.contains("m.obj:4:") && msg.contains("normal 1"),
        "{msg}"
    );
    let msg = obj_error(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1/2 2/2 3/2\n");
    assert!(
        msg.contains("m.obj:4:") && msg.contains("texture coordinate 2"),
        "{msg}"
    );
    // negative (relative) indices are checked against the statements before the face
    let msg = obj_error(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -4\n");
    assert!(
        msg.contains("m.obj:4:") && msg.contains("vertex -4"),
        "{msg}"
    );
}

#[test]
fn obj_faces_of_one_or_two_vertices_name_their_line() {
    for (face, n) in [("f 1", 1), ("f 1 2", 2), ("f 1 2 # 3", 2)] {
        let obj = format!("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n{face}\n");
        let msg = obj_error(obj.as_bytes());
        assert!(msg.contains("m.obj:5:1"), "{msg}");
        assert!(
            msg.contains("at least 3 vertices") && msg.contains(&format!("found {n}")),
            "{msg}"
        );
    }
    // valid relative indices still load
    let obj = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvn 0 0 1\nf -3//-1 -2//-1 -1//-1\n";
    let (_d, scene) = temp_scene(&[("m.obj", obj)]);
    Scene::from_json(
        &with(r#""shapes": [{"type": "mesh", "file": "m.obj", "material": {"type": "diffuse"}}]"#),
        &scene,
    )
    .unwrap_or_else(|e| panic!("{e}"));
}

#[test]
fn camera_far_out_blames_position_or_look_at_not_up() {
    check(
        r#"{"camera": {"position": [0, 0, 3e38], "look_at": [0, 0, 0]}}"#,
        &["camera.position", "finite length", "[0, 0, 3000000"],
    );
    check(
        r#"{"camera": {"position": [0, 0, 1], "look_at": [-3e38, 0, 0]}}"#,
        &["camera.look_at", "finite length"],
    );
    let msg = err_at(
        r#"{"camera": {"position": [0, 0, 3e38], "look_at": [0, 0, 0]}}"#,
        Path::new("test.json"),
    );
    assert!(!msg.contains("camera.up"), "{msg}");
}

#[test]
fn utf8_byte_order_mark_is_accepted() {
    let (_d, scene) = temp_scene(&[(
        "scene.json",
        "\u{feff}{\"camera\": {\"position\": [0, 0, 5], \"look_at\": [0, 0, 0]}}".as_bytes(),
    )]);
    Scene::load(&scene).unwrap_or_else(|e| panic!("{e}"));
}
