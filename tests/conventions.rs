//! The conventions of CONVENTIONS.md, written down as facts and tested (frames, tilt signs,
//! matrices, image orientation).

use glam::{DVec3, DVec4};
use tiltlens::camera::{PupilCamera, Radiometry};
use tiltlens::optics::imaging::image_point;
use tiltlens::optics::{LensPose, PupilLens, Rotation, SensorPose};
use tiltlens::sensor_grid::SensorGrid;

fn close(a: DVec3, b: DVec3, tol: f64) -> bool {
    (a - b).abs().max_element() <= tol
}

#[test]
fn rotation_of_z_axis_matches_the_documented_formula() {
    for &(tx, ty) in &[(0.0, 0.0), (10.0, 0.0), (0.0, 10.0), (-35.0, 20.0), (80.0, -60.0)] {
        let r = Rotation::from_tilts_deg(tx, ty).unwrap();
        let (txr, tyr): (f64, f64) = (f64::to_radians(tx), f64::to_radians(ty));
        let expect = DVec3::new(tyr.sin(), txr.sin() * tyr.cos(), txr.cos() * tyr.cos());
        assert!(close(r.axis(), expect, 1e-15), "R·z for ({tx},{ty}) = {:?}, documented {expect:?}", r.axis());
    }
}

#[test]
fn positive_tilt_x_turns_axis_towards_plus_y_and_tilt_y_towards_plus_x() {
    let rx = Rotation::from_tilts_deg(5.0, 0.0).unwrap().axis();
    assert!(rx.y > 0.0 && rx.x.abs() < 1e-15);
    let ry = Rotation::from_tilts_deg(0.0, 5.0).unwrap().axis();
    assert!(ry.x > 0.0 && ry.y.abs() < 1e-15);
}

#[test]
fn rotation_is_rx_of_minus_tilt_x_times_ry_of_tilt_y() {
    let (tx, ty) = (0.3f64, -0.7f64);
    let rx = glam::DMat3::from_cols(
        DVec3::X,
        DVec3::new(0.0, (-tx).cos(), (-tx).sin()),
        DVec3::new(0.0, -(-tx).sin(), (-tx).cos()),
    );
    let ry = glam::DMat3::from_cols(DVec3::new(ty.cos(), 0.0, -ty.sin()), DVec3::Y, DVec3::new(ty.sin(), 0.0, ty.cos()));
    let r = Rotation::from_tilts_rad(tx, ty).0;
    assert!((r - rx * ry).to_cols_array().iter().all(|v| v.abs() < 1e-15));
}

#[test]
fn matrix_rows_are_row_major_with_columns_the_rotated_axes() {
    let r = Rotation::from_tilts_deg(12.0, -7.0).unwrap();
    let rows = r.to_rows();
    // Column 3 (the rotated z axis) is the third entry of every row.
    assert!(close(DVec3::new(rows[0][2], rows[1][2], rows[2][2]), r.axis(), 0.0));
    let back = Rotation::from_rows("rotation", rows).unwrap();
    assert_eq!(back, r);
    let (tx, ty) = back.tilts_deg();
    assert!((tx - 12.0).abs() < 1e-12 && (ty + 7.0).abs() < 1e-12);
}

#[test]
fn invalid_rotations_are_rejected_with_the_key_named() {
    let reflect = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
    let e = Rotation::from_rows("lens.rotation", reflect).unwrap_err().to_string();
    assert!(e.contains("lens.rotation"), "{e}");
    let skew = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    assert!(Rotation::from_rows("sensor.rotation", skew).unwrap_err().to_string().contains("orthonormal"));
    assert!(Rotation::from_tilts_deg(90.0, 0.0).is_err());
    assert!(Rotation::from_tilts_deg(f64::NAN, 0.0).unwrap_err().to_string().contains("tilt_x_deg"));
}

#[test]
fn images_are_upright_object_right_and_up_appears_right_and_up() {
    // Paper lens, pivot at its entrance pupil, sensor focused near 1 m.
    let lens = PupilLens::default();
    let pose = LensPose::default();
    let sensor = SensorPose::new(25.0 + lens.exit_pupil_mm, Rotation::IDENTITY).unwrap();
    let grid = SensorGrid::new(0.01, 200, 100).unwrap();
    let centre = image_point(&lens, &pose, &sensor, DVec3::new(0.0, 0.0, -1000.0)).unwrap();
    let px_c = grid.pixel_from_sensor(centre.x, centre.y);
    assert!((px_c.x - 100.0).abs() < 1e-9 && (px_c.y - 50.0).abs() < 1e-9, "axis maps to the image centre");
    // The optical image is inverted on the sensor ...
    let right_up = image_point(&lens, &pose, &sensor, DVec3::new(50.0, 30.0, -1000.0)).unwrap();
    assert!(right_up.x < 0.0 && right_up.y < 0.0, "sensor image is inverted: {right_up:?}");
    // ... and shown upright: right → larger column, up → smaller row.
    let px = grid.pixel_from_sensor(right_up.x, right_up.y);
    assert!(px.x > px_c.x && px.y < px_c.y, "upright image: {px:?} vs centre {px_c:?}");
    // Pixel centres at half-integers: the top-left pixel centre is (0.5, 0.5).
    let tl = grid.sensor_from_pixel(0.5, 0.5);
    assert!((tl.x - (100.0 - 0.5) * 0.01).abs() < 1e-12 && (tl.y - (0.5 - 50.0) * 0.01).abs() < 1e-12);
}

#[test]
fn camera_centre_sample_maps_to_the_optical_axis() {
    let lens = PupilLens::default();
    let sensor = SensorPose::new(30.0, Rotation::IDENTITY).unwrap();
    let grid = SensorGrid::new(0.01, 64, 48).unwrap();
    let cam = PupilCamera::new(lens, LensPose::default(), sensor, grid, Radiometry::Irradiance, glam::DMat4::IDENTITY).unwrap();
    // Centre of the image, centre of the pupil: the ray runs down the axis towards −z.
    let r = cam.generate_ray(32.0, 24.0, 0.5, 0.5).unwrap();
    assert!(close(r.origin, DVec3::new(0.0, 0.0, lens.entrance_pupil_mm), 1e-12));
    assert!(close(r.direction, DVec3::new(0.0, 0.0, -1.0), 1e-12));
    // The normalisation: averaged over the exit pupil, the centre pixel's weight is 1 (a uniform
    // white scene gives 1.0 at the image centre). Midpoint rule on a 400 x 400 grid of the unit
    // square (the disk map is area-preserving), so the error is far below 1e-4.
    let n = 400;
    let mut sum = 0.0;
    for i in 0..n {
        for j in 0..n {
            sum += cam.generate_ray(32.0, 24.0, (i as f64 + 0.5) / n as f64, (j as f64 + 0.5) / n as f64).unwrap().weight;
        }
    }
    let mean = sum / (n * n) as f64;
    assert!((mean - 1.0).abs() < 1e-4, "mean centre weight {mean}");
    // A point at infinity on the axis is imaged at the centre too (homogeneous, w = 0).
    let p = tiltlens::optics::imaging::image_point_h(&lens, &LensPose::default(), &sensor, DVec4::new(0.0, 0.0, -1.0, 0.0)).unwrap();
    assert!(p.length() < 1e-12);
}
