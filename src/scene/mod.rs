//! The scene as the renderer sees it after loading: plain data, elements referenced by index.
//!
//! Everything is in world space, millimetres, f32 (the BVH and shading precision); the camera
//! carries its own f64 `world_from_camera` transform. Loaders (`gltf`, `obj`) and the scene
//! description (`description`) fill this struct; `accel`, `integrator` and the Mitsuba exporter
//! read it.

use glam::{Vec2, Vec3};

/// A triangle: three vertex indices into the scene's vertex arrays and a material index (what
/// loaders add to [`Scene::triangles`] and what [`Triangles::triangle`] answers).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangle {
    pub v: [u32; 3],
    pub material: u32,
}

/// A stored triangle: its three vertex indices (its material is in [`Triangles`]' runs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TriangleVerts {
    pub v: [u32; 3],
}

/// The scene's triangles: the vertex indices of each (12 bytes) and their materials as runs
/// of consecutive triangles. Why runs: loaders add triangles mesh by mesh, so a scene has about
/// as many runs as meshes, and a material index per triangle was a quarter of the triangle
/// array (4 of 16 bytes per triangle at the peak of a large load, README "Speed", memory per
/// triangle). Reads as a slice of [`TriangleVerts`] (`len`, `iter`, indexing: what the BVH
/// build and the shading need); a triangle's material is [`Triangles::material`] (a binary
/// search over the runs, none for one run). Small scenes (up to [`DENSE_MATERIALS_MAX`]
/// triangles) also keep each triangle's material in an array, so the lookup at every hit is
/// one load instead of the search (the card scene: a few triangles, several runs, hit by
/// nearly every ray; the search cost it 1.9 % CPU time, README "Speed").
#[derive(Clone, Debug, Default)]
pub struct Triangles {
    verts: Vec<TriangleVerts>,
    /// First triangle of each run (strictly increasing; the first run starts at 0).
    starts: Vec<u32>,
    /// Material of each run.
    materials: Vec<u32>,
    /// Each triangle's material (`u32::MAX`: unassigned), valid exactly when it is as long as
    /// `verts`: kept up to date while the scene has at most [`DENSE_MATERIALS_MAX`] triangles,
    /// dropped (emptied) for good when it grows beyond.
    dense: Vec<u32>,
}

/// Scenes of at most this many triangles keep a per-triangle material array beside the runs
/// (≤ 256 KiB; the memory per triangle of large scenes is unchanged).
pub const DENSE_MATERIALS_MAX: usize = 1 << 16;

/// The triangles and their materials; the per-triangle array is a cache of the runs.
impl PartialEq for Triangles {
    fn eq(&self, other: &Self) -> bool {
        self.verts == other.verts && self.starts == other.starts && self.materials == other.materials
    }
}

impl Triangles {
    /// Append a triangle.
    #[inline]
    pub fn push(&mut self, t: Triangle) {
        let i = self.verts.len() as u32;
        self.verts.push(TriangleVerts { v: t.v });
        self.dense_push(t.material);
        if self.materials.last() != Some(&t.material) || self.starts.is_empty() {
            self.start_run(i, t.material);
        }
    }

    /// Extend the per-triangle array by the triangle just pushed (if it is still kept).
    #[inline]
    fn dense_push(&mut self, material: u32) {
        if self.dense.len() + 1 == self.verts.len() {
            if self.verts.len() <= DENSE_MATERIALS_MAX {
                self.dense.push(material);
            } else {
                self.dense = Vec::new();
            }
        }
    }

    /// Append a triangle whose material [`Triangles::assign`] gives later (a loader that knows
    /// the materials only at the end of the file).
    #[inline]
    pub(crate) fn push_unassigned(&mut self, v: [u32; 3]) {
        self.verts.push(TriangleVerts { v });
        self.dense_push(u32::MAX);
    }

    /// Give the triangles `first..` (all added since the last run started, or unassigned) the
    /// material `material`.
    pub(crate) fn assign(&mut self, first: usize, material: u32) {
        if first < self.verts.len() {
            self.start_run(first as u32, material);
            if self.dense.len() == self.verts.len() {
                self.dense[first..].fill(material);
            }
        }
    }

    /// A run of `material` from triangle `i` on (≥ the last run's start): replaces a run that
    /// would be empty, merges with an equal predecessor.
    fn start_run(&mut self, i: u32, material: u32) {
        while self.starts.last().is_some_and(|&s| s >= i) {
            self.starts.pop();
            self.materials.pop();
        }
        if self.materials.last() == Some(&material) {
            return;
        }
        self.starts.push(i);
        self.materials.push(material);
    }

