//! Photon-sphere indices: exact point (`covering`) and segment (`crossing`) queries over a
//! set of balls, on five interchangeable structures.
//!
//! # Contract
//!
//! Input is a slice of [`Sphere`]s (centre, radius); results address them by their `u32`
//! position in that slice. Every structure answers two queries *exactly*: the same set
//! as the brute-force scan, whatever the radii, because all of them decide membership
//! with the same canonical tests ([`geom::covers`], [`geom::Segment::test`]) and prune
//! only with conservative bounds.
//!
//! * [`SphereIndex::covering`]`(p, f)` calls `f(i)` for every sphere with
//!   `|p - c_i|^2 <= r_i^2` (closed balls).
//! * [`SphereIndex::crossing`]`(o, d, t_min, t_max, f)` calls `f(hit)` once for every
//!   sphere whose closed ball meets the segment `{o + t d : t in [t_min, t_max]}`.
//!   `d` need not be unit: `t` is measured in units of `|d|`, so the point of parameter
//!   `t` is `o + t d` and [`CrossingHit::t_proj`] is in the same units. `dist_sq` is the
//!   squared distance from the centre to the infinite line (world units squared).
//!
//! Queries stream results through a generic `FnMut` callback and allocate nothing.
//! A query with non-finite input (NaN anywhere, infinite `p`, `o` or `d`) or an empty
//! segment (`t_min > t_max`) reports nothing; infinite `t_min` / `t_max` are allowed.
//! A zero `d` makes the segment the single point `o` (with `t_proj = 0`).
//!
//! Builds are parallel (rayon) and deterministic: the same input gives the same
//! structure and the same order of reported hits for any thread count. Sphere data that
//! is not finite, or a negative radius, is rejected with [`IndexError::NonFinite`] /
//! [`IndexError::NegativeRadius`] naming the first bad index.
//!
//! # Supported range
//! Every structure is exact on every set it accepts, and every structure accepts the
//! same sets: centre coordinates and radii that are `0` or of magnitude in
//! `[1e-18, 1e18]` ([`MIN_MAGNITUDE`], [`MAX_MAGNITUDE`]). Outside it `f32` squares
//! overflow (a radius of `1e20` has an infinite square, which the canonical test reads
//! as "covers everything") or underflow (a radius of `1e-38` has a zero square, and
//! denormal differences square to 0), so the brute-force scan itself stops meaning
//! distance; such sets are refused with [`IndexError::OutOfRange`], naming the first
//! bad sphere, the value and the range. Scenes are far inside it (a photon map spans
//! scene units; radii are fractions of it). Not covered by this range: a *query* point
//! within about `3e-23` of a radius-0 ball's centre, possible only where the centre has
//! coordinates of magnitude below about `1e-15`; there the canonical test's squared
//! difference underflows to 0 and may accept a point outside the ball's bounds.
//!
//! # Choosing a structure
//!
//! [`IndexKind`] names the five structures (`brute`, `kdtree`, `grid`, `bvh`,
//! `hashtree`); [`Index::build`] builds any of them and [`Index`] dispatches by `match`.
//!
//! ```
//! use hashbeam::index::{BuildOptions, Index, IndexKind, SphereIndex, Sphere};
//! use hashbeam::math::Vec3;
//!
//! let spheres = vec![
//!     Sphere::new(Vec3::new(0.0, 0.0, 0.0), 1.0),
//!     Sphere::new(Vec3::new(3.0, 0.0, 0.0), 0.5),
//! ];
//! let index = Index::build(IndexKind::Brute, &spheres, &BuildOptions::default()).unwrap();
//! let mut found = Vec::new();
//! index.covering(Vec3::new(0.5, 0.0, 0.0), |i| found.push(i));
//! assert_eq!(found, vec![0]);
//! let mut n = 0;
//! index.crossing(Vec3::new(-5.0, 0.0, 0.0), Vec3::X, 0.0, 10.0, |_hit| n += 1);
//! assert_eq!(n, 2);
//! ```

pub(crate) mod blocks;
pub mod brute;
pub mod bvh;
pub mod density;
pub mod geom;
pub mod grid;
pub mod hashtree;
pub mod kdtree;
pub mod morton;
pub mod simd;
pub mod split;

