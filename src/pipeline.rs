//! A loaded scene rendered end to end: BVH, integrator, the render driver, and the output files
//! (EXR with layers, PNG beside it, JSON sidecar), shared by `render`, `sweep` and the benches.
//!
//! Exposure (scene::photometry): the EXR stays scene-referred unless `[camera.exposure]` asks
//! for `apply_to_exr`; the PNG preview is scaled by the camera's exposure factor, or, without
//! one, by the automatic preview exposure; the sidecar records both factors.

use crate::accel::{Accel, Ray};
use crate::camera::{CameraRay, PupilCamera};
use crate::error::Result;
use crate::integrator::{Integrator, IntegratorSettings};
use crate::output::{write_exr_layers, write_json, write_png_preview, ExrLayers, Layer};
use crate::raster::Image;
use crate::scene::photometry::{auto_exposure, scaled_image, Exposure};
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

/// Write the EXR (RGB + `layers`), the sRGB PNG beside it and the JSON sidecar, each atomically;
/// the PNG auto-exposed ([`write_render_exposed`] with no exposure).
pub fn write_render(exr: &Path, result: &RenderResult, layers: &[Layer], sidecar: &Value) -> Result<()> {
    write_render_exposed(exr, result, layers, sidecar, None)
}

/// How a render's outputs are exposed (scene::photometry), and what the sidecar says about it.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputExposure {
    /// Factor the EXR's RGB carry relative to the scene-referred values (1 unless
    /// `apply_to_exr`; the variance layer carries its square).
    pub exr_scale: f64,
    /// Factor from the scene-referred values to the PNG's linear values before sRGB encoding.
    pub png_scale: f64,
    /// The sidecar entries `exposure` and `png_exposure`.
    pub sidecar: Value,
}

/// Decide the exposure of a render's outputs: `[camera.exposure]` when given (PNG scaled by its
/// factor; the EXR too only with `apply_to_exr`), otherwise the automatic preview exposure of
/// the mean image for the PNG and an unscaled EXR.
pub fn output_exposure(image: &Image, exposure: Option<&Exposure>) -> OutputExposure {
    match exposure {
        Some(e) => {
            let s = e.scale();
            OutputExposure {
                exr_scale: if e.apply_to_exr { s } else { 1.0 },
                png_scale: s,
                sidecar: json!({
                    "exposure": {
                        "ev100": e.ev100, "iso": e.iso, "shutter_s": e.shutter_s, "f_number": e.f_number,
                        "scale": s, "apply_to_exr": e.apply_to_exr,
                        "relation": "scale = 683 / (1.2 * 2^EV100), EV100 = log2(N^2 / t * 100 / ISO) (ISO 12232 saturation, q = 0.65)",
                    },
                    "exr_scale": if e.apply_to_exr { s } else { 1.0 },
                    "png_exposure": { "mode": "manual", "scale": s },
                }),
            }
        }
        None => {
            let a = auto_exposure(image);
            OutputExposure {
                exr_scale: 1.0,
                png_scale: a.scale,
                sidecar: json!({
                    "exposure": null,
                    "exr_scale": 1.0,
                    "png_exposure": {
                        "mode": "auto", "scale": a.scale,
                        "rule": "99th-percentile Rec.709 luminance of the linear image maps to 0.9 (scale 1 if it is 0)",
                        "percentile_luminance": a.percentile_luminance,
                    },
                }),
            }
        }
    }
}

/// [`write_render`] with an explicit exposure (`None`: auto-exposed PNG). The sidecar gets the
/// `exposure`, `exr_scale`, `png_exposure` and `radiometric_units` entries of [`output_exposure`]
/// (when `sidecar` is a JSON object).
pub fn write_render_exposed(exr: &Path, result: &RenderResult, layers: &[Layer], sidecar: &Value, exposure: Option<&Exposure>) -> Result<()> {
    if let Some(dir) = exr.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| crate::error::Error::io(dir, e))?;
    }
    let (png, json_path) = sibling_paths(exr);
    let mut out = ExrLayers::from_film(&result.film, layers);
    let ex = output_exposure(&out.rgb, exposure);
    if ex.exr_scale != 1.0 {
        out.rgb = scaled_image(&out.rgb, ex.exr_scale);
        if let Some(v) = &out.variance {
            out.variance = Some(scaled_image(v, ex.exr_scale * ex.exr_scale));
        }
    }
    write_exr_layers(exr, &out)?;
    // The PNG's factor is relative to the scene-referred values; the EXR image may already carry
    // exr_scale of it.
    write_png_preview(&png, &out.rgb, ex.png_scale / ex.exr_scale)?;
    let mut sidecar = sidecar.clone();
    if let (Some(obj), Value::Object(extra)) = (sidecar.as_object_mut(), ex.sidecar) {
        obj.extend(extra);
        obj.insert(
            "radiometric_units".into(),
            json!("linear Rec.709 RGB radiance in W/(m^2 sr) (photometric glTF lights divided by 683 lm/W on load), times exr_scale"),
        );
    }
    write_json(&json_path, &sidecar)
}
