//! `hashbeam render`: render a scene file to EXR + PNG.

use clap::Args;
use hashbeam::film::{ExrMetadata, write_exr, write_png};
use hashbeam::integrator::{Integrator, IntegratorKind};
use hashbeam::render::{Progress, RenderOptions, render};
use hashbeam::scene::Scene;
use hashbeam::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `hashbeam render`.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hashbeam render scenes/cornell_fog.json\n  hashbeam render scenes/cornell.json -o /tmp/c.exr --spp 16 --resolution 256x256\n  hashbeam render scenes/cornell.json --time 30 --threads 4\n\nCtrl-C finishes the current pass and writes the image; a second Ctrl-C aborts."
)]
pub struct RenderArgs {
    /// The scene file (JSON, see scenes/README.md).
    pub scene: PathBuf,
    /// Output EXR (default: the scene's name with .exr, in the current directory); a PNG
    /// preview is written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Samples per pixel (default: the scene's `render.spp`, else 64).
    #[arg(long, conflicts_with = "time")]
    pub spp: Option<u32>,
    /// Render for this many seconds instead of a fixed sample count.
    #[arg(long, allow_negative_numbers = true)]
    pub time: Option<f64>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Seed of the random numbers.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The integrator: `path` (unbiased volumetric path tracer).
    #[arg(long, default_value = "path", value_parser = parse_integrator)]
    pub integrator: IntegratorKind,
    /// Override the camera resolution, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Exposure of the PNG preview in stops (the EXR is not affected).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub exposure: f32,
    /// Largest number of scattering events on a path (default: the scene's
    /// `render.max_depth`, else 64).
    #[arg(long)]
    pub max_depth: Option<u32>,
}

fn parse_integrator(s: &str) -> std::result::Result<IntegratorKind, String> {
    s.parse()
}

fn parse_resolution(s: &str) -> std::result::Result<(u32, u32), String> {
    let bad = || format!("expected WIDTHxHEIGHT such as 640x480, found `{s}`");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    let max = hashbeam::scene::MAX_RESOLUTION;
    if w == 0 || h == 0 || w > max || h > max {
        return Err(format!(
            "expected width and height in 1..={max}, found `{s}`"
        ));
    }
    Ok((w, h))
}

/// Runs `hashbeam render`.
pub fn run(args: RenderArgs) -> Result<()> {
    if let Some(t) = args.time
        && !(t.is_finite() && t > 0.0)
    {
        return Err(Error::Argument {
            arg: "--time".into(),
            expected: "a positive number of seconds".into(),
            found: t.to_string(),
        });
    }
    if args.spp == Some(0) {
        return Err(Error::Argument {
            arg: "--spp".into(),
            expected: "at least 1".into(),
            found: "0".into(),
        });
    }
    if args.threads == Some(0) {
        return Err(Error::Argument {
            arg: "--threads".into(),
            expected: "at least 1".into(),
            found: "0".into(),
        });
    }
    let output = args.output.clone().unwrap_or_else(|| {
        let stem = args
            .scene
            .file_stem()
            .map(|s| s.to_os_string())
            .unwrap_or_else(|| "render".into());
        PathBuf::from(stem).with_extension("exr")
    });
    if output
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        != Some("exr".into())
    {
        return Err(Error::Argument {
            arg: "--output".into(),
            expected: "a path ending in .exr".into(),
            found: output.display().to_string(),
        });
    }
    let t_load = Instant::now();
    let mut scene = Scene::load(&args.scene)?;
    if let Some((w, h)) = args.resolution {
        scene.camera = scene.camera.clone().with_resolution(w, h);
    }
    if let Some(d) = args.max_depth {
        scene.settings.max_depth = d;
    }
    let load_time = t_load.elapsed();
    let spp = match (args.spp, args.time) {
        (Some(n), _) => n,
        (None, Some(_)) => u32::MAX,
        (None, None) => scene.settings.spp,
    };
    let opts = RenderOptions {
        spp,
        time_limit: args.time.map(Duration::from_secs_f64),
        seed: args.seed,
        threads: args.threads,
        integrator: Integrator::new(args.integrator, &scene),
    };
    let (w, h) = (scene.camera.width, scene.camera.height);
    eprintln!(
        "{}: {} shapes, {} triangles, {} lights; {w}x{h}; loaded in {:.2} s",
        args.scene.display(),
        scene.shapes.len(),
        scene.geometry.triangle_count(),
        scene.lights.len(),
        load_time.as_secs_f64()
    );
    if scene.lights.is_empty() {
        eprintln!("warning: the scene has no lights (and no emissive shapes): the image is black");
    }

    // Ctrl-C: finish the pass and write; a second one aborts
    let cancel = Arc::new(AtomicBool::new(false));
    {
        let cancel = cancel.clone();
        let _ = ctrlc::set_handler(move || {
            if cancel.swap(true, Ordering::SeqCst) {
                eprintln!("\naborted");
                std::process::exit(130);
            }
            eprintln!("\ninterrupted: finishing the current pass, then writing the image");
        });
    }

    let bar = match args.time {
        Some(t) => {
            let b = ProgressBar::new((t * 1000.0) as u64);
            b.set_style(
                ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {msg}")
                    .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            b
        }
        None => {
            let b = ProgressBar::new(spp as u64 * w as u64 * h as u64);
            b.set_style(
                ProgressStyle::with_template(
                    "{spinner} [{elapsed_precise}] {wide_bar} {percent:>3}% ETA {eta}",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
            );
            b
        }
    };
    let timed = args.time.is_some();
    let pixels = w as u64 * h as u64;
    let on_progress = |p: Progress| {
        if timed {
            bar.set_position(p.elapsed.as_millis() as u64);
            bar.set_message(format!("{} spp", p.done / pixels.max(1)));
        } else {
            bar.set_position(p.done);
        }
    };
    let (film, stats) = render(&scene, &opts, &on_progress, &cancel)?;
    bar.finish_and_clear();

    let image = film.image();
    let command_line: Vec<String> = std::env::args().collect();
    let meta = ExrMetadata {
        command_line: command_line.join(" "),
        scene: args.scene.display().to_string(),
        integrator: args.integrator.to_string(),
        spp: stats.spp,
        seed: args.seed,
        render_time_s: stats.elapsed.as_secs_f64(),
    };
    if stats.spp == 0 {
        return Err(Error::Argument {
            arg: if timed {
                "--time".into()
            } else {
                "--spp".into()
            },
            expected: "time for at least one sample per pixel".into(),
            found: "the render was stopped before the first pass ended".into(),
        });
    }
    write_exr(&output, w, h, &image, &meta)?;
    let png = output.with_extension("png");
    write_png(&png, w, h, &image, args.exposure)?;
    let rate = (stats.spp * pixels) as f64 / stats.elapsed.as_secs_f64().max(1e-9);
    eprintln!(
        "{} spp in {:.2} s ({:.2} M samples/s, {} passes){}; wrote {} and {}",
        stats.spp,
        stats.elapsed.as_secs_f64(),
        rate / 1e6,
        stats.passes,
        if stats.cancelled { ", interrupted" } else { "" },
        output.display(),
        png.display()
    );
    if stats.rejected > 0 {
        eprintln!(
            "warning: {} samples with a non-finite value were dropped",
            stats.rejected
        );
    }
    Ok(())
}
