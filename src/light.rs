//! Light sources (a closed set): point, spot, area (an emissive shape), directional and
//! environment (light from infinitely far away in every direction: a constant or a
//! lat-long image, see [`Environment`]),
//! with light sampling for next-event estimation, pdfs for multiple importance sampling,
//! emission sampling for photon tracing, and selection proportional to power.
//!
//! | light | parameter | unit |
//! |---|---|---|
//! | point | `intensity` | W/sr (RGB) |
//! | spot | `intensity` on the axis, `cone_angle`, `falloff_start` (half angles) | W/sr, degrees |
//! | area | `radiance` of the emissive shape, one-sided (front) unless `two_sided` | W/(m^2 sr) |
//! | directional | `irradiance` on a surface perpendicular to `direction` | W/m^2 |
//! | environment | `radiance` arriving from each direction (constant or per pixel) | W/(m^2 sr) |
//!
//! "m" stands for the scene unit. Powers: point `4 pi I`; spot
//! `2 pi I ((1 - cos_start) + (cos_start - cos_total) / 2)` (pbrt-v4's
//! approximation of the smooth falloff); area `pi L A` (twice that when two-sided);
//! directional `pi R^2 E` with `R` the radius of the scene's bounding sphere;
//! environment `pi R^2` times the integral of `L` over the sphere of directions (pbrt-v4's
//! infinite lights: the power that crosses the scene's bounding disk).
//!
//! # Contract
//!
//! [`Light::sample_li`]`(shapes, p, u)` returns a direction `wi` from `p` towards the
//! light, the incident radiance `li` (intensity / `dist^2` for delta lights), the
//! solid-angle pdf (1 for delta lights), and the light point to aim a shadow ray at
//! (already offset off the emitter's surface). [`Light::pdf_li`] is the density with
//! which `sample_li` from `p` would produce a given point of an area light.
//! [`Light::sample_emission`] starts a photon: a ray and the power weight
//! `Le cos / (pdf_pos pdf_dir)` (divide by the light's selection probability).

use crate::geometry::{Shape, Sphere, gamma, offset_ray_origin};
use crate::math::{Frame, Mat3, Ray, Vec2, Vec3};
use crate::sampling::{
    Distribution2D, UNIFORM_SPHERE_PDF, concentric_disk, cosine_hemisphere, uniform_cone,
    uniform_sphere,
};
use crate::spectrum::Rgb;
use std::f32::consts::PI;

/// Below this `sin^2` of a cone's half-angle, `1 - cos` is computed by its Taylor
/// expansion `sin^2 / 2` (and cap directions from `sin^2` directly): `1 - cos` in f32
/// has lost too many digits there (the same threshold as pbrt-v4's sphere sampling).
const SMALL_CONE_SIN2: f32 = 0.000_685_23;

/// A light sample for next-event estimation.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the shading point towards the light.
    pub wi: Vec3,
    /// Incident radiance along `wi` (before visibility and transmittance).
    pub li: Rgb,
    /// Solid-angle pdf of `wi` (1 for delta lights).
    pub pdf: f32,
    /// Distance from the shading point to the light point.
    pub dist: f32,
    /// Point to aim the shadow ray at (offset off the emitter surface).
    pub p: Vec3,
    /// True for point, spot and directional lights (not reachable by BSDF sampling).
    pub is_delta: bool,
}

/// A sampled photon emission.
#[derive(Clone, Copy, Debug)]
pub struct EmissionSample {
    /// The photon's ray (unit direction, origin offset off the emitter).
    pub ray: Ray,
    /// Normal of the emitting side at the origin (zero for point and spot lights; the
    /// direction of travel for directional lights).
    pub n: Vec3,
    /// Geometric normal of the emitting shape at the origin, oriented like
    /// `SurfaceHit::ng` (to the shape's outside), whichever side emits; zero for the
    /// other lights. `ray.d . ng < 0` means the photon leaves into the shape's inside.
    pub ng: Vec3,
    /// Power weight `Le cos / (pdf_pos pdf_dir)`.
    pub power: Rgb,
    /// Area density of the origin (1 for point and spot lights).
    pub pdf_pos: f32,
    /// Solid-angle density of the direction (1 for directional lights).
    pub pdf_dir: f32,
}

/// A light source.
#[derive(Clone, Debug)]
pub enum Light {
    /// Isotropic point light.
    Point {
        /// Position.
        position: Vec3,
        /// Radiant intensity (W/sr).
        intensity: Rgb,
    },
    /// Spot light with a smooth falloff between `cos_falloff_start` and `cos_total`.
    Spot {
        /// Position.
        position: Vec3,
        /// Frame whose `n` is the spot's axis.
        frame: Frame,
        /// Radiant intensity on the axis (W/sr).
        intensity: Rgb,
        /// Cosine of the cone's half angle (no light outside).
        cos_total: f32,
        /// Cosine of the half angle where the falloff begins (full intensity inside).
        cos_falloff_start: f32,
    },
    /// An emissive shape.
    Area {
        /// Index of the shape in the geometry.
        shape: u32,
        /// Emitted radiance (W/(m^2 sr)).
        radiance: Rgb,
        /// Emit from both sides (else only from the front, the side of `ng`).
        two_sided: bool,
        /// Total area of the shape.
        area: f32,
        /// Cumulative primitive areas divided by `area` (last entry 1).
        prim_cdf: Vec<f32>,
    },
    /// Light from one direction (the sun), covering the scene's bounding sphere.
    Directional {
        /// Unit direction the light travels in.
        direction: Vec3,
        /// Irradiance on a surface perpendicular to `direction` (W/m^2).
        irradiance: Rgb,
        /// Centre of the scene's bounding sphere.
        center: Vec3,
        /// Radius of the scene's bounding sphere.
        radius: f32,
    },
    /// Light arriving from infinitely far away (a sky); at most one per scene.
    Environment(Box<Environment>),
}

