//! The one progressive engine: the pass loop, the camera tile loop and the camera-path
//! step shared by every integrator (`path`, `photon`, `reverse`).
//!
//! # The schedule
//!
//! A render is a schedule of `N` **units** ([`ProgressiveOptions::passes`]): the passes
//! of the photon integrators (photon tracing, maps, camera pass) or the pixel samples of
//! the path tracer. Unit `i` (0-based) is a pure function of the scene, the settings,
//! the seed and `i`: pass `i` draws its photons from `(seed, stream::PHOTON, i + 1, ..)`,
//! its progressive radius factor is the one of pass `i + 1`, and camera sample `s` of
//! pixel `p` is keyed by `(seed, stream::CAMERA, p, s)`. So any subset of the units can
//! be rendered apart and the sums added ([`ProgressiveOptions::range`], `--pass-range`,
//! `--spp-range`, resume, `hashbeam merge`).
//!
//! # The loop ([`run_passes`])
//!
//! [`run_passes`] walks the units still to do in increasing order, in passes (one unit
//! per pass for the photon integrators; as many samples as last about
//! [`PASS_SECONDS`] for the path tracer, [`PassSize::Timed`]), and owns what every
//! integrator used to do for itself:
//! * **cancel** ([`Cancel`]): checked before every pass and, through [`Cancel::is_set`],
//!   inside a pass (every camera tile row, every chunk of photons or light paths, every
//!   neighbour query of the photon maps' radius step), so
//!   Ctrl-C ends a render within about a second; an interrupted pass is dropped whole
//!   (it leaves the film untouched), so the film holds exactly the completed units;
//! * the **time budget** ([`ProgressiveOptions::time_limit`]): no pass starts after it;
//! * the **per-pass callback** and the **partial writes**: after every pass the
//!   [`PassSink`] hears of it ([`PassSink::pass`]), and every
//!   [`ProgressiveOptions::write_every`] it is asked to write the film
//!   ([`PassSink::write`]);
//! * the **stage profile**: a [`Probe`] handed to every pass, returned in the stats.
//!
//! # Determinism
//!
//! The camera tile loop ([`camera_tiles`]) adds sample `s = first, first + 1, ...` of
//! every pixel to a copy of the pixel's sum, in sample order, whatever thread renders
//! the tile; so the film is the same, bit for bit, for any thread count and any
//! grouping of units into passes.

use crate::error::{Error, Result};
use crate::film::{Film, Tile, accumulate};
use crate::geometry::SurfaceHit;
use crate::material::{BsdfSample, Material, TransportMode};
use crate::math::Ray;
use crate::profile::Probe;
use crate::sampling::{Rng, pixel_point, stream};
use crate::scene::{MAX_NULL_CROSSINGS, Scene};
use crate::spectrum::Rgb;
use rayon::prelude::*;
use std::fmt;
use std::ops::Range;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Tile edge in pixels of every camera pass (defined here only).
pub const TILE_SIZE: u32 = 16;

/// Target duration of a path-tracer pass (seconds): passes of [`PassSize::Timed`] are
/// sized from the measured time per sample to last about this long.
pub const PASS_SECONDS: f64 = 1.0;

/// Largest number of samples in one timed pass.
pub const MAX_PASS_SAMPLES: u32 = 1 << 16;

/// A cancel flag shared between the caller (a Ctrl-C handler) and a render.
#[derive(Clone, Debug, Default)]
pub struct Cancel(Arc<AtomicBool>);

impl Cancel {
    /// A flag that is not set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the flag; returns whether it was set before.
    pub fn set(&self) -> bool {
        self.0.swap(true, Ordering::SeqCst)
    }

    /// The flag itself, for the lower layers that check it (the k-NN radius step of the
    /// photon-map builds, [`crate::index::density_radii_until`]).
    pub fn flag(&self) -> &AtomicBool {
        &self.0
    }

