//! Light sampling for next-event estimation (pbrt-v4 §12, "Light Sources", and §12.6 light
//! sampling), built once per render.
//!
//! Every light of the scene is one entry of a single discrete distribution whose probabilities
//! are proportional to (estimated) emitted power Φ, using the luminance of the RGB quantities:
//! - emissive triangle (area light): Φ = π·A·L̄ (one-sided) or 2π·A·L̄ (two-sided), where L̄
//!   includes the mean of the emission texture; sampled uniformly by area (Turk's square-root
//!   mapping), pdf converted to solid angle: p_ω = p_A · r² / |cos θ_light|;
//! - point light: Φ = 4π·I; spot: Φ = 2π·I·(1 − (cos θ_inner + cos θ_outer)/2) (pbrt-v4's
//!   estimate); directional: Φ = π·R²·E; constant environment: Φ = 4π·π·R²·L (R = scene
//!   bounding-sphere radius, pbrt-v4 `DistantLight`/`UniformInfiniteLight::Phi`);
//! - the constant environment is sampled uniformly over the sphere (p_ω = 1/4π); an environment
//!   map by its luminance (crate::envmap), Φ from its mean luminance.
//!
//! Spot fall-off follows glTF KHR_lights_punctual: with cd = cos(angle to the spot axis),
//! attenuation = clamp((cd − cos θ_outer)/(cos θ_inner − cos θ_outer), 0, 1)².
//!
//! One-sided emitters (`two_sided == false`) emit only on their front face, the side of the
//! geometric normal (v1 − v0) × (v2 − v0) (counter-clockwise winding).

use crate::color::{luminance, Rgb};
use crate::material::{emitted, triangle_material, triangle_uv};
use crate::ray::{spawn_ray, spawn_ray_to, spawn_ray_to_point, surface_point, Ray};
use crate::sampling::uniform_sphere;
use crate::scene::{Light, Scene};
use glam::Vec3;
use std::f32::consts::PI;

/// What a distribution entry is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LightRef {
    /// Emissive scene triangle (index into `scene.triangles`).
    Triangle(u32),
    /// Point, spot or directional light (index into `scene.lights`).
    Punctual(u32),
    Environment,
}

/// A sampled light connection from a shading point.
#[derive(Clone, Copy, Debug)]
pub struct LightSample {
    /// Unit direction from the shading point towards the light.
    pub wi: Vec3,
    /// Incident radiance (area/environment) or, for delta lights, the incident irradiance on a
    /// surface facing the light (I·falloff/r² or E), linear RGB.
    pub li: Rgb,
    /// Probability of this sample: selection probability × solid-angle density (area and
    /// environment), or the selection probability alone (delta lights).
    pub pdf: f32,
    pub is_delta: bool,
    /// The shadow ray to test (offset at both ends as needed).
    pub shadow_ray: Ray,
}

/// The light distribution of one scene.
#[derive(Clone, Debug)]
pub struct LightSampler {
    entries: Vec<LightRef>,
    /// Selection probability of each entry.
    pmf: Vec<f32>,
    /// Cumulative distribution (cdf[i] = Σ_{j<i} pmf[j]; len = entries + 1).
    cdf: Vec<f32>,
    /// How many of the first entries are emissive triangles (they come first, in increasing
    /// triangle order, so `pdf_triangle` finds one by binary search: no per-scene-triangle
    /// table, whose 4 B/tri sat in the peak of large meshes with a few lights, README "Speed").
    triangle_lights: usize,
    environment_pmf: f32,
    scene_radius: f32,
}

/// Scene triangle vertices (caller guarantees valid indices: `Accel::build` checks them).
fn tri_vertices(scene: &Scene, tri: u32) -> Option<[Vec3; 3]> {
    let t = scene.triangles.get(tri as usize)?;
    let g = |i: usize| scene.positions.get(t.v[i] as usize).copied();
    Some([g(0)?, g(1)?, g(2)?])
}

