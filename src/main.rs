//! The `hashbeam` command-line tool (this branch: the `bench` subcommand only).

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "hashbeam",
    version,
    about = "Participating media and caustics with a tree of hash tables"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Benchmark every photon-sphere structure on the same spheres and queries.
    Bench(hashbeam::cli::bench::BenchArgs),
}

fn main() -> ExitCode {
    let result = match Cli::parse().command {
        Command::Bench(args) => hashbeam::cli::bench::run(args),
    };
    match result {
        Ok(code) => ExitCode::from(code.clamp(0, 255) as u8),
        Err(e) => {
            eprintln!("hashbeam: error: {e}");
            ExitCode::from(2)
        }
    }
}
