//! Light-path tracing shared by the photon integrators: emission from the lights and
//! propagation through surfaces and media with the sampling of the path tracer, with
//! the events of the path handed to a [`LightVisitor`].
//!
//! `photon` stores photons at the events ([`super::photon::trace`]); `reverse` queries
//! its camera points along the segments and at the diffuse hits
//! ([`super::reverse`]). Both walk the same paths: light path `i` of pass `k`
//! draws its random numbers from `Rng::keyed(&[seed, stream::PHOTON, k, i])`, and a
//! visitor that draws none (the photon store) leaves the path exactly as it was before
//! this module was factored out of the photon tracer.
//!
//! # The walk
//!
//! A path starts at a light chosen in proportion to power (the scene's
//! `photon_sampler`), with power `Le cos / (pdf_pos pdf_dir) / (pmf N)` for `N` paths per
//! pass, in the medium the light emits into (`Scene::light_media`), or at a point of an
//! emissive medium (`Scene::volume_emitters`) with power `4 pi sigma_a Le / (pdf_pos pmf
//! N)` and an isotropic direction ([`start_light_path`]). Then, with
//! `TransportMode::Importance` at surfaces:
//! * in a medium, the part of the ray up to the next surface (the global medium clipped
//!   to `Scene::world_bounds`) is reported as a segment ([`LightVisitor::segment`], with
//!   the power at its start), then `Medium::sample_interaction` decides: a real
//!   scattering event is reported ([`LightVisitor::scatter`], power `beta * weight`: the
//!   weight holds `sigma_s / pdf`), then the phase function is sampled; absorption ends
//!   the path; reaching the surface multiplies `beta` by the escape weight;
//! * null surfaces are passed (changing the medium), not counted as events;
//! * at a diffuse surface that reflects (albedo not black) the hit is reported
//!   ([`LightVisitor::surface`], power `beta` arriving), then the BSDF is sampled;
//! * after every event, Russian roulette keeps the path with probability
//!   `min(1, max_c(beta') / max_c(beta))` for the new weight `beta'` and divides by it,
//!   so surviving paths keep their power (a grey albedo `a` gives survival `a`).
//!
//! `max_depth` bounds the number of events (reported ones included) per path: with 1
//! only the first event is reported, with 0 none. Segments are reported only while
//! fewer than `max_depth` events happened.
//!
//! Every callback gets the path's [`History`] before the event: `Direct` (no event
//! since the light), `Caustic` (only specular events, at least one), `Other`. Paths from
//! emissive media start as `Other`: the camera side reaches them by collecting emission
//! along its segments, never by next-event estimation, so the photons of every later
//! event must be stored (light scattered at least once; emission seen directly is the
//! camera's).

use crate::geometry::SurfaceHit;
use crate::integrator::progressive::Cancel;
use crate::light::EmissionSample;
use crate::material::{Material, TransportMode};
use crate::math::{Ray, Vec3};
use crate::medium::MediumEvent;
use crate::profile::{Probe, Stage};
use crate::sampling::{Rng, stream, uniform_sphere};
use crate::scene::{LightMedium, MAX_NULL_CROSSINGS, Scene};
use crate::spectrum::Rgb;
use rayon::prelude::*;

/// What a light path did before an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum History {
    /// No event since the light.
    Direct,
    /// Only specular events, at least one.
    Caustic,
    /// Some diffuse or medium event.
    Other,
}

/// The light paths of a pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LightPaths {
    /// Paths emitted per pass (`N` in the emitted power).
    pub count: u64,
    /// Seed of the render.
    pub seed: u64,
    /// Largest number of events per path.
    pub max_depth: u32,
}

/// Receives the events of a light path (every method defaults to doing nothing).
pub trait LightVisitor {
    /// Every free flight of the path, before its medium is sampled: `ray` (unit
    /// direction) up to the next surface at `t_hit` (infinite when none), starting in
    /// `medium` (`None`: vacuum) with power `beta` at `t = 0`. The sensors' tallies use
    /// it (a flux or track length along the flight weighted by the transmittance); a
    /// visitor may draw random numbers from `rng` as in [`LightVisitor::segment`].
    #[inline(always)]
    fn flight(
        &mut self,
        _ray: &Ray,
        _t_hit: f32,
        _medium: Option<u32>,
        _beta: Rgb,
        _rng: &mut Rng,
    ) {
    }

    /// The path ends absorbed in medium `m` at `p`, with power `beta` arriving there:
    /// an `Absorb` event of the free flight (`roulette` false; media without
    /// scattering) or a real scattering event, already reported by
    /// [`LightVisitor::scatter`], after which Russian roulette ended the path
    /// (`roulette` true: the absorption the scattering weight holds; for a grey medium
    /// of albedo `a` the roulette survives with probability `a`, as analog absorption).
    #[inline(always)]
    fn absorb(&mut self, _m: u32, _p: Vec3, _beta: Rgb, _roulette: bool) {}

