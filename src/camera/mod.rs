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
//!
//! `[camera.optics]` (aperture shape, wavefront aberrations, diffraction; [`crate::psf`]) is
//! applied by [`PupilCamera::with_optics`]; when it is all off the camera keeps the affine fast
//! path and nothing else runs.
//!
//! `[camera.optics] model = "traced"` attaches a [`traced::TracedCamera`]
//! ([`PupilCamera::with_traced`]): `generate_ray` then traces every sample through the lens
//! prescription instead (same poses, grid and normalisation).

pub mod traced;

pub mod lanes;

pub mod desc;
pub use desc::{build_camera, CameraDesc, Pivot, PoseDesc};

use crate::error::{Error, Result};
use crate::optics::imaging::{inverse_collineation, pupil_centres};
use crate::optics::{LensPose, PupilLens, SensorPose};
use crate::psf::{OpticsDesc, WaveOptics};
use crate::sampling::concentric_disk;
use crate::sensor_grid::SensorGrid;
use glam::{DMat4, DVec3, DVec4};
use lanes::{F64Lanes, F64x4};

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
    /// `Some(c)`: the ray serves colour channel c only (per-channel diffraction PSFs, see
    /// [`crate::psf`]); the renderer keeps channel c of the path's colour. `None`: all channels.
    pub channel: Option<u8>,
}

/// Everything needed to turn sensor samples into rays. Build with [`PupilCamera::new`]; read
/// with the accessors; change with the `with_*` methods, which rebuild the cached per-pixel
/// maps (the fields are private so a changed lens or pose can never leave them stale).
#[derive(Clone, Debug)]
pub struct PupilCamera {
    lens: PupilLens,
    lens_pose: LensPose,
    sensor: SensorPose,
    grid: SensorGrid,
    radiometry: Radiometry,
    /// Rigid transform from {C} to world (mm).
    world_from_camera: DMat4,
    // Cached (derived from the fields above by `new`).
    object_from_image: DMat4,
    entrance_pupil: DVec3,
    exit_pupil: DVec3,
    exit_pupil_radius_mm: f64,
    irradiance_norm: f64,
    fast: FastMaps,
    /// Aperture shape, aberrations, diffraction (`None`: the geometric camera, fast path).
    wave: Option<std::sync::Arc<WaveOptics>>,
    /// `[camera.optics] model = "traced"`: rays traced through the prescription ([`traced`]).
    traced: Option<std::sync::Arc<traced::TracedCamera>>,
}

/// Per-camera affine maps that [`PupilCamera::generate_ray`] evaluates instead of the per-ray
/// 4×4 collineation and pose algebra. Every map below is affine in its inputs, so it is fixed by
/// its value at the origin and its two partial derivatives:
/// - (col, row) → the homogeneous conjugate point X, already in world space (a 4-vector:
///   world_from_camera applied to homogeneous points keeps `w`);
/// - (col, row) → the sensor point x̂ in {C} (for the radiometric weight);
/// - (dx, dy) on the unit disk → the entrance-pupil point e (world) and exit-pupil point ê ({C}).
///
/// The direction is the line e–X as in [`PupilCamera::ray_in_camera`]; it is oriented with the
/// lens axis mapped by the inverse-transpose of world_from_camera's linear part, which gives the
/// same sign as the camera-frame test for any invertible affine `world_from_camera`.
#[derive(Clone, Debug)]
struct FastMaps {
    x0: DVec4,
    x_col: DVec4,
    x_row: DVec4,
    xh0: DVec3,
    xh_col: DVec3,
    xh_row: DVec3,
    e0: DVec3,
    e_dx: DVec3,
    e_dy: DVec3,
    eh0: DVec3,
    eh_dx: DVec3,
    eh_dy: DVec3,
    /// Lens axis for the orientation test, in world space (inverse-transpose mapped).
    axis_world: DVec3,
    /// Lens axis and sensor normal in {C} (weights).
    axis: DVec3,
    sensor_normal: DVec3,
    /// Wave optics: the lens's transverse axes in {C}, 1 / sensor half-diagonal (the Seidel
    /// field normalisation), and the change of the world conjugate X per mm of target shift
    /// along each transverse axis (linear: X is the collineation of a homogeneous point).
    lens_x: DVec3,
    lens_y: DVec3,
    inv_h_max: f64,
    x_sx: DVec4,
    x_sy: DVec4,
    /// The entrance-pupil centre as the collineation gives it, M·(Ê, 1) with M = world_from_camera ·
    /// object_from_image, in M's homogeneous scale (the through-focus path's combination).
    x_e: DVec4,
}

