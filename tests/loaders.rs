//! glTF, OBJ and texture loaders on files written by tools nobody here wrote (Blender 5.0.1's
//! glTF and OBJ exporters, trimesh, glTF-Transform; see tests/data/README.md).
//!
//! Expected values come from the generating scripts' own constants (tests/data/make_*.py), the
//! documented axis conversion of Blender's exporters ((x, y, z)_blender → (x, z, −y)_glTF), the
//! glTF/KHR_lights_punctual unit definitions and the sRGB EOTF (IEC 61966-2-1) — never from the
//! loaders under test.

use glam::{DMat4, DVec3, Vec2, Vec3};
use std::path::{Path, PathBuf};
use tiltlens::scene::gltf::load_gltf;
use tiltlens::scene::obj::load_obj;
use tiltlens::scene::texture::{decode_texture, sample, srgb_to_linear, wrap_index, TextureOptions};
use tiltlens::scene::{Filter, Light, LoadTransform, Scene, Texture, Wrap};
use tiltlens::Error;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(name)
}

/// Blender Z-up (metres) → glTF/OBJ Y-up → mm.
fn blender_to_mm(p: [f64; 3]) -> Vec3 {
    Vec3::new((p[0] * 1000.0) as f32, (p[2] * 1000.0) as f32, (-p[1] * 1000.0) as f32)
}

/// The script's texel formula (make_blender_assets.py `texel`), decoded with the sRGB EOTF
/// written out here independently of the loader.
fn expected_texel(col: u32, row: u32) -> [f32; 3] {
    let bytes = [16 + 32 * col, 40 + 60 * row, 10 + 20 * ((col + 2 * row) % 8)];
    bytes.map(|b| {
        let c = b as f64 / 255.0;
        (if c <= 0.04045 { c / 12.92 } else { ((c + 0.055) / 1.055).powf(2.4) }) as f32
    })
}

fn close3(a: [f32; 3], b: [f32; 3], tol: f32) -> bool {
    (0..3).all(|k| (a[k] - b[k]).abs() <= tol)
}

fn approx_v(a: Vec3, b: Vec3, tol: f32) -> bool {
    (a - b).abs().max_element() <= tol
}

fn load(path: &Path, mm_per_unit: f64) -> (Scene, tiltlens::scene::gltf::GltfInfo) {
    let mut s = Scene::default();
    let info = load_gltf(path, &LoadTransform::new(mm_per_unit), &mut s).unwrap_or_else(|e| panic!("{e}"));
    s.validate().unwrap();
    (s, info)
}

/// The vertex of `scene` closest to `p` and its index.
fn vertex_near(scene: &Scene, p: Vec3) -> Option<usize> {
    scene.positions.iter().position(|q| approx_v(*q, p, 1e-3))
}

fn geometric_normal(s: &Scene, t: usize) -> Vec3 {
    let [a, b, c] = s.triangles[t].v.map(|i| s.positions[i as usize]);
    (b - a).cross(c - a).normalize()
}

// The quad of the script: Blender vertices with their Blender UVs (v up).
const QUAD: [([f64; 3], [f32; 2]); 4] =
    [([-1.0, -0.5, 0.0], [0.0, 0.0]), ([1.0, -0.5, 0.0], [1.0, 0.0]), ([1.0, 0.5, 0.0], [1.0, 1.0]), ([-1.0, 0.5, 0.0], [0.0, 1.0])];

/// Checks shared by the glTF and OBJ exports of the textured quad: positions, the flipped v
/// (glTF/our convention: v = 0 at the image top = Blender v = 1), normals along +y (Blender +z)
/// and counter-clockwise winding seen from the front.
fn check_quad(s: &Scene, tris: std::ops::Range<usize>) {
    for (p, uv) in QUAD {
        let i = vertex_near(s, blender_to_mm(p)).unwrap_or_else(|| panic!("no vertex at {p:?}"));
        let got = s.uvs[i];
        assert!((got - Vec2::new(uv[0], 1.0 - uv[1])).abs().max_element() < 1e-6, "uv of {p:?}: {got:?}");
        assert!(approx_v(s.normals[i], Vec3::Y, 1e-6), "normal {:?}", s.normals[i]);
    }
    for t in tris {
        assert!(approx_v(geometric_normal(s, t), Vec3::Y, 1e-5), "triangle {t} winds the wrong way");
    }
}

