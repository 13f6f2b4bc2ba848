//! OpenEXR output and input (this file is the only user of the `exr` crate).
//!
//! Images are written as one layer of `f32` R, G, B channels, ZIP-compressed
//! (lossless), with metadata attributes: `software` (crate and version), `comments`
//! (the command line), and `hashbeam.command`, `hashbeam.scene`, `hashbeam.integrator`,
//! `hashbeam.spp` (i32), `hashbeam.seed` (text), `hashbeam.renderTime` (f64 seconds).
//! Text attributes are Latin-1 in the format; other characters become `?`.
//!
//! Besides the `exr` crate (tests/output.rs reads every value back bit for bit), the
//! files open in the reference library: OpenEXR 3.1.5 (Debian's `openexr` tools)
//! `exrheader` / `exrinfo -v` list every attribute above, and `exrmakepreview` /
//! `exrmaketiled` decode and rewrite the pixels.

use super::write_atomic;
use crate::error::{Error, Result};
use crate::spectrum::Rgb;
use exr::meta::attribute::{AttributeValue, Text};
use exr::prelude::*;
use std::path::Path;

/// What an EXR records about the render that made it.
#[derive(Clone, Debug, Default)]
pub struct ExrMetadata {
    /// The command line.
    pub command_line: String,
    /// The scene file.
    pub scene: String,
    /// The integrator's name.
    pub integrator: String,
    /// Samples per pixel.
    pub spp: u64,
    /// Seed of the random numbers.
    pub seed: u64,
    /// Render time (seconds).
    pub render_time_s: f64,
}

fn text(s: &str) -> Text {
    let latin1: String = s
        .chars()
        .map(|c| if (c as u32) < 256 { c } else { '?' })
        .collect();
    Text::new_or_none(latin1).unwrap_or_else(|| Text::from("?"))
}

/// Writes `pixels` (row-major from the top-left, `width * height` values) as an `f32`
/// RGB EXR, atomically.
///
/// # Errors
/// [`Error::Io`] when the file cannot be written; [`Error::Format`] when the encoder
/// fails or the sizes disagree.
pub fn write_exr(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[Rgb],
    meta: &ExrMetadata,
) -> Result<()> {
    let (w, h) = (width as usize, height as usize);
    if pixels.len() != w * h || w == 0 || h == 0 {
        return Err(Error::format(
            path,
            format!(
                "expected {w} x {h} = {} pixels, found {}",
                w * h,
                pixels.len()
            ),
        ));
    }
    let mut attrs = LayerAttributes::named("");
    attrs.software_name = Some(text(concat!("hashbeam ", env!("CARGO_PKG_VERSION"))));
    attrs.comments = Some(text(&meta.command_line));
    let other = &mut attrs.other;
    other.insert(
        text("hashbeam.command"),
        AttributeValue::Text(text(&meta.command_line)),
    );
    other.insert(
        text("hashbeam.scene"),
        AttributeValue::Text(text(&meta.scene)),
    );
    other.insert(
        text("hashbeam.integrator"),
        AttributeValue::Text(text(&meta.integrator)),
    );
    other.insert(
        text("hashbeam.spp"),
        AttributeValue::I32(meta.spp.min(i32::MAX as u64) as i32),
    );
    other.insert(
        text("hashbeam.seed"),
        AttributeValue::Text(text(&meta.seed.to_string())),
    );
    other.insert(
        text("hashbeam.renderTime"),
        AttributeValue::F64(meta.render_time_s),
    );
    let layer = Layer::new(
        (w, h),
        attrs,
        Encoding::SMALL_LOSSLESS,
        SpecificChannels::rgb(|pos: Vec2<usize>| {
            let p = pixels[pos.y() * w + pos.x()];
            (p.r, p.g, p.b)
        }),
    );
    let image = Image::from_layer(layer);
    write_atomic(path, |f| {
        image
            .write()
            .non_parallel()
            .to_buffered(std::io::BufWriter::new(f))
            .map_err(|e| Error::format(path, format!("EXR encoder: {e}")))
    })
}

/// Reads the first RGB(A) layer of an EXR: `(width, height, pixels)` row-major from the
/// top-left (alpha is dropped).
///
/// # Errors
/// [`Error::Format`] naming the file when it is missing, truncated or has no RGB layer.
pub fn read_exr(path: &Path) -> Result<(u32, u32, Vec<Rgb>)> {
    let image = read_first_rgba_layer_from_file(
        path,
        |res, _| (res.width(), vec![Rgb::BLACK; res.width() * res.height()]),
        |(w, px): &mut (usize, Vec<Rgb>), pos, (r, g, b, _a): (f32, f32, f32, f32)| {
            px[pos.y() * *w + pos.x()] = Rgb::new(r, g, b);
        },
    )
    .map_err(|e| Error::format(path, format!("EXR: {e}")))?;
    let size = image.layer_data.size;
    let (_, px) = image.layer_data.channel_data.pixels;
    Ok((size.width() as u32, size.height() as u32, px))
}
