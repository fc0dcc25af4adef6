//! `tiltlens._native`: the PyO3 extension behind the `tiltlens` Python package (python/tiltlens/).
//!
//! Why it exists: researchers drive renders, sweeps and fusion from notebooks (issue 14). The
//! extension is deliberately thin — every image, sweep, fusion and optics number comes from the
//! library's own entry points (`pipeline::render_scene`, `sweep::plan_sweep`, `fusion::*`,
//! `optics_json::*`), so Python and the command line give the same bytes. Arrays cross the boundary as
//! native-endian `bytes` of f32 (row-major, row 0 at the top) that the Python side wraps with
//! `numpy.frombuffer`; structured data crosses as JSON text (exact: both sides print and parse
//! f64 with shortest round-trip representations).
//!
//! Every library error is raised as `tiltlens.SceneError` with the library's message (which names
//! the file, key and value). Long work (loading, BVH, rendering, sweeps, fusion) runs with the GIL
//! released.

mod cli;

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyRuntimeError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tiltlens::accel::Accel;
use tiltlens::output::{ExrLayers, Layer};
use tiltlens::raster::Image;
use tiltlens::scene::description::{build_camera, load_scene_file, load_scene_text, LoadedScene, PoseDesc};
use tiltlens::settings::{OverrideNames, RenderOverrides};

create_exception!(
    _native,
    SceneError,
    PyException,
    "An error from the tiltlens library (bad scene key or value, unreadable file, bad request); the message names the file, key and value."
);

fn err(e: tiltlens::Error) -> PyErr {
    SceneError::new_err(e.to_string())
}

/// An error about a pose key named without its table (`tilt_x_deg`), renamed into the scene's
/// key (`camera.lens.tilt_x_deg`) for the property that set it.
fn keyed(prefix: &str) -> impl Fn(tiltlens::Error) -> PyErr + '_ {
    move |e| match e {
        tiltlens::Error::InvalidParameter { key, value, reason } if !key.starts_with(prefix) => {
            err(tiltlens::Error::InvalidParameter { key: format!("{prefix}.{key}"), value, reason })
        }
        other => err(other),
    }
}

fn json_err(what: &str, e: serde_json::Error) -> PyErr {
    SceneError::new_err(format!("{what}: {e}"))
}

/// f32 samples as native-endian bytes (numpy.frombuffer(…, float32) on the Python side).
fn f32_bytes<'py>(py: Python<'py>, v: impl IntoIterator<Item = f32>) -> Bound<'py, PyBytes> {
    let bytes: Vec<u8> = v.into_iter().flat_map(f32::to_ne_bytes).collect();
    PyBytes::new(py, &bytes)
}

fn rgb_bytes<'py>(py: Python<'py>, img: &Image) -> Bound<'py, PyBytes> {
    f32_bytes(py, img.data.iter().flat_map(|p| p.iter().copied()))
}

fn f32_from_bytes(key: &str, b: &[u8], want: usize) -> PyResult<Vec<f32>> {
    if b.len() != want * 4 {
        return Err(SceneError::new_err(format!("{key}: expected {want} float32 values ({} bytes), got {} bytes", want * 4, b.len())));
    }
    Ok(b.chunks_exact(4).map(|c| f32::from_ne_bytes([c[0], c[1], c[2], c[3]])).collect())
}

fn image_from_f32(width: u32, height: u32, v: &[f32]) -> Image {
    Image { width, height, data: v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() }
}

/// A JSON value (from Python's `json.dumps`) as TOML text, for the scene parser: the dict form of
/// a scene goes through the same parser and validation as a scene file.
fn toml_text_from_json(json_text: &str) -> PyResult<String> {
    let v: Value = serde_json::from_str(json_text).map_err(|e| json_err("scene dict", e))?;
    let t: toml::Value = serde_json::from_value(v).map_err(|e| SceneError::new_err(format!("scene dict: not expressible as TOML ({e}); None/null values are not allowed")))?;
    if !t.is_table() {
        return Err(SceneError::new_err("scene dict: expected a dict at the top level"));
    }
    toml::to_string(&t).map_err(|e| SceneError::new_err(format!("scene dict: cannot be written as TOML: {e}")))
}

/// The scene's dict form written as TOML text (what `Scene.from_dict` parses).
#[pyfunction]
fn dict_json_to_toml(json_text: &str) -> PyResult<String> {
    toml_text_from_json(json_text)
}

