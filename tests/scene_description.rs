//! The TOML scene description: schema, resolution of the camera (pivot, focus, placement,
//! sensor scale), inline quads and lights, models without a scene file, and error messages.
//!
//! Expected camera numbers come from the thin-lens / pupil imaging equation written out here
//! (Eq. 13 of the paper: −1/(m_p u) + m_p/û = 1/f), not from the code under test.

use glam::{DVec3, Vec2, Vec3};
use std::path::{Path, PathBuf};
use tiltlens::camera::Radiometry;
use tiltlens::scene::description::{build_camera, load_model_as_scene, load_scene_file, OutputLayer};
use tiltlens::scene::texture::sample;
use tiltlens::scene::Light;
use tiltlens::Error;

fn data(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name).display().to_string().replace('\\', "/")
}

/// Write `text` as scene.toml in a fresh directory (absolute asset paths are allowed).
fn scene_file(text: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("scene.toml");
    std::fs::write(&p, text).unwrap();
    (dir, p)
}

const THIN_CAMERA: &str = r#"
[camera.lens]
focal_length_mm = 50.0
f_number = 2.0
[camera.sensor]
focus_mm = 1000.0
pixel_pitch_mm = 0.01
width_px = 64
height_px = 48
"#;

#[test]
fn thin_lens_focus_and_defaults() {
    let (_d, p) = scene_file(THIN_CAMERA);
    let s = load_scene_file(&p).unwrap();
    let c = &s.camera_desc;
    // Thin lens: 1/v = 1/f − 1/u = 1/50 − 1/1000.
    let v = 1.0 / (1.0 / 50.0 - 1.0 / 1000.0);
    assert!((c.sensor_distance_mm - v).abs() < 1e-9, "{}", c.sensor_distance_mm);
    assert!((c.lens.entrance_pupil_diameter_mm - 25.0).abs() < 1e-12);
    assert_eq!(c.radiometry, Radiometry::Irradiance);
    assert_eq!((c.grid.width_px, c.grid.height_px), (64, 48));
    assert_eq!(s.render.driver.spp, 64);
    assert_eq!(s.render.integrator.max_depth, 5);
    assert_eq!(s.render.integrator.russian_roulette_depth, 3);
    assert!(s.render.output.path.ends_with("out/render.exr") && s.render.output.path.starts_with(p.parent().unwrap()));
    assert!(s.sweep.is_none());
    assert_eq!(s.scene.environment, [0.0; 3]);
}

#[test]
fn pupil_lens_pivot_focus_and_placement() {
    let text = r#"
[camera]
radiometry = "radiance"
[camera.lens]
focal_length_mm = 40.0
pupil_magnification = 2.0
entrance_pupil_mm = -10.0
exit_pupil_mm = 5.0
entrance_pupil_diameter_mm = 8.0
pivot = "exit_pupil"
[camera.sensor]
focus_mm = 1000.0
defocus_mm = 0.5
pixel_pitch_mm = 0.01
width_px = 100
height_px = 80
[camera.placement]
position_mm = [100, 200, 300]
look_at_mm = [100, 200, -700]
"#;
    let (_d, p) = scene_file(text);
    let s = load_scene_file(&p).unwrap();
    let c = &s.camera_desc;
    // Object 1000 mm in front of the reference point: u = −1000 − (−10) from the entrance pupil.
    let (f, mp, u) = (40.0, 2.0, -990.0);
    let uh = mp / (1.0 / f + 1.0 / (mp * u));
    // The pivot is the exit pupil (5 mm behind the reference point).
    assert!((c.pivot_from_reference_mm - 5.0).abs() < 1e-12);
    assert!((c.lens.entrance_pupil_mm + 15.0).abs() < 1e-12 && c.lens.exit_pupil_mm.abs() < 1e-12);
    assert!((c.sensor_distance_mm - (uh + 0.5)).abs() < 1e-9, "{} vs {}", c.sensor_distance_mm, uh + 0.5);
    assert_eq!(c.radiometry, Radiometry::Radiance);
    // {C}'s origin in the world: the placement position + 5 mm along the camera's +z (which
    // points from the target back to the camera, i.e. world +z here).
    let w = c.world_from_camera();
    assert!((w.transform_point3(DVec3::ZERO) - DVec3::new(100.0, 200.0, 305.0)).length() < 1e-9);
    // The central pixel's chief ray (pupil centre sample) leaves the entrance pupil towards the
    // target: origin = reference + (0, 0, −10), direction −z.
    let ray = s.camera.generate_ray(50.0, 40.0, 0.5, 0.5).unwrap();
    assert!((ray.origin - DVec3::new(100.0, 200.0, 290.0)).length() < 1e-9, "{:?}", ray.origin);
    assert!((ray.direction - DVec3::NEG_Z).length() < 1e-9, "{:?}", ray.direction);
}

