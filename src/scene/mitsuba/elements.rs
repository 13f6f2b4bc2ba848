//! Mitsuba's plugins mapped onto hashbeam's scene description, one function per element
//! class (integrator, sensor, shape, bsdf, emitter, medium, phase). The table in
//! `scenes/README.md` ("Mitsuba 3 scenes") lists every mapping and convention.

use super::Imported;
use super::parse::Node;
use super::transform::{numbers, transform, xyz};
use crate::error::Result;
use crate::math::{Mat3, Mat4, Vec3};
use crate::scene::desc::*;
use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::path::PathBuf;

/// hashbeam's `max_depth` for Mitsuba's `-1` (unbounded): Russian roulette ends paths.
pub const UNBOUNDED_MAX_DEPTH: u32 = u32::MAX;

/// Mitsuba's default interior IOR (`bk7`) and exterior IOR (`air`).
pub const DEFAULT_INT_IOR: f32 = 1.5046;
/// See [`DEFAULT_INT_IOR`].
pub const DEFAULT_EXT_IOR: f32 = 1.000277;

/// Mitsuba's named indices of refraction.
pub const NAMED_IORS: [(&str, f32); 23] = [
    ("vacuum", 1.0),
    ("helium", 1.000036),
    ("hydrogen", 1.000132),
    ("air", 1.000277),
    ("carbon dioxide", 1.00045),
    ("water", 1.333),
    ("acetone", 1.36),
    ("ethanol", 1.361),
    ("carbon tetrachloride", 1.461),
    ("glycerol", 1.4729),
    ("benzene", 1.501),
    ("silicone oil", 1.52045),
    ("bromine", 1.661),
    ("water ice", 1.31),
    ("fused quartz", 1.458),
    ("pyrex", 1.47),
    ("acrylic glass", 1.49),
    ("polypropylene", 1.49),
    ("bk7", 1.5046),
    ("sodium chloride", 1.544),
    ("amber", 1.55),
    ("pet", 1.575),
    ("diamond", 2.419),
];

struct Ctx<'a> {
    lenient: bool,
    root_file: &'a std::path::Path,
    warnings: RefCell<Vec<String>>,
    ids: HashMap<String, &'a Node>,
    /// The scene's direct children (top-level BSDFs with an id are named materials).
    top: Vec<&'a Node>,
    /// Converted media: the key of their element (id or position) and their name.
    media_names: RefCell<Vec<(String, String)>>,
    media: RefCell<Vec<MediumDesc>>,
    files: RefCell<Vec<(String, String, PathBuf)>>,
}

impl<'a> Ctx<'a> {
    fn warn(&self, n: &Node, msg: impl std::fmt::Display) {
        self.warnings.borrow_mut().push(format!(
            "{}:{}:{}: warning: {}: {msg}",
            n.file.display(),
            n.line,
            n.column,
            n.label()
        ));
    }

    /// An element or parameter outside the subset: an error naming the nearest
    /// supported alternative, or (lenient) one warning and `Ok` (the caller substitutes).
    fn unsupported(&self, n: &Node, what: &str, alternative: &str) -> Result<()> {
        if self.lenient {
            self.warn(
                n,
                format!("{what} is not supported: substituted {alternative}"),
            );
            Ok(())
        } else {
            Err(n.error(format!(
                "expected an element of the supported subset, found {what}; the nearest \
                 supported alternative is {alternative} (--lenient substitutes it)"
            )))
        }
    }

    /// The element an object child stands for: itself, or the target of a `<ref>`.
    fn deref(&self, c: &'a Node) -> Result<&'a Node> {
        if c.tag != "ref" {
            return Ok(c);
        }
        let id = c
            .attr("id")
            .ok_or_else(|| c.error("expected an `id` attribute, found none"))?;
        self.ids.get(id).copied().ok_or_else(|| {
            let mut known: Vec<&str> = self.ids.keys().map(|s| s.as_str()).collect();
            known.sort();
            c.error(format!(
                "expected the id of an element of the scene ({}), found `{id}`",
                if known.is_empty() {
                    "there are none".to_string()
                } else {
                    known.join(", ")
                }
            ))
        })
    }

    /// A path written in `n`'s file, as the scene description takes it (relative to
    /// the main scene file's directory, or absolute for files of an included scene).
    fn path(&self, n: &Node, field: &str, written: &str) -> String {
        let resolved = n.dir().join(written);
        let desc =
            if n.file.as_path() == self.root_file || std::path::Path::new(written).is_absolute() {
                written.to_string()
            } else {
                std::path::absolute(&resolved)
                    .unwrap_or(resolved.clone())
                    .display()
                    .to_string()
            };
        self.files
            .borrow_mut()
            .push((field.to_string(), written.to_string(), resolved));
        desc
    }
}

/// An object element with its parameters; each child is marked when read, and
/// [`Obj::finish`] reports the ones nothing read.
struct Obj<'a> {
    n: &'a Node,
    ty: &'a str,
    used: Vec<Cell<bool>>,
}

impl<'a> Obj<'a> {
    fn new(n: &'a Node) -> Result<Self> {
        let ty = n
            .attr("type")
            .ok_or_else(|| n.error("expected a `type` attribute (the plugin), found none"))?;
        Ok(Obj {
            n,
            ty,
            used: n.children.iter().map(|_| Cell::new(false)).collect(),
        })
    }

