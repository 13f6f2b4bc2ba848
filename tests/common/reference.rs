//! Independent references for the validation suite (issue 6): closed forms and
//! quadratures in `f64` that share no code with the renderer, and the statistics that
//! turn a Monte Carlo estimate into a pass/fail with a stated false-alarm rate.
//!
//! Formulas and section numbers are those of `/work/shared/REFERENCES.md` (the
//! conventions of its section 0: phase functions integrate to 1 over the sphere; HG's
//! `mu` is the cosine between the propagation directions before and after scattering).
//! `tests/references.rs` checks every function here against the reference
//! numbers printed there, so a test that uses them rests on checked ground.
//!
//! | function | what | accuracy |
//! |---|---|---|
//! | [`integrate`] | adaptive Gauss-Kronrod (G7/K15, global bisection of the worst interval) | the requested tolerance, for smooth integrands |
//! | [`exp_int`] | exponential integral `E_n(x)`, `x > 0` (series / Lentz continued fraction) | about 1e-15 relative |
//! | [`airlight_iso`] | REFERENCES 2.2: isotropic single scattering of a point light, `F(A1, .)` difference by quadrature in `xi` | 1e-12 relative |
//! | [`airlight_theta`] | REFERENCES 2.2 / 3: the same with any phase function, quadrature in the angle `theta` (`p(-sin theta)`) | 1e-12 relative |
//! | [`airlight_t`] | the same integral in the ray parameter `t`, split at the closest approach (works at `gamma = 0, pi`) | 1e-11 relative |
//! | [`airlight_behind`] | REFERENCES 2.2, `gamma = pi`: the `E_2` formula | 1e-14 relative |
//! | [`airlight_ahead`] | REFERENCES 2.2, `gamma = 0`, light beyond the segment | exact |
//! | [`hg`], [`ISOTROPIC`] | phase functions | exact |
//! | [`student_t_critical`], [`z_critical`] | two-sided critical values, from the regularised incomplete beta / `erfc` | 1e-9 relative |
//! | [`Batches`] | K independent batch means: mean, standard error, Student-t acceptance | - |
#![allow(dead_code)]
// the quadrature constants are QUADPACK's, quoted in full
#![allow(clippy::excessive_precision)]

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// The isotropic phase function, `1 / (4 pi)` per steradian.
pub const ISOTROPIC: f64 = 0.25 / PI;

/// Henyey-Greenstein phase function of the cosine `mu` between the propagation
/// directions before and after scattering (`g > 0`: forward).
pub fn hg(g: f64, mu: f64) -> f64 {
    let denom = 1.0 + g * g - 2.0 * g * mu;
    (1.0 - g * g) / (4.0 * PI * denom * denom.sqrt())
}

// ------------------------------------------------------------------------------------
// Quadrature

/// Kronrod nodes (positive half, the last is the centre) of the 15-point rule.
const XGK: [f64; 8] = [
    0.991_455_371_120_812_639_206_854_697_526_329,
    0.949_107_912_342_758_524_526_189_684_047_851,
    0.864_864_423_359_769_072_789_712_788_640_926,
    0.741_531_185_599_394_439_863_864_773_280_788,
    0.586_087_235_467_691_130_294_144_845_693_013,
    0.405_845_151_377_397_166_906_606_412_076_961,
    0.207_784_955_007_898_467_600_689_403_773_245,
    0.0,
];
/// Kronrod weights, matching [`XGK`].
const WGK: [f64; 8] = [
    0.022_935_322_010_529_224_963_732_008_058_970,
    0.063_092_092_629_978_553_290_700_663_189_204,
    0.104_790_010_322_250_183_839_876_322_541_518,
    0.140_653_259_715_525_918_745_189_590_510_238,
    0.169_004_726_639_267_902_826_583_426_598_550,
    0.190_350_578_064_785_409_913_256_402_421_014,
    0.204_432_940_075_298_892_414_161_999_234_649,
    0.209_482_141_084_727_828_012_999_174_891_714,
];
/// Gauss weights of the embedded 7-point rule (nodes `XGK[1], XGK[3], XGK[5], XGK[7]`).
const WG: [f64; 4] = [
    0.129_484_966_168_869_693_270_611_432_679_082,
    0.279_705_391_489_276_667_901_467_771_423_780,
    0.381_830_050_505_118_944_950_369_775_488_975,
    0.417_959_183_673_469_387_755_102_040_816_327,
];

