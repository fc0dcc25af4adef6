//! Sequential real ray tracing (f64) through a prescription placed in the camera frame {C}.
//!
//! The lens is rigid: its frame {L} has its axis along `rotation.axis()` and its surface vertices
//! sit at `rotation.axis() · (z_vertex − pivot)` in {C}, where `z_vertex` and `pivot` are measured
//! from the first vertex ([`LensPlacement`]). Rays are traced in lens-local coordinates (origin at
//! the first vertex, +z along the axis), surface by surface:
//! - spheres: exact intersection on the branch through the vertex (Welford's vertex-plane form,
//!   stable for flat surfaces), vector Snell refraction; TIR, a miss or a hit outside the
//!   semi-diameter ends the ray (`None`);
//! - ideal surfaces: the exact paraxial-surface transfer `l'/n' = l/n − x/f`, `m'/n' = m/n − y/f`,
//!   which images every point onto its paraxial conjugate;
//! - the stop: a flat opening of its semi-diameter.
//!
//! Ray aiming (as Zemax's "ray aiming"): a ray from an object point is aimed at a given point of
//! the stop plane by Newton's method on the launch direction tangents with a central-difference
//! Jacobian, started from the paraxial entrance-pupil point, to 1e-12 mm at the stop. Apertures
//! are ignored while aiming. The chief ray is the ray aimed at the stop centre.
//!
//! Spot diagrams: rays aimed at stop points of a [`PupilSampling`], their exit rays intersected
//! with the sensor plane ([`crate::optics::SensorPose`], pivot on the z axis of {C}).

use super::paraxial::system_matrix;
use super::{Prescription, SurfaceKind};
use crate::error::{Error, Result};
use crate::optics::{Rotation, SensorPose};
use glam::{DVec2, DVec3};

/// A ray: origin and unit direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: DVec3,
    pub direction: DVec3,
}

impl Ray {
    pub fn at(&self, t: f64) -> DVec3 {
        self.origin + self.direction * t
    }
}

/// Where the lens sits in {C}: rotation about a pivot on its axis, the pivot `pivot_from_first_mm`
/// behind the first vertex (the pivot is the origin of {C}).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LensPlacement {
    pub rotation: Rotation,
    pub pivot_from_first_mm: f64,
}

impl LensPlacement {
    pub fn new(rotation: Rotation, pivot_from_first_mm: f64) -> Self {
        LensPlacement { rotation, pivot_from_first_mm }
    }
    /// A point of {C} in lens-local coordinates (origin at the first vertex).
    pub fn local_point(&self, p: DVec3) -> DVec3 {
        self.rotation.0.transpose() * p + DVec3::Z * self.pivot_from_first_mm
    }
    pub fn local_dir(&self, d: DVec3) -> DVec3 {
        self.rotation.0.transpose() * d
    }
    /// A lens-local point in {C}.
    pub fn camera_point(&self, p: DVec3) -> DVec3 {
        self.rotation.0 * (p - DVec3::Z * self.pivot_from_first_mm)
    }
    pub fn camera_dir(&self, d: DVec3) -> DVec3 {
        self.rotation.0 * d
    }
    /// The point on the lens axis at `z_from_first_mm` from the first vertex, in {C}.
    pub fn axis_point(&self, z_from_first_mm: f64) -> DVec3 {
        self.rotation.axis() * (z_from_first_mm - self.pivot_from_first_mm)
    }
}

/// Whether semi-diameters (and the stop) clip rays.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Clipping {
    Apertures,
    None,
}

/// Points on the stop, as fractions of the stop radius (unit disk).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PupilSampling {
    /// The centre plus `rings` rings of 6k points at radius k/rings (Zemax's hexapolar pattern).
    Hexapolar { rings: usize },
    /// An n x n square grid over [−1, 1]², keeping the points inside the unit disk.
    Grid { n: usize },
}

impl PupilSampling {
    pub fn points(&self) -> Vec<DVec2> {
        match *self {
            PupilSampling::Hexapolar { rings } => {
                let mut v = vec![DVec2::ZERO];
                for k in 1..=rings {
                    let r = k as f64 / rings as f64;
                    for j in 0..6 * k {
                        let a = std::f64::consts::TAU * j as f64 / (6 * k) as f64;
                        v.push(DVec2::new(r * a.cos(), r * a.sin()));
                    }
                }
                v
            }
            PupilSampling::Grid { n } => {
                let mut v = Vec::new();
                for i in 0..n {
                    for j in 0..n {
                        let c = |k: usize| if n == 1 { 0.0 } else { -1.0 + 2.0 * k as f64 / (n - 1) as f64 };
                        let p = DVec2::new(c(i), c(j));
                        if p.length_squared() <= 1.0 + 1e-12 {
                            v.push(p);
                        }
                    }
                }
                v
            }
        }
    }
}

