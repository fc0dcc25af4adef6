//! The dataset's file names and its `manifest.json` ([`crate::dataset::Manifest`]), built from a
//! [`SweepPlan`] and what is complete on disk.

use super::plan::SweepPlan;
use super::resume::{frame_state, gt_state, pinhole_state, read_sidecar, OnDisk};
use crate::camera::desc::{CameraDesc, PoseDesc};
use crate::dataset::{self, FrameEntry, FrameFiles, HomographyEntry, ImageFiles, Manifest, PixelMapping, Pose, SensorPoseEntry};
use crate::error::{Error, Result};
use crate::sensor_grid::SensorGrid;
use glam::DVec3;
use std::path::Path;

pub(super) fn pose_entry(p: &PoseDesc) -> Pose {
    Pose { tilt_x_deg: p.tilt_x_deg, tilt_y_deg: p.tilt_y_deg, rotation: p.rotation }
}

pub(super) fn sensor_entry(d: &CameraDesc) -> SensorPoseEntry {
    SensorPoseEntry {
        distance_mm: d.sensor_distance_mm,
        tilt_x_deg: d.sensor_pose.tilt_x_deg,
        tilt_y_deg: d.sensor_pose.tilt_y_deg,
        rotation: d.sensor_pose.rotation,
    }
}

/// The pixel ↔ {I} mapping of a grid, for the manifest.
pub fn pixel_mapping(grid: &SensorGrid) -> PixelMapping {
    let p = dataset::mat3_from_rows(&grid.pixel_from_sensor_matrix());
    PixelMapping {
        pixel_pitch_mm: grid.pixel_pitch_mm,
        width_px: grid.width_px,
        height_px: grid.height_px,
        pixel_from_sensor: grid.pixel_from_sensor_matrix(),
        sensor_from_pixel: dataset::rows_from_mat3(&p.inverse()),
        columns: "column grows with -x_I (upright image: +x of the scene appears to the right)".into(),
        rows: "row grows with +y_I, row 0 at the top (+y of the scene appears up)".into(),
        pixel_centres: "pixel (col, row) covers [col, col+1) x [row, row+1); centres at half-integers; the sensor pivot is at (width/2, height/2)".into(),
    }
}


fn frame_stem(index: usize, count: usize) -> String {
    let digits = (count.saturating_sub(1)).to_string().len().max(3);
    format!("frame_{index:0digits$}")
}

/// Relative file names of frame `index` of `count`.
pub(crate) fn frame_files(index: usize, count: usize, with_ground_truth: bool) -> FrameFiles {
    let s = frame_stem(index, count);
    FrameFiles {
        exr: format!("frames/{s}.exr"),
        png: format!("frames/{s}.png"),
        json: format!("frames/{s}.json"),
        ground_truth: with_ground_truth.then(|| format!("ground_truth/{s}.exr")),
    }
}


/// The manifest of a planned sweep, with completeness read from `out_dir`.
pub fn build_manifest(plan: &SweepPlan, out_dir: &Path) -> Result<Manifest> {
    let n = plan.frames.len();
    let gt_on = plan.spec.ground_truth;
    let p = dataset::mat3_from_rows(&plan.base.grid.pixel_from_sensor_matrix());
    let exact = plan.homographies.iter().all(|h| h.depth_independent);
    let frames: Vec<FrameEntry> = (0..n).map(|k| frame_entry(plan, out_dir, k, p)).collect();
    let pinhole = plan.spec.pinhole_reference.then(|| ImageFiles {
        exr: "reference_pinhole.exr".into(),
        png: "reference_pinhole.png".into(),
        json: "reference_pinhole.json".into(),
        ground_truth: gt_on.then(|| "ground_truth/reference.exr".into()),
    });
    let pin_ok = !plan.spec.pinhole_reference || pinhole_state(plan, out_dir) == OnDisk::Current;
    let gt_ok = !gt_on || gt_state(plan, &out_dir.join("ground_truth/reference.exr"), &plan.reference) == OnDisk::Current;
    let complete = frames.iter().all(|f| f.complete) && pin_ok && gt_ok;
    let reference_frame = plan.spec.values.iter().position(|v| (v - plan.spec.reference_value).abs() < 1e-9);
    let tilt = plan.spec.kind.is_tilt();
    let d = plan.spec.tilt_direction;
    Ok(Manifest {
        format_version: dataset::MANIFEST_FORMAT_VERSION,
        software: dataset::Software::this(),
        scene: plan.scene_path.display().to_string(),
        camera: serde_json::to_value(&plan.base).map_err(|e| Error::parse(&plan.scene_path, format!("camera JSON: {e}")))?,
        render: plan.render.clone(),
        pixel_mapping: pixel_mapping(&plan.base.grid),
        sweep: dataset::SweepSummary {
            kind: plan.spec.kind.name().into(),
            values: plan.spec.values.clone(),
            unit: plan.spec.kind.unit().into(),
            tilt_direction: tilt.then_some(d),
            rotation_axis: tilt.then(|| DVec3::new(-d[1], d[0], 0.0).normalize().to_array()),
            pivot_from_reference_mm: plan.base.pivot_from_reference_mm,
            pivot_from_entrance_pupil_mm: -plan.base.lens.entrance_pupil_mm,
            world_from_camera: plan.base.world_from_camera().transpose().to_cols_array_2d(),
        },
        reference: dataset::ReferenceEntry {
            value: plan.spec.reference_value,
            frame: reference_frame,
            lens_pose: pose_entry(&plan.reference.lens_pose),
            sensor_pose: sensor_entry(&plan.reference),
        },
        registration: dataset::Registration {
            homography_exact: exact,
            registration_plane: (!exact).then(|| dataset::PlaneEntry {
                z_camera_mm: plan.plane.distance_mm,
                distance_from_reference_mm: -(plan.plane.distance_mm + plan.base.pivot_from_reference_mm),
                normal: plan.plane.normal().to_array(),
            }),
            direction: "frame_to_reference".into(),
        },
        frames,
        reference_pinhole: pinhole,
        ground_truth: gt_on.then(|| if super::traced_truth::is_traced(&plan.base) { traced_ground_truth_info() } else { ground_truth_info() }),
        contact_sheet: None,
        complete,
    })
}

