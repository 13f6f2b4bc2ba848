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
//!   boundaries; on curved ones an `O(r / R)` error in the cut part).
//! * **Beam sides** ([`BeamCuts::with_hull`]): the faces of a box known to hold the
//!   segment's medium ([`crate::scene::Scene::medium_hull`]: the global medium's box, or
//!   a `box` shape with the medium inside) that come within the map's largest radius of
//!   the segment, whether it ends on them or not: a ray grazing a medium box's face (the
//!   floor of a fog box, seen from a camera above it) has the disks along it cut by that
//!   face. A plane at signed distance `s(t) = n . (x(t) - q)` cuts the disk at `x(t)` at
//!   the in-disk distance `-s(t) / |n x d|` (the end cuts' formula is the case
//!   `s(t_end) = 0`). *Not captured*: boundaries of other shapes (a ball or a mesh in the
//!   medium, a box's outside) that the segment does not end on.
//! * **Surface** ([`FaceCuts`]): the edges of the hit's planar face when the shape knows
//!   it ([`crate::geometry::Shape::face`]: quads and box faces, parallelograms; disks, by
//!   the tangent line of the rim nearest the hit, a half-plane that contains the disk, so
//!   it under-corrects). Meshes loaded from files are not corrected: their triangle edges
//!   are not boundaries, and only open borders would be.
//!
//! Where the geometry is not known, nothing is corrected (`M = 1`).
//!
//! # Parts, and local-linear weights
//!
//! [`BoundaryParts`] switches the parts apart (beam start, end and side cuts, face cuts, the
//! map build's radius shrink near face edges) for measurement; all are on by default.
//! `faces_linear` (on by default) and `beam_linear` (off by default) replace the
//! division by `M` with the local-linear boundary kernel `K(y) (A + B . y)`
//! ([`linear_factor`]), whose zeroth moment over the inside part is 1 and first moment 0
//! (moments in closed form: [`kernel_moments`]): a renormalised truncated kernel is
//! exact for a uniform density, the local-linear one also for a linear one (the
//! truncated kernel's centroid lies inward, so a gradient towards the boundary reads as
//! a bias of order `r`). Both are 1 (to the last bit) where no line reaches the disk, so
//! both stay consistent as `r -> 0`; neither clamps.
//!
//! Why local-linear for surfaces (2026-12-17, `tests/boundary_bias.rs`
//! `corner_parts_cornell`, the empty Cornell box, 32 passes of 100 000 photons): the
//! ceiling is lit only indirectly, and its irradiance falls towards the back wall (the
//! wall's top strip, above the light's plane, has no direct light), so the
//! renormalised half disk, whose centroid lies away from the wall, read the ceiling by
//! the back wall +4.8 % (se 2.1 %) high; local-linear weights read -0.2 % (se 3.1 %),
//! the other four groups moving by less than their standard errors. Faces alone
//! (without the radius shrink) read -3.9 % (se 1.7 %). The price is noise at the
//! corners (per-pass standard error about 1.5 times the renormalised one on the ceiling);
//! the measured figures at 384 passes are in the README. The beam kernels stay
//! renormalised: on cornell_fog local-linear beam weights moved no group and added noise.
//!
//! On `scenes/cornell_fog.json` (issue 15's last acceptance point; `tests/boundary_bias.rs`
//! `corner_parts_cornell_fog`, 24 passes of 100 000 photons, 2026-12-17) the surface face
//! cuts and the shrink make almost all of the correction at the corners (+9 % to +17 %
//! of the pixel), the beam end cuts +0.1 % to +0.8 %; the beam term is 37 % to 76 % of a
//! corner pixel, the surface maps' term 14 % to 24 % uncorrected. Local-linear weights
//! moved no group by more than its standard error (paired, about 1 %) and raised the
//! per-pass noise of the corner pixels by 10 % to 40 % (beam and surface together). Groups 0.15
//! from the edges (beyond the kernels) agree with the path tracer within 1.1 %, with and
//! without the correction. At 96 passes (`cornell_fog_corners_match_path_tracer`) the
//! five corner groups are -1.1 %, -2.2 %, +1.3 %, +0.3 %, -0.5 % corrected (combined se
//! 0.5 % to 0.9 %), -9 % to -17 % uncorrected.

use crate::geometry::{ConvexHull, Face};
use crate::integrator::kernel::{Kernel, kernel_weight};
use crate::math::{Vec2, Vec3};
use crate::scene::Scene;
use glam::DVec2;
use std::f64::consts::TAU;

