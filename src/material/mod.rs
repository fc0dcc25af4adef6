//! What a surface does where a ray meets it: the surface lookups (geometry and shading frame at
//! a hit, material, texture coordinates, normal map, alpha, emission) and the BSDF chosen per
//! material, with its light-sample contribution and its direction sampling. The integrator
//! ([`crate::integrator`]) is the path loop only; adding a BSDF means a [`Shading`] variant, a
//! [`Bsdf`] variant built in [`Bsdf::at`] and its two arms in [`Bsdf::light_contribution`] and
//! [`Bsdf::sample`] here, plus the loaders that produce it (see ARCHITECTURE.md).
//!
//! - `Diffuse`: Lambertian, reflectance = base colour × base-colour texture; f = ρ/π. Directions
//!   are sampled cosine-weighted about the shading normal (p = cos θ/π, so f·cos/p = ρ).
//! - `GltfPbr`: the glTF 2.0 metallic-roughness BRDF of [`pbr`] (metallic/roughness texture,
//!   normal map with the scene's tangents: `Scene::normal_map_tangents`), sampled by its lobe mixture; MIS with light
//!   sampling uses [`pdf`] exactly as the diffuse lobe uses cos θ/π.
//! - Alpha (glTF MASK / BLEND): [`alpha_passes`] says whether a ray passes through; BLEND
//!   decides by a hash of ray and hit (deterministic at any thread count).
//! - Light is reflected only on the side the ray arrives from (geometric normal test against
//!   shading-normal light leaks); one-sided materials emit only on their front face, the side of
//!   (v1 − v0) × (v2 − v0).
//!
//! The PBR arms are out of line (`#[inline(never)]`) so that the diffuse-only path of the
//! integrator's loop stays as compact as it was (measured: the Cornell box lost several percent
//! when they were inlined).

mod pbr;

pub use pbr::{eval, ggx_d, ggx_d_h, pdf, sample, sample_vndf, smith_g1, smith_v, specular_probability, BsdfSample, PbrParams, MIN_ALPHA};

use crate::accel::Hit;
use crate::color::Rgb;
use crate::lights::LightSample;
use crate::ray::{surface_point, Ray};
use crate::sampling::{basis, cosine_hemisphere, power_heuristic, to_local};
use crate::scene::{texture, transformed_uv, AlphaMode, Material, Scene, Shading, TexCoords};
use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

/// Geometry and shading frame at a hit.
pub struct SurfaceHit {
    pub p: Vec3,
    pub p_error: Vec3,
    /// Unit geometric normal, oriented towards the side the ray came from.
    pub n_geo: Vec3,
    /// Unit shading normal, same hemisphere as `n_geo`.
    pub n_shade: Vec3,
    /// Unit geometric normal of the front face ((v1 − v0) × (v2 − v0)).
    pub n_front: Vec3,
    /// The ray arrived at the front face.
    pub front: bool,
}

/// The surface that `ray` meets at `hit`: point and error bound, normals, which face. None for
/// a degenerate triangle or a non-finite point.
// Always inlined: it is on the hot path of the integrator (an out-of-line call cost ~6 % on
// the Cornell box once the alpha code added a second caller).
#[inline(always)]
pub fn surface(s: &Scene, ray: &Ray, hit: &Hit) -> Option<SurfaceHit> {
    let t = s.triangles.get(hit.triangle as usize)?;
    let pv = |i: usize| s.positions.get(t.v[i] as usize).copied();
    let (p0, p1, p2) = (pv(0)?, pv(1)?, pv(2)?);
    let (p, p_error) = surface_point(p0, p1, p2, hit.u, hit.v);
    let n_front = (p1 - p0).cross(p2 - p0).normalize_or_zero();
    if n_front == Vec3::ZERO || !p.is_finite() {
        return None;
    }
    let front = n_front.dot(ray.dir) < 0.0;
    let n_geo = if front { n_front } else { -n_front };
    let mut n_shade = n_geo;
    if s.normals.len() == s.positions.len() {
        let nv = |i: usize| s.normals.get(t.v[i] as usize).copied().unwrap_or(Vec3::ZERO);
        let n = ((1.0 - hit.u - hit.v) * nv(0) + hit.u * nv(1) + hit.v * nv(2)).normalize_or_zero();
        if n != Vec3::ZERO && n.is_finite() {
            n_shade = if n.dot(n_geo) < 0.0 { -n } else { n };
        }
    }
    Some(SurfaceHit { p, p_error, n_geo, n_shade, n_front, front })
}

