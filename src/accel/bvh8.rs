//! The default traversal: an uncompressed eight-wide BVH (structure of arrays, f32 child boxes),
//! traversed front to back. Its nodes come from our own BVH2 collapse (`super::build`, the
//! default build) or from obvhs's CWBVH decoded once ([`decode`], the comparison build).
//!
//! Why: the compressed node of Ylitie et al. (2017) is built for GPU memory bandwidth; on a CPU
//! every visit pays for decoding it (byte → float conversion, the octant-ordered hit-mask
//! expansion, a pop per set bit). Decoding once at build time leaves a node test of six
//! subtractions, six multiplies and the min/max reductions on eight lanes (one AVX2 register
//! per plane), and the per-lane entry distances allow a true nearest-first order (leaves and
//! nodes alike: the hit children are sorted by entry distance, the nearest is visited, the rest
//! stacked) with culling of stacked entries against the current closest hit (Wald et al.,
//! "Embree: A Kernel Framework for Efficient CPU Ray Tracing", 2014, use the same scheme).
//!
//! With the decoded CWBVH, the tree topology, leaf contents and triangle test
//! (`super::intersect_tri`) are the CWBVH's and its module's: the same triangle gives the same
//! `t`, `u`, `v` bits. Only the order in which
//! leaves are visited differs, so among triangles hit at exactly the same `t` (a ray through a
//! shared edge or vertex) another one may be returned (`tests/accel.rs` measures how often).
//!
//! Leaves: their triangles are stored leaf by leaf as structure of arrays (`super::leaf`); on
//! the AVX2 path a four-lane pre-test of the whole leaf selects candidates and the scalar test
//! re-tests each in leaf order (same bits as the portable path, which tests every triangle).
//! When a node is left for its nearest child, the second and third nearest are prefetched.
//!
//! Node visit (session 7): the hit children are counted without a population count (0, 1, 2, 3
//! or more); one child is visited at once, two and three are ordered without branches
//! ([`nearest_first2`], [`nearest_first3`]: the insertion sort's order, ties included), more
//! are insertion-sorted ([`sorted_hits`]) and pushed with one fixed-size copy. Same visit order,
//! so the same answers as before; heavy scene, incoherent rays: 1145 → 968 instructions and
//! 11.4 → 6.3 simulated branch mispredictions per ray (README "Speed", traversal).
//!
//! Box test: slabs with the ray's precomputed inverse direction, planes picked by the ray octant
//! (so an empty slot, stored as an inverted box at ±∞, never hits), the exit distance widened by
//! `1 + 2γ₃` (pbrt-v4 §6.8.2) exactly as the CWBVH test does. The scalar fallback computes the
//! same operations in the same order: both give the same masks and hence the same hits.

use super::leaf::LeafTris;
use super::{intersect_tri, RayPre, SLAB_WIDEN};
use crate::ray::{next_float_down, next_float_up};
use obvhs::cwbvh::CwBvh;
use std::mem::MaybeUninit;

/// `child` word of a leaf: bit 31 set, triangle count (1..=3) in bits 29..31, first triangle
/// (BVH order) in bits 0..29.
pub(super) const LEAF: u32 = 1 << 31;
pub(super) const COUNT_SHIFT: u32 = 29;
pub(super) const FIRST_MASK: u32 = (1 << COUNT_SHIFT) - 1;
/// Most triangles a leaf index can address.
pub(super) const MAX_TRIANGLES: usize = FIRST_MASK as usize;

/// One eight-wide node: the children's boxes as six plane arrays (min x, y, z, max x, y, z),
/// then one word per child (internal: node index; leaf: see [`LEAF`]). 224 bytes.
#[repr(C, align(32))]
#[derive(Clone, Copy, Debug)]
pub(super) struct Node8 {
    pub(super) planes: [[f32; 8]; 6],
    pub(super) child: [u32; 8],
}

impl Node8 {
    pub(super) const EMPTY: Node8 = Node8 {
        planes: [[f32::INFINITY; 8], [f32::INFINITY; 8], [f32::INFINITY; 8], [f32::NEG_INFINITY; 8], [f32::NEG_INFINITY; 8], [f32::NEG_INFINITY; 8]],
        child: [u32::MAX; 8],
    };
}

