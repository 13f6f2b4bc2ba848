//! `hashbeam render`: render a scene file to EXR + PNG.

use clap::Args;
use hashbeam::film::{ExrMetadata, Film, write_exr, write_png};
use hashbeam::index::{BuildOptions, IndexKind};
use hashbeam::integrator::photon::{
    self, Kernel, MapKind, PassReport, PhotonOptions, PhotonStats, RadiusMode, SingleScatter,
};
use hashbeam::integrator::reverse::{self, ReverseOptions, ReverseStats};
use hashbeam::integrator::{Integrator, IntegratorKind};
use hashbeam::render::{Progress, RenderOptions, render};
use hashbeam::scene::{IntegratorName, Scene};
use hashbeam::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Arguments of `hashbeam render`.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hashbeam render scenes/cornell_fog.json\n  hashbeam render scenes/cornell.json -o /tmp/c.exr --spp 16 --resolution 256x256\n  hashbeam render scenes/cornell.json --time 30 --threads 4\n  hashbeam render scenes/cornell_fog.json --integrator photon --passes 32 --stats\n  hashbeam render scenes/cornell_fog.json --integrator photon --time 60 --write-every 10 --index grid\n  hashbeam render scenes/cornell_fog.json --integrator reverse --passes 16 --pixel-radius 3 --stats\n\nCtrl-C finishes the current pass and writes the image; a second Ctrl-C aborts."
)]
pub struct RenderArgs {
    /// The scene file (JSON, see scenes/README.md).
    pub scene: PathBuf,
    /// Output EXR (default: the scene's name with .exr, in the current directory); a PNG
    /// preview is written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Replace an existing output (EXR or PNG) even when it is read-only.
    #[arg(long)]
    pub force: bool,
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
    /// The integrator: `path` (unbiased volumetric path tracer), `photon`
    /// (progressive volumetric photon mapping; the options below marked "photon") or
    /// `reverse` (progressive photon mapping with reverse camera photon maps; it takes
    /// the options marked "photon" that make sense for it and "reverse")
    /// [default: the scene's `render.integrator`, else path].
    #[arg(long, value_parser = parse_integrator)]
    pub integrator: Option<Method>,
    /// Override the camera resolution, WIDTHxHEIGHT.
    #[arg(long, value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Exposure of the PNG preview in stops (the EXR is not affected).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = parse_exposure)]
    pub exposure: f32,
    /// Largest number of scattering events on a path (default: the scene's
    /// `render.max_depth`, else 64).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// photon: passes (photon tracing, map build, camera pass), an upper bound with
    /// `--time` [default: the scene's `render.passes`, else 16; unbounded with `--time`].
    #[arg(long)]
    pub passes: Option<u32>,
    /// photon: photons emitted per pass [default: the scene's `render.photons`, else
    /// 200000].
    #[arg(long)]
    pub photons: Option<u64>,
    /// photon: camera samples per pixel per pass [default: the scene's
    /// `render.pass_spp`, else 1].
    #[arg(long)]
    pub pass_spp: Option<u32>,
    /// photon: write the image so far every this many seconds (atomically).
    #[arg(long, allow_negative_numbers = true)]
    pub write_every: Option<f64>,
    /// photon: the index of every photon map: brute, kdtree, grid, bvh, hashtree
    /// [default: kdtree, the fastest on the shipped scenes].
    #[arg(long, value_parser = parse_index)]
    pub index: Option<IndexKind>,
    /// photon: print the stage profile (the paper's Table 1 layout), photons stored per
    /// map, radius range and index memory.
    #[arg(long)]
    pub stats: bool,
    /// photon: write the last pass's photon maps as PLY spheres: FILE.ply becomes
    /// FILE-volume.ply, FILE-caustic.ply and FILE-global.ply (maps of one kind together,
    /// the largest first).
    #[arg(long)]
    pub dump_photons: Option<PathBuf>,
    /// photon: density-estimation kernel, constant or biweight [default: biweight].
    #[arg(long)]
    pub kernel: Option<Kernel>,
    /// photon: progressive radius parameter alpha in (0, 1) [default: 0.6667].
    #[arg(long, allow_negative_numbers = true)]
    pub alpha: Option<f32>,
    /// photon: neighbours for the density radius [default: the scene's `render.k`,
    /// else 16].
    #[arg(long)]
    pub k: Option<usize>,
    /// photon: largest density radius (scene units) [default: the scene's
    /// `render.r_max`, else 2% of the scene diagonal].
    #[arg(long, allow_negative_numbers = true)]
    pub r_max: Option<f32>,
    /// photon: one fixed first-pass radius (scene units) instead of density radii.
    #[arg(long, conflicts_with_all = ["k", "r_max"], allow_negative_numbers = true)]
    pub radius: Option<f32>,
    /// photon: single scattering of direct light from photons, or by next-event
    /// estimation along camera rays (nee) [default: the scene's
    /// `render.single_scatter`, else photons].
    #[arg(long)]
    pub single_scatter: Option<SingleScatter>,
    /// photon: one final-gather ray at the first diffuse hit [default: the scene's
    /// `render.final_gather`, else off].
    #[arg(long)]
    pub final_gather: bool,
    /// photon: no final gathering, whatever the scene's `render.final_gather` says.
    #[arg(long, conflicts_with = "final_gather")]
    pub no_final_gather: bool,
    /// photon: build the maps of a pass one after the other instead of concurrently
    /// (largest first).
    #[arg(long)]
    pub sequential_build: bool,
    /// reverse: first-pass radius of the camera points in pixel footprints at their
    /// path length [default: 2].
    #[arg(long, allow_negative_numbers = true)]
    pub pixel_radius: Option<f32>,
}