#[test]
fn look_at_placement_rotates_the_axis() {
    let text = format!("{THIN_CAMERA}\n[camera.placement]\nposition_mm = [0, 0, 0]\nlook_at_mm = [1000, 0, 0]\n");
    let (_d, p) = scene_file(&text);
    let s = load_scene_file(&p).unwrap();
    let ray = s.camera.generate_ray(32.0, 24.0, 0.5, 0.5).unwrap();
    assert!((ray.direction - DVec3::X).length() < 1e-9, "{:?}", ray.direction);
    // Upright images: the top row looks up (+y, the default `up`).
    let top = s.camera.generate_ray(32.0, 0.0, 0.5, 0.5).unwrap();
    assert!(top.direction.y > 0.0);
}

#[test]
fn sensor_scale_keeps_the_field_of_view() {
    let text = THIN_CAMERA.replace("width_px = 64\nheight_px = 48", "width_px = 3380\nheight_px = 2800\nscale = 4.0");
    let (_d, p) = scene_file(&text);
    let g = load_scene_file(&p).unwrap().camera_desc.grid;
    assert_eq!((g.width_px, g.height_px), (845, 700));
    assert!((g.pixel_pitch_mm - 0.04).abs() < 1e-15);
    assert!((g.width_mm() - 33.8).abs() < 1e-9 && (g.height_mm() - 28.0).abs() < 1e-9);
}

#[test]
fn tilts_and_rotation_matrices() {
    let text = THIN_CAMERA.replace("f_number = 2.0", "f_number = 2.0\ntilt_x_deg = 10.0\ntilt_y_deg = -5.0");
    let text = text.replace("height_px = 48", "height_px = 48\nrotation = [[1, 0, 0], [0, 0.8, -0.6], [0, 0.6, 0.8]]");
    let (_d, p) = scene_file(&text);
    let s = load_scene_file(&p).unwrap();
    let (tx, ty) = (10f64.to_radians(), (-5f64).to_radians());
    // R·ẑ = (sin ty, sin tx cos ty, cos tx cos ty) (CONVENTIONS.md).
    let axis = s.camera.lens_pose().rotation.axis();
    assert!((axis - DVec3::new(ty.sin(), tx.sin() * ty.cos(), tx.cos() * ty.cos())).length() < 1e-12);
    // The sensor's matrix (row-major; third column = normal (0, −0.6, 0.8)): tilt_x = atan2(−0.6, 0.8).
    assert!((s.camera.sensor().normal() - DVec3::new(0.0, -0.6, 0.8)).length() < 1e-12);
    assert!((s.camera_desc.sensor_pose.tilt_x_deg - (-0.6f64).atan2(0.8).to_degrees()).abs() < 1e-9);

    // Re-posing for a sweep.
    let d2 = s.camera_desc.with_lens_tilts_deg(5.0, 0.0).unwrap();
    let cam2 = build_camera(&d2).unwrap();
    let a = 5f64.to_radians();
    assert!((cam2.lens_pose().rotation.axis() - DVec3::new(0.0, a.sin(), a.cos())).length() < 1e-12);
    // The description serialises for sidecars.
    let json = serde_json::to_value(&d2).unwrap();
    assert_eq!(json["lens_pose"]["tilt_x_deg"], 5.0);
}

