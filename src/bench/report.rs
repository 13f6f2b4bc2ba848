//! What `hashbeam bench` reports: the figures of every table (and the JSON report), the
//! machine and settings of a run, and the assembly of the per-round measurements into
//! tables with their interleaved ratios.

use super::contenders::{Contender, QueryType};
use super::streams::{QueryStreams, StreamInfo};
use super::verify::VerifyReport;
use crate::index::{IndexKind, QueryCounts};
use serde::Serialize;

/// The median of `v` (the mean of the middle two for an even count; 0 when empty;
/// NaNs sort last).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len();
    match m {
        0 => 0.0,
        _ if m % 2 == 1 => s[m / 2],
        _ => 0.5 * (s[m / 2 - 1] + s[m / 2]),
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

/// The timing of one stream over the interleaved rounds.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// Wall time of the pass of every round, seconds, in round order.
    pub passes_s: Vec<f64>,
    /// Median pass, seconds.
    pub median_s: f64,
    /// Million queries per second (at the median).
    pub mqueries_per_s: f64,
    /// Slowest round's throughput, million queries per second.
    pub min_mqueries_per_s: f64,
    /// Fastest round's throughput, million queries per second.
    pub max_mqueries_per_s: f64,
    /// Half the range of the per-round throughputs over the median, percent (the
    /// tables' `spread ±x%`).
    pub spread_pct: f64,
    /// Nanoseconds per query (at the median).
    pub ns_per_query: f64,
    /// Nanoseconds per reported sphere (`None` without hits).
    pub ns_per_hit: Option<f64>,
    /// Spheres reported in one pass.
    pub hits: u64,
    /// Queries in one pass.
    pub queries: usize,
}

impl Timing {
    /// The timing of `passes_s` (one per round) over `queries` queries reporting `hits`.
    pub fn from_passes(passes_s: Vec<f64>, queries: usize, hits: u64) -> Timing {
        let median_s = median(&passes_s);
        let per_s = |t: f64| {
            if t > 0.0 {
                queries as f64 / t / 1e6
            } else {
                0.0
            }
        };
        let (fast, slow) = passes_s
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), &t| {
                (lo.min(t), hi.max(t))
            });
        let mqueries_per_s = per_s(median_s);
        let (min_mq, max_mq) = if passes_s.is_empty() {
            (0.0, 0.0)
        } else {
            (per_s(slow), per_s(fast))
        };
        let ns = median_s * 1e9;
        Timing {
            median_s,
            mqueries_per_s,
            min_mqueries_per_s: min_mq,
            max_mqueries_per_s: max_mq,
            spread_pct: if mqueries_per_s > 0.0 {
                50.0 * (max_mq - min_mq) / mqueries_per_s
            } else {
                0.0
            },
            ns_per_query: ns / queries.max(1) as f64,
            ns_per_hit: (hits > 0).then(|| ns / hits as f64),
            hits,
            queries,
            passes_s,
        }
    }

    /// The median over the rounds of this timing's throughput over `other`'s in the same
    /// round (both measured in the same rounds): robust to a load that changes from
    /// round to round, which moves both alike.
    pub fn ratio_over(&self, other: &Timing) -> f64 {
        let per_s = |t: &Timing, s: f64| t.queries as f64 / s;
        let r: Vec<f64> = self
            .passes_s
            .iter()
            .zip(&other.passes_s)
            .map(|(&a, &b)| per_s(self, a) / per_s(other, b))
            .collect();
        if r.is_empty() { f64::NAN } else { median(&r) }
    }
}

/// The `threads`-thread measurement of the coherent stream.
#[derive(Clone, Debug, Serialize)]
pub struct Scaling {
    /// Threads.
    pub threads: usize,
    /// Timing on that many threads.
    pub timing: Timing,
    /// Throughput on `threads` threads over throughput on one thread (median of the
    /// per-round ratios).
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

/// Throughput ratios (this row over another), coherent and shuffled: medians over the
/// rounds of the per-round ratios.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Ratio {
    /// Over the other's coherent throughput.
    pub coherent: f64,
    /// Over the other's shuffled throughput (`None` when not measured).
    pub shuffled: Option<f64>,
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
    pub shuffled: Option<Timing>,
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
    /// The fastest other row (coherent order, median throughput).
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
    /// The build options used, in one line (`BenchConfig::options_summary`).
    pub options: String,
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
    /// Load average over 1, 5 and 15 minutes at the start of the run (`uptime`'s, from
    /// `/proc/loadavg` where available).
    pub load_start: Option<[f64; 3]>,
    /// The same at the end of the run.
    pub load_end: Option<[f64; 3]>,
}

/// The 1, 5 and 15 minute load averages (`None` where `/proc/loadavg` is missing).
pub fn load_average() -> Option<[f64; 3]> {
    let s = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = s.split_whitespace().map(str::parse::<f64>);
    Some([it.next()?.ok()?, it.next()?.ok()?, it.next()?.ok()?])
}

