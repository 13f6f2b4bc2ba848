//! Mitsuba 3 XML scenes: a subset of Mitsuba's scene format mapped onto hashbeam's own
//! scene description ([`super::desc::SceneDesc`]), which then goes through the normal
//! validation and build (there is one scene builder).
//!
//! * `parse`: the XML (with `roxmltree`), `<default>` parameters and `-D` overrides,
//!   `$name` substitution, `<include>`;
//! * `transform`: `<transform>` (`translate`, `rotate`, `scale`, `matrix`, `lookat`)
//!   in Mitsuba's order;
//! * `export`: the reverse direction, a JSON scene written as Mitsuba XML
//!   ([`export_mitsuba`]);
//! * `elements`: integrators, sensor, film, filter, sampler, shapes, BSDFs, emitters,
//!   media and phase functions.
//!
//! The mapping, element by element, with the conventions that differ, is the table in
//! `scenes/README.md` ("Mitsuba 3 scenes"). Anything outside the subset is an error that
//! names the file, the line and column, the element and the nearest supported
//! alternative; with [`LoadOptions::lenient`] the nearest supported element is used
//! instead, and each substitution is reported as one warning.
//!
//! ```
//! use hashbeam::scene::{LoadOptions, Scene};
//! let opts = LoadOptions { defines: vec![("res".into(), "32".into())], lenient: false };
//! let (scene, warnings) = Scene::load_with("scenes/mitsuba/cbox.xml".as_ref(), &opts).unwrap();
//! assert_eq!((scene.camera.width, scene.camera.height), (32, 32));
//! assert!(warnings.is_empty());
//! ```

pub(crate) mod elements;
pub mod export;
pub(crate) mod parse;
pub(crate) mod transform;

pub use export::{Exported, export_mitsuba};

use super::desc::SceneDesc;
use crate::error::Result;
use std::path::Path;

/// How a scene file is read: `-D` parameters and leniency (Mitsuba XML only).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LoadOptions {
    /// `-D name=value`: overrides the scene's `<default name=... value=...>` (later
    /// ones win).
    pub defines: Vec<(String, String)>,
    /// Substitute the nearest supported element for an unsupported one (one warning
    /// each) instead of failing.
    pub lenient: bool,
}

/// A Mitsuba scene translated, with the warnings of the translation (substitutions in
/// lenient mode, ignored parameters).
pub(crate) struct Imported {
    pub desc: SceneDesc,
    pub warnings: Vec<String>,
    /// Files the scene reads (included scenes, meshes, volumes): the element that names
    /// it, the path as written and resolved.
    pub files: Vec<(String, String, std::path::PathBuf)>,
}

/// Whether `path` is read as Mitsuba XML: by the extension `.xml`, or (for any other
/// extension) by a first non-blank character `<`.
pub fn is_mitsuba(path: &Path, text: &str) -> bool {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("xml"))
    {
        return true;
    }
    text.trim_start_matches('\u{feff}')
        .trim_start()
        .starts_with('<')
}

/// Reads a Mitsuba XML scene into a scene description.
pub(crate) fn import(path: &Path, opts: &LoadOptions) -> Result<Imported> {
    let (root, includes) = parse::load(path, opts)?;
    let mut imported = elements::scene(&root, opts.lenient)?;
    let included = includes
        .into_iter()
        .map(|(written, p)| ("<include filename>".to_string(), written, p));
    imported.files.splice(0..0, included);
    Ok(imported)
}
