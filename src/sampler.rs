//! Per-sample random numbers, seeded from (pixel, sample index, seed) only, so an image does not
//! depend on the thread count or the order in which pixels are rendered.
//!
//! ## Sobol' (default)
//! A 64-dimensional Sobol' sequence with the direction numbers of S. Joe and F. Y. Kuo,
//! "Constructing Sobol sequences with better two-dimensional projections", SIAM J. Sci. Comput.
//! 30, 2635–2654 (2008), file `new-joe-kuo-6.21201` (dimensions 2–64 transcribed into
//! [`JOE_KUO`]; dimension 1 is van der Corput). Points are generated in natural (not Gray-code)
//! order: point i is the XOR of the direction numbers selected by the bits of i.
//!
//! Randomisation follows B. Burley, "Practical Hash-based Owen Scrambling", JCGT 9(4), 2020:
//! - the sample index is shuffled per pixel by a nested uniform (Owen) scramble of its bits, so
//!   neighbouring pixels use different, decorrelated parts of the sequence. For i < 2^k this maps
//!   the first 2^k indices onto one aligned block of 2^k indices, and such a block of a Sobol'
//!   sequence is a digitally shifted copy of the first one, so every power-of-two prefix of a
//!   pixel's samples keeps the net (stratification) properties;
//! - every value is Owen-scrambled with a seed hashed from (pixel, dimension, seed). The 32
//!   scrambled bits are completed with 21 hashed random low bits (what a full-depth Owen
//!   scramble does to digits beyond the sequence's precision).
//!
//! The Owen scramble is the Laine–Karras style hash permutation of reversed bits
//! (Burley 2020, §3–4); each output bit depends only on the more significant input bits and the
//! seed, which is exactly a nested uniform scramble in base 2.
//!
//! Dimensions ≥ 64 and sample indices ≥ 2^32 fall back to hashed independent numbers.
//! The camera consumes dimensions 0–3 (pixel jitter 2, pupil 2), the integrator the rest; with
//! diffraction the camera takes 0–5 (the PSF offset 4–5, or through focus 2–3 with the pupil on
//! 4–5: `render.rs`).
//!
//! ## Independent
//! Every (pixel, index, dimension, seed) is hashed to 53 random bits.

/// Which sample sequence to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SamplerKind {
    #[default]
    Sobol,
    Independent,
}

/// Number of Sobol' dimensions with direction numbers (beyond: hashed independent numbers).
pub const SOBOL_DIMENSIONS: usize = 64;

/// Joe–Kuo `new-joe-kuo-6.21201`, dimensions 2..=64, as (s = degree of the primitive polynomial,
/// a = its inner coefficients as bits, m_1..m_s initial direction numbers).
pub const JOE_KUO: [(u32, u32, &[u32]); SOBOL_DIMENSIONS - 1] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
    (6, 19, &[1, 1, 1, 15, 7, 5]),
    (6, 22, &[1, 3, 1, 15, 13, 25]),
    (6, 25, &[1, 1, 5, 5, 19, 61]),
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),
    (7, 7, &[1, 1, 3, 13, 7, 35, 63]),
    (7, 8, &[1, 3, 5, 9, 1, 25, 53]),
    (7, 14, &[1, 3, 1, 13, 9, 35, 107]),
    (7, 19, &[1, 3, 1, 5, 27, 61, 31]),
    (7, 21, &[1, 1, 5, 11, 19, 41, 61]),
    (7, 28, &[1, 3, 5, 3, 3, 13, 69]),
    (7, 31, &[1, 1, 7, 13, 1, 19, 1]),
    (7, 32, &[1, 3, 7, 5, 13, 19, 59]),
    (7, 37, &[1, 1, 3, 9, 25, 29, 41]),
    (7, 41, &[1, 3, 5, 13, 23, 1, 55]),
    (7, 42, &[1, 3, 7, 3, 13, 59, 17]),
    (7, 50, &[1, 3, 1, 3, 5, 53, 69]),
    (7, 55, &[1, 1, 5, 5, 23, 33, 13]),
    (7, 56, &[1, 1, 7, 7, 1, 61, 123]),
    (7, 59, &[1, 1, 7, 9, 13, 61, 49]),
    (7, 62, &[1, 3, 3, 5, 3, 55, 33]),
    (8, 14, &[1, 3, 1, 15, 31, 13, 49, 245]),
    (8, 21, &[1, 3, 5, 15, 31, 59, 63, 97]),
    (8, 22, &[1, 3, 1, 11, 11, 11, 77, 249]),
    (8, 38, &[1, 3, 1, 11, 27, 43, 71, 9]),
    (8, 47, &[1, 1, 7, 15, 21, 11, 81, 45]),
    (8, 49, &[1, 3, 7, 3, 25, 31, 65, 79]),
    (8, 50, &[1, 3, 1, 1, 19, 11, 3, 205]),
    (8, 52, &[1, 1, 5, 9, 19, 21, 29, 157]),
    (8, 56, &[1, 3, 7, 11, 1, 33, 89, 185]),
    (8, 67, &[1, 3, 3, 3, 15, 9, 79, 71]),
    (8, 70, &[1, 3, 7, 11, 15, 39, 119, 27]),
    (8, 84, &[1, 1, 3, 1, 11, 31, 97, 225]),
    (8, 97, &[1, 1, 1, 3, 23, 43, 57, 177]),
    (8, 103, &[1, 3, 7, 7, 17, 17, 37, 71]),
    (8, 115, &[1, 3, 1, 5, 27, 63, 123, 213]),
    (8, 122, &[1, 1, 3, 5, 11, 43, 53, 133]),
    (9, 8, &[1, 3, 5, 5, 29, 17, 47, 173, 479]),
    (9, 13, &[1, 3, 3, 11, 3, 1, 109, 9, 69]),
    (9, 16, &[1, 1, 1, 5, 17, 39, 23, 5, 343]),
    (9, 22, &[1, 3, 1, 5, 25, 15, 31, 103, 499]),
    (9, 25, &[1, 1, 1, 11, 11, 17, 63, 105, 183]),
    (9, 44, &[1, 1, 5, 11, 9, 29, 97, 231, 363]),
    (9, 47, &[1, 1, 5, 15, 19, 45, 41, 7, 383]),
    (9, 52, &[1, 3, 7, 7, 31, 19, 83, 137, 221]),
    (9, 55, &[1, 1, 1, 3, 23, 15, 111, 223, 83]),
    (9, 59, &[1, 1, 5, 13, 31, 15, 55, 25, 161]),
    (9, 62, &[1, 1, 3, 13, 25, 47, 39, 87, 257]),
];

