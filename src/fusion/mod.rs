//! Omnifocus fusion of a registered focus/tilt stack (paper §4).
//!
//! Pipeline: register every frame to the reference with its inter-image homography
//! ([`warp::warp_homography`], Eq. 22 or the general form in [`crate::optics::homography`]),
//! measure focus per pixel ([`focus_measure`]), and blend the in-focus regions ([`fuse`]):
//! - [`FusionMethod::Argmax`]: each pixel is copied from the frame with the largest focus measure
//!   (the paper's method, §4.B). Cheap, but the selection boundary can show as a seam.
//! - [`FusionMethod::Pyramid`]: Burt–Adelson multiresolution blending ([`pyramid`]) with the
//!   argmax selection masks as weights, smoothed by their own Gaussian pyramids; fine detail is
//!   still taken from the sharpest frame while coarse bands cross over gradually.
//!
//! Registering frame n of a sweep to the reference pose: the destination is the reference, so
//! `dst_from_src = inter_image_homography(lens, sensor, pose_n, pose_ref, plane)?.in_pixels(P)`
//! with `P = DMat3::from_cols_array_2d(&grid.pixel_from_sensor_matrix()).transpose()` (sensor
//! grid pixel coordinates are the ones used here: column, row, centres at half-integers).
//!
//! [`metrics`] scores results (PSNR, SSIM, mean focus in a region) and [`registration_check`] measures
//! registration from images (subpixel phase correlation, dot centroids).
//!
//! Coverage: warped frames carry a coverage map (1 = source inside the frame). A frame's focus is
//! multiplied by its coverage, so uncovered pixels are taken from frames that see them; for the
//! pyramid, uncovered pixels are first filled with the coverage-weighted mean of the stack, so a
//! frame's border does not ring through the coarse bands.

pub mod focus_measure;
pub mod registration_check;
pub mod metrics;
pub mod pyramid;
pub mod warp;

pub use focus_measure::{focus_map, FocusMeasure};
pub use warp::{warp_homography, Resampler};

use crate::error::{Error, Result};
use crate::raster::Image;
use glam::DMat3;
use rayon::prelude::*;

/// How the frames are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FusionMethod {
    /// Per-pixel argmax of the focus measure (paper §4.B).
    Argmax,
    /// Laplacian-pyramid blending with `levels` levels (including full resolution; clamped to
    /// what the image size allows; 1 level is the same as `Argmax`).
    Pyramid { levels: u32 },
}

impl Default for FusionMethod {
    fn default() -> Self {
        FusionMethod::Pyramid { levels: 6 }
    }
}

/// Result of [`fuse`]. Pyramid output is not clamped: like any band-pass blend it can over- or
/// undershoot slightly next to strong edges (values stay linear).
#[derive(Clone, Debug, PartialEq)]
pub struct Fused {
    /// The omnifocus image.
    pub image: Image,
    /// Per pixel, the index of the frame with the largest (coverage-weighted) focus measure.
    pub index_map: Vec<u16>,
    /// Per pixel, that largest focus measure (times the frame's coverage there).
    pub focus: Vec<f32>,
    /// Per pixel, the largest coverage over the frames (0 = no frame sees this pixel).
    pub coverage: Vec<f32>,
}

/// Fuse a registered stack. `coverage`, if given, holds one map per frame (values in [0, 1]).
///
/// Errors: an empty stack, more than 65 535 frames, frames of different sizes, coverage maps of
/// the wrong count or length, or an invalid focus measure / level count.
pub fn fuse(
    frames: &[Image],
    coverage: Option<&[Vec<f32>]>,
    measure: FocusMeasure,
    method: FusionMethod,
) -> Result<Fused> {
    let (w, h) = check_stack(frames, coverage, Some(measure), method)?;
    Ok(fuse_checked(frames, coverage, &focus_maps(frames, measure)?, method, w, h))
}

/// Every frame's focus map ([`focus_map`] of each; frames in parallel, each map as computed
/// alone), to share between [`fuse_with_maps`] calls and other uses of the same maps.
pub(crate) fn focus_maps(frames: &[Image], measure: FocusMeasure) -> Result<Vec<Vec<f32>>> {
    frames.par_iter().map(|f| focus_map(f, measure)).collect()
}

/// [`fuse`] with the frames' focus maps given (from [`focus_maps`] with the measure `fuse`
/// would use): the same result without recomputing them. Errors as [`fuse`], and for maps of
/// the wrong count or length.
pub(crate) fn fuse_with_maps(frames: &[Image], coverage: Option<&[Vec<f32>]>, maps: &[Vec<f32>], method: FusionMethod) -> Result<Fused> {
    let (w, h) = check_stack(frames, coverage, None, method)?;
    if maps.len() != frames.len() {
        return Err(Error::invalid("fuse.focus_maps", maps.len(), format!("need one map per frame ({})", frames.len())));
    }
    for (i, m) in maps.iter().enumerate() {
        if m.len() != w * h {
            return Err(Error::invalid(format!("fuse.focus_maps[{i}]"), m.len(), format!("need {} values", w * h)));
        }
    }
    Ok(fuse_checked(frames, coverage, maps, method, w, h))
}

