//! Ground truth and registration of traced sweep frames (`[camera.optics] model = "traced"`,
//! issue 11 items 3 and 7): the depth, blur and inter-image homography of a frame from the lens
//! prescription itself, surface by surface (crate::prescription::trace), with the lens tilted
//! about its pivot and the sensor tilted as the traced camera ([`crate::camera::traced`]) renders
//! them — not from the pupil model, whose figures would not describe a real lens's images.
//!
//! **Chief-ray depth (`Z`).** A pixel's chief ray is the real ray from its sensor point through
//! the centre of the stop. It is aimed from the image side: the image-side line from the sensor
//! point q through a point P of the plane of the paraxial exit pupil (the traced camera's sampling
//! plane) is traced backwards to the stop, and P is solved by Newton's method (central-difference
//! Jacobian, apertures ignored, as the object-side aiming of [`Tracer::aim_at_stop`]) until the
//! stop hit is within [`AIM_TOLERANCE_MM`] of the centre. P is aimed exactly on a lattice of
//! pixel centres every [`CHIEF_NODE_STEP_PX`] pixels (and the last row/column) and bilinearly
//! interpolated between; every pixel's ray is then traced exactly through its interpolated P, so
//! the only error is the interpolated P (measured by [`chief_interpolation_error`] against exact
//! aiming of every checked pixel; README "Traced-prescription camera"). Its object-space line is
//! followed to the first hit with the BVH from where it crosses the plane of the paraxial entrance
//! pupil; `Z` is the distance from that crossing to the hit (mm), as the pupil model's `Z` is the
//! distance from the entrance-pupil centre (for an ideal-surface lens they are the same point).
//! `+inf` where the chief ray hits nothing; **NaN where no real chief ray exists** (the aimed ray
//! is lost: total internal reflection or a surface missed). A chief ray clipped by a rim
//! (vignetted) still gives the depth of its line: the pixel's light comes through the rest of the
//! pupil, around that line; the sidecar counts such pixels (`chief_ray_vignetted_pixels`).
//!
//! **Blur (`coc_traced_px`, `rms_traced_px`).** The spot of the visible point X on this frame's
//! sensor, traced forward from X through the prescription with every aperture clipping: rays
//! from X through a [`SPOT_GRID`]² grid of points on the entrance-pupil plane (a square of half
//! side 1.4 paraxial entrance-pupil radii about the chief ray's crossing, doubled while a passing
//! ray touches its border), equal weight per pupil-plane area (the object-space solid angle to
//! within (pupil radius / distance)², < 1e-4 for the scenes here), plus the rim of the passing
//! region found by bisection along [`SPOT_RIM`] azimuths. `coc_traced_px` = the largest distance
//! between two landing points (the whole spot's extent; the pupil model's `coc_px` is the same
//! quantity for its ellipse), `rms_traced_px` = the RMS distance of the grid's landing points
//! from their centroid, both in pixels (the two ends of the extent are refined by a local search
//! along the rim: they often sit at a corner between two clipping apertures). Exact spots cost
//! ~2·10³ rays, so they are tabulated: at [`BLUR_NODES`] image positions, [`BLUR_DEPTHS`] depths
//! along each node's real chief ray (uniform in 1/depth over the frame's finite `Z` range widened
//! by 25 % each way) plus the depth the pupil model focuses on it, each spot keyed by the pupil
//! model's signed defocus w of its point ([`TracedLens::defocus`]). A pixel interpolates each
//! of its four surrounding nodes linearly in w at its own point's w, then bilinearly between the
//! nodes. Keying by w instead of depth lines up the V of the blur through focus across a tilted
//! plane of focus (at one depth, neighbouring nodes are on different sides of focus); measured
//! against a dense per-pixel reference by [`blur_interpolation_error`]. `-1` where
//! the chief ray hits nothing (as `coc_px`), NaN where no ray of the point's bundle passes the
//! lens (fully vignetted) or no chief ray exists.
//!
//! **Homography.** The pupil model's inter-image map is exact for its collineation; a real lens
//! has distortion that changes with the tilt, so no homography is exact. [`traced_homography`]
//! fits one (linear least squares on normalised coordinates, h₃₃ = 1) to [`HOMOGRAPHY_NODES`]
//! correspondences of the registration plane (the plane the pupil-model homography uses): a
//! reference pixel's real chief ray meets the plane at X, X's real chief ray (aimed from the
//! object side, [`Tracer::chief_ray`]) meets the frame's sensor; the fit maps frame → reference,
//! and its residual (RMS, max, pixels) is the distortion change it cannot model. The sweep uses
//! it for registration and fusion of traced frames and records the pupil model's map beside it.

