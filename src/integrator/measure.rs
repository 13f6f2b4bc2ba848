//! Measuring: the scene's sensors ([`crate::sensor`]) read by the path tracer or by the
//! photon integrator, each reading an estimate (RGB) with its standard error from
//! independent batches, run by the one progressive engine ([`run_passes`]: schedule,
//! cancel, time limit, per-pass callback).
//!
//! # Path tracer (`Integrator::Path`, units: samples per sensor)
//!
//! Sample `k` of sensor `j` draws its numbers from `Rng::keyed(&[seed, stream::SENSOR,
//! j, k])`; every sample is an independent batch.
//! * **Radiance**: the path tracer's radiance along the meter's ray
//!   ([`PathTracer::li_from`], starting in the sensor's medium).
//! * **Irradiance**: a uniform point `x` of the patch (disk or parallelogram) and a *virtual vertex* there whose
//!   lobe is `max(0, n . w) / pi` (a white Lambertian reflector): next-event estimation
//!   (one light by power, a shadow ray, MIS for area lights) plus one cosine-sampled
//!   continuation traced by the path tracer (emitters it reaches MIS-weighted against
//!   the light sample), times `pi`. So point lights are measured (a ray alone never
//!   finds them).
//! * **Fluence**: a uniform point of the probe ball and a virtual vertex with the
//!   isotropic lobe `1 / (4 pi)`, the same two parts, times `4 pi`.
//!
//! # Photon integrator (`Integrator::Photon`, units: passes)
//!
//! Pass `i` traces the photons of pass `i` (the photon renderer's, with the same seed,
//! count and depth); each pass is an independent batch.
//! * **Radiance**: the photon maps of the pass are built as for a render and the
//!   camera-side estimator ([`Estimator::li_from`]: beam estimate in media, surface
//!   estimates and next-event estimation at diffuse hits) is evaluated along the meter's
//!   ray, `pass_spp` times per pass (sample `k` keyed like the path tracer's, `k`
//!   counted over all passes), averaged.
//! * **Irradiance**: a flux tally, no kernel: every free flight of a photon
//!   ([`LightVisitor::flight`]) that crosses the patch arriving at its front (`d . n <
//!   0`) adds `beta T(t) / A`, `beta` the power at the flight's start and `T(t)` the
//!   transmittance to the crossing (exact in homogeneous media, ratio tracking in
//!   grids): the expected flux the photon carries through the patch, an unbiased
//!   estimate of the irradiance averaged over it (direct light included).
//! * **Fluence**: the track-length estimator, `sum beta int_chord T(t) dt / V` over the
//!   chords of the flights through the probe ball (closed form in homogeneous media, one
//!   uniform point of the chord in grids). Chosen over the collision estimator
//!   (`sum Phi / (sigma_s V)` over scattering events in the probe) because it works where
//!   nothing scatters (absorbing media, vacuum) and scores every photon that crosses the
//!   probe, not only those that collide in it: lower variance in thin media.
//!
//! The photon tallies need only the light paths; the maps are built only when the scene
//! has a radiance meter (the paths are then traced twice, once per use: the same paths
//! when no grid medium makes the tally draw numbers).
//!
//! # Standard errors and determinism
//!
//! For `n >= 2` batches with values `x_b`, the estimate is their mean and its standard
//! error `sqrt(sum (x_b - mean)^2 / (n (n - 1)))`. Batch values are computed in parallel
//! and added in batch order, so the readings are the same, bit for bit, for any thread
//! count. (With the photon integrator the radius of the radiance meter's estimate
//! shrinks over passes, so its batches are independent but not identically
//! distributed; the standard error then describes the noise, not the kernel bias.)

use crate::error::{Error, Result};
use crate::film::Film;
use crate::integrator::Integrator;
use crate::integrator::direct::{SensorLobe, Vertex, light_sample};
use crate::integrator::lightpath::{LightPaths, LightVisitor, trace_chunks};
use crate::integrator::path::{PathOptions, PathTracer};
use crate::integrator::photon::{Estimator, PhotonMaps, PhotonOptions, Scratch, trace_pass};
use crate::integrator::progressive::{
    PassSink, PassSize, ProgressiveOptions, run_passes, with_threads,
};
use crate::math::{Ray, Vec3};
use crate::medium::beer_lambert;
use crate::profile::Probe;
use crate::sampling::{Rng, stream};
use crate::scene::Scene;
use crate::sensor::{Sensor, SensorKind};
use crate::spectrum::Rgb;
use rayon::prelude::*;
use serde::Serialize;
use std::ops::Range;

