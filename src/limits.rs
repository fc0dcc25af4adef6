//! Resource limits decided before the work starts (issue 9: hostile and broken inputs).
//!
//! Users render files they did not write. A request that would need more memory than the machine
//! has must be refused *before* anything is allocated — an allocation failure aborts the process
//! (it cannot be caught), after minutes of loading. So every large allocation a request implies
//! is estimated first from what the input *declares* (sensor size, sweep frame count, image
//! header dimensions, instances × triangles) and compared with one memory limit:
//!
//! 1. `--memory-limit-gb` (the CLI sets it with [`set_memory_limit_gb`]), else
//! 2. the environment variable `TILTLENS_MEMORY_LIMIT_GB`, else
//! 3. the machine's available memory (`MemAvailable` in `/proc/meminfo`), else 8 GiB.
//!
//! The estimates are the bytes per element of the data structures involved (named constants
//! below, each with its reasoning); README "Hostile inputs and limits" compares them with the
//! peak resident memory measured by `/usr/bin/time -v`.
//!
//! Reads are bounded too: only regular files are read (not `/dev/zero`, FIFOs, sockets or
//! directories), and each format has a size limit ([`read_file_bounded`]).

use crate::error::{Error, Result};
use std::io::Read;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// The environment variable that sets the memory limit (GB = 10⁹ bytes).
pub(crate) const MEMORY_LIMIT_ENV: &str = "TILTLENS_MEMORY_LIMIT_GB";

/// Limit set by the CLI flag (bytes; 0 = not set).
static LIMIT_OVERRIDE: AtomicU64 = AtomicU64::new(0);

/// Fallback when `/proc/meminfo` cannot be read (not Linux): a laptop-sized 8 GiB.
const FALLBACK_LIMIT_BYTES: u64 = 8 << 30;

/// Text inputs (scene TOML, JSON requests, lens files, MTL): real ones are kilobytes; 16 MiB
/// leaves three orders of magnitude and cannot exhaust memory.
pub const MAX_TEXT_BYTES: u64 = 16 << 20;
/// A `.gltf` JSON document (buffers live in separate files or data URIs, so it may be larger
/// than a scene file): 512 MiB.
pub(crate) const MAX_GLTF_JSON_BYTES: u64 = 512 << 20;
/// A GLB file: its header stores the total length in a u32 (glTF 2.0 §4.4.2), so 4 GiB.
pub(crate) const MAX_GLB_BYTES: u64 = u32::MAX as u64;
/// An encoded texture image (PNG/JPEG): 256 MiB (a 16k x 16k 8-bit RGB PNG is < 800 MiB raw and
/// compresses well; the decoded size is checked separately from the header).
pub(crate) const MAX_ENCODED_IMAGE_BYTES: u64 = 256 << 20;
/// An OBJ file: 4 GiB of text (~100 M triangles), further capped by the memory limit.
pub(crate) const MAX_OBJ_BYTES: u64 = 4 << 30;

/// Film memory per pixel during a render, bytes: the accumulator (`film::PixelAccum`, measured
/// with `size_of`) plus what the output stage holds at once: the mean image (12 B), the PNG
/// copy of it (12 B) and its 8-bit bytes (3 B), and for the EXR up to 13 float channels
/// (RGB, Z, P, N, variance) copied twice (planes, then the encoder's own copy): 2 × 13 × 4 B.
pub(crate) fn film_bytes_per_pixel() -> u64 {
    std::mem::size_of::<crate::film::PixelAccum>() as u64 + 12 + 12 + 3 + 2 * 13 * 4
}

/// Memory per decoded texel while decoding, bytes: the decoder's buffer (up to 8 B for 16-bit
/// RGBA), the f32 RGB conversion (12 B) and the stored linear texels (12 B).
pub(crate) const TEXTURE_BYTES_PER_TEXEL: u64 = 8 + 12 + 12;

/// Memory per triangle of a loaded scene and its BVH, bytes. Scene: the triangle (12 B; its
/// material is a run of `scene::Triangles`, 16 B with a per-triangle id before) and
/// up to three unshared vertices (position 12 + normal 12 + uv 8 = 32 B each, 96 B). BVH build
/// (obvhs): its triangle copy (36 B), PLOC build arrays and the wide BVH (measured peak: see
/// README, ~250 B/triangle), then the leaf triangles (36 B, `accel/leaf.rs`) and ids (4 B). 512 B covers the sum
/// with margin.
pub(crate) const BYTES_PER_TRIANGLE: u64 = 512;

