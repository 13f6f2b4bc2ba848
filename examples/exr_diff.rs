//! Largest pixel difference between two images of the same size:
//! `exr_diff A.exr B.exr [MAX_REL]` prints the maximum absolute and the maximum relative
//! difference over the R, G and B values, with the pixel and channel where each occurs,
//! and exits with status 1 when a threshold `MAX_REL` is given and the relative
//! difference exceeds it (status 2 on a usage or read error).
//!
//! The relative difference of two values a, b is `|a - b| / max(|a|, |b|)` (0 when both
//! are 0), so it is symmetric and reads as "how many float roundings apart": two renders
//! that hold the same sums added in another order differ by about 1e-7. It is the check
//! of a render merged from parts against the same render in one process
//! (scripts/slurm/ci_check.sh).
use std::process::ExitCode;

type Image = (usize, usize, Vec<[f32; 3]>);

/// The library's EXR reader (`film::read_exr`), as `[f32; 3]` pixels.
fn read(path: &str) -> Result<Image, String> {
    let (w, h, px) =
        hashbeam::film::read_exr(std::path::Path::new(path)).map_err(|e| e.to_string())?;
    Ok((
        w as usize,
        h as usize,
        px.into_iter().map(|p| [p.r, p.g, p.b]).collect(),
    ))
}

/// The largest difference found, with where it is: (value, x, y, channel).
#[derive(Default)]
struct Worst {
    abs: (f64, usize, usize, usize),
    rel: (f64, usize, usize, usize),
}

fn diff(a: &Image, b: &Image) -> Worst {
    let mut worst = Worst::default();
    for y in 0..a.1 {
        for x in 0..a.0 {
            let (p, q) = (a.2[y * a.0 + x], b.2[y * a.0 + x]);
            for c in 0..3 {
                let (u, v) = (p[c] as f64, q[c] as f64);
                // Equal values (or two NaNs) are 0 apart; a NaN or an infinity against
                // anything else is infinitely apart.
                let (abs, rel) = if u == v || (u.is_nan() && v.is_nan()) {
                    (0.0, 0.0)
                } else if !(u - v).is_finite() {
                    (f64::INFINITY, f64::INFINITY)
                } else {
                    let abs = (u - v).abs();
                    (abs, abs / u.abs().max(v.abs()))
                };
                if abs > worst.abs.0 {
                    worst.abs = (abs, x, y, c);
                }
                if rel > worst.rel.0 {
                    worst.rel = (rel, x, y, c);
                }
            }
        }
    }
    worst
}

fn main() -> ExitCode {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 3 && a.len() != 4 {
        eprintln!("usage: exr_diff A.exr B.exr [MAX_REL]");
        return ExitCode::from(2);
    }
    let threshold = match a.get(3).map(|s| s.parse::<f64>()) {
        None => None,
        Some(Ok(t)) if t >= 0.0 => Some(t),
        Some(_) => {
            eprintln!("MAX_REL must be a number >= 0, found '{}'", a[3]);
            return ExitCode::from(2);
        }
    };
    let (p, q) = match (read(&a[1]), read(&a[2])) {
        (Ok(p), Ok(q)) => (p, q),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    if (p.0, p.1) != (q.0, q.1) {
        eprintln!(
            "the images differ in size: {}x{} against {}x{}",
            p.0, p.1, q.0, q.1
        );
        return ExitCode::from(2);
    }
    let w = diff(&p, &q);
    let ch = ['R', 'G', 'B'];
    println!(
        "max abs {:.3e} at ({}, {}) {}  max rel {:.3e} at ({}, {}) {}  ({}x{} pixels)",
        w.abs.0, w.abs.1, w.abs.2, ch[w.abs.3], w.rel.0, w.rel.1, w.rel.2, ch[w.rel.3], p.0, p.1
    );
    match threshold {
        Some(t) if w.rel.0 > t => {
            eprintln!("max rel {:.3e} is above {t:e}", w.rel.0);
            ExitCode::FAILURE
        }
        Some(t) => {
            println!("max rel is below {t:e}");
            ExitCode::SUCCESS
        }
        None => ExitCode::SUCCESS,
    }
}
