//! The on-disk layout of a sweep dataset: the `manifest.json` types, and the small file helpers
//! the sweep and fusion stages share (EXR files with arbitrary float channels, 8-bit PNGs, a tiny
//! bitmap font for contact-sheet labels).
//!
//! The layout itself (directories, file names, channel names, how to load it with numpy) is
//! documented in [`crate::sweep`]. Everything here is plain serialisable data: the manifest is
//! written by [`crate::sweep::run_sweep`] and read back by [`crate::sweep::fuse_dataset`] (and by
//! any user script), so every field has a unit in its name or a doc comment saying what it is.
//! Paths inside the manifest are relative to the dataset directory.

use crate::error::{Error, Result};
use crate::output::write_atomic;
use crate::settings::RenderConfig;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// File name of the manifest inside a dataset directory.
pub(crate) const MANIFEST_FILE: &str = "manifest.json";
/// Bumped whenever a manifest field changes meaning (2: per-image fingerprints; depth misses +∞
/// in ground truth as in the frames).
pub(crate) const MANIFEST_FORMAT_VERSION: u32 = 2;
/// Depth (every `Z` channel of a dataset: frames, pinhole reference, ground truth) where nothing
/// is hit: +∞, the OpenEXR convention for Z, so `np.isfinite(Z)` is the hit mask everywhere.
pub(crate) const DEPTH_MISS: f32 = f32::INFINITY;
/// Circle of confusion where the chief ray hits nothing (no surface, no blur): −1, finite so a
/// CoC histogram or mean over a frame shows the misses instead of being poisoned by them.
pub(crate) const COC_MISS: f32 = -1.0;
/// Ground-truth EXR channel names.
pub(crate) const GT_DEPTH_CHANNEL: &str = "Z";
pub(crate) const GT_COC_CHANNEL: &str = "coc_px";
/// The traced ground truth's blur channels (`model = "traced"`, crate::sweep::traced_truth):
/// the traced spot's whole extent and its RMS radius (pixels).
pub(crate) const GT_COC_TRACED_CHANNEL: &str = "coc_traced_px";
pub(crate) const GT_RMS_TRACED_CHANNEL: &str = "rms_traced_px";

/// The whole manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format_version: u32,
    pub software: Software,
    /// The scene file the dataset was rendered from (as given on the command line).
    pub scene: String,
    /// The resolved camera at the sweep's base pose (`scene::description::CameraDesc`, after the
    /// sweep's pivot and scale overrides), as JSON.
    pub camera: serde_json::Value,
    /// Render settings actually used (after overrides), as the flat `[render]` table
    /// (crate::settings).
    pub render: RenderConfig,
    pub pixel_mapping: PixelMapping,
    pub sweep: SweepSummary,
    pub reference: ReferenceEntry,
    pub registration: Registration,
    pub frames: Vec<FrameEntry>,
    /// The all-in-focus pinhole image of the reference view, when the sweep asks for one.
    pub reference_pinhole: Option<ImageFiles>,
    pub ground_truth: Option<GroundTruthInfo>,
    /// `contact_sheet.png` once every frame is complete.
    pub contact_sheet: Option<String>,
    /// True when every frame (and the pinhole reference and ground truth, if enabled) exists.
    pub complete: bool,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Software {
    pub name: String,
    pub version: String,
}

impl Software {
    pub fn this() -> Self {
        Software { name: env!("CARGO_PKG_NAME").into(), version: env!("CARGO_PKG_VERSION").into() }
    }
}

/// The pixel ↔ sensor-frame {I} mapping (CONVENTIONS.md).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PixelMapping {
    pub pixel_pitch_mm: f64,
    pub width_px: u32,
    pub height_px: u32,
    /// Row-major 3 x 3: homogeneous {I} (x_I, y_I, 1) in mm → pixel (col, row, 1).
    pub pixel_from_sensor: [[f64; 3]; 3],
    /// Its inverse: pixel → {I} mm.
    pub sensor_from_pixel: [[f64; 3]; 3],
    /// How the axes run, in words.
    pub columns: String,
    pub rows: String,
    pub pixel_centres: String,
}

