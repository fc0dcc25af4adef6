//! A fast OBJ parser for the common subset, producing exactly what `tobj` produces
//! (`LoadOptions { triangulate: true, single_index: true }`), or `None` for anything outside the
//! subset so that the caller re-parses the file with `tobj`.
//!
//! Why: `tobj` reads the file line by line into a fresh `String`, keeps every face as an enum
//! (polygons as their own `Vec`), and builds the single-index vertex numbering through a
//! `HashMap` of index triples; on the 1.31 M-triangle heavy scene its parse cost 5.19 G
//! instructions, more than the BVH build (README "Speed", memory and loading). This parser walks
//! the bytes once, resolves face corners as it reads them, and numbers vertices through a dense
//! per-position slot (a hash map only for a position used with several normal/uv indices).
//!
//! What it follows is `tobj` 4.0.5's behaviour, statement by statement (its source was read, not
//! copied): a model ends at `o`/`g` or at a `usemtl` that changes the material, when faces were
//! read since the last one, and once more at the end of the file (an empty model included);
//! vertices are numbered per model in order of first use by a face corner (position, uv, normal
//! indices together); polygons are fans (0, i, i + 1); a model's `normals`/`texcoords` hold an
//! entry only for corners that name one; `mtllib` loads through the caller's loader and
//! materials merge as `tobj` merges them; `usemtl` resolves against the materials loaded so far.
//! Numbers are parsed with the standard library's `f32` parser, as `tobj` does, so every value
//! has the same bits.
//!
//! Outside the subset (answered `None`, so `tobj` decides, including its errors): a line with a
//! non-ASCII byte; `v` with other than three numbers (homogeneous w, vertex colours), `vn` with
//! other than three, `vt` with other than two; `l` lines and faces of fewer than three corners;
//! relative (negative), zero, signed or out-of-range indices, or indices naming an element
//! defined later in the file; a corner with more than two slashes or no position index; a
//! `usemtl` without a name; any number `f32` cannot parse. `tests/obj_fast_path.rs` checks that
//! both parsers give the same meshes bit for bit on the bundled OBJ files and generated ones,
//! and that the fallback is taken where it must be.
//!
//! The parser is fed one line at a time ([`Parser::feed`], the loader reads the file in bounded
//! chunks) and hands each model's vertices and triangles to a [`Sink`] as it makes them: the
//! loader's sink writes them straight into the scene (no model is kept), the test hook's
//! ([`ModelSink`]) builds `tobj`'s models to compare them with `tobj`'s.

use std::collections::HashMap;
use std::path::Path;

/// What `tobj` calls "missing index" for uv and normal (and what a corner without one stores).
const MISSING: u32 = u32::MAX;

/// Parsed models and the material result, in `tobj`'s types (the test hook's answer).
pub(crate) type Parsed = (Vec<tobj::Model>, Result<Vec<tobj::Material>, tobj::LoadError>);

/// Where the parser's models go, vertex by vertex and triangle by triangle, in `tobj`'s order.
pub(crate) trait Sink {
    /// A new vertex of the current model (model-local numbers count up from 0): its position,
    /// and its uv and normal where the face corner names them.
    fn vertex(&mut self, p: [f32; 3], uv: Option<[f32; 2]>, n: Option<[f32; 3]>);
    /// A triangle of the current model (model-local vertex numbers).
    fn triangle(&mut self, t: [u32; 3]);
    /// The current model ends (`tobj`'s `pop_model`; possibly empty) with its name and material.
    fn end_model(&mut self, name: &str, material_id: Option<usize>);
}

/// A [`Sink`] that builds `tobj`'s models (the test hook compares them with `tobj`'s).
#[derive(Default)]
pub(crate) struct ModelSink {
    mesh: tobj::Mesh,
    pub(crate) models: Vec<tobj::Model>,
}

