//! Image-quality metrics for judging registration and fusion: PSNR, SSIM, mean focus in a region.
//!
//! PSNR = 10 log10(peak² / MSE) over all pixels and the three channels. Renders are linear and
//! unbounded, so the caller names the peak: on [`ValueSpace::Linear`] values the peak is the
//! scene-referred value taken as "white" (e.g. the reference's maximum or its 99th percentile);
//! on [`ValueSpace::Srgb`] both images are clamped to [0, 1] and sRGB-encoded first (what a PNG
//! shows) and the peak is normally 1.
//!
//! SSIM follows Z. Wang, A. C. Bovik, H. R. Sheikh, E. P. Simoncelli, "Image quality assessment:
//! from error visibility to structural similarity", IEEE Trans. Image Process. 13(4), 2004: on
//! Rec.709 luminance, local statistics under an 11 x 11 Gaussian window with σ = 1.5,
//! C1 = (0.01 L)², C2 = (0.03 L)² with L = the peak, averaged over the positions where the window
//! lies wholly inside the image (the "valid" region of the authors' reference code).

use super::warp::check_image;
use crate::error::{Error, Result};
use crate::raster::Image;
use rayon::prelude::*;

/// Which values a metric compares.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ValueSpace {
    /// The stored linear values as they are.
    #[default]
    Linear,
    /// Clamped to [0, 1] and sRGB-encoded (display values).
    Srgb,
}

/// A region of an image for [`mean_in_region`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Region<'a> {
    /// Half-open pixel rectangle: columns x0..x1, rows y0..y1 (clipped to the image).
    Rect { x0: u32, y0: u32, x1: u32, y1: u32 },
    /// One flag per pixel, row-major.
    Mask(&'a [bool]),
}

/// sRGB encoding (IEC 61966-2-1) of a linear value, clamped to [0, 1] (evaluated in f64 by
/// [`crate::color::srgb_encode`], the one copy).
pub(crate) fn srgb_encode(v: f32) -> f32 {
    crate::color::srgb_encode(v as f64) as f32
}

fn check_pair(a: &Image, b: &Image) -> Result<()> {
    check_image("metrics.a", a)?;
    check_image("metrics.b", b)?;
    if (a.width, a.height) != (b.width, b.height) {
        return Err(Error::invalid(
            "metrics.b",
            format!("{} x {}", b.width, b.height),
            format!("must match the size of a ({} x {})", a.width, a.height),
        ));
    }
    if a.data.is_empty() {
        return Err(Error::invalid("metrics.a", "0 pixels", "images must not be empty"));
    }
    Ok(())
}

fn check_peak(peak: f64) -> Result<()> {
    if !(peak.is_finite() && peak > 0.0) {
        return Err(Error::invalid("metrics.peak", peak, "must be a positive finite number"));
    }
    Ok(())
}

fn to_space(p: [f32; 3], s: ValueSpace) -> [f32; 3] {
    match s {
        ValueSpace::Linear => p,
        ValueSpace::Srgb => [srgb_encode(p[0]), srgb_encode(p[1]), srgb_encode(p[2])],
    }
}

/// An image's values in the space a metric compares and their Rec.709 luminance, computed once
/// (the sRGB transform is a `powf` per channel): [`psnr`] and [`ssim`] prepare both images per
/// call, [`Reference`] prepares its image once for many comparisons. Pixels in parallel, each
/// value computed as before, so the metrics are unchanged to the bit.
struct Prepared {
    values: Vec<[f32; 3]>,
    luma: Vec<f64>,
}

impl Prepared {
    fn new(img: &Image, space: ValueSpace) -> Prepared {
        let values: Vec<[f32; 3]> = match space {
            ValueSpace::Linear => img.data.clone(),
            ValueSpace::Srgb => img.data.par_iter().map(|p| to_space(*p, space)).collect(),
        };
        let luma = values.par_iter().map(|p| crate::color::luminance_f64(p.map(f64::from))).collect();
        Prepared { values, luma }
    }
}

/// SSIM window radius (11 x 11 window).
const SSIM_R: usize = 5;
/// SSIM window taps per axis.
const SSIM_N: usize = 2 * SSIM_R + 1;

/// The normalised 11-tap Gaussian (σ = 1.5) of the SSIM window.
fn ssim_kernel() -> [f64; SSIM_N] {
    let k: Vec<f64> = (0..SSIM_N).map(|i| (-((i as f64 - SSIM_R as f64).powi(2)) / (2.0 * 1.5 * 1.5)).exp()).collect();
    let s: f64 = k.iter().sum();
    let mut g = [0.0; SSIM_N];
    for (gi, v) in g.iter_mut().zip(&k) {
        *gi = v / s;
    }
    g
}

