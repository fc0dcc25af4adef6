//! Unidirectional path tracing with next-event estimation and multiple importance sampling
//! (Veach & Guibas 1995, power heuristic β = 2; structure of pbrt-v4's `PathIntegrator`, §13.4).
//!
//! - BSDF: Lambertian, reflectance = base colour × base-colour texture; f = ρ/π. Directions are
//!   sampled cosine-weighted about the shading normal (p = cos θ/π, so f·cos/p = ρ).
//! - Lights: [`crate::lights::LightSampler`]. Area lights (emissive triangles) and the constant
//!   environment are combined by MIS of light sampling and BSDF sampling; point, spot and
//!   directional lights are delta lights, reached by light sampling only.
//! - Depth: `max_depth` counts scattering vertices. 0 = only emission seen directly by camera
//!   rays; 1 = direct lighting (emission seen directly + one light connection at the first hit,
//!   both strategies of MIS); n = paths of up to n bounces.
//! - Russian roulette once `russian_roulette_depth` bounces are done: continue with probability
//!   min(1, max channel of the throughput).
//! - One-sided materials (`two_sided == false`) reflect and emit only on their front face (the
//!   side of (v1 − v0) × (v2 − v0)); their back face is black (as Mitsuba's one-sided diffuse
//!   and area emitter). Light is reflected only on the side the ray arrives from (geometric
//!   normal test against shading-normal light leaks).
//! - Random numbers come only from the `PixelSampler`, six dimensions per bounce in a fixed
//!   order (light choice 1, light point 2, BSDF 2, roulette 1), so renders are deterministic.
//! - Nothing non-finite leaves `li`: divisions are guarded and a non-finite estimate becomes 0.

use crate::accel::{offset_ray_origin, surface_point, Accel, Hit, Ray};
use crate::film::PathSample;
use crate::lights::{emitted, triangle_material, triangle_uv, LightSampler};
use crate::sampler::PixelSampler;
use crate::scene::{texture, Scene};
use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, PI};

/// Path-tracing settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IntegratorSettings {
    /// Maximum number of scattering vertices (1 = direct lighting only).
    pub max_depth: u32,
    /// Bounces before Russian roulette starts.
    pub russian_roulette_depth: u32,
}

impl Default for IntegratorSettings {
    fn default() -> Self {
        IntegratorSettings { max_depth: 8, russian_roulette_depth: 3 }
    }
}

/// The path tracer for one scene (borrows the scene and its BVH).
pub struct Integrator<'a> {
    scene: &'a Scene,
    accel: &'a Accel,
    settings: IntegratorSettings,
    lights: LightSampler,
    /// Whether a BSDF-sampled ray can pick up any light at all (an emissive material or a
    /// non-black environment). Without, the BSDF ray at the last vertex is skipped: it could
    /// only add zero.
    any_emission: bool,
}

/// Geometry and shading frame at a hit.
struct SurfaceHit {
    p: Vec3,
    p_error: Vec3,
    /// Unit geometric normal, oriented towards the side the ray came from.
    n_geo: Vec3,
    /// Unit shading normal, same hemisphere as `n_geo`.
    n_shade: Vec3,
    /// Unit geometric normal of the front face ((v1 − v0) × (v2 − v0)).
    n_front: Vec3,
    /// The ray arrived at the front face.
    front: bool,
}

/// Largest f32 below 1: sampler values are f64 in [0, 1) and must stay < 1 as f32.
const ONE_MINUS_EPS: f32 = 1.0 - f32::EPSILON / 2.0;

fn next_f32(s: &mut PixelSampler) -> f32 {
    (s.next_1d() as f32).clamp(0.0, ONE_MINUS_EPS)
}

fn next_2f32(s: &mut PixelSampler) -> (f32, f32) {
    let a = next_f32(s);
    (a, next_f32(s))
}

/// Power heuristic (β = 2) weight of strategy `a` against `b`.
fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 && (a2 + b2).is_finite() {
        a2 / (a2 + b2)
    } else if a.is_infinite() {
        1.0
    } else {
        0.0
    }
}