/// `smoothstep` from `a` to `b` (a step at `a` when `a == b`).
#[inline]
fn smoothstep(a: f32, b: f32, x: f32) -> f32 {
    if a == b {
        return if x >= a { 1.0 } else { 0.0 };
    }
    let t = ((x - a) / (b - a)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl Light {
    /// An area light over `shapes[shape]`.
    pub fn area(shapes: &[Shape], shape: u32, radiance: Rgb, two_sided: bool) -> Self {
        let s = &shapes[shape as usize];
        let n = s.prim_count();
        let mut prim_cdf = Vec::with_capacity(n);
        let mut acc = 0.0f64;
        for i in 0..n as u32 {
            acc += s.prim_area(i) as f64;
            prim_cdf.push(acc as f32);
        }
        let area = acc as f32;
        if area > 0.0 {
            for c in &mut prim_cdf {
                *c /= area;
            }
        }
        if let Some(last) = prim_cdf.last_mut() {
            *last = 1.0;
        }
        Light::Area {
            shape,
            radiance,
            two_sided,
            area,
            prim_cdf,
        }
    }

    /// True for lights that BSDF sampling cannot hit (point, spot, directional).
    pub fn is_delta(&self) -> bool {
        !matches!(self, Light::Area { .. } | Light::Environment(_))
    }

    /// Total emitted power (W per channel).
    pub fn power(&self) -> Rgb {
        match self {
            Light::Point { intensity, .. } => *intensity * (4.0 * PI),
            Light::Spot {
                intensity,
                cos_total,
                cos_falloff_start,
                ..
            } => {
                *intensity
                    * (2.0
                        * PI
                        * ((1.0 - cos_falloff_start) + (cos_falloff_start - cos_total) / 2.0))
            }
            Light::Area {
                radiance,
                two_sided,
                area,
                ..
            } => *radiance * (PI * area * if *two_sided { 2.0 } else { 1.0 }),
            Light::Directional {
                irradiance, radius, ..
            } => *irradiance * (PI * radius * radius),
            Light::Environment(env) => env.power(),
        }
    }

    /// Intensity of a spot light towards world direction `w` (unit).
    #[inline]
    fn spot_intensity(
        frame: &Frame,
        intensity: Rgb,
        cos_total: f32,
        cos_start: f32,
        w: Vec3,
    ) -> Rgb {
        intensity * smoothstep(cos_total, cos_start, w.dot(frame.n))
    }

    /// Radiance emitted by an area light at a surface point with geometric normal `ng`
    /// towards the unit direction `w` (away from the surface); black for other lights.
    #[inline]
    pub fn radiance(&self, ng: Vec3, w: Vec3) -> Rgb {
        match self {
            Light::Area {
                radiance,
                two_sided,
                ..
            } => {
                if *two_sided || ng.dot(w) > 0.0 {
                    *radiance
                } else {
                    Rgb::BLACK
                }
            }
            _ => Rgb::BLACK,
        }
    }

    /// Picks a primitive of an area light by area and remaps `u` into it.
    #[inline]
    fn pick_prim(prim_cdf: &[f32], u: f32) -> (u32, f32) {
        let i = prim_cdf
            .partition_point(|&c| c <= u)
            .min(prim_cdf.len() - 1);
        let lo = if i == 0 { 0.0 } else { prim_cdf[i - 1] };
        let hi = prim_cdf[i];
        let ur = if hi > lo {
            ((u - lo) / (hi - lo)).clamp(0.0, 0.999_999_9)
        } else {
            0.5
        };
        (i as u32, ur)
    }

    /// Samples the light as seen from `p`; `None` when it contributes nothing there.
    pub fn sample_li(&self, shapes: &[Shape], p: Vec3, u: Vec2) -> Option<LightSample> {
        match self {
            Light::Point {
                position,
                intensity,
            } => {
                let d = *position - p;
                let dist_sq = d.length_squared();
                if dist_sq == 0.0 {
                    return None;
                }
                let dist = dist_sq.sqrt();
                Some(LightSample {
                    wi: d / dist,
                    li: *intensity / dist_sq,
                    pdf: 1.0,
                    dist,
                    p: *position,
                    is_delta: true,
                })
            }
            Light::Spot {
                position,
                frame,
                intensity,
                cos_total,
                cos_falloff_start,
            } => {
                let d = *position - p;
                let dist_sq = d.length_squared();
                if dist_sq == 0.0 {
                    return None;
                }
                let dist = dist_sq.sqrt();
                let wi = d / dist;
                let i =
                    Self::spot_intensity(frame, *intensity, *cos_total, *cos_falloff_start, -wi);
                if i.is_black() {
                    return None;
                }
                Some(LightSample {
                    wi,
                    li: i / dist_sq,
                    pdf: 1.0,
                    dist,
                    p: *position,
                    is_delta: true,
                })
            }
            Light::Area {
                shape,
                radiance,
                two_sided,
                area,
                prim_cdf,
            } => {
                if *area <= 0.0 {
                    return None;
                }
                let s = &shapes[*shape as usize];
                if let Shape::Sphere(sp) = s
                    && let Some(cone) = SphereCone::new(sp, p)
                {
                    // sample the cone of directions the sphere subtends
                    let (pl, n) = cone.sample(sp, u);
                    let d = pl - p;
                    let dist = d.length();
                    if dist == 0.0 {
                        return None;
                    }
                    let wi = d / dist;
                    if n.dot(-wi) <= 0.0 && !*two_sided {
                        return None;
                    }
                    return Some(LightSample {
                        wi,
                        li: *radiance,
                        pdf: cone.pdf(),
                        dist,
                        p: offset_ray_origin(pl, pl.abs() * gamma(5), n, -wi),
                        is_delta: false,
                    });
                }
                let (prim, ux) = Self::pick_prim(prim_cdf, u.x);
                let ps = s.sample_prim(prim, Vec2::new(ux, u.y));
                let d = ps.p - p;
                let dist_sq = d.length_squared();
                if dist_sq == 0.0 {
                    return None;
                }
                let dist = dist_sq.sqrt();
                let wi = d / dist;
                let cos_l = ps.n.dot(-wi);
                if cos_l == 0.0 || (!*two_sided && cos_l < 0.0) {
                    return None;
                }
                let pdf = dist_sq / (cos_l.abs() * area);
                Some(LightSample {
                    wi,
                    li: *radiance,
                    pdf,
                    dist,
                    p: offset_ray_origin(ps.p, ps.err, ps.n, -wi),
                    is_delta: false,
                })
            }
            Light::Directional {
                direction,
                irradiance,
                center,
                radius,
            } => {
                let wi = -*direction;
                let t = escape_distance(*center, *radius, p, wi);
                Some(LightSample {
                    wi,
                    li: *irradiance,
                    pdf: 1.0,
                    dist: t,
                    p: p + wi * t,
                    is_delta: true,
                })
            }
            Light::Environment(env) => env.sample_li(p, u),
        }
    }

    /// Solid-angle density with which [`Light::sample_li`] from `p_ref` picks the point
    /// `p_light` (with geometric normal `n_light`) of this area light; 0 for delta lights
    /// (and for the environment, whose density is [`Environment::pdf`] of a direction).
    pub fn pdf_li(&self, shapes: &[Shape], p_ref: Vec3, p_light: Vec3, n_light: Vec3) -> f32 {
        match self {
            Light::Area {
                shape,
                area,
                two_sided,
                ..
            } => {
                if *area <= 0.0 {
                    return 0.0;
                }
                if let Shape::Sphere(sp) = &shapes[*shape as usize]
                    && let Some(cone) = SphereCone::new(sp, p_ref)
                {
                    return cone.pdf();
                }
                let d = p_light - p_ref;
                let dist_sq = d.length_squared();
                if dist_sq == 0.0 {
                    return 0.0;
                }
                let cos_l = n_light.dot(-d) / dist_sq.sqrt();
                if cos_l == 0.0 || (!*two_sided && cos_l < 0.0) {
                    return 0.0;
                }
                dist_sq / (cos_l.abs() * area)
            }
            _ => 0.0,
        }
    }

    /// Samples a photon leaving the light from uniform numbers `u_pos` and `u_dir`.
    pub fn sample_emission(
        &self,
        shapes: &[Shape],
        u_pos: Vec2,
        u_dir: Vec2,
    ) -> Option<EmissionSample> {
        match self {
            Light::Point {
                position,
                intensity,
            } => Some(EmissionSample {
                ray: Ray::new(*position, uniform_sphere(u_dir)),
                n: Vec3::ZERO,
                ng: Vec3::ZERO,
                power: *intensity * (4.0 * PI),
                pdf_pos: 1.0,
                pdf_dir: 1.0 / (4.0 * PI),
            }),
            Light::Spot {
                position,
                frame,
                intensity,
                cos_total,
                cos_falloff_start,
            } => {
                let w = frame.to_world(uniform_cone(u_dir, *cos_total));
                let pdf_dir = 1.0 / (2.0 * PI * (1.0 - cos_total));
                let i = Self::spot_intensity(frame, *intensity, *cos_total, *cos_falloff_start, w);
                if i.is_black() {
                    return None;
                }
                Some(EmissionSample {
                    ray: Ray::new(*position, w),
                    n: Vec3::ZERO,
                    ng: Vec3::ZERO,
                    power: i / pdf_dir,
                    pdf_pos: 1.0,
                    pdf_dir,
                })
            }
            Light::Area {
                shape,
                radiance,
                two_sided,
                area,
                prim_cdf,
            } => {
                if *area <= 0.0 {
                    return None;
                }
                let s = &shapes[*shape as usize];
                let (prim, ux) = Self::pick_prim(prim_cdf, u_pos.x);
                let ps = s.sample_prim(prim, Vec2::new(ux, u_pos.y));
                // side, then a cosine-weighted direction about that side's normal
                let (n, ud, side_prob) = if *two_sided {
                    if u_dir.x < 0.5 {
                        (ps.n, Vec2::new(u_dir.x * 2.0, u_dir.y), 0.5)
                    } else {
                        (-ps.n, Vec2::new(u_dir.x * 2.0 - 1.0, u_dir.y), 0.5)
                    }
                } else {
                    (ps.n, u_dir, 1.0)
                };
                let local = cosine_hemisphere(ud);
                if local.z <= 0.0 {
                    return None;
                }
                let w = Frame::from_normal(n).to_world(local);
                let pdf_pos = 1.0 / area;
                let pdf_dir = side_prob * local.z / PI;
                Some(EmissionSample {
                    ray: Ray::new(offset_ray_origin(ps.p, ps.err, n, w), w),
                    n,
                    ng: ps.n,
                    power: *radiance * (local.z / (pdf_pos * pdf_dir)),
                    pdf_pos,
                    pdf_dir,
                })
            }
            Light::Directional {
                direction,
                irradiance,
                center,
                radius,
            } => {
                // a disk of radius R perpendicular to the direction, upstream of the scene
                let r = radius.max(1e-6);
                let f = Frame::from_normal(*direction);
                let q = concentric_disk(u_pos) * r;
                let o = *center - *direction * r + f.s * q.x + f.t * q.y;
                let pdf_pos = 1.0 / (PI * r * r);
                Some(EmissionSample {
                    ray: Ray::new(o, *direction),
                    n: *direction,
                    ng: Vec3::ZERO,
                    power: *irradiance / pdf_pos,
                    pdf_pos,
                    pdf_dir: 1.0,
                })
            }
            Light::Environment(env) => env.sample_emission(u_pos, u_dir),
        }
    }
}

/// The distance along the unit direction `w` from `p` to a point well outside the sphere
/// `(center, radius)` (at distance `2 radius + |p - center|` from the centre): where a
/// shadow ray towards a light at infinity ends.
#[inline]
fn escape_distance(center: Vec3, radius: f32, p: Vec3, w: Vec3) -> f32 {
    let f = p - center;
    let r = 2.0 * radius.max(1e-6) + f.length();
    let b = f.dot(w);
    -b + (b * b - f.length_squared() + r * r).max(0.0).sqrt()
}

/// A lat-long image of an environment light: radiance per pixel (already scaled) and
/// the sampling density over the image.
#[derive(Clone, Debug)]
struct LatLong {
    width: u32,
    height: u32,
    /// Row-major from the top row (`v = 0`, the +y pole).
    pixels: Vec<Rgb>,
    /// Density over `(u, v)` proportional to `average(L) sin(theta)` at pixel centres.
    dist: Distribution2D,
}

/// Light from infinitely far away in every direction: a constant radiance or a lat-long
/// image (pbrt-v4's `UniformInfiniteLight` and `ImageInfiniteLight`, Mitsuba's `constant`
/// and `envmap`).
///
/// # The lat-long convention (Mitsuba's `envmap`)
///
/// In the light's own frame (the world frame unless rotated), +y is up. The direction
/// towards the sky `d = (x, y, z)` (an escaping ray's direction) looks up the image at
///
/// * `u = atan2(x, -z) / (2 pi)` wrapped into `[0, 1)`: the column from the left edge;
/// * `v = acos(y) / pi`: the row from the top (the top row is straight up, +y).
///
/// So the image's centre (`u = 0.5`, `v = 0.5`) is the direction +z, `u = 0.25` is +x,
/// `u = 0.75` is -x and the left and right edges are -z. Equivalently
/// `d = (sin(theta) sin(phi), cos(theta), -sin(theta) cos(phi))` with
/// `theta = pi v`, `phi = 2 pi u`. Each pixel's radiance is constant over the pixel (no
/// filtering; Mitsuba interpolates bilinearly, so the two agree up to sub-pixel
/// filtering). The rotation maps light-frame directions to world directions.
///
/// Next-event estimation samples the image in proportion to `average(L) sin(theta)`
/// (a piecewise-constant 2-D density, [`Distribution2D`]) with the solid-angle pdf
/// `p(u, v) / (2 pi^2 sin(theta))`; a constant environment samples the sphere uniformly.
/// Photons leave a disk of the scene's bounding radius `R` perpendicular to a sampled
/// direction, upstream of the scene, with power `L / (pdf_dir / (pi R^2))`.
///
/// ```
/// use hashbeam::light::Environment;
/// use hashbeam::math::{Mat3, Vec3};
/// use hashbeam::spectrum::Rgb;
/// // a 4 x 2 image: the top row (the upper hemisphere) is bright
/// let px = [vec![Rgb::splat(2.0); 4], vec![Rgb::splat(0.5); 4]].concat();
/// let env = Environment::image(4, 2, px, Mat3::IDENTITY).unwrap();
/// assert_eq!(env.le(Vec3::Y), Rgb::splat(2.0));
/// assert_eq!(env.le(-Vec3::Y), Rgb::splat(0.5));
/// let s = env.sample_li(Vec3::ZERO, hashbeam::math::Vec2::new(0.3, 0.4)).unwrap();
/// assert!((env.pdf(s.wi) - s.pdf).abs() < 1e-4 * s.pdf);
/// ```
#[derive(Clone, Debug)]
pub struct Environment {
    /// Light frame to world (a rotation).
    to_world: Mat3,
    /// World to light frame.
    to_local: Mat3,
    /// The radiance of a constant environment (black with an image).
    radiance: Rgb,
    image: Option<LatLong>,
    /// Centre of the scene's bounding sphere.
    center: Vec3,
    /// Radius of the scene's bounding sphere.
    radius: f32,
}

impl Environment {
    /// A constant environment of radiance `radiance` (W/(m^2 sr)).
    pub fn constant(radiance: Rgb) -> Self {
        Self {
            to_world: Mat3::IDENTITY,
            to_local: Mat3::IDENTITY,
            radiance,
            image: None,
            center: Vec3::ZERO,
            radius: 1.0,
        }
    }

    /// A lat-long image of `width x height` pixels (row-major from the top), rotated by
    /// `rotation` (light frame to world). `None` when the size does not match the pixels
    /// or is zero (the scene checks sizes and values and names the file).
    pub fn image(width: u32, height: u32, pixels: Vec<Rgb>, rotation: Mat3) -> Option<Self> {
        let (w, h) = (width as usize, height as usize);
        if w == 0 || h == 0 || pixels.len() != w * h {
            return None;
        }
        let mut f = Vec::with_capacity(w * h);
        for y in 0..h {
            let sin_t = (PI * (y as f32 + 0.5) / h as f32).sin();
            f.extend(
                pixels[y * w..(y + 1) * w]
                    .iter()
                    .map(|l| l.average() * sin_t),
            );
        }
        let dist = Distribution2D::new(&f, w, h);
        Some(Self {
            to_world: rotation,
            to_local: rotation.transpose(),
            radiance: Rgb::BLACK,
            image: Some(LatLong {
                width,
                height,
                pixels,
                dist,
            }),
            center: Vec3::ZERO,
            radius: 1.0,
        })
    }

    /// Sets the scene's bounding sphere (photon emission, shadow-ray ends, power).
    pub fn set_bounds(&mut self, center: Vec3, radius: f32) {
        self.center = center;
        self.radius = radius.max(1e-6);
    }

    /// The lat-long coordinates `(u, v)` of a light-frame unit direction.
    #[inline]
    pub fn direction_to_uv(d: Vec3) -> Vec2 {
        let mut u = d.x.atan2(-d.z) * (0.5 / PI);
        if u < 0.0 {
            u += 1.0;
        }
        let v = d.y.clamp(-1.0, 1.0).acos() / PI;
        Vec2::new(u.min(1.0 - f32::EPSILON / 2.0), v)
    }

    /// The light-frame unit direction of lat-long coordinates `(u, v)`.
    #[inline]
    pub fn uv_to_direction(uv: Vec2) -> Vec3 {
        let (sin_t, cos_t) = (PI * uv.y).sin_cos();
        let (sin_p, cos_p) = (2.0 * PI * uv.x).sin_cos();
        Vec3::new(sin_t * sin_p, cos_t, -sin_t * cos_p)
    }

    /// Radiance arriving from the world direction `w` (unit; the direction of a ray
    /// that escapes the scene).
    #[inline]
    pub fn le(&self, w: Vec3) -> Rgb {
        match &self.image {
            None => self.radiance,
            Some(img) => img.lookup(Self::direction_to_uv(self.to_local * w)),
        }
    }

    /// Solid-angle density with which [`Environment::sample_li`] picks the world
    /// direction `w` (unit).
    #[inline]
    pub fn pdf(&self, w: Vec3) -> f32 {
        match &self.image {
            None => UNIFORM_SPHERE_PDF,
            Some(img) => {
                let d = self.to_local * w;
                let sin_t = (1.0 - d.y * d.y).max(0.0).sqrt();
                if sin_t == 0.0 {
                    return 0.0;
                }
                img.dist.pdf(Self::direction_to_uv(d)) / (2.0 * PI * PI * sin_t)
            }
        }
    }

    /// A direction towards the sky from uniform numbers: `(w, L, pdf)`, `None` where the
    /// density is zero.
    #[inline]
    fn sample_dir(&self, u: Vec2) -> Option<(Vec3, Rgb, f32)> {
        match &self.image {
            None => Some((uniform_sphere(u), self.radiance, UNIFORM_SPHERE_PDF)),
            Some(img) => {
                let (uv, pdf_uv) = img.dist.sample(u);
                let sin_t = (PI * uv.y).sin();
                if pdf_uv <= 0.0 || sin_t <= 0.0 {
                    return None;
                }
                let w = (self.to_world * Self::uv_to_direction(uv)).normalize();
                Some((w, img.lookup(uv), pdf_uv / (2.0 * PI * PI * sin_t)))
            }
        }
    }

    /// Samples a direction towards the sky from `p` (next-event estimation).
    pub fn sample_li(&self, p: Vec3, u: Vec2) -> Option<LightSample> {
        let (wi, li, pdf) = self.sample_dir(u)?;
        let t = escape_distance(self.center, self.radius, p, wi);
        Some(LightSample {
            wi,
            li,
            pdf,
            dist: t,
            p: p + wi * t,
            is_delta: false,
        })
    }

    /// A photon entering the scene: a direction towards the sky, then a point on the
    /// disk of the scene's bounding radius perpendicular to it, upstream of the scene.
    pub fn sample_emission(&self, u_pos: Vec2, u_dir: Vec2) -> Option<EmissionSample> {
        let (wi, li, pdf_dir) = self.sample_dir(u_dir)?;
        let r = self.radius;
        let f = Frame::from_normal(wi);
        let q = concentric_disk(u_pos) * r;
        let o = self.center + wi * r + f.s * q.x + f.t * q.y;
        let pdf_pos = 1.0 / (PI * r * r);
        Some(EmissionSample {
            ray: Ray::new(o, -wi),
            n: -wi,
            ng: Vec3::ZERO,
            power: li / (pdf_pos * pdf_dir),
            pdf_pos,
            pdf_dir,
        })
    }

    /// The integral of `L` over the sphere of directions (W/(m^2) per channel): exact
    /// for the piecewise-constant image (each row's solid angle `2 pi (cos theta_0 -
    /// cos theta_1) / width` per pixel).
    pub fn radiant_integral(&self) -> Rgb {
        match &self.image {
            None => self.radiance * (4.0 * PI),
            Some(img) => {
                let (w, h) = (img.width as usize, img.height as usize);
                let mut acc = [0.0f64; 3];
                for y in 0..h {
                    let c0 = (std::f64::consts::PI * y as f64 / h as f64).cos();
                    let c1 = (std::f64::consts::PI * (y + 1) as f64 / h as f64).cos();
                    let dw = 2.0 * std::f64::consts::PI * (c0 - c1) / w as f64;
                    for l in &img.pixels[y * w..(y + 1) * w] {
                        for (a, c) in acc.iter_mut().zip(l.to_array()) {
                            *a += c as f64 * dw;
                        }
                    }
                }
                Rgb::new(acc[0] as f32, acc[1] as f32, acc[2] as f32)
            }
        }
    }

    /// Power entering the scene: `pi R^2` times [`Environment::radiant_integral`].
    pub fn power(&self) -> Rgb {
        self.radiant_integral() * (PI * self.radius * self.radius)
    }

    /// The image's size, `None` for a constant environment.
    pub fn size(&self) -> Option<(u32, u32)> {
        self.image.as_ref().map(|i| (i.width, i.height))
    }
}

impl LatLong {
    #[inline]
    fn lookup(&self, uv: Vec2) -> Rgb {
        let x = ((uv.x * self.width as f32) as u32).min(self.width - 1);
        let y = ((uv.y * self.height as f32).max(0.0) as u32).min(self.height - 1);
        self.pixels[(y * self.width + x) as usize]
    }
}

/// The cone of directions a sphere subtends from an outside point (pbrt-v4's sphere
/// sampling): uniform directions in the cone, mapped to the visible cap.
struct SphereCone {
    frame: Frame,
    sin2_max: f32,
    cos_max: f32,
    one_minus_cos_max: f32,
}

impl SphereCone {
    /// `None` when `p` is inside (or on) the sphere.
    fn new(sp: &Sphere, p: Vec3) -> Option<Self> {
        let dc2 = (p - sp.center).length_squared();
        let r2 = sp.radius * sp.radius;
        if dc2 <= r2 * 1.0001 {
            return None;
        }
        let sin2_max = r2 / dc2;
        let cos_max = (1.0 - sin2_max).max(0.0).sqrt();
        // a tiny cone: 1 - cos loses its digits, use the Taylor expansion
        let one_minus_cos_max = if sin2_max < SMALL_CONE_SIN2 {
            sin2_max / 2.0
        } else {
            1.0 - cos_max
        };
        Some(Self {
            frame: Frame::from_normal((p - sp.center) / dc2.sqrt()),
            sin2_max,
            cos_max,
            one_minus_cos_max,
        })
    }

    fn pdf(&self) -> f32 {
        1.0 / (2.0 * PI * self.one_minus_cos_max)
    }

    /// A point on the visible cap and its (outward) normal.
    fn sample(&self, sp: &Sphere, u: Vec2) -> (Vec3, Vec3) {
        let (mut cos_t, mut sin2_t) = {
            let c = (self.cos_max - 1.0) * u.x + 1.0;
            (c, (1.0 - c * c).max(0.0))
        };
        if self.sin2_max < SMALL_CONE_SIN2 {
            sin2_t = self.sin2_max * u.x;
            cos_t = (1.0 - sin2_t).sqrt();
        }
        // angle alpha from the centre to the sampled point, seen from the sphere centre
        let sin_max = self.sin2_max.sqrt();
        let cos_a = sin2_t / sin_max + cos_t * (1.0 - sin2_t / self.sin2_max).max(0.0).sqrt();
        let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
        let phi = 2.0 * PI * u.y;
        let n = self
            .frame
            .to_world(Vec3::new(sin_a * phi.cos(), sin_a * phi.sin(), cos_a));
        (sp.center + n * sp.radius, n)
    }
}

/// Picks lights with probability proportional to their power (average over channels);
/// lights without power are never picked.
#[derive(Clone, Debug, Default)]
pub struct LightSampler {
    cdf: Vec<f32>,
    pmf: Vec<f32>,
}

impl LightSampler {
    /// A sampler over `lights`.
    pub fn new(lights: &[Light]) -> Self {
        Self::from_powers(lights.iter().map(Light::power))
    }

    /// A sampler over sources of the given powers (e.g. the lights, then emissive media
    /// for photon emission): each chosen in proportion to its mean-channel power.
    pub fn from_powers(powers: impl IntoIterator<Item = Rgb>) -> Self {
        let w: Vec<f64> = powers
            .into_iter()
            .map(|power| {
                let p = power.average() as f64;
                if p.is_finite() && p > 0.0 { p } else { 0.0 }
            })
            .collect();
        let total: f64 = w.iter().sum();
        if total <= 0.0 {
            return Self {
                cdf: vec![0.0; w.len()],
                pmf: vec![0.0; w.len()],
            };
        }
        let mut acc = 0.0;
        let mut cdf = Vec::with_capacity(w.len());
        for x in &w {
            acc += x;
            cdf.push((acc / total) as f32);
        }
        // the last light with power ends the cdf exactly at 1
        if let Some(last) = w.iter().rposition(|&x| x > 0.0) {
            for c in &mut cdf[last..] {
                *c = 1.0;
            }
        }
        let pmf = w.iter().map(|x| (x / total) as f32).collect();
        Self { cdf, pmf }
    }

    /// Picks a light from the uniform number `u`: `(index, probability)`; `None` when
    /// no light has power.
    #[inline]
    pub fn sample(&self, u: f32) -> Option<(usize, f32)> {
        let i = self.cdf.partition_point(|&c| c <= u);
        if i >= self.cdf.len() {
            return None;
        }
        let p = self.pmf[i];
        (p > 0.0).then_some((i, p))
    }

    /// Probability of picking light `i`.
    #[inline]
    pub fn pmf(&self, i: usize) -> f32 {
        self.pmf.get(i).copied().unwrap_or(0.0)
    }
}

/// How next-event estimation chooses the light it samples (`render.light_selection`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LightSelection {
    /// In proportion to each light's power, the same at every point ([`LightSampler`]).
    Power,
    /// In proportion to a conservative bound of what each light can send to the shading
    /// point ([`LightSelector`]): zero only where the light provably sends nothing.
    #[default]
    Spatial,
}

impl LightSelection {
    /// The name in scene files.
    pub fn name(self) -> &'static str {
        match self {
            LightSelection::Power => "power",
            LightSelection::Spatial => "spatial",
        }
    }
}

