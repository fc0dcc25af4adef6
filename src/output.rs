//! Files written by tiltlens: OpenEXR renders with optional AOV layers, sRGB PNG previews and
//! JSON sidecars — all written atomically.
//!
//! **Atomic writes** (ARCHITECTURE.md): the bytes go to a new file `NAME.tmp-<pid>-<random>` in
//! the destination's own directory (created with `create_new`, so an existing file or a planted
//! symlink is never opened; the final `rename` stays within one file system and is atomic on
//! POSIX), are flushed and synced, and only then renamed over `NAME`. A destination that is a
//! symbolic link is refused. Any error on the way removes the temporary file, so a reader sees
//! either the old file, or the complete new one, never half of it. EXRs carry the standard
//! `software` header attribute ("tiltlens VERSION"), which [`check_overwrite`] uses to tell our
//! outputs from files a render must not replace.
//!
//! **EXR**: one single-part scan-line image, ZIP-compressed (lossless), every channel float32
//! linear; the `exr` crate writes the header and chunk table, [`exr_zip`] the blocks (a faster
//! deflate than the crate's own) and the crate reads them back. Channel names:
//! - `R`, `G`, `B`: the rendered image (linear Rec.709);
//! - `Z`: mean first-hit depth in mm along the camera ray (the OpenEXR name for depth; +∞ where
//!   no sample hit);
//! - `P.x`, `P.y`, `P.z`: mean first-hit world position (mm);
//! - `N.x`, `N.y`, `N.z`: mean first-hit shading normal;
//! - `variance.R`, `variance.G`, `variance.B`: variance of each pixel's mean, per channel.
//!
//! **PNG**: 8-bit sRGB, linear values clamped to [0, 1] (NaN → 0) and encoded with the sRGB OETF
//! (IEC 61966-2-1): `12.92 v` for `v ≤ 0.0031308`, else `1.055 v^(1/2.4) − 0.055`, rounded.

use crate::error::{Error, Result};
use crate::film::Film;
use crate::raster::Image;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

mod exr_zip;

/// Optional EXR layers beyond RGB.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Layer {
    Depth,
    Position,
    Normal,
    Variance,
}

impl Layer {
    pub const ALL: [Layer; 4] = [Layer::Depth, Layer::Position, Layer::Normal, Layer::Variance];

    /// The EXR channel names of this layer.
    pub fn channel_names(self) -> &'static [&'static str] {
        match self {
            Layer::Depth => &["Z"],
            Layer::Position => &["P.x", "P.y", "P.z"],
            Layer::Normal => &["N.x", "N.y", "N.z"],
            Layer::Variance => &["variance.R", "variance.G", "variance.B"],
        }
    }
}

/// The contents of a tiltlens EXR: RGB plus whichever layers are present.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ExrLayers {
    pub rgb: Image,
    /// Depth (mm), row-major like `rgb`.
    pub depth: Option<Vec<f32>>,
    pub position: Option<Image>,
    pub normal: Option<Image>,
    pub variance: Option<Image>,
}

impl ExrLayers {
    /// The film's mean image plus the requested layers. Each is one serial pass over the film
    /// (144 B a pixel: 1.4 GB at 3380 x 2800), so they run side by side on the rayon pool; every
    /// value is computed as alone, so the layers are the same to the bit.
    pub fn from_film(film: &Film, layers: &[Layer]) -> Self {
        use rayon::prelude::*;
        let has = |l: Layer| layers.contains(&l);
        // One task per conversion: [mean, depth, position, normal, variance].
        let mut images: [Option<Image>; 4] = Default::default();
        let mut depth = None;
        rayon::join(
            || {
                images.par_iter_mut().enumerate().for_each(|(k, slot)| {
                    *slot = match k {
                        0 => Some(film.mean_image()),
                        1 if has(Layer::Position) => Some(film.position_layer()),
                        2 if has(Layer::Normal) => Some(film.normal_layer()),
                        3 if has(Layer::Variance) => Some(film.variance_image()),
                        _ => None,
                    }
                })
            },
            || depth = has(Layer::Depth).then(|| film.depth_layer()),
        );
        let [rgb, position, normal, variance] = images;
        ExrLayers { rgb: rgb.unwrap_or_else(|| unreachable!("slot 0 is always set")), depth, position, normal, variance }
    }
}

/// A fresh random 64-bit value: std's `RandomState` is seeded from the OS per process, mixed
/// with the time and a counter so that two calls never repeat.
fn random_u64() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    h.write_u128(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos()));
    h.write_u32(std::process::id());
    h.finish()
}

