//! The paper's geometric model, pure f64 math with no rendering code.
//!
//! - [`lens`]: the pupil lens (f, m_p, pupil positions and size) and its derived cardinal points;
//! - [`pose`]: lens, sensor and object-plane orientations in the shared tilt convention;
//! - [`imaging`]: Eq. 7 (chief-ray direction transfer), Eq. 12 (object → sensor point) and its
//!   inverse, and the lens as a projective collineation;
//! - [`focus`]: Eq. 13/19 (focusing condition), Eq. 20/21 and the inverse α(β);
//! - [`homography`]: the inter-image homography between lens poses (Eq. 22 and the general form);
//! - [`wavefront`]: Zernike / Seidel wavefronts and transverse ray aberrations;
//! - [`aperture`]: the pupil's shape (disk or N-blade iris) and its area-preserving sampling.

pub mod aperture;
pub mod focus;
pub mod homography;
pub mod imaging;
pub mod lens;
pub mod pose;
pub mod wavefront;

pub use lens::PupilLens;
pub use pose::{LensPose, PlanePose, Rotation, SensorPose};
