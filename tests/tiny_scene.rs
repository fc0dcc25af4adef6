//! Scenes of at most 16 triangles are answered without the tree (`src/accel/tiny.rs`: every
//! triangle in one eight-lane test, the exact scalar test on the candidates, the tree walk at an
//! exact tie). The answer must be the tree walk's bit for bit: the same hit or miss, triangle,
//! `t`, `u`, `v` bits, and the same any-hit answer, on random rays, rays leaving the surfaces,
//! and rays aimed exactly at shared edges and vertices (where two to six triangles tie and the
//! walk's visiting order decides). Also: the path is taken where it should be (AVX2 CPUs, ≤ 16
//! triangles) and not above that size, and the ties really happen (so the fallback is exercised).

use glam::Vec3;
mod common;

use common::rays::{grid_rays, grid_scene, mesh_scene, random_rays, surface_rays};
use common::Rng;
use tiltlens::accel::{intersect_brute_force, Accel, Hit, Ray};
use tiltlens::scene::Scene;

fn bits(h: Option<Hit>) -> Option<(u32, u32, u32, u32)> {
    h.map(|h| (h.t.to_bits(), h.triangle, h.u.to_bits(), h.v.to_bits()))
}

/// Same answers from the all-triangles test and the tree walk; returns (rays hit, ties seen).
fn compare(scene: &Scene, rays: &[Ray]) -> (usize, usize) {
    let fast = Accel::build(scene).unwrap();
    let mut walk = Accel::build(scene).unwrap();
    walk.disable_tiny_path();
    assert!(!walk.uses_tiny_path());
    let avx2 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    assert_eq!(fast.uses_tiny_path(), avx2 && scene.triangles.len() <= 16, "{} triangles", scene.triangles.len());
    // One-triangle scenes, to tell a tie (another triangle hit at exactly the same t).
    let singles: Vec<Scene> = (0..scene.triangles.len())
        .map(|i| {
            let mut one = scene.clone();
            one.triangles = [scene.triangles.triangle(i).unwrap()].into_iter().collect();
            one
        })
        .collect();
    let (mut hits, mut ties) = (0, 0);
    for (k, r) in rays.iter().enumerate() {
        let (a, b) = (fast.intersect(r), walk.intersect(r));
        assert_eq!(bits(a), bits(b), "ray {k} {r:?}");
        assert_eq!(fast.occluded(r), walk.occluded(r), "any hit, ray {k} {r:?}");
        if let Some(h) = a {
            hits += 1;
            // A tie: another triangle is hit at exactly this t (brute force tests them all).
            let others = (singles.iter().enumerate())
                .filter(|&(i, _)| i as u32 != h.triangle)
                .any(|(_, one)| intersect_brute_force(one, r).is_some_and(|o| o.t == h.t));
            ties += others as usize;
        }
    }
    (hits, ties)
}


#[test]
fn grids_with_shared_edges_match_the_tree_walk() {
    let mut rng = Rng::new(7);
    let mut ties = 0;
    // 2, 4, 8, 12 and 16 triangles; the 4 x 4 grid (32) takes the tree walk.
    for (w, h) in [(1, 1), (2, 1), (2, 2), (3, 2), (4, 2), (4, 4)] {
        let scene = grid_scene(w, h);
        let rays = grid_rays(w, h, 4000, &mut rng);
        let (hit, tie) = compare(&scene, &rays);
        assert!(hit > 2000, "{w} x {h}: {hit} hits");
        ties += tie;
    }
    // The edge and vertex rays do tie (so the fallback to the walk is exercised).
    assert!(ties > 1000, "{ties} ties");
}

#[test]
fn random_soups_match_the_tree_walk() {
    let mut rng = Rng::new(11);
    for n in [1usize, 3, 6, 7, 8, 9, 15, 16, 17] {
        let mut positions = Vec::new();
        let mut faces = Vec::new();
        for i in 0..n as u32 {
            let c = Vec3::new(rng.range_f32(-1.0, 1.0), rng.range_f32(-1.0, 1.0), rng.range_f32(-1.0, 1.0));
            for _ in 0..3 {
                positions.push(c + Vec3::new(rng.range_f32(-0.6, 0.6), rng.range_f32(-0.6, 0.6), rng.range_f32(-0.6, 0.6)));
            }
            faces.push([3 * i, 3 * i + 1, 3 * i + 2]);
        }
        let scene = mesh_scene(positions, &faces);
        let mut rays = random_rays(2000, -2.0, 2.0, &mut rng);
        rays.extend(surface_rays(&scene, 1000, &mut rng));
        // Aimed at random points of random triangles from random origins: mostly hits.
        rays.extend((0..2000).map(|_| {
            let tgt = surface_rays(&scene, 1, &mut rng)[0].origin;
            let o = rng.vec_in(-3.0, 3.0);
            Ray::new(o, tgt - o)
        }));
        let (hit, _) = compare(&scene, &rays);
        assert!(hit > 1500, "{n} triangles: {hit} hits");
    }
}

#[test]
fn bundled_card_scene_takes_the_tiny_path() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cards/cards.toml");
    let scene = tiltlens::scene::description::load_scene_file(std::path::Path::new(path)).unwrap().scene;
    assert!(scene.triangles.len() <= 16, "{} triangles", scene.triangles.len());
    let mut rng = Rng::new(3);
    // Rays from the camera's side towards the cards (they lie around z = -800 … -1200 mm).
    let rays: Vec<Ray> = (0..5000)
        .map(|_| {
            let target = Vec3::new(rng.range_f32(-110.0, 110.0), rng.range_f32(-50.0, 50.0), rng.range_f32(-1300.0, -700.0));
            let origin = Vec3::new(rng.range_f32(-5.0, 5.0), rng.range_f32(-5.0, 5.0), 0.0);
            Ray::new(origin, target - origin)
        })
        .collect();
    let (hit, _) = compare(&scene, &rays);
    assert!(hit > 500, "{hit} hits");
}
