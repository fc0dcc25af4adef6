//! The one FFT of the crate: an in-place iterative radix-2 Cooley–Tukey transform on split
//! real/imaginary f64 arrays (Cooley & Tukey 1965; bit-reversal permutation, then butterflies
//! with twiddles computed directly rather than by recurrence, so rounding stays at f64 level).
//! Used by the diffraction PSF (`psf`: pupil function → PSF) and by the registration check's
//! phase correlation (`fusion::measure`). Sizes are powers of two; nothing here is hot enough
//! to need a planner or SIMD.

/// In-place iterative radix-2 FFT of `re`/`im` (length a power of two) with kernel
/// exp(sign · 2πi k n / N), unnormalised.
pub fn fft_in_place(re: &mut [f64], im: &mut [f64], sign: f64) {
    let n = re.len();
    assert!(n.is_power_of_two() && im.len() == n);
    let mut j = 0usize;
    for i in 1..n {
        let mut bit = n >> 1;
        while j & bit != 0 {
            j ^= bit;
            bit >>= 1;
        }
        j |= bit;
        if i < j {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let ang = sign * 2.0 * std::f64::consts::PI / len as f64;
        let half = len / 2;
        // Twiddles computed directly (not by recurrence) to keep rounding at f64 level.
        let tw: Vec<(f64, f64)> = (0..half).map(|k| (ang * k as f64).sin_cos()).map(|(s, c)| (c, s)).collect();
        for start in (0..n).step_by(len) {
            for (k, &(wr, wi)) in tw.iter().enumerate() {
                let (a, b) = (start + k, start + k + half);
                let (xr, xi) = (re[b] * wr - im[b] * wi, re[b] * wi + im[b] * wr);
                re[b] = re[a] - xr;
                im[b] = im[a] - xi;
                re[a] += xr;
                im[a] += xi;
            }
        }
        len <<= 1;
    }
}

/// 2-D FFT of an n × n row-major array (rows, then columns).
pub fn fft2_in_place(re: &mut [f64], im: &mut [f64], n: usize, sign: f64) {
    for r in 0..n {
        fft_in_place(&mut re[r * n..(r + 1) * n], &mut im[r * n..(r + 1) * n], sign);
    }
    let (mut cr, mut ci) = (vec![0.0; n], vec![0.0; n]);
    for c in 0..n {
        for r in 0..n {
            cr[r] = re[r * n + c];
            ci[r] = im[r * n + c];
        }
        fft_in_place(&mut cr, &mut ci, sign);
        for r in 0..n {
            re[r * n + c] = cr[r];
            im[r * n + c] = ci[r];
        }
    }
}