    /// Whether the flag is set (cheap: one relaxed load; checked inside passes).
    #[inline]
    pub fn is_set(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

/// The options every progressive render shares (embedded in the photon and reverse
/// options, and in the path tracer's [`crate::integrator::path::PathOptions`]).
#[derive(Clone, Debug)]
pub struct ProgressiveOptions {
    /// Units of the schedule, `N`: passes (photon, reverse) or samples per pixel (path);
    /// `u32::MAX` for a render bounded by its time only.
    pub passes: u32,
    /// The units to render (0-based, half-open), within `0..passes`; `None`: all.
    pub range: Option<Range<u32>>,
    /// Stop starting passes after this long.
    pub time_limit: Option<Duration>,
    /// Ask the sink to write the film every this long ([`PassSink::write`]).
    pub write_every: Option<Duration>,
    /// Seed of all random numbers.
    pub seed: u64,
    /// Worker threads (`None`: one per core).
    pub threads: Option<usize>,
    /// Measure the stage profile.
    pub profile: bool,
    /// The cancel flag (Ctrl-C).
    pub cancel: Cancel,
    /// Camera samples in packets (default on): the photon integrator's camera pass
    /// hands [`crate::index::PACKET`] samples at a time to its estimator ([`camera_tiles_batched`]),
    /// which answers their primary medium segments with one packet query
    /// ([`crate::integrator::photon::Estimator::li_batch`]); off, every sample alone.
    /// The image is the same either way with the kd-tree (bit for bit), up to `f32`
    /// rounding of the beam sums with the hashtree. The path tracer and the reverse
    /// integrator have no camera beam queries and ignore it.
    pub packets: bool,
}

impl ProgressiveOptions {
    /// `passes` units, seed 0, no time limit, no range.
    pub fn new(passes: u32) -> Self {
        Self {
            passes,
            range: None,
            time_limit: None,
            write_every: None,
            seed: 0,
            threads: None,
            profile: false,
            cancel: Cancel::new(),
            packets: true,
        }
    }

    /// Checks the options.
    ///
    /// # Errors
    /// [`Error::Setting`] naming the field (`run.passes`, `run.time_limit`,
    /// `run.write_every`, `run.range`).
    pub fn validate(&self) -> Result<()> {
        if self.passes == 0 {
            return Err(Error::Setting {
                field: "run.passes".into(),
                expected: "at least 1".into(),
                found: "0".into(),
            });
        }
        if let Some(t) = self.time_limit
            && t.is_zero()
        {
            return Err(Error::Setting {
                field: "run.time_limit".into(),
                expected: "a positive number of seconds".into(),
                found: "0".into(),
            });
        }
        if let Some(t) = self.write_every
            && t.is_zero()
        {
            return Err(Error::Setting {
                field: "run.write_every".into(),
                expected: "a positive number of seconds".into(),
                found: "0".into(),
            });
        }
        if let Some(r) = &self.range
            && (r.start >= r.end || r.end > self.passes)
        {
            return Err(Error::Setting {
                field: "run.range".into(),
                expected: format!(
                    "a range A..B with A < B <= {} (the schedule's length)",
                    self.passes
                ),
                found: format!("{}..{}", r.start, r.end),
            });
        }
        Ok(())
    }

    /// The units to render: [`ProgressiveOptions::range`] or all.
    pub fn units(&self) -> Range<u32> {
        self.range.clone().unwrap_or(0..self.passes)
    }
}

/// How many units a pass holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PassSize {
    /// One unit per pass (photon, reverse).
    One,
    /// The first pass one unit, later ones sized to last about [`PASS_SECONDS`] (the
    /// path tracer's samples).
    Timed,
}

/// What a pass of [`run_passes`] gets.
pub struct PassInput<'a> {
    /// The units of this pass (0-based).
    pub units: Range<u32>,
    /// The stage profile to add to.
    pub probe: &'a mut Probe,
}

/// After each completed pass: what the engine tells the sink.
pub struct PassDone<'a, R> {
    /// Passes completed so far in this run (1 after the first).
    pub pass: u32,
    /// Units held by the film (resumed ones included), sorted, disjoint ranges.
    pub held: &'a [Range<u32>],
    /// Units of the schedule.
    pub total: u32,
    /// Time since the run started.
    pub elapsed: Duration,
    /// The film after this pass.
    pub film: &'a Film,
    /// What the integrator reports of the pass.
    pub report: &'a R,
}

/// Receives the passes of [`run_passes`]: progress and partial images.
pub trait PassSink<R> {
    /// After every completed pass; an error stops the render.
    fn pass(&mut self, _done: &PassDone<R>) -> Result<()> {
        Ok(())
    }
    /// Every [`ProgressiveOptions::write_every`]: write the film (holding `held`).
    fn write(&mut self, _film: &Film, _held: &[Range<u32>], _elapsed: Duration) -> Result<()> {
        Ok(())
    }
}

/// A sink that ignores everything.
pub struct NoSink;
impl<R> PassSink<R> for NoSink {}

