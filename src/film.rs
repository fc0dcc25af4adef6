//! The film: per-pixel accumulation of camera samples.
//!
//! Each pixel keeps a running mean and variance of its weighted samples
//! (`camera weight × PathSample.rgb`) with Welford's algorithm in f64 (B. P. Welford,
//! Technometrics 4(3), 1962), for R, G, B and the Rec.709 luminance Y of the sample (Y is tracked
//! as its own channel so that its variance includes the covariance between channels). The pixel
//! filter is a box: samples are drawn uniformly within the pixel and each counts for its own
//! pixel only, so every pixel is an independent estimate and tiles never share pixels.
//!
//! Auxiliary layers average the first hit over the samples that hit something (depth finite):
//! depth (mm along the camera ray), world position and shading normal (the mean normal, not
//! renormalised). Pixels without a hit report depth = +∞ and zero position/normal (NaN-free).
//!
//! Error estimates: the variance of a pixel's mean is the sample variance / n. The image-level
//! relative error ([`Film::relative_error`]) is the RMS over pixels of
//! `sqrt(var_mean(Y)) / sqrt(mean(Y)² + ε²)` with `ε = 0.01 × (mean luminance of the image)`, so
//! pixels much darker than the image average are judged by their absolute error relative to 1 %
//! of the average instead of blowing the estimate up (the regularisation of Rousselle et al.'s
//! relMSE). Every reduction runs sequentially in pixel order, so the estimate is deterministic.
//!
//! Merging: tiles are copied out ([`Film::crop`]) and written back ([`Film::paste`]) — pixels are
//! disjoint, so the order of merging cannot change a bit. Two independent accumulations of the
//! same pixels (e.g. two seeds) combine with Chan et al.'s pairwise formula
//! ([`PixelAccum::merge`]), applied in a fixed order.

use crate::camera::lanes::F64x4;
use crate::error::{Error, Result};
use crate::raster::Image;
use glam::Vec3;

/// What the integrator returns for one camera ray (before the camera weight is applied).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathSample {
    /// Radiance along the camera ray (linear RGB).
    pub rgb: [f32; 3],
    /// Distance (mm, world) along the camera ray to the first hit; infinity on a miss.
    pub depth_mm: f32,
    /// World position of the first hit (NaN-free; zero on a miss).
    pub position: Vec3,
    /// Shading normal at the first hit, facing the ray (zero on a miss).
    pub normal: Vec3,
}

impl PathSample {
    pub fn miss(rgb: [f32; 3]) -> Self {
        PathSample { rgb, depth_mm: f32::INFINITY, position: Vec3::ZERO, normal: Vec3::ZERO }
    }
}

/// Running statistics of one pixel. Channels 0–2 are R, G, B, channel 3 the luminance Y.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct PixelAccum {
    /// Samples taken (vignetted ones included, as zeros).
    pub n: u64,
    /// Running mean of the weighted sample, per channel (R, G, B, Y).
    pub mean: [f64; 4],
    /// Welford's sum of squared deviations, per channel.
    pub m2: [f64; 4],
    /// Samples whose first hit exists (finite depth).
    pub hits: u64,
    /// Sums over hits of depth (mm), position and normal.
    pub depth_sum_mm: f64,
    pub position_sum: [f64; 3],
    pub normal_sum: [f64; 3],
    /// Samples whose weighted value was not finite (recorded as 0 so they cannot poison the mean).
    pub invalid: u64,
}

impl PixelAccum {
    /// Add one weighted value (R, G, B); non-finite values count as 0 and are tallied in `invalid`.
    // Inlined into the render loop, channels written out: out of line with the channel loop it
    // cost ~64 instructions per sample (callgrind); same operations in the same order.
    #[inline(always)]
    pub fn add_value(&mut self, rgb: [f64; 3]) {
        self.add_value_with::<[f64; 4]>(rgb)
    }

