//! Indexed triangle meshes: loaded from Wavefront OBJ (this file is the only user of
//! `tobj`) or Stanford PLY ([`TriangleMesh::load_ply`], ASCII or binary: `vertex` with
//! `x y z` and optional `nx ny nz`, `face` with a `vertex_indices` or `vertex_index`
//! list; polygons are triangulated as fans), or built for scene-level quads and boxes.
//!
//! Meshes are stored in world space (the scene's transform is applied once, at load).
//! Vertex normals and texture coordinates are kept when the OBJ has them for every
//! vertex; OBJ materials (`mtllib`, `usemtl`) are ignored: materials come from the scene
//! file. Polygons are triangulated by `tobj` (fans).

use crate::error::{Error, Result};
use crate::math::{Aabb, Mat3, Mat4, Vec2, Vec3};
use std::io::BufRead;
use std::path::Path;

/// An indexed triangle mesh in world space.
#[derive(Clone, Debug, Default)]
pub struct TriangleMesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Unit vertex normals, one per position, or empty.
    pub normals: Vec<Vec3>,
    /// Texture coordinates, one per position, or empty.
    pub uvs: Vec<Vec2>,
    /// Triangles as three indices into `positions`, counter-clockwise seen from the
    /// front (outside).
    pub indices: Vec<[u32; 3]>,
    /// Triangles `2i` and `2i + 1` make the planar parallelogram face `i` (the meshes of
    /// [`TriangleMesh::quad`] and [`TriangleMesh::cuboid`], also after an affine
    /// [`TriangleMesh::transform`] or a [`TriangleMesh::flip`]): the face's edges are
    /// known ([`TriangleMesh::quad_face`]), which the photon estimates use to
    /// renormalise their kernels there. False for loaded meshes.
    pub quad_faces: bool,
}

impl TriangleMesh {
    /// The parallelogram face of triangle `prim` as `(corner, edge, edge)` when the mesh
    /// has [`TriangleMesh::quad_faces`]: the two triangles' unshared vertices and their
    /// shared diagonal.
    ///
    /// ```
    /// use hashbeam::geometry::TriangleMesh;
    /// use hashbeam::math::Vec3;
    /// let m = TriangleMesh::quad(Vec3::ZERO, Vec3::X, Vec3::Z);
    /// let (c, e1, e2) = m.quad_face(1).unwrap();
    /// // the same parallelogram: its area and its four corners
    /// assert_eq!(e1.cross(e2).length(), 1.0);
    /// assert!([c, c + e1, c + e2, c + e1 + e2].contains(&Vec3::new(1.0, 0.0, 1.0)));
    /// ```
    pub fn quad_face(&self, prim: u32) -> Option<(Vec3, Vec3, Vec3)> {
        if !self.quad_faces {
            return None;
        }
        let first = (prim & !1) as usize;
        let [t0, t1] = [*self.indices.get(first)?, *self.indices.get(first + 1)?];
        // rotate t0 so that its vertex missing from t1 comes first
        let k = t0.iter().position(|i| !t1.contains(i))?;
        let (x, s1, s2) = (t0[k], t0[(k + 1) % 3], t0[(k + 2) % 3]);
        if !(t1.contains(&s1) && t1.contains(&s2)) {
            return None;
        }
        let p = |i: u32| self.positions[i as usize];
        Some((p(x), p(s1) - p(x), p(s2) - p(x)))
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len()
    }

    /// The three vertices of triangle `i`.
    #[inline]
    pub fn vertices(&self, i: u32) -> [Vec3; 3] {
        let [a, b, c] = self.indices[i as usize];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Area of triangle `i`.
    #[inline]
    pub fn triangle_area(&self, i: u32) -> f32 {
        let [a, b, c] = self.vertices(i);
        0.5 * (b - a).cross(c - a).length()
    }

    /// Bounding box of all vertices referenced by triangles.
    pub fn bounds(&self) -> Aabb {
        let mut b = Aabb::EMPTY;
        for p in &self.positions {
            b.grow(*p);
        }
        b
    }

    /// A parallelogram `corner + s edge_u + t edge_v`, `s, t in [0, 1]`, as two
    /// triangles; its front side faces `edge_u x edge_v`; `uv = (s, t)`.
    pub fn quad(corner: Vec3, edge_u: Vec3, edge_v: Vec3) -> Self {
        Self {
            positions: vec![
                corner,
                corner + edge_u,
                corner + edge_u + edge_v,
                corner + edge_v,
            ],
            normals: Vec::new(),
            uvs: vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(1.0, 0.0),
                Vec2::new(1.0, 1.0),
                Vec2::new(0.0, 1.0),
            ],
            indices: vec![[0, 1, 2], [0, 2, 3]],
            quad_faces: true,
        }
    }

