//! Validation: from a [`SceneDesc`] to a runtime [`Scene`]. Every check names the
//! file, the field path (`shapes[3].radius`), what is allowed and what was found.

use super::desc::*;
use super::{LightMedium, MediumInterface, RenderSettings, Scene, ShapeInfo, VolumeEmitter, rules};
use crate::camera::{Camera, PixelFilter};
use crate::error::{Error, Result};
use crate::film::read_exr;
use crate::geometry::{ConvexHull, Disk, Geometry, Shape, Sphere, TriangleMesh};
use crate::light::{Environment, Light, LightSampler, LightSelector};
use crate::material::Material;
use crate::math::{Aabb, Frame, Mat3, Mat4, Vec2, Vec3, Vec4};
use crate::medium::{Emission, Medium, Phase};
use crate::sensor::{Patch, Sensor, SensorKind};
use crate::spectrum::Rgb;
use crate::volume::DensityGrid;
use crate::volume::vol::VolPlacement;
use std::fmt::Display;
use std::path::{Path, PathBuf};

/// Default vertical field of view (degrees).
pub const DEFAULT_FOV: f32 = 40.0;
/// Default resolution.
pub const DEFAULT_RESOLUTION: [u32; 2] = [512, 512];
/// Largest width or height.
pub const MAX_RESOLUTION: u32 = 32768;
/// Default samples per pixel.
pub const DEFAULT_SPP: u32 = 64;
/// Default largest number of scattering events on a path.
pub const DEFAULT_MAX_DEPTH: u32 = 64;
/// Default spot cone half angle (degrees).
pub const DEFAULT_CONE_ANGLE: f32 = 30.0;

pub(super) struct Ctx<'a> {
    pub file: &'a Path,
    pub dir: &'a Path,
}

fn fmt_v(v: &[f32]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x}")).collect();
    format!("[{}]", parts.join(", "))
}

fn list(names: &[&str]) -> String {
    names
        .iter()
        .map(|n| format!("`{n}`"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Ctx<'_> {
    pub fn invalid(
        &self,
        field: impl Into<String>,
        expected: impl Into<String>,
        found: impl Display,
    ) -> Error {
        Error::invalid(self.file, field, expected, found)
    }

    fn num(&self, v: f32, field: &str) -> Result<f32> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(field, "a finite number", v))
        }
    }

    fn vec3(&self, v: [f32; 3], field: &str) -> Result<Vec3> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(Vec3::from(v))
        } else {
            Err(self.invalid(field, "three finite numbers", fmt_v(&v)))
        }
    }

    fn dir3(&self, v: [f32; 3], field: &str) -> Result<Vec3> {
        let d = self.vec3(v, field)?;
        let n = d.normalize_or_zero();
        if n == Vec3::ZERO || !n.is_finite() {
            return Err(self.invalid(field, "a non-zero direction", fmt_v(&v)));
        }
        Ok(n)
    }

    /// An RGB value with every channel finite and in `[lo, hi]` (`hi = None`: no bound).
    fn rgb(&self, t: Triple, field: &str, lo: f32, hi: Option<f32>) -> Result<Rgb> {
        let ok =
            t.0.iter()
                .all(|x| x.is_finite() && *x >= lo && hi.is_none_or(|h| *x <= h));
        if ok {
            return Ok(Rgb::from(t.0));
        }
        let expected = match hi {
            Some(h) => format!("a number or 3 numbers in [{lo}, {h}]"),
            None => format!("a number or 3 finite numbers >= {lo}"),
        };
        Err(self.invalid(field, expected, fmt_v(&t.0)))
    }

    /// Rejects fields the element's type does not take.
    fn only(
        &self,
        base: &str,
        kind: &str,
        present: &[(&str, bool)],
        allowed: &[&str],
    ) -> Result<()> {
        for (name, is) in present {
            if *is && !allowed.contains(name) {
                return Err(self.invalid(
                    format!("{base}.{name}"),
                    format!("only the fields of a {kind} ({})", list(allowed)),
                    format!("`{name}`"),
                ));
            }
        }
        Ok(())
    }

    fn require<T: Copy>(&self, v: Option<T>, field: &str, what: &str) -> Result<T> {
        v.ok_or_else(|| self.invalid(field, what.to_string(), "nothing (the field is missing)"))
    }

    /// Resolves a path relative to the scene file's directory.
    pub fn resolve(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.dir.join(p)
        }
    }

    fn matrix(&self, m: &[f32], field: &str) -> Result<Mat4> {
        if m.len() != 16 {
            return Err(self.invalid(
                field,
                "16 numbers (a 4x4 matrix, row-major)",
                format!("{} numbers", m.len()),
            ));
        }
        if !m.iter().all(|x| x.is_finite()) {
            return Err(self.invalid(field, "16 finite numbers", fmt_v(m)));
        }
        let mut a = [0.0f32; 16];
        a.copy_from_slice(m);
        // row-major in the file, column-major in glam
        Ok(Mat4::from_cols_array(&a).transpose())
    }

    /// A shape's, medium's or light's `transform` as a matrix (also read by the Mitsuba
    /// exporter).
    pub(super) fn transform(&self, t: &Option<TransformDesc>, field: &str) -> Result<Mat4> {
        let Some(t) = t else {
            return Ok(Mat4::IDENTITY);
        };
        let m = if let Some(m) = &t.matrix {
            if t.translate.is_some() || t.rotate.is_some() || t.scale.is_some() {
                return Err(self.invalid(
                    format!("{field}.matrix"),
                    "either `matrix` or `translate` / `rotate` / `scale`",
                    "both",
                ));
            }
            let m = self.matrix(m, &format!("{field}.matrix"))?;
            if m.row(3) != Vec4::new(0.0, 0.0, 0.0, 1.0) {
                return Err(self.invalid(
                    format!("{field}.matrix"),
                    "an affine matrix (last row 0 0 0 1)",
                    fmt_v(&m.row(3).to_array()),
                ));
            }
            m
        } else {
            let s = match t.scale {
                Some(s) => {
                    let f = format!("{field}.scale");
                    let v = self.vec3(s.0, &f)?;
                    if v.cmpeq(Vec3::ZERO).any() {
                        return Err(self.invalid(f, "non-zero scale factors", fmt_v(&s.0)));
                    }
                    v
                }
                None => Vec3::ONE,
            };
            let r = match t.rotate {
                Some(r) => {
                    let v = self.vec3(r, &format!("{field}.rotate"))?;
                    Mat4::from_rotation_z(v.z.to_radians())
                        * Mat4::from_rotation_y(v.y.to_radians())
                        * Mat4::from_rotation_x(v.x.to_radians())
                }
                None => Mat4::IDENTITY,
            };
            let tr = match t.translate {
                Some(v) => self.vec3(v, &format!("{field}.translate"))?,
                None => Vec3::ZERO,
            };
            Mat4::from_translation(tr) * r * Mat4::from_scale(s)
        };
        let det = Mat3::from_mat4(m).determinant();
        if !det.is_finite() || det.abs() <= 1e-12 {
            return Err(self.invalid(
                field,
                "an invertible transform",
                format!("determinant {det}"),
            ));
        }
        Ok(m)
    }

    /// The uniform scale of a similarity transform, or an error for shapes that keep
    /// their analytic form (spheres, disks).
    fn similarity_scale(&self, m: &Mat4, field: &str, kind: &str) -> Result<f32> {
        let m3 = Mat3::from_mat4(*m);
        let (a, b, c) = (m3.x_axis, m3.y_axis, m3.z_axis);
        let (la, lb, lc) = (a.length(), b.length(), c.length());
        let s = (la + lb + lc) / 3.0;
        let tol = 1e-4 * s * s;
        let uniform =
            (la - s).abs() <= 1e-4 * s && (lb - s).abs() <= 1e-4 * s && (lc - s).abs() <= 1e-4 * s;
        let orthogonal = a.dot(b).abs() <= tol && b.dot(c).abs() <= tol && a.dot(c).abs() <= tol;
        if uniform && orthogonal {
            Ok(s)
        } else {
            Err(self.invalid(
                field,
                format!("a translation, rotation and uniform scale for a {kind}"),
                format!("axis scales {la}, {lb}, {lc} (non-uniform scale or shear)"),
            ))
        }
    }
}