    /// The path crosses medium `m` along `sub` (unit direction) over `[0, len]` with
    /// power `beta` at `t = 0`, before the free-flight sampling of the segment. A
    /// visitor may draw random numbers from `rng` (the path then continues with other
    /// numbers, still independent of everything before).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn segment(
        &mut self,
        _m: u32,
        _sub: &Ray,
        _len: f32,
        _beta: Rgb,
        _history: History,
        _rng: &mut Rng,
        _probe: &mut Probe,
    ) {
    }

    /// A real scattering event in medium `m` at `p`, arriving along `dir`, with power
    /// `power` (the free-flight weight, `sigma_s / pdf`, included).
    #[inline(always)]
    fn scatter(&mut self, _m: u32, _p: Vec3, _dir: Vec3, _power: Rgb, _history: History) {}

    /// A diffuse, reflecting surface hit, arriving along `dir` with power `beta`.
    #[inline(always)]
    fn surface(
        &mut self,
        _hit: &SurfaceHit,
        _dir: Vec3,
        _beta: Rgb,
        _history: History,
        _probe: &mut Probe,
    ) {
    }
}

/// Light paths per parallel work item of [`trace_chunks`].
pub const CHUNK: u64 = 1024;

/// Traces the `paths.count` light paths of pass `pass` (1-based) in chunks of [`CHUNK`]
/// on the rayon pool, each chunk with its own visitor (made by `make`) and probe (its
/// tracing time as the photon-tracing stage); returns them in chunk order, so a result
/// folded in that order does not depend on the thread count. `None` when `cancel` is set
/// during the tracing (checked before every path).
pub fn trace_chunks<V: LightVisitor + Send>(
    scene: &Scene,
    paths: &LightPaths,
    pass: u32,
    profile: bool,
    cancel: &Cancel,
    make: impl Fn() -> V + Sync,
) -> Option<Vec<(V, Probe)>> {
    let n = paths.count;
    (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut probe = Probe::new(profile);
            let t0 = probe.start();
            let snap = probe.snapshot();
            let mut v = make();
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                if cancel.is_set() {
                    return None;
                }
                trace_light_path(scene, paths, pass, i, &mut v, &mut probe);
            }
            probe.exclusive(Stage::PhotonTracing, t0, snap);
            Some((v, probe))
        })
        .collect()
}

/// Russian roulette from weight `beta` to `next`: survive with probability
/// `min(1, max_c(next) / max_c(beta))`, dividing by it.
#[inline]
fn roulette(beta: &mut Rgb, next: Rgb, rng: &mut Rng) -> bool {
    let old = beta.max_channel();
    let new = next.max_channel();
    if new.is_nan() || new <= 0.0 || !next.is_finite() || old.is_nan() || old <= 0.0 {
        return false;
    }
    let q = new / old;
    if q < 1.0 {
        if rng.uniform() >= q {
            return false;
        }
        *beta = next / q;
    } else {
        *beta = next;
    }
    true
}

/// The medium a path from light `li` leaving along `e` travels in.
fn start_medium(scene: &Scene, li: usize, e: &EmissionSample) -> Option<u32> {
    match scene.light_media.get(li).copied() {
        Some(LightMedium::Fixed(m)) => m,
        Some(LightMedium::Sides(mi)) => {
            if e.ray.d.dot(e.ng) < 0.0 {
                mi.interior
            } else {
                mi.exterior
            }
        }
        None => scene.global_medium,
    }
}

/// Where a light path starts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathStart {
    /// The first ray (unit direction).
    pub ray: Ray,
    /// The photon power (the emitted power estimate divided by the source's selection
    /// probability and the paths per pass).
    pub power: Rgb,
    /// The medium the ray starts in.
    pub medium: Option<u32>,
    /// `Direct` for lights; `Other` for emissive media (next-event estimation does not
    /// reach them, so every event of their paths is counted from the maps).
    pub history: History,
}

