//! glTF 2.0 loader (`.gltf` with external or data-URI buffers/images, and binary `.glb`).
//!
//! What is read (glTF 2.0 specification, Khronos, and the ratified extensions named below):
//! - the default scene's node hierarchy (or the first scene, or every root node when the file has
//!   no scene), world matrices = product of the node matrices from the root (TRS or `matrix`);
//! - mesh primitives in mode TRIANGLES (indexed or not); TRIANGLE_STRIP and TRIANGLE_FAN are
//!   converted to triangles with the winding rules of the specification (§3.7.2.1); points and
//!   lines are an error naming the mesh. Attributes POSITION, NORMAL and TEXCOORD_0 (any
//!   component type the `gltf` crate converts, normalised integers included). Primitives
//!   without NORMAL are flat-shaded (their vertices get the zero normal, see
//!   [`Scene::shading_normal`]). Skins and morph targets are ignored (rest pose);
//! - materials: the glTF 2.0 metallic-roughness model ([`crate::material`], Appendix B):
//!   `baseColorFactor` (RGB; its alpha for MASK/BLEND) × `baseColorTexture` (sRGB; its alpha
//!   channel kept as a separate linear texture when alphaMode is not OPAQUE),
//!   `metallicFactor`/`roughnessFactor` × `metallicRoughnessTexture` (linear, B/G),
//!   `normalTexture` (linear) + `scale`, `alphaMode` + `alphaCutoff`, `KHR_texture_transform`
//!   (offset, rotation, scale) on every textureInfo and the normalTexture,
//!   `emissiveFactor` × `KHR_materials_emissive_strength` × `emissiveTexture` (sRGB, as the
//!   emitted radiance), `doubleSided`. `occlusionTexture` is ignored (the path tracer computes
//!   occlusion). With [`GltfOptions::diffuse_materials`] (`materials = "diffuse"` in a scene
//!   file) materials are diffuse base colour, opaque, as before. Textures use TEXCOORD_0 and
//!   their sampler's wrap modes and magnification filter (NEAREST → nearest, otherwise
//!   bilinear); a `texCoord` other than 0 is an error. A primitive without a material gets the
//!   glTF default material (metallic 1, roughness 1, base colour 1; as diffuse: grey 0.8),
//!   single-sided;
//! - `KHR_lights_punctual`: point and spot intensities are in candela (lm/sr), directional in
//!   lux (lm/m²), each times the light's `color`. Our convention (scene/mod.rs) is irradiance
//!   I cosθ / r² with r in mm, so point/spot intensities are multiplied by `mm_per_unit²`
//!   (10⁶ for metres); directional irradiance is unchanged. `range` is ignored (the spec allows
//!   it to be ignored; inverse-square fall-off is physical). A spot's cone angles are kept
//!   (glTF: full intensity inside the inner cone, smooth fall-off to the outer cone);
//! - the first perspective camera in node order, as [`GltfCamera`] (the glTF camera looks down
//!   its local −z with +y up, which is exactly our frame {C}).
//!
//! Files whose `extensionsRequired` lists anything but `KHR_lights_punctual`,
//! `KHR_materials_emissive_strength` and `KHR_texture_transform` (e.g. `KHR_draco_mesh_compression`,
//! `EXT_meshopt_compression`, `KHR_texture_basisu`, `KHR_mesh_quantization`) are rejected with
//! an error naming the extension and the file.
//!
//! Units: glTF lengths are metres; [`LoadTransform::mm_per_unit`] (default 1000) converts them.

use super::texture::{decode_alpha_texture, decode_texture, ColorSpace, TextureOptions};
use super::{AlphaMode, Filter, Light, LoadTransform, Material, Scene, Shading, TexTransform, TextureTransforms, Triangle, Wrap};
use crate::error::{Error, Result};
use glam::{DMat3, DMat4, DVec3, Vec2, Vec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Extensions we implement; any other *required* extension is an error.
pub const SUPPORTED_REQUIRED_EXTENSIONS: &[&str] = &["KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_texture_transform"];

/// Name of the texture-transform extension on a textureInfo.
const TT: &str = "KHR_texture_transform";

/// How a glTF texture's texels are decoded: colour (sRGB) or data (linear).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum TexKind {
    Srgb,
    Linear,
}