    /// The child named `name` (a property, a named object or a named `<ref>`).
    fn find(&self, name: &str) -> Option<&'a Node> {
        let i = self
            .n
            .children
            .iter()
            .position(|c| c.attr("name") == Some(name))?;
        self.used[i].set(true);
        Some(&self.n.children[i])
    }

    /// Unnamed object children of kind `tag` (nested or by `<ref>`), marked used.
    fn objects(&self, ctx: &Ctx<'a>, tag: &str) -> Result<Vec<&'a Node>> {
        let mut out = Vec::new();
        for (i, c) in self.n.children.iter().enumerate() {
            if c.attr("name").is_some() || self.used[i].get() {
                continue;
            }
            let t = ctx.deref(c)?;
            if t.tag == tag {
                self.used[i].set(true);
                out.push(t);
            }
        }
        Ok(out)
    }

    /// At most one unnamed object child of kind `tag`.
    fn object(&self, ctx: &Ctx<'a>, tag: &str) -> Result<Option<&'a Node>> {
        let v = self.objects(ctx, tag)?;
        if v.len() > 1 {
            return Err(v[1].error(format!(
                "expected at most one <{tag}> in {}, found another",
                self.n.label()
            )));
        }
        Ok(v.first().copied())
    }

    /// Marks parameters that are accepted and have no effect in hashbeam.
    fn ignore(&self, names: &[&str]) {
        for name in names {
            self.find(name);
        }
    }

    /// Every child nothing read: an error listing the parameters this plugin takes (in
    /// lenient mode: one warning each, the parameter ignored).
    fn finish(&self, ctx: &Ctx, known: &[&str]) -> Result<()> {
        for (i, c) in self.n.children.iter().enumerate() {
            if self.used[i].get() {
                continue;
            }
            let what = format!(
                "{} in {}, which takes {}",
                c.label(),
                self.n.label(),
                if known.is_empty() {
                    "no parameters".to_string()
                } else {
                    known.join(", ")
                }
            );
            if ctx.lenient {
                ctx.warn(c, format!("not supported: {what}; ignored"));
            } else {
                return Err(c.error(format!(
                    "expected a parameter of the supported subset, found {what} \
                     (--lenient ignores it)"
                )));
            }
        }
        Ok(())
    }

    fn float(&self, name: &str) -> Result<Option<f32>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        expect_tag(p, &["float", "integer"])?;
        value(p).and_then(|v| {
            let xs = numbers(p, "value", v)?;
            match xs[..] {
                [x] => Ok(Some(x)),
                _ => Err(p.error(format!("expected one number, found `{v}`"))),
            }
        })
    }

    fn int(&self, name: &str) -> Result<Option<i64>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        expect_tag(p, &["integer"])?;
        let v = value(p)?;
        v.trim()
            .parse::<i64>()
            .map(Some)
            .map_err(|_| p.error(format!("expected an integer, found `{v}`")))
    }

    fn boolean(&self, name: &str) -> Result<Option<bool>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        expect_tag(p, &["boolean"])?;
        match value(p)?.trim() {
            "true" => Ok(Some(true)),
            "false" => Ok(Some(false)),
            v => Err(p.error(format!("expected `true` or `false`, found `{v}`"))),
        }
    }

    fn string(&self, name: &str) -> Result<Option<&'a str>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        expect_tag(p, &["string"])?;
        value(p).map(Some)
    }

    fn point(&self, name: &str) -> Result<Option<Vec3>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        expect_tag(p, &["point", "vector"])?;
        xyz(p, 0.0).map(Some)
    }

    fn transform(&self, name: &str) -> Result<Option<Mat4>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        expect_tag(p, &["transform"])?;
        transform(p).map(Some)
    }

    /// A colour: `<rgb>` (one or three numbers), `<float>`, or `<spectrum>` with one
    /// value (a textured or wavelength-dependent one is outside the subset: in lenient
    /// mode its mean / grey 0.5 stands in).
    fn color(&self, ctx: &Ctx<'a>, name: &str) -> Result<Option<[f32; 3]>> {
        let Some(p) = self.find(name) else {
            return Ok(None);
        };
        let p = ctx.deref(p)?;
        match p.tag.as_str() {
            "rgb" | "float" => {
                let v = value(p)?;
                let xs = numbers(p, "value", v)?;
                match xs[..] {
                    [x] => Ok(Some([x; 3])),
                    [r, g, b] => Ok(Some([r, g, b])),
                    _ => Err(p.error(format!("expected 1 or 3 numbers, found `{v}`"))),
                }
            }
            "spectrum" => {
                if p.attr("filename").is_some() {
                    ctx.unsupported(p, "a spectrum from a file", "<rgb>")?;
                    return Ok(Some([0.5; 3]));
                }
                let v = value(p)?;
                if v.contains(':') {
                    ctx.unsupported(
                        p,
                        "a wavelength-dependent spectrum (spectral-only)",
                        "<rgb> (the mean of its values stands in)",
                    )?;
                    let vals: Vec<f32> = v
                        .split(',')
                        .filter_map(|t| t.split(':').nth(1)?.trim().parse().ok())
                        .collect();
                    let m = vals.iter().sum::<f32>() / vals.len().max(1) as f32;
                    return Ok(Some([m; 3]));
                }
                let xs = numbers(p, "value", v)?;
                match xs[..] {
                    [x] => Ok(Some([x; 3])),
                    _ => Err(p.error(format!("expected one number, found `{v}`"))),
                }
            }
            "texture" => {
                ctx.unsupported(p, "a texture", "<rgb> (grey 0.5 stands in)")?;
                Ok(Some([0.5; 3]))
            }
            _ => Err(p.error(format!(
                "expected <rgb>, <spectrum> or <float> for `{name}`, found <{}>",
                p.tag
            ))),
        }
    }
}

fn value(p: &Node) -> Result<&str> {
    p.attr("value")
        .ok_or_else(|| p.error("expected a `value` attribute, found none"))
}

fn expect_tag(p: &Node, tags: &[&str]) -> Result<()> {
    if tags.contains(&p.tag.as_str()) {
        Ok(())
    } else {
        let want: Vec<String> = tags.iter().map(|t| format!("<{t}>")).collect();
        Err(p.error(format!(
            "expected {} for this parameter, found <{}>",
            want.join(" or "),
            p.tag
        )))
    }
}

fn triple(v: [f32; 3]) -> Triple {
    Triple(v)
}

fn row_major(m: &Mat4) -> Vec<f32> {
    m.transpose().to_cols_array().to_vec()
}

/// A scene-description transform holding the matrix `m` alone.
fn matrix_transform(m: &Mat4) -> TransformDesc {
    TransformDesc {
        translate: None,
        rotate: None,
        scale: None,
        matrix: Some(row_major(m)),
    }
}

/// Collects every element with an `id`, refusing duplicates.
fn collect_ids<'a>(n: &'a Node, ids: &mut HashMap<String, &'a Node>) -> Result<()> {
    for c in &n.children {
        if let Some(id) = c.attr("id")
            && c.tag != "ref"
            && let Some(first) = ids.insert(id.to_string(), c)
        {
            return Err(c.error(format!(
                "expected unique ids, found `{id}` again (first at line {})",
                first.line
            )));
        }
        collect_ids(c, ids)?;
    }
    Ok(())
}