/// Direction numbers V[dim][bit] (left-aligned, 32 bits), built at compile time with the
/// Bratley–Fox recurrence as Joe & Kuo state it:
/// V_i = V_{i−s} ⊕ (V_{i−s} >> s) ⊕ ⊕_{k=1}^{s−1} a_k V_{i−k}.
static DIRECTIONS: [[u32; 32]; SOBOL_DIMENSIONS] = build_directions();

const fn build_directions() -> [[u32; 32]; SOBOL_DIMENSIONS] {
    let mut v = [[0u32; 32]; SOBOL_DIMENSIONS];
    let mut j = 0;
    while j < 32 {
        v[0][j] = 1u32 << (31 - j);
        j += 1;
    }
    let mut d = 1;
    while d < SOBOL_DIMENSIONS {
        let (s, a, m) = JOE_KUO[d - 1];
        let s = s as usize;
        let mut i = 0;
        while i < 32 {
            if i < s {
                v[d][i] = m[i] << (31 - i);
            } else {
                let mut x = v[d][i - s] ^ (v[d][i - s] >> s);
                let mut k = 1;
                while k < s {
                    if (a >> (s - 1 - k)) & 1 == 1 {
                        x ^= v[d][i - k];
                    }
                    k += 1;
                }
                v[d][i] = x;
            }
            i += 1;
        }
        d += 1;
    }
    v
}

/// The direction numbers of one Sobol' dimension (0-based), left-aligned; `None` beyond the table.
pub fn sobol_direction_numbers(dim: usize) -> Option<&'static [u32; 32]> {
    DIRECTIONS.get(dim)
}

/// Unscrambled Sobol' point `index` (natural order) in dimension `dim` (0-based, < 64), as a
/// 32-bit fixed-point fraction.
pub fn sobol_u32(index: u32, dim: usize) -> u32 {
    // Branch-free over all 32 bits: the scrambled indices have random bits, so a data-dependent
    // branch per bit mispredicts about half the time (it was most of the render time).
    let v = &DIRECTIONS[dim];
    let mut x = 0u32;
    for (bit, d) in v.iter().enumerate() {
        x ^= d & 0u32.wrapping_sub((index >> bit) & 1);
    }
    x
}

/// Laine–Karras style permutation (Burley 2020, Listing 1 constants): each output bit depends on
/// the input bits at or below it and the seed; bijective.
/// One body for a single `u32` and for [`U32Lanes`] of several (`next_4d`).
#[inline(always)]
fn laine_karras<L: U32Lanes>(x: L, seed: L) -> L {
    let mut x = x.wrapping_add(seed);
    x = x.xor(x.wrapping_mul(L::splat(0x6c50_b47c)));
    x = x.xor(x.wrapping_mul(L::splat(0xb82f_1e52)));
    x = x.xor(x.wrapping_mul(L::splat(0xc7af_e638)));
    x.xor(x.wrapping_mul(L::splat(0x8d22_f6e6)))
}

/// The integer operations of the scramble on one `u32` or on lanes of them: wrapping (mod 2^32)
/// arithmetic, so any lane width gives the scalar bits.
trait U32Lanes: Copy {
    fn splat(x: u32) -> Self;
    fn xor(self, b: Self) -> Self;
    fn wrapping_add(self, b: Self) -> Self;
    fn wrapping_mul(self, b: Self) -> Self;
    fn reverse_bits(self) -> Self;
}

