//! Image registration by a known homography (paper §4.A, Eq. 22 and its general form).
//!
//! When the lens turns about its entrance pupil, every frame of a tilt sweep is related to the
//! reference frame by one 3 x 3 inter-image homography (see [`crate::optics::homography`]);
//! registration is then a single resampling of each frame, with no iterative estimation. This
//! module does that resampling.
//!
//! Conventions: continuous pixel coordinates, x to the right (column), y down (row), pixel
//! centres at half-integers, so pixel (col, row) covers [col, col+1) x [row, row+1). The matrix
//! `dst_from_src` maps homogeneous source pixel coordinates to destination pixel coordinates
//! (glam matrices are column-major: `DMat3::from_cols_array(&row_major).transpose()` builds one
//! from rows). Each destination pixel centre p is pulled from the source at
//! `inverse(dst_from_src) · p` (inverse mapping, so every destination pixel gets one value).
//!
//! Resampling is separable interpolation with clamp-to-edge indexing. No anti-alias prefilter is
//! applied, so strong minifications (scale < ~0.7) alias; Eq. 22 scales are within a few per cent
//! of one. Kernels: bilinear (blurs), Keys cubic convolution with a = −1/2 (R. Keys, IEEE
//! Trans. ASSP 29(6), 1981: reproduces quadratics, third-order accurate) and Lanczos-3
//! (windowed sinc, weights renormalised to sum to one; the default, since it blurs least).

