//! Command-line interface: one module per subcommand, each with its clap `Args` struct
//! and a `run` function returning the library's `Result`. Adding a subcommand is one
//! module, one variant of [`Commands`] and one arm in [`run`].

pub mod info;
pub mod render;

use clap::{Parser, Subcommand};

/// hashbeam: a physically based renderer for participating media and caustics.
#[derive(Debug, Parser)]
#[command(
    name = "hashbeam",
    version,
    about,
    after_help = "Examples:\n  hashbeam render scenes/cornell_fog.json\n  hashbeam render scenes/cornell.json -o out.exr --spp 256 --threads 8\n  hashbeam info scenes/cornell_fog.json\n\nScene files are documented in scenes/README.md."
)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Commands,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Commands {
    /// Render a scene to an EXR image (and a PNG preview beside it).
    Render(render::RenderArgs),
    /// Print what a scene holds: shapes, triangles, lights, media (VDB grid sizes), bounds.
    Info(info::InfoArgs),
}

/// Runs a parsed command line.
pub fn run(cli: Cli) -> hashbeam::Result<()> {
    match cli.command {
        Commands::Render(a) => render::run(a),
        Commands::Info(a) => info::run(a),
    }
}
