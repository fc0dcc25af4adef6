//! Numerical hard cases of the model. Each case states what it expects: a finite answer within a
//! stated bound, or a clear error — never NaN and never a panic.
//!
//! Accuracy is judged against independent formulations of the same quantity: the projective
//! Eq. 12 against the written-out Eq. 12, and the image point against the back-projected chief
//! ray (the inverse map), which must pass through the object point.

mod common;
use common::Rng;
use glam::DVec3;
use tiltlens::camera::{PupilCamera, Radiometry};
use tiltlens::optics::focus::*;
use tiltlens::optics::imaging::*;
use tiltlens::optics::{LensPose, PlanePose, PupilLens, Rotation, SensorPose};
use tiltlens::sensor_grid::SensorGrid;

/// Distance of `x` from the back-projected chief ray of its own image, relative to |x − E|.
fn roundtrip_miss(lens: &PupilLens, pose: &LensPose, sensor: &SensorPose, x: DVec3) -> Option<f64> {
    let p = image_point(lens, pose, sensor, x).ok()?;
    let (o, d) = chief_ray_for_sensor_point(lens, pose, sensor, p.x, p.y).ok()?;
    let v = x - o;
    Some((v - d * v.dot(d)).length() / v.length())
}

fn pose(tx: f64, ty: f64) -> LensPose {
    LensPose { rotation: Rotation::from_tilts_deg(tx, ty).unwrap() }
}

#[test]
fn extreme_tilts_up_to_89_9_degrees_are_finite_or_errors() {
    let lens = PupilLens::new(24.0, 1.7, -3.0, 9.0, 8.0).unwrap();
    let mut rng = Rng::new(11);
    let (mut ok, mut errs, mut worst) = (0, 0, 0.0f64);
    for &lt in &[-89.9, -60.0, 0.0, 45.0, 89.9] {
        for &st in &[-89.9, -30.0, 0.0, 70.0, 89.9] {
            let p = pose(lt, 0.3 * lt);
            let s = SensorPose::new(40.0, Rotation::from_tilts_deg(st, -0.2 * st).unwrap()).unwrap();
            for _ in 0..50 {
                let x = DVec3::new(rng.range(-500.0, 500.0), rng.range(-500.0, 500.0), rng.range(-5000.0, -50.0));
                match image_point(&lens, &p, &s, x) {
                    Ok(v) => {
                        assert!(v.is_finite());
                        ok += 1;
                        if let Some(m) = roundtrip_miss(&lens, &p, &s, x) {
                            worst = worst.max(m);
                        }
                    }
                    Err(e) => {
                        assert!(!e.to_string().is_empty());
                        errs += 1;
                    }
                }
            }
        }
    }
    println!("extreme tilts: {ok} finite, {errs} clear errors, worst relative round-trip miss {worst:.2e}");
    // Stated bound: the back-projected ray passes within 1e-7 |x − E| of the object point.
    assert!(worst < 1e-7, "{worst}");
    assert!(ok > 0);
}

#[test]
fn object_on_front_focal_plane_images_at_infinity_but_chief_ray_meets_sensor() {
    let lens = PupilLens::new(50.0, 0.6, -10.0, 20.0, 10.0).unwrap();
    let p = pose(7.0, -4.0);
    let s = SensorPose::new(70.0, Rotation::from_tilts_deg(3.0, 0.0).unwrap()).unwrap();
    let o = p.rotation.axis();
    let x = o * lens.front_focal_point_mm() + p.rotation.0.x_axis * 20.0 + p.rotation.0.y_axis * -15.0;
    // Expectation: conjugate at infinity (w ≈ 0 relative to |xyz|), Eq. 12 finite and accurate.
    let h = collineation(&lens, &p) * x.extend(1.0);
    assert!(h.w.abs() <= 1e-13 * h.truncate().length(), "w = {}", h.w);
    assert!(dehomogenise(h).map_or(true, |v| v.length() > 1e10));
    let ip = image_point(&lens, &p, &s, x).unwrap();
    let lit = image_point_eq12(&lens, &p, &s, x);
    assert!((ip - lit).length() < 1e-10 * (1.0 + ip.length()));
    // The in-focus sensor for the front focal plane does not exist: a clear error.
    let ffp = PlanePose::new(lens.front_focal_point_mm(), Rotation::IDENTITY).unwrap();
    let e = sensor_in_focus(&lens, &LensPose::default(), &ffp).unwrap_err().to_string();
    assert!(e.contains("infinity"), "{e}");
}