pub use brute::BruteForce;
pub use bvh::Bvh;
pub use density::{density_radii, density_radii_until};
pub use geom::{CrossingHit, Segment};
pub use grid::HashGrid;
pub use hashtree::{HashTree, HashTreeParams};
pub use kdtree::KdTree;

use crate::math::{Aabb, Vec3};
use std::fmt;
use std::str::FromStr;
use std::time::Duration;

/// A ball: centre and radius (world units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// Centre.
    pub center: Vec3,
    /// Radius, `>= 0`.
    pub radius: f32,
}

impl Sphere {
    /// A sphere from centre and radius.
    #[inline]
    pub fn new(center: Vec3, radius: f32) -> Self {
        Self { center, radius }
    }

    /// Bounding box of the ball.
    #[inline]
    pub fn bounds(&self) -> Aabb {
        Aabb::from_sphere(self.center, self.radius)
    }
}

/// Errors of [`Index::build`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IndexError {
    /// A centre coordinate or radius is NaN or infinite.
    #[error("sphere {index}: {field} is not finite (found {value})")]
    NonFinite {
        /// Index of the first bad sphere.
        index: usize,
        /// `center` or `radius`.
        field: &'static str,
        /// The offending value.
        value: f32,
    },
    /// A radius is negative.
    #[error("sphere {index}: radius must be >= 0, found {value}")]
    NegativeRadius {
        /// Index of the first bad sphere.
        index: usize,
        /// The offending value.
        value: f32,
    },
    /// A centre coordinate or radius outside the supported range
    /// ([`MAX_MAGNITUDE`], [`MIN_MAGNITUDE`]), where `f32` squares would overflow or
    /// underflow and no structure could match the canonical tests exactly.
    #[error(
        "sphere {index}: {field} {value:e} is outside the supported range (0 or magnitude \
         in [{MIN_MAGNITUDE:e}, {MAX_MAGNITUDE:e}])"
    )]
    OutOfRange {
        /// Index of the first bad sphere.
        index: usize,
        /// `center` or `radius`.
        field: &'static str,
        /// The offending value.
        value: f32,
    },
    /// More spheres than `u32` can address.
    #[error("too many spheres: {count} (at most {max})")]
    TooMany {
        /// Given count.
        count: usize,
        /// Largest supported count.
        max: usize,
    },
    /// A build option is out of range.
    #[error("build option `{option}`: expected {expected}, found {found}")]
    Option {
        /// Option name.
        option: &'static str,
        /// What is allowed.
        expected: &'static str,
        /// What was given.
        found: String,
    },
    /// An unknown structure name.
    #[error("unknown index `{0}`: expected one of brute, kdtree, grid, bvh, hashtree")]
    UnknownKind(String),
}

/// The five structures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum IndexKind {
    /// Linear scan: the oracle.
    Brute,
    /// Centre-split kd-tree with per-node sphere bounds (the paper's baseline).
    Kdtree,
    /// Uniform grid in a hash table, spheres referenced from every overlapped cell.
    Grid,
    /// Binned-SAH bounding-volume hierarchy over sphere bounds.
    Bvh,
    /// The paper's tree of hash tables.
    Hashtree,
}

impl IndexKind {
    /// All kinds, oracle first.
    pub const ALL: [IndexKind; 5] = [
        IndexKind::Brute,
        IndexKind::Kdtree,
        IndexKind::Grid,
        IndexKind::Bvh,
        IndexKind::Hashtree,
    ];

    /// The name used on the command line and in tables.
    pub fn name(self) -> &'static str {
        match self {
            IndexKind::Brute => "brute",
            IndexKind::Kdtree => "kdtree",
            IndexKind::Grid => "grid",
            IndexKind::Bvh => "bvh",
            IndexKind::Hashtree => "hashtree",
        }
    }

    /// Parses a comma-separated list (`"kdtree,hashtree"`; `"all"` for every kind).
    ///
    /// # Errors
    /// [`IndexError::UnknownKind`] for a name that is not a kind.
    pub fn parse_list(s: &str) -> Result<Vec<IndexKind>, IndexError> {
        if s.trim() == "all" {
            return Ok(Self::ALL.to_vec());
        }
        s.split(',')
            .filter(|t| !t.trim().is_empty())
            .map(|t| t.trim().parse())
            .collect()
    }
}

impl fmt::Display for IndexKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for IndexKind {
    type Err = IndexError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| IndexError::UnknownKind(s.to_string()))
    }
}

