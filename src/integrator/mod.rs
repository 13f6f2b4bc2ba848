//! Integrators: estimators of the radiance arriving along a camera ray (a closed set,
//! dispatched by `match`).
//!
//! | name | what | options |
//! |---|---|---|
//! | `path` | unbiased (volumetric) path tracer: next-event estimation, MIS with area lights, Russian roulette | `max_depth`, `rr_depth` |
//! | `photon` | progressive volumetric photon mapping ([`photon`]): beam radiance estimate in media, caustic and global surface maps, any index structure | see [`photon::PhotonOptions`] |
//! | `reverse` | progressive photon mapping with reverse (camera) photon maps ([`reverse`]): camera points with spheres, light paths query them (`crossing` along medium segments, `covering` at diffuse hits) | see [`reverse::ReverseOptions`] |
//!
//! An integrator's [`Integrator::li`] draws every random number it needs from the
//! `Rng` it is handed, which the renderer keys by `(seed, pixel, sample)`; it holds no
//! other state, so images do not depend on the thread count. The photon integrator
//! needs a per-pass preparation (photon tracing, map builds), so it has its own
//! progressive loop ([`photon::render`], [`reverse::render`]) instead of a variant of [`Integrator`].

pub mod direct;
pub mod groups;
pub mod lightpath;
pub mod path;
pub mod photon;
pub mod reverse;

pub use path::PathTracer;

use crate::math::Ray;
use crate::sampling::Rng;
use crate::scene::Scene;
use crate::spectrum::Rgb;
use std::fmt;
use std::str::FromStr;

/// The names of the integrators, for the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntegratorKind {
    /// Unbiased path tracer.
    Path,
}

impl IntegratorKind {
    /// Every integrator, in the order `--help` lists them.
    pub const ALL: [IntegratorKind; 1] = [IntegratorKind::Path];

    /// The name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            IntegratorKind::Path => "path",
        }
    }
}

impl fmt::Display for IntegratorKind {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for IntegratorKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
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

/// A configured integrator.
#[derive(Clone, Debug)]
pub enum Integrator {
    /// Unbiased path tracer.
    Path(PathTracer),
}

impl Integrator {
    /// The integrator `kind` with the scene's settings (`max_depth`).
    pub fn new(kind: IntegratorKind, scene: &Scene) -> Self {
        match kind {
            IntegratorKind::Path => Integrator::Path(PathTracer::new(scene.settings.max_depth)),
        }
    }

    /// Its name.
    pub fn kind(&self) -> IntegratorKind {
        match self {
            Integrator::Path(_) => IntegratorKind::Path,
        }
    }

    /// Radiance arriving at the camera along `ray` (unit direction), one sample.
    #[inline]
    pub fn li(&self, scene: &Scene, ray: &Ray, rng: &mut Rng) -> Rgb {
        match self {
            Integrator::Path(p) => p.li(scene, ray, rng),
        }
    }
}
