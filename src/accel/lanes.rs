//! Möller–Trumbore's candidate test, written once over lanes: several triangles against one
//! ray (a leaf's four lanes, [`super::leaf`]; a tiny scene's eight, [`super::tiny`]) or one
//! triangle against several rays (a packet's eight, [`super::packet`]).
//!
//! Why one generic body: every SIMD copy must compute exactly the scalar test's operations per
//! lane — the same products, sums and order as glam's SSE `cross` and `dot` without a global FMA
//! target (`a.y·b.z − a.z·b.y` per cross component, `(x·x' + y·y') + z·z'` per dot, no fused
//! multiply-add) — so that its lanes are a superset of [`super::intersect_tri`]'s hits (the
//! scalar test then decides, and the traversals return its bits). [`hits`] adds the scalar
//! test's rounding-error rejection in the same way, so its lanes *are* the scalar verdicts (the
//! packets use it; a single ray's leaf lanes are re-tested in leaf order instead, since each
//! accepted triangle lowers the `tmax` of the next). Four hand-written copies of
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
    /// |x| (the sign bit cleared, as `f32::abs`).
    fn abs(self) -> Self;
    /// Bit i set where `!(a ≤ b)` on lane i (a NaN lane is set, as the scalar negated test).
    fn not_le(a: Self, b: Self) -> u32;
    /// Bit i set where lane i has `u ∈ [0, 1]`, `v ≥ 0`, `u + v ≤ 1` and `t ∈ [tmin, tmax)`
    /// (ordered comparisons: a NaN lane fails, as the scalar test's negated comparisons do).
    fn pass(u: Self, v: Self, t: Self, tmin: Self, tmax: Self) -> u32;
}

/// Lanes passing Möller–Trumbore's `u`, `v`, `u + v` and `t`-range tests (see the module docs):
/// triangle `(v0, e1, e2)` and ray `(o, d)` per lane, as x, y, z lane vectors.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn candidates<L: Lanes>(v0: [L; 3], e1: [L; 3], e2: [L; 3], o: [L; 3], d: [L; 3], tmin: L, tmax: L) -> u32 {
    let m = moller_trumbore(v0, e1, e2, o, d);
    L::pass(m.u, m.v, m.t, tmin, tmax)
}

/// The lanes' Möller–Trumbore quantities, the scalar test's operations in its order.
struct Mt<L> {
    u: L,
    v: L,
    t: L,
    inv: L,
    s: [L; 3],
}

#[inline(always)]
fn moller_trumbore<L: Lanes>(v0: [L; 3], e1: [L; 3], e2: [L; 3], o: [L; 3], d: [L; 3]) -> Mt<L> {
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
    Mt { u, v, t, inv, s: [sx, sy, sz] }
}

