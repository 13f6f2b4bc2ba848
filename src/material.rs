//! Surface materials (a closed set): Lambertian diffuse, perfect mirror, smooth
//! dielectric, and the null interface of a medium boundary.
//!
//! # Contract
//!
//! Directions are world-space unit vectors pointing away from the surface: `wo` towards
//! the viewer (camera paths) or back along the photon's incoming path, `wi` the sampled
//! or evaluated other direction. A BSDF value `f` is used as `f |wi . ns| / pdf`.
//!
//! * [`Material::sample`] takes uniform numbers and returns `Option<BsdfSample>`; `None`
//!   means the path ends (absorbed, or the sampled direction falls on the wrong side of
//!   the geometric normal).
//! * [`Material::eval`] / [`Material::pdf`] give the value and solid-angle density of
//!   the non-delta lobes (zero for mirrors, dielectrics and null).
//!
//! Reflection versus transmission is decided by the geometric normal `ng`; cosines use
//! the shading normal `ns` (pbrt's convention). [`TransportMode`] selects the adjoint:
//! camera paths carry radiance (`Radiance`: refraction scales by `1 / eta^2`, shading
//! normals are used as they are); photons carry importance-weighted power
//! (`Importance`: no `eta^2` scaling, and the shading-normal correction
//! `|wo.ns| |wi.ng| / (|wo.ng| |wi.ns|)` keeps the BSDF symmetric, Veach 1997 ch. 5).
//!
//! | material | parameter | unit | default |
//! |---|---|---|---|
//! | diffuse | `albedo` RGB in `[0, 1]` | - | 0.5 |
//! | mirror | `reflectance` RGB in `[0, 1]` | - | 1 |
//! | dielectric | `ior` (inside / outside), `tint` RGB in `[0, 1]` per transmission | - | 1.5, 1 |
//! | null | - | - | - |

use crate::geometry::SurfaceHit;
use crate::math::{Frame, Vec2, Vec3};
use crate::sampling::cosine_hemisphere;
use crate::spectrum::Rgb;
use std::f32::consts::FRAC_1_PI;

/// Which quantity a path carries (selects the adjoint BSDF).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TransportMode {
    /// Camera paths: radiance.
    Radiance,
    /// Light paths (photons): importance / power.
    Importance,
}

/// A sampled direction.
#[derive(Clone, Copy, Debug)]
pub struct BsdfSample {
    /// Sampled direction (unit, away from the surface).
    pub wi: Vec3,
    /// BSDF value (for delta lobes, the value that makes `f |cos| / pdf` the weight).
    pub f: Rgb,
    /// Solid-angle pdf (for delta lobes: the discrete probability of the lobe).
    pub pdf: f32,
    /// True for a delta lobe (mirror, refraction, null pass-through).
    pub is_specular: bool,
    /// True when `wi` is on the other side of the surface than `wo`.
    pub is_transmission: bool,
    /// Relative index of refraction of a transmission (`eta_t / eta_i`; 1 otherwise);
    /// the integrator's Russian roulette divides the path weight by `eta^2` history.
    pub eta: f32,
}

/// A surface material.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    /// Lambertian reflector.
    Diffuse {
        /// Hemispherical reflectance.
        albedo: Rgb,
    },
    /// Perfect specular reflector.
    Mirror {
        /// Reflectance.
        reflectance: Rgb,
    },
    /// Smooth dielectric interface (glass, water, acrylic): Fresnel reflection and
    /// refraction, total internal reflection.
    Dielectric {
        /// Index of refraction of the inside relative to the outside.
        ior: f32,
        /// Transmission colour applied at every refraction through the surface.
        tint: Rgb,
    },
    /// Invisible boundary: rays pass unchanged; only the medium changes.
    Null,
}