/// The integrators of the command line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// Unbiased path tracer.
    Path,
    /// Progressive photon mapping.
    Photon,
    /// Progressive photon mapping with reverse (camera) photon maps.
    Reverse,
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(match self {
            Method::Path => "path",
            Method::Photon => "photon",
            Method::Reverse => "reverse",
        })
    }
}

fn parse_integrator(s: &str) -> std::result::Result<Method, String> {
    match s {
        "path" => Ok(Method::Path),
        "photon" => Ok(Method::Photon),
        "reverse" => Ok(Method::Reverse),
        _ => Err(format!(
            "expected one of path, photon, reverse, found `{s}`"
        )),
    }
}

fn parse_index(s: &str) -> std::result::Result<IndexKind, String> {
    s.parse()
        .map_err(|e: hashbeam::index::IndexError| e.to_string())
}

/// Largest `--exposure` magnitude in stops: `2^±126` is still a normal f32 factor.
const MAX_EXPOSURE_STOPS: f32 = 126.0;

fn parse_exposure(s: &str) -> std::result::Result<f32, String> {
    let bad = || {
        format!(
            "expected a number of stops in -{MAX_EXPOSURE_STOPS}..={MAX_EXPOSURE_STOPS}, \
             found `{s}`"
        )
    };
    let v: f32 = s.trim().parse().map_err(|_| bad())?;
    if !v.is_finite() || v.abs() > MAX_EXPOSURE_STOPS {
        return Err(bad());
    }
    Ok(v)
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
    let (method, from_scene) = match args.integrator {
        Some(m) => (m, false),
        None => (
            match scene.settings.integrator {
                IntegratorName::Path => Method::Path,
                IntegratorName::Photon => Method::Photon,
                IntegratorName::Reverse => Method::Reverse,
            },
            true,
        ),
    };
    let chosen_by = if from_scene {
        format!(
            "the scene's render.integrator `{}` (choose with --integrator)",
            method
        )
    } else {
        format!("--integrator {method}")
    };
    if method == Method::Path {
        // (option, set, the integrators that take it)
        let photon_only = [
            ("--passes", args.passes.is_some(), "photon or reverse"),
            ("--photons", args.photons.is_some(), "photon or reverse"),
            ("--pass-spp", args.pass_spp.is_some(), "photon or reverse"),
            (
                "--write-every",
                args.write_every.is_some(),
                "photon or reverse",
            ),
            ("--index", args.index.is_some(), "photon or reverse"),
            ("--stats", args.stats, "photon or reverse"),
            ("--dump-photons", args.dump_photons.is_some(), "photon"),
            ("--kernel", args.kernel.is_some(), "photon or reverse"),
            ("--alpha", args.alpha.is_some(), "photon or reverse"),
            ("--k", args.k.is_some(), "photon"),
            ("--r-max", args.r_max.is_some(), "photon"),
            ("--radius", args.radius.is_some(), "photon"),
            ("--single-scatter", args.single_scatter.is_some(), "photon"),
            ("--final-gather", args.final_gather, "photon"),
            ("--no-final-gather", args.no_final_gather, "photon"),
            (
                "--sequential-build",
                args.sequential_build,
                "photon or reverse",
            ),
            ("--pixel-radius", args.pixel_radius.is_some(), "reverse"),
        ];
        if let Some((name, _, only)) = photon_only.iter().find(|(_, on, _)| *on) {
            return Err(Error::Argument {
                arg: (*name).into(),
                expected: format!("this option only with --integrator {only}"),
                found: chosen_by,
            });
        }
    } else if args.spp.is_some() {
        return Err(Error::Argument {
            arg: "--spp".into(),
            expected: format!(
                "--passes and --pass-spp with --integrator {method} (--spp with --integrator path)"
            ),
            found: chosen_by,
        });
    }
    let photon_only = [
        ("--dump-photons", args.dump_photons.is_some()),
        ("--k", args.k.is_some()),
        ("--r-max", args.r_max.is_some()),
        ("--radius", args.radius.is_some()),
        ("--single-scatter", args.single_scatter.is_some()),
        ("--final-gather", args.final_gather),
        ("--no-final-gather", args.no_final_gather),
    ];
    let reverse_only = [("--pixel-radius", args.pixel_radius.is_some())];
    let misplaced = match method {
        Method::Reverse => photon_only
            .iter()
            .find(|(_, on)| *on)
            .map(|(n, _)| (*n, "photon")),
        Method::Photon => reverse_only
            .iter()
            .find(|(_, on)| *on)
            .map(|(n, _)| (*n, "reverse")),
        Method::Path => None,
    };
    if let Some((name, only)) = misplaced {
        return Err(Error::Argument {
            arg: name.into(),
            expected: format!("this option only with --integrator {only}"),
            found: chosen_by,
        });
    }
    if let Some(w) = args.write_every
        && !(w.is_finite() && w > 0.0)
    {
        return Err(Error::Argument {
            arg: "--write-every".into(),
            expected: "a positive number of seconds".into(),
            found: w.to_string(),
        });
    }
    if let Some((w, h)) = args.resolution {
        scene.camera = scene.camera.clone().with_resolution(w, h);
    }
    if let Some(d) = args.max_depth {
        scene.settings.max_depth = d;
    }
    let load_time = t_load.elapsed();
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
    // memory, threads and pass size, before anything large is allocated (issue 13)
    hashbeam::resources::check(&match method {
        Method::Path => hashbeam::resources::Request {
            width: w,
            height: h,
            threads: args.threads,
            ..Default::default()
        },
        Method::Photon => {
            let o = photon_options(&args, &scene);
            hashbeam::resources::Request {
                width: w,
                height: h,
                photons_per_pass: o.photons,
                pass_spp: o.pass_spp as u64,
                stores_camera_points: false,
                threads: args.threads,
            }
        }
        Method::Reverse => {
            let o = reverse_options(&args, &scene);
            hashbeam::resources::Request {
                width: w,
                height: h,
                photons_per_pass: o.light_paths,
                pass_spp: o.pass_spp as u64,
                stores_camera_points: true,
                threads: args.threads,
            }
        }
    })?;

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
    if method == Method::Photon {
        return run_photon(&args, &scene, &output, &cancel);
    }
    if method == Method::Reverse {
        return run_reverse(&args, &scene, &output, &cancel);
    }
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
        integrator: Integrator::new(IntegratorKind::Path, &scene),
    };
    check_output(&output, args.force)?;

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
        integrator: method.to_string(),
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

