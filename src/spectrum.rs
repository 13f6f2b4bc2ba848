//! RGB radiometric quantities (linear, Rec.709 primaries).

use serde::{Deserialize, Serialize};
use std::ops::{Add, AddAssign, Div, DivAssign, Index, Mul, MulAssign, Sub};

/// A linear RGB triple: radiance, power, albedo or a per-channel coefficient.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rgb {
    /// Red.
    pub r: f32,
    /// Green.
    pub g: f32,
    /// Blue.
    pub b: f32,
}

impl Rgb {
    /// All zero.
    pub const BLACK: Rgb = Rgb::splat(0.0);
    /// All one.
    pub const WHITE: Rgb = Rgb::splat(1.0);

    /// From three channels.
    #[inline]
    pub const fn new(r: f32, g: f32, b: f32) -> Self {
        Self { r, g, b }
    }

    /// The same value in every channel.
    #[inline]
    pub const fn splat(v: f32) -> Self {
        Self { r: v, g: v, b: v }
    }

    /// Rec.709 luminance.
    #[inline]
    pub fn luminance(&self) -> f32 {
        0.2126 * self.r + 0.7152 * self.g + 0.0722 * self.b
    }

    /// Largest channel.
    #[inline]
    pub fn max_channel(&self) -> f32 {
        self.r.max(self.g).max(self.b)
    }

    /// Mean of the channels.
    #[inline]
    pub fn average(&self) -> f32 {
        (self.r + self.g + self.b) / 3.0
    }

    /// True when every channel is zero.
    #[inline]
    pub fn is_black(&self) -> bool {
        self.r == 0.0 && self.g == 0.0 && self.b == 0.0
    }

    /// True when every channel is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.r.is_finite() && self.g.is_finite() && self.b.is_finite()
    }

    /// Applies `f` to each channel.
    #[inline]
    pub fn map(self, f: impl Fn(f32) -> f32) -> Self {
        Self::new(f(self.r), f(self.g), f(self.b))
    }

    /// Per-channel `exp(-self)`: transmittance of an optical depth.
    #[inline]
    pub fn exp_neg(self) -> Self {
        self.map(|v| (-v).exp())
    }

    /// Channels as an array.
    #[inline]
    pub fn to_array(self) -> [f32; 3] {
        [self.r, self.g, self.b]
    }
}

impl From<[f32; 3]> for Rgb {
    fn from(a: [f32; 3]) -> Self {
        Self::new(a[0], a[1], a[2])
    }
}

impl Index<usize> for Rgb {
    type Output = f32;
    #[inline]
    fn index(&self, i: usize) -> &f32 {
        match i {
            0 => &self.r,
            1 => &self.g,
            _ => &self.b,
        }
    }
}

macro_rules! rgb_binop {
    ($tr:ident, $f:ident, $tra:ident, $fa:ident, $op:tt) => {
        impl $tr for Rgb {
            type Output = Rgb;
            #[inline]
            fn $f(self, o: Rgb) -> Rgb {
                Rgb::new(self.r $op o.r, self.g $op o.g, self.b $op o.b)
            }
        }
        impl $tr<f32> for Rgb {
            type Output = Rgb;
            #[inline]
            fn $f(self, o: f32) -> Rgb {
                Rgb::new(self.r $op o, self.g $op o, self.b $op o)
            }
        }
        impl $tra for Rgb {
            #[inline]
            fn $fa(&mut self, o: Rgb) {
                *self = *self $op o;
            }
        }
        impl $tra<f32> for Rgb {
            #[inline]
            fn $fa(&mut self, o: f32) {
                *self = *self $op o;
            }
        }
    };
}
rgb_binop!(Add, add, AddAssign, add_assign, +);
rgb_binop!(Mul, mul, MulAssign, mul_assign, *);
rgb_binop!(Div, div, DivAssign, div_assign, /);

impl Sub for Rgb {
    type Output = Rgb;
    #[inline]
    fn sub(self, o: Rgb) -> Rgb {
        Rgb::new(self.r - o.r, self.g - o.g, self.b - o.b)
    }
}

impl Mul<Rgb> for f32 {
    type Output = Rgb;
    #[inline]
    fn mul(self, o: Rgb) -> Rgb {
        o * self
    }
}

impl std::iter::Sum for Rgb {
    fn sum<I: Iterator<Item = Rgb>>(iter: I) -> Rgb {
        iter.fold(Rgb::BLACK, |a, b| a + b)
    }
}

