//! Export of a loaded scene and camera for the Mitsuba 3 cross-check (`reference/`, Python).
//!
//! The cross-check renders the *same numbers* in an independent renderer, so the exporter writes
//! the scene after loading (world space, mm, linear texels as tiltlens decoded them), not the
//! source files. `reference/load_export.py` turns an export directory into a Mitsuba scene;
//! `reference/pupil_sensor.py` re-implements the pupil camera from the paper's equations.
//!
//! ## Directory layout
//! - `scene.json` (schema below);
//! - `meshes/mesh_NNN.ply`: one binary little-endian PLY per material (triangles of that
//!   material, vertices compacted), properties `x y z` [`nx ny nz`] [`u v`] as float32, faces as
//!   `list uchar int vertex_indices`. Winding is kept, so the geometric normal
//!   (v1 − v0) × (v2 − v0) is the front face in both renderers. `u v` are as in
//!   [`Scene`](crate::scene::Scene): v = 0 is the top row of the texture (glTF convention);
//! - `textures/tex_NNN.exr`: each texture's linear texels, float32 RGB, row 0 at the top.
//!
//! ## `scene.json` schema (`"format": "tiltlens-mitsuba/1"`)
//! ```text
//! { "format": "tiltlens-mitsuba/1", "units": "mm",
//!   "film": {"width": W, "height": H},
//!   "integrator": {"max_depth_tiltlens": N, "mitsuba_max_depth": N + 1, "spp": S},
//!   "environment": [r, g, b],                          // constant radiance of escaping rays
//!   "environment_map": null | {"file", "width", "height", "rotation_deg", "source"},
//!                      // equirectangular radiance (replaces "environment"), Mitsuba `envmap` axes
//!   "textures": [{"file", "width", "height", "wrap_s", "wrap_t", "filter", "name"}],
//!   "shapes": [{"ply", "material", "triangles", "vertices", "has_normals", "has_uvs",
//!               "two_sided",
//!               "reflectance": [r, g, b],              // factor; times the texture if present
//!               "reflectance_texture": {"file", "wrap_s", "wrap_t", "filter"},   // optional
//!               "emission": [r, g, b],                 // radiance factor; times the texture
//!               "emission_texture": {...}}],           // optional
//!   "lights": [{"type": "point", "position", "intensity"},
//!              {"type": "spot", "position", "direction", "intensity",
//!               "inner_cone_deg", "outer_cone_deg"},
//!              {"type": "directional", "direction", "irradiance"}],
//!   "camera": {"kind": "thinlens" | "perspective" | "pupil", "radiometry": "irradiance" | "radiance",
//!              "focal_length_mm", "pupil_magnification", "entrance_pupil_mm", "exit_pupil_mm",
//!              "entrance_pupil_diameter_mm", "lens_rotation": 3 x 3 rows,
//!              "sensor_distance_mm", "sensor_rotation": 3 x 3 rows, "pixel_pitch_mm",
//!              "width_px", "height_px", "world_from_camera": 4 x 4 rows,
//!              // only for thinlens / perspective (Mitsuba's built-in parameters):
//!              "to_world": 4 x 4 rows, "fov_deg", "fov_axis": "x",
//!              "aperture_radius", "focus_distance"} }
//! ```
//! Wrap modes are `repeat` / `mirrored_repeat` / `clamp_to_edge`, filters `nearest` / `bilinear`
//! (the serde names of [`Wrap`](crate::scene::Wrap)/[`Filter`](crate::scene::Filter)). Light units as in [`Light`]: a point light of
//! intensity I gives irradiance I cosθ / r² (r in mm), exactly Mitsuba's `point` `intensity`
//! with a scene in mm. Mitsuba counts the camera segment in `max_depth` (its 2 = direct
//! lighting = our 1), hence `mitsuba_max_depth = N + 1`.
//!
//! ## When the built-in Mitsuba cameras are exact
//! `thinlens`/`perspective` weight every ray 1, so they stand for our camera only with
//! `Radiometry::Radiance`, an untilted lens and sensor and m_p = 1. For such a lens the object
//! side *is* a thin lens placed at the entrance pupil E: an object-space ray leaves the
//! entrance-pupil point e and passes through the conjugate X of the sensor point, and with
//! m_p = 1 the pupil lens formula −1/u + 1/û = 1/f (Eq. 13; u from E, û from Ê) is the thin-lens
//! formula; the image side is the same thin lens shifted by d = d̂_e − d_e, which no object-space
//! quantity sees. Hence: origin at E, aperture radius h_e/2, focus distance −u = f û/(û − f),
//! and, since the chief ray through E keeps its direction (Eq. 7 with M_p = I) and meets the
//! sensor û behind Ê, tan(fov_x/2) = (W/2)/û with W the sensor width. A sensor at or inside the
//! rear focal length (û ≤ f, conjugates at or beyond infinity) or a diverging lens has no
//! `thinlens` equivalent and is exported as `pupil`. A pinhole becomes `perspective`.
//!
//! Mitsuba's camera looks along its local +z, local +x is image *left*, +y up and film (0, 0) is
//! the top-left pixel; our {C} looks down −z with +x right. The local-to-{C} map is therefore
//! diag(−1, 1, −1) (a half turn about y), and `to_world = world_from_camera · T(E) · diag(−1, 1, −1)`.
//! With that, pixel column grows with −x_I and row with +y_I as in [`SensorGrid`](crate::sensor_grid::SensorGrid).

