//! Progressive volumetric photon mapping: photon tracing, photon maps indexed by any
//! [`IndexKind`], the beam radiance estimate along camera segments in media, caustic and
//! global surface estimates, progressive radii, and the stage profile.
//!
//! # One pass
//!
//! Pass `i = 1, 2, ...` (see [`render`]):
//! 1. **Photon tracing** ([`trace`]): [`PhotonOptions::photons`] photons from the lights,
//!    keyed by `(seed, pass, photon index)`, stored at real scattering events in media
//!    (volume photons) and at diffuse hits (caustic and global surface photons).
//! 2. **Maps** ([`map`]): photons grouped by medium (volume) and by shape (surface); per
//!    photon a radius `r = s_i * rho` (density radius `rho` from its `k` nearest
//!    neighbours, or a fixed radius) and one index per map, built in parallel, largest
//!    map first ([`PhotonOptions::parallel_build`]).
//! 3. **Camera pass** ([`estimate`]): [`PhotonOptions::pass_spp`] samples per pixel,
//!    sample `s` of pixel `p` keyed by `(seed, stream::CAMERA, p, s)` with `s` counted
//!    over all passes (as the path tracer's renderer does).
//!
//! The image is the mean of all samples: every pass has the same weight (Knaus & Zwicker
//! 2011: the passes are independent estimates whose radii shrink, so their mean is
//! consistent; no per-photon statistics are carried between passes).
//!
//! # Conventions (photon bookkeeping, REFERENCES.md section 0)
//!
//! * **Photon power** is `beta` of the light path: `Le cos / (pdf_pos pdf_dir)` divided
//!   by the light's selection probability and by the photons per pass, times the path's
//!   BSDF and medium weights and Russian roulette. Over one pass, the sum of the emitted
//!   powers estimates the scene's total light power.
//! * **Volume photons store the power after the scattering weight**: at a real event the
//!   free-flight weight `sigma_s T / pdf` (homogeneous) or `beta sigma_s / (m P_s)`
//!   (spectral delta tracking) is already in the stored power, so that
//!   `E[sum_{p in V} Phi_p] = int_V sigma_s phi dV` (photons recorded at scattering
//!   events). The in-scattered radiance is then
//!   `sigma_s int p L dw ~ sum_p p(w_p, w) Phi_p / V`, with **no extra `sigma_s`
//!   factor**. Issue 5 writes the beam estimate as
//!   `sum K / r^2 * sigma_s * phase * T * Phi'` with `Phi'` the flux *arriving* at the
//!   event (before `sigma_s`): `Phi_p = sigma_s(x_p) Phi'_p`, so both are the same
//!   estimator; ours takes `sigma_s` at the photon, which in heterogeneous media is where
//!   the scattering happened (the other evaluates it at the query point, an `O(r)`
//!   difference that vanishes with the radius).
//! * **Surface photons store the power arriving** (before the BSDF); the estimate is
//!   `sum_p f(wo, -w_p) K / r^2 Phi_p`.
//! * **Kernels** are normalised over the disk of radius `r` perpendicular to the camera
//!   ray (beam) or in the tangent plane (surface): `int K(d^2 / r^2) / r^2 dA = 1`:
//!   constant `K = 1 / pi`, Silverman's biweight `K = 3 / pi (1 - d^2 / r^2)^2`
//!   ([`Kernel`]).
//! * **Progressive radii**: `r_i^2 = s_i^2 rho^2` with
//!   `s_{i+1}^2 = s_i^2 (i + alpha) / (i + 1)`, `alpha = 2/3` by default. Knaus & Zwicker
//!   derive this for a kernel of dimension `d` from `Var_i ~ 1 / r_i^d` and bias
//!   `~ r_i^2`, with the rule `r_{i+1}^d = r_i^d (i + alpha) / (i + 1)`. The surface
//!   estimate has a 2D kernel; so does the beam estimate (photon points, query rays: the
//!   kernel blurs the two dimensions perpendicular to the ray and none along it, so its
//!   variance per pass grows like `1 / r^2` exactly as on a surface), hence the same
//!   `r^2` rule for both. (A 3D point-in-volume estimate would use `r^3`; photon beams
//!   with 1D kernels `r^1`.)
//! * **Single scattering of direct light** ([`SingleScatter`]): either photons include
//!   first-scatter events (`Photons`, the default) or they do not, and the camera pass
//!   computes it by next-event estimation along every segment (`Nee`). Both count every
//!   light path exactly once; `tests/single_scatter.rs` shows they agree.
//! * **Light paths counted where**: `L D` (direct at a diffuse camera hit) by NEE;
//!   `L S+ D` from the caustic map; other paths ending at a diffuse camera hit from the
//!   global map (or by final gathering); paths whose last vertex before the camera is a
//!   medium event from the volume map (plus NEE for `L V` with `Nee`); emitters seen
//!   through specular chains directly.
//!
//! # Determinism
//!
//! Photons, maps and camera samples depend only on the seed and their indices; index
//! builds are deterministic, so an image is bit-identical for any thread count, and
//! differs between index kinds only by the summation order of the estimates.
//!
//! # Cost and memory
//!
//! Per pass: tracing `O(photons x path length)` (one BVH query per segment, the media's
//! tracking cost); maps: a Morton sort and the `k` nearest neighbours of every photon
//! (`O(n k log n)`, the bulk of the build on the shipped scenes) plus the index build;
//! camera pass: per sample one transmittance walk and one `crossing` query per medium
//! segment, one `covering` query per surface map at the diffuse hit, one or two shadow
//! rays. Memory: 56 bytes per traced photon while the pass's maps are built, then per
//! map 44 bytes per photon (56 for surface photons) plus the index (its
//! `IndexStats::bytes`, printed by `--stats`); only one pass's maps are alive at a time.
//!
//! # Options
//!
//! | option | meaning | default |
//! |---|---|---|
//! | `photons` | photons emitted per pass | 200 000 ([`PhotonOptions::new`]); from a scene that sets neither `render.photons` nor `render.pass_spp`: chosen by the balance ([`balance`]) |
//! | `passes` | passes (an upper bound with `time_limit`) | 16 |
//! | `pass_spp` | camera samples per pixel per pass | 1 ([`PhotonOptions::new`]); likewise chosen by the balance |
//! | `auto` | which of `photons` / `pass_spp` [`PhotonOptions::resolve_balance`] chooses (equal photon and camera work per pass) | none ([`PhotonOptions::new`]); both when the scene sets neither ([`PhotonOptions::from_scene`]) |
//! | `index` | the index structure of every map | `kdtree` (the fastest on the shipped scenes: README "Benchmarks") |
//! | `kernel` | `constant` or `biweight` | `biweight` |
//! | `alpha` | progressive radius parameter in (0, 1) | 2/3 |
//! | `radius` | `Density { k, r_max }` or `Fixed(r)` (scene units) | `Density { k: 16, r_max: 0.02 * scene diagonal }` (the diagonal of `Scene::world_bounds`) |
//! | `single_scatter` | `Photons` or `Nee` | `Photons` |
//! | `final_gather` | one gather ray at the first diffuse hit | false |
//! | `max_depth` | events per photon path and surface events per camera path | scene `render.max_depth` |
//! | `boundary_correction` | renormalise kernels cut by segment ends and face edges ([`crate::integrator::boundary`]) | true |
//! | `boundary_parts` | diagnostic: which parts of the correction apply, and local-linear weights ([`BoundaryParts`]) | every part; local-linear surface weights, mass-renormalised beam weights |
//! | `terms` | diagnostic: which terms of the camera estimate are summed ([`Terms`]) | all |

