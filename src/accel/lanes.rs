//! Möller–Trumbore's candidate test, written once over lanes: several triangles against one
//! ray (a leaf's four lanes, [`super::leaf`]; a tiny scene's eight, [`super::tiny`]) or one
//! triangle against several rays (a packet's eight, [`super::packet`]).
//!
//! Why one generic body: every SIMD copy must compute exactly the scalar test's operations per
//! lane — the same products, sums and order as glam's SSE `cross` and `dot` without a global FMA
//! target (`a.y·b.z − a.z·b.y` per cross component, `(x·x' + y·y') + z·z'` per dot, no fused
//! multiply-add) — so that its lanes are a superset of [`super::intersect_tri`]'s hits (the
//! scalar test then decides, and the traversals return its bits). Four hand-written copies of
//! that arithmetic were four chances to get one operand order wrong.
//!
//! A lane type implements [`Lanes`] with plain IEEE operations; Rust never contracts them into
//! FMAs, and the x86 wrappers are `#[inline(always)]` so that, inlined into a caller compiled
//! with the feature (`#[target_feature(enable = "avx2")]`), they become single instructions.

/// Lane-wise f32 arithmetic and the ordered comparisons the test needs.
pub(super) trait Lanes: Copy {
    fn splat(x: f32) -> Self;
    fn mul(self, b: Self) -> Self;
    fn sub(self, b: Self) -> Self;
    fn add(self, b: Self) -> Self;
    fn div(self, b: Self) -> Self;
    /// Bit i set where lane i has `u ∈ [0, 1]`, `v ≥ 0`, `u + v ≤ 1` and `t ∈ [tmin, tmax)`
    /// (ordered comparisons: a NaN lane fails, as the scalar test's negated comparisons do).
    fn pass(u: Self, v: Self, t: Self, tmin: Self, tmax: Self) -> u32;
}

/// Lanes passing Möller–Trumbore's `u`, `v`, `u + v` and `t`-range tests (see the module docs):
/// triangle `(v0, e1, e2)` and ray `(o, d)` per lane, as x, y, z lane vectors.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn candidates<L: Lanes>(v0: [L; 3], e1: [L; 3], e2: [L; 3], o: [L; 3], d: [L; 3], tmin: L, tmax: L) -> u32 {
    let [dx, dy, dz] = d;
    let [e1x, e1y, e1z] = e1;
    let [e2x, e2y, e2z] = e2;
    // pvec = d × e2
    let px = dy.mul(e2z).sub(dz.mul(e2y));
    let py = dz.mul(e2x).sub(dx.mul(e2z));
    let pz = dx.mul(e2y).sub(dy.mul(e2x));
    // det = e1 · pvec
    let det = e1x.mul(px).add(e1y.mul(py)).add(e1z.mul(pz));
    let inv = L::splat(1.0).div(det);
    let (sx, sy, sz) = (o[0].sub(v0[0]), o[1].sub(v0[1]), o[2].sub(v0[2]));
    let u = sx.mul(px).add(sy.mul(py)).add(sz.mul(pz)).mul(inv);
    // q = s × e1
    let qx = sy.mul(e1z).sub(sz.mul(e1y));
    let qy = sz.mul(e1x).sub(sx.mul(e1z));
    let qz = sx.mul(e1y).sub(sy.mul(e1x));
    let v = dx.mul(qx).add(dy.mul(qy)).add(dz.mul(qz)).mul(inv);
    let t = e2x.mul(qx).add(e2y.mul(qy)).add(e2z.mul(qz)).mul(inv);
    L::pass(u, v, t, tmin, tmax)
}

/// Eight lanes in plain arrays: the portable copy (the loops vectorise at the baseline's SSE2).
pub(super) type F8 = [f32; 8];

