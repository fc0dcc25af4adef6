//! The render driver: camera samples → integrator → film, in parallel, deterministically.
//!
//! For every pixel (col, row) (pixel index = row · width + col) and sample index s, a
//! [`PixelSampler`] seeded by (kind, pixel index, s, seed) draws dimensions 0–1 for the position
//! inside the pixel (box filter) and 2–3 for the pupil (with diffraction also 4–5 for the PSF
//! offset, which takes 2–3 through focus, the pupil then 4–5); the camera turns them into a ray,
//! and the caller's integrator `li` (which draws the dimensions after) returns a [`PathSample`]. The film adds
//! `ray.weight × rgb`. A vignetted sample (no ray) adds 0 and still counts, so the estimate stays
//! unbiased for the pixel's full area and pupil.
//!
//! **Determinism.** Work is split by image row over a dedicated rayon pool. Each pixel belongs to
//! exactly one row task and accumulates its samples in sample-index order, and every sample's
//! random numbers depend only on (pixel, s, seed); the only cross-row reductions are integer
//! counts and the error estimate, which runs sequentially in pixel order. The image is therefore
//! bit-identical for any thread count.
//!
//! **Batches.** A pixel's samples go in batches of four ([`SampleLi`]): the batch's camera
//! rays first (sampler dimensions 0–3 lane-wise, `PixelSampler::next_4d`; the four geometric
//! camera rays in f64 lanes, `PupilCamera::generate_rays_4`), then their closest hits, then each
//! path in sample-index order with the sampler returned to the state its camera ray left
//! (`PixelSampler::resume`). Every value is the one-by-one order's (the same operations per
//! sample); only independent work of four samples now sits side by side in the pipeline, or in
//! the lanes of one instruction.
//!
//! **Instruction sets.** Each row runs in one of two compilations of the same loop, chosen once
//! per render: an AVX2 + FMA + BMI2 copy where the CPU has them (`render_row_avx2`), else the
//! portable x86-64 baseline one; both compute the same values in the same order, so the image
//! does not depend on the CPU either ([`PORTABLE_ENV`] forces the portable one).
//!
//! **Passes.** With a time budget or a target relative error, rendering proceeds in passes whose
//! cumulative sample counts double: 8, 16, 32, … up to `spp` (the cap, always the last pass).
//! After each pass the driver stops when the estimated relative error ([`Film::relative_error`])
//! is ≤ the target, when the time budget is spent, or when the next pass is predicted (from the
//! time per sample so far) to overrun it. Because passes only continue each pixel's sample
//! sequence, a render stopped after cumulative n samples is bit-identical to a fixed-spp render
//! with spp = n; and since the cumulative counts are powers of two (×8), Sobol' stratification
//! holds at every stop. Without budget or target, a single pass of `spp` is rendered.

use crate::camera::{CameraRay, PupilCamera};
use crate::error::{Error, Result};
use crate::film::{Film, PathSample};
use crate::sampler::PixelSampler;
use crate::settings::DriverConfig;
use rayon::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Cumulative samples per pixel after the first pass of an adaptive render.
pub(crate) const FIRST_PASS_SPP: u32 = 8;

/// Why rendering stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// All `spp` samples were taken.
    SppReached,
    /// The time budget was spent (or the next pass would have overrun it).
    TimeBudget,
    /// The estimated relative error reached the target.
    TargetError,
}

/// What a render produced.
#[derive(Clone, Debug)]
pub struct RenderResult {
    pub film: Film,
    /// Samples per pixel actually taken (every pixel gets the same number).
    pub spp_taken: u32,
    /// Passes rendered, and the cumulative spp after each.
    pub passes: u32,
    pub pass_spp: Vec<u32>,
    pub elapsed_s: f64,
    /// [`Film::relative_error`] of the final film.
    pub estimated_relative_error: f64,
    pub stop_reason: StopReason,
    /// Samples whose camera ray was vignetted (counted as 0).
    pub vignetted_samples: u64,
    /// Samples whose value was not finite (counted as 0).
    pub invalid_samples: u64,
    /// Threads in the pool.
    pub threads: usize,
}

