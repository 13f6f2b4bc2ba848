//! Integrators: estimators of the radiance arriving along a camera ray, all run by the
//! one progressive engine ([`progressive`]).
//!
//! | name | what | options |
//! |---|---|---|
//! | `path` | unbiased (volumetric) path tracer: next-event estimation, MIS with area lights, Russian roulette | see [`path::PathOptions`] (`max_depth`, `rr_depth`) |
//! | `photon` | progressive volumetric photon mapping ([`photon`]): beam radiance estimate in media, caustic and global surface maps, any index structure | see [`photon::PhotonOptions`] |
//! | `reverse` | progressive photon mapping with reverse (camera) photon maps ([`reverse`]): camera points with spheres, light paths query them (`crossing` along medium segments, `covering` at diffuse hits) | see [`reverse::ReverseOptions`] |
//!
//! [`Integrator`] names them (scene files, the command line, checkpoints). Each has a
//! `render` function that hands its passes to [`progressive::run_passes`]: the engine
//! owns the schedule (passes or samples as units, ranges, resume), cancel, the time
//! limit, partial writes and the stage profile; the camera tile loop
//! ([`progressive::camera_tiles`]) and the camera-path step
//! ([`progressive::CameraWalk`]: null crossings, depth, BSDF sampling) are shared too,
//! as the light-path walk is ([`lightpath`]).
//!
//! Every estimate draws each random number it needs from an `Rng` keyed by `(seed,
//! pixel, sample)` (camera) or `(seed, pass, path)` (light); it holds no other state,
//! so images do not depend on the thread count.
//!
//! Imports inside the layer go one way: `progressive`, `kernel`, `boundary`, `groups` and `direct`
//! use only lower layers; `lightpath` uses none of the integrators (only the engine's
//! cancel flag), nor does `tally` (photon tallies, a light-path visitor); `path`,
//! `photon` and `reverse` use those and not each other; `measure` (the sensors read by
//! `path` or `photon`) sits above them.

pub mod boundary;
pub mod direct;
pub mod groups;
pub mod kernel;
pub mod lightpath;
pub mod measure;
pub mod path;
pub mod photon;
pub mod progressive;
pub mod reverse;
pub mod tally;

pub use crate::scene::Integrator;
pub use path::{PathOptions, PathTracer};
pub use progressive::{Cancel, ProgressiveOptions};
