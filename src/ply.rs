//! Photon-sphere sets as PLY files (with `geometry::mesh`'s PLY mesh reader, the only
//! users of `ply-rs-bw`).
//!
//! A sphere set is one `vertex` element with these properties (any order; other
//! properties and the values of other elements are ignored, so files written by MeshLab,
//! CloudCompare or Blender load as long as they carry the four required ones; every
//! declared element must still be present, and nothing may follow them):
//!
//! | property | meaning | required | accepted types |
//! |---|---|---|---|
//! | `x`, `y`, `z` | centre (world units) | yes | `float`, `double` |
//! | `radius` | radius (world units), `>= 0` | yes | `float`, `double` |
//! | `r`, `g`, `b` | photon power (linear RGB, W) | all three or none | `float`, `double` |
//! | `dx`, `dy`, `dz` | photon direction of travel | all three or none | `float`, `double` |
//!
//! `double` values are rounded to `f32`; a value that is not finite as `f32` (or a
//! negative radius) is an error naming the vertex. Integer and list types for these
//! properties are rejected (an `uchar radius` is almost certainly not a radius in world
//! units). All three PLY encodings are read (`binary_little_endian`,
//! `binary_big_endian`, `ascii`); [`write_ply`] writes `binary_little_endian` with
//! `float` properties, which MeshLab, CloudCompare and Blender open as a point cloud
//! (the extra properties become scalar fields).
//!
//! # Malformed files
//!
//! Every failure is an [`Error`] naming the file, what was expected and what was found;
//! nothing panics. Refused besides bad values: a `format` version other than 1.0, a
//! binary header over an ASCII body, ASCII rows with more or fewer values than their
//! properties (naming the line), and any data after the declared elements. The reader never allocates the header's claimed element count up
//! front: before reading a binary payload it checks that the file is long enough for the
//! declared count (`count x bytes per vertex`), so a header claiming 4e9 vertices in a
//! 1 KB file fails at once; beyond that, `ply-rs-bw` caps its pre-allocation at 65536
//! elements and grows only as data arrives.
//!
//! Cost: reading is O(n) with one property-name match per value (about 10^7 values/s);
//! memory is the returned set (16 bytes per sphere, 12 more for each optional triple).

use crate::error::{Error, Result};
use crate::index::Sphere;
use crate::math::Vec3;
use crate::spectrum::Rgb;
use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Addable, ElementDef, Encoding, Header, PropertyAccess, PropertyAccessResult, PropertyDef,
    PropertyType, ScalarType, Version,
};
use ply_rs_bw::writer::Writer;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// A photon-sphere set: spheres and optional per-photon power and direction.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SphereSet {
    /// Centres and radii.
    pub spheres: Vec<Sphere>,
    /// Photon power per sphere (same length as `spheres`), if the file has `r, g, b`.
    pub power: Option<Vec<Rgb>>,
    /// Photon direction per sphere (same length as `spheres`), if the file has `dx, dy, dz`.
    pub direction: Option<Vec<Vec3>>,
}

impl SphereSet {
    /// A set of spheres without power or direction.
    pub fn from_spheres(spheres: Vec<Sphere>) -> Self {
        Self {
            spheres,
            power: None,
            direction: None,
        }
    }
}

/// The ten known properties, in the order [`write_ply`] writes them.
const NAMES: [&str; 10] = ["x", "y", "z", "radius", "r", "g", "b", "dx", "dy", "dz"];

fn slot(name: &str) -> Option<usize> {
    match name {
        "x" => Some(0),
        "y" => Some(1),
        "z" => Some(2),
        "radius" => Some(3),
        "r" => Some(4),
        "g" => Some(5),
        "b" => Some(6),
        "dx" => Some(7),
        "dy" => Some(8),
        "dz" => Some(9),
        _ => None,
    }
}