impl U32Lanes for u32 {
    #[inline(always)]
    fn splat(x: u32) -> Self {
        x
    }
    #[inline(always)]
    fn xor(self, b: Self) -> Self {
        self ^ b
    }
    #[inline(always)]
    fn wrapping_add(self, b: Self) -> Self {
        u32::wrapping_add(self, b)
    }
    #[inline(always)]
    fn wrapping_mul(self, b: Self) -> Self {
        u32::wrapping_mul(self, b)
    }
    #[inline(always)]
    fn reverse_bits(self) -> Self {
        u32::reverse_bits(self)
    }
}

/// Four lanes of [`next_4d`](PixelSampler::next_4d): loaded from a row of the interleaved
/// table, and turned into the values (`next_1d`'s conversion).
trait U32x4: U32Lanes {
    fn load(x: &[u32; 4]) -> Self;
    /// `((x << 21) | low) · 2^-53` per lane (`low < 2^21`).
    fn unit_f64(self, low: [u64; 4]) -> [f64; 4];
}

/// The portable lanes: plain arrays, the scalar operations per lane.
impl U32Lanes for [u32; 4] {
    #[inline(always)]
    fn splat(x: u32) -> Self {
        [x; 4]
    }
    #[inline(always)]
    fn xor(self, b: Self) -> Self {
        [self[0] ^ b[0], self[1] ^ b[1], self[2] ^ b[2], self[3] ^ b[3]]
    }
    #[inline(always)]
    fn wrapping_add(self, b: Self) -> Self {
        [self[0].wrapping_add(b[0]), self[1].wrapping_add(b[1]), self[2].wrapping_add(b[2]), self[3].wrapping_add(b[3])]
    }
    #[inline(always)]
    fn wrapping_mul(self, b: Self) -> Self {
        [self[0].wrapping_mul(b[0]), self[1].wrapping_mul(b[1]), self[2].wrapping_mul(b[2]), self[3].wrapping_mul(b[3])]
    }
    #[inline(always)]
    fn reverse_bits(self) -> Self {
        [self[0].reverse_bits(), self[1].reverse_bits(), self[2].reverse_bits(), self[3].reverse_bits()]
    }
}