/// The names of scene files (`power`, `spatial`); the error names the accepted values.
///
/// ```
/// use hashbeam::light::LightSelection;
/// assert_eq!("power".parse(), Ok(LightSelection::Power));
/// assert_eq!(
///     "bvh".parse::<LightSelection>(),
///     Err("expected power or spatial, found `bvh`".to_string())
/// );
/// ```
impl std::str::FromStr for LightSelection {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "power" => Ok(LightSelection::Power),
            "spatial" => Ok(LightSelection::Spatial),
            _ => Err(format!("expected power or spatial, found `{s}`")),
        }
    }
}

impl std::fmt::Display for LightSelection {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The point a light is chosen for: where the light is sampled from, the normal whose
/// `|cos|` weights the incident light (the shading normal of a surface; `None` in a
/// medium or at a sensor's virtual vertex: no cosine), and whether point and spot lights
/// are left out (they then contribute nothing and get no share).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LightContext {
    /// The shading point.
    pub p: Vec3,
    /// The normal of the cosine factor, `None` for no cosine.
    pub n: Option<Vec3>,
    /// Leave point and spot lights out.
    pub skip_positional: bool,
}

impl LightContext {
    /// A surface point: its position and shading normal (the cosine of next-event
    /// estimation is taken about `hit.ns`).
    #[inline]
    pub fn surface(hit: &crate::geometry::SurfaceHit) -> Self {
        Self {
            p: hit.p,
            n: Some(hit.ns),
            skip_positional: false,
        }
    }