/// Valid-region separable filtering of a `w` x `h` plane with `g` (rows in parallel). Each
/// output is Σ_k g[k]·s[k] summed in k order from the identity of `f64`'s `Sum`, exactly as
/// `(0..11).map(..).sum()`; the vertical pass adds tap k to a whole row of accumulators at a
/// time (the same additions per output, in the same order, vectorisable).
fn filter_valid(src: &[f64], w: usize, h: usize, g: &[f64; SSIM_N]) -> Vec<f64> {
    let zero: f64 = std::iter::empty::<f64>().sum();
    let (vw, vh) = (w - 2 * SSIM_R, h - 2 * SSIM_R);
    let mut tmp = vec![0.0; vw * h];
    tmp.par_chunks_mut(vw).zip(src.par_chunks(w)).for_each(|(trow, srow)| {
        for (t, win) in trow.iter_mut().zip(srow.windows(SSIM_N)) {
            *t = g.iter().zip(win).map(|(a, b)| a * b).sum();
        }
    });
    let mut out = vec![zero; vw * vh];
    out.par_chunks_mut(vw).enumerate().for_each(|(r, orow)| {
        for (k, gk) in g.iter().enumerate() {
            for (o, t) in orow.iter_mut().zip(&tmp[(r + k) * vw..(r + k + 1) * vw]) {
                *o += gk * t;
            }
        }
    });
    out
}

/// The local mean and mean square of one image's luminance under the SSIM window.
struct SsimMoments {
    mean: Vec<f64>,
    mean_sq: Vec<f64>,
}

impl SsimMoments {
    fn new(luma: &[f64], w: usize, h: usize, g: &[f64; SSIM_N]) -> SsimMoments {
        let sq: Vec<f64> = luma.par_iter().map(|v| v * v).collect();
        SsimMoments { mean: filter_valid(luma, w, h, g), mean_sq: filter_valid(&sq, w, h, g) }
    }
}

/// Mean squared error of prepared values (row sums in parallel, then a fixed-order total).
fn mse_prepared(a: &[[f32; 3]], b: &[[f32; 3]], w: usize) -> f64 {
    let rows: Vec<f64> = a
        .par_chunks(w)
        .zip(b.par_chunks(w))
        .map(|(ra, rb)| {
            ra.iter()
                .zip(rb)
                .map(|(p, q)| (0..3).map(|c| ((p[c] - q[c]) as f64).powi(2)).sum::<f64>())
                .sum()
        })
        .collect();
    rows.iter().sum::<f64>() / (3 * a.len()) as f64
}

/// Mean squared error over all pixels and channels.
pub(crate) fn mse(a: &Image, b: &Image, space: ValueSpace) -> Result<f64> {
    check_pair(a, b)?;
    let (pa, pb) = (Prepared::new(a, space), Prepared::new(b, space));
    Ok(mse_prepared(&pa.values, &pb.values, a.width as usize))
}

fn psnr_from_mse(m: f64, peak: f64) -> f64 {
    if m == 0.0 {
        f64::INFINITY
    } else {
        10.0 * (peak * peak / m).log10()
    }
}

/// PSNR in dB (infinite for identical images). See the module docs for `peak`.
pub fn psnr(a: &Image, b: &Image, peak: f64, space: ValueSpace) -> Result<f64> {
    check_peak(peak)?;
    let m = mse(a, b, space)?;
    Ok(psnr_from_mse(m, peak))
}

fn check_ssim_size(w: usize, h: usize) -> Result<()> {
    if w < 2 * SSIM_R + 1 || h < 2 * SSIM_R + 1 {
        return Err(Error::invalid("metrics.ssim", format!("{w} x {h}"), "image must be at least 11 x 11"));
    }
    Ok(())
}

