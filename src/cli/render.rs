//! `hashbeam render`: render a scene file to EXR + PNG.
//!
//! Every flag is applied to the options once ([`photon_options`], [`reverse_options`],
//! [`path_options`] share [`apply_run`] and [`apply_photon_family`]), and which
//! integrators take a flag is one table ([`FLAGS`]).

use crate::cli::options::{
    PassArgs, RunArgs, SceneArgs, check_seconds, ctrl_c_cancel, flag_error, parse_exposure,
    parse_index, parse_integrator, parse_range,
};
use clap::Args;
use hashbeam::film::{
    ExrMetadata, Film, RangeSet, RenderRecord, Unit, read_checkpoint, write_checkpoint, write_png,
};
use hashbeam::index::{BuildOptions, IndexKind};
use hashbeam::integrator::Integrator;
use hashbeam::integrator::path::{self, PathOptions, PathPass};
use hashbeam::integrator::photon::{
    self, Balance, Kernel, MapKind, PhotonOptions, PhotonPass, PhotonRender, PhotonStats,
    RadiusMode, SingleScatter,
};
use hashbeam::integrator::progressive::{Cancel, PassDone, PassSink, ProgressiveOptions};
use hashbeam::integrator::reverse::{self, ReverseOptions, ReversePass, ReverseStats};
use hashbeam::scene::Scene;
use hashbeam::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Arguments of `hashbeam render`.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hashbeam render scenes/cornell_fog.json\n  hashbeam render scenes/cornell.json -o /tmp/c.exr --spp 16 --resolution 256x256\n  hashbeam render scenes/cornell.json --time 30 --threads 4\n  hashbeam render scenes/cornell_fog.json --integrator photon --passes 32 --stats\n  hashbeam render scenes/cornell_fog.json --integrator photon --time 60 --write-every 10 --index grid\n  hashbeam render scenes/cornell_fog.json --integrator reverse --passes 16 --pixel-radius 3 --stats\n  hashbeam render scenes/cornell_fog.json --passes 16 --pass-range 0..8 -o part0.exr\n\nCtrl-C stops within about a second: the pass under way is dropped and the image of the completed passes is written; a second Ctrl-C aborts."
)]
pub struct RenderArgs {
    /// The scene file (JSON, or Mitsuba 3 XML: see scenes/README.md).
    pub scene: PathBuf,
    /// How the scene is read (Mitsuba XML).
    #[command(flatten)]
    pub scene_args: SceneArgs,
    /// Output EXR (default: the scene's name with .exr, in the current directory); a PNG
    /// preview is written beside it.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// Replace an existing output (EXR or PNG) even when it is read-only.
    #[arg(long)]
    pub force: bool,
    /// Continue the render held by this checkpoint (an EXR hashbeam wrote: final,
    /// `--write-every`, on Ctrl-C or left by a killed job): its passes (samples) are
    /// skipped, the others of the schedule (or of `--pass-range`) rendered and added;
    /// refused, naming the difference, when the scene, a referenced file, a setting or
    /// the seed differ. The output defaults to this file.
    #[arg(long, value_name = "FILE.exr")]
    pub resume: Option<PathBuf>,
    /// path: samples per pixel (default: the scene's `render.spp`, else 64).
    #[arg(long, conflicts_with = "time")]
    pub spp: Option<u32>,
    /// path: render only samples A..B-1 (0-based) of the `--spp` schedule (merge the
    /// parts with `hashbeam merge`).
    #[arg(long, value_parser = parse_range, value_name = "A..B")]
    pub spp_range: Option<Range<u32>>,
    /// Render for this many seconds instead of a fixed sample (pass) count.
    #[arg(long, allow_negative_numbers = true)]
    pub time: Option<f64>,
    /// Threads, seed, resolution, light selection.
    #[command(flatten)]
    pub run: RunArgs,
    /// The integrator: `path` (unbiased volumetric path tracer), `photon`
    /// (progressive volumetric photon mapping; the options below marked "photon") or
    /// `reverse` (progressive photon mapping with reverse camera photon maps; the
    /// options marked "reverse")
    /// [default: the scene's `render.integrator`, else path].
    #[arg(long, value_parser = parse_integrator)]
    pub integrator: Option<Integrator>,
    /// Exposure of the PNG preview in stops (the EXR is not affected).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = parse_exposure)]
    pub exposure: f32,
    /// Largest number of scattering events on a path (default: the scene's
    /// `render.max_depth`, else 64).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Passes, photons and camera samples per pass.
    #[command(flatten)]
    pub pass: PassArgs,
    /// photon, reverse: render only passes A..B-1 (0-based) of the `--passes` schedule
    /// (merge the parts with `hashbeam merge`).
    #[arg(long, value_parser = parse_range, value_name = "A..B")]
    pub pass_range: Option<Range<u32>>,
    /// photon, reverse: write the image so far every this many seconds (atomically).
    #[arg(long, allow_negative_numbers = true)]
    pub write_every: Option<f64>,
    /// photon, reverse: the index of every photon map: brute, kdtree, grid, bvh,
    /// hashtree [default: kdtree for photon, hashtree for reverse, the fastest on the
    /// shipped scenes in each mode].
    #[arg(long, value_parser = parse_index)]
    pub index: Option<IndexKind>,
    /// photon, reverse: print the stage profile (the paper's Table 1 layout), photons
    /// stored per map, radius range and index memory.
    #[arg(long)]
    pub stats: bool,
    /// photon: write the last pass's photon maps as PLY spheres: FILE.ply becomes
    /// FILE-volume.ply, FILE-caustic.ply and FILE-global.ply (maps of one kind together,
    /// the largest first); reverse: the last pass's camera-point maps, FILE-volume.ply and
    /// FILE-surface.ply (`r g b` the camera weight, `dx dy dz` towards the camera).
    #[arg(long)]
    pub dump_photons: Option<PathBuf>,
    /// photon, reverse: density-estimation kernel, constant or biweight [default:
    /// biweight].
    #[arg(long)]
    pub kernel: Option<Kernel>,
    /// photon, reverse: progressive radius parameter alpha in (0, 1) [default: 0.6667].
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
    /// photon: no kernel renormalisation at boundaries (segment ends in media, edges of
    /// quad and box faces), whatever the scene's `render.boundary_correction` says: the
    /// estimate before the issue 15 correction, for comparisons.
    #[arg(long)]
    pub no_boundary_correction: bool,
    /// photon, reverse: build the maps of a pass one after the other instead of
    /// concurrently (largest first).
    #[arg(long)]
    pub sequential_build: bool,
    /// reverse: first-pass radius of the camera points in pixel footprints at their
    /// path length [default: 2].
    #[arg(long, allow_negative_numbers = true)]
    pub pixel_radius: Option<f32>,
}