/// Create the temporary file `NAME.tmp-<pid>-<random>` beside `path` with `create_new`
/// (O_CREAT | O_EXCL: never opens an existing file and never follows a planted symlink, even a
/// dangling one). The `NAME.tmp-` prefix is what `sweep`'s stale-temp cleanup matches.
fn create_temp(path: &Path) -> Result<(PathBuf, File)> {
    let name = path
        .file_name()
        .ok_or_else(|| Error::io(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, "the path has no file name")))?;
    let mut last = None;
    for _ in 0..16 {
        let mut tmp = name.to_os_string();
        tmp.push(format!(".tmp-{}-{:016x}", std::process::id(), random_u64()));
        let tmp = path.with_file_name(tmp);
        match std::fs::OpenOptions::new().write(true).create_new(true).open(&tmp) {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some((tmp, e)),
            Err(e) => return Err(Error::io(&tmp, e)),
        }
    }
    let (tmp, e) = last.expect("the loop ran");
    Err(Error::io(tmp, e))
}

/// Refuse to write to `path` when it is a symbolic link (renaming over it would replace the
/// link, and a reader following it would not see our file; a planted link is an attack).
fn refuse_symlink(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "is a symbolic link; refusing to replace it (remove it or write elsewhere)"),
        )),
        Ok(m) if m.is_dir() => Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::InvalidInput, "is a directory; cannot write a file there"))),
        _ => Ok(()),
    }
}