/// The lanes [`super::intersect_tri`] accepts, with their `t`, `u`, `v` (meaningful on those
/// lanes): [`candidates`] and then the scalar test's rounding-error rejection `t ≤ t_err`,
/// `t_err = γ₁₂·(|s|₁ + t·|d|₁)·|e1|₁·|e2|₁·|inv|` in its order (glam's `element_sum` adds
/// `(|x| + |y|) + |z|`). The same operations on every lane, so the same bits and the same
/// verdict: a lane set here is exactly a `Some((t, u, v))` of the scalar test (a zero `det`
/// gives an infinite `inv` and a NaN or infinite `u`, which `pass` rejects, as the scalar test
/// rejects `det == 0`). The packet leaves use it instead of re-testing each candidate.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn hits<L: Lanes>(v0: [L; 3], e1: [L; 3], e2: [L; 3], o: [L; 3], d: [L; 3], tmin: L, tmax: L) -> (u32, L, L, L) {
    let m = moller_trumbore(v0, e1, e2, o, d);
    let l1 = |a: [L; 3]| a[0].abs().add(a[1].abs()).add(a[2].abs());
    let t_err = L::splat(crate::ray::gamma(12)).mul(l1(m.s).add(m.t.mul(l1(d)))).mul(l1(e1)).mul(l1(e2)).mul(m.inv.abs());
    (L::pass(m.u, m.v, m.t, tmin, tmax) & L::not_le(m.t, t_err), m.t, m.u, m.v)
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
    fn abs(self) -> Self {
        self.map(f32::abs)
    }
    #[inline(always)]
    fn not_le(a: Self, b: Self) -> u32 {
        let mut m = 0;
        for i in 0..8 {
            m |= (!(a[i] <= b[i]) as u32) << i;
        }
        m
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
         $and:ident, $andnot:ident, $movemask:ident, ge: $ge:expr, le: $le:expr, lt: $lt:expr, nle: $nle:expr) => {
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
                fn abs(self) -> Self {
                    $t(unsafe { $andnot($set1(-0.0), self.0) })
                }
                #[inline(always)]
                fn not_le(a: Self, b: Self) -> u32 {
                    unsafe {
                        let nle = $nle;
                        $movemask(nle(a.0, b.0)) as u32
                    }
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

    // Ordered comparisons throughout (a NaN lane fails), but `nle`: not (a ≤ b), true on NaN.
    lanes_impl!(Sse4, _mm_set1_ps, _mm_mul_ps, _mm_sub_ps, _mm_add_ps, _mm_div_ps, _mm_setzero_ps,
        _mm_and_ps, _mm_andnot_ps, _mm_movemask_ps,
        ge: |a, b| _mm_cmpge_ps(a, b), le: |a, b| _mm_cmple_ps(a, b), lt: |a, b| _mm_cmplt_ps(a, b),
        nle: |a, b| _mm_cmpnle_ps(a, b));
    lanes_impl!(Avx8, _mm256_set1_ps, _mm256_mul_ps, _mm256_sub_ps, _mm256_add_ps, _mm256_div_ps,
        _mm256_setzero_ps, _mm256_and_ps, _mm256_andnot_ps, _mm256_movemask_ps,
        ge: |a, b| _mm256_cmp_ps::<_CMP_GE_OQ>(a, b), le: |a, b| _mm256_cmp_ps::<_CMP_LE_OQ>(a, b),
        lt: |a, b| _mm256_cmp_ps::<_CMP_LT_OQ>(a, b), nle: |a, b| _mm256_cmp_ps::<_CMP_NLE_UQ>(a, b));
}

#[cfg(test)]
mod tests {
    use super::super::{intersect_tri, TriData};
    use super::*;
    use glam::{Vec3, Vec3A};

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

    /// `hits` on eight rays against one triangle, portable and AVX2 lanes, against the scalar
    /// test ray by ray: the same verdict and the same `t`, `u`, `v` bits. The rays start on the
    /// triangle's plane (t ≈ 0, where the rounding-error rejection decides), near it, and far
    /// from it, at random, vertex and edge targets; some triangles are degenerate (det = 0).
    #[test]
    fn lane_hits_are_the_scalar_test() {
        let mut rng = Rng(11);
        let (mut accepted, mut err_rejected) = (0, 0);
        for case in 0..4000 {
            let (p0, p1, p2) = (rng.v(), rng.v(), rng.v());
            let p2 = if case % 50 == 0 { p0 + (p1 - p0) * 0.5 } else { p2 };
            let tri = TriData::new(p0, p1, p2);
            let mut o = [[0f32; 8]; 3];
            let mut d = [[0f32; 8]; 3];
            let tmin = [0.0f32; 8];
            let mut tmax = [f32::INFINITY; 8];
            for i in 0..8 {
                let (a, b) = (rng.f32(), rng.f32());
                let on = match i % 4 {
                    0 => p0,
                    1 => p0 + (p1 - p0) * a,
                    _ => p0 + (p1 - p0) * (a * 0.5) + (p2 - p0) * (b * 0.5),
                };
                let dir = rng.v().normalize();
                // On the surface (t ≈ 0), just off it, or a unit away along -dir.
                let back = [0.0, 1e-7, 1e-3, 1.0][(case / 4 + i) % 4];
                let org = on - dir * back;
                for k in 0..3 {
                    o[k][i] = org[k];
                    d[k][i] = dir[k];
                }
                if i == 7 {
                    tmax[i] = back * 0.5; // a hit beyond tmax must not count
                }
            }
            let want: Vec<Option<(f32, f32, f32)>> = (0..8)
                .map(|i| intersect_tri(&tri, Vec3A::new(o[0][i], o[1][i], o[2][i]), Vec3A::new(d[0][i], d[1][i], d[2][i]), tmin[i], tmax[i]))
                .collect();
            let check = |(m, t, u, v): (u32, F8, F8, F8)| {
                for i in 0..8 {
                    let got = (m >> i & 1 != 0).then(|| (t[i].to_bits(), u[i].to_bits(), v[i].to_bits()));
                    assert_eq!(got, want[i].map(|(t, u, v)| (t.to_bits(), u.to_bits(), v.to_bits())), "case {case} lane {i}");
                }
            };
            let s = F8::splat;
            let (v0, e1, e2) = (tri.v0, tri.e1, tri.e2);
            check(hits([s(v0.x), s(v0.y), s(v0.z)], [s(e1.x), s(e1.y), s(e1.z)], [s(e2.x), s(e2.y), s(e2.z)], o, d, tmin, tmax));
            #[cfg(target_arch = "x86_64")]
            if is_x86_feature_detected!("avx2") {
                // SAFETY: AVX2 checked just above.
                let r = unsafe { avx2_hits(&tri, &o, &d, &tmin, &tmax) };
                check(r);
            }
            let cand = candidates([s(v0.x), s(v0.y), s(v0.z)], [s(e1.x), s(e1.y), s(e1.z)], [s(e2.x), s(e2.y), s(e2.z)], o, d, s(0.0), tmax);
            for (i, w) in want.iter().enumerate() {
                accepted += w.is_some() as usize;
                err_rejected += (w.is_none() && cand >> i & 1 != 0) as usize;
            }
        }
        // Both verdicts must occur, the rounding-error rejection included.
        assert!(accepted > 1000 && err_rejected > 100, "accepted {accepted}, rejected by t_err {err_rejected}");
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_hits(tri: &TriData, o: &[F8; 3], d: &[F8; 3], tmin: &F8, tmax: &F8) -> (u32, F8, F8, F8) {
        use std::arch::x86_64::{_mm256_loadu_ps, _mm256_storeu_ps};
        let s = Avx8::splat;
        // SAFETY: 8-float arrays; unaligned loads and stores.
        let ld = |a: &F8| Avx8(unsafe { _mm256_loadu_ps(a.as_ptr()) });
        let st = |x: Avx8| {
            let mut a = [0f32; 8];
            unsafe { _mm256_storeu_ps(a.as_mut_ptr(), x.0) };
            a
        };
        let (v0, e1, e2) = (tri.v0, tri.e1, tri.e2);
        let (m, t, u, v) = hits(
            [s(v0.x), s(v0.y), s(v0.z)],
            [s(e1.x), s(e1.y), s(e1.z)],
            [s(e2.x), s(e2.y), s(e2.z)],
            [ld(&o[0]), ld(&o[1]), ld(&o[2])],
            [ld(&d[0]), ld(&d[1]), ld(&d[2])],
            ld(tmin),
            ld(tmax),
        );
        (m, st(t), st(u), st(v))
    }
}
