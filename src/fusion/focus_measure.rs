//! Per-pixel focus measures on luminance, for choosing the sharpest frame of a focus stack.
//!
//! The paper (§4.B) detects in-focus regions with a Laplacian-of-Gaussian (LoG) filter: the
//! absolute LoG response is large where the image has fine detail, i.e. where it is in focus.
//! The raw response oscillates with the texture, so it is averaged over a neighbourhood before
//! frames are compared. Two further classic measures are offered (see S. Pertuz, D. Puig,
//! M. A. Garcia, "Analysis of focus measure operators for shape-from-focus", Pattern
//! Recognition 46, 2013): the variance of the Laplacian in a window and Tenengrad (Sobel
//! gradient energy averaged in a window).
//!
//! Boundaries are handled by half-sample symmetric reflection (…, p1, p0 | p0, p1, …), which adds
//! no artificial edge at the image border. All filters are separable passes parallel over rows,
//! so results do not depend on the thread count.

use super::warp::check_image;
use crate::error::{Error, Result};
use crate::raster::Image;
use rayon::prelude::*;

/// A focus measure and its scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FocusMeasure {
    /// |∇²(G_σ * I)| averaged with a Gaussian of standard deviation 2σ (the paper's measure).
    LoG { sigma_px: f64 },
    /// Variance of the 4-neighbour discrete Laplacian in a square window.
    LaplacianVariance { window_px: u32 },
    /// Mean of the Sobel gradient energy gx² + gy² in a square window.
    Tenengrad { window_px: u32 },
}

impl Default for FocusMeasure {
    fn default() -> Self {
        FocusMeasure::LoG { sigma_px: 1.5 }
    }
}

impl FocusMeasure {
    /// Check the scale parameter.
    pub fn validate(&self) -> Result<()> {
        match *self {
            FocusMeasure::LoG { sigma_px } => {
                if !(0.3..=256.0).contains(&sigma_px) {
                    return Err(Error::invalid("focus_measure.sigma_px", sigma_px, "must be in [0.3, 256] pixels"));
                }
            }
            FocusMeasure::LaplacianVariance { window_px } | FocusMeasure::Tenengrad { window_px } => {
                if window_px == 0 || window_px > 1025 {
                    return Err(Error::invalid("focus_measure.window_px", window_px, "must be in [1, 1025] pixels"));
                }
            }
        }
        Ok(())
    }
}

/// A focus map (same size as the image, row-major, ≥ 0; larger = sharper) of `img`'s luminance.
pub fn focus_map(img: &Image, m: FocusMeasure) -> Result<Vec<f32>> {
    check_image("focus_map.image", img)?;
    m.validate()?;
    let (w, h) = (img.width as usize, img.height as usize);
    if w == 0 || h == 0 {
        return Ok(Vec::new());
    }
    let lum = img.luminance();
    Ok(focus_map_plane(&lum, w, h, m))
}

/// [`focus_map`] on a luminance plane (`m` already validated).
pub(crate) fn focus_map_plane(lum: &[f32], w: usize, h: usize, m: FocusMeasure) -> Vec<f32> {
    match m {
        FocusMeasure::LoG { sigma_px } => {
            let resp = log_response(lum, w, h, sigma_px);
            let abs: Vec<f32> = resp.iter().map(|v| v.abs()).collect();
            let g = gaussian_kernel(2.0 * sigma_px);
            convolve_sep(&abs, w, h, &g, &g)
        }
        FocusMeasure::LaplacianVariance { window_px } => {
            let lap = laplacian4(lum, w, h);
            let sq: Vec<f32> = lap.iter().map(|v| v * v).collect();
            let b = box_kernel(window_px);
            let mean = convolve_sep(&lap, w, h, &b, &b);
            let mean_sq = convolve_sep(&sq, w, h, &b, &b);
            mean.iter().zip(&mean_sq).map(|(m, s)| (s - m * m).max(0.0)).collect()
        }
        FocusMeasure::Tenengrad { window_px } => {
            let smooth = [0.25f32, 0.5, 0.25];
            let diff = [-0.5f32, 0.0, 0.5];
            // Sobel = derivative along one axis, binomial smoothing along the other.
            let gx = convolve_sep(lum, w, h, &diff, &smooth);
            let gy = convolve_sep(lum, w, h, &smooth, &diff);
            let e: Vec<f32> = gx.iter().zip(&gy).map(|(a, b)| a * a + b * b).collect();
            let b = box_kernel(window_px);
            convolve_sep(&e, w, h, &b, &b)
        }
    }
}

