//! Deterministic sphere sets for tests and benchmarks, generated from a seed and a size.
//!
//! Every set lies in (roughly) the unit cube and is the same for any thread count: sphere
//! `i` draws its numbers from `Rng::keyed(&[seed, stream::DATASET, set, i])`.
//!
//! | name | what it imitates | radii |
//! |---|---|---|
//! | `uniform` | a homogeneous fog's photons | near-constant, about 16 neighbours per ball |
//! | `clustered` | 3 Gaussian clusters + 20 % uniform background | k-NN, in `[1e-6, 0.5]` |
//! | `beam` | photons in a thin cone (a spot light in fog) | k-NN, in `[1e-6, 0.05]` |
//! | `plane` | a caustic on `z = 0.5`, coordinates on a 2^-12 lattice (repeats) | k-NN, in `[1e-4, 0.05]` |
//! | `filament` | photons along a helix (a light guide's core) | k-NN, in `[1e-6, 0.5]` |
//!
//! "k-NN" radii come from local density: the distance to the 16th nearest centre, the
//! centre itself included ([`crate::index::density_radii`], the paper's build step 3),
//! clamped to the range shown (the plane's lower bound keeps repeated lattice points from
//! getting zero radii). Computing them is a parallel kiddo k-NN pass over the set (queries
//! in Morton order): about 3 s of CPU time for 1e6 spheres and 27 s for 1e7 on the
//! 2-core development machine, against about 0.1 s per million for the centres. The
//! closed-form radii of the densities the centres are drawn from agree with the k-NN radii
//! within about 15 % (10th to 90th percentile of the ratio on `clustered`: 0.86 to 1.08)
//! and remain as the fallback.

use crate::index::{DensityRadius, Sphere, density_radii};
use crate::math::Vec3;
use crate::sampling::{Rng, stream};
use rayon::prelude::*;
use std::f32::consts::PI;
use std::fmt;
use std::str::FromStr;

/// Neighbours per ball targeted by the generated radii.
pub const NEIGHBOURS: f32 = 16.0;

/// The built-in datasets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dataset {
    /// Uniform in the unit cube, near-constant radii.
    Uniform,
    /// Three Gaussian clusters and a 20 % uniform background.
    Clustered,
    /// A thin cone of photons, denser near its apex.
    Beam,
    /// A caustic on a plane with repeated coordinates.
    Plane,
    /// A helical filament.
    Filament,
}

impl Dataset {
    /// The datasets of the benchmark tables.
    pub const BENCH: [Dataset; 4] = [
        Dataset::Uniform,
        Dataset::Clustered,
        Dataset::Beam,
        Dataset::Plane,
    ];
    /// Every dataset.
    pub const ALL: [Dataset; 5] = [
        Dataset::Uniform,
        Dataset::Clustered,
        Dataset::Beam,
        Dataset::Plane,
        Dataset::Filament,
    ];

    /// Name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Dataset::Uniform => "uniform",
            Dataset::Clustered => "clustered",
            Dataset::Beam => "beam",
            Dataset::Plane => "plane",
            Dataset::Filament => "filament",
        }
    }

    /// Range of the k-NN radii, or `None` for the closed-form radii (`uniform`).
    pub fn knn_radius_range(self) -> Option<(f32, f32)> {
        match self {
            Dataset::Uniform => None,
            Dataset::Clustered | Dataset::Filament => Some((1e-6, 0.5)),
            Dataset::Beam => Some((1e-6, 0.05)),
            Dataset::Plane => Some((1e-4, 0.05)),
        }
    }

    /// Generates `n` spheres.
    pub fn generate(self, n: usize, seed: u64) -> Vec<Sphere> {
        let set = self as u64;
        let gen_one = |i: usize| -> Sphere {
            let mut r = Rng::keyed(&[seed, stream::DATASET, set, i as u64]);
            match self {
                Dataset::Uniform => uniform(&mut r, n),
                Dataset::Clustered => clustered(&mut r, n),
                Dataset::Beam => beam(&mut r, n),
                Dataset::Plane => plane(&mut r, n),
                Dataset::Filament => filament(&mut r, n),
            }
        };
        let mut spheres: Vec<Sphere> = (0..n).into_par_iter().map(gen_one).collect();
        if let Some((r_min, r_max)) = self.knn_radius_range() {
            let opt = DensityRadius {
                k: NEIGHBOURS as usize,
                r_min,
                r_max,
            };
            let centers: Vec<Vec3> = spheres.iter().map(|s| s.center).collect();
            // the centres are finite by construction; on an error the closed-form radii stay
            if let Ok(radii) = density_radii(&centers, &opt) {
                for (s, r) in spheres.iter_mut().zip(radii) {
                    s.radius = r;
                }
            }
        }
        spheres
    }
}

