//! Ray/scene intersection: an uncompressed eight-wide BVH traversed nearest-first by our own loop
//! ([`bvh8`]). The default build (`build`) collapses `obvhs`'s PLOC + reinsertion BVH2s
//! straight into it, in chunks (peak memory, README "Speed"). [`Accel::build_for_comparison`]
//! (and the pre-splitting `Slow` preset) build the previous way: obvhs's compressed wide BVH
//! (CWBVH, Ylitie, Karras & Laine, "Efficient Incoherent Ray Traversal on GPUs Through
//! Compressed Wide BVHs", HPG 2017) decoded into the same layout, with the CWBVH traversal
//! ([`Traversal::Cwbvh`]) kept so tests and benches compare both on the same tree.
//!
//! This is the ONLY module that imports `obvhs`. Why our own traversal instead of
//! `CwBvh::ray_traverse`:
//! - obvhs's node test clamps the entry distance to a fixed `1e-4` instead of `ray.tmin` and
//!   replaces zero direction components by `±1/f32::EPSILON`; both break scenes at micrometre
//!   scale (the project renders from 1e-3 mm to 1e7 mm). We use `ray.tmin`, a huge-but-finite
//!   inverse direction, and widen the slab exit by `1 + 2γ₃` (pbrt-v4 §6.8.2) so rounding never
//!   culls a box the ray touches.
//! - Speed: an 8-wide AVX2 node test (all eight quantised children at once) chosen at run time,
//!   with a portable scalar fallback; triangle data is stored leaf by leaf in BVH order as
//!   structure of arrays ([`leaf`]), with a four-lane pre-test of each leaf before the exact
//!   scalar test, and the next children are prefetched.
//! - Scenes of at most 16 triangles (the card scenes) skip the tree: all triangles in one
//!   eight-lane test ([`tiny`]), the same answers bit for bit.
//!
//! Packets of up to 64 coherent rays (camera rays of a pixel tile) go through [`packet`]'s
//! interval-bounds traversal of the same tree: `Accel::intersect_packet` / `occluded_packet`.
//!
//! Triangle test: Möller–Trumbore ("Fast, Minimum Storage Ray/Triangle Intersection", 1997),
//! double-sided, inclusive edges (u ≥ 0, v ≥ 0, u + v ≤ 1, so a ray through a shared edge hits
//! at least one of the two triangles), returning barycentrics. A hit is rejected when `t` is
//! within a conservative bound of the test's own rounding error (the same idea as pbrt-v4's
//! watertight test, §6.8.4): together with [`crate::ray::offset_ray_origin`] this is what prevents
//! self-intersection at every scene scale, without a scene-tuned epsilon.
//!
//! Barycentric convention: a hit at `(u, v)` is the point `(1 − u − v)·p0 + u·p1 + v·p2`.

use crate::error::{Error, Result};
use crate::ray::gamma;
/// The ray type the queries take (its home and the spawning helpers are in [`crate::ray`]).
pub use crate::ray::Ray;
use crate::scene::Scene;
use glam::{Vec3, Vec3A};
use obvhs::cwbvh::node::CwBvhNode;
use obvhs::cwbvh::CwBvh;
use obvhs::BvhBuildParams;

mod build;
mod bvh8;
mod lanes;
mod leaf;
mod packet;
mod tiny;

/// The closest (or any) hit: ray parameter, triangle index in the scene's numbering and the
/// barycentrics of the hit point (`p = (1 − u − v)·p0 + u·p1 + v·p2`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub triangle: u32,
    pub u: f32,
    pub v: f32,
}

/// BVH build presets (obvhs's, from fastest build to best trees).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BuildQuality {
    Fastest,
    Fast,
    #[default]
    Medium,
    /// Pre-splits large triangles (a triangle may then sit in several leaves).
    Slow,
}

impl BuildQuality {
    fn params(self) -> BvhBuildParams {
        match self {
            BuildQuality::Fastest => BvhBuildParams::fastest_build(),
            BuildQuality::Fast => BvhBuildParams::fast_build(),
            BuildQuality::Medium => BvhBuildParams::medium_build(),
            BuildQuality::Slow => BvhBuildParams::slow_build(),
        }
    }
}

/// Triangle in intersection layout: base vertex and the two edges from it (what the scalar test
/// takes; stored as leaf-ordered SoA in [`leaf::LeafTris`]).
#[derive(Clone, Copy, Debug)]
struct TriData {
    v0: Vec3A,
    e1: Vec3A,
    e2: Vec3A,
}

impl TriData {
    fn new(p0: Vec3, p1: Vec3, p2: Vec3) -> TriData {
        TriData { v0: p0.into(), e1: (p1 - p0).into(), e2: (p2 - p0).into() }
    }
}

/// Slab exit widening so that rounding in the box test never culls a touched box.
const SLAB_WIDEN: f32 = 1.0 + 2.0 * gamma(3);

#[inline(always)]
fn l1(v: Vec3A) -> f32 {
    v.abs().element_sum()
}

