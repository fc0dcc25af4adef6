//! Sampler tests: range, Sobol' construction (checked against the definition and against GF(2)
//! arithmetic done here independently), stratification after scrambling, convergence against the
//! independent sampler, reproducibility.

use tiltlens::sampler::{sobol_direction_numbers, sobol_u32, PixelSampler, SamplerKind, JOE_KUO, SOBOL_DIMENSIONS};

fn draw(kind: SamplerKind, pixel: u64, index: u64, seed: u64, dims: usize) -> Vec<f64> {
    let mut s = PixelSampler::new(kind, pixel, index, seed);
    (0..dims).map(|_| s.next_1d()).collect()
}

#[test]
fn values_lie_in_unit_interval() {
    for kind in [SamplerKind::Sobol, SamplerKind::Independent] {
        for pixel in [0u64, 1, 17, 123_456, u64::MAX] {
            for index in [0u64, 1, 2, 255, 65_535, u32::MAX as u64, 1 << 40] {
                for v in draw(kind, pixel, index, 7, 100) {
                    assert!((0.0..1.0).contains(&v), "{kind:?} pixel {pixel} index {index}: {v}");
                }
            }
        }
    }
}

/// Unscrambled points against hand evaluation of the definition x_i = ⊕_j bit_j(i) · V_j:
/// dim 0 is van der Corput; dim 1 (s = 1, m = 1): V = 0.1₂, 0.11₂, 0.101₂ (= 1/2, 3/4, 5/8);
/// dim 2 (s = 2, a = 1, m = 1, 3): V_1 = 0.1₂, V_2 = 0.11₂,
/// V_3 = V_1 ⊕ (V_1 >> 2) ⊕ V_2 = 0.1 ⊕ 0.001 ⊕ 0.11 = 0.011₂ = 3/8.
#[test]
fn sobol_matches_hand_evaluation() {
    let f = |i: u32, d: usize| sobol_u32(i, d) as f64 / 4_294_967_296.0;
    assert_eq!([f(0, 0), f(1, 0), f(2, 0), f(3, 0), f(4, 0)], [0.0, 0.5, 0.25, 0.75, 0.125]);
    assert_eq!([f(1, 1), f(2, 1), f(3, 1), f(4, 1)], [0.5, 0.75, 0.25, 0.625]);
    assert_eq!([f(1, 2), f(2, 2), f(4, 2)], [0.5, 0.75, 0.375]);
}

/// Order of x modulo p over GF(2) equals 2^s − 1 ⇔ p (degree s) is primitive.
fn is_primitive(p: u32, s: u32) -> bool {
    let period = (1u64 << s) - 1;
    let mut x: u32 = 1;
    for k in 1..=period {
        x <<= 1;
        if x & (1 << s) != 0 {
            x ^= p;
        }
        if x == 1 {
            return k == period;
        }
    }
    false
}

#[test]
fn joe_kuo_table_is_consistent() {
    // a encodes the inner coefficients: p = x^s + a_1 x^{s-1} + … + a_{s-1} x + 1.
    let mut by_degree: std::collections::BTreeMap<u32, Vec<u32>> = Default::default();
    for (row, &(s, a, m)) in JOE_KUO.iter().enumerate() {
        assert_eq!(m.len(), s as usize, "row {row}");
        for (k, &mk) in m.iter().enumerate() {
            assert!(mk % 2 == 1 && mk < (2 << k), "row {row}: m_{} = {mk} must be odd and < 2^{}", k + 1, k + 1);
        }
        let p = (1 << s) | (a << 1) | 1;
        assert!(is_primitive(p, s), "row {row}: polynomial {p:#b} is not primitive");
        by_degree.entry(s).or_default().push(a);
    }
    // Joe & Kuo use the primitive polynomials of each degree in increasing order.
    for (&s, used) in &by_degree {
        let all: Vec<u32> = (0..1u32 << (s - 1)).filter(|&a| is_primitive((1 << s) | (a << 1) | 1, s)).collect();
        assert_eq!(&all[..used.len()], &used[..], "degree {s}");
        if s < 9 {
            assert_eq!(all.len(), used.len(), "degree {s}: every primitive polynomial is used");
        }
    }
    assert!(sobol_direction_numbers(SOBOL_DIMENSIONS).is_none());
}

/// Every dimension is a (0,1)-sequence: the first 2^k points fill the 2^k intervals once.
#[test]
fn every_dimension_is_stratified_in_1d() {
    for d in 0..SOBOL_DIMENSIONS {
        for k in 0..=8u32 {
            let n = 1u32 << k;
            let mut seen = vec![false; n as usize];
            for i in 0..n {
                let cell = ((sobol_u32(i, d) as u64 * n as u64) >> 32) as usize;
                assert!(!seen[cell], "dim {d} k {k}");
                seen[cell] = true;
            }
        }
    }
    // and after scrambling + index shuffling, per pixel
    for pixel in [0u64, 5, 999] {
        for d in 0..SOBOL_DIMENSIONS {
            let n = 64usize;
            let mut seen = vec![false; n];
            for i in 0..n as u64 {
                let v = draw(SamplerKind::Sobol, pixel, i, 3, d + 1)[d];
                let cell = (v * n as f64) as usize;
                assert!(!seen[cell], "pixel {pixel} dim {d}");
                seen[cell] = true;
            }
        }
    }
}

