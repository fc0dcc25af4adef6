//! Exact per-pixel ground truth of a frame: depth along the chief ray and the geometric blur.
//!
//! For every pixel centre the chief ray (inverse of Eq. 12: from the entrance-pupil centre E
//! through the conjugate of the sensor point) is traced to its first hit X with the BVH; the
//! depth is |X − E| (mm). The blur of X on this frame's sensor is the section of the image-side
//! cone with apex at the conjugate point X' = K·X (the lens's collineation, optics::imaging) and
//! base the exit-pupil disk: the lines from [`RIM_POINTS`] points of the (lens-rotated) exit-pupil
//! rim through X' are intersected with the sensor plane, and the largest distance between two of
//! those points is the ellipse's major-axis diameter (exact for an even count when the section is
//! centrally symmetric, e.g. an untilted sensor; otherwise within (1 − cos(π/32)) ≈ 0.5 %).
//! Values are in pixels. Misses get depth [`crate::dataset::DEPTH_MISS`] (+∞, as the frames' Z)
//! and CoC [`crate::dataset::COC_MISS`] (−1); a
//! blur larger than the sensor diagonal (a cone nearly parallel to the sensor) is capped there.
//!
//! Frames with `[camera.optics] model = "traced"` get the real lens's ground truth instead
//! ([`crate::sweep::traced_truth`]): depth along the real chief ray and the traced spot
//! (`coc_traced_px`, `rms_traced_px`, in [`GroundTruth::traced`]).
//!
//! Speed without changing a bit (README "Speed", "Session 8, the ground truth"): what every
//! pixel of a frame shares is computed once (the chief ray's pupil centre and direction map, the
//! ray origin, the rim in SoA form with its n·(t − r) terms), leaving the same operations in the
//! same order per pixel; the row loop is compiled in portable, AVX2 and AVX-512F copies
//! ([`GroundTruthKernel`]); the pair search skips the offsets whose pairs provably cannot be
//! the farthest (`max_pair_distance_32_offsets`).

use crate::accel::{Accel, Ray};
use crate::integrator::first_visible_distance;
use crate::scene::Scene;
use crate::dataset::{COC_MISS, DEPTH_MISS};
use crate::error::Result;
use crate::optics::imaging::{chief_ray_for_sensor_point, collineation, direction_map, pupil_centres};
use crate::optics::{LensPose, SensorPose};
use crate::camera::desc::CameraDesc;
use glam::DVec3;
use rayon::prelude::*;

/// Exit-pupil rim points used for the blur ellipse.
pub const RIM_POINTS: usize = 32;

/// Ground-truth maps of one frame, row-major like the image.
#[derive(Clone, Debug, PartialEq)]
pub struct GroundTruth {
    pub width: u32,
    pub height: u32,
    /// Depth (mm) along the chief ray to the first hit, or the miss value.
    pub depth_mm: Vec<f32>,
    /// Blur-ellipse major-axis diameter (pixels), or the miss value; for a traced frame the
    /// traced spot's extent (`coc_traced_px`).
    pub coc_px: Vec<f32>,
    /// `model = "traced"`: the traced spot's RMS radius (pixels) and what the traced ground
    /// truth did; `None` for the pupil model.
    pub traced: Option<TracedGroundTruth>,
}

/// The layers only a traced frame's ground truth has.
#[derive(Clone, Debug, PartialEq)]
pub struct TracedGroundTruth {
    pub rms_px: Vec<f32>,
    pub info: super::traced_truth::TracedGroundTruthInfo,
}

/// The blur (major-axis diameter in mm on the sensor) of a point X (homogeneous conjugate
/// `xp`, in {C}) for the given exit-pupil rim points, capped at `cap_mm`.
pub fn blur_diameter_mm(xp: glam::DVec4, rim: &[DVec3], sensor: &SensorPose, cap_mm: f64) -> f64 {
    match rim_images_mm(xp, rim, sensor) {
        Some((xs, ys, m)) => max_pair_distance_mm(xs, ys, m).min(cap_mm),
        None => cap_mm,
    }
}

/// Sensor coordinates (mm; x and y apart, so the pair loop vectorises) of the images of the
/// first `m` ≤ [`RIM_POINTS`] rim points, seen from X: `None` when a line through X is parallel
/// to the sensor or lands at infinity (the blur is then the cap).
pub fn rim_images_mm(xp: glam::DVec4, rim: &[DVec3], sensor: &SensorPose) -> Option<([f64; RIM_POINTS], [f64; RIM_POINTS], usize)> {
    let n = sensor.normal();
    let t = sensor.pivot();
    let (mut xs, mut ys) = ([0.0f64; RIM_POINTS], [0.0f64; RIM_POINTS]);
    let m = rim.len().min(RIM_POINTS);
    for (i, r) in rim.iter().take(m).enumerate() {
        // The line r + s·δ through X' (δ valid for X' at infinity too).
        let delta = xp.truncate() - xp.w * *r;
        let den = n.dot(delta);
        if !(den.abs() > 1e-300) {
            return None;
        }
        let s = n.dot(t - *r) / den;
        let q = sensor.sensor_from_camera(*r + delta * s);
        if !q.is_finite() {
            return None;
        }
        xs[i] = q.x;
        ys[i] = q.y;
    }
    Some((xs, ys, m))
}