/// The photon options: the command line's, else the scene's `render` block's, else the
/// integrator's defaults.
fn photon_options(args: &RenderArgs, scene: &Scene) -> PhotonOptions {
    let mut o = PhotonOptions::from_scene(scene);
    if let Some(n) = args.passes {
        o.passes = n;
    } else if args.time.is_some() {
        o.passes = u32::MAX;
    }
    if let Some(n) = args.photons {
        o.photons = n;
    }
    if let Some(n) = args.pass_spp {
        o.pass_spp = n;
    }
    o.time_limit = args.time.map(Duration::from_secs_f64);
    o.seed = args.seed;
    o.threads = args.threads;
    if let Some(k) = args.index {
        o.index = k;
        o.build = BuildOptions::tuned(k);
    }
    if let Some(k) = args.kernel {
        o.kernel = k;
    }
    if let Some(a) = args.alpha {
        o.alpha = a;
    }
    if let RadiusMode::Density { k, r_max } = o.radius {
        o.radius = RadiusMode::Density {
            k: args.k.unwrap_or(k),
            r_max: args.r_max.unwrap_or(r_max),
        };
    }
    if let Some(r) = args.radius {
        o.radius = RadiusMode::Fixed(r);
    }
    if let Some(s) = args.single_scatter {
        o.single_scatter = s;
    }
    if args.final_gather {
        o.final_gather = true;
    } else if args.no_final_gather {
        o.final_gather = false;
    }
    o.parallel_build = !args.sequential_build;
    o.max_depth = scene.settings.max_depth;
    o.profile = args.stats;
    o
}