/// Options of the glTF loader.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GltfOptions {
    /// Load every material as diffuse base colour (the renderer's original model; what the
    /// Mitsuba cross-check represents exactly) instead of the glTF metallic-roughness BRDF.
    pub diffuse_materials: bool,
}

/// The typed `KHR_texture_transform` of a textureInfo (the `gltf` crate parses it there; on a
/// normalTexture it stays a raw extension value) as the JSON that [`texture_transform`] reads.
fn info_transform(info: &::gltf::texture::Info) -> Option<serde_json::Value> {
    let t = info.texture_transform()?;
    let mut m = serde_json::Map::new();
    m.insert("offset".into(), serde_json::json!(t.offset()));
    m.insert("rotation".into(), serde_json::json!(t.rotation()));
    m.insert("scale".into(), serde_json::json!(t.scale()));
    if let Some(tc) = t.tex_coord() {
        m.insert("texCoord".into(), serde_json::json!(tc));
    }
    Some(serde_json::Value::Object(m))
}

/// A textureInfo's `KHR_texture_transform` (None when absent or the identity). A `texCoord`
/// other than 0 (on the textureInfo or as the extension's override) is an error: only
/// TEXCOORD_0 is loaded.
fn texture_transform(ext: Option<&serde_json::Value>, tex_coord: u32, key: &str, path: &Path) -> Result<Option<TexTransform>> {
    let mut tc = tex_coord;
    let mut t = TexTransform { offset: [0.0, 0.0], rotation_rad: 0.0, scale: [1.0, 1.0] };
    if let Some(v) = ext {
        let bad = |what: &str| Error::invalid(format!("{key}.extensions.KHR_texture_transform.{what} in {}", path.display()), v.get(what).map(|x| x.to_string()).unwrap_or_default(), "must be finite numbers (offset, scale: 2; rotation: 1; texCoord: integer ≥ 0)");
        let pair = |what: &str, dflt: [f32; 2]| -> Result<[f32; 2]> {
            match v.get(what) {
                None => Ok(dflt),
                Some(a) => {
                    let a = a.as_array().filter(|a| a.len() == 2).ok_or_else(|| bad(what))?;
                    let x = a[0].as_f64().ok_or_else(|| bad(what))? as f32;
                    let y = a[1].as_f64().ok_or_else(|| bad(what))? as f32;
                    if x.is_finite() && y.is_finite() { Ok([x, y]) } else { Err(bad(what)) }
                }
            }
        };
        t.offset = pair("offset", [0.0, 0.0])?;
        t.scale = pair("scale", [1.0, 1.0])?;
        if let Some(r) = v.get("rotation") {
            t.rotation_rad = r.as_f64().filter(|r| r.is_finite()).ok_or_else(|| bad("rotation"))? as f32;
        }
        if let Some(c) = v.get("texCoord") {
            tc = c.as_u64().ok_or_else(|| bad("texCoord"))? as u32;
        }
    }
    if tc != 0 {
        return Err(Error::unsupported(path, format!("{key}: texCoord {tc} (only TEXCOORD_0 is loaded)")));
    }
    let identity = t.offset == [0.0, 0.0] && t.rotation_rad == 0.0 && t.scale == [1.0, 1.0];
    Ok((!identity).then_some(t))
}

/// Millimetres per glTF unit (glTF lengths are metres).
pub const GLTF_MM_PER_UNIT: f64 = 1000.0;

/// The first perspective camera of a glTF file.
#[derive(Clone, Debug, PartialEq)]
pub struct GltfCamera {
    pub name: String,
    /// Rigid transform from the camera frame (looking down −z, +y up; lengths in mm) to world mm.
    /// Any scale in the node hierarchy is removed.
    pub world_from_camera: DMat4,
    /// Vertical field of view (radians).
    pub yfov_rad: f64,
    /// Width / height, if the file gives it.
    pub aspect_ratio: Option<f64>,
}