    /// A point without a cosine factor (a medium, a sensor's virtual vertex).
    #[inline]
    pub fn point(p: Vec3) -> Self {
        Self {
            p,
            n: None,
            skip_positional: false,
        }
    }

    /// The same point with point and spot lights left out (`skip`) or not.
    #[inline]
    pub fn skipping_positional(self, skip: bool) -> Self {
        Self {
            skip_positional: skip,
            ..self
        }
    }
}

/// The floor of an emitter's direction factor away from its provable zero: rounding in
/// the cone arithmetic never zeroes a light that may contribute (1e-3 of the on-axis
/// bound; the estimator stays unbiased, a light near its zero is only over-weighted).
const CONE_FLOOR: f32 = 1e-3;

/// What bounds a light's contribution at a point (one per light, built once).
#[derive(Clone, Copy, Debug)]
enum LightBound {
    /// No power: never chosen.
    Dark,
    /// A point light: `I / d^2` (exact).
    Point { position: Vec3, intensity: f32 },
    /// A spot light: its intensity towards the point over `d^2` (exact, the same
    /// smooth falloff as [`Light::sample_li`]).
    Spot {
        position: Vec3,
        axis: Vec3,
        intensity: f32,
        cos_total: f32,
        cos_falloff_start: f32,
    },
    /// An emissive shape inside the sphere (`center`, `radius`) whose emitting normals
    /// lie in the cone (`axis`, `cos_o`): `intensity cos(theta') / d^2` with `theta'`
    /// the smallest angle between an emitting normal and a direction towards the point
    /// (pbrt-v4's `LightBounds::Importance`), zero beyond 90 degrees for one-sided
    /// shapes; `plane`: the offset `axis . x` of a flat one-sided shape, zero behind it.
    Shape {
        center: Vec3,
        radius: f32,
        axis: Vec3,
        cos_o: f32,
        sin_o: f32,
        two_sided: bool,
        plane: Option<(f32, f32)>,
        intensity: f32,
    },
    /// Directional and environment lights: a fixed share.
    Infinite,
}

