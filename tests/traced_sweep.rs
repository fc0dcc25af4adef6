//! Ground truth and registration of traced sweeps (`[camera.optics] model = "traced"`,
//! src/sweep/traced_truth.rs; issue 11 items 3 and 7).
//!
//! - (a) The paper's ideal-surface lens (`scenes/lenses/paper_f24_mp1.toml`) is an exact
//!   collineation with exactly the paraxial pupils, so its traced ground truth (real chief-ray
//!   depth, traced spot extent) and traced homography must equal the pupil model's, frame by
//!   frame, lens and sensor tilted, pivot off the entrance pupil (a depth-dependent homography).
//! - (b) The double Gauss (`scenes/lenses/dgauss_50mm.dat`): along the meridional row, the depth
//!   and the blur of the traced ground truth are compared with an independent forward trace
//!   from the object side (the object point whose chief ray, aimed from the object through the
//!   stop centre with `Tracer::aim_at_stop`, lands on the pixel centre; its spot from rays aimed
//!   at a grid of stop points, every aperture clipping, weighted by the object-space solid angle
//!   each stands for, and the rim found by bisection in stop coordinates). The ground truth aims
//!   from the image side and tabulates the spot on the entrance-pupil plane, so the two share
//!   only the surface models. The differences from the pupil model's ground truth must have the
//!   sign and size the forward trace predicts. The interpolation errors of the chief-ray lattice
//!   and the blur table are measured against exact aiming / a dense reference and printed.
//! - (c) A tiny traced sweep writes the traced layers, the homography fits, and fuses.
//!
//! Bounds are measured values x a stated margin (see each); nothing here is statistical.

use glam::{DVec2, DVec3};
use std::path::{Path, PathBuf};
use tiltlens::accel::Accel;
use tiltlens::camera::desc::CameraDesc;
use tiltlens::dataset::{read_exr_channels, read_manifest};
use tiltlens::prescription::trace::{intersect_sensor, Clipping, LensPlacement, Tracer};
use tiltlens::prescription::{analyse, load_prescription};
use tiltlens::psf::CameraModel;
use tiltlens::scene::description::{load_scene_file, LoadedScene};
use tiltlens::sweep::traced_truth::{blur_interpolation_error, chief_interpolation_error};
use tiltlens::sweep::{ground_truth, plan_sweep, run_sweep, FuseOptions, SweepOptions};

fn lens_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/lenses").join(name)
}

