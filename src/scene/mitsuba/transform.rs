//! `<transform>` elements and numeric attributes: `translate`, `rotate`, `scale`,
//! `matrix` and `lookat` composed in Mitsuba's order (each later element is applied after
//! the earlier ones: `M = T_last * ... * T_first`).

use super::parse::Node;
use crate::error::Result;
use crate::math::{Mat3, Mat4, Vec3};

/// Numbers separated by commas and / or white space.
pub(crate) fn numbers(n: &Node, attr: &str, v: &str) -> Result<Vec<f32>> {
    v.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| {
            t.parse::<f32>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    n.error(format!(
                        "attribute `{attr}`: expected finite numbers, found `{t}`"
                    ))
                })
        })
        .collect()
}

/// A 3-vector from attribute `attr` ("x, y, z"), or `None` when absent.
pub(crate) fn vec3_attr(n: &Node, attr: &str) -> Result<Option<Vec3>> {
    let Some(v) = n.attr(attr) else {
        return Ok(None);
    };
    let xs = numbers(n, attr, v)?;
    match xs.len() {
        3 => Ok(Some(Vec3::new(xs[0], xs[1], xs[2]))),
        1 => Ok(Some(Vec3::splat(xs[0]))),
        k => Err(n.error(format!("attribute `{attr}`: expected 3 numbers, found {k}"))),
    }
}

/// One number from attribute `attr`, or `None` when absent.
pub(crate) fn f32_attr(n: &Node, attr: &str) -> Result<Option<f32>> {
    let Some(v) = n.attr(attr) else {
        return Ok(None);
    };
    let xs = numbers(n, attr, v)?;
    match xs[..] {
        [x] => Ok(Some(x)),
        _ => Err(n.error(format!(
            "attribute `{attr}`: expected one number, found `{v}`"
        ))),
    }
}

/// A vector given as `value="x, y, z"` or as `x`, `y`, `z` attributes (missing ones
/// `default`).
pub(crate) fn xyz(n: &Node, default: f32) -> Result<Vec3> {
    if let Some(v) = vec3_attr(n, "value")? {
        if ["x", "y", "z"].iter().any(|k| n.attr(k).is_some()) {
            return Err(n.error("expected either `value` or `x` / `y` / `z`, found both"));
        }
        return Ok(v);
    }
    Ok(Vec3::new(
        f32_attr(n, "x")?.unwrap_or(default),
        f32_attr(n, "y")?.unwrap_or(default),
        f32_attr(n, "z")?.unwrap_or(default),
    ))
}

/// The matrix of a `<transform>` element.
pub(crate) fn transform(t: &Node) -> Result<Mat4> {
    let mut m = Mat4::IDENTITY;
    for c in &t.children {
        let step = match c.tag.as_str() {
            "translate" => Mat4::from_translation(xyz(c, 0.0)?),
            "scale" => {
                let s = xyz(c, 1.0)?;
                if s.cmpeq(Vec3::ZERO).any() {
                    return Err(c.error(format!("expected non-zero scale factors, found {s}")));
                }
                Mat4::from_scale(s)
            }
            "rotate" => {
                let axis = xyz(c, 0.0)?;
                let angle = f32_attr(c, "angle")?.ok_or_else(|| {
                    c.error("expected an `angle` attribute (degrees), found none")
                })?;
                let a = axis.normalize_or_zero();
                if a == Vec3::ZERO {
                    return Err(c.error(format!("expected a non-zero rotation axis, found {axis}")));
                }
                Mat4::from_axis_angle(a, angle.to_radians())
            }
            "matrix" => {
                let v = c
                    .attr("value")
                    .ok_or_else(|| c.error("expected a `value` attribute, found none"))?;
                let xs = numbers(c, "value", v)?;
                match xs.len() {
                    16 => {
                        let mut a = [0.0f32; 16];
                        a.copy_from_slice(&xs);
                        let m = Mat4::from_cols_array(&a).transpose();
                        if m.row(3) != glam::Vec4::new(0.0, 0.0, 0.0, 1.0) {
                            return Err(c.error(format!(
                                "expected an affine matrix (last row 0 0 0 1), found {}",
                                m.row(3)
                            )));
                        }
                        m
                    }
                    9 => {
                        let mut a = [0.0f32; 9];
                        a.copy_from_slice(&xs);
                        Mat4::from_mat3(Mat3::from_cols_array(&a).transpose())
                    }
                    k => {
                        return Err(c.error(format!(
                            "expected 16 (4x4) or 9 (3x3) numbers, row-major, found {k}"
                        )));
                    }
                }
            }
            "lookat" => lookat(c)?,
            other => {
                return Err(c.error(format!(
                    "expected one of <translate>, <rotate>, <scale>, <matrix>, <lookat> \
                     inside <transform>, found <{other}>"
                )));
            }
        };
        m = step * m;
    }
    let det = Mat3::from_mat4(m).determinant();
    if !det.is_finite() || det.abs() <= 1e-12 {
        return Err(t.error(format!(
            "expected an invertible transform, found determinant {det}"
        )));
    }
    Ok(m)
}

/// Mitsuba's look-at frame: columns `left = up x dir`, `up' = dir x left`, `dir`, and
/// the origin (the camera looks along its local `+z`, `+x` is the image's left).
fn lookat(c: &Node) -> Result<Mat4> {
    let get = |k: &str| -> Result<Vec3> {
        vec3_attr(c, k)?.ok_or_else(|| c.error(format!("expected an `{k}` attribute, found none")))
    };
    let origin = get("origin")?;
    let target = get("target")?;
    let up = match vec3_attr(c, "up")? {
        Some(u) => u,
        None => Vec3::Y,
    };
    let dir = (target - origin).normalize_or_zero();
    if dir == Vec3::ZERO {
        return Err(c.error("expected `target` away from `origin`, found the same point"));
    }
    let left = up.cross(dir).normalize_or_zero();
    if left == Vec3::ZERO {
        return Err(c.error(format!(
            "expected an `up` not parallel to the view direction {dir}, found {up}"
        )));
    }
    let new_up = dir.cross(left);
    Ok(Mat4::from_cols(
        left.extend(0.0),
        new_up.extend(0.0),
        dir.extend(0.0),
        origin.extend(1.0),
    ))
}
