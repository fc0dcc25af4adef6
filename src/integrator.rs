//! Unidirectional path tracing with next-event estimation and multiple importance sampling
//! (Veach & Guibas 1995, power heuristic β = 2; structure of pbrt-v4's `PathIntegrator`, §13.4).
//!
//! - BSDF and surface lookups: [`crate::material`] (`Bsdf::at` per material: Lambertian or the
//!   glTF metallic-roughness BRDF; `Bsdf::light_contribution` and `Bsdf::sample` for the two
//!   strategies of MIS). This module is the path loop only.
//! - Alpha (glTF MASK / BLEND): a camera, BSDF or shadow ray that meets a surface where the
//!   material is absent continues through it (same depth, same MIS state); BLEND decides by a
//!   hash of ray and hit (deterministic). Only scenes with such materials pay for the test.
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

use crate::accel::{Accel, Hit};
use crate::color::Rgb;
use crate::film::PathSample;
use crate::lights::{LightRef, LightSampler};
use crate::material::{self, alpha_passes, emitted, triangle_material, triangle_uv, Bsdf, SurfaceHit};
use crate::ray::{spawn_ray, Ray};
use crate::sampler::PixelSampler;
use crate::settings::IntegratorConfig;
use crate::sampling::power_heuristic;
use crate::scene::Scene;

/// The path tracer for one scene (borrows the scene and its BVH).
pub struct Integrator<'a> {
    scene: &'a Scene,
    accel: &'a Accel,
    settings: IntegratorConfig,
    lights: LightSampler,
    /// Whether a BSDF-sampled ray can pick up any light at all (an emissive material or a
    /// non-black environment). Without, the BSDF ray at the last vertex is skipped: it could
    /// only add zero.
    any_emission: bool,
    /// Whether any material is alpha-masked or blended: only then do camera and shadow rays
    /// test for pass-through (otherwise the any-hit shadow query is exact).
    any_alpha: bool,
    /// Whether any light takes the 2-D point sample (an area light or the environment): with
    /// only point, spot and directional lights, `LightSampler::uses_point_sample` is false for
    /// every `u_select`, so the per-vertex call (≈ 20 instructions, out of line) is skipped.
    any_point_sampled: bool,
}

/// Most alpha pass-throughs followed along one ray (guards against pathological stacks).
const MAX_ALPHA_PASSES: u32 = 64;

/// Largest f32 below 1: sampler values are f64 in [0, 1) and must stay < 1 as f32.
const ONE_MINUS_EPS: f32 = 1.0 - f32::EPSILON / 2.0;

#[inline]
fn next_f32(s: &mut PixelSampler) -> f32 {
    (s.next_1d() as f32).clamp(0.0, ONE_MINUS_EPS)
}

#[inline]
fn next_2f32(s: &mut PixelSampler) -> (f32, f32) {
    let a = next_f32(s);
    (a, next_f32(s))
}

