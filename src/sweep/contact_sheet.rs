//! The contact sheet: every frame of a dataset downscaled into one labelled grid. A run hands in
//! the cells of the frames it rendered ([`cell_from_image`] of the image it wrote, the same f32
//! values as the EXR's RGB), so only frames from earlier runs are read back from their EXRs.

use crate::dataset::{self, Manifest};
use crate::error::Result;
use crate::output::{read_exr_layers, write_png_srgb};
use crate::raster::Image;
use std::collections::BTreeMap;
use std::path::Path;

/// Where the frames go on the sheet: `cols` x `rows` cells of `cw` x `ch` px (the frame box-
/// downscaled by `f`), `gap` px apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct SheetLayout {
    cols: u32,
    rows: u32,
    f: u32,
    cw: u32,
    ch: u32,
    gap: u32,
}

impl SheetLayout {
    /// The layout of `n` frames of `w` x `h` px.
    pub(crate) fn new(n: usize, w: u32, h: u32) -> Self {
        let cols = ((n as f64).sqrt().ceil() as u32).max(1);
        let rows = (n as u32).div_ceil(cols);
        // Integer box downscale so the sheet is at most ~1600 px wide.
        let f = ((w * cols) as f64 / 1600.0).ceil().max(1.0) as u32;
        SheetLayout { cols, rows, f, cw: (w / f).max(1), ch: (h / f).max(1), gap: 4 }
    }
}

/// A frame's cell (no label yet): the mean of each `f` x `f` box of its linear RGB.
pub(crate) fn cell_from_image(img: &Image, l: &SheetLayout) -> Image {
    let (f, cw, ch) = (l.f, l.cw, l.ch);
    let mut cell = Image::new(cw, ch);
    for y in 0..ch {
        for x in 0..cw {
            let mut s = [0.0f64; 3];
            let mut c = 0.0;
            for yy in y * f..((y + 1) * f).min(img.height) {
                for xx in x * f..((x + 1) * f).min(img.width) {
                    let p = img.get(xx, yy);
                    for i in 0..3 {
                        s[i] += p[i] as f64;
                    }
                    c += 1.0;
                }
            }
            let c = if c > 0.0 { c } else { 1.0 };
            cell.set(x, y, [(s[0] / c) as f32, (s[1] / c) as f32, (s[2] / c) as f32]);
        }
    }
    cell
}

/// All frames downscaled into one grid (row-major in frame order), each labelled with its index
/// and swept value (degrees or mm, as `sweep.unit`). `cells` holds frames' cells already made
/// (by frame index, with the layout they were made for); the others come from the EXRs.
pub(crate) fn write_contact_sheet(manifest: &Manifest, dir: &Path, out: &Path, cells: &BTreeMap<usize, (SheetLayout, Image)>) -> Result<()> {
    let n = manifest.frames.len();
    if n == 0 {
        return Ok(());
    }
    let l = SheetLayout::new(n, manifest.pixel_mapping.width_px, manifest.pixel_mapping.height_px);
    let (gap, cw, ch) = (l.gap, l.cw, l.ch);
    let mut sheet = Image::new(l.cols * cw + (l.cols + 1) * gap, l.rows * ch + (l.rows + 1) * gap);
    for v in sheet.data.iter_mut() {
        *v = [0.18; 3];
    }
    for (k, fr) in manifest.frames.iter().enumerate() {
        let mut cell = match cells.get(&k) {
            Some((made_for, cell)) if *made_for == l => cell.clone(),
            _ => cell_from_image(&read_exr_layers(&dir.join(&fr.files.exr))?.rgb, &l),
        };
        let (cx, cy) = (k as u32 % l.cols, k as u32 / l.cols);
        let (x0, y0) = (gap + cx * (cw + gap), gap + cy * (ch + gap));
        let label = format!("{k}  {:+.2}", fr.value);
        let scale = (cw / 120).clamp(1, 3);
        dataset::draw_label(&mut cell, 2, 2, scale, &label);
        for y in 0..ch {
            for x in 0..cw {
                sheet.set(x0 + x, y0 + y, cell.get(x, y));
            }
        }
    }
    write_png_srgb(out, &sheet)
}