/// `--dump-photons FILE.ply`: the file for maps of `kind` (`FILE-volume.ply`, ...).
fn dump_path(base: &Path, kind: MapKind) -> PathBuf {
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "photons".into());
    base.with_file_name(format!("{stem}-{}.ply", kind.name()))
}

fn run_photon(args: &RenderArgs, scene: &Scene, output: &Path, cancel: &AtomicBool) -> Result<()> {
    let opts = photon_options(args, scene);
    opts.validate()?;
    if opts.passes == 0 {
        return Err(Error::Argument {
            arg: "--passes".into(),
            expected: "at least 1".into(),
            found: "0".into(),
        });
    }
    check_output(output, args.force)?;
    let mut progress = Progressive::new(args, output, "photon", opts.passes);
    let mut on_pass = |r: &PassReport| -> Result<()> {
        let msg = format!("{} photons stored", r.stored);
        progress.pass(r.pass, r.elapsed, r.film, &msg)
    };
    let result = photon::render(scene, &opts, &mut on_pass, cancel)?;
    let stats = &result.stats;
    progress.finish(&result.film, stats.passes, stats.spp, stats.elapsed)?;
    eprintln!(
        "{} passes in {:.2} s ({:.3} s/pass, {} photons/pass, {} spp){}; wrote {} and {}",
        stats.passes,
        stats.elapsed.as_secs_f64(),
        stats.elapsed.as_secs_f64() / stats.passes as f64,
        opts.photons,
        stats.spp,
        if stats.cancelled { ", interrupted" } else { "" },
        output.display(),
        output.with_extension("png").display()
    );
    if stats.rejected > 0 {
        eprintln!(
            "warning: {} samples with a non-finite value were dropped",
            stats.rejected
        );
    }
    if let (Some(base), Some(maps)) = (&args.dump_photons, &result.maps) {
        for kind in MapKind::ALL {
            let mut of_kind: Vec<_> = maps.maps.iter().filter(|m| m.key.kind == kind).collect();
            // largest map first: its photons are the file's first ones (one map alone is
            // what a renderer's index holds; scripts/photon_maps.sh cuts it out)
            of_kind.sort_by_key(|m| std::cmp::Reverse(m.len()));
            let Some(largest) = of_kind.first() else {
                continue;
            };
            let path = dump_path(base, kind);
            let n: usize = of_kind.iter().map(|m| m.len()).sum();
            photon::map::write_ply_maps(&path, &of_kind)?;
            eprintln!(
                "wrote {} ({n} photons in {} map{}; the first {} are the largest map, {})",
                path.display(),
                of_kind.len(),
                if of_kind.len() == 1 { "" } else { "s" },
                largest.len(),
                maps.name(scene, largest.key)
            );
        }
    }
    if args.stats {
        print_stats(&opts, stats);
    }
    Ok(())
}

/// The progress bar, partial writes (`--write-every`) and final write of the
/// progressive integrators (`photon`, `reverse`).
struct Progressive<'a> {
    bar: ProgressBar,
    output: &'a Path,
    exposure: f32,
    timed: bool,
    write_every: Option<Duration>,
    last_write: Duration,
    command_line: String,
    scene: String,
    integrator: &'static str,
    seed: u64,
}

impl<'a> Progressive<'a> {
    fn new(args: &RenderArgs, output: &'a Path, integrator: &'static str, passes: u32) -> Self {
        let bar = match args.time {
            Some(t) => ProgressBar::new((t * 1000.0) as u64),
            None => ProgressBar::new(passes as u64),
        };
        bar.set_style(
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] {wide_bar} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Self {
            bar,
            output,
            exposure: args.exposure,
            timed: args.time.is_some(),
            write_every: args.write_every.map(Duration::from_secs_f64),
            last_write: Duration::ZERO,
            command_line: std::env::args().collect::<Vec<_>>().join(" "),
            scene: args.scene.display().to_string(),
            integrator,
            seed: args.seed,
        }
    }

