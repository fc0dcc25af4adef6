//! The shape of the exit pupil: the full disk, or an N-blade iris (a regular N-gon inscribed in
//! the pupil circle, optionally with sides bowed outwards towards the circle).
//!
//! Exists so a camera sample can be drawn uniformly over a polygonal pupil without rejection (the
//! pupil sample comes from the Sobol sampler: rejection would break determinism of the sample
//! count and the stratification). The map (u, v) ∈ [0, 1)² → pupil point is area preserving:
//! u picks the blade sector k = ⌊N u⌋ and, rescaled, the polar angle ψ inside the sector by
//! inverting the sector's area CDF ∫ r_max(ψ)²/2 dψ; v picks the radius r = r_max(ψ) √v. For
//! straight sides r_max = cos(π/N)/cos ψ and the inverse is closed form,
//! ψ = atan((2u′ − 1) tan(π/N)) (the polygon analogue of the concentric map's angle);
//! for curved sides the CDF is tabulated (4096 intervals, linear inversion).
//!
//! Coordinates are normalised by the pupil radius; angles in the lens frame from +x towards +y.
//! Vertex k sits at angle rotation + 2πk/N ([`Aperture::vertex_angle_rad`]).

use crate::error::{Error, Result};
use std::f64::consts::PI;

/// `aperture = { blades, rotation_deg, curvature }` as written in a scene; `blades = 0` is the
/// full disk (the default).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ApertureDesc {
    /// 0 = circular; N ≥ 3 = a regular N-gon.
    pub blades: u32,
    /// The polygon's rotation: vertex 0 sits at this angle from the lens +x axis (towards +y).
    pub rotation_deg: f64,
    /// 0 = straight sides … 1 = the sides are arcs of the pupil circle (a disk).
    pub curvature: f64,
}

impl ApertureDesc {
    pub fn validate(&self, key: &str) -> Result<()> {
        if self.blades != 0 && self.blades < 3 {
            return Err(Error::invalid(format!("{key}.blades"), self.blades, "must be 0 (circular) or ≥ 3"));
        }
        if self.blades > 64 {
            return Err(Error::invalid(format!("{key}.blades"), self.blades, "must be ≤ 64"));
        }
        if !self.rotation_deg.is_finite() {
            return Err(Error::invalid(format!("{key}.rotation_deg"), self.rotation_deg, "must be a finite number"));
        }
        if !(0.0..=1.0).contains(&self.curvature) {
            return Err(Error::invalid(format!("{key}.curvature"), self.curvature, "must lie in [0, 1]"));
        }
        Ok(())
    }
}

/// A prepared aperture shape (see module docs).
#[derive(Clone, Debug)]
pub struct Aperture {
    pub blades: u32,
    rotation_rad: f64,
    /// Half the sector angle, π/N.
    half_rad: f64,
    /// Curved sides: the arc circle's centre distance along the sector bisector and its radius.
    arc_centre: f64,
    arc_radius: f64,
    curved: bool,
    /// Curved sides: the sector's cumulative area at TABLE + 1 equally spaced ψ (normalised to 1).
    cdf: Vec<f64>,
    /// Area / π (the fraction of the circumscribed disk the aperture covers).
    pub area_fraction: f64,
}

const TABLE: usize = 4096;

impl Aperture {
    pub fn new(d: &ApertureDesc) -> Result<Aperture> {
        d.validate("camera.optics.aperture")?;
        let n = d.blades.max(3);
        let half = PI / n as f64;
        let (h0, c) = (half.cos(), half.sin());
        // Sagitta of the bowed side: curvature × the circle's sagitta over the same chord.
        let s = d.curvature * (1.0 - h0);
        let curved = d.blades >= 3 && s > 0.0;
        let (arc_radius, arc_centre) = if curved {
            let r = (c * c + s * s) / (2.0 * s);
            (r, h0 + s - r)
        } else {
            (0.0, 0.0)
        };
        let mut a = Aperture { blades: d.blades, rotation_rad: d.rotation_deg.to_radians(), half_rad: half, arc_centre, arc_radius, curved, cdf: Vec::new(), area_fraction: 1.0 };
        if d.blades == 0 {
            return Ok(a);
        }
        let sector_area = if curved {
            // Trapezoid rule on r_max²/2 (smooth; 4096 intervals → relative error ~1e-8).
            let mut cdf = vec![0.0; TABLE + 1];
            let dpsi = 2.0 * half / TABLE as f64;
            let f = |i: usize| 0.5 * a.r_max(-half + i as f64 * dpsi).powi(2);
            for i in 0..TABLE {
                cdf[i + 1] = cdf[i] + 0.5 * (f(i) + f(i + 1)) * dpsi;
            }
            let total = cdf[TABLE];
            cdf.iter_mut().for_each(|v| *v /= total);
            a.cdf = cdf;
            total
        } else {
            h0 * c
        };
        a.area_fraction = n as f64 * sector_area / PI;
        Ok(a)
    }

