//! f64 arithmetic written once over lanes: the camera ray of one sample (`f64`, one lane) and of
//! the render loop's batch of four (`[f64; 4]` portable, [`Avx4`] in the loop's AVX2 copy); the
//! film's four Welford channels (R, G, B, Y) use the four-lane types too.
//!
//! Why one generic body (issue 13): the batch's four camera rays are independent, so their f64
//! arithmetic fits one AVX2 instruction per operation; a second, hand-vectorised copy of the
//! camera would be a second place for every future change and a chance to get one operand
//! order wrong. Every lane type implements the operations as single IEEE-754 operations
//! (add, sub, mul, div, sqrt are correctly rounded; abs and neg touch the sign bit only), and
//! Rust never contracts them into FMAs or reorders them, so each lane computes the bits the
//! scalar `f64` instance computes. Branches become masks: both sides are computed and the lane's
//! own side is selected, which changes no value.

/// Lane-wise f64 operations and the comparisons the camera needs (ordered: a NaN lane is false).
pub trait F64Lanes: Copy {
    type Mask: Copy;
    fn splat(x: f64) -> Self;
    fn add(self, b: Self) -> Self;
    fn sub(self, b: Self) -> Self;
    fn mul(self, b: Self) -> Self;
    fn div(self, b: Self) -> Self;
    fn sqrt(self) -> Self;
    fn abs(self) -> Self;
    fn neg(self) -> Self;
    fn gt(self, b: Self) -> Self::Mask;
    fn lt(self, b: Self) -> Self::Mask;
    fn eq(self, b: Self) -> Self::Mask;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// `m ? a : b` per lane.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// `x.is_finite()` per lane.
    #[inline(always)]
    fn finite(self) -> Self::Mask {
        self.abs().lt(Self::splat(f64::INFINITY))
    }
    /// `a.x·b.x + a.y·b.y + a.z·b.z` in glam's order (left to right).
    #[inline(always)]
    fn dot(a: [Self; 3], b: [Self; 3]) -> Self {
        a[0].mul(b[0]).add(a[1].mul(b[1])).add(a[2].mul(b[2]))
    }
}

/// Four lanes that come from and go back to arrays (the render loop's batch).
pub trait F64x4: F64Lanes {
    fn from_array(x: [f64; 4]) -> Self;
    fn to_array(self) -> [f64; 4];
    /// Bit i set where lane i of `m` is true.
    fn mask_bits(m: Self::Mask) -> u32;
}

impl F64Lanes for f64 {
    type Mask = bool;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        self + b
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        self - b
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        self * b
    }
    #[inline(always)]
    fn div(self, b: Self) -> Self {
        self / b
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline(always)]
    fn neg(self) -> Self {
        -self
    }
    #[inline(always)]
    fn gt(self, b: Self) -> bool {
        self > b
    }
    #[inline(always)]
    fn lt(self, b: Self) -> bool {
        self < b
    }
    #[inline(always)]
    fn eq(self, b: Self) -> bool {
        self == b
    }
    #[inline(always)]
    fn and(a: bool, b: bool) -> bool {
        a & b
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn finite(self) -> bool {
        self.is_finite()
    }
}

/// The portable four lanes: the scalar operation per lane.
impl F64Lanes for [f64; 4] {
    type Mask = [bool; 4];
    #[inline(always)]
    fn splat(x: f64) -> Self {
        [x; 4]
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] + b[i])
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] - b[i])
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] * b[i])
    }
    #[inline(always)]
    fn div(self, b: Self) -> Self {
        std::array::from_fn(|i| self[i] / b[i])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|x| -x)
    }
    #[inline(always)]
    fn gt(self, b: Self) -> [bool; 4] {
        std::array::from_fn(|i| self[i] > b[i])
    }
    #[inline(always)]
    fn lt(self, b: Self) -> [bool; 4] {
        std::array::from_fn(|i| self[i] < b[i])
    }
    #[inline(always)]
    fn eq(self, b: Self) -> [bool; 4] {
        std::array::from_fn(|i| self[i] == b[i])
    }
    #[inline(always)]
    fn and(a: [bool; 4], b: [bool; 4]) -> [bool; 4] {
        std::array::from_fn(|i| a[i] & b[i])
    }
    #[inline(always)]
    fn select(m: [bool; 4], a: Self, b: Self) -> Self {
        std::array::from_fn(|i| if m[i] { a[i] } else { b[i] })
    }
}

