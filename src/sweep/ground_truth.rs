//! Exact per-pixel ground truth of a frame: depth along the chief ray and the geometric blur.
//!
//! For every pixel centre the chief ray (inverse of Eq. 12: from the entrance-pupil centre E
//! through the conjugate of the sensor point) is traced to its first hit X with the BVH; the
//! depth is |X − E| (mm). The blur of X on this frame's sensor is the section of the image-side
//! cone with apex at the conjugate point X' = K·X (the lens's collineation, optics::imaging) and
//! base the exit-pupil disk: the lines from [`RIM_POINTS`] points of the (lens-rotated) exit-pupil
//! rim through X' are intersected with the sensor plane, and the largest distance between two of
//! those points is the ellipse's major-axis diameter (exact for an even count when the section is
//! centrally symmetric, e.g. an untilted sensor; otherwise within (1 − cos(π/32)) ≈ 0.5 %).
//! Values are in pixels. Misses get depth [`crate::dataset::DEPTH_MISS`] (+∞, as the frames' Z)
//! and CoC [`crate::dataset::COC_MISS`] (−1); a
//! blur larger than the sensor diagonal (a cone nearly parallel to the sensor) is capped there.
//!
//! Frames with `[camera.optics] model = "traced"` get the real lens's ground truth instead
//! ([`crate::sweep::traced_truth`]): depth along the real chief ray and the traced spot
//! (`coc_traced_px`, `rms_traced_px`, in [`GroundTruth::traced`]).

use crate::accel::{Accel, Ray};
use crate::integrator::first_visible_distance;
use crate::scene::Scene;
use crate::dataset::{COC_MISS, DEPTH_MISS};
use crate::error::Result;
use crate::optics::imaging::{chief_ray_for_sensor_point, collineation, pupil_centres};
use crate::optics::{LensPose, SensorPose};
use crate::camera::desc::CameraDesc;
use glam::DVec3;
use rayon::prelude::*;

/// Exit-pupil rim points used for the blur ellipse.
pub const RIM_POINTS: usize = 32;

/// Ground-truth maps of one frame, row-major like the image.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    pub width: u32,
    pub height: u32,
    /// Depth (mm) along the chief ray to the first hit, or the miss value.
    pub depth_mm: Vec<f32>,
    /// Blur-ellipse major-axis diameter (pixels), or the miss value; for a traced frame the
    /// traced spot's extent (`coc_traced_px`).
    pub coc_px: Vec<f32>,
    /// `model = "traced"`: the traced spot's RMS radius (pixels) and what the traced ground
    /// truth did; `None` for the pupil model.
    pub traced: Option<TracedGroundTruth>,
}

/// The layers only a traced frame's ground truth has.
#[derive(Clone, Debug, PartialEq)]
pub struct TracedGroundTruth {
    pub rms_px: Vec<f32>,
    pub info: super::traced_truth::TracedGroundTruthInfo,
}

/// The blur (major-axis diameter in mm on the sensor) of a point X (homogeneous conjugate
/// `xp`, in {C}) for the given exit-pupil rim points, capped at `cap_mm`.
pub fn blur_diameter_mm(xp: glam::DVec4, rim: &[DVec3], sensor: &SensorPose, cap_mm: f64) -> f64 {
    match rim_images_mm(xp, rim, sensor) {
        Some((xs, ys, m)) => max_pair_distance_mm(xs, ys, m).min(cap_mm),
        None => cap_mm,
    }
}

/// Sensor coordinates (mm; x and y apart, so the pair loop vectorises) of the images of the
/// first `m` ≤ [`RIM_POINTS`] rim points, seen from X: `None` when a line through X is parallel
/// to the sensor or lands at infinity (the blur is then the cap).
pub fn rim_images_mm(xp: glam::DVec4, rim: &[DVec3], sensor: &SensorPose) -> Option<([f64; RIM_POINTS], [f64; RIM_POINTS], usize)> {
    let n = sensor.normal();
    let t = sensor.pivot();
    let (mut xs, mut ys) = ([0.0f64; RIM_POINTS], [0.0f64; RIM_POINTS]);
    let m = rim.len().min(RIM_POINTS);
    for (i, r) in rim.iter().take(m).enumerate() {
        // The line r + s·δ through X' (δ valid for X' at infinity too).
        let delta = xp.truncate() - xp.w * *r;
        let den = n.dot(delta);
        if !(den.abs() > 1e-300) {
            return None;
        }
        let s = n.dot(t - *r) / den;
        let q = sensor.sensor_from_camera(*r + delta * s);
        if !q.is_finite() {
            return None;
        }
        xs[i] = q.x;
        ys[i] = q.y;
    }
    Some((xs, ys, m))
}