struct Materials {
    list: Vec<Material>,
    names: Vec<String>,
}

impl Materials {
    fn lookup(&self, ctx: &Ctx, name: &str, field: &str) -> Result<u32> {
        if let Some(i) = self.names.iter().position(|n| n == name) {
            return Ok(i as u32);
        }
        let known: Vec<&str> = self
            .names
            .iter()
            .filter(|n| !n.is_empty())
            .map(|s| s.as_str())
            .collect();
        let expected = if known.is_empty() {
            "the name of a material defined in `materials` (there are none)".to_string()
        } else {
            format!("one of the materials {}", list(&known))
        };
        Err(ctx.invalid(field, expected, format!("`{name}`")))
    }
}

fn build_material(ctx: &Ctx, m: &MaterialDesc, field: &str) -> Result<Material> {
    let present = [
        ("albedo", m.albedo.is_some()),
        ("reflectance", m.reflectance.is_some()),
        ("ior", m.ior.is_some()),
        ("tint", m.tint.is_some()),
    ];
    Ok(match m.kind {
        MaterialType::Diffuse => {
            ctx.only(field, "diffuse material", &present, &["albedo"])?;
            let albedo = match m.albedo {
                Some(a) => ctx.rgb(a, &format!("{field}.albedo"), 0.0, Some(1.0))?,
                None => Rgb::splat(0.5),
            };
            Material::Diffuse { albedo }
        }
        MaterialType::Mirror => {
            ctx.only(field, "mirror material", &present, &["reflectance"])?;
            let reflectance = match m.reflectance {
                Some(a) => ctx.rgb(a, &format!("{field}.reflectance"), 0.0, Some(1.0))?,
                None => Rgb::WHITE,
            };
            Material::Mirror { reflectance }
        }
        MaterialType::Dielectric => {
            ctx.only(field, "dielectric material", &present, &["ior", "tint"])?;
            let ior = match m.ior {
                Some(v) => {
                    let f = format!("{field}.ior");
                    let v = ctx.num(v, &f)?;
                    if v <= 0.0 {
                        return Err(ctx.invalid(f, "an index of refraction > 0", v));
                    }
                    v
                }
                None => 1.5,
            };
            let tint = match m.tint {
                Some(a) => ctx.rgb(a, &format!("{field}.tint"), 0.0, Some(1.0))?,
                None => Rgb::WHITE,
            };
            Material::Dielectric { ior, tint }
        }
        MaterialType::Null => {
            ctx.only(field, "null material", &present, &[])?;
            Material::Null
        }
    })
}

fn build_shape(ctx: &Ctx, s: &ShapeDesc, field: &str) -> Result<Shape> {
    let present = [
        ("file", s.file.is_some()),
        ("corner", s.corner.is_some()),
        ("edge_u", s.edge_u.is_some()),
        ("edge_v", s.edge_v.is_some()),
        ("min", s.min.is_some()),
        ("max", s.max.is_some()),
        ("center", s.center.is_some()),
        ("radius", s.radius.is_some()),
        ("normal", s.normal.is_some()),
        ("face_normals", s.face_normals.is_some()),
    ];
    let f = |name: &str| format!("{field}.{name}");
    let m = ctx.transform(&s.transform, &f("transform"))?;
    let flip = s.flip_normals.unwrap_or(false);
    let shape = build_shape_kind(ctx, s, field, &present, &m)?;
    Ok(match shape {
        Shape::Mesh(mut mesh) if flip => {
            mesh.flip();
            Shape::Mesh(mesh)
        }
        Shape::Disk(d) if flip => Shape::Disk(Disk {
            normal: -d.normal,
            ..d
        }),
        Shape::Sphere(_) if flip => {
            return Err(ctx.invalid(
                f("flip_normals"),
                "no `flip_normals` on a sphere (its normal points outwards; swap \
                 `interior` and `exterior` instead)",
                "true",
            ));
        }
        other => other,
    })
}

fn build_shape_kind(
    ctx: &Ctx,
    s: &ShapeDesc,
    field: &str,
    present: &[(&str, bool)],
    m: &Mat4,
) -> Result<Shape> {
    let f = |name: &str| format!("{field}.{name}");
    let m = *m;
    match s.kind {
        ShapeType::Mesh => {
            ctx.only(field, "mesh", present, &["file", "face_normals"])?;
            let file = s.file.as_deref().ok_or_else(|| {
                ctx.invalid(
                    f("file"),
                    "the path of an OBJ or PLY file",
                    "nothing (the field is missing)",
                )
            })?;
            let path = ctx.resolve(file);
            let is_ply = path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("ply"));
            let loaded = if is_ply {
                TriangleMesh::load_ply(&path)
            } else {
                TriangleMesh::load_obj(&path)
            };
            let mut mesh = loaded.map_err(|e| Error::Within {
                file: ctx.file.to_path_buf(),
                field: f("file"),
                source: Box::new(e),
            })?;
            match s.face_normals {
                Some(true) => mesh.drop_normals(),
                Some(false) => mesh.compute_vertex_normals(),
                None => {}
            }
            mesh.transform(&m);
            Ok(Shape::Mesh(mesh))
        }
        ShapeType::Quad => {
            ctx.only(field, "quad", present, &["corner", "edge_u", "edge_v"])?;
            let corner = ctx.vec3(
                ctx.require(s.corner, &f("corner"), "a corner [x, y, z]")?,
                &f("corner"),
            )?;
            let eu = ctx.vec3(
                ctx.require(s.edge_u, &f("edge_u"), "an edge vector [x, y, z]")?,
                &f("edge_u"),
            )?;
            let ev = ctx.vec3(
                ctx.require(s.edge_v, &f("edge_v"), "an edge vector [x, y, z]")?,
                &f("edge_v"),
            )?;
            let n = eu.cross(ev);
            if n.length_squared() <= 0.0 {
                return Err(ctx.invalid(
                    f("edge_v"),
                    "an edge not parallel to `edge_u` (a quad with area)",
                    format!("{} and {}", fmt_v(&eu.to_array()), fmt_v(&ev.to_array())),
                ));
            }
            let mut mesh = TriangleMesh::quad(corner, eu, ev);
            mesh.transform(&m);
            Ok(Shape::Mesh(mesh))
        }
        ShapeType::Box => {
            ctx.only(field, "box", present, &["min", "max"])?;
            let lo = ctx.vec3(
                ctx.require(s.min, &f("min"), "a lower corner [x, y, z]")?,
                &f("min"),
            )?;
            let hi = ctx.vec3(
                ctx.require(s.max, &f("max"), "an upper corner [x, y, z]")?,
                &f("max"),
            )?;
            if !lo.cmplt(hi).all() {
                return Err(ctx.invalid(
                    f("max"),
                    format!(
                        "every coordinate greater than `min` {}",
                        fmt_v(&lo.to_array())
                    ),
                    fmt_v(&hi.to_array()),
                ));
            }
            let mut mesh = TriangleMesh::cuboid(lo, hi);
            mesh.transform(&m);
            Ok(Shape::Mesh(mesh))
        }
        ShapeType::Sphere => {
            ctx.only(field, "sphere", present, &["center", "radius"])?;
            let c = ctx.vec3(s.center.unwrap_or([0.0; 3]), &f("center"))?;
            let r = ctx.num(s.radius.unwrap_or(1.0), &f("radius"))?;
            if r <= 0.0 {
                return Err(ctx.invalid(f("radius"), "a radius > 0", r));
            }
            let k = ctx.similarity_scale(&m, &f("transform"), "sphere")?;
            Ok(Shape::Sphere(Sphere {
                center: m.transform_point3(c),
                radius: r * k,
            }))
        }
        ShapeType::Disk => {
            ctx.only(field, "disk", present, &["center", "radius", "normal"])?;
            let c = ctx.vec3(s.center.unwrap_or([0.0; 3]), &f("center"))?;
            let n = ctx.dir3(s.normal.unwrap_or([0.0, 1.0, 0.0]), &f("normal"))?;
            let r = ctx.num(s.radius.unwrap_or(1.0), &f("radius"))?;
            if r <= 0.0 {
                return Err(ctx.invalid(f("radius"), "a radius > 0", r));
            }
            let k = ctx.similarity_scale(&m, &f("transform"), "disk")?;
            let n_mat = Mat3::from_mat4(m).inverse().transpose();
            Ok(Shape::Disk(Disk {
                center: m.transform_point3(c),
                normal: (n_mat * n).normalize(),
                radius: r * k,
            }))
        }
    }
}