impl Node8 {
    /// Fill child `slot` with the exact box `lo`..`hi` (mm), widened outwards by `pad` (per
    /// axis) and one ulp, and its `child` word (a node index, or [`leaf_word`]). Used by our own
    /// BVH2 collapse (`super::build`), whose boxes are the BVH2's exact f32 boxes. The slab
    /// test's `1 + 2γ₃` covers the test's own rounding (pbrt-v4 §6.8.2); the pad covers a ray
    /// with a zero direction component whose origin lies exactly on a box face (`0 · 1e20` is 0,
    /// not ∞, and one ulp of a face at 0 times 1e20 is still ~0; `tests/traversal_equivalence.rs`'s
    /// grid has 529 such rays). The collapse passes 2⁻²⁰ of the node's extent, the size of the
    /// decode's slack (`e/4096`, e ≥ extent/255), far below anything that costs culling.
    pub(super) fn set_slot(&mut self, slot: usize, child: u32, lo: [f32; 3], hi: [f32; 3], pad: [f32; 3]) {
        self.child[slot] = child;
        for k in 0..3 {
            self.planes[k][slot] = next_float_down(lo[k] - pad[k]);
            self.planes[3 + k][slot] = next_float_up(hi[k] + pad[k]);
        }
    }
}

/// The `child` word of a leaf of `count` (1..=3) triangles starting at BVH-order index `first`.
pub(super) fn leaf_word(first: u32, count: u32) -> u32 {
    debug_assert!((1..=3).contains(&count) && first <= FIRST_MASK);
    LEAF | (count << COUNT_SHIFT) | first
}

/// The tree's surface-area cost (Goldsmith & Salmon 1987; MacDonald & Booth 1990) for the
/// quality figures: Σ over nodes of A(node)·C_node + Σ over leaves of A(leaf)·n·C_tri, divided
/// by the root's area, with C_node = 1 (one eight-wide box test) and C_tri = 1 (one triangle
/// test). A node's area is that of the union of its children's boxes; boxes are the stored
/// (traversal) boxes, so looser decoded boxes cost more, as they do in traversal.
pub(super) fn sah_cost(nodes: &[Node8]) -> f64 {
    let (cost, root_area) = model_cost(nodes, 1.0, 0.0, 1.0);
    if root_area <= 0.0 {
        0.0
    } else {
        cost / root_area
    }
}

/// Σ over nodes of A(node)·`node` + Σ over leaves of A(leaf)·(`leaf` + n·`tri`), with A the
/// half surface area of the stored boxes, and the root's half area: the cost model the collapse
/// minimises (`super::build`), not divided by the root's area.
pub(super) fn model_cost(nodes: &[Node8], node: f64, leaf: f64, tri: f64) -> (f64, f64) {
    let area = |lo: [f32; 3], hi: [f32; 3]| {
        let d = [0, 1, 2].map(|k| (hi[k] as f64 - lo[k] as f64).max(0.0));
        d[0] * d[1] + d[1] * d[2] + d[2] * d[0]
    };
    let node_box = |n: &Node8| {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for slot in 0..8 {
            if n.child[slot] == u32::MAX {
                continue;
            }
            for k in 0..3 {
                lo[k] = lo[k].min(n.planes[k][slot]);
                hi[k] = hi[k].max(n.planes[3 + k][slot]);
            }
        }
        (lo, hi)
    };
    let Some(root) = nodes.first() else { return (0.0, 0.0) };
    let (rlo, rhi) = node_box(root);
    let root_area = area(rlo, rhi);
    let mut cost = 0.0;
    for n in nodes {
        let (lo, hi) = node_box(n);
        cost += node * area(lo, hi);
        for slot in 0..8 {
            let c = n.child[slot];
            if c != u32::MAX && c & LEAF != 0 {
                let count = ((c & !LEAF) >> COUNT_SHIFT) as f64;
                cost += (leaf + count * tri) * area([0, 1, 2].map(|k| n.planes[k][slot]), [0, 1, 2].map(|k| n.planes[3 + k][slot]));
            }
        }
    }
    (cost, root_area)
}