#[test]
fn quads_lights_environment_and_settings() {
    let text = format!(
        r#"
[[quad]]
center_mm = [0, 0, -1000]
size_mm = [80, 40]
texture = "{tex}"
texture_filter = "nearest"
base_color = [1, 1, 1]

[[quad]]
center_mm = [0, -100, -1000]
size_mm = [500, 500]
normal = [0, 1, 0]
emission = [2, 2, 2]
two_sided = false

[[light]]
type = "point"
position_mm = [0, 0, 0]
intensity = [1e6, 2e6, 3e6]

[[light]]
type = "spot"
position_mm = [0, 500, -1000]
direction = [0, -2, 0]
intensity = [5, 5, 5]
inner_cone_deg = 10
outer_cone_deg = 20

[[light]]
type = "directional"
direction = [0, 0, -1]
intensity = [0.5, 0.5, 0.5]

[environment]
radiance = [0.1, 0.2, 0.3]

[render]
spp = 8
time_budget_s = 2.5
sampler = "independent"
max_depth = 1
seed = 7
threads = 2

[output]
path = "renders/x.exr"
layers = ["depth", "normal"]

[sweep]
lens_tilt_x_deg = {{ from = -5, to = 5, steps = 11 }}
{THIN_CAMERA}"#,
        tex = data("checker.png")
    );
    let (_d, p) = scene_file(&text);
    let s = load_scene_file(&p).unwrap();
    let sc = &s.scene;
    assert_eq!(sc.triangles.len(), 4);
    // Quad 0 (normal +z): top-left corner (−40, 20, −1000) has uv (0, 0), i.e. the PNG's
    // top-left texel; top-right (40, 20) has u = 1; both triangles wind counter-clockwise.
    let find = |p: Vec3| sc.positions.iter().position(|q| (*q - p).abs().max_element() < 1e-3).unwrap();
    let tl = find(Vec3::new(-40.0, 20.0, -1000.0));
    let tr = find(Vec3::new(40.0, 20.0, -1000.0));
    let bl = find(Vec3::new(-40.0, -20.0, -1000.0));
    assert_eq!((sc.uvs[tl], sc.uvs[tr], sc.uvs[bl]), (Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(0.0, 1.0)));
    let tex = &sc.textures[sc.materials[0].base_color_texture.unwrap() as usize];
    let b = [16.0f64 / 255.0, 40.0 / 255.0, 10.0 / 255.0].map(|c| if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) } as f32);
    let got = sample(tex, sc.uvs[tl] + Vec2::splat(1e-4));
    assert!((0..3).all(|k| (got[k] - b[k]).abs() < 1e-6), "{got:?} vs {b:?}");
    for t in 0..2 {
        let [a, b2, c] = sc.triangles[t].v.map(|i| sc.positions[i as usize]);
        assert!(((b2 - a).cross(c - a).normalize() - Vec3::Z).length() < 1e-6);
    }
    // Quad 1 (normal +y): its texture top (local +y) points to world −z (far).
    let far = find(Vec3::new(-250.0, -100.0, -1250.0));
    assert_eq!(sc.uvs[far], Vec2::new(0.0, 0.0));
    for t in 2..4 {
        let [a, b2, c] = sc.triangles[t].v.map(|i| sc.positions[i as usize]);
        assert!(((b2 - a).cross(c - a).normalize() - Vec3::Y).length() < 1e-6);
    }
    let m1 = &sc.materials[sc.triangles.material(2).unwrap() as usize];
    assert_eq!((m1.emission, m1.two_sided, m1.base_color), ([2.0; 3], false, [0.8; 3]));

    assert_eq!(sc.lights[0], Light::Point { position: Vec3::ZERO, intensity: [1e6, 2e6, 3e6] });
    match &sc.lights[1] {
        Light::Spot { direction, inner_cone_rad, outer_cone_rad, .. } => {
            assert_eq!(*direction, Vec3::NEG_Y);
            assert!((inner_cone_rad - 10f32.to_radians()).abs() < 1e-7 && (outer_cone_rad - 20f32.to_radians()).abs() < 1e-7);
        }
        l => panic!("{l:?}"),
    }
    assert_eq!(sc.lights[2], Light::Directional { direction: Vec3::NEG_Z, irradiance: [0.5; 3] });
    assert_eq!(sc.environment, [0.1, 0.2, 0.3]);

    let r = &s.render;
    assert_eq!((r.driver.spp, r.driver.time_budget_s, r.integrator.max_depth, r.driver.seed, r.driver.threads), (8, Some(2.5), 1, 7, Some(2)));
    assert_eq!(r.driver.sampler, tiltlens::sampler::SamplerKind::Independent);
    assert_eq!(s.render.output.layers, vec![OutputLayer::Depth, OutputLayer::Normal]);
    assert_eq!(s.render.output.path, p.parent().unwrap().join("renders/x.exr"));
    let sweep = s.sweep.unwrap();
    assert_eq!(sweep["lens_tilt_x_deg"]["steps"].as_integer(), Some(11));
}