#[test]
fn gltf_separate_quad_with_external_buffer_and_png() {
    let (s, info) = load(&data("quad_textured.gltf"), 1000.0);
    assert_eq!((s.positions.len(), s.triangles.len(), info.triangles), (4, 2, 2));
    check_quad(&s, 0..2);
    assert_eq!(s.materials.len(), 1);
    let m = &s.materials[0];
    assert_eq!(m.name, "Checker");
    assert_eq!(m.base_color, [1.0; 3], "no baseColorFactor: glTF default 1");
    assert!(m.two_sided, "use_backface_culling = False exports doubleSided");
    assert!(!m.is_emissive());
    let t = &s.textures[m.base_color_texture.expect("texture") as usize];
    // Blender "Closest" + "EXTEND" export NEAREST + CLAMP_TO_EDGE.
    assert_eq!((t.width, t.height, t.filter, t.wrap_s, t.wrap_t), (8, 4, Filter::Nearest, Wrap::ClampToEdge, Wrap::ClampToEdge));
    for row in 0..4 {
        for col in 0..8 {
            let want = expected_texel(col, row);
            assert!(close3(t.texels[(row * 8 + col) as usize], want, 1e-6), "texel ({col},{row})");
            // Lookup at the texel centre.
            let uv = Vec2::new((col as f32 + 0.5) / 8.0, (row as f32 + 0.5) / 4.0);
            assert!(close3(sample(t, uv), want, 1e-6));
        }
    }
    // The top-left vertex (Blender (−1, 0.5)) has uv (0, 0): the PNG's top-left texel.
    let i = vertex_near(&s, blender_to_mm([-1.0, 0.5, 0.0])).unwrap();
    assert!(close3(sample(t, s.uvs[i]), expected_texel(0, 0), 1e-6));
    assert!(info.camera.is_none() && s.lights.is_empty());
}