impl<'a> Integrator<'a> {
    /// Builds the light distribution once.
    pub fn new(scene: &'a Scene, accel: &'a Accel, settings: IntegratorConfig) -> Integrator<'a> {
        let any_emission = scene.has_environment() || scene.materials.iter().any(|m| m.is_emissive());
        let any_alpha = scene.materials.iter().any(|m| m.has_alpha());
        let lights = LightSampler::new(scene);
        let any_point_sampled = lights.entries().any(|(e, _)| !matches!(e, LightRef::Punctual(_)));
        Integrator { scene, accel, settings, lights, any_emission, any_alpha, any_point_sampled }
    }

    pub fn settings(&self) -> IntegratorConfig {
        self.settings
    }

    pub fn light_sampler(&self) -> &LightSampler {
        &self.lights
    }

    #[inline(always)]
    fn surface(&self, ray: &Ray, hit: &Hit) -> Option<SurfaceHit> {
        material::surface(self.scene, ray, hit)
    }

    /// The continuation of `ray` when it passes through an alpha surface at `hit`, else None
    /// (out of line: keeps the opaque path of `li` as compact as before).
    #[inline(never)]
    fn pass_through(&self, ray: &Ray, hit: &Hit, si: &SurfaceHit) -> Option<Ray> {
        let mat = triangle_material(self.scene, hit.triangle);
        if mat.has_alpha() && alpha_passes(self.scene, &mat, triangle_uv(self.scene, hit.triangle, hit.u, hit.v), ray, hit) {
            Some(spawn_ray(si.p, si.p_error, si.n_geo, ray.dir))
        } else {
            None
        }
    }

    /// Shadow-ray test honouring alpha (the any-hit query when no material has alpha).
    #[inline]
    fn occluded(&self, ray: &Ray) -> bool {
        if !self.any_alpha {
            return self.accel.occluded_inline(ray);
        }
        self.occluded_alpha(ray)
    }

    #[inline(never)]
    fn occluded_alpha(&self, ray: &Ray) -> bool {
        let mut r = *ray;
        for _ in 0..MAX_ALPHA_PASSES {
            let Some(hit) = self.accel.intersect(&r) else { return false };
            let mat = triangle_material(self.scene, hit.triangle);
            if !mat.has_alpha() {
                return true;
            }
            let uv = triangle_uv(self.scene, hit.triangle, hit.u, hit.v);
            if !alpha_passes(self.scene, &mat, uv, &r, &hit) {
                return true;
            }
            let Some(si) = self.surface(&r, &hit) else { return true };
            let o = spawn_ray(si.p, si.p_error, si.n_geo, r.dir).origin;
            r = Ray { origin: o, dir: r.dir, tmin: 0.0, tmax: r.tmax - hit.t };
            if !(r.tmax > 0.0) {
                return false;
            }
        }
        true
    }

    /// The distance along `ray` (in units of its direction's length) to the first surface the
    /// camera sees: alpha-masked texels it passes (as camera rays do, `pass_through`'s test)
    /// are skipped; `None` for a miss. The through-focus camera's depth probe (README
    /// "Diffraction, aberrations and aperture shape"). Blended surfaces count as seen where
    /// their coverage is ≥ 0.5 (the layer that carries most of the pixel's light sets the
    /// defocus) instead of the camera rays' hashed coin: that coin would give a blended pixel
    /// the front depth or the back one at random, and the probe is one ray for all the
    /// pixel's samples. Without alpha materials this is exactly `accel.intersect` (same bits).
    pub fn first_visible_distance(&self, ray: &Ray) -> Option<f32> {
        if !self.any_alpha {
            return self.accel.intersect(ray).map(|h| h.t);
        }
        first_visible_distance(self.scene, self.accel, ray)
    }

    /// Radiance along `ray` (a camera ray), plus the first-hit auxiliary data. Always inlined:
    /// the render loop's AVX2 copy (crate::render) then compiles the path loop for AVX2 too.
    #[inline(always)]
    pub fn li(&self, ray: &Ray, sampler: &mut PixelSampler) -> PathSample {
        self.li_from(ray, self.accel.intersect(ray), sampler)
    }

    /// [`li`](Self::li) given the camera ray's closest hit `first` (`accel.intersect(ray)`,
    /// traced ahead by the render loop for a batch of camera rays).
    #[inline(always)]
    pub fn li_from(&self, ray: &Ray, first: Option<Hit>, sampler: &mut PixelSampler) -> PathSample {
        let scene = self.scene;
        let mut first = Some(first);
        let mut l = Rgb::BLACK;
        let mut beta = Rgb::WHITE;
        let mut ray = *ray;
        let mut out = PathSample::miss([0.0; 3]);
        // Solid-angle density of the BSDF sample that produced `ray` (None for the camera ray).
        let mut prev_bsdf_pdf: Option<f32> = None;
        // Where the current path segment started (the last scattering vertex): alpha
        // pass-throughs move `ray.origin` on, but MIS densities are of the whole segment.
        let mut segment_origin = ray.origin;
        let mut depth = 0u32;
        let mut passes = 0u32;
        // Distance travelled through alpha pass-throughs before the first opaque hit.
        let mut pass_dist = 0.0f32;
        loop {
            let hit = match first.take() {
                Some(h) => h,
                None => self.accel.intersect(&ray),
            };
            let Some(hit) = hit else {
                if scene.environment_map.is_some() {
                    let env = Rgb(scene.environment_radiance(ray.dir));
                    let w = prev_bsdf_pdf.map_or(1.0, |pb| power_heuristic(pb, self.lights.pdf_environment(scene, ray.dir)));
                    l += beta * env * w;
                    break;
                }
                let env = Rgb(scene.environment);
                if !env.is_black() {
                    let w = prev_bsdf_pdf.map_or(1.0, |pb| power_heuristic(pb, self.lights.pdf_environment(scene, ray.dir)));
                    l += beta * env * w;
                }
                break;
            };
            let Some(si) = self.surface(&ray, &hit) else { break };
            if self.any_alpha && passes < MAX_ALPHA_PASSES {
                if let Some(next) = self.pass_through(&ray, &hit, &si) {
                    // Not there: continue the same ray (same depth, same MIS state).
                    passes += 1;
                    if depth == 0 {
                        pass_dist += hit.t * ray.dir.length();
                    }
                    ray = next;
                    continue;
                }
            }
            if depth == 0 {
                out.depth_mm = hit.t * ray.dir.length() + pass_dist;
                out.position = si.p;
                out.normal = si.n_shade;
            }
            let mat = triangle_material(scene, hit.triangle);
            if !(si.front || mat.two_sided) {
                break; // back face of a one-sided material: black
            }
            let uv = triangle_uv(scene, hit.triangle, hit.u, hit.v);
            let le = emitted(scene, &mat, uv, si.front);
            if !le.is_black() {
                let w = prev_bsdf_pdf.map_or(1.0, |pb| {
                    power_heuristic(pb, self.lights.pdf_triangle(scene, hit.triangle, segment_origin, si.p, si.n_front))
                });
                l += beta * le * w;
            }
            if depth >= self.settings.max_depth {
                break;
            }
            depth += 1;

            let bsdf = Bsdf::at(scene, &mat, &hit, uv, &si, ray.dir);

            // Fixed dimension order per bounce (light choice 1, light point 2, BSDF 2,
            // roulette 1); a dimension that this bounce does not use is skipped, not drawn,
            // so every other dimension keeps its value.
            let u_select = if self.lights.len() > 1 {
                next_f32(sampler)
            } else {
                sampler.skip(1);
                0.5
            };
            let u_light = if self.any_point_sampled && self.lights.uses_point_sample(u_select) {
                next_2f32(sampler)
            } else {
                sampler.skip(2);
                (0.5, 0.5)
            };

            // Next-event estimation.
            if let Some(ls) = self.lights.sample(scene, si.p, si.p_error, si.n_geo, u_select, u_light) {
                if let Some(c) = bsdf.light_contribution(beta, &si, &ls, |r| self.occluded(r)) {
                    l += c;
                }
            }

            // The last vertex's BSDF ray only matters for the emission it may find.
            if depth >= self.settings.max_depth && !self.any_emission {
                break;
            }

            // BSDF sampling.
            let u_bsdf = next_2f32(sampler);
            let u_rr = if depth >= self.settings.russian_roulette_depth {
                next_f32(sampler)
            } else {
                sampler.skip(1);
                0.0
            };
            let Some((wi, weight, pdf)) = bsdf.sample(&si, u_bsdf) else { break };
            beta *= weight;
            prev_bsdf_pdf = Some(pdf);
            if beta.is_black() {
                break;
            }
            ray = spawn_ray(si.p, si.p_error, si.n_geo, wi);
            segment_origin = ray.origin;

            if depth >= self.settings.russian_roulette_depth {
                let m = beta.max_component();
                if m < 1.0 {
                    let q = 1.0 - m;
                    if u_rr < q {
                        break;
                    }
                    beta /= m;
                }
            }
        }
        out.rgb = if l.is_finite() { l.0 } else { [0.0; 3] };
        if !out.depth_mm.is_finite() {
            out.depth_mm = f32::INFINITY;
        }
        out
    }
}