use crate::accel::Ray as BvhRay;
use crate::camera::desc::CameraDesc;
use crate::dataset::{TracedHomographyFit, COC_MISS, DEPTH_MISS};
use crate::error::{Error, Result};
use crate::optics::homography::Homography;
use crate::optics::imaging::{collineation, pupil_centres};
use crate::optics::{PlanePose, SensorPose};
use crate::prescription::trace::{intersect_sensor, Clipping, LensPlacement, Ray, Tracer};
use crate::prescription::{analyse, load_prescription};
use crate::psf::CameraModel;
use crate::sensor_grid::SensorGrid;
use glam::{DMat3, DMat4, DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

/// Spacing (pixels) of the lattice of exactly aimed chief rays.
pub const CHIEF_NODE_STEP_PX: usize = 8;
/// Image positions (columns x rows, corners included) of the blur table.
pub const BLUR_NODES: (usize, usize) = (9, 7);
/// Depths of the blur table.
pub const BLUR_DEPTHS: usize = 64;
/// Pupil grid (per side) of one spot.
pub const SPOT_GRID: usize = 20;
/// Rim azimuths of one spot.
pub const SPOT_RIM: usize = 64;
/// Bisection steps per rim azimuth (the rim to 2⁻¹² of the search radius).
pub const RIM_BISECTIONS: usize = 12;
/// Correspondences (columns x rows over the reference image) of the traced homography fit.
pub const HOMOGRAPHY_NODES: (usize, usize) = (17, 13);
/// Aiming tolerance at the stop (mm), as the object-side aiming.
pub const AIM_TOLERANCE_MM: f64 = 1e-12;
/// The pupil grid's first half side, in paraxial entrance-pupil radii.
const SPOT_BOX: f64 = 1.4;

/// The prescription placed as a traced frame's camera places it (no sampling bounds: what the
/// ground truth and the homography need).
#[derive(Clone, Debug)]
pub struct TracedLens {
    tracer: Tracer,
    placement: LensPlacement,
    stop: usize,
    /// Lens-local z (from the first vertex) of the paraxial exit and entrance pupils.
    aim_z_mm: f64,
    ep_z_mm: f64,
    /// Paraxial entrance-pupil radius (stop as the camera scales it).
    ep_radius_mm: f64,
    sensor: SensorPose,
    grid: SensorGrid,
    world_from_camera: DMat4,
    /// The pupil model's collineation and exit-pupil centre ({C}): the blur table's defocus
    /// coordinate ([`TracedLens::defocus`]).
    k: DMat4,
    exit_pupil_centre: DVec3,
}

/// A pixel's real chief ray in object space, lens-local: `e` on the entrance-pupil plane, `d`
/// the unit direction towards the object; `passes` = not clipped by any aperture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChiefRay {
    pub e: DVec3,
    pub d: DVec3,
    pub passes: bool,
}

/// A traced spot on the sensor (mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spot {
    /// Largest distance between two landing points.
    pub diameter_mm: f64,
    /// RMS distance of the pupil grid's landing points from their centroid.
    pub rms_mm: f64,
    pub centroid_mm: DVec2,
    pub rays: usize,
}

impl TracedLens {
    /// The traced lens of a camera description; `None` unless `model = "traced"` with an aperture.
    pub fn new(desc: &CameraDesc) -> Result<Option<Self>> {
        if !is_traced(desc) {
            return Ok(None);
        }
        let path = desc.prescription.as_deref().ok_or_else(|| {
            Error::invalid("camera.optics.model", "\"traced\"", "needs a lens prescription: give camera.lens.prescription (a .toml or pbrt .dat lens file)")
        })?;
        let rx = load_prescription(path)?;
        let analysis = analyse(&rx)?;
        let scale = desc.lens.entrance_pupil_diameter_mm / analysis.entrance_pupil_diameter_mm;
        let tracer = Tracer::new(&rx)?.with_stop_scaled(scale)?;
        Ok(Some(TracedLens {
            stop: tracer.stop_index(),
            placement: LensPlacement::new(desc.optics_lens_pose()?.rotation, desc.pivot_from_reference_mm),
            aim_z_mm: analysis.exit_pupil_mm,
            ep_z_mm: analysis.entrance_pupil_mm,
            ep_radius_mm: 0.5 * desc.lens.entrance_pupil_diameter_mm,
            sensor: desc.optics_sensor_pose()?,
            grid: desc.grid,
            world_from_camera: desc.world_from_camera(),
            k: collineation(&desc.lens, &desc.optics_lens_pose()?),
            exit_pupil_centre: pupil_centres(&desc.lens, &desc.optics_lens_pose()?).1,
            tracer,
        }))
    }

    pub fn placement(&self) -> &LensPlacement {
        &self.placement
    }
    pub fn tracer(&self) -> &Tracer {
        &self.tracer
    }

    /// Pixel position (col, row) as a lens-local point of the sensor.
    pub fn sensor_point_local(&self, col: f64, row: f64) -> DVec3 {
        let s = self.grid.sensor_from_pixel(col, row);
        self.placement.local_point(self.sensor.camera_from_sensor(s.x, s.y))
    }

    /// Where the image-side line q → (p, aim plane) meets the stop, traced backwards.
    fn stop_hit(&self, q: DVec3, p: DVec2) -> Option<DVec2> {
        let d = (DVec3::new(p.x, p.y, self.aim_z_mm) - q).normalize();
        let r = self.tracer.trace_local_reverse_to(Ray { origin: q, direction: d }, self.stop, Clipping::None)?;
        let h = DVec2::new(r.origin.x, r.origin.y);
        h.is_finite().then_some(h)
    }

    /// The aim-plane point whose line from the sensor point q passes the stop centre (Newton,
    /// module docs), started at `start`; `None` when no such ray exists.
    pub fn aim_chief(&self, q: DVec3, start: DVec2) -> Option<DVec2> {
        let mut p = start;
        let mut g = self.stop_hit(q, p).or_else(|| {
            p = DVec2::ZERO;
            self.stop_hit(q, p)
        })?;
        let step = 1e-6 * self.ep_radius_mm.max(1e-3);
        for _ in 0..60 {
            if g.length() <= AIM_TOLERANCE_MM {
                return Some(p);
            }
            let col = |e: DVec2| -> Option<DVec2> {
                match (self.stop_hit(q, p + e * step), self.stop_hit(q, p - e * step)) {
                    (Some(a), Some(b)) => Some((a - b) / (2.0 * step)),
                    (Some(a), None) => Some((a - g) / step),
                    (None, Some(b)) => Some((g - b) / step),
                    (None, None) => None,
                }
            };
            let j = glam::DMat2::from_cols(col(DVec2::X)?, col(DVec2::Y)?);
            let det = j.determinant();
            if !(det.abs() > 0.0 && det.is_finite()) {
                return None;
            }
            let dp = -(j.inverse() * g);
            let mut lambda = 1.0;
            let mut accepted = false;
            for _ in 0..40 {
                if let Some(gn) = self.stop_hit(q, p + dp * lambda) {
                    if gn.length() < g.length() {
                        p += dp * lambda;
                        g = gn;
                        accepted = true;
                        break;
                    }
                }
                lambda *= 0.5;
            }
            if !accepted {
                break; // the roundoff floor
            }
        }
        (g.length() <= 1e-9).then_some(p)
    }

