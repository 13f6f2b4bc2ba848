//! Cameras: pinhole (perspective) and orthographic.
//!
//! Camera space follows the OpenGL / Blender convention: the camera looks along `-z`,
//! `+y` is up and `+x` right. A camera is placed either by `look_at` (eye, target, up)
//! or by a 4x4 camera-to-world matrix (as exported by Blender: rotation and translation;
//! a scale is normalised away). Raster coordinates run from `(0, 0)` at the top-left
//! corner of the image to `(width, height)` at the bottom-right; pixel `(x, y)` covers
//! `[x, x + 1) x [y, y + 1)`.
//!
//! | parameter | unit | meaning |
//! |---|---|---|
//! | `fov` | degrees | perspective: full vertical field of view, in `(0, 180)` |
//! | `width` | scene units | orthographic: the view's extent across the image's horizontal side |
//! | `resolution` | pixels | `width x height` |
//! | `medium` | - | index of the medium the camera sits in (`None`: vacuum) |
//! | `filter` | pixels | the pixel reconstruction filter ([`PixelFilter`], default box) |
//!
//! # Projections
//!
//! * **Perspective** ([`Projection::Perspective`]): every ray starts at the camera
//!   position; raster `(x, y)` maps to the direction
//!   `R (sx tan(fov/2) aspect, sy tan(fov/2), -1)` with `sx = 2 x / W - 1`,
//!   `sy = 1 - 2 y / H` and `aspect = W / H`.
//! * **Orthographic** ([`Projection::Orthographic`]): every ray has the view direction
//!   `R (0, 0, -1)`; raster `(x, y)` maps to the origin
//!   `position + R (sx w / 2, sy w / (2 aspect), 0)`, `w` the view width: the image
//!   covers a `w x w / aspect` rectangle (scene units) centred on the position,
//!   perpendicular to the view direction, and a pixel a `w / W` square. Rays start on
//!   that plane (nothing behind it is seen).
//!
//! Importers: Mitsuba 3's `orthographic` sensor maps the film's horizontal extent to
//! `[-1, 1]` in camera space and then through `to_world`, whose scale sets the size, so
//! `width = 2 * (the to_world scale along the camera's x axis)` (Mitsuba looks along
//! `+z`: flip as for its perspective sensor). pbrt-v4's `orthographic` camera maps its
//! `screenwindow` (default `[-aspect, aspect] x [-1, 1]` for a landscape film,
//! `[-1, 1] x [-1/aspect, 1/aspect]` otherwise) through the camera transform, so
//! `width = (screenwindow x-max - x-min) * (the transform's scale along x)`.
//!
//! ```
//! use hashbeam::camera::Camera;
//! use hashbeam::math::Vec3;
//! let c = Camera::look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 40.0, 200, 100)
//!     .unwrap()
//!     .with_orthographic(4.0);
//! // the right edge of the image is 2 units right of the axis, the top edge 1 unit up
//! let r = c.generate_ray(200.0, 0.0);
//! assert!((r.o - Vec3::new(2.0, 1.0, 5.0)).length() < 1e-5);
//! assert!((r.d - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-6);
//! ```

use crate::math::{Mat3, Mat4, Ray, Vec2, Vec3};
use crate::sampling::Rng;

/// Most proposals [`PixelFilter::sample`] draws for a Gaussian before it takes the pixel
/// centre (each is accepted with probability above 0.99: the fallback never happens in
/// practice).
const MAX_GAUSSIAN_TRIES: u32 = 64;

