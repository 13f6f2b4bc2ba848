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
use wide::{f32x8, f64x4};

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

    /// [`Phase::eval`] for 8 directions `wi` (lanes of their `x`, `y`, `z`) against one
    /// `wo`: lane by lane bit-identical to `eval` (the same `f32` dot product, the same
    /// `f64` Henyey-Greenstein in two 4-lane halves), for the beam estimate's batches.
    ///
    /// ```
    /// use hashbeam::math::Vec3;
    /// use hashbeam::medium::Phase;
    /// use wide::f32x8;
    /// let p = Phase::henyey_greenstein(0.6).unwrap();
    /// let (wo, wi) = (Vec3::Z, Vec3::new(0.6, 0.0, -0.8));
    /// let lanes = p.eval8(wo, [f32x8::splat(wi.x), f32x8::splat(wi.y), f32x8::splat(wi.z)]);
    /// assert!(lanes.to_array().iter().all(|&v| v == p.eval(wo, wi)));
    /// ```
    #[inline]
    pub fn eval8(&self, wo: Vec3, wi: [f32x8; 3]) -> f32x8 {
        match *self {
            Phase::Isotropic => f32x8::splat(0.25 / PI),
            Phase::HenyeyGreenstein { g } => {
                // -wo.dot(wi) as glam's Vec3::dot: x, then y, then z
                let dot = f32x8::splat(wo.x) * wi[0]
                    + f32x8::splat(wo.y) * wi[1]
                    + f32x8::splat(wo.z) * wi[2];
                let mu = (-dot).to_array();
                let half = |k: usize| {
                    let mu = f64x4::new([0, 1, 2, 3].map(|j| mu[k + j] as f64))
                        .max(f64x4::splat(-1.0))
                        .min(f64x4::splat(1.0));
                    let one = f64x4::splat(1.0);
                    hg_f64x4(g as f64, one - mu, one + mu).to_array()
                };
                let (lo, hi) = (half(0), half(4));
                f32x8::new(
                    [0, 1, 2, 3, 4, 5, 6, 7]
                        .map(|j| (if j < 4 { lo[j] } else { hi[j - 4] }) as f32),
                )
            }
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
        // cosine of the scattering angle, measured from the forward direction -wo, with
        // 1 - mu and 1 + mu computed without cancellation (for |g| near 1 the lobe is
        // narrower than f32 resolves near mu = 1; in f64 it keeps sin(theta) accurate)
        let (omm, opm) = match *self {
            Phase::Isotropic => (2.0 * u.x as f64, 2.0 - 2.0 * u.x as f64),
            Phase::HenyeyGreenstein { g } if g.abs() < G_ISOTROPIC => {
                (2.0 * u.x as f64, 2.0 - 2.0 * u.x as f64)
            }
            Phase::HenyeyGreenstein { g } => hg_sample_mu(g as f64, u.x as f64),
        };
        let mu = (opm - omm) * 0.5;
        let sin = (omm * opm).max(0.0).sqrt() as f32;
        let phi = 2.0 * PI * u.y;
        let frame = Frame::from_normal(-wo);
        let wi = frame.to_world(Vec3::new(sin * phi.cos(), sin * phi.sin(), mu as f32));
        let value = match *self {
            Phase::Isotropic => 0.25 / PI,
            Phase::HenyeyGreenstein { g } => hg_f64(g as f64, omm, opm),
        };
        Some(PhaseSample {
            wi,
            value,
            pdf: value,
        })
    }
}

/// Henyey-Greenstein as a function of the scattering-angle cosine `mu` (propagation
/// directions before and after; `mu = 1` is straight on), per steradian. Finite and
/// positive for every `|g| < 1` and `mu` in `[-1, 1]` (evaluated in `f64` without
/// cancellation; the peak `(1 + |g|) / (4 pi (1 - |g|)^2)` is at most about `4.5e13`,
/// at the largest `f32` below 1).
#[inline]
pub fn henyey_greenstein(mu: f32, g: f32) -> f32 {
    let mu = (mu as f64).clamp(-1.0, 1.0);
    hg_f64(g as f64, 1.0 - mu, 1.0 + mu)
}

/// HG from `1 - mu` and `1 + mu`: the denominator `1 + g^2 - 2 g mu` written as a sum of
/// two non-negative terms, `(1 - g)^2 + 2 g (1 - mu)` for `g >= 0` and
/// `(1 + g)^2 - 2 g (1 + mu)` for `g < 0`.
#[inline]
fn hg_f64(g: f64, omm: f64, opm: f64) -> f32 {
    let denom = if g >= 0.0 {
        (1.0 - g) * (1.0 - g) + 2.0 * g * omm.max(0.0)
    } else {
        (1.0 + g) * (1.0 + g) - 2.0 * g * opm.max(0.0)
    };
    let num = (1.0 - g) * (1.0 + g);
    (num / (4.0 * std::f64::consts::PI * denom * denom.sqrt())) as f32
}

/// [`hg_f64`] on 4 lanes, the same operations in the same order (so the same bits),
/// before the rounding to `f32`.
#[inline]
fn hg_f64x4(g: f64, omm: f64x4, opm: f64x4) -> f64x4 {
    let zero = f64x4::splat(0.0);
    let denom = if g >= 0.0 {
        f64x4::splat((1.0 - g) * (1.0 - g)) + f64x4::splat(2.0 * g) * omm.max(zero)
    } else {
        f64x4::splat((1.0 + g) * (1.0 + g)) - f64x4::splat(2.0 * g) * opm.max(zero)
    };
    let num = (1.0 - g) * (1.0 + g);
    f64x4::splat(num) / (f64x4::splat(4.0 * std::f64::consts::PI) * denom * denom.sqrt())
}

/// Inverse-CDF sample of HG for `|g| >= G_ISOTROPIC`: returns `(1 - mu, 1 + mu)`. With
/// `D = 1 - g + 2 g u` and `s = (1 - g^2) / D`, `mu = (1 + g^2 - s^2) / (2 g)`; the
/// differences that cancel are formed in closed form,
/// `1 - mu = (1 - g) (1 - u) (s + 1 - g) / D` and `1 + mu = (1 + g) u (s + 1 + g) / D`,
/// products of non-negative terms (`D >= 1 - |g| > 0`).
#[inline]
fn hg_sample_mu(g: f64, u: f64) -> (f64, f64) {
    let d = 1.0 - g + 2.0 * g * u;
    let s = (1.0 - g) * (1.0 + g) / d;
    let omm = (1.0 - g) * (1.0 - u) * (s + 1.0 - g) / d;
    let opm = (1.0 + g) * u * (s + 1.0 + g) / d;
    (omm.clamp(0.0, 2.0), opm.clamp(0.0, 2.0))
}