#[test]
fn geometry_units_and_placement() {
    // trimesh's box: extents (1, 2, 3) m. Rotated 90° about y, then moved 1 m back:
    // Ry(90°): (x, y, z) → (z, y, −x); corner (500, 1000, 1500) → (1500, 1000, −500) − (0, 0, 1000).
    let text = format!(
        "[[geometry]]\nfile = \"{}\"\ntranslate_mm = [0, 0, -1000]\nrotate_deg = [0, 90, 0]\n\n[[geometry]]\nfile = \"{}\"\nunits = \"m\"\n{THIN_CAMERA}",
        data("box.glb"),
        data("quad.obj")
    );
    let (_d, p) = scene_file(&text);
    let s = load_scene_file(&p).unwrap();
    let box_pts = &s.scene.positions[..8.min(s.scene.positions.len())];
    let (lo, hi) = box_pts.iter().fold((Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)), |(l, h), q| (l.min(*q), h.max(*q)));
    assert!((lo - Vec3::new(-1500.0, -1000.0, -1500.0)).abs().max_element() < 1e-2, "{lo:?}");
    assert!((hi - Vec3::new(1500.0, 1000.0, -500.0)).abs().max_element() < 1e-2, "{hi:?}");
    // OBJ in metres: the Blender quad corner (1, 0.5, 0) is at (1000, 0, −500) mm.
    assert!(s.scene.positions.iter().any(|q| (*q - Vec3::new(1000.0, 0.0, -500.0)).abs().max_element() < 1e-3));
    // The same OBJ with the OBJ default (mm): the corner at (1, 0, −0.5).
    let text = format!("[[geometry]]\nfile = \"{}\"\n{THIN_CAMERA}", data("quad.obj"));
    let (_d, p) = scene_file(&text);
    let s = load_scene_file(&p).unwrap();
    assert!(s.scene.positions.iter().any(|q| (*q - Vec3::new(1.0, 0.0, -0.5)).abs().max_element() < 1e-6));
}

#[test]
fn gltf_camera_when_the_scene_file_has_none_and_model_rendering() {
    // scene.glb's camera: glTF (0, 1, 5) m looking down −z, yfov 40°, aspect 4:3.
    let check = |s: &tiltlens::scene::description::LoadedScene| {
        let g = s.camera_desc.grid;
        assert_eq!((g.width_px, g.height_px), (640, 480));
        let c = s.camera.generate_ray(320.0, 240.0, 0.5, 0.5).unwrap();
        assert!((c.origin - DVec3::new(0.0, 1000.0, 5000.0)).length() < 1e-3);
        assert!((c.direction - DVec3::NEG_Z).length() < 1e-9);
        // The top edge of the image (row 0) is yfov/2 = 20° above the axis.
        let top = s.camera.generate_ray(320.0, 0.0, 0.5, 0.5).unwrap();
        let got = top.direction.y.atan2(-top.direction.z);
        assert!((got - 20f64.to_radians()).abs() < 1e-7, "top edge at {} deg (yfov is stored as f32)", got.to_degrees());
        // The right edge: horizontal half-angle atan(tan 20° · 4/3).
        let right = s.camera.generate_ray(640.0, 240.0, 0.5, 0.5).unwrap();
        assert!((right.direction.x.atan2(-right.direction.z) - (20f64.to_radians().tan() * 4.0 / 3.0).atan()).abs() < 1e-7);
    };
    let m = load_model_as_scene(Path::new(&data("scene.glb")), 0, 0).unwrap();
    check(&m);
    assert_eq!(m.scene.lights.len(), 3);
    assert_eq!(m.scene.environment, [0.0; 3], "the model has lights: no fill environment");
    let (_d, p) = scene_file(&format!("[[geometry]]\nfile = \"{}\"\n", data("scene.glb")));
    check(&load_scene_file(&p).unwrap());

    // No camera, no lights: the box framed from +z, dim environment.
    let b = load_model_as_scene(Path::new(&data("box.glb")), 320, 240).unwrap();
    assert_eq!(b.scene.environment, [0.1; 3]);
    let c = b.camera.generate_ray(160.0, 120.0, 0.5, 0.5).unwrap();
    assert!((c.direction - DVec3::NEG_Z).length() < 1e-9 && c.origin.x.abs() < 1e-9 && c.origin.y.abs() < 1e-9);
    assert!(c.origin.z > 1500.0, "camera outside the box");
    // Every box corner is inside the field of view.
    let half = 20f64.to_radians();
    for p in &b.scene.positions {
        let d = p.as_dvec3() - c.origin;
        assert!((d.y / -d.z).abs() < half.tan() && (d.x / -d.z).abs() < half.tan() * 4.0 / 3.0);
    }
}