fn layer_from_name(name: &str) -> PyResult<Layer> {
    serde_json::from_value(json!(name)).map_err(|_| SceneError::new_err(format!("layers: unknown layer {name:?} (expected \"depth\", \"position\", \"normal\" or \"variance\")")))
}

fn layer_name(l: Layer) -> &'static str {
    match l {
        Layer::Depth => "depth",
        Layer::Position => "position",
        Layer::Normal => "normal",
        Layer::Variance => "variance",
    }
}

/// A loaded scene with its BVH, built once; camera pose and render settings can change without
/// reloading geometry.
#[pyclass(module = "tiltlens._native")]
struct Scene {
    loaded: LoadedScene,
    accel: Accel,
    /// What the sidecar's `input` says (the scene file, or `<dict>` in base_dir).
    input: String,
}

impl Scene {
    fn new(py: Python<'_>, load: impl FnOnce() -> tiltlens::Result<LoadedScene> + Send) -> PyResult<Self> {
        let (loaded, accel) = py
            .detach(|| -> tiltlens::Result<_> {
                let loaded = load()?;
                let accel = Accel::build(&loaded.scene)?;
                Ok((loaded, accel))
            })
            .map_err(err)?;
        let input = loaded.path.display().to_string();
        Ok(Scene { loaded, accel, input })
    }

    /// Re-derive the camera after a change of its description.
    fn set_camera(&mut self, desc: tiltlens::scene::description::CameraDesc) -> PyResult<()> {
        let camera = build_camera(&desc).map_err(err)?;
        self.loaded.camera_desc = desc;
        self.loaded.camera = camera;
        Ok(())
    }
}

