//! Validation of the media code against independent references (issue 6, cases 1 and 2).
//!
//! * Transmittance: Beer-Lambert (exact); delta tracking (Bernoulli, exact variance) and
//!   ratio tracking (closed-form second moment) on affine "ramp" fields whose optical
//!   depth has a closed form, through the VDB that OpenVDB wrote and through
//!   `DensityGrid::from_fn`; the free-flight distribution (KS test on
//!   `u = 1 - exp(-tau(t))`); the transmittance track at several `t`; RGB media against
//!   quadrature of the RTE terms; majorants scaled below the density are detected.
//! * Phase functions: normalisation (quadrature), mean cosine and second moment (exact
//!   standard errors), chi-square test of sampling against the pdf (Mitsuba style), with
//!   a wrong pdf shown to fail.
//! * OpenVDB reading: values, tiles, active counts, bounds and transforms match what
//!   OpenVDB itself read back (`volumes/expected.json`, written by
//!   `scripts/make_volumes.py`); bad files are errors, never panics.
//!
//! Tolerances: means use `z = 5` standard errors (two-sided false alarm 5.7e-7 per check)
//! with exact variances where known; distribution tests use `alpha = 1e-6` (KS) and
//! `alpha = 1e-4` (chi-square). Seeds are fixed.

mod common;

use common::reference::gamma_q;
use hashbeam::Error;
use hashbeam::math::{Aabb, IVec3, Mat4, Ray, UVec3, Vec2, Vec3};
use hashbeam::medium::{Medium, MediumEvent, Phase, Transmittance, henyey_greenstein};
use hashbeam::sampling::{Rng, stream, uniform_sphere};
use hashbeam::spectrum::Rgb;
use hashbeam::volume::{DensityGrid, MajorantGrid, list_grids};
use serde_json::Value;
use std::path::{Path, PathBuf};

const Z: f64 = 5.0;
const N: usize = 1_000_000;

fn volumes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("volumes")
}