/// The reserved medium name meaning "no medium".
pub const VACUUM: &str = "vacuum";

struct Media {
    list: Vec<Medium>,
    names: Vec<String>,
}

impl Media {
    /// Resolves a medium name (`vacuum` is no medium).
    fn lookup(&self, ctx: &Ctx, name: &str, field: &str) -> Result<Option<u32>> {
        if name == VACUUM {
            return Ok(None);
        }
        if let Some(i) = self.names.iter().position(|n| n == name) {
            return Ok(Some(i as u32));
        }
        let mut known: Vec<&str> = self.names.iter().map(|s| s.as_str()).collect();
        known.push(VACUUM);
        Err(ctx.invalid(
            field,
            format!("one of the media {} (defined in `media`)", list(&known)),
            format!("`{name}`"),
        ))
    }
}

fn build_phase(ctx: &Ctx, p: &Option<PhaseDesc>, field: &str) -> Result<Phase> {
    let Some(p) = p else {
        return Ok(Phase::Isotropic);
    };
    match p.kind {
        PhaseType::Isotropic => {
            if p.g.is_some() {
                return Err(ctx.invalid(
                    format!("{field}.g"),
                    "no `g` for an isotropic phase function (use \"type\": \"hg\")",
                    "`g`",
                ));
            }
            Ok(Phase::Isotropic)
        }
        PhaseType::Hg => {
            let f = format!("{field}.g");
            let g = ctx.require(p.g, &f, "the mean cosine g in (-1, 1)")?;
            if !(g.is_finite() && g.abs() < 1.0) {
                return Err(ctx.invalid(f, "a mean cosine g in (-1, 1)", g));
            }
            Phase::henyey_greenstein(g).map_err(|e| e.in_field(ctx.file, field))
        }
    }
}

fn build_medium(ctx: &Ctx, m: &MediumDesc, field: &str) -> Result<Medium> {
    let f = |name: &str| format!("{field}.{name}");
    let sigma_a = match m.sigma_a {
        Some(t) => ctx.rgb(t, &f("sigma_a"), 0.0, None)?,
        None => Rgb::BLACK,
    };
    let sigma_s = match m.sigma_s {
        Some(t) => ctx.rgb(t, &f("sigma_s"), 0.0, None)?,
        None => Rgb::BLACK,
    };
    if (sigma_a + sigma_s).is_black() {
        return Err(ctx.invalid(
            f("sigma_s"),
            "`sigma_a` or `sigma_s` above 0 in some channel (a medium that does something)",
            "both zero",
        ));
    }
    let phase = build_phase(ctx, &m.phase, &f("phase"))?;
    let present = [
        ("file", m.file.is_some()),
        ("grid", m.grid.is_some()),
        ("density_scale", m.density_scale.is_some()),
        ("transform", m.transform.is_some()),
        ("emission_grid", m.emission_grid.is_some()),
        ("emission_mode", m.emission_mode.is_some()),
        ("unit_cube", m.unit_cube.is_some()),
    ];
    let le = match m.emission {
        Some(t) => Some(ctx.rgb(t, &f("emission"), 0.0, Some(crate::medium::MAX_COEFFICIENT))?),
        None => None,
    };
    let emitting = |medium: Medium, emission: Option<Emission>| match emission {
        Some(e) => medium
            .with_emission(e)
            .map_err(|e| e.in_field(ctx.file, field)),
        None => Ok(medium),
    };
    match m.kind {
        MediumType::Homogeneous => {
            ctx.only(field, "homogeneous medium", &present, &[])?;
            let medium = Medium::homogeneous(sigma_a, sigma_s, phase)
                .map_err(|e| e.in_field(ctx.file, field))?;
            emitting(medium, le.map(Emission::Constant))
        }
        MediumType::Grid => {
            ctx.only(
                field,
                "grid medium",
                &present,
                &[
                    "file",
                    "grid",
                    "density_scale",
                    "transform",
                    "emission_grid",
                    "emission_mode",
                    "unit_cube",
                ],
            )?;
            if m.emission_mode.is_some() && m.emission_grid.is_none() {
                return Err(ctx.invalid(
                    f("emission_mode"),
                    "`emission_mode` only together with `emission_grid`",
                    "no `emission_grid`",
                ));
            }
            let file = m.file.as_deref().ok_or_else(|| {
                ctx.invalid(
                    f("file"),
                    "the path of an OpenVDB (.vdb) or Mitsuba (.vol) file",
                    "nothing (the field is missing)",
                )
            })?;
            let scale = ctx.num(m.density_scale.unwrap_or(1.0), &f("density_scale"))?;
            if scale <= 0.0 {
                return Err(ctx.invalid(f("density_scale"), "a factor > 0", scale));
            }
            let transform = ctx.transform(&m.transform, &f("transform"))?;
            let path = ctx.resolve(file);
            let is_vol = path
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("vol"));
            let loaded = if is_vol {
                if m.grid.is_some() {
                    return Err(ctx.invalid(
                        f("grid"),
                        "no `grid` for a .vol file (it holds one unnamed grid)",
                        "a grid name",
                    ));
                }
                if m.emission_grid.is_some() {
                    return Err(ctx.invalid(
                        f("emission_grid"),
                        "no `emission_grid` for a .vol file (it holds one unnamed grid; \
                         use an OpenVDB file with a temperature or flame grid)",
                        "a grid name",
                    ));
                }
                let placement = if m.unit_cube == Some(true) {
                    VolPlacement::UnitCube
                } else {
                    VolPlacement::FileBounds
                };
                DensityGrid::from_vol(&path, placement, transform)
            } else if m.unit_cube.is_some() {
                return Err(ctx.invalid(
                    f("unit_cube"),
                    "no `unit_cube` for an OpenVDB file (only .vol files take it)",
                    "a value",
                ));
            } else {
                DensityGrid::from_vdb(&path, m.grid.as_deref().unwrap_or("density"), transform)
            };
            let density = loaded.map_err(|e| Error::Within {
                file: ctx.file.to_path_buf(),
                field: f("file"),
                source: Box::new(e),
            })?;
            let emission = match &m.emission_grid {
                None => le.map(Emission::Constant),
                Some(name) => {
                    let grid = DensityGrid::from_vdb(&path, name, transform).map_err(|e| {
                        Error::Within {
                            file: ctx.file.to_path_buf(),
                            field: f("emission_grid"),
                            source: Box::new(e),
                        }
                    })?;
                    let scale = le.unwrap_or(Rgb::WHITE);
                    Some(match m.emission_mode.unwrap_or(EmissionMode::Scale) {
                        EmissionMode::Scale => Emission::Scaled { grid, scale },
                        EmissionMode::Blackbody => Emission::Blackbody { grid, scale },
                    })
                }
            };
            let medium = Medium::grid(density, sigma_a * scale, sigma_s * scale, phase)
                .map_err(|e| e.in_field(ctx.file, field))?;
            emitting(medium, emission)
        }
    }
}

