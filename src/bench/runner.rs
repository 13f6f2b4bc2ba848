//! The measurement: builds each contender on the same spheres, runs the same streams,
//! takes medians, counts, verifies, and collects everything into a [`BenchReport`] (or a
//! [`ScaleReport`] for the scale mode).
//!
//! Per contender: `build_repeat` builds (median wall time of [`Index::build`], in a rayon
//! pool of the largest thread count), then per query type one warm-up pass, `repeat`
//! timed passes over the coherent stream and `repeat` over the shuffled one on one
//! thread, `repeat` passes on `threads` threads when that is more than one (the queries
//! handed out in chunks of [`PAR_CHUNK`] consecutive queries by rayon's work stealing,
//! as a renderer hands out tiles; one rayon pool per thread count), and one
//! untimed counting pass (`*_counted` with [`QueryCounts`]) so that counting never slows
//! a timed pass. Each query's callback folds the reported index (and `t_proj`,
//! `dist_sq`) into a checksum so that no work is optimised away. Structures are built and
//! measured one at a time and dropped before the next is built.

use super::kiddo::KiddoPoints;
use super::streams::{QueryStreams, SegmentLength, SegmentQuery, StreamInfo};
use super::verify::{compare_covering, compare_crossing};
use crate::error::{Error, Result};
use crate::index::{
    BuildOptions, Index, IndexError, IndexKind, IndexStats, QueryCounts, Sphere, SphereIndex,
};
use crate::math::Vec3;
use rayon::prelude::*;
use serde::Serialize;
use std::fmt;
use std::hint::black_box;
use std::time::Instant;

/// A row of the tables: one of the index structures or the external `kiddo` peer.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(into = "String")]
pub enum Contender {
    /// A structure of [`Index`].
    Index(IndexKind),
    /// `kiddo`'s kd-tree over the centres (point queries only).
    Kiddo,
}

impl From<Contender> for String {
    fn from(c: Contender) -> String {
        c.to_string()
    }
}

impl fmt::Display for Contender {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Contender::Index(k) => f.write_str(k.name()),
            Contender::Kiddo => f.write_str("kiddo"),
        }
    }
}

/// The names `--index` accepts, for error messages.
pub const CONTENDER_NAMES: &str = "brute, kdtree, grid, bvh, hashtree, kiddo, all";

impl Contender {
    /// Every contender: the five structures and `kiddo`.
    pub fn all() -> Vec<Contender> {
        IndexKind::ALL
            .into_iter()
            .map(Contender::Index)
            .chain([Contender::Kiddo])
            .collect()
    }

    /// Parses a comma-separated list of names (`all` for every contender).
    ///
    /// # Errors
    /// [`Error::Argument`] naming the unknown entry and listing the legal names.
    pub fn parse_list(s: &str) -> Result<Vec<Contender>> {
        let mut out = Vec::new();
        for tok in s.split(',').map(str::trim).filter(|t| !t.is_empty()) {
            let add: Vec<Contender> = match tok {
                "all" => Contender::all(),
                "kiddo" => vec![Contender::Kiddo],
                other => match IndexKind::parse_list(other) {
                    Ok(k) => k.into_iter().map(Contender::Index).collect(),
                    Err(_) => {
                        return Err(Error::Argument {
                            arg: "--index".into(),
                            expected: format!("a comma-separated list of {CONTENDER_NAMES}"),
                            found: format!("`{other}`"),
                        });
                    }
                },
            };
            for c in add {
                if !out.contains(&c) {
                    out.push(c);
                }
            }
        }
        if out.is_empty() {
            return Err(Error::Argument {
                arg: "--index".into(),
                expected: format!("a comma-separated list of {CONTENDER_NAMES}"),
                found: format!("`{s}`"),
            });
        }
        Ok(out)
    }

    /// The default list: every structure and `kiddo`, with `brute` only when
    /// `spheres * queries <= 1e9` (beyond that the linear scan takes minutes).
    pub fn default_list(spheres: usize, queries: usize) -> Vec<Contender> {
        Contender::all()
            .into_iter()
            .filter(|c| {
                *c != Contender::Index(IndexKind::Brute) || spheres as f64 * queries as f64 <= 1e9
            })
            .collect()
    }
}

/// A built contender.
pub enum Built {
    /// An index structure.
    Index(Index),
    /// The `kiddo` peer.
    Kiddo(KiddoPoints),
}

/// The four query types of the tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(into = "String")]
pub enum QueryType {
    /// `covering` at the photon-like points.
    Point,
    /// `crossing` on the camera segments of one length.
    Segment(SegmentLength),
}

impl From<QueryType> for String {
    fn from(q: QueryType) -> String {
        q.to_string()
    }
}

impl fmt::Display for QueryType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            QueryType::Point => f.write_str("point"),
            QueryType::Segment(l) => write!(f, "segment-{}", l.name()),
        }
    }
}

impl QueryType {
    /// Point, then the three segment lengths.
    pub const ALL: [QueryType; 4] = [
        QueryType::Point,
        QueryType::Segment(SegmentLength::Short),
        QueryType::Segment(SegmentLength::Quarter),
        QueryType::Segment(SegmentLength::Whole),
    ];
}

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchConfig {
    /// Contenders, in table order.
    pub contenders: Vec<Contender>,
    /// When true a contender whose structure is not built by this version of the crate
    /// is an error; when false it is skipped with a note.
    pub explicit: bool,
    /// Threads of the scaling measurement (1 = no scaling columns).
    pub threads: usize,
    /// Queries per stream.
    pub queries: usize,
    /// Timed passes per measurement (the median is reported).
    pub repeat: usize,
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
            explicit: false,
            threads: 1,
            queries: 100_000,
            repeat: 5,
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
}

