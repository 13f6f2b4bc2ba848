//! Photon tracing: the light paths of [`crate::integrator::lightpath`] (emission,
//! propagation through surfaces and media with the sampling of the path tracer,
//! Russian roulette), storing photons at real scattering events and diffuse hits.
//!
//! Photon `i` of pass `k` is light path `i` of pass `k` (its random numbers keyed by
//! `(seed, stream::PHOTON, k, i)`); photons are traced in chunks of [`CHUNK`] on the
//! rayon pool and concatenated in index order, so the stored photons (and their order)
//! do not depend on the thread count.
//!
//! What is stored:
//! * at a real scattering event in a medium, a volume photon of the event's power
//!   (`beta` times the free-flight weight, which holds `sigma_s / pdf`); with
//!   `SingleScatter::Nee`, volume photons with no event before (direct single
//!   scattering, which the camera pass computes by next-event estimation) are not
//!   stored;
//! * at a diffuse surface (not black), a surface photon of power `beta`: in the caustic
//!   map if every event since the light was specular and there was at least one; in the
//!   global map if there was a diffuse or medium event; a direct photon, with no event
//!   before, is stored in the global map only with final gathering, because next-event
//!   estimation accounts for direct light otherwise.
//!
//! `max_depth` bounds the number of events (stores included) per photon: with 1 only
//! the first event is stored, with 0 none.

use super::SingleScatter;
use super::map::{MapKey, MapKind, Photon};
use crate::geometry::SurfaceHit;
use crate::integrator::lightpath::{
    self, History, LightPaths, LightVisitor, trace_chunks, trace_light_path,
};
use crate::integrator::progressive::Cancel;
use crate::math::Vec3;
use crate::profile::Probe;
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// Photons per parallel work item (the light paths' [`lightpath::CHUNK`]).
pub const CHUNK: u64 = lightpath::CHUNK;

/// What photon tracing needs to know.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceSettings {
    /// Photons emitted per pass.
    pub photons: u64,
    /// Seed of the render.
    pub seed: u64,
    /// Largest number of events per photon path.
    pub max_depth: u32,
    /// How single scattering of direct light is counted.
    pub single_scatter: SingleScatter,
    /// Whether direct photons are stored in the global maps (final gathering).
    pub final_gather: bool,
}

/// Traces the photons of pass `pass` (1-based); returns them in photon order, and the
/// probe with the tracing and intersection times; `None` when `cancel` is set during the
/// tracing (checked before every photon) or while the photons are copied into one array
/// (before every chunk's: the copy is bound by its page faults, [`crate::par`]).
pub fn trace_pass(
    scene: &Scene,
    settings: &TraceSettings,
    pass: u32,
    profile: bool,
    cancel: &Cancel,
) -> Option<(Vec<Photon>, Probe)> {
    let paths = LightPaths {
        count: settings.photons,
        seed: settings.seed,
        max_depth: settings.max_depth,
    };
    let parts = trace_chunks(scene, &paths, pass, profile, cancel, || Store {
        out: Vec::with_capacity(CHUNK as usize),
        settings,
    })?;
    let total: usize = parts.iter().map(|p| p.0.out.len()).sum();
    let mut photons = Vec::with_capacity(total);
    let mut probe = Probe::new(profile);
    for (p, pr) in parts {
        if cancel.is_set() {
            return None;
        }
        photons.extend_from_slice(&p.out);
        probe.merge(&pr);
    }
    Some((photons, probe))
}

/// Stores the photons of one light path.
struct Store<'a> {
    out: Vec<Photon>,
    settings: &'a TraceSettings,
}

impl LightVisitor for Store<'_> {
    #[inline(always)]
    fn scatter(&mut self, m: u32, p: Vec3, dir: Vec3, power: Rgb, history: History) {
        if !(self.settings.single_scatter == SingleScatter::Nee && history == History::Direct) {
            self.out.push(Photon {
                p,
                dir,
                power,
                normal: Vec3::ZERO,
                key: MapKey {
                    kind: MapKind::Volume,
                    owner: m,
                },
            });
        }
    }

    #[inline(always)]
    fn surface(
        &mut self,
        hit: &SurfaceHit,
        dir: Vec3,
        beta: Rgb,
        history: History,
        _probe: &mut Probe,
    ) {
        let kind = match history {
            History::Direct if self.settings.final_gather => Some(MapKind::Global),
            History::Direct => None,
            History::Caustic => Some(MapKind::Caustic),
            History::Other => Some(MapKind::Global),
        };
        if let Some(kind) = kind {
            self.out.push(Photon {
                p: hit.p,
                dir,
                power: beta,
                normal: hit.ng,
                key: MapKey {
                    kind,
                    owner: hit.shape,
                },
            });
        }
    }
}

/// Traces photon `i` of pass `pass`, appending its stored photons to `out`.
pub fn trace_photon(
    scene: &Scene,
    s: &TraceSettings,
    pass: u32,
    i: u64,
    out: &mut Vec<Photon>,
    probe: &mut Probe,
) {
    let paths = LightPaths {
        count: s.photons,
        seed: s.seed,
        max_depth: s.max_depth,
    };
    let mut store = Store {
        out: std::mem::take(out),
        settings: s,
    };
    trace_light_path(scene, &paths, pass, i, &mut store, probe);
    *out = store.out;
}
