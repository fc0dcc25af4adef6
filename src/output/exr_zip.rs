//! Our own ZIP block compression for the float32 scan-line EXRs tiltlens writes (issue 13).
//!
//! The `exr` crate deflates each block with `miniz_oxide` at level 4, which was most of a
//! write's CPU (2.8 CPU-s for a 3380 x 2800 frame of 7 channels). The file stays standard
//! OpenEXR — the crate writes the header, the offset table and the chunk framing
//! (`exr::block::write_chunks_with`); only the block payloads are ours:
//!
//! 1. a block is 16 scan lines (ZIP, compression 3), the last one shorter; each line holds, in
//!    the header's channel order, `width` little-endian f32 samples per channel;
//! 2. the OpenEXR ZIP predictor (ImfZip.cpp, `exr::compression::optimize_bytes`): the even
//!    bytes, then the odd bytes, and every byte after the first replaced by
//!    `byte - previous byte + 128` (mod 256) over that whole split buffer;
//! 3. zlib at miniz_oxide level 1 (its greedy single-probe path). Measured on a 64-spp
//!    full-resolution frame and its ground truth (README "Speed", "Session 8, the EXR writer"):
//!    the whole write takes 3.2x (frame) / 2.7x (ground truth) less CPU than the crate's, for
//!    4 % / 25 % larger files. fdeflate (the PNG encoder) has a fixed Huffman table for PNG's
//!    residuals around 0, while this predictor's sit around 128: it expanded every block of a
//!    frame (all stored raw: 3.7x the level-4 file).
//!
//! A block whose deflated bytes are not smaller than its raw bytes is stored raw (plain
//! little-endian samples, no predictor), as OpenEXR requires: readers tell the two apart by the
//! payload's size. Blocks are compressed one after another on the calling thread: a sweep's
//! writer runs beside the next frame's render, so CPU-s count, not the write's wall.

use miniz_oxide::deflate::core::{compress, create_comp_flags_from_zip_params, CompressorOxide, TDEFLFlush, TDEFLStatus};

/// Scan lines per block of ZIP (compression 3) in OpenEXR.
pub(super) const LINES_PER_BLOCK: usize = 16;

/// The miniz_oxide level (see the module docs for the figures behind it).
const ZLIB_LEVEL: i32 = 1;

/// Reusable state for compressing the blocks of one image: the deflater and two block-sized
/// buffers (the byte-split samples, then their differences; the deflated bytes), allocated once
/// per file.
pub(super) struct BlockCompressor {
    deflater: Box<CompressorOxide>,
    split: Vec<u8>,
    predicted: Vec<u8>,
    deflated: Vec<u8>,
}

impl BlockCompressor {
    pub(super) fn new() -> Self {
        // window_bits > 0: a zlib stream (header + Adler-32), which OpenEXR's ZIP expects.
        let flags = create_comp_flags_from_zip_params(ZLIB_LEVEL, 1, 0);
        BlockCompressor { deflater: Box::new(CompressorOxide::new(flags)), split: Vec::new(), predicted: Vec::new(), deflated: Vec::new() }
    }

    /// The payload of the block of lines `y0..y1` of `width`-wide `planes` (header order):
    /// deflated when that is smaller, else the raw little-endian samples.
    pub(super) fn block(&mut self, planes: &[&[f32]], width: usize, y0: usize, y1: usize) -> Vec<u8> {
        split_lines(planes, width, y0, y1, &mut self.split);
        differences(&self.split, &mut self.predicted);
        let n = self.split.len();
        // An output buffer of the raw size: a stream that does not fit is not worth keeping.
        self.deflated.resize(n, 0);
        self.deflater.reset();
        let (status, bytes_in, bytes_out) = compress(&mut self.deflater, &self.predicted, &mut self.deflated[..n], TDEFLFlush::Finish);
        if status == TDEFLStatus::Done && bytes_in == n && bytes_out < n {
            self.deflated[..bytes_out].to_vec()
        } else {
            let mut raw = Vec::new();
            pack_lines(planes, width, y0, y1, &mut raw);
            raw
        }
    }
}

