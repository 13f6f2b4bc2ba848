//! Random numbers keyed by the work item, and warps from uniform numbers to directions.
//!
//! Randomness is a function of the work item's global index, never of the thread: a
//! render draws its numbers from `Rng::keyed(&[seed, stream, pass, item])`, so the image
//! is identical for any thread count. Warps take uniform numbers in `[0, 1)` and return
//! the sample (and its pdf where it is not a constant).

use crate::math::{Vec2, Vec3};
use std::f32::consts::{FRAC_1_PI, PI};

/// Streams that separate the random numbers of different stages with the same indices.
pub mod stream {
    /// Camera paths.
    pub const CAMERA: u64 = 1;
    /// Photon (light) paths.
    pub const PHOTON: u64 = 2;
    /// Dataset generation.
    pub const DATASET: u64 = 3;
    /// Query streams of the benchmarks.
    pub const QUERY: u64 = 4;
    /// Tests.
    pub const TEST: u64 = 5;
    /// Sensor samples (`hashbeam measure`).
    pub const SENSOR: u64 = 6;
}

/// SplitMix64 finaliser: a bijective 64-bit mix.
#[inline]
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hashes a key of several words into one 64-bit value.
#[inline]
pub fn hash_key(key: &[u64]) -> u64 {
    let mut h = 0x9e37_79b9_7f4a_7c15u64;
    for &k in key {
        h = mix64(h ^ k.wrapping_add(0x9e37_79b9_7f4a_7c15).wrapping_add(h << 6));
    }
    h
}

/// PCG32 (O'Neill 2014, XSH-RR): small, fast, statistically good; seeded from a key.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
    inc: u64,
}

impl Rng {
    const MUL: u64 = 6_364_136_223_846_793_005;

    /// Generator whose sequence depends only on `key`.
    pub fn keyed(key: &[u64]) -> Self {
        let h = hash_key(key);
        Self::from_seed(h, mix64(h ^ 0xda94_2042_e4dd_58b5))
    }

    /// Generator from a seed and a stream selector.
    pub fn from_seed(seed: u64, seq: u64) -> Self {
        let mut r = Rng {
            state: 0,
            inc: (seq << 1) | 1,
        };
        r.next_u32();
        r.state = r.state.wrapping_add(seed);
        r.next_u32();
        r
    }

    /// Next 32 random bits.
    #[inline]
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(Self::MUL).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// Next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        ((self.next_u32() as u64) << 32) | self.next_u32() as u64
    }

    /// Uniform in `[0, 1)` (24 random bits, never 1).
    #[inline]
    pub fn uniform(&mut self) -> f32 {
        (self.next_u32() >> 8) as f32 * (1.0 / 16_777_216.0)
    }

    /// Uniform in `[0, 1)` in double precision (53 bits).
    #[inline]
    pub fn uniform_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / 9_007_199_254_740_992.0)
    }

    /// Two uniforms.
    #[inline]
    pub fn uniform2(&mut self) -> Vec2 {
        let a = self.uniform();
        Vec2::new(a, self.uniform())
    }

    /// Uniform integer in `[0, n)` (Lemire's method); `n` must be positive.
    #[inline]
    pub fn below(&mut self, n: u32) -> u32 {
        debug_assert!(n > 0);
        ((self.next_u32() as u64 * n as u64) >> 32) as u32
    }

    /// Standard normal deviate (Box-Muller).
    pub fn normal(&mut self) -> f32 {
        let u1 = 1.0 - self.uniform_f64();
        let u2 = self.uniform_f64();
        ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
    }
}

/// Uniform direction on the unit sphere; pdf `1 / (4 pi)`.
#[inline]
pub fn uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Pdf of [`uniform_sphere`] in solid angle.
pub const UNIFORM_SPHERE_PDF: f32 = 0.25 * FRAC_1_PI;