/// Where the spheres came from.
#[derive(Clone, Debug, Serialize)]
pub struct DataInfo {
    /// `dataset NAME` or `file PATH`.
    pub source: String,
    /// Number of spheres.
    pub spheres: usize,
    /// Seed of a generated dataset.
    pub seed: Option<u64>,
    /// Order in which the spheres are handed to every structure.
    pub photon_order: String,
}

/// Median timing of one stream.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Wall time of every timed pass, seconds.
    pub passes_s: Vec<f64>,
    /// Median pass, seconds.
    pub median_s: f64,
    /// Million queries per second (at the median).
    pub mqueries_per_s: f64,
    /// Nanoseconds per query.
    pub ns_per_query: f64,
    /// Nanoseconds per reported sphere (`None` without hits).
    pub ns_per_hit: Option<f64>,
    /// Spheres reported in one pass.
    pub hits: u64,
    /// Queries in one pass.
    pub queries: usize,
}

impl Timing {
    fn from_passes(mut passes_s: Vec<f64>, queries: usize, hits: u64) -> Timing {
        let mut sorted = passes_s.clone();
        sorted.sort_by(f64::total_cmp);
        let m = sorted.len();
        let median_s = if m == 0 {
            0.0
        } else if m % 2 == 1 {
            sorted[m / 2]
        } else {
            0.5 * (sorted[m / 2 - 1] + sorted[m / 2])
        };
        passes_s.shrink_to_fit();
        let ns = median_s * 1e9;
        Timing {
            passes_s,
            median_s,
            mqueries_per_s: if median_s > 0.0 {
                queries as f64 / median_s / 1e6
            } else {
                0.0
            },
            ns_per_query: ns / queries.max(1) as f64,
            ns_per_hit: (hits > 0).then(|| ns / hits as f64),
            hits,
            queries,
        }
    }
}

/// The `threads`-thread measurement of the coherent stream.
#[derive(Clone, Debug, Serialize)]
pub struct Scaling {
    /// Threads.
    pub threads: usize,
    /// Timing on that many threads.
    pub timing: Timing,
    /// Throughput on `threads` threads over throughput on one thread.
    pub speedup: f64,
}

/// Query counters of the counting pass.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Counts {
    /// Nodes, cells or table probes visited (for `kiddo`: queries).
    pub visited: u64,
    /// Spheres tested (for `kiddo`: candidates within the largest radius).
    pub tested: u64,
    /// Spheres reported.
    pub hits: u64,
}

impl From<QueryCounts> for Counts {
    fn from(c: QueryCounts) -> Self {
        Counts {
            visited: c.visited,
            tested: c.tested,
            hits: c.hits,
        }
    }
}

/// Throughput ratios (this row over another), coherent and shuffled.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Ratio {
    /// Over the other's coherent throughput.
    pub coherent: f64,
    /// Over the other's shuffled throughput.
    pub shuffled: f64,
}

/// One row of a query table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// Contender name.
    pub structure: Contender,
    /// Median build, milliseconds.
    pub build_ms: f64,
    /// Bytes held by the structure.
    pub bytes: usize,
    /// Bytes per sphere.
    pub bytes_per_sphere: f64,
    /// Coherent order, one thread.
    pub coherent: Timing,
    /// Shuffled order, one thread.
    pub shuffled: Timing,
    /// Coherent order on `threads` threads, when more than one.
    pub scaling: Option<Scaling>,
    /// Counting pass over the coherent stream.
    pub counts: Counts,
    /// Spheres tested per reported sphere.
    pub tests_per_hit: Option<f64>,
    /// Spheres reported per query.
    pub hits_per_query: f64,
    /// Queries timed: the whole stream, or an evenly spread subset when a pass over the
    /// whole stream would exceed the pass budget.
    pub timed_queries: usize,
    /// Throughput over `kdtree`'s (when `kdtree` is in the table).
    pub vs_kdtree: Option<Ratio>,
    /// The fastest other row (coherent order).
    pub best_other: Option<Contender>,
    /// Throughput over the best other row's.
    pub vs_best_other: Option<Ratio>,
}

/// One table: every contender on one query type.
#[derive(Clone, Debug, Serialize)]
pub struct QueryTable {
    /// Query type.
    pub query: QueryType,
    /// Target segment length (world units), for segment tables.
    pub length: Option<f32>,
    /// Queries per stream.
    pub queries: usize,
    /// Rows in contender order.
    pub rows: Vec<Row>,
}

/// What a structure reports about itself.
#[derive(Clone, Debug, Serialize)]
pub struct StructureInfo {
    /// Contender.
    pub structure: Contender,
    /// Median build wall time, milliseconds.
    pub build_ms: f64,
    /// Every build's wall time, milliseconds.
    pub builds_ms: Vec<f64>,
    /// The structure's own build time (excluding validation), milliseconds.
    pub reported_build_ms: f64,
    /// Bytes held.
    pub bytes: usize,
    /// Tree depth (0 when not a tree).
    pub depth: u32,
    /// Nodes, cells or entries.
    pub nodes: usize,
    /// Structure-specific facts.
    pub details: Vec<(String, String)>,
    /// The build options used, in one line ([`BenchConfig::options_summary`]).
    pub options: String,
}

/// One difference found by `verify`.
#[derive(Clone, Debug, Serialize)]
pub struct Mismatch {
    /// Contender.
    pub structure: Contender,
    /// Query type.
    pub query: QueryType,
    /// Position of the query in the coherent stream.
    pub query_index: usize,
    /// What differs.
    pub detail: String,
}

