//! A Blender-exported PBR scene (tests/data/pbr_panels.glb: metallic-roughness texture, normal
//! map, alpha MASK + KHR_texture_transform, alpha BLEND) lit by an HDR environment map, rendered
//! through a tilted lens as a sweep dataset: the frames are complete and finite, the untilted
//! frame is exactly the image `tiltlens render` makes of the same camera, the tilt moves the
//! focus (frames differ where the panels are), and the environment map is what lights the
//! scene's background rays (a brighter map gives a brighter image).

use std::path::{Path, PathBuf};
use tiltlens::dataset::read_manifest;
use tiltlens::output::{read_exr_channels, write_exr_channels};
use tiltlens::sweep::{run_sweep, SweepOptions};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A 32 x 16 sky: blue gradient, brighter towards the zenith, scaled by `k`.
fn write_sky(path: &Path, k: f32) {
    let (w, h) = (32u32, 16u32);
    let mut ch = [Vec::new(), Vec::new(), Vec::new()];
    for row in 0..h {
        let up = 1.0 - row as f32 / h as f32;
        for _ in 0..w {
            ch[0].push(k * (0.2 + 0.3 * up));
            ch[1].push(k * (0.3 + 0.4 * up));
            ch[2].push(k * (0.6 + 0.6 * up));
        }
    }
    write_exr_channels(path, w, h, &[("R", &ch[0]), ("G", &ch[1]), ("B", &ch[2])]).unwrap();
}

fn scene_text(sky: &str, with_sweep: bool) -> String {
    let glb = root().join("tests/data/pbr_panels.glb");
    let mut t = format!(
        r#"
[[geometry]]
file = "{}"
units = "m"

[environment]
map = "{sky}"

[camera.lens]
focal_length_mm = 35.0
entrance_pupil_mm = -5.0
exit_pupil_mm = 5.0
pupil_magnification = 1.0
f_number = 2.0
pivot = "entrance_pupil"

[camera.sensor]
focus_mm = 5000.0
pixel_pitch_mm = 0.3
width_px = 96
height_px = 48

[camera.placement]
position_mm = [0, 1000, 5000]
look_at_mm = [0, 1000, 0]

[render]
spp = 8
max_depth = 3
"#,
        glb.display()
    );
    if with_sweep {
        t.push_str("\n[sweep]\nkind = \"lens_tilt\"\naxis = \"y\"\nangles_deg = [-6.0, 0.0, 6.0]\nground_truth = true\npinhole_reference = false\n");
    }
    t
}

fn rgb(path: &Path) -> Vec<f32> {
    let c = read_exr_channels(path).unwrap();
    let (r, g, b) = (c.get("R").unwrap(), c.get("G").unwrap(), c.get("B").unwrap());
    (0..r.len()).flat_map(|i| [r[i], g[i], b[i]]).collect()
}

#[test]
fn blender_pbr_scene_with_an_environment_map_sweeps_through_a_tilted_lens() {
    let d = tempfile::tempdir().unwrap();
    write_sky(&d.path().join("sky.exr"), 1.0);
    write_sky(&d.path().join("sky2.exr"), 2.0);
    let scene = d.path().join("pbr_sweep.toml");
    std::fs::write(&scene, scene_text("sky.exr", true)).unwrap();
    let out = d.path().join("ds");
    let r = run_sweep(&scene, &out, &SweepOptions { quiet: true, ..Default::default() }).unwrap();
    assert!(r.complete && r.frames_rendered == vec![0, 1, 2], "{r:?}");
    let m = read_manifest(&out.join("manifest.json")).unwrap();
    let frames: Vec<Vec<f32>> = m.frames.iter().map(|f| rgb(&out.join(&f.files.exr))).collect();
    for (k, f) in frames.iter().enumerate() {
        assert!(f.iter().all(|v| v.is_finite() && *v >= 0.0), "frame {k} has non-finite or negative pixels");
        assert!(f.iter().sum::<f32>() > 0.0, "frame {k} is black");
    }
    // The tilt swings the plane of focus across the panels: the tilted frames differ from the
    // untilted one (a frame would equal it only if the lens did not move).
    let diff = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs() as f64).sum::<f64>() / a.len() as f64;
    let mean = frames[1].iter().map(|v| *v as f64).sum::<f64>() / frames[1].len() as f64;
    for k in [0, 2] {
        assert!(diff(&frames[k], &frames[1]) > 1e-3 * mean, "frame {k} equals the untilted frame");
    }

    // The untilted frame is the image `tiltlens render` makes of the same camera, bit for bit.
    let plain = d.path().join("plain.toml");
    std::fs::write(&plain, scene_text("sky.exr", false)).unwrap();
    let exr = d.path().join("plain.exr");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_tiltlens")).arg("render").arg(&plain).arg("-q").arg("-o").arg(&exr).status().unwrap();
    assert!(st.success());
    assert!(rgb(&exr) == frames[1], "the sweep's untilted frame differs from `tiltlens render` of the same camera");

    // The map lights the scene: twice the map radiance, a brighter image (the sun and the
    // emissive backdrop stay).
    let bright = d.path().join("bright.toml");
    std::fs::write(&bright, scene_text("sky2.exr", false)).unwrap();
    let exr2 = d.path().join("bright.exr");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_tiltlens")).arg("render").arg(&bright).arg("-q").arg("-o").arg(&exr2).status().unwrap();
    assert!(st.success());
    let (a, b) = (rgb(&exr), rgb(&exr2));
    let (sa, sb): (f64, f64) = (a.iter().map(|v| *v as f64).sum(), b.iter().map(|v| *v as f64).sum());
    assert!(sb > 1.05 * sa, "doubling the environment map did not brighten the image: {sa} → {sb}");
}
