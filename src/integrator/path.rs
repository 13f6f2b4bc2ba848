//! The unbiased volumetric path tracer: the reference the photon integrators are
//! checked against.
//!
//! The path carries the medium it travels in (the camera's, then changed at every
//! surface with media on its sides, by the side the path leaves to). In a medium,
//! free-flight sampling (analytic for homogeneous media, delta tracking for grids)
//! either scatters (a real event: light sampling with the phase function, then phase
//! sampling), absorbs (the path ends) or reaches the surface with its weight. The global
//! medium ends at the scene's box (`Scene::world_bounds`).
//!
//! At every non-specular surface and real medium event it samples one light (chosen in
//! proportion to power) for next-event estimation, with a shadow ray that passes
//! through null (medium boundary) surfaces and is weighted by the media's transmittance
//! (exact in homogeneous media, ratio tracking in grids), then samples the BSDF or the
//! phase function to continue. Area lights are reached both ways and combined by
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

use crate::geometry::{SurfaceHit, offset_ray_origin};
use crate::material::{Material, TransportMode};
use crate::math::{Ray, Vec3};
use crate::medium::{MediumEvent, Phase};
use crate::sampling::{Rng, power_heuristic};
use crate::scene::Scene;
use crate::spectrum::Rgb;

/// Most null surfaces crossed in a row before a path (or shadow ray) gives up.
pub const MAX_NULL_CROSSINGS: u32 = 256;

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
        let mut l = Rgb::BLACK;
        let mut beta = Rgb::WHITE;
        let mut ray = *ray;
        let mut medium = scene.camera.medium;
        // state of the last scattering event, for MIS on emitters hit afterwards
        let mut specular = true;
        let mut prev_pdf = 0.0f32;
        let mut prev_p = ray.o;
        let mut eta_scale = 1.0f32;
        let mut depth = 0u32;
        let mut nulls = 0u32;
        loop {
            let hit = scene.intersect(&ray, f32::INFINITY);
            // the medium up to the surface (or the end of the global medium)
            if let Some(m) = medium {
                let t_end = scene.medium_end(m, &ray, hit.map_or(f32::INFINITY, |h| h.t));
                match scene.media[m as usize].sample_interaction(&ray, t_end, rng) {
                    MediumEvent::Scatter { p, weight, .. } => {
                        beta *= weight;
                        if depth >= self.max_depth || beta.is_black() {
                            break;
                        }
                        depth += 1;
                        let wo = -ray.d;
                        let phase = scene.media[m as usize].phase();
                        let v = Vertex::Medium { p, phase };
                        l += beta * self.sample_light(scene, &v, wo, medium, rng);
                        let Some(ps) = phase.sample(wo, rng.uniform2()) else {
                            break;
                        };
                        beta *= ps.value / ps.pdf;
                        specular = false;
                        prev_pdf = ps.pdf;
                        prev_p = p;
                        ray = Ray::new(p, ps.wi);
                        nulls = 0;
                        if !self.survives(&mut beta, eta_scale, depth, rng) {
                            break;
                        }
                        continue;
                    }
                    MediumEvent::Absorb { .. } => break,
                    MediumEvent::Escape { weight } => {
                        beta *= weight;
                        if beta.is_black() {
                            break;
                        }
                    }
                }
            }
            let Some(hit) = hit else {
                break;
            };
            let wo = -ray.d;
            // emission of an area light, MIS-weighted against light sampling
            if let Some((li, light)) = scene.area_light(&hit) {
                let le = light.radiance(hit.ng, wo);
                if !le.is_black() {
                    if specular {
                        l += beta * le;
                    } else {
                        let pdf_l = scene.light_sampler.pmf(li)
                            * light.pdf_li(scene.geometry.shapes(), prev_p, hit.p, hit.ng);
                        l += beta * le * power_heuristic(prev_pdf, pdf_l);
                    }
                }
            }
            let mat = scene.material(&hit);
            if mat.is_null() {
                // a medium boundary: pass through, not a scattering event
                nulls += 1;
                if nulls > MAX_NULL_CROSSINGS {
                    break;
                }
                medium = scene.medium_after(&hit, ray.d, medium);
                ray = hit.spawn(ray.d);
                continue;
            }
            nulls = 0;
            if depth >= self.max_depth {
                break;
            }
            depth += 1;
            // next-event estimation
            if !mat.is_specular() {
                let v = Vertex::Surface { hit: &hit, mat };
                l += beta * self.sample_light(scene, &v, wo, medium, rng);
            }
            // continue the path by sampling the BSDF
            let u_lobe = rng.uniform();
            let u = rng.uniform2();
            let Some(bs) = mat.sample(wo, &hit, u_lobe, u, TransportMode::Radiance) else {
                break;
            };
            beta *= bs.f * (bs.wi.dot(hit.ns).abs() / bs.pdf);
            specular = bs.is_specular;
            prev_pdf = bs.pdf;
            prev_p = hit.p;
            if bs.is_transmission {
                eta_scale *= bs.eta * bs.eta;
            }
            if beta.is_black() || !beta.is_finite() {
                break;
            }
            medium = scene.medium_after(&hit, bs.wi, medium);
            ray = hit.spawn(bs.wi);
            if !self.survives(&mut beta, eta_scale, depth, rng) {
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

    /// One light sample at a scattering vertex (non-specular surface or medium point),
    /// MIS-weighted for area lights; `medium` is the medium on the incoming side.
    fn sample_light(
        &self,
        scene: &Scene,
        v: &Vertex,
        wo: Vec3,
        medium: Option<u32>,
        rng: &mut Rng,
    ) -> Rgb {
        let u_light = rng.uniform();
        let u = rng.uniform2();
        let Some((li, pmf)) = scene.light_sampler.sample(u_light) else {
            return Rgb::BLACK;
        };
        let light = &scene.lights[li];
        let p = v.position();
        let Some(ls) = light.sample_li(scene.geometry.shapes(), p, u) else {
            return Rgb::BLACK;
        };
        if ls.li.is_black() || ls.pdf.is_nan() || ls.pdf <= 0.0 {
            return Rgb::BLACK;
        }
        let (f, scatter_pdf) = v.eval(wo, ls.wi);
        if f.is_black() {
            return Rgb::BLACK;
        }
        let (origin, shadow_medium) = match v {
            Vertex::Surface { hit, .. } => (
                offset_ray_origin(hit.p, hit.err, hit.ng, ls.p - hit.p),
                scene.medium_after(hit, ls.wi, medium),
            ),
            Vertex::Medium { p, .. } => (*p, medium),
        };
        let tr = transmittance(scene, origin, ls.p, shadow_medium, rng);
        if tr.is_black() {
            return Rgb::BLACK;
        }
        let pdf_light = pmf * ls.pdf;
        let w = if ls.is_delta {
            1.0
        } else {
            power_heuristic(pdf_light, scatter_pdf)
        };
        f * ls.li * tr * (w / pdf_light)
    }
}

/// A scattering vertex for next-event estimation.
enum Vertex<'a> {
    /// A non-specular surface point.
    Surface {
        hit: &'a SurfaceHit,
        mat: &'a Material,
    },
    /// A real scattering event in a medium.
    Medium { p: Vec3, phase: Phase },
}

impl Vertex<'_> {
    #[inline]
    fn position(&self) -> Vec3 {
        match self {
            Vertex::Surface { hit, .. } => hit.p,
            Vertex::Medium { p, .. } => *p,
        }
    }

    /// The scattering function times the cosine (surfaces) and its sampling pdf.
    #[inline]
    fn eval(&self, wo: Vec3, wi: Vec3) -> (Rgb, f32) {
        match self {
            Vertex::Surface { hit, mat } => (
                mat.eval(wo, wi, hit, TransportMode::Radiance) * wi.dot(hit.ns).abs(),
                mat.pdf(wo, wi, hit),
            ),
            Vertex::Medium { phase, .. } => {
                let p = phase.eval(wo, wi);
                (Rgb::splat(p), phase.pdf(wo, wi))
            }
        }
    }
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
