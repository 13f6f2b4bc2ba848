//! Scene geometry: triangle meshes and analytic spheres and disks, a BVH over all of
//! their primitives, and ray queries returning a [`SurfaceHit`].
//!
//! # Contract
//!
//! * [`Geometry::intersect`]`(ray, t_max)` returns the closest hit with `t` in
//!   `(0, t_max)` (in units of `|ray.d|`), or `None`. Triangles use the watertight test
//!   of Woop, Benthin and Wald (2013): a ray through a shared edge or vertex of two
//!   triangles of a mesh hits at least one of them, never falls through a crack.
//! * [`Geometry::occluded`]`(ray, t_max)` answers whether any primitive is hit with `t`
//!   in `(0, t_max)`; it stops at the first hit found.
//! * Every hit carries a conservative bound on the floating-point error of its point
//!   ([`SurfaceHit::err`], per axis). [`SurfaceHit::spawn`] offsets a new ray's origin
//!   along the geometric normal by that bound and rounds it away from the surface (the
//!   pbrt-v4 scheme), so a ray leaving a surface never re-hits it at `t ~ 0` and never
//!   starts on the wrong side. Bounds: triangles `gamma(7) * sum |b_i p_i|` (the
//!   barycentric interpolation), spheres `gamma(5) |p|` after re-projecting the point on
//!   the sphere, disks `gamma(7) (|p| + |c|)` after projecting the point on the plane.
//!
//! # Design
//!
//! A scene's shapes are [`Shape`]s (a closed set: [`TriangleMesh`], [`Sphere`],
//! [`Disk`]); scene-level quads and boxes become small triangle meshes. Every triangle,
//! sphere and disk is one BVH primitive. The BVH ([`bvh::Bvh`]) is built with binned SAH
//! (16 bins on each of the three axes), stores 32-byte nodes in depth-first order
//! (left child next to its parent, right child by index) and is traversed with a
//! fixed-size stack, nearer child first. The build is parallel (rayon, above 4096
//! primitives per subtree) and deterministic: the same shapes give the same tree for
//! any thread count.
//!
//! # Complexity and memory
//!
//! Build `O(n log n)`; a query visits `O(log n)` nodes on typical scenes. Memory: 32
//! bytes per node (at most `2n - 1` nodes), plus a copy of each primitive in tree order
//! (40 bytes: a triangle's three vertices, or a sphere/disk record) and 8 bytes of ids.

pub mod bvh;
pub mod mesh;
pub mod shape;
pub mod triangle;

pub use bvh::Bvh;
pub use mesh::TriangleMesh;
pub use shape::{ConvexHull, Disk, Face, Shape, Sphere};

use crate::math::{Aabb, Ray, Vec2, Vec3};

/// `n * eps / (1 - n * eps)` with `eps = 2^-24`: the relative error bound of `n`
/// consecutive floating-point operations (Higham; pbrt's `gamma`).
#[inline]
pub fn gamma(n: u32) -> f32 {
    let e = f32::EPSILON * 0.5 * n as f32;
    e / (1.0 - e)
}

/// The next representable `f32` above `v` (for `v` finite).
#[inline]
pub fn next_float_up(v: f32) -> f32 {
    if v.is_infinite() && v > 0.0 {
        return v;
    }
    let v = if v == -0.0 { 0.0 } else { v };
    let bits = v.to_bits();
    let bits = if v >= 0.0 { bits + 1 } else { bits - 1 };
    f32::from_bits(bits)
}

/// The next representable `f32` below `v` (for `v` finite).
#[inline]
pub fn next_float_down(v: f32) -> f32 {
    if v.is_infinite() && v < 0.0 {
        return v;
    }
    let v = if v == 0.0 { -0.0 } else { v };
    let bits = v.to_bits();
    let bits = if v > 0.0 { bits - 1 } else { bits + 1 };
    f32::from_bits(bits)
}

/// Offsets `p` (with per-axis error bound `err`) along the unit normal `n` to the side
/// of direction `w`, far enough that the true surface lies behind the new point, and
/// rounds each coordinate away from the surface (pbrt-v4 `OffsetRayOrigin`).
#[inline]
pub fn offset_ray_origin(p: Vec3, err: Vec3, n: Vec3, w: Vec3) -> Vec3 {
    let d = n.abs().dot(err);
    let mut offset = n * d;
    if w.dot(n) < 0.0 {
        offset = -offset;
    }
    let mut po = p + offset;
    for i in 0..3 {
        if offset[i] > 0.0 {
            po[i] = next_float_up(po[i]);
        } else if offset[i] < 0.0 {
            po[i] = next_float_down(po[i]);
        }
    }
    po
}

