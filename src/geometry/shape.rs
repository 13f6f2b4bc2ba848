//! The closed set of shapes: triangle meshes, analytic spheres and disks; their
//! intersection, surface records, areas and uniform area sampling.

use super::{PrimHit, SurfaceHit, TriangleMesh, gamma};
use crate::math::{Aabb, Frame, Ray, Vec2, Vec3};
use crate::sampling::{concentric_disk, uniform_sphere, uniform_triangle};
use std::f32::consts::PI;

/// An analytic sphere (world space). Its outside is outward.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sphere {
    /// Centre.
    pub center: Vec3,
    /// Radius (> 0).
    pub radius: f32,
}

/// A disk of radius `radius` around `center`, in the plane with unit normal `normal`
/// (its front side).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disk {
    /// Centre.
    pub center: Vec3,
    /// Unit normal (front side).
    pub normal: Vec3,
    /// Radius (> 0).
    pub radius: f32,
}

/// A point sampled on a shape's surface.
#[derive(Clone, Copy, Debug)]
pub struct AreaSample {
    /// The point.
    pub p: Vec3,
    /// Error bound of `p` (per axis).
    pub err: Vec3,
    /// Unit geometric normal at `p` (the shape's outside).
    pub n: Vec3,
}

/// A shape of the scene (closed set, dispatched by `match`).
#[derive(Clone, Debug)]
pub enum Shape {
    /// Triangle mesh (OBJ files, quads, boxes).
    Mesh(TriangleMesh),
    /// Analytic sphere.
    Sphere(Sphere),
    /// Analytic disk.
    Disk(Disk),
}

impl Sphere {
    /// Ray parameter of the nearest intersection in `(0, t_max)`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<f32> {
        // numerically careful quadratic (pbrt-v4 / Haines et al., Ray Tracing Gems 7)
        let f = ray.o - self.center;
        let a = ray.d.length_squared();
        let b_half = f.dot(ray.d);
        let r2 = self.radius * self.radius;
        let l = f - ray.d * (b_half / a);
        let disc = a * (r2 - l.length_squared());
        if disc < 0.0 {
            return None;
        }
        let c = f.length_squared() - r2;
        let root = disc.sqrt();
        let q = if b_half < 0.0 {
            -b_half + root
        } else {
            -b_half - root
        };
        let (mut t0, mut t1) = (c / q, q / a);
        if t0 > t1 {
            std::mem::swap(&mut t0, &mut t1);
        }
        // a root is accepted only above the rounding error of `c / q` (origins on the
        // sphere give c ~ 0)
        let t_err = gamma(5) * (f.length_squared() + r2) / q.abs();
        if t0 > t_err && t0 < t_max {
            Some(t0)
        } else if t1 > t_err && t1 < t_max {
            Some(t1)
        } else {
            None
        }
    }
}

impl Disk {
    /// Ray parameter of the intersection in `(0, t_max)`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<f32> {
        let denom = ray.d.dot(self.normal);
        if denom == 0.0 {
            return None;
        }
        let t = (self.center - ray.o).dot(self.normal) / denom;
        if !(t > 0.0 && t < t_max) {
            return None;
        }
        let p = ray.at(t);
        ((p - self.center).length_squared() <= self.radius * self.radius).then_some(t)
    }
}

/// A planar face of a shape whose boundary is known ([`Shape::face`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Face {
    /// The parallelogram `corner + a e1 + b e2`, `a, b in [0, 1]`.
    Parallelogram {
        /// A corner.
        corner: Vec3,
        /// One edge from `corner`.
        e1: Vec3,
        /// The other edge from `corner`.
        e2: Vec3,
    },
    /// A disk.
    Disk {
        /// Centre.
        center: Vec3,
        /// Unit normal.
        normal: Vec3,
        /// Radius.
        radius: f32,
    },
}

impl Face {
    /// True when the point `p` with surface normal `n` lies on this face's plane (within
    /// a relative `1e-4` of the face's size, normals within `1e-3` in cosine).
    pub fn holds(&self, p: Vec3, n: Vec3) -> bool {
        let (q, nf, size) = match *self {
            Face::Parallelogram { corner, e1, e2 } => (
                corner,
                e1.cross(e2).normalize_or_zero(),
                e1.length() + e2.length(),
            ),
            Face::Disk {
                center,
                normal,
                radius,
            } => (center, normal, radius),
        };
        nf.dot(n).abs() > 0.999 && nf.dot(p - q).abs() <= 1e-4 * size
    }
}

/// A convex region: the points `x` with `n . (x - q) <= 0` for every plane `(q, n)` (a
/// point `q` of the plane, the unit outward normal `n`). What a medium box is to the
/// beam estimate's boundary correction ([`Shape::convex_hull`], and the global medium's
/// box by [`ConvexHull::from_aabb`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ConvexHull {
    /// The bounding planes, as (point, unit outward normal).
    pub planes: Vec<(Vec3, Vec3)>,
}

