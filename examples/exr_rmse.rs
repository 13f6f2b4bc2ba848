//! Relative RMSE of an image against a reference, over the whole image and an optional
//! pixel rectangle: `exr_rmse REF.exr TEST.exr [X0 Y0 X1 Y1]` (the rectangle is
//! half-open, in pixels, origin at the top left).
//!
//! The figure is `sqrt(sum |t - r|^2 / sum |r|^2)` over the RGB values, the usual
//! relative error of a converging renderer against a long reference render. It includes
//! the reference's own noise, so compare it with the RMSE of a second, independent
//! reference (or of the same render at twice the samples) before reading small values.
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

fn rel_rmse(r: &Image, t: &Image, rect: [usize; 4]) -> f64 {
    let (mut num, mut den) = (0f64, 0f64);
    for y in rect[1]..rect[3] {
        for x in rect[0]..rect[2] {
            let (a, b) = (r.2[y * r.0 + x], t.2[y * t.0 + x]);
            for c in 0..3 {
                num += (b[c] as f64 - a[c] as f64).powi(2);
                den += (a[c] as f64).powi(2);
            }
        }
    }
    (num / den.max(1e-300)).sqrt()
}

fn main() -> ExitCode {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 3 && a.len() != 7 {
        eprintln!("usage: exr_rmse REF.exr TEST.exr [X0 Y0 X1 Y1]");
        return ExitCode::FAILURE;
    }
    let (r, t) = match (read(&a[1]), read(&a[2])) {
        (Ok(r), Ok(t)) => (r, t),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    if (r.0, r.1) != (t.0, t.1) {
        eprintln!(
            "the images differ in size: {}x{} against {}x{}",
            r.0, r.1, t.0, t.1
        );
        return ExitCode::FAILURE;
    }
    let whole = [0, 0, r.0, r.1];
    print!("whole {:.4}", rel_rmse(&r, &t, whole));
    if a.len() == 7 {
        let v: Result<Vec<usize>, _> = a[3..7].iter().map(|s| s.parse()).collect();
        match v {
            Ok(v) if v[0] < v[2] && v[1] < v[3] && v[2] <= r.0 && v[3] <= r.1 => {
                print!("  region {:.4}", rel_rmse(&r, &t, [v[0], v[1], v[2], v[3]]));
            }
            _ => {
                eprintln!("\nthe rectangle must be X0 Y0 X1 Y1 inside the image, X0 < X1, Y0 < Y1");
                return ExitCode::FAILURE;
            }
        }
    }
    println!();
    ExitCode::SUCCESS
}
