//! Largest per-pixel difference between two EXR images of the same size:
//! `exr_maxdiff A.exr B.exr` prints the largest absolute difference of an RGB value,
//! the largest relative one (`|a - b| / max(|a|, |b|)`, over values not both zero) and
//! the number of values that differ at all; exit status 1 when the sizes differ.
//! Used to check that a refactor leaves images unchanged (bit-identical gives 0).
use std::process::ExitCode;

type Image = (usize, usize, Vec<[f32; 3]>);

fn read(path: &str) -> Result<Image, String> {
    let image = exr::prelude::read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![[0f32; 3]; res.width() * res.height()]),
        |(w, v): &mut (usize, Vec<[f32; 3]>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            v[pos.y() * *w + pos.x()] = [r, g, b]
        },
    )
    .map_err(|e| format!("{path}: {e}"))?;
    let size = image.layer_data.size;
    let (_, px) = image.layer_data.channel_data.pixels;
    Ok((size.width(), size.height(), px))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: exr_maxdiff A.exr B.exr");
        return ExitCode::from(2);
    }
    let (a, b) = match (read(&args[1]), read(&args[2])) {
        (Ok(a), Ok(b)) => (a, b),
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if (a.0, a.1) != (b.0, b.1) {
        eprintln!("sizes differ: {}x{} and {}x{}", a.0, a.1, b.0, b.1);
        return ExitCode::from(1);
    }
    let (mut max_abs, mut max_rel, mut differ) = (0f64, 0f64, 0usize);
    for (pa, pb) in a.2.iter().zip(&b.2) {
        for c in 0..3 {
            let (x, y) = (pa[c] as f64, pb[c] as f64);
            if x.to_bits() != y.to_bits() {
                differ += 1;
            }
            let d = (x - y).abs();
            max_abs = max_abs.max(d);
            let m = x.abs().max(y.abs());
            if m > 0.0 {
                max_rel = max_rel.max(d / m);
            }
        }
    }
    println!("max_abs {max_abs:e} max_rel {max_rel:e} differing_values {differ}");
    ExitCode::SUCCESS
}
