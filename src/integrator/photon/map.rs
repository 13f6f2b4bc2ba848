//! Photon maps: the photons of one pass grouped by where they are used, each group with
//! per-photon radii and an index over its spheres.
//!
//! # Grouping
//!
//! A map holds the photons of one [`MapKey`]: the volume photons of one medium, or the
//! caustic or global surface photons of one shape (PAPER.md section 5: "maps are grouped
//! by scene object parts"). Inside a map photons are sorted by the Morton code of their
//! position (ties by tracing order), so that the photons one query reports lie close
//! in memory. A camera segment in medium `m` queries only the volume map
//! of `m`, a diffuse hit on shape `s` only the maps of `s`; photons of one medium never
//! blur into another across a boundary, nor photons of one shape onto a neighbour.
//! Tracing order (photon index, then event order) breaks ties, so maps are
//! deterministic.
//!
//! # Radii
//!
//! Radius of photon `p` in pass `i` (1-based): `r = s_i * rho_p`, with `rho_p` its
//! density radius (the distance to its `k`-th nearest neighbour in its map, itself
//! included, at most `r_max`; `r_max` for every photon of a map with fewer than `k`; or
//! a fixed radius) and the progressive factor
//! `s_i^2 = prod_{j=1}^{i-1} (j + alpha) / (j + 1)` (Knaus & Zwicker 2011; see
//! [`crate::integrator::kernel::progressive_scale_sq`]).
//!
//! # Memory
//!
//! Per photon: position, direction, power, radius squared (44 bytes), plus the normal
//! for surface photons (12 bytes), plus the index (see its `IndexStats::bytes`).

use super::RadiusMode;
use crate::error::{Error, Result};
use crate::geometry::Face;
use crate::index::{
    BuildOptions, DensityRadius, Index, IndexKind, Sphere, SphereIndex, density_radii_until,
};
use crate::integrator::boundary::FaceCuts;
use crate::integrator::groups::morton_order_until;
use crate::integrator::kernel::Kernel;
use crate::math::Vec3;
use crate::par::{collect_until, map_until};
use crate::ply::{SphereSet, write_ply};
use crate::spectrum::Rgb;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// What a map holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MapKind {
    /// Photons at real scattering events in a medium.
    Volume,
    /// Photons at diffuse surfaces after only specular bounces since the light
    /// (light paths `L S+ D`).
    Caustic,
    /// Other photons at diffuse surfaces (and, with final gathering, direct ones).
    Global,
}

impl MapKind {
    /// All kinds.
    pub const ALL: [MapKind; 3] = [MapKind::Volume, MapKind::Caustic, MapKind::Global];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            MapKind::Volume => "volume",
            MapKind::Caustic => "caustic",
            MapKind::Global => "global",
        }
    }
}

/// Which map a photon goes to: a kind and its owner (a medium index for volume maps, a
/// shape index for surface maps).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MapKey {
    /// Kind.
    pub kind: MapKind,
    /// Medium (volume) or shape (surface) index.
    pub owner: u32,
}

/// A stored photon, as photon tracing produces it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Photon {
    /// Position.
    pub p: Vec3,
    /// Unit direction of travel when it arrived.
    pub dir: Vec3,
    /// Power (W per channel); see the module docs of `photon` for what it includes.
    pub power: Rgb,
    /// Geometric normal of the surface (surface photons; zero for volume photons).
    pub normal: Vec3,
    /// The map it belongs to.
    pub key: MapKey,
}

/// One photon map: columns of photon data, radii and the index over their spheres.
pub struct PhotonMap {
    /// What it holds.
    pub key: MapKey,
    /// Positions.
    pub position: Vec<Vec3>,
    /// Directions of travel.
    pub dir: Vec<Vec3>,
    /// Powers.
    pub power: Vec<Rgb>,
    /// Surface normals (empty for volume maps).
    pub normal: Vec<Vec3>,
    /// Kernel radius squared per photon.
    pub radius_sq: Vec<f32>,
    /// The largest kernel radius (0 for an empty map): how far from a query a photon
    /// can count.
    pub radius_max: f32,
    /// The index over the spheres `(position, sqrt(radius_sq))`.
    pub index: Index,
    /// Time of the density radii and the index build.
    pub build_time: Duration,
    /// Time of the density radii alone.
    pub radii_time: Duration,
}