/// One vertex as `ply-rs-bw` sees it: the ten known values (unknown properties are
/// ignored).
#[derive(Clone, Copy, Debug, Default)]
struct Vertex([f32; 10]);

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex([0.0; 10])
    }

    fn set_float(&mut self, name: &str, value: f32) -> PropertyAccessResult {
        match slot(name) {
            Some(i) => {
                self.0[i] = value;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::Ignored,
        }
    }

    fn set_double(&mut self, name: &str, value: f64) -> PropertyAccessResult {
        match slot(name) {
            Some(i) => {
                self.0[i] = value as f32;
                PropertyAccessResult::Set
            }
            None => PropertyAccessResult::Ignored,
        }
    }

    fn get_float(&self, name: &str) -> Option<f32> {
        slot(name).map(|i| self.0[i])
    }
}

/// An element whose values are all ignored (elements before `vertex`).
struct Skip;

impl PropertyAccess for Skip {
    fn new() -> Self {
        Skip
    }
}

/// Counts the bytes read from the file (to know where the header ends) and keeps the
/// first [`HEAD_KEEP`] of them (to re-read the header text).
struct Counting<R> {
    inner: R,
    read: u64,
    head: Vec<u8>,
}

/// Bytes of the file kept for the duplicate-name check.
const HEAD_KEEP: usize = 1 << 20;

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read += n as u64;
        let keep = n.min(HEAD_KEEP.saturating_sub(self.head.len()));
        self.head.extend_from_slice(&buf[..keep]);
        Ok(n)
    }
}

fn scalar_name(t: &ScalarType) -> &'static str {
    match t {
        ScalarType::Char => "char",
        ScalarType::UChar => "uchar",
        ScalarType::Short => "short",
        ScalarType::UShort => "ushort",
        ScalarType::Int => "int",
        ScalarType::UInt => "uint",
        ScalarType::Float => "float",
        ScalarType::Double => "double",
    }
}

fn scalar_size(t: &ScalarType) -> u64 {
    match t {
        ScalarType::Char | ScalarType::UChar => 1,
        ScalarType::Short | ScalarType::UShort => 2,
        ScalarType::Int | ScalarType::UInt | ScalarType::Float => 4,
        ScalarType::Double => 8,
    }
}

/// The fewest payload bytes `e` can occupy in `encoding` (lists count as empty).
fn min_bytes(e: &ElementDef, encoding: Encoding) -> u64 {
    let per: u64 = e
        .properties
        .values()
        .map(|p| match (&p.data_type, encoding) {
            (_, Encoding::Ascii) => 2, // one digit and a separator
            (PropertyType::Scalar(t), _) => scalar_size(t),
            (PropertyType::List(count, _), _) => scalar_size(count),
        })
        .sum();
    (e.count as u64).saturating_mul(per)
}

/// Duplicate element or property names in the raw header text (`ply-rs-bw` keeps the
/// last of each, which would misalign the payload).
fn find_duplicate(header_text: &[u8]) -> Option<String> {
    let text = String::from_utf8_lossy(header_text);
    let mut elements: Vec<&str> = Vec::new();
    let mut props: Vec<&str> = Vec::new();
    for line in text.lines() {
        let mut words = line.split_whitespace();
        match words.next() {
            Some("element") => {
                let name = words.next().unwrap_or("");
                if elements.contains(&name) {
                    return Some(format!("element `{name}` is declared twice"));
                }
                elements.push(name);
                props.clear();
            }
            Some("property") => {
                let name = words.last().unwrap_or("");
                if props.contains(&name) {
                    let el = elements.last().copied().unwrap_or("");
                    return Some(format!("element `{el}` declares property `{name}` twice"));
                }
                props.push(name);
            }
            Some("end_header") => break,
            _ => {}
        }
    }
    None
}

/// Reads a sphere set from a PLY file.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened or read; [`Error::Format`] for a
/// malformed header or payload, a missing or mistyped property, or a file shorter than
/// its header declares; [`Error::Invalid`] for a non-finite value or a negative radius
/// (naming the vertex).
pub fn read_ply(path: &Path) -> Result<SphereSet> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let len = file.metadata().ok().map(|m| m.len());
    read_ply_from(file, path, len)
}

