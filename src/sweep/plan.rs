//! Everything about a sweep that does not need rendering ([`SweepPlan`]): the camera of every
//! frame (re-pivoted, re-scaled, re-posed), the registration plane and each frame's homography
//! onto the reference, and the fingerprint each image must carry.

use super::spec::{parse_sweep, SweepKind, SweepSpec};
use super::run::SweepOptions;
use crate::camera::desc::{CameraDesc, PoseDesc};
use crate::dataset;
use crate::error::{Error, Result};
use crate::fingerprint::{json_fingerprint, scene_fingerprint, ImageFingerprint};
use crate::optics::homography::{inter_image_homography, Homography};
use crate::optics::imaging::pupil_centres;
use crate::optics::{LensPose, PlanePose, PupilLens, Rotation, SensorPose};
use crate::scene::description::LoadedScene;
use crate::settings::{OverrideNames, RenderConfig};
use crate::sensor_grid::SensorGrid;
use glam::{DMat3, DVec3};
use serde_json::json;
use std::path::{Path, PathBuf};

/// The rotation that turns +z by `angle_deg` towards the in-plane direction `dir` (unit), about
/// the axis ẑ × dir. For dir = (0, 1) it is `Rx(−angle)` (tilt_x), for (1, 0) `Ry(angle)`.
pub(crate) fn sweep_rotation(dir: [f64; 2], angle_deg: f64) -> DMat3 {
    let axis = DVec3::new(-dir[1], dir[0], 0.0).normalize();
    DMat3::from_axis_angle(axis, angle_deg.to_radians())
}

/// The same camera with its pivot (the origin of {C}) at `pivot_from_reference_mm` along the
/// untilted axis: pupil positions and the sensor distance are re-expressed so that the untilted
/// world geometry is unchanged.
pub fn repivot(desc: &CameraDesc, pivot_from_reference_mm: f64) -> CameraDesc {
    let delta = pivot_from_reference_mm - desc.pivot_from_reference_mm;
    CameraDesc {
        lens: desc.lens.with_pivot_at(delta),
        pivot_from_reference_mm,
        sensor_distance_mm: desc.sensor_distance_mm - delta,
        ..desc.clone()
    }
}

fn pose_from_matrix(key: &str, m: DMat3) -> Result<PoseDesc> {
    PoseDesc::from_rows(key, dataset::rows_from_mat3(&m))
}

/// The camera of one swept value (`base` already re-pivoted).
pub(crate) fn frame_camera(base: &CameraDesc, spec: &SweepSpec, value: f64) -> Result<CameraDesc> {
    let mut d = base.clone();
    match spec.kind {
        SweepKind::LensTilt => {
            let r = sweep_rotation(spec.tilt_direction, value) * base.lens_pose.rotation("camera.lens.rotation")?.0;
            d.lens_pose = pose_from_matrix("sweep.angles_deg (lens pose)", r)?;
        }
        SweepKind::SensorTilt => {
            let r = sweep_rotation(spec.tilt_direction, value) * base.sensor_pose.rotation("camera.sensor.rotation")?.0;
            d.sensor_pose = pose_from_matrix("sweep.angles_deg (sensor pose)", r)?;
        }
        SweepKind::SensorDistance => {
            d.sensor_distance_mm = base.sensor_distance_mm + value;
            if (d.sensor_distance_mm - d.lens.exit_pupil_mm).abs() == 0.0 {
                return Err(Error::invalid("sweep.offsets_mm", value, "puts the sensor pivot on the exit pupil"));
            }
        }
    }
    Ok(d)
}