/// A lens or sensor orientation in both forms (the matrix is authoritative).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub tilt_x_deg: f64,
    pub tilt_y_deg: f64,
    /// Row-major rotation; columns = the rotated frame's axes in {C}.
    pub rotation: [[f64; 3]; 3],
}

/// Sensor pose: pivot distance ẑ_o from the lens pivot and orientation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SensorPoseEntry {
    pub distance_mm: f64,
    pub tilt_x_deg: f64,
    pub tilt_y_deg: f64,
    pub rotation: [[f64; 3]; 3],
}

/// What the sweep varies.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSummary {
    /// "lens_tilt" | "sensor_tilt" | "sensor_distance".
    pub kind: String,
    /// The swept values, one per frame: angles (deg) for tilts, sensor offsets (mm) otherwise.
    pub values: Vec<f64>,
    /// "deg" or "mm".
    pub unit: String,
    /// Tilt sweeps: the in-plane direction (dx, dy) the axis turns towards for positive angles.
    pub tilt_direction: Option<[f64; 2]>,
    /// Tilt sweeps: the rotation axis in {C} (unit; right-handed, positive angle).
    pub rotation_axis: Option<[f64; 3]>,
    /// The lens pivot (origin of {C}) along the untilted axis from the lens reference point (mm).
    pub pivot_from_reference_mm: f64,
    /// The same pivot measured from the entrance pupil (0 = rotation about the entrance pupil).
    pub pivot_from_entrance_pupil_mm: f64,
    /// `world_from_camera` (4 x 4 rows), {C} → world mm.
    pub world_from_camera: [[f64; 4]; 4],
}

/// The pose every frame is registered onto.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReferenceEntry {
    /// The swept value of the reference pose (deg or mm, as `sweep.unit`).
    pub value: f64,
    /// The frame rendered at that value, if any.
    pub frame: Option<usize>,
    pub lens_pose: Pose,
    pub sensor_pose: SensorPoseEntry,
}

/// How frames map onto the reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Registration {
    /// True when every frame's homography is exact for all depths (lens turning about its
    /// entrance pupil, or a sensor-only sweep): the paper's Eq. 22 case.
    pub homography_exact: bool,
    /// When not exact: the object plane the homographies are exact for.
    pub registration_plane: Option<PlaneEntry>,
    /// "frame_to_reference": H maps a frame's coordinates to the reference's.
    pub direction: String,
}

/// A fronto-parallel object plane.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlaneEntry {
    /// z_o of the plane in {C} (negative: in front of the lens).
    pub z_camera_mm: f64,
    /// Distance in front of the lens reference point (the first lens surface for a prescription).
    pub distance_from_reference_mm: f64,
    pub normal: [f64; 3],
}

/// One frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameEntry {
    pub index: usize,
    /// The swept value (deg or mm, as `sweep.unit`).
    pub value: f64,
    pub lens_pose: Pose,
    pub sensor_pose: SensorPoseEntry,
    pub files: FrameFiles,
    /// The frame's EXR exists and reads back (and its ground truth, when enabled).
    pub complete: bool,
    /// From the frame's sidecar, when complete.
    pub spp: Option<u32>,
    pub estimated_relative_error: Option<f64>,
    pub render_time_s: Option<f64>,
    /// What the frame was rendered from (`crate::fingerprint`), as read from its sidecar; a
    /// complete frame's fingerprint always equals the one this manifest's settings give.
    #[serde(default)]
    pub fingerprint: Option<crate::fingerprint::ImageFingerprint>,
    pub homography: HomographyEntry,
    /// The real blur at the image centre over depth when `[camera.optics]` adds diffraction,
    /// aberrations or an aperture shape (crate::sweep::ground_truth::psf_blur_table), read from
    /// the frame's ground-truth sidecar; absent without such optics or ground truth (an
    /// additive field: older manifests and readers are unaffected).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub psf_blur: Option<PsfBlurTable>,
}