/// What loading a glTF file produced besides the geometry appended to the scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GltfInfo {
    pub camera: Option<GltfCamera>,
    /// Triangles and lights appended.
    pub triangles: usize,
    pub lights: usize,
}

/// Load a glTF/GLB file into `scene` (appending geometry, materials, textures and lights).
pub fn load_gltf(path: &Path, transform: &LoadTransform, scene: &mut Scene) -> Result<GltfInfo> {
    load_gltf_with(path, transform, GltfOptions::default(), scene)
}

/// [`load_gltf`] with loader options.
pub fn load_gltf_with(path: &Path, transform: &LoadTransform, options: GltfOptions, scene: &mut Scene) -> Result<GltfInfo> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let raw = ::gltf::Gltf::from_slice_without_validation(&bytes)
        .map_err(|e| Error::parse(path, format!("not a valid glTF file: {e}")))?;
    for ext in raw.document.extensions_required() {
        if !SUPPORTED_REQUIRED_EXTENSIONS.contains(&ext) {
            return Err(Error::unsupported(
                path,
                format!("glTF extension `{ext}` is required by the file but not supported by tiltlens (supported: {})", SUPPORTED_REQUIRED_EXTENSIONS.join(", ")),
            ));
        }
    }
    let blob = raw.blob;
    let document = ::gltf::Document::from_json(raw.document.into_json())
        .map_err(|e| Error::parse(path, format!("invalid glTF: {e}")))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let buffers = load_buffers(&document, path, &base, blob)?;
    let mut loader = Loader {
        path,
        base,
        document: &document,
        buffers,
        transform: *transform,
        options,
        textures: HashMap::new(),
        alpha_textures: HashMap::new(),
        materials: HashMap::new(),
        default_material: None,
        info: GltfInfo::default(),
    };
    loader.load(scene)?;
    Ok(loader.info)
}

struct Loader<'a> {
    path: &'a Path,
    base: PathBuf,
    document: &'a ::gltf::Document,
    buffers: Vec<Vec<u8>>,
    transform: LoadTransform,
    options: GltfOptions,
    /// (glTF texture index, colour space) → scene texture index.
    textures: HashMap<(usize, TexKind), u32>,
    /// glTF texture index → scene texture holding its image's alpha (None: no alpha channel).
    alpha_textures: HashMap<usize, Option<u32>>,
    /// glTF material index → scene material index.
    materials: HashMap<usize, u32>,
    default_material: Option<u32>,
    info: GltfInfo,
}

/// Deepest node nesting we follow (guards against cyclic or absurd hierarchies).
const MAX_DEPTH: usize = 512;

