//! Wave optics of the pupil camera (`[camera.optics]`, src/psf.rs): diffraction PSFs, Zernike and
//! Seidel aberrations, N-blade apertures, against closed forms and the independent numpy
//! reference `reference/wave_psf.py` (its outputs in tests/data/wave/, made by
//! `sh reference/make_wave_data.sh`).
//!
//! Point images are measured through the public camera API, end to end: for each camera sample
//! (pupil point, PSF sample) a 2-D Newton solve finds the sensor point whose generated ray passes
//! through the object point P (1000 mm in front of the lens). The set of those landing points,
//! over uniformly distributed samples, is the point's image on the sensor. Radii are in units of
//! λN, N = û_s / D (û_s: exit pupil → sensor, D the exit-pupil diameter).
//!
//! Statistics: the samples are the crate's Sobol sampler (deterministic: the test result is fixed
//! for the code; the rates below are what an independent random draw of that size would give).
//! An encircled-energy fraction from n samples has standard error ≤ 0.5/√n; with n = 2^17 that
//! is 0.0014, so a 1 % tolerance is ≥ 7σ: false-alarm rate < 3e-12 per compared radius
//! (< 1e-9 over all radii of all tests), leaving the rest of the 1 % for the PSF grid
//! discretisation (≤ 0.3 % measured, README).

mod common;
use glam::{DMat4, DVec2, DVec3};
use std::f64::consts::PI;
use tiltlens::camera::{PupilCamera, Radiometry};
use tiltlens::optics::aperture::ApertureDesc;
use tiltlens::optics::wavefront::Seidel;
use tiltlens::optics::{LensPose, PupilLens, Rotation, SensorPose};
use tiltlens::psf::{OpticsDesc, ZernikeCoefficient};
use tiltlens::sampler::{PixelSampler, SamplerKind};
use tiltlens::sensor_grid::SensorGrid;

const P: DVec3 = DVec3::new(0.0, 0.0, -1000.0);
const LAMBDA_MM: f64 = 550e-6;
const PITCH_MM: f64 = 0.0005;
const SIZE_PX: u32 = 4000;

/// The paper's lens (f = 24 mm, m_p = 1, 10 mm pupils); û_i of the point P.
fn lens() -> (PupilLens, f64) {
    let lens = PupilLens::default();
    let ui = lens.image_distance_from_exit_pupil(P.z - lens.entrance_pupil_mm).unwrap();
    (lens, ui)
}

/// Sensor distance from the exit pupil for W020 waves of defocus of P's image: the paraxial
/// defocus of a spherical wave converging to û_i seen at û_s is W020 = (a²/2)(1/û_s − 1/û_i).
fn sensor_for_defocus(w020_waves: f64) -> f64 {
    let (lens, ui) = lens();
    let a = 0.5 * lens.exit_pupil_diameter_mm();
    1.0 / (1.0 / ui + 2.0 * w020_waves * LAMBDA_MM / (a * a))
}

fn camera(us: f64, optics: &OpticsDesc) -> PupilCamera {
    let (lens, _) = lens();
    let sensor = SensorPose::new(lens.exit_pupil_mm + us, Rotation::IDENTITY).unwrap();
    let grid = SensorGrid::new(PITCH_MM, SIZE_PX, SIZE_PX).unwrap();
    PupilCamera::new(lens, LensPose { rotation: Rotation::IDENTITY }, sensor, grid, Radiometry::Irradiance, DMat4::IDENTITY)
        .unwrap()
        .with_optics(optics)
        .unwrap()
}

/// The sensor point ({I}, mm) whose ray for this sample passes through `p`, by Newton on the
/// ray's crossing of the plane z = p.z (finite-difference Jacobian). Also the ray's channel.
fn land(cam: &PupilCamera, p: DVec3, pu: f64, pv: f64, psf: (f64, f64)) -> Option<(DVec2, Option<u8>)> {
    let miss = |c: DVec2| -> Option<(DVec2, Option<u8>)> {
        let r = cam.generate_ray_psf(c.x, c.y, pu, pv, psf, None)?;
        let t = (p.z - r.origin.z) / r.direction.z;
        let q = r.origin + r.direction * t;
        Some((DVec2::new(q.x - p.x, q.y - p.y), r.channel))
    };
    let mut c = DVec2::splat(SIZE_PX as f64 / 2.0);
    let h = 1e-2;
    for _ in 0..20 {
        let (r0, ch) = miss(c)?;
        if r0.length() < 1e-9 {
            return Some((cam.grid().sensor_from_pixel(c.x, c.y), ch));
        }
        let jx = (miss(c + DVec2::new(h, 0.0))?.0 - r0) / h;
        let jy = (miss(c + DVec2::new(0.0, h))?.0 - r0) / h;
        let det = jx.x * jy.y - jy.x * jx.y;
        let d = DVec2::new(-(jy.y * r0.x - jy.x * r0.y) / det, -(-jx.y * r0.x + jx.x * r0.y) / det);
        c += d;
    }
    None
}

/// Landing points of `n` Sobol samples (pupil: dims 0–1, PSF: dims 2–3), relative to the ideal
/// image point (the geometric camera's chief-ray landing point: the same for every case here).
fn point_image(cam: &PupilCamera, p: DVec3, n: u64) -> Vec<(DVec2, Option<u8>)> {
    let ideal = land(&camera(lens().1, &OpticsDesc::default()), p, 0.5, 0.5, (0.5, 0.5)).unwrap().0;
    let mut s = PixelSampler::new(SamplerKind::Sobol, 0, 0, 7);
    (0..n)
        .map(|i| {
            s.start_sample(i);
            let (pu, pv) = s.next_2d();
            let psf = s.next_2d();
            let (x, c) = land(cam, p, pu, pv, psf).expect("landing point");
            (x - ideal, c)
        })
        .collect()
}

/// Encircled energy at radius r (units of `unit` mm) of offsets `d`.
fn ee(d: &[DVec2], unit: f64, r: f64) -> f64 {
    d.iter().filter(|v| v.length() <= r * unit).count() as f64 / d.len() as f64
}

/// λN of the camera at sensor distance û_s.
fn lambda_n(us: f64, lambda_mm: f64) -> f64 {
    lambda_mm * us / lens().0.exit_pupil_diameter_mm()
}


/// Airy encircled energy (Born & Wolf §8.5.2): 1 − J0²(v) − J1²(v), v = π r / (λN).
fn airy_ee(r_lambda_n: f64) -> f64 {
    let v = PI * r_lambda_n;
    1.0 - common::bessel_j(0, v).powi(2) - common::bessel_j(1, v).powi(2)
}

/// The Airy pattern's median radius (λN), by bisection of [`airy_ee`] = 1/2 (0.5348).
fn airy_r50() -> f64 {
    let (mut lo, mut hi) = (0.3, 0.8);
    for _ in 0..50 {
        let m = 0.5 * (lo + hi);
        if airy_ee(m) > 0.5 { hi = m } else { lo = m }
    }
    0.5 * (lo + hi)
}

/// A reference curve from tests/data/wave.
fn reference(name: &str) -> (Vec<f64>, Vec<f64>) {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/wave").join(name);
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    let f = |k: &str| v[k].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect::<Vec<f64>>();
    (f("radius_lambda_n"), f("encircled_energy"))
}

