//! Scene files: JSON descriptions ([`desc`]) validated into a runtime [`Scene`]
//! (shapes with their BVH, materials, lights, participating media with the media on the
//! two sides of every shape, camera, render settings, measuring instruments).
//!
//! # Contract
//!
//! [`Scene::load`] reads a file; [`Scene::from_json`] takes the text and the path it
//! is reported under (relative paths inside resolve against that path's directory).
//! Any error a user can cause is returned as an [`Error`] naming the file and either
//! the line and column (syntax errors, type errors, unknown fields, unknown type names:
//! serde reports them with the path of the field, e.g. `shapes[3].radius`) or the field
//! path (range and consistency errors found by validation), what was expected and what
//! was found. Nothing panics on input.
//!
//! The format is documented field by field, with units, defaults and examples, in
//! `scenes/README.md`.
//!
//! # Cost
//!
//! Loading is dominated by OBJ and VDB parsing and the BVH build (`O(n log n)` in the
//! number of triangles, parallel).

mod build;
pub mod desc;
mod digest;
pub mod mitsuba;
pub mod rules;

pub use mitsuba::LoadOptions;

pub use digest::{
    ReferencedFile, referenced_files, referenced_files_with, scene_digest, scene_digest_with,
};

pub use desc::{Integrator, SingleScatterName};

pub use build::{
    DEFAULT_FOV, DEFAULT_MAX_DEPTH, DEFAULT_RESOLUTION, DEFAULT_SPP, MAX_FILTER_RADIUS,
    MAX_RESOLUTION, VACUUM,
};

use crate::camera::Camera;
use crate::error::{Error, Result};
use crate::geometry::{ConvexHull, Geometry, SurfaceHit};
use crate::light::{Environment, Light, LightSampler, LightSelector};
use crate::material::Material;
use crate::math::{Aabb, Ray, Vec3};
use crate::medium::Medium;
use crate::profile::{Probe, Stage};
use crate::sensor::Sensor;
use std::path::{Path, PathBuf};

/// What the scene says about rendering (command-line options override it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderSettings {
    /// The integrator `hashbeam render` uses without `--integrator` (default path).
    pub integrator: Integrator,
    /// Path tracer: samples per pixel (default [`DEFAULT_SPP`]).
    pub spp: u32,
    /// Largest number of scattering events on a path (default [`DEFAULT_MAX_DEPTH`]).
    pub max_depth: u32,
    /// Photon mapping: passes (`None`: the integrator's default).
    pub passes: Option<u32>,
    /// Photon mapping: photons emitted per pass, in `1..=u32::MAX` (`None`: the
    /// integrator's default).
    pub photons: Option<u64>,
    /// Photon mapping: camera samples per pixel per pass (`None`: the integrator's
    /// default).
    pub pass_spp: Option<u32>,
    /// Photon mapping: final gathering (`None`: the integrator's default).
    pub final_gather: Option<bool>,
    /// Photon mapping: kernel renormalisation at boundaries (`None`: the integrator's
    /// default, on).
    pub boundary_correction: Option<bool>,
    /// Photon mapping: single scattering of direct light (`None`: the integrator's
    /// default).
    pub single_scatter: Option<SingleScatterName>,
    /// Photon mapping: neighbours for the density radius, `>= 1` (`None`: the
    /// integrator's default).
    pub k: Option<u32>,
    /// Photon mapping: largest density radius in scene units, finite and `> 0`
    /// (`None`: the integrator's default).
    pub r_max: Option<f32>,
}

/// Per-shape scene data, parallel to [`Geometry::shapes`].
#[derive(Clone, Debug)]
pub struct ShapeInfo {
    /// The name given in the scene file (empty when none).
    pub name: String,
    /// Index into [`Scene::materials`].
    pub material: u32,
    /// Index into [`Scene::lights`] when the shape emits.
    pub light: Option<u32>,
    /// The media on its two sides; `None`: crossing it does not change the medium.
    pub media: Option<MediumInterface>,
}

/// The media on the two sides of a surface (`None`: vacuum).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MediumInterface {
    /// Inside: the side opposite the geometric normal.
    pub interior: Option<u32>,
    /// Outside: the side of the geometric normal.
    pub exterior: Option<u32>,
}

/// The medium a light emits into (photon tracing starts its paths there).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LightMedium {
    /// Always this medium (`None`: vacuum).
    Fixed(Option<u32>),
    /// An emissive shape with media on its sides: the medium of the side the photon
    /// leaves to.
    Sides(MediumInterface),
}