/// Smallest kernel mass a correction divides by: a disk whose inside part is smaller (a
/// centre within `1e-3 r` of a corner of two lines) keeps the factor `1 / MIN_MASS`, so a
/// degenerate corner cannot blow up the estimate.
pub const MIN_MASS: f32 = 1e-3;

/// Which parts of the boundary correction apply when it is on (all of them by default):
/// switches for measuring each part's share of the correction (`tests/boundary_bias.rs`
/// measures the cornell_fog corners with each part on and off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoundaryParts {
    /// Beam kernels cut at the plane of the surface a camera segment starts on.
    pub beam_start: bool,
    /// Beam kernels cut at the plane of the surface a camera segment ends on.
    pub beam_end: bool,
    /// Beam kernels cut at the planes of the box holding the segment's medium
    /// ([`crate::scene::Scene::medium_hull`]) that the segment does not end on: the
    /// faces a ray grazes.
    pub beam_sides: bool,
    /// Surface kernels renormalised over the part of their disk inside the hit's face.
    pub faces: bool,
    /// Surface density radii shrunk by `sqrt(A)` near face edges (`photon`'s map build).
    pub shrink: bool,
    /// The cut beam kernels made local-linear ([`linear_factor`]: zeroth moment 1 and
    /// first moment 0 over the inside part) instead of divided by their mass; off by
    /// default (measured: module docs).
    pub beam_linear: bool,
    /// The cut surface kernels made local-linear instead of divided by their mass; on
    /// by default (measured: module docs).
    pub faces_linear: bool,
}

impl BoundaryParts {
    /// The correction as rendered: every part on, local-linear surface weights and
    /// mass-renormalised beam weights.
    pub const DEFAULT: BoundaryParts = BoundaryParts {
        beam_start: true,
        beam_end: true,
        beam_sides: true,
        faces: true,
        shrink: true,
        beam_linear: false,
        faces_linear: true,
    };
}

impl Default for BoundaryParts {
    fn default() -> Self {
        Self::DEFAULT
    }
}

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
    for_each_piece(lines, |h, _, _, lo, hi| {
        deficit += chord_primitive(kernel, h, hi) - chord_primitive(kernel, h, lo);
    });
    if deficit <= 0.0 {
        return 1.0;
    }
    (1.0 - deficit / TAU).clamp(0.0, 1.0) as f32
}

/// The pieces of the module docs' decomposition: for each line that meets the unit
/// disk, `f(h, n, t, y_lo, y_hi)` with its distance `h`, unit normal `n`, tangent
/// `t = perp(n)` and the part `[y_lo, y_hi]` of its chord (the points `h n + y t`) that
/// the other half-planes keep (none when they keep nothing).
fn for_each_piece(lines: &[Line], mut f: impl FnMut(f64, DVec2, DVec2, f64, f64)) {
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
            f(hi_, ni, ti, lo, hi);
        }
    }
}

/// The zeroth, first and second moments of the normalised kernel over the part of the
/// unit disk inside some lines ([`kernel_moments`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    /// `int K`: the mass ([`kernel_mass`]).
    pub m0: f64,
    /// `int K x`: the mass times the centroid (zero for the whole disk).
    pub m1: DVec2,
    /// `int K x x^T` as `[xx, xy, yy]`.
    pub m2: [f64; 3],
}

/// A polynomial `sum c_k rho^k` as its terms `(k, c_k)`.
type Poly = &'static [(i32, f64)];

/// Coefficients `c_k` of `G1(rho) = int_rho^1 K(s^2) s^2 ds = sum c_k rho^k` and
/// `G2(rho) = int_rho^1 K(s^2) s^3 ds`.
fn moment_polys(kernel: Kernel) -> (Poly, Poly) {
    use std::f64::consts::FRAC_1_PI as P;
    match kernel {
        Kernel::Constant => (
            &[(0, P / 3.0), (3, -P / 3.0)],
            &[(0, P / 4.0), (4, -P / 4.0)],
        ),
        Kernel::Biweight => (
            &[
                (0, 3.0 * P * 8.0 / 105.0),
                (3, -P),
                (5, 3.0 * P * 0.4),
                (7, -3.0 * P / 7.0),
            ],
            &[
                (0, 3.0 * P / 24.0),
                (4, -0.75 * P),
                (6, P),
                (8, -3.0 * P / 8.0),
            ],
        ),
    }
}

