//! Query streams for the benchmarks: photon-like points and camera-like segments, each
//! in a coherent order and shuffled.
//!
//! Every stream is a function of the sphere set, the query count and a seed only (query
//! `i` draws from `Rng::keyed(&[seed, stream::QUERY, kind, i])`), so every structure
//! answers exactly the same queries in exactly the same order.
//!
//! * **Points** ([`QueryStreams::points`]): near stored photons, as a gather at photon
//!   positions would be. Query `i` picks a sphere uniformly at random and jitters its
//!   centre by a Gaussian of standard deviation half its radius, except along axes on
//!   which all centres are equal (a caustic on a plane stays on the plane: surface
//!   points). Coherent order: Morton (Z-order) of the point in the spheres' bounds.
//! * **Segments** ([`QueryStreams::segments`]): rays of a pinhole camera looking at the
//!   data from outside its bounds (3 half-diagonals from the centre, the bounding sphere
//!   just filling the square image), clipped to the bounds of the spheres. Only pixels
//!   whose ray meets the bounds are used; the image is sized so that about `queries` of
//!   them do, and exactly `queries` are taken, evenly spread over the image. Three
//!   lengths ([`SegmentLength`]): `short` (2 mean radii), `quarter` (a quarter of the
//!   largest extent of the bounds) and `whole` (the whole clipped ray); a short or
//!   quarter segment lies at a uniformly random place on the clipped ray, and a clipped
//!   ray shorter than the length is used whole. Coherent order: 16 x 16 pixel tiles in
//!   row order, pixels in row order inside a tile (a renderer's tile order). Directions
//!   are unit length, so `t` is in world units.
//! * **Shuffled** versions hold the same queries in a random permutation (keyed by the
//!   seed), to show what coherence is worth.
//!
//! Cost: O(queries log queries) time and 16 (point) or 32 (segment) bytes per query.

/// Morton code of a point in a box (the index layer's [`crate::index::morton`]).
pub use crate::index::morton::morton;
use crate::index::morton::morton_order;
use crate::index::{PACKET, PacketRay, Sphere};
use crate::math::{Aabb, Vec3};
use crate::sampling::{Rng, stream};
use serde::Serialize;

/// One segment query `{origin + t dir : t in [t_min, t_max]}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentQuery {
    /// Ray origin (the camera's eye).
    pub origin: Vec3,
    /// Unit direction.
    pub dir: Vec3,
    /// Start parameter (world units from the eye).
    pub t_min: f32,
    /// End parameter.
    pub t_max: f32,
}

impl SegmentQuery {
    /// Length of the segment in world units (`dir` is unit length).
    pub fn length(&self) -> f32 {
        self.t_max - self.t_min
    }
}

/// Up to [`PACKET`] consecutive segments of a stream, answered by one
/// [`crate::index::SphereIndex::crossing_packet`] query (the bench's packet tables).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentPacket {
    rays: [PacketRay; PACKET],
    len: usize,
}

impl SegmentPacket {
    /// The rays of the packet.
    #[inline(always)]
    pub fn rays(&self) -> &[PacketRay] {
        &self.rays[..self.len]
    }

    /// Packets of 8 consecutive queries of `qs` (the last one may hold fewer): from a
    /// tile-ordered stream, 8 neighbouring pixels of a row of a tile.
    pub fn chunk(qs: &[SegmentQuery]) -> Vec<SegmentPacket> {
        qs.chunks(PACKET)
            .map(|c| {
                let mut rays = [PacketRay::new(Vec3::ZERO, Vec3::ZERO, 0.0, 0.0); PACKET];
                for (r, q) in rays.iter_mut().zip(c) {
                    *r = PacketRay::new(q.origin, q.dir, q.t_min, q.t_max);
                }
                SegmentPacket { rays, len: c.len() }
            })
            .collect()
    }
}

/// The three segment lengths.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SegmentLength {
    /// About two mean radii.
    Short,
    /// A quarter of the largest extent of the data.
    Quarter,
    /// The whole ray through the data's bounds.
    Whole,
}

impl SegmentLength {
    /// All three, shortest first.
    pub const ALL: [SegmentLength; 3] = [
        SegmentLength::Short,
        SegmentLength::Quarter,
        SegmentLength::Whole,
    ];