/// An emissive medium as a photon source: photons start at points of the medium's
/// emission inside `bounds` that point location ([`Scene::medium_at`]) puts in the
/// medium (others are discarded: an unbiased rejection), isotropically.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VolumeEmitter {
    /// Index into [`Scene::media`].
    pub medium: u32,
    /// World box containing the medium's emitting region: the scene's box for the
    /// global medium, else the box of the shapes that have the medium inside (the
    /// scene's box when some shape has it outside), clipped to a grid's bounds.
    pub bounds: Aabb,
}

/// Most surfaces a point-location ray passes before giving up ([`Scene::medium_at`]).
pub const MAX_LOCATE_CROSSINGS: u32 = 256;

/// Most null surfaces (medium boundaries) a path or shadow ray crosses in a row before
/// it gives up: the one null-crossing rule of every walk, a guard against degenerate
/// geometry.
pub const MAX_NULL_CROSSINGS: u32 = 256;

/// A validated scene, ready to render.
#[derive(Debug)]
pub struct Scene {
    /// The file it came from.
    pub file: PathBuf,
    /// Shapes and their BVH.
    pub geometry: Geometry,
    /// Per-shape data (material, light), indexed like `geometry.shapes()`.
    pub shapes: Vec<ShapeInfo>,
    /// Materials (named ones first, then inline ones).
    pub materials: Vec<Material>,
    /// Material names, parallel to `materials` (empty for inline materials).
    pub material_names: Vec<String>,
    /// All lights: those of `lights`, then one area light per emissive shape.
    pub lights: Vec<Light>,
    /// Selection of lights proportional to power (photon emission, `hashbeam info`).
    pub light_sampler: LightSampler,
    /// The choice of light for next-event estimation and for the photon integrator's
    /// equiangular single scattering, by `render.light_selection` (the command line's
    /// `--light-selection` sets it with [`LightSelector::set_mode`]; the same pmf for
    /// light samples and for MIS weights of emitters hit).
    pub light_selector: LightSelector,
    /// The environment light (index into `lights`), if any: at most one per scene.
    pub environment: Option<u32>,
    /// The camera.
    pub camera: Camera,
    /// Render settings from the file.
    pub settings: RenderSettings,
    /// True when some shape has the null material (shadow rays must look through).
    pub has_null_surfaces: bool,
    /// Participating media.
    pub media: Vec<Medium>,
    /// Medium names, parallel to `media`.
    pub medium_names: Vec<String>,
    /// The global medium (index into `media`), filling [`Scene::world_bounds`].
    pub global_medium: Option<u32>,
    /// The box the global medium fills: shapes, camera (the plane of orthographic rays),
    /// point and spot lights, sensors and grid media, padded by 0.1 %. Outside it is
    /// vacuum.
    pub world_bounds: Aabb,
    /// Emissive media as photon sources (after the lights in
    /// [`Scene::photon_sampler`]).
    pub volume_emitters: Vec<VolumeEmitter>,
    /// Photon sources chosen in proportion to power: index `i < lights.len()` is light
    /// `i`, the rest are `volume_emitters`. Without emissive media it makes the same
    /// choices as `light_sampler` (the same weights).
    pub photon_sampler: LightSampler,
    /// The medium each light emits into, parallel to `lights`: the light's `medium`
    /// field, else the media on an emissive shape's sides, else point location
    /// ([`Scene::medium_at`]) at the light; directional lights default to the global
    /// medium.
    pub light_media: Vec<LightMedium>,
    /// The measuring instruments of `sensors` (`hashbeam measure`), with their media.
    pub sensors: Vec<Sensor>,
    /// Per medium (parallel to `media`), the convex regions known to contain it: for the
    /// global medium [`Scene::world_bounds`]; for another medium the
    /// [`Shape::convex_hull`](crate::geometry::Shape::convex_hull) of each shape that has
    /// it inside and another medium (or vacuum) outside. Empty where none is known.
    /// [`Scene::medium_hull`] picks one for a point.
    pub medium_hulls: Vec<Vec<ConvexHull>>,
}

impl Scene {
    /// Reads and validates a scene file.
    ///
    /// # Errors
    /// See the module docs: [`Error::Io`] when the file cannot be read,
    /// [`Error::Syntax`] with line and column, [`Error::Invalid`] with the field path,
    /// [`Error::Within`] for errors in the files it references.
    ///
    /// A Mitsuba 3 XML file (extension `.xml`, or a first character `<`:
    /// [`mitsuba::is_mitsuba`]) is imported ([`mitsuba`]) with the defaults of
    /// [`LoadOptions`]; [`Scene::load_with`] takes `-D` parameters and leniency and
    /// returns the import's warnings.
    pub fn load(path: &Path) -> Result<Scene> {
        Self::load_with(path, &LoadOptions::default()).map(|(s, _)| s)
    }

