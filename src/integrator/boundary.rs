//! Boundary renormalisation of the density-estimation kernels (issue 15, item 1).
//!
//! A photon's kernel disk (perpendicular to the camera ray for the beam estimate, in the
//! tangent plane for a surface gather) that reaches past the edge of the region where
//! photons can be (a medium's boundary, a wall, the edge of a quad) loses the kernel mass
//! outside: the estimate comes out low by that fraction. The fix renormalises each
//! photon's weight by the kernel mass `M` of the part of its disk inside the region, with
//! the region near the disk modelled as an intersection of half-planes (in the disk's
//! plane): `E[sum_p w_p / M] = int rho` for a density `rho` that is uniform over the disk
//! inside the region, and `M = 1` (no change, to the last bit) for every disk that no
//! boundary line reaches. Photons beyond a cutting line are dropped, so a cut at a surface
//! that photons *can* pass (a thin card in fog, glass) still gives a consistent estimate
//! of the near side's density; for a locally uniform density the corrected estimate is
//! never above the truth.
//!
//! # The kernel mass inside a convex region
//!
//! On the unit disk (distances in units of the radius `r`) the region is
//! `{x : n_i . x <= h_i}`, unit outward normals `n_i` and distances `h_i >= 0` (the
//! centre inside). In polar coordinates around the centre the mass is
//! `int_0^{2 pi} G(min(rho(theta), 1)) dtheta` with `rho(theta)` the distance to the
//! region's boundary and `G(rho) = int_0^rho K(s^2) s ds`; since `G(1) = 1 / (2 pi)`,
//! `M = 1 - 1 / (2 pi) int f(rho(theta)) dtheta` with `f(rho) = 1 - rho^2` (constant
//! kernel) or `(1 - rho^2)^3` (biweight), zero for `rho >= 1`. A direction meets line `i`
//! first exactly when the point it meets on line `i` is inside every other half-plane, so
//! the integral splits into one piece per line: the chord of line `i` inside the disk,
//! `y in [-sqrt(1 - h^2), sqrt(1 - h^2)]` along the line, clipped (linearly in `y`) by
//! the other half-planes. With `psi = atan(y / h)`, `rho = h / cos(psi)`, the piece is
//! `P(h, y_hi) - P(h, y_lo)` with the closed forms
//! * constant: `P = psi - h y`,
//! * biweight: `P = psi - 3 h y + 3 h^3 y + h y^3 - h^5 y - 2/3 h^3 y^3 - 1/5 h y^5`
//!
//! (from `int sec^2 = tan`, `int sec^4 = tan + tan^3 / 3`,
//! `int sec^6 = tan + 2/3 tan^3 + 1/5 tan^5`, and `h tan(psi) = y`). One line gives the
//! circular cap (`(acos h - h sqrt(1 - h^2)) / pi` for the constant kernel); two parallel
//! lines a strip; two edges of a face meeting near the centre a corner. The unit tests
//! check it against 2D quadrature.
//!
//! # Where the lines come from
//!
//! * **Beam** ([`BeamCuts`]): the two ends of a camera segment in a medium lie on the
//!   region's boundary when they are a surface (a medium boundary, a wall, glass) or a
//!   face of the global medium's box; the camera's own position is not a boundary. Each
//!   end's plane (unit normal `n`, ray direction `d`) cuts the disk at `x(t)` along the
//!   line at in-disk distance `|t - t_end| |n . d| / |n x d|`: rays normal to the plane
//!   are never cut. The planes are the tangent planes at the ends (exact for planar
//!   boundaries; on curved ones an `O(r / R)` error in the cut part). *Not captured*:
//!   boundaries that the segment does not end on, e.g. a side wall nearly parallel to the
//!   ray (the disk at a point of a ray grazing a wall reaches into the wall).
//! * **Surface** ([`FaceCuts`]): the edges of the hit's planar face when the shape knows
//!   it ([`crate::geometry::Shape::face`]: quads and box faces, parallelograms; disks, by
//!   the tangent line of the rim nearest the hit, a half-plane that contains the disk, so
//!   it under-corrects). Meshes loaded from files are not corrected: their triangle edges
//!   are not boundaries, and only open borders would be.
//!
//! Where the geometry is not known, nothing is corrected (`M = 1`).