/// The largest distance between two of the first `m` points (finite coordinates).
///
/// Unused slots repeat point 0, so they add only distances already in the set. Every unordered
/// pair {i, i + o mod 32} is visited for the offsets o = 1..=16, as (i, i + o) over all 32 i at
/// once (the doubled arrays make that slice contiguous): fixed trip counts and one running
/// maximum per i, which the compiler vectorises (the plain i < j double loop took ≈ 10 k
/// instructions per pixel, most of the ground truth, README "Speed"). Every point is finite, so
/// no d is NaN, (a − b)² and (b − a)² are the same bits and a maximum does not depend on the
/// order it is taken in: the result is the double loop's, bit for bit (tests/sweep_stack.rs).
pub fn max_pair_distance_mm(mut xs: [f64; RIM_POINTS], mut ys: [f64; RIM_POINTS], m: usize) -> f64 {
    for k in m.max(1)..RIM_POINTS {
        xs[k] = xs[0];
        ys[k] = ys[0];
    }
    let (mut xs2, mut ys2) = ([0.0f64; 2 * RIM_POINTS], [0.0f64; 2 * RIM_POINTS]);
    xs2[..RIM_POINTS].copy_from_slice(&xs);
    xs2[RIM_POINTS..].copy_from_slice(&xs);
    ys2[..RIM_POINTS].copy_from_slice(&ys);
    ys2[RIM_POINTS..].copy_from_slice(&ys);
    let mut acc = [0.0f64; RIM_POINTS];
    for o in 1..=RIM_POINTS / 2 {
        let (xo, yo) = (&xs2[o..o + RIM_POINTS], &ys2[o..o + RIM_POINTS]);
        for i in 0..RIM_POINTS {
            let (dx, dy) = (xs[i] - xo[i], ys[i] - yo[i]);
            let d = dx * dx + dy * dy;
            acc[i] = if d > acc[i] { d } else { acc[i] };
        }
    }
    acc.iter().fold(0.0f64, |b, &a| if a > b { a } else { b }).sqrt()
}

/// The exit-pupil rim of a lens pose, in {C}.
pub fn exit_pupil_rim(desc: &CameraDesc, pose: &LensPose) -> Vec<DVec3> {
    let (_, eh) = pupil_centres(&desc.lens, pose);
    let a = 0.5 * desc.lens.exit_pupil_diameter_mm();
    let r = pose.rotation.0;
    (0..RIM_POINTS)
        .map(|k| {
            let phi = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
            eh + r * DVec3::new(a * phi.cos(), a * phi.sin(), 0.0)
        })
        .collect()
}