// The three lookups below run at every hit and every area-light sample (`lights.rs` calls
// them too): `#[inline]` lets each caller's codegen unit inline them, as it could when they
// shared a module with their callers.

/// Texture coordinates at barycentrics (u, v) of a triangle, zero when the scene has none.
#[inline]
pub(crate) fn triangle_uv(scene: &Scene, tri: u32, u: f32, v: f32) -> TexCoords {
    scene.tex_coords(tri, u, v)
}

/// The material of a triangle (a default grey diffuse if the index is out of range).
#[inline]
pub(crate) fn triangle_material(scene: &Scene, tri: u32) -> std::borrow::Cow<'_, Material> {
    match scene.triangles.material(tri as usize).and_then(|m| scene.materials.get(m as usize)) {
        Some(m) => std::borrow::Cow::Borrowed(m),
        None => std::borrow::Cow::Owned(Material::default()),
    }
}

/// Emitted radiance of a material at `uv`, seen from its front (`front = true`) or back face.
#[inline]
pub(crate) fn emitted(scene: &Scene, mat: &Material, uv: TexCoords, front: bool) -> Rgb {
    if !mat.is_emissive() || !(front || mat.two_sided) {
        return Rgb::BLACK;
    }
    match mat.emission_texture.and_then(|i| scene.textures.get(i as usize)) {
        Some(tex) => Rgb(mat.emission) * Rgb(texture::sample(tex, transformed_uv(&mat.transforms.emission, uv))),
        None => Rgb(mat.emission),
    }
}

