//! `hashbeam bench`: every photon-sphere structure side by side on the same spheres and
//! the same query streams (see [`hashbeam::bench`]).
//!
//! ```text
//! hashbeam bench [--dataset NAME --size N | --spheres FILE.ply] [--index LIST]
//!                [--threads N] [--queries N] [--rounds R] [--json FILE] [--verify]
//!                [--seed S] [--photon-order input|morton] [--write-spheres FILE.ply]
//! hashbeam bench --scale [--dataset NAME] [--sizes 1e5,1e6,1e7] [--fixed density|extent]
//! ```
//!
//! Exit code 0 on success, 1 when `--verify` found a mismatch; errors (bad arguments,
//! unreadable files) are returned to the caller, which prints them and exits with 1.

use hashbeam::bench::{
    BenchConfig, Contender, DataInfo, Fixed, run_bench, run_scale, streams, table,
};
use hashbeam::datasets::Dataset;
use hashbeam::index::{IndexKind, Sphere};
use hashbeam::ply;
use hashbeam::{Error, Result};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Duration;

/// The examples under `hashbeam bench --help`.
pub const AFTER_HELP: &str = "\
Examples:
  # one dataset (uniform, clustered, beam, plane, filament), every structure, verified
  hashbeam bench --dataset clustered --size 1e6 --verify
  # a photon map dumped by `hashbeam render --integrator photon --dump-photons room.ply`
  hashbeam bench --spheres room-volume.ply --threads 2 --verify
  # two structures, more interleaved rounds, every figure as JSON
  hashbeam bench --dataset beam --index kdtree,hashtree --rounds 9 --json beam.json
  # cost against N (fixed extent: radii shrink with N; fixed density: the extent grows)
  hashbeam bench --scale --dataset uniform --sizes 1e5,1e6,1e7 --fixed extent
  # the shipped scenes' photon maps (dumps them, then benchmarks each)
  scripts/photon_maps.sh

Timings are interleaved: in each of --rounds rounds every structure runs one pass of
each stream (coherent, shuffled, and with --threads N the coherent one on N threads),
in an order rotated per round. Each throughput is the median of the rounds with its
spread (half the range over the median); `x kdtree` and `x best` are medians of the
per-round ratios, so a load that comes and goes moves both sides of a ratio alike.
The header gives the load average at the start and end of the run.";

/// Arguments of `hashbeam bench`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct BenchArgs {
    /// Built-in dataset: uniform, clustered, beam, plane, filament [default: uniform].
    #[arg(long, value_name = "NAME")]
    pub dataset: Option<String>,
    /// Spheres in the dataset, e.g. 1e6 [default: 1e6].
    #[arg(long, value_name = "N")]
    pub size: Option<String>,
    /// Read the spheres from a PLY file (x, y, z, radius) instead of a dataset.
    #[arg(long, value_name = "FILE.ply", conflicts_with_all = ["dataset", "size", "scale"])]
    pub spheres: Option<PathBuf>,
    /// Structures, comma-separated: brute, kdtree, grid, bvh, hashtree, kiddo, all
    /// [default: all but brute, which is added for small runs].
    #[arg(long, value_name = "LIST")]
    pub index: Option<String>,
    /// Also measure the coherent streams on N threads (in-process scaling).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub threads: usize,
    /// Queries per stream.
    #[arg(long, value_name = "N", default_value = "1e5")]
    pub queries: String,
    /// Interleaved rounds: in each, every structure times one pass of each stream, the
    /// order rotated per round; the median and the spread of the rounds are reported, the
    /// ratios are medians of per-round ratios (at least 2).
    #[arg(long, visible_alias = "repeat", value_name = "R", default_value_t = 5)]
    pub rounds: usize,
    /// Write every figure as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
    /// Check every structure against brute force on a subset of the queries; exit 1 on
    /// any mismatch.
    #[arg(long)]
    pub verify: bool,
    /// Seed of the dataset and of the query streams.
    #[arg(long, value_name = "S", default_value_t = 1)]
    pub seed: u64,
    /// Order in which the spheres are handed to every structure: input (as generated or
    /// read) or morton (sorted by the Morton code of the centre).
    #[arg(long, value_name = "input|morton", default_value = "input")]
    pub photon_order: String,
    /// Also write the spheres benchmarked to FILE.ply (open it in MeshLab, CloudCompare).
    #[arg(long, value_name = "FILE.ply")]
    pub write_spheres: Option<PathBuf>,
    /// Scale mode: build ms and ns per query against the number of spheres.
    #[arg(long)]
    pub scale: bool,
    /// Scale mode: sizes [default: 1e5,1e6,1e7].
    #[arg(long, value_name = "LIST")]
    pub sizes: Option<String>,
    /// Scale mode: hold the extent (radii shrink with N) or the density (extent grows)
    /// fixed [default: extent].
    #[arg(long, value_name = "density|extent")]
    pub fixed: Option<String>,
    /// Seconds one timed pass may take: a slower contender (brute, or kiddo on clustered
    /// data) is timed on an evenly spread subset of the queries, marked `*` in the tables.
    #[arg(
        long,
        value_name = "SECONDS",
        default_value_t = 2.0,
        allow_negative_numbers = true
    )]
    pub pass_budget: f64,
    /// No progress line on stderr.
    #[arg(long)]
    pub quiet: bool,
    /// Build every structure with the same default options (leaf 8, ...) instead of each
    /// structure's tuned options (`BuildOptions::tuned`).
    #[arg(long)]
    pub shared_options: bool,
}

