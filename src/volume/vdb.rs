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
//! grid), an unsupported transform or file version, a non-zero background, non-finite
//! values, truncation or corruption.
//!
//! # Robustness
//! `vdb-rs` contains `panic!`, `todo!`, `assert!`, unchecked indexing and allocations of
//! sizes read from the file, all reachable from bad input. Three defences:
//! 1. **Structural pre-pass.** Before `vdb-rs` sees the file, a bounds-checked parser of
//!    our own reads the archive header, every grid descriptor and metadata table (sizes
//!    of fixed-size types checked: `vdb-rs` ignores them), the chosen grid's transform and
//!    root node (whose tiles `vdb-rs` reads and discards: we keep them, and the
//!    background), and walks its whole tree: every mask and every compressed block, its
//!    length checked against the file and its Blosc header sizes against the block and
//!    the expected value count, without decompressing. It rejects what `vdb-rs` would
//!    panic on (file versions it `todo!`s, maps it `panic!`s on, multi-buffer trees,
//!    instanced grids), and no corrupt length reaches an allocation (an allocation
//!    failure aborts the process; it is not a panic).
//!    It also requires the grid metadata `is_saved_as_half_float`, from which `vdb-rs`
//!    sizes its decompression buffers, to agree with the grid type from which the
//!    block sizes were checked (a disagreement made Blosc write out of bounds).
//! 2. **Half-float grids** (`saveFloatAsHalf`, type suffix `_HalfFloat`): OpenVDB writes
//!    *no* data block for a zero-count half buffer (every internal node without active
//!    tiles), while `vdb-rs` 0.6 always reads a block length there and misparses. The
//!    pre-pass records those places, and the bytes handed to `vdb-rs` get the empty
//!    block (length 0) inserted, with every grid descriptor's offsets shifted to match.
//! 3. **`catch_unwind`** around every `vdb-rs` call, with a panic hook that is silent only
//!    on that thread and for the duration of the call (other panics still print through
//!    the previous hook).
//!
//! Remaining limitation: the *contents* of compressed blocks are not checked before the
//! decompressors see them (Blosc, in C, is told the sizes validated above; zlib is
//! memory-safe); a corrupted Blosc stream can still make it misbehave.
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
/// The grid metadata key from which `vdb-rs` decides the width of stored values.
const HALF_FLOAT_KEY: &str = "is_saved_as_half_float";

/// One grid as the file lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VdbGridEntry {
    /// Grid name (unique within the file).
    pub name: String,
    /// OpenVDB tree type, e.g. `Tree_float_5_4_3` (`_HalfFloat` when saved as half).
    pub grid_type: String,
}