#[test]
fn object_on_entrance_pupil_plane() {
    let lens = PupilLens::new(24.0, 2.0, -5.0, 4.0, 8.0).unwrap();
    let x = DVec3::new(30.0, -10.0, lens.entrance_pupil_mm);
    // Untilted sensor: the chief ray leaves parallel to the sensor → clear error.
    let s0 = SensorPose::new(40.0, Rotation::IDENTITY).unwrap();
    let e = image_point(&lens, &LensPose::default(), &s0, x).unwrap_err().to_string();
    assert!(e.contains("parallel"), "{e}");
    // The entrance-pupil centre itself has no chief ray → clear error.
    assert!(image_point(&lens, &LensPose::default(), &s0, DVec3::new(0.0, 0.0, lens.entrance_pupil_mm)).is_err());
    // A tilted sensor meets that ray at a finite point, which agrees with Eq. 12 written out.
    let s1 = SensorPose::new(40.0, Rotation::from_tilts_deg(0.0, 20.0).unwrap()).unwrap();
    let a = image_point(&lens, &LensPose::default(), &s1, x).unwrap();
    let b = image_point_eq12(&lens, &LensPose::default(), &s1, x);
    assert!((a - b).length() < 1e-9 * (1.0 + a.length()));
}

#[test]
fn sensor_nearly_parallel_to_the_axis() {
    let lens = PupilLens::default();
    let s = SensorPose::new(25.0, Rotation::from_tilts_deg(89.9, 0.0).unwrap()).unwrap();
    let mut rng = Rng::new(12);
    let mut worst = 0.0f64;
    for _ in 0..200 {
        let x = DVec3::new(rng.range(-100.0, 100.0), rng.range(-100.0, 100.0), rng.range(-2000.0, -100.0));
        if let Some(m) = roundtrip_miss(&lens, &LensPose::default(), &s, x) {
            worst = worst.max(m);
        }
    }
    println!("sensor at 89.9°: worst relative round-trip miss {worst:.2e}");
    assert!(worst < 1e-8);
    // Focusing a plane whose image would be parallel to the axis errors clearly.
    let obj = PlanePose::new(-lens.focal_length_mm * 1.0000001, Rotation::from_tilts_deg(89.0, 0.0).unwrap()).unwrap();
    match sensor_in_focus(&lens, &LensPose::default(), &obj) {
        Ok(sp) => assert!(sp.distance_mm.is_finite() && sp.rotation.axis().z > 0.0),
        Err(e) => assert!(!e.to_string().is_empty()),
    }
}

#[test]
fn pupil_magnification_from_0_05_to_20() {
    let mut rng = Rng::new(13);
    for &mp in &[0.05, 0.1, 0.5, 1.0, 3.0, 10.0, 20.0] {
        let lens = PupilLens::new(35.0, mp, -4.0, 7.0, 6.0).unwrap();
        let mut worst = 0.0f64;
        for _ in 0..300 {
            let p = pose(rng.range(-40.0, 40.0), rng.range(-40.0, 40.0));
            let s = SensorPose::new(rng.range(10.0, 900.0), Rotation::from_tilts_deg(rng.range(-30.0, 30.0), 0.0).unwrap()).unwrap();
            let x = DVec3::new(rng.range(-300.0, 300.0), rng.range(-300.0, 300.0), rng.range(-3000.0, -200.0));
            if let Ok(a) = image_point(&lens, &p, &s, x) {
                let b = image_point_eq12(&lens, &p, &s, x);
                worst = worst.max((a - b).length() / (1.0 + a.length()));
                if let Some(m) = roundtrip_miss(&lens, &p, &s, x) {
                    worst = worst.max(m);
                }
            }
        }
        println!("m_p = {mp}: worst relative disagreement {worst:.2e}");
        assert!(worst < 1e-9, "m_p {mp}: {worst}");
        // α(β) still returns only true roots.
        for a in lens_tilts_for_object_tilt(&lens, 0.4, -600.0).unwrap() {
            assert!((eq21_object_tilt_rad(&lens, a, -600.0) - 0.4).abs() < 1e-8);
        }
    }
}

#[test]
fn pivot_far_from_the_pupils() {
    let lens = PupilLens::new(24.0, 1.0, 0.0, -8.0, 10.0).unwrap().with_pivot_at(-1e6);
    let p = pose(0.001, 0.0005);
    let s = SensorPose::new(1e6 + 17.0, Rotation::IDENTITY).unwrap();
    let x = DVec3::new(50.0, 20.0, 1e6 - 1000.0);
    let a = image_point(&lens, &p, &s, x).unwrap();
    let b = image_point_eq12(&lens, &p, &s, x);
    // Stated bound: relative to the 1e6 mm lever arm, agreement to 1e-9.
    assert!((a - b).length() < 1e-9 * 1e6, "{a} vs {b}");
    assert!(roundtrip_miss(&lens, &p, &s, x).unwrap() < 1e-6);
}