use crate::geometry::Face;
use crate::integrator::kernel::{Kernel, kernel_weight};
use crate::math::{Vec2, Vec3};
use std::f64::consts::TAU;

/// Smallest kernel mass a correction divides by: a disk whose inside part is smaller (a
/// centre within `1e-3 r` of a corner of two lines) keeps the factor `1 / MIN_MASS`, so a
/// degenerate corner cannot blow up the estimate.
pub const MIN_MASS: f32 = 1e-3;

/// One boundary line in the plane of a unit disk: `{x : n . x <= h}` is inside, `n` the
/// unit outward normal, `h >= 0` the distance of the line from the disk's centre (in
/// units of the radius).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Line {
    /// Unit outward normal.
    pub n: Vec2,
    /// Distance from the centre (radius units), `>= 0`.
    pub h: f32,
}

/// `P(h, y)` of the module docs: the antiderivative along line `i`'s chord.
#[inline]
fn chord_primitive(kernel: Kernel, h: f64, y: f64) -> f64 {
    let psi = y.atan2(h);
    match kernel {
        Kernel::Constant => psi - h * y,
        Kernel::Biweight => {
            let (h2, y2) = (h * h, y * y);
            psi - h * y * (3.0 - 3.0 * h2 - y2 + h2 * h2 + (2.0 / 3.0) * h2 * y2 + 0.2 * y2 * y2)
        }
    }
}

/// The mass of the normalised `kernel` on the unit disk inside the convex region
/// `{x : n_i . x <= h_i for all lines}` (the centre inside: `h_i >= 0`; negative `h` is
/// taken as 0). Exact, in closed form (module docs); 1 when no line meets the disk.
///
/// ```
/// use hashbeam::integrator::boundary::{Line, kernel_mass};
/// use hashbeam::integrator::kernel::Kernel;
/// use hashbeam::math::Vec2;
/// // a line through the centre leaves half the disk
/// let half = kernel_mass(Kernel::Biweight, &[Line { n: Vec2::X, h: 0.0 }]);
/// assert!((half - 0.5).abs() < 1e-6);
/// // a line beyond the disk changes nothing
/// assert_eq!(kernel_mass(Kernel::Constant, &[Line { n: Vec2::Y, h: 1.5 }]), 1.0);
/// ```
pub fn kernel_mass(kernel: Kernel, lines: &[Line]) -> f32 {
    let mut deficit = 0.0f64;
    for (i, li) in lines.iter().enumerate() {
        let hi_ = li.h.max(0.0) as f64;
        if hi_ >= 1.0 {
            continue;
        }
        let (ni, ti) = (li.n.as_dvec2(), li.n.perp().as_dvec2());
        let c = (1.0 - hi_ * hi_).max(0.0).sqrt();
        let (mut lo, mut hi) = (-c, c);
        for (j, lj) in lines.iter().enumerate() {
            let hj = lj.h.max(0.0) as f64;
            if j == i || hj >= 1.0 {
                continue;
            }
            // the chord point h n_i + y t_i must satisfy n_j . x <= h_j: a y <= b
            let nj = lj.n.as_dvec2();
            let a = nj.dot(ti);
            let b = hj - hi_ * nj.dot(ni);
            if a > 1e-12 {
                hi = hi.min(b / a);
            } else if a < -1e-12 {
                lo = lo.max(b / a);
            } else if b < 0.0 || (b == 0.0 && j < i) {
                // parallel: line i lies beyond line j (or duplicates it: counted once)
                hi = lo;
            }
        }
        if lo < hi {
            deficit += chord_primitive(kernel, hi_, hi) - chord_primitive(kernel, hi_, lo);
        }
    }
    if deficit <= 0.0 {
        return 1.0;
    }
    (1.0 - deficit / TAU).clamp(0.0, 1.0) as f32
}

