//! The image being rendered: per-pixel RGB sums, tiles for parallel rendering, and
//! output to OpenEXR (`f32` RGB with metadata) plus a tonemapped sRGB PNG preview.
//!
//! # Design
//!
//! Every pixel holds the sum of its samples' radiance in `f64` (so that long
//! progressive renders lose no precision; the image written is `f32`) and every pixel
//! has the same number of samples, counted once for the film. A pixel's value is a box
//! filter: the mean of samples whose raster position falls inside it. Rendering works
//! tile by tile ([`Film::tiles`]): a tile takes a copy of its pixels' sums, adds its
//! samples one after the other in sample order and is written back, so the sums (and
//! the image, bit for bit) do not depend on how tiles are spread over threads or how
//! samples are grouped into passes.
//!
//! Memory: 24 bytes per pixel.
//!
//! Output writes are atomic ([`write_atomic`]): the file is written to a temporary name
//! in the same directory, flushed, then renamed over the destination, so a reader never
//! sees a half-written image (and an interrupted render leaves the previous file).

pub mod checkpoint;
mod exr;
mod png;

pub use checkpoint::{
    RangeSet, RenderRecord, SceneDigest, Unit, merge, read_checkpoint, write_checkpoint,
};
pub use exr::{ExrMetadata, read_exr, write_exr};
pub use png::{srgb_oetf, write_png};

use crate::error::{Error, Result};
use crate::spectrum::Rgb;
use std::io::Write;
use std::path::Path;

/// A rectangle of pixels `[x0, x1) x [y0, y1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tile {
    /// First column.
    pub x0: u32,
    /// First row.
    pub y0: u32,
    /// One past the last column.
    pub x1: u32,
    /// One past the last row.
    pub y1: u32,
}

impl Tile {
    /// Number of pixels.
    pub fn pixel_count(&self) -> usize {
        ((self.x1 - self.x0) * (self.y1 - self.y0)) as usize
    }
}

/// Per-pixel sums of sample radiance.
#[derive(Clone, Debug)]
pub struct Film {
    width: u32,
    height: u32,
    sum: Vec<[f64; 3]>,
    samples: u64,
}

impl Film {
    /// A black film.
    pub fn new(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            sum: vec![[0.0; 3]; width as usize * height as usize],
            samples: 0,
        }
    }

    /// A film holding `sums` (row-major from the top-left, one per pixel) of `samples`
    /// samples per pixel: what [`Film::sums`] and [`Film::samples`] return, e.g. read
    /// back from a checkpoint ([`read_checkpoint`]).
    ///
    /// ```
    /// use hashbeam::film::Film;
    /// let f = Film::from_sums(2, 1, vec![[2.0; 3], [4.0, 0.0, 0.0]], 2).unwrap();
    /// assert_eq!(f.pixel(1, 0).r, 2.0);
    /// ```
    ///
    /// # Errors
    /// [`Error::Invalid`] when `sums` does not hold `width * height` pixels.
    pub fn from_sums(width: u32, height: u32, sums: Vec<[f64; 3]>, samples: u64) -> Result<Self> {
        let n = width as usize * height as usize;
        if sums.len() != n {
            return Err(Error::invalid(
                "",
                "sums",
                format!("{width} x {height} = {n} pixel sums"),
                sums.len(),
            ));
        }
        Ok(Self {
            width,
            height,
            sum: sums,
            samples,
        })
    }

    /// The per-pixel sums, row-major from the top-left.
    pub fn sums(&self) -> &[[f64; 3]] {
        &self.sum
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Samples accumulated in every pixel.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Records that every pixel received `n` more samples.
    pub fn add_samples(&mut self, n: u64) {
        self.samples += n;
    }

    /// Tiles of at most `size x size` pixels covering the image, row by row.
    pub fn tiles(&self, size: u32) -> Vec<Tile> {
        let size = size.max(1);
        let mut t = Vec::new();
        for y0 in (0..self.height).step_by(size as usize) {
            for x0 in (0..self.width).step_by(size as usize) {
                t.push(Tile {
                    x0,
                    y0,
                    x1: (x0 + size).min(self.width),
                    y1: (y0 + size).min(self.height),
                });
            }
        }
        t
    }

    /// Copy of a tile's sums, row-major inside the tile.
    pub fn tile_sums(&self, t: &Tile) -> Vec<[f64; 3]> {
        let mut v = Vec::with_capacity(t.pixel_count());
        for y in t.y0..t.y1 {
            let row = (y * self.width) as usize;
            v.extend_from_slice(&self.sum[row + t.x0 as usize..row + t.x1 as usize]);
        }
        v
    }

    /// Writes a tile's sums back (as returned by [`Film::tile_sums`], updated).
    pub fn set_tile_sums(&mut self, t: &Tile, sums: &[[f64; 3]]) {
        debug_assert_eq!(sums.len(), t.pixel_count());
        let w = (t.x1 - t.x0) as usize;
        for (i, y) in (t.y0..t.y1).enumerate() {
            let row = (y * self.width) as usize;
            self.sum[row + t.x0 as usize..row + t.x1 as usize]
                .copy_from_slice(&sums[i * w..(i + 1) * w]);
        }
    }

    /// Adds per-pixel sums (row-major, one per pixel) to the film's sums.
    pub fn add_sums(&mut self, sums: &[[f64; 3]]) {
        debug_assert_eq!(sums.len(), self.sum.len());
        for (d, s) in self.sum.iter_mut().zip(sums) {
            for c in 0..3 {
                d[c] += s[c];
            }
        }
    }

    /// Mean radiance of pixel `(x, y)` (black before any sample).
    pub fn pixel(&self, x: u32, y: u32) -> Rgb {
        let s = self.sum[(y * self.width + x) as usize];
        if self.samples == 0 {
            return Rgb::BLACK;
        }
        let n = self.samples as f64;
        Rgb::new((s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32)
    }

    /// The image: mean radiance of every pixel, row-major from the top-left.
    pub fn image(&self) -> Vec<Rgb> {
        let mut v = Vec::with_capacity(self.sum.len());
        for y in 0..self.height {
            for x in 0..self.width {
                v.push(self.pixel(x, y));
            }
        }
        v
    }
}

/// Adds one sample to a pixel sum.
#[inline]
pub fn accumulate(sum: &mut [f64; 3], l: Rgb) {
    sum[0] += l.r as f64;
    sum[1] += l.g as f64;
    sum[2] += l.b as f64;
}

/// The directory `path` is written in (`.` for a bare file name).
fn parent_dir(path: &Path) -> std::path::PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => std::path::PathBuf::from("."),
    }
}