/// Spot diagram on a sensor: hits in {I} (mm), their centroid and RMS radius about it.
#[derive(Clone, Debug, PartialEq)]
pub struct SpotDiagram {
    pub points: Vec<DVec2>,
    pub centroid: DVec2,
    pub rms_radius_mm: f64,
}

/// A ray tracer for one prescription (caches vertex positions, media and the paraxial
/// entrance-pupil map used to start ray aiming).
#[derive(Clone, Debug)]
pub struct Tracer {
    pub prescription: Prescription,
    z_mm: Vec<f64>,
    media: Vec<f64>,
    stop: usize,
    /// Paraxial map stop → entrance pupil: position and lateral scale (1/A₁).
    ep_mm: f64,
    ep_scale: f64,
}

/// Absolute aiming tolerance at the stop (mm).
pub(crate) const AIM_TOLERANCE_MM: f64 = 1e-12;

impl Tracer {
    pub fn new(prescription: &Prescription) -> Result<Self> {
        prescription.validate(std::path::Path::new(&prescription.name))?;
        let stop = prescription.stop_index();
        let (ep_mm, ep_scale) = if stop == 0 {
            (0.0, 1.0)
        } else {
            let (m1, n1) = system_matrix(prescription, 0, stop - 1, 1.0);
            let t = prescription.surfaces[stop - 1].thickness_mm;
            // Include the transfer to the stop plane: [[1, t/n], [0, 1]] · m1.
            let a1 = m1.a + t / n1 * m1.c;
            let b1 = m1.b + t / n1 * m1.d;
            if a1 == 0.0 {
                (0.0, 1.0)
            } else {
                (b1 / a1, 1.0 / a1)
            }
        };
        Ok(Tracer {
            prescription: prescription.clone(),
            z_mm: prescription.vertex_positions_mm(),
            media: prescription.media(),
            stop,
            ep_mm,
            ep_scale,
        })
    }

    pub fn stop_index(&self) -> usize {
        self.stop
    }
    pub fn stop_semi_diameter_mm(&self) -> f64 {
        self.prescription.surfaces[self.stop].semi_diameter_mm
    }
    pub fn vertex_positions_mm(&self) -> &[f64] {
        &self.z_mm
    }

    /// Trace a lens-local ray through surfaces `range` (indices, in order). Returns the ray leaving
    /// the last surface of the range (origin on that surface), or `None` if it is lost.
    pub fn trace_local(&self, ray: Ray, range: std::ops::Range<usize>, clip: Clipping) -> Option<Ray> {
        let mut o = ray.origin;
        let mut d = ray.direction;
        for i in range {
            let s = &self.prescription.surfaces[i];
            let zi = self.z_mm[i];
            if !(d.z > 0.0) {
                return None;
            }
            // To the vertex plane (negative distances are virtual propagation, still exact).
            let p0 = o + d * ((zi - o.z) / d.z);
            let c = s.curvature_per_mm();
            let (p, normal) = if c != 0.0 && matches!(s.kind, SurfaceKind::Sphere { .. }) {
                let (x, y) = (p0.x, p0.y);
                let f = c * (x * x + y * y);
                let g = d.z - c * (x * d.x + y * d.y);
                let disc = g * g - c * f;
                if disc < 0.0 {
                    return None;
                }
                let den = g + disc.sqrt();
                if !(den > 0.0) {
                    return None;
                }
                let p = p0 + d * (f / den);
                let n = DVec3::new(-c * p.x, -c * p.y, 1.0 - c * (p.z - zi)).normalize();
                (p, n)
            } else {
                (p0, DVec3::Z)
            };
            if !p.is_finite() {
                return None;
            }
            // A relative 1e-10 of slack keeps rays aimed exactly at a rim (to 1e-12 mm) inside.
            if clip == Clipping::Apertures && p.x * p.x + p.y * p.y > s.semi_diameter_mm * s.semi_diameter_mm * (1.0 + 1e-10) {
                return None;
            }
            match s.kind {
                SurfaceKind::Stop => {}
                SurfaceKind::Ideal { focal_length_mm: fl } => {
                    d = DVec3::new(d.x / d.z - p.x / fl, d.y / d.z - p.y / fl, 1.0).normalize();
                }
                SurfaceKind::Sphere { index_after, .. } => {
                    let n1 = if i == 0 { 1.0 } else { self.media[i - 1] };
                    d = refract(d, normal, n1 / index_after)?;
                }
            }
            o = p;
        }
        (o.is_finite() && d.is_finite()).then_some(Ray { origin: o, direction: d })
    }

