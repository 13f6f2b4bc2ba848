//! Progressive photon mapping with *reverse* (camera) photon maps (PAPER.md section 1,
//! the variant Lumicept uses): camera points are stored with integration spheres, light
//! paths find the points whose spheres they hit and deposit their energy there.
//!
//! # One pass
//!
//! Pass `i = 1, 2, ...` (see [`render`]):
//! 1. **Camera points**: [`ReverseOptions::pass_spp`] camera paths per pixel, sample `s`
//!    of pixel `p` keyed by `(seed, stream::CAMERA, p, s)` with `s` counted over all
//!    passes. A camera path passes null surfaces, follows specular surfaces (BSDF
//!    sampling) and ends at its first non-specular event, where it stores one point:
//!    * **in a medium**: along every camera segment in a medium (up to the next surface)
//!      one free-flight distance sample (`Medium::sample_interaction`, the sampling of
//!      the light paths and of the path tracer): a real scattering event stores a
//!      *volume point* at the event with weight `beta * sigma_s T / pdf` (the event's
//!      weight) and ends the path; escaping multiplies `beta` by the escape weight and
//!      the path goes on to the surface; absorption ends it;
//!    * **on a diffuse surface**: direct light by next-event estimation
//!      ([`super::direct`], as `photon` does: one light chosen by power with a shadow
//!      ray, MIS with one BSDF-sampled ray for area lights) is added to the pixel at
//!      once, and a *surface point* with weight `beta` is stored;
//!    * emitters met through specular chains add their emission at once.
//!
//!    Every point gets the radius
//!    `r = pixel_radius * max(l, near) * theta_px * s_i` with `l` the length of the
//!    camera path from the eye to the point (through specular bounces), `near` a floor
//!    ([`ReverseOptions::near`], 5 % of the scene diagonal) that keeps the variance of
//!    points next to the eye finite, `theta_px =
//!    2 tan(fov_y / 2) / height` the angular size of a pixel, `pixel_radius` the
//!    scene-level factor ([`ReverseOptions::pixel_radius`], in pixel footprints) and
//!    `s_i^2` the progressive factor of `photon` ([`progressive_scale_sq`], Knaus &
//!    Zwicker with `r^2` for both the 2D surface kernel and the 2D beam kernel).
//! 2. **Maps**: points grouped by medium (volume maps) and by shape (surface maps), each
//!    in Morton order with one index of [`ReverseOptions::index`], built concurrently,
//!    largest first ([`super::groups`]).
//! 3. **Light paths** ([`super::lightpath`]: the emission and propagation of `photon`,
//!    path `j` keyed by `(seed, stream::PHOTON, i, j)`):
//!    * along every light segment in medium `m` (power `Phi` at its start) a `crossing`
//!      query over `m`'s volume points: a point whose sphere the segment meets, with the
//!      projection `t` of its centre inside the segment, receives
//!      `W * K(d^2 / r^2) / r^2 * phase(wo, -d) * T(t) * Phi` (the beam-vs-point
//!      estimate: the kernel normalised in 2D over the sphere's cross-section, `d` the
//!      distance from the centre to the segment's line, `T` the transmittance along the
//!      light segment from its start to `t`, one `Medium::transmittance_track` walk per
//!      segment that meets points). All segments count, those straight from the light
//!      too (single scattering of direct light, as `photon`'s default
//!      `SingleScatter::Photons`);
//!    * at every diffuse, reflecting surface hit (power `Phi` arriving along `w`) except
//!      the first event of a path (direct light: counted by NEE at the camera point) a
//!      `covering` query over the shape's surface points: a point with a normal within
//!      `NORMAL_COS` of the hit's receives `W * K(|x - x_c|^2 / r^2) / r^2 *
//!      f(wo, -w) * Phi`.
//! 4. **Splatting**: light paths run in chunks of [`CHUNK`] on the rayon pool, a *wave*
//!    of [`WAVE`] chunks (at least four per thread) at a time; every chunk lists its
//!    deposits `(point, value)`, and after each wave the lists are added to per-point
//!    `f64` accumulators in chunk order on the calling thread. Then every point's sum goes to
//!    its pixel. No float is added concurrently, so the image is the same for any
//!    thread count.
//!
//! Light transport paths are counted once each: `E S* L` (emission) and `E S* D L`
//! (direct) on the camera side, every other path ending at a diffuse camera point or a
//! camera point in a medium by the light-path deposits. The image is the mean of the
//! passes (every pass has the same weight, as in `photon`).
//!
//! # Cost and memory
//!
//! Per pass: the camera paths (one BVH query per segment, a shadow ray or two per
//! surface point); maps: a Morton sort and one index build per map over all camera
//! points (about `pixels * pass_spp` points); light paths: one `crossing` query per
//! medium segment and one `covering` query per diffuse hit (`--stats` prints both
//! counts). Memory per camera point: its record while the pass's points are grouped
//! (`size_of::<CameraPoint>()`, about 140 bytes, held twice during the grouping), then
//! the map columns (44 bytes, plus the 72-byte surface hit for surface points) and a
//! 24-byte accumulator, plus the index (`IndexStats::bytes`); 16 bytes per deposit of
//! the wave in flight. Only one pass's points and maps are alive at a time.
//!
//! # Options
//!
//! | option | meaning | default |
//! |---|---|---|
//! | `light_paths` | light paths per pass | 200 000 |
//! | `passes` | passes (an upper bound with `time_limit`) | 16 |
//! | `pass_spp` | camera paths per pixel per pass | 1 |
//! | `index` | the index of every camera-point map | `hashtree` (the fastest on the shipped scenes in this mode: README "The hashtree") |
//! | `kernel` | `constant` or `biweight` | `biweight` |
//! | `alpha` | progressive radius parameter in (0, 1) | 2/3 |
//! | `pixel_radius` | first-pass radius in pixel footprints at the point's path length | 2 |
//! | `near` | shortest path length of the radius rule (scene units) | 5 % of the diagonal of `Scene::world_bounds` |
//! | `max_depth` | events per light path and surface events per camera path | scene `render.max_depth` |
//! | `boundary_correction` | surface kernels renormalised at quad and box face edges, about the camera point, and volume points' disks (about the camera point, perpendicular to the light segment) at the faces of the box holding the medium ([`crate::scene::Scene::medium_hull`], [`BeamCuts::weight_about`]; other boundaries of a medium are not cut) ([`crate::integrator::boundary`]) | true |

