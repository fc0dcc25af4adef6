//! Texture decoding (PNG/JPEG via the `image` crate) and lookup.
//!
//! Colour textures (glTF `baseColorTexture`/`emissiveTexture`, OBJ `map_Kd`/`map_Ke`, scene-file
//! quad textures) are sRGB-encoded; they are decoded to linear Rec.709 on load with the exact
//! sRGB electro-optical transfer function of IEC 61966-2-1 (linear segment below 0.04045, power
//! 2.4 above), so lookups and filtering happen in linear light. Alpha is dropped (surfaces are
//! opaque).
//!
//! Lookup follows the glTF conventions: texture coordinate (0, 0) is the top-left corner of the
//! image (v = 0 is the top row), texel (i, j) covers [i, i+1]/w × [j, j+1]/h, so its centre is at
//! ((i + ½)/w, (j + ½)/h). Wrap modes act on integer texel indices (as OpenGL/glTF define them):
//! repeat, mirrored repeat and clamp-to-edge. Filters: nearest (the texel containing the point)
//! or bilinear between the four nearest texel centres.

use super::{Filter, Texture, Wrap};
use crate::error::{Error, Result};
use glam::Vec2;
use std::path::Path;

/// How the stored values are encoded (also the `[[quad]] texture_color_space` key, as
/// `"srgb"` / `"linear"`: OpticStudio's Image Simulation takes a bitmap's 8-bit codes as linear
/// intensities, README "Our stack beside the paper's Zemax stack").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorSpace {
    /// sRGB-encoded colour (decoded to linear on load). The glTF rule for colour textures.
    #[default]
    Srgb,
    /// Values used as stored (data textures).
    Linear,
}

/// Sampler state and encoding for a texture being loaded.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TextureOptions {
    pub color_space: ColorSpace,
    pub wrap_s: Wrap,
    pub wrap_t: Wrap,
    pub filter: Filter,
}

/// The sRGB decoding colour textures are loaded with (its home is [`crate::color`]).
pub use crate::color::srgb_decode as srgb_to_linear;

/// Whether a JPEG stream is complete: walk its marker segments (ITU-T T.81 §B.1) from SOI to
/// EOI, skipping entropy-coded data after each SOS (where 0xFF is followed by 0x00 or a restart
/// marker). Decoders fill a truncated scan with grey and report success; a missing EOI is how
/// truncation shows. Walking segments (not searching bytes) keeps an EXIF thumbnail's own EOI
/// from counting.
pub(crate) fn jpeg_is_complete(b: &[u8]) -> bool {
    if b.len() < 4 || b[0] != 0xFF || b[1] != 0xD8 {
        return false;
    }
    let mut i = 2;
    loop {
        if i >= b.len() || b[i] != 0xFF {
            return false;
        }
        while i < b.len() && b[i] == 0xFF {
            i += 1; // fill bytes
        }
        let Some(&m) = b.get(i) else { return false };
        i += 1;
        match m {
            0xD9 => return true,
            0xD0..=0xD7 | 0x01 => continue,
            _ => {
                let Some(len) = b.get(i..i + 2).map(|l| u16::from_be_bytes([l[0], l[1]]) as usize) else { return false };
                if len < 2 {
                    return false;
                }
                i += len;
                if i > b.len() {
                    return false;
                }
                if m == 0xDA {
                    loop {
                        if i + 1 >= b.len() {
                            return false;
                        }
                        if b[i] == 0xFF && b[i + 1] != 0x00 && !(0xD0..=0xD7).contains(&b[i + 1]) {
                            break;
                        }
                        i += 1;
                    }
                }
            }
        }
    }
}