/// `cos(max(0, a - b))` from the cosines and sines of `a` and `b` (angles in `[0, pi]`).
#[inline]
fn cos_sub_clamped(sin_a: f32, cos_a: f32, sin_b: f32, cos_b: f32) -> f32 {
    if cos_a > cos_b {
        1.0
    } else {
        cos_a * cos_b + sin_a * sin_b
    }
}

/// `sin(max(0, a - b))`, as [`cos_sub_clamped`].
#[inline]
fn sin_sub_clamped(sin_a: f32, cos_a: f32, sin_b: f32, cos_b: f32) -> f32 {
    if cos_a > cos_b {
        0.0
    } else {
        sin_a * cos_b - cos_a * sin_b
    }
}

#[inline]
fn safe_sqrt(x: f32) -> f32 {
    x.max(0.0).sqrt()
}

/// The cone of a shape's emitting normals: `(axis, cos_o, plane)`, `plane` the offset
/// `axis . x` and its rounding margin when the shape is flat (every normal the axis and
/// every vertex on the plane). A mesh's normal at a point is its triangle's normal
/// flipped towards the interpolated vertex normal (as `Shape::sample_prim` and hits
/// orient it): a triangle whose vertex normals disagree in sign contributes both signs.
fn normal_cone(shape: &Shape) -> (Vec3, f32, Option<(f32, f32)>) {
    let full = (Vec3::Z, -1.0, None);
    match shape {
        Shape::Sphere(_) => full,
        Shape::Disk(d) => {
            let off = d.normal.dot(d.center);
            let margin = 1e-4 * (d.center.abs().max_element() + d.radius);
            (d.normal, 1.0, Some((off, margin)))
        }
        Shape::Mesh(m) => {
            let mut normals = Vec::with_capacity(m.triangle_count());
            let mut sum = Vec3::ZERO;
            for i in 0..m.triangle_count() as u32 {
                let [a, b, c] = m.vertices(i);
                let cr = (b - a).cross(c - a);
                let n = cr.normalize_or_zero();
                if n == Vec3::ZERO {
                    continue;
                }
                let (mut pos, mut neg) = (m.normals.is_empty(), false);
                if !m.normals.is_empty() {
                    for &v in &m.indices[i as usize] {
                        let d = m.normals[v as usize].dot(n);
                        pos |= d >= 0.0;
                        neg |= d <= 0.0;
                    }
                }
                if pos {
                    normals.push(n);
                    sum += cr;
                }
                if neg {
                    normals.push(-n);
                    sum -= cr;
                }
            }
            let axis = sum.normalize_or_zero();
            if axis == Vec3::ZERO {
                return full;
            }
            let cos_o = normals
                .iter()
                .map(|n| n.dot(axis))
                .fold(1.0f32, f32::min)
                .clamp(-1.0, 1.0);
            if cos_o < 1.0 - 1e-5 {
                return (axis, cos_o, None);
            }
            let b = m.bounds();
            let scale = b.min.abs().max(b.max.abs()).max_element() + b.extent().length();
            let margin = 1e-4 * scale;
            let off = axis.dot(m.positions[m.indices[0][0] as usize]);
            let flat = m
                .indices
                .iter()
                .flatten()
                .all(|&v| (axis.dot(m.positions[v as usize]) - off).abs() <= margin);
            (axis, cos_o, flat.then_some((off, margin)))
        }
    }
}

impl LightBound {
    fn new(light: &Light, shapes: &[Shape]) -> Self {
        let power = light.power().average();
        if !(power.is_finite() && power > 0.0) {
            return LightBound::Dark;
        }
        match light {
            Light::Point {
                position,
                intensity,
            } => LightBound::Point {
                position: *position,
                intensity: intensity.average(),
            },
            Light::Spot {
                position,
                frame,
                intensity,
                cos_total,
                cos_falloff_start,
            } => LightBound::Spot {
                position: *position,
                axis: frame.n,
                intensity: intensity.average(),
                cos_total: *cos_total,
                cos_falloff_start: *cos_falloff_start,
            },
            Light::Area {
                shape,
                radiance,
                two_sided,
                area,
                ..
            } => {
                let s = &shapes[*shape as usize];
                let b = s.bounds();
                let (axis, cos_o, plane) = normal_cone(s);
                // the largest radiant intensity: L times the projected area, which is
                // the area for a flat shape, pi r^2 for a sphere, and a quarter of the
                // area on average for any convex shape (Cauchy)
                let projected = match s {
                    Shape::Sphere(sp) => PI * sp.radius * sp.radius,
                    _ if plane.is_some() => *area,
                    _ => *area / 4.0,
                };
                LightBound::Shape {
                    center: b.center(),
                    radius: b.extent().length() / 2.0,
                    axis,
                    cos_o,
                    sin_o: safe_sqrt(1.0 - cos_o * cos_o),
                    two_sided: *two_sided,
                    plane: if *two_sided { None } else { plane },
                    intensity: radiance.average() * projected,
                }
            }
            Light::Directional { .. } | Light::Environment(_) => LightBound::Infinite,
        }
    }

    /// The unnormalised selection weight of the light at `ctx` (0 for infinite lights,
    /// which get a fixed share).
    fn importance(&self, ctx: &LightContext) -> f64 {
        let p = ctx.p;
        match *self {
            LightBound::Dark | LightBound::Infinite => 0.0,
            LightBound::Point {
                position,
                intensity,
            } => {
                if ctx.skip_positional {
                    return 0.0;
                }
                Self::positional(position, p, ctx.n, |_| intensity)
            }
            LightBound::Spot {
                position,
                axis,
                intensity,
                cos_total,
                cos_falloff_start,
            } => {
                if ctx.skip_positional {
                    return 0.0;
                }
                Self::positional(position, p, ctx.n, |wi| {
                    intensity * smoothstep(cos_total, cos_falloff_start, (-wi).dot(axis))
                })
            }
            LightBound::Shape {
                center,
                radius,
                axis,
                cos_o,
                sin_o,
                two_sided,
                plane,
                intensity,
            } => {
                if let Some((off, margin)) = plane
                    && axis.dot(p) - off < -margin
                {
                    // behind a flat one-sided emitter
                    return 0.0;
                }
                let d = p - center;
                let dist_sq = d.length_squared();
                let r2 = radius * radius;
                // the cone of directions from the point to the bounding sphere
                let (sin_b, cos_b) = if dist_sq <= r2 {
                    (0.0, -1.0)
                } else {
                    let s2 = r2 / dist_sq;
                    (s2.sqrt(), safe_sqrt(1.0 - s2))
                };
                let wi = if dist_sq > 0.0 {
                    d / dist_sq.sqrt()
                } else {
                    Vec3::Z
                };
                // the emitting normals' smallest angle to a direction towards p
                let mut cos_w = axis.dot(wi);
                if two_sided {
                    cos_w = cos_w.abs();
                }
                let sin_w = safe_sqrt(1.0 - cos_w * cos_w);
                let cos_x = cos_sub_clamped(sin_w, cos_w, sin_o, cos_o);
                let sin_x = sin_sub_clamped(sin_w, cos_w, sin_o, cos_o);
                let cos_e = cos_sub_clamped(sin_x, cos_x, sin_b, cos_b);
                if cos_e <= -CONE_FLOOR {
                    return 0.0;
                }
                let mut f = cos_e.max(CONE_FLOOR);
                if let Some(n) = ctx.n {
                    // the largest |cos| at the point over the cone towards the light
                    let cos_i = n.dot(wi).abs();
                    let sin_i = safe_sqrt(1.0 - cos_i * cos_i);
                    f *= cos_sub_clamped(sin_i, cos_i, sin_b, cos_b).max(0.0);
                }
                intensity as f64 * f as f64 / dist_sq.max(r2) as f64
            }
        }
    }