/// The largest distance between two of the first `m` points (finite coordinates).
///
/// Unused slots repeat point 0, so they add only distances already in the set. Every unordered
/// pair {i, i + o mod 32} is visited for the offsets o = 1..=16, as (i, i + o) over all 32 i at
/// once (the doubled arrays make that slice contiguous): fixed trip counts and one running
/// maximum per i, which the compiler vectorises (the plain i < j double loop took ≈ 10 k
/// instructions per pixel, most of the ground truth, README "Speed"). Every point is finite, so
/// no d is NaN, (a − b)² and (b − a)² are the same bits and a maximum does not depend on the
/// order it is taken in: the result is the double loop's, bit for bit (tests/sweep_stack.rs).
pub fn max_pair_distance_mm(mut xs: [f64; RIM_POINTS], mut ys: [f64; RIM_POINTS], m: usize) -> f64 {
    for k in m.max(1)..RIM_POINTS {
        xs[k] = xs[0];
        ys[k] = ys[0];
    }
    let (mut xs2, mut ys2) = ([0.0f64; 2 * RIM_POINTS], [0.0f64; 2 * RIM_POINTS]);
    xs2[..RIM_POINTS].copy_from_slice(&xs);
    xs2[RIM_POINTS..].copy_from_slice(&xs);
    ys2[..RIM_POINTS].copy_from_slice(&ys);
    ys2[RIM_POINTS..].copy_from_slice(&ys);
    let mut acc = [0.0f64; RIM_POINTS];
    for o in 1..=RIM_POINTS / 2 {
        let (xo, yo) = (&xs2[o..o + RIM_POINTS], &ys2[o..o + RIM_POINTS]);
        for i in 0..RIM_POINTS {
            let (dx, dy) = (xs[i] - xo[i], ys[i] - yo[i]);
            let d = dx * dx + dy * dy;
            acc[i] = if d > acc[i] { d } else { acc[i] };
        }
    }
    acc.iter().fold(0.0f64, |b, &a| if a > b { a } else { b }).sqrt()
}

/// The exit-pupil rim of a lens pose, in {C}.
pub fn exit_pupil_rim(desc: &CameraDesc, pose: &LensPose) -> Vec<DVec3> {
    let (_, eh) = pupil_centres(&desc.lens, pose);
    let a = 0.5 * desc.lens.exit_pupil_diameter_mm();
    let r = pose.rotation.0;
    (0..RIM_POINTS)
        .map(|k| {
            let phi = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
            eh + r * DVec3::new(a * phi.cos(), a * phi.sin(), 0.0)
        })
        .collect()
}

/// Compute the ground truth of a camera pose against a scene and its BVH. The depth is that of
/// the first surface the camera sees: alpha-masked texels are passed as the renderer's camera
/// rays pass them ([`crate::integrator::Integrator::first_visible_distance`], the through-focus probe's rule), so
/// the layer agrees with the frames' own `Z`. The row loop runs in the copy
/// [`GroundTruthKernel::detect`] picks; every copy gives the same bits.
pub fn ground_truth(desc: &CameraDesc, scene: &Scene, accel: &Accel) -> Result<GroundTruth> {
    ground_truth_with_kernel(desc, scene, accel, GroundTruthKernel::detect())
}

/// Set to `portable`, `avx2` or `avx512` in the environment, this picks the ground truth's row
/// loop copy (A/B timings; ignored when the CPU lacks it).
pub const KERNEL_ENV: &str = "TILTLENS_GROUND_TRUTH_KERNEL";

/// Which compiled copy of the pupil-model row loop runs. The copies differ only in the vector
/// instructions the compiler may use: Rust never fuses a multiply and an add nor reorders float
/// operations, so their layers are the same bits (tests/sweep_stack.rs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GroundTruthKernel {
    /// Baseline x86-64 (SSE2) or whatever the target is.
    Portable,
    /// AVX2 (4 f64 lanes).
    Avx2,
    /// AVX-512F (8 f64 lanes).
    Avx512,
}

impl GroundTruthKernel {
    /// AVX2 where the CPU has it, else portable; [`KERNEL_ENV`] names another (one the CPU
    /// runs), and [`crate::render::PORTABLE_ENV`] set forces the portable one (A/B timings).
    /// AVX-512F is not the default: it ran the row loop no faster than AVX2 and the BVH walk
    /// beside it 1.5x slower (perf samples, README "Speed", "Session 8, the ground truth").
    pub fn detect() -> Self {
        let named = std::env::var(KERNEL_ENV).ok().and_then(|v| Self::available().into_iter().find(|k| k.name() == v));
        if let Some(k) = named {
            return k;
        }
        #[cfg(target_arch = "x86_64")]
        {
            if std::env::var_os(crate::render::PORTABLE_ENV).is_none() && std::is_x86_feature_detected!("avx2") {
                return GroundTruthKernel::Avx2;
            }
        }
        GroundTruthKernel::Portable
    }

    /// The copy's name in [`KERNEL_ENV`].
    pub fn name(self) -> &'static str {
        match self {
            GroundTruthKernel::Portable => "portable",
            GroundTruthKernel::Avx2 => "avx2",
            GroundTruthKernel::Avx512 => "avx512",
        }
    }

    /// Every copy this CPU can run, portable first.
    pub fn available() -> Vec<Self> {
        let mut v = vec![GroundTruthKernel::Portable];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                v.push(GroundTruthKernel::Avx2);
            }
            if std::is_x86_feature_detected!("avx512f") {
                v.push(GroundTruthKernel::Avx512);
            }
        }
        v
    }

    /// Whether this CPU runs the copy.
    fn runs_here(self) -> bool {
        Self::available().contains(&self)
    }
}