#[pymethods]
impl Scene {
    /// Load a scene file (.toml).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        Scene::new(py, move || load_scene_file(&path))
    }

    /// Parse scene TOML text; `path` names it in errors and resolves its relative files.
    #[staticmethod]
    fn from_toml(py: Python<'_>, text: String, path: PathBuf) -> PyResult<Self> {
        Scene::new(py, move || load_scene_text(&text, &path))
    }

    /// A scene from its dict form (as JSON text); relative paths resolve against `base_dir`.
    #[staticmethod]
    fn from_json(py: Python<'_>, json_text: &str, base_dir: PathBuf) -> PyResult<Self> {
        let text = toml_text_from_json(json_text)?;
        let path = base_dir.join("<dict>");
        Scene::new(py, move || load_scene_text(&text, &path))
    }

    #[getter]
    fn path(&self) -> String {
        self.input.clone()
    }
    #[getter]
    fn width(&self) -> u32 {
        self.loaded.camera_desc.grid.width_px
    }
    #[getter]
    fn height(&self) -> u32 {
        self.loaded.camera_desc.grid.height_px
    }
    #[getter]
    fn triangles(&self) -> usize {
        self.accel.triangle_count()
    }
    /// The resolved camera (JSON text).
    fn camera_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.loaded.camera_desc).map_err(|e| json_err("camera", e))
    }
    /// The `[render]` settings in effect (JSON text).
    fn render_settings_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.loaded.render).map_err(|e| json_err("render", e))
    }
    /// The scene's own `[sweep]` table, if any (JSON text).
    fn sweep_table_json(&self) -> PyResult<Option<String>> {
        self.loaded.sweep.as_ref().map(|s| serde_json::to_string(s).map_err(|e| json_err("sweep", e))).transpose()
    }

    #[getter]
    fn tilt_x_deg(&self) -> f64 {
        self.loaded.camera_desc.lens_pose.tilt_x_deg
    }
    #[setter]
    fn set_tilt_x_deg(&mut self, v: f64) -> PyResult<()> {
        let d = self.loaded.camera_desc.with_lens_tilts_deg(v, self.tilt_y_deg()).map_err(keyed("camera.lens"))?;
        self.set_camera(d)
    }
    #[getter]
    fn tilt_y_deg(&self) -> f64 {
        self.loaded.camera_desc.lens_pose.tilt_y_deg
    }
    #[setter]
    fn set_tilt_y_deg(&mut self, v: f64) -> PyResult<()> {
        let d = self.loaded.camera_desc.with_lens_tilts_deg(self.tilt_x_deg(), v).map_err(keyed("camera.lens"))?;
        self.set_camera(d)
    }
    /// The lens rotation (row-major 3 x 3); setting it replaces the tilts.
    #[getter]
    fn lens_rotation(&self) -> [[f64; 3]; 3] {
        self.loaded.camera_desc.lens_pose.rotation
    }
    #[setter]
    fn set_lens_rotation(&mut self, rows: [[f64; 3]; 3]) -> PyResult<()> {
        let pose = PoseDesc::from_rows("camera.lens.rotation", rows).map_err(err)?;
        let d = tiltlens::scene::description::CameraDesc { lens_pose: pose, ..self.loaded.camera_desc.clone() };
        self.set_camera(d)
    }
    #[getter]
    fn sensor_tilt_x_deg(&self) -> f64 {
        self.loaded.camera_desc.sensor_pose.tilt_x_deg
    }
    #[setter]
    fn set_sensor_tilt_x_deg(&mut self, v: f64) -> PyResult<()> {
        let d = self.loaded.camera_desc.with_sensor_tilts_deg(v, self.sensor_tilt_y_deg()).map_err(keyed("camera.sensor"))?;
        self.set_camera(d)
    }
    #[getter]
    fn sensor_tilt_y_deg(&self) -> f64 {
        self.loaded.camera_desc.sensor_pose.tilt_y_deg
    }
    #[setter]
    fn set_sensor_tilt_y_deg(&mut self, v: f64) -> PyResult<()> {
        let d = self.loaded.camera_desc.with_sensor_tilts_deg(self.sensor_tilt_x_deg(), v).map_err(keyed("camera.sensor"))?;
        self.set_camera(d)
    }
    /// The lens pivot along the untilted axis from the lens reference point (mm). Setting it
    /// re-expresses the camera about the new pivot (`sweep::repivot`): the untilted geometry
    /// stays where it is, a tilted lens then turns about the new pivot.
    #[getter]
    fn pivot_from_reference_mm(&self) -> f64 {
        self.loaded.camera_desc.pivot_from_reference_mm
    }
    #[setter]
    fn set_pivot_from_reference_mm(&mut self, v: f64) -> PyResult<()> {
        tiltlens::error::finite("camera.lens.pivot_from_reference_mm", v).map_err(err)?;
        let d = tiltlens::sweep::repivot(&self.loaded.camera_desc, v);
        self.set_camera(d)
    }
    /// The entrance pupil's position from the lens reference point (mm), for pivot choices.
    #[getter]
    fn entrance_pupil_from_reference_mm(&self) -> f64 {
        self.loaded.camera_desc.pivot_from_reference_mm + self.loaded.camera_desc.lens.entrance_pupil_mm
    }
    #[getter]
    fn exit_pupil_from_reference_mm(&self) -> f64 {
        self.loaded.camera_desc.pivot_from_reference_mm + self.loaded.camera_desc.lens.exit_pupil_mm
    }
    #[getter]
    fn spp(&self) -> u32 {
        self.loaded.render.driver.spp
    }
    #[setter]
    fn set_spp(&mut self, v: u32) -> PyResult<()> {
        let o = RenderOverrides { spp: Some(v), ..Default::default() };
        self.loaded.render = o.apply(&self.loaded.render, OverrideNames::SceneKeys).map_err(err)?;
        Ok(())
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.loaded.render.driver.seed
    }
    #[setter]
    fn set_seed(&mut self, v: u64) {
        self.loaded.render.driver.seed = v;
    }

    /// Render with the scene's settings (spp/seed/threads override them when given). Returns a
    /// dict: width, height, rgb (bytes), layers {name: bytes}, metadata (JSON text).
    /// `progress(elapsed_s)` is called from this (the calling) thread about every
    /// `progress_interval_s` while the render runs, and once more at the end.
    #[pyo3(signature = (spp=None, seed=None, threads=None, layers=vec!["depth".to_string(), "variance".to_string()], progress=None, progress_interval_s=0.25))]
    #[allow(clippy::too_many_arguments)] // the Python keyword arguments, one Rust argument each (PyO3)
    fn render<'py>(
        &self,
        py: Python<'py>,
        spp: Option<u32>,
        seed: Option<u64>,
        threads: Option<usize>,
        layers: Vec<String>,
        progress: Option<Py<PyAny>>,
        progress_interval_s: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let layers: Vec<Layer> = layers.iter().map(|l| layer_from_name(l)).collect::<PyResult<_>>()?;
        let settings = RenderOverrides { spp, seed, threads, ..Default::default() }.apply(&self.loaded.render, OverrideNames::SceneKeys).map_err(err)?;
        let (scene, accel, camera) = (&self.loaded.scene, &self.accel, &self.loaded.camera);
        let settings_ref = &settings;
        let job = move || tiltlens::pipeline::render_scene(scene, accel, camera, settings_ref, false);
        let result = run_with_progress(py, job, progress.as_ref(), progress_interval_s)?.map_err(err)?;

        // What the CLI writes: the EXR's RGB carry exr_scale (1 unless apply_to_exr), the
        // variance its square; the sidecar as `tiltlens render` builds it.
        let mut out = ExrLayers::from_film(&result.film, &layers);
        let ex = tiltlens::pipeline::output_exposure(&out.rgb, self.loaded.exposure.as_ref());
        if ex.exr_scale != 1.0 {
            out.rgb = tiltlens::scene::photometry::scaled_image(&out.rgb, ex.exr_scale);
            if let Some(v) = &out.variance {
                out.variance = Some(tiltlens::scene::photometry::scaled_image(v, ex.exr_scale * ex.exr_scale));
            }
        }
        let dropped = self.accel.dropped_triangles();
        let mut sidecar = json!({
            "software": { "name": "tiltlens", "version": env!("CARGO_PKG_VERSION") },
            "input": self.input,
            "camera": self.loaded.camera_desc,
            "render_settings": settings,
            "result": tiltlens::pipeline::render_summary(&result),
            "triangles": { "scene": self.accel.triangle_count(), "dropped": dropped },
            "exr_channels": "R,G,B (+ Z: depth mm, P.x/P.y/P.z, N.x/N.y/N.z, variance.R/G/B when requested)",
        });
        if let (Some(obj), Value::Object(extra)) = (sidecar.as_object_mut(), ex.sidecar) {
            obj.extend(extra);
            obj.insert(
                "radiometric_units".into(),
                json!("linear Rec.709 RGB radiance in W/(m^2 sr) (photometric glTF lights divided by 683 lm/W on load), times exr_scale"),
            );
        }

        let d = PyDict::new(py);
        d.set_item("width", out.rgb.width)?;
        d.set_item("height", out.rgb.height)?;
        d.set_item("rgb", rgb_bytes(py, &out.rgb))?;
        let ld = PyDict::new(py);
        for l in &layers {
            let b = match l {
                Layer::Depth => out.depth.as_ref().map(|v| f32_bytes(py, v.iter().copied())),
                Layer::Position => out.position.as_ref().map(|i| rgb_bytes(py, i)),
                Layer::Normal => out.normal.as_ref().map(|i| rgb_bytes(py, i)),
                Layer::Variance => out.variance.as_ref().map(|i| rgb_bytes(py, i)),
            };
            if let Some(b) = b {
                ld.set_item(layer_name(*l), b)?;
            }
        }
        d.set_item("layers", ld)?;
        d.set_item("metadata", serde_json::to_string(&sidecar).map_err(|e| json_err("metadata", e))?)?;
        Ok(d)
    }

    /// Render a sweep in memory with this scene's BVH. `sweep_json`: the `[sweep]` table as JSON
    /// (None: the scene's own). `progress(done, total)` is called from the calling thread after
    /// every image. Returns a dict of bytes and the manifest (JSON text).
    #[pyo3(signature = (sweep_json=None, spp=None, seed=None, threads=None, progress=None))]
    fn sweep<'py>(
        slf: &Bound<'py, Self>,
        py: Python<'py>,
        sweep_json: Option<&str>,
        spp: Option<u32>,
        seed: Option<u64>,
        threads: Option<usize>,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let opts = tiltlens::sweep::SweepOptions { render: RenderOverrides { spp, seed, threads, ..Default::default() }, quiet: true, ..Default::default() };
        // plan_sweep reads the [sweep] table from the loaded scene: swap ours in for planning only.
        let plan = {
            let mut me = slf.borrow_mut();
            let table: Option<toml::Value> = match sweep_json {
                Some(j) => {
                    let v: Value = serde_json::from_str(j).map_err(|e| json_err("sweep", e))?;
                    Some(serde_json::from_value(v).map_err(|e| SceneError::new_err(format!("sweep: not expressible as TOML ({e})")))?)
                }
                None => me.loaded.sweep.clone(),
            };
            let old = std::mem::replace(&mut me.loaded.sweep, table);
            let plan = tiltlens::sweep::plan_sweep(&me.loaded, &opts);
            me.loaded.sweep = old;
            plan.map_err(err)?
        };
        let me = slf.borrow();
        let (scene, accel) = (&me.loaded.scene, &me.accel);
        let n = plan.frames.len();
        let gt_on = plan.spec.ground_truth;
        let total = n + usize::from(plan.spec.pinhole_reference);
        let report = |done: usize| -> PyResult<()> {
            if let Some(cb) = &progress {
                cb.call1(py, (done, total))?;
            }
            py.check_signals()
        };
        let (w, h) = (plan.base.grid.width_px, plan.base.grid.height_px);
        let mut stack = Vec::with_capacity(n * (w * h) as usize * 3);
        let mut frame_depth = Vec::new();
        let mut frame_variance = Vec::new();
        let mut gt_depth = Vec::new();
        let mut gt_coc = Vec::new();
        let mut results = Vec::with_capacity(n);
        let plan_ref = &plan;
        for k in 0..n {
            let (result, gt) = py
                .detach(move || -> tiltlens::Result<_> {
                    let cam = &plan_ref.frames[k];
                    let camera = build_camera(cam)?;
                    let result = tiltlens::pipeline::render_scene(scene, accel, &camera, &plan_ref.render, false)?;
                    let gt = if gt_on { Some(tiltlens::sweep::ground_truth(cam, scene, accel)?) } else { None };
                    Ok((result, gt))
                })
                .map_err(err)?;
            // Exactly what the dataset's frame EXR holds (sweep::render_image → write_exr).
            let l = ExrLayers::from_film(&result.film, &[Layer::Depth, Layer::Variance]);
            stack.extend(l.rgb.data.iter().flat_map(|p| p.iter().copied()));
            frame_depth.extend(l.depth.unwrap_or_default());
            frame_variance.extend(l.variance.unwrap_or_default().data.iter().flat_map(|p| p.iter().copied()));
            if let Some(g) = gt {
                gt_depth.extend(g.depth_mm);
                gt_coc.extend(g.coc_px);
            }
            results.push(result);
            report(k + 1)?;
        }
        let d = PyDict::new(py);
        if plan.spec.pinhole_reference {
            let pin = plan.pinhole_camera();
            let result = py
                .detach(|| -> tiltlens::Result<_> {
                    let camera = build_camera(&pin)?;
                    tiltlens::pipeline::render_scene(scene, accel, &camera, &plan.render, false)
                })
                .map_err(err)?;
            d.set_item("pinhole", rgb_bytes(py, &result.film.mean_image()))?;
            report(total)?;
        }
        if gt_on {
            let g = py.detach(|| tiltlens::sweep::ground_truth(&plan.reference, scene, accel)).map_err(err)?;
            d.set_item("reference_gt_depth", f32_bytes(py, g.depth_mm))?;
            d.set_item("reference_gt_coc", f32_bytes(py, g.coc_px))?;
            d.set_item("gt_depth", f32_bytes(py, gt_depth))?;
            d.set_item("gt_coc", f32_bytes(py, gt_coc))?;
        }

        // The manifest `tiltlens sweep` would write for these images, built by the library
        // against an empty directory and then marked complete with each frame's render facts.
        // A directory name that is never created (pid + wall-clock ns), so nothing on disk is read.
        let ns = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
        let empty = std::env::temp_dir().join(format!("tiltlens-py-sweep-never-created-{}-{ns}", std::process::id()));
        let mut manifest = tiltlens::sweep::build_manifest(&plan, &empty).map_err(err)?;
        for (f, r) in manifest.frames.iter_mut().zip(&results) {
            f.complete = true;
            f.spp = Some(r.spp_taken);
            f.estimated_relative_error = Some(r.estimated_relative_error);
            f.render_time_s = Some(r.elapsed_s);
            f.fingerprint = Some(plan.fingerprint(&plan.frames[f.index], true));
        }
        manifest.complete = true;
        let mut mj = serde_json::to_value(&manifest).map_err(|e| json_err("manifest", e))?;
        mj["in_memory"] = json!("rendered by tiltlens.Scene.sweep; files name the layout `tiltlens sweep` writes, nothing is on disk");

        d.set_item("width", w)?;
        d.set_item("height", h)?;
        d.set_item("count", n)?;
        d.set_item("stack", f32_bytes(py, stack))?;
        d.set_item("frame_depth", f32_bytes(py, frame_depth))?;
        d.set_item("frame_variance", f32_bytes(py, frame_variance))?;
        d.set_item("manifest", serde_json::to_string(&mj).map_err(|e| json_err("manifest", e))?)?;
        Ok(d)
    }
}

