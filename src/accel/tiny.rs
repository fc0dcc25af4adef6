//! Scenes of at most [`MAX_TRIANGLES`] triangles (the bundled card scenes have six): every
//! triangle tested at once, eight lanes per AVX2 instruction, instead of walking the tree.
//!
//! Why (issue 13, README "Speed"): on the card frames the tree is one node over a few leaves,
//! and the walk (ray set-up, the eight-wide box test, sorting the children, one four-lane leaf
//! pre-test per leaf, the stack) costs more than testing all six triangles in one eight-wide
//! block. "Model only what a scene needs": a scene this small needs no hierarchy.
//!
//! Exactness (the same answer as [`super::bvh8::traverse`], bit for bit, so every image stays
//! byte-identical): the eight-wide test computes exactly the scalar test's operations per lane
//! (one generic body for every lane test, [`super::lanes`]), so its lanes are
//! a superset of the scalar hits; each candidate is then tested by [`super::intersect_tri`]
//! against the query's own `tmax`. The closest hit is then the one of least `t`, as the tree walk
//! returns (its box culling is conservative). Only at an exact tie (two triangles at the same
//! `t`) does the walk's visiting order decide; there this module answers "undecided" and the
//! caller walks the tree. Any-hit queries return the first candidate the scalar test confirms
//! (the caller only asks whether one exists).
//!
//! Triangles are kept in BVH order (index `i` here is BVH-order index `i`), as nine arrays of
//! [`LANES`]-float blocks (v0 x, y, z, e1 x, y, z, e2 x, y, z); lanes past the last triangle hold
//! a degenerate triangle (all zero: det = 0, u = NaN), which no ordered comparison passes.

use super::leaf::LeafTris;
use super::intersect_tri;
use glam::Vec3A;

/// Largest scene this path takes (two eight-lane blocks).
pub(super) const MAX_TRIANGLES: usize = 16;
/// Lanes per block.
const LANES: usize = 8;

/// All triangles as blocks of eight lanes (see the module docs).
#[derive(Debug, Default)]
pub(super) struct TinyTris {
    /// Per block: nine arrays of [`LANES`] floats.
    blocks: Vec<[[f32; LANES]; 9]>,
    len: usize,
}

/// What a tiny query found.
pub(super) enum Answer {
    /// The closest (or any) hit as (t, BVH-order triangle, u, v), or no hit.
    Found(Option<(f32, u32, f32, f32)>),
    /// Two triangles at the same closest `t`: the tree walk's visiting order decides.
    Tie,
}

impl TinyTris {
    /// The blocks for a tree's triangles, or None when there are more than [`MAX_TRIANGLES`].
    pub(super) fn new(tris: &LeafTris) -> Option<TinyTris> {
        let n = tris.len();
        if n == 0 || n > MAX_TRIANGLES {
            return None;
        }
        let mut blocks = vec![[[0f32; LANES]; 9]; n.div_ceil(LANES)];
        for i in 0..n {
            let t = tris.get(i);
            let b = &mut blocks[i / LANES];
            for (k, x) in [t.v0, t.e1, t.e2].iter().flat_map(|v| v.to_array()).enumerate() {
                b[k][i % LANES] = x;
            }
        }
        Some(TinyTris { blocks, len: n })
    }

    /// The triangle at BVH-order index `i`, as the scalar test takes it.
    #[inline(always)]
    fn tri(&self, i: usize) -> super::TriData {
        let b = &self.blocks[i / LANES];
        let l = i % LANES;
        super::TriData {
            v0: Vec3A::new(b[0][l], b[1][l], b[2][l]),
            e1: Vec3A::new(b[3][l], b[4][l], b[5][l]),
            e2: Vec3A::new(b[6][l], b[7][l], b[8][l]),
        }
    }

    /// Closest (or with `ANY`, any) hit with `t ∈ [tmin, tmax)`.
    ///
    /// # Safety
    /// The CPU must have AVX2 (the caller checked, as for the tree walk's AVX2 node test).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    // Inlined where the caller has AVX2 too (the render loop's copy, `Accel::intersect_inline`).
    #[inline]
    pub(super) unsafe fn query<const ANY: bool>(&self, o: Vec3A, d: Vec3A, tmin: f32, tmax: f32) -> Answer {
        let mut best: Option<(f32, u32, f32, f32)> = None;
        let mut tie = false;
        for (bi, b) in self.blocks.iter().enumerate() {
            // SAFETY: AVX2 is enabled for this function (the caller's contract).
            let mut cand = unsafe { candidates_avx2(b, o, d, tmin, tmax) };
            while cand != 0 {
                let j = cand.trailing_zeros() as usize;
                cand &= cand - 1;
                let i = bi * LANES + j;
                debug_assert!(i < self.len);
                // Against the query's tmax, not the best so far: an equal t must be seen.
                if let Some((t, u, v)) = intersect_tri(&self.tri(i), o, d, tmin, tmax) {
                    if ANY {
                        return Answer::Found(Some((t, i as u32, u, v)));
                    }
                    match best {
                        Some((bt, ..)) if t > bt => {}
                        Some((bt, ..)) if t == bt => tie = true,
                        _ => {
                            best = Some((t, i as u32, u, v));
                            tie = false;
                        }
                    }
                }
            }
        }
        if tie {
            Answer::Tie
        } else {
            Answer::Found(best)
        }
    }
}

/// Lanes of one block that pass Möller–Trumbore's `u`, `v`, `u + v` and `t ∈ [tmin, tmax)`
/// tests: the scalar test's arithmetic on eight lanes ([`super::lanes`], no FMA).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn candidates_avx2(b: &[[f32; LANES]; 9], o: Vec3A, d: Vec3A, tmin: f32, tmax: f32) -> u32 {
    use super::lanes::{candidates, Avx8, Lanes};
    use std::arch::x86_64::_mm256_loadu_ps;
    // SAFETY: AVX2 is enabled for this function; every load reads one 8-float array of `b`.
    let ld = |k: usize| Avx8(unsafe { _mm256_loadu_ps(b[k].as_ptr()) });
    let s = Avx8::splat;
    candidates([ld(0), ld(1), ld(2)], [ld(3), ld(4), ld(5)], [ld(6), ld(7), ld(8)], [s(o.x), s(o.y), s(o.z)], [s(d.x), s(d.y), s(d.z)], s(tmin), s(tmax))
}
