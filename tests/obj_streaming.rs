//! The streaming OBJ load (`src/scene/obj.rs`, `src/scene/obj/lines.rs`): the file read in
//! chunks and the fast parser writing straight into the scene must give the scene that `tobj`'s
//! models give, converted as the loader always converted them (the `tobj_only` path of the test
//! hook), at every chunk size: lines split across chunk ends, CRLF, no final newline, models
//! where only some corners have normals or uvs, files the fast parser abandons half way (what
//! it wrote is undone), errors (the same message), and a file read from disk against the same
//! bytes in memory.

use glam::DMat4;
use std::path::{Path, PathBuf};
mod common;
use common::obj_gen::{random_obj, ObjFlavour};
use common::Rng;
use tiltlens::scene::obj::{load_obj_for_test, ObjInfo};
use tiltlens::scene::{LoadTransform, Scene};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Chunk sizes: a few bytes (every line split somewhere), odd sizes, the loader's default.
const CHUNKS: [usize; 6] = [1, 2, 3, 7, 64, 1 << 20];

/// Everything a load writes, floats by their bits (so -0 and NaN payloads count).
fn dump(s: &Scene) -> String {
    let b3 = |v: &[glam::Vec3]| v.iter().map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()]).collect::<Vec<_>>();
    let b2 = |v: &[glam::Vec2]| v.iter().map(|p| [p.x.to_bits(), p.y.to_bits()]).collect::<Vec<_>>();
    format!(
        "positions {:?}\nnormals {:?}\nuvs {:?}\nuvs1 {}\ntangents {}\ntriangles {:?}\nmaterials {:?}\ntextures {}",
        b3(&s.positions),
        b3(&s.normals),
        b2(&s.uvs),
        s.uvs1.len(),
        s.tangents.len(),
        s.triangles.iter_with_materials().collect::<Vec<_>>(),
        s.materials,
        s.textures.len()
    )
}

/// A load's answer: the info and scene, or the error text.
fn load(path: &Path, bytes: Option<&[u8]>, t: &LoadTransform, scene: &Scene, chunk: usize, tobj_only: bool) -> Result<(ObjInfo, String), String> {
    let mut s = scene.clone();
    load_obj_for_test(path, bytes, t, &mut s, chunk, tobj_only).map(|i| (i, dump(&s))).map_err(|e| e.to_string())
}

/// The fast, chunked load of `text` against the `tobj` load, into a copy of `scene`; returns
/// the reference answer.
fn check(text: &[u8], path: &Path, t: &LoadTransform, scene: &Scene, what: &str) -> Result<(ObjInfo, String), String> {
    let reference = load(path, Some(text), t, scene, 1 << 20, true);
    for chunk in CHUNKS {
        let got = load(path, Some(text), t, scene, chunk, false);
        assert!(got == reference, "{what}, chunk {chunk}:\nstreaming: {got:?}\ntobj: {reference:?}");
    }
    reference
}

/// A scene that already holds an OBJ (normals and uvs present before the load).
fn preloaded() -> Scene {
    let mut s = Scene::default();
    load_obj_for_test(&root().join("tests/data/quad.obj"), None, &LoadTransform::new(1.0), &mut s, 1 << 20, false).unwrap();
    s
}

#[test]
fn generated_files_load_the_same_at_every_chunk_size() {
    let path = root().join("tests/data/generated.obj");
    let mirrored = LoadTransform { mm_per_unit: 2.5, placement_mm: DMat4::from_scale(glam::DVec3::new(-1.0, 1.0, 1.0)) };
    let mut rng = Rng(29);
    let (mut tris, mut errors, mut mixed) = (0, 0, 0);
    for k in 0..150 {
        let text = random_obj(&mut rng, ObjFlavour::Streaming);
        let t = if k % 3 == 0 { mirrored } else { LoadTransform::new(1.0) };
        let scene = if k % 4 == 0 { preloaded() } else { Scene::default() };
        match check(text.as_bytes(), &path, &t, &scene, &format!("generated file {k}:\n{text}")) {
            Ok((info, _)) => tris += info.triangles,
            Err(_) => errors += 1,
        }
        mixed += text.lines().any(|l| l.starts_with("f ") && l.contains("//")) as usize;
    }
    // The generator must make faces and the cases it is for (a broken one would pass vacuously).
    assert!(tris > 1000, "only {tris} triangles");
    assert!(mixed > 50, "{mixed} files with normals");
    assert!(errors < 75, "{errors} of 150 files failed to load");
}

#[test]
fn bundled_files_load_the_same_from_disk_and_memory() {
    for rel in ["scenes/examples/obj/quad.obj", "tests/data/quad.obj"] {
        let p = root().join(rel);
        let text = std::fs::read(&p).unwrap();
        let reference = check(&text, &p, &LoadTransform::new(1000.0), &Scene::default(), rel).unwrap();
        assert_eq!(reference.0, ObjInfo { triangles: 4, materials: 2 }, "{rel}");
        for chunk in CHUNKS {
            let got = load(&p, None, &LoadTransform::new(1000.0), &Scene::default(), chunk, false).unwrap();
            assert_eq!(got, reference, "{rel} read from disk, chunk {chunk}");
        }
    }
}