    pub fn is_disk(&self) -> bool {
        self.blades == 0
    }

    /// Angle (rad) of vertex k from the lens +x axis.
    pub fn vertex_angle_rad(&self, k: u32) -> f64 {
        self.rotation_rad + 2.0 * PI * k as f64 / self.blades as f64
    }

    /// The boundary radius at angle ψ from a sector's bisector, |ψ| ≤ π/N.
    fn r_max(&self, psi: f64) -> f64 {
        if self.curved {
            let (s, c) = psi.sin_cos();
            self.arc_centre * c + (self.arc_radius * self.arc_radius - self.arc_centre * self.arc_centre * s * s).sqrt()
        } else {
            self.half_rad.cos() / psi.cos()
        }
    }

    /// Whether normalised pupil point (x, y) lies inside the aperture.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let r2 = x * x + y * y;
        if self.blades == 0 || r2 == 0.0 {
            return r2 <= 1.0;
        }
        let phi = y.atan2(x) - self.rotation_rad;
        let sector = 2.0 * self.half_rad;
        // Sector k spans vertex k .. k+1; its bisector is at (k + 1/2) · 2π/N.
        let k = (phi / sector).floor();
        let psi = phi - (k + 0.5) * sector;
        r2 <= self.r_max(psi).powi(2)
    }

    /// Area-preserving map of [0, 1)² onto the aperture (normalised coordinates).
    pub fn sample(&self, u: f64, v: f64) -> (f64, f64) {
        let n = self.blades as f64;
        let t = u * n;
        let k = t.floor().min(n - 1.0);
        let up = t - k;
        let psi = if self.curved {
            let target = up;
            // Largest i with cdf[i] ≤ target, then linear inside the interval.
            let i = self.cdf.partition_point(|&c| c <= target).clamp(1, TABLE) - 1;
            let (c0, c1) = (self.cdf[i], self.cdf[i + 1]);
            let f = if c1 > c0 { (target - c0) / (c1 - c0) } else { 0.0 };
            -self.half_rad + (i as f64 + f) * (2.0 * self.half_rad / TABLE as f64)
        } else {
            ((2.0 * up - 1.0) * self.half_rad.tan()).atan()
        };
        let r = self.r_max(psi) * v.sqrt();
        let phi = self.rotation_rad + (k + 0.5) * 2.0 * self.half_rad + psi;
        let (s, c) = phi.sin_cos();
        (r * c, r * s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Area fractions against closed forms: hexagon (3√3/2)/π; curvature 1 is the disk.
    #[test]
    fn areas() {
        let hex = Aperture::new(&ApertureDesc { blades: 6, rotation_deg: 0.0, curvature: 0.0 }).unwrap();
        assert!((hex.area_fraction - 1.5 * 3f64.sqrt() / PI).abs() < 1e-12);
        let round = Aperture::new(&ApertureDesc { blades: 6, rotation_deg: 0.0, curvature: 1.0 }).unwrap();
        assert!((round.area_fraction - 1.0).abs() < 1e-6, "{}", round.area_fraction);
        // Samples stay inside, and the boundary test agrees (curved and straight).
        for a in [hex, Aperture::new(&ApertureDesc { blades: 5, rotation_deg: 17.0, curvature: 0.4 }).unwrap()] {
            for i in 0..4000 {
                let (u, v) = ((i as f64 * 0.618_034) % 1.0, (i as f64 + 0.5) / 4000.0);
                let (x, y) = a.sample(u, v);
                assert!(a.contains(x * 0.999_999, y * 0.999_999), "sample ({x}, {y}) outside");
            }
        }
    }
}