#[test]
fn example_scenes_load() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/examples");
    let q = load_scene_file(&root.join("textured_quad.toml")).unwrap();
    assert_eq!((q.scene.triangles.len(), q.scene.textures.len(), q.scene.lights.len()), (2, 1, 1));
    assert_eq!((q.camera_desc.grid.width_px, q.camera_desc.grid.height_px), (320, 240));
    let o = load_scene_file(&root.join("obj_scene.toml")).unwrap();
    assert_eq!(o.scene.triangles.len(), 4);
    assert!(o.scene.materials.iter().any(|m| m.is_emissive()));
}

// ---- errors -----------------------------------------------------------------------------------

fn err(text: &str) -> (Error, String) {
    let (_d, p) = scene_file(text);
    let e = load_scene_file(&p).expect_err("expected an error");
    let s = e.to_string();
    (e, s)
}

fn invalid_key(e: &Error) -> &str {
    match e {
        Error::InvalidParameter { key, .. } => key,
        other => panic!("not InvalidParameter: {other}"),
    }
}

#[test]
fn non_finite_and_impossible_values_name_key_and_file() {
    let (e, msg) = err(&THIN_CAMERA.replace("focal_length_mm = 50.0", "focal_length_mm = nan"));
    assert_eq!(invalid_key(&e), "camera.lens.focal_length_mm");
    assert!(msg.contains("scene.toml"), "{msg}");
    let (e, msg) = err(&THIN_CAMERA.replace("pixel_pitch_mm = 0.01", "pixel_pitch_mm = inf"));
    assert_eq!(invalid_key(&e), "camera.sensor.pixel_pitch_mm");
    assert!(msg.contains("scene.toml"));
    let (e, _) = err(&THIN_CAMERA.replace("f_number = 2.0", "f_number = -2.0"));
    assert_eq!(invalid_key(&e), "camera.lens.f_number");
    let (e, _) = err(&THIN_CAMERA.replace("f_number = 2.0", "f_number = 2.0\ntilt_x_deg = 95.0"));
    assert_eq!(invalid_key(&e), "camera.lens.tilt_x_deg");
    let (e, _) = err(&THIN_CAMERA.replace("focus_mm = 1000.0", "focus_mm = 30.0"));
    assert_eq!(invalid_key(&e), "camera.sensor.focus_mm", "inside the focal length");
    let (e, _) = err(&format!("{THIN_CAMERA}\n[camera.placement]\nto_world = [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"));
    assert_eq!(invalid_key(&e), "camera.placement.to_world");
    let (e, _) = err(&format!("[[light]]\ntype = \"point\"\nposition_mm = [0, 0, 0]\nintensity = [1, -1, 1]\n{THIN_CAMERA}"));
    assert_eq!(invalid_key(&e), "light[0].intensity[1]");
    let (e, _) = err(&format!("[[quad]]\ncenter_mm = [0, 0, nan]\nsize_mm = [1, 1]\n{THIN_CAMERA}"));
    assert_eq!(invalid_key(&e), "quad[0].center_mm[2]");
    let (e, _) = err(&format!("[render]\nspp = 0\n{THIN_CAMERA}"));
    assert_eq!(invalid_key(&e), "render.spp");
    let (e, _) = err(&THIN_CAMERA.replace("focus_mm = 1000.0", "focus_mm = 1000.0\ndistance_mm = 50.0"));
    assert_eq!(invalid_key(&e), "camera.sensor.focus_mm", "both distance and focus");
}

