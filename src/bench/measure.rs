//! The measurement: builds every contender on the same spheres, then times them on the
//! same streams in interleaved rounds, counts, verifies, and collects everything into a
//! [`BenchReport`].
//!
//! Per contender: `build_repeat` builds (median wall time, in a rayon pool of the
//! largest thread count); the last build is kept, so that every contender is in memory
//! for the timing. Then per query type, for every contender that answers it: one
//! warm-up pass of each timed stream and `rounds` rounds. In round `r` every contender
//! runs one pass over the coherent stream on one thread, then one over the shuffled
//! stream, then (with `threads > 1`) one over the coherent stream on `threads` threads,
//! the contenders in an order rotated by `r` (round 0: table order; round 1: from the
//! second, ...). A load that comes and goes on a shared machine thus slows every
//! contender of a round alike: the ratio columns are the medians over the rounds of
//! the per-round ratios, and each throughput comes with the spread of its rounds. A
//! multi-threaded pass hands the queries out in chunks of [`PAR_CHUNK`] consecutive
//! queries by rayon's work stealing, as a renderer hands out tiles. One untimed
//! counting pass (`*_counted` with [`QueryCounts`]) per contender and query type keeps
//! counting out of the timed passes. Each query's callback folds the reported index (and
//! `t_proj`, `dist_sq`) into a checksum so that no work is optimised away.

use super::contenders::{
    Built, Contender, QueryType, build, count_packets, count_points, count_segments, packet_query,
    point_query, segment_query, stats_info,
};
use super::report::{BenchReport, Counts, Machine, Measured, Settings, Timing, assemble_table};
use super::streams::{QueryStreams, SegmentPacket, Stream};
use super::verify::{OracleAnswers, VerifyReport, subset, verify_against};
use crate::error::{Error, Result};
use crate::index::{BuildOptions, Index, IndexKind, QueryCounts, Sphere};
use rayon::prelude::*;
use std::borrow::Cow;
use std::hint::black_box;
use std::time::Instant;

/// The fewest rounds: a median and a spread need two.
pub const MIN_ROUNDS: usize = 2;

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Contenders, in table order.
    pub contenders: Vec<Contender>,
    /// Threads of the scaling measurement (1 = no scaling columns).
    pub threads: usize,
    /// Queries per stream.
    pub queries: usize,
    /// Interleaved rounds (the median is reported; at least [`MIN_ROUNDS`]).
    pub rounds: usize,
    /// Builds per structure (the median is reported).
    pub build_repeat: usize,
    /// Seed of the query streams.
    pub seed: u64,
    /// Check every contender against brute force on a subset of the queries.
    pub verify: bool,
    /// Queries per stream checked by `verify`.
    pub verify_queries: usize,
    /// Seconds one timed pass may take: a contender slower than that is timed on an
    /// evenly spread subset of the stream (and marked so in the tables).
    pub pass_budget_s: f64,
    /// Build options: with `shared_options`, handed to every structure; otherwise only
    /// their `density_radius` is used, on top of [`BuildOptions::tuned`] per structure.
    pub build: BuildOptions,
    /// Build every structure with `build` instead of its own tuned options.
    pub shared_options: bool,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            contenders: Contender::all(),
            threads: 1,
            queries: 100_000,
            rounds: 5,
            build_repeat: 3,
            seed: 1,
            verify: false,
            verify_queries: 1000,
            pass_budget_s: 2.0,
            build: BuildOptions::default(),
            shared_options: false,
        }
    }
}

impl BenchConfig {
    /// The build options contender `c` is built with: [`BuildOptions::tuned`] for its
    /// kind (with `build`'s `density_radius`), or `build` itself with `shared_options`.
    /// Kiddo takes none (it indexes points).
    pub fn options_for(&self, c: Contender) -> BuildOptions {
        match c {
            _ if self.shared_options => self.build.clone(),
            Contender::Index(k) => BuildOptions {
                density_radius: self.build.density_radius,
                ..BuildOptions::tuned(k)
            },
            Contender::Kiddo => self.build.clone(),
        }
    }

    /// [`Self::options_for`] in one line, as the tables print it.
    pub fn options_summary(&self, c: Contender) -> String {
        match c {
            Contender::Index(k) => self.options_for(c).summary(k),
            Contender::Kiddo => "kiddo ImmutableKdTree defaults, over the centres".to_string(),
        }
    }

