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

/// Samples per scrambled sequence of [`pixel_point`] (`sobol_burley`'s limit).
pub const PIXEL_SEQUENCE_LEN: u64 = 1 << 16;

/// The position in `[0, 1)^2` of camera sample `s` within its pixel: point `s` of an
/// Owen-scrambled Sobol sequence (Burley 2020, the `sobol_burley` crate; dimensions 0
/// and 1) whose scramble is keyed by `key` (the render's seed and the pixel) and by
/// `s / 2^16`, so every run of 2^16 consecutive samples of a pixel is its own
/// sequence. Each point is uniform on the square (the estimate stays unbiased) and the
/// first `n` points of a sequence are stratified like a `(0, 2)`-sequence: a pixel that
/// an edge crosses (a light seen directly, a silhouette) converges faster than with
/// independent jitter. A pure function of `key` and `s`: the image does not depend on
/// the thread count or on how the samples are grouped into passes.
///
/// ```
/// use hashbeam::sampling::pixel_point;
/// // 16 points: one in every cell of a 4 x 4 grid
/// let mut cells = [0u32; 16];
/// for s in 0..16 {
///     let u = pixel_point(&[7, 42], s);
///     cells[(u.y * 4.0) as usize * 4 + (u.x * 4.0) as usize] += 1;
/// }
/// assert!(cells.iter().all(|&c| c == 1));
/// ```
pub fn pixel_point(key: &[u64], s: u64) -> Vec2 {
    let seed = hash_key(&[hash_key(key), s / PIXEL_SEQUENCE_LEN]);
    let seed = (seed ^ (seed >> 32)) as u32;
    let i = (s % PIXEL_SEQUENCE_LEN) as u32;
    Vec2::new(
        sobol_burley::sample(i, 0, seed),
        sobol_burley::sample(i, 1, seed),
    )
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

/// A piecewise-constant density on `[0, 1)` with `n` equal bins, proportional to a
/// non-negative function (pbrt-v4's `PiecewiseConstant1D`); a function that is zero
/// everywhere gives the uniform density. Negative and non-finite values count as zero.
///
/// ```
/// use hashbeam::sampling::Distribution1D;
/// let d = Distribution1D::new(&[1.0, 3.0]);
/// let (x, pdf, bin) = d.sample(0.5);
/// assert_eq!(bin, 1);
/// assert!((pdf - 1.5).abs() < 1e-6 && (d.pdf(x) - pdf).abs() < 1e-6);
/// assert!((d.invert(x) - 0.5).abs() < 1e-6);
/// ```
#[derive(Clone, Debug)]
pub struct Distribution1D {
    func: Vec<f32>,
    /// `n + 1` entries from 0 to 1.
    cdf: Vec<f32>,
    /// Integral of `func` over `[0, 1)` (0 when the function is zero).
    integral: f32,
}

impl Distribution1D {
    /// The density proportional to `func` (an empty slice is one zero bin).
    pub fn new(func: &[f32]) -> Self {
        let mut func: Vec<f32> = func
            .iter()
            .map(|&f| if f.is_finite() && f > 0.0 { f } else { 0.0 })
            .collect();
        if func.is_empty() {
            func.push(0.0);
        }
        let n = func.len();
        let mut cdf = Vec::with_capacity(n + 1);
        cdf.push(0.0f32);
        let mut acc = 0.0f64;
        let mut sums = Vec::with_capacity(n);
        for &f in &func {
            acc += f as f64;
            sums.push(acc);
        }
        let total = acc;
        if total > 0.0 {
            cdf.extend(sums.iter().map(|s| (s / total) as f32));
        } else {
            cdf.extend((1..=n).map(|i| i as f32 / n as f32));
        }
        cdf[n] = 1.0;
        Self {
            func,
            cdf,
            integral: (total / n as f64) as f32,
        }
    }

    /// Number of bins.
    pub fn len(&self) -> usize {
        self.func.len()
    }

    /// Always false (there is at least one bin).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Integral of the function over `[0, 1)`.
    pub fn integral(&self) -> f32 {
        self.integral
    }

    /// A point `x` in `[0, 1)` from the uniform number `u`, its density and its bin.
    #[inline]
    pub fn sample(&self, u: f32) -> (f32, f32, usize) {
        let n = self.func.len();
        let o = self.cdf.partition_point(|&c| c <= u).clamp(1, n) - 1;
        let (lo, hi) = (self.cdf[o], self.cdf[o + 1]);
        let du = if hi > lo {
            ((u - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        let x = ((o as f32 + du) / n as f32).min(1.0 - f32::EPSILON / 2.0);
        (x, self.bin_pdf(o), o)
    }

    /// The density at `x` in `[0, 1)` (values outside are clamped into it).
    #[inline]
    pub fn pdf(&self, x: f32) -> f32 {
        self.bin_pdf(self.bin(x))
    }

    /// The uniform number that [`Distribution1D::sample`] maps to `x` (the inverse of the
    /// warp, exact up to rounding where the density is positive).
    #[inline]
    pub fn invert(&self, x: f32) -> f32 {
        let n = self.func.len();
        let o = self.bin(x);
        let t = (x * n as f32 - o as f32).clamp(0.0, 1.0);
        self.cdf[o] + t * (self.cdf[o + 1] - self.cdf[o])
    }

    #[inline]
    fn bin(&self, x: f32) -> usize {
        let n = self.func.len();
        ((x * n as f32).max(0.0) as usize).min(n - 1)
    }

    #[inline]
    fn bin_pdf(&self, o: usize) -> f32 {
        if self.integral > 0.0 {
            self.func[o] / self.integral
        } else {
            1.0
        }
    }
}

/// A piecewise-constant density on `[0, 1)^2` over an `nu x nv` grid of cells, row-major
/// with `v` the row (pbrt-v4's `PiecewiseConstant2D`): `v` from the marginal density of
/// the rows' integrals, then `u` from that row's conditional density.
///
/// ```
/// use hashbeam::math::Vec2;
/// use hashbeam::sampling::Distribution2D;
/// // 2 x 2 cells: all the weight in the top-right cell (u in [0.5, 1), v in [0, 0.5))
/// let d = Distribution2D::new(&[0.0, 1.0, 0.0, 0.0], 2, 2);
/// let (p, pdf) = d.sample(Vec2::new(0.3, 0.7));
/// assert!(p.x >= 0.5 && p.y < 0.5 && (pdf - 4.0).abs() < 1e-6);
/// assert_eq!(d.pdf(Vec2::new(0.2, 0.2)), 0.0);
/// ```
#[derive(Clone, Debug)]
pub struct Distribution2D {
    conditional: Vec<Distribution1D>,
    marginal: Distribution1D,
}

impl Distribution2D {
    /// The density proportional to `func` (`nu * nv` values, row-major; a length that
    /// does not match is padded with zeros or cut).
    pub fn new(func: &[f32], nu: usize, nv: usize) -> Self {
        let (nu, nv) = (nu.max(1), nv.max(1));
        let conditional: Vec<Distribution1D> = (0..nv)
            .map(|v| {
                let row: Vec<f32> = (0..nu)
                    .map(|u| func.get(v * nu + u).copied().unwrap_or(0.0))
                    .collect();
                Distribution1D::new(&row)
            })
            .collect();
        let marginal =
            Distribution1D::new(&conditional.iter().map(|c| c.integral).collect::<Vec<_>>());
        Self {
            conditional,
            marginal,
        }
    }

    /// Integral of the function over the unit square.
    pub fn integral(&self) -> f32 {
        self.marginal.integral
    }

    /// A point of the unit square from two uniform numbers, and its density.
    #[inline]
    pub fn sample(&self, u: Vec2) -> (Vec2, f32) {
        let (v, pdf_v, row) = self.marginal.sample(u.y);
        let (x, pdf_u, _) = self.conditional[row].sample(u.x);
        (Vec2::new(x, v), pdf_v * pdf_u)
    }

    /// The density at `p` (clamped into the unit square).
    #[inline]
    pub fn pdf(&self, p: Vec2) -> f32 {
        let row = self.marginal.bin(p.y);
        self.marginal.bin_pdf(row) * self.conditional[row].pdf(p.x)
    }

    /// The uniform numbers that [`Distribution2D::sample`] maps to `p`.
    #[inline]
    pub fn invert(&self, p: Vec2) -> Vec2 {
        let row = self.marginal.bin(p.y);
        Vec2::new(self.conditional[row].invert(p.x), self.marginal.invert(p.y))
    }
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

    /// An irregular 7 x 5 function with a zero row and zero cells.
    fn test_func() -> (Vec<f32>, usize, usize) {
        let (nu, nv) = (7usize, 5usize);
        let f = (0..nu * nv)
            .map(|i| {
                let (u, v) = (i % nu, i / nu);
                if v == 2 || (u + v) % 4 == 0 {
                    0.0
                } else {
                    (1 + (u * 3 + v * 5) % 11) as f32
                }
            })
            .collect();
        (f, nu, nv)
    }

    /// The 2-D density integrates to 1 over the unit square (midpoint rule on a grid
    /// 4 times finer than the cells: exact for a piecewise-constant density up to
    /// rounding) and is proportional to the function.
    #[test]
    fn distribution2d_pdf_integrates_to_one() {
        let (f, nu, nv) = test_func();
        let d = Distribution2D::new(&f, nu, nv);
        let (mu, mv) = (4 * nu, 4 * nv);
        let mut s = 0.0f64;
        for j in 0..mv {
            for i in 0..mu {
                let p = Vec2::new((i as f32 + 0.5) / mu as f32, (j as f32 + 0.5) / mv as f32);
                s += d.pdf(p) as f64;
            }
        }
        let integral = s / (mu * mv) as f64;
        assert!((integral - 1.0).abs() < 1e-5, "{integral}");
        let total: f32 = f.iter().sum();
        for (k, &fk) in f.iter().enumerate() {
            let p = Vec2::new(
                ((k % nu) as f32 + 0.5) / nu as f32,
                ((k / nu) as f32 + 0.5) / nv as f32,
            );
            let want = fk * (nu * nv) as f32 / total;
            assert!((d.pdf(p) - want).abs() < 1e-5 * want.max(1.0));
        }
    }

    /// Samples' histogram over the cells matches the density: Pearson's chi-square over
    /// the cells with positive density stays below `dof + 5 sqrt(2 dof)` (the statistic
    /// has mean `dof` and variance `2 dof`), cells of zero density get no sample, and
    /// every sample's returned pdf is `pdf` at the sample.
    #[test]
    fn distribution2d_histogram_chi_square() {
        let (f, nu, nv) = test_func();
        let d = Distribution2D::new(&f, nu, nv);
        let n = 200_000usize;
        let mut counts = vec![0u64; nu * nv];
        let mut rng = Rng::keyed(&[stream::TEST, 61]);
        for _ in 0..n {
            let (p, pdf) = d.sample(rng.uniform2());
            assert!((0.0..1.0).contains(&p.x) && (0.0..1.0).contains(&p.y));
            assert!(
                (pdf - d.pdf(p)).abs() <= 1e-5 * pdf,
                "{pdf} vs {}",
                d.pdf(p)
            );
            let (i, j) = ((p.x * nu as f32) as usize, (p.y * nv as f32) as usize);
            counts[j * nu + i] += 1;
        }
        let total: f64 = f.iter().map(|&x| x as f64).sum();
        let (mut chi2, mut dof) = (0.0f64, 0usize);
        for (k, &c) in counts.iter().enumerate() {
            let expected = n as f64 * f[k] as f64 / total;
            if expected == 0.0 {
                assert_eq!(c, 0, "cell {k} has zero density but {c} samples");
                continue;
            }
            chi2 += (c as f64 - expected).powi(2) / expected;
            dof += 1;
        }
        let dof = (dof - 1) as f64;
        assert!(
            chi2 < dof + 5.0 * (2.0 * dof).sqrt(),
            "chi2 {chi2} dof {dof}"
        );
    }

    /// `invert` undoes `sample` where the density is positive, in 1-D and 2-D.
    #[test]
    fn distribution_inverse_mapping() {
        let (f, nu, nv) = test_func();
        let d = Distribution2D::new(&f, nu, nv);
        let d1 = Distribution1D::new(&f[..nu]);
        let mut rng = Rng::keyed(&[stream::TEST, 62]);
        for _ in 0..10_000 {
            let u = rng.uniform2();
            let (p, _) = d.sample(u);
            let back = d.invert(p);
            assert!(
                (back - u).abs().max_element() < 1e-4,
                "{u:?} -> {p:?} -> {back:?}"
            );
            let (x, pdf, _) = d1.sample(u.x);
            assert!((d1.invert(x) - u.x).abs() < 1e-4 && pdf > 0.0);
        }
        // a zero function is the uniform density
        let z = Distribution2D::new(&[0.0; 6], 3, 2);
        let (p, pdf) = z.sample(Vec2::new(0.25, 0.75));
        assert!((pdf - 1.0).abs() < 1e-6 && (p - Vec2::new(0.25, 0.75)).length() < 1e-6);
    }
}
