//! Wavefront OBJ + MTL loader (via `tobj`, triangulating polygons, single index per vertex).
//!
//! What is read: positions, normals (`vn`) and texture coordinates (`vt`) of every object/group;
//! MTL `Kd` (diffuse colour, linear), `map_Kd` (sRGB colour texture, repeat, bilinear), `Ke`
//! (emitted radiance, linear; read from `tobj`'s parsed value, or from its unknown parameters if
//! absent there) and `map_Ke` (sRGB, multiplies `Ke`). Without `Kd` the base colour is 1 when
//! there is a `map_Kd` (the texture alone), else 0.8; faces without a material get the default
//! material (grey 0.8). OBJ has no notion of single-sided surfaces, so every material is
//! two-sided. OBJ texture coordinates have v = 0 at the bottom of the image; we flip to the glTF
//! convention (v = 0 at the top) on load. Faces without normals are flat-shaded.
//!
//! Units: OBJ has none; [`LoadTransform::mm_per_unit`] says how many mm a file unit is
//! (the scene description's default for OBJ is 1, i.e. millimetres).
//!
//! A missing OBJ, MTL or texture file is an error naming the missing file and the file that
//! references it.

use super::texture::{load_texture_file, ColorSpace, TextureOptions};
use super::{LoadTransform, Material, Scene};
use crate::error::{Error, Result};
use crate::limits;
use glam::{DMat3, DMat4, DVec3, Vec2, Vec3};
use std::cell::RefCell;
use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

mod fast;
mod lines;

/// Triangles and materials appended by [`load_obj`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObjInfo {
    pub triangles: usize,
    pub materials: usize,
}

/// Load an OBJ file (and its MTL libraries and textures) into `scene`. The OBJ must be a regular
/// file within [`limits::MAX_OBJ_BYTES`] (and the memory limit); MTL files within
/// [`limits::MAX_TEXT_BYTES`]. The file is read in chunks of [`lines::CHUNK_BYTES`], twice: the
/// count pre-pass for the memory check, then the parse.
pub fn load_obj(path: &Path, transform: &LoadTransform, scene: &mut Scene) -> Result<ObjInfo> {
    load(Input::File, path, transform, scene, Hooks::default())
}

/// [`load_obj`] for bytes already in memory; `path` names them in errors and its directory
/// resolves MTL and texture files.
pub fn load_obj_bytes(bytes: &[u8], path: &Path, transform: &LoadTransform, scene: &mut Scene) -> Result<ObjInfo> {
    load(Input::Bytes(bytes), path, transform, scene, Hooks::default())
}

/// [`load_obj`] (`bytes` None) or [`load_obj_bytes`] with the reads cut into `chunk_bytes`
/// pieces, and with `tobj` parsing the whole file when `tobj_only` (the fast parser's fallback
/// path, then converted model by model). Test hook for `tests/obj_streaming.rs`, hidden from the
/// docs.
#[doc(hidden)]
pub fn load_obj_for_test(path: &Path, bytes: Option<&[u8]>, transform: &LoadTransform, scene: &mut Scene, chunk_bytes: usize, tobj_only: bool) -> Result<ObjInfo> {
    let input = bytes.map_or(Input::File, Input::Bytes);
    load(input, path, transform, scene, Hooks { chunk_bytes, tobj_only })
}

/// What the test hook changes.
#[derive(Clone, Copy)]
struct Hooks {
    chunk_bytes: usize,
    tobj_only: bool,
}

impl Default for Hooks {
    fn default() -> Self {
        Hooks { chunk_bytes: lines::CHUNK_BYTES, tobj_only: false }
    }
}

/// Where the OBJ text comes from.
#[derive(Clone, Copy)]
enum Input<'a> {
    /// The file `path` names, read in chunks.
    File,
    Bytes(&'a [u8]),
}