impl Sink for ModelSink {
    fn vertex(&mut self, p: [f32; 3], uv: Option<[f32; 2]>, n: Option<[f32; 3]>) {
        let m = &mut self.mesh;
        m.positions.extend_from_slice(&p);
        if let Some(t) = uv {
            m.texcoords.extend_from_slice(&t);
        }
        if let Some(n) = n {
            m.normals.extend_from_slice(&n);
        }
    }
    fn triangle(&mut self, t: [u32; 3]) {
        self.mesh.indices.extend_from_slice(&t);
    }
    fn end_model(&mut self, name: &str, material_id: Option<usize>) {
        let mesh = std::mem::take(&mut self.mesh);
        self.models.push(tobj::Model::new(tobj::Mesh { material_id, ..mesh }, name.to_owned()));
    }
}

/// `tobj`'s `split_whitespace` on an ASCII line: space, tab, LF, VT, FF, CR.
#[inline(always)]
fn is_ws(c: u8) -> bool {
    matches!(c, b' ' | b'\t' | b'\n' | 0x0b | 0x0c | b'\r')
}

/// Tokens of an ASCII line.
struct Words<'a> {
    s: &'a [u8],
    i: usize,
}

impl<'a> Iterator for Words<'a> {
    type Item = &'a [u8];
    #[inline(always)]
    fn next(&mut self) -> Option<&'a [u8]> {
        let s = self.s;
        let mut i = self.i;
        while i < s.len() && is_ws(s[i]) {
            i += 1;
        }
        if i == s.len() {
            self.i = i;
            return None;
        }
        let start = i;
        while i < s.len() && !is_ws(s[i]) {
            i += 1;
        }
        self.i = i;
        Some(&s[start..i])
    }
}

/// Powers of ten exactly representable in f32 (5^10 < 2^24).
const POW10: [f32; 11] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10];

/// A number as `f32::from_str` reads it. Plain decimals `[-]digits[.digits]` whose digits form
/// an integer m ≤ 2^24 with at most ten after the point take Clinger's fast path: m and 10^k are
/// both exact f32 values, so the one correctly rounded division m / 10^k is the correctly rounded
/// decimal, the same bits the standard parser gives (tests/obj_fast_path.rs compares both on
/// every number it generates). Everything else goes to the standard parser.
#[inline(always)]
fn parse_f32(w: &[u8]) -> Option<f32> {
    let (neg, digits) = match w.first() {
        Some(b'-') => (true, &w[1..]),
        _ => (false, w),
    };
    let mut m: u64 = 0;
    let mut frac: Option<usize> = None;
    let mut n = 0usize;
    let mut simple = !digits.is_empty() && digits.len() <= 12;
    if simple {
        for (i, &c) in digits.iter().enumerate() {
            if c.is_ascii_digit() {
                m = m * 10 + (c - b'0') as u64;
                n += 1;
            } else if c == b'.' && frac.is_none() {
                frac = Some(i);
            } else {
                simple = false;
                break;
            }
        }
    }
    let k = frac.map_or(0, |i| digits.len() - 1 - i);
    if simple && n > 0 && m <= 1 << 24 && k <= 10 {
        let x = m as f32 / POW10[k];
        return Some(if neg { -x } else { x });
    }
    // The line is ASCII (checked), so this is valid UTF-8.
    std::str::from_utf8(w).ok()?.parse::<f32>().ok()
}

/// Exactly `n` numbers and nothing after them, else `None`.
#[inline(always)]
fn floats<const N: usize>(w: &mut Words) -> Option<[f32; N]> {
    let mut out = [0f32; N];
    for o in out.iter_mut() {
        *o = parse_f32(w.next()?)?;
    }
    if w.next().is_some() {
        return None;
    }
    Some(out)
}

/// A 1-based positive index below `count` (at the time of the face), as 0-based.
#[inline(always)]
fn index(w: &[u8], count: usize) -> Option<u32> {
    if w.is_empty() || w.len() > 10 {
        return None;
    }
    let mut x: u64 = 0;
    for &c in w {
        if !c.is_ascii_digit() {
            return None;
        }
        x = x * 10 + (c - b'0') as u64;
    }
    if x == 0 || x > count as u64 {
        return None;
    }
    Some((x - 1) as u32)
}