/// A deterministic uniform number in [0, 1) from a ray and its hit (the BLEND decision): the
/// same ray meeting the same surface point always decides the same way, so images do not depend
/// on thread count, and camera and shadow rays share the rule.
fn alpha_hash(ray: &Ray, hit: &Hit) -> f32 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for x in [hit.triangle, hit.u.to_bits(), hit.v.to_bits(), ray.dir.x.to_bits(), ray.dir.y.to_bits(), ray.dir.z.to_bits(), ray.origin.x.to_bits(), ray.origin.y.to_bits(), ray.origin.z.to_bits()] {
        h = (h ^ x as u64).wrapping_mul(0x0000_0100_0000_01b3);
    }
    // splitmix64 finaliser for well-mixed low bits.
    h ^= h >> 30;
    h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^= h >> 31;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Whether `ray` passes through the alpha-masked/blended surface it hits at `hit` (material
/// `mat`, texture coordinates `uv`).
#[inline(never)]
pub(crate) fn alpha_passes(scene: &Scene, mat: &Material, uv: TexCoords, ray: &Ray, hit: &Hit) -> bool {
    let mut a = mat.alpha;
    if let Some(tex) = mat.alpha_texture.and_then(|i| scene.textures.get(i as usize)) {
        a *= texture::sample(tex, transformed_uv(&mat.transforms.base_color, uv))[0];
    }
    match mat.alpha_mode {
        AlphaMode::Opaque => false,
        AlphaMode::Mask => a < mat.alpha_cutoff,
        AlphaMode::Blend => alpha_hash(ray, hit) >= a,
    }
}

/// How the surface at a hit reflects (chosen per material: only what a scene needs runs).
pub(crate) enum Bsdf {
    /// Lambertian with this albedo.
    Diffuse(Rgb),
    /// glTF metallic-roughness BRDF in the local frame (t, b, n) of the shading normal; `wo` is
    /// the outgoing direction in that frame.
    Pbr { params: PbrParams, t: Vec3, b: Vec3, n: Vec3, wo: Vec3 },
}

impl Bsdf {
    /// The BSDF of material `mat` at `hit` (surface `si`, texture coordinates `uv`), for a ray
    /// arriving along `ray_dir` (any length): the outgoing direction is its reverse, normalised
    /// here only for the material that needs it (the Lambertian does not).
    #[inline]
    pub fn at(scene: &Scene, mat: &Material, hit: &Hit, uv: TexCoords, si: &SurfaceHit, ray_dir: Vec3) -> Bsdf {
        match mat.shading {
            Shading::Diffuse => {
                let mut albedo = Rgb(mat.base_color);
                if let Some(tex) = mat.base_color_texture.and_then(|i| scene.textures.get(i as usize)) {
                    albedo *= Rgb(texture::sample(tex, transformed_uv(&mat.transforms.base_color, uv)));
                }
                Bsdf::Diffuse(albedo)
            }
            Shading::GltfPbr => pbr_bsdf(scene, mat, hit, uv, si, -ray_dir.normalize_or_zero()),
        }
    }

    /// Next-event estimation: the contribution β · f · Li · cos · w / pdf of light sample `ls`
    /// at `si` (w = the power-heuristic weight against this BSDF's density, 1 for delta
    /// lights), or None when it adds nothing. `occluded` is the shadow-ray test; it runs only
    /// when the sample could contribute.
    #[inline]
    pub fn light_contribution(&self, beta: Rgb, si: &SurfaceHit, ls: &LightSample, occluded: impl FnOnce(&Ray) -> bool) -> Option<Rgb> {
        match self {
            Bsdf::Diffuse(albedo) => {
                let cos_s = si.n_shade.dot(ls.wi);
                if si.n_geo.dot(ls.wi) > 0.0 && cos_s > 0.0 && ls.pdf > 0.0 && !occluded(&ls.shadow_ray) {
                    let w = if ls.is_delta { 1.0 } else { power_heuristic(ls.pdf, cos_s * FRAC_1_PI) };
                    let s = FRAC_1_PI * cos_s * w / ls.pdf;
                    Some(beta * *albedo * ls.li * s)
                } else {
                    None
                }
            }
            Bsdf::Pbr { params, t, b, n, wo } => pbr_light(params, *t, *b, *n, *wo, si, ls, occluded).map(|c| beta * c),
        }
    }

    /// A scattered direction from the 2-D sample `u`: (unit world direction, f·cos/pdf, pdf in
    /// solid angle). None when the sample leaves below the geometric surface or carries nothing.
    #[inline]
    pub fn sample(&self, si: &SurfaceHit, u: (f32, f32)) -> Option<(Vec3, Rgb, f32)> {
        match self {
            Bsdf::Diffuse(albedo) => {
                // Cosine-weighted: f·cos/p = albedo.
                let wi = cosine_hemisphere(si.n_shade, u);
                let cos_s = si.n_shade.dot(wi);
                if !(si.n_geo.dot(wi) > 0.0 && cos_s > 0.0) {
                    return None;
                }
                Some((wi, *albedo, cos_s * FRAC_1_PI))
            }
            Bsdf::Pbr { params, t, b, n, wo } => pbr_sample(params, *t, *b, *n, *wo, si.n_geo, u),
        }
    }
}

/// BSDF sample of the glTF BRDF → (world direction, f·cos/pdf, pdf); out of line (see the
/// module doc).
#[inline(never)]
fn pbr_sample(params: &PbrParams, t: Vec3, b: Vec3, n: Vec3, wo: Vec3, n_geo: Vec3, u: (f32, f32)) -> Option<(Vec3, Rgb, f32)> {
    let bs = sample(params, wo, u)?;
    let wi = (bs.wi.x * t + bs.wi.y * b + bs.wi.z * n).normalize_or_zero();
    (n_geo.dot(wi) > 0.0).then_some((wi, Rgb(bs.weight), bs.pdf))
}

/// Light-sample contribution f · Li · cos · w / pdf of the glTF BRDF (without β; out of line).
#[inline(never)]
#[allow(clippy::too_many_arguments)] // the unpacked `Bsdf::Pbr` fields, kept by value for the call
fn pbr_light(params: &PbrParams, t: Vec3, b: Vec3, n: Vec3, wo: Vec3, si: &SurfaceHit, ls: &LightSample, occluded: impl FnOnce(&Ray) -> bool) -> Option<Rgb> {
    let wi = to_local(t, b, n, ls.wi);
    if !(si.n_geo.dot(ls.wi) > 0.0 && wi.z > 0.0 && ls.pdf > 0.0) {
        return None;
    }
    let f = eval(params, wo, wi);
    if f == [0.0; 3] || occluded(&ls.shadow_ray) {
        return None;
    }
    let w = if ls.is_delta { 1.0 } else { power_heuristic(ls.pdf, pdf(params, wo, wi)) };
    let s = wi.z * w / ls.pdf;
    Some(Rgb(f) * ls.li * s)
}

/// The glTF BRDF at a hit: textures applied, normal map perturbing the shading normal.
#[inline(never)]
fn pbr_bsdf(scene: &Scene, mat: &Material, hit: &Hit, uv: TexCoords, si: &SurfaceHit, wo_world: Vec3) -> Bsdf {
    let mut base_color = mat.base_color;
    if let Some(tex) = mat.base_color_texture.and_then(|i| scene.textures.get(i as usize)) {
        let c = texture::sample(tex, transformed_uv(&mat.transforms.base_color, uv));
        for k in 0..3 {
            base_color[k] *= c[k];
        }
    }
    let (mut metallic, mut roughness) = (mat.metallic, mat.roughness);
    if let Some(tex) = mat.metallic_roughness_texture.and_then(|i| scene.textures.get(i as usize)) {
        let c = texture::sample(tex, transformed_uv(&mat.transforms.metallic_roughness, uv));
        roughness *= c[1];
        metallic *= c[2];
    }
    let mut n = si.n_shade;
    if let Some(tex) = mat.normal_texture.and_then(|i| scene.textures.get(i as usize)) {
        if let Some((tg, bg)) = scene.normal_map_tangents(hit.triangle, hit.u, hit.v) {
            let c = texture::sample(tex, transformed_uv(&mat.transforms.normal, uv));
            let s = mat.normal_scale;
            let (x, y, z) = ((2.0 * c[0] - 1.0) * s, (2.0 * c[1] - 1.0) * s, 2.0 * c[2] - 1.0);
            // Gram–Schmidt against the (ray-side) shading normal. On a back face the whole
            // front frame is mirrored (tangent, bitangent and normal), so the back sees
            // minus the front's perturbed normal, as a thin sheet does (glTF sample viewer).
            let sign = if si.front { 1.0 } else { -1.0 };
            let tg = sign * tg;
            let t = (tg - n * n.dot(tg)).normalize_or_zero();
            let b0 = sign * bg;
            let b = (b0 - n * n.dot(b0) - t * t.dot(b0)).normalize_or_zero();
            if t != Vec3::ZERO && b != Vec3::ZERO {
                let np = (x * t + y * b + z * n).normalize_or_zero();
                if np.dot(si.n_geo) > 0.0 && np.is_finite() {
                    n = np;
                }
            }
        }
    }
    let (t, b) = basis(n);
    let params = PbrParams { base_color, metallic: metallic.clamp(0.0, 1.0), roughness: roughness.clamp(0.0, 1.0) };
    Bsdf::Pbr { params, t, b, n, wo: to_local(t, b, n, wo_world) }
}
