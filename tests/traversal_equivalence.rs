//! The eight-wide nearest-first traversal (default) against the CWBVH traversal it replaced, on
//! the same tree: every ray must give the same hit or miss and the same `t` bits, the same
//! triangle unless another triangle is hit at exactly that `t` (a shared edge or vertex, where
//! the two visit orders may pick different ones; each such case is re-checked by testing the
//! returned triangle alone), the same barycentrics when the triangle is the same, and the same
//! any-hit answer. Where hit/miss or any-hit differ, the new answer must be brute force's (the old
//! CWBVH test misses some rays that graze a box face with a zero direction component; those are
//! counted, `old_wrong`). The AVX2 and portable node tests of the new traversal must agree bit
//! for bit. The default build (our own chunked BVH2 → eight-wide collapse, `Accel::build`, a
//! different tree with different leaves) must give the same closest `t` bits and any-hit answer
//! as the decoded CWBVH tree on every ray, another triangle only at a genuine tie
//! (`collapse_ties`). The icosphere (81 920 triangles) is cut into two chunks.
//!
//! Leaf layout (`src/accel/leaf.rs`: leaf triangles as structure of arrays, a four-lane SIMD
//! pre-test that selects candidates for the exact scalar test): on the default build the AVX2
//! path (SIMD node and leaf pre-test) and the portable path (no pre-test) must return the same
//! triangle and the same `t`, `u`, `v` bits on every ray, ties included (the grid's edge and
//! vertex rays hit two to six triangles at one `t`, often in one leaf), and the same any-hit
//! answer; on the grid both must also give brute force's `t` bits and any-hit answer on every
//! ray, and another triangle than brute force's only at a genuine tie.
//!
//! Rays: random incoherent rays, rays starting on the surfaces, and rays aimed exactly at the
//! vertices and edge midpoints of a regular grid (exactly representable coordinates, so the
//! hits really are on edges and vertices).

use glam::Vec3;
use rayon::prelude::*;
mod common;

use common::mesh::icosphere;
use common::rays::{grid_rays, grid_scene, mesh_scene, random_rays, surface_rays};
use common::Rng;
use tiltlens::accel::{intersect_brute_force, occluded_brute_force, Accel, BuildQuality, Hit, Ray, Traversal};
use tiltlens::scene::Scene;

/// The 64 x 64 grid of [`grid_scene`] and rays at its edges and vertices.
const GRID: u32 = 64;



/// Counts of one comparison: rays, hits, tie cases where the two traversals returned different
/// (equally near) triangles.
#[derive(Debug, Default)]
struct Tally {
    rays: usize,
    hits: usize,
    ties: usize,
    /// Rays where the old traversal's hit/miss or any-hit answer disagreed with brute force
    /// (and the new one agreed).
    old_wrong: usize,
    /// Tie cases where the default build (our own collapse, `Accel::build`) returned another
    /// (equally near) triangle than the decoded CWBVH tree.
    collapse_ties: usize,
}