/// Möller–Trumbore, double-sided, inclusive edges. Returns `(t, u, v)`.
///
/// After the range test the hit is rejected if `t` lies within the rounding-error bound of
/// its own computation: t = (e2 · (s × e1)) / (e1 · (d × e2)) with s = o − v0; each factor is
/// a short chain of products and sums, so |Δt| ≤ γ₁₂·(|s|₁ + |t|·|d|₁)·|e1|₁·|e2|₁ / |det|
/// (the first term from the numerator, the second from the determinant; γ₁₂ covers both
/// chains with margin). A ray leaving a surface therefore cannot re-hit it at a t that is
/// pure rounding noise.
#[inline(always)]
fn intersect_tri(tri: &TriData, o: Vec3A, d: Vec3A, tmin: f32, tmax: f32) -> Option<(f32, f32, f32)> {
    let pvec = d.cross(tri.e2);
    let det = tri.e1.dot(pvec);
    if det == 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - tri.v0;
    let u = s.dot(pvec) * inv;
    // Negated comparisons also reject NaN.
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(tri.e1);
    let v = d.dot(q) * inv;
    if !(v >= 0.0 && u + v <= 1.0) {
        return None;
    }
    let t = tri.e2.dot(q) * inv;
    if !(t >= tmin && t < tmax) {
        return None;
    }
    let t_err = gamma(12) * (l1(s) + t * l1(d)) * l1(tri.e1) * l1(tri.e2) * inv.abs();
    if t <= t_err {
        return None;
    }
    Some((t, u, v))
}

/// Per-ray constants of the node test.
#[derive(Clone, Copy)]
struct RayPre {
    o: Vec3A,
    d: Vec3A,
    inv: [f32; 3],
    neg: [bool; 3],
    oct_inv4: u32,
    tmin: f32,
}

/// 1/x limited to ±1e20, with the sign that `x < 0` gives (so -0.0 counts as positive, as the
/// octant does): a finite stand-in for ∞ that cannot make ∞ − ∞ in the slab test.
#[inline(always)]
fn safe_inv(x: f32) -> f32 {
    const BIG: f32 = 1e20;
    // Without branches (a direction's signs are random on diffuse bounces: the three sign
    // branches mispredicted 1.2 times per incoherent ray, callgrind's branch simulation); the
    // same values: 1/x of either sign clamped on its own side, BIG for ±0 (and NaN).
    let inv = (1.0 / x).clamp(-BIG, BIG);
    #[allow(clippy::double_comparisons)] // not `x != 0.0`: NaN must give BIG, as before
    if x < 0.0 || x > 0.0 {
        inv
    } else {
        BIG
    }
}

impl RayPre {
    #[inline(always)]
    fn new(r: &Ray) -> RayPre {
        let d = r.dir;
        // Octant bits as the CWBVH child ordering expects them (inverted sign per axis,
        // replicated into the four bytes).
        let oct_inv4 = (if d.x < 0.0 { 0 } else { 0x0404_0404 })
            | (if d.y < 0.0 { 0 } else { 0x0202_0202 })
            | (if d.z < 0.0 { 0 } else { 0x0101_0101 });
        RayPre {
            o: r.origin.into(),
            d: d.into(),
            inv: [safe_inv(d.x), safe_inv(d.y), safe_inv(d.z)],
            neg: [d.x < 0.0, d.y < 0.0, d.z < 0.0],
            oct_inv4,
            tmin: r.tmin.max(0.0),
        }
    }
}

/// Node extent (power of two per axis) from its stored exponents.
#[inline(always)]
fn node_extent(n: &CwBvhNode) -> [f32; 3] {
    [
        f32::from_bits((n.e[0] as u32) << 23),
        f32::from_bits((n.e[1] as u32) << 23),
        f32::from_bits((n.e[2] as u32) << 23),
    ]
}

/// Per-axis (entry, exit) plane arrays for this ray's octant.
#[inline(always)]
fn axis_planes<'a>(n: &'a CwBvhNode, r: &RayPre) -> [(&'a [u8; 8], &'a [u8; 8]); 3] {
    let pick = |neg: bool, lo: &'a [u8; 8], hi: &'a [u8; 8]| if neg { (hi, lo) } else { (lo, hi) };
    [
        pick(r.neg[0], &n.child_min_x, &n.child_max_x),
        pick(r.neg[1], &n.child_min_y, &n.child_max_y),
        pick(r.neg[2], &n.child_min_z, &n.child_max_z),
    ]
}

/// Scale/offset that map quantised plane q to ray parameter t = q·a + b.
#[inline(always)]
fn node_ray_affine(n: &CwBvhNode, r: &RayPre) -> ([f32; 3], [f32; 3]) {
    let e = node_extent(n);
    let p = [n.p.x, n.p.y, n.p.z];
    let o = [r.o.x, r.o.y, r.o.z];
    let mut a = [0.0; 3];
    let mut b = [0.0; 3];
    for k in 0..3 {
        a[k] = e[k] * r.inv[k];
        b[k] = (p[k] - o[k]) * r.inv[k];
    }
    (a, b)
}