/// Any `FnMut(&PassDone<R>) -> Result<()>` is a sink that does not write.
impl<R, F: FnMut(&PassDone<R>) -> Result<()>> PassSink<R> for F {
    fn pass(&mut self, done: &PassDone<R>) -> Result<()> {
        self(done)
    }
}

/// What [`run_passes`] did.
#[derive(Clone, Debug, Default)]
pub struct RunStats {
    /// Passes completed in this run.
    pub passes: u32,
    /// Units held by the film at the end (resumed ones included).
    pub held: Vec<Range<u32>>,
    /// Wall-clock time.
    pub elapsed: Duration,
    /// True when the cancel flag stopped the render early.
    pub cancelled: bool,
    /// The stage probe of all passes.
    pub probe: Probe,
}

/// Adds `r` to the sorted, disjoint ranges `set`, joining neighbours.
pub fn insert_range(set: &mut Vec<Range<u32>>, r: Range<u32>) {
    if r.is_empty() {
        return;
    }
    set.push(r);
    set.sort_by_key(|r| r.start);
    let mut out: Vec<Range<u32>> = Vec::with_capacity(set.len());
    for r in set.drain(..) {
        match out.last_mut() {
            Some(l) if r.start <= l.end => l.end = l.end.max(r.end),
            _ => out.push(r),
        }
    }
    *set = out;
}

/// The parts of `want` not in the sorted, disjoint ranges `held`.
pub fn missing(want: Range<u32>, held: &[Range<u32>]) -> Vec<Range<u32>> {
    let mut out = Vec::new();
    let mut at = want.start;
    for h in held {
        if h.end <= at {
            continue;
        }
        if h.start >= want.end {
            break;
        }
        if h.start > at {
            out.push(at..h.start.min(want.end));
        }
        at = at.max(h.end);
        if at >= want.end {
            break;
        }
    }
    if at < want.end {
        out.push(at..want.end);
    }
    out
}

/// Runs the passes of a progressive render on the calling thread's rayon pool.
///
/// `film` may already hold units (`held`, from a resumed checkpoint); the units of
/// [`ProgressiveOptions::units`] not in `held` are rendered, in increasing order, in
/// passes of `size`. `pass` renders one pass: it returns `Ok(None)` when the cancel flag
/// interrupted it, in which case it must have left `film` untouched; otherwise it has
/// added its units to `film` (sums and weight) and returns its report.
///
/// # Errors
/// The error of `pass` or of the sink.
pub fn run_passes<R>(
    opts: &ProgressiveOptions,
    size: PassSize,
    film: &mut Film,
    held: Vec<Range<u32>>,
    sink: &mut dyn PassSink<R>,
    pass: &mut dyn FnMut(&mut Film, PassInput) -> Result<Option<R>>,
) -> Result<RunStats> {
    let start = Instant::now();
    let mut stats = RunStats {
        held,
        probe: Probe::new(opts.profile),
        ..RunStats::default()
    };
    let todo = missing(opts.units(), &stats.held);
    let mut last_write = Duration::ZERO;
    let mut n = 1u32; // units in the next timed pass
    'ranges: for r in todo {
        let mut next = r.start;
        while next < r.end {
            if opts.cancel.is_set() {
                stats.cancelled = true;
                break 'ranges;
            }
            if let Some(limit) = opts.time_limit
                && start.elapsed() >= limit
            {
                break 'ranges;
            }
            let count = match size {
                PassSize::One => 1,
                PassSize::Timed => n.min(r.end - next),
            };
            let units = next..next + count;
            let t0 = Instant::now();
            let input = PassInput {
                units: units.clone(),
                probe: &mut stats.probe,
            };
            let Some(report) = pass(film, input)? else {
                stats.cancelled = true;
                break 'ranges;
            };
            next += count;
            stats.passes += 1;
            insert_range(&mut stats.held, units);
            let elapsed = start.elapsed();
            sink.pass(&PassDone {
                pass: stats.passes,
                held: &stats.held,
                total: opts.passes,
                elapsed,
                film,
                report: &report,
            })?;
            if let Some(every) = opts.write_every
                && elapsed - last_write >= every
            {
                sink.write(film, &stats.held, elapsed)?;
                last_write = elapsed;
            }
            if size == PassSize::Timed {
                // size the next pass from this one's time per unit
                let per_unit = t0.elapsed().as_secs_f64() / count as f64;
                let mut target = PASS_SECONDS;
                if let Some(limit) = opts.time_limit {
                    target =
                        target.min((limit.as_secs_f64() - start.elapsed().as_secs_f64()).max(0.0));
                }
                n = if per_unit > 0.0 {
                    ((target / per_unit) as u32).clamp(1, MAX_PASS_SAMPLES)
                } else {
                    MAX_PASS_SAMPLES
                };
            }
        }
    }
    stats.elapsed = start.elapsed();
    Ok(stats)
}