/// Largest |EE_render − EE_reference| over the reference radii in [0.1, r_max] λN.
fn max_ee_error(d: &[DVec2], unit: f64, refc: &(Vec<f64>, Vec<f64>), r_max: f64) -> (f64, f64) {
    let mut worst = (0.0, 0.0);
    for (&r, &e) in refc.0.iter().zip(&refc.1) {
        if r < 0.1 || r > r_max {
            continue;
        }
        let err = (ee(d, unit, r) - e).abs();
        if err > worst.0 {
            worst = (err, r);
        }
    }
    worst
}

fn diffraction() -> OpticsDesc {
    OpticsDesc { diffraction: true, wavelength_nm: vec![550.0], ..Default::default() }
}

fn offsets(v: &[(DVec2, Option<u8>)]) -> Vec<DVec2> {
    v.iter().map(|x| x.0).collect()
}

const N: u64 = 1 << 17;

/// In focus, no aberration: the Airy pattern. EE at the first dark ring (1.2197 λN) is 83.8 %,
/// and the whole curve (0.1 … 8 λN) is within 1 % of the closed form.
#[test]
fn airy_pattern_in_focus() {
    let (_, ui) = lens();
    let cam = camera(ui, &diffraction());
    let d = offsets(&point_image(&cam, P, N));
    let u = lambda_n(ui, LAMBDA_MM);
    let ring = ee(&d, u, 1.2197);
    assert!((ring - 0.838).abs() < 0.01, "EE at the first dark ring {ring}");
    let mut worst: (f64, f64) = (0.0, 0.0);
    for k in 1..=80 {
        let r = k as f64 * 0.1;
        let err = (ee(&d, u, r) - airy_ee(r)).abs();
        if err > worst.0 {
            worst = (err, r);
        }
    }
    eprintln!("airy: EE(1.2197 λN) = {ring:.4}; max |EE − Airy| = {:.4} at r = {:.1} λN", worst.0, worst.1);
    assert!(worst.0 < 0.01, "max EE error {worst:?}");
    // And against the numpy reference (which is itself within 0.3 % of the closed form).
    let w = max_ee_error(&d, u, &reference("airy.json"), 8.0);
    eprintln!("airy vs reference: max {:.4} at {:.2} λN", w.0, w.1);
    assert!(w.0 < 0.01);
}

/// Z11 = 0.126 waves (the paper's Zemax setting) in focus against the numpy reference.
#[test]
fn zernike_11_in_focus_matches_fft_reference() {
    let (_, ui) = lens();
    let optics = OpticsDesc { zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }], ..diffraction() };
    let d = offsets(&point_image(&camera(ui, &optics), P, N));
    let w = max_ee_error(&d, lambda_n(ui, LAMBDA_MM), &reference("z11_0126.json"), 8.0);
    eprintln!("Z11 = 0.126: max |EE − reference| = {:.4} at {:.2} λN", w.0, w.1);
    assert!(w.0 < 0.01, "{w:?}");
    // It must differ measurably from the unaberrated pattern (the test can fail).
    let airy = reference("airy.json");
    let z = reference("z11_0126.json");
    let diff = airy.1.iter().zip(&z.1).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    assert!(diff > 0.03, "Z11 reference too close to Airy: {diff}");
}

/// Sensor distance from the exit pupil for W020 waves of defocus of an image at û_i, in the
/// sign of the numpy reference and of the crate (ε = −(û/r_p) λ ∇W): W020 > 0 when the rays
/// cross before the sensor, W020 = (a²/2λ)(1/û_i − 1/û_s).
fn sensor_for_signed_defocus(ui: f64, w020_waves: f64) -> f64 {
    let a = 0.5 * lens().0.exit_pupil_diameter_mm();
    1.0 / (1.0 / ui - 2.0 * w020_waves * LAMBDA_MM / (a * a))
}

/// A locally planar surface for the camera's depth probe: (point, normal).
type Plane = (DVec3, DVec3);

/// As [`land`], with the camera's through-focus depth probe: the chief ray of each trial sensor
/// point meets `plane` at the depth passed to `generate_ray_psf` (what the render
/// loop's probe returns for a scene made of that plane).
fn land_probed(cam: &PupilCamera, p: DVec3, pu: f64, pv: f64, psf: (f64, f64), plane: Plane) -> Option<DVec2> {
    let miss = |c: DVec2| -> Option<DVec2> {
        let (o, dir) = cam.chief_ray(c.x, c.y)?;
        let t = (plane.0 - o).dot(plane.1) / dir.dot(plane.1);
        let r = cam.generate_ray_psf(c.x, c.y, pu, pv, psf, Some(t))?;
        let t = (p.z - r.origin.z) / r.direction.z;
        let q = r.origin + r.direction * t;
        Some(DVec2::new(q.x - p.x, q.y - p.y))
    };
    let mut c = DVec2::splat(SIZE_PX as f64 / 2.0);
    // Start near the chief image of p (off-axis points are far from the centre).
    if let Some(g) = land(&camera_at(cam), p, 0.5, 0.5, (0.5, 0.5)) {
        c = cam.grid().pixel_from_sensor(g.0.x, g.0.y);
    }
    // A half-pixel difference step: the through-focus sample's pick between two W020 grid
    // entries flips at some sensor point (where W020 varies), a sub-nanometre jump of the
    // target that a tiny step would turn into a huge Jacobian.
    let h = 0.5;
    for _ in 0..60 {
        let r0 = miss(c)?;
        if r0.length() < 1e-9 {
            return Some(cam.grid().sensor_from_pixel(c.x, c.y));
        }
        let jx = (miss(c + DVec2::new(h, 0.0))? - r0) / h;
        let jy = (miss(c + DVec2::new(0.0, h))? - r0) / h;
        let det = jx.x * jy.y - jy.x * jx.y;
        c += DVec2::new(-(jy.y * r0.x - jy.x * r0.y) / det, -(-jx.y * r0.x + jx.x * r0.y) / det);
        if std::env::var("DBG").is_ok() { eprintln!("c {c:?} r0 {r0:?} jx {jx:?} jy {jy:?}"); }
    }
    if std::env::var("DBG").is_ok() { panic!("stop"); }
    None
}

/// The geometric camera with `cam`'s sensor (its chief rays are `cam`'s).
fn camera_at(cam: &PupilCamera) -> PupilCamera {
    cam.clone().with_optics(&OpticsDesc::default()).unwrap()
}

/// Landing points (relative to p's chief image on this sensor) of `n` Sobol samples through
/// the depth probe of `plane`. Where W020 changes across the sensor (a tilted plane) the
/// sampler's pick between two W020 grid entries flips at some sensor point (a tiny jump of the
/// offset: the neighbouring entries' radii differ little and the angle is continuous across
/// the flip), so a sample's landing point can fall in the gap and Newton finds none: those
/// samples are left out, and at most 1 in 1000 may be (their energy, ≤ 0.001, is far below
/// the EE tolerance).
fn point_image_probed(cam: &PupilCamera, p: DVec3, n: u64, plane: Plane) -> Vec<DVec2> {
    let ideal = land(&camera_at(cam), p, 0.5, 0.5, (0.5, 0.5)).unwrap().0;
    let mut s = PixelSampler::new(SamplerKind::Sobol, 0, 0, 7);
    let out: Vec<DVec2> = (0..n)
        .filter_map(|i| {
            s.start_sample(i);
            let (pu, pv) = s.next_2d();
            let psf = s.next_2d();
            land_probed(cam, p, pu, pv, psf, plane).map(|x| x - ideal)
        })
        .collect();
    let lost = n as usize - out.len();
    if lost > 0 {
        eprintln!("{lost} of {n} samples without a landing point (on a W020 bracket jump)");
    }
    assert!(lost * 1000 <= n as usize, "{lost} of {n} samples found no landing point");
    out
}