use crate::error::{Error, Result};
use crate::raster::Image;
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Interpolation kernel used by [`warp_homography`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Resampler {
    /// 2 x 2 taps; low-pass (blurs by up to a quarter-pixel-wide tent at half-pixel offsets).
    Bilinear,
    /// Keys cubic convolution, a = −0.5 (Catmull-Rom), 4 x 4 taps.
    Bicubic,
    /// Lanczos windowed sinc with 3 lobes, 6 x 6 taps.
    #[default]
    Lanczos3,
}

impl Resampler {
    /// Half-width of the kernel support in pixels.
    pub fn radius(self) -> usize {
        match self {
            Resampler::Bilinear => 1,
            Resampler::Bicubic => 2,
            Resampler::Lanczos3 => 3,
        }
    }
}

/// Kernel value at distance `t` (pixels) from the sample point.
fn kernel(r: Resampler, t: f64) -> f64 {
    let a = t.abs();
    match r {
        Resampler::Bilinear => (1.0 - a).max(0.0),
        Resampler::Bicubic => {
            // Keys (1981) eq. 15 with a = -1/2.
            if a < 1.0 {
                1.5 * a * a * a - 2.5 * a * a + 1.0
            } else if a < 2.0 {
                -0.5 * a * a * a + 2.5 * a * a - 4.0 * a + 2.0
            } else {
                0.0
            }
        }
        Resampler::Lanczos3 => {
            if a < 1e-12 {
                1.0
            } else if a < 3.0 {
                let pa = std::f64::consts::PI * a;
                3.0 * pa.sin() * (pa / 3.0).sin() / (pa * pa)
            } else {
                0.0
            }
        }
    }
}

/// Taps along one axis: first source index (unclamped), up to 6 weights, their count.
type Taps = (i64, [f64; 6], usize);

/// Taps along one axis: first source index (unclamped) and up to 6 weights summing to one.
/// `u` is the continuous coordinate in index space (pixel centre of index i at u = i).
fn taps(r: Resampler, u: f64) -> Taps {
    let n = 2 * r.radius();
    let base = u.floor() as i64 - (r.radius() as i64 - 1);
    let mut w = [0.0; 6];
    let mut sum = 0.0;
    if r == Resampler::Lanczos3 {
        // Tap k sits at distance a_k = f + 2 − k (f = frac(u)); sin(π a_k) = (−1)^k sin(π f) and
        // sin(π a_k / 3) follows from the angle-addition formula: 3 trig calls instead of 12.
        let f = u - u.floor();
        let pi = std::f64::consts::PI;
        let s1 = (pi * f).sin();
        let (s3, c3) = (pi * f / 3.0).sin_cos();
        const ROT: [(f64, f64); 6] = [
            // (cos, sin) of π(2 − k)/3 for k = 0..5
            (-0.5, 0.866_025_403_784_438_6),
            (0.5, 0.866_025_403_784_438_6),
            (1.0, 0.0),
            (0.5, -0.866_025_403_784_438_6),
            (-0.5, -0.866_025_403_784_438_6),
            (-1.0, 0.0),
        ];
        for (k, wk) in w.iter_mut().enumerate() {
            let a = f + 2.0 - k as f64;
            *wk = if a.abs() < 1e-9 {
                1.0
            } else {
                let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
                let sin_a3 = s3 * ROT[k].0 + c3 * ROT[k].1;
                3.0 * sign * s1 * sin_a3 / (pi * pi * a * a)
            };
            sum += *wk;
        }
    } else {
        for (k, wk) in w.iter_mut().enumerate().take(n) {
            *wk = kernel(r, u - (base + k as i64) as f64);
            sum += *wk;
        }
    }
    // Lanczos weights do not sum exactly to one; renormalise so flat fields stay flat.
    if sum.abs() > 1e-12 {
        for wk in w.iter_mut().take(n) {
            *wk /= sum;
        }
    }
    (base, w, n)
}

/// Fraction of the unit pixel box centred on coordinate `c` that lies inside [0, len]
/// (1 inside, 0.5 on the border, 0 beyond half a pixel outside).
fn box_inside(c: f64, len: f64) -> f64 {
    let lo = (c - 0.5).max(0.0);
    let hi = (c + 0.5).min(len);
    (hi - lo).clamp(0.0, 1.0)
}

/// Sample `src` at continuous pixel coordinates (x, y) (centres at half-integers), clamp to edge:
/// what [`warp_homography`] does at each pixel, with the taps computed afresh (the test oracle
/// of its cached y taps).
#[cfg(test)]
fn sample(src: &Image, x: f64, y: f64, r: Resampler) -> [f32; 3] {
    if src.width == 0 || src.height == 0 {
        return [0.0; 3];
    }
    sample_taps_any(src, taps(r, x - 0.5), taps(r, y - 0.5))
}

/// [`sample`] with the taps of x − 1/2 and y − 1/2 given (`src` not empty). Interior points of
/// the three kernels take a loop of fixed length (unrolled by the compiler; the same products
/// and additions in the same order as [`sample_taps_any`]).
fn sample_taps(src: &Image, tx: Taps, ty: Taps) -> [f32; 3] {
    let (w, h) = (src.width as i64, src.height as i64);
    let ((bx, wx, nx), (by, wy, ny)) = (tx, ty);
    if bx >= 0 && by >= 0 && bx + nx as i64 <= w && by + ny as i64 <= h {
        let (bx, by, wu) = (bx as usize, by as usize, w as usize);
        match (nx, ny) {
            (6, 6) => return sample_interior::<6>(src, bx, by, wu, &wx, &wy),
            (4, 4) => return sample_interior::<4>(src, bx, by, wu, &wx, &wy),
            (2, 2) => return sample_interior::<2>(src, bx, by, wu, &wx, &wy),
            _ => {}
        }
    }
    sample_taps_any(src, tx, ty)
}

/// The interior case of [`sample_taps_any`] for `N` x `N` taps.
#[inline(always)]
fn sample_interior<const N: usize>(src: &Image, bx: usize, by: usize, wu: usize, wx: &[f64; 6], wy: &[f64; 6]) -> [f32; 3] {
    let mut acc = [0.0f64; 3];
    for (j, &wyj) in wy.iter().enumerate().take(N) {
        let row: &[[f32; 3]; N] = src.data[(by + j) * wu + bx..][..N].try_into().expect("a slice of N pixels");
        add_weighted_row(&mut acc, wyj, row, &wx[..N]);
    }
    [acc[0] as f32, acc[1] as f32, acc[2] as f32]
}

/// `acc += wy · Σ wx[i] · row[i]` per channel, the row's sum first (the order both interior
/// paths use; inlined, a fixed-length row keeps its fixed trip count).
#[inline(always)]
fn add_weighted_row(acc: &mut [f64; 3], wy: f64, row: &[[f32; 3]], wx: &[f64]) {
    let mut racc = [0.0f64; 3];
    for (p, &wxi) in row.iter().zip(wx) {
        racc[0] += wxi * p[0] as f64;
        racc[1] += wxi * p[1] as f64;
        racc[2] += wxi * p[2] as f64;
    }
    acc[0] += wy * racc[0];
    acc[1] += wy * racc[1];
    acc[2] += wy * racc[2];
}

/// Any taps, clamped to the edge where the support leaves the image (`src` not empty).
fn sample_taps_any(src: &Image, (bx, wx, nx): Taps, (by, wy, ny): Taps) -> [f32; 3] {
    let (w, h) = (src.width as i64, src.height as i64);
    let mut acc = [0.0f64; 3];
    if bx >= 0 && by >= 0 && bx + nx as i64 <= w && by + ny as i64 <= h {
        // Interior: no clamping.
        let (bx, by, wu) = (bx as usize, by as usize, w as usize);
        for (j, &wyj) in wy.iter().enumerate().take(ny) {
            let row = &src.data[(by + j) * wu + bx..(by + j) * wu + bx + nx];
            add_weighted_row(&mut acc, wyj, row, &wx[..nx]);
        }
        return [acc[0] as f32, acc[1] as f32, acc[2] as f32];
    }
    for (j, &wyj) in wy.iter().enumerate().take(ny) {
        if wyj == 0.0 {
            continue;
        }
        let row = (by + j as i64).clamp(0, h - 1) as usize * w as usize;
        let mut racc = [0.0f64; 3];
        for (i, &wxi) in wx.iter().enumerate().take(nx) {
            if wxi == 0.0 {
                continue;
            }
            let p = src.data[row + (bx + i as i64).clamp(0, w - 1) as usize];
            racc[0] += wxi * p[0] as f64;
            racc[1] += wxi * p[1] as f64;
            racc[2] += wxi * p[2] as f64;
        }
        acc[0] += wyj * racc[0];
        acc[1] += wyj * racc[1];
        acc[2] += wyj * racc[2];
    }
    [acc[0] as f32, acc[1] as f32, acc[2] as f32]
}

/// Warp `src` into an `out_w` x `out_h` destination with the homography `dst_from_src`.
///
/// Returns the warped image and a per-pixel coverage in [0, 1]: the fraction of a unit pixel box
/// around the source point that lies inside the source image (1 = fully inside, 0 = the source
/// point is more than half a pixel outside, or behind the projective horizon). Pixels with zero
/// coverage are set to zero; partially covered ones hold clamp-to-edge values.
///
/// Errors: a non-finite or singular matrix, or a source image whose data length does not match
/// its size.
pub fn warp_homography(
    src: &Image,
    dst_from_src: DMat3,
    out_w: u32,
    out_h: u32,
    resampler: Resampler,
) -> Result<(Image, Vec<f32>)> {
    check_image("warp.src", src)?;
    if !dst_from_src.is_finite() {
        return Err(Error::invalid("warp.dst_from_src", format!("{dst_from_src:?}"), "must be finite"));
    }
    let det = dst_from_src.determinant();
    let scale = dst_from_src.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if det.is_nan() || det.abs() <= 1e-14 * scale.powi(3) {
        return Err(Error::Singular(format!("warp homography {dst_from_src:?} is singular (det = {det:e})")));
    }
    let src_from_dst = dst_from_src.inverse();
    // For a source point s, (dst_from_src · s).z = w_s and src_from_dst · p = s / w_s, so the
    // sign of q.z tells on which side of the projective horizon the source point lies. Keep the
    // side of the source centre; the other side maps "through infinity" and is not covered.
    let c = DVec3::new(src.width as f64 * 0.5, src.height as f64 * 0.5, 1.0);
    let w_sign = (dst_from_src * c).z.signum();
    let (ow, oh) = (out_w as usize, out_h as usize);
    let mut out = Image::new(out_w, out_h);
    let mut cov = vec![0.0f32; ow * oh];
    let (sw, sh) = (src.width as f64, src.height as f64);
    if src.width == 0 || src.height == 0 {
        // Every destination pixel is uncovered (box_inside of an empty axis is 0).
        return Ok((out, cov));
    }
    out.data
        .par_chunks_mut(ow.max(1))
        .zip(cov.par_chunks_mut(ow.max(1)))
        .enumerate()
        .for_each(|(row, (orow, crow))| {
            // The y taps of the last pixel, by the bits of its y: when the homography's source y
            // depends on the row only (no shear, e.g. a tilt about the x axis) a row computes
            // them once; the same y gives the same taps, so nothing else changes.
            let mut y_taps: Option<(u64, Taps)> = None;
            for col in 0..ow {
                let p = DVec3::new(col as f64 + 0.5, row as f64 + 0.5, 1.0);
                let q = src_from_dst * p;
                if q.z * w_sign <= 0.0 || q.z.is_nan() {
                    continue;
                }
                let (x, y) = (q.x / q.z, q.y / q.z);
                if !(x.is_finite() && y.is_finite()) {
                    continue;
                }
                let cv = box_inside(x, sw) * box_inside(y, sh);
                if cv <= 0.0 {
                    continue;
                }
                crow[col] = cv as f32;
                let ty = match y_taps {
                    Some((bits, t)) if bits == y.to_bits() => t,
                    _ => {
                        let t = taps(resampler, y - 0.5);
                        y_taps = Some((y.to_bits(), t));
                        t
                    }
                };
                orow[col] = sample_taps(src, taps(resampler, x - 0.5), ty);
            }
        });
    Ok((out, cov))
}

/// Check that an image's data length matches its size (public fields can disagree).
pub(crate) fn check_image(key: &str, img: &Image) -> Result<()> {
    let n = img.width as usize * img.height as usize;
    if img.data.len() != n {
        return Err(Error::invalid(
            key,
            format!("{} x {} with {} pixels", img.width, img.height, img.data.len()),
            "data length must equal width * height",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The warp's per-row reuse of the y taps changes nothing: every pixel equals a fresh
    /// `sample` at its source point (bits of the f32 values), for a shear-free homography
    /// (source y per row, the reuse taken) and a general one (reuse rarely possible).
    #[test]
    fn warp_equals_fresh_per_pixel_samples() {
        let (w, h) = (40u32, 30u32);
        let mut src = Image::new(w, h);
        for (i, p) in src.data.iter_mut().enumerate() {
            let (x, y) = ((i % w as usize) as f32, (i / w as usize) as f32);
            *p = [(x * 0.37).sin() + y * 0.01, (y * 0.23).cos(), ((x + y) * 0.11).sin()];
        }
        let rows = |r: [[f64; 3]; 3]| DMat3::from_cols_array_2d(&r).transpose();
        let tilt = rows([[1.003, -2e-6, -1.3], [0.0, 1.003, 3.5], [0.0, -4.6e-4, 1.0]]);
        let general = rows([[0.98, 0.03, 0.7], [-0.02, 1.01, -1.2], [1e-4, -2e-4, 1.0]]);
        for (name, m) in [("tilt", tilt), ("general", general)] {
            for r in [Resampler::Lanczos3, Resampler::Bicubic, Resampler::Bilinear] {
                let (out, cov) = warp_homography(&src, m, w + 3, h - 2, r).unwrap();
                let inv = m.inverse();
                let mut covered = 0;
                for (i, (p, c)) in out.data.iter().zip(&cov).enumerate() {
                    let q = inv * DVec3::new((i % (w as usize + 3)) as f64 + 0.5, (i / (w as usize + 3)) as f64 + 0.5, 1.0);
                    let (x, y) = (q.x / q.z, q.y / q.z);
                    let expect = if *c > 0.0 { sample(&src, x, y, r) } else { [0.0; 3] };
                    covered += usize::from(*c > 0.0);
                    assert_eq!(p.map(f32::to_bits), expect.map(f32::to_bits), "{name} {r:?} pixel {i}");
                }
                assert!(covered > 600, "{name}: {covered} covered pixels");
            }
        }
    }

    #[test]
    fn fast_lanczos_taps_match_the_kernel() {
        for i in 0..=1000 {
            let u = -3.0 + i as f64 * 0.01237;
            let (base, w, n) = taps(Resampler::Lanczos3, u);
            let direct: Vec<f64> = (0..n).map(|k| kernel(Resampler::Lanczos3, u - (base + k as i64) as f64)).collect();
            let s: f64 = direct.iter().sum();
            for k in 0..n {
                assert!((w[k] - direct[k] / s).abs() < 1e-12, "u {u} tap {k}: {} vs {}", w[k], direct[k] / s);
            }
        }
    }
}