/// [`ground_truth`] with a chosen row-loop copy (the test that all copies agree; A/B timings).
/// A copy this CPU lacks is an error, not undefined behaviour.
pub fn ground_truth_with_kernel(desc: &CameraDesc, scene: &Scene, accel: &Accel, kernel: GroundTruthKernel) -> Result<GroundTruth> {
    // (An integrator's own test, without building its light sampler.)
    let any_alpha = scene.materials.iter().any(|m| m.has_alpha());
    let visible = |r: &Ray| if any_alpha { first_visible_distance(scene, accel, r) } else { accel.intersect(r).map(|h| h.t) };
    if let Some(lens) = super::traced_truth::TracedLens::new(desc)? {
        let (depth_mm, coc_px, rms_px, info) = super::traced_truth::traced_layers(&lens, &visible);
        return Ok(GroundTruth { width: desc.grid.width_px, height: desc.grid.height_px, depth_mm, coc_px, traced: Some(TracedGroundTruth { rms_px, info }) });
    }
    if !kernel.runs_here() {
        return Err(crate::error::Error::invalid("ground-truth kernel", format!("{kernel:?}"), "this CPU lacks its instructions"));
    }
    let pose = LensPose { rotation: desc.lens_pose.rotation("camera.lens.rotation")? };
    let sensor = SensorPose::new(desc.sensor_distance_mm, desc.sensor_pose.rotation("camera.sensor.rotation")?)?;
    let grid = desc.grid;
    let (w, h) = (grid.width_px as usize, grid.height_px as usize);
    let world = desc.world_from_camera();
    let rim = exit_pupil_rim(desc, &pose);
    let (e, eh) = pupil_centres(&desc.lens, &pose);
    let frame = GtFrame {
        grid,
        sensor,
        eh,
        a_inv: direction_map(1.0 / desc.lens.pupil_magnification, &pose.rotation.0),
        lens_axis: pose.rotation.axis(),
        world,
        camera_from_world: world.inverse(),
        origin: world.transform_point3(e),
        k: collineation(&desc.lens, &pose),
        pinhole: desc.lens.is_pinhole(),
        rim: RimFrame::new(&rim, &sensor, grid.width_mm().hypot(grid.height_mm())),
        visible: &visible,
    };
    let mut depth = vec![DEPTH_MISS; w * h];
    let mut coc = vec![COC_MISS; w * h];
    depth.par_chunks_mut(w).zip(coc.par_chunks_mut(w)).enumerate().for_each(|(row, (drow, crow))| match kernel {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `runs_here` checked the CPU has AVX2.
        GroundTruthKernel::Avx2 => unsafe { gt_row_avx2(&frame, row, drow, crow) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `runs_here` checked the CPU has AVX-512F.
        GroundTruthKernel::Avx512 => unsafe { gt_row_avx512(&frame, row, drow, crow) },
        _ => gt_row(&frame, row, drow, crow),
    });
    Ok(GroundTruth { width: grid.width_px, height: grid.height_px, depth_mm: depth, coc_px: coc, traced: None })
}

/// What every pixel of a pupil-model frame shares: hoisted out of the row loop (the chief ray's
/// pupil centre and direction map, the ray origin, the rim's per-frame terms), with the same
/// operations left per pixel in the same order, so the same bits as computing them per pixel.
struct GtFrame<'a, V> {
    grid: crate::sensor_grid::SensorGrid,
    sensor: SensorPose,
    /// Exit-pupil centre Ê (mm, {C}).
    eh: DVec3,
    /// `R M_p⁻¹ Rᵀ` (optics::imaging::chief_ray_for_sensor_point's map).
    a_inv: glam::DMat3,
    lens_axis: DVec3,
    world: glam::DMat4,
    camera_from_world: glam::DMat4,
    /// The entrance-pupil centre in the world: every chief ray's origin.
    origin: DVec3,
    k: glam::DMat4,
    pinhole: bool,
    rim: RimFrame,
    visible: &'a V,
}

/// The exit-pupil rim of a frame in SoA form with each rim line's pixel-independent terms
/// ([`rim_images_mm`]'s operations split at the pixel).
struct RimFrame {
    rx: [f64; RIM_POINTS],
    ry: [f64; RIM_POINTS],
    rz: [f64; RIM_POINTS],
    /// n·(t − r) per rim point.
    num: [f64; RIM_POINTS],
    n: DVec3,
    /// Rᵢᵀ (sensor_from_camera's matrix).
    ri_t: glam::DMat3,
    /// The sensor pivot's z (its x and y are 0: p − t is exact in x and y).
    pivot_z: f64,
    cap_mm: f64,
}

impl RimFrame {
    /// `rim` has [`RIM_POINTS`] points ([`exit_pupil_rim`]).
    fn new(rim: &[DVec3], sensor: &SensorPose, cap_mm: f64) -> Self {
        let (n, t) = (sensor.normal(), sensor.pivot());
        debug_assert!(rim.len() == RIM_POINTS && t.x == 0.0 && t.y == 0.0);
        let mut f = RimFrame {
            rx: [0.0; RIM_POINTS],
            ry: [0.0; RIM_POINTS],
            rz: [0.0; RIM_POINTS],
            num: [0.0; RIM_POINTS],
            n,
            ri_t: sensor.rotation.0.transpose(),
            pivot_z: t.z,
            cap_mm,
        };
        for (i, r) in rim.iter().take(RIM_POINTS).enumerate() {
            (f.rx[i], f.ry[i], f.rz[i]) = (r.x, r.y, r.z);
            f.num[i] = n.dot(t - *r);
        }
        f
    }