/// Unpolarised Fresnel reflectance of a dielectric interface. `cos_i` is the cosine of
/// the incident direction with the normal on the outside; `eta` is inside / outside.
/// A negative `cos_i` means the incident direction is inside.
#[inline]
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> f32 {
    let (cos_i, eta) = if cos_i < 0.0 {
        (-cos_i, 1.0 / eta)
    } else {
        (cos_i, eta)
    };
    let cos_i = cos_i.min(1.0);
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).max(0.0).sqrt();
    let r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    0.5 * (r_parl * r_parl + r_perp * r_perp)
}

/// Refracts `wo` (unit, on the side of the unit normal `n`) through an interface with
/// relative index `eta = eta_t / eta_i`; `None` on total internal reflection.
#[inline]
pub fn refract(wo: Vec3, n: Vec3, eta: f32) -> Option<Vec3> {
    let cos_i = wo.dot(n);
    let sin2_i = (1.0 - cos_i * cos_i).max(0.0);
    let sin2_t = sin2_i / (eta * eta);
    if sin2_t >= 1.0 {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    Some(-wo / eta + n * (cos_i / eta - cos_t))
}

/// Mirror reflection of `wo` about `n`.
#[inline]
pub fn reflect(wo: Vec3, n: Vec3) -> Vec3 {
    -wo + n * (2.0 * wo.dot(n))
}

/// The shading-normal correction of the adjoint BSDF for photons.
#[inline]
fn adjoint_correction(wo: Vec3, wi: Vec3, hit: &SurfaceHit) -> f32 {
    let num = wo.dot(hit.ns).abs() * wi.dot(hit.ng).abs();
    let den = wo.dot(hit.ng).abs() * wi.dot(hit.ns).abs();
    if den == 0.0 { 0.0 } else { num / den }
}

impl Material {
    /// True when every lobe is a delta distribution (no light-sampling at this surface).
    #[inline]
    pub fn is_specular(&self) -> bool {
        !matches!(self, Material::Diffuse { .. })
    }

    /// True for the null interface.
    #[inline]
    pub fn is_null(&self) -> bool {
        matches!(self, Material::Null)
    }

    /// BSDF value of the non-delta lobes for the pair `(wo, wi)`.
    pub fn eval(&self, wo: Vec3, wi: Vec3, hit: &SurfaceHit, mode: TransportMode) -> Rgb {
        match self {
            Material::Diffuse { albedo } => {
                let (og, ig) = (wo.dot(hit.ng), wi.dot(hit.ng));
                let (os, is) = (wo.dot(hit.ns), wi.dot(hit.ns));
                if og * ig <= 0.0 || os * is <= 0.0 {
                    return Rgb::BLACK;
                }
                let f = *albedo * FRAC_1_PI;
                match mode {
                    TransportMode::Radiance => f,
                    TransportMode::Importance => f * adjoint_correction(wo, wi, hit),
                }
            }
            _ => Rgb::BLACK,
        }
    }

    /// Solid-angle pdf with which [`Material::sample`] returns `wi` from a non-delta lobe.
    pub fn pdf(&self, wo: Vec3, wi: Vec3, hit: &SurfaceHit) -> f32 {
        match self {
            Material::Diffuse { .. } => {
                let (og, ig) = (wo.dot(hit.ng), wi.dot(hit.ng));
                let (os, is) = (wo.dot(hit.ns), wi.dot(hit.ns));
                if og * ig <= 0.0 || os * is <= 0.0 {
                    return 0.0;
                }
                is.abs() * FRAC_1_PI
            }
            _ => 0.0,
        }
    }

    /// Samples `wi` from uniform numbers `u_lobe` (lobe choice) and `u` (direction).
    pub fn sample(
        &self,
        wo: Vec3,
        hit: &SurfaceHit,
        u_lobe: f32,
        u: Vec2,
        mode: TransportMode,
    ) -> Option<BsdfSample> {
        let ns = hit.ns;
        let ng = hit.ng;
        match self {
            Material::Diffuse { albedo } => {
                let side = if wo.dot(ns) < 0.0 { -ns } else { ns };
                let local = cosine_hemisphere(u);
                if local.z <= 0.0 {
                    return None;
                }
                let wi = Frame::from_normal(side).to_world(local);
                if wi.dot(ng) * wo.dot(ng) <= 0.0 {
                    return None;
                }
                let f = *albedo * FRAC_1_PI;
                let f = match mode {
                    TransportMode::Radiance => f,
                    TransportMode::Importance => f * adjoint_correction(wo, wi, hit),
                };
                Some(BsdfSample {
                    wi,
                    f,
                    pdf: local.z * FRAC_1_PI,
                    is_specular: false,
                    is_transmission: false,
                    eta: 1.0,
                })
            }
            Material::Mirror { reflectance } => {
                let wi = reflect(wo, ns);
                let cos = wi.dot(ns).abs();
                if cos == 0.0 || wi.dot(ng) * wo.dot(ng) <= 0.0 {
                    return None;
                }
                let mut f = *reflectance / cos;
                if mode == TransportMode::Importance {
                    f *= adjoint_correction(wo, wi, hit);
                }
                Some(BsdfSample {
                    wi,
                    f,
                    pdf: 1.0,
                    is_specular: true,
                    is_transmission: false,
                    eta: 1.0,
                })
            }
            Material::Dielectric { ior, tint } => {
                let cos_o = wo.dot(ns);
                let fr = fresnel_dielectric(cos_o, *ior);
                if u_lobe < fr {
                    // reflection
                    let wi = reflect(wo, ns);
                    let cos = wi.dot(ns).abs();
                    if cos == 0.0 || wi.dot(ng) * wo.dot(ng) <= 0.0 {
                        return None;
                    }
                    let mut f = Rgb::splat(fr / cos);
                    if mode == TransportMode::Importance {
                        f *= adjoint_correction(wo, wi, hit);
                    }
                    return Some(BsdfSample {
                        wi,
                        f,
                        pdf: fr,
                        is_specular: true,
                        is_transmission: false,
                        eta: 1.0,
                    });
                }
                // refraction: relative index seen from wo's side
                let (n, etap) = if cos_o >= 0.0 {
                    (ns, *ior)
                } else {
                    (-ns, 1.0 / *ior)
                };
                let wi = refract(wo, n, etap)?;
                let cos = wi.dot(ns).abs();
                if cos == 0.0 || wi.dot(ng) * wo.dot(ng) >= 0.0 {
                    return None;
                }
                let t = 1.0 - fr;
                let mut f = *tint * (t / cos);
                match mode {
                    TransportMode::Radiance => f /= etap * etap,
                    TransportMode::Importance => f *= adjoint_correction(wo, wi, hit),
                }
                Some(BsdfSample {
                    wi,
                    f,
                    pdf: t,
                    is_specular: true,
                    is_transmission: true,
                    eta: etap,
                })
            }
            Material::Null => {
                let wi = -wo;
                let cos = wi.dot(ns).abs();
                if cos == 0.0 {
                    return None;
                }
                Some(BsdfSample {
                    wi,
                    f: Rgb::splat(1.0 / cos),
                    pdf: 1.0,
                    is_specular: true,
                    is_transmission: true,
                    eta: 1.0,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec2;
    use crate::sampling::Rng;

    fn flat_hit() -> SurfaceHit {
        SurfaceHit {
            t: 1.0,
            p: Vec3::ZERO,
            err: Vec3::ZERO,
            ng: Vec3::Z,
            ns: Vec3::Z,
            uv: Vec2::ZERO,
            shape: 0,
            prim: 0,
            front_face: true,
        }
    }

    #[test]
    fn fresnel_limits() {
        // normal incidence: ((n - 1) / (n + 1))^2
        let r0 = ((1.5f32 - 1.0) / 2.5).powi(2);
        assert!((fresnel_dielectric(1.0, 1.5) - r0).abs() < 1e-6);
        assert!((fresnel_dielectric(-1.0, 1.5) - r0).abs() < 1e-6);
        // total internal reflection beyond the critical angle (from inside)
        let crit = (1.0f32 / 1.5).asin();
        assert_eq!(fresnel_dielectric(-(crit + 0.01).cos(), 1.5), 1.0);
        assert!(fresnel_dielectric(-(crit - 0.01).cos(), 1.5) < 1.0);
        // grazing incidence reflects everything
        assert!(fresnel_dielectric(1e-4, 1.5) > 0.99);
    }

    #[test]
    fn refraction_obeys_snell() {
        let wo = Vec3::new(0.6, 0.0, 0.8);
        let wt = refract(wo, Vec3::Z, 1.5).unwrap();
        assert!((wt.length() - 1.0).abs() < 1e-5);
        let sin_i = 0.6f32;
        let sin_t = (wt.x * wt.x + wt.y * wt.y).sqrt();
        assert!((sin_i - 1.5 * sin_t).abs() < 1e-5);
        assert!(wt.z < 0.0 && wt.x < 0.0);
    }

    /// Diffuse sampling is consistent with eval and pdf, and its weight estimates the
    /// albedo (a Monte Carlo estimate with a deterministic answer: f cos / pdf = albedo).
    #[test]
    fn diffuse_sample_matches_eval() {
        let m = Material::Diffuse {
            albedo: Rgb::new(0.2, 0.5, 0.9),
        };
        let hit = flat_hit();
        let wo = Vec3::new(0.3, -0.2, 0.9).normalize();
        let mut r = Rng::keyed(&[3]);
        for _ in 0..1000 {
            let s = m
                .sample(wo, &hit, r.uniform(), r.uniform2(), TransportMode::Radiance)
                .unwrap();
            let f = m.eval(wo, s.wi, &hit, TransportMode::Radiance);
            assert!((f - s.f).max_channel().abs() < 1e-6);
            assert!((m.pdf(wo, s.wi, &hit) - s.pdf).abs() < 1e-5);
            let w = s.f * s.wi.dot(hit.ns).abs() / s.pdf;
            assert!((w - Rgb::new(0.2, 0.5, 0.9)).max_channel().abs() < 1e-4);
        }
    }

    /// A dielectric conserves energy: the expected weight of reflection plus refraction,
    /// with the radiance scaling undone (eta^2), is the tint-free unity.
    #[test]
    fn dielectric_weights_sum_to_one() {
        let m = Material::Dielectric {
            ior: 1.5,
            tint: Rgb::WHITE,
        };
        let hit = flat_hit();
        for wo in [
            Vec3::new(0.0, 0.0, 1.0),
            Vec3::new(0.5, 0.0, 0.866),
            Vec3::new(0.5, 0.0, -0.866),
            Vec3::new(0.9, 0.0, -0.436),
        ] {
            let wo = wo.normalize();
            // expectation over the lobe choice: Fresnel-weighted sum of both lobes
            let fr = fresnel_dielectric(wo.dot(hit.ns), 1.5);
            let weight = |u_lobe: f32| {
                let s = m
                    .sample(wo, &hit, u_lobe, Vec2::ZERO, TransportMode::Radiance)
                    .unwrap();
                let mut w = s.f.r * s.wi.dot(hit.ns).abs() / s.pdf;
                if s.is_transmission {
                    w *= s.eta * s.eta;
                }
                (w, s.is_transmission)
            };
            let (w_r, t_r) = weight(0.0);
            assert!(!t_r);
            let mut total = fr * w_r;
            if fr < 1.0 {
                let (w_t, t_t) = weight(fr + (1.0 - fr) * 0.5);
                assert!(t_t);
                total += (1.0 - fr) * w_t;
            }
            assert!((total - 1.0).abs() < 1e-5, "wo {wo}: {total}");
        }
    }
}