/// Radius from local photon density: the radius of the ball around each centre that
/// holds its `k` nearest neighbours (itself included), clamped to `[r_min, r_max]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensityRadius {
    /// Neighbour count, `>= 1`.
    pub k: usize,
    /// Smallest radius.
    pub r_min: f32,
    /// Largest radius.
    pub r_max: f32,
}

/// Build options shared by the structures (each uses those that apply to it).
#[derive(Clone, Debug, PartialEq)]
pub struct BuildOptions {
    /// Maximum spheres per leaf (kdtree, bvh). Default 8.
    pub max_leaf: usize,
    /// Maximum tree depth (kdtree; bvh uses it as a bound too). Default 40.
    pub max_depth: u32,
    /// Hash-table slots per stored entry (grid, hashtree). Default 2.0.
    pub table_load: f32,
    /// Grid: cell edge as a multiple of the mean sphere diameter. Default 1.0.
    pub grid_cell_scale: f32,
    /// Recompute every radius from local density before building.
    pub density_radius: Option<DensityRadius>,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self {
            max_leaf: 8,
            max_depth: 40,
            table_load: 2.0,
            grid_cell_scale: 1.0,
            density_radius: None,
        }
    }
}

impl BuildOptions {
    /// The options each structure runs best with; every other field is
    /// [`BuildOptions::default`]'s. `hashbeam bench` builds every structure with these
    /// (unless `--shared-options`), so that no contender is handicapped by a leaf size
    /// tuned for another.
    ///
    /// | kind     | `max_leaf` | `grid_cell_scale` | other   |
    /// |----------|-----------:|------------------:|---------|
    /// | brute    | (unused)   | (unused)          | default |
    /// | kdtree   | 64         | (unused)          | default |
    /// | grid     | (unused)   | 1.0               | default |
    /// | bvh      | 64         | (unused)          | default |
    /// | hashtree | (unused)   | (unused)          | default |
    ///
    /// Chosen by a sweep with `examples/ht_cmp.rs` (`SPECS="kdtree,leaf=32;..."`, 1e6
    /// spheres, 10 000 coherent queries per stream, 3 interleaved rounds, median ratio;
    /// 2 shared cores, 2026-12-12): throughput over the reference row of the same run,
    /// for point / short / quarter / whole segment streams.
    ///
    /// ```text
    /// clustered, over kdtree leaf 32       uniform, over kdtree leaf 32
    /// kdtree   16  0.74 0.87 0.84 0.84     0.88 0.91 1.70 0.85
    /// kdtree   64  1.11 1.11 1.09 1.10     1.16 1.14 2.01 1.10
    /// bvh      32  1.29 1.10 0.96 0.97     0.97 1.12 1.34 0.98
    /// bvh      64  1.46 1.18 1.03 1.01     1.13 1.25 1.03 1.05
    /// hashtree  8  0.79 0.76 0.56 0.55     0.63 0.45 0.85 0.69
    /// hashtree 16  0.91 0.78 0.60 0.57     0.75 0.65 1.32 0.73
    /// hashtree 32  0.98 0.81 0.63 0.59     0.84 1.00 1.02 0.76
    /// clustered, over kdtree leaf 64       uniform, over kdtree leaf 64
    /// kdtree  128  1.05 0.59 1.08 1.06     1.05 1.03 1.00 0.99
    /// bvh      64  1.62 1.14 0.96 0.97     1.17 1.04 0.91 0.87
    /// bvh     128  1.64 1.05 0.82 0.97     1.12 1.01 0.90 0.86
    /// hashtree 32  1.01 0.55 0.53 0.55     0.87 0.74 0.72 0.63
    /// hashtree 64  1.03 0.91 0.61 0.55     0.84 0.77 0.71 0.64
    /// ```
    ///
    /// An earlier, noisier run (load 7) gave kdtree leaf 4 / 8 at 0.40 / 0.77 of leaf 32
    /// on clustered points and bvh leaf 8 at 0.4 to 0.75 of leaf 32. Leaves of 64 and 128
    /// are within the noise for the kd-tree and the BVH (64 kept: fewer tests per hit).
    /// The grid's cell scale 0.5 / 1 / 2 gave 0.95 / 1.03 / 0.38 of kdtree leaf 8 on
    /// clustered points and 0.47 / 0.71 / 0.70 on uniform quarter segments, so 1.0
    /// stays. The hashtree rows are the earlier tree-of-tables design (groups of up to 4 x
    /// `max_leaf` spheres). The current hashtree has fixed 8-sphere blocks and no leaf
    /// size: its knobs are [`HashTreeParams`] (level ratio 2, cell factor 1, block spread
    /// 2 and level share 0.03, chosen by `examples/ht_cmp.rs` runs in 2026-12-17: level
    /// ratio sqrt 2 gave 0.6-0.8x the ratio-2 throughput on clustered data from twice the
    /// level probes, ratio 4 and cell factor 1.5 were within the noise on segments and
    /// slower on points, and blocks without the spread rule tested 1.9x the spheres).
    pub fn tuned(kind: IndexKind) -> BuildOptions {
        let max_leaf = match kind {
            IndexKind::Kdtree | IndexKind::Bvh => 64,
            IndexKind::Brute | IndexKind::Grid | IndexKind::Hashtree => {
                BuildOptions::default().max_leaf
            }
        };
        BuildOptions {
            max_leaf,
            ..BuildOptions::default()
        }
    }