    /// [`blur_diameter_mm`] of the conjugate `xp`, bit for bit: the same rim projection (glam's
    /// dot, matrix-vector and vector operations written out in their order; a failed line makes
    /// the blur the cap whichever point fails first), then the pair maximum.
    #[inline(always)]
    fn blur_mm(&self, xp: glam::DVec4) -> f64 {
        let (mut xs, mut ys) = ([0.0f64; RIM_POINTS], [0.0f64; RIM_POINTS]);
        let (n, m) = (self.n, &self.ri_t);
        let mut ok = true;
        for i in 0..RIM_POINTS {
            let (rx, ry, rz) = (self.rx[i], self.ry[i], self.rz[i]);
            let (dx, dy, dz) = (xp.x - xp.w * rx, xp.y - xp.w * ry, xp.z - xp.w * rz);
            let den = n.x * dx + n.y * dy + n.z * dz;
            let s = self.num[i] / den;
            let (px, py, pz) = (rx + dx * s, ry + dy * s, rz + dz * s - self.pivot_z);
            let qx = m.x_axis.x * px + m.y_axis.x * py + m.z_axis.x * pz;
            let qy = m.x_axis.y * px + m.y_axis.y * py + m.z_axis.y * pz;
            let qz = m.x_axis.z * px + m.y_axis.z * py + m.z_axis.z * pz;
            // `&`, not `&&`: one mask over the lanes instead of a branch per point.
            ok &= (den.abs() > 1e-300) & qx.is_finite() & qy.is_finite() & qz.is_finite();
            xs[i] = qx;
            ys[i] = qy;
        }
        if !ok {
            return self.cap_mm;
        }
        max_pair_distance_32(&xs, &ys).min(self.cap_mm)
    }
}

/// [`max_pair_distance_mm`] of 32 finite points: the same maximum (see
/// [`max_pair_distance_32_offsets`]).
#[inline(always)]
fn max_pair_distance_32(xs: &[f64; RIM_POINTS], ys: &[f64; RIM_POINTS]) -> f64 {
    max_pair_distance_32_offsets(xs, ys).0
}

/// The largest of 32 values, as a tree (the compiler vectorises it; a running maximum it does
/// not, as it may not reorder a select). No value is NaN, so any order gives the same bits.
#[inline(always)]
fn max_of_32(v: &[f64; RIM_POINTS]) -> f64 {
    let mut a = *v;
    for n in [16, 8, 4, 2, 1] {
        for i in 0..n {
            a[i] = if a[i + n] > a[i] { a[i + n] } else { a[i] };
        }
    }
    a[0]
}

/// The largest distance between two of 32 finite points, and the first cyclic offset (2..=16)
/// whose pairs were measured. The pairs {i, i + o mod 32} of offsets o = 1 and 16 are always
/// measured (the maximum L of their squared distances is a lower bound of the result); an offset
/// 2 ≤ o < 16 is skipped when every path i → i+1 → … → i+o along the polygon's edges (lengths
/// e = √d₁ of the computed squared edges, summed as floats) is at most √L·(1 − 10⁻⁶). Why
/// that keeps the maximum, bit for bit: the true distance of the pair is at most the path's true
/// length (triangle inequality), which exceeds the float sum by a relative 19 ulp at most (each
/// edge ≤ 3 roundings, the sum ≤ 16; for L ≥ 10⁻²⁰⁰ an underflowing square adds an absolute
/// ≤ 10⁻¹⁶⁰, nothing at this scale), and the pair's computed squared distance exceeds the true
/// square by 4 roundings at most: so it is below L(1 − 10⁻⁶)² (1 + 50 ulp) < L, and the
/// maximum over the measured pairs is the maximum over all of them. The paths grow with o (sums
/// of non-negative terms), so the skipped offsets are 2..first. A circle of 32 points skips
/// o ≤ 10 (path o·2 sin(π/32) < 2 radii): 7 of the 16 offsets are measured.
#[inline(always)]
fn max_pair_distance_32_offsets(xs: &[f64; RIM_POINTS], ys: &[f64; RIM_POINTS]) -> (f64, usize) {
    const N: usize = RIM_POINTS;
    const H: usize = RIM_POINTS / 2;
    let (mut xs2, mut ys2) = ([0.0f64; 2 * N], [0.0f64; 2 * N]);
    xs2[..N].copy_from_slice(xs);
    xs2[N..].copy_from_slice(xs);
    ys2[..N].copy_from_slice(ys);
    ys2[N..].copy_from_slice(ys);
    // Offset 1 (the edges; every d ≥ 0, so the running maximum from 0 starts at d).
    let mut acc = [0.0f64; N];
    let mut e2 = [0.0f64; 2 * N];
    for i in 0..N {
        let (dx, dy) = (xs[i] - xs2[i + 1], ys[i] - ys2[i + 1]);
        let d = dx * dx + dy * dy;
        acc[i] = d;
        e2[i] = d.sqrt();
    }
    let (lo, hi) = e2.split_at_mut(N);
    hi.copy_from_slice(lo);
    // Offset 16: each of its pairs once.
    for i in 0..H {
        let (dx, dy) = (xs[i] - xs[i + H], ys[i] - ys[i + H]);
        let d = dx * dx + dy * dy;
        acc[i] = if d > acc[i] { d } else { acc[i] };
    }
    let lower = max_of_32(&acc);
    let mut first = 2;
    if lower.is_finite() && lower >= 1e-200 {
        first = first_long_offset(&e2, lower.sqrt() * (1.0 - 1e-6));
    }
    for o in first..H {
        let (xo, yo) = (&xs2[o..o + N], &ys2[o..o + N]);
        for i in 0..N {
            let (dx, dy) = (xs[i] - xo[i], ys[i] - yo[i]);
            let d = dx * dx + dy * dy;
            acc[i] = if d > acc[i] { d } else { acc[i] };
        }
    }
    (max_of_32(&acc).sqrt(), first)
}