    fn meta(&self, spp: u64, elapsed: Duration) -> ExrMetadata {
        ExrMetadata {
            command_line: self.command_line.clone(),
            scene: self.scene.clone(),
            integrator: self.integrator.into(),
            spp,
            seed: self.seed,
            render_time_s: elapsed.as_secs_f64(),
        }
    }

    /// After each pass: the bar, and the partial image when `--write-every` is due.
    fn pass(&mut self, pass: u32, elapsed: Duration, film: &Film, what: &str) -> Result<()> {
        if self.timed {
            self.bar.set_position(elapsed.as_millis() as u64);
        } else {
            self.bar.set_position(pass as u64);
        }
        self.bar.set_message(format!(
            "pass {pass}, {what}, {:.2} s/pass",
            elapsed.as_secs_f64() / pass.max(1) as f64
        ));
        if let Some(every) = self.write_every
            && elapsed - self.last_write >= every
        {
            let meta = self.meta(film.samples(), elapsed);
            write_exr(
                self.output,
                film.width(),
                film.height(),
                &film.image(),
                &meta,
            )?;
            self.last_write = elapsed;
        }
        Ok(())
    }

    /// The final EXR and PNG; an error when not one pass completed.
    fn finish(&self, film: &Film, passes: u32, spp: u64, elapsed: Duration) -> Result<()> {
        self.bar.finish_and_clear();
        if passes == 0 {
            return Err(Error::Argument {
                arg: if self.timed {
                    "--time".into()
                } else {
                    "--passes".into()
                },
                expected: "time for at least one pass".into(),
                found: "the render was stopped before the first pass ended".into(),
            });
        }
        write_outputs(film, self.output, self.exposure, &self.meta(spp, elapsed))
    }
}

/// Fails before the render, not after it, when the EXR or its PNG cannot be written
/// (called once every argument is validated, so that argument errors come first).
fn check_output(output: &Path, force: bool) -> Result<()> {
    for path in [output.to_path_buf(), output.with_extension("png")] {
        hashbeam::film::check_writable(&path, force)?;
    }
    Ok(())
}

fn write_outputs(film: &Film, output: &Path, exposure: f32, meta: &ExrMetadata) -> Result<()> {
    let (w, h) = (film.width(), film.height());
    let image = film.image();
    write_exr(output, w, h, &image, meta)?;
    write_png(&output.with_extension("png"), w, h, &image, exposure)
}

fn print_stats(opts: &PhotonOptions, s: &PhotonStats) {
    println!(
        "photon mapping: {} passes, {:.3} s, {:.3} s/pass; index {}; {} photons emitted per pass",
        s.passes,
        s.elapsed.as_secs_f64(),
        s.elapsed.as_secs_f64() / s.passes.max(1) as f64,
        opts.index,
        opts.photons
    );
    println!();
    print!("{}", s.profile.table());
    println!();
    println!(
        "{:<8} {:>14} {:>14} {:>12} {:>12}",
        "map", "stored/pass", "stored total", "radius min", "radius max"
    );
    for kind in MapKind::ALL {
        let k = kind as usize;
        println!(
            "{:<8} {:>14} {:>14} {:>12.5} {:>12.5}",
            kind.name(),
            s.stored[k] / s.passes.max(1) as u64,
            s.stored[k],
            s.radius_range[k].0,
            s.radius_range[k].1
        );
    }
    println!(
        "index memory: {:.2} MiB (largest pass, all maps); map builds {:.3} s wall in all",
        s.index_bytes as f64 / (1024.0 * 1024.0),
        s.build_wall.as_secs_f64()
    );
    println!();
    println!("last pass's maps:");
    println!(
        "{:<28} {:>10} {:>10} {:>10} {:>10} {:>12} {:>10} {:>10}",
        "map", "photons", "r min", "r mean", "r max", "index bytes", "build ms", "radii ms"
    );
    let mut maps = s.last_maps.clone();
    maps.sort_by_key(|m| std::cmp::Reverse(m.photons));
    for m in &maps {
        println!(
            "{:<28} {:>10} {:>10.5} {:>10.5} {:>10.5} {:>12} {:>10.2} {:>10.2}",
            m.name,
            m.photons,
            m.r_min,
            m.r_mean,
            m.r_max,
            m.index_bytes,
            m.build_time.as_secs_f64() * 1e3,
            m.radii_time.as_secs_f64() * 1e3
        );
    }
}