/// Memory per vertex of a loaded scene: position 12 + normal 12 + uv 8 bytes, plus the loader's
/// temporary copy of the file's arrays (32 B).
pub(crate) const BYTES_PER_VERTEX: u64 = 64;

/// What a scene already holds (triangles, vertices, texels), by the estimates above.
pub(crate) fn scene_bytes(scene: &crate::scene::Scene) -> u64 {
    let texels: u64 = scene.textures.iter().map(|t| t.width as u64 * t.height as u64).sum();
    (scene.triangles.len() as u64)
        .saturating_mul(BYTES_PER_TRIANGLE)
        .saturating_add((scene.positions.len() as u64).saturating_mul(BYTES_PER_VERTEX))
        .saturating_add(texels.saturating_mul(12))
}

/// Memory one sweep frame's plan holds before rendering (its camera description, homography,
/// value and manifest entry: a few hundred bytes; 4 KiB is a conservative bound).
pub(crate) const BYTES_PER_SWEEP_FRAME: u64 = 4096;

const GB: f64 = 1e9;

/// Set the memory limit (GB = 10⁹ bytes) for this process; wins over the environment variable.
pub fn set_memory_limit_gb(gb: f64) -> Result<()> {
    if !(gb.is_finite() && gb > 0.0) {
        return Err(Error::invalid("--memory-limit-gb", gb, "must be a finite number of GB > 0"));
    }
    LIMIT_OVERRIDE.store(((gb * GB) as u64).max(1), Ordering::Relaxed);
    Ok(())
}

/// The memory limit in bytes and where it came from.
pub(crate) fn memory_limit() -> Result<(u64, &'static str)> {
    let o = LIMIT_OVERRIDE.load(Ordering::Relaxed);
    if o > 0 {
        return Ok((o, "--memory-limit-gb"));
    }
    if let Ok(v) = std::env::var(MEMORY_LIMIT_ENV) {
        let gb: f64 = v
            .trim()
            .parse()
            .map_err(|_| Error::invalid(MEMORY_LIMIT_ENV, &v, "must be a number of GB"))?;
        if !(gb.is_finite() && gb > 0.0) {
            return Err(Error::invalid(MEMORY_LIMIT_ENV, &v, "must be a finite number of GB > 0"));
        }
        return Ok((((gb * GB) as u64).max(1), MEMORY_LIMIT_ENV));
    }
    Ok(match available_memory_bytes() {
        Some(b) => (b, "available memory (/proc/meminfo MemAvailable)"),
        None => (FALLBACK_LIMIT_BYTES, "default 8 GiB (no /proc/meminfo)"),
    })
}

/// `MemAvailable` from `/proc/meminfo`, bytes.
fn available_memory_bytes() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb.saturating_mul(1024))
}

/// Refuse a request that needs `bytes` of memory when that exceeds the limit. `key` names the
/// input that asks for it, `value` what it asks for (e.g. "40000x40000 pixels").
pub(crate) fn check_memory(key: &str, value: impl std::fmt::Display, bytes: u64) -> Result<()> {
    let (limit, source) = memory_limit()?;
    if bytes > limit {
        return Err(Error::invalid(
            key,
            value,
            format!(
                "needs about {:.2} GB of memory, more than the limit of {:.2} GB ({source}); raise it with --memory-limit-gb or {MEMORY_LIMIT_ENV}",
                bytes as f64 / GB,
                limit as f64 / GB
            ),
        ));
    }
    Ok(())
}

/// Check that a film (and its output images) of `width` x `height` fits the memory limit.
pub(crate) fn check_film(key: &str, width: u32, height: u32) -> Result<()> {
    let px = width as u64 * height as u64;
    check_memory(key, format!("{width}x{height} pixels"), px.saturating_mul(film_bytes_per_pixel()))
}

/// Check a decoded texture size (from its header, before decoding).
pub(crate) fn check_texture(key: &str, width: u32, height: u32) -> Result<()> {
    let texels = width as u64 * height as u64;
    check_memory(key, format!("{width}x{height} texels"), texels.saturating_mul(TEXTURE_BYTES_PER_TEXEL))
}

/// Check a sweep frame count.
pub(crate) fn check_frames(key: &str, frames: u64) -> Result<()> {
    check_memory(key, format!("{frames} frames"), frames.saturating_mul(BYTES_PER_SWEEP_FRAME))
}