/// Result of `verify`.
#[derive(Clone, Debug, Default, Serialize)]
pub struct VerifyReport {
    /// `(contender, query type, queries checked)`.
    pub checked: Vec<(Contender, QueryType, usize)>,
    /// Total mismatching queries.
    pub mismatches: usize,
    /// The first mismatches (at most 10 per contender and query type).
    pub examples: Vec<Mismatch>,
}

impl VerifyReport {
    /// True when nothing differed.
    pub fn passed(&self) -> bool {
        self.mismatches == 0
    }
}

/// The machine and time of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    /// CPU model (from `/proc/cpuinfo` where available).
    pub cpu: String,
    /// Logical cores available to the process.
    pub cores: usize,
    /// Operating system and architecture.
    pub os: String,
    /// Seconds since 1970-01-01 UTC.
    pub unix_time: u64,
    /// Date (UTC) as `YYYY-MM-DD`.
    pub date: String,
}

impl Machine {
    /// Describes this machine now.
    pub fn detect() -> Machine {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split(':').nth(1))
                    .map(|m| m.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let unix_time = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        Machine {
            cpu,
            cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            os: format!("{} {}", std::env::consts::OS, std::env::consts::ARCH),
            unix_time,
            date: civil_date(unix_time),
        }
    }
}

/// `YYYY-MM-DD` of a Unix time (Howard Hinnant's days-to-civil).
fn civil_date(unix: u64) -> String {
    let z = (unix / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

/// Settings of a run, as reported.
#[derive(Clone, Debug, Serialize)]
pub struct Settings {
    /// Queries per stream.
    pub queries: usize,
    /// Timed passes per measurement.
    pub repeat: usize,
    /// Builds per structure.
    pub build_repeat: usize,
    /// Threads of the scaling measurement.
    pub threads: usize,
    /// Seed of the query streams.
    pub seed: u64,
    /// Query order of the coherent streams.
    pub query_order: String,
    /// Seconds one timed pass may take before the contender is timed on a subset.
    pub pass_budget_s: f64,
    /// True when every structure was built with the same options (`--shared-options`),
    /// false when each used [`BuildOptions::tuned`].
    pub shared_options: bool,
    /// `(structure, options in one line)` for every contender.
    pub options: Vec<(String, String)>,
}

/// Everything `hashbeam bench` measured.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Crate version.
    pub version: String,
    /// Machine and date.
    pub machine: Machine,
    /// The spheres.
    pub data: DataInfo,
    /// Run settings.
    pub settings: Settings,
    /// The query streams.
    pub streams: StreamInfo,
    /// Per contender.
    pub structures: Vec<StructureInfo>,
    /// One table per query type.
    pub tables: Vec<QueryTable>,
    /// Verification, when asked for.
    pub verify: Option<VerifyReport>,
    /// Skipped contenders and anomalies.
    pub notes: Vec<String>,
}

/// Rayon pool of `threads` threads.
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

/// True when `e` says the structure is not part of this build of the crate.
fn not_built(e: &IndexError) -> bool {
    matches!(e, IndexError::Option { option: "kind", .. })
}

/// Builds `c` `repeat` times in `pool`; the last build and every wall time (ms).
///
/// # Errors
/// The structure's build error.
pub fn build(
    c: Contender,
    spheres: &[Sphere],
    opts: &BuildOptions,
    repeat: usize,
    pool: &rayon::ThreadPool,
) -> std::result::Result<(Built, Vec<f64>), IndexError> {
    let mut times = Vec::new();
    let mut once = || -> std::result::Result<Built, IndexError> {
        let t0 = Instant::now();
        let b = pool.install(|| match c {
            Contender::Index(k) => Index::build(k, spheres, opts).map(Built::Index),
            Contender::Kiddo => KiddoPoints::build(spheres).map(Built::Kiddo),
        })?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        Ok(b)
    };
    let mut last = once()?;
    for _ in 1..repeat {
        // the previous build is dropped first: one structure in memory at a time
        drop(last);
        last = once()?;
    }
    Ok((last, times))
}

/// Queries per work item of a multi-threaded pass: one 16 x 16 tile of a camera
/// stream. Splitting a tile-ordered stream into `threads` contiguous halves instead
/// leaves the threads with unequal work (one half of the image holds more of the data),
/// which measured the split, not the structure (1.2x to 1.5x on 2 threads for every
/// structure alike on clustered segment streams).
pub const PAR_CHUNK: usize = 256;

/// One pass over `queries` in `pool`: seconds, hits. One thread runs the queries in
/// order; more threads take chunks of [`PAR_CHUNK`] consecutive queries by work
/// stealing.
fn pass<Q: Sync>(
    pool: &rayon::ThreadPool,
    queries: &[Q],
    threads: usize,
    one: &(impl Fn(&Q) -> (u64, u64) + Sync),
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
                    let (a, b) = one(q);
                    (h + a, s.wrapping_add(b))
                })
            })
            .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1.wrapping_add(b.1)))
    });
    let t = t0.elapsed().as_secs_f64();
    black_box(check);
    (t, hits)
}

/// `repeat` passes after one warm-up pass.
fn timed<Q: Sync>(
    pool: &rayon::ThreadPool,
    queries: &[Q],
    threads: usize,
    repeat: usize,
    one: &(impl Fn(&Q) -> (u64, u64) + Sync),
) -> Timing {
    let (_, hits) = pass(pool, queries, threads, one);
    let passes: Vec<f64> = (0..repeat.max(1))
        .map(|_| pass(pool, queries, threads, one).0)
        .collect();
    Timing::from_passes(passes, queries.len(), hits)
}

