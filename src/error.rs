//! The library's one error type.
//!
//! Every message names what was wrong (file, key, value) so that a user can fix the input
//! without reading our code. `anyhow` is used only in `main.rs`.

use std::path::PathBuf;

/// Errors from every part of the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter has an impossible or non-finite value: `key` names it (e.g. `lens.focal_length_mm`).
    #[error("invalid value for `{key}`: {value} ({reason})")]
    InvalidParameter { key: String, value: String, reason: String },

    /// A required key is absent from a request, scene or prescription.
    #[error("missing key `{key}`{}", context_suffix(.context))]
    MissingKey { key: String, context: String },

    /// The geometry has no answer (e.g. a ray parallel to the sensor, a singular collineation).
    #[error("singular geometry: {0}")]
    Singular(String),

    /// A file could not be read or written.
    #[error("{}: {source}", .path.display())]
    Io { path: PathBuf, #[source] source: std::io::Error },

    /// A file was read but its contents are malformed.
    #[error("{}: {message}", .path.display())]
    Parse { path: PathBuf, message: String },

    /// A feature of an input file that tiltlens does not support (named precisely).
    #[error("{}: unsupported: {message}", .path.display())]
    Unsupported { path: PathBuf, message: String },

    /// A dataset directory whose contents disagree with the run that would extend it.
    #[error("{}: {message}", .dir.display())]
    DatasetMismatch { dir: PathBuf, message: String },

    /// A numerical solver failed to converge or bracket a root.
    #[error("solver failed: {0}")]
    Solver(String),
}

fn context_suffix(c: &str) -> String {
    if c.is_empty() { String::new() } else { format!(" in {c}") }
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn invalid(key: impl Into<String>, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Error::InvalidParameter { key: key.into(), value: value.to_string(), reason: reason.into() }
    }
    pub fn missing(key: impl Into<String>, context: impl Into<String>) -> Self {
        Error::MissingKey { key: key.into(), context: context.into() }
    }
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
    pub fn parse(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Parse { path: path.into(), message: message.into() }
    }
    pub fn unsupported(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Unsupported { path: path.into(), message: message.into() }
    }
}

/// Check that `v` is finite, naming `key` otherwise.
pub fn finite(key: &str, v: f64) -> Result<f64> {
    if v.is_finite() { Ok(v) } else { Err(Error::invalid(key, v, "must be a finite number")) }
}
