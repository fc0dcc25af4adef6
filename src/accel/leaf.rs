//! Leaf triangles stored leaf by leaf as structure of arrays, with the BVH-order → scene id map,
//! and a four-lane SIMD pre-test of a whole leaf (up to three triangles) before the exact scalar
//! test. This replaces the 48-byte `TriData` per triangle (three padded `Vec3A`) plus the 4-byte
//! id map: 36 + 4 bytes per triangle.
//!
//! Why (issue 13, README "Speed"): the traversal visits a leaf and tested its triangles one after
//! another with early exits (Möller–Trumbore rejects most triangles at the `u` or `v` test); on
//! incoherent rays those branches are unpredictable. Embree tests the triangles of a leaf block
//! at once without branches (its `triangle4v` leaves, Wald et al. 2014). Here a leaf of `c ≤ 3`
//! triangles starting at BVH-order index `f` keeps its nine coordinate arrays (v0 x, y, z,
//! e1 x, y, z, e2 x, y, z, each `c` floats) at `data[9f ..]`: 36 bytes per triangle, one leaf's
//! data contiguous (≤ 108 bytes). The leaves of our collapse (and of the decoded CWBVH) address
//! contiguous ranges of BVH order that partition it, so `9f` is always free for the leaf at `f`.
//!
//! Where a triangle sits in its leaf (lane `j` of a leaf of `c` triangles: six cases) is kept in
//! the top three bits of its id-map entry (scene ids are below 2²⁹, `bvh8::MAX_TRIANGLES`), so
//! that [`LeafTris::get`] finds a triangle from its BVH-order index alone (the CWBVH comparison
//! traversal and the brute-force fallback address triangles that way) at no extra memory.
//!
//! Exactness: the SIMD test computes exactly the scalar test's operations on each lane (the same
//! products, sums and order as glam's SSE `cross` and `dot` without a global FMA target:
//! `a.y·b.z − a.z·b.y` per cross component, `(x·x' + y·y') + z·z'` per dot, no fused
//! multiply-add) and only *selects* candidates (lanes passing the `u`, `v`, `u + v` and
//! `t ∈ [tmin, tmax)` tests). Each candidate is then tested again by [`super::intersect_tri`],
//! in leaf order, with the current closest `t`. So the returned `t`, `u`, `v` bits and the tie
//! order are those of the scalar loop by construction; the filter only has to never drop a
//! triangle the scalar test accepts, which identical arithmetic guarantees (and
//! `tests/traversal_equivalence.rs` checks the AVX2 and portable paths bit for bit).

use super::bvh8::{self, Node8};
use super::lanes;
#[cfg(target_arch = "x86_64")]
use super::lanes::{Lanes, Sse4};
use super::TriData;
use glam::Vec3A;

/// Id-map bits that hold the scene triangle id (the rest: the lane code, see [`code`]).
const ID_BITS: u32 = 29;
const ID_MASK: u32 = (1 << ID_BITS) - 1;
/// Lane code of an entry no leaf has claimed yet (codes 0..6 are used).
const UNCLAIMED: u32 = 7;

/// Lane code of lane `j` in a leaf of `count` triangles: 0 | 1, 2 | 3, 4, 5.
#[inline(always)]
const fn code(j: usize, count: usize) -> u32 {
    (count * (count - 1) / 2 + j) as u32
}

/// (lane, count) of each lane code.
const LANE: [u8; 6] = [0, 0, 1, 0, 1, 2];
const COUNT: [u8; 6] = [1, 2, 2, 3, 3, 3];

/// Floats past the end: a four-lane load of the last array of a one-triangle leaf reads three more.
const PAD: usize = 3;

/// Leaf-ordered triangle data and the id map (see the module docs).
#[derive(Debug, Default)]
pub(super) struct LeafTris {
    /// Nine `c`-float arrays per leaf at `9·first`, then [`PAD`] floats so that a four-lane load
    /// of the last array stays inside the allocation (lanes past `c` are masked off).
    data: Vec<f32>,
    /// Per BVH-order triangle: the scene triangle (bits 0..29) and its lane code (bits 29..32).
    ids: Vec<u32>,
}

