//! Command-line interface: one module per subcommand, each with its clap `Args` struct
//! and a `run` function returning the library's `Result`. Adding a subcommand is one
//! module, one variant of [`Commands`] and one arm in [`run`].

pub mod bench;
pub mod compare;
pub mod export;
pub mod info;
pub mod measure;
pub mod merge;
pub mod options;
pub mod render;

use clap::{Parser, Subcommand};

/// hashbeam: a physically based renderer for participating media and caustics.
#[derive(Debug, Parser)]
#[command(
    name = "hashbeam",
    version,
    about,
    after_help = "Examples:\n  hashbeam render scenes/cornell_fog.json\n  hashbeam render scenes/cornell.json -o out.exr --spp 256 --threads 8\n  hashbeam info scenes/cornell_fog.json\n  hashbeam render scenes/mitsuba/cbox.xml -D spp=64 --integrator photon\n  hashbeam bench --dataset clustered --size 1e6 --verify\n  hashbeam compare scenes/room.json --time 20 --index kdtree,hashtree --integrator reverse\n  hashbeam measure scenes/instruments/meters.json --integrator photon\n  hashbeam export --format mitsuba scenes/cornell_fog.json -o cornell_fog.xml\n\nScene files (JSON, or Mitsuba 3 XML) are documented in scenes/README.md."
)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Commands,
}

/// The subcommands.
// parsed once per process: the size of the largest variant does not matter
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum Commands {
    /// Render a scene to an EXR image (and a PNG preview beside it).
    Render(render::RenderArgs),
    /// Print what a scene holds: shapes, triangles, lights, media (VDB grid sizes), bounds.
    Info(info::InfoArgs),
    /// Benchmark every photon-sphere structure on the same spheres and query streams.
    #[command(after_help = bench::AFTER_HELP)]
    Bench(bench::BenchArgs),
    /// Render a scene with each index for the same time and compare the passes done
    /// (the paper's Tables 2-4) and the stage profiles (Table 1).
    Compare(compare::CompareArgs),
    /// Sum checkpoints of the same render (disjoint pass or sample ranges) into one EXR
    /// (a checkpoint too) and its PNG preview.
    Merge(merge::MergeArgs),
    /// Write a JSON scene as a Mitsuba 3 XML scene (the subset both renderers share).
    #[command(after_help = export::AFTER_HELP)]
    Export(export::ExportArgs),
    /// Read the scene's sensors (radiance, irradiance and fluence meters) with the path
    /// tracer or the photon integrator: estimates with standard errors, as JSON.
    Measure(measure::MeasureArgs),
}

/// Runs a parsed command line; `Ok` holds the exit code (`bench --verify` returns 1 on a
/// mismatch).
pub fn run(cli: Cli) -> hashbeam::Result<i32> {
    match cli.command {
        Commands::Render(a) => render::run(a).map(|()| 0),
        Commands::Info(a) => info::run(a).map(|()| 0),
        Commands::Bench(a) => bench::run(a),
        Commands::Compare(a) => compare::run(a).map(|()| 0),
        Commands::Merge(a) => merge::run(a).map(|()| 0),
        Commands::Measure(a) => measure::run(a).map(|()| 0),
        Commands::Export(a) => export::run(a).map(|()| 0),
    }
}
