//! The density-estimation kernels and the progressive radius rule shared by the photon
//! integrators (`photon` gathers photons with them, `reverse` camera points): one home
//! instead of `reverse` reaching into `photon`'s private constants.

use std::f32::consts::FRAC_1_PI;
use std::fmt;
use std::str::FromStr;

/// Surface photons (or camera points) count at a hit only when the cosine between their
/// surface normal and the hit's exceeds this (keeps those of one face of a box off the
/// adjacent face).
pub const NORMAL_COS: f32 = 0.8;

/// A normalised 2D kernel `K(u)`, `u = d^2 / r^2 in [0, 1]`, with
/// `int_disk K(d^2 / r^2) / r^2 dA = 1`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// `1 / pi`.
    Constant,
    /// Silverman's biweight `3 / pi (1 - u)^2`.
    Biweight,
}

impl Kernel {
    /// `K(u)` for `u` in `[0, 1]`.
    #[inline(always)]
    pub fn eval(self, u: f32) -> f32 {
        match self {
            Kernel::Constant => FRAC_1_PI,
            Kernel::Biweight => {
                let a = 1.0 - u;
                3.0 * FRAC_1_PI * a * a
            }
        }
    }

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Constant => "constant",
            Kernel::Biweight => "biweight",
        }
    }
}

impl FromStr for Kernel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "constant" => Ok(Kernel::Constant),
            "biweight" => Ok(Kernel::Biweight),
            _ => Err(format!("expected constant or biweight, found `{s}`")),
        }
    }
}

impl fmt::Display for Kernel {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The progressive factor `s_i^2 = prod_{j=1}^{i-1} (j + alpha) / (j + 1)` of pass `i`
/// (1-based; `s_1 = 1`): Knaus & Zwicker's `r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1)`.
/// It falls like `i^(alpha - 1)`.
pub fn progressive_scale_sq(pass: u32, alpha: f32) -> f64 {
    let a = alpha as f64;
    (1..pass.max(1)).fold(1.0f64, |s, j| s * (j as f64 + a) / (j as f64 + 1.0))
}

/// The kernel weight `K(u) / r^2` of a photon at squared distance `dist_sq` with radius
/// squared `radius_sq`; 0 outside the disk or for a zero radius.
#[inline(always)]
pub fn kernel_weight(kernel: Kernel, dist_sq: f32, radius_sq: f32) -> f32 {
    if radius_sq <= 0.0 || dist_sq > radius_sq {
        return 0.0;
    }
    kernel.eval(dist_sq / radius_sq) / radius_sq
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progressive_factor_follows_the_recurrence() {
        let a = 2.0 / 3.0;
        assert_eq!(progressive_scale_sq(1, a), 1.0);
        for i in 1..50u32 {
            let r = progressive_scale_sq(i + 1, a) / progressive_scale_sq(i, a);
            let want = (i as f64 + a as f64) / (i as f64 + 1.0);
            assert!((r - want).abs() < 1e-12);
        }
        // falls like i^(alpha - 1): s_i^2 i^(1 - alpha) tends to 1 / Gamma(1 + alpha)
        let c = progressive_scale_sq(100_000, a) * 100_000f64.powf(1.0 - a as f64);
        assert!((c - 1.0 / 0.902_745_292_950_934).abs() < 1e-3, "{c}");
    }

    /// Both kernels integrate to 1 over the unit disk (midpoint rule in `u = d^2`:
    /// `int_disk K(d^2) dA = pi int_0^1 K(u) du`).
    #[test]
    fn kernels_are_normalised() {
        for k in [Kernel::Constant, Kernel::Biweight] {
            let n = 100_000;
            let s: f64 = (0..n)
                .map(|i| k.eval((i as f32 + 0.5) / n as f32) as f64)
                .sum::<f64>()
                * std::f64::consts::PI
                / n as f64;
            assert!((s - 1.0).abs() < 1e-5, "{k}: {s}");
        }
    }
}