/// Compute the ground truth of a camera pose against a scene and its BVH. The depth is that of
/// the first surface the camera sees: alpha-masked texels are passed as the renderer's camera
/// rays pass them ([`crate::integrator::Integrator::first_visible_distance`], the through-focus probe's rule), so
/// the layer agrees with the frames' own `Z`.
pub fn ground_truth(desc: &CameraDesc, scene: &Scene, accel: &Accel) -> Result<GroundTruth> {
    // (An integrator's own test, without building its light sampler.)
    let any_alpha = scene.materials.iter().any(|m| m.has_alpha());
    let visible = |r: &Ray| if any_alpha { first_visible_distance(scene, accel, r) } else { accel.intersect(r).map(|h| h.t) };
    if let Some(lens) = super::traced_truth::TracedLens::new(desc)? {
        let (depth_mm, coc_px, rms_px, info) = super::traced_truth::traced_layers(&lens, &visible);
        return Ok(GroundTruth { width: desc.grid.width_px, height: desc.grid.height_px, depth_mm, coc_px, traced: Some(TracedGroundTruth { rms_px, info }) });
    }
    let pose = LensPose { rotation: desc.lens_pose.rotation("camera.lens.rotation")? };
    let sensor = SensorPose::new(desc.sensor_distance_mm, desc.sensor_pose.rotation("camera.sensor.rotation")?)?;
    let grid = desc.grid;
    let (w, h) = (grid.width_px as usize, grid.height_px as usize);
    let world = desc.world_from_camera();
    let camera_from_world = world.inverse();
    let k = collineation(&desc.lens, &pose);
    let rim = exit_pupil_rim(desc, &pose);
    let pinhole = desc.lens.is_pinhole();
    let cap_mm = grid.width_mm().hypot(grid.height_mm());
    let mut depth = vec![DEPTH_MISS; w * h];
    let mut coc = vec![COC_MISS; w * h];
    depth.par_chunks_mut(w).zip(coc.par_chunks_mut(w)).enumerate().for_each(|(row, (drow, crow))| {
        for col in 0..w {
            let s = grid.sensor_from_pixel(col as f64 + 0.5, row as f64 + 0.5);
            let Ok((e, d)) = chief_ray_for_sensor_point(&desc.lens, &pose, &sensor, s.x, s.y) else { continue };
            let o = world.transform_point3(e);
            let dir = world.transform_vector3(d).normalize();
            let Some(t) = visible(&Ray::new(o.as_vec3(), dir.as_vec3())) else { continue };
            let t = t as f64;
            drow[col] = t as f32;
            if pinhole {
                crow[col] = 0.0;
                continue;
            }
            let x = camera_from_world.transform_point3(o + dir * t);
            let xp = k * x.extend(1.0);
            crow[col] = (blur_diameter_mm(xp, &rim, &sensor, cap_mm) / grid.pixel_pitch_mm) as f32;
        }
    });
    Ok(GroundTruth { width: grid.width_px, height: grid.height_px, depth_mm: depth, coc_px: coc, traced: None })
}

// ---------------------------------------------------------------------------------------------
// The real blur when `[camera.optics]` adds to the geometric camera.

/// Depths of a frame's PSF blur table ([`psf_blur_table`]).
pub const BLUR_TABLE_DEPTHS: usize = 32;
/// Camera samples per depth: the EE radii are quantiles of this many landing points (a 4-D
/// Kronecker low-discrepancy set, so the table is the same on every run and machine).
pub const BLUR_TABLE_SAMPLES: usize = 1 << 16;

/// [`BLUR_TABLE_DEPTHS`] depths evenly spaced from the smallest to the largest finite depth of a
/// ground truth's depth layer; `None` when the chief rays hit nothing.
pub fn blur_table_depths_mm(gt: &GroundTruth) -> Option<Vec<f64>> {
    let (lo, hi) = gt.depth_mm.iter().filter(|z| z.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &z| (lo.min(z as f64), hi.max(z as f64)));
    (lo <= hi).then(|| (0..BLUR_TABLE_DEPTHS).map(|i| lo + (hi - lo) * i as f64 / (BLUR_TABLE_DEPTHS - 1) as f64).collect())
}

/// Point i of the 4-D Kronecker (R4) sequence: frac(½ + i·φ₄⁻ᵏ), φ₄ the root of x⁵ = x + 1
/// (Roberts 2018): deterministic and evenly spread in all four dimensions.
fn kronecker4(i: usize) -> [f64; 4] {
    const PHI: f64 = 1.167_303_978_261_418_7;
    let mut out = [0.0; 4];
    let mut a = 1.0;
    for v in out.iter_mut() {
        a /= PHI;
        *v = (0.5 + a * i as f64).fract();
    }
    out
}

