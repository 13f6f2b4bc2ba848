//! The unbiased volumetric path tracer: the reference the photon integrators are
//! checked against.
//!
//! The path carries the medium it travels in (the camera's, then changed at every
//! surface with media on its sides, by the side the path leaves to). In a medium,
//! free-flight sampling (analytic for homogeneous media, delta tracking for grids)
//! either scatters (a real event: light sampling with the phase function, then phase
//! sampling), absorbs (the path ends) or reaches the surface with its weight. The global
//! medium ends at the scene's box (`Scene::world_bounds`). Emissive media add their
//! emission along every segment (`Medium::sample_interaction_emitting`: the closed form in
//! homogeneous media, `beta sigma_a Le / m` at every tentative collision in grids); there
//! is no next-event estimation towards them.
//!
//! At every non-specular surface and real medium event it samples one light (chosen by
//! the scene's [`crate::light::LightSelector`]: by power, or by its importance at the
//! vertex) for next-event estimation, with a shadow ray that passes
//! through null (medium boundary) surfaces and is weighted by the media's transmittance
//! (exact in homogeneous media, ratio tracking in grids), then samples the BSDF or the
//! phase function to continue. Area lights and the environment (seen by rays that leave
//! the scene) are reached both ways and combined by
//! multiple importance sampling with the power heuristic; delta lights only by light
//! sampling, specular surfaces only by BSDF sampling. After `rr_depth` scattering events
//! the path survives with probability `min(1, max_channel(beta) * eta_scale)` (Russian
//! roulette; `eta_scale` undoes the `1 / eta^2` radiance scaling of refractions so glass
//! does not kill paths). Null surfaces are not scattering events (at most
//! [`MAX_NULL_CROSSINGS`] in a row, a guard against degenerate geometry).
//!
//! Cost per sample: one BVH query per segment and one shadow ray per scattering event
//! (more through null surfaces), plus the media's tracking cost; no allocation.
//!
//! | option | meaning | default |
//! |---|---|---|
//! | `max_depth` | largest number of scattering events on a path (0: emitters seen directly only) | 64 (scene `render.max_depth`) |
//! | `rr_depth` | scattering events before Russian roulette starts | 3 |

use crate::error::Result;
use crate::film::Film;
use crate::integrator::direct::{Vertex, light_sample};
use crate::integrator::progressive::{
    CameraWalk, PassSink, PassSize, ProgressiveOptions, SurfaceStep, camera_tiles, resolution,
    run_passes, with_threads,
};
use crate::light::LightContext;
use crate::math::{Ray, Vec3};
use crate::medium::MediumEvent;
use crate::profile::Probe;
use crate::sampling::{Rng, power_heuristic};
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// The null-crossing rule, beside the scene (re-exported).
pub use crate::scene::MAX_NULL_CROSSINGS;

/// Path tracer options.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PathTracer {
    /// Largest number of scattering events.
    pub max_depth: u32,
    /// Scattering events before Russian roulette.
    pub rr_depth: u32,
}

impl PathTracer {
    /// A path tracer with `max_depth` and the default `rr_depth` (3).
    pub fn new(max_depth: u32) -> Self {
        Self {
            max_depth,
            rr_depth: 3,
        }
    }

    /// Radiance along the camera ray `ray` (unit direction), one sample.
    pub fn li(&self, scene: &Scene, ray: &Ray, rng: &mut Rng) -> Rgb {
        self.li_from(scene, ray, scene.camera.medium, None, rng)
    }