/// `h^k S_m(y / h)` with `S_m(T) = int_0^T (1 + x^2)^(m - 1) dx = sum_i C(m-1, i)
/// T^(2i+1) / (2i+1)` (so `S_m(tan psi)` is the antiderivative of `sec^(2m) psi`), as a
/// polynomial in `h` and `y` (`k >= 2m - 1`: finite at `h = 0`).
fn sec_primitive(m: i32, k: i32, h: f64, y: f64) -> f64 {
    let mut binom = 1.0;
    let mut s = 0.0;
    for i in 0..m {
        let j = 2 * i + 1;
        s += binom / j as f64 * h.powi(k - j) * y.powi(j);
        binom *= (m - 1 - i) as f64 / (i + 1) as f64;
    }
    s
}

/// The moments of `kernel` over the unit disk inside the convex region of `lines` (as
/// [`kernel_mass`]), in closed form: the part outside is, per piece of the module docs'
/// decomposition, `int dpsi u(psi) G1(rho)` and `int dpsi u u^T G2(rho)` with
/// `u = cos psi n + sin psi t`, `rho = h sec psi`, polynomials `G1`, `G2` of `rho`
/// (`moment_polys`), integrated term by term (`int cos psi sec^k psi`,
/// `int sin psi sec^k psi = sec^(k-1) psi / (k-1)`, ...; `h tan psi = y`,
/// `h sec psi = rho`). The unit tests check it against 2D quadrature.
///
/// ```
/// use hashbeam::integrator::boundary::{Line, kernel_moments};
/// use hashbeam::integrator::kernel::Kernel;
/// use hashbeam::math::Vec2;
/// // the half-disk x <= 0: mass 1/2, centroid on the negative x axis
/// let m = kernel_moments(Kernel::Biweight, &[Line { n: Vec2::X, h: 0.0 }]);
/// assert!((m.m0 - 0.5).abs() < 1e-6 && m.m1.x < 0.0 && m.m1.y.abs() < 1e-9);
/// ```
pub fn kernel_moments(kernel: Kernel, lines: &[Line]) -> Moments {
    let (g1, g2) = moment_polys(kernel);
    let full2 = std::f64::consts::PI * g2[0].1;
    let (mut o1, mut o2) = (DVec2::ZERO, [0.0f64; 3]);
    for_each_piece(lines, |h, n, t, lo, hi| {
        // antiderivatives of the n and t components of u G1, and of u u^T G2
        let f1 = |y: f64| -> (f64, f64) {
            let psi = y.atan2(h);
            let (sp, cp) = psi.sin_cos();
            let rho = (h * h + y * y).sqrt();
            let (mut fn_, mut ft) = (0.0, 0.0);
            for &(k, c) in g1 {
                if k == 0 {
                    fn_ += c * sp;
                    ft -= c * cp;
                } else {
                    fn_ += c * sec_primitive((k - 1) / 2, k, h, y);
                    ft += c * h * rho.powi(k - 1) / (k - 1) as f64;
                }
            }
            (fn_, ft)
        };
        let f2 = |y: f64| -> [f64; 3] {
            let psi = y.atan2(h);
            let (sp, cp) = psi.sin_cos();
            let rho = (h * h + y * y).sqrt();
            let (mut nn, mut nt, mut tt) = (0.0, 0.0, 0.0);
            for &(k, c) in g2 {
                if k == 0 {
                    nn += c * 0.5 * (psi + sp * cp);
                    nt += c * 0.5 * sp * sp;
                    tt += c * 0.5 * (psi - sp * cp);
                } else {
                    let m = k / 2;
                    nn += c * sec_primitive(m - 1, k, h, y);
                    nt += c * h * h * rho.powi(k - 2) / (k - 2) as f64;
                    tt += c * (sec_primitive(m, k, h, y) - sec_primitive(m - 1, k, h, y));
                }
            }
            [nn, nt, tt]
        };
        let ((a_n, a_t), (b_n, b_t)) = (f1(hi), f1(lo));
        o1 += n * (a_n - b_n) + t * (a_t - b_t);
        let (a, b) = (f2(hi), f2(lo));
        let (nn, nt, tt) = (a[0] - b[0], a[1] - b[1], a[2] - b[2]);
        o2[0] += nn * n.x * n.x + 2.0 * nt * n.x * t.x + tt * t.x * t.x;
        o2[1] += nn * n.x * n.y + nt * (n.x * t.y + t.x * n.y) + tt * t.x * t.y;
        o2[2] += nn * n.y * n.y + 2.0 * nt * n.y * t.y + tt * t.y * t.y;
    });
    Moments {
        m0: kernel_mass(kernel, lines) as f64,
        m1: -o1,
        m2: [full2 - o2[0], -o2[1], full2 - o2[2]],
    }
}