/// The reference file name of defocus `w` (waves, signed) with or without Z11 = 0.126.
fn defocus_reference(w: f64, z11: bool) -> String {
    let n = if w < 0.0 { format!("m{}", -w) } else { format!("{w}") };
    if z11 { format!("z11_0126_defocus_{n}.json") } else { format!("defocus_{}.json", w.abs()) }
}

/// Bound on the through-focus point images' max |EE − exact FFT| (defocus, with and without
/// Z11): measured 0.0020 worst over the cases below (README); 0.01 more covers the statistics
/// (7σ, module docs) and the two grids (PSF radial step λN/16, numpy's λN/8 cells).
const THROUGH_FOCUS_BOUND: f64 = 0.02;

/// Defocus through the depth probe (the through-focus tables, src/psf.rs): a point on a plane
/// facing the camera, its image against the exact FFT of the defocused pupil
/// |FT{P exp(2πi (W + W020 ρ²))}|², for W020 = ±0.5, ±1, ±2 waves without and with the paper's
/// Z11 = 0.126 (with spherical aberration the sign of W020 matters: this is the sign test), and
/// at 8 waves (−8 with Z11) and 20 waves with Z11 (near the tables' 24-wave edge). The previous model (best-focus PSF
/// convolved with the geometric blur) was 0.190 / 0.171 / 0.126 off at 0.5 / 1 / 2 waves.
#[test]
fn through_focus_defocus_matches_exact_fft() {
    let (_, ui) = lens();
    let z11 = OpticsDesc { zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }], ..diffraction() };
    let plane = (P, DVec3::Z);
    let mut worst: f64 = 0.0;
    for (w020, aberrated, r_max) in [
        (0.5, false, 12.0), (-0.5, false, 12.0), (1.0, false, 12.0), (-1.0, false, 12.0), (2.0, false, 12.0), (-2.0, false, 12.0),
        (0.5, true, 12.0), (-0.5, true, 12.0), (1.0, true, 12.0), (-1.0, true, 12.0), (2.0, true, 12.0), (-2.0, true, 12.0),
        (8.0, false, 40.0), (-8.0, true, 40.0), (20.0, true, 100.0),
    ] {
        let us = sensor_for_signed_defocus(ui, w020);
        let optics = if aberrated { z11.clone() } else { diffraction() };
        let d = point_image_probed(&camera(us, &optics), P, N, plane);
        let e = max_ee_error(&d, lambda_n(us, LAMBDA_MM), &reference(&defocus_reference(w020, aberrated)), r_max);
        eprintln!("through focus W020 = {w020:+} waves{}: max |EE − exact FFT| = {:.4} at {:.2} λN", if aberrated { " + Z11" } else { "" }, e.0, e.1);
        worst = worst.max(e.0);
        assert!(e.0 < THROUGH_FOCUS_BOUND, "W020 {w020}, Z11 {aberrated}: {e:?}");
    }
    eprintln!("through focus: worst {worst:.4}");
    // The sign matters with Z11 (the test can fail): the ±1 wave references differ.
    let (p1, m1) = (reference(&defocus_reference(1.0, true)), reference(&defocus_reference(-1.0, true)));
    let diff = p1.1.iter().zip(&m1.1).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!("Z11: max |EE(+1) − EE(−1)| = {diff:.4}");
    assert!(diff > 3.0 * THROUGH_FOCUS_BOUND, "±1 wave with Z11 too alike: {diff}");
}

/// The previous model, still the path for non-symmetric pupils and beyond the tables: without
/// the depth probe the camera convolves the best-focus PSF with the geometric blur of the pupil
/// sample, and its encircled energy matches the numpy reference's own convolution
/// (`--convolve-defocus-waves`) within 1 % at 0.5 / 1 / 2 waves.
#[test]
fn defocus_convolution_path_without_probe() {
    for (w020, tag) in [(0.5, "0.5"), (1.0, "1"), (2.0, "2")] {
        let us = sensor_for_defocus(w020);
        let d = offsets(&point_image(&camera(us, &diffraction()), P, N));
        let u = lambda_n(us, LAMBDA_MM);
        let conv = max_ee_error(&d, u, &reference(&format!("defocus_conv_{tag}.json")), 12.0);
        eprintln!("defocus {w020} waves, no probe: max |EE − convolution reference| = {:.4} at {:.2} λN", conv.0, conv.1);
        assert!(conv.0 < 0.01, "{w020} waves vs the convolution reference: {conv:?}");
    }
}

/// Tilted surface: a plane tilted about y carries two points, P1 (x = −30 mm) at +1 wave
/// and P2 (x = +30 mm, nearer) at −1 wave of defocus on one sensor, so W020 changes across the
/// image; each point's image (with Z11) matches the exact reference of its own defocus within
/// [`THROUGH_FOCUS_BOUND`]. (The depth changes inside the PSF footprint here are ~1e-4 of the
/// depth: the locally planar model is exact to that order.)
#[test]
fn tilted_plane_defocus_varies_across_the_image() {
    let (lens, ui) = lens();
    let us = sensor_for_signed_defocus(ui, 1.0);
    // P2's image distance for −1 wave on this sensor, and its object depth by bisection on the
    // lens's paraxial image distance (monotone in the object distance here).
    let a = 0.5 * lens.exit_pupil_diameter_mm();
    let w020_p2 = -1.0;
    let ui2 = 1.0 / (1.0 / us + 2.0 * w020_p2 * LAMBDA_MM / (a * a));
    let (mut lo, mut hi) = (100.0, 1000.0);
    for _ in 0..200 {
        let m = 0.5 * (lo + hi);
        let u = lens.image_distance_from_exit_pupil(-m - lens.entrance_pupil_mm).unwrap();
        if u > ui2 { lo = m } else { hi = m }
    }
    let z2 = 0.5 * (lo + hi);
    // Points at field ±30 mm chosen on the object-side planes z = −1000 and z = −z2 such that
    // both lie on one plane; the plane's normal follows from them (contains y).
    let p1 = DVec3::new(-30.0, 0.0, P.z);
    let p2 = DVec3::new(30.0, 0.0, -z2);
    let along = (p2 - p1).normalize();
    let normal = along.cross(DVec3::Y).normalize();
    let tilt_deg = normal.angle_between(DVec3::Z).to_degrees();
    eprintln!("tilted plane: P2 at z = {:.2} mm, plane tilted {tilt_deg:.1}° from the sensor", -z2);
    let z11 = OpticsDesc { zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }], ..diffraction() };
    let cam = camera(us, &z11);
    for (p, w020) in [(p1, 1.0), (p2, -1.0)] {
        let d = point_image_probed(&cam, p, N, (p1, normal));
        let e = max_ee_error(&d, lambda_n(us, LAMBDA_MM), &reference(&defocus_reference(w020, true)), 12.0);
        eprintln!("tilted plane, point at x = {:+.0} mm (W020 {w020:+}): max |EE − exact FFT| = {:.4} at {:.2} λN", p.x, e.0, e.1);
        assert!(e.0 < THROUGH_FOCUS_BOUND, "{p:?}: {e:?}");
    }
}

