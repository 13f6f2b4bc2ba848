//! Downscales a rendered EXR to a small PNG preview (the README's scene previews):
//! an area-weighted box filter in linear RGB, then the renderer's own PNG encoding.
//!
//! `cargo run --release --example preview -- IN.exr OUT.png WIDTH [EXPOSURE]`; the
//! height keeps the aspect ratio.

use hashbeam::film::{read_exr, write_png};
use hashbeam::spectrum::Rgb;
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if !(4..=5).contains(&args.len()) {
        eprintln!("usage: preview IN.exr OUT.png WIDTH [EXPOSURE]");
        std::process::exit(2);
    }
    let (w, h, px) = match read_exr(Path::new(&args[1])) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let ow: u32 = match args[3].parse() {
        Ok(v) if v >= 1 && v <= w => v,
        _ => {
            eprintln!("error: WIDTH must be in 1..={w}, found `{}`", args[3]);
            std::process::exit(2);
        }
    };
    let exposure: f32 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let oh = ((h as f64 * ow as f64 / w as f64).round() as u32).max(1);
    let (sx, sy) = (w as f64 / ow as f64, h as f64 / oh as f64);
    let mut out = vec![Rgb::BLACK; (ow * oh) as usize];
    for oy in 0..oh {
        for ox in 0..ow {
            // the source rectangle [x0, x1) x [y0, y1), each source pixel weighted by
            // its overlap with it
            let (x0, x1) = (ox as f64 * sx, (ox + 1) as f64 * sx);
            let (y0, y1) = (oy as f64 * sy, (oy + 1) as f64 * sy);
            let mut sum = [0.0f64; 3];
            let mut wsum = 0.0;
            for y in y0.floor() as u32..(y1.ceil() as u32).min(h) {
                let wy = (y1.min(y as f64 + 1.0) - y0.max(y as f64)).max(0.0);
                for x in x0.floor() as u32..(x1.ceil() as u32).min(w) {
                    let wx = (x1.min(x as f64 + 1.0) - x0.max(x as f64)).max(0.0);
                    let c = px[(y * w + x) as usize].to_array();
                    for k in 0..3 {
                        sum[k] += wx * wy * c[k] as f64;
                    }
                    wsum += wx * wy;
                }
            }
            let s = sum.map(|v| (v / wsum) as f32);
            out[(oy * ow + ox) as usize] = Rgb::new(s[0], s[1], s[2]);
        }
    }
    if let Err(e) = write_png(Path::new(&args[2]), ow, oh, &out, exposure) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