/// Decode every CWBVH node (same indices, node 0 is the root). Child boxes are dequantised as
/// `p + e·q` and then widened outwards by `e/4096` plus one ulp: obvhs quantises with
/// `floor((min − p)·(1/e))`, whose rounded product can land a hair above the true plane (at
/// most one ulp of a number ≤ 255, i.e. ≤ e/65536), and the float sum rounds too; the slack is
/// far below one quantisation step, so it costs no culling.
pub(super) fn decode(bvh: &CwBvh) -> Vec<Node8> {
    bvh.nodes
        .iter()
        .map(|n| {
            let mut out = Node8::EMPTY;
            let p = [n.p.x, n.p.y, n.p.z];
            let e = [0, 1, 2].map(|k| f32::from_bits((n.e[k] as u32) << 23));
            let q = [&n.child_min_x, &n.child_min_y, &n.child_min_z, &n.child_max_x, &n.child_max_y, &n.child_max_z];
            #[allow(clippy::needless_range_loop)] // the slot index addresses six parallel quantised arrays
            for slot in 0..8 {
                let meta = n.child_meta[slot];
                if meta == 0 {
                    continue; // empty slot: stays an inverted box
                }
                out.child[slot] = if n.imask & (1 << slot) != 0 {
                    n.child_base_idx + (n.imask as u32 & ((1u32 << slot) - 1)).count_ones()
                } else {
                    let first = n.primitive_base_idx + (meta & 0x1f) as u32;
                    let count = (meta >> 5).count_ones();
                    LEAF | (count << COUNT_SHIFT) | first
                };
                for k in 0..3 {
                    let slack = e[k] * (1.0 / 4096.0);
                    out.planes[k][slot] = next_float_down(p[k] + e[k] * q[k][slot] as f32 - slack);
                    out.planes[3 + k][slot] = next_float_up(p[k] + e[k] * q[3 + k][slot] as f32 + slack);
                }
            }
            out
        })
        .collect()
}

/// Every leaf of the tree as (first BVH-order triangle, triangle count).
pub(super) fn leaves(nodes: &[Node8]) -> impl Iterator<Item = (usize, usize)> + '_ {
    nodes
        .iter()
        .flat_map(|n| n.child.iter())
        .filter(|&&w| w != u32::MAX && w & LEAF != 0)
        .map(|&w| ((w & FIRST_MASK) as usize, ((w & !LEAF) >> COUNT_SHIFT) as usize))
}

/// Per-ray constants of the eight-wide box test.
struct Pre8 {
    o: [f32; 3],
    inv: [f32; 3],
    /// Plane array giving the entry (near) and exit (far) distance per axis for this octant.
    near: [usize; 3],
    far: [usize; 3],
    tmin: f32,
}

impl Pre8 {
    #[inline(always)]
    fn new(r: &RayPre) -> Pre8 {
        // Written out: `array::map` here stayed an out-of-line call with bounds checks.
        let plane = |k: usize| if r.neg[k] { 3 + k } else { k };
        let near = [plane(0), plane(1), plane(2)];
        let far = [(near[0] + 3) % 6, (near[1] + 3) % 6, (near[2] + 3) % 6];
        Pre8 { o: [r.o.x, r.o.y, r.o.z], inv: r.inv, near, far, tmin: r.tmin }
    }
}

/// Hit mask (bit c = child c) and entry distances; the portable version of [`hits_avx2`],
/// same operations in the same order.
#[inline(always)]
fn hits_scalar(n: &Node8, r: &Pre8, tmax: f32) -> (u32, [f32; 8]) {
    let mut mask = 0u32;
    let mut tn = [0f32; 8];
    #[allow(clippy::needless_range_loop)] // c is the child lane, as in the AVX2 version
    for c in 0..8 {
        let mut t0 = r.tmin;
        let mut t1 = tmax;
        for k in 0..3 {
            let lo = (n.planes[r.near[k]][c] - r.o[k]) * r.inv[k];
            let hi = ((n.planes[r.far[k]][c] - r.o[k]) * r.inv[k]) * SLAB_WIDEN;
            t0 = t0.max(lo);
            t1 = t1.min(hi);
        }
        tn[c] = t0;
        if t0 <= t1 {
            mask |= 1 << c;
        }
    }
    (mask, tn)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn hits_avx2(n: &Node8, r: &Pre8, tmax: f32) -> (u32, [f32; 8]) {
    use std::arch::x86_64::*;
    let mut t0 = _mm256_set1_ps(r.tmin);
    let mut t1 = _mm256_set1_ps(tmax);
    let widen = _mm256_set1_ps(SLAB_WIDEN);
    for k in 0..3 {
        let o = _mm256_set1_ps(r.o[k]);
        let inv = _mm256_set1_ps(r.inv[k]);
        // SAFETY: Node8 is 32-byte aligned and each plane array is 32 bytes at a multiple of 32.
        let near = unsafe { _mm256_load_ps(n.planes[r.near[k]].as_ptr()) };
        let far = unsafe { _mm256_load_ps(n.planes[r.far[k]].as_ptr()) };
        let lo = _mm256_mul_ps(_mm256_sub_ps(near, o), inv);
        let hi = _mm256_mul_ps(_mm256_mul_ps(_mm256_sub_ps(far, o), inv), widen);
        t0 = _mm256_max_ps(t0, lo);
        t1 = _mm256_min_ps(t1, hi);
    }
    let mut tn = [0f32; 8];
    // SAFETY: tn is 8 f32s; unaligned store.
    unsafe { _mm256_storeu_ps(tn.as_mut_ptr(), t0) };
    (_mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(t0, t1)) as u32, tn)
}