fn build_light(ctx: &Ctx, l: &LightDesc, field: &str) -> Result<Light> {
    let present = [
        ("position", l.position.is_some()),
        ("intensity", l.intensity.is_some()),
        ("direction", l.direction.is_some()),
        ("look_at", l.look_at.is_some()),
        ("cone_angle", l.cone_angle.is_some()),
        ("falloff_start", l.falloff_start.is_some()),
        ("irradiance", l.irradiance.is_some()),
        ("radiance", l.radiance.is_some()),
        ("file", l.file.is_some()),
        ("scale", l.scale.is_some()),
        ("transform", l.transform.is_some()),
        ("medium", l.medium.is_some()),
    ];
    let f = |name: &str| format!("{field}.{name}");
    match l.kind {
        LightType::Point => {
            ctx.only(
                field,
                "point light",
                &present,
                &["position", "intensity", "medium"],
            )?;
            let position = ctx.vec3(
                ctx.require(l.position, &f("position"), "a position [x, y, z]")?,
                &f("position"),
            )?;
            let i = ctx.require(
                l.intensity,
                &f("intensity"),
                "an intensity in W/sr (a number or RGB)",
            )?;
            Ok(Light::Point {
                position,
                intensity: ctx.rgb(i, &f("intensity"), 0.0, None)?,
            })
        }
        LightType::Spot => {
            ctx.only(
                field,
                "spot light",
                &present,
                &[
                    "position",
                    "intensity",
                    "direction",
                    "look_at",
                    "cone_angle",
                    "falloff_start",
                    "medium",
                ],
            )?;
            let position = ctx.vec3(
                ctx.require(l.position, &f("position"), "a position [x, y, z]")?,
                &f("position"),
            )?;
            let i = ctx.require(
                l.intensity,
                &f("intensity"),
                "an intensity in W/sr (a number or RGB)",
            )?;
            let intensity = ctx.rgb(i, &f("intensity"), 0.0, None)?;
            let axis = match (l.direction, l.look_at) {
                (Some(d), None) => ctx.dir3(d, &f("direction"))?,
                (None, Some(t)) => {
                    let t = ctx.vec3(t, &f("look_at"))?;
                    let d = (t - position).normalize_or_zero();
                    if d == Vec3::ZERO {
                        return Err(ctx.invalid(
                            f("look_at"),
                            "a point other than `position`",
                            fmt_v(&t.to_array()),
                        ));
                    }
                    d
                }
                (Some(_), Some(_)) => {
                    return Err(ctx.invalid(
                        f("look_at"),
                        "either `direction` or `look_at`",
                        "both",
                    ));
                }
                (None, None) => {
                    return Err(ctx.invalid(
                        f("direction"),
                        "a direction (or `look_at`)",
                        "nothing (the field is missing)",
                    ));
                }
            };
            let cone = ctx.num(l.cone_angle.unwrap_or(DEFAULT_CONE_ANGLE), &f("cone_angle"))?;
            if !(cone > 0.0 && cone < 180.0) {
                return Err(ctx.invalid(f("cone_angle"), "a half angle in (0, 180) degrees", cone));
            }
            let start = ctx.num(
                l.falloff_start.unwrap_or((cone - 5.0).max(0.0)),
                &f("falloff_start"),
            )?;
            if !(0.0..=cone).contains(&start) {
                return Err(ctx.invalid(
                    f("falloff_start"),
                    format!("a half angle in [0, cone_angle = {cone}] degrees"),
                    start,
                ));
            }
            Ok(Light::Spot {
                position,
                frame: Frame::from_normal(axis),
                intensity,
                cos_total: cone.to_radians().cos(),
                cos_falloff_start: start.to_radians().cos(),
            })
        }
        LightType::Directional => {
            ctx.only(
                field,
                "directional light",
                &present,
                &["direction", "irradiance", "medium"],
            )?;
            let d = ctx.require(
                l.direction,
                &f("direction"),
                "the direction the light travels [x, y, z]",
            )?;
            let e = ctx.require(
                l.irradiance,
                &f("irradiance"),
                "an irradiance in W/m^2 (a number or RGB)",
            )?;
            Ok(Light::Directional {
                direction: ctx.dir3(d, &f("direction"))?,
                irradiance: ctx.rgb(e, &f("irradiance"), 0.0, None)?,
                center: Vec3::ZERO,
                radius: 1.0,
            })
        }
        LightType::Environment => {
            ctx.only(
                field,
                "environment light",
                &present,
                &["radiance", "file", "scale", "transform"],
            )?;
            build_environment(ctx, l, field).map(|e| Light::Environment(Box::new(e)))
        }
    }
}

/// An environment light: exactly one of `radiance` and `file` (a lat-long EXR or
/// Radiance HDR image, width twice its height, finite non-negative pixels), `scale`
/// (finite, >= 0) and a rotation (`transform` without translation or scale).
fn build_environment(ctx: &Ctx, l: &LightDesc, field: &str) -> Result<Environment> {
    let f = |name: &str| format!("{field}.{name}");
    let scale = ctx.num(l.scale.unwrap_or(1.0), &f("scale"))?;
    if scale < 0.0 {
        return Err(ctx.invalid(f("scale"), "a factor >= 0", scale));
    }
    let m = ctx.transform(&l.transform, &f("transform"))?;
    let rot = Mat3::from_mat4(m);
    let t = m.w_axis.truncate();
    if t != Vec3::ZERO {
        return Err(ctx.invalid(
            f("transform"),
            "a rotation only (an environment is infinitely far: no translation)",
            format!("translation {}", fmt_v(&t.to_array())),
        ));
    }
    let (a, b, c) = (rot.x_axis, rot.y_axis, rot.z_axis);
    let orthonormal = [a.length(), b.length(), c.length()]
        .iter()
        .all(|x| (x - 1.0).abs() <= 1e-4)
        && a.dot(b).abs() <= 1e-4
        && b.dot(c).abs() <= 1e-4
        && a.dot(c).abs() <= 1e-4;
    if !orthonormal || rot.determinant() <= 0.0 {
        return Err(ctx.invalid(
            f("transform"),
            "a rotation only (no scale, shear or mirroring)",
            format!(
                "axis scales {}, {}, {} and determinant {}",
                a.length(),
                b.length(),
                c.length(),
                rot.determinant()
            ),
        ));
    }
    match (&l.radiance, &l.file) {
        (Some(_), Some(_)) => Err(ctx.invalid(f("file"), "either `radiance` or `file`", "both")),
        (None, None) => Err(ctx.invalid(
            f("radiance"),
            "a radiance in W/(m^2 sr) (a number or RGB) or a `file` (a lat-long image)",
            "nothing (the field is missing)",
        )),
        (Some(r), None) => {
            if l.transform.is_some() {
                return Err(ctx.invalid(
                    f("transform"),
                    "no `transform` for a constant `radiance` (it looks the same every way)",
                    "a transform",
                ));
            }
            Ok(Environment::constant(
                ctx.rgb(*r, &f("radiance"), 0.0, None)? * scale,
            ))
        }
        (None, Some(file)) => {
            let path = ctx.resolve(file);
            let within = |e: Error| Error::Within {
                file: ctx.file.to_path_buf(),
                field: f("file"),
                source: Box::new(e),
            };
            let (w, h, px) = read_lat_long(&path).map_err(within)?;
            let px = px.into_iter().map(|p| p * scale).collect();
            Environment::image(w, h, px, rot).ok_or_else(|| {
                within(Error::format(
                    &path,
                    format!("expected {w} x {h} pixels, found another count"),
                ))
            })
        }
    }
}