/// Blackbody emission: Planck's law, the CIE 1931 colour matching functions, and the
/// normalised blackbody colour in linear sRGB (Rec.709 primaries, D65 white) that
/// emissive media map temperatures through.
///
/// # Convention (as pbrt-v4's `BlackbodySpectrum`)
/// The spectrum of temperature `T` is Planck's law divided by its value at the peak
/// wavelength (Wien's law, `lambda_max = b / T`, `b = 2.8977721e-3 m K`), so its largest
/// value is 1 whatever `T`; [`blackbody_rgb`](blackbody::blackbody_rgb) integrates it against the colour matching
/// functions over 360-830 nm (1 nm steps), divides by the integral of `y-bar` (so a flat
/// spectrum of value 1 has luminance `Y = 1`) and converts XYZ to linear sRGB with the
/// standard D65 matrix, clamping negative (out-of-gamut) channels to 0. Most of a cool
/// blackbody's peak-normalised spectrum lies in the infrared: about (0.011, 0.0016, 0)
/// at 1500 K, (0.33, 0.12, 0.018) at 2400 K, (0.92, 0.87, 0.92) at 6500 K. The colour matching functions are the multi-lobe Gaussian fit of
/// Wyman, Sloan and Shirley (JCGT 2013), within about 1 % of the tabulated CIE 1931
/// 2-degree observer.
///
/// ```
/// use hashbeam::spectrum::blackbody::blackbody_rgb;
/// let warm = blackbody_rgb(1800.0);
/// let hot = blackbody_rgb(10_000.0);
/// assert!(warm.r > warm.b && hot.b > hot.r);
/// ```
pub mod blackbody {
    use super::Rgb;
    use std::sync::LazyLock;

    /// Planck's constant (J s), as pbrt-v4.
    const H: f64 = 6.626_069_57e-34;
    /// Speed of light (m / s).
    const C: f64 = 299_792_458.0;
    /// Boltzmann's constant (J / K), as pbrt-v4.
    const K_B: f64 = 1.380_648_8e-23;
    /// Wien's displacement constant (m K).
    pub const WIEN: f64 = 2.897_772_1e-3;
    /// Temperatures at or below this (kelvin) emit nothing (pbrt-v4's grid media).
    pub const MIN_TEMPERATURE: f32 = 100.0;
    /// Highest temperature of the lookup table (kelvin); hotter values are clamped.
    pub const MAX_TEMPERATURE: f32 = 100_000.0;
    /// Entries of the lookup table (log-spaced in temperature).
    const TABLE: usize = 1024;

    /// Planck's spectral radiance at wavelength `lambda_nm` (nanometres) and
    /// temperature `t` (kelvin), in W / (sr m^3); 0 for `t <= 0`.
    pub fn planck(lambda_nm: f64, t: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        let l = lambda_nm * 1e-9;
        2.0 * H * C * C / (l.powi(5) * ((H * C / (l * K_B * t)).exp_m1()))
    }

    /// Planck's law at `t` normalised to 1 at its peak wavelength (Wien's law).
    pub fn normalized(lambda_nm: f64, t: f64) -> f64 {
        if t <= 0.0 {
            return 0.0;
        }
        planck(lambda_nm, t) / planck(WIEN / t * 1e9, t)
    }

    /// The CIE 1931 colour matching functions `(x-bar, y-bar, z-bar)` at `lambda_nm`
    /// (the Wyman-Sloan-Shirley multi-lobe fit).
    pub fn cie_xyz(lambda_nm: f64) -> [f64; 3] {
        let g = |x: f64, mu: f64, s1: f64, s2: f64| {
            let s = if x < mu { s1 } else { s2 };
            let u = (x - mu) / s;
            (-0.5 * u * u).exp()
        };
        let x = lambda_nm;
        [
            1.056 * g(x, 599.8, 37.9, 31.0) + 0.362 * g(x, 442.0, 16.0, 26.7)
                - 0.065 * g(x, 501.1, 20.4, 26.2),
            0.821 * g(x, 568.8, 46.9, 40.5) + 0.286 * g(x, 530.9, 16.3, 31.1),
            1.217 * g(x, 437.0, 11.8, 36.0) + 0.681 * g(x, 459.0, 26.0, 13.8),
        ]
    }

    /// Linear sRGB (D65) from CIE XYZ.
    pub fn xyz_to_srgb(xyz: [f64; 3]) -> [f64; 3] {
        let [x, y, z] = xyz;
        [
            3.240_454_2 * x - 1.537_138_5 * y - 0.498_531_4 * z,
            -0.969_266_0 * x + 1.876_010_8 * y + 0.041_556_0 * z,
            0.055_643_4 * x - 0.204_025_9 * y + 1.057_225_2 * z,
        ]
    }