use crate::error::{Error, Result};
use crate::film::{Film, accumulate};
use crate::geometry::SurfaceHit;
use crate::index::{BuildOptions, CrossingHit, Index, IndexKind, Sphere, SphereIndex};
use crate::integrator::boundary::{BeamCuts, FaceCuts};
use crate::integrator::direct::{Vertex, direct_light};
use crate::integrator::groups::{build_largest_first, group_by_slot, morton_order};
use crate::integrator::kernel::{Kernel, NORMAL_COS, kernel_weight, progressive_scale_sq};
use crate::integrator::lightpath::{History, LightPaths, LightVisitor, trace_light_path};
use crate::integrator::progressive::{
    CameraWalk, PassDone, PassSink, PassSize, ProgressiveOptions, SurfaceStep, camera_tiles, check,
    resolution, run_passes, with_threads,
};

/// Default `near` distance as a fraction of the scene diagonal (the diagonal of
/// `Scene::world_bounds`): `near = 0.05 * diagonal`.
pub const DEFAULT_NEAR_DIAGONAL_FRACTION: f32 = 0.05;
use crate::material::{Material, TransportMode};
use crate::math::{Ray, Vec3};
use crate::medium::{MediumEvent, Transmittance};
use crate::profile::{Probe, Profile, Stage};
use crate::sampling::Rng;
use crate::scene::{Scene, rules};
use crate::spectrum::Rgb;
use rayon::prelude::*;
use std::ops::Range;
use std::time::{Duration, Instant};

/// Light paths per parallel work item.
pub const CHUNK: u64 = 1024;

/// Chunks of light paths traced between two rounds of adding deposits (at least four
/// per thread). Larger waves wait less at the wave's end (the slowest chunk) and hold
/// more deposits (16 bytes each; cornell_fog at 384x384: about 10 per light path, so
/// about 10 MiB per wave). The image does not depend on it.
pub const WAVE: u64 = 64;

/// Options of the reverse photon-mapping renderer (see the module docs for the table).
#[derive(Clone, Debug)]
pub struct ReverseOptions {
    /// The schedule (passes as units), its range, time limit, partial writes, seed,
    /// threads, profile and cancel flag.
    pub run: ProgressiveOptions,
    /// Light paths per pass.
    pub light_paths: u64,
    /// Camera paths per pixel per pass.
    pub pass_spp: u32,
    /// The index structure of every camera-point map.
    pub index: IndexKind,
    /// Index build options (`density_radius` is ignored).
    pub build: BuildOptions,
    /// Kernel of the estimates.
    pub kernel: Kernel,
    /// Progressive radius parameter in (0, 1).
    pub alpha: f32,
    /// First-pass radius in pixel footprints (the scene-level factor of the radius
    /// rule), `> 0`.
    pub pixel_radius: f32,
    /// Shortest path length the radius rule uses (scene units): a point nearer the eye
    /// gets the radius of one at this distance. Without it, volume points next to a
    /// camera inside a medium get vanishing spheres: a point's estimate has variance
    /// `~ 1 / r^2 ~ 1 / l^2`, and `int 1 / l^2 dl` diverges at the eye (fireflies).
    pub near: f32,
    /// Events per light path; surface events per camera path.
    pub max_depth: u32,
    /// Renormalise the surface kernels at the edges of quad and box faces
    /// ([`crate::integrator::boundary::FaceCuts`], centred on the camera point: the light
    /// hits that reach a point near an edge fill only the part of its disk inside the
    /// face). Default true. The volume points are not corrected (module docs).
    pub boundary_correction: bool,
    /// Build the maps of a pass concurrently, largest first.
    pub parallel_build: bool,
}

