//! glTF 2.0 loader (`.gltf` with external or data-URI buffers/images, and binary `.glb`).
//!
//! What is read (glTF 2.0 specification, Khronos, and the ratified extensions named below):
//! - the default scene's node hierarchy (or the first scene, or every root node when the file has
//!   no scene), world matrices = product of the node matrices from the root (TRS or `matrix`);
//! - mesh primitives in mode TRIANGLES (indexed or not); TRIANGLE_STRIP and TRIANGLE_FAN are
//!   converted to triangles with the winding rules of the specification (§3.7.2.1); points and
//!   lines are an error naming the mesh. Attributes POSITION, NORMAL, TEXCOORD_0 and (where a
//!   material reads them) TEXCOORD_1 and TANGENT (any component type the `gltf` crate converts,
//!   normalised integers included). Primitives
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
//!   file) materials are diffuse base colour, opaque, as before. Textures use the set their
//!   `texCoord` names (0 or 1; 2 and above are an error) and their sampler's wrap modes and
//!   magnification filter (NEAREST → nearest, otherwise bilinear). A primitive whose material
//!   has a rendered normal map gets per-vertex tangents ([`Scene::tangents`]): the file's
//!   TANGENT, else MikkTSpace tangents generated from the normal texture's set
//!   ([`mikktspace_tangents`]; vertices on uv seams are split). A primitive without a material gets the
//!   glTF default material (metallic 1, roughness 1, base colour 1; as diffuse: grey 0.8),
//!   single-sided;
//! - `KHR_lights_punctual`: point and spot intensities are luminous intensity in candela
//!   (lm/sr), directional illuminance in lux (lm/m²), each times the light's linear `color`.
//!   They are converted to the renderer's radiometric units on load
//!   ([`super::photometry`]: `color × intensity / 683 lm/W`, colour not normalised; what
//!   Blender's exporter writes is stated there). Our convention (scene/mod.rs) is irradiance
//!   I cosθ / r² with r in mm, so point/spot intensities (W/sr) are then multiplied by
//!   `mm_per_unit²` (10⁶ for metres); directional irradiance (W/m²) has no length scale. `range`
//!   is ignored (the spec allows it to be ignored; inverse-square fall-off is physical). A
//!   spot's cone angles are kept (glTF: full intensity inside the inner cone, smooth fall-off to
//!   the outer cone);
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
use crate::limits;
use glam::{DMat3, DMat4, DVec3, Vec2, Vec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Extensions we implement; any other *required* extension is an error.
pub(crate) const SUPPORTED_REQUIRED_EXTENSIONS: &[&str] = &["KHR_lights_punctual", "KHR_materials_emissive_strength", "KHR_texture_transform"];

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

/// A textureInfo's texture coordinate set and `KHR_texture_transform` (None for set 0 with the
/// identity). `texCoord` 0 and 1 (on the textureInfo, or the extension's override) are loaded (the
/// spec: clients SHOULD support at least two sets); 2 and above are an error naming the key.
fn texture_transform(ext: Option<&serde_json::Value>, tex_coord: u32, key: &str, path: &Path) -> Result<Option<TexTransform>> {
    let mut tc = tex_coord as u64;
    let mut t = TexTransform::identity(0);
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
            tc = c.as_u64().ok_or_else(|| bad("texCoord"))?;
        }
    }
    if tc > 1 {
        return Err(Error::unsupported(path, format!("{key}: texCoord {tc} (only TEXCOORD_0 and TEXCOORD_1 are loaded)")));
    }
    t.tex_coord = tc as u32;
    Ok((!t.is_identity() || tc != 0).then_some(t))
}

/// Millimetres per glTF unit (glTF lengths are metres).
pub(crate) const GLTF_MM_PER_UNIT: f64 = 1000.0;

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
/// The file must be a regular file within the format's size limit ([`crate::limits`]).
pub fn load_gltf(path: &Path, transform: &LoadTransform, scene: &mut Scene) -> Result<GltfInfo> {
    load_gltf_with(path, transform, GltfOptions::default(), scene)
}