/// The temporary file of an atomic write of `path`: `.NAME.tmp` beside it. The name is
/// fixed (not per process), so a file left by a killed run is truncated and replaced by
/// the next write of the same output instead of accumulating; two processes writing
/// the same output at once are not supported.
pub fn temp_path(path: &Path) -> std::path::PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "image".into());
    parent_dir(path).join(format!(".{name}.tmp"))
}

/// Checks, before any work, that [`write_atomic`] can write `path`: its directory
/// exists and accepts a new file (probed by creating and removing the temporary file),
/// and an existing `path` is not read-only unless `overwrite_read_only` (as `cp`
/// refuses without `-f`).
///
/// # Errors
/// [`Error::Io`] naming the directory or `path`; [`Error::Argument`] for a read-only
/// output.
pub fn check_writable(path: &Path, overwrite_read_only: bool) -> Result<()> {
    let dir = parent_dir(path);
    match std::fs::metadata(&dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => {
            return Err(Error::io(
                &dir,
                std::io::Error::new(
                    std::io::ErrorKind::NotADirectory,
                    "the output's directory is not a directory",
                ),
            ));
        }
        Err(e) => return Err(Error::io(&dir, e)),
    }
    if let Ok(m) = std::fs::metadata(path)
        && m.permissions().readonly()
        && !overwrite_read_only
    {
        return Err(Error::Argument {
            arg: "--output".into(),
            expected: "a writable output, or --force to replace a read-only one".into(),
            found: format!("{} exists and is read-only", path.display()),
        });
    }
    let tmp = temp_path(path);
    std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let _ = std::fs::remove_file(&tmp);
    Ok(())
}

/// Writes a file atomically: `write` fills a temporary file in `path`'s directory
/// ([`temp_path`]), which is then synced and renamed to `path`.
///
/// # Errors
/// [`Error::Io`] naming `path` when the directory is not writable or a write fails;
/// the temporary file is removed.
pub fn write_atomic(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> Result<()>,
) -> Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
        write(&mut f)?;
        f.flush().map_err(|e| Error::io(path, e))?;
        f.sync_all().map_err(|e| Error::io(path, e))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_every_pixel_once() {
        let f = Film::new(37, 20);
        let mut seen = vec![0u8; 37 * 20];
        for t in f.tiles(16) {
            for y in t.y0..t.y1 {
                for x in t.x0..t.x1 {
                    seen[(y * 37 + x) as usize] += 1;
                }
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }

    #[test]
    fn tile_sums_round_trip() {
        let mut f = Film::new(5, 4);
        let t = Tile {
            x0: 1,
            y0: 1,
            x1: 4,
            y1: 3,
        };
        let mut s = f.tile_sums(&t);
        for (i, p) in s.iter_mut().enumerate() {
            accumulate(p, Rgb::splat(i as f32));
        }
        f.set_tile_sums(&t, &s);
        f.add_samples(1);
        assert_eq!(f.pixel(1, 1), Rgb::splat(0.0));
        assert_eq!(f.pixel(3, 2), Rgb::splat(5.0));
        assert_eq!(f.pixel(0, 0), Rgb::BLACK);
    }
}