/// Extends the paths of offset o − 1 to offset o. (A function, not a closure: an out-of-line
/// closure is not compiled with the AVX copies' features.)
#[inline(always)]
fn add_edge(arc: &mut [f64; RIM_POINTS], e2: &[f64; 2 * RIM_POINTS], o: usize) {
    let es: &[f64; RIM_POINTS] = e2[o - 1..o - 1 + RIM_POINTS].try_into().expect("o ≤ 32");
    for i in 0..RIM_POINTS {
        arc[i] += es[i];
    }
}

/// The first offset o in 2..=16 (16: none) with a path i → … → i+o (edge lengths `e2`, the 32
/// edges twice over) longer than `bound`. The paths of offsets 2..=10 are summed without a look
/// (a circle's are all short: [`max_pair_distance_32_offsets`]), then looked at per offset; a
/// shape with a long one among them is walked again from offset 2.
#[inline(always)]
fn first_long_offset(e2: &[f64; 2 * RIM_POINTS], bound: f64) -> usize {
    const N: usize = RIM_POINTS;
    const LOOK: usize = 10;
    let mut arc = [0.0f64; N];
    arc.copy_from_slice(&e2[..N]);
    for o in 2..=LOOK {
        add_edge(&mut arc, e2, o);
    }
    if max_of_32(&arc) <= bound {
        for o in LOOK + 1..N / 2 {
            add_edge(&mut arc, e2, o);
            if !(max_of_32(&arc) <= bound) {
                return o;
            }
        }
        return N / 2;
    }
    arc.copy_from_slice(&e2[..N]);
    for o in 2..LOOK {
        add_edge(&mut arc, e2, o);
        if !(max_of_32(&arc) <= bound) {
            return o;
        }
    }
    LOOK
}

/// One row of a pupil-model ground truth (see [`ground_truth`]); always inlined, so each
/// `gt_row_*` copy compiles it with its own instructions.
#[inline(always)]
fn gt_row<V: Fn(&Ray) -> Option<f32>>(f: &GtFrame<V>, row: usize, drow: &mut [f32], crow: &mut [f32]) {
    let origin = f.origin.as_vec3();
    let crow = &mut crow[..drow.len()];
    for col in 0..drow.len() {
        let s = f.grid.sensor_from_pixel(col as f64 + 0.5, row as f64 + 0.5);
        // optics::imaging::chief_ray_for_sensor_point with its frame constants hoisted.
        let lh = f.sensor.camera_from_sensor(s.x, s.y) - f.eh;
        if lh.length_squared() == 0.0 {
            continue;
        }
        let mut d = -(f.a_inv * lh);
        if d.dot(f.lens_axis) > 0.0 {
            d = -d;
        }
        let d = d.normalize();
        let dir = f.world.transform_vector3(d).normalize();
        let Some(t) = (f.visible)(&Ray::new(origin, dir.as_vec3())) else { continue };
        let t = t as f64;
        drow[col] = t as f32;
        if f.pinhole {
            crow[col] = 0.0;
            continue;
        }
        let x = f.camera_from_world.transform_point3(f.origin + dir * t);
        let xp = f.k * x.extend(1.0);
        crow[col] = (f.rim.blur_mm(xp) / f.grid.pixel_pitch_mm) as f32;
    }
}

/// [`gt_row`] compiled for AVX2.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn gt_row_avx2<V: Fn(&Ray) -> Option<f32>>(f: &GtFrame<V>, row: usize, drow: &mut [f32], crow: &mut [f32]) {
    gt_row(f, row, drow, crow)
}

/// [`gt_row`] compiled for AVX-512F.
///
/// # Safety
/// The CPU must support AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gt_row_avx512<V: Fn(&Ray) -> Option<f32>>(f: &GtFrame<V>, row: usize, drow: &mut [f32], crow: &mut [f32]) {
    gt_row(f, row, drow, crow)
}

// ---------------------------------------------------------------------------------------------
// The real blur when `[camera.optics]` adds to the geometric camera.

/// Depths of a frame's PSF blur table ([`psf_blur_table`]).
pub const BLUR_TABLE_DEPTHS: usize = 32;
/// Camera samples per depth: the EE radii are quantiles of this many landing points (a 4-D
/// Kronecker low-discrepancy set, so the table is the same on every run and machine).
pub const BLUR_TABLE_SAMPLES: usize = 1 << 16;