/// Whether a PNG stream is complete: its chunks (PNG §5.3: length, type, data, CRC) walk from
/// the signature to an `IEND` chunk without running past the end.
pub(crate) fn png_is_complete(b: &[u8]) -> bool {
    const SIG: &[u8] = b"\x89PNG\r\n\x1a\n";
    if !b.starts_with(SIG) {
        return false;
    }
    let mut i = SIG.len();
    while let Some(h) = b.get(i..i + 8) {
        let len = u32::from_be_bytes([h[0], h[1], h[2], h[3]]) as usize;
        if &h[4..8] == b"IEND" {
            return true;
        }
        i = match i.checked_add(12).and_then(|x| x.checked_add(len)) {
            Some(n) if n <= b.len() => n,
            _ => return false,
        };
    }
    false
}

/// Decode an encoded image (PNG or JPEG bytes). `source` names where the bytes came from
/// (a file, or "image 3 of scene.glb") for error messages. Before decoding: the stream must be
/// complete (no truncated file decoded as partly grey) and the size in its header must fit the
/// memory limit ([`crate::limits::check_texture`]).
pub fn decode_texture(bytes: &[u8], name: &str, source: &Path, opts: TextureOptions) -> Result<Texture> {
    use image::ImageFormat;
    let format = image::guess_format(bytes).map_err(|e| Error::parse(source, format!("cannot decode texture `{name}`: {e}")))?;
    let complete = match format {
        ImageFormat::Png => png_is_complete(bytes),
        ImageFormat::Jpeg => jpeg_is_complete(bytes),
        other => return Err(Error::unsupported(source, format!("texture `{name}` is {other:?}; only PNG and JPEG textures are supported"))),
    };
    if !complete {
        return Err(Error::parse(source, format!("texture `{name}`: the {format:?} data is truncated or malformed (no end marker)")));
    }
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    let (w, h) = reader().into_dimensions().map_err(|e| Error::parse(source, format!("cannot decode texture `{name}`: {e}")))?;
    crate::limits::check_texture(&format!("texture `{name}` in {}", source.display()), w, h)?;
    let img = reader().decode().map_err(|e| Error::parse(source, format!("cannot decode texture `{name}`: {e}")))?;
    let (width, height) = (img.width(), img.height());
    if width == 0 || height == 0 {
        return Err(Error::parse(source, format!("texture `{name}` has no texels ({width}x{height})")));
    }
    let eight_bit = matches!(img.color().bytes_per_pixel() / img.color().channel_count(), 1);
    let texels: Vec<[f32; 3]> = if eight_bit {
        // 8-bit images: every code through a 256-entry table (a float image and a round trip
        // back to the code cost ≈ 60 instructions per channel, a third of the card scene's
        // load: callgrind, README "Speed").
        let lut = eight_bit_table(opts.color_space);
        img.to_rgb8().pixels().map(|p| [lut[p.0[0] as usize], lut[p.0[1] as usize], lut[p.0[2] as usize]]).collect()
    } else {
        let srgb = opts.color_space == ColorSpace::Srgb;
        img.to_rgb32f()
            .pixels()
            .map(|p| p.0.map(|c| if srgb { srgb_to_linear(c.clamp(0.0, 1.0)) } else { c }))
            .collect()
    };
    Ok(Texture { name: name.to_string(), width, height, texels, wrap_s: opts.wrap_s, wrap_t: opts.wrap_t, filter: opts.filter })
}

/// The linear value of each 8-bit code k: the EOTF of k/255 for an sRGB-encoded texture, else the
/// image crate's float conversion of the code (what `to_rgb32f` gives).
fn eight_bit_table(color_space: ColorSpace) -> [f32; 256] {
    let codes = image::RgbImage::from_fn(256, 1, |k, _| image::Rgb([k as u8; 3]));
    let as_float = image::DynamicImage::ImageRgb8(codes).to_rgb32f();
    let mut lut = [0.0f32; 256];
    for (k, p) in as_float.pixels().enumerate() {
        lut[k] = match color_space {
            ColorSpace::Srgb => srgb_to_linear(k as f32 / 255.0),
            ColorSpace::Linear => p.0[0],
        };
    }
    lut
}

