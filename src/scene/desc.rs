//! The scene file's serde description: what the JSON may contain, before validation.
//!
//! Every struct denies unknown fields. Kind-specific fields of shapes, materials and
//! lights live in one flat struct per element with a `type` tag; validation
//! (`scene::build`) rejects fields that the given type does not take. This keeps the
//! exact line and column of every syntax and type error (serde reports them while it
//! reads the field), which an internally tagged enum would lose by buffering.

use serde::Deserialize;
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use std::fmt;

/// The top-level scene object.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneDesc {
    /// The camera.
    pub camera: CameraDesc,
    /// Default render settings.
    #[serde(default)]
    pub render: RenderDesc,
    /// Named materials.
    #[serde(default)]
    pub materials: Vec<MaterialDesc>,
    /// Shapes.
    #[serde(default)]
    pub shapes: Vec<ShapeDesc>,
    /// Point, spot, directional and environment lights (area lights are shapes with
    /// `emission`).
    #[serde(default)]
    pub lights: Vec<LightDesc>,
    /// Named participating media.
    #[serde(default)]
    pub media: Vec<MediumDesc>,
    /// The global medium: fills the scene's box wherever no shape says otherwise.
    pub medium: Option<String>,
    /// Measuring instruments (`hashbeam measure`).
    #[serde(default)]
    pub sensors: Vec<SensorDesc>,
}

/// Camera projections.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraType {
    /// Pinhole camera (`fov`).
    #[default]
    Perspective,
    /// Parallel projection (`width`).
    Orthographic,
}

/// Sensor kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorType {
    /// Radiance along one ray.
    Radiance,
    /// Irradiance on a disk or parallelogram patch.
    Irradiance,
    /// Fluence in a probe sphere.
    Fluence,
}

/// A measuring instrument.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorDesc {
    /// Optional name (for the result).
    pub name: Option<String>,
    /// Kind.
    #[serde(rename = "type")]
    pub kind: SensorType,
    /// Radiance: the point the radiance arrives at.
    pub position: Option<[f32; 3]>,
    /// Radiance: the direction the meter looks in (towards the light it measures).
    pub direction: Option<[f32; 3]>,
    /// Irradiance, fluence: centre of the patch or probe.
    pub center: Option<[f32; 3]>,
    /// Irradiance: the patch's front normal (light arriving from that side counts).
    pub normal: Option<[f32; 3]>,
    /// Irradiance, fluence: radius of the disk patch or probe sphere.
    pub radius: Option<f32>,
    /// Irradiance (parallelogram patch): a corner.
    pub corner: Option<[f32; 3]>,
    /// Irradiance (parallelogram patch): first edge from the corner.
    pub edge_u: Option<[f32; 3]>,
    /// Irradiance (parallelogram patch): second edge; the front normal is along
    /// `edge_u x edge_v`.
    pub edge_v: Option<[f32; 3]>,
    /// Irradiance: the patch is the whole of the named quad or disk shape, on its front
    /// (the side its normal faces), lifted off it by `offset`.
    pub shape: Option<String>,
    /// Irradiance on a `shape`: the side measured (default `front`).
    pub side: Option<SideName>,
    /// Irradiance on a `shape`: the distance the patch is lifted off the shape towards the
    /// side measured (default 1e-4 of the patch's extent, its largest distance from its centre).
    pub offset: Option<f32>,
    /// The medium the sensor is in (default: found by point location).
    pub medium: Option<String>,
}

/// The side of a shape an irradiance sensor on it measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SideName {
    /// The side the shape's normal faces (`edge_u x edge_v` of a quad, `normal` of a
    /// disk, reversed by `flip_normals`).
    Front,
    /// The other side.
    Back,
}

/// Medium kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MediumType {
    /// Constant coefficients.
    Homogeneous,
    /// An OpenVDB or Mitsuba `.vol` density grid times the coefficients.
    Grid,
}