impl Input<'_> {
    /// [`lines::for_each_line`] over the input; read errors name the file.
    fn lines<B>(self, path: &Path, chunk: usize, f: impl FnMut(&[u8], bool) -> ControlFlow<B>) -> Result<ControlFlow<B>> {
        match self {
            Input::Bytes(b) => lines::for_each_line(b, chunk, f).map_err(|e| Error::io(path, e)),
            Input::File => {
                let mut r = limits::open_file_bounded(path, limits::MAX_OBJ_BYTES, OBJ_WHAT)?;
                lines::for_each_line(&mut r, chunk, f).map_err(|e| r.error(e))
            }
        }
    }
}

/// What an OBJ file is, in read errors.
const OBJ_WHAT: &str = "the OBJ file";

/// What the count pre-pass finds: triangles and vertices the text will produce (after fan
/// triangulation; vertices an upper bound: every face corner may become its own), and the
/// `v`/`vt`/`vn` lines (the parser's and the scene's reservations).
#[derive(Default)]
struct Counts {
    tris: u64,
    verts: u64,
    positions: u64,
    texcoords: u64,
    normals: u64,
}

impl Counts {
    /// Count one line, looking only at `f`, `v`, `vt` and `vn` (this estimate used to cost about
    /// a tenth of the parse: iterator adaptors per word of every line).
    #[inline]
    fn line(&mut self, line: &[u8]) {
        let start = line.iter().position(|c| !c.is_ascii_whitespace()).unwrap_or(line.len());
        let rest = &line[start..];
        let ends_at = |k: usize| rest.len() == k || rest.get(k).is_some_and(|c| c.is_ascii_whitespace());
        match rest.first() {
            Some(b'f') if ends_at(1) => {
                let mut n = 0u64;
                let mut in_word = false;
                for &c in &rest[1..] {
                    let ws = c.is_ascii_whitespace();
                    n += (!ws && !in_word) as u64;
                    in_word = !ws;
                }
                self.tris += n.saturating_sub(2);
                // single_index: each face corner may become its own vertex.
                self.verts += n;
            }
            Some(b'v') if ends_at(1) => {
                self.verts += 1;
                self.positions += 1;
            }
            Some(b'v') if ends_at(2) => match rest[1] {
                b't' => self.texcoords += 1,
                b'n' => self.normals += 1,
                _ => {}
            },
            _ => {}
        }
    }
}

/// `v` to hold `total` elements without growing (the pre-pass counts; only where it is short).
fn reserve_total<T>(v: &mut Vec<T>, total: u64) {
    let more = (total as usize).saturating_sub(v.len());
    v.reserve_exact(more);
}