/// The whole `<scene>`.
pub(crate) fn scene(root: &Node, lenient: bool) -> Result<Imported> {
    match root.attr("version") {
        Some(v) if v.split('.').next() == Some("3") || v.split('.').next() == Some("2") => {}
        Some(v) => {
            return Err(root.error(format!(
                "expected a Mitsuba 3 scene (version=\"3.x.y\"), found version `{v}`"
            )));
        }
        None => return Err(root.error("expected a `version` attribute, found none")),
    }
    let mut ids = HashMap::new();
    collect_ids(root, &mut ids)?;
    let ctx = Ctx {
        lenient,
        root_file: root.file.as_path(),
        warnings: RefCell::new(Vec::new()),
        ids,
        top: root.children.iter().collect(),
        media_names: RefCell::new(Vec::new()),
        media: RefCell::new(Vec::new()),
        files: RefCell::new(Vec::new()),
    };
    let mut render = RenderDesc::default();
    let mut camera: Option<CameraDesc> = None;
    let mut integrator_seen = false;
    let mut materials = Vec::new();
    let mut shapes = Vec::new();
    let mut lights = Vec::new();
    for c in &root.children {
        match c.tag.as_str() {
            "integrator" => {
                if integrator_seen {
                    return Err(c.error("expected one <integrator>, found another"));
                }
                integrator_seen = true;
                integrator(&ctx, c, &mut render)?;
            }
            "sensor" => {
                if camera.is_some() {
                    return Err(c.error(
                        "expected one <sensor>, found another (hashbeam renders one camera)",
                    ));
                }
                camera = Some(sensor(&ctx, c, &mut render)?);
            }
            "shape" => {
                if let Some(s) = shape(&ctx, c)? {
                    shapes.push(s);
                }
            }
            "emitter" => {
                if let Some(l) = emitter(&ctx, c)? {
                    lights.push(l);
                }
            }
            "bsdf" => {
                let Some(id) = c.attr("id") else {
                    ctx.warn(
                        c,
                        "a top-level <bsdf> without an `id` is never used; ignored",
                    );
                    continue;
                };
                let mut m = bsdf(&ctx, c)?;
                m.name = Some(id.to_string());
                materials.push(m);
            }
            "medium" => {
                medium_name(&ctx, c)?;
            }
            "texture" | "volume" | "phase" | "spectrum" | "rgb" => {
                // definitions for `<ref>`: read where they are referenced
            }
            other => {
                return Err(c.error(format!(
                    "expected one of <integrator>, <sensor>, <shape>, <emitter>, <bsdf>, \
                     <medium>, <texture>, <include>, <default> in <scene>, found <{other}>"
                )));
            }
        }
    }
    let camera = camera.ok_or_else(|| {
        root.error("expected a <sensor type=\"perspective\"> (the camera), found none")
    })?;
    if !integrator_seen {
        // Mitsuba's default integrator: path with max_depth -1
        render.max_depth = Some(UNBOUNDED_MAX_DEPTH);
    }
    let desc = SceneDesc {
        sensors: Vec::new(),
        camera,
        render,
        materials,
        shapes,
        lights,
        media: ctx.media.take(),
        medium: None,
    };
    Ok(Imported {
        desc,
        warnings: ctx.warnings.take(),
        files: ctx.files.take(),
    })
}

/// `path`, `volpath`, `volpathmis`, `direct` -> the path tracer (`max_depth` converted:
/// Mitsuba counts path vertices, hashbeam scattering events).
fn integrator(ctx: &Ctx, n: &Node, render: &mut RenderDesc) -> Result<()> {
    let o = Obj::new(n)?;
    render.integrator = Some(Integrator::Path);
    match o.ty {
        "path" | "volpath" | "volpathmis" => {
            let d = o.int("max_depth")?.unwrap_or(-1);
            render.max_depth = Some(match d {
                -1 => UNBOUNDED_MAX_DEPTH,
                d if d >= 1 => u32::try_from(d - 1).unwrap_or(u32::MAX),
                d => {
                    let p = o.find("max_depth").unwrap_or(n);
                    return Err(p.error(format!(
                        "expected a max_depth of -1 (unbounded) or at least 1 (0 renders \
                         nothing), found {d}"
                    )));
                }
            });
            o.ignore(&["rr_depth"]);
            hide_emitters(ctx, &o)?;
            o.finish(ctx, &["max_depth", "rr_depth", "hide_emitters"])
        }
        "direct" => {
            // direct illumination: one scattering event (hashbeam's max_depth 1)
            render.max_depth = Some(1);
            o.ignore(&["emitter_samples", "bsdf_samples", "shading_samples"]);
            hide_emitters(ctx, &o)?;
            o.finish(
                ctx,
                &[
                    "emitter_samples",
                    "bsdf_samples",
                    "shading_samples",
                    "hide_emitters",
                ],
            )
        }
        other => {
            ctx.unsupported(
                n,
                &format!("the integrator `{other}`"),
                "<integrator type=\"path\">",
            )?;
            render.max_depth = Some(UNBOUNDED_MAX_DEPTH);
            Ok(())
        }
    }
}

fn hide_emitters(ctx: &Ctx, o: &Obj) -> Result<()> {
    if o.boolean("hide_emitters")? == Some(true) {
        let p = o.find("hide_emitters").unwrap_or(o.n);
        ctx.unsupported(p, "hide_emitters=\"true\"", "visible emitters (false)")?;
    }
    Ok(())
}

