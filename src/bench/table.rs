//! Plain-text tables of a [`BenchReport`] / [`ScaleReport`] (what `hashbeam bench`
//! prints; the JSON report holds the same figures and more).

use super::contenders::QueryType;
use super::report::{BenchReport, Machine, Ratio, Row, Settings, Timing};
use super::scale::ScaleReport;
use std::fmt::Write;

/// A table with a header row; columns right-aligned except the first.
struct Grid {
    rows: Vec<Vec<String>>,
}

impl Grid {
    fn new(header: &[&str]) -> Grid {
        Grid {
            rows: vec![header.iter().map(|s| s.to_string()).collect()],
        }
    }

    fn push(&mut self, row: Vec<String>) {
        self.rows.push(row);
    }

    fn render(&self, out: &mut String) {
        let cols = self.rows.iter().map(Vec::len).max().unwrap_or(0);
        let width: Vec<usize> = (0..cols)
            .map(|c| {
                self.rows
                    .iter()
                    .map(|r| r.get(c).map_or(0, |s| s.chars().count()))
                    .max()
                    .unwrap_or(0)
            })
            .collect();
        for (i, r) in self.rows.iter().enumerate() {
            let mut line = String::new();
            for (c, w) in width.iter().enumerate() {
                let cell = r.get(c).map_or("", String::as_str);
                if c == 0 {
                    let _ = write!(line, "{cell:<w$}");
                } else {
                    let _ = write!(line, "  {cell:>w$}");
                }
            }
            out.push_str(line.trim_end());
            out.push('\n');
            if i == 0 {
                let total: usize = width.iter().sum::<usize>() + 2 * width.len().saturating_sub(1);
                out.push_str(&"-".repeat(total));
                out.push('\n');
            }
        }
    }
}

/// A number with three significant digits (and no exponent below 1e6).
pub fn sig3(x: f64) -> String {
    if !x.is_finite() {
        return "-".into();
    }
    let a = x.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{x:.0}")
    } else if a >= 10.0 {
        format!("{x:.1}")
    } else if a >= 1.0 {
        format!("{x:.2}")
    } else if a >= 1e-4 {
        let decimals = (2.0 - a.log10().floor()) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{x:.2e}")
    }
}

fn opt(x: Option<f64>) -> String {
    x.map_or_else(|| "-".into(), sig3)
}

fn ratio(r: Option<Ratio>, coherent: bool) -> String {
    let x = r.and_then(|r| {
        if coherent {
            Some(r.coherent)
        } else {
            r.shuffled
        }
    });
    x.map_or_else(|| "-".into(), |x| format!("{}x", sig3(x)))
}

/// The spread cell of a timing: `±x%` (half the range of the rounds' throughput over
/// the median).
fn spread(t: Option<&Timing>) -> String {
    t.map_or_else(
        || "-".into(),
        |t| {
            if t.spread_pct < 9.95 {
                format!("±{:.1}%", t.spread_pct)
            } else {
                format!("±{:.0}%", t.spread_pct)
            }
        },
    )
}

/// `; load 1.02, 0.98, 0.87 -> 1.10, ...` (the 1, 5, 15 minute load averages at the
/// start and the end of the run), or nothing where unknown.
fn load(m: &Machine) -> String {
    let f = |l: &[f64; 3]| format!("{:.2}, {:.2}, {:.2}", l[0], l[1], l[2]);
    match (&m.load_start, &m.load_end) {
        (Some(a), Some(b)) => format!("; load average {} at start, {} at end", f(a), f(b)),
        (Some(a), None) => format!("; load average {} at start", f(a)),
        (None, _) => String::new(),
    }
}

fn title(q: QueryType, length: Option<f32>, mean: f32, queries: usize) -> String {
    match q {
        QueryType::Point => {
            format!("point queries (covering): {queries} points near stored photons")
        }
        QueryType::Segment(l) => format!(
            "segment queries (crossing), {}: {queries} camera segments, {}; mean length {}",
            l.name(),
            match l {
                super::streams::SegmentLength::Whole =>
                    "each the whole ray through the bounds".to_string(),
                _ => format!(
                    "length {} (the ray through the bounds where shorter)",
                    sig3(length.unwrap_or(0.0) as f64)
                ),
            },
            sig3(mean as f64)
        ),
        QueryType::Packet(l) => format!(
            "packet queries (crossing_packet), {}: {queries} packets of 8 consecutive segments \
             of the segment-{} stream (8 neighbouring pixels of a tile row; shuffled column: \
             packets of 8 shuffled segments); one query = one packet; mean length {}",
            l.name(),
            l.name(),
            sig3(mean as f64)
        ),
    }
}

/// The build options of every structure, one line each.
fn options_lines(out: &mut String, s: &Settings) {
    let _ = writeln!(
        out,
        "build options: {}",
        if s.shared_options {
            "one set for every structure (--shared-options)"
        } else {
            "tuned per structure (BuildOptions::tuned)"
        }
    );
    for (c, o) in &s.options {
        let _ = writeln!(out, "  {c:<9} {o}");
    }
}