/// The local-linear boundary factor `A + B . y` of a photon at `y` (in units of the
/// radius, in the frame of `lines`): with the moments `m0, m1, m2` of the kernel over the
/// inside part ([`kernel_moments`]), `B = -A m2^-1 m1` and
/// `A = 1 / (m0 - m1^T m2^-1 m1)` give `int_inside K (A + B . y) = 1` and
/// `int_inside K (A + B . y) y = 0`: the estimate of a density that is *linear* over the
/// disk is exact (the mass-renormalised kernel is exact only for a uniform one: its
/// centroid lies inside, which reads a gradient towards the boundary as a bias).
/// Exactly 1 when no line meets the disk; negative for photons deep on the inner side of
/// a strongly cut disk (not clamped: clamping would bias). Falls back to
/// `1 / max(m0, MIN_MASS)` when the inside part is too thin to fit a gradient.
pub fn linear_factor(kernel: Kernel, lines: &[Line], y: Vec2) -> f32 {
    let m = kernel_moments(kernel, lines);
    let [a, b, c] = m.m2;
    let det = a * c - b * b;
    if m.m0 < MIN_MASS as f64 || det <= 1e-12 {
        return 1.0 / (m.m0 as f32).max(MIN_MASS);
    }
    // g = m2^-1 m1
    let g = DVec2::new(c * m.m1.x - b * m.m1.y, a * m.m1.y - b * m.m1.x) / det;
    let denom = m.m0 - g.dot(m.m1);
    if denom < MIN_MASS as f64 {
        return 1.0 / (m.m0 as f32).max(MIN_MASS);
    }
    let a0 = 1.0 / denom;
    (a0 * (1.0 - g.dot(y.as_dvec2()))) as f32
}

/// The corrected kernel weight of a photon at squared distance `dist_sq` with radius
/// squared `radius_sq`, `lines` in scene units (`h` the distance of the line from the
/// kernel's centre): `kernel_weight / max(M, MIN_MASS)`, or with `offset` (the photon's
/// offset from the centre in the lines' frame, scene units) `kernel_weight` times the
/// local-linear factor ([`linear_factor`]); the plain [`kernel_weight`] when no line is
/// closer than the radius.
#[inline]
fn renormalised(
    kernel: Kernel,
    dist_sq: f32,
    radius_sq: f32,
    lines: &[(Vec2, f32)],
    offset: Option<Vec2>,
) -> f32 {
    let w = kernel_weight(kernel, dist_sq, radius_sq);
    if w == 0.0 {
        return w;
    }
    let Some((unit, k)) = unit_lines(radius_sq, lines) else {
        return w;
    };
    match offset {
        None => w / kernel_mass(kernel, &unit[..k]).max(MIN_MASS),
        Some(y) => w * linear_factor(kernel, &unit[..k], y / radius_sq.sqrt()),
    }
}

/// `lines` (at most 4, scene units as in [`renormalised`]) in units of the radius;
/// `None` when no line is closer than the radius (the kernel is then whole) or the
/// radius is 0.
#[inline]
fn unit_lines(radius_sq: f32, lines: &[(Vec2, f32)]) -> Option<([Line; 4], usize)> {
    if radius_sq <= 0.0 || lines.iter().all(|&(_, h)| h * h >= radius_sq) {
        return None;
    }
    let r = radius_sq.sqrt();
    let mut unit = [Line { n: Vec2::X, h: 1.0 }; 4];
    let k = lines.len().min(unit.len());
    for (u, &(n, h)) in unit.iter_mut().zip(lines) {
        *u = Line { n, h: h / r };
    }
    Some((unit, k))
}

/// The kernel mass of the disk of radius squared `radius_sq` inside `lines` (as
/// [`unit_lines`]); `None` when it is whole.
#[inline]
fn mass_inside(kernel: Kernel, radius_sq: f32, lines: &[(Vec2, f32)]) -> Option<f32> {
    let (unit, k) = unit_lines(radius_sq, lines)?;
    Some(kernel_mass(kernel, &unit[..k]))
}

/// Most cutting planes of one beam segment ([`BeamCuts`]): its two ends and the planes
/// of a medium box within reach.
pub const MAX_BEAM_CUTS: usize = 8;