/// `perspective` -> the camera (vertical fov, matrix); `hdrfilm`, `rfilter`, `sampler`.
fn sensor(ctx: &Ctx, n: &Node, render: &mut RenderDesc) -> Result<CameraDesc> {
    let o = Obj::new(n)?;
    match o.ty {
        "perspective" => {}
        "orthographic" => {}
        other => {
            ctx.unsupported(
                n,
                &format!("the sensor `{other}`"),
                "<sensor type=\"perspective\"> or \"orthographic\"",
            )?;
        }
    }
    let orthographic = o.ty == "orthographic";
    let supported = o.ty == "perspective" || orthographic;
    // film first: the fov axis needs the aspect ratio
    let (mut w, mut h) = (768u32, 576u32);
    let mut filter = Some(FilterDesc {
        kind: FilterType::Gaussian,
        radius: None,
        stddev: None,
    });
    if let Some(f) = o.object(ctx, "film")? {
        let fo = Obj::new(f)?;
        if fo.ty != "hdrfilm" {
            ctx.unsupported(
                f,
                &format!("the film `{}`", fo.ty),
                "<film type=\"hdrfilm\">",
            )?;
        }
        let size = |name: &str, v: Option<i64>, default: u32| -> Result<u32> {
            match v {
                None => Ok(default),
                Some(x) if x >= 1 && x <= crate::scene::MAX_RESOLUTION as i64 => Ok(x as u32),
                Some(x) => Err(fo.find(name).unwrap_or(f).error(format!(
                    "expected a {name} in 1..={} pixels, found {x}",
                    crate::scene::MAX_RESOLUTION
                ))),
            }
        };
        w = size("width", fo.int("width")?, w)?;
        h = size("height", fo.int("height")?, h)?;
        fo.ignore(&[
            "pixel_format",
            "component_format",
            "file_format",
            "sample_border",
            "compensate",
        ]);
        if let Some(r) = fo.object(ctx, "rfilter")? {
            filter = rfilter(ctx, r)?;
        }
        if fo.ty == "hdrfilm" {
            fo.finish(
                ctx,
                &[
                    "width",
                    "height",
                    "pixel_format",
                    "component_format",
                    "file_format",
                    "sample_border",
                    "compensate",
                    "<rfilter>",
                ],
            )?;
        }
    }
    if let Some(s) = o.object(ctx, "sampler")? {
        let so = Obj::new(s)?;
        match so.ty {
            "independent" | "stratified" | "multijitter" | "orthogonal" | "ldsampler" => {}
            other => ctx.unsupported(
                s,
                &format!("the sampler `{other}`"),
                "<sampler type=\"independent\">",
            )?,
        }
        let spp = so.int("sample_count")?.unwrap_or(4);
        if !(1..=u32::MAX as i64).contains(&spp) {
            return Err(so.find("sample_count").unwrap_or(s).error(format!(
                "expected a sample_count of at least 1, found {spp}"
            )));
        }
        render.spp = Some(spp as u32);
        so.ignore(&["seed", "jitter"]);
        so.finish(ctx, &["sample_count", "seed", "jitter"])?;
    } else {
        render.spp = Some(4);
    }
    // field of view
    let fov = o.float("fov")?;
    let focal = o.string("focal_length")?;
    if orthographic && (fov.is_some() || focal.is_some()) {
        return Err(n.error(
            "expected no `fov` or `focal_length` on an orthographic sensor (its to_world's \
             scale sets the view size)",
        ));
    }
    let axis_node = o.find("fov_axis");
    let (full, axis) = match (fov, focal) {
        (Some(_), Some(_)) => {
            return Err(n.error("expected either `fov` or `focal_length`, found both"));
        }
        (Some(f), None) => {
            if !(f > 0.0 && f < 180.0) {
                let p = o.find("fov").unwrap_or(n);
                return Err(p.error(format!("expected a fov in (0, 180) degrees, found {f}")));
            }
            let axis = match o.string("fov_axis")? {
                None => "x",
                Some(a) => a,
            };
            (f, axis)
        }
        (None, focal) => {
            // a focal length of a 35 mm film (36 x 24 mm): fov along the diagonal
            let s = focal.unwrap_or("50mm");
            let mm = s
                .trim()
                .strip_suffix("mm")
                .and_then(|v| v.trim().parse::<f32>().ok())
                .filter(|v| *v > 0.0 && v.is_finite())
                .ok_or_else(|| {
                    o.find("focal_length").unwrap_or(n).error(format!(
                        "expected a focal length such as `50mm`, found `{s}`"
                    ))
                })?;
            let diag = (36.0f32 * 36.0 + 24.0 * 24.0).sqrt();
            (2.0 * (diag / (2.0 * mm)).atan().to_degrees(), "diagonal")
        }
    };
    let t = (full.to_radians() * 0.5).tan();
    let (wf, hf) = (w as f32, h as f32);
    let tan_v = match axis {
        "x" => t * hf / wf,
        "y" => t,
        "diagonal" => t * hf / (wf * wf + hf * hf).sqrt(),
        "smaller" => {
            if wf < hf {
                t * hf / wf
            } else {
                t
            }
        }
        "larger" => {
            if wf > hf {
                t * hf / wf
            } else {
                t
            }
        }
        other => {
            return Err(axis_node.unwrap_or(n).error(format!(
                "expected a fov_axis of x, y, diagonal, smaller or larger, found `{other}`"
            )));
        }
    };
    let fov_y = 2.0 * tan_v.atan().to_degrees();
    // camera frame: Mitsuba's local +x is the image's left, +z the view direction;
    // hashbeam's columns are right, up, backward
    let m = o.transform("to_world")?.unwrap_or(Mat4::IDENTITY);
    let m3 = Mat3::from_mat4(m);
    let (a, b, c) = (m3.x_axis, m3.y_axis, m3.z_axis);
    let tol = 1e-4 * (a.length() * b.length()).max(1e-30);
    if m3.determinant() <= 0.0
        || a.dot(b).abs() > tol
        || b.dot(c).abs() > tol
        || a.dot(c).abs() > tol
    {
        let p = o.find("to_world").unwrap_or(n);
        return Err(p.error(
            "expected a sensor to_world of rotation, translation and uniform scale \
             (no mirroring or shear)",
        ));
    }
    // orthographic: camera-space x in [-1, 1] spans the film's width, so the view
    // width is twice to_world's scale along x; square pixels need the same scale along y
    let width = if orthographic {
        if (a.length() - b.length()).abs() > 1e-4 * a.length().max(b.length()) {
            let p = o.find("to_world").unwrap_or(n);
            return Err(p.error(format!(
                "expected an orthographic to_world with the same scale along x and y \
                 (square pixels), found {} and {}",
                a.length(),
                b.length()
            )));
        }
        Some(2.0 * a.length())
    } else {
        None
    };
    let m = if orthographic {
        Mat4::from_cols(
            a.normalize().extend(0.0),
            b.normalize().extend(0.0),
            c.normalize().extend(0.0),
            m.w_axis,
        )
    } else {
        m
    };
    let cam = m * Mat4::from_scale(Vec3::new(-1.0, 1.0, -1.0));
    let medium = match o.object(ctx, "medium")? {
        Some(md) => Some(medium_name(ctx, md)?),
        None => None,
    };
    o.ignore(&["near_clip", "far_clip", "focus_distance"]);
    if supported {
        o.finish(
            ctx,
            &[
                "fov",
                "fov_axis",
                "focal_length",
                "to_world",
                "near_clip",
                "far_clip",
                "focus_distance",
                "<film>",
                "<sampler>",
                "<medium>",
            ],
        )?;
    }
    Ok(CameraDesc {
        position: None,
        look_at: None,
        up: None,
        matrix: Some(row_major(&cam)),
        fov: (!orthographic).then_some(fov_y),
        resolution: Some([w, h]),
        medium,
        filter,
        kind: orthographic.then_some(CameraType::Orthographic),
        width,
    })
}

