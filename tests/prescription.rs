//! Prescription files, paraxial analysis and the basic behaviour of the real ray tracer.
//!
//! Expected values come from thin-lens algebra (Gaussian imaging of the stop through each
//! ideal lens), Snell's law for a plane-parallel plate, and the published focal lengths in the
//! lens-file headers — never from the code under test.

use glam::{DVec2, DVec3};
use std::path::{Path, PathBuf};
use tiltlens::optics::Rotation;
use tiltlens::prescription::trace::{spot_on_sensor, Clipping, LensPlacement, PupilSampling, Ray, Tracer};
use tiltlens::prescription::{
    analyse, load_prescription, load_pupil_lens, parse_prescription, Prescription, PrescriptionFormat, Surface,
    SurfaceKind,
};

fn lens_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/lenses").join(name)
}

/// Thin-lens algebra for two ideal lenses f1, f2 a distance d apart with the stop at s behind
/// the first: (f, EP position, EP diameter factor, XP position, XP diameter factor, F, F').
struct TwoLens {
    f: f64,
    ep: f64,
    ep_mag: f64,
    xp: f64,
    xp_mag: f64,
    front_focus: f64,
    rear_focus: f64,
}

fn two_lens(f1: f64, f2: f64, d: f64, s: f64) -> TwoLens {
    // Combined power of two thin lenses.
    let f = 1.0 / (1.0 / f1 + 1.0 / f2 - d / (f1 * f2));
    // Stop seen through lens 1 from the front: object distance s (reversed light), Gaussian
    // 1/v = 1/f1 − 1/s; the image is virtual, |v| behind lens 1; magnification v/s.
    let v1 = 1.0 / (1.0 / f1 - 1.0 / s);
    let ep = -v1;
    let ep_mag = (v1 / s).abs();
    // Stop seen through lens 2 from the back: object d − s in front of lens 2.
    let u2 = -(d - s);
    let v2 = 1.0 / (1.0 / f2 + 1.0 / u2);
    let xp = d + v2;
    let xp_mag = (v2 / u2).abs();
    // Focal points: back focal distance f2 (f1 − d)/(f1 + f2 − d), front likewise.
    let bfd = f2 * (f1 - d) / (f1 + f2 - d);
    let ffd = f1 * (f2 - d) / (f1 + f2 - d);
    TwoLens { f, ep, ep_mag, xp, xp_mag, front_focus: -ffd, rear_focus: d + bfd }
}

fn close(a: f64, b: f64, tol: f64, what: &str) {
    assert!((a - b).abs() <= tol, "{what}: {a} vs {b} (tol {tol})");
}

#[test]
fn paper_lens_mp1_paraxial_matches_thin_lens_algebra() {
    let p = load_prescription(&lens_path("paper_f24_mp1.toml")).unwrap();
    let a = analyse(&p).unwrap();
    let t = two_lens(40.0, 30.0, 20.0, 11.43);
    let stop_d = 7.14;
    close(a.focal_length_mm, t.f, 1e-12, "f");
    close(a.entrance_pupil_mm, t.ep, 1e-12, "EP");
    close(a.exit_pupil_mm, t.xp, 1e-12, "XP");
    close(a.entrance_pupil_diameter_mm, stop_d * t.ep_mag, 1e-12, "EP diameter");
    close(a.exit_pupil_diameter_mm, stop_d * t.xp_mag, 1e-12, "XP diameter");
    close(a.pupil_magnification, t.xp_mag / t.ep_mag, 1e-12, "m_p");
    close(a.front_focal_point_mm, t.front_focus, 1e-12, "F");
    close(a.rear_focal_point_mm, t.rear_focus, 1e-12, "F'");
    close(a.front_principal_plane_mm, t.front_focus + t.f, 1e-12, "H");
    close(a.rear_principal_plane_mm, t.rear_focus - t.f, 1e-12, "H'");
    close(a.f_number, t.f / (stop_d * t.ep_mag), 1e-12, "N");
    // The paper's rounded numbers (README): f = 24, m_p ≈ 1, EP 16.0 Ø10.0, XP 8.0 Ø10.0.
    close(a.focal_length_mm, 24.0, 1e-12, "paper f");
    close(a.pupil_magnification, 1.0, 1e-3, "paper m_p");
    close(a.entrance_pupil_mm, 16.0, 0.01, "paper EP");
    close(a.exit_pupil_mm, 8.0, 0.01, "paper XP");
    close(a.entrance_pupil_diameter_mm, 10.0, 0.01, "paper EP Ø");
    close(a.exit_pupil_diameter_mm, 10.0, 0.01, "paper XP Ø");
    // The pupil lens reproduces the cardinal points from its pupils (F = E − f/m_p, F' = Ê + m_p f).
    let l = load_pupil_lens(&lens_path("paper_f24_mp1.toml")).unwrap();
    close(l.front_focal_point_mm(), t.front_focus, 1e-9, "pupil-lens F");
    close(l.rear_focal_point_mm(), t.rear_focus, 1e-9, "pupil-lens F'");
    // JSON output works.
    let j = serde_json::to_value(&a).unwrap();
    assert!(j.get("entrance_pupil_mm").is_some());
}