/// Concentric map of the square to the unit disk (Shirley-Chiu).
#[inline]
pub fn concentric_disk(u: Vec2) -> Vec2 {
    let o = 2.0 * u - Vec2::ONE;
    if o.x == 0.0 && o.y == 0.0 {
        return Vec2::ZERO;
    }
    let (r, theta) = if o.x.abs() > o.y.abs() {
        (o.x, PI / 4.0 * (o.y / o.x))
    } else {
        (o.y, PI / 2.0 - PI / 4.0 * (o.x / o.y))
    };
    Vec2::new(r * theta.cos(), r * theta.sin())
}

/// Cosine-weighted direction about +z; pdf `cos(theta) / pi`.
#[inline]
pub fn cosine_hemisphere(u: Vec2) -> Vec3 {
    let d = concentric_disk(u);
    let z = (1.0 - d.length_squared()).max(0.0).sqrt();
    Vec3::new(d.x, d.y, z)
}

/// Uniform direction in the cone `cos(theta) >= cos_max` about +z; pdf
/// `1 / (2 pi (1 - cos_max))`.
#[inline]
pub fn uniform_cone(u: Vec2, cos_max: f32) -> Vec3 {
    let cos_t = 1.0 - u.x * (1.0 - cos_max);
    let sin_t = (1.0 - cos_t * cos_t).max(0.0).sqrt();
    let phi = 2.0 * PI * u.y;
    Vec3::new(sin_t * phi.cos(), sin_t * phi.sin(), cos_t)
}

/// Uniform barycentric coordinates `(b0, b1)` on a triangle (b2 = 1 - b0 - b1).
#[inline]
pub fn uniform_triangle(u: Vec2) -> Vec2 {
    // Heitz 2019, area-preserving, low distortion.
    let (b0, b1) = if u.x < u.y {
        let b0 = u.x / 2.0;
        (b0, u.y - b0)
    } else {
        let b1 = u.y / 2.0;
        (u.x - b1, b1)
    };
    Vec2::new(b0, b1)
}

/// Power heuristic (beta = 2) for multiple importance sampling.
#[inline]
pub fn power_heuristic(pdf_a: f32, pdf_b: f32) -> f32 {
    let a = pdf_a * pdf_a;
    let b = pdf_b * pdf_b;
    if a == 0.0 && b == 0.0 {
        0.0
    } else {
        a / (a + b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keyed_rng_depends_on_key_only() {
        let mut a = Rng::keyed(&[1, 2, 3]);
        let mut b = Rng::keyed(&[1, 2, 3]);
        let mut c = Rng::keyed(&[1, 2, 4]);
        let xa: Vec<u32> = (0..8).map(|_| a.next_u32()).collect();
        let xb: Vec<u32> = (0..8).map(|_| b.next_u32()).collect();
        let xc: Vec<u32> = (0..8).map(|_| c.next_u32()).collect();
        assert_eq!(xa, xb);
        assert_ne!(xa, xc);
    }

    #[test]
    fn uniform_mean_and_range() {
        let mut r = Rng::keyed(&[7]);
        let n = 200_000;
        let mut s = 0.0f64;
        for _ in 0..n {
            let u = r.uniform();
            assert!((0.0..1.0).contains(&u));
            s += u as f64;
        }
        let mean = s / n as f64;
        // sd of the mean = sqrt(1/12 / n) = 6.5e-4; 5 sigma
        assert!((mean - 0.5).abs() < 5.0 * (1.0f64 / 12.0 / n as f64).sqrt());
    }

    #[test]
    fn warps_are_unit_and_in_domain() {
        let mut r = Rng::keyed(&[9]);
        for _ in 0..10_000 {
            let u = r.uniform2();
            assert!((uniform_sphere(u).length() - 1.0).abs() < 1e-5);
            let c = cosine_hemisphere(u);
            assert!((c.length() - 1.0).abs() < 1e-4 && c.z >= 0.0);
            let k = uniform_cone(u, 0.9);
            assert!(k.z >= 0.9 - 1e-6);
            let b = uniform_triangle(u);
            assert!(b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 + 1e-6);
        }
    }
}