/// Run `job` on a worker thread with the GIL released; the calling thread wakes every
/// `interval_s` to call `progress(elapsed_s)` (holding the GIL only for the call) and to look
/// for signals. A callback exception or Ctrl-C is raised once the job has finished (the render
/// driver has no cancellation point).
fn run_with_progress<T: Send>(py: Python<'_>, job: impl FnOnce() -> T + Send, progress: Option<&Py<PyAny>>, interval_s: f64) -> PyResult<T> {
    let Some(cb) = progress else {
        return Ok(py.detach(job));
    };
    if !(interval_s.is_finite() && interval_s > 0.0) {
        return Err(SceneError::new_err(format!("progress_interval_s: {interval_s} must be finite and > 0")));
    }
    let interval = Duration::from_secs_f64(interval_s);
    let start = Instant::now();
    // (finished flag, its condition variable): Sync, so the waiting closure may borrow them.
    let signal = (std::sync::Mutex::new(false), std::sync::Condvar::new());
    let mut pending: Option<PyErr> = None;
    let out = std::thread::scope(|s| {
        let sig = &signal;
        let handle = s.spawn(move || {
            let r = job();
            *sig.0.lock().unwrap_or_else(|e| e.into_inner()) = true;
            sig.1.notify_all();
            r
        });
        loop {
            let done = py.detach(|| {
                let g = sig.0.lock().unwrap_or_else(|e| e.into_inner());
                let (g, _) = sig.1.wait_timeout_while(g, interval, |finished| !*finished).unwrap_or_else(|e| e.into_inner());
                *g
            });
            if pending.is_none() {
                if let Err(e) = cb.call1(py, (start.elapsed().as_secs_f64(),)).and_then(|_| py.check_signals()) {
                    pending = Some(e);
                }
            }
            if done {
                break;
            }
        }
        py.detach(|| handle.join())
    });
    if let Some(e) = pending {
        return Err(e);
    }
    out.map_err(|_| PyRuntimeError::new_err("the render thread panicked"))
}

