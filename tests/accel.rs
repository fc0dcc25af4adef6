//! BVH correctness against brute force, and robust ray spawning at scene scales 1e-3 … 1e7 mm.
//!
//! The reference is `intersect_brute_force` (every triangle, same triangle test), so closest
//! hits must agree exactly: same `t`; the same triangle unless another triangle is hit at the
//! identical `t` (a shared edge or vertex).

use glam::{Vec2, Vec3};
use rayon::prelude::*;
mod common;

use common::mesh::icosphere;
use common::rays::{mesh_scene, random_rays, surface_rays};
use common::Rng;
use tiltlens::accel::{intersect_brute_force, occluded_brute_force, Accel, Hit, Ray};
use tiltlens::ray::{offset_ray_origin, surface_point};
use tiltlens::scene::Scene;

fn soup(n: usize, size: f32, rng: &mut Rng) -> Scene {
    let mut positions = Vec::with_capacity(3 * n);
    let mut faces = Vec::with_capacity(n);
    for i in 0..n {
        let c = rng.vec_in(-1.0, 1.0);
        for _ in 0..3 {
            positions.push(c + rng.vec_in(-size, size));
        }
        let b = 3 * i as u32;
        faces.push([b, b + 1, b + 2]);
    }
    mesh_scene(positions, &faces)
}

fn same_hit(scene: &Scene, ray: &Ray, got: Option<Hit>, want: Option<Hit>) -> Result<(), String> {
    match (got, want) {
        (None, None) => Ok(()),
        (Some(g), Some(w)) => {
            if g.t != w.t {
                return Err(format!("t differs: bvh {g:?} brute {w:?} ray {ray:?}"));
            }
            if g.triangle != w.triangle {
                // Allowed only if the BVH's triangle is itself hit at exactly this t.
                let single = Scene { triangles: scene.triangles.triangle(g.triangle as usize).into_iter().collect(), ..scene.clone() };
                let h = intersect_brute_force(&single, ray);
                if h.map(|h| h.t) != Some(g.t) {
                    return Err(format!("triangle differs: bvh {g:?} brute {w:?}"));
                }
            }
            Ok(())
        }
        (g, w) => Err(format!("hit/miss differs: bvh {g:?} brute {w:?} ray {ray:?}")),
    }
}

/// Compare closest hit and any-hit with brute force for every ray (in parallel).
fn check_rays(scene: &Scene, accel: &Accel, rays: &[Ray]) -> (usize, usize) {
    let errors: Vec<String> = rays
        .par_iter()
        .filter_map(|r| {
            let got = accel.intersect(r);
            let want = intersect_brute_force(scene, r);
            if let Err(e) = same_hit(scene, r, got, want) {
                return Some(e);
            }
            if accel.occluded(r) != occluded_brute_force(scene, r) {
                return Some(format!("occluded differs for {r:?}"));
            }
            None
        })
        .collect();
    assert!(errors.is_empty(), "{} of {} rays disagree; first: {}", errors.len(), rays.len(), errors[0]);
    let hits = rays.par_iter().filter(|r| accel.intersect(r).is_some()).count();
    (hits, rays.len())
}



#[test]
fn random_soups_match_brute_force() {
    let mut rng = Rng(1);
    for (n, size) in [(2000usize, 0.15f32), (3000, 0.05), (500, 0.8)] {
        let scene = soup(n, size, &mut rng);
        let mut accel = Accel::build(&scene).unwrap();
        let mut rays = random_rays(10_000, -1.5, 1.5, &mut rng);
        rays.extend(surface_rays(&scene, 3_000, &mut rng));
        let (hits, total) = check_rays(&scene, &accel, &rays);
        assert!(hits > total / 10, "too few hits to be a meaningful test: {hits}/{total}");
        // The portable node test must agree too.
        accel.force_scalar_node_test();
        check_rays(&scene, &accel, &rays[..3000]);
    }
}

/// The chunked build's edge: 65 537 triangles make a full chunk of 65 536 and a chunk of one
/// triangle (a BVH2 that is a single leaf), and 200 000 make four chunks (three full, one short);
/// both must build the same tree with 1, 3 and the default number of threads.
#[test]
fn chunked_builds_match_brute_force() {
    let mut rng = Rng(11);
    for (n, size) in [(65_537usize, 0.02f32), (200_000, 0.01)] {
        let scene = soup(n, size, &mut rng);
        let accel = Accel::build(&scene).unwrap();
        let mut rays = random_rays(1_500, -1.5, 1.5, &mut rng);
        rays.extend(surface_rays(&scene, 500, &mut rng));
        let (hits, total) = check_rays(&scene, &accel, &rays);
        assert!(hits > total / 10, "too few hits to be a meaningful test: {hits}/{total}");
        // The build must not depend on rayon's scheduling: one worker thread and three give the
        // same tree (node count, SAH bits) and the same hits (triangle and barycentrics).
        for threads in [1, 3] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let other = pool.install(|| Accel::build(&scene).unwrap());
            assert_eq!(other.node_count(), accel.node_count(), "{threads} threads");
            assert_eq!(other.sah_cost().to_bits(), accel.sah_cost().to_bits(), "{threads} threads");
            for r in &rays {
                assert_eq!(other.intersect(r), accel.intersect(r), "{threads} threads, {r:?}");
            }
        }
    }
}