fn compare(scene: &Scene, rays: &[Ray]) -> Tally {
    let mut new = Accel::build_for_comparison(scene, BuildQuality::default()).unwrap();
    let mut old = Accel::build_for_comparison(scene, BuildQuality::default()).unwrap();
    old.set_traversal(Traversal::Cwbvh).unwrap();
    let mut new_scalar = Accel::build_for_comparison(scene, BuildQuality::default()).unwrap();
    new_scalar.force_scalar_node_test();
    new.set_traversal(Traversal::Bvh8).unwrap();
    // The default build: our own chunked BVH2 → eight-wide collapse (another tree, other leaves).
    let collapsed = Accel::build(scene).unwrap();
    // The same build on the portable path (no SIMD node test, no leaf pre-test).
    let mut collapsed_scalar = Accel::build(scene).unwrap();
    collapsed_scalar.force_scalar_node_test();
    eprintln!(
        "trees: collapsed {} nodes, SAH {:.2}; decoded CWBVH {} nodes, SAH {:.2}",
        collapsed.node_count(),
        collapsed.sah_cost(),
        new.node_count(),
        new.sah_cost()
    );
    // Tree-quality guard: measured ratios with the dynamic-programming collapse 1.00 (grid),
    // 1.063 (icosphere, two chunks), 1.034 (soup; the greedy collapse before it: 1.065, 1.18);
    // 1.1 leaves room for float noise in the build, not for a real regression of the collapse
    // (which minimises its own cost model, leaves cheaper than `sah_cost`'s, src/accel/build.rs).
    assert!(collapsed.sah_cost() <= 1.1 * new.sah_cost(), "collapsed SAH {} vs decoded CWBVH {}", collapsed.sah_cost(), new.sah_cost());
    let results: Vec<Result<(bool, bool, bool, bool), String>> = rays
        .par_iter()
        .map(|r| {
            let (a, b, s) = (new.intersect(r), old.intersect(r), new_scalar.intersect(r));
            // The collapsed tree against the decoded one: the same closest t bits on every ray
            // (both are exact), another triangle only at a genuine tie.
            let c = collapsed.intersect(r);
            // Leaf pre-test: the same bits as the portable path, triangle and barycentrics too.
            let cs = collapsed_scalar.intersect(r);
            let bits = |h: Option<Hit>| h.map(|h| (h.t.to_bits(), h.triangle, h.u.to_bits(), h.v.to_bits()));
            if bits(c) != bits(cs) {
                return Err(format!("default build: AVX2 {c:?}, portable {cs:?} for {r:?}"));
            }
            if collapsed.occluded(r) != collapsed_scalar.occluded(r) {
                return Err(format!("default build: any-hit differs between AVX2 and portable for {r:?}"));
            }
            if c.map(|h| h.t.to_bits()) != a.map(|h| h.t.to_bits()) {
                return Err(format!("collapsed tree {c:?}, decoded CWBVH {a:?} for {r:?}"));
            }
            if collapsed.occluded(r) != new.occluded(r) {
                return Err(format!("any-hit differs between the collapsed and decoded trees for {r:?}"));
            }
            let collapse_tie = match (c, a) {
                (Some(x), Some(y)) if x.triangle != y.triangle => {
                    tie_is_real(scene, r, &x)?;
                    true
                }
                (Some(x), Some(y)) if (x.u.to_bits(), x.v.to_bits()) != (y.u.to_bits(), y.v.to_bits()) => {
                    return Err(format!("barycentrics differ: collapsed {x:?} decoded {y:?}"));
                }
                _ => false,
            };
            let tally = |(h, t, w): (bool, bool, bool)| (h, t, w, collapse_tie);
            if a != s {
                return Err(format!("AVX2 and portable node tests differ: {a:?} vs {s:?} for {r:?}"));
            }
            if new.occluded(r) != new_scalar.occluded(r) {
                return Err(format!("any-hit differs between the node tests for {r:?}"));
            }
            // Brute force (slow) only decides disagreements; tests/accel.rs checks the new
            // traversal against it on every ray.
            let old_wrong_any = new.occluded(r) != old.occluded(r);
            if old_wrong_any && new.occluded(r) != occluded_brute_force(scene, r) {
                return Err(format!("any-hit: new {}, old {}, brute force disagrees with new for {r:?}", new.occluded(r), old.occluded(r)));
            }
            if a.is_some() != b.is_some() {
                // Only acceptable where the old traversal is the one that is wrong.
                let w = intersect_brute_force(scene, r);
                if a.map(|h| h.t.to_bits()) != w.map(|h| h.t.to_bits()) {
                    return Err(format!("new {a:?}, old {b:?}, brute force {w:?} for {r:?}"));
                }
                return Ok(tally((a.is_some(), false, true)));
            }
            match (a, b) {
                (None, None) => Ok(tally((false, false, old_wrong_any))),
                (Some(x), Some(y)) => {
                    if x.t.to_bits() != y.t.to_bits() {
                        return Err(format!("t bits differ: new {x:?} old {y:?} ray {r:?}"));
                    }
                    if x.triangle == y.triangle {
                        if (x.u.to_bits(), x.v.to_bits()) != (y.u.to_bits(), y.v.to_bits()) {
                            return Err(format!("barycentrics differ: new {x:?} old {y:?}"));
                        }
                        return Ok(tally((true, false, old_wrong_any)));
                    }
                    tie_is_real(scene, r, &x).map(|_| tally((true, true, old_wrong_any)))
                }
                _ => unreachable!("hit/miss mismatch handled above"),
            }
        })
        .collect();
    let errors: Vec<&String> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(errors.is_empty(), "{} of {} rays disagree; first: {}", errors.len(), rays.len(), errors[0]);
    let mut t = Tally { rays: rays.len(), ..Default::default() };
    for (hit, tie, old_wrong, collapse_tie) in results.into_iter().flatten() {
        t.hits += hit as usize;
        t.ties += tie as usize;
        t.old_wrong += old_wrong as usize;
        t.collapse_ties += collapse_tie as usize;
    }
    t
}