    /// Name in tables.
    pub fn name(self) -> &'static str {
        match self {
            SegmentLength::Short => "short",
            SegmentLength::Quarter => "quarter",
            SegmentLength::Whole => "whole",
        }
    }
}

/// The same queries in coherent and in shuffled order.
#[derive(Clone, Debug, PartialEq)]
pub struct Stream<T> {
    /// Coherent order (Morton for points, tile order for segments).
    pub coherent: Vec<T>,
    /// The same queries, randomly permuted.
    pub shuffled: Vec<T>,
}

impl<T> Stream<T> {
    /// Number of queries.
    pub fn len(&self) -> usize {
        self.coherent.len()
    }

    /// True when there are no queries.
    pub fn is_empty(&self) -> bool {
        self.coherent.is_empty()
    }
}

/// Facts about the streams, for the table headers and the JSON report.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StreamInfo {
    /// Lower corner of the spheres' bounds.
    pub bounds_min: [f32; 3],
    /// Upper corner of the spheres' bounds.
    pub bounds_max: [f32; 3],
    /// Mean sphere radius.
    pub mean_radius: f32,
    /// Largest extent of the bounds.
    pub extent: f32,
    /// Target lengths of the short, quarter and whole segments (whole: the largest
    /// extent; each segment is at most its clipped ray).
    pub lengths: [f32; 3],
    /// Mean length of the short, quarter and whole segments actually generated.
    pub mean_lengths: [f32; 3],
    /// Camera eye.
    pub eye: [f32; 3],
    /// Image width = height in pixels.
    pub image: u32,
    /// Axes along which every centre is equal (points are not jittered along them).
    pub flat_axes: Vec<usize>,
}

/// Points and segments of every length for one sphere set.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryStreams {
    /// Photon-like points.
    pub points: Stream<Vec3>,
    /// Camera-like segments, indexed by `SegmentLength as usize`.
    pub segments: [Stream<SegmentQuery>; 3],
    /// Facts about the streams.
    pub info: StreamInfo,
}

/// Sub-streams of [`stream::QUERY`].
const POINTS: u64 = 0;
const RAYS: u64 = 1;
const SHUFFLE: u64 = 2;

/// Tile edge in pixels.
const TILE: u32 = 16;

impl QueryStreams {
    /// Generates `queries` points and `queries` segments of each length over `spheres`.
    /// An empty set gets queries over the unit cube.
    pub fn generate(spheres: &[Sphere], queries: usize, seed: u64) -> QueryStreams {
        let mut bounds = spheres
            .iter()
            .fold(Aabb::EMPTY, |b, s| b.union(&s.bounds()));
        let mut centres = spheres.iter().fold(Aabb::EMPTY, |mut b, s| {
            b.grow(s.center);
            b
        });
        if bounds.is_empty() {
            bounds = Aabb::from_corners(Vec3::ZERO, Vec3::ONE);
            centres = bounds;
        }
        let mean_radius = if spheres.is_empty() {
            0.01
        } else {
            (spheres.iter().map(|s| s.radius as f64).sum::<f64>() / spheres.len() as f64) as f32
        };
        let flat_axes: Vec<usize> = (0..3)
            .filter(|&a| centres.min[a] == centres.max[a])
            .collect();
        let extent = bounds.extent().max_element().max(f32::MIN_POSITIVE);
        let lengths = [2.0 * mean_radius, 0.25 * extent, extent];

        let points = gen_points(spheres, &bounds, &flat_axes, queries, seed);
        let camera = Camera::looking_at(&bounds);
        let (image, rays) = camera.rays(&bounds, queries, seed);
        let segments = SegmentLength::ALL.map(|len| {
            let coherent: Vec<SegmentQuery> = rays
                .iter()
                .map(|r| r.segment(lengths[len as usize], len))
                .collect();
            Stream {
                shuffled: shuffled(&coherent, seed, 1 + len as u64),
                coherent,
            }
        });
        let mean_lengths = segments.each_ref().map(|st| {
            (st.coherent.iter().map(|q| q.length() as f64).sum::<f64>() / st.len().max(1) as f64)
                as f32
        });
        QueryStreams {
            points: Stream {
                shuffled: shuffled(&points, seed, 0),
                coherent: points,
            },
            segments,
            info: StreamInfo {
                bounds_min: bounds.min.to_array(),
                bounds_max: bounds.max.to_array(),
                mean_radius,
                extent,
                lengths,
                mean_lengths,
                eye: camera.eye.to_array(),
                image,
                flat_axes,
            },
        }
    }