/// Runs `f` in a rayon pool of `threads` threads (`None`: the global pool, one thread
/// per core), as every integrator does.
///
/// # Errors
/// [`Error::Setting`] naming `run.threads` when the pool cannot be created, or the error
/// of `f`.
pub fn with_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce() -> Result<T> + Send,
) -> Result<T> {
    match threads {
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| Error::Setting {
                    field: "run.threads".into(),
                    expected: "a thread count the system can start".into(),
                    found: format!("{n} ({e})"),
                })?;
            pool.install(f)
        }
        None => f(),
    }
}

/// One camera tile's result from [`camera_tiles`].
pub struct TileResult<S> {
    /// The tile.
    pub tile: Tile,
    /// Its pixel sums after the samples (row-major in the tile).
    pub sums: Vec<[f64; 3]>,
    /// Samples dropped for a non-finite value.
    pub bad: u64,
    /// The per-tile state after the samples.
    pub state: S,
}

/// The one camera tile loop: for every tile of `film` in parallel, for every pixel, for
/// every sample `s` in `samples`, a camera ray through point `s` of the pixel's
/// scrambled Sobol sequence ([`pixel_point`] keyed by `(seed, stream::CAMERA, pixel)`,
/// warped by the camera's filter), handed to `li` with
/// `Rng::keyed(&[seed, stream::CAMERA, pixel, s])` and the tile's state (made by
/// `state`).
///
/// With `from_film` the sums start from the film's (the sample order is then the same
/// for any pass grouping); otherwise from zero. `li` returns the radiance added at
/// once; a sample whose radiance is not finite is dropped and counted, and `li` is told
/// nothing more but `on_bad` is called (to undo the sample's side effects on the
/// state). `finish` runs on the tile's worker when its samples are done (stage timing).
/// Returns `None` when `cancel` is set during the loop (checked before every
/// pixel).
///
/// This is [`camera_tiles_batched`] with batches of one sample.
#[allow(clippy::too_many_arguments)]
pub fn camera_tiles<S: Send>(
    scene: &Scene,
    film: &Film,
    seed: u64,
    samples: Range<u64>,
    from_film: bool,
    cancel: &Cancel,
    state: impl Fn() -> S + Sync,
    li: impl Fn(&mut S, &Ray, &mut Rng, u32, u32) -> Rgb + Sync,
    on_bad: impl Fn(&mut S) + Sync,
    finish: impl Fn(&mut S) + Sync,
) -> Option<Vec<TileResult<S>>> {
    camera_tiles_batched(
        scene,
        film,
        seed,
        samples,
        from_film,
        cancel,
        1,
        state,
        |st, batch| {
            for c in batch {
                c.l = li(st, &c.ray, &mut c.rng, c.x, c.y);
            }
        },
        on_bad,
        finish,
    )
}

/// One camera sample of a batch of [`camera_tiles_batched`]: its ray, its random numbers
/// (keyed by pixel and sample, after the filter's draws) and pixel, and the radiance the
/// batch function writes into `l`.
#[derive(Clone, Debug)]
pub struct CameraSample {
    /// The camera ray (unit direction).
    pub ray: Ray,
    /// The sample's random numbers, `Rng::keyed(&[seed, stream::CAMERA, pixel, s])`.
    pub rng: Rng,
    /// The pixel's column.
    pub x: u32,
    /// The pixel's row.
    pub y: u32,
    /// The radiance of the sample, written by the batch function (starts black).
    pub l: Rgb,
}