/// Cumulative spp at the end of each pass: `[spp]` for a fixed render; 8, 16, 32, … capped by
/// (and ending with) `spp` for an adaptive one.
pub fn pass_schedule(spp: u32, adaptive: bool) -> Vec<u32> {
    if !adaptive || spp <= FIRST_PASS_SPP {
        return vec![spp];
    }
    let mut out = Vec::new();
    let mut s = FIRST_PASS_SPP;
    while s < spp {
        out.push(s);
        s = s.saturating_mul(2);
    }
    out.push(spp);
    out
}

fn progress_bar(show: bool, len: u64) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::with_draw_target(Some(len), indicatif::ProgressDrawTarget::stderr());
    if let Ok(style) = indicatif::ProgressStyle::with_template(
        "{elapsed_precise} [{wide_bar}] {percent:>3}% {msg} (eta {eta})",
    ) {
        bar.set_style(style);
    }
    bar
}

/// Render `camera`'s image with the integrator `li` (see the module docs), with a progress bar
/// on stderr when `progress`. A scene-free render: where the camera asks for the scene's depth
/// (through-focus diffraction, [`PupilCamera::probes_depth`]) every chief ray misses; renders of
/// a scene use [`render_probed`].
pub fn render<F>(camera: &PupilCamera, opts: &DriverConfig, progress: bool, li: F) -> Result<RenderResult>
where
    F: Fn(&CameraRay, &mut PixelSampler) -> PathSample + Sync,
{
    render_probed(camera, opts, progress, li, |_, _| None)
}

/// [`render`] with the scene's depth probe: `probe(origin, unit direction)` is the distance to
/// the closest surface along a ray (`None`: a miss). Called only when the camera
/// [`probes_depth`](PupilCamera::probes_depth), once per pixel and pass, with the chief ray of the
/// pixel's centre (the camera stays scene-free); it draws no sampler dimensions, so the image
/// stays the same at any thread count.
pub fn render_probed<F, P>(camera: &PupilCamera, opts: &DriverConfig, progress: bool, li: F, probe: P) -> Result<RenderResult>
where
    F: Fn(&CameraRay, &mut PixelSampler) -> PathSample + Sync,
    P: Fn(glam::DVec3, glam::DVec3) -> Option<f64> + Sync,
{
    render_with(camera, opts, progress, &li, probe)
}

/// What the render loop calls per camera sample: the radiance along the camera ray (drawing
/// its dimensions from the sampler) with the first hit's auxiliary data. Every
/// `Fn(&CameraRay, &mut PixelSampler) -> PathSample` is one ([`render`], [`render_probed`]);
/// the scene's integrator is one too (`crate::integrator`), with its method always inlined, so
/// the whole path loop lands in the loop's AVX2 copy. A closure's body is a function of its
/// own that LLVM declines to inline there (the card scene's `li` closure was an out-of-line,
/// portable call per sample, ≈ 1120 instructions: callgrind, README "Speed").
///
/// It comes in two steps so that the loop can trace a batch of camera rays before it shades
/// them: `trace_first` (the camera ray's closest hit; it draws no sampler dimension) and
/// `shade` (the path from there). The batch's `trace_first` calls are the seam for a packet
/// traversal of camera rays.
pub trait SampleLi: Sync {
    /// What `trace_first` hands to `shade`.
    type First: Copy;
    fn trace_first(&self, ray: &CameraRay) -> Self::First;
    fn shade(&self, ray: &CameraRay, first: Self::First, sampler: &mut PixelSampler) -> PathSample;
}

/// A closure traces nothing ahead: `shade` is the whole call.
impl<F: Fn(&CameraRay, &mut PixelSampler) -> PathSample + Sync> SampleLi for F {
    type First = ();
    #[inline(always)]
    fn trace_first(&self, _ray: &CameraRay) {}
    #[inline(always)]
    fn shade(&self, ray: &CameraRay, _first: (), sampler: &mut PixelSampler) -> PathSample {
        self(ray, sampler)
    }
}

