//! Per-sample random numbers, seeded from (pixel, sample index, seed) only, so an image does not
//! depend on the thread count or the order in which pixels are rendered.
//!
//! PLACEHOLDER API (the film/sampler helper replaces the internals and adds scrambled Sobol):
//! `PixelSampler::new(kind, pixel_index, sample_index, seed)`, then `next_1d()` / `next_2d()`
//! draw successive dimensions in [0, 1).

/// Which sample sequence to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SamplerKind {
    #[default]
    Sobol,
    Independent,
}

/// The random-number source for one camera sample.
#[derive(Clone, Debug)]
pub struct PixelSampler {
    kind: SamplerKind,
    pixel: u64,
    index: u64,
    seed: u64,
    dim: u32,
}

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
    z ^ (z >> 31)
}

impl PixelSampler {
    pub fn new(kind: SamplerKind, pixel_index: u64, sample_index: u64, seed: u64) -> Self {
        PixelSampler { kind, pixel: pixel_index, index: sample_index, seed, dim: 0 }
    }
    pub fn kind(&self) -> SamplerKind {
        self.kind
    }
    /// Next dimension in [0, 1).
    pub fn next_1d(&mut self) -> f64 {
        let h = mix64(self.seed ^ mix64(self.pixel.wrapping_mul(0x9e3779b97f4a7c15) ^ mix64(self.index ^ ((self.dim as u64) << 40))));
        self.dim += 1;
        (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    pub fn next_2d(&mut self) -> (f64, f64) {
        (self.next_1d(), self.next_1d())
    }
}