/// Write a file atomically: `write` fills a buffered writer on a new temporary file
/// `NAME.tmp-<pid>-<random>` (same directory, created exclusively), which is then synced and
/// renamed to `path`. A `path` that is a symbolic link is refused. On any error the temporary
/// file is removed and `path` is untouched.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> Result<()>,
{
    refuse_symlink(path)?;
    let (tmp, file) = create_temp(path)?;
    let result = (|| {
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| Error::io(&tmp, e.into_error()))?;
        file.sync_all().map_err(|e| Error::io(&tmp, e))?;
        drop(file);
        // Checked again just before the rename: the window is the write itself.
        refuse_symlink(path)?;
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// The EXR header attribute that marks a file as written by tiltlens (`software`, a standard
/// OpenEXR attribute), e.g. "tiltlens 0.1.0".
pub(crate) fn software_tag() -> String {
    format!("tiltlens {}", env!("CARGO_PKG_VERSION"))
}

/// Whether `exr` carries our `software` header attribute (only the header is read).
fn exr_is_ours(exr: &Path) -> bool {
    match exr::meta::MetaData::read_from_file(exr, false) {
        Ok(m) => m.headers.iter().any(|h| h.own_attributes.software_name.as_ref().is_some_and(|t| t.as_slice().starts_with(b"tiltlens"))),
        Err(_) => false,
    }
}

/// Whether `json` is a tiltlens sidecar (`"software": {"name": "tiltlens"}`); read bounded.
fn sidecar_is_ours(json: &Path) -> bool {
    let Ok(text) = crate::limits::read_text_bounded(json, crate::limits::MAX_TEXT_BYTES, "the JSON sidecar") else { return false };
    serde_json::from_str::<serde_json::Value>(&text).is_ok_and(|v| v["software"]["name"] == "tiltlens")
}

/// Before a render writes `exr` and its siblings (`x.png`, `x.json`): refuse symbolic links,
/// and refuse to overwrite an existing file that tiltlens did not write — unless `force`. An
/// existing EXR is ours when its header has our `software` attribute or its JSON sidecar is
/// ours; an existing PNG or JSON is ours when the sidecar is ours.
pub(crate) fn check_overwrite(exr: &Path, force: bool) -> Result<()> {
    let (png, json) = (exr.with_extension("png"), exr.with_extension("json"));
    for p in [exr, png.as_path(), json.as_path()] {
        refuse_symlink(p)?;
        // A FIFO or device there would block or mislead the checks below (and is never ours).
        if let Ok(m) = std::fs::symlink_metadata(p) {
            if !m.is_file() {
                return Err(Error::io(p, std::io::Error::new(std::io::ErrorKind::InvalidInput, "exists and is not a regular file; refusing to replace it")));
            }
        }
    }
    if force {
        return Ok(());
    }
    let ours_sidecar = json.exists() && sidecar_is_ours(&json);
    for p in [exr, png.as_path(), json.as_path()] {
        if !p.exists() {
            continue;
        }
        let ours = ours_sidecar || (p == exr && exr_is_ours(exr));
        if !ours {
            return Err(Error::io(
                p,
                std::io::Error::new(
                    std::io::ErrorKind::AlreadyExists,
                    "exists and is not a tiltlens output (no tiltlens EXR header, no tiltlens JSON sidecar); refusing to overwrite it (use --force, or choose another output path)",
                ),
            ));
        }
    }
    Ok(())
}

fn check_len(path: &Path, what: &str, len: usize, w: u32, h: u32) -> Result<()> {
    if len != w as usize * h as usize {
        return Err(Error::invalid(
            format!("{}: {what}", path.display()),
            len,
            format!("has {len} pixels, the image is {w}x{h}"),
        ));
    }
    Ok(())
}

/// Write a float32 EXR with RGB and whichever layers `layers` holds.
pub(crate) fn write_exr_layers(path: &Path, layers: &ExrLayers) -> Result<()> {
    let (w, h) = (layers.rgb.width, layers.rgb.height);
    let mut planes: Vec<(&'static str, Vec<f32>)> = Vec::new();
    let mut push3 = |names: &'static [&'static str], img: &Image, what: &str| -> Result<()> {
        check_len(path, what, img.data.len(), w, h)?;
        if (img.width, img.height) != (w, h) {
            return Err(Error::invalid(format!("{}: {what}", path.display()), format!("{}x{}", img.width, img.height), format!("must match the {w}x{h} image")));
        }
        for (c, name) in names.iter().enumerate() {
            planes.push((name, img.data.iter().map(|p| p[c]).collect()));
        }
        Ok(())
    };
    push3(&["R", "G", "B"], &layers.rgb, "rgb")?;
    if let Some(p) = &layers.position {
        push3(Layer::Position.channel_names(), p, "position")?;
    }
    if let Some(n) = &layers.normal {
        push3(Layer::Normal.channel_names(), n, "normal")?;
    }
    if let Some(v) = &layers.variance {
        push3(Layer::Variance.channel_names(), v, "variance")?;
    }
    if let Some(d) = &layers.depth {
        planes.push(("Z", d.clone()));
    }
    write_exr_planes(path, w, h, planes)
}

/// Write a float32 EXR (ZIP, lossless) with the named channels, atomically.
pub fn write_exr_channels(path: &Path, width: u32, height: u32, channels: &[(&str, &[f32])]) -> Result<()> {
    check_planes(path, width, height, channels.iter().map(|(n, d)| (*n, d.len())))?;
    write_exr_planes(path, width, height, channels.iter().map(|(n, d)| (*n, d.to_vec())).collect())
}

/// An EXR needs at least one pixel, and every channel `width x height` values.
fn check_planes<'a>(path: &Path, width: u32, height: u32, lens: impl Iterator<Item = (&'a str, usize)>) -> Result<()> {
    let n = width as usize * height as usize;
    if n == 0 {
        return Err(Error::invalid(format!("{}: image size", path.display()), format!("{width}x{height}"), "an EXR needs at least one pixel"));
    }
    for (name, len) in lens {
        if len != n {
            return Err(Error::invalid(format!("{}: channel {name}", path.display()), len, format!("need {n} values")));
        }
    }
    Ok(())
}