impl ConvexHull {
    /// The six faces of the box `b`.
    ///
    /// ```
    /// use hashbeam::geometry::shape::ConvexHull;
    /// use hashbeam::math::{Aabb, Vec3};
    /// let hull = ConvexHull::from_aabb(&Aabb::from_corners(Vec3::ZERO, Vec3::ONE));
    /// assert_eq!(hull.planes.len(), 6);
    /// assert!(hull.contains(Vec3::splat(0.5), 0.0));
    /// assert!(!hull.contains(Vec3::new(0.5, 1.1, 0.5), 0.0));
    /// ```
    pub fn from_aabb(b: &Aabb) -> Self {
        let mut planes = Vec::with_capacity(6);
        for a in 0..3 {
            let mut n = Vec3::ZERO;
            n[a] = -1.0;
            planes.push((b.min, n));
            n[a] = 1.0;
            planes.push((b.max, n));
        }
        ConvexHull { planes }
    }

    /// True when `p` lies inside every plane or within `eps` outside it.
    pub fn contains(&self, p: Vec3, eps: f32) -> bool {
        self.planes.iter().all(|&(q, n)| n.dot(p - q) <= eps)
    }
}

impl Shape {
    /// The planar face that primitive `prim` lies on, when its boundary is known: the
    /// parallelogram of a quad or box face ([`TriangleMesh::quad_face`]), a disk; `None`
    /// for spheres (no boundary) and loaded meshes.
    pub fn face(&self, prim: u32) -> Option<Face> {
        self.face_of(prim)
    }

    /// The shape as a convex region, when it is a closed convex polyhedron of
    /// parallelogram faces (a box, transformed or not; built from a `box` or a closed set
    /// of quad faces): one plane per face, normals pointing away from the corners'
    /// centroid. `None` for spheres, disks, a single quad, loaded meshes, and any set of
    /// faces that is open (the faces' area vectors do not sum to zero within `1e-4` of
    /// their total area) or not convex (a corner more than `1e-4` of the size outside a
    /// face's plane).
    pub fn convex_hull(&self) -> Option<ConvexHull> {
        let faces = self.faces();
        if faces.len() < 4 {
            return None;
        }
        let mut corners = Vec::with_capacity(4 * faces.len());
        let mut quads = Vec::with_capacity(faces.len());
        for f in &faces {
            let Face::Parallelogram { corner, e1, e2 } = *f else {
                return None;
            };
            corners.extend([corner, corner + e1, corner + e2, corner + e1 + e2]);
            quads.push((corner, e1.cross(e2)));
        }
        let centroid = corners.iter().copied().sum::<Vec3>() / corners.len() as f32;
        let size = corners
            .iter()
            .map(|c| (*c - centroid).length())
            .fold(0.0f32, f32::max);
        let (mut area_sum, mut area) = (Vec3::ZERO, 0.0f32);
        let mut planes = Vec::with_capacity(quads.len());
        for (q, a) in quads {
            let len = a.length();
            if len <= 0.0 || !len.is_finite() {
                return None;
            }
            let n = if a.dot(centroid - q) > 0.0 {
                -a / len
            } else {
                a / len
            };
            area_sum += n * len;
            area += len;
            planes.push((q, n));
        }
        let hull = ConvexHull { planes };
        let closed = area_sum.length() <= 1e-4 * area;
        let convex = corners.iter().all(|&c| hull.contains(c, 1e-4 * size));
        (closed && convex && size > 0.0).then_some(hull)
    }

    /// Every planar face of the shape whose boundary is known ([`Shape::face`] of each
    /// primitive, once per face): a quad's one, a box's six, a disk; empty otherwise.
    pub fn faces(&self) -> Vec<Face> {
        match self {
            Shape::Mesh(m) if m.quad_faces => (0..m.triangle_count() as u32 / 2)
                .filter_map(|i| self.face_of(2 * i))
                .collect(),
            Shape::Disk(_) => self.face_of(0).into_iter().collect(),
            _ => Vec::new(),
        }
    }

    fn face_of(&self, prim: u32) -> Option<Face> {
        match self {
            Shape::Mesh(m) => m
                .quad_face(prim)
                .map(|(corner, e1, e2)| Face::Parallelogram { corner, e1, e2 }),
            Shape::Sphere(_) => None,
            Shape::Disk(d) => Some(Face::Disk {
                center: d.center,
                normal: d.normal,
                radius: d.radius,
            }),
        }
    }

    /// Number of BVH primitives (triangles of a mesh; 1 otherwise).
    pub fn prim_count(&self) -> usize {
        match self {
            Shape::Mesh(m) => m.triangle_count(),
            Shape::Sphere(_) | Shape::Disk(_) => 1,
        }
    }

