//! `hashbeam export`: writes a JSON scene in another renderer's format (Mitsuba 3 XML)
//! for the subset both share (`hashbeam::scene::mitsuba::export_mitsuba`).

use clap::{Args, ValueEnum};
use hashbeam::Result;
use hashbeam::scene::mitsuba::export_mitsuba;
use std::path::PathBuf;

/// Examples shown by `hashbeam export --help`.
pub const AFTER_HELP: &str = "Examples:\n  \
hashbeam export --format mitsuba scenes/cornell_fog.json -o cornell_fog.xml\n  \
mitsuba cornell_fog.xml -D spp=256\n  \
hashbeam export --format mitsuba scenes/room.json -o room.xml --lenient\n\n\
What Mitsuba 3 cannot render the same way (a spot's smooth falloff, two-sided or \
emissive media emitters, a global medium, an environment image, ...) is refused naming \
the field; --lenient writes the nearest element with a warning instead. Settings only \
the photon integrators read are dropped with a note. Grid media are written as .vol \
files beside the XML. The XML's <default> parameters spp, width, height and max_depth \
take -D. Conventions: scenes/README.md, \"Mitsuba 3 scenes\".";

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// Mitsuba 3 XML (variant scalar_rgb, integrator volpath).
    Mitsuba,
}

/// Arguments of `hashbeam export`.
#[derive(Debug, Args)]
#[command(after_help = AFTER_HELP)]
pub struct ExportArgs {
    /// The format to write.
    #[arg(long, value_enum)]
    pub format: Format,
    /// The JSON scene.
    pub scene: PathBuf,
    /// The file to write (grid media go beside it as .vol files).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Write the nearest supported element for what Mitsuba cannot render the same way,
    /// with a warning each, instead of failing.
    #[arg(long)]
    pub lenient: bool,
}

/// Runs `hashbeam export`.
pub fn run(a: ExportArgs) -> Result<()> {
    match a.format {
        Format::Mitsuba => {
            let done = export_mitsuba(&a.scene, &a.output, a.lenient)?;
            for n in &done.notes {
                eprintln!("{n}");
            }
            for f in &done.files {
                eprintln!("wrote {}", f.display());
            }
            Ok(())
        }
    }
}