/// [`load_gltf`] with loader options.
pub fn load_gltf_with(path: &Path, transform: &LoadTransform, options: GltfOptions, scene: &mut Scene) -> Result<GltfInfo> {
    let is_glb = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    let max = if is_glb { limits::MAX_GLB_BYTES } else { limits::MAX_GLTF_JSON_BYTES };
    let bytes = limits::read_file_bounded(path, max, "the glTF file")?;
    if !bytes.starts_with(b"glTF") {
        return load_gltf_bytes_with(&bytes, path, transform, options, scene);
    }
    // GLB: the binary chunk becomes the buffer in place (the file's bytes, shifted down and
    // truncated) instead of the copy `Gltf::from_slice` makes: at 1e7 triangles the file is 24
    // bytes per triangle and the copy was part of the loader's peak (README "Speed", memory).
    let (json, bin) = {
        let glb = ::gltf::Glb::from_slice(&bytes).map_err(|e| Error::parse(path, format!("not a valid glTF file: {e}")))?;
        let range = |c: &[u8]| {
            let start = c.as_ptr() as usize - bytes.as_ptr() as usize;
            start..start + c.len()
        };
        (range(&glb.json), glb.bin.as_deref().map(range))
    };
    let raw = ::gltf::Gltf::from_slice_without_validation(&bytes[json])
        .map_err(|e| Error::parse(path, format!("not a valid glTF file: {e}")))?;
    let blob = bin.map(|r| {
        let mut b = bytes;
        b.truncate(r.end);
        b.drain(..r.start);
        b
    });
    load_gltf_document(raw.document, blob, path, transform, options, scene)
}

/// [`load_gltf`] for bytes already in memory (default options).
pub fn load_gltf_bytes(bytes: &[u8], path: &Path, transform: &LoadTransform, scene: &mut Scene) -> Result<GltfInfo> {
    load_gltf_bytes_with(bytes, path, transform, GltfOptions::default(), scene)
}

/// [`load_gltf_with`] for bytes already in memory; `path` names them in errors and its directory
/// resolves relative URIs. Validation order: the `gltf` crate's own (indices in range, enums),
/// then [`check_document`] (what the crate does not check and would panic on), then the node
/// graph ([`Loader::plan`]: a tree, and its instanced size within the memory limit).
pub(crate) fn load_gltf_bytes_with(bytes: &[u8], path: &Path, transform: &LoadTransform, options: GltfOptions, scene: &mut Scene) -> Result<GltfInfo> {
    let raw = ::gltf::Gltf::from_slice_without_validation(bytes)
        .map_err(|e| Error::parse(path, format!("not a valid glTF file: {e}")))?;
    load_gltf_document(raw.document, raw.blob, path, transform, options, scene)
}

/// [`load_gltf_bytes_with`] after the parse: the document and its GLB binary chunk.
fn load_gltf_document(raw_document: ::gltf::Document, blob: Option<Vec<u8>>, path: &Path, transform: &LoadTransform, options: GltfOptions, scene: &mut Scene) -> Result<GltfInfo> {
    for ext in raw_document.extensions_required() {
        if !SUPPORTED_REQUIRED_EXTENSIONS.contains(&ext) {
            return Err(Error::unsupported(
                path,
                format!("glTF extension `{ext}` is required by the file but not supported by tiltlens (supported: {})", SUPPORTED_REQUIRED_EXTENSIONS.join(", ")),
            ));
        }
    }
    precheck_json(raw_document.as_json(), path)?;
    let document = ::gltf::Document::from_json(raw_document.into_json())
        .map_err(|e| Error::parse(path, format!("invalid glTF: {e}")))?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let buffers = load_buffers(&document, path, &base, blob)?;
    check_document(&document, &buffers, path)?;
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

/// Checks the `gltf` crate's own validation needs first: it indexes `accessors[POSITION]`
/// without a bounds check (gltf-json 1.4 `mesh.rs`), so an attribute naming a missing accessor
/// panics inside validation.
fn precheck_json(j: &::gltf::json::Root, path: &Path) -> Result<()> {
    for (mi, mesh) in j.meshes.iter().enumerate() {
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            for (sem, a) in &prim.attributes {
                if a.value() >= j.accessors.len() {
                    let name = match sem {
                        ::gltf::json::validation::Checked::Valid(s) => s.to_string(),
                        _ => "an invalid semantic".into(),
                    };
                    return Err(Error::parse(path, format!("mesh {mi}, primitive {pi}: attribute {name} refers to accessor {}, which does not exist ({} accessors)", a.value(), j.accessors.len())));
                }
            }
        }
    }
    Ok(())
}

/// What glTF's required-attribute readers accept (the `gltf` crate reads POSITION/NORMAL as
/// f32 VEC3 without checking and hits `unreachable!` for other index/texcoord types).
#[derive(Clone, Copy, PartialEq)]
enum Usage {
    Position,
    Normal,
    TexCoord,
    TexCoord1,
    Tangent,
    Indices,
}