/// The new traversal's triangle, tested alone, is hit at the same t (so it is a genuine tie).
fn tie_is_real(scene: &Scene, r: &Ray, h: &Hit) -> Result<(), String> {
    let single = Scene { triangles: scene.triangles.triangle(h.triangle as usize).into_iter().collect(), ..scene.clone() };
    match intersect_brute_force(&single, r) {
        Some(s) if s.t.to_bits() == h.t.to_bits() => Ok(()),
        s => Err(format!("different triangle without a tie: new {h:?}, its triangle alone {s:?}, ray {r:?}")),
    }
}

#[test]
fn random_soup_same_hits_as_cwbvh() {
    let mut rng = Rng(7);
    let n = 20_000;
    let mut positions = Vec::with_capacity(3 * n);
    let mut faces = Vec::with_capacity(n);
    for i in 0..n {
        let c = rng.vec_in(-1.0, 1.0);
        for _ in 0..3 {
            positions.push(c + rng.vec_in(-0.05, 0.05));
        }
        let b = 3 * i as u32;
        faces.push([b, b + 1, b + 2]);
    }
    let scene = mesh_scene(positions, &faces);
    let mut rays = random_rays(100_000, -1.2, 1.2, &mut rng);
    rays.extend(surface_rays(&scene, 50_000, &mut rng));
    let t = compare(&scene, &rays);
    eprintln!("soup: {t:?}");
    // The inputs must exercise both outcomes (a comparison of misses only proves nothing).
    assert!(t.hits > t.rays / 10 && t.hits < t.rays, "{t:?}");
}

#[test]
fn icosphere_same_hits_as_cwbvh() {
    let mut rng = Rng(8);
    let (positions, faces) = icosphere(6, 1.0, Vec3::ZERO);
    let scene = mesh_scene(positions, &faces);
    let mut rays = random_rays(100_000, -0.9, 0.9, &mut rng);
    rays.extend(random_rays(50_000, -3.0, 3.0, &mut rng));
    rays.extend(surface_rays(&scene, 50_000, &mut rng));
    let t = compare(&scene, &rays);
    eprintln!("icosphere: {t:?}");
    assert!(t.hits > t.rays / 2, "{t:?}");
}

#[test]
fn grid_edges_and_vertices_same_hits_as_cwbvh() {
    let mut rng = Rng(9);
    let scene = grid_scene(GRID, GRID);
    let rays = grid_rays(GRID, GRID, 100_000, &mut rng);
    let t = compare(&scene, &rays);
    eprintln!("grid edges/vertices: {t:?}");
    // Nearly every ray hits (targets lie on the grid; a few on the outer boundary).
    assert!(t.hits > t.rays * 9 / 10, "{t:?}");
}