    /// The axis-aligned box `[min, max]` as 12 triangles facing outwards, 8 shared
    /// vertices (so the closed surface is watertight).
    pub fn cuboid(min: Vec3, max: Vec3) -> Self {
        let p = |i: u32| {
            Vec3::new(
                if i & 1 != 0 { max.x } else { min.x },
                if i & 2 != 0 { max.y } else { min.y },
                if i & 4 != 0 { max.z } else { min.z },
            )
        };
        // faces as (a, b, c, d) counter-clockwise seen from outside
        let faces: [[u32; 4]; 6] = [
            [0, 4, 6, 2], // -x
            [1, 3, 7, 5], // +x
            [0, 1, 5, 4], // -y
            [2, 6, 7, 3], // +y
            [0, 2, 3, 1], // -z
            [4, 5, 7, 6], // +z
        ];
        let mut indices = Vec::with_capacity(12);
        for [a, b, c, d] in faces {
            indices.push([a, b, c]);
            indices.push([a, c, d]);
        }
        Self {
            positions: (0..8).map(p).collect(),
            normals: Vec::new(),
            uvs: Vec::new(),
            indices,
            quad_faces: true,
        }
    }

    /// Applies an affine transform: positions by `m`, normals by its inverse transpose;
    /// a mirroring transform (negative determinant) reverses the winding so that the
    /// front side stays the outside.
    pub fn transform(&mut self, m: &Mat4) {
        for p in &mut self.positions {
            *p = m.transform_point3(*p);
        }
        let m3 = Mat3::from_mat4(*m);
        let n_mat = m3.inverse().transpose();
        for n in &mut self.normals {
            *n = (n_mat * *n).normalize_or_zero();
        }
        if m3.determinant() < 0.0 {
            for t in &mut self.indices {
                t.swap(1, 2);
            }
        }
    }

    /// Loads a Wavefront OBJ file; every object and group of the file goes into one
    /// mesh.
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read; [`Error::Syntax`] with the line of
    /// a malformed statement; [`Error::Format`] for indices out of range, non-finite
    /// coordinates or a file without triangles.
    pub fn load_obj(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        check_obj_faces(path, &bytes)?;
        let mut reader = LineCounter {
            inner: std::io::Cursor::new(&bytes[..]),
            lines: 0,
        };
        let opts = tobj::LoadOptions {
            single_index: true,
            triangulate: true,
            ignore_points: true,
            ignore_lines: true,
        };
        let loaded = tobj::load_obj_buf(&mut reader, &opts, |_| {
            Err(tobj::LoadError::MaterialParseError)
        });
        let (models, _materials) = match loaded {
            Ok(m) => m,
            Err(tobj::LoadError::ReadError) => {
                return Err(Error::format(
                    path,
                    format!(
                        "read error near line {} (not a text OBJ file?)",
                        reader.lines.max(1)
                    ),
                ));
            }
            Err(e) => {
                return Err(Error::Syntax {
                    file: path.to_path_buf(),
                    line: reader.lines.max(1),
                    column: 1,
                    msg: format!("expected a valid OBJ statement, found {e}"),
                });
            }
        };
        let mut mesh = TriangleMesh::default();
        let mut all_normals = true;
        let mut all_uvs = true;
        for m in &models {
            let m = &m.mesh;
            let nv = m.positions.len() / 3;
            all_normals &= m.normals.len() == 3 * nv;
            all_uvs &= m.texcoords.len() == 2 * nv;
        }
        for model in &models {
            let m = &model.mesh;
            let base = mesh.positions.len() as u32;
            let nv = m.positions.len() / 3;
            for c in m.positions.chunks_exact(3) {
                let p = Vec3::new(c[0], c[1], c[2]);
                if !p.is_finite() {
                    return Err(Error::format(
                        path,
                        format!(
                            "object `{}`: expected finite vertex coordinates, found {p}",
                            model.name
                        ),
                    ));
                }
                mesh.positions.push(p);
            }
            if all_normals {
                for c in m.normals.chunks_exact(3) {
                    mesh.normals
                        .push(Vec3::new(c[0], c[1], c[2]).normalize_or_zero());
                }
            }
            if all_uvs {
                for c in m.texcoords.chunks_exact(2) {
                    mesh.uvs.push(Vec2::new(c[0], c[1]));
                }
            }
            for t in m.indices.chunks_exact(3) {
                if t.iter().any(|&i| i as usize >= nv) {
                    return Err(Error::format(
                        path,
                        format!(
                            "object `{}`: expected vertex indices below {nv}, found {t:?}",
                            model.name
                        ),
                    ));
                }
                mesh.indices.push([base + t[0], base + t[1], base + t[2]]);
            }
        }
        if mesh.normals.contains(&Vec3::ZERO) {
            mesh.normals.clear();
        }
        if mesh.indices.is_empty() {
            return Err(Error::format(
                path,
                "expected at least one face (an `f` statement), found none",
            ));
        }
        Ok(mesh)
    }
}