    /// Radiance arriving at `ray.o` from direction `ray.d` (unit) for a path that
    /// starts in `medium`, one sample. `sampled`: `Some(pdf)` when `ray.d` was sampled
    /// with solid-angle density `pdf` at a non-specular vertex at `ray.o` that did its
    /// own light sampling (a sensor's virtual vertex): emitters the ray reaches are then
    /// weighted by MIS against that, as after any scattering event; `None` for a camera
    /// or radiance-meter ray (emitters count fully).
    pub fn li_from(
        &self,
        scene: &Scene,
        ray: &Ray,
        medium: Option<u32>,
        sampled: Option<f32>,
        rng: &mut Rng,
    ) -> Rgb {
        let mut l = Rgb::BLACK;
        let mut walk = CameraWalk::new(*ray, medium);
        // state of the last scattering event, for MIS on emitters hit afterwards
        let mut specular = sampled.is_none();
        let mut prev_pdf = sampled.unwrap_or(0.0);
        // where the last vertex chose its light (MIS weights use the same pmf)
        let mut prev_ctx = LightContext::point(ray.o);
        let mut eta_scale = 1.0f32;
        let mut probe = Probe::new(false);
        loop {
            let ray = walk.ray;
            let hit = scene.intersect(&ray, f32::INFINITY);
            // the medium up to the surface (or the end of the global medium)
            if let Some(m) = walk.medium {
                let t_end = scene.medium_end(m, &ray, hit.map_or(f32::INFINITY, |h| h.t));
                let (event, emitted) =
                    scene.media[m as usize].sample_interaction_emitting(&ray, t_end, rng);
                l += walk.beta * emitted;
                match event {
                    MediumEvent::Scatter { p, weight, .. } => {
                        walk.beta *= weight;
                        if walk.depth >= self.max_depth || walk.beta.is_black() {
                            break;
                        }
                        walk.depth += 1;
                        let wo = -ray.d;
                        let phase = scene.media[m as usize].phase();
                        let v = Vertex::Medium {
                            p,
                            phase,
                            medium: m,
                        };
                        l += walk.beta * light_sample(scene, &v, wo, false, rng, &mut probe);
                        let Some(ps) = phase.sample(wo, rng.uniform2()) else {
                            break;
                        };
                        walk.beta *= ps.value / ps.pdf;
                        specular = false;
                        prev_pdf = ps.pdf;
                        prev_ctx = v.light_context();
                        walk.ray = Ray::new(p, ps.wi);
                        walk.nulls = 0;
                        if !self.survives(&mut walk.beta, eta_scale, walk.depth, rng) {
                            break;
                        }
                        continue;
                    }
                    MediumEvent::Absorb { .. } => break,
                    MediumEvent::Escape { weight } => {
                        walk.beta *= weight;
                        if walk.beta.is_black() {
                            break;
                        }
                    }
                }
            }
            let Some(hit) = hit else {
                // the environment, MIS-weighted against light sampling like area lights
                if let Some((li, env)) = scene.environment() {
                    let le = env.le(ray.d);
                    if specular {
                        l += walk.beta * le;
                    } else if !le.is_black() {
                        let pdf_l = scene.light_selector.pmf(&prev_ctx, li) * env.pdf(ray.d);
                        l += walk.beta * le * power_heuristic(prev_pdf, pdf_l);
                    }
                }
                break;
            };
            let wo = -ray.d;
            // emission of an area light, MIS-weighted against light sampling
            if let Some((li, light)) = scene.area_light(&hit) {
                let le = light.radiance(hit.ng, wo);
                if !le.is_black() {
                    if specular {
                        l += walk.beta * le;
                    } else {
                        let pdf_l = scene.light_selector.pmf(&prev_ctx, li)
                            * light.pdf_li(scene.geometry.shapes(), prev_ctx.p, hit.p, hit.ng);
                        l += walk.beta * le * power_heuristic(prev_pdf, pdf_l);
                    }
                }
            }
            let mat = scene.material(&hit);
            let medium = walk.medium;
            match walk.at_surface(scene, &hit, mat, self.max_depth) {
                SurfaceStep::Crossed => continue,
                SurfaceStep::End => break,
                SurfaceStep::Scatter => {}
            }
            // next-event estimation
            if !mat.is_specular() {
                let v = Vertex::Surface {
                    hit: &hit,
                    mat,
                    medium,
                };
                l += walk.beta * light_sample(scene, &v, wo, false, rng, &mut probe);
            }
            // continue the path by sampling the BSDF
            let Some(bs) = walk.sample_bsdf(scene, &hit, mat, rng) else {
                break;
            };
            specular = bs.is_specular;
            prev_pdf = bs.pdf;
            prev_ctx = LightContext::surface(&hit);
            if bs.is_transmission {
                eta_scale *= bs.eta * bs.eta;
            }
            if !self.survives(&mut walk.beta, eta_scale, walk.depth, rng) {
                break;
            }
        }
        l
    }