    /// The options `kind` uses, in one line (`leaf 64, depth 40`), for tables and logs.
    pub fn summary(&self, kind: IndexKind) -> String {
        let radius = match &self.density_radius {
            Some(d) => format!(", density radius k {} in [{}, {}]", d.k, d.r_min, d.r_max),
            None => String::new(),
        };
        let own = match kind {
            IndexKind::Brute => "no options".to_string(),
            IndexKind::Kdtree | IndexKind::Bvh => {
                format!("leaf {}, depth {}", self.max_leaf, self.max_depth)
            }
            IndexKind::Grid => format!(
                "cell {} x mean diameter, load {}",
                self.grid_cell_scale, self.table_load
            ),
            IndexKind::Hashtree => format!(
                "8-sphere blocks, levels from block size (ratio 2), load {}",
                self.table_load
            ),
        };
        own + &radius
    }
}

/// What a structure reports about itself after the build.
#[derive(Clone, Debug, Default)]
pub struct IndexStats {
    /// Number of spheres indexed.
    pub spheres: usize,
    /// Bytes allocated by the structure (sum of its buffers' capacities).
    pub bytes: usize,
    /// Wall time of the build (excluding the density-radius step).
    pub build_time: Duration,
    /// Depth of the deepest leaf (trees), or 0.
    pub depth: u32,
    /// Number of nodes, cells or table entries, as appropriate.
    pub nodes: usize,
    /// Structure-specific facts (table levels and sizes, cell size, ...), as `(name, value)`.
    pub details: Vec<(&'static str, String)>,
}

/// Per-query counters. The [`NoCount`] implementation compiles to nothing.
pub trait QueryCounter {
    /// `n` nodes, cells or table probes visited.
    fn visit(&mut self, n: u32);
    /// `n` spheres tested by the canonical test.
    fn test(&mut self, n: u32);
    /// One sphere reported.
    fn hit(&mut self);
}

/// A counter that counts nothing (the default for queries).
#[derive(Clone, Copy, Debug, Default)]
pub struct NoCount;

impl QueryCounter for NoCount {
    #[inline(always)]
    fn visit(&mut self, _: u32) {}
    #[inline(always)]
    fn test(&mut self, _: u32) {}
    #[inline(always)]
    fn hit(&mut self) {}
}

/// Counts of one or more queries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct QueryCounts {
    /// Nodes, cells or table probes visited.
    pub visited: u64,
    /// Spheres tested.
    pub tested: u64,
    /// Spheres reported.
    pub hits: u64,
}

impl QueryCounter for QueryCounts {
    #[inline(always)]
    fn visit(&mut self, n: u32) {
        self.visited += n as u64;
    }
    #[inline(always)]
    fn test(&mut self, n: u32) {
        self.tested += n as u64;
    }
    #[inline(always)]
    fn hit(&mut self) {
        self.hits += 1;
    }
}

impl std::ops::AddAssign for QueryCounts {
    fn add_assign(&mut self, o: Self) {
        self.visited += o.visited;
        self.tested += o.tested;
        self.hits += o.hits;
    }
}

/// Rays per packet of the specialised packet queries ([`SphereIndex::crossing_packet`]).
pub const PACKET: usize = 8;

