//! Lens prescriptions and the sequential ray tracer (ground truth for the model).
//! PLACEHOLDER: the prescription helper replaces this file.

use crate::error::{Error, Result};
use crate::optics::PupilLens;
use std::path::Path;

/// Load a prescription file (TOML or pbrt lens format) and return its paraxial pupil lens,
/// with the pivot at the first surface vertex.
pub fn load_pupil_lens(path: &Path) -> Result<PupilLens> {
    Err(Error::unsupported(path, "prescription loading is not implemented yet"))
}