    /// Bounding box of primitive `prim`.
    pub fn prim_bounds(&self, prim: u32) -> Aabb {
        match self {
            Shape::Mesh(m) => {
                let [a, b, c] = m.vertices(prim);
                let mut bb = Aabb::from_corners(a, b);
                bb.grow(c);
                bb
            }
            Shape::Sphere(s) => Aabb::from_sphere(s.center, s.radius),
            Shape::Disk(d) => {
                // extent of a disk along axis i: r sqrt(1 - n_i^2)
                let n = d.normal;
                let e = Vec3::new(
                    (1.0 - n.x * n.x).max(0.0).sqrt(),
                    (1.0 - n.y * n.y).max(0.0).sqrt(),
                    (1.0 - n.z * n.z).max(0.0).sqrt(),
                ) * d.radius;
                Aabb::from_corners(d.center - e, d.center + e)
            }
        }
    }

    /// Bounding box of the whole shape.
    pub fn bounds(&self) -> Aabb {
        match self {
            Shape::Mesh(m) => m.bounds(),
            _ => self.prim_bounds(0),
        }
    }

    /// Surface area.
    pub fn area(&self) -> f32 {
        match self {
            Shape::Mesh(m) => (0..m.triangle_count() as u32)
                .map(|i| m.triangle_area(i))
                .sum(),
            Shape::Sphere(s) => 4.0 * PI * s.radius * s.radius,
            Shape::Disk(d) => PI * d.radius * d.radius,
        }
    }

    /// A point uniformly distributed over primitive `prim` (pdf `1 / area(prim)`).
    pub fn sample_prim(&self, prim: u32, u: Vec2) -> AreaSample {
        match self {
            Shape::Mesh(m) => {
                let [a, b, c] = m.vertices(prim);
                let bc = uniform_triangle(u);
                let b0 = 1.0 - bc.x - bc.y;
                let p = a * b0 + b * bc.x + c * bc.y;
                let err = (a * b0).abs() + (b * bc.x).abs() + (c * bc.y).abs();
                let mut n = (b - a).cross(c - a).normalize_or_zero();
                if !m.normals.is_empty() {
                    let [ia, ib, ic] = m.indices[prim as usize];
                    let ns = m.normals[ia as usize] * b0
                        + m.normals[ib as usize] * bc.x
                        + m.normals[ic as usize] * bc.y;
                    if ns.dot(n) < 0.0 {
                        n = -n;
                    }
                }
                AreaSample {
                    p,
                    err: err * gamma(7),
                    n,
                }
            }
            Shape::Sphere(s) => {
                let n = uniform_sphere(u);
                let p = s.center + n * s.radius;
                AreaSample {
                    p,
                    err: p.abs() * gamma(5),
                    n,
                }
            }
            Shape::Disk(d) => {
                let q = concentric_disk(u) * d.radius;
                let f = Frame::from_normal(d.normal);
                let p = d.center + f.s * q.x + f.t * q.y;
                AreaSample {
                    p,
                    err: (p.abs() + d.center.abs()) * gamma(7),
                    n: d.normal,
                }
            }
        }
    }

    /// Area of primitive `prim`.
    pub fn prim_area(&self, prim: u32) -> f32 {
        match self {
            Shape::Mesh(m) => m.triangle_area(prim),
            _ => self.area(),
        }
    }

