//! The fast OBJ parser (`src/scene/obj/fast.rs`) against `tobj`, the parser it replaces for the
//! common subset: on every file both read, the same models (names, material ids) with the same
//! positions, normals and texture coordinates bit for bit and the same indices; on files outside
//! the subset the fast parser defers (and `tobj`'s answer is what the loader uses).
//!
//! Files: the bundled OBJs, the heavy-scene mesh format and the scaling-mesh format (written
//! here, small), and 300 generated files that mix every statement the subset covers (shared
//! positions with different normals/uvs, polygons, several objects and materials switched back
//! and forth, corners without uv or normal, CRLF endings, comments, indentation, empty objects).

use std::path::{Path, PathBuf};
mod common;
use common::obj_gen::{random_obj, ObjFlavour};
use common::Rng;
use tiltlens::scene::obj::{parse_both_for_test, ParsedModel};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Same models, floats compared by their bits.
fn assert_same(fast: &[ParsedModel], slow: &[ParsedModel], what: &str) {
    assert_eq!(fast.len(), slow.len(), "{what}: model count");
    for (k, (a, b)) in fast.iter().zip(slow).enumerate() {
        assert_eq!(a.name, b.name, "{what}: model {k} name");
        assert_eq!(a.material_id, b.material_id, "{what}: model {k} material");
        assert_eq!(a.indices, b.indices, "{what}: model {k} indices");
        assert_eq!(bits(&a.positions), bits(&b.positions), "{what}: model {k} positions");
        assert_eq!(bits(&a.normals), bits(&b.normals), "{what}: model {k} normals");
        assert_eq!(bits(&a.texcoords), bits(&b.texcoords), "{what}: model {k} texcoords");
    }
}

/// Both parsers on `text` (MTL files resolved beside `path`): the fast one must answer and agree.
fn check_same(text: &[u8], path: &Path, what: &str) -> usize {
    let (fast, slow) = parse_both_for_test(text, path);
    let slow = slow.unwrap_or_else(|e| panic!("{what}: tobj failed: {e}"));
    let fast = fast.unwrap_or_else(|| panic!("{what}: the fast parser deferred to tobj on a file of its subset"));
    assert_same(&fast.0, &slow.0, what);
    assert_eq!(fast.1, slow.1, "{what}: materials");
    slow.0.iter().map(|m| m.indices.len() / 3).sum()
}

#[test]
fn bundled_obj_files_parse_the_same() {
    for rel in ["scenes/examples/obj/quad.obj", "tests/data/quad.obj"] {
        let p = root().join(rel);
        let text = std::fs::read(&p).unwrap();
        let tris = check_same(&text, &p, rel);
        // Two quads (a textured floor, an emissive square): four triangles.
        assert_eq!(tris, 4, "{rel}");
        let (fast, _) = parse_both_for_test(&text, &p);
        let (models, mats) = fast.unwrap();
        assert_eq!(mats, vec!["Checker".to_string(), "Glow".to_string()], "{rel}: both materials loaded through mtllib");
        assert_eq!(models.iter().map(|m| m.material_id).collect::<Vec<_>>(), vec![Some(0), Some(1)], "{rel}");
    }
}

#[test]
fn generated_obj_files_parse_the_same() {
    // MTL lookups resolve beside this path (tests/data has quad.mtl).
    let path = root().join("tests/data/generated.obj");
    let mut rng = Rng(13);
    let mut tris = 0;
    for k in 0..300 {
        let text = random_obj(&mut rng, ObjFlavour::Subset);
        tris += check_same(text.as_bytes(), &path, &format!("generated file {k}:\n{text}"));
    }
    // The generator must actually produce faces (a broken one would pass vacuously).
    assert!(tris > 1000, "only {tris} triangles in 300 files");
}