    /// `(structure, options in one line)` for every contender.
    pub fn options_list(&self) -> Vec<(String, String)> {
        self.contenders
            .iter()
            .map(|&c| (c.to_string(), self.options_summary(c)))
            .collect()
    }

    /// The settings as reported, with the query order of the streams timed.
    pub fn settings(&self, threads: usize, query_order: &str) -> Settings {
        Settings {
            queries: self.queries,
            rounds: self.rounds,
            build_repeat: self.build_repeat,
            threads,
            seed: self.seed,
            query_order: query_order.into(),
            timing_order: TIMING_ORDER.into(),
            pass_budget_s: self.pass_budget_s,
            shared_options: self.shared_options,
            options: self.options_list(),
        }
    }

    /// Checks the settings.
    ///
    /// # Errors
    /// [`Error::Argument`] naming the flag: zero queries or threads, fewer than
    /// [`MIN_ROUNDS`] rounds, a pass budget that is not a positive number.
    pub fn check(&self) -> Result<()> {
        let arg = |arg: &str, expected: &str, found: usize| Error::Argument {
            arg: arg.into(),
            expected: expected.into(),
            found: found.to_string(),
        };
        if self.queries == 0 {
            return Err(arg("--queries", "at least 1", 0));
        }
        if self.rounds < MIN_ROUNDS {
            return Err(arg(
                "--rounds",
                "at least 2 (a median and a spread over interleaved rounds)",
                self.rounds,
            ));
        }
        if self.threads == 0 {
            return Err(arg("--threads", "at least 1", 0));
        }
        if !self.pass_budget_s.is_finite() || self.pass_budget_s <= 0.0 {
            return Err(Error::Argument {
                arg: "--pass-budget".into(),
                expected: "a positive number of seconds".into(),
                found: self.pass_budget_s.to_string(),
            });
        }
        Ok(())
    }
}

/// How the passes are ordered in time, as reported.
const TIMING_ORDER: &str = "interleaved: per round every structure times one pass of each \
                            stream, in an order rotated per round, after one warm-up pass each";

/// Rayon pool of `threads` threads.
///
/// # Errors
/// [`Error::Argument`] naming `--threads` when the pool cannot start.
pub fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| Error::Argument {
            arg: "--threads".into(),
            expected: "a thread count the system can start".into(),
            found: format!("{threads} ({e})"),
        })
}

/// Pools for one and for `threads` threads.
pub struct Pools {
    one: rayon::ThreadPool,
    many: Option<(usize, rayon::ThreadPool)>,
}

impl Pools {
    /// A one-thread pool and, when `threads > 1`, a `threads`-thread pool.
    ///
    /// # Errors
    /// When a pool cannot be started.
    pub fn new(threads: usize) -> Result<Pools> {
        Ok(Pools {
            one: pool(1)?,
            many: if threads > 1 {
                Some((threads, pool(threads)?))
            } else {
                None
            },
        })
    }

    /// The largest pool (builds run in it).
    pub fn largest(&self) -> &rayon::ThreadPool {
        self.many.as_ref().map_or(&self.one, |m| &m.1)
    }
}

/// Queries per work item of a multi-threaded pass: one 16 x 16 tile of a camera
/// stream. Splitting a tile-ordered stream into `threads` contiguous halves instead
/// leaves the threads with unequal work (one half of the image holds more of the data),
/// which measured the split, not the structure (1.2x to 1.5x on 2 threads for every
/// structure alike on clustered segment streams).
pub const PAR_CHUNK: usize = 256;

/// One pass of `b` over `queries` in `pool`: seconds, hits. One thread runs the queries
/// in order; more threads take chunks of [`PAR_CHUNK`] consecutive queries by work
/// stealing.
fn pass<Q: Sync>(
    pool: &rayon::ThreadPool,
    threads: usize,
    b: &Built,
    queries: &[Q],
    one: &(impl Fn(&Built, &Q) -> (u64, u64) + Sync),
) -> (f64, u64) {
    let chunk = if threads <= 1 {
        queries.len().max(1)
    } else {
        PAR_CHUNK
    };
    let t0 = Instant::now();
    let (hits, check) = pool.install(|| {
        queries
            .par_chunks(chunk)
            .map(|c| {
                c.iter().fold((0u64, 0u64), |(h, s), q| {
                    let (a, b) = one(b, q);
                    (h + a, s.wrapping_add(b))
                })
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1.wrapping_add(b.1)))
    });
    let t = t0.elapsed().as_secs_f64();
    black_box(check);
    (t, hits)
}