/// The load: count, check memory, parse (the fast parser straight into the scene, or `tobj`'s
/// models converted one by one), then the materials.
fn load(input: Input, path: &Path, transform: &LoadTransform, scene: &mut Scene, hooks: Hooks) -> Result<ObjInfo> {
    let mut c = Counts::default();
    let _: ControlFlow<()> = input.lines(path, hooks.chunk_bytes, |l, _| {
        c.line(l);
        ControlFlow::Continue(())
    })?;
    let (tris, verts) = (c.tris, c.verts);
    let need = tris
        .saturating_mul(limits::BYTES_PER_TRIANGLE)
        .saturating_add(verts.saturating_mul(limits::BYTES_PER_VERTEX))
        .saturating_add(limits::scene_bytes(scene));
    limits::check_memory(&format!("{} (faces)", path.display()), format!("{tris} triangles and {verts} vertices"), need)?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    // tobj hands us the `mtllib` name; remember what failed so the error can name the file.
    let failed_mtl: RefCell<Option<Error>> = RefCell::new(None);
    let loader = |p: &Path| {
        let full = base.join(p);
        match read_mtl(&full, path) {
            Ok(t) => tobj::load_mtl_buf(&mut std::io::Cursor::new(t.as_bytes())).inspect_err(|e| {
                *failed_mtl.borrow_mut() = Some(Error::parse(&full, format!("cannot parse material library referenced by {}: {e}", path.display())));
            }),
            Err(e) => {
                *failed_mtl.borrow_mut() = Some(e);
                Err(tobj::LoadError::OpenFileFailed)
            }
        }
    };
    // Exact room for the triangles (the count is exact for every file the fast parser reads);
    // vertices and their attributes as many as the file's lines (exact when every position has
    // one normal and uv, as in exported meshes; the arrays grow where a position has several).
    let mark = Mark::of(scene);
    scene.triangles.reserve_exact(tris as usize);
    let nv = scene.positions.len() as u64 + c.positions;
    reserve_total(&mut scene.positions, nv);
    if c.normals > 0 {
        reserve_total(&mut scene.normals, nv);
    }
    if c.texcoords > 0 {
        reserve_total(&mut scene.uvs, nv);
    }
    let frame = Frame::of(transform);

    // The fast parser first, writing into the scene as it reads; it answers None for what only
    // tobj handles, and then what it wrote is undone.
    let mut fast = None;
    if !hooks.tobj_only {
        let mut parser = fast::Parser::new(&loader);
        // `vt`/`vn` lines are not in the memory estimate: reserve no more of them than of
        // positions (which are), so a file of nothing but `vn` lines cannot make us reserve
        // what the check did not allow (beyond that the arrays grow as they always did).
        parser.reserve(c.positions as usize, c.texcoords.min(c.positions) as usize, c.normals.min(c.positions) as usize);
        let mut sink = SceneSink::new(scene, frame, path);
        let flow = input.lines(path, hooks.chunk_bytes, |l, t| match parser.feed(l, t, &mut sink) {
            Some(()) => ControlFlow::Continue(()),
            None => ControlFlow::Break(()),
        })?;
        if flow.is_continue() {
            let materials = parser.finish(&mut sink);
            fast = Some((sink.done(), materials));
        } else {
            drop(sink);
            mark.undo(scene);
        }
    }
    let (done, tobj_models, materials) = match fast {
        Some((done, materials)) => (Some(done), None, materials),
        None => {
            let opts = tobj_options();
            let parsed = match input {
                Input::Bytes(b) => tobj::load_obj_buf(&mut std::io::Cursor::new(b), &opts, loader),
                Input::File => {
                    let f = limits::open_file_bounded(path, limits::MAX_OBJ_BYTES, OBJ_WHAT)?;
                    let mut r = std::io::BufReader::with_capacity(lines::CHUNK_BYTES, f);
                    let parsed = tobj::load_obj_buf(&mut r, &opts, loader);
                    if r.get_ref().grew() {
                        return Err(r.get_ref().error(std::io::Error::other("the file grew")));
                    }
                    parsed
                }
            };
            let (models, materials) = parsed.map_err(|e| Error::parse(path, format!("cannot parse OBJ: {e}")))?;
            (None, Some(models), materials)
        }
    };
    let materials = match materials {
        Ok(m) => m,
        Err(e) => {
            return Err(match failed_mtl.into_inner() {
                Some(err) => err,
                None => Error::parse(path, format!("cannot load its material library: {e}")),
            })
        }
    };

    let mut info = ObjInfo::default();
    let mut mat_ids = Vec::with_capacity(materials.len());
    let mut tex_cache: HashMap<PathBuf, u32> = HashMap::new();
    for m in &materials {
        let id = add_material(m, path, &base, scene, &mut tex_cache)?;
        mat_ids.push(id);
        info.materials += 1;
    }
    drop(materials);
    let done = match (done, tobj_models) {
        (Some(done), _) => done,
        (None, models) => {
            // tobj's models, converted and freed one by one.
            let mut sink = SceneSink::new(scene, frame, path);
            for model in models.unwrap_or_default() {
                sink.model(model)?;
            }
            sink.done()
        }
    };
    // A model's first bad vertex, in model order (the fast parser's sink kept the first).
    if let Some(e) = done.err {
        return Err(e);
    }
    done.assign_materials(scene, &mat_ids);
    info.triangles = done.triangles;
    Ok(info)
}