    /// The object-space ray of the image-side line q → (p, aim plane), traced through every
    /// surface without clipping (and whether the apertures pass it).
    pub fn object_ray(&self, q: DVec3, p: DVec2) -> Option<ChiefRay> {
        let d = (DVec3::new(p.x, p.y, self.aim_z_mm) - q).normalize();
        let r = self.tracer.trace_local_reverse(Ray { origin: q, direction: d }, Clipping::None)?;
        if !(r.direction.z < 0.0) {
            return None;
        }
        let passes = self.tracer.trace_local_reverse(Ray { origin: q, direction: d }, Clipping::Apertures).is_some();
        let e = r.origin + r.direction * ((self.ep_z_mm - r.origin.z) / r.direction.z);
        e.is_finite().then_some(ChiefRay { e, d: r.direction, passes })
    }

    /// The exactly aimed chief ray of pixel position (col, row).
    pub fn chief_ray_exact(&self, col: f64, row: f64) -> Option<ChiefRay> {
        let q = self.sensor_point_local(col, row);
        self.object_ray(q, self.aim_chief(q, DVec2::ZERO)?)
    }

    /// A lens-local ray as a world ray (origin, unit direction).
    fn world_ray(&self, c: &ChiefRay) -> (DVec3, DVec3) {
        let o = self.world_from_camera.transform_point3(self.placement.camera_point(c.e));
        let d = self.world_from_camera.transform_vector3(self.placement.camera_dir(c.d)).normalize();
        (o, d)
    }

    /// Where a lens-local ray from `x` through the entrance-pupil-plane point `pt` lands on the
    /// sensor ({I}, mm), every aperture clipping.
    fn land(&self, x: DVec3, pt: DVec3) -> Option<DVec2> {
        let d = (pt - x).normalize();
        let out = self.tracer.trace_local(Ray { origin: x, direction: d }, 0..self.tracer.prescription.surfaces.len(), Clipping::Apertures)?;
        intersect_sensor(&Ray { origin: self.placement.camera_point(out.origin), direction: self.placement.camera_dir(out.direction) }, &self.sensor)
    }

    /// The traced spot of the lens-local point `x` (module docs) with an `n`² pupil grid and
    /// `rim` azimuths bisected `bisections` times; `centre` = its chief ray's entrance-pupil-plane
    /// point. `None` when no ray passes.
    pub fn spot(&self, x: DVec3, centre: DVec3, n: usize, rim: usize, bisections: usize) -> Option<Spot> {
        let mut h = SPOT_BOX * self.ep_radius_mm;
        let mut grid: Vec<(DVec2, DVec2)> = Vec::new();
        for _ in 0..4 {
            grid.clear();
            let cell = 2.0 * h / n as f64;
            let mut border = false;
            for j in 0..n {
                for i in 0..n {
                    let off = DVec2::new((i as f64 + 0.5) * cell - h, (j as f64 + 0.5) * cell - h);
                    if let Some(l) = self.land(x, centre + off.extend(0.0)) {
                        grid.push((off, l));
                        border |= i == 0 || j == 0 || i == n - 1 || j == n - 1;
                    }
                }
            }
            if !border {
                break;
            }
            h *= 2.0;
        }
        if grid.is_empty() {
            return None;
        }
        let m = grid.len() as f64;
        let centroid = grid.iter().map(|g| g.1).sum::<DVec2>() / m;
        let rms_mm = (grid.iter().map(|g| (g.1 - centroid).length_squared()).sum::<f64>() / m).sqrt();
        let pts: Vec<DVec2> = grid.iter().map(|g| g.1).collect();
        // The rim, from a point inside the passing region: per azimuth φ the last passing point
        // of the radial line (bisection).
        let c0 = if self.land(x, centre).is_some() { DVec2::ZERO } else { grid.iter().map(|g| g.0).sum::<DVec2>() / m };
        let r_out = h * std::f64::consts::SQRT_2 + c0.length();
        let rim_point = |phi: f64| -> Option<DVec2> {
            let dir = DVec2::new(phi.cos(), phi.sin());
            let (mut lo, mut hi) = (0.0, r_out);
            for _ in 0..bisections {
                let mid = 0.5 * (lo + hi);
                if self.land(x, centre + (c0 + dir * mid).extend(0.0)).is_some() { lo = mid } else { hi = mid }
            }
            self.land(x, centre + (c0 + dir * lo).extend(0.0))
        };
        // Landing points with the azimuth of rim points (NaN for the grid's).
        let mut all: Vec<(DVec2, f64)> = pts.iter().map(|p| (*p, f64::NAN)).collect();
        let step = std::f64::consts::TAU / rim.max(1) as f64;
        if self.land(x, centre + c0.extend(0.0)).is_some() {
            for k in 0..rim {
                let phi = step * k as f64;
                if let Some(l) = rim_point(phi) {
                    all.push((l, phi));
                }
            }
        }
        let farthest = |all: &[(DVec2, f64)]| {
            let mut best = (0.0f64, 0, 0);
            for i in 0..all.len() {
                for j in i + 1..all.len() {
                    let d = (all[i].0 - all[j].0).length_squared();
                    if d > best.0 {
                        best = (d, i, j);
                    }
                }
            }
            best
        };
        let (mut d2, mut bi, mut bj) = farthest(&all);
        // The extent's ends lie on the rim, often at a corner between two clipping apertures
        // that the azimuth lattice steps over: refine each rim end by a local search over its
        // azimuth (halving steps), keeping the other end fixed.
        for _ in 0..2 {
            for (end, other) in [(bi, bj), (bj, bi)] {
                let (mut p, phi0) = all[end];
                if phi0.is_nan() {
                    continue;
                }
                let q = all[other].0;
                let mut phi = phi0;
                let mut dphi = 0.5 * step;
                for _ in 0..5 {
                    for cand in [phi - dphi, phi + dphi] {
                        if let Some(l) = rim_point(cand) {
                            if (l - q).length_squared() > (p - q).length_squared() {
                                (p, phi) = (l, cand);
                            }
                        }
                    }
                    dphi *= 0.5;
                }
                all[end] = (p, phi);
            }
            (d2, bi, bj) = farthest(&all);
        }
        Some(Spot { diameter_mm: d2.sqrt(), rms_mm, centroid_mm: centroid, rays: grid.len() })
    }