impl FastMaps {
    // The camera's parts as they are stored, one argument each; a bundle struct would only rename them.
    #[allow(clippy::too_many_arguments)]
    fn new(
        lens: &PupilLens,
        lens_pose: &LensPose,
        sensor: &SensorPose,
        grid: &SensorGrid,
        world_from_camera: &DMat4,
        object_from_image: &DMat4,
        entrance_pupil: DVec3,
        exit_pupil: DVec3,
        a: f64,
    ) -> FastMaps {
        let r = lens_pose.rotation.0;
        let xh_at = |col: f64, row: f64| {
            let s = grid.sensor_from_pixel(col, row);
            sensor.camera_from_sensor(s.x, s.y)
        };
        let x_at = |col: f64, row: f64| *world_from_camera * (*object_from_image * xh_at(col, row).extend(1.0));
        let (xh0, x0) = (xh_at(0.0, 0.0), x_at(0.0, 0.0));
        let e_at = |dx: f64, dy: f64| {
            let off = r * (DVec3::new(dx, dy, 0.0) * a);
            (world_from_camera.transform_point3(entrance_pupil + off / lens.pupil_magnification), exit_pupil + off)
        };
        let (e0, eh0) = e_at(0.0, 0.0);
        let (ex, ehx) = e_at(1.0, 0.0);
        let (ey, ehy) = e_at(0.0, 1.0);
        let lin = glam::DMat3::from_mat4(*world_from_camera);
        let axis_world = lin.inverse().transpose() * r.z_axis;
        let m = *world_from_camera * *object_from_image;
        FastMaps {
            lens_x: r.x_axis,
            lens_y: r.y_axis,
            inv_h_max: 2.0 / grid.width_mm().hypot(grid.height_mm()),
            x_sx: m * r.x_axis.extend(0.0),
            x_sy: m * r.y_axis.extend(0.0),
            x_e: m * exit_pupil.extend(1.0),
            x0,
            x_col: x_at(1.0, 0.0) - x0,
            x_row: x_at(0.0, 1.0) - x0,
            xh0,
            xh_col: xh_at(1.0, 0.0) - xh0,
            xh_row: xh_at(0.0, 1.0) - xh0,
            e0,
            e_dx: ex - e0,
            e_dy: ey - e0,
            eh0,
            eh_dx: ehx - eh0,
            eh_dy: ehy - eh0,
            axis_world,
            axis: r.z_axis,
            sensor_normal: sensor.normal(),
        }
    }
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
        let object_from_image = inverse_collineation(&lens, &lens_pose);
        let fast = FastMaps::new(&lens, &lens_pose, &sensor, &grid, &world_from_camera, &object_from_image, entrance_pupil, exit_pupil, a);
        Ok(PupilCamera {
            object_from_image,
            fast,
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
            wave: None,
            traced: None,
        })
    }

    /// The lens (positions in {C}, mm).
    pub fn lens(&self) -> PupilLens {
        self.lens
    }
    pub fn lens_pose(&self) -> LensPose {
        self.lens_pose
    }
    pub fn sensor(&self) -> SensorPose {
        self.sensor
    }
    /// The pixel grid (pixel ↔ sensor frame {I}).
    pub fn grid(&self) -> SensorGrid {
        self.grid
    }
    pub fn radiometry(&self) -> Radiometry {
        self.radiometry
    }
    /// Rigid transform from {C} to world (mm).
    pub fn world_from_camera(&self) -> DMat4 {
        self.world_from_camera
    }

    /// The same camera with other geometry: every cached map is rebuilt and the optics and the
    /// traced lens are kept (the traced lens's bounds depend only on the lens and sensor, so a
    /// changed lens, pose or sensor drops it: rebuild it with `camera::traced::attach`).
    fn rebuilt(&self, lens: PupilLens, lens_pose: LensPose, sensor: SensorPose, grid: SensorGrid, radiometry: Radiometry, world_from_camera: DMat4) -> Result<Self> {
        let same_optics_geometry = lens == self.lens && lens_pose == self.lens_pose && sensor == self.sensor;
        let mut c = PupilCamera::new(lens, lens_pose, sensor, grid, radiometry, world_from_camera)?;
        c.wave = self.wave.clone();
        if same_optics_geometry {
            c.traced = self.traced.clone();
        }
        Ok(c)
    }
    /// The camera with another lens pose (tilt about the pivot).
    pub fn with_lens_pose(&self, lens_pose: LensPose) -> Result<Self> {
        self.rebuilt(self.lens, lens_pose, self.sensor, self.grid, self.radiometry, self.world_from_camera)
    }
    /// The camera with another sensor pose (distance and tilt).
    pub fn with_sensor(&self, sensor: SensorPose) -> Result<Self> {
        self.rebuilt(self.lens, self.lens_pose, sensor, self.grid, self.radiometry, self.world_from_camera)
    }
    /// The camera with another pixel grid.
    pub fn with_grid(&self, grid: SensorGrid) -> Result<Self> {
        self.rebuilt(self.lens, self.lens_pose, self.sensor, grid, self.radiometry, self.world_from_camera)
    }
    /// The camera with another radiometric weighting.
    pub fn with_radiometry(&self, radiometry: Radiometry) -> Result<Self> {
        self.rebuilt(self.lens, self.lens_pose, self.sensor, self.grid, radiometry, self.world_from_camera)
    }
    /// The camera placed elsewhere in the world.
    pub fn with_world_from_camera(&self, world_from_camera: DMat4) -> Result<Self> {
        self.rebuilt(self.lens, self.lens_pose, self.sensor, self.grid, self.radiometry, world_from_camera)
    }

    /// The camera with `[camera.optics]` applied (aperture shape, aberrations, diffraction; see
    /// [`crate::psf`]). Optics that are all off leave the geometric fast path in place.
    pub fn with_optics(mut self, optics: &OpticsDesc) -> Result<Self> {
        if optics.is_off() {
            self.wave = None;
            return Ok(self);
        }
        if !(self.exit_pupil_radius_mm > 0.0) {
            return Err(Error::invalid("camera.optics", "(given)", "aperture shape, aberrations and diffraction need a lens with a non-zero aperture (not a pinhole)"));
        }
        self.wave = Some(WaveOptics::shared(optics)?);
        Ok(self)
    }

    /// The camera with its rays traced through a prescription ([`traced`]; `model = "traced"`):
    /// `generate_ray` dispatches to it. Wave optics do not combine with it (scene loading
    /// refuses the combination).
    pub fn with_traced(mut self, t: traced::TracedCamera) -> Self {
        self.wave = None;
        self.traced = Some(std::sync::Arc::new(t));
        self
    }

    /// The traced camera, if this camera traces its prescription.
    pub fn traced(&self) -> Option<&traced::TracedCamera> {
        self.traced.as_deref()
    }

    /// The prepared optics, if any.
    pub fn wave_optics(&self) -> Option<&WaveOptics> {
        self.wave.as_deref()
    }

    /// Whether camera samples take two more sampler dimensions (the diffraction PSF offset):
    /// then call [`generate_ray_psf`](Self::generate_ray_psf) with them.
    #[inline]
    pub fn samples_psf(&self) -> bool {
        self.wave.as_ref().is_some_and(|w| w.diffraction())
    }

    /// As [`generate_ray`](Self::generate_ray) with the PSF sample `psf` ∈ [0, 1)² (used only
    /// when [`samples_psf`](Self::samples_psf)); aperture shape and aberrations apply.
    /// `depth_mm`: the scene's depth along the chief ray of (col, row) — the distance from the
    /// entrance-pupil centre along [`chief_ray`](Self::chief_ray) to the closest surface,
    /// `f64::INFINITY` for a miss — when the camera [`probes_depth`](Self::probes_depth). With the
    /// through-focus tables the PSF is then the exact one of the probed point's defocus and every
    /// pupil ray of the sample passes through the same object point (see [`crate::psf`]);
    /// `None` takes the convolution path.
    pub fn generate_ray_psf(&self, col: f64, row: f64, pupil_u: f64, pupil_v: f64, psf: (f64, f64), depth_mm: Option<f64>) -> Option<CameraRay> {
        match (&self.wave, depth_mm) {
            (None, _) => self.generate_ray(col, row, pupil_u, pupil_v),
            // The common Zemax-grade case (disk, m = 0 terms, no field-dependent Seidel terms).
            (Some(w), Some(t)) if w.through_focus() && !w.any_geometric => self.generate_ray_through_focus(w, col, row, pupil_u, pupil_v, psf, t),
            (Some(w), _) => self.generate_ray_wave(w, col, row, pupil_u, pupil_v, psf, depth_mm),
        }
    }

    /// Whether camera samples take the through-focus path (diffraction with a rotationally
    /// symmetric pupil, [`crate::psf::ThroughFocus`]): the render loop then probes the scene along
    /// [`chief_ray`](Self::chief_ray) and passes the distance to
    /// [`generate_ray_psf`](Self::generate_ray_psf).
    #[inline]
    pub fn probes_depth(&self) -> bool {
        self.wave.as_ref().is_some_and(|w| w.through_focus())
    }

    /// The ideal chief ray of the sensor point at continuous pixel position (col, row), in world
    /// space: from the entrance-pupil centre towards the conjugate of x̂, unit direction into the
    /// scene. `None` when degenerate.
    #[inline]
    pub fn chief_ray(&self, col: f64, row: f64) -> Option<(DVec3, DVec3)> {
        let f = &self.fast;
        let x = f.x0 + f.x_col * col + f.x_row * row;
        Some((f.e0, line_into_scene(x, f.e0, f.axis_world)?))
    }

    /// The wave-optics ray: pupil point from the aperture shape, the sensor point re-aimed by the
    /// transverse ray aberration ε and the PSF offset δ (the ideal ray through ê towards x̂ − ε − δ;
    /// see [`crate::psf`]), both in the lens's transverse plane. Uses the affine fast maps: a
    /// shift s of the target point moves the homogeneous conjugate by s.x·X_sx + s.y·X_sy.
    ///
    /// Through focus (`depth_mm` given and tables present): the probed point O = E + t·d̂ on the
    /// chief ray of x̂ (t = `depth_mm`) lies on the homogeneous line (E, 1) → X(x̂) = (X, w) at
    /// parameter τ = t (d̂·D)/|D|², D = X − wE; the point at O's depth whose chief image is
    /// x̂ − s is then X_O' = (1 − τw)(E, 1) + τ X(x̂ − s) (the collineation maps O's
    /// axis-perpendicular plane to one, and is linear in homogeneous coordinates), and for a miss
    /// (τ → ∞) −w (E, 1) + X(x̂ − s). O's Gaussian image lies on the image-side chief ray at
    /// û_q = σ û_s with 1/σ = 1 + (1/τ − w)/k (k the homogeneous scale of M·(Ê, 1)); its
    /// defocus at the sensor is W020 = (r_p²/2)(1/û_q − 1/û_s)/λ waves, positive when the rays
    /// cross before the sensor (û_q < û_s), as ε = −(û/r_p)λ∇W has it (the sign is tested in
    /// tests/wave_optics.rs with Z11).
    #[allow(clippy::too_many_arguments)] // the camera sample's parts, one argument each
    fn generate_ray_wave(&self, w: &WaveOptics, col: f64, row: f64, pupil_u: f64, pupil_v: f64, psf: (f64, f64), depth_mm: Option<f64>) -> Option<CameraRay> {
        let f = &self.fast;
        let (dx, dy) = if w.aperture.is_disk() { concentric_disk(pupil_u, pupil_v) } else { w.aperture.sample(pupil_u, pupil_v) };
        let xh = f.xh0 + f.xh_col * col + f.xh_row * row;
        let e = f.e0 + f.e_dx * dx + f.e_dy * dy;
        // The sensor point relative to the exit pupil in the lens frame: û (axial) and the field.
        let rel = xh - self.exit_pupil;
        let uh = rel.dot(f.axis);
        let a = self.exit_pupil_radius_mm;
        let mut shift = (0.0, 0.0);
        if w.any_geometric {
            let (hx, hy) = (rel.dot(f.lens_x) * f.inv_h_max, rel.dot(f.lens_y) * f.inv_h_max);
            let g = w.geometric_gradient(dx, dy, (hx, hy));
            shift = crate::optics::wavefront::transverse_ray_aberration_mm(g, w.reference_wavelength_mm, uh, a);
        }
        let mut channel = None;
        let x_chief = f.x0 + f.x_col * col + f.x_row * row;
        // Through focus: τ of the probed point and its defocus (optical path difference, mm).
        let probe = match depth_mm {
            // A degenerate chief ray ends the sample (`?`), as in the through-focus path.
            Some(t) if w.through_focus() => Some(self.probed_defocus(x_chief, t, uh)?),
            _ => None,
        };
        let mut exact = false;
        if w.diffraction() {
            let (c, d, lambda_mm) = match probe {
                Some((_, opd)) => {
                    let (c, d, l, ex) = w.sample_psf_at_defocus(psf.0, psf.1, opd);
                    exact = ex;
                    (c, d, l)
                }
                None => w.sample_psf(psf.0, psf.1),
            };
            let k = lambda_mm * uh / (2.0 * a);
            shift.0 += d.0 * k;
            shift.1 += d.1 * k;
            channel = c;
        }
        // Target x̂ − shift: its conjugate is X(x̂) − shift.x X_sx − shift.y X_sy.
        let mut x = x_chief - f.x_sx * shift.0 - f.x_sy * shift.1;
        if let (true, Some((inv_tau, _))) = (exact, probe) {
            // The point at the probed depth whose chief image is x̂ − shift (scaled by 1/τ).
            x = (inv_tau - x_chief.w) * f.e0.extend(1.0) + x;
        }
        let d = line_into_scene(x, e, f.axis_world)?;
        self.wave_ray(w, xh, (dx, dy), e, d, channel)
    }

    /// Through focus, for the chief-ray conjugate `x_chief` of a sensor point at pupil-to-image
    /// distance `uh` and the probed depth `depth_mm` (∞: a miss): 1/τ of the probed point and
    /// its defocus as an optical path difference (mm). τ = t (d̂·D)/|D|² with d̂ = ∓D/|D| (D
    /// oriented into the scene, as `line_into_scene` does, with its degenerate case: `None`),
    /// so 1/τ = ∓|D|/t.
    #[inline(always)]
    fn probed_defocus(&self, x_chief: DVec4, depth_mm: f64, uh: f64) -> Option<(f64, f64)> {
        let f = &self.fast;
        let a = self.exit_pupil_radius_mm;
        let inv_tau = if depth_mm.is_finite() {
            let dd = x_chief.truncate() - x_chief.w * f.e0;
            let along = dd.dot(f.axis_world);
            if !(along.abs() > 1e-300) {
                return None;
            }
            let len = dd.length();
            (if along > 0.0 { -len } else { len }) / depth_mm
        } else {
            0.0
        };
        Some((inv_tau, 0.5 * a * a * (inv_tau - x_chief.w) / (f.x_e.w * uh)))
    }

    /// The wave-optics camera ray from its parts (both wave paths): the irradiance weight of
    /// the sensor point against pupil point (dx, dy), times 3 for a picked colour channel (one
    /// of three sampled), and the finiteness check.
    #[inline(always)]
    fn wave_ray(&self, w: &WaveOptics, xh: DVec3, (dx, dy): (f64, f64), e: DVec3, d: DVec3, channel: Option<u8>) -> Option<CameraRay> {
        let f = &self.fast;
        let mut weight = match self.radiometry {
            Radiometry::Radiance => 1.0,
            // A smaller (polygonal) pupil passes proportionally less light.
            Radiometry::Irradiance => {
                let e_hat = f.eh0 + f.eh_dx * dx + f.eh_dy * dy;
                irradiance_weight(xh - e_hat, f.sensor_normal, f.axis, self.irradiance_norm)? * w.aperture.area_fraction
            }
        };
        if channel.is_some() {
            weight *= 3.0;
        }
        (weight.is_finite() && d.is_finite() && e.is_finite()).then_some(CameraRay { origin: e, direction: d, weight, channel })
    }

    /// [`generate_ray_wave`](Self::generate_ray_wave) through focus with no geometric
    /// aberration (the disk pupil of the through-focus tables, `w.any_geometric` false, a depth
    /// given): the same ray, without the general path's branches and its intermediate
    /// (channel, offset, λ, exact) tuple (instruction counts per sample: README "Diffraction,
    /// aberrations and aperture shape").
    #[allow(clippy::too_many_arguments)] // the camera sample's parts, one argument each
    #[inline]
    fn generate_ray_through_focus(&self, w: &WaveOptics, col: f64, row: f64, pupil_u: f64, pupil_v: f64, psf: (f64, f64), depth_mm: f64) -> Option<CameraRay> {
        let f = &self.fast;
        let (dx, dy) = concentric_disk(pupil_u, pupil_v);
        let xh = f.xh0 + f.xh_col * col + f.xh_row * row;
        let e = f.e0 + f.e_dx * dx + f.e_dy * dy;
        let uh = (xh - self.exit_pupil).dot(f.axis);
        let a = self.exit_pupil_radius_mm;
        let x_chief = f.x0 + f.x_col * col + f.x_row * row;
        let (inv_tau, opd_mm) = self.probed_defocus(x_chief, depth_mm, uh)?;
        let (channel, c, a_rest) = w.pick_channel(psf.0);
        let lambda_mm = w.wavelengths_mm[c];
        let w020 = opd_mm / lambda_mm;
        let tf = &w.through_focus[c];
        let exact = tf.covers(w020);
        // Beyond the tables: the convolution path's best-focus PSF (as sample_psf_at_defocus).
        let d = if exact { tf.sample(w020, a_rest, psf.1) } else { w.psfs[c].sample(a_rest, psf.1) };
        let k = lambda_mm * uh / (2.0 * a);
        let mut x = x_chief - f.x_sx * (d.0 * k) - f.x_sy * (d.1 * k);
        if exact {
            x = (inv_tau - x_chief.w) * f.e0.extend(1.0) + x;
        }
        let dir = line_into_scene(x, e, f.axis_world)?;
        self.wave_ray(w, xh, (dx, dy), e, dir, channel)
    }

    /// The camera ray for continuous pixel position (col, row) and a pupil sample in [0, 1)².
    /// `None` when the ray cannot leave the lens into the scene (vignetted / degenerate).
    ///
    /// Same ray and weight as [`ray_in_camera`](Self::ray_in_camera) mapped to world space, but
    /// evaluated through per-camera affine maps (see `FastMaps`): the fields of the camera are
    /// read at construction, so build a new camera after changing them.
    #[inline(always)]
    ///
    /// With `[camera.optics]` the aperture shape and aberrations apply; diffraction needs the two
    /// PSF dimensions of [`generate_ray_psf`](Self::generate_ray_psf) (without them the PSF
    /// sample is fixed at its median, (0.5, 0.5): no diffraction blur).
    pub fn generate_ray(&self, col: f64, row: f64, pupil_u: f64, pupil_v: f64) -> Option<CameraRay> {
        if let Some(w) = &self.wave {
            // Without the PSF dimensions: the cell centre of the PSF's median (see generate_ray_psf).
            return self.generate_ray_wave(w, col, row, pupil_u, pupil_v, (0.5, 0.5), None);
        }
        if let Some(t) = &self.traced {
            return t.generate_ray(col, row, pupil_u, pupil_v);
        }
        let (e, d, weight, ok) = self.fast_ray::<f64>(col, row, pupil_u, pupil_v);
        ok.then(|| CameraRay { origin: DVec3::from_array(e), direction: DVec3::from_array(d), weight, channel: None })
    }

    /// [`generate_ray`](Self::generate_ray) for four samples (the render loop's batch): with the
    /// geometric camera the four rays are computed lane-wise, each lane's bits those of
    /// `generate_ray` (one generic body, [`lanes`]); otherwise one `generate_ray` per lane.
    #[inline(always)]
    pub fn generate_rays_4(&self, col: [f64; 4], row: [f64; 4], pupil_u: [f64; 4], pupil_v: [f64; 4]) -> [Option<CameraRay>; 4] {
        self.rays_4_with::<[f64; 4]>(col, row, pupil_u, pupil_v)
    }

    /// [`generate_rays_4`](Self::generate_rays_4) in AVX lanes, for the render loop's AVX2
    /// copy (inlined there).
    ///
    /// # Safety
    /// The CPU must support avx2; call it from code compiled with `avx2` (`render_row_avx2`).
    #[cfg(target_arch = "x86_64")]
    // Always inlined, without a target feature of its own (which Rust would not let it force
    // inline): its intrinsics become single instructions inside the AVX2 caller.
    #[inline(always)]
    pub unsafe fn generate_rays_4_avx2(&self, col: [f64; 4], row: [f64; 4], pupil_u: [f64; 4], pupil_v: [f64; 4]) -> [Option<CameraRay>; 4] {
        self.rays_4_with::<lanes::Avx4>(col, row, pupil_u, pupil_v)
    }

    #[inline(always)]
    fn rays_4_with<L: F64x4>(&self, col: [f64; 4], row: [f64; 4], pupil_u: [f64; 4], pupil_v: [f64; 4]) -> [Option<CameraRay>; 4] {
        if self.wave.is_some() || self.traced.is_some() {
            return std::array::from_fn(|i| self.generate_ray(col[i], row[i], pupil_u[i], pupil_v[i]));
        }
        let (e, d, w, ok) = self.fast_ray(L::from_array(col), L::from_array(row), L::from_array(pupil_u), L::from_array(pupil_v));
        let bits = L::mask_bits(ok);
        let (e, d, w) = ([e[0].to_array(), e[1].to_array(), e[2].to_array()], [d[0].to_array(), d[1].to_array(), d[2].to_array()], w.to_array());
        let ray = |i: usize| {
            (bits >> i & 1 != 0).then(|| CameraRay {
                origin: DVec3::new(e[0][i], e[1][i], e[2][i]),
                direction: DVec3::new(d[0][i], d[1][i], d[2][i]),
                weight: w[i],
                channel: None,
            })
        };
        [ray(0), ray(1), ray(2), ray(3)]
    }

    /// The geometric camera's ray (the fast maps, `FastMaps`) in lanes: origin e, unit
    /// direction, weight and the lanes that have a ray (leaving the lens into the scene, with a
    /// finite weight, direction and origin). One `f64` lane is [`generate_ray`](Self::generate_ray).
    #[inline(always)]
    fn fast_ray<L: F64Lanes>(&self, col: L, row: L, pupil_u: L, pupil_v: L) -> ([L; 3], [L; 3], L, L::Mask) {
        let f = &self.fast;
        let (dx, dy) = concentric_disk(pupil_u, pupil_v);
        let x = affine(f.x0.to_array(), f.x_col.to_array(), f.x_row.to_array(), col, row);
        let e = affine(f.e0.to_array(), f.e_dx.to_array(), f.e_dy.to_array(), dx, dy);
        let (d, ok_line) = line_into_scene_lanes(x, e, f.axis_world);
        let (weight, ok_weight) = match self.radiometry {
            Radiometry::Radiance => (L::splat(1.0), ok_line),
            Radiometry::Irradiance => {
                let xh = affine(f.xh0.to_array(), f.xh_col.to_array(), f.xh_row.to_array(), col, row);
                let e_hat = affine(f.eh0.to_array(), f.eh_dx.to_array(), f.eh_dy.to_array(), dx, dy);
                let v = [xh[0].sub(e_hat[0]), xh[1].sub(e_hat[1]), xh[2].sub(e_hat[2])];
                irradiance_weight_lanes(v, f.sensor_normal, f.axis, self.irradiance_norm)
            }
        };
        let ok = L::and(L::and(ok_line, ok_weight), L::and(weight.finite(), L::and(finite3(d), finite3(e))));
        (e, d, weight, ok)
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
        let d = line_into_scene(xo, e, axis)?;
        let weight = match self.radiometry {
            Radiometry::Radiance => 1.0,
            // The image-side ray runs from the exit-pupil point to the sensor point.
            Radiometry::Irradiance => irradiance_weight(xh - e_hat, self.sensor.normal(), axis, self.irradiance_norm)?,
        };
        (weight.is_finite() && d.is_finite()).then_some((e, d, weight))
    }
}

