//! Registration is exact (paper §4.A, Eq. 22): frames of a lens-tilt sweep about the entrance
//! pupil, warped onto the untilted frame with the manifest's analytic homography, put every
//! feature where the untilted frame has it, at every depth — measured from the rendered images
//! (dot centroids). With the pivot 5 mm off the entrance pupil the same measurement shows
//! depth-dependent residuals, and they match the parallax the model predicts (Eq. 12 through
//! `optics::imaging::image_point`, then the manifest's plane-induced homography).
//! Also: fusing the card stack gives an image sharper than the worst frame on every card and
//! about as sharp as the best one.

use glam::DVec3;
use std::path::{Path, PathBuf};
use tiltlens::dataset::{mat3_from_rows, read_manifest, Manifest};
use tiltlens::fusion::measure::centroids;
use tiltlens::fusion::{warp_homography, Resampler};
use tiltlens::optics::imaging::image_point;
use tiltlens::optics::{LensPose, PupilLens, Rotation, SensorPose};
use tiltlens::output::read_exr_layers;
use tiltlens::sweep::{fuse_dataset, run_sweep, FuseOptions, SweepOptions};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

const PITCH_MM: f64 = 0.01;
const W: u32 = 300;
const H: u32 = 560;
const DEPTHS_MM: [f64; 3] = [600.0, 1000.0, 2000.0];
/// Upright image offsets (mm from the centre: right, up) of the dots of each depth: each depth
/// has its own band of columns, so dots never overlap whatever the parallax.
const BAND_U_MM: [[f64; 3]; 3] = [[-1.2, -0.95, -0.7], [-0.25, 0.0, 0.25], [0.7, 0.95, 1.2]];
const ROWS_V_MM: [f64; 5] = [-0.6, -0.3, 0.0, 0.3, 0.6];
/// The paper lens: entrance pupil 16 mm behind the first surface; the untilted sensor focused at
/// 1000 mm sits v_s = f u/(u + f) with u = −1016 (m_p = 1) behind the exit pupil.
const EP_MM: f64 = 16.0;

/// Dot centres in the world (mm), per depth.
fn dot_centres() -> Vec<(usize, DVec3)> {
    let v_s = 24.0 * 1016.0 / (1016.0 - 24.0);
    let mut out = Vec::new();
    for (k, &d) in DEPTHS_MM.iter().enumerate() {
        let zc = d + EP_MM; // distance from the entrance pupil
        for &u in &BAND_U_MM[k] {
            for &v in &ROWS_V_MM {
                out.push((k, DVec3::new(u * zc / v_s, v * zc / v_s, -d)));
            }
        }
    }
    out
}

/// A scene of small emissive squares (about 4 px wide) on black, pinhole lens, tilts ±8°. The
/// image is tall because the tilt shifts it by d̂_e sin 8° (1.1 mm = 111 px about the entrance
/// pupil, 1.8 mm with the pivot 5 mm further back): every dot must stay inside every frame.
fn dots_scene(dir: &Path, name: &str, pivot: &str) -> PathBuf {
    let v_s = 24.0 * 1016.0 / (1016.0 - 24.0);
    let mut s = String::new();
    for (_, c) in dot_centres() {
        let size = 4.0 * PITCH_MM * (-c.z + EP_MM) / v_s;
        s += &format!(
            "[[quad]]\ncenter_mm = [{}, {}, {}]\nsize_mm = [{size}, {size}]\nnormal = [0.0, 0.0, 1.0]\nbase_color = [0.0, 0.0, 0.0]\nemission = [4.0, 4.0, 4.0]\n\n",
            c.x, c.y, c.z
        );
    }
    s += &format!(
        r#"[camera.lens]
prescription = "{lens}"
entrance_pupil_diameter_mm = 0.0
[camera.sensor]
focus_mm = 1000.0
pixel_pitch_mm = {PITCH_MM}
width_px = {W}
height_px = {H}
[render]
spp = 32
max_depth = 1
[sweep]
kind = "lens_tilt"
axis = "x"
angles_deg = [-8.0, 0.0, 8.0]
pivot = {pivot}
"#,
        lens = root().join("scenes/lenses/paper_f24_mp1.toml").display()
    );
    let p = dir.join(name);
    std::fs::write(&p, s).unwrap();
    p
}

struct Measured {
    depth: usize,
    /// Reference-frame centroid (px).
    at: (f64, f64),
    /// Warped-frame centroid minus reference centroid (px).
    residual: (f64, f64),
    /// Model prediction of that residual (px).
    predicted: (f64, f64),
}

fn lum(img: &tiltlens::raster::Image) -> Vec<f32> {
    img.luminance()
}

