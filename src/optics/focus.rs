//! Focusing: which sensor plane is in focus for an object plane (Eq. 13/19), which lens tilts
//! focus a given object plane on a given sensor orientation, and the paper's closed forms for
//! a lens tilted about x around its entrance pupil (Eq. 20/21) with their inverse α(β).
//!
//! The exact answer comes from the collineation (`imaging`): an ideal lens maps planes to
//! planes, π' = T⁻ᵀ π. Eq. 19 is the same condition written with the plane normals; we keep it
//! as a residual so the tests can check the paper's text against the collineation.

use super::imaging::{direction_map, inverse_collineation};
use super::lens::PupilLens;
use super::pose::{tilts_deg_from_normal, LensPose, PlanePose, Rotation, SensorPose};
use crate::error::{Error, Result};
use glam::{DVec3, DVec4};

/// A lens pose with the sensor that is then in focus.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FocusSolution {
    pub lens_pose: LensPose,
    pub sensor: SensorPose,
}

/// The image (in-focus) plane of an object plane as a homogeneous 4-vector with a normal of
/// positive z. Errors when the image plane is at infinity or parallel to the optical axis of {C}.
pub fn image_plane(lens: &PupilLens, lens_pose: &LensPose, object: &PlanePose) -> Result<DVec4> {
    let tinv = inverse_collineation(lens, lens_pose);
    let mut p = tinv.transpose() * object.homogeneous();
    let n = p.truncate();
    let nn = n.length();
    if !(nn > 1e-300) || !p.is_finite() {
        return Err(Error::Singular("the object plane is the front focal plane: its image lies at infinity".into()));
    }
    p /= nn;
    if p.z < 0.0 {
        p = -p;
    }
    if !(p.z > 1e-12) {
        return Err(Error::Singular("the in-focus image plane is parallel to the z axis: no sensor tilt within ±90° focuses it".into()));
    }
    Ok(p)
}

/// Given the object plane and the lens pose, the sensor plane that is in focus (pivot on the z axis).
pub fn sensor_in_focus(lens: &PupilLens, lens_pose: &LensPose, object: &PlanePose) -> Result<SensorPose> {
    let p = image_plane(lens, lens_pose, object)?;
    let z = -p.w / p.z;
    if !z.is_finite() {
        return Err(Error::Singular("in-focus sensor plane does not cross the z axis".into()));
    }
    let n = p.truncate();
    let (tx, ty) = tilts_deg_from_normal(n);
    SensorPose::new(z, Rotation::from_tilts_rad(tx.to_radians(), ty.to_radians()))
}

/// Eq. 18 (Eq. 19 before dividing by the normals' z components), as written in the paper with
/// the image-side hats restored: the vector that must vanish when the object plane is in focus
/// on the sensor. Returned relative to 1/f, so 0 means in focus.
pub fn eq18_residual(lens: &PupilLens, lens_pose: &LensPose, object: &PlanePose, sensor: &SensorPose) -> DVec3 {
    let r3 = lens_pose.rotation.axis();
    let no = object.normal();
    let ni = sensor.normal();
    let mp = lens.pupil_magnification;
    let a = direction_map(mp, &lens_pose.rotation.0);
    let lhs = -no / (mp * (object.distance_mm * no.z - lens.entrance_pupil_mm * no.dot(r3)))
        + a * ni / (sensor.distance_mm * ni.z - lens.exit_pupil_mm * ni.dot(r3));
    (lhs - r3 / lens.focal_length_mm) * lens.focal_length_mm
}