/// Reads a sphere set from any reader; `name` is the file named in errors and `len` the
/// total length of the input when known (it enables the early truncation check).
///
/// # Errors
/// As [`read_ply`].
pub fn read_ply_from<R: Read>(source: R, name: &Path, len: Option<u64>) -> Result<SphereSet> {
    let file = name.to_path_buf();
    let fmt = |what: String| Error::format(file.clone(), what);
    let mut reader = Reader::new(BufReader::new(Counting {
        inner: source,
        read: 0,
        head: Vec::new(),
    }));
    let vparser = Parser::<Vertex>::new();
    let header = vparser
        .read_header(&mut reader)
        .map_err(|e| fmt(format!("invalid PLY header: {e}")))?;
    let header_len = {
        let buf = reader.get_mut();
        buf.get_ref().read - buf.buffer().len() as u64
    };
    {
        let head = &reader.get_ref().get_ref().head;
        let end = (header_len as usize).min(head.len());
        if let Some(dup) = find_duplicate(&head[..end]) {
            return Err(fmt(format!("invalid PLY header: {dup}")));
        }
    }

    if (header.version.major, header.version.minor) != (1, 0) {
        return Err(fmt(format!(
            "invalid PLY header: expected `format {} 1.0` (the only PLY version), found \
             version {}.{}",
            header.encoding, header.version.major, header.version.minor
        )));
    }
    let header_lines = {
        let head = &reader.get_ref().get_ref().head;
        let end = (header_len as usize).min(head.len());
        head[..end].iter().filter(|&&b| b == b'\n').count()
    };
    if header.encoding != Encoding::Ascii {
        let peek = reader
            .get_mut()
            .fill_buf()
            .map_err(|e| Error::io(&file, e))?;
        let peek = &peek[..peek.len().min(512)];
        if looks_like_ascii_numbers(peek) {
            let first = String::from_utf8_lossy(peek.split(|&b| b == b'\n').next().unwrap_or(b""))
                .trim()
                .to_string();
            return Err(fmt(format!(
                "the header declares `format {}`, but the data after `end_header` is ASCII \
                 text (line {}: `{first}`); expected binary data, or `format ascii 1.0`",
                header.encoding,
                header_lines + 1
            )));
        }
    }

    // Which element is `vertex`, and what precedes it.
    let Some(vpos) = header.elements.keys().position(|k| k == "vertex") else {
        let found: Vec<&str> = header.elements.keys().map(String::as_str).collect();
        return Err(fmt(format!(
            "expected an element `vertex`, found elements [{}]",
            found.join(", ")
        )));
    };
    let elements: Vec<&ElementDef> = header.elements.values().collect();
    let vdef = elements[vpos];
    let cols = check_vertex_properties(vdef).map_err(fmt)?;

    // Early check of the declared size against the file length.
    if let Some(len) = len {
        let remaining = len.saturating_sub(header_len);
        let needed = elements.iter().fold(0u64, |acc, e| {
            acc.saturating_add(min_bytes(e, header.encoding))
        });
        if needed > remaining {
            let per = min_bytes(
                &ElementDef {
                    count: 1,
                    ..vdef.clone()
                },
                header.encoding,
            );
            return Err(fmt(format!(
                "truncated or absurd size: the header declares {} vertices ({} {} bytes each{}), \
                 needing at least {} bytes of data, but only {} bytes follow the header",
                vdef.count,
                if header.encoding == Encoding::Ascii {
                    "at least"
                } else {
                    "exactly"
                },
                per,
                if elements.len() > 1 {
                    ", with the other elements"
                } else {
                    ""
                },
                needed,
                remaining
            )));
        }
    }

    // Skip the elements before `vertex`, read it, and skip those after it (every
    // declared element is read, so that bytes after the declared body are found).
    let skip = Parser::<Skip>::new();
    let mut line = header_lines;
    let mut vertices = Vec::new();
    for (k, e) in elements.iter().enumerate() {
        if header.encoding == Encoding::Ascii {
            if k == vpos {
                vertices = read_ascii_rows(&vparser, reader.get_mut(), e, &mut line, &file)?;
            } else {
                read_ascii_rows(&skip, reader.get_mut(), e, &mut line, &file)?;
            }
            continue;
        }
        if k == vpos {
            vertices = vparser
                .read_payload_for_element(&mut reader, vdef, &header)
                .map_err(|err| {
                    fmt(format!(
                        "reading {} vertices ({}): {err}",
                        vdef.count, header.encoding
                    ))
                })?;
        } else {
            skip.read_payload_for_element(&mut reader, e, &header)
                .map_err(|err| {
                    fmt(format!(
                        "reading element `{}` ({}): {err}",
                        e.name, header.encoding
                    ))
                })?;
        }
    }
    check_end(reader.get_mut(), header.encoding, len, line, &file)?;
    if vertices.len() != vdef.count {
        return Err(fmt(format!(
            "expected {} vertices, found {}",
            vdef.count,
            vertices.len()
        )));
    }
    to_set(&vertices, cols, &file)
}