impl<'a> Loader<'a> {
    fn load(&mut self, scene: &mut Scene) -> Result<()> {
        let doc = self.document;
        let roots: Vec<::gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
            Some(s) => s.nodes().collect(),
            None => {
                // No scene: every node that is nobody's child is a root.
                let mut is_child = vec![false; doc.nodes().len()];
                for n in doc.nodes() {
                    for c in n.children() {
                        is_child[c.index()] = true;
                    }
                }
                doc.nodes().filter(|n| !is_child[n.index()]).collect()
            }
        };
        let root_m = self.transform.world_from_file();
        let mut stack: Vec<(::gltf::Node, DMat4, usize)> = roots.into_iter().rev().map(|n| (n, root_m, 0)).collect();
        while let Some((node, parent_m, depth)) = stack.pop() {
            if depth > MAX_DEPTH {
                return Err(Error::parse(self.path, format!("node hierarchy deeper than {MAX_DEPTH} (cyclic?) at node {}", node.index())));
            }
            let local = node.transform().matrix();
            let local = DMat4::from_cols_array_2d(&local.map(|c| c.map(|x| x as f64)));
            let m = parent_m * local;
            if !m.is_finite() {
                return Err(Error::parse(self.path, format!("node {} has a non-finite transform", node_label(&node))));
            }
            if let Some(mesh) = node.mesh() {
                self.load_mesh(&mesh, &m, scene)?;
            }
            if let Some(light) = node.light() {
                self.load_light(&light, &node, &m, scene)?;
            }
            if let Some(cam) = node.camera() {
                if self.info.camera.is_none() {
                    if let ::gltf::camera::Projection::Perspective(p) = cam.projection() {
                        let yfov = p.yfov() as f64;
                        if !(yfov.is_finite() && yfov > 0.0 && yfov < std::f64::consts::PI) {
                            return Err(Error::parse(self.path, format!("camera `{}` has yfov {yfov} rad (must lie in (0, π))", cam.name().unwrap_or("?"))));
                        }
                        self.info.camera = Some(GltfCamera {
                            name: cam.name().or(node.name()).unwrap_or("camera").to_string(),
                            world_from_camera: rigid_part(&m),
                            yfov_rad: yfov,
                            aspect_ratio: p.aspect_ratio().map(|a| a as f64).filter(|a| a.is_finite() && *a > 0.0),
                        });
                    }
                }
            }
            let children: Vec<_> = node.children().collect();
            for c in children.into_iter().rev() {
                stack.push((c, m, depth + 1));
            }
        }
        Ok(())
    }

    fn load_mesh(&mut self, mesh: &::gltf::Mesh, m: &DMat4, scene: &mut Scene) -> Result<()> {
        use ::gltf::mesh::Mode;
        let label = match mesh.name() {
            Some(n) => format!("mesh `{n}` (index {})", mesh.index()),
            None => format!("mesh {}", mesh.index()),
        };
        let normal_m = DMat3::from_mat4(*m).inverse().transpose();
        let flips = DMat3::from_mat4(*m).determinant() < 0.0;
        for prim in mesh.primitives() {
            let mode = prim.mode();
            if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
                return Err(Error::unsupported(
                    self.path,
                    format!("{label}, primitive {}: mode {mode:?} (only triangles, triangle strips and fans can be rendered)", prim.index()),
                ));
            }
            let buffers = &self.buffers;
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
            let positions: Vec<[f32; 3]> = match reader.read_positions() {
                Some(p) => p.collect(),
                None => return Err(Error::parse(self.path, format!("{label}, primitive {}: no POSITION attribute", prim.index()))),
            };
            let normals: Option<Vec<[f32; 3]>> = reader.read_normals().map(|n| n.collect());
            let uvs: Option<Vec<[f32; 2]>> = reader.read_tex_coords(0).map(|t| t.into_f32().collect());
            let n = positions.len();
            for (what, len) in [("NORMAL", normals.as_ref().map(|v| v.len())), ("TEXCOORD_0", uvs.as_ref().map(|v| v.len()))] {
                if let Some(len) = len {
                    if len != n {
                        return Err(Error::parse(self.path, format!("{label}, primitive {}: {what} has {len} elements but POSITION has {n}", prim.index())));
                    }
                }
            }
            let indices: Vec<u32> = match reader.read_indices() {
                Some(i) => i.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            if let Some(bad) = indices.iter().find(|&&i| i as usize >= n) {
                return Err(Error::parse(self.path, format!("{label}, primitive {}: index {bad} out of range ({n} vertices)", prim.index())));
            }
            let tris = triangulate(mode, &indices);
            if tris.is_empty() {
                continue;
            }
            let material = self.material(prim.material(), scene)?;

            let first = scene.positions.len() as u32;
            for (k, p) in positions.iter().enumerate() {
                let wp = m.transform_point3(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                if !wp.is_finite() {
                    return Err(Error::parse(self.path, format!("{label}, primitive {}: vertex {k} is not finite", prim.index())));
                }
                let nrm = normals.as_ref().map(|ns| {
                    let v = normal_m * DVec3::new(ns[k][0] as f64, ns[k][1] as f64, ns[k][2] as f64);
                    let v = v.normalize_or_zero();
                    if v.is_finite() { v.as_vec3() } else { Vec3::ZERO }
                });
                let uv = uvs.as_ref().map(|t| Vec2::new(t[k][0], t[k][1]));
                scene.push_vertex(wp.as_vec3(), nrm, uv);
            }
            for t in tris {
                let v = if flips { [t[0], t[2], t[1]] } else { t };
                scene.triangles.push(Triangle { v: v.map(|i| first + i), material });
                self.info.triangles += 1;
            }
        }
        Ok(())
    }

    fn material(&mut self, mat: ::gltf::Material, scene: &mut Scene) -> Result<u32> {
        let Some(idx) = mat.index() else {
            if let Some(d) = self.default_material {
                return Ok(d);
            }
            // glTF default material: metallic 1, roughness 1, base colour 1 (spec §3.9.2); as
            // diffuse grey 0.8 when materials are loaded as diffuse.
            let d = if self.options.diffuse_materials {
                Material { name: "gltf default".into(), two_sided: false, ..Material::default() }
            } else {
                Material { name: "gltf default".into(), two_sided: false, base_color: [1.0; 3], shading: Shading::GltfPbr, metallic: 1.0, roughness: 1.0, ..Material::default() }
            };
            let d = scene.add_material(d);
            self.default_material = Some(d);
            return Ok(d);
        };
        if let Some(&m) = self.materials.get(&idx) {
            return Ok(m);
        }
        let name = mat.name().map(str::to_string).unwrap_or_else(|| format!("material {idx}"));
        let pbr = mat.pbr_metallic_roughness();
        let bc = pbr.base_color_factor();
        let strength = mat.emissive_strength().unwrap_or(1.0);
        let ef = mat.emissive_factor();
        let key = |k: &str| format!("materials[{idx}].{k} (`{name}`) in {}", self.path.display());
        let base_color = [bc[0], bc[1], bc[2]];
        let emission = [ef[0] * strength, ef[1] * strength, ef[2] * strength];
        for (k, v) in [("baseColorFactor", base_color), ("emissiveFactor × emissiveStrength", emission)] {
            if v.iter().any(|x| !x.is_finite() || *x < 0.0) {
                return Err(Error::invalid(key(k), format!("{v:?}"), "must be finite and ≥ 0"));
            }
        }
        let unit = |k: &str, v: f32| -> Result<f32> {
            if v.is_finite() && (0.0..=1.0).contains(&v) {
                Ok(v)
            } else {
                Err(Error::invalid(key(k), v, "must lie in [0, 1]"))
            }
        };
        let alpha = unit("pbrMetallicRoughness.baseColorFactor[3]", bc[3])?;
        let mut m = Material { name: name.clone(), base_color, emission, two_sided: mat.double_sided(), ..Material::default() };
        let mut transforms = TextureTransforms::default();
        if let Some(info) = pbr.base_color_texture() {
            let k = key("pbrMetallicRoughness.baseColorTexture");
            transforms.base_color = texture_transform(info_transform(&info).as_ref(), info.tex_coord(), &k, self.path)?;
            m.base_color_texture = Some(self.texture(info.texture(), TexKind::Srgb, &name, scene)?);
            if mat.alpha_mode() != ::gltf::material::AlphaMode::Opaque && !self.options.diffuse_materials {
                m.alpha_texture = self.texture_alpha(info.texture(), &name, scene)?;
            }
        }
        if let Some(info) = mat.emissive_texture() {
            let k = key("emissiveTexture");
            transforms.emission = texture_transform(info_transform(&info).as_ref(), info.tex_coord(), &k, self.path)?;
            m.emission_texture = Some(self.texture(info.texture(), TexKind::Srgb, &name, scene)?);
        }
        if !self.options.diffuse_materials {
            m.shading = Shading::GltfPbr;
            m.metallic = unit("pbrMetallicRoughness.metallicFactor", pbr.metallic_factor())?;
            m.roughness = unit("pbrMetallicRoughness.roughnessFactor", pbr.roughness_factor())?;
            if let Some(info) = pbr.metallic_roughness_texture() {
                let k = key("pbrMetallicRoughness.metallicRoughnessTexture");
                transforms.metallic_roughness = texture_transform(info_transform(&info).as_ref(), info.tex_coord(), &k, self.path)?;
                m.metallic_roughness_texture = Some(self.texture(info.texture(), TexKind::Linear, &name, scene)?);
            }
            if let Some(nt) = mat.normal_texture() {
                let k = key("normalTexture");
                transforms.normal = texture_transform(nt.extension_value(TT), nt.tex_coord(), &k, self.path)?;
                let sc = nt.scale();
                if !sc.is_finite() {
                    return Err(Error::invalid(key("normalTexture.scale"), sc, "must be finite"));
                }
                m.normal_scale = sc;
                m.normal_texture = Some(self.texture(nt.texture(), TexKind::Linear, &name, scene)?);
            }
            m.alpha = alpha;
            match mat.alpha_mode() {
                ::gltf::material::AlphaMode::Opaque => {}
                ::gltf::material::AlphaMode::Mask => {
                    m.alpha_mode = AlphaMode::Mask;
                    let c = mat.alpha_cutoff().unwrap_or(0.5);
                    if !(c.is_finite() && c >= 0.0) {
                        return Err(Error::invalid(key("alphaCutoff"), c, "must be finite and ≥ 0"));
                    }
                    m.alpha_cutoff = c;
                }
                ::gltf::material::AlphaMode::Blend => m.alpha_mode = AlphaMode::Blend,
            }
            // occlusionTexture is not used: ambient occlusion is what the path tracer computes.
        }
        m.transforms = transforms;
        let m = scene.add_material(m);
        self.materials.insert(idx, m);
        Ok(m)
    }

    /// The alpha channel of a texture's image (None when the image has none).
    fn texture_alpha(&mut self, tex: ::gltf::Texture, material: &str, scene: &mut Scene) -> Result<Option<u32>> {
        if let Some(&t) = self.alpha_textures.get(&tex.index()) {
            return Ok(t);
        }
        let (bytes, source, name, opts) = self.image_bytes(&tex, TexKind::Linear, material)?;
        let t = decode_alpha_texture(&bytes, &name, &source, opts)?.map(|t| scene.add_texture(t));
        self.alpha_textures.insert(tex.index(), t);
        Ok(t)
    }

    fn texture(&mut self, tex: ::gltf::Texture, kind: TexKind, material: &str, scene: &mut Scene) -> Result<u32> {
        if let Some(&t) = self.textures.get(&(tex.index(), kind)) {
            return Ok(t);
        }
        let (bytes, source, name, opts) = self.image_bytes(&tex, kind, material)?;
        let t = decode_texture(&bytes, &name, &source, opts)?;
        let i = scene.add_texture(t);
        self.textures.insert((tex.index(), kind), i);
        Ok(i)
    }

    /// The encoded bytes of a texture's image, where they came from, a name and the sampler state.
    fn image_bytes(&self, tex: &::gltf::Texture, kind: TexKind, material: &str) -> Result<(Vec<u8>, PathBuf, String, TextureOptions)> {
        let sampler = tex.sampler();
        let wrap = |w: ::gltf::texture::WrappingMode| match w {
            ::gltf::texture::WrappingMode::ClampToEdge => Wrap::ClampToEdge,
            ::gltf::texture::WrappingMode::MirroredRepeat => Wrap::MirroredRepeat,
            ::gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
        };
        let filter = match sampler.mag_filter() {
            Some(::gltf::texture::MagFilter::Nearest) => Filter::Nearest,
            _ => Filter::Bilinear,
        };
        let color_space = match kind {
            TexKind::Srgb => ColorSpace::Srgb,
            TexKind::Linear => ColorSpace::Linear,
        };
        let opts = TextureOptions { color_space, wrap_s: wrap(sampler.wrap_s()), wrap_t: wrap(sampler.wrap_t()), filter };
        let image = tex.source();
        let referenced_by = format!("material `{material}` in {}", self.path.display());
        let (bytes, source, name): (Vec<u8>, PathBuf, String) = match image.source() {
            ::gltf::image::Source::View { view, .. } => {
                let buf = self.buffers.get(view.buffer().index()).ok_or_else(|| Error::parse(self.path, format!("image {} refers to a missing buffer", image.index())))?;
                let bytes = buf
                    .get(view.offset()..view.offset() + view.length())
                    .ok_or_else(|| Error::parse(self.path, format!("image {}: buffer view {} lies outside its buffer", image.index(), view.index())))?;
                (bytes.to_vec(), self.path.to_path_buf(), image.name().map(str::to_string).unwrap_or_else(|| format!("image {}", image.index())))
            }
            ::gltf::image::Source::Uri { uri, .. } => {
                let what = format!("texture image {} (`{uri}`) of {referenced_by}", image.index());
                match read_uri(uri, &self.base, &what, self.path)? {
                    (bytes, Some(file)) => {
                        let n = file.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                        (bytes, file, n)
                    }
                    (bytes, None) => (bytes, self.path.to_path_buf(), image.name().map(str::to_string).unwrap_or_else(|| format!("image {}", image.index()))),
                }
            }
        };
        Ok((bytes, source, name, opts))
    }

    fn load_light(&mut self, light: &::gltf::khr_lights_punctual::Light, node: &::gltf::Node, m: &DMat4, scene: &mut Scene) -> Result<()> {
        use ::gltf::khr_lights_punctual::Kind;
        let label = light.name().map(|n| format!("light `{n}`")).unwrap_or_else(|| format!("light {}", light.index()));
        let c = light.color();
        let i = light.intensity();
        let rgb = [c[0] * i, c[1] * i, c[2] * i];
        if rgb.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(Error::invalid(format!("{label} (node {}) in {}", node_label(node), self.path.display()), format!("{rgb:?}"), "colour × intensity must be finite and ≥ 0"));
        }
        let s2 = (self.transform.mm_per_unit * self.transform.mm_per_unit) as f32;
        let position = m.transform_point3(DVec3::ZERO).as_vec3();
        let direction = m.transform_vector3(DVec3::NEG_Z).normalize_or_zero().as_vec3();
        if direction == Vec3::ZERO && !matches!(light.kind(), Kind::Point) {
            return Err(Error::parse(self.path, format!("{label}: node {} has a degenerate transform (no direction)", node_label(node))));
        }
        let l = match light.kind() {
            Kind::Point => Light::Point { position, intensity: rgb.map(|x| x * s2) },
            Kind::Directional => Light::Directional { direction, irradiance: rgb },
            Kind::Spot { inner_cone_angle, outer_cone_angle } => {
                let (inner, outer) = (inner_cone_angle, outer_cone_angle);
                if !(inner.is_finite() && outer.is_finite() && 0.0 <= inner && inner <= outer && outer <= std::f32::consts::FRAC_PI_2) {
                    return Err(Error::parse(self.path, format!("{label}: spot cone angles inner {inner} / outer {outer} rad must satisfy 0 ≤ inner ≤ outer ≤ π/2")));
                }
                Light::Spot { position, direction, intensity: rgb.map(|x| x * s2), inner_cone_rad: inner, outer_cone_rad: outer }
            }
        };
        scene.lights.push(l);
        self.info.lights += 1;
        Ok(())
    }
}