#[inline(always)]
fn point_query(b: &Built, p: Vec3) -> (u64, u64) {
    let (mut n, mut s) = (0u64, 0u64);
    match b {
        Built::Index(ix) => ix.covering(p, |i| {
            n += 1;
            s = s.wrapping_add(i as u64);
        }),
        Built::Kiddo(k) => k.covering(p, |i| {
            n += 1;
            s = s.wrapping_add(i as u64);
        }),
    }
    (n, s)
}

#[inline(always)]
fn segment_query(ix: &Index, q: &SegmentQuery) -> (u64, u64) {
    let (mut n, mut s) = (0u64, 0u64);
    ix.crossing(q.origin, q.dir, q.t_min, q.t_max, |h| {
        n += 1;
        s = s
            .wrapping_add(h.index as u64)
            .wrapping_add((h.t_proj.to_bits() ^ h.dist_sq.to_bits()) as u64);
    });
    (n, s)
}

/// The measurements of one contender on one query type (`None` when it does not
/// answer that query).
struct Measured {
    coherent: Timing,
    shuffled: Timing,
    scaling: Option<Scaling>,
    counts: Counts,
    /// Queries timed (fewer than the stream when sampled to fit the pass budget).
    timed_queries: usize,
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

/// Queries of a probe pass.
const PROBE: usize = 256;

/// The stride that keeps one pass over `queries` within `budget_s` seconds (1 when it
/// fits), estimated from a pass over `PROBE` evenly spread queries (run twice: the
/// second, warm, is used).
fn sample_stride<Q: Sync + Clone>(
    pool: &rayon::ThreadPool,
    queries: &[Q],
    one: &(impl Fn(&Q) -> (u64, u64) + Sync),
    budget_s: f64,
) -> usize {
    if queries.len() <= PROBE || budget_s.is_nan() || budget_s <= 0.0 {
        return 1;
    }
    let probe: Vec<Q> = subset(queries.len(), PROBE)
        .map(|i| queries[i].clone())
        .collect();
    pass(pool, &probe, 1, one);
    let (t, _) = pass(pool, &probe, 1, one);
    let estimate = t * queries.len() as f64 / probe.len() as f64;
    if estimate <= budget_s {
        1
    } else {
        ((estimate / budget_s).ceil() as usize).min(queries.len())
    }
}

/// Every `stride`-th query (all of them for stride 1).
fn strided<Q: Clone>(queries: &[Q], stride: usize) -> Vec<Q> {
    queries.iter().step_by(stride.max(1)).cloned().collect()
}

fn measure_stream<Q: Sync + Clone>(
    pools: &Pools,
    coherent: &[Q],
    shuffled: &[Q],
    repeat: usize,
    budget_s: f64,
    one: &(impl Fn(&Q) -> (u64, u64) + Sync),
    count: impl Fn(&[Q]) -> QueryCounts,
) -> Measured {
    let stride = sample_stride(&pools.one, coherent, one, budget_s);
    let (coherent, shuffled) = if stride > 1 {
        // evenly spread over the coherent order; a random sample of the shuffled one
        let c = strided(coherent, stride);
        let s = shuffled[..c.len()].to_vec();
        (std::borrow::Cow::Owned(c), std::borrow::Cow::Owned(s))
    } else {
        (
            std::borrow::Cow::Borrowed(coherent),
            std::borrow::Cow::Borrowed(shuffled),
        )
    };
    let c = timed(&pools.one, &coherent, 1, repeat, one);
    let s = timed(&pools.one, &shuffled, 1, repeat, one);
    let scaling = pools.many.as_ref().map(|(n, p)| {
        let t = timed(p, &coherent, *n, repeat, one);
        Scaling {
            threads: *n,
            speedup: if t.median_s > 0.0 {
                c.median_s / t.median_s
            } else {
                0.0
            },
            timing: t,
        }
    });
    Measured {
        coherent: c,
        shuffled: s,
        scaling,
        counts: count(&coherent).into(),
        timed_queries: coherent.len(),
    }
}

fn measure(
    b: &Built,
    q: QueryType,
    streams: &QueryStreams,
    pools: &Pools,
    repeat: usize,
    budget_s: f64,
) -> Option<Measured> {
    match q {
        QueryType::Point => {
            let st = &streams.points;
            let one = |p: &Vec3| point_query(b, *p);
            Some(measure_stream(
                pools,
                &st.coherent,
                &st.shuffled,
                repeat,
                budget_s,
                &one,
                |qs| {
                    let mut c = QueryCounts::default();
                    for p in qs {
                        match b {
                            Built::Index(ix) => ix.covering_counted(*p, &mut c, |_| {}),
                            Built::Kiddo(k) => k.covering_counted(*p, &mut c, |_| {}),
                        }
                    }
                    c
                },
            ))
        }
        QueryType::Segment(len) => {
            let Built::Index(ix) = b else { return None };
            let st = streams.segments(len);
            let one = |s: &SegmentQuery| segment_query(ix, s);
            Some(measure_stream(
                pools,
                &st.coherent,
                &st.shuffled,
                repeat,
                budget_s,
                &one,
                |qs| {
                    let mut c = QueryCounts::default();
                    for s in qs {
                        ix.crossing_counted(s.origin, s.dir, s.t_min, s.t_max, &mut c, |_| {});
                    }
                    c
                },
            ))
        }
    }
}

/// Evenly spread positions of `n` of `len` queries.
fn subset(len: usize, n: usize) -> impl Iterator<Item = usize> {
    let step = len.div_ceil(n.max(1)).max(1);
    (0..len).step_by(step)
}

/// The brute-force answers to an evenly spread subset of every stream, computed once
/// (in parallel) and compared with every contender's.
pub struct OracleAnswers {
    /// `(position in the coherent point stream, sorted indices)`.
    points: Vec<(usize, Vec<u32>)>,
    /// Per segment length: `(position, hits sorted by index)`.
    segments: [Vec<(usize, Vec<crate::index::CrossingHit>)>; 3],
}

impl OracleAnswers {
    /// Answers of `oracle` on up to `n` queries per stream.
    pub fn compute(oracle: &Index, streams: &QueryStreams, n: usize) -> OracleAnswers {
        let pts = &streams.points.coherent;
        let idx: Vec<usize> = subset(pts.len(), n).collect();
        let points = idx
            .par_iter()
            .map(|&i| (i, oracle.covering_vec(pts[i])))
            .collect();
        let segments = SegmentLength::ALL.map(|len| {
            let segs = &streams.segments(len).coherent;
            let idx: Vec<usize> = subset(segs.len(), n).collect();
            idx.par_iter()
                .map(|&i| {
                    let s = segs[i];
                    (i, oracle.crossing_vec(s.origin, s.dir, s.t_min, s.t_max))
                })
                .collect()
        });
        OracleAnswers { points, segments }
    }
}

/// Checks `b` against the oracle's answers; adds to `report`.
pub fn verify_against(
    c: Contender,
    b: &Built,
    oracle: &OracleAnswers,
    streams: &QueryStreams,
    report: &mut VerifyReport,
) {
    for q in QueryType::ALL {
        let mut checked = 0;
        let mut bad = 0;
        let note = |report: &mut VerifyReport, i: usize, detail: String, bad: &mut usize| {
            *bad += 1;
            report.mismatches += 1;
            if *bad <= 10 {
                report.examples.push(Mismatch {
                    structure: c,
                    query: q,
                    query_index: i,
                    detail,
                });
            }
        };
        match q {
            QueryType::Point => {
                let pts = &streams.points.coherent;
                for (i, want) in &oracle.points {
                    let got = match b {
                        Built::Index(ix) => ix.covering_vec(pts[*i]),
                        Built::Kiddo(k) => k.covering_vec(pts[*i]),
                    };
                    if let Err(d) = compare_covering(want, &got) {
                        note(report, *i, d, &mut bad);
                    }
                    checked += 1;
                }
            }
            QueryType::Segment(len) => {
                let Built::Index(ix) = b else { continue };
                let segs = &streams.segments(len).coherent;
                for (i, want) in &oracle.segments[len as usize] {
                    let s = segs[*i];
                    let got = ix.crossing_vec(s.origin, s.dir, s.t_min, s.t_max);
                    if let Err(d) = compare_crossing(want, &got) {
                        note(report, *i, d, &mut bad);
                    }
                    checked += 1;
                }
            }
        }
        report.checked.push((c, q, checked));
    }
}

fn stats_info(c: Contender, b: &Built, builds_ms: Vec<f64>, options: String) -> StructureInfo {
    let med = Timing::from_passes(builds_ms.iter().map(|m| m / 1e3).collect(), 1, 0).median_s * 1e3;
    match b {
        Built::Index(ix) => {
            let s: &IndexStats = ix.stats();
            StructureInfo {
                structure: c,
                build_ms: med,
                builds_ms,
                reported_build_ms: s.build_time.as_secs_f64() * 1e3,
                bytes: s.bytes,
                depth: s.depth,
                nodes: s.nodes,
                details: s
                    .details
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.clone()))
                    .collect(),
                options,
            }
        }
        Built::Kiddo(k) => StructureInfo {
            structure: c,
            build_ms: med,
            builds_ms,
            reported_build_ms: k.build_time().as_secs_f64() * 1e3,
            bytes: k.bytes(),
            depth: 0,
            nodes: 0,
            details: vec![(
                "bytes".into(),
                "lower bound: kiddo's leaf arena padding is not visible".into(),
            )],
            options,
        },
    }
}

