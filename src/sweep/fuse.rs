//! Registration and omnifocus fusion of a sweep dataset (paper §4).
//!
//! Reads `DIR/manifest.json`, warps every frame onto the reference frame with its analytic
//! homography (`homography.to_reference_px`; Lanczos-3 by default, a resampler that does not
//! blur), and fuses the registered stack ([`crate::fusion::fuse`]) by per-pixel argmax of a focus
//! measure (the paper's method) and by Laplacian-pyramid blending. Writes into `DIR/fused/` (or
//! `OUT`):
//! - `omnifocus_argmax.exr/.png`, `omnifocus_pyramid.exr/.png` (linear EXR, sRGB PNG);
//! - `index_map.png`: the frame chosen at each pixel (colour map from frame 0, dark violet, to
//!   the last frame, yellow; black where no frame covers the pixel) and `index_map.json` legend;
//! - `fuse.json` ([`FuseReport`]): PSNR and SSIM (sRGB display values, peak 1) of each fused
//!   image, and of every registered frame, against `reference_pinhole` when it exists; and per
//!   depth region the mean focus measure of every registered frame, the best single frame and
//!   each fused image.
//!
//! Depth regions: the chief-ray depth map of the reference pose (`ground_truth/reference.exr`,
//! else the reference frame's, else the pinhole's mean-depth layer) is segmented by sorting the
//! depths of the pixels that hit something and cutting wherever consecutive depths differ by more
//! than [`DEPTH_GAP`] (relative). Regions smaller than [`MIN_REGION_PX`] are dropped. For the
//! card scene this yields the three cards. A frame's mean focus in a region uses only the region
//! pixels that frame covers completely after warping.

use crate::dataset::{self, read_manifest, Manifest, MANIFEST_FILE};
use crate::error::{Error, Result};
use crate::fusion::metrics::{mean_in_region, Reference, Region, ValueSpace};
use crate::fusion::{focus_map, focus_maps, fuse_with_maps, register, FocusMeasure, FusionMethod, Resampler};
use crate::output::{read_exr_layers, write_exr_image, write_json, write_png_srgb};
use crate::raster::Image;
use rayon::prelude::*;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Relative depth gap that separates two regions.
pub(crate) const DEPTH_GAP: f64 = 0.03;
/// Smallest region kept (pixels).
pub(crate) const MIN_REGION_PX: usize = 16;

/// Options of [`fuse_dataset`].
#[derive(Clone, Debug, PartialEq)]
pub struct FuseOptions {
    pub measure: FocusMeasure,
    pub methods: Vec<FusionMethod>,
    pub resampler: Resampler,
    /// One line on stderr per stage.
    pub progress: bool,
}

impl Default for FuseOptions {
    fn default() -> Self {
        FuseOptions {
            measure: FocusMeasure::default(),
            methods: vec![FusionMethod::Argmax, FusionMethod::default()],
            resampler: Resampler::Lanczos3,
            progress: false,
        }
    }
}

/// `log[:SIGMA_PX]` (default 1.5), `lapvar[:WINDOW_PX]` (default 9), `tenengrad[:WINDOW_PX]`
/// (default 9).
pub fn parse_measure(s: &str) -> Result<FocusMeasure> {
    let (name, arg) = match s.split_once(':') {
        Some((n, a)) => (n, Some(a)),
        None => (s, None),
    };
    let num = |d: f64| -> Result<f64> {
        match arg {
            None => Ok(d),
            Some(a) => a.trim().parse::<f64>().map_err(|_| Error::invalid("--measure", s, "the value after ':' must be a number")),
        }
    };
    let m = match name.trim().to_ascii_lowercase().as_str() {
        "log" => FocusMeasure::LoG { sigma_px: num(1.5)? },
        "lapvar" | "laplacian_variance" => FocusMeasure::LaplacianVariance { window_px: num(9.0)? as u32 },
        "tenengrad" => FocusMeasure::Tenengrad { window_px: num(9.0)? as u32 },
        _ => return Err(Error::invalid("--measure", s, "expected log[:sigma_px], lapvar[:window_px] or tenengrad[:window_px]")),
    };
    m.validate()?;
    Ok(m)
}