impl Lanes for F8 {
    #[inline(always)]
    fn splat(x: f32) -> Self {
        [x; 8]
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] * b[i])
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] - b[i])
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] + b[i])
    }
    #[inline(always)]
    fn div(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] / b[i])
    }
    #[inline(always)]
    fn pass(u: Self, v: Self, t: Self, tmin: Self, tmax: Self) -> u32 {
        let mut m = 0;
        for i in 0..8 {
            // Non-short-circuit `&` keeps the lane loop free of branches.
            #[allow(clippy::manual_range_contains)]
            let ok = (u[i] >= 0.0) & (u[i] <= 1.0) & (v[i] >= 0.0) & (u[i] + v[i] <= 1.0) & (t[i] >= tmin[i]) & (t[i] < tmax[i]);
            m |= (ok as u32) << i;
        }
        m
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use x86::{Avx8, Sse4};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Lanes;
    use std::arch::x86_64::*;

    /// Four SSE lanes (SSE2 is part of the x86-64 baseline).
    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Sse4(pub(in crate::accel) __m128);

    /// Eight AVX lanes: only for callers compiled with `avx2` (their CPU check is the contract).
    #[derive(Clone, Copy)]
    pub(in crate::accel) struct Avx8(pub(in crate::accel) __m256);

    /// [`Lanes`] for a register type from its intrinsics: the two impls differ only in names.
    macro_rules! lanes_impl {
        ($t:ident, $set1:ident, $mul:ident, $sub:ident, $add:ident, $div:ident, $zero:ident,
         $and:ident, $movemask:ident, ge: $ge:expr, le: $le:expr, lt: $lt:expr) => {
            // SAFETY (every block): SSE2 is baseline; the AVX methods are reached only from
            // functions compiled with `avx2`, called after the CPU reported it.
            impl Lanes for $t {
                #[inline(always)]
                fn splat(x: f32) -> Self {
                    $t(unsafe { $set1(x) })
                }
                #[inline(always)]
                fn mul(self, b: Self) -> Self {
                    $t(unsafe { $mul(self.0, b.0) })
                }
                #[inline(always)]
                fn sub(self, b: Self) -> Self {
                    $t(unsafe { $sub(self.0, b.0) })
                }
                #[inline(always)]
                fn add(self, b: Self) -> Self {
                    $t(unsafe { $add(self.0, b.0) })
                }
                #[inline(always)]
                fn div(self, b: Self) -> Self {
                    $t(unsafe { $div(self.0, b.0) })
                }
                #[inline(always)]
                fn pass(u: Self, v: Self, t: Self, tmin: Self, tmax: Self) -> u32 {
                    unsafe {
                        let (zero, one) = ($zero(), $set1(1.0));
                        let (ge, le, lt) = ($ge, $le, $lt);
                        let ok = $and(ge(u.0, zero), le(u.0, one));
                        let ok = $and(ok, $and(ge(v.0, zero), le($add(u.0, v.0), one)));
                        let ok = $and(ok, $and(ge(t.0, tmin.0), lt(t.0, tmax.0)));
                        $movemask(ok) as u32
                    }
                }
            }
        };
    }

    // Ordered comparisons throughout: a NaN lane fails.
    lanes_impl!(Sse4, _mm_set1_ps, _mm_mul_ps, _mm_sub_ps, _mm_add_ps, _mm_div_ps, _mm_setzero_ps,
        _mm_and_ps, _mm_movemask_ps,
        ge: |a, b| _mm_cmpge_ps(a, b), le: |a, b| _mm_cmple_ps(a, b), lt: |a, b| _mm_cmplt_ps(a, b));
    lanes_impl!(Avx8, _mm256_set1_ps, _mm256_mul_ps, _mm256_sub_ps, _mm256_add_ps, _mm256_div_ps,
        _mm256_setzero_ps, _mm256_and_ps, _mm256_movemask_ps,
        ge: |a, b| _mm256_cmp_ps::<_CMP_GE_OQ>(a, b), le: |a, b| _mm256_cmp_ps::<_CMP_LE_OQ>(a, b),
        lt: |a, b| _mm256_cmp_ps::<_CMP_LT_OQ>(a, b));
}