/// The image of a point at each of `depths_mm` along the image centre's chief ray, as the
/// camera with `desc.optics` forms it (crate::psf): the geometric ray of each exit-pupil point
/// (the aperture shape's, sampled as the camera samples it) through the point's conjugate
/// X' = K·X meets the sensor at g; the camera's shift s (the transverse ray aberration of
/// the wavefront, plus the diffraction PSF offset sampled from the same PSF, both in the lens's
/// transverse plane with the camera's û and field at the sensor pivot) moves it to g + s (the
/// camera re-aims the ray for x̂ at x̂ − s). With through-focus tables (diffraction, rotationally
/// symmetric pupil, |W020| within the tables) the point's image is instead the exact PSF of its
/// defocus about its chief image g₀, plus the geometric shift: g₀ + ε + Δ. The 50 % and 80 % encircled-energy radii about the
/// landing points' centroid, in pixels, per PSF wavelength; equal weight per pupil area (the
/// radiance camera's; the irradiance weight varies < 1e-3 over the pupil at the image centre).
/// `None` when the optics add nothing (off, or `model = "traced"`, whose blur is the
/// prescription's) or the lens is a pinhole.
pub fn psf_blur_table(desc: &CameraDesc, depths_mm: &[f64]) -> Result<Option<crate::dataset::PsfBlurTable>> {
    use crate::psf::{CameraModel, WaveOptics};
    if desc.optics.is_off() || desc.optics.model == CameraModel::Traced || desc.lens.is_pinhole() {
        return Ok(None);
    }
    let w = WaveOptics::shared(&desc.optics)?;
    let pose = LensPose { rotation: desc.lens_pose.rotation("camera.lens.rotation")? };
    let sensor = SensorPose::new(desc.sensor_distance_mm, desc.sensor_pose.rotation("camera.sensor.rotation")?)?;
    let grid = desc.grid;
    let (e, d) = chief_ray_for_sensor_point(&desc.lens, &pose, &sensor, 0.0, 0.0)?;
    let d = d.normalize();
    let k = collineation(&desc.lens, &pose);
    let (_, eh) = pupil_centres(&desc.lens, &pose);
    let a = 0.5 * desc.lens.exit_pupil_diameter_mm();
    let r = pose.rotation.0;
    let (lens_x, lens_y, axis) = (r.x_axis, r.y_axis, r.z_axis);
    let t = sensor.pivot();
    let n = sensor.normal();
    // û and the Seidel field at the image centre, as the camera computes them per ray.
    let rel = t - eh;
    let uh = rel.dot(axis);
    let inv_h_max = 2.0 / grid.width_mm().hypot(grid.height_mm());
    let field = (rel.dot(lens_x) * inv_h_max, rel.dot(lens_y) * inv_h_max);
    let cap_mm = grid.width_mm().hypot(grid.height_mm());
    let rim = exit_pupil_rim(desc, &pose);
    // Per sample: the exit-pupil point and its geometric shift (independent of depth).
    let samples: Vec<([f64; 4], DVec3, (f64, f64))> = (0..BLUR_TABLE_SAMPLES)
        .map(|i| {
            let u = kronecker4(i);
            let (dx, dy) = if w.aperture.is_disk() { crate::sampling::concentric_disk(u[0], u[1]) } else { w.aperture.sample(u[0], u[1]) };
            let ehat = eh + r * DVec3::new(a * dx, a * dy, 0.0);
            let eps = if w.any_geometric {
                crate::optics::wavefront::transverse_ray_aberration_mm(w.geometric_gradient(dx, dy, field), w.reference_wavelength_mm, uh, a)
            } else {
                (0.0, 0.0)
            };
            (u, ehat, eps)
        })
        .collect();
    // One column per PSF (or the reference wavelength without diffraction), with its
    // through-focus tables where the pupil is rotationally symmetric.
    let channels: Vec<(f64, Option<&crate::psf::Psf>, Option<&crate::psf::ThroughFocus>)> = if w.diffraction() {
        w.wavelengths_mm.iter().zip(&w.psfs).enumerate().map(|(c, (&l, p))| (l, Some(p), w.through_focus.get(c))).collect()
    } else {
        vec![(w.reference_wavelength_mm, None, None)]
    };
    let mut out_channels = Vec::new();
    for (lambda_mm, psf, tf) in channels {
        let kpsf = lambda_mm * uh / (2.0 * a);
        let shifts: Vec<DVec3> = samples
            .iter()
            .map(|(u, _, eps)| {
                let mut s = *eps;
                if let Some(p) = psf {
                    let dl = p.sample(u[2], u[3]);
                    s.0 += dl.0 * kpsf;
                    s.1 += dl.1 * kpsf;
                }
                lens_x * s.0 + lens_y * s.1
            })
            .collect();
        let radii: Vec<(f64, f64)> = depths_mm
            .par_iter()
            .map(|&z| {
                let xp = k * (e + d * z).extend(1.0);
                let mut pts: Vec<(f64, f64)> = Vec::with_capacity(samples.len());
                // Through focus (as the camera): the point's image is the exact PSF of its
                // defocus W020 = (a²/2λ)(1/û_q − 1/û_s) about its chief image, plus the
                // geometric field-dependent shift; every pupil sample lands there.
                let q = xp.truncate() / xp.w;
                let uq = (q - eh).dot(axis);
                let w020 = 0.5 * a * a * (1.0 / uq - 1.0 / uh) / lambda_mm;
                if let Some(tf) = tf.filter(|tf| xp.w != 0.0 && uq > 0.0 && tf.covers(w020)) {
                    let delta = q - eh;
                    let chief = eh + delta * (n.dot(t - eh) / n.dot(delta));
                    for (u, _, eps) in &samples {
                        let dl = tf.sample(w020, u[2], u[3]);
                        let s = lens_x * (eps.0 + dl.0 * kpsf) + lens_y * (eps.1 + dl.1 * kpsf);
                        let p = sensor.sensor_from_camera(chief + s);
                        if p.x.is_finite() && p.y.is_finite() {
                            pts.push((p.x, p.y));
                        }
                    }
                }
                let through_focus = !pts.is_empty();
                for ((_, ehat, _), s) in samples.iter().zip(&shifts).filter(|_| !through_focus) {
                    let delta = xp.truncate() - xp.w * *ehat;
                    let den = n.dot(delta);
                    let q = sensor.sensor_from_camera(*ehat + delta * (n.dot(t - *ehat) / den) + *s);
                    if q.x.is_finite() && q.y.is_finite() {
                        pts.push((q.x, q.y));
                    }
                }
                if pts.len() < samples.len() / 2 {
                    return (cap_mm, cap_mm);
                }
                let m = pts.len() as f64;
                let c = pts.iter().fold((0.0, 0.0), |c, p| (c.0 + p.0 / m, c.1 + p.1 / m));
                let mut rr: Vec<f64> = pts.iter().map(|p| (p.0 - c.0).hypot(p.1 - c.1)).collect();
                rr.sort_by(f64::total_cmp);
                // Smallest radius holding at least the fraction q of the landing points.
                let at = |q: f64| rr[((q * m).ceil() as usize).clamp(1, rr.len()) - 1].min(cap_mm);
                (at(0.5), at(0.8))
            })
            .collect();
        let px = grid.pixel_pitch_mm;
        out_channels.push(crate::dataset::PsfBlurChannel {
            wavelength_nm: lambda_mm * 1e6,
            ee50_radius_px: radii.iter().map(|r| r.0 / px).collect(),
            ee80_radius_px: radii.iter().map(|r| r.1 / px).collect(),
        });
    }
    let geometric_coc_px = depths_mm.iter().map(|&z| blur_diameter_mm(k * (e + d * z).extend(1.0), &rim, &sensor, cap_mm) / grid.pixel_pitch_mm).collect();
    Ok(Some(crate::dataset::PsfBlurTable {
        description: PSF_BLUR_DESCRIPTION.into(),
        depth_mm: depths_mm.to_vec(),
        geometric_coc_px,
        samples: BLUR_TABLE_SAMPLES,
        channels: out_channels,
    }))
}

/// The manifest's words for [`psf_blur_table`].
pub const PSF_BLUR_DESCRIPTION: &str = "the blur [camera.optics] gives a point at the image centre (the sensor pivot), at each depth_mm (distance from the entrance-pupil centre along the image centre's chief ray, as the ground truth's Z; 32 depths spanning this frame's ground-truth depth range): ee50_radius_px / ee80_radius_px = radii (pixels) of the circles about the point image's centroid holding 50 % / 80 % of its energy, per PSF wavelength, from the camera's own model (crate::psf: aperture shape, wavefront aberrations, diffraction: the exact through-focus PSF of the point's defocus for a disk aperture with m = 0 Zernike terms within 24 waves of defocus (crate::psf::TF_MAX_W020), else the best-focus PSF convolved with the geometric defocus); geometric_coc_px = the geometric blur-ellipse major-axis diameter (the coc_px layer's quantity, circular pupil) at the same depths";
