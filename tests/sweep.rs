//! Tilt sweeps end to end: the `[sweep]` table, the dataset layout and manifest, ground truth
//! against the thin-lens (pupil-lens) blur formula, `--frames` subsets, pivot invariance, and
//! kill-and-resume of the real binary.

use glam::{DMat3, DVec3};
use serde_json::Value;
use std::path::{Path, PathBuf};
use tiltlens::dataset::{mat3_from_rows, read_exr_channels, read_manifest};
use tiltlens::optics::imaging::image_point;
use tiltlens::optics::{LensPose, PupilLens, Rotation, SensorPose};
use tiltlens::output::read_exr_layers;
use tiltlens::scene::description::{build_camera, load_scene_file};
use tiltlens::sweep::{parse_frames, plan_sweep, repivot, run_sweep, sensor_change_homography, SweepOptions};

mod common;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn tiny_scene() -> PathBuf {
    root().join("scenes/tests/tiny_sweep.toml")
}

/// The tiny scene's text with its texture path made absolute and `edit` applied, written to `dir`.
fn tiny_scene_variant(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(tiny_scene()).unwrap();
    let tex = root().join("scenes/examples/checker.png");
    let text = edit(text.replace("../examples/checker.png", &tex.display().to_string()));
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn quiet() -> SweepOptions {
    SweepOptions { quiet: true, ..Default::default() }
}

fn rows(v: &Value) -> [[f64; 3]; 3] {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = v[i][j].as_f64().unwrap();
        }
    }
    r
}

#[test]
fn parse_frames_ranges() {
    assert_eq!(parse_frames("0..13").unwrap(), (0, 13));
    assert_eq!(parse_frames("4").unwrap(), (4, 5));
    assert_eq!(parse_frames(" 2 .. 3 ").unwrap(), (2, 3));
    assert!(parse_frames("3..3").is_err());
    assert!(parse_frames("a..b").is_err());
    assert!(parse_frames("5..2").is_err());
}