/// `kernel_weight / max(M, MIN_MASS)` for a photon at squared distance `dist_sq` with
/// radius squared `radius_sq`, `lines` in scene units (`h` the distance of the line from
/// the kernel's centre); the plain [`kernel_weight`] when no line is closer than the
/// radius.
#[inline]
fn renormalised(kernel: Kernel, dist_sq: f32, radius_sq: f32, lines: &[(Vec2, f32)]) -> f32 {
    let w = kernel_weight(kernel, dist_sq, radius_sq);
    if w == 0.0 {
        return w;
    }
    match mass_inside(kernel, radius_sq, lines) {
        None => w,
        Some(m) => w / m.max(MIN_MASS),
    }
}

/// The kernel mass of the disk of radius squared `radius_sq` inside `lines` (at most 4,
/// in scene units as in [`renormalised`]); `None` when no line is closer than the radius
/// (the mass is then exactly 1) or the radius is 0.
#[inline]
fn mass_inside(kernel: Kernel, radius_sq: f32, lines: &[(Vec2, f32)]) -> Option<f32> {
    if radius_sq <= 0.0 || lines.iter().all(|&(_, h)| h * h >= radius_sq) {
        return None;
    }
    let r = radius_sq.sqrt();
    let mut unit = [Line { n: Vec2::X, h: 1.0 }; 4];
    let k = lines.len().min(unit.len());
    for (u, &(n, h)) in unit.iter_mut().zip(lines) {
        *u = Line { n, h: h / r };
    }
    Some(kernel_mass(kernel, &unit[..k]))
}

/// One cutting plane of a beam segment, projected into the disk plane.
#[derive(Clone, Copy, Debug)]
struct BeamCut {
    /// A point of the plane.
    q: Vec3,
    /// Unit outward normal (away from the segment's inside).
    o: Vec3,
    /// Ray parameter where the ray meets the plane.
    t: f32,
    /// `|n . d| / |n x d|`: in-disk distance of the line per unit of `|t - t_end|`.
    slope: f32,
    /// The line's outward normal in the disk frame.
    n2: Vec2,
}

/// The cutting planes of one camera segment in a medium, for [`BeamCuts::weight`]: at
/// most one per end (module docs). Empty cuts ([`BeamCuts::NONE`]) give the plain kernel
/// weight.
#[derive(Clone, Copy, Debug)]
pub struct BeamCuts {
    cuts: [Option<BeamCut>; 2],
}

impl BeamCuts {
    /// No correction.
    pub const NONE: BeamCuts = BeamCuts { cuts: [None, None] };

    /// The cuts of the segment `o + t d` (unit `d`), whose start lies
    /// on the plane through `start.0` with normal `start.1` and whose end on `end`'s
    /// (`None`: that end is not a boundary, e.g. the camera inside the medium). A plane
    /// (nearly) perpendicular to the ray cuts nothing, nor does one (nearly) parallel to
    /// it (the segment would not end on it).
    pub fn new(o: Vec3, d: Vec3, start: Option<(Vec3, Vec3)>, end: Option<(Vec3, Vec3)>) -> Self {
        let frame = d.any_orthonormal_pair();
        let cut = |plane: Option<(Vec3, Vec3)>, sign: f32| -> Option<BeamCut> {
            let (q, n) = plane?;
            let n = n.normalize_or_zero();
            let cos = n.dot(d);
            // outward: against d at the start (sign -1), along d at the end (sign +1)
            let o_n = if cos * sign >= 0.0 { n } else { -n };
            let cos = cos.abs();
            let perp = o_n - o_n.dot(d) * d;
            let sin = perp.length();
            if cos < 1e-4 || sin < 1e-4 {
                return None;
            }
            let t = n.dot(q - o) / n.dot(d);
            if !t.is_finite() {
                return None;
            }
            let p = perp / sin;
            Some(BeamCut {
                q,
                o: o_n,
                t,
                slope: cos / sin,
                n2: Vec2::new(p.dot(frame.0), p.dot(frame.1)),
            })
        };
        BeamCuts {
            cuts: [cut(start, -1.0), cut(end, 1.0)],
        }
    }