fn load(dir: &Path, name: &str, text: &str) -> LoadedScene {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    load_scene_file(&p).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn with_model(d: &CameraDesc, m: CameraModel) -> CameraDesc {
    let mut d = d.clone();
    d.optics.model = m;
    d
}

// ---------------------------------------------------------------------------------------------
// (a) The ideal-surface lens.

/// Planes at 600, 1000 and 2000 mm (from the first surface) over a white sky, the paper lens
/// tilted 5°/−3° about a pivot 5 mm off its entrance pupil, the sensor tilted 3°/2°; a lens-tilt
/// sweep of three frames.
fn paper_scene(model: &str) -> String {
    let mut s = String::from("[environment]\nradiance = [1.0, 1.0, 1.0]\n\n");
    for (z, x, y, size) in [(-600.0, -40.0, 20.0, 60.0), (-1000.0, 40.0, -30.0, 120.0), (-2000.0, 0.0, 0.0, 600.0)] {
        s += &format!("[[quad]]\ncenter_mm = [{x:?}, {y:?}, {z:?}]\nsize_mm = [{size:?}, {size:?}]\nnormal = [0, 0, 1]\nbase_color = [0.5, 0.5, 0.5]\n\n");
    }
    s += &format!(
        r#"[camera.lens]
prescription = {:?}
pivot = {{ offset_mm = 5.0 }}
tilt_x_deg = 5.0
tilt_y_deg = -3.0
[camera.optics]
model = "{model}"
[camera.sensor]
focus_mm = 1000.0
tilt_x_deg = 3.0
tilt_y_deg = 2.0
pixel_pitch_mm = 0.09
width_px = 96
height_px = 64
[render]
spp = 2
max_depth = 1
[sweep]
kind = "lens_tilt"
axis = "x"
angles_deg = [-6.0, 0.0, 6.0]
reference_deg = 0.0
pinhole_reference = false
ground_truth = true
"#,
        lens_path("paper_f24_mp1.toml").display().to_string()
    );
    s
}

/// Ideal lens: traced ground truth = the pupil model's, every frame of the sweep.
/// - Depth: both are f32 BVH hits along lines that agree to rounding (tests/traced_camera.rs:
///   1e-14 relative), measured max relative difference 0 on every hit pixel; asserted 1e-5 (the
///   f32 rounding of a hit distance is 6e-8 relative: margin for origins differing in the last
///   bits), with at most 0.5 % of pixels allowed to switch between hit and miss (edges, where
///   the f32 ray grazes a quad's border; measured 0).
/// - CoC: both are the extent of the same ellipse, the pupil model from 32 rim points (up to
///   0.5 % short), the traced spot from 64 refined rim points + a 20² grid, tabulated and
///   interpolated; measured max |difference| 0.052 px (near focus, coc < 1 px) and 0.080 %
///   where coc > 1 px; asserted 2 % + 0.05 px per pixel (the sum is about 1.3x the worst
///   near-focus pixel, 25x the relative figure).
/// - Homography: the fit to traced points equals the pupil model's map (measured max element
///   difference ~1e-13 relative; asserted 1e-9), its residual is rounding (asserted 1e-9 px).
#[test]
fn ideal_lens_traced_ground_truth_and_homography_equal_the_pupil_model() {
    let dir = tempfile::tempdir().unwrap();
    let lt = load(dir.path(), "t.toml", &paper_scene("traced"));
    let lp = load(dir.path(), "p.toml", &paper_scene("pupil"));
    let (pt, pp) = (plan_sweep(&lt, &SweepOptions::default()).unwrap(), plan_sweep(&lp, &SweepOptions::default()).unwrap());
    let accel = Accel::build(&lt.scene).unwrap();
    for k in 0..pt.frames.len() {
        let gt = ground_truth(&pt.frames[k], &lt.scene, &accel).unwrap();
        let gp = ground_truth(&with_model(&pt.frames[k], CameraModel::Pupil), &lt.scene, &accel).unwrap();
        assert!(gt.traced.is_some() && gp.traced.is_none());
        let info = &gt.traced.as_ref().unwrap().info;
        assert_eq!((info.no_chief_ray_pixels, info.chief_ray_vignetted_pixels, info.blur_nan_pixels), (0, 0, 0), "frame {k}");
        let (mut max_rel, mut switched, mut hits) = (0.0f64, 0usize, 0usize);
        let (mut max_dcoc, mut max_rcoc, mut worst) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..gt.depth_mm.len() {
            let (a, b) = (gt.depth_mm[i], gp.depth_mm[i]);
            if a.is_finite() != b.is_finite() {
                switched += 1;
                continue;
            }
            if !a.is_finite() {
                assert_eq!((gt.coc_px[i], gp.coc_px[i]), (-1.0, -1.0));
                continue;
            }
            hits += 1;
            max_rel = max_rel.max(((a - b) / b).abs() as f64);
            let (c, p) = (gt.coc_px[i] as f64, gp.coc_px[i] as f64);
            let d = (c - p).abs();
            max_dcoc = max_dcoc.max(d);
            if p > 1.0 {
                max_rcoc = max_rcoc.max(d / p);
            }
            if d / (0.02 * p + 0.05) > worst && std::env::var("TRACED_SWEEP_DEBUG").is_ok() {
                println!("  worse: pixel {} ({}, {}), Z {a}, traced {c:.4}, pupil {p:.4}", i, i % 96, i / 96);
            }
            worst = worst.max(d / (0.02 * p + 0.05));
        }
        println!("frame {k}: {hits} hit pixels, depth max rel diff {max_rel:.2e}, {switched} hit/miss switches, coc max |traced - pupil| {max_dcoc:.4} px (max rel {:.3} % where > 1 px)", 100.0 * max_rcoc);
        assert!(hits > 3000, "frame {k}: {hits}");
        assert!(max_rel <= 1e-5, "frame {k}: depth rel {max_rel:e}");
        assert!(switched * 200 <= gt.depth_mm.len(), "frame {k}: {switched} hit/miss switches");
        assert!(worst <= 1.0, "frame {k}: coc differs beyond 2 % + 0.05 px (worst {worst:.2} of the bound)");
        // The homography.
        let (ht, hp) = (pt.homographies[k].h_mm, pp.homographies[k].h_mm);
        let scale = hp.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let diff = (ht - hp).to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs())) / scale;
        println!("frame {k}: homography max |traced - pupil| / max |H| = {diff:.2e}, fit {:?}", pt.traced_fits[k].map(|f| (f.points, f.rms_residual_px, f.max_residual_px)));
        assert!(diff <= 1e-9, "frame {k}: {diff:e}");
        if k != 1 {
            let f = pt.traced_fits[k].expect("a traced fit for a tilted frame");
            assert!(f.points == 17 * 13 && f.max_residual_px <= 1e-9, "{f:?}");
            assert!(f.max_difference_from_pupil_model_px <= 1e-9, "{f:?}");
            assert!(!pp.homographies[k].depth_independent && !pt.homographies[k].depth_independent);
        } else {
            assert!(pt.traced_fits[k].is_none(), "the reference pose maps by the identity");
        }
    }
}