#[test]
fn unknown_keys_missing_keys_and_files() {
    let (e, msg) = err(&THIN_CAMERA.replace("f_number = 2.0", "f_number = 2.0\nfocal_lenght_mm = 3"));
    assert!(matches!(e, Error::Parse { .. }));
    assert!(msg.contains("focal_lenght_mm") && msg.contains("scene.toml"), "{msg}");
    let (_, msg) = err(&format!("[render]\nspp = 4\nbogus = true\n{THIN_CAMERA}"));
    assert!(msg.contains("bogus"), "{msg}");
    let (e, msg) = err(&THIN_CAMERA.replace("pixel_pitch_mm = 0.01\n", ""));
    assert!(matches!(e, Error::MissingKey { .. }) && msg.contains("camera.sensor.pixel_pitch_mm") && msg.contains("scene.toml"), "{msg}");
    let (e, msg) = err("[[quad]]\ncenter_mm = [0, 0, 0]\nsize_mm = [1, 1]\n");
    assert!(matches!(e, Error::MissingKey { .. }) && msg.contains("camera"), "{msg}");
    let (_, msg) = err(&format!("[[geometry]]\nfile = \"missing/model.glb\"\n{THIN_CAMERA}"));
    assert!(msg.contains("missing/model.glb"), "{msg}");
    let (_, msg) = err(&format!("[[quad]]\ncenter_mm = [0, 0, 0]\nsize_mm = [1, 1]\ntexture = \"nope.png\"\n{THIN_CAMERA}"));
    assert!(msg.contains("nope.png") && msg.contains("quad[0].texture") && msg.contains("scene.toml"), "{msg}");
    let (e, msg) = err(&format!("[[geometry]]\nfile = \"model.ply\"\n{THIN_CAMERA}"));
    assert!(matches!(e, Error::Unsupported { .. }) && msg.contains("model.ply"), "{msg}");
    let missing = Path::new("/nonexistent/dir/scene.toml");
    let e = load_scene_file(missing).unwrap_err();
    assert!(matches!(e, Error::Io { .. }) && e.to_string().contains("scene.toml"));
}

#[test]
fn pivot_choices() {
    let lens = "focal_length_mm = 50.0\nf_number = 2.0\nentrance_pupil_mm = -4.0\nexit_pupil_mm = 6.0\n";
    let base = THIN_CAMERA.replace("focal_length_mm = 50.0\nf_number = 2.0\n", lens);
    for (pivot, want) in [("", -4.0), ("pivot = \"reference\"\n", 0.0), ("pivot = \"exit_pupil\"\n", 6.0), ("pivot = { offset_mm = 3 }\n", -1.0)] {
        let (_d, p) = scene_file(&base.replace("exit_pupil_mm = 6.0\n", &format!("exit_pupil_mm = 6.0\n{pivot}")));
        let c = load_scene_file(&p).unwrap().camera_desc;
        assert!((c.pivot_from_reference_mm - want).abs() < 1e-12, "{pivot}: {}", c.pivot_from_reference_mm);
        // Positions relative to the pivot; the pupils themselves stay put in the world.
        assert!((c.lens.entrance_pupil_mm + want - -4.0).abs() < 1e-12 && (c.lens.exit_pupil_mm + want - 6.0).abs() < 1e-12);
        let e_world = c.world_from_camera().transform_point3(DVec3::new(0.0, 0.0, c.lens.entrance_pupil_mm));
        assert!((e_world - DVec3::new(0.0, 0.0, -4.0)).length() < 1e-12);
    }
    let (e, msg) = err(&base.replace("exit_pupil_mm = 6.0\n", "exit_pupil_mm = 6.0\npivot = \"middle\"\n"));
    assert_eq!(invalid_key(&e), "camera.lens.pivot");
    assert!(msg.contains("entrance_pupil") && msg.contains("scene.toml"), "{msg}");
    let (e, _) = err(&base.replace("exit_pupil_mm = 6.0\n", "exit_pupil_mm = 6.0\npivot = { ofset_mm = 1 }\n"));
    assert_eq!(invalid_key(&e), "camera.lens.pivot.ofset_mm");
}