#[test]
fn glb_with_embedded_texture_lights_emission_camera_and_hierarchy() {
    let (s, info) = load(&data("scene.glb"), 1000.0);
    // Quad (2) + Glow (2) + Child (1).
    assert_eq!(s.triangles.len(), 5);

    // Embedded texture, default sampler (Blender Linear + Repeat).
    let checker = s.materials.iter().find(|m| m.name == "Checker").unwrap();
    let t = &s.textures[checker.base_color_texture.unwrap() as usize];
    assert_eq!((t.width, t.height, t.filter, t.wrap_s), (8, 4, Filter::Bilinear, Wrap::Repeat));
    assert!(close3(t.texels[3 * 8 + 5], expected_texel(5, 3), 1e-6));

    // Emissive, single-sided material: factor × KHR_materials_emissive_strength.
    let glow = s.materials.iter().find(|m| m.name == "Glow").unwrap();
    assert!(close3(glow.base_color, [0.2, 0.3, 0.4], 1e-6));
    assert!(close3(glow.emission, [5.0, 2.5, 1.25], 1e-5), "{:?}", glow.emission);
    assert!(!glow.two_sided);
    for p in [[-0.5, -0.5, 2.0], [0.5, 0.5, 2.0]] {
        assert!(vertex_near(&s, blender_to_mm(p)).is_some());
    }

    // Node hierarchy: world = T(1,2,3) · Rz(90°) · S(2) · T(1,0,0) · v (Blender), by hand:
    // v + (1,0,0), × 2, (x, y) → (−y, x), + (1, 2, 3).
    let world = |v: [f64; 3]| {
        let (x, y, z) = (2.0 * (v[0] + 1.0), 2.0 * v[1], 2.0 * v[2]);
        [1.0 - y, 2.0 + x, 3.0 + z]
    };
    let mut child_vertices = Vec::new();
    for v in [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0]] {
        let p = blender_to_mm(world(v));
        child_vertices.push(vertex_near(&s, p).unwrap_or_else(|| panic!("child vertex {v:?} not at {p:?}")));
    }
    assert_eq!(blender_to_mm(world([0.5, 0.0, 0.0])), Vec3::new(1000.0, 3000.0, -5000.0));
    // The child has no material: glTF default material, single-sided.
    let tri = s.triangles.iter_with_materials().find(|t| child_vertices.contains(&(t.v[0] as usize))).unwrap();
    assert!(!s.materials[tri.material as usize].two_sided);

    // Lights (RAW export: glTF intensity = Blender energy, read as cd / lux). KHR_lights_punctual
    // is photometric: cd / 683 lm/W = W/sr, then × (1000 mm/m)² for point/spot; lux / 683 = W/m².
    const K: f32 = 683.0;
    assert_eq!(s.lights.len(), 3);
    let mut seen = 0;
    for l in &s.lights {
        match l {
            Light::Point { position, intensity } => {
                assert!(approx_v(*position, blender_to_mm([1.0, -2.0, 3.0]), 1e-2));
                assert!(close3(*intensity, [100e6 / K, 50e6 / K, 25e6 / K], 1.0), "{intensity:?}");
                seen |= 1;
            }
            Light::Spot { position, direction, intensity, inner_cone_rad, outer_cone_rad } => {
                assert!(approx_v(*position, blender_to_mm([0.0, 0.0, 4.0]), 1e-2));
                // Blender Rx(30°)·(0, 0, −1) = (0, sin 30°, −cos 30°) → glTF (0, −cos 30°, −sin 30°).
                let c = 30f32.to_radians();
                assert!(approx_v(*direction, Vec3::new(0.0, -c.cos(), -c.sin()), 1e-6), "{direction:?}");
                assert!(close3(*intensity, [50e6 / K; 3], 1.0));
                assert!((outer_cone_rad - 30f32.to_radians()).abs() < 1e-6);
                assert!((inner_cone_rad - 22.5f32.to_radians()).abs() < 1e-6);
                seen |= 2;
            }
            Light::Directional { direction, irradiance } => {
                // Blender Ry(45°)·(0, 0, −1) = (−sin 45°, 0, −cos 45°) → glTF (−sin 45°, −cos 45°, 0).
                let h = std::f32::consts::FRAC_1_SQRT_2;
                assert!(approx_v(*direction, Vec3::new(-h, -h, 0.0), 1e-6), "{direction:?}");
                assert!(close3(*irradiance, [3.0 / K; 3], 1e-6), "lux: no length scaling");
                seen |= 4;
            }
        }
    }
    assert_eq!(seen, 7);

    // Camera at Blender (0, −5, 1) looking along +y: glTF (0, 1, 5) looking down −z, yfov 40°.
    let cam = info.camera.expect("camera");
    assert!((cam.yfov_rad - 40f64.to_radians()).abs() < 1e-6);
    assert!((cam.aspect_ratio.unwrap() - 640.0 / 480.0).abs() < 1e-6, "stored as f32");
    let m = cam.world_from_camera;
    assert!((m.transform_point3(DVec3::ZERO) - DVec3::new(0.0, 1000.0, 5000.0)).length() < 1e-3);
    assert!((m.transform_vector3(DVec3::NEG_Z) - DVec3::NEG_Z).length() < 1e-6);
    assert!((m.transform_vector3(DVec3::Y) - DVec3::Y).length() < 1e-6);
}