/// The SSIM map of prepared `x` against prepared `y` with `y`'s window moments (`w`, `h` checked).
fn ssim_map_prepared(x: &[f64], y: &[f64], my_y: &SsimMoments, w: usize, h: usize, peak: f64, g: &[f64; SSIM_N]) -> (Vec<f64>, usize, usize) {
    let c1 = (0.01 * peak).powi(2);
    let c2 = (0.03 * peak).powi(2);
    let (vw, vh) = (w - 2 * SSIM_R, h - 2 * SSIM_R);
    let mx = SsimMoments::new(x, w, h, g);
    let xy: Vec<f64> = x.par_iter().zip(y).map(|(a, b)| a * b).collect();
    let sxy = filter_valid(&xy, w, h, g);
    let (my, syy) = (&my_y.mean, &my_y.mean_sq);
    let map = (0..vw * vh)
        .into_par_iter()
        .map(|i| {
            let (ux, uy) = (mx.mean[i], my[i]);
            let vx = mx.mean_sq[i] - ux * ux;
            let vy = syy[i] - uy * uy;
            let cxy = sxy[i] - ux * uy;
            ((2.0 * ux * uy + c1) * (2.0 * cxy + c2)) / ((ux * ux + uy * uy + c1) * (vx + vy + c2))
        })
        .collect();
    (map, vw, vh)
}

/// The SSIM map over the valid region ((w − 10) x (h − 10), row-major), for inspection.
pub(crate) fn ssim_map(a: &Image, b: &Image, peak: f64, space: ValueSpace) -> Result<(Vec<f64>, usize, usize)> {
    check_pair(a, b)?;
    check_peak(peak)?;
    let (w, h) = (a.width as usize, a.height as usize);
    check_ssim_size(w, h)?;
    let g = ssim_kernel();
    let (pa, pb) = (Prepared::new(a, space), Prepared::new(b, space));
    let mb = SsimMoments::new(&pb.luma, w, h, &g);
    Ok(ssim_map_prepared(&pa.luma, &pb.luma, &mb, w, h, peak, &g))
}

/// Mean of an SSIM map (serial, fixed order).
fn ssim_mean(m: &[f64]) -> f64 {
    m.iter().sum::<f64>() / m.len() as f64
}

/// Mean SSIM (1 for identical images). `peak` is the dynamic range L of the values compared.
pub fn ssim(a: &Image, b: &Image, peak: f64, space: ValueSpace) -> Result<f64> {
    let (m, _, _) = ssim_map(a, b, peak, space)?;
    Ok(ssim_mean(&m))
}

/// A reference image against which many images are scored: its values in the compared space,
/// its luminance and its SSIM window moments are computed once, so [`Reference::psnr_ssim`]
/// equals ([`psnr`], [`ssim`]) with `b` = the reference, to the bit, at
/// less than half the cost (the reference's sRGB transform and two of SSIM's five window
/// filters are shared).
pub(crate) struct Reference<'a> {
    image: &'a Image,
    space: ValueSpace,
    prepared: Prepared,
    /// None when the image is too small for SSIM ([`Reference::psnr_ssim`] then errs like [`ssim`]).
    moments: Option<SsimMoments>,
    kernel: [f64; SSIM_N],
}