impl fmt::Display for Dataset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Dataset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Self::ALL.into_iter().find(|d| d.name() == s).ok_or_else(|| {
            format!("unknown dataset `{s}`: expected one of uniform, clustered, beam, plane, filament")
        })
    }
}

/// Radius of a ball holding `NEIGHBOURS` points at number density `rho` (points per unit
/// volume).
fn radius_3d(rho: f32) -> f32 {
    (NEIGHBOURS / (4.0 / 3.0 * PI * rho.max(1e-12))).cbrt()
}

fn uniform(r: &mut Rng, n: usize) -> Sphere {
    let c = Vec3::new(r.uniform(), r.uniform(), r.uniform());
    let radius = radius_3d(n as f32) * (0.95 + 0.1 * r.uniform());
    Sphere::new(c, radius)
}

const CLUSTERS: [(Vec3, f32, f32); 3] = [
    (Vec3::new(0.3, 0.3, 0.4), 0.02, 0.4),
    (Vec3::new(0.7, 0.6, 0.5), 0.06, 0.25),
    (Vec3::new(0.45, 0.75, 0.7), 0.12, 0.15),
];
const BACKGROUND: f32 = 0.2;

fn gauss3(r: &mut Rng) -> Vec3 {
    Vec3::new(r.normal(), r.normal(), r.normal())
}

/// Number density of the clustered set at `x` (for its analytic radii).
fn clustered_density(x: Vec3, n: usize) -> f32 {
    let mut rho = BACKGROUND;
    for (c, s, w) in CLUSTERS {
        let d2 = (x - c).length_squared();
        rho += w * (-d2 / (2.0 * s * s)).exp() / ((2.0 * PI).powf(1.5) * s * s * s);
    }
    rho * n as f32
}

fn clustered(r: &mut Rng, n: usize) -> Sphere {
    let u = r.uniform();
    let c = if u < BACKGROUND {
        Vec3::new(r.uniform(), r.uniform(), r.uniform())
    } else {
        let mut acc = BACKGROUND;
        let mut pick = CLUSTERS[2];
        for cl in CLUSTERS {
            acc += cl.2;
            if u < acc {
                pick = cl;
                break;
            }
        }
        pick.0 + gauss3(r) * pick.1
    };
    Sphere::new(c, radius_3d(clustered_density(c, n)))
}

/// Cone apex, axis (unit) and half-angle tangent of the beam set.
const BEAM_APEX: Vec3 = Vec3::new(0.5, 0.5, 1.0);
const BEAM_TAN: f32 = 0.08;
/// Attenuation along the beam (per unit length) of the photon density.
const BEAM_SIGMA: f32 = 1.5;

fn beam(r: &mut Rng, n: usize) -> Sphere {
    // distance along the axis: exponential, truncated to [0, 1]
    let trunc = 1.0 - (-BEAM_SIGMA).exp();
    let h = -(1.0 - r.uniform() * trunc).ln() / BEAM_SIGMA;
    let radius_at = BEAM_TAN * h.max(1e-3);
    let disk = crate::sampling::concentric_disk(r.uniform2()) * radius_at;
    let c = BEAM_APEX + Vec3::new(disk.x, disk.y, -h);
    // density: pdf(h) / (pi rho(h)^2)
    let pdf_h = BEAM_SIGMA * (-BEAM_SIGMA * h).exp() / trunc;
    let rho = n as f32 * pdf_h / (PI * radius_at * radius_at);
    Sphere::new(c, radius_3d(rho).min(0.05))
}