    /// True when no end cuts.
    pub fn is_none(&self) -> bool {
        self.cuts.iter().all(Option::is_none)
    }

    /// The renormalised kernel weight of a photon at `x` reported by a crossing query
    /// with `t_proj` (projection of `x` on the ray) and squared distance `dist_sq` from
    /// the ray, radius squared `radius_sq`: [`kernel_weight`] divided by the kernel mass
    /// of the disk at `x(t_proj)` inside the cuts, 0 for a photon beyond a cut; exactly
    /// [`kernel_weight`] when no cut comes within the radius.
    #[inline]
    pub fn weight(
        &self,
        kernel: Kernel,
        dist_sq: f32,
        radius_sq: f32,
        t_proj: f32,
        x: Vec3,
    ) -> f32 {
        let mut lines = [(Vec2::X, 0.0f32); 2];
        let mut k = 0;
        for c in self.cuts.iter().flatten() {
            let h = (t_proj - c.t).abs() * c.slope;
            if h * h >= radius_sq {
                continue;
            }
            if c.o.dot(x - c.q) > 0.0 {
                return 0.0;
            }
            lines[k] = (c.n2, h);
            k += 1;
        }
        if k == 0 {
            return kernel_weight(kernel, dist_sq, radius_sq);
        }
        renormalised(kernel, dist_sq, radius_sq, &lines[..k])
    }
}

/// The edges of a planar face around a surface hit, for [`FaceCuts::weight`].
#[derive(Clone, Copy, Debug)]
pub struct FaceCuts {
    lines: [(Vec2, f32); 4],
    len: usize,
}

impl FaceCuts {
    /// No correction.
    pub const NONE: FaceCuts = FaceCuts {
        lines: [(Vec2::X, 0.0); 4],
        len: 0,
    };

    /// The edges of `face` around the point `p` of its plane (in scene units).
    pub fn new(face: &Face, p: Vec3) -> Self {
        match *face {
            Face::Parallelogram { corner, e1, e2 } => {
                let u = e1.normalize_or_zero();
                let v = (e2 - e2.dot(u) * u).normalize_or_zero();
                if u == Vec3::ZERO || v == Vec3::ZERO {
                    return Self::NONE;
                }
                let to2 = |w: Vec3| Vec2::new(w.dot(u), w.dot(v));
                let (a, b) = (to2(e1), to2(e2));
                let c = to2(p - corner);
                let verts = [Vec2::ZERO, a, a + b, b];
                let centroid = 0.5 * (a + b);
                let mut lines = [(Vec2::X, 0.0); 4];
                for (k, line) in lines.iter_mut().enumerate() {
                    let (p0, p1) = (verts[k], verts[(k + 1) % 4]);
                    let mut n = (p1 - p0).perp().normalize_or_zero();
                    if n.dot(centroid - p0) > 0.0 {
                        n = -n;
                    }
                    *line = (n, n.dot(p0 - c).max(0.0));
                }
                FaceCuts { lines, len: 4 }
            }
            Face::Disk {
                center,
                normal,
                radius,
            } => {
                let w = p - center;
                let w = w - w.dot(normal) * normal;
                let dist = w.length();
                if dist <= 0.0 {
                    return Self::NONE;
                }
                // the rim's tangent line nearest p: a half-plane containing the disk
                FaceCuts {
                    lines: [
                        (Vec2::X, (radius - dist).max(0.0)),
                        (Vec2::X, 0.0),
                        (Vec2::X, 0.0),
                        (Vec2::X, 0.0),
                    ],
                    len: 1,
                }
            }
        }
    }

    /// The mass of `kernel` over the disk of radius squared `radius_sq` inside the face
    /// (1 when no edge is closer than the radius). With [`Kernel::Constant`] the area
    /// fraction: a `k`-nearest-neighbour radius `r` next to an edge holds `k` photons in
    /// the area fraction `A` of its disk, so the density's own radius is `r sqrt(A)`
    /// (what `photon`'s map build uses).
    pub fn mass(&self, kernel: Kernel, radius_sq: f32) -> f32 {
        mass_inside(kernel, radius_sq, &self.lines[..self.len]).unwrap_or(1.0)
    }

