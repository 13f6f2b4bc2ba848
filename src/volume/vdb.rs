//! Reading scalar grids from OpenVDB files. This is the only file that uses `vdb-rs`
//! (which pins glam 0.24): its types are converted to the crate's here and never leave.
//!
//! # Contract
//! [`read_grid`] returns the leaves (8^3 voxels each, every voxel's stored value, active
//! or not) and the tiles (constant regions of 8^3, 128^3 or 4096^3 voxels, from the
//! internal and root nodes) of one named float grid, with its index-to-world map. A
//! missing file is [`Error::Io`]; everything else a file can do wrong is
//! [`Error::Format`] naming the file: an unknown grid (the message lists the names the
//! file holds), a grid that is not a scalar float grid (vec3s, int, bool, a native half
//! grid), a float grid saved with half-float compression, an unsupported transform or
//! file version, a non-zero background, non-finite values, truncation or corruption.
//!
//! # Robustness
//! `vdb-rs` contains `panic!`, `todo!`, `assert!` and unchecked indexing reachable from bad
//! input. Two defences, both needed:
//! 1. Before `vdb-rs` sees the file, a small bounds-checked parser of our own reads the
//!    archive header, every grid descriptor and the chosen grid's header up to the root
//!    node's tiles (which `vdb-rs` reads and discards: we keep them, and the background)
//!    and rejects what `vdb-rs` would panic on (file versions it `todo!`s, maps it
//!    `panic!`s on, multi-buffer trees, instanced grids).
//! 2. Every `vdb-rs` call runs under [`std::panic::catch_unwind`], with a panic hook that is
//!    silent only on the thread and for the duration of that call (other panics still
//!    print through the previous hook).
//!
//! Half-float compression (`saveFloatAsHalf`, type suffix `_HalfFloat`) is refused before
//! `vdb-rs` sees it: OpenVDB writes *no* data block for a zero-count half buffer (every
//! internal node without active tiles), while `vdb-rs` 0.6 always reads a block length
//! there, so it misparses such grids and can then request a multi-gigabyte allocation,
//! which aborts the process (an allocation failure is not a panic and cannot be caught).
//!
//! Known limitation: `vdb-rs` hands Blosc-compressed blocks to the C decompressor without
//! their length, so a file whose Blosc headers are *corrupted* (not merely truncated:
//! truncation is caught before decompression) can make the C code read out of bounds.
//!
//! # Cost
//! The whole file is read into memory once (it is compressed; the tree `vdb-rs` builds is
//! the larger part), then the tree is walked once: O(file size + leaves * 512).

use crate::error::{Error, Result};
use crate::math::{IVec3, Mat4, Vec3};
use std::cell::Cell;
use std::io::Cursor;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::Once;

/// Oldest file format version accepted (OpenVDB 3; node-mask compression).
const MIN_VERSION: u32 = 222;
/// Newest file format version known (OpenVDB 6 to 11 write 224).
const MAX_VERSION: u32 = 224;
/// `OPENVDB_MAGIC`, stored as a little-endian 64-bit integer.
const MAGIC: u64 = 0x5644_4220;

/// One grid as the file lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VdbGridEntry {
    /// Grid name (unique within the file).
    pub name: String,
    /// OpenVDB tree type, e.g. `Tree_float_5_4_3` (`_HalfFloat` when saved as half).
    pub grid_type: String,
}

impl VdbGridEntry {
    /// True for the grids [`read_grid`] can read: scalar float grids stored in full
    /// precision.
    pub fn is_scalar_float(&self) -> bool {
        self.grid_type == "Tree_float_5_4_3"
    }

    /// True for scalar float grids saved with half-float compression (type suffix
    /// `_HalfFloat`), which are refused: see the module documentation.
    pub fn is_half_float(&self) -> bool {
        self.grid_type == "Tree_float_5_4_3_HalfFloat"
    }
}

/// A constant region of a grid (an internal- or root-node tile).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct VdbTile {
    /// Lowest voxel of the tile (index space).
    pub origin: IVec3,
    /// Voxels per side: 8 (level-4 node tile), 128 (level-5 node tile) or 4096 (root tile).
    pub size: i32,
    /// The tile's value.
    pub value: f32,
    /// Whether the tile is active.
    pub active: bool,
}