    /// Trace a lens-local ray backwards, from the image side towards the object (direction with
    /// negative z), through every surface from the last to the first: the path of a camera ray
    /// from a sensor point into the scene (the traced camera, [`crate::camera::traced`]).
    /// Returns the ray leaving the first surface into object space (origin on it), or `None`
    /// when the ray is lost (a miss, TIR, a hit outside a semi-diameter or the stop with
    /// [`Clipping::Apertures`]).
    ///
    /// The same surface models as [`trace_local`](Self::trace_local), run in reverse: the sphere
    /// intersection takes the vertex branch for either direction (the root of c t² − 2 g t + f = 0
    /// nearest the vertex plane, t = f / (g + sign(g) √(g² − c f))); Snell's law goes from the
    /// medium behind each surface into the one in front of it; an ideal surface adds back what
    /// the forward transfer subtracts (`l/n = l'/n' + x/f`), its exact inverse.
    #[inline]
    pub fn trace_local_reverse(&self, ray: Ray, clip: Clipping) -> Option<Ray> {
        self.trace_local_reverse_to(ray, 0, clip)
    }

    /// As [`trace_local_reverse`](Self::trace_local_reverse), but only through the surfaces from
    /// the last down to `first` (inclusive): with `first` = the stop index the ray leaving the
    /// stop, its origin the stop hit (image-side chief-ray aiming, crate::sweep::traced_truth).
    #[inline]
    pub fn trace_local_reverse_to(&self, ray: Ray, first: usize, clip: Clipping) -> Option<Ray> {
        let mut o = ray.origin;
        let mut d = ray.direction;
        for i in (first..self.prescription.surfaces.len()).rev() {
            let s = &self.prescription.surfaces[i];
            let zi = self.z_mm[i];
            if !(d.z < 0.0) {
                return None;
            }
            let p0 = o + d * ((zi - o.z) / d.z);
            let c = s.curvature_per_mm();
            let (p, normal) = if c != 0.0 && matches!(s.kind, SurfaceKind::Sphere { .. }) {
                let (x, y) = (p0.x, p0.y);
                let f = c * (x * x + y * y);
                let g = d.z - c * (x * d.x + y * d.y);
                let disc = g * g - c * f;
                if disc < 0.0 {
                    return None;
                }
                // The root of smaller |t| (g < 0 for most backward rays: den = g − √disc).
                let den = if g < 0.0 { g - disc.sqrt() } else { g + disc.sqrt() };
                if den == 0.0 {
                    return None;
                }
                let p = p0 + d * (f / den);
                let n = DVec3::new(-c * p.x, -c * p.y, 1.0 - c * (p.z - zi)).normalize();
                (p, n)
            } else {
                (p0, DVec3::Z)
            };
            if !p.is_finite() {
                return None;
            }
            if clip == Clipping::Apertures && p.x * p.x + p.y * p.y > s.semi_diameter_mm * s.semi_diameter_mm * (1.0 + 1e-10) {
                return None;
            }
            match s.kind {
                SurfaceKind::Stop => {}
                SurfaceKind::Ideal { focal_length_mm: fl } => {
                    // Tangents are those of the line, whichever way it runs.
                    d = -DVec3::new(d.x / d.z + p.x / fl, d.y / d.z + p.y / fl, 1.0).normalize();
                }
                SurfaceKind::Sphere { .. } => {
                    let n_behind = self.media[i];
                    let n_front = if i == 0 { 1.0 } else { self.media[i - 1] };
                    d = refract(d, normal, n_behind / n_front)?;
                }
            }
            o = p;
        }
        (o.is_finite() && d.is_finite()).then_some(Ray { origin: o, direction: d })
    }

    /// Scale the aperture stop's semi-diameter by `factor` (> 0): the same lens stopped down
    /// (< 1) or opened up (> 1); the paraxial pupils scale with it, their positions do not.
    pub fn with_stop_scaled(mut self, factor: f64) -> Result<Self> {
        if !(factor.is_finite() && factor > 0.0) {
            return Err(Error::invalid("stop scale", factor, "must be finite and > 0"));
        }
        self.prescription.surfaces[self.stop].semi_diameter_mm *= factor;
        Ok(self)
    }