/// Grids in the two formats the project's big meshes use: positions only with `f a b c`
/// (reference/make_heavy_mesh.py) and positions + normals with `f a//a ...`
/// (reference/scaling/make_mesh.py), with their number formats.
#[test]
fn heavy_and_scaling_mesh_formats_parse_the_same() {
    let path = root().join("tests/data/grid.obj");
    let (nu, nv) = (40usize, 25usize);
    let idx = |i: usize, j: usize| (i % nu) * nv + (j % nv) + 1;
    for normals in [false, true] {
        let mut s = String::from("# grid\n");
        for i in 0..nu {
            for j in 0..nv {
                let (a, b) = (i as f64 * 0.157, j as f64 * 0.251);
                s += &format!("v {:.4} {:.4} {:.4}\n", 230.0 * a.cos() + b.sin(), 230.0 * a.sin() - 85.5 * b.cos(), 85.0 * b.sin());
            }
        }
        if normals {
            for i in 0..nu * nv {
                let a = i as f64 * 0.01;
                s += &format!("vn {:.5} {:.5} {:.5}\n", a.cos(), a.sin(), -0.0);
            }
        }
        for i in 0..nu {
            for j in 0..nv {
                let q = [idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)];
                for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                    s += &if normals { format!("f {0}//{0} {1}//{1} {2}//{2}\n", t[0], t[1], t[2]) } else { format!("f {} {} {}\n", t[0], t[1], t[2]) };
                }
            }
        }
        assert_eq!(check_same(s.as_bytes(), &path, &format!("grid, normals {normals}")), 2 * nu * nv);
    }
}

/// Numbers at the edges of the fast number path (m ≤ 2^24 digits, ≤ 10 after the point) and
/// just beyond them, next to forms that go to the standard parser: same bits as tobj's.
#[test]
fn number_edge_cases_parse_the_same() {
    let path = root().join("tests/data/numbers.obj");
    let nums = [
        "0", "-0", "0.0", "-0.0000", "5.", ".5", "-.5", "00012.5000", "16777216", "16777217", "-16777216", "1677.7216", "1677.7217",
        "0.0000000001", "0.00000000001", "1.0000000001", "9999999", "99999999", "0.1", "0.2", "0.3", "123456.7", "3.4028235e38",
        "1e-45", "1E3", "+1.5", "inf", "-inf", "0.16777216", "8388608.5", "8388609.5", "4294967296", "12345678901", "0.1234567891",
    ];
    let mut s = String::new();
    for chunk in nums.chunks(3) {
        let c: Vec<&str> = (0..3).map(|k| *chunk.get(k).unwrap_or(&"1")).collect();
        s += &format!("v {} {} {}\n", c[0], c[1], c[2]);
    }
    s += "f 1 2 3\n";
    // Every vertex into the mesh: one fan over all of them.
    let n = nums.len().div_ceil(3);
    s += &format!("f {}\n", (1..=n).map(|i| i.to_string()).collect::<Vec<_>>().join(" "));
    check_same(s.as_bytes(), &path, "numbers");
}

#[test]
fn files_outside_the_subset_go_to_tobj() {
    let path = root().join("tests/data/outside.obj");
    let base = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvn 0 0 1\n";
    for (what, tail) in [
        ("relative index", "f -3 -2 -1\n"),
        ("index 0", "f 0 1 2\n"),
        ("signed index", "f +1 2 3\n"),
        ("index beyond the vertices", "f 1 2 4\n"),
        ("a line", "l 1 2\n"),
        ("a two-corner face", "f 1 2\n"),
        ("homogeneous w", "v 1 1 1 2\nf 1 2 4\n"),
        ("vertex colour", "v 1 1 1 0.5 0.5 0.5\nf 1 2 3\n"),
        ("three slashes", "f 1/1/1/1 2 3\n"),
        ("no position index", "f /1 2 3\n"),
        ("vt with three numbers", "vt 0 0 0\nf 1 2 3\n"),
        ("not a number", "v 1 x 1\nf 1 2 3\n"),
        ("non-ASCII name", "o caf\u{e9}\nf 1 2 3\n"),
        ("usemtl without a name", "usemtl\nf 1 2 3\n"),
        ("trailing comment after a vertex", "v 1 1 1 # c\nf 1 2 3\n"),
    ] {
        let text = format!("{base}{tail}");
        let (fast, _) = parse_both_for_test(text.as_bytes(), &path);
        assert!(fast.is_none(), "{what}: the fast parser should defer to tobj");
    }
    // And the loader still answers those files as tobj does: e.g. relative indices load.
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("rel.obj");
    std::fs::write(&p, format!("{base}f -3 -2 -1\n")).unwrap();
    let mut s = tiltlens::scene::Scene::default();
    let info = tiltlens::scene::obj::load_obj(&p, &tiltlens::scene::LoadTransform::new(1.0), &mut s).unwrap();
    assert_eq!(info.triangles, 1);
}