/// Frame `k`'s manifest entry; `p` maps {I} (mm) to pixels.
fn frame_entry(plan: &SweepPlan, out_dir: &Path, k: usize, p: glam::DMat3) -> FrameEntry {
    let files = frame_files(k, plan.frames.len(), plan.spec.ground_truth);
    let side = read_sidecar(&out_dir.join(&files.json));
    // Complete = there, reading back, and rendered from what this manifest describes
    // (run_sweep refuses before it gets here when an image was made from anything else).
    let complete = frame_state(plan, out_dir, k) == OnDisk::Current
        && files.ground_truth.as_ref().is_none_or(|g| gt_state(plan, &out_dir.join(g), &plan.frames[k]) == OnDisk::Current);
    let side = side.unwrap_or_default();
    let hom = &plan.homographies[k];
    let psf_blur = if complete { files.ground_truth.as_ref().and_then(|g| read_psf_blur(&out_dir.join(g).with_extension("json"))) } else { None };
    FrameEntry {
        index: k,
        value: plan.spec.values[k],
        lens_pose: pose_entry(&plan.frames[k].lens_pose),
        sensor_pose: sensor_entry(&plan.frames[k]),
        files,
        complete,
        spp: side.spp,
        estimated_relative_error: side.estimated_relative_error,
        render_time_s: side.render_time_s,
        fingerprint: complete.then(|| side.fingerprint.clone()).flatten(),
        homography: HomographyEntry {
            to_reference_mm: hom.rows(),
            to_reference_px: dataset::rows_from_mat3(&hom.in_pixels(p)),
            exact: hom.depth_independent,
            traced_fit: plan.traced_fits[k],
        },
        psf_blur,
    }
}

/// The PSF blur table a ground-truth sidecar carries (`psf_blur`), if any.
fn read_psf_blur(path: &Path) -> Option<dataset::PsfBlurTable> {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    serde_json::from_value(v.get("psf_blur")?.clone()).ok()
}

/// What a traced sweep's ground-truth images hold (crate::sweep::traced_truth).
fn traced_ground_truth_info() -> dataset::GroundTruthInfo {
    dataset::GroundTruthInfo {
        channels: vec![dataset::GT_DEPTH_CHANNEL.into(), dataset::GT_COC_TRACED_CHANNEL.into(), dataset::GT_RMS_TRACED_CHANNEL.into()],
        depth_miss_value: "+inf".into(),
        coc_miss_value: dataset::COC_MISS,
        description: format!("{}; each ground-truth EXR has a .json sidecar with its fingerprint and `traced_ground_truth` (what was done, pixel counts)", super::traced_truth::TRACED_GT_DESCRIPTION),
    }
}

/// What the ground-truth images hold (the manifest's `ground_truth`).
fn ground_truth_info() -> dataset::GroundTruthInfo {
    dataset::GroundTruthInfo {
        channels: vec![dataset::GT_DEPTH_CHANNEL.into(), dataset::GT_COC_CHANNEL.into()],
        depth_miss_value: "+inf".into(),
        coc_miss_value: dataset::COC_MISS,
        description: "Z: distance (mm) along the chief ray of the pixel centre (from the entrance-pupil centre) to the first surface, +inf where the chief ray hits nothing (as the frames' Z); coc_px: major-axis diameter (pixels) of the geometric blur ellipse of that point on this frame's sensor (exit-pupil rim, 32 points, through the conjugate point), -1 where the chief ray hits nothing; each ground-truth EXR has a .json sidecar with its fingerprint".into(),
    }
}
