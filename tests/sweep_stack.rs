//! The sweep's non-render work made cheaper without changing what it writes (issue 13, the
//! full-resolution stack): the ground truth's blur diameter against the plain all-pairs loop it
//! replaced, bit for bit; `sweep.pinhole_spp` (the pinhole reference's own sample count: parsed,
//! refused when meaningless, rendered, fingerprinted so a resume notices a change); the per-phase
//! times a sweep run reports. And the render loop's AVX2 copy (crate::render), which made the
//! frames cheaper: its images are the portable loop's, byte for byte, at 1 and 2 threads.

use glam::{DVec3, DVec4};
use std::path::{Path, PathBuf};
use tiltlens::optics::{Rotation, SensorPose};
use tiltlens::sweep::ground_truth::{blur_diameter_mm, rim_images_mm, RIM_POINTS};
use tiltlens::sweep::{run_sweep, SweepOptions};

mod common;

/// The blur diameter as `blur_diameter_mm` computed it before: the rim's images (the same
/// projection, `rim_images_mm`), then the largest distance over all pairs i < j by the plain
/// double loop: the reference the vectorised pair maximum must equal.
fn blur_diameter_reference(xp: DVec4, rim: &[DVec3], sensor: &SensorPose, cap_mm: f64) -> f64 {
    let Some((xs, ys, m)) = rim_images_mm(xp, rim, sensor) else { return cap_mm };
    let mut best = 0.0f64;
    for i in 0..m {
        for j in i + 1..m {
            let d = (xs[i] - xs[j]).powi(2) + (ys[i] - ys[j]).powi(2);
            best = best.max(d);
        }
    }
    best.sqrt().min(cap_mm)
}

/// 20 000 random cases: sensors tilted up to ±30°, exit-pupil rims (circles, tilted, and random
/// point clouds) of every size 0..=32, conjugate points near and far, finite and at infinity
/// (w = 0), and caps that bind. Every result must be the same bits as the reference.
#[test]
fn blur_diameter_equals_the_all_pairs_loop_bit_for_bit() {
    let mut rng = common::Rng::new(0x51ac_4b1e);
    let mut binding_cap = 0usize;
    let mut nonzero = 0usize;
    for case in 0..20_000 {
        let rot = Rotation::from_tilts_deg(rng.range(-30.0, 30.0), rng.range(-30.0, 30.0)).unwrap();
        let sensor = SensorPose::new(rng.range(20.0, 60.0), rot).unwrap();
        let m = case % (RIM_POINTS + 1);
        let centre = DVec3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(-8.0, 8.0));
        let radius = rng.range(0.5, 12.0);
        let tilt = Rotation::from_tilts_deg(rng.range(-10.0, 10.0), rng.range(-10.0, 10.0)).unwrap().0;
        let circle = case % 3 != 0;
        let rim: Vec<DVec3> = (0..m)
            .map(|k| {
                if circle {
                    let phi = std::f64::consts::TAU * k as f64 / RIM_POINTS as f64;
                    centre + tilt * DVec3::new(radius * phi.cos(), radius * phi.sin(), 0.0)
                } else {
                    centre + DVec3::new(rng.range(-radius, radius), rng.range(-radius, radius), rng.range(-1.0, 1.0))
                }
            })
            .collect();
        // X' in front of or behind the sensor, occasionally at infinity.
        let w = if case % 17 == 0 { 0.0 } else { 1.0 };
        let xp = DVec4::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(5.0, 90.0), w);
        let cap_mm = if case % 5 == 0 { rng.range(0.01, 1.0) } else { 1e6 };
        let want = blur_diameter_reference(xp, &rim, &sensor, cap_mm);
        let got = blur_diameter_mm(xp, &rim, &sensor, cap_mm);
        assert_eq!(got.to_bits(), want.to_bits(), "case {case}: m = {m}, xp = {xp:?}: {got} against {want}");
        binding_cap += usize::from(want == cap_mm);
        nonzero += usize::from(want > 0.0 && want < cap_mm);
    }
    eprintln!("{binding_cap} capped, {nonzero} strictly between 0 and the cap");
    // The cases must exercise both branches of the result (a test that only ever compared caps
    // or zeros would prove nothing): measured 3 442 capped and 15 344 in between; bound at under half.
    assert!(binding_cap > 1_000, "only {binding_cap} capped cases");
    assert!(nonzero > 7_000, "only {nonzero} cases with a blur between 0 and the cap");
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The tiny test sweep (48 x 36, 4 spp, pinhole reference and ground truth on) with its texture
/// path made absolute and `extra` added to its [sweep] table, written to `dir`.
fn tiny_with(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("scenes/tests/tiny_sweep.toml")).unwrap();
    let tex = root().join("scenes/examples/checker.png");
    let text = text.replace("../examples/checker.png", &tex.display().to_string()) + extra;
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn sidecar_spp(path: &Path) -> u64 {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["render"]["spp"].as_u64().unwrap()
}

