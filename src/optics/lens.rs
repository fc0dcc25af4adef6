//! The pupil lens: a lens described by its pupils, as in the paper (§2.A).
//!
//! All positions are signed distances along the optical axis from the lens pivot (the origin of
//! {C}), negative towards the scene. For an ideal lens the pupils fix everything else:
//! the front focal point lies `f / m_p` in front of the entrance pupil, the rear focal point
//! `m_p f` behind the exit pupil, and the principal planes follow (`H = F + f`, `H' = F' − f`).

use crate::error::{finite, Error, Result};

/// An ideal (aberration-free) lens described by its pupils. Plain data; build with [`PupilLens::new`]
/// to validate.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct PupilLens {
    /// Effective focal length f (mm), non-zero (negative for a diverging lens).
    pub focal_length_mm: f64,
    /// Pupil magnification m_p = exit-pupil diameter / entrance-pupil diameter, > 0.
    pub pupil_magnification: f64,
    /// Entrance-pupil centre `d_e` from the pivot along the axis (mm).
    pub entrance_pupil_mm: f64,
    /// Exit-pupil centre `d̂_e` from the pivot along the axis (mm).
    pub exit_pupil_mm: f64,
    /// Entrance-pupil diameter `h_e` (mm); 0 makes a pinhole.
    pub entrance_pupil_diameter_mm: f64,
}

impl Default for PupilLens {
    /// The paper's §4.B lens (f = 24 mm, m_p = 1), pivot at its entrance pupil, F/2.4.
    fn default() -> Self {
        PupilLens {
            focal_length_mm: 24.0,
            pupil_magnification: 1.0,
            entrance_pupil_mm: 0.0,
            exit_pupil_mm: -8.0,
            entrance_pupil_diameter_mm: 10.0,
        }
    }
}

impl PupilLens {
    /// Validated constructor: f finite and non-zero, m_p finite and > 0, positions finite,
    /// diameter finite and ≥ 0.
    pub fn new(
        focal_length_mm: f64,
        pupil_magnification: f64,
        entrance_pupil_mm: f64,
        exit_pupil_mm: f64,
        entrance_pupil_diameter_mm: f64,
    ) -> Result<Self> {
        let l = PupilLens {
            focal_length_mm,
            pupil_magnification,
            entrance_pupil_mm,
            exit_pupil_mm,
            entrance_pupil_diameter_mm,
        };
        l.validate()?;
        Ok(l)
    }

    /// Check the invariants; every error names the offending key.
    pub fn validate(&self) -> Result<()> {
        let f = finite("lens.focal_length_mm", self.focal_length_mm)?;
        if f == 0.0 {
            return Err(Error::invalid("lens.focal_length_mm", f, "focal length must be non-zero"));
        }
        let mp = finite("lens.pupil_magnification", self.pupil_magnification)?;
        if mp <= 0.0 {
            return Err(Error::invalid("lens.pupil_magnification", mp, "pupil magnification must be > 0"));
        }
        finite("lens.entrance_pupil_mm", self.entrance_pupil_mm)?;
        finite("lens.exit_pupil_mm", self.exit_pupil_mm)?;
        let h = finite("lens.entrance_pupil_diameter_mm", self.entrance_pupil_diameter_mm)?;
        if h < 0.0 {
            return Err(Error::invalid("lens.entrance_pupil_diameter_mm", h, "diameter must be ≥ 0"));
        }
        Ok(())
    }

    /// Set the entrance-pupil diameter from an f-number N = f / h_e.
    pub fn with_f_number(mut self, n: f64) -> Result<Self> {
        let n = finite("lens.f_number", n)?;
        if n <= 0.0 {
            return Err(Error::invalid("lens.f_number", n, "f-number must be > 0"));
        }
        self.entrance_pupil_diameter_mm = self.focal_length_mm.abs() / n;
        Ok(self)
    }

    /// The same lens with the pivot moved: positions are re-expressed relative to a pivot that
    /// sits `pivot_mm` along the axis from the old one.
    pub fn with_pivot_at(mut self, pivot_mm: f64) -> Self {
        self.entrance_pupil_mm -= pivot_mm;
        self.exit_pupil_mm -= pivot_mm;
        self
    }

    /// `d = d̂_e − d_e`, the directed distance from entrance to exit pupil.
    pub fn pupil_separation_mm(&self) -> f64 {
        self.exit_pupil_mm - self.entrance_pupil_mm
    }
    pub fn exit_pupil_diameter_mm(&self) -> f64 {
        self.entrance_pupil_diameter_mm * self.pupil_magnification
    }
    /// Object-side f-number at infinity focus, f / h_e (infinite for a pinhole).
    pub fn f_number(&self) -> f64 {
        self.focal_length_mm.abs() / self.entrance_pupil_diameter_mm
    }
    pub fn front_focal_point_mm(&self) -> f64 {
        self.entrance_pupil_mm - self.focal_length_mm / self.pupil_magnification
    }
    pub fn rear_focal_point_mm(&self) -> f64 {
        self.exit_pupil_mm + self.pupil_magnification * self.focal_length_mm
    }
    pub fn front_principal_plane_mm(&self) -> f64 {
        self.front_focal_point_mm() + self.focal_length_mm
    }
    pub fn rear_principal_plane_mm(&self) -> f64 {
        self.rear_focal_point_mm() - self.focal_length_mm
    }
    pub fn is_pinhole(&self) -> bool {
        self.entrance_pupil_diameter_mm == 0.0
    }

    /// Axial image distance from the exit pupil, û, for an object at axial distance u from the
    /// entrance pupil (Eq. 13: −1/(m_p u) + m_p/û = 1/f). `None` when the object is on the
    /// front focal plane (image at infinity).
    pub fn image_distance_from_exit_pupil(&self, u: f64) -> Option<f64> {
        let (f, mp) = (self.focal_length_mm, self.pupil_magnification);
        let den = mp * u + f;
        let uh = f * mp * mp * u / den;
        (den != 0.0 && uh.is_finite()).then_some(uh)
    }

    /// Inverse of [`image_distance_from_exit_pupil`](Self::image_distance_from_exit_pupil):
    /// u for a given û. `None` when û is on the rear focal plane (object at infinity).
    pub fn object_distance_from_entrance_pupil(&self, uh: f64) -> Option<f64> {
        let (f, mp) = (self.focal_length_mm, self.pupil_magnification);
        let den = mp * (mp * f - uh);
        let u = f * uh / den;
        (den != 0.0 && u.is_finite()).then_some(u)
    }
}