/// The tables of a run, with a header naming the data, order, machine and date.
pub fn render(report: &BenchReport) -> String {
    let mut out = String::new();
    let m = &report.machine;
    let s = &report.settings;
    let _ = writeln!(
        out,
        "hashbeam {} bench: {} ({} spheres, mean radius {}, extent {}); {}, {} cores, {}; {}{}",
        report.version,
        report.data.source,
        report.data.spheres,
        sig3(report.streams.mean_radius as f64),
        sig3(report.streams.extent as f64),
        m.cpu,
        m.cores,
        m.os,
        m.date,
        load(m)
    );
    let _ = writeln!(
        out,
        "photons: {} order; queries: {}; timings: {} interleaved rounds (every structure one \
         pass of each stream per round, the order rotated per round, after a warm-up pass): \
         median and spread of the rounds, ratios = median of the per-round ratios; builds: \
         median of {} on {} thread(s)",
        report.data.photon_order, report.settings.query_order, s.rounds, s.build_repeat, s.threads
    );
    options_lines(&mut out, s);
    let threads = s.threads;
    for t in &report.tables {
        out.push('\n');
        let mean = t
            .query
            .length()
            .map_or(0.0, |l| report.streams.mean_lengths[l as usize]);
        let _ = writeln!(out, "== {}", title(t.query, t.length, mean, t.queries));
        let mut header = vec![
            "structure",
            "build ms",
            "MB",
            "B/sphere",
            "hits/q",
            "visits/q",
            "tests/hit",
            "Mq/s",
            "spread",
            "ns/hit",
            "x kdtree",
            "x best",
            "shuf Mq/s",
            "shuf spread",
            "shuf x kdtree",
            "shuf x best",
        ];
        let thr = format!("{threads}thr Mq/s");
        let thr_spread = format!("{threads}thr spread");
        if threads > 1 {
            header.push(&thr);
            header.push(&thr_spread);
            header.push("scaling");
        }
        let mut g = Grid::new(&header);
        for r in &t.rows {
            g.push(row_cells(r, threads > 1, t.queries));
        }
        g.render(&mut out);
        for r in t.rows.iter().filter(|r| r.timed_queries < t.queries) {
            let _ = writeln!(
                out,
                "* {}: timed on {} of the {} queries, evenly spread (a whole pass would exceed the \
                 pass budget of {} s)",
                r.structure, r.timed_queries, t.queries, s.pass_budget_s
            );
        }
    }
    out.push('\n');
    out.push_str(
        "columns: build ms = median wall time of the build; MB = bytes the structure allocated / 1e6; \
         hits/q = spheres reported per query; visits/q = nodes, cells or table probes visited per \
         query (counting pass); tests/hit = spheres tested per sphere reported \
         (counting pass; kiddo: candidates within the largest radius); Mq/s = million queries per \
         second, one thread, coherent order, median of the rounds; spread = half the range of the \
         rounds' throughput over the median; ns/hit = time per reported sphere; x kdtree, x best = \
         throughput over kdtree's and over the fastest other row's, median of the per-round \
         ratios; shuf = the same queries shuffled (one thread)",
    );
    if threads > 1 {
        let _ = write!(
            out,
            "; {threads}thr = coherent order on {threads} threads in one process (chunks of 256 queries, work stealing), scaling = over one thread (median of the per-round ratios)"
        );
    }
    out.push('\n');
    if let Some(v) = &report.verify {
        let checked: usize = v.checked.iter().map(|c| c.2).sum();
        if v.passed() {
            let _ = writeln!(
                out,
                "verify: every structure matches brute force on {checked} queries"
            );
        } else {
            let _ = writeln!(
                out,
                "verify: {} MISMATCHING queries of {checked}:",
                v.mismatches
            );
            for e in &v.examples {
                let _ = writeln!(
                    out,
                    "  {} {} query {}: {}",
                    e.structure, e.query, e.query_index, e.detail
                );
            }
        }
    }
    for n in &report.notes {
        let _ = writeln!(out, "note: {n}");
    }
    out
}

fn row_cells(r: &Row, scaling: bool, queries: usize) -> Vec<String> {
    let mut v = vec![
        if r.timed_queries < queries {
            format!("{}*", r.structure)
        } else {
            r.structure.to_string()
        },
        sig3(r.build_ms),
        sig3(r.bytes as f64 / 1e6),
        sig3(r.bytes_per_sphere),
        sig3(r.hits_per_query),
        sig3(r.counts.visited as f64 / r.timed_queries.max(1) as f64),
        opt(r.tests_per_hit),
        sig3(r.coherent.mqueries_per_s),
        spread(Some(&r.coherent)),
        opt(r.coherent.ns_per_hit),
        ratio(r.vs_kdtree, true),
        ratio(r.vs_best_other, true),
        opt(r.shuffled.as_ref().map(|t| t.mqueries_per_s)),
        spread(r.shuffled.as_ref()),
        ratio(r.vs_kdtree, false),
        ratio(r.vs_best_other, false),
    ];
    if scaling {
        let s = r.scaling.as_ref();
        v.push(opt(s.map(|s| s.timing.mqueries_per_s)));
        v.push(spread(s.map(|s| &s.timing)));
        v.push(s.map_or_else(|| "-".into(), |s| format!("{}x", sig3(s.speedup))));
    }
    v
}