#[test]
fn icosphere_mesh_matches_brute_force() {
    // 20·4⁶ = 81920 triangles.
    let (pos, faces) = icosphere(6, 1.0, Vec3::new(0.1, -0.2, 0.05));
    assert!(faces.len() >= 50_000);
    let scene = mesh_scene(pos, &faces);
    let accel = Accel::build(&scene).unwrap();
    let mut rng = Rng(7);
    let mut rays = random_rays(8_000, -1.5, 1.5, &mut rng);
    rays.extend(surface_rays(&scene, 4_000, &mut rng));
    let (hits, total) = check_rays(&scene, &accel, &rays);
    assert!(hits > total / 3, "{hits}/{total}");
}

#[test]
fn icosphere_winding_is_outward() {
    let (pos, faces) = icosphere(2, 3.0, Vec3::new(1.0, 2.0, 3.0));
    for f in faces {
        let (a, b, c) = (pos[f[0] as usize], pos[f[1] as usize], pos[f[2] as usize]);
        let n = (b - a).cross(c - a);
        assert!(n.dot((a + b + c) / 3.0 - Vec3::new(1.0, 2.0, 3.0)) > 0.0);
    }
}

#[test]
fn empty_scene_and_bad_input() {
    let accel = Accel::build(&Scene::default()).unwrap();
    let r = Ray::new(Vec3::ZERO, Vec3::X);
    assert!(accel.intersect(&r).is_none());
    assert!(!accel.occluded(&r));

    let bad = mesh_scene(vec![Vec3::ZERO, Vec3::X], &[[0, 1, 2]]);
    let e = Accel::build(&bad).unwrap_err().to_string();
    assert!(e.contains("scene.triangles[0].v"), "{e}");
    let nan = mesh_scene(vec![Vec3::ZERO, Vec3::X, Vec3::new(f32::NAN, 0.0, 0.0)], &[[0, 1, 2]]);
    assert!(Accel::build(&nan).unwrap_err().to_string().contains("scene.positions[2]"));
}

#[test]
fn barycentrics_reproduce_the_hit_point() {
    let scene = mesh_scene(vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(4.0, 0.0, 0.0), Vec3::new(0.0, 2.0, 0.0)], &[[0, 1, 2]]);
    let accel = Accel::build(&scene).unwrap();
    let h = accel.intersect(&Ray::new(Vec3::new(1.0, 0.5, 3.0), Vec3::new(0.0, 0.0, -1.0))).unwrap();
    // Point (1, 0.5) = (1−u−v)·p0 + u·(4,0) + v·(0,2): u = 0.25, v = 0.25; t = 3.
    assert!((h.t - 3.0).abs() < 1e-6 && (h.u - 0.25).abs() < 1e-6 && (h.v - 0.25).abs() < 1e-6, "{h:?}");
    let _ = Vec2::ZERO;
}

/// Hit point, error bound and front normal of a hit.
fn hit_frame(scene: &Scene, h: &Hit) -> (Vec3, Vec3, Vec3) {
    let t = scene.triangles[h.triangle as usize];
    let p = |i: usize| scene.positions[t.v[i] as usize];
    let (pt, err) = surface_point(p(0), p(1), p(2), h.u, h.v);
    (pt, err, (p(1) - p(0)).cross(p(2) - p(0)).normalize())
}

/// Random direction in the hemisphere of `n` (sign +1) or the opposite one (sign −1).
/// `min_cos` keeps rays between the walls from running off their edges.
fn hemi(rng: &mut Rng, n: Vec3, sign: f32, min_cos: f32) -> Vec3 {
    loop {
        let d = rng.unit();
        let c = d.dot(n) * sign;
        if c > min_cos {
            return d;
        }
    }
}