/// The scene's array lengths before a load (to undo what the fast parser wrote when it defers
/// to `tobj`).
struct Mark {
    positions: usize,
    normals: usize,
    uvs: usize,
    uvs1: usize,
    tangents: usize,
    triangles: usize,
}

impl Mark {
    fn of(s: &Scene) -> Self {
        Mark { positions: s.positions.len(), normals: s.normals.len(), uvs: s.uvs.len(), uvs1: s.uvs1.len(), tangents: s.tangents.len(), triangles: s.triangles.len() }
    }
    fn undo(&self, s: &mut Scene) {
        s.positions.truncate(self.positions);
        s.normals.truncate(self.normals);
        s.uvs.truncate(self.uvs);
        s.uvs1.truncate(self.uvs1);
        s.tangents.truncate(self.tangents);
        s.triangles.truncate(self.triangles);
    }
}

/// The file-to-world maps of a load.
#[derive(Clone, Copy)]
struct Frame {
    world: DMat4,
    normal_m: DMat3,
    /// The transform mirrors: triangles are wound the other way to keep their front faces.
    flips: bool,
}

impl Frame {
    fn of(transform: &LoadTransform) -> Self {
        let world = transform.world_from_file();
        Frame { world, normal_m: DMat3::from_mat4(world).inverse().transpose(), flips: DMat3::from_mat4(world).determinant() < 0.0 }
    }
}

/// A model's first bad vertex (the error is made at the model's end, which names it).
enum BadVertex {
    NotFinite(usize),
    TooFar(usize, DVec3),
}

/// What a load wrote, once parsed: the models' triangle ranges and materials (file material
/// index, None = the default material), the triangle count, the first error.
struct Done {
    ranges: Vec<(usize, usize, Option<usize>)>,
    triangles: usize,
    err: Option<Error>,
}

impl Done {
    /// Give every model's triangles its scene material: `mat_ids[i]` for file material `i`, the
    /// default material (added once, after the file's) for the others, as before the streaming
    /// load (an empty model without material adds it too).
    fn assign_materials(&self, scene: &mut Scene, mat_ids: &[u32]) {
        let mut default_mat = None;
        for &(a, b, m) in &self.ranges {
            let material = match m {
                Some(i) if i < mat_ids.len() => mat_ids[i],
                _ => *default_mat.get_or_insert_with(|| scene.add_material(Material { name: "obj default".into(), ..Material::default() })),
            };
            debug_assert!(b <= scene.triangles.len());
            scene.triangles.assign(a, material);
        }
    }
}

/// The loader's [`fast::Sink`]: vertices transformed into the scene as they are made, triangles
/// appended (their material set afterwards, [`Done::assign_materials`]). The first bad vertex
/// is kept, not returned, so that a file the fast parser later defers to `tobj` gets `tobj`'s
/// answer, as when the whole file was parsed first.
struct SceneSink<'s> {
    scene: &'s mut Scene,
    frame: Frame,
    /// The OBJ file (errors name it).
    path: &'s Path,
    /// The current model: its first scene vertex and triangle, its vertices so far, how many of
    /// them have a normal and a uv, whether the scene had normals and uvs before it.
    first_vertex: u32,
    first_tri: usize,
    nv: usize,
    with_n: usize,
    with_t: usize,
    had_n: bool,
    had_t: bool,
    bad: Option<BadVertex>,
    done: Done,
}

impl<'s> SceneSink<'s> {
    fn new(scene: &'s mut Scene, frame: Frame, path: &'s Path) -> Self {
        let mut s = SceneSink { scene, frame, path, first_vertex: 0, first_tri: 0, nv: 0, with_n: 0, with_t: 0, had_n: false, had_t: false, bad: None, done: Done { ranges: Vec::new(), triangles: 0, err: None } };
        s.start_model();
        s
    }

