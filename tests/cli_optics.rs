//! The JSON optics commands, run as a user runs them: the real binary, a request on stdin or in
//! a file, one JSON object on stdout, errors on stderr with a non-zero exit.

use std::io::Write;
use std::process::{Command, Stdio};

fn run(args: &[&str], stdin: &str) -> (i32, String, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_tiltlens"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(stdin.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn ok_json(args: &[&str], stdin: &str) -> serde_json::Value {
    let (code, out, err) = run(args, stdin);
    assert_eq!(code, 0, "stderr: {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("stdout is not one JSON object ({e}): {out}"))
}

const LENS: &str = r#""lens": {"focal_length_mm": 24, "pupil_magnification": 1, "entrance_pupil_mm": 0, "exit_pupil_mm": -8, "entrance_pupil_diameter_mm": 10}"#;

#[test]
fn image_points_of_an_on_axis_point_and_the_inversion() {
    let req = format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "points_mm": [[0,0,-1000],[100,50,-1000]]}}"#);
    let v = ok_json(&["image-points", "-"], &req);
    let p = v["image_points_mm"].as_array().unwrap();
    assert_eq!(p.len(), 2);
    assert!(p[0][0].as_f64().unwrap().abs() < 1e-12 && p[0][1].as_f64().unwrap().abs() < 1e-12);
    // m_p = 1, untilted: x_I = −(ẑ_o − d̂_e) x / |z| (similar triangles through the pupils).
    let expect = -(17.0 + 8.0) * 100.0 / 1000.0;
    assert!((p[1][0].as_f64().unwrap() - expect).abs() < 1e-12);
    assert!((p[1][1].as_f64().unwrap() - expect / 2.0).abs() < 1e-12);
}

#[test]
fn focus_solves_sensor_and_lens_tilt() {
    // Untilted: the sensor distance follows the lens formula, û = f u /(u + f) for m_p = 1.
    let req = format!(r#"{{{LENS}, "object_plane": {{"distance_mm": -1000}}, "solve": "sensor"}}"#);
    let v = ok_json(&["focus", "-"], &req);
    let s = &v["solutions"][0];
    let uh = 24.0 * -1000.0 / (-1000.0 + 24.0);
    assert!((s["sensor_distance_mm"].as_f64().unwrap() - (uh - 8.0)).abs() < 1e-9);
    assert!(s["sensor_tilt_x_deg"].as_f64().unwrap().abs() < 1e-9);
    // Lens tilt for a tilted object plane and an untilted sensor: every solution re-focuses.
    let req = format!(r#"{{{LENS}, "object_plane": {{"distance_mm": -504, "tilt_x_deg": 30}}, "solve": "lens_tilt", "sensor": {{"tilt_x_deg": 0}}}}"#);
    let v = ok_json(&["focus", "-"], &req);
    let sols = v["solutions"].as_array().unwrap();
    assert!(!sols.is_empty());
    for s in sols {
        let a = s["lens_tilt_x_deg"].as_f64().unwrap().to_radians();
        // Eq. 21 with m_p = 1: tan β = −sin α z_o / f, independent derivation for this case.
        let tb = -(a.sin() * -504.0) / 24.0;
        assert!((tb.atan().to_degrees() - 30.0).abs() < 1e-6, "{s}");
    }
}

#[test]
fn homography_matches_eq22_and_reports_depth_dependence() {
    let req = format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "from_lens_pose": {{"tilt_x_deg": 0}}, "to_lens_pose": {{"tilt_x_deg": 8}}}}"#);
    let v = ok_json(&["homography", "-"], &req);
    assert_eq!(v["depth_independent"], true);
    let h = &v["homography_mm"];
    let a = 8f64.to_radians();
    let (d, z) = (-8.0, 17.0);
    let s = (d * a.cos() - z) / (d - z);
    assert!((h[0][0].as_f64().unwrap() - s).abs() < 1e-12);
    assert!((h[1][2].as_f64().unwrap() - d * a.sin()).abs() < 1e-12);
    assert!((h[2][2].as_f64().unwrap() - 1.0).abs() < 1e-15);
    // Pivot 5 mm off the entrance pupil: no single homography without a plane.
    let off = r#""lens": {"focal_length_mm": 24, "entrance_pupil_mm": 5, "exit_pupil_mm": -3, "entrance_pupil_diameter_mm": 10}"#;
    let req = format!(r#"{{{off}, "sensor": {{"distance_mm": 22}}, "from_lens_pose": {{}}, "to_lens_pose": {{"tilt_x_deg": 8}}}}"#);
    let (code, _, err) = run(&["homography", "-"], &req);
    assert_ne!(code, 0);
    assert!(err.contains("object_plane"), "{err}");
    let req = format!(r#"{{{off}, "sensor": {{"distance_mm": 22}}, "from_lens_pose": {{}}, "to_lens_pose": {{"tilt_x_deg": 8}}, "object_plane": {{"distance_mm": -1000}}}}"#);
    assert_eq!(ok_json(&["homography", "-"], &req)["depth_independent"], false);
}

#[test]
fn request_from_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("req.json");
    std::fs::write(&p, format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "points_mm": [[0,0,-500]]}}"#)).unwrap();
    let v = ok_json(&["image-points", p.to_str().unwrap()], "");
    assert!(v["image_points_mm"][0][0].as_f64().unwrap().abs() < 1e-12);
}