#[test]
fn no_self_intersection_or_leaks_from_1e_minus3_to_1e7_mm() {
    let mut rng = Rng(99);
    let mut scale = 1e-3f32;
    while scale <= 1.0001e7 {
        // Off-origin placement so |p| ≫ triangle size (stresses the error bounds).
        let center = Vec3::new(7.0, -3.0, 2.0) * scale;

        // (a) A closed convex sphere (1280 triangles): rays leaving to the outside must escape,
        // rays leaving to the inside must hit another triangle.
        let (pos, faces) = icosphere(3, scale, center);
        let sphere = mesh_scene(pos, &faces);
        let acc = Accel::build(&sphere).unwrap();
        for _ in 0..2000 {
            let target = center + rng.unit() * 0.5 * scale;
            let o = center + rng.unit() * 3.0 * scale;
            let Some(h) = acc.intersect(&Ray::new(o, (target - o).normalize())) else {
                panic!("scale {scale}: primary ray missed the sphere")
            };
            let (p, err, n) = hit_frame(&sphere, &h);
            let out = hemi(&mut rng, n, 1.0, 1e-4);
            let r_out = Ray::new(offset_ray_origin(p, err, n, out), out);
            assert!(acc.intersect(&r_out).is_none(), "scale {scale}: outgoing ray re-hit the convex sphere: {:?}", acc.intersect(&r_out));
            let inw = hemi(&mut rng, n, -1.0, 1e-4);
            let r_in = Ray::new(offset_ray_origin(p, err, n, inw), inw);
            match acc.intersect(&r_in) {
                Some(h2) => assert_ne!(h2.triangle, h.triangle, "scale {scale}: inward ray self-hit"),
                None => panic!("scale {scale}: inward ray leaked out of a closed sphere"),
            }
        }

        // (b) Two parallel walls 1e-3·scale apart (thin slab): a ray between them must hit the
        // other wall, never pass through it or re-hit its own. Directions keep |cos| > 0.05 to
        // the wall normal, so a ray crosses the gap within 0.02·scale sideways (walls: ±2·scale).
        let g = 1e-3 * scale;
        let w = 2.0 * scale;
        let quad = |z: f32| {
            [Vec3::new(-w, -w, z), Vec3::new(w, -w, z), Vec3::new(w, w, z), Vec3::new(-w, w, z)].map(|v| v + center)
        };
        let mut pos = quad(0.0).to_vec();
        pos.extend(quad(g));
        let walls = mesh_scene(pos, &[[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]]);
        let acc = Accel::build(&walls).unwrap();
        for _ in 0..2000 {
            let xy = Vec3::new(rng.range_f32(-0.5, 0.5), rng.range_f32(-0.5, 0.5), 0.0) * scale;
            let o = center + xy + Vec3::new(0.0, 0.0, 3.0 * scale);
            let d = (center + xy * 0.3 - o).normalize();
            let h = acc.intersect(&Ray::new(o, d)).expect("primary ray missed the upper wall");
            assert!(h.triangle >= 2, "scale {scale}: primary ray passed the upper wall");
            let (p, err, n) = hit_frame(&walls, &h);
            // Downwards through the upper wall: must hit the lower wall.
            let down = hemi(&mut rng, Vec3::Z, -1.0, 0.05);
            let o2 = offset_ray_origin(p, err, n, down);
            assert!((o2 - p).length() < 0.01 * g, "scale {scale}: offset {} too large", (o2 - p).length());
            let h2 = acc.intersect(&Ray::new(o2, down));
            let h2 = match h2 {
                Some(h2) if h2.triangle < 2 => h2,
                other => panic!("scale {scale}: ray from the upper wall downwards hit {other:?}"),
            };
            // Back up from the lower wall: must hit the upper wall (no leak through it).
            let (p3, err3, n3) = hit_frame(&walls, &h2);
            let up = hemi(&mut rng, Vec3::Z, 1.0, 0.05);
            let h3 = acc.intersect(&Ray::new(offset_ray_origin(p3, err3, n3, up), up));
            assert!(matches!(h3, Some(h) if h.triangle >= 2), "scale {scale}: upward ray from the lower wall hit {h3:?}");
            // Downwards from the lower wall and upwards from the upper wall: nothing.
            let down2 = hemi(&mut rng, Vec3::Z, -1.0, 0.05);
            assert!(acc.intersect(&Ray::new(offset_ray_origin(p3, err3, n3, down2), down2)).is_none());
            let up2 = hemi(&mut rng, Vec3::Z, 1.0, 0.05);
            assert!(acc.intersect(&Ray::new(offset_ray_origin(p, err, n, up2), up2)).is_none());
        }
        scale *= 10.0;
    }
}

#[test]
fn next_float_steps_one_ulp() {
    use tiltlens::ray::{next_float_down, next_float_up};
    assert_eq!(next_float_up(1.0), 1.0 + f32::EPSILON);
    assert_eq!(next_float_down(1.0), 1.0 - f32::EPSILON / 2.0);
    assert_eq!(next_float_up(0.0), f32::from_bits(1));
    assert_eq!(next_float_down(0.0), -f32::from_bits(1));
    assert_eq!(next_float_up(-1.0), -(1.0 - f32::EPSILON / 2.0));
}