/// `argmax` or `pyramid[:LEVELS]` (default 6).
pub fn parse_method(s: &str) -> Result<FusionMethod> {
    let (name, arg) = match s.split_once(':') {
        Some((n, a)) => (n, Some(a)),
        None => (s, None),
    };
    match name.trim().to_ascii_lowercase().as_str() {
        "argmax" if arg.is_none() => Ok(FusionMethod::Argmax),
        "pyramid" => {
            let levels = match arg {
                None => 6,
                Some(a) => a.trim().parse::<u32>().map_err(|_| Error::invalid("--method", s, "levels must be an integer"))?,
            };
            if levels == 0 || levels > 32 {
                return Err(Error::invalid("--method", s, "levels must be in [1, 32]"));
            }
            Ok(FusionMethod::Pyramid { levels })
        }
        _ => Err(Error::invalid("--method", s, "expected argmax or pyramid[:levels]")),
    }
}

/// `lanczos3` | `bicubic` | `bilinear`.
pub fn parse_resampler(s: &str) -> Result<Resampler> {
    match s.trim().to_ascii_lowercase().as_str() {
        "lanczos3" | "lanczos" => Ok(Resampler::Lanczos3),
        "bicubic" | "cubic" => Ok(Resampler::Bicubic),
        "bilinear" | "linear" => Ok(Resampler::Bilinear),
        _ => Err(Error::invalid("--resampler", s, "expected lanczos3, bicubic or bilinear")),
    }
}

/// File-name tag of a method.
pub(crate) fn method_name(m: FusionMethod) -> &'static str {
    match m {
        FusionMethod::Argmax => "argmax",
        FusionMethod::Pyramid { .. } => "pyramid",
    }
}

fn measure_name(m: FocusMeasure) -> String {
    match m {
        FocusMeasure::LoG { sigma_px } => format!("log:{sigma_px}"),
        FocusMeasure::LaplacianVariance { window_px } => format!("lapvar:{window_px}"),
        FocusMeasure::Tenengrad { window_px } => format!("tenengrad:{window_px}"),
    }
}

fn resampler_name(r: Resampler) -> &'static str {
    match r {
        Resampler::Lanczos3 => "lanczos3",
        Resampler::Bicubic => "bicubic",
        Resampler::Bilinear => "bilinear",
    }
}

/// Quality of one image against the pinhole reference.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Quality {
    pub psnr_db: f64,
    pub ssim: f64,
}

/// One fused image.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FusedOutput {
    pub method: String,
    pub exr: PathBuf,
    pub png: PathBuf,
    /// Against the pinhole reference (sRGB, peak 1), when it exists.
    pub vs_pinhole: Option<Quality>,
}

/// One depth region and how sharp every image is there.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RegionReport {
    pub index: usize,
    pub pixels: usize,
    pub depth_min_mm: f64,
    pub depth_max_mm: f64,
    /// Bounding box in reference pixels: [x0, y0, x1, y1) (half-open).
    pub bbox_px: [u32; 4],
    pub centroid_px: [f64; 2],
    /// Mean focus measure of every registered frame (NaN-free: null where the frame covers none
    /// of the region).
    pub frame_focus: Vec<Option<f64>>,
    pub best_frame: Option<usize>,
    pub best_frame_focus: Option<f64>,
    pub worst_frame: Option<usize>,
    pub worst_frame_focus: Option<f64>,
    /// Mean focus of each fused image ("argmax", "pyramid").
    pub fused_focus: BTreeMap<String, f64>,
    /// Mean focus of the pinhole reference.
    pub pinhole_focus: Option<f64>,
}

/// What [`fuse_dataset`] did and measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FuseReport {
    pub dataset: PathBuf,
    pub out_dir: PathBuf,
    pub frames: usize,
    pub measure: String,
    pub resampler: String,
    pub outputs: Vec<FusedOutput>,
    pub index_map: PathBuf,
    /// Registered frame k against the pinhole reference.
    pub frames_vs_pinhole: Option<Vec<Quality>>,
    pub regions: Vec<RegionReport>,
    pub depth_source: Option<String>,
    pub elapsed_s: f64,
}