/// The unit direction of the line through the pupil point `e` and the homogeneous conjugate
/// point `x` (`x.xyz − w e`, valid for w = 0 too), oriented into the scene (against `axis`).
#[inline]
fn line_into_scene(x: DVec4, e: DVec3, axis: DVec3) -> Option<DVec3> {
    let (d, ok) = line_into_scene_lanes::<f64>(x.to_array(), e.to_array(), axis);
    ok.then(|| DVec3::from_array(d))
}

/// [`line_into_scene`] in lanes (glam's operations and order: `d = x.xyz − w e`, the dot product
/// left to right, `normalize` as d · (1 / √(d·d))); the mask is false where it gives `None`.
#[inline(always)]
fn line_into_scene_lanes<L: F64Lanes>(x: [L; 4], e: [L; 3], axis: DVec3) -> ([L; 3], L::Mask) {
    let d = [x[0].sub(x[3].mul(e[0])), x[1].sub(x[3].mul(e[1])), x[2].sub(x[3].mul(e[2]))];
    let along = L::dot(d, splat3(axis));
    // A NaN in `d` makes `along` NaN (rejected here); an infinite one survives to the normalised
    // direction as a NaN (inf · 0), which every caller rejects with its finiteness test.
    let ok = along.abs().gt(L::splat(1e-300));
    let flip = along.gt(L::splat(0.0));
    // Written out, not `array::map` (see [`affine`]; perf: 9 % of a card frame in out-of-line
    // `_mm256_xor_pd`/`_mm256_blendv_pd` called from core's `try_map`).
    let d = [L::select(flip, d[0].neg(), d[0]), L::select(flip, d[1].neg(), d[1]), L::select(flip, d[2].neg(), d[2])];
    let recip = L::splat(1.0).div(L::dot(d, d).sqrt());
    ([d[0].mul(recip), d[1].mul(recip), d[2].mul(recip)], ok)
}

