//! Render driver tests with synthetic integrators and a real `PupilCamera`: thread-count
//! independence, pass-based stopping, and the radiometry of a uniform scene against the analytic
//! irradiance of a disk exit pupil.

use glam::DMat4;
use tiltlens::camera::{CameraRay, PupilCamera, Radiometry};
use tiltlens::film::PathSample;
use tiltlens::optics::{LensPose, PupilLens, Rotation, SensorPose};
use tiltlens::render::{pass_schedule, render, render_into, StopReason};
use tiltlens::settings::DriverConfig;
use tiltlens::sampler::{PixelSampler, SamplerKind};
use tiltlens::sensor_grid::SensorGrid;
use tiltlens::Error;

/// The paper's f = 24 mm lens (m_p = 1, exit pupil 8 mm in front of the pivot, 10 mm pupils),
/// sensor at û = 24 mm behind the exit pupil (infinity focus).
fn camera(w: u32, h: u32, pitch_mm: f64, lens_tilt_deg: f64, radiometry: Radiometry) -> PupilCamera {
    let lens = PupilLens::default();
    let pose = LensPose { rotation: Rotation::from_tilts_deg(lens_tilt_deg, 0.0).unwrap() };
    let sensor = SensorPose::new(lens.exit_pupil_mm + 24.0, Rotation::IDENTITY).unwrap();
    let grid = SensorGrid::new(pitch_mm, w, h).unwrap();
    PupilCamera::new(lens, pose, sensor, grid, radiometry, DMat4::IDENTITY).unwrap()
}

/// A procedural scene: colour from the ray direction, plus integrator-like use of further
/// sampler dimensions (up to dimension 80, past the Sobol' table).
fn procedural(ray: &CameraRay, s: &mut PixelSampler) -> PathSample {
    let d = ray.direction;
    let mut extra = 0.0;
    for _ in 0..38 {
        let (a, b) = s.next_2d();
        extra += a * b;
    }
    let r = 0.5 + 0.5 * (40.0 * d.x).sin();
    let g = 0.5 + 0.5 * (25.0 * d.y + 3.0 * d.x).cos();
    let b = (d.x * d.y * 100.0).abs().min(1.0) + 0.01 * extra;
    let mut p = PathSample::miss([r as f32, g as f32, b as f32]);
    if d.y > 0.0 {
        p.depth_mm = (1000.0 / d.z.abs()) as f32;
        p.position = (ray.origin + d * p.depth_mm as f64).as_vec3();
        p.normal = glam::Vec3::Z;
    }
    p
}

#[test]
fn bit_identical_for_any_thread_count() {
    let cam = camera(23, 17, 0.8, 6.0, Radiometry::Irradiance);
    let run = |threads: usize| {
        let opts = DriverConfig { spp: 16, seed: 9, threads: Some(threads), ..Default::default() };
        render(&cam, &opts, false, procedural).unwrap()
    };
    let one = run(1);
    assert_eq!(one.threads, 1);
    assert_eq!(one.spp_taken, 16);
    assert_eq!(one.film.total_samples(), 23 * 17 * 16);
    let bits = |r: &tiltlens::render::RenderResult| {
        r.film.pixels.iter().flat_map(|p| p.mean.iter().chain(&p.m2).chain(&p.position_sum).map(|v| v.to_bits()).chain([p.n, p.hits, p.depth_sum_mm.to_bits()])).collect::<Vec<u64>>()
    };
    let reference = bits(&one);
    for threads in [2, 4] {
        let r = run(threads);
        assert_eq!(r.threads, threads);
        assert!(bits(&r) == reference, "{threads} threads differ from 1 thread");
    }
    // Independent sampler too.
    let opts = |t| DriverConfig { spp: 4, threads: Some(t), sampler: SamplerKind::Independent, ..Default::default() };
    let a = render(&cam, &opts(1), false, procedural).unwrap();
    let b = render(&cam, &opts(3), false, procedural).unwrap();
    assert!(bits(&a) == bits(&b));
    // A different seed changes the image.
    let c = render(&cam, &DriverConfig { spp: 16, seed: 10, threads: Some(2), ..Default::default() }, false, procedural).unwrap();
    assert!(bits(&c) != reference);
}