impl ReverseOptions {
    /// Defaults for `scene` (see the module docs).
    pub fn new(scene: &Scene) -> Self {
        Self {
            run: ProgressiveOptions::new(16),
            light_paths: 200_000,
            pass_spp: 1,
            index: IndexKind::Hashtree,
            build: BuildOptions::tuned(IndexKind::Hashtree),
            kernel: Kernel::Biweight,
            alpha: 2.0 / 3.0,
            pixel_radius: 2.0,
            near: {
                let diag = scene.world_bounds.extent().length();
                if diag.is_finite() && diag > 0.0 {
                    DEFAULT_NEAR_DIAGONAL_FRACTION * diag
                } else {
                    0.0
                }
            },
            max_depth: scene.settings.max_depth,
            boundary_correction: true,
            parallel_build: true,
        }
    }

    /// [`ReverseOptions::new`] with the scene's `render` block applied (`passes`,
    /// `photons` as light paths per pass, `pass_spp`, `boundary_correction`): what
    /// `hashbeam render` and `hashbeam compare` start from before their flags.
    pub fn from_scene(scene: &Scene) -> Self {
        let mut o = Self::new(scene);
        let set = &scene.settings;
        if let Some(bc) = set.boundary_correction {
            o.boundary_correction = bc;
        }
        if let Some(n) = set.passes {
            o.run.passes = n;
        }
        if let Some(n) = set.photons {
            o.light_paths = n;
        }
        if let Some(n) = set.pass_spp {
            o.pass_spp = n;
        }
        o
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Setting`] naming the field (`light_paths`, `pass_spp`, `alpha`,
    /// `pixel_radius`, `near`, `run.*`).
    pub fn validate(&self) -> Result<()> {
        check(
            "light_paths",
            rules::photons(self.light_paths),
            self.light_paths,
        )?;
        check("pass_spp", rules::pass_spp(self.pass_spp), self.pass_spp)?;
        check("alpha", rules::alpha(self.alpha), self.alpha)?;
        let footprints = !(self.pixel_radius.is_finite() && self.pixel_radius > 0.0);
        check(
            "pixel_radius",
            footprints.then_some("a finite number of pixel footprints > 0"),
            self.pixel_radius,
        )?;
        let near = !(self.near.is_finite() && self.near >= 0.0);
        check("near", near.then_some("a finite distance >= 0"), self.near)?;
        self.run.validate()
    }

    /// Every setting that changes the image, as `(name, canonical value)` sorted by
    /// name (as [`crate::integrator::photon::PhotonOptions::settings`]; `photons` is the
    /// light paths per pass).
    pub fn settings(&self, scene: &Scene) -> Vec<(String, String)> {
        let mut v = vec![
            ("alpha".to_string(), format!("{:?}", self.alpha)),
            (
                "boundary_correction".into(),
                self.boundary_correction.to_string(),
            ),
            ("index".into(), self.index.to_string()),
            ("kernel".into(), self.kernel.to_string()),
            ("max_depth".into(), self.max_depth.to_string()),
            ("near".into(), format!("{:?}", self.near)),
            ("pass_spp".into(), self.pass_spp.to_string()),
            ("photons".into(), self.light_paths.to_string()),
            ("pixel_radius".into(), format!("{:?}", self.pixel_radius)),
            ("resolution".into(), resolution(scene)),
        ];
        v.sort();
        v
    }
}

/// Which points a map holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PointKey {
    /// Volume points of medium `m`.
    Volume(u32),
    /// Surface points on shape `s`.
    Surface(u32),
}

/// A camera point while the pass's points are collected.
#[derive(Clone, Copy, Debug)]
struct CameraPoint {
    p: Vec3,
    wo: Vec3,
    weight: Rgb,
    radius: f32,
    pixel: u32,
    slot: u32,
    hit: Option<SurfaceHit>,
}

/// One map of camera points: columns in Morton order and the index over their spheres.
pub struct PointMap {
    /// What it holds.
    pub key: PointKey,
    /// Positions.
    pub position: Vec<Vec3>,
    /// Unit directions towards the camera (along the camera path).
    pub wo: Vec<Vec3>,
    /// Camera weights (throughput, with `sigma_s T / pdf` for volume points).
    pub weight: Vec<Rgb>,
    /// Squared radii.
    pub radius_sq: Vec<f32>,
    /// The largest radius (0 when empty).
    pub radius_max: f32,
    /// Pixel of each point (row-major).
    pub pixel: Vec<u32>,
    /// The surface hits (surface maps only).
    pub hit: Vec<SurfaceHit>,
    /// The index over the spheres.
    pub index: Index,
    /// Id of the first point in the pass's accumulators.
    pub offset: u32,
}

impl PointKey {
    /// `volume` or `surface`.
    pub fn kind_name(self) -> &'static str {
        match self {
            PointKey::Volume(_) => "volume",
            PointKey::Surface(_) => "surface",
        }
    }
}

/// Writes camera-point maps as one PLY sphere set (`--dump-photons` of the reverse
/// integrator): per point its position and radius (`x y z radius`), its camera weight as
/// `r g b` and its unit direction towards the camera as `dx dy dz`, the maps one after
/// the other in the given order, each in its index's (Morton) order; `hashbeam bench
/// --spheres` reads the file.
///
/// # Errors
/// [`Error::Io`] naming the file when it cannot be written.
pub fn write_ply_point_maps(path: &std::path::Path, maps: &[&PointMap]) -> Result<()> {
    let n: usize = maps.iter().map(|m| m.len()).sum();
    let mut spheres = Vec::with_capacity(n);
    let mut power = Vec::with_capacity(n);
    let mut direction = Vec::with_capacity(n);
    for m in maps {
        for (p, &r2) in m.position.iter().zip(&m.radius_sq) {
            spheres.push(Sphere::new(*p, r2.sqrt()));
        }
        power.extend_from_slice(&m.weight);
        direction.extend_from_slice(&m.wo);
    }
    crate::ply::write_ply(
        path,
        &crate::ply::SphereSet {
            spheres,
            power: Some(power),
            direction: Some(direction),
        },
    )
}

impl PointMap {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    fn build(
        key: PointKey,
        pts: &[CameraPoint],
        kind: IndexKind,
        opts: &BuildOptions,
    ) -> Result<Self> {
        let order = morton_order(pts.len(), |i| pts[i].p);
        let pts: Vec<CameraPoint> = order.iter().map(|&i| pts[i as usize]).collect();
        let spheres: Vec<Sphere> = pts.iter().map(|p| Sphere::new(p.p, p.radius)).collect();
        let plain = BuildOptions {
            density_radius: None,
            ..opts.clone()
        };
        let index = Index::build(kind, &spheres, &plain).map_err(Error::from)?;
        Ok(PointMap {
            key,
            position: pts.iter().map(|p| p.p).collect(),
            wo: pts.iter().map(|p| p.wo).collect(),
            weight: pts.iter().map(|p| p.weight).collect(),
            radius_sq: pts.iter().map(|p| p.radius * p.radius).collect(),
            radius_max: pts.iter().map(|p| p.radius).fold(0.0f32, f32::max),
            pixel: pts.iter().map(|p| p.pixel).collect(),
            hit: pts.iter().filter_map(|p| p.hit).collect(),
            index,
            offset: 0,
        })
    }
}

/// The camera-point maps of one pass, with lookup by medium and shape.
pub struct PointMaps {
    /// All maps.
    pub maps: Vec<PointMap>,
    volume_of: Vec<Option<u32>>,
    surface_of: Vec<Option<u32>>,
    /// Points in all maps.
    pub total: usize,
    /// Wall time of building all maps.
    pub build_wall: Duration,
}

impl PointMaps {
    /// A readable name of a map: `volume:haze`, `surface:floor` (the shape's index when
    /// it has no name).
    pub fn name(&self, scene: &Scene, key: PointKey) -> String {
        match key {
            PointKey::Volume(m) => format!(
                "volume:{}",
                scene
                    .medium_names
                    .get(m as usize)
                    .cloned()
                    .unwrap_or_default()
            ),
            PointKey::Surface(s) => match scene.shapes.get(s as usize) {
                Some(sh) if !sh.name.is_empty() => format!("surface:{}", sh.name),
                _ => format!("surface:shape {s}"),
            },
        }
    }

    /// The volume map of medium `m`.
    #[inline]
    pub fn volume(&self, m: u32) -> Option<&PointMap> {
        let i = (*self.volume_of.get(m as usize)?)?;
        Some(&self.maps[i as usize])
    }

    /// The surface map of shape `s`.
    #[inline]
    pub fn surface(&self, s: u32) -> Option<&PointMap> {
        let i = (*self.surface_of.get(s as usize)?)?;
        Some(&self.maps[i as usize])
    }

    fn build(scene: &Scene, pts: &[CameraPoint], opts: &ReverseOptions) -> Result<Self> {
        let t0 = Instant::now();
        let n_media = scene.media.len();
        let n_shapes = scene.shapes.len();
        let slots = n_media + n_shapes;
        let (sorted, starts) = group_by_slot(pts, slots, |p| p.slot as usize);
        let groups: Vec<(PointKey, &[CameraPoint])> = (0..slots)
            .filter(|&s| starts[s + 1] > starts[s])
            .map(|s| {
                let key = if s < n_media {
                    PointKey::Volume(s as u32)
                } else {
                    PointKey::Surface((s - n_media) as u32)
                };
                (key, &sorted[starts[s]..starts[s + 1]])
            })
            .collect();
        let build = |(key, g): &(PointKey, &[CameraPoint])| {
            PointMap::build(*key, g, opts.index, &opts.build)
        };
        let mut maps = build_largest_first(&groups, |g| g.1.len(), opts.parallel_build, build)?;
        let mut volume_of = vec![None; n_media];
        let mut surface_of = vec![None; n_shapes];
        let mut total = 0usize;
        for (i, m) in maps.iter_mut().enumerate() {
            m.offset = total as u32;
            total += m.len();
            match m.key {
                PointKey::Volume(o) => volume_of[o as usize] = Some(i as u32),
                PointKey::Surface(o) => surface_of[o as usize] = Some(i as u32),
            }
        }
        Ok(PointMaps {
            maps,
            volume_of,
            surface_of,
            total,
            build_wall: t0.elapsed(),
        })
    }
}

/// The radius rule's pixel angle `2 tan(fov_y / 2) / height` (radians).
pub fn pixel_angle(scene: &Scene) -> f32 {
    let cam = &scene.camera;
    2.0 * (cam.fov_y.to_radians() * 0.5).tan() / cam.height.max(1) as f32
}

/// Follows camera ray `ray` of pixel `(x, y)` (its numbers from `rng`, as the camera
/// tile loop drew them): returns the radiance added to the pixel at once (emission
/// through specular chains, direct light at the surface point) and appends its camera
/// point (if any) to `out`.
#[allow(clippy::too_many_arguments)]
fn camera_path(
    scene: &Scene,
    opts: &ReverseOptions,
    radius_scale: f32,
    x: u32,
    y: u32,
    ray: &Ray,
    rng: &mut Rng,
    out: &mut Vec<CameraPoint>,
    probe: &mut Probe,
) -> Rgb {
    let cam = &scene.camera;
    let pixel = y * cam.width + x;
    let mut l = Rgb::BLACK;
    let mut walk = CameraWalk::new(*ray, cam.medium);
    let mut length = 0.0f32;
    let n_media = scene.media.len() as u32;
    loop {
        let ray = walk.ray;
        let hit = scene.intersect_timed(&ray, probe);
        // one free-flight sample along the medium segment
        if let Some(m) = walk.medium {
            let t_hit = hit.map_or(f32::INFINITY, |h| h.t);
            if let Some((t0, t1)) = scene.medium_segment(m, &ray, t_hit) {
                let sub = Ray::new(ray.at(t0), ray.d);
                match scene.media[m as usize].sample_interaction(&sub, t1 - t0, rng) {
                    MediumEvent::Scatter { t, p, weight } => {
                        let w = walk.beta * weight;
                        if !w.is_black() && w.is_finite() {
                            out.push(CameraPoint {
                                p,
                                wo: -ray.d,
                                weight: w,
                                radius: radius_scale * (length + t0 + t).max(opts.near),
                                pixel,
                                slot: m,
                                hit: None,
                            });
                        }
                        return l;
                    }
                    MediumEvent::Absorb { .. } => return l,
                    MediumEvent::Escape { weight } => {
                        walk.beta *= weight;
                        if walk.beta.is_black() || !walk.beta.is_finite() {
                            return l;
                        }
                    }
                }
            }
        }
        let Some(hit) = hit else {
            // the environment seen directly or through specular chains
            if let Some((_, env)) = scene.environment() {
                l += walk.beta * env.le(ray.d);
            }
            return l;
        };
        length += hit.t;
        let wo = -ray.d;
        if let Some((_, light)) = scene.area_light(&hit) {
            l += walk.beta * light.radiance(hit.ng, wo);
        }
        let mat = scene.material(&hit);
        let medium = walk.medium;
        match walk.at_surface(scene, &hit, mat, opts.max_depth) {
            SurfaceStep::Crossed => continue,
            SurfaceStep::End => return l,
            SurfaceStep::Scatter => {}
        }
        if !mat.is_specular() {
            let v = Vertex::Surface {
                hit: &hit,
                mat,
                medium,
            };
            l += walk.beta * direct_light(scene, &v, wo, false, rng, probe);
            let reflects = !matches!(mat, Material::Diffuse { albedo } if albedo.is_black());
            if reflects {
                out.push(CameraPoint {
                    p: hit.p,
                    wo,
                    weight: walk.beta,
                    radius: radius_scale * length.max(opts.near),
                    pixel,
                    slot: n_media + hit.shape,
                    hit: Some(hit),
                });
            }
            return l;
        }
        if walk.sample_bsdf(scene, &hit, mat, rng).is_none() {
            return l;
        }
    }
}

/// What a chunk of light paths produced: its deposits, queries and probe.
type ChunkOut = (Vec<Splat>, [u64; 2], Probe);

/// A light path's deposit into a camera point.
#[derive(Clone, Copy, Debug)]
struct Splat {
    point: u32,
    value: Rgb,
}

/// The light-path visitor that queries the camera points and lists the deposits.
struct Gather<'a> {
    scene: &'a Scene,
    maps: &'a PointMaps,
    kernel: Kernel,
    boundary_correction: bool,
    splats: Vec<Splat>,
    hits: Vec<CrossingHit>,
    covered: Vec<u32>,
    track: Transmittance,
    /// Queries made: crossing, covering.
    queries: [u64; 2],
}

impl LightVisitor for Gather<'_> {
    fn segment(
        &mut self,
        m: u32,
        sub: &Ray,
        len: f32,
        beta: Rgb,
        _history: History,
        rng: &mut Rng,
        probe: &mut Probe,
    ) {
        let Some(map) = self.maps.volume(m) else {
            return;
        };
        let hits = &mut self.hits;
        hits.clear();
        let t = probe.start();
        map.index.crossing(sub.o, sub.d, 0.0, len, |h| hits.push(h));
        probe.stop(Stage::PhotonSearch, t);
        self.queries[0] += 1;
        if hits.is_empty() {
            return;
        }
        let t = probe.start();
        let med = &self.scene.media[m as usize];
        med.transmittance_track(sub, len, rng, &mut self.track);
        let phase = med.phase();
        let wi = -sub.d;
        // the camera points' disks cut at the faces of the box holding the medium
        let cuts = if self.boundary_correction {
            BeamCuts::new(sub.o, sub.d, None, None).with_medium_hull(
                self.scene,
                m,
                map.radius_max,
                len,
            )
        } else {
            BeamCuts::NONE
        };
        for h in hits.iter() {
            // projections behind the segment's start or beyond its end do not count
            if !(h.t_proj >= 0.0 && h.t_proj <= len) {
                continue;
            }
            let i = h.index as usize;
            let w = cuts.weight_about(
                self.kernel,
                h.dist_sq,
                map.radius_sq[i],
                h.t_proj,
                map.position[i],
            );
            if w == 0.0 {
                continue;
            }
            let value =
                map.weight[i] * beta * self.track.eval(h.t_proj) * (w * phase.eval(map.wo[i], wi));
            self.splats.push(Splat {
                point: map.offset + h.index,
                value,
            });
        }
        probe.stop(Stage::RadianceComputation, t);
    }