/// Parses a count written as an integer or in scientific notation (`100000`, `1e5`,
/// `2.5e6`, `1_000_000`).
///
/// # Errors
/// [`Error::Argument`] for anything that is not a non-negative whole number.
pub fn parse_count(arg: &str, s: &str) -> Result<usize> {
    let bad = || Error::Argument {
        arg: arg.into(),
        expected: "a whole number such as 100000 or 1e5".into(),
        found: format!("`{s}`"),
    };
    let t = s.trim().replace('_', "");
    if let Ok(n) = t.parse::<usize>() {
        return Ok(n);
    }
    let v: f64 = t.parse().map_err(|_| bad())?;
    if !(0.0..=9.0e15).contains(&v) || v.fract() != 0.0 {
        return Err(bad());
    }
    Ok(v as usize)
}

fn parse_dataset(s: &str) -> Result<Dataset> {
    s.parse().map_err(|_| Error::Argument {
        arg: "--dataset".into(),
        expected: "one of uniform, clustered, beam, plane, filament".into(),
        found: format!("`{s}`"),
    })
}

#[derive(Clone, Copy, PartialEq)]
enum PhotonOrder {
    Input,
    Morton,
}

fn parse_order(s: &str) -> Result<PhotonOrder> {
    match s {
        "input" => Ok(PhotonOrder::Input),
        "morton" => Ok(PhotonOrder::Morton),
        _ => Err(Error::Argument {
            arg: "--photon-order".into(),
            expected: "input or morton".into(),
            found: format!("`{s}`"),
        }),
    }
}

fn ordered(spheres: Vec<Sphere>, order: PhotonOrder) -> Vec<Sphere> {
    match order {
        PhotonOrder::Input => spheres,
        PhotonOrder::Morton => streams::morton_sorted(&spheres),
    }
}

/// The progress line: a spinner on a terminal, plain lines otherwise, nothing when quiet.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    plain: bool,
}