/// One face corner `v`, `v/vt`, `v//vn` or `v/vt/vn` as (v, vt, vn) with [`MISSING`].
#[inline(always)]
fn corner(w: &[u8], nv: usize, nt: usize, nn: usize) -> Option<[u32; 3]> {
    let mut parts = w.split(|&c| c == b'/');
    let v = index(parts.next()?, nv)?;
    let vt = match parts.next() {
        None => MISSING,
        Some([]) => MISSING,
        Some(p) => index(p, nt)?,
    };
    let vn = match parts.next() {
        None => MISSING,
        Some([]) => MISSING,
        Some(p) => index(p, nn)?,
    };
    if parts.next().is_some() {
        return None;
    }
    Some([v, vt, vn])
}

/// The model being read: its vertex numbering.
struct Current {
    /// Per file position: the model's vertex first made from it (global counter, see `base`).
    slot: Vec<u32>,
    /// (vt, vn) of each model vertex, to check a slot hit.
    keys: Vec<[u32; 2]>,
    /// Positions used with several (vt, vn) pairs.
    extra: HashMap<[u32; 3], u32>,
    /// Value of the global vertex counter when this model started (slots below it are stale).
    base: u32,
    next: u32,
    faces: usize,
}

/// The parser's state between lines: the file's elements so far, the materials, the model being
/// read.
pub(crate) struct Parser<'a> {
    pos: Vec<[f32; 3]>,
    tex: Vec<[f32; 2]>,
    nrm: Vec<[f32; 3]>,
    materials: Vec<tobj::Material>,
    mat_map: HashMap<String, usize>,
    mtlerr: Option<tobj::LoadError>,
    mat_id: Option<usize>,
    name: String,
    cur: Current,
    loader: &'a dyn Fn(&Path) -> tobj::MTLLoadResult,
}

impl<'a> Parser<'a> {
    /// A parser whose `mtllib` statements load through `loader`.
    pub(crate) fn new(loader: &'a dyn Fn(&Path) -> tobj::MTLLoadResult) -> Self {
        Parser {
            pos: Vec::new(),
            tex: Vec::new(),
            nrm: Vec::new(),
            materials: Vec::new(),
            mat_map: HashMap::new(),
            mtlerr: None,
            mat_id: None,
            name: "unnamed_object".to_owned(),
            cur: Current { slot: Vec::new(), keys: Vec::new(), extra: HashMap::new(), base: 0, next: 0, faces: 0 },
            loader,
        }
    }

    /// Room for the file's elements, from the count pre-pass (`v`, `vt`, `vn` lines).
    pub(crate) fn reserve(&mut self, positions: usize, texcoords: usize, normals: usize) {
        self.pos.reserve_exact(positions);
        self.cur.slot.reserve_exact(positions);
        self.tex.reserve_exact(texcoords);
        self.nrm.reserve_exact(normals);
    }

    /// One line of the file without its `\n` (`terminated`: one followed it; then a `\r` before
    /// it is dropped too, as `BufRead::lines` does); `None`: outside the subset (the caller
    /// parses the whole file with `tobj` instead).
    #[inline]
    pub(crate) fn feed<S: Sink>(&mut self, mut line: &[u8], terminated: bool, sink: &mut S) -> Option<()> {
        if terminated {
            if let [head @ .., b'\r'] = line {
                line = head;
            }
        }
        if !line.is_ascii() {
            return None;
        }
        self.line(line, sink)
    }

    /// The end of the file: the last model ends (`tobj` pops it even when empty); the materials
    /// as `tobj` answers them.
    pub(crate) fn finish<S: Sink>(mut self, sink: &mut S) -> Result<Vec<tobj::Material>, tobj::LoadError> {
        self.pop(sink);
        if !self.materials.is_empty() {
            Ok(self.materials)
        } else if let Some(e) = self.mtlerr {
            Err(e)
        } else {
            Ok(Vec::new())
        }
    }

    /// The single-index vertex of corner `c` in the current model (made on first use).
    #[inline(always)]
    fn vertex<S: Sink>(&mut self, c: [u32; 3], sink: &mut S) -> u32 {
        let cur = &mut self.cur;
        let s = cur.slot[c[0] as usize];
        if s != MISSING && s >= cur.base {
            let local = s - cur.base;
            if cur.keys[local as usize] == [c[1], c[2]] {
                return local;
            }
            if let Some(&i) = cur.extra.get(&c) {
                return i;
            }
        }
        let local = cur.next - cur.base;
        if s == MISSING || s < cur.base {
            cur.slot[c[0] as usize] = cur.next;
        } else {
            cur.extra.insert(c, local);
        }
        cur.next += 1;
        cur.keys.push([c[1], c[2]]);
        let uv = (c[1] != MISSING).then(|| self.tex[c[1] as usize]);
        let n = (c[2] != MISSING).then(|| self.nrm[c[2] as usize]);
        sink.vertex(self.pos[c[0] as usize], uv, n);
        local
    }