    /// The pupil model's signed relative defocus of the lens-local point `x`: with X' = K·X its
    /// conjugate, Ê the exit-pupil centre and t, n the sensor pivot and normal,
    /// w = n·(X' − t) / n·(X' − Ê) (homogeneous, so finite for X' at infinity): 0 where the pupil
    /// model focuses X on the sensor, its blur-disk size in exit-pupil diameters otherwise,
    /// affine in the image-side vergence. The blur table's third coordinate (module docs).
    pub fn defocus(&self, x: DVec3) -> f64 {
        let xp = self.k * self.placement.camera_point(x).extend(1.0);
        let n = self.sensor.normal();
        n.dot(xp.truncate() - self.sensor.pivot() * xp.w) / n.dot(xp.truncate() - self.exit_pupil_centre * xp.w)
    }

    /// Where the real chief ray of the {C} point `x` (aimed from the object side) meets the
    /// sensor ({I}, mm).
    pub fn image_point(&self, x: DVec3) -> Option<DVec2> {
        let r = self.tracer.chief_ray(&self.placement, x).ok()?;
        intersect_sensor(&r, &self.sensor)
    }

    /// The real chief ray of pixel position (col, row) in {C}: (entrance-pupil-plane point, unit
    /// direction).
    pub fn chief_ray_camera(&self, col: f64, row: f64) -> Option<(DVec3, DVec3)> {
        let c = self.chief_ray_exact(col, row)?;
        Some((self.placement.camera_point(c.e), self.placement.camera_dir(c.d)))
    }
}

/// Whether a camera description's ground truth and homography come from its traced lens.
pub fn is_traced(desc: &CameraDesc) -> bool {
    desc.optics.model == CameraModel::Traced && !desc.lens.is_pinhole()
}

/// Pixel-centre positions from 0.5 to `n` − 0.5 every `step` pixels, the last included.
fn lattice(n: u32, step: usize) -> Vec<f64> {
    let mut v: Vec<f64> = (0..n as usize).step_by(step).map(|i| i as f64 + 0.5).collect();
    if v.last().is_some_and(|&l| l < n as f64 - 0.5) {
        v.push(n as f64 - 0.5);
    }
    v
}

/// `count` positions evenly from 0.5 to `n` − 0.5 (one at the centre when count or n is 1).
fn spread(n: u32, count: usize) -> Vec<f64> {
    if count <= 1 || n <= 1 {
        return vec![0.5 * n as f64];
    }
    (0..count).map(|i| 0.5 + (n as f64 - 1.0) * i as f64 / (count - 1) as f64).collect()
}

/// The index of the lattice cell holding `x` and the fraction within it.
fn cell(nodes: &[f64], x: f64) -> (usize, f64) {
    if nodes.len() < 2 {
        return (0, 0.0);
    }
    let i = nodes.partition_point(|&v| v <= x).saturating_sub(1).min(nodes.len() - 2);
    (i, ((x - nodes[i]) / (nodes[i + 1] - nodes[i])).clamp(0.0, 1.0))
}

/// The exactly aimed chief-ray lattice: aim-plane points per node (row-major), `None` where
/// aiming fails.
fn aim_lattice(lens: &TracedLens, cols: &[f64], rows: &[f64]) -> Vec<Option<DVec2>> {
    rows.par_iter()
        .flat_map_iter(|&r| cols.iter().map(move |&c| lens.aim_chief(lens.sensor_point_local(c, r), DVec2::ZERO)).collect::<Vec<_>>())
        .collect()
}

/// The interpolated aim point of pixel position (col, row); exact aiming where a lattice
/// corner failed.
fn interpolated_aim(lens: &TracedLens, nodes: &[Option<DVec2>], cols: &[f64], rows: &[f64], col: f64, row: f64) -> Option<DVec2> {
    let (i, fx) = cell(cols, col);
    let (j, fy) = cell(rows, row);
    let nc = cols.len();
    let at = |i: usize, j: usize| nodes[j.min(rows.len() - 1) * nc + i.min(nc - 1)];
    match (at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)) {
        (Some(a), Some(b), Some(c), Some(d)) => Some(a * ((1.0 - fx) * (1.0 - fy)) + b * (fx * (1.0 - fy)) + c * ((1.0 - fx) * fy) + d * (fx * fy)),
        _ => lens.aim_chief(lens.sensor_point_local(col, row), DVec2::ZERO),
    }
}

/// What the traced ground truth of a frame did (its sidecar's `traced_ground_truth`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TracedGroundTruthInfo {
    pub description: String,
    pub chief_node_step_px: usize,
    pub blur_nodes: [usize; 2],
    pub blur_depths: usize,
    pub spot_grid: usize,
    pub spot_rim: usize,
    /// Pixels with no real chief ray (Z, coc and rms NaN).
    pub no_chief_ray_pixels: usize,
    /// Pixels whose chief ray an aperture clips (values still given, module docs).
    pub chief_ray_vignetted_pixels: usize,
    /// Hit pixels whose blur is NaN (fully vignetted bundle).
    pub blur_nan_pixels: usize,
    /// Rays traced for the blur table.
    pub blur_table_rays: usize,
}