#[test]
fn crlf_split_lines_and_no_final_newline() {
    let path = root().join("tests/data/lines.obj");
    // Known input values: the test does not trust either parser for what the numbers are.
    let want = [[1.5f32, -2.25, 3.0], [10.125, 0.0, -7.5], [0.5, 0.25, 100.0]];
    for (what, text) in [
        ("LF", "v 1.5 -2.25 3\nv 10.125 0 -7.5\nv 0.5 0.25 100\nf 1 2 3\n"),
        ("CRLF", "v 1.5 -2.25 3\r\nv 10.125 0 -7.5\r\nv 0.5 0.25 100\r\nf 1 2 3\r\n"),
        ("no final newline", "v 1.5 -2.25 3\nv 10.125 0 -7.5\nv 0.5 0.25 100\nf 1 2 3"),
        ("CRLF, no final newline", "v 1.5 -2.25 3\r\nv 10.125 0 -7.5\r\nv 0.5 0.25 100\r\nf 1 2 3"),
        ("blank lines and a lone CR", "\n\r\nv 1.5 -2.25 3\n\nv 10.125 0 -7.5\r\n\r\nv 0.5 0.25 100\nf 1 2 3\n\n"),
    ] {
        // Every chunk size up to the file's length: each line is split at every position once.
        let reference = load(&path, Some(text.as_bytes()), &LoadTransform::new(1.0), &Scene::default(), 1 << 20, true).unwrap();
        assert_eq!(reference.0.triangles, 1, "{what}");
        for chunk in 1..=text.len() + 1 {
            let mut s = Scene::default();
            let info = load_obj_for_test(&path, Some(text.as_bytes()), &LoadTransform::new(1.0), &mut s, chunk, false).unwrap();
            assert_eq!(info.triangles, 1, "{what}, chunk {chunk}");
            let got: Vec<[f32; 3]> = s.positions.iter().map(|p| p.to_array()).collect();
            assert_eq!(got, want, "{what}, chunk {chunk}");
            assert_eq!(dump(&s), reference.1, "{what}, chunk {chunk}");
        }
    }
}

#[test]
fn some_corners_with_normals_or_uvs() {
    let path = root().join("tests/data/mixed.obj");
    let text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nvt 0.5 0.5\nf 1//1 2//1 3//1\nf 2 4 3\no second\nf 1/1 2/1 3/1\nf 2/1/1 4/1/1 3/1/1\no third\nf 1 2 4\n";
    for scene in [Scene::default(), preloaded()] {
        let (info, _) = check(text.as_bytes(), &path, &LoadTransform::new(1.0), &scene, "mixed corners").unwrap();
        assert_eq!(info.triangles, 5);
    }
    // Alone, the first model (some corners without a normal) is flat-shaded: no normals at all.
    let mut s = Scene::default();
    load_obj_for_test(&path, Some(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 2 4 3\n"), &LoadTransform::new(1.0), &mut s, 5, false).unwrap();
    assert!(s.normals.is_empty(), "{:?}", s.normals);
}

#[test]
fn a_file_the_fast_parser_abandons_is_undone_and_read_by_tobj() {
    let path = root().join("tests/data/late.obj");
    // Many faces the fast parser writes into the scene, then a relative index it leaves to tobj.
    let mut text = String::from("mtllib quad.mtl\nusemtl Glow\n");
    for i in 0..50 {
        text += &format!("v {i} 0 0\nv {i} 1 0\nv {i} 0 1\nvn 0 0 1\nf {0}//1 {1}//1 {2}//1\n", 3 * i + 1, 3 * i + 2, 3 * i + 3);
    }
    text += "f -1 -2 -3\n";
    for scene in [Scene::default(), preloaded()] {
        let before = scene.triangles.len();
        let (info, dumped) = check(text.as_bytes(), &path, &LoadTransform::new(1.0), &scene, "late fallback").unwrap();
        assert_eq!(info.triangles, 51);
        // The undo left nothing twice: the triangles are the file's, once.
        let n = dumped.lines().find(|l| l.starts_with("triangles")).unwrap().matches("Triangle").count();
        assert_eq!(n, before + 51);
    }
}

#[test]
fn errors_are_the_same() {
    let path = root().join("tests/data/bad.obj");
    for (what, text, needle) in [
        ("non-finite vertex", "o thing\nv 1e39 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "object `thing`: vertex 0 is not finite"),
        ("far vertex", "v 0 0 0\nv 1 0 0\no far\nv 0 3e30 0\nf 1 2 3\nf 1 2 3\nf 3 2 1\n", "object `far`: vertex 2 at"),
        // A bad vertex, then a line only tobj reads: tobj's answer (the same vertex error).
        ("bad vertex then a relative index", "o a\nv 1e39 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf -1 -2 -3\n", "object `a`: vertex 0 is not finite"),
        // The first bad model in file order wins.
        ("two bad models", "o first\nv 0 0 0\nv 1 0 0\nv 0 1 1e39\nf 1 2 3\no second\nv 1e39 0 0\nf 4 1 2\n", "object `first`: vertex 2 is not finite"),
        ("tobj error", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n", "cannot parse OBJ"),
        ("missing MTL", "mtllib nothing.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "nothing.mtl"),
    ] {
        let r = check(text.as_bytes(), &path, &LoadTransform::new(1.0), &Scene::default(), what);
        let e = r.expect_err(what);
        assert!(e.contains(needle), "{what}: {e}");
        assert!(e.contains("bad.obj") || e.contains("nothing.mtl"), "{what}: the error names the file: {e}");
    }
}