/// One segment of a packet query: `{origin + t dir : t in [t_min, t_max]}`, with the
/// same meaning (and the same rules for degenerate input) as the arguments of
/// [`SphereIndex::crossing`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PacketRay {
    /// Origin.
    pub origin: Vec3,
    /// Direction (any length; `t` is in units of `|dir|`).
    pub dir: Vec3,
    /// Start parameter.
    pub t_min: f32,
    /// End parameter.
    pub t_max: f32,
}

impl PacketRay {
    /// A packet ray from the four arguments of [`SphereIndex::crossing`].
    #[inline]
    pub fn new(origin: Vec3, dir: Vec3, t_min: f32, t_max: f32) -> Self {
        Self {
            origin,
            dir,
            t_min,
            t_max,
        }
    }
}

/// The two exact queries every structure answers.
pub trait SphereIndex: Send + Sync {
    /// [`SphereIndex::covering`] with counters.
    fn covering_counted<C: QueryCounter, F: FnMut(u32)>(&self, p: Vec3, counter: &mut C, f: F);

    /// [`SphereIndex::crossing`] with counters.
    fn crossing_counted<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        f: F,
    );

    /// Build statistics and memory.
    fn stats(&self) -> &IndexStats;

    /// Calls `f(i)` for every sphere whose closed ball holds `p`.
    #[inline]
    fn covering<F: FnMut(u32)>(&self, p: Vec3, f: F) {
        self.covering_counted(p, &mut NoCount, f)
    }

    /// Calls `f(hit)` once for every sphere whose closed ball meets the segment
    /// `{origin + t dir : t in [t_min, t_max]}`.
    #[inline]
    fn crossing<F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        f: F,
    ) {
        self.crossing_counted(origin, dir, t_min, t_max, &mut NoCount, f)
    }

    /// [`SphereIndex::crossing_packet`] with counters. The default answers the rays one
    /// at a time with [`SphereIndex::crossing_counted`] (brute, grid and bvh keep it); the
    /// kd-tree and the hashtree answer [`PACKET`] rays with one traversal.
    fn crossing_packet_counted<C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        counter: &mut C,
        mut f: F,
    ) {
        for (lane, r) in rays.iter().enumerate() {
            self.crossing_counted(r.origin, r.dir, r.t_min, r.t_max, counter, |h| f(lane, h));
        }
    }

    /// A packet of segment queries answered together: calls `f(lane, hit)` once for every
    /// sphere whose closed ball meets the segment `rays[lane]`, so that for every `lane`
    /// the hits are exactly those of `crossing` on `rays[lane]` (the same spheres with
    /// bit-identical `t_proj` and `dist_sq`). Any number of rays may be given (the
    /// specialised structures take them [`PACKET`] at a time); they need not be
    /// coherent, only coherent packets are faster. The order of the calls is
    /// deterministic; hits of different lanes interleave, and the order of one lane's
    /// hits is that of `crossing` for the kd-tree and the default implementation, and
    /// may differ for the hashtree (which groups cells across rays; see its docs).
    ///
    /// ```
    /// use hashbeam::index::{BuildOptions, Index, IndexKind, PacketRay, SphereIndex, Sphere};
    /// use hashbeam::math::Vec3;
    ///
    /// let spheres = vec![
    ///     Sphere::new(Vec3::new(0.0, 0.0, 0.0), 1.0),
    ///     Sphere::new(Vec3::new(3.0, 0.0, 0.0), 0.5),
    /// ];
    /// let index = Index::build(IndexKind::Kdtree, &spheres, &BuildOptions::default()).unwrap();
    /// let rays = [
    ///     PacketRay::new(Vec3::new(-5.0, 0.0, 0.0), Vec3::X, 0.0, 10.0),
    ///     PacketRay::new(Vec3::new(-5.0, 0.8, 0.0), Vec3::X, 0.0, 10.0),
    /// ];
    /// let mut hits = [0; 2];
    /// index.crossing_packet(&rays, |lane, _hit| hits[lane] += 1);
    /// assert_eq!(hits, [2, 1]);
    /// ```
    #[inline]
    fn crossing_packet<F: FnMut(usize, CrossingHit)>(&self, rays: &[PacketRay], f: F) {
        self.crossing_packet_counted(rays, &mut NoCount, f)
    }

    /// Sorted indices of the spheres covering `p` (allocates: for tests and tools).
    fn covering_vec(&self, p: Vec3) -> Vec<u32> {
        let mut v = Vec::new();
        self.covering(p, |i| v.push(i));
        v.sort_unstable();
        v
    }

    /// Hits of a segment sorted by index (allocates: for tests and tools).
    fn crossing_vec(&self, origin: Vec3, dir: Vec3, t_min: f32, t_max: f32) -> Vec<CrossingHit> {
        let mut v = Vec::new();
        self.crossing(origin, dir, t_min, t_max, |h| v.push(h));
        v.sort_unstable_by_key(|h| h.index);
        v
    }
}

