//! Shared test scenes and random rays for the BVH tests (tests/accel.rs,
//! tests/traversal_equivalence.rs and tests/tiny_scene.rs trace the same kinds of rays).

use super::Rng;
use glam::Vec3;
use tiltlens::accel::Ray;
use tiltlens::ray::surface_point;
use tiltlens::scene::{Material, Scene, Triangle};

/// A one-material (default diffuse) scene of the given triangles.
pub fn mesh_scene(positions: Vec<Vec3>, faces: &[[u32; 3]]) -> Scene {
    Scene {
        positions,
        triangles: faces.iter().map(|f| Triangle { v: *f, material: 0 }).collect(),
        materials: vec![Material::default()],
        ..Default::default()
    }
}

/// Rays from random points of the box [-lo, hi]³ in random directions, some with finite tmax.
pub fn random_rays(n: usize, lo: f32, hi: f32, rng: &mut Rng) -> Vec<Ray> {
    (0..n)
        .map(|i| {
            let mut r = Ray::new(rng.vec_in(lo, hi), rng.unit());
            if i % 4 == 0 {
                r.tmax = rng.range_f32(0.1, 2.0);
            }
            r
        })
        .collect()
}

/// Rays starting exactly on random surface points (no offset) in random directions.
pub fn surface_rays(scene: &Scene, n: usize, rng: &mut Rng) -> Vec<Ray> {
    (0..n)
        .map(|_| {
            let t = scene.triangles[(rng.next_u64() % scene.triangles.len() as u64) as usize];
            let (mut u, mut v) = (rng.f32(), rng.f32());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let p = |i: usize| scene.positions[t.v[i] as usize];
            let (o, _) = surface_point(p(0), p(1), p(2), u, v);
            Ray::new(o, rng.unit())
        })
        .collect()
}

/// A `w x h` grid of unit quads (two triangles each) in the plane z = 0, integer vertices.
pub fn grid_scene(w: u32, h: u32) -> Scene {
    let mut positions = Vec::new();
    for j in 0..=h {
        for i in 0..=w {
            positions.push(Vec3::new(i as f32, j as f32, 0.0));
        }
    }
    let id = |i: u32, j: u32| j * (w + 1) + i;
    let mut faces = Vec::new();
    for j in 0..h {
        for i in 0..w {
            faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    mesh_scene(positions, &faces)
}

/// Rays from above (and some from below) aimed at the grid's vertices, edge midpoints and quad
/// diagonals' midpoints: every target has exact coordinates (multiples of 0.5).
pub fn grid_rays(w: u32, h: u32, n: usize, rng: &mut Rng) -> Vec<Ray> {
    (0..n)
        .map(|k| {
            let x = (rng.next_u64() % (2 * w as u64 + 1)) as f32 * 0.5;
            let y = (rng.next_u64() % (2 * h as u64 + 1)) as f32 * 0.5;
            let target = Vec3::new(x, y, 0.0);
            let side = if k % 5 == 0 { -1.0 } else { 1.0 };
            // Axis-aligned for a third of them (exact t), oblique otherwise.
            let origin = if k % 3 == 0 {
                target + Vec3::new(0.0, 0.0, side * 10.0)
            } else {
                target + Vec3::new(rng.range_f32(-5.0, 5.0), rng.range_f32(-5.0, 5.0), side * rng.range_f32(1.0, 20.0))
            };
            Ray::new(origin, target - origin)
        })
        .collect()
}