/// The render loop's per-sample call (crate::render::SampleLi): the camera ray in the BVH's
/// f32 precision (`pipeline::accel_ray`), then [`Integrator::li`], both inlined into the loop
/// and so into its AVX2 copy.
impl crate::render::SampleLi for Integrator<'_> {
    /// The camera ray in f32 and its closest hit.
    type First = (Ray, Option<Hit>);
    #[inline(always)]
    fn trace_first(&self, ray: &crate::camera::CameraRay) -> (Ray, Option<Hit>) {
        let r = crate::pipeline::accel_ray(ray);
        (r, self.accel.intersect_inline(&r))
    }
    #[inline(always)]
    fn shade(&self, _ray: &crate::camera::CameraRay, first: (Ray, Option<Hit>), sampler: &mut PixelSampler) -> PathSample {
        self.li_from(&first.0, first.1, sampler)
    }
}

/// [`Integrator::first_visible_distance`] for any scene and BVH (the sweep's ground truth
/// uses it without an integrator): the alpha walk, without the shortcut for scenes that have no
/// alpha materials (there it returns the closest hit's distance too, after one material lookup).
pub fn first_visible_distance(scene: &Scene, accel: &Accel, ray: &Ray) -> Option<f32> {
    use crate::scene::{texture, transformed_uv, AlphaMode};
    let mut r = *ray;
    let mut travelled = 0.0f32;
    for _ in 0..MAX_ALPHA_PASSES {
        let hit = accel.intersect(&r)?;
        let mat = triangle_material(scene, hit.triangle);
        let passes = match mat.alpha_mode {
            AlphaMode::Opaque => false,
            AlphaMode::Mask => alpha_passes(scene, &mat, triangle_uv(scene, hit.triangle, hit.u, hit.v), &r, &hit),
            AlphaMode::Blend => {
                // The coverage as material::alpha_passes reads it (factor × alpha texture).
                let mut a = mat.alpha;
                if let Some(tex) = mat.alpha_texture.and_then(|i| scene.textures.get(i as usize)) {
                    let uv = triangle_uv(scene, hit.triangle, hit.u, hit.v);
                    a *= texture::sample(tex, transformed_uv(&mat.transforms.base_color, uv))[0];
                }
                a < 0.5
            }
        };
        if !passes {
            return Some(travelled + hit.t);
        }
        let Some(si) = material::surface(scene, &r, &hit) else { return Some(travelled + hit.t) };
        let o = spawn_ray(si.p, si.p_error, si.n_geo, r.dir).origin;
        // The spawn point's offset (a few ulps of the hit point) is left out of the distance.
        travelled += hit.t;
        r = Ray { origin: o, dir: r.dir, tmin: 0.0, tmax: r.tmax - hit.t };
        if !(r.tmax > 0.0) {
            return None;
        }
    }
    Some(travelled)
}
