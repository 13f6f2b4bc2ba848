//! Photon tracing: paths from the lights through surfaces and media, with the sampling
//! of the path tracer, storing photons at real scattering events and diffuse hits.
//!
//! Photon `i` of pass `k` draws all its random numbers from
//! `Rng::keyed(&[seed, stream::PHOTON, k, i])`; photons are traced in chunks of
//! [`CHUNK`] on the rayon pool and concatenated in index order, so the stored photons
//! (and their order) do not depend on the thread count.
//!
//! A photon starts at a light chosen in proportion to power (the scene's
//! `LightSampler`), with power `Le cos / (pdf_pos pdf_dir) / (pmf N)` for `N` photons
//! per pass, in the medium the light emits into (`Scene::light_media`). Then, like the
//! path tracer but with `TransportMode::Importance` at surfaces:
//! * in a medium, `Medium::sample_interaction` up to the next surface (the global
//!   medium is clipped to `Scene::world_bounds`): a real scattering event stores a
//!   volume photon of power `beta * weight` (the weight holds `sigma_s / pdf`), then the
//!   phase function is sampled; absorption ends the path; reaching the surface
//!   multiplies `beta` by the escape weight;
//! * null surfaces are passed (changing the medium), not counted as events;
//! * at a diffuse surface (not black) a surface photon of power `beta` is stored (caustic map if
//!   every event since the light was specular and there was at least one; global map if
//!   there was a diffuse or medium event; a direct photon, with no event before, is
//!   stored in the global map only with final gathering, because next-event estimation
//!   accounts for direct light otherwise); then the BSDF is sampled;
//! * with `SingleScatter::Nee`, volume photons with no event before (direct single
//!   scattering, which the camera pass computes by next-event estimation) are not
//!   stored;
//! * after every event, Russian roulette keeps the photon with probability
//!   `min(1, max_c(beta') / max_c(beta))` for the new weight `beta'` and divides by it,
//!   so surviving photons keep their power (a grey albedo `a` gives survival `a`).
//!
//! `max_depth` bounds the number of events (stores included) per photon: with 1 only
//! the first event is stored, with 0 none.

use super::SingleScatter;
use super::map::{MapKey, MapKind, Photon};
use crate::geometry::SurfaceHit;
use crate::integrator::path::MAX_NULL_CROSSINGS;
use crate::light::EmissionSample;
use crate::material::{Material, TransportMode};
use crate::math::{Ray, Vec3};
use crate::medium::MediumEvent;
use crate::profile::{Probe, Stage};
use crate::sampling::{Rng, stream};
use crate::scene::{LightMedium, Scene};
use crate::spectrum::Rgb;
use rayon::prelude::*;

/// Photons per parallel work item.
pub const CHUNK: u64 = 1024;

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

/// What the light path did so far.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum History {
    /// No event since the light.
    Direct,
    /// Only specular events, at least one.
    Caustic,
    /// Some diffuse or medium event.
    Other,
}

/// The part of medium `m` along `ray` (unit direction) before `t_hit`: `[t0, t1]`, the
/// global medium clipped to the scene's box; `None` when empty.
#[inline]
pub(crate) fn medium_segment(scene: &Scene, m: u32, ray: &Ray, t_hit: f32) -> Option<(f32, f32)> {
    if Some(m) == scene.global_medium {
        let (t0, t1) = scene.world_bounds.clip(ray.o, ray.d.recip(), 0.0, t_hit)?;
        (t1 > t0).then_some((t0, t1))
    } else {
        (t_hit > 0.0).then_some((0.0, t_hit))
    }
}