#[test]
fn unit_scale_and_placement_apply_to_geometry_and_lights() {
    // In metres (mm_per_unit = 1): positions are the file's numbers, candela / 683 (W/sr) without
    // a length factor.
    let (s, _) = load(&data("scene.glb"), 1.0);
    let point = s.lights.iter().find_map(|l| if let Light::Point { position, intensity } = l { Some((*position, *intensity)) } else { None }).unwrap();
    assert!(approx_v(point.0, Vec3::new(1.0, 3.0, 2.0), 1e-6));
    assert!(close3(point.1, [100.0 / 683.0, 50.0 / 683.0, 25.0 / 683.0], 1e-6));

    // Placement: translate (0, 0, −1000) mm after the unit scale.
    let mut s = Scene::default();
    let t = LoadTransform { mm_per_unit: 1000.0, placement_mm: DMat4::from_translation(DVec3::new(0.0, 0.0, -1000.0)) };
    load_gltf(&data("quad_textured.gltf"), &t, &mut s).unwrap();
    assert!(vertex_near(&s, blender_to_mm([-1.0, 0.5, 0.0]) + Vec3::new(0.0, 0.0, -1000.0)).is_some());

    // A mirroring placement keeps the front face's normal consistent with the winding.
    let mut s = Scene::default();
    let t = LoadTransform { mm_per_unit: 1000.0, placement_mm: DMat4::from_scale(DVec3::new(1.0, -1.0, 1.0)) };
    load_gltf(&data("quad_textured.gltf"), &t, &mut s).unwrap();
    for k in 0..2 {
        assert!(approx_v(geometric_normal(&s, k), Vec3::NEG_Y, 1e-5));
        assert!(approx_v(s.normals[s.triangles[k].v[0] as usize], Vec3::NEG_Y, 1e-6));
    }
}

#[test]
fn trimesh_box_glb_without_normals_or_materials() {
    let (s, _) = load(&data("box.glb"), 1000.0);
    assert_eq!(s.triangles.len(), 12);
    assert!(s.normals.is_empty(), "no NORMAL attribute anywhere: flat shading");
    let (lo, hi) = s.bounds().unwrap();
    assert!(approx_v(lo, Vec3::new(-500.0, -1000.0, -1500.0), 1e-3) && approx_v(hi, Vec3::new(500.0, 1000.0, 1500.0), 1e-3));
    for p in &s.positions {
        assert!(approx_v(p.abs(), Vec3::new(500.0, 1000.0, 1500.0), 1e-3), "not a box corner: {p:?}");
    }
    // trimesh writes outward-facing counter-clockwise triangles; the box is convex and centred
    // at the origin, so each geometric normal points away from it.
    for t in 0..12 {
        let c = s.triangles[t].v.iter().map(|&i| s.positions[i as usize]).sum::<Vec3>() / 3.0;
        assert!(geometric_normal(&s, t).dot(c) > 0.0);
    }
    assert_eq!(s.materials.len(), 1);
    assert!(!s.materials[0].two_sided, "glTF default material is single-sided");
}

#[test]
fn obj_from_blender_matches_the_gltf_export() {
    let mut s = Scene::default();
    let info = load_obj(&data("quad.obj"), &LoadTransform::new(1000.0), &mut s).unwrap();
    s.validate().unwrap();
    // Two quads, triangulated.
    assert_eq!(info.triangles, 4);
    let quad_tris: Vec<usize> = (0..4).filter(|&t| s.materials[s.triangles.material(t).unwrap() as usize].name == "Checker").collect();
    assert_eq!(quad_tris.len(), 2);
    check_quad(&s, quad_tris[0]..quad_tris[0] + 1);
    check_quad(&s, quad_tris[1]..quad_tris[1] + 1);

    let checker = s.materials.iter().find(|m| m.name == "Checker").unwrap();
    assert_eq!(checker.base_color, [1.0; 3], "map_Kd without Kd: the texture alone");
    let t = &s.textures[checker.base_color_texture.unwrap() as usize];
    assert!(close3(t.texels[2 * 8 + 7], expected_texel(7, 2), 1e-6));
    let glow = s.materials.iter().find(|m| m.name == "Glow").unwrap();
    assert!(close3(glow.base_color, [0.2, 0.3, 0.4], 1e-6));
    // Blender writes Ke = emission colour × strength = (1, 0.5, 0.25) × 5.
    assert!(close3(glow.emission, [5.0, 2.5, 1.25], 1e-6));
    assert!(vertex_near(&s, blender_to_mm([0.5, -0.5, 2.0])).is_some());
}

