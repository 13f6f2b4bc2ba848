//! The automatic balance of photons and camera samples per pass (issue 14): what
//! `hashbeam render` uses when neither the scene nor the command line sets `photons` /
//! `pass_spp` (or either of them; `--photons auto`, `--pass-spp auto` ask for it).
//!
//! # The rule: equal work of the two halves of a pass
//!
//! A pass costs `P c_p` (photon tracing and the map build, `c_p` per emitted photon) plus
//! `S N c_s` (the camera pass, `c_s` per camera sample, `N` pixels, `S` samples per
//! pixel). If the squared error after a budget `T` is `(a / (P c_p) + b / (S N c_s))`
//! times the cost of a pass over `T` (photon noise falling with the photon work, camera
//! noise -- the light's edge, antialiasing, next-event estimation -- with the camera
//! work), the best split is `P c_p / (S N c_s) = sqrt(a / b)`, which depends on the scene
//! and the image region; the split of **equal work**, `P c_p = S N c_s`, is within a
//! factor 2 of the best equal-error time whatever `a` and `b` are
//! (`(x + y)(a / x + b / y)` at `x = y` is at most twice its minimum `(sqrt a + sqrt b)^2`).
//! So the balance makes the two halves cost the same:
//!
//! * both chosen: `S = max(1, round(P0 c_p / (N c_s)))` with the anchor
//!   [`ANCHOR_PHOTONS`] `P0` (100 000, the per-pass photon count that won issue 14's
//!   measurement), then `P = max(P0, round(S N c_s / c_p))` (a large image whose single
//!   camera sample per pixel costs more than `P0` photons gets more photons instead);
//! * photons fixed (`render.photons`, `--photons N`): `S = max(1, round(P c_p / (N c_s)))`;
//! * camera samples fixed: `P = round(S N c_s / c_p)`;
//!
//! with `S <= `[`MAX_PASS_SPP`] and `P` in [`MIN_PHOTONS`]`..=`[`MAX_PHOTONS`].
//!
//! # The costs: deterministic work counts, not clocks
//!
//! The costs come from a **pilot** ([`pilot`]) that counts work, never from timings, so
//! the choice (and the image) is the same for any thread count, machine and load: it
//! traces [`PILOT_PHOTONS`] photons of pass 1 and builds their maps, then follows one
//! camera sample through up to [`PILOT_PIXELS`] pixels spread over the image, counting
//! ray-scene intersections, stored photons and photon-map queries ([`PilotCounts`]).
//! [`Weights`] turns the counts into nanoseconds with fixed per-unit weights calibrated
//! once (README "Photon and camera balance": the stage profile of `--stats` on the
//! shipped scenes, 2 threads, at 100 000 photons per pass). The per-query weight holds
//! the kernel sums of a typical query at that photon density; a beam query's hits grow
//! slowly with the density (`~ P^(1/3)` in a medium), which the rule does not follow.
//!
//! # Example
//!
//! ```
//! use hashbeam::integrator::photon::balance::{choose, Auto, PilotCounts, Weights};
//! let counts = PilotCounts {
//!     photons: 4096,
//!     photon_rays: 4096 * 5,
//!     stored: 4096 * 3,
//!     samples: 1024,
//!     sample_rays: 1024 * 3,
//!     queries: 1024 * 2,
//! };
//! let w = Weights::CALIBRATED;
//! // a small image: many camera samples per pass for the anchor's photons
//! let small = choose(&counts, &w, 16.0, 32 * 32, Auto { photons: true, pass_spp: true }, 100_000, 1);
//! // a large one: one sample per pixel, and more photons to match its cost
//! let large = choose(&counts, &w, 16.0, 1024 * 1024, Auto { photons: true, pass_spp: true }, 100_000, 1);
//! assert!(small.pass_spp > large.pass_spp && large.pass_spp == 1);
//! assert!(large.photons >= small.photons);
//! ```

use crate::error::Result;
use crate::integrator::photon::{
    Estimator, PhotonMaps, PhotonOptions, RadiusMode, Scratch, trace_pass,
};
use crate::profile::Stage;
use crate::sampling::{Rng, stream};
use crate::scene::Scene;