pub mod balance;
pub mod estimate;
pub mod map;
pub mod trace;

pub use crate::integrator::boundary::BoundaryParts;
pub use crate::integrator::kernel::{Kernel, progressive_scale_sq};
pub use balance::{Auto, Balance};
pub use estimate::{Estimator, Scratch, Terms};
pub use map::{MapKey, MapKind, MapStats, Photon, PhotonMap};
pub use trace::{TraceSettings, trace_pass};

use crate::error::Result;
use crate::film::Film;
use crate::index::{BuildOptions, IndexKind, PACKET};
use crate::integrator::groups::{build_largest_first, group_by_slot_until};
use crate::integrator::progressive::{
    PassDone, PassSink, PassSize, ProgressiveOptions, camera_tiles_batched, check, resolution,
    run_passes, with_threads,
};
use crate::profile::{Profile, Stage};
use crate::scene::{Scene, rules};
use std::fmt;
use std::ops::Range;
use std::str::FromStr;
use std::time::{Duration, Instant};

/// Default largest density radius as a fraction of the scene diagonal (the diagonal of
/// `Scene::world_bounds`): `r_max = 0.02 * diagonal`.
pub const DEFAULT_R_MAX_DIAGONAL_FRACTION: f32 = 0.02;

/// How single scattering of direct light in media is counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SingleScatter {
    /// Volume photons include first-scatter events.
    Photons,
    /// They do not; next-event estimation along camera segments computes it.
    Nee,
}

