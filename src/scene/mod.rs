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
/// a point light of intensity I gives irradiance I cosθ / r² at distance r (mm).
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