impl<'a> Reference<'a> {
    /// Never fails: a reference that [`psnr`] or [`ssim`] would reject is rejected, with the
    /// same error, by [`Reference::psnr_ssim`].
    pub(crate) fn new(image: &'a Image, space: ValueSpace) -> Reference<'a> {
        let (w, h) = (image.width as usize, image.height as usize);
        let prepared = Prepared::new(image, space);
        let kernel = ssim_kernel();
        let usable = check_image("metrics.b", image).is_ok() && check_ssim_size(w, h).is_ok();
        let moments = usable.then(|| SsimMoments::new(&prepared.luma, w, h, &kernel));
        Reference { image, space, prepared, moments, kernel }
    }

    /// `a` checked against the reference and prepared: one sRGB transform for both metrics.
    fn prepare(&self, a: &Image) -> Result<Prepared> {
        check_pair(a, self.image)?;
        Ok(Prepared::new(a, self.space))
    }

    /// Both metrics of `a` from one preparation of `a`: ([`psnr`], [`ssim`]); errors as
    /// [`psnr`] then [`ssim`] would.
    pub(crate) fn psnr_ssim(&self, a: &Image, peak: f64) -> Result<(f64, f64)> {
        check_peak(peak)?;
        let pa = self.prepare(a)?;
        let (w, h) = (a.width as usize, a.height as usize);
        let p = psnr_from_mse(mse_prepared(&pa.values, &self.prepared.values, w), peak);
        check_ssim_size(w, h)?;
        // The checks above passed, so the reference is valid and large enough: its moments exist
        // (computed here only if that ever stops holding).
        let computed;
        let mb = match &self.moments {
            Some(m) => m,
            None => {
                computed = SsimMoments::new(&self.prepared.luma, w, h, &self.kernel);
                &computed
            }
        };
        let (m, _, _) = ssim_map_prepared(&pa.luma, &self.prepared.luma, mb, w, h, peak, &self.kernel);
        Ok((p, ssim_mean(&m)))
    }
}

/// Mean of a per-pixel map (e.g. a focus map from [`super::focus_map`]) inside a region.
/// Errors if the map length is not `width * height`, the mask length differs, or the region
/// holds no pixel.
pub fn mean_in_region(map: &[f32], width: u32, height: u32, region: Region) -> Result<f64> {
    let (w, h) = (width as usize, height as usize);
    if map.len() != w * h {
        return Err(Error::invalid("metrics.map", map.len(), format!("need width * height = {} values", w * h)));
    }
    let (sum, n) = match region {
        Region::Rect { x0, y0, x1, y1 } => {
            let (x1, y1) = ((x1 as usize).min(w), (y1 as usize).min(h));
            let (x0, y0) = (x0 as usize, y0 as usize);
            let mut s = 0.0f64;
            let mut n = 0usize;
            for r in y0..y1 {
                for c in x0..x1 {
                    s += map[r * w + c] as f64;
                    n += 1;
                }
            }
            (s, n)
        }
        Region::Mask(m) => {
            if m.len() != w * h {
                return Err(Error::invalid("metrics.mask", m.len(), format!("need width * height = {} flags", w * h)));
            }
            map.iter().zip(m).filter(|(_, &f)| f).fold((0.0, 0), |(s, n), (v, _)| (s + *v as f64, n + 1))
        }
    };
    if n == 0 {
        let what = match region {
            Region::Rect { x0, y0, x1, y1 } => format!("rect x {x0}..{x1}, y {y0}..{y1} on {w} x {h}"),
            Region::Mask(_) => "mask".to_string(),
        };
        return Err(Error::invalid("metrics.region", what, "contains no pixel of the image"));
    }
    Ok(sum / n as f64)
}

/// Mean focus measure of `img` inside a region (convenience over [`super::focus_map`]).
pub fn mean_focus(img: &Image, measure: super::FocusMeasure, region: Region) -> Result<f64> {
    let f = super::focus_map(img, measure)?;
    mean_in_region(&f, img.width, img.height, region)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured image with values below 0 and above 1 (both sides of the sRGB clamp and of
    /// its linear toe), from a fixed-seed generator.
    fn noise_image(w: u32, h: u32, seed: u64) -> Image {
        let mut s = seed;
        let mut next = move || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) as f32 * 1.3 - 0.1
        };
        let mut img = Image::new(w, h);
        for p in img.data.iter_mut() {
            *p = [next(), next() * 0.01, next()];
        }
        img
    }

    /// The shared reference gives exactly (to the bit) what `psnr` and `ssim` give when the
    /// reference is prepared per call, in both value spaces, and the same errors.
    #[test]
    fn reference_metrics_equal_the_per_call_metrics() {
        for space in [ValueSpace::Srgb, ValueSpace::Linear] {
            let b = noise_image(37, 23, 1);
            let r = Reference::new(&b, space);
            for seed in 2..5 {
                let a = noise_image(37, 23, seed);
                let (p, s) = r.psnr_ssim(&a, 1.0).unwrap();
                assert_eq!(p.to_bits(), psnr(&a, &b, 1.0, space).unwrap().to_bits(), "{space:?} seed {seed}");
                assert_eq!(s.to_bits(), ssim(&a, &b, 1.0, space).unwrap().to_bits(), "{space:?} seed {seed}");
                assert!(s < 0.9, "distinct images must not score as equal: {s}");
            }
            let (p, s) = r.psnr_ssim(&b, 1.0).unwrap();
            assert_eq!((p, s), (f64::INFINITY, 1.0));
        }
        let b = noise_image(37, 23, 1);
        let r = Reference::new(&b, ValueSpace::Srgb);
        let wrong = noise_image(36, 23, 2);
        assert_eq!(r.psnr_ssim(&wrong, 1.0).unwrap_err().to_string(), psnr(&wrong, &b, 1.0, ValueSpace::Srgb).unwrap_err().to_string());
        assert!(r.psnr_ssim(&b, 0.0).is_err());
        let small = noise_image(10, 30, 3);
        let rs = Reference::new(&small, ValueSpace::Srgb);
        assert_eq!(rs.psnr_ssim(&small, 1.0).unwrap_err().to_string(), ssim(&small, &small, 1.0, ValueSpace::Srgb).unwrap_err().to_string());
    }
}