/// Per-channel wavelengths: each channel's median radius scales with its wavelength (within 1 %),
/// the three channels are picked equally often, and each ray of channel c carries weight × 3.
#[test]
fn per_channel_psf_width_scales_with_wavelength() {
    let (_, ui) = lens();
    let wl = [610.0, 550.0, 465.0];
    let optics = OpticsDesc { diffraction: true, wavelength_nm: wl.to_vec(), ..Default::default() };
    let cam = camera(ui, &optics);
    let v = point_image(&cam, P, 1 << 18);
    let mut r50 = [0.0; 3];
    for c in 0..3u8 {
        let mut r: Vec<f64> = v.iter().filter(|x| x.1 == Some(c)).map(|x| x.0.length()).collect();
        let frac = r.len() as f64 / v.len() as f64;
        assert!((frac - 1.0 / 3.0).abs() < 0.01, "channel {c} fraction {frac}");
        r.sort_by(f64::total_cmp);
        r50[c as usize] = r[r.len() / 2] / lambda_n(ui, wl[c as usize] * 1e-6);
    }
    eprintln!("median radius / (λ_c N): {r50:?} (Airy: 0.5348)");
    for c in 0..3 {
        assert!((r50[c] / r50[1] - 1.0).abs() < 0.01, "{r50:?}");
        // Airy EE = 0.5 (1 − J0² − J1² = 1/2, solved by bisection with the quadrature above).
        assert!((r50[c] / airy_r50() - 1.0).abs() < 0.01, "{r50:?}");
    }
    let ray = cam.generate_ray_psf(2000.0, 2000.0, 0.3, 0.6, (0.5, 0.5), None).unwrap();
    let geo = camera(ui, &OpticsDesc::default()).generate_ray(2000.0, 2000.0, 0.3, 0.6).unwrap();
    assert_eq!(ray.channel, Some(1));
    assert!((ray.weight / geo.weight - 3.0).abs() < 1e-6, "{} vs {}", ray.weight, geo.weight);
}

/// Diffraction off, Seidel W040: the point image's RMS spot radius equals the transverse ray
/// aberration's, |ε| = (û/r_p) λ 4 W040 ρ³ → RMS = 2 (û/r_p) λ W040 (⟨ρ⁶⟩ = 1/4 over the
/// disk), within 1 %. (Sobol pupil samples: the RMS of ρ⁶ from 2^17 random samples would have
/// relative standard error 0.18 %, so 1 % is > 5σ: false-alarm rate < 1e-7.)
#[test]
fn seidel_w040_rms_spot_radius() {
    let (lens, ui) = lens();
    let w040 = 0.5;
    let optics = OpticsDesc { seidel: Seidel { w040, ..Default::default() }, ..Default::default() };
    let d = offsets(&point_image(&camera(ui, &optics), P, N));
    let rms = (d.iter().map(|v| v.length_squared()).sum::<f64>() / d.len() as f64).sqrt();
    let a = 0.5 * lens.exit_pupil_diameter_mm();
    let want = 2.0 * ui / a * LAMBDA_MM * w040;
    eprintln!("W040 = {w040}: RMS spot {rms:.6e} mm, analytic {want:.6e} mm ({:+.3} %)", 100.0 * (rms / want - 1.0));
    assert!((rms / want - 1.0).abs() < 0.01, "{rms} vs {want}");
}

/// Diffraction off, W311 (distortion) on an off-axis point: every ray of the point lands shifted
/// by ε = −(û/r_p) λ W311 H³ along the field direction (H = image height / sensor half-diagonal).
#[test]
fn seidel_w311_shifts_off_axis_image() {
    let (lens, ui) = lens();
    let w311 = 2.0;
    let optics = OpticsDesc { seidel: Seidel { w311, ..Default::default() }, ..Default::default() };
    let p = DVec3::new(15.0, -10.0, -1000.0);
    let cam = camera(ui, &optics);
    let geo = camera(ui, &OpticsDesc::default());
    let ideal = land(&geo, p, 0.5, 0.5, (0.5, 0.5)).unwrap().0;
    let got = land(&cam, p, 0.2, 0.7, (0.5, 0.5)).unwrap().0;
    // Image point in the lens frame: {I} axes are the camera's x, y (untilted sensor).
    let h_max = 0.5 * (SIZE_PX as f64 * PITCH_MM) * 2f64.sqrt();
    // The camera evaluates ε at the sensor point the ray serves (the landing point x̂): the ray
    // is the ideal one towards x̂ − ε(x̂), so x̂ = ideal + ε(x̂).
    let hv = got / h_max;
    let a = 0.5 * lens.exit_pupil_diameter_mm();
    let eps = -(ui / a) * LAMBDA_MM * w311 * hv.length().powi(2) * hv;
    let err = (got - ideal - eps).length();
    eprintln!("W311: shift {:?} mm, expected {eps:?}", got - ideal);
    assert!(eps.length() > 1e-4, "the shift must be measurable: {eps:?}");
    // 1e-6 relative: the Newton solve stops at 1e-9 mm object-side miss distance.
    assert!(err < 1e-6 * eps.length() + 1e-10, "{err} vs |ε| {}", eps.length());
}

/// Monotone-chain convex hull area.
fn hull_area(pts: &[DVec2]) -> f64 {
    let mut p: Vec<DVec2> = pts.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut h: Vec<DVec2> = Vec::new();
    for pass in 0..2 {
        let start = h.len();
        let it: Box<dyn Iterator<Item = &DVec2>> = if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in it {
            while h.len() >= start + 2 && cross(h[h.len() - 2], h[h.len() - 1], q) <= 0.0 {
                h.pop();
            }
            h.push(q);
        }
        h.pop();
    }
    0.5 * (0..h.len()).map(|i| h[i].perp_dot(h[(i + 1) % h.len()])).sum::<f64>()
}

/// A defocused point through an N-blade aperture images to the (inverted, scaled) N-gon: area
/// (convex hull) and orientation (phase of Σ r^(2N) e^(iNφ), which peaks at the vertices)
/// within 1 % (of the area; of the 360°/N symmetry period).
#[test]
fn defocused_point_images_to_the_aperture_polygon() {
    let (lens, ui) = lens();
    let us = ui * 1.02;
    let a = 0.5 * lens.exit_pupil_diameter_mm();
    for (blades, rot) in [(6u32, 10.0f64), (5, 7.0)] {
        let optics = OpticsDesc { aperture: ApertureDesc { blades, rotation_deg: rot, curvature: 0.0 }, ..Default::default() };
        let d = offsets(&point_image(&camera(us, &optics), P, 1 << 16));
        // Rays from the pupil converge to û_i and spread again: scale (û_s − û_i)/û_i, inverted.
        let s = (us - ui) / ui;
        let nf = blades as f64;
        let want_area = (s * a).powi(2) * 0.5 * nf * (2.0 * PI / nf).sin();
        let area = hull_area(&d);
        let m = d.iter().fold(DVec2::ZERO, |acc, v| {
            let (r, phi) = (v.length(), v.y.atan2(v.x));
            acc + (r / (s * a)).powf(2.0 * nf) * DVec2::new((nf * phi).cos(), (nf * phi).sin())
        });
        let got_deg = (m.y.atan2(m.x) / nf).to_degrees();
        let want_deg = rot + 180.0;
        let period = 360.0 / nf;
        let dev = ((got_deg - want_deg) / period + 0.5).rem_euclid(1.0) - 0.5;
        eprintln!("{blades} blades: area {area:.6e} vs {want_area:.6e} ({:+.3} %), orientation off by {:.4} of the period", 100.0 * (area / want_area - 1.0), dev);
        assert!((area / want_area - 1.0).abs() < 0.01, "{blades}: area {area} vs {want_area}");
        assert!(dev.abs() < 0.01, "{blades}: orientation {got_deg} vs {want_deg}");
    }
}

