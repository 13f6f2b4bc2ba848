//! Participating media: homogeneous and grid (a [`DensityGrid`] scaled by coefficients),
//! with free-flight sampling (delta tracking), transmittance (ratio tracking), a
//! transmittance *track* for the photon beam estimate, and deterministic optical depths.
//!
//! Following Mitsuba 3, the density field ([`crate::volume`]), the phase function
//! ([`Phase`]) and the medium are separate ideas; following pbrt-v4, every stochastic
//! walk through a grid is one loop over majorant segments (from a [`MajorantGrid`] and
//! its DDA) and the tentative collisions sampled in them.
//!
//! # Parameters (scene-facing)
//! | medium | field | unit | range | meaning |
//! |---|---|---|---|---|
//! | homogeneous | `sigma_a` | 1 / scene unit, RGB | `[0, 1e30]` | absorption coefficient |
//! | homogeneous | `sigma_s` | 1 / scene unit, RGB | `[0, 1e30]` | scattering coefficient |
//! | grid | `sigma_a` | 1 / scene unit per unit density, RGB | `[0, 1e30]` | `sigma_a(p) = density(p) * sigma_a` |
//! | grid | `sigma_s` | 1 / scene unit per unit density, RGB | `[0, 1e30]` | `sigma_s(p) = density(p) * sigma_s` |
//!
//! and for a grid, `max density * max_c (sigma_a + sigma_s) <= 1e30`
//! ([`MAX_COEFFICIENT`]: beyond it `f32` weights would overflow).
//! | both | `phase` | - | see [`Phase`] | phase function |
//! | both | emission ([`Emission`], optional) | radiance | `[0, 1e30]` | emitted radiance `Le(p)`; the source term is `sigma_a(p) Le(p)` |
//!
//! # Emission (pbrt-v4's convention)
//! An emissive medium adds the source term `sigma_a(p) Le(p)` to the radiative transfer
//! equation, `dL/dt = -sigma_t L + sigma_a Le + sigma_s L_in`: `Le` is the radiance the
//! medium would have in thermal equilibrium, so a purely absorbing-emitting medium seen
//! along a chord of length `d` gives `L = Le (1 - exp(-sigma_a d))`, and an emitting,
//! absorbing and scattering medium inside walls of radiance `Le` has radiance `Le`
//! everywhere (Kirchhoff). Emission needs `sigma_a > 0` somewhere: it is proportional to
//! absorption. [`Emission`] gives `Le` as a constant, a grid times an RGB scale (e.g. a
//! `flame` grid), or a temperature grid through the normalised blackbody colour
//! ([`crate::spectrum::blackbody`]) times an RGB scale.
//!
//! # Rays
//! Every method takes a ray with a **unit** direction and works on `t` in `[0, t_max]`,
//! in world units (`t_max` may be infinite for a homogeneous medium).
//!
//! # Estimators (all unbiased, per RGB channel)
//! * **Free flight** ([`Medium::sample_interaction`]), homogeneous: analytic, by the
//!   one-sample channel mixture `pdf(t) = mean_c sigma_t,c exp(-sigma_t,c t)` (a channel
//!   picked uniformly, then an exponential distance in it); a collision returns
//!   `Scatter` with weight `sigma_s T(t) / pdf(t)`, reaching `t_max` returns `Escape` with
//!   weight `T(t_max) / mean_c T_c(t_max)`. Absorption is folded into the weight (a grey
//!   medium gives weight = albedo), never a separate event, except that a medium with
//!   `sigma_s = 0` returns `Absorb` instead of a zero-weight scatter.
//! * **Free flight**, grid: delta tracking with spectral tracking's event probabilities
//!   (Kutz et al. 2017, as in pbrt-v4). Tentative collisions are a Poisson process of the
//!   *scalar* rate `m = max_c sigma_maj,c` per majorant segment: the maximum channel, so
//!   the null coefficient `sigma_n = m - sigma_t` is `>= 0` in every channel and all weights
//!   stay non-negative. At a tentative collision the event (absorb / scatter / null) is
//!   chosen with probability proportional to `mean_c(beta_c sigma_x,c)` where `beta` is the
//!   walk's running weight (history-aware), and `beta` is multiplied by
//!   `sigma_x / (m P_x)`. Absorption ends the walk (`Absorb`); scattering returns `Scatter` with weight
//!   `beta * sigma_s / (m P_s)`; passing `t_max` returns `Escape` with weight `beta`. For a
//!   grey medium `beta` stays 1 and this is exactly Woodcock tracking: `P(Escape) = T`,
//!   scatter weight 1.
//! * **Transmittance** ([`Medium::transmittance`]): exact `exp(-sigma_t t_max)` for
//!   homogeneous media; ratio tracking for grids, `T^ = prod_i (1 - sigma_t(x_i) / m)` over
//!   the same tentative collisions, with Russian roulette once `|T^|` is below
//!   [`RR_THRESHOLD`] in every channel (continue with probability [`RR_SURVIVAL`],
//!   dividing by it: unbiased). Above the threshold the second moment has the closed
//!   form `exp(-int (2 sigma_t - sigma_t^2 / m))` (tested; the roulette changes it only
//!   by walks already below `1e-3`).
//! * **Transmittance track** ([`Medium::transmittance_track`]): one ratio-tracking walk
//!   recording the step function `T^(t)`, an unbiased estimate of `T(t)` for every `t` at
//!   once (the Poisson process restricted to `[0, t]` is the process on `[0, t]`).
//!
//! In every case `E[Escape.weight] L(t_max) + E[Scatter.weight L_in(t)]` equals the
//! RTE's surface and in-scattering terms, with `L_in` the phase-weighted incident
//! radiance (the phase function is *not* in the weight).
//!
//! * **Emission** along a walk ([`Medium::sample_interaction_emitting`]): the estimate of
//!   `int_0^t_max T(t) sigma_a Le dt` that completes the RTE, added by the caller with the
//!   throughput before the walk. Homogeneous media: the closed form
//!   `sigma_a Le (1 - exp(-sigma_t t_max)) / sigma_t` (no noise, independent of the
//!   sampled event). Grids: at every tentative collision the walk reaches, before the
//!   event is chosen, `beta sigma_a(x) Le(x) / m` (pbrt-v4's volpath): unbiased because
//!   `E[beta 1{alive at t}] = T(t)` (the property that makes the escape weight
//!   unbiased). The transmittance track ([`Transmittance::emitted`]) estimates the same
//!   integral with ratio tracking's `T^(t)` before each collision, `T^ sigma_a Le / m`.
//!   Media without emission take the old code paths (a const generic): no cost.
//! * **Emission sampling** for photons ([`Medium::sample_emission_point`]): a point with
//!   probability proportional to (a bound of) the source, returning `sigma_a Le / pdf`:
//!   uniform in a given box for homogeneous media; for grids, a majorant cell with
//!   probability proportional to `density majorant * max Le * volume`, then uniform in
//!   it. Unbiased wherever the source is positive.
//!
//! # Cost and memory
//! Homogeneous: O(1). Grid: O(DDA cells crossed + tentative collisions), each collision
//! one trilinear lookup; no allocation except the track's reusable buffer. The work does
//! not grow with the peak density: a majorant segment that would expect more than
//! [`HOT_SEGMENT_COLLISIONS`] collisions is refined into the ray's own majorants per
//! lattice cell (tight on the ray: [`DensityGrid::ray_majorants`]), so the collisions
//! in it are bounded by a constant times its optical depth; free flight ends at the
//! first real collision, and ratio tracking's roulette ends it a few collisions after
//! `T^` falls below [`RR_THRESHOLD`]. A voxel at `1e8` among densities near 1 costs
//! about as much as the grid without it (`cargo run --release --example hot_voxel`).