// ---------------------------------------------------------------------------------------------
// (b) The double Gauss against an independent forward trace.

const DG_W: u32 = 601;
const DG_H: u32 = 15;
const DG_PITCH_MM: f64 = 0.05;
/// The plane, mm in front of the first surface; the sensor focuses 1000 mm.
const DG_PLANE_MM: f64 = 1500.0;

fn dgauss_scene(model: &str) -> String {
    format!(
        r#"[environment]
radiance = [0.0, 0.0, 0.0]
[[quad]]
center_mm = [0.0, 0.0, {:?}]
size_mm = [4000.0, 4000.0]
normal = [0, 0, 1]
base_color = [0.5, 0.5, 0.5]
[camera.lens]
prescription = {:?}
[camera.optics]
model = "{model}"
[camera.sensor]
focus_mm = 1000.0
pixel_pitch_mm = {DG_PITCH_MM:?}
width_px = {DG_W}
height_px = {DG_H}
[render]
spp = 2
max_depth = 1
"#,
        -DG_PLANE_MM,
        lens_path("dgauss_50mm.dat").display().to_string()
    )
}

/// What the independent forward trace predicts for a pixel centre on the meridional row.
struct Forward {
    depth_mm: f64,
    extent_px: f64,
    rms_px: f64,
}