/// The in-focus diffraction PSF of the 6-blade aperture against the FFT reference (within 1 %).
#[test]
fn hexagon_diffraction_matches_fft_reference() {
    let (_, ui) = lens();
    let optics = OpticsDesc { aperture: ApertureDesc { blades: 6, rotation_deg: 0.0, curvature: 0.0 }, ..diffraction() };
    let d = offsets(&point_image(&camera(ui, &optics), P, N));
    let w = max_ee_error(&d, lambda_n(ui, LAMBDA_MM), &reference("hex6.json"), 8.0);
    eprintln!("hexagon: max |EE − reference| = {:.4} at {:.2} λN", w.0, w.1);
    assert!(w.0 < 0.01, "{w:?}");
}

/// Through the render driver: with per-channel diffraction and a 6-blade aperture, a uniform
/// white scene keeps its level per channel (channel selection × 3 is unbiased) at the aperture's
/// area fraction of the geometric camera's level, and the image is bit-identical at 1 and 2
/// threads. Tolerance 2 %: the per-sample value 3·w·[channel] has relative std √2, over
/// 64 × 64 × 16 samples that is 0.55 % (MC; Sobol stratifies the channel choice): 2 % ≥ 3.6σ
/// for the image mean, false-alarm rate < 3e-4 per channel. The same for the through-focus
/// path (disk + Z11, with a plane's depth probe through `render_probed`) at the geometric level.
#[test]
fn render_driver_uniform_scene_and_determinism() {
    use tiltlens::film::PathSample;
    use tiltlens::render::render;
    use tiltlens::settings::DriverConfig;
    let (_, ui) = lens();
    let mk = |optics: &OpticsDesc| {
        let (lens, _) = lens();
        let sensor = SensorPose::new(lens.exit_pupil_mm + ui, Rotation::IDENTITY).unwrap();
        let grid = SensorGrid::new(0.1, 64, 64).unwrap();
        PupilCamera::new(lens, LensPose { rotation: Rotation::from_tilts_deg(4.0, 0.0).unwrap() }, sensor, grid, Radiometry::Irradiance, DMat4::IDENTITY).unwrap().with_optics(optics).unwrap()
    };
    let optics = OpticsDesc {
        diffraction: true,
        wavelength_nm: vec![610.0, 550.0, 465.0],
        zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }],
        aperture: ApertureDesc { blades: 6, rotation_deg: 0.0, curvature: 0.0 },
        ..Default::default()
    };
    let wave = mk(&optics);
    let geo = mk(&OpticsDesc::default());
    let run = |cam: &PupilCamera, threads: usize| {
        let opts = DriverConfig { spp: 16, seed: 3, threads: Some(threads), ..Default::default() };
        render(cam, &opts, false, |_, _| PathSample::miss([1.0; 3])).unwrap()
    };
    let mean = |r: &tiltlens::render::RenderResult| {
        let mut m = [0.0f64; 3];
        for p in &r.film.pixels {
            #[allow(clippy::needless_range_loop)] // c indexes the channel of each pixel mean and the sum alike
            for c in 0..3 {
                m[c] += p.mean[c] / r.film.pixels.len() as f64;
            }
        }
        m
    };
    let (w1, g) = (run(&wave, 1), run(&geo, 1));
    let (mw, mg) = (mean(&w1), mean(&g));
    let frac = 1.5 * 3f64.sqrt() / PI;
    eprintln!("uniform scene: wave {mw:?}, geometric {mg:?} × area fraction {frac:.5}");
    for c in 0..3 {
        assert!((mw[c] / (mg[c] * frac) - 1.0).abs() < 0.02, "channel {c}: {mw:?} vs {mg:?}");
    }
    let w2 = run(&wave, 2);
    let bits = |r: &tiltlens::render::RenderResult| r.film.pixels.iter().flat_map(|p| p.mean.iter().map(|v| v.to_bits())).collect::<Vec<u64>>();
    assert_eq!(bits(&w1), bits(&w2), "thread count changed the image");
    // The through-focus path (disk + Z11, symmetric) with the depth probe of a plane 1000 mm in
    // front (render_probed): same level as the geometric camera (no area fraction; same 2 %
    // tolerance and false-alarm rate) and the same bits at 1 and 2 threads.
    let tf = mk(&OpticsDesc { aperture: ApertureDesc::default(), ..optics.clone() });
    assert!(tf.probes_depth());
    let run_probed = |threads: usize| {
        let opts = DriverConfig { spp: 16, seed: 3, threads: Some(threads), ..Default::default() };
        let probe = |o: DVec3, d: DVec3| Some((-1000.0 - o.z) / d.z).filter(|t| *t > 0.0);
        tiltlens::render::render_probed(&tf, &opts, false, |_, _| PathSample::miss([1.0; 3]), probe).unwrap()
    };
    let (t1, t2) = (run_probed(1), run_probed(2));
    let mt = mean(&t1);
    eprintln!("uniform scene, through focus: {mt:?} vs geometric {mg:?}");
    for c in 0..3 {
        assert!((mt[c] / mg[c] - 1.0).abs() < 0.02, "channel {c}: {mt:?} vs {mg:?}");
    }
    assert_eq!(bits(&t1), bits(&t2), "thread count changed the through-focus image");
}