    /// CIE XYZ of the normalised blackbody spectrum at `t` kelvin (see the module
    /// documentation), by the 1 nm rule over 360-830 nm; 0 for `t <= 0`.
    pub fn xyz(t: f64) -> [f64; 3] {
        let mut s = [0.0f64; 3];
        let mut y_int = 0.0f64;
        for l in 360..=830 {
            let l = l as f64;
            let c = cie_xyz(l);
            let b = normalized(l, t);
            for k in 0..3 {
                s[k] += b * c[k];
            }
            y_int += c[1];
        }
        s.map(|v| v / y_int)
    }

    /// The normalised blackbody colour at `t` kelvin in linear sRGB, computed exactly
    /// (471 evaluations of Planck's law); black at or below [`MIN_TEMPERATURE`].
    /// Renders use the table behind [`blackbody_rgb`].
    pub fn blackbody_rgb_exact(t: f32) -> Rgb {
        if t.is_nan() || t <= MIN_TEMPERATURE {
            return Rgb::BLACK;
        }
        let [r, g, b] = xyz_to_srgb(xyz(t as f64));
        // out of the sRGB gamut (a slightly negative blue below about 2000 K): clamped
        Rgb::new(r.max(0.0) as f32, g.max(0.0) as f32, b.max(0.0) as f32)
    }

    static RGB_TABLE: LazyLock<Vec<Rgb>> = LazyLock::new(|| {
        (0..TABLE)
            .map(|i| blackbody_rgb_exact(table_temperature(i)))
            .collect()
    });

    /// Temperature of table entry `i`: log-spaced from [`MIN_TEMPERATURE`] to
    /// [`MAX_TEMPERATURE`] (entry 0 a hair above the minimum, so it is not black).
    fn table_temperature(i: usize) -> f32 {
        let (lo, hi) = ((MIN_TEMPERATURE as f64).ln(), (MAX_TEMPERATURE as f64).ln());
        let x = lo + (hi - lo) * i as f64 / (TABLE - 1) as f64;
        (x.exp() as f32).max(MIN_TEMPERATURE * (1.0 + 1e-6))
    }

    /// The normalised blackbody colour at `t` kelvin in linear sRGB (see the module
    /// documentation): black at or below [`MIN_TEMPERATURE`] (and for NaN), clamped at
    /// [`MAX_TEMPERATURE`]; interpolated linearly in `ln t` from a table of 1024 exact
    /// values (within 1e-3 of [`blackbody_rgb_exact`], tested).
    pub fn blackbody_rgb(t: f32) -> Rgb {
        if t.is_nan() || t <= MIN_TEMPERATURE {
            return Rgb::BLACK;
        }
        let table = &*RGB_TABLE;
        let (lo, hi) = (MIN_TEMPERATURE.ln(), MAX_TEMPERATURE.ln());
        let x = (t.min(MAX_TEMPERATURE).ln() - lo) / (hi - lo) * (TABLE - 1) as f32;
        let i = (x.floor() as usize).min(TABLE - 2);
        let f = (x - i as f32).clamp(0.0, 1.0);
        table[i] * (1.0 - f) + table[i + 1] * f
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        /// The table agrees with the exact integral between its entries.
        #[test]
        fn table_matches_exact() {
            for k in 0..400 {
                let t = 101.0 * (1000.0f32).powf(k as f32 / 400.0);
                let (a, b) = (blackbody_rgb(t), blackbody_rgb_exact(t));
                let d = (a - b).map(f32::abs).max_channel();
                assert!(d < 1e-3 * b.max_channel().max(1e-3), "{t}: {a:?} vs {b:?}");
            }
            assert_eq!(blackbody_rgb(50.0), Rgb::BLACK);
            assert_eq!(blackbody_rgb(f32::NAN), Rgb::BLACK);
        }

        /// Normalisation: the normalised spectrum peaks at 1 (brute-force maximum over
        /// 100 nm to 20 um in 0.05 nm steps: the grid misses the peak by at most
        /// 0.025 nm; Wien's constant agrees with Planck's law's peak to about 1e-9).
        #[test]
        fn normalised_peak_is_one() {
            for t in [800.0, 2856.0, 6500.0] {
                let peak = (2000..400_000)
                    .map(|l| normalized(l as f64 * 0.05, t))
                    .fold(0.0f64, f64::max);
                assert!((peak - 1.0).abs() < 1e-6, "{t}: {peak}");
            }
        }
    }
}