/// [`render_probed`] with any [`SampleLi`] (the scene renders pass their integrator).
pub fn render_with<L, P>(camera: &PupilCamera, opts: &DriverConfig, progress: bool, li: &L, probe: P) -> Result<RenderResult>
where
    L: SampleLi + ?Sized,
    P: Fn(glam::DVec3, glam::DVec3) -> Option<f64> + Sync,
{
    render_into(None, camera, opts, progress, li, probe)
}

/// [`render_with`] into a film of an earlier render (`recycled`), reset to empty when it has
/// the camera's pixel count (else a new film is made): a sweep renders every frame into one
/// allocation instead of mapping, faulting in and unmapping 1.4 GB per full-resolution frame.
/// The image is the same bits either way (the reset film is the new film's state).
pub fn render_into<L, P>(recycled: Option<Film>, camera: &PupilCamera, opts: &DriverConfig, progress: bool, li: &L, probe: P) -> Result<RenderResult>
where
    L: SampleLi + ?Sized,
    P: Fn(glam::DVec3, glam::DVec3) -> Option<f64> + Sync,
{
    opts.validate()?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.unwrap_or(0))
        .build()
        .map_err(|e| Error::invalid("render.threads", format!("{:?}", opts.threads), format!("cannot start the thread pool: {e}")))?;
    let (w, h) = (camera.grid().width_px, camera.grid().height_px);
    crate::limits::check_film("camera.sensor (film)", w, h)?;
    let mut film = match recycled {
        Some(mut f) if f.pixels.len() == w as usize * h as usize => {
            pool.install(|| f.reset(w, h));
            f
        }
        _ => Film::new(w, h),
    };
    let adaptive = opts.time_budget_s.is_some() || opts.target_relative_error.is_some();
    let schedule = pass_schedule(opts.spp, adaptive);
    let bar = progress_bar(progress, opts.spp as u64 * h as u64);
    let vignetted = AtomicU64::new(0);
    let avx2 = avx2_available();
    let start = Instant::now();

    let mut done = 0u32;
    let mut passes = 0u32;
    let mut pass_spp = Vec::new();
    let mut stop_reason = StopReason::SppReached;
    let mut error = f64::INFINITY;
    for (k, &upto) in schedule.iter().enumerate() {
        let (s0, s1) = (done, upto);
        bar.set_message(format!("pass {} ({s1} spp)", k + 1));
        pool.install(|| {
            film.pixels.par_chunks_mut(w as usize).enumerate().for_each(|(row, pixels)| {
                let rows = RowJob { camera, opts, li, probe: &probe, row, s0, s1 };
                let vig = match avx2 {
                    // SAFETY: `avx2` is true only when the CPU reports every feature it enables.
                    #[cfg(target_arch = "x86_64")]
                    true => unsafe { render_row_avx2(&rows, pixels) },
                    _ => render_row::<false, _, _>(&rows, pixels),
                };
                vignetted.fetch_add(vig, Ordering::Relaxed);
                bar.inc((s1 - s0) as u64);
            });
        });
        done = s1;
        passes += 1;
        pass_spp.push(s1);
        error = film.relative_error();
        if let Some(target) = opts.target_relative_error {
            if error <= target {
                stop_reason = StopReason::TargetError;
                break;
            }
        }
        if k + 1 == schedule.len() {
            break;
        }
        if let Some(budget) = opts.time_budget_s {
            let elapsed = start.elapsed().as_secs_f64();
            let per_spp = elapsed / done as f64;
            let next = (schedule[k + 1] - done) as f64 * per_spp;
            if elapsed >= budget || elapsed + next > budget {
                stop_reason = StopReason::TimeBudget;
                break;
            }
        }
    }
    bar.finish_and_clear();
    let invalid_samples = film.invalid_samples();
    Ok(RenderResult {
        film,
        spp_taken: done,
        passes,
        pass_spp,
        elapsed_s: start.elapsed().as_secs_f64(),
        estimated_relative_error: error,
        stop_reason,
        vignetted_samples: vignetted.into_inner(),
        invalid_samples,
        threads: pool.current_num_threads(),
    })
}

/// Camera samples of a pixel whose rays are generated together before their paths are traced.
const CAMERA_BATCH: u32 = 4;