/// The hit children (`mask`) as (child word, entry distance), nearest last, and their count:
/// the order the traversal visits them in (nearest first; at equal distance the higher slot
/// first). Insertion sort of ≤ 8 entries; any-hit keeps slot order (any hit ends the query;
/// sorting cost it 30 % more instructions than the unsorted CWBVH loop on the card scene,
/// callgrind).
#[inline(always)]
fn sorted_hits<const ANY: bool>(child: &[u32; 8], tn: &[f32; 8], mut mask: u32) -> ([(u32, f32); 8], usize) {
    let mut hit = [(0u32, 0f32); 8];
    let mut k = 0;
    while mask != 0 {
        let c = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        insert_nearest_last::<ANY, _>(&mut hit, k, (child[c], tn[c]), |h| h.1);
        k += 1;
    }
    (hit, k)
}

/// Insert `e` into the `k` sorted entries of `hit` so that they stay sorted by entry distance
/// `t`, nearest last (the stack's pop order; ties keep slot order); any-hit walks keep slot
/// order. Shared by the single-ray and the packet walks (their entries differ: the packet's
/// carry group masks).
#[inline(always)]
pub(super) fn insert_nearest_last<const ANY: bool, T: Copy>(hit: &mut [T; 8], k: usize, e: T, t: impl Fn(&T) -> f32) {
    let mut j = k;
    while !ANY && j > 0 && t(&hit[j - 1]) < t(&e) {
        hit[j] = hit[j - 1];
        j -= 1;
    }
    hit[j] = e;
}

/// The visit order of two hit children in slots `c[0] < c[1]`: the order of [`sorted_hits`]
/// without its loop (nearest first, at equal distance the higher slot; any-hit: the higher slot).
#[inline(always)]
fn nearest_first2<const ANY: bool>(tn: &[f32; 8], c: [usize; 2]) -> [usize; 2] {
    if !ANY && tn[c[0]] < tn[c[1]] {
        c
    } else {
        [c[1], c[0]]
    }
}

/// The visit order of three hit children in slots `c[0] < c[1] < c[2]`, nearest first: the
/// order of [`sorted_hits`] (at equal distance the higher slot first) from a three-element
/// sorting network on integer keys, without branches (the insertion sort's inner loop
/// mispredicted ≈ 1.2 times per incoherent ray, callgrind's branch simulation). Key: the entry
/// distance's bits (non-negative and not NaN on a hit lane, so its bits order as the floats do;
/// `+ 0.0` turns −0 into +0, which compare equal) above 7 − slot.
#[inline(always)]
fn nearest_first3(tn: &[f32; 8], c: [usize; 3]) -> [usize; 3] {
    let key = |c: usize| (u64::from((tn[c] + 0.0).to_bits()) << 3) | (7 - c) as u64;
    let (a, b, d) = (key(c[0]), key(c[1]), key(c[2]));
    let (a, b) = (a.min(b), a.max(b));
    let (b, d) = (b.min(d), b.max(d));
    let (a, b) = (a.min(b), a.max(b));
    [a, b, d].map(|k| 7 - (k & 7) as usize)
}

/// Prefetch a stacked entry's first four lines (a node: its 224 bytes; a leaf: its ≤ 108 bytes
/// of data and what follows), requested when the node is left for its nearest child.
#[inline(always)]
fn prefetch_entry(nodes: &[Node8], tris: &LeafTris, e: u32) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // The address is selected, not branched on (node or leaf is a coin toss on incoherent
        // rays: the branch mispredicted 0.5 times per ray); four lines either way.
        let node = nodes.as_ptr().wrapping_add(e as usize) as *const i8;
        let leaf = tris.leaf_ptr((e & FIRST_MASK) as usize) as *const i8;
        let p = if e & LEAF == 0 { node } else { leaf };
        // SAFETY: prefetches never fault (and the addresses lie inside `nodes` / the leaf data).
        unsafe {
            for off in [0, 64, 128, 192] {
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(off));
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (nodes, tris, e);
}

