//! Direct lighting at a scattering vertex (a diffuse surface point or a point in a
//! medium), shared by the photon integrators: next-event estimation with one light
//! chosen by the scene's [`crate::light::LightSelector`] (by power, or by its importance
//! at the vertex) and a shadow ray through null surfaces weighted by the media's
//! transmittance, and for area lights and the environment one BSDF- or phase-sampled
//! ray that finds an emitter (or leaves the scene); the two combined by the power heuristic, as the path tracer does. The
//! intersections are timed as geometry intersection.

use crate::geometry::{SHADOW_EPSILON, SurfaceHit, offset_ray_origin};
use crate::light::{Light, LightContext};
use crate::material::{Material, TransportMode};
use crate::math::{Frame, Ray, Vec2, Vec3};
use crate::medium::Phase;
use crate::profile::{Probe, Stage};
use crate::sampling::{
    Rng, UNIFORM_SPHERE_PDF, cosine_hemisphere, power_heuristic, uniform_sphere,
};
use crate::scene::{MAX_NULL_CROSSINGS, Scene};
use crate::spectrum::Rgb;

/// Direct light at a scattering vertex: one light chosen by the scene's selector and
/// sampled,
/// with a shadow ray; for area lights also one BSDF (or phase) sampled direction
/// that finds an emitter through null surfaces; the two combined by the power
/// heuristic (as the path tracer does). `skip_positional` leaves point and spot
/// lights out (the photon single-scatter estimate counts them by equiangular sampling).
pub(crate) fn direct_light(
    scene: &Scene,
    v: &Vertex,
    wo: Vec3,
    skip_positional: bool,
    rng: &mut Rng,
    probe: &mut Probe,
) -> Rgb {
    let l = light_sample(scene, v, wo, skip_positional, rng, probe);
    // BSDF / phase sampling towards area lights and the environment
    if !scene
        .lights
        .iter()
        .any(|x| matches!(x, Light::Area { .. } | Light::Environment(_)))
    {
        return l;
    }
    let u_lobe = rng.uniform();
    let u = rng.uniform2();
    let Some((wi, weight, pdf_s)) = v.sample(wo, u_lobe, u) else {
        return l;
    };
    let (ray, m) = v.spawn(wi, scene);
    let ctx = v.light_context().skipping_positional(skip_positional);
    l + weight * emission_mis(scene, ray, m, &ctx, pdf_s, rng, probe)
}

/// The light-sampling half of [`direct_light`]: one light chosen by the scene's
/// selector at the vertex ([`Vertex::light_context`]) and sampled
/// (one number for the choice, two for the point on it), with a shadow ray,
/// MIS-weighted by the power heuristic against `v`'s own sampling pdf for area lights.
/// The one next-event estimator: the path tracer calls it at every scattering vertex
/// and finds emitters by its own continuation (the other half of the MIS), the photon
/// integrators through [`direct_light`].
pub(crate) fn light_sample(
    scene: &Scene,
    v: &Vertex,
    wo: Vec3,
    skip_positional: bool,
    rng: &mut Rng,
    probe: &mut Probe,
) -> Rgb {
    let shapes = scene.geometry.shapes();
    let p = v.position();
    let mut l = Rgb::BLACK;
    // light sampling
    let u_light = rng.uniform();
    let u = rng.uniform2();
    let ctx = v.light_context().skipping_positional(skip_positional);
    if let Some((li, pmf)) = scene.light_selector.sample(&ctx, u_light) {
        let light = &scene.lights[li];
        let positional = matches!(light, Light::Point { .. } | Light::Spot { .. });
        if !(skip_positional && positional)
            && let Some(ls) = light.sample_li(shapes, p, u)
            && !ls.li.is_black()
            && ls.pdf > 0.0
        {
            let (f, pdf_s) = v.eval(wo, ls.wi);
            if !f.is_black() {
                let (origin, m) = v.toward(ls.p, ls.wi, scene);
                let tr = shadow_transmittance(scene, origin, ls.p, m, rng, probe);
                if !tr.is_black() {
                    let pdf_l = pmf * ls.pdf;
                    let w = if ls.is_delta {
                        1.0
                    } else {
                        power_heuristic(pdf_l, pdf_s)
                    };
                    l += f * ls.li * tr * (w / pdf_l);
                }
            }
        }
    }
    l
}