/// Emits a light path: a source chosen by [`Scene::photon_sampler`] (a light, or an
/// emissive medium: a point of its emission, [`crate::medium::Medium::sample_emission_point`],
/// kept when point location puts it in that medium, with an isotropic direction and
/// power `4 pi sigma_a Le / pdf`); `None` when the source gives nothing. Without
/// emissive media it draws the same numbers as before they existed.
pub fn start_light_path(scene: &Scene, paths: &LightPaths, rng: &mut Rng) -> Option<PathStart> {
    let (li, pmf) = scene.photon_sampler.sample(rng.uniform())?;
    let n = scene.lights.len();
    let start = if li < n {
        let light = &scene.lights[li];
        let u_pos = rng.uniform2();
        let u_dir = rng.uniform2();
        let e = light.sample_emission(scene.geometry.shapes(), u_pos, u_dir)?;
        PathStart {
            ray: e.ray,
            power: e.power / (pmf * paths.count as f32),
            medium: start_medium(scene, li, &e),
            history: History::Direct,
        }
    } else {
        let em = scene.volume_emitters.get(li - n)?;
        let med = &scene.media[em.medium as usize];
        let (p, source) = med.sample_emission_point(em.bounds, rng)?;
        let d = uniform_sphere(rng.uniform2());
        if scene.medium_at(p, d) != Some(em.medium) {
            return None;
        }
        PathStart {
            ray: Ray::new(p, d),
            power: source * (4.0 * std::f32::consts::PI / (pmf * paths.count as f32)),
            medium: Some(em.medium),
            history: History::Other,
        }
    };
    (!start.power.is_black() && start.power.is_finite()).then_some(start)
}

/// Traces light path `i` of pass `pass` (1-based), reporting its events to `v`; the
/// path's intersections are timed as geometry intersection in `probe`.
pub fn trace_light_path<V: LightVisitor>(
    scene: &Scene,
    paths: &LightPaths,
    pass: u32,
    i: u64,
    v: &mut V,
    probe: &mut Probe,
) {
    let mut rng = Rng::keyed(&[paths.seed, stream::PHOTON, pass as u64, i]);
    let Some(start) = start_light_path(scene, paths, &mut rng) else {
        return;
    };
    let max_depth = paths.max_depth;
    let mut beta = start.power;
    let mut ray = start.ray;
    let mut medium = start.medium;
    let mut history = start.history;
    let mut depth = 0u32;
    let mut nulls = 0u32;
    loop {
        let hit = scene.intersect_timed(&ray, probe);
        let t_hit = hit.map_or(f32::INFINITY, |h| h.t);
        v.flight(&ray, t_hit, medium, beta, &mut rng);
        // the medium up to the surface
        if let Some(m) = medium
            && let Some((t0, t1)) = scene.medium_segment(m, &ray, t_hit)
        {
            let sub = Ray::new(ray.at(t0), ray.d);
            v.segment(m, &sub, t1 - t0, beta, history, &mut rng, probe);
            let med = &scene.media[m as usize];
            match med.sample_interaction(&sub, t1 - t0, &mut rng) {
                MediumEvent::Scatter { p, weight, .. } => {
                    if depth >= max_depth {
                        return;
                    }
                    let power = beta * weight;
                    v.scatter(m, p, ray.d, power, history);
                    depth += 1;
                    if depth >= max_depth {
                        return;
                    }
                    let Some(ps) = med.phase().sample(-ray.d, rng.uniform2()) else {
                        return;
                    };
                    let arriving = beta;
                    if !roulette(&mut beta, power * (ps.value / ps.pdf), &mut rng) {
                        v.absorb(m, p, arriving, true);
                        return;
                    }
                    history = History::Other;
                    ray = Ray::new(p, ps.wi);
                    nulls = 0;
                    continue;
                }
                MediumEvent::Absorb { t } => {
                    v.absorb(m, sub.at(t), beta, false);
                    return;
                }
                MediumEvent::Escape { weight } => {
                    beta *= weight;
                    if beta.is_black() || !beta.is_finite() {
                        return;
                    }
                }
            }
        }
        let Some(hit) = hit else {
            return;
        };
        let mat = scene.material(&hit);
        if mat.is_null() {
            nulls += 1;
            if nulls > MAX_NULL_CROSSINGS {
                return;
            }
            medium = scene.medium_after(&hit, ray.d, medium);
            ray = hit.spawn(ray.d);
            continue;
        }
        nulls = 0;
        if depth >= max_depth {
            return;
        }
        // a black diffuse surface reflects nothing: nothing to report
        let reflects = !matches!(mat, Material::Diffuse { albedo } if albedo.is_black());
        if !mat.is_specular() && reflects {
            v.surface(&hit, ray.d, beta, history, probe);
        }
        depth += 1;
        if depth >= max_depth {
            return;
        }
        let wo = -ray.d;
        let Some(bs) = mat.sample(
            wo,
            &hit,
            rng.uniform(),
            rng.uniform2(),
            TransportMode::Importance,
        ) else {
            return;
        };
        let next = beta * bs.f * (bs.wi.dot(hit.ns).abs() / bs.pdf);
        if !roulette(&mut beta, next, &mut rng) {
            return;
        }
        history = match (bs.is_specular, history) {
            (true, History::Direct | History::Caustic) => History::Caustic,
            _ => History::Other,
        };
        medium = scene.medium_after(&hit, bs.wi, medium);
        ray = hit.spawn(bs.wi);
    }
}