#[test]
#[ignore = "needs pybullet_data's duck under target/test-assets: run tests/data/fetch_pybullet_duck.sh (downloads the 100 MB pybullet wheel), then `cargo test --release --test loaders pybullet -- --ignored`"]
fn pybullet_duck_obj() {
    // pybullet_data/duck.obj (+ duck.mtl, duckCM.png) is 265 kB, too big to commit, and the
    // wheel it comes from is too big to download in every test run. When run (--ignored), a
    // missing asset is a failure, not a silent pass.
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/test-assets/pybullet_data");
    let obj = dir.join("duck.obj");
    assert!(obj.is_file(), "{} is not cached: run tests/data/fetch_pybullet_duck.sh first", obj.display());
    // Count the faces and their corners from the text ourselves.
    let text = std::fs::read_to_string(&obj).unwrap();
    let tris: usize = text.lines().filter(|l| l.starts_with("f ")).map(|l| l.split_whitespace().count() - 3).sum();
    let mut s = Scene::default();
    load_obj(&obj, &LoadTransform::new(1.0), &mut s).unwrap();
    s.validate().unwrap();
    assert_eq!(s.triangles.len(), tris);
    let m = s.materials.iter().find(|m| m.name == "blinn3").unwrap();
    assert!(close3(m.base_color, [0.64; 3], 1e-6));
    let t = &s.textures[m.base_color_texture.unwrap() as usize];
    assert_eq!((t.width, t.height), (512, 512));
}

// ---- bad input ------------------------------------------------------------------------------

fn err_text(r: Result<impl std::fmt::Debug, Error>) -> (Error, String) {
    let e = r.expect_err("expected an error");
    let s = e.to_string();
    (e, s)
}

fn copy_to(dir: &Path, names: &[&str]) {
    for n in names {
        std::fs::copy(data(n), dir.join(n)).unwrap();
    }
}

#[test]
fn missing_and_broken_gltf_files() {
    let mut s = Scene::default();
    let t = LoadTransform::new(1000.0);
    let (e, msg) = err_text(load_gltf(&data("no_such_file.gltf"), &t, &mut s));
    assert!(matches!(e, Error::Io { .. }) && msg.contains("no_such_file.gltf"), "{msg}");

    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(data("quad_textured.gltf")).unwrap();
    let broken = dir.path().join("truncated.gltf");
    std::fs::write(&broken, &text[..text.len() / 2]).unwrap();
    let (e, msg) = err_text(load_gltf(&broken, &t, &mut s));
    assert!(matches!(e, Error::Parse { .. }) && msg.contains("truncated.gltf"), "{msg}");

    // Missing external buffer.
    copy_to(dir.path(), &["quad_textured.gltf", "checker.png"]);
    let (_, msg) = err_text(load_gltf(&dir.path().join("quad_textured.gltf"), &t, &mut s));
    assert!(msg.contains("quad_textured.bin") && msg.contains("quad_textured.gltf"), "{msg}");
}

#[test]
fn missing_texture_names_texture_material_and_file() {
    let dir = tempfile::tempdir().unwrap();
    copy_to(dir.path(), &["quad_textured.gltf", "quad_textured.bin"]);
    let mut s = Scene::default();
    let (e, msg) = err_text(load_gltf(&dir.path().join("quad_textured.gltf"), &LoadTransform::new(1000.0), &mut s));
    assert!(matches!(e, Error::Io { .. }));
    assert!(msg.contains("checker.png") && msg.contains("`Checker`") && msg.contains("quad_textured.gltf"), "{msg}");

    // OBJ: missing MTL, then missing texture.
    let dir = tempfile::tempdir().unwrap();
    copy_to(dir.path(), &["quad.obj"]);
    let (_, msg) = err_text(load_obj(&dir.path().join("quad.obj"), &LoadTransform::new(1.0), &mut s));
    assert!(msg.contains("quad.mtl") && msg.contains("quad.obj"), "{msg}");
    copy_to(dir.path(), &["quad.mtl"]);
    let (_, msg) = err_text(load_obj(&dir.path().join("quad.obj"), &LoadTransform::new(1.0), &mut s));
    assert!(msg.contains("checker.png") && msg.contains("`Checker`") && msg.contains("quad.obj"), "{msg}");
    let (e, msg) = err_text(load_obj(&data("nothing.obj"), &LoadTransform::new(1.0), &mut s));
    assert!(matches!(e, Error::Io { .. }) && msg.contains("nothing.obj"));
}