/// The alpha channel of an encoded image as a linear texture with texels [a, a, a] (glTF
/// base-colour alpha is linear), or `None` when the image has no alpha channel.
pub(crate) fn decode_alpha_texture(bytes: &[u8], name: &str, source: &Path, opts: TextureOptions) -> Result<Option<Texture>> {
    let img = image::load_from_memory(bytes)
        .map_err(|e| Error::parse(source, format!("cannot decode texture `{name}`: {e}")))?;
    if !img.color().has_alpha() {
        return Ok(None);
    }
    let (width, height) = (img.width(), img.height());
    let texels = img.to_rgba32f().pixels().map(|p| [p.0[3]; 3]).collect();
    Ok(Some(Texture { name: format!("{name} (alpha)"), width, height, texels, wrap_s: opts.wrap_s, wrap_t: opts.wrap_t, filter: opts.filter }))
}

/// Read and decode a texture file. `referenced_by` says who wants it (e.g.
/// "material `Wood` in cards/king.gltf") so that a missing file can be traced to its reference.
pub(crate) fn load_texture_file(path: &Path, referenced_by: &str, opts: TextureOptions) -> Result<Texture> {
    let bytes = crate::limits::read_file_bounded(path, crate::limits::MAX_ENCODED_IMAGE_BYTES, &format!("texture referenced by {referenced_by}"))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    decode_texture(&bytes, &name, path, opts)
}

/// Apply a wrap mode to an integer texel index for a size of `n` texels.
#[inline]
pub fn wrap_index(i: i64, n: u32, wrap: Wrap) -> u32 {
    let n = n.max(1) as i64;
    // Indices inside the texture are their own image under every wrap mode; the test spares
    // the lookups the 64-bit divisions of `rem_euclid`.
    if (0..n).contains(&i) {
        return i as u32;
    }
    let j = match wrap {
        Wrap::Repeat => i.rem_euclid(n),
        Wrap::ClampToEdge => i.clamp(0, n - 1),
        Wrap::MirroredRepeat => {
            // Period 2n: 0..n-1 forwards, then n-1..0 backwards.
            let k = i.rem_euclid(2 * n);
            if k < n {
                k
            } else {
                2 * n - 1 - k
            }
        }
    };
    j as u32
}

/// `(x.floor(), x.floor() as i64)` for finite `x`, without the libm call that `f64::floor`
/// compiles to on the x86-64 baseline (no SSE4.1 `roundsd`): truncate, and step down where
/// truncation rounded up (negative non-integers). Below 2^52 in magnitude the truncated integer
/// is exact in f64, so both results equal the `floor` ones bit for bit (except the sign of a
/// zero: −0.0 gives +0.0, which cannot arise here, as `x − 0.5` is never −0.0 and the nearest
/// filter uses only the integer); beyond, `floor` itself.
#[inline(always)]
fn floor_split(x: f64) -> (f64, i64) {
    if x.abs() < 4_503_599_627_370_496.0 {
        let t = x as i64;
        let i = if (t as f64) > x { t - 1 } else { t };
        (i as f64, i)
    } else {
        let f = x.floor();
        (f, f as i64)
    }
}

#[inline(always)]
fn texel_at(tex: &Texture, x: u32, y: u32) -> [f32; 3] {
    tex.texels.get(y as usize * tex.width as usize + x as usize).copied().unwrap_or([0.0; 3])
}

