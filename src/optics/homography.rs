//! Inter-image homography between two lens poses with the sensor fixed (paper §4.A).
//!
//! Eq. 12 is a projective map P (3 x 4) from object space to the sensor. If both poses keep the
//! entrance-pupil centre E at the same point (the lens rotates about its entrance pupil), P
//! depends only on the direction x − E, so P = [G | −G E] and the warp between the images is the
//! 3 x 3 matrix G_to G_from⁻¹ for every depth. Otherwise the chief rays start from different
//! points and the warp depends on depth (parallax); it is exact for points of one given object
//! plane: (P_to B)(P_from B)⁻¹ with B the plane's 4 x 3 parametrisation.
//! Eq. 22 is the closed form for m_p = 1, tilt α about x around the entrance pupil.

use super::imaging::{pupil_centres, sensor_projection};
use super::lens::PupilLens;
use super::pose::{LensPose, PlanePose, SensorPose};
use crate::error::{Error, Result};
use glam::{DMat3, DVec3, DVec4};

/// A homography of sensor coordinates {I} (mm), normalised so `h_mm[2][2] = 1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homography {
    /// Maps homogeneous {I} points (x_I, y_I, 1) of the "from" image to the "to" image.
    pub h_mm: DMat3,
    /// True when the warp is the same for every depth (entrance pupil fixed).
    pub depth_independent: bool,
}

impl Homography {
    /// Apply to an {I} point (mm).
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let p = self.h_mm * DVec3::new(x, y, 1.0);
        let q = (p.x / p.z, p.y / p.z);
        (p.z != 0.0 && q.0.is_finite() && q.1.is_finite()).then_some(q)
    }
    /// Rows, for JSON.
    pub fn rows(&self) -> [[f64; 3]; 3] {
        self.h_mm.transpose().to_cols_array_2d()
    }
    /// The same map in pixel coordinates, given the pixel-from-{I} matrix of the sensor grid.
    pub fn in_pixels(&self, pixel_from_sensor: DMat3) -> DMat3 {
        normalise(pixel_from_sensor * self.h_mm * pixel_from_sensor.inverse()).unwrap_or(DMat3::IDENTITY)
    }
}

fn normalise(h: DMat3) -> Option<DMat3> {
    let s = h.z_axis.z;
    (s.abs() > 1e-300 && h.is_finite()).then(|| h * (1.0 / s))
}

/// The 3 x 4 projection as a 3 x 3 left block G and a 3-vector column c.
fn blocks(p: &[DVec4; 3]) -> (DMat3, DVec3) {
    let g = DMat3::from_cols(
        DVec3::new(p[0].x, p[1].x, p[2].x),
        DVec3::new(p[0].y, p[1].y, p[2].y),
        DVec3::new(p[0].z, p[1].z, p[2].z),
    );
    (g, DVec3::new(p[0].w, p[1].w, p[2].w))
}

/// The homography from the image taken in lens pose `from` to the one taken in pose `to`, same
/// sensor. With the pivot off the entrance pupil, `plane` selects the depth it is exact for
/// (without it the call errors, since no single homography exists).
pub fn inter_image_homography(
    lens: &PupilLens,
    sensor: &SensorPose,
    from: &LensPose,
    to: &LensPose,
    plane: Option<&PlanePose>,
) -> Result<Homography> {
    lens.validate()?;
    let (e_from, _) = pupil_centres(lens, from);
    let (e_to, _) = pupil_centres(lens, to);
    let scale = 1.0 + lens.entrance_pupil_mm.abs() + lens.exit_pupil_mm.abs() + sensor.distance_mm.abs();
    let depth_independent = (e_from - e_to).length() <= 1e-12 * scale;
    let (pf, pt) = (sensor_projection(lens, from, sensor), sensor_projection(lens, to, sensor));
    let h = if let Some(pl) = plane {
        let b = [pl.rotation.0.x_axis.extend(0.0), pl.rotation.0.y_axis.extend(0.0), pl.pivot().extend(1.0)];
        let mat = |p: &[DVec4; 3]| {
            DMat3::from_cols(
                DVec3::new(p[0].dot(b[0]), p[1].dot(b[0]), p[2].dot(b[0])),
                DVec3::new(p[0].dot(b[1]), p[1].dot(b[1]), p[2].dot(b[1])),
                DVec3::new(p[0].dot(b[2]), p[1].dot(b[2]), p[2].dot(b[2])),
            )
        };
        let (mf, mt) = (mat(&pf), mat(&pt));
        if mf.determinant().abs() < 1e-300 {
            return Err(Error::Singular("the object plane passes through the entrance pupil: its image is a line".into()));
        }
        mt * mf.inverse()
    } else if depth_independent {
        let (gf, _) = blocks(&pf);
        let (gt, _) = blocks(&pt);
        if gf.determinant().abs() < 1e-300 {
            return Err(Error::Singular("the projection of the 'from' pose is singular".into()));
        }
        gt * gf.inverse()
    } else {
        return Err(Error::invalid(
            "object_plane",
            "absent",
            "the pivot is off the entrance pupil, so the warp depends on depth (parallax): give an object plane",
        ));
    };
    let h_mm = normalise(h).ok_or_else(|| Error::Singular("homography maps the image origin to infinity".into()))?;
    Ok(Homography { h_mm, depth_independent })
}

/// Eq. 22: m_p = 1, lens tilted by α about x around its entrance pupil, sensor untilted at ẑ_o;
/// maps reference-image points (α = 0) to the tilted image.
pub fn eq22(lens: &PupilLens, sensor_distance_mm: f64, alpha_rad: f64) -> DMat3 {
    let d = lens.pupil_separation_mm();
    let s = (d * alpha_rad.cos() - sensor_distance_mm) / (d - sensor_distance_mm);
    DMat3::from_cols(DVec3::new(s, 0.0, 0.0), DVec3::new(0.0, s, 0.0), DVec3::new(0.0, d * alpha_rad.sin(), 1.0))
}