impl U32x4 for [u32; 4] {
    #[inline(always)]
    fn load(x: &[u32; 4]) -> Self {
        *x
    }
    #[inline(always)]
    fn unit_f64(self, low: [u64; 4]) -> [f64; 4] {
        let f = |x: u32, low: u64| ((((x as u64) << 21) | low) as i64) as f64 * TWO_POW_M53;
        [f(self[0], low[0]), f(self[1], low[1]), f(self[2], low[2]), f(self[3], low[3])]
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{U32Lanes, U32x4, TWO_POW_M53};
    use std::arch::x86_64::*;

    /// Four SSE lanes, only for callers compiled with `avx2` (which implies the SSSE3 byte
    /// shuffle and SSE4.1 multiply used here): `PixelSampler::next_4d_avx2`.
    #[derive(Clone, Copy)]
    pub(super) struct Sse4u(__m128i);

    // SAFETY (every block): reached only from functions compiled with `avx2`, called after the
    // CPU reported it.
    impl U32Lanes for Sse4u {
        #[inline(always)]
        fn splat(x: u32) -> Self {
            Sse4u(unsafe { _mm_set1_epi32(x as i32) })
        }
        #[inline(always)]
        fn xor(self, b: Self) -> Self {
            Sse4u(unsafe { _mm_xor_si128(self.0, b.0) })
        }
        #[inline(always)]
        fn wrapping_add(self, b: Self) -> Self {
            Sse4u(unsafe { _mm_add_epi32(self.0, b.0) })
        }
        #[inline(always)]
        fn wrapping_mul(self, b: Self) -> Self {
            // The low 32 bits of each product: the wrapping multiply.
            Sse4u(unsafe { _mm_mullo_epi32(self.0, b.0) })
        }
        #[inline(always)]
        fn reverse_bits(self) -> Self {
            unsafe {
                // Bytes reversed within each lane, then the bits of every byte by nibble tables.
                let bytes = _mm_shuffle_epi8(self.0, _mm_setr_epi8(3, 2, 1, 0, 7, 6, 5, 4, 11, 10, 9, 8, 15, 14, 13, 12));
                let nib = _mm_set1_epi8(0x0f);
                let lo = _mm_and_si128(bytes, nib);
                let hi = _mm_and_si128(_mm_srli_epi16::<4>(bytes), nib);
                // rev4(n) << 4 and rev4(n) for n = 0..15.
                let rev_hi = _mm_setr_epi8(0x00, 0x80u8 as i8, 0x40, 0xc0u8 as i8, 0x20, 0xa0u8 as i8, 0x60, 0xe0u8 as i8, 0x10, 0x90u8 as i8, 0x50, 0xd0u8 as i8, 0x30, 0xb0u8 as i8, 0x70, 0xf0u8 as i8);
                let rev_lo = _mm_setr_epi8(0x0, 0x8, 0x4, 0xc, 0x2, 0xa, 0x6, 0xe, 0x1, 0x9, 0x5, 0xd, 0x3, 0xb, 0x7, 0xf);
                Sse4u(_mm_or_si128(_mm_shuffle_epi8(rev_hi, lo), _mm_shuffle_epi8(rev_lo, hi)))
            }
        }
    }

    impl U32x4 for Sse4u {
        #[inline(always)]
        fn load(x: &[u32; 4]) -> Self {
            // SAFETY: reads the 16 bytes of `x`.
            Sse4u(unsafe { _mm_loadu_si128(x.as_ptr() as *const __m128i) })
        }
        #[inline(always)]
        fn unit_f64(self, low: [u64; 4]) -> [f64; 4] {
            unsafe {
                // x and low are exact as 2^52 + n (n < 2^32); x · 2^21 + low < 2^53 is an exact
                // integer and × 2^-53 exact, so the value is the scalar conversion's bit for bit.
                let magic = _mm256_set1_epi64x(0x4330_0000_0000_0000);
                let two52 = _mm256_set1_pd(4_503_599_627_370_496.0);
                let x = _mm256_sub_pd(_mm256_castsi256_pd(_mm256_or_si256(_mm256_cvtepu32_epi64(self.0), magic)), two52);
                let l = _mm256_loadu_si256(low.as_ptr() as *const __m256i);
                let l = _mm256_sub_pd(_mm256_castsi256_pd(_mm256_or_si256(l, magic)), two52);
                let v = _mm256_mul_pd(_mm256_add_pd(_mm256_mul_pd(x, _mm256_set1_pd((1u64 << 21) as f64)), l), _mm256_set1_pd(TWO_POW_M53));
                let mut out = [0.0; 4];
                _mm256_storeu_pd(out.as_mut_ptr(), v);
                out
            }
        }
    }
}

/// Nested uniform (Owen) scramble in base 2 of a 32-bit fraction: bit b of the result is bit b
/// of `x` flipped by a function of the more significant bits and the seed.
#[inline]
pub fn owen_scramble(x: u32, seed: u32) -> u32 {
    laine_karras(x.reverse_bits(), seed).reverse_bits()
}

/// SplitMix64 finaliser: a strong 64-bit mixer for deriving seeds.
#[inline]
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Hash of four words, chained through the mixer (order matters, so no symmetric collisions).
#[inline]
fn hash4(a: u64, b: u64, c: u64, d: u64) -> u64 {
    let mut h = mix64(a ^ 0x243f_6a88_85a3_08d3);
    h = mix64(h ^ b.wrapping_mul(0x9e37_79b9_7f4a_7c15));
    h = mix64(h ^ c.wrapping_mul(0xc2b2_ae3d_27d4_eb4f));
    mix64(h ^ d.wrapping_mul(0x1656_67b1_9e37_79f9))
}

const TWO_POW_M53: f64 = 1.0 / (1u64 << 53) as f64;
// The definition's constants, for the tests that check the one-conversion form against it.
#[cfg(test)]
const TWO_POW_M32: f64 = 1.0 / (1u64 << 32) as f64;
#[cfg(test)]
const TWO_POW_M21: f64 = 1.0 / (1u64 << 21) as f64;

/// Byte tables of the bit-reversed Sobol' generator matrices, indexed by the bytes of the
/// *bit-reversed* point index: `t[dim][k][b]` is the XOR of the reversed direction numbers
/// selected by byte `b` at bit position `8k` of `reverse_bits(index)`. One point then costs four
/// table loads instead of 32 masked XORs; the output, being already bit-reversed, feeds the
/// Laine–Karras permutation without the first `reverse_bits` of [`owen_scramble`], and the input
/// being reversed lets the per-sample index shuffle skip its last `reverse_bits` (the shuffle
/// produces the reversed index first). The values are exactly those of [`sobol_u32`] (reversed).
struct SobolTables {
    t: Box<[[[u32; 256]; 4]; SOBOL_DIMENSIONS]>,
    /// Dimensions 0–3 (the camera's) interleaved: `t4[k][b][d] = t[d][k][b]`, so that
    /// [`PixelSampler::next_4d`] loads the four dimensions' entries of a byte as one row.
    t4: Box<[[[u32; 4]; 256]; 4]>,
}

fn sobol_tables() -> &'static SobolTables {
    static TABLES: std::sync::OnceLock<SobolTables> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let t: Vec<[[u32; 256]; 4]> = DIRECTIONS
            .iter()
            .map(|v| {
                let mut tab = [[0u32; 256]; 4];
                for (k, tk) in tab.iter_mut().enumerate() {
                    for (b, e) in tk.iter_mut().enumerate() {
                        let mut x = 0u32;
                        for bit in 0..8 {
                            // Bit 8k + bit of the reversed index is bit 31 − (8k + bit) of the index.
                            if (b >> bit) & 1 == 1 {
                                x ^= v[31 - (8 * k + bit)].reverse_bits();
                            }
                        }
                        *e = x;
                    }
                }
                tab
            })
            .collect();
        let t: Box<[[[u32; 256]; 4]; SOBOL_DIMENSIONS]> = match t.into_boxed_slice().try_into() {
            Ok(b) => b,
            Err(_) => unreachable!("DIRECTIONS has SOBOL_DIMENSIONS rows"),
        };
        let mut t4 = Box::new([[[0u32; 4]; 256]; 4]);
        for (k, rows) in t4.iter_mut().enumerate() {
            for (b, row) in rows.iter_mut().enumerate() {
                *row = std::array::from_fn(|d| t[d][k][b]);
            }
        }
        SobolTables { t, t4 }
    })
}