impl Usage {
    fn name(self) -> &'static str {
        match self {
            Usage::Position => "POSITION",
            Usage::Normal => "NORMAL",
            Usage::TexCoord => "TEXCOORD_0",
            Usage::TexCoord1 => "TEXCOORD_1",
            Usage::Tangent => "TANGENT",
            Usage::Indices => "indices",
        }
    }
    fn accepts(self, c: ::gltf::json::accessor::ComponentType, t: ::gltf::json::accessor::Type) -> bool {
        use ::gltf::json::accessor::{ComponentType as C, Type as T};
        match self {
            Usage::Position | Usage::Normal => c == C::F32 && t == T::Vec3,
            Usage::TexCoord | Usage::TexCoord1 => matches!(c, C::F32 | C::U8 | C::U16) && t == T::Vec2,
            Usage::Tangent => c == C::F32 && t == T::Vec4,
            Usage::Indices => matches!(c, C::U8 | C::U16 | C::U32) && t == T::Scalar,
        }
    }
    fn expected(self) -> &'static str {
        match self {
            Usage::Position | Usage::Normal => "FLOAT VEC3",
            Usage::TexCoord | Usage::TexCoord1 => "FLOAT, UNSIGNED_BYTE or UNSIGNED_SHORT VEC2",
            Usage::Tangent => "FLOAT VEC4",
            Usage::Indices => "UNSIGNED_BYTE, UNSIGNED_SHORT or UNSIGNED_INT SCALAR",
        }
    }
}

/// Byte range `[offset, offset + len)` of buffer view `v`, checked against its buffer.
fn view_range(j: &::gltf::json::Root, buffers: &[Vec<u8>], v: usize, path: &Path, what: &str) -> Result<(u64, u64, Option<u64>)> {
    let view = j.buffer_views.get(v).ok_or_else(|| Error::parse(path, format!("{what}: buffer view {v} does not exist ({} views)", j.buffer_views.len())))?;
    let b = view.buffer.value();
    let data_len = buffers.get(b).map(|d| d.len() as u64).ok_or_else(|| Error::parse(path, format!("{what}: buffer view {v} refers to buffer {b}, which does not exist")))?;
    let offset = view.byte_offset.map_or(0, |o| o.0);
    let len = view.byte_length.0;
    match offset.checked_add(len) {
        Some(end) if end <= data_len => {}
        _ => {
            return Err(Error::parse(path, format!("{what}: buffer view {v} (byteOffset {offset}, byteLength {len}) lies outside buffer {b} ({data_len} bytes)")));
        }
    }
    Ok((offset, len, view.byte_stride.map(|s| s.0 as u64)))
}

/// `count` elements of `elem` bytes at `offset` with `stride` must fit in a view of `len` bytes.
fn check_elements(offset: u64, count: u64, elem: u64, stride: u64, len: u64, path: &Path, what: &str) -> Result<()> {
    if stride < elem {
        return Err(Error::parse(path, format!("{what}: byteStride {stride} is smaller than one element ({elem} bytes)")));
    }
    let end = count.checked_sub(1).and_then(|c| c.checked_mul(stride)).and_then(|x| x.checked_add(elem)).and_then(|x| x.checked_add(offset));
    match end {
        Some(e) if e <= len => Ok(()),
        _ => Err(Error::parse(path, format!("{what}: {count} elements of {elem} bytes (stride {stride}) from byte {offset} do not fit its buffer view of {len} bytes"))),
    }
}