/// Which of the eight children the ray segment `[tmin, tmax]` touches (bit c = child slot c).
#[inline(always)]
fn child_mask_scalar(n: &CwBvhNode, r: &RayPre, tmax: f32) -> u32 {
    let (a, b) = node_ray_affine(n, r);
    let planes = axis_planes(n, r);
    let mut mask = 0u32;
    for c in 0..8 {
        let mut t0 = r.tmin;
        let mut t1 = tmax;
        for k in 0..3 {
            let lo = planes[k].0[c] as f32 * a[k] + b[k];
            let hi = (planes[k].1[c] as f32 * a[k] + b[k]) * SLAB_WIDEN;
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
        if t0 <= t1 {
            mask |= 1 << c;
        }
    }
    mask
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn child_mask_avx2(n: &CwBvhNode, r: &RayPre, tmax: f32) -> u32 {
    use std::arch::x86_64::*;
    let (a, b) = node_ray_affine(n, r);
    let planes = axis_planes(n, r);
    // SAFETY: each plane array is 8 bytes, exactly what _mm_loadl_epi64 reads.
    let load = |q: &[u8; 8]| unsafe {
        _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(q.as_ptr() as *const __m128i)))
    };
    let mut t0 = _mm256_set1_ps(r.tmin);
    let mut t1 = _mm256_set1_ps(tmax);
    let widen = _mm256_set1_ps(SLAB_WIDEN);
    for k in 0..3 {
        let ak = _mm256_set1_ps(a[k]);
        let bk = _mm256_set1_ps(b[k]);
        let lo = _mm256_fmadd_ps(load(planes[k].0), ak, bk);
        let hi = _mm256_mul_ps(_mm256_fmadd_ps(load(planes[k].1), ak, bk), widen);
        t0 = _mm256_max_ps(t0, lo);
        t1 = _mm256_min_ps(t1, hi);
    }
    _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t0, t1)) as u32
}

/// Expand an 8-bit child hit mask into the CWBVH traversal hit mask: internal children go to
/// bits 24..32 at their traversal-priority position, leaf triangles to bits 0..24 (unary count
/// shifted by the leaf's triangle offset).
#[inline(always)]
fn expand_hits(n: &CwBvhNode, mut mask8: u32, oct_inv4: u32) -> u32 {
    let (child_bits8, bit_index8) = n.get_child_and_index_bits(oct_inv4);
    let mut hits = 0u32;
    while mask8 != 0 {
        let c = mask8.trailing_zeros();
        mask8 &= mask8 - 1;
        let bits = ((child_bits8 >> (c * 8)) & 0xff) as u32;
        let idx = ((bit_index8 >> (c * 8)) & 0xff) as u32;
        hits |= bits << idx;
    }
    hits
}

/// Which node test a traversal uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum NodeTest {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
}

/// Which node layout and loop answer queries (both walk the same tree and leaves).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Traversal {
    /// Uncompressed eight-wide nodes, nearest-first ([`bvh8`]): the default.
    #[default]
    Bvh8,
    /// obvhs's compressed nodes, octant order (the traversal before it); needs
    /// [`Accel::build_for_comparison`].
    Cwbvh,
}

const STACK_SIZE: usize = 64;

/// The acceleration structure for one scene.
pub struct Accel {
    /// The compressed tree; dropped after decoding unless built for comparison.
    bvh: Option<CwBvh>,
    /// The decoded tree (empty for an empty scene).
    nodes: Vec<bvh8::Node8>,
    traversal: Traversal,
    /// Triangle data leaf by leaf in BVH order, and the BVH order → scene id map
    /// (`tris.get(i)` is scene triangle `tris.scene_id(i)`).
    tris: leaf::LeafTris,
    /// Every triangle in eight-lane blocks when the scene has at most
    /// [`tiny::MAX_TRIANGLES`] (queried without the tree, see [`tiny`]).
    tiny: Option<tiny::TinyTris>,
    node_test: NodeTest,
    triangle_count: usize,
    dropped: DroppedTriangles,
}

/// Triangles left out of the BVH because no ray can hit them differently (load report).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct DroppedTriangles {
    /// Zero area (collinear or repeated vertices): Möller–Trumbore's determinant is 0 for every
    /// ray, so they were never hit.
    pub degenerate: usize,
    /// Exact duplicates (same three vertex positions, same winding) of an earlier triangle; the
    /// earliest one is kept. Coincident copies made the build ~100x slower (README).
    pub duplicate: usize,
}

/// Hasher for the duplicate-triangle set: the keys are vertex-position bits (not chosen by an
/// adversary who could only slow the build down), so a multiply-rotate mix per 32-bit word
/// replaces std's SipHash, which cost 0.87 G instructions of the heavy scene's 3.6 G build
/// (callgrind, README "Speed"). Which triangles are kept does not depend on the hasher.
#[derive(Default)]
struct KeyHasher(u64);