/// Queries of a probe pass.
const PROBE: usize = 256;

/// The stride that keeps one pass of `b` over `queries` within `budget_s` seconds (1
/// when it fits), estimated from a pass over `PROBE` evenly spread queries (run twice:
/// the second, warm, is used).
fn sample_stride<Q: Sync + Clone>(
    pool: &rayon::ThreadPool,
    b: &Built,
    queries: &[Q],
    one: &(impl Fn(&Built, &Q) -> (u64, u64) + Sync),
    budget_s: f64,
) -> usize {
    if queries.len() <= PROBE || budget_s.is_nan() || budget_s <= 0.0 {
        return 1;
    }
    let probe: Vec<Q> = subset(queries.len(), PROBE)
        .map(|i| queries[i].clone())
        .collect();
    pass(pool, 1, b, &probe, one);
    let (t, _) = pass(pool, 1, b, &probe, one);
    let estimate = t * queries.len() as f64 / probe.len() as f64;
    if estimate <= budget_s {
        1
    } else {
        ((estimate / budget_s).ceil() as usize).min(queries.len())
    }
}

/// How to time one query type.
pub struct Plan {
    /// Rounds.
    pub rounds: usize,
    /// Seconds one pass may take (see [`BenchConfig::pass_budget_s`]).
    pub budget_s: f64,
    /// Also time the shuffled stream.
    pub shuffled: bool,
}

/// The streams of a round: coherent and shuffled on one thread, coherent on several.
#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Coherent,
    Shuffled,
    Threads,
}

/// The queries one contender is timed on: the streams, or evenly spread subsets of them
/// when a whole pass would exceed the pass budget.
struct Timed<'a, Q: Clone> {
    coherent: Cow<'a, [Q]>,
    shuffled: Cow<'a, [Q]>,
}

/// Times every contender of `built` on one query type in interleaved rounds (see the
/// module docs); one [`Measured`] per contender, in `built` order.
pub fn interleaved<Q: Sync + Clone>(
    pools: &Pools,
    built: &[&Built],
    stream: &Stream<Q>,
    plan: &Plan,
    one: &(impl Fn(&Built, &Q) -> (u64, u64) + Sync),
    count: &impl Fn(&Built, &[Q]) -> QueryCounts,
    progress: &mut dyn FnMut(&str),
) -> Vec<Measured> {
    let (coherent, shuffled) = (&stream.coherent[..], &stream.shuffled[..]);
    // per contender: the coherent and shuffled queries it is timed on
    let sets: Vec<Timed<Q>> = built
        .iter()
        .map(|b| {
            let stride = sample_stride(&pools.one, b, coherent, one, plan.budget_s);
            if stride > 1 {
                // evenly spread over the coherent order; a random sample of the shuffled one
                let c: Vec<Q> = coherent.iter().step_by(stride).cloned().collect();
                let s = shuffled[..c.len().min(shuffled.len())].to_vec();
                Timed {
                    coherent: Cow::Owned(c),
                    shuffled: Cow::Owned(s),
                }
            } else {
                Timed {
                    coherent: Cow::Borrowed(coherent),
                    shuffled: Cow::Borrowed(shuffled),
                }
            }
        })
        .collect();
    // (stream, pool, threads)
    let mut modes = vec![(Mode::Coherent, &pools.one, 1)];
    if plan.shuffled {
        modes.push((Mode::Shuffled, &pools.one, 1));
    }
    if let Some((n, p)) = &pools.many {
        modes.push((Mode::Threads, p, *n));
    }
    let queries = |mode: Mode, k: usize| -> &[Q] {
        match mode {
            Mode::Shuffled => &sets[k].shuffled,
            Mode::Coherent | Mode::Threads => &sets[k].coherent,
        }
    };
    let run = |mi: usize, k: usize| {
        let (mode, pool, threads) = modes[mi];
        pass(pool, threads, built[k], queries(mode, k), one)
    };
    let n = built.len();
    // hits[mode][contender] from the warm-up; secs[mode][contender][round]
    let hits: Vec<Vec<u64>> = (0..modes.len())
        .map(|mi| (0..n).map(|k| run(mi, k).1).collect())
        .collect();
    let mut secs = vec![vec![Vec::with_capacity(plan.rounds); n]; modes.len()];
    for r in 0..plan.rounds {
        progress(&format!("round {}/{}", r + 1, plan.rounds));
        for (mi, per_contender) in secs.iter_mut().enumerate() {
            for j in 0..n {
                let k = (j + r) % n;
                per_contender[k].push(run(mi, k).0);
            }
        }
    }
    let timing = |mi: usize, k: usize| {
        let q = queries(modes[mi].0, k).len();
        Timing::from_passes(secs[mi][k].clone(), q, hits[mi][k])
    };
    let find = |want: Mode| modes.iter().position(|m| m.0 == want);
    let (shuffled_mode, threads_mode) = (find(Mode::Shuffled), find(Mode::Threads));
    (0..n)
        .map(|k| Measured {
            coherent: timing(0, k),
            shuffled: shuffled_mode.map(|mi| timing(mi, k)),
            threads: threads_mode.map(|mi| (modes[mi].2, timing(mi, k))),
            counts: Counts::from(count(built[k], &sets[k].coherent)),
        })
        .collect()
}