/// Photons per pass the balance starts from when it chooses both numbers.
pub const ANCHOR_PHOTONS: u64 = 100_000;
/// Fewest photons per pass the balance chooses.
pub const MIN_PHOTONS: u64 = 10_000;
/// Most photons per pass the balance chooses.
pub const MAX_PHOTONS: u64 = 4_000_000;
/// Most camera samples per pixel per pass the balance chooses.
pub const MAX_PASS_SPP: u32 = 256;
/// Photons the pilot traces (pass 1's first ones).
pub const PILOT_PHOTONS: u64 = 4096;
/// Pixels the pilot follows one camera sample through (spread evenly over the image).
pub const PILOT_PIXELS: u64 = 1024;
/// The sample index of the pilot's camera samples (keyed apart from every pass's).
const PILOT_SAMPLE: u64 = u64::MAX;

/// Which of the two numbers the balance chooses (the other is kept).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Auto {
    /// Photons per pass.
    pub photons: bool,
    /// Camera samples per pixel per pass.
    pub pass_spp: bool,
}

impl Auto {
    /// True when the balance chooses either number.
    pub fn any(self) -> bool {
        self.photons || self.pass_spp
    }
}

/// What the pilot counted.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct PilotCounts {
    /// Photons emitted.
    pub photons: u64,
    /// Ray-scene intersections of their paths.
    pub photon_rays: u64,
    /// Photons stored in the maps.
    pub stored: u64,
    /// Camera samples followed.
    pub samples: u64,
    /// Ray-scene intersections of the camera samples (camera rays, shadow rays).
    pub sample_rays: u64,
    /// Photon-map queries of the camera samples (`crossing` and `covering`).
    pub queries: u64,
}

/// Fixed per-unit costs in nanoseconds of one core (calibrated once: module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// One ray-scene intersection (photon or camera ray).
    pub ray: f64,
    /// One emitted photon (emission, the path's set-up), without its events.
    pub photon: f64,
    /// One event of a photon path (one per intersection: medium sampling, BSDF
    /// sampling, storing), without the intersection itself.
    pub photon_event: f64,
    /// One stored photon in the map build, per density-radius neighbour `k`.
    pub stored_per_neighbour: f64,
    /// One stored photon in the map build (index insertion, sorting).
    pub stored: f64,
    /// One camera sample, without its intersections and queries.
    pub sample: f64,
    /// One photon-map query with its kernel sums, per density-radius neighbour `k`.
    pub query_per_neighbour: f64,
}

impl Weights {
    /// The committed calibration (README "Photon and camera balance"; the two map-build
    /// weights scaled by 0.42 on 2026-12-18, when the bounded neighbour search cut the
    /// index build stage of the calibration scenes to 0.41-0.44 of its thread time).
    pub const CALIBRATED: Weights = Weights {
        ray: 1300.0,
        photon: 800.0,
        photon_event: 700.0,
        stored_per_neighbour: 185.0,
        stored: 3150.0,
        sample: 2000.0,
        query_per_neighbour: 1200.0,
    };
}

/// The balance chosen for a render.
#[derive(Clone, Debug, PartialEq)]
pub struct Balance {
    /// Photons per pass.
    pub photons: u64,
    /// Camera samples per pixel per pass.
    pub pass_spp: u32,
    /// Modelled cost of one emitted photon (ns).
    pub photon_cost: f64,
    /// Modelled cost of one camera sample (ns).
    pub sample_cost: f64,
    /// Pixels of the image.
    pub pixels: u64,
    /// What the pilot counted.
    pub counts: PilotCounts,
}

impl Balance {
    /// Modelled photon work of a pass (ns).
    pub fn photon_work(&self) -> f64 {
        self.photons as f64 * self.photon_cost
    }

    /// Modelled camera work of a pass (ns).
    pub fn camera_work(&self) -> f64 {
        self.pass_spp as f64 * self.pixels as f64 * self.sample_cost
    }
}

/// The density-radius neighbours the costs scale with (16 for fixed radii: the default
/// `k`, a typical query's hits).
fn neighbours(opts: &PhotonOptions) -> f64 {
    match opts.radius {
        RadiusMode::Density { k, .. } => k as f64,
        RadiusMode::Fixed(_) => 16.0,
    }
}