/// Traversal stack depth. A node pushes at most 7 entries, so this covers trees 36 levels deep
/// (obvhs's own CWBVH traversal assumes 32 entries suffice); deeper answers exactly by brute force
/// (the caller's fallback).
const STACK: usize = 256;

/// Closest (or, with `ANY`, first found) hit as (t, BVH-order triangle, u, v); `Err` when the
/// stack would overflow.
#[inline(always)]
pub(super) fn traverse<const ANY: bool, const AVX: bool>(
    nodes: &[Node8],
    tris: &LeafTris,
    r: &RayPre,
    tmax_in: f32,
) -> Result<Option<(f32, u32, f32, f32)>, ()> {
    let p = Pre8::new(r);
    #[cfg(target_arch = "x86_64")]
    let lr = super::leaf::LeafRay::new(r.o, r.d, r.tmin);
    let mut tmax = tmax_in;
    let mut best = None;
    // Uninitialised: zeroing 2 KB per ray cost ~150 instructions (a memset), more than a small
    // scene's whole traversal. Entries below `sp` are always written before they are read.
    let mut stack = [MaybeUninit::<(u32, f32)>::uninit(); STACK + 8];
    let mut sp = 0usize;
    // The entry being visited: a node index, or a leaf word (LEAF set). The root is node 0.
    let mut entry = 0u32;
    'visit: loop {
        if entry & LEAF != 0 {
            let first = (entry & FIRST_MASK) as usize;
            let count = ((entry & !LEAF) >> COUNT_SHIFT) as usize;
            // Candidate lanes: all of them on the portable path, those passing the four-lane
            // pre-test otherwise (a superset of the hits, see `super::leaf`); the scalar test
            // decides, in leaf order, so both paths return the same bits.
            let block = tris.block(first, count);
            #[cfg(target_arch = "x86_64")]
            let mut cand = if AVX { super::leaf::candidates_sse(block, count, &lr, tmax) } else { (1u32 << count) - 1 };
            #[cfg(not(target_arch = "x86_64"))]
            let mut cand = (1u32 << count) - 1;
            while cand != 0 {
                let j = cand.trailing_zeros() as usize;
                cand &= cand - 1;
                if let Some((t, u, v)) = intersect_tri(&super::leaf::lane(block, count, j), r.o, r.d, r.tmin, tmax) {
                    tmax = t;
                    best = Some((t, (first + j) as u32, u, v));
                    if ANY {
                        return Ok(best);
                    }
                }
            }
        } else {
            let n = &nodes[entry as usize];
            let (mask, tn) = if AVX {
                #[cfg(target_arch = "x86_64")]
                {
                    // SAFETY: AVX is true only when the caller checked the CPU (see Accel::dispatch).
                    unsafe { hits_avx2(n, &p, tmax) }
                }
                #[cfg(not(target_arch = "x86_64"))]
                {
                    hits_scalar(n, &p, tmax)
                }
            } else {
                hits_scalar(n, &p, tmax)
            };
            // The mask without its lowest one and two set bits: how many children were hit,
            // 0, 1, 2, 3 or more, without a population count (not in the AVX2 target features).
            let m1 = mask & mask.wrapping_sub(1);
            let m2 = m1 & m1.wrapping_sub(1);
            if mask == 0 {
                // Nothing hit: pop (below).
            } else if m1 == 0 {
                // One child hit (the commonest case): visit it, nothing to sort or stack.
                entry = n.child[mask.trailing_zeros() as usize];
                continue 'visit;
            } else if m2 == 0 {
                // Two children hit, slots c0 < c1: the order of `sorted_hits` without its loop
                // (nearest first, at equal distance the higher slot; any-hit: c1 first).
                let c0 = mask.trailing_zeros() as usize;
                let c1 = m1.trailing_zeros() as usize;
                let [near, far] = nearest_first2::<ANY>(&tn, [c0, c1]);
                let far_entry = n.child[far];
                prefetch_entry(nodes, tris, far_entry);
                if sp + 1 > STACK {
                    return Err(());
                }
                stack[sp] = MaybeUninit::new((far_entry, tn[far]));
                sp += 1;
                entry = n.child[near];
                continue 'visit;
            } else if !ANY && m2 & (m2 - 1) == 0 {
                // Three children hit: the general case's order without its branches.
                let [s0, s1, s2] = nearest_first3(&tn, [mask.trailing_zeros() as usize, m1.trailing_zeros() as usize, m2.trailing_zeros() as usize]);
                prefetch_entry(nodes, tris, n.child[s1]);
                prefetch_entry(nodes, tris, n.child[s2]);
                if sp + 2 > STACK {
                    return Err(());
                }
                stack[sp] = MaybeUninit::new((n.child[s2], tn[s2]));
                stack[sp + 1] = MaybeUninit::new((n.child[s1], tn[s1]));
                sp += 2;
                entry = n.child[s0];
                continue 'visit;
            } else {
                // Four or more children hit (any-hit: three or more): visit the nearest now, stack
                // the rest.
                let (hit, k) = sorted_hits::<ANY>(&n.child, &tn, mask);
                // Software prefetch of the entries visited next when the nearest child's subtree
                // is done, the second and third nearest (see `prefetch_entry`). Measured (README
                // "Speed", traversal): +9 % incoherent and +5 % shadow rays per CPU second against
                // no prefetch, coherent unchanged; prefetching every stacked entry was no better.
                prefetch_entry(nodes, tris, hit[k - 2].0);
                prefetch_entry(nodes, tris, hit[k - 3].0);
                if sp + k - 1 > STACK {
                    return Err(());
                }
                // All eight written (the array has 8 spare entries): one fixed-size copy instead
                // of a loop of k − 1; only the first k − 1 count.
                for (slot, &e) in stack[sp..sp + 8].iter_mut().zip(&hit) {
                    *slot = MaybeUninit::new(e);
                }
                sp += k - 1;
                entry = hit[k - 1].0;
                continue 'visit;
            }
        }
        // Pop the nearest entry still in front of the closest hit.
        loop {
            if sp == 0 {
                return Ok(best);
            }
            sp -= 1;
            // SAFETY: every entry below the old `sp` was written by the push above.
            let (c, t) = unsafe { stack[sp].assume_init() };
            if t <= tmax {
                entry = c;
                continue 'visit;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Visit order (slots, nearest first) of the hit children by the general case.
    fn general_order<const ANY: bool>(tn: &[f32; 8], mask: u32) -> Vec<usize> {
        let child = [0, 1, 2, 3, 4, 5, 6, 7];
        let (hit, k) = sorted_hits::<ANY>(&child, tn, mask);
        hit[..k].iter().rev().map(|e| e.0 as usize).collect()
    }

    /// The two- and three-child fast paths visit in the general case's order, ties (equal
    /// distances, +0 against −0) included, on every mask of two and three slots.
    #[test]
    fn fast_paths_visit_in_the_general_order() {
        let values = [0.0f32, -0.0, 1.0, 1.0 + f32::EPSILON, 2.5, f32::INFINITY, 1e-40];
        let mut rng = 7u64;
        let mut next = || {
            rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (rng >> 33) as usize
        };
        let mut checked = 0;
        for mask in 0u32..256 {
            let bits: Vec<usize> = (0..8).filter(|c| mask & (1 << c) != 0).collect();
            if !(2..=3).contains(&bits.len()) {
                continue;
            }
            for _ in 0..200 {
                let mut tn = [f32::NAN; 8];
                for &c in &bits {
                    tn[c] = values[next() % values.len()];
                }
                let want = general_order::<false>(&tn, mask);
                let got = if bits.len() == 2 {
                    assert_eq!(nearest_first2::<true>(&tn, [bits[0], bits[1]]).to_vec(), general_order::<true>(&tn, mask));
                    nearest_first2::<false>(&tn, [bits[0], bits[1]]).to_vec()
                } else {
                    nearest_first3(&tn, [bits[0], bits[1], bits[2]]).to_vec()
                };
                assert_eq!(got, want, "mask {mask:#b}, tn {tn:?}");
                // Any-hit: the highest slot first, then the stack pops the rest downwards.
                let mut any = bits.clone();
                any.reverse();
                assert_eq!(general_order::<true>(&tn, mask), any);
                checked += 1;
            }
        }
        assert_eq!(checked, (28 + 56) * 200);
    }
}