/// A scalar float grid read from a file, in OpenVDB's index space.
#[derive(Clone, Debug)]
pub(crate) struct VdbGrid {
    /// OpenVDB's index-to-world map (voxel centres at integer index coordinates).
    pub index_to_world: Mat4,
    /// Lowest voxel of each leaf; leaf `i` holds `values[512 i .. 512 (i + 1)]`.
    pub leaf_origins: Vec<IVec3>,
    /// Leaf voxel values, 512 per leaf, offset `64 x + 8 y + z` (OpenVDB's order).
    pub values: Vec<f32>,
    /// Active-voxel masks, 8 words per leaf; bit `k % 64` of word `k / 64` is voxel `k`.
    pub active_masks: Vec<u64>,
    /// Active tiles of internal and root nodes, and inactive ones with a non-zero value.
    pub tiles: Vec<VdbTile>,
    /// Number of active voxels (leaf voxels plus tile volumes).
    pub active_voxels: u64,
    /// Bounding box of the active voxels, inclusive (`None` when nothing is active).
    pub active_bbox: Option<(IVec3, IVec3)>,
}

/// Lists the grids of an OpenVDB file, in file order.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read; [`Error::Format`] when it is not a
/// readable OpenVDB file.
pub fn list_grids(path: &Path) -> Result<Vec<VdbGridEntry>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let header = parse_archive(path, &bytes)?;
    Ok(header
        .grids
        .into_iter()
        .map(|d| VdbGridEntry {
            name: d.name,
            grid_type: d.grid_type,
        })
        .collect())
}

/// Reads the scalar float grid `grid_name` of an OpenVDB file.
///
/// # Errors
/// See the module documentation.
pub(crate) fn read_grid(path: &Path, grid_name: &str) -> Result<VdbGrid> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let header = parse_archive(path, &bytes)?;
    let Some(desc) = header.grids.iter().find(|d| d.name == grid_name) else {
        let names: Vec<String> = header
            .grids
            .iter()
            .map(|d| format!("`{}` ({})", d.name, d.grid_type))
            .collect();
        return Err(Error::format(
            path,
            format!(
                "no grid named `{grid_name}`; the file holds {}",
                if names.is_empty() {
                    "no grids".to_string()
                } else {
                    names.join(", ")
                }
            ),
        ));
    };
    let entry = VdbGridEntry {
        name: desc.name.clone(),
        grid_type: desc.grid_type.clone(),
    };
    if entry.is_half_float() {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}` was saved with half-float compression, which this reader \
                 does not support; re-save it in full float precision (OpenVDB: \
                 grid.saveFloatAsHalf = False; Blender: cache precision Full; Houdini: turn \
                 off 16-bit float in the VDB output)"
            ),
        ));
    }
    if !entry.is_scalar_float() {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}` has type {}; expected a scalar float grid \
                 (Tree_float_5_4_3); convert it to a float density grid first",
                desc.grid_type
            ),
        ));
    }
    if !desc.instance_parent.is_empty() {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}` is an instance of grid `{}`; instanced grids are not \
                 supported: read the parent grid instead",
                desc.instance_parent
            ),
        ));
    }
    let root = parse_grid_header(path, &bytes, desc)?;
    if root.background != 0.0 {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}` has background {}; a density grid has background 0 \
                 (is this a level set?)",
                root.background
            ),
        ));
    }

    // vdb-rs parses the rest, under catch_unwind
    let name = grid_name.to_string();
    let grid = guarded(path, move || -> Result<_, String> {
        let mut reader = vdb_rs::VdbReader::new(Cursor::new(bytes)).map_err(|e| e.to_string())?;
        reader.read_grid::<f32>(&name).map_err(|e| e.to_string())
    })?
    .map_err(|e| {
        Error::format(
            path,
            format!("grid `{grid_name}`: {e} (truncated or corrupt file?)"),
        )
    })?;

    let index_to_world = convert_map(path, &grid.transform)?;
    let mut out = VdbGrid {
        index_to_world,
        leaf_origins: Vec::new(),
        values: Vec::new(),
        active_masks: Vec::new(),
        tiles: Vec::new(),
        active_voxels: 0,
        active_bbox: None,
    };
    let mut bbox = BboxAcc::default();
    for t in &root.tiles {
        if t.active {
            bbox.add_box(t.origin, t.size);
            out.active_voxels += (t.size as u64).pow(3);
        }
        if t.active || t.value != 0.0 {
            out.tiles.push(*t);
        }
    }
    walk_tree(path, grid_name, &grid, &mut out, &mut bbox)?;
    out.active_bbox = bbox.get();
    if let Some(i) = out.values.iter().position(|v| !v.is_finite()) {
        let o = out.leaf_origins[i / 512];
        let l = (i % 512) as i32;
        let ijk = o + IVec3::new(l >> 6, (l >> 3) & 7, l & 7);
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}`: voxel {} holds {}; expected a finite value",
                fmt_ivec(ijk),
                out.values[i]
            ),
        ));
    }
    if let Some(t) = out.tiles.iter().find(|t| !t.value.is_finite()) {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}`: tile at {} holds {}; expected a finite value",
                fmt_ivec(t.origin),
                t.value
            ),
        ));
    }
    Ok(out)
}