/// Signed LoG response ∇²(G_σ * I), exact for quadratics: the second-derivative kernel is
/// corrected to zero sum and second moment 2 after sampling.
pub(crate) fn log_response(lum: &[f32], w: usize, h: usize, sigma_px: f64) -> Vec<f32> {
    let r = (4.0 * sigma_px).ceil().max(1.0) as i64;
    let s2 = sigma_px * sigma_px;
    let xs: Vec<f64> = (-r..=r).map(|i| i as f64).collect();
    let g: Vec<f64> = xs.iter().map(|x| (-x * x / (2.0 * s2)).exp()).collect();
    let gs: f64 = g.iter().sum();
    let g: Vec<f64> = g.iter().map(|v| v / gs).collect();
    let mut d2: Vec<f64> = xs.iter().zip(&g).map(|(x, gv)| gv * (x * x - s2) / (s2 * s2)).collect();
    let sum: f64 = d2.iter().sum();
    for (d, gv) in d2.iter_mut().zip(&g) {
        *d -= sum * gv;
    }
    let m2: f64 = d2.iter().zip(&xs).map(|(d, x)| d * x * x).sum();
    let d2: Vec<f32> = d2.iter().map(|d| (d * 2.0 / m2) as f32).collect();
    let g: Vec<f32> = g.iter().map(|v| *v as f32).collect();
    let a = convolve_sep(lum, w, h, &d2, &g);
    let b = convolve_sep(lum, w, h, &g, &d2);
    a.iter().zip(&b).map(|(x, y)| x + y).collect()
}

/// 4-neighbour discrete Laplacian with reflected borders.
fn laplacian4(p: &[f32], w: usize, h: usize) -> Vec<f32> {
    let k = [1.0f32, -2.0, 1.0];
    let id = [0.0f32, 1.0, 0.0];
    let a = convolve_sep(p, w, h, &k, &id);
    let b = convolve_sep(p, w, h, &id, &k);
    a.iter().zip(&b).map(|(x, y)| x + y).collect()
}

/// Normalised sampled Gaussian, radius ⌈3σ⌉ (at least 1).
pub(crate) fn gaussian_kernel(sigma_px: f64) -> Vec<f32> {
    let r = (3.0 * sigma_px).ceil().max(1.0) as i64;
    let g: Vec<f64> = (-r..=r).map(|i| (-(i * i) as f64 / (2.0 * sigma_px * sigma_px)).exp()).collect();
    let s: f64 = g.iter().sum();
    g.iter().map(|v| (v / s) as f32).collect()
}

/// Uniform kernel of odd length (`window_px` rounded up to odd).
fn box_kernel(window_px: u32) -> Vec<f32> {
    let n = (window_px / 2) as usize * 2 + 1;
    vec![1.0 / n as f32; n]
}

/// Half-sample symmetric reflection of index `i` into [0, n).
#[inline]
pub(crate) fn reflect(i: i64, n: usize) -> usize {
    let n = n as i64;
    let p = 2 * n;
    let mut m = i.rem_euclid(p);
    if m >= n {
        m = p - 1 - m;
    }
    m as usize
}

/// Separable convolution (correlation with centred odd kernels `kx` along rows, `ky` along
/// columns) with reflected borders.
pub(crate) fn convolve_sep(p: &[f32], w: usize, h: usize, kx: &[f32], ky: &[f32]) -> Vec<f32> {
    debug_assert!(kx.len() % 2 == 1 && ky.len() % 2 == 1 && p.len() == w * h);
    let rx = (kx.len() / 2) as i64;
    let ry = (ky.len() / 2) as i64;
    let mut tmp = vec![0.0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let row = &p[y * w..(y + 1) * w];
        for (x, o) in out.iter_mut().enumerate() {
            let mut acc = 0.0f32;
            let x0 = x as i64 - rx;
            if x0 >= 0 && x0 + kx.len() as i64 <= w as i64 {
                // The same products and additions in tap order, over a slice (no bounds checks).
                for (kv, v) in kx.iter().zip(&row[x0 as usize..x0 as usize + kx.len()]) {
                    acc += kv * v;
                }
            } else {
                for (k, kv) in kx.iter().enumerate() {
                    acc += kv * row[reflect(x0 + k as i64, w)];
                }
            }
            *o = acc;
        }
    });
    let mut out = vec![0.0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(y, orow)| {
        for (k, kv) in ky.iter().enumerate() {
            let sy = reflect(y as i64 - ry + k as i64, h);
            let src = &tmp[sy * w..(sy + 1) * w];
            for (o, s) in orow.iter_mut().zip(src) {
                *o += kv * s;
            }
        }
    });
    out
}