fn node_label(node: &::gltf::Node) -> String {
    match node.name() {
        Some(n) => format!("`{n}` ({})", node.index()),
        None => node.index().to_string(),
    }
}

/// Triangles (vertex index triples into the primitive) for a triangle mode (glTF §3.7.2.1).
fn triangulate(mode: ::gltf::mesh::Mode, idx: &[u32]) -> Vec<[u32; 3]> {
    use ::gltf::mesh::Mode;
    match mode {
        Mode::Triangles => idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        // p_i = {v_i, v_{i+(1+i%2)}, v_{i+(2−i%2)}}.
        Mode::TriangleStrip => (0..idx.len().saturating_sub(2))
            .map(|i| if i % 2 == 0 { [idx[i], idx[i + 1], idx[i + 2]] } else { [idx[i], idx[i + 2], idx[i + 1]] })
            .collect(),
        // p_i = {v_{i+1}, v_{i+2}, v_0}.
        Mode::TriangleFan => (0..idx.len().saturating_sub(2)).map(|i| [idx[i + 1], idx[i + 2], idx[0]]).collect(),
        _ => Vec::new(),
    }
}

/// The rotation and translation of an affine matrix (columns normalised; scale removed).
fn rigid_part(m: &DMat4) -> DMat4 {
    let z = m.z_axis.truncate().normalize();
    let y0 = m.y_axis.truncate();
    let x = y0.cross(z).normalize();
    let y = z.cross(x);
    DMat4::from_cols(x.extend(0.0), y.extend(0.0), z.extend(0.0), m.w_axis.truncate().extend(1.0))
}

