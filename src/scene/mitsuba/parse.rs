//! Reading Mitsuba XML: the files (with `roxmltree`, which gives every element's line
//! and column), `<default>` parameters, `$name` substitution and `<include>`, into a tree
//! of [`Node`]s that carry their file and position.

use super::LoadOptions;
use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Deepest chain of `<include>`s (a guard against a file including itself).
const MAX_INCLUDE_DEPTH: usize = 16;

/// An XML element after substitution, with where it was written.
#[derive(Clone, Debug)]
pub(crate) struct Node {
    /// Element name (`shape`, `float`, ...).
    pub tag: String,
    /// Attributes in file order, `$name` parameters substituted.
    pub attrs: Vec<(String, String)>,
    /// Child elements (comments and text dropped; includes spliced in).
    pub children: Vec<Node>,
    /// The file it is in.
    pub file: Arc<PathBuf>,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
}

impl Node {
    /// The value of attribute `k`.
    pub fn attr(&self, k: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(n, _)| n == k)
            .map(|(_, v)| v.as_str())
    }

    /// How messages name the element: `<shape type="sphere" id="ball">`.
    pub fn label(&self) -> String {
        let mut s = format!("<{}", self.tag);
        for k in ["type", "name", "id"] {
            if let Some(v) = self.attr(k) {
                s.push_str(&format!(" {k}=\"{v}\""));
            }
        }
        s.push('>');
        s
    }

    /// An error at this element: `file:line:column: <label>: msg`.
    pub fn error(&self, msg: impl std::fmt::Display) -> Error {
        Error::Syntax {
            file: self.file.to_path_buf(),
            line: self.line,
            column: self.column,
            msg: format!("{}: {msg}", self.label()),
        }
    }

    /// The directory relative paths in this element resolve against.
    pub fn dir(&self) -> &Path {
        self.file.parent().unwrap_or(Path::new(""))
    }
}

/// Reads the scene file `path` and everything it includes into one `<scene>` node; also
/// returns the included files (as written, and resolved).
pub(crate) fn load(path: &Path, opts: &LoadOptions) -> Result<(Node, Vec<(String, PathBuf)>)> {
    let mut params: Vec<(String, String)> = Vec::new();
    for (k, v) in &opts.defines {
        if !is_param_name(k) {
            return Err(Error::Argument {
                arg: "-D".into(),
                expected: "name=value with a name of letters, digits and `_`".into(),
                found: format!("{k}={v}"),
            });
        }
        params.retain(|(n, _)| n != k);
        params.push((k.clone(), v.clone()));
    }
    let mut includes = Vec::new();
    let root = load_file(path, &mut params, 0, None, &mut includes)?;
    Ok((root, includes))
}

