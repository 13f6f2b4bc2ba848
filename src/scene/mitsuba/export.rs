//! The Mitsuba 3 *exporter*: a JSON scene written as a Mitsuba 3 XML scene, for the
//! subset both renderers share, so that the same scene can be rendered by both
//! (`hashbeam export --format mitsuba scene.json -o scene.xml`;
//! `scripts/equal_error.py`, `scripts/mitsuba/compare.py`).
//!
//! The scene is first validated and built as for rendering; the exporter then writes
//! what hashbeam renders, with the conventions of the importer ([`super`], table in
//! `scenes/README.md`, "Mitsuba 3 scenes") read backwards, so that importing the XML
//! gives back the same scene (camera, shapes, materials, lights, media, to `f32`
//! rounding: tests/mitsuba_export.rs):
//!
//! * the camera: `perspective` with `fov_axis="y"` (hashbeam's `fov` is the vertical
//!   full angle) or `orthographic`, `to_world` = hashbeam's camera frame times
//!   diag(-1, 1, -1); the pixel filter as `rfilter` (box, tent; a gaussian only with
//!   Mitsuba's fixed radius of 4 standard deviations); `max_depth` + 1 (Mitsuba counts
//!   path vertices, hashbeam scattering events; unbounded is -1);
//! * quads as `rectangle` with `to_world` columns (u/2, v/2, n, centre), boxes as a
//!   scaled `cube`, meshes by their file path (relative to the XML's directory),
//!   spheres, disks; diffuse and mirror wrapped in `twosided` (hashbeam's reflect on
//!   both sides); an emitter without a material is black diffuse;
//! * `dielectric` with `int_ior` = ior, `ext_ior` = 1; media as `homogeneous` with
//!   `sigma_t = sigma_a + sigma_s`, `albedo = sigma_s / sigma_t`; grid media as
//!   `heterogeneous` with a `.vol` written beside the XML (the voxels hashbeam renders,
//!   padded with one voxel of zeros, placed by the volume's `to_world`); HG `g` as is;
//! * point, spot (hard-edged only), directional and constant environment lights.
//!
//! What Mitsuba cannot render the same way is refused with an error naming the scene
//! file and the field (with `lenient`, a warning instead, and the nearest element is
//! written): a spot's falloff (Mitsuba ramps linearly in angle, hashbeam uses a
//! smoothstep in cosine), two-sided emitters, emissive media, a global medium, grid
//! media with a grey-less `sigma_a + sigma_s`, an environment image (hashbeam looks up
//! its pixels, Mitsuba interpolates them), a gaussian filter of another radius,
//! mirroring transforms. Settings only the photon integrators read, sensors and a
//! light's `medium` are dropped with a note.
//!
//! ```
//! use hashbeam::scene::mitsuba::export_mitsuba;
//! let dir = std::env::temp_dir().join(format!("hashbeam-export-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let out = dir.join("cornell_fog.xml");
//! let done = export_mitsuba("scenes/cornell_fog.json".as_ref(), &out, false).unwrap();
//! assert!(done.notes.iter().any(|n| n.contains("photon")));
//! let back = hashbeam::scene::Scene::load(&out).unwrap();
//! assert_eq!(back.shapes.len(), 9);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```

use super::super::build::Ctx;
use super::super::desc::*;
use super::super::{Scene, parse, read_text};
use crate::camera::{PixelFilter, Projection};
use crate::error::{Error, Result};
use crate::geometry::Shape;
use crate::light::Light;
use crate::material::Material;
use crate::math::{IVec3, Mat3, Mat4, UVec3, Vec3};
use crate::medium::{Medium, Phase};
use crate::spectrum::Rgb;
use crate::volume::vol::{VolGrid, write_vol};
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

/// What an export wrote and what it left out.
#[derive(Clone, Debug, Default)]
pub struct Exported {
    /// One line each: settings dropped (photon-only, sensors) and, with `lenient`,
    /// refusals turned into warnings (`warning:`), each naming the scene file and field.
    pub notes: Vec<String>,
    /// The files written: the XML, then `.vol` grids beside it.
    pub files: Vec<PathBuf>,
}

struct Ex<'a> {
    file: &'a Path,
    lenient: bool,
    notes: Vec<String>,
}