/// The reverse options from the command line.
fn reverse_options(args: &RenderArgs, scene: &Scene) -> ReverseOptions {
    let mut o = ReverseOptions::from_scene(scene);
    if let Some(n) = args.passes {
        o.passes = n;
    } else if args.time.is_some() {
        o.passes = u32::MAX;
    }
    if let Some(n) = args.photons {
        o.light_paths = n;
    }
    if let Some(n) = args.pass_spp {
        o.pass_spp = n;
    }
    o.time_limit = args.time.map(Duration::from_secs_f64);
    o.seed = args.seed;
    o.threads = args.threads;
    if let Some(k) = args.index {
        o.index = k;
        o.build = BuildOptions::tuned(k);
    }
    if let Some(k) = args.kernel {
        o.kernel = k;
    }
    if let Some(a) = args.alpha {
        o.alpha = a;
    }
    if let Some(r) = args.pixel_radius {
        o.pixel_radius = r;
    }
    o.parallel_build = !args.sequential_build;
    o.max_depth = scene.settings.max_depth;
    o.profile = args.stats;
    o
}

fn run_reverse(args: &RenderArgs, scene: &Scene, output: &Path, cancel: &AtomicBool) -> Result<()> {
    let opts = reverse_options(args, scene);
    opts.validate()?;
    if opts.passes == 0 {
        return Err(Error::Argument {
            arg: "--passes".into(),
            expected: "at least 1".into(),
            found: "0".into(),
        });
    }
    check_output(output, args.force)?;
    let mut progress = Progressive::new(args, output, "reverse", opts.passes);
    let mut on_pass = |r: &reverse::PassReport| -> Result<()> {
        let msg = format!("{} camera points", r.points);
        progress.pass(r.pass, r.elapsed, r.film, &msg)
    };
    let result = reverse::render(scene, &opts, &mut on_pass, cancel)?;
    let stats = &result.stats;
    progress.finish(&result.film, stats.passes, stats.spp, stats.elapsed)?;
    eprintln!(
        "{} passes in {:.2} s ({:.3} s/pass, {} light paths/pass, {} spp){}; wrote {} and {}",
        stats.passes,
        stats.elapsed.as_secs_f64(),
        stats.elapsed.as_secs_f64() / stats.passes as f64,
        opts.light_paths,
        stats.spp,
        if stats.cancelled { ", interrupted" } else { "" },
        output.display(),
        output.with_extension("png").display()
    );
    if stats.rejected > 0 {
        eprintln!(
            "warning: {} samples or deposits with a non-finite value were dropped",
            stats.rejected
        );
    }
    if args.stats {
        print_reverse_stats(&opts, stats);
    }
    Ok(())
}

fn print_reverse_stats(opts: &ReverseOptions, s: &ReverseStats) {
    println!(
        "reverse photon mapping: {} passes, {:.3} s, {:.3} s/pass; index {}; {} light paths per pass",
        s.passes,
        s.elapsed.as_secs_f64(),
        s.elapsed.as_secs_f64() / s.passes.max(1) as f64,
        opts.index,
        opts.light_paths
    );
    println!();
    print!("{}", s.profile.table());
    println!();
    println!(
        "{:<8} {:>14} {:>14} {:>12} {:>12}",
        "points", "stored/pass", "stored total", "radius min", "radius max"
    );
    for (k, name) in ["volume", "surface"].iter().enumerate() {
        println!(
            "{:<8} {:>14} {:>14} {:>12.5} {:>12.5}",
            name,
            s.points[k] / s.passes.max(1) as u64,
            s.points[k],
            s.radius_range[k].0,
            s.radius_range[k].1
        );
    }
    println!(
        "queries per pass: {} crossing, {} covering; deposits: {} per pass; index memory: {:.2} MiB (largest pass, all maps); map builds {:.3} s wall in all",
        s.queries[0] / s.passes.max(1) as u64,
        s.queries[1] / s.passes.max(1) as u64,
        s.deposits / s.passes.max(1) as u64,
        s.index_bytes as f64 / (1024.0 * 1024.0),
        s.build_wall.as_secs_f64()
    );
}