/// The forward-trace prediction (module docs) for pixel column `col` of the middle row.
fn forward(desc: &CameraDesc, col: f64) -> Forward {
    let rx = load_prescription(desc.prescription.as_ref().unwrap()).unwrap();
    let an = analyse(&rx).unwrap();
    let tracer = Tracer::new(&rx).unwrap().with_stop_scaled(desc.lens.entrance_pupil_diameter_mm / an.entrance_pupil_diameter_mm).unwrap();
    let rot = desc.optics_lens_pose().unwrap().rotation;
    let placement = LensPlacement::new(rot, desc.pivot_from_reference_mm);
    let sensor = desc.optics_sensor_pose().unwrap();
    let target = desc.grid.sensor_from_pixel(col, DG_H as f64 / 2.0);
    assert!(target.y.abs() < 1e-12);
    // The plane in {C}: world z = −DG_PLANE_MM, {C} = world shifted by the pivot.
    let z_c = -DG_PLANE_MM - desc.pivot_from_reference_mm;
    let image_x = |x: f64| intersect_sensor(&tracer.chief_ray(&placement, DVec3::new(x, 0.0, z_c)).unwrap(), &sensor).unwrap().x;
    // Secant on the object height (the paraxial guess from the magnification).
    let m = image_x(1.0) - image_x(0.0);
    let (mut x0, mut x1) = (target.x / m, target.x / m * 1.001 + 1e-3);
    let (mut f0, mut f1) = (image_x(x0) - target.x, image_x(x1) - target.x);
    for _ in 0..50 {
        if f1.abs() < 1e-12 || f1 == f0 {
            break;
        }
        let x2 = x1 - f1 * (x1 - x0) / (f1 - f0);
        (x0, f0) = (x1, f1);
        x1 = x2;
        f1 = image_x(x1) - target.x;
    }
    assert!(f1.abs() < 1e-9, "aiming the object point: {f1:e}");
    let object = DVec3::new(x1, 0.0, z_c);
    let launch = tracer.aim_at_stop(&placement, object, DVec2::ZERO).unwrap();
    let n = rot.axis();
    let ep = placement.axis_point(an.entrance_pupil_mm);
    let depth_mm = (n.dot(ep - object) / n.dot(launch.direction)).abs();
    // The spot: a 64² stop grid, solid-angle weights, and the rim by bisection (48 azimuths).
    let a = tracer.stop_semi_diameter_mm();
    let land = |p: DVec2| -> Option<DVec2> {
        let l = tracer.aim_at_stop(&placement, object, p).ok()?;
        intersect_sensor(&tracer.trace(&placement, &l, Clipping::Apertures)?, &sensor)
    };
    let dir = |p: DVec2| tracer.aim_at_stop(&placement, object, p).unwrap().direction;
    let h = 1e-4 * a;
    let ng = 64;
    let mut pts = Vec::new();
    let (mut sum, mut wsum) = (DVec2::ZERO, 0.0);
    for j in 0..ng {
        for i in 0..ng {
            let p = DVec2::new(-1.0 + 2.0 * (i as f64 + 0.5) / ng as f64, -1.0 + 2.0 * (j as f64 + 0.5) / ng as f64) * a;
            if p.length() > a {
                continue;
            }
            let Some(q) = land(p) else { continue };
            let dx = (dir(p + DVec2::X * h) - dir(p - DVec2::X * h)) / (2.0 * h);
            let dy = (dir(p + DVec2::Y * h) - dir(p - DVec2::Y * h)) / (2.0 * h);
            let w = dx.cross(dy).length();
            pts.push((q, w));
            sum += q * w;
            wsum += w;
        }
    }
    let c = sum / wsum;
    let rms = (pts.iter().map(|(q, w)| (*q - c).length_squared() * w).sum::<f64>() / wsum).sqrt();
    let mut all: Vec<DVec2> = pts.iter().map(|p| p.0).collect();
    for k in 0..48 {
        let phi = std::f64::consts::TAU * k as f64 / 48.0;
        let u = DVec2::new(phi.cos(), phi.sin());
        let (mut lo, mut hi) = (0.0, a);
        if land(u * a).is_some() {
            lo = a;
        } else {
            for _ in 0..30 {
                let mid = 0.5 * (lo + hi);
                if land(u * mid).is_some() { lo = mid } else { hi = mid }
            }
        }
        all.push(land(u * lo).unwrap());
    }
    let mut d2 = 0.0f64;
    for i in 0..all.len() {
        for j in i + 1..all.len() {
            d2 = d2.max((all[i] - all[j]).length_squared());
        }
    }
    Forward { depth_mm, extent_px: d2.sqrt() / DG_PITCH_MM, rms_px: rms / DG_PITCH_MM }
}