/// Facts about a map, for `--stats`.
#[derive(Clone, Debug)]
pub struct MapStats {
    /// Its key.
    pub key: MapKey,
    /// Its name (`volume:haze`, `caustic:floor`).
    pub name: String,
    /// Photons stored.
    pub photons: usize,
    /// Smallest radius.
    pub r_min: f32,
    /// Largest radius.
    pub r_max: f32,
    /// Mean radius.
    pub r_mean: f32,
    /// Bytes of the index.
    pub index_bytes: usize,
    /// Bytes of the photon columns.
    pub photon_bytes: usize,
    /// Density radii plus index build time.
    pub build_time: Duration,
    /// Density radii time.
    pub radii_time: Duration,
}

impl PhotonMap {
    /// Number of photons.
    pub fn len(&self) -> usize {
        self.position.len()
    }

    /// True when it holds no photon.
    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    /// Statistics, with `name` for the owner.
    pub fn stats(&self, name: String) -> MapStats {
        let (mut lo, mut hi, mut sum) = (f32::INFINITY, 0.0f32, 0.0f64);
        for &r2 in &self.radius_sq {
            let r = r2.sqrt();
            lo = lo.min(r);
            hi = hi.max(r);
            sum += r as f64;
        }
        let n = self.len();
        MapStats {
            key: self.key,
            name,
            photons: n,
            r_min: if n > 0 { lo } else { 0.0 },
            r_max: hi,
            r_mean: if n > 0 { (sum / n as f64) as f32 } else { 0.0 },
            index_bytes: self.index.stats().bytes,
            photon_bytes: n * (12 + 12 + 12 + 4) + self.normal.len() * 12,
            build_time: self.build_time,
            radii_time: self.radii_time,
        }
    }

    /// The map a cancelled build returns: empty, without the index build (the caller
    /// drops the pass).
    fn cancelled(
        key: MapKey,
        kind: IndexKind,
        plain: &BuildOptions,
        t0: Instant,
        radii_time: Duration,
    ) -> Result<PhotonMap> {
        Ok(PhotonMap {
            key,
            position: Vec::new(),
            dir: Vec::new(),
            power: Vec::new(),
            normal: Vec::new(),
            radius_sq: Vec::new(),
            radius_max: 0.0,
            index: Index::build(kind, &[], plain).map_err(Error::from)?,
            build_time: t0.elapsed(),
            radii_time,
        })
    }