impl TriangleMesh {
    /// Loads a Stanford PLY mesh (ASCII or binary; other elements and properties are
    /// ignored). Vertex normals are kept when the file has `nx ny nz`.
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read; [`Error::Format`] naming the file for
    /// a malformed header or payload, a missing `x y z` or face list, a face of fewer
    /// than 3 vertices, an index out of range, non-finite coordinates, element counts
    /// the file is too short to hold, or a file without triangles.
    pub fn load_ply(path: &Path) -> Result<Self> {
        use ply_rs_bw::parser::{Parser, Reader};
        use ply_rs_bw::ply::{DefaultElement, Property};
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        let fmt = |what: String| Error::format(path, what);
        let parser = Parser::<DefaultElement>::new();
        let mut reader = Reader::new(std::io::BufReader::new(&bytes[..]));
        let header = parser
            .read_header(&mut reader)
            .map_err(|e| fmt(format!("expected a PLY header, found an error: {e}")))?;
        // every element row takes at least one byte: refuse counts the file cannot hold
        // before the reader allocates for them
        let rows: u64 = header.elements.values().map(|e| e.count as u64).sum();
        if rows > bytes.len() as u64 {
            return Err(fmt(format!(
                "expected element counts a file of {} bytes can hold, found {rows} rows",
                bytes.len()
            )));
        }
        let payload = parser
            .read_payload(&mut reader, &header)
            .map_err(|e| fmt(format!("expected a valid PLY payload, found an error: {e}")))?;
        let num = |e: &DefaultElement, k: &str| -> Option<f32> {
            Some(match e.get(k)? {
                Property::Float(v) => *v,
                Property::Double(v) => *v as f32,
                Property::Char(v) => *v as f32,
                Property::UChar(v) => *v as f32,
                Property::Short(v) => *v as f32,
                Property::UShort(v) => *v as f32,
                Property::Int(v) => *v as f32,
                Property::UInt(v) => *v as f32,
                _ => return None,
            })
        };
        let index_list = |e: &DefaultElement| -> Option<Vec<i64>> {
            let p = e.get("vertex_indices").or_else(|| e.get("vertex_index"))?;
            Some(match p {
                Property::ListChar(v) => v.iter().map(|&i| i as i64).collect(),
                Property::ListUChar(v) => v.iter().map(|&i| i as i64).collect(),
                Property::ListShort(v) => v.iter().map(|&i| i as i64).collect(),
                Property::ListUShort(v) => v.iter().map(|&i| i as i64).collect(),
                Property::ListInt(v) => v.iter().map(|&i| i as i64).collect(),
                Property::ListUInt(v) => v.iter().map(|&i| i as i64).collect(),
                _ => return None,
            })
        };
        let empty = Vec::new();
        let verts = payload.get("vertex").unwrap_or(&empty);
        let faces = payload.get("face").unwrap_or(&empty);
        let mut mesh = TriangleMesh::default();
        let mut normals = true;
        for (i, v) in verts.iter().enumerate() {
            let (Some(x), Some(y), Some(z)) = (num(v, "x"), num(v, "y"), num(v, "z")) else {
                return Err(fmt(format!(
                    "vertex {i}: expected numeric properties `x`, `y`, `z`, found {:?}",
                    v.keys().collect::<Vec<_>>()
                )));
            };
            let p = Vec3::new(x, y, z);
            if !p.is_finite() {
                return Err(fmt(format!(
                    "vertex {i}: expected finite coordinates, found {p}"
                )));
            }
            mesh.positions.push(p);
            match (num(v, "nx"), num(v, "ny"), num(v, "nz")) {
                (Some(a), Some(b), Some(c)) if normals => {
                    mesh.normals.push(Vec3::new(a, b, c).normalize_or_zero())
                }
                _ => normals = false,
            }
        }
        if !normals || mesh.normals.contains(&Vec3::ZERO) {
            mesh.normals.clear();
        }
        let nv = mesh.positions.len() as i64;
        for (i, f) in faces.iter().enumerate() {
            let Some(idx) = index_list(f) else {
                return Err(fmt(format!(
                    "face {i}: expected an integer list `vertex_indices`, found {:?}",
                    f.keys().collect::<Vec<_>>()
                )));
            };
            if idx.len() < 3 {
                return Err(fmt(format!(
                    "face {i}: expected at least 3 vertices, found {}",
                    idx.len()
                )));
            }
            if let Some(bad) = idx.iter().find(|&&k| k < 0 || k >= nv) {
                return Err(fmt(format!(
                    "face {i}: expected vertex indices in 0..{nv}, found {bad}"
                )));
            }
            for k in 1..idx.len() - 1 {
                mesh.indices
                    .push([idx[0] as u32, idx[k] as u32, idx[k + 1] as u32]);
            }
        }
        if mesh.indices.is_empty() {
            return Err(fmt(
                "expected at least one face (a `face` element), found none".to_string(),
            ));
        }
        Ok(mesh)
    }