impl F64x4 for [f64; 4] {
    #[inline(always)]
    fn from_array(x: [f64; 4]) -> Self {
        x
    }
    #[inline(always)]
    fn to_array(self) -> [f64; 4] {
        self
    }
    #[inline(always)]
    fn mask_bits(m: [bool; 4]) -> u32 {
        (m[0] as u32) | (m[1] as u32) << 1 | (m[2] as u32) << 2 | (m[3] as u32) << 3
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use x86::Avx4;

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{F64Lanes, F64x4};
    use std::arch::x86_64::*;

    /// Four AVX lanes: only for callers compiled with `avx2` (their CPU check is the contract).
    #[derive(Clone, Copy)]
    pub(crate) struct Avx4(__m256d);

    // SAFETY (every block): reached only from functions compiled with `avx2`
    // (`PupilCamera::generate_rays_4_avx2`, `PixelAccum::add_sample_avx2`), called after the
    // CPU reported it.
    impl F64Lanes for Avx4 {
        type Mask = __m256d;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Avx4(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        fn add(self, b: Self) -> Self {
            Avx4(unsafe { _mm256_add_pd(self.0, b.0) })
        }
        #[inline(always)]
        fn sub(self, b: Self) -> Self {
            Avx4(unsafe { _mm256_sub_pd(self.0, b.0) })
        }
        #[inline(always)]
        fn mul(self, b: Self) -> Self {
            Avx4(unsafe { _mm256_mul_pd(self.0, b.0) })
        }
        #[inline(always)]
        fn div(self, b: Self) -> Self {
            Avx4(unsafe { _mm256_div_pd(self.0, b.0) })
        }
        #[inline(always)]
        fn sqrt(self) -> Self {
            Avx4(unsafe { _mm256_sqrt_pd(self.0) })
        }
        #[inline(always)]
        fn abs(self) -> Self {
            Avx4(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        fn neg(self) -> Self {
            Avx4(unsafe { _mm256_xor_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        fn gt(self, b: Self) -> __m256d {
            unsafe { _mm256_cmp_pd::<_CMP_GT_OQ>(self.0, b.0) }
        }
        #[inline(always)]
        fn lt(self, b: Self) -> __m256d {
            unsafe { _mm256_cmp_pd::<_CMP_LT_OQ>(self.0, b.0) }
        }
        #[inline(always)]
        fn eq(self, b: Self) -> __m256d {
            unsafe { _mm256_cmp_pd::<_CMP_EQ_OQ>(self.0, b.0) }
        }
        #[inline(always)]
        fn and(a: __m256d, b: __m256d) -> __m256d {
            unsafe { _mm256_and_pd(a, b) }
        }
        #[inline(always)]
        fn select(m: __m256d, a: Self, b: Self) -> Self {
            Avx4(unsafe { _mm256_blendv_pd(b.0, a.0, m) })
        }
    }

    impl F64x4 for Avx4 {
        #[inline(always)]
        fn from_array(x: [f64; 4]) -> Self {
            // SAFETY: reads the 32 bytes of `x`.
            Avx4(unsafe { _mm256_loadu_pd(x.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f64; 4] {
            let mut out = [0.0; 4];
            // SAFETY: writes the 32 bytes of `out`.
            unsafe { _mm256_storeu_pd(out.as_mut_ptr(), self.0) };
            out
        }
        #[inline(always)]
        fn mask_bits(m: __m256d) -> u32 {
            unsafe { _mm256_movemask_pd(m) as u32 }
        }
    }
}