/// A participating medium.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MediumDesc {
    /// Name (required, unique, not `vacuum`).
    pub name: Option<String>,
    /// Kind.
    #[serde(rename = "type")]
    pub kind: MediumType,
    /// Absorption coefficient (1 / scene unit; per unit density for grids).
    pub sigma_a: Option<Triple>,
    /// Scattering coefficient (1 / scene unit; per unit density for grids).
    pub sigma_s: Option<Triple>,
    /// Phase function.
    pub phase: Option<PhaseDesc>,
    /// Grid: OpenVDB file, or Mitsuba `.vol` file (by extension), relative to the scene
    /// file.
    pub file: Option<String>,
    /// Grid: name of the float grid in the file.
    pub grid: Option<String>,
    /// Grid: factor on the densities.
    pub density_scale: Option<f32>,
    /// Grid: placement in the scene, after the file's own index-to-world map.
    pub transform: Option<TransformDesc>,
    /// Emitted radiance `Le` (source term `sigma_a * Le`), or the RGB factor on an
    /// emission grid (default 1 with a grid).
    pub emission: Option<Triple>,
    /// Grid: name of the float grid in `file` that gives the emission (e.g.
    /// `temperature`, `flame`).
    pub emission_grid: Option<String>,
    /// Grid: how the emission grid maps to `Le` (default `scale`).
    pub emission_mode: Option<EmissionMode>,
    /// Grid from a `.vol` file: place the cells in the unit cube before `transform`
    /// (Mitsuba's convention) instead of in the box stored in the file (default false).
    pub unit_cube: Option<bool>,
}

/// How an emission grid's values become emitted radiance.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EmissionMode {
    /// `Le = value * emission`.
    Scale,
    /// `Le = blackbody_rgb(value in kelvin) * emission`.
    Blackbody,
}

/// Phase function kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PhaseType {
    /// Uniform over the sphere.
    Isotropic,
    /// Henyey-Greenstein.
    Hg,
}

/// A phase function.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseDesc {
    /// Kind.
    #[serde(rename = "type")]
    pub kind: PhaseType,
    /// Henyey-Greenstein mean cosine.
    pub g: Option<f32>,
}

/// Render settings stored in the scene (command-line options override them).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderDesc {
    /// The integrator (default: path).
    pub integrator: Option<Integrator>,
    /// Path tracer: samples per pixel.
    pub spp: Option<u32>,
    /// Largest number of scattering events on a path.
    pub max_depth: Option<u32>,
    /// Photon mapping: passes.
    pub passes: Option<u32>,
    /// Photon mapping: photons emitted per pass.
    pub photons: Option<u64>,
    /// Photon mapping: camera samples per pixel per pass.
    pub pass_spp: Option<u32>,
    /// Photon mapping: one final-gather ray at the first diffuse hit.
    pub final_gather: Option<bool>,
    /// Photon mapping: renormalise the kernels at boundaries (segment ends, face edges).
    pub boundary_correction: Option<bool>,
    /// Photon mapping: how single scattering of direct light is counted.
    pub single_scatter: Option<SingleScatterName>,
    /// Photon mapping: neighbours for the density radius.
    pub k: Option<u32>,
    /// Photon mapping: largest density radius (scene units).
    pub r_max: Option<f32>,
    /// How next-event estimation chooses a light: `power` or `spatial` (the default).
    pub light_selection: Option<crate::light::LightSelection>,
}

/// The integrators: the one enum of their names, for scene files (`render.integrator`),
/// the command line (`--integrator`) and checkpoints (re-exported as
/// `hashbeam::integrator::Integrator`; it lives here, below the integrators, because the
/// scene file names it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Integrator {
    /// The unbiased volumetric path tracer.
    #[default]
    Path,
    /// Progressive volumetric photon mapping.
    Photon,
    /// Progressive photon mapping with reverse (camera) photon maps.
    Reverse,
}

impl Integrator {
    /// Every integrator, in the order `--help` lists them.
    pub const ALL: [Integrator; 3] = [Integrator::Path, Integrator::Photon, Integrator::Reverse];

    /// The name in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Path => "path",
            Integrator::Photon => "photon",
            Integrator::Reverse => "reverse",
        }
    }
}

impl std::fmt::Display for Integrator {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Integrator {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        Self::ALL
            .iter()
            .find(|k| k.name() == s)
            .copied()
            .ok_or_else(|| {
                let names: Vec<&str> = Self::ALL.iter().map(|k| k.name()).collect();
                format!("expected one of {}, found `{s}`", names.join(", "))
            })
    }
}