/// Largest supported magnitude of a centre coordinate or a radius. Squared distances of
/// values up to this bound (`3 (2e18)^2 = 1.2e37`) stay finite in `f32`, so the canonical
/// tests mean what they say and every structure's conservative bounds contain every hit.
pub const MAX_MAGNITUDE: f32 = 1e18;

/// Smallest supported non-zero magnitude of a centre coordinate or a radius: a radius of
/// at least this has a normal `f32` square (`1e-36`), so the canonical tests never accept
/// a point by underflow outside the ball's bounds. Zero is supported.
pub const MIN_MAGNITUDE: f32 = 1e-18;

/// Checks sphere data: finite centres and radii, radii `>= 0`, count fits `u32`, and
/// every coordinate and radius zero or of magnitude in
/// `[MIN_MAGNITUDE, MAX_MAGNITUDE]` (`[1e-18, 1e18]`).
///
/// # Errors
/// The first bad sphere, by index: [`IndexError::NonFinite`],
/// [`IndexError::NegativeRadius`], [`IndexError::OutOfRange`].
pub fn validate(spheres: &[Sphere]) -> Result<(), IndexError> {
    if spheres.len() > u32::MAX as usize - 1 {
        return Err(IndexError::TooMany {
            count: spheres.len(),
            max: u32::MAX as usize - 1,
        });
    }
    for (i, s) in spheres.iter().enumerate() {
        for v in s.center.to_array() {
            if !v.is_finite() {
                return Err(IndexError::NonFinite {
                    index: i,
                    field: "center",
                    value: v,
                });
            }
        }
        if !s.radius.is_finite() {
            return Err(IndexError::NonFinite {
                index: i,
                field: "radius",
                value: s.radius,
            });
        }
        if s.radius < 0.0 {
            return Err(IndexError::NegativeRadius {
                index: i,
                value: s.radius,
            });
        }
        let supported = |v: f32| v == 0.0 || (MIN_MAGNITUDE..=MAX_MAGNITUDE).contains(&v.abs());
        if let Some(&v) = s.center.to_array().iter().find(|v| !supported(**v)) {
            return Err(IndexError::OutOfRange {
                index: i,
                field: "center",
                value: v,
            });
        }
        if !supported(s.radius) {
            return Err(IndexError::OutOfRange {
                index: i,
                field: "radius",
                value: s.radius,
            });
        }
    }
    Ok(())
}

/// Bytes held by a `Vec`'s allocation.
#[inline]
pub fn vec_bytes<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

/// Any of the five structures, dispatched by `match`.
// Built once per photon map: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
pub enum Index {
    /// See [`BruteForce`].
    Brute(BruteForce),
    /// See [`KdTree`] (boxed: a few hundred bytes of handles, moved rarely).
    Kdtree(Box<KdTree>),
    /// See [`HashGrid`].
    Grid(HashGrid),
    /// See [`Bvh`].
    Bvh(Bvh),
    /// See [`HashTree`] (boxed: a few hundred bytes of handles, moved rarely).
    Hashtree(Box<HashTree>),
}

impl Index {
    /// Builds the structure `kind` over `spheres`. When `opts.density_radius` is set, the
    /// radii are first recomputed from local density ([`density_radii`]) and the structure
    /// is built over the recomputed radii (the input radii are then ignored, but must
    /// still be valid); [`Index::build_with_radii`] also returns those radii.
    ///
    /// # Errors
    /// Non-finite or negative sphere data, or out-of-range options.
    pub fn build(
        kind: IndexKind,
        spheres: &[Sphere],
        opts: &BuildOptions,
    ) -> Result<Index, IndexError> {
        validate(spheres)?;
        let adjusted: Vec<Sphere>;
        let spheres = match &opts.density_radius {
            Some(dr) => {
                adjusted = density::with_density_radii(spheres, dr)?;
                &adjusted[..]
            }
            None => spheres,
        };
        match kind {
            IndexKind::Brute => Ok(Index::Brute(BruteForce::build(spheres, opts)?)),
            IndexKind::Kdtree => Ok(Index::Kdtree(Box::new(KdTree::build(spheres, opts)?))),
            IndexKind::Grid => Ok(Index::Grid(HashGrid::build(spheres, opts)?)),
            IndexKind::Bvh => Ok(Index::Bvh(Bvh::build(spheres, opts)?)),
            IndexKind::Hashtree => Ok(Index::Hashtree(Box::new(HashTree::build(spheres, opts)?))),
        }
    }