impl Ex<'_> {
    /// Something Mitsuba cannot render the same way: an error, or (lenient) a warning.
    fn refuse(&mut self, field: &str, expected: &str, found: impl std::fmt::Display) -> Result<()> {
        let e = Error::invalid(self.file, field, expected, found);
        if self.lenient {
            self.notes
                .push(format!("warning: {e} (exported approximately: --lenient)"));
            Ok(())
        } else {
            Err(e)
        }
    }

    fn note(&mut self, field: &str, what: &str) {
        self.notes
            .push(format!("{}: field `{field}`: {what}", self.file.display()));
    }
}

/// XML attribute text.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('"', "&quot;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// An id from a name: letters, digits and `_` only, prefixed (ids must be unique).
fn id(prefix: &str, i: usize, name: &str) -> String {
    let clean: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    if clean.is_empty() {
        format!("{prefix}{i}")
    } else {
        format!("{prefix}{i}_{clean}")
    }
}

fn rgb(c: Rgb) -> String {
    format!("{}, {}, {}", c.r, c.g, c.b)
}

fn v3(v: Vec3) -> String {
    format!("{}, {}, {}", v.x, v.y, v.z)
}

/// A `<transform name="to_world">` holding `m` (row-major, as Mitsuba reads it).
fn to_world(m: &Mat4, indent: &str) -> String {
    let rows: Vec<String> = (0..4)
        .flat_map(|r| m.row(r).to_array())
        .map(|x| format!("{x}"))
        .collect();
    format!(
        "{indent}<transform name=\"to_world\">\n{indent}    <matrix value=\"{}\"/>\n{indent}</transform>\n",
        rows.join(" ")
    )
}

/// `target` relative to the directory `base` (both made absolute); absolute when they
/// share no root.
fn relative(target: &Path, base: &Path) -> String {
    let abs = |p: &Path| std::fs::canonicalize(p).or_else(|_| std::path::absolute(p));
    let (Ok(t), Ok(b)) = (abs(target), abs(base)) else {
        return target.display().to_string();
    };
    let tc: Vec<Component> = t.components().collect();
    let bc: Vec<Component> = b.components().collect();
    let common = tc.iter().zip(&bc).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return t.display().to_string();
    }
    let mut r = PathBuf::new();
    for _ in common..bc.len() {
        r.push("..");
    }
    for c in &tc[common..] {
        r.push(c);
    }
    r.to_string_lossy().replace('\\', "/")
}