/// True when `peek` (the first bytes after a binary header) reads as rows of ASCII
/// numbers: only digits, signs, points, exponents and whitespace, with a line break.
fn looks_like_ascii_numbers(peek: &[u8]) -> bool {
    !peek.is_empty()
        && peek.contains(&b'\n')
        && peek.iter().any(u8::is_ascii_digit)
        && peek
            .iter()
            .all(|b| b.is_ascii_digit() || b" \t\r\n+-.eE".contains(b))
}

/// How many values an ASCII row of `def` must hold (a list counts its length token and
/// its items); `None` when a list length does not parse (the row parser reports it).
fn expected_values(def: &ElementDef, row: &str) -> Option<usize> {
    let mut toks = row.split_whitespace();
    let mut n = 0;
    for p in def.properties.values() {
        match p.data_type {
            PropertyType::Scalar(_) => {
                n += 1;
                toks.next();
            }
            PropertyType::List(..) => {
                let items: usize = toks.next()?.parse().ok()?;
                n += 1 + items;
                for _ in 0..items {
                    toks.next();
                }
            }
        }
    }
    Some(n)
}

/// Reads the `def.count` ASCII rows of one element, one line each, checking that each
/// row has exactly the values its properties declare (`ply-rs-bw` ignores extra ones).
/// `line` is the last line read so far (1-based), advanced per row.
fn read_ascii_rows<E: PropertyAccess, R: BufRead>(
    parser: &Parser<E>,
    reader: &mut R,
    def: &ElementDef,
    line: &mut usize,
    file: &Path,
) -> Result<Vec<E>> {
    let mut out = Vec::new();
    let mut row = String::new();
    for i in 0..def.count {
        row.clear();
        *line += 1;
        let err = |msg: String| Error::Syntax {
            file: file.to_path_buf(),
            line: *line,
            column: 1,
            msg,
        };
        if reader.read_line(&mut row).map_err(|e| Error::io(file, e))? == 0 {
            return Err(err(format!(
                "expected {} rows of element `{}`, found {i} (end of file)",
                def.count, def.name
            )));
        }
        let found = row.split_whitespace().count();
        if let Some(expected) = expected_values(def, &row)
            && expected != found
        {
            return Err(err(format!(
                "row {i} of element `{}`: expected {expected} values (its properties: {}), \
                 found {found}",
                def.name,
                def.properties
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
        let e = parser
            .read_ascii_element(&row, def)
            .map_err(|e| err(format!("row {i} of element `{}`: {e}", def.name)))?;
        out.push(e);
    }
    Ok(out)
}

/// Fails when anything follows the declared body: any byte in a binary file, anything
/// but whitespace in an ASCII one. `line` is the last line of the body.
fn check_end<R: Read>(
    reader: &mut BufReader<Counting<R>>,
    encoding: Encoding,
    len: Option<u64>,
    line: usize,
    file: &Path,
) -> Result<()> {
    let consumed = reader.get_ref().read - reader.buffer().len() as u64;
    let mut rest = Vec::new();
    Read::by_ref(reader)
        .take(4096)
        .read_to_end(&mut rest)
        .map_err(|e| Error::io(file, e))?;
    let extra = match len {
        Some(len) => len.saturating_sub(consumed).to_string(),
        None if rest.len() == 4096 => "4096 or more".to_string(),
        None => rest.len().to_string(),
    };
    if encoding == Encoding::Ascii {
        if let Some(at) = rest.iter().position(|b| !b.is_ascii_whitespace()) {
            let line = line + 1 + rest[..at].iter().filter(|&&b| b == b'\n').count();
            let text: String = String::from_utf8_lossy(&rest[at..])
                .lines()
                .next()
                .unwrap_or("")
                .chars()
                .take(40)
                .collect();
            return Err(Error::Syntax {
                file: file.to_path_buf(),
                line,
                column: 1,
                msg: format!(
                    "expected the end of the file after the declared elements, found `{text}`"
                ),
            });
        }
    } else if !rest.is_empty() {
        return Err(Error::format(
            file,
            format!(
                "{extra} bytes follow the body the header declares (which ends at byte \
                 {consumed}); expected the end of the file (wrong element count?)"
            ),
        ));
    }
    Ok(())
}

/// Which optional triples are present.
#[derive(Clone, Copy)]
struct Columns {
    power: bool,
    direction: bool,
}

fn check_vertex_properties(vdef: &ElementDef) -> std::result::Result<Columns, String> {
    let mut present = [false; 10];
    for p in vdef.properties.values() {
        let Some(i) = slot(&p.name) else { continue };
        match &p.data_type {
            PropertyType::Scalar(ScalarType::Float | ScalarType::Double) => {}
            PropertyType::Scalar(t) => {
                return Err(format!(
                    "vertex property `{}`: expected type float or double, found {}",
                    p.name,
                    scalar_name(t)
                ));
            }
            PropertyType::List(c, t) => {
                return Err(format!(
                    "vertex property `{}`: expected a scalar float or double, found a list \
                     ({} count, {} values)",
                    p.name,
                    scalar_name(c),
                    scalar_name(t)
                ));
            }
        }
        present[i] = true;
    }
    let found = || {
        vdef.properties
            .values()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    };
    let missing: Vec<&str> = (0..4).filter(|&i| !present[i]).map(|i| NAMES[i]).collect();
    if !missing.is_empty() {
        return Err(format!(
            "expected vertex properties x, y, z, radius; missing {} (found: {})",
            missing.join(", "),
            found()
        ));
    }
    let triple = |from: usize, what: &str| -> std::result::Result<bool, String> {
        let n = present[from..from + 3].iter().filter(|&&b| b).count();
        match n {
            0 => Ok(false),
            3 => Ok(true),
            _ => Err(format!(
                "expected all of {} or none of them ({what}), found: {}",
                NAMES[from..from + 3].join(", "),
                found()
            )),
        }
    };
    Ok(Columns {
        power: triple(4, "photon power")?,
        direction: triple(7, "photon direction")?,
    })
}

fn to_set(vertices: &[Vertex], cols: Columns, file: &Path) -> Result<SphereSet> {
    for (i, v) in vertices.iter().enumerate() {
        for (k, &value) in v.0.iter().enumerate() {
            let used = k < 4 || (cols.power && (4..7).contains(&k)) || (cols.direction && k >= 7);
            if used && !value.is_finite() {
                return Err(Error::invalid(
                    file,
                    format!("vertex[{i}].{}", NAMES[k]),
                    "a finite value (as f32)",
                    value,
                ));
            }
        }
        if v.0[3] < 0.0 {
            return Err(Error::invalid(
                file,
                format!("vertex[{i}].radius"),
                "a radius >= 0",
                v.0[3],
            ));
        }
    }
    let spheres = vertices
        .iter()
        .map(|v| Sphere::new(Vec3::new(v.0[0], v.0[1], v.0[2]), v.0[3]))
        .collect();
    let power = cols.power.then(|| {
        vertices
            .iter()
            .map(|v| Rgb::new(v.0[4], v.0[5], v.0[6]))
            .collect()
    });
    let direction = cols.direction.then(|| {
        vertices
            .iter()
            .map(|v| Vec3::new(v.0[7], v.0[8], v.0[9]))
            .collect()
    });
    Ok(SphereSet {
        spheres,
        power,
        direction,
    })
}

/// Writes a sphere set as a binary little-endian PLY file (`float` properties `x y z
/// radius`, then `r g b` and `dx dy dz` when present).
///
/// # Errors
/// [`Error::Io`] when the file cannot be written; [`Error::Invalid`] when `power` or
/// `direction` does not have one entry per sphere.
pub fn write_ply(path: &Path, set: &SphereSet) -> Result<()> {
    check_lengths(set, path)?;
    let file = File::create(path).map_err(|e| Error::io(path, e))?;
    let mut out = BufWriter::new(file);
    write_ply_to(&mut out, set, path)?;
    out.flush().map_err(|e| Error::io(path, e))
}

fn check_lengths(set: &SphereSet, path: &Path) -> Result<()> {
    let n = set.spheres.len();
    for (field, len) in [
        ("power", set.power.as_ref().map(Vec::len)),
        ("direction", set.direction.as_ref().map(Vec::len)),
    ] {
        if let Some(len) = len
            && len != n
        {
            return Err(Error::invalid(
                path,
                field,
                format!("one entry per sphere ({n})"),
                len,
            ));
        }
    }
    Ok(())
}

/// Writes a sphere set to any writer (see [`write_ply`]); `name` is named in errors.
///
/// # Errors
/// As [`write_ply`].
pub fn write_ply_to<W: Write>(out: &mut W, set: &SphereSet, name: &Path) -> Result<()> {
    check_lengths(set, name)?;
    let io = |e: std::io::Error| Error::io(PathBuf::from(name), e);
    let mut header = Header::new();
    header.encoding = Encoding::BinaryLittleEndian;
    header.version = Version { major: 1, minor: 0 };
    header.comments.push(
        "hashbeam photon spheres: centre x y z, radius, power r g b, direction dx dy dz".into(),
    );
    let mut def = ElementDef::new("vertex".to_string());
    def.count = set.spheres.len();
    let used: Vec<usize> = (0..10)
        .filter(|&k| k < 4 || (set.power.is_some() && k < 7) || (set.direction.is_some() && k >= 7))
        .collect();
    for &k in &used {
        def.properties.add(PropertyDef::new(
            NAMES[k].to_string(),
            PropertyType::Scalar(ScalarType::Float),
        ));
    }
    header.elements.add(def.clone());
    let writer = Writer::<Vertex>::new();
    writer.write_header(out, &header).map_err(io)?;
    for (i, s) in set.spheres.iter().enumerate() {
        let mut v = Vertex([0.0; 10]);
        v.0[..3].copy_from_slice(&s.center.to_array());
        v.0[3] = s.radius;
        if let Some(p) = &set.power {
            v.0[4..7].copy_from_slice(&[p[i].r, p[i].g, p[i].b]);
        }
        if let Some(d) = &set.direction {
            v.0[7..10].copy_from_slice(&d[i].to_array());
        }
        writer
            .write_little_endian_element(out, &v, &def)
            .map_err(io)?;
    }
    Ok(())
}