    fn start_model(&mut self) {
        self.first_vertex = self.scene.positions.len() as u32;
        self.first_tri = self.scene.triangles.len();
        (self.nv, self.with_n, self.with_t) = (0, 0, 0);
        self.had_n = !self.scene.normals.is_empty();
        self.had_t = !self.scene.uvs.is_empty();
    }

    /// One of `tobj`'s models (the fallback path): its indices checked, then fed as the fast
    /// parser feeds its models; the first error returned.
    fn model(&mut self, model: tobj::Model) -> Result<()> {
        let mesh = model.mesh;
        let nv = mesh.positions.len() / 3;
        let has_n = mesh.normals.len() == nv * 3 && nv > 0;
        let has_t = mesh.texcoords.len() == nv * 2 && nv > 0;
        if let Some(bad) = mesh.indices.iter().find(|&&i| i as usize >= nv) {
            return Err(Error::parse(self.path, format!("object `{}`: vertex index {bad} out of range ({nv} vertices)", model.name)));
        }
        for k in 0..nv {
            let p = [mesh.positions[3 * k], mesh.positions[3 * k + 1], mesh.positions[3 * k + 2]];
            let n = has_n.then(|| [mesh.normals[3 * k], mesh.normals[3 * k + 1], mesh.normals[3 * k + 2]]);
            let t = has_t.then(|| [mesh.texcoords[2 * k], mesh.texcoords[2 * k + 1]]);
            fast::Sink::vertex(self, p, t, n);
        }
        for t in mesh.indices.chunks_exact(3) {
            fast::Sink::triangle(self, [t[0], t[1], t[2]]);
        }
        fast::Sink::end_model(self, &model.name, mesh.material_id);
        match self.done.err.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn done(self) -> Done {
        self.done
    }
}

impl fast::Sink for SceneSink<'_> {
    #[inline]
    fn vertex(&mut self, p: [f32; 3], uv: Option<[f32; 2]>, n: Option<[f32; 3]>) {
        let k = self.nv;
        self.nv += 1;
        if self.bad.is_some() || self.done.err.is_some() {
            return;
        }
        let f = &self.frame;
        let wp = f.world.transform_point3(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        if !wp.is_finite() {
            self.bad = Some(BadVertex::NotFinite(k));
            return;
        }
        if wp.abs().max_element() > crate::accel::MAX_COORD_MM {
            self.bad = Some(BadVertex::TooFar(k, wp));
            return;
        }
        let n = n.map(|n| {
            let v = (f.normal_m * DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64)).normalize_or_zero();
            if v.is_finite() { v.as_vec3() } else { Vec3::ZERO }
        });
        self.with_n += n.is_some() as usize;
        self.with_t += uv.is_some() as usize;
        let uv = uv.map(|t| Vec2::new(t[0], 1.0 - t[1]));
        self.scene.push_vertex(wp.as_vec3(), n, uv);
    }

    #[inline]
    fn triangle(&mut self, t: [u32; 3]) {
        if self.bad.is_some() || self.done.err.is_some() {
            return;
        }
        let v = if self.frame.flips { [t[0], t[2], t[1]] } else { t };
        let first = self.first_vertex;
        self.scene.triangles.push_unassigned(v.map(|i| first + i));
        self.done.triangles += 1;
    }