/// Double Gauss, plane at 1500 mm, sensor focused at 1000 mm, pixels from the axis to 16.7°.
/// Asserted (bounds = measured x margin, printed with --nocapture):
/// - the traced depth matches the forward trace's to 0.002 mm (measured ≤ 0.0002 mm at
///   1520–1581 mm, the f32 rounding of a hit distance there being 1.2e-4 mm: 10x);
/// - traced − pupil depth (+0.0012 mm at 3.4° to +0.853 mm at 16.7°) equals forward − pupil to
///   the same 0.002 mm, so has its sign and size, where it exceeds 0.01 mm;
/// - the traced spot extent and RMS radius match the forward trace's within 3 % + 0.1 px
///   (measured ≤ 1.7 % and ≤ 1.1 %: the blur table's interpolation and ray counts, and the
///   pupil-plane vs stop-plane sampling; about 1.8x);
/// - traced − pupil CoC has the forward trace's sign where |difference| > 0.5 px (the real
///   lens's spot is smaller than the pupil model's disk here at every field: 7.6 → 5.0 px
///   against 8.45 px).
#[test]
fn double_gauss_ground_truth_follows_the_forward_trace() {
    let dir = tempfile::tempdir().unwrap();
    let lt = load(dir.path(), "t.toml", &dgauss_scene("traced"));
    let desc = lt.camera_desc.clone();
    let accel = Accel::build(&lt.scene).unwrap();
    let t0 = std::time::Instant::now();
    let gt = ground_truth(&desc, &lt.scene, &accel).unwrap();
    let t_gt = t0.elapsed().as_secs_f64();
    let gp = ground_truth(&with_model(&desc, CameraModel::Pupil), &lt.scene, &accel).unwrap();
    let rms = &gt.traced.as_ref().unwrap().rms_px;
    println!("traced ground truth of {DG_W} x {DG_H} px: {t_gt:.2} s; {:?}", gt.traced.as_ref().unwrap().info.blur_table_rays);
    let row = (DG_H / 2) as usize;
    let mut checked = 0;
    for col in [300usize, 360, 420, 480, 540, 600] {
        let i = row * DG_W as usize + col;
        let f = forward(&desc, col as f64 + 0.5);
        let (zt, zp) = (gt.depth_mm[i] as f64, gp.depth_mm[i] as f64);
        let (ct, cp, rt) = (gt.coc_px[i] as f64, gp.coc_px[i] as f64, rms[i] as f64);
        let field = ((col as f64 + 0.5 - DG_W as f64 / 2.0) * DG_PITCH_MM / 50.0).atan().to_degrees();
        println!(
            "col {col} ({field:.1}°): depth traced {zt:.4} forward {:.4} pupil {zp:.4} (traced − pupil {:+.4}, forward − pupil {:+.4} mm); extent traced {ct:.3} forward {:.3} pupil coc {cp:.3} px; rms traced {rt:.3} forward {:.3} px",
            f.depth_mm,
            zt - zp,
            f.depth_mm - zp,
            f.extent_px,
            f.rms_px
        );
        assert!((zt - f.depth_mm).abs() <= 0.002, "col {col}: depth {zt} vs forward {}", f.depth_mm);
        let (dt, df) = (zt - zp, f.depth_mm - zp);
        if df.abs() > 0.01 {
            assert!(dt.signum() == df.signum() && (dt - df).abs() <= 0.002, "col {col}: traced − pupil {dt} vs forward − pupil {df}");
        }
        assert!((ct - f.extent_px).abs() <= 0.03 * f.extent_px + 0.1, "col {col}: extent {ct} vs forward {}", f.extent_px);
        assert!((rt - f.rms_px).abs() <= 0.03 * f.rms_px + 0.1, "col {col}: rms {rt} vs forward {}", f.rms_px);
        if (f.extent_px - cp).abs() > 0.5 {
            assert_eq!((ct - cp).signum(), (f.extent_px - cp).signum(), "col {col}: traced − pupil coc has the wrong sign");
        }
        checked += 1;
    }
    assert_eq!(checked, 6);
}