/// Runs the whole benchmark on `spheres`. `progress` receives one line per step.
///
/// # Errors
/// Bad settings (zero queries or repeats, a thread pool that cannot start), a build
/// error, or an explicitly requested structure that this version does not build.
pub fn run_bench(
    spheres: &[Sphere],
    data: DataInfo,
    cfg: &BenchConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<BenchReport> {
    check_config(cfg)?;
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
    let mut measured: Vec<(Contender, Vec<Option<Measured>>)> = Vec::new();
    let mut verify = cfg.verify.then(VerifyReport::default);
    for &c in &cfg.contenders {
        progress(&format!("{c}: building ({} x)", cfg.build_repeat));
        let opts = cfg.options_for(c);
        let (b, builds) = match build(c, spheres, &opts, cfg.build_repeat, pools.largest()) {
            Ok(x) => x,
            Err(e) if not_built(&e) && !cfg.explicit => {
                notes.push(format!(
                    "{c}: not built by this version of hashbeam (skipped)"
                ));
                continue;
            }
            Err(e) if not_built(&e) => {
                return Err(Error::Argument {
                    arg: "--index".into(),
                    expected: "structures this version builds".into(),
                    found: format!("`{c}` ({e})"),
                });
            }
            Err(e) => return Err(e.into()),
        };
        let info = stats_info(c, &b, builds, cfg.options_summary(c));
        progress(&format!(
            "{c}: built in {:.1} ms, {:.1} MB",
            info.build_ms,
            info.bytes as f64 / 1e6
        ));
        infos.push(info);
        let mut per_query = Vec::new();
        for q in QueryType::ALL {
            if matches!((c, q), (Contender::Kiddo, QueryType::Segment(_))) {
                per_query.push(None);
                continue;
            }
            progress(&format!("{c}: {q} queries"));
            per_query.push(measure(
                &b,
                q,
                &streams,
                &pools,
                cfg.repeat,
                cfg.pass_budget_s,
            ));
        }
        if let (Some(oracle), Some(v)) = (&oracle, verify.as_mut()) {
            progress(&format!("{c}: verifying against brute force"));
            verify_against(c, &b, oracle, &streams, v);
        }
        measured.push((c, per_query));
    }
    let tables = assemble_tables(
        &streams,
        &infos,
        measured,
        spheres.len(),
        cfg.queries,
        &mut notes,
    );
    Ok(BenchReport {
        version: env!("CARGO_PKG_VERSION").into(),
        machine: Machine::detect(),
        data,
        settings: Settings {
            queries: cfg.queries,
            repeat: cfg.repeat,
            build_repeat: cfg.build_repeat,
            threads: cfg.threads,
            seed: cfg.seed,
            query_order: "points in Morton order, segments in 16x16 tile order; shuffled: a keyed random permutation".into(),
            pass_budget_s: cfg.pass_budget_s,
            shared_options: cfg.shared_options,
            options: cfg
                .contenders
                .iter()
                .map(|&c| (c.to_string(), cfg.options_summary(c)))
                .collect(),
        },
        streams: streams.info.clone(),
        structures: infos,
        tables,
        verify,
        notes,
    })
}

fn check_config(cfg: &BenchConfig) -> Result<()> {
    let arg = |arg: &str, expected: &str, found: usize| Error::Argument {
        arg: arg.into(),
        expected: expected.into(),
        found: found.to_string(),
    };
    if cfg.queries == 0 {
        return Err(arg("--queries", "at least 1", 0));
    }
    if cfg.repeat < 5 {
        return Err(arg(
            "--repeat",
            "at least 5 (the median of at least 5 passes)",
            cfg.repeat,
        ));
    }
    if cfg.threads == 0 {
        return Err(arg("--threads", "at least 1", 0));
    }
    if !cfg.pass_budget_s.is_finite() || cfg.pass_budget_s <= 0.0 {
        return Err(Error::Argument {
            arg: "--pass-budget".into(),
            expected: "a positive number of seconds".into(),
            found: cfg.pass_budget_s.to_string(),
        });
    }
    Ok(())
}

fn assemble_tables(
    streams: &QueryStreams,
    infos: &[StructureInfo],
    measured: Vec<(Contender, Vec<Option<Measured>>)>,
    n_spheres: usize,
    queries: usize,
    notes: &mut Vec<String>,
) -> Vec<QueryTable> {
    let mut tables = Vec::new();
    for (qi, q) in QueryType::ALL.into_iter().enumerate() {
        let mut rows: Vec<Row> = Vec::new();
        for ((c, per_query), info) in measured.iter().zip(infos) {
            let Some(m) = &per_query[qi] else { continue };
            rows.push(Row {
                structure: *c,
                build_ms: info.build_ms,
                bytes: info.bytes,
                bytes_per_sphere: info.bytes as f64 / n_spheres.max(1) as f64,
                coherent: m.coherent.clone(),
                shuffled: m.shuffled.clone(),
                scaling: m.scaling.clone(),
                counts: m.counts,
                tests_per_hit: (m.counts.hits > 0)
                    .then(|| m.counts.tested as f64 / m.counts.hits as f64),
                hits_per_query: m.coherent.hits as f64 / m.timed_queries.max(1) as f64,
                timed_queries: m.timed_queries,
                vs_kdtree: None,
                best_other: None,
                vs_best_other: None,
            });
        }
        // every structure reports the same set: the hit totals must agree
        let full: Vec<&Row> = rows.iter().filter(|r| r.timed_queries == queries).collect();
        if let Some(first) = full.first() {
            for r in &full[1..] {
                if r.coherent.hits != first.coherent.hits || r.counts.hits != r.coherent.hits {
                    notes.push(format!(
                        "{q}: {} reported {} hits ({} when counting), {} reported {}",
                        r.structure,
                        r.coherent.hits,
                        r.counts.hits,
                        first.structure,
                        first.coherent.hits
                    ));
                }
            }
        }
        let ratio = |a: &Row, b: &Row| Ratio {
            coherent: a.coherent.mqueries_per_s / b.coherent.mqueries_per_s,
            shuffled: a.shuffled.mqueries_per_s / b.shuffled.mqueries_per_s,
        };
        let kd = rows
            .iter()
            .position(|r| r.structure == Contender::Index(IndexKind::Kdtree));
        for i in 0..rows.len() {
            let vs_kd = kd.map(|k| ratio(&rows[i], &rows[k]));
            let best = (0..rows.len()).filter(|&j| j != i).max_by(|&a, &b| {
                rows[a]
                    .coherent
                    .mqueries_per_s
                    .total_cmp(&rows[b].coherent.mqueries_per_s)
            });
            let vs_best = best.map(|j| ratio(&rows[i], &rows[j]));
            rows[i].vs_kdtree = vs_kd;
            rows[i].best_other = best.map(|j| rows[j].structure);
            rows[i].vs_best_other = vs_best;
        }
        tables.push(QueryTable {
            query: q,
            length: match q {
                QueryType::Point => None,
                QueryType::Segment(l) => Some(streams.info.lengths[l as usize]),
            },
            queries,
            rows,
        });
    }
    tables
}

/// What the scale mode holds fixed as the size grows.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Fixed {
    /// The datasets as generated: the unit cube, radii from density (shrinking as
    /// N^-1/3), so the spheres per query stay about constant.
    Extent,
    /// Coordinates and radii scaled by (N / N_0)^(1/3): the photon density and the radii
    /// stay constant and the extent grows.
    Density,
}