    /// The material of triangle `i`, or None when there is no such triangle (or it has none).
    #[inline(always)]
    pub fn material(&self, i: usize) -> Option<u32> {
        if i >= self.verts.len() {
            return None;
        }
        // The per-triangle array where the scene keeps one (unassigned: the runs say None).
        if let Some(&m) = self.dense.get(i) {
            if m != u32::MAX && self.dense.len() == self.verts.len() {
                return Some(m);
            }
        }
        // The run is the last one starting at or before i (k = 0: none, and `get` says so).
        let k = match self.starts.as_slice() {
            [s] => (*s as usize <= i) as usize,
            starts => starts.partition_point(|&s| s as usize <= i),
        };
        self.materials.get(k.wrapping_sub(1)).copied()
    }

    /// Triangle `i` with its material (None when there is no such triangle or it has none).
    pub fn triangle(&self, i: usize) -> Option<Triangle> {
        Some(Triangle { v: self.verts.get(i)?.v, material: self.material(i)? })
    }

    /// Every triangle with its material, in order (a walk along the runs; a triangle without one
    /// reads material `u32::MAX`).
    pub fn iter_with_materials(&self) -> impl Iterator<Item = Triangle> + '_ {
        let mut k = 0usize;
        self.verts.iter().enumerate().map(move |(i, t)| {
            while k < self.starts.len() && self.starts[k] as usize <= i {
                k += 1;
            }
            Triangle { v: t.v, material: if k == 0 { u32::MAX } else { self.materials[k - 1] } }
        })
    }

    /// The runs: (first triangle, material), in order.
    pub fn runs(&self) -> impl Iterator<Item = (usize, u32)> + '_ {
        self.starts.iter().zip(&self.materials).map(|(&s, &m)| (s as usize, m))
    }

    /// Keep the first `n` triangles (and the runs that start among them).
    pub fn truncate(&mut self, n: usize) {
        if self.dense.len() == self.verts.len() {
            self.dense.truncate(n);
        }
        self.verts.truncate(n);
        while self.starts.last().is_some_and(|&s| s as usize >= n) {
            self.starts.pop();
            self.materials.pop();
        }
    }

    /// Room for `n` more triangles, exactly (a loader that counted them first).
    pub fn reserve_exact(&mut self, n: usize) {
        self.verts.reserve_exact(n);
    }

    /// Release unused room.
    pub fn shrink_to_fit(&mut self) {
        self.verts.shrink_to_fit();
        self.dense.shrink_to_fit();
    }
}

impl std::ops::Deref for Triangles {
    type Target = [TriangleVerts];
    #[inline]
    fn deref(&self) -> &[TriangleVerts] {
        &self.verts
    }
}

impl<'a> IntoIterator for &'a Triangles {
    type Item = &'a TriangleVerts;
    type IntoIter = std::slice::Iter<'a, TriangleVerts>;
    fn into_iter(self) -> Self::IntoIter {
        self.verts.iter()
    }
}

impl Extend<Triangle> for Triangles {
    fn extend<I: IntoIterator<Item = Triangle>>(&mut self, iter: I) {
        for t in iter {
            self.push(t);
        }
    }
}

impl FromIterator<Triangle> for Triangles {
    fn from_iter<I: IntoIterator<Item = Triangle>>(iter: I) -> Self {
        let mut t = Triangles::default();
        t.extend(iter);
        t
    }
}

/// How texture coordinates outside [0, 1] are handled (glTF sampler wrap modes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Wrap {
    #[default]
    Repeat,
    MirroredRepeat,
    ClampToEdge,
}

/// Texture lookup filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Filter {
    Nearest,
    #[default]
    Bilinear,
}

/// An RGB texture, linear values (sRGB colour textures are decoded on load), row 0 at the top
/// of the image (v = 0 is the top row, as in glTF).
#[derive(Clone, Debug, PartialEq)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub texels: Vec<[f32; 3]>,
    pub wrap_s: Wrap,
    pub wrap_t: Wrap,
    pub filter: Filter,
}