impl SobolTables {
    /// `sobol_u32(rev_index.reverse_bits(), dim).reverse_bits()`, for `dim < SOBOL_DIMENSIONS`.
    #[inline(always)]
    fn reversed(&self, rev_index: u32, dim: usize) -> u32 {
        let t = &self.t[dim];
        t[0][(rev_index & 0xff) as usize]
            ^ t[1][((rev_index >> 8) & 0xff) as usize]
            ^ t[2][((rev_index >> 16) & 0xff) as usize]
            ^ t[3][(rev_index >> 24) as usize]
    }
}

/// Dimensions whose scramble hash is cached per pixel (the camera's 4–6 and the first bounce's
/// six fit; later dimensions hash on every call, as before).
const CACHED_DIMS: usize = 16;

/// Scramble hash of one dimension from the pixel hash.
#[inline(always)]
fn dimension_hash(pixel_hash: u64, dim: u32) -> u64 {
    mix64(pixel_hash ^ (dim as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15))
}

/// `owen_scramble(sample_index as u32, seed).reverse_bits()` with the seed from the pixel hash:
/// the Laine–Karras output is the reversed shuffled index, which the tables take directly.
#[inline(always)]
fn shuffled_reversed(sample_index: u64, pixel_hash: u64) -> u32 {
    laine_karras((sample_index as u32).reverse_bits(), (pixel_hash >> 32) as u32)
}

/// The random-number source for one camera sample.
#[derive(Clone)]
pub struct PixelSampler {
    kind: SamplerKind,
    pixel: u64,
    index: u64,
    seed: u64,
    dim: u32,
    /// Per-pixel hash of (pixel, seed), the root of every scramble seed.
    pixel_hash: u64,
    /// The shuffled Sobol' index, bit-reversed (valid when `index < 2^32`).
    rev_sobol_index: u32,
    /// `index < 2^32`: the Sobol' path applies (else hashed independent numbers).
    sobol_ok: bool,
    /// Bit d set: `dim_hash[d]` holds dimension d's scramble hash, which depends on the pixel
    /// and seed only, so it is computed once per pixel instead of once per sample.
    cached: u32,
    dim_hash: [u64; CACHED_DIMS],
    tables: &'static SobolTables,
}

impl std::fmt::Debug for PixelSampler {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PixelSampler")
            .field("kind", &self.kind)
            .field("pixel", &self.pixel)
            .field("index", &self.index)
            .field("seed", &self.seed)
            .field("dim", &self.dim)
            .finish()
    }
}

impl PixelSampler {
    #[inline]
    pub fn new(kind: SamplerKind, pixel_index: u64, sample_index: u64, seed: u64) -> Self {
        let pixel_hash = hash4(seed, pixel_index, 0x5eed, 0);
        PixelSampler {
            kind,
            pixel: pixel_index,
            index: sample_index,
            seed,
            dim: 0,
            pixel_hash,
            rev_sobol_index: shuffled_reversed(sample_index, pixel_hash),
            sobol_ok: sample_index <= u32::MAX as u64,
            cached: 0,
            dim_hash: [0; CACHED_DIMS],
            tables: sobol_tables(),
        }
    }

    /// Re-seed this sampler for another sample index of the same pixel and seed: the same
    /// state as `PixelSampler::new(kind, pixel, sample_index, seed)`, without re-hashing the
    /// pixel (the render driver reuses one sampler per pixel).
    #[inline]
    pub fn start_sample(&mut self, sample_index: u64) {
        self.index = sample_index;
        self.dim = 0;
        self.rev_sobol_index = shuffled_reversed(sample_index, self.pixel_hash);
        self.sobol_ok = sample_index <= u32::MAX as u64;
    }

    /// Advance past `n` dimensions without computing them (a caller that does not need a
    /// dimension of its fixed layout skips it, so later dimensions keep their values).
    #[inline]
    pub fn skip(&mut self, n: u32) {
        self.dim = self.dim.wrapping_add(n);
    }

    pub fn kind(&self) -> SamplerKind {
        self.kind
    }

