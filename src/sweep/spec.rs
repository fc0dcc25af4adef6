//! The `[sweep]` table of a scene file ([`SweepSpec`], schema in the [`crate::sweep`] docs):
//! what varies, the swept values, the pivot ([`crate::camera::desc::Pivot`]), the reference pose.

use crate::camera::desc::{CameraDesc, Pivot};
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What a sweep varies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepKind {
    LensTilt,
    SensorTilt,
    SensorDistance,
}

impl SweepKind {
    pub fn name(self) -> &'static str {
        match self {
            SweepKind::LensTilt => "lens_tilt",
            SweepKind::SensorTilt => "sensor_tilt",
            SweepKind::SensorDistance => "sensor_distance",
        }
    }
    pub fn is_tilt(self) -> bool {
        self != SweepKind::SensorDistance
    }
    pub(crate) fn unit(self) -> &'static str {
        if self.is_tilt() { "deg" } else { "mm" }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
enum AxisName {
    X,
    Y,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepToml {
    kind: SweepKind,
    axis: Option<AxisName>,
    tilt_direction: Option<[f64; 2]>,
    angles_deg: Option<toml::Value>,
    offsets_mm: Option<toml::Value>,
    pivot: Option<toml::Value>,
    reference_deg: Option<f64>,
    reference_mm: Option<f64>,
    registration_plane_mm: Option<f64>,
    pinhole_reference: Option<bool>,
    pinhole_spp: Option<u32>,
    ground_truth: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RangeToml {
    from: f64,
    to: f64,
    count: usize,
}

/// The resolved `[sweep]` table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SweepSpec {
    pub kind: SweepKind,
    /// Tilts: the unit in-plane direction (dx, dy) the axis (or normal) turns towards.
    pub tilt_direction: [f64; 2],
    /// One value per frame: degrees for tilts, mm of ẑ_o offset for `sensor_distance`.
    pub values: Vec<f64>,
    /// The lens pivot along the untilted axis from the lens reference point (mm).
    pub pivot_from_reference_mm: f64,
    /// The swept value of the reference pose.
    pub reference_value: f64,
    /// Registration plane (mm in front of the reference point), when given.
    pub registration_plane_mm: Option<f64>,
    pub pinhole_reference: bool,
    /// Samples per pixel of the pinhole reference (`None`: the frames' `render.spp`). A pinhole
    /// samples no pupil, so its only noise is the pixel footprint and the lighting; the key lets
    /// a scene spend fewer samples on it (README "Speed", the full-resolution stack).
    pub pinhole_spp: Option<u32>,
    pub ground_truth: bool,
}

fn bad(scene: &Path, key: &str, value: impl std::fmt::Display, reason: &str) -> Error {
    Error::invalid(format!("sweep.{key}"), value, format!("{reason}; in {}", scene.display()))
}

fn finite(scene: &Path, key: &str, v: f64) -> Result<f64> {
    if v.is_finite() { Ok(v) } else { Err(bad(scene, key, v, "must be a finite number")) }
}

/// A list `[a, b, …]` or a range `{ from, to, count }` (count values, both ends included).
fn parse_values(scene: &Path, key: &str, v: &toml::Value) -> Result<Vec<f64>> {
    let out = match v {
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .map(|(i, x)| match x {
                toml::Value::Float(f) => finite(scene, &format!("{key}[{i}]"), *f),
                toml::Value::Integer(n) => Ok(*n as f64),
                other => Err(bad(scene, &format!("{key}[{i}]"), other, "must be a number")),
            })
            .collect::<Result<Vec<_>>>()?,
        toml::Value::Table(_) => {
            let r: RangeToml = v.clone().try_into().map_err(|e| Error::parse(scene, format!("sweep.{key}: {e}")))?;
            let from = finite(scene, &format!("{key}.from"), r.from)?;
            let to = finite(scene, &format!("{key}.to"), r.to)?;
            match r.count {
                0 => return Err(bad(scene, &format!("{key}.count"), 0, "must be ≥ 1")),
                1 if from != to => return Err(bad(scene, &format!("{key}.count"), 1, "a single value needs from = to")),
                1 => vec![from],
                n => { crate::limits::check_frames(&format!("sweep.{key}.count"), n as u64)?; (0..n).map(|k| from + (to - from) * k as f64 / (n - 1) as f64).collect() }
            }
        }
        other => return Err(bad(scene, key, other, "expected a list of numbers or { from = .., to = .., count = .. }")),
    };
    if out.is_empty() {
        return Err(bad(scene, key, "[]", "needs at least one value"));
    }
    Ok(out)
}

/// `sweep.pivot` ([`Pivot`], vocabulary in [`crate::camera::desc`]): position along the
/// untilted axis from the lens reference point; default: the camera's own pivot.
fn parse_pivot(scene: &Path, v: Option<&toml::Value>, cam: &CameraDesc) -> Result<f64> {
    let Some(v) = v else { return Ok(cam.pivot_from_reference_mm) };
    let pivot = Pivot::parse("sweep.pivot", v.clone(), &scene.display().to_string()).map_err(|e| match e {
        Error::InvalidParameter { key, value, reason } => Error::invalid(key, value, format!("{reason}; in {}", scene.display())),
        e => e,
    })?;
    let entrance = cam.pivot_from_reference_mm + cam.lens.entrance_pupil_mm;
    let exit = cam.pivot_from_reference_mm + cam.lens.exit_pupil_mm;
    Ok(pivot.from_reference_mm(entrance, exit))
}

/// Parse the raw `[sweep]` table of `scene` (for error messages) against its camera.
pub fn parse_sweep(value: &toml::Value, scene: &Path, cam: &CameraDesc) -> Result<SweepSpec> {
    let t: SweepToml = value.clone().try_into().map_err(|e| Error::parse(scene, format!("[sweep] table: {e}")))?;
    let tilt = t.kind.is_tilt();
    let forbid = |present: bool, key: &str, why: &str| -> Result<()> {
        if present { Err(bad(scene, key, "(given)", why)) } else { Ok(()) }
    };
    let tilt_direction = if tilt {
        forbid(t.offsets_mm.is_some(), "offsets_mm", "goes with kind = \"sensor_distance\"; tilt sweeps take angles_deg")?;
        forbid(t.reference_mm.is_some(), "reference_mm", "goes with kind = \"sensor_distance\"; tilt sweeps take reference_deg")?;
        match (t.axis, t.tilt_direction) {
            (Some(_), Some(_)) => return Err(bad(scene, "tilt_direction", "(given)", "give either axis or tilt_direction, not both")),
            (Some(AxisName::X), None) | (None, None) => [0.0, 1.0],
            (Some(AxisName::Y), None) => [1.0, 0.0],
            (None, Some(d)) => {
                let (x, y) = (finite(scene, "tilt_direction[0]", d[0])?, finite(scene, "tilt_direction[1]", d[1])?);
                let n = x.hypot(y);
                if !(n > 0.0) {
                    return Err(bad(scene, "tilt_direction", format!("{d:?}"), "must be a non-zero direction"));
                }
                [x / n, y / n]
            }
        }
    } else {
        forbid(t.axis.is_some(), "axis", "goes with tilt sweeps")?;
        forbid(t.tilt_direction.is_some(), "tilt_direction", "goes with tilt sweeps")?;
        forbid(t.angles_deg.is_some(), "angles_deg", "goes with tilt sweeps; sensor_distance takes offsets_mm")?;
        forbid(t.reference_deg.is_some(), "reference_deg", "goes with tilt sweeps; sensor_distance takes reference_mm")?;
        [0.0, 1.0]
    };
    let (key, raw) = if tilt { ("angles_deg", t.angles_deg.as_ref()) } else { ("offsets_mm", t.offsets_mm.as_ref()) };
    let raw = raw.ok_or_else(|| Error::missing(format!("sweep.{key}"), scene.display().to_string()))?;
    let values = parse_values(scene, key, raw)?;
    if tilt {
        if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| v.abs() >= 89.0) {
            return Err(bad(scene, &format!("angles_deg[{i}]"), v, "tilts must lie within ±89 degrees"));
        }
    }
    let reference_value = if tilt {
        finite(scene, "reference_deg", t.reference_deg.unwrap_or(0.0))?
    } else {
        finite(scene, "reference_mm", t.reference_mm.unwrap_or(0.0))?
    };
    let registration_plane_mm = match t.registration_plane_mm {
        Some(d) => {
            let d = finite(scene, "registration_plane_mm", d)?;
            if !(d > 0.0) {
                return Err(bad(scene, "registration_plane_mm", d, "must be > 0 (mm in front of the lens reference point)"));
            }
            Some(d)
        }
        None => None,
    };
    let pinhole_spp = match t.pinhole_spp {
        Some(0) => return Err(bad(scene, "pinhole_spp", 0, "must be ≥ 1 (samples per pixel of the pinhole reference)")),
        Some(_) if t.pinhole_reference != Some(true) => {
            return Err(bad(scene, "pinhole_spp", "(given)", "goes with pinhole_reference = true"));
        }
        n => n,
    };
    Ok(SweepSpec {
        kind: t.kind,
        tilt_direction,
        values,
        pivot_from_reference_mm: parse_pivot(scene, t.pivot.as_ref(), cam)?,
        reference_value,
        registration_plane_mm,
        pinhole_reference: t.pinhole_reference.unwrap_or(false),
        pinhole_spp,
        ground_truth: t.ground_truth.unwrap_or(false),
    })
}