/// Writes the JSON scene `scene_file` as a Mitsuba 3 XML scene `out` (and the `.vol`
/// files of its grid media beside it). With `lenient`, what Mitsuba cannot render the
/// same way is written approximately, with a warning in [`Exported::notes`].
///
/// The XML declares `<default>` parameters `spp`, `width`, `height` and `max_depth`
/// (Mitsuba's `-D`, hashbeam's `-D`) set to the scene's values, and `seed` (Mitsuba's
/// sampler seed, 0; hashbeam takes `--seed`). The sampler is Mitsuba's `ldsampler`
/// (Owen-scrambled `(0, 2)` points, sample counts rounded up to a power of two), the
/// counterpart of hashbeam's scrambled Sobol pixel positions
/// ([`crate::sampling::pixel_point`]), so that neither renderer gets the better
/// sampler in a comparison.
///
/// # Errors
/// The scene's own load errors; [`Error::Argument`] for a Mitsuba XML input;
/// [`Error::Invalid`] naming the scene file and the field for what Mitsuba cannot
/// render the same way (see the module docs); [`Error::Io`] when a file cannot be
/// written.
pub fn export_mitsuba(scene_file: &Path, out: &Path, lenient: bool) -> Result<Exported> {
    let text = read_text(scene_file)?;
    if super::is_mitsuba(scene_file, &text) {
        return Err(Error::Argument {
            arg: "SCENE".into(),
            expected: "a JSON scene (the exporter writes Mitsuba XML)".into(),
            found: format!("the Mitsuba XML scene {}", scene_file.display()),
        });
    }
    let scene = Scene::from_json(&text, scene_file)?;
    let desc = parse(&text, scene_file)?;
    let dir = scene_file.parent().unwrap_or(Path::new(""));
    let ctx = Ctx {
        file: scene_file,
        dir,
    };
    let out_dir = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let stem = out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into());
    let mut ex = Ex {
        file: scene_file,
        lenient,
        notes: Vec::new(),
    };
    let mut files = vec![out.to_path_buf()];
    let mut x = String::new();
    let w = &mut x;
    let _ = writeln!(
        w,
        "<!-- {} exported by hashbeam {} (hashbeam export, format mitsuba) -->",
        esc(&scene_file.display().to_string()).replace("--", "- -"),
        env!("CARGO_PKG_VERSION")
    );
    let _ = writeln!(w, "<scene version=\"3.0.0\">");

    // ---- render settings
    let st = &scene.settings;
    if st.integrator != Integrator::Path {
        ex.note(
            "render.integrator",
            &format!(
                "`{:?}` exported as Mitsuba's volpath (the photon settings passes, photons, \
                 pass_spp, k, r_max, final_gather, single_scatter are dropped)",
                st.integrator
            )
            .to_lowercase(),
        );
    }
    let max_depth: i64 = if st.max_depth == u32::MAX {
        -1
    } else {
        st.max_depth as i64 + 1
    };
    let cam = &scene.camera;
    let _ = writeln!(w, "    <default name=\"spp\" value=\"{}\"/>", st.spp);
    let _ = writeln!(w, "    <default name=\"width\" value=\"{}\"/>", cam.width);
    let _ = writeln!(w, "    <default name=\"height\" value=\"{}\"/>", cam.height);
    let _ = writeln!(w, "    <default name=\"max_depth\" value=\"{max_depth}\"/>");
    let _ = writeln!(w, "    <default name=\"seed\" value=\"0\"/>");
    let _ = writeln!(
        w,
        "    <integrator type=\"volpath\">\n        <integer name=\"max_depth\" value=\"$max_depth\"/>\n    </integrator>"
    );
    if !desc.sensors.is_empty() {
        ex.note(
            "sensors",
            "measuring instruments are not exported (they are not part of the image)",
        );
    }
    if desc.medium.is_some() {
        ex.refuse(
            "medium",
            "no global medium (Mitsuba has none: give the camera and the shapes' \
             `exterior` the medium instead)",
            format!("`{}`", desc.medium.as_deref().unwrap_or("")),
        )?;
    }

    // ---- media (first: referenced by the sensor and the shapes)
    let media_ids: Vec<String> = scene
        .medium_names
        .iter()
        .enumerate()
        .map(|(i, n)| id("medium", i, n))
        .collect();
    for (i, m) in scene.media.iter().enumerate() {
        let name = &scene.medium_names[i];
        let Some(di) = desc
            .media
            .iter()
            .position(|d| d.name.as_deref() == Some(name.as_str()))
        else {
            continue;
        };
        let field = format!("media[{di}]");
        let d = &desc.media[di];
        medium(
            &mut ex,
            w,
            m,
            d,
            &field,
            &media_ids[i],
            &out_dir,
            &stem,
            &mut files,
        )?;
    }

    // ---- camera
    let _ = writeln!(
        w,
        "    <sensor type=\"{}\">",
        match cam.projection {
            Projection::Perspective => "perspective",
            Projection::Orthographic { .. } => "orthographic",
        }
    );
    let r = cam.rotation;
    let (right, up, back) = (r.x_axis, r.y_axis, r.z_axis);
    let m = match cam.projection {
        Projection::Perspective => {
            let _ = writeln!(w, "        <float name=\"fov\" value=\"{}\"/>", cam.fov_y);
            let _ = writeln!(w, "        <string name=\"fov_axis\" value=\"y\"/>");
            Mat4::from_cols(
                (-right).extend(0.0),
                up.extend(0.0),
                (-back).extend(0.0),
                cam.position.extend(1.0),
            )
        }
        Projection::Orthographic { width } => Mat4::from_cols(
            (-right * (width / 2.0)).extend(0.0),
            (up * (width / 2.0)).extend(0.0),
            (-back).extend(0.0),
            cam.position.extend(1.0),
        ),
    };
    w.push_str(&to_world(&m, "        "));
    let _ = writeln!(
        w,
        "        <sampler type=\"ldsampler\">\n            <integer name=\"sample_count\" value=\"$spp\"/>\n            <integer name=\"seed\" value=\"$seed\"/>\n        </sampler>"
    );
    let _ = writeln!(
        w,
        "        <film type=\"hdrfilm\">\n            <integer name=\"width\" value=\"$width\"/>\n            <integer name=\"height\" value=\"$height\"/>"
    );
    match cam.filter {
        PixelFilter::Box { radius } => {
            if radius != 0.5 {
                ex.refuse(
                    "camera.filter.radius",
                    "a box filter of radius 0.5 (Mitsuba's box is the pixel)",
                    radius,
                )?;
            }
            let _ = writeln!(w, "            <rfilter type=\"box\"/>");
        }
        PixelFilter::Tent { radius } => {
            let _ = writeln!(
                w,
                "            <rfilter type=\"tent\">\n                <float name=\"radius\" value=\"{radius}\"/>\n            </rfilter>"
            );
        }
        PixelFilter::Gaussian { stddev, radius } => {
            if (radius - 4.0 * stddev).abs() > 1e-6 * radius {
                ex.refuse(
                    "camera.filter.radius",
                    "a gaussian filter's radius of 4 stddev (Mitsuba's gaussian reaches 4 \
                     standard deviations, whatever the radius)",
                    format!("{radius} with stddev {stddev}"),
                )?;
            }
            let _ = writeln!(
                w,
                "            <rfilter type=\"gaussian\">\n                <float name=\"stddev\" value=\"{stddev}\"/>\n            </rfilter>"
            );
        }
    }
    let _ = writeln!(w, "        </film>");
    if let Some(mi) = cam.medium {
        let _ = writeln!(w, "        <ref id=\"{}\"/>", media_ids[mi as usize]);
    }
    let _ = writeln!(w, "    </sensor>");

    // ---- materials
    let mat_ids: Vec<String> = scene
        .material_names
        .iter()
        .enumerate()
        .map(|(i, n)| id("mat", i, n))
        .collect();
    for (i, m) in scene.materials.iter().enumerate() {
        let tid = esc(&mat_ids[i]);
        match *m {
            Material::Diffuse { albedo } => {
                let _ = writeln!(
                    w,
                    "    <bsdf type=\"twosided\" id=\"{tid}\">\n        <bsdf type=\"diffuse\">\n            <rgb name=\"reflectance\" value=\"{}\"/>\n        </bsdf>\n    </bsdf>",
                    rgb(albedo)
                );
            }
            Material::Mirror { reflectance } => {
                let _ = writeln!(
                    w,
                    "    <bsdf type=\"twosided\" id=\"{tid}\">\n        <bsdf type=\"conductor\">\n            <string name=\"material\" value=\"none\"/>\n            <rgb name=\"specular_reflectance\" value=\"{}\"/>\n        </bsdf>\n    </bsdf>",
                    rgb(reflectance)
                );
            }
            Material::Dielectric { ior, tint } => {
                let _ = writeln!(
                    w,
                    "    <bsdf type=\"dielectric\" id=\"{tid}\">\n        <float name=\"int_ior\" value=\"{ior}\"/>\n        <float name=\"ext_ior\" value=\"1\"/>\n        <rgb name=\"specular_transmittance\" value=\"{}\"/>\n    </bsdf>",
                    rgb(tint)
                );
            }
            Material::Null => {
                let _ = writeln!(w, "    <bsdf type=\"null\" id=\"{tid}\"/>");
            }
        }
    }

    // ---- shapes
    let geometry = scene.geometry.shapes();
    if geometry.len() != desc.shapes.len() || scene.shapes.len() != desc.shapes.len() {
        return Err(Error::invalid(
            scene_file,
            "shapes",
            "one built shape per shape of the file",
            format!(
                "{} built, {} in the file",
                geometry.len(),
                desc.shapes.len()
            ),
        ));
    }
    for (i, s) in desc.shapes.iter().enumerate() {
        let field = format!("shapes[{i}]");
        let info = &scene.shapes[i];
        let _ = writeln!(w, "    <!-- {} -->", esc(&info.name).replace("--", "- -"));
        let flip = s.flip_normals == Some(true);
        let affine = |ex: &mut Ex| -> Result<Mat4> {
            let m = ctx.transform(&s.transform, &format!("{field}.transform"))?;
            if Mat3::from_mat4(m).determinant() < 0.0 {
                ex.refuse(
                    &format!("{field}.transform"),
                    "a transform without mirroring (positive determinant: Mitsuba and \
                     hashbeam orient mirrored surfaces differently)",
                    "a mirroring transform",
                )?;
            }
            Ok(m)
        };
        let mut body = String::new();
        let kind = match (&s.kind, &geometry[i]) {
            (ShapeType::Quad, _) => {
                let m = affine(&mut ex)?;
                let (c, u, v) = (
                    Vec3::from(s.corner.unwrap_or_default()),
                    Vec3::from(s.edge_u.unwrap_or_default()),
                    Vec3::from(s.edge_v.unwrap_or_default()),
                );
                let q = Mat4::from_cols(
                    (u / 2.0).extend(0.0),
                    (v / 2.0).extend(0.0),
                    u.cross(v).normalize().extend(0.0),
                    (c + (u + v) / 2.0).extend(1.0),
                );
                body.push_str(&to_world(&(m * q), "        "));
                "rectangle"
            }
            (ShapeType::Box, _) => {
                let m = affine(&mut ex)?;
                let (lo, hi) = (
                    Vec3::from(s.min.unwrap_or_default()),
                    Vec3::from(s.max.unwrap_or_default()),
                );
                let b = Mat4::from_translation((lo + hi) / 2.0) * Mat4::from_scale((hi - lo) / 2.0);
                body.push_str(&to_world(&(m * b), "        "));
                "cube"
            }
            (ShapeType::Mesh, _) => {
                let m = affine(&mut ex)?;
                let file = ctx.resolve(s.file.as_deref().unwrap_or_default());
                let is_ply = file
                    .extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
                let _ = writeln!(
                    body,
                    "        <string name=\"filename\" value=\"{}\"/>",
                    esc(&relative(&file, &out_dir))
                );
                // hashbeam: the file's normals if any, else flat (face_normals unset);
                // Mitsuba: the file's normals if any, else smooth ones computed
                let file_normals = if is_ply {
                    crate::geometry::TriangleMesh::load_ply(&file)
                } else {
                    crate::geometry::TriangleMesh::load_obj(&file)
                }
                .map(|m| m.has_normals())
                .unwrap_or(false);
                let face = match s.face_normals {
                    Some(f) => {
                        if !f && file_normals {
                            ex.refuse(
                                &format!("{field}.face_normals"),
                                "face_normals true or unset for a file with vertex normals \
                                 (hashbeam recomputes them with false, Mitsuba keeps the \
                                 file's)",
                                "false",
                            )?;
                        }
                        f
                    }
                    None => !file_normals,
                };
                let _ = writeln!(
                    body,
                    "        <boolean name=\"face_normals\" value=\"{face}\"/>"
                );
                body.push_str(&to_world(&m, "        "));
                if is_ply { "ply" } else { "obj" }
            }
            (ShapeType::Sphere, Shape::Sphere(sp)) => {
                let _ = writeln!(
                    body,
                    "        <point name=\"center\" value=\"{}\"/>\n        <float name=\"radius\" value=\"{}\"/>",
                    v3(sp.center),
                    sp.radius
                );
                "sphere"
            }
            (ShapeType::Disk, Shape::Disk(d)) => {
                let n = d.normal;
                let t = n.any_orthonormal_vector();
                let b = n.cross(t);
                let m = Mat4::from_cols(
                    (t * d.radius).extend(0.0),
                    (b * d.radius).extend(0.0),
                    (n * d.radius).extend(0.0),
                    d.center.extend(1.0),
                );
                body.push_str(&to_world(&m, "        "));
                "disk"
            }
            _ => {
                return Err(Error::invalid(
                    scene_file,
                    field,
                    "a built shape of the file's type",
                    "another",
                ));
            }
        };
        if flip && matches!(s.kind, ShapeType::Quad | ShapeType::Box | ShapeType::Mesh) {
            body.push_str("        <boolean name=\"flip_normals\" value=\"true\"/>\n");
        }
        let _ = writeln!(
            body,
            "        <ref id=\"{}\"/>",
            esc(&mat_ids[info.material as usize])
        );
        if let Some(li) = info.light
            && let Light::Area {
                radiance,
                two_sided,
                ..
            } = &scene.lights[li as usize]
        {
            if *two_sided {
                ex.refuse(
                    &format!("{field}.two_sided"),
                    "a one-sided emitter (Mitsuba's area emitters emit on the front only)",
                    "true",
                )?;
            }
            let _ = writeln!(
                body,
                "        <emitter type=\"area\">\n            <rgb name=\"radiance\" value=\"{}\"/>\n        </emitter>",
                rgb(*radiance)
            );
        }
        if let Some(mi) = info.media {
            for (side, m) in [("interior", mi.interior), ("exterior", mi.exterior)] {
                if let Some(m) = m {
                    let _ = writeln!(
                        body,
                        "        <ref name=\"{side}\" id=\"{}\"/>",
                        esc(&media_ids[m as usize])
                    );
                }
            }
        }
        let _ = write!(w, "    <shape type=\"{kind}\">\n{body}    </shape>\n");
    }

    // ---- lights of `lights` (area lights went with their shapes)
    for (i, l) in desc.lights.iter().enumerate() {
        let field = format!("lights[{i}]");
        if l.medium.is_some() {
            ex.note(
                &format!("{field}.medium"),
                "dropped (it places photon emission only; Mitsuba's volpath tracks the \
                 medium from the camera)",
            );
        }
        match &scene.lights[i] {
            Light::Point {
                position,
                intensity,
            } => {
                let _ = writeln!(
                    w,
                    "    <emitter type=\"point\">\n        <point name=\"position\" value=\"{}\"/>\n        <rgb name=\"intensity\" value=\"{}\"/>\n    </emitter>",
                    v3(*position),
                    rgb(*intensity)
                );
            }
            Light::Spot {
                position,
                frame,
                intensity,
                cos_total,
                cos_falloff_start,
            } => {
                let cutoff = (*cos_total as f64).clamp(-1.0, 1.0).acos().to_degrees();
                let beam = (*cos_falloff_start as f64)
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees();
                if cos_falloff_start != cos_total {
                    ex.refuse(
                        &format!("{field}.falloff_start"),
                        "a hard-edged spot (falloff_start equal to cone_angle): between the \
                         two angles Mitsuba's spot ramps linearly in angle, hashbeam's \
                         follows a smoothstep in cosine",
                        format!("falloff_start {beam:.4} with cone_angle {cutoff:.4} degrees"),
                    )?;
                }
                let m = Mat4::from_cols(
                    frame.s.extend(0.0),
                    frame.t.extend(0.0),
                    frame.n.extend(0.0),
                    position.extend(1.0),
                );
                let _ = write!(
                    w,
                    "    <emitter type=\"spot\">\n        <rgb name=\"intensity\" value=\"{}\"/>\n        <float name=\"cutoff_angle\" value=\"{}\"/>\n        <float name=\"beam_width\" value=\"{}\"/>\n{}    </emitter>\n",
                    rgb(*intensity),
                    cutoff as f32,
                    beam as f32,
                    to_world(&m, "        ")
                );
            }
            Light::Directional {
                direction,
                irradiance,
                ..
            } => {
                let _ = writeln!(
                    w,
                    "    <emitter type=\"directional\">\n        <vector name=\"direction\" value=\"{}\"/>\n        <rgb name=\"irradiance\" value=\"{}\"/>\n    </emitter>",
                    v3(*direction),
                    rgb(*irradiance)
                );
            }
            Light::Environment(_) => {
                if let Some(f) = &l.file {
                    ex.refuse(
                        &format!("{field}.file"),
                        "a constant environment (`radiance`): hashbeam looks up an \
                         environment image's pixels where Mitsuba's envmap interpolates \
                         them, and their row conventions differ (README.md, \"Mitsuba 3 \
                         scenes\")",
                        format!("`{f}`"),
                    )?;
                    let m = ctx.transform(&l.transform, &format!("{field}.transform"))?;
                    let _ = write!(
                        w,
                        "    <emitter type=\"envmap\">\n        <string name=\"filename\" value=\"{}\"/>\n        <float name=\"scale\" value=\"{}\"/>\n{}    </emitter>\n",
                        esc(&relative(&ctx.resolve(f), &out_dir)),
                        l.scale.unwrap_or(1.0),
                        to_world(&m, "        ")
                    );
                } else {
                    let c = l.radiance.map(|t| t.0).unwrap_or([1.0; 3]);
                    let _ = writeln!(
                        w,
                        "    <emitter type=\"constant\">\n        <rgb name=\"radiance\" value=\"{}\"/>\n    </emitter>",
                        rgb(Rgb::new(c[0], c[1], c[2]))
                    );
                }
            }
            Light::Area { .. } => {}
        }
    }
    let _ = writeln!(w, "</scene>");
    std::fs::write(out, x).map_err(|e| Error::io(out, e))?;
    Ok(Exported {
        notes: ex.notes,
        files,
    })
}

