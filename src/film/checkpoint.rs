//! Checkpoint files: EXR images that carry everything a continuation (`--resume`) or a
//! merge (`hashbeam merge`) needs, so that a render can be stopped and resumed, or split
//! into pass ranges over several processes or machines and summed, and end with the
//! image one uninterrupted run gives.
//!
//! # What a checkpoint holds
//!
//! Every EXR hashbeam writes is a checkpoint: one layer, ZIP-compressed (lossless), with
//!
//! | channel | type | content |
//! |---|---|---|
//! | `R`, `G`, `B` | `f32` | the visible image: the mean radiance, sum / weight |
//! | `sum.hi.R`, `sum.hi.G`, `sum.hi.B` | `u32` | upper 32 bits of the IEEE-754 `f64` per-pixel sum |
//! | `sum.lo.R`, `sum.lo.G`, `sum.lo.B` | `u32` | lower 32 bits of the same `f64` |
//!
//! and, beside the usual attributes of [`ExrMetadata`] (`hashbeam.command`,
//! `hashbeam.scene`, ...), the [`RenderRecord`] and the weight:
//!
//! | attribute | type | content |
//! |---|---|---|
//! | `hashbeam.checkpoint` | `int` | format version, [`FORMAT_VERSION`]; its presence marks a checkpoint |
//! | `hashbeam.record.digest` | string | JSON `{"scene": [path, sha256], "inputs": [[path, sha256], ...]}`: [`SceneDigest`] |
//! | `hashbeam.record.integrator` | string | `path`, `photon` or `reverse` |
//! | `hashbeam.record.settings` | string | JSON `[[name, value], ...]`, sorted by name: every setting that changes the image |
//! | `hashbeam.record.seed` | string | the seed, decimal `u64` |
//! | `hashbeam.record.unit` | string | `passes` or `samples`: what the schedule counts |
//! | `hashbeam.record.total` | string | N of the schedule, or `unbounded` |
//! | `hashbeam.record.held` | string | the passes (samples) the image holds, 0-based half-open ranges: `0..4, 8..12` ([`RangeSet`]) |
//! | `hashbeam.sum.weight` | string | the film's weight (samples per pixel summed), decimal `u64` |
//!
//! JSON strings are ASCII (other characters as `\uXXXX` escapes), because EXR text
//! attributes are Latin-1.
//!
//! # Why the accumulation loses nothing
//!
//! The renderer keeps, per pixel, the `f64` sum of its samples' radiance and one weight
//! for the whole film (the number of samples per pixel added, [`Film::samples`]); the
//! image is sum / weight. A checkpoint stores the sum itself, not the `f32` mean: the
//! 64 bits of each `f64` split into two `u32` channels, which decode to the very same
//! `f64` (bit for bit, including infinities, NaN and subnormals), and the weight as an
//! exact integer. Resuming continues adding to exactly the numbers the interrupted run
//! held, so it ends with the uninterrupted run's sums bit for bit. Merging adds the
//! parts' sums and weights; since passes are pure functions of their index, that is
//! the sum one run accumulates, up to the order of the `f64` additions (a relative
//! difference of order 1e-16 per addition, far below the `f32` image's 6e-8).
//!
//! The pair-of-`f32` scheme (`hi = f32(s)`, `lo = f32(s - hi)`) keeps about 48 bits
//! and fails outside the `f32` range; the integer halves keep all 64 at the same size.
//!
//! # Example
//!
//! ```
//! use hashbeam::film::{ExrMetadata, Film, RangeSet, RenderRecord, SceneDigest, Unit};
//! use hashbeam::film::{read_checkpoint, write_checkpoint};
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("part.exr");
//! let film = Film::from_sums(2, 2, vec![[0.1, 0.2, 0.3]; 4], 3).unwrap();
//! let record = RenderRecord {
//!     digest: SceneDigest { scene: ("s.json".into(), "ab".into()), inputs: vec![] },
//!     integrator: "photon".into(),
//!     settings: vec![("photons".into(), "1000".into())],
//!     seed: 7,
//!     unit: Unit::Passes,
//!     total: Some(8),
//!     held: "0..3".parse().unwrap(),
//! };
//! write_checkpoint(&path, &film, &record, &ExrMetadata::default()).unwrap();
//! let (back, rec) = read_checkpoint(&path).unwrap();
//! assert_eq!(back.sums(), film.sums());
//! assert_eq!(rec, record);
//! assert_eq!(rec.held.missing(8).to_string(), "3..8");
//! ```