    /// The segments of one length.
    pub fn segments(&self, len: SegmentLength) -> &Stream<SegmentQuery> {
        &self.segments[len as usize]
    }
}

/// The spheres sorted by the Morton code of their centres (ties keep input order).
pub fn morton_sorted(spheres: &[Sphere]) -> Vec<Sphere> {
    morton_order(spheres.len(), |i| spheres[i].center)
        .into_iter()
        .map(|i| spheres[i as usize])
        .collect()
}

fn gen_points(
    spheres: &[Sphere],
    bounds: &Aabb,
    flat_axes: &[usize],
    queries: usize,
    seed: u64,
) -> Vec<Vec3> {
    let mut pts: Vec<Vec3> = (0..queries)
        .map(|i| {
            let mut r = Rng::keyed(&[seed, stream::QUERY, POINTS, i as u64]);
            if spheres.is_empty() {
                return bounds.min
                    + bounds.extent() * Vec3::new(r.uniform(), r.uniform(), r.uniform());
            }
            let s = spheres[r.below(spheres.len() as u32) as usize];
            let mut p = s.center;
            for a in 0..3 {
                let g = r.normal();
                if !flat_axes.contains(&a) {
                    p[a] += 0.5 * s.radius * g;
                }
            }
            p
        })
        .collect();
    let mut keyed: Vec<(u64, Vec3)> = pts.iter().map(|&p| (morton(p, bounds), p)).collect();
    keyed.sort_by_key(|k| k.0);
    for (d, k) in pts.iter_mut().zip(keyed) {
        *d = k.1;
    }
    pts
}

/// A keyed random permutation of `v` (Fisher-Yates).
fn shuffled<T: Clone>(v: &[T], seed: u64, which: u64) -> Vec<T> {
    let mut out = v.to_vec();
    let mut r = Rng::keyed(&[seed, stream::QUERY, SHUFFLE, which]);
    for i in (1..out.len()).rev() {
        let j = if i < u32::MAX as usize {
            r.below(i as u32 + 1) as usize
        } else {
            (r.next_u64() % (i as u64 + 1)) as usize
        };
        out.swap(i, j);
    }
    out
}

/// A pinhole camera with a square image.
struct Camera {
    eye: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    tan_half: f32,
}

/// One camera ray clipped to the bounds, with its two random placements.
#[derive(Clone, Copy)]
struct ClippedRay {
    eye: Vec3,
    dir: Vec3,
    t0: f32,
    t1: f32,
    u: [f32; 2],
}

impl ClippedRay {
    fn segment(&self, length: f32, len: SegmentLength) -> SegmentQuery {
        let span = self.t1 - self.t0;
        let (t_min, t_max) = match len {
            SegmentLength::Whole => (self.t0, self.t1),
            _ if span <= length => (self.t0, self.t1),
            _ => {
                let u = self.u[len as usize];
                let start = self.t0 + u * (span - length);
                (start, (start + length).min(self.t1))
            }
        };
        SegmentQuery {
            origin: self.eye,
            dir: self.dir,
            t_min,
            t_max,
        }
    }
}

impl Camera {
    /// Looks at the centre of `b` from 3 half-diagonals away, along a fixed oblique
    /// direction (so that axis-aligned planes and lines are seen at an angle).
    fn looking_at(b: &Aabb) -> Camera {
        let centre = b.center();
        let radius = (0.5 * b.extent().length()).max(1e-6);
        let back = Vec3::new(0.62, -0.78, 0.48).normalize();
        let eye = centre + back * (3.0 * radius);
        let forward = -back;
        let right = forward.cross(Vec3::Z).normalize();
        let up = right.cross(forward);
        Camera {
            eye,
            forward,
            right,
            up,
            // the bounding sphere (half-angle asin(1/3)) just fills the image
            tan_half: 1.0 / 8f32.sqrt(),
        }
    }

    fn dir(&self, px: f32, py: f32, w: u32) -> Vec3 {
        let sx = (2.0 * px / w as f32 - 1.0) * self.tan_half;
        let sy = (1.0 - 2.0 * py / w as f32) * self.tan_half;
        (self.forward + self.right * sx + self.up * sy).normalize()
    }