    /// [`add_value`](Self::add_value) with the four channels' Welford updates in lanes `L`
    /// (the same operations per channel, so the same bits).
    #[inline(always)]
    fn add_value_with<L: F64x4>(&mut self, rgb: [f64; 3]) {
        let ok = rgb[0].is_finite() && rgb[1].is_finite() && rgb[2].is_finite();
        let v = if ok { rgb } else { [0.0; 3] };
        if !ok {
            self.invalid += 1;
        }
        let y = crate::color::luminance_f64(v);
        self.n += 1;
        let inv_n = 1.0 / self.n as f64;
        // Welford per channel: δ = x − mean; mean += δ / n; m2 += δ (x − mean).
        let x = L::from_array([v[0], v[1], v[2], y]);
        let mean = L::from_array(self.mean);
        let delta = x.sub(mean);
        let mean = mean.add(delta.mul(L::splat(inv_n)));
        self.m2 = L::from_array(self.m2).add(delta.mul(x.sub(mean))).to_array();
        self.mean = mean.to_array();
    }

    /// Add one camera sample: `weight × sample.rgb`, and its first hit to the aux layers.
    #[inline(always)]
    pub fn add_sample(&mut self, weight: f64, sample: &PathSample) {
        self.add_sample_with::<[f64; 4]>(weight, sample)
    }

    /// [`add_sample`](Self::add_sample) in AVX lanes (the render loop's AVX2 copy; the same bits).
    ///
    /// # Safety
    /// The CPU must support avx2; call it from code compiled with `avx2` (`render_row_avx2`).
    #[cfg(target_arch = "x86_64")]
    // Always inlined, without a target feature of its own (which Rust would not let it force
    // inline): its intrinsics become single instructions inside the AVX2 caller.
    #[inline(always)]
    pub unsafe fn add_sample_avx2(&mut self, weight: f64, sample: &PathSample) {
        self.add_sample_with::<crate::camera::lanes::Avx4>(weight, sample)
    }

    /// [`add_vignetted`](Self::add_vignetted) in AVX lanes.
    ///
    /// # Safety
    /// The CPU must support avx2; call it from code compiled with `avx2` (`render_row_avx2`).
    #[cfg(target_arch = "x86_64")]
    // Always inlined, without a target feature of its own (which Rust would not let it force
    // inline): its intrinsics become single instructions inside the AVX2 caller.
    #[inline(always)]
    pub unsafe fn add_vignetted_avx2(&mut self) {
        self.add_value_with::<crate::camera::lanes::Avx4>([0.0; 3]);
    }

    #[inline(always)]
    fn add_sample_with<L: F64x4>(&mut self, weight: f64, sample: &PathSample) {
        let rgb = sample.rgb.map(|c| weight * c as f64);
        self.add_value_with::<L>(rgb);
        let p = sample.position;
        let nrm = sample.normal;
        let hit = sample.depth_mm.is_finite() && p.is_finite() && nrm.is_finite();
        if hit {
            self.hits += 1;
            self.depth_sum_mm += sample.depth_mm as f64;
            for i in 0..3 {
                self.position_sum[i] += p[i] as f64;
                self.normal_sum[i] += nrm[i] as f64;
            }
        }
    }

    /// A sample whose ray never left the lens: contributes 0 and counts.
    #[inline]
    pub fn add_vignetted(&mut self) {
        self.add_value([0.0; 3]);
    }

    /// Chan et al.'s pairwise combination of two independent accumulations.
    pub fn merge(&mut self, other: &PixelAccum) {
        if other.n == 0 {
            return;
        }
        if self.n == 0 {
            *self = *other;
            return;
        }
        let (na, nb) = (self.n as f64, other.n as f64);
        let n = na + nb;
        for c in 0..4 {
            let delta = other.mean[c] - self.mean[c];
            self.mean[c] += delta * nb / n;
            self.m2[c] += other.m2[c] + delta * delta * na * nb / n;
        }
        self.n += other.n;
        self.hits += other.hits;
        self.invalid += other.invalid;
        self.depth_sum_mm += other.depth_sum_mm;
        for i in 0..3 {
            self.position_sum[i] += other.position_sum[i];
            self.normal_sum[i] += other.normal_sum[i];
        }
    }