/// Segment a depth map (values ≤ 0 or non-finite = no hit) into regions separated by relative
/// depth gaps > `gap`; regions below `min_px` pixels are dropped. Returns (mask, min, max) per
/// region, nearest first.
pub(crate) fn depth_regions(depth: &[f32], gap: f64, min_px: usize) -> Vec<(Vec<bool>, f64, f64)> {
    let mut d: Vec<f64> = depth.iter().filter(|v| v.is_finite() && **v > 0.0).map(|v| *v as f64).collect();
    d.sort_by(|a, b| a.total_cmp(b));
    let mut ranges = Vec::new();
    let mut lo = 0usize;
    for i in 1..=d.len() {
        if i == d.len() || d[i] > d[i - 1] * (1.0 + gap) {
            if i > lo {
                ranges.push((d[lo], d[i - 1], i - lo));
            }
            lo = i;
        }
    }
    ranges
        .into_iter()
        .filter(|r| r.2 >= min_px)
        .map(|(a, b, _)| {
            let mask = depth.iter().map(|v| v.is_finite() && (*v as f64) >= a && (*v as f64) <= b).collect();
            (mask, a, b)
        })
        .collect()
}

/// PSNR and SSIM (sRGB, peak 1) against the pinhole reference, prepared once for all images.
fn quality(a: &Image, pin: &Reference) -> Result<Quality> {
    let (psnr_db, ssim) = pin.psnr_ssim(a, 1.0)?;
    Ok(Quality { psnr_db, ssim })
}

fn region_mean(map: &[f32], w: u32, h: u32, mask: &[bool]) -> Result<Option<f64>> {
    if !mask.iter().any(|m| *m) {
        return Ok(None);
    }
    Ok(Some(mean_in_region(map, w, h, Region::Mask(mask))?))
}

/// The index map's legend: rows of (colour swatch, "frame value") entries under the map, white
/// text on black, as many entries per row as fit in `width`. Returns (height, pixels).
fn legend_strip(width: u32, entries: &[([u8; 3], String)]) -> (u32, Vec<[u8; 3]>) {
    let s = (width / 500).clamp(1, 4);
    let line_h = 9 * s;
    let label_w = |t: &str| (t.chars().count() as u32 * 4 + 1) * s;
    let cell_w = entries.iter().map(|(_, t)| 8 * s + 2 * s + label_w(t) + 6 * s).max().unwrap_or(1);
    let per_row = (width / cell_w.max(1)).max(1) as usize;
    let rows = entries.len().div_ceil(per_row) as u32;
    let height = rows * line_h + 2 * s;
    let mut img = Image::new(width, height);
    let mut swatches = Vec::new();
    for (i, (rgb, text)) in entries.iter().enumerate() {
        let (cx, cy) = ((i % per_row) as u32 * cell_w + s, (i / per_row) as u32 * line_h + 2 * s);
        swatches.push((cx, cy, *rgb));
        dataset::draw_label(&mut img, cx + 10 * s, cy, s, text);
    }
    let mut px: Vec<[u8; 3]> = img.data.iter().map(|p| p.map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)).collect();
    for (cx, cy, rgb) in swatches {
        for y in cy..(cy + 7 * s).min(height) {
            for x in cx..(cx + 8 * s).min(width) {
                px[(y * width + x) as usize] = rgb;
            }
        }
    }
    (height, px)
}