/// Check one accessor we are about to read (glTF 2.0 §3.6.2): type, count, ranges, strides,
/// sparse storage. The `gltf` crate's readers panic on each of these when wrong.
fn check_accessor(j: &::gltf::json::Root, buffers: &[Vec<u8>], index: usize, usage: Usage, path: &Path, what: &str) -> Result<()> {
    use ::gltf::json::validation::Checked;
    let what = format!("{what}, {} accessor {index}", usage.name());
    let acc = j.accessors.get(index).ok_or_else(|| Error::parse(path, format!("{what} does not exist ({} accessors)", j.accessors.len())))?;
    let (Checked::Valid(ct), Checked::Valid(ty)) = (&acc.component_type, &acc.type_) else {
        return Err(Error::parse(path, format!("{what}: invalid componentType or type")));
    };
    let (ct, ty) = (ct.0, *ty);
    if !usage.accepts(ct, ty) {
        return Err(Error::parse(path, format!("{what}: is {ct:?} {ty:?}, expected {}", usage.expected())));
    }
    let count = acc.count.0;
    if count == 0 {
        return Err(Error::parse(path, format!("{what}: count is 0 (glTF requires ≥ 1)")));
    }
    let elem = (ct.size() * ty.multiplicity()) as u64;
    match acc.buffer_view {
        Some(v) => {
            let (_, len, stride) = view_range(j, buffers, v.value(), path, &what)?;
            let offset = acc.byte_offset.map_or(0, |o| o.0);
            check_elements(offset, count, elem, stride.unwrap_or(elem), len, path, &what)?;
        }
        None if acc.sparse.is_none() => {
            return Err(Error::unsupported(path, format!("{what}: has no bufferView and no sparse storage (all-zero accessors are not supported)")));
        }
        None => {}
    }
    if let Some(sp) = &acc.sparse {
        let sc = sp.count.0;
        if sc == 0 || sc > count {
            return Err(Error::parse(path, format!("{what}: sparse count {sc} must lie in 1..={count}")));
        }
        let Checked::Valid(ic) = &sp.indices.component_type else {
            return Err(Error::parse(path, format!("{what}: invalid sparse index componentType")));
        };
        let isize = ic.0.size() as u64;
        if !matches!(ic.0, ::gltf::json::accessor::ComponentType::U8 | ::gltf::json::accessor::ComponentType::U16 | ::gltf::json::accessor::ComponentType::U32) {
            return Err(Error::parse(path, format!("{what}: sparse indices must be unsigned integers")));
        }
        let (_, len, stride) = view_range(j, buffers, sp.indices.buffer_view.value(), path, &format!("{what} sparse indices"))?;
        check_elements(sp.indices.byte_offset.0, sc, isize, stride.unwrap_or(isize), len, path, &format!("{what} sparse indices"))?;
        let (_, len, stride) = view_range(j, buffers, sp.values.buffer_view.value(), path, &format!("{what} sparse values"))?;
        check_elements(sp.values.byte_offset.0, sc, elem, stride.unwrap_or(elem), len, path, &format!("{what} sparse values"))?;
    }
    Ok(())
}