/// Dimensions 0 and 1 form a (0,2)-sequence: for N = 2^k samples of a pixel (and for the next
/// block of 2^k, as a progressive pass adds), every elementary interval of area 1/N
/// (2^j × 2^(k−j) cells) holds exactly one point, after index shuffling and Owen scrambling.
#[test]
fn first_two_dimensions_are_a_0_2_net_after_scrambling() {
    for seed in [0u64, 1, 0xdead_beef] {
        for pixel in [0u64, 1, 2, 77, 4096, 1 << 33] {
            for k in 0..=10u32 {
                let n = 1u64 << k;
                for block in 0..2u64 {
                    let pts: Vec<(f64, f64)> = (0..n)
                        .map(|i| {
                            let mut s = PixelSampler::new(SamplerKind::Sobol, pixel, block * n + i, seed);
                            s.next_2d()
                        })
                        .collect();
                    for j in 0..=k {
                        let (nx, ny) = (1u64 << j, 1u64 << (k - j));
                        let mut count = vec![0u32; n as usize];
                        for &(x, y) in &pts {
                            let cx = (x * nx as f64) as u64;
                            let cy = (y * ny as f64) as u64;
                            count[(cy * nx + cx) as usize] += 1;
                        }
                        assert!(count.iter().all(|&c| c == 1), "seed {seed} pixel {pixel} k {k} j {j} block {block}");
                    }
                }
            }
        }
    }
}

/// ∫_[0,1]^4 exp(−x²−y²)(1 + z w) = (√π/2 · erf 1)² · 5/4, with ∫_0^1 e^{−x²} dx =
/// 0.746824132812427 (tabulated erf(1) = 0.842700792949715).
#[test]
fn sobol_converges_faster_than_independent() {
    let one_d = 0.5 * std::f64::consts::PI.sqrt() * 0.842_700_792_949_715;
    let exact = one_d * one_d * 1.25;
    let n = 256u64;
    let pixels = 400u64;
    let rmse = |kind: SamplerKind| {
        let mut se = 0.0;
        for p in 0..pixels {
            let mut sum = 0.0;
            for i in 0..n {
                let mut s = PixelSampler::new(kind, p, i, 11);
                let (x, y) = s.next_2d();
                let (z, w) = s.next_2d();
                sum += (-(x * x) - y * y).exp() * (1.0 + z * w);
            }
            let e = sum / n as f64 - exact;
            se += e * e;
        }
        (se / pixels as f64).sqrt()
    };
    let (sobol, indep) = (rmse(SamplerKind::Sobol), rmse(SamplerKind::Independent));
    println!("N = {n}: RMSE sobol {sobol:.3e}, independent {indep:.3e}, ratio {:.1}", indep / sobol);
    // Independent RMSE is σ/√N ≈ 1e-2; scrambled Sobol' on a smooth integrand is O(N^-1.5) in
    // 2-D projections. Asking for a factor 4 leaves a wide margin against estimator noise
    // (400 pixels give the RMSE to ~±4 %).
    assert!(sobol * 4.0 < indep, "sobol {sobol} vs independent {indep}");
    // And the independent sampler's RMSE agrees with σ/√N (variance of the integrand computed
    // by dense midpoint quadrature here), within 15 %.
    let m = 64;
    let (mut s1, mut s2) = (0.0, 0.0);
    for a in 0..m {
        for b in 0..m {
            for c in 0..m {
                for d in 0..m {
                    let [x, y, z, w] = [a, b, c, d].map(|t| (t as f64 + 0.5) / m as f64);
                    let f = (-(x * x) - y * y).exp() * (1.0 + z * w);
                    s1 += f;
                    s2 += f * f;
                }
            }
        }
    }
    let cnt = (m * m * m * m) as f64;
    let sigma = (s2 / cnt - (s1 / cnt).powi(2)).sqrt();
    let expect = sigma / (n as f64).sqrt();
    assert!((indep / expect - 1.0).abs() < 0.15, "independent RMSE {indep} vs σ/√N {expect}");
}

#[test]
fn reproducible_and_decorrelated() {
    for kind in [SamplerKind::Sobol, SamplerKind::Independent] {
        let a = draw(kind, 42, 9, 5, 80);
        let b = draw(kind, 42, 9, 5, 80);
        assert_eq!(a, b);
        // next_2d draws the same values as two next_1d
        let mut s = PixelSampler::new(kind, 42, 9, 5);
        let (x, y) = s.next_2d();
        assert_eq!((x, y), (a[0], a[1]));
        assert_ne!(a, draw(kind, 43, 9, 5, 80), "pixel");
        assert_ne!(a, draw(kind, 42, 10, 5, 80), "index");
        assert_ne!(a, draw(kind, 42, 9, 6, 80), "seed");
    }
    // Neighbouring pixels' first samples are not the same point (index shuffling + scrambling).
    let firsts: Vec<f64> = (0..64).map(|p| draw(SamplerKind::Sobol, p, 0, 0, 1)[0]).collect();
    let mut sorted = firsts.clone();
    sorted.sort_by(f64::total_cmp);
    sorted.dedup();
    assert_eq!(sorted.len(), firsts.len());
}