/// [`camera_tiles`] handing the samples to `li` in batches of up to `batch` (at least 1):
/// a tile's (pixel, sample) pairs in the loop order of [`camera_tiles`] (pixels row by
/// row, the samples of a pixel in increasing order), cut into consecutive runs of
/// `batch` (a run does not cross the tile's end). With one sample per pixel a batch is
/// `batch` adjacent pixels of a tile row; with `batch` or more samples per pixel, samples
/// of one pixel. `li` writes each sample's radiance into [`CameraSample::l`]; the
/// samples are then added to their pixels in loop order, so the film is the same as
/// with [`camera_tiles`] whenever each sample's radiance is (for any `batch` and any
/// thread count). `on_bad` is called once per non-finite sample after its batch.
/// `cancel` is checked before every pixel.
///
/// ```
/// use hashbeam::film::Film;
/// use hashbeam::integrator::progressive::{Cancel, camera_tiles_batched};
/// use hashbeam::scene::Scene;
/// use hashbeam::spectrum::Rgb;
///
/// let scene = Scene::from_json(r#"{
///     "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "resolution": [20, 4]},
///     "shapes": [{"type": "sphere", "radius": 1, "material": {"type": "diffuse"}}]
/// }"#, std::path::Path::new("doc.json")).unwrap();
/// let film = Film::new(20, 4);
/// // the batch sizes the tile loop hands out: 8, 8, 4 per row of the 20-pixel image
/// // (two tiles of 16 and 4 columns), one sample per pixel
/// let tiles = camera_tiles_batched(
///     &scene, &film, 0, 0..1, false, &Cancel::new(), 8,
///     Vec::new,
///     |sizes: &mut Vec<usize>, batch| {
///         sizes.push(batch.len());
///         for c in batch.iter_mut() {
///             c.l = Rgb::WHITE;
///         }
///     },
///     |_| {},
///     |_| {},
/// )
/// .unwrap();
/// assert_eq!(tiles[0].state[..3], [8, 8, 8]);
/// assert!(tiles.iter().all(|t| t.sums.iter().all(|s| s[0] == 1.0)));
/// ```
#[allow(clippy::too_many_arguments)]
pub fn camera_tiles_batched<S: Send>(
    scene: &Scene,
    film: &Film,
    seed: u64,
    samples: Range<u64>,
    from_film: bool,
    cancel: &Cancel,
    batch: usize,
    state: impl Fn() -> S + Sync,
    li: impl Fn(&mut S, &mut [CameraSample]) + Sync,
    on_bad: impl Fn(&mut S) + Sync,
    finish: impl Fn(&mut S) + Sync,
) -> Option<Vec<TileResult<S>>> {
    let cam = &scene.camera;
    let batch = batch.max(1);
    let tiles = film.tiles(TILE_SIZE);
    let results: Vec<Option<TileResult<S>>> = tiles
        .par_iter()
        .map(|tile| {
            let mut st = state();
            let mut sums = if from_film {
                film.tile_sums(tile)
            } else {
                vec![[0.0; 3]; tile.pixel_count()]
            };
            let mut bad = 0;
            // the batch being filled, with each sample's pixel number in the tile
            let mut todo: Vec<CameraSample> = Vec::with_capacity(batch);
            let mut slots: Vec<usize> = Vec::with_capacity(batch);
            let mut run = |st: &mut S, todo: &mut Vec<CameraSample>, slots: &mut Vec<usize>| {
                li(st, todo);
                for (c, &i) in todo.iter().zip(slots.iter()) {
                    if c.l.is_finite() {
                        accumulate(&mut sums[i], c.l);
                    } else {
                        bad += 1;
                        on_bad(st);
                    }
                }
                todo.clear();
                slots.clear();
            };
            let mut i = 0;
            for y in tile.y0..tile.y1 {
                for x in tile.x0..tile.x1 {
                    if cancel.is_set() {
                        return None;
                    }
                    let pixel = y as u64 * cam.width as u64 + x as u64;
                    for s in samples.clone() {
                        let mut rng = Rng::keyed(&[seed, stream::CAMERA, pixel, s]);
                        let u = pixel_point(&[seed, stream::CAMERA, pixel], s);
                        let u = cam.filter.sample(u, &mut rng);
                        let ray = cam.generate_ray(x as f32 + u.x, y as f32 + u.y);
                        todo.push(CameraSample {
                            ray,
                            rng,
                            x,
                            y,
                            l: Rgb::BLACK,
                        });
                        slots.push(i);
                        if todo.len() == batch {
                            run(&mut st, &mut todo, &mut slots);
                        }
                    }
                    i += 1;
                }
            }
            if !todo.is_empty() {
                run(&mut st, &mut todo, &mut slots);
            }
            finish(&mut st);
            Some(TileResult {
                tile: *tile,
                sums,
                bad,
                state: st,
            })
        })
        .collect();
    results.into_iter().collect()
}

