//! Packet traversal: up to 64 rays at once through the eight-wide tree ([`super::bvh8`]), for
//! coherent rays (camera rays of an 8 x 8 pixel tile, and their shadow rays).
//!
//! Design (the large-packet, interval-culling scheme of Wald, Boulos & Shirley, "Ray Tracing
//! Deformable Scenes Using Dynamic Bounding Volume Hierarchies", TOG 2007, and the interval
//! bounds of Reshetov et al., "Multi-Level Ray Tracing Algorithm", 2005, on eight-wide nodes):
//! - a packet is up to eight *groups* of eight lanes (the caller's rays in order: lanes 0..8 are
//!   group 0, and so on; for camera rays each group should be a 4 x 2 pixel block of the tile);
//! - each group, and the packet as a whole, has interval bounds: the range of its lanes'
//!   origins and inverse directions per axis (every lane shares one direction octant);
//! - at a node, ONE eight-wide interval box test for the whole packet ([`bounds_hits`]) rejects
//!   children no lane can hit; then each still-active group gets its own eight-wide interval
//!   test, so a child is entered with only the groups whose bounds touch it (stack entries carry
//!   a group mask);
//! - children are visited nearest-first by the packet's entry bound; a stacked entry is dropped
//!   when it lies beyond every lane's current closest hit, or when none of its groups has a live
//!   lane left (any-hit: a lane stops at its first hit);
//! - leaves test each triangle against the eight lanes of each entering group at once.
//!
//! Exactness: the interval test encloses every lane's own rounded slab distances (rounding is
//! monotonic, so the rounded corner products of the origin and inverse-direction ranges bound
//! each lane's rounded product; see [`bounds_hits`]), so no lane skips a box its single-ray
//! traversal would enter (with its `t` range at that point). Triangles: eight lanes against one
//! triangle with the scalar test's arithmetic select candidates, and each candidate is decided by
//! [`super::intersect_tri`] with that lane's current closest `t` — so every lane gets the same
//! `t`, `u`, `v` bits as [`super::Accel::intersect`] for that ray; only among triangles hit at
//! exactly the same `t` (shared edges, vertices) may the other visit order return another of
//! them, as between the single-ray traversals (`tests/traversal_equivalence.rs`, `packets_*`).
//! Any-hit answers are the single-ray ones.
//!
//! Code: one implementation over `[f32; 8]` lanes, element by element, compiled twice: inside an
//! `avx2`-enabled function (the lane loops become AVX2 instructions) and as the portable
//! fallback; the interval box test also has explicit AVX2. IEEE operations per lane are the
//! same in all versions, so they return the same bits (the tests compare them).
//!
//! Fallback to single rays (answers are the same either way; only speed differs): lanes whose
//! direction octant differs from the packet's (the most common one among its valid rays); all
//! lanes of a packet with fewer than [`MIN_LANES`] lanes of that octant, or whose unit directions
//! spread more than [`MAX_DIR_SPREAD`] on some axis (incoherent rays, shadow rays towards a wide
//! light: the interval bounds then cover far more of the tree than the rays do); and a
//! traversal-stack overflow.

use super::bvh8::{insert_nearest_last, Node8, COUNT_SHIFT, FIRST_MASK, LEAF};
use super::leaf::LeafTris;
use super::{intersect_tri, safe_inv, Accel, Hit, NodeTest, Ray, Traversal, SLAB_WIDEN};
use glam::Vec3A;
use crate::error::{Error, Result};
use std::mem::MaybeUninit;

/// Lanes per group (one AVX2 register of f32).
const LANES: usize = 8;
/// Groups per packet.
const GROUPS: usize = 8;
/// Rays per packet.
pub(super) const PACKET: usize = LANES * GROUPS;
/// Fewest live lanes sharing the packet's octant for the packet traversal to be used; fewer go
/// ray by ray (a packet of scattered rays pays the union of their paths).
pub(super) const MIN_LANES: usize = 16;