/// Unnormalised geometric normal (v1 − v0) × (v2 − v0) and area.
fn tri_normal_area(v: &[Vec3; 3]) -> (Vec3, f32) {
    let c = (v[1] - v[0]).cross(v[2] - v[0]);
    let len = c.length();
    (if len > 0.0 { c / len } else { Vec3::ZERO }, 0.5 * len)
}

impl LightSampler {
    /// Build the power-proportional distribution over the scene's lights.
    pub fn new(scene: &Scene) -> LightSampler {
        // Scene bounding sphere (distant lights' power).
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for p in &scene.positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
        let scene_radius = if lo.x <= hi.x { (0.5 * (hi - lo).length()).max(f32::MIN_POSITIVE) } else { 1.0 };

        // Mean of each texture (emission power of textured emitters).
        let tex_mean: Vec<[f32; 3]> = scene
            .textures
            .iter()
            .map(|t| {
                let n = t.texels.len().max(1) as f64;
                let mut s = [0.0f64; 3];
                for px in &t.texels {
                    for k in 0..3 {
                        s[k] += px[k] as f64;
                    }
                }
                [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
            })
            .collect();

        let mut entries = Vec::new();
        let mut power = Vec::new();
        for (i, t) in scene.triangles.iter_with_materials().enumerate() {
            let Some(m) = scene.materials.get(t.material as usize) else { continue };
            if !m.is_emissive() {
                continue;
            }
            let Some(v) = tri_vertices(scene, i as u32) else { continue };
            let (_, area) = tri_normal_area(&v);
            let mut l = Rgb(m.emission);
            if let Some(tm) = m.emission_texture.and_then(|ti| tex_mean.get(ti as usize)) {
                l *= Rgb(*tm);
            }
            let sides = if m.two_sided { 2.0 } else { 1.0 };
            let phi = sides * PI * area * l.luminance();
            if phi > 0.0 && phi.is_finite() {
                entries.push(LightRef::Triangle(i as u32));
                power.push(phi);
            }
        }
        for (i, light) in scene.lights.iter().enumerate() {
            let phi = match light {
                Light::Point { intensity, .. } => 4.0 * PI * luminance(*intensity),
                Light::Spot { intensity, inner_cone_rad, outer_cone_rad, .. } => {
                    2.0 * PI * luminance(*intensity) * (1.0 - 0.5 * (inner_cone_rad.cos() + outer_cone_rad.cos()))
                }
                Light::Directional { irradiance, .. } => PI * scene_radius * scene_radius * luminance(*irradiance),
            };
            if phi > 0.0 && phi.is_finite() {
                entries.push(LightRef::Punctual(i as u32));
                power.push(phi);
            }
        }
        let env_lum = match &scene.environment_map {
            Some(m) => m.mean_luminance,
            None => luminance(scene.environment),
        };
        let env_phi = 4.0 * PI * PI * scene_radius * scene_radius * env_lum;
        if env_phi > 0.0 && env_phi.is_finite() {
            entries.push(LightRef::Environment);
            power.push(env_phi);
        }

        let total: f64 = power.iter().map(|&p| p as f64).sum();
        let pmf: Vec<f32> = power.iter().map(|&p| (p as f64 / total) as f32).collect();
        let mut cdf = Vec::with_capacity(pmf.len() + 1);
        let mut acc = 0.0f64;
        cdf.push(0.0f32);
        for &p in &power {
            acc += p as f64 / total;
            cdf.push(acc as f32);
        }
        if let Some(last) = cdf.last_mut() {
            *last = 1.0;
        }
        let triangle_lights = entries.iter().take_while(|e| matches!(e, LightRef::Triangle(_))).count();
        let mut environment_pmf = 0.0;
        for (e, &p) in entries.iter().zip(&pmf) {
            if let LightRef::Environment = e {
                environment_pmf = p;
            }
        }
        LightSampler { entries, pmf, cdf, triangle_lights, environment_pmf, scene_radius }
    }

    /// Number of lights in the distribution.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// The entries and their selection probabilities.
    pub fn entries(&self) -> impl Iterator<Item = (LightRef, f32)> + '_ {
        self.entries.iter().copied().zip(self.pmf.iter().copied())
    }

