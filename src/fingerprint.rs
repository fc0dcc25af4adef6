//! Fingerprints of everything that determines a rendered image, so a dataset can never mix
//! frames rendered from different inputs or settings.
//!
//! A sweep frame is a function of four things, each fingerprinted separately so a refusal can say
//! *what* changed:
//! - `scene`: the loaded scene content — every vertex, normal, uv, triangle, material, decoded
//!   texel, light and the environment — hashed after loading, so an edited scene file, a changed
//!   asset (model, texture) or a changed `units`/`translate_mm` all change it, while a reformatted
//!   comment in the scene file does not;
//! - `camera`: the frame's resolved camera (lens, pupils, pivot, poses, sensor grid and scale);
//! - `render`: the render settings that change pixels (spp, seed, depth, sampler, roulette, time
//!   budget, error target; the thread count does not change pixels and is left out);
//! - `software`: the tiltlens version that rendered it.
//!
//! The hash is 64-bit FNV-1a (Fowler–Noll–Vo) over a fixed byte serialisation (little-endian
//! integers, IEEE bit patterns of floats, length-prefixed arrays): stable across runs, platforms
//! and thread counts, and ≈ 1 GB/s, so a 1 M-triangle scene costs tens of milliseconds. It is
//! not cryptographic: it protects against mistakes, not against an adversary forging a dataset.

use crate::scene::{AlphaMode, Filter, Light, Material, Scene, Shading, TexTransform, Texture, TextureTransforms, Triangle, Wrap};
use serde::{Deserialize, Serialize};

/// 64-bit FNV-1a.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Fnv64(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        let mut h = self.0;
        for &x in b {
            h ^= x as u64;
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self.0 = h;
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.bytes(&v.to_le_bytes())
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.u32(v.to_bits())
    }
    pub fn f32s(&mut self, v: &[f32]) -> &mut Self {
        for &x in v {
            self.f32(x);
        }
        self
    }
    pub fn str(&mut self, s: &str) -> &mut Self {
        self.u64(s.len() as u64).bytes(s.as_bytes())
    }
    /// The hash as 16 hex digits (how fingerprints are written to JSON).
    pub fn hex(&self) -> String {
        format!("{:016x}", self.0)
    }
}

/// Fingerprint of the loaded scene content (see the module docs).
pub(crate) fn scene_fingerprint(scene: &Scene) -> String {
    // Destructured so that a new Scene field cannot be forgotten here (it would not compile).
    let Scene { positions, normals, uvs, uvs1, tangents, triangles, materials, textures, lights, environment, environment_map } = scene;
    let mut h = Fnv64::default();
    h.str("scene/v1");
    h.u64(positions.len() as u64);
    for p in positions {
        h.f32s(&p.to_array());
    }
    h.u64(normals.len() as u64);
    for n in normals {
        h.f32s(&n.to_array());
    }
    h.u64(uvs.len() as u64);
    for t in uvs {
        h.f32s(&t.to_array());
    }
    // TEXCOORD_1 and normal-map tangents only when present (the fingerprints of scenes
    // without them stay what they were).
    if !uvs1.is_empty() {
        h.str("uvs1").u64(uvs1.len() as u64);
        for t in uvs1 {
            h.f32s(&t.to_array());
        }
    }
    if !tangents.is_empty() {
        h.str("tangents").u64(tangents.len() as u64);
        for t in tangents {
            h.f32s(t);
        }
    }
    h.u64(triangles.len() as u64);
    for Triangle { v, material } in triangles.iter_with_materials() {
        h.u32(v[0]).u32(v[1]).u32(v[2]).u32(material);
    }
    h.u64(materials.len() as u64);
    for Material {
        name,
        base_color,
        base_color_texture,
        emission,
        emission_texture,
        two_sided,
        shading,
        metallic,
        roughness,
        metallic_roughness_texture,
        normal_texture,
        normal_scale,
        alpha_mode,
        alpha,
        alpha_cutoff,
        alpha_texture,
        transforms,
    } in materials
    {
        let tex = |t: &Option<u32>| t.map_or(u32::MAX, |t| t);
        h.str(name).f32s(base_color).u32(tex(base_color_texture)).f32s(emission);
        h.u32(tex(emission_texture)).u32(*two_sided as u32);
        h.u32(match shading {
            Shading::Diffuse => 0,
            Shading::GltfPbr => 1,
        });
        h.f32(*metallic).f32(*roughness).u32(tex(metallic_roughness_texture)).u32(tex(normal_texture)).f32(*normal_scale);
        h.u32(match alpha_mode {
            AlphaMode::Opaque => 0,
            AlphaMode::Mask => 1,
            AlphaMode::Blend => 2,
        });
        h.f32(*alpha).f32(*alpha_cutoff).u32(tex(alpha_texture));
        let TextureTransforms { base_color, emission, metallic_roughness, normal } = transforms;
        for t in [base_color, emission, metallic_roughness, normal] {
            match t {
                None => {
                    h.u32(0);
                }
                Some(TexTransform { offset, rotation_rad, scale, tex_coord }) => {
                    h.u32(1).f32s(offset).f32(*rotation_rad).f32s(scale);
                    if *tex_coord != 0 {
                        h.str("texCoord").u32(*tex_coord);
                    }
                }
            }
        }
    }
    h.u64(textures.len() as u64);
    for Texture { name, width, height, texels, wrap_s, wrap_t, filter } in textures {
        h.str(name).u32(*width).u32(*height).u64(texels.len() as u64);
        for t in texels {
            h.f32s(t);
        }
        let wrap = |w: &Wrap| match w {
            Wrap::Repeat => 0,
            Wrap::MirroredRepeat => 1,
            Wrap::ClampToEdge => 2,
        };
        h.u32(wrap(wrap_s)).u32(wrap(wrap_t)).u32(matches!(filter, Filter::Bilinear) as u32);
    }
    h.u64(lights.len() as u64);
    for l in lights {
        match l {
            Light::Point { position, intensity } => {
                h.u32(0).f32s(&position.to_array()).f32s(intensity);
            }
            Light::Spot { position, direction, intensity, inner_cone_rad, outer_cone_rad } => {
                h.u32(1).f32s(&position.to_array()).f32s(&direction.to_array()).f32s(intensity);
                h.f32(*inner_cone_rad).f32(*outer_cone_rad);
            }
            Light::Directional { direction, irradiance } => {
                h.u32(2).f32s(&direction.to_array()).f32s(irradiance);
            }
        }
    }
    h.f32s(environment);
    if let Some(m) = environment_map {
        h.str("environment_map").str(&m.source).u32(m.width).u32(m.height).f32(m.rotation_deg);
        for t in &m.texels {
            h.f32s(t);
        }
    }
    h.hex()
}