fn fmt_ivec(v: IVec3) -> String {
    format!("({}, {}, {})", v.x, v.y, v.z)
}

/// Running inclusive bounding box of active voxels.
#[derive(Default)]
struct BboxAcc {
    b: Option<(IVec3, IVec3)>,
}

impl BboxAcc {
    fn add_box(&mut self, lo: IVec3, size: i32) {
        let hi = lo + IVec3::splat(size - 1);
        self.b = Some(match self.b {
            None => (lo, hi),
            Some((a, b)) => (a.min(lo), b.max(hi)),
        });
    }
    fn get(&self) -> Option<(IVec3, IVec3)> {
        self.b
    }
}

/// Walks the vdb-rs tree: leaves, and the tiles of level-5 and level-4 internal nodes.
fn walk_tree(
    path: &Path,
    grid_name: &str,
    grid: &vdb_rs::Grid<f32>,
    out: &mut VdbGrid,
    bbox: &mut BboxAcc,
) -> Result<()> {
    let bad = |what: &str| {
        Error::format(
            path,
            format!("grid `{grid_name}`: malformed tree ({what}); truncated or corrupt file?"),
        )
    };
    for n5 in &grid.tree.root_nodes {
        let o5 = IVec3::new(n5.origin.x, n5.origin.y, n5.origin.z);
        if n5.data.len() != 32768 || n5.child_mask.len() != 32768 || n5.value_mask.len() != 32768 {
            return Err(bad("level-5 node size"));
        }
        for i in 0..32768usize {
            let local = IVec3::new((i >> 10) as i32, ((i >> 5) & 31) as i32, (i & 31) as i32);
            let origin4 = o5 + local * 128;
            if n5.child_mask[i] {
                let Some(n4) = n5.nodes.get(&(i as u32)) else {
                    return Err(bad("missing level-4 child"));
                };
                if n4.data.len() != 4096
                    || n4.child_mask.len() != 4096
                    || n4.value_mask.len() != 4096
                {
                    return Err(bad("level-4 node size"));
                }
                for j in 0..4096usize {
                    let local =
                        IVec3::new((j >> 8) as i32, ((j >> 4) & 15) as i32, (j & 15) as i32);
                    let origin3 = origin4 + local * 8;
                    if n4.child_mask[j] {
                        let Some(n3) = n4.nodes.get(&(j as u32)) else {
                            return Err(bad("missing leaf"));
                        };
                        if n3.buffer.len() != 512 || n3.value_mask.len() != 512 {
                            return Err(bad("leaf size"));
                        }
                        for k in n3.value_mask.iter_ones() {
                            let k = k as i32;
                            let ijk = origin3 + IVec3::new(k >> 6, (k >> 3) & 7, k & 7);
                            bbox.add_box(ijk, 1);
                            out.active_voxels += 1;
                        }
                        out.leaf_origins.push(origin3);
                        out.active_masks
                            .extend_from_slice(n3.value_mask.as_raw_slice());
                        out.values.extend_from_slice(&n3.buffer);
                    } else {
                        let active = n4.value_mask[j];
                        let value = n4.data[j];
                        if active {
                            bbox.add_box(origin3, 8);
                            out.active_voxels += 512;
                        }
                        if active || value != 0.0 {
                            out.tiles.push(VdbTile {
                                origin: origin3,
                                size: 8,
                                value,
                                active,
                            });
                        }
                    }
                }
            } else {
                let active = n5.value_mask[i];
                let value = n5.data[i];
                if active {
                    bbox.add_box(origin4, 128);
                    out.active_voxels += 128 * 128 * 128;
                }
                if active || value != 0.0 {
                    out.tiles.push(VdbTile {
                        origin: origin4,
                        size: 128,
                        value,
                        active,
                    });
                }
            }
        }
    }
    Ok(())
}