/// The homography between two sensor poses with the lens fixed: both images are central
/// projections of the image-side chief rays through the exit-pupil centre Ê, so a point x of
/// the `from` sensor maps to where the line Ê–x meets the `to` sensor, for every depth.
/// With p = (x_I, y_I, 1), M = [r_x | r_y | t_from − Ê] (so x − Ê = M p), c = n·(t_to − Ê) and
/// N = (Ê − t_to) nᵀ + c I: H = [r'_xᵀ N M ; r'_yᵀ N M ; nᵀ M] (n, r' of the `to` sensor).
pub fn sensor_change_homography(lens: &PupilLens, pose: &LensPose, from: &SensorPose, to: &SensorPose) -> Result<Homography> {
    let (_, eh) = pupil_centres(lens, pose);
    let rf = from.rotation.0;
    let m = DMat3::from_cols(rf.x_axis, rf.y_axis, from.pivot() - eh);
    let n = to.normal();
    let c = n.dot(to.pivot() - eh);
    // N = (Ê − t) nᵀ + c I, column-major: column j = (Ê − t) n_j + c e_j.
    let et = eh - to.pivot();
    let nm = DMat3::from_cols(et * n.x, et * n.y, et * n.z) + DMat3::from_diagonal(DVec3::splat(c));
    let nmm = nm * m;
    let rt = to.rotation.0;
    let row_x = nmm.transpose() * rt.x_axis;
    let row_y = nmm.transpose() * rt.y_axis;
    let row_w = m.transpose() * n;
    let h = DMat3::from_cols_array_2d(&[row_x.to_array(), row_y.to_array(), row_w.to_array()]).transpose();
    let s = h.z_axis.z;
    if !(s.abs() > 1e-300 && h.is_finite()) || h.determinant().abs() < 1e-300 {
        return Err(Error::Singular("sensor-change homography is degenerate (a sensor plane passes through the exit pupil)".into()));
    }
    Ok(Homography { h_mm: h * (1.0 / s), depth_independent: true })
}

/// The plane a depth-dependent registration is exact for, in {C}: `registration_plane_mm` in
/// front of the lens reference point, or else the plane the untilted camera (lens and sensor
/// untilted, base sensor distance) focuses.
pub fn registration_plane(base: &CameraDesc, spec: &SweepSpec) -> Result<PlanePose> {
    let z = match spec.registration_plane_mm {
        Some(d) => -d - base.pivot_from_reference_mm,
        None => {
            let uh = base.sensor_distance_mm - base.lens.exit_pupil_mm;
            let u = base.lens.object_distance_from_entrance_pupil(uh).filter(|u| *u < 0.0).ok_or_else(|| {
                Error::invalid("sweep.registration_plane_mm", "(default)", "the untilted camera focuses no real object plane (sensor at or inside the rear focal plane): give registration_plane_mm")
            })?;
            base.lens.entrance_pupil_mm + u
        }
    };
    PlanePose::new(z, Rotation::IDENTITY)
}

/// The homography from `frame`'s image to `reference`'s image (mm on {I}).
pub(crate) fn frame_homography(frame: &CameraDesc, reference: &CameraDesc, plane: &PlanePose) -> Result<Homography> {
    let (lf, lr) = (frame.optics_lens_pose()?, reference.optics_lens_pose()?);
    let (sf, sr) = (frame.optics_sensor_pose()?, reference.optics_sensor_pose()?);
    let same_lens = (lf.rotation.0 - lr.rotation.0).to_cols_array().iter().all(|v| v.abs() < 1e-15);
    let same_sensor = (sf.rotation.0 - sr.rotation.0).to_cols_array().iter().all(|v| v.abs() < 1e-15) && sf.distance_mm == sr.distance_mm;
    if same_lens && same_sensor {
        return Ok(Homography { h_mm: DMat3::IDENTITY, depth_independent: true });
    }
    if same_lens {
        return sensor_change_homography(&frame.lens, &lf, &sf, &sr);
    }
    if !same_sensor {
        return Err(Error::unsupported(Path::new("sweep"), "frames that change lens and sensor pose at once"));
    }
    let (ef, _) = pupil_centres(&frame.lens, &lf);
    let (er, _) = pupil_centres(&frame.lens, &lr);
    let exact = (ef - er).length() <= 1e-12 * (1.0 + frame.lens.entrance_pupil_mm.abs());
    inter_image_homography(&frame.lens, &sf, &lf, &lr, if exact { None } else { Some(plane) })
}