use super::exr::{ChannelData, ExrContents, ExrExtras, read_exr_all, write_exr_with};
use super::{ExrMetadata, Film};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;

/// The checkpoint format version written in `hashbeam.checkpoint`.
pub const FORMAT_VERSION: i32 = 1;

const ATTR_CHECKPOINT: &str = "hashbeam.checkpoint";
const ATTR_DIGEST: &str = "hashbeam.record.digest";
const ATTR_INTEGRATOR: &str = "hashbeam.record.integrator";
const ATTR_SETTINGS: &str = "hashbeam.record.settings";
const ATTR_SEED: &str = "hashbeam.record.seed";
const ATTR_UNIT: &str = "hashbeam.record.unit";
const ATTR_TOTAL: &str = "hashbeam.record.total";
const ATTR_HELD: &str = "hashbeam.record.held";
const ATTR_WEIGHT: &str = "hashbeam.sum.weight";
const RGB: [&str; 3] = ["R", "G", "B"];

/// What is counted in a schedule: progressive passes (photon, reverse) or pixel samples
/// (path).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Unit {
    /// Progressive passes.
    Passes,
    /// Samples per pixel.
    Samples,
}

impl Unit {
    /// `passes` or `samples`.
    pub fn name(self) -> &'static str {
        match self {
            Unit::Passes => "passes",
            Unit::Samples => "samples",
        }
    }
}

impl fmt::Display for Unit {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Unit {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.trim() {
            "passes" => Ok(Unit::Passes),
            "samples" => Ok(Unit::Samples),
            other => Err(format!("expected `passes` or `samples`, found `{other}`")),
        }
    }
}

/// A set of pass (or sample) indices as sorted, disjoint half-open ranges, adjacent
/// ranges merged (so equal sets have equal representations), 0-based.
///
/// Displayed and parsed as `0..4, 8..12`; the empty set is `none`.
///
/// ```
/// use hashbeam::film::RangeSet;
/// let mut held: RangeSet = "0..4".parse().unwrap();
/// held.insert(8..12);
/// held.insert(4..6);
/// assert_eq!(held.to_string(), "0..6, 8..12");
/// assert_eq!(held.len(), 10);
/// assert_eq!(held.missing(16).to_string(), "6..8, 12..16");
/// assert_eq!(held.overlaps(&"5..9".parse().unwrap()), Some(5..6));
/// ```
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash)]
pub struct RangeSet(Vec<Range<u32>>);

impl RangeSet {
    /// The empty set.
    pub fn new() -> Self {
        Self(Vec::new())
    }

    /// The indices `r` (empty when `r` is).
    pub fn from_range(r: Range<u32>) -> Self {
        let mut s = Self::new();
        s.insert(r);
        s
    }

    /// Adds the indices `r` (nothing when `r` is empty).
    pub fn insert(&mut self, r: Range<u32>) {
        if r.start >= r.end {
            return;
        }
        // the ranges before r (ending before it starts) and after it stay; those that
        // touch or overlap it merge with it
        let first = self.0.partition_point(|x| x.end < r.start);
        let last = self.0.partition_point(|x| x.start <= r.end);
        let mut merged = r;
        if first < last {
            merged.start = merged.start.min(self.0[first].start);
            merged.end = merged.end.max(self.0[last - 1].end);
        }
        self.0.splice(first..last, std::iter::once(merged));
    }

    /// The indices in `self` or `other`.
    pub fn union(&self, other: &RangeSet) -> RangeSet {
        let mut s = self.clone();
        for r in &other.0 {
            s.insert(r.clone());
        }
        s
    }

    /// The indices in both `self` and `other`.
    pub fn intersection(&self, other: &RangeSet) -> RangeSet {
        let (mut i, mut j) = (0, 0);
        let mut out = Vec::new();
        while i < self.0.len() && j < other.0.len() {
            let (a, b) = (&self.0[i], &other.0[j]);
            let lo = a.start.max(b.start);
            let hi = a.end.min(b.end);
            if lo < hi {
                out.push(lo..hi);
            }
            if a.end < b.end {
                i += 1;
            } else {
                j += 1;
            }
        }
        // pieces of one range of self cut by distinct (non-adjacent) ranges of other,
        // and pieces of distinct ranges of self, never touch: `out` is canonical
        RangeSet(out)
    }

