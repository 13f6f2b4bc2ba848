//! The scale mode (`hashbeam bench --scale`): build time and cost per query against the
//! number of spheres, each contender timed alone on the coherent streams of every size
//! (one contender in memory at a time: at 1e7 spheres every structure at once would not
//! fit everywhere).

use super::contenders::{Contender, QueryType, build, stats_info};
use super::measure::{BenchConfig, Plan, Pools, measure_query, pool};
use super::report::{Machine, Settings};
use super::streams::QueryStreams;
use super::verify::{OracleAnswers, VerifyReport, verify_against};
use crate::error::Result;
use crate::index::{Index, IndexKind, Sphere};
use serde::Serialize;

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
    /// Spread of the rounds' throughput (percent, see `Timing::spread_pct`), same order.
    pub spread_pct: [Option<f64>; 4],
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
    /// Anomalies.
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
/// As [`super::measure::run_bench`].
pub fn run_scale(
    dataset: &str,
    generate: &dyn Fn(usize) -> Vec<Sphere>,
    sizes: &[usize],
    fixed: Fixed,
    cfg: &BenchConfig,
    progress: &mut dyn FnMut(&str),
) -> Result<ScaleReport> {
    cfg.check()?;
    let machine = Machine::detect();
    let pools = Pools::new(1)?;
    let build_pool = pool(cfg.threads)?;
    let plan = Plan {
        rounds: cfg.rounds,
        budget_s: cfg.pass_budget_s,
        shuffled: false,
    };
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
            let (b, builds) = build(
                c,
                &spheres,
                &cfg.options_for(c),
                cfg.build_repeat,
                &build_pool,
            )?;
            let info = stats_info(c, &b, builds, cfg.options_summary(c));
            if let (Some(oracle), Some(v)) = (&oracle, verify.as_mut()) {
                progress(&format!("N = {n}: {c}: verifying"));
                verify_against(c, &b, oracle, &streams, v);
            }
            let alone = [(c, b)];
            let mut row = ScaleRow {
                structure: c,
                size: n,
                build_ms: info.build_ms,
                bytes: info.bytes,
                ns_per_query: [None; 4],
                spread_pct: [None; 4],
                hits_per_query: [None; 4],
            };
            for (qi, q) in QueryType::ALL.into_iter().enumerate() {
                let measured = measure_query(q, &alone, &streams, &pools, &plan, &mut |m| {
                    progress(&format!("N = {n}: {c}: {m}"))
                });
                for (_, m) in measured {
                    let t = &m.coherent;
                    row.ns_per_query[qi] = Some(t.ns_per_query);
                    row.spread_pct[qi] = Some(t.spread_pct);
                    row.hits_per_query[qi] = Some(t.hits as f64 / t.queries.max(1) as f64);
                    if t.queries < cfg.queries {
                        notes.push(format!(
                            "N = {n}: {c}: {q} timed on {} of {} queries, evenly spread (pass budget {} s)",
                            t.queries, cfg.queries, cfg.pass_budget_s
                        ));
                    }
                }
            }
            rows.push(row);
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
        machine: machine.finish(),
        dataset: dataset.into(),
        fixed,
        fixed_means: fixed.describe().into(),
        sizes: sizes.to_vec(),
        settings: Settings {
            timing_order: "each structure alone (one in memory at a time), its rounds \
                           consecutive, after one warm-up pass"
                .into(),
            ..cfg.settings(
                1,
                "coherent only: points in Morton order, segments in 16x16 tile order",
            )
        },
        rows,
        verify,
        notes,
    })
}