/// Largest spread of the packet's unit directions per axis (the difference of the largest and
/// smallest component) for the packet traversal to be used; wider packets go ray by ray.
/// Measured on the heavy scene (README "Speed", packets): an 8 x 8 tile of its 1024 x 1024
/// camera rays spreads ≈ 0.008 and gains; its shadow rays (random points of the area light)
/// spread ≈ 0.2 and ran 40x slower as packets.
pub(super) const MAX_DIR_SPREAD: f32 = 0.05;

use super::lanes::F8;
/// (t, BVH-order triangle, u, v) of a lane's hit.
type LaneHit = Option<(f32, u32, f32, f32)>;

/// Stack entries: each push stores at most seven children, so 256 covers trees 36 levels deep
/// (as the single-ray traversal); deeper falls back to single rays.
const STACK: usize = 256;

/// Interval bounds of a set of lanes sharing one direction octant: which plane array is the
/// entry (near) and exit (far) one per axis, the origin coordinate that gives the smallest
/// `(near − o)·inv` and the one that gives the largest `(far − o)·inv`, the inverse-direction
/// range, and the smallest `tmin`.
#[derive(Clone, Copy)]
struct Bounds {
    near: [usize; 3],
    far: [usize; 3],
    o_near: [f32; 3],
    o_far: [f32; 3],
    inv_lo: [f32; 3],
    inv_hi: [f32; 3],
    tmin: f32,
}

impl Bounds {
    /// Bounds over nothing (the identity of [`Bounds::union`]) for octant `neg`.
    fn empty(neg: [bool; 3]) -> Bounds {
        let near = [0, 1, 2].map(|k| k + 3 * neg[k] as usize);
        Bounds {
            near,
            far: near.map(|i| (i + 3) % 6),
            // For a positive direction the entry bound takes the largest origin, the exit bound
            // the smallest; the opposite for a negative one.
            o_near: neg.map(|n| if n { f32::INFINITY } else { f32::NEG_INFINITY }),
            o_far: neg.map(|n| if n { f32::NEG_INFINITY } else { f32::INFINITY }),
            inv_lo: [f32::INFINITY; 3],
            inv_hi: [f32::NEG_INFINITY; 3],
            tmin: f32::INFINITY,
        }
    }

    /// Widen to include a lane's origin `o`, an inverse-direction range and `tmin`.
    fn add(&mut self, o: [f32; 3], inv_lo: [f32; 3], inv_hi: [f32; 3], tmin: f32) {
        for k in 0..3 {
            let neg = self.near[k] >= 3;
            if neg {
                self.o_near[k] = self.o_near[k].min(o[k]);
                self.o_far[k] = self.o_far[k].max(o[k]);
            } else {
                self.o_near[k] = self.o_near[k].max(o[k]);
                self.o_far[k] = self.o_far[k].min(o[k]);
            }
            self.inv_lo[k] = self.inv_lo[k].min(inv_lo[k]);
            self.inv_hi[k] = self.inv_hi[k].max(inv_hi[k]);
        }
        self.tmin = self.tmin.min(tmin);
    }

    /// Widen to include another bounds (same octant).
    fn union(&mut self, b: &Bounds) {
        // `b`'s o_near / o_far are each the extreme origin in the direction `add` keeps, so
        // folding them in as two lanes' origins gives the union.
        let (near, far) = (b.o_near, b.o_far);
        self.add(near, b.inv_lo, b.inv_hi, b.tmin);
        self.add(far, b.inv_lo, b.inv_hi, b.tmin);
    }
}