/// The state of a camera path that every integrator's walk shares: where it is, its
/// throughput, and the counters of the null-crossing and depth rules.
#[derive(Clone, Copy, Debug)]
pub struct CameraWalk {
    /// The ray being followed (unit direction).
    pub ray: Ray,
    /// The medium the ray travels in.
    pub medium: Option<u32>,
    /// Throughput.
    pub beta: Rgb,
    /// Scattering events so far (surfaces for the photon integrators; surfaces and
    /// medium events for the path tracer).
    pub depth: u32,
    /// Null surfaces crossed in a row.
    pub nulls: u32,
}

/// What [`CameraWalk::at_surface`] decided.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SurfaceStep {
    /// A null surface (medium boundary) was crossed: the walk continues from the
    /// other side, in the medium there, without an event.
    Crossed,
    /// A scattering surface, counted as an event: the integrator's estimate applies.
    Scatter,
    /// The walk ends (too many null crossings in a row, or `max_depth` events).
    End,
}

impl CameraWalk {
    /// A walk along `ray` starting in `medium` with throughput 1.
    pub fn new(ray: Ray, medium: Option<u32>) -> Self {
        Self {
            ray,
            medium,
            beta: Rgb::WHITE,
            depth: 0,
            nulls: 0,
        }
    }

    /// The null-crossing and depth rules at surface `hit` of material `mat`: a null
    /// surface is passed (at most [`MAX_NULL_CROSSINGS`] in a row), any other surface
    /// is an event, of which at most `max_depth` happen.
    #[inline]
    pub fn at_surface(
        &mut self,
        scene: &Scene,
        hit: &SurfaceHit,
        mat: &Material,
        max_depth: u32,
    ) -> SurfaceStep {
        if mat.is_null() {
            self.nulls += 1;
            if self.nulls > MAX_NULL_CROSSINGS {
                return SurfaceStep::End;
            }
            self.medium = scene.medium_after(hit, self.ray.d, self.medium);
            self.ray = hit.spawn(self.ray.d);
            return SurfaceStep::Crossed;
        }
        self.nulls = 0;
        if self.depth >= max_depth {
            return SurfaceStep::End;
        }
        self.depth += 1;
        SurfaceStep::Scatter
    }

    /// Continues the walk by sampling the BSDF of `mat` at `hit` (radiance transport,
    /// one lobe number then two direction numbers from `rng`): multiplies the
    /// throughput by `f |cos| / pdf` and moves the ray to the sampled direction, in the
    /// medium on that side. `None` ends the walk: no sample, or a throughput that is
    /// black or not finite.
    #[inline]
    pub fn sample_bsdf(
        &mut self,
        scene: &Scene,
        hit: &SurfaceHit,
        mat: &Material,
        rng: &mut Rng,
    ) -> Option<BsdfSample> {
        let wo = -self.ray.d;
        let u_lobe = rng.uniform();
        let u = rng.uniform2();
        let bs = mat.sample(wo, hit, u_lobe, u, TransportMode::Radiance)?;
        self.beta *= bs.f * (bs.wi.dot(hit.ns).abs() / bs.pdf);
        if self.beta.is_black() || !self.beta.is_finite() {
            return None;
        }
        self.medium = scene.medium_after(hit, bs.wi, self.medium);
        self.ray = hit.spawn(bs.wi);
        Some(bs)
    }
}

/// [`Error::Setting`] naming `field` when `rule` (one of [`crate::scene::rules`]) was
/// broken by `found`.
pub(crate) fn check(field: &str, rule: Option<&str>, found: impl fmt::Display) -> Result<()> {
    match rule {
        None => Ok(()),
        Some(expected) => Err(Error::Setting {
            field: field.into(),
            expected: expected.into(),
            found: found.to_string(),
        }),
    }
}

/// The camera resolution as a setting: `WIDTHxHEIGHT`.
pub(crate) fn resolution(scene: &Scene) -> String {
    format!("{}x{}", scene.camera.width, scene.camera.height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_insert_and_missing() {
        let mut s = Vec::new();
        insert_range(&mut s, 4..6);
        insert_range(&mut s, 0..2);
        insert_range(&mut s, 2..3);
        assert_eq!(s, vec![0..3, 4..6]);
        assert_eq!(missing(0..8, &s), vec![3..4, 6..8]);
        assert_eq!(missing(1..5, &s), vec![3..4]);
        assert_eq!(missing(0..3, &s), Vec::<Range<u32>>::new());
        insert_range(&mut s, 3..4);
        assert_eq!(s, vec![0..6]);
    }
}