/// Everything the `gltf` crate's validation leaves unchecked that our reads depend on: each
/// primitive's POSITION / NORMAL / TEXCOORD_0 / TEXCOORD_1 / TANGENT / indices accessors
/// (existence, type, ranges, strides vs element size, equal attribute counts) and image buffer
/// views.
fn check_document(doc: &::gltf::Document, buffers: &[Vec<u8>], path: &Path) -> Result<()> {
    use ::gltf::json::mesh::Semantic;
    use ::gltf::json::validation::Checked;
    let j = doc.as_json();
    for (mi, mesh) in j.meshes.iter().enumerate() {
        for (pi, prim) in mesh.primitives.iter().enumerate() {
            let what = format!("mesh {mi}, primitive {pi}");
            let mut counts: Vec<(&str, u64)> = Vec::new();
            for (sem, usage) in [
                (Semantic::Positions, Usage::Position),
                (Semantic::Normals, Usage::Normal),
                (Semantic::TexCoords(0), Usage::TexCoord),
                (Semantic::TexCoords(1), Usage::TexCoord1),
                (Semantic::Tangents, Usage::Tangent),
            ] {
                if let Some(a) = prim.attributes.get(&Checked::Valid(sem)) {
                    check_accessor(j, buffers, a.value(), usage, path, &what)?;
                    counts.push((usage.name(), j.accessors[a.value()].count.0));
                }
            }
            if let Some(i) = prim.indices {
                check_accessor(j, buffers, i.value(), Usage::Indices, path, &what)?;
            }
            if let Some(&(_, n)) = counts.first() {
                if let Some((name, c)) = counts.iter().find(|(_, c)| *c != n) {
                    return Err(Error::parse(path, format!("{what}: {name} has {c} elements but POSITION has {n}")));
                }
            }
            if let Some(m) = prim.material {
                if m.value() >= j.materials.len() {
                    return Err(Error::parse(path, format!("{what}: material {} does not exist", m.value())));
                }
            }
        }
    }
    for (ii, img) in j.images.iter().enumerate() {
        // glTF §5.17: an image has a `uri`, or a `bufferView` with a `mimeType`; the `gltf`
        // crate unwraps these (image.rs `source()`).
        match (img.buffer_view, &img.uri, &img.mime_type) {
            (Some(v), None, Some(_)) => {
                view_range(j, buffers, v.value(), path, &format!("image {ii}"))?;
            }
            (None, Some(_), _) => {}
            (Some(_), None, None) => return Err(Error::parse(path, format!("image {ii}: has a bufferView but no mimeType"))),
            _ => return Err(Error::parse(path, format!("image {ii}: needs exactly one of `uri` and `bufferView`"))),
        }
    }
    Ok(())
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

/// Extra memory per vertex of a normal-mapped primitive beyond [`limits::BYTES_PER_VERTEX`]:
/// the stored tangent (16 B) and TEXCOORD_1 (8 B), and the file's copies read while loading
/// (16 + 8 B).
const NORMAL_MAP_BYTES_PER_VERTEX: u64 = 48;

/// Memory per triangle of generating MikkTSpace tangents: the `mikktspace` crate's working
/// arrays (0.3.0 `generated.rs`: per triangle one STriInfo ≈ 88 B, three STSpace 120 B, three
/// SGroup 72 B, three SEdge 36 B, index lists and hash table 36 B, temporary vertices 48 B ≈
/// 400 B), our per-corner tangents (48 B) and up to three split vertices (3 × 56 B); 640 B
/// covers the sum.
const MIKKTSPACE_BYTES_PER_TRIANGLE: u64 = 640;

/// Deepest node nesting we follow (guards against cyclic or absurd hierarchies).
const MAX_DEPTH: usize = 512;

impl<'a> Loader<'a> {
    /// Check the node graph before loading anything: glTF node hierarchies are trees (§3.5.2:
    /// no node has two parents, no cycles, scene roots have no parent), so each node is
    /// instanced at most once and the instanced size is bounded by the file. Then estimate the
    /// memory of the instanced triangles and refuse over the limit. Returns the root nodes.
    fn plan(&self, scene: &Scene) -> Result<Vec<usize>> {
        let j = self.document.as_json();
        let n = j.nodes.len();
        let mut parent: Vec<Option<usize>> = vec![None; n];
        for (i, node) in j.nodes.iter().enumerate() {
            for c in node.children.iter().flatten() {
                let c = c.value();
                if c >= n {
                    return Err(Error::parse(self.path, format!("node {i} has child {c}, which does not exist ({n} nodes)")));
                }
                if c == i {
                    return Err(Error::parse(self.path, format!("node {i} is its own child (the node graph must be a tree)")));
                }
                if let Some(p) = parent[c] {
                    return Err(Error::parse(self.path, format!("node {c} is a child of both node {p} and node {i} (glTF node hierarchies must be trees; a node reachable twice would be instanced twice)")));
                }
                parent[c] = Some(i);
            }
        }
        let scene_index = j.scene.map(|s| s.value()).or(if j.scenes.is_empty() { None } else { Some(0) });
        let roots: Vec<usize> = match scene_index {
            Some(si) => {
                let sc = j.scenes.get(si).ok_or_else(|| Error::parse(self.path, format!("scene {si} does not exist")))?;
                let mut seen = vec![false; n];
                let mut roots = Vec::with_capacity(sc.nodes.len());
                for r in &sc.nodes {
                    let r = r.value();
                    if r >= n {
                        return Err(Error::parse(self.path, format!("scene {si} lists node {r}, which does not exist ({n} nodes)")));
                    }
                    if let Some(p) = parent[r] {
                        return Err(Error::parse(self.path, format!("scene {si} lists node {r} as a root, but it is a child of node {p} (it would be instanced twice)")));
                    }
                    if std::mem::replace(&mut seen[r], true) {
                        return Err(Error::parse(self.path, format!("scene {si} lists node {r} twice")));
                    }
                    roots.push(r);
                }
                roots
            }
            None => (0..n).filter(|&i| parent[i].is_none()).collect(),
        };
        // Per-mesh triangle and vertex counts (accessors were checked by `check_document`), and
        // the extra bytes of normal-mapped primitives (tangents, TEXCOORD_1, MikkTSpace).
        let diffuse = self.options.diffuse_materials;
        let mesh_size = |m: usize| -> (u64, u64, u64) {
            use ::gltf::json::mesh::{Mode, Semantic};
            use ::gltf::json::validation::Checked;
            let mut t = 0u64;
            let mut v = 0u64;
            let mut extra = 0u64;
            for prim in j.meshes.get(m).map(|m| m.primitives.as_slice()).unwrap_or(&[]) {
                let nv = prim.attributes.get(&Checked::Valid(Semantic::Positions)).and_then(|a| j.accessors.get(a.value())).map_or(0, |a| a.count.0);
                let ni = prim.indices.and_then(|a| j.accessors.get(a.value())).map_or(nv, |a| a.count.0);
                let nt = match prim.mode {
                    Checked::Valid(Mode::Triangles) => ni / 3,
                    Checked::Valid(Mode::TriangleStrip | Mode::TriangleFan) => ni.saturating_sub(2),
                    _ => 0,
                };
                v += nv;
                t += nt;
                let normal_mapped = !diffuse && prim.material.and_then(|mi| j.materials.get(mi.value())).is_some_and(|mat| mat.normal_texture.is_some());
                if normal_mapped {
                    extra = extra.saturating_add(nv.saturating_mul(NORMAL_MAP_BYTES_PER_VERTEX));
                    if !prim.attributes.contains_key(&Checked::Valid(Semantic::Tangents)) {
                        extra = extra.saturating_add(nt.saturating_mul(MIKKTSPACE_BYTES_PER_TRIANGLE));
                    }
                }
            }
            (t, v, extra)
        };
        let (mut tris, mut verts, mut extra) = (0u64, 0u64, 0u64);
        let mut visited = vec![false; n];
        let mut stack = roots.clone();
        while let Some(i) = stack.pop() {
            if std::mem::replace(&mut visited[i], true) {
                return Err(Error::parse(self.path, format!("node {i} is reachable twice (the node graph must be a tree)")));
            }
            if let Some(m) = j.nodes[i].mesh {
                let (t, v, x) = mesh_size(m.value());
                tris = tris.saturating_add(t);
                verts = verts.saturating_add(v);
                extra = extra.saturating_add(x);
            }
            stack.extend(j.nodes[i].children.iter().flatten().map(|c| c.value()));
        }
        let bytes = tris
            .saturating_mul(limits::BYTES_PER_TRIANGLE)
            .saturating_add(verts.saturating_mul(limits::BYTES_PER_VERTEX))
            .saturating_add(extra)
            .saturating_add(limits::scene_bytes(scene));
        limits::check_memory(
            &format!("{} (mesh instances x triangles)", self.path.display()),
            format!("{tris} triangles and {verts} vertices after instancing"),
            bytes,
        )?;
        Ok(roots)
    }

    fn load(&mut self, scene: &mut Scene) -> Result<()> {
        let doc = self.document;
        let roots: Vec<::gltf::Node> = self.plan(scene)?.into_iter().filter_map(|i| doc.nodes().nth(i)).collect();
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
            // The index list is not needed past here (12 bytes per triangle at the loader's peak).
            drop(indices);
            if tris.is_empty() {
                continue;
            }
            // Read before `material` borrows the loader; kept only where the material needs them.
            let uvs1_file: Option<Vec<[f32; 2]>> = reader.read_tex_coords(1).map(|t| t.into_f32().collect());
            let tangents_file: Option<Vec<[f32; 4]>> = reader.read_tangents().map(|t| t.collect());
            let material = self.material(prim.material(), scene)?;
            let pl = format!("{label}, primitive {}", prim.index());
            let needs = VertexNeeds::of(&scene.materials[material as usize]);
            // TEXCOORD_1 only where the material reads it.
            let uvs1: Option<Vec<[f32; 2]>> = if needs.uv1 {
                match uvs1_file {
                    Some(t) => Some(t),
                    None => {
                        return Err(Error::parse(self.path, format!("{pl}: material `{}` reads texCoord 1 but the primitive has no TEXCOORD_1", scene.materials[material as usize].name)));
                    }
                }
            } else {
                None
            };
            // Normal-map tangents only where a normal-mapped material uses them: the file's
            // TANGENT, else MikkTSpace (glTF 2.0 §3.7.2.1: "client implementations SHOULD
            // calculate tangents using default MikkTSpace algorithms with the specified vertex
            // positions, normals, and texture coordinates associated with the normal texture").
            let mut tangents: Option<Vec<[f32; 4]>> = None;
            let mut corner_tangents: Option<Vec<[f32; 4]>> = None;
            if let Some(set) = needs.tangents_from_set {
                if let Some(t) = tangents_file {
                    tangents = Some(t);
                } else {
                    let tuv = if set == 1 { uvs1.as_ref() } else { uvs.as_ref() };
                    if let Some(tuv) = tuv.filter(|t| t.len() == n) {
                        corner_tangents = mikktspace_tangents(&positions, normals.as_deref(), tuv, &tris);
                    }
                }
            }
            for (what, len) in [("TEXCOORD_1", uvs1.as_ref().map(|v| v.len())), ("TANGENT", tangents.as_ref().map(|v| v.len()))] {
                if let Some(len) = len {
                    if len != n {
                        return Err(Error::parse(self.path, format!("{pl}: {what} has {len} elements but POSITION has {n}")));
                    }
                }
            }
            // Vertices to append: (file vertex, tangent). Generated tangents are per triangle
            // corner; a file vertex whose corners got different tangents (a uv seam or mirrored
            // uvs) is split into one vertex per distinct tangent, as MikkTSpace requires.
            // Without split vertices the list is implicit (every file vertex in order): a
            // materialised list was 32 bytes per vertex at the loader's peak.
            let (verts, tris): (Option<Vec<VertexRef>>, Vec<[u32; 3]>) = match &corner_tangents {
                None => (None, tris),
                Some(ct) => {
                    let mut map: HashMap<(usize, [u32; 4]), u32> = HashMap::new();
                    let mut verts = Vec::new();
                    let tris = tris
                        .iter()
                        .enumerate()
                        .map(|(f, t)| {
                            let mut out = [0u32; 3];
                            for c in 0..3 {
                                let k = t[c] as usize;
                                let tg = ct[3 * f + c];
                                out[c] = *map.entry((k, tg.map(f32::to_bits))).or_insert_with(|| {
                                    verts.push((k, Some(tg)));
                                    (verts.len() - 1) as u32
                                });
                            }
                            out
                        })
                        .collect();
                    (Some(verts), tris)
                }
            };
            let tangent_m = DMat3::from_mat4(*m);
            let handedness = if flips { -1.0 } else { 1.0 };

            let first = scene.positions.len() as u32;
            let vert_count = verts.as_ref().map_or(n, Vec::len);
            // Exact reservations: growth by doubling left up to half of each array unused.
            scene.reserve_vertices(vert_count, normals.is_some(), uvs.is_some());
            scene.triangles.reserve_exact(tris.len());
            let vertex = |j: usize| -> VertexRef {
                match &verts {
                    Some(v) => v[j],
                    None => (j, tangents.as_ref().map(|t| t[j])),
                }
            };
            for (k, tg) in (0..vert_count).map(vertex) {
                let p = positions[k];
                let wp = m.transform_point3(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
                if !wp.is_finite() {
                    return Err(Error::parse(self.path, format!("{pl}: vertex {k} is not finite")));
                }
                if wp.abs().max_element() > crate::accel::MAX_COORD_MM {
                    return Err(Error::parse(self.path, format!("{pl}: vertex {k} at {wp:?} mm lies beyond ±{:e} mm (the BVH's representable extent)", crate::accel::MAX_COORD_MM)));
                }
                let nrm = normals.as_ref().map(|ns| {
                    let v = normal_m * DVec3::new(ns[k][0] as f64, ns[k][1] as f64, ns[k][2] as f64);
                    let v = v.normalize_or_zero();
                    if v.is_finite() { v.as_vec3() } else { Vec3::ZERO }
                });
                let uv = uvs.as_ref().map(|t| Vec2::new(t[k][0], t[k][1]));
                let i = scene.push_vertex(wp.as_vec3(), nrm, uv);
                if let Some(t1) = &uvs1 {
                    scene.set_uv1(i, Vec2::new(t1[k][0], t1[k][1]));
                }
                if let Some(t) = tg {
                    // A tangent is a surface direction: it maps with the model matrix. Under a
                    // mirroring transform normal × tangent turns over, so w changes sign.
                    let v = (tangent_m * DVec3::new(t[0] as f64, t[1] as f64, t[2] as f64)).normalize_or_zero();
                    let w = if t[3] < 0.0 { -handedness } else { handedness };
                    let tw = if v.is_finite() && v != DVec3::ZERO { [v.x as f32, v.y as f32, v.z as f32, w as f32] } else { [0.0; 4] };
                    scene.set_tangent(i, tw);
                }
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
                match read_uri(uri, &self.base, &what, self.path, limits::MAX_ENCODED_IMAGE_BYTES)? {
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
        let c = light.color().map(f64::from);
        let i = light.intensity() as f64;
        // Photometric (cd or lux) → radiometric (W/sr or W/m²), see scene::photometry.
        let rgb64 = super::photometry::photometric_rgb_to_radiometric(c, i);
        if rgb64.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(Error::invalid(
                format!("{label} (node {}) in {}", node_label(node), self.path.display()),
                format!("color {c:?} × intensity {i}"),
                "colour × intensity must be finite and ≥ 0",
            ));
        }
        let rgb = rgb64.map(|x| x as f32);
        let s2 = (self.transform.mm_per_unit * self.transform.mm_per_unit) as f32;
        // The f32 scene values (point/spot after the length scale) must not overflow.
        let scaled = if matches!(light.kind(), Kind::Directional) { rgb } else { rgb.map(|x| x * s2) };
        if scaled.iter().any(|x| !x.is_finite()) {
            return Err(Error::invalid(
                format!("{label} (node {}) in {}", node_label(node), self.path.display()),
                format!("color {c:?} × intensity {i}"),
                "too large: the converted intensity overflows single precision",
            ));
        }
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

/// A vertex to append: the file vertex it copies and its tangent (if the primitive has tangents).
type VertexRef = (usize, Option<[f32; 4]>);

/// Which optional per-vertex data a material's primitives need loaded.
struct VertexNeeds {
    /// Some texture reads TEXCOORD_1.
    uv1: bool,
    /// A normal map is rendered (glTF shading with a normalTexture): tangents from the file or
    /// generated from this texture coordinate set.
    tangents_from_set: Option<u32>,
}

impl VertexNeeds {
    fn of(m: &Material) -> VertexNeeds {
        let t = &m.transforms;
        let uv1 = [t.base_color, t.emission, t.metallic_roughness, t.normal].iter().any(|x| x.is_some_and(|x| x.tex_coord == 1));
        let tangents_from_set = (m.shading == Shading::GltfPbr && m.normal_texture.is_some()).then(|| t.normal.map_or(0, |x| x.tex_coord));
        VertexNeeds { uv1, tangents_from_set }
    }
}

/// MikkTSpace tangents (Mikkelsen 2008, "Simulation of Wrinkled Surfaces Revisited"; the
/// `mikktspace` crate, a Rust translation of the reference C implementation that Blender and
/// glTF-Transform use) of a primitive in its file coordinates, one per triangle corner
/// (`3 · triangle + corner`), xyz + w with glTF's convention bitangent = w · normal × tangent
/// pointing along −∂p/∂v (image "up", the normal map's green). MikkTSpace's bitangent follows
/// +∂t/∂p of the coordinates it is given, so it is given (u, 1 − v): the uv convention of the
/// tools that define MikkTSpace for glTF (Blender's v is up). Primitives without normals use
/// the face normal. None when MikkTSpace fails (no usable triangles) or an input is not finite.
fn mikktspace_tangents(positions: &[[f32; 3]], normals: Option<&[[f32; 3]]>, uvs: &[[f32; 2]], tris: &[[u32; 3]]) -> Option<Vec<[f32; 4]>> {
    struct Geo<'a> {
        p: &'a [[f32; 3]],
        n: Option<&'a [[f32; 3]]>,
        uv: &'a [[f32; 2]],
        tris: &'a [[u32; 3]],
        out: Vec<[f32; 4]>,
    }
    impl mikktspace::Geometry for Geo<'_> {
        fn num_faces(&self) -> usize {
            self.tris.len()
        }
        fn num_vertices_of_face(&self, _face: usize) -> usize {
            3
        }
        fn position(&self, face: usize, vert: usize) -> [f32; 3] {
            self.p[self.tris[face][vert] as usize]
        }
        fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
            match self.n {
                Some(n) => n[self.tris[face][vert] as usize],
                None => {
                    let q = |c: usize| Vec3::from_array(self.p[self.tris[face][c] as usize]);
                    (q(1) - q(0)).cross(q(2) - q(0)).normalize_or_zero().to_array()
                }
            }
        }
        fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
            let t = self.uv[self.tris[face][vert] as usize];
            [t[0], 1.0 - t[1]]
        }
        fn set_tangent_encoded(&mut self, tangent: [f32; 4], face: usize, vert: usize) {
            self.out[3 * face + vert] = tangent;
        }
    }
    // Non-finite input is refused before it reaches the (unsafe, translated) C code; the
    // loader reports non-finite positions itself.
    let finite = positions.iter().flatten().chain(normals.into_iter().flatten().flatten()).chain(uvs.iter().flatten()).all(|x| x.is_finite());
    if !finite {
        return None;
    }
    let mut g = Geo { p: positions, n: normals, uv: uvs, tris, out: vec![[0.0; 4]; 3 * tris.len()] };
    mikktspace::generate_tangents(&mut g).then_some(g.out)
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
            ::gltf::buffer::Source::Uri(uri) => read_uri(uri, base, &format!("buffer {} (`{uri}`) of {}", b.index(), path.display()), path, limits::MAX_GLB_BYTES)?.0,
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
fn read_uri(uri: &str, base: &Path, what: &str, gltf_path: &Path, max_bytes: u64) -> Result<(Vec<u8>, Option<PathBuf>)> {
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
    let bytes = limits::read_file_bounded(&file, max_bytes, what)?;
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