impl Machine {
    /// Describes this machine now (`load_end` is left for the end of the run).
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
            load_start: load_average(),
            load_end: None,
        }
    }

    /// Records the load at the end of the run.
    pub fn finish(mut self) -> Machine {
        self.load_end = load_average();
        self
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
    /// Interleaved rounds: every contender times one pass of each stream per round.
    pub rounds: usize,
    /// Builds per structure.
    pub build_repeat: usize,
    /// Threads of the scaling measurement.
    pub threads: usize,
    /// Seed of the query streams.
    pub seed: u64,
    /// Query order of the coherent streams.
    pub query_order: String,
    /// How the passes of the contenders are ordered in time.
    pub timing_order: String,
    /// Seconds one timed pass may take before the contender is timed on a subset.
    pub pass_budget_s: f64,
    /// True when every structure was built with the same options (`--shared-options`),
    /// false when each used `BuildOptions::tuned`.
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

/// The measurements of one contender on one query type.
#[derive(Clone, Debug)]
pub struct Measured {
    /// Coherent order, one thread.
    pub coherent: Timing,
    /// Shuffled order, one thread (when measured).
    pub shuffled: Option<Timing>,
    /// Coherent order on several threads (when measured).
    pub threads: Option<(usize, Timing)>,
    /// The counting pass over the timed coherent queries.
    pub counts: Counts,
}

/// The table of query type `q`: one row per measured contender (in `measured` order),
/// with the hit totals cross-checked (a disagreement is a note) and the ratio columns.
pub fn assemble_table(
    q: QueryType,
    streams: &QueryStreams,
    infos: &[StructureInfo],
    measured: Vec<(Contender, Measured)>,
    n_spheres: usize,
    notes: &mut Vec<String>,
) -> QueryTable {
    let queries = match q {
        QueryType::Packet(_) => streams.points.coherent.len().div_ceil(crate::index::PACKET),
        _ => streams.points.coherent.len(),
    };
    let mut rows: Vec<Row> = Vec::new();
    for (c, m) in measured {
        let Some(info) = infos.iter().find(|i| i.structure == c) else {
            continue;
        };
        let timed_queries = m.coherent.queries;
        rows.push(Row {
            structure: c,
            build_ms: info.build_ms,
            bytes: info.bytes,
            bytes_per_sphere: info.bytes as f64 / n_spheres.max(1) as f64,
            scaling: m.threads.map(|(threads, timing)| Scaling {
                threads,
                speedup: timing.ratio_over(&m.coherent),
                timing,
            }),
            tests_per_hit: (m.counts.hits > 0)
                .then(|| m.counts.tested as f64 / m.counts.hits as f64),
            hits_per_query: m.coherent.hits as f64 / timed_queries.max(1) as f64,
            counts: m.counts,
            timed_queries,
            coherent: m.coherent,
            shuffled: m.shuffled,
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
        coherent: a.coherent.ratio_over(&b.coherent),
        shuffled: a
            .shuffled
            .as_ref()
            .zip(b.shuffled.as_ref())
            .map(|(x, y)| x.ratio_over(y)),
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
    QueryTable {
        query: q,
        length: q.length().map(|l| streams.info.lengths[l as usize]),
        queries,
        rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates() {
        assert_eq!(civil_date(0), "1970-01-01");
        assert_eq!(civil_date(951_782_400), "2000-02-29");
        assert_eq!(civil_date(1_700_000_000), "2023-11-14");
    }

    #[test]
    fn median_of_passes() {
        let t = Timing::from_passes(vec![3.0, 1.0, 2.0, 9.0, 4.0], 10, 5);
        assert_eq!(t.median_s, 3.0);
        assert_eq!(t.ns_per_hit, Some(3e9 / 5.0));
        // throughputs 10/9 .. 10/1 queries per s around 10/3 at the median
        assert!((t.max_mqueries_per_s - 10e-6).abs() < 1e-12);
        assert!((t.spread_pct - 50.0 * (10.0 - 10.0 / 9.0) / (10.0 / 3.0)).abs() < 1e-9);
        let t = Timing::from_passes(vec![4.0, 1.0], 2, 0);
        assert_eq!(t.median_s, 2.5);
        assert_eq!(t.ns_per_hit, None);
        let t = Timing::from_passes(vec![2.0; 3], 2, 1);
        assert_eq!(t.spread_pct, 0.0);
    }

    #[test]
    fn ratios_are_medians_of_per_round_ratios() {
        // round 2 ran under load that slowed both rows: its ratio is still 2
        let a = Timing::from_passes(vec![1.0, 1.0, 4.0, 1.0, 1.5], 10, 0);
        let b = Timing::from_passes(vec![2.0, 2.0, 8.0, 2.0, 2.0], 10, 0);
        assert_eq!(a.ratio_over(&b), 2.0);
        assert_eq!(b.ratio_over(&a), 0.5);
        // queries differ (a sampled row): throughput, not time, is compared
        let c = Timing::from_passes(vec![0.5; 5], 5, 0);
        assert_eq!(c.ratio_over(&b), 2.0);
        assert!(Timing::from_passes(vec![], 1, 0).ratio_over(&b).is_nan());
    }

    #[test]
    fn load_average_parses_where_available() {
        if std::path::Path::new("/proc/loadavg").exists() {
            let l = load_average().expect("loadavg");
            assert!(l.iter().all(|x| *x >= 0.0));
        }
    }
}