impl FromStr for SingleScatter {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "photons" => Ok(SingleScatter::Photons),
            "nee" => Ok(SingleScatter::Nee),
            _ => Err(format!("expected photons or nee, found `{s}`")),
        }
    }
}

impl fmt::Display for SingleScatter {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(match self {
            SingleScatter::Photons => "photons",
            SingleScatter::Nee => "nee",
        })
    }
}

/// The radius of a photon before the progressive factor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RadiusMode {
    /// The distance to the `k`-th nearest photon of its map (itself included), at most
    /// `r_max` (scene units).
    Density {
        /// Neighbours, `>= 1`.
        k: usize,
        /// Largest radius (scene units).
        r_max: f32,
    },
    /// The same radius for every photon (scene units).
    Fixed(f32),
}

/// Options of the photon-mapping renderer (see the module docs for the table).
#[derive(Clone, Debug)]
pub struct PhotonOptions {
    /// The schedule (passes as units, an upper bound with a time limit), its range,
    /// time limit, partial writes, seed, threads, profile and cancel flag.
    pub run: ProgressiveOptions,
    /// Photons emitted per pass.
    pub photons: u64,
    /// Camera samples per pixel per pass.
    pub pass_spp: u32,
    /// Which of `photons` and `pass_spp` the automatic balance chooses
    /// ([`PhotonOptions::resolve_balance`], rule in [`balance`]); [`render`] uses
    /// `photons` and `pass_spp` as they are, so call `resolve_balance` first.
    pub auto: Auto,
    /// The index structure of every map.
    pub index: IndexKind,
    /// Index build options (`density_radius` is ignored: radii come from `radius`);
    /// default [`BuildOptions::tuned`] for `index` (`hashbeam render --index` re-tunes).
    pub build: BuildOptions,
    /// Kernel of the estimates.
    pub kernel: Kernel,
    /// Progressive radius parameter in (0, 1).
    pub alpha: f32,
    /// Radius before the progressive factor.
    pub radius: RadiusMode,
    /// How single scattering of direct light is counted.
    pub single_scatter: SingleScatter,
    /// One gather ray at the first diffuse camera hit.
    pub final_gather: bool,
    /// Events per photon path; surface events per camera path.
    pub max_depth: u32,
    /// Renormalise the kernels where their disks reach past a boundary (the ends of a
    /// camera segment in a medium, the edges of quad and box faces):
    /// [`crate::integrator::boundary`]. Default true; `render.boundary_correction` in
    /// the scene and `--no-boundary-correction` on the command line turn it off.
    pub boundary_correction: bool,
    /// The parts of the boundary correction that apply when it is on (all by default;
    /// a diagnostic for measuring each part: [`BoundaryParts`]).
    pub boundary_parts: BoundaryParts,
    /// The terms of the camera estimate that are summed (all by default; a diagnostic
    /// for splitting a pixel into its beam and surface-map parts: [`Terms`]).
    pub terms: Terms,
    /// Build the maps of a pass concurrently, largest first (else one after the other,
    /// each build parallel inside). Measured on two busy cores (map-build wall time,
    /// mean of 3 renders of 3 passes, 200 000 photons): cornell_fog 1.94 s against
    /// 2.20 s sequential (-12 %), room 1.52 against 1.52, light_guide 0.43 against 0.43,
    /// smoke 0.50 against 0.47 (within the noise). Every single build is parallel
    /// already, so two cores leave little idle time to recover; it is kept because it
    /// helps the scene with many mid-sized maps and costs nothing elsewhere.
    pub parallel_build: bool,
}

