//! Traversal throughput on the heavy scene's mesh (reference/scenes/heavy_torus_box.toml: the
//! 1.31 M-triangle displaced torus plus the box, 1 310 732 triangles), on rays that are written
//! to disk so that `reference/embree/run_embree_bench.sh` traces exactly the same rays with
//! Embree in the same run.
//!
//! Ray sets (all from the scene camera's position, the origin):
//! - `coherent`: a 1024 x 1024 pinhole grid covering the box, row by row (camera rays);
//! - `incoherent`: one cosine-distributed diffuse bounce from every primary hit, origin offset
//!   with `offset_ray_origin` as the integrator does;
//! - `shadow`: from every primary hit to a random point of the area light (any-hit).
//!
//! Traversals, same rays: `bvh8_avx2` (the default), `bvh8_scalar` (both on the default build,
//! our own collapse), `cwbvh_avx2` (the traversal before it), `obvhs_stock` (obvhs's own
//! `ray_traverse`, closest hit only) (both on obvhs's CWBVH) and `bvh8_cwbvh_tree` (the default
//! traversal on the decoded CWBVH: the tree-quality comparison; `TREE` prints both SAH costs). Rays are
//! split into 1024-ray chunks over a pool of `--threads` threads (default 2). One timed pass per
//! traversal per round after a warm-up pass; rounds interleave the traversals.
//!
//!   cargo bench --bench traverse -- [--threads 2] [--rounds 5] [--write DIR]
//!   valgrind --tool=callgrind target/release/deps/traverse-HASH --read DIR --limit 100000 --count
//!
//! `--read DIR` takes the mesh and rays written earlier (no OBJ parse), `--limit N` N evenly
//! strided rays of each set; `--count` traces each set once per traversal inside its own
//! `trace_set_K` for instruction counts: run it under callgrind and read the inclusive cost of
//! each (reference/embree/count_instructions.sh); `--only NAME[,NAME…]` runs (times or counts) those
//! traversals and builds only the trees they need (reference/embree/count_cache_misses.sh, A/B
//! timings of two builds).
//!
//! Packets (`Accel::intersect_packet` / `occluded_packet`): `packet64` on the coherent set
//! re-ordered into 8 x 8 pixel tiles of eight 4 x 2 groups, and on the shadow set in the tiles of
//! their pixels (pixels whose camera ray missed get an invalid ray, not counted), with
//! `bvh8_avx2_tiled` (single rays in the same order) beside it; every packet answer is first
//! checked against the single ray (`AGREE` lines). Their `--limit` takes evenly strided whole
//! tiles; `--count` counts them in `trace_packets_K` / `trace_tiled_K` (K = 0 coherent, 1 shadow).
//!
//! Prints `RESULT tiltlens <traversal> <set> <Mrays/s>` lines (one per round) and the build
//! figures; `--write DIR` also writes `mesh.bin`, `rays_<set>.bin` and `hits_<set>.bin` (the
//! default traversal's answers) for the Embree harness (formats in reference/embree/README.md).

use glam::Vec3;
use rayon::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;
use tiltlens::accel::{Accel, BuildQuality, Ray, Traversal};
use tiltlens::ray::{offset_ray_origin, surface_point};
use tiltlens::scene::Scene;

const CHUNK: usize = 1024;