#[test]
fn tiny_sweep_end_to_end() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let report = run_sweep(&tiny_scene(), &out, &quiet()).unwrap();
    assert_eq!(report.frames_rendered, vec![0, 1, 2]);
    assert!(report.complete && report.pinhole_rendered);

    let text = std::fs::read_to_string(out.join("manifest.json")).unwrap();
    let m: Value = serde_json::from_str(&text).unwrap();
    for key in ["software", "scene", "camera", "render", "pixel_mapping", "sweep", "reference", "registration", "frames", "reference_pinhole", "ground_truth"] {
        assert!(!m[key].is_null(), "manifest key {key} missing");
    }
    assert_eq!(m["software"]["name"], "tiltlens");
    assert_eq!(m["software"]["version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(m["registration"]["homography_exact"], true, "default pivot is the entrance pupil");
    assert_eq!(m["reference"]["frame"], 1);
    assert_eq!(m["sweep"]["values"], serde_json::json!([-4.0, 0.0, 4.0]));

    // The pixel matrix maps the sensor pivot ({I} origin) to the image centre.
    let (w, h) = (m["pixel_mapping"]["width_px"].as_u64().unwrap() as u32, m["pixel_mapping"]["height_px"].as_u64().unwrap() as u32);
    assert_eq!((w, h), (48, 36));
    let p = mat3_from_rows(&rows(&m["pixel_mapping"]["pixel_from_sensor"]));
    let c = p * DVec3::new(0.0, 0.0, 1.0);
    assert!((c.x / c.z - 24.0).abs() < 1e-12 && (c.y / c.z - 18.0).abs() < 1e-12, "{c:?}");
    // +x_I runs to smaller columns, +y_I to larger rows (upright images).
    let q = p * DVec3::new(0.1, 0.1, 1.0);
    assert!((q.x - 23.0).abs() < 1e-9 && (q.y - 19.0).abs() < 1e-9, "{q:?}");

    // The manifest's homographies, checked independently of the code that wrote them: project
    // object points at many depths with each frame's camera by Eq. 12 written out here (chief
    // ray through the entrance pupil, leaving the exit pupil with its slope divided by m_p,
    // intersected with the sensor plane), convert {I} → pixels by the conventions (column grows
    // with −x_I, row with +y_I, the pivot at the centre), and require `to_reference_px` to carry
    // each frame pixel onto the reference frame's pixel of the same object point. Pivot at the
    // entrance pupil: exact at every depth, so the bound is f64 rounding (measured 2.6e-14 px
    // on the 48 x 36 grid, depths 0.2–20 m; 1e-11 px leaves a factor ≈ 400), while the same check with the pivot
    // 5 mm off the pupil misses by whole pixels (see `pivot_choice_does_not_move_the_untilted_camera`
    // and tests/registration.rs).
    let cam = &m["camera"]["lens"];
    let num = |v: &Value| v.as_f64().unwrap();
    let (de, dhe, mp) = (num(&cam["entrance_pupil_mm"]), num(&cam["exit_pupil_mm"]), num(&cam["pupil_magnification"]));
    let pitch = num(&m["pixel_mapping"]["pixel_pitch_mm"]);
    let cols = |r: [[f64; 3]; 3]| DMat3::from_cols(DVec3::new(r[0][0], r[1][0], r[2][0]), DVec3::new(r[0][1], r[1][1], r[2][1]), DVec3::new(r[0][2], r[1][2], r[2][2]));
    // Eq. 12 → (pixel col, row) and the {I} point (mm) of object point x ({C}).
    let project = |lens_rot: DMat3, sensor_mm: f64, sensor_rot: DMat3, x: DVec3| -> ((f64, f64), (f64, f64)) {
        let v = lens_rot.transpose() * x - DVec3::new(0.0, 0.0, de);
        let dir = lens_rot * DVec3::new(v.x / (mp * v.z), v.y / (mp * v.z), 1.0);
        let (o, t, n) = (lens_rot * DVec3::new(0.0, 0.0, dhe), DVec3::new(0.0, 0.0, sensor_mm), sensor_rot.z_axis);
        let p = o + dir * ((t - o).dot(n) / dir.dot(n));
        let (xi, yi) = ((p - t).dot(sensor_rot.x_axis), (p - t).dot(sensor_rot.y_axis));
        ((0.5 * w as f64 - xi / pitch, 0.5 * h as f64 + yi / pitch), (xi, yi))
    };
    let apply = |hm: &DMat3, (a, b): (f64, f64)| {
        let q = *hm * DVec3::new(a, b, 1.0);
        (q.x / q.z, q.y / q.z)
    };
    let rsp = &m["reference"]["sensor_pose"];
    let ref_sensor = (num(&rsp["distance_mm"]), cols(rows(&rsp["rotation"])));
    let ref_lens = cols(rows(&m["reference"]["lens_pose"]["rotation"]));
    let frames = m["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 3);
    let mut rng = common::Rng::new(5);
    let mut worst_px = 0.0f64;
    for f in frames {
        let sp = &f["sensor_pose"];
        let (s_mm, s_rot) = (num(&sp["distance_mm"]), cols(rows(&sp["rotation"])));
        let l_rot = cols(rows(&f["lens_pose"]["rotation"]));
        // The tilt is about x: tilt_x equals the swept angle.
        assert!((f["lens_pose"]["tilt_x_deg"].as_f64().unwrap() - f["value"].as_f64().unwrap()).abs() < 1e-9);
        let hp = mat3_from_rows(&rows(&f["homography"]["to_reference_px"]));
        let hm = mat3_from_rows(&rows(&f["homography"]["to_reference_mm"]));
        for _ in 0..200 {
            // Depths 200 mm to 20 m, inside the 4.8 x 3.6 mm sensor's field (≈ ±5.5° x ±4°).
            let z = -rng.range(200.0, 20000.0);
            let x = DVec3::new(rng.range(-0.09, 0.09) * -z, rng.range(-0.065, 0.065) * -z, z);
            let (fpx, fmm) = project(l_rot, s_mm, s_rot, x);
            let (rpx, rmm) = project(ref_lens, ref_sensor.0, ref_sensor.1, x);
            let (gx, gy) = apply(&hp, fpx);
            let e = (gx - rpx.0).hypot(gy - rpx.1);
            worst_px = worst_px.max(e);
            assert!(e < 1e-11, "frame {}: point {x:?} maps to ({gx}, {gy}), the reference sees it at {rpx:?} ({e:e} px)", f["index"]);
            let (gx, gy) = apply(&hm, fmm);
            assert!((gx - rmm.0).hypot(gy - rmm.1) < 1e-11 * pitch, "frame {}: mm homography misses by {:e} mm", f["index"], (gx - rmm.0).hypot(gy - rmm.1));
        }
        assert_eq!(f["homography"]["exact"], true);
        assert_eq!(f["complete"], true);
        assert_eq!(f["spp"], 4);
        // Files: the EXR reads back with RGB, depth and variance; PNG and sidecar exist.
        let exr = read_exr_layers(&out.join(f["files"]["exr"].as_str().unwrap())).unwrap();
        assert_eq!((exr.rgb.width, exr.rgb.height), (w, h));
        assert!(exr.depth.is_some() && exr.variance.is_some());
        assert!(out.join(f["files"]["png"].as_str().unwrap()).is_file());
        assert!(out.join(f["files"]["json"].as_str().unwrap()).is_file());
        assert!(out.join(f["files"]["ground_truth"].as_str().unwrap()).is_file());
    }
    println!("manifest homographies vs Eq. 12 written out: worst {worst_px:.2e} px");
    assert!(out.join("reference_pinhole.exr").is_file() && out.join("reference_pinhole.png").is_file());
    assert!(out.join("contact_sheet.png").is_file());
    // No temporary files left anywhere.
    for sub in ["", "frames", "ground_truth"] {
        for e in std::fs::read_dir(out.join(sub)).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().to_string();
            assert!(!n.contains(".tmp-"), "leftover temporary {n}");
        }
    }

    // Ground truth of the untilted reference pose vs the pupil-lens blur formula.
    // Pupil lens (paper Eq. 13): −1/(m_p u) + m_p/û = 1/f, u from the entrance pupil (< 0), û from
    // the exit pupil, so û = f m_p² u / (m_p u + f). The exit pupil (diameter m_p·D) is the base of
    // the image-side cone converging on the conjugate point at û; an untilted sensor at v_s from
    // the exit pupil is parallel to it and cuts a circle of diameter m_p D |û − v_s| / û —
    // the same for every point of a fronto-parallel plane.
    let (f_mm, mp, de, dhe, d_ep) = (24.0, 1.5, 10.0, 4.0, 8.0); // the scene file's lens
    let uhat = |dist_from_reference: f64| {
        let u = -dist_from_reference - de;
        f_mm * mp * mp * u / (mp * u + f_mm)
    };
    let v_s = uhat(1000.0); // focus_mm = 1000, no defocus
    assert!((sensor_distance_from_exit(&m) - v_s).abs() < 1e-9, "sensor at {} from the exit pupil, expected {v_s}", sensor_distance_from_exit(&m));
    let coc_400_px = mp * d_ep * (uhat(400.0) - v_s).abs() / uhat(400.0) / 0.1;
    let gt = read_exr_channels(&out.join("ground_truth/reference.exr")).unwrap();
    let (z, coc) = (gt.get("Z").unwrap(), gt.get("coc_px").unwrap());
    let (mut n_far, mut n_near, mut worst_far, mut worst_near) = (0, 0, 0.0f64, 0.0f64);
    for (d, c) in z.iter().zip(coc) {
        let (d, c) = (*d as f64, *c as f64);
        if d < 0.0 {
            assert_eq!(c, -1.0, "misses carry the sentinel in both channels");
            continue;
        }
        // Chief rays start at the entrance pupil (10 mm behind the reference point): the planes
        // are 1010 and 410 mm away along the axis, a little more off axis (FOV < 8°).
        if (1010.0..1010.0 * 1.01).contains(&d) {
            n_far += 1;
            worst_far = worst_far.max(c);
        } else if (410.0..410.0 * 1.01).contains(&d) {
            n_near += 1;
            worst_near = worst_near.max((c - coc_400_px).abs() / coc_400_px);
        } else {
            panic!("depth {d} is on neither plane");
        }
    }
    println!("in-focus plane: {n_far} px, max CoC {worst_far:.2e} px; plane at 400 mm: {n_near} px, CoC {coc_400_px:.4} px expected, worst relative error {worst_near:.2e}");
    assert!(n_far > 200 && n_near > 100);
    // In focus: the cone's apex lies on the sensor, up to f32/f64 rounding.
    assert!(worst_far < 1e-3, "in-focus CoC {worst_far}");
    // 32 rim points include antipodal pairs, so the farthest pair is the exact diameter; the
    // tolerance covers f32 storage.
    assert!(worst_near < 1e-5, "defocused CoC relative error {worst_near}");
    let _ = dhe;

    // A re-run renders nothing and keeps every file.
    let again = run_sweep(&tiny_scene(), &out, &quiet()).unwrap();
    assert!(again.frames_rendered.is_empty() && !again.pinhole_rendered && again.ground_truth_written.is_empty());
    assert_eq!(again.frames_skipped, vec![0, 1, 2]);

    // The contact sheet of a run that rendered its frames is made from the images in memory; a
    // run that rendered none reads the frames back from their EXRs: the two must be the same.
    let sheet = out.join("contact_sheet.png");
    let from_memory = std::fs::read(&sheet).unwrap();
    std::fs::remove_file(&sheet).unwrap();
    let read_back = run_sweep(&tiny_scene(), &out, &quiet()).unwrap();
    assert!(read_back.frames_rendered.is_empty() && read_back.contact_sheet.is_some());
    assert!(std::fs::read(&sheet).unwrap() == from_memory, "contact sheet from the EXRs differs from the one made in memory");
}

/// v_s: the sensor pivot's distance from the exit pupil, from the manifest.
fn sensor_distance_from_exit(m: &Value) -> f64 {
    m["reference"]["sensor_pose"]["distance_mm"].as_f64().unwrap() - m["camera"]["lens"]["exit_pupil_mm"].as_f64().unwrap()
}

#[test]
fn frames_subset_renders_only_those() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ds");
    let opts = SweepOptions { frames: Some((1, 2)), ..quiet() };
    let r = run_sweep(&tiny_scene(), &out, &opts).unwrap();
    assert_eq!(r.frames_rendered, vec![1]);
    assert!(!r.pinhole_rendered, "the pinhole belongs to the run that owns frame 0");
    assert!(!r.complete);
    let names: Vec<String> = std::fs::read_dir(out.join("frames")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().to_string()).collect();
    let mut exrs: Vec<&String> = names.iter().filter(|n| n.ends_with(".exr")).collect();
    exrs.sort();
    assert_eq!(exrs, vec!["frame_001.exr"]);
    let m = read_manifest(&out.join("manifest.json")).unwrap();
    assert_eq!(m.frames.iter().map(|f| f.complete).collect::<Vec<_>>(), vec![false, true, false]);
    assert!(!m.complete && m.contact_sheet.is_none());
    // Out-of-range subsets are refused.
    assert!(run_sweep(&tiny_scene(), &out, &SweepOptions { frames: Some((2, 9)), ..quiet() }).is_err());
    // The rest, then everything is complete, frame 1 untouched.
    let before = std::fs::metadata(out.join("frames/frame_001.exr")).unwrap().modified().unwrap();
    let r = run_sweep(&tiny_scene(), &out, &quiet()).unwrap();
    assert_eq!(r.frames_rendered, vec![0, 2]);
    assert!(r.complete);
    assert_eq!(std::fs::metadata(out.join("frames/frame_001.exr")).unwrap().modified().unwrap(), before);
}