impl KeyHasher {
    #[inline]
    fn mix(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
}

impl std::hash::Hasher for KeyHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for c in bytes.chunks(4) {
            let mut w = [0u8; 4];
            w[..c.len()].copy_from_slice(c);
            self.write_u32(u32::from_le_bytes(w));
        }
    }
    #[inline]
    fn write_u32(&mut self, x: u32) {
        self.mix(x as u64);
    }
    #[inline]
    fn write_usize(&mut self, x: usize) {
        self.mix(x as u64);
    }
    #[inline]
    fn finish(&self) -> u64 {
        // Final avalanche so hashbrown's top-7-bit tags vary too.
        let mut z = self.0;
        z = (z ^ (z >> 33)).wrapping_mul(0xff51_afd7_ed55_8ccd);
        z ^ (z >> 33)
    }
}

/// Which triangles go into the BVH: all but zero-area ones and exact duplicates (same positions
/// in the same cyclic order, i.e. the same winding; a flipped copy is kept). Deterministic:
/// the first of a set of duplicates (lowest scene index) is kept.
///
/// The duplicate set is an open-addressing table of 8-byte entries (32 hash bits, triangle
/// number; linear probing, load ≤ 2/3) whose keys are re-read from the scene on a tag match:
/// 13 bytes per triangle at 1e7 triangles, where a `HashSet` of the 36-byte keys took 62
/// (hashbrown rounds to a power of two of 37-byte buckets), then the largest item of the peak
/// before the tree exists (README "Speed", memory budget).
fn kept_triangles(scene: &Scene) -> (Vec<u32>, DroppedTriangles) {
    use std::hash::{Hash, Hasher};
    let mut dropped = DroppedTriangles::default();
    let n = scene.triangles.len();
    let key = |i: usize| {
        let p = scene.triangles[i].v.map(|v| scene.positions[v as usize]);
        let bits = p.map(|q| [q.x.to_bits(), q.y.to_bits(), q.z.to_bits()]);
        // Canonical cyclic rotation (smallest vertex first) keeps the winding.
        let r = (0..3).min_by_key(|&k| bits[k]).unwrap_or(0);
        [bits[r], bits[(r + 1) % 3], bits[(r + 2) % 3]]
    };
    const EMPTY: u64 = u64::MAX;
    let cap = (n + n / 2).next_power_of_two().max(16);
    let mask = cap - 1;
    let mut table = vec![EMPTY; cap];
    let mut kept = Vec::with_capacity(n);
    for (i, t) in scene.triangles.iter().enumerate() {
        let p = t.v.map(|v| scene.positions[v as usize]);
        // The edges as the intersection test stores them (f32), crossed exactly in f64.
        let (e1, e2) = ((p[1] - p[0]).as_dvec3(), (p[2] - p[0]).as_dvec3());
        if e1.cross(e2) == glam::DVec3::ZERO {
            dropped.degenerate += 1;
            continue;
        }
        let k = key(i);
        let mut h = KeyHasher::default();
        k.hash(&mut h);
        let h = h.finish();
        let tag = h >> 32;
        let mut slot = h as usize & mask;
        loop {
            let e = table[slot];
            if e == EMPTY {
                // i < MAX_TRIANGLES < u32::MAX, so an entry is never EMPTY.
                table[slot] = (tag << 32) | i as u64;
                kept.push(i as u32);
                break;
            }
            if e >> 32 == tag && key((e & 0xffff_ffff) as usize) == k {
                dropped.duplicate += 1;
                break;
            }
            slot = (slot + 1) & mask;
        }
    }
    (kept, dropped)
}

impl std::fmt::Debug for Accel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Accel")
            .field("triangles", &self.triangle_count)
            .field("nodes", &self.nodes.len())
            .field("traversal", &self.traversal)
            .field("node_test", &self.node_test)
            .finish()
    }
}

/// Largest vertex coordinate magnitude (mm) the BVH accepts. obvhs's builder computes
/// bounding-box extents in f32 and quantises child boxes against them; three triangles spread
/// over ±3e19 mm still build, ±1e20 mm panics inside obvhs (`bvh2_to_cwbvh.rs:369`; measured
/// with obvhs 0.4.0 on this project's build, see README "Hostile inputs and limits"). 1e15 mm
/// (a thousand times beyond the solar system) keeps four orders of magnitude below that, and the
/// renderer's working range (1e-3 mm to 1e7 mm) far inside it. Loaders check it per file so the
/// error names the file and mesh; this module checks it again for scenes built by hand.
pub(crate) const MAX_COORD_MM: f64 = 1e15;

/// Check the scene's triangle indices and vertex positions (user input: no panics later).
fn validate_scene(scene: &Scene) -> Result<()> {
    for (i, p) in scene.positions.iter().enumerate() {
        if !p.is_finite() {
            return Err(Error::invalid(format!("scene.positions[{i}]"), format!("{p:?}"), "vertex position must be finite"));
        }
        if p.abs().max_element() as f64 > MAX_COORD_MM {
            return Err(Error::invalid(
                format!("scene.positions[{i}]"),
                format!("{p:?}"),
                format!("vertex coordinates must lie within ±{MAX_COORD_MM:e} mm (beyond that the BVH's extents are not representable)"),
            ));
        }
    }
    let n = scene.positions.len();
    for (i, t) in scene.triangles.iter().enumerate() {
        if t.v.iter().any(|&v| v as usize >= n) {
            return Err(Error::invalid(
                format!("scene.triangles[{i}].v"),
                format!("{:?}", t.v),
                format!("vertex index out of range (scene has {n} positions)"),
            ));
        }
    }
    Ok(())
}