/// Which reflection model a material uses. Only what a scene needs is modelled: scene-file quads
/// and OBJ materials are `Diffuse`; glTF materials are `GltfPbr` (the glTF 2.0 metallic-roughness
/// BRDF of [`crate::material`]) unless loaded with `materials = "diffuse"`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Shading {
    /// Lambertian, f = base colour / π (the renderer's original and fastest path).
    #[default]
    Diffuse,
    /// glTF 2.0 Appendix B BRDF: metallic, roughness and their texture, normal map.
    GltfPbr,
}

/// glTF `alphaMode`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum AlphaMode {
    #[default]
    Opaque,
    /// Opaque where alpha ≥ `alpha_cutoff`, absent (rays pass) elsewhere.
    Mask,
    /// Stochastic transparency: a ray passes with probability 1 − alpha, decided by a hash of the
    /// ray and the hit (deterministic per sample, the same for camera and shadow rays).
    Blend,
}

/// How one texture reference maps the surface's texture coordinates: which set (glTF
/// `texCoord`: 0 = TEXCOORD_0, 1 = TEXCOORD_1) and the `KHR_texture_transform` uv' = offset +
/// R(rotation) · (scale ⊙ uv), R = [[cos, −sin], [sin, cos]] (the extension's GLSL matrix
/// translation · rotation · scale). A reference to set 0 with the identity transform is stored
/// as `None` (no work per lookup).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexTransform {
    pub offset: [f32; 2],
    pub rotation_rad: f32,
    pub scale: [f32; 2],
    /// The texture coordinate set (0 or 1).
    pub tex_coord: u32,
}

impl TexTransform {
    /// The identity transform on set `tex_coord`.
    pub fn identity(tex_coord: u32) -> Self {
        TexTransform { offset: [0.0, 0.0], rotation_rad: 0.0, scale: [1.0, 1.0], tex_coord }
    }

    /// Whether the uv transform is the identity (the set may still be 1).
    pub fn is_identity(&self) -> bool {
        self.offset == [0.0, 0.0] && self.rotation_rad == 0.0 && self.scale == [1.0, 1.0]
    }

    /// The transformed coordinates of this reference's set.
    #[inline]
    pub fn map(&self, uv: TexCoords) -> Vec2 {
        let uv = if self.tex_coord == 1 { uv.uv1 } else { uv.uv0 };
        if self.is_identity() {
            uv
        } else {
            self.apply(uv)
        }
    }

    /// The uv transform alone (on coordinates of this reference's set).
    pub fn apply(&self, uv: Vec2) -> Vec2 {
        let s = Vec2::new(uv.x * self.scale[0], uv.y * self.scale[1]);
        let (sn, cs) = self.rotation_rad.sin_cos();
        Vec2::new(self.offset[0] + cs * s.x - sn * s.y, self.offset[1] + sn * s.x + cs * s.y)
    }
}

/// The interpolated texture coordinates at a surface point: TEXCOORD_0 and TEXCOORD_1 (zero
/// when the scene has no second set).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TexCoords {
    pub uv0: Vec2,
    pub uv1: Vec2,
}

/// The coordinates a texture reference looks up: set 0 untransformed when `t` is None (no work
/// for plain textures), else its set through its transform.
#[inline]
pub(crate) fn transformed_uv(t: &Option<TexTransform>, uv: TexCoords) -> Vec2 {
    match t {
        Some(t) => t.map(uv),
        None => uv.uv0,
    }
}

/// The texture transforms of a material, one per texture slot (None = identity).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TextureTransforms {
    pub base_color: Option<TexTransform>,
    pub emission: Option<TexTransform>,
    pub metallic_roughness: Option<TexTransform>,
    pub normal: Option<TexTransform>,
}