/// One row's work of a pass: what [`render_row`] needs besides the row's pixels.
struct RowJob<'a, F: ?Sized, P> {
    camera: &'a PupilCamera,
    opts: &'a DriverConfig,
    li: &'a F,
    probe: &'a P,
    row: usize,
    s0: u32,
    s1: u32,
}

/// Set (to anything) in the environment, this forces the portable render loop on CPUs that have
/// AVX2: the check that both give the same bytes (tests/sweep_stack.rs) and A/B timings.
pub const PORTABLE_ENV: &str = "TILTLENS_RENDER_PORTABLE";

/// Whether [`render_row_avx2`] runs (checked once per render): the CPU has what it enables and
/// [`PORTABLE_ENV`] is not set.
fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::env::var_os(PORTABLE_ENV).is_none()
            && std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma")
            && std::is_x86_feature_detected!("bmi2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// [`render_row`] compiled for AVX2 + FMA + BMI2, with what is inlined into it: the sampler, the
/// camera ray, the integrator's path loop (`Integrator::li_from` is always inlined, and scene
/// renders pass the integrator itself as the [`SampleLi`]: a closure around it stayed an
/// out-of-line portable call, session 5 to 6), the film; calls
/// that stay out of line (traversal, which has its own AVX2 kernel, lights, textures, BSDFs)
/// run their portable code. Rust never fuses a multiply and an add unless asked (`mul_add`,
/// correctly rounded either way) and never reorders float operations, so the values are the
/// portable loop's bit for bit; only the instructions differ (README "Speed", "The per-sample
/// path, session 6").
///
/// # Safety
/// The CPU must support avx2, fma and bmi2 ([`avx2_available`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2")]
unsafe fn render_row_avx2<F, P>(job: &RowJob<F, P>, pixels: &mut [crate::film::PixelAccum]) -> u64
where
    F: SampleLi + ?Sized,
    P: Fn(glam::DVec3, glam::DVec3) -> Option<f64> + Sync,
{
    render_row::<true, F, P>(job, pixels)
}

/// Samples s0..s1 of every pixel of one row (see the module docs); returns the vignetted count.
/// `AVX2`: compiled into [`render_row_avx2`] (the lane-wise parts then use AVX2 lanes).
#[inline(always)]
fn render_row<const AVX2: bool, F, P>(job: &RowJob<F, P>, pixels: &mut [crate::film::PixelAccum]) -> u64
where
    F: SampleLi + ?Sized,
    P: Fn(glam::DVec3, glam::DVec3) -> Option<f64> + Sync,
{
    let RowJob { camera, opts, li, probe, row, s0, s1 } = *job;
    let w = camera.grid().width_px;
    let mut vig = 0u64;
    for (col, px) in pixels.iter_mut().enumerate() {
        let pixel_index = row as u64 * w as u64 + col as u64;
        let mut sampler = PixelSampler::new(opts.sampler, pixel_index, s0 as u64, opts.seed);
        // Through focus: the scene's depth along the pixel centre's chief ray, once
        // per pixel and pass (a trace per sample made the card scene's diffraction
        // render 1.4x slower, README; the depth is taken as constant over a pixel).
        let depth = match camera.probes_depth() {
            true => camera.chief_ray(col as f64 + 0.5, row as f64 + 0.5).map(|(o, d)| probe(o, d).unwrap_or(f64::INFINITY)),
            false => None,
        };
        // Samples in batches of CAMERA_BATCH: first the camera rays of the batch (independent
        // of each other, so their sampler and camera arithmetic overlaps in the pipeline),
        // then their closest hits, then each ray's path in sample order; the sampler resumes
        // each path where its camera ray left it, so every value is as in one-by-one order.
        // (Batches of 8 measured no faster, README "Speed".)
        let mut s = s0;
        while s < s1 {
            let n = (s1 - s).min(CAMERA_BATCH);
            let mut rays: [Option<CameraRay>; CAMERA_BATCH as usize] = [None; CAMERA_BATCH as usize];
            let mut states = [crate::sampler::SampleState::default(); CAMERA_BATCH as usize];
            if n == CAMERA_BATCH && !camera.samples_psf() {
                // A full batch without the PSF dimensions: the four camera rays lane-wise
                // (`PupilCamera::generate_rays_4`, each lane the bits of `generate_ray`).
                let (mut cols, mut rows, mut pus, mut pvs) = ([0.0; 4], [0.0; 4], [0.0; 4], [0.0; 4]);
                for k in 0..CAMERA_BATCH as usize {
                    sampler.start_sample((s + k as u32) as u64);
                    let [jx, jy, pu, pv] = match AVX2 {
                        // SAFETY: AVX2 is true only in `render_row_avx2` (its caller checked the CPU).
                        #[cfg(target_arch = "x86_64")]
                        true => unsafe { sampler.next_4d_avx2() },
                        _ => sampler.next_4d(),
                    };
                    (cols[k], rows[k], pus[k], pvs[k]) = (col as f64 + jx, row as f64 + jy, pu, pv);
                    states[k] = sampler.sample_state();
                }
                rays = match AVX2 {
                    // SAFETY: as above.
                    #[cfg(target_arch = "x86_64")]
                    true => unsafe { camera.generate_rays_4_avx2(cols, rows, pus, pvs) },
                    _ => camera.generate_rays_4(cols, rows, pus, pvs),
                };
            }
            for k in 0..n as usize {
                if n == CAMERA_BATCH && !camera.samples_psf() {
                    break;
                }
                sampler.start_sample((s + k as u32) as u64);
                // Dimensions 0–1 pixel jitter, 2–3 pupil, in one lane-wise draw.
                let [jx, jy, pu, pv] = match AVX2 {
                    // SAFETY: AVX2 is true only in `render_row_avx2` (its caller checked the CPU).
                    #[cfg(target_arch = "x86_64")]
                    true => unsafe { sampler.next_4d_avx2() },
                    _ => sampler.next_4d(),
                };
                // Diffraction takes two more camera dimensions (crate::psf).
                rays[k] = if camera.samples_psf() {
                    let (psf, (pu, pv)) = match depth {
                        // Through focus every pupil ray of a sample meets one object point, so the
                        // blur is the PSF offset's alone: it takes dimensions 2–3, which Sobol'
                        // stratifies jointly with the pixel's (on 4–5 the image converged at the
                        // Monte Carlo rate; README "Speed against error of the Zemax-grade stack").
                        Some(_) => ((pu, pv), sampler.next_2d()),
                        None => (sampler.next_2d(), (pu, pv)),
                    };
                    camera.generate_ray_psf(col as f64 + jx, row as f64 + jy, pu, pv, psf, depth)
                } else {
                    camera.generate_ray(col as f64 + jx, row as f64 + jy, pu, pv)
                };
                states[k] = sampler.sample_state();
            }
            // The batch's first hits (independent traversals), then the paths in sample order.
            let mut firsts: [Option<F::First>; CAMERA_BATCH as usize] = [None; CAMERA_BATCH as usize];
            for k in 0..n as usize {
                firsts[k] = rays[k].as_ref().map(|ray| li.trace_first(ray));
            }
            for k in 0..n as usize {
                match (rays[k], firsts[k]) {
                    (Some(ray), Some(first)) => {
                        sampler.resume(states[k]);
                        let mut sample = li.shade(&ray, first, &mut sampler);
                        if let Some(c) = ray.channel {
                            sample.rgb = crate::psf::select_channel(sample.rgb, c);
                        }
                        match AVX2 {
                            // SAFETY: AVX2 is true only in `render_row_avx2` (its caller checked the CPU).
                            #[cfg(target_arch = "x86_64")]
                            true => unsafe { px.add_sample_avx2(ray.weight, &sample) },
                            _ => px.add_sample(ray.weight, &sample),
                        }
                    }
                    _ => {
                        match AVX2 {
                            // SAFETY: as above.
                            #[cfg(target_arch = "x86_64")]
                            true => unsafe { px.add_vignetted_avx2() },
                            _ => px.add_vignetted(),
                        }
                        vig += 1;
                    }
                }
            }
            s += n;
        }
    }
    vig
}