    /// The unnormalised selection weight of a point or spot light for single
    /// scattering along the segment `ray.o + t ray.d`, `t` in `[0, len]` (`ray.d` unit):
    /// `I` times `\int dt / d(t)^2 = (theta_b - theta_a) / h` (the normalisation of
    /// equiangular sampling, exact for a point light; `h` the line's distance from the
    /// light, floored so that a light on the line keeps a finite weight); a spot's
    /// intensity is its largest over the segment's ends and the point nearest the light
    /// (not a bound: floored at [`CONE_FLOOR`] of the on-axis intensity, so no spot
    /// gets zero). 0 for every other light.
    fn segment_importance(&self, ray: &Ray, len: f32) -> f64 {
        let (position, intensity) = match *self {
            LightBound::Point {
                position,
                intensity,
            } => (position, intensity),
            LightBound::Spot {
                position,
                axis,
                intensity,
                cos_total,
                cos_falloff_start,
            } => {
                let delta = (position - ray.o).dot(ray.d);
                let end = if len.is_finite() { len } else { delta.max(0.0) };
                let f = [0.0, delta.clamp(0.0, end), end]
                    .into_iter()
                    .map(|t| {
                        let wi = (position - ray.at(t)).normalize_or_zero();
                        smoothstep(cos_total, cos_falloff_start, (-wi).dot(axis))
                    })
                    .fold(CONE_FLOOR, f32::max);
                (position, intensity * f)
            }
            _ => return 0.0,
        };
        if len.is_nan() || len <= 0.0 {
            return 0.0;
        }
        let delta = (position - ray.o).dot(ray.d) as f64;
        let h = ((position - ray.at(delta as f32)).length() as f64).max(1e-7);
        let theta_a = (-delta / h).atan();
        let theta_b = if len.is_finite() {
            ((len as f64 - delta) / h).atan()
        } else {
            std::f64::consts::FRAC_PI_2
        };
        intensity as f64 * ((theta_b - theta_a) / h).max(0.0)
    }

    /// `I(wi) |cos| / d^2` of a point or spot light at `position`, with the direction
    /// and distance computed as [`Light::sample_li`] computes them (the same zeros).
    #[inline]
    fn positional(position: Vec3, p: Vec3, n: Option<Vec3>, i: impl Fn(Vec3) -> f32) -> f64 {
        let d = position - p;
        let dist_sq = d.length_squared();
        if dist_sq == 0.0 {
            return 0.0;
        }
        let wi = d / dist_sq.sqrt();
        let cos = n.map_or(1.0, |n| wi.dot(n).abs());
        i(wi) as f64 * cos as f64 / dist_sq as f64
    }
}

/// Chooses the light next-event estimation samples at a point: by power
/// ([`LightSelection::Power`], a [`LightSampler`]), or in proportion to each light's
/// importance there ([`LightSelection::Spatial`]), after pbrt-v4's light BVH: point and
/// spot lights by their exact `I(w) |cos| / d^2` (zero outside a spot's cone), emissive
/// shapes by a conservative bound from their bounding sphere and the cone of their
/// emitting normals (zero behind a one-sided emitter), infinite lights (directional,
/// environment) with a fixed share `1 / (n_infinite + 1)` each (all of it where no
/// bounded light has importance). The bounded lights' share is the defensive mixture
/// `(1 - a) w_i / W + a P_i / P_c`, `w` the importances, `W` their sum, `P` the powers
/// and `P_c` the power of the lights with `w > 0` ([`DEFENSIVE_SHARE`]: a light's weight
/// is never more than `1 / a` times what selection by power gives it, while the lights
/// that cannot contribute keep probability 0). Every light that can contribute at a
/// point keeps a positive probability, so the estimator stays unbiased; MIS must
/// evaluate [`LightSelector::pmf`] at the same context as the sample.
///
/// The cost is a loop over the lights (two passes to sample, one for a pmf): one
/// light per `lights` entry and per emissive shape (a mesh is one light), a handful in
/// a scene file.
///
/// ```
/// use hashbeam::light::{Light, LightContext, LightSelection, LightSelector};
/// use hashbeam::math::{Frame, Vec3};
/// use hashbeam::spectrum::Rgb;
/// let spot = Light::Spot {
///     position: Vec3::new(0.0, 10.0, 0.0),
///     frame: Frame::from_normal(-Vec3::Y),
///     intensity: Rgb::splat(1000.0),
///     cos_total: 0.99,
///     cos_falloff_start: 0.995,
/// };
/// let lamp = Light::Point { position: Vec3::new(5.0, 1.0, 0.0), intensity: Rgb::WHITE };
/// let sel = LightSelector::new(&[spot, lamp], &[], LightSelection::Spatial);
/// // outside the spot's cone only the lamp is chosen
/// let outside = LightContext::point(Vec3::new(5.0, 0.0, 0.0));
/// assert_eq!((sel.pmf(&outside, 0), sel.pmf(&outside, 1)), (0.0, 1.0));
/// // under the spot, it takes nearly every sample
/// let inside = LightContext::point(Vec3::ZERO);
/// assert!(sel.pmf(&inside, 0) > 0.9);
/// assert_eq!(sel.sample(&inside, 0.5), Some((0, sel.pmf(&inside, 0))));
/// ```
#[derive(Clone, Debug, Default)]
pub struct LightSelector {
    mode: LightSelection,
    power: LightSampler,
    bounds: Vec<LightBound>,
    /// Mean-channel power of each bounded light (0 for dark and infinite lights).
    powers: Vec<f64>,
    /// Indices of the infinite lights with power.
    infinite: Vec<u32>,
    /// The share chosen by power among the lights with importance.
    defensive: f64,
}

/// The default share of the bounded lights' choice made by power among the lights with
/// positive importance at the point (a defensive mixture): no light that can contribute
/// gets less than this fraction of its probability under selection by power among
/// them, which bounds the weight of a light whose importance misjudges its
/// contribution (a bound knows no visibility: a lamp behind a wall still has one).
pub const DEFENSIVE_SHARE: f64 = 0.25;

/// Importances kept on the stack while sampling (more lights are evaluated twice).
const BUF: usize = 32;

impl LightSelector {
    /// A selector over `lights` (emissive shapes among `shapes`).
    pub fn new(lights: &[Light], shapes: &[Shape], mode: LightSelection) -> Self {
        let bounds: Vec<LightBound> = lights.iter().map(|l| LightBound::new(l, shapes)).collect();
        let infinite = bounds
            .iter()
            .enumerate()
            .filter(|(_, b)| matches!(b, LightBound::Infinite))
            .map(|(i, _)| i as u32)
            .collect();
        let powers = bounds
            .iter()
            .zip(lights)
            .map(|(b, l)| match b {
                LightBound::Dark | LightBound::Infinite => 0.0,
                _ => l.power().average() as f64,
            })
            .collect();
        Self {
            mode,
            power: LightSampler::new(lights),
            bounds,
            powers,
            infinite,
            defensive: DEFENSIVE_SHARE,
        }
    }

    /// The selection rule.
    pub fn mode(&self) -> LightSelection {
        self.mode
    }

    /// The unnormalised weight of light `i` at `ctx` under [`LightSelection::Spatial`]
    /// (0 for infinite lights, which get a fixed share; for tests and diagnostics).
    pub fn importance(&self, ctx: &LightContext, i: usize) -> f64 {
        self.bounds.get(i).map_or(0.0, |b| b.importance(ctx))
    }

    /// The share of the bounded lights' choice made by power among the lights with
    /// positive importance at the point ([`DEFENSIVE_SHARE`] by default): `a` in `[0, 1]`.
    pub fn with_defensive_share(mut self, a: f64) -> Self {
        self.defensive = a.clamp(0.0, 1.0);
        self
    }

    /// Sets the selection rule (the command line's `--light-selection` over the scene's
    /// `render.light_selection`); the bounds do not depend on it.
    pub fn set_mode(&mut self, mode: LightSelection) {
        self.mode = mode;
    }

    /// The importances `imp` of the bounded lights into `buf` (when they fit), their
    /// sum, and the summed power of those with positive importance.
    #[inline]
    fn totals(&self, imp: &impl Fn(&LightBound) -> f64, buf: &mut [f64; BUF]) -> (f64, f64) {
        let (mut w_sum, mut p_sum) = (0.0, 0.0);
        for (i, b) in self.bounds.iter().enumerate() {
            let w = imp(b);
            if let Some(x) = buf.get_mut(i) {
                *x = w;
            }
            if w > 0.0 {
                w_sum += w;
                p_sum += self.powers[i];
            }
        }
        (w_sum, p_sum)
    }

    /// Light `i`'s probability within the bounded lights' share: the mixture
    /// `(1 - a) w / W + a P / P_c` over the lights with positive importance.
    #[inline]
    fn mixture(&self, i: usize, w: f64, (w_sum, p_sum): (f64, f64)) -> f64 {
        if w <= 0.0 {
            return 0.0;
        }
        let a = self.defensive;
        (1.0 - a) * w / w_sum + a * self.powers[i] / p_sum
    }