struct Rng(u64);
impl Rng {
    fn f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn arg(name: &str) -> Option<String> {
    let a: Vec<String> = std::env::args().collect();
    a.iter().position(|x| x == name).and_then(|i| a.get(i + 1).cloned())
}

fn load_scene() -> Scene {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let obj = root.join("target/heavy/torus_1m.obj");
    if !obj.exists() {
        eprintln!("{} is missing: run reference/make_heavy_mesh.py first (reference/embree/run_embree_bench.sh does)", obj.display());
        std::process::exit(2);
    }
    match tiltlens::scene::description::load_scene_file(&root.join("reference/scenes/heavy_torus_box.toml")) {
        Ok(l) => l.scene,
        Err(e) => {
            eprintln!("loading the heavy scene: {e}");
            std::process::exit(2);
        }
    }
}

fn geometric_normal(scene: &Scene, tri: u32) -> (Vec3, [Vec3; 3]) {
    let t = scene.triangles[tri as usize];
    let p = t.v.map(|i| scene.positions[i as usize]);
    ((p[1] - p[0]).cross(p[2] - p[0]).normalize(), p)
}

/// The three ray sets (see the module docs).
fn ray_sets(scene: &Scene, accel: &Accel) -> Vec<(&'static str, Vec<Ray>)> {
    const RES: usize = 1024;
    // Sensor 320 x 0.072 mm behind f = 24 mm: tan(half field) = 11.52 / 24.
    let half = 11.52f32 / 24.0;
    let eye = Vec3::ZERO;
    let mut coherent = Vec::with_capacity(RES * RES);
    for j in 0..RES {
        for i in 0..RES {
            let x = ((i as f32 + 0.5) / RES as f32 * 2.0 - 1.0) * half;
            let y = (1.0 - (j as f32 + 0.5) / RES as f32 * 2.0) * half;
            coherent.push(Ray::new(eye, Vec3::new(x, y, -1.0).normalize()));
        }
    }
    // The light quad of the scene file: centre (0, 499, -1500), 400 x 300 mm, facing down.
    let light = |u: f32, v: f32| Vec3::new(-200.0 + 400.0 * u, 499.0, -1650.0 + 300.0 * v);
    let mut rng = Rng(2024);
    let mut incoherent = Vec::new();
    let mut shadow = Vec::new();
    for r in &coherent {
        let Some(h) = accel.intersect(r) else { continue };
        let (mut n, p) = geometric_normal(scene, h.triangle);
        if n.dot(r.dir) > 0.0 {
            n = -n;
        }
        let (x, err) = surface_point(p[0], p[1], p[2], h.u, h.v);
        // Cosine-distributed direction about n (Malley's method).
        let (a, b) = (rng.f32(), rng.f32());
        let (s, phi) = (a.sqrt(), 2.0 * std::f32::consts::PI * b);
        let t = if n.x.abs() > 0.5 { Vec3::Y } else { Vec3::X }.cross(n).normalize();
        let bt = n.cross(t);
        let w = (t * (s * phi.cos()) + bt * (s * phi.sin()) + n * (1.0 - a).max(0.0).sqrt()).normalize();
        incoherent.push(Ray::new(offset_ray_origin(x, err, n, w), w));
        let to = light(rng.f32(), rng.f32());
        let o = offset_ray_origin(x, err, n, to - x);
        shadow.push(Ray { origin: o, dir: to - o, tmin: 0.0, tmax: 1.0 - 1e-4 });
    }
    vec![("coherent", coherent), ("incoherent", incoherent), ("shadow", shadow)]
}

fn read_words(path: &Path) -> Vec<u32> {
    let b = std::fs::read(path).unwrap_or_else(|e| {
        eprintln!("{}: {e}", path.display());
        std::process::exit(2)
    });
    b.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
}

/// The mesh and ray sets written by `--write`.
fn read_files(dir: &Path) -> (Scene, Vec<(&'static str, Vec<Ray>)>) {
    let m = read_words(&dir.join("mesh.bin"));
    let (nv, nt) = (m[0] as usize, m[1] as usize);
    let f = |w: u32| f32::from_bits(w);
    let positions = (0..nv).map(|i| Vec3::new(f(m[2 + 3 * i]), f(m[3 + 3 * i]), f(m[4 + 3 * i]))).collect();
    let base = 2 + 3 * nv;
    let triangles = (0..nt)
        .map(|i| tiltlens::scene::Triangle { v: [m[base + 3 * i], m[base + 3 * i + 1], m[base + 3 * i + 2]], material: 0 })
        .collect();
    let scene = Scene { positions, triangles, materials: vec![Default::default()], ..Default::default() };
    let sets = ["coherent", "incoherent", "shadow"]
        .into_iter()
        .map(|name| {
            let w = read_words(&dir.join(format!("rays_{name}.bin")));
            let rays = w[1..]
                .chunks_exact(8)
                .map(|c| Ray {
                    origin: Vec3::new(f(c[0]), f(c[1]), f(c[2])),
                    dir: Vec3::new(f(c[3]), f(c[4]), f(c[5])),
                    tmin: f(c[6]),
                    tmax: f(c[7]),
                })
                .collect();
            (name, rays)
        })
        .collect();
    (scene, sets)
}

/// One pass over a ray set; a separate non-inlined function per (set, traversal) so that
/// callgrind reports each one's inclusive instruction count (`trace_set_K`, K = 5 · set +
/// traversal).
macro_rules! trace_sets {
    ($($name:ident = $k:literal),*) => {
        $(
            #[inline(never)]
            fn $name(rays: &[Ray], f: &(dyn Fn(&Ray) -> f32 + Sync)) -> f32 {
                // The opaque K keeps the fifteen bodies distinct (identical ones are merged).
                rays.iter().map(f).sum::<f32>() + std::hint::black_box($k as f32) * 0.0
            }
        )*
        const TRACE_SETS: &[fn(&[Ray], &(dyn Fn(&Ray) -> f32 + Sync)) -> f32] = &[$($name),*];
    };
}
trace_sets!(
    trace_set_0 = 0, trace_set_1 = 1, trace_set_2 = 2, trace_set_3 = 3, trace_set_4 = 4, trace_set_5 = 5,
    trace_set_6 = 6, trace_set_7 = 7, trace_set_8 = 8, trace_set_9 = 9, trace_set_10 = 10, trace_set_11 = 11,
    trace_set_12 = 12, trace_set_13 = 13, trace_set_14 = 14
);

fn write_f32s(path: &Path, header: &[u32], data: impl Iterator<Item = [u32; 8]>) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("create output file"));
    for h in header {
        f.write_all(&h.to_le_bytes()).unwrap();
    }
    for rec in data {
        for w in rec {
            f.write_all(&w.to_le_bytes()).unwrap();
        }
    }
}