    fn end_model(&mut self, name: &str, material_id: Option<usize>) {
        if self.done.err.is_none() {
            if let Some(bad) = self.bad.take() {
                self.done.err = Some(match bad {
                    BadVertex::NotFinite(k) => Error::parse(self.path, format!("object `{name}`: vertex {k} is not finite")),
                    BadVertex::TooFar(k, wp) => Error::parse(
                        self.path,
                        format!("object `{name}`: vertex {k} at {wp:?} mm lies beyond ±{:e} mm (the BVH's representable extent)", crate::accel::MAX_COORD_MM),
                    ),
                });
            }
        }
        if self.done.err.is_none() {
            // tobj's models keep normals (uvs) only when every vertex has one; a model where only
            // some do is flat-shaded (untextured) as a whole, as the loader always treated it.
            let first = self.first_vertex as usize;
            if self.with_n > 0 && self.with_n < self.nv {
                if self.had_n {
                    self.scene.normals[first..].fill(Vec3::ZERO);
                } else {
                    self.scene.normals.clear();
                }
            }
            if self.with_t > 0 && self.with_t < self.nv {
                if self.had_t {
                    self.scene.uvs[first..].fill(Vec2::ZERO);
                } else {
                    self.scene.uvs.clear();
                }
            }
            self.done.ranges.push((self.first_tri, self.scene.triangles.len(), material_id));
        }
        self.start_model();
    }
}


/// Make an MTL file safe for `tobj` (which panics on `Kd`/`Ka`/`Ks`/`Ke` lines with fewer than
/// three numbers): a colour with one number is expanded to three (the MTL specification: "g and
/// b are optional; if only r is given, g and b equal r"); with none, or two, it is an error
/// naming the file and line.
pub(crate) fn sanitize_mtl(text: &str, mtl: &Path) -> Result<String> {
    let mut out = String::with_capacity(text.len() + 64);
    for (i, line) in text.lines().enumerate() {
        let mut words = line.split_whitespace();
        let key = words.next();
        if let Some(k @ ("Ka" | "Kd" | "Ks" | "Ke")) = key {
            let vals: Vec<&str> = words.collect();
            match vals.len() {
                0 | 2 => {
                    return Err(Error::parse(mtl, format!("line {}: `{k}` needs one or three numbers (r [g b]), found {}: `{}`", i + 1, vals.len(), line.trim())));
                }
                1 => {
                    let v = vals[0];
                    out.push_str(&format!("{k} {v} {v} {v}\n"));
                    continue;
                }
                _ => {}
            }
        }
        out.push_str(line);
        out.push('\n');
    }
    Ok(out)
}

/// tobj's options for every OBJ we read (the fast parser produces the same models): polygons
/// fanned into triangles, one index per corner.
fn tobj_options() -> tobj::LoadOptions {
    tobj::LoadOptions { triangulate: true, single_index: true, ..Default::default() }
}

/// The material library `full` (referenced by the OBJ `obj`), bounded in size and made safe for
/// tobj ([`sanitize_mtl`]).
fn read_mtl(full: &Path, obj: &Path) -> Result<String> {
    limits::read_text_bounded(full, limits::MAX_TEXT_BYTES, &format!("the material library referenced by {}", obj.display())).and_then(|t| sanitize_mtl(&t, full))
}

/// One parsed OBJ model as plain data (the test hook's answer): tobj's mesh fields.
#[doc(hidden)]
#[derive(Clone, Debug, PartialEq)]
pub struct ParsedModel {
    pub name: String,
    pub positions: Vec<f32>,
    pub normals: Vec<f32>,
    pub texcoords: Vec<f32>,
    pub indices: Vec<u32>,
    pub material_id: Option<usize>,
}