#[test]
fn pivot_choice_does_not_move_the_untilted_camera() {
    let loaded = load_scene_file(&tiny_scene()).unwrap();
    let a = &loaded.camera_desc;
    let b = repivot(a, a.pivot_from_reference_mm + 5.0);
    assert!((b.lens.entrance_pupil_mm + 5.0).abs() < 1e-12);
    let (ca, cb) = (build_camera(a).unwrap(), build_camera(&b).unwrap());
    let mut rng = common::Rng::new(7);
    for _ in 0..200 {
        let (col, row, u, v) = (rng.range(0.0, 48.0), rng.range(0.0, 36.0), rng.f64(), rng.f64());
        let (ra, rb) = (ca.generate_ray(col, row, u, v).unwrap(), cb.generate_ray(col, row, u, v).unwrap());
        assert!((ra.origin - rb.origin).length() < 1e-9, "{:?} vs {:?}", ra.origin, rb.origin);
        assert!((ra.direction - rb.direction).length() < 1e-12);
        assert!((ra.weight - rb.weight).abs() < 1e-12 * ra.weight.max(1.0));
    }

    // Rendered: the untilted frame is the same image for both pivots (same samples, same rays up
    // to rounding); the tilted frames differ (the pupils move differently).
    let dir = tempfile::tempdir().unwrap();
    let s5 = tiny_scene_variant(dir.path(), "pivot5.toml", |t| t.replace("ground_truth = true", "ground_truth = true\npivot = { offset_mm = 5.0 }"));
    let (o0, o5) = (dir.path().join("p0"), dir.path().join("p5"));
    run_sweep(&tiny_scene(), &o0, &quiet()).unwrap();
    let r5 = run_sweep(&s5, &o5, &quiet()).unwrap();
    let m5 = read_manifest(&o5.join("manifest.json")).unwrap();
    assert!((m5.sweep.pivot_from_entrance_pupil_mm - 5.0).abs() < 1e-12);
    assert!(!m5.registration.homography_exact && m5.registration.registration_plane.is_some());
    assert!(r5.complete);
    let diff = |k: &str| {
        let a = read_exr_layers(&o0.join(k)).unwrap().rgb;
        let b = read_exr_layers(&o5.join(k)).unwrap().rgb;
        let (mut s, mut mx) = (0.0f64, 0.0f64);
        for (p, q) in a.data.iter().zip(&b.data) {
            for c in 0..3 {
                let d = (p[c] - q[c]).abs() as f64;
                s += d;
                mx = mx.max(d);
            }
        }
        (s / (3 * a.data.len()) as f64, mx)
    };
    let (mean1, max1) = diff("frames/frame_001.exr");
    let (mean0, _) = diff("frames/frame_000.exr");
    println!("untilted frame, pivot 0 vs 5 mm: mean |Δ| {mean1:.2e}, max {max1:.2e}; tilted -4°: mean |Δ| {mean0:.2e}");
    // Identical rays up to ~1e-12 mm: only a sample landing exactly on a texel or edge boundary
    // could differ, so the images agree to float precision.
    assert!(max1 < 1e-4, "untilted frame changed with the pivot: max {max1}");
    assert!(mean0 > 100.0 * mean1.max(1e-7), "tilted frames should differ between pivots");
}