/// Lines `y0..y1` as OpenEXR lays out a scan-line block: per line, per channel, the samples as
/// little-endian bytes.
fn pack_lines(planes: &[&[f32]], width: usize, y0: usize, y1: usize, raw: &mut Vec<u8>) {
    raw.clear();
    raw.reserve((y1 - y0) * width * 4 * planes.len());
    for y in y0..y1 {
        for plane in planes {
            for v in &plane[y * width..(y + 1) * width] {
                raw.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
}

/// [`pack_lines`] then the predictor's split in one pass: the packed bytes at even positions,
/// then those at odd positions. A sample's little-endian bytes b0 b1 b2 b3 start at an even
/// position 4k, so b0, b2 land at 2k, 2k + 1 of the first half and b1, b3 at 2k, 2k + 1 of the
/// second (the packed length, a multiple of 4, splits evenly).
fn split_lines(planes: &[&[f32]], width: usize, y0: usize, y1: usize, out: &mut Vec<u8>) {
    let n = (y1 - y0) * width * 4 * planes.len();
    out.resize(n, 0);
    let (evens, odds) = out.split_at_mut(n / 2);
    let rows = (y0..y1).flat_map(|y| planes.iter().map(move |p| &p[y * width..(y + 1) * width]));
    for ((row, e), o) in rows.zip(evens.chunks_exact_mut(2 * width)).zip(odds.chunks_exact_mut(2 * width)) {
        for ((v, e), o) in row.iter().zip(e.chunks_exact_mut(2)).zip(o.chunks_exact_mut(2)) {
            let b = v.to_le_bytes();
            e.copy_from_slice(&[b[0], b[2]]);
            o.copy_from_slice(&[b[1], b[3]]);
        }
    }
}

/// The predictor's second step: the first byte as it is, every later one as the difference to
/// its predecessor plus 128, wrapping (from a separate source, so the loop vectorises).
fn differences(split: &[u8], out: &mut Vec<u8>) {
    out.resize(split.len(), 0);
    let Some(&first) = split.first() else { return };
    out[0] = first;
    for ((d, &b), &a) in out[1..].iter_mut().zip(&split[1..]).zip(split) {
        *d = b.wrapping_sub(a).wrapping_add(128);
    }
}

/// The whole ZIP predictor on packed bytes of any length (the reference the fused
/// [`split_lines`] + [`differences`] is tested against): the even-indexed bytes then the
/// odd-indexed ones (the first half the longer when the length is odd), then the differences.
#[cfg(test)]
fn predict(raw: &[u8], out: &mut Vec<u8>) {
    let mut split = vec![0; raw.len()];
    let (evens, odds) = split.split_at_mut(raw.len().div_ceil(2));
    for (e, &b) in evens.iter_mut().zip(raw.iter().step_by(2)) {
        *e = b;
    }
    for (o, &b) in odds.iter_mut().zip(raw.iter().skip(1).step_by(2)) {
        *o = b;
    }
    differences(&split, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inverse of `predict`, written from the OpenEXR description (ImfZip.cpp's
    /// `uncompress`): running sum minus 128, then the two halves interleaved again.
    fn unpredict(predicted: &[u8]) -> Vec<u8> {
        let mut t = predicted.to_vec();
        for i in 1..t.len() {
            t[i] = t[i - 1].wrapping_add(t[i]).wrapping_sub(128);
        }
        let half = t.len().div_ceil(2);
        (0..t.len()).map(|i| if i % 2 == 0 { t[i / 2] } else { t[half + i / 2] }).collect()
    }

    #[test]
    fn predictor_inverts_for_odd_and_even_lengths() {
        for n in [0usize, 1, 2, 3, 16, 17, 255] {
            let raw: Vec<u8> = (0..n).map(|i| (i * 37 % 251) as u8).collect();
            let mut p = Vec::new();
            predict(&raw, &mut p);
            assert_eq!(unpredict(&p), raw, "length {n}");
        }
    }

    #[test]
    fn predictor_splits_then_differences() {
        let mut p = Vec::new();
        predict(&[10, 200, 12, 201, 15], &mut p);
        // Split: [10, 12, 15, 200, 201]; differences + 128 after the first byte (200 - 15 + 128 = 313 = 57 mod 256).
        assert_eq!(p, vec![10, 130, 131, 57, 129]);
    }

    #[test]
    fn fused_split_matches_pack_then_predict() {
        let planes: Vec<Vec<f32>> = (0..3).map(|c| (0..5 * 7).map(|i| (i as f32 + 0.1) * (c as f32 - 1.3) * 1e3).collect()).collect();
        let refs: Vec<&[f32]> = planes.iter().map(Vec::as_slice).collect();
        for (y0, y1) in [(0, 7), (2, 3), (6, 7)] {
            let (mut raw, mut want, mut split, mut got) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
            pack_lines(&refs, 5, y0, y1, &mut raw);
            predict(&raw, &mut want);
            split_lines(&refs, 5, y0, y1, &mut split);
            differences(&split, &mut got);
            assert_eq!(got, want, "lines {y0}..{y1}");
        }
    }

    #[test]
    fn incompressible_block_is_stored_raw() {
        // Bits from a 64-bit LCG: deflate cannot shrink them.
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let plane: Vec<f32> = (0..64 * 16)
            .map(|_| {
                s = s.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
                f32::from_bits((s >> 32) as u32)
            })
            .collect();
        let payload = BlockCompressor::new().block(&[&plane], 64, 0, 16);
        let raw: Vec<u8> = plane.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(payload, raw);
    }
}