/// Register and fuse the dataset in `dir` (see the module docs). `out` defaults to `DIR/fused`.
pub fn fuse_dataset(dir: &Path, out: Option<&Path>, opts: &FuseOptions) -> Result<FuseReport> {
    let start = Instant::now();
    if opts.methods.is_empty() {
        return Err(Error::invalid("--method", "(none)", "give at least one fusion method"));
    }
    opts.measure.validate()?;
    let mpath = dir.join(MANIFEST_FILE);
    let m: Manifest = read_manifest(&mpath)?;
    if m.frames.is_empty() {
        return Err(Error::parse(&mpath, "the manifest lists no frames"));
    }
    let (w, h) = (m.pixel_mapping.width_px, m.pixel_mapping.height_px);
    let (frames, hs) = read_stack(dir, &m)?;
    let say = |msg: String| {
        if opts.progress {
            eprintln!("fuse: {msg} ({:.1} s)", start.elapsed().as_secs_f64());
        }
    };
    say(format!("read {} frames of {w}x{h} px; registering onto the reference", frames.len()));
    let (reg, cov) = register(&frames, &hs, w, h, opts.resampler)?;
    drop(frames);

    let out_dir = out.map(Path::to_path_buf).unwrap_or_else(|| dir.join("fused"));
    write_registered(&out_dir, &m, &reg)?;
    let pinhole = match &m.reference_pinhole {
        Some(p) if dir.join(&p.exr).is_file() => Some(read_exr_layers(&dir.join(&p.exr))?),
        _ => None,
    };
    let pin_rgb = pinhole.as_ref().map(|p| &p.rgb);
    let pin_ref = pin_rgb.map(|p| Reference::new(p, ValueSpace::Srgb));

    // The frames' focus maps, once for every method and the region report.
    say("focus measure of every registered frame".into());
    let frame_maps = focus_maps(&reg, opts.measure)?;
    let stack = Stack { frames: &reg, coverage: &cov, focus_maps: &frame_maps, width: w, height: h };
    let index_path = out_dir.join("index_map.png");
    let (outputs, fused_images) = fuse_methods(&out_dir, &index_path, &m, &stack, pin_ref.as_ref(), opts, &say)?;
    if pin_ref.is_some() {
        say("registered frames against the pinhole (PSNR, SSIM)".into());
    }
    let frames_vs_pinhole = match &pin_ref {
        Some(p) => Some(reg.par_iter().map(|f| quality(f, p)).collect::<Vec<Result<Quality>>>().into_iter().collect::<Result<Vec<_>>>()?),
        None => None,
    };

    say("per-region focus (depth regions from the reference ground truth)".into());
    let (depth, depth_source) = reference_depth(dir, &m, pinhole.as_ref());
    let regions = match depth.filter(|d| d.len() == w as usize * h as usize) {
        Some(depth) => region_reports(&depth, &stack, &fused_images, pin_rgb, opts.measure)?,
        None => Vec::new(),
    };

    let report = FuseReport {
        dataset: dir.to_path_buf(),
        out_dir: out_dir.clone(),
        frames: reg.len(),
        measure: measure_name(opts.measure),
        resampler: resampler_name(opts.resampler).into(),
        outputs,
        index_map: index_path,
        frames_vs_pinhole,
        regions,
        depth_source,
        elapsed_s: start.elapsed().as_secs_f64(),
    };
    say(format!("wrote {}", out_dir.display()));
    let jpath = out_dir.join("fuse.json");
    write_json(&jpath, &serde_json::to_value(&report).map_err(|e| Error::parse(&jpath, e.to_string()))?)?;
    Ok(report)
}

/// A fused image and the name of its method.
type NamedImage = (String, Image);

/// Fuse the registered stack by each method; write each omnifocus image (and, once, the index
/// map) and score it against the pinhole reference when there is one.
fn fuse_methods(
    out_dir: &Path,
    index_path: &Path,
    m: &Manifest,
    stack: &Stack,
    pin_ref: Option<&Reference>,
    opts: &FuseOptions,
    say: &dyn Fn(String),
) -> Result<(Vec<FusedOutput>, Vec<NamedImage>)> {
    let mut outputs = Vec::new();
    let mut fused_images: Vec<(String, Image)> = Vec::new();
    for method in &opts.methods {
        let name = method_name(*method);
        say(format!("focus measure + {name} fusion"));
        let mut fused = fuse_with_maps(stack.frames, Some(stack.coverage), stack.focus_maps, *method)?;
        crate::fusion::clamp_non_negative(&mut fused.image);
        let exr = out_dir.join(format!("omnifocus_{name}.exr"));
        let png = out_dir.join(format!("omnifocus_{name}.png"));
        let (e, p) = rayon::join(|| write_exr_image(&exr, &fused.image), || write_png_srgb(&png, &fused.image));
        e?;
        p?;
        if fused_images.is_empty() {
            // The index map is the same for every method (argmax selection of the focus measure).
            write_index_map(out_dir, index_path, m, &fused)?;
        }
        let q = match pin_ref {
            Some(p) => Some(quality(&fused.image, p)?),
            None => None,
        };
        outputs.push(FusedOutput { method: name.into(), exr, png, vs_pinhole: q });
        fused_images.push((name.into(), fused.image));
    }
    Ok((outputs, fused_images))
}