mod phase;

pub use phase::{Phase, PhaseSample, henyey_greenstein};

use crate::error::{Error, Result};
use crate::math::{Aabb, Ray, Vec3};
use crate::sampling::Rng;
use crate::spectrum::Rgb;
use crate::spectrum::blackbody::blackbody_rgb;
use crate::volume::{DEFAULT_MAJORANT_CELL, DensityGrid, MajorantGrid};
use std::sync::Arc;
use wide::f32x8;

/// Expected tentative collisions above which a majorant segment is refined into the
/// ray's per-lattice-cell majorants (see [`DensityGrid::ray_majorants`]). Below it the
/// coarse majorant is cheaper than the refinement's cell walk.
pub const HOT_SEGMENT_COLLISIONS: f32 = 32.0;

/// Ratio tracking's Russian-roulette threshold: below it (largest channel of `|T^|`)
/// each tentative collision may end the walk.
pub const RR_THRESHOLD: f32 = 1e-3;

/// Probability that a ratio-tracking walk below [`RR_THRESHOLD`] continues.
pub const RR_SURVIVAL: f32 = 0.5;

/// What happened along a ray segment (see the module documentation for the weights).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MediumEvent {
    /// A real scattering event at `p = ray.at(t)`; multiply the path throughput by
    /// `weight` (which includes `sigma_s / pdf`, not the phase function) and scatter.
    Scatter {
        /// Distance along the ray (world units).
        t: f32,
        /// Position.
        p: Vec3,
        /// Throughput multiplier.
        weight: Rgb,
    },
    /// The walk reached `t_max`; multiply the throughput by `weight` and continue there.
    Escape {
        /// Throughput multiplier.
        weight: Rgb,
    },
    /// The walk ended in absorption: the path carries nothing further.
    Absorb {
        /// Distance along the ray (world units).
        t: f32,
    },
}

/// A homogeneous medium (constant coefficients everywhere; unbounded).
#[derive(Clone, Debug, PartialEq)]
pub struct HomogeneousMedium {
    sigma_a: Rgb,
    sigma_s: Rgb,
    sigma_t: Rgb,
    phase: Phase,
    /// Constant emitted radiance `Le` (black: none).
    le: Rgb,
}

/// A heterogeneous medium: `sigma_x(p) = density(p) * sigma_x` for a density grid.
#[derive(Clone, Debug)]
pub struct GridMedium {
    density: DensityGrid,
    sigma_a: Rgb,
    sigma_s: Rgb,
    sigma_t: Rgb,
    /// `max_c sigma_t,c`: the scalar rate per unit density majorant.
    sigma_t_max: f32,
    phase: Phase,
    majorant: MajorantGrid,
    /// Emitted radiance and the photon emission cells (`None`: no emission).
    emission: Option<Arc<GridEmission>>,
}

/// Volume emission: the emitted radiance `Le(p)` of a medium (the source term is
/// `sigma_a(p) Le(p)`, see the module documentation).
///
/// ```
/// use hashbeam::medium::{Emission, Medium, Phase};
/// use hashbeam::math::Vec3;
/// use hashbeam::spectrum::Rgb;
/// let m = Medium::homogeneous(Rgb::splat(0.5), Rgb::BLACK, Phase::Isotropic)
///     .unwrap()
///     .with_emission(Emission::Constant(Rgb::splat(2.0)))
///     .unwrap();
/// assert_eq!(m.source(Vec3::ZERO), Rgb::splat(1.0)); // sigma_a * Le
/// ```
#[derive(Clone, Debug)]
pub enum Emission {
    /// `Le(p) = le` wherever the medium is.
    Constant(Rgb),
    /// `Le(p) = scale * g(p)` for a grid `g` (e.g. a `flame` grid).
    Scaled {
        /// The grid (placed in the world like the density).
        grid: DensityGrid,
        /// RGB factor.
        scale: Rgb,
    },
    /// `Le(p) = scale * blackbody_rgb(g(p))` for a temperature grid `g` in kelvin
    /// ([`crate::spectrum::blackbody::blackbody_rgb`], black at or below 100 K).
    Blackbody {
        /// The temperature grid (kelvin).
        grid: DensityGrid,
        /// RGB factor.
        scale: Rgb,
    },
}