/// An orthonormal basis around unit `n` (Duff et al. 2017, "Building an Orthonormal Basis,
/// Revisited").
fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), Vec3::new(b, sign + n.y * n.y * a, -n.y))
}

/// (sin x, cos x) for |x| ≤ π/4 by Taylor polynomials through x⁹ and x¹⁰: the first omitted
/// terms, x¹¹/11! ≤ 1.8e-9 and x¹²/12! ≤ 1.1e-10, are far below f32 rounding (6e-8). Cheaper
/// than libm's sincosf in the per-bounce direction sampling.
#[inline]
fn sin_cos_quarter(x: f32) -> (f32, f32) {
    let x2 = x * x;
    let s = x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362_880.0)))));
    let c = 1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40_320.0 + x2 * (-1.0 / 3_628_800.0)))));
    (s, c)
}

/// Cosine-weighted direction about unit `n` (Malley's method with the concentric disk map).
fn cosine_hemisphere(n: Vec3, u: (f32, f32)) -> Vec3 {
    let (ox, oy) = (2.0 * u.0 - 1.0, 2.0 * u.1 - 1.0);
    let (dx, dy) = if ox == 0.0 && oy == 0.0 {
        (0.0, 0.0)
    } else if ox.abs() > oy.abs() {
        let (s, c) = sin_cos_quarter(PI / 4.0 * (oy / ox));
        (ox * c, ox * s)
    } else {
        // θ = π/2 − x: cos θ = sin x, sin θ = cos x.
        let (s, c) = sin_cos_quarter(PI / 4.0 * (ox / oy));
        (oy * s, oy * c)
    };
    let z = (1.0 - dx * dx - dy * dy).max(0.0).sqrt();
    let (t, b) = basis(n);
    (dx * t + dy * b + z * n).normalize_or_zero()
}

fn add_scaled(acc: &mut [f32; 3], beta: [f32; 3], c: [f32; 3], w: f32) {
    for k in 0..3 {
        acc[k] += beta[k] * c[k] * w;
    }
}

