//! Pinhole camera.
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
//! | `fov` | degrees | full vertical field of view, in `(0, 180)` |
//! | `resolution` | pixels | `width x height` |
//! | `medium` | - | index of the medium the camera sits in (`None`: vacuum) |

use crate::math::{Mat3, Mat4, Ray, Vec3};

/// A pinhole camera with its image resolution.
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
    /// Full vertical field of view (degrees).
    pub fov_y: f32,
    /// Medium the camera sits in (index into the scene's media), `None` for vacuum.
    pub medium: Option<u32>,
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
            medium: None,
            tan_half: (fov_y.to_radians() * 0.5).tan(),
        }
    }

    /// The same camera with another resolution (the vertical field of view is kept).
    pub fn with_resolution(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// Unit view direction (world space).
    pub fn forward(&self) -> Vec3 {
        -self.rotation.z_axis
    }

    /// The primary ray through raster position `(x, y)` (unit direction).
    #[inline]
    pub fn generate_ray(&self, x: f32, y: f32) -> Ray {
        let aspect = self.width as f32 / self.height as f32;
        let sx = (2.0 * x / self.width as f32 - 1.0) * self.tan_half * aspect;
        let sy = (1.0 - 2.0 * y / self.height as f32) * self.tan_half;
        let d = self.rotation * Vec3::new(sx, sy, -1.0);
        Ray::new(self.position, d.normalize())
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
}