/// A regular file opened for reading with [`open_file_bounded`]'s checks: reading past its limit
/// fails (a file that grows while we read it), so a caller reading it in pieces is bounded as
/// [`read_file_bounded`] is.
pub(crate) struct BoundedFile {
    file: std::io::Take<std::fs::File>,
    max: u64,
    /// The size when opened (stat).
    size: u64,
    read: u64,
    path: std::path::PathBuf,
    what: String,
}

impl BoundedFile {
    /// The size the file had when opened (bytes; within the limit).
    pub(crate) fn size(&self) -> u64 {
        self.size
    }

    /// Whether more than the limit was read (the file grew after it was opened).
    pub(crate) fn grew(&self) -> bool {
        self.read > self.max
    }

    /// The error for an I/O failure `e` while reading this file: "grew past the limit" when the
    /// limit was crossed, else the read error, naming the file and what it is for.
    pub(crate) fn error(&self, e: std::io::Error) -> Error {
        let err = |kind: std::io::ErrorKind, msg: String| Error::io(&self.path, std::io::Error::new(kind, msg));
        if self.read > self.max {
            err(std::io::ErrorKind::InvalidData, format!("{} grew past the limit of {} bytes while being read", self.what, self.max))
        } else {
            err(e.kind(), format!("cannot read {}: {e}", self.what))
        }
    }
}

impl Read for BoundedFile {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.file.read(buf)?;
        self.read += n as u64;
        if self.read > self.max {
            return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, "file grew past its limit while being read"));
        }
        Ok(n)
    }
}

/// Open a file for reading, refusing anything but a regular file and anything over `max_bytes`
/// (also capped by the memory limit). `what` says what the file is for (error messages).
pub(crate) fn open_file_bounded(path: &Path, max_bytes: u64, what: &str) -> Result<BoundedFile> {
    let err = |kind: std::io::ErrorKind, msg: String| Error::io(path, std::io::Error::new(kind, msg));
    // stat first: opening a FIFO would block, /dev/zero never ends.
    let meta = std::fs::metadata(path).map_err(|e| err(e.kind(), format!("cannot read {what}: {e}")))?;
    if !meta.is_file() {
        return Err(err(std::io::ErrorKind::InvalidInput, format!("{what} is not a regular file (a directory, device, FIFO or socket cannot be read)")));
    }
    let (mem, _) = memory_limit()?;
    let max = max_bytes.min(mem);
    if meta.len() > max {
        return Err(err(std::io::ErrorKind::InvalidData, format!("{what} has {} bytes, more than the limit of {max} bytes for this kind of file", meta.len())));
    }
    let f = std::fs::File::open(path).map_err(|e| err(e.kind(), format!("cannot read {what}: {e}")))?;
    // `take(max + 1)`: one byte past the limit is enough to know that the file grew.
    Ok(BoundedFile { file: f.take(max + 1), max, size: meta.len(), read: 0, path: path.to_path_buf(), what: what.to_owned() })
}

/// Read a whole file, refusing anything but a regular file and anything over `max_bytes`
/// (also capped by the memory limit). `what` says what the file is for (error messages).
pub(crate) fn read_file_bounded(path: &Path, max_bytes: u64, what: &str) -> Result<Vec<u8>> {
    let mut f = open_file_bounded(path, max_bytes, what)?;
    let mut bytes = Vec::with_capacity(f.size() as usize);
    f.read_to_end(&mut bytes).map_err(|e| f.error(e))?;
    Ok(bytes)
}

/// [`read_file_bounded`] for UTF-8 text.
pub fn read_text_bounded(path: &Path, max_bytes: u64, what: &str) -> Result<String> {
    let bytes = read_file_bounded(path, max_bytes, what)?;
    String::from_utf8(bytes).map_err(|e| Error::parse(path, format!("{what} is not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to())))
}

/// Read at most `max_bytes` of UTF-8 text from a stream (stdin requests).
pub fn read_stream_bounded(mut r: impl Read, max_bytes: u64, source: &Path) -> Result<String> {
    let mut bytes = Vec::new();
    (&mut r).take(max_bytes + 1).read_to_end(&mut bytes).map_err(|e| Error::io(source, e))?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::parse(source, format!("input longer than the limit of {max_bytes} bytes")));
    }
    String::from_utf8(bytes).map_err(|e| Error::parse(source, format!("not UTF-8 text (invalid byte at offset {})", e.utf8_error().valid_up_to())))
}
