//! `hashbeam merge`: sums checkpoints of the same render (pass or sample ranges rendered
//! by separate processes or machines, see `--pass-range`) into one image.

use crate::cli::options::parse_exposure;
use clap::Args;
use hashbeam::Result;
use hashbeam::film::checkpoint::read_checkpoint_with_meta;
use hashbeam::film::{ExrMetadata, check_writable, merge, write_checkpoint, write_png};
use std::path::PathBuf;

/// Examples shown by `hashbeam merge --help`.
pub const AFTER_HELP: &str = "Examples:\n  \
hashbeam render scenes/cornell_fog.json --integrator photon --passes 16 --pass-range 0..8 -o part0.exr\n  \
hashbeam render scenes/cornell_fog.json --integrator photon --passes 16 --pass-range 8..16 -o part1.exr\n  \
hashbeam merge part0.exr part1.exr -o final.exr\n  \
hashbeam merge parts/part*.exr -o final.exr --exposure 1\n\n\
Every EXR hashbeam writes is a checkpoint: it holds the exact per-pixel sums, the passes \
(or samples) it holds and what makes the render (scene and referenced files by content \
hash, integrator, settings, seed). Parts must come from the same render and hold disjoint \
ranges; the result is a checkpoint too (it can be merged again or resumed), and the \
command prints which passes it holds and which of the N are missing.";

/// Arguments of `hashbeam merge`.
#[derive(Debug, Args)]
#[command(after_help = AFTER_HELP)]
pub struct MergeArgs {
    /// The checkpoints to merge: EXRs written by `hashbeam render` or `hashbeam merge`
    /// for the same render, holding disjoint pass (or sample) ranges.
    #[arg(required = true, num_args = 1..)]
    pub parts: Vec<PathBuf>,
    /// Output EXR (itself a checkpoint); a PNG preview is written beside it.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Replace an existing output (EXR or PNG) even when it is read-only.
    #[arg(long)]
    pub force: bool,
    /// Exposure of the PNG preview in stops (the EXR is not affected).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true, value_parser = parse_exposure)]
    pub exposure: f32,
}

/// Runs `hashbeam merge`.
pub fn run(args: MergeArgs) -> Result<()> {
    let png = args.output.with_extension("png");
    // fail before reading the parts, not after
    check_writable(&args.output, args.force)?;
    check_writable(&png, args.force)?;
    let mut parts = Vec::with_capacity(args.parts.len());
    let mut render_time = 0.0;
    for p in &args.parts {
        let (film, record, meta) = read_checkpoint_with_meta(p)?;
        render_time += meta.render_time_s;
        parts.push((p.clone(), film, record));
    }
    let (film, record) = merge(&parts)?;
    let command_line: Vec<String> = std::env::args().collect();
    let meta = ExrMetadata {
        command_line: command_line.join(" "),
        scene: record.digest.scene.0.clone(),
        integrator: record.integrator.clone(),
        spp: film.samples(),
        seed: record.seed,
        render_time_s: render_time,
    };
    write_checkpoint(&args.output, &film, &record, &meta)?;
    write_png(
        &png,
        film.width(),
        film.height(),
        &film.image(),
        args.exposure,
    )?;
    let unit = record.unit;
    let held = &record.held;
    println!(
        "merged {} part{}: holds {unit} {held} ({} {unit}, {} samples per pixel)",
        parts.len(),
        if parts.len() == 1 { "" } else { "s" },
        held.len(),
        film.samples()
    );
    match record.total {
        Some(n) => {
            let missing = held.missing(n);
            if missing.is_empty() {
                println!("complete: all {n} {unit} of the schedule");
            } else {
                println!("missing {unit} {missing} ({} of {n})", missing.len());
            }
        }
        None => println!("the schedule is unbounded (a --time render): nothing is missing"),
    }
    println!("wrote {} and {}", args.output.display(), png.display());
    Ok(())
}