    /// The first (lowest) range of indices that both sets hold, if any.
    pub fn overlaps(&self, other: &RangeSet) -> Option<Range<u32>> {
        self.intersection(other).0.into_iter().next()
    }

    /// The indices of `0..total` that `self` does not hold.
    pub fn missing(&self, total: u32) -> RangeSet {
        let mut out = Vec::new();
        let mut next = 0;
        for r in &self.0 {
            if r.start >= total {
                break;
            }
            if next < r.start {
                out.push(next..r.start);
            }
            next = r.end;
        }
        if next < total {
            out.push(next..total);
        }
        RangeSet(out)
    }

    /// Number of indices held.
    pub fn len(&self) -> u64 {
        self.0.iter().map(|r| (r.end - r.start) as u64).sum()
    }

    /// True when no index is held.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// True when index `i` is held.
    pub fn contains(&self, i: u32) -> bool {
        let k = self.0.partition_point(|r| r.end <= i);
        k < self.0.len() && self.0[k].start <= i
    }

    /// One past the largest index held (0 when empty).
    pub fn end(&self) -> u32 {
        self.0.last().map_or(0, |r| r.end)
    }

    /// The ranges, sorted, disjoint and non-adjacent.
    pub fn ranges(&self) -> &[Range<u32>] {
        &self.0
    }

    /// The indices held, in increasing order.
    pub fn iter(&self) -> impl Iterator<Item = u32> + '_ {
        self.0.iter().flat_map(|r| r.clone())
    }
}

impl FromIterator<Range<u32>> for RangeSet {
    fn from_iter<I: IntoIterator<Item = Range<u32>>>(iter: I) -> Self {
        let mut s = RangeSet::new();
        for r in iter {
            s.insert(r);
        }
        s
    }
}

impl fmt::Display for RangeSet {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        if self.0.is_empty() {
            return f.write_str("none");
        }
        for (i, r) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{}..{}", r.start, r.end)?;
        }
        Ok(())
    }
}

/// Parses one `A..B` range with `A < B` (0-based, `B` excluded), as `--pass-range`
/// takes it.
///
/// ```
/// assert_eq!(hashbeam::film::checkpoint::parse_range("2..5"), Ok(2..5));
/// assert!(hashbeam::film::checkpoint::parse_range("5..2").is_err());
/// ```
///
/// # Errors
/// A message saying what was expected and what was found.
pub fn parse_range(s: &str) -> std::result::Result<Range<u32>, String> {
    let bad = |why: &str| format!("expected A..B with integers 0 <= A < B{why}, found `{s}`");
    let (a, b) = s.trim().split_once("..").ok_or_else(|| bad(""))?;
    let a: u32 = a.trim().parse().map_err(|_| bad(""))?;
    let b: u32 = b.trim().parse().map_err(|_| bad(""))?;
    if a >= b {
        return Err(bad(" (B excluded, so A..A is empty)"));
    }
    Ok(a..b)
}

impl FromStr for RangeSet {
    type Err = String;
    /// `none` (or nothing) for the empty set, else comma-separated `A..B` ranges with
    /// `A < B` in any order (overlaps are united).
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        let s = s.trim();
        if s.is_empty() || s == "none" {
            return Ok(RangeSet::new());
        }
        s.split(',').map(parse_range).collect()
    }
}

/// Digest of the scene file and of every file it references (meshes, VDB volumes), each
/// by path (as written: on the command line for the scene, in the scene file for the
/// others) and SHA-256 content hash in lower-case hex. Made by
/// [`crate::scene::scene_digest`].
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SceneDigest {
    /// The scene file: (path, digest).
    pub scene: (String, String),
    /// The files the scene references: (path as written in the scene, digest), in the
    /// order the scene names them, each once.
    pub inputs: Vec<(String, String)>,
}

