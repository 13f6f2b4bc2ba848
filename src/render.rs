//! The render loop: passes of samples over image tiles, in parallel with rayon.
//!
//! # Contract
//!
//! [`render`] fills a [`Film`] with `spp` samples per pixel, or with as many passes as
//! fit in `time_limit`, or until `cancel` is set (the current pass is finished, so every
//! pixel has the same number of samples). Sample `s` of pixel `(x, y)` draws all its
//! random numbers from `Rng::keyed(&[seed, stream::CAMERA, y * width + x, s])`, and
//! every pixel adds its samples in order `s = 0, 1, ...`; the image is therefore the
//! same, bit for bit, for any thread count and any grouping of samples into passes.
//!
//! A pass renders every tile ([`TILE_SIZE`] pixels square) for a range of sample
//! indices. The first pass has one sample; later passes are sized from the measured
//! time per sample to last about [`PASS_SECONDS`], so progress, the time limit and
//! Ctrl-C are honoured within about a pass. Samples whose radiance is not finite are
//! dropped (counted in [`RenderStats::rejected`]); they are a bug, not an estimate.

use crate::error::{Error, Result};
use crate::film::{Film, Tile, accumulate};
use crate::integrator::Integrator;
use crate::sampling::{Rng, stream};
use crate::scene::Scene;
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Tile edge in pixels, of every integrator's camera pass (defined here only).
pub const TILE_SIZE: u32 = 16;
/// Target duration of a pass (seconds).
pub const PASS_SECONDS: f64 = 1.0;

/// What to render.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    /// Samples per pixel (an upper bound when `time_limit` is set).
    pub spp: u32,
    /// Stop starting passes after this long (then `spp` is only an upper bound).
    pub time_limit: Option<Duration>,
    /// Seed of all random numbers.
    pub seed: u64,
    /// Worker threads (`None`: rayon's default, one per core).
    pub threads: Option<usize>,
    /// The estimator.
    pub integrator: Integrator,
}

/// Progress reported during a render.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Pixel samples done so far.
    pub done: u64,
    /// Pixel samples planned (`spp * pixels`).
    pub total: u64,
    /// Time since the render started.
    pub elapsed: Duration,
}

/// What a render did.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    /// Samples per pixel in the film.
    pub spp: u64,
    /// Passes.
    pub passes: u32,
    /// Wall-clock time.
    pub elapsed: Duration,
    /// Samples dropped for a non-finite value.
    pub rejected: u64,
    /// True when `cancel` stopped the render early.
    pub cancelled: bool,
}

/// Runs `f` in a rayon pool of `threads` threads (`None`: the global pool, one thread
/// per core), as every integrator does.
///
/// # Errors
/// [`Error::Argument`] naming `--threads` when the pool cannot be created, or the error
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
                .map_err(|e| Error::Argument {
                    arg: "--threads".into(),
                    expected: "a thread count the system can start".into(),
                    found: format!("{n} ({e})"),
                })?;
            pool.install(f)
        }
        None => f(),
    }
}

/// Renders `scene`; `progress` is called from worker threads after every tile.
///
/// # Errors
/// [`Error::Argument`] when the thread pool cannot be created.
pub fn render(
    scene: &Scene,
    opts: &RenderOptions,
    progress: &(dyn Fn(Progress) + Sync),
    cancel: &AtomicBool,
) -> Result<(Film, RenderStats)> {
    with_threads(opts.threads, || {
        Ok(render_in_pool(scene, opts, progress, cancel))
    })
}

fn render_in_pool(
    scene: &Scene,
    opts: &RenderOptions,
    progress: &(dyn Fn(Progress) + Sync),
    cancel: &AtomicBool,
) -> (Film, RenderStats) {
    let cam = &scene.camera;
    let mut film = Film::new(cam.width, cam.height);
    let tiles = film.tiles(TILE_SIZE);
    let pixels = cam.width as u64 * cam.height as u64;
    let total = opts.spp as u64 * pixels;
    let start = Instant::now();
    let done = AtomicU64::new(0);
    let rejected = AtomicU64::new(0);
    let mut stats = RenderStats::default();
    let mut next = 0u32; // first sample index of the next pass
    let mut pass_spp = 1u32;
    while next < opts.spp {
        if cancel.load(Ordering::Relaxed) {
            stats.cancelled = true;
            break;
        }
        if let Some(limit) = opts.time_limit
            && start.elapsed() >= limit
        {
            break;
        }
        let n = pass_spp.min(opts.spp - next);
        let t0 = Instant::now();
        let results: Vec<(Tile, Vec<[f64; 3]>)> = tiles
            .par_iter()
            .map(|tile| {
                let mut sums = film.tile_sums(tile);
                let bad = render_tile(scene, opts, tile, next, n, &mut sums);
                if bad > 0 {
                    rejected.fetch_add(bad, Ordering::Relaxed);
                }
                let d = done.fetch_add(tile.pixel_count() as u64 * n as u64, Ordering::Relaxed);
                progress(Progress {
                    done: d + tile.pixel_count() as u64 * n as u64,
                    total,
                    elapsed: start.elapsed(),
                });
                (*tile, sums)
            })
            .collect();
        for (tile, sums) in &results {
            film.set_tile_sums(tile, sums);
        }
        film.add_samples(n as u64);
        next += n;
        stats.passes += 1;
        // size the next pass from this one's time per sample
        let per_sample = t0.elapsed().as_secs_f64() / n as f64;
        let mut target = PASS_SECONDS;
        if let Some(limit) = opts.time_limit {
            target = target.min((limit.as_secs_f64() - start.elapsed().as_secs_f64()).max(0.0));
        }
        pass_spp = if per_sample > 0.0 {
            ((target / per_sample) as u32).clamp(1, 1 << 16)
        } else {
            1 << 16
        };
    }
    stats.spp = film.samples();
    stats.elapsed = start.elapsed();
    stats.rejected = rejected.load(Ordering::Relaxed);
    (film, stats)
}

/// Adds samples `first .. first + n` of every pixel of `tile` to `sums`; returns the
/// number of samples dropped for a non-finite value.
fn render_tile(
    scene: &Scene,
    opts: &RenderOptions,
    tile: &Tile,
    first: u32,
    n: u32,
    sums: &mut [[f64; 3]],
) -> u64 {
    let cam = &scene.camera;
    let mut bad = 0;
    let mut i = 0;
    for y in tile.y0..tile.y1 {
        for x in tile.x0..tile.x1 {
            let pixel = y as u64 * cam.width as u64 + x as u64;
            for s in first..first + n {
                let mut rng = Rng::keyed(&[opts.seed, stream::CAMERA, pixel, s as u64]);
                let u = rng.uniform2();
                let ray = cam.generate_ray(x as f32 + u.x, y as f32 + u.y);
                let l = opts.integrator.li(scene, &ray, &mut rng);
                if l.is_finite() {
                    accumulate(&mut sums[i], l);
                } else {
                    bad += 1;
                }
            }
            i += 1;
        }
    }
    bad
}