    /// Computes smooth vertex normals when the mesh has none: each vertex gets the sum
    /// of the unit normals of the triangles around it, each weighted by the triangle's
    /// angle at the vertex, normalised (degenerate triangles add nothing; a vertex whose
    /// sum vanishes leaves the mesh flat-shaded). Meshes with normals are unchanged.
    pub fn compute_vertex_normals(&mut self) {
        if !self.normals.is_empty() {
            return;
        }
        let mut acc = vec![Vec3::ZERO; self.positions.len()];
        for t in &self.indices {
            let p = t.map(|i| self.positions[i as usize]);
            let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
            if n == Vec3::ZERO {
                continue;
            }
            for k in 0..3 {
                let a = (p[(k + 1) % 3] - p[k]).normalize_or_zero();
                let b = (p[(k + 2) % 3] - p[k]).normalize_or_zero();
                let angle = a.dot(b).clamp(-1.0, 1.0).acos();
                acc[t[k] as usize] += n * angle;
            }
        }
        let normals: Vec<Vec3> = acc.iter().map(|n| n.normalize_or_zero()).collect();
        if !normals.contains(&Vec3::ZERO) {
            self.normals = normals;
        }
    }

    /// Drops the vertex normals (flat shading by the geometric normal).
    pub fn drop_normals(&mut self) {
        self.normals.clear();
    }

    /// Whether the mesh has vertex normals (from its file or computed).
    pub fn has_normals(&self) -> bool {
        !self.normals.is_empty()
    }

    /// Turns the mesh inside out: reverses every triangle's winding and negates the
    /// vertex normals, so that the front side (and the exterior) is the other side.
    pub fn flip(&mut self) {
        for t in &mut self.indices {
            t.swap(1, 2);
        }
        for n in &mut self.normals {
            *n = -*n;
        }
    }
}