    /// The dimension the next call to [`next_1d`](Self::next_1d) draws.
    pub fn dimension(&self) -> u32 {
        self.dim
    }

    /// Hashed independent number in [0, 1) for (pixel, index, dimension, seed).
    fn independent(&self, dim: u32) -> f64 {
        let h = hash4(self.seed ^ 0x1d3f_0001, self.pixel, self.index, dim as u64);
        (h >> 11) as f64 * TWO_POW_M53
    }

    /// Next dimension in [0, 1).
    #[inline]
    pub fn next_1d(&mut self) -> f64 {
        let dim = self.dim;
        self.dim = self.dim.wrapping_add(1);
        match self.kind {
            SamplerKind::Independent => self.independent(dim),
            SamplerKind::Sobol => {
                if (dim as usize) >= SOBOL_DIMENSIONS || !self.sobol_ok {
                    return self.independent(dim);
                }
                let h = self.dim_hash(dim);
                // owen_scramble(sobol_u32(..)) with the first reversal folded into the table.
                let x = laine_karras(self.tables.reversed(self.rev_sobol_index, dim as usize), h as u32).reverse_bits();
                // 21 hashed low bits below the 32 scrambled ones: x · 2^21 + low < 2^53 is exact,
                // so this is the same f64 as (x + low · 2^-21) · 2^-32, in one conversion. They
                // only dither below 2^-32, so the scramble seed's unused high bits suffice.
                let low = h >> 43;
                ((((x as u64) << 21) | low) as i64) as f64 * TWO_POW_M53
            }
        }
    }

    /// The scramble hash of dimension `dim` (< 64): cached per pixel for the first
    /// [`CACHED_DIMS`].
    #[inline(always)]
    fn dim_hash(&mut self, dim: u32) -> u64 {
        let d = dim as usize;
        if d < CACHED_DIMS {
            if self.cached & (1 << d) != 0 {
                return self.dim_hash[d];
            }
            let h = dimension_hash(self.pixel_hash, dim);
            self.dim_hash[d] = h;
            self.cached |= 1 << d;
            return h;
        }
        dimension_hash(self.pixel_hash, dim)
    }

    #[inline]
    pub fn next_2d(&mut self) -> (f64, f64) {
        let a = self.next_1d();
        (a, self.next_1d())
    }

    /// The next four dimensions, bit for bit what four [`next_1d`](Self::next_1d) calls return,
    /// computed lane-wise: the camera's pixel jitter and pupil point (dimensions 0–3) of every
    /// sample. Inlined into the render loop's AVX2 copy the four table lookups, Laine–Karras
    /// permutations and bit reversals run side by side (integer operations, so any order or
    /// width gives the same bits) instead of four out-of-line calls of ≈ 63 instructions
    /// each (callgrind, README "Speed"). Falls back to `next_1d` where a lane would leave the
    /// Sobol' table path (index ≥ 2^32, dimensions beyond the cached ones, independent sampling).
    #[inline(always)]
    pub fn next_4d(&mut self) -> [f64; 4] {
        self.next_4d_with::<[u32; 4]>()
    }

    /// [`next_4d`](Self::next_4d) in SSE lanes (the same values: integer operations), for the
    /// render loop's AVX2 copy (inlined there).
    ///
    /// # Safety
    /// The CPU must support avx2; call it from code compiled with `avx2` (`render_row_avx2`).
    #[cfg(target_arch = "x86_64")]
    // Always inlined, without a target feature of its own (which Rust would not let it force
    // inline): its intrinsics become single instructions inside the AVX2 caller.
    #[inline(always)]
    pub unsafe fn next_4d_avx2(&mut self) -> [f64; 4] {
        self.next_4d_with::<x86::Sse4u>()
    }

    #[inline(always)]
    fn next_4d_with<L: U32x4>(&mut self) -> [f64; 4] {
        let d0 = self.dim as usize;
        if self.kind != SamplerKind::Sobol || !self.sobol_ok || d0 + 4 > CACHED_DIMS {
            return [self.next_1d(), self.next_1d(), self.next_1d(), self.next_1d()];
        }
        self.dim += 4;
        let mask = 0xf_u32 << d0;
        if self.cached & mask != mask {
            self.cache_hashes(d0, mask);
        }
        let h: [u64; 4] = [self.dim_hash[d0], self.dim_hash[d0 + 1], self.dim_hash[d0 + 2], self.dim_hash[d0 + 3]];
        let r = self.rev_sobol_index;
        let b = [(r & 0xff) as usize, ((r >> 8) & 0xff) as usize, ((r >> 16) & 0xff) as usize, (r >> 24) as usize];
        if d0 == 0 {
            // The camera's dimensions: one interleaved row per index byte, the four lanes at once.
            let t = &self.tables.t4;
            let x = L::load(&t[0][b[0]]).xor(L::load(&t[1][b[1]])).xor(L::load(&t[2][b[2]])).xor(L::load(&t[3][b[3]]));
            let seed = L::load(&[h[0] as u32, h[1] as u32, h[2] as u32, h[3] as u32]);
            return laine_karras(x, seed).reverse_bits().unit_f64([h[0] >> 43, h[1] >> 43, h[2] >> 43, h[3] >> 43]);
        }
        let tables: &[[[u32; 256]; 4]; 4] = match self.tables.t[d0..d0 + 4].try_into() {
            Ok(t) => t,
            Err(_) => unreachable!("d0 + 4 <= CACHED_DIMS <= SOBOL_DIMENSIONS"),
        };
        // Written out per lane: `std::array::from_fn` here stayed an out-of-line, portable
        // call from the render loop's AVX2 copy (≈ 114 instructions per sample, callgrind).
        [
            sobol_value(&tables[0], b, h[0]),
            sobol_value(&tables[1], b, h[1]),
            sobol_value(&tables[2], b, h[2]),
            sobol_value(&tables[3], b, h[3]),
        ]
    }