    /// Reads and validates a scene file, JSON or Mitsuba 3 XML, with `opts`; returns the
    /// scene and the warnings of a Mitsuba import (each substitution of `--lenient`,
    /// each ignored element), for the caller to show.
    ///
    /// # Errors
    /// As [`Scene::load`]; for Mitsuba XML, [`Error::Syntax`] naming the file, line,
    /// column and element; [`Error::Argument`] (`-D`) when `opts.defines` is given for a
    /// JSON scene or names an invalid parameter.
    pub fn load_with(path: &Path, opts: &LoadOptions) -> Result<(Scene, Vec<String>)> {
        let text = read_text(path)?;
        if mitsuba::is_mitsuba(path, &text) {
            let imp = mitsuba::import(path, opts)?;
            let dir = path.parent().unwrap_or(Path::new(""));
            let ctx = build::Ctx { file: path, dir };
            return Ok((build::build(&ctx, imp.desc)?, imp.warnings));
        }
        if let Some((k, v)) = opts.defines.first() {
            return Err(Error::Argument {
                arg: "-D".into(),
                expected: "a Mitsuba XML scene (-D sets its <default> parameters)".into(),
                found: format!("{k}={v} for the JSON scene {}", path.display()),
            });
        }
        Ok((Self::from_json(&text, path)?, Vec::new()))
    }

    /// Validates scene JSON `text` reported as `file` (relative paths in it resolve
    /// against `file`'s directory).
    ///
    /// # Errors
    /// As [`Scene::load`].
    pub fn from_json(text: &str, file: &Path) -> Result<Scene> {
        let desc = parse(text, file)?;
        let dir = file.parent().unwrap_or(Path::new(""));
        let ctx = build::Ctx { file, dir };
        build::build(&ctx, desc)
    }

    /// Closest surface hit with `t` in `(0, t_max)`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<SurfaceHit> {
        self.geometry.intersect(ray, t_max)
    }

    /// [`Scene::intersect`] without a bound, its time added to `probe`'s geometry
    /// intersection stage.
    #[inline(always)]
    pub fn intersect_timed(&self, ray: &Ray, probe: &mut Probe) -> Option<SurfaceHit> {
        let t = probe.start();
        let hit = self.intersect(ray, f32::INFINITY);
        probe.stop(Stage::GeometryIntersection, t);
        hit
    }

    /// The part of medium `m` along `ray` (unit direction) before `t_hit`: `[t0, t1]`,
    /// the global medium clipped to the scene's box; `None` when empty.
    #[inline]
    pub fn medium_segment(&self, m: u32, ray: &Ray, t_hit: f32) -> Option<(f32, f32)> {
        if Some(m) == self.global_medium {
            let (t0, t1) = self.world_bounds.clip(ray.o, ray.d.recip(), 0.0, t_hit)?;
            (t1 > t0).then_some((t0, t1))
        } else {
            (t_hit > 0.0).then_some((0.0, t_hit))
        }
    }

    /// The material of a hit.
    #[inline]
    pub fn material(&self, hit: &SurfaceHit) -> &Material {
        &self.materials[self.shapes[hit.shape as usize].material as usize]
    }

    /// The area light of a hit shape, with its index.
    #[inline]
    pub fn area_light(&self, hit: &SurfaceHit) -> Option<(usize, &Light)> {
        self.shapes[hit.shape as usize]
            .light
            .map(|i| (i as usize, &self.lights[i as usize]))
    }

    /// The environment light, with its index in `lights`: what a ray that leaves the
    /// scene sees ([`Environment::le`]).
    #[inline]
    pub fn environment(&self) -> Option<(usize, &Environment)> {
        let i = self.environment? as usize;
        match &self.lights[i] {
            Light::Environment(env) => Some((i, env)),
            _ => None,
        }
    }

    /// Bounds of all shapes.
    pub fn bounds(&self) -> Aabb {
        self.geometry.bounds()
    }

    /// The medium a ray leaving `hit` in direction `w` travels in, when it was in
    /// `current` before: the interior or exterior by the side of `w`, or `current` when
    /// the surface has no media.
    #[inline]
    pub fn medium_after(&self, hit: &SurfaceHit, w: Vec3, current: Option<u32>) -> Option<u32> {
        match self.shapes[hit.shape as usize].media {
            None => current,
            Some(mi) => {
                if w.dot(hit.ng) < 0.0 {
                    mi.interior
                } else {
                    mi.exterior
                }
            }
        }
    }

    /// Point location: the medium at `p`, found by casting a ray from `p` along `dir` to
    /// the first surface with media on its sides and taking the side `p` is on (its
    /// interior when the ray leaves through it, else its exterior); the global medium when
    /// no such surface is in the way. Surfaces without media are passed through. This is
    /// the medium a path starting at `p` would be in, for scenes whose media boundaries
    /// are closed and consistently labelled. Cost: one BVH query per surface passed.
    pub fn medium_at(&self, p: Vec3, dir: Vec3) -> Option<u32> {
        let d = dir.normalize_or_zero();
        if d == Vec3::ZERO || !p.is_finite() {
            return self.global_medium;
        }
        let mut ray = Ray::new(p, d);
        for _ in 0..MAX_LOCATE_CROSSINGS {
            let Some(hit) = self.intersect(&ray, f32::INFINITY) else {
                return self.global_medium;
            };
            if let Some(mi) = self.shapes[hit.shape as usize].media {
                return if d.dot(hit.ng) > 0.0 {
                    mi.interior
                } else {
                    mi.exterior
                };
            }
            ray = hit.spawn(d);
        }
        self.global_medium
    }

    /// A convex region known to contain the part of medium `m` around `p` (a point in
    /// `m`): the first of [`Scene::medium_hulls`]`[m]` that holds `p` (within `1e-4` of
    /// the scene's size). The medium may be smaller (shapes inside it), never larger, so
    /// no photon of `m` lies outside: the beam estimate's kernels are cut at its planes
    /// ([`crate::integrator::boundary::BeamCuts::with_hull`]).
    pub fn medium_hull(&self, m: u32, p: Vec3) -> Option<&ConvexHull> {
        let eps = 1e-4 * (self.world_bounds.max - self.world_bounds.min).length();
        self.medium_hulls
            .get(m as usize)?
            .iter()
            .find(|h| h.contains(p, eps))
    }

    /// The end of medium `m` along `ray` (unit direction) before `t_max`: the global
    /// medium ends where the ray leaves [`Scene::world_bounds`]; other media end at the
    /// next surface (`t_max`).
    #[inline]
    pub fn medium_end(&self, m: u32, ray: &Ray, t_max: f32) -> f32 {
        if Some(m) != self.global_medium {
            return t_max;
        }
        match self.world_bounds.clip(ray.o, ray.d.recip(), 0.0, t_max) {
            Some((_, t1)) => t1,
            None => 0.0,
        }
    }
}