/// Reads a lat-long environment image by its extension (`.exr`: OpenEXR, `.hdr` /
/// `.pic`: Radiance RGBE): `(width, height, pixels)` row-major from the top, checked to
/// be 2:1 with finite non-negative pixels.
fn read_lat_long(path: &Path) -> Result<(u32, u32, Vec<Rgb>)> {
    std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let (w, h, px) = match ext.as_deref() {
        Some("exr") => read_exr(path)?,
        #[cfg(feature = "hdr")]
        Some("hdr" | "pic") => {
            let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
            let img = image::ImageReader::with_format(
                std::io::BufReader::new(file),
                image::ImageFormat::Hdr,
            )
            .decode()
            .map_err(|e| Error::format(path, format!("Radiance HDR: {e}")))?
            .into_rgb32f();
            let (w, h) = img.dimensions();
            let px = img.pixels().map(|p| Rgb::new(p[0], p[1], p[2])).collect();
            (w, h, px)
        }
        #[cfg(not(feature = "hdr"))]
        Some("hdr" | "pic") => {
            return Err(Error::format(
                path,
                "expected an EXR environment image (this build has no Radiance HDR \
                 support: build with the `hdr` feature), found a `.hdr` file",
            ));
        }
        _ => {
            return Err(Error::format(
                path,
                "expected an environment image with the extension `.exr` (OpenEXR) or `.hdr` \
                 (Radiance HDR), found another extension",
            ));
        }
    };
    if w == 0 || h == 0 || w as u64 != 2 * h as u64 {
        return Err(Error::format(
            path,
            format!(
                "expected a lat-long image whose width is twice its height, found {w} x {h} pixels"
            ),
        ));
    }
    if let Some(i) = px
        .iter()
        .position(|p| !p.to_array().iter().all(|c| c.is_finite() && *c >= 0.0))
    {
        let p = px[i].to_array();
        return Err(Error::format(
            path,
            format!(
                "expected finite radiance >= 0 in every pixel, found {} at pixel ({}, {}) \
                 (column, row from the top left)",
                fmt_v(&p),
                i % w as usize,
                i / w as usize
            ),
        ));
    }
    Ok((w, h, px))
}

fn build_filter(ctx: &Ctx, f: &Option<FilterDesc>) -> Result<PixelFilter> {
    let Some(f) = f else {
        return Ok(PixelFilter::default());
    };
    let positive = |v: Option<f32>, default: f32, field: &str| -> Result<f32> {
        let v = ctx.num(v.unwrap_or(default), field)?;
        if v > 0.0 && v <= MAX_FILTER_RADIUS {
            Ok(v)
        } else {
            Err(ctx.invalid(
                field,
                format!("a width in (0, {MAX_FILTER_RADIUS}] pixels"),
                v,
            ))
        }
    };
    let radius = "camera.filter.radius";
    Ok(match f.kind {
        FilterType::Box | FilterType::Tent => {
            if f.stddev.is_some() {
                return Err(ctx.invalid(
                    "camera.filter.stddev",
                    "no `stddev` (only a gaussian filter takes one)",
                    "a value",
                ));
            }
            if f.kind == FilterType::Box {
                PixelFilter::Box {
                    radius: positive(f.radius, 0.5, radius)?,
                }
            } else {
                PixelFilter::Tent {
                    radius: positive(f.radius, 1.0, radius)?,
                }
            }
        }
        FilterType::Gaussian => {
            let stddev = positive(f.stddev, 0.5, "camera.filter.stddev")?;
            PixelFilter::Gaussian {
                stddev,
                radius: positive(f.radius, (4.0 * stddev).min(MAX_FILTER_RADIUS), radius)?,
            }
        }
    })
}

/// Largest pixel filter radius (pixels).
pub const MAX_FILTER_RADIUS: f32 = 16.0;

fn build_camera(ctx: &Ctx, c: &CameraDesc) -> Result<Camera> {
    let filter = build_filter(ctx, &c.filter)?;
    let camera = build_pinhole(ctx, c)?.with_filter(filter);
    match c.kind.unwrap_or_default() {
        CameraType::Perspective => {
            if let Some(w) = c.width {
                return Err(ctx.invalid(
                    "camera.width",
                    "no `width` on a perspective camera (it takes `fov`; `width` is the view \
                     width of `\"type\": \"orthographic\"`)",
                    w,
                ));
            }
            Ok(camera)
        }
        CameraType::Orthographic => {
            if let Some(f) = c.fov {
                return Err(ctx.invalid(
                    "camera.fov",
                    "no `fov` on an orthographic camera (it takes `width`, the view width in \
                     scene units)",
                    f,
                ));
            }
            let w = ctx.num(
                ctx.require(
                    c.width,
                    "camera.width",
                    "the view width in scene units across the image's horizontal side",
                )?,
                "camera.width",
            )?;
            if w.is_nan() || w <= 0.0 {
                return Err(ctx.invalid("camera.width", "a view width > 0 (scene units)", w));
            }
            Ok(camera.with_orthographic(w))
        }
    }
}

/// The camera's placement and resolution, as a perspective camera.
fn build_pinhole(ctx: &Ctx, c: &CameraDesc) -> Result<Camera> {
    let fov = ctx.num(c.fov.unwrap_or(DEFAULT_FOV), "camera.fov")?;
    if !(fov > 0.0 && fov < 180.0) {
        return Err(ctx.invalid(
            "camera.fov",
            "a vertical field of view in (0, 180) degrees",
            fov,
        ));
    }
    let [w, h] = c.resolution.unwrap_or(DEFAULT_RESOLUTION);
    for (v, name) in [(w, "width"), (h, "height")] {
        if v == 0 || v > MAX_RESOLUTION {
            return Err(ctx.invalid(
                "camera.resolution",
                format!("a {name} in 1..={MAX_RESOLUTION} pixels"),
                format!("[{w}, {h}]"),
            ));
        }
    }
    if let Some(m) = &c.matrix {
        if c.position.is_some() || c.look_at.is_some() || c.up.is_some() {
            return Err(ctx.invalid(
                "camera.matrix",
                "either `matrix` or `position` / `look_at` / `up`",
                "both",
            ));
        }
        let m = ctx.matrix(m, "camera.matrix")?;
        return Camera::from_matrix(&m, fov, w, h).ok_or_else(|| {
            ctx.invalid(
                "camera.matrix",
                "a rotation and translation (invertible)",
                "a singular matrix",
            )
        });
    }
    let eye = ctx.vec3(
        ctx.require(
            c.position,
            "camera.position",
            "a position [x, y, z] (or `matrix`)",
        )?,
        "camera.position",
    )?;
    let target = ctx.vec3(
        ctx.require(c.look_at, "camera.look_at", "a point to look at [x, y, z]")?,
        "camera.look_at",
    )?;
    let up = ctx.dir3(c.up.unwrap_or([0.0, 1.0, 0.0]), "camera.up")?;
    if eye == target {
        return Err(ctx.invalid(
            "camera.look_at",
            "a point other than `position`",
            fmt_v(&target.to_array()),
        ));
    }
    // a view direction whose length overflows f32 cannot be normalised: blame the
    // point that is far out, not `camera.up`
    if (target - eye).normalize_or_zero() == Vec3::ZERO {
        let (field, v) = if eye.abs().max_element() >= target.abs().max_element() {
            ("camera.position", eye)
        } else {
            ("camera.look_at", target)
        };
        return Err(ctx.invalid(
            field,
            "`position` and `look_at` close enough for `look_at - position` to have a \
             finite length (coordinates of magnitude below about 1e19)",
            fmt_v(&v.to_array()),
        ));
    }
    Camera::look_at(eye, target, up, fov, w, h).ok_or_else(|| {
        ctx.invalid(
            "camera.up",
            "a direction not parallel to the view direction",
            fmt_v(&up.to_array()),
        )
    })
}