#[test]
fn paper_lens_mp2_paraxial_matches_thin_lens_algebra() {
    let p = load_prescription(&lens_path("paper_f24_mp2.toml")).unwrap();
    let a = analyse(&p).unwrap();
    let t = two_lens(40.0, 30.0, 20.0, 3.636);
    close(a.focal_length_mm, 24.0, 1e-12, "f");
    close(a.entrance_pupil_mm, t.ep, 1e-12, "EP");
    close(a.exit_pupil_mm, t.xp, 1e-12, "XP");
    close(a.pupil_magnification, t.xp_mag / t.ep_mag, 1e-12, "m_p");
    close(a.pupil_magnification, 2.0, 1e-3, "paper m_p ≈ 2");
    let l = load_pupil_lens(&lens_path("paper_f24_mp2.toml")).unwrap();
    close(l.front_focal_point_mm(), t.front_focus, 1e-9, "pupil-lens F");
    close(l.rear_focal_point_mm(), t.rear_focus, 1e-9, "pupil-lens F'");
}

#[test]
fn bundled_pbrt_lenses_parse_and_have_their_published_focal_lengths() {
    // (file, surfaces, stop index, nominal focal length from the header, tolerance).
    // Catalogue designs are nominal: their stated EFL holds to a few per cent.
    for (file, n, stop, f_nom) in [
        ("dgauss_50mm.dat", 11, 5, 50.0),
        ("telephoto_250mm.dat", 7, 3, 250.0),
        ("wide_22mm.dat", 13, 5, 22.0),
    ] {
        let p = load_prescription(&lens_path(file)).unwrap();
        assert_eq!(p.surfaces.len(), n, "{file}");
        assert_eq!(p.stop_index(), stop, "{file}");
        let a = analyse(&p).unwrap();
        println!(
            "{file}: f = {:.4} mm, EP {:.3} Ø{:.3}, XP {:.3} Ø{:.3}, m_p {:.4}, N {:.3}",
            a.focal_length_mm,
            a.entrance_pupil_mm,
            a.entrance_pupil_diameter_mm,
            a.exit_pupil_mm,
            a.exit_pupil_diameter_mm,
            a.pupil_magnification,
            a.f_number
        );
        assert!((a.focal_length_mm - f_nom).abs() < 0.05 * f_nom, "{file}: f = {}", a.focal_length_mm);
        assert!(a.pupil_magnification > 0.0);
    }
}