/// One cutting plane of a beam segment, projected into the disk plane: the disk at
/// `x(t)` is cut by the line at in-disk distance `h(t) = -(c0 + c1 t)`.
#[derive(Clone, Copy, Debug)]
struct BeamCut {
    /// A point of the plane.
    q: Vec3,
    /// Unit outward normal (away from the segment's inside).
    o: Vec3,
    /// `n . (o - q) / |n x d|`: minus the in-disk distance at `t = 0`.
    c0: f32,
    /// `n . d / |n x d|`: its rate along the ray.
    c1: f32,
    /// `1 / |n x d|`: in-disk distance per unit of distance from the plane.
    inv_sin: f32,
    /// The line's outward normal in the disk frame.
    n2: Vec2,
}

impl BeamCut {
    const NONE: BeamCut = BeamCut {
        q: Vec3::ZERO,
        o: Vec3::X,
        c0: 0.0,
        c1: 0.0,
        inv_sin: 0.0,
        n2: Vec2::X,
    };

    /// The plane through `q` with unit outward normal `n` as a cut of the disks along
    /// `o + t d` (frame `frame` perpendicular to `d`); `None` when the plane is (nearly)
    /// perpendicular to the ray: the disks are parallel to it and no line cuts them.
    fn new(o: Vec3, d: Vec3, frame: (Vec3, Vec3), q: Vec3, n: Vec3) -> Option<BeamCut> {
        let perp = n - n.dot(d) * d;
        let sin = perp.length();
        if sin < 1e-4 || !sin.is_finite() {
            return None;
        }
        let p = perp / sin;
        Some(BeamCut {
            q,
            o: n,
            c0: n.dot(o - q) / sin,
            c1: n.dot(d) / sin,
            inv_sin: 1.0 / sin,
            n2: Vec2::new(p.dot(frame.0), p.dot(frame.1)),
        })
    }
}

/// The cutting planes of one camera segment in a medium, for [`BeamCuts::weight`]: at
/// most one per end ([`BeamCuts::new`]) and the planes of a box holding the medium
/// ([`BeamCuts::with_hull`]; module docs). Empty cuts ([`BeamCuts::NONE`]) give the
/// plain kernel weight.
#[derive(Clone, Copy, Debug)]
pub struct BeamCuts {
    cuts: [BeamCut; MAX_BEAM_CUTS],
    len: usize,
    /// The segment's origin and direction, and the disk frame (for local-linear weights).
    o: Vec3,
    d: Vec3,
    frame: (Vec3, Vec3),
    linear: bool,
}

impl BeamCuts {
    /// No correction.
    pub const NONE: BeamCuts = BeamCuts {
        cuts: [BeamCut::NONE; MAX_BEAM_CUTS],
        len: 0,
        o: Vec3::ZERO,
        d: Vec3::Z,
        frame: (Vec3::X, Vec3::Y),
        linear: false,
    };

    /// The same cuts with local-linear weights ([`linear_factor`]) when `on`, else
    /// mass-renormalised ones (the default).
    pub fn local_linear(mut self, on: bool) -> Self {
        self.linear = on;
        self
    }

    /// The cuts of the segment `o + t d` (unit `d`), whose start lies
    /// on the plane through `start.0` with normal `start.1` and whose end on `end`'s
    /// (`None`: that end is not a boundary, e.g. the camera inside the medium). A plane
    /// (nearly) perpendicular to the ray cuts nothing, nor does one (nearly) parallel to
    /// it (the segment would not end on it; an end's plane is the tangent plane of a
    /// possibly curved surface, not to be extended along a grazing ray).
    pub fn new(o: Vec3, d: Vec3, start: Option<(Vec3, Vec3)>, end: Option<(Vec3, Vec3)>) -> Self {
        let frame = d.any_orthonormal_pair();
        let mut cuts = BeamCuts {
            o,
            d,
            frame,
            ..BeamCuts::NONE
        };
        for (plane, sign) in [(start, -1.0f32), (end, 1.0)] {
            let Some((q, n)) = plane else {
                continue;
            };
            let n = n.normalize_or_zero();
            // outward: against d at the start, along d at the end
            let n = if n.dot(d) * sign >= 0.0 { n } else { -n };
            if n.dot(d).abs() < 1e-4 {
                continue;
            }
            if let Some(c) = BeamCut::new(o, d, frame, q, n) {
                cuts.push(c);
            }
        }
        cuts
    }

