//! The crate's error type. Every error a user can cause names the file, the place in it
//! (line/column, field path or byte offset), what was expected and what was found.

use std::path::PathBuf;

/// Result alias for the crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Errors a user of the library or the CLI can cause.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// A text file has a syntax or type error at a known position.
    #[error("{}:{line}:{column}: {msg}", file.display())]
    Syntax {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What went wrong (expected / found).
        msg: String,
    },
    /// A value is out of range or inconsistent with the rest of the input.
    #[error("{}: field `{field}`: expected {expected}, found {found}", file.display())]
    Invalid {
        /// The file (empty when the input came from code, not a file).
        file: PathBuf,
        /// Path of the field, e.g. `media[2].sigma_s`.
        field: String,
        /// What is allowed.
        expected: String,
        /// What was given.
        found: String,
    },
    /// A binary file is malformed (truncated, wrong type, absurd size).
    #[error("{}: {what}", file.display())]
    Format {
        /// The file.
        file: PathBuf,
        /// What is wrong, with the byte offset or element where it was found.
        what: String,
    },
    /// An error in a file referenced by a field of another file (an OBJ or VDB named by
    /// a scene), with the field that referenced it.
    #[error("{}: field `{field}`: {source}", file.display())]
    Within {
        /// The referencing file (the scene).
        file: PathBuf,
        /// Path of the referencing field, e.g. `shapes[3].file`.
        field: String,
        /// The error in the referenced file.
        #[source]
        source: Box<Error>,
    },
    /// A file does not fit with the others it is used with: a checkpoint of another
    /// render (scene, setting, seed named), of another image size, or holding passes
    /// another part holds too.
    #[error("{}: {what}", file.display())]
    Incompatible {
        /// The file.
        file: PathBuf,
        /// Every difference, named.
        what: String,
    },
    /// Input handed to a photon-sphere index is unusable.
    #[error(transparent)]
    Index(#[from] crate::index::IndexError),
    /// A library option is out of range: `field` is the option's path in its struct
    /// (`photons`, `run.passes`, `radius.r_max`, ...); the command line reports the flag
    /// that sets it instead ([`Error::Argument`]).
    #[error("setting `{field}`: expected {expected}, found {found}")]
    Setting {
        /// The option's field path.
        field: String,
        /// What is allowed.
        expected: String,
        /// What was given.
        found: String,
    },
    /// A command-line argument is out of range.
    #[error("argument `{arg}`: expected {expected}, found {found}")]
    Argument {
        /// The argument's name.
        arg: String,
        /// What is allowed.
        expected: String,
        /// What was given.
        found: String,
    },
}

impl Error {
    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(
        file: impl Into<PathBuf>,
        field: impl Into<String>,
        expected: impl Into<String>,
        found: impl std::fmt::Display,
    ) -> Self {
        Error::Invalid {
            file: file.into(),
            field: field.into(),
            expected: expected.into(),
            found: found.to_string(),
        }
    }

    /// Shorthand for [`Error::Format`].
    pub fn format(file: impl Into<PathBuf>, what: impl Into<String>) -> Self {
        Error::Format {
            file: file.into(),
            what: what.into(),
        }
    }
}

impl Error {
    /// Places an [`Error::Invalid`] raised by a constructor (which knows only its own field
    /// names) in the caller's input: sets the file when the error has none, and prefixes
    /// the field path, e.g. `sigma_s` in `media[2]` becomes `media[2].sigma_s`. Other
    /// variants pass through unchanged.
    pub fn in_field(self, file: impl Into<PathBuf>, prefix: &str) -> Error {
        match self {
            Error::Invalid {
                file: f,
                field,
                expected,
                found,
            } => Error::Invalid {
                file: if f.as_os_str().is_empty() {
                    file.into()
                } else {
                    f
                },
                field: match (prefix.is_empty(), field.is_empty()) {
                    (true, _) => field,
                    (false, true) => prefix.to_string(),
                    (false, false) => format!("{prefix}.{field}"),
                },
                expected,
                found,
            },
            other => other,
        }
    }
}