/// Read every channel of an EXR: dict {width, height, channels: {name: bytes (float32)}}.
#[pyfunction]
fn read_exr<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let c = py.detach(|| tiltlens::output::read_exr_channels(&path)).map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("width", c.width)?;
    d.set_item("height", c.height)?;
    let ch = PyDict::new(py);
    for (name, v) in &c.channels {
        ch.set_item(name, f32_bytes(py, v.iter().copied()))?;
    }
    d.set_item("channels", ch)?;
    Ok(d)
}

/// Register (optional) and fuse a stack, as `tiltlens fuse` does for each method: frames warped
/// onto the reference grid with their homographies (frame px → reference px), clamped at 0, the
/// focus measure's argmax selection, the method's blend, clamped at 0.
#[pyfunction]
#[pyo3(signature = (stack, count, width, height, homographies=None, measure="log", method="pyramid", resampler="lanczos3"))]
#[allow(clippy::too_many_arguments)] // the Python keyword arguments, one Rust argument each (PyO3)
fn fuse<'py>(
    py: Python<'py>,
    stack: &[u8],
    count: usize,
    width: u32,
    height: u32,
    homographies: Option<Vec<[[f64; 3]; 3]>>,
    measure: &str,
    method: &str,
    resampler: &str,
) -> PyResult<Bound<'py, PyDict>> {
    use tiltlens::sweep::fuse as f;
    let px = width as usize * height as usize;
    let all = f32_from_bytes("stack", stack, count * px * 3)?;
    let frames: Vec<Image> = all.chunks_exact(px * 3).map(|c| image_from_f32(width, height, c)).collect();
    let measure = f::parse_measure(measure).map_err(err)?;
    let method = f::parse_method(method).map_err(err)?;
    let resampler = f::parse_resampler(resampler).map_err(err)?;
    let fused = py
        .detach(move || -> tiltlens::Result<_> {
            // As `tiltlens fuse`: register clamps its frames at 0, the fused image is clamped too.
            let mut fused = match &homographies {
                Some(hs) => {
                    let hs: Vec<glam::DMat3> = hs.iter().map(tiltlens::dataset::mat3_from_rows).collect();
                    let (reg, cov) = tiltlens::fusion::register(&frames, &hs, width, height, resampler)?;
                    tiltlens::fusion::fuse(&reg, Some(&cov), measure, method)?
                }
                None => tiltlens::fusion::fuse(&frames, None, measure, method)?,
            };
            tiltlens::fusion::clamp_non_negative(&mut fused.image);
            Ok(fused)
        })
        .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("image", rgb_bytes(py, &fused.image))?;
    d.set_item("index_map", fused.index_map.iter().map(|&i| i as u32).collect::<Vec<u32>>())?;
    d.set_item("focus", f32_bytes(py, fused.focus.iter().copied()))?;
    d.set_item("coverage", f32_bytes(py, fused.coverage.iter().copied()))?;
    Ok(d)
}