impl VdbGridEntry {
    /// True for the grids [`crate::volume::DensityGrid::from_vdb`] can read: scalar float grids, stored in full
    /// precision or with half-float compression (type suffix `_HalfFloat`).
    pub fn is_scalar_float(&self) -> bool {
        self.grid_type == "Tree_float_5_4_3" || self.grid_type == "Tree_float_5_4_3_HalfFloat"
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
    if !entry.is_scalar_float() {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}` has type {}; expected a scalar float grid \
                 (Tree_float_5_4_3, optionally saved as half); convert it to a float \
                 density grid first",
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
    // vdb-rs sizes its value buffers from the metadata flag, while the data's layout
    // (and the pre-pass below) follows the grid type: a disagreement would make it
    // decompress half-float blocks into buffers sized for floats (or the reverse), out
    // of bounds inside Blosc, so it is refused here
    let type_half = desc.grid_type.ends_with("_HalfFloat");
    if desc.meta_half != type_half {
        return Err(Error::format(
            path,
            format!(
                "grid `{grid_name}`: its type {} says the values are stored as {}, but its \
                 metadata `{HALF_FLOAT_KEY}` {}; expected the two to agree (corrupt file?)",
                desc.grid_type,
                if type_half {
                    "half floats"
                } else {
                    "full floats"
                },
                if desc.meta_half {
                    "is true"
                } else {
                    "is missing or false"
                }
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

    let bytes = if root.missing_blocks.is_empty() {
        bytes
    } else {
        patch_half_blocks(&bytes, &header.grids, &root.missing_blocks)
    };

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
    /// Whether the grid's metadata says its values are stored as half floats (what
    /// `vdb-rs` believes; see [`Bytes::skip_metadata`]).
    meta_half: bool,
    instance_parent: String,
    grid_pos: u64,
    block_pos: u64,
    end_pos: u64,
    /// File offset of the three `u64` position fields (grid, blocks, end).
    pos_field: usize,
    /// The grid's compression flags (ZIP 1, ACTIVE_MASK 2, BLOSC 4).
    compression: u32,
}

/// What the pre-parser learns from the archive header.
struct Archive {
    grids: Vec<Descriptor>,
}

/// The root node of a grid: its background and tiles.
struct RootInfo {
    background: f32,
    tiles: Vec<VdbTile>,
    /// Offsets where a half-float grid omits a zero-count data block that `vdb-rs`
    /// expects (see [`patch_half_blocks`]).
    missing_blocks: Vec<usize>,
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
    /// Skips a metadata table (count, then name, type name, byte size and bytes each),
    /// checking the sizes of the types `vdb-rs` reads with a fixed size (it ignores the
    /// stored size for them, so a wrong one would make it lose its place).
    ///
    /// Returns whether `vdb-rs` will read the grid's values as half floats: it decides
    /// that from this table alone (the last `is_saved_as_half_float` entry, of type
    /// `bool`, non-zero), not from the grid type, so the caller checks the two agree.
    fn skip_metadata(&mut self, what: &str) -> Result<bool> {
        let count = self.u32(what)?;
        let mut half = false;
        for _ in 0..count {
            let name = self.string(what)?;
            let ty = self.string(what)?;
            let at = self.pos;
            let n = self.u32(what)? as usize;
            let fixed = match ty.as_str() {
                "bool" => Some(1),
                "int32" | "float" => Some(4),
                "int64" => Some(8),
                "vec3i" => Some(12),
                _ => None,
            };
            if fixed.is_some_and(|f| f != n) {
                return Err(Error::format(
                    self.path,
                    format!(
                        "{what}: metadata `{name}` of type {ty} has size {n} at offset {at} \
                         (corrupt file?)"
                    ),
                ));
            }
            let value = self.take(n, what)?;
            if name == HALF_FLOAT_KEY {
                half = ty == "bool" && value[0] != 0;
            }
        }
        Ok(half)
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
        let pos_field = r.pos;
        let grid_pos = r.u64(&what)?;
        let block_pos = r.u64(&what)?;
        let end_pos = r.u64(&what)?;
        if grids.iter().any(|d| d.name == name) {
            return Err(Error::format(path, format!("two grids are named `{name}`")));
        }
        // the descriptor's compression flags and metadata follow at grid_pos
        r.seek(grid_pos, &what)?;
        let compression = r.u32(&what)?;
        if compression & !7 != 0 {
            return Err(Error::format(
                path,
                format!("{what}: unknown compression flags {compression:#x}"),
            ));
        }
        let meta_half = r.skip_metadata(&what)?;
        grids.push(Descriptor {
            name,
            grid_type,
            meta_half,
            instance_parent,
            grid_pos,
            block_pos,
            end_pos,
            pos_field,
            compression,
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
    let num_children = r.u32(&what)?;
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
    // the tree's topology: every internal node and leaf mask, every compressed block
    let mut w = Walk {
        r,
        half: d.grid_type.ends_with("_HalfFloat"),
        compression: d.compression,
        missing: Vec::new(),
        what,
    };
    let mut leaves = 0usize;
    for _ in 0..num_children {
        w.r.take(12, &w.what)?;
        let child5 = w.mask(32768)?;
        let value5 = w.mask(32768)?;
        w.values(32768, &value5)?;
        for _ in 0..count_ones(&child5) {
            let child4 = w.mask(4096)?;
            let value4 = w.mask(4096)?;
            w.values(4096, &value4)?;
            let n = count_ones(&child4);
            w.r.take(64 * n, &w.what)?;
            leaves += n;
        }
    }
    // the leaves' buffers
    w.r.seek(d.block_pos, &w.what)?;
    for _ in 0..leaves {
        let mask = w.mask(512)?;
        w.values(512, &mask)?;
    }
    if w.r.pos as u64 > d.end_pos {
        return Err(Error::format(
            path,
            format!(
                "{}: the tree runs past the grid's end (corrupt file)",
                w.what
            ),
        ));
    }
    Ok(RootInfo {
        background,
        tiles,
        missing_blocks: w.missing,
    })
}

fn count_ones(words: &[u64]) -> usize {
    words.iter().map(|w| w.count_ones() as usize).sum()
}

/// A structural pass over a grid's tree: reads every mask and skips every compressed
/// block after checking its length against the file, without decompressing. It is what
/// keeps corrupt lengths from reaching `vdb-rs` (which would allocate them).
struct Walk<'a> {
    r: Bytes<'a>,
    half: bool,
    compression: u32,
    missing: Vec<usize>,
    what: String,
}

impl Walk<'_> {
    /// A node mask of `bits` bits.
    fn mask(&mut self, bits: usize) -> Result<Vec<u64>> {
        let b = self.r.take(bits / 8, &self.what)?;
        Ok(b.chunks_exact(8)
            .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect())
    }

    /// One block of `num` node values written by OpenVDB's `writeCompressedValues`.
    fn values(&mut self, num: usize, mask: &[u64]) -> Result<()> {
        let meta = self.r.u8(&self.what)?;
        if meta > 6 {
            return Err(Error::format(
                self.r.path,
                format!(
                    "{}: invalid node metadata {meta} at offset {} (corrupt file?)",
                    self.what,
                    self.r.pos - 1
                ),
            ));
        }
        // inactive values are stored in full precision even for half grids
        match meta {
            2 | 4 => {
                self.r.take(4, &self.what)?;
            }
            5 => {
                self.r.take(8, &self.what)?;
            }
            _ => {}
        }
        if (3..=5).contains(&meta) {
            self.r.take(num / 8, &self.what)?;
        }
        let count = if self.compression & 2 != 0 && meta != 6 {
            count_ones(mask)
        } else {
            num
        };
        let vsize = if self.half { 2 } else { 4 };
        let compressed = self.compression & 5 != 0;
        if self.half && count == 0 {
            // OpenVDB's HalfWriter writes nothing for an empty block
            if compressed {
                self.missing.push(self.r.pos);
            }
            return Ok(());
        }
        if !compressed {
            self.r.take(count * vsize, &self.what)?;
            return Ok(());
        }
        let at = self.r.pos;
        let n = self.r.u64(&self.what)? as i64;
        let (path, what) = (self.r.path, self.what.clone());
        let bad = move |why: String| {
            Error::format(
                path,
                format!("{what}: block at offset {at}: {why} (corrupt file?)"),
            )
        };
        if n <= 0 {
            let raw = n.unsigned_abs();
            if raw != (count * vsize) as u64 {
                return Err(bad(format!("{raw} raw bytes, expected {}", count * vsize)));
            }
            self.r.take(raw as usize, &self.what)?;
            return Ok(());
        }
        if n as u64 > (self.r.data.len() - self.r.pos) as u64 {
            return Err(Error::format(
                self.r.path,
                format!(
                    "{}: truncated: a block of {n} bytes at offset {at} runs past the end \
                     of the file ({} bytes)",
                    self.what,
                    self.r.data.len()
                ),
            ));
        }
        let block = self.r.take(n as usize, &self.what)?;
        if self.compression & 4 != 0 && count > 0 {
            // Blosc header: nbytes at 4..8, cbytes at 12..16 (vdb-rs trusts both)
            if block.len() < 16 {
                return Err(bad("Blosc block shorter than its header".into()));
            }
            let nbytes = u32::from_le_bytes([block[4], block[5], block[6], block[7]]) as usize;
            let cbytes = u32::from_le_bytes([block[12], block[13], block[14], block[15]]) as usize;
            if nbytes != count * vsize || cbytes > block.len() {
                return Err(bad(format!(
                    "Blosc sizes {nbytes}/{cbytes} for {} values in {} bytes",
                    count,
                    block.len()
                )));
            }
        }
        Ok(())
    }
}

/// Makes a half-float grid readable by `vdb-rs` 0.6: inserts the empty 8-byte block
/// length (`0`) that `vdb-rs` expects where OpenVDB wrote nothing, and shifts every grid
/// descriptor's file offsets to match.
fn patch_half_blocks(data: &[u8], grids: &[Descriptor], missing: &[usize]) -> Vec<u8> {
    debug_assert!(missing.windows(2).all(|w| w[0] < w[1]));
    // every insertion ends the block before it, so a position at or after it moves
    let shift = |v: u64| v + 8 * missing.iter().filter(|&&m| (m as u64) <= v).count() as u64;
    let mut src = data.to_vec();
    for d in grids {
        for (k, v) in [d.grid_pos, d.block_pos, d.end_pos].into_iter().enumerate() {
            let at = d.pos_field + 8 * k;
            src[at..at + 8].copy_from_slice(&shift(v).to_le_bytes());
        }
    }
    let mut out = Vec::with_capacity(src.len() + 8 * missing.len());
    let mut last = 0;
    for &m in missing {
        out.extend_from_slice(&src[last..m]);
        out.extend_from_slice(&0u64.to_le_bytes());
        last = m;
    }
    out.extend_from_slice(&src[last..]);
    out
}
