//! PLACEHOLDER (the film helper owns this file): per-pixel accumulation.

use glam::Vec3;

/// What the integrator returns for one camera ray (before the camera weight is applied).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathSample {
    /// Radiance along the camera ray (linear RGB).
    pub rgb: [f32; 3],
    /// Distance (mm, world) along the camera ray to the first hit; infinity on a miss.
    pub depth_mm: f32,
    /// World position of the first hit (NaN-free; zero on a miss).
    pub position: Vec3,
    /// Shading normal at the first hit, facing the ray (zero on a miss).
    pub normal: Vec3,
}

impl PathSample {
    pub fn miss(rgb: [f32; 3]) -> Self {
        PathSample { rgb, depth_mm: f32::INFINITY, position: Vec3::ZERO, normal: Vec3::ZERO }
    }
}