#[test]
fn sensor_change_homography_matches_eq12() {
    let mut rng = common::Rng::new(11);
    for _ in 0..50 {
        let lens = PupilLens::new(rng.range(15.0, 60.0), rng.range(0.5, 2.5), rng.range(-10.0, 10.0), rng.range(-10.0, 10.0), 5.0).unwrap();
        let pose = LensPose { rotation: Rotation::from_tilts_deg(rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)).unwrap() };
        let z = lens.exit_pupil_mm + lens.pupil_magnification * lens.focal_length_mm + rng.range(0.5, 5.0);
        let from = SensorPose::new(z, Rotation::from_tilts_deg(rng.range(-15.0, 15.0), rng.range(-15.0, 15.0)).unwrap()).unwrap();
        let to = SensorPose::new(z + rng.range(-1.0, 1.0), Rotation::from_tilts_deg(rng.range(-15.0, 15.0), rng.range(-15.0, 15.0)).unwrap()).unwrap();
        let h = sensor_change_homography(&lens, &pose, &from, &to).unwrap();
        assert!(h.depth_independent);
        for _ in 0..10 {
            let x = DVec3::new(rng.range(-300.0, 300.0), rng.range(-300.0, 300.0), -rng.range(200.0, 5000.0));
            let a = image_point(&lens, &pose, &from, x).unwrap();
            let b = image_point(&lens, &pose, &to, x).unwrap();
            let (hx, hy) = h.apply(a.x, a.y).unwrap();
            assert!((hx - b.x).abs() < 1e-9 && (hy - b.y).abs() < 1e-9, "{hx},{hy} vs {b:?}");
        }
    }
}