/// [`write_exr_channels`] with the channels' values handed over (the header is built from them
/// as they are: no copy of an image's planes, 38 MB each at 3380 x 2800).
///
/// The `exr` crate makes the header (channels sorted by name, ZIP, 16 lines a block, increasing
/// line order, our `software` attribute) and frames the chunks; the blocks are packed and
/// deflated by [`exr_zip`] (a faster zlib level than the crate's, see there).
fn write_exr_planes(path: &Path, width: u32, height: u32, channels: Vec<(&str, Vec<f32>)>) -> Result<()> {
    use exr::block::chunk::{Chunk, CompressedBlock, CompressedScanLineBlock};
    use exr::block::writer::ChunksWriter;
    use exr::prelude as x;
    use exr::prelude::traits::WritableImage;
    check_planes(path, width, height, channels.iter().map(|(n, d)| (*n, d.len())))?;
    let mut list: Vec<x::AnyChannel<x::FlatSamples>> = Vec::new();
    for (name, data) in channels {
        list.push(x::AnyChannel::new(name, x::FlatSamples::F32(data)));
    }
    let attributes = x::LayerAttributes { software_name: x::Text::new_or_none(software_tag()), ..Default::default() };
    let layer = x::Layer::new(
        (width as usize, height as usize),
        attributes,
        x::Encoding::SMALL_LOSSLESS,
        x::AnyChannels::sort(x::SmallVec::from_vec(list)),
    );
    let image = x::Image::from_layer(layer);
    let headers = image.write().infer_meta_data();
    let encoding_failed = |e: exr::error::Error| Error::parse(path, format!("EXR encoding failed: {e}"));
    // The planes in the header's channel order (the sorted order above).
    let planes: Vec<&[f32]> = image
        .layer_data
        .channel_data
        .list
        .iter()
        .map(|c| match &c.sample_data {
            x::FlatSamples::F32(v) => Ok(v.as_slice()),
            _ => Err(Error::parse(path, "EXR encoding failed: a channel is not float32")),
        })
        .collect::<Result<_>>()?;
    let header = &headers[0];
    if header.compression != x::Compression::ZIP16 || header.compression.scan_lines_per_block() != exr_zip::LINES_PER_BLOCK {
        return Err(Error::parse(path, format!("EXR encoding failed: the header's compression is {}, the writer packs ZIP blocks", header.compression)));
    }
    let y_origin = header.own_attributes.layer_position.y();
    let (w, h) = (width as usize, height as usize);
    write_atomic(path, move |out| {
        exr::block::writer::write_chunks_with(SeekWrap(out), headers, true, |_meta, chunks| {
            let mut compressor = exr_zip::BlockCompressor::new();
            for (index, y0) in (0..h).step_by(exr_zip::LINES_PER_BLOCK).enumerate() {
                let y1 = (y0 + exr_zip::LINES_PER_BLOCK).min(h);
                let compressed_pixels_le = compressor.block(&planes, w, y0, y1);
                // y0 < height <= i32::MAX / 2: write_chunks_with validated the data window first.
                let y_coordinate = y_origin + y0 as i32;
                let block = CompressedBlock::ScanLine(CompressedScanLineBlock { y_coordinate, compressed_pixels_le });
                chunks.write_chunk(index, Chunk { layer_index: 0, compressed_block: block })?;
            }
            Ok(())
        })
        .map_err(encoding_failed)
    })
}

/// The float channels of an EXR (first valid layer), converted to f32.
#[derive(Clone, Debug, PartialEq)]
pub struct ExrChannels {
    pub width: u32,
    pub height: u32,
    pub channels: Vec<(String, Vec<f32>)>,
}

impl ExrChannels {
    pub fn get(&self, name: &str) -> Option<&[f32]> {
        self.channels.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_slice())
    }
}

/// The size and channel names of an EXR from its header alone (no pixel is decoded): what a
/// resumed sweep needs to know whether a file that exists is one of its images. Complete files
/// are guaranteed by the atomic writes, so the header is enough.
pub(crate) fn read_exr_header(path: &Path) -> Result<(u32, u32, Vec<String>)> {
    let meta = exr::meta::MetaData::read_from_file(path, false).map_err(|e| Error::parse(path, format!("not a readable EXR: {e}")))?;
    let h = meta.headers.first().ok_or_else(|| Error::parse(path, "the EXR has no layer"))?;
    let names = h.channels.list.iter().map(|c| c.name.to_string()).collect();
    Ok((h.layer_size.0 as u32, h.layer_size.1 as u32, names))
}

/// Read every channel of an EXR.
pub fn read_exr_channels(path: &Path) -> Result<ExrChannels> {
    use exr::prelude::traits::*;
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .map_err(|e| match e {
            exr::error::Error::Io(io) => Error::io(path, io),
            other => Error::parse(path, format!("not a readable OpenEXR file: {other}")),
        })?;
    let layer = &image.layer_data;
    let channels = layer
        .channel_data
        .list
        .iter()
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect();
    Ok(ExrChannels { width: layer.size.width() as u32, height: layer.size.height() as u32, channels })
}

/// `exr` needs `Write + Seek`; `&mut BufWriter<File>` is both, this only forwards.
struct SeekWrap<'a>(&'a mut BufWriter<File>);
impl Write for SeekWrap<'_> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush()
    }
}
impl Seek for SeekWrap<'_> {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        self.0.seek(pos)
    }
}

/// Write the film's mean image plus the requested layers as a float32 EXR.
pub fn write_exr(path: &Path, film: &Film, layers: &[Layer]) -> Result<()> {
    write_exr_layers(path, &ExrLayers::from_film(film, layers))
}

/// Write a plain RGB image as a float32 EXR.
pub fn write_exr_image(path: &Path, image: &Image) -> Result<()> {
    write_exr_layers(path, &ExrLayers { rgb: image.clone(), ..Default::default() })
}