    fn surface(
        &mut self,
        hit: &SurfaceHit,
        dir: Vec3,
        beta: Rgb,
        history: History,
        probe: &mut Probe,
    ) {
        // direct light is counted by next-event estimation at the camera point
        if history == History::Direct {
            return;
        }
        let Some(map) = self.maps.surface(hit.shape) else {
            return;
        };
        let covered = &mut self.covered;
        covered.clear();
        let t = probe.start();
        map.index.covering(hit.p, |i| covered.push(i));
        probe.stop(Stage::PhotonSearch, t);
        self.queries[1] += 1;
        if covered.is_empty() {
            return;
        }
        let t = probe.start();
        for &i in covered.iter() {
            let ch = &map.hit[i as usize];
            if ch.ng.dot(hit.ng) < NORMAL_COS {
                continue;
            }
            let j = i as usize;
            let d2 = (hit.p - map.position[j]).length_squared();
            let shape = &self.scene.geometry.shapes()[ch.shape as usize];
            let w = match shape.face(ch.prim) {
                Some(face) if self.boundary_correction && d2 <= map.radius_sq[j] => {
                    FaceCuts::new(&face, ch.p).weight(self.kernel, d2, map.radius_sq[j])
                }
                _ => kernel_weight(self.kernel, d2, map.radius_sq[j]),
            };
            if w == 0.0 {
                continue;
            }
            let f = self
                .scene
                .material(ch)
                .eval(map.wo[j], -dir, ch, TransportMode::Radiance);
            if f.is_black() {
                continue;
            }
            self.splats.push(Splat {
                point: map.offset + i,
                value: map.weight[j] * f * beta * w,
            });
        }
        probe.stop(Stage::RadianceComputation, t);
    }
}