    /// Fills the scramble hashes of dimensions d0..d0 + 4 (`mask` their bits): once per pixel,
    /// so out of line (the lane path of `next_4d` then inlines into the render loop).
    #[cold]
    #[inline(never)]
    fn cache_hashes(&mut self, d0: usize, mask: u32) {
        for d in d0..d0 + 4 {
            self.dim_hash[d] = dimension_hash(self.pixel_hash, d as u32);
        }
        self.cached |= mask;
    }

    /// Where this sampler's current sample stands: [`resume`](Self::resume) returns to it
    /// without re-shuffling the index (the render loop re-seeds each path of a batch at the
    /// dimension its camera ray stopped at).
    #[inline(always)]
    pub fn sample_state(&self) -> SampleState {
        SampleState { index: self.index, rev_sobol_index: self.rev_sobol_index, sobol_ok: self.sobol_ok, dim: self.dim }
    }

    /// Back to `state` (taken from this sampler, [`sample_state`](Self::sample_state)): the
    /// same state as `start_sample(state's index)` followed by `skip(state's dimension)`.
    #[inline(always)]
    pub fn resume(&mut self, state: SampleState) {
        self.index = state.index;
        self.rev_sobol_index = state.rev_sobol_index;
        self.sobol_ok = state.sobol_ok;
        self.dim = state.dim;
    }
}

/// A sample's place in a [`PixelSampler`] (index, its shuffled form, dimension).
#[derive(Clone, Copy, Debug, Default)]
pub struct SampleState {
    index: u64,
    rev_sobol_index: u32,
    sobol_ok: bool,
    dim: u32,
}

