//! OBJ text as lines, read in bounded chunks.
//!
//! Why: the loader used to read the whole file into memory first, 82 bytes per triangle of a
//! 1e7-triangle OBJ with normals (more than the whole scene it becomes, README "Speed", memory
//! per triangle). Reading [`CHUNK_BYTES`] at a time bounds that to the chunk plus the longest
//! line. A line that straddles a chunk end is carried: its start moves to the front of the
//! buffer and the next read appends to it (the buffer grows only for a line longer than it).
//!
//! Lines are what the fast parser always split the text into: the bytes between `\n`s, without
//! the `\n`; after the last `\n` a final line without one when anything follows it.

use std::io::{self, Read};
use std::ops::ControlFlow;

/// The loader's read size: large enough that reads cost nothing next to parsing, small next to
/// the scene (1 MiB is 0.1 byte per triangle at 1e7 triangles).
pub(crate) const CHUNK_BYTES: usize = 1 << 20;

/// Call `f(line, terminated)` for every line of `r` in order (`terminated`: a `\n` ended it),
/// reading at most `chunk` bytes (at least 1) at a time; stops at the first `Break`, which it
/// returns.
pub(crate) fn for_each_line<R: Read, B>(mut r: R, chunk: usize, mut f: impl FnMut(&[u8], bool) -> ControlFlow<B>) -> io::Result<ControlFlow<B>> {
    let chunk = chunk.max(1);
    let mut buf = vec![0u8; chunk];
    // buf[..len] holds the bytes read and not yet passed on: the start of an unfinished line.
    let mut len = 0;
    loop {
        if len == buf.len() {
            // The unfinished line fills the buffer: make room for one more chunk.
            buf.resize(len + chunk, 0);
        }
        let end = buf.len().min(len + chunk);
        let n = loop {
            match r.read(&mut buf[len..end]) {
                Ok(n) => break n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        };
        if n == 0 {
            // End of the input: what is left is a last line without `\n` (none when empty).
            if len > 0 {
                if let ControlFlow::Break(b) = f(&buf[..len], false) {
                    return Ok(ControlFlow::Break(b));
                }
            }
            return Ok(ControlFlow::Continue(()));
        }
        // Only the new bytes can hold a `\n`: the carried part has none.
        let (mut start, mut i) = (0, len);
        len += n;
        while let Some(k) = find_newline(&buf[i..len]) {
            if let ControlFlow::Break(b) = f(&buf[start..i + k], true) {
                return Ok(ControlFlow::Break(b));
            }
            start = i + k + 1;
            i = start;
        }
        buf.copy_within(start..len, 0);
        len -= start;
    }
}

/// The first `\n` in `s`, eight bytes at a time: a byte-wise search was a tenth of the parse of
/// the heavy scene's OBJ (two passes over 48 MB, callgrind). `x = w ^ 0x0a..0a` has a zero byte
/// where `w` has a `\n`; `(x - 0x01..01) & !x & 0x80..80` sets the high bit of the lowest zero
/// byte (bytes above it may be flagged falsely, never below), so its trailing zeros locate it.
#[inline]
fn find_newline(s: &[u8]) -> Option<usize> {
    const ONES: u64 = 0x0101_0101_0101_0101;
    let mut i = 0;
    while i + 8 <= s.len() {
        let w = u64::from_le_bytes(s[i..i + 8].try_into().unwrap_or([0; 8]));
        let x = w ^ (ONES * b'\n' as u64);
        let t = x.wrapping_sub(ONES) & !x & (ONES << 7);
        if t != 0 {
            return Some(i + (t.trailing_zeros() / 8) as usize);
        }
        i += 8;
    }
    s[i..].iter().position(|&c| c == b'\n').map(|k| i + k)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every line with its flag, read `chunk` bytes at a time.
    fn lines(text: &[u8], chunk: usize) -> Vec<(Vec<u8>, bool)> {
        let mut out = Vec::new();
        let r = for_each_line(text, chunk, |l, t| {
            out.push((l.to_vec(), t));
            ControlFlow::<()>::Continue(())
        });
        assert_eq!(r.unwrap(), ControlFlow::Continue(()));
        out
    }

    /// What `split` gives: the reference the chunked reader must match at every chunk size.
    fn reference(text: &[u8]) -> Vec<(Vec<u8>, bool)> {
        let mut v: Vec<(Vec<u8>, bool)> = text.split(|&c| c == b'\n').map(|l| (l.to_vec(), true)).collect();
        let last = v.pop().unwrap();
        if !last.0.is_empty() {
            v.push((last.0, false));
        }
        v
    }

    #[test]
    fn lines_are_the_same_at_every_chunk_size() {
        let texts: [&[u8]; 6] = [b"", b"\n", b"v 1 2 3\nf 1 2 3", b"v 1 2 3\r\n\r\nvn 0 0 1\r\n", b"a\n\nbb\n\n\nccc\nlong line here, longer than the chunks\n", b"no newline at all"];
        for text in texts {
            for chunk in [1, 2, 3, 4, 5, 7, 16, 1 << 20] {
                assert_eq!(lines(text, chunk), reference(text), "{:?} chunk {chunk}", String::from_utf8_lossy(text));
            }
        }
    }

    #[test]
    fn newline_search_finds_the_first() {
        // Every position in words and tails, with other bytes (including 0x0b, 0x8a, 0x09: one
        // bit away from `\n`) and a second `\n` after it.
        for len in 0..40 {
            for at in 0..=len {
                let mut s: Vec<u8> = (0..len).map(|k| [b'a', 0x0b, 0x8a, 0x09, 0x00, 0xff][k % 6]).collect();
                if at < len {
                    s[at] = b'\n';
                    if at + 3 < len {
                        s[at + 3] = b'\n';
                    }
                }
                assert_eq!(find_newline(&s), s.iter().position(|&c| c == b'\n'), "{s:?}");
            }
        }
    }

    #[test]
    fn break_stops_the_reading() {
        let mut seen = 0;
        let r = for_each_line(&b"a\nb\nc\n"[..], 1, |l, _| {
            seen += 1;
            if l == b"b" {
                ControlFlow::Break(7)
            } else {
                ControlFlow::Continue(())
            }
        });
        assert_eq!(r.unwrap(), ControlFlow::Break(7));
        assert_eq!(seen, 2);
    }
}