/// Fingerprint of a JSON value (serde_json's maps are sorted, so the text is canonical).
pub(crate) fn json_fingerprint(v: &serde_json::Value) -> String {
    let mut h = Fnv64::default();
    h.str(&v.to_string());
    h.hex()
}

/// What determines one rendered image, as recorded in its sidecar and in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImageFingerprint {
    /// `tiltlens <version>`.
    pub software: String,
    /// [`scene_fingerprint`] of the loaded scene.
    pub scene: String,
    /// [`json_fingerprint`] of the image's resolved camera.
    pub camera: String,
    /// The camera facts a person recognises, for messages: sensor size in pixels and scale.
    pub sensor_px: [u32; 2],
    pub sensor_scale: f64,
    /// The render settings that change pixels (absent for ground truth, which is not sampled).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub render: Option<serde_json::Value>,
}

impl ImageFingerprint {
    /// What differs from `other` (the fingerprint on disk), one phrase per difference, e.g.
    /// `render.spp 8 → 16`; empty when they are equal.
    pub fn differences_from(&self, old: &ImageFingerprint) -> Vec<String> {
        let mut d = Vec::new();
        if self.software != old.software {
            d.push(format!("software {} → {}", old.software, self.software));
        }
        if self.scene != old.scene {
            d.push("scene content (the scene file or one of its assets) changed".into());
        }
        if self.sensor_px != old.sensor_px || self.sensor_scale != old.sensor_scale {
            d.push(format!(
                "sensor {}x{} px (scale {}) → {}x{} px (scale {})",
                old.sensor_px[0], old.sensor_px[1], old.sensor_scale, self.sensor_px[0], self.sensor_px[1], self.sensor_scale
            ));
        } else if self.camera != old.camera {
            d.push("camera (lens, pivot, poses or sensor) changed".into());
        }
        match (&self.render, &old.render) {
            (Some(new), Some(old)) if new != old => {
                let (Some(n), Some(o)) = (new.as_object(), old.as_object()) else {
                    d.push("render settings changed".into());
                    return d;
                };
                let mut keys: Vec<&String> = n.keys().chain(o.keys()).collect();
                keys.sort();
                keys.dedup();
                for k in keys {
                    let (a, b) = (o.get(k), n.get(k));
                    if a != b {
                        let s = |v: Option<&serde_json::Value>| v.map_or("(none)".to_string(), |v| v.to_string());
                        d.push(format!("render.{k} {} → {}", s(a), s(b)));
                    }
                }
            }
            (Some(_), None) | (None, Some(_)) => d.push("render settings changed".into()),
            _ => {}
        }
        d
    }
}