/// [`BLUR_TABLE_DEPTHS`] depths evenly spaced from the smallest to the largest finite depth of a
/// ground truth's depth layer; `None` when the chief rays hit nothing.
pub fn blur_table_depths_mm(gt: &GroundTruth) -> Option<Vec<f64>> {
    let (lo, hi) = gt.depth_mm.iter().filter(|z| z.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &z| (lo.min(z as f64), hi.max(z as f64)));
    (lo <= hi).then(|| (0..BLUR_TABLE_DEPTHS).map(|i| lo + (hi - lo) * i as f64 / (BLUR_TABLE_DEPTHS - 1) as f64).collect())
}

/// Point i of the 4-D Kronecker (R4) sequence: frac(½ + i·φ₄⁻ᵏ), φ₄ the root of x⁵ = x + 1
/// (Roberts 2018): deterministic and evenly spread in all four dimensions.
fn kronecker4(i: usize) -> [f64; 4] {
    const PHI: f64 = 1.167_303_978_261_418_7;
    let mut out = [0.0; 4];
    let mut a = 1.0;
    for v in out.iter_mut() {
        a /= PHI;
        *v = (0.5 + a * i as f64).fract();
    }
    out
}

/// The image of a point at each of `depths_mm` along the image centre's chief ray, as the
/// camera with `desc.optics` forms it (crate::psf): the geometric ray of each exit-pupil point
/// (the aperture shape's, sampled as the camera samples it) through the point's conjugate
/// X' = K·X meets the sensor at g; the camera's shift s (the transverse ray aberration of
/// the wavefront, plus the diffraction PSF offset sampled from the same PSF, both in the lens's
/// transverse plane with the camera's û and field at the sensor pivot) moves it to g + s (the
/// camera re-aims the ray for x̂ at x̂ − s). With through-focus tables (diffraction, rotationally
/// symmetric pupil, |W020| within the tables) the point's image is instead the exact PSF of its
/// defocus about its chief image g₀, plus the geometric shift: g₀ + ε + Δ. The 50 % and 80 % encircled-energy radii about the
/// landing points' centroid, in pixels, per PSF wavelength; equal weight per pupil area (the
/// radiance camera's; the irradiance weight varies < 1e-3 over the pupil at the image centre).
/// `None` when the optics add nothing (off, or `model = "traced"`, whose blur is the
/// prescription's) or the lens is a pinhole.
pub fn psf_blur_table(desc: &CameraDesc, depths_mm: &[f64]) -> Result<Option<crate::dataset::PsfBlurTable>> {
    use crate::psf::{CameraModel, WaveOptics};
    if desc.optics.is_off() || desc.optics.model == CameraModel::Traced || desc.lens.is_pinhole() {
        return Ok(None);
    }
    let w = WaveOptics::shared(&desc.optics)?;
    let pose = LensPose { rotation: desc.lens_pose.rotation("camera.lens.rotation")? };
    let sensor = SensorPose::new(desc.sensor_distance_mm, desc.sensor_pose.rotation("camera.sensor.rotation")?)?;
    let grid = desc.grid;
    let (e, d) = chief_ray_for_sensor_point(&desc.lens, &pose, &sensor, 0.0, 0.0)?;
    let d = d.normalize();
    let k = collineation(&desc.lens, &pose);
    let (_, eh) = pupil_centres(&desc.lens, &pose);
    let a = 0.5 * desc.lens.exit_pupil_diameter_mm();
    let r = pose.rotation.0;
    let (lens_x, lens_y, axis) = (r.x_axis, r.y_axis, r.z_axis);
    let t = sensor.pivot();
    let n = sensor.normal();
    // û and the Seidel field at the image centre, as the camera computes them per ray.
    let rel = t - eh;
    let uh = rel.dot(axis);
    let inv_h_max = 2.0 / grid.width_mm().hypot(grid.height_mm());
    let field = (rel.dot(lens_x) * inv_h_max, rel.dot(lens_y) * inv_h_max);
    let cap_mm = grid.width_mm().hypot(grid.height_mm());
    let rim = exit_pupil_rim(desc, &pose);
    // Per sample: the exit-pupil point and its geometric shift (independent of depth).
    let samples: Vec<([f64; 4], DVec3, (f64, f64))> = (0..BLUR_TABLE_SAMPLES)
        .map(|i| {
            let u = kronecker4(i);
            let (dx, dy) = if w.aperture.is_disk() { crate::sampling::concentric_disk(u[0], u[1]) } else { w.aperture.sample(u[0], u[1]) };
            let ehat = eh + r * DVec3::new(a * dx, a * dy, 0.0);
            let eps = if w.any_geometric {
                crate::optics::wavefront::transverse_ray_aberration_mm(w.geometric_gradient(dx, dy, field), w.reference_wavelength_mm, uh, a)
            } else {
                (0.0, 0.0)
            };
            (u, ehat, eps)
        })
        .collect();
    // One column per PSF (or the reference wavelength without diffraction), with its
    // through-focus tables where the pupil is rotationally symmetric.
    let channels: Vec<(f64, Option<&crate::psf::Psf>, Option<&crate::psf::ThroughFocus>)> = if w.diffraction() {
        w.wavelengths_mm.iter().zip(&w.psfs).enumerate().map(|(c, (&l, p))| (l, Some(p), w.through_focus.get(c))).collect()
    } else {
        vec![(w.reference_wavelength_mm, None, None)]
    };
    let mut out_channels = Vec::new();
    for (lambda_mm, psf, tf) in channels {
        let kpsf = lambda_mm * uh / (2.0 * a);
        let shifts: Vec<DVec3> = samples
            .iter()
            .map(|(u, _, eps)| {
                let mut s = *eps;
                if let Some(p) = psf {
                    let dl = p.sample(u[2], u[3]);
                    s.0 += dl.0 * kpsf;
                    s.1 += dl.1 * kpsf;
                }
                lens_x * s.0 + lens_y * s.1
            })
            .collect();
        let radii: Vec<(f64, f64)> = depths_mm
            .par_iter()
            .map(|&z| {
                let xp = k * (e + d * z).extend(1.0);
                let mut pts: Vec<(f64, f64)> = Vec::with_capacity(samples.len());
                // Through focus (as the camera): the point's image is the exact PSF of its
                // defocus W020 = (a²/2λ)(1/û_q − 1/û_s) about its chief image, plus the
                // geometric field-dependent shift; every pupil sample lands there.
                let q = xp.truncate() / xp.w;
                let uq = (q - eh).dot(axis);
                let w020 = 0.5 * a * a * (1.0 / uq - 1.0 / uh) / lambda_mm;
                if let Some(tf) = tf.filter(|tf| xp.w != 0.0 && uq > 0.0 && tf.covers(w020)) {
                    let delta = q - eh;
                    let chief = eh + delta * (n.dot(t - eh) / n.dot(delta));
                    for (u, _, eps) in &samples {
                        let dl = tf.sample(w020, u[2], u[3]);
                        let s = lens_x * (eps.0 + dl.0 * kpsf) + lens_y * (eps.1 + dl.1 * kpsf);
                        let p = sensor.sensor_from_camera(chief + s);
                        if p.x.is_finite() && p.y.is_finite() {
                            pts.push((p.x, p.y));
                        }
                    }
                }
                let through_focus = !pts.is_empty();
                for ((_, ehat, _), s) in samples.iter().zip(&shifts).filter(|_| !through_focus) {
                    let delta = xp.truncate() - xp.w * *ehat;
                    let den = n.dot(delta);
                    let q = sensor.sensor_from_camera(*ehat + delta * (n.dot(t - *ehat) / den) + *s);
                    if q.x.is_finite() && q.y.is_finite() {
                        pts.push((q.x, q.y));
                    }
                }
                if pts.len() < samples.len() / 2 {
                    return (cap_mm, cap_mm);
                }
                let m = pts.len() as f64;
                let c = pts.iter().fold((0.0, 0.0), |c, p| (c.0 + p.0 / m, c.1 + p.1 / m));
                let mut rr: Vec<f64> = pts.iter().map(|p| (p.0 - c.0).hypot(p.1 - c.1)).collect();
                rr.sort_by(f64::total_cmp);
                // Smallest radius holding at least the fraction q of the landing points.
                let at = |q: f64| rr[((q * m).ceil() as usize).clamp(1, rr.len()) - 1].min(cap_mm);
                (at(0.5), at(0.8))
            })
            .collect();
        let px = grid.pixel_pitch_mm;
        out_channels.push(crate::dataset::PsfBlurChannel {
            wavelength_nm: lambda_mm * 1e6,
            ee50_radius_px: radii.iter().map(|r| r.0 / px).collect(),
            ee80_radius_px: radii.iter().map(|r| r.1 / px).collect(),
        });
    }
    let geometric_coc_px = depths_mm.iter().map(|&z| blur_diameter_mm(k * (e + d * z).extend(1.0), &rim, &sensor, cap_mm) / grid.pixel_pitch_mm).collect();
    Ok(Some(crate::dataset::PsfBlurTable {
        description: PSF_BLUR_DESCRIPTION.into(),
        depth_mm: depths_mm.to_vec(),
        geometric_coc_px,
        samples: BLUR_TABLE_SAMPLES,
        channels: out_channels,
    }))
}