impl LeafTris {
    /// From the tree's leaves and `ids` (BVH order → scene triangle, each below 2²⁹); `tri(id)`
    /// gives scene triangle `id` in intersection layout. `None` if the leaves do not partition
    /// `0..ids.len()` (an internal error: both builds produce such leaves).
    pub(super) fn new(nodes: &[Node8], ids: Vec<u32>, tri: impl Fn(u32) -> TriData) -> Option<LeafTris> {
        LeafTris::from_leaves(bvh8::leaves(nodes), ids, tri)
    }

    /// [`LeafTris::new`] from the leaves as (first, count) ranges.
    fn from_leaves(leaves: impl Iterator<Item = (usize, usize)>, mut ids: Vec<u32>, tri: impl Fn(u32) -> TriData) -> Option<LeafTris> {
        let n = ids.len();
        for id in ids.iter_mut() {
            if *id > ID_MASK {
                return None;
            }
            *id |= UNCLAIMED << ID_BITS;
        }
        let mut data = vec![0f32; 9 * n + PAD];
        for (first, count) in leaves {
            if !(1..=3).contains(&count) || first + count > n {
                return None;
            }
            for j in 0..count {
                let e = &mut ids[first + j];
                if *e >> ID_BITS != UNCLAIMED {
                    return None; // two leaves share a triangle
                }
                let id = *e & ID_MASK;
                *e = id | code(j, count) << ID_BITS;
                let t = tri(id);
                let comps = [t.v0.x, t.v0.y, t.v0.z, t.e1.x, t.e1.y, t.e1.z, t.e2.x, t.e2.y, t.e2.z];
                for (k, c) in comps.into_iter().enumerate() {
                    data[9 * first + k * count + j] = c;
                }
            }
        }
        if ids.iter().any(|&e| e >> ID_BITS == UNCLAIMED) {
            return None;
        }
        Some(LeafTris { data, ids })
    }

    pub(super) fn len(&self) -> usize {
        self.ids.len()
    }

    /// Bytes held (for [`super::Accel::memory_bytes`]).
    pub(super) fn memory_bytes(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>() + self.ids.len() * std::mem::size_of::<u32>()
    }

    /// The scene triangle at BVH-order index `i`.
    #[inline(always)]
    pub(super) fn scene_id(&self, i: usize) -> u32 {
        self.ids[i] & ID_MASK
    }

    /// Lane `j` of the leaf `(first, count)`, as the scalar test takes it.
    #[inline(always)]
    pub(super) fn in_leaf(&self, first: usize, count: usize, j: usize) -> TriData {
        lane(self.block(first, count), count, j)
    }

    /// BVH-order triangle `i`.
    #[inline(always)]
    pub(super) fn get(&self, i: usize) -> TriData {
        // Codes are 0..6 once built (`new` checks every entry was claimed).
        let c = (self.ids[i] >> ID_BITS) as usize;
        let (j, count) = (LANE[c] as usize, COUNT[c] as usize);
        self.in_leaf(i - j, count, j)
    }

    /// Where the leaf at `first` starts (for prefetching; not dereferenced).
    #[inline(always)]
    pub(super) fn leaf_ptr(&self, first: usize) -> *const f32 {
        self.data.as_ptr().wrapping_add(9 * first)
    }

    /// The leaf `(first, count)`'s nine arrays plus [`PAD`] floats: what [`candidates_sse`] and
    /// [`lane`] read.
    #[inline(always)]
    pub(super) fn block(&self, first: usize, count: usize) -> &[f32] {
        &self.data[9 * first..9 * first + 9 * count + PAD]
    }
}