/// Warp every tilted frame of the dataset onto the reference and measure dot residuals.
fn measure(dir: &Path) -> (Manifest, Vec<(f64, Vec<Measured>)>) {
    let m = read_manifest(&dir.join("manifest.json")).unwrap();
    let r = m.reference.frame.unwrap();
    let reference = read_exr_layers(&dir.join(&m.frames[r].files.exr)).unwrap().rgb;
    let ref_c = centroids(&lum(&reference), W as usize, H as usize, 0.2).unwrap();
    assert_eq!(ref_c.len(), 45, "every dot is found in the reference frame");

    // The model: lens and sensor from the manifest, world → {C} from the manifest.
    let cam = &m.camera["lens"];
    let lens = PupilLens::new(
        cam["focal_length_mm"].as_f64().unwrap(),
        cam["pupil_magnification"].as_f64().unwrap(),
        cam["entrance_pupil_mm"].as_f64().unwrap(),
        cam["exit_pupil_mm"].as_f64().unwrap(),
        0.0,
    )
    .unwrap();
    let sensor = SensorPose::new(m.reference.sensor_pose.distance_mm, Rotation::from_rows("s", m.reference.sensor_pose.rotation).unwrap()).unwrap();
    let ref_pose = LensPose { rotation: Rotation::from_rows("r", m.reference.lens_pose.rotation).unwrap() };
    let w2c = glam::DMat4::from_cols_array_2d(&m.sweep.world_from_camera).transpose().inverse();
    let px = |p: glam::DVec2| (0.5 * W as f64 - p.x / PITCH_MM, 0.5 * H as f64 + p.y / PITCH_MM);

    let dots = dot_centres();
    let mut out = Vec::new();
    for f in &m.frames {
        if f.index == r {
            continue;
        }
        let img = read_exr_layers(&dir.join(&f.files.exr)).unwrap().rgb;
        let hpx = mat3_from_rows(&f.homography.to_reference_px);
        let hmm = mat3_from_rows(&f.homography.to_reference_mm);
        let (warped, _) = warp_homography(&img, hpx, W, H, Resampler::Lanczos3).unwrap();
        let wc = centroids(&lum(&warped), W as usize, H as usize, 0.2).unwrap();
        let pose = LensPose { rotation: Rotation::from_rows("f", f.lens_pose.rotation).unwrap() };
        let mut ms = Vec::new();
        for (depth, c) in &dots {
            let xc = w2c.transform_point3(*c);
            let a = image_point(&lens, &ref_pose, &sensor, xc).unwrap();
            let (rc, rr) = px(a);
            // The reference centroid of this dot, and the warped one.
            let near = |list: &[(f64, f64, f64)]| -> (f64, f64) {
                let best = list.iter().min_by(|p, q| ((p.0 - rc).hypot(p.1 - rr)).total_cmp(&(q.0 - rc).hypot(q.1 - rr))).unwrap();
                assert!((best.0 - rc).hypot(best.1 - rr) < 4.0, "no dot near ({rc:.1}, {rr:.1})");
                (best.0, best.1)
            };
            let rcen = near(&ref_c);
            let wcen = near(&wc);
            // Predicted: the frame's image point, mapped by the manifest homography, minus the
            // reference image point.
            let b = image_point(&lens, &pose, &sensor, xc).unwrap();
            let hb = hmm * DVec3::new(b.x, b.y, 1.0);
            let (pc, pr) = px(glam::DVec2::new(hb.x / hb.z, hb.y / hb.z));
            ms.push(Measured { depth: *depth, at: rcen, residual: (wcen.0 - rcen.0, wcen.1 - rcen.1), predicted: (pc - rc, pr - rr) });
        }
        out.push((f.value, ms));
    }
    (m, out)
}

fn summarise(label: &str, frames: &[(f64, Vec<Measured>)]) {
    for (angle, ms) in frames {
        for (k, d) in DEPTHS_MM.iter().enumerate() {
            let sel: Vec<&Measured> = ms.iter().filter(|m| m.depth == k).collect();
            let n = sel.len() as f64;
            let mean = |f: &dyn Fn(&Measured) -> f64| sel.iter().map(|m| f(m)).sum::<f64>() / n;
            let max_res = sel.iter().map(|m| m.residual.0.hypot(m.residual.1)).fold(0.0, f64::max);
            let max_dev = sel.iter().map(|m| (m.residual.0 - m.predicted.0).hypot(m.residual.1 - m.predicted.1)).fold(0.0, f64::max);
            println!(
                "{label} tilt {angle:+.0}° depth {d:>4} mm: mean residual ({:+.3}, {:+.3}) px, max |residual| {max_res:.3} px; predicted mean ({:+.3}, {:+.3}) px, max |measured − predicted| {max_dev:.3} px",
                mean(&|m| m.residual.0),
                mean(&|m| m.residual.1),
                mean(&|m| m.predicted.0),
                mean(&|m| m.predicted.1)
            );
        }
    }
}