/// One interval box test on the eight children of `n`: bit c is set when child c may be hit by
/// some lane of the bounds with `t ≤ tmax`; `t0[c]` is a lower bound of those lanes' entry
/// distances. Conservative, exactly: with x = plane − o, rounded subtraction is monotonic in o,
/// and rounded multiplication monotonic in each factor (the direction fixed by the other's
/// sign), so each lane's rounded `x·inv` lies between the rounded corner products of the
/// ranges; the exit bound is widened by `1 + 2γ₃` after the max, as each lane's is (again
/// monotonic). Each lane's `t0 = max(tmin, entries) ≥` the bound's and `t1 = min(tmax, exits) ≤`
/// the bound's, so a child some lane hits passes. No NaN: origins and inverses are finite and
/// planes finite or ±∞ (an empty slot gives entry +∞), so min/max pick what comparisons would.
#[inline(always)]
fn bounds_hits(n: &Node8, b: &Bounds, tmax: f32) -> (u32, [f32; 8]) {
    let mut t0 = [b.tmin; 8];
    let mut t1 = [tmax; 8];
    for k in 0..3 {
        let (ne, fa) = (&n.planes[b.near[k]], &n.planes[b.far[k]]);
        for c in 0..8 {
            let xe = ne[c] - b.o_near[k];
            let (p, q) = (xe * b.inv_lo[k], xe * b.inv_hi[k]);
            let lo = if p < q { p } else { q };
            let xf = fa[c] - b.o_far[k];
            let (p, q) = (xf * b.inv_lo[k], xf * b.inv_hi[k]);
            let hi = (if p > q { p } else { q }) * SLAB_WIDEN;
            t0[c] = if lo > t0[c] { lo } else { t0[c] };
            t1[c] = if hi < t1[c] { hi } else { t1[c] };
        }
    }
    let mut m = 0;
    for c in 0..8 {
        m |= ((t0[c] <= t1[c]) as u32) << c;
    }
    (m, t0)
}

/// [`bounds_hits`] in AVX2: the same operations in the same order, so the same masks.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn bounds_hits_avx2(n: &Node8, b: &Bounds, tmax: f32) -> (u32, [f32; 8]) {
    use std::arch::x86_64::*;
    let mut t0 = _mm256_set1_ps(b.tmin);
    let mut t1 = _mm256_set1_ps(tmax);
    let widen = _mm256_set1_ps(SLAB_WIDEN);
    for k in 0..3 {
        // SAFETY: Node8 is 32-byte aligned and each plane array is 32 bytes at a multiple of 32.
        let (ne, fa) = unsafe { (_mm256_load_ps(n.planes[b.near[k]].as_ptr()), _mm256_load_ps(n.planes[b.far[k]].as_ptr())) };
        let (ilo, ihi) = (_mm256_set1_ps(b.inv_lo[k]), _mm256_set1_ps(b.inv_hi[k]));
        let xe = _mm256_sub_ps(ne, _mm256_set1_ps(b.o_near[k]));
        // min/max_ps return the second operand unless the first is strictly smaller/larger:
        // `if p < q { p } else { q }` above.
        let lo = _mm256_min_ps(_mm256_mul_ps(xe, ilo), _mm256_mul_ps(xe, ihi));
        let xf = _mm256_sub_ps(fa, _mm256_set1_ps(b.o_far[k]));
        let hi = _mm256_mul_ps(_mm256_max_ps(_mm256_mul_ps(xf, ilo), _mm256_mul_ps(xf, ihi)), widen);
        t0 = _mm256_max_ps(lo, t0);
        t1 = _mm256_min_ps(hi, t1);
    }
    let mut tn = [0f32; 8];
    // SAFETY: tn is 8 f32s; unaligned store.
    unsafe { _mm256_storeu_ps(tn.as_mut_ptr(), t0) };
    (_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t0, t1)) as u32, tn)
}

#[inline(always)]
fn node_test<const AVX: bool>(n: &Node8, b: &Bounds, tmax: f32) -> (u32, [f32; 8]) {
    if AVX {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: AVX is true only inside `traverse_avx2` (CPU checked by the caller).
            unsafe { bounds_hits_avx2(n, b, tmax) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            bounds_hits(n, b, tmax)
        }
    } else {
        bounds_hits(n, b, tmax)
    }
}

/// Eight lanes, structure of arrays, and their state.
#[derive(Clone, Copy)]
struct Group {
    o: [F8; 3],
    d: [F8; 3],
    tmin: F8,
    /// Current closest hit distance per lane (the ray's tmax until a hit).
    tmax: F8,
    /// Lanes still searching (any-hit: cleared at the first hit).
    live: u32,
    /// Largest `tmax` over the live lanes.
    far: f32,
    bounds: Bounds,
}