fn tri_data(scene: &Scene, i: usize) -> TriData {
    let t = &scene.triangles[i];
    TriData::new(scene.positions[t.v[0] as usize], scene.positions[t.v[1] as usize], scene.positions[t.v[2] as usize])
}

/// A triangle's bounding box as the builder reads it: 24 bytes instead of the 48 of obvhs's
/// `Triangle` (three `Vec3A`), the only per-triangle input obvhs's PLOC builder needs.
struct TriBox {
    lo: [f32; 3],
    hi: [f32; 3],
}

impl obvhs::Boundable for TriBox {
    #[inline]
    fn aabb(&self) -> obvhs::aabb::Aabb {
        obvhs::aabb::Aabb::new(Vec3A::from(self.lo), Vec3A::from(self.hi))
    }
}

/// obvhs's CWBVH over the scene triangles `kept` (the result's primitive ids index `kept`).
///
/// Why not `obvhs::cwbvh::builder::build_cwbvh_from_tris`: it needs every triangle as three
/// `Vec3A` (48 bytes each) for the whole build and keeps its BVH2 (64 bytes per triangle) alive
/// until it returns. Without pre-splitting (every preset but `Slow`) the builder only reads each
/// triangle's box, so this runs the same steps (PLOC, reinsertion, BVH2 → CWBVH, the same
/// parameters in the same order) on 24-byte boxes that are dropped as soon as PLOC has consumed
/// them, and drops the BVH2 as soon as it is converted. The boxes are computed exactly as
/// obvhs's `Triangle::aabb` does (`Aabb::from_points` over the three vertices, `Vec3A` min/max),
/// so the tree is bit for bit the one the helper builds (`.ci/image_hashes.sh` renders agree).
/// `Slow` (pre-split triangles need the vertices) still goes through the helper.
fn build_cwbvh(scene: &Scene, kept: &[u32], quality: BuildQuality) -> CwBvh {
    let params = quality.params();
    let corners = |i: u32| scene.triangles[i as usize].v.map(|v| Vec3A::from(scene.positions[v as usize]));
    if params.pre_split {
        let tris: Vec<obvhs::triangle::Triangle> = kept
            .iter()
            .map(|&i| {
                let [v0, v1, v2] = corners(i);
                obvhs::triangle::Triangle { v0, v1, v2 }
            })
            .collect();
        let mut core_time = std::time::Duration::default();
        return obvhs::cwbvh::builder::build_cwbvh_from_tris(&tris, params, &mut core_time);
    }
    let bvh2 = build::chunk_bvh2(scene, kept, &params);
    obvhs::cwbvh::bvh2_to_cwbvh::bvh2_to_cwbvh(&bvh2, params.max_prims_per_leaf.clamp(1, 3), true, false)
}

impl Accel {
    /// Build with the default (medium) preset.
    pub fn build(scene: &Scene) -> Result<Accel> {
        Accel::build_with_quality(scene, BuildQuality::default())
    }

    /// Build with a chosen obvhs preset (parallel build). An empty scene gives an `Accel` that
    /// never hits.
    pub fn build_with_quality(scene: &Scene, quality: BuildQuality) -> Result<Accel> {
        Accel::build_inner(scene, quality, false)
    }

    /// Build keeping the compressed tree as well, so [`Accel::set_traversal`] can switch to
    /// [`Traversal::Cwbvh`] and [`Accel::stock_obvhs`] works (tests and benches).
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn build_for_comparison(scene: &Scene, quality: BuildQuality) -> Result<Accel> {
        Accel::build_inner(scene, quality, true)
    }