    /// Trace a ray given in {C} through the whole lens; returns the exit ray in {C}.
    pub fn trace(&self, placement: &LensPlacement, ray: &Ray, clip: Clipping) -> Option<Ray> {
        let local = Ray { origin: placement.local_point(ray.origin), direction: placement.local_dir(ray.direction).normalize() };
        let out = self.trace_local(local, 0..self.prescription.surfaces.len(), clip)?;
        Some(Ray { origin: placement.camera_point(out.origin), direction: placement.camera_dir(out.direction) })
    }

    /// Where a lens-local ray from `o` with direction tangents (a, b) meets the stop plane.
    fn stop_hit(&self, o: DVec3, ab: [f64; 2]) -> Option<DVec2> {
        let d = DVec3::new(ab[0], ab[1], 1.0).normalize();
        let zs = self.z_mm[self.stop];
        let r = if self.stop == 0 {
            Ray { origin: o, direction: d }
        } else {
            self.trace_local(Ray { origin: o, direction: d }, 0..self.stop, Clipping::None)?
        };
        if !(r.direction.z > 0.0) {
            return None;
        }
        let p = r.at((zs - r.origin.z) / r.direction.z);
        p.is_finite().then_some(DVec2::new(p.x, p.y))
    }

    /// The launch ray (in {C}, from `object`) that meets the stop plane at `stop_xy_mm`
    /// (lens-local stop coordinates, mm). Newton on the direction tangents, see the module docs.
    pub fn aim_at_stop(&self, placement: &LensPlacement, object: DVec3, stop_xy_mm: DVec2) -> Result<Ray> {
        let o = placement.local_point(object);
        if !o.is_finite() {
            return Err(Error::invalid("object_point", format!("{object:?}"), "must be finite"));
        }
        if !(o.z < 0.0) {
            return Err(Error::invalid(
                "object_point",
                format!("{:?}", object.to_array()),
                "the object point must lie in front of the first lens surface",
            ));
        }
        // Paraxial start: aim at the conjugate point on the entrance pupil.
        let q = DVec3::new(stop_xy_mm.x * self.ep_scale, stop_xy_mm.y * self.ep_scale, self.ep_mm);
        let dz = q.z - o.z;
        let mut x = if dz.abs() > 1e-9 { [(q.x - o.x) / dz, (q.y - o.y) / dz] } else { [0.0, 0.0] };
        let resid = |x: [f64; 2]| self.stop_hit(o, x).map(|p| p - stop_xy_mm);
        let mut g = match resid(x) {
            Some(g) => g,
            None => {
                x = [0.0, 0.0];
                resid(x).ok_or_else(|| Error::Solver(format!("ray aiming: no ray from {:?} reaches the stop", object.to_array())))?
            }
        };
        // Accepted residual when roundoff stops Newton first (far objects carry larger roundoff).
        let accept_mm = 1e-9 * (1.0 + o.length() * 1e-3);
        for _ in 0..100 {
            if g.length() <= AIM_TOLERANCE_MM {
                break;
            }
            // Central-difference Jacobian of the stop hit with respect to the tangents.
            let mut jac = [[0.0; 2]; 2];
            for k in 0..2 {
                let h = 1e-7 * (1.0 + x[k].abs());
                let (mut xp, mut xm) = (x, x);
                xp[k] += h;
                xm[k] -= h;
                let col = match (resid(xp), resid(xm)) {
                    (Some(a), Some(b)) => (a - b) / (2.0 * h),
                    (Some(a), None) => (a - g) / h,
                    (None, Some(b)) => (g - b) / h,
                    (None, None) => return Err(Error::Solver("ray aiming: Jacobian rays are lost".into())),
                };
                jac[0][k] = col.x;
                jac[1][k] = col.y;
            }
            let det = jac[0][0] * jac[1][1] - jac[0][1] * jac[1][0];
            if det == 0.0 || !det.is_finite() {
                return Err(Error::Solver("ray aiming: singular Jacobian".into()));
            }
            let dx = [
                -(jac[1][1] * g.x - jac[0][1] * g.y) / det,
                -(-jac[1][0] * g.x + jac[0][0] * g.y) / det,
            ];
            let mut lambda = 1.0;
            let mut accepted = false;
            for _ in 0..40 {
                let xn = [x[0] + lambda * dx[0], x[1] + lambda * dx[1]];
                if let Some(gn) = resid(xn) {
                    if gn.length() < g.length() {
                        x = xn;
                        g = gn;
                        accepted = true;
                        break;
                    }
                }
                lambda *= 0.5;
            }
            if !accepted {
                break; // roundoff floor
            }
        }
        if !(g.length() <= accept_mm) {
            return Err(Error::Solver(format!(
                "ray aiming from {:?} to stop point {:?} did not converge (residual {:.3e} mm)",
                object.to_array(),
                stop_xy_mm.to_array(),
                g.length()
            )));
        }
        let d_local = DVec3::new(x[0], x[1], 1.0).normalize();
        Ok(Ray { origin: object, direction: placement.camera_dir(d_local) })
    }