impl PhotonOptions {
    /// Defaults for `scene` (see the module docs).
    pub fn new(scene: &Scene) -> Self {
        let diag = scene.world_bounds.extent().length();
        Self {
            run: ProgressiveOptions::new(16),
            photons: 200_000,
            pass_spp: 1,
            auto: Auto::default(),
            index: IndexKind::Kdtree,
            build: BuildOptions::tuned(IndexKind::Kdtree),
            kernel: Kernel::Biweight,
            alpha: 2.0 / 3.0,
            radius: RadiusMode::Density {
                k: 16,
                r_max: if diag.is_finite() && diag > 0.0 {
                    DEFAULT_R_MAX_DIAGONAL_FRACTION * diag
                } else {
                    1.0
                },
            },
            single_scatter: SingleScatter::Photons,
            final_gather: false,
            max_depth: scene.settings.max_depth,
            boundary_correction: true,
            boundary_parts: BoundaryParts::DEFAULT,
            terms: Terms::ALL,
            parallel_build: true,
        }
    }

    /// [`PhotonOptions::new`] with the photon fields of the scene's `render` block
    /// applied (`passes`, `photons`, `pass_spp`, `final_gather`, `boundary_correction`,
    /// `single_scatter`, `k`, `r_max`): what `hashbeam render` and `hashbeam compare` start
    /// from before their flags. A scene that sets neither `photons` nor `pass_spp` leaves
    /// both to the automatic balance (`auto`; the values stay [`PhotonOptions::new`]'s
    /// until [`PhotonOptions::resolve_balance`]); one that sets either keeps the other's
    /// default, as before the balance.
    pub fn from_scene(scene: &Scene) -> Self {
        let mut o = Self::new(scene);
        let set = &scene.settings;
        let unset = set.photons.is_none() && set.pass_spp.is_none();
        o.auto = Auto {
            photons: unset,
            pass_spp: unset,
        };
        if let Some(n) = set.passes {
            o.run.passes = n;
        }
        if let Some(n) = set.photons {
            o.photons = n;
        }
        if let Some(n) = set.pass_spp {
            o.pass_spp = n;
        }
        if let Some(fg) = set.final_gather {
            o.final_gather = fg;
        }
        if let Some(bc) = set.boundary_correction {
            o.boundary_correction = bc;
        }
        if let Some(s) = set.single_scatter {
            o.single_scatter = match s {
                crate::scene::SingleScatterName::Photons => SingleScatter::Photons,
                crate::scene::SingleScatterName::Nee => SingleScatter::Nee,
            };
        }
        if let RadiusMode::Density { k, r_max } = o.radius {
            o.radius = RadiusMode::Density {
                k: set.k.map(|k| k as usize).unwrap_or(k),
                r_max: set.r_max.unwrap_or(r_max),
            };
        }
        o
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`crate::Error::Setting`] naming the field (`photons`, `pass_spp`, `alpha`,
    /// `radius.k`, `radius.r_max`, `radius`, `run.*`).
    pub fn validate(&self) -> Result<()> {
        check("photons", rules::photons(self.photons), self.photons)?;
        check("pass_spp", rules::pass_spp(self.pass_spp), self.pass_spp)?;
        check("alpha", rules::alpha(self.alpha), self.alpha)?;
        match self.radius {
            RadiusMode::Density { k, r_max } => {
                check("radius.k", rules::neighbours(k as u64), k)?;
                check("radius.r_max", rules::radius(r_max), r_max)?;
            }
            RadiusMode::Fixed(r) => check("radius", rules::radius(r), r)?,
        }
        self.run.validate()
    }

    /// Every setting that changes the image, as `(name, canonical value)` sorted by
    /// name: what a checkpoint records and a continuation or merge must agree on (the
    /// schedule, range, seed, threads, time limit and build strategy are not settings:
    /// the schedule and seed are recorded apart, the rest does not change the image).
    pub fn settings(&self, scene: &Scene) -> Vec<(String, String)> {
        let mut v = vec![
            ("alpha".to_string(), format!("{:?}", self.alpha)),
            (
                "boundary_correction".into(),
                self.boundary_correction.to_string(),
            ),
            ("final_gather".into(), self.final_gather.to_string()),
            ("index".into(), self.index.to_string()),
            ("kernel".into(), self.kernel.to_string()),
            ("max_depth".into(), self.max_depth.to_string()),
            ("pass_spp".into(), self.pass_spp.to_string()),
            ("photons".into(), self.photons.to_string()),
            (
                "radius".into(),
                match self.radius {
                    RadiusMode::Density { k, r_max } => format!("density k={k} r_max={r_max:?}"),
                    RadiusMode::Fixed(r) => format!("fixed {r:?}"),
                },
            ),
            ("resolution".into(), resolution(scene)),
            ("single_scatter".into(), self.single_scatter.to_string()),
        ];
        // diagnostics: recorded only when not the default, so that the records of
        // ordinary renders are unchanged
        if self.boundary_parts != BoundaryParts::DEFAULT {
            v.push((
                "boundary_parts".into(),
                format!("{:?}", self.boundary_parts),
            ));
        }
        if self.terms != Terms::ALL {
            v.push(("terms".into(), format!("{:?}", self.terms)));
        }
        v.sort();
        v
    }

    /// Chooses the numbers `auto` asks for ([`balance::balance`]: a pilot that counts
    /// work, then equal photon and camera work per pass), sets them and clears `auto`;
    /// `None` when `auto` asks for none. Deterministic: the same for any thread count.
    ///
    /// ```no_run
    /// # fn main() -> hashbeam::Result<()> {
    /// use hashbeam::integrator::photon::PhotonOptions;
    /// let scene = hashbeam::scene::Scene::load(std::path::Path::new("scenes/cornell_fog.json"))?;
    /// let mut o = PhotonOptions::from_scene(&scene);
    /// o.auto.photons = true; // the scene sets photons: let the balance choose anyway
    /// if let Some(b) = o.resolve_balance(&scene)? {
    ///     println!("{} photons x {} spp per pass", b.photons, b.pass_spp);
    /// }
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// Invalid options ([`PhotonOptions::validate`]), index errors of the pilot's maps.
    pub fn resolve_balance(&mut self, scene: &Scene) -> Result<Option<Balance>> {
        if !self.auto.any() {
            return Ok(None);
        }
        self.validate()?;
        let b = with_threads(self.run.threads, || {
            balance::balance(scene, self, self.auto)
        })?;
        self.photons = b.photons;
        self.pass_spp = b.pass_spp;
        self.auto = Auto::default();
        Ok(Some(b))
    }

    /// The tracing settings.
    pub fn trace_settings(&self) -> TraceSettings {
        TraceSettings {
            photons: self.photons,
            seed: self.run.seed,
            max_depth: self.max_depth,
            single_scatter: self.single_scatter,
            final_gather: self.final_gather,
        }
    }
}

/// The maps of one pass, with lookup by medium and shape.
pub struct PhotonMaps {
    /// All maps (volume maps by medium, then caustic and global maps by shape).
    pub maps: Vec<PhotonMap>,
    volume_of: Vec<Option<u32>>,
    caustic_of: Vec<Option<u32>>,
    global_of: Vec<Option<u32>>,
    /// Wall time of building all maps.
    pub build_wall: Duration,
}

impl PhotonMaps {
    /// The volume map of medium `m`.
    #[inline]
    pub fn volume(&self, m: u32) -> Option<&PhotonMap> {
        let i = (*self.volume_of.get(m as usize)?)?;
        Some(&self.maps[i as usize])
    }