/// The manifest's words for [`psf_blur_table`].
pub const PSF_BLUR_DESCRIPTION: &str = "the blur [camera.optics] gives a point at the image centre (the sensor pivot), at each depth_mm (distance from the entrance-pupil centre along the image centre's chief ray, as the ground truth's Z; 32 depths spanning this frame's ground-truth depth range): ee50_radius_px / ee80_radius_px = radii (pixels) of the circles about the point image's centroid holding 50 % / 80 % of its energy, per PSF wavelength, from the camera's own model (crate::psf: aperture shape, wavefront aberrations, diffraction: the exact through-focus PSF of the point's defocus for a disk aperture with m = 0 Zernike terms within 24 waves of defocus (crate::psf::TF_MAX_W020), else the best-focus PSF convolved with the geometric defocus); geometric_coc_px = the geometric blur-ellipse major-axis diameter (the coc_px layer's quantity, circular pupil) at the same depths";

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64: deterministic cases without a test crate.
    struct Rng(u64);
    impl Rng {
        fn f64(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, a: f64, b: f64) -> f64 {
            a + (b - a) * self.f64()
        }
    }

    /// The plain double loop over i < j.
    fn all_pairs(xs: &[f64; RIM_POINTS], ys: &[f64; RIM_POINTS]) -> f64 {
        let mut best = 0.0f64;
        for i in 0..RIM_POINTS {
            for j in i + 1..RIM_POINTS {
                best = best.max((xs[i] - xs[j]).powi(2) + (ys[i] - ys[j]).powi(2));
            }
        }
        best.sqrt()
    }

    /// 70 000 point sets: rim-like ellipses under a projective map (as the sensor sees them),
    /// random clouds, collinear runs, two tight clusters (paths within 10⁻³ of the farthest
    /// pair's distance: a bound 2 % too lax gives wrong maxima here),
    /// circles from 1e-170 to 1e160 (underflowing and overflowing squares), coincident points.
    /// Every maximum is the double loop's bits, and circles do skip offsets 2..=10.
    #[test]
    fn pair_maximum_with_skipped_offsets_equals_all_pairs_bit_for_bit() {
        let mut rng = Rng(0x6a7e_0013);
        let (mut skipped, mut circles) = (0usize, 0usize);
        for case in 0..70_000 {
            let (mut xs, mut ys) = ([0.0f64; RIM_POINTS], [0.0f64; RIM_POINTS]);
            let kind = case % 7;
            let (a, b, rot) = (rng.range(0.01, 5.0), rng.range(0.01, 5.0), rng.range(0.0, 7.0));
            let (cx, cy) = (rng.range(-20.0, 20.0), rng.range(-20.0, 20.0));
            let (g, h) = (rng.range(-0.3, 0.3), rng.range(-0.3, 0.3));
            let scale = 10f64.powf(rng.range(-170.0, 160.0));
            for k in 0..RIM_POINTS {
                let phi = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
                let (x, y) = match kind {
                    0 => (cx + a * phi.cos(), cy + a * phi.sin()),
                    1 => {
                        let (u, v) = (a * phi.cos(), b * phi.sin());
                        let (u, v) = (u * rot.cos() - v * rot.sin(), u * rot.sin() + v * rot.cos());
                        let w = 1.0 + (g * u + h * v) / (a + b);
                        (cx + u / w, cy + v / w)
                    }
                    2 => (rng.range(-a, a), rng.range(-b, b)),
                    3 => {
                        // Out along a line and back, steps random: paths equal distances.
                        let t = if k <= RIM_POINTS / 2 { k as f64 } else { (RIM_POINTS - k) as f64 + 0.5 };
                        let t = t + rng.range(-1e-9, 1e-9) * (k % 3) as f64;
                        (cx + t * rot.cos(), cy + t * rot.sin())
                    }
                    4 => (scale * phi.cos(), scale * phi.sin()),
                    5 => {
                        // Two tight clusters (points 0..16 and 16..32) a apart: every path
                        // between them is within a relative 32·spread of the farthest pair,
                        // which sits at a random offset.
                        let spread = a * 10f64.powf(rng.range(-9.0, -3.0));
                        let far = if k < RIM_POINTS / 2 { 0.0 } else { a };
                        (cx + far + rng.range(0.0, spread), cy + rng.range(0.0, spread))
                    }
                    _ => {
                        let c = if k % 7 == 0 { 1.0 } else { 0.0 };
                        (cx + c * a * 1e-12, cy)
                    }
                };
                (xs[k], ys[k]) = (x, y);
            }
            let (got, first) = max_pair_distance_32_offsets(&xs, &ys);
            assert_eq!(got.to_bits(), all_pairs(&xs, &ys).to_bits(), "case {case} kind {kind}: {xs:?} {ys:?}");
            skipped += (first > 2) as usize;
            if kind == 0 {
                circles += 1;
                assert_eq!(first, 11, "circle case {case}");
            }
        }
        assert!(skipped > circles, "offsets skipped in {skipped} sets");
    }

    /// The per-frame rim terms and the blur of [`RimFrame`] equal [`blur_diameter_mm`] bit for bit,
    /// caps and failed lines (w = 0, points on the sensor plane) included.
    #[test]
    fn rim_frame_blur_equals_blur_diameter_mm() {
        let mut rng = Rng(0x0b1u64);
        for case in 0..20_000 {
            let rot = crate::optics::Rotation::from_tilts_deg(rng.range(-30.0, 30.0), rng.range(-30.0, 30.0)).unwrap();
            let sensor = SensorPose::new(rng.range(20.0, 60.0), rot).unwrap();
            let tilt = crate::optics::Rotation::from_tilts_deg(rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)).unwrap().0;
            let (centre, radius) = (DVec3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-8.0, 8.0)), rng.range(0.5, 12.0));
            let rim: Vec<DVec3> = (0..RIM_POINTS)
                .map(|k| {
                    let phi = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
                    centre + tilt * DVec3::new(radius * phi.cos(), radius * phi.sin(), 0.0)
                })
                .collect();
            let w = if case % 17 == 0 { 0.0 } else { 1.0 };
            let mut xp = glam::DVec4::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(5.0, 90.0), w);
            if case % 23 == 0 {
                // On the sensor plane: every line lands at X' itself (blur 0 up to rounding).
                xp = sensor.camera_from_sensor(rng.range(-3.0, 3.0), rng.range(-3.0, 3.0)).extend(1.0);
            }
            let cap_mm = if case % 5 == 0 { rng.range(0.01, 1.0) } else { 1e6 };
            let want = blur_diameter_mm(xp, &rim, &sensor, cap_mm);
            let got = RimFrame::new(&rim, &sensor, cap_mm).blur_mm(xp);
            assert_eq!(got.to_bits(), want.to_bits(), "case {case}");
        }
    }
}