    /// Pixel index `k` of a `w x w` image in tile order.
    fn tile_pixel(k: u32, w: u32) -> (u32, u32) {
        let tiles_x = w.div_ceil(TILE);
        // full rows of tiles hold TILE * w pixels, except the last
        let row = k / (TILE * w);
        let in_row = k % (TILE * w);
        let tile_h = TILE.min(w - row * TILE);
        let tile_col = (in_row / (TILE * tile_h)).min(tiles_x - 1);
        let tile_w = TILE.min(w - tile_col * TILE);
        let in_tile = in_row - tile_col * TILE * tile_h;
        let x = tile_col * TILE + in_tile % tile_w;
        let y = row * TILE + in_tile / tile_w;
        (x, y)
    }

    /// Exactly `queries` pixel rays that meet `b` (padded so that flat or point-like
    /// bounds can be hit), in tile order: the image width and the clipped rays.
    fn rays(&self, b: &Aabb, queries: usize, seed: u64) -> (u32, Vec<ClippedRay>) {
        if queries == 0 {
            return (0, Vec::new());
        }
        let pad = Vec3::splat((1e-4 * b.extent().length()).max(1e-6));
        let b = Aabb {
            min: b.min - pad,
            max: b.max + pad,
        };
        let hit = |px: f32, py: f32, w: u32| -> Option<(Vec3, f32, f32)> {
            let d = self.dir(px, py, w);
            b.clip(self.eye, d.recip(), 0.0, f32::INFINITY)
                .map(|(t0, t1)| (d, t0, t1))
        };
        // fraction of a coarse image that sees the data (at least 1 %: beyond that the
        // rays are reused rather than the image grown without bound)
        let coarse = 64u32;
        let seen = (0..coarse * coarse)
            .filter(|k| hit((k % coarse) as f32 + 0.5, (k / coarse) as f32 + 0.5, coarse).is_some())
            .count();
        let frac = (seen as f64 / (coarse * coarse) as f64).max(0.01);
        let mut w = ((queries as f64 / frac * 1.05).sqrt().ceil() as u32).max(1);
        let mut rays = Vec::new();
        for _attempt in 0..4 {
            rays.clear();
            for k in 0..w * w {
                let (x, y) = Self::tile_pixel(k, w);
                let mut r = Rng::keyed(&[seed, stream::QUERY, RAYS, k as u64, w as u64]);
                let (jx, jy) = (r.uniform(), r.uniform());
                if let Some((dir, t0, t1)) = hit(x as f32 + jx, y as f32 + jy, w) {
                    rays.push(ClippedRay {
                        eye: self.eye,
                        dir,
                        t0,
                        t1,
                        u: [r.uniform(), r.uniform()],
                    });
                }
            }
            if rays.len() >= queries {
                break;
            }
            w += w / 8 + 1;
        }
        if rays.is_empty() {
            // the central ray always meets the padded bounds
            let (t0, t1) = b
                .clip(self.eye, self.forward.recip(), 0.0, f32::INFINITY)
                .unwrap_or((0.0, 0.0));
            rays.push(ClippedRay {
                eye: self.eye,
                dir: self.forward,
                t0,
                t1,
                u: [0.5, 0.5],
            });
        }
        // exactly `queries`, evenly spread over the image (keeps tile order); rays are
        // reused only when fewer pixels than queries see the data
        let n = rays.len();
        let picked = (0..queries)
            .map(|i| {
                let k = if n >= queries {
                    (i as u128 * n as u128 / queries as u128) as usize
                } else {
                    i % n
                };
                rays[k]
            })
            .collect();
        (w, picked)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tile_order_visits_every_pixel_once() {
        for w in [1u32, 5, 16, 17, 40, 64] {
            let mut seen = vec![false; (w * w) as usize];
            for k in 0..w * w {
                let (x, y) = Camera::tile_pixel(k, w);
                assert!(x < w && y < w, "w {w} k {k}: ({x}, {y})");
                let i = (y * w + x) as usize;
                assert!(!seen[i], "w {w}: pixel ({x}, {y}) twice");
                seen[i] = true;
            }
        }
        // the first tile of a 40-pixel image is its 16 x 16 corner
        let first: Vec<(u32, u32)> = (0..256).map(|k| Camera::tile_pixel(k, 40)).collect();
        assert!(first.iter().all(|&(x, y)| x < 16 && y < 16));
    }
}