#[test]
fn pinhole_spp_sets_the_reference_samples_and_its_fingerprint() {
    let dir = tempfile::tempdir().unwrap();
    let quiet = SweepOptions { quiet: true, ..Default::default() };
    // Without the key: the frames' spp (4), as before the key existed.
    let plain = tiny_with(dir.path(), "plain.toml", "");
    let out_plain = dir.path().join("plain");
    run_sweep(&plain, &out_plain, &quiet).unwrap();
    assert_eq!(sidecar_spp(&out_plain.join("reference_pinhole.json")), 4);
    assert_eq!(sidecar_spp(&out_plain.join("frames/frame_000.json")), 4);

    // With it: the pinhole reference alone takes its own count; the frames are unchanged.
    let two = tiny_with(dir.path(), "two.toml", "pinhole_spp = 2\n");
    let out = dir.path().join("two");
    let report = run_sweep(&two, &out, &quiet).unwrap();
    assert!(report.complete && report.pinhole_rendered);
    assert_eq!(sidecar_spp(&out.join("reference_pinhole.json")), 2);
    assert_eq!(sidecar_spp(&out.join("frames/frame_000.json")), 4);
    let frame = |d: &Path| std::fs::read(d.join("frames/frame_000.exr")).unwrap();
    assert_eq!(frame(&out), frame(&out_plain), "pinhole_spp must not change the frames");
    let pin = |d: &Path| std::fs::read(d.join("reference_pinhole.exr")).unwrap();
    assert_ne!(pin(&out), pin(&out_plain), "2 spp and 4 spp pinhole images cannot be the same bytes");

    // A rerun with the same settings resumes onto everything; a changed pinhole_spp is a
    // changed image: refused (naming the pinhole reference), or re-rendered when asked.
    let again = run_sweep(&two, &out, &quiet).unwrap();
    assert!(!again.pinhole_rendered && again.frames_rendered.is_empty());
    let three = tiny_with(dir.path(), "three.toml", "pinhole_spp = 3\n");
    let err = run_sweep(&three, &out, &quiet).unwrap_err().to_string();
    assert!(err.contains("pinhole reference"), "{err}");
    let redo = run_sweep(&three, &out, &SweepOptions { rerender_changed: true, ..quiet.clone() }).unwrap();
    assert!(redo.pinhole_rendered && redo.frames_rendered.is_empty(), "{redo:?}");
    assert_eq!(sidecar_spp(&out.join("reference_pinhole.json")), 3);
}

#[test]
fn pinhole_spp_bad_values_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let quiet = SweepOptions { quiet: true, ..Default::default() };
    for (name, extra, needle) in [
        ("zero.toml", "pinhole_spp = 0\n", "sweep.pinhole_spp"),
        ("neg.toml", "pinhole_spp = -4\n", "pinhole_spp"),
        ("float.toml", "pinhole_spp = 2.5\n", "pinhole_spp"),
    ] {
        let p = tiny_with(dir.path(), name, extra);
        let err = run_sweep(&p, &dir.path().join(name).with_extension("out"), &quiet).unwrap_err().to_string();
        assert!(err.contains(needle), "{name}: {err}");
    }
    // Without a pinhole reference the key would do nothing: refused, naming both keys.
    let text = std::fs::read_to_string(tiny_with(dir.path(), "x.toml", "")).unwrap().replace("pinhole_reference = true", "pinhole_reference = false");
    let p = dir.path().join("nopin.toml");
    std::fs::write(&p, text + "pinhole_spp = 8\n").unwrap();
    let err = run_sweep(&p, &dir.path().join("nopin"), &quiet).unwrap_err().to_string();
    assert!(err.contains("sweep.pinhole_spp") && err.contains("pinhole_reference"), "{err}");
}