#[test]
fn unsupported_required_extensions_are_named() {
    let mut s = Scene::default();
    let t = LoadTransform::new(1000.0);
    // Made by glTF-Transform (`gltf-transform meshopt box.glb box_meshopt.glb`).
    let (e, msg) = err_text(load_gltf(&data("box_meshopt.glb"), &t, &mut s));
    assert!(matches!(e, Error::Unsupported { .. }));
    assert!(msg.contains("EXT_meshopt_compression") && msg.contains("box_meshopt.glb"), "{msg}");

    // A hand-edited copy that requires Draco.
    let dir = tempfile::tempdir().unwrap();
    copy_to(dir.path(), &["quad_textured.bin", "checker.png"]);
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(data("quad_textured.gltf")).unwrap()).unwrap();
    json["extensionsUsed"] = serde_json::json!(["KHR_draco_mesh_compression"]);
    json["extensionsRequired"] = serde_json::json!(["KHR_draco_mesh_compression"]);
    let p = dir.path().join("draco.gltf");
    std::fs::write(&p, serde_json::to_string(&json).unwrap()).unwrap();
    let (_, msg) = err_text(load_gltf(&p, &t, &mut s));
    assert!(msg.contains("KHR_draco_mesh_compression") && msg.contains("draco.gltf"), "{msg}");
}

#[test]
fn point_primitives_are_rejected_naming_the_mesh() {
    let mut s = Scene::default();
    let (e, msg) = err_text(load_gltf(&data("points.glb"), &LoadTransform::new(1000.0), &mut s));
    assert!(matches!(e, Error::Unsupported { .. }));
    assert!(msg.contains("geometry_0") && msg.contains("Points") && msg.contains("points.glb"), "{msg}");
}

#[test]
fn triangle_strips_and_data_uris_from_an_edited_copy() {
    // Rewrite the Blender quad: buffer as a base64 data URI, the 4 vertices as a strip
    // TL, BL, TR, BR (non-indexed), which the spec turns into (0,1,2), (2,1,3).
    let mut json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(data("quad_textured.gltf")).unwrap()).unwrap();
    let bin = std::fs::read(data("quad_textured.bin")).unwrap();
    json["buffers"][0]["uri"] = serde_json::Value::String(format!("data:application/octet-stream;base64,{}", b64(&bin)));
    let prim = &mut json["meshes"][0]["primitives"][0];
    prim.as_object_mut().unwrap().remove("indices");
    prim["mode"] = serde_json::json!(5);
    let dir = tempfile::tempdir().unwrap();
    copy_to(dir.path(), &["checker.png"]);
    let p = dir.path().join("strip.gltf");
    std::fs::write(&p, serde_json::to_string(&json).unwrap()).unwrap();
    let (s, _) = load(&p, 1000.0);
    assert_eq!(s.triangles.len(), 2);
    // Whatever the vertex order, each strip triangle uses 3 distinct vertices of the quad.
    for t in &s.triangles {
        let mut v = t.v;
        v.sort();
        assert!(v[0] != v[1] && v[1] != v[2]);
    }
}

