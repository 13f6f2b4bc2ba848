//! Mitsuba's binary `.vol` grid format (Mitsuba 0.6 and 3, little endian):
//!
//! | bytes | content |
//! |---|---|
//! | 0-2 | `VOL` |
//! | 3 | version, 3 |
//! | 4-7 | encoding (`i32`): 1 = `f32` values (the only one supported) |
//! | 8-19 | cells along x, y, z (`i32` each) |
//! | 20-23 | channels (`i32`: 1 for a density) |
//! | 24-47 | bounding box, `f32`: xmin, ymin, zmin, xmax, ymax, zmax |
//! | 48- | values, `data[((z * yres + y) * xres + x) * channels + c]` |
//!
//! Values are *cell-centred*: cell `(i, j, k)` of an `n`-cell axis sits at
//! `(i + 0.5) / n` of the box, and lookups between the outermost cell centres and the
//! box's faces take the edge cell's value (Mitsuba's default `clamp` wrap mode). The
//! density grid built here reproduces that exactly inside the box: one extra voxel on
//! every side repeats the edge values, so the field is 0 only from half a voxel outside
//! the box on ([`DensityGrid::from_vol`]).
//!
//! ```
//! use hashbeam::volume::vol::{VolGrid, write_vol};
//! use hashbeam::math::{Aabb, UVec3, Vec3};
//! let dir = std::env::temp_dir().join(format!("hashbeam-vol-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let path = dir.join("a.vol");
//! let g = VolGrid {
//!     dims: UVec3::new(2, 1, 1),
//!     bounds: Aabb { min: Vec3::ZERO, max: Vec3::ONE },
//!     values: vec![0.25, 0.75],
//! };
//! write_vol(&path, &g).unwrap();
//! assert_eq!(VolGrid::read(&path).unwrap(), g);
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```

use super::DensityGrid;
use crate::error::{Error, Result};
use crate::math::{Aabb, Mat4, UVec3, Vec3};
use std::path::Path;

/// Bytes before the values.
const HEADER_BYTES: usize = 48;
/// Most cells a `.vol` grid may hold (the 2^24-brick limit of [`DensityGrid`] is
/// checked later; this guards the allocation of the values).
const MAX_CELLS: u64 = 1 << 32;

/// A single-channel `.vol` grid as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct VolGrid {
    /// Cells along x, y, z.
    pub dims: UVec3,
    /// The box stored in the file.
    pub bounds: Aabb,
    /// Values, x fastest: `values[(z * dims.y + y) * dims.x + x]`.
    pub values: Vec<f32>,
}

impl VolGrid {
    /// Reads a single-channel float32 `.vol` file.
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read; [`Error::Format`] naming the file and
    /// the byte offset for a wrong magic, version, encoding or channel count, a
    /// non-positive size, a size the file is too short (or too long) for, or
    /// non-finite / negative values.
    pub fn read(path: &Path) -> Result<VolGrid> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let bad = |what: String| Error::format(path, what);
        if bytes.len() < HEADER_BYTES {
            return Err(bad(format!(
                "expected a {HEADER_BYTES}-byte .vol header, found {} bytes",
                bytes.len()
            )));
        }
        if &bytes[0..3] != b"VOL" {
            return Err(bad(format!(
                "byte 0: expected the magic `VOL`, found {:?}",
                String::from_utf8_lossy(&bytes[0..3])
            )));
        }
        if bytes[3] != 3 {
            return Err(bad(format!(
                "byte 3: expected .vol version 3, found {}",
                bytes[3]
            )));
        }
        let i32_at =
            |o: usize| i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let f32_at =
            |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let encoding = i32_at(4);
        if encoding != 1 {
            return Err(bad(format!(
                "byte 4: expected encoding 1 (float32), found {encoding}"
            )));
        }
        let mut dims = [0u32; 3];
        for (a, d) in dims.iter_mut().enumerate() {
            let v = i32_at(8 + 4 * a);
            if v <= 0 {
                return Err(bad(format!(
                    "byte {}: expected a positive cell count along {}, found {v}",
                    8 + 4 * a,
                    ["x", "y", "z"][a]
                )));
            }
            *d = v as u32;
        }
        let channels = i32_at(20);
        if channels != 1 {
            return Err(bad(format!(
                "byte 20: expected 1 channel (a density), found {channels}"
            )));
        }
        let b: Vec<f32> = (0..6).map(|i| f32_at(24 + 4 * i)).collect();
        let dims = UVec3::from_array(dims);
        let cells = dims.as_u64vec3().element_product();
        if cells > MAX_CELLS {
            return Err(bad(format!(
                "byte 8: expected at most {MAX_CELLS} cells, found {dims}"
            )));
        }
        let want = HEADER_BYTES as u64 + 4 * cells;
        if bytes.len() as u64 != want {
            return Err(bad(format!(
                "expected {want} bytes for {dims} cells of float32, found {}",
                bytes.len()
            )));
        }
        let mut values = Vec::with_capacity(cells as usize);
        for (i, c) in bytes[HEADER_BYTES..].chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(format!(
                    "byte {}: expected a finite density >= 0, found {v}",
                    HEADER_BYTES + 4 * i
                )));
            }
            values.push(v);
        }
        Ok(VolGrid {
            dims,
            bounds: Aabb {
                min: Vec3::new(b[0], b[1], b[2]),
                max: Vec3::new(b[3], b[4], b[5]),
            },
            values,
        })
    }
}

/// Writes a single-channel float32 `.vol` file (for tests and scripts).
///
/// # Errors
/// [`Error::Io`] when the file cannot be written; [`Error::Invalid`] (field `values`)
/// when the value count does not match `dims`.
pub fn write_vol(path: &Path, g: &VolGrid) -> Result<()> {
    if g.values.len() as u64 != g.dims.as_u64vec3().element_product() {
        return Err(Error::invalid(
            path,
            "values",
            format!(
                "{} values ({})",
                g.dims.as_u64vec3().element_product(),
                g.dims
            ),
            g.values.len(),
        ));
    }
    let mut out = Vec::with_capacity(HEADER_BYTES + 4 * g.values.len());
    out.extend_from_slice(b"VOL\x03");
    out.extend_from_slice(&1i32.to_le_bytes());
    for d in g.dims.to_array() {
        out.extend_from_slice(&(d as i32).to_le_bytes());
    }
    out.extend_from_slice(&1i32.to_le_bytes());
    for v in g
        .bounds
        .min
        .to_array()
        .into_iter()
        .chain(g.bounds.max.to_array())
    {
        out.extend_from_slice(&v.to_le_bytes());
    }
    for v in &g.values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, out).map_err(|e| Error::io(path, e))
}

/// Where a `.vol` grid goes before the caller's transform.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VolPlacement {
    /// The box stored in the file (hashbeam's JSON scenes).
    FileBounds,
    /// The unit cube `[0, 1]^3` (Mitsuba 3's `gridvolume`, whose `to_world` places the
    /// unit cube and which ignores the file's box unless `use_grid_bbox` is set).
    UnitCube,
}

impl DensityGrid {
    /// Reads a `.vol` file ([`VolGrid::read`]) into a density grid: the cells fill the
    /// box of `placement` (cell-centred, clamped at the faces: see the module docs),
    /// then `transform` places it in the scene.
    ///
    /// # Errors
    /// As [`VolGrid::read`]; [`Error::Format`] for an empty or non-finite file box;
    /// [`Error::Invalid`] (field `transform`) for a singular transform.
    pub fn from_vol(path: &Path, placement: VolPlacement, transform: Mat4) -> Result<DensityGrid> {
        let g = VolGrid::read(path)?;
        let bounds = match placement {
            VolPlacement::UnitCube => Aabb {
                min: Vec3::ZERO,
                max: Vec3::ONE,
            },
            VolPlacement::FileBounds => g.bounds,
        };
        let ext = bounds.extent();
        if !(bounds.min.is_finite() && ext.is_finite() && ext.cmpgt(Vec3::ZERO).all()) {
            return Err(Error::format(
                path,
                format!(
                    "byte 24: expected a bounding box with positive extent, found {} .. {}",
                    bounds.min, bounds.max
                ),
            ));
        }
        // padded lattice: index 0 and n + 1 repeat the edge cells (the clamp)
        let n = g.dims;
        let p = n + UVec3::splat(2);
        let mut values = Vec::with_capacity(p.as_u64vec3().element_product() as usize);
        let clamp = |i: u32, n: u32| i.saturating_sub(1).min(n - 1);
        for k in 0..p.z {
            for j in 0..p.y {
                for i in 0..p.x {
                    let (x, y, z) = (clamp(i, n.x), clamp(j, n.y), clamp(k, n.z));
                    values.push(g.values[((z * n.y + y) * n.x + x) as usize]);
                }
            }
        }
        // padded index q sits at cell centre q - 1 + 0.5 = q - 0.5 (in cells)
        let cell = ext / n.as_vec3();
        let lattice = Mat4::from_translation(bounds.min - 0.5 * cell) * Mat4::from_scale(cell);
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        DensityGrid::from_dense(&name, p, &values, transform * lattice)
            .map_err(|e| e.in_field(path, "vol"))
    }
}