#[test]
fn bad_requests_name_the_key_and_exit_non_zero() {
    let cases: Vec<(Vec<&str>, String, &str)> = vec![
        (vec!["image-points", "-"], "{not json".into(), "invalid request"),
        (vec!["image-points", "-"], format!(r#"{{{LENS}, "points_mm": [[0,0,-1]]}}"#), "sensor"),
        (vec!["image-points", "-"], r#"{"lens": {"pupil_magnification": 1, "entrance_pupil_mm": 0, "exit_pupil_mm": 0}, "sensor": {"distance_mm": 17}, "points_mm": []}"#.into(), "focal_length_mm"),
        (vec!["image-points", "-"], r#"{"lens": {"focal_length_mm": 0, "entrance_pupil_mm": 0, "exit_pupil_mm": 0}, "sensor": {"distance_mm": 17}, "points_mm": []}"#.into(), "lens.focal_length_mm"),
        (vec!["image-points", "-"], r#"{"lens": {"focal_length_mm": 24, "pupil_magnification": -2, "entrance_pupil_mm": 0, "exit_pupil_mm": 0}, "sensor": {"distance_mm": 17}, "points_mm": []}"#.into(), "lens.pupil_magnification"),
        (vec!["image-points", "-"], r#"{"lens": {"focal_length_mm": 24, "pupil_magnification": 0, "entrance_pupil_mm": 0, "exit_pupil_mm": 0}, "sensor": {"distance_mm": 17}, "points_mm": []}"#.into(), "lens.pupil_magnification"),
        (vec!["image-points", "-"], format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17, "tilt_x_deg": "ten"}}, "points_mm": []}}"#), "sensor.tilt_x_deg"),
        (vec!["image-points", "-"], format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17, "tilt_x_deg": 95}}, "points_mm": []}}"#), "sensor.tilt_x_deg"),
        (vec!["image-points", "-"], format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "points_mm": [[0,0,1e999]]}}"#), "points_mm"),
        (vec!["image-points", "-"], format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "points_mm": [[0,0,0]]}}"#), "points_mm[0]"),
        (vec!["image-points", "-"], format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "points_mm": [], "colour": 1}}"#), "colour"),
        (vec!["focus", "-"], format!(r#"{{{LENS}, "object_plane": {{"distance_mm": -1000}}}}"#), "solve"),
        (vec!["focus", "-"], format!(r#"{{{LENS}, "object_plane": {{"distance_mm": -1000}}, "solve": "both"}}"#), "solve"),
        (vec!["focus", "-"], format!(r#"{{{LENS}, "object_plane": {{"tilt_x_deg": 3}}, "solve": "sensor"}}"#), "distance_mm"),
        (vec!["homography", "-"], format!(r#"{{{LENS}, "sensor": {{"distance_mm": 17}}, "from_lens_pose": {{"rotation": [[1,0,0],[0,1,0],[0,0,-1]]}}, "to_lens_pose": {{}}}}"#), "from_lens_pose.rotation"),
        (vec!["image-points", "/nonexistent/req.json"], String::new(), "/nonexistent/req.json"),
    ];
    for (args, stdin, key) in cases {
        let (code, out, err) = run(&args, &stdin);
        assert_ne!(code, 0, "{args:?} {stdin} should fail");
        assert!(out.trim().is_empty(), "nothing on stdout for an error: {out}");
        assert!(err.contains(key), "error for {stdin:?} should name `{key}`: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