/// One G7/K15 panel on `[a, b]`: (Kronrod value, |Kronrod - Gauss|).
fn gk15(f: &impl Fn(f64) -> f64, a: f64, b: f64) -> (f64, f64) {
    let c = 0.5 * (a + b);
    let h = 0.5 * (b - a);
    let fc = f(c);
    let mut k = WGK[7] * fc;
    let mut g = WG[3] * fc;
    for j in 0..7 {
        let x = h * XGK[j];
        let s = f(c - x) + f(c + x);
        k += WGK[j] * s;
        if j % 2 == 1 {
            g += WG[j / 2] * s;
        }
    }
    (k * h, ((k - g) * h).abs())
}

/// `int_a^b f` by adaptive Gauss-Kronrod: the panel with the largest error estimate is
/// halved until the summed estimate is below `max(abs_tol, rel_tol |I|)`. The estimate
/// `|K15 - G7|` is pessimistic (the K15 value is far more accurate for smooth `f`).
///
/// # Panics
/// When 20 000 panels do not reach the tolerance (a test bug: a singular integrand).
pub fn integrate(f: impl Fn(f64) -> f64, a: f64, b: f64, abs_tol: f64, rel_tol: f64) -> f64 {
    if a == b {
        return 0.0;
    }
    let mut panels = vec![{
        let (v, e) = gk15(&f, a, b);
        (a, b, v, e)
    }];
    loop {
        let total: f64 = panels.iter().map(|p| p.2).sum();
        let err: f64 = panels.iter().map(|p| p.3).sum();
        if err <= abs_tol.max(rel_tol * total.abs()) {
            return total;
        }
        assert!(
            panels.len() < 20_000,
            "quadrature did not converge: {total} +- {err}"
        );
        let (i, _) = panels
            .iter()
            .enumerate()
            .max_by(|x, y| x.1.3.total_cmp(&y.1.3))
            .unwrap();
        let (lo, hi, _, _) = panels.swap_remove(i);
        let mid = 0.5 * (lo + hi);
        for (l, h) in [(lo, mid), (mid, hi)] {
            let (v, e) = gk15(&f, l, h);
            panels.push((l, h, v, e));
        }
    }
}

// ------------------------------------------------------------------------------------
// Special functions

/// Euler-Mascheroni constant.
const EULER_GAMMA: f64 = 0.577_215_664_901_532_860_6;

/// The exponential integral `E_n(x) = int_1^inf exp(-x t) / t^n dt` for `x > 0`
/// (Numerical Recipes' `expint`: power series for `x <= 1`, modified Lentz continued
/// fraction above).
pub fn exp_int(n: u32, x: f64) -> f64 {
    assert!(x > 0.0, "E_n(x) needs x > 0, got {x}");
    const EPS: f64 = 1e-16;
    let nm1 = n as i64 - 1;
    if x > 1.0 {
        let mut b = x + n as f64;
        let mut c = 1.0 / 1e-300;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (nm1 as f64 + i as f64);
            b += 2.0;
            d = 1.0 / (an * d + b);
            c = b + an / c;
            let del = c * d;
            h *= del;
            if (del - 1.0).abs() < EPS {
                break;
            }
        }
        h * (-x).exp()
    } else {
        let mut ans = if nm1 != 0 {
            1.0 / nm1 as f64
        } else {
            -x.ln() - EULER_GAMMA
        };
        let mut fact = 1.0;
        for i in 1..10_000i64 {
            fact *= -x / i as f64;
            let del = if i != nm1 {
                -fact / (i - nm1) as f64
            } else {
                let psi = -EULER_GAMMA + (1..=nm1).map(|k| 1.0 / k as f64).sum::<f64>();
                fact * (-x.ln() + psi)
            };
            ans += del;
            if del.abs() < ans.abs() * EPS {
                break;
            }
        }
        ans
    }
}

