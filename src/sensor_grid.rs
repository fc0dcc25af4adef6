//! The pixel grid of the sensor and its mapping to the sensor frame {I} (mm).
//!
//! Output images are upright (CONVENTIONS.md): pixel column grows with −x_I, pixel row (top row
//! 0) grows with +y_I, and the sensor pivot sits at the image centre. A continuous pixel
//! coordinate (col, row) has pixel centres at half-integers.

use crate::error::{Error, Result};
use glam::DVec2;

/// Pixel pitch and counts. Plain data.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorGrid {
    pub pixel_pitch_mm: f64,
    pub width_px: u32,
    pub height_px: u32,
}

impl SensorGrid {
    pub fn new(pixel_pitch_mm: f64, width_px: u32, height_px: u32) -> Result<Self> {
        if !(pixel_pitch_mm.is_finite() && pixel_pitch_mm > 0.0) {
            return Err(Error::invalid("sensor.pixel_pitch_mm", pixel_pitch_mm, "must be finite and > 0"));
        }
        if width_px == 0 || height_px == 0 {
            return Err(Error::invalid("sensor.width_px/height_px", format!("{width_px}x{height_px}"), "pixel counts must be ≥ 1"));
        }
        Ok(SensorGrid { pixel_pitch_mm, width_px, height_px })
    }

    /// {I} coordinates (mm) of a continuous pixel position (col, row).
    pub fn sensor_from_pixel(&self, col: f64, row: f64) -> DVec2 {
        let p = self.pixel_pitch_mm;
        DVec2::new((0.5 * self.width_px as f64 - col) * p, (row - 0.5 * self.height_px as f64) * p)
    }

    /// Continuous pixel position (col, row) of an {I} point (mm).
    pub fn pixel_from_sensor(&self, x_i: f64, y_i: f64) -> DVec2 {
        let p = self.pixel_pitch_mm;
        DVec2::new(0.5 * self.width_px as f64 - x_i / p, 0.5 * self.height_px as f64 + y_i / p)
    }

    /// The 3 x 3 homogeneous matrix (row-major) taking {I} mm to pixel coordinates.
    pub fn pixel_from_sensor_matrix(&self) -> [[f64; 3]; 3] {
        let s = 1.0 / self.pixel_pitch_mm;
        [[-s, 0.0, 0.5 * self.width_px as f64], [0.0, s, 0.5 * self.height_px as f64], [0.0, 0.0, 1.0]]
    }

    pub fn width_mm(&self) -> f64 {
        self.width_px as f64 * self.pixel_pitch_mm
    }
    pub fn height_mm(&self) -> f64 {
        self.height_px as f64 * self.pixel_pitch_mm
    }
}