    /// Russian roulette after `rr_depth` events: survive with probability
    /// `min(1, max_channel(beta) eta_scale)`, dividing `beta` by it.
    #[inline]
    fn survives(&self, beta: &mut Rgb, eta_scale: f32, depth: u32, rng: &mut Rng) -> bool {
        let rr = beta.max_channel() * eta_scale;
        if depth >= self.rr_depth && rr < 1.0 {
            let q = (1.0 - rr).max(0.0);
            if rng.uniform() < q {
                return false;
            }
            *beta /= 1.0 - q;
        }
        true
    }
}

/// Options of a path-traced render: the schedule (samples per pixel as units) and the
/// tracer.
#[derive(Clone, Debug)]
pub struct PathOptions {
    /// Samples per pixel as the schedule's units (`run.passes` is the spp; a
    /// `run.range` renders samples `A..B` only), seed, threads, time, cancel.
    pub run: ProgressiveOptions,
    /// The estimator.
    pub tracer: PathTracer,
}

impl PathOptions {
    /// `spp` samples per pixel with the scene's `max_depth`.
    pub fn new(scene: &Scene, spp: u32) -> Self {
        Self {
            run: ProgressiveOptions::new(spp),
            tracer: PathTracer::new(scene.settings.max_depth),
        }
    }

    /// Every setting that changes the image, as `(name, canonical value)` sorted by
    /// name (the samples are the schedule, recorded apart).
    pub fn settings(&self, scene: &Scene) -> Vec<(String, String)> {
        vec![
            ("max_depth".to_string(), self.tracer.max_depth.to_string()),
            ("resolution".into(), resolution(scene)),
            ("rr_depth".into(), self.tracer.rr_depth.to_string()),
        ]
    }
}

/// What a path-traced pass reports to the sink: its samples.
#[derive(Clone, Debug)]
pub struct PathPass {
    /// The samples of the pass.
    pub samples: std::ops::Range<u32>,
}

/// What a path-traced render did.
#[derive(Clone, Debug, Default)]
pub struct PathStats {
    /// Samples per pixel in the film.
    pub spp: u64,
    /// Passes.
    pub passes: u32,
    /// Wall-clock time.
    pub elapsed: std::time::Duration,
    /// Samples dropped for a non-finite value.
    pub rejected: u64,
    /// True when the cancel flag stopped the render early.
    pub cancelled: bool,
    /// The samples the film holds.
    pub held: Vec<std::ops::Range<u32>>,
}

/// Renders `scene` with the path tracer through [`run_passes`]: the samples of
/// `opts.run` not already in `film` (`held`; a fresh film and no ranges for a new
/// render), in passes of about [`crate::integrator::progressive::PASS_SECONDS`]. Sample
/// `s` of pixel `p` takes its position in the pixel from
/// [`crate::sampling::pixel_point`] and all its other numbers from
/// `Rng::keyed(&[seed, stream::CAMERA, p, s])`, and every pixel adds its samples in
/// order, so the image is the same, bit for
/// bit, for any thread count and any grouping of samples into passes. Samples whose
/// radiance is not finite are dropped (counted in [`PathStats::rejected`]).
///
/// # Errors
/// Invalid options, a thread pool that cannot be created, or the sink's error.
pub fn render(
    scene: &Scene,
    opts: &PathOptions,
    sink: &mut (dyn PassSink<PathPass> + Send),
) -> Result<(Film, PathStats)> {
    render_resumed(scene, opts, None, sink)
}