/// Lane `j` of a leaf's [`LeafTris::block`] (`count` triangles), as the scalar test takes it
/// (one bounds check for the whole gather: the traversal calls it for every candidate).
#[inline(always)]
pub(super) fn lane(block: &[f32], count: usize, j: usize) -> TriData {
    assert!(j < count && block.len() >= 9 * count);
    // SAFETY: k·count + j ≤ 8·count + count − 1 < 9·count ≤ block.len() (asserted above).
    let c = |k: usize| unsafe { *block.get_unchecked(k * count + j) };
    TriData { v0: Vec3A::new(c(0), c(1), c(2)), e1: Vec3A::new(c(3), c(4), c(5)), e2: Vec3A::new(c(6), c(7), c(8)) }
}

/// Per-ray broadcasts of the SIMD leaf test.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) struct LeafRay {
    o: [Sse4; 3],
    d: [Sse4; 3],
    tmin: Sse4,
}

#[cfg(target_arch = "x86_64")]
impl LeafRay {
    #[inline(always)]
    pub(super) fn new(o: Vec3A, d: Vec3A, tmin: f32) -> LeafRay {
        let s = Sse4::splat;
        LeafRay { o: [s(o.x), s(o.y), s(o.z)], d: [s(d.x), s(d.y), s(d.z)], tmin: s(tmin) }
    }
}

/// Lanes of the leaf (bit j = triangle `first + j`) that pass Möller–Trumbore's `u`, `v`,
/// `u + v` and `t ∈ [tmin, tmax)` tests, computed on four lanes at once with exactly the scalar
/// test's arithmetic ([`super::lanes`]). A superset of the scalar hits: the scalar test decides.
/// Inlined into the AVX2 traversal it is VEX-encoded, with no FMA (Rust never contracts).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) fn candidates_sse(block: &[f32], count: usize, r: &LeafRay, tmax: f32) -> u32 {
    use std::arch::x86_64::_mm_loadu_ps;
    assert!(block.len() >= 8 * count + 4);
    let p = block.as_ptr();
    // SAFETY: SSE2 is part of the x86_64 baseline; every load reads 4 floats from offset
    // k·count ≤ 8·count, inside `block` (asserted above; 9·count + PAD floats).
    let ld = |k: usize| Sse4(unsafe { _mm_loadu_ps(p.add(k * count)) });
    let m = lanes::candidates([ld(0), ld(1), ld(2)], [ld(3), ld(4), ld(5)], [ld(6), ld(7), ld(8)], r.o, r.d, r.tmin, Sse4::splat(tmax));
    m & ((1u32 << count) - 1)
}

#[cfg(test)]
mod tests {
    use super::super::intersect_tri;
    use super::*;
    use glam::Vec3;