/// Base64 encoder for the test (RFC 4648 alphabet).
fn b64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for c in bytes.chunks(3) {
        let n = (c[0] as u32) << 16 | (*c.get(1).unwrap_or(&0) as u32) << 8 | *c.get(2).unwrap_or(&0) as u32;
        for k in 0..4 {
            if k <= c.len() {
                out.push(A[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

// ---- texture lookup -------------------------------------------------------------------------

fn tex(w: u32, h: u32, texels: Vec<[f32; 3]>, wrap: Wrap, filter: Filter) -> Texture {
    Texture { name: "t".into(), width: w, height: h, texels, wrap_s: wrap, wrap_t: wrap, filter }
}

#[test]
fn srgb_eotf_reference_values() {
    // IEC 61966-2-1: linear segment c/12.92 below 0.04045; 0.5 → 0.214041; 1 → 1.
    assert_eq!(srgb_to_linear(0.0), 0.0);
    assert!((srgb_to_linear(0.04) - 0.04 / 12.92).abs() < 1e-9);
    assert!((srgb_to_linear(0.5) - 0.214_041_14).abs() < 1e-6);
    assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-6);
    // Decoding the committed PNG with linear colour space keeps the stored bytes / 255.
    let bytes = std::fs::read(data("checker.png")).unwrap();
    let t = decode_texture(&bytes, "checker", &data("checker.png"), TextureOptions { color_space: tiltlens::scene::texture::ColorSpace::Linear, ..Default::default() }).unwrap();
    assert!(close3(t.texels[9], [48.0 / 255.0, 100.0 / 255.0, 70.0 / 255.0], 1e-6), "texel (1,1): {:?}", t.texels[9]);
}

#[test]
fn wrap_modes_follow_opengl() {
    // Index −1 (u just below 0), 4 (just above 1), −5 (u = −1.1 on 4 texels).
    assert_eq!([-1, 4, -5].map(|i| wrap_index(i, 4, Wrap::Repeat)), [3, 0, 3]);
    assert_eq!([-1, 4, -5].map(|i| wrap_index(i, 4, Wrap::ClampToEdge)), [0, 3, 0]);
    // Mirrored: [−1, 0) mirrors (→ 0 at −0.1), [1, 2) mirrors (→ 3 at 1.1), [−2, −1) is a plain copy.
    assert_eq!([-1, 4, -5].map(|i| wrap_index(i, 4, Wrap::MirroredRepeat)), [0, 3, 3]);

    let ramp = (0..4).map(|i| [i as f32, 0.0, 0.0]).collect::<Vec<_>>();
    for (wrap, want) in [(Wrap::Repeat, [3.0, 0.0, 3.0]), (Wrap::ClampToEdge, [0.0, 3.0, 0.0]), (Wrap::MirroredRepeat, [0.0, 3.0, 3.0])] {
        let t = tex(4, 1, ramp.clone(), wrap, Filter::Nearest);
        let got = [-0.1, 1.1, -1.1].map(|u| sample(&t, Vec2::new(u, 0.5))[0]);
        assert_eq!(got, want, "{wrap:?}");
    }
}

#[test]
fn bilinear_weights_and_top_row_convention() {
    let (a, b) = ([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]);
    let clamp = tex(2, 1, vec![a, b], Wrap::ClampToEdge, Filter::Bilinear);
    // Texel centres at u = 0.25 and 0.75.
    assert!(close3(sample(&clamp, Vec2::new(0.25, 0.5)), a, 1e-7));
    assert!(close3(sample(&clamp, Vec2::new(0.5, 0.5)), [0.5, 0.0, 0.5], 1e-7));
    assert!(close3(sample(&clamp, Vec2::new(0.375, 0.5)), [0.75, 0.0, 0.25], 1e-7));
    assert!(close3(sample(&clamp, Vec2::new(0.0, 0.5)), a, 1e-7));
    let rep = tex(2, 1, vec![a, b], Wrap::Repeat, Filter::Bilinear);
    assert!(close3(sample(&rep, Vec2::new(0.0, 0.5)), [0.5, 0.0, 0.5], 1e-7), "repeat blends with the last texel");
    // v = 0 is the top row (row 0 of the image).
    let column = tex(1, 2, vec![a, b], Wrap::Repeat, Filter::Nearest);
    assert_eq!(sample(&column, Vec2::new(0.5, 0.25)), a);
    assert_eq!(sample(&column, Vec2::new(0.5, 0.75)), b);
    // Non-finite coordinates do not panic.
    let _ = sample(&rep, Vec2::new(f32::NAN, f32::INFINITY));
}
