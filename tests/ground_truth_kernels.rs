//! The pupil-model ground truth's row loop (crate::sweep::ground_truth) with its frame constants
//! hoisted and compiled in several copies (portable, AVX2, AVX-512F): on a frame with a tilted
//! lens and a tilted sensor, every copy this CPU runs gives the same depth and CoC bits as a
//! per-pixel reference built from the public pieces the loop used before (the chief ray of
//! `chief_ray_for_sensor_point`, `Accel::intersect`, `blur_diameter_mm`), and the dispatched
//! `ground_truth` is one of them.

use std::path::PathBuf;
use tiltlens::accel::{Accel, Ray};
use tiltlens::camera::desc::CameraDesc;
use tiltlens::optics::imaging::{chief_ray_for_sensor_point, collineation};
use tiltlens::optics::{LensPose, SensorPose};
use tiltlens::scene::description::load_scene_file;
use tiltlens::scene::Scene;
use tiltlens::sweep::ground_truth::{blur_diameter_mm, exit_pupil_rim, ground_truth, ground_truth_with_kernel, GroundTruthKernel};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The card scene at 211 x 175 with the lens tilted (4°, −3°) and the sensor (−2.5°, 3.5°):
/// blur ellipses that are not centrally symmetric, depths on three cards and background misses.
fn tilted_frame() -> (Scene, CameraDesc) {
    let loaded = load_scene_file(&root().join("scenes/tests/cards_small.toml")).unwrap();
    let desc = loaded.camera_desc.with_lens_tilts_deg(4.0, -3.0).unwrap().with_sensor_tilts_deg(-2.5, 3.5).unwrap();
    (loaded.scene, desc)
}

/// The layers as the ground truth computed them before (session 7), one pixel at a time.
fn reference_layers(desc: &CameraDesc, scene: &Scene, accel: &Accel) -> (Vec<f32>, Vec<f32>) {
    assert!(scene.materials.iter().all(|m| !m.has_alpha()), "the reference traces with Accel::intersect");
    let pose = LensPose { rotation: desc.lens_pose.rotation("lens").unwrap() };
    let sensor = SensorPose::new(desc.sensor_distance_mm, desc.sensor_pose.rotation("sensor").unwrap()).unwrap();
    let grid = desc.grid;
    let (w, h) = (grid.width_px as usize, grid.height_px as usize);
    let world = desc.world_from_camera();
    let camera_from_world = world.inverse();
    let k = collineation(&desc.lens, &pose);
    let rim = exit_pupil_rim(desc, &pose);
    let cap_mm = grid.width_mm().hypot(grid.height_mm());
    let (mut depth, mut coc) = (vec![f32::INFINITY; w * h], vec![-1.0f32; w * h]);
    for row in 0..h {
        for col in 0..w {
            let s = grid.sensor_from_pixel(col as f64 + 0.5, row as f64 + 0.5);
            let Ok((e, d)) = chief_ray_for_sensor_point(&desc.lens, &pose, &sensor, s.x, s.y) else { continue };
            let o = world.transform_point3(e);
            let dir = world.transform_vector3(d).normalize();
            let Some(hit) = accel.intersect(&Ray::new(o.as_vec3(), dir.as_vec3())) else { continue };
            let t = hit.t as f64;
            depth[row * w + col] = t as f32;
            let x = camera_from_world.transform_point3(o + dir * t);
            coc[row * w + col] = (blur_diameter_mm(k * x.extend(1.0), &rim, &sensor, cap_mm) / grid.pixel_pitch_mm) as f32;
        }
    }
    (depth, coc)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn every_kernel_equals_the_per_pixel_reference_bit_for_bit() {
    let (scene, desc) = tilted_frame();
    assert!(!desc.lens.is_pinhole());
    let accel = Accel::build(&scene).unwrap();
    let (depth, coc) = reference_layers(&desc, &scene, &accel);
    // Not a vacuous comparison: hits, misses and a spread of blurs.
    let hits = depth.iter().filter(|z| z.is_finite()).count();
    assert!(hits > depth.len() / 4 && hits < depth.len(), "hits {hits} of {}", depth.len());
    let (lo, hi) = coc.iter().filter(|&&c| c >= 0.0).fold((f32::INFINITY, 0.0f32), |(lo, hi), &c| (lo.min(c), hi.max(c)));
    assert!(lo < 2.0 && hi > 2.0 * lo + 1.0, "CoC {lo}..{hi} px");
    let kernels = GroundTruthKernel::available();
    eprintln!("kernels compared: {kernels:?}");
    for &kernel in &kernels {
        let gt = ground_truth_with_kernel(&desc, &scene, &accel, kernel).unwrap();
        assert_eq!(bits(&gt.depth_mm), bits(&depth), "{kernel:?}: depth");
        assert_eq!(bits(&gt.coc_px), bits(&coc), "{kernel:?}: CoC");
    }
    let gt = ground_truth(&desc, &scene, &accel).unwrap();
    assert_eq!((bits(&gt.depth_mm), bits(&gt.coc_px)), (bits(&depth), bits(&coc)), "dispatched");
}

#[test]
fn a_kernel_the_cpu_lacks_is_an_error() {
    let (scene, desc) = tilted_frame();
    let accel = Accel::build(&scene).unwrap();
    for kernel in [GroundTruthKernel::Avx2, GroundTruthKernel::Avx512] {
        let r = ground_truth_with_kernel(&desc, &scene, &accel, kernel);
        assert_eq!(r.is_ok(), GroundTruthKernel::available().contains(&kernel), "{kernel:?}");
    }
}