impl Emission {
    /// Emitted radiance at a world point.
    #[inline]
    pub fn le(&self, p: Vec3) -> Rgb {
        match self {
            Emission::Constant(le) => *le,
            Emission::Scaled { grid, scale } => *scale * grid.density(p),
            Emission::Blackbody { grid, scale } => *scale * blackbody_rgb(grid.density(p)),
        }
    }

    fn scale(&self) -> Rgb {
        match self {
            Emission::Constant(s) | Emission::Scaled { scale: s, .. } => *s,
            Emission::Blackbody { scale, .. } => *scale,
        }
    }

    /// A value `> 0` wherever `Le` may be positive in the world box `b`, 0 where it is
    /// zero (a proposal weight, not a bound for blackbody emission).
    fn weight_over(&self, b: Aabb) -> f32 {
        let grid_max = |grid: &DensityGrid| {
            let m = grid.world_to_index();
            let mut ib = Aabb::EMPTY;
            for c in 0..8 {
                let p = Vec3::new(
                    if c & 4 != 0 { b.max.x } else { b.min.x },
                    if c & 2 != 0 { b.max.y } else { b.min.y },
                    if c & 1 != 0 { b.max.z } else { b.min.z },
                );
                ib.grow(m.transform_point3(p));
            }
            grid.max_over(
                ib.min.floor().as_ivec3(),
                ib.max.floor().as_ivec3() + crate::math::IVec3::ONE,
            )
        };
        match self {
            Emission::Constant(le) => le.max_channel(),
            Emission::Scaled { grid, scale } => scale.max_channel() * grid_max(grid),
            Emission::Blackbody { grid, scale } => {
                let t = grid_max(grid);
                if t > crate::spectrum::blackbody::MIN_TEMPERATURE {
                    scale.max_channel() * blackbody_rgb(t).max_channel().max(1e-3)
                } else {
                    0.0
                }
            }
        }
    }
}

/// A grid medium's emission with its photon emission cells: the majorant cells with a
/// positive proposal weight and their cumulative weights.
#[derive(Debug)]
struct GridEmission {
    emission: Emission,
    /// `(cell, cumulative weight)`, the weight of a cell being
    /// `density majorant * Emission::weight_over * sigma_a max * world volume`.
    cells: Vec<(crate::math::IVec3, f64)>,
    total: f64,
}

/// A participating medium (closed set; dispatched by `match`).
#[derive(Clone, Debug)]
pub enum Medium {
    /// Constant coefficients.
    Homogeneous(HomogeneousMedium),
    /// A density grid times coefficients (boxed: the variant is large).
    Grid(Box<GridMedium>),
}

/// Largest accepted coefficient, and largest accepted `density * (sigma_a + sigma_s)` of
/// a grid (1 / scene unit). The estimators form sums and products of coefficients and
/// weights in `f32` (largest about 3.4e38): up to this bound they stay finite; above it a
/// medium would give `inf / inf` weights and a black image, so it is refused. A
/// coefficient of `1e30` already means a mean free path of `1e-30` scene units, opaque
/// at any scale a scene can resolve.
pub const MAX_COEFFICIENT: f32 = 1e30;

/// Checks that a coefficient is finite, non-negative and at most [`MAX_COEFFICIENT`] in
/// every channel.
fn check_coefficient(field: &str, v: Rgb) -> Result<()> {
    let ok = |c: f32| (0.0..=MAX_COEFFICIENT).contains(&c);
    if ok(v.r) && ok(v.g) && ok(v.b) {
        Ok(())
    } else {
        Err(Error::invalid(
            "",
            field,
            format!("values >= 0 and <= {MAX_COEFFICIENT:e} in every channel (1 / scene unit)"),
            format!("[{}, {}, {}]", v.r, v.g, v.b),
        ))
    }
}

impl Medium {
    /// A homogeneous medium.
    ///
    /// # Errors
    /// [`Error::Invalid`] with field `sigma_a`, `sigma_s` or `phase.g` (and no file) when a
    /// coefficient is negative, not finite or above [`MAX_COEFFICIENT`], or the phase function is invalid; the caller
    /// adds the file and the field's prefix with [`Error::in_field`].
    pub fn homogeneous(sigma_a: Rgb, sigma_s: Rgb, phase: Phase) -> Result<Medium> {
        check_coefficient("sigma_a", sigma_a)?;
        check_coefficient("sigma_s", sigma_s)?;
        phase.validate().map_err(|e| e.in_field("", "phase"))?;
        Ok(Medium::Homogeneous(HomogeneousMedium {
            sigma_a,
            sigma_s,
            sigma_t: sigma_a + sigma_s,
            phase,
            le: Rgb::BLACK,
        }))
    }

    /// A grid medium with the default majorant grid (cells of
    /// [`DEFAULT_MAJORANT_CELL`] voxels).
    ///
    /// # Errors
    /// As [`Medium::homogeneous`].
    pub fn grid(density: DensityGrid, sigma_a: Rgb, sigma_s: Rgb, phase: Phase) -> Result<Medium> {
        let majorant = MajorantGrid::new(&density, DEFAULT_MAJORANT_CELL);
        Self::grid_with_majorant(density, sigma_a, sigma_s, phase, majorant)
    }