    /// These cuts and the planes of the box holding medium `m` around the segment
    /// `[0, len]` ([`Scene::medium_hull`] at its midpoint) that come within `reach` (the
    /// map's largest radius): [`BeamCuts::with_hull`]; unchanged where no box is known or
    /// `reach` is 0. The one choice of side planes for the photon and reverse
    /// integrators.
    pub fn with_medium_hull(self, scene: &Scene, m: u32, reach: f32, len: f32) -> Self {
        if reach.is_nan() || reach <= 0.0 {
            return self;
        }
        match scene.medium_hull(m, self.o + self.d * (0.5 * len)) {
            Some(hull) => self.with_hull(hull, reach, len),
            None => self,
        }
    }

    /// These cuts and the planes of `hull` (a convex region holding the medium, outward
    /// normals) that come within `reach` of the segment `[0, len]` (the largest kernel
    /// radius: the others cut no disk), except those that coincide with a cut already
    /// there (an end on the hull's face: within `1e-4 reach`, normals within `1e-6`).
    /// Side planes are exact planes, so unlike the ends they cut at any angle: a ray
    /// grazing a medium box's face has its disks cut by it all along.
    pub fn with_hull(mut self, hull: &ConvexHull, reach: f32, len: f32) -> Self {
        let (o, d) = (self.o, self.d);
        for &(q, n) in &hull.planes {
            // the segment is inside: its distance to the plane is least at an end
            let s0 = n.dot(o - q);
            let s1 = s0 + len * n.dot(d);
            let dist = -(s0.max(s1));
            if dist.is_nan() || dist >= reach {
                continue;
            }
            let same = self.cuts[..self.len]
                .iter()
                .any(|c| c.o.dot(n) > 1.0 - 1e-6 && n.dot(c.q - q).abs() <= 1e-4 * reach);
            if same {
                continue;
            }
            if let Some(c) = BeamCut::new(o, d, self.frame, q, n) {
                self.push(c);
            }
        }
        self
    }

    fn push(&mut self, c: BeamCut) {
        if self.len < MAX_BEAM_CUTS {
            self.cuts[self.len] = c;
            self.len += 1;
        }
    }

    /// True when nothing cuts.
    pub fn is_none(&self) -> bool {
        self.len == 0
    }

    /// Number of cutting planes.
    pub fn count(&self) -> usize {
        self.len
    }

    /// The renormalised kernel weight of a photon at `x` reported by a crossing query
    /// with `t_proj` (projection of `x` on the ray) and squared distance `dist_sq` from
    /// the ray, radius squared `radius_sq`: [`kernel_weight`] divided by the kernel mass
    /// of the disk at `x(t_proj)` inside the cuts, 0 for a photon beyond a cut; exactly
    /// [`kernel_weight`] when no cut comes within the radius. At most 4 cuts (the
    /// nearest planes in the order they were added) count at one disk.
    #[inline]
    pub fn weight(
        &self,
        kernel: Kernel,
        dist_sq: f32,
        radius_sq: f32,
        t_proj: f32,
        x: Vec3,
    ) -> f32 {
        self.cut_weight(
            kernel,
            dist_sq,
            radius_sq,
            x,
            |c| -(c.c0 + c.c1 * t_proj),
            || x - (self.o + self.d * t_proj),
        )
    }

    /// [`BeamCuts::weight`] with the disk centred on the point `c` instead of on the
    /// ray: the reverse integrator's kernel about a camera point `c` that a light
    /// segment passes (`t_proj` the projection of `c` on the segment, `dist_sq` its
    /// squared distance from it). The cuts' planes cut the disk through `c`
    /// perpendicular to the ray at `-n . (c - q) / |n x d|`; 0 when the ray's point
    /// nearest `c`, where the ray crosses that disk, lies beyond a cut.
    #[inline]
    pub fn weight_about(
        &self,
        kernel: Kernel,
        dist_sq: f32,
        radius_sq: f32,
        t_proj: f32,
        c: Vec3,
    ) -> f32 {
        let x = self.o + self.d * t_proj;
        self.cut_weight(
            kernel,
            dist_sq,
            radius_sq,
            x,
            |cut| -cut.o.dot(c - cut.q) * cut.inv_sin,
            || x - c,
        )
    }