/// Emission reached from `p` along `ray` (through null surfaces, attenuated by the
/// media's transmittance), each emitter weighted by the power heuristic against
/// light sampling (`pdf_s`: the solid-angle pdf that sampled the direction; `ctx`: the
/// vertex the ray left, whose light choice the MIS weight uses).
fn emission_mis(
    scene: &Scene,
    mut ray: Ray,
    mut medium: Option<u32>,
    ctx: &LightContext,
    pdf_s: f32,
    rng: &mut Rng,
    probe: &mut Probe,
) -> Rgb {
    let mut tr = Rgb::WHITE;
    let mut l = Rgb::BLACK;
    for _ in 0..MAX_NULL_CROSSINGS {
        let hit = scene.intersect_timed(&ray, probe);
        if let Some(m) = medium {
            let end = scene.medium_end(m, &ray, hit.map_or(f32::INFINITY, |h| h.t));
            if end > 0.0 {
                tr *= scene.media[m as usize].transmittance(&ray, end, rng);
            }
            if tr.is_black() {
                return l;
            }
        }
        let Some(hit) = hit else {
            // the ray leaves the scene: the environment
            if let Some((li, env)) = scene.environment() {
                let le = env.le(ray.d);
                if !le.is_black() {
                    let pdf_l = scene.light_selector.pmf(ctx, li) * env.pdf(ray.d);
                    l += tr * le * power_heuristic(pdf_s, pdf_l);
                }
            }
            return l;
        };
        if let Some((li, light)) = scene.area_light(&hit) {
            let le = light.radiance(hit.ng, -ray.d);
            if !le.is_black() {
                let pdf_l = scene.light_selector.pmf(ctx, li)
                    * light.pdf_li(scene.geometry.shapes(), ctx.p, hit.p, hit.ng);
                l += tr * le * power_heuristic(pdf_s, pdf_l);
            }
        }
        if !scene.material(&hit).is_null() {
            return l;
        }
        medium = scene.medium_after(&hit, ray.d, medium);
        ray = hit.spawn(ray.d);
    }
    l
}

/// A scattering vertex for direct lighting.
pub(crate) enum Vertex<'a> {
    /// A diffuse surface point; `medium` is the medium on the incoming side.
    Surface {
        hit: &'a SurfaceHit,
        mat: &'a Material,
        medium: Option<u32>,
    },
    /// A point in medium `medium`.
    Medium { p: Vec3, phase: Phase, medium: u32 },
    /// The virtual vertex of a sensor at `p` in `medium` (`None`: vacuum), weighting
    /// directions by its lobe ([`SensorLobe`]); nothing in the scene is there.
    Sensor {
        p: Vec3,
        lobe: SensorLobe,
        medium: Option<u32>,
    },
}

/// The weight of the directions at a sensor's virtual vertex: the integral of the
/// incident radiance times the lobe, times [`SensorLobe::norm`], is what the sensor
/// measures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum SensorLobe {
    /// `max(0, n . w) / pi` (a white Lambertian reflector of normal `n`): irradiance on a
    /// patch, `norm = pi`; sampled by the cosine.
    Cosine(Vec3),
    /// `1 / (4 pi)` (an isotropic phase function): fluence, `norm = 4 pi`; sampled
    /// uniformly.
    Sphere,
}

impl SensorLobe {
    /// The factor from the lobe-weighted radiance to the measured quantity.
    pub(crate) fn norm(&self) -> f32 {
        match self {
            SensorLobe::Cosine(_) => std::f32::consts::PI,
            SensorLobe::Sphere => 4.0 * std::f32::consts::PI,
        }
    }

    fn eval(&self, wi: Vec3) -> f32 {
        match self {
            SensorLobe::Cosine(n) => n.dot(wi).max(0.0) * std::f32::consts::FRAC_1_PI,
            SensorLobe::Sphere => UNIFORM_SPHERE_PDF,
        }
    }

    fn sample(&self, u: Vec2) -> Vec3 {
        match self {
            SensorLobe::Cosine(n) => Frame::from_normal(*n).to_world(cosine_hemisphere(u)),
            SensorLobe::Sphere => uniform_sphere(u),
        }
    }
}

