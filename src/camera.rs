//! The pupil camera: rays from sensor samples through the paper's pupil-lens model.
//!
//! A camera sample picks a point x̂ on the (tilted) sensor and a point ê on the exit-pupil disk.
//! The image-side ray ê → x̂ corresponds in object space to the ray from the matching
//! entrance-pupil point e = E + (ê − Ê)/m_p (the pupils are conjugate with magnification m_p)
//! through the conjugate point X of x̂ (the lens's inverse collineation). X is homogeneous, so a
//! conjugate at infinity or "beyond infinity" (sensor inside the rear focal length) needs no
//! special case: the object-space ray is the line e–X, oriented into the scene.
//!
//! Pinhole (entrance-pupil diameter 0) and ideal thin lens (d_e = d̂_e = 0, m_p = 1) are the
//! same code with particular parameters.
//!
//! Radiometry (`Radiometry::Irradiance`, the default): the pixel value is sensor irradiance,
//! E = ∫ L cosθ_s cosθ_p / r² dA over the exit pupil, estimated with a uniform pupil sample as
//! weight = A cosθ_s cosθ_p / r², and normalised by the on-axis irradiance of the untilted lens
//! for a unit-radiance scene (π a²/(a² + û²)), so a uniform white scene gives 1.0 at the image
//! centre of an untilted lens. This gives natural vignetting and the irradiance changes caused by
//! tilts. `Radiometry::Radiance` weights every ray 1 (as Mitsuba's `thinlens`).

use crate::error::{Error, Result};
use crate::optics::imaging::{inverse_collineation, pupil_centres};
use crate::optics::{LensPose, PupilLens, SensorPose};
use crate::sensor_grid::SensorGrid;
use glam::{DMat4, DVec3, DVec4};

/// How a camera ray is weighted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Radiometry {
    #[default]
    Irradiance,
    Radiance,
}

/// A ray leaving the lens into the scene, in world space (f64; the accel converts).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraRay {
    pub origin: DVec3,
    /// Unit direction.
    pub direction: DVec3,
    /// Radiometric weight (see module docs); finite and ≥ 0.
    pub weight: f64,
}

/// Everything needed to turn sensor samples into rays. Build with [`PupilCamera::new`].
#[derive(Clone, Debug)]
pub struct PupilCamera {
    pub lens: PupilLens,
    pub lens_pose: LensPose,
    pub sensor: SensorPose,
    pub grid: SensorGrid,
    pub radiometry: Radiometry,
    /// Rigid transform from {C} to world (mm).
    pub world_from_camera: DMat4,
    // Cached.
    object_from_image: DMat4,
    entrance_pupil: DVec3,
    exit_pupil: DVec3,
    exit_pupil_radius_mm: f64,
    irradiance_norm: f64,
}

impl PupilCamera {
    pub fn new(
        lens: PupilLens,
        lens_pose: LensPose,
        sensor: SensorPose,
        grid: SensorGrid,
        radiometry: Radiometry,
        world_from_camera: DMat4,
    ) -> Result<Self> {
        lens.validate()?;
        if !world_from_camera.is_finite() {
            return Err(Error::invalid("camera.to_world", format!("{world_from_camera:?}"), "must be finite"));
        }
        let (entrance_pupil, exit_pupil) = pupil_centres(&lens, &lens_pose);
        let a = 0.5 * lens.exit_pupil_diameter_mm();
        // Normalise by the untilted on-axis irradiance: û is the sensor distance from the exit pupil.
        let uh = sensor.distance_mm - lens.exit_pupil_mm;
        if !(uh.abs() > 0.0) {
            return Err(Error::invalid("sensor.distance_mm", sensor.distance_mm, "the sensor pivot must not lie on the exit pupil"));
        }
        // Weight = A cos cos / r² × (a² + û²)/(π a²) = (a² + û²) cos cos / r² (also the pinhole limit).
        let irradiance_norm = a * a + uh * uh;
        Ok(PupilCamera {
            object_from_image: inverse_collineation(&lens, &lens_pose),
            lens,
            lens_pose,
            sensor,
            grid,
            radiometry,
            world_from_camera,
            entrance_pupil,
            exit_pupil,
            exit_pupil_radius_mm: a,
            irradiance_norm,
        })
    }

    /// The camera ray for continuous pixel position (col, row) and a pupil sample in [0, 1)².
    /// `None` when the ray cannot leave the lens into the scene (vignetted / degenerate).
    pub fn generate_ray(&self, col: f64, row: f64, pupil_u: f64, pupil_v: f64) -> Option<CameraRay> {
        let s = self.grid.sensor_from_pixel(col, row);
        let (origin, direction, weight) = self.ray_in_camera(s.x, s.y, pupil_u, pupil_v)?;
        let o = self.world_from_camera.transform_point3(origin);
        let d = self.world_from_camera.transform_vector3(direction).normalize();
        (o.is_finite() && d.is_finite()).then_some(CameraRay { origin: o, direction: d, weight })
    }

    /// As [`generate_ray`](Self::generate_ray) but for an {I} point (mm), in {C}.
    pub fn ray_in_camera(&self, x_i: f64, y_i: f64, pupil_u: f64, pupil_v: f64) -> Option<(DVec3, DVec3, f64)> {
        let r = &self.lens_pose.rotation.0;
        let axis = r.z_axis;
        let xh = self.sensor.camera_from_sensor(x_i, y_i);

        // Exit-pupil point: concentric disk mapping keeps stratification of the pupil sample.
        let (dx, dy) = concentric_disk(pupil_u, pupil_v);
        let off_local = DVec3::new(dx, dy, 0.0) * self.exit_pupil_radius_mm;
        let off = *r * off_local;
        let e_hat = self.exit_pupil + off;
        let e = self.entrance_pupil + off / self.lens.pupil_magnification;

        // Conjugate of the sensor point, homogeneous.
        let xo: DVec4 = self.object_from_image * xh.extend(1.0);
        // Direction of the line e–X: X.xyz − w e (valid for w = 0 too), oriented into the scene.
        let mut d = xo.truncate() - xo.w * e;
        let along = d.dot(axis);
        if !(along.abs() > 1e-300) || !d.is_finite() {
            return None;
        }
        if along > 0.0 {
            d = -d;
        }
        let d = d.normalize();

        let weight = match self.radiometry {
            Radiometry::Radiance => 1.0,
            Radiometry::Irradiance => {
                let v = xh - e_hat; // image-side ray from the exit pupil to the sensor
                let r2 = v.length_squared();
                if !(r2 > 0.0) {
                    return None;
                }
                let vn = v / r2.sqrt();
                let cos_s = vn.dot(self.sensor.normal()).abs();
                let cos_p = vn.dot(axis);
                // Light must reach the sensor from the exit-pupil side.
                if cos_p <= 0.0 {
                    return None;
                }
                self.irradiance_norm * cos_s * cos_p / r2
            }
        };
        (weight.is_finite() && d.is_finite()).then_some((e, d, weight))
    }
}

/// Shirley–Chiu concentric map of [0, 1)² onto the unit disk.
pub fn concentric_disk(u: f64, v: f64) -> (f64, f64) {
    let a = 2.0 * u - 1.0;
    let b = 2.0 * v - 1.0;
    if a == 0.0 && b == 0.0 {
        return (0.0, 0.0);
    }
    let (r, phi) = if a.abs() > b.abs() {
        (a, std::f64::consts::FRAC_PI_4 * (b / a))
    } else {
        (b, std::f64::consts::FRAC_PI_2 - std::f64::consts::FRAC_PI_4 * (a / b))
    };
    (r * phi.cos(), r * phi.sin())
}
