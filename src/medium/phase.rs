//! Phase functions: isotropic and Henyey-Greenstein.
//!
//! # Direction convention
//! Both `wo` and `wi` are unit vectors pointing **away** from the scattering point
//! (pbrt's convention): for a camera path `wo = -ray.d` points back towards the camera
//! and `wi` towards where light comes from; for a photon `wo = -photon.d` points back
//! where the photon came from and `wi` is its new direction of travel. The *scattering
//! angle* `theta` is the angle between the propagation directions before and after
//! scattering, so
//!
//! `cos(theta) = mu = -dot(wo, wi)`,
//!
//! and `p_HG(mu) = (1 - g^2) / (4 pi (1 + g^2 - 2 g mu)^(3/2))`: `g > 0` scatters forward
//! (`wi` close to `-wo`), and the mean of `mu` under sampling is exactly `g`
//! (tested). Phase functions are normalised to 1 over the sphere (isotropic `1 / (4 pi)`)
//! and reciprocal (`eval(wo, wi) == eval(wi, wo)`).
//!
//! | variant | parameter | unit | range | default |
//! |---|---|---|---|---|
//! | `Isotropic` | - | - | - | - |
//! | `HenyeyGreenstein` | `g`, mean cosine of the scattering angle | - | `(-1, 1)` | - |

use crate::error::{Error, Result};
use crate::math::{Frame, Vec2, Vec3};
use std::f32::consts::PI;

/// Below this `|g|` Henyey-Greenstein is sampled as isotropic (the inverse CDF divides
/// by `g`); the pdf stays the exact HG pdf.
const G_ISOTROPIC: f32 = 1e-3;

/// A phase function (closed set; dispatched by `match`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Phase {
    /// Uniform over the sphere: `1 / (4 pi)`.
    Isotropic,
    /// Henyey-Greenstein with mean cosine `g` in `(-1, 1)`; construct with
    /// [`Phase::henyey_greenstein`] to validate `g`.
    HenyeyGreenstein {
        /// Mean cosine of the scattering angle (`> 0` forward).
        g: f32,
    },
}

/// A sampled incident direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseSample {
    /// Sampled direction, pointing away from the scattering point.
    pub wi: Vec3,
    /// Phase function value `p(wo, wi)` (per steradian).
    pub value: f32,
    /// Solid-angle pdf of `wi` (equal to `value`: sampling is exact).
    pub pdf: f32,
}

impl Phase {
    /// Henyey-Greenstein with mean cosine `g`.
    ///
    /// # Errors
    /// [`Error::Invalid`] (field `g`) unless `g` is finite and `|g| < 1`.
    pub fn henyey_greenstein(g: f32) -> Result<Phase> {
        let p = Phase::HenyeyGreenstein { g };
        p.validate()?;
        Ok(p)
    }

    /// Checks the parameters (for values built directly as enum literals).
    ///
    /// # Errors
    /// [`Error::Invalid`] (field `g`) unless `g` is finite and `|g| < 1`.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Phase::Isotropic => Ok(()),
            Phase::HenyeyGreenstein { g } => {
                if g.is_finite() && g.abs() < 1.0 {
                    Ok(())
                } else {
                    Err(Error::invalid("", "g", "a number in (-1, 1)", g))
                }
            }
        }
    }

    /// Mean cosine of the scattering angle.
    pub fn mean_cosine(&self) -> f32 {
        match *self {
            Phase::Isotropic => 0.0,
            Phase::HenyeyGreenstein { g } => g,
        }
    }

    /// Phase function value for the pair `(wo, wi)` (both away from the point).
    #[inline]
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> f32 {
        match *self {
            Phase::Isotropic => 0.25 / PI,
            Phase::HenyeyGreenstein { g } => henyey_greenstein(-wo.dot(wi), g),
        }
    }

    /// Solid-angle pdf with which [`Phase::sample`] returns `wi` (equals the value).
    #[inline]
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        self.eval(wo, wi)
    }

    /// Samples `wi` given `wo` from two uniform numbers in `[0, 1)`. Always `Some` for a
    /// valid phase function; `None` only for a non-finite `wo`.
    #[inline]
    pub fn sample(&self, wo: Vec3, u: Vec2) -> Option<PhaseSample> {
        if !wo.is_finite() {
            return None;
        }
        // cosine of the scattering angle, measured from the forward direction -wo
        let mu = match *self {
            Phase::Isotropic => 1.0 - 2.0 * u.x,
            Phase::HenyeyGreenstein { g } if g.abs() < G_ISOTROPIC => 1.0 - 2.0 * u.x,
            Phase::HenyeyGreenstein { g } => {
                let s = (1.0 - g * g) / (1.0 - g + 2.0 * g * u.x);
                ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
            }
        };
        let sin = (1.0 - mu * mu).max(0.0).sqrt();
        let phi = 2.0 * PI * u.y;
        let frame = Frame::from_normal(-wo);
        let wi = frame.to_world(Vec3::new(sin * phi.cos(), sin * phi.sin(), mu));
        let value = match *self {
            Phase::Isotropic => 0.25 / PI,
            Phase::HenyeyGreenstein { g } => henyey_greenstein(mu, g),
        };
        Some(PhaseSample {
            wi,
            value,
            pdf: value,
        })
    }
}

/// Henyey-Greenstein as a function of the scattering-angle cosine `mu` (propagation
/// directions before and after; `mu = 1` is straight on), per steradian.
#[inline]
pub fn henyey_greenstein(mu: f32, g: f32) -> f32 {
    let denom = 1.0 + g * g - 2.0 * g * mu;
    (1.0 - g * g) / (4.0 * PI * denom * denom.max(0.0).sqrt())
}