#[test]
fn pbrt_text_parse_order_eta_and_comments() {
    let text = "# header\n\n  50.0 5.0 1.5 20 # a comment\n-50 2 0 20\n0 3 0 10\n";
    let p = parse_prescription(text, PrescriptionFormat::Pbrt, Path::new("x.dat")).unwrap();
    assert_eq!(p.surfaces.len(), 3);
    assert_eq!(p.surfaces[0].kind, SurfaceKind::Sphere { radius_mm: 50.0, index_after: 1.5 });
    assert_eq!(p.surfaces[0].thickness_mm, 5.0);
    assert_eq!(p.surfaces[0].semi_diameter_mm, 10.0);
    // eta 0 means air.
    assert_eq!(p.surfaces[1].kind, SurfaceKind::Sphere { radius_mm: -50.0, index_after: 1.0 });
    // A stop cannot change the medium (it does not refract).
    let e = parse_prescription("50 5 1.5 20\n0 3 0 10\n-50 0 1 20\n", PrescriptionFormat::Pbrt, Path::new("y.dat"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("y.dat") && e.contains("line 2"), "{e}");
    // Biconvex lens with the stop in air behind it.
    let text = "50 5 1.5 20\n-50 2 1 20\n0 3 0 10\n";
    let p = parse_prescription(text, PrescriptionFormat::Pbrt, Path::new("z.dat")).unwrap();
    assert_eq!(p.surfaces[1].kind, SurfaceKind::Sphere { radius_mm: -50.0, index_after: 1.0 });
    assert_eq!(p.surfaces[2].kind, SurfaceKind::Stop);
    assert_eq!(p.surfaces[2].semi_diameter_mm, 5.0);
    // Lensmaker's thick-lens formula: 1/f = (n − 1)[1/R1 − 1/R2 + (n − 1) t/(n R1 R2)].
    let (n, r1, r2, t) = (1.5f64, 50.0f64, -50.0f64, 5.0f64);
    let f = 1.0 / ((n - 1.0) * (1.0 / r1 - 1.0 / r2 + (n - 1.0) * t / (n * r1 * r2)));
    close(analyse(&p).unwrap().focal_length_mm, f, 1e-10, "thick lens f");
}

fn toml_err(text: &str) -> String {
    let e = parse_prescription(text, PrescriptionFormat::Toml, Path::new("bad_lens.toml")).unwrap_err();
    let s = e.to_string();
    assert!(s.contains("bad_lens.toml"), "error does not name the file: {s}");
    s
}

#[test]
fn bad_toml_inputs_give_errors_naming_file_surface_and_key() {
    let s = toml_err("[[surface]\nkind = 'stop'");
    assert!(s.contains("malformed TOML"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'mirror'\nthickness_mm = 1\n");
    assert!(s.contains("surface 1") && s.contains("mirror") && s.contains("kind"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\nthickness_mm = 1\n[[surface]]\nkind = 'ideal'\nthickness_mm = 1\n");
    assert!(s.contains("surface 2") && s.contains("focal_length_mm") && s.contains("missing"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nthickness_mm = 1\n");
    assert!(s.contains("surface 1") && s.contains("semi_diameter_mm"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nsemi_diameter_mm = -2\nthickness_mm = 1\n");
    assert!(s.contains("surface 1") && s.contains("semi_diameter_mm") && s.contains("-2"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'ideal'\nfocal_length_mm = 0\nthickness_mm = 1\n[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\n");
    assert!(s.contains("surface 1") && s.contains("focal_length_mm"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'ideal'\nfocal_length_mm = nan\nthickness_mm = 1\n[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\n");
    assert!(s.contains("surface 1") && s.contains("focal_length_mm") && s.contains("NaN"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'sphere'\nradius_mm = 10\nindex_after = 1\nthickness_mm = nan\n[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\n");
    assert!(s.contains("surface 1") && s.contains("thickness_mm"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\nthickness_mm = 1\nfocal_length_mm = 3\n");
    assert!(s.contains("surface 1") && s.contains("unknown key `focal_length_mm`"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\nthickness_mm = 'far'\n");
    assert!(s.contains("thickness_mm") && s.contains("number"), "{s}");

    let s = toml_err("focal = 3\n[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\n");
    assert!(s.contains("unknown top-level key `focal`"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'ideal'\nfocal_length_mm = 10\nthickness_mm = 1\n");
    assert!(s.contains("no aperture stop"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\nthickness_mm = 1\n[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\n");
    assert!(s.contains("more than one aperture stop"), "{s}");

    let s = toml_err("[[surface]]\nkind = 'stop'\nsemi_diameter_mm = 2\nthickness_mm = 1\n[[surface]]\nkind = 'sphere'\nradius_mm = 10\nindex_after = 1.5\n");
    assert!(s.contains("image space must be air"), "{s}");

    let s = toml_err("name = 'x'\n");
    assert!(s.contains("missing key `surface`"), "{s}");
}

#[test]
fn bad_pbrt_inputs_and_unknown_extension() {
    let e = parse_prescription("50 5 1.5\n", PrescriptionFormat::Pbrt, Path::new("b.dat")).unwrap_err().to_string();
    assert!(e.contains("b.dat") && e.contains("line 1") && e.contains("4 numbers"), "{e}");
    let e = parse_prescription("50 5 x 20\n", PrescriptionFormat::Pbrt, Path::new("b.dat")).unwrap_err().to_string();
    assert!(e.contains("line 1") && e.contains("eta"), "{e}");
    let e = parse_prescription("50 5 1.5 -2\n0 1 0 2\n", PrescriptionFormat::Pbrt, Path::new("b.dat")).unwrap_err().to_string();
    assert!(e.contains("aperture"), "{e}");
    let e = load_pupil_lens(Path::new("lens.zmx")).unwrap_err().to_string();
    assert!(e.contains("lens.zmx") && e.contains("unsupported"), "{e}");
    let e = load_pupil_lens(Path::new("/nonexistent/lens.toml")).unwrap_err().to_string();
    assert!(e.contains("/nonexistent/lens.toml"), "{e}");
}

fn plate(n: f64, t: f64) -> Prescription {
    Prescription::new(
        "plate",
        "plate",
        vec![
            Surface { kind: SurfaceKind::Stop, thickness_mm: 1.0, semi_diameter_mm: 50.0 },
            Surface { kind: SurfaceKind::Sphere { radius_mm: 0.0, index_after: n }, thickness_mm: t, semi_diameter_mm: 50.0 },
            Surface { kind: SurfaceKind::Sphere { radius_mm: f64::INFINITY, index_after: 1.0 }, thickness_mm: 0.0, semi_diameter_mm: 50.0 },
        ],
    )
    .unwrap()
}

#[test]
fn plane_parallel_plate_obeys_snell() {
    // A tilted ray through a plate leaves parallel to itself, displaced laterally by
    // t sinθ (1 − cosθ / sqrt(n² − sin²θ)).
    let (n, t) = (1.6, 10.0);
    let tr = Tracer::new(&plate(n, t)).unwrap();
    let pl = LensPlacement::new(Rotation::IDENTITY, 0.0);
    let th = 0.4f64;
    let d = DVec3::new(th.sin(), 0.0, th.cos());
    let ray = Ray { origin: DVec3::new(0.0, 0.0, -5.0), direction: d };
    let out = tr.trace(&pl, &ray, Clipping::Apertures).unwrap();
    assert!((out.direction - d).length() < 1e-14);
    // Perpendicular distance between the incident line and the exit line.
    let w = out.origin - ray.origin;
    let disp = (w - d * w.dot(d)).length();
    let expect = t * th.sin() * (1.0 - th.cos() / (n * n - th.sin() * th.sin()).sqrt());
    close(disp, expect, 1e-12, "plate displacement");
}

#[test]
fn total_internal_reflection_and_clipping_lose_the_ray() {
    // Leaving glass (n = 1.6) at 60° incidence exceeds the critical angle asin(1/1.6) ≈ 38.7°.
    let p = Prescription::new(
        "tir",
        "tir",
        vec![
            Surface { kind: SurfaceKind::Stop, thickness_mm: 0.0, semi_diameter_mm: 1e3 },
            Surface { kind: SurfaceKind::Sphere { radius_mm: 0.0, index_after: 1.6 }, thickness_mm: 5.0, semi_diameter_mm: 1e3 },
            Surface { kind: SurfaceKind::Sphere { radius_mm: 0.0, index_after: 1.0 }, thickness_mm: 0.0, semi_diameter_mm: 1e3 },
        ],
    )
    .unwrap();
    let tr = Tracer::new(&p).unwrap();
    // Start inside the glass by tracing only the exit surface from a local ray.
    let th = 60f64.to_radians();
    let r = Ray { origin: DVec3::new(0.0, 0.0, 1.0), direction: DVec3::new(th.sin(), 0.0, th.cos()) };
    assert!(tr.trace_local(r, 2..3, Clipping::Apertures).is_none());
    let th = 30f64.to_radians();
    let r = Ray { origin: DVec3::new(0.0, 0.0, 1.0), direction: DVec3::new(th.sin(), 0.0, th.cos()) };
    assert!(tr.trace_local(r, 2..3, Clipping::Apertures).is_some());
    // A ray outside the stop is clipped; the same ray passes with clipping off.
    let tr = Tracer::new(&plate(1.5, 2.0)).unwrap();
    let pl = LensPlacement::new(Rotation::IDENTITY, 0.0);
    let ray = Ray { origin: DVec3::new(60.0, 0.0, -1.0), direction: DVec3::Z };
    assert!(tr.trace(&pl, &ray, Clipping::Apertures).is_none());
    assert!(tr.trace(&pl, &ray, Clipping::None).is_some());
}

#[test]
fn near_axis_rays_cross_the_axis_at_the_paraxial_focus() {
    // Real rays at vanishing heights converge on the paraxial rear focal point; the error
    // falls as h² (spherical aberration), so at h = 1e-4 mm it is far below 1e-6 mm.
    for file in ["dgauss_50mm.dat", "telephoto_250mm.dat", "wide_22mm.dat", "paper_f24_mp2.toml"] {
        let p = load_prescription(&lens_path(file)).unwrap();
        let a = analyse(&p).unwrap();
        let tr = Tracer::new(&p).unwrap();
        let pl = LensPlacement::new(Rotation::IDENTITY, 0.0);
        let h = 1e-4;
        let out = tr.trace(&pl, &Ray { origin: DVec3::new(h, 0.0, -10.0), direction: DVec3::Z }, Clipping::Apertures).unwrap();
        let t = -out.origin.x / out.direction.x;
        let z = out.at(t).z;
        println!("{file}: paraxial F' {:.9}, traced {:.9}", a.rear_focal_point_mm, z);
        close(z, a.rear_focal_point_mm, 1e-6, file);
    }
}

#[test]
fn ideal_surfaces_image_points_exactly() {
    // Every ray from a point through the paper lens meets at the Gaussian conjugate.
    let p = load_prescription(&lens_path("paper_f24_mp1.toml")).unwrap();
    let lens = analyse(&p).unwrap().pupil_lens().unwrap();
    let tr = Tracer::new(&p).unwrap();
    let pl = LensPlacement::new(Rotation::IDENTITY, 0.0);
    let obj = DVec3::new(30.0, -20.0, -700.0);
    // Image distance from the exit pupil by Gaussian imaging through each thin lens in turn.
    let v1 = 1.0 / (1.0 / 40.0 + 1.0 / obj.z); // image by lens 1 (object at z = obj.z < 0)
    let u2 = v1 - 20.0;
    let v2 = 1.0 / (1.0 / 30.0 + 1.0 / u2);
    let z_img = 20.0 + v2;
    let _ = lens;
    let rays = tr.trace_bundle(&pl, obj, &PupilSampling::Hexapolar { rings: 4 }, 1.0, Clipping::Apertures).unwrap();
    assert_eq!(rays.len(), 61);
    let sensor = tiltlens::optics::SensorPose::new(z_img, Rotation::IDENTITY).unwrap();
    let spot = spot_on_sensor(&rays, &sensor);
    // Lateral magnification of the pair: (v1/u1)(v2/u2).
    let m = (v1 / obj.z) * (v2 / u2);
    let expect = DVec2::new(obj.x * m, obj.y * m);
    println!("ideal image: rms {:.3e} mm, centroid {:?} vs {:?}", spot.rms_radius_mm, spot.centroid, expect);
    assert!(spot.rms_radius_mm < 1e-11);
    assert!((spot.centroid - expect).length() < 1e-10);
}