    /// A grid medium with a given majorant grid (built from the same `density`; a
    /// [`MajorantGrid::scaled`] one below 1 makes the estimators biased, which the tests
    /// use to show that they would notice).
    ///
    /// # Errors
    /// As [`Medium::homogeneous`]; also [`Error::Invalid`] (field `sigma_s`) when the
    /// grid's largest density times `max_c (sigma_a + sigma_s)` exceeds
    /// [`MAX_COEFFICIENT`].
    pub fn grid_with_majorant(
        density: DensityGrid,
        sigma_a: Rgb,
        sigma_s: Rgb,
        phase: Phase,
        majorant: MajorantGrid,
    ) -> Result<Medium> {
        check_coefficient("sigma_a", sigma_a)?;
        check_coefficient("sigma_s", sigma_s)?;
        phase.validate().map_err(|e| e.in_field("", "phase"))?;
        let sigma_t = sigma_a + sigma_s;
        let peak = density.max_value() as f64 * sigma_t.max_channel() as f64;
        if peak > MAX_COEFFICIENT as f64 {
            return Err(Error::invalid(
                "",
                "sigma_s",
                format!(
                    "coefficients whose product with the grid's largest density ({}) is \
                     at most {MAX_COEFFICIENT:e} per scene unit",
                    density.max_value()
                ),
                format!(
                    "sigma_a + sigma_s = {} (peak extinction {peak:e})",
                    sigma_t.max_channel()
                ),
            ));
        }
        Ok(Medium::Grid(Box::new(GridMedium {
            density,
            sigma_a,
            sigma_s,
            sigma_t,
            sigma_t_max: sigma_t.max_channel(),
            phase,
            majorant,
            emission: None,
        })))
    }

    /// The medium emitting `emission` (source term `sigma_a Le`).
    ///
    /// # Errors
    /// [`Error::Invalid`] (no file) with field `emission` when its RGB scale is negative,
    /// not finite or above [`MAX_COEFFICIENT`], or when the medium has no absorption
    /// (`sigma_a` black: it could not emit); with field `emission_grid` when a grid
    /// emission is given to a homogeneous medium (it has no grid to carry it).
    pub fn with_emission(self, emission: Emission) -> Result<Medium> {
        let scale = emission.scale();
        let ok = |c: f32| (0.0..=MAX_COEFFICIENT).contains(&c);
        if !(ok(scale.r) && ok(scale.g) && ok(scale.b)) {
            return Err(Error::invalid(
                "",
                "emission",
                format!("emitted radiance >= 0 and <= {MAX_COEFFICIENT:e} in every channel"),
                format!("[{}, {}, {}]", scale.r, scale.g, scale.b),
            ));
        }
        let sigma_a = match &self {
            Medium::Homogeneous(h) => h.sigma_a,
            Medium::Grid(g) => g.sigma_a,
        };
        if sigma_a.is_black() {
            return Err(Error::invalid(
                "",
                "emission",
                "a medium with `sigma_a` above 0 in some channel (the source term is \
                 sigma_a * Le)",
                "`sigma_a` zero",
            ));
        }
        match self {
            Medium::Homogeneous(mut h) => match emission {
                Emission::Constant(le) => {
                    h.le = le;
                    Ok(Medium::Homogeneous(h))
                }
                _ => Err(Error::invalid(
                    "",
                    "emission_grid",
                    "no emission grid on a homogeneous medium (only a constant `emission`; \
                     use a grid medium)",
                    "an emission grid",
                )),
            },
            Medium::Grid(mut g) => {
                g.emission = if scale.is_black() {
                    None
                } else {
                    Some(Arc::new(g.emission_cells(emission)))
                };
                Ok(Medium::Grid(g))
            }
        }
    }

    /// Absorption coefficient at a world point (1 / scene unit).
    #[inline]
    pub fn sigma_a(&self, p: Vec3) -> Rgb {
        match self {
            Medium::Homogeneous(h) => h.sigma_a,
            Medium::Grid(g) => g.sigma_a * g.density.density(p),
        }
    }

    /// Scattering coefficient at a world point (1 / scene unit).
    #[inline]
    pub fn sigma_s(&self, p: Vec3) -> Rgb {
        match self {
            Medium::Homogeneous(h) => h.sigma_s,
            Medium::Grid(g) => g.sigma_s * g.density.density(p),
        }
    }

    /// Extinction coefficient at a world point (1 / scene unit).
    #[inline]
    pub fn sigma_t(&self, p: Vec3) -> Rgb {
        match self {
            Medium::Homogeneous(h) => h.sigma_t,
            Medium::Grid(g) => g.sigma_t * g.density.density(p),
        }
    }

    /// The phase function.
    #[inline]
    pub fn phase(&self) -> Phase {
        match self {
            Medium::Homogeneous(h) => h.phase,
            Medium::Grid(g) => g.phase,
        }
    }

    /// World bounds outside which the medium is empty; `None` for a homogeneous
    /// (unbounded) medium.
    pub fn bounds(&self) -> Option<Aabb> {
        match self {
            Medium::Homogeneous(_) => None,
            Medium::Grid(g) => Some(g.density.bounds()),
        }
    }

    /// The density grid of a grid medium.
    pub fn density(&self) -> Option<&DensityGrid> {
        match self {
            Medium::Homogeneous(_) => None,
            Medium::Grid(g) => Some(&g.density),
        }
    }

    /// The majorant grid of a grid medium.
    pub fn majorant(&self) -> Option<&MajorantGrid> {
        match self {
            Medium::Homogeneous(_) => None,
            Medium::Grid(g) => Some(&g.majorant),
        }
    }

    /// A grid medium's emission (`None` for a grid that does not emit, and for a
    /// homogeneous medium, whose constant `Le` is [`Medium::le`]).
    pub fn grid_emission(&self) -> Option<&Emission> {
        match self {
            Medium::Homogeneous(_) => None,
            Medium::Grid(g) => g.emission.as_ref().map(|e| &e.emission),
        }
    }