    /// Mean of R, G, B.
    pub fn mean_rgb(&self) -> [f64; 3] {
        [self.mean[0], self.mean[1], self.mean[2]]
    }

    /// Unbiased sample variance of channel `c` (0–3); +∞ with fewer than 2 samples.
    pub fn sample_variance(&self, c: usize) -> f64 {
        if self.n < 2 {
            f64::INFINITY
        } else {
            (self.m2[c] / (self.n - 1) as f64).max(0.0)
        }
    }

    /// Variance of the pixel's mean for channel `c` (sample variance / n); +∞ with n < 2.
    pub fn variance_of_mean(&self, c: usize) -> f64 {
        self.sample_variance(c) / self.n as f64
    }

    /// Mean first-hit depth (mm); +∞ when no sample hit.
    pub fn depth_mm(&self) -> f64 {
        if self.hits == 0 { f64::INFINITY } else { self.depth_sum_mm / self.hits as f64 }
    }
    /// Mean first-hit position; zero when no sample hit.
    pub fn position(&self) -> [f64; 3] {
        self.hit_mean(&self.position_sum)
    }
    /// Mean first-hit normal (not renormalised); zero when no sample hit.
    pub fn normal(&self) -> [f64; 3] {
        self.hit_mean(&self.normal_sum)
    }
    fn hit_mean(&self, s: &[f64; 3]) -> [f64; 3] {
        if self.hits == 0 { [0.0; 3] } else { s.map(|v| v / self.hits as f64) }
    }
}

/// Row-major grid of pixel accumulators, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct Film {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<PixelAccum>,
}

fn to_f32(v: f64) -> f32 {
    v as f32
}

impl Film {
    pub fn new(width: u32, height: u32) -> Self {
        Film { width, height, pixels: vec![PixelAccum::default(); width as usize * height as usize] }
    }

    /// Empty the film for a `width x height` image of the same pixel count (panics otherwise:
    /// the caller checks), rows in parallel on the current rayon pool: [`Film::new`]'s state
    /// without a new allocation.
    pub fn reset(&mut self, width: u32, height: u32) {
        assert_eq!(self.pixels.len(), width as usize * height as usize, "Film::reset: pixel count");
        use rayon::prelude::*;
        self.pixels.par_chunks_mut(width.max(1) as usize).for_each(|row| row.fill(PixelAccum::default()));
        (self.width, self.height) = (width, height);
    }

    fn idx(&self, col: u32, row: u32) -> usize {
        row as usize * self.width as usize + col as usize
    }
    pub fn pixel(&self, col: u32, row: u32) -> &PixelAccum {
        &self.pixels[self.idx(col, row)]
    }
    pub fn pixel_mut(&mut self, col: u32, row: u32) -> &mut PixelAccum {
        let i = self.idx(col, row);
        &mut self.pixels[i]
    }
    /// Add one camera sample to pixel (col, row).
    pub fn add_sample(&mut self, col: u32, row: u32, weight: f64, sample: &PathSample) {
        self.pixel_mut(col, row).add_sample(weight, sample);
    }

    /// A copy of the rectangle [x0, x0 + w) × [y0, y0 + h).
    pub fn crop(&self, x0: u32, y0: u32, w: u32, h: u32) -> Result<Film> {
        self.check_rect(x0, y0, w, h)?;
        let mut out = Film::new(w, h);
        for r in 0..h {
            let src = self.idx(x0, y0 + r);
            let dst = (r * w) as usize;
            out.pixels[dst..dst + w as usize].copy_from_slice(&self.pixels[src..src + w as usize]);
        }
        Ok(out)
    }