    /// Aim at a stop point and trace through the whole lens; the exit ray in {C}
    /// (`Ok(None)` when apertures clip it).
    pub fn trace_from_object(&self, placement: &LensPlacement, object: DVec3, stop_xy_mm: DVec2, clip: Clipping) -> Result<Option<Ray>> {
        let launch = self.aim_at_stop(placement, object, stop_xy_mm)?;
        Ok(self.trace(placement, &launch, clip))
    }

    /// The chief ray's exit ray (through the stop centre; apertures ignored) in {C}.
    pub fn chief_ray(&self, placement: &LensPlacement, object: DVec3) -> Result<Ray> {
        self.trace_from_object(placement, object, DVec2::ZERO, Clipping::None)?
            .ok_or_else(|| Error::Solver(format!("the chief ray from {:?} is lost in the lens", object.to_array())))
    }

    /// Marginal ray: aimed at the stop rim at azimuth `azimuth_rad` (0 = local +x); exit ray in {C}.
    pub fn marginal_ray(&self, placement: &LensPlacement, object: DVec3, azimuth_rad: f64) -> Result<Option<Ray>> {
        let a = self.stop_semi_diameter_mm();
        self.trace_from_object(placement, object, DVec2::new(azimuth_rad.cos(), azimuth_rad.sin()) * a, Clipping::Apertures)
    }

    /// Exit rays (in {C}) of a pupil bundle from `object`: rays aimed at `fill` x the stop radius
    /// times each sampling point. Clipped rays are left out; the first ray is the chief ray.
    pub fn trace_bundle(&self, placement: &LensPlacement, object: DVec3, sampling: &PupilSampling, fill: f64, clip: Clipping) -> Result<Vec<Ray>> {
        let a = self.stop_semi_diameter_mm() * fill;
        let mut out = Vec::new();
        for p in sampling.points() {
            if let Some(r) = self.trace_from_object(placement, object, p * a, clip)? {
                out.push(r);
            }
        }
        Ok(out)
    }
}

/// Where the line of `ray` meets the sensor plane, in {I} (mm). The whole line counts (a
/// negative parameter is a virtual intersection, as in Eq. 12). `None` when parallel.
pub fn intersect_sensor(ray: &Ray, sensor: &SensorPose) -> Option<DVec2> {
    let n = sensor.normal();
    let den = n.dot(ray.direction);
    if den == 0.0 {
        return None;
    }
    let t = n.dot(sensor.pivot() - ray.origin) / den;
    let p = sensor.sensor_from_camera(ray.at(t));
    let q = DVec2::new(p.x, p.y);
    q.is_finite().then_some(q)
}

/// Spot diagram of exit rays on a sensor (rays parallel to it are left out). RMS about the
/// centroid.
pub fn spot_on_sensor(rays: &[Ray], sensor: &SensorPose) -> SpotDiagram {
    let points: Vec<DVec2> = rays.iter().filter_map(|r| intersect_sensor(r, sensor)).collect();
    let n = points.len().max(1) as f64;
    let centroid = points.iter().copied().sum::<DVec2>() / n;
    let ms = points.iter().map(|p| (*p - centroid).length_squared()).sum::<f64>() / n;
    SpotDiagram { points, centroid, rms_radius_mm: ms.sqrt() }
}

/// Snell's law in vector form: the unit direction `d` refracted at a surface of unit normal
/// `normal` (either orientation) with index ratio `mu` = n_incident / n_transmitted; None on
/// total internal reflection. Shared by the forward and the reverse trace.
#[inline]
fn refract(d: DVec3, normal: DVec3, mu: f64) -> Option<DVec3> {
    let mut nn = normal;
    let mut cosi = nn.dot(d);
    if cosi < 0.0 {
        nn = -nn;
        cosi = -cosi;
    }
    let k = 1.0 - mu * mu * (1.0 - cosi * cosi);
    if k < 0.0 {
        return None; // total internal reflection
    }
    Some((d * mu + nn * (k.sqrt() - mu * cosi)).normalize())
}
