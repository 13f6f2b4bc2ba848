//! `hashbeam measure`: read the scene's sensors (radiance, irradiance, fluence meters)
//! with the path tracer or the photon integrator, print the readings with their
//! standard errors and write them as JSON.

use crate::cli::options::{RunArgs, ctrl_c_cancel, flag_error, parse_integrator};
use clap::Args;
use hashbeam::integrator::Integrator;
use hashbeam::integrator::measure::{MeasureOptions, MeasurePass, Measurement, measure};
use hashbeam::integrator::progressive::PassDone;
use hashbeam::scene::Scene;
use hashbeam::{Error, Result};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::time::Duration;

/// Arguments of `hashbeam measure`.
#[derive(Debug, Args)]
#[command(
    after_help = "Examples:\n  hashbeam measure scenes/meters.json\n  hashbeam measure scenes/meters.json --integrator photon --passes 32 --photons 100000 -o meters.json\n\nCtrl-C stops within about a second: the readings of the completed batches are printed and written; a second Ctrl-C aborts."
)]
pub struct MeasureArgs {
    /// The scene file (JSON with a `sensors` array, see scenes/README.md).
    pub scene: PathBuf,
    /// Write the readings as JSON to this file.
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// `path` or `photon` [default: the scene's `render.integrator` when it is one of
    /// them, else path].
    #[arg(long, value_parser = parse_integrator)]
    pub integrator: Option<Integrator>,
    /// path: samples per sensor, each an independent batch [default: the scene's
    /// `render.spp`, else 64].
    #[arg(long, conflicts_with = "passes")]
    pub samples: Option<u32>,
    /// photon: passes, each an independent batch [default: the scene's
    /// `render.passes`, else 16].
    #[arg(long)]
    pub passes: Option<u32>,
    /// photon: photons per pass [default: the scene's `render.photons`, else 200000].
    #[arg(long)]
    pub photons: Option<u64>,
    /// photon: rays per radiance meter per pass [default: the scene's
    /// `render.pass_spp`, else 1].
    #[arg(long)]
    pub pass_spp: Option<u32>,
    /// Stop starting batches after this many seconds.
    #[arg(long, allow_negative_numbers = true)]
    pub time: Option<f64>,
    /// Largest number of scattering events on a path (default: the scene's
    /// `render.max_depth`, else 64).
    #[arg(long)]
    pub max_depth: Option<u32>,
    /// Threads, seed and light selection (`--resolution` does not apply).
    #[command(flatten)]
    pub run: RunArgs,
}

/// Runs `hashbeam measure`.
pub fn run(args: MeasureArgs) -> Result<()> {
    crate::cli::options::check_seconds("--time", args.time)?;
    args.run.check()?;
    if args.run.resolution.is_some() {
        return Err(Error::Argument {
            arg: "--resolution".into(),
            expected: "no resolution: sensors have no image".into(),
            found: "a resolution".into(),
        });
    }
    let mut scene = Scene::load(&args.scene)?;
    args.run.apply(&mut scene);
    if let Some(d) = args.max_depth {
        scene.settings.max_depth = d;
    }
    let method = args.integrator.unwrap_or(match scene.settings.integrator {
        Integrator::Photon => Integrator::Photon,
        _ => Integrator::Path,
    });
    let (flag, wrong) = match method {
        Integrator::Path => (
            "--passes, --photons and --pass-spp",
            args.passes.is_some() || args.photons.is_some() || args.pass_spp.is_some(),
        ),
        _ => ("--samples", args.samples.is_some()),
    };
    if wrong {
        return Err(Error::Argument {
            arg: flag.into(),
            expected: "these options only with the integrator that takes them (--samples: \
                       path; --passes, --photons, --pass-spp: photon)"
                .into(),
            found: format!("--integrator {method}"),
        });
    }
    let units = match method {
        Integrator::Photon => args.passes.or(scene.settings.passes).unwrap_or(16),
        _ => args.samples.unwrap_or(scene.settings.spp),
    };
    let mut opts = MeasureOptions::new(&scene, method, units);
    if let Some(n) = args.photons {
        opts.photon.photons = n;
    }
    if let Some(n) = args.pass_spp {
        opts.photon.pass_spp = n;
    }
    opts.photon.max_depth = scene.settings.max_depth;
    let cancel =
        ctrl_c_cancel("interrupted: dropping the batch under way, printing the completed ones");
    {
        let run = opts.run_mut();
        if args.time.is_some() && args.samples.is_none() && args.passes.is_none() {
            run.passes = u32::MAX;
        }
        run.time_limit = args.time.map(Duration::from_secs_f64);
        run.seed = args.run.seed;
        run.threads = args.run.threads;
        run.cancel = cancel;
    }
    eprintln!(
        "{}: {} sensors, {} lights; {method}",
        args.scene.display(),
        scene.sensors.len(),
        scene.lights.len()
    );
    let total = opts.run().passes;
    let bar = if total == u32::MAX {
        ProgressBar::new_spinner()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:20} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let unit = if method == Integrator::Photon {
        "passes"
    } else {
        "samples"
    };
    let mut sink = |d: &PassDone<MeasurePass>| -> Result<()> {
        bar.inc(d.report.batches.len() as u64);
        bar.set_message(unit);
        Ok(())
    };
    let m = measure(&scene, &opts, &mut sink).map_err(|e| {
        let e = flag_error(e, method);
        match e {
            Error::Argument {
                arg,
                expected,
                found,
            } if arg == "--spp" => Error::Argument {
                arg: "--samples".into(),
                expected,
                found,
            },
            e => e,
        }
    })?;
    bar.finish_and_clear();
    if m.readings.iter().all(|r| r.batches == 0) {
        return Err(Error::Argument {
            arg: if args.time.is_some() {
                "--time"
            } else if method == Integrator::Photon {
                "--passes"
            } else {
                "--samples"
            }
            .into(),
            expected: "time for at least one batch".into(),
            found: "the measurement was stopped before the first batch ended".into(),
        });
    }
    print!("{}", table(&m));
    if let Some(out) = &args.output {
        let text =
            serde_json::to_string_pretty(&m).map_err(|e| Error::format(out, e.to_string()))?;
        std::fs::write(out, text + "\n").map_err(|e| Error::io(out, e))?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

/// The readings as a text table: name, kind, then per channel the estimate and its
/// standard error.
pub fn table(m: &Measurement) -> String {
    let mut s = format!(
        "{} batches ({}), seed {}, {:.2} s{}\n",
        m.readings.iter().map(|r| r.batches).max().unwrap_or(0),
        m.integrator,
        m.seed,
        m.seconds,
        if m.cancelled { ", interrupted" } else { "" }
    );
    for r in &m.readings {
        let ch: Vec<String> = (0..3)
            .map(|c| format!("{:.6e} ± {:.2e}", r.estimate[c], r.std_error[c]))
            .collect();
        s += &format!(
            "{:<16} {:<10} {}  [{}]\n",
            r.name,
            r.kind,
            ch.join("  "),
            r.unit
        );
    }
    s
}