/// Times the contenders of `built` that answer `q` (see [`interleaved`]); `(contender,
/// measurement)` in `built` order.
pub fn measure_query(
    q: QueryType,
    built: &[(Contender, Built)],
    streams: &QueryStreams,
    pools: &Pools,
    plan: &Plan,
    progress: &mut dyn FnMut(&str),
) -> Vec<(Contender, Measured)> {
    let (names, members): (Vec<Contender>, Vec<&Built>) = built
        .iter()
        .filter(|(c, _)| c.answers(q))
        .map(|(c, b)| (*c, b))
        .unzip();
    let mut say = |m: &str| progress(&format!("{q} queries: {m}"));
    let measured = match q {
        QueryType::Point => interleaved(
            pools,
            &members,
            &streams.points,
            plan,
            &point_query,
            &count_points,
            &mut say,
        ),
        QueryType::Packet(len) => {
            // coherent: 8 consecutive tile-ordered segments per packet; shuffled: packets
            // of 8 shuffled (incoherent) segments
            let st = streams.segments(len);
            let packets = Stream {
                coherent: SegmentPacket::chunk(&st.coherent),
                shuffled: SegmentPacket::chunk(&st.shuffled),
            };
            interleaved(
                pools,
                &members,
                &packets,
                plan,
                &packet_query,
                &count_packets,
                &mut say,
            )
        }
        QueryType::Segment(len) => {
            let st = streams.segments(len);
            interleaved(
                pools,
                &members,
                st,
                plan,
                &segment_query,
                &count_segments,
                &mut say,
            )
        }
    };
    names.into_iter().zip(measured).collect()
}