fn write_files(dir: &Path, scene: &Scene, sets: &[(&str, Vec<Ray>)], accel: &Accel) {
    std::fs::create_dir_all(dir).expect("create --write directory");
    let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join("mesh.bin")).unwrap());
    f.write_all(&(scene.positions.len() as u32).to_le_bytes()).unwrap();
    f.write_all(&(scene.triangles.len() as u32).to_le_bytes()).unwrap();
    for p in &scene.positions {
        for c in [p.x, p.y, p.z] {
            f.write_all(&c.to_le_bytes()).unwrap();
        }
    }
    for t in &scene.triangles {
        for i in t.v {
            f.write_all(&i.to_le_bytes()).unwrap();
        }
    }
    drop(f);
    for (name, rays) in sets {
        let rec = |r: &Ray| [r.origin.x, r.origin.y, r.origin.z, r.dir.x, r.dir.y, r.dir.z, r.tmin, r.tmax].map(f32::to_bits);
        write_f32s(&dir.join(format!("rays_{name}.bin")), &[rays.len() as u32], rays.iter().map(rec));
        // Hits: t (inf = miss) and scene triangle (u32::MAX = miss), padded to 8 words.
        let hits: Vec<[u32; 8]> = rays
            .par_iter()
            .map(|r| {
                let (t, id) = if *name == "shadow" {
                    (if accel.occluded(r) { 0.0 } else { f32::INFINITY }, 0)
                } else {
                    accel.intersect(r).map_or((f32::INFINITY, u32::MAX), |h| (h.t, h.triangle))
                };
                [t.to_bits(), id, 0, 0, 0, 0, 0, 0]
            })
            .collect();
        write_f32s(&dir.join(format!("hits_{name}.bin")), &[rays.len() as u32], hits.into_iter());
    }
}

/// CPU time of the whole process (all threads), seconds (NaN off 64-bit Linux).
#[cfg(not(all(target_os = "linux", target_pointer_width = "64")))]
fn cpu_seconds() -> f64 {
    f64::NAN
}

/// CPU time of the whole process (all threads), seconds.
#[cfg(all(target_os = "linux", target_pointer_width = "64"))]
fn cpu_seconds() -> f64 {
    #[repr(C)]
    struct Timespec {
        sec: i64,
        nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_PROCESS_CPUTIME_ID: i32 = 2;
    let mut ts = Timespec { sec: 0, nsec: 0 };
    // SAFETY: clock_gettime writes one timespec (two 64-bit fields on x86_64 Linux) through the pointer.
    if unsafe { clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &mut ts) } != 0 {
        return f64::NAN;
    }
    ts.sec as f64 + ts.nsec as f64 * 1e-9
}

/// Rays per 8 x 8 pixel tile (one packet).
const TILE_RAYS: usize = 64;