    /// True when the medium emits light.
    #[inline]
    pub fn emits(&self) -> bool {
        match self {
            Medium::Homogeneous(h) => !h.le.is_black(),
            Medium::Grid(g) => g.emission.is_some(),
        }
    }

    /// Emitted radiance `Le` at a world point (black for a medium without emission).
    #[inline]
    pub fn le(&self, p: Vec3) -> Rgb {
        match self {
            Medium::Homogeneous(h) => h.le,
            Medium::Grid(g) => g.emission.as_ref().map_or(Rgb::BLACK, |e| e.emission.le(p)),
        }
    }

    /// The source term `sigma_a(p) Le(p)` at a world point.
    #[inline]
    pub fn source(&self, p: Vec3) -> Rgb {
        if !self.emits() {
            return Rgb::BLACK;
        }
        self.sigma_a(p) * self.le(p)
    }

    /// A point of the medium's emission inside the world box `bounds` with probability
    /// proportional to (a bound of) the source term, as `(p, sigma_a(p) Le(p) / pdf(p))`:
    /// uniform in `bounds` for a homogeneous medium; for a grid, from its emission cells
    /// (then clipped to `bounds`: a point outside gives `None`). `None` also when the
    /// medium does not emit or the point's source is zero. `E[value] = int_bounds
    /// sigma_a Le dV`; photon power is `4 pi` times it (isotropic emission).
    pub fn sample_emission_point(&self, bounds: Aabb, rng: &mut Rng) -> Option<(Vec3, Rgb)> {
        let u = Vec3::new(rng.uniform(), rng.uniform(), rng.uniform());
        let (p, inv_pdf) = match self {
            Medium::Homogeneous(h) => {
                if h.le.is_black() || bounds.is_empty() {
                    return None;
                }
                let e = bounds.extent();
                (bounds.min + e * u, e.x * e.y * e.z)
            }
            Medium::Grid(g) => {
                let em = g.emission.as_ref()?;
                g.sample_emission_cell(em, rng.uniform_f64(), u)?
            }
        };
        if !bounds.contains(p) {
            return None;
        }
        let s = self.source(p) * inv_pdf;
        (!s.is_black() && s.is_finite()).then_some((p, s))
    }

    /// A rough emitted power inside `bounds` (watts, `4 pi int sigma_a Le dV` up to the
    /// proposal's bound), for choosing between light sources; black without emission.
    pub fn emission_power_estimate(&self, bounds: Aabb) -> Rgb {
        let four_pi = 4.0 * std::f32::consts::PI;
        match self {
            Medium::Homogeneous(h) => {
                if bounds.is_empty() {
                    return Rgb::BLACK;
                }
                let e = bounds.extent();
                h.sigma_a * h.le * (four_pi * e.x * e.y * e.z)
            }
            Medium::Grid(g) => g
                .emission
                .as_ref()
                .map_or(Rgb::BLACK, |em| Rgb::splat(four_pi * em.total as f32)),
        }
    }

    /// Samples the first real interaction along `ray` (unit direction) in `[0, t_max]`;
    /// see the module documentation for the estimator and the weights.
    pub fn sample_interaction(&self, ray: &Ray, t_max: f32, rng: &mut Rng) -> MediumEvent {
        debug_assert!(
            (ray.d.length() - 1.0).abs() < 1e-3,
            "unit direction expected"
        );
        match self {
            Medium::Homogeneous(h) => h.sample_interaction(ray, t_max, rng),
            Medium::Grid(g) => g.sample_interaction::<false>(ray, t_max, rng).0,
        }
    }

    /// [`Medium::sample_interaction`] together with the emission estimate of the walk:
    /// `int_0^t_event T sigma_a Le dt` in the estimator's weights (see the module
    /// documentation); multiply it by the throughput before the walk. Black, and the
    /// same cost and event as `sample_interaction`, for a medium without emission.
    pub fn sample_interaction_emitting(
        &self,
        ray: &Ray,
        t_max: f32,
        rng: &mut Rng,
    ) -> (MediumEvent, Rgb) {
        match self {
            Medium::Homogeneous(h) => {
                let emitted = h.emitted(t_max);
                (h.sample_interaction(ray, t_max, rng), emitted)
            }
            Medium::Grid(g) if g.emission.is_some() => {
                g.sample_interaction::<true>(ray, t_max, rng)
            }
            Medium::Grid(g) => (g.sample_interaction::<false>(ray, t_max, rng).0, Rgb::BLACK),
        }
    }

    /// Transmittance along `ray` over `[0, t_max]`: exact for homogeneous media, an
    /// unbiased ratio-tracking estimate for grids.
    pub fn transmittance(&self, ray: &Ray, t_max: f32, rng: &mut Rng) -> Rgb {
        match self {
            Medium::Homogeneous(h) => beer_lambert(h.sigma_t, t_max),
            Medium::Grid(g) => g.ratio_track::<false>(ray, t_max, rng, |_, _| {}).0,
        }
    }

    /// One ratio-tracking walk along `ray` over `[0, t_max]`, stored in `out` (its buffer
    /// is reused): afterwards `out.eval(t)` is an unbiased estimate of `T(0, t)` for every
    /// `t` in `[0, t_max]`, all from the same walk (exact for homogeneous media, where
    /// nothing is recorded); for an emissive medium `out.emitted()` is then an unbiased
    /// estimate of `int_0^t_max T sigma_a Le dt` (exact for homogeneous media).
    pub fn transmittance_track(
        &self,
        ray: &Ray,
        t_max: f32,
        rng: &mut Rng,
        out: &mut Transmittance,
    ) {
        out.steps.clear();
        out.t_max = t_max;
        match self {
            Medium::Homogeneous(h) => {
                out.sigma_t = Some(h.sigma_t);
                out.emitted = h.emitted(t_max);
            }
            Medium::Grid(g) => {
                out.sigma_t = None;
                let steps = &mut out.steps;
                let record = |t, tr| steps.push((t, tr));
                out.emitted = if g.emission.is_some() {
                    g.ratio_track::<true>(ray, t_max, rng, record).1
                } else {
                    g.ratio_track::<false>(ray, t_max, rng, record).1
                };
            }
        }
    }