    /// Like [`Index::build`], and also returns the radii the structure was built over when
    /// `opts.density_radius` is set (`result.1[i]` is sphere `i`'s radius; `None` when the
    /// input radii were used). The renderer needs them for the kernel normalisation.
    ///
    /// # Errors
    /// As [`Index::build`].
    pub fn build_with_radii(
        kind: IndexKind,
        spheres: &[Sphere],
        opts: &BuildOptions,
    ) -> Result<(Index, Option<Vec<f32>>), IndexError> {
        let Some(dr) = &opts.density_radius else {
            return Ok((Index::build(kind, spheres, opts)?, None));
        };
        validate(spheres)?;
        let adjusted = density::with_density_radii(spheres, dr)?;
        let plain = BuildOptions {
            density_radius: None,
            ..opts.clone()
        };
        let index = Index::build(kind, &adjusted, &plain)?;
        Ok((index, Some(adjusted.iter().map(|s| s.radius).collect())))
    }

    /// Which structure this is.
    pub fn kind(&self) -> IndexKind {
        match self {
            Index::Brute(_) => IndexKind::Brute,
            Index::Kdtree(_) => IndexKind::Kdtree,
            Index::Grid(_) => IndexKind::Grid,
            Index::Bvh(_) => IndexKind::Bvh,
            Index::Hashtree(_) => IndexKind::Hashtree,
        }
    }
}

impl SphereIndex for Index {
    #[inline]
    fn covering_counted<C: QueryCounter, F: FnMut(u32)>(&self, p: Vec3, counter: &mut C, f: F) {
        match self {
            Index::Brute(x) => x.covering_counted(p, counter, f),
            Index::Kdtree(x) => x.covering_counted(p, counter, f),
            Index::Grid(x) => x.covering_counted(p, counter, f),
            Index::Bvh(x) => x.covering_counted(p, counter, f),
            Index::Hashtree(x) => x.covering_counted(p, counter, f),
        }
    }

    #[inline]
    fn crossing_counted<C: QueryCounter, F: FnMut(CrossingHit)>(
        &self,
        origin: Vec3,
        dir: Vec3,
        t_min: f32,
        t_max: f32,
        counter: &mut C,
        f: F,
    ) {
        match self {
            Index::Brute(x) => x.crossing_counted(origin, dir, t_min, t_max, counter, f),
            Index::Kdtree(x) => x.crossing_counted(origin, dir, t_min, t_max, counter, f),
            Index::Grid(x) => x.crossing_counted(origin, dir, t_min, t_max, counter, f),
            Index::Bvh(x) => x.crossing_counted(origin, dir, t_min, t_max, counter, f),
            Index::Hashtree(x) => x.crossing_counted(origin, dir, t_min, t_max, counter, f),
        }
    }

    #[inline]
    fn crossing_packet_counted<C: QueryCounter, F: FnMut(usize, CrossingHit)>(
        &self,
        rays: &[PacketRay],
        counter: &mut C,
        f: F,
    ) {
        match self {
            Index::Brute(x) => x.crossing_packet_counted(rays, counter, f),
            Index::Kdtree(x) => x.crossing_packet_counted(rays, counter, f),
            Index::Grid(x) => x.crossing_packet_counted(rays, counter, f),
            Index::Bvh(x) => x.crossing_packet_counted(rays, counter, f),
            Index::Hashtree(x) => x.crossing_packet_counted(rays, counter, f),
        }
    }

    fn stats(&self) -> &IndexStats {
        match self {
            Index::Brute(x) => x.stats(),
            Index::Kdtree(x) => x.stats(),
            Index::Grid(x) => x.stats(),
            Index::Bvh(x) => x.stats(),
            Index::Hashtree(x) => x.stats(),
        }
    }
}