/// Options of a measurement: the integrator and its options (whose `run` is the
/// schedule: samples per sensor for the path tracer, passes for the photon integrator;
/// seed, threads, time limit, cancel).
#[derive(Clone, Debug)]
pub struct MeasureOptions {
    /// `Path` or `Photon`.
    pub integrator: Integrator,
    /// The path tracer's options (`run.passes`: samples per sensor).
    pub path: PathOptions,
    /// The photon integrator's options (`run.passes`: passes; `photons` per pass;
    /// `pass_spp`: radiance-meter rays per pass).
    pub photon: PhotonOptions,
}

impl MeasureOptions {
    /// The scene's settings for `integrator` with `units` samples (path) or passes
    /// (photon).
    pub fn new(scene: &Scene, integrator: Integrator, units: u32) -> Self {
        let mut path = PathOptions::new(scene, units);
        path.run.passes = units;
        let mut photon = PhotonOptions::from_scene(scene);
        photon.run.passes = units;
        Self {
            integrator,
            path,
            photon,
        }
    }

    /// The schedule of the chosen integrator.
    pub fn run(&self) -> &ProgressiveOptions {
        match self.integrator {
            Integrator::Photon => &self.photon.run,
            _ => &self.path.run,
        }
    }

    /// The schedule of the chosen integrator, to change it.
    pub fn run_mut(&mut self) -> &mut ProgressiveOptions {
        match self.integrator {
            Integrator::Photon => &mut self.photon.run,
            _ => &mut self.path.run,
        }
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Setting`] naming `integrator` (not `path` or `photon`), `run.passes`
    /// (fewer than 2 batches: no standard error), or the integrator's own fields.
    pub fn validate(&self) -> Result<()> {
        match self.integrator {
            Integrator::Path => self.path.run.validate()?,
            Integrator::Photon => self.photon.validate()?,
            Integrator::Reverse => {
                return Err(Error::Setting {
                    field: "integrator".into(),
                    expected: "path or photon (the integrators that read sensors)".into(),
                    found: "reverse".into(),
                });
            }
        }
        let n = self.run().passes;
        if n < 2 {
            return Err(Error::Setting {
                field: "run.passes".into(),
                expected: "at least 2 batches (samples or passes), for a standard error".into(),
                found: n.to_string(),
            });
        }
        Ok(())
    }
}

/// One sensor's result.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reading {
    /// The sensor's name.
    pub name: String,
    /// `radiance`, `irradiance` or `fluence`.
    pub kind: &'static str,
    /// Unit of the estimate.
    pub unit: &'static str,
    /// The estimate (RGB): the mean of the batches.
    pub estimate: [f64; 3],
    /// Its standard error (RGB), from the spread of the batches.
    pub std_error: [f64; 3],
    /// Batches (samples or passes) in the estimate.
    pub batches: u64,
    /// Batches dropped for a value that was not finite.
    pub rejected: u64,
}

/// What a measurement did.
#[derive(Clone, Debug, Serialize)]
pub struct Measurement {
    /// The integrator.
    pub integrator: &'static str,
    /// The seed.
    pub seed: u64,
    /// One reading per sensor, in the scene's order.
    pub readings: Vec<Reading>,
    /// Passes of the engine.
    pub passes: u32,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// True when the cancel flag stopped it early (the readings hold the completed
    /// batches).
    pub cancelled: bool,
}

/// What a pass reports to the sink: its batches.
#[derive(Clone, Debug)]
pub struct MeasurePass {
    /// The batches (samples or passes, 0-based) of the pass.
    pub batches: Range<u32>,
}

/// Running sums of the batches of one sensor.
#[derive(Clone, Copy, Debug, Default)]
struct Batches {
    n: u64,
    sum: [f64; 3],
    sum_sq: [f64; 3],
    rejected: u64,
}

impl Batches {
    fn add(&mut self, x: Rgb) {
        if !x.is_finite() {
            self.rejected += 1;
            return;
        }
        self.n += 1;
        for c in 0..3 {
            let v = x[c] as f64;
            self.sum[c] += v;
            self.sum_sq[c] += v * v;
        }
    }

    fn reading(&self, s: &Sensor) -> Reading {
        let n = self.n as f64;
        let mut estimate = [0.0; 3];
        let mut std_error = [f64::NAN; 3];
        for c in 0..3 {
            if self.n > 0 {
                estimate[c] = self.sum[c] / n;
            }
            if self.n > 1 {
                let var = ((self.sum_sq[c] - n * estimate[c] * estimate[c]) / (n - 1.0)).max(0.0);
                std_error[c] = (var / n).sqrt();
            }
        }
        Reading {
            name: s.name.clone(),
            kind: s.kind.name(),
            unit: match s.kind {
                SensorKind::Radiance { .. } => "W/(m^2 sr)",
                _ => "W/m^2",
            },
            estimate,
            std_error,
            batches: self.n,
            rejected: self.rejected,
        }
    }
}

/// Reads every sensor of `scene` with `opts`, through [`run_passes`] (the sink hears of
/// every pass and may stop the measurement by returning an error).
///
/// # Errors
/// [`Error::Invalid`] naming `sensors` when the scene has none; invalid options
/// ([`MeasureOptions::validate`]); a thread pool that cannot be created; index errors;
/// the sink's error.
pub fn measure(
    scene: &Scene,
    opts: &MeasureOptions,
    sink: &mut (dyn PassSink<MeasurePass> + Send),
) -> Result<Measurement> {
    if scene.sensors.is_empty() {
        return Err(Error::invalid(
            &scene.file,
            "sensors",
            "at least one sensor to measure (see scenes/README.md, \"Sensors\")",
            "none",
        ));
    }
    opts.validate()?;
    let run = opts.run();
    with_threads(run.threads, || {
        let mut acc = vec![Batches::default(); scene.sensors.len()];
        // the engine's film is not used: readings are kept in `acc`
        let mut film = Film::new(1, 1);
        let size = match opts.integrator {
            Integrator::Photon => PassSize::One,
            _ => PassSize::Timed,
        };
        let stats = run_passes(run, size, &mut film, Vec::new(), sink, &mut |_, input| {
            let values = match opts.integrator {
                Integrator::Photon => photon_pass(scene, &opts.photon, input.units.start + 1)?,
                _ => path_batches(scene, &opts.path, input.units.clone()),
            };
            let Some(values) = values else {
                return Ok(None);
            };
            for batch in values {
                for (a, v) in acc.iter_mut().zip(batch) {
                    a.add(v);
                }
            }
            Ok(Some(MeasurePass {
                batches: input.units,
            }))
        })?;
        Ok(Measurement {
            integrator: opts.integrator.name(),
            seed: run.seed,
            readings: acc
                .iter()
                .zip(&scene.sensors)
                .map(|(a, s)| a.reading(s))
                .collect(),
            passes: stats.passes,
            seconds: stats.elapsed.as_secs_f64(),
            cancelled: stats.cancelled,
        })
    })
}

/// The path tracer's samples `units` of every sensor: one row per sample, one value per
/// sensor; `None` when cancelled.
fn path_batches(scene: &Scene, opts: &PathOptions, units: Range<u32>) -> Option<Vec<Vec<Rgb>>> {
    let cancel = &opts.run.cancel;
    units
        .into_par_iter()
        .map(|k| {
            if cancel.is_set() {
                return None;
            }
            Some(
                scene
                    .sensors
                    .iter()
                    .enumerate()
                    .map(|(j, s)| {
                        let mut rng =
                            Rng::keyed(&[opts.run.seed, stream::SENSOR, j as u64, k as u64]);
                        path_sample(scene, &opts.tracer, s, &mut rng)
                    })
                    .collect(),
            )
        })
        .collect()
}

/// One path-traced sample of sensor `s` (see the module docs).
fn path_sample(scene: &Scene, tracer: &PathTracer, s: &Sensor, rng: &mut Rng) -> Rgb {
    let (lobe, wo) = match s.kind {
        SensorKind::Radiance {
            position,
            direction,
        } => return tracer.li_from(scene, &Ray::new(position, direction), s.medium, None, rng),
        SensorKind::Irradiance { patch } => {
            let n = patch.normal();
            (SensorLobe::Cosine(n), n)
        }
        SensorKind::Fluence { .. } => (SensorLobe::Sphere, Vec3::Z),
    };
    let u = rng.uniform2();
    let p = s.kind.sample_point(u, rng.uniform());
    let v = Vertex::Sensor {
        p,
        lobe,
        medium: s.medium,
    };
    let mut l = light_sample(scene, &v, wo, false, rng, &mut Probe::new(false));
    let u_lobe = rng.uniform();
    if let Some((wi, weight, pdf)) = v.sample(wo, u_lobe, rng.uniform2()) {
        let (ray, m) = v.spawn(wi, scene);
        l += weight * tracer.li_from(scene, &ray, m, Some(pdf), rng);
    }
    l * lobe.norm()
}

/// The photon integrator's pass `pass` (1-based): one value per sensor; `None` when
/// cancelled.
fn photon_pass(scene: &Scene, opts: &PhotonOptions, pass: u32) -> Result<Option<Vec<Vec<Rgb>>>> {
    let cancel = &opts.run.cancel;
    let sensors = &scene.sensors;
    let mut values = vec![Rgb::BLACK; sensors.len()];
    let radiance = |s: &Sensor| matches!(s.kind, SensorKind::Radiance { .. });
    if sensors.iter().any(radiance) {
        let Some((photons, _)) = trace_pass(scene, &opts.trace_settings(), pass, false, cancel)
        else {
            return Ok(None);
        };
        let maps = PhotonMaps::build(scene, &photons, opts, pass)?;
        drop(photons);
        let Some(maps) = maps else {
            return Ok(None);
        };
        let est = Estimator {
            scene,
            maps: &maps,
            opts,
        };
        let spp = opts.pass_spp as u64;
        let first = (pass - 1) as u64 * spp;
        for (j, s) in sensors.iter().enumerate() {
            let SensorKind::Radiance {
                position,
                direction,
            } = s.kind
            else {
                continue;
            };
            let ray = Ray::new(position, direction);
            let ls: Option<Vec<Rgb>> = (first..first + spp)
                .into_par_iter()
                .map_init(
                    || Scratch::new(false),
                    |scratch, k| {
                        if cancel.is_set() {
                            return None;
                        }
                        let mut rng = Rng::keyed(&[opts.run.seed, stream::SENSOR, j as u64, k]);
                        Some(est.li_from(&ray, s.medium, &mut rng, scratch))
                    },
                )
                .collect();
            let Some(ls) = ls else {
                return Ok(None);
            };
            values[j] = ls.into_iter().sum::<Rgb>() * (1.0 / spp as f32);
        }
    }
    if sensors.iter().any(|s| !radiance(s)) {
        let paths = LightPaths {
            count: opts.photons,
            seed: opts.run.seed,
            max_depth: opts.max_depth,
        };
        let Some(parts) = trace_chunks(scene, &paths, pass, false, cancel, || Meters {
            scene,
            sums: vec![[0.0; 3]; sensors.len()],
        }) else {
            return Ok(None);
        };
        let mut sums = vec![[0.0f64; 3]; sensors.len()];
        for (m, _) in parts {
            for (a, b) in sums.iter_mut().zip(&m.sums) {
                for c in 0..3 {
                    a[c] += b[c];
                }
            }
        }
        for (j, s) in sensors.iter().enumerate() {
            if !radiance(s) {
                let k = 1.0 / s.kind.measure() as f64;
                let v = sums[j];
                values[j] = Rgb::new((v[0] * k) as f32, (v[1] * k) as f32, (v[2] * k) as f32);
            }
        }
    }
    Ok(Some(vec![values]))
}

/// The photon tallies of the irradiance and fluence sensors along the light paths'
/// flights (see the module docs).
struct Meters<'a> {
    scene: &'a Scene,
    sums: Vec<[f64; 3]>,
}

impl Meters<'_> {
    fn add(&mut self, j: usize, v: Rgb) {
        for c in 0..3 {
            self.sums[j][c] += v[c] as f64;
        }
    }
}

/// A flight's medium part: the transmittance along it from its start.
struct Flight<'a> {
    ray: Ray,
    /// The medium and the part of the flight inside it, `[t0, t1]`.
    seg: Option<(&'a crate::medium::Medium, f32, f32)>,
}

impl Flight<'_> {
    /// `T(0, t)`.
    fn tr(&self, t: f32, rng: &mut Rng) -> Rgb {
        let Some((med, t0, t1)) = self.seg else {
            return Rgb::WHITE;
        };
        let len = t.clamp(t0, t1) - t0;
        if len <= 0.0 {
            return Rgb::WHITE;
        }
        med.transmittance(&Ray::new(self.ray.at(t0), self.ray.d), len, rng)
    }

    /// An unbiased estimate of `int_a^b T(0, t) dt`: exact where the medium is
    /// homogeneous, else one uniform point of `[a, b]`.
    fn tr_integral(&self, a: f32, b: f32, rng: &mut Rng) -> Rgb {
        let Some((med, t0, t1)) = self.seg else {
            return Rgb::splat(b - a);
        };
        if med.density().is_some() {
            let t = a + (b - a) * rng.uniform();
            return self.tr(t, rng) * (b - a);
        }
        // homogeneous: 1 before t0, exp(-sigma_t (t - t0)) on [t0, t1], T(t1) after
        let st = med.sigma_t(self.ray.o);
        let before = (b.min(t0) - a).max(0.0);
        let (ia, ib) = (a.max(t0), b.min(t1));
        let inside = if ib > ia {
            let (ta, tb) = (beer_lambert(st, ia - t0), beer_lambert(st, ib - t0));
            let f = |s: f32, ta: f32, tb: f32| if s == 0.0 { ib - ia } else { (ta - tb) / s };
            Rgb::new(
                f(st.r, ta.r, tb.r),
                f(st.g, ta.g, tb.g),
                f(st.b, ta.b, tb.b),
            )
        } else {
            Rgb::BLACK
        };
        let after = (b - a.max(t1)).max(0.0);
        Rgb::splat(before) + inside + beer_lambert(st, t1 - t0) * after
    }
}

impl LightVisitor for Meters<'_> {
    fn flight(&mut self, ray: &Ray, t_hit: f32, medium: Option<u32>, beta: Rgb, rng: &mut Rng) {
        let scene = self.scene;
        let flight = Flight {
            ray: *ray,
            seg: medium.and_then(|m| {
                let (t0, t1) = scene.medium_segment(m, ray, t_hit)?;
                Some((&scene.media[m as usize], t0, t1))
            }),
        };
        for j in 0..scene.sensors.len() {
            match scene.sensors[j].kind {
                SensorKind::Radiance { .. } => {}
                SensorKind::Irradiance { patch } => {
                    // arriving at the front: travelling against the normal
                    let cos = ray.d.dot(patch.normal());
                    if cos.is_nan() || cos >= 0.0 {
                        continue;
                    }
                    let Some(t) = patch.crossing(ray.o, ray.d, t_hit) else {
                        continue;
                    };
                    let tr = flight.tr(t, rng);
                    self.add(j, beta * tr);
                }
                SensorKind::Fluence { center, radius } => {
                    let oc = center - ray.o;
                    let tc = oc.dot(ray.d);
                    let h2 = oc.length_squared() - tc * tc;
                    let r2 = radius * radius;
                    if h2.is_nan() || h2 >= r2 {
                        continue;
                    }
                    let half = (r2 - h2).sqrt();
                    let (a, b) = ((tc - half).max(0.0), (tc + half).min(t_hit));
                    if b.is_nan() || a.is_nan() || b <= a {
                        continue;
                    }
                    let track = flight.tr_integral(a, b, rng);
                    self.add(j, beta * track);
                }
            }
        }
    }
}