/// The pixel reconstruction filter, applied by *filter importance sampling* (as pbrt-v4
/// does): each camera sample's position in the image is drawn from the filter's
/// distribution around the pixel centre and carries weight 1, so a pixel's expected
/// value is the filter-weighted average of the image around it, and the estimate of a
/// pixel depends only on its own samples (images do not depend on the thread count).
/// Filters are separable: `f(x, y) = f(x) f(y)` with the 1D profiles of
/// [`PixelFilter::profile`].
///
/// ```
/// use hashbeam::camera::PixelFilter;
/// use hashbeam::sampling::Rng;
/// let tent = PixelFilter::Tent { radius: 1.0 };
/// let mut rng = Rng::keyed(&[7]);
/// let u = rng.uniform2();
/// let p = tent.sample(u, &mut rng);
/// // within the filter's support around the pixel centre (0.5, 0.5)
/// assert!((p.x - 0.5).abs() < 1.0 && (p.y - 0.5).abs() < 1.0);
/// assert_eq!(tent.profile(0.5), 0.5);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PixelFilter {
    /// Uniform over `[-radius, radius]^2` around the pixel centre; radius 0.5 (the
    /// default) is the pixel itself.
    Box {
        /// Half width in pixels.
        radius: f32,
    },
    /// `max(0, 1 - |x| / radius)` per axis.
    Tent {
        /// Half width in pixels.
        radius: f32,
    },
    /// `max(0, exp(-x^2 / (2 stddev^2)) - exp(-radius^2 / (2 stddev^2)))` per axis: a
    /// Gaussian shifted down to reach 0 at `radius` (Mitsuba's and pbrt's form).
    Gaussian {
        /// Standard deviation in pixels.
        stddev: f32,
        /// Half width in pixels.
        radius: f32,
    },
}

impl Default for PixelFilter {
    fn default() -> Self {
        PixelFilter::Box { radius: 0.5 }
    }
}

impl PixelFilter {
    /// The 1D profile at offset `x` (pixels) from the centre, unnormalised (1 at the
    /// centre), 0 outside the radius.
    pub fn profile(&self, x: f32) -> f32 {
        match *self {
            PixelFilter::Box { radius } => (x.abs() <= radius) as u8 as f32,
            PixelFilter::Tent { radius } => (1.0 - x.abs() / radius).max(0.0),
            PixelFilter::Gaussian { stddev, radius } => {
                let g = |x: f32| (-x * x / (2.0 * stddev * stddev)).exp();
                if x.abs() >= radius {
                    0.0
                } else {
                    ((g(x) - g(radius)) / (1.0 - g(radius))).max(0.0)
                }
            }
        }
    }

    /// A sample position within a pixel's footprint, relative to the pixel's top-left
    /// corner (the centre is `(0.5, 0.5)`), drawn from the filter's distribution by
    /// warping the uniform point `u` in `[0, 1)^2` (the box and the tent: a stratified
    /// `u`, such as the camera's [`crate::sampling::pixel_point`], stays stratified in
    /// the pixel). The default box of radius 0.5 returns `u` unchanged. The Gaussian,
    /// sampled by rejection, ignores `u` and draws from `rng`.
    pub fn sample(&self, u: Vec2, rng: &mut Rng) -> Vec2 {
        match *self {
            PixelFilter::Box { radius } => Vec2::splat(0.5 - radius) + (2.0 * radius) * u,
            PixelFilter::Tent { radius } => {
                Vec2::new(tent_inverse(u.x, radius), tent_inverse(u.y, radius)) + 0.5
            }
            PixelFilter::Gaussian { stddev, radius } => {
                let x = gaussian_sample(rng, stddev, radius);
                Vec2::new(x, gaussian_sample(rng, stddev, radius)) + 0.5
            }
        }
    }
}

/// The inverse CDF of the tent `1 - |x| / r` on `[-r, r]` at `u` in `[0, 1)`.
fn tent_inverse(u: f32, r: f32) -> f32 {
    if u < 0.5 {
        r * ((2.0 * u).sqrt() - 1.0)
    } else {
        r * (1.0 - (2.0 - 2.0 * u).sqrt())
    }
}