#[test]
fn sensor_sweeps_plan_with_exact_homographies() {
    let dir = tempfile::tempdir().unwrap();
    let dist = tiny_scene_variant(dir.path(), "dist.toml", |t| {
        t.replace("kind = \"lens_tilt\"\naxis = \"x\"\nangles_deg = [-4.0, 0.0, 4.0]", "kind = \"sensor_distance\"\noffsets_mm = { from = -0.2, to = 0.2, count = 5 }")
    });
    let loaded = load_scene_file(&dist).unwrap();
    let plan = plan_sweep(&loaded, &quiet()).unwrap();
    assert_eq!(plan.spec.values.len(), 5);
    assert!((plan.spec.values[1] + 0.1).abs() < 1e-12);
    assert!(plan.homographies.iter().all(|h| h.depth_independent));
    assert!((plan.frames[4].sensor_distance_mm - plan.base.sensor_distance_mm - 0.2).abs() < 1e-12);
    // Untilted lens and sensor: a pure scaling about the axis by v_ref / v_frame.
    let v = |k: usize| plan.frames[k].sensor_distance_mm - plan.base.lens.exit_pupil_mm;
    let h0 = plan.homographies[0].h_mm;
    assert!((h0.x_axis.x - v(2) / v(0)).abs() < 1e-12 && h0.z_axis.x.abs() < 1e-12 && h0.x_axis.z.abs() < 1e-15);

    let tilt = tiny_scene_variant(dir.path(), "stilt.toml", |t| t.replace("kind = \"lens_tilt\"\naxis = \"x\"", "kind = \"sensor_tilt\"\ntilt_direction = [1.0, 1.0]"));
    let plan = plan_sweep(&load_scene_file(&tilt).unwrap(), &quiet()).unwrap();
    let n = plan.frames[2].sensor_pose.rotation;
    // The normal turned towards (1, 1)/√2 by 4°.
    let s = 4f64.to_radians().sin() / 2f64.sqrt();
    assert!((n[0][2] - s).abs() < 1e-12 && (n[1][2] - s).abs() < 1e-12, "{n:?}");
    assert!(plan.homographies.iter().all(|h| h.depth_independent));
}