#[test]
fn sweep_report_times_every_phase_it_ran() {
    let dir = tempfile::tempdir().unwrap();
    let p = tiny_with(dir.path(), "t.toml", "");
    let report = run_sweep(&p, &dir.path().join("out"), &SweepOptions { quiet: true, ..Default::default() }).unwrap();
    let ph = &report.phases;
    // 3 frames, 1 pinhole reference, 3 + 1 ground truths, one BVH, one load, one finish.
    assert_eq!(
        (ph.frame_render.count, ph.frame_write.count, ph.pinhole_render.count, ph.pinhole_write.count, ph.ground_truth.count, ph.accel.count, ph.load.count, ph.finish.count),
        (3, 3, 1, 1, 4, 1, 1, 1)
    );
    // The phases are disjoint parts of the run: their wall times cannot add up to more.
    let sum = [ph.load, ph.accel, ph.frame_render, ph.frame_write, ph.pinhole_render, ph.pinhole_write, ph.ground_truth, ph.finish].iter().map(|t| t.wall_s).sum::<f64>();
    assert!(sum > 0.0 && sum <= report.elapsed_s, "phases {sum} s against the run's {} s", report.elapsed_s);
    // CPU time is read from /proc on Linux, where this test runs.
    if cfg!(target_os = "linux") {
        assert!(ph.frame_render.cpu_s.is_some_and(|c| c >= 0.0));
    }
    // A resumed run renders nothing and says so in its phases.
    let again = run_sweep(&p, &dir.path().join("out"), &SweepOptions { quiet: true, ..Default::default() }).unwrap();
    assert_eq!((again.phases.frame_render.count, again.phases.ground_truth.count, again.phases.accel.count), (0, 0, 0));
}

/// Render `scene` with the binary at `spp` and `threads`, the portable loop forced or not; the
/// EXR's bytes.
fn render_bytes(dir: &Path, scene: &Path, spp: u32, threads: u32, portable: bool) -> Vec<u8> {
    let out = dir.join(format!("r_{}_{threads}_{portable}.exr", scene.file_stem().unwrap().to_string_lossy()));
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_tiltlens"));
    cmd.arg("render").arg(scene).arg("-o").arg(&out).args(["--spp", &spp.to_string(), "--threads", &threads.to_string(), "--quiet", "--force"]);
    cmd.env_remove(tiltlens::render::PORTABLE_ENV);
    if portable {
        cmd.env(tiltlens::render::PORTABLE_ENV, "1");
    }
    let st = cmd.output().unwrap();
    assert!(st.status.success(), "{}: {}", scene.display(), String::from_utf8_lossy(&st.stderr));
    std::fs::read(&out).unwrap()
}

/// The AVX2 loop and the portable one give the same bytes, at 1 and at 2 threads, on scenes that
/// take the paths of the loop and the integrator: the card frames (textures, directional light,
/// irradiance weights), the crosscheck scenes (an area light with indirect bounces: BSDF
/// sampling, MIS, roulette; point and spot lights; a textured glTF), the examples, and a
/// wave-optics camera (the PSF path of the loop). On a CPU without AVX2 both runs take the
/// portable loop and the test checks determinism only.
#[test]
fn avx2_render_loop_gives_the_portable_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let listed = |d: &str| -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(root().join(d)).unwrap().map(|e| e.unwrap().path()).filter(|p| p.extension().is_some_and(|x| x == "toml")).collect();
        v.sort();
        v
    };
    let mut scenes: Vec<(PathBuf, u32)> = ["scenes/tests/cards_small.toml", "scenes/tests/render_determinism.toml"].iter().map(|s| (root().join(s), 4)).collect();
    scenes.extend(listed("scenes/examples").into_iter().chain(listed("scenes/crosscheck")).map(|p| (p, 4)));
    // Diffraction + aberrations (the PSF dimensions of the loop), one sample: 845 x 700.
    scenes.push((root().join("scenes/cards/cards_zemax.toml"), 1));
    assert!(scenes.len() >= 10, "{scenes:?}");
    for (scene, spp) in &scenes {
        let base = render_bytes(dir.path(), scene, *spp, 2, true);
        assert_eq!(render_bytes(dir.path(), scene, *spp, 2, false), base, "{}: AVX2 loop against portable, 2 threads", scene.display());
        assert_eq!(render_bytes(dir.path(), scene, *spp, 1, false), base, "{}: AVX2 loop at 1 thread against portable at 2", scene.display());
    }
}
