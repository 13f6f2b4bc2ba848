//! `hashbeam compare`: the paper's experiment (PAPER.md section 5, Tables 2-4): render
//! one scene with each index structure for the same wall time, on the same seed and
//! thread count, and count the passes each completes; then the stage profile of every
//! run in the layout of Table 1.
//!
//! ```text
//! hashbeam compare SCENE --time S [--index kdtree,hashtree] [--integrator photon|reverse]
//!                  [--photons N] [--pass-spp N] [--passes N] [--threads N] [--seed S]
//!                  [--resolution WxH] [--rounds R] [--packets on|off|off,on] [--json FILE]
//! ```
//!
//! `--packets` (photon integrator) lists the camera-pass modes to run each index with:
//! `on` (the default: primary camera segments answered in packets of 8,
//! `ProgressiveOptions::packets`), `off` (every segment alone), or both, e.g. `off,on`,
//! giving a row per index and mode (`kdtree` and `kdtree+packets`), interleaved in
//! that order within every round.
//!
//! The runs are sequential, in the order of `--index`; the gain of a row is its passes
//! divided by the first row's (the paper's figure), and also the first row's seconds
//! per pass divided by its own (finer when few passes fit in the time). No image is
//! written. Errors (unknown index, unreadable scene, bad numbers) are returned to the
//! caller, which prints them and exits with 1.

use crate::cli::options::{PassArgs, RunArgs, check_seconds, flag_error, parse_integrator};
use clap::Args;
use hashbeam::index::{BuildOptions, IndexKind};
use hashbeam::integrator::Integrator;
use hashbeam::integrator::photon::{self, PhotonOptions};
use hashbeam::integrator::progressive::{NoSink, ProgressiveOptions};
use hashbeam::integrator::reverse::{self, ReverseOptions};
use hashbeam::profile::{Profile, Stage};
use hashbeam::scene::Scene;
use hashbeam::{Error, Result};
use serde::Serialize;
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `hashbeam compare`.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hashbeam compare scenes/cornell_fog.json --time 20\n  hashbeam compare scenes/room.json --time 30 --index kdtree,hashtree --integrator reverse\n  hashbeam compare scenes/light_guide.json --time 20 --index kdtree,grid,bvh,hashtree --json lg.json\n  hashbeam compare scenes/cornell_fog.json --passes 4 --resolution 64x64\n  hashbeam compare scenes/cornell_fog.json --time 10 --rounds 3\n  hashbeam compare scenes/room.json --time 10 --rounds 2 --packets off,on\n\nThe gain is passes / passes of the first index (the paper's Tables 2-4); `gain s/pass` compares seconds per pass."
)]
pub struct CompareArgs {
    /// The scene file (JSON, see scenes/README.md).
    pub scene: PathBuf,
    /// Seconds each index renders for (the paper: 30 minutes).
    #[arg(
        long,
        allow_negative_numbers = true,
        required_unless_present = "passes"
    )]
    pub time: Option<f64>,
    /// Index structures, comma-separated: brute, kdtree, grid, bvh, hashtree, all.
    #[arg(long, default_value = "kdtree,hashtree")]
    pub index: String,
    /// The integrator: photon (forward photon maps) or reverse (camera photon maps).
    #[arg(long, default_value = "photon", value_parser = parse_integrator)]
    pub integrator: Integrator,
    /// Passes (each index renders them instead of, or with --time at most, a time),
    /// photons and camera samples per pass.
    #[command(flatten)]
    pub pass: PassArgs,
    /// Threads, seed, resolution, light selection.
    #[command(flatten)]
    pub run: RunArgs,
    /// Run the list of indices this many times, one after the other (kdtree, hashtree,
    /// kdtree, hashtree, ...), and add up each index's passes and times: on a shared
    /// machine, load that changes during the runs then hits every index alike.
    #[arg(long, default_value_t = 1)]
    pub rounds: u32,
    /// Camera-pass modes of the photon integrator, comma-separated: on (primary camera
    /// segments queried in packets of 8), off (one at a time), or both (`off,on`: a row
    /// per index and mode).
    #[arg(long, default_value = "on")]
    pub packets: String,
    /// Also write the figures as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// The modes of `--packets`: `on` and `off`, comma-separated, each at most once.
fn parse_packets(list: &str) -> Option<Vec<bool>> {
    let mut modes = Vec::new();
    for m in list.split(',').map(str::trim) {
        let on = match m {
            "on" => true,
            "off" => false,
            _ => return None,
        };
        if modes.contains(&on) {
            return None;
        }
        modes.push(on);
    }
    Some(modes)
}