    /// The full hit record for a primitive hit found by the BVH.
    pub(crate) fn surface_hit(&self, shape: u32, prim: u32, ray: &Ray, h: &PrimHit) -> SurfaceHit {
        let (p, err, ng, ns, uv) = match self {
            Shape::Mesh(m) => {
                let [a, b, c] = m.vertices(prim);
                let (b1, b2) = (h.b.x, h.b.y);
                let b0 = 1.0 - b1 - b2;
                let p = a * b0 + b * b1 + c * b2;
                let err = ((a * b0).abs() + (b * b1).abs() + (c * b2).abs()) * gamma(7);
                let mut ng = (b - a).cross(c - a).normalize_or_zero();
                let [ia, ib, ic] = m.indices[prim as usize];
                let mut ns = ng;
                if !m.normals.is_empty() {
                    let n = m.normals[ia as usize] * b0
                        + m.normals[ib as usize] * b1
                        + m.normals[ic as usize] * b2;
                    let n = n.normalize_or_zero();
                    if n != Vec3::ZERO {
                        // the vertex normals define the outside
                        if n.dot(ng) < 0.0 {
                            ng = -ng;
                        }
                        ns = n;
                    }
                }
                let uv = if m.uvs.is_empty() {
                    Vec2::new(b1, b2)
                } else {
                    m.uvs[ia as usize] * b0 + m.uvs[ib as usize] * b1 + m.uvs[ic as usize] * b2
                };
                (p, err, ng, ns, uv)
            }
            Shape::Sphere(s) => {
                let p0 = ray.at(h.t);
                let n = (p0 - s.center).normalize_or_zero();
                // re-project on the sphere: the error then depends on |p| only
                let p = s.center + n * s.radius;
                let phi = n.z.atan2(n.x);
                let phi = if phi < 0.0 { phi + 2.0 * PI } else { phi };
                let uv = Vec2::new(phi / (2.0 * PI), n.y.clamp(-1.0, 1.0).acos() / PI);
                (p, p.abs() * gamma(5), n, n, uv)
            }
            Shape::Disk(d) => {
                let p0 = ray.at(h.t);
                // project on the plane
                let p = p0 - d.normal * (p0 - d.center).dot(d.normal);
                let f = Frame::from_normal(d.normal);
                let l = f.to_local(p - d.center);
                let phi = l.y.atan2(l.x);
                let phi = if phi < 0.0 { phi + 2.0 * PI } else { phi };
                let uv = Vec2::new((l.x * l.x + l.y * l.y).sqrt() / d.radius, phi / (2.0 * PI));
                let err = (p.abs() + d.center.abs()) * gamma(7);
                (p, err, d.normal, d.normal, uv)
            }
        };
        SurfaceHit {
            t: h.t,
            p,
            err,
            ng,
            ns,
            uv,
            shape,
            prim,
            front_face: ray.d.dot(ng) < 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rotated, translated box is a convex hull with its six planes (every corner on
    /// three of them, the centre inside all); a single quad and a sphere are not.
    #[test]
    fn box_is_a_convex_hull() {
        let mut m = TriangleMesh::cuboid(Vec3::new(-0.3, 0.0, -0.3), Vec3::new(0.3, 1.2, 0.3));
        let xf = crate::math::Mat4::from_translation(Vec3::new(-0.4, 0.0, -0.4))
            * crate::math::Mat4::from_rotation_y(20f32.to_radians());
        m.transform(&xf);
        let corners = m.positions.clone();
        let hull = Shape::Mesh(m).convex_hull().expect("a box is convex");
        assert_eq!(hull.planes.len(), 6);
        let centre = corners.iter().copied().sum::<Vec3>() / 8.0;
        assert!(hull.contains(centre, 0.0));
        for c in &corners {
            let on = hull
                .planes
                .iter()
                .filter(|&&(q, n)| n.dot(*c - q).abs() < 1e-5)
                .count();
            assert_eq!(on, 3, "corner {c} on {on} planes");
        }
        assert!(
            hull.planes
                .iter()
                .all(|p| (p.1.length() - 1.0).abs() < 1e-5)
        );
        // 1 mm outside the top face, seen from its planes
        let top = xf.transform_point3(Vec3::new(0.0, 1.201, 0.0));
        assert!(!hull.contains(top, 1e-4));
        assert!(hull.contains(top, 2e-3));
        let quad = TriangleMesh::quad(Vec3::ZERO, Vec3::X, Vec3::Z);
        assert!(Shape::Mesh(quad).convex_hull().is_none());
        let ball = Sphere {
            center: Vec3::ZERO,
            radius: 1.0,
        };
        assert!(Shape::Sphere(ball).convex_hull().is_none());
    }

    #[test]
    fn sphere_hits_near_and_far() {
        let s = Sphere {
            center: Vec3::new(0.0, 0.0, 5.0),
            radius: 1.0,
        };
        let r = Ray::new(Vec3::ZERO, Vec3::Z);
        assert!((s.intersect(&r, 100.0).unwrap() - 4.0).abs() < 1e-5);
        let inside = Ray::new(Vec3::new(0.0, 0.0, 5.0), Vec3::Z);
        assert!((s.intersect(&inside, 100.0).unwrap() - 1.0).abs() < 1e-5);
        assert!(s.intersect(&r, 3.9).is_none());
        let miss = Ray::new(Vec3::new(0.0, 1.01, 0.0), Vec3::Z);
        assert!(s.intersect(&miss, 100.0).is_none());
    }

    #[test]
    fn disk_hits_inside_radius() {
        let d = Disk {
            center: Vec3::ZERO,
            normal: Vec3::Y,
            radius: 2.0,
        };
        let r = Ray::new(Vec3::new(1.9, 1.0, 0.0), -Vec3::Y);
        assert!((d.intersect(&r, 10.0).unwrap() - 1.0).abs() < 1e-6);
        let r = Ray::new(Vec3::new(1.5, 1.0, 1.5), -Vec3::Y);
        assert!(d.intersect(&r, 10.0).is_none());
        let b = Shape::Disk(d).bounds();
        assert!((b.max.x - 2.0).abs() < 1e-6 && b.max.y.abs() < 1e-6);
    }
}