/// Given the object plane and the sensor orientation, every lens tilt (tilt_x, tilt_y within
/// (−90°, 90°)) that focuses the object plane onto a sensor of that orientation, each with the
/// sensor distance. Found by a grid scan of the residual over the tilt square followed by
/// Newton polishing, so several solutions (there can be two for small m_p) are all returned.
pub fn lens_tilts_in_focus(lens: &PupilLens, object: &PlanePose, sensor_rotation: &Rotation) -> Result<Vec<FocusSolution>> {
    lens.validate()?;
    let ns = sensor_rotation.axis();
    let target = (ns.x / ns.z, ns.y / ns.z);
    let resid = |tx: f64, ty: f64| -> Option<(f64, f64)> {
        let pose = LensPose { rotation: Rotation::from_tilts_rad(tx, ty) };
        let p = image_plane(lens, &pose, object).ok()?;
        let r = (p.x / p.z - target.0, p.y / p.z - target.1);
        (r.0.is_finite() && r.1.is_finite()).then_some(r)
    };
    let lim = 89.9f64.to_radians();
    // Coarse scan: candidate cells where |r| is a local minimum.
    let n = 180usize;
    let step = 2.0 * lim / n as f64;
    let grid: Vec<Option<f64>> = (0..=n * (n + 1) + n)
        .map(|k| {
            let (i, j) = (k / (n + 1), k % (n + 1));
            if i > n {
                return None;
            }
            let (tx, ty) = (-lim + i as f64 * step, -lim + j as f64 * step);
            resid(tx, ty).map(|r| r.0.hypot(r.1))
        })
        .collect();
    let at = |i: usize, j: usize| grid[i * (n + 1) + j];
    let mut sols: Vec<(f64, f64)> = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            let Some(v) = at(i, j) else { continue };
            let mut is_min = true;
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1), (-1, -1), (1, 1), (-1, 1), (1, -1)] {
                let (ii, jj) = (i as i64 + di, j as i64 + dj);
                if ii < 0 || jj < 0 || ii > n as i64 || jj > n as i64 {
                    continue;
                }
                if let Some(w) = at(ii as usize, jj as usize) {
                    if w < v {
                        is_min = false;
                        break;
                    }
                }
            }
            if !is_min {
                continue;
            }
            let (mut tx, mut ty) = (-lim + i as f64 * step, -lim + j as f64 * step);
            if let Some((x, y)) = newton2(&resid, &mut tx, &mut ty, lim) {
                if !sols.iter().any(|s| (s.0 - x).abs() < 1e-7 && (s.1 - y).abs() < 1e-7) {
                    sols.push((x, y));
                }
            }
        }
    }
    sols.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    let mut out = Vec::new();
    for (tx, ty) in sols {
        let lens_pose = LensPose { rotation: Rotation::from_tilts_rad(tx, ty) };
        let s = sensor_in_focus(lens, &lens_pose, object)?;
        out.push(FocusSolution { lens_pose, sensor: SensorPose { distance_mm: s.distance_mm, rotation: *sensor_rotation } });
    }
    Ok(out)
}

/// Newton's method with a central-difference Jacobian; returns the root if it converges inside
/// the tilt square with a tiny residual.
fn newton2(f: &impl Fn(f64, f64) -> Option<(f64, f64)>, x: &mut f64, y: &mut f64, lim: f64) -> Option<(f64, f64)> {
    let h = 1e-7;
    for _ in 0..60 {
        let r = f(*x, *y)?;
        if r.0.hypot(r.1) < 1e-13 {
            return Some((*x, *y));
        }
        let (fxp, fxm) = (f(*x + h, *y)?, f(*x - h, *y)?);
        let (fyp, fym) = (f(*x, *y + h)?, f(*x, *y - h)?);
        let j00 = (fxp.0 - fxm.0) / (2.0 * h);
        let j10 = (fxp.1 - fxm.1) / (2.0 * h);
        let j01 = (fyp.0 - fym.0) / (2.0 * h);
        let j11 = (fyp.1 - fym.1) / (2.0 * h);
        let det = j00 * j11 - j01 * j10;
        let (dx, dy) = if det.abs() > 1e-300 {
            ((j11 * r.0 - j01 * r.1) / det, (-j10 * r.0 + j00 * r.1) / det)
        } else if j00.abs() > 1e-300 && j01.abs() < 1e-300 && j10.abs() < 1e-300 {
            (r.0 / j00, 0.0)
        } else if j11.abs() > 1e-300 && j01.abs() < 1e-300 && j10.abs() < 1e-300 {
            (0.0, r.1 / j11)
        } else {
            return None;
        };
        // Damp steps so the iteration stays inside the tilt square.
        let scale = (0.2 / dx.abs().max(dy.abs()).max(1e-300)).min(1.0);
        *x -= dx * scale;
        *y -= dy * scale;
        if x.abs() >= lim + 1e-9 || y.abs() >= lim + 1e-9 {
            return None;
        }
    }
    let r = f(*x, *y)?;
    (r.0.hypot(r.1) < 1e-10).then_some((*x, *y))
}

/// Eq. 20: sensor pivot distance ẑ_o (mm) that focuses an object plane pivoted at z_o, for a lens
/// tilted by α about x around its entrance pupil, untilted sensor. Uses d = d̂_e − d_e.
pub fn eq20_sensor_distance_mm(lens: &PupilLens, alpha_rad: f64, z_o_mm: f64) -> f64 {
    let (f, mp, d) = (lens.focal_length_mm, lens.pupil_magnification, lens.pupil_separation_mm());
    let (s, c) = alpha_rad.sin_cos();
    d * c + mp * z_o_mm * f * (mp * c * c + s * s) / (mp * z_o_mm * c + f)
}