/// `box`, `tent`, `gaussian` -> hashbeam's pixel filters (filter importance sampling).
fn rfilter(ctx: &Ctx, n: &Node) -> Result<Option<FilterDesc>> {
    let o = Obj::new(n)?;
    let (kind, known): (FilterType, &[&str]) = match o.ty {
        "box" => (FilterType::Box, &["radius"]),
        "tent" => (FilterType::Tent, &["radius"]),
        "gaussian" => (FilterType::Gaussian, &["stddev"]),
        other => {
            ctx.unsupported(
                n,
                &format!("the reconstruction filter `{other}`"),
                "<rfilter type=\"gaussian\">",
            )?;
            return Ok(Some(FilterDesc {
                kind: FilterType::Gaussian,
                radius: None,
                stddev: None,
            }));
        }
    };
    let (radius, stddev) = if kind == FilterType::Gaussian {
        // Mitsuba's gaussian reaches 4 standard deviations
        let s = o.float("stddev")?;
        (s.map(|s| 4.0 * s), s)
    } else {
        (o.float("radius")?, None)
    };
    o.finish(ctx, known)?;
    Ok(Some(FilterDesc {
        kind,
        radius,
        stddev,
    }))
}

/// The name of a medium in the description, converting it on first use (a medium
/// referenced by several shapes is one medium).
fn medium_name(ctx: &Ctx, n: &Node) -> Result<String> {
    let key = match n.attr("id") {
        Some(id) => format!("id:{id}"),
        None => format!("{}:{}:{}", n.file.display(), n.line, n.column),
    };
    if let Some((_, name)) = ctx.media_names.borrow().iter().find(|(k, _)| *k == key) {
        return Ok(name.clone());
    }
    let name = match n.attr("id") {
        Some(id) if id != crate::scene::VACUUM => id.to_string(),
        _ => format!("medium@{}:{}", n.line, n.column),
    };
    let mut m = medium(ctx, n)?;
    m.name = Some(name.clone());
    ctx.media.borrow_mut().push(m);
    ctx.media_names.borrow_mut().push((key, name.clone()));
    Ok(name)
}

/// `homogeneous` and `heterogeneous` (with a `gridvolume` from `.vol` or `.vdb`).
fn medium(ctx: &Ctx, n: &Node) -> Result<MediumDesc> {
    let o = Obj::new(n)?;
    let phase = match o.object(ctx, "phase")? {
        Some(p) => Some(phase(ctx, p)?),
        None => None,
    };
    let scale = o.float("scale")?.unwrap_or(1.0);
    o.ignore(&["sample_emitters", "has_spectral_extinction"]);
    let albedo_of = |o: &Obj| -> Result<[f32; 3]> {
        if let Some(p) = o.find("albedo")
            && ctx.deref(p)?.tag == "volume"
        {
            let v = ctx.deref(p)?;
            let vo = Obj::new(v)?;
            if vo.ty == "constvolume" {
                let c = vo.color(ctx, "value")?.unwrap_or([0.75; 3]);
                vo.finish(ctx, &["value"])?;
                return Ok(c);
            }
            ctx.unsupported(
                v,
                "a spatially varying albedo",
                "a constant <rgb name=\"albedo\">",
            )?;
            return Ok([0.75; 3]);
        }
        // not a volume: read it as a colour (find again to parse it)
        Ok(o.color(ctx, "albedo")?.unwrap_or([0.75; 3]))
    };
    let homogeneous = |albedo: [f32; 3], sigma_t: [f32; 3]| MediumDesc {
        name: None,
        kind: MediumType::Homogeneous,
        sigma_a: Some(triple(
            [0, 1, 2].map(|i| (1.0 - albedo[i]) * sigma_t[i] * scale),
        )),
        sigma_s: Some(triple([0, 1, 2].map(|i| albedo[i] * sigma_t[i] * scale))),
        phase: phase.clone(),
        file: None,
        grid: None,
        density_scale: None,
        transform: None,
        unit_cube: None,
        emission: None,
        emission_grid: None,
        emission_mode: None,
    };
    let known = [
        "albedo",
        "sigma_t",
        "scale",
        "<phase>",
        "sample_emitters",
        "has_spectral_extinction",
    ];
    match o.ty {
        "homogeneous" => {
            let albedo = albedo_of(&o)?;
            let sigma_t = o.color(ctx, "sigma_t")?.unwrap_or([1.0; 3]);
            o.finish(ctx, &known)?;
            Ok(homogeneous(albedo, sigma_t))
        }
        "heterogeneous" => {
            let albedo = albedo_of(&o)?;
            let Some(st) = o.find("sigma_t") else {
                o.finish(ctx, &known)?;
                return Ok(homogeneous(albedo, [1.0; 3]));
            };
            let v = ctx.deref(st)?;
            if v.tag != "volume" {
                let sigma_t = o.color(ctx, "sigma_t")?.unwrap_or([1.0; 3]);
                o.finish(ctx, &known)?;
                return Ok(homogeneous(albedo, sigma_t));
            }
            let vo = Obj::new(v)?;
            match vo.ty {
                "gridvolume" | "grid" => {}
                "constvolume" => {
                    let c = vo.color(ctx, "value")?.unwrap_or([1.0; 3]);
                    vo.finish(ctx, &["value"])?;
                    o.finish(ctx, &known)?;
                    return Ok(homogeneous(albedo, c));
                }
                other => {
                    return Err(v.error(format!(
                        "expected <volume type=\"gridvolume\"> or \"constvolume\", found \
                         `{other}` (the nearest supported alternative is gridvolume)"
                    )));
                }
            }
            let file = vo.string("filename")?.ok_or_else(|| {
                v.error("expected <string name=\"filename\"> (a .vol or .vdb file), found none")
            })?;
            let lower = file.to_ascii_lowercase();
            if !(lower.ends_with(".vol") || lower.ends_with(".vdb")) {
                return Err(vo.find("filename").unwrap_or(v).error(format!(
                    "expected a .vol (Mitsuba) or .vdb (OpenVDB) file, found `{file}`"
                )));
            }
            if let Some(f) = vo.string("filter_type")?
                && f != "trilinear"
            {
                ctx.unsupported(
                    vo.find("filter_type").unwrap_or(v),
                    &format!("filter_type `{f}`"),
                    "trilinear",
                )?;
            }
            if let Some(wm) = vo.string("wrap_mode")?
                && wm != "clamp"
            {
                ctx.unsupported(
                    vo.find("wrap_mode").unwrap_or(v),
                    &format!("wrap_mode `{wm}`"),
                    "clamp",
                )?;
            }
            let use_bbox = vo.boolean("use_grid_bbox")?.unwrap_or(false);
            let m = vo.transform("to_world")?.unwrap_or(Mat4::IDENTITY);
            vo.ignore(&["raw", "accel", "max_value"]);
            vo.finish(
                ctx,
                &[
                    "filename",
                    "to_world",
                    "filter_type",
                    "wrap_mode",
                    "use_grid_bbox",
                    "raw",
                    "accel",
                    "max_value",
                ],
            )?;
            o.finish(ctx, &known)?;
            let is_vol = lower.ends_with(".vol");
            Ok(MediumDesc {
                name: None,
                kind: MediumType::Grid,
                sigma_a: Some(triple(albedo.map(|a| 1.0 - a))),
                sigma_s: Some(triple(albedo)),
                phase,
                file: Some(ctx.path(v, "filename", file)),
                grid: None,
                density_scale: Some(scale),
                transform: Some(matrix_transform(&m)),
                unit_cube: is_vol.then_some(!use_bbox),
                emission: None,
                emission_grid: None,
                emission_mode: None,
            })
        }
        other => {
            ctx.unsupported(
                n,
                &format!("the medium `{other}`"),
                "<medium type=\"homogeneous\">",
            )?;
            Ok(homogeneous([0.75; 3], [1.0; 3]))
        }
    }
}