#[test]
fn nearly_degenerate_eq12_denominators_are_finite_or_clear_errors() {
    let lens = PupilLens::new(24.0, 1.5, 0.0, 6.0, 8.0).unwrap();
    let s = SensorPose::new(40.0, Rotation::IDENTITY).unwrap();
    // Object points approaching the entrance-pupil plane: the image runs off to infinity.
    for k in 1..=15 {
        let eps = 10f64.powi(-k);
        let x = DVec3::new(10.0, 5.0, -eps);
        match image_point(&lens, &LensPose::default(), &s, x) {
            Ok(v) => {
                assert!(v.is_finite());
                // Magnitude grows like 1/eps; and Eq. 12 written out agrees to 1e-9 relative.
                let b = image_point_eq12(&lens, &LensPose::default(), &s, x);
                assert!((v - b).length() <= 1e-9 * v.length(), "eps {eps}: {v} vs {b}");
            }
            Err(e) => assert!(e.to_string().contains("parallel"), "{e}"),
        }
    }
    assert!(image_point(&lens, &LensPose::default(), &s, DVec3::new(10.0, 5.0, 0.0)).is_err());
}

#[test]
fn scene_scales_from_1e_minus_3_to_1e7_mm_scale_exactly() {
    let base = PupilLens::new(24.0, 1.8, -2.0, 5.0, 8.0).unwrap();
    let p = pose(6.0, -3.0);
    let x0 = DVec3::new(40.0, -25.0, -900.0);
    let s0 = SensorPose::new(35.0, Rotation::from_tilts_deg(-4.0, 2.0).unwrap()).unwrap();
    let ref_pt = image_point(&base, &p, &s0, x0).unwrap();
    for k in -3..=7 {
        let sc = 10f64.powi(k) / 24.0; // f from 1e-3 to 1e7 mm
        let lens = PupilLens::new(base.focal_length_mm * sc, base.pupil_magnification, base.entrance_pupil_mm * sc, base.exit_pupil_mm * sc, base.entrance_pupil_diameter_mm * sc).unwrap();
        let s = SensorPose::new(s0.distance_mm * sc, s0.rotation).unwrap();
        let ip = image_point(&lens, &p, &s, x0 * sc).unwrap();
        let rel = (ip / sc - ref_pt).length() / ref_pt.length();
        assert!(rel < 1e-12, "scale {sc}: relative change {rel}");
        // The camera produces finite rays at every scale.
        let grid = tiltlens::sensor_grid::SensorGrid::new(0.01 * sc, 32, 24).unwrap();
        let cam = PupilCamera::new(lens, p, s, grid, Radiometry::Irradiance, glam::DMat4::IDENTITY).unwrap();
        let r = cam.generate_ray(3.3, 20.1, 0.9, 0.2).unwrap();
        assert!(r.origin.is_finite() && r.direction.is_finite() && r.weight.is_finite());
    }
}

#[test]
fn camera_rays_are_never_nan_for_hard_parameters() {
    let mut rng = Rng::new(14);
    let mut none = 0;
    let mut some = 0;
    for _ in 0..3000 {
        let mp = rng.range(0.05f64.ln(), 20f64.ln()).exp();
        let f = if rng.f64() < 0.1 { -rng.range(5.0, 100.0) } else { rng.range(1.0, 200.0) };
        let de = rng.range(-1000.0, 1000.0);
        let lens = PupilLens::new(f, mp, de, de + rng.range(-50.0, 50.0), rng.range(0.0, 50.0)).unwrap();
        let p = pose(rng.range(-89.9, 89.9), rng.range(-89.9, 89.9));
        let Ok(s) = SensorPose::new(rng.range(-1000.0, 1000.0), Rotation::from_tilts_deg(rng.range(-89.9, 89.9), rng.range(-89.9, 89.9)).unwrap()) else { continue };
        let grid = SensorGrid::new(rng.range(1e-4, 1.0), 16, 16).unwrap();
        let Ok(cam) = PupilCamera::new(lens, p, s, grid, Radiometry::Irradiance, glam::DMat4::IDENTITY) else { continue };
        for _ in 0..10 {
            match cam.generate_ray(rng.range(0.0, 16.0), rng.range(0.0, 16.0), rng.f64(), rng.f64()) {
                Some(r) => {
                    assert!(r.origin.is_finite() && r.direction.is_finite() && r.weight.is_finite() && r.weight >= 0.0);
                    assert!((r.direction.length() - 1.0).abs() < 1e-9);
                    some += 1;
                }
                None => none += 1,
            }
        }
    }
    println!("hard camera parameters: {some} finite rays, {none} vignetted (None)");
    assert!(some > 0);
}

#[test]
fn invalid_lens_parameters_are_clear_errors() {
    let cases: [(f64, f64, f64, &str); 5] = [
        (0.0, 1.0, 0.0, "focal_length_mm"),
        (f64::NAN, 1.0, 0.0, "focal_length_mm"),
        (24.0, 0.0, 0.0, "pupil_magnification"),
        (24.0, -1.0, 0.0, "pupil_magnification"),
        (24.0, 1.0, f64::INFINITY, "entrance_pupil_mm"),
    ];
    for (f, mp, de, key) in cases {
        let e = PupilLens::new(f, mp, de, 0.0, 5.0).unwrap_err().to_string();
        assert!(e.contains(key), "{e} should name {key}");
    }
    assert!(PupilLens::new(24.0, 1.0, 0.0, 0.0, -1.0).unwrap_err().to_string().contains("entrance_pupil_diameter_mm"));
}