    /// The renormalised kernel weight of a photon at squared distance `dist_sq` from
    /// the hit, radius squared `radius_sq`: [`kernel_weight`] divided by the kernel mass
    /// of the disk inside the face; exactly [`kernel_weight`] when no edge comes within
    /// the radius.
    #[inline]
    pub fn weight(&self, kernel: Kernel, dist_sq: f32, radius_sq: f32) -> f32 {
        renormalised(kernel, dist_sq, radius_sq, &self.lines[..self.len])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    /// The mass by 2D midpoint quadrature over the unit disk (an independent reference).
    fn quadrature(kernel: Kernel, lines: &[Line], n: usize) -> f64 {
        let mut s = 0.0f64;
        let h = 2.0 / n as f64;
        for i in 0..n {
            let x = -1.0 + (i as f64 + 0.5) * h;
            for j in 0..n {
                let y = -1.0 + (j as f64 + 0.5) * h;
                let u = x * x + y * y;
                if u > 1.0 {
                    continue;
                }
                if lines
                    .iter()
                    .any(|l| l.n.x as f64 * x + l.n.y as f64 * y > l.h as f64)
                {
                    continue;
                }
                s += kernel.eval(u as f32) as f64;
            }
        }
        s * h * h
    }

    fn line(angle: f64, h: f32) -> Line {
        Line {
            n: Vec2::new(angle.cos() as f32, angle.sin() as f32),
            h,
        }
    }

    /// One line: the constant kernel's cap in closed form, both kernels against
    /// quadrature.
    #[test]
    fn one_line_matches_cap_and_quadrature() {
        for &h in &[0.0f32, 0.1, 0.37, 0.5, 0.8, 0.99] {
            let l = [line(0.7, h)];
            let hd = h as f64;
            let cap = ((hd.acos() - hd * (1.0 - hd * hd).sqrt()) / PI) as f32;
            let m = kernel_mass(Kernel::Constant, &l);
            assert!(
                (m - (1.0 - cap)).abs() < 1e-6,
                "h {h}: {m} vs {}",
                1.0 - cap
            );
            for k in [Kernel::Constant, Kernel::Biweight] {
                let q = quadrature(k, &l, 2000);
                let m = kernel_mass(k, &l) as f64;
                assert!((m - q).abs() < 2e-4, "{k} h {h}: {m} vs quadrature {q}");
            }
        }
    }

    /// The biweight cap against the brief's 1-D form
    /// `16 / (5 pi) int_h^1 (1 - x^2)^(5/2) dx` (midpoint rule).
    #[test]
    fn biweight_cap_matches_chord_integral() {
        for &h in &[0.0f64, 0.2, 0.6, 0.9] {
            let n = 200_000;
            let dx = (1.0 - h) / n as f64;
            let cap: f64 = (0..n)
                .map(|i| {
                    let x = h + (i as f64 + 0.5) * dx;
                    (1.0 - x * x).powf(2.5)
                })
                .sum::<f64>()
                * dx
                * 16.0
                / (5.0 * PI);
            let m = kernel_mass(Kernel::Biweight, &[line(-2.0, h as f32)]) as f64;
            assert!((1.0 - m - cap).abs() < 1e-6, "h {h}: {} vs {cap}", 1.0 - m);
        }
    }

    /// Two lines (strips, corners of several angles, overlapping and disjoint cut
    /// parts), three and four lines (a small parallelogram face), against quadrature.
    #[test]
    fn several_lines_match_quadrature() {
        let cases: Vec<Vec<Line>> = vec![
            vec![line(0.0, 0.3), line(PI, 0.4)],
            vec![line(0.0, 0.2), line(PI, 0.1)],
            vec![line(0.0, 0.3), line(0.5 * PI, 0.2)],
            vec![line(0.0, 0.05), line(0.5 * PI, 0.05)],
            vec![line(0.0, 0.6), line(0.3, 0.5)],
            vec![line(0.0, 0.3), line(2.5, 0.7)],
            vec![line(0.0, 0.4), line(0.0, 0.4)],
            vec![line(0.0, 0.4), line(0.0, 0.8)],
            vec![line(0.1, 0.3), line(1.9, 0.5), line(3.9, 0.2)],
            vec![
                line(0.0, 0.3),
                line(0.5 * PI, 0.6),
                line(PI, 0.5),
                line(1.5 * PI, 0.2),
            ],
        ];
        for l in &cases {
            for k in [Kernel::Constant, Kernel::Biweight] {
                let q = quadrature(k, l, 2000);
                let m = kernel_mass(k, l) as f64;
                assert!((m - q).abs() < 3e-4, "{k} {l:?}: {m} vs quadrature {q}");
            }
        }
    }

    /// Far from every boundary the correction is exactly the plain kernel weight.
    #[test]
    fn correction_is_one_away_from_boundaries() {
        let k = Kernel::Biweight;
        let cuts = BeamCuts::new(
            Vec3::ZERO,
            Vec3::new(0.6, 0.0, -0.8),
            Some((Vec3::ZERO, Vec3::Z)),
            Some((Vec3::new(0.0, 0.0, -4.0), Vec3::Z)),
        );
        // t = 2.5 is 2 units from both planes in height: far beyond r = 0.1
        let x = Vec3::new(0.6, 0.0, -0.8) * 2.5 + Vec3::new(0.0, 0.05, 0.0);
        let (d2, r2) = (0.0025, 0.01);
        assert_eq!(cuts.weight(k, d2, r2, 2.5, x), kernel_weight(k, d2, r2));
        let face = Face::Parallelogram {
            corner: Vec3::ZERO,
            e1: Vec3::X * 2.0,
            e2: Vec3::Z * 2.0,
        };
        let fc = FaceCuts::new(&face, Vec3::new(1.0, 0.0, 0.7));
        assert_eq!(fc.weight(k, d2, r2), kernel_weight(k, d2, r2));
        assert_eq!(
            BeamCuts::NONE.weight(k, d2, r2, 0.0, Vec3::ZERO),
            kernel_weight(k, d2, r2)
        );
    }

    /// The beam cut of an oblique plane: the in-disk distance `h / |n x d|` with
    /// `h = t |n . d|`, and photons beyond the plane dropped.
    #[test]
    fn beam_cut_geometry() {
        let k = Kernel::Constant;
        // 60 degrees from the plane's normal, starting on the plane z = 0
        let (s, c) = (60f32.to_radians().sin(), 60f32.to_radians().cos());
        let d = Vec3::new(s, 0.0, -c);
        let cuts = BeamCuts::new(Vec3::ZERO, d, Some((Vec3::ZERO, Vec3::Z)), None);
        let t = 0.05;
        let r = 0.1f32;
        let a = t * c / s / r;
        let want = kernel_mass(k, &[Line { n: Vec2::X, h: a }]);
        let x = d * t; // photon on the axis
        let w = cuts.weight(k, 0.0, r * r, t, x);
        let plain = kernel_weight(k, 0.0, r * r);
        assert!((w * want / plain - 1.0).abs() < 1e-5, "{w} {want} {plain}");
        // a photon above the plane is dropped
        let above = d * t + Vec3::new(c, 0.0, s) * 0.09;
        assert!(above.z > 0.0);
        assert_eq!(cuts.weight(k, 0.0081, r * r, t, above), 0.0);
    }

    /// The face cuts of a square at a corner: two perpendicular lines.
    #[test]
    fn face_corner_is_a_quarter_plane() {
        let face = Face::Parallelogram {
            corner: Vec3::ZERO,
            e1: Vec3::new(0.0, 0.0, 2.0),
            e2: Vec3::new(2.0, 0.0, 0.0),
        };
        let fc = FaceCuts::new(&face, Vec3::new(1e-9, 0.0, 1e-9));
        let k = Kernel::Biweight;
        let w = fc.weight(k, 0.0, 0.01);
        let plain = kernel_weight(k, 0.0, 0.01);
        assert!((w / plain - 4.0).abs() < 1e-3, "{}", w / plain);
    }
}