#[test]
fn registration_is_exact_about_the_entrance_pupil_and_shows_parallax_off_it() {
    let dir = tempfile::tempdir().unwrap();
    let quiet = SweepOptions { quiet: true, ..Default::default() };

    let ep = dots_scene(dir.path(), "dots_ep.toml", "\"entrance_pupil\"");
    run_sweep(&ep, &dir.path().join("ep"), &quiet).unwrap();
    let (m, frames) = measure(&dir.path().join("ep"));
    assert!(m.registration.homography_exact);
    summarise("pivot at entrance pupil:", &frames);
    for (angle, ms) in &frames {
        for x in ms {
            let r = x.residual.0.hypot(x.residual.1);
            // The issue's bound; render noise (32 spp, Sobol) and Lanczos resampling of 4-px
            // squares stay well inside it.
            assert!(r <= 0.1, "tilt {angle}: dot at {:?} (depth {} mm) misregistered by {r:.3} px", x.at, DEPTHS_MM[x.depth]);
            // The model agrees: no parallax predicted.
            assert!(x.predicted.0.hypot(x.predicted.1) < 1e-6);
        }
    }

    let off = dots_scene(dir.path(), "dots_off.toml", "{ offset_mm = 5.0 }");
    run_sweep(&off, &dir.path().join("off"), &quiet).unwrap();
    let (m, frames) = measure(&dir.path().join("off"));
    assert!(!m.registration.homography_exact);
    let plane = m.registration.registration_plane.as_ref().unwrap();
    // The default registration plane is the one the untilted camera focuses: 1000 mm.
    assert!((plane.distance_from_reference_mm - 1000.0).abs() < 1e-6, "{plane:?}");
    summarise("pivot 5 mm behind the entrance pupil:", &frames);
    for (angle, ms) in &frames {
        for x in ms {
            let dev = (x.residual.0 - x.predicted.0).hypot(x.residual.1 - x.predicted.1);
            // Same measurement noise as above, so the same 0.1 px tolerance.
            assert!(dev <= 0.1, "tilt {angle}, depth {}: measured {:?} vs predicted {:?}", DEPTHS_MM[x.depth], x.residual, x.predicted);
            let p = x.predicted.0.hypot(x.predicted.1);
            if x.depth == 1 {
                assert!(p < 1e-6, "the registration plane itself registers exactly");
            } else {
                // Parallax well above the measurement noise: at least 0.5 px.
                assert!(p > 0.5, "tilt {angle}, depth {}: predicted parallax only {p:.3} px", DEPTHS_MM[x.depth]);
            }
        }
    }
}

#[test]
fn fused_cards_are_sharp_on_every_card() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cards");
    let scene = root().join("scenes/tests/cards_small.toml");
    let r = run_sweep(&scene, &out, &SweepOptions { quiet: true, ..Default::default() }).unwrap();
    assert!(r.complete);
    let rep = fuse_dataset(&out, None, &FuseOptions::default()).unwrap();
    for o in &rep.outputs {
        assert!(o.exr.is_file() && o.png.is_file());
        let q = o.vs_pinhole.as_ref().unwrap();
        println!("{}: PSNR {:.2} dB, SSIM {:.4} vs pinhole", o.method, q.psnr_db, q.ssim);
    }
    for (k, q) in rep.frames_vs_pinhole.as_ref().unwrap().iter().enumerate() {
        println!("frame {k}: PSNR {:.2} dB, SSIM {:.4} vs pinhole", q.psnr_db, q.ssim);
    }
    assert!(rep.index_map.is_file() && out.join("fused/fuse.json").is_file());
    // The three cards, nearest (queen, left) first.
    assert_eq!(rep.regions.len(), 3, "{:?}", rep.regions.iter().map(|r| (r.depth_min_mm, r.depth_max_mm, r.pixels)).collect::<Vec<_>>());
    let names = ["queen", "king", "jack"];
    for (i, reg) in rep.regions.iter().enumerate() {
        let best = reg.best_frame_focus.unwrap();
        let worst = reg.worst_frame_focus.unwrap();
        println!(
            "{} ({:.0}–{:.0} mm, {} px, centre col {:.0}): frames {:?}; best frame {} {best:.4}, worst {worst:.4}, fused {:?}, pinhole {:?}",
            names[i],
            reg.depth_min_mm,
            reg.depth_max_mm,
            reg.pixels,
            reg.centroid_px[0],
            reg.frame_focus.iter().map(|v| v.map(|x| (x * 1e4).round() / 1e4)).collect::<Vec<_>>(),
            reg.best_frame.unwrap(),
            reg.fused_focus,
            reg.pinhole_focus
        );
        for (m, v) in &reg.fused_focus {
            assert!(*v > worst, "{}: {m} fusion ({v}) not sharper than the worst frame ({worst})", names[i]);
            // Fusion picks, pixel by pixel, among the registered frames, so it cannot beat the
            // best frame by much; it should not lose more than a tenth of its detail either.
            assert!(*v >= 0.9 * best, "{}: {m} fusion ({v}) far below the best frame ({best})", names[i]);
        }
    }
    // Card order on the image: queen left, king centre, jack right (upright images).
    let cols: Vec<f64> = rep.regions.iter().map(|r| r.centroid_px[0]).collect();
    assert!(cols[0] < cols[1] && cols[1] < cols[2], "{cols:?}");
}