/// Counts the work of pass 1's first [`PILOT_PHOTONS`] photons (tracing, map build) and
/// of one camera sample in up to [`PILOT_PIXELS`] pixels against their maps. Keyed by
/// the seed like the passes, so the counts do not depend on the thread count.
///
/// # Errors
/// Index errors of the pilot's maps.
pub fn pilot(scene: &Scene, opts: &PhotonOptions) -> Result<PilotCounts> {
    let mut o = opts.clone();
    o.photons = PILOT_PHOTONS;
    let settings = o.trace_settings();
    let Some((photons, probe)) = trace_pass(scene, &settings, 1, true, &o.run.cancel) else {
        return Ok(PilotCounts::default());
    };
    let Some(maps) = PhotonMaps::build(scene, &photons, &o, 1)? else {
        return Ok(PilotCounts::default());
    };
    let est = Estimator {
        scene,
        maps: &maps,
        opts: &o,
    };
    let cam = &scene.camera;
    let pixels = cam.width as u64 * cam.height as u64;
    let samples = pixels.min(PILOT_PIXELS);
    let mut scratch = Scratch::new(true);
    for i in 0..samples {
        let pixel = i * pixels / samples;
        let (x, y) = (
            (pixel % cam.width as u64) as f32,
            (pixel / cam.width as u64) as f32,
        );
        let mut rng = Rng::keyed(&[opts.run.seed, stream::CAMERA, pixel, PILOT_SAMPLE]);
        let ray = cam.generate_ray(x + rng.uniform(), y + rng.uniform());
        let t0 = scratch.probe.start();
        let snap = scratch.probe.snapshot();
        est.li(&ray, &mut rng, &mut scratch);
        scratch
            .probe
            .exclusive(Stage::RadianceComputation, t0, snap);
    }
    Ok(PilotCounts {
        photons: PILOT_PHOTONS,
        photon_rays: probe.calls(Stage::GeometryIntersection),
        stored: photons.len() as u64,
        samples,
        sample_rays: scratch.probe.calls(Stage::GeometryIntersection),
        queries: scratch.probe.calls(Stage::PhotonSearch),
    })
}

/// The balance for `counts` (the rule of the module docs): `k` the density-radius
/// neighbours, `pixels` the image's, `auto` which numbers to choose, `photons` and
/// `pass_spp` the values kept where `auto` is off.
pub fn choose(
    counts: &PilotCounts,
    w: &Weights,
    k: f64,
    pixels: u64,
    auto: Auto,
    photons: u64,
    pass_spp: u32,
) -> Balance {
    let per = |n: u64, d: u64| n as f64 / d.max(1) as f64;
    let photon_cost = w.photon
        + (w.ray + w.photon_event) * per(counts.photon_rays, counts.photons)
        + (w.stored + w.stored_per_neighbour * k) * per(counts.stored, counts.photons);
    let sample_cost = w.sample
        + w.ray * per(counts.sample_rays, counts.samples)
        + w.query_per_neighbour * k * per(counts.queries, counts.samples);
    let spp_for = |p: u64| {
        let s = (p as f64 * photon_cost / (pixels.max(1) as f64 * sample_cost)).round();
        s.clamp(1.0, MAX_PASS_SPP as f64) as u32
    };
    let photons_for = |s: u32| {
        let p = (s as f64 * pixels as f64 * sample_cost / photon_cost).round();
        p.clamp(MIN_PHOTONS as f64, MAX_PHOTONS as f64) as u64
    };
    let (photons, pass_spp) = match (auto.photons, auto.pass_spp) {
        (true, true) => {
            let s = spp_for(ANCHOR_PHOTONS);
            (photons_for(s).max(ANCHOR_PHOTONS), s)
        }
        (false, true) => (photons, spp_for(photons)),
        (true, false) => (photons_for(pass_spp), pass_spp),
        (false, false) => (photons, pass_spp),
    };
    Balance {
        photons,
        pass_spp,
        photon_cost,
        sample_cost,
        pixels,
        counts: counts.clone(),
    }
}

/// The pilot and the rule for `opts` on `scene` (`opts.photons` / `opts.pass_spp` kept
/// where `auto` is off).
///
/// # Errors
/// As [`pilot`].
pub fn balance(scene: &Scene, opts: &PhotonOptions, auto: Auto) -> Result<Balance> {
    let counts = pilot(scene, opts)?;
    let pixels = scene.camera.width as u64 * scene.camera.height as u64;
    Ok(choose(
        &counts,
        &Weights::CALIBRATED,
        neighbours(opts),
        pixels,
        auto,
        opts.photons,
        opts.pass_spp,
    ))
}