/// What one pass reports to the sink.
#[derive(Clone, Debug)]
pub struct ReversePass {
    /// Camera points stored this pass.
    pub points: usize,
}

/// What the sink of [`render`] hears after every pass.
pub type PassReport<'a> = PassDone<'a, ReversePass>;

/// What a reverse render did.
#[derive(Clone, Debug, Default)]
pub struct ReverseStats {
    /// Passes completed.
    pub passes: u32,
    /// Camera samples per pixel in the film.
    pub spp: u64,
    /// Wall-clock time.
    pub elapsed: Duration,
    /// Deposits (and camera samples) dropped for a non-finite value.
    pub rejected: u64,
    /// True when the cancel flag stopped the render early.
    pub cancelled: bool,
    /// The passes the film holds (0-based, sorted ranges).
    pub held: Vec<Range<u32>>,
    /// Light paths over all passes.
    pub light_paths: u64,
    /// Camera points over all passes: volume, surface.
    pub points: [u64; 2],
    /// Smallest and largest radius over all passes: volume, surface.
    pub radius_range: [(f32, f32); 2],
    /// Deposits over all passes.
    pub deposits: u64,
    /// Index queries of the light paths over all passes: `crossing` (medium
    /// segments), `covering` (diffuse hits).
    pub queries: [u64; 2],
    /// Largest index memory of a pass (bytes, all maps).
    pub index_bytes: usize,
    /// Total wall time of the map builds.
    pub build_wall: Duration,
    /// The stage profile (when `profile` was on).
    pub profile: Profile,
}

