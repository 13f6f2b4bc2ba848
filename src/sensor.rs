//! Measuring instruments: what `hashbeam measure` estimates instead of an image
//! (modelled on Mitsuba 3's `radiancemeter` and `irradiancemeter`).
//!
//! | kind | geometry | quantity | unit |
//! |---|---|---|---|
//! | [`SensorKind::Radiance`] | a point `position` and a unit `direction` | the radiance arriving at `position` from `direction` (travelling along `-direction`) | W / (m^2 sr) |
//! | [`SensorKind::Irradiance`] | a [`Patch`]: a disk (`center`, unit front `normal`, `radius`) or a parallelogram (`corner`, `edge_u`, `edge_v`, front along `edge_u x edge_v`) | the irradiance on the patch's front, averaged over the patch: `1/A int_A int_{n.w > 0} L(x, w) (n.w) dw dA` | W / m^2 |
//! | [`SensorKind::Fluence`] | a probe sphere: `center`, `radius` | the fluence averaged over the ball: `1/V int_V int_{S^2} L(x, w) dw dV` | W / m^2 |
//!
//! Sensors are not part of the geometry: they block no light and scatter none. Each
//! sits in one medium (`medium`, found by point location at its centre unless the scene
//! file names it); the patch and the probe are assumed to lie inside that medium. The
//! estimators that read them are in [`crate::integrator::measure`].
//!
//! ```
//! use hashbeam::math::{Vec2, Vec3};
//! use hashbeam::sensor::{Sensor, SensorKind};
//! let s = Sensor::new("probe", SensorKind::Fluence { center: Vec3::ZERO, radius: 0.5 }, None);
//! assert!((s.kind.measure() - 4.0 / 3.0 * std::f32::consts::PI * 0.125).abs() < 1e-6);
//! assert!(s.kind.sample_point(Vec2::new(0.3, 0.7), 0.2).length() <= 0.5);
//! ```

use crate::math::{Frame, Vec2, Vec3};
use crate::sampling::{concentric_disk, uniform_sphere};
use std::f32::consts::PI;

/// The surface patch of an irradiance meter.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Patch {
    /// A disk.
    Disk {
        /// Centre.
        center: Vec3,
        /// Unit front normal.
        normal: Vec3,
        /// Radius (scene units, `> 0`).
        radius: f32,
    },
    /// A parallelogram `corner + s edge_u + t edge_v`, `s, t` in `[0, 1]`, front normal
    /// along `edge_u x edge_v`.
    Quad {
        /// A corner.
        corner: Vec3,
        /// First edge.
        edge_u: Vec3,
        /// Second edge (not parallel to the first).
        edge_v: Vec3,
    },
}

impl Patch {
    /// The centre.
    pub fn center(&self) -> Vec3 {
        match *self {
            Patch::Disk { center, .. } => center,
            Patch::Quad {
                corner,
                edge_u,
                edge_v,
            } => corner + 0.5 * (edge_u + edge_v),
        }
    }

    /// The unit front normal.
    pub fn normal(&self) -> Vec3 {
        match *self {
            Patch::Disk { normal, .. } => normal,
            Patch::Quad { edge_u, edge_v, .. } => edge_u.cross(edge_v).normalize_or_zero(),
        }
    }

    /// The area.
    pub fn area(&self) -> f32 {
        match *self {
            Patch::Disk { radius, .. } => PI * radius * radius,
            Patch::Quad { edge_u, edge_v, .. } => edge_u.cross(edge_v).length(),
        }
    }

    /// The largest distance of a point of the patch from its centre.
    pub fn extent(&self) -> f32 {
        match *self {
            Patch::Disk { radius, .. } => radius,
            Patch::Quad { edge_u, edge_v, .. } => {
                0.5 * (edge_u + edge_v).length().max((edge_u - edge_v).length())
            }
        }
    }

    /// A uniform point of the patch.
    pub fn sample(&self, u: Vec2) -> Vec3 {
        match *self {
            Patch::Disk {
                center,
                normal,
                radius,
            } => {
                let d = concentric_disk(u) * radius;
                let f = Frame::from_normal(normal);
                center + f.s * d.x + f.t * d.y
            }
            Patch::Quad {
                corner,
                edge_u,
                edge_v,
            } => corner + edge_u * u.x + edge_v * u.y,
        }
    }