/// How the photon integrator counts single scattering of direct light in media.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SingleScatterName {
    /// Volume photons include first-scatter events.
    Photons,
    /// Next-event estimation along camera segments.
    Nee,
}

impl SingleScatterName {
    /// The name in scene files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            SingleScatterName::Photons => "photons",
            SingleScatterName::Nee => "nee",
        }
    }
}

/// The camera.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDesc {
    /// Projection (default perspective).
    #[serde(rename = "type")]
    pub kind: Option<CameraType>,
    /// Orthographic: view width in scene units across the image's horizontal side.
    pub width: Option<f32>,
    /// Eye position.
    pub position: Option<[f32; 3]>,
    /// Point looked at.
    pub look_at: Option<[f32; 3]>,
    /// Up direction.
    pub up: Option<[f32; 3]>,
    /// Camera-to-world 4x4 matrix, row-major.
    pub matrix: Option<Vec<f32>>,
    /// Perspective: vertical field of view (degrees).
    pub fov: Option<f32>,
    /// `[width, height]` in pixels.
    pub resolution: Option<[u32; 2]>,
    /// The medium the camera sits in (default: the global medium).
    pub medium: Option<String>,
    /// The pixel reconstruction filter (default: box of radius 0.5, the pixel).
    pub filter: Option<FilterDesc>,
}

/// Pixel filter kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FilterType {
    /// Uniform.
    Box,
    /// Triangle.
    Tent,
    /// Truncated Gaussian.
    Gaussian,
}

/// A pixel reconstruction filter (`camera.filter`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FilterDesc {
    /// Kind.
    #[serde(rename = "type")]
    pub kind: FilterType,
    /// Half width in pixels (default: box 0.5, tent 1, gaussian 4 stddev).
    pub radius: Option<f32>,
    /// Gaussian: standard deviation in pixels (default 0.5).
    pub stddev: Option<f32>,
}

/// Material kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MaterialType {
    /// Lambertian.
    Diffuse,
    /// Perfect mirror.
    Mirror,
    /// Smooth dielectric.
    Dielectric,
    /// Invisible medium boundary.
    Null,
}

/// A material (named in `materials`, or inline in a shape without a name).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialDesc {
    /// Name (required in `materials`).
    pub name: Option<String>,
    /// Kind.
    #[serde(rename = "type")]
    pub kind: MaterialType,
    /// Diffuse albedo.
    pub albedo: Option<Triple>,
    /// Mirror reflectance.
    pub reflectance: Option<Triple>,
    /// Dielectric index of refraction.
    pub ior: Option<f32>,
    /// Dielectric transmission tint.
    pub tint: Option<Triple>,
}

/// A shape's material: a name from `materials` or an inline material.
#[derive(Debug)]
pub enum MaterialRef {
    /// By name.
    Name(String),
    /// Inline.
    Inline(Box<MaterialDesc>),
}

impl<'de> Deserialize<'de> for MaterialRef {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = MaterialRef;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a material name or an inline material object")
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<MaterialRef, E> {
                Ok(MaterialRef::Name(v.to_string()))
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<MaterialRef, A::Error> {
                MaterialDesc::deserialize(de::value::MapAccessDeserializer::new(map))
                    .map(|m| MaterialRef::Inline(Box::new(m)))
            }
        }
        d.deserialize_any(V)
    }
}

/// Shape kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShapeType {
    /// Triangle mesh from an OBJ or PLY file.
    Mesh,
    /// Parallelogram.
    Quad,
    /// Axis-aligned box (before the transform).
    Box,
    /// Sphere.
    Sphere,
    /// Disk.
    Disk,
}