/// One of the JSON optics commands (`image_points`, `focus`, `homography`) on request text;
/// `source` names the request in errors and resolves relative prescription paths (as the CLI's
/// request file does). Returns the result as JSON text.
#[pyfunction]
fn optics_command(py: Python<'_>, command: &str, request_json: String, source: PathBuf) -> PyResult<String> {
    let f: fn(&str, &Path) -> tiltlens::Result<Value> = match command {
        "image_points" => tiltlens::optics_json::image_points,
        "focus" => tiltlens::optics_json::focus,
        "homography" => tiltlens::optics_json::homography,
        other => return Err(SceneError::new_err(format!("optics command {other:?}: expected image_points, focus or homography"))),
    };
    let v = py.detach(|| f(&request_json, &source)).map_err(err)?;
    serde_json::to_string(&v).map_err(|e| json_err("result", e))
}

/// `tiltlens lens PRESCRIPTION` as JSON text.
#[pyfunction]
fn lens_analysis(py: Python<'_>, path: PathBuf) -> PyResult<String> {
    let v = py.detach(|| tiltlens::optics_json::lens_analysis(&path)).map_err(err)?;
    serde_json::to_string(&v).map_err(|e| json_err("result", e))
}

/// The `tiltlens` command line on `argv` (argv[0] = program name); returns the exit status.
#[pyfunction]
fn cli_main(py: Python<'_>, argv: Vec<String>) -> i32 {
    py.detach(|| cli::entry(argv))
}