impl Progress {
    fn new(quiet: bool) -> Progress {
        if quiet {
            return Progress {
                bar: None,
                plain: false,
            };
        }
        if std::io::stderr().is_terminal() {
            let bar = indicatif::ProgressBar::new_spinner();
            bar.set_style(
                indicatif::ProgressStyle::with_template("{spinner} [{elapsed}] bench: {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
            );
            bar.enable_steady_tick(Duration::from_millis(200));
            Progress {
                bar: Some(bar),
                plain: false,
            }
        } else {
            Progress {
                bar: None,
                plain: true,
            }
        }
    }

    fn say(&mut self, msg: &str) {
        if let Some(b) = &self.bar {
            b.set_message(msg.to_string());
        } else if self.plain {
            eprintln!("hashbeam bench: {msg}");
        }
    }

    fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

fn config(args: &BenchArgs, spheres: usize, queries: usize, scale: bool) -> Result<BenchConfig> {
    let contenders = match &args.index {
        Some(list) => Contender::parse_list(list)?,
        None if scale => Contender::all()
            .into_iter()
            .filter(|c| *c != Contender::Index(IndexKind::Brute))
            .collect(),
        None => Contender::default_list(spheres, queries),
    };
    Ok(BenchConfig {
        contenders,
        threads: args.threads,
        queries,
        rounds: args.rounds,
        build_repeat: 3,
        seed: args.seed,
        verify: args.verify,
        verify_queries: if scale { 200 } else { 1000 },
        pass_budget_s: args.pass_budget,
        shared_options: args.shared_options,
        ..BenchConfig::default()
    })
}

fn write_json<T: serde::Serialize>(path: &PathBuf, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::Format {
        file: path.clone(),
        what: format!("could not encode the report as JSON: {e}"),
    })?;
    std::fs::write(path, text + "\n").map_err(|e| Error::io(path, e))
}

/// Runs `hashbeam bench`; prints the tables on stdout. Returns the exit code: 0, or 1
/// when `--verify` found a mismatch.
///
/// # Errors
/// Bad arguments (unknown dataset or structure names list the legal ones), unreadable
/// or malformed PLY files, unwritable output files, build errors.
pub fn run(args: BenchArgs) -> Result<i32> {
    let queries = parse_count("--queries", &args.queries)?;
    let order = parse_order(&args.photon_order)?;
    let dataset = args.dataset.as_deref().map(parse_dataset).transpose()?;
    if args.scale {
        return scale_mode(&args, dataset.unwrap_or(Dataset::Uniform), queries, order);
    }
    if args.sizes.is_some() || args.fixed.is_some() {
        return Err(Error::Argument {
            arg: if args.sizes.is_some() {
                "--sizes"
            } else {
                "--fixed"
            }
            .into(),
            expected: "only together with --scale".into(),
            found: "no --scale".into(),
        });
    }
    let mut progress = Progress::new(args.quiet);
    let (spheres, data) = match &args.spheres {
        Some(path) => {
            progress.say(&format!("reading {}", path.display()));
            let set = ply::read_ply(path)?;
            // A set no structure accepts is the file's fault: name it, before any build.
            hashbeam::index::validate(&set.spheres).map_err(|e| Error::Format {
                file: path.clone(),
                what: format!("{e}; no index structure accepts it"),
            })?;
            let n = set.spheres.len();
            (
                set.spheres,
                DataInfo {
                    source: format!("file {}", path.display()),
                    spheres: n,
                    seed: None,
                    photon_order: String::new(),
                },
            )
        }
        None => {
            let d = dataset.unwrap_or(Dataset::Uniform);
            let n = match &args.size {
                Some(s) => parse_count("--size", s)?,
                None => 1_000_000,
            };
            progress.say(&format!("generating {d} with {n} spheres"));
            (
                d.generate(n, args.seed),
                DataInfo {
                    source: format!("dataset {d}"),
                    spheres: n,
                    seed: Some(args.seed),
                    photon_order: String::new(),
                },
            )
        }
    };
    let spheres = ordered(spheres, order);
    let data = DataInfo {
        photon_order: match order {
            PhotonOrder::Input => format!(
                "input ({})",
                if args.spheres.is_some() {
                    "file order"
                } else {
                    "generator order, i.e. random"
                }
            ),
            PhotonOrder::Morton => "Morton (sorted by the Morton code of the centre)".into(),
        },
        ..data
    };
    if let Some(path) = &args.write_spheres {
        ply::write_ply(path, &ply::SphereSet::from_spheres(spheres.clone()))?;
    }
    let cfg = config(&args, spheres.len(), queries, false)?;
    let report = run_bench(&spheres, data, &cfg, &mut |m| progress.say(m));
    progress.finish();
    let report = report?;
    print!("{}", table::render(&report));
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(match &report.verify {
        Some(v) if !v.passed() => 1,
        _ => 0,
    })
}

fn scale_mode(
    args: &BenchArgs,
    dataset: Dataset,
    queries: usize,
    order: PhotonOrder,
) -> Result<i32> {
    if args.size.is_some() {
        return Err(Error::Argument {
            arg: "--size".into(),
            expected: "--sizes LIST in scale mode".into(),
            found: "--size".into(),
        });
    }
    if args.write_spheres.is_some() {
        return Err(Error::Argument {
            arg: "--write-spheres".into(),
            expected: "not in scale mode".into(),
            found: "--write-spheres with --scale".into(),
        });
    }
    let mut sizes: Vec<usize> = args
        .sizes
        .as_deref()
        .unwrap_or("1e5,1e6,1e7")
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| parse_count("--sizes", s))
        .collect::<Result<_>>()?;
    sizes.sort_unstable();
    sizes.dedup();
    if sizes.is_empty() || sizes[0] == 0 {
        return Err(Error::Argument {
            arg: "--sizes".into(),
            expected: "a comma-separated list of positive counts such as 1e5,1e6".into(),
            found: format!("`{}`", args.sizes.as_deref().unwrap_or("")),
        });
    }
    let fixed = match args.fixed.as_deref().unwrap_or("extent") {
        "extent" => Fixed::Extent,
        "density" => Fixed::Density,
        other => {
            return Err(Error::Argument {
                arg: "--fixed".into(),
                expected: "density or extent".into(),
                found: format!("`{other}`"),
            });
        }
    };
    let cfg = config(args, sizes[sizes.len() - 1], queries, true)?;
    let mut progress = Progress::new(args.quiet);
    let seed = args.seed;
    let generate = move |n: usize| ordered(dataset.generate(n, seed), order);
    let report = run_scale(dataset.name(), &generate, &sizes, fixed, &cfg, &mut |m| {
        progress.say(m)
    });
    progress.finish();
    let report = report?;
    print!("{}", table::render_scale(&report));
    if let Some(path) = &args.json {
        write_json(path, &report)?;
    }
    Ok(match &report.verify {
        Some(v) if !v.passed() => 1,
        _ => 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts() {
        assert_eq!(parse_count("n", "1e5").unwrap(), 100_000);
        assert_eq!(parse_count("n", "2.5e6").unwrap(), 2_500_000);
        assert_eq!(parse_count("n", "1_000").unwrap(), 1000);
        assert_eq!(parse_count("n", "0").unwrap(), 0);
        for bad in ["-1", "1.5", "abc", "1e30", "", "NaN"] {
            let e = parse_count("--size", bad).unwrap_err().to_string();
            assert!(
                e.contains("--size") && e.contains("whole number"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn names() {
        let e = parse_dataset("spiral").unwrap_err().to_string();
        assert!(e.contains("spiral") && e.contains("uniform, clustered, beam, plane, filament"));
        assert!(parse_order("zorder").is_err());
    }
}