fn plane(r: &mut Rng, n: usize) -> Sphere {
    // a focused spot (60 %) inside a ring (40 %), like a glass sphere's caustic
    let q = 1.0 / 4096.0;
    let (p, rho2) = if r.uniform() < 0.6 {
        let s = 0.03;
        let x = r.normal() * s;
        let y = r.normal() * s;
        let g = (-(x * x + y * y) / (2.0 * s * s)).exp() / (2.0 * PI * s * s);
        ((x, y), 0.6 * g)
    } else {
        let a = 2.0 * PI * r.uniform();
        let rad = 0.3 + 0.02 * r.normal();
        (
            (rad * a.cos(), rad * a.sin()),
            0.4 / (2.0 * PI * 0.3 * 0.05),
        )
    };
    let x = ((0.5 + p.0) / q).round() * q;
    let y = ((0.5 + p.1) / q).round() * q;
    let rho2 = rho2 * n as f32;
    let radius = (NEIGHBOURS / (PI * rho2.max(1e-12))).sqrt().min(0.05);
    Sphere::new(Vec3::new(x, y, 0.5), radius)
}

fn filament(r: &mut Rng, n: usize) -> Sphere {
    let s = r.uniform();
    let a = 6.0 * PI * s;
    let axis = Vec3::new(0.5 + 0.3 * a.cos(), 0.5 + 0.3 * a.sin(), 0.1 + 0.8 * s);
    let jitter = 0.004;
    let c = axis + gauss3(r) * jitter;
    // length of the helix ~ sqrt((6 pi 0.3)^2 + 0.8^2) ~ 5.7; tube area pi jitter^2 * 2
    let rho = n as f32 / (5.7 * PI * 2.0 * jitter * jitter);
    Sphere::new(c, radius_3d(rho))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_finite() {
        for d in Dataset::ALL {
            let a = d.generate(2000, 1);
            let b = d.generate(2000, 1);
            assert_eq!(a, b);
            assert!(
                a.iter()
                    .all(|s| s.center.is_finite() && s.radius > 0.0 && s.radius.is_finite())
            );
            assert_ne!(a, d.generate(2000, 2));
        }
    }

    /// The k-NN radii hold 16 centres (itself included): checked against a brute-force
    /// count on a subset, and the clamps hold.
    #[test]
    fn knn_radii_hold_sixteen_neighbours() {
        for d in Dataset::ALL {
            let s = d.generate(3000, 4);
            let Some((lo, hi)) = d.knn_radius_range() else {
                continue;
            };
            for (i, si) in s.iter().enumerate().step_by(37) {
                assert!(si.radius >= lo && si.radius <= hi, "{d} {i}: {}", si.radius);
                let r2 = si.radius * si.radius * (1.0 + 1e-5);
                let inside = s
                    .iter()
                    .filter(|q| (q.center - si.center).length_squared() <= r2)
                    .count();
                let clamped = si.radius == lo || si.radius == hi;
                assert!(clamped || inside >= 16, "{d} {i}: {inside} inside");
                let strictly = s
                    .iter()
                    .filter(|q| {
                        (q.center - si.center).length_squared()
                            < si.radius * si.radius * (1.0 - 1e-5)
                    })
                    .count();
                assert!(
                    clamped || strictly < 16,
                    "{d} {i}: {strictly} strictly inside"
                );
            }
        }
    }

    #[test]
    fn plane_has_repeated_coordinates() {
        let s = Dataset::Plane.generate(20_000, 3);
        let mut keys: Vec<(u32, u32)> = s
            .iter()
            .map(|s| (s.center.x.to_bits(), s.center.y.to_bits()))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        assert!(keys.len() < s.len());
        assert!(s.iter().all(|s| s.center.z == 0.5));
    }
}