/// The result of [`render`].
pub struct ReverseRender {
    /// The image.
    pub film: Film,
    /// What happened.
    pub stats: ReverseStats,
    /// The last pass's camera-point maps (for `--dump-photons`).
    pub maps: Option<PointMaps>,
}

/// Renders `scene` progressively with reverse photon maps through the engine's
/// [`run_passes`]: the passes of `opts.run` until the time limit or the cancel flag
/// (checked inside the camera pass and before every light path); the sink hears of
/// every pass and may stop the render by returning an error.
///
/// # Errors
/// Invalid options ([`ReverseOptions::validate`]), a thread pool that cannot be
/// created, index errors, or the error of the sink.
pub fn render(
    scene: &Scene,
    opts: &ReverseOptions,
    sink: &mut (dyn PassSink<ReversePass> + Send),
) -> Result<ReverseRender> {
    render_resumed(scene, opts, None, sink)
}

/// [`render`] continuing from `start`: a film and the passes it holds (a checkpoint);
/// the held passes are skipped.
///
/// # Errors
/// As [`render`].
pub fn render_resumed(
    scene: &Scene,
    opts: &ReverseOptions,
    start: Option<(Film, Vec<Range<u32>>)>,
    sink: &mut (dyn PassSink<ReversePass> + Send),
) -> Result<ReverseRender> {
    opts.validate()?;
    if let Some(m) = scene.media.iter().position(|m| m.emits()) {
        return Err(crate::error::Error::invalid(
            &scene.file,
            format!("media[{m}].emission"),
            "no emissive medium with the reverse photon integrator (it does not collect \
             volume emission; use `path` or `photon`)",
            format!("medium `{}` emits", scene.medium_names[m]),
        ));
    }
    if let crate::camera::Projection::Orthographic { .. } = scene.camera.projection {
        // the radius rule scales a pixel's angle by the path length: a perspective rule
        return Err(crate::error::Error::invalid(
            &scene.file,
            "camera.type",
            "a perspective camera with the reverse photon integrator (its radius rule \
             follows a pixel's angular size; use `path` or `photon`)",
            "`orthographic`",
        ));
    }
    with_threads(opts.run.threads, || {
        render_in_pool(scene, opts, start, sink)
    })
}