    /// Radius of the scene's bounding sphere (mm).
    pub fn scene_radius(&self) -> f32 {
        self.scene_radius
    }

    /// Pick an entry with probability ∝ power; returns (index, probability).
    pub fn select(&self, u: f32) -> Option<(usize, f32)> {
        if self.entries.is_empty() {
            return None;
        }
        if self.entries.len() == 1 {
            // What the search below returns for one entry, whatever u is (a common case: one
            // sun or one lamp), without it.
            let p = self.pmf[0];
            return if p > 0.0 { Some((0, p)) } else { None };
        }
        // Largest i with cdf[i] <= u, among entries with non-zero probability.
        let i = self.cdf.partition_point(|&c| c <= u).saturating_sub(1).min(self.entries.len() - 1);
        let p = self.pmf[i];
        if p > 0.0 { Some((i, p)) } else { None }
    }

    /// Whether [`sample`](Self::sample) with this `u_select` uses its 2-D point sample `u`
    /// (false for delta lights and when nothing is selected), so a caller may skip drawing it.
    pub fn uses_point_sample(&self, u_select: f32) -> bool {
        match self.select(u_select) {
            Some((i, _)) => !matches!(self.entries[i], LightRef::Punctual(_)),
            None => false,
        }
    }

    /// Density (selection × solid angle) with which `sample` would produce the direction from
    /// `from` to point `p_light` on emissive triangle `tri` (`n_light` its unit geometric
    /// normal). Zero when the triangle is not a light.
    pub fn pdf_triangle(&self, scene: &Scene, tri: u32, from: Vec3, p_light: Vec3, n_light: Vec3) -> f32 {
        let found = self.entries[..self.triangle_lights].binary_search_by_key(&tri, |e| match e {
            LightRef::Triangle(t) => *t,
            _ => u32::MAX, // not reached: the first `triangle_lights` entries are triangles
        });
        let pmf = found.map_or(0.0, |i| self.pmf[i]);
        if pmf == 0.0 {
            return 0.0;
        }
        let Some(v) = tri_vertices(scene, tri) else { return 0.0 };
        let (_, area) = tri_normal_area(&v);
        let d = p_light - from;
        let dist2 = d.length_squared();
        let cos_l = if dist2 > 0.0 { n_light.dot(d).abs() / dist2.sqrt() } else { 0.0 };
        let denom = area * cos_l;
        if denom > 0.0 && dist2.is_finite() {
            let p = pmf * dist2 / denom;
            if p.is_finite() { p } else { 0.0 }
        } else {
            0.0
        }
    }

    /// Density (selection × solid angle) with which the environment is sampled in world
    /// direction `d` (uniform over the sphere for a constant environment).
    #[inline]
    pub fn pdf_environment(&self, scene: &Scene, d: Vec3) -> f32 {
        match &scene.environment_map {
            Some(m) if self.environment_pmf > 0.0 => self.environment_pmf * m.pdf(d),
            Some(_) => 0.0,
            None => self.environment_pmf / (4.0 * PI),
        }
    }