    /// Write a tile back at (x0, y0), replacing those pixels (pixels are disjoint between tiles,
    /// so the order of pastes does not matter).
    pub fn paste(&mut self, x0: u32, y0: u32, tile: &Film) -> Result<()> {
        self.check_rect(x0, y0, tile.width, tile.height)?;
        for r in 0..tile.height {
            let dst = self.idx(x0, y0 + r);
            let src = (r * tile.width) as usize;
            self.pixels[dst..dst + tile.width as usize].copy_from_slice(&tile.pixels[src..src + tile.width as usize]);
        }
        Ok(())
    }

    fn check_rect(&self, x0: u32, y0: u32, w: u32, h: u32) -> Result<()> {
        let fits = x0 as u64 + w as u64 <= self.width as u64 && y0 as u64 + h as u64 <= self.height as u64;
        if fits {
            Ok(())
        } else {
            Err(Error::invalid(
                "film.tile",
                format!("{w}x{h} at ({x0}, {y0})"),
                format!("does not fit in the {}x{} film", self.width, self.height),
            ))
        }
    }

    /// Combine an independent accumulation of the same pixels (pixel by pixel, Chan et al.).
    pub fn merge(&mut self, other: &Film) -> Result<()> {
        if (self.width, self.height) != (other.width, other.height) {
            return Err(Error::invalid(
                "film.merge",
                format!("{}x{}", other.width, other.height),
                format!("size differs from {}x{}", self.width, self.height),
            ));
        }
        for (a, b) in self.pixels.iter_mut().zip(&other.pixels) {
            a.merge(b);
        }
        Ok(())
    }

    fn map_rgb(&self, f: impl Fn(&PixelAccum) -> [f64; 3]) -> Image {
        Image { width: self.width, height: self.height, data: self.pixels.iter().map(|p| f(p).map(to_f32)).collect() }
    }

    /// The rendered image: per-pixel mean (linear RGB).
    pub fn mean_image(&self) -> Image {
        self.map_rgb(|p| p.mean_rgb())
    }
    /// Per-channel variance of each pixel's mean (+∞ where a pixel has fewer than 2 samples).
    pub fn variance_image(&self) -> Image {
        self.map_rgb(|p| [p.variance_of_mean(0), p.variance_of_mean(1), p.variance_of_mean(2)])
    }
    /// Mean first-hit depth (mm) per pixel, +∞ where nothing was hit.
    pub fn depth_layer(&self) -> Vec<f32> {
        self.pixels.iter().map(|p| p.depth_mm() as f32).collect()
    }
    /// Mean first-hit world position per pixel (x, y, z in the RGB slots).
    pub fn position_layer(&self) -> Image {
        self.map_rgb(|p| p.position())
    }
    /// Mean first-hit normal per pixel (x, y, z in the RGB slots).
    pub fn normal_layer(&self) -> Image {
        self.map_rgb(|p| p.normal())
    }

    /// Total samples taken over all pixels.
    pub fn total_samples(&self) -> u64 {
        self.pixels.iter().map(|p| p.n).sum()
    }
    /// Samples whose value was not finite (counted as 0).
    pub fn invalid_samples(&self) -> u64 {
        self.pixels.iter().map(|p| p.invalid).sum()
    }

    /// Image-level relative error estimate (see the module docs): RMS over pixels of
    /// `sqrt(var_mean(Y)) / sqrt(mean(Y)² + ε²)`, ε = 0.01 × mean image luminance.
    /// +∞ if any pixel has fewer than 2 samples; 0 for an empty film.
    pub fn relative_error(&self) -> f64 {
        if self.pixels.is_empty() {
            return 0.0;
        }
        if self.pixels.iter().any(|p| p.n < 2) {
            return f64::INFINITY;
        }
        let n = self.pixels.len() as f64;
        let mean_y = self.pixels.iter().map(|p| p.mean[3].abs()).sum::<f64>() / n;
        let eps = (0.01 * mean_y).max(f64::MIN_POSITIVE);
        let sum: f64 = self
            .pixels
            .iter()
            .map(|p| {
                let m = p.mean[3];
                p.variance_of_mean(3) / (m * m + eps * eps)
            })
            .sum();
        (sum / n).sqrt()
    }
}