/// The SHA-256 digest of a file's content, lower-case hex.
///
/// # Errors
/// [`Error::Io`] naming the file.
pub fn file_digest(path: &Path) -> Result<String> {
    use sha2::Digest;
    let mut f = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let mut h = sha2::Sha256::new();
    std::io::copy(&mut f, &mut h).map_err(|e| Error::io(path, e))?;
    Ok(format!("{:x}", h.finalize()))
}

/// Everything a continuation or merge must agree on, plus what the image holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RenderRecord {
    /// The scene and the files it references.
    pub digest: SceneDigest,
    /// `path`, `photon` or `reverse`.
    pub integrator: String,
    /// Every setting that changes the image, (name, canonical value), sorted by name.
    pub settings: Vec<(String, String)>,
    /// Seed of the random numbers.
    pub seed: u64,
    /// What the schedule counts.
    pub unit: Unit,
    /// N of the schedule (`None`: unbounded, e.g. a `--time` render).
    pub total: Option<u32>,
    /// The passes (samples) this image holds.
    pub held: RangeSet,
}

/// The kind of a referenced file, for messages, by its extension.
fn input_kind(path: &str) -> &'static str {
    let ext = Path::new(path)
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("obj") => "mesh",
        Some("vdb") => "VDB",
        Some("ply") => "PLY",
        _ => "referenced file",
    }
}

/// The first 12 hex digits of a digest, for messages.
fn short(d: &str) -> &str {
    d.get(..12).unwrap_or(d)
}

fn total_name(t: Option<u32>) -> String {
    t.map_or("unbounded".into(), |n| n.to_string())
}

impl RenderRecord {
    /// Ok when `other` is the same render (digest, integrator, settings, seed, unit,
    /// total; the scene's path may differ, its content may not); the error names each
    /// difference, e.g. `mesh meshes/bunny.obj changed`, `setting photons: 100000
    /// here, 200000 in part.exr`, `seed 1 here, 2 in part.exr`.
    ///
    /// ```
    /// use hashbeam::film::{RangeSet, RenderRecord, SceneDigest, Unit};
    /// let a = RenderRecord {
    ///     digest: SceneDigest::default(),
    ///     integrator: "photon".into(),
    ///     settings: vec![("photons".into(), "100000".into())],
    ///     seed: 1,
    ///     unit: Unit::Passes,
    ///     total: Some(16),
    ///     held: RangeSet::from_range(0..8),
    /// };
    /// let mut b = a.clone();
    /// b.held = RangeSet::from_range(8..16);
    /// assert!(a.check_same_render(&b, "part.exr").is_ok());
    /// b.seed = 2;
    /// let e = a.check_same_render(&b, "part.exr").unwrap_err().to_string();
    /// assert!(e.contains("seed 1 here, 2 in part.exr"), "{e}");
    /// ```
    ///
    /// # Errors
    /// [`Error::Incompatible`] naming `other_name` and every difference.
    pub fn check_same_render(&self, other: &RenderRecord, other_name: &str) -> Result<()> {
        let d = self.differences(other, "here", &format!("in {other_name}"));
        if d.is_empty() {
            return Ok(());
        }
        Err(Error::Incompatible {
            file: PathBuf::from(other_name),
            what: format!("not the same render: {}", d.join("; ")),
        })
    }