/// `isotropic`, `hg` (Mitsuba's default g is 0.8).
fn phase(ctx: &Ctx, n: &Node) -> Result<PhaseDesc> {
    let o = Obj::new(n)?;
    match o.ty {
        "isotropic" => {
            o.finish(ctx, &[])?;
            Ok(PhaseDesc {
                kind: PhaseType::Isotropic,
                g: None,
            })
        }
        "hg" => {
            let g = o.float("g")?.unwrap_or(0.8);
            o.finish(ctx, &["g"])?;
            Ok(PhaseDesc {
                kind: PhaseType::Hg,
                g: Some(g),
            })
        }
        other => {
            ctx.unsupported(
                n,
                &format!("the phase function `{other}`"),
                "<phase type=\"hg\">",
            )?;
            Ok(PhaseDesc {
                kind: PhaseType::Isotropic,
                g: None,
            })
        }
    }
}

/// An index of refraction: a number or one of Mitsuba's names.
fn ior(o: &Obj, name: &str, default: f32) -> Result<f32> {
    let Some(p) = o.find(name) else {
        return Ok(default);
    };
    let v = value(p)?.trim();
    if let Ok(x) = v.parse::<f32>() {
        if x.is_finite() && x > 0.0 {
            return Ok(x);
        }
        return Err(p.error(format!("expected an index of refraction > 0, found {v}")));
    }
    let key = v.to_ascii_lowercase();
    NAMED_IORS
        .iter()
        .find(|(k, _)| *k == key)
        .map(|(_, x)| *x)
        .ok_or_else(|| {
            let names: Vec<&str> = NAMED_IORS.iter().map(|(k, _)| *k).collect();
            p.error(format!(
                "expected a number or one of Mitsuba's named IORs ({}), found `{v}`",
                names.join(", ")
            ))
        })
}

/// A material; `twosided` is unwrapped (hashbeam's diffuse surfaces reflect on both
/// sides), unsupported BSDFs fall back (lenient) to the nearest supported one.
fn bsdf(ctx: &Ctx, n: &Node) -> Result<MaterialDesc> {
    let o = Obj::new(n)?;
    let mut m = MaterialDesc {
        name: None,
        kind: MaterialType::Diffuse,
        albedo: None,
        reflectance: None,
        ior: None,
        tint: None,
    };
    o.ignore(&["id"]);
    match o.ty {
        "diffuse" => {
            m.albedo = Some(triple(o.color(ctx, "reflectance")?.unwrap_or([0.5; 3])));
            o.finish(ctx, &["reflectance"])?;
        }
        "twosided" => {
            let inner = o.objects(ctx, "bsdf")?;
            let first = inner.first().ok_or_else(|| {
                n.error("expected a <bsdf> inside <bsdf type=\"twosided\">, found none")
            })?;
            if inner.len() > 1 {
                ctx.unsupported(
                    inner[1],
                    "a twosided BSDF with a different back side",
                    "the front BSDF on both sides",
                )?;
            }
            o.finish(ctx, &["<bsdf>"])?;
            return bsdf(ctx, first);
        }
        "dielectric" | "thindielectric" | "roughdielectric" => {
            if o.ty != "dielectric" {
                ctx.unsupported(
                    n,
                    &format!("the BSDF `{}`", o.ty),
                    "<bsdf type=\"dielectric\">",
                )?;
            }
            let int = ior(&o, "int_ior", DEFAULT_INT_IOR)?;
            let ext = ior(&o, "ext_ior", DEFAULT_EXT_IOR)?;
            m.kind = MaterialType::Dielectric;
            m.ior = Some(int / ext);
            if let Some(r) = o.color(ctx, "specular_reflectance")?
                && r != [1.0; 3]
            {
                ctx.unsupported(
                    o.find("specular_reflectance").unwrap_or(n),
                    "a dielectric specular_reflectance other than 1",
                    "specular_reflectance 1",
                )?;
            }
            if let Some(t) = o.color(ctx, "specular_transmittance")? {
                m.tint = Some(triple(t));
            }
            if o.ty == "dielectric" {
                o.finish(
                    ctx,
                    &[
                        "int_ior",
                        "ext_ior",
                        "specular_reflectance",
                        "specular_transmittance",
                    ],
                )?;
            }
        }
        "conductor" | "roughconductor" => {
            if o.ty != "conductor" {
                ctx.unsupported(
                    n,
                    &format!("the BSDF `{}`", o.ty),
                    "<bsdf type=\"conductor\">",
                )?;
            }
            m.kind = MaterialType::Mirror;
            let preset = o.string("material")?.unwrap_or("none");
            let complex = o.find("eta").or_else(|| o.find("k"));
            if preset != "none" || complex.is_some() {
                let at = o.find("material").or(complex).unwrap_or(n);
                ctx.unsupported(
                    at,
                    &format!(
                        "a conductor with a complex IOR (`{}`): hashbeam's conductor is a \
                         perfect mirror",
                        if preset != "none" { preset } else { "eta / k" }
                    ),
                    "<string name=\"material\" value=\"none\"/> with \
                     <rgb name=\"specular_reflectance\" value=\"...\"/> (a tinted mirror)",
                )?;
            }
            if let Some(r) = o.color(ctx, "specular_reflectance")? {
                m.reflectance = Some(triple(r));
            }
            if o.ty == "conductor" {
                o.finish(ctx, &["material", "specular_reflectance"])?;
            }
        }
        "null" => {
            m.kind = MaterialType::Null;
            o.finish(ctx, &[])?;
        }
        "bumpmap" | "normalmap" => {
            ctx.unsupported(n, &format!("the BSDF `{}`", o.ty), "its inner <bsdf>")?;
            if let Some(inner) = o.objects(ctx, "bsdf")?.first() {
                return bsdf(ctx, inner);
            }
            m.albedo = Some(triple([0.5; 3]));
        }
        other => {
            ctx.unsupported(
                n,
                &format!("the BSDF `{other}`"),
                "<bsdf type=\"diffuse\"> (its diffuse_reflectance or base_color, else 0.5)",
            )?;
            let c = match o.color(ctx, "diffuse_reflectance")? {
                Some(c) => Some(c),
                None => o.color(ctx, "base_color")?,
            };
            m.albedo = Some(triple(c.unwrap_or([0.5; 3])));
        }
    }
    Ok(m)
}