/// The irradiance patch of a sensor on the named shape (`sensors[i].shape`): the whole
/// of a quad (its parallelogram, as its two triangles are wound) or a disk, on the side
/// asked for, lifted off it by `offset`.
fn shape_patch(
    ctx: &Ctx,
    d: &SensorDesc,
    field: &str,
    shapes: &[Shape],
    descs: &[ShapeDesc],
) -> Result<Patch> {
    let f = |n: &str| format!("{field}.{n}");
    let name = d.shape.as_deref().unwrap_or_default();
    let found: Vec<usize> = (0..descs.len())
        .filter(|&i| descs[i].name.as_deref() == Some(name))
        .collect();
    let i = match found[..] {
        [i] => i,
        [] => {
            let known: Vec<&str> = descs.iter().filter_map(|s| s.name.as_deref()).collect();
            return Err(ctx.invalid(
                f("shape"),
                format!("the name of a shape ({})", list(&known)),
                format!("`{name}`"),
            ));
        }
        _ => {
            return Err(ctx.invalid(
                f("shape"),
                "the name of exactly one shape",
                format!("`{name}`, the name of {} shapes", found.len()),
            ));
        }
    };
    let patch = match &shapes[i] {
        Shape::Disk(disk) => Some(Patch::Disk {
            center: disk.center,
            normal: disk.normal,
            radius: disk.radius,
        }),
        Shape::Mesh(m) if m.indices.len() == 2 => {
            m.quad_face(0).map(|(corner, edge_u, edge_v)| Patch::Quad {
                corner,
                edge_u,
                edge_v,
            })
        }
        _ => None,
    };
    let Some(patch) = patch else {
        let kind = match descs[i].kind {
            ShapeType::Sphere => "a sphere",
            ShapeType::Box => "a box (six faces, no one patch)",
            ShapeType::Mesh => "a mesh",
            ShapeType::Quad | ShapeType::Disk => "a shape without one flat patch",
        };
        return Err(ctx.invalid(
            f("shape"),
            "the name of a quad or disk shape (one flat patch)",
            format!("`{name}`, {kind}"),
        ));
    };
    let back = d.side == Some(SideName::Back);
    let normal = if back {
        -patch.normal()
    } else {
        patch.normal()
    };
    let offset = match d.offset {
        Some(o) => {
            let o = ctx.num(o, &f("offset"))?;
            if o.is_nan() || o < 0.0 {
                return Err(ctx.invalid(f("offset"), "a distance >= 0 (scene units)", o));
            }
            o
        }
        None => 1e-4 * patch.extent(),
    };
    let lift = normal * offset;
    Ok(match patch {
        Patch::Disk { center, radius, .. } => Patch::Disk {
            center: center + lift,
            normal,
            radius,
        },
        // the back of a parallelogram: the same edges in the other order
        Patch::Quad {
            corner,
            edge_u,
            edge_v,
        } => {
            let (edge_u, edge_v) = if back {
                (edge_v, edge_u)
            } else {
                (edge_u, edge_v)
            };
            Patch::Quad {
                corner: corner + lift,
                edge_u,
                edge_v,
            }
        }
    })
}

/// A sensor of `sensors[i]` (its medium is set by the caller); the built `shapes` and
/// their descriptions for a patch on a named shape.
fn build_sensor(
    ctx: &Ctx,
    d: &SensorDesc,
    field: &str,
    shapes: &[Shape],
    descs: &[ShapeDesc],
) -> Result<SensorKind> {
    let f = |n: &str| format!("{field}.{n}");
    let present = [
        ("shape", d.shape.is_some()),
        ("side", d.side.is_some()),
        ("offset", d.offset.is_some()),
        ("position", d.position.is_some()),
        ("direction", d.direction.is_some()),
        ("center", d.center.is_some()),
        ("normal", d.normal.is_some()),
        ("radius", d.radius.is_some()),
        ("corner", d.corner.is_some()),
        ("edge_u", d.edge_u.is_some()),
        ("edge_v", d.edge_v.is_some()),
    ];
    let radius = |ctx: &Ctx| -> Result<f32> {
        let r = ctx.num(
            ctx.require(d.radius, &f("radius"), "a radius in scene units")?,
            &f("radius"),
        )?;
        if r.is_nan() || r <= 0.0 {
            return Err(ctx.invalid(f("radius"), "a radius > 0 (scene units)", r));
        }
        Ok(r)
    };
    let center = |ctx: &Ctx| -> Result<Vec3> {
        ctx.vec3(
            ctx.require(d.center, &f("center"), "a centre [x, y, z]")?,
            &f("center"),
        )
    };
    Ok(match d.kind {
        SensorType::Radiance => {
            ctx.only(
                field,
                "radiance sensor",
                &present,
                &["position", "direction"],
            )?;
            SensorKind::Radiance {
                position: ctx.vec3(
                    ctx.require(d.position, &f("position"), "a position [x, y, z]")?,
                    &f("position"),
                )?,
                direction: ctx.dir3(
                    ctx.require(
                        d.direction,
                        &f("direction"),
                        "the direction the meter looks in [x, y, z]",
                    )?,
                    &f("direction"),
                )?,
            }
        }
        SensorType::Irradiance if d.shape.is_some() => {
            ctx.only(
                field,
                "irradiance sensor on a shape",
                &present,
                &["shape", "side", "offset"],
            )?;
            SensorKind::Irradiance {
                patch: shape_patch(ctx, d, field, shapes, descs)?,
            }
        }
        SensorType::Irradiance if d.corner.is_some() => {
            ctx.only(
                field,
                "parallelogram irradiance sensor",
                &present,
                &["corner", "edge_u", "edge_v"],
            )?;
            let corner = ctx.vec3(d.corner.unwrap_or_default(), &f("corner"))?;
            let edge = |name: &str| -> Result<Vec3> {
                let v = match name {
                    "edge_u" => d.edge_u,
                    _ => d.edge_v,
                };
                ctx.vec3(
                    ctx.require(v, &f(name), "an edge vector [x, y, z] from the corner")?,
                    &f(name),
                )
            };
            let (edge_u, edge_v) = (edge("edge_u")?, edge("edge_v")?);
            let n = edge_u.cross(edge_v);
            if !(n.length() > 0.0 && n.is_finite()) {
                return Err(ctx.invalid(
                    f("edge_v"),
                    "an edge not parallel to `edge_u` (a patch of non-zero area)",
                    fmt_v(&edge_v.to_array()),
                ));
            }
            SensorKind::Irradiance {
                patch: Patch::Quad {
                    corner,
                    edge_u,
                    edge_v,
                },
            }
        }
        SensorType::Irradiance => {
            ctx.only(
                field,
                "disk irradiance sensor (or give `corner`, `edge_u`, `edge_v` for a \
                 parallelogram)",
                &present,
                &["center", "normal", "radius"],
            )?;
            SensorKind::Irradiance {
                patch: Patch::Disk {
                    center: center(ctx)?,
                    normal: ctx.dir3(
                        ctx.require(d.normal, &f("normal"), "the patch's front normal [x, y, z]")?,
                        &f("normal"),
                    )?,
                    radius: radius(ctx)?,
                },
            }
        }
        SensorType::Fluence => {
            ctx.only(field, "fluence sensor", &present, &["center", "radius"])?;
            SensorKind::Fluence {
                center: center(ctx)?,
                radius: radius(ctx)?,
            }
        }
    })
}