/// Runs the whole benchmark on `spheres`. `progress` receives one line per step.
///
/// # Errors
/// Bad settings (see [`BenchConfig::check`]), a thread pool that cannot start, or a
/// build error (bad sphere data or build options).
pub fn run_bench(
    spheres: &[Sphere],
    data: super::report::DataInfo,
    cfg: &BenchConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<BenchReport> {
    cfg.check()?;
    let machine = Machine::detect();
    let pools = Pools::new(cfg.threads)?;
    progress("generating query streams");
    let streams = QueryStreams::generate(spheres, cfg.queries, cfg.seed);
    let oracle = if cfg.verify {
        progress("brute-force answers for --verify");
        let brute = Index::build(IndexKind::Brute, spheres, &cfg.build)?;
        Some(
            pools
                .largest()
                .install(|| OracleAnswers::compute(&brute, &streams, cfg.verify_queries)),
        )
    } else {
        None
    };
    let mut notes = Vec::new();
    let mut infos = Vec::new();
    let mut built = Vec::new();
    let mut verify = cfg.verify.then(VerifyReport::default);
    for &c in &cfg.contenders {
        progress(&format!("{c}: building ({} x)", cfg.build_repeat));
        let (b, builds) = build(
            c,
            spheres,
            &cfg.options_for(c),
            cfg.build_repeat,
            pools.largest(),
        )?;
        let info = stats_info(c, &b, builds, cfg.options_summary(c));
        progress(&format!(
            "{c}: built in {:.1} ms, {:.1} MB",
            info.build_ms,
            info.bytes as f64 / 1e6
        ));
        infos.push(info);
        if let (Some(oracle), Some(v)) = (&oracle, verify.as_mut()) {
            progress(&format!("{c}: verifying against brute force"));
            verify_against(c, &b, oracle, &streams, v);
        }
        built.push((c, b));
    }
    let plan = Plan {
        rounds: cfg.rounds,
        budget_s: cfg.pass_budget_s,
        shuffled: true,
    };
    let tables = QueryType::tables()
        .map(|q| {
            let measured = measure_query(q, &built, &streams, &pools, &plan, progress);
            assemble_table(q, &streams, &infos, measured, spheres.len(), &mut notes)
        })
        .collect();
    Ok(BenchReport {
        version: env!("CARGO_PKG_VERSION").into(),
        machine: machine.finish(),
        data,
        settings: cfg.settings(
            cfg.threads,
            "points in Morton order, segments in 16x16 tile order; shuffled: a keyed random permutation",
        ),
        streams: streams.info.clone(),
        structures: infos,
        tables,
        verify,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::index::DensityRadius;

    #[test]
    fn per_structure_options() {
        let radius = DensityRadius {
            k: 8,
            r_min: 0.0,
            r_max: 1.0,
        };
        let mut cfg = BenchConfig {
            build: BuildOptions {
                max_leaf: 3,
                density_radius: Some(radius),
                ..BuildOptions::default()
            },
            ..BenchConfig::default()
        };
        for k in IndexKind::ALL {
            let o = cfg.options_for(Contender::Index(k));
            assert_eq!(o.max_leaf, BuildOptions::tuned(k).max_leaf, "{k:?}");
            assert_eq!(o.density_radius, Some(radius), "{k:?}");
        }
        assert_ne!(
            cfg.options_for(Contender::Index(IndexKind::Bvh)).max_leaf,
            BuildOptions::default().max_leaf
        );
        cfg.shared_options = true;
        for k in IndexKind::ALL {
            assert_eq!(cfg.options_for(Contender::Index(k)), cfg.build, "{k:?}");
        }
        assert!(
            cfg.options_summary(Contender::Index(IndexKind::Kdtree))
                .contains("leaf 3")
        );
    }

    #[test]
    fn settings_are_checked() {
        let ok = BenchConfig::default();
        assert!(ok.check().is_ok());
        let e = BenchConfig {
            rounds: 1,
            ..ok.clone()
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--rounds") && e.contains("at least 2"), "{e}");
        let e = BenchConfig {
            pass_budget_s: f64::NAN,
            ..ok.clone()
        }
        .check()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--pass-budget"), "{e}");
        assert!(
            BenchConfig {
                queries: 0,
                ..ok.clone()
            }
            .check()
            .is_err()
        );
        assert!(BenchConfig { threads: 0, ..ok }.check().is_err());
    }

    #[test]
    fn rounds_interleave_every_contender() {
        use crate::datasets::Dataset;
        let spheres = Dataset::Clustered.generate(2000, 3);
        let streams = QueryStreams::generate(&spheres, 300, 1);
        let opts = BuildOptions::default();
        let built: Vec<(Contender, Built)> = [IndexKind::Kdtree, IndexKind::Brute]
            .into_iter()
            .map(|k| {
                let b = Index::build(k, &spheres, &opts).map(Built::Index).unwrap();
                (Contender::Index(k), b)
            })
            .chain([(
                Contender::Kiddo,
                Built::Kiddo(super::super::kiddo::KiddoPoints::build(&spheres).unwrap()),
            )])
            .collect();
        let pools = Pools::new(2).unwrap();
        let plan = Plan {
            rounds: 3,
            budget_s: 10.0,
            shuffled: true,
        };
        let mut lines = Vec::new();
        let point = measure_query(
            QueryType::Point,
            &built,
            &streams,
            &pools,
            &plan,
            &mut |m| lines.push(m.to_string()),
        );
        assert_eq!(point.len(), 3);
        assert!(lines.iter().any(|l| l.contains("round 3/3")), "{lines:?}");
        let hits = point[0].1.coherent.hits;
        for (c, m) in &point {
            assert_eq!(m.coherent.passes_s.len(), 3, "{c}");
            assert_eq!(m.coherent.hits, hits, "{c}");
            assert_eq!(m.counts.hits, hits, "{c}");
            let s = m.shuffled.as_ref().unwrap();
            assert_eq!((s.passes_s.len(), s.hits), (3, hits), "{c}");
            let (t, th) = m.threads.as_ref().unwrap();
            assert_eq!((*t, th.passes_s.len(), th.hits), (2, 3, hits), "{c}");
        }
        // kiddo answers no segment query
        let seg = measure_query(
            QueryType::ALL[2],
            &built,
            &streams,
            &pools,
            &plan,
            &mut |_| {},
        );
        assert_eq!(seg.len(), 2);
        assert!(seg.iter().all(|(c, _)| *c != Contender::Kiddo));
    }
}