    /// Optical depth `int_t0^t1 sigma_t(ray.at(t)) dt`, deterministic: exact for
    /// homogeneous media; for grids the exact integral of the trilinear field (per lattice
    /// cell, 2-point Gauss-Legendre, exact for its cubic; see
    /// [`DensityGrid::integrate`]).
    pub fn optical_depth(&self, ray: &Ray, t0: f32, t1: f32) -> Rgb {
        if t1.is_nan() || t0.is_nan() || t1 <= t0 {
            return Rgb::BLACK;
        }
        match self {
            Medium::Homogeneous(h) => h.sigma_t * (t1 - t0),
            Medium::Grid(g) => g.sigma_t * g.density.integrate(ray.o, ray.d, t0, t1) as f32,
        }
    }
}

impl HomogeneousMedium {
    /// `int_0^t_max exp(-sigma_t t) sigma_a Le dt`, per channel (`t_max` may be infinite).
    #[inline]
    fn emitted(&self, t_max: f32) -> Rgb {
        if self.le.is_black() {
            return Rgb::BLACK;
        }
        let t = t_max.max(0.0);
        let f = |sa: f32, st: f32, le: f32| {
            if st == 0.0 || sa == 0.0 || le == 0.0 {
                0.0
            } else {
                sa * le * -(-st * t).exp_m1() / st
            }
        };
        let (a, s, l) = (self.sigma_a, self.sigma_t, self.le);
        Rgb::new(f(a.r, s.r, l.r), f(a.g, s.g, l.g), f(a.b, s.b, l.b))
    }

    fn sample_interaction(&self, ray: &Ray, t_max: f32, rng: &mut Rng) -> MediumEvent {
        let st = self.sigma_t;
        let channel = rng.below(3) as usize;
        let u = rng.uniform();
        let rate = st[channel];
        let t = if rate > 0.0 {
            -(1.0 - u).ln() / rate
        } else {
            f32::INFINITY
        };
        if t < t_max {
            let tr = beer_lambert(st, t);
            let pdf = (st * tr).average();
            if self.sigma_s.is_black() {
                return MediumEvent::Absorb { t };
            }
            MediumEvent::Scatter {
                t,
                p: ray.at(t),
                weight: self.sigma_s * tr / pdf,
            }
        } else {
            let tr = beer_lambert(st, t_max);
            let p_escape = tr.average();
            MediumEvent::Escape {
                weight: if p_escape > 0.0 {
                    tr / p_escape
                } else {
                    Rgb::BLACK
                },
            }
        }
    }
}

impl GridMedium {
    /// The ray in index space (unnormalised direction: `t` stays in world units).
    #[inline]
    fn to_index(&self, ray: &Ray) -> (Vec3, Vec3) {
        let m = self.density.world_to_index();
        (m.transform_point3(ray.o), m.transform_vector3(ray.d))
    }

    /// Walks the tentative collisions of `ray` over `[0, t_max]` (a Poisson process of
    /// rate `m = density majorant * sigma_t_max` per segment), calling
    /// `f(t, m, density(t), rng)` at each until it returns false.
    ///
    /// A majorant segment expecting more than [`HOT_SEGMENT_COLLISIONS`] tentative
    /// collisions is refined into the ray's own per-lattice-cell majorants
    /// ([`DensityGrid::ray_majorants`]): a hot voxel then raises the rate only where the
    /// ray really passes near it, so the work per segment is bounded by the lattice cells
    /// crossed plus a constant times the optical depth, whatever the peak density.
    #[inline]
    fn tentative_collisions(
        &self,
        ray: &Ray,
        t_max: f32,
        rng: &mut Rng,
        mut f: impl FnMut(f32, f32, f32, &mut Rng) -> bool,
    ) {
        let (o, d) = self.to_index(ray);
        let st_max = self.sigma_t_max;
        let density = &self.density;
        let conservative = self.majorant.is_conservative();
        // the Poisson process of rate `maj * st_max` on [t0, t1]
        let mut run = |t0: f32, t1: f32, maj: f32, rng: &mut Rng| -> bool {
            let m = maj * st_max;
            if m.is_nan() || m <= 0.0 {
                return true;
            }
            let mut t = t0;
            loop {
                t -= (1.0 - rng.uniform()).ln() / m;
                if t >= t1 {
                    return true;
                }
                let dens = density.density_index(o + d * t);
                debug_assert!(
                    !conservative || dens <= maj * (1.0 + 1e-4) + 1e-30,
                    "majorant {maj} below density {dens}"
                );
                if !f(t, m, dens, rng) {
                    return false;
                }
            }
        };
        self.majorant.walk(o, d, 0.0, t_max, |t0, t1, maj| {
            let m = maj * st_max;
            if conservative && m * (t1 - t0) > HOT_SEGMENT_COLLISIONS {
                density.ray_majorants(o, d, t0, t1, |ta, tb, local| {
                    run(ta, tb, local.min(maj), rng)
                })
            } else {
                run(t0, t1, maj, rng)
            }
        });
    }