/// A surface material: diffuse, or the glTF metallic-roughness model (`shading`); optionally
/// emissive. The glTF-only fields are ignored by `Shading::Diffuse` (except alpha and the
/// texture transforms, which apply to both).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    /// Diffuse reflectance / glTF base colour (linear RGB), multiplied by the texture when there is one.
    pub base_color: [f32; 3],
    pub base_color_texture: Option<u32>,
    /// Emitted radiance (linear RGB), multiplied by the texture when there is one.
    pub emission: [f32; 3],
    pub emission_texture: Option<u32>,
    /// Both faces reflect/emit (glTF doubleSided); otherwise only the front (counter-clockwise) face.
    pub two_sided: bool,
    pub shading: Shading,
    /// glTF metallicFactor / roughnessFactor (multiplied by the texture's B / G channels).
    pub metallic: f32,
    pub roughness: f32,
    /// `metallicRoughnessTexture` (linear; B = metallic, G = roughness).
    pub metallic_roughness_texture: Option<u32>,
    /// `normalTexture` (linear, tangent space: red = tangent ∂p/∂u, green = bitangent −∂p/∂v,
    /// i.e. "up" in the image as glTF defines it, blue = normal) and its `scale`.
    pub normal_texture: Option<u32>,
    pub normal_scale: f32,
    pub alpha_mode: AlphaMode,
    /// baseColorFactor alpha (× the base-colour texture's alpha, `alpha_texture`).
    pub alpha: f32,
    pub alpha_cutoff: f32,
    /// The alpha channel of the base-colour image (texels = [a, a, a]); looked up with the
    /// base-colour transform. None = alpha 1.
    pub alpha_texture: Option<u32>,
    pub transforms: TextureTransforms,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: "default".into(),
            base_color: [0.8, 0.8, 0.8],
            base_color_texture: None,
            emission: [0.0; 3],
            emission_texture: None,
            two_sided: true,
            shading: Shading::Diffuse,
            metallic: 0.0,
            roughness: 1.0,
            metallic_roughness_texture: None,
            normal_texture: None,
            normal_scale: 1.0,
            alpha_mode: AlphaMode::Opaque,
            alpha: 1.0,
            alpha_cutoff: 0.5,
            alpha_texture: None,
            transforms: TextureTransforms::default(),
        }
    }
}

impl Material {
    pub fn is_emissive(&self) -> bool {
        self.emission.iter().any(|&e| e > 0.0)
    }
    /// Whether rays may pass through parts of the surface (alpha MASK or BLEND).
    pub fn has_alpha(&self) -> bool {
        self.alpha_mode != AlphaMode::Opaque
    }
    /// Every texture index the material refers to.
    pub fn texture_indices(&self) -> impl Iterator<Item = u32> {
        [self.base_color_texture, self.emission_texture, self.metallic_roughness_texture, self.normal_texture, self.alpha_texture].into_iter().flatten()
    }
}

/// A punctual or distant light. Intensities in the scene's radiometric units with lengths in mm:
/// a point light of intensity I gives irradiance I cosθ / r² at distance r (mm), in W/m² (so I is
/// 10⁶ × the radiant intensity in W/sr); directional irradiance is W/m². Photometric inputs
/// (glTF candela/lux, TOML `intensity_cd`/`illuminance_lux`) are converted on load
/// (`photometry`, 683 lm/W).
#[derive(Clone, Debug, PartialEq)]
pub enum Light {
    Point { position: Vec3, intensity: [f32; 3] },
    /// glTF spot: full intensity inside `inner_cone_rad`, smooth fall-off to zero at `outer_cone_rad`.
    Spot { position: Vec3, direction: Vec3, intensity: [f32; 3], inner_cone_rad: f32, outer_cone_rad: f32 },
    /// Light travelling along `direction` (unit), irradiance on a surface facing it.
    Directional { direction: Vec3, irradiance: [f32; 3] },
}

/// The loaded scene.
#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub positions: Vec<Vec3>,
    /// Per-vertex shading normals (same length as `positions`) or empty for flat shading.
    pub normals: Vec<Vec3>,
    /// Per-vertex texture coordinates (same length as `positions`) or empty.
    pub uvs: Vec<Vec2>,
    /// Per-vertex second texture coordinate set (glTF TEXCOORD_1), same length as `positions`,
    /// or empty: loaded only for primitives whose material refers to `texCoord` 1.
    pub uvs1: Vec<Vec2>,
    /// Per-vertex normal-map tangents (xyz = tangent ∂p/∂u in world space, w = ±1: bitangent =
    /// w · normal × tangent, glTF's TANGENT convention), same length as `positions`, or empty.
    /// Stored only for primitives with a normal-mapped material (the file's TANGENT, or
    /// MikkTSpace tangents generated on load); a zero tangent means "none: use the triangle's
    /// uv derivatives" ([`Scene::normal_map_tangents`]).
    pub tangents: Vec<[f32; 4]>,
    /// The triangles' vertex indices, and their materials as runs ([`Triangles`]).
    pub triangles: Triangles,
    pub materials: Vec<Material>,
    pub textures: Vec<Texture>,
    pub lights: Vec<Light>,
    /// Constant environment radiance (linear RGB) seen by rays that leave the scene (unused when
    /// `environment_map` is set).
    pub environment: [f32; 3],
    /// An HDR environment map (equirectangular, importance-sampled), replacing `environment`.
    pub environment_map: Option<std::sync::Arc<crate::envmap::EnvMap>>,
}