/// OpenVDB's index-to-world map as a matrix (computed in f64, stored in f32).
fn convert_map(path: &Path, map: &vdb_rs::Map) -> Result<Mat4> {
    let (s, t) = match map {
        vdb_rs::Map::UniformScaleMap { scale_values, .. } => (
            [scale_values.x, scale_values.y, scale_values.z],
            [0.0f64; 3],
        ),
        vdb_rs::Map::ScaleTranslateMap {
            scale_values,
            translation,
            ..
        } => (
            [scale_values.x, scale_values.y, scale_values.z],
            [translation.x, translation.y, translation.z],
        ),
    };
    if s.iter().chain(t.iter()).any(|v| !v.is_finite()) || s.contains(&0.0) {
        return Err(Error::format(
            path,
            format!("transform: voxel size {s:?} / translation {t:?}; expected finite, non-zero"),
        ));
    }
    Ok(
        Mat4::from_translation(Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32))
            * Mat4::from_scale(Vec3::new(s[0] as f32, s[1] as f32, s[2] as f32)),
    )
}

thread_local! {
    /// Depth of guarded vdb-rs calls on this thread: panics here are expected and silent.
    static QUIET: Cell<u32> = const { Cell::new(0) };
}

/// Runs `f` catching panics; a panic becomes [`Error::Format`] naming `path`.
fn guarded<T>(path: &Path, f: impl FnOnce() -> T) -> Result<T> {
    static HOOK: Once = Once::new();
    HOOK.call_once(|| {
        let prev = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if QUIET.with(|q| q.get()) == 0 {
                prev(info);
            }
        }));
    });
    QUIET.with(|q| q.set(q.get() + 1));
    let r = catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(q.get() - 1));
    r.map_err(|payload| {
        let msg = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown error".to_string());
        Error::format(
            path,
            format!("malformed OpenVDB data ({msg}); truncated or corrupt file?"),
        )
    })
}

// ---------------------------------------------------------------------------------------
// The pre-parser: OpenVDB's archive header, grid descriptors and grid header up to the
// root tiles, bounds-checked everywhere.

/// A grid descriptor of the archive.
#[derive(Clone, Debug)]
struct Descriptor {
    name: String,
    grid_type: String,
    instance_parent: String,
    grid_pos: u64,
}

/// What the pre-parser learns from the archive header.
struct Archive {
    grids: Vec<Descriptor>,
}

/// The root node of a grid: its background and tiles.
struct RootInfo {
    background: f32,
    tiles: Vec<VdbTile>,
}

/// Little-endian reader over a byte slice that fails instead of panicking.
struct Bytes<'a> {
    path: &'a Path,
    data: &'a [u8],
    pos: usize,
}