/// The uniform scale of a similarity transform, or an error naming the element.
fn similarity(n: &Node, m: &Mat4, what: &str) -> Result<f32> {
    let m3 = Mat3::from_mat4(*m);
    let (a, b, c) = (m3.x_axis, m3.y_axis, m3.z_axis);
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let s = (la + lb + lc) / 3.0;
    let tol = 1e-4 * s;
    let uniform = (la - s).abs() <= tol && (lb - s).abs() <= tol && (lc - s).abs() <= tol;
    let orth = a.dot(b).abs() <= tol * s && b.dot(c).abs() <= tol * s && a.dot(c).abs() <= tol * s;
    if uniform && orth {
        Ok(s)
    } else {
        Err(n.error(format!(
            "expected a to_world of translation, rotation and uniform scale for a {what}, \
             found axis scales {la}, {lb}, {lc} (non-uniform scale or shear; use a mesh)"
        )))
    }
}

/// Shapes: `obj`, `ply`, `rectangle`, `cube`, `sphere`, `disk`, with their BSDF, area
/// emitter and media. `None`: an unsupported shape skipped in lenient mode.
fn shape(ctx: &Ctx, n: &Node) -> Result<Option<ShapeDesc>> {
    let o = Obj::new(n)?;
    let m = o.transform("to_world")?;
    let flip = o.boolean("flip_normals")?;
    let bsdf_node = o.object(ctx, "bsdf")?;
    let has_bsdf = bsdf_node.is_some();
    let material = match bsdf_node {
        Some(b) => Some(match (b.attr("id"), b.tag.as_str()) {
            // a top-level BSDF is a named material
            (Some(id), _) if ctx.top.iter().any(|t| std::ptr::eq(*t, b)) => {
                MaterialRef::Name(id.to_string())
            }
            _ => MaterialRef::Inline(Box::new(bsdf(ctx, b)?)),
        }),
        // Mitsuba's default BSDF: diffuse 0.5, black on an emitter (set below)
        None => Some(MaterialRef::Inline(Box::new(MaterialDesc {
            name: None,
            kind: MaterialType::Diffuse,
            albedo: Some(Triple([0.5; 3])),
            reflectance: None,
            ior: None,
            tint: None,
        }))),
    };
    let mut emission = None;
    if let Some(e) = o.object(ctx, "emitter")? {
        let eo = Obj::new(e)?;
        if eo.ty != "area" {
            return Err(e.error(format!(
                "expected <emitter type=\"area\"> inside a shape, found `{}`",
                eo.ty
            )));
        }
        emission = Some(triple(eo.color(ctx, "radiance")?.unwrap_or([1.0; 3])));
        eo.finish(ctx, &["radiance"])?;
    }
    let material = match material {
        Some(MaterialRef::Inline(mut m)) if emission.is_some() && !has_bsdf => {
            m.albedo = Some(Triple([0.0; 3]));
            Some(MaterialRef::Inline(m))
        }
        other => other,
    };
    let side = |name: &str| -> Result<Option<String>> {
        match o.find(name) {
            Some(p) => {
                let t = ctx.deref(p)?;
                if t.tag != "medium" {
                    return Err(p.error(format!(
                        "expected a <medium> for `{name}`, found <{}>",
                        t.tag
                    )));
                }
                medium_name(ctx, t).map(Some)
            }
            None => Ok(None),
        }
    };
    let interior = side("interior")?;
    let exterior = side("exterior")?;
    let (interior, exterior) = match (interior, exterior) {
        (None, None) => (None, None),
        (i, e) => (
            Some(i.unwrap_or_else(|| crate::scene::VACUUM.to_string())),
            Some(e.unwrap_or_else(|| crate::scene::VACUUM.to_string())),
        ),
    };
    let mut s = ShapeDesc {
        name: n.attr("id").map(str::to_string),
        kind: ShapeType::Mesh,
        file: None,
        face_normals: None,
        flip_normals: flip,
        corner: None,
        edge_u: None,
        edge_v: None,
        min: None,
        max: None,
        center: None,
        radius: None,
        normal: None,
        material,
        emission,
        two_sided: None,
        transform: m.map(|m| matrix_transform(&m)),
        interior,
        exterior,
    };
    let common = [
        "to_world",
        "flip_normals",
        "interior",
        "exterior",
        "<bsdf>",
        "<emitter>",
    ];
    let known = |extra: &[&'static str]| -> Vec<&'static str> {
        common.iter().chain(extra).copied().collect()
    };
    match o.ty {
        "obj" | "ply" => {
            let f = o.string("filename")?.ok_or_else(|| {
                n.error("expected <string name=\"filename\"> (the mesh file), found none")
            })?;
            s.file = Some(ctx.path(n, "filename", f));
            // Mitsuba's default: smooth normals, computed when the file has none
            s.face_normals = Some(o.boolean("face_normals")?.unwrap_or(false));
            o.ignore(&["flip_tex_coords"]);
            o.finish(
                ctx,
                &known(&["filename", "face_normals", "flip_tex_coords"]),
            )?;
        }
        "rectangle" => {
            s.kind = ShapeType::Quad;
            s.corner = Some([-1.0, -1.0, 0.0]);
            s.edge_u = Some([2.0, 0.0, 0.0]);
            s.edge_v = Some([0.0, 2.0, 0.0]);
            o.finish(ctx, &known(&[]))?;
        }
        "cube" => {
            s.kind = ShapeType::Box;
            s.min = Some([-1.0; 3]);
            s.max = Some([1.0; 3]);
            o.finish(ctx, &known(&[]))?;
        }
        "sphere" | "disk" => {
            let what = o.ty;
            let m = m.unwrap_or(Mat4::IDENTITY);
            let k = similarity(o.find("to_world").unwrap_or(n), &m, what)?;
            let (c, r) = if what == "sphere" {
                let c = o.point("center")?.unwrap_or(Vec3::ZERO);
                let r = o.float("radius")?.unwrap_or(1.0);
                if r.is_nan() || r <= 0.0 {
                    return Err(o
                        .find("radius")
                        .unwrap_or(n)
                        .error(format!("expected a radius > 0, found {r}")));
                }
                (c, r)
            } else {
                (Vec3::ZERO, 1.0)
            };
            s.kind = if what == "sphere" {
                ShapeType::Sphere
            } else {
                ShapeType::Disk
            };
            s.center = Some(m.transform_point3(c).to_array());
            s.radius = Some(r * k);
            if what == "disk" {
                let nm = Mat3::from_mat4(m).inverse().transpose();
                s.normal = Some((nm * Vec3::Z).normalize().to_array());
            }
            s.transform = None;
            if what == "sphere" && flip == Some(true) {
                // a sphere turned inside out: its media swap sides
                if s.emission.is_some() {
                    return Err(o.find("flip_normals").unwrap_or(n).error(
                        "expected no flip_normals on an emitting sphere (hashbeam's \
                         spheres emit outwards; use a mesh)",
                    ));
                }
                std::mem::swap(&mut s.interior, &mut s.exterior);
                s.flip_normals = None;
            }
            let extra: &[&'static str] = if what == "sphere" {
                &["center", "radius"]
            } else {
                &[]
            };
            o.finish(ctx, &known(extra))?;
        }
        other => {
            ctx.unsupported(
                n,
                &format!("the shape `{other}`"),
                "<shape type=\"obj\"> or \"ply\" (a triangle mesh; the shape is left out)",
            )?;
            return Ok(None);
        }
    }
    Ok(Some(s))
}

/// Emitters outside shapes: `point`, `spot`, `directional`, and the environment
/// emitters `constant` and `envmap` (hashbeam's `environment` light).
fn emitter(ctx: &Ctx, n: &Node) -> Result<Option<LightDesc>> {
    let o = Obj::new(n)?;
    let mut l = LightDesc {
        name: n.attr("id").map(str::to_string),
        kind: LightType::Point,
        position: None,
        intensity: None,
        direction: None,
        look_at: None,
        cone_angle: None,
        falloff_start: None,
        irradiance: None,
        radiance: None,
        file: None,
        scale: None,
        transform: None,
        medium: None,
    };
    let m = o.transform("to_world")?;
    match o.ty {
        "point" => {
            l.intensity = Some(triple(o.color(ctx, "intensity")?.unwrap_or([1.0; 3])));
            let p = o.point("position")?;
            if p.is_some() && m.is_some() {
                return Err(n.error("expected either `position` or `to_world`, found both"));
            }
            let p = p.unwrap_or_else(|| m.unwrap_or(Mat4::IDENTITY).transform_point3(Vec3::ZERO));
            l.position = Some(p.to_array());
            o.finish(ctx, &["intensity", "position", "to_world"])?;
        }
        "spot" => {
            l.kind = LightType::Spot;
            l.intensity = Some(triple(o.color(ctx, "intensity")?.unwrap_or([1.0; 3])));
            let cutoff = o.float("cutoff_angle")?.unwrap_or(20.0);
            let beam = o.float("beam_width")?.unwrap_or(cutoff * 0.75);
            let m = m.unwrap_or(Mat4::IDENTITY);
            l.position = Some(m.transform_point3(Vec3::ZERO).to_array());
            l.direction = Some(m.transform_vector3(Vec3::Z).normalize_or_zero().to_array());
            l.cone_angle = Some(cutoff);
            l.falloff_start = Some(beam);
            o.finish(
                ctx,
                &["intensity", "cutoff_angle", "beam_width", "to_world"],
            )?;
        }
        "directional" => {
            l.kind = LightType::Directional;
            l.irradiance = Some(triple(o.color(ctx, "irradiance")?.unwrap_or([1.0; 3])));
            let d = o.point("direction")?;
            if d.is_some() && m.is_some() {
                return Err(n.error("expected either `direction` or `to_world`, found both"));
            }
            let d = d.unwrap_or_else(|| m.unwrap_or(Mat4::IDENTITY).transform_vector3(Vec3::Z));
            l.direction = Some(d.to_array());
            o.finish(ctx, &["irradiance", "direction", "to_world"])?;
        }
        "constant" => {
            l.kind = LightType::Environment;
            if m.is_some() {
                return Err(n.error(
                    "expected no `to_world` on a constant emitter (it looks the same every way)",
                ));
            }
            l.radiance = Some(triple(o.color(ctx, "radiance")?.unwrap_or([1.0; 3])));
            o.finish(ctx, &["radiance"])?;
        }
        "envmap" => {
            l.kind = LightType::Environment;
            let file = o.string("filename")?.ok_or_else(|| {
                n.error("expected <string name=\"filename\"> (a lat-long EXR or HDR image)")
            })?;
            l.file = Some(ctx.path(n, "filename", file));
            l.scale = o.float("scale")?;
            // changes the noise of Mitsuba's sampling only, not the expectation
            let _ = o.boolean("mis_compensation")?;
            l.transform = m.map(|m| matrix_transform(&m));
            o.finish(
                ctx,
                &[
                    "filename",
                    "scale",
                    "to_world",
                    "filter_type",
                    "mis_compensation",
                ],
            )?;
        }
        "area" => {
            return Err(n.error(
                "expected an area emitter inside the <shape> it covers, found it in <scene>",
            ));
        }
        other => {
            ctx.unsupported(
                n,
                &format!("the emitter `{other}`"),
                "<emitter type=\"point\">, \"spot\" or \"directional\" (the emitter is left out)",
            )?;
            return Ok(None);
        }
    }
    Ok(Some(l))
}
