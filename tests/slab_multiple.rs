//! Multiple scattering in plane-parallel slabs (issue 15, item 2): the up-welling
//! radiance of a slab lit by a collimated beam, read by the path tracer's radiance
//! meter, against an independent plane-parallel reference.
//!
//! The reference ([`reference`]) shares no code with the renderer: a one-dimensional
//! Monte Carlo in `f64` (positions along the normal only, full 3-D directions), with
//! forced collisions (every free flight is drawn from the exponential truncated to the
//! slab, the weight times the probability of colliding in it), implicit capture
//! (weight times the albedo), Russian roulette below weight 0.5 (survival `w / 0.5`), and at every collision
//! the point estimate of the radiance leaving the top face in the meter's direction:
//! `w albedo p(cos) exp(-tau / mu_e) / mu_e`. Times the power entering per unit area
//! (`E mu_0`) its mean is the radiance `int_0^tau0 J(tau) exp(-tau / mu_e) dtau / mu_e`.
//! Its first-order term is checked against the closed form of single scattering.
//!
//! The renderer sees the slab as users model it: a null box of lateral half-width 20
//! mean free paths around a homogeneous medium, a directional light, a radiance meter
//! in vacuum just above the top face, a scene in JSON.
//!
//! The fast tests here resolve about 0.4 %; `slab_resolves_five_hundredths_of_a_percent`
//! (ignored: 15 minutes of 2 cores at load 5) resolves 0.05 %:
//! `cargo test --release --test slab_multiple -- --ignored`.

mod common;

use common::scene;
use hashbeam::integrator::Integrator;
use hashbeam::integrator::measure::{MeasureOptions, measure};
use hashbeam::integrator::progressive::NoSink;
use rayon::prelude::*;
use std::f64::consts::PI;

/// A plane-parallel problem: a slab of optical thickness `tau0` (may be infinite: a
/// half-space), extinction 1, single-scattering albedo `albedo`, Henyey-Greenstein
/// `g`, lit at its top face by a collimated beam of irradiance 1 (normal to the beam)
/// at polar cosine `mu0`, and seen from above at polar cosine `mue`, in the plane of
/// incidence, looking at the side the beam comes from.
#[derive(Clone, Copy, Debug)]
struct Slab {
    tau0: f64,
    albedo: f64,
    g: f64,
    mu0: f64,
    mue: f64,
}

impl Slab {
    /// The propagation direction of the beam, `(x, y, depth)`: depth grows downwards.
    fn beam(&self) -> [f64; 3] {
        [(1.0 - self.mu0 * self.mu0).sqrt(), 0.0, self.mu0]
    }

    /// The propagation direction of the radiance the meter reads (up, towards `-x`).
    fn exit(&self) -> [f64; 3] {
        [-(1.0 - self.mue * self.mue).sqrt(), 0.0, -self.mue]
    }

    /// The scene: a null box `[-h, h] x [-tau0, 0] x [-h, h]` (`h = half_width`; a
    /// half-space is 200 deep), the beam travelling along `(sin0, -mu0, 0)`, the meter 0.01 above the top
    /// looking along `(sine, -mue, 0)`.
    fn json(&self, half_width: f64, max_depth: u32) -> String {
        let depth = if self.tau0.is_finite() {
            self.tau0
        } else {
            200.0
        };
        let b = self.beam();
        let e = self.exit();
        let phase = if self.g == 0.0 {
            String::new()
        } else {
            format!(r#", "phase": {{"type": "hg", "g": {}}}"#, self.g)
        };
        format!(
            r#"{{
            "camera": {{"position": [0, 3, 0.001], "look_at": [0, 0, 0], "resolution": [4, 4]}},
            "render": {{"max_depth": {max_depth}}},
            "media": [{{"name": "slab", "type": "homogeneous", "sigma_a": {}, "sigma_s": {}{phase}}}],
            "lights": [{{"type": "directional", "direction": [{}, {}, 0], "irradiance": 1}}],
            "shapes": [{{"type": "box", "min": [-{half_width}, {}, -{half_width}], "max": [{half_width}, 0, {half_width}],
                         "material": {{"type": "null"}}, "interior": "slab"}}],
            "sensors": [{{"name": "up", "type": "radiance", "position": [0, 0.01, 0],
                          "direction": [{}, {}, 0], "medium": "vacuum"}}]
        }}"#,
            1.0 - self.albedo,
            self.albedo,
            b[0],
            -b[2],
            -depth,
            -e[0],
            e[2],
        )
    }

    /// Single scattering in closed form: `E albedo p mu0 (1 - exp(-tau0 (1/mu0 +
    /// 1/mue))) / (mu0 + mue)`.
    fn single(&self) -> f64 {
        let a = 1.0 / self.mu0 + 1.0 / self.mue;
        let cos = dot(self.beam(), self.exit());
        self.albedo * hg(self.g, cos) * self.mu0 * (-(-a * self.tau0).exp_m1())
            / (self.mu0 + self.mue)
    }
}