impl Fixed {
    /// One line saying what is held fixed.
    pub fn describe(self) -> &'static str {
        match self {
            Fixed::Extent => {
                "fixed extent: the unit cube at every size; radii from density shrink as N^-1/3, \
                 so points and short segments meet about the same number of spheres at every N \
                 (quarter and whole segments: ~N^1/3 more)"
            }
            Fixed::Density => {
                "fixed density: coordinates and radii scaled by (N/N0)^1/3, so photons per unit \
                 volume and radii are those of the smallest size; points and short segments meet \
                 the same number of spheres, quarter and whole segments grow with the extent"
            }
        }
    }
}

/// One point of the scale mode.
#[derive(Clone, Debug, Serialize)]
pub struct ScaleRow {
    /// Contender.
    pub structure: Contender,
    /// Spheres.
    pub size: usize,
    /// Median build, milliseconds.
    pub build_ms: f64,
    /// Bytes held.
    pub bytes: usize,
    /// Median ns per query for point, short, quarter, whole (coherent order, one
    /// thread); `None` where the contender does not answer the query.
    pub ns_per_query: [Option<f64>; 4],
    /// Spheres reported per query, same order.
    pub hits_per_query: [Option<f64>; 4],
}

/// Everything the scale mode measured.
#[derive(Clone, Debug, Serialize)]
pub struct ScaleReport {
    /// Crate version.
    pub version: String,
    /// Machine and date.
    pub machine: Machine,
    /// Dataset name.
    pub dataset: String,
    /// What is held fixed.
    pub fixed: Fixed,
    /// Explanation of `fixed`.
    pub fixed_means: String,
    /// Sizes, ascending.
    pub sizes: Vec<usize>,
    /// Run settings.
    pub settings: Settings,
    /// Rows (contender-major).
    pub rows: Vec<ScaleRow>,
    /// Verification, when asked for.
    pub verify: Option<VerifyReport>,
    /// Skipped contenders and anomalies.
    pub notes: Vec<String>,
}