    /// Where `ray` (origin `o`, unit direction `d`) crosses the patch with `t` in
    /// `(0, t_max)`, from either side.
    pub fn crossing(&self, o: Vec3, d: Vec3, t_max: f32) -> Option<f32> {
        let n = self.normal();
        let cos = d.dot(n);
        if cos.is_nan() || cos == 0.0 {
            return None;
        }
        let t = (self.center() - o).dot(n) / cos;
        if !(t > 0.0 && t < t_max) {
            return None;
        }
        let x = o + d * t;
        let inside = match *self {
            Patch::Disk { center, radius, .. } => (x - center).length_squared() <= radius * radius,
            Patch::Quad {
                corner,
                edge_u,
                edge_v,
            } => {
                // coordinates of x - corner in the (edge_u, edge_v) basis of the plane
                let w = x - corner;
                let (uu, uv, vv) = (edge_u.dot(edge_u), edge_u.dot(edge_v), edge_v.dot(edge_v));
                let (wu, wv) = (w.dot(edge_u), w.dot(edge_v));
                let det = uu * vv - uv * uv;
                let s = (vv * wu - uv * wv) / det;
                let r = (uu * wv - uv * wu) / det;
                (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&r)
            }
        };
        inside.then_some(t)
    }
}

/// Where a sensor is and what it measures (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SensorKind {
    /// Radiance along one ray.
    Radiance {
        /// The point the radiance arrives at.
        position: Vec3,
        /// Unit direction the meter looks in.
        direction: Vec3,
    },
    /// Irradiance on a patch (front side).
    Irradiance {
        /// The patch.
        patch: Patch,
    },
    /// Fluence in a probe sphere.
    Fluence {
        /// Centre of the ball.
        center: Vec3,
        /// Radius (scene units, `> 0`).
        radius: f32,
    },
}

impl SensorKind {
    /// The name in scene files and results.
    pub fn name(&self) -> &'static str {
        match self {
            SensorKind::Radiance { .. } => "radiance",
            SensorKind::Irradiance { .. } => "irradiance",
            SensorKind::Fluence { .. } => "fluence",
        }
    }

    /// The sensor's reference point: the meter position or the centre.
    pub fn center(&self) -> Vec3 {
        match *self {
            SensorKind::Radiance { position, .. } => position,
            SensorKind::Irradiance { patch } => patch.center(),
            SensorKind::Fluence { center, .. } => center,
        }
    }

    /// Its extent around [`SensorKind::center`] (0 for a radiance meter).
    pub fn radius(&self) -> f32 {
        match *self {
            SensorKind::Radiance { .. } => 0.0,
            SensorKind::Irradiance { patch } => patch.extent(),
            SensorKind::Fluence { radius, .. } => radius,
        }
    }

    /// The patch's area or the probe's volume (1 for a radiance meter).
    pub fn measure(&self) -> f32 {
        match *self {
            SensorKind::Radiance { .. } => 1.0,
            SensorKind::Irradiance { patch } => patch.area(),
            SensorKind::Fluence { radius, .. } => 4.0 / 3.0 * PI * radius.powi(3),
        }
    }

    /// A uniform point of the patch (from `u`) or of the ball (from `u` and `w`; `w`
    /// gives the radius: `r = R w^(1/3)`); the position of a radiance meter.
    pub fn sample_point(&self, u: Vec2, w: f32) -> Vec3 {
        match *self {
            SensorKind::Radiance { position, .. } => position,
            SensorKind::Irradiance { patch } => patch.sample(u),
            SensorKind::Fluence { center, radius } => {
                center + uniform_sphere(u) * (radius * w.cbrt())
            }
        }
    }
}

/// A sensor of the scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Sensor {
    /// Name (from the scene file, else `sensors[i]`).
    pub name: String,
    /// Geometry and quantity.
    pub kind: SensorKind,
    /// The medium it sits in (index into the scene's media; `None`: vacuum).
    pub medium: Option<u32>,
}

impl Sensor {
    /// A sensor named `name`.
    pub fn new(name: impl Into<String>, kind: SensorKind, medium: Option<u32>) -> Self {
        Self {
            name: name.into(),
            kind,
            medium,
        }
    }
}