/// The checks of [`fuse`] (the measure's when given), in its order; returns the frame size.
fn check_stack(frames: &[Image], coverage: Option<&[Vec<f32>]>, measure: Option<FocusMeasure>, method: FusionMethod) -> Result<(usize, usize)> {
    let first = frames.first().ok_or_else(|| Error::invalid("fuse.frames", 0, "need at least one frame"))?;
    if frames.len() > u16::MAX as usize {
        return Err(Error::invalid("fuse.frames", frames.len(), "at most 65535 frames (index map is u16)"));
    }
    let (w, h) = (first.width as usize, first.height as usize);
    for (i, f) in frames.iter().enumerate() {
        warp::check_image(&format!("fuse.frames[{i}]"), f)?;
        if (f.width, f.height) != (first.width, first.height) {
            return Err(Error::invalid(
                format!("fuse.frames[{i}]"),
                format!("{} x {}", f.width, f.height),
                format!("all frames must be {} x {} like frame 0", first.width, first.height),
            ));
        }
    }
    if let Some(c) = coverage {
        if c.len() != frames.len() {
            return Err(Error::invalid("fuse.coverage", c.len(), format!("need one map per frame ({})", frames.len())));
        }
        for (i, m) in c.iter().enumerate() {
            if m.len() != w * h {
                return Err(Error::invalid(format!("fuse.coverage[{i}]"), m.len(), format!("need {} values", w * h)));
            }
        }
    }
    if let Some(m) = measure {
        m.validate()?;
    }
    if let FusionMethod::Pyramid { levels } = method {
        if levels == 0 || levels > 32 {
            return Err(Error::invalid("fuse.method.levels", levels, "must be in [1, 32]"));
        }
    }
    Ok((w, h))
}

/// Selection and blend of a checked stack with its focus maps.
fn fuse_checked(frames: &[Image], coverage: Option<&[Vec<f32>]>, maps: &[Vec<f32>], method: FusionMethod, w: usize, h: usize) -> Fused {
    let cov_of = |k: usize, i: usize| -> f32 { coverage.map_or(1.0, |c| c[k][i].clamp(0.0, 1.0)) };

    // Argmax of coverage-weighted focus; ties go to the lowest index (deterministic). Pixels in
    // parallel, frames in order at each pixel: the same comparisons as frame by frame.
    let mut best = vec![f32::NEG_INFINITY; w * h];
    let mut index_map = vec![0u16; w * h];
    let mut max_cov = vec![0.0f32; w * h];
    best.par_iter_mut().zip(index_map.par_iter_mut()).zip(max_cov.par_iter_mut()).enumerate().for_each(|(i, ((b, ix), mc))| {
        for (k, fm) in maps.iter().enumerate() {
            let c = cov_of(k, i);
            let v = fm[i] * c;
            if v > *b {
                *b = v;
                *ix = k as u16;
            }
            *mc = mc.max(c);
        }
    });

    let mut image = Image::new(w as u32, h as u32);
    match method {
        FusionMethod::Argmax => {
            image.data.par_iter_mut().enumerate().for_each(|(i, p)| *p = frames[index_map[i] as usize].data[i]);
        }
        FusionMethod::Pyramid { levels } => {
            let levels = pyramid::usable_levels(w, h, levels);
            // Each frame's filled copy and selection mask made when the blend takes it: one
            // frame's planes alive at a time instead of the whole stack's.
            let mean = coverage.map(|_| covered_mean(frames, &cov_of, w * h));
            let stack = frames.iter().enumerate().map(|(k, f)| {
                let filled = match &mean {
                    None => f.data.clone(),
                    Some(mean) => fill_uncovered(f, k, mean, &cov_of),
                };
                let mask: Vec<f32> = index_map.par_iter().map(|&j| if j as usize == k { 1.0 } else { 0.0 }).collect();
                (filled, mask)
            });
            image.data = pyramid::blend_owned(stack, w, h, levels);
        }
    }
    let focus = best.into_iter().map(|v| v.max(0.0)).collect();
    Fused { image, index_map, focus, coverage: max_cov }
}