/// `[camera.optics]` in a scene file: parsed into CameraDesc (and so into sidecars), defaults
/// off, and bad keys / values are errors naming the key.
#[test]
fn scene_keys_and_errors() {
    use tiltlens::scene::description::load_scene_file;
    let base = r#"
[camera.lens]
focal_length_mm = 24.0
f_number = 4.0
[camera.sensor]
focus_mm = 1000.0
pixel_pitch_mm = 0.01
width_px = 16
height_px = 12
"#;
    let load = |extra: &str| {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("scene.toml");
        std::fs::write(&p, format!("{base}{extra}")).unwrap();
        load_scene_file(&p).map(|s| s.camera_desc.optics)
    };
    assert_eq!(load("").unwrap(), OpticsDesc::default());
    let o = load(
        r#"
[camera.optics]
diffraction = true
wavelength_nm = [610, 550, 465]
zernike_standard = [{ noll = 11, waves = 0.126 }]
seidel = { w040 = 0.5, w131 = 0.1 }
aperture = { blades = 6, rotation_deg = 15, curvature = 0.25 }
"#,
    )
    .unwrap();
    assert!(o.diffraction);
    assert_eq!(o.wavelength_nm, vec![610.0, 550.0, 465.0]);
    assert_eq!(o.zernike_standard, vec![ZernikeCoefficient { noll: 11, waves: 0.126 }]);
    assert_eq!((o.seidel.w040, o.seidel.w131, o.seidel.w222), (0.5, 0.1, 0.0));
    assert_eq!(o.aperture, ApertureDesc { blades: 6, rotation_deg: 15.0, curvature: 0.25 });
    assert_eq!(load("[camera.optics]
wavelength_nm = 633
").unwrap().wavelength_nm, vec![633.0]);
    for (extra, key) in [
        ("[camera.optics]
bogus = 1
", "camera.optics.bogus"),
        ("[camera.optics]
diffraction = 1
", "camera.optics.diffraction"),
        ("[camera.optics]
wavelength_nm = [500, 600]
", "camera.optics.wavelength_nm"),
        ("[camera.optics]
wavelength_nm = -5
", "camera.optics.wavelength_nm[0]"),
        ("[camera.optics]
zernike_standard = [{ noll = 0, waves = 1 }]
", "camera.optics.zernike_standard[0].noll"),
        ("[camera.optics]
zernike_standard = [{ noll = 4, wave = 1 }]
", "camera.optics.zernike_standard[0].wave"),
        ("[camera.optics]
seidel = { w050 = 1 }
", "camera.optics.seidel.w050"),
        ("[camera.optics]
seidel = { w040 = nan }
", "camera.optics.seidel.w040"),
        ("[camera.optics]
aperture = { blades = 2 }
", "camera.optics.aperture.blades"),
        ("[camera.optics]
aperture = { blades = 6, curvature = 1.5 }
", "camera.optics.aperture.curvature"),
    ] {
        match load(extra) {
            Err(tiltlens::Error::InvalidParameter { key: k, .. }) => assert_eq!(k, key, "{extra}"),
            other => panic!("{extra}: expected InvalidParameter naming {key}, got {other:?}"),
        }
    }
    // A pinhole has no pupil to shape or diffract through.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("scene.toml");
    std::fs::write(&p, base.replace("f_number = 4.0", "entrance_pupil_diameter_mm = 0.0") + "[camera.optics]\ndiffraction = true\n").unwrap();
    match load_scene_file(&p) {
        Err(tiltlens::Error::InvalidParameter { key, .. }) => assert_eq!(key, "camera.optics"),
        other => panic!("pinhole with optics: {:?}", other.map(|_| ())),
    }
    match load("[camera.optics]
zernike_standard = [{ noll = 4 }]
") {
        Err(tiltlens::Error::MissingKey { key, .. }) => assert_eq!(key, "camera.optics.zernike_standard[0].waves"),
        other => panic!("{other:?}"),
    }
}

/// Tilted lens (m_p = 2, pivot off the pupils) and tilted sensor, rotated camera placement, all
/// Seidel terms, no diffraction: every wave-optics ray equals the one built here by the per-ray
/// route — the ideal object-side line through e = E + R(a ρ⃗)/m_p and the collineation
/// conjugate of x̂ − R(ε, 0), ε = −(û/r_p) λ ∇W with û and the field taken in the lens frame —
/// to 1e-9 (the two are f64 evaluations of the same formulas in a different order).
#[test]
fn tilted_lens_and_sensor_rays_match_the_per_ray_construction() {
    use tiltlens::optics::imaging::{inverse_collineation, pupil_centres};
    use tiltlens::optics::wavefront::transverse_ray_aberration_mm;
    let lens = PupilLens { pupil_magnification: 2.0, entrance_pupil_mm: 5.0, ..PupilLens::default() };
    let pose = LensPose { rotation: Rotation::from_tilts_deg(6.0, -2.0).unwrap() };
    let sensor = SensorPose::new(lens.exit_pupil_mm + 24.6, Rotation::from_tilts_deg(3.0, 1.5).unwrap()).unwrap();
    let grid = SensorGrid::new(0.02, 320, 240).unwrap();
    let world = DMat4::from_rotation_translation(glam::DQuat::from_euler(glam::EulerRot::XYZ, 0.2, -0.5, 0.9), DVec3::new(5.0, -7.0, 100.0));
    let seidel = Seidel { w040: 0.7, w131: -0.4, w222: 0.3, w220: 0.2, w311: 0.5 };
    let optics = OpticsDesc { seidel, zernike_standard: vec![ZernikeCoefficient { noll: 8, waves: 0.3 }], ..Default::default() };
    let cam = PupilCamera::new(lens, pose, sensor, grid, Radiometry::Irradiance, world).unwrap().with_optics(&optics).unwrap();
    let r = pose.rotation.0;
    let (ep, xp) = pupil_centres(&lens, &pose);
    let a = 0.5 * lens.exit_pupil_diameter_mm();
    let coll = inverse_collineation(&lens, &pose);
    let wf = optics.wavefront();
    let h_max = 0.5 * grid.width_mm().hypot(grid.height_mm());
    let mut checked = 0;
    let mut max_shift: f64 = 0.0;
    for k in 0..500u32 {
        let f = |m: u32| ((k.wrapping_mul(2_654_435_761).wrapping_add(m * 40_503)) % 10_007) as f64 / 10_007.0;
        let (col, row, pu, pv) = (320.0 * f(1), 240.0 * f(2), f(3), f(4));
        let Some(ray) = cam.generate_ray(col, row, pu, pv) else { continue };
        let (dx, dy) = tiltlens::sampling::concentric_disk(pu, pv);
        let s = grid.sensor_from_pixel(col, row);
        let xh = sensor.camera_from_sensor(s.x, s.y);
        let q = r.transpose() * (xh - xp);
        let (_, gx, gy) = wf.eval(dx, dy, (q.x / h_max, q.y / h_max));
        let eps = transverse_ray_aberration_mm((gx, gy), LAMBDA_MM, q.z, a);
        max_shift = max_shift.max(eps.0.hypot(eps.1));
        let target = xh - r * DVec3::new(eps.0, eps.1, 0.0);
        let x = coll * target.extend(1.0);
        let e = ep + r * DVec3::new(dx * a, dy * a, 0.0) / lens.pupil_magnification;
        let mut d = x.truncate() - x.w * e;
        if d.dot(r.z_axis) > 0.0 {
            d = -d;
        }
        let (o_w, d_w) = (world.transform_point3(e), world.transform_vector3(d).normalize());
        assert!((ray.origin - o_w).length() < 1e-9 * o_w.length().max(1.0), "origin");
        assert!((ray.direction - d_w).length() < 1e-9, "direction {:?} vs {d_w:?}", ray.direction);
        checked += 1;
    }
    assert!(checked > 450, "{checked}");
    // The aberrations are not negligible here (the comparison can fail): |ε| up to tens of µm.
    assert!(max_shift > 0.01, "max |ε| {max_shift}");
}

/// The rectangle [x0, x1] × [−h, h] at depth z facing +z (two triangles of `material`).
fn add_rect(s: &mut tiltlens::scene::Scene, x0: f32, x1: f32, h: f32, z: f32, material: u32) {
    let b = s.positions.len() as u32;
    for (x, y) in [(x0, -h), (x1, -h), (x1, h), (x0, h)] {
        s.push_vertex(glam::Vec3::new(x, y, z), Some(glam::Vec3::Z), None);
    }
    s.triangles.push(tiltlens::scene::Triangle { v: [b, b + 1, b + 2], material });
    s.triangles.push(tiltlens::scene::Triangle { v: [b, b + 2, b + 3], material });
}

/// The through-focus depth probe sees what the camera sees (README "Diffraction, aberrations
/// and aperture shape"): an edge (an emissive half-plane x ≥ 0 at P's depth, 1000 mm, its image
/// 2 waves out of focus) seen through a fully transparent alpha-masked quad at 800 mm renders
/// the same edge profile as without the quad — the probe passes the mask as camera rays do, so
/// every pixel's W020 is the half-plane's. Bound 0.02 (THROUGH_FOCUS_BOUND, in units of the
/// edge's plateau): both renders draw the same sampler numbers, so they differ only through the
/// probed depth's f32 rounding across the pass-through (measured: 0, the images are identical). The control, the
/// old closest-hit probe (`accel.intersect`: the quad's depth, several waves off), must differ by
/// more than 0.1 at some column (measured 0.262: the test can fail). `first_visible_distance` itself: masked
/// (alpha 0 / 1) and blended (coverage 0.3 / 0.7 against 0.5) quads, and the plain closest hit
/// without alpha.
#[test]
fn depth_probe_sees_through_alpha_masks() {
    use glam::Vec3;
    use tiltlens::accel::{Accel, Ray};
    use tiltlens::integrator::Integrator;
    use tiltlens::scene::{AlphaMode, Material, Scene};
    use tiltlens::settings::{DriverConfig, IntegratorConfig, RenderConfig};
    let quad = add_rect;
    // Material 0: the emitter; 1: the alpha quad (mode, alpha).
    let scene = |front: Option<(AlphaMode, f32)>| {
        let mut s = Scene::default();
        s.materials.push(Material { name: "edge".into(), base_color: [0.0; 3], emission: [1.0; 3], two_sided: true, ..Default::default() });
        quad(&mut s, 0.0, 300.0, 300.0, P.z as f32, 0);
        if let Some((alpha_mode, alpha)) = front {
            s.materials.push(Material { name: "mask".into(), base_color: [0.5; 3], two_sided: true, alpha_mode, alpha, ..Default::default() });
            quad(&mut s, -300.0, 300.0, 300.0, -800.0, 1);
        }
        s
    };
    let ray = Ray::new(Vec3::new(1.0, 0.5, 0.0), Vec3::NEG_Z);
    let settings = IntegratorConfig { max_depth: 1, russian_roulette_depth: 5 }; // black BSDFs: emission only
    for (front, want) in [
        (None, 1000.0),
        (Some((AlphaMode::Opaque, 1.0)), 800.0),
        (Some((AlphaMode::Mask, 0.0)), 1000.0),
        (Some((AlphaMode::Mask, 1.0)), 800.0),
        (Some((AlphaMode::Blend, 0.3)), 1000.0),
        (Some((AlphaMode::Blend, 0.7)), 800.0),
    ] {
        let s = scene(front);
        let accel = Accel::build(&s).unwrap();
        let got = Integrator::new(&s, &accel, settings).first_visible_distance(&ray).unwrap();
        assert!((got - want).abs() < 1e-3, "{front:?}: {got} vs {want}");
        if front.is_none() || front.unwrap().0 == AlphaMode::Opaque {
            assert_eq!(Some(got), accel.intersect(&ray).map(|h| h.t), "without alpha the probe is the closest hit");
        }
    }
    // The edge through the transparent mask, rendered through the pipeline's probe.
    let (lens, ui) = lens();
    let (w, h) = (96u32, 4u32);
    let sensor = SensorPose::new(lens.exit_pupil_mm + sensor_for_signed_defocus(ui, 2.0), Rotation::IDENTITY).unwrap();
    let cam = PupilCamera::new(lens, LensPose { rotation: Rotation::IDENTITY }, sensor, SensorGrid::new(0.001, w, h).unwrap(), Radiometry::Irradiance, DMat4::IDENTITY)
        .unwrap()
        .with_optics(&OpticsDesc { zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }], ..diffraction() })
        .unwrap();
    assert!(cam.probes_depth());
    let config = RenderConfig { integrator: settings, driver: DriverConfig { spp: 256, seed: 5, threads: Some(2), ..Default::default() }, ..Default::default() };
    let profile = |r: &tiltlens::render::RenderResult| (0..w as usize).map(|c| (0..h as usize).map(|row| r.film.pixels[row * w as usize + c].mean[0]).sum::<f64>() / h as f64).collect::<Vec<f64>>();
    let render = |s: &Scene, closest_hit: bool| {
        let accel = Accel::build(s).unwrap();
        if closest_hit {
            let integ = Integrator::new(s, &accel, settings);
            let probe = |o: DVec3, d: DVec3| accel.intersect(&Ray::new(o.as_vec3(), d.as_vec3())).map(|h| h.t as f64);
            profile(&tiltlens::render::render_probed(&cam, &config.driver, false, |r, smp| integ.li(&Ray::new(r.origin.as_vec3(), r.direction.as_vec3()), smp), probe).unwrap())
        } else {
            profile(&tiltlens::pipeline::render_scene(s, &accel, &cam, &config, false).unwrap())
        }
    };
    let masked = scene(Some((AlphaMode::Mask, 0.0)));
    let (plain, through, old) = (render(&scene(None), false), render(&masked, false), render(&masked, true));
    let plateau = plain.iter().cloned().fold(0.0, f64::max);
    assert!(plain[0] < 0.01 * plateau && plain[w as usize - 1] > 0.95 * plateau, "the edge's blur must fit the film: {plain:?}");
    let worst = |p: &[f64]| p.iter().zip(&plain).map(|(a, b)| (a - b).abs() / plateau).fold(0.0, f64::max);
    let (d_through, d_old) = (worst(&through), worst(&old));
    eprintln!("edge behind a transparent mask: max |Δ profile| / plateau {d_through:.2e} (through the mask), {d_old:.3} (closest-hit probe)");
    assert!(d_through < THROUGH_FOCUS_BOUND, "{d_through}");
    assert!(d_old > 0.1, "the control must see the quad's defocus: {d_old}");
}

/// What one depth per pixel does at an occlusion edge (README "Diffraction, aberrations and
/// aperture shape"): an in-focus emissive half-plane (x ≤ 0 at 1000 mm, radiance 1) in front of
/// a black plane at 2000 mm (≈ 11 waves out of focus). Pixels whose chief ray meets the
/// background aim their samples at background points with the background's wide PSF, and the
/// pupil rays towards those points that cross the near plane inside the half-plane see it: the
/// in-focus edge gets a halo on the background side. The reference is the convolution path (no
/// depth: the in-focus PSF, exact for the in-focus half-plane), rendered with the same sampler
/// numbers. Pinned here: on the foreground side, 3 px (6 µm ≈ 4.4 λN) or more from the edge,
/// the two agree within THROUGH_FOCUS_BOUND (their pixels probe the in-focus plane: the same
/// PSF; measured 0.0090); the halo's height (measured 0.423 of the plateau next to the edge,
/// falling to 0.01 at ≈ 45 px; the convolution reference falls to 0.08 within 2 px) must stay
/// below 0.5, its ceiling (half the background's blur disc is inside the half-plane at the
/// edge). A model that fixed edges would have to update this and
/// the README.
#[test]
fn occlusion_edge_of_an_in_focus_plane_over_a_defocused_one() {
    use tiltlens::accel::{Accel, Ray};
    use tiltlens::integrator::Integrator;
    use tiltlens::scene::{Material, Scene};
    use tiltlens::settings::{DriverConfig, IntegratorConfig, RenderConfig};
    let mut s = Scene::default();
    s.materials.push(Material { name: "front".into(), base_color: [0.0; 3], emission: [1.0; 3], two_sided: true, ..Default::default() });
    s.materials.push(Material { name: "back".into(), base_color: [0.0; 3], two_sided: true, ..Default::default() });
    add_rect(&mut s, -600.0, 0.0, 600.0, P.z as f32, 0);
    add_rect(&mut s, -1200.0, 1200.0, 1200.0, 2.0 * P.z as f32, 1);
    let accel = Accel::build(&s).unwrap();
    let settings = IntegratorConfig { max_depth: 1, russian_roulette_depth: 5 };
    let integ = Integrator::new(&s, &accel, settings);
    let (lens, ui) = lens();
    let (w, h, pitch) = (96u32, 4u32, 0.002);
    let sensor = SensorPose::new(lens.exit_pupil_mm + ui, Rotation::IDENTITY).unwrap();
    let cam = PupilCamera::new(lens, LensPose { rotation: Rotation::IDENTITY }, sensor, SensorGrid::new(pitch, w, h).unwrap(), Radiometry::Irradiance, DMat4::IDENTITY)
        .unwrap()
        .with_optics(&OpticsDesc { zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }], ..diffraction() })
        .unwrap();
    let spp = 256u32;
    let config = RenderConfig { integrator: settings, driver: DriverConfig { spp, seed: 5, threads: Some(2), ..Default::default() }, ..Default::default() };
    let r = tiltlens::pipeline::render_scene(&s, &accel, &cam, &config, false).unwrap();
    let through: Vec<f64> = (0..w as usize).map(|c| (0..h as usize).map(|row| r.film.pixels[row * w as usize + c].mean[0]).sum::<f64>() / h as f64).collect();
    // The convolution path, the render loop's sample layout (dims 0–1 position, 2–3 pupil,
    // 4–5 PSF) with no depth.
    let conv: Vec<f64> = (0..w as usize)
        .map(|c| {
            let mut sum = 0.0;
            for row in 0..h as usize {
                let mut smp = PixelSampler::new(SamplerKind::Sobol, (row * w as usize + c) as u64, 0, 5);
                for i in 0..spp as u64 {
                    smp.start_sample(i);
                    let (jx, jy) = smp.next_2d();
                    let (pu, pv) = smp.next_2d();
                    let psf = smp.next_2d();
                    if let Some(ray) = cam.generate_ray_psf(c as f64 + jx, row as f64 + jy, pu, pv, psf, None) {
                        sum += ray.weight * integ.li(&Ray::new(ray.origin.as_vec3(), ray.direction.as_vec3()), &mut smp).rgb[0] as f64;
                    }
                }
            }
            sum / (h * spp) as f64
        })
        .collect();
    let plateau = conv.iter().cloned().fold(0.0, f64::max);
    // The image is upright: the half-plane x ≤ 0 is on the left, columns < w/2.
    let edge = w as usize / 2;
    let front = (0..edge - 3).map(|c| (through[c] - conv[c]).abs() / plateau).fold(0.0, f64::max);
    let halo = (edge + 3..w as usize).map(|c| (through[c] - conv[c]) / plateau).fold(0.0, f64::max);
    let halo_energy: f64 = (edge..w as usize).map(|c| (through[c] - conv[c]) / plateau).sum::<f64>() * pitch / lambda_n(ui, LAMBDA_MM);
    let width = |p: &[f64]| p.iter().filter(|&&v| v > 0.1 * plateau && v < 0.9 * plateau).count();
    eprintln!(
        "occlusion edge: foreground side max |Δ| {front:.4}; background side halo max {halo:.3} of the plateau, excess energy {halo_energy:.2} λN × plateau; 10–90 % columns: through focus {}, convolution {}",
        width(&through),
        width(&conv)
    );
    assert!(front < THROUGH_FOCUS_BOUND, "foreground side: {front}");
    assert!(halo < 0.5, "halo {halo}");
}

/// Through focus the blur of a sample is its PSF offset's alone (every pupil ray of the sample
/// meets one object point), so the render loop gives the offset the sampler's dimensions 2–3,
/// which Sobol' stratifies jointly with the pixel position (0–1); on 4–5, as before, the
/// Zemax-grade image converged at about the Monte Carlo rate (README "Speed against error of the
/// Zemax-grade stack"). A sinusoidal plane 1000 mm in front, 3 waves of defocus + Z11 (blur ≈ 4
/// px), 48 x 48 px of 5 µm: RMSE at 16 and 256 spp against a 4096-spp render of another seed.
/// Monte Carlo would give a ratio of 4 (√16). Deterministic for the code (the Sobol' sampler):
/// measured 8.04 with the offset on 2–3 and 4.47 with it on 4–5 (so the bound of 6 fails for
/// that layout); with a checker pattern instead, 5.65 against 4.49 (not asserted).
#[test]
fn through_focus_render_keeps_the_sobol_stratification() {
    use tiltlens::film::PathSample;
    use tiltlens::render::{render_probed, RenderResult};
    use tiltlens::settings::DriverConfig;
    let (lens, _) = lens();
    let us = sensor_for_defocus(3.0);
    let sensor = SensorPose::new(lens.exit_pupil_mm + us, Rotation::IDENTITY).unwrap();
    let optics = OpticsDesc { zernike_standard: vec![ZernikeCoefficient { noll: 11, waves: 0.126 }], ..diffraction() };
    let cam = PupilCamera::new(lens, LensPose { rotation: Rotation::IDENTITY }, sensor, SensorGrid::new(0.005, 48, 48).unwrap(), Radiometry::Irradiance, DMat4::IDENTITY)
        .unwrap()
        .with_optics(&optics)
        .unwrap();
    assert!(cam.probes_depth());
    // The plane's pattern: period ≈ 6 px at the sensor (1 px ≈ 0.2 mm at 1000 mm).
    let period_mm = 1.2;
    let li = |r: &tiltlens::camera::CameraRay, _: &mut PixelSampler| {
        let t = (P.z - r.origin.z) / r.direction.z;
        let q = r.origin + r.direction * t;
        let k = 2.0 * PI / period_mm;
        let v = 0.5 + 0.25 * ((k * q.x).sin() + (0.7 * k * q.y).cos());
        PathSample::miss([v as f32; 3])
    };
    let probe = |o: DVec3, d: DVec3| Some((P.z - o.z) / d.z).filter(|t| *t > 0.0);
    let run = |spp: u32, seed: u64| render_probed(&cam, &DriverConfig { spp, seed, ..Default::default() }, false, li, probe).unwrap();
    let reference = run(4096, 11);
    let rmse = |r: &RenderResult| {
        let n = r.film.pixels.len() as f64;
        (r.film.pixels.iter().zip(&reference.film.pixels).map(|(a, b)| (a.mean[0] - b.mean[0]).powi(2)).sum::<f64>() / n).sqrt()
    };
    let (e16, e256) = (rmse(&run(16, 3)), rmse(&run(256, 3)));
    eprintln!("through-focus convergence: RMSE 16 spp {e16:.5}, 256 spp {e256:.5}, ratio {:.2} (Monte Carlo: 4)", e16 / e256);
    assert!(e16 / e256 > 6.0, "RMSE ratio {:.2} for 16x the samples: no better than Monte Carlo", e16 / e256);
}