#[test]
fn a_recycled_film_gives_the_fresh_film_image() {
    // A sweep renders each frame into the previous frame's film (render_into): the reset film
    // must leave no trace of the earlier image, and a film of another size is not reused.
    let cam = camera(23, 17, 0.8, 6.0, Radiometry::Irradiance);
    let opts = DriverConfig { spp: 8, seed: 3, threads: Some(2), ..Default::default() };
    let fresh = render(&cam, &opts, false, procedural).unwrap().film;
    let earlier = render(&camera(23, 17, 0.8, -4.0, Radiometry::Radiance), &DriverConfig { spp: 5, seed: 8, ..opts.clone() }, false, noisy).unwrap().film;
    assert!(earlier != fresh, "the earlier film must differ for the test to mean anything");
    let again = render_into(Some(earlier), &cam, &opts, false, &procedural, |_, _| None).unwrap().film;
    assert!(again == fresh, "a recycled film changed the image");
    // The same pixel count in another shape is reused and reshaped; another count is replaced.
    for (w, h) in [(17, 23), (20, 17)] {
        let other = render(&camera(w, h, 0.8, 0.0, Radiometry::Radiance), &opts, false, noisy).unwrap().film;
        let again = render_into(Some(other), &cam, &opts, false, &procedural, |_, _| None).unwrap().film;
        assert_eq!((again.width, again.height), (23, 17));
        assert!(again == fresh, "a {w} x {h} film changed the image");
    }
}

#[test]
fn pass_schedule_doubles_and_ends_at_the_cap() {
    assert_eq!(pass_schedule(100, false), vec![100]);
    assert_eq!(pass_schedule(100, true), vec![8, 16, 32, 64, 100]);
    assert_eq!(pass_schedule(64, true), vec![8, 16, 32, 64]);
    assert_eq!(pass_schedule(5, true), vec![5]);
}

/// A noisy integrand: the image's relative error falls as 1/√n, so a target is reachable.
fn noisy(ray: &CameraRay, s: &mut PixelSampler) -> PathSample {
    let u = s.next_1d();
    let base = 0.6 + 0.4 * (30.0 * ray.direction.x).sin();
    let v = (base * (0.25 + 1.5 * u)) as f32; // mean over u: base
    PathSample::miss([v, v, v])
}

#[test]
fn target_error_stops_early_and_matches_a_fixed_render() {
    let cam = camera(16, 12, 1.0, 0.0, Radiometry::Irradiance);
    let target = 0.02;
    let opts = DriverConfig { spp: 4096, target_relative_error: Some(target), threads: Some(2), ..Default::default() };
    let r = render(&cam, &opts, false, noisy).unwrap();
    println!("stopped after {} passes, {} spp, error {:.4}", r.passes, r.spp_taken, r.estimated_relative_error);
    assert_eq!(r.stop_reason, StopReason::TargetError);
    assert!(r.estimated_relative_error <= target);
    assert!(r.spp_taken < 4096 && r.passes >= 2);
    assert_eq!(*r.pass_spp.last().unwrap(), r.spp_taken);
    assert_eq!(r.estimated_relative_error, r.film.relative_error());
    // The previous pass had not reached the target (otherwise it would have stopped there).
    let prev = DriverConfig { spp: r.pass_spp[r.pass_spp.len() - 2], threads: Some(1), ..opts.clone() };
    let p = render(&cam, &DriverConfig { target_relative_error: None, ..prev }, false, noisy).unwrap();
    assert!(p.estimated_relative_error > target);
    // Deterministic given the pass count: identical to a fixed render of spp_taken samples.
    let fixed = DriverConfig { spp: r.spp_taken, target_relative_error: None, threads: Some(1), ..opts };
    let f = render(&cam, &fixed, false, noisy).unwrap();
    assert_eq!(f.stop_reason, StopReason::SppReached);
    assert!(f.film == r.film);
}

#[test]
fn time_budget_stops_after_the_first_pass_when_spent() {
    let cam = camera(8, 8, 1.0, 0.0, Radiometry::Irradiance);
    let opts = DriverConfig { spp: 1024, time_budget_s: Some(1e-9), ..Default::default() };
    let r = render(&cam, &opts, false, noisy).unwrap();
    assert_eq!(r.stop_reason, StopReason::TimeBudget);
    assert_eq!((r.passes, r.spp_taken), (1, 8));
}

#[test]
fn invalid_options_are_refused() {
    let cam = camera(4, 4, 1.0, 0.0, Radiometry::Irradiance);
    let bad = [
        DriverConfig { spp: 0, ..Default::default() },
        DriverConfig { threads: Some(0), ..Default::default() },
        DriverConfig { time_budget_s: Some(f64::NAN), ..Default::default() },
        DriverConfig { target_relative_error: Some(-1.0), ..Default::default() },
    ];
    for o in bad {
        assert!(matches!(render(&cam, &o, false, noisy), Err(Error::InvalidParameter { .. })), "{o:?}");
    }
}