    /// Deterministic uniform numbers in [0, 1) (splitmix64).
    struct Rng(u64);
    impl Rng {
        fn f32(&mut self) -> f32 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
        }
        fn v(&mut self) -> Vec3 {
            Vec3::new(self.f32() - 0.5, self.f32() - 0.5, self.f32() - 0.5)
        }
    }

    /// Leaves of 1, 2 and 3 triangles over `n` triangles: (first, count) ranges in order.
    fn mixed_leaves(n: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        let mut f = 0;
        let mut c = 1;
        while f < n {
            let count = c.min(n - f);
            out.push((f, count));
            f += count;
            c = c % 3 + 1;
        }
        out
    }

    #[test]
    fn layout_round_trips_and_rejects_bad_leaves() {
        let mut rng = Rng(3);
        let tris: Vec<TriData> = (0..50).map(|_| TriData::new(rng.v(), rng.v(), rng.v())).collect();
        let ids: Vec<u32> = (0..50).rev().collect();
        let lt = LeafTris::from_leaves(mixed_leaves(50).into_iter(), ids.clone(), |i| tris[i as usize]).unwrap();
        for (i, &id) in ids.iter().enumerate() {
            assert_eq!(lt.scene_id(i), id);
            let (a, b) = (lt.get(i), tris[id as usize]);
            assert_eq!((a.v0, a.e1, a.e2), (b.v0, b.e1, b.e2), "triangle {i}");
        }
        // Overlapping, incomplete and oversized leaves, and ids beyond 2^29, are refused.
        assert!(LeafTris::from_leaves([(0, 3), (2, 3)].into_iter(), (0..5).collect(), |i| tris[i as usize]).is_none());
        assert!(LeafTris::from_leaves([(0, 3)].into_iter(), (0..5).collect(), |i| tris[i as usize]).is_none());
        assert!(LeafTris::from_leaves([(0, 4)].into_iter(), (0..4).collect(), |i| tris[i as usize]).is_none());
        assert!(LeafTris::from_leaves([(0, 1)].into_iter(), vec![1 << 29], |_| tris[0]).is_none());
    }

    /// The SIMD pre-test never drops a triangle the scalar test accepts (random rays, rays aimed
    /// at edges and vertices, at every leaf size and tmax); and it selects few others.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn pre_test_is_a_superset_of_the_scalar_hits() {
        let mut rng = Rng(5);
        let n = 3000;
        // Triangles sharing vertices in pairs (edge and vertex ties), on a 1/8 grid of coordinates.
        let q = |x: f32| (x * 8.0).round() / 8.0;
        let mut tris = Vec::with_capacity(n);
        while tris.len() < n {
            let (a, b, c, d) = (rng.v() * 4.0, rng.v() * 4.0, rng.v() * 4.0, rng.v() * 4.0);
            let [a, b, c, d] = [a, b, c, d].map(|p| Vec3::new(q(p.x), q(p.y), q(p.z)));
            tris.push(TriData::new(a, b, c));
            tris.push(TriData::new(a, c, d));
        }
        let lt = LeafTris::from_leaves(mixed_leaves(n).into_iter(), (0..n as u32).collect(), |i| tris[i as usize]).unwrap();
        let (mut hits, mut extra) = (0, 0);
        for (first, count) in mixed_leaves(n) {
            for k in 0..40 {
                let j = k % count;
                let t = tris[first + j];
                // Aim at a vertex, an edge midpoint or a random point of one of the leaf's triangles.
                let (v0, v1, v2) = (t.v0, t.v0 + t.e1, t.v0 + t.e2);
                let target = match k % 4 {
                    0 => v1,
                    1 => 0.5 * (v1 + v2),
                    2 => 0.5 * (v0 + v1),
                    _ => {
                        let (a, b) = (rng.f32(), rng.f32());
                        let (a, b) = if a + b > 1.0 { (1.0 - a, 1.0 - b) } else { (a, b) };
                        v0 + a * t.e1 + b * t.e2
                    }
                };
                let o = Vec3A::from(rng.v() * 20.0);
                let d = target - o;
                let tmin = if k % 5 == 0 { 0.5 } else { 0.0 };
                let tmax = if k % 3 == 0 { 1.0 } else { f32::INFINITY };
                let lr = LeafRay::new(o, d, tmin);
                let cand = candidates_sse(lt.block(first, count), count, &lr, tmax);
                for jj in 0..count {
                    let scalar = intersect_tri(&lt.in_leaf(first, count, jj), o, d, tmin, tmax).is_some();
                    let picked = cand & (1 << jj) != 0;
                    assert!(!scalar || picked, "leaf ({first}, {count}) lane {jj}: scalar hit dropped by the pre-test");
                    hits += scalar as usize;
                    extra += (picked && !scalar) as usize;
                }
            }
        }
        // The inputs must produce hits, and the filter must filter (t_err rejections aside, the
        // candidates are the hits).
        assert!(hits > 1000, "{hits} hits");
        assert!(extra * 20 < hits, "{extra} candidates beyond {hits} hits");
    }

    #[test]
    fn lane_codes_round_trip() {
        for count in 1..=3 {
            for j in 0..count {
                let c = code(j, count) as usize;
                assert!(c < 6 && c as u32 != UNCLAIMED);
                assert_eq!((LANE[c] as usize, COUNT[c] as usize), (j, count));
            }
        }
    }
}