/// Shortening of shadow rays between two offset points, relative to their length, so
/// that the target surface itself is never reported as the occluder.
pub const SHADOW_EPSILON: f32 = 1e-4;

/// A ray-surface intersection.
#[derive(Clone, Copy, Debug)]
pub struct SurfaceHit {
    /// Ray parameter of the hit (units of `|ray.d|`).
    pub t: f32,
    /// Hit point (world space).
    pub p: Vec3,
    /// Conservative per-axis bound on the floating-point error of `p`.
    pub err: Vec3,
    /// Unit geometric normal. It points to the shape's outside: outward for spheres,
    /// along `normal` for disks, by the counter-clockwise winding for triangles (or to
    /// the side of the interpolated vertex normals when the mesh has them).
    pub ng: Vec3,
    /// Unit shading normal (interpolated vertex normal, else `ng`), in `ng`'s hemisphere.
    pub ns: Vec3,
    /// Surface coordinates: mesh texture coordinates (or barycentrics `(b1, b2)` when the
    /// mesh has none); `(phi / 2pi, theta / pi)` on spheres; `(r / radius, phi / 2pi)` on
    /// disks.
    pub uv: Vec2,
    /// Index of the shape in [`Geometry::shapes`].
    pub shape: u32,
    /// Primitive index inside the shape (triangle index; 0 for spheres and disks).
    pub prim: u32,
    /// True when the ray arrived from the outside (`ray.d . ng < 0`).
    pub front_face: bool,
}

impl SurfaceHit {
    /// A ray leaving the surface in direction `w`, its origin offset robustly to the
    /// side of `w` (see the module docs).
    #[inline]
    pub fn spawn(&self, w: Vec3) -> Ray {
        Ray::new(offset_ray_origin(self.p, self.err, self.ng, w), w)
    }

    /// A segment from this surface to the point `target` (itself offset by the caller if
    /// it lies on a surface): origin offset towards `target`, direction `target - o`, so
    /// the segment is `t in (0, 1 - SHADOW_EPSILON)`.
    #[inline]
    pub fn spawn_to(&self, target: Vec3) -> Ray {
        let o = offset_ray_origin(self.p, self.err, self.ng, target - self.p);
        Ray::new(o, target - o)
    }
}

/// Primitive-level hit record used during traversal; turned into a [`SurfaceHit`] once,
/// for the closest primitive.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PrimHit {
    /// Ray parameter.
    pub t: f32,
    /// Barycentrics `(b1, b2)` for triangles; unused otherwise.
    pub b: Vec2,
}

/// All shapes of a scene with a BVH over their primitives.
#[derive(Debug)]
pub struct Geometry {
    shapes: Vec<Shape>,
    bvh: Bvh,
}

impl Geometry {
    /// Builds the BVH over the shapes' primitives (parallel, deterministic).
    pub fn new(shapes: Vec<Shape>) -> Self {
        let bvh = Bvh::build(&shapes);
        Self { shapes, bvh }
    }

    /// The shapes, in the order given to [`Geometry::new`].
    pub fn shapes(&self) -> &[Shape] {
        &self.shapes
    }

    /// The BVH.
    pub fn bvh(&self) -> &Bvh {
        &self.bvh
    }

    /// Bounding box of all shapes (empty when there are none).
    pub fn bounds(&self) -> Aabb {
        self.bvh.bounds()
    }

    /// Number of triangles over all meshes.
    pub fn triangle_count(&self) -> usize {
        self.shapes
            .iter()
            .map(|s| match s {
                Shape::Mesh(m) => m.triangle_count(),
                _ => 0,
            })
            .sum()
    }

    /// Closest hit with `t` in `(0, t_max)`, or `None`.
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<SurfaceHit> {
        let (id, hit) = self.bvh.intersect(ray, t_max)?;
        let r = self.bvh.prim_ref(id);
        Some(self.shapes[r.shape as usize].surface_hit(r.shape, r.index, ray, &hit))
    }

    /// True when some primitive is hit with `t` in `(0, t_max)`.
    pub fn occluded(&self, ray: &Ray, t_max: f32) -> bool {
        self.bvh.occluded(ray, t_max)
    }
}