/// Henyey-Greenstein, normalised over the sphere, `cos` between the propagation
/// directions before and after.
fn hg(g: f64, cos: f64) -> f64 {
    (1.0 - g * g) / (4.0 * PI * (1.0 + g * g - 2.0 * g * cos).powf(1.5))
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// xoshiro256++ seeded by SplitMix64 (Blackman and Vigna): the reference's own
/// generator, nothing shared with the renderer's.
struct Xoshiro([u64; 4]);

impl Xoshiro {
    fn new(seed: u64) -> Self {
        let mut z = seed;
        let mut next = || {
            z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut x = z;
            x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            x ^ (x >> 31)
        };
        Xoshiro([next(), next(), next(), next()])
    }

    /// Uniform in `[0, 1)`, 53 bits.
    fn uniform(&mut self) -> f64 {
        let s = &mut self.0;
        let r = s[0].wrapping_add(s[3]).rotate_left(23).wrapping_add(s[0]);
        let t = s[1] << 17;
        s[2] ^= s[0];
        s[3] ^= s[1];
        s[1] ^= s[2];
        s[0] ^= s[3];
        s[2] ^= t;
        s[3] = s[3].rotate_left(45);
        (r >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// A direction scattered from `d` (unit) by Henyey-Greenstein `g`.
fn scatter(d: [f64; 3], g: f64, rng: &mut Xoshiro) -> [f64; 3] {
    let u = rng.uniform();
    let cos = if g.abs() < 1e-6 {
        1.0 - 2.0 * u
    } else {
        let s = (1.0 - g * g) / (1.0 - g + 2.0 * g * u);
        ((1.0 + g * g - s * s) / (2.0 * g)).clamp(-1.0, 1.0)
    };
    let sin = (1.0 - cos * cos).max(0.0).sqrt();
    let phi = 2.0 * PI * rng.uniform();
    // an orthonormal frame around d (Duff et al. 2017)
    let sign = 1.0f64.copysign(d[2]);
    let a = -1.0 / (sign + d[2]);
    let b = d[0] * d[1] * a;
    let t = [1.0 + sign * d[0] * d[0] * a, sign * b, -sign * d[0]];
    let s = [b, sign + d[1] * d[1] * a, -d[1]];
    let (c, si) = (phi.cos() * sin, phi.sin() * sin);
    [
        t[0] * c + s[0] * si + d[0] * cos,
        t[1] * c + s[1] * si + d[1] * cos,
        t[2] * c + s[2] * si + d[2] * cos,
    ]
}

/// The reference: mean and standard error of the up-welling radiance over `n` photon
/// histories (seed `seed`), scattering orders up to `max_order`, and the same for its
/// single-scattering part.
fn reference(slab: &Slab, n: u64, seed: u64, max_order: u32) -> ((f64, f64), (f64, f64)) {
    const CHUNK: u64 = 1 << 16;
    let exit = slab.exit();
    let chunks = n.div_ceil(CHUNK);
    // per chunk: sum and sum of squares of the total and of the first-order score
    let sums: Vec<[f64; 4]> = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut rng = Xoshiro::new(seed ^ c.wrapping_mul(0xd129_0f4b_8e6a_b3c5));
            let mut acc = [0.0f64; 4];
            for _ in 0..CHUNK.min(n - c * CHUNK) {
                let (mut z, mut d, mut w) = (0.0f64, slab.beam(), 1.0f64);
                let (mut score, mut first) = (0.0f64, None);
                for _ in 0..max_order {
                    // forced collision inside the slab
                    let s_max = if d[2] > 0.0 {
                        (slab.tau0 - z) / d[2]
                    } else if d[2] < 0.0 {
                        z / -d[2]
                    } else {
                        f64::INFINITY
                    };
                    let p = -(-s_max).exp_m1();
                    let s = -(-rng.uniform() * p).ln_1p();
                    w *= p;
                    z = (z + s * d[2]).clamp(0.0, slab.tau0);
                    let x = w * slab.albedo * hg(slab.g, dot(d, exit)) * (-z / slab.mue).exp()
                        / slab.mue;
                    score += x;
                    first.get_or_insert(x);
                    w *= slab.albedo;
                    if w < 0.5 {
                        // Russian roulette: survive with probability w / 0.5
                        if rng.uniform() * 0.5 >= w {
                            break;
                        }
                        w = 0.5;
                    }
                    d = scatter(d, slab.g, &mut rng);
                }
                let f = first.unwrap_or(0.0);
                acc[0] += score;
                acc[1] += score * score;
                acc[2] += f;
                acc[3] += f * f;
            }
            acc
        })
        .collect();
    let mut t = [0.0f64; 4];
    for s in &sums {
        for i in 0..4 {
            t[i] += s[i];
        }
    }
    let nf = n as f64;
    let stat = |s: f64, s2: f64| {
        let m = s / nf;
        (
            m * slab.mu0,
            ((s2 / nf - m * m) / (nf - 1.0)).max(0.0).sqrt() * slab.mu0,
        )
    };
    (stat(t[0], t[1]), stat(t[2], t[3]))
}

/// How the renderer sees the slab: the box's lateral half-width (mean free paths), the
/// path tracer's `max_depth` and `rr_depth`.
#[derive(Clone, Copy, Debug)]
struct Render {
    half_width: f64,
    max_depth: u32,
    rr_depth: u32,
}

/// The scene's defaults on a box 20 mean free paths wide each way.
const DEFAULT: Render = Render {
    half_width: 20.0,
    max_depth: 64,
    rr_depth: 3,
};

/// The path tracer's radiance meter on `slab`: mean and standard error over `samples`.
fn render(slab: &Slab, samples: u32, opts: Render, seed: u64) -> (f64, f64) {
    let s = scene(&slab.json(opts.half_width, opts.max_depth));
    let mut o = MeasureOptions::new(&s, Integrator::Path, samples);
    o.run_mut().seed = seed;
    o.path.tracer.rr_depth = opts.rr_depth;
    let m = measure(&s, &o, &mut NoSink).unwrap_or_else(|e| panic!("{e}"));
    let r = &m.readings[0];
    (r.estimate[0], r.std_error[0])
}

/// The albedo-1 slab of optical thickness 1, normal incidence, seen at 60 degrees.
const SLAB: Slab = Slab {
    tau0: 1.0,
    albedo: 1.0,
    g: 0.0,
    mu0: 1.0,
    mue: 0.5,
};

/// The half-space of albedo 0.9, normal incidence, seen at 60 degrees.
const HALF_SPACE: Slab = Slab {
    tau0: f64::INFINITY,
    albedo: 0.9,
    g: 0.0,
    mu0: 1.0,
    mue: 0.5,
};

/// The reference's single-scattering part against its closed form, isotropic and HG,
/// normal and oblique incidence: the reference's flights, weights and point estimate
/// are right (5 of its standard errors; 1e6 photons, SE about 0.03 %).
#[test]
fn reference_single_scattering_is_the_closed_form() {
    let cases = [
        SLAB,
        HALF_SPACE,
        Slab {
            tau0: 2.0,
            albedo: 0.8,
            g: 0.6,
            mu0: 0.6,
            mue: 0.8,
        },
        Slab { g: -0.4, ..SLAB },
    ];
    for (i, slab) in cases.iter().enumerate() {
        let (_, (r1, se)) = reference(slab, 1_000_000, 10 + i as u64, u32::MAX);
        let want = slab.single();
        assert!(se < 1e-3 * want, "{slab:?}: SE {se} too large");
        assert!(
            (r1 - want).abs() <= 5.0 * se,
            "{slab:?}: single scattering {r1} +- {se}, closed form {want} (z = {:.2})",
            (r1 - want) / se
        );
    }
}

/// `|path - reference| <= 5 combined SE`, both SEs below `max_rel_se` of the reference.
fn check(name: &str, slab: &Slab, ref_n: u64, samples: u32, opts: Render, max_rel_se: f64) {
    let ((r, rse), _) = reference(slab, ref_n, 1, opts.max_depth);
    let (p, pse) = render(slab, samples, opts, 1);
    let se = (rse * rse + pse * pse).sqrt();
    let z = (p - r) / se;
    eprintln!(
        "{name}: path {p:.7e} +- {pse:.2e}, reference {r:.7e} +- {rse:.2e}: {:+.4} % +- {:.4} %, z = {z:.2}",
        100.0 * (p / r - 1.0),
        100.0 * se / r
    );
    assert!(
        rse < max_rel_se * r && pse < max_rel_se * r,
        "{name}: SEs {rse} and {pse} not below {max_rel_se} of {r}"
    );
    assert!(
        z.abs() <= 5.0,
        "{name}: path {p} +- {pse}, reference {r} +- {rse}: {:+.4} % (z = {z:.2})",
        100.0 * (p / r - 1.0)
    );
}

/// The albedo-1 slab (all scattering orders), to 5 combined SE of about 0.07 %.
#[test]
fn albedo_one_slab_up_welling_radiance() {
    check("slab", &SLAB, 4_000_000, 2_000_000, DEFAULT, 1e-3);
}

/// The half-space of albedo 0.9 (a box 200 mean free paths deep), to 5 combined SE of
/// about 0.1 %.
#[test]
fn albedo_09_half_space_up_welling_radiance() {
    check(
        "half-space",
        &HALF_SPACE,
        2_000_000,
        2_000_000,
        DEFAULT,
        1.5e-3,
    );
}

/// The slow test that resolves 0.05 %: combined SE about 0.011 % on the slab and 0.015 %
/// on the half-space (15 minutes of 2 cores at load 5, in all).
#[test]
#[ignore]
fn slab_resolves_five_hundredths_of_a_percent() {
    check("slab", &SLAB, 100_000_000, 80_000_000, DEFAULT, 1.1e-4);
    check(
        "half-space",
        &HALF_SPACE,
        50_000_000,
        50_000_000,
        DEFAULT,
        1.5e-4,
    );
}

/// Prints the reference and the renderer for the slab given by the environment
/// (`SLAB = tau0,albedo,g,mu0,mue`, `REF_N` photons, `MAX_ORDER` of the reference,
/// `PT_N` samples, `HALF_WIDTH`, `MAX_DEPTH`, `RR_DEPTH`): the measuring tool
/// behind the figures of tests/README.md; fails when the two are more than 5 combined
/// SE apart.
#[test]
#[ignore]
fn print_slab() {
    let get = |k: &str, d: &str| std::env::var(k).unwrap_or_else(|_| d.to_string());
    let v: Vec<f64> = get("SLAB", "1,1,0,1,0.5")
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let slab = Slab {
        tau0: v[0],
        albedo: v[1],
        g: v[2],
        mu0: v[3],
        mue: v[4],
    };
    let ref_n: u64 = get("REF_N", "10000000").parse().unwrap();
    let pt_n: u32 = get("PT_N", "0").parse().unwrap();
    let max_order: u32 = get("MAX_ORDER", "4294967295").parse().unwrap();
    let opts = Render {
        half_width: get("HALF_WIDTH", "20").parse().unwrap(),
        max_depth: get("MAX_DEPTH", "64").parse().unwrap(),
        rr_depth: get("RR_DEPTH", "3").parse().unwrap(),
    };
    let t = std::time::Instant::now();
    let ((r, rse), (r1, r1se)) = reference(&slab, ref_n, 1, max_order);
    println!(
        "{slab:?}\nreference {r:.7e} +- {rse:.2e} ({:.4} %), single {r1:.7e} +- {r1se:.2e} vs closed form {:.7e} ({:.2} s)",
        100.0 * rse / r,
        slab.single(),
        t.elapsed().as_secs_f64()
    );
    if pt_n > 0 {
        let t = std::time::Instant::now();
        let (p, pse) = render(&slab, pt_n, opts, 1);
        println!("{opts:?}");
        let se = (pse * pse + rse * rse).sqrt();
        println!(
            "path {p:.7e} +- {pse:.2e}: {:+.4} % +- {:.4} %, z = {:.2} ({:.2} s)",
            100.0 * (p / r - 1.0),
            100.0 * se / r,
            (p - r) / se,
            t.elapsed().as_secs_f64()
        );
        assert!((p - r).abs() <= 5.0 * se, "more than 5 combined SE apart");
    }
}