impl<'a> Bytes<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if n > self.data.len() - self.pos {
            return Err(Error::format(
                self.path,
                format!(
                    "truncated: {what} needs {n} bytes at offset {} but the file has {} bytes",
                    self.pos,
                    self.data.len()
                ),
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take(1, what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(self.u32(what)? as i32)
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn f32(&mut self, what: &str) -> Result<f32> {
        Ok(f32::from_bits(self.u32(what)?))
    }
    /// A string stored as a 32-bit length and its bytes.
    fn string(&mut self, what: &str) -> Result<String> {
        let n = self.u32(what)? as usize;
        let b = self.take(n, what)?;
        Ok(String::from_utf8_lossy(b).into_owned())
    }
    fn seek(&mut self, pos: u64, what: &str) -> Result<()> {
        if pos > self.data.len() as u64 {
            return Err(Error::format(
                self.path,
                format!(
                    "truncated: {what} starts at offset {pos} but the file has {} bytes",
                    self.data.len()
                ),
            ));
        }
        self.pos = pos as usize;
        Ok(())
    }
    /// Skips a metadata table (count, then name, type name, byte size and bytes each).
    fn skip_metadata(&mut self, what: &str) -> Result<()> {
        let count = self.u32(what)?;
        for _ in 0..count {
            self.string(what)?;
            self.string(what)?;
            let n = self.u32(what)? as usize;
            self.take(n, what)?;
        }
        Ok(())
    }
}

/// Parses the archive header and the grid descriptors.
fn parse_archive(path: &Path, data: &[u8]) -> Result<Archive> {
    let mut r = Bytes { path, data, pos: 0 };
    let magic = r.u64("the OpenVDB magic number")?;
    if magic != MAGIC {
        return Err(Error::format(
            path,
            format!("not an OpenVDB file (magic number {magic:#018x}, expected {MAGIC:#018x})"),
        ));
    }
    let version = r.u32("the file format version")?;
    if !(MIN_VERSION..=MAX_VERSION).contains(&version) {
        return Err(Error::format(
            path,
            format!(
                "OpenVDB file format version {version}; supported: {MIN_VERSION} to \
                 {MAX_VERSION} (OpenVDB 3 and later); re-save the file with a recent OpenVDB"
            ),
        ));
    }
    r.u32("the library version")?;
    r.u32("the library version")?;
    let has_offsets = r.u8("the grid-offsets flag")?;
    if has_offsets != 1 {
        return Err(Error::format(
            path,
            "the file has no grid offsets (streamed archive); re-save it as a file",
        ));
    }
    r.take(36, "the file UUID")?;
    r.skip_metadata("the file metadata")?;
    let count = r.u32("the grid count")?;
    let mut grids: Vec<Descriptor> = Vec::new();
    for g in 0..count {
        let what = format!("grid descriptor {g}");
        let name = r.string(&what)?;
        let grid_type = r.string(&what)?;
        let instance_parent = r.string(&what)?;
        let grid_pos = r.u64(&what)?;
        let _block_pos = r.u64(&what)?;
        let end_pos = r.u64(&what)?;
        if grids.iter().any(|d| d.name == name) {
            return Err(Error::format(path, format!("two grids are named `{name}`")));
        }
        // the descriptor's compression flags and metadata follow at grid_pos
        r.seek(grid_pos, &what)?;
        r.u32(&what)?;
        r.skip_metadata(&what)?;
        grids.push(Descriptor {
            name,
            grid_type,
            instance_parent,
            grid_pos,
        });
        r.seek(end_pos, &what)?;
    }
    Ok(Archive { grids })
}

/// Parses a grid's header (compression, metadata, transform) and its root node's
/// topology header (buffer count, background, tiles).
fn parse_grid_header(path: &Path, data: &[u8], d: &Descriptor) -> Result<RootInfo> {
    let mut r = Bytes { path, data, pos: 0 };
    let what = format!("grid `{}`", d.name);
    r.seek(d.grid_pos, &what)?;
    r.u32(&what)?;
    r.skip_metadata(&what)?;
    let map = r.string(&what)?;
    let vecs = match map.as_str() {
        "UniformScaleMap" => 5,
        "UniformScaleTranslateMap" | "ScaleTranslateMap" => 6,
        other => {
            return Err(Error::format(
                path,
                format!(
                    "grid `{}` has a {other} transform; supported: UniformScaleMap, \
                     UniformScaleTranslateMap, ScaleTranslateMap (a scale and a translation; \
                     put rotations in the scene transform instead)",
                    d.name
                ),
            ));
        }
    };
    r.take(vecs * 24, &what)?;
    let buffers = r.u32(&what)?;
    if buffers != 1 {
        return Err(Error::format(
            path,
            format!(
                "grid `{}` has {buffers} buffers per leaf; supported: 1",
                d.name
            ),
        ));
    }
    let background = r.f32(&what)?;
    let num_tiles = r.u32(&what)?;
    let _num_children = r.u32(&what)?;
    // each root tile: 3 x i32 origin, f32 value, u8 active
    if (num_tiles as u64) * 17 > (data.len() - r.pos) as u64 {
        return Err(Error::format(
            path,
            format!("{what}: truncated: {num_tiles} root tiles do not fit in the file"),
        ));
    }
    let mut tiles = Vec::with_capacity(num_tiles as usize);
    for _ in 0..num_tiles {
        let x = r.i32(&what)?;
        let y = r.i32(&what)?;
        let z = r.i32(&what)?;
        let value = r.f32(&what)?;
        let active = r.u8(&what)? != 0;
        tiles.push(VdbTile {
            origin: IVec3::new(x, y, z),
            size: 4096,
            value,
            active,
        });
    }
    Ok(RootInfo { background, tiles })
}