/// One draw from the shifted, truncated Gaussian of [`PixelFilter::Gaussian`]: a
/// Box-Muller normal proposal, kept inside the radius and thinned by
/// `(g(x) - g(r)) / g(x)` (exact rejection sampling of the shifted profile).
fn gaussian_sample(rng: &mut Rng, stddev: f32, radius: f32) -> f32 {
    let g = |x: f32| (-x * x / (2.0 * stddev * stddev)).exp();
    let floor = g(radius);
    for _ in 0..MAX_GAUSSIAN_TRIES {
        let (u1, u2, u3) = (rng.uniform(), rng.uniform(), rng.uniform());
        let x = stddev * (-2.0 * (1.0 - u1).ln()).sqrt() * (std::f32::consts::TAU * u2).cos();
        if x.abs() < radius && u3 * g(x) < g(x) - floor {
            return x;
        }
    }
    0.0
}

/// How raster positions map to rays (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Projection {
    /// A pinhole: rays from the position, the vertical field of view in `Camera::fov_y`.
    Perspective,
    /// Parallel rays along the view direction from a plane through the position; the
    /// view's horizontal extent in scene units.
    Orthographic {
        /// View width (scene units) across the image's horizontal side.
        width: f32,
    },
}

/// A camera (perspective or orthographic) with its image resolution.
#[derive(Clone, Debug)]
pub struct Camera {
    /// Camera position (world space).
    pub position: Vec3,
    /// Camera-to-world rotation (orthonormal columns: right, up, backward).
    pub rotation: Mat3,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Full vertical field of view (degrees) of a perspective camera.
    pub fov_y: f32,
    /// The projection.
    pub projection: Projection,
    /// Medium the camera sits in (index into the scene's media), `None` for vacuum.
    pub medium: Option<u32>,
    /// The pixel reconstruction filter (default: the box of the pixel).
    pub filter: PixelFilter,
    tan_half: f32,
}

impl Camera {
    /// A camera at `eye` looking at `target`, with `up` roughly up. Returns `None` when
    /// `eye == target` or `up` is parallel to the view direction.
    pub fn look_at(
        eye: Vec3,
        target: Vec3,
        up: Vec3,
        fov_y: f32,
        width: u32,
        height: u32,
    ) -> Option<Self> {
        let back = (eye - target).normalize_or_zero();
        let right = up.cross(back).normalize_or_zero();
        if back == Vec3::ZERO || right == Vec3::ZERO {
            return None;
        }
        let true_up = back.cross(right);
        Some(Self::new(
            eye,
            Mat3::from_cols(right, true_up, back),
            fov_y,
            width,
            height,
        ))
    }

    /// A camera from a camera-to-world matrix (its columns' lengths are normalised; it
    /// must have no shear). Returns `None` when the rotation part is singular.
    pub fn from_matrix(m: &Mat4, fov_y: f32, width: u32, height: u32) -> Option<Self> {
        let (scale, rot, t) = m.to_scale_rotation_translation();
        if !scale.is_finite() || scale.min_element().abs() < 1e-12 || !rot.is_finite() {
            return None;
        }
        Some(Self::new(t, Mat3::from_quat(rot), fov_y, width, height))
    }

    fn new(position: Vec3, rotation: Mat3, fov_y: f32, width: u32, height: u32) -> Self {
        Self {
            position,
            rotation,
            width,
            height,
            fov_y,
            projection: Projection::Perspective,
            medium: None,
            filter: PixelFilter::default(),
            tan_half: (fov_y.to_radians() * 0.5).tan(),
        }
    }

    /// The same camera with another resolution (the vertical field of view is kept).
    pub fn with_resolution(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// The same camera with another pixel filter.
    pub fn with_filter(mut self, filter: PixelFilter) -> Self {
        self.filter = filter;
        self
    }

    /// The same camera with an orthographic projection of view width `width` (scene
    /// units, across the image's horizontal side; see the module docs).
    pub fn with_orthographic(mut self, width: f32) -> Self {
        self.projection = Projection::Orthographic { width };
        self
    }

    /// The corners of the plane the rays start on (all four at the position for a
    /// perspective camera), for the bounds of the scene.
    pub fn origin_corners(&self) -> [Vec3; 4] {
        [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)].map(|(x, y)| {
            self.generate_ray(x * self.width as f32, y * self.height as f32)
                .o
        })
    }