/// The coherent and shadow sets in packet order: 8 x 8 pixel tiles of the 1024 x 1024 grid,
/// tile by tile, each tile as eight 4 x 2 pixel groups of eight rays (`Accel::intersect_packet`'s
/// groups). Shadow rays belong to the pixels whose camera ray hits (one per hit, in pixel order);
/// a tile's pixels without one get an invalid ray (tmin = tmax = 0, answered "unoccluded" by every
/// traversal without tracing) and are not counted. Returns (set, rays, real ray count).
fn tiled_sets(sets: &[(&'static str, Vec<Ray>)], accel: &Accel) -> Vec<(&'static str, Vec<Ray>, usize)> {
    const RES: usize = 1024;
    let coherent = &sets[0].1;
    let shadow = &sets[2].1;
    if coherent.len() != RES * RES {
        return Vec::new();
    }
    // Packet position of pixel (x, y).
    let order = |x: usize, y: usize| {
        let tile = (y / 8) * (RES / 8) + x / 8;
        let (lx, ly) = (x % 8, y % 8);
        tile * TILE_RAYS + ((ly / 2) * 2 + lx / 4) * 8 + (ly % 2) * 4 + lx % 4
    };
    let mut cam = vec![coherent[0]; RES * RES];
    let none = Ray { origin: Vec3::ZERO, dir: Vec3::Z, tmin: 0.0, tmax: 0.0 };
    let mut sh = vec![none; RES * RES];
    let hit: Vec<bool> = coherent.par_iter().map(|r| accel.intersect(r).is_some()).collect();
    let mut next = 0;
    for y in 0..RES {
        for x in 0..RES {
            let p = y * RES + x;
            cam[order(x, y)] = coherent[p];
            if hit[p] {
                if let Some(r) = shadow.get(next) {
                    sh[order(x, y)] = *r;
                }
                next += 1;
            }
        }
    }
    let mut out = vec![("coherent", cam, RES * RES)];
    if next == shadow.len() {
        out.push(("shadow", sh, shadow.len()));
    } else {
        eprintln!("shadow rays ({}) do not match the camera hits ({next}): no shadow packets", shadow.len());
    }
    out
}

/// One pass of the packet traversal over a tiled set; non-inlined per set for callgrind
/// (`trace_packets_K`, K = 0 coherent, 1 shadow; `trace_tiled_K` the single-ray traversal on
/// the same order).
macro_rules! trace_packets {
    ($($name:ident = $k:literal),*) => {
        $(
            #[inline(never)]
            fn $name(rays: &[Ray], f: &(dyn Fn(&[Ray]) -> f32 + Sync)) -> f32 {
                rays.chunks(CHUNK).map(f).sum::<f32>() + std::hint::black_box($k as f32) * 0.0
            }
        )*
    };
}
trace_packets!(trace_packets_0 = 0, trace_packets_1 = 1, trace_tiled_0 = 2, trace_tiled_1 = 3);
/// One of the `trace_packets_K` / `trace_tiled_K` passes.
type PacketPass = fn(&[Ray], &(dyn Fn(&[Ray]) -> f32 + Sync)) -> f32;

thread_local! {
    /// Answer buffers of the packet tracers, reused chunk after chunk (as a renderer would keep
    /// one per thread), so that the timed pass measures traversal, not buffer set-up.
    static HITS: std::cell::RefCell<Vec<Option<tiltlens::accel::Hit>>> = const { std::cell::RefCell::new(Vec::new()) };
    static OCCLUDED: std::cell::RefCell<Vec<bool>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Packet traversal (`packet64`) and the single-ray traversal in the same tile order
/// (`bvh8_avx2_tiled`) on the tiled sets: answers checked against single rays, then timed
/// (`RESULT` / `CPU` lines, Mrays/s of the real rays) or counted (`--count`).
fn packet_runs(
    pool: &rayon::ThreadPool,
    tiled: &[(&'static str, Vec<Ray>, usize)],
    accel: &Accel,
    count_mode: bool,
    rounds: usize,
    wanted: &dyn Fn(&str) -> bool,
) {
    for (si, (name, rays, real)) in tiled.iter().enumerate() {
        let any = *name == "shadow";
        // Agreement with single rays: hit/miss (or any-hit) and t bits must be equal; another
        // triangle only at exactly the same t (counted).
        let (differ, ties) = pool.install(|| {
            rays.par_chunks(CHUNK)
                .map(|c| {
                    let (mut d, mut t) = (0usize, 0usize);
                    if any {
                        let mut o = vec![false; c.len()];
                        accel.occluded_packet(c, &mut o).unwrap();
                        d += c.iter().zip(&o).filter(|(r, &o)| accel.occluded(r) != o).count();
                    } else {
                        let mut h = vec![None; c.len()];
                        accel.intersect_packet(c, &mut h).unwrap();
                        for (r, h) in c.iter().zip(&h) {
                            let s = accel.intersect(r);
                            if s.map(|x| x.t.to_bits()) != h.map(|x| x.t.to_bits()) {
                                d += 1;
                            } else if let (Some(a), Some(b)) = (s, h) {
                                if a.triangle != b.triangle {
                                    t += 1;
                                } else if (a.u.to_bits(), a.v.to_bits()) != (b.u.to_bits(), b.v.to_bits()) {
                                    d += 1;
                                }
                            }
                        }
                    }
                    (d, t)
                })
                .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
        });
        println!("AGREE packet64 {name}: {real} rays, {differ} differ from single rays (hit/miss, t, u, v bits), {ties} other triangle at equal t");
        type PTracer<'a> = (&'static str, Box<dyn Fn(&[Ray]) -> f32 + Sync + 'a>);
        let mut tracers: Vec<PTracer> = Vec::new();
        if any {
            tracers.push(("packet64", Box::new(|c: &[Ray]| {
                OCCLUDED.with_borrow_mut(|o| {
                    o.resize(c.len(), false);
                    accel.occluded_packet(c, o).unwrap();
                    o.iter().filter(|&&x| x).count() as f32
                })
            })));
            tracers.push(("bvh8_avx2_tiled", Box::new(|c: &[Ray]| c.iter().filter(|r| accel.occluded(r)).count() as f32)));
        } else {
            tracers.push(("packet64", Box::new(|c: &[Ray]| {
                HITS.with_borrow_mut(|h| {
                    h.resize(c.len(), None);
                    accel.intersect_packet(c, h).unwrap();
                    h.iter().map(|h| h.map_or(0.0, |h| h.t)).sum()
                })
            })));
            tracers.push(("bvh8_avx2_tiled", Box::new(|c: &[Ray]| c.iter().map(|r| accel.intersect(r).map_or(0.0, |h| h.t)).sum())));
        }
        tracers.retain(|(t, _)| wanted(t));
        if count_mode {
            for (tname, f) in &tracers {
                let (key, func): (usize, PacketPass) = match (*tname, si) {
                    ("packet64", 0) => (0, trace_packets_0),
                    ("packet64", _) => (1, trace_packets_1),
                    (_, 0) => (2, trace_tiled_0),
                    _ => (3, trace_tiled_1),
                };
                let s = func(rays, f.as_ref());
                let fname = if key < 2 { format!("trace_packets_{key}") } else { format!("trace_tiled_{}", key - 2) };
                println!("COUNT {tname} {name} {fname} {real} rays (checksum {s})");
            }
            continue;
        }
        let run = |f: &(dyn Fn(&[Ray]) -> f32 + Sync)| -> (f64, f64) {
            let (t0, c0) = (Instant::now(), cpu_seconds());
            let s: f32 = pool.install(|| rays.par_chunks(CHUNK).map(f).sum());
            std::hint::black_box(s);
            (t0.elapsed().as_secs_f64(), cpu_seconds() - c0)
        };
        for (_, f) in &tracers {
            run(f.as_ref());
        }
        for _ in 0..rounds {
            for (tname, f) in &tracers {
                let (s, c) = run(f.as_ref());
                println!("RESULT tiltlens {tname} {name} {:.3}", *real as f64 / s / 1e6);
                println!("CPU tiltlens {tname} {name} {:.3}", *real as f64 / c / 1e6);
            }
        }
    }
}

fn main() {
    let threads: usize = arg("--threads").and_then(|s| s.parse().ok()).unwrap_or(2);
    let rounds: usize = arg("--rounds").and_then(|s| s.parse().ok()).unwrap_or(5);
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    let read = arg("--read").map(PathBuf::from);
    let limit: usize = arg("--limit").and_then(|s| s.parse().ok()).unwrap_or(usize::MAX);
    let count_mode = std::env::args().any(|a| a == "--count");
    // `--only A,B`: those traversals only.
    let only: Option<Vec<String>> = arg("--only").map(|s| s.split(',').map(str::to_string).collect());
    let wanted = |t: &str| only.as_ref().is_none_or(|o| o.iter().any(|x| x == t));
    let (scene, read_sets) = match &read {
        Some(dir) => {
            let (s, r) = read_files(dir);
            (s, Some(r))
        }
        None => (load_scene(), None),
    };
    let n = scene.triangles.len();

    // Build: the default (decoded BVH8, compressed tree dropped) and the comparison build.
    let mut build_s = Vec::new();
    let mut accel = None;
    for _ in 0..if count_mode { 1 } else { 3 } {
        let t0 = Instant::now();
        let a = pool.install(|| Accel::build(&scene).unwrap());
        build_s.push(t0.elapsed().as_secs_f64());
        accel = Some(a);
    }
    let accel = accel.unwrap();
    build_s.sort_by(f64::total_cmp);
    let build_median = build_s[build_s.len() / 2];
    // With `--only NAME`, the comparison builds that NAME does not use are made from an empty
    // scene (each full build costs minutes under valgrind).
    let needed = |names: &[&str]| names.iter().any(|n| wanted(n));
    let empty = Scene::default();
    let pick = |names: &[&str]| if needed(names) { &scene } else { &empty };
    let mut old = pool.install(|| Accel::build_for_comparison(pick(&["cwbvh_avx2", "obvhs_stock"]), BuildQuality::default()).unwrap());
    // The pre-issue-13 tree (obvhs's CWBVH, decoded) under the default traversal: the tree-quality
    // comparison with our own collapse (`Accel::build`), same kernel.
    let old_tree = pool.install(|| Accel::build_for_comparison(pick(&["bvh8_cwbvh_tree"]), BuildQuality::default()).unwrap());
    old.set_traversal(Traversal::Cwbvh).unwrap();
    let mut scalar = pool.install(|| Accel::build(pick(&["bvh8_scalar"])).unwrap());
    scalar.force_scalar_node_test();
    let stock = old.stock_obvhs();
    let nodes = accel.node_count();
    // The CWBVH traversal's structure: 80-byte nodes + obvhs's primitive index list, same
    // triangle data and id map (48 + 4 bytes per triangle).
    let old_bytes = old_tree.node_count() * 80 + n * 4 + n * (48 + 4);
    println!(
        "TREE collapse: nodes {nodes} sah {:.2}; decoded cwbvh: nodes {} sah {:.2}",
        accel.sah_cost(),
        old_tree.node_count(),
        old_tree.sah_cost()
    );
    println!(
        "BUILD triangles {n} nodes {nodes} build_s_median {:.3} ({:.2} M triangles/s, {} threads) bytes_per_triangle bvh8 {:.1} cwbvh {:.1}",
        build_median,
        n as f64 / build_median / 1e6,
        threads,
        accel.memory_bytes() as f64 / n as f64,
        old_bytes as f64 / n as f64
    );

    let mut sets = match read_sets {
        Some(s) => s,
        None => pool.install(|| ray_sets(&scene, &accel)),
    };
    // The packet traversals' inputs, built from the full sets before `--limit` strides them.
    let mut tiled = if wanted("packet64") || wanted("bvh8_avx2_tiled") { pool.install(|| tiled_sets(&sets, &accel)) } else { Vec::new() };
    for (_, rays, real) in &mut tiled {
        let tiles = rays.len() / TILE_RAYS;
        let want = limit.div_ceil(TILE_RAYS);
        if tiles > want {
            let step = tiles as f64 / want as f64;
            let picked: Vec<usize> = (0..want).map(|i| (i as f64 * step) as usize).collect();
            *rays = picked.iter().flat_map(|&t| rays[t * TILE_RAYS..(t + 1) * TILE_RAYS].to_vec()).collect();
            *real = rays.iter().filter(|r| r.tmin < r.tmax).count();
        }
    }
    // An evenly strided subset (rays are in image order: a prefix would be the top rows only).
    for (_, rays) in &mut sets {
        if rays.len() > limit {
            let step = rays.len() as f64 / limit as f64;
            *rays = (0..limit).map(|i| rays[(i as f64 * step) as usize]).collect();
        }
    }
    if let Some(dir) = arg("--write") {
        pool.install(|| write_files(Path::new(&dir), &scene, &sets, &accel));
        eprintln!("wrote mesh, rays and hits to {dir}");
    }

    packet_runs(&pool, &tiled, &accel, count_mode, rounds, &wanted);

    type Tracer<'a> = (&'static str, Box<dyn Fn(&Ray) -> f32 + Sync + 'a>);
    for (si, (name, rays)) in sets.iter().enumerate() {
        let any = *name == "shadow";
        let mut tracers: Vec<Tracer> = Vec::new();
        if any {
            tracers.push(("bvh8_avx2", Box::new(|r: &Ray| accel.occluded(r) as u32 as f32)));
            tracers.push(("bvh8_scalar", Box::new(|r: &Ray| scalar.occluded(r) as u32 as f32)));
            tracers.push(("cwbvh_avx2", Box::new(|r: &Ray| old.occluded(r) as u32 as f32)));
            tracers.push(("bvh8_cwbvh_tree", Box::new(|r: &Ray| old_tree.occluded(r) as u32 as f32)));
        } else {
            tracers.push(("bvh8_avx2", Box::new(|r: &Ray| accel.intersect(r).map_or(0.0, |h| h.t))));
            tracers.push(("bvh8_scalar", Box::new(|r: &Ray| scalar.intersect(r).map_or(0.0, |h| h.t))));
            tracers.push(("cwbvh_avx2", Box::new(|r: &Ray| old.intersect(r).map_or(0.0, |h| h.t))));
            tracers.push(("obvhs_stock", Box::new(|r: &Ray| old.intersect_stock(&stock, r).map_or(0.0, |h| h.0))));
            tracers.push(("bvh8_cwbvh_tree", Box::new(|r: &Ray| old_tree.intersect(r).map_or(0.0, |h| h.t))));
        }
        if count_mode {
            for (k, (tname, f)) in tracers.iter().enumerate() {
                if !wanted(tname) {
                    continue;
                }
                let f = f.as_ref();
                let key = 5 * si + k;
                let s = TRACE_SETS[key](rays, f);
                println!("COUNT {tname} {name} trace_set_{key} {} rays (checksum {s})", rays.len());
            }
            continue;
        }
        // (wall-clock seconds, process CPU seconds) of one pass.
        let run = |f: &(dyn Fn(&Ray) -> f32 + Sync)| -> (f64, f64) {
            let (t0, c0) = (Instant::now(), cpu_seconds());
            let s: f32 = pool.install(|| rays.par_chunks(CHUNK).map(|c| c.iter().map(f).sum::<f32>()).sum());
            std::hint::black_box(s);
            (t0.elapsed().as_secs_f64(), cpu_seconds() - c0)
        };
        tracers.retain(|(t, _)| wanted(t));
        // Agreement of the default traversal with the old one (hit/miss and t bits; 0 when the
        // old tree was not built, `--only`).
        let have_old = needed(&["cwbvh_avx2", "obvhs_stock"]);
        let differ = pool.install(|| {
            rays.par_iter()
                .filter(|r| {
                    if !have_old {
                        false
                    } else if any {
                        accel.occluded(r) != old.occluded(r)
                    } else {
                        accel.intersect(r).map(|h| h.t.to_bits()) != old.intersect(r).map(|h| h.t.to_bits())
                    }
                })
                .count()
        });
        let hits = pool.install(|| rays.par_iter().filter(|r| accel.occluded(r)).count());
        println!("RAYS {name} {} rays, {hits} hit; {differ} differ between bvh8 and cwbvh (hit/miss or t bits)", rays.len());
        for (_, f) in &tracers {
            run(f.as_ref()); // warm-up
        }
        for _ in 0..rounds {
            for (tname, f) in &tracers {
                let (s, c) = run(f.as_ref());
                println!("RESULT tiltlens {tname} {name} {:.3}", rays.len() as f64 / s / 1e6);
                // Per CPU second of the process: far less distorted than wall clock where other
                // processes share the cores (the A/B figures of a loaded machine).
                println!("CPU tiltlens {tname} {name} {:.3}", rays.len() as f64 / c / 1e6);
            }
        }
    }
}