/// `o + a·s + b·t` per component, in glam's order ((o + a s) + b t): the camera's affine maps.
#[inline(always)]
fn affine<L: F64Lanes, const N: usize>(o: [f64; N], a: [f64; N], b: [f64; N], s: L, t: L) -> [L; N] {
    // A loop, not `array::from_fn`: a closure's body is compiled inside core's generic code,
    // without the AVX2 caller's target features, and was left there as a call (a merge that
    // changed nothing here made the card frame 1.33x slower: three out-of-line
    // `core::array::try_from_fn` in `render_row_avx2`). The same goes for `array::map`.
    let mut out = [L::splat(0.0); N];
    for i in 0..N {
        out[i] = L::splat(o[i]).add(L::splat(a[i]).mul(s)).add(L::splat(b[i]).mul(t));
    }
    out
}

/// The lanes where all three components are finite (a function, not a closure: see [`affine`]).
#[inline(always)]
fn finite3<L: F64Lanes>(v: [L; 3]) -> L::Mask {
    L::and(L::and(v[0].finite(), v[1].finite()), v[2].finite())
}

/// A vector's components in lanes (written out: see [`affine`]).
#[inline(always)]
fn splat3<L: F64Lanes>(v: DVec3) -> [L; 3] {
    [L::splat(v.x), L::splat(v.y), L::splat(v.z)]
}

