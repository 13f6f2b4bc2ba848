//! The files a scene references and the scene's digest, for checkpoints
//! ([`crate::film::checkpoint`]): a continuation or merge must come from the same scene
//! file and the same meshes and volumes, byte for byte.

use super::LoadOptions;
use super::build::Ctx;
use crate::error::{Error, Result};
use crate::film::checkpoint::{SceneDigest, file_digest};
use std::path::{Path, PathBuf};

/// A file named by a scene.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReferencedFile {
    /// The field that names it, e.g. `shapes[3].file`.
    pub field: String,
    /// The path as written in the scene.
    pub written: String,
    /// The path resolved against the scene file's directory.
    pub path: PathBuf,
}

/// The files the scene file `path` references (OBJ meshes of `shapes[i].file`, OpenVDB
/// volumes of `media[i].file`, environment images of `lights[i].file`), in the order of
/// the file, each written path once. Only
/// the JSON is read (not the meshes or volumes, nor is the scene validated).
///
/// ```
/// let files = hashbeam::scene::referenced_files("scenes/smoke.json".as_ref()).unwrap();
/// assert!(files.iter().any(|f| f.written.ends_with(".vdb")));
/// ```
///
/// # Errors
/// As [`super::Scene::load`] for reading and parsing the JSON.
pub fn referenced_files(path: &Path) -> Result<Vec<ReferencedFile>> {
    referenced_files_with(path, &LoadOptions::default())
}

/// [`referenced_files`] for a scene read with `opts`: for a Mitsuba XML scene, the
/// files it names (`<include>`d scenes, meshes, volumes), with the `-D` parameters
/// applied.
///
/// # Errors
/// As [`referenced_files`]; for Mitsuba XML, as the import.
pub fn referenced_files_with(path: &Path, opts: &LoadOptions) -> Result<Vec<ReferencedFile>> {
    let text = super::read_text(path)?;
    if super::mitsuba::is_mitsuba(path, &text) {
        let imp = super::mitsuba::import(path, opts)?;
        let mut out: Vec<ReferencedFile> = Vec::new();
        for (field, written, resolved) in imp.files {
            if !out.iter().any(|f| f.path == resolved) {
                out.push(ReferencedFile {
                    field,
                    written,
                    path: resolved,
                });
            }
        }
        return Ok(out);
    }
    let desc = super::parse(&text, path)?;
    let dir = path.parent().unwrap_or(Path::new(""));
    let ctx = Ctx { file: path, dir };
    let named = desc
        .shapes
        .iter()
        .enumerate()
        .filter_map(|(i, s)| Some((format!("shapes[{i}].file"), s.file.clone()?)))
        .chain(
            desc.media
                .iter()
                .enumerate()
                .filter_map(|(i, m)| Some((format!("media[{i}].file"), m.file.clone()?))),
        )
        .chain(
            desc.lights
                .iter()
                .enumerate()
                .filter_map(|(i, l)| Some((format!("lights[{i}].file"), l.file.clone()?))),
        );
    let mut out: Vec<ReferencedFile> = Vec::new();
    for (field, written) in named {
        if out.iter().any(|f| f.written == written) {
            continue;
        }
        out.push(ReferencedFile {
            field,
            path: ctx.resolve(&written),
            written,
        });
    }
    Ok(out)
}

/// The digest of the scene file `path` (recorded under `path` as given) and of every
/// file it references ([`referenced_files`], recorded under the path as written in the
/// scene): SHA-256 of each file's bytes.
///
/// ```
/// let d = hashbeam::scene::scene_digest("scenes/smoke.json".as_ref()).unwrap();
/// assert_eq!(d.scene.0, "scenes/smoke.json");
/// assert_eq!(d.scene.1.len(), 64);
/// ```
///
/// # Errors
/// As [`referenced_files`]; [`Error::Within`] naming the scene and the field when a
/// referenced file cannot be read.
pub fn scene_digest(path: &Path) -> Result<SceneDigest> {
    scene_digest_with(path, &LoadOptions::default())
}

/// [`scene_digest`] for a scene read with `opts` ([`referenced_files_with`]).
///
/// # Errors
/// As [`scene_digest`].
pub fn scene_digest_with(path: &Path, opts: &LoadOptions) -> Result<SceneDigest> {
    let files = referenced_files_with(path, opts)?;
    let scene = (path.display().to_string(), file_digest(path)?);
    let mut inputs = Vec::with_capacity(files.len());
    for f in files {
        let d = file_digest(&f.path).map_err(|e| Error::Within {
            file: path.to_path_buf(),
            field: f.field.clone(),
            source: Box::new(e),
        })?;
        inputs.push((f.written, d));
    }
    Ok(SceneDigest { scene, inputs })
}