/// Every frame's linear RGB (at the manifest's size) and its homography onto the reference.
fn read_stack(dir: &Path, m: &Manifest) -> Result<(Vec<Image>, Vec<glam::DMat3>)> {
    let (w, h) = (m.pixel_mapping.width_px, m.pixel_mapping.height_px);
    // Frames read in parallel (the EXR decoding of one frame does not fill both cores); the
    // error reported is the first in frame order, as with a serial read.
    let read_one = |f: &dataset::FrameEntry| -> Result<Image> {
        let p = dir.join(&f.files.exr);
        if !p.is_file() {
            return Err(Error::io(&p, std::io::Error::new(std::io::ErrorKind::NotFound, format!("frame {} is missing: finish the sweep first (re-run `tiltlens sweep`)", f.index))));
        }
        let img = read_exr_layers(&p)?.rgb;
        if (img.width, img.height) != (w, h) {
            return Err(Error::parse(&p, format!("is {}x{}, the manifest says {w}x{h}", img.width, img.height)));
        }
        Ok(img)
    };
    let read: Vec<Result<Image>> = m.frames.par_iter().map(read_one).collect();
    let frames = read.into_iter().collect::<Result<Vec<_>>>()?;
    let hs = m.frames.iter().map(|f| dataset::mat3_from_rows(&f.homography.to_reference_px)).collect();
    Ok((frames, hs))
}

/// The registered frames themselves (what the fusion sees), for inspection and comparison with
/// other registered stacks such as the paper's Zemax frames.
fn write_registered(out_dir: &Path, m: &Manifest, reg: &[Image]) -> Result<()> {
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    let reg_dir = out_dir.join("registered");
    std::fs::create_dir_all(&reg_dir).map_err(|e| Error::io(&reg_dir, e))?;
    // Frames in parallel (PNG compression is serial per file); the first failure in frame order.
    let written: Vec<Result<()>> =
        m.frames.par_iter().zip(reg).map(|(f, img)| write_png_srgb(&reg_dir.join(format!("frame_{:03}.png", f.index)), img)).collect();
    written.into_iter().collect()
}

/// `index_map.png` (the chosen frame per pixel, with a legend strip) and `index_map.json`.
fn write_index_map(out_dir: &Path, index_path: &Path, m: &Manifest, fused: &crate::fusion::Fused) -> Result<()> {
    let (w, h) = (m.pixel_mapping.width_px, m.pixel_mapping.height_px);
    let n = m.frames.len();
    let colour = |k: usize| dataset::colormap(if n > 1 { k as f64 / (n - 1) as f64 } else { 0.0 });
    let rgb: Vec<[u8; 3]> = fused
        .index_map
        .iter()
        .zip(&fused.coverage)
        .map(|(&k, &c)| if c <= 0.0 { [0, 0, 0] } else { colour(k as usize) })
        .collect();
    let legend_entries: Vec<([u8; 3], String)> = m.frames.iter().map(|f| (colour(f.index), format!("{} {:+.2}", f.index, f.value))).collect();
    let (lh, legend) = legend_strip(w, &legend_entries);
    let mut with_legend = rgb;
    with_legend.extend(legend);
    dataset::write_png_rgb8(index_path, w, h + lh, &with_legend)?;
    let legend: Vec<serde_json::Value> =
        m.frames.iter().map(|f| serde_json::json!({ "frame": f.index, "value": f.value, "rgb": colour(f.index) })).collect();
    write_json(&out_dir.join("index_map.json"), &serde_json::json!({ "unit": m.sweep.unit, "uncovered_rgb": [0, 0, 0], "frames": legend }))
}

/// The reference pose's chief-ray depth and where it came from: the reference ground truth,
/// else the reference frame's, else the pinhole's mean-depth layer.
fn reference_depth(dir: &Path, m: &Manifest, pinhole: Option<&crate::output::ExrLayers>) -> (Option<Vec<f32>>, Option<String>) {
    let gt_depth = |g: &str| dataset::read_exr_channels(&dir.join(g)).ok().map(|c| c.get(dataset::GT_DEPTH_CHANNEL).map(|d| d.to_vec()));
    // A ground truth that reads back but lacks the depth channel is still named as the source
    // when nothing later supplies a depth (as before the split).
    let mut source = None;
    if let Some(g) = m.reference_pinhole.as_ref().and_then(|p| p.ground_truth.as_ref()) {
        if let Some(d) = gt_depth(g) {
            if d.is_some() {
                return (d, Some(g.clone()));
            }
            source = Some(g.clone());
        }
    }
    if let Some(g) = m.reference.frame.and_then(|k| m.frames[k].files.ground_truth.clone()) {
        if let Some(d) = gt_depth(&g) {
            if d.is_some() {
                return (d, Some(g));
            }
            source = Some(g);
        }
    }
    match pinhole.and_then(|p| p.depth.clone()) {
        Some(d) => (Some(d), m.reference_pinhole.as_ref().map(|p| format!("{} (Z layer)", p.exr))),
        None => (None, source),
    }
}