// ---- texture_color_space ----------------------------------------------------------------------

/// A flat-lit quad filling the view, textured with one 8-bit code everywhere, seen by the thin
/// lens: the texture's colour space decides the albedo. Expected values from the definitions:
/// "linear" → code / 255; "srgb" (the default) → the IEC 61966-2-1 decode of code / 255, written
/// out here. Radiance of a Lambertian face lit by irradiance π is the albedo, and the camera's
/// weight is normalised to 1 for unit radiance at the image centre.
#[test]
fn texture_color_space_linear_uses_the_codes_as_values() {
    use tiltlens::accel::Accel;
    use tiltlens::pipeline::render_scene;
    let dir = tempfile::tempdir().unwrap();
    let code = 128u8;
    image::RgbImage::from_pixel(8, 8, image::Rgb([code, code, code])).save(dir.path().join("flat.png")).unwrap();
    let scene = |cs: &str| {
        format!(
            "[[quad]]\ncenter_mm = [0, 0, -1000]\nsize_mm = [400, 400]\nnormal = [0, 0, 1]\nbase_color = [1, 1, 1]\ntexture = \"flat.png\"\n{cs}\n\
             [[light]]\ntype = \"directional\"\ndirection = [0, 0, -1]\nintensity = [3.14159265358979, 3.14159265358979, 3.14159265358979]\n\
             [render]\nspp = 64\nmax_depth = 1\nseed = 3\nsampler = \"independent\"\n{THIN_CAMERA}"
        )
    };
    let c = code as f64 / 255.0;
    let srgb = ((c + 0.055) / 1.055).powf(2.4); // 0.2158605
    let mut centre = Vec::new();
    for (name, cs, want) in [("lin", "texture_color_space = \"linear\"", c), ("srgb", "texture_color_space = \"srgb\"", srgb), ("default", "", srgb)] {
        let p = dir.path().join(format!("{name}.toml"));
        std::fs::write(&p, scene(cs)).unwrap();
        let ls = load_scene_file(&p).unwrap();
        // The loaded texel itself: exact (f32 of the value).
        let tex = &ls.scene.textures[ls.scene.materials[0].base_color_texture.unwrap() as usize];
        let t = sample(tex, Vec2::new(0.5, 0.5));
        assert!((t[0] as f64 - want).abs() < 1e-6, "{name}: texel {t:?} vs {want}");
        // The rendered centre pixel: within 6 standard errors of the mean (independent sampler,
        // so the film's variance is honest; false alarm ≈ 2e-9 per check).
        let accel = Accel::build(&ls.scene).unwrap();
        let r = render_scene(&ls.scene, &accel, &ls.camera, &ls.render, false).unwrap();
        let px = r.film.pixel(32, 24);
        let (m, se) = (px.mean_rgb()[1], px.variance_of_mean(1).sqrt());
        assert!((m - want).abs() <= 6.0 * se + 1e-6, "{name}: centre {m} ± {se} vs {want}");
        centre.push(r.film.pixels.iter().map(|p| p.mean_rgb()[1]).collect::<Vec<_>>());
    }
    // Same seed, same paths: the two images differ by the albedo factor alone, pixel by pixel.
    let k = c / srgb;
    for (a, b) in centre[0].iter().zip(&centre[1]) {
        assert!((a - k * b).abs() <= 1e-5 * a.abs().max(1e-3), "{a} vs {k} x {b}");
    }
    assert_eq!(centre[1], centre[2], "srgb is the default");
    // Bad values name the key, the value and the file.
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, scene("texture_color_space = \"rec2020\"")).unwrap();
    let msg = load_scene_file(&bad).unwrap_err().to_string();
    assert!(msg.contains("texture_color_space") && msg.contains("rec2020") && msg.contains("bad.toml"), "{msg}");
    let (e, msg) = err(&format!("[[quad]]\ncenter_mm = [0, 0, -1000]\nsize_mm = [1, 1]\ntexture_color_space = \"linear\"\n{THIN_CAMERA}"));
    assert_eq!(invalid_key(&e), "quad[0].texture_color_space");
    assert!(msg.contains("no `texture`") && msg.contains("scene.toml"), "{msg}");
}