use crate::camera::{PupilCamera, Radiometry};
use crate::error::{Error, Result};
use crate::scene::{Light, Scene, Shading, Texture, TextureTransforms};
use glam::{DMat4, DVec3};
use serde_json::{json, Value};
use std::io::Write;
use std::path::Path;

/// The schema tag written to `scene.json`.
pub(crate) const FORMAT: &str = "tiltlens-mitsuba/1";

/// Which Mitsuba sensor reproduces the camera.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MitsubaCameraKind {
    ThinLens,
    Perspective,
    /// Only the `tiltlens_pupil` plugin of `reference/pupil_sensor.py` is exact.
    Pupil,
}

impl MitsubaCameraKind {
    pub fn name(self) -> &'static str {
        match self {
            MitsubaCameraKind::ThinLens => "thinlens",
            MitsubaCameraKind::Perspective => "perspective",
            MitsubaCameraKind::Pupil => "pupil",
        }
    }
}

/// Parameters of Mitsuba's built-in `thinlens` / `perspective` sensor equivalent to a camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MitsubaBuiltinCamera {
    pub kind: MitsubaCameraKind,
    /// Mitsuba camera-local → world (mm).
    pub to_world: DMat4,
    /// Full field of view along the film's x axis (degrees).
    pub fov_x_deg: f64,
    /// Radius of the aperture disk (mm); 0 for `perspective`.
    pub aperture_radius_mm: f64,
    /// Distance of the plane in focus along the Mitsuba camera's +z (mm); infinite for `perspective`.
    pub focus_distance_mm: f64,
}