fn expected() -> Value {
    let text = std::fs::read_to_string(volumes().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn rng(case: u64) -> Rng {
    Rng::keyed(&[stream::TEST, 0x006d_6564_6961, case])
}

fn v3(v: &Value) -> Vec3 {
    Vec3::new(
        v[0].as_f64().unwrap() as f32,
        v[1].as_f64().unwrap() as f32,
        v[2].as_f64().unwrap() as f32,
    )
}

fn iv3(v: &Value) -> IVec3 {
    IVec3::new(
        v[0].as_i64().unwrap() as i32,
        v[1].as_i64().unwrap() as i32,
        v[2].as_i64().unwrap() as i32,
    )
}

/// Asserts `|mean - reference| <= Z * sqrt(var / n)`.
fn assert_mean(what: &str, mean: f64, reference: f64, var: f64, n: usize) {
    let tol = Z * (var / n as f64).sqrt();
    println!(
        "{what}: mean {mean:.7} reference {reference:.7} |diff| {:.2e} tolerance {tol:.2e}",
        (mean - reference).abs()
    );
    assert!(
        (mean - reference).abs() <= tol,
        "{what}: mean {mean} vs reference {reference}: |diff| {} > tolerance {tol}",
        (mean - reference).abs()
    );
}

// ------------------------------------------------------------------------------------
// Fields with closed-form optical depths

/// The affine ramp of REFERENCES.md 1.2: `sigma_t(x) = 0.2 + 0.8 x` on a box `[0, 2] x
/// [-0.5, 0.5]^2`, sampled on a 9 x 3 x 3 lattice (trilinear reproduces it exactly).
fn table_ramp() -> DensityGrid {
    let b = Aabb::from_corners(Vec3::new(0.0, -0.5, -0.5), Vec3::new(2.0, 0.5, 0.5));
    DensityGrid::from_fn(b, UVec3::new(9, 3, 3), |p| 0.2 + 0.8 * p.x).unwrap()
}

/// The ray of the table case: along +x from x = 0, `d = 2`.
fn table_ray() -> Ray {
    Ray::new(Vec3::new(0.0, 0.1, -0.2), Vec3::X)
}

/// The VDB ramp: `alpha + beta . (x - origin)` as written by the script.
struct VdbRamp {
    grid: DensityGrid,
    alpha: f64,
    beta: [f64; 3],
    origin: [f64; 3],
}

impl VdbRamp {
    fn load() -> VdbRamp {
        let e = expected();
        let f = &e["ramp.vdb"]["density"]["field"];
        let grid =
            DensityGrid::from_vdb(&volumes().join("ramp.vdb"), "density", Mat4::IDENTITY).unwrap();
        let a = |v: &Value| [0, 1, 2].map(|i| v[i].as_f64().unwrap());
        VdbRamp {
            grid,
            alpha: f["alpha"].as_f64().unwrap(),
            beta: a(&f["beta"]),
            origin: a(&f["origin"]),
        }
    }

    /// An oblique ray and its length, both ends inside the affine region (index [0, 23]).
    fn ray(&self) -> (Ray, f32) {
        let o = Vec3::new(-0.9, -0.6, 0.8);
        let d = Vec3::new(1.0, 0.3, -0.25).normalize();
        let len = 2.0;
        for p in [o, o + d * len] {
            let i = self.grid.world_to_index().transform_point3(p);
            assert!(i.cmpge(Vec3::ZERO).all() && i.cmple(Vec3::splat(23.0)).all());
        }
        (Ray::new(o, d), len)
    }

    /// Closed-form optical depth of the field along `ray` over `[0, t]` (REFERENCES 1.1).
    fn tau(&self, ray: &Ray, t: f64) -> f64 {
        let o = ray.o.as_dvec3();
        let d = ray.d.as_dvec3();
        let b = glam::DVec3::from(self.beta);
        let c = self.alpha + b.dot(o - glam::DVec3::from(self.origin));
        c * t + 0.5 * b.dot(d) * t * t
    }
}

/// Table ramp optical depth over `[0, t]` along the table ray.
fn table_tau(t: f64) -> f64 {
    0.2 * t + 0.4 * t * t
}

/// Composite Gauss-Legendre (8 points per panel) of `f` on `[a, b]` in `panels` panels.
fn quad(a: f64, b: f64, panels: usize, f: impl Fn(f64) -> f64) -> f64 {
    const X: [f64; 4] = [
        0.183_434_642_495_649_8,
        0.525_532_409_916_329,
        0.796_666_477_413_626_7,
        0.960_289_856_497_536_3,
    ];
    const W: [f64; 4] = [
        0.362_683_783_378_362,
        0.313_706_645_877_887_3,
        0.222_381_034_453_374_5,
        0.101_228_536_290_376_3,
    ];
    let h = (b - a) / panels as f64;
    let mut s = 0.0;
    for p in 0..panels {
        let m = a + (p as f64 + 0.5) * h;
        for k in 0..4 {
            s += W[k] * 0.5 * h * (f(m - X[k] * 0.5 * h) + f(m + X[k] * 0.5 * h));
        }
    }
    s
}

/// A real function of the ray parameter (optical depth, density).
type Fn1<'a> = &'a dyn Fn(f64) -> f64;

fn grey(v: f32) -> Rgb {
    Rgb::splat(v)
}

// ------------------------------------------------------------------------------------
// Beer-Lambert and optical depth

#[test]
fn beer_lambert_homogeneous_is_exact() {
    let sigma_a = Rgb::new(0.1, 0.5, 2.0);
    let sigma_s = Rgb::new(0.4, 0.0, 1.0);
    let m = Medium::homogeneous(sigma_a, sigma_s, Phase::Isotropic).unwrap();
    let ray = Ray::new(Vec3::new(1.0, 2.0, 3.0), Vec3::new(0.0, 0.6, 0.8));
    let mut r = rng(1);
    let mut track = Transmittance::new();
    for l in [0.0f32, 0.5, 5.0, 10.0] {
        let t = m.transmittance(&ray, l, &mut r);
        let tau = m.optical_depth(&ray, 0.0, l);
        m.transmittance_track(&ray, l, &mut r, &mut track);
        for c in 0..3 {
            let st = (sigma_a[c] + sigma_s[c]) as f64;
            let exact = (-st * l as f64).exp();
            assert!(
                (t[c] as f64 - exact).abs() <= 1e-6 * exact.max(1e-30),
                "T({l})[{c}]"
            );
            assert!((tau[c] as f64 - st * l as f64).abs() <= 1e-6 * (st * l as f64).max(1e-30));
            let half = (-st * 0.5 * l as f64).exp();
            assert!((track.eval(0.5 * l)[c] as f64 - half).abs() <= 1e-6 * half.max(1e-30));
        }
        assert!(track.steps().is_empty());
    }
    assert_eq!(m.bounds(), None);
    // unbounded rays: no NaN from 0 * inf in a channel without extinction
    let clear = Medium::homogeneous(Rgb::new(0.0, 1.0, 0.0), Rgb::BLACK, Phase::Isotropic).unwrap();
    assert_eq!(
        clear.transmittance(&ray, f32::INFINITY, &mut r),
        Rgb::new(1.0, 0.0, 1.0)
    );
    for _ in 0..100 {
        match clear.sample_interaction(&ray, f32::INFINITY, &mut r) {
            MediumEvent::Escape { weight } => assert!(weight.is_finite(), "{weight:?}"),
            MediumEvent::Absorb { t } => assert!(t.is_finite()),
            MediumEvent::Scatter { .. } => panic!("sigma_s = 0 never scatters"),
        }
    }
}

#[test]
fn optical_depth_of_affine_fields_is_exact() {
    // from_fn: random rays through the box, clipped to it
    let g = table_ramp();
    let m = Medium::grid(g, grey(0.3), grey(0.7), Phase::Isotropic).unwrap();
    let mut r = rng(2);
    for _ in 0..200 {
        let o = Vec3::new(r.uniform() * 2.0, r.uniform() - 0.5, r.uniform() - 0.5);
        let d = uniform_sphere(r.uniform2());
        let b = Aabb::from_corners(Vec3::new(0.0, -0.5, -0.5), Vec3::new(2.0, 0.5, 0.5));
        let (_, t1) = b.clip(o, d.recip(), 0.0, f32::INFINITY).unwrap();
        let t1 = t1 * 0.999;
        let ray = Ray::new(o, d);
        let exact = (0.2 + 0.8 * o.x as f64) * t1 as f64 + 0.4 * d.x as f64 * (t1 as f64).powi(2);
        let got = m.optical_depth(&ray, 0.0, t1).r as f64;
        assert!(
            (got - exact).abs() <= 2e-6 * exact.max(1e-3),
            "{got} vs {exact}"
        );
    }
    // the VDB ramp: oblique ray, several sub-intervals
    let v = VdbRamp::load();
    let (ray, len) = v.ray();
    for (a, b) in [(0.0, len), (0.3, 1.1), (1.9, len)] {
        let exact = v.tau(&ray, b as f64) - v.tau(&ray, a as f64);
        let got = v.grid.integrate(ray.o, ray.d, a, b);
        assert!(
            (got - exact).abs() <= 2e-6 * exact,
            "vdb ramp [{a}, {b}]: {got} vs {exact}"
        );
    }
}

// ------------------------------------------------------------------------------------
// Ratio tracking

/// `E[prod f(x_i)] = exp(-int m (1 - f))` for a Poisson process of rate `m`: the k-th
/// moment of ratio tracking with constant majorant `m` on the table ramp.
fn table_ratio_moment(k: i32, m: f64, d: f64) -> f64 {
    (-quad(0.0, d, 64, |x| {
        m * (1.0 - (1.0 - (0.2 + 0.8 * x) / m).powi(k))
    }))
    .exp()
}

#[test]
fn ratio_tracking_table_ramp_mean_and_second_moment() {
    // one majorant cell over the whole lattice: m = max = 1.8, the table case
    let g = table_ramp();
    let maj = MajorantGrid::new(&g, 1000);
    assert_eq!(maj.dims(), IVec3::ONE);
    assert!((maj.cell_max(IVec3::ZERO) - 1.8).abs() < 1e-6);
    let m = Medium::grid_with_majorant(g, grey(0.0), grey(1.0), Phase::Isotropic, maj).unwrap();
    let (ray, d) = (table_ray(), 2.0f32);
    let t_ref = (-table_tau(2.0)).exp();
    assert!((t_ref - 0.1353352832).abs() < 1e-9);
    let m2 = table_ratio_moment(2, 1.8, 2.0);
    assert!(
        (m2 - 0.070_520_498_55).abs() < 1e-9,
        "second moment {m2} vs the closed form 0.07052049855"
    );
    let m4 = table_ratio_moment(4, 1.8, 2.0);
    let mut r = rng(3);
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for _ in 0..N {
        let t = m.transmittance(&ray, d, &mut r).g as f64;
        s1 += t;
        s2 += t * t;
    }
    let mean = s1 / N as f64;
    let second = s2 / N as f64;
    assert_mean("ratio tracking T", mean, t_ref, m2 - t_ref * t_ref, N);
    assert_mean("ratio tracking E[T^2]", second, m2, m4 - m2 * m2, N);
}

#[test]
fn ratio_tracking_vdb_ramp_with_cell_majorants() {
    let v = VdbRamp::load();
    let (ray, len) = v.ray();
    let t_ref = (-v.tau(&ray, len as f64)).exp();
    // second moment given the majorant segments the walk uses (REFERENCES 1.2 identity,
    // piecewise): exp(-sum_seg int (2 sigma - sigma^2 / m_seg))
    let w2i = v.grid.world_to_index();
    let maj = MajorantGrid::new(&v.grid, 8);
    let mut log_m2 = 0.0;
    let mut log_m4 = 0.0;
    let mut segs = 0;
    maj.walk(
        w2i.transform_point3(ray.o),
        w2i.transform_vector3(ray.d),
        0.0,
        len,
        |a, b, mj| {
            let mj = mj as f64;
            let sigma = |t: f64| {
                let eps = 1e-7;
                (v.tau(&ray, t + eps) - v.tau(&ray, t - eps)) / (2.0 * eps)
            };
            log_m2 += quad(a as f64, b as f64, 4, |t| {
                2.0 * sigma(t) - sigma(t).powi(2) / mj
            });
            log_m4 += quad(a as f64, b as f64, 4, |t| {
                mj * (1.0 - (1.0 - sigma(t) / mj).powi(4))
            });
            segs += 1;
            true
        },
    );
    assert!(segs >= 3, "the ray crosses several majorant cells ({segs})");
    let (m2, m4) = ((-log_m2).exp(), (-log_m4).exp());
    let m = Medium::grid(v.grid, grey(0.25), grey(0.75), Phase::Isotropic).unwrap();
    let mut r = rng(4);
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for _ in 0..N {
        let t = m.transmittance(&ray, len, &mut r).b as f64;
        s1 += t;
        s2 += t * t;
    }
    assert_mean(
        "vdb ratio tracking T",
        s1 / N as f64,
        t_ref,
        m2 - t_ref * t_ref,
        N,
    );
    assert_mean(
        "vdb ratio tracking E[T^2]",
        s2 / N as f64,
        m2,
        m4 - m2 * m2,
        N,
    );
}

#[test]
fn transmittance_track_is_unbiased_at_every_t() {
    let g = table_ramp();
    let maj = MajorantGrid::new(&g, 1000);
    let m = Medium::grid_with_majorant(g, grey(0.5), grey(0.5), Phase::Isotropic, maj).unwrap();
    let ray = table_ray();
    let ts = [0.25f32, 0.5, 1.0, 1.5, 1.999];
    let n = 400_000;
    let mut sums = [0.0f64; 5];
    let mut r = rng(5);
    let mut track = Transmittance::new();
    let mut r_same = rng(5);
    for i in 0..n {
        m.transmittance_track(&ray, 2.0, &mut r, &mut track);
        for (s, &t) in sums.iter_mut().zip(&ts) {
            *s += track.eval(t).r as f64;
        }
        // the track at t_max is the ratio-tracking estimate of the same walk
        if i < 1000 {
            let direct = m.transmittance(&ray, 2.0, &mut r_same);
            assert_eq!(direct, track.eval(2.0));
            let steps = track.steps();
            assert!(steps.windows(2).all(|w| w[0].0 <= w[1].0));
        }
    }
    for (s, &t) in sums.iter().zip(&ts) {
        let t = t as f64;
        // ratio tracking on [0, t] with m = 1.8: second moment by the Poisson identity
        let m2 = (-quad(0.0, t, 64, |x| {
            let s = 0.2 + 0.8 * x;
            2.0 * s - s * s / 1.8
        }))
        .exp();
        let tr = (-table_tau(t)).exp();
        assert_mean(&format!("track T({t})"), s / n as f64, tr, m2 - tr * tr, n);
    }
}

// ------------------------------------------------------------------------------------
// Delta tracking / free flight

/// Runs `n` free-flight samples; returns (escape count, sorted collision u values).
fn free_flights(
    m: &Medium,
    ray: &Ray,
    len: f32,
    n: usize,
    r: &mut Rng,
    tau: impl Fn(f64) -> f64,
) -> (usize, Vec<f64>) {
    let mut escapes = 0;
    let mut us = Vec::new();
    for _ in 0..n {
        match m.sample_interaction(ray, len, r) {
            MediumEvent::Escape { weight } => {
                // 1 up to f32 rounding of the null-collision factors
                assert!(
                    (0..3).all(|c| (weight[c] - 1.0).abs() < 1e-5),
                    "grey delta tracking has weight 1: {weight:?}"
                );
                escapes += 1;
            }
            MediumEvent::Scatter { t, weight, p } => {
                assert!(
                    (0..3).all(|c| (weight[c] - 1.0).abs() < 1e-6),
                    "albedo-1 grey scatter weight {weight:?}"
                );
                assert!((p - ray.at(t)).length() < 1e-5);
                us.push(1.0 - (-tau(t as f64)).exp());
            }
            MediumEvent::Absorb { .. } => panic!("albedo 1 never absorbs"),
        }
    }
    us.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (escapes, us)
}

/// One-sample KS statistic `sqrt(n) D_n` of values that should be uniform on `[0, hi]`.
fn ks_uniform(sorted: &[f64], hi: f64) -> f64 {
    let n = sorted.len() as f64;
    let mut d: f64 = 0.0;
    for (i, &u) in sorted.iter().enumerate() {
        let f = u / hi;
        d = d.max((i as f64 + 1.0) / n - f).max(f - i as f64 / n);
    }
    n.sqrt() * d
}

/// KS critical value for alpha = 1e-6: sqrt(-ln(alpha / 2) / 2).
const KS_CRIT: f64 = 2.705;

#[test]
fn delta_tracking_escape_fraction_and_free_flight_distribution() {
    // table ramp (one-cell majorant, from_fn) and VDB ramp (cell majorants, vdb-rs)
    let g = table_ramp();
    let maj = MajorantGrid::new(&g, 1000);
    let table = Medium::grid_with_majorant(g, grey(0.0), grey(1.0), Phase::Isotropic, maj).unwrap();
    let v = VdbRamp::load();
    let (vray, vlen) = v.ray();
    let vdb_tau = {
        let (o, d) = (vray.o.as_dvec3(), vray.d.as_dvec3());
        let (alpha, beta, origin) = (
            v.alpha,
            glam::DVec3::from(v.beta),
            glam::DVec3::from(v.origin),
        );
        move |t: f64| 0.8 * ((alpha + beta.dot(o - origin)) * t + 0.5 * beta.dot(d) * t * t)
    };
    let vdb = Medium::grid(v.grid, grey(0.0), grey(0.8), Phase::Isotropic).unwrap();
    let cases: [(&str, &Medium, Ray, f32, Fn1); 2] = [
        ("table ramp", &table, table_ray(), 2.0, &table_tau),
        ("vdb ramp", &vdb, vray, vlen, &vdb_tau),
    ];
    for (k, (name, m, ray, len, tau)) in cases.into_iter().enumerate() {
        let mut r = rng(10 + k as u64);
        let (esc, us) = free_flights(m, &ray, len, N, &mut r, tau);
        let t_ref = (-tau(len as f64)).exp();
        assert_mean(
            &format!("{name}: escape fraction"),
            esc as f64 / N as f64,
            t_ref,
            t_ref * (1.0 - t_ref),
            N,
        );
        let ks = ks_uniform(&us, 1.0 - t_ref);
        println!(
            "{name}: KS sqrt(n) D = {ks:.3} (critical {KS_CRIT}, n = {})",
            us.len()
        );
        assert!(ks < KS_CRIT, "{name}: KS sqrt(n) D = {ks} >= {KS_CRIT}");
    }
}

#[test]
fn delta_tracking_rgb_matches_the_rte_terms() {
    // non-grey coefficients: E[Escape.weight] = T per channel, and
    // E[Scatter.weight h(t)] = int_0^d T(t) sigma_s(t) h(t) dt for h = 1 and h = t.
    let sigma_a = Rgb::new(0.1, 0.6, 0.0);
    let sigma_s = Rgb::new(0.9, 0.2, 0.4);
    let v = VdbRamp::load();
    let (ray, len) = v.ray();
    let tau0 = |t: f64| v.tau(&ray, t);
    let dens = |t: f64| {
        let eps = 1e-6;
        (tau0(t + eps) - tau0(t - eps)) / (2.0 * eps)
    };
    let homog = Medium::homogeneous(sigma_a, sigma_s, Phase::Isotropic).unwrap();
    let grid = Medium::grid(v.grid.clone(), sigma_a, sigma_s, Phase::Isotropic).unwrap();
    for (k, (name, m)) in [("homogeneous", &homog), ("grid", &grid)]
        .into_iter()
        .enumerate()
    {
        let is_grid = k == 1;
        let n = N / 2;
        let mut r = rng(20 + k as u64);
        let mut esc = [[0.0f64; 2]; 3];
        let mut sc = [[0.0f64; 2]; 3];
        let mut sct = [[0.0f64; 2]; 3];
        for _ in 0..n {
            match m.sample_interaction(&ray, len, &mut r) {
                MediumEvent::Escape { weight } => {
                    for c in 0..3 {
                        esc[c][0] += weight[c] as f64;
                        esc[c][1] += (weight[c] as f64).powi(2);
                    }
                }
                MediumEvent::Scatter { t, weight, .. } => {
                    for c in 0..3 {
                        let w = weight[c] as f64;
                        assert!(w >= 0.0);
                        sc[c][0] += w;
                        sc[c][1] += w * w;
                        sct[c][0] += w * t as f64;
                        sct[c][1] += (w * t as f64).powi(2);
                    }
                }
                MediumEvent::Absorb { .. } => {}
            }
        }
        for c in 0..3 {
            let st = (sigma_a[c] + sigma_s[c]) as f64;
            let ss = sigma_s[c] as f64;
            // optical depth and density along the ray (density 1 for the homogeneous medium)
            let tau = |t: f64| if is_grid { st * tau0(t) } else { st * t };
            let sig = |t: f64| if is_grid { dens(t) } else { 1.0 };
            let t_ref = (-tau(len as f64)).exp();
            let s_ref = quad(0.0, len as f64, 64, |t| (-tau(t)).exp() * ss * sig(t));
            let st_ref = quad(0.0, len as f64, 64, |t| t * (-tau(t)).exp() * ss * sig(t));
            for (what, acc, reference) in [
                ("escape", esc[c], t_ref),
                ("scatter", sc[c], s_ref),
                ("scatter * t", sct[c], st_ref),
            ] {
                let mean = acc[0] / n as f64;
                let var = (acc[1] / n as f64 - mean * mean).max(0.0);
                assert_mean(
                    &format!("{name} {what} channel {c}"),
                    mean,
                    reference,
                    var,
                    n,
                );
            }
        }
    }
}

#[test]
fn non_conservative_majorants_are_detected() {
    // majorants at half the true bound. Delta tracking becomes biased (its null-collision
    // probability would be negative): the escape fraction misses T by far more than 5
    // sigma. Ratio tracking produces negative weights but stays unbiased: the Poisson
    // identity E[prod f(x_i)] = exp(-int m (1 - f)) holds for any rate m, so its mean and
    // second moment still follow the closed forms (with m = 0.9 < sigma_t).
    let g = table_ramp();
    let maj = MajorantGrid::new(&g, 1000).scaled(0.5);
    assert!(!maj.is_conservative());
    let m = Medium::grid_with_majorant(g, grey(0.0), grey(1.0), Phase::Isotropic, maj).unwrap();
    let (ray, d) = (table_ray(), 2.0f32);
    let t_ref = (-table_tau(2.0)).exp();
    let n = 400_000;
    let mut r = rng(30);
    let (mut s1, mut negative, mut escapes) = (0.0f64, 0usize, 0usize);
    for _ in 0..n {
        let t = m.transmittance(&ray, d, &mut r).r as f64;
        negative += (t < 0.0) as usize;
        s1 += t;
        let e = m.sample_interaction(&ray, d, &mut r);
        escapes += matches!(e, MediumEvent::Escape { .. }) as usize;
    }
    let frac = escapes as f64 / n as f64;
    let se = (t_ref * (1.0 - t_ref) / n as f64).sqrt();
    assert!(
        (frac - t_ref).abs() > 4.0 * Z * se,
        "delta tracking bias not visible: {frac} vs {t_ref} (se {se})"
    );
    assert!(
        negative > n / 100,
        "ratio tracking with a low majorant: {negative} negative weights"
    );
    let m2 = table_ratio_moment(2, 0.9, 2.0);
    assert_mean(
        "ratio tracking, low majorant",
        s1 / n as f64,
        t_ref,
        m2 - t_ref * t_ref,
        n,
    );
}

// ------------------------------------------------------------------------------------
// Majorants

#[test]
fn majorants_bound_the_field_and_are_local() {
    let g = DensityGrid::from_vdb(&volumes().join("smoke.vdb"), "density", Mat4::IDENTITY).unwrap();
    let maj = MajorantGrid::new(&g, 8);
    let (lo, hi) = g.support();
    let mut r = rng(40);
    for _ in 0..200_000 {
        let p = lo + (hi - lo) * Vec3::new(r.uniform(), r.uniform(), r.uniform());
        let d = g.density_index(p);
        assert!(
            d <= maj.at_index(p),
            "density {d} above majorant {} at {p}",
            maj.at_index(p)
        );
    }
    // sparse: many cells far below the global maximum
    let dims = maj.dims();
    let mut low = 0;
    for x in 0..dims.x {
        for y in 0..dims.y {
            for z in 0..dims.z {
                low += (maj.cell_max(IVec3::new(x, y, z)) < 0.5 * g.max_value()) as usize;
            }
        }
    }
    assert!(
        low * 4 > (dims.x * dims.y * dims.z) as usize,
        "{low} low cells of {dims}"
    );
    // walks: contiguous segments covering the clipped ray, bounding the density
    for _ in 0..2000 {
        let o = lo - Vec3::splat(5.0)
            + (hi - lo + Vec3::splat(10.0)) * Vec3::new(r.uniform(), r.uniform(), r.uniform());
        let d = uniform_sphere(r.uniform2()) * (0.3 + 2.0 * r.uniform());
        let mut last: Option<f32> = None;
        let mut covered = 0.0;
        maj.walk(o, d, 0.0, 100.0, |a, b, mj| {
            if let Some(l) = last {
                assert!((a - l).abs() <= 1e-4 * l.abs().max(1.0));
            }
            last = Some(b);
            covered += b - a;
            for k in 0..4 {
                let t = a + (b - a) * (k as f32 + 0.5) / 4.0;
                assert!(g.density_index(o + d * t) <= mj);
            }
            true
        });
        let support = Aabb { min: lo, max: hi };
        if let Some((a, b)) = support.clip(o, d.recip(), 0.0, 100.0) {
            assert!(
                (covered - (b - a)).abs() <= 1e-3 * (b - a).max(1.0),
                "{covered} vs {}",
                b - a
            );
        } else {
            assert_eq!(covered, 0.0);
        }
    }
}

// ------------------------------------------------------------------------------------
// OpenVDB reading against what OpenVDB read back

fn check_grid_against_openvdb(file: &str, grid_name: &str, transform: Mat4) {
    let e = expected();
    let x = &e[file][grid_name];
    let g = DensityGrid::from_vdb(&volumes().join(file), grid_name, transform).unwrap();
    let vs = v3(&x["voxel_size"]);
    let origin = v3(&x["index_to_world_origin"]);
    // the VDB map: uniform scale then translation
    let vdb_map = Mat4::from_translation(origin) * Mat4::from_scale(vs);
    let info = g.info();
    assert_eq!(info.name, grid_name);
    assert_eq!(
        info.active_voxels,
        x["active_voxels"].as_u64().unwrap(),
        "{grid_name}"
    );
    let (lo, hi) = (iv3(&x["bbox_min"]), iv3(&x["bbox_max"]));
    assert_eq!(g.active_bbox(), (lo, hi));
    assert_eq!(info.dims, (hi - lo + IVec3::ONE).as_uvec3());
    assert_eq!(info.min as f64, x["min"].as_f64().unwrap());
    assert_eq!(info.max as f64, x["max"].as_f64().unwrap());
    assert_eq!(info.clamped_negative, 0);
    for (a, b) in (transform * vdb_map)
        .to_cols_array()
        .iter()
        .zip(g.index_to_world().to_cols_array())
    {
        assert!((a - b).abs() < 1e-6, "index to world");
    }
    // bounds: the support (active bbox grown by one voxel) through the full transform
    let mut bounds = Aabb::EMPTY;
    for c in 0..8 {
        let p = Vec3::new(
            if c & 4 != 0 { hi.x + 1 } else { lo.x - 1 } as f32,
            if c & 2 != 0 { hi.y + 1 } else { lo.y - 1 } as f32,
            if c & 1 != 0 { hi.z + 1 } else { lo.z - 1 } as f32,
        );
        bounds.grow((transform * vdb_map).transform_point3(p));
    }
    assert!((bounds.min - info.bounds.min).abs().max_element() < 1e-4);
    assert!((bounds.max - info.bounds.max).abs().max_element() < 1e-4);
    let samples = x["samples"].as_array().unwrap();
    assert!(samples.len() > 5);
    let mut active = 0;
    for s in samples {
        let ijk = iv3(&s["ijk"]);
        let want = s["value"].as_f64().unwrap() as f32;
        active += s["active"].as_bool().unwrap() as usize;
        assert_eq!(g.voxel(ijk), want, "{file}:{grid_name} voxel {ijk}");
        // the world position of the voxel centre, through the composed transform
        let p = (transform * vdb_map).transform_point3(ijk.as_vec3());
        let got = g.density(p);
        assert!(
            (got - want).abs() <= 1e-3 * want.abs().max(1.0),
            "{file}:{grid_name} density at voxel {ijk}: {got} vs {want}"
        );
    }
    assert!(active > 0);
}

#[test]
fn vdb_values_bounds_and_counts_match_openvdb() {
    check_grid_against_openvdb("smoke.vdb", "density", Mat4::IDENTITY);
    check_grid_against_openvdb("ramp.vdb", "density", Mat4::IDENTITY);
    check_grid_against_openvdb("ramp.vdb", "tiles", Mat4::IDENTITY);
    // half-float compression (vdb-rs 0.6 alone misparses it: see volume/vdb.rs)
    check_grid_against_openvdb("ramp.vdb", "density_half", Mat4::IDENTITY);
    check_grid_against_openvdb("smoke.vdb", "density_half", Mat4::IDENTITY);
    // the plume of scenes/smoke.json
    check_grid_against_openvdb("plume.vdb", "density", Mat4::IDENTITY);
}

#[test]
fn vdb_scene_transform_is_composed_after_the_file_map() {
    let t = Mat4::from_scale_rotation_translation(
        Vec3::new(2.0, 0.5, 1.5),
        glam::Quat::from_axis_angle(Vec3::new(1.0, 2.0, 0.5).normalize(), 0.7),
        Vec3::new(-3.0, 0.25, 4.0),
    );
    check_grid_against_openvdb("smoke.vdb", "density", t);
    check_grid_against_openvdb("ramp.vdb", "density", t);
}

#[test]
fn vdb_tiles_cover_their_regions() {
    // the smoke's core is 8 active level-4 tiles of 1.25: every voxel there reads 1.25,
    // and so does the trilinear field strictly inside the core
    let e = expected();
    let tiles = e["smoke.vdb"]["density"]["tiles"].as_array().unwrap();
    assert_eq!(tiles.len(), 8);
    let g = DensityGrid::from_vdb(&volumes().join("smoke.vdb"), "density", Mat4::IDENTITY).unwrap();
    for t in tiles {
        let (lo, hi) = (iv3(&t["min"]), iv3(&t["max"]));
        let v = t["value"].as_f64().unwrap() as f32;
        for x in lo.x..=hi.x {
            for y in lo.y..=hi.y {
                for z in lo.z..=hi.z {
                    assert_eq!(g.voxel(IVec3::new(x, y, z)), v);
                }
            }
        }
    }
    assert_eq!(g.density_index(Vec3::new(-3.3, 2.7, 5.5)), 1.25);
    // ramp.vdb "tiles": a level-5 tile of 128^3 voxels and a level-4 tile
    let t = DensityGrid::from_vdb(&volumes().join("ramp.vdb"), "tiles", Mat4::IDENTITY).unwrap();
    assert_eq!(t.voxel(IVec3::new(100, 17, 64)), 0.5);
    assert_eq!(t.density_index(Vec3::new(77.5, 3.25, 126.9)), 0.5);
    assert_eq!(t.voxel(IVec3::new(-12, 4, 4)), 2.0);
    assert_eq!(t.voxel(IVec3::new(128, 0, 0)), 0.0);
    // between the lone voxels (-3,5,9) = 3.5 and (-2,5,9) = 1.5
    assert!((t.density_index(Vec3::new(-2.25, 5.0, 9.0)) - 2.0).abs() < 1e-6);
}

fn format_message(e: Error) -> String {
    match e {
        Error::Format { file, what } => {
            assert!(!file.as_os_str().is_empty());
            what
        }
        other => panic!("expected Error::Format, got {other:?}"),
    }
}

#[test]
fn vdb_bad_input_is_an_error_not_a_panic() {
    let ramp = volumes().join("ramp.vdb");
    // the grids are listed in file order
    let names: Vec<String> = list_grids(&ramp)
        .unwrap()
        .into_iter()
        .map(|g| g.name)
        .collect();
    assert_eq!(names, ["density", "tiles", "velocity", "density_half"]);
    // unknown grid: the message lists the names
    let msg = format_message(DensityGrid::from_vdb(&ramp, "smoke", Mat4::IDENTITY).unwrap_err());
    for n in ["`smoke`", "`density`", "`tiles`", "`velocity`"] {
        assert!(msg.contains(n), "{msg}");
    }
    // wrong type
    let msg = format_message(DensityGrid::from_vdb(&ramp, "velocity", Mat4::IDENTITY).unwrap_err());
    assert!(msg.contains("vec3s") && msg.contains("float"), "{msg}");
    // missing file: Io with the path
    let missing = volumes().join("no_such.vdb");
    match DensityGrid::from_vdb(&missing, "density", Mat4::IDENTITY).unwrap_err() {
        Error::Io { path, .. } => assert_eq!(path, missing),
        other => panic!("expected Io, got {other:?}"),
    }
    // not invertible
    match DensityGrid::from_vdb(&ramp, "density", Mat4::from_scale(Vec3::new(1.0, 0.0, 1.0)))
        .unwrap_err()
    {
        Error::Invalid { field, .. } => assert_eq!(field, "transform"),
        other => panic!("expected Invalid, got {other:?}"),
    }
    // truncated copies, cut anywhere from the magic number to the last byte
    let dir = std::env::temp_dir().join(format!("hashbeam-media-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (file, grid) in [
        ("smoke.vdb", "density"),
        ("smoke.vdb", "density_half"),
        ("ramp.vdb", "density"),
        ("ramp.vdb", "tiles"),
    ] {
        let bytes = std::fs::read(volumes().join(file)).unwrap();
        let n = bytes.len();
        let mut cuts: Vec<usize> = vec![0, 4, 8, 12, 40, 60, 100, 200, 300, 400, 600, 1000];
        cuts.extend((1..40).map(|k| n * k / 40));
        cuts.extend([n - 100, n - 9, n - 1]);
        for cut in cuts {
            let p = dir.join(format!("cut-{file}-{cut}"));
            std::fs::write(&p, &bytes[..cut]).unwrap();
            match DensityGrid::from_vdb(&p, grid, Mat4::IDENTITY) {
                Err(Error::Format { .. }) => {}
                Ok(_) => panic!("{file} cut at {cut} of {n} read without error"),
                Err(other) => panic!("{file} cut at {cut}: expected Format, got {other:?}"),
            }
            std::fs::remove_file(&p).unwrap();
        }
    }
    // every byte of the header, the descriptors, the metadata and the start of the first
    // tree flipped in turn: an error or a successful read, never a panic or an abort
    let bytes = std::fs::read(&ramp).unwrap();
    let p = dir.join("flipped.vdb");
    let (mut errors, mut reads) = (0, 0);
    for at in 0..1200.min(bytes.len()) {
        let mut b = bytes.clone();
        b[at] ^= 0xff;
        std::fs::write(&p, &b).unwrap();
        match DensityGrid::from_vdb(&p, "density", Mat4::IDENTITY) {
            Ok(_) => reads += 1,
            Err(Error::Format { .. }) => errors += 1,
            Err(other) => panic!("flip at {at}: expected Format, got {other:?}"),
        }
    }
    assert!(errors > 100, "{errors} errors, {reads} reads");
    // not a VDB at all; a VDB with a bad version
    let p = dir.join("garbage.vdb");
    std::fs::write(&p, b"this is not an OpenVDB file, just text").unwrap();
    let msg = format_message(DensityGrid::from_vdb(&p, "density", Mat4::IDENTITY).unwrap_err());
    assert!(msg.contains("not an OpenVDB file"), "{msg}");
    let mut bytes = std::fs::read(&ramp).unwrap();
    bytes[8..12].copy_from_slice(&200u32.to_le_bytes());
    std::fs::write(&p, &bytes).unwrap();
    let msg = format_message(DensityGrid::from_vdb(&p, "density", Mat4::IDENTITY).unwrap_err());
    assert!(msg.contains("version 200"), "{msg}");
    std::fs::remove_dir_all(&dir).unwrap();
}

// ------------------------------------------------------------------------------------
// Parameter validation

#[test]
fn invalid_parameters_name_their_field() {
    let field_of = |e: Error| match e {
        Error::Invalid { field, .. } => field,
        other => panic!("expected Invalid, got {other:?}"),
    };
    let ok = Rgb::splat(1.0);
    let bad = Rgb::new(1.0, -0.5, 0.0);
    let nan = Rgb::new(f32::NAN, 0.0, 0.0);
    assert_eq!(
        field_of(Medium::homogeneous(bad, ok, Phase::Isotropic).unwrap_err()),
        "sigma_a"
    );
    assert_eq!(
        field_of(Medium::homogeneous(ok, nan, Phase::Isotropic).unwrap_err()),
        "sigma_s"
    );
    for g in [1.0, -1.0, 1.5, f32::NAN, f32::INFINITY] {
        assert_eq!(field_of(Phase::henyey_greenstein(g).unwrap_err()), "g");
        let p = Phase::HenyeyGreenstein { g };
        assert_eq!(
            field_of(Medium::homogeneous(ok, ok, p).unwrap_err()),
            "phase.g"
        );
    }
    assert!(Phase::henyey_greenstein(0.999).is_ok());
    let g = table_ramp();
    assert_eq!(
        field_of(Medium::grid(g.clone(), ok, bad, Phase::Isotropic).unwrap_err()),
        "sigma_s"
    );
    // the scene code places the error in its file and field path
    match Medium::homogeneous(ok, bad, Phase::Isotropic)
        .unwrap_err()
        .in_field("scenes/fog.json", "media[2]")
    {
        Error::Invalid {
            file, field, found, ..
        } => {
            assert_eq!(file, Path::new("scenes/fog.json"));
            assert_eq!(field, "media[2].sigma_s");
            assert!(found.contains("-0.5"));
        }
        other => panic!("{other:?}"),
    }
    let b = Aabb::from_corners(Vec3::ZERO, Vec3::ONE);
    assert_eq!(
        field_of(DensityGrid::from_fn(b, UVec3::new(1, 4, 4), |_| 1.0).unwrap_err()),
        "dims"
    );
    assert_eq!(
        field_of(DensityGrid::from_fn(b, UVec3::splat(4), |p| p.x - 0.5).unwrap_err()),
        "density"
    );
    let flat = Aabb::from_corners(Vec3::ZERO, Vec3::new(1.0, 0.0, 1.0));
    assert_eq!(
        field_of(DensityGrid::from_fn(flat, UVec3::splat(4), |_| 1.0).unwrap_err()),
        "bounds"
    );
}

// ------------------------------------------------------------------------------------
// Phase functions

fn phases() -> Vec<Phase> {
    let mut v = vec![Phase::Isotropic];
    for g in [-0.9, -0.5, 0.0005, 0.3, 0.7, 0.9] {
        v.push(Phase::henyey_greenstein(g).unwrap());
    }
    v
}

/// Directions `(wo, wi)` with scattering cosine `mu` (`-dot(wo, wi) = mu`) about `wo`.
fn pair(wo: Vec3, mu: f64, phi: f64) -> Vec3 {
    let f = hashbeam::math::Frame::from_normal(-wo);
    let s = (1.0 - mu * mu).max(0.0).sqrt();
    f.to_world(Vec3::new(
        (s * phi.cos()) as f32,
        (s * phi.sin()) as f32,
        mu as f32,
    ))
}

#[test]
fn phase_functions_integrate_to_one_and_are_reciprocal() {
    let wo = Vec3::new(0.3, -0.5, 0.81).normalize();
    for p in phases() {
        // 2 pi int p(mu) dmu, in the variable s = ln(1 + g^2 - 2 g mu) where HG is peaked
        let integral = quad(-1.0, 1.0, 4000, |mu| {
            2.0 * std::f64::consts::PI * p.eval(wo, pair(wo, mu, 0.4)) as f64
        });
        assert!((integral - 1.0).abs() < 2e-4, "{p:?}: integral {integral}");
        // independent of the azimuth and reciprocal
        let mut r = rng(50);
        for _ in 0..100 {
            let a = uniform_sphere(r.uniform2());
            let b = uniform_sphere(r.uniform2());
            let (x, y) = (p.eval(a, b), p.eval(b, a));
            assert!((x - y).abs() <= 1e-5 * x, "{p:?} reciprocity");
            let mu = -a.dot(b) as f64;
            let z = p.eval(a, pair(a, mu, 2.0 * std::f64::consts::PI * r.uniform_f64()));
            assert!((x - z).abs() <= 2e-3 * x, "{p:?} azimuth: {x} vs {z}");
            assert_eq!(p.pdf(a, b), x);
        }
    }
    // the HG formula against an independent evaluation
    let g = 0.6f64;
    let mu = 0.3f64;
    let want =
        (1.0 - g * g) / (4.0 * std::f64::consts::PI * (1.0 + g * g - 2.0 * g * mu).powf(1.5));
    assert!((henyey_greenstein(mu as f32, g as f32) as f64 - want).abs() < 1e-6 * want);
}

#[test]
fn phase_sampling_moments_are_exact() {
    // E[mu] = g, E[mu^2] = (1 + 2 g^2) / 3, E[mu^4] = (8 g^4 + 20 g^2 + 7) / 35 (E[P_l] = g^l)
    let mut r = rng(51);
    for p in phases() {
        let g = p.mean_cosine() as f64;
        let m2 = (1.0 + 2.0 * g * g) / 3.0;
        let m4 = (8.0 * g.powi(4) + 20.0 * g * g + 7.0) / 35.0;
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..N {
            let wo = uniform_sphere(r.uniform2());
            let s = p.sample(wo, r.uniform2()).unwrap();
            assert!((s.wi.length() - 1.0).abs() < 1e-4);
            let mu = -wo.dot(s.wi) as f64;
            s1 += mu;
            s2 += mu * mu;
        }
        assert_mean(&format!("{p:?} E[mu]"), s1 / N as f64, g, m2 - g * g, N);
        assert_mean(
            &format!("{p:?} E[mu^2]"),
            s2 / N as f64,
            m2,
            m4 - m2 * m2,
            N,
        );
    }
}

/// Mitsuba-style chi-square test: histogram of sampled `wi` over (cos theta, phi) bins of
/// the world sphere against the pdf integrated over each bin (Gauss-Legendre), bins with
/// expectation below 5 pooled; returns the p-value.
fn phase_chi2(p: Phase, wo: Vec3, pdf: impl Fn(Vec3) -> f64, n: usize, seed: u64) -> f64 {
    const NC: usize = 20;
    const NP: usize = 40;
    let mut hist = vec![0.0f64; NC * NP];
    let mut r = rng(seed);
    for _ in 0..n {
        let s = p.sample(wo, r.uniform2()).unwrap();
        let c = ((s.wi.z as f64 + 1.0) * 0.5 * NC as f64)
            .floor()
            .clamp(0.0, NC as f64 - 1.0) as usize;
        let phi = (s.wi.y as f64)
            .atan2(s.wi.x as f64)
            .rem_euclid(2.0 * std::f64::consts::PI);
        let k = (phi / (2.0 * std::f64::consts::PI) * NP as f64)
            .floor()
            .min(NP as f64 - 1.0) as usize;
        hist[c * NP + k] += 1.0;
    }
    let mut expected = vec![0.0f64; NC * NP];
    for c in 0..NC {
        for k in 0..NP {
            let (z0, z1) = (
                -1.0 + 2.0 * c as f64 / NC as f64,
                -1.0 + 2.0 * (c + 1) as f64 / NC as f64,
            );
            let (p0, p1) = (
                2.0 * std::f64::consts::PI * k as f64 / NP as f64,
                2.0 * std::f64::consts::PI * (k + 1) as f64 / NP as f64,
            );
            // solid angle measure is dz dphi
            let v = quad(z0, z1, 4, |z| {
                quad(p0, p1, 2, |ph| {
                    let s = (1.0 - z * z).max(0.0).sqrt();
                    pdf(Vec3::new(
                        (s * ph.cos()) as f32,
                        (s * ph.sin()) as f32,
                        z as f32,
                    ))
                })
            });
            expected[c * NP + k] = v * n as f64;
        }
    }
    let total: f64 = expected.iter().sum();
    assert!(
        (total / n as f64 - 1.0).abs() < 1e-3,
        "pdf integrates to {}",
        total / n as f64
    );
    let (mut chi2, mut dof, mut pool_e, mut pool_o) = (0.0, 0usize, 0.0, 0.0);
    for (o, e) in hist.iter().zip(&expected) {
        if *e < 5.0 {
            pool_e += e;
            pool_o += o;
        } else {
            chi2 += (o - e) * (o - e) / e;
            dof += 1;
        }
    }
    if pool_e > 0.0 {
        chi2 += (pool_o - pool_e) * (pool_o - pool_e) / pool_e.max(1e-12);
        dof += 1;
    }
    gamma_q((dof - 1) as f64 * 0.5, chi2 * 0.5)
}

#[test]
fn phase_sampling_passes_chi_square() {
    const ALPHA: f64 = 1e-4;
    let wo = Vec3::new(0.2, 0.6, -0.77).normalize();
    // check the p-value routine against known values: Q(1, 1) = e^-1, Q(2.5, 2) = 0.5494 (closed form), Q(50, 60) (Poisson sum)
    assert!((gamma_q(1.0, 1.0) - (-1.0f64).exp()).abs() < 1e-12);
    assert!((gamma_q(2.5, 2.0) - 0.549_415_951_352_780_3).abs() < 1e-9);
    assert!((gamma_q(50.0, 60.0) - 0.084_406_681_093_690_5).abs() < 1e-9);
    for (k, p) in phases().into_iter().enumerate() {
        let pv = phase_chi2(p, wo, |wi| p.pdf(wo, wi) as f64, 400_000, 60 + k as u64);
        println!("{p:?}: chi-square p-value {pv:.4}");
        assert!(pv > ALPHA, "{p:?}: chi-square p-value {pv} <= {ALPHA}");
    }
    // power: the same test rejects a sampler whose pdf is off (g flipped, or 0.7 vs 0.6)
    let p = Phase::henyey_greenstein(0.6).unwrap();
    for wrong in [-0.6f32, 0.55] {
        let pv = phase_chi2(
            p,
            wo,
            |wi| henyey_greenstein(-wo.dot(wi), wrong) as f64,
            400_000,
            70,
        );
        assert!(
            pv < ALPHA,
            "chi-square does not see g = {wrong} vs 0.6 (p = {pv})"
        );
    }
}

#[test]
fn phase_sample_value_matches_eval() {
    let mut r = rng(80);
    for p in phases() {
        for _ in 0..1000 {
            let wo = uniform_sphere(r.uniform2());
            let u = Vec2::new(r.uniform(), r.uniform());
            let s = p.sample(wo, u).unwrap();
            let e = p.eval(wo, s.wi);
            assert!((s.value - e).abs() <= 2e-3 * e, "{p:?}: {} vs {e}", s.value);
            assert_eq!(s.pdf, s.value);
        }
    }
    // forward scattering for g > 0: wi near -wo
    let p = Phase::henyey_greenstein(0.95).unwrap();
    let wo = Vec3::Z;
    let mean: f32 = (0..1000)
        .map(|_| -wo.dot(p.sample(wo, r.uniform2()).unwrap().wi))
        .sum::<f32>()
        / 1000.0;
    assert!(mean > 0.8, "g = 0.95 scatters forward: mean cosine {mean}");
}

// ------------------------------------------------------------------------------------
// Hot voxels (issue 13, class 4) and extreme phase functions (class 6)

/// A smooth field `1 + 0.5 sin(3x) cos(2y)` on `[0, 1]^3`, 17^3 lattice, with the voxel
/// `(8, 8, 8)` (at `(0.5, 0.5, 0.5)`) replaced by `hot` when given.
fn hot_grid(hot: Option<f32>) -> DensityGrid {
    let b = Aabb {
        min: Vec3::ZERO,
        max: Vec3::ONE,
    };
    DensityGrid::from_fn(b, UVec3::splat(17), |p| {
        match hot {
            Some(h) if (p - Vec3::splat(0.5)).abs().max_element() < 0.01 => return h,
            _ => {}
        }
        1.0 + 0.5 * (3.0 * p.x).sin() * (2.0 * p.y).cos()
    })
    .unwrap()
}

/// Mean and variance of `n` transmittance estimates (green channel) and the escape
/// fraction of `n` free flights along `ray` over `[0, len]`.
fn transmittance_stats(m: &Medium, ray: &Ray, len: f32, n: usize, r: &mut Rng) -> (f64, f64, f64) {
    let (mut s1, mut s2, mut esc) = (0.0f64, 0.0f64, 0usize);
    for _ in 0..n {
        let t = m.transmittance(ray, len, r).g as f64;
        assert!(t.is_finite());
        s1 += t;
        s2 += t * t;
        if let MediumEvent::Escape { weight } = m.sample_interaction(ray, len, r) {
            assert!(
                (weight.g - 1.0).abs() < 1e-5,
                "grey medium: weight {weight:?}"
            );
            esc += 1;
        }
    }
    let mean = s1 / n as f64;
    (mean, s2 / n as f64 - mean * mean, esc as f64 / n as f64)
}

#[test]
fn hot_voxel_estimators_stay_unbiased() {
    // A voxel of 300 (or 1e8) among densities near 1: every ray through its majorant
    // cells is refined into ray-local lattice majorants. Reference: T = exp(-tau) with
    // tau the exact optical depth of the trilinear field (Medium::optical_depth, which
    // test optical_depth_of_affine_fields_is_exact checks); ratio tracking's mean within
    // 5 standard errors (sample variance, 200k walks), delta tracking's escape fraction
    // within 5 binomial standard errors.
    let n = 200_000;
    let mut r = rng(60);
    // rays through the hot lattice cells (y, z offsets of a fraction of a voxel) and
    // one in the hot majorant cell that passes a voxel away from it
    let cases: [(f32, f32, f32, f32); 4] = [
        (300.0, 0.5 + 0.9 / 16.0, 0.5 + 0.8 / 16.0, 0.5),
        (300.0, 0.47, 0.54, 0.1),
        (1e8, 0.5 + 1.5 / 16.0, 0.5 + 1.2 / 16.0, 0.2),
        (1e8, 0.5 - 1.3 / 16.0, 0.5 + 0.4 / 16.0, 0.1),
    ];
    for (hot, y, z, sigma) in cases {
        let m = Medium::grid(
            hot_grid(Some(hot)),
            grey(0.0),
            grey(sigma),
            Phase::Isotropic,
        )
        .unwrap();
        let ray = Ray::new(Vec3::new(-0.2, y, z), Vec3::X);
        let len = 1.4;
        let t_ref = (-m.optical_depth(&ray, 0.0, len).g as f64).exp();
        assert!(
            t_ref > 0.05 && t_ref < 0.95,
            "case ({hot}, {y}, {z}): T = {t_ref} should be informative"
        );
        let (mean, var, esc) = transmittance_stats(&m, &ray, len, n, &mut r);
        assert_mean(
            &format!("hot {hot} ray ({y}, {z}) ratio tracking T"),
            mean,
            t_ref,
            var,
            n,
        );
        assert_mean(
            &format!("hot {hot} ray ({y}, {z}) escape fraction"),
            esc,
            t_ref,
            t_ref * (1.0 - t_ref),
            n,
        );
    }
}

#[test]
fn hot_voxel_does_not_change_transmittance_away_from_it() {
    // The same ray with and without a 1e8 voxel a voxel and a half away: the exact
    // optical depths agree (the hot voxel's trilinear support does not reach the ray),
    // and the estimates of both match it.
    let ray = Ray::new(Vec3::new(-0.2, 0.5 + 1.5 / 16.0, 0.5), Vec3::X);
    let len = 1.4;
    let mut r = rng(61);
    let n = 200_000;
    let plain = Medium::grid(hot_grid(None), grey(0.3), grey(0.4), Phase::Isotropic).unwrap();
    let hot = Medium::grid(hot_grid(Some(1e8)), grey(0.3), grey(0.4), Phase::Isotropic).unwrap();
    let tau = plain.optical_depth(&ray, 0.0, len).g as f64;
    assert!((tau - hot.optical_depth(&ray, 0.0, len).g as f64).abs() < 1e-9 * tau);
    let t_ref = (-tau).exp();
    for (name, m) in [("plain", &plain), ("hot", &hot)] {
        let (mut s1, mut s2, mut esc) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            let t = m.transmittance(&ray, len, &mut r).g as f64;
            s1 += t;
            s2 += t * t;
            if let MediumEvent::Escape { weight } = m.sample_interaction(&ray, len, &mut r) {
                esc += weight.g as f64;
            }
        }
        let mean = s1 / n as f64;
        assert_mean(
            &format!("{name}: T"),
            mean,
            t_ref,
            s2 / n as f64 - mean * mean,
            n,
        );
        // grey coefficients: Woodcock tracking, P(escape) = T with weight 1
        assert_mean(
            &format!("{name}: escape"),
            esc / n as f64,
            t_ref,
            t_ref * (1.0 - t_ref),
            n,
        );
    }
}

#[test]
fn russian_roulette_keeps_dense_transmittance_unbiased() {
    // A dense ray (tau about 9, T about 1e-4): most walks fall below the roulette
    // threshold. The mean stays exp(-tau) within 5 standard errors (sample variance).
    let g = hot_grid(None);
    let m = Medium::grid(g, grey(2.0), grey(4.0), Phase::Isotropic).unwrap();
    let ray = Ray::new(Vec3::new(-0.2, 0.3, 0.6), Vec3::X);
    let len = 1.4;
    let t_ref = (-m.optical_depth(&ray, 0.0, len).g as f64).exp();
    assert!(t_ref < 1e-3 && t_ref > 1e-5, "T = {t_ref}");
    let mut r = rng(62);
    let n = 400_000;
    let (mut s1, mut s2) = (0.0f64, 0.0f64);
    for _ in 0..n {
        let t = m.transmittance(&ray, len, &mut r).g as f64;
        s1 += t;
        s2 += t * t;
    }
    let mean = s1 / n as f64;
    assert_mean(
        "dense ratio tracking with roulette",
        mean,
        t_ref,
        s2 / n as f64 - mean * mean,
        n,
    );
}

#[test]
fn ray_majorants_bound_the_density_on_the_ray() {
    // For random rays through a grid with a hot voxel: at 64 points of every reported
    // piece the density is at most the piece's majorant, and the pieces that do not
    // touch the hot voxel's cells get majorants near the cold field (below 3).
    let g = hot_grid(Some(1e8));
    let mut r = rng(63);
    let w2i = g.world_to_index();
    for _ in 0..2000 {
        let o = Vec3::splat(0.5) + uniform_sphere(r.uniform2()) * 1.2;
        let target = Vec3::splat(0.5) + uniform_sphere(r.uniform2()) * 0.2;
        let d = (target - o).normalize();
        let (oi, di) = (w2i.transform_point3(o), w2i.transform_vector3(d));
        g.ray_majorants(oi, di, 0.0, 3.0, |ta, tb, maj| {
            assert!(maj.is_finite() && maj > 0.0);
            let mut near_hot = false;
            for k in 0..64 {
                let t = ta + (tb - ta) * (k as f32 + 0.5) / 64.0;
                let p = oi + di * t;
                let dens = g.density_index(p);
                assert!(
                    dens <= maj * (1.0 + 1e-4),
                    "density {dens} above majorant {maj}"
                );
                near_hot |= (p - Vec3::splat(8.0)).abs().max_element() < 1.0;
            }
            assert!(near_hot || maj < 3.0, "cold piece with majorant {maj}");
            true
        });
    }
}

#[test]
fn henyey_greenstein_near_one_is_finite_with_exact_moments() {
    // g = +-0.9999 and +-0.99999: every sample has a unit direction and a finite positive
    // value and pdf; the pdf is finite at mu = +-1; E[mu] = g and
    // E[mu^2] = (1 + 2 g^2) / 3 within 5 standard errors (exact variances from
    // E[mu^4] = (8 g^4 + 20 g^2 + 7) / 35).
    let mut r = rng(64);
    for g in [0.9999f32, -0.9999, 0.99999, -0.99999] {
        let p = Phase::henyey_greenstein(g).unwrap();
        for mu in [-1.0f32, -0.5, 0.0, 0.999_999, 1.0] {
            let v = henyey_greenstein(mu, g);
            assert!(v.is_finite() && v > 0.0, "g {g} mu {mu}: {v}");
        }
        let peak =
            (1.0 + g.abs() as f64) / (4.0 * std::f64::consts::PI * (1.0 - g.abs() as f64).powi(2));
        let at = if g > 0.0 { 1.0 } else { -1.0 };
        let v = henyey_greenstein(at, g) as f64;
        assert!((v / peak - 1.0).abs() < 1e-5, "peak {v} vs {peak}");
        let g = g as f64;
        let m2 = (1.0 + 2.0 * g * g) / 3.0;
        let m4 = (8.0 * g.powi(4) + 20.0 * g * g + 7.0) / 35.0;
        let (mut s1, mut s2) = (0.0f64, 0.0f64);
        for _ in 0..N {
            let wo = uniform_sphere(r.uniform2());
            let s = p.sample(wo, r.uniform2()).unwrap();
            assert!((s.wi.length() - 1.0).abs() < 1e-4);
            assert!(s.value.is_finite() && s.value > 0.0 && s.pdf == s.value);
            assert!(p.eval(wo, s.wi).is_finite());
            let mu = -wo.dot(s.wi) as f64;
            s1 += mu;
            s2 += mu * mu;
        }
        assert_mean(&format!("g {g} E[mu]"), s1 / N as f64, g, m2 - g * g, N);
        assert_mean(
            &format!("g {g} E[mu^2]"),
            s2 / N as f64,
            m2,
            m4 - m2 * m2,
            N,
        );
    }
}

#[test]
fn coefficients_beyond_f32_range_are_refused() {
    // sigma 3e38 would overflow the estimators' sums: refused with the bound in the
    // message (homogeneous per coefficient; grid as density times sigma_t)
    let e = Medium::homogeneous(grey(0.0), grey(3e38), Phase::Isotropic).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("sigma_s") && msg.contains("1e30") && msg.contains("3"),
        "{msg}"
    );
    let e = Medium::grid(
        hot_grid(Some(1e8)),
        grey(1e22),
        grey(1e22),
        Phase::Isotropic,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("1e30") && e.contains("100000000"), "{e}");
    // up to the bound: finite estimates
    assert!(Medium::homogeneous(grey(1e30), grey(1e30), Phase::Isotropic).is_ok());
    let m = Medium::homogeneous(grey(0.0), Rgb::new(1e30, 1.0, 1e-30), Phase::Isotropic).unwrap();
    let mut r = rng(65);
    let ray = Ray::new(Vec3::ZERO, Vec3::X);
    for _ in 0..10_000 {
        match m.sample_interaction(&ray, 1.0, &mut r) {
            MediumEvent::Scatter { weight, .. } | MediumEvent::Escape { weight } => {
                assert!(weight.is_finite(), "{weight:?}")
            }
            MediumEvent::Absorb { .. } => {}
        }
        assert!(m.transmittance(&ray, 1.0, &mut r).is_finite());
    }
}