    /// The caustic map of shape `s`.
    #[inline]
    pub fn caustic(&self, s: u32) -> Option<&PhotonMap> {
        let i = (*self.caustic_of.get(s as usize)?)?;
        Some(&self.maps[i as usize])
    }

    /// The global map of shape `s`.
    #[inline]
    pub fn global(&self, s: u32) -> Option<&PhotonMap> {
        let i = (*self.global_of.get(s as usize)?)?;
        Some(&self.maps[i as usize])
    }

    /// Photons stored in all maps of `kind`.
    pub fn count(&self, kind: MapKind) -> usize {
        self.maps
            .iter()
            .filter(|m| m.key.kind == kind)
            .map(|m| m.len())
            .sum()
    }

    /// A readable name of a map: `volume:haze`, `caustic:floor` (the shape's index when
    /// it has no name).
    pub fn name(&self, scene: &Scene, key: MapKey) -> String {
        let owner = match key.kind {
            MapKind::Volume => scene
                .medium_names
                .get(key.owner as usize)
                .cloned()
                .unwrap_or_default(),
            _ => match scene.shapes.get(key.owner as usize) {
                Some(s) if !s.name.is_empty() => s.name.clone(),
                _ => format!("shape {}", key.owner),
            },
        };
        format!("{}:{}", key.kind.name(), owner)
    }