/// The default build (leaf SoA + SIMD pre-test, and the portable path) against brute force on
/// every grid ray: same `t` bits and any-hit answer; another triangle only at a genuine tie
/// (counted: the grid's rays must produce ties, else the test proves nothing about them).
#[test]
fn grid_default_build_matches_brute_force() {
    let mut rng = Rng(10);
    let scene = grid_scene(GRID, GRID);
    let rays = grid_rays(GRID, GRID, 30_000, &mut rng);
    let fast = Accel::build(&scene).unwrap();
    let mut portable = Accel::build(&scene).unwrap();
    portable.force_scalar_node_test();
    let results: Vec<Result<bool, String>> = rays
        .par_iter()
        .map(|r| {
            let want = intersect_brute_force(&scene, r);
            let mut tie = false;
            for (name, a) in [("AVX2", &fast), ("portable", &portable)] {
                let got = a.intersect(r);
                if got.map(|h| h.t.to_bits()) != want.map(|h| h.t.to_bits()) {
                    return Err(format!("{name}: {got:?}, brute force {want:?} for {r:?}"));
                }
                if a.occluded(r) != occluded_brute_force(&scene, r) {
                    return Err(format!("{name}: any-hit differs from brute force for {r:?}"));
                }
                if let (Some(g), Some(w)) = (got, want) {
                    if g.triangle != w.triangle {
                        tie_is_real(&scene, r, &g)?;
                        tie = true;
                    } else if (g.u.to_bits(), g.v.to_bits()) != (w.u.to_bits(), w.v.to_bits()) {
                        return Err(format!("{name}: barycentrics {g:?}, brute force {w:?}"));
                    }
                }
            }
            Ok(tie)
        })
        .collect();
    let errors: Vec<&String> = results.iter().filter_map(|r| r.as_ref().err()).collect();
    assert!(errors.is_empty(), "{} of {} rays disagree; first: {}", errors.len(), rays.len(), errors[0]);
    let ties = results.iter().filter(|r| matches!(r, Ok(true))).count();
    eprintln!("grid, default build vs brute force: {} rays, {ties} ties", rays.len());
    assert!(ties > rays.len() / 20, "{ties} ties in {} rays", rays.len());
}