const PATH: &[Integrator] = &[Integrator::Path];
const PHOTON: &[Integrator] = &[Integrator::Photon];
const REVERSE: &[Integrator] = &[Integrator::Reverse];
const PROGRESSIVE: &[Integrator] = &[Integrator::Photon, Integrator::Reverse];

/// The one table of the integrator-specific flags: (flag, integrators it belongs to,
/// whether it is given).
type Flag = (&'static str, &'static [Integrator], fn(&RenderArgs) -> bool);

/// Which integrators take which flag (every flag not listed applies to all).
const FLAGS: &[Flag] = &[
    ("--spp", PATH, |a| a.spp.is_some()),
    ("--spp-range", PATH, |a| a.spp_range.is_some()),
    ("--passes", PROGRESSIVE, |a| a.pass.passes.is_some()),
    ("--photons", PROGRESSIVE, |a| a.pass.photons.is_some()),
    ("--pass-spp", PROGRESSIVE, |a| a.pass.pass_spp.is_some()),
    ("--pass-range", PROGRESSIVE, |a| a.pass_range.is_some()),
    ("--write-every", PROGRESSIVE, |a| a.write_every.is_some()),
    ("--index", PROGRESSIVE, |a| a.index.is_some()),
    ("--stats", PROGRESSIVE, |a| a.stats),
    ("--dump-photons", PROGRESSIVE, |a| a.dump_photons.is_some()),
    ("--kernel", PROGRESSIVE, |a| a.kernel.is_some()),
    ("--alpha", PROGRESSIVE, |a| a.alpha.is_some()),
    ("--k", PHOTON, |a| a.k.is_some()),
    ("--r-max", PHOTON, |a| a.r_max.is_some()),
    ("--radius", PHOTON, |a| a.radius.is_some()),
    ("--single-scatter", PHOTON, |a| a.single_scatter.is_some()),
    ("--final-gather", PHOTON, |a| a.final_gather),
    ("--no-final-gather", PHOTON, |a| a.no_final_gather),
    ("--no-boundary-correction", PHOTON, |a| {
        a.no_boundary_correction
    }),
    ("--sequential-build", PROGRESSIVE, |a| a.sequential_build),
    ("--pixel-radius", REVERSE, |a| a.pixel_radius.is_some()),
];