    /// End the current model (tobj's `pop_model`).
    fn pop<S: Sink>(&mut self, sink: &mut S) {
        sink.end_model(&self.name, self.mat_id);
        let c = &mut self.cur;
        c.keys.clear();
        c.extra.clear();
        c.base = c.next;
        c.faces = 0;
    }

    /// One line (ASCII, without its line ending); `None`: outside the subset.
    fn line<S: Sink>(&mut self, line: &[u8], sink: &mut S) -> Option<()> {
        let mut w = Words { s: line, i: 0 };
        let Some(key) = w.next() else { return Some(()) };
        match key {
            b"v" => {
                let p = floats::<3>(&mut w)?;
                self.pos.push(p);
                self.cur.slot.push(MISSING);
            }
            b"vn" => self.nrm.push(floats::<3>(&mut w)?),
            b"vt" => self.tex.push(floats::<2>(&mut w)?),
            b"f" => {
                let (nv, nt, nn) = (self.pos.len(), self.tex.len(), self.nrm.len());
                let a = self.vertex(corner(w.next()?, nv, nt, nn)?, sink);
                let mut b = self.vertex(corner(w.next()?, nv, nt, nn)?, sink);
                let mut any = false;
                for cw in w {
                    let c = self.vertex(corner(cw, nv, nt, nn)?, sink);
                    sink.triangle([a, b, c]);
                    b = c;
                    any = true;
                }
                if !any {
                    return None;
                }
                self.cur.faces += 1;
            }
            b"l" => return None,
            b"o" | b"g" => {
                if self.cur.faces > 0 {
                    self.pop(sink);
                }
                let s = std::str::from_utf8(line).ok()?;
                // tobj: the whole line after its first character, trimmed.
                let name = s[1..].trim();
                self.name = if name.is_empty() { "unnamed_object".to_owned() } else { name.to_owned() };
            }
            b"mtllib" => {
                let s = std::str::from_utf8(line).ok()?;
                let file = s.split_once(' ').unwrap_or_default().1.trim();
                match (self.loader)(Path::new(file)) {
                    Ok((mut mats, map)) => {
                        let offset = self.materials.len();
                        self.materials.append(&mut mats);
                        for (name, i) in map {
                            self.mat_map.insert(name, i + offset);
                        }
                    }
                    Err(e) => self.mtlerr = Some(e),
                }
            }
            b"usemtl" => {
                let s = std::str::from_utf8(line).ok()?;
                let name = s.split_once(' ').unwrap_or_default().1.trim();
                if name.is_empty() {
                    return None;
                }
                let new_mat = self.mat_map.get(name).copied();
                if self.mat_id != new_mat && self.cur.faces > 0 {
                    self.pop(sink);
                }
                self.mat_id = new_mat;
            }
            // tobj ignores every other statement (comments, `s`, `vp`, ...).
            _ => {}
        }
        Some(())
    }
}

/// Parse `bytes` as `tobj::load_obj_buf` would with `triangulate` and `single_index`, or `None`
/// when the file uses anything outside the subset (see the module docs); the test hook's
/// models, lines fed as the loader feeds them (split at `\n`, the last one without it).
pub(crate) fn parse(bytes: &[u8], loader: &dyn Fn(&Path) -> tobj::MTLLoadResult) -> Option<Parsed> {
    let mut p = Parser::new(loader);
    let mut sink = ModelSink::default();
    let mut rest = bytes;
    while !rest.is_empty() {
        let (line, next, terminated) = match rest.iter().position(|&c| c == b'\n') {
            Some(i) => (&rest[..i], &rest[i + 1..], true),
            None => (rest, &rest[rest.len()..], false),
        };
        rest = next;
        p.feed(line, terminated, &mut sink)?;
    }
    let materials = p.finish(&mut sink);
    Some((sink.models, materials))
}