/// A shape.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeDesc {
    /// Optional name (for messages and `info`).
    pub name: Option<String>,
    /// Kind.
    #[serde(rename = "type")]
    pub kind: ShapeType,
    /// Mesh: OBJ or PLY file (by extension `.ply`), relative to the scene file.
    pub file: Option<String>,
    /// Mesh: `true`: flat shading (the file's vertex normals dropped); `false`: smooth
    /// shading (the file's normals, else angle-weighted vertex normals computed);
    /// absent: the file's normals if it has them (else flat).
    pub face_normals: Option<bool>,
    /// Mesh, quad, box, disk: turn the shape inside out (front side, emission and
    /// interior / exterior swap sides).
    pub flip_normals: Option<bool>,
    /// Quad: a corner.
    pub corner: Option<[f32; 3]>,
    /// Quad: first edge from the corner.
    pub edge_u: Option<[f32; 3]>,
    /// Quad: second edge from the corner.
    pub edge_v: Option<[f32; 3]>,
    /// Box: lower corner.
    pub min: Option<[f32; 3]>,
    /// Box: upper corner.
    pub max: Option<[f32; 3]>,
    /// Sphere, disk: centre.
    pub center: Option<[f32; 3]>,
    /// Sphere, disk: radius.
    pub radius: Option<f32>,
    /// Disk: normal (front side).
    pub normal: Option<[f32; 3]>,
    /// Material.
    pub material: Option<MaterialRef>,
    /// Emitted radiance (makes the shape an area light).
    pub emission: Option<Triple>,
    /// Emit from both sides.
    pub two_sided: Option<bool>,
    /// Object-to-world transform.
    pub transform: Option<TransformDesc>,
    /// Medium inside the shape (the side opposite its normal).
    pub interior: Option<String>,
    /// Medium outside the shape.
    pub exterior: Option<String>,
}

/// An object-to-world transform: `translate * rotate * scale`, or a matrix.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformDesc {
    /// Translation.
    pub translate: Option<[f32; 3]>,
    /// Rotation: degrees about x, then y, then z (fixed axes).
    pub rotate: Option<[f32; 3]>,
    /// Scale: one factor or one per axis.
    pub scale: Option<Triple>,
    /// 4x4 matrix, row-major (excludes the other fields).
    pub matrix: Option<Vec<f32>>,
}

/// Light kinds (area lights are emissive shapes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightType {
    /// Point light.
    Point,
    /// Spot light.
    Spot,
    /// Directional light.
    Directional,
    /// Environment light (a constant or a lat-long image; at most one).
    Environment,
}

/// A light.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightDesc {
    /// Optional name.
    pub name: Option<String>,
    /// Kind.
    #[serde(rename = "type")]
    pub kind: LightType,
    /// Point, spot: position.
    pub position: Option<[f32; 3]>,
    /// Point, spot: intensity (W/sr).
    pub intensity: Option<Triple>,
    /// Spot: axis; directional: direction of travel.
    pub direction: Option<[f32; 3]>,
    /// Spot: a point on the axis (instead of `direction`).
    pub look_at: Option<[f32; 3]>,
    /// Spot: half angle of the cone (degrees).
    pub cone_angle: Option<f32>,
    /// Spot: half angle where the falloff starts (degrees).
    pub falloff_start: Option<f32>,
    /// Directional: irradiance (W/m^2).
    pub irradiance: Option<Triple>,
    /// Environment: constant radiance (W/(m^2 sr)), instead of `file`.
    pub radiance: Option<Triple>,
    /// Environment: a lat-long image (EXR or Radiance HDR), relative to the scene file.
    pub file: Option<String>,
    /// Environment: factor on the radiance.
    pub scale: Option<f32>,
    /// Environment: a rotation of the sky (light frame to world).
    pub transform: Option<TransformDesc>,
    /// The medium the light sits in (default: found by point location).
    pub medium: Option<String>,
}

/// Three numbers given as one number (all equal) or an array of three.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triple(pub [f32; 3]);

impl<'de> Deserialize<'de> for Triple {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Triple;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number or an array of 3 numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Triple, E> {
                Ok(Triple([v as f32; 3]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Triple, E> {
                Ok(Triple([v as f32; 3]))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Triple, E> {
                Ok(Triple([v as f32; 3]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Triple, A::Error> {
                let mut out = [0.0f32; 3];
                for (i, o) in out.iter_mut().enumerate() {
                    *o = seq
                        .next_element::<f32>()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(4, &self));
                }
                Ok(Triple(out))
            }
        }
        d.deserialize_any(V)
    }
}