fn render_in_pool(
    scene: &Scene,
    opts: &ReverseOptions,
    start: Option<(Film, Vec<Range<u32>>)>,
    sink: &mut (dyn PassSink<ReversePass> + Send),
) -> Result<ReverseRender> {
    let cam = &scene.camera;
    let (mut film, held) = start.unwrap_or_else(|| (Film::new(cam.width, cam.height), Vec::new()));
    let threads = rayon::current_num_threads();
    let cancel = &opts.run.cancel;
    let profile = opts.run.profile;
    let paths = LightPaths {
        count: opts.light_paths,
        seed: opts.run.seed,
        max_depth: opts.max_depth,
    };
    let theta = pixel_angle(scene);
    let mut stats = ReverseStats {
        radius_range: [(f32::INFINITY, 0.0); 2],
        ..ReverseStats::default()
    };
    let n_pixels = cam.width as usize * cam.height as usize;
    let mut last: Option<PointMaps> = None;
    let run = run_passes(
        &opts.run,
        PassSize::One,
        &mut film,
        held,
        sink,
        &mut |film, input| {
            let pass = input.units.start + 1;
            drop(last.take());
            let mut probe = Probe::new(profile);
            let mut pass_stats = ReverseStats::default();
            let radius_scale =
                opts.pixel_radius * theta * progressive_scale_sq(pass, opts.alpha).sqrt() as f32;
            // camera points
            let first = (pass - 1) as u64 * opts.pass_spp as u64;
            let Some(parts) = camera_tiles(
                scene,
                film,
                opts.run.seed,
                first..first + opts.pass_spp as u64,
                false,
                cancel,
                || {
                    let probe = Probe::new(profile);
                    let t0 = probe.start();
                    let snap = probe.snapshot();
                    // points, the count before the current sample, the probe and its start
                    (Vec::new(), 0usize, probe, t0, snap)
                },
                |(pts, before, probe, _, _), ray, rng, x, y| {
                    *before = pts.len();
                    camera_path(scene, opts, radius_scale, x, y, ray, rng, pts, probe)
                },
                |(pts, before, ..)| pts.truncate(*before),
                |(_, _, probe, t0, snap)| probe.exclusive(Stage::RadianceComputation, *t0, *snap),
            ) else {
                return Ok(None);
            };
            let mut pass_sum = vec![[0.0f64; 3]; n_pixels];
            let mut points = Vec::new();
            for part in parts {
                let tile = part.tile;
                let (pts, _, p, _, _) = part.state;
                let w = (tile.x1 - tile.x0) as usize;
                for (k, s) in part.sums.iter().enumerate() {
                    let (x, y) = (tile.x0 as usize + k % w, tile.y0 as usize + k / w);
                    let d = &mut pass_sum[y * cam.width as usize + x];
                    for c in 0..3 {
                        d[c] += s[c];
                    }
                }
                points.extend_from_slice(&pts);
                pass_stats.rejected += part.bad;
                probe.merge(&p);
            }
            for p in &points {
                let k = usize::from(p.hit.is_some());
                pass_stats.points[k] += 1;
                stats.radius_range[k].0 = stats.radius_range[k].0.min(p.radius);
                stats.radius_range[k].1 = stats.radius_range[k].1.max(p.radius);
            }
            // maps
            let maps = PointMaps::build(scene, &points, opts)?;
            drop(points);
            if cancel.is_set() {
                return Ok(None);
            }
            probe.add(Stage::IndexBuild, maps.build_wall * threads as u32);
            pass_stats.build_wall += maps.build_wall;
            let bytes: usize = maps.maps.iter().map(|m| m.index.stats().bytes).sum();
            // light paths, in waves of chunks; deposits added in chunk order
            let mut acc = vec![[0.0f64; 3]; maps.total];
            if maps.total > 0 {
                let chunks = opts.light_paths.div_ceil(CHUNK);
                let wave = WAVE.max(4 * threads as u64);
                let mut c0 = 0;
                while c0 < chunks {
                    let c1 = (c0 + wave).min(chunks);
                    let parts: Option<Vec<ChunkOut>> = (c0..c1)
                        .into_par_iter()
                        .map(|c| {
                            let mut probe = Probe::new(profile);
                            let t0 = probe.start();
                            let snap = probe.snapshot();
                            let mut g = Gather {
                                scene,
                                maps: &maps,
                                kernel: opts.kernel,
                                boundary_correction: opts.boundary_correction,
                                splats: Vec::new(),
                                hits: Vec::new(),
                                covered: Vec::new(),
                                track: Transmittance::new(),
                                queries: [0; 2],
                            };
                            for i in c * CHUNK..((c + 1) * CHUNK).min(opts.light_paths) {
                                if cancel.is_set() {
                                    return None;
                                }
                                trace_light_path(scene, &paths, pass, i, &mut g, &mut probe);
                            }
                            probe.exclusive(Stage::PhotonTracing, t0, snap);
                            Some((g.splats, g.queries, probe))
                        })
                        .collect();
                    let Some(parts) = parts else {
                        return Ok(None);
                    };
                    let t = probe.start();
                    for (splats, q, p) in &parts {
                        pass_stats.queries[0] += q[0];
                        pass_stats.queries[1] += q[1];
                        for s in splats {
                            if s.value.is_finite() {
                                accumulate(&mut acc[s.point as usize], s.value);
                            } else {
                                pass_stats.rejected += 1;
                            }
                        }
                        pass_stats.deposits += splats.len() as u64;
                        probe.merge(p);
                    }
                    probe.stop(Stage::RadianceComputation, t);
                    c0 = c1;
                }
            }
            // resolve: every point's sum to its pixel
            for m in &maps.maps {
                for (k, &px) in m.pixel.iter().enumerate() {
                    let a = acc[m.offset as usize + k];
                    let d = &mut pass_sum[px as usize];
                    for c in 0..3 {
                        d[c] += a[c];
                    }
                }
            }
            // the pass is complete: its numbers count from here on
            film.add_sums(&pass_sum);
            film.add_samples(opts.pass_spp as u64);
            stats.light_paths += opts.light_paths;
            stats.index_bytes = stats.index_bytes.max(bytes);
            stats.rejected += pass_stats.rejected;
            stats.build_wall += pass_stats.build_wall;
            stats.deposits += pass_stats.deposits;
            for k in 0..2 {
                stats.points[k] += pass_stats.points[k];
                stats.queries[k] += pass_stats.queries[k];
            }
            input.probe.merge(&probe);
            let points = maps.total;
            last = Some(maps);
            Ok(Some(ReversePass { points }))
        },
    )?;
    stats.passes = run.passes;
    stats.held = run.held;
    stats.cancelled = run.cancelled;
    stats.spp = film.samples();
    stats.elapsed = run.elapsed;
    stats.profile = Profile {
        probe: run.probe,
        wall: stats.elapsed,
        threads,
    };
    for r in &mut stats.radius_range {
        if r.0 > r.1 {
            *r = (0.0, 0.0);
        }
    }
    Ok(ReverseRender {
        film,
        stats,
        maps: last,
    })
}