/// The words of [`TracedGroundTruthInfo::description`] (and of the manifest's ground-truth docs
/// for traced sweeps).
pub const TRACED_GT_DESCRIPTION: &str = "traced-prescription ground truth (model = \"traced\"): Z = distance (mm) along the pixel centre's real chief ray (aimed through the stop centre, traced surface by surface) from where it crosses the paraxial entrance-pupil plane to the first surface, +inf on a miss, NaN where no real chief ray exists; coc_traced_px = the whole traced spot's extent (largest distance between two landing points of rays from the visible point through a pupil grid and along the rim of the passing region, every aperture clipping) on this frame's sensor, pixels; rms_traced_px = the RMS radius of that spot about its centroid, pixels; both -1 on a miss and NaN where no ray passes or no chief ray exists; tabulated at 9 x 7 image positions x 64 depths (+ the pupil model's focus) keyed by the pupil model's signed defocus and interpolated; chief rays aimed exactly every 8 px and interpolated (src/sweep/traced_truth.rs)";

/// The ground truth of a traced frame (module docs): (depth mm, coc_traced px, rms_traced px, info).
/// `visible`: the distance to the first surface the camera sees along a ray (crate::sweep::ground_truth).
pub fn traced_layers(lens: &TracedLens, visible: &(dyn Fn(&BvhRay) -> Option<f32> + Sync)) -> (Vec<f32>, Vec<f32>, Vec<f32>, TracedGroundTruthInfo) {
    let grid = lens.grid;
    let (w, h) = (grid.width_px as usize, grid.height_px as usize);
    let (cols, rows) = (lattice(grid.width_px, CHIEF_NODE_STEP_PX), lattice(grid.height_px, CHIEF_NODE_STEP_PX));
    let nodes = aim_lattice(lens, &cols, &rows);
    // Per pixel: depth and the chief ray (lens-local), None without one.
    let per_pixel: Vec<(f32, Option<ChiefRay>)> = (0..w * h)
        .into_par_iter()
        .map(|k| {
            let (col, row) = ((k % w) as f64 + 0.5, (k / w) as f64 + 0.5);
            let Some(c) = interpolated_aim(lens, &nodes, &cols, &rows, col, row).and_then(|p| lens.object_ray(lens.sensor_point_local(col, row), p)) else {
                return (f32::NAN, None);
            };
            let (o, d) = lens.world_ray(&c);
            match visible(&BvhRay::new(o.as_vec3(), d.as_vec3())) {
                Some(t) => (t, Some(c)),
                None => (DEPTH_MISS, Some(c)),
            }
        })
        .collect();
    let depth: Vec<f32> = per_pixel.iter().map(|p| p.0).collect();
    let (lo, hi) = depth.iter().filter(|z| z.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &z| (lo.min(z as f64), hi.max(z as f64)));
    let mut coc = vec![COC_MISS; w * h];
    let mut rms = vec![COC_MISS; w * h];
    let mut info = TracedGroundTruthInfo {
        description: TRACED_GT_DESCRIPTION.into(),
        chief_node_step_px: CHIEF_NODE_STEP_PX,
        blur_nodes: [BLUR_NODES.0, BLUR_NODES.1],
        blur_depths: BLUR_DEPTHS,
        spot_grid: SPOT_GRID,
        spot_rim: SPOT_RIM,
        no_chief_ray_pixels: per_pixel.iter().filter(|p| p.1.is_none()).count(),
        chief_ray_vignetted_pixels: per_pixel.iter().filter(|p| p.1.is_some_and(|c| !c.passes)).count(),
        blur_nan_pixels: 0,
        blur_table_rays: 0,
    };
    if lo <= hi {
        let table = BlurTable::build(lens, lo, hi);
        info.blur_table_rays = table.rays;
        let pitch = grid.pixel_pitch_mm;
        coc.par_iter_mut().zip(rms.par_iter_mut()).enumerate().for_each(|(k, (c, r))| {
            let z = per_pixel[k].0;
            if per_pixel[k].1.is_none() {
                (*c, *r) = (f32::NAN, f32::NAN);
            } else if z.is_finite() {
                let ch = per_pixel[k].1.expect("a chief ray");
                let (d, s) = table.lookup((k % w) as f64 + 0.5, (k / w) as f64 + 0.5, lens.defocus(ch.e + ch.d * z as f64));
                (*c, *r) = ((d / pitch) as f32, (s / pitch) as f32);
            }
        });
        info.blur_nan_pixels = coc.iter().zip(&depth).filter(|(c, z)| c.is_nan() && z.is_finite()).count();
    } else {
        for k in 0..w * h {
            if per_pixel[k].1.is_none() {
                (coc[k], rms[k]) = (f32::NAN, f32::NAN);
            }
        }
    }
    (depth, coc, rms, info)
}

/// The spot table over (image position, pupil-model defocus) (module docs).
struct BlurTable {
    cols: Vec<f64>,
    rows: Vec<f64>,
    /// Per node (row-major): (defocus w, diameter mm, rms mm) sorted by w; NaN spots where
    /// nothing passes.
    nodes: Vec<Vec<(f64, f64, f64)>>,
    rays: usize,
}