    /// The weight of the point `inside` of a disk of radius squared `radius_sq` at
    /// squared distance `dist_sq` from its centre, the cuts' lines at the in-disk
    /// distances `h(cut)` from the centre, `offset()` the point's offset from the centre
    /// (for local-linear weights).
    #[inline]
    fn cut_weight(
        &self,
        kernel: Kernel,
        dist_sq: f32,
        radius_sq: f32,
        inside: Vec3,
        h: impl Fn(&BeamCut) -> f32,
        offset: impl FnOnce() -> Vec3,
    ) -> f32 {
        let mut lines = [(Vec2::X, 0.0f32); 4];
        let mut k = 0;
        for c in &self.cuts[..self.len] {
            let h = h(c).max(0.0);
            if h * h >= radius_sq {
                continue;
            }
            if c.o.dot(inside - c.q) > 0.0 {
                return 0.0;
            }
            if k < lines.len() {
                lines[k] = (c.n2, h);
                k += 1;
            }
        }
        if k == 0 {
            return kernel_weight(kernel, dist_sq, radius_sq);
        }
        let offset = self.linear.then(|| {
            let y = offset();
            Vec2::new(y.dot(self.frame.0), y.dot(self.frame.1))
        });
        renormalised(kernel, dist_sq, radius_sq, &lines[..k], offset)
    }
}

/// The edges of a planar face around a surface hit, for [`FaceCuts::weight`].
#[derive(Clone, Copy, Debug)]
pub struct FaceCuts {
    lines: [(Vec2, f32); 4],
    len: usize,
    /// The point and the lines' frame in the face's plane (for local-linear weights).
    p: Vec3,
    frame: (Vec3, Vec3),
    linear: bool,
}

impl FaceCuts {
    /// No correction.
    pub const NONE: FaceCuts = FaceCuts {
        lines: [(Vec2::X, 0.0); 4],
        len: 0,
        p: Vec3::ZERO,
        frame: (Vec3::X, Vec3::Y),
        linear: false,
    };

    /// The same cuts with local-linear weights ([`linear_factor`]) in
    /// [`FaceCuts::weight_at`] when `on`, else mass-renormalised ones (the default).
    pub fn local_linear(mut self, on: bool) -> Self {
        self.linear = on;
        self
    }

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
                FaceCuts {
                    lines,
                    len: 4,
                    p,
                    frame: (u, v),
                    linear: false,
                }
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
                // (its outward normal the frame's first axis)
                let u = w / dist;
                FaceCuts {
                    lines: [
                        (Vec2::X, (radius - dist).max(0.0)),
                        (Vec2::X, 0.0),
                        (Vec2::X, 0.0),
                        (Vec2::X, 0.0),
                    ],
                    len: 1,
                    p,
                    frame: (u, normal.cross(u)),
                    linear: false,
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
        renormalised(kernel, dist_sq, radius_sq, &self.lines[..self.len], None)
    }