#[test]
fn cwbvh_traversal_needs_the_kept_tree() {
    let (positions, faces) = icosphere(1, 1.0, Vec3::ZERO);
    let scene = mesh_scene(positions, &faces);
    let mut a = Accel::build(&scene).unwrap();
    let e = a.set_traversal(Traversal::Cwbvh).unwrap_err().to_string();
    assert!(e.contains("traversal") && e.contains("build_for_comparison"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Packets (`Accel::intersect_packet` / `occluded_packet`, src/accel/packet.rs): every lane must
// get what the single-ray query returns for that ray (same hit or miss and `t` bits; the same
// triangle and `u`, `v` bits, or — only where another triangle is hit at exactly that `t`, a
// shared edge or vertex — a triangle that is genuinely hit there; the same any-hit answer), and
// the AVX2 and portable packet code must agree bit for bit, ties included (same visit order).
// Each case also asserts how many rays went through the packet traversal (not the single-ray
// fallback), so that a test cannot pass by never tracing a packet.

/// A pinhole camera at `eye` looking along −z at `w` x `h` pixels (multiples of 8) covering
/// half-angle `half`, in packet order: 8 x 8 tiles, each as eight 4 x 2 pixel groups.
fn camera_packets(eye: Vec3, half: f32, w: usize, h: usize) -> Vec<Ray> {
    let mut out = Vec::with_capacity(w * h);
    for ty in (0..h).step_by(8) {
        for tx in (0..w).step_by(8) {
            for g in 0..8 {
                for l in 0..8 {
                    let (x, y) = (tx + (g % 2) * 4 + l % 4, ty + (g / 2) * 2 + l / 4);
                    let dx = ((x as f32 + 0.5) / w as f32 * 2.0 - 1.0) * half;
                    let dy = (1.0 - (y as f32 + 0.5) / h as f32 * 2.0) * half;
                    out.push(Ray::new(eye, Vec3::new(dx, dy, -1.0).normalize()));
                }
            }
        }
    }
    out
}

/// Shadow rays from every camera hit (in the camera rays' packet order, misses skipped) to a
/// random point of the square light of half-size `light_half` centred at `light`.
fn shadow_packets(scene: &Scene, accel: &Accel, cam: &[Ray], light: Vec3, light_half: f32, rng: &mut Rng) -> Vec<Ray> {
    cam.iter()
        .filter_map(|r| {
            let h = accel.intersect(r)?;
            let t = scene.triangles[h.triangle as usize];
            let p = t.v.map(|i| scene.positions[i as usize]);
            let (x, err) = tiltlens::ray::surface_point(p[0], p[1], p[2], h.u, h.v);
            let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize();
            let to = light + Vec3::new(rng.range_f32(-light_half, light_half), rng.range_f32(-light_half, light_half), 0.0);
            let o = tiltlens::ray::offset_ray_origin(x, err, n, to - x);
            Some(Ray { origin: o, dir: to - o, tmin: 0.0, tmax: 1.0 - 1e-4 })
        })
        .collect()
}

/// Packet answers against single rays on `scene` (AVX2 and portable builds); returns (rays the
/// packet traversal traced, closest-hit ties where another triangle came back).
fn check_packets(scene: &Scene, rays: &[Ray]) -> (usize, usize) {
    let fast = Accel::build(scene).unwrap();
    let mut portable = Accel::build(scene).unwrap();
    portable.force_scalar_node_test();
    let mut traced = [0usize; 2];
    let mut hits = [vec![None; rays.len()], vec![None; rays.len()]];
    let mut occ = [vec![false; rays.len()], vec![false; rays.len()]];
    for (k, a) in [&fast, &portable].into_iter().enumerate() {
        traced[k] = a.intersect_packet(rays, &mut hits[k]).unwrap();
        let t_any = a.occluded_packet(rays, &mut occ[k]).unwrap();
        assert_eq!(t_any, traced[k], "closest-hit and any-hit packets traced different rays");
    }
    assert_eq!(traced[0], traced[1], "AVX2 and portable packet code traced different rays");
    let bits = |h: &Option<Hit>| h.map(|h| (h.t.to_bits(), h.triangle, h.u.to_bits(), h.v.to_bits()));
    let mut ties = 0;
    for (i, r) in rays.iter().enumerate() {
        assert_eq!(bits(&hits[0][i]), bits(&hits[1][i]), "AVX2 and portable packets differ for {r:?}");
        assert_eq!(occ[0][i], occ[1][i], "AVX2 and portable any-hit packets differ for {r:?}");
        let s = fast.intersect(r);
        let p = hits[0][i];
        assert_eq!(p.map(|h| h.t.to_bits()), s.map(|h| h.t.to_bits()), "packet {p:?}, single ray {s:?} for {r:?}");
        if let (Some(p), Some(s)) = (p, s) {
            if p.triangle != s.triangle {
                tie_is_real(scene, r, &p).unwrap();
                ties += 1;
            } else {
                assert_eq!((p.u.to_bits(), p.v.to_bits()), (s.u.to_bits(), s.v.to_bits()), "barycentrics for {r:?}");
            }
        }
        assert_eq!(occ[0][i], fast.occluded(r), "any-hit packet differs from the single ray for {r:?}");
    }
    (traced[0], ties)
}

fn sphere_scene(scale: f32, centre: Vec3) -> Scene {
    let (positions, faces) = icosphere(5, scale, centre);
    mesh_scene(positions, &faces)
}

#[test]
fn packets_camera_and_shadow_rays_match_single_rays() {
    let mut rng = Rng(21);
    let scene = sphere_scene(1.0, Vec3::new(0.0, 0.0, -3.0));
    // 256 x 256 pixels: an 8-pixel tile spans 0.028 in direction, inside the packet limit.
    let cam = camera_packets(Vec3::ZERO, 0.45, 256, 256);
    let (traced, _) = check_packets(&scene, &cam);
    // Every camera packet shares origin and octant per quadrant tile and is coherent.
    assert!(traced > cam.len() * 9 / 10, "{traced} of {} camera rays in packets", cam.len());
    let accel = Accel::build(&scene).unwrap();
    // A small distant light: coherent shadow packets (traced as packets) ...
    let shadow = shadow_packets(&scene, &accel, &cam, Vec3::new(0.0, 30.0, -3.0), 0.2, &mut rng);
    let (traced, _) = check_packets(&scene, &shadow);
    assert!(shadow.len() > 1000 && traced > shadow.len() / 2, "{traced} of {} shadow rays in packets", shadow.len());
    // ... a wide near one: spread directions, answered ray by ray (still the same answers).
    let wide = shadow_packets(&scene, &accel, &cam, Vec3::new(0.0, 3.0, -3.0), 3.0, &mut rng);
    let (traced, _) = check_packets(&scene, &wide);
    assert!(traced < wide.len() / 10, "{traced} of {} wide-light shadow rays in packets", wide.len());
}

#[test]
fn packets_random_and_invalid_lanes_match_single_rays() {
    let mut rng = Rng(22);
    let scene = sphere_scene(1.0, Vec3::ZERO);
    // Scattered rays: mostly ray by ray.
    let rays = random_rays(20_000, -1.5, 1.5, &mut rng);
    check_packets(&scene, &rays);
    // Bundles with spread origins and nearly parallel directions (packets, spread-origin bounds).
    let mut bundles = Vec::new();
    for _ in 0..200 {
        let (c, d) = (rng.vec_in(-3.0, 3.0), rng.unit());
        for _ in 0..64 {
            let dir = (d + rng.vec_in(-0.01, 0.01)).normalize();
            let mut r = Ray::new(c + rng.vec_in(-0.05, 0.05), dir);
            if rng.f32() < 0.2 {
                r.tmax = rng.range_f32(0.5, 4.0);
            }
            if rng.f32() < 0.1 {
                r.tmin = rng.range_f32(0.0, 2.0);
            }
            bundles.push(r);
        }
    }
    let (traced, _) = check_packets(&scene, &bundles);
    assert!(traced > bundles.len() / 2, "{traced} of {} bundle rays in packets", bundles.len());
    // Invalid and odd lanes inside camera packets: NaN / infinite origin or direction, zero
    // direction, tmin ≥ tmax, negative tmin, another octant (answered ray by ray), ±0 direction
    // components (traced in the packet: +0 and −0 count as the positive octant, as single rays do).
    let mut cam = camera_packets(Vec3::new(0.0, 0.0, 3.0), 0.4, 256, 256);
    for (i, r) in cam.iter_mut().enumerate() {
        match i % 13 {
            0 => r.origin.x = f32::NAN,
            1 => r.dir.y = f32::INFINITY,
            2 => r.dir = Vec3::ZERO,
            3 => r.tmin = r.tmax,
            4 => (r.tmin, r.tmax) = (2.5, 2.0),
            5 => r.tmin = -1.0,
            6 => r.dir.z = -r.dir.z,
            // Zero components only near the image centre, where they keep the packet coherent.
            7 | 9 if r.dir.x.abs() < 0.02 => r.dir.x = if i % 2 == 0 { 0.0 } else { -0.0 },
            8 | 10 if r.dir.y.abs() < 0.02 => r.dir.y = if i % 2 == 0 { 0.0 } else { -0.0 },
            _ => {}
        }
    }
    let (traced, _) = check_packets(&scene, &cam);
    assert!(traced > cam.len() / 2, "{traced} of {} camera rays in packets", cam.len());
}

#[test]
fn packets_tiny_and_huge_scenes_match_single_rays() {
    for scale in [1e-3f32, 1e6] {
        let scene = sphere_scene(scale, Vec3::new(0.0, 0.0, -3.0 * scale));
        let cam = camera_packets(Vec3::ZERO, 0.45, 256, 256);
        let (traced, _) = check_packets(&scene, &cam);
        assert!(traced > cam.len() * 9 / 10, "scale {scale}: {traced} of {} in packets", cam.len());
    }
}

#[test]
fn packets_grid_edges_and_vertices_match_single_rays() {
    let scene = grid_scene(GRID, GRID);
    // Packets from points above the grid aimed exactly at 8 x 8 blocks of grid vertices, edge
    // midpoints and quad centres (multiples of 0.5): ties on nearly every ray.
    let mut rng = Rng(23);
    let mut rays = Vec::new();
    for _ in 0..300 {
        let (bx, by) = ((rng.next_u64() % 120) as f32 * 0.5, (rng.next_u64() % 120) as f32 * 0.5);
        // Beside the block (one octant) and high enough that the block's 4-unit span stays inside
        // the packet's direction limit.
        let eye = Vec3::new(bx - rng.range_f32(0.5, 6.0), by - rng.range_f32(0.5, 6.0), rng.range_f32(100.0, 200.0));
        for g in 0..8 {
            for l in 0..8 {
                let (x, y) = ((g % 2) * 4 + l % 4, (g / 2) * 2 + l / 4);
                let target = Vec3::new(bx + x as f32 * 0.5, by + y as f32 * 0.5, 0.0);
                rays.push(Ray::new(eye, target - eye));
            }
        }
    }
    let (traced, ties) = check_packets(&scene, &rays);
    // Rays whose hit lies exactly on an edge or vertex (u = 0, v = 0 or u + v = 1): two to six
    // triangles are hit at that t, so the returned one depends on the visit order.
    let a = Accel::build(&scene).unwrap();
    let on_edges = rays.iter().filter_map(|r| a.intersect(r)).filter(|h| h.u == 0.0 || h.v == 0.0 || h.u + h.v == 1.0).count();
    eprintln!("grid packets: {} rays, {traced} in packets, {on_edges} hit an edge or vertex, {ties} got another triangle", rays.len());
    assert!(traced > rays.len() * 9 / 10, "{traced} of {} grid rays in packets", rays.len());
    assert!(on_edges > rays.len() / 2, "{on_edges} edge/vertex hits of {} rays", rays.len());
}

#[test]
fn packets_refuse_mismatched_lengths() {
    let scene = sphere_scene(1.0, Vec3::ZERO);
    let a = Accel::build(&scene).unwrap();
    let rays = camera_packets(Vec3::new(0.0, 0.0, 3.0), 0.4, 8, 8);
    let mut hits = vec![None; 63];
    let e = a.intersect_packet(&rays, &mut hits).unwrap_err().to_string();
    assert!(e.contains("hits"), "{e}");
    let mut occ = vec![false; 65];
    assert!(a.occluded_packet(&rays, &mut occ).is_err());
    // An empty scene and no rays.
    let empty = Accel::build(&Scene::default()).unwrap();
    let mut hits = vec![Some(Hit { t: 1.0, triangle: 0, u: 0.0, v: 0.0 }); 64];
    assert_eq!(empty.intersect_packet(&rays, &mut hits).unwrap(), 0);
    assert!(hits.iter().all(|h| h.is_none()));
    assert_eq!(a.intersect_packet(&[], &mut []).unwrap(), 0);
}