/// `tiltlens sweep SCENE --out DIR [--frames A..B] …` as a function: renders (a range of) the
/// scene's sweep into a dataset directory with the library's `run_sweep` — the same resume and
/// fingerprint rules, so shards rendered by many workers (Dask, Ray, a cluster) merge into one
/// consistent manifest and shards with different settings are refused. Returns the run's report
/// as JSON text. The GIL is released while it renders.
#[pyfunction]
#[pyo3(signature = (scene, out_dir, frames=None, spp=None, seed=None, scale=None, threads=None, rerender_changed=false))]
#[allow(clippy::too_many_arguments)]
fn sweep_to_dir(
    py: Python<'_>,
    scene: PathBuf,
    out_dir: PathBuf,
    frames: Option<(usize, usize)>,
    spp: Option<u32>,
    seed: Option<u64>,
    scale: Option<f64>,
    threads: Option<usize>,
    rerender_changed: bool,
) -> PyResult<String> {
    let render = RenderOverrides { spp, seed, threads, ..Default::default() };
    let opts = tiltlens::sweep::SweepOptions { frames, scale, render, quiet: true, rerender_changed, fuse_after: false };
    let report = py.detach(|| tiltlens::sweep::run_sweep(&scene, &out_dir, &opts)).map_err(err)?;
    serde_json::to_string(&report).map_err(|e| json_err("sweep report", e))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SceneError", m.py().get_type::<SceneError>())?;
    m.add("VERSION", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<Scene>()?;
    m.add_function(wrap_pyfunction!(dict_json_to_toml, m)?)?;
    m.add_function(wrap_pyfunction!(read_exr, m)?)?;
    m.add_function(wrap_pyfunction!(fuse, m)?)?;
    m.add_function(wrap_pyfunction!(optics_command, m)?)?;
    m.add_function(wrap_pyfunction!(lens_analysis, m)?)?;
    m.add_function(wrap_pyfunction!(cli_main, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_to_dir, m)?)?;
    Ok(())
}