    /// The share of the choice each of `n` infinite lights gets: `1 / (n + 1)`, or
    /// `1 / n` where no bounded light has importance.
    #[inline]
    fn infinite_share(n: usize, w_sum: f64) -> f64 {
        if n == 0 {
            0.0
        } else if w_sum > 0.0 {
            1.0 / (n as f64 + 1.0)
        } else {
            1.0 / n as f64
        }
    }

    /// Picks a light for `ctx` from the uniform number `u`: `(index, probability)`;
    /// `None` when no light can contribute there.
    pub fn sample(&self, ctx: &LightContext, u: f32) -> Option<(usize, f32)> {
        if self.mode == LightSelection::Power {
            return self.power.sample(u);
        }
        self.sample_by(&|b: &LightBound| b.importance(ctx), &self.infinite, u)
    }

    /// Probability that [`LightSelector::sample`] picks light `i` at `ctx`.
    pub fn pmf(&self, ctx: &LightContext, i: usize) -> f32 {
        if self.mode == LightSelection::Power {
            return self.power.pmf(i);
        }
        self.pmf_by(&|b: &LightBound| b.importance(ctx), &self.infinite, i)
    }

    /// Picks a point or spot light for single scattering along the medium segment
    /// `ray.o + t ray.d`, `t` in `[0, len]` (`ray.d` unit; the photon integrator's
    /// equiangular sampling): `(index, probability)`. By power
    /// ([`LightSelection::Power`]: among all lights, as [`LightSampler`]; a light that
    /// is not positional then gives nothing), or ([`LightSelection::Spatial`]) among the
    /// point and spot lights only, by the defensive mixture of [`LightSelector`] with
    /// the importance `I \int dt / d(t)^2` of each over the segment (the normalisation
    /// of equiangular sampling; a spot's intensity at the segment's ends and nearest
    /// point, never zero). The pmf is [`LightSelector::pmf_segment`].
    ///
    /// ```
    /// use hashbeam::light::{Light, LightSelection, LightSelector};
    /// use hashbeam::math::{Ray, Vec3};
    /// use hashbeam::spectrum::Rgb;
    /// let far_bright = Light::Point { position: Vec3::new(0.0, 100.0, 0.0), intensity: Rgb::splat(1000.0) };
    /// let near_dim = Light::Point { position: Vec3::new(0.0, 1.0, 0.0), intensity: Rgb::splat(1.0) };
    /// let sel = LightSelector::new(&[far_bright, near_dim], &[], LightSelection::Spatial);
    /// let ray = Ray::new(Vec3::new(-1.0, 0.0, 0.0), Vec3::X);
    /// // along a short segment under the dim lamp, the lamp gives more light: it gets
    /// // more than the half that its 1/1001 of the power would give it
    /// let p = sel.pmf_segment(&ray, 2.0, 1);
    /// assert!(p > 0.5 && (p + sel.pmf_segment(&ray, 2.0, 0) - 1.0).abs() < 1e-6);
    /// assert_eq!(sel.sample_segment(&ray, 2.0, 0.999).map(|s| s.0), Some(1));
    /// ```
    pub fn sample_segment(&self, ray: &Ray, len: f32, u: f32) -> Option<(usize, f32)> {
        if self.mode == LightSelection::Power {
            return self.power.sample(u);
        }
        self.sample_by(&|b: &LightBound| b.segment_importance(ray, len), &[], u)
    }

    /// Probability that [`LightSelector::sample_segment`] picks light `i` for the
    /// segment.
    pub fn pmf_segment(&self, ray: &Ray, len: f32, i: usize) -> f32 {
        if self.mode == LightSelection::Power {
            return self.power.pmf(i);
        }
        self.pmf_by(&|b: &LightBound| b.segment_importance(ray, len), &[], i)
    }

    /// The spatial choice by the importances `imp` of the bounded lights, the
    /// `infinite` lights each with their fixed share: the one sampling loop.
    fn sample_by(
        &self,
        imp: &impl Fn(&LightBound) -> f64,
        infinite: &[u32],
        u: f32,
    ) -> Option<(usize, f32)> {
        let mut buf = [0.0; BUF];
        let totals = self.totals(imp, &mut buf);
        let n_inf = infinite.len();
        let inf = Self::infinite_share(n_inf, totals.0);
        let u = u as f64;
        if u < inf * n_inf as f64 {
            let k = ((u / inf) as usize).min(n_inf - 1);
            return Some((infinite[k] as usize, inf as f32));
        }
        if totals.0 <= 0.0 {
            return None;
        }
        let bounded = 1.0 - inf * n_inf as f64;
        let target = ((u - inf * n_inf as f64) / bounded).min(1.0);
        let mut acc = 0.0;
        let mut last = None;
        for (i, b) in self.bounds.iter().enumerate() {
            let w = buf.get(i).copied().unwrap_or_else(|| imp(b));
            let m = self.mixture(i, w, totals);
            if m <= 0.0 {
                continue;
            }
            acc += m;
            last = Some((i, m));
            if acc > target {
                break;
            }
        }
        last.map(|(i, m)| (i, (bounded * m) as f32))
    }