/// Checks what `tobj` accepts in silence: faces of fewer than 3 vertices (dropped) and
/// texture-coordinate or normal indices that reference no `vt` / `vn` statement of the
/// file (dropped or misread). Every face corner `v`, `v/t`, `v//n` or `v/t/n` is
/// checked against the file's counts (1-based, or negative: relative to the statements
/// before the face). A malformed index is left to `tobj`, which reports it.
fn check_obj_faces(path: &Path, bytes: &[u8]) -> Result<()> {
    let statements = |kw: &[u8]| {
        bytes
            .split(|&b| b == b'\n')
            .filter(|l| l.split(u8::is_ascii_whitespace).find(|t| !t.is_empty()) == Some(kw))
            .count()
    };
    let totals = [statements(b"v"), statements(b"vt"), statements(b"vn")];
    let mut before = [0usize; 3];
    let kinds = ["vertex", "texture coordinate", "normal"];
    let keywords = ["v", "vt", "vn"];
    for (line_no, line) in bytes.split(|&b| b == b'\n').enumerate() {
        let mut toks = line
            .split(u8::is_ascii_whitespace)
            .filter(|t| !t.is_empty())
            .map(|t| (t.as_ptr() as usize - line.as_ptr() as usize, t));
        let Some((_, kw)) = toks.next() else { continue };
        if let Some(k) = keywords.iter().position(|k| k.as_bytes() == kw) {
            before[k] += 1;
            continue;
        }
        if kw != b"f" {
            continue;
        }
        let err = |column: usize, msg: String| Error::Syntax {
            file: path.to_path_buf(),
            line: line_no + 1,
            column: column + 1,
            msg,
        };
        let corners: Vec<(usize, &[u8])> = toks.take_while(|(_, t)| t[0] != b'#').collect();
        if corners.len() < 3 {
            return Err(err(
                0,
                format!(
                    "expected a face of at least 3 vertices, found {} (a point or a line \
                     has no area)",
                    corners.len()
                ),
            ));
        }
        for (col, corner) in corners {
            for (k, field) in corner.split(|&b| b == b'/').enumerate().take(3) {
                if field.is_empty() {
                    continue;
                }
                let Some(i) = std::str::from_utf8(field)
                    .ok()
                    .and_then(|f| f.parse::<i64>().ok())
                else {
                    continue;
                };
                let ok = if i > 0 {
                    i as u64 <= totals[k] as u64
                } else {
                    i != 0 && i.unsigned_abs() <= before[k] as u64
                };
                if !ok {
                    return Err(err(
                        col,
                        format!(
                            "face corner `{}` references {} {i}; expected 1..={} or \
                             -{}..=-1 (the file has {} `{}` statements, {} before this line)",
                            String::from_utf8_lossy(corner),
                            kinds[k],
                            totals[k],
                            before[k],
                            totals[k],
                            keywords[k],
                            before[k]
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// A `BufRead` that counts the lines handed out, so that a parse error can name its
/// line.
struct LineCounter<R> {
    inner: R,
    lines: usize,
}

impl<R: BufRead> std::io::Read for LineCounter<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.lines += buf[..n].iter().filter(|&&b| b == b'\n').count();
        Ok(n)
    }
}

impl<R: BufRead> BufRead for LineCounter<R> {
    fn fill_buf(&mut self) -> std::io::Result<&[u8]> {
        self.inner.fill_buf()
    }

    fn consume(&mut self, amt: usize) {
        if let Ok(buf) = self.inner.fill_buf() {
            let n = amt.min(buf.len());
            self.lines += buf[..n].iter().filter(|&&b| b == b'\n').count();
        }
        self.inner.consume(amt);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cuboid_faces_outwards() {
        let m = TriangleMesh::cuboid(Vec3::ZERO, Vec3::ONE);
        let c = Vec3::splat(0.5);
        for i in 0..12 {
            let [a, b, d] = m.vertices(i);
            let n = (b - a).cross(d - a);
            let centroid = (a + b + d) / 3.0;
            assert!(n.dot(centroid - c) > 0.0, "triangle {i} faces inwards");
        }
        let area: f32 = (0..12).map(|i| m.triangle_area(i)).sum();
        assert!((area - 6.0).abs() < 1e-5);
    }

    #[test]
    fn mirror_transform_keeps_outside() {
        let mut m = TriangleMesh::cuboid(Vec3::ZERO, Vec3::ONE);
        m.transform(&Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)));
        let c = Vec3::new(-0.5, 0.5, 0.5);
        for i in 0..12 {
            let [a, b, d] = m.vertices(i);
            let n = (b - a).cross(d - a);
            assert!(n.dot((a + b + d) / 3.0 - c) > 0.0);
        }
    }
}
