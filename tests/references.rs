//! The references of `tests/common/reference.rs` against the numbers of REFERENCES.md
//! (section 2.3's airlight table and `F` values, section 8's critical values) and against
//! each other (three independent quadratures of the same single-scattering integral, the
//! `E_2` closed form against quadrature in `t`). Deterministic: tolerances are the
//! references' own accuracy.

mod common;

use common::reference::{
    Airlight, ISOTROPIC, airlight_ahead, airlight_behind, airlight_iso, airlight_t, airlight_theta,
    erfc, exp_int, hg, integrate, student_t_critical, z_critical,
};
use std::f64::consts::{FRAC_PI_2, PI};

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

fn assert_rel(what: &str, got: f64, want: f64, tol: f64) {
    println!(
        "{what}: {got:.15e} vs {want:.15e} (rel {:.1e})",
        rel(got, want)
    );
    assert!(rel(got, want) <= tol, "{what}: {got} vs {want}");
}

/// REFERENCES 2.3's cases: (name, sigma_s, sigma_t, D, gamma, t_max, L).
pub const TABLE: [(&str, f64, f64, f64, f64, f64, f64); 4] = [
    ("A", 0.5, 0.5, 2.0, FRAC_PI_2, 10.0, 3.84566658764e-3),
    ("B", 0.5, 1.0, 2.0, PI / 3.0, 5.0, 1.74241738964e-3),
    ("D", 0.1, 0.1, 10.0, 2.5, 20.0, 8.92709708501e-5),
    ("E", 2.0, 2.5, 0.5, 1.0, 3.0, 8.4375745282e-2),
];

fn case(c: &(&str, f64, f64, f64, f64, f64, f64)) -> Airlight {
    Airlight {
        sigma_s: c.1,
        sigma_t: c.2,
        d: c.3,
        gamma: c.4,
        t_max: c.5,
        i0: 1.0,
    }
}

#[test]
fn f_values_match_references() {
    let f = |u: f64, v: f64| {
        integrate(
            |xi| {
                if xi >= FRAC_PI_2 {
                    0.0
                } else {
                    (-u * xi.tan()).exp()
                }
            },
            0.0,
            v,
            0.0,
            1e-14,
        )
    };
    for (u, v, want) in [
        (0.5, 0.7, 0.582076730466643),
        (1.0, FRAC_PI_2, 0.621449624235813),
        (3.0, 1.2, 0.291941587108787),
        (20.0, 1.5, 0.0497570026590213),
        (100.0, FRAC_PI_2, 0.00999800239283996),
    ] {
        assert_rel(&format!("F({u}, {v})"), f(u, v), want, 1e-13);
    }
}

#[test]
fn airlight_table_by_three_quadratures() {
    for c in &TABLE {
        let a = case(c);
        let closed = airlight_iso(&a);
        assert_rel(&format!("case {} closed form", c.0), closed, c.6, 2e-11);
        let theta = airlight_theta(&a, |_| ISOTROPIC);
        assert_rel(&format!("case {} theta", c.0), theta, closed, 1e-12);
        let t = airlight_t(&a, |_| ISOTROPIC);
        assert_rel(&format!("case {} t", c.0), t, closed, 1e-11);
        // the infinite segment by both routes
        let inf = Airlight {
            t_max: f64::INFINITY,
            ..a
        };
        assert_rel(
            &format!("case {} t_max = inf", c.0),
            airlight_theta(&inf, |_| ISOTROPIC),
            airlight_iso(&inf),
            1e-12,
        );
    }
}

#[test]
fn henyey_greenstein_airlight_agrees_in_theta_and_t() {
    for c in &TABLE {
        for g in [-0.7, -0.3, 0.4, 0.8] {
            let a = case(c);
            let theta = airlight_theta(&a, |mu| hg(g, mu));
            let t = airlight_t(&a, |mu| hg(g, mu));
            assert_rel(&format!("case {} g {g}", c.0), theta, t, 1e-11);
        }
    }
    // normalisation and mean cosine of the reference HG itself
    for g in [-0.9, -0.5, 0.0, 0.3, 0.9] {
        let norm = integrate(|mu| 2.0 * PI * hg(g, mu), -1.0, 1.0, 0.0, 1e-14);
        let mean = integrate(|mu| 2.0 * PI * mu * hg(g, mu), -1.0, 1.0, 0.0, 1e-14);
        assert!(
            (norm - 1.0).abs() < 1e-13 && (mean - g).abs() < 1e-13,
            "g {g}"
        );
    }
}