#[test]
fn sweep_table_errors_name_the_key_and_file() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("unknown_key", "pinhole_reference = true", "pinhole_reference = true\nbogus_key = 1", "bogus_key"),
        ("offsets_in_tilt", "pinhole_reference = true", "pinhole_reference = true\noffsets_mm = [0.0]", "sweep.offsets_mm"),
        ("bad_count", "angles_deg = [-4.0, 0.0, 4.0]", "angles_deg = { from = -1.0, to = 1.0, count = 0 }", "sweep.angles_deg.count"),
        ("bad_angle", "angles_deg = [-4.0, 0.0, 4.0]", "angles_deg = [0.0, 95.0]", "sweep.angles_deg[1]"),
        ("both_axes", "axis = \"x\"", "axis = \"x\"\ntilt_direction = [1.0, 0.0]", "sweep.tilt_direction"),
        ("bad_pivot", "pinhole_reference = true", "pinhole_reference = true\npivot = \"middle\"", "sweep.pivot"),
    ];
    for (name, from, to, key) in cases {
        let p = tiny_scene_variant(dir.path(), &format!("{name}.toml"), |t| t.replace(from, to));
        let loaded = load_scene_file(&p).unwrap();
        let e = plan_sweep(&loaded, &quiet()).err().unwrap_or_else(|| panic!("{name}: accepted"));
        let msg = e.to_string();
        assert!(msg.contains(key) && msg.contains(&format!("{name}.toml")), "{name}: {msg}");
    }
    // A scene without [sweep].
    let p = tiny_scene_variant(dir.path(), "nosweep.toml", |t| t.split("[sweep]").next().unwrap().to_string());
    let e = run_sweep(&p, &dir.path().join("x"), &quiet()).err().unwrap();
    assert!(e.to_string().contains("sweep"), "{e}");
}

