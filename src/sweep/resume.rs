//! What of a dataset is on disk, against the plan: complete and current, missing, or made from
//! other inputs (its sidecar's fingerprint differs). `run` resumes from it and refuses to mix
//! changed images (or re-renders them with `--rerender-changed`); the manifest reports it.

use super::manifest::frame_files;
use super::plan::SweepPlan;
use crate::camera::desc::CameraDesc;
use crate::dataset;
use crate::error::{Error, Result};
use crate::fingerprint::ImageFingerprint;
use std::path::Path;

/// A render sidecar that reads back (what the manifest takes from it).
#[derive(Clone, Debug, Default)]
pub(super) struct SidecarInfo {
    pub spp: Option<u32>,
    pub estimated_relative_error: Option<f64>,
    pub render_time_s: Option<f64>,
    pub fingerprint: Option<ImageFingerprint>,
}

pub(super) fn read_sidecar(path: &Path) -> Option<SidecarInfo> {
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    let fingerprint = v.get("fingerprint").and_then(|f| serde_json::from_value(f.clone()).ok());
    let Some(r) = v.get("render") else {
        // Ground-truth sidecars carry only the fingerprint.
        return Some(SidecarInfo { fingerprint, ..Default::default() });
    };
    Some(SidecarInfo {
        spp: r.get("spp").and_then(|x| x.as_u64()).map(|x| x as u32),
        estimated_relative_error: r.get("estimated_relative_error").and_then(|x| x.as_f64()),
        render_time_s: r.get("elapsed_s").and_then(|x| x.as_f64()),
        fingerprint,
    })
}

pub(super) fn remove_if_present(path: &Path) -> Result<()> {
    match std::fs::remove_file(path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(path, e)),
        _ => Ok(()),
    }
}

/// Remove `NAME.tmp-*` leftovers (from a killed run) of the given files.
pub(super) fn remove_stale_temps(dir: &Path, names: &[String]) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let fname = e.file_name().to_string_lossy().to_string();
        if names.iter().any(|n| fname.starts_with(&format!("{n}.tmp-"))) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}


/// The state of one image of a dataset on disk, against the plan.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum OnDisk {
    /// Complete and rendered from exactly what the plan says.
    Current,
    /// Missing or incomplete (a killed run): to be made.
    Missing,
    /// Complete but made from something else: what differs.
    Changed(Vec<String>),
}

/// Compare an image on disk with the fingerprint the plan gives it. `present`: its files exist
/// and read back (at any size); `right_size`: at the plan's size.
pub(super) fn on_disk(present: bool, right_size: bool, sidecar: Option<&SidecarInfo>, want: &ImageFingerprint) -> OnDisk {
    if !present || sidecar.is_none() {
        return OnDisk::Missing;
    }
    match sidecar.and_then(|s| s.fingerprint.as_ref()) {
        None => OnDisk::Changed(vec!["it has no fingerprint (written by an older tiltlens)".into()]),
        Some(old) => {
            let d = want.differences_from(old);
            if !d.is_empty() {
                OnDisk::Changed(d)
            } else if right_size {
                OnDisk::Current
            } else {
                // Same fingerprint, wrong size: a damaged file, redo it.
                OnDisk::Missing
            }
        }
    }
}

/// The size of an EXR image (R, G, B) on disk, from its header.
pub(super) fn exr_size(path: &Path) -> Option<(u32, u32)> {
    if !path.is_file() {
        return None;
    }
    let (w, h, names) = crate::output::read_exr_header(path).ok()?;
    ["R", "G", "B"].iter().all(|c| names.iter().any(|n| n == c)).then_some((w, h))
}

/// The size of a ground-truth EXR (both channels present) on disk, from its header.
pub(super) fn gt_size(path: &Path, traced: bool) -> Option<(u32, u32)> {
    if !path.is_file() {
        return None;
    }
    let (w, h, names) = crate::output::read_exr_header(path).ok()?;
    // A traced frame's ground truth has the traced blur channels (an older pupil-model ground
    // truth of a traced frame counts as missing and is redone).
    let coc = if traced { dataset::GT_COC_TRACED_CHANNEL } else { dataset::GT_COC_CHANNEL };
    [coc, dataset::GT_DEPTH_CHANNEL].iter().all(|c| names.iter().any(|n| n == c)).then_some((w, h))
}

pub(super) fn image_state(plan: &SweepPlan, size: Option<(u32, u32)>, sidecar: &Path, cam: &CameraDesc, rendered: bool) -> OnDisk {
    let want = (plan.base.grid.width_px, plan.base.grid.height_px);
    let side = read_sidecar(sidecar);
    on_disk(size.is_some(), size == Some(want), side.as_ref(), &plan.fingerprint(cam, rendered))
}

pub(super) fn frame_state(plan: &SweepPlan, out_dir: &Path, k: usize) -> OnDisk {
    let f = frame_files(k, plan.frames.len(), plan.spec.ground_truth);
    image_state(plan, exr_size(&out_dir.join(&f.exr)), &out_dir.join(&f.json), &plan.frames[k], true)
}

pub(super) fn gt_state(plan: &SweepPlan, path: &Path, cam: &CameraDesc) -> OnDisk {
    image_state(plan, gt_size(path, super::traced_truth::is_traced(cam)), &path.with_extension("json"), cam, false)
}

pub(super) fn pinhole_state(plan: &SweepPlan, out_dir: &Path) -> OnDisk {
    let exr = out_dir.join("reference_pinhole.exr");
    let want = (plan.base.grid.width_px, plan.base.grid.height_px);
    let size = exr_size(&exr);
    let side = read_sidecar(&exr.with_extension("json"));
    on_disk(size.is_some(), size == Some(want), side.as_ref(), &plan.fingerprint_with(&plan.pinhole_camera(), Some(&plan.pinhole_render())))
}