/// Lanes of `mask` whose ray passes Möller–Trumbore's `u`, `v`, `u + v` and `t`-range tests on
/// this triangle, with the scalar test's arithmetic ([`super::lanes`]: glam's SSE `cross` and
/// `dot` order, no fused multiply-add); a superset of the scalar hits (the scalar test decides).
#[inline(always)]
fn tri_candidates(tri: &super::TriData, g: &Group, mask: u32) -> u32 {
    use super::lanes::{candidates, Lanes};
    let s = F8::splat;
    let (v0, e1, e2) = (tri.v0, tri.e1, tri.e2);
    candidates([s(v0.x), s(v0.y), s(v0.z)], [s(e1.x), s(e1.y), s(e1.z)], [s(e2.x), s(e2.y), s(e2.z)], g.o, g.d, g.tmin, g.tmax) & mask
}

/// [`tri_candidates`] on AVX2 lanes: the same operations on each lane in the same order, so the
/// same candidates.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn tri_candidates_avx2(tri: &super::TriData, g: &Group, mask: u32) -> u32 {
    use super::lanes::{candidates, Avx8, Lanes};
    use std::arch::x86_64::_mm256_loadu_ps;
    let s = Avx8::splat;
    // SAFETY: each lane array is 8 f32s; unaligned loads.
    let ld = |a: &F8| Avx8(unsafe { _mm256_loadu_ps(a.as_ptr()) });
    let (v0, e1, e2) = (tri.v0, tri.e1, tri.e2);
    let m = candidates(
        [s(v0.x), s(v0.y), s(v0.z)],
        [s(e1.x), s(e1.y), s(e1.z)],
        [s(e2.x), s(e2.y), s(e2.z)],
        [ld(&g.o[0]), ld(&g.o[1]), ld(&g.o[2])],
        [ld(&g.d[0]), ld(&g.d[1]), ld(&g.d[2])],
        ld(&g.tmin),
        ld(&g.tmax),
    );
    m & mask
}

#[inline(always)]
fn candidates<const AVX: bool>(tri: &super::TriData, g: &Group, mask: u32) -> u32 {
    if AVX {
        #[cfg(target_arch = "x86_64")]
        {
            // SAFETY: AVX is true only inside `traverse_avx2` (CPU checked by the caller).
            unsafe { tri_candidates_avx2(tri, g, mask) }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            tri_candidates(tri, g, mask)
        }
    } else {
        tri_candidates(tri, g, mask)
    }
}

/// Largest `v` over the lanes of `mask` (−∞ for none).
#[inline(always)]
fn max_over(v: &F8, mask: u32) -> f32 {
    let mut m = f32::NEG_INFINITY;
    for (i, &x) in v.iter().enumerate() {
        if mask & (1 << i) != 0 && x > m {
            m = x;
        }
    }
    m
}

