//! Tonemapped sRGB PNG previews (this file is the only user of the `png` crate).
//!
//! The preview scales linear radiance by `2^exposure`, clamps to `[0, 1]` and applies
//! the sRGB opto-electronic transfer function (IEC 61966-2-1), 8 bits per channel.

use super::write_atomic;
use crate::error::{Error, Result};
use crate::spectrum::Rgb;
use std::path::Path;

/// The sRGB transfer function of a linear value in `[0, 1]`.
#[inline]
pub fn srgb_oetf(v: f32) -> f32 {
    if v <= 0.003_130_8 {
        12.92 * v
    } else {
        1.055 * v.powf(1.0 / 2.4) - 0.055
    }
}

fn to_u8(v: f32) -> u8 {
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    (srgb_oetf(v) * 255.0 + 0.5) as u8
}

/// Writes an 8-bit sRGB PNG of `pixels` (row-major from the top-left) scaled by
/// `2^exposure`, atomically.
///
/// # Errors
/// [`Error::Io`] or [`Error::Format`] naming the file.
pub fn write_png(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[Rgb],
    exposure: f32,
) -> Result<()> {
    if pixels.len() != width as usize * height as usize {
        return Err(Error::format(
            path,
            format!(
                "expected {} pixels, found {}",
                width as usize * height as usize,
                pixels.len()
            ),
        ));
    }
    let scale = exposure.exp2();
    let mut data = Vec::with_capacity(pixels.len() * 3);
    for p in pixels {
        data.extend_from_slice(&[to_u8(p.r * scale), to_u8(p.g * scale), to_u8(p.b * scale)]);
    }
    write_atomic(path, |f| {
        let mut enc = ::png::Encoder::new(std::io::BufWriter::new(f), width, height);
        enc.set_color(::png::ColorType::Rgb);
        enc.set_depth(::png::BitDepth::Eight);
        enc.set_source_srgb(::png::SrgbRenderingIntent::Perceptual);
        let err = |e: ::png::EncodingError| Error::format(path, format!("PNG encoder: {e}"));
        let mut w = enc.write_header().map_err(err)?;
        w.write_image_data(&data).map_err(err)?;
        w.finish().map_err(err)
    })
}