    /// Ratio tracking with Russian roulette: calls `record(t, T^)` with the running
    /// estimate after each tentative collision where the factor `1 - sigma_t / m`
    /// differs from 1, until the estimate is zero; returns the final estimate. Once every
    /// channel of `|T^|` is below [`RR_THRESHOLD`], each further collision keeps the walk
    /// with probability [`RR_SURVIVAL`] (dividing `T^` by it) or ends it with `T^ = 0`:
    /// unbiased, and the walk ends a few collisions after the transmittance becomes
    /// negligible instead of running until `T^` underflows.
    ///
    /// With `EMIT` it also returns the emission estimate
    /// `sum_i T^(t_i-) sigma_a(x_i) Le(x_i) / m` (black without).
    #[inline]
    fn ratio_track<const EMIT: bool>(
        &self,
        ray: &Ray,
        t_max: f32,
        rng: &mut Rng,
        mut record: impl FnMut(f32, Rgb),
    ) -> (Rgb, Rgb) {
        let st = self.sigma_t;
        let mut tr = Rgb::WHITE;
        let mut emitted = Rgb::BLACK;
        self.tentative_collisions(ray, t_max, rng, |t, m, density, rng| {
            if density == 0.0 {
                return true;
            }
            if EMIT && let Some(em) = &self.emission {
                emitted += tr * self.sigma_a * em.emission.le(ray.at(t)) * (density / m);
            }
            // 1 - sigma_t / m, negative only for a non-conservative majorant
            tr *= Rgb::WHITE - st * (density / m);
            if tr.map(f32::abs).max_channel() < RR_THRESHOLD {
                tr = if rng.uniform() < RR_SURVIVAL {
                    tr / RR_SURVIVAL
                } else {
                    Rgb::BLACK
                };
            }
            record(t, tr);
            !tr.is_black()
        });
        (tr, emitted)
    }

    /// Spectral delta tracking; with `EMIT` also the emission estimate
    /// `sum_i beta(t_i-) sigma_a(x_i) Le(x_i) / m` over the tentative collisions reached.
    fn sample_interaction<const EMIT: bool>(
        &self,
        ray: &Ray,
        t_max: f32,
        rng: &mut Rng,
    ) -> (MediumEvent, Rgb) {
        let mut beta = Rgb::WHITE;
        let mut emitted = Rgb::BLACK;
        let mut event = None;
        let (sa, ss) = (self.sigma_a, self.sigma_s);
        self.tentative_collisions(ray, t_max, rng, |t, m, density, rng| {
            if density == 0.0 {
                return true;
            }
            let sigma_a = sa * density;
            let sigma_s = ss * density;
            if EMIT && let Some(em) = &self.emission {
                emitted += beta * sigma_a * em.emission.le(ray.at(t)) / m;
            }
            let sigma_n = (Rgb::splat(m) - sigma_a - sigma_s).map(|v| v.max(0.0));
            let wa = (beta * sigma_a).average();
            let ws = (beta * sigma_s).average();
            let wn = (beta * sigma_n).average();
            let total = wa + ws + wn;
            if total.is_nan() || total <= 0.0 {
                event = Some(MediumEvent::Absorb { t });
                return false;
            }
            let u = rng.uniform() * total;
            if u < wa {
                event = Some(MediumEvent::Absorb { t });
                false
            } else if u < wa + ws {
                event = Some(MediumEvent::Scatter {
                    t,
                    p: ray.at(t),
                    weight: beta * sigma_s * (total / (m * ws)),
                });
                false
            } else {
                beta *= sigma_n * (total / (m * wn));
                true
            }
        });
        (
            event.unwrap_or(MediumEvent::Escape { weight: beta }),
            emitted,
        )
    }

    /// The photon emission cells of `emission` over this grid (see [`GridEmission`]).
    fn emission_cells(&self, emission: Emission) -> GridEmission {
        let dims = self.majorant.dims();
        let k = self.majorant.cell_voxels();
        let (lo, hi) = self.density.support();
        let det = self.density.index_to_world().determinant().abs() as f64;
        let sa = self.sigma_a.max_channel() as f64;
        let mut cells = Vec::new();
        let mut total = 0.0f64;
        for x in 0..dims.x {
            for y in 0..dims.y {
                for z in 0..dims.z {
                    let c = crate::math::IVec3::new(x, y, z);
                    let (a, b) = self.cell_box(c, lo, hi, k);
                    let maj = self.majorant.cell_max(c) as f64;
                    if maj <= 0.0 {
                        continue;
                    }
                    let world = self.index_box_to_world(a, b);
                    let w = maj
                        * emission.weight_over(world) as f64
                        * sa
                        * (b - a).as_dvec3().element_product()
                        * det;
                    if w > 0.0 && w.is_finite() {
                        total += w;
                        cells.push((c, total));
                    }
                }
            }
        }
        GridEmission {
            emission,
            cells,
            total,
        }
    }

    /// Index box of majorant cell `c`, clipped to the support `[lo, hi]`.
    fn cell_box(&self, c: crate::math::IVec3, lo: Vec3, hi: Vec3, k: f32) -> (Vec3, Vec3) {
        let a = lo + c.as_vec3() * k;
        (a, (a + Vec3::splat(k)).min(hi))
    }

    /// World box around an index box.
    fn index_box_to_world(&self, a: Vec3, b: Vec3) -> Aabb {
        let m = self.density.index_to_world();
        let mut w = Aabb::EMPTY;
        for c in 0..8 {
            let p = Vec3::new(
                if c & 4 != 0 { b.x } else { a.x },
                if c & 2 != 0 { b.y } else { a.y },
                if c & 1 != 0 { b.z } else { a.z },
            );
            w.grow(m.transform_point3(p));
        }
        w
    }

    /// A point from the emission cells (`u_cell` picks the cell, `u` the point in it):
    /// `(world point, 1 / pdf)`.
    fn sample_emission_cell(&self, em: &GridEmission, u_cell: f64, u: Vec3) -> Option<(Vec3, f32)> {
        if em.cells.is_empty() || em.total <= 0.0 {
            return None;
        }
        let target = u_cell * em.total;
        let i = em
            .cells
            .partition_point(|c| c.1 <= target)
            .min(em.cells.len() - 1);
        let prev = if i == 0 { 0.0 } else { em.cells[i - 1].1 };
        let w = em.cells[i].1 - prev;
        let (lo, hi) = self.density.support();
        let (a, b) = self.cell_box(em.cells[i].0, lo, hi, self.majorant.cell_voxels());
        let pi = a + (b - a) * u;
        let det = self.density.index_to_world().determinant().abs() as f64;
        let volume = (b - a).as_dvec3().element_product() * det;
        let inv_pdf = em.total / w * volume;
        Some((
            self.density.index_to_world().transform_point3(pi),
            inv_pdf as f32,
        ))
    }
}