/// The irradiance weight `norm · cosθ_s · cosθ_p / r²` of the image-side ray `v` (exit-pupil
/// point → sensor point); `None` when light cannot reach the sensor from the exit-pupil side.
#[inline]
fn irradiance_weight(v: DVec3, sensor_normal: DVec3, axis: DVec3, norm: f64) -> Option<f64> {
    let (w, ok) = irradiance_weight_lanes::<f64>(v.to_array(), sensor_normal, axis, norm);
    ok.then_some(w)
}

/// [`irradiance_weight`] in lanes; the mask is false where it gives `None`.
#[inline(always)]
fn irradiance_weight_lanes<L: F64Lanes>(v: [L; 3], sensor_normal: DVec3, axis: DVec3, norm: f64) -> (L, L::Mask) {
    let r2 = L::dot(v, v);
    let inv_r = L::splat(1.0).div(r2.sqrt());
    let cos_s = L::dot(v, splat3(sensor_normal)).abs().mul(inv_r);
    let cos_p = L::dot(v, splat3(axis)).mul(inv_r);
    let ok = L::and(r2.gt(L::splat(0.0)), cos_p.gt(L::splat(0.0)));
    (L::splat(norm).mul(cos_s).mul(cos_p).div(r2), ok)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::optics::{PupilLens, Rotation};

    /// The geometric camera ray as `generate_ray` computed it with glam's DVec3/DVec4 algebra
    /// before the lane-wise body (release 0.6, kept here as the reference): the generic body must
    /// give its bits, for one lane and for every lane of a batch.
    fn reference_ray(c: &PupilCamera, col: f64, row: f64, pu: f64, pv: f64) -> Option<CameraRay> {
        fn disk(u: f64, v: f64) -> (f64, f64) {
            let a = 2.0 * u - 1.0;
            let b = 2.0 * v - 1.0;
            if a == 0.0 && b == 0.0 {
                return (0.0, 0.0);
            }
            if a.abs() > b.abs() {
                let (s, c) = crate::sampling::sin_cos_quarter(std::f64::consts::FRAC_PI_4 * (b / a));
                (a * c, a * s)
            } else {
                let (s, c) = crate::sampling::sin_cos_quarter(std::f64::consts::FRAC_PI_4 * (a / b));
                (b * s, b * c)
            }
        }
        let f = &c.fast;
        let (dx, dy) = disk(pu, pv);
        let x = f.x0 + f.x_col * col + f.x_row * row;
        let e = f.e0 + f.e_dx * dx + f.e_dy * dy;
        let d = x.truncate() - x.w * e;
        let along = d.dot(f.axis_world);
        if !(along.abs() > 1e-300) {
            return None;
        }
        let d = if along > 0.0 { -d } else { d }.normalize();
        let weight = match c.radiometry {
            Radiometry::Radiance => 1.0,
            Radiometry::Irradiance => {
                let xh = f.xh0 + f.xh_col * col + f.xh_row * row;
                let v = xh - (f.eh0 + f.eh_dx * dx + f.eh_dy * dy);
                let r2 = v.length_squared();
                if !(r2 > 0.0) {
                    return None;
                }
                let inv_r = 1.0 / r2.sqrt();
                let cos_s = v.dot(f.sensor_normal).abs() * inv_r;
                let cos_p = v.dot(f.axis) * inv_r;
                if !(cos_p > 0.0) {
                    return None;
                }
                c.irradiance_norm * cos_s * cos_p / r2
            }
        };
        (weight.is_finite() && d.is_finite() && e.is_finite()).then_some(CameraRay { origin: e, direction: d, weight, channel: None })
    }

    fn bits(r: Option<CameraRay>) -> Option<([u64; 3], [u64; 3], u64)> {
        r.map(|r| (r.origin.to_array().map(f64::to_bits), r.direction.to_array().map(f64::to_bits), r.weight.to_bits()))
    }

    /// `generate_ray` and `generate_rays_4` (portable and AVX lanes) give the reference's bits
    /// for untilted and tilted lenses and sensors, a pinhole and a sensor inside the focal
    /// length, both radiometries, pupil samples on the disk map's seams (centre, diagonals,
    /// edges) and pixel positions on and far off the grid.
    #[test]
    fn lane_wise_rays_equal_the_glam_formula() {
        let grid = SensorGrid::new(0.05, 64, 48).unwrap();
        let w = DMat4::from_translation(DVec3::new(30.0, -20.0, 50.0)) * DMat4::from_rotation_y(20f64.to_radians());
        let mut cams = Vec::new();
        for (lens, tilt, sensor, dist) in [
            (PupilLens::new(50.0, 1.0, -5.0, 3.0, 20.0).unwrap(), (0.0, 0.0), (0.0, 0.0), 58.0),
            (PupilLens::new(50.0, 1.6, -5.0, 3.0, 20.0).unwrap(), (4.0, -2.0), (-3.0, 1.0), 60.0),
            (PupilLens::new(50.0, 0.7, 2.0, -4.0, 0.0).unwrap(), (1.0, 0.0), (0.0, 2.0), 52.0),
            (PupilLens::new(50.0, 1.0, 0.0, 0.0, 10.0).unwrap(), (0.0, 6.0), (0.0, 0.0), 30.0),
        ] {
            for radiometry in [Radiometry::Irradiance, Radiometry::Radiance] {
                let pose = LensPose { rotation: Rotation::from_tilts_deg(tilt.0, tilt.1).unwrap() };
                let s = SensorPose::new(dist, Rotation::from_tilts_deg(sensor.0, sensor.1).unwrap()).unwrap();
                cams.push(PupilCamera::new(lens, pose, s, grid, radiometry, w).unwrap());
            }
        }
        let us = [0.0, 0.5, 0.25, 0.75, 0.125, 0.999_999, 0.3, 0.61, 1e-9, 0.5 + 1e-12];
        let (mut some, mut none) = (0, 0);
        for c in &cams {
            for (i, &pu) in us.iter().enumerate() {
                for (j, &pv) in us.iter().enumerate() {
                    let cols = [0.0, 31.7 + i as f64, 63.999, -1e4 * j as f64];
                    let rows = [0.5, 47.2, 12.0 + j as f64, 1e4 * i as f64];
                    let pus = [pu, pv, 1.0 - pu, pu];
                    let pvs = [pv, pu, pv, 1.0 - pv];
                    let want: [_; 4] = std::array::from_fn(|k| bits(reference_ray(c, cols[k], rows[k], pus[k], pvs[k])));
                    for k in 0..4 {
                        assert_eq!(bits(c.generate_ray(cols[k], rows[k], pus[k], pvs[k])), want[k], "one lane: {:?}", (cols[k], rows[k], pus[k], pvs[k]));
                        if want[k].is_some() { some += 1 } else { none += 1 }
                    }
                    assert_eq!(c.generate_rays_4(cols, rows, pus, pvs).map(bits), want, "portable lanes");
                    #[cfg(target_arch = "x86_64")]
                    if std::is_x86_feature_detected!("avx2") {
                        // SAFETY: the CPU has avx2 (checked).
                        let got = unsafe { avx2_rays(c, cols, rows, pus, pvs) };
                        assert_eq!(got.map(bits), want, "AVX lanes");
                    }
                }
            }
        }
        // Both outcomes were exercised.
        assert!(some > 1000 && none > 50, "{some} rays, {none} without");
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_rays(c: &PupilCamera, col: [f64; 4], row: [f64; 4], pu: [f64; 4], pv: [f64; 4]) -> [Option<CameraRay>; 4] {
        // SAFETY: the caller checked avx2; compiled with it here.
        unsafe { c.generate_rays_4_avx2(col, row, pu, pv) }
    }
}
