//! The unbiased path tracer: the reference the photon integrators are checked against.
//!
//! At every non-specular surface it samples one light (chosen in proportion to power)
//! for next-event estimation, with a shadow ray that passes through null (medium
//! boundary) surfaces, then samples the BSDF to continue. Area lights are reached both
//! ways and combined by multiple importance sampling with the power heuristic; delta
//! lights only by light sampling, specular surfaces only by BSDF sampling. After
//! `rr_depth` scattering events the path survives with probability
//! `min(1, max_channel(beta) * eta_scale)` (Russian roulette; `eta_scale` undoes the
//! `1 / eta^2` radiance scaling of refractions so glass does not kill paths). Null
//! surfaces do not count as scattering events (at most [`MAX_NULL_CROSSINGS`] per path
//! segment chain, a guard against degenerate geometry).
//!
//! | option | meaning | default |
//! |---|---|---|
//! | `max_depth` | largest number of scattering events on a path (0: emitters seen directly only) | 64 (scene `render.max_depth`) |
//! | `rr_depth` | scattering events before Russian roulette starts | 3 |

use crate::geometry::{SHADOW_EPSILON, SurfaceHit};
use crate::material::{Material, TransportMode};
use crate::math::{Ray, Vec3};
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
        // state of the last scattering event, for MIS on emitters hit afterwards
        let mut specular = true;
        let mut prev_pdf = 0.0f32;
        let mut prev_p = ray.o;
        let mut eta_scale = 1.0f32;
        let mut depth = 0u32;
        let mut nulls = 0u32;
        while let Some(hit) = scene.intersect(&ray, f32::INFINITY) {
            let wo = -ray.d.normalize();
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
                nulls += 1;
                if nulls > MAX_NULL_CROSSINGS {
                    break;
                }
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
                l += beta * self.sample_light(scene, &hit, wo, mat, rng);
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
            ray = hit.spawn(bs.wi);
            // Russian roulette
            let rr = beta.max_channel() * eta_scale;
            if depth >= self.rr_depth && rr < 1.0 {
                let q = (1.0 - rr).max(0.0);
                if rng.uniform() < q {
                    break;
                }
                beta /= 1.0 - q;
            }
        }
        l
    }

    /// One light sample at a non-specular surface, MIS-weighted for area lights.
    fn sample_light(
        &self,
        scene: &Scene,
        hit: &SurfaceHit,
        wo: Vec3,
        mat: &Material,
        rng: &mut Rng,
    ) -> Rgb {
        let u_light = rng.uniform();
        let u = rng.uniform2();
        let Some((li, pmf)) = scene.light_sampler.sample(u_light) else {
            return Rgb::BLACK;
        };
        let light = &scene.lights[li];
        let Some(ls) = light.sample_li(scene.geometry.shapes(), hit.p, u) else {
            return Rgb::BLACK;
        };
        if ls.li.is_black() || ls.pdf.is_nan() || ls.pdf <= 0.0 {
            return Rgb::BLACK;
        }
        let f = mat.eval(wo, ls.wi, hit, TransportMode::Radiance) * ls.wi.dot(hit.ns).abs();
        if f.is_black() {
            return Rgb::BLACK;
        }
        let tr = transmittance(scene, hit, ls.p);
        if tr.is_black() {
            return Rgb::BLACK;
        }
        let pdf_light = pmf * ls.pdf;
        let w = if ls.is_delta {
            1.0
        } else {
            power_heuristic(pdf_light, mat.pdf(wo, ls.wi, hit))
        };
        f * ls.li * tr * (w / pdf_light)
    }
}

/// Visibility (and, with media, transmittance) from a surface point to `target`:
/// the shadow ray passes through null surfaces and is blocked by any other.
pub fn transmittance(scene: &Scene, from: &SurfaceHit, target: Vec3) -> Rgb {
    let t_max = 1.0 - SHADOW_EPSILON;
    let mut ray = from.spawn_to(target);
    if !scene.has_null_surfaces {
        return if scene.geometry.occluded(&ray, t_max) {
            Rgb::BLACK
        } else {
            Rgb::WHITE
        };
    }
    for _ in 0..MAX_NULL_CROSSINGS {
        match scene.intersect(&ray, t_max) {
            None => return Rgb::WHITE,
            Some(h) => {
                if !scene.material(&h).is_null() {
                    return Rgb::BLACK;
                }
                ray = h.spawn_to(target);
            }
        }
    }
    Rgb::BLACK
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
