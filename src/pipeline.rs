//! A loaded scene rendered end to end: BVH, integrator, the render driver, and the output files
//! (EXR with layers, PNG beside it, JSON sidecar), shared by `render`, `sweep` and the benches.

use crate::accel::{Accel, Ray};
use crate::camera::{CameraRay, PupilCamera};
use crate::error::Result;
use crate::integrator::{Integrator, IntegratorSettings};
use crate::output::{write_exr, write_json, write_png_srgb, Layer};
use crate::render::{render, RenderOptions, RenderResult};
use crate::scene::description::RenderSettings;
use crate::scene::Scene;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The camera ray in the BVH's f32 precision. Its origin is a pupil point, never on a surface,
/// so no self-intersection offset is needed.
pub fn accel_ray(r: &CameraRay) -> Ray {
    Ray::new(r.origin.as_vec3(), r.direction.as_vec3())
}

/// Render options from a scene's `[render]` table.
pub fn render_options(settings: &RenderSettings, progress: bool) -> RenderOptions {
    RenderOptions {
        spp: settings.spp,
        time_budget_s: settings.time_budget_s,
        target_relative_error: settings.target_relative_error,
        seed: settings.seed,
        threads: settings.threads,
        sampler: settings.sampler,
        progress,
    }
}

pub fn integrator_settings(settings: &RenderSettings) -> IntegratorSettings {
    IntegratorSettings { max_depth: settings.max_depth, russian_roulette_depth: settings.russian_roulette_depth }
}

/// Render `scene` (whose BVH is `accel`) through `camera`.
pub fn render_scene(scene: &Scene, accel: &Accel, camera: &PupilCamera, settings: &RenderSettings, progress: bool) -> Result<RenderResult> {
    let integrator = Integrator::new(scene, accel, integrator_settings(settings));
    render(camera, &render_options(settings, progress), |ray, sampler| integrator.li(&accel_ray(ray), sampler))
}

/// The PNG and JSON paths that go beside an EXR: `x.exr` → `x.png`, `x.json`.
pub fn sibling_paths(exr: &Path) -> (PathBuf, PathBuf) {
    (exr.with_extension("png"), exr.with_extension("json"))
}

/// What a sidecar says about a render (merged into the caller's own description).
pub fn render_summary(result: &RenderResult) -> Value {
    json!({
        "spp": result.spp_taken,
        "passes": result.passes,
        "elapsed_s": result.elapsed_s,
        "estimated_relative_error": result.estimated_relative_error,
        "stop_reason": result.stop_reason,
        "vignetted_samples": result.vignetted_samples,
        "invalid_samples": result.invalid_samples,
        "threads": result.threads,
    })
}

/// Write the EXR (RGB + `layers`), the sRGB PNG beside it and the JSON sidecar, each atomically.
pub fn write_render(exr: &Path, result: &RenderResult, layers: &[Layer], sidecar: &Value) -> Result<()> {
    if let Some(dir) = exr.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| crate::error::Error::io(dir, e))?;
    }
    let (png, json_path) = sibling_paths(exr);
    write_exr(exr, &result.film, layers)?;
    write_png_srgb(&png, &result.film.mean_image())?;
    write_json(&json_path, sidecar)
}