/// Eq. 21: the object-plane tilt β (radians, about x) that is in focus on an untilted sensor for
/// a lens tilted by α about x around its entrance pupil.
pub fn eq21_object_tilt_rad(lens: &PupilLens, alpha_rad: f64, z_o_mm: f64) -> f64 {
    let (f, mp) = (lens.focal_length_mm, lens.pupil_magnification);
    let (s, c) = alpha_rad.sin_cos();
    (-(s * (mp * z_o_mm + f * (1.0 - mp) * c)) / (f * (mp * c * c + s * s))).atan()
}

/// The inverse of Eq. 21, α(β): every lens tilt in (−90°, 90°) that brings an object plane tilted
/// by β (about x, pivoted at z_o) into focus on an untilted sensor. Eq. 21 is cleared of its
/// (always positive) denominator, g(α) = tan β · f (m_p cos²α + sin²α) + sin α (m_p z_o + f (1 − m_p) cos α),
/// scanned for sign changes and bisected; tangential (double) roots are caught at local minima
/// of |g|. For small m_p two tilts can give the same β.
pub fn lens_tilts_for_object_tilt(lens: &PupilLens, beta_rad: f64, z_o_mm: f64) -> Result<Vec<f64>> {
    lens.validate()?;
    crate::error::finite("object_plane.tilt", beta_rad)?;
    crate::error::finite("object_plane.distance_mm", z_o_mm)?;
    if beta_rad.abs() >= std::f64::consts::FRAC_PI_2 {
        return Err(Error::invalid("object_plane.tilt_x_deg", beta_rad.to_degrees(), "must lie within (-90, 90) degrees"));
    }
    let (f, mp) = (lens.focal_length_mm, lens.pupil_magnification);
    let tb = beta_rad.tan();
    let g = |a: f64| {
        let (s, c) = a.sin_cos();
        tb * f * (mp * c * c + s * s) + s * (mp * z_o_mm + f * (1.0 - mp) * c)
    };
    let scale = f.abs() * (1.0 + tb.abs()) + mp * z_o_mm.abs() + f.abs() * (1.0 - mp).abs();
    let lim = std::f64::consts::FRAC_PI_2 * (1.0 - 1e-9);
    let n = 20000;
    let xs: Vec<f64> = (0..=n).map(|k| -lim + 2.0 * lim * k as f64 / n as f64).collect();
    let gs: Vec<f64> = xs.iter().map(|&a| g(a)).collect();
    let mut roots: Vec<f64> = Vec::new();
    let push = |roots: &mut Vec<f64>, r: f64| {
        if !roots.iter().any(|&q| (q - r).abs() < 1e-9) {
            roots.push(r);
        }
    };
    for k in 0..n {
        let (a, b) = (xs[k], xs[k + 1]);
        let (ga, gb) = (gs[k], gs[k + 1]);
        if ga == 0.0 {
            push(&mut roots, a);
        } else if ga.signum() != gb.signum() && gb != 0.0 {
            push(&mut roots, bisect(&g, a, b, ga));
        } else if k > 0 && gs[k].abs() < gs[k - 1].abs() && gs[k].abs() < gs[k + 1].abs() && gs[k - 1].signum() == gs[k + 1].signum() {
            // A local minimum of |g| that does not change sign: a double root if it touches zero.
            let m = golden_min(&|x: f64| g(x).abs(), xs[k - 1], xs[k + 1]);
            if g(m).abs() < 1e-12 * scale {
                push(&mut roots, m);
            }
        }
    }
    if gs[n] == 0.0 {
        push(&mut roots, xs[n]);
    }
    roots.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    Ok(roots)
}

fn bisect(g: &impl Fn(f64) -> f64, mut a: f64, mut b: f64, mut ga: f64) -> f64 {
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        if m == a || m == b {
            break;
        }
        let gm = g(m);
        if gm == 0.0 {
            return m;
        }
        if gm.signum() == ga.signum() {
            a = m;
            ga = gm;
        } else {
            b = m;
        }
    }
    0.5 * (a + b)
}

fn golden_min(g: &impl Fn(f64) -> f64, mut a: f64, mut b: f64) -> f64 {
    let r = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..200 {
        let c = b - r * (b - a);
        let d = a + r * (b - a);
        if g(c) < g(d) {
            b = d;
        } else {
            a = c;
        }
        if (b - a).abs() < 1e-15 {
            break;
        }
    }
    0.5 * (a + b)
}