impl BlurTable {
    fn build(lens: &TracedLens, lo_mm: f64, hi_mm: f64) -> BlurTable {
        // The depth range widened by 25 % each way: a pixel's defocus lies within its nodes'
        // sampled range (the same depth means another defocus at another field position; the
        // focus vertex of a node can lie just outside the frame's depth range).
        let (lo_mm, hi_mm) = (lo_mm / 1.25, hi_mm * 1.25);
        let g = lens.grid;
        let (cols, rows) = (spread(g.width_px, BLUR_NODES.0), spread(g.height_px, BLUR_NODES.1));
        let nd = if hi_mm > lo_mm { BLUR_DEPTHS } else { 1 };
        let inv: Vec<f64> = (0..nd).map(|i| 1.0 / lo_mm + (1.0 / hi_mm - 1.0 / lo_mm) * i as f64 / (nd - 1).max(1) as f64).collect();
        let chief: Vec<Option<ChiefRay>> = rows.iter().flat_map(|&r| cols.iter().map(move |&c| (c, r))).collect::<Vec<_>>().par_iter().map(|&(c, r)| lens.chief_ray_exact(c, r)).collect();
        // Per node the depths: uniform in 1/depth, plus the pupil model's focus on this chief ray
        // (w = 0, by bisection) when it lies in the range, so the V of the blur through focus
        // has a sample at its vertex.
        let depths: Vec<Vec<f64>> = chief
            .iter()
            .map(|c| {
                let mut z: Vec<f64> = inv.iter().map(|i| 1.0 / i).collect();
                if let Some(c) = c {
                    let w = |z: f64| lens.defocus(c.e + c.d * z);
                    let (mut a, mut b) = (lo_mm, hi_mm);
                    if nd > 1 && w(a).signum() != w(b).signum() {
                        for _ in 0..80 {
                            let m = 0.5 * (a + b);
                            if w(m).signum() == w(a).signum() { a = m } else { b = m }
                        }
                        z.push(0.5 * (a + b));
                    }
                }
                z
            })
            .collect();
        let jobs: Vec<(usize, f64)> = depths.iter().enumerate().flat_map(|(n, zs)| zs.iter().map(move |&z| (n, z))).collect();
        let out: Vec<(usize, (f64, f64, f64), usize)> = jobs
            .par_iter()
            .map(|&(node, z)| {
                let Some(c) = chief[node] else { return (node, (f64::NAN, f64::NAN, f64::NAN), 0) };
                let x = c.e + c.d * z;
                let w = lens.defocus(x);
                match lens.spot(x, c.e, SPOT_GRID, SPOT_RIM, RIM_BISECTIONS) {
                    Some(s) => (node, (w, s.diameter_mm, s.rms_mm), SPOT_GRID * SPOT_GRID + (SPOT_RIM + 40) * (RIM_BISECTIONS + 1)),
                    None => (node, (w, f64::NAN, f64::NAN), SPOT_GRID * SPOT_GRID),
                }
            })
            .collect();
        let mut nodes: Vec<Vec<(f64, f64, f64)>> = vec![Vec::new(); chief.len()];
        for (n, v, _) in &out {
            if v.0.is_finite() {
                nodes[*n].push(*v);
            }
        }
        for v in nodes.iter_mut() {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        BlurTable { cols, rows, nodes, rays: out.iter().map(|o| o.2).sum() }
    }

    /// A node's (diameter, rms) at defocus w: linear between its samples, clamped at its ends.
    fn at_node(v: &[(f64, f64, f64)], w: f64) -> Option<(f64, f64)> {
        let (first, last) = (v.first()?, v.last()?);
        if v.len() == 1 || first.0 == last.0 {
            return (first.1.is_finite() && first.2.is_finite()).then_some((first.1, first.2));
        }
        // Linear between the bracketing samples; beyond the ends (a pixel's defocus outside this
        // node's range: the range is the frame's depths along this node's chief ray) linear
        // extrapolation from the last two, the blur being close to linear in w away from focus.
        let i = v.partition_point(|p| p.0 <= w).clamp(1, v.len() - 1);
        let (a, b) = (v[i - 1], v[i]);
        let f = if b.0 > a.0 { (w - a.0) / (b.0 - a.0) } else { 0.0 };
        let s = ((a.1 + (b.1 - a.1) * f).max(0.0), (a.2 + (b.2 - a.2) * f).max(0.0));
        (s.0.is_finite() && s.1.is_finite()).then_some(s)
    }

    /// Bilinear over the image-position nodes of each node's value at w (finite corners only;
    /// NaN when none is).
    fn lookup(&self, col: f64, row: f64, w: f64) -> (f64, f64) {
        let (i, fx) = cell(&self.cols, col);
        let (j, fy) = cell(&self.rows, row);
        let (nc, nr) = (self.cols.len(), self.rows.len());
        let (mut sw, mut sd, mut sr) = (0.0, 0.0, 0.0);
        for (dj, wy) in [(0, 1.0 - fy), (1, fy)] {
            for (di, wx) in [(0, 1.0 - fx), (1, fx)] {
                let wgt = wx * wy;
                let (ii, jj) = ((i + di).min(nc - 1), (j + dj).min(nr - 1));
                if let (true, Some((d, r))) = (wgt > 0.0, Self::at_node(&self.nodes[jj * nc + ii], w)) {
                    sw += wgt;
                    sd += wgt * d;
                    sr += wgt * r;
                }
            }
        }
        if sw > 0.0 { (sd / sw, sr / sw) } else { (f64::NAN, f64::NAN) }
    }
}

/// Interpolated against exactly aimed chief rays (see [`chief_interpolation_error`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct ChiefInterpolationError {
    pub pixels: usize,
    /// Distance between the interpolated and the exact chief ray at `depth_mm` along them (mm)…
    pub max_mm: f64,
    pub rms_mm: f64,
    /// … and in pixels: divided by the distance between the exact chief rays of neighbouring
    /// pixel columns at that depth.
    pub max_px: f64,
    pub rms_px: f64,
    /// Largest miss of the stop centre by an interpolated chief ray (mm).
    pub max_stop_miss_mm: f64,
}