/// The first flag given that `method` does not take, as an error.
fn check_flags(args: &RenderArgs, method: Integrator, chosen_by: &str) -> Result<()> {
    for (name, takes, given) in FLAGS {
        if given(args) && !takes.contains(&method) {
            let names: Vec<&str> = takes.iter().map(|i| i.name()).collect();
            return Err(Error::Argument {
                arg: (*name).into(),
                expected: format!("this option only with --integrator {}", names.join(" or ")),
                found: chosen_by.into(),
            });
        }
    }
    Ok(())
}

/// Runs `hashbeam render`.
pub fn run(args: RenderArgs) -> Result<()> {
    check_seconds("--time", args.time)?;
    check_seconds("--write-every", args.write_every)?;
    args.run.check()?;
    let output = args
        .output
        .clone()
        .or(args.resume.clone())
        .unwrap_or_else(|| {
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
    let mut scene = args.scene_args.load(&args.scene)?;
    let method = args.integrator.unwrap_or(scene.settings.integrator);
    let chosen_by = if args.integrator.is_none() {
        format!("the scene's render.integrator `{method}` (choose with --integrator)")
    } else {
        format!("--integrator {method}")
    };
    check_flags(&args, method, &chosen_by)?;
    args.run.apply(&mut scene);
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
    // Ctrl-C: drop the pass under way and write; a second one aborts
    let cancel =
        ctrl_c_cancel("interrupted: dropping the pass under way, writing the completed passes");
    match method {
        Integrator::Photon => run_photon(&args, &scene, &output, cancel),
        Integrator::Reverse => run_reverse(&args, &scene, &output, cancel),
        Integrator::Path => run_path(&args, &scene, &output, cancel),
    }
    .map_err(|e| flag_error(e, method))
}

/// The options every integrator shares, from the command line: the schedule (`units`,
/// its range), time limit, partial writes, seed, threads, profile, cancel.
fn apply_run(args: &RenderArgs, o: &mut ProgressiveOptions, units: Option<u32>, cancel: Cancel) {
    if let Some(n) = units {
        o.passes = n;
    } else if args.time.is_some() {
        o.passes = u32::MAX;
    }
    o.range = args.pass_range.clone().or(args.spp_range.clone());
    o.time_limit = args.time.map(Duration::from_secs_f64);
    o.write_every = args.write_every.map(Duration::from_secs_f64);
    o.seed = args.run.seed;
    o.threads = args.run.threads;
    o.profile = args.stats;
    o.cancel = cancel;
}

/// The settings the photon integrators share (the per-pass counts are
/// [`PassArgs::resolve_photon`]'s and [`PassArgs::resolve_reverse`]'s).
#[allow(clippy::too_many_arguments)]
fn apply_photon_family(
    args: &RenderArgs,
    scene: &Scene,
    index: &mut IndexKind,
    build: &mut BuildOptions,
    kernel: &mut Kernel,
    alpha: &mut f32,
    parallel_build: &mut bool,
    max_depth: &mut u32,
) {
    if let Some(k) = args.index {
        *index = k;
        *build = BuildOptions::tuned(k);
    }
    if let Some(k) = args.kernel {
        *kernel = k;
    }
    if let Some(a) = args.alpha {
        *alpha = a;
    }
    *parallel_build = !args.sequential_build;
    *max_depth = scene.settings.max_depth;
}

/// The photon options: the command line's, else the scene's `render` block's, else the
/// integrator's defaults; `photons` and `pass_spp` that none of them fixes are chosen
/// by the balance, last (returned when it chose).
fn photon_options(
    args: &RenderArgs,
    scene: &Scene,
    cancel: Cancel,
) -> Result<(PhotonOptions, Option<Balance>)> {
    let mut o = PhotonOptions::from_scene(scene);
    apply_run(args, &mut o.run, args.pass.passes, cancel);
    apply_photon_family(
        args,
        scene,
        &mut o.index,
        &mut o.build,
        &mut o.kernel,
        &mut o.alpha,
        &mut o.parallel_build,
        &mut o.max_depth,
    );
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
    if args.no_boundary_correction {
        o.boundary_correction = false;
    }
    let balance = args.pass.resolve_photon(scene, &mut o)?;
    Ok((o, balance))
}

/// The reverse options from the command line.
fn reverse_options(args: &RenderArgs, scene: &Scene, cancel: Cancel) -> Result<ReverseOptions> {
    let mut o = ReverseOptions::from_scene(scene);
    apply_run(args, &mut o.run, args.pass.passes, cancel);
    args.pass
        .resolve_reverse(&mut o.light_paths, &mut o.pass_spp)?;
    apply_photon_family(
        args,
        scene,
        &mut o.index,
        &mut o.build,
        &mut o.kernel,
        &mut o.alpha,
        &mut o.parallel_build,
        &mut o.max_depth,
    );
    if let Some(r) = args.pixel_radius {
        o.pixel_radius = r;
    }
    Ok(o)
}

/// The path tracer's options from the command line.
fn path_options(args: &RenderArgs, scene: &Scene, cancel: Cancel) -> PathOptions {
    let mut o = PathOptions::new(scene, scene.settings.spp);
    apply_run(args, &mut o.run, args.spp, cancel);
    o
}

/// The progress bar: fixed-width fields, the message filling the rest of the terminal
/// line (truncated), so the bar never changes width nor wraps.
const BAR_TEMPLATE: &str =
    "{spinner} [{elapsed_precise}] {bar:20} {prefix:<16!} ETA {eta:>3} {wide_msg}";

/// The progress bar ("pass N of M", ETA, constant width), partial writes
/// (`--write-every`) and final write of every integrator.
struct Progress<'a> {
    bar: ProgressBar,
    output: &'a Path,
    /// What every EXR written records (its `held` is set at each write).
    record: RenderRecord,
    exposure: f32,
    timed: bool,
    /// What a unit is called on the bar ("pass", "sample").
    unit: &'static str,
    command_line: String,
    scene: String,
    integrator: Integrator,
    seed: u64,
}

impl<'a> Progress<'a> {
    fn new(
        args: &RenderArgs,
        output: &'a Path,
        integrator: Integrator,
        run: &ProgressiveOptions,
        record: RenderRecord,
    ) -> Self {
        let units = run.units();
        let bar = match args.time {
            Some(t) => ProgressBar::new((t * 1000.0) as u64),
            None => ProgressBar::new(units.len() as u64),
        };
        bar.set_style(
            ProgressStyle::with_template(BAR_TEMPLATE)
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let unit = if integrator == Integrator::Path {
            "sample"
        } else {
            "pass"
        };
        let p = Self {
            bar,
            output,
            record,
            exposure: args.exposure,
            timed: args.time.is_some(),
            unit,
            command_line: std::env::args().collect::<Vec<_>>().join(" "),
            scene: args.scene.display().to_string(),
            integrator,
            seed: args.run.seed,
        };
        p.bar.set_prefix(p.counter(0, run.passes));
        p
    }

    /// "pass N of M" (or "pass N" for a render bounded by time only).
    fn counter(&self, n: u64, total: u32) -> String {
        if total == u32::MAX {
            format!("{} {n}", self.unit)
        } else {
            format!("{} {n} of {total}", self.unit)
        }
    }

    fn meta(&self, spp: u64, elapsed: Duration) -> ExrMetadata {
        ExrMetadata {
            command_line: self.command_line.clone(),
            scene: self.scene.clone(),
            integrator: self.integrator.name().into(),
            spp,
            seed: self.seed,
            render_time_s: elapsed.as_secs_f64(),
        }
    }

    /// After each pass: the bar.
    fn update<R>(&mut self, d: &PassDone<R>, what: &str) {
        let held: u64 = d.held.iter().map(|r| r.len() as u64).sum();
        if self.timed {
            self.bar.set_position(d.elapsed.as_millis() as u64);
        }
        self.bar.set_prefix(self.counter(held, d.total));
        self.bar.set_message(format!(
            "{what}, {:.2} s/pass",
            d.elapsed.as_secs_f64() / d.pass.max(1) as f64
        ));
    }

    /// The image so far (a partial write): a checkpoint holding `held`.
    fn write_partial(&mut self, film: &Film, held: &[Range<u32>], elapsed: Duration) -> Result<()> {
        self.record.held = held.iter().cloned().collect();
        let meta = self.meta(film.samples(), elapsed);
        write_checkpoint(self.output, film, &self.record, &meta)
    }

    /// The final EXR (a checkpoint holding `held`) and PNG; an error when the film holds
    /// nothing.
    fn finish(
        &mut self,
        film: &Film,
        held: &[Range<u32>],
        elapsed: Duration,
        flag: &str,
    ) -> Result<()> {
        self.bar.finish_and_clear();
        if film.samples() == 0 {
            return Err(Error::Argument {
                arg: if self.timed {
                    "--time".into()
                } else {
                    flag.into()
                },
                expected: format!("time for at least one {}", self.unit),
                found: "the render was stopped before the first pass ended".into(),
            });
        }
        self.write_partial(film, held, elapsed)?;
        let (w, h) = (film.width(), film.height());
        write_png(
            &self.output.with_extension("png"),
            w,
            h,
            &film.image(),
            self.exposure,
        )
    }
}

/// The sink of every integrator's render: the bar and the partial writes.
struct Sink<'p, 'a> {
    progress: &'p mut Progress<'a>,
}

impl Sink<'_, '_> {
    fn pass<R>(&mut self, d: &PassDone<R>, units: u64, what: &str) {
        if !self.progress.timed {
            self.progress.bar.inc(units);
        }
        self.progress.update(d, what);
    }
}

impl PassSink<PhotonPass> for Sink<'_, '_> {
    fn pass(&mut self, d: &PassDone<PhotonPass>) -> Result<()> {
        Sink::pass(self, d, 1, &format!("{} photons stored", d.report.stored));
        Ok(())
    }
    fn write(&mut self, film: &Film, held: &[Range<u32>], elapsed: Duration) -> Result<()> {
        self.progress.write_partial(film, held, elapsed)
    }
}

impl PassSink<ReversePass> for Sink<'_, '_> {
    fn pass(&mut self, d: &PassDone<ReversePass>) -> Result<()> {
        Sink::pass(self, d, 1, &format!("{} camera points", d.report.points));
        Ok(())
    }
    fn write(&mut self, film: &Film, held: &[Range<u32>], elapsed: Duration) -> Result<()> {
        self.progress.write_partial(film, held, elapsed)
    }
}

impl PassSink<PathPass> for Sink<'_, '_> {
    fn pass(&mut self, d: &PassDone<PathPass>) -> Result<()> {
        let n = d.report.samples.len() as u64;
        Sink::pass(self, d, n, &format!("{} spp", d.film.samples()));
        Ok(())
    }
    fn write(&mut self, film: &Film, held: &[Range<u32>], elapsed: Duration) -> Result<()> {
        self.progress.write_partial(film, held, elapsed)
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

/// The record every EXR of this render carries, and the film to continue from with
/// `--resume` (checked against it).
type Start = Option<(Film, Vec<Range<u32>>)>;

fn record_and_start(
    args: &RenderArgs,
    integrator: Integrator,
    run: &ProgressiveOptions,
    settings: Vec<(String, String)>,
) -> Result<(RenderRecord, Start)> {
    let record = RenderRecord {
        digest: hashbeam::scene::scene_digest_with(&args.scene, &args.scene_args.options())?,
        integrator: integrator.name().into(),
        settings,
        seed: run.seed,
        unit: if integrator == Integrator::Path {
            Unit::Samples
        } else {
            Unit::Passes
        },
        total: (run.passes != u32::MAX).then_some(run.passes),
        held: RangeSet::new(),
    };
    let Some(part) = &args.resume else {
        return Ok((record, None));
    };
    let (film, held) = read_checkpoint(part)?;
    record.check_same_render(&held, &part.display().to_string())?;
    eprintln!(
        "resuming {}: it holds {} {} ({})",
        part.display(),
        held.held.len(),
        held.unit,
        held.held
    );
    let ranges = held.held.ranges().to_vec();
    Ok((record, Some((film, ranges))))
}

/// Memory, threads and pass size, before anything large is allocated
/// ([`hashbeam::resources`]).
fn check_resources(
    scene: &Scene,
    photons_per_pass: u64,
    pass_spp: u32,
    stores_camera_points: bool,
    threads: Option<usize>,
) -> Result<()> {
    hashbeam::resources::check(&hashbeam::resources::Request {
        width: scene.camera.width,
        height: scene.camera.height,
        photons_per_pass,
        pass_spp: pass_spp as u64,
        stores_camera_points,
        threads,
    })
}

/// What the shared end of a render needs of an integrator's result.
trait Outcome {
    /// The image.
    fn film(&self) -> &Film;
    /// Passes (or samples) it holds, `elapsed`, `cancelled`, dropped samples.
    fn held(&self) -> (&[Range<u32>], Duration, bool, u64);
}

impl Outcome for (Film, path::PathStats) {
    fn film(&self) -> &Film {
        &self.0
    }
    fn held(&self) -> (&[Range<u32>], Duration, bool, u64) {
        let s = &self.1;
        (&s.held, s.elapsed, s.cancelled, s.rejected)
    }
}

impl Outcome for PhotonRender {
    fn film(&self) -> &Film {
        &self.film
    }
    fn held(&self) -> (&[Range<u32>], Duration, bool, u64) {
        let s = &self.stats;
        (&s.held, s.elapsed, s.cancelled, s.rejected)
    }
}

impl Outcome for reverse::ReverseRender {
    fn film(&self) -> &Film {
        &self.film
    }
    fn held(&self) -> (&[Range<u32>], Duration, bool, u64) {
        let s = &self.stats;
        (&s.held, s.elapsed, s.cancelled, s.rejected)
    }
}

/// One integrator's render as the command line runs it.
struct Job<'a> {
    args: &'a RenderArgs,
    scene: &'a Scene,
    output: &'a Path,
    which: Integrator,
    /// Photons (light paths) per pass, camera samples per pass, camera points stored:
    /// the resource check's request.
    load: (u64, u32, bool),
    /// The flag that sets the schedule (`--spp`, `--passes`).
    units_flag: &'static str,
    /// What a dropped non-finite value is, for the warning.
    rejected: &'static str,
}

impl Job<'_> {
    /// The flow every integrator shares around its own render call, in order: the
    /// resource and output checks before any work, the record and the resume start, the
    /// progress bar and its sink, the render, the final EXR and PNG, then the summary
    /// line (`summary(result)` and where it wrote) and the dropped-value warning.
    fn run<T: Outcome>(
        &self,
        run: &ProgressiveOptions,
        settings: Vec<(String, String)>,
        render: impl FnOnce(Option<(Film, Vec<Range<u32>>)>, &mut Sink) -> Result<T>,
        summary: impl FnOnce(&T) -> String,
    ) -> Result<T> {
        let (photons, pass_spp, points) = self.load;
        check_resources(self.scene, photons, pass_spp, points, run.threads)?;
        check_output(self.output, self.args.force)?;
        let mut settings = settings;
        settings.extend(self.args.scene_args.settings());
        settings.extend(self.args.run.settings());
        let (record, start) = record_and_start(self.args, self.which, run, settings)?;
        let mut progress = Progress::new(self.args, self.output, self.which, run, record);
        let result = render(
            start,
            &mut Sink {
                progress: &mut progress,
            },
        )?;
        let (held, elapsed, cancelled, rejected) = result.held();
        progress.finish(result.film(), held, elapsed, self.units_flag)?;
        eprintln!(
            "{}{}; wrote {} and {}",
            summary(&result),
            if cancelled { ", interrupted" } else { "" },
            self.output.display(),
            self.output.with_extension("png").display()
        );
        if rejected > 0 {
            eprintln!(
                "warning: {rejected} {} with a non-finite value were dropped",
                self.rejected
            );
        }
        Ok(result)
    }
}

fn run_path(args: &RenderArgs, scene: &Scene, output: &Path, cancel: Cancel) -> Result<()> {
    let opts = path_options(args, scene, cancel);
    opts.run.validate()?;
    let job = Job {
        args,
        scene,
        output,
        which: Integrator::Path,
        load: (0, 1, false),
        units_flag: "--spp",
        rejected: "samples",
    };
    job.run(
        &opts.run,
        opts.settings(scene),
        |start, sink| path::render_resumed(scene, &opts, start, sink),
        |(film, stats)| {
            let pixels = film.width() as u64 * film.height() as u64;
            let rate = (stats.spp * pixels) as f64 / stats.elapsed.as_secs_f64().max(1e-9);
            format!(
                "{} spp in {:.2} s ({:.2} M samples/s, {} passes)",
                stats.spp,
                stats.elapsed.as_secs_f64(),
                rate / 1e6,
                stats.passes
            )
        },
    )?;
    Ok(())
}

/// `N passes in T s (t s/pass, P WHAT/pass, S spp)`.
fn passes_summary(passes: u32, elapsed: Duration, per_pass: u64, what: &str, spp: u64) -> String {
    format!(
        "{passes} passes in {:.2} s ({:.3} s/pass, {per_pass} {what}/pass, {spp} spp)",
        elapsed.as_secs_f64(),
        elapsed.as_secs_f64() / passes.max(1) as f64,
    )
}

fn run_photon(args: &RenderArgs, scene: &Scene, output: &Path, cancel: Cancel) -> Result<()> {
    let (opts, balance) = photon_options(args, scene, cancel)?;
    opts.validate()?;
    if let Some(b) = &balance {
        eprintln!("{}", balance_line(b));
    }
    let job = Job {
        args,
        scene,
        output,
        which: Integrator::Photon,
        load: (opts.photons, opts.pass_spp, false),
        units_flag: "--passes",
        rejected: "samples",
    };
    let result = job.run(
        &opts.run,
        opts.settings(scene),
        |start, sink| photon::render_resumed(scene, &opts, start, sink),
        |r| {
            let s = &r.stats;
            passes_summary(s.passes, s.elapsed, opts.photons, "photons", s.spp)
        },
    )?;
    if let (Some(base), Some(maps)) = (&args.dump_photons, &result.maps) {
        let entries: Vec<_> = maps
            .maps
            .iter()
            .map(|m| (m.key.kind.name(), m.len(), maps.name(scene, m.key), m))
            .collect();
        let kinds = MapKind::ALL.map(|k| k.name());
        dump_maps(
            base,
            &kinds,
            "photons",
            &entries,
            photon::map::write_ply_maps,
        )?;
    }
    if args.stats {
        print_stats(&opts, &result.stats);
        if let Some(b) = &balance {
            print_balance(b);
        }
    }
    Ok(())
}

fn run_reverse(args: &RenderArgs, scene: &Scene, output: &Path, cancel: Cancel) -> Result<()> {
    let opts = reverse_options(args, scene, cancel)?;
    opts.validate()?;
    let job = Job {
        args,
        scene,
        output,
        which: Integrator::Reverse,
        load: (opts.light_paths, opts.pass_spp, true),
        units_flag: "--passes",
        rejected: "samples or deposits",
    };
    let result = job.run(
        &opts.run,
        opts.settings(scene),
        |start, sink| reverse::render_resumed(scene, &opts, start, sink),
        |r| {
            let s = &r.stats;
            passes_summary(s.passes, s.elapsed, opts.light_paths, "light paths", s.spp)
        },
    )?;
    if let (Some(base), Some(maps)) = (&args.dump_photons, &result.maps) {
        let entries: Vec<_> = maps
            .maps
            .iter()
            .map(|m| (m.key.kind_name(), m.len(), maps.name(scene, m.key), m))
            .collect();
        dump_maps(
            base,
            &["volume", "surface"],
            "points",
            &entries,
            reverse::write_ply_point_maps,
        )?;
    }
    if args.stats {
        print_reverse_stats(&opts, &result.stats);
    }
    Ok(())
}

/// `--dump-photons`: the maps of each kind (`entries`: kind, size, name, map) to
/// `FILE-kind.ply` by `write`, the largest first (its spheres are the file's first ones:
/// one map alone is what a renderer's index holds, and scripts/photon_maps.sh cuts it
/// out), with one line on stderr per file; a kind without maps writes no file.
fn dump_maps<M>(
    base: &Path,
    kinds: &[&str],
    what: &str,
    entries: &[(&str, usize, String, &M)],
    write: impl Fn(&Path, &[&M]) -> Result<()>,
) -> Result<()> {
    for &kind in kinds {
        let mut of_kind: Vec<_> = entries.iter().filter(|e| e.0 == kind).collect();
        of_kind.sort_by_key(|e| std::cmp::Reverse(e.1));
        let Some(largest) = of_kind.first() else {
            continue;
        };
        let path = dump_path(base, kind);
        let n: usize = of_kind.iter().map(|e| e.1).sum();
        let maps: Vec<&M> = of_kind.iter().map(|e| e.3).collect();
        write(&path, &maps)?;
        eprintln!(
            "wrote {} ({n} {what} in {} map{}; the first {} are the largest map, {})",
            path.display(),
            of_kind.len(),
            if of_kind.len() == 1 { "" } else { "s" },
            largest.1,
            largest.2
        );
    }
    Ok(())
}

/// The balance's choice in one line (printed before a render that uses it).
fn balance_line(b: &Balance) -> String {
    format!(
        "balance: {} photons x {} spp per pass (modelled work per pass: photons {:.0} ms, \
         camera {:.0} ms; README \"Photon and camera balance\")",
        b.photons,
        b.pass_spp,
        b.photon_work() / 1e6,
        b.camera_work() / 1e6
    )
}

/// `--stats`: what the balance's pilot counted and the modelled costs.
fn print_balance(b: &Balance) {
    let c = &b.counts;
    let per = |n: u64, d: u64| n as f64 / d.max(1) as f64;
    println!();
    println!(
        "balance pilot: {} photons: {:.3} rays, {:.3} stored per photon; {} camera \
         samples: {:.3} rays, {:.3} queries per sample",
        c.photons,
        per(c.photon_rays, c.photons),
        per(c.stored, c.photons),
        c.samples,
        per(c.sample_rays, c.samples),
        per(c.queries, c.samples)
    );
    println!(
        "balance model: {:.0} ns per photon, {:.0} ns per camera sample, {} pixels; \
         {} photons x {} spp per pass",
        b.photon_cost, b.sample_cost, b.pixels, b.photons, b.pass_spp
    );
}

/// `--dump-photons FILE.ply`: the file for maps of `kind` (`FILE-volume.ply`, ...).
fn dump_path(base: &Path, kind: &str) -> PathBuf {
    let stem = base
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "photons".into());
    base.with_file_name(format!("{stem}-{kind}.ply"))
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