/// `ln Gamma(x)` for `x > 0` (Lanczos, g = 7, 9 terms; about 1e-15).
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // reflection
        return (PI / (PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut s = C[0];
    for (i, c) in C.iter().enumerate().skip(1) {
        s += c / (x + i as f64);
    }
    let t = x + 7.5;
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + s.ln()
}

/// Continued fraction of the incomplete beta function (modified Lentz).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 - qab * x / qap;
    if d.abs() < TINY {
        d = TINY;
    }
    d = 1.0 / d;
    let mut h = d;
    for m in 1..10_000 {
        let m = m as f64;
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 + aa * d;
        if d.abs() < TINY {
            d = TINY;
        }
        c = 1.0 + aa / c;
        if c.abs() < TINY {
            c = TINY;
        }
        d = 1.0 / d;
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

/// The regularised incomplete beta function `I_x(a, b)`.
pub fn beta_inc(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let ln_front = ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln();
    let front = ln_front.exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// Two-sided tail probability of Student's t with `df` degrees of freedom:
/// `P(|T| > t) = I_{df / (df + t^2)}(df / 2, 1 / 2)`.
pub fn student_t_tail(df: f64, t: f64) -> f64 {
    beta_inc(0.5 * df, 0.5, df / (df + t * t))
}

/// `erfc(x)` for `x >= 0`, as the regularised upper incomplete gamma `Q(1/2, x^2)`.
pub fn erfc(x: f64) -> f64 {
    assert!(x >= 0.0);
    gamma_q(0.5, x * x)
}

/// Regularised upper incomplete gamma `Q(a, z)` for `a > 0`, `z >= 0`: its series for
/// `z < a + 1`, its continued fraction (modified Lentz) above.
pub fn gamma_q(a: f64, z: f64) -> f64 {
    if z == 0.0 {
        return 1.0;
    }
    let ln_pref = -z + a * z.ln() - ln_gamma(a);
    if z < a + 1.0 {
        let (mut sum, mut term, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..10_000 {
            ap += 1.0;
            term *= z / ap;
            sum += term;
            if term.abs() < sum.abs() * 1e-16 {
                break;
            }
        }
        1.0 - sum * ln_pref.exp()
    } else {
        let mut b = z + 1.0 - a;
        let mut c = 1.0 / 1e-300;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < 1e-300 {
                d = 1e-300;
            }
            c = b + an / c;
            if c.abs() < 1e-300 {
                c = 1e-300;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-16 {
                break;
            }
        }
        ln_pref.exp() * h
    }
}

/// Solves `tail(x) = alpha` for a decreasing `tail` on `(0, 1e3)` by bisection.
fn invert_tail(tail: impl Fn(f64) -> f64, alpha: f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1e3f64);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if tail(mid) > alpha {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Two-sided critical value of Student's t: `P(|T_df| > t) = alpha`.
pub fn student_t_critical(df: usize, alpha: f64) -> f64 {
    invert_tail(|t| student_t_tail(df as f64, t), alpha)
}

/// Two-sided critical value of the standard normal: `P(|Z| > z) = alpha`.
pub fn z_critical(alpha: f64) -> f64 {
    invert_tail(|z| erfc(z / std::f64::consts::SQRT_2), alpha)
}

/// Per-check false-alarm rate for `m` checks at family-wise rate `alpha_family` (Sidak).
pub fn sidak(alpha_family: f64, m: usize) -> f64 {
    1.0 - (1.0 - alpha_family).powf(1.0 / m as f64)
}

// ------------------------------------------------------------------------------------
// Single scattering of an isotropic point light (REFERENCES 2)

/// A camera ray in an infinite homogeneous medium and an isotropic point light:
/// REFERENCES 2.1's setup. The ray starts at the camera and runs for `t_max` (may be
/// infinite); the light sits at distance `d` from the camera, at angle `gamma` (radians)
/// from the ray direction, with intensity `i0` (W/sr).
#[derive(Clone, Copy, Debug)]
pub struct Airlight {
    /// Scattering coefficient (1 / length).
    pub sigma_s: f64,
    /// Extinction coefficient (1 / length).
    pub sigma_t: f64,
    /// Camera-light distance.
    pub d: f64,
    /// Angle between the ray and the camera-to-light direction (radians, in [0, pi]).
    pub gamma: f64,
    /// Length of the ray segment (may be `f64::INFINITY`).
    pub t_max: f64,
    /// Intensity of the light (W/sr).
    pub i0: f64,
}

/// Isotropic single-scattered radiance, REFERENCES 2.2 (Sun et al. 2005 with absorption):
/// `A0 int_{gamma/2}^{v1} exp(-A1 tan xi) d xi`, the difference of the two `F` values
/// integrated directly, with `exp(-T_sv cos gamma)` folded into the exponent. Needs
/// `0 < gamma < pi`.
pub fn airlight_iso(a: &Airlight) -> f64 {
    assert!(
        a.gamma > 0.0 && a.gamma < PI,
        "use airlight_behind / airlight_ahead"
    );
    let t_sv = a.sigma_t * a.d;
    let (sin_g, cos_g) = a.gamma.sin_cos();
    let a1 = t_sv * sin_g;
    let v1 = if a.t_max.is_infinite() {
        FRAC_PI_2
    } else {
        let t_vp = a.sigma_t * a.t_max;
        FRAC_PI_4 + 0.5 * ((t_vp - t_sv * cos_g) / (t_sv * sin_g)).atan()
    };
    let a0 = a.sigma_s * a.sigma_t * a.i0 / (2.0 * PI * t_sv * sin_g);
    let f = |xi: f64| {
        if xi >= FRAC_PI_2 {
            0.0
        } else {
            (-t_sv * cos_g - a1 * xi.tan()).exp()
        }
    };
    a0 * integrate(f, 0.5 * a.gamma, v1, 0.0, 1e-13)
}

/// Single-scattered radiance with any phase function `phase(mu)`, REFERENCES 2.2's
/// substitution `t = D cos gamma + D sin gamma tan theta` (so `d(t) = D sin gamma /
/// cos theta`, `dt / d^2 = d theta / (D sin gamma)`, and the scattering cosine is
/// `mu = -sin theta`, REFERENCES 3). Needs `0 < gamma < pi`.
pub fn airlight_theta(a: &Airlight, phase: impl Fn(f64) -> f64) -> f64 {
    assert!(a.gamma > 0.0 && a.gamma < PI, "use airlight_t");
    let (sin_g, cos_g) = a.gamma.sin_cos();
    let h = a.d * sin_g; // closest approach of the ray line to the light
    let th0 = a.gamma - FRAC_PI_2; // t = 0
    let th1 = if a.t_max.is_infinite() {
        FRAC_PI_2
    } else {
        ((a.t_max - a.d * cos_g) / h).atan()
    };
    let f = |th: f64| {
        if th >= FRAC_PI_2 {
            return 0.0;
        }
        let (s, c) = th.sin_cos();
        let t = a.d * cos_g + h * s / c;
        let dist = h / c;
        a.sigma_s * a.i0 * phase(-s) * (-a.sigma_t * (t + dist)).exp() / h
    };
    integrate(f, th0, th1, 0.0, 1e-13)
}

/// The same integral in the ray parameter `t` (REFERENCES 2.1 as written), split at the
/// closest approach; works for every `gamma` (at `gamma = 0` only with the light beyond
/// the segment). `t_max` must be finite.
pub fn airlight_t(a: &Airlight, phase: impl Fn(f64) -> f64) -> f64 {
    assert!(a.t_max.is_finite());
    let (sin_g, cos_g) = a.gamma.sin_cos();
    let (lx, lz) = (a.d * sin_g, a.d * cos_g); // light in the plane, ray along +z
    let f = |t: f64| {
        let (dx, dz) = (-lx, t - lz); // light -> scattering point
        let dist2 = dx * dx + dz * dz;
        let dist = dist2.sqrt();
        // propagation before: (dx, dz) / dist; after: towards the camera, -z
        let mu = -dz / dist;
        a.sigma_s * a.i0 * phase(mu) * (-a.sigma_t * (t + dist)).exp() / dist2
    };
    let t_c = lz.clamp(0.0, a.t_max);
    integrate(f, 0.0, t_c, 0.0, 1e-13) + integrate(f, t_c, a.t_max, 0.0, 1e-13)
}

/// Isotropic single scattering with the light behind the camera on the ray line
/// (`gamma = pi`), REFERENCES 2.2: `sigma_s I0 e^{sigma_t D} / (4 pi) [E2(2 sigma_t D) /
/// D - E2(2 sigma_t (D + t_max)) / (D + t_max)]`.
pub fn airlight_behind(sigma_s: f64, sigma_t: f64, i0: f64, d: f64, t_max: f64) -> f64 {
    let far = if t_max.is_infinite() {
        0.0
    } else {
        // e^{sigma_t D} E2(2 sigma_t (D + t)) folded: E2(x) ~ e^{-x}, no overflow here
        exp_int(2, 2.0 * sigma_t * (d + t_max)) / (d + t_max)
    };
    sigma_s * i0 * (sigma_t * d).exp() / (4.0 * PI) * (exp_int(2, 2.0 * sigma_t * d) / d - far)
}

/// Isotropic single scattering with the light ahead on the ray line beyond the segment
/// (`gamma = 0`, `D > t_max`), REFERENCES 2.2.
pub fn airlight_ahead(sigma_s: f64, sigma_t: f64, i0: f64, d: f64, t_max: f64) -> f64 {
    assert!(d > t_max);
    sigma_s * i0 * (-sigma_t * d).exp() / (4.0 * PI) * t_max / (d * (d - t_max))
}

// ------------------------------------------------------------------------------------
// Batch statistics (REFERENCES 8)

/// The means of `K` independent batches of one estimator (different seeds).
#[derive(Clone, Debug, Default)]
pub struct Batches {
    /// One mean per batch.
    pub means: Vec<f64>,
}

impl Batches {
    /// From batch means.
    pub fn new(means: Vec<f64>) -> Self {
        Self { means }
    }

    /// Number of batches.
    pub fn k(&self) -> usize {
        self.means.len()
    }

    /// Grand mean.
    pub fn mean(&self) -> f64 {
        self.means.iter().sum::<f64>() / self.k() as f64
    }

    /// Standard error of the grand mean, `s_K / sqrt(K)`.
    pub fn std_err(&self) -> f64 {
        let m = self.mean();
        let k = self.k() as f64;
        let var = self.means.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (k - 1.0);
        (var / k).sqrt()
    }

    /// Acceptance half-width `t_{K-1, alpha} s_K / sqrt(K) + eps_ref`.
    pub fn tolerance(&self, alpha: f64, eps_ref: f64) -> f64 {
        student_t_critical(self.k() - 1, alpha) * self.std_err() + eps_ref
    }

    /// Asserts `|mean - reference| <= tolerance(alpha, eps_ref)` and prints the figures;
    /// returns the deviation in standard errors.
    pub fn check(&self, name: &str, reference: f64, alpha: f64, eps_ref: f64) -> f64 {
        let (mean, se) = (self.mean(), self.std_err());
        let tol = self.tolerance(alpha, eps_ref);
        let dev = (mean - reference) / se;
        println!(
            "{name}: mean {mean:.6e} reference {reference:.6e} rel diff {:+.2e} ({dev:+.2} se) \
             tolerance {tol:.2e} ({:.2e} rel, K = {}, alpha = {alpha:.0e})",
            (mean - reference) / reference,
            tol / reference.abs(),
            self.k()
        );
        assert!(
            (mean - reference).abs() <= tol,
            "{name}: mean {mean} vs reference {reference}: |diff| {} > tolerance {tol} \
             ({dev:.2} standard errors)",
            (mean - reference).abs()
        );
        dev
    }
}