/// Validates a description and builds the runtime scene.
pub(super) fn build(ctx: &Ctx, desc: SceneDesc) -> Result<Scene> {
    // media
    let mut media = Media {
        list: Vec::new(),
        names: Vec::new(),
    };
    for (i, m) in desc.media.iter().enumerate() {
        let field = format!("media[{i}]");
        let name = match m.name.as_deref() {
            Some(n) if !n.is_empty() && n != VACUUM => n.to_string(),
            Some(VACUUM) => {
                return Err(ctx.invalid(
                    format!("{field}.name"),
                    "a name other than `vacuum` (reserved for no medium)",
                    "`vacuum`",
                ));
            }
            _ => {
                return Err(ctx.invalid(format!("{field}.name"), "a non-empty name", "nothing"));
            }
        };
        if media.names.contains(&name) {
            return Err(ctx.invalid(
                format!("{field}.name"),
                "a name not used by an earlier medium",
                format!("`{name}` again"),
            ));
        }
        media.list.push(build_medium(ctx, m, &field)?);
        media.names.push(name);
    }
    let global_medium = match &desc.medium {
        Some(n) => media.lookup(ctx, n, "medium")?,
        None => None,
    };

    // materials
    let mut mats = Materials {
        list: Vec::new(),
        names: Vec::new(),
    };
    for (i, m) in desc.materials.iter().enumerate() {
        let field = format!("materials[{i}]");
        let name = match m.name.as_deref() {
            Some(n) if !n.is_empty() => n.to_string(),
            _ => {
                return Err(ctx.invalid(format!("{field}.name"), "a non-empty name", "nothing"));
            }
        };
        if mats.names.contains(&name) {
            return Err(ctx.invalid(
                format!("{field}.name"),
                "a name not used by an earlier material",
                format!("`{name}` again"),
            ));
        }
        mats.list.push(build_material(ctx, m, &field)?);
        mats.names.push(name);
    }

    // shapes, their materials and emission
    let mut shapes = Vec::with_capacity(desc.shapes.len());
    let mut infos = Vec::with_capacity(desc.shapes.len());
    let mut emission = Vec::new();
    for (i, s) in desc.shapes.iter().enumerate() {
        let field = format!("shapes[{i}]");
        let shape = build_shape(ctx, s, &field)?;
        let radiance = match s.emission {
            Some(e) => Some(ctx.rgb(e, &format!("{field}.emission"), 0.0, None)?),
            None => None,
        };
        if s.two_sided.is_some() && radiance.is_none() {
            return Err(ctx.invalid(
                format!("{field}.two_sided"),
                "`two_sided` only together with `emission`",
                "no `emission`",
            ));
        }
        let material = match &s.material {
            Some(MaterialRef::Name(n)) => mats.lookup(ctx, n, &format!("{field}.material"))?,
            Some(MaterialRef::Inline(m)) => {
                let mf = format!("{field}.material");
                if m.name.is_some() {
                    return Err(ctx.invalid(
                        format!("{mf}.name"),
                        "no name on an inline material (name materials in `materials`)",
                        "a name",
                    ));
                }
                mats.list.push(build_material(ctx, m, &mf)?);
                mats.names.push(String::new());
                (mats.list.len() - 1) as u32
            }
            None if radiance.is_some() => {
                // an emitter without a material reflects nothing
                mats.list.push(Material::Diffuse { albedo: Rgb::BLACK });
                mats.names.push(String::new());
                (mats.list.len() - 1) as u32
            }
            None => {
                return Err(ctx.invalid(
                    format!("{field}.material"),
                    "a material name or an inline material",
                    "nothing (the field is missing)",
                ));
            }
        };
        if let Some(r) = radiance
            && !r.is_black()
        {
            emission.push((i as u32, r, s.two_sided.unwrap_or(false)));
        }
        // media on both sides: an omitted side is the global medium
        let media_iface = if s.interior.is_none() && s.exterior.is_none() {
            None
        } else {
            let side = |v: &Option<String>, name: &str| match v {
                Some(n) => media.lookup(ctx, n, &format!("{field}.{name}")),
                None => Ok(global_medium),
            };
            Some(MediumInterface {
                interior: side(&s.interior, "interior")?,
                exterior: side(&s.exterior, "exterior")?,
            })
        };
        infos.push(ShapeInfo {
            name: s.name.clone().unwrap_or_default(),
            material,
            light: None,
            media: media_iface,
        });
        shapes.push(shape);
    }

    // lights, and the media named for them
    let mut lights = Vec::new();
    let mut named_media = Vec::new();
    let mut environment: Option<(u32, String)> = None;
    for (i, l) in desc.lights.iter().enumerate() {
        let field = format!("lights[{i}]");
        if l.kind == LightType::Environment {
            if let Some((_, first)) = &environment {
                return Err(ctx.invalid(
                    format!("{field}.type"),
                    format!("at most one environment light per scene (`{first}` is one)"),
                    "a second `environment`",
                ));
            }
            environment = Some((lights.len() as u32, field.clone()));
        }
        lights.push(build_light(ctx, l, &field)?);
        named_media.push(match &l.medium {
            Some(n) => Some(media.lookup(ctx, n, &format!("{field}.medium"))?),
            None => None,
        });
    }
    for (shape, radiance, two_sided) in emission {
        infos[shape as usize].light = Some(lights.len() as u32);
        lights.push(Light::area(&shapes, shape, radiance, two_sided));
    }

    let geometry = Geometry::new(shapes);
    let bounds = geometry.bounds();
    let (center, radius) = if bounds.is_empty() {
        (Vec3::ZERO, 1.0)
    } else {
        (bounds.center(), (bounds.extent().length() * 0.5).max(1e-3))
    };
    for l in &mut lights {
        if let Light::Directional {
            center: c,
            radius: r,
            ..
        } = l
        {
            *c = center;
            *r = radius;
        }
    }
    let mut camera = build_camera(ctx, &desc.camera)?;
    camera.medium = match &desc.camera.medium {
        Some(n) => media.lookup(ctx, n, "camera.medium")?,
        None => global_medium,
    };
    // sensors: their medium is set after the scene is built (point location)
    let mut sensors = Vec::with_capacity(desc.sensors.len());
    let mut sensor_media = Vec::with_capacity(desc.sensors.len());
    for (i, d) in desc.sensors.iter().enumerate() {
        let field = format!("sensors[{i}]");
        let kind = build_sensor(ctx, d, &field, geometry.shapes(), &desc.shapes)?;
        sensor_media.push(match &d.medium {
            Some(n) => Some(media.lookup(ctx, n, &format!("{field}.medium"))?),
            None => None,
        });
        let name = d.name.clone().unwrap_or(field);
        sensors.push(Sensor::new(name, kind, None));
    }
    // the global medium's box: shapes, camera (the plane of orthographic rays), point
    // and spot lights, sensors, grid media
    let mut world = bounds;
    world.grow(camera.position);
    for c in camera.origin_corners() {
        world.grow(c);
    }
    for s in &sensors {
        let (c, r) = (s.kind.center(), s.kind.radius());
        world.grow(c - Vec3::splat(r));
        world.grow(c + Vec3::splat(r));
    }
    for l in &lights {
        if let Light::Point { position, .. } | Light::Spot { position, .. } = l {
            world.grow(*position);
        }
    }
    for m in &media.list {
        if let Some(b) = m.bounds() {
            world = world.union(&b);
        }
    }
    let pad = (world.extent().max_element() * 1e-3).max(1e-4);
    let world_bounds = Aabb {
        min: world.min - Vec3::splat(pad),
        max: world.max + Vec3::splat(pad),
    };
    // the environment's disk covers the shapes, and the global medium's box when there
    // is a global medium (photons cross all of it)
    if let Some((i, _)) = &environment
        && let Light::Environment(env) = &mut lights[*i as usize]
    {
        let b = if global_medium.is_some() {
            world_bounds.union(&bounds)
        } else {
            bounds
        };
        if b.is_empty() {
            env.set_bounds(Vec3::ZERO, 1.0);
        } else {
            env.set_bounds(b.center(), (b.extent().length() * 0.5).max(1e-3));
        }
    }
    let light_sampler = LightSampler::new(&lights);
    let light_selector = LightSelector::new(
        &lights,
        geometry.shapes(),
        desc.render.light_selection.unwrap_or_default(),
    );
    let settings = RenderSettings {
        spp: match desc.render.spp {
            Some(n) if let Some(e) = rules::spp(n) => {
                return Err(ctx.invalid("render.spp", e, n));
            }
            Some(n) => n,
            None => DEFAULT_SPP,
        },
        max_depth: desc.render.max_depth.unwrap_or(DEFAULT_MAX_DEPTH),
        integrator: desc.render.integrator.unwrap_or_default(),
        passes: match desc.render.passes {
            Some(n) if let Some(e) = rules::passes(n) => {
                return Err(ctx.invalid("render.passes", e, n));
            }
            p => p,
        },
        photons: match desc.render.photons {
            Some(n) if let Some(e) = rules::photons(n) => {
                return Err(ctx.invalid("render.photons", e, n));
            }
            p => p,
        },
        pass_spp: match desc.render.pass_spp {
            Some(n) if let Some(e) = rules::pass_spp(n) => {
                return Err(ctx.invalid("render.pass_spp", e, n));
            }
            p => p,
        },
        final_gather: desc.render.final_gather,
        boundary_correction: desc.render.boundary_correction,
        single_scatter: desc.render.single_scatter,
        k: match desc.render.k {
            Some(k) if let Some(e) = rules::neighbours(k as u64) => {
                return Err(ctx.invalid("render.k", e, k));
            }
            k => k,
        },
        r_max: match desc.render.r_max {
            Some(r) if let Some(e) = rules::radius(r) => {
                return Err(ctx.invalid("render.r_max", e, r));
            }
            r => r,
        },
    };
    let (volume_emitters, photon_sampler) = volume_emitters(
        &media.list,
        &infos,
        &geometry,
        global_medium,
        world_bounds,
        &lights,
    );
    let has_null_surfaces = infos
        .iter()
        .any(|i| mats.list[i.material as usize].is_null());
    let mut scene = Scene {
        media: media.list,
        medium_names: media.names,
        global_medium,
        world_bounds,
        has_null_surfaces,
        file: ctx.file.to_path_buf(),
        geometry,
        shapes: infos,
        materials: mats.list,
        material_names: mats.names,
        lights,
        light_sampler,
        light_selector,
        environment: environment.map(|(i, _)| i),
        volume_emitters,
        photon_sampler,
        camera,
        settings,
        light_media: Vec::new(),
        sensors,
        medium_hulls: Vec::new(),
    };
    scene.medium_hulls = medium_hulls(&scene);
    scene.light_media = light_media(&scene, &named_media);
    // an arbitrary direction, unlikely to graze edges of axis-aligned geometry
    let probe = Vec3::new(0.267_261_24, 0.801_783_7, 0.534_522_5);
    for (i, named) in sensor_media.into_iter().enumerate() {
        let s = &scene.sensors[i];
        let m = match (named, s.kind) {
            (Some(m), _) => m,
            (None, SensorKind::Irradiance { patch }) => {
                scene.medium_at(patch.center(), patch.normal())
            }
            (None, k) => scene.medium_at(k.center(), probe),
        };
        scene.sensors[i].medium = m;
    }
    Ok(scene)
}