/// The coverage-weighted mean of the stack at every pixel (0 where no frame covers it).
fn covered_mean(frames: &[Image], cov_of: &(dyn Fn(usize, usize) -> f32 + Sync), n: usize) -> Vec<[f32; 3]> {
    (0..n)
        .into_par_iter()
        .map(|i| {
            let (mut s, mut c) = ([0.0f32; 3], 0.0f32);
            for (k, f) in frames.iter().enumerate() {
                let ck = cov_of(k, i);
                let p = f.data[i];
                s = [s[0] + ck * p[0], s[1] + ck * p[1], s[2] + ck * p[2]];
                c += ck;
            }
            if c > 0.0 {
                [s[0] / c, s[1] / c, s[2] / c]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}

/// Frame `k` with its uncovered part replaced by the stack's covered mean there.
fn fill_uncovered(f: &Image, k: usize, mean: &[[f32; 3]], cov_of: &(dyn Fn(usize, usize) -> f32 + Sync)) -> Vec<[f32; 3]> {
    f.data
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let c = cov_of(k, i);
            let m = mean[i];
            [c * p[0] + (1.0 - c) * m[0], c * p[1] + (1.0 - c) * m[1], c * p[2] + (1.0 - c) * m[2]]
        })
        .collect()
}

/// Clamp negative values to 0: what [`register`] does to its frames, and what callers fusing
/// light (radiance, irradiance) do to a pyramid blend, which undershoots at bright edges on black.
/// [`fuse`] itself stays linear (a one-level pyramid is exactly the argmax, for signed data too).
pub fn clamp_non_negative(img: &mut Image) {
    img.data.par_iter_mut().for_each(|p| *p = p.map(|c| c.max(0.0)));
}

/// Register a stack: warp frame k with `dst_from_src[k]` into a `out_w` x `out_h` reference
/// grid, clamped at 0. Returns the warped frames and their coverage maps, ready for [`fuse`].
pub fn register(
    frames: &[Image],
    dst_from_src: &[DMat3],
    out_w: u32,
    out_h: u32,
    resampler: Resampler,
) -> Result<(Vec<Image>, Vec<Vec<f32>>)> {
    if frames.len() != dst_from_src.len() {
        return Err(Error::invalid(
            "register.dst_from_src",
            dst_from_src.len(),
            format!("need one homography per frame ({})", frames.len()),
        ));
    }
    let mut imgs = Vec::with_capacity(frames.len());
    let mut covs = Vec::with_capacity(frames.len());
    for (f, h) in frames.iter().zip(dst_from_src) {
        let (mut i, c) = warp_homography(f, *h, out_w, out_h, resampler)?;
        // Lanczos-3 and bicubic ring with negative lobes at hard edges; light is never
        // negative, so everything downstream sees only physical values.
        clamp_non_negative(&mut i);
        imgs.push(i);
        covs.push(c);
    }
    Ok((imgs, covs))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn textured(w: u32, h: u32, phase: f64) -> Image {
        let mut img = Image::new(w, h);
        for (i, p) in img.data.iter_mut().enumerate() {
            let (x, y) = ((i % w as usize) as f64, (i / w as usize) as f64);
            let v = (0.5 + 0.4 * (x * (0.3 + phase) + y * 0.7 * phase).sin() * (y * 0.2 + phase).cos()) as f32;
            *p = [v, v * 0.8, 1.0 - v];
        }
        img
    }

    /// Shared focus maps (computed once, frames in parallel) give the same fusion as `fuse`
    /// computing them itself, for both methods, with partial coverage; and are the maps
    /// `focus_map` gives frame by frame.
    #[test]
    fn fusion_with_shared_focus_maps_equals_fuse() {
        let (w, h) = (41u32, 29u32);
        let frames: Vec<Image> = (0..4).map(|k| textured(w, h, 0.2 + 0.15 * k as f64)).collect();
        let cov: Vec<Vec<f32>> =
            (0..4).map(|k| (0..(w * h) as usize).map(|i| if (i + 7 * k) % 11 == 0 { 0.0 } else if i % 5 == k { 0.5 } else { 1.0 }).collect()).collect();
        for measure in [FocusMeasure::default(), FocusMeasure::Tenengrad { window_px: 5 }] {
            let maps = focus_maps(&frames, measure).unwrap();
            for (f, m) in frames.iter().zip(&maps) {
                assert_eq!(*m, focus_map(f, measure).unwrap());
            }
            for method in [FusionMethod::Argmax, FusionMethod::Pyramid { levels: 4 }] {
                let direct = fuse(&frames, Some(&cov), measure, method).unwrap();
                let shared = fuse_with_maps(&frames, Some(&cov), &maps, method).unwrap();
                assert_eq!(direct, shared, "{measure:?} {method:?}");
                assert!(direct.index_map.iter().any(|&k| k != direct.index_map[0]), "the test stack must mix frames");
            }
        }
        let maps = focus_maps(&frames, FocusMeasure::default()).unwrap();
        assert!(fuse_with_maps(&frames, Some(&cov), &maps[..3], FusionMethod::Argmax).is_err());
        let mut short = maps.clone();
        short[2].pop();
        assert!(fuse_with_maps(&frames, Some(&cov), &short, FusionMethod::Argmax).is_err());
    }
}