    /// Sample a light as seen from surface point `p` (error bound `p_error`, unit geometric
    /// normal `n`, used to offset the shadow ray). `u_select` picks the light, `u` the point on
    /// it. `None` when nothing can be sampled or the sample carries no light.
    pub fn sample(&self, scene: &Scene, p: Vec3, p_error: Vec3, n: Vec3, u_select: f32, u: (f32, f32)) -> Option<LightSample> {
        let (i, pmf) = self.select(u_select)?;
        match self.entries[i] {
            LightRef::Triangle(tri) => {
                let v = tri_vertices(scene, tri)?;
                let (n_l, area) = tri_normal_area(&v);
                if !(area > 0.0) {
                    return None;
                }
                // Uniform point on the triangle: b0 = 1 − √u0, b1 = u1·√u0.
                let su = u.0.sqrt();
                let b1 = u.1 * su;
                let b2 = su * (1.0 - u.1);
                let (pl, pl_err) = surface_point(v[0], v[1], v[2], b1, b2);
                let d = pl - p;
                let dist2 = d.length_squared();
                if !(dist2 > 0.0) {
                    return None;
                }
                let dist = dist2.sqrt();
                let wi = d / dist;
                let cos_signed = n_l.dot(-wi);
                let mat = triangle_material(scene, tri);
                let le = emitted(scene, &mat, triangle_uv(scene, tri, b1, b2), cos_signed > 0.0);
                let cos_l = cos_signed.abs();
                if le.is_black() || !(cos_l > 0.0) {
                    return None;
                }
                let pdf = pmf * dist2 / (area * cos_l);
                if !pdf.is_finite() || !(pdf > 0.0) {
                    return None;
                }
                let shadow_ray = spawn_ray_to(p, p_error, n, pl, pl_err, n_l);
                Some(LightSample { wi, li: le, pdf, is_delta: false, shadow_ray })
            }
            LightRef::Punctual(li) => match scene.lights.get(li as usize)? {
                Light::Point { position, intensity } => {
                    let (wi, inv_r2) = towards(p, *position)?;
                    let li = Rgb(*intensity) * inv_r2;
                    Some(LightSample { wi, li, pdf: pmf, is_delta: true, shadow_ray: spawn_ray_to_point(p, p_error, n, *position) })
                }
                Light::Spot { position, direction, intensity, inner_cone_rad, outer_cone_rad } => {
                    let (wi, inv_r2) = towards(p, *position)?;
                    let axis = direction.normalize_or_zero();
                    let att = spot_attenuation(axis.dot(-wi), *inner_cone_rad, *outer_cone_rad);
                    if !(att > 0.0) {
                        return None;
                    }
                    let li = Rgb(*intensity) * inv_r2 * att;
                    Some(LightSample { wi, li, pdf: pmf, is_delta: true, shadow_ray: spawn_ray_to_point(p, p_error, n, *position) })
                }
                Light::Directional { direction, irradiance } => {
                    let wi = -direction.normalize_or_zero();
                    if wi == Vec3::ZERO {
                        return None;
                    }
                    Some(LightSample { wi, li: Rgb(*irradiance), pdf: pmf, is_delta: true, shadow_ray: spawn_ray(p, p_error, n, wi) })
                }
            },
            LightRef::Environment if scene.environment_map.is_some() => {
                let m = scene.environment_map.as_ref()?;
                let (wi, pdf_dir) = m.sample(u)?;
                let li = Rgb(m.eval(wi));
                if li.is_black() {
                    return None;
                }
                Some(LightSample { wi, li, pdf: pmf * pdf_dir, is_delta: false, shadow_ray: spawn_ray(p, p_error, n, wi) })
            }
            LightRef::Environment => {
                let wi = uniform_sphere(u);
                Some(LightSample { wi, li: Rgb(scene.environment), pdf: pmf / (4.0 * PI), is_delta: false, shadow_ray: spawn_ray(p, p_error, n, wi) })
            }
        }
    }
}

/// glTF KHR_lights_punctual spot attenuation for `cos_angle` to the spot axis.
pub fn spot_attenuation(cos_angle: f32, inner_cone_rad: f32, outer_cone_rad: f32) -> f32 {
    let cos_outer = outer_cone_rad.cos();
    let scale = 1.0 / (inner_cone_rad.cos() - cos_outer).max(1e-3);
    let a = ((cos_angle - cos_outer) * scale).clamp(0.0, 1.0);
    a * a
}

/// Unit direction from `p` to `q` and 1/|q − p|².
fn towards(p: Vec3, q: Vec3) -> Option<(Vec3, f32)> {
    let d = q - p;
    let r2 = d.length_squared();
    if !(r2 > 0.0) || !r2.is_finite() {
        return None;
    }
    Some((d / r2.sqrt(), 1.0 / r2))
}