/// Parse OBJ text with the fast parser (`None` where it defers to tobj) and with tobj (`Err`:
/// tobj's error text), MTL files resolved beside `path`; each with the material names loaded.
/// Test hook for `tests/obj_fast_path.rs`, hidden from the docs.
#[doc(hidden)]
#[allow(clippy::type_complexity)]
pub fn parse_both_for_test(bytes: &[u8], path: &Path) -> (Option<(Vec<ParsedModel>, Vec<String>)>, std::result::Result<(Vec<ParsedModel>, Vec<String>), String>) {
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let loader = |p: &Path| {
        let full = base.join(p);
        match read_mtl(&full, path) {
            Ok(t) => tobj::load_mtl_buf(&mut std::io::Cursor::new(t.as_bytes())),
            Err(_) => Err(tobj::LoadError::OpenFileFailed),
        }
    };
    let dump = |(models, mats): (Vec<tobj::Model>, std::result::Result<Vec<tobj::Material>, tobj::LoadError>)| {
        let models = models
            .into_iter()
            .map(|m| ParsedModel { name: m.name, positions: m.mesh.positions, normals: m.mesh.normals, texcoords: m.mesh.texcoords, indices: m.mesh.indices, material_id: m.mesh.material_id })
            .collect();
        (models, mats.map(|v| v.into_iter().map(|m| m.name).collect()).unwrap_or_else(|e| vec![format!("error: {e}")]))
    };
    let opts = tobj_options();
    let fast = fast::parse(bytes, &loader).map(dump);
    let slow = tobj::load_obj_buf(&mut std::io::Cursor::new(bytes), &opts, loader).map(dump).map_err(|e| e.to_string());
    (fast, slow)
}

/// The file name of an MTL map statement, skipping options such as `-s 1 1 1` or `-bm 0.5`.
fn map_file(spec: &str) -> &str {
    let spec = spec.trim();
    if !spec.starts_with('-') {
        return spec;
    }
    spec.split_whitespace().last().unwrap_or(spec)
}

fn parse3(s: &str) -> Option<[f32; 3]> {
    let v: Vec<f32> = s.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    match v.len() {
        1 => Some([v[0]; 3]),
        3.. => Some([v[0], v[1], v[2]]),
        _ => None,
    }
}

fn add_material(m: &tobj::Material, obj: &Path, base: &Path, scene: &mut Scene, cache: &mut HashMap<PathBuf, u32>) -> Result<u32> {
    let key = |k: &str| format!("{k} of material `{}` (MTL of {})", m.name, obj.display());
    let mut texture = |spec: &str, scene: &mut Scene| -> Result<u32> {
        let file = base.join(map_file(spec));
        if let Some(&t) = cache.get(&file) {
            return Ok(t);
        }
        let tex = load_texture_file(&file, &format!("material `{}` in the MTL of {}", m.name, obj.display()), TextureOptions { color_space: ColorSpace::Srgb, ..Default::default() })?;
        let t = scene.add_texture(tex);
        cache.insert(file, t);
        Ok(t)
    };
    let base_color_texture = match &m.diffuse_texture {
        Some(s) if !s.trim().is_empty() => Some(texture(s, scene)?),
        _ => None,
    };
    let emission_texture = match m.unknown_param.get("map_Ke") {
        Some(s) if !s.trim().is_empty() => Some(texture(s, scene)?),
        _ => None,
    };
    let base_color = m.diffuse.unwrap_or(if base_color_texture.is_some() { [1.0; 3] } else { [0.8; 3] });
    let emission = m.emissive.or_else(|| m.unknown_param.get("Ke").and_then(|s| parse3(s))).unwrap_or([0.0; 3]);
    for (k, v) in [("Kd", base_color), ("Ke", emission)] {
        if v.iter().any(|x| !x.is_finite() || *x < 0.0) {
            return Err(Error::invalid(key(k), format!("{v:?}"), "must be finite and ≥ 0"));
        }
    }
    Ok(scene.add_material(Material { name: m.name.clone(), base_color, base_color_texture, emission, emission_texture, two_sided: true, ..Material::default() }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_statement_options_are_skipped() {
        assert_eq!(map_file("wood.png"), "wood.png");
        assert_eq!(map_file("-s 1 1 1 -bm 0.2 wood.png"), "wood.png");
        assert_eq!(map_file("  my wood.png "), "my wood.png");
    }

    #[test]
    fn ke_parsing() {
        assert_eq!(parse3("1 0.5 0.25"), Some([1.0, 0.5, 0.25]));
        assert_eq!(parse3("2"), Some([2.0; 3]));
        assert_eq!(parse3("x"), None);
    }
}