    fn build_inner(scene: &Scene, quality: BuildQuality, keep_cwbvh: bool) -> Result<Accel> {
        validate_scene(scene)?;
        #[cfg(target_arch = "x86_64")]
        let node_test = if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            NodeTest::Avx2
        } else {
            NodeTest::Scalar
        };
        #[cfg(not(target_arch = "x86_64"))]
        let node_test = NodeTest::Scalar;
        let triangle_count = scene.triangles.len();
        let (kept, dropped) = kept_triangles(scene);
        if kept.is_empty() {
            return Ok(Accel {
                bvh: None,
                nodes: Vec::new(),
                traversal: Traversal::Bvh8,
                tris: leaf::LeafTris::default(),
                tiny: None,
                node_test,
                triangle_count,
                dropped,
            });
        }
        if kept.len() > bvh8::MAX_TRIANGLES {
            return Err(Error::invalid(
                "scene.triangles",
                format!("{} triangles", kept.len()),
                format!("at most {} triangles fit the BVH's leaf index", bvh8::MAX_TRIANGLES),
            ));
        }
        let params = quality.params();
        let (bvh, nodes, tri_ids) = if keep_cwbvh || params.pre_split {
            // obvhs's CWBVH, decoded (the comparison build, and `Slow`'s pre-split triangles).
            let mut bvh = build_cwbvh(scene, &kept, quality);
            // Leaf primitive ids index BVH order. The CWBVH's own copy of the map is taken (not
            // copied) and rewritten in place to scene numbering: `tri_ids` is it.
            let mut tri_ids = std::mem::take(&mut bvh.primitive_indices);
            for k in tri_ids.iter_mut() {
                *k = kept[*k as usize];
            }
            drop(kept);
            let mut nodes = bvh8::decode(&bvh);
            nodes.shrink_to_fit();
            // The compressed tree goes before the triangle data is made, so the two never coexist.
            (if keep_cwbvh { Some(bvh) } else { None }, nodes, tri_ids)
        } else {
            let (nodes, tri_ids) = build::build_bvh8(scene, kept, &params);
            build::release_freed_memory();
            (None, nodes, tri_ids)
        };
        // The id map becomes the leaf structure's (no copy); 36 + 4 bytes per triangle where
        // the `Vec3A` triples took 48 + 4, at the build's peak (README "Speed", memory).
        let n = tri_ids.len();
        let tris = leaf::LeafTris::new(&nodes, tri_ids, |i| tri_data(scene, i as usize)).ok_or_else(|| {
            Error::invalid("scene.triangles", format!("{n} triangles"), "internal: the BVH's leaves do not partition the triangles")
        })?;
        let tiny = tiny::TinyTris::new(&tris);
        Ok(Accel { bvh, nodes, traversal: Traversal::Bvh8, tris, tiny, node_test, triangle_count, dropped })
    }

    /// Surface-area cost of the eight-wide tree (quality figure; see `bvh8::sah_cost`).
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn sah_cost(&self) -> f64 {
        bvh8::sah_cost(&self.nodes)
    }

    /// Number of scene triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangle_count
    }

    /// Triangles left out of the BVH (zero area, exact duplicates).
    pub fn dropped_triangles(&self) -> DroppedTriangles {
        self.dropped
    }

    /// Use the portable node test even where AVX2 is available (benchmarks, tests).
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn force_scalar_node_test(&mut self) {
        self.node_test = NodeTest::Scalar;
    }

    /// Walk the tree even in a scene small enough for the all-triangles test (tests compare the
    /// two answers bit for bit).
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn disable_tiny_path(&mut self) {
        self.tiny = None;
    }

    /// Whether queries take the all-triangles test instead of the tree walk.
    #[doc(hidden)]
    pub fn uses_tiny_path(&self) -> bool {
        self.tiny.is_some() && self.node_test != NodeTest::Scalar && self.traversal == Traversal::Bvh8
    }

    /// Choose the traversal. [`Traversal::Cwbvh`] needs the compressed tree
    /// ([`Accel::build_for_comparison`]); an empty scene accepts either.
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn set_traversal(&mut self, traversal: Traversal) -> Result<()> {
        if traversal == Traversal::Cwbvh && self.bvh.is_none() && !self.nodes.is_empty() {
            return Err(Error::invalid(
                "traversal",
                "Cwbvh",
                "the compressed tree was not kept: build with Accel::build_for_comparison",
            ));
        }
        self.traversal = traversal;
        Ok(())
    }

    /// Bytes held for queries (nodes, triangle data, id map), for the memory-per-triangle figure.
    pub fn memory_bytes(&self) -> usize {
        use std::mem::size_of;
        self.nodes.len() * size_of::<bvh8::Node8>()
            + self.tris.memory_bytes()
            + self.bvh.as_ref().map_or(0, |b| {
                b.nodes.len() * size_of::<CwBvhNode>() + b.primitive_indices.len() * size_of::<u32>()
            })
    }

    /// Number of eight-wide nodes.
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Closest hit with `t ∈ [tmin, tmax)`.
    pub fn intersect(&self, ray: &Ray) -> Option<Hit> {
        self.dispatch::<false>(ray)
    }

    /// Whether anything is hit with `t ∈ [tmin, tmax)` (shadow rays).
    pub fn occluded(&self, ray: &Ray) -> bool {
        self.dispatch::<true>(ray).is_some()
    }

    /// [`intersect`](Self::intersect), always inlined: compiled into the render loop's AVX2 copy
    /// (crate::render), a tiny scene's test ([`tiny`]) runs there in line instead of behind two
    /// portable calls (the same answers: the same code).
    #[inline(always)]
    pub fn intersect_inline(&self, ray: &Ray) -> Option<Hit> {
        self.dispatch::<false>(ray)
    }

    /// [`occluded`](Self::occluded), always inlined (as [`intersect_inline`](Self::intersect_inline)).
    #[inline(always)]
    pub fn occluded_inline(&self, ray: &Ray) -> bool {
        self.dispatch::<true>(ray).is_some()
    }

    #[inline(always)]
    fn dispatch<const ANY: bool>(&self, ray: &Ray) -> Option<Hit> {
        if self.nodes.is_empty() {
            return None;
        }
        // The same tests as on Vec3 (per component; -0 equals 0), in three SSE lanes.
        let (o, d) = (Vec3A::from(ray.origin), Vec3A::from(ray.dir));
        if !(o.is_finite() && d.is_finite()) || d == Vec3A::ZERO || !(ray.tmin < ray.tmax) {
            return None;
        }
        // A scene of a few triangles: all of them at once (`tiny`), unless two tie.
        #[cfg(target_arch = "x86_64")]
        if let (Some(tiny), Traversal::Bvh8, NodeTest::Avx2) = (&self.tiny, self.traversal, self.node_test) {
            // SAFETY: NodeTest::Avx2 is chosen only when the CPU reports avx2 and fma.
            let answer = unsafe { tiny.query::<ANY>(o, d, ray.tmin.max(0.0), ray.tmax) };
            if let tiny::Answer::Found(res) = answer {
                return res.map(|(t, p, u, v)| Hit { t, triangle: self.tris.scene_id(p as usize), u, v });
            }
        }
        let res = match (self.traversal, self.node_test, self.bvh.as_ref()) {
            // SAFETY: Avx2 is chosen only when the CPU reports avx2 and fma.
            #[cfg(target_arch = "x86_64")]
            (Traversal::Bvh8, NodeTest::Avx2, _) => unsafe { self.traverse_bvh8_avx2::<ANY>(ray) },
            (Traversal::Bvh8, NodeTest::Scalar, _) => self.traverse_bvh8::<ANY, false>(ray),
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            (Traversal::Cwbvh, NodeTest::Avx2, Some(bvh)) => unsafe { self.traverse_avx2::<ANY>(bvh, ray) },
            (Traversal::Cwbvh, NodeTest::Scalar, Some(bvh)) => self.traverse::<ANY, false>(bvh, ray),
            // set_traversal refuses Cwbvh without the compressed tree.
            (Traversal::Cwbvh, _, None) => Err(()),
        };
        match res {
            Ok(h) => h,
            // Traversal stack overflow (pathologically deep tree): answer exactly anyway.
            Err(()) => self.brute_force_bvh_order::<ANY>(ray),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn traverse_bvh8_avx2<const ANY: bool>(&self, ray: &Ray) -> std::result::Result<Option<Hit>, ()> {
        self.traverse_bvh8::<ANY, true>(ray)
    }

    #[inline(always)]
    fn traverse_bvh8<const ANY: bool, const AVX: bool>(&self, ray: &Ray) -> std::result::Result<Option<Hit>, ()> {
        let r = RayPre::new(ray);
        let res = bvh8::traverse::<ANY, AVX>(&self.nodes, &self.tris, &r, ray.tmax)?;
        Ok(res.map(|(t, p, u, v)| Hit { t, triangle: self.tris.scene_id(p as usize), u, v }))
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn traverse_avx2<const ANY: bool>(&self, bvh: &CwBvh, ray: &Ray) -> std::result::Result<Option<Hit>, ()> {
        self.traverse::<ANY, true>(bvh, ray)
    }

    /// CWBVH traversal (Ylitie et al. 2017, Alg. 1) over obvhs's node layout. A "group" is a
    /// (base index, bit mask) pair: node groups keep internal children in bits 24..32 (ordered
    /// by the ray octant) and the node's imask in bits 0..8; triangle groups keep one bit per
    /// triangle in bits 0..24.
    #[inline(always)]
    fn traverse<const ANY: bool, const AVX: bool>(&self, bvh: &CwBvh, ray: &Ray) -> std::result::Result<Option<Hit>, ()> {
        let r = RayPre::new(ray);
        let nodes = &bvh.nodes[..];
        let tris = &self.tris;
        let mut tmax = ray.tmax;
        let mut best: Option<(f32, u32, f32, f32)> = None;
        let mut stack = [(0u32, 0u32); STACK_SIZE];
        let mut sp = 0usize;
        let mut node_group: (u32, u32) = (0, 0x8000_0000);
        let mut tri_group: (u32, u32) = (0, 0);
        loop {
            while tri_group.1 != 0 {
                let b = 31 - tri_group.1.leading_zeros();
                tri_group.1 &= !(1u32 << b);
                let prim = (tri_group.0 + b) as usize;
                // SAFETY-free indexing: ids come from the BVH, which indexes `tris`.
                if let Some((t, u, v)) = intersect_tri(&tris.get(prim), r.o, r.d, r.tmin, tmax) {
                    tmax = t;
                    best = Some((t, prim as u32, u, v));
                    if ANY {
                        return Ok(best.map(|(t, p, u, v)| Hit { t, triangle: tris.scene_id(p as usize), u, v }));
                    }
                }
            }
            if node_group.1 & 0xff00_0000 != 0 {
                let hits_imask = node_group.1;
                let child_bit = 31 - hits_imask.leading_zeros();
                node_group.1 &= !(1u32 << child_bit);
                if node_group.1 & 0xff00_0000 != 0 {
                    if sp == STACK_SIZE {
                        return Err(());
                    }
                    stack[sp] = node_group;
                    sp += 1;
                }
                let slot = (child_bit - 24) ^ (r.oct_inv4 & 0xff);
                let rel = (hits_imask & !(0xffff_ffffu32 << slot)).count_ones();
                let node = &nodes[(node_group.0 + rel) as usize];
                let mask8 = if AVX {
                    #[cfg(target_arch = "x86_64")]
                    {
                        // SAFETY: AVX is true only inside `traverse_avx2`.
                        unsafe { child_mask_avx2(node, &r, tmax) }
                    }
                    #[cfg(not(target_arch = "x86_64"))]
                    {
                        child_mask_scalar(node, &r, tmax)
                    }
                } else {
                    child_mask_scalar(node, &r, tmax)
                };
                let hits = expand_hits(node, mask8, r.oct_inv4);
                node_group = (node.child_base_idx, (hits & 0xff00_0000) | node.imask as u32);
                tri_group = (node.primitive_base_idx, hits & 0x00ff_ffff);
            } else {
                node_group = (0, 0);
            }
            if tri_group.1 == 0 && node_group.1 & 0xff00_0000 == 0 {
                if sp == 0 {
                    break;
                }
                sp -= 1;
                node_group = stack[sp];
            }
        }
        Ok(best.map(|(t, p, u, v)| Hit { t, triangle: tris.scene_id(p as usize), u, v }))
    }

    fn brute_force_bvh_order<const ANY: bool>(&self, ray: &Ray) -> Option<Hit> {
        let r = RayPre::new(ray);
        let mut tmax = ray.tmax;
        let mut best = None;
        for i in 0..self.tris.len() {
            if let Some((t, u, v)) = intersect_tri(&self.tris.get(i), r.o, r.d, r.tmin, tmax) {
                tmax = t;
                best = Some(Hit { t, triangle: self.tris.scene_id(i), u, v });
                if ANY {
                    break;
                }
            }
        }
        best
    }

    /// obvhs's stock traversal (`CwBvh::ray_traverse` with `RtTriangle`), kept only so the
    /// benchmark can compare it with ours on the same tree (hits need
    /// [`Accel::build_for_comparison`]). Returns (t, scene triangle).
    /// Note its node test clamps t to ≥ 1e-4 (see the module docs).
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn stock_obvhs(&self) -> StockObvhs {
        let rt = (0..self.tris.len())
            .map(|i| self.tris.get(i))
            .map(|t| {
                let v0 = t.v0;
                obvhs::rt_triangle::RtTriangle::new(v0, v0 + t.e1, v0 + t.e2)
            })
            .collect();
        StockObvhs { rt }
    }

    /// Closest hit by obvhs's own traversal; see [`Accel::stock_obvhs`].
    // Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
    #[doc(hidden)]
    pub fn intersect_stock(&self, stock: &StockObvhs, ray: &Ray) -> Option<(f32, u32)> {
        let bvh = self.bvh.as_ref()?;
        let r = obvhs::ray::Ray::new(ray.origin.into(), ray.dir.into(), ray.tmin, ray.tmax);
        let mut hit = obvhs::ray::RayHit::none();
        if bvh.ray_traverse(r, &mut hit, |r, id| stock.rt[id].intersect(r)) {
            Some((hit.t, self.tris.scene_id(hit.primitive_id as usize)))
        } else {
            None
        }
    }
}

/// Triangle data for obvhs's stock traversal (benchmark comparison only).
// Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
#[doc(hidden)]
pub struct StockObvhs {
    rt: Vec<obvhs::rt_triangle::RtTriangle>,
}

/// Reference closest hit by testing every triangle (same triangle test as [`Accel`]); ties
/// keep the lowest triangle index. Invalid vertex indices are skipped.
// Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
#[doc(hidden)]
pub fn intersect_brute_force(scene: &Scene, ray: &Ray) -> Option<Hit> {
    let r = RayPre::new(ray);
    let mut tmax = ray.tmax;
    let mut best = None;
    let n = scene.positions.len();
    for (i, t) in scene.triangles.iter().enumerate() {
        if t.v.iter().any(|&v| v as usize >= n) {
            continue;
        }
        if let Some((th, u, v)) = intersect_tri(&tri_data(scene, i), r.o, r.d, r.tmin, tmax) {
            tmax = th;
            best = Some(Hit { t: th, triangle: i as u32, u, v });
        }
    }
    best
}

/// Reference any-hit by testing every triangle.
// Test/bench hook, hidden from the docs: it needs the Accel's private fields, so it lives here.
#[doc(hidden)]
pub fn occluded_brute_force(scene: &Scene, ray: &Ray) -> bool {
    let r = RayPre::new(ray);
    let n = scene.positions.len();
    scene.triangles.iter().enumerate().any(|(i, t)| {
        t.v.iter().all(|&v| (v as usize) < n) && intersect_tri(&tri_data(scene, i), r.o, r.d, r.tmin, ray.tmax).is_some()
    })
}