/// Encircled-energy radii of the optics' point image at the image centre, over depth.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PsfBlurTable {
    pub description: String,
    /// Distance (mm) from the entrance-pupil centre along the image centre's chief ray.
    pub depth_mm: Vec<f64>,
    /// Geometric blur-ellipse major-axis diameter (pixels) at each depth (circular pupil).
    pub geometric_coc_px: Vec<f64>,
    /// Camera samples per depth the radii are quantiles of.
    pub samples: usize,
    /// One per PSF wavelength (R, G, B when three are given).
    pub channels: Vec<PsfBlurChannel>,
}

/// One wavelength's column of a [`PsfBlurTable`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PsfBlurChannel {
    pub wavelength_nm: f64,
    /// Radius (pixels) holding 50 % of the point image's energy, per depth.
    pub ee50_radius_px: Vec<f64>,
    /// Radius (pixels) holding 80 %, per depth.
    pub ee80_radius_px: Vec<f64>,
}

/// Paths relative to the dataset directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameFiles {
    pub exr: String,
    pub png: String,
    pub json: String,
    pub ground_truth: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageFiles {
    pub exr: String,
    pub png: String,
    pub json: String,
    /// Ground truth of the reference pose (real aperture), when enabled.
    pub ground_truth: Option<String>,
}

/// The map from this frame onto the reference frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HomographyEntry {
    /// Row-major 3 x 3 on homogeneous {I} mm, normalised so that [2][2] = 1.
    pub to_reference_mm: [[f64; 3]; 3],
    /// The same map on pixel coordinates (col, row, centres at half-integers).
    pub to_reference_px: [[f64; 3]; 3],
    /// Exact for every depth (else exact only on `registration.registration_plane`).
    pub exact: bool,
    /// `model = "traced"` frames only: the map above is a least-squares fit to traced chief-ray
    /// points of the registration plane (crate::sweep::traced_truth), this is its fit; absent
    /// for the pupil model (an additive field: older manifests and readers are unaffected).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub traced_fit: Option<TracedHomographyFit>,
}

/// How well a homography describes a traced frame's map onto the reference.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TracedHomographyFit {
    /// Correspondences fitted (reference-image positions whose real chief rays reach the plane).
    pub points: usize,
    /// Distance (reference pixels) between the fitted map of a traced frame point and the
    /// reference point it corresponds to: RMS and largest (the distortion change no homography
    /// models).
    pub rms_residual_px: f64,
    pub max_residual_px: f64,
    /// Largest distance (reference pixels) between the fitted map and the pupil model's at the
    /// same frame points.
    pub max_difference_from_pupil_model_px: f64,
    /// The pupil model's homography (row-major, {I} mm) for comparison.
    pub pupil_model_to_reference_mm: [[f64; 3]; 3],
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroundTruthInfo {
    /// EXR channel names in each ground-truth file.
    pub channels: Vec<String>,
    /// What the depth channel holds where the chief ray hits nothing: `"+inf"` (JSON has no ∞).
    pub depth_miss_value: String,
    /// What the CoC channel holds there ([`COC_MISS`]).
    pub coc_miss_value: f32,
    pub description: String,
}

/// Read a manifest.
pub fn read_manifest(path: &Path) -> Result<Manifest> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::parse(path, format!("not a tiltlens manifest: {e}")))
}

/// Row-major rows → glam matrix.
pub fn mat3_from_rows(rows: &[[f64; 3]; 3]) -> glam::DMat3 {
    glam::DMat3::from_cols_array_2d(rows).transpose()
}

/// glam matrix → row-major rows.
pub(crate) fn rows_from_mat3(m: &glam::DMat3) -> [[f64; 3]; 3] {
    m.transpose().to_cols_array_2d()
}