/// The result of [`Medium::transmittance_track`]: a step function of `t` (grids) or the
/// exact exponential (homogeneous media). Keep one per thread and reuse it.
#[derive(Clone, Debug, Default)]
pub struct Transmittance {
    /// `Some(sigma_t)` for a homogeneous medium: `T(t) = exp(-sigma_t t)` exactly.
    sigma_t: Option<Rgb>,
    /// `(t_i, T^ after collision i)`, `t_i` increasing.
    steps: Vec<(f32, Rgb)>,
    t_max: f32,
    /// Emission estimate of the walk (black for a medium without emission).
    emitted: Rgb,
}

impl Transmittance {
    /// An empty track (`eval` gives 1 until filled).
    pub fn new() -> Self {
        Self::default()
    }

    /// The estimate of `T(0, t)` for `t` in `[0, t_max]` (clamped to that range): the
    /// product of the ratio-tracking factors of the collisions before `t` (binary search,
    /// O(log n)), or `exp(-sigma_t t)` for a homogeneous medium.
    #[inline]
    pub fn eval(&self, t: f32) -> Rgb {
        let t = t.min(self.t_max);
        if let Some(st) = self.sigma_t {
            return beer_lambert(st, t);
        }
        eval_steps(&self.steps, t)
    }

    /// [`Transmittance::eval`] at 8 distances at once, as lanes of the three channels:
    /// for a homogeneous medium `exp(-sigma_t t)` with `wide`'s vectorised `exp` (one per
    /// channel, one in all when `sigma_t` is grey), which differs from `f32::exp` by at
    /// most a few ulps (unit test: 4 over the range the renderer meets); for a recorded
    /// track the lookups of `eval`, lane by lane (identical).
    ///
    /// ```
    /// use hashbeam::math::{Ray, Vec3};
    /// use hashbeam::medium::{Medium, Phase, Transmittance};
    /// use hashbeam::sampling::Rng;
    /// use hashbeam::spectrum::Rgb;
    /// use wide::f32x8;
    /// let fog = Medium::homogeneous(Rgb::splat(0.1), Rgb::splat(0.4), Phase::Isotropic).unwrap();
    /// let mut track = Transmittance::new();
    /// fog.transmittance_track(&Ray::new(Vec3::ZERO, Vec3::X), 10.0, &mut Rng::keyed(&[1]), &mut track);
    /// let t = [0.0, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 12.0];
    /// let lanes = track.eval8(f32x8::new(t));
    /// for (k, &t) in t.iter().enumerate() {
    ///     let (got, want) = (lanes[0].to_array()[k], track.eval(t).r);
    ///     assert!((got - want).abs() <= 4.0 * f32::EPSILON * want);
    /// }
    /// ```
    #[inline]
    pub fn eval8(&self, t: f32x8) -> [f32x8; 3] {
        let t = t.min(f32x8::splat(self.t_max));
        if let Some(st) = self.sigma_t {
            let t = t.max(f32x8::ZERO);
            let channel = |s: f32| {
                if s == 0.0 {
                    f32x8::ONE
                } else {
                    (f32x8::splat(-s) * t).exp()
                }
            };
            if st.r == st.g && st.g == st.b {
                let v = channel(st.r);
                return [v; 3];
            }
            return [channel(st.r), channel(st.g), channel(st.b)];
        }
        let t = t.to_array();
        let v = t.map(|t| eval_steps(&self.steps, t));
        [
            f32x8::new(v.map(|c| c.r)),
            f32x8::new(v.map(|c| c.g)),
            f32x8::new(v.map(|c| c.b)),
        ]
    }

    /// A track that replays recorded `steps` (`(t_i, T^ after collision i)`, `t_i`
    /// increasing) over `[0, t_max]`, as a grid medium's walk leaves it: for tests and
    /// for estimators that record walks elsewhere.
    pub fn from_steps(steps: Vec<(f32, Rgb)>, t_max: f32) -> Self {
        Transmittance {
            sigma_t: None,
            steps,
            t_max,
            emitted: Rgb::BLACK,
        }
    }

    /// The recorded steps `(t_i, T^(t) for t > t_i)`, `t_i` increasing (empty for a
    /// homogeneous medium).
    pub fn steps(&self) -> &[(f32, Rgb)] {
        &self.steps
    }

    /// The `t_max` of the walk.
    pub fn t_max(&self) -> f32 {
        self.t_max
    }

    /// The walk's estimate of the emitted radiance arriving at its start,
    /// `int_0^t_max T(t) sigma_a Le dt` (black for a medium without emission).
    pub fn emitted(&self) -> Rgb {
        self.emitted
    }
}

/// `exp(-sigma_t t)` per channel for `t >= 0` (possibly infinite), with `0 * inf = 0`: a
/// channel without extinction transmits everything.
#[inline]
pub fn beer_lambert(sigma_t: Rgb, t: f32) -> Rgb {
    let t = t.max(0.0);
    sigma_t.map(|s| if s == 0.0 { 1.0 } else { (-s * t).exp() })
}

/// Evaluates a recorded step function: the value of the last step with `t_i < t`, or 1.
#[inline]
pub fn eval_steps(steps: &[(f32, Rgb)], t: f32) -> Rgb {
    let k = steps.partition_point(|s| s.0 < t);
    if k == 0 { Rgb::WHITE } else { steps[k - 1].1 }
}