/// One index's run.
#[derive(Debug, Serialize)]
struct Row {
    index: String,
    seconds: f64,
    passes: u32,
    seconds_per_pass: f64,
    gain_passes: f64,
    gain_seconds_per_pass: f64,
    /// Thread-seconds per stage, in the order of `stages`.
    stage_seconds: Vec<f64>,
    other_seconds: f64,
    /// Whether the camera pass queried its primary segments in packets.
    packets: bool,
    /// Index queries timed (one per `covering` or `crossing` call, one per ray of a
    /// packet query).
    search_queries: u64,
    threads: usize,
}

/// The JSON document.
#[derive(Debug, Serialize)]
struct Report {
    scene: String,
    integrator: String,
    resolution: [u32; 2],
    photons_per_pass: u64,
    seed: u64,
    time_s: Option<f64>,
    rounds: u32,
    stages: Vec<&'static str>,
    rows: Vec<Row>,
}

/// The shared options of one run: every index gets the same schedule, seed and threads.
fn apply_run(args: &CompareArgs, o: &mut ProgressiveOptions, passes: u32, time: Option<Duration>) {
    o.passes = passes;
    o.time_limit = time;
    o.seed = args.run.seed;
    o.threads = args.run.threads;
    o.profile = true;
}

/// Runs `hashbeam compare`.
pub fn run(args: CompareArgs) -> Result<()> {
    let integrator = args.integrator;
    run_compare(args).map_err(|e| flag_error(e, integrator))
}