    /// [`FaceCuts::weight`] of a photon at `x` (squared distance `dist_sq` from the
    /// hit), local-linear ([`linear_factor`]) when [`FaceCuts::local_linear`] is on.
    #[inline]
    pub fn weight_at(&self, kernel: Kernel, x: Vec3, dist_sq: f32, radius_sq: f32) -> f32 {
        let offset = self.linear.then(|| {
            let y = x - self.p;
            Vec2::new(y.dot(self.frame.0), y.dot(self.frame.1))
        });
        renormalised(kernel, dist_sq, radius_sq, &self.lines[..self.len], offset)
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

    /// A ray parallel to a box's floor at height `y`: the floor's plane cuts every disk
    /// along it at `y / r` (the one-line mass of [`kernel_mass`]); planes beyond the
    /// reach add no cut, and an end on a hull face is not cut twice.
    #[test]
    fn hull_sides_cut_a_grazing_ray() {
        let hull = ConvexHull::from_aabb(&crate::math::Aabb::from_corners(
            Vec3::ZERO,
            Vec3::new(4.0, 2.0, 2.0),
        ));
        let (y, r) = (0.03f32, 0.1f32);
        let o = Vec3::new(0.5, y, 0.5);
        let d = Vec3::new(1.0, 0.0, 0.3).normalize();
        let len = 3.5 / d.x; // ends on the face x = 4, obliquely
        let end = Some((o + d * len, Vec3::X));
        let ends = BeamCuts::new(o, d, None, end);
        assert_eq!(ends.count(), 1);
        let cuts = ends.with_hull(&hull, r, len);
        // the floor (the end's face x = 4 is there already; the others beyond reach)
        assert_eq!(cuts.count(), 2);
        for k in [Kernel::Constant, Kernel::Biweight] {
            let want = kernel_mass(
                k,
                &[Line {
                    n: Vec2::X,
                    h: y / r,
                }],
            );
            let t = 1.7;
            let x = o + d * t; // on the axis
            let w = cuts.weight(k, 0.0, r * r, t, x);
            let plain = kernel_weight(k, 0.0, r * r);
            assert!(
                (w * want / plain - 1.0).abs() < 1e-5,
                "{k:?} {w} {want} {plain}"
            );
            // without the hull the disk is whole there
            assert_eq!(ends.weight(k, 0.0, r * r, t, x), plain);
        }
        // near the end: the floor and the end's plane, whose lines in the disk are
        // perpendicular (the end's normal has no part along the floor's)
        let t = len - 0.01;
        let (cos, sin) = (d.x, (1.0 - d.x * d.x).sqrt());
        let h_end = (len - t) * cos / sin;
        assert!(h_end < r);
        let k = Kernel::Biweight;
        let want = kernel_mass(
            k,
            &[
                Line {
                    n: Vec2::X,
                    h: y / r,
                },
                Line {
                    n: Vec2::Y,
                    h: h_end / r,
                },
            ],
        );
        let got = cuts.weight(k, 0.0, r * r, t, o + d * t) / kernel_weight(k, 0.0, r * r);
        assert!((got * want - 1.0).abs() < 1e-4, "{got} {want}");
        // a wide reach brings in the side walls and the start's face x = 0 too
        let wide = BeamCuts::new(o, d, None, end).with_hull(&hull, 1.5, len);
        assert_eq!(wide.count(), 5);
        // a photon below the floor is dropped
        let below = o + d * 1.0 + Vec3::new(0.0, -0.04, 0.0);
        assert_eq!(cuts.weight(k, 0.04f32.powi(2), r * r, 1.0, below), 0.0);
    }

    /// The reverse integrator's disk about a camera point `c` at height `y` over a box's
    /// floor, perpendicular to a light ray that passes it obliquely: the floor cuts it at
    /// `y / |n x d|` from `c` (not from the ray's point, which lies lower or higher), and
    /// a light ray whose point nearest `c` is below the floor counts 0.
    #[test]
    fn disk_about_a_camera_point() {
        let hull = ConvexHull::from_aabb(&crate::math::Aabb::from_corners(
            Vec3::new(-4.0, 0.0, -4.0),
            Vec3::new(4.0, 2.0, 4.0),
        ));
        let r = 0.1f32;
        // light going down at 60 degrees from the vertical, in the x-y plane
        let (s60, c60) = (60f32.to_radians().sin(), 60f32.to_radians().cos());
        let d = Vec3::new(s60, -c60, 0.0);
        let o = Vec3::new(-1.0, 1.0, 0.0);
        let len = 1.0 / c60; // to the floor
        let cuts = BeamCuts::new(o, d, None, None).with_hull(&hull, r, len);
        assert_eq!(cuts.count(), 1); // the floor
        let k = Kernel::Biweight;
        let sin = (1.0 - c60 * c60).sqrt(); // |n x d| for the floor's normal
        for (y, off) in [(0.03f32, 0.0f32), (0.06, 0.04), (0.03, -0.04)] {
            // the camera point at height y, offset `off` from the ray across it in the
            // disk (along the disk's direction in which the height varies; the ray's
            // point stays above the floor)
            let e1 = Vec3::new(c60, s60, 0.0); // perpendicular to d, up
            // so that c = x(t_c) + off e1 is at height y
            let t_c = (1.0 - y + off * e1.y) / c60;
            let c = o + d * t_c + e1 * off;
            assert!((c.y - y).abs() < 1e-5);
            let h = y / sin;
            let want = kernel_mass(
                k,
                &[Line {
                    n: Vec2::X,
                    h: h / r,
                }],
            );
            let w = cuts.weight_about(k, off * off, r * r, t_c, c);
            let plain = kernel_weight(k, off * off, r * r);
            assert!(
                (w * want / plain - 1.0).abs() < 1e-4,
                "{y} {off}: {w} {want} {plain}"
            );
            // the disk about the ray's point instead (the photon integrator's) differs
            if off != 0.0 {
                assert!((cuts.weight(k, off * off, r * r, t_c, c) - w).abs() > 1e-3 * w);
            }
        }
        // the ray's point nearest c below the floor: 0
        let t = len + 0.04; // beyond the floor
        let x = o + d * t;
        let c = x + Vec3::new(c60, s60, 0.0) * 0.05;
        assert!(x.y < 0.0 && c.y > 0.0);
        let dist_sq = (c - x).length_squared();
        assert!(dist_sq < r * r);
        assert_eq!(cuts.weight_about(k, dist_sq, r * r, t, c), 0.0);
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
