//! Shared helpers for integration tests: a tiny deterministic RNG (no extra crate) and
//! Gauss–Legendre quadrature for the closed-form references; procedural meshes in [`mesh`].
#![allow(dead_code)]

pub mod mesh;
pub mod obj_gen;
pub mod rays;

/// SplitMix64. `Rng(seed)` uses the seed as is; [`Rng::new`] mixes it first.
pub struct Rng(pub u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9e3779b97f4a7c15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f64()
    }
    /// Uniform in [0, 1) with 24 bits (f32 test geometry).
    pub fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range_f32(&mut self, a: f32, b: f32) -> f32 {
        a + (b - a) * self.f32()
    }
    /// A point uniform in the cube [lo, hi)³.
    pub fn vec_in(&mut self, lo: f32, hi: f32) -> glam::Vec3 {
        glam::Vec3::new(self.range_f32(lo, hi), self.range_f32(lo, hi), self.range_f32(lo, hi))
    }
    /// A uniform unit vector (rejection from the unit ball).
    pub fn unit(&mut self) -> glam::Vec3 {
        loop {
            let v = self.vec_in(-1.0, 1.0);
            let l = v.length();
            if l > 1e-3 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// Gauss–Legendre nodes and weights on [0, 1] (Newton on P_n with the standard three-term
/// recurrence; nodes to 1e-15): (node, weight), the weights summing to 1.
pub fn gauss_legendre01(n: usize) -> Vec<(f64, f64)> {
    use std::f64::consts::PI;
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let mut x = (PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        out.push((0.5 * (1.0 - x), 1.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

/// J_n(x) = (1/π)∫₀^π cos(nτ − x sin τ) dτ (Simpson, 2000 intervals: error ≪ 1e-9 for x < 30),
/// for the Airy references (encircled energy 1 − J0² − J1²).
pub fn bessel_j(n: i32, x: f64) -> f64 {
    let m = 2000;
    let h = std::f64::consts::PI / m as f64;
    let f = |t: f64| (n as f64 * t - x * t.sin()).cos();
    let mut s = f(0.0) + f(std::f64::consts::PI);
    for i in 1..m {
        s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(i as f64 * h);
    }
    s * h / 3.0 / std::f64::consts::PI
}