    /// Builds a map over `photons` (all of key `key`): radii from `radius` times the
    /// progressive factor `scale_sq`, then the index `kind`. Once `stop` is set the k-NN
    /// radius step ends early and the map is not usable (the caller drops the pass).
    ///
    /// # Errors
    /// [`Error::Index`] when the index rejects the data (non-finite photons: a bug).
    ///
    /// `faces`: the planar faces of a surface map's shape whose edges are known (empty:
    /// none, or no boundary correction); a density radius `r` of a photon within `r` of
    /// its face's edge becomes `r sqrt(A)` with `A` the area fraction of its disk inside
    /// the face (its `k` neighbours fill only that part:
    /// [`crate::integrator::boundary::FaceCuts::mass`]), so that radii do not grow
    /// towards edges; a radius held at `r_max` is not a neighbour radius and stays.
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        key: MapKey,
        photons: &[Photon],
        radius: RadiusMode,
        scale_sq: f64,
        kind: IndexKind,
        opts: &BuildOptions,
        faces: &[Face],
        stop: &AtomicBool,
    ) -> Result<PhotonMap> {
        let t0 = Instant::now();
        let plain = BuildOptions {
            density_radius: None,
            ..opts.clone()
        };
        if stop.load(Ordering::Relaxed) {
            // cancelled before this map began (another map's build saw the flag)
            return Self::cancelled(key, kind, &plain, t0, Duration::ZERO);
        }
        // The arrays of millions of photons are written in steps that read the flag
        // ([`crate::par`]): a parallel step may wait for other maps' work its threads
        // picked up meanwhile, and its page faults bound it, not its arithmetic (on a
        // 2.26 million photon volume map the steps took 0.9 to 2.6 s, more on a machine
        // whose memory a compile had just freed, and a stop during one waited for it).
        let cancelled = || Self::cancelled(key, kind, &plain, t0, Duration::ZERO);
        // Morton order of the positions (ties by tracing order: deterministic), so that
        // photons near in space are near in memory for the kernel sums
        let Some(order) = morton_order_until(photons.len(), |i| photons[i].p, stop) else {
            return cancelled();
        };
        let Some(photons) = map_until(&order, stop, |&i| photons[i as usize]) else {
            return cancelled();
        };
        drop(order);
        let columns = (
            map_until(&photons, stop, |p| p.p),
            map_until(&photons, stop, |p| p.dir),
            map_until(&photons, stop, |p| p.power),
            if key.kind == MapKind::Volume {
                Some(Vec::new())
            } else {
                map_until(&photons, stop, |p| p.normal)
            },
        );
        let (Some(position), Some(dir), Some(power), Some(normal)) = columns else {
            return cancelled();
        };
        drop(photons);
        let mut radii = match radius {
            RadiusMode::Fixed(r) => vec![r; position.len()],
            // a map of fewer than k photons has no k-th neighbour: r_max for all
            RadiusMode::Density { k, r_max } if position.len() < k => {
                vec![r_max; position.len()]
            }
            RadiusMode::Density { k, r_max } => density_radii_until(
                &position,
                &DensityRadius {
                    k,
                    r_min: 0.0,
                    r_max,
                },
                stop,
            )
            .map_err(Error::from)?,
        };
        if let RadiusMode::Density { r_max, .. } = radius
            && !faces.is_empty()
            && !stop.load(Ordering::Relaxed)
        {
            for ((r, &p), &n) in radii.iter_mut().zip(&position).zip(&normal) {
                // a radius held at r_max is no k-NN radius: it stays (so do its
                // neighbours', the same r_max)
                if *r >= r_max {
                    continue;
                }
                if let Some(f) = faces.iter().find(|f| f.holds(p, n)) {
                    *r *= FaceCuts::new(f, p).mass(Kernel::Constant, *r * *r).sqrt();
                }
            }
        }
        let radii_time = t0.elapsed();
        if stop.load(Ordering::Relaxed) {
            return Self::cancelled(key, kind, &plain, t0, radii_time);
        }
        let scale = scale_sq.sqrt() as f32;
        let spheres = collect_until(position.len(), stop, |i| {
            Sphere::new(position[i], radii[i] * scale)
        });
        let Some(spheres) = spheres else {
            return Self::cancelled(key, kind, &plain, t0, radii_time);
        };
        let Some(radius_sq) = map_until(&spheres, stop, |s| s.radius * s.radius) else {
            return Self::cancelled(key, kind, &plain, t0, radii_time);
        };
        let radius_max = spheres.iter().map(|s| s.radius).fold(0.0f32, f32::max);
        let index = Index::build(kind, &spheres, &plain).map_err(Error::from)?;
        Ok(PhotonMap {
            key,
            position,
            dir,
            power,
            normal,
            radius_sq,
            radius_max,
            index,
            build_time: t0.elapsed(),
            radii_time,
        })
    }

    /// Writes the map as PLY spheres (see [`write_ply_maps`]).
    ///
    /// # Errors
    /// As [`write_ply_maps`].
    pub fn write_ply(&self, path: &Path) -> Result<()> {
        write_ply_maps(path, &[self])
    }
}

/// Writes the photons of several maps into one PLY file with [`crate::ply::write_ply`]
/// (binary little endian: centre `x y z`, `radius`, power `r g b`, direction of travel
/// `dx dy dz`), the format `hashbeam bench --spheres` reads.
///
/// # Errors
/// [`Error::Io`] naming `path`.
pub fn write_ply_maps(path: &Path, maps: &[&PhotonMap]) -> Result<()> {
    let n: usize = maps.iter().map(|m| m.len()).sum();
    let mut set = SphereSet {
        spheres: Vec::with_capacity(n),
        power: Some(Vec::with_capacity(n)),
        direction: Some(Vec::with_capacity(n)),
    };
    for m in maps {
        for i in 0..m.len() {
            set.spheres
                .push(Sphere::new(m.position[i], m.radius_sq[i].sqrt()));
        }
        if let (Some(p), Some(d)) = (&mut set.power, &mut set.direction) {
            p.extend_from_slice(&m.power);
            d.extend_from_slice(&m.dir);
        }
    }
    write_ply(path, &set)
}