/// The built-in Mitsuba camera that is exactly our camera, or `None` when only the pupil sensor
/// plugin is (see the module docs for the derivation and the conditions).
pub fn builtin_camera(camera: &PupilCamera) -> Option<MitsubaBuiltinCamera> {
    const EPS: f64 = 1e-12;
    let is_identity = |m: &glam::DMat3| (*m - glam::DMat3::IDENTITY).to_cols_array().iter().all(|v| v.abs() < EPS);
    let lens = &camera.lens();
    if camera.radiometry() != Radiometry::Radiance
        || !is_identity(&camera.lens_pose().rotation.0)
        || !is_identity(&camera.sensor().rotation.0)
        || (lens.pupil_magnification - 1.0).abs() > EPS
    {
        return None;
    }
    let f = lens.focal_length_mm;
    // Sensor distance behind the exit pupil.
    let uh = camera.sensor().distance_mm - lens.exit_pupil_mm;
    if !(uh > 0.0) {
        return None;
    }
    let half_width_mm = 0.5 * camera.grid().width_mm();
    let fov_x_deg = 2.0 * (half_width_mm / uh).atan().to_degrees();
    // Mitsuba local (x left, y up, looking along +z) → {C} (x right, y up, looking along −z).
    let flip = DMat4::from_cols_array_2d(&[[-1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]);
    let to_world = camera.world_from_camera() * DMat4::from_translation(DVec3::new(0.0, 0.0, lens.entrance_pupil_mm)) * flip;
    if lens.is_pinhole() {
        return Some(MitsubaBuiltinCamera { kind: MitsubaCameraKind::Perspective, to_world, fov_x_deg, aperture_radius_mm: 0.0, focus_distance_mm: f64::INFINITY });
    }
    if !(f > 0.0 && uh > f) {
        return None;
    }
    let focus_distance_mm = f * uh / (uh - f);
    if !focus_distance_mm.is_finite() {
        return None;
    }
    Some(MitsubaBuiltinCamera {
        kind: MitsubaCameraKind::ThinLens,
        to_world,
        fov_x_deg,
        aperture_radius_mm: 0.5 * lens.entrance_pupil_diameter_mm,
        focus_distance_mm,
    })
}

fn mat4_rows(m: &DMat4) -> Value {
    let c = m.to_cols_array_2d();
    json!((0..4).map(|r| (0..4).map(|k| c[k][r]).collect::<Vec<f64>>()).collect::<Vec<_>>())
}

/// The `camera` object of `scene.json`.
pub(crate) fn camera_json(camera: &PupilCamera) -> Value {
    let lens = &camera.lens();
    let builtin = builtin_camera(camera);
    let mut v = json!({
        "kind": builtin.map_or(MitsubaCameraKind::Pupil, |b| b.kind).name(),
        "radiometry": match camera.radiometry() { Radiometry::Irradiance => "irradiance", Radiometry::Radiance => "radiance" },
        "focal_length_mm": lens.focal_length_mm,
        "pupil_magnification": lens.pupil_magnification,
        "entrance_pupil_mm": lens.entrance_pupil_mm,
        "exit_pupil_mm": lens.exit_pupil_mm,
        "entrance_pupil_diameter_mm": lens.entrance_pupil_diameter_mm,
        "lens_rotation": camera.lens_pose().rotation.to_rows(),
        "sensor_distance_mm": camera.sensor().distance_mm,
        "sensor_rotation": camera.sensor().rotation.to_rows(),
        "pixel_pitch_mm": camera.grid().pixel_pitch_mm,
        "width_px": camera.grid().width_px,
        "height_px": camera.grid().height_px,
        "world_from_camera": mat4_rows(&camera.world_from_camera()),
    });
    if let Some(b) = builtin {
        let o = v.as_object_mut().expect("json object");
        o.insert("to_world".into(), mat4_rows(&b.to_world));
        o.insert("fov_deg".into(), json!(b.fov_x_deg));
        o.insert("fov_axis".into(), json!("x"));
        o.insert("aperture_radius".into(), json!(b.aperture_radius_mm));
        // JSON has no infinity: a pinhole's focus distance is irrelevant, write null.
        o.insert("focus_distance".into(), if b.focus_distance_mm.is_finite() { json!(b.focus_distance_mm) } else { Value::Null });
    }
    v
}

fn enum_name<T: serde::Serialize>(v: T) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

fn texture_ref(scene: &Scene, index: u32, key: &str) -> Result<Value> {
    let t = scene
        .textures
        .get(index as usize)
        .ok_or_else(|| Error::invalid(key, index, format!("texture index out of range (scene has {})", scene.textures.len())))?;
    Ok(json!({"file": texture_file(index), "wrap_s": enum_name(t.wrap_s), "wrap_t": enum_name(t.wrap_t), "filter": enum_name(t.filter)}))
}

fn texture_file(index: u32) -> String {
    format!("textures/tex_{index:03}.exr")
}

/// Write `bytes` to `path` through a temporary name in the same directory, then rename.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    f.write_all(bytes).map_err(|e| Error::io(&tmp, e))?;
    f.sync_all().map_err(|e| Error::io(&tmp, e))?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

/// A binary little-endian PLY of the triangles of one material (vertices compacted).
/// Returns the bytes and the (vertex, triangle) counts.
pub(crate) fn ply_for_material(scene: &Scene, material: u32) -> Result<(Vec<u8>, usize, usize)> {
    let n = scene.positions.len();
    let has_normals = !scene.normals.is_empty();
    let has_uvs = !scene.uvs.is_empty();
    if has_normals && scene.normals.len() != n {
        return Err(Error::invalid("scene.normals", scene.normals.len(), format!("must be empty or match the {n} positions")));
    }
    if has_uvs && scene.uvs.len() != n {
        return Err(Error::invalid("scene.uvs", scene.uvs.len(), format!("must be empty or match the {n} positions")));
    }
    let mut remap = vec![u32::MAX; n];
    let mut used: Vec<u32> = Vec::new();
    let mut faces: Vec<[u32; 3]> = Vec::new();
    for (ti, t) in scene.triangles.iter().enumerate().filter(|&(i, _)| scene.triangles.material(i) == Some(material)) {
        let mut f = [0u32; 3];
        for (k, &vi) in t.v.iter().enumerate() {
            let slot = remap
                .get_mut(vi as usize)
                .ok_or_else(|| Error::invalid(format!("scene.triangles[{ti}]"), vi, format!("vertex index out of range ({n} vertices)")))?;
            if *slot == u32::MAX {
                *slot = used.len() as u32;
                used.push(vi);
            }
            f[k] = *slot;
        }
        faces.push(f);
    }
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment tiltlens export: material {material}, world space mm\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\n",
        used.len()
    );
    if has_normals {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if has_uvs {
        header.push_str("property float u\nproperty float v\n");
    }
    header.push_str(&format!("element face {}\nproperty list uchar int vertex_indices\nend_header\n", faces.len()));
    let stride = 12 + if has_normals { 12 } else { 0 } + if has_uvs { 8 } else { 0 };
    let mut out = Vec::with_capacity(header.len() + used.len() * stride + faces.len() * 13);
    out.extend_from_slice(header.as_bytes());
    for &vi in &used {
        let vi = vi as usize;
        for c in scene.positions[vi].to_array() {
            out.extend_from_slice(&c.to_le_bytes());
        }
        if has_normals {
            for c in scene.normals[vi].to_array() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        if has_uvs {
            for c in scene.uvs[vi].to_array() {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    for f in &faces {
        out.push(3u8);
        for &i in f {
            out.extend_from_slice(&(i as i32).to_le_bytes());
        }
    }
    Ok((out, used.len(), faces.len()))
}

fn write_texture_exr(path: &Path, t: &Texture) -> Result<()> {
    let (w, h) = (t.width as usize, t.height as usize);
    if w == 0 || h == 0 || t.texels.len() != w * h {
        return Err(Error::invalid(format!("texture `{}`", t.name), format!("{}x{} with {} texels", t.width, t.height, t.texels.len()), "texel count must equal width x height ≥ 1"));
    }
    // Through the crate's one EXR writer: deterministic bytes (chunks in order) and an atomic
    // write under an unpredictable temp name, like every other file the tool writes.
    let chans: Vec<Vec<f32>> = (0..3).map(|k| t.texels.iter().map(|c| c[k]).collect()).collect();
    crate::output::write_exr_channels(path, t.width, t.height, &[("R", &chans[0]), ("G", &chans[1]), ("B", &chans[2])])
}

/// What the export had to leave out of the camera: `[camera.optics]` entries that Mitsuba's
/// sensors (and the exported pupil sensor plugin) cannot represent. Mitsuba renders the
/// geometric pupil camera; each entry names the scene key and what it does in tiltlens.
pub fn optics_not_exported(camera: &PupilCamera) -> Vec<String> {
    let mut out = Vec::new();
    if camera.traced().is_some() {
        out.push("camera.optics.model = \"traced\" (rays traced through the prescription; exported as the pupil model)".to_string());
    }
    if let Some(w) = camera.wave_optics() {
        let d = &w.desc;
        if d.diffraction {
            out.push(format!("camera.optics.diffraction (wave-optics PSF at {:?} nm)", d.wavelengths_nm()));
        }
        if d.zernike_standard.iter().any(|z| z.waves != 0.0) {
            out.push("camera.optics.zernike_standard (wavefront aberrations)".to_string());
        }
        if !d.seidel.is_zero() {
            out.push("camera.optics.seidel (wavefront aberrations)".to_string());
        }
        if d.aperture.blades != 0 {
            out.push(format!("camera.optics.aperture (a {}-blade aperture; exported as a disk)", d.aperture.blades));
        }
    }
    out
}

/// What an export wrote and what it left out (also in `scene.json` as `not_exported`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ExportReport {
    /// [`optics_not_exported`]: empty when the export is the whole camera.
    pub not_exported: Vec<String>,
}

fn v3(v: glam::Vec3) -> Value {
    json!(v.to_array())
}

/// Write the export directory `dir` (created if needed): `scene.json`, `meshes/`, `textures/`.
/// `max_depth` is tiltlens's path depth (1 = direct lighting), `spp` the samples per pixel the
/// reference render should use.
///
/// `[camera.optics]` beyond the geometric pupil camera (diffraction, aberrations, aperture
/// blades, `model = "traced"`) is left out — Mitsuba gets the geometric camera — and named in
/// the returned report and in `scene.json` (`not_exported`), so the caller can warn and a
/// reference script can refuse to compare images that cannot agree. Exporting rather than
/// refusing: geometry, materials and lights still transfer exactly, and that is what a user
/// exporting a Zemax-grade scene to Mitsuba wants; the omission is never silent.
pub fn export_scene(scene: &Scene, camera: &PupilCamera, max_depth: u32, spp: u32, dir: &Path) -> Result<ExportReport> {
    for sub in ["", "meshes", "textures"] {
        let d = dir.join(sub);
        std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
    }
    let mut textures = Vec::new();
    for (i, t) in scene.textures.iter().enumerate() {
        let file = texture_file(i as u32);
        write_texture_exr(&dir.join(&file), t)?;
        textures.push(json!({"file": file, "name": t.name, "width": t.width, "height": t.height,
            "wrap_s": enum_name(t.wrap_s), "wrap_t": enum_name(t.wrap_t), "filter": enum_name(t.filter)}));
    }
    let mut shapes = Vec::new();
    for (mi, m) in scene.materials.iter().enumerate() {
        let (bytes, nv, nt) = ply_for_material(scene, mi as u32)?;
        if nt == 0 {
            continue;
        }
        // Export only what Mitsuba represents exactly: its `principled` BSDF is not the glTF
        // Appendix B BRDF, and alpha/texture transforms would need plugins of their own.
        if m.shading != Shading::Diffuse || m.has_alpha() || m.transforms != TextureTransforms::default() {
            return Err(Error::invalid(
                format!("materials[{mi}] (`{}`)", m.name),
                [
                    (m.shading != Shading::Diffuse).then_some("glTF metallic-roughness BRDF"),
                    m.has_alpha().then_some("alpha MASK/BLEND"),
                    (m.transforms != TextureTransforms::default()).then_some("KHR_texture_transform"),
                ]
                .into_iter()
                .flatten()
                .collect::<Vec<_>>()
                .join(" + "),
                "the Mitsuba export represents diffuse opaque materials only (no exact Mitsuba equivalent of the glTF metallic-roughness BRDF, alpha or KHR_texture_transform); load glTF geometry with `materials = \"diffuse\"` to cross-check it",
            ));
        }
        let file = format!("meshes/mesh_{mi:03}.ply");
        write_atomic(&dir.join(&file), &bytes)?;
        let mut s = json!({
            "ply": file, "material": m.name, "triangles": nt, "vertices": nv,
            "has_normals": !scene.normals.is_empty(), "has_uvs": !scene.uvs.is_empty(),
            "two_sided": m.two_sided, "reflectance": m.base_color, "emission": m.emission,
        });
        let o = s.as_object_mut().expect("json object");
        if let Some(t) = m.base_color_texture {
            o.insert("reflectance_texture".into(), texture_ref(scene, t, &format!("materials[{mi}].base_color_texture"))?);
        }
        if let Some(t) = m.emission_texture {
            o.insert("emission_texture".into(), texture_ref(scene, t, &format!("materials[{mi}].emission_texture"))?);
        }
        shapes.push(s);
    }
    let lights: Vec<Value> = scene
        .lights
        .iter()
        .map(|l| match l {
            Light::Point { position, intensity } => json!({"type": "point", "position": v3(*position), "intensity": intensity}),
            Light::Spot { position, direction, intensity, inner_cone_rad, outer_cone_rad } => json!({
                "type": "spot", "position": v3(*position), "direction": v3(*direction), "intensity": intensity,
                "inner_cone_deg": (*inner_cone_rad as f64).to_degrees(), "outer_cone_deg": (*outer_cone_rad as f64).to_degrees()}),
            Light::Directional { direction, irradiance } => json!({"type": "directional", "direction": v3(*direction), "irradiance": irradiance}),
        })
        .collect();
    // The environment map: its texels (intensity applied) as a float32 EXR and its rotation about
    // +y; crate::envmap's orientation is Mitsuba's `envmap` convention (checked by
    // reference/test_envmap_orientation.py). Mitsuba interpolates the map bilinearly where
    // tiltlens looks up the nearest texel: equal for maps smooth at texel scale.
    let environment_map = match &scene.environment_map {
        Some(m) => {
            let file = "textures/environment.exr";
            let chans: Vec<Vec<f32>> = (0..3).map(|k| m.texels.iter().map(|t| t[k]).collect()).collect();
            crate::output::write_exr_channels(&dir.join(file), m.width, m.height, &[("R", &chans[0]), ("G", &chans[1]), ("B", &chans[2])])?;
            json!({"file": file, "width": m.width, "height": m.height, "rotation_deg": m.rotation_deg, "source": m.source})
        }
        None => Value::Null,
    };
    let doc = json!({
        "format": FORMAT,
        "environment_map": environment_map,
        "units": "mm",
        "film": {"width": camera.grid().width_px, "height": camera.grid().height_px},
        "integrator": {"max_depth_tiltlens": max_depth, "mitsuba_max_depth": max_depth + 1, "spp": spp},
        "environment": scene.environment,
        "textures": textures,
        "shapes": shapes,
        "lights": lights,
        "camera": camera_json(camera),
    });
    let not_exported = optics_not_exported(camera);
    let mut doc = doc;
    if !not_exported.is_empty() {
        // Only when something is left out: a plain geometric export keeps its bytes.
        doc.as_object_mut().expect("json object").insert("not_exported".into(), json!(not_exported));
    }
    let text = serde_json::to_string_pretty(&doc).map_err(|e| Error::parse(dir.join("scene.json"), e.to_string()))?;
    write_atomic(&dir.join("scene.json"), text.as_bytes())?;
    Ok(ExportReport { not_exported })
}