/// Look a texture up at `uv` (linear RGB), honouring its wrap modes and filter.
/// Non-finite coordinates are treated as 0 (no panic on bad data).
pub fn sample(tex: &Texture, uv: Vec2) -> [f32; 3] {
    if tex.width == 0 || tex.height == 0 || tex.texels.is_empty() {
        return [0.0; 3];
    }
    let u = if uv.x.is_finite() { uv.x as f64 } else { 0.0 };
    let v = if uv.y.is_finite() { uv.y as f64 } else { 0.0 };
    let x = u * tex.width as f64;
    let y = v * tex.height as f64;
    match tex.filter {
        Filter::Nearest => {
            let (_, i) = floor_split(x);
            let (_, j) = floor_split(y);
            texel_at(tex, wrap_index(i, tex.width, tex.wrap_s), wrap_index(j, tex.height, tex.wrap_t))
        }
        Filter::Bilinear => {
            // Texel centres sit at half-integers.
            let (xs, ys) = (x - 0.5, y - 0.5);
            let ((x0, i), (y0, j)) = (floor_split(xs), floor_split(ys));
            let (fx, fy) = ((xs - x0) as f32, (ys - y0) as f32);
            // Each axis wrapped once for both neighbours (the two rows share the columns).
            let (c0, c1) = (wrap_index(i, tex.width, tex.wrap_s), wrap_index(i.saturating_add(1), tex.width, tex.wrap_s));
            let (r0, r1) = (wrap_index(j, tex.height, tex.wrap_t), wrap_index(j.saturating_add(1), tex.height, tex.wrap_t));
            let a = texel_at(tex, c0, r0);
            let b = texel_at(tex, c1, r0);
            let c = texel_at(tex, c0, r1);
            let d = texel_at(tex, c1, r1);
            let mut out = [0.0f32; 3];
            for k in 0..3 {
                let top = a[k] + (b[k] - a[k]) * fx;
                let bottom = c[k] + (d[k] - c[k]) * fx;
                out[k] = top + (bottom - top) * fy;
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{decode_texture, floor_split, srgb_to_linear, ColorSpace, TextureOptions};

    /// An 8-bit PNG holding every code in every channel decodes through the table to what the
    /// float path gives (the image crate's `to_rgb32f`, then for sRGB the EOTF of the code / 255),
    /// in both colour spaces.
    #[test]
    fn eight_bit_table_gives_the_float_path_values() {
        let img = image::RgbImage::from_fn(256, 3, |x, y| image::Rgb([x as u8, (x as u8).wrapping_add(85 * y as u8), 255 - x as u8]));
        let mut png = Vec::new();
        image::DynamicImage::ImageRgb8(img.clone())
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .unwrap();
        let float = image::DynamicImage::ImageRgb8(img.clone()).to_rgb32f();
        for cs in [ColorSpace::Srgb, ColorSpace::Linear] {
            let t = decode_texture(&png, "codes", std::path::Path::new("codes.png"), TextureOptions { color_space: cs, ..Default::default() }).unwrap();
            assert_eq!(t.texels.len(), 256 * 3);
            for ((texel, code), f) in t.texels.iter().zip(img.pixels()).zip(float.pixels()) {
                for (c, got) in texel.iter().enumerate() {
                    let want = match cs {
                        ColorSpace::Srgb => srgb_to_linear(code.0[c] as f32 / 255.0),
                        ColorSpace::Linear => f.0[c],
                    };
                    assert_eq!(got.to_bits(), want.to_bits(), "{cs:?} code {}", code.0[c]);
                }
            }
        }
    }

    /// The truncation floor equals `f64::floor` (value bits and integer) across signs, integers,
    /// half-integers, neighbours of integers and the 2^52 switch-over.
    #[test]
    fn floor_split_matches_floor() {
        let mut xs = vec![0.0, 0.5, -0.5, 1.0, -1.0, 2.5, -2.5, 1e-300, -1e-300, 3.9e15, -3.9e15, 1e300, -1e300];
        for k in [-5i64, -1, 0, 1, 7, 1 << 20, (1 << 52) - 1, 1 << 52, 1 << 53] {
            let f = k as f64;
            xs.extend([f, f.next_up(), f.next_down(), -f, (-f).next_up(), (-f).next_down()]);
        }
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for _ in 0..10_000 {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            xs.push(((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 8192.0);
        }
        for x in xs {
            if x == 0.0 && x.is_sign_negative() {
                continue; // −0.0: documented exception (cannot reach the lookups)
            }
            let (f, i) = floor_split(x);
            assert_eq!(f.to_bits(), x.floor().to_bits(), "x = {x:e}");
            assert_eq!(i, x.floor() as i64, "x = {x:e}");
        }
    }
}
