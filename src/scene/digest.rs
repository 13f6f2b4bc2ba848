//! The files a scene references and the scene's digest, for checkpoints
//! ([`crate::film::checkpoint`]): a continuation or merge must come from the same scene
//! file and the same meshes and volumes, byte for byte.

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
    let text = super::read_text(path)?;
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
    let files = referenced_files(path)?;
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