    /// Every difference between two records but `held`, as phrases saying `a` (this
    /// record's label, e.g. `here`) and `b` (`other`'s, e.g. `in part.exr`).
    fn differences(&self, other: &RenderRecord, a: &str, b: &str) -> Vec<String> {
        let mut d = Vec::new();
        let (sa, sb) = (&self.digest.scene, &other.digest.scene);
        if sa.1 != sb.1 {
            d.push(format!(
                "scene edited: the scene file differs ({} {a}, SHA-256 {}...; {} {b}, {}...)",
                sa.0,
                short(&sa.1),
                sb.0,
                short(&sb.1)
            ));
        }
        for (path, ha) in &self.digest.inputs {
            match other.digest.inputs.iter().find(|(p, _)| p == path) {
                Some((_, hb)) if hb == ha => {}
                Some((_, hb)) => d.push(format!(
                    "{} {path} changed (SHA-256 {}... {a}, {}... {b})",
                    input_kind(path),
                    short(ha),
                    short(hb)
                )),
                None => d.push(format!(
                    "{} {path} referenced {a}, not {b}",
                    input_kind(path)
                )),
            }
        }
        for (path, _) in &other.digest.inputs {
            if !self.digest.inputs.iter().any(|(p, _)| p == path) {
                d.push(format!(
                    "{} {path} referenced {b}, not {a}",
                    input_kind(path)
                ));
            }
        }
        if self.integrator != other.integrator {
            d.push(format!(
                "integrator {} {a}, {} {b}",
                self.integrator, other.integrator
            ));
        }
        let mut names: Vec<&str> = self
            .settings
            .iter()
            .chain(&other.settings)
            .map(|(n, _)| n.as_str())
            .collect();
        names.sort_unstable();
        names.dedup();
        let get = |r: &RenderRecord, n: &str| {
            r.settings
                .iter()
                .find(|(k, _)| k == n)
                .map(|(_, v)| v.clone())
        };
        for n in names {
            let (va, vb) = (get(self, n), get(other, n));
            if va != vb {
                let show = |v: Option<String>| v.unwrap_or_else(|| "not set".into());
                d.push(format!("setting {n}: {} {a}, {} {b}", show(va), show(vb)));
            }
        }
        if self.seed != other.seed {
            d.push(format!("seed {} {a}, {} {b}", self.seed, other.seed));
        }
        if self.unit != other.unit {
            d.push(format!("counts {} {a}, {} {b}", self.unit, other.unit));
        }
        if self.total != other.total {
            d.push(format!(
                "schedule total {} {a}, {} {b}",
                total_name(self.total),
                total_name(other.total)
            ));
        }
        d
    }
}

/// JSON with every non-ASCII character as a `\uXXXX` escape (EXR text is Latin-1).
fn ascii_json<T: Serialize>(v: &T, path: &Path) -> Result<String> {
    let s = serde_json::to_string(v)
        .map_err(|e| Error::format(path, format!("encoding the record: {e}")))?;
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        if c.is_ascii() {
            out.push(c);
        } else {
            let mut buf = [0u16; 2];
            for u in c.encode_utf16(&mut buf) {
                out.push_str(&format!("\\u{u:04x}"));
            }
        }
    }
    Ok(out)
}

/// Writes `film` (its per-pixel `f64` sums and its weight, [`Film::samples`]) losslessly,
/// the visible mean RGB, the record and the usual [`ExrMetadata`], atomically
/// ([`super::write_atomic`]). The format is in the module docs.
///
/// # Errors
/// [`Error::Io`] or [`Error::Format`] naming `path`.
pub fn write_checkpoint(
    path: &Path,
    film: &Film,
    record: &RenderRecord,
    meta: &ExrMetadata,
) -> Result<()> {
    if !record.integrator.is_ascii() {
        return Err(Error::format(
            path,
            format!(
                "integrator name: expected ASCII, found `{}`",
                record.integrator
            ),
        ));
    }
    let sums = film.sums();
    let mut channels = Vec::with_capacity(6);
    for (c, name) in RGB.iter().enumerate() {
        let bits: Vec<u64> = sums.iter().map(|s| s[c].to_bits()).collect();
        channels.push((
            format!("sum.hi.{name}"),
            ChannelData::U32(bits.iter().map(|b| (b >> 32) as u32).collect()),
        ));
        channels.push((
            format!("sum.lo.{name}"),
            ChannelData::U32(bits.iter().map(|b| *b as u32).collect()),
        ));
    }
    let text = vec![
        (ATTR_DIGEST.to_string(), ascii_json(&record.digest, path)?),
        (ATTR_INTEGRATOR.to_string(), record.integrator.clone()),
        (
            ATTR_SETTINGS.to_string(),
            ascii_json(&record.settings, path)?,
        ),
        (ATTR_SEED.to_string(), record.seed.to_string()),
        (ATTR_UNIT.to_string(), record.unit.name().to_string()),
        (ATTR_TOTAL.to_string(), total_name(record.total)),
        (ATTR_HELD.to_string(), record.held.to_string()),
        (ATTR_WEIGHT.to_string(), film.samples().to_string()),
    ];
    let extras = ExrExtras {
        channels,
        text,
        ints: vec![(ATTR_CHECKPOINT.to_string(), FORMAT_VERSION)],
    };
    write_exr_with(
        path,
        film.width(),
        film.height(),
        &film.image(),
        meta,
        &extras,
    )
}