/// One lane of [`PixelSampler::next_4d`]: the table lookup of the reversed index's bytes `b`,
/// the scramble with hash `h` and the conversion, as `next_1d` does them.
#[inline(always)]
fn sobol_value(t: &[[u32; 256]; 4], b: [usize; 4], h: u64) -> f64 {
    let x = laine_karras(t[0][b[0]] ^ t[1][b[1]] ^ t[2][b[2]] ^ t[3][b[3]], h as u32).reverse_bits();
    ((((x as u64) << 21) | (h >> 43)) as i64) as f64 * TWO_POW_M53
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table path equals the definition: owen_scramble(sobol_u32(shuffled index, dim)).
    #[test]
    fn table_path_equals_direct_sobol_and_scramble() {
        for pixel in [0u64, 1, 77, 123_456] {
            for index in [0u64, 1, 2, 3, 31, 1000, 65_535, 4_000_000_000] {
                let mut s = PixelSampler::new(SamplerKind::Sobol, pixel, index, 3);
                let ph = hash4(3, pixel, 0x5eed, 0);
                let si = owen_scramble(index as u32, (ph >> 32) as u32);
                for dim in 0..SOBOL_DIMENSIONS as u64 {
                    let h = mix64(ph ^ (dim + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15));
                    let x = owen_scramble(sobol_u32(si, dim as usize), h as u32);
                    let want = (x as f64 + (h >> 43) as f64 * TWO_POW_M21) * TWO_POW_M32;
                    assert_eq!(s.next_1d().to_bits(), want.to_bits(), "pixel {pixel} index {index} dim {dim}");
                }
            }
        }
    }

    /// `next_4d` returns what four `next_1d` calls do, from any dimension (the lane-wise path
    /// and its fallbacks: beyond the cached dimensions, index ≥ 2^32, independent sampling),
    /// with the cache warm or cold, and leaves the sampler at the same dimension.
    #[test]
    fn next_4d_equals_four_next_1d() {
        for kind in [SamplerKind::Sobol, SamplerKind::Independent] {
            for pixel in [0u64, 5, 91_234] {
                for index in [0u64, 1, 7, 63, 1 << 20, u32::MAX as u64, 1 << 33] {
                    for start in 0..20u32 {
                        let mut a = PixelSampler::new(kind, pixel, index, 13);
                        let mut b = a.clone();
                        for round in 0..2 {
                            a.start_sample(index);
                            b.start_sample(index);
                            a.skip(start);
                            b.skip(start);
                            let mut c = a.clone();
                            let four = a.next_4d();
                            let one = [b.next_1d(), b.next_1d(), b.next_1d(), b.next_1d()];
                            #[cfg(target_arch = "x86_64")]
                            if std::is_x86_feature_detected!("avx2") {
                                // SAFETY: the CPU has avx2 (checked).
                                let lanes = unsafe { c.next_4d_avx2() };
                                assert_eq!(lanes.map(f64::to_bits), one.map(f64::to_bits), "SSE lanes: {kind:?} pixel {pixel} index {index} dim {start}");
                                assert_eq!(c.dimension(), b.dimension());
                            }
                            let _ = &mut c;
                            assert_eq!(four.map(f64::to_bits), one.map(f64::to_bits), "{kind:?} pixel {pixel} index {index} dim {start} round {round}");
                            assert_eq!(a.dimension(), b.dimension());
                            assert_eq!(a.next_1d().to_bits(), b.next_1d().to_bits());
                        }
                    }
                }
            }
        }
    }

    /// The SSE lanes' integer operations and conversion equal the scalar ones on edge and
    /// pseudo-random words (the table path above reaches few of them).
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn sse_lanes_equal_scalar_operations() {
        if !std::is_x86_feature_detected!("avx2") {
            return;
        }
        #[target_feature(enable = "avx2")]
        unsafe fn check(x: [u32; 4], y: [u32; 4], low: [u64; 4]) {
            let (a, b) = (x86::Sse4u::load(&x), x86::Sse4u::load(&y));
            let out = |l: x86::Sse4u| l.unit_f64([0; 4]).map(|f| (f / TWO_POW_M53) as u64 >> 21);
            assert_eq!(out(a.reverse_bits()), x.reverse_bits().map(|v| v as u64));
            assert_eq!(out(a.wrapping_mul(b)), x.wrapping_mul(y).map(|v| v as u64));
            assert_eq!(out(laine_karras(a, b)), laine_karras(x, y).map(|v| v as u64));
            assert_eq!(a.unit_f64(low).map(f64::to_bits), x.unit_f64(low).map(f64::to_bits));
        }
        let mut z = 0x1234_5678_9abc_def0u64;
        let mut next = || {
            z = mix64(z.wrapping_add(0x9e37_79b9_7f4a_7c15));
            z
        };
        let edges = [0u32, 1, 0x8000_0000, u32::MAX, 0x0f0f_0f0f, 0xdead_beef];
        for i in 0..2000 {
            let x: [u32; 4] = std::array::from_fn(|k| if i < 6 { edges[(i + k) % 6] } else { next() as u32 });
            let y: [u32; 4] = std::array::from_fn(|_| next() as u32);
            let low: [u64; 4] = std::array::from_fn(|k| if i < 6 && k == 0 { (1 << 21) - 1 } else { next() >> 43 });
            // SAFETY: the CPU has avx2 (checked above).
            unsafe { check(x, y, low) };
        }
    }

    /// `resume` returns to a saved sample as `start_sample` + `skip` do, after other samples of
    /// the pixel ran in between (the render loop's batches).
    #[test]
    fn resume_equals_start_sample_and_skip() {
        for kind in [SamplerKind::Sobol, SamplerKind::Independent] {
            for index in [0u64, 3, 1000, 1 << 33] {
                for dims in [0u32, 4, 6, 17] {
                    let mut a = PixelSampler::new(kind, 77, 0, 5);
                    a.start_sample(index);
                    a.skip(dims);
                    let saved = a.sample_state();
                    a.start_sample(index + 1);
                    a.next_4d();
                    a.resume(saved);
                    let mut b = PixelSampler::new(kind, 77, index, 5);
                    b.skip(dims);
                    for _ in 0..12 {
                        assert_eq!(a.next_1d().to_bits(), b.next_1d().to_bits(), "{kind:?} index {index} dims {dims}");
                    }
                }
            }
        }
    }

    /// `start_sample` reproduces `new`, and `skip` leaves later dimensions unchanged.
    #[test]
    fn start_sample_and_skip_match_fresh_samplers() {
        for kind in [SamplerKind::Sobol, SamplerKind::Independent] {
            let mut reused = PixelSampler::new(kind, 42, 0, 9);
            for index in [5u64, 0, 17, 1 << 33] {
                reused.start_sample(index);
                let mut fresh = PixelSampler::new(kind, 42, index, 9);
                let mut skipping = PixelSampler::new(kind, 42, index, 9);
                for dim in 0..80u32 {
                    let a = reused.next_1d();
                    let b = fresh.next_1d();
                    assert_eq!(a.to_bits(), b.to_bits());
                    if dim % 3 == 1 {
                        skipping.skip(1);
                    } else {
                        assert_eq!(skipping.next_1d().to_bits(), b.to_bits());
                    }
                }
            }
        }
    }
}