/// The chief-ray interpolation of the ground truth against exact aiming, on every
/// `stride`-th pixel (column and row) of the frame, at `depth_mm`.
pub fn chief_interpolation_error(desc: &CameraDesc, depth_mm: f64, stride: usize) -> Result<ChiefInterpolationError> {
    let lens = TracedLens::new(desc)?.ok_or_else(|| Error::invalid("camera.optics.model", "\"pupil\"", "needs model = \"traced\" with an aperture"))?;
    let g = lens.grid;
    let (cols, rows) = (lattice(g.width_px, CHIEF_NODE_STEP_PX), lattice(g.height_px, CHIEF_NODE_STEP_PX));
    let nodes = aim_lattice(&lens, &cols, &rows);
    let pix: Vec<(f64, f64)> = (0..g.height_px as usize).step_by(stride.max(1)).flat_map(|r| (0..g.width_px as usize - 1).step_by(stride.max(1)).map(move |c| (c as f64 + 0.5, r as f64 + 0.5))).collect();
    let errs: Vec<(f64, f64, f64)> = pix
        .par_iter()
        .filter_map(|&(c, r)| {
            let q = lens.sensor_point_local(c, r);
            let pi = interpolated_aim(&lens, &nodes, &cols, &rows, c, r)?;
            let ci = lens.object_ray(q, pi)?;
            let ce = lens.chief_ray_exact(c, r)?;
            let cn = lens.chief_ray_exact(c + 1.0, r)?;
            let e_mm = ((ci.e + ci.d * depth_mm) - (ce.e + ce.d * depth_mm)).length();
            let foot = ((cn.e + cn.d * depth_mm) - (ce.e + ce.d * depth_mm)).length();
            let miss = lens.stop_hit(q, pi)?.length();
            Some((e_mm, e_mm / foot, miss))
        })
        .collect();
    let n = errs.len().max(1) as f64;
    Ok(ChiefInterpolationError {
        pixels: errs.len(),
        max_mm: errs.iter().map(|e| e.0).fold(0.0, f64::max),
        rms_mm: (errs.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt(),
        max_px: errs.iter().map(|e| e.1).fold(0.0, f64::max),
        rms_px: (errs.iter().map(|e| e.1 * e.1).sum::<f64>() / n).sqrt(),
        max_stop_miss_mm: errs.iter().map(|e| e.2).fold(0.0, f64::max),
    })
}

/// The blur table against a dense exact spot (see [`blur_interpolation_error`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct BlurInterpolationError {
    pub points: usize,
    /// |table − dense reference| of the spot extent and the RMS radius (pixels).
    pub max_coc_px: f64,
    pub rms_coc_px: f64,
    pub max_rms_px: f64,
    pub rms_rms_px: f64,
    /// The largest relative difference of the extent where the reference exceeds 2 px.
    pub max_coc_rel: f64,
    /// The table's own spots (no interpolation) against the dense reference at the table's
    /// nodes: the ray-count error alone, extent (pixels).
    pub max_node_coc_px: f64,
}

/// The blur table of a frame whose depth range is `[lo_mm, hi_mm]` against a dense exact spot
/// (`dense` grid per side, 4 x `dense` rim azimuths, 24 bisections) at `check` x `check` image
/// positions x `check` depths between the table's nodes (offset lattices).
pub fn blur_interpolation_error(desc: &CameraDesc, lo_mm: f64, hi_mm: f64, check: usize, dense: usize) -> Result<BlurInterpolationError> {
    let lens = TracedLens::new(desc)?.ok_or_else(|| Error::invalid("camera.optics.model", "\"pupil\"", "needs model = \"traced\" with an aperture"))?;
    let table = BlurTable::build(&lens, lo_mm, hi_mm);
    let g = lens.grid;
    let pitch = g.pixel_pitch_mm;
    // Check positions off the table's nodes: fractions (k + 0.37) / check of each range.
    let frac = |k: usize| (k as f64 + 0.37) / check as f64;
    let pts: Vec<(f64, f64, f64)> = (0..check * check * check)
        .map(|k| {
            let (a, b, c) = (k % check, (k / check) % check, k / (check * check));
            let inv = 1.0 / lo_mm + (1.0 / hi_mm - 1.0 / lo_mm) * frac(c);
            (0.5 + (g.width_px as f64 - 1.0) * frac(a), 0.5 + (g.height_px as f64 - 1.0) * frac(b), 1.0 / inv)
        })
        .collect();
    let errs: Vec<(f64, f64, f64)> = pts
        .par_iter()
        .filter_map(|&(col, row, z)| {
            let c = lens.chief_ray_exact(col, row)?;
            let x = c.e + c.d * z;
            let s = lens.spot(x, c.e, dense, 4 * dense, 24)?;
            let (d, r) = table.lookup(col, row, lens.defocus(x));
            let rel = if s.diameter_mm > 2.0 * pitch { (d - s.diameter_mm).abs() / s.diameter_mm } else { 0.0 };
            Some(((d - s.diameter_mm).abs() / pitch, (r - s.rms_mm).abs() / pitch, rel))
        })
        .collect();
    // The nodes themselves (first row of nodes, at the check depths): the ray-count error only.
    let node_err: Vec<f64> = (0..table.cols.len() * check)
        .into_par_iter()
        .filter_map(|k| {
            let (i, l) = (k / check, k % check);
            let c = lens.chief_ray_exact(table.cols[i], table.rows[0])?;
            let x = c.e + c.d / (1.0 / lo_mm + (1.0 / hi_mm - 1.0 / lo_mm) * frac(l));
            let s = lens.spot(x, c.e, dense, 4 * dense, 24)?;
            let t = lens.spot(x, c.e, SPOT_GRID, SPOT_RIM, RIM_BISECTIONS)?;
            Some((t.diameter_mm - s.diameter_mm).abs() / pitch)
        })
        .collect();
    let n = errs.len().max(1) as f64;
    Ok(BlurInterpolationError {
        points: errs.len(),
        max_coc_px: errs.iter().map(|e| e.0).fold(0.0, f64::max),
        rms_coc_px: (errs.iter().map(|e| e.0 * e.0).sum::<f64>() / n).sqrt(),
        max_rms_px: errs.iter().map(|e| e.1).fold(0.0, f64::max),
        rms_rms_px: (errs.iter().map(|e| e.1 * e.1).sum::<f64>() / n).sqrt(),
        max_coc_rel: errs.iter().map(|e| e.2).fold(0.0, f64::max),
        max_node_coc_px: node_err.iter().copied().fold(0.0, f64::max),
    })
}