/// The registered stack and its coverage, at the reference size.
struct Stack<'a> {
    frames: &'a [Image],
    coverage: &'a [Vec<f32>],
    /// Each frame's focus map ([`focus_maps`]).
    focus_maps: &'a [Vec<f32>],
    width: u32,
    height: u32,
}

/// Per depth region: its extent and the mean focus of every registered frame, each fused image
/// and the pinhole reference.
fn region_reports(depth: &[f32], stack: &Stack, fused_images: &[(String, Image)], pin_rgb: Option<&Image>, measure: FocusMeasure) -> Result<Vec<RegionReport>> {
    let frame_maps = stack.focus_maps;
    // The fused images' and the pinhole's maps side by side (each map as computed alone).
    let (fused_maps, pin_map) = rayon::join(
        || fused_images.par_iter().map(|(n, img)| Ok((n.clone(), focus_map(img, measure)?))).collect::<Vec<Result<(String, Vec<f32>)>>>(),
        || pin_rgb.map(|p| focus_map(p, measure)),
    );
    let fused_maps: Vec<(String, Vec<f32>)> = fused_maps.into_iter().collect::<Result<_>>()?;
    let pin_map = pin_map.transpose()?;
    depth_regions(depth, DEPTH_GAP, MIN_REGION_PX)
        .into_iter()
        .enumerate()
        .map(|(i, (mask, lo, hi))| region_report(i, &mask, (lo, hi), stack, frame_maps, &fused_maps, pin_map.as_deref()))
        .collect()
}

fn region_report(
    index: usize,
    mask: &[bool],
    (lo, hi): (f64, f64),
    stack: &Stack,
    frame_maps: &[Vec<f32>],
    fused_maps: &[(String, Vec<f32>)],
    pin_map: Option<&[f32]>,
) -> Result<RegionReport> {
    let (w, h) = (stack.width, stack.height);
    let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0u32, 0u32);
    let (mut sx, mut sy, mut cnt) = (0.0f64, 0.0f64, 0usize);
    for (j, _) in mask.iter().enumerate().filter(|(_, m)| **m) {
        let (x, y) = ((j % w as usize) as u32, (j / w as usize) as u32);
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x + 1);
        y1 = y1.max(y + 1);
        sx += x as f64 + 0.5;
        sy += y as f64 + 0.5;
        cnt += 1;
    }
    let mut frame_focus = Vec::with_capacity(frame_maps.len());
    for (k, fm) in frame_maps.iter().enumerate() {
        let covered: Vec<bool> = mask.iter().zip(&stack.coverage[k]).map(|(m, c)| *m && *c >= 0.999).collect();
        frame_focus.push(region_mean(fm, w, h, &covered)?);
    }
    let valid = || frame_focus.iter().enumerate().filter_map(|(k, v)| v.map(|v| (k, v)));
    let best = valid().max_by(|a, b| a.1.total_cmp(&b.1));
    let worst = valid().min_by(|a, b| a.1.total_cmp(&b.1));
    let mut fused_focus = BTreeMap::new();
    for (n, fm) in fused_maps {
        if let Some(v) = region_mean(fm, w, h, mask)? {
            fused_focus.insert(n.clone(), v);
        }
    }
    let pinhole_focus = match pin_map {
        Some(pm) => region_mean(pm, w, h, mask)?,
        None => None,
    };
    Ok(RegionReport {
        index,
        pixels: cnt,
        depth_min_mm: lo,
        depth_max_mm: hi,
        bbox_px: [x0, y0, x1, y1],
        centroid_px: [sx / cnt.max(1) as f64, sy / cnt.max(1) as f64],
        best_frame: best.map(|b| b.0),
        best_frame_focus: best.map(|b| b.1),
        worst_frame: worst.map(|b| b.0),
        worst_frame_focus: worst.map(|b| b.1),
        frame_focus,
        fused_focus,
        pinhole_focus,
    })
}