    /// Groups `photons` into maps and builds them (radii and indices) for pass `pass`;
    /// `None` when the cancel flag is seen (before or during the grouping, or during a
    /// map's build: [`PhotonMap::build`]).
    ///
    /// # Errors
    /// [`crate::Error::Index`] when an index rejects the data.
    pub fn build(
        scene: &Scene,
        photons: &[Photon],
        opts: &PhotonOptions,
        pass: u32,
    ) -> Result<Option<PhotonMaps>> {
        let t0 = Instant::now();
        let stop = opts.run.cancel.flag();
        let n_media = scene.media.len();
        let n_shapes = scene.shapes.len();
        let slot = |k: MapKey| -> usize {
            match k.kind {
                MapKind::Volume => k.owner as usize,
                MapKind::Caustic => n_media + k.owner as usize,
                MapKind::Global => n_media + n_shapes + k.owner as usize,
            }
        };
        let slots = n_media + 2 * n_shapes;
        // stable counting sort by slot: photons keep their order within a map
        let Some((sorted, starts)) = group_by_slot_until(photons, slots, |p| slot(p.key), stop)
        else {
            return Ok(None);
        };
        let mut groups: Vec<(MapKey, &[Photon])> = (0..slots)
            .filter(|&s| starts[s + 1] > starts[s])
            .map(|s| {
                let g = &sorted[starts[s]..starts[s + 1]];
                (g[0].key, g)
            })
            .collect();
        let scale_sq = progressive_scale_sq(pass, opts.alpha);
        let build = |(key, g): &(MapKey, &[Photon])| {
            let faces = if opts.boundary_correction
                && opts.boundary_parts.shrink
                && key.kind != MapKind::Volume
            {
                scene.geometry.shapes()[key.owner as usize].faces()
            } else {
                Vec::new()
            };
            PhotonMap::build(
                *key,
                g,
                opts.radius,
                scale_sq,
                opts.index,
                &opts.build,
                &faces,
                stop,
            )
        };
        let maps = build_largest_first(&groups, |g| g.1.len(), opts.parallel_build, build)?;
        groups.clear();
        if opts.run.cancel.is_set() {
            // some map's build may have ended early: the maps are not usable
            return Ok(None);
        }
        let mut volume_of = vec![None; n_media];
        let mut caustic_of = vec![None; n_shapes];
        let mut global_of = vec![None; n_shapes];
        for (i, m) in maps.iter().enumerate() {
            let o = m.key.owner as usize;
            let t = match m.key.kind {
                MapKind::Volume => &mut volume_of[o],
                MapKind::Caustic => &mut caustic_of[o],
                MapKind::Global => &mut global_of[o],
            };
            *t = Some(i as u32);
        }
        Ok(Some(PhotonMaps {
            maps,
            volume_of,
            caustic_of,
            global_of,
            build_wall: t0.elapsed(),
        }))
    }
}

/// What one pass reports to the sink ([`PassReport`] with the film and the count).
#[derive(Clone, Debug)]
pub struct PhotonPass {
    /// Photons stored this pass.
    pub stored: usize,
}

/// What the sink of [`render`] hears after every pass.
pub type PassReport<'a> = PassDone<'a, PhotonPass>;

/// What a photon render did.
#[derive(Clone, Debug, Default)]
pub struct PhotonStats {
    /// Passes completed.
    pub passes: u32,
    /// Camera samples per pixel in the film.
    pub spp: u64,
    /// Wall-clock time.
    pub elapsed: Duration,
    /// Samples dropped for a non-finite value.
    pub rejected: u64,
    /// True when the cancel flag stopped the render early.
    pub cancelled: bool,
    /// The passes the film holds (0-based, sorted ranges).
    pub held: Vec<Range<u32>>,
    /// Photons emitted over all passes.
    pub emitted: u64,
    /// Photons stored over all passes, per [`MapKind`] (volume, caustic, global).
    pub stored: [u64; 3],
    /// Smallest and largest radius over all passes, per kind.
    pub radius_range: [(f32, f32); 3],
    /// Largest index memory of a pass (bytes, all maps).
    pub index_bytes: usize,
    /// The last pass's maps.
    pub last_maps: Vec<MapStats>,
    /// Total wall time of the map builds.
    pub build_wall: Duration,
    /// The stage profile (when `profile` was on).
    pub profile: Profile,
}

/// The result of [`render`].
pub struct PhotonRender {
    /// The image.
    pub film: Film,
    /// What happened.
    pub stats: PhotonStats,
    /// The last pass's maps (for `--dump-photons`).
    pub maps: Option<PhotonMaps>,
}

/// Renders `scene` progressively through the engine's [`run_passes`]: the passes of
/// `opts.run` (all `0..passes`, or its `range`), until the time limit or the cancel flag;
/// the sink hears of every pass (progress, partial images) and may stop the render by
/// returning an error. Pass `i` (0-based unit) is the `i + 1`-th of the schedule: its
/// photons, radius factor and camera samples depend on `i` alone.
///
/// # Errors
/// Invalid options ([`PhotonOptions::validate`]), a thread pool that cannot be created,
/// index errors, or the error of the sink.
pub fn render(
    scene: &Scene,
    opts: &PhotonOptions,
    sink: &mut (dyn PassSink<PhotonPass> + Send),
) -> Result<PhotonRender> {
    render_resumed(scene, opts, None, sink)
}

/// [`render`] continuing from `start`: a film and the passes it holds (a checkpoint);
/// the held passes are skipped.
///
/// # Errors
/// As [`render`].
pub fn render_resumed(
    scene: &Scene,
    opts: &PhotonOptions,
    start: Option<(Film, Vec<Range<u32>>)>,
    sink: &mut (dyn PassSink<PhotonPass> + Send),
) -> Result<PhotonRender> {
    opts.validate()?;
    with_threads(opts.run.threads, || {
        render_in_pool(scene, opts, start, sink)
    })
}

fn render_in_pool(
    scene: &Scene,
    opts: &PhotonOptions,
    start: Option<(Film, Vec<Range<u32>>)>,
    sink: &mut (dyn PassSink<PhotonPass> + Send),
) -> Result<PhotonRender> {
    let cam = &scene.camera;
    let (mut film, held) = start.unwrap_or_else(|| (Film::new(cam.width, cam.height), Vec::new()));
    let threads = rayon::current_num_threads();
    let settings = opts.trace_settings();
    let cancel = &opts.run.cancel;
    let profile = opts.run.profile;
    let mut stats = PhotonStats {
        radius_range: [(f32::INFINITY, 0.0); 3],
        ..PhotonStats::default()
    };
    let mut last: Option<PhotonMaps> = None;
    let run = run_passes(
        &opts.run,
        PassSize::One,
        &mut film,
        held,
        sink,
        &mut |film, input| {
            let pass = input.units.start + 1;
            drop(last.take());
            // photons
            let Some((photons, p)) = trace_pass(scene, &settings, pass, profile, cancel) else {
                return Ok(None);
            };
            // maps
            let maps = PhotonMaps::build(scene, &photons, opts, pass)?;
            drop(photons);
            let Some(maps) = maps else {
                return Ok(None);
            };
            // camera pass
            let first = (pass - 1) as u64 * opts.pass_spp as u64;
            let est = Estimator {
                scene,
                maps: &maps,
                opts,
            };
            let packets = opts.run.packets;
            let Some(results) = camera_tiles_batched(
                scene,
                film,
                opts.run.seed,
                first..first + opts.pass_spp as u64,
                true,
                cancel,
                if packets { PACKET } else { 1 },
                || {
                    let scratch = Scratch::new(profile);
                    let t0 = scratch.probe.start();
                    let snap = scratch.probe.snapshot();
                    (scratch, t0, snap)
                },
                |(scratch, _, _), batch| {
                    if packets {
                        est.li_batch(batch, scratch);
                    } else {
                        for c in batch {
                            c.l = est.li(&c.ray, &mut c.rng, scratch);
                        }
                    }
                },
                |_| {},
                |(scratch, t0, snap)| {
                    scratch
                        .probe
                        .exclusive(Stage::RadianceComputation, *t0, *snap)
                },
            ) else {
                return Ok(None);
            };
            // the pass is complete: its numbers count from here on
            input.probe.merge(&p);
            stats.emitted += opts.photons;
            input
                .probe
                .add(Stage::IndexBuild, maps.build_wall * threads as u32);
            stats.build_wall += maps.build_wall;
            let mut bytes = 0;
            let mut stored = 0;
            for m in &maps.maps {
                let k = m.key.kind as usize;
                stats.stored[k] += m.len() as u64;
                stored += m.len();
                let st = m.stats(String::new());
                stats.radius_range[k].0 = stats.radius_range[k].0.min(st.r_min);
                stats.radius_range[k].1 = stats.radius_range[k].1.max(st.r_max);
                bytes += st.index_bytes;
            }
            stats.index_bytes = stats.index_bytes.max(bytes);
            for t in &results {
                film.set_tile_sums(&t.tile, &t.sums);
                stats.rejected += t.bad;
                input.probe.merge(&t.state.0.probe);
            }
            film.add_samples(opts.pass_spp as u64);
            last = Some(maps);
            Ok(Some(PhotonPass { stored }))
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
    if let Some(maps) = &last {
        stats.last_maps = maps
            .maps
            .iter()
            .map(|m| m.stats(maps.name(scene, m.key)))
            .collect();
    }
    for r in &mut stats.radius_range {
        if r.0 > r.1 {
            *r = (0.0, 0.0);
        }
    }
    Ok(PhotonRender {
        film,
        stats,
        maps: last,
    })
}