fn load_buffers(doc: &::gltf::Document, path: &Path, base: &Path, mut blob: Option<Vec<u8>>) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for b in doc.buffers() {
        let data = match b.source() {
            ::gltf::buffer::Source::Bin => blob
                .take()
                .ok_or_else(|| Error::parse(path, format!("buffer {} refers to the GLB binary chunk, which is missing", b.index())))?,
            ::gltf::buffer::Source::Uri(uri) => read_uri(uri, base, &format!("buffer {} (`{uri}`) of {}", b.index(), path.display()), path)?.0,
        };
        if data.len() < b.length() {
            return Err(Error::parse(path, format!("buffer {} has {} bytes, the file says {}", b.index(), data.len(), b.length())));
        }
        out.push(data);
    }
    Ok(out)
}

/// Bytes of a glTF URI: a `data:` URI (base64) or a path relative to the glTF file. Returns the
/// file path for external files.
fn read_uri(uri: &str, base: &Path, what: &str, gltf_path: &Path) -> Result<(Vec<u8>, Option<PathBuf>)> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let Some((_, b64)) = rest.split_once(";base64,") else {
            return Err(Error::unsupported(gltf_path, format!("{what}: only base64 data URIs are supported")));
        };
        let bytes = base64_decode(b64).ok_or_else(|| Error::parse(gltf_path, format!("{what}: invalid base64 data")))?;
        return Ok((bytes, None));
    }
    let rel = if let Some(p) = uri.strip_prefix("file://").or_else(|| uri.strip_prefix("file:")) {
        percent_decode(p)
    } else if uri.contains("://") {
        return Err(Error::unsupported(gltf_path, format!("{what}: only relative file paths and data URIs can be loaded")));
    } else {
        percent_decode(uri)
    };
    let file = base.join(rel);
    let bytes = std::fs::read(&file)
        .map_err(|e| Error::io(&file, std::io::Error::new(e.kind(), format!("cannot read {what}: {e}"))))?;
    Ok((bytes, Some(file)))
}

