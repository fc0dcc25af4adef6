//! A loaded scene rendered end to end: BVH, integrator, the render driver, and the output files
//! (EXR with layers, PNG beside it, JSON sidecar), shared by `render`, `sweep` and the benches;
//! and [`render_file`], the whole `tiltlens render` command as a library call.
//!
//! Exposure (scene::photometry): the EXR stays scene-referred unless `[camera.exposure]` asks
//! for `apply_to_exr`; the PNG preview is scaled by the camera's exposure factor, or, without
//! one, by the automatic preview exposure; the sidecar records both factors.

use crate::accel::{Accel, Ray};
use crate::camera::{CameraRay, PupilCamera};
use crate::error::Result;
use crate::integrator::Integrator;
use crate::output::{write_exr_layers, write_json, write_png_preview, ExrLayers, Layer};
use crate::raster::Image;
use crate::scene::photometry::{auto_exposure, scaled_image, Exposure};
use crate::render::RenderResult;
use crate::settings::{OverrideNames, RenderConfig, RenderOverrides};
use crate::scene::Scene;
use serde_json::{json, Value};
use std::path::{Path, PathBuf};

/// The camera ray in the BVH's f32 precision. Its origin is a pupil point, never on a surface,
/// so no self-intersection offset is needed.
#[inline(always)]
pub(crate) fn accel_ray(r: &CameraRay) -> Ray {
    Ray::new(r.origin.as_vec3(), r.direction.as_vec3())
}

/// Render `scene` (whose BVH is `accel`) through `camera` with `config` (validated here), with a
/// progress bar on stderr when `progress`. `config.output` is not used: the caller writes.
pub fn render_scene(scene: &Scene, accel: &Accel, camera: &PupilCamera, config: &RenderConfig, progress: bool) -> Result<RenderResult> {
    render_scene_into(None, scene, accel, camera, config, progress)
}

/// [`render_scene`] into the film of an earlier render ([`crate::render::render_into`]).
pub fn render_scene_into(film: Option<crate::film::Film>, scene: &Scene, accel: &Accel, camera: &PupilCamera, config: &RenderConfig, progress: bool) -> Result<RenderResult> {
    config.validate()?;
    let integrator = Integrator::new(scene, accel, config.integrator);
    // The camera's depth probe (through-focus diffraction): the first surface the chief ray
    // sees, through alpha-masked texels as camera rays go (the closest triangle without alpha).
    let probe = |o: glam::DVec3, d: glam::DVec3| integrator.first_visible_distance(&Ray::new(o.as_vec3(), d.as_vec3())).map(|t| t as f64);
    // The integrator itself, not a closure around it: its `li` is then inlined into the render
    // loop (crate::render::SampleLi), `integrator.li(&accel_ray(ray), ..)` as before.
    crate::render::render_into(film, camera, &config.driver, progress, &integrator, probe)
}

/// What `tiltlens render` is asked to do ([`render_file`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RenderRequest {
    /// Scene file (.toml) or model (.gltf, .glb, .obj).
    pub input: PathBuf,
    /// Output EXR (its extension becomes `.exr`); default: the scene's `[output] path`, or
    /// `out/<model name>.exr` for a model.
    pub output: Option<PathBuf>,
    /// Replacements of the scene's `[render]` values (errors name their flags, `--spp`).
    pub overrides: RenderOverrides,
    /// Image size for a model rendered without a scene file (`None`: 640 wide, the camera's
    /// aspect; see [`crate::scene::description::load_model_as_scene`]).
    pub model_width_px: Option<u32>,
    pub model_height_px: Option<u32>,
    /// Overwrite an existing output file even if tiltlens did not write it.
    pub force: bool,
    /// Progress messages and the progress bar on stderr.
    pub progress: bool,
}

/// What [`render_file`] wrote.
#[derive(Clone, Debug)]
pub struct RenderFileReport {
    /// The EXR; the PNG and JSON sidecar are beside it ([`sibling_paths`]).
    pub exr: PathBuf,
    /// The configuration rendered with (after overrides).
    pub config: RenderConfig,
    pub result: RenderResult,
}

/// Whether `input` is a scene file (`.toml`) rather than a model.
pub(crate) fn is_scene_file(input: &Path) -> bool {
    input.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("toml"))
}

/// `tiltlens render`: load a scene file or a model, apply the overrides, build the BVH, render,
/// and write the EXR, PNG and sidecar. Nothing is written when anything fails before the render
/// ends; an existing output that tiltlens did not write is refused unless `force`.
pub fn render_file(req: &RenderRequest) -> Result<RenderFileReport> {
    use crate::scene::description as d;
    let say = |m: String| {
        if req.progress {
            eprintln!("{m}");
        }
    };
    if let Some(o) = &req.output {
        // Fail before loading anything when the output may not be written.
        crate::output::check_overwrite(&o.with_extension("exr"), req.force)?;
    }
    say(format!("render: loading {}", req.input.display()));
    let scene_file = is_scene_file(&req.input);
    let ls = if scene_file {
        d::load_scene_file(&req.input)?
    } else {
        d::load_model_as_scene(&req.input, req.model_width_px.unwrap_or(0), req.model_height_px.unwrap_or(0))?
    };
    let config = req.overrides.apply(&ls.render, OverrideNames::Flags)?;
    let exr = match &req.output {
        Some(o) => o.with_extension("exr"),
        None if scene_file => config.output.path.clone(),
        None => PathBuf::from("out").join(req.input.file_stem().unwrap_or_default()).with_extension("exr"),
    };
    crate::output::check_overwrite(&exr, req.force)?;
    say(format!("render: building the BVH over {} triangles", ls.scene.triangles.len()));
    let accel = Accel::build(&ls.scene)?;
    let dropped = accel.dropped_triangles();
    if dropped.degenerate + dropped.duplicate > 0 {
        say(format!("tiltlens: left out of the BVH: {} zero-area and {} duplicate triangles", dropped.degenerate, dropped.duplicate));
    }
    let result = render_scene(&ls.scene, &accel, &ls.camera, &config, req.progress)?;
    let sidecar = json!({
        "software": { "name": "tiltlens", "version": env!("CARGO_PKG_VERSION") },
        "input": req.input.display().to_string(),
        "camera": ls.camera_desc,
        "render_settings": config,
        "result": render_summary(&result),
        "triangles": { "scene": accel.triangle_count(), "dropped": dropped },
        "exr_channels": "R,G,B (+ Z: depth mm, P.x/P.y/P.z, N.x/N.y/N.z, variance.R/G/B when requested)",
    });
    write_render_exposed(&exr, &result, &config.output.layers, &sidecar, ls.exposure.as_ref())?;
    Ok(RenderFileReport { exr, config, result })
}

/// The PNG and JSON paths that go beside an EXR: `x.exr` → `x.png`, `x.json`.
pub(crate) fn sibling_paths(exr: &Path) -> (PathBuf, PathBuf) {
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