/// The chief-ray lattice (every 8 px) against exact aiming of every 3rd pixel, and the blur table
/// against a dense reference (64² grid, 256 rim azimuths, 24 bisections) at 6³ off-node checks,
/// on the double Gauss with lens 4°/−3° and sensor 3°/2° tilted (a 160 x 120 px, 0.1 mm sensor,
/// depths 600–3000 mm). Bounds = measured x about 3: chief rays max 4.7e-4 px (5.3e-4 mm at
/// 600 mm, 1.1e-3 mm at 3000 mm), stop missed by ≤ 5.6e-4 mm; blur extent max 0.108 px
/// (RMS 0.021 px), ≤ 1.5 % where above 2 px, RMS radius max 0.039 px (printed).
#[test]
fn double_gauss_interpolation_errors() {
    let dir = tempfile::tempdir().unwrap();
    let text = dgauss_scene("traced")
        .replace("[camera.optics]", "tilt_x_deg = 4.0\ntilt_y_deg = -3.0\n[camera.optics]")
        .replace(&format!("pixel_pitch_mm = {DG_PITCH_MM:?}"), "pixel_pitch_mm = 0.1\ntilt_x_deg = 3.0\ntilt_y_deg = 2.0")
        .replace(&format!("width_px = {DG_W}"), "width_px = 160")
        .replace(&format!("height_px = {DG_H}"), "height_px = 120");
    let lt = load(dir.path(), "t.toml", &text);
    let desc = lt.camera_desc.clone();
    for z in [600.0, 3000.0] {
        let e = chief_interpolation_error(&desc, z, 3).unwrap();
        println!("chief-ray interpolation at {z} mm: {e:?}");
        assert!(e.pixels > 2000);
        assert!(e.max_px <= 1.5e-3 && e.max_stop_miss_mm <= 1.5e-3, "{e:?}");
    }
    let b = blur_interpolation_error(&desc, 600.0, 3000.0, 6, 64).unwrap();
    println!("blur table vs dense reference: {b:?}");
    assert!(b.points == 216);
    assert!(b.max_coc_rel <= 0.05 && b.max_coc_px <= 0.3 && b.max_rms_px <= 0.12, "{b:?}");
}

// ---------------------------------------------------------------------------------------------
// (c) A tiny traced sweep.

/// The double Gauss, three lens tilts, 32 x 24 px, 2 spp: the manifest carries the traced
/// homography fits and the traced ground-truth channels, the ground-truth EXRs hold them, a
/// second run finds everything current, and the fusion runs. The fit residual is the double
/// Gauss's distortion change over ±3° on this coarse sensor (measured max 0.0104 px; asserted
/// < 0.05 px, 5x, and > 0: a real lens is no collineation).
#[test]
fn tiny_traced_sweep_writes_the_traced_fields_and_fuses() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        r#"[environment]
radiance = [0.2, 0.2, 0.2]
[[quad]]
center_mm = [0.0, 0.0, -1000.0]
size_mm = [1000.0, 1000.0]
normal = [0, 0, 1]
texture = {:?}
[[quad]]
center_mm = [30.0, 0.0, -600.0]
size_mm = [60.0, 120.0]
normal = [0, 0, 1]
texture = {:?}
[[light]]
type = "directional"
direction = [0.0, 0.0, -1.0]
intensity = [3.14159265, 3.14159265, 3.14159265]
[camera.lens]
prescription = {:?}
[camera.optics]
model = "traced"
[camera.sensor]
focus_mm = 1000.0
pixel_pitch_mm = 0.5
width_px = 32
height_px = 24
[render]
spp = 2
max_depth = 1
[sweep]
kind = "lens_tilt"
axis = "x"
angles_deg = [-3.0, 0.0, 3.0]
pinhole_reference = true
ground_truth = true
"#,
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/examples/checker.png").display().to_string(),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/examples/checker.png").display().to_string(),
        lens_path("dgauss_50mm.dat").display().to_string()
    );
    let scene = dir.path().join("s.toml");
    std::fs::write(&scene, text).unwrap();
    let out = dir.path().join("out");
    let opts = SweepOptions { quiet: true, ..Default::default() };
    let r = run_sweep(&scene, &out, &opts).unwrap();
    assert!(r.complete && r.ground_truth_written.len() == 3, "{r:?}");
    let m = read_manifest(&out.join("manifest.json")).unwrap();
    let gti = m.ground_truth.as_ref().unwrap();
    assert_eq!(gti.channels, ["Z", "coc_traced_px", "rms_traced_px"]);
    assert!(!m.registration.homography_exact && m.registration.registration_plane.is_some());
    for f in &m.frames {
        let fit = f.homography.traced_fit;
        if f.value == 0.0 {
            assert!(fit.is_none());
            continue;
        }
        let fit = fit.expect("traced fit");
        println!("frame {} ({:+} deg): {fit:?}", f.index, f.value);
        assert!(fit.points == 17 * 13 && fit.rms_residual_px > 0.0 && fit.max_residual_px >= fit.rms_residual_px && fit.max_residual_px < 0.05);
        let g = read_exr_channels(&out.join(f.files.ground_truth.as_ref().unwrap())).unwrap();
        let (z, c, s) = (g.get("Z").unwrap(), g.get("coc_traced_px").unwrap(), g.get("rms_traced_px").unwrap());
        assert!(g.get("coc_px").is_none());
        assert!(z.iter().all(|v| v.is_finite() && *v > 500.0 && *v < 1100.0));
        assert!(c.iter().zip(s).all(|(c, s)| c.is_finite() && s.is_finite() && *c > 0.0 && *s > 0.0 && c > s));
    }
    let side: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("ground_truth/frame_000.json")).unwrap()).unwrap();
    assert_eq!(side["traced_ground_truth"]["no_chief_ray_pixels"], 0);
    // Nothing to redo on a second run.
    let r2 = run_sweep(&scene, &out, &opts).unwrap();
    assert!(r2.frames_rendered.is_empty() && r2.ground_truth_written.is_empty(), "{r2:?}");
    let fr = tiltlens::sweep::fuse_dataset(&out, None, &FuseOptions::default()).unwrap();
    println!("{fr:?}");
}