/// Reads a checkpoint back: the film (sums and weight, bit for bit as written) and the
/// record.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened; [`Error::Format`] naming the file when
/// it is not an EXR, is an EXR but not a hashbeam checkpoint, or has a missing or
/// malformed channel or attribute (named, with what was expected and found).
pub fn read_checkpoint(path: &Path) -> Result<(Film, RenderRecord)> {
    read_checkpoint_with_meta(path).map(|(f, r, _)| (f, r))
}

/// [`read_checkpoint`] plus the [`ExrMetadata`] attributes (empty or zero where absent).
///
/// # Errors
/// As [`read_checkpoint`].
pub fn read_checkpoint_with_meta(path: &Path) -> Result<(Film, RenderRecord, ExrMetadata)> {
    let exr = read_exr_all(path).map_err(|e| match e {
        Error::Format { file, what } => Error::Format {
            file,
            what: format!("not a hashbeam checkpoint: {what}"),
        },
        other => other,
    })?;
    let version = exr.int(ATTR_CHECKPOINT).ok_or_else(|| {
        Error::format(
            path,
            format!(
                "an EXR image, but not a hashbeam checkpoint: it has no `{ATTR_CHECKPOINT}` \
                 attribute (only images written by `hashbeam render` or `hashbeam merge` \
                 carry the sums and the record that merge and resume need)"
            ),
        )
    })?;
    if version != FORMAT_VERSION {
        return Err(Error::format(
            path,
            format!(
                "attribute `{ATTR_CHECKPOINT}`: expected checkpoint format version \
                 {FORMAT_VERSION}, found {version}"
            ),
        ));
    }
    let attr = |name: &str| {
        exr.text(name).ok_or_else(|| {
            Error::format(
                path,
                format!("checkpoint attribute `{name}`: expected a string, found none"),
            )
        })
    };
    let bad = |name: &str, expected: &str, found: &str| {
        Error::format(
            path,
            format!("checkpoint attribute `{name}`: expected {expected}, found `{found}`"),
        )
    };
    let digest_text = attr(ATTR_DIGEST)?;
    let digest: SceneDigest = serde_json::from_str(digest_text).map_err(|e| {
        bad(
            ATTR_DIGEST,
            &format!("the scene digest as JSON ({e})"),
            digest_text,
        )
    })?;
    let settings_text = attr(ATTR_SETTINGS)?;
    let settings: Vec<(String, String)> = serde_json::from_str(settings_text).map_err(|e| {
        bad(
            ATTR_SETTINGS,
            &format!("a JSON list of [name, value] ({e})"),
            settings_text,
        )
    })?;
    let seed_text = attr(ATTR_SEED)?;
    let seed = seed_text
        .trim()
        .parse()
        .map_err(|_| bad(ATTR_SEED, "an unsigned 64-bit integer", seed_text))?;
    let unit_text = attr(ATTR_UNIT)?;
    let unit = unit_text
        .parse()
        .map_err(|e: String| bad(ATTR_UNIT, &e, unit_text))?;
    let total_text = attr(ATTR_TOTAL)?;
    let total = match total_text.trim() {
        "unbounded" => None,
        t => Some(t.parse().map_err(|_| {
            bad(
                ATTR_TOTAL,
                "an unsigned 32-bit integer or `unbounded`",
                total_text,
            )
        })?),
    };
    let held_text = attr(ATTR_HELD)?;
    let held = held_text
        .parse()
        .map_err(|e: String| bad(ATTR_HELD, &e, held_text))?;
    let weight_text = attr(ATTR_WEIGHT)?;
    let weight: u64 = weight_text
        .trim()
        .parse()
        .map_err(|_| bad(ATTR_WEIGHT, "an unsigned 64-bit integer", weight_text))?;
    let record = RenderRecord {
        digest,
        integrator: attr(ATTR_INTEGRATOR)?.to_string(),
        settings,
        seed,
        unit,
        total,
        held,
    };
    let film = film_from_channels(path, &exr, weight)?;
    let meta = ExrMetadata {
        command_line: exr.text("hashbeam.command").unwrap_or("").to_string(),
        scene: exr.text("hashbeam.scene").unwrap_or("").to_string(),
        integrator: exr.text("hashbeam.integrator").unwrap_or("").to_string(),
        spp: exr.int("hashbeam.spp").unwrap_or(0).max(0) as u64,
        seed: exr
            .text("hashbeam.seed")
            .and_then(|s| s.trim().parse().ok())
            .unwrap_or(0),
        render_time_s: exr.f64("hashbeam.renderTime").unwrap_or(0.0),
    };
    Ok((film, record, meta))
}