impl<'a> Integrator<'a> {
    /// Builds the light distribution once.
    pub fn new(scene: &'a Scene, accel: &'a Accel, settings: IntegratorSettings) -> Integrator<'a> {
        let any_emission = scene.environment != [0.0; 3] || scene.materials.iter().any(|m| m.is_emissive());
        Integrator { scene, accel, settings, lights: LightSampler::new(scene), any_emission }
    }

    pub fn settings(&self) -> IntegratorSettings {
        self.settings
    }

    pub fn light_sampler(&self) -> &LightSampler {
        &self.lights
    }

    #[inline]
    fn surface(&self, ray: &Ray, hit: &Hit) -> Option<SurfaceHit> {
        let s = self.scene;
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

    /// Radiance along `ray` (a camera ray), plus the first-hit auxiliary data.
    pub fn li(&self, ray: &Ray, sampler: &mut PixelSampler) -> PathSample {
        let scene = self.scene;
        let mut l = [0.0f32; 3];
        let mut beta = [1.0f32; 3];
        let mut ray = *ray;
        let mut out = PathSample::miss([0.0; 3]);
        // Solid-angle density of the BSDF sample that produced `ray` (None for the camera ray).
        let mut prev_bsdf_pdf: Option<f32> = None;
        let mut depth = 0u32;
        loop {
            let Some(hit) = self.accel.intersect(&ray) else {
                let env = scene.environment;
                if env != [0.0; 3] {
                    let w = prev_bsdf_pdf.map_or(1.0, |pb| power_heuristic(pb, self.lights.pdf_environment()));
                    add_scaled(&mut l, beta, env, w);
                }
                break;
            };
            let Some(si) = self.surface(&ray, &hit) else { break };
            if depth == 0 {
                out.depth_mm = hit.t * ray.dir.length();
                out.position = si.p;
                out.normal = si.n_shade;
            }
            let mat = triangle_material(scene, hit.triangle);
            if !(si.front || mat.two_sided) {
                break; // back face of a one-sided material: black
            }
            let uv = triangle_uv(scene, hit.triangle, hit.u, hit.v);
            let le = emitted(scene, &mat, uv, si.front);
            if le != [0.0; 3] {
                let w = prev_bsdf_pdf.map_or(1.0, |pb| {
                    power_heuristic(pb, self.lights.pdf_triangle(scene, hit.triangle, ray.origin, si.p, si.n_front))
                });
                add_scaled(&mut l, beta, le, w);
            }
            if depth >= self.settings.max_depth {
                break;
            }
            depth += 1;

            let mut albedo = mat.base_color;
            if let Some(tex) = mat.base_color_texture.and_then(|i| scene.textures.get(i as usize)) {
                let c = texture::sample(tex, uv);
                for k in 0..3 {
                    albedo[k] *= c[k];
                }
            }

            // Fixed dimension order per bounce (light choice 1, light point 2, BSDF 2,
            // roulette 1); a dimension that this bounce does not use is skipped, not drawn,
            // so every other dimension keeps its value.
            let u_select = if self.lights.len() > 1 {
                next_f32(sampler)
            } else {
                sampler.skip(1);
                0.5
            };
            let u_light = if self.lights.uses_point_sample(u_select) {
                next_2f32(sampler)
            } else {
                sampler.skip(2);
                (0.5, 0.5)
            };

            // Next-event estimation.
            if let Some(ls) = self.lights.sample(scene, si.p, si.p_error, si.n_geo, u_select, u_light) {
                let cos_s = si.n_shade.dot(ls.wi);
                if si.n_geo.dot(ls.wi) > 0.0 && cos_s > 0.0 && ls.pdf > 0.0 && !self.accel.occluded(&ls.shadow_ray) {
                    let w = if ls.is_delta { 1.0 } else { power_heuristic(ls.pdf, cos_s * FRAC_1_PI) };
                    let s = FRAC_1_PI * cos_s * w / ls.pdf;
                    for k in 0..3 {
                        l[k] += beta[k] * albedo[k] * ls.li[k] * s;
                    }
                }
            }

            // The last vertex's BSDF ray only matters for the emission it may find.
            if depth >= self.settings.max_depth && !self.any_emission {
                break;
            }

            // BSDF sampling (cosine-weighted): f·cos/p = albedo.
            let u_bsdf = next_2f32(sampler);
            let u_rr = if depth >= self.settings.russian_roulette_depth {
                next_f32(sampler)
            } else {
                sampler.skip(1);
                0.0
            };
            let wi = cosine_hemisphere(si.n_shade, u_bsdf);
            let cos_s = si.n_shade.dot(wi);
            if !(si.n_geo.dot(wi) > 0.0 && cos_s > 0.0) {
                break;
            }
            for k in 0..3 {
                beta[k] *= albedo[k];
            }
            if beta == [0.0; 3] {
                break;
            }
            prev_bsdf_pdf = Some(cos_s * FRAC_1_PI);
            ray = Ray::new(offset_ray_origin(si.p, si.p_error, si.n_geo, wi), wi);

            if depth >= self.settings.russian_roulette_depth {
                let m = beta[0].max(beta[1]).max(beta[2]);
                if m < 1.0 {
                    let q = 1.0 - m;
                    if u_rr < q {
                        break;
                    }
                    for b in beta.iter_mut() {
                        *b /= m;
                    }
                }
            }
        }
        out.rgb = if l.iter().all(|c| c.is_finite()) { l } else { [0.0; 3] };
        if !out.depth_mm.is_finite() {
            out.depth_mm = f32::INFINITY;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The polynomial agrees with libm's sinf/cosf to a few f32 ulp on the reduced range.
    #[test]
    fn sin_cos_polynomial_matches_libm() {
        for i in 0..=10_000 {
            let x = PI / 4.0 * (i as f32 / 5000.0 - 1.0);
            let (s, c) = sin_cos_quarter(x);
            assert!((s - x.sin()).abs() <= 4.0 * f32::EPSILON * x.sin().abs().max(1e-30), "sin({x})");
            assert!((c - x.cos()).abs() <= 4.0 * f32::EPSILON, "cos({x})");
        }
    }
}