    /// The probability that [`LightSelector::sample_by`] picks light `i`.
    fn pmf_by(&self, imp: &impl Fn(&LightBound) -> f64, infinite: &[u32], i: usize) -> f32 {
        let Some(b) = self.bounds.get(i) else {
            return 0.0;
        };
        let mut buf = [0.0; BUF];
        let totals = self.totals(imp, &mut buf);
        let inf = Self::infinite_share(infinite.len(), totals.0);
        if matches!(b, LightBound::Infinite) {
            return if infinite.contains(&(i as u32)) {
                inf as f32
            } else {
                0.0
            };
        }
        if totals.0 <= 0.0 {
            return 0.0;
        }
        let bounded = 1.0 - inf * infinite.len() as f64;
        let w = buf.get(i).copied().unwrap_or_else(|| imp(b));
        (bounded * self.mixture(i, w, totals)) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{Disk, TriangleMesh};
    use crate::sampling::Rng;

    #[test]
    fn sampler_is_proportional_to_power() {
        let lights = vec![
            Light::Point {
                position: Vec3::ZERO,
                intensity: Rgb::splat(1.0),
            },
            Light::Point {
                position: Vec3::ZERO,
                intensity: Rgb::BLACK,
            },
            Light::Point {
                position: Vec3::ZERO,
                intensity: Rgb::splat(3.0),
            },
        ];
        let s = LightSampler::new(&lights);
        assert!((s.pmf(0) - 0.25).abs() < 1e-6 && s.pmf(1) == 0.0);
        assert_eq!(s.sample(0.1).unwrap().0, 0);
        assert_eq!(s.sample(0.25).unwrap().0, 2);
        assert_eq!(s.sample(0.999_999).unwrap().0, 2);
    }

    /// A mixed light set for the selector's tests: a narrow spot, a point light, a
    /// one-sided disk facing down, a two-sided quad, a one-sided sphere, a dark light,
    /// and optionally a directional light and a constant sky.
    fn selector_lights(infinite: bool) -> (Vec<Light>, Vec<Shape>) {
        let shapes = vec![
            Shape::Disk(Disk {
                center: Vec3::new(1.0, 3.0, 0.0),
                normal: -Vec3::Y,
                radius: 0.3,
            }),
            Shape::Mesh(TriangleMesh::quad(
                Vec3::new(-2.0, 0.5, -1.0),
                Vec3::new(0.0, 1.0, 0.0),
                Vec3::new(0.0, 0.0, 1.5),
            )),
            Shape::Sphere(Sphere {
                center: Vec3::new(0.0, 1.0, 2.0),
                radius: 0.2,
            }),
        ];
        let mut lights = vec![
            Light::Spot {
                position: Vec3::new(0.0, 10.0, 0.0),
                frame: Frame::from_normal(-Vec3::Y),
                intensity: Rgb::splat(500.0),
                cos_total: 0.995,
                cos_falloff_start: 0.998,
            },
            Light::Point {
                position: Vec3::new(2.0, 2.0, 2.0),
                intensity: Rgb::new(1.0, 2.0, 3.0),
            },
            Light::area(&shapes, 0, Rgb::splat(4.0), false),
            Light::area(&shapes, 1, Rgb::splat(0.5), true),
            Light::area(&shapes, 2, Rgb::splat(2.0), false),
            Light::Point {
                position: Vec3::ZERO,
                intensity: Rgb::BLACK,
            },
        ];
        if infinite {
            lights.push(Light::Directional {
                direction: Vec3::new(0.3, -1.0, 0.1).normalize(),
                irradiance: Rgb::splat(2.0),
                center: Vec3::ZERO,
                radius: 10.0,
            });
            let mut env = Environment::constant(Rgb::splat(0.2));
            env.set_bounds(Vec3::ZERO, 10.0);
            lights.push(Light::Environment(Box::new(env)));
        }
        (lights, shapes)
    }

    /// Random shading contexts in a box around the lights: half with a random normal
    /// (surfaces), half without (media); a quarter leave point and spot lights out.
    fn random_contexts(n: usize, seed: u64) -> Vec<LightContext> {
        let mut rng = Rng::keyed(&[seed]);
        (0..n)
            .map(|_| {
                let u = rng.uniform2();
                let p = Vec3::new(8.0 * u.x - 4.0, 12.0 * u.y - 2.0, 8.0 * rng.uniform() - 4.0);
                let n = (rng.uniform() < 0.5).then(|| uniform_sphere(rng.uniform2()));
                LightContext {
                    p,
                    n,
                    skip_positional: rng.uniform() < 0.25,
                }
            })
            .collect()
    }

    /// The spatial pmf sums to 1 (to f32 rounding) wherever some light has importance
    /// (everywhere when there are infinite lights), to 0 elsewhere; the dark light is never
    /// chosen; and `sample` over a stratified grid of `u` picks each light with the
    /// frequency `pmf` gives (exact up to the grid's resolution), returning that pmf.
    #[test]
    fn spatial_pmf_sums_to_one_and_matches_sampling() {
        for infinite in [false, true] {
            let (lights, shapes) = selector_lights(infinite);
            let sel = LightSelector::new(&lights, &shapes, LightSelection::Spatial);
            for (k, ctx) in random_contexts(2000, 3).iter().enumerate() {
                let pmf: Vec<f32> = (0..lights.len()).map(|i| sel.pmf(ctx, i)).collect();
                let sum: f64 = pmf.iter().map(|&x| x as f64).sum();
                let any = (0..lights.len()).any(|i| sel.importance(ctx, i) > 0.0);
                if infinite || any {
                    assert!((sum - 1.0).abs() < 1e-5, "{ctx:?}: sum {sum}");
                } else {
                    assert_eq!(sum, 0.0);
                    assert_eq!(sel.sample(ctx, 0.5), None);
                }
                assert_eq!(pmf[5], 0.0, "the dark light");
                // the defensive floor: at least a share of selection by power among the
                // lights with importance
                let bounded = |i: usize| {
                    !matches!(lights[i], Light::Directional { .. } | Light::Environment(_))
                };
                let contributing: Vec<usize> = (0..lights.len())
                    .filter(|&i| bounded(i) && sel.importance(ctx, i) > 0.0)
                    .collect();
                let p_c: f64 = contributing
                    .iter()
                    .map(|&i| lights[i].power().average() as f64)
                    .sum();
                let share: f64 = 1.0
                    - (0..lights.len())
                        .filter(|&i| !bounded(i))
                        .map(|i| pmf[i] as f64)
                        .sum::<f64>();
                for &i in &contributing {
                    let floor = share * DEFENSIVE_SHARE * lights[i].power().average() as f64 / p_c;
                    assert!(
                        pmf[i] as f64 >= floor * (1.0 - 1e-5),
                        "{i}: {} < {floor}",
                        pmf[i]
                    );
                }
                if ctx.skip_positional {
                    assert_eq!((pmf[0], pmf[1]), (0.0, 0.0));
                }
                if k % 50 == 0 {
                    let n = 20_000;
                    let mut count = vec![0usize; lights.len()];
                    for j in 0..n {
                        let u = (j as f32 + 0.5) / n as f32;
                        if let Some((i, p)) = sel.sample(ctx, u) {
                            assert_eq!(p, pmf[i]);
                            count[i] += 1;
                        }
                    }
                    for (c, p) in count.iter().zip(&pmf) {
                        let f = *c as f32 / n as f32;
                        assert!((f - p).abs() <= 2.0 / n as f32 + 1e-5, "{f} vs {p}");
                    }
                }
            }
        }
        // where nothing can contribute: above the downward disk (behind it) and outside
        // the spot's cone, with only those two lights
        let (lights, shapes) = selector_lights(false);
        let sel = LightSelector::new(&lights[..3], &shapes, LightSelection::Spatial);
        let ctx = LightContext::point(Vec3::new(3.0, 3.5, 0.0));
        assert_eq!((sel.pmf(&ctx, 0), sel.pmf(&ctx, 2)), (0.0, 0.0));
        assert!(sel.pmf(&ctx, 1) == 1.0 && sel.sample(&ctx, 0.3) == Some((1, 1.0)));
        let ctx = ctx.skipping_positional(true);
        assert_eq!(sel.sample(&ctx, 0.3), None);
        assert_eq!((0..3).map(|i| sel.pmf(&ctx, i)).sum::<f32>(), 0.0);
    }

    /// Selection by power is the old `LightSampler`, independent of the point.
    #[test]
    fn power_selection_is_the_power_sampler() {
        let (lights, shapes) = selector_lights(true);
        let sel = LightSelector::new(&lights, &shapes, LightSelection::Power);
        let power = LightSampler::new(&lights);
        for ctx in random_contexts(100, 4) {
            for i in 0..lights.len() {
                assert_eq!(sel.pmf(&ctx, i), power.pmf(i));
            }
            for j in 0..100 {
                let u = j as f32 / 100.0;
                assert_eq!(sel.sample(&ctx, u), power.sample(u));
            }
        }
    }

    /// Light sampling of an area light estimates its solid angle: the mean of `1 / pdf`
    /// over samples from a point under a disk is the subtended solid angle
    /// `2 pi (1 - h / sqrt(h^2 + R^2))` (closed form); the estimator's standard deviation
    /// is bounded by the spread of `1 / pdf` and the test allows 5 sigma.
    #[test]
    fn area_pdf_matches_solid_angle() {
        let (h, r) = (1.0f32, 0.7f32);
        let shapes = vec![Shape::Disk(Disk {
            center: Vec3::new(0.0, h, 0.0),
            normal: -Vec3::Y,
            radius: r,
        })];
        let l = Light::area(&shapes, 0, Rgb::WHITE, false);
        let mut rng = Rng::keyed(&[17]);
        let n = 200_000;
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..n {
            let ls = l.sample_li(&shapes, Vec3::ZERO, rng.uniform2()).unwrap();
            let x = 1.0 / ls.pdf as f64;
            s1 += x;
            s2 += x * x;
            // pdf_li agrees with the sample's pdf
            let pl = l.pdf_li(&shapes, Vec3::ZERO, ls.wi * ls.dist, -Vec3::Y);
            assert!((pl - ls.pdf).abs() <= 1e-3 * ls.pdf);
        }
        let mean = s1 / n as f64;
        let sd = ((s2 / n as f64 - mean * mean) / n as f64).sqrt();
        let want = 2.0 * std::f64::consts::PI * (1.0 - h as f64 / ((h * h + r * r) as f64).sqrt());
        assert!((mean - want).abs() < 5.0 * sd, "{mean} vs {want} (sd {sd})");
    }

    /// Cone sampling of a sphere light: `1 / pdf` is the subtended solid angle
    /// `2 pi (1 - sqrt(1 - (R / d)^2))` for every sample (the pdf is constant), the points
    /// lie on the sphere's visible cap, and `pdf_li` agrees.
    #[test]
    fn sphere_cone_sampling() {
        let c = Vec3::new(0.0, 0.0, 3.0);
        let shapes = vec![Shape::Sphere(Sphere {
            center: c,
            radius: 1.0,
        })];
        let l = Light::area(&shapes, 0, Rgb::WHITE, false);
        let want = 2.0 * PI * (1.0 - (1.0f32 - 1.0 / 9.0).sqrt());
        let mut rng = Rng::keyed(&[23]);
        let mut mean_dir = Vec3::ZERO;
        for _ in 0..10_000 {
            let ls = l.sample_li(&shapes, Vec3::ZERO, rng.uniform2()).unwrap();
            assert!((1.0 / ls.pdf - want).abs() < 1e-4 * want);
            let pl = ls.wi * ls.dist;
            assert!(((pl - c).length() - 1.0).abs() < 1e-4);
            assert!((pl - c).dot(-ls.wi) > -1e-4, "point not on the visible cap");
            let n = (pl - c).normalize();
            assert_eq!(l.pdf_li(&shapes, Vec3::ZERO, pl, n), ls.pdf);
            mean_dir += ls.wi;
        }
        // uniform in the cone: the mean direction is the axis, |mean| = (1 + cos_max) / 2
        let m = mean_dir / 10_000.0;
        let cos_max = (1.0f32 - 1.0 / 9.0).sqrt();
        assert!(m.normalize().dot(Vec3::Z) > 0.9999);
        assert!((m.length() - (1.0 + cos_max) / 2.0).abs() < 2e-3);
    }

    /// Emission from a one-sided quad: the mean power weight is the light's power.
    #[test]
    fn emission_weight_is_power() {
        let shapes = vec![Shape::Mesh(TriangleMesh::quad(
            Vec3::ZERO,
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(0.0, 0.0, 1.5),
        ))];
        for two_sided in [false, true] {
            let l = Light::area(&shapes, 0, Rgb::new(1.0, 2.0, 3.0), two_sided);
            let mut rng = Rng::keyed(&[5]);
            let e = l
                .sample_emission(&shapes, rng.uniform2(), rng.uniform2())
                .unwrap();
            // cosine-weighted directions make the weight constant
            assert!((e.power - l.power()).max_channel().abs() < 1e-3 * l.power().max_channel());
        }
    }
}