/// Read every channel tiltlens knows from an EXR (first valid layer). `R`, `G`, `B` are required;
/// a layer is returned when all its channels are present. Any sample type is converted to f32.
pub fn read_exr_layers(path: &Path) -> Result<ExrLayers> {
    let c = read_exr_channels(path)?;
    let (w, h) = (c.width, c.height);
    let three = |names: &[&str]| -> Option<Image> {
        let cs: Vec<&[f32]> = names.iter().map(|n| c.get(n)).collect::<Option<_>>()?;
        let data = (0..w as usize * h as usize).map(|i| [cs[0][i], cs[1][i], cs[2][i]]).collect();
        Some(Image { width: w, height: h, data })
    };
    let rgb = three(&["R", "G", "B"]).ok_or_else(|| Error::parse(path, "the EXR has no R, G, B channels"))?;
    Ok(ExrLayers {
        rgb,
        depth: c.get("Z").map(<[f32]>::to_vec),
        position: three(Layer::Position.channel_names()),
        normal: three(Layer::Normal.channel_names()),
        variance: three(Layer::Variance.channel_names()),
    })
}

/// Read the RGB channels of an EXR as a linear image.
pub fn read_exr_rgb(path: &Path) -> Result<Image> {
    Ok(read_exr_layers(path)?.rgb)
}

/// The sRGB 8-bit encoding PNGs are written with (its home is [`crate::color`]).
pub use crate::color::srgb_encode_u8;

/// Write an 8-bit sRGB PNG of a linear image (clamped; see the module docs).
pub fn write_png_srgb(path: &Path, image: &Image) -> Result<()> {
    let (w, h) = (image.width, image.height);
    if w == 0 || h == 0 {
        return Err(Error::invalid(format!("{}: image size", path.display()), format!("{w}x{h}"), "a PNG needs at least one pixel"));
    }
    check_len(path, "rgb", image.data.len(), w, h)?;
    write_png_bytes(path, w, h, &srgb_bytes(image, 1.0))
}

/// The 8-bit sRGB codes of `image` times `scale` (f32 products, as [`crate::scene::photometry::scaled_image`]
/// forms them; a scale of 1 leaves every value as it is), row-major RGB. Rows in parallel: the
/// encoding is a `powf` per channel, 28 M of them at 3380 x 2800.
fn srgb_bytes(image: &Image, scale: f32) -> Vec<u8> {
    use rayon::prelude::*;
    let w = (image.width as usize).max(1);
    let mut bytes = vec![0u8; image.data.len() * 3];
    bytes.par_chunks_mut(3 * w).zip(image.data.par_chunks(w)).for_each(|(out, row)| {
        for (o, p) in out.chunks_exact_mut(3).zip(row) {
            for c in 0..3 {
                o[c] = srgb_encode_u8(p[c] * scale);
            }
        }
    });
    bytes
}

/// Encode `w x h` RGB8 bytes as a PNG, written atomically.
fn write_png_bytes(path: &Path, w: u32, h: u32, bytes: &[u8]) -> Result<()> {
    use image::ImageEncoder;
    write_atomic(path, |out| {
        image::codecs::png::PngEncoder::new(out)
            .write_image(bytes, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| Error::parse(path, format!("PNG encoding failed: {e}")))
    })
}

/// Write an exposed PNG preview: the linear image times `exposure_scale` (the factor from
/// scene::photometry — manual `[camera.exposure]` or automatic), then [`write_png_srgb`]. The
/// image itself (what goes into the EXR) is not changed.
pub(crate) fn write_png_preview(path: &Path, image: &Image, exposure_scale: f64) -> Result<()> {
    if !(exposure_scale.is_finite() && exposure_scale > 0.0) {
        return Err(Error::invalid(format!("{}: exposure scale", path.display()), exposure_scale, "must be finite and > 0"));
    }
    let (w, h) = (image.width, image.height);
    if w == 0 || h == 0 {
        return Err(Error::invalid(format!("{}: image size", path.display()), format!("{w}x{h}"), "a PNG needs at least one pixel"));
    }
    check_len(path, "rgb", image.data.len(), w, h)?;
    // The scale folded into the encoding: the same f32 product as the scaled image, without it.
    write_png_bytes(path, w, h, &srgb_bytes(image, exposure_scale as f32))
}

/// Write pretty-printed JSON (with a trailing newline).
pub fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    write_atomic(path, |out| {
        serde_json::to_writer_pretty(&mut *out, value).map_err(|e| Error::parse(path, format!("JSON serialisation failed: {e}")))?;
        out.write_all(b"\n").map_err(|e| Error::io(path, e))
    })
}