    /// Unit view direction (world space).
    pub fn forward(&self) -> Vec3 {
        -self.rotation.z_axis
    }

    /// The primary ray through raster position `(x, y)` (unit direction).
    #[inline]
    pub fn generate_ray(&self, x: f32, y: f32) -> Ray {
        let aspect = self.width as f32 / self.height as f32;
        let sx = 2.0 * x / self.width as f32 - 1.0;
        let sy = 1.0 - 2.0 * y / self.height as f32;
        match self.projection {
            Projection::Perspective => {
                let d = self.rotation
                    * Vec3::new(sx * self.tan_half * aspect, sy * self.tan_half, -1.0);
                Ray::new(self.position, d.normalize())
            }
            Projection::Orthographic { width } => {
                let half = 0.5 * width;
                let o =
                    self.position + self.rotation * Vec3::new(sx * half, sy * half / aspect, 0.0);
                Ray::new(o, self.forward())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centre_ray_looks_at_target_and_corners_span_fov() {
        let c = Camera::look_at(
            Vec3::new(0.0, 1.0, 5.0),
            Vec3::new(0.0, 1.0, 0.0),
            Vec3::Y,
            60.0,
            200,
            100,
        )
        .unwrap();
        let r = c.generate_ray(100.0, 50.0);
        assert!((r.d - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-6);
        // top edge centre is fov / 2 above the axis
        let top = c.generate_ray(100.0, 0.0);
        assert!((top.d.dot(-Vec3::Z).acos().to_degrees() - 30.0).abs() < 1e-3);
        assert!(top.d.y > 0.0);
        // right edge is further right (x grows to the right)
        assert!(c.generate_ray(200.0, 50.0).d.x > 0.0);
        let m = Mat4::from_cols(
            c.rotation.x_axis.extend(0.0),
            c.rotation.y_axis.extend(0.0),
            c.rotation.z_axis.extend(0.0),
            c.position.extend(1.0),
        );
        let c2 = Camera::from_matrix(&m, 60.0, 200, 100).unwrap();
        assert!((c2.generate_ray(13.0, 77.0).d - c.generate_ray(13.0, 77.0).d).length() < 1e-5);
        assert!(Camera::look_at(Vec3::ZERO, Vec3::Y, Vec3::Y, 60.0, 1, 1).is_none());
    }

    /// Orthographic rays are parallel to the view direction and their origins span
    /// `width x width / aspect` around the position, right and up as in camera space.
    #[test]
    fn orthographic_rays_are_parallel_and_span_the_width() {
        let c = Camera::look_at(
            Vec3::new(1.0, 2.0, 3.0),
            Vec3::new(1.0, 2.0, 0.0),
            Vec3::Y,
            60.0,
            300,
            100,
        )
        .unwrap()
        .with_orthographic(6.0);
        for (x, y) in [(0.0, 0.0), (150.0, 50.0), (300.0, 100.0), (17.0, 83.0)] {
            let r = c.generate_ray(x, y);
            assert!((r.d - Vec3::new(0.0, 0.0, -1.0)).length() < 1e-6);
            let want = Vec3::new(
                1.0 + (x / 300.0 * 2.0 - 1.0) * 3.0,
                2.0 + (1.0 - y / 100.0 * 2.0),
                3.0,
            );
            assert!((r.o - want).length() < 1e-5, "{:?} vs {want:?}", r.o);
        }
        let k = c.origin_corners();
        assert!((k[0] - Vec3::new(-2.0, 3.0, 3.0)).length() < 1e-5);
        assert!((k[3] - Vec3::new(4.0, 1.0, 3.0)).length() < 1e-5);
    }
}