/// [`render`] continuing from `start`: a film and the samples it holds (a checkpoint).
///
/// # Errors
/// As [`render`].
pub fn render_resumed(
    scene: &Scene,
    opts: &PathOptions,
    film: Option<(Film, Vec<std::ops::Range<u32>>)>,
    sink: &mut (dyn PassSink<PathPass> + Send),
) -> Result<(Film, PathStats)> {
    opts.run.validate()?;
    with_threads(opts.run.threads, || {
        let cam = &scene.camera;
        let (mut film, held) =
            film.unwrap_or_else(|| (Film::new(cam.width, cam.height), Vec::new()));
        let mut rejected = 0u64;
        let run = run_passes(
            &opts.run,
            PassSize::Timed,
            &mut film,
            held,
            sink,
            &mut |film, input| {
                let samples = input.units.start as u64..input.units.end as u64;
                let Some(tiles) = camera_tiles(
                    scene,
                    film,
                    opts.run.seed,
                    samples,
                    true,
                    &opts.run.cancel,
                    || (),
                    |_, ray, rng, _, _| opts.tracer.li(scene, ray, rng),
                    |_| {},
                    |_| {},
                ) else {
                    return Ok(None);
                };
                for t in &tiles {
                    film.set_tile_sums(&t.tile, &t.sums);
                    rejected += t.bad;
                }
                film.add_samples(input.units.len() as u64);
                Ok(Some(PathPass {
                    samples: input.units,
                }))
            },
        )?;
        let stats = PathStats {
            spp: film.samples(),
            passes: run.passes,
            elapsed: run.elapsed,
            rejected,
            cancelled: run.cancelled,
            held: run.held,
        };
        Ok((film, stats))
    })
}

/// Transmittance from `origin` (already offset off any surface) to `target`, starting
/// in `medium`: the shadow ray passes through null surfaces (changing medium at their
/// boundaries), is blocked by any other surface, and is attenuated in media (exactly in
/// homogeneous media, by ratio tracking in grids).
pub fn transmittance(
    scene: &Scene,
    origin: Vec3,
    target: Vec3,
    medium: Option<u32>,
    rng: &mut Rng,
) -> Rgb {
    crate::integrator::direct::shadow_transmittance(
        scene,
        origin,
        target,
        medium,
        rng,
        &mut crate::profile::Probe::new(false),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// The glass sphere must be invisible inside a uniformly emitting closed box with
    /// black walls: every path ends on a wall with radiance `Le`, and the `1 / eta^2`
    /// of entering cancels the `eta^2` of leaving. With Russian roulette off (beta and
    /// eta_scale stay 1) every sample is exactly `Le` up to rounding.
    #[test]
    fn glass_sphere_is_invisible_in_a_uniform_emitter() {
        let json = r#"{
            "camera": {"position": [0, 0, 0.9], "look_at": [0, 0, 0], "fov": 60, "resolution": [16, 16]},
            "shapes": [
              {"type": "box", "min": [-1, -1, -1], "max": [1, 1, 1],
               "emission": 0.7, "two_sided": true},
              {"type": "sphere", "radius": 0.5, "material": {"type": "dielectric", "ior": 1.5}}
            ]
        }"#;
        let scene = Scene::from_json(json, Path::new("glass.json")).unwrap();
        let pt = PathTracer::new(64);
        let mut rng = Rng::keyed(&[1]);
        for i in 0..2000 {
            let x = (i % 16) as f32 + 0.5;
            let y = (i / 16 % 16) as f32 + 0.5;
            let ray = scene.camera.generate_ray(x, y);
            let l = pt.li(&scene, &ray, &mut rng);
            // a path that exceeds max_depth (rare total internal reflection chains) is 0
            assert!(
                l == Rgb::BLACK || (l - Rgb::splat(0.7)).max_channel().abs() < 1e-4,
                "{l:?}"
            );
        }
    }
}