#[test]
fn on_axis_formulas() {
    // case H: gamma = pi, t_max = inf
    let h = airlight_behind(0.7, 1.3, 1.0, 0.8, f64::INFINITY);
    assert_rel("case H", h, 6.66455684749e-3, 2e-11);
    // the E2 formula with a finite segment against quadrature in t
    for (ss, st, d, t_max) in [
        (0.7, 1.3, 0.8, 3.0),
        (0.2, 0.5, 2.0, 10.0),
        (1.0, 1.0, 0.5, 0.4),
    ] {
        let a = Airlight {
            sigma_s: ss,
            sigma_t: st,
            d,
            gamma: PI,
            t_max,
            i0: 1.0,
        };
        assert_rel(
            "gamma = pi",
            airlight_behind(ss, st, 1.0, d, t_max),
            airlight_t(&a, |_| ISOTROPIC),
            1e-11,
        );
        // gamma = 0, light beyond the segment
        let ahead = Airlight {
            gamma: 0.0,
            d: t_max + d,
            ..a
        };
        assert_rel(
            "gamma = 0",
            airlight_ahead(ss, st, 1.0, t_max + d, t_max),
            airlight_t(&ahead, |_| ISOTROPIC),
            1e-11,
        );
    }
}

#[test]
fn exponential_integrals() {
    // E_n(x) = int_0^1 exp(-x / u) u^(n - 2) du (t = 1 / u), by quadrature
    for n in [1u32, 2, 3] {
        for x in [0.01, 0.3, 1.0, 1.7, 2.08, 5.0, 30.0] {
            let q = integrate(
                |u: f64| {
                    if u <= 0.0 {
                        0.0
                    } else {
                        (-x / u).exp() * u.powi(n as i32 - 2)
                    }
                },
                0.0,
                1.0,
                0.0,
                1e-14,
            );
            assert_rel(&format!("E{n}({x})"), exp_int(n, x), q, 1e-12);
        }
    }
    assert_rel("E1(1)", exp_int(1, 1.0), 0.219_383_934_395_520_27, 1e-14);
    assert_rel("E2(1)", exp_int(2, 1.0), 0.148_495_506_775_922_05, 1e-14);
}

#[test]
fn critical_values_match_references() {
    assert_rel("erfc(1)", erfc(1.0), 0.157_299_207_050_285_13, 1e-13);
    assert_rel("erfc(3)", erfc(3.0), 2.209_049_699_858_544e-5, 1e-12);
    assert_rel("erfc(0.5)", erfc(0.5), 0.479_500_122_186_953_5, 1e-13);
    // REFERENCES 8.1 (three digits)
    for (alpha, z) in [(1e-3, 3.29), (1e-4, 3.89), (1e-6, 4.89)] {
        assert!((z_critical(alpha) - z).abs() < 0.006, "z {alpha}");
    }
    for (df, vals) in [
        (15, [4.07, 5.24, 7.90]),
        (31, [3.63, 4.46, 6.07]),
        (63, [3.45, 4.16, 5.42]),
    ] {
        for (alpha, t) in [1e-3, 1e-4, 1e-6].iter().zip(vals) {
            let got = student_t_critical(df, *alpha);
            println!("t_{df}({alpha}) = {got:.4}");
            assert!(
                (got - t).abs() < 0.006,
                "t_{df}({alpha}) = {got}, table {t}"
            );
        }
    }
    // large df tends to z
    assert!((student_t_critical(1_000_000, 1e-4) - z_critical(1e-4)).abs() < 1e-4);
}