/// The film of a checkpoint's sum channels.
fn film_from_channels(path: &Path, exr: &ExrContents, weight: u64) -> Result<Film> {
    let n = exr.width as usize * exr.height as usize;
    let channel = |name: String| -> Result<&[u32]> {
        match exr.channel(&name) {
            Some(ChannelData::U32(v)) if v.len() == n => Ok(v),
            Some(ChannelData::U32(v)) => Err(Error::format(
                path,
                format!(
                    "checkpoint channel `{name}`: expected {n} samples, found {}",
                    v.len()
                ),
            )),
            Some(ChannelData::F32(_)) => Err(Error::format(
                path,
                format!("checkpoint channel `{name}`: expected uint samples, found float"),
            )),
            None => Err(Error::format(
                path,
                format!("checkpoint channel `{name}`: expected a uint channel, found none"),
            )),
        }
    };
    let mut sums = vec![[0.0f64; 3]; n];
    for (c, name) in RGB.iter().enumerate() {
        let hi = channel(format!("sum.hi.{name}"))?;
        let lo = channel(format!("sum.lo.{name}"))?;
        for (s, (h, l)) in sums.iter_mut().zip(hi.iter().zip(lo)) {
            s[c] = f64::from_bits(((*h as u64) << 32) | *l as u64);
        }
    }
    Film::from_sums(exr.width, exr.height, sums, weight)
}

