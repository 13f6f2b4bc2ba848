//! OpenEXR output and input (this file is the only user of the `exr` crate).
//!
//! Images are written as one layer of `f32` R, G, B channels, ZIP-compressed
//! (lossless), with metadata attributes: `software` (crate and version), `comments`
//! (the command line), and `hashbeam.command`, `hashbeam.scene`, `hashbeam.integrator`,
//! `hashbeam.spp` (i32), `hashbeam.seed` (text), `hashbeam.renderTime` (f64 seconds).
//! Text attributes are Latin-1 in the format; other characters become `?`.
//!
//! Besides the `exr` crate (tests/image_output.rs reads every value back bit for bit), the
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
    write_exr_with(path, width, height, pixels, meta, &ExrExtras::default())
}

/// The samples of an extra channel, row-major from the top-left.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum ChannelData {
    /// 32-bit floats.
    F32(Vec<f32>),
    /// 32-bit unsigned integers.
    U32(Vec<u32>),
}

impl ChannelData {
    fn len(&self) -> usize {
        match self {
            ChannelData::F32(v) => v.len(),
            ChannelData::U32(v) => v.len(),
        }
    }
}

/// What an EXR holds beyond R, G, B and [`ExrMetadata`]: extra channels and extra
/// attributes (text or `i32`).
#[derive(Clone, Debug, Default)]
pub(crate) struct ExrExtras {
    /// Extra channels by name (not R, G or B).
    pub channels: Vec<(String, ChannelData)>,
    /// Text attributes by name (ASCII, or Latin-1; other characters become `?`).
    pub text: Vec<(String, String)>,
    /// `i32` attributes by name.
    pub ints: Vec<(String, i32)>,
}

/// [`write_exr`] plus extra channels and attributes.
pub(crate) fn write_exr_with(
    path: &Path,
    width: u32,
    height: u32,
    pixels: &[Rgb],
    meta: &ExrMetadata,
    extras: &ExrExtras,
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
    if let Some((name, c)) = extras.channels.iter().find(|(_, c)| c.len() != w * h) {
        return Err(Error::format(
            path,
            format!(
                "channel {name}: expected {} samples, found {}",
                w * h,
                c.len()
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
    for (name, value) in &extras.text {
        other.insert(text(name), AttributeValue::Text(text(value)));
    }
    for (name, value) in &extras.ints {
        other.insert(text(name), AttributeValue::I32(*value));
    }
    // one body for the two channel types (a closure would fix one)
    macro_rules! write {
        ($image:expr) => {
            write_atomic(path, |f| {
                $image
                    .write()
                    .non_parallel()
                    .to_buffered(std::io::BufWriter::new(f))
                    .map_err(|e| Error::format(path, format!("EXR encoder: {e}")))
            })
        };
    }
    if extras.channels.is_empty() {
        let layer = Layer::new(
            (w, h),
            attrs,
            Encoding::SMALL_LOSSLESS,
            SpecificChannels::rgb(|pos: Vec2<usize>| {
                let p = pixels[pos.y() * w + pos.x()];
                (p.r, p.g, p.b)
            }),
        );
        return write!(Image::from_layer(layer));
    }
    let mut list: Vec<AnyChannel<FlatSamples>> = Vec::with_capacity(3 + extras.channels.len());
    let rgb = [
        ("R", pixels.iter().map(|p| p.r).collect::<Vec<f32>>()),
        ("G", pixels.iter().map(|p| p.g).collect()),
        ("B", pixels.iter().map(|p| p.b).collect()),
    ];
    for (name, v) in rgb {
        list.push(AnyChannel::new(name, FlatSamples::F32(v)));
    }
    for (name, c) in &extras.channels {
        let samples = match c {
            ChannelData::F32(v) => FlatSamples::F32(v.clone()),
            ChannelData::U32(v) => FlatSamples::U32(v.clone()),
        };
        list.push(AnyChannel::new(text(name), samples));
    }
    let layer = Layer::new(
        (w, h),
        attrs,
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(list)),
    );
    write!(Image::from_layer(layer))
}

/// Every channel and attribute of the first layer of an EXR (see [`read_exr_all`]).
#[derive(Clone, Debug, Default)]
pub(crate) struct ExrContents {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Channels by name (`f16` channels are widened to `f32`).
    pub channels: Vec<(String, ChannelData)>,
    /// Text attributes by name.
    pub text: Vec<(String, String)>,
    /// `i32` attributes by name.
    pub ints: Vec<(String, i32)>,
    /// `f64` attributes by name.
    pub f64s: Vec<(String, f64)>,
}

impl ExrContents {
    /// The text attribute `name`.
    pub fn text(&self, name: &str) -> Option<&str> {
        self.text
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_str())
    }

    /// The `i32` attribute `name`.
    pub fn int(&self, name: &str) -> Option<i32> {
        self.ints.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    /// The `f64` attribute `name`.
    pub fn f64(&self, name: &str) -> Option<f64> {
        self.f64s.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }

    /// The channel `name`.
    pub fn channel(&self, name: &str) -> Option<&ChannelData> {
        self.channels
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c)
    }
}

/// The OpenEXR magic number, the first four bytes of every EXR file.
pub(crate) const EXR_MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];

/// Reads every channel and the custom attributes of the first layer of an EXR.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened; [`Error::Format`] naming the file when
/// it is not an EXR (wrong magic number) or cannot be decoded.
pub(crate) fn read_exr_all(path: &Path) -> Result<ExrContents> {
    use std::io::Read;
    let mut magic = [0u8; 4];
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let n = f.read(&mut magic).map_err(|e| Error::io(path, e))?;
    if n < 4 || magic != EXR_MAGIC {
        return Err(Error::format(
            path,
            format!(
                "not an OpenEXR file: expected the magic number 76 2f 31 01 at byte 0, \
                 found {}",
                if n == 0 {
                    "an empty file".to_string()
                } else {
                    magic[..n]
                        .iter()
                        .map(|b| format!("{b:02x}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                }
            ),
        ));
    }
    drop(f);
    let image = read_first_flat_layer_from_file(path)
        .map_err(|e| Error::format(path, format!("EXR: {e}")))?;
    let layer = image.layer_data;
    let mut out = ExrContents {
        width: layer.size.width() as u32,
        height: layer.size.height() as u32,
        ..ExrContents::default()
    };
    for c in layer.channel_data.list {
        let data = match c.sample_data {
            FlatSamples::F32(v) => ChannelData::F32(v),
            FlatSamples::U32(v) => ChannelData::U32(v),
            FlatSamples::F16(v) => ChannelData::F32(v.into_iter().map(f16::to_f32).collect()),
        };
        out.channels.push((c.name.to_string(), data));
    }
    let attrs = image
        .attributes
        .other
        .iter()
        .chain(layer.attributes.other.iter());
    for (name, value) in attrs {
        match value {
            AttributeValue::Text(t) => out.text.push((name.to_string(), t.to_string())),
            AttributeValue::I32(v) => out.ints.push((name.to_string(), *v)),
            AttributeValue::F64(v) => out.f64s.push((name.to_string(), *v)),
            _ => {}
        }
    }
    Ok(out)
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