pub mod description;
pub mod gltf;
pub mod obj;
pub mod photometry;
pub mod texture;

/// How a model file's coordinates become world millimetres: `world = placement_mm · (mm_per_unit · p)`.
/// Used by the glTF and OBJ loaders. Light intensities in the file are multiplied by
/// `mm_per_unit²` (point/spot: irradiance I cosθ / r² with r in file units becomes r in mm), so a
/// model and its lights scaled together light their surfaces exactly as before.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadTransform {
    /// Millimetres per file unit (glTF metres: 1000).
    pub mm_per_unit: f64,
    /// Placement after the unit scale (an affine transform in mm; normally rigid).
    pub placement_mm: glam::DMat4,
}

impl LoadTransform {
    pub fn new(mm_per_unit: f64) -> Self {
        LoadTransform { mm_per_unit, placement_mm: glam::DMat4::IDENTITY }
    }
    /// The full file → world matrix.
    pub fn world_from_file(&self) -> glam::DMat4 {
        self.placement_mm * glam::DMat4::from_scale(glam::DVec3::splat(self.mm_per_unit))
    }
}

impl Scene {
    /// Whether rays leaving the scene pick up any light.
    pub fn has_environment(&self) -> bool {
        self.environment_map.is_some() || self.environment != [0.0; 3]
    }

    /// Radiance arriving along the escaping direction `d` (the map, or the constant).
    #[inline]
    pub fn environment_radiance(&self, d: glam::Vec3) -> [f32; 3] {
        match &self.environment_map {
            Some(m) => m.eval(d),
            None => self.environment,
        }
    }