/// Least-squares homography (h₃₃ = 1) mapping `from` to `to` (normalised coordinates, module
/// docs); `None` for fewer than 4 points or a singular system.
pub fn fit_homography(from: &[DVec2], to: &[DVec2]) -> Option<DMat3> {
    if from.len() < 4 || from.len() != to.len() {
        return None;
    }
    // Similarity normalisation: centroid at 0, mean distance √2.
    let norm = |p: &[DVec2]| {
        let c = p.iter().copied().sum::<DVec2>() / p.len() as f64;
        let s = p.iter().map(|q| (*q - c).length()).sum::<f64>() / p.len() as f64;
        let k = if s > 0.0 { std::f64::consts::SQRT_2 / s } else { 1.0 };
        DMat3::from_cols(DVec3::new(k, 0.0, 0.0), DVec3::new(0.0, k, 0.0), DVec3::new(-k * c.x, -k * c.y, 1.0))
    };
    let (tf, tt) = (norm(from), norm(to));
    // Normal equations of the 2N x 8 system.
    let mut ata = [[0.0f64; 8]; 8];
    let mut atb = [0.0f64; 8];
    for (a, b) in from.iter().zip(to) {
        let p = tf * a.extend(1.0);
        let q = tt * b.extend(1.0);
        let (x, y, u, v) = (p.x, p.y, q.x, q.y);
        for (row, rhs) in [([x, y, 1.0, 0.0, 0.0, 0.0, -u * x, -u * y], u), ([0.0, 0.0, 0.0, x, y, 1.0, -v * x, -v * y], v)] {
            for i in 0..8 {
                atb[i] += row[i] * rhs;
                for j in 0..8 {
                    ata[i][j] += row[i] * row[j];
                }
            }
        }
    }
    let h = solve8(ata, atb)?;
    let hn = DMat3::from_cols(DVec3::new(h[0], h[3], h[6]), DVec3::new(h[1], h[4], h[7]), DVec3::new(h[2], h[5], 1.0));
    let m = tt.inverse() * hn * tf;
    let s = m.z_axis.z;
    (s.abs() > 1e-300 && m.is_finite()).then(|| m * (1.0 / s))
}

/// Gaussian elimination with partial pivoting.
fn solve8(mut a: [[f64; 8]; 8], mut b: [f64; 8]) -> Option<[f64; 8]> {
    for k in 0..8 {
        let p = (k..8).max_by(|&i, &j| a[i][k].abs().total_cmp(&a[j][k].abs()))?;
        if !(a[p][k].abs() > 1e-300) {
            return None;
        }
        a.swap(k, p);
        b.swap(k, p);
        let (pivot_row, pivot_b) = (a[k], b[k]);
        for (row, bi) in a.iter_mut().zip(b.iter_mut()).skip(k + 1) {
            let f = row[k] / pivot_row[k];
            for (x, p) in row.iter_mut().zip(pivot_row.iter()).skip(k) {
                *x -= f * p;
            }
            *bi -= f * pivot_b;
        }
    }
    let mut x = [0.0; 8];
    for k in (0..8).rev() {
        let s: f64 = (k + 1..8).map(|j| a[k][j] * x[j]).sum();
        x[k] = (b[k] - s) / a[k][k];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The traced inter-image homography frame → reference for the registration plane (module
/// docs), with its fit; `pupil` is the pupil model's map for the same frame (recorded beside
/// it). `None` when the frames are not traced. The fit is exact for all depths only if the pupil
/// model's is and the residual is below 1e-6 px.
pub fn traced_homography(frame: &CameraDesc, reference: &CameraDesc, plane: &PlanePose, pupil: &Homography) -> Result<Option<(Homography, TracedHomographyFit)>> {
    let (Some(fl), Some(rl)) = (TracedLens::new(frame)?, TracedLens::new(reference)?) else { return Ok(None) };
    let g = reference.grid;
    let (cols, rows) = (spread(g.width_px, HOMOGRAPHY_NODES.0), spread(g.height_px, HOMOGRAPHY_NODES.1));
    let n = plane.normal();
    let pairs: Vec<(DVec2, DVec2)> = rows
        .iter()
        .flat_map(|&r| cols.iter().map(move |&c| (c, r)))
        .collect::<Vec<_>>()
        .par_iter()
        .filter_map(|&(c, r)| {
            let (e, d) = rl.chief_ray_camera(c, r)?;
            let t = n.dot(plane.pivot() - e) / n.dot(d);
            if !(t > 0.0 && t.is_finite()) {
                return None;
            }
            let from = fl.image_point(e + d * t)?;
            Some((from, g.sensor_from_pixel(c, r)))
        })
        .collect();
    let (from, to): (Vec<DVec2>, Vec<DVec2>) = pairs.iter().copied().unzip();
    let h_mm = fit_homography(&from, &to).ok_or_else(|| Error::Singular(format!("traced homography fit: {} usable correspondences of the registration plane", from.len())))?;
    let h = Homography { h_mm, depth_independent: false };
    let pitch = g.pixel_pitch_mm;
    let res: Vec<f64> = from.iter().zip(&to).map(|(a, b)| h.apply(a.x, a.y).map_or(f64::INFINITY, |p| (DVec2::new(p.0, p.1) - *b).length() / pitch)).collect();
    let diff = from.iter().map(|a| match (h.apply(a.x, a.y), pupil.apply(a.x, a.y)) {
        (Some(p), Some(q)) => (DVec2::new(p.0, p.1) - DVec2::new(q.0, q.1)).length() / pitch,
        _ => f64::INFINITY,
    });
    let max_residual_px = res.iter().copied().fold(0.0, f64::max);
    let fit = TracedHomographyFit {
        points: from.len(),
        rms_residual_px: (res.iter().map(|r| r * r).sum::<f64>() / res.len().max(1) as f64).sqrt(),
        max_residual_px,
        max_difference_from_pupil_model_px: diff.fold(0.0, f64::max),
        pupil_model_to_reference_mm: pupil.rows(),
    };
    Ok(Some((Homography { h_mm, depth_independent: pupil.depth_independent && max_residual_px <= 1e-6 }, fit)))
}