impl Vertex<'_> {
    #[inline]
    pub(crate) fn position(&self) -> Vec3 {
        match self {
            Vertex::Surface { hit, .. } => hit.p,
            Vertex::Medium { p, .. } | Vertex::Sensor { p, .. } => *p,
        }
    }

    /// Where the light for next-event estimation is chosen: the point, with the shading
    /// normal on surfaces (the cosine the scattering function is weighted by).
    #[inline]
    pub(crate) fn light_context(&self) -> LightContext {
        match self {
            Vertex::Surface { hit, .. } => LightContext::surface(hit),
            Vertex::Medium { p, .. } | Vertex::Sensor { p, .. } => LightContext::point(*p),
        }
    }

    /// The scattering function (times the cosine on surfaces) and its sampling pdf.
    #[inline]
    pub(crate) fn eval(&self, wo: Vec3, wi: Vec3) -> (Rgb, f32) {
        match self {
            Vertex::Surface { hit, mat, .. } => (
                mat.eval(wo, wi, hit, TransportMode::Radiance) * wi.dot(hit.ns).abs(),
                mat.pdf(wo, wi, hit),
            ),
            Vertex::Medium { phase, .. } => (Rgb::splat(phase.eval(wo, wi)), phase.pdf(wo, wi)),
            Vertex::Sensor { lobe, .. } => {
                let f = lobe.eval(wi);
                (Rgb::splat(f), f)
            }
        }
    }

    /// A sampled direction, its weight (`f |cos| / pdf`) and pdf; `None` for delta
    /// lobes or failures.
    #[inline]
    pub(crate) fn sample(&self, wo: Vec3, u_lobe: f32, u: Vec2) -> Option<(Vec3, Rgb, f32)> {
        match self {
            Vertex::Surface { hit, mat, .. } => {
                let bs = mat.sample(wo, hit, u_lobe, u, TransportMode::Radiance)?;
                if bs.is_specular || bs.pdf <= 0.0 {
                    return None;
                }
                Some((bs.wi, bs.f * (bs.wi.dot(hit.ns).abs() / bs.pdf), bs.pdf))
            }
            Vertex::Medium { phase, .. } => {
                let ps = phase.sample(wo, u)?;
                Some((ps.wi, Rgb::splat(ps.value / ps.pdf), ps.pdf))
            }
            Vertex::Sensor { lobe, .. } => {
                let wi = lobe.sample(u);
                let pdf = lobe.eval(wi);
                (pdf > 0.0).then_some((wi, Rgb::WHITE, pdf))
            }
        }
    }

    /// The origin of a shadow ray towards `target` (direction `wi`) and its medium.
    #[inline]
    pub(crate) fn toward(&self, target: Vec3, wi: Vec3, scene: &Scene) -> (Vec3, Option<u32>) {
        match self {
            Vertex::Surface { hit, medium, .. } => (
                offset_ray_origin(hit.p, hit.err, hit.ng, target - hit.p),
                scene.medium_after(hit, wi, *medium),
            ),
            Vertex::Medium { p, medium, .. } => (*p, Some(*medium)),
            Vertex::Sensor { p, medium, .. } => (*p, *medium),
        }
    }

    /// A ray leaving in direction `wi` and its medium.
    #[inline]
    pub(crate) fn spawn(&self, wi: Vec3, scene: &Scene) -> (Ray, Option<u32>) {
        match self {
            Vertex::Surface { hit, medium, .. } => {
                (hit.spawn(wi), scene.medium_after(hit, wi, *medium))
            }
            Vertex::Medium { p, medium, .. } => (Ray::new(*p, wi), Some(*medium)),
            Vertex::Sensor { p, medium, .. } => (Ray::new(*p, wi), *medium),
        }
    }
}

/// Transmittance from `origin` (offset off any surface) to `target` starting in
/// `medium`: through null surfaces (changing medium), blocked by other surfaces,
/// attenuated in media (exact in homogeneous media, ratio tracking in grids). The same
/// estimator as the path tracer's, with its intersections timed.
pub fn shadow_transmittance(
    scene: &Scene,
    origin: Vec3,
    target: Vec3,
    mut medium: Option<u32>,
    rng: &mut Rng,
    probe: &mut Probe,
) -> Rgb {
    let mut tr = Rgb::WHITE;
    let mut o = origin;
    for _ in 0..MAX_NULL_CROSSINGS {
        let d = target - o;
        let dist = d.length();
        if dist == 0.0 || !dist.is_finite() {
            return tr;
        }
        let dir = d / dist;
        let ray = Ray::new(o, dir);
        let t_end = dist * (1.0 - SHADOW_EPSILON);
        let t = probe.start();
        let hit = if scene.has_null_surfaces {
            scene.intersect(&ray, t_end)
        } else if scene.geometry.occluded(&ray, t_end) {
            probe.stop(Stage::GeometryIntersection, t);
            return Rgb::BLACK;
        } else {
            None
        };
        probe.stop(Stage::GeometryIntersection, t);
        if let Some(m) = medium {
            let seg = scene.medium_end(m, &ray, hit.map_or(t_end, |h| h.t));
            if seg > 0.0 {
                tr *= scene.media[m as usize].transmittance(&ray, seg, rng);
            }
            if tr.is_black() {
                return tr;
            }
        }
        match hit {
            None => return tr,
            Some(h) => {
                if !scene.material(&h).is_null() {
                    return Rgb::BLACK;
                }
                medium = scene.medium_after(&h, dir, medium);
                o = offset_ray_origin(h.p, h.err, h.ng, dir);
            }
        }
    }
    Rgb::BLACK
}