/// The packet traversal (see the module docs). `groups[g]` with `g` in `gmask` hold live lanes
/// sharing `pb`'s octant. Writes each lane's hit into
/// `best`; `Err` when the stack would overflow.
#[inline(always)]
fn traverse<const ANY: bool, const AVX: bool>(
    nodes: &[Node8],
    tris: &LeafTris,
    groups: &mut [Group; GROUPS],
    pb: &Bounds,
    mut alive: u32,
    best: &mut [[LaneHit; LANES]; GROUPS],
) -> std::result::Result<(), ()> {
    let mut far = groups.iter().enumerate().filter(|(g, _)| alive & (1 << g) != 0).map(|(_, g)| g.far).fold(f32::NEG_INFINITY, f32::max);
    // (entry, entry bound, groups).
    let mut stack = [MaybeUninit::<(u32, f32, u32)>::uninit(); STACK];
    let mut sp = 0usize;
    let mut entry = 0u32;
    let mut gm = alive;
    'visit: loop {
        if entry & LEAF != 0 {
            let first = (entry & FIRST_MASK) as usize;
            let count = ((entry & !LEAF) >> COUNT_SHIFT) as usize;
            let block = tris.block(first, count);
            let mut m = gm;
            while m != 0 {
                let gi = m.trailing_zeros() as usize;
                m &= m - 1;
                let g = &mut groups[gi];
                for j in 0..count {
                    let tri = super::leaf::lane(block, count, j);
                    let mut cand = candidates::<AVX>(&tri, g, g.live);
                    while cand != 0 {
                        let i = cand.trailing_zeros() as usize;
                        cand &= cand - 1;
                        // The lane's ray exactly as the single-ray query sets it up (RayPre).
                        let o = Vec3A::new(g.o[0][i], g.o[1][i], g.o[2][i]);
                        let d = Vec3A::new(g.d[0][i], g.d[1][i], g.d[2][i]);
                        if let Some((t, u, v)) = intersect_tri(&tri, o, d, g.tmin[i], g.tmax[i]) {
                            g.tmax[i] = t;
                            best[gi][i] = Some((t, (first + j) as u32, u, v));
                            if ANY {
                                g.live &= !(1 << i);
                            }
                        }
                    }
                }
                g.far = max_over(&g.tmax, g.live);
                if g.live == 0 {
                    alive &= !(1 << gi);
                }
            }
            if ANY && alive == 0 {
                return Ok(());
            }
            far = f32::NEG_INFINITY;
            let mut m = alive;
            while m != 0 {
                let gi = m.trailing_zeros() as usize;
                m &= m - 1;
                far = far.max(groups[gi].far);
            }
        } else {
            let n = &nodes[entry as usize];
            // Per child: the groups that enter it.
            let mut cg = [0u32; 8];
            let tn;
            if gm & (gm - 1) == 0 {
                // One group: its own test is the packet test.
                let gi = gm.trailing_zeros() as usize;
                let (mut mask, t) = node_test::<AVX>(n, &groups[gi].bounds, groups[gi].far);
                tn = t;
                while mask != 0 {
                    let c = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    cg[c] = gm;
                }
            } else {
                let (pmask, t) = node_test::<AVX>(n, pb, far);
                tn = t;
                if pmask != 0 {
                    let mut m = gm;
                    while m != 0 {
                        let gi = m.trailing_zeros() as usize;
                        m &= m - 1;
                        let (mut mask, _) = node_test::<AVX>(n, &groups[gi].bounds, groups[gi].far);
                        mask &= pmask;
                        while mask != 0 {
                            let c = mask.trailing_zeros() as usize;
                            mask &= mask - 1;
                            cg[c] |= 1 << gi;
                        }
                    }
                }
            }
            // Children entered, sorted by entry bound, nearest last (insertion sort of ≤ 8).
            let mut hit = [(0u32, 0f32, 0u32); 8];
            let mut k = 0;
            for c in 0..8 {
                if cg[c] == 0 {
                    continue;
                }
                insert_nearest_last::<ANY, _>(&mut hit, k, (n.child[c], tn[c], cg[c]), |h| h.1);
                k += 1;
            }
            if k > 0 {
                if sp + k - 1 > STACK {
                    return Err(());
                }
                for (slot, &e) in stack[sp..sp + k - 1].iter_mut().zip(&hit[..k - 1]) {
                    *slot = MaybeUninit::new(e);
                }
                sp += k - 1;
                entry = hit[k - 1].0;
                gm = hit[k - 1].2;
                continue 'visit;
            }
        }
        loop {
            if sp == 0 {
                return Ok(());
            }
            sp -= 1;
            // SAFETY: every entry below the old `sp` was written by the push above.
            let (c, t, g) = unsafe { stack[sp].assume_init() };
            let g = g & alive;
            if g != 0 && t <= far {
                entry = c;
                gm = g;
                continue 'visit;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn traverse_avx2<const ANY: bool>(
    nodes: &[Node8],
    tris: &LeafTris,
    groups: &mut [Group; GROUPS],
    pb: &Bounds,
    alive: u32,
    best: &mut [[LaneHit; LANES]; GROUPS],
) -> std::result::Result<(), ()> {
    traverse::<ANY, true>(nodes, tris, groups, pb, alive, best)
}

/// Whether the single-ray query would trace this ray at all (it answers "no hit" otherwise).
#[inline(always)]
fn valid(r: &Ray) -> bool {
    r.origin.is_finite() && r.dir.is_finite() && r.dir != glam::Vec3::ZERO && r.tmin < r.tmax
}

impl Accel {
    /// Closest hits of `rays` (`t ∈ [tmin, tmax)` each) into `hits` (same length), traced in
    /// packets of 64 consecutive rays, each packet as eight groups of eight consecutive rays:
    /// every ray gets the same `t`, `u`, `v` bits as [`Accel::intersect`] (the triangle may
    /// differ only where another one is hit at exactly the same `t`). Fast when each packet is
    /// coherent: an 8 x 8 pixel tile of pinhole camera rays with each group a 4 x 2 block.
    /// Scattered rays are answered ray by ray (see the module docs of `accel::packet`). Returns
    /// how many rays the packet traversal traced (the rest went ray by ray); an error when the
    /// slices' lengths differ.
    pub fn intersect_packet(&self, rays: &[Ray], hits: &mut [Option<Hit>]) -> Result<usize> {
        if rays.len() != hits.len() {
            return Err(Error::invalid("hits", hits.len(), format!("needs one slot per ray ({} rays)", rays.len())));
        }
        Ok(rays.chunks(PACKET).zip(hits.chunks_mut(PACKET)).map(|(r, h)| self.packet::<false>(r, h)).sum())
    }

    /// Whether each ray hits anything with `t ∈ [tmin, tmax)` (shadow rays), traced in packets as
    /// [`Accel::intersect_packet`]: the same answers as [`Accel::occluded`] ray by ray. Returns how
    /// many rays the packet traversal traced.
    pub fn occluded_packet(&self, rays: &[Ray], occluded: &mut [bool]) -> Result<usize> {
        if rays.len() != occluded.len() {
            return Err(Error::invalid("occluded", occluded.len(), format!("needs one slot per ray ({} rays)", rays.len())));
        }
        let mut h = [None; PACKET];
        let mut traced = 0;
        for (r, o) in rays.chunks(PACKET).zip(occluded.chunks_mut(PACKET)) {
            let h = &mut h[..r.len()];
            traced += self.packet::<true>(r, h);
            for (o, h) in o.iter_mut().zip(h.iter()) {
                *o = h.is_some();
            }
        }
        Ok(traced)
    }

    /// One packet of at most [`PACKET`] rays; returns how many the packet traversal traced.
    fn packet<const ANY: bool>(&self, rays: &[Ray], out: &mut [Option<Hit>]) -> usize {
        debug_assert!(rays.len() <= PACKET && rays.len() == out.len());
        let single = |out: &mut [Option<Hit>]| {
            for (r, o) in rays.iter().zip(out.iter_mut()) {
                *o = self.dispatch::<ANY>(r);
            }
            0
        };
        if self.nodes.is_empty() || self.traversal != Traversal::Bvh8 {
            return single(out);
        }
        let octant = |r: &Ray| (r.dir.x < 0.0) as u8 | ((r.dir.y < 0.0) as u8) << 1 | ((r.dir.z < 0.0) as u8) << 2;
        // Per ray: its direction octant, 8 for a ray the single-ray query does not trace.
        let mut code = [8u8; PACKET];
        let mut per_octant = [0u8; 9];
        for (c, r) in code.iter_mut().zip(rays) {
            if valid(r) {
                *c = octant(r);
            }
            per_octant[*c as usize] += 1;
        }
        if per_octant[8] as usize == rays.len() {
            out.fill(None);
            return 0;
        }
        // The packet's octant: the most common one among the valid rays (the lowest on a draw).
        let oct = (0..8u8).max_by_key(|&o| (per_octant[o as usize], 8 - o)).unwrap_or(0);
        let neg = [oct & 1 != 0, oct & 2 != 0, oct & 4 != 0];
        // Lanes traced in the packet (bit = ray index): valid, and in the packet's octant.
        let mut lanes = 0u64;
        // Unit-direction range over them (the coherence test). Plain comparisons, not f32::min
        // (whose NaN handling costs three times the instructions): every value here is finite.
        let (mut ulo, mut uhi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
        for (idx, r) in rays.iter().enumerate() {
            if code[idx] == oct {
                lanes |= 1 << idx;
                let u = (r.dir * (1.0 / r.dir.length())).to_array();
                let mut spread = false;
                for k in 0..3 {
                    ulo[k] = if u[k] < ulo[k] { u[k] } else { ulo[k] };
                    uhi[k] = if u[k] > uhi[k] { u[k] } else { uhi[k] };
                    spread |= !(uhi[k] - ulo[k] <= MAX_DIR_SPREAD);
                }
                // Stop looking at the first ray that makes the packet too wide (the fallback's
                // cost on incoherent rays).
                if spread {
                    return single(out);
                }
            }
        }
        if (lanes.count_ones() as usize) < MIN_LANES {
            return single(out);
        }
        let mut groups = [Group {
            o: [[0.0; LANES]; 3],
            d: [[0.0; LANES]; 3],
            tmin: [0.0; LANES],
            tmax: [f32::NEG_INFINITY; LANES],
            live: 0,
            far: f32::NEG_INFINITY,
            bounds: Bounds::empty(neg),
        }; GROUPS];
        let mut alive = 0u32;
        let mut pb = Bounds::empty(neg);
        for (gi, g) in groups.iter_mut().enumerate() {
            let gl = (lanes >> (gi * LANES)) as u32 & 0xff;
            if gl == 0 {
                continue;
            }
            alive |= 1 << gi;
            g.live = gl;
            let (mut dlo, mut dhi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            let (mut olo, mut ohi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            let (mut tmin_lo, mut far) = (f32::INFINITY, f32::NEG_INFINITY);
            let mut m = gl;
            while m != 0 {
                let i = m.trailing_zeros() as usize;
                m &= m - 1;
                let r = &rays[gi * LANES + i];
                let (o, d) = (r.origin.to_array(), r.dir.to_array());
                for k in 0..3 {
                    g.o[k][i] = o[k];
                    g.d[k][i] = d[k];
                    dlo[k] = if d[k] < dlo[k] { d[k] } else { dlo[k] };
                    dhi[k] = if d[k] > dhi[k] { d[k] } else { dhi[k] };
                    olo[k] = if o[k] < olo[k] { o[k] } else { olo[k] };
                    ohi[k] = if o[k] > ohi[k] { o[k] } else { ohi[k] };
                }
                // As RayPre sets it up.
                let tmin = if r.tmin > 0.0 { r.tmin } else { 0.0 };
                g.tmin[i] = tmin;
                g.tmax[i] = r.tmax;
                tmin_lo = if tmin < tmin_lo { tmin } else { tmin_lo };
                far = if r.tmax > far { r.tmax } else { far };
            }
            g.far = far;
            let b = &mut g.bounds;
            b.tmin = tmin_lo;
            for k in 0..3 {
                // Entry bound: the largest origin for a positive direction, the smallest for a
                // negative one; the exit bound the other (see `Bounds`).
                let neg = b.near[k] >= 3;
                b.o_near[k] = if neg { olo[k] } else { ohi[k] };
                b.o_far[k] = if neg { ohi[k] } else { olo[k] };
                // `safe_inv` is monotonically decreasing on each sign's side (rounded 1/x and the
                // clamp both are; ±0 give +1e20 like the smallest positive), so the lanes' inverse
                // directions range over [safe_inv(largest d), safe_inv(smallest d)] per axis.
                b.inv_lo[k] = safe_inv(dhi[k]);
                b.inv_hi[k] = safe_inv(dlo[k]);
            }
            pb.union(&g.bounds);
        }
        let mut best = [[None; LANES]; GROUPS];
        let res = match self.node_test {
            // SAFETY: Avx2 is chosen only when the CPU reports avx2 and fma.
            #[cfg(target_arch = "x86_64")]
            NodeTest::Avx2 => unsafe { traverse_avx2::<ANY>(&self.nodes, &self.tris, &mut groups, &pb, alive, &mut best) },
            NodeTest::Scalar => traverse::<ANY, false>(&self.nodes, &self.tris, &mut groups, &pb, alive, &mut best),
        };
        if res.is_err() {
            return single(out);
        }
        for (idx, (r, o)) in rays.iter().zip(out.iter_mut()).enumerate() {
            *o = if lanes & (1 << idx) != 0 {
                best[idx / LANES][idx % LANES].map(|(t, p, u, v)| Hit { t, triangle: self.tris.scene_id(p as usize), u, v })
            } else {
                self.dispatch::<ANY>(r)
            };
        }
        lanes.count_ones() as usize
    }
}