fn is_param_name(k: &str) -> bool {
    !k.is_empty() && k.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// One file: its `<scene>` root with defaults applied and includes spliced in.
fn load_file(
    path: &Path,
    params: &mut Vec<(String, String)>,
    depth: usize,
    from: Option<&Node>,
    includes: &mut Vec<(String, PathBuf)>,
) -> Result<Node> {
    let text = std::fs::read_to_string(path).map_err(|e| match from {
        Some(inc) => inc.error(format!("cannot read the included file: {e}")),
        None => Error::io(path, e),
    })?;
    let file = Arc::new(path.to_path_buf());
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let doc = roxmltree::Document::parse(text).map_err(|e| {
        let p = e.pos();
        Error::Syntax {
            file: path.to_path_buf(),
            line: p.row as usize,
            column: p.col as usize,
            msg: format!("XML syntax: {e}"),
        }
    })?;
    let root = doc.root_element();
    let pos = |n: roxmltree::Node| {
        let p = doc.text_pos_at(n.range().start);
        (p.row as usize, p.col as usize)
    };
    if root.tag_name().name() != "scene" {
        let (line, column) = pos(root);
        return Err(Error::Syntax {
            file: path.to_path_buf(),
            line,
            column,
            msg: format!(
                "expected the root element <scene version=\"3.0.0\"> of a Mitsuba 3 scene, \
                 found <{}>",
                root.tag_name().name()
            ),
        });
    }
    // defaults first (document order; -D and earlier files win)
    for c in root.children().filter(|c| c.is_element()) {
        if c.tag_name().name() != "default" {
            continue;
        }
        let (line, column) = pos(c);
        let at = |msg: String| Error::Syntax {
            file: path.to_path_buf(),
            line,
            column,
            msg: format!("<default>: {msg}"),
        };
        let (Some(name), Some(value)) = (c.attribute("name"), c.attribute("value")) else {
            return Err(at(
                "expected the attributes `name` and `value`, found fewer".into(),
            ));
        };
        if !is_param_name(name) {
            return Err(at(format!(
                "expected a parameter name of letters, digits and `_`, found `{name}`"
            )));
        }
        if !params.iter().any(|(n, _)| n == name) {
            params.push((name.to_string(), value.to_string()));
        }
    }
    let mut scene = convert(root, &doc, &file, params)?;
    let mut children = Vec::new();
    for c in std::mem::take(&mut scene.children) {
        match c.tag.as_str() {
            "default" => {}
            "include" => {
                if depth + 1 > MAX_INCLUDE_DEPTH {
                    return Err(c.error(format!(
                        "expected includes nested at most {MAX_INCLUDE_DEPTH} deep (does a \
                         file include itself?), found deeper"
                    )));
                }
                let Some(f) = c.attr("filename") else {
                    return Err(c.error("expected a `filename` attribute, found none"));
                };
                let inc = c.dir().join(f);
                includes.push((f.to_string(), inc.clone()));
                let sub = load_file(&inc, params, depth + 1, Some(&c), includes)?;
                children.extend(sub.children);
            }
            _ => children.push(c),
        }
    }
    scene.children = children;
    Ok(scene)
}

fn convert(
    n: roxmltree::Node,
    doc: &roxmltree::Document,
    file: &Arc<PathBuf>,
    params: &[(String, String)],
) -> Result<Node> {
    let p = doc.text_pos_at(n.range().start);
    let mut node = Node {
        tag: n.tag_name().name().to_string(),
        attrs: Vec::new(),
        children: Vec::new(),
        file: file.clone(),
        line: p.row as usize,
        column: p.col as usize,
    };
    for a in n.attributes() {
        let v = substitute(a.value(), params).map_err(|name| {
            node.error(format!(
                "attribute `{}`: expected a defined parameter, found `${name}` (define it \
                 with <default name=\"{name}\" value=\"...\"/> or -D {name}=value)",
                a.name()
            ))
        })?;
        node.attrs.push((a.name().to_string(), v));
    }
    for c in n.children().filter(|c| c.is_element()) {
        if c.tag_name().name() == "default" && n.parent_element().is_some() {
            let child = convert(c, doc, file, params)?;
            return Err(
                child.error("expected <default> only directly inside <scene>, found it nested")
            );
        }
        node.children.push(convert(c, doc, file, params)?);
    }
    Ok(node)
}

/// Replaces every `$name` (letters, digits, `_`) by its parameter's value; `Err(name)`
/// for an undefined one. A `$` not followed by a name stays.
fn substitute(v: &str, params: &[(String, String)]) -> std::result::Result<String, String> {
    if !v.contains('$') {
        return Ok(v.to_string());
    }
    let mut out = String::with_capacity(v.len());
    let mut rest = v;
    while let Some(i) = rest.find('$') {
        out.push_str(&rest[..i]);
        let after = &rest[i + 1..];
        let len = after
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(after.len());
        if len == 0 {
            out.push('$');
            rest = after;
            continue;
        }
        let name = &after[..len];
        match params.iter().find(|(n, _)| n == name) {
            Some((_, val)) => out.push_str(val),
            None => return Err(name.to_string()),
        }
        rest = &after[len..];
    }
    out.push_str(rest);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::substitute;

    #[test]
    fn substitution_replaces_whole_names_only() {
        let p = vec![
            ("spp".to_string(), "16".to_string()),
            ("s".to_string(), "X".to_string()),
        ];
        assert_eq!(substitute("$spp", &p).unwrap(), "16");
        assert_eq!(substitute("a $s b $spp", &p).unwrap(), "a X b 16");
        assert_eq!(substitute("cost $ 5", &p).unwrap(), "cost $ 5");
        assert_eq!(substitute("$nope", &p).unwrap_err(), "nope");
    }
}