/// Scales coordinates and radii by `s`.
pub fn scaled(spheres: &[Sphere], s: f32) -> Vec<Sphere> {
    spheres
        .iter()
        .map(|x| Sphere::new(x.center * s, x.radius * s))
        .collect()
}

/// Runs the scale mode: `generate(n)` for each size, every contender, coherent streams.
///
/// # Errors
/// As [`run_bench`].
pub fn run_scale(
    dataset: &str,
    generate: &dyn Fn(usize) -> Vec<Sphere>,
    sizes: &[usize],
    fixed: Fixed,
    cfg: &BenchConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<ScaleReport> {
    check_config(cfg)?;
    let pools = Pools::new(1)?;
    let build_pool = pool(cfg.threads)?;
    let n0 = sizes.first().copied().unwrap_or(1).max(1);
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    let mut verify = cfg.verify.then(VerifyReport::default);
    for &n in sizes {
        progress(&format!("N = {n}: generating {dataset}"));
        let mut spheres = generate(n);
        if fixed == Fixed::Density {
            spheres = scaled(&spheres, (n as f64 / n0 as f64).cbrt() as f32);
        }
        let streams = QueryStreams::generate(&spheres, cfg.queries, cfg.seed);
        let oracle = if cfg.verify {
            progress(&format!("N = {n}: brute-force answers for --verify"));
            let brute = Index::build(IndexKind::Brute, &spheres, &cfg.build)?;
            Some(
                build_pool.install(|| OracleAnswers::compute(&brute, &streams, cfg.verify_queries)),
            )
        } else {
            None
        };
        for &c in &cfg.contenders {
            progress(&format!("N = {n}: {c}: building"));
            let opts = cfg.options_for(c);
            let (b, builds) = match build(c, &spheres, &opts, cfg.build_repeat, &build_pool) {
                Ok(x) => x,
                Err(e) if not_built(&e) && !cfg.explicit => {
                    let note = format!("{c}: not built by this version of hashbeam (skipped)");
                    if !notes.contains(&note) {
                        notes.push(note);
                    }
                    continue;
                }
                Err(e) if not_built(&e) => {
                    return Err(Error::Argument {
                        arg: "--index".into(),
                        expected: "structures this version builds".into(),
                        found: format!("`{c}` ({e})"),
                    });
                }
                Err(e) => return Err(e.into()),
            };
            let info = stats_info(c, &b, builds, cfg.options_summary(c));
            let mut ns = [None; 4];
            let mut hits = [None; 4];
            for (qi, q) in QueryType::ALL.into_iter().enumerate() {
                progress(&format!("N = {n}: {c}: {q} queries"));
                let t = match (q, &b) {
                    (QueryType::Point, _) => {
                        let one = |p: &Vec3| point_query(&b, *p);
                        timed(&pools.one, &streams.points.coherent, 1, cfg.repeat, &one)
                    }
                    (QueryType::Segment(len), Built::Index(ix)) => {
                        let one = |s: &SegmentQuery| segment_query(ix, s);
                        timed(
                            &pools.one,
                            &streams.segments(len).coherent,
                            1,
                            cfg.repeat,
                            &one,
                        )
                    }
                    (QueryType::Segment(_), Built::Kiddo(_)) => continue,
                };
                ns[qi] = Some(t.ns_per_query);
                hits[qi] = Some(t.hits as f64 / t.queries.max(1) as f64);
                if t.queries < cfg.queries {
                    notes.push(format!(
                        "N = {n}: {c}: {q} timed on {} of {} queries, evenly spread (pass budget {} s)",
                        t.queries, cfg.queries, cfg.pass_budget_s
                    ));
                }
            }
            if let (Some(oracle), Some(v)) = (&oracle, verify.as_mut()) {
                progress(&format!("N = {n}: {c}: verifying"));
                verify_against(c, &b, oracle, &streams, v);
            }
            rows.push(ScaleRow {
                structure: c,
                size: n,
                build_ms: info.build_ms,
                bytes: info.bytes,
                ns_per_query: ns,
                hits_per_query: hits,
            });
        }
    }
    rows.sort_by_key(|r| {
        (
            cfg.contenders.iter().position(|c| *c == r.structure),
            r.size,
        )
    });
    Ok(ScaleReport {
        version: env!("CARGO_PKG_VERSION").into(),
        machine: Machine::detect(),
        dataset: dataset.into(),
        fixed,
        fixed_means: fixed.describe().into(),
        sizes: sizes.to_vec(),
        settings: Settings {
            queries: cfg.queries,
            repeat: cfg.repeat,
            build_repeat: cfg.build_repeat,
            threads: 1,
            seed: cfg.seed,
            query_order: "coherent only: points in Morton order, segments in 16x16 tile order"
                .into(),
            pass_budget_s: cfg.pass_budget_s,
            shared_options: cfg.shared_options,
            options: cfg
                .contenders
                .iter()
                .map(|&c| (c.to_string(), cfg.options_summary(c)))
                .collect(),
        },
        rows,
        verify,
        notes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::index::DensityRadius;

    #[test]
    fn dates() {
        assert_eq!(civil_date(0), "1970-01-01");
        assert_eq!(civil_date(951_782_400), "2000-02-29");
        assert_eq!(civil_date(1_700_000_000), "2023-11-14");
    }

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
    fn contender_lists() {
        assert_eq!(
            Contender::parse_list("kiddo, kdtree,kiddo").unwrap(),
            vec![Contender::Kiddo, Contender::Index(IndexKind::Kdtree)]
        );
        assert_eq!(Contender::parse_list("all").unwrap().len(), 6);
        let e = Contender::parse_list("kdtree,octree")
            .unwrap_err()
            .to_string();
        assert!(e.contains("octree") && e.contains(CONTENDER_NAMES), "{e}");
        assert!(Contender::parse_list(" , ").is_err());
        assert!(
            !Contender::default_list(1_000_000, 100_000)
                .contains(&Contender::Index(IndexKind::Brute))
        );
        assert!(
            Contender::default_list(20_000, 2_000).contains(&Contender::Index(IndexKind::Brute))
        );
    }

    #[test]
    fn verify_passes_on_brute_and_catches_a_wrong_structure() {
        use crate::datasets::Dataset;
        let spheres = Dataset::Uniform.generate(3000, 1);
        let streams = QueryStreams::generate(&spheres, 400, 1);
        let opts = BuildOptions::default();
        let oracle = Index::build(IndexKind::Brute, &spheres, &opts).unwrap();
        let oracle = OracleAnswers::compute(&oracle, &streams, 100);
        let brute = Contender::Index(IndexKind::Brute);
        let mut r = VerifyReport::default();
        let same = Built::Index(Index::build(IndexKind::Brute, &spheres, &opts).unwrap());
        verify_against(brute, &same, &oracle, &streams, &mut r);
        let kiddo = Built::Kiddo(KiddoPoints::build(&spheres).unwrap());
        verify_against(Contender::Kiddo, &kiddo, &oracle, &streams, &mut r);
        assert!(r.passed(), "{:?}", r.examples);
        // brute: 4 query types of 100 queries; kiddo: points only
        let total: usize = r.checked.iter().map(|c| c.2).sum();
        assert_eq!(total, 5 * 100);

        // an index over slightly smaller radii is a structure that misses spheres
        let shrunk: Vec<Sphere> = spheres
            .iter()
            .map(|s| Sphere::new(s.center, s.radius * 0.97))
            .collect();
        let wrong = Built::Index(Index::build(IndexKind::Brute, &shrunk, &opts).unwrap());
        let mut r = VerifyReport::default();
        verify_against(brute, &wrong, &oracle, &streams, &mut r);
        assert!(!r.passed());
        assert!(r.mismatches > 50, "only {} mismatches", r.mismatches);
        assert!(r.examples.iter().all(|m| m.detail.contains("missing")));
        assert!(r.examples.len() <= 40);
        // every query type is caught
        for q in QueryType::ALL {
            assert!(r.examples.iter().any(|m| m.query == q), "{q} not caught");
        }
    }

    #[test]
    fn median_of_passes() {
        let t = Timing::from_passes(vec![3.0, 1.0, 2.0, 9.0, 4.0], 10, 5);
        assert_eq!(t.median_s, 3.0);
        assert_eq!(t.ns_per_hit, Some(3e9 / 5.0));
        let t = Timing::from_passes(vec![4.0, 1.0], 2, 0);
        assert_eq!(t.median_s, 2.5);
        assert_eq!(t.ns_per_hit, None);
    }
}