/// One `<medium>`: homogeneous, or heterogeneous with a `.vol` beside the XML.
#[allow(clippy::too_many_arguments)]
fn medium(
    ex: &mut Ex,
    w: &mut String,
    m: &Medium,
    d: &MediumDesc,
    field: &str,
    mid: &str,
    out_dir: &Path,
    stem: &str,
    files: &mut Vec<PathBuf>,
) -> Result<()> {
    if d.emission.is_some() || d.emission_grid.is_some() {
        let f = if d.emission_grid.is_some() {
            "emission_grid"
        } else {
            "emission"
        };
        ex.refuse(
            &format!("{field}.{f}"),
            "a medium without emission (Mitsuba 3's volpath renders no emissive media)",
            "an emission",
        )?;
    }
    let phase = match m.phase() {
        Phase::Isotropic => "        <phase type=\"isotropic\"/>\n".to_string(),
        Phase::HenyeyGreenstein { g } => format!(
            "        <phase type=\"hg\">\n            <float name=\"g\" value=\"{g}\"/>\n        </phase>\n"
        ),
    };
    let t = |v: Option<Triple>| {
        v.map(|t| Rgb::new(t.0[0], t.0[1], t.0[2]))
            .unwrap_or(Rgb::BLACK)
    };
    let (sa, ss) = (t(d.sigma_a), t(d.sigma_s));
    let st = sa + ss;
    let albedo = Rgb::new(
        if st.r > 0.0 { ss.r / st.r } else { 0.0 },
        if st.g > 0.0 { ss.g / st.g } else { 0.0 },
        if st.b > 0.0 { ss.b / st.b } else { 0.0 },
    );
    match m.density() {
        None => {
            let _ = write!(
                w,
                "    <medium type=\"homogeneous\" id=\"{}\">\n        <rgb name=\"albedo\" value=\"{}\"/>\n        <rgb name=\"sigma_t\" value=\"{}\"/>\n        <float name=\"scale\" value=\"1\"/>\n{phase}    </medium>\n",
                esc(mid),
                rgb(albedo),
                rgb(st)
            );
        }
        Some(grid) => {
            if st.r != st.g || st.g != st.b {
                ex.refuse(
                    &format!("{field}.sigma_s"),
                    "the same sigma_a + sigma_s in every channel for a grid medium (the \
                     exported grid is Mitsuba's scalar sigma_t)",
                    format!("[{}, {}, {}]", st.r, st.g, st.b),
                )?;
            }
            let scale = st.r.max(st.g).max(st.b) * d.density_scale.unwrap_or(1.0);
            // every voxel the density can reach (its trilinear support), padded with one
            // voxel of zeros: Mitsuba clamps at the box, so the field falls to 0 at the
            // same half voxel outside as hashbeam's
            let (slo, shi) = grid.support();
            let lo = slo.floor().as_ivec3() - IVec3::ONE;
            let hi = shi.ceil().as_ivec3() + IVec3::ONE;
            let n = (hi - lo + IVec3::ONE).as_uvec3();
            let mut values = Vec::with_capacity((n.x * n.y * n.z) as usize);
            for k in 0..n.z as i32 {
                for j in 0..n.y as i32 {
                    for i in 0..n.x as i32 {
                        let p = lo + IVec3::new(i, j, k);
                        let pad = p.cmple(lo).any() || p.cmpge(hi).any();
                        values.push(if pad { 0.0 } else { grid.voxel(p) });
                    }
                }
            }
            // vol cell i sits at (i + 0.5) / n of the unit cube: index lo + i
            let place = grid.index_to_world()
                * Mat4::from_translation(lo.as_vec3() - Vec3::splat(0.5))
                * Mat4::from_scale(n.as_vec3());
            let name = format!("{stem}_{mid}.vol");
            let path = out_dir.join(&name);
            write_vol(
                &path,
                &VolGrid {
                    dims: UVec3::new(n.x, n.y, n.z),
                    bounds: crate::math::Aabb {
                        min: Vec3::ZERO,
                        max: Vec3::ONE,
                    },
                    values,
                },
            )?;
            files.push(path);
            let _ = write!(
                w,
                "    <medium type=\"heterogeneous\" id=\"{}\">\n        <rgb name=\"albedo\" value=\"{}\"/>\n        <float name=\"scale\" value=\"{scale}\"/>\n        <volume type=\"gridvolume\" name=\"sigma_t\">\n            <string name=\"filename\" value=\"{}\"/>\n{}        </volume>\n{phase}    </medium>\n",
                esc(mid),
                rgb(albedo),
                esc(&name),
                to_world(&place, "            ")
            );
        }
    }
    Ok(())
}