/// [`Scene::medium_hulls`]: the global medium's box, and the convex shapes that have a
/// medium inside (and not the same one outside).
fn medium_hulls(scene: &Scene) -> Vec<Vec<ConvexHull>> {
    let mut hulls = vec![Vec::new(); scene.media.len()];
    if let Some(g) = scene.global_medium {
        hulls[g as usize].push(ConvexHull::from_aabb(&scene.world_bounds));
    }
    for (shape, info) in scene.geometry.shapes().iter().zip(&scene.shapes) {
        let Some(mi) = info.media else {
            continue;
        };
        let Some(m) = mi.interior.filter(|&m| mi.exterior != Some(m)) else {
            continue;
        };
        if Some(m) == scene.global_medium {
            continue;
        }
        if let Some(h) = shape.convex_hull() {
            hulls[m as usize].push(h);
        }
    }
    hulls
}

/// The emissive media as photon sources ([`VolumeEmitter`]) and the photon source
/// sampler over the lights, then these.
fn volume_emitters(
    media: &[Medium],
    infos: &[ShapeInfo],
    geometry: &Geometry,
    global: Option<u32>,
    world: Aabb,
    lights: &[Light],
) -> (Vec<VolumeEmitter>, LightSampler) {
    let mut out = Vec::new();
    for (m, med) in media.iter().enumerate() {
        if !med.emits() {
            continue;
        }
        let m = m as u32;
        let mut b = world;
        if Some(m) != global {
            let sides = |f: fn(&MediumInterface) -> Option<u32>| {
                infos
                    .iter()
                    .enumerate()
                    .filter(move |(_, i)| i.media.as_ref().and_then(f) == Some(m))
                    .map(|(s, _)| s)
            };
            let outside = sides(|mi| mi.exterior).next().is_some();
            let mut inside = Aabb::EMPTY;
            for s in sides(|mi| mi.interior) {
                inside = inside.union(&geometry.shapes()[s].bounds());
            }
            if !outside && !inside.is_empty() {
                b = inside;
            }
        }
        if let Some(g) = med.bounds() {
            b = Aabb {
                min: b.min.max(g.min),
                max: b.max.min(g.max),
            };
        }
        if !b.is_empty() && b.extent().cmpgt(Vec3::ZERO).all() {
            out.push(VolumeEmitter {
                medium: m,
                bounds: b,
            });
        }
    }
    let sampler = LightSampler::from_powers(
        lights.iter().map(Light::power).chain(
            out.iter()
                .map(|e| media[e.medium as usize].emission_power_estimate(e.bounds)),
        ),
    );
    (out, sampler)
}

/// The medium each light emits into: the one named in the file, else the interface of
/// an emissive shape that has media on its sides, else the medium found by point
/// location ([`Scene::medium_at`]) at the light (point and spot lights: their position;
/// area lights: a point on the emitter's front; directional lights: the global medium).
fn light_media(scene: &Scene, named: &[Option<Option<u32>>]) -> Vec<LightMedium> {
    // an arbitrary direction, unlikely to graze edges of axis-aligned geometry
    let probe = Vec3::new(0.267_261_24, 0.801_783_7, 0.534_522_5);
    scene
        .lights
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if let Some(Some(m)) = named.get(i) {
                return LightMedium::Fixed(*m);
            }
            match l {
                Light::Point { position, .. } | Light::Spot { position, .. } => {
                    LightMedium::Fixed(scene.medium_at(*position, probe))
                }
                Light::Directional { .. } | Light::Environment(_) => {
                    LightMedium::Fixed(scene.global_medium)
                }
                Light::Area { shape, .. } => {
                    if let Some(mi) = scene.shapes[*shape as usize].media {
                        return LightMedium::Sides(mi);
                    }
                    let shapes = scene.geometry.shapes();
                    match l.sample_emission(shapes, Vec2::splat(0.5), Vec2::splat(0.5)) {
                        Some(e) => LightMedium::Fixed(scene.medium_at(e.ray.o, e.ray.d)),
                        None => LightMedium::Fixed(scene.global_medium),
                    }
                }
            }
        })
        .collect()
}