/// Kill the real binary (SIGKILL) once the first frame is on disk, check nothing corrupt is left,
/// re-run, and check the complete frames were not rendered again.
#[test]
fn kill_and_resume_binary() {
    use std::os::unix::fs::MetadataExt;
    let dir = tempfile::tempdir().unwrap();
    // Slow enough frames (~0.2–1 s each) that the kill lands mid-sweep.
    let scene = tiny_scene_variant(dir.path(), "slow.toml", |t| {
        t.replace("width_px = 48", "width_px = 192")
            .replace("height_px = 36", "height_px = 144")
            .replace("pixel_pitch_mm = 0.1", "pixel_pitch_mm = 0.025")
            .replace("spp = 4", "spp = 64")
            .replace("angles_deg = [-4.0, 0.0, 4.0]", "angles_deg = { from = -4.0, to = 4.0, count = 6 }")
    });
    let out = dir.path().join("ds");
    let exe = env!("CARGO_BIN_EXE_tiltlens");
    let mut child = std::process::Command::new(exe)
        .args(["sweep", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let frames = out.join("frames");
    let t0 = std::time::Instant::now();
    loop {
        let first = frames.join("frame_000.exr");
        if first.is_file() {
            break;
        }
        if let Some(st) = child.try_wait().unwrap() {
            panic!("tiltlens sweep exited early ({st}) before writing a frame");
        }
        assert!(t0.elapsed().as_secs() < 120, "no frame after 120 s");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();

    let list = |ext: &str| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&frames).unwrap().map(|e| e.unwrap().path()).filter(|p| p.to_string_lossy().ends_with(ext)).collect();
        v.sort();
        v
    };
    let done = list(".exr");
    println!("after SIGKILL: {} complete frame EXRs: {:?}", done.len(), done.iter().map(|p| p.file_name().unwrap().to_owned()).collect::<Vec<_>>());
    assert!(!done.is_empty() && done.len() < 6, "kill should land mid-sweep ({} frames)", done.len());
    // Every EXR present reads back completely.
    let mut stamps = Vec::new();
    for p in &done {
        let l = read_exr_layers(p).unwrap_or_else(|e| panic!("{} is corrupt: {e}", p.display()));
        assert_eq!((l.rgb.width, l.rgb.height), (192, 144));
        let md = std::fs::metadata(p).unwrap();
        stamps.push((p.clone(), md.ino(), md.modified().unwrap()));
    }

    let st = std::process::Command::new(exe)
        .args(["sweep", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quiet"])
        .stdout(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    assert_eq!(list(".exr").len(), 6);
    for (p, ino, mtime) in &stamps {
        let md = std::fs::metadata(p).unwrap();
        assert_eq!((md.ino(), md.modified().unwrap()), (*ino, *mtime), "{} was rendered again", p.display());
    }
    // No temporaries survive the re-run, and the manifest says complete.
    for sub in ["frames", "ground_truth"] {
        for e in std::fs::read_dir(out.join(sub)).unwrap() {
            let n = e.unwrap().file_name().to_string_lossy().to_string();
            assert!(!n.contains(".tmp-"), "leftover temporary {n}");
        }
    }
    let m = read_manifest(&out.join("manifest.json")).unwrap();
    assert!(m.complete && m.frames.iter().all(|f| f.complete));
}