    /// Axis-aligned bounds (min, max) of the vertices referenced by triangles, or `None` for an
    /// empty scene.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self.triangles.iter().flat_map(|t| t.v).filter_map(|i| self.positions.get(i as usize));
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))))
    }

    /// The interpolated shading normal of triangle `tri` at barycentrics (b1, b2) (weights of
    /// vertices 1 and 2), or `None` when the scene or that triangle has no shading normals.
    /// Loaders give vertices of primitives without normals a zero normal, meaning "flat: use the
    /// geometric normal"; `normals` is empty when no primitive had any.
    pub fn shading_normal(&self, tri: usize, b1: f32, b2: f32) -> Option<Vec3> {
        let t = self.triangles.get(tri)?;
        let n = |k: usize| self.normals.get(t.v[k] as usize).copied();
        let (n0, n1, n2) = (n(0)?, n(1)?, n(2)?);
        let s = n0 * (1.0 - b1 - b2) + n1 * b1 + n2 * b2;
        (s.length_squared() > 0.0 && s.is_finite()).then(|| s.normalize())
    }

    /// Check the invariants the renderer relies on: attribute arrays match `positions` (or are
    /// empty), indices are in range, positions are finite.
    pub fn validate(&self) -> crate::error::Result<()> {
        use crate::error::Error;
        let n = self.positions.len();
        if !self.normals.is_empty() && self.normals.len() != n {
            return Err(Error::invalid("scene.normals", self.normals.len(), format!("expected {n} normals (one per vertex) or none")));
        }
        if !self.uvs.is_empty() && self.uvs.len() != n {
            return Err(Error::invalid("scene.uvs", self.uvs.len(), format!("expected {n} texture coordinates (one per vertex) or none")));
        }
        if !self.uvs1.is_empty() && self.uvs1.len() != n {
            return Err(Error::invalid("scene.uvs1", self.uvs1.len(), format!("expected {n} second-set texture coordinates (one per vertex) or none")));
        }
        if !self.tangents.is_empty() && self.tangents.len() != n {
            return Err(Error::invalid("scene.tangents", self.tangents.len(), format!("expected {n} tangents (one per vertex) or none")));
        }
        if let Some(p) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::invalid(format!("scene.positions[{p}]"), format!("{:?}", self.positions[p]), "must be finite"));
        }
        // The first triangle with a vertex or material index out of range (a material is bad
        // from the start of its run on).
        let bad_vertex = self.triangles.iter().position(|t| t.v.iter().any(|&v| v as usize >= n));
        let bad_material = match self.triangles.runs().next() {
            Some((s, _)) if s > 0 => Some(0),
            None if !self.triangles.is_empty() => Some(0),
            _ => self.triangles.runs().find(|&(_, m)| m as usize >= self.materials.len()).map(|(s, _)| s),
        };
        if let Some(i) = bad_vertex.into_iter().chain(bad_material).min() {
            let t = self.triangles.triangle(i).unwrap_or(Triangle { v: self.triangles[i].v, material: u32::MAX });
            return Err(Error::invalid(format!("scene.triangles[{i}]"), format!("{t:?}"), "vertex or material index out of range"));
        }
        for (i, m) in self.materials.iter().enumerate() {
            for tex in m.texture_indices() {
                if tex as usize >= self.textures.len() {
                    return Err(Error::invalid(format!("scene.materials[{i}].texture"), tex, "texture index out of range"));
                }
            }
        }
        Ok(())
    }

    /// Append a material and return its index.
    pub fn add_material(&mut self, m: Material) -> u32 {
        self.materials.push(m);
        (self.materials.len() - 1) as u32
    }

    /// Append a texture and return its index.
    pub fn add_texture(&mut self, t: Texture) -> u32 {
        self.textures.push(t);
        (self.textures.len() - 1) as u32
    }

    /// Reserve exactly `count` more vertices (positions, and normals / uvs where the loader has
    /// them): a loader that knows its mesh size avoids the doubling slack of `push`.
    pub fn reserve_vertices(&mut self, count: usize, normals: bool, uvs: bool) {
        let want = self.positions.len() + count;
        self.positions.reserve_exact(count);
        if normals {
            self.normals.reserve_exact(want.saturating_sub(self.normals.len()));
        }
        if uvs {
            self.uvs.reserve_exact(want.saturating_sub(self.uvs.len()));
        }
    }

    /// Append one vertex; `normal`/`uv` may be absent. Keeps `normals`/`uvs` (and `uvs1`,
    /// `tangents`) either empty or as long as `positions` (absent ones are zero: flat / uv
    /// (0, 0) / no tangent).
    pub fn push_vertex(&mut self, p: Vec3, normal: Option<Vec3>, uv: Option<Vec2>) -> u32 {
        let i = self.positions.len();
        if !self.uvs1.is_empty() {
            self.uvs1.push(Vec2::ZERO);
        }
        if !self.tangents.is_empty() {
            self.tangents.push([0.0; 4]);
        }
        if normal.is_some() && self.normals.len() < i {
            self.normals.resize(i, Vec3::ZERO);
        }
        if uv.is_some() && self.uvs.len() < i {
            self.uvs.resize(i, Vec2::ZERO);
        }
        self.positions.push(p);
        if normal.is_some() || !self.normals.is_empty() {
            self.normals.push(normal.unwrap_or(Vec3::ZERO));
        }
        if uv.is_some() || !self.uvs.is_empty() {
            self.uvs.push(uv.unwrap_or(Vec2::ZERO));
        }
        i as u32
    }

    /// Set vertex `i`'s TEXCOORD_1 (filling earlier vertices with zero the first time).
    pub fn set_uv1(&mut self, i: u32, uv: Vec2) {
        if self.uvs1.len() < self.positions.len() {
            self.uvs1.resize(self.positions.len(), Vec2::ZERO);
        }
        if let Some(t) = self.uvs1.get_mut(i as usize) {
            *t = uv;
        }
    }

    /// Set vertex `i`'s normal-map tangent (filling earlier vertices with "none" the first time).
    pub fn set_tangent(&mut self, i: u32, t: [f32; 4]) {
        if self.tangents.len() < self.positions.len() {
            self.tangents.resize(self.positions.len(), [0.0; 4]);
        }
        if let Some(x) = self.tangents.get_mut(i as usize) {
            *x = t;
        }
    }

    /// Both texture coordinate sets of triangle `tri` at barycentrics (b1, b2).
    #[inline]
    pub fn tex_coords(&self, tri: u32, b1: f32, b2: f32) -> TexCoords {
        let Some(t) = self.triangles.get(tri as usize) else { return TexCoords::default() };
        let interp = |set: &[Vec2]| {
            if set.len() != self.positions.len() {
                return Vec2::ZERO;
            }
            let g = |i: usize| set.get(t.v[i] as usize).copied().unwrap_or(Vec2::ZERO);
            (1.0 - b1 - b2) * g(0) + b1 * g(1) + b2 * g(2)
        };
        TexCoords { uv0: interp(&self.uvs), uv1: if self.uvs1.is_empty() { Vec2::ZERO } else { interp(&self.uvs1) } }
    }

    /// The normal-map frame of triangle `tri` at barycentrics (b1, b2), for the front face: the
    /// tangent (∂p/∂u, red) and bitangent (−∂p/∂v, green; glTF's image "up"), both unnormalised.
    /// From the stored per-vertex tangents when the triangle has them (glTF: bitangent = w ·
    /// normal × tangent, with the interpolated vertex normal, or the face normal for flat
    /// triangles), else from the triangle's uv derivatives (one frame per triangle). None without
    /// either.
    pub fn normal_map_tangents(&self, tri: u32, b1: f32, b2: f32) -> Option<(Vec3, Vec3)> {
        let t = self.triangles.get(tri as usize)?;
        let p = |i: usize| self.positions.get(t.v[i] as usize).copied();
        let (p0, p1, p2) = (p(0)?, p(1)?, p(2)?);
        let b0 = 1.0 - b1 - b2;
        if self.tangents.len() == self.positions.len() {
            let tv = |i: usize| self.tangents.get(t.v[i] as usize).copied().unwrap_or([0.0; 4]);
            let (t0, t1, t2) = (tv(0), tv(1), tv(2));
            let xyz = |a: [f32; 4]| Vec3::new(a[0], a[1], a[2]);
            let tg = b0 * xyz(t0) + b1 * xyz(t1) + b2 * xyz(t2);
            // The sign is per vertex in glTF; a triangle whose corners disagree (a uv seam that
            // was not split) takes the sign of the interpolation's largest weight.
            let w = [(b0, t0[3]), (b1, t1[3]), (b2, t2[3])].into_iter().fold((f32::MIN, 1.0), |acc, (b, w)| if b > acc.0 { (b, w) } else { acc }).1;
            if tg.length_squared() > 0.0 && tg.is_finite() && w != 0.0 {
                let nf = (p1 - p0).cross(p2 - p0).normalize_or_zero();
                let n = self.shading_normal(tri as usize, b1, b2).map(|n| if n.dot(nf) < 0.0 { -n } else { n }).unwrap_or(nf);
                let w = if w < 0.0 { -1.0 } else { 1.0 };
                return Some((tg, w * n.cross(tg)));
            }
        }
        if self.uvs.len() != self.positions.len() {
            return None;
        }
        let q = |i: usize| self.uvs.get(t.v[i] as usize).copied();
        let (q0, q1, q2) = (q(0)?, q(1)?, q(2)?);
        let (e1, e2) = (p1 - p0, p2 - p0);
        let (d1, d2) = (q1 - q0, q2 - q0);
        let det = d1.x * d2.y - d2.x * d1.y;
        if !(det.abs() > 0.0) {
            return None;
        }
        let dpdu = (e1 * d2.y - e2 * d1.y) / det;
        let dpdv = (e2 * d1.x - e1 * d2.x) / det;
        (dpdu.is_finite() && dpdv.is_finite()).then_some((dpdu, -dpdv))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A per-triangle material list (what the runs replace), the reference for the checks.
    fn per_triangle(t: &Triangles) -> Vec<Option<u32>> {
        (0..t.len() + 2).map(|i| t.material(i)).collect()
    }

    #[test]
    fn material_runs_answer_what_was_pushed() {
        // Materials in runs, repeats, single triangles, back to an earlier material.
        let mats = [0u32, 0, 0, 3, 3, 1, 0, 0, 7, 7, 7, 7, 2];
        let mut t = Triangles::default();
        for (i, &m) in mats.iter().enumerate() {
            t.push(Triangle { v: [i as u32, 0, 1], material: m });
        }
        let mut want: Vec<Option<u32>> = mats.iter().map(|&m| Some(m)).collect();
        want.extend([None, None]);
        assert_eq!(per_triangle(&t), want);
        // Equal neighbours merge: one run per change.
        assert_eq!(t.runs().count(), 6);
        assert_eq!(t.iter_with_materials().map(|x| x.material).collect::<Vec<_>>(), mats);
        assert_eq!(t.triangle(4), Some(Triangle { v: [4, 0, 1], material: 3 }));
        assert_eq!(t.triangle(13), None);
        // Collecting gives the same as pushing.
        let c: Triangles = mats.iter().enumerate().map(|(i, &m)| Triangle { v: [i as u32, 0, 1], material: m }).collect();
        assert_eq!(c, t);
        // Truncating inside a run and at a run start.
        for n in [0, 1, 3, 5, 9, 13] {
            let mut u = t.clone();
            u.truncate(n);
            assert_eq!(u.len(), n);
            let mut w: Vec<Option<u32>> = mats[..n].iter().map(|&m| Some(m)).collect();
            w.extend([None, None]);
            assert_eq!(per_triangle(&u), w, "truncate({n})");
            // And pushing again continues correctly.
            u.push(Triangle { v: [0; 3], material: 9 });
            assert_eq!(u.material(n), Some(9));
            assert_eq!(u.iter_with_materials().count(), n + 1);
        }
    }

    /// The same triangles with the per-triangle array dropped: the run search answers alone.
    fn runs_only(t: &Triangles) -> Triangles {
        Triangles { dense: Vec::new(), ..t.clone() }
    }

    /// The per-triangle array answers as the runs do after any sequence of pushes, unassigned
    /// pushes, assignments and truncations, and a scene that grows past
    /// `DENSE_MATERIALS_MAX` drops it and still answers.
    #[test]
    fn dense_materials_answer_as_the_runs() {
        let mut rng = 0x1234_5678_9abc_def0_u64;
        let mut next = |n: u64| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng % n
        };
        for case in 0..200 {
            let mut t = Triangles::default();
            for _ in 0..40 {
                match next(4) {
                    0 => t.push(Triangle { v: [0; 3], material: next(4) as u32 }),
                    1 => t.push_unassigned([0; 3]),
                    2 => {
                        let first = next(t.len() as u64 + 2) as usize;
                        t.assign(first, next(4) as u32);
                    }
                    _ => {
                        let n = next(t.len() as u64 + 1) as usize;
                        t.truncate(n);
                    }
                }
                assert_eq!(t.dense.len(), t.len(), "case {case}: the array is kept for a small scene");
                assert_eq!(per_triangle(&t), per_triangle(&runs_only(&t)), "case {case}");
            }
        }
        let mut big = Triangles::default();
        for i in 0..DENSE_MATERIALS_MAX + 10 {
            big.push(Triangle { v: [0; 3], material: (i / 1000) as u32 });
        }
        assert!(big.dense.is_empty());
        assert_eq!(big.material(DENSE_MATERIALS_MAX + 5), Some(((DENSE_MATERIALS_MAX + 5) / 1000) as u32));
        big.truncate(10);
        assert_eq!(per_triangle(&big), per_triangle(&runs_only(&big)));
    }

    #[test]
    fn assigned_runs_cover_unassigned_triangles() {
        let mut t = Triangles::default();
        t.push(Triangle { v: [0; 3], material: 4 });
        for _ in 0..5 {
            t.push_unassigned([1; 3]);
        }
        // Two models: triangles 1..3 and 3..6; an empty model between them assigns nothing.
        t.assign(1, 4);
        t.assign(3, 4);
        t.assign(3, 5);
        t.assign(6, 8);
        assert_eq!(per_triangle(&t), vec![Some(4), Some(4), Some(4), Some(5), Some(5), Some(5), None, None]);
        assert_eq!(t.runs().collect::<Vec<_>>(), vec![(0, 4), (3, 5)]);
        // Unassigned triangles with no run before them have no material.
        let mut u = Triangles::default();
        u.push_unassigned([0; 3]);
        assert_eq!(u.material(0), None);
        assert_eq!(u.iter_with_materials().next().map(|x| x.material), Some(u32::MAX));
    }

    #[test]
    fn validate_reports_the_first_bad_triangle() {
        let mut s = Scene { positions: vec![Vec3::ZERO; 3], materials: vec![Material::default(); 2], ..Default::default() };
        s.triangles.push(Triangle { v: [0, 1, 2], material: 1 });
        s.triangles.push(Triangle { v: [0, 1, 2], material: 2 });
        s.triangles.push(Triangle { v: [0, 1, 7], material: 0 });
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("scene.triangles[1]") && e.contains("material: 2"), "{e}");
        s.triangles.truncate(1);
        s.triangles.push(Triangle { v: [0, 1, 7], material: 0 });
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("scene.triangles[1]") && e.contains("v: [0, 1, 7]"), "{e}");
        s.triangles.truncate(1);
        assert!(s.validate().is_ok());
    }
}