// ---------------------------------------------------------------------------------------------
// EXR with arbitrary float channels (ground truth), and 8-bit PNGs (index maps).

// EXR channel I/O lives with the rest of the EXR code.
pub use crate::output::{read_exr_channels, write_exr_channels, ExrChannels};

/// Write an 8-bit RGB PNG from ready-made display values (no colour conversion), atomically.
pub(crate) fn write_png_rgb8(path: &Path, width: u32, height: u32, rgb: &[[u8; 3]]) -> Result<()> {
    use image::ImageEncoder;
    if width == 0 || height == 0 || rgb.len() != width as usize * height as usize {
        return Err(Error::invalid(format!("{}: image", path.display()), format!("{width}x{height}, {} pixels", rgb.len()), "size and data must agree and be non-empty"));
    }
    let bytes: Vec<u8> = rgb.iter().flatten().copied().collect();
    write_atomic(path, |out| {
        image::codecs::png::PngEncoder::new(out)
            .write_image(&bytes, width, height, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::parse(path, format!("PNG encoding failed: {e}")))
    })
}

/// A perceptually ordered colour map (anchors of matplotlib's viridis, linearly interpolated):
/// t in [0, 1] → 8-bit sRGB.
pub(crate) fn colormap(t: f64) -> [u8; 3] {
    const A: [[f64; 3]; 9] = [
        [68.0, 1.0, 84.0],
        [71.0, 44.0, 122.0],
        [59.0, 81.0, 139.0],
        [44.0, 113.0, 142.0],
        [33.0, 144.0, 141.0],
        [39.0, 173.0, 129.0],
        [92.0, 200.0, 99.0],
        [170.0, 220.0, 50.0],
        [253.0, 231.0, 37.0],
    ];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let x = t * (A.len() - 1) as f64;
    let i = (x.floor() as usize).min(A.len() - 2);
    let f = x - i as f64;
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (A[i][c] * (1.0 - f) + A[i + 1][c] * f).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// Glyphs of a 3 x 5 bitmap font for labels: digits, '+', '-', '.', ' ', and a few letters.
/// Each glyph is 5 rows of 3 bits (MSB = left).
fn glyph(c: char) -> Option<[u8; 5]> {
    Some(match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 2, 2],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '+' => [0, 2, 7, 2, 0],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        ' ' => [0, 0, 0, 0, 0],
        'm' => [0, 0, 7, 7, 5],
        'd' => [1, 1, 7, 5, 7],
        'e' => [7, 5, 7, 4, 7],
        'g' => [7, 5, 7, 1, 6],
        _ => return None,
    })
}

/// Draw `text` into a linear RGB image at (x0, y0) (top-left), `scale` screen pixels per font
/// pixel, white on a black box. Characters without a glyph are skipped; drawing is clipped.
pub(crate) fn draw_label(img: &mut crate::raster::Image, x0: u32, y0: u32, scale: u32, text: &str) {
    let s = scale.max(1);
    let chars: Vec<[u8; 5]> = text.chars().filter_map(glyph).collect();
    let (bw, bh) = ((chars.len() as u32 * 4 + 1) * s, 7 * s);
    for y in y0..(y0 + bh).min(img.height) {
        for x in x0..(x0 + bw).min(img.width) {
            img.set(x, y, [0.0; 3]);
        }
    }
    for (k, g) in chars.iter().enumerate() {
        for (r, bits) in g.iter().enumerate() {
            for c in 0..3u32 {
                if bits & (4 >> c) == 0 {
                    continue;
                }
                for dy in 0..s {
                    for dx in 0..s {
                        let x = x0 + (1 + k as u32 * 4 + c) * s + dx;
                        let y = y0 + (1 + r as u32) * s + dy;
                        if x < img.width && y < img.height {
                            img.set(x, y, [1.0; 3]);
                        }
                    }
                }
            }
        }
    }
}