/// Growth exponent `a` of `y ~ N^a` between the first and last size with a value.
fn exponent(points: &[(usize, f64)]) -> Option<f64> {
    let (a, b) = (points.first()?, points.last()?);
    if a.0 == b.0 || a.1 <= 0.0 || b.1 <= 0.0 {
        return None;
    }
    Some((b.1 / a.1).ln() / (b.0 as f64 / a.0 as f64).ln())
}

/// The scale-mode tables: build ms and ns per query against N.
pub fn render_scale(report: &ScaleReport) -> String {
    let mut out = String::new();
    let m = &report.machine;
    let _ = writeln!(
        out,
        "hashbeam {} bench --scale: dataset {}; {}, {} cores, {}; {}{}",
        report.version,
        report.dataset,
        m.cpu,
        m.cores,
        m.os,
        m.date,
        load(m)
    );
    let _ = writeln!(out, "{}", report.fixed_means);
    let _ = writeln!(
        out,
        "{} queries per stream, {}; one thread; each structure alone, median of {} passes \
         after a warm-up; builds: median of {}",
        report.settings.queries,
        report.settings.query_order,
        report.settings.rounds,
        report.settings.build_repeat
    );
    options_lines(&mut out, &report.settings);
    let sizes = &report.sizes;
    let mut structures: Vec<_> = report.rows.iter().map(|r| r.structure).collect();
    structures.dedup();
    let size_names: Vec<String> = sizes.iter().map(|n| format!("N={n}")).collect();
    let metrics: [(&str, Option<usize>); 5] = [
        ("build ms", None),
        ("point ns/query", Some(0)),
        ("segment short ns/query", Some(1)),
        ("segment quarter ns/query", Some(2)),
        ("segment whole ns/query", Some(3)),
    ];
    for (name, q) in metrics {
        let answered = report.rows.iter().any(|r| match q {
            None => true,
            Some(i) => r.ns_per_query[i].is_some(),
        });
        if !answered {
            continue;
        }
        out.push('\n');
        let _ = writeln!(out, "== {name}");
        let mut header: Vec<&str> = vec!["structure"];
        header.extend(size_names.iter().map(String::as_str));
        header.push("~N^a");
        let mut g = Grid::new(&header);
        for s in &structures {
            let vals: Vec<Option<f64>> = sizes
                .iter()
                .map(|&n| {
                    report
                        .rows
                        .iter()
                        .find(|r| r.structure == *s && r.size == n)
                        .and_then(|r| match q {
                            None => Some(r.build_ms),
                            Some(i) => r.ns_per_query[i],
                        })
                })
                .collect();
            if vals.iter().all(Option::is_none) {
                continue;
            }
            let pts: Vec<(usize, f64)> = sizes
                .iter()
                .zip(&vals)
                .filter_map(|(&n, v)| v.map(|v| (n, v)))
                .collect();
            let mut row = vec![s.to_string()];
            row.extend(vals.iter().map(|v| opt(*v)));
            row.push(exponent(&pts).map_or_else(|| "-".into(), |a| format!("{a:.2}")));
            g.push(row);
        }
        if let Some(i) = q {
            let mut row = vec!["(hits/query)".to_string()];
            for &n in sizes {
                let h = report
                    .rows
                    .iter()
                    .find(|r| r.size == n && r.hits_per_query[i].is_some())
                    .and_then(|r| r.hits_per_query[i]);
                row.push(opt(h));
            }
            g.push(row);
        }
        g.render(&mut out);
    }
    if let Some(v) = &report.verify {
        let checked: usize = v.checked.iter().map(|c| c.2).sum();
        if v.passed() {
            let _ = writeln!(
                out,
                "\nverify: every structure matches brute force on {checked} queries"
            );
        } else {
            let _ = writeln!(
                out,
                "\nverify: {} MISMATCHING queries of {checked}:",
                v.mismatches
            );
            for e in &v.examples {
                let _ = writeln!(
                    out,
                    "  {} {} query {}: {}",
                    e.structure, e.query, e.query_index, e.detail
                );
            }
        }
    }
    for n in &report.notes {
        let _ = writeln!(out, "note: {n}");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers() {
        assert_eq!(sig3(1234.6), "1235");
        assert_eq!(sig3(12.34), "12.3");
        assert_eq!(sig3(1.234), "1.23");
        assert_eq!(sig3(0.1234), "0.123");
        assert_eq!(sig3(0.009534), "0.00953");
        assert_eq!(sig3(2e-5), "2.00e-5");
        assert_eq!(sig3(0.0), "0");
        assert_eq!(sig3(f64::NAN), "-");
        assert_eq!(
            exponent(&[(10, 1.0), (1000, 100.0)]).map(|a| (a * 100.0).round()),
            Some(100.0)
        );
    }
}