/// The text of a scene file.
fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        Error::format(
            path,
            format!(
                "expected UTF-8 JSON text, found an invalid byte at offset {}",
                e.utf8_error().valid_up_to()
            ),
        )
    })?;
    Ok(text)
}

/// Parses the JSON with the field path of any error.
fn parse(text: &str, file: &Path) -> Result<desc::SceneDesc> {
    // a UTF-8 byte-order mark (as some Windows editors write) is not JSON: skip it
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    parse_json(text, file)
}

fn parse_json(text: &str, file: &Path) -> Result<desc::SceneDesc> {
    let mut de = serde_json::Deserializer::from_str(text);
    let result: std::result::Result<desc::SceneDesc, _> = serde_path_to_error::deserialize(&mut de);
    let syntax = |path: String, e: serde_json::Error| {
        let full = e.to_string();
        // serde_json appends " at line L column C"; the position goes in front instead
        let mut msg = match full.rfind(" at line ") {
            Some(i) => full[..i].to_string(),
            None => full,
        };
        if e.classify() == serde_json::error::Category::Syntax {
            msg = format!(
                "JSON syntax: {msg}, found {}",
                found_at(text, e.line(), e.column())
            );
        }
        // an unknown position inside a path is shown as `?`: drop it
        let path = path.trim_end_matches(".?").to_string();
        let msg = if path.is_empty() || path == "." || path == "?" {
            msg
        } else {
            format!("field `{path}`: {msg}")
        };
        Error::Syntax {
            file: file.to_path_buf(),
            line: e.line().max(1),
            column: e.column().max(1),
            msg,
        }
    };
    match result {
        Ok(d) => {
            de.end().map_err(|e| syntax(String::new(), e))?;
            Ok(d)
        }
        Err(e) => {
            let path = e.path().to_string();
            Err(syntax(path, e.into_inner()))
        }
    }
}

/// The character at 1-based `line` / `column` of `text`, quoted, for messages.
fn found_at(text: &str, line: usize, column: usize) -> String {
    let c = text
        .lines()
        .nth(line.saturating_sub(1))
        .and_then(|l| l.chars().nth(column.saturating_sub(1)));
    match c {
        Some(c) => format!("`{c}`"),
        None => "the end of the line".to_string(),
    }
}