/// Re-read the scene's nominal sensor size to apply a new `camera.sensor.scale`.
fn rescale(desc: &CameraDesc, scene: &Path, scale: f64) -> Result<CameraDesc> {
    if !(scale.is_finite() && scale > 0.0) {
        return Err(Error::invalid("--scale", scale, "must be finite and > 0"));
    }
    let text = std::fs::read_to_string(scene).map_err(|e| Error::io(scene, e))?;
    let v: toml::Value = toml::from_str(&text).map_err(|e| Error::parse(scene, e.to_string()))?;
    let s = v.get("camera").and_then(|c| c.get("sensor"));
    let num = |k: &str| s.and_then(|s| s.get(k)).and_then(|x| x.as_float().or_else(|| x.as_integer().map(|i| i as f64)));
    let (w0, h0, p0) = match (num("width_px"), num("height_px"), num("pixel_pitch_mm")) {
        (Some(w), Some(h), Some(p)) => (w, h, p),
        // No [camera.sensor] (a glTF camera): undo the old scale approximately.
        _ => (
            desc.grid.width_px as f64 * desc.sensor_scale,
            desc.grid.height_px as f64 * desc.sensor_scale,
            desc.grid.pixel_pitch_mm / desc.sensor_scale,
        ),
    };
    let (w, h) = ((w0 / scale).round().max(1.0), (h0 / scale).round().max(1.0));
    if w > u32::MAX as f64 || h > u32::MAX as f64 {
        return Err(Error::invalid("--scale", scale, format!("gives a {w} x {h} pixel sensor")));
    }
    let (w, h) = (w as u32, h as u32);
    // Refuse a sensor that cannot fit before anything is computed or written (the check the
    // scene loader does for camera.sensor.scale).
    crate::limits::check_film("--scale (sensor width_px x height_px)", w, h)?;
    Ok(CameraDesc { grid: SensorGrid::new(p0 * scale, w, h)?, sensor_scale: scale, ..desc.clone() })
}

/// Everything about a sweep that does not need rendering.
pub struct SweepPlan {
    pub scene_path: PathBuf,
    pub spec: SweepSpec,
    /// The camera at the base pose, re-pivoted and re-scaled.
    pub base: CameraDesc,
    pub reference: CameraDesc,
    pub frames: Vec<CameraDesc>,
    pub plane: PlanePose,
    pub homographies: Vec<Homography>,
    /// `model = "traced"`: each frame's homography is fitted to traced chief-ray points
    /// (crate::sweep::traced_truth), this is its fit (`None` for the pupil model and the
    /// reference pose itself).
    pub traced_fits: Vec<Option<dataset::TracedHomographyFit>>,
    pub render: RenderConfig,
    /// [`scene_fingerprint`] of the loaded scene (every image of the dataset shares it).
    pub scene_fingerprint: String,
    /// `[camera.exposure]`: the PNG previews use it; the EXRs stay scene-referred.
    pub exposure: Option<crate::scene::photometry::Exposure>,
}

