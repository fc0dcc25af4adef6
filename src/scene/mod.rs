//! The scene as the renderer sees it after loading: plain data, elements referenced by index.
//!
//! Everything is in world space, millimetres, f32 (the BVH and shading precision); the camera
//! carries its own f64 `world_from_camera` transform. Loaders (`gltf`, `obj`) and the scene
//! description (`description`) fill this struct; `accel`, `integrator` and the Mitsuba exporter
//! read it.

use glam::{Vec2, Vec3};

/// A triangle: three vertex indices into the scene's vertex arrays and a material index.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Triangle {
    pub v: [u32; 3],
    pub material: u32,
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

/// A diffuse (Lambertian) material, optionally emissive. What glTF's metallic-roughness model
/// has beyond this is rendered as diffuse base colour (see README).
#[derive(Clone, Debug, PartialEq)]
pub struct Material {
    pub name: String,
    /// Diffuse reflectance (linear RGB), multiplied by the texture when there is one.
    pub base_color: [f32; 3],
    pub base_color_texture: Option<u32>,
    /// Emitted radiance (linear RGB), multiplied by the texture when there is one.
    pub emission: [f32; 3],
    pub emission_texture: Option<u32>,
    /// Both faces reflect/emit (glTF doubleSided); otherwise only the front (counter-clockwise) face.
    pub two_sided: bool,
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
        }
    }
}

impl Material {
    pub fn is_emissive(&self) -> bool {
        self.emission.iter().any(|&e| e > 0.0)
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
    pub triangles: Vec<Triangle>,
    pub materials: Vec<Material>,
    pub textures: Vec<Texture>,
    pub lights: Vec<Light>,
    /// Constant environment radiance (linear RGB) seen by rays that leave the scene.
    pub environment: [f32; 3],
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
        if let Some(p) = self.positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::invalid(format!("scene.positions[{p}]"), format!("{:?}", self.positions[p]), "must be finite"));
        }
        for (i, t) in self.triangles.iter().enumerate() {
            if t.v.iter().any(|&v| v as usize >= n) || t.material as usize >= self.materials.len() {
                return Err(Error::invalid(format!("scene.triangles[{i}]"), format!("{t:?}"), "vertex or material index out of range"));
            }
        }
        for (i, m) in self.materials.iter().enumerate() {
            for tex in [m.base_color_texture, m.emission_texture].into_iter().flatten() {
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

    /// Append one vertex; `normal`/`uv` may be absent. Keeps `normals`/`uvs` either empty or as
    /// long as `positions` (absent ones are zero: flat / uv (0, 0)).
    pub fn push_vertex(&mut self, p: Vec3, normal: Option<Vec3>, uv: Option<Vec2>) -> u32 {
        let i = self.positions.len();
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
}