/// URI percent-decoding (`%20` → space); malformed escapes are kept as written.
fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' && i + 2 < b.len() {
            let hex = |c: u8| (c as char).to_digit(16);
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Standard base64 (RFC 4648, with or without padding; whitespace ignored).
fn base64_decode(s: &str) -> Option<Vec<u8>> {
    let val = |c: u8| -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' | b'-' => 62,
            b'/' | b'_' => 63,
            _ => return None,
        })
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in s.bytes() {
        if c == b'=' {
            break;
        }
        if c.is_ascii_whitespace() {
            continue;
        }
        acc = (acc << 6) | val(c)?;
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_round_trip_known_vectors() {
        // RFC 4648 §10 test vectors.
        for (plain, enc) in [("", ""), ("f", "Zg=="), ("fo", "Zm8="), ("foo", "Zm9v"), ("foob", "Zm9vYg=="), ("fooba", "Zm9vYmE="), ("foobar", "Zm9vYmFy")] {
            assert_eq!(base64_decode(enc).unwrap(), plain.as_bytes());
        }
        assert!(base64_decode("Zm9v!").is_none());
    }

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("my%20tex.png"), "my tex.png");
        assert_eq!(percent_decode("a%2"), "a%2");
        assert_eq!(percent_decode("plain.png"), "plain.png");
    }

    #[test]
    fn strip_and_fan_follow_the_spec_winding() {
        use ::gltf::mesh::Mode;
        assert_eq!(triangulate(Mode::TriangleStrip, &[0, 1, 2, 3]), vec![[0, 1, 2], [1, 3, 2]]);
        assert_eq!(triangulate(Mode::TriangleFan, &[0, 1, 2, 3]), vec![[1, 2, 0], [2, 3, 0]]);
    }
}