fn run_compare(args: CompareArgs) -> Result<()> {
    let bad = |arg: &str, expected: &str, found: String| Error::Argument {
        arg: arg.into(),
        expected: expected.into(),
        found,
    };
    check_seconds("--time", args.time)?;
    if args.pass.passes == Some(0) {
        return Err(bad("--passes", "at least 1", "0".into()));
    }
    if args.rounds == 0 {
        return Err(bad("--rounds", "at least 1", "0".into()));
    }
    args.run.check()?;
    if args.integrator == Integrator::Path {
        return Err(bad(
            "--integrator",
            "photon or reverse",
            "`path` (it has no photon maps to index)".into(),
        ));
    }
    let kinds = IndexKind::parse_list(&args.index).map_err(|e| {
        bad(
            "--index",
            "a comma-separated list of brute, kdtree, grid, bvh, hashtree (or all)",
            format!("`{}` ({e})", args.index),
        )
    })?;
    if kinds.is_empty() {
        return Err(bad("--index", "at least one index", "an empty list".into()));
    }
    let modes = parse_packets(&args.packets).ok_or_else(|| {
        bad(
            "--packets",
            "on, off, or both comma-separated (e.g. off,on)",
            format!("`{}`", args.packets),
        )
    })?;
    if args.integrator == Integrator::Reverse && modes != [true] {
        return Err(bad(
            "--packets",
            "on (the default) with --integrator reverse",
            format!(
                "`{}` (packets are the photon integrator's camera pass)",
                args.packets
            ),
        ));
    }
    // the runs of a round, in order: every index with every mode
    let configs: Vec<(IndexKind, bool)> = kinds
        .iter()
        .flat_map(|&k| modes.iter().map(move |&p| (k, p)))
        .collect();
    let mut scene = Scene::load(&args.scene)?;
    args.run.apply(&mut scene);
    let time_limit = args.time.map(Duration::from_secs_f64);
    let passes = args.pass.passes.unwrap_or(u32::MAX);
    let mut runs: Vec<(u32, Profile)> = configs.iter().map(|_| (0, Profile::default())).collect();
    let mut photons = 0;
    for round in 0..args.rounds {
        for (slot, &(kind, packets)) in configs.iter().enumerate() {
            eprintln!(
                "{}: {} with {} (round {} of {})...",
                args.scene.display(),
                args.integrator,
                row_name(kind, packets, &modes),
                round + 1,
                args.rounds
            );
            let (seconds, n, profile) = match args.integrator {
                Integrator::Path => unreachable!("refused above"),
                Integrator::Photon => {
                    let mut o = PhotonOptions::from_scene(&scene);
                    apply_run(&args, &mut o.run, passes, time_limit);
                    o.index = kind;
                    o.build = BuildOptions::tuned(kind);
                    o.run.packets = packets;
                    args.pass.resolve_photon(&scene, &mut o)?;
                    photons = o.photons;
                    let r = photon::render(&scene, &o, &mut NoSink)?;
                    let s = r.stats;
                    (s.elapsed, s.passes, s.profile)
                }
                Integrator::Reverse => {
                    let mut o = ReverseOptions::from_scene(&scene);
                    apply_run(&args, &mut o.run, passes, time_limit);
                    args.pass
                        .resolve_reverse(&mut o.light_paths, &mut o.pass_spp)?;
                    o.index = kind;
                    o.build = BuildOptions::tuned(kind);
                    photons = o.light_paths;
                    let r = reverse::render(&scene, &o, &mut NoSink)?;
                    let s = r.stats;
                    (s.elapsed, s.passes, s.profile)
                }
            };
            let run = &mut runs[slot];
            run.0 += n;
            run.1.probe.merge(&profile.probe);
            run.1.wall += seconds;
            run.1.threads = profile.threads;
        }
    }
    let mut rows: Vec<Row> = Vec::new();
    for (&(kind, packets), (n, profile)) in configs.iter().zip(&runs) {
        let n = *n;
        let secs = profile.wall.as_secs_f64();
        let spp = secs / n.max(1) as f64;
        let (p0, s0) = rows
            .first()
            .map_or((n, spp), |r| (r.passes, r.seconds_per_pass));
        rows.push(Row {
            index: row_name(kind, packets, &modes),
            packets,
            seconds: secs,
            passes: n,
            seconds_per_pass: spp,
            gain_passes: n as f64 / p0.max(1) as f64,
            gain_seconds_per_pass: s0 / spp.max(1e-12),
            stage_seconds: Stage::ALL
                .iter()
                .map(|&st| profile.probe.time(st).as_secs_f64())
                .collect(),
            other_seconds: profile.other().as_secs_f64(),
            search_queries: profile.probe.calls(Stage::PhotonSearch),
            threads: profile.threads,
        });
    }
    let (w, h) = (scene.camera.width, scene.camera.height);
    println!(
        "{}: {w}x{h}, integrator {}, {photons} photons/pass, seed {}, {} threads, {}",
        args.scene.display(),
        args.integrator,
        args.run.seed,
        rows[0].threads,
        match (args.time, args.pass.passes) {
            (Some(t), _) => format!("{t} s per index and round"),
            (None, Some(p)) => format!("{p} passes per index and round"),
            (None, None) => String::new(),
        }
    );
    if args.rounds > 1 {
        println!(
            "{} rounds; time and passes are sums over the rounds",
            args.rounds
        );
    }
    println!();
    println!(
        "{:<16} {:>9} {:>8} {:>10} {:>7} {:>12}",
        "index", "time s", "passes", "s/pass", "gain", "gain s/pass"
    );
    for r in &rows {
        println!(
            "{:<16} {:>9.2} {:>8} {:>10.3} {:>7.2} {:>12.2}",
            r.index,
            r.seconds,
            r.passes,
            r.seconds_per_pass,
            r.gain_passes,
            r.gain_seconds_per_pass
        );
    }
    println!();
    println!("stage profile (share of the five stages; thread-seconds per pass):");
    print!("{:<24}", "stage");
    for r in &rows {
        print!(" {:>20}", r.index);
    }
    println!();
    for (k, st) in Stage::ALL.iter().enumerate() {
        print!("{:<24}", st.name());
        for r in &rows {
            let total: f64 = r.stage_seconds.iter().sum();
            let share = if total > 0.0 {
                100.0 * r.stage_seconds[k] / total
            } else {
                0.0
            };
            print!(
                " {:>9.1}% {:>8.3} s",
                share,
                r.stage_seconds[k] / r.passes.max(1) as f64
            );
        }
        println!();
    }
    print!("{:<24}", "other (serial, idle)");
    for r in &rows {
        print!(
            " {:>10} {:>7.3} s",
            "",
            r.other_seconds / r.passes.max(1) as f64
        );
    }
    println!();
    print!("{:<24}", "search queries / pass");
    for r in &rows {
        print!(" {:>20}", r.search_queries / r.passes.max(1) as u64);
    }
    println!();
    print!("{:<24}", "search ns / query");
    for r in &rows {
        let ns = 1e9 * r.stage_seconds[0] / r.search_queries.max(1) as f64;
        print!(" {:>20.0}", ns);
    }
    println!();
    if let Some(path) = &args.json {
        let report = Report {
            scene: args.scene.display().to_string(),
            integrator: args.integrator.to_string(),
            resolution: [w, h],
            photons_per_pass: photons,
            seed: args.run.seed,
            time_s: args.time,
            rounds: args.rounds,
            stages: Stage::ALL.iter().map(|s| s.name()).collect(),
            rows,
        };
        let text = serde_json::to_string_pretty(&report).map_err(|e| Error::Argument {
            arg: "--json".into(),
            expected: "figures that serialise".into(),
            found: e.to_string(),
        })?;
        std::fs::write(path, text + "\n").map_err(|e| Error::Io {
            path: path.clone(),
            source: e,
        })?;
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}

/// A row's name: the index, with `+packets` when both modes run and this one uses them.
fn row_name(kind: IndexKind, packets: bool, modes: &[bool]) -> String {
    if packets && modes.len() > 1 {
        format!("{}+packets", kind.name())
    } else {
        kind.name().to_string()
    }
}