impl SweepPlan {
    /// What determines an image of this plan taken with camera `cam`: with the render settings
    /// for rendered images, without them for ground truth (which is not sampled).
    pub fn fingerprint(&self, cam: &CameraDesc, rendered: bool) -> ImageFingerprint {
        self.fingerprint_with(cam, rendered.then_some(&self.render))
    }
    /// [`fingerprint`](Self::fingerprint) with the render settings `render` (the pinhole
    /// reference's differ from the frames' by [`pinhole_render`](Self::pinhole_render)).
    pub(crate) fn fingerprint_with(&self, cam: &CameraDesc, render: Option<&RenderConfig>) -> ImageFingerprint {
        let camera = serde_json::to_value(cam).unwrap_or(serde_json::Value::Null);
        ImageFingerprint {
            software: format!("tiltlens {}", env!("CARGO_PKG_VERSION")),
            scene: self.scene_fingerprint.clone(),
            camera: json_fingerprint(&camera),
            sensor_px: [cam.grid.width_px, cam.grid.height_px],
            sensor_scale: cam.sensor_scale,
            render: render.map(|r| {
                let mut v = pixel_settings(r);
                // The exposure changes the PNG previews (never the EXRs of a dataset).
                if let (Some(o), Some(e)) = (v.as_object_mut(), &self.exposure) {
                    o.insert("png_exposure_ev100".into(), json!(e.ev100));
                }
                v
            }),
        }
    }
    /// The factor of the PNG previews: the scene's exposure, else 1 — one factor for the whole
    /// stack (no per-frame auto exposure), so the previews of a sweep stay comparable.
    pub fn png_scale(&self) -> f64 {
        self.exposure.as_ref().map_or(1.0, |e| e.scale())
    }
    /// The pinhole reference's render settings: the frames', with `sweep.pinhole_spp` when
    /// given (then it is the spp cap of an adaptive render too).
    pub fn pinhole_render(&self) -> RenderConfig {
        let mut r = self.render.clone();
        if let Some(n) = self.spec.pinhole_spp {
            r.driver.spp = n;
        }
        r
    }
    /// The pinhole reference's camera (the reference pose with a zero-diameter aperture).
    pub fn pinhole_camera(&self) -> CameraDesc {
        let mut pin = self.reference.clone();
        pin.lens.entrance_pupil_diameter_mm = 0.0;
        pin.optics = Default::default(); // the all-in-focus reference is geometric (no PSF)
        pin
    }
}

/// The render settings that change pixels, as JSON: the `[render]` table (the serialised
/// `RenderConfig`, crate::settings) without the thread count, which never does. `[output]` is
/// not in it: a sweep writes its own fixed files and layers.
fn pixel_settings(r: &RenderConfig) -> serde_json::Value {
    let mut v = serde_json::to_value(r).unwrap_or(serde_json::Value::Null);
    if let Some(o) = v.as_object_mut() {
        o.remove("threads");
    }
    v
}

/// Load a scene's sweep and resolve every frame's camera and homography.
pub fn plan_sweep(loaded: &LoadedScene, opts: &SweepOptions) -> Result<SweepPlan> {
    let path = &loaded.path;
    let raw = loaded
        .sweep
        .as_ref()
        .ok_or_else(|| Error::missing("sweep", format!("{} (the scene has no [sweep] table)", path.display())))?;
    let spec = parse_sweep(raw, path, &loaded.camera_desc)?;
    let mut base = repivot(&loaded.camera_desc, spec.pivot_from_reference_mm);
    if let Some(s) = opts.scale {
        base = rescale(&base, path, s)?;
    }
    let reference = frame_camera(&base, &spec, spec.reference_value)?;
    let frames = spec.values.iter().map(|v| frame_camera(&base, &spec, *v)).collect::<Result<Vec<_>>>()?;
    let plane = registration_plane(&base, &spec)?;
    let mut homographies = frames.iter().map(|f| frame_homography(f, &reference, &plane)).collect::<Result<Vec<_>>>()?;
    // Traced frames: the map fitted to the real lens's chief rays replaces the pupil model's
    // (which the fit records), except for the reference pose itself (the identity).
    let mut traced_fits = vec![None; frames.len()];
    for (k, f) in frames.iter().enumerate() {
        if homographies[k].h_mm == DMat3::IDENTITY && homographies[k].depth_independent {
            continue;
        }
        if let Some((h, fit)) = super::traced_truth::traced_homography(f, &reference, &plane, &homographies[k])? {
            homographies[k] = h;
            traced_fits[k] = Some(fit);
        }
    }
    let render = opts.render.apply(&loaded.render, OverrideNames::Flags)?;
    if loaded.exposure.as_ref().is_some_and(|e| e.apply_to_exr) {
        return Err(Error::invalid(
            "camera.exposure.apply_to_exr",
            true,
            format!("{}: a sweep's EXRs stay scene-referred (linear radiance/irradiance) so datasets compare across scenes; the exposure applies to its PNG previews", path.display()),
        ));
    }
    let scene_fingerprint = scene_fingerprint(&loaded.scene);
    Ok(SweepPlan { scene_path: path.clone(), spec, base, reference, frames, plane, homographies, traced_fits, render, scene_fingerprint, exposure: loaded.exposure.clone() })
}