/// The ground truth's depth is the first surface the camera sees (the frames' `Z` and the
/// through-focus probe pass alpha masks the same way, `Integrator::first_visible_distance`):
/// a fully transparent alpha-masked quad (alpha 0, mode Mask) in front of the whole scene
/// leaves both models' layers exactly as they were (the pass-through adds the two distances:
/// measured identical on every pixel, asserted within 1e-3 mm / 1e-4 px for the f32 sum). The
/// control: the same quad opaque must move the depth of every pixel to the quad's (so the
/// test can fail: before this change the ground truth ignored alpha and gave the quad's depth).
#[test]
fn ground_truth_depth_passes_alpha_masks_as_the_camera_does() {
    use tiltlens::scene::{AlphaMode, Material, Triangle};
    let dir = tempfile::tempdir().unwrap();
    for model in ["pupil", "traced"] {
        let l = load(dir.path(), &format!("{model}.toml"), &paper_scene(model));
        let desc = &plan_sweep(&l, &SweepOptions::default()).unwrap().frames[0];
        let plain = ground_truth(desc, &l.scene, &Accel::build(&l.scene).unwrap()).unwrap();
        for (mode, alpha) in [(AlphaMode::Mask, 0.0), (AlphaMode::Opaque, 1.0)] {
            let mut s = l.scene.clone();
            s.materials.push(Material { name: "front".into(), base_color: [0.5; 3], two_sided: true, alpha_mode: mode, alpha, ..Default::default() });
            let m = (s.materials.len() - 1) as u32;
            let b = s.positions.len() as u32;
            for (x, y) in [(-2000.0f32, -2000.0f32), (2000.0, -2000.0), (2000.0, 2000.0), (-2000.0, 2000.0)] {
                s.push_vertex(glam::Vec3::new(x, y, -400.0), Some(glam::Vec3::Z), None);
            }
            s.triangles.push(Triangle { v: [b, b + 1, b + 2], material: m });
            s.triangles.push(Triangle { v: [b, b + 2, b + 3], material: m });
            let gt = ground_truth(desc, &s, &Accel::build(&s).unwrap()).unwrap();
            let mut moved = 0usize;
            for (k, (&a, &z)) in plain.depth_mm.iter().zip(&gt.depth_mm).enumerate() {
                if !a.is_finite() {
                    continue;
                }
                match mode {
                    AlphaMode::Mask => {
                        assert!((a - z).abs() <= 1e-3, "{model}: pixel {k}: depth {z} through the transparent mask, {a} without it");
                        assert!((plain.coc_px[k] - gt.coc_px[k]).abs() <= 1e-4, "{model}: pixel {k}: coc {} vs {}", gt.coc_px[k], plain.coc_px[k]);
                    }
                    _ => moved += usize::from(z < 500.0 && a > 500.0),
                }
            }
            if mode == AlphaMode::Opaque {
                let hits = plain.depth_mm.iter().filter(|z| z.is_finite()).count();
                assert_eq!(moved, hits, "{model}: the opaque control quad must hide every hit pixel");
            }
        }
    }
}