/// Timed closest-hit query.
#[inline(always)]
pub(crate) fn intersect(scene: &Scene, ray: &Ray, probe: &mut Probe) -> Option<SurfaceHit> {
    let t = probe.start();
    let hit = scene.intersect(ray, f32::INFINITY);
    probe.stop(Stage::GeometryIntersection, t);
    hit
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

/// Traces the photons of pass `pass` (1-based); returns them in photon order, and the
/// probe with the tracing and intersection times.
pub fn trace_pass(
    scene: &Scene,
    settings: &TraceSettings,
    pass: u32,
    profile: bool,
) -> (Vec<Photon>, Probe) {
    let n = settings.photons;
    let chunks = n.div_ceil(CHUNK);
    let parts: Vec<(Vec<Photon>, Probe)> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut probe = Probe::new(profile);
            let t0 = probe.start();
            let snap = probe.snapshot();
            let mut out = Vec::with_capacity(CHUNK as usize);
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                trace_photon(scene, settings, pass, i, &mut out, &mut probe);
            }
            probe.exclusive(Stage::PhotonTracing, t0, snap);
            (out, probe)
        })
        .collect();
    let total: usize = parts.iter().map(|p| p.0.len()).sum();
    let mut photons = Vec::with_capacity(total);
    let mut probe = Probe::new(profile);
    for (p, pr) in parts {
        photons.extend_from_slice(&p);
        probe.merge(&pr);
    }
    (photons, probe)
}

/// The medium a photon from light `li` leaving along `e` travels in.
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

/// Traces photon `i` of pass `pass`, appending its stored photons to `out`.
pub fn trace_photon(
    scene: &Scene,
    s: &TraceSettings,
    pass: u32,
    i: u64,
    out: &mut Vec<Photon>,
    probe: &mut Probe,
) {
    let mut rng = Rng::keyed(&[s.seed, stream::PHOTON, pass as u64, i]);
    let Some((li, pmf)) = scene.light_sampler.sample(rng.uniform()) else {
        return;
    };
    let light = &scene.lights[li];
    let u_pos = rng.uniform2();
    let u_dir = rng.uniform2();
    let Some(e) = light.sample_emission(scene.geometry.shapes(), u_pos, u_dir) else {
        return;
    };
    let mut beta = e.power / (pmf * s.photons as f32);
    if beta.is_black() || !beta.is_finite() {
        return;
    }
    let mut ray = e.ray;
    let mut medium = start_medium(scene, li, &e);
    let mut history = History::Direct;
    let mut depth = 0u32;
    let mut nulls = 0u32;
    loop {
        let hit = intersect(scene, &ray, probe);
        // the medium up to the surface
        if let Some(m) = medium {
            let t_hit = hit.map_or(f32::INFINITY, |h| h.t);
            if let Some((t0, t1)) = medium_segment(scene, m, &ray, t_hit) {
                let sub = Ray::new(ray.at(t0), ray.d);
                let med = &scene.media[m as usize];
                match med.sample_interaction(&sub, t1 - t0, &mut rng) {
                    MediumEvent::Scatter { p, weight, .. } => {
                        if depth >= s.max_depth {
                            return;
                        }
                        let power = beta * weight;
                        if !(s.single_scatter == SingleScatter::Nee && history == History::Direct) {
                            out.push(Photon {
                                p,
                                dir: ray.d,
                                power,
                                normal: Vec3::ZERO,
                                key: MapKey {
                                    kind: MapKind::Volume,
                                    owner: m,
                                },
                            });
                        }
                        depth += 1;
                        if depth >= s.max_depth {
                            return;
                        }
                        let Some(ps) = med.phase().sample(-ray.d, rng.uniform2()) else {
                            return;
                        };
                        if !roulette(&mut beta, power * (ps.value / ps.pdf), &mut rng) {
                            return;
                        }
                        history = History::Other;
                        ray = Ray::new(p, ps.wi);
                        nulls = 0;
                        continue;
                    }
                    MediumEvent::Absorb { .. } => return,
                    MediumEvent::Escape { weight } => {
                        beta *= weight;
                        if beta.is_black() || !beta.is_finite() {
                            return;
                        }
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
        if depth >= s.max_depth {
            return;
        }
        // a black diffuse surface reflects nothing: no photon to store
        let reflects = !matches!(mat, Material::Diffuse { albedo } if albedo.is_black());
        if !mat.is_specular() && reflects {
            let kind = match history {
                History::Direct if s.final_gather => Some(MapKind::Global),
                History::Direct => None,
                History::Caustic => Some(MapKind::Caustic),
                History::Other => Some(MapKind::Global),
            };
            if let Some(kind) = kind {
                out.push(Photon {
                    p: hit.p,
                    dir: ray.d,
                    power: beta,
                    normal: hit.ng,
                    key: MapKey {
                        kind,
                        owner: hit.shape,
                    },
                });
            }
        }
        depth += 1;
        if depth >= s.max_depth {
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