/// Sums parts of the same render: the sums and weights added (in the order of the
/// parts' first pass, so the result does not depend on the order given), the held
/// ranges united. The record is the first part's with the union of the ranges.
///
/// # Errors
/// [`Error::Argument`] for no parts; [`Error::Incompatible`] naming the file for a
/// part of another render (each difference named, see
/// [`RenderRecord::check_same_render`]), of another image size, or holding passes
/// that another part holds too (both files and the overlap named).
pub fn merge(parts: &[(PathBuf, Film, RenderRecord)]) -> Result<(Film, RenderRecord)> {
    let Some((p0, f0, r0)) = parts.first() else {
        return Err(Error::Argument {
            arg: "parts".into(),
            expected: "at least one checkpoint".into(),
            found: "none".into(),
        });
    };
    let name0 = p0.display().to_string();
    for (p, f, r) in &parts[1..] {
        let name = p.display().to_string();
        let d = r0.differences(r, &format!("in {name0}"), &format!("in {name}"));
        if !d.is_empty() {
            return Err(Error::Incompatible {
                file: p.clone(),
                what: format!("not the same render as {name0}: {}", d.join("; ")),
            });
        }
        if (f.width(), f.height()) != (f0.width(), f0.height()) {
            return Err(Error::Incompatible {
                file: p.clone(),
                what: format!(
                    "image size {} x {} differs from {name0}'s {} x {}",
                    f.width(),
                    f.height(),
                    f0.width(),
                    f0.height()
                ),
            });
        }
    }
    for (i, (pi, _, ri)) in parts.iter().enumerate() {
        for (pj, _, rj) in &parts[..i] {
            if let Some(o) = rj.held.overlaps(&ri.held) {
                return Err(Error::Incompatible {
                    file: pi.clone(),
                    what: format!(
                        "holds {} {}..{}, which {} holds too (overlapping ranges: {} in {}, {} in {})",
                        r0.unit,
                        o.start,
                        o.end,
                        pj.display(),
                        rj.held,
                        pj.display(),
                        ri.held,
                        pi.display()
                    ),
                });
            }
        }
    }
    let mut order: Vec<usize> = (0..parts.len()).collect();
    order.sort_by_key(|&i| (parts[i].2.held.ranges().first().map(|r| r.start), i));
    let mut film = Film::new(f0.width(), f0.height());
    let mut record = r0.clone();
    record.held = RangeSet::new();
    for i in order {
        let (_, f, r) = &parts[i];
        film.add_sums(f.sums());
        film.add_samples(f.samples());
        record.held = record.held.union(&r.held);
    }
    Ok((film, record))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MAX: u32 = 64;

    fn bits(s: &RangeSet) -> Vec<bool> {
        (0..MAX).map(|i| s.contains(i)).collect()
    }

    fn canonical(s: &RangeSet) -> bool {
        s.0.iter().all(|r| r.start < r.end) && s.0.windows(2).all(|w| w[0].end < w[1].start)
    }

    fn ranges() -> impl Strategy<Value = Vec<(u32, u32)>> {
        prop::collection::vec((0..MAX, 0..MAX), 0..8)
    }

    fn build(v: &[(u32, u32)]) -> (RangeSet, Vec<bool>) {
        let mut s = RangeSet::new();
        let mut b = vec![false; MAX as usize];
        for &(x, y) in v {
            let (lo, hi) = (x.min(y), x.max(y));
            s.insert(lo..hi);
            for k in lo..hi {
                b[k as usize] = true;
            }
        }
        (s, b)
    }

    proptest! {
        #[test]
        fn matches_a_bitset(a in ranges(), b in ranges(), total in 0..MAX) {
            let (sa, ba) = build(&a);
            let (sb, bb) = build(&b);
            prop_assert!(canonical(&sa));
            prop_assert_eq!(bits(&sa), ba.clone());
            prop_assert_eq!(sa.len(), ba.iter().filter(|&&x| x).count() as u64);
            let u = sa.union(&sb);
            prop_assert!(canonical(&u));
            let bu: Vec<bool> = ba.iter().zip(&bb).map(|(x, y)| *x || *y).collect();
            prop_assert_eq!(bits(&u), bu);
            let i = sa.intersection(&sb);
            prop_assert!(canonical(&i));
            let bi: Vec<bool> = ba.iter().zip(&bb).map(|(x, y)| *x && *y).collect();
            prop_assert_eq!(bits(&i), bi.clone());
            match sa.overlaps(&sb) {
                None => prop_assert!(!bi.contains(&true)),
                Some(o) => {
                    let first = bi.iter().position(|&x| x).unwrap() as u32;
                    prop_assert_eq!(o.start, first);
                    prop_assert!((o.start..o.end).all(|k| bi[k as usize]));
                    prop_assert!(o.end == MAX || !bi[o.end as usize]);
                }
            }
            let m = sa.missing(total);
            prop_assert!(canonical(&m));
            let bm: Vec<bool> = (0..MAX).map(|k| k < total && !ba[k as usize]).collect();
            prop_assert_eq!(bits(&m), bm);
            // the text form round-trips
            prop_assert_eq!(sa.to_string().parse::<RangeSet>().unwrap(), sa.clone());
            let from_iter: RangeSet = sa.ranges().iter().rev().cloned().collect();
            prop_assert_eq!(from_iter, sa.clone());
            prop_assert_eq!(sa.iter().collect::<Vec<_>>(),
                (0..MAX).filter(|&k| ba[k as usize]).collect::<Vec<_>>());
        }
    }

    #[test]
    fn parse_errors_say_what_was_expected() {
        for s in ["3", "a..b", "4..2", "2..2", "1..3,", "-1..2"] {
            let e = s.parse::<RangeSet>().unwrap_err();
            assert!(e.contains("expected A..B"), "{s}: {e}");
        }
        assert_eq!("none".parse::<RangeSet>().unwrap(), RangeSet::new());
        assert_eq!(RangeSet::new().to_string(), "none");
        assert_eq!(
            " 8..12 , 0..4,2..5"
                .parse::<RangeSet>()
                .unwrap()
                .to_string(),
            "0..5, 8..12"
        );
    }

    #[test]
    fn ascii_json_escapes_and_round_trips() {
        let v = vec![("é".to_string(), "𝄞 x".to_string())];
        let s = ascii_json(&v, Path::new("x")).unwrap();
        assert!(s.is_ascii(), "{s}");
        let back: Vec<(String, String)> = serde_json::from_str(&s).unwrap();
        assert_eq!(back, v);
    }
}