/// Irradiance at a point displaced by ρ from the axis of a uniformly radiant (L = 1) disk of
/// radius a at distance û, in a plane parallel to the disk:
/// E = (π/2)[1 − (û² + ρ² − a²)/√((û² + ρ² + a²)² − 4a²ρ²)]. (Integrate cosθ cosθ' / r² over the
/// disk in polar coordinates about the foot of the point: the angular integral of
/// û² r dr dφ / (û² + s²)² with s² = ρ² + r² − 2ρr cosφ gives the closed form.)
fn disk_irradiance(a: f64, uh: f64, rho: f64) -> f64 {
    let s = uh * uh + rho * rho;
    std::f64::consts::FRAC_PI_2 * (1.0 - (s - a * a) / ((s + a * a).powi(2) - 4.0 * a * a * rho * rho).sqrt())
}

#[test]
fn uniform_scene_follows_the_disk_pupil_irradiance_falloff() {
    let (w, h, pitch) = (9u32, 9u32, 3.0);
    let cam = camera(w, h, pitch, 0.0, Radiometry::Irradiance);
    let a = 0.5 * cam.lens().exit_pupil_diameter_mm();
    let uh = 24.0;
    let e0 = disk_irradiance(a, uh, 0.0);
    assert!((e0 - std::f64::consts::PI * a * a / (a * a + uh * uh)).abs() < 1e-12);
    let spp = 16384;
    let opts = DriverConfig { spp, threads: Some(2), ..Default::default() };
    let r = render(&cam, &opts, false, |_: &CameraRay, _: &mut PixelSampler| PathSample::miss([1.0; 3])).unwrap();
    assert_eq!(r.vignetted_samples, 0);
    // Tolerance 0.5 % of the expected value per pixel. Noise check: even the independent-sampling
    // standard error σ/√n (pessimistic for scrambled Sobol'; σ includes the fall-off across the
    // 3 mm pixel) must stay below 0.2 %, so the tolerance is ≥ 2.5 such standard errors.
    let mut worst: f64 = 0.0;
    for row in 0..h {
        for col in 0..w {
            // Box filter: average the analytic fall-off over the pixel (16 x 16 midpoint rule).
            let m = 16;
            let mut expect = 0.0;
            for i in 0..m {
                for j in 0..m {
                    let p = cam.grid().sensor_from_pixel(col as f64 + (i as f64 + 0.5) / m as f64, row as f64 + (j as f64 + 0.5) / m as f64);
                    expect += disk_irradiance(a, uh, p.length()) / e0;
                }
            }
            expect /= (m * m) as f64;
            let px = r.film.pixel(col, row);
            let got = px.mean[1];
            let std_err = px.variance_of_mean(1).sqrt();
            assert!(std_err < 2e-3 * expect, "pixel ({col}, {row}): standard error {std_err}");
            let rel = (got / expect - 1.0).abs();
            worst = worst.max(rel);
            assert!(rel <= 5e-3, "pixel ({col}, {row}): {got} vs analytic {expect}");
        }
    }
    let corner = r.film.pixel(0, 0).mean[1];
    println!("corner {corner:.5}, worst relative deviation {worst:.2e}");
    // The image centre of a tiny (0.01 mm) pixel: the normalisation makes it 1.0.
    let small = camera(3, 3, 0.01, 0.0, Radiometry::Irradiance);
    let c = render(&small, &opts, false, |_: &CameraRay, _: &mut PixelSampler| PathSample::miss([1.0; 3])).unwrap();
    let centre = c.film.pixel(1, 1).mean[1];
    println!("centre {centre:.6}");
    assert!((centre - 1.0).abs() < 1e-3, "centre {centre}");
    assert!(corner < 0.6, "the fall-off is substantial at the corner ({corner}), so the test has teeth");
}

#[test]
fn radiance_radiometry_gives_exactly_one() {
    let cam = camera(7, 5, 2.0, 8.0, Radiometry::Radiance);
    let opts = DriverConfig { spp: 32, ..Default::default() };
    let r = render(&cam, &opts, false, |_: &CameraRay, _: &mut PixelSampler| PathSample::miss([1.0; 3])).unwrap();
    for p in &r.film.pixels {
        assert_eq!(p.mean_rgb(), [1.0; 3]);
        assert_eq!(p.m2, [0.0; 4]);
    }
    assert_eq!(r.estimated_relative_error, 0.0);
}
