//! Sample warps and the Monte Carlo helpers that the camera, the lights and the BSDFs share
//! (one home for each, in the spirit of pbrt-v4's `util/sampling.h`, §A.5 and §2.4):
//! the concentric disk map (Shirley & Chiu 1997), cosine-weighted hemisphere directions
//! (Malley's method), uniform sphere directions, the power heuristic of multiple importance
//! sampling (Veach & Guibas 1995, β = 2) and an orthonormal basis around a normal (Duff et al.
//! 2017, "Building an Orthonormal Basis, Revisited").
//!
//! Precision: the camera and optics work in f64, shading in f32, so the disk map and the
//! quarter-range sine/cosine exist in both; everything else is f32 (shading only). Sample
//! inputs are in [0, 1).
//!
//! Exactly one variant is not the fast polynomial: [`cosine_hemisphere_local_libm`], the
//! diffuse lobe of the glTF BRDF, evaluates its angle with libm. It is kept as it was so that
//! glTF renders stay byte-identical across the issue-10 refactor; switching it to
//! [`cosine_hemisphere_local`] changes those images' bits (not their expectation).

use crate::camera::lanes::F64Lanes;
use glam::Vec3;
use std::f32::consts::PI;

/// (sin x, cos x) for |x| ≤ π/4 (all [`concentric_disk`] needs) by Taylor polynomials through
/// x¹⁵ and x¹⁶: the first omitted terms, x¹⁷/17! ≤ 4.6e-17 and x¹⁸/18! ≤ 2.0e-18 at π/4, are
/// below half an ulp of the results. Evaluated in powers x², x⁴, x⁸ (Estrin's scheme) for a
/// short dependency chain; libm's sincos was a sizeable part of the per-ray camera cost.
/// (Plain multiply-add: `mul_add` without a guaranteed FMA unit is a libm call.)
/// Generic over [`F64Lanes`]: the camera's batch of four evaluates it lane-wise (the same
/// operations per lane, so the scalar bits).
#[inline(always)]
pub(crate) fn sin_cos_quarter<L: F64Lanes>(x: L) -> (L, L) {
    // 1/n! with alternating signs.
    const S1: f64 = -1.0 / 6.0;
    const S2: f64 = 1.0 / 120.0;
    const S3: f64 = -1.0 / 5040.0;
    const S4: f64 = 1.0 / 362_880.0;
    const S5: f64 = -1.0 / 39_916_800.0;
    const S6: f64 = 1.0 / 6_227_020_800.0;
    const S7: f64 = -1.0 / 1_307_674_368_000.0;
    const C1: f64 = -1.0 / 2.0;
    const C2: f64 = 1.0 / 24.0;
    const C3: f64 = -1.0 / 720.0;
    const C4: f64 = 1.0 / 40_320.0;
    const C5: f64 = -1.0 / 3_628_800.0;
    const C6: f64 = 1.0 / 479_001_600.0;
    const C7: f64 = -1.0 / 87_178_291_200.0;
    const C8: f64 = 1.0 / 20_922_789_888_000.0;
    let k = L::splat;
    let x2 = x.mul(x);
    let x4 = x2.mul(x2);
    let x8 = x4.mul(x4);
    // p(a, b) = a + b·x²; the scalar form was
    // s = (1 + S1 x²) + x⁴ (S2 + S3 x²) + x⁸ ((S4 + S5 x²) + x⁴ (S6 + S7 x²)),
    // c = (1 + C1 x²) + x⁴ (C2 + C3 x²) + x⁸ ((C4 + C5 x²) + x⁴ (C6 + C7 x²) + x⁸ C8), left to right.
    let p = |a: f64, b: f64| k(a).add(k(b).mul(x2));
    let s = p(1.0, S1).add(x4.mul(p(S2, S3))).add(x8.mul(p(S4, S5).add(x4.mul(p(S6, S7)))));
    let c = p(1.0, C1).add(x4.mul(p(C2, C3))).add(x8.mul(p(C4, C5).add(x4.mul(p(C6, C7))).add(x8.mul(k(C8)))));
    (s.mul(x), c)
}

/// (sin x, cos x) for |x| ≤ π/4 in f32 by Taylor polynomials through x⁹ and x¹⁰: the first
/// omitted terms, x¹¹/11! ≤ 1.8e-9 and x¹²/12! ≤ 1.1e-10, are far below f32 rounding (6e-8).
/// Cheaper than libm's sincosf in the per-bounce direction sampling.
#[inline]
pub(crate) fn sin_cos_quarter_f32(x: f32) -> (f32, f32) {
    let x2 = x * x;
    let s = x * (1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362_880.0)))));
    let c = 1.0 + x2 * (-0.5 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40_320.0 + x2 * (-1.0 / 3_628_800.0)))));
    (s, c)
}

/// Shirley–Chiu concentric map of [0, 1)² onto the unit disk (area preserving, so stratified
/// pupil samples stay stratified), with the angle reduced to |x| ≤ π/4 where
/// [`sin_cos_quarter`] is exact to f64 rounding.
// Always inlined: the wave-optics camera calls it too, where the compiler had left it a call.
///
/// Generic over [`F64Lanes`] (one `f64`, or the camera's batch of four lanes): the branches are
/// selections, each lane getting the operations the scalar branch it takes would do.
#[inline(always)]
pub fn concentric_disk<L: F64Lanes>(u: L, v: L) -> (L, L) {
    let k = L::splat;
    let a = k(2.0).mul(u).sub(k(1.0));
    let b = k(2.0).mul(v).sub(k(1.0));
    let centre = L::and(a.eq(k(0.0)), b.eq(k(0.0)));
    // |a| > |b|: angle (π/4)(b/a), point (a cos, a sin); else (π/4)(a/b) and, as
    // cos(π/2 − x) = sin x, sin(π/2 − x) = cos x, the point (b sin, b cos).
    let wide = a.abs().gt(b.abs());
    let (s, c) = sin_cos_quarter(k(std::f64::consts::FRAC_PI_4).mul(L::select(wide, b, a).div(L::select(wide, a, b))));
    let x = L::select(wide, a.mul(c), b.mul(s));
    let y = L::select(wide, a.mul(s), b.mul(c));
    (L::select(centre, k(0.0), x), L::select(centre, k(0.0), y))
}

/// The concentric map in f32 (shading), same construction as [`concentric_disk`].
#[inline]
pub(crate) fn concentric_disk_f32(u: (f32, f32)) -> (f32, f32) {
    let (ox, oy) = (2.0 * u.0 - 1.0, 2.0 * u.1 - 1.0);
    if ox == 0.0 && oy == 0.0 {
        (0.0, 0.0)
    } else if ox.abs() > oy.abs() {
        let (s, c) = sin_cos_quarter_f32(PI / 4.0 * (oy / ox));
        (ox * c, ox * s)
    } else {
        // θ = π/2 − x: cos θ = sin x, sin θ = cos x.
        let (s, c) = sin_cos_quarter_f32(PI / 4.0 * (ox / oy));
        (oy * s, oy * c)
    }
}

/// Cosine-weighted direction about +z (Malley's method: lift the concentric disk sample onto
/// the hemisphere; density cos θ/π).
#[inline]
// The fast form the libm variant below would switch to (module doc); only unit tests call it now.
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn cosine_hemisphere_local(u: (f32, f32)) -> Vec3 {
    let (dx, dy) = concentric_disk_f32(u);
    Vec3::new(dx, dy, (1.0 - dx * dx - dy * dy).max(0.0).sqrt())
}

/// Cosine-weighted direction about unit `n` (world frame, basis of [`basis`]).
#[inline]
pub(crate) fn cosine_hemisphere(n: Vec3, u: (f32, f32)) -> Vec3 {
    let (dx, dy) = concentric_disk_f32(u);
    let z = (1.0 - dx * dx - dy * dy).max(0.0).sqrt();
    let (t, b) = basis(n);
    (dx * t + dy * b + z * n).normalize_or_zero()
}

/// [`cosine_hemisphere_local`] with the angle evaluated by libm (see the module doc: kept
/// bit-for-bit for the glTF BRDF's diffuse lobe).
pub(crate) fn cosine_hemisphere_local_libm(u: (f32, f32)) -> Vec3 {
    let (ox, oy) = (2.0 * u.0 - 1.0, 2.0 * u.1 - 1.0);
    let (dx, dy) = if ox == 0.0 && oy == 0.0 {
        (0.0, 0.0)
    } else if ox.abs() > oy.abs() {
        let a = PI / 4.0 * (oy / ox);
        (ox * a.cos(), ox * a.sin())
    } else {
        let a = PI / 2.0 - PI / 4.0 * (ox / oy);
        (oy * a.cos(), oy * a.sin())
    };
    Vec3::new(dx, dy, (1.0 - dx * dx - dy * dy).max(0.0).sqrt())
}

/// Uniform direction on the unit sphere (density 1/4π).
#[inline]
pub(crate) fn uniform_sphere(u: (f32, f32)) -> Vec3 {
    let z = 1.0 - 2.0 * u.0;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = 2.0 * PI * u.1;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

/// Power heuristic (β = 2) weight of strategy `a` against `b` (densities of the same sample);
/// an infinite `a` wins, non-finite sums and 0/0 give 0.
#[inline]
pub(crate) fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 && (a2 + b2).is_finite() {
        a2 / (a2 + b2)
    } else if a.is_infinite() {
        1.0
    } else {
        0.0
    }
}

/// Two unit vectors (t, b) completing unit `n` to a right-handed orthonormal basis, t × b = n
/// (Duff et al. 2017, branch-free, continuous except at n.z = 0's sign flip).
#[inline]
pub(crate) fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1.0f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x), Vec3::new(b, sign + n.y * n.y * a, -n.y))
}

/// Coordinates of `w` in the frame (t, b, n).
#[inline]
pub(crate) fn to_local(t: Vec3, b: Vec3, n: Vec3, w: Vec3) -> Vec3 {
    Vec3::new(w.dot(t), w.dot(b), w.dot(n))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The f64 polynomial agrees with libm's sin/cos to a few ulp over the reduced range.
    #[test]
    fn sin_cos_polynomial_matches_libm() {
        let n = 10_000;
        for i in 0..=n {
            let x = std::f64::consts::FRAC_PI_4 * (2.0 * i as f64 / n as f64 - 1.0);
            let (s, c) = sin_cos_quarter(x);
            assert!((s - x.sin()).abs() <= 4.0 * f64::EPSILON * x.sin().abs().max(1e-300), "sin({x})");
            assert!((c - x.cos()).abs() <= 4.0 * f64::EPSILON, "cos({x})");
        }
    }

    /// The f32 polynomial agrees with libm's sinf/cosf to a few f32 ulp on the reduced range.
    #[test]
    fn sin_cos_polynomial_f32_matches_libm() {
        for i in 0..=10_000 {
            let x = PI / 4.0 * (i as f32 / 5000.0 - 1.0);
            let (s, c) = sin_cos_quarter_f32(x);
            assert!((s - x.sin()).abs() <= 4.0 * f32::EPSILON * x.sin().abs().max(1e-30), "sin({x})");
            assert!((c - x.cos()).abs() <= 4.0 * f32::EPSILON, "cos({x})");
        }
    }

    /// Area preserving: the Jacobian determinant of (u, v) → disk is π everywhere (disk area /
    /// square area), by central differences at points off the map's seams (the diagonals and
    /// the centre). h = 1e-6: truncation O(h²) ≈ 1e-12, rounding ≈ ε/h ≈ 2e-10, so 1e-7 holds
    /// with a wide margin and still fails for any map that is off by a part in 10⁷.
    #[test]
    fn concentric_disk_preserves_area() {
        let h = 1e-6;
        let mut checked = 0;
        for i in 0..40 {
            for j in 0..40 {
                let (u, v) = ((i as f64 + 0.37) / 40.0, (j as f64 + 0.61) / 40.0);
                let (a, b) = (2.0 * u - 1.0, 2.0 * v - 1.0);
                if (a.abs() - b.abs()).abs() < 10.0 * h || a.abs() + b.abs() < 10.0 * h {
                    continue;
                }
                let d = |du: f64, dv: f64| concentric_disk(u + du, v + dv);
                let (xu1, yu1) = d(h, 0.0);
                let (xu0, yu0) = d(-h, 0.0);
                let (xv1, yv1) = d(0.0, h);
                let (xv0, yv0) = d(0.0, -h);
                let j = ((xu1 - xu0) * (yv1 - yv0) - (xv1 - xv0) * (yu1 - yu0)) / (4.0 * h * h);
                assert!((j.abs() - std::f64::consts::PI).abs() < 1e-7, "|J| at ({u}, {v}) = {j}");
                checked += 1;
            }
        }
        assert!(checked > 1500);
    }

    /// The map lands on the unit disk and the f32 variant is the f64 map to f32 rounding
    /// (a few ulp of the unit radius).
    #[test]
    fn concentric_disk_f32_matches_f64() {
        for i in 0..200 {
            for j in 0..200 {
                let (u, v) = (i as f32 / 200.0, j as f32 / 200.0);
                let (x, y) = concentric_disk(u as f64, v as f64);
                assert!(x * x + y * y <= 1.0 + 1e-12);
                let (xf, yf) = concentric_disk_f32((u, v));
                assert!((xf as f64 - x).abs() < 4.0 * f32::EPSILON as f64 && (yf as f64 - y).abs() < 4.0 * f32::EPSILON as f64, "({u}, {v})");
            }
        }
    }

    /// Right-handed orthonormal frames for normals all over the sphere, including the poles and
    /// the z = 0 seam; 1e-6 = a few f32 ulp of unit lengths.
    #[test]
    fn basis_is_orthonormal() {
        let mut normals = vec![Vec3::Z, -Vec3::Z, Vec3::X, -Vec3::Y, Vec3::new(0.6, 0.8, 0.0), Vec3::new(0.0, 0.6, -0.8)];
        for i in 0..50 {
            for j in 0..50 {
                normals.push(uniform_sphere(((i as f32 + 0.5) / 50.0, (j as f32 + 0.5) / 50.0)));
            }
        }
        for n in normals {
            let n = n.normalize();
            let (t, b) = basis(n);
            for (x, what) in [(t.length() - 1.0, "|t|"), (b.length() - 1.0, "|b|"), (t.dot(b), "t·b"), (t.dot(n), "t·n"), (b.dot(n), "b·n")] {
                assert!(x.abs() < 1e-6, "{what} = {x} for n = {n}");
            }
            assert!((t.cross(b) - n).length() < 1e-6, "t × b ≠ n for {n}");
        }
    }

    /// Cosine-weighted directions: unit, upper hemisphere, and E[cos θ] = ∫cos²θ/π dω = 2/3 by
    /// a 400 x 400 midpoint grid (grid error ~1e-5, measured; bound 1e-4). Uniform sphere:
    /// unit, E[z] = 0, E[z²] = 1/3 on the same grid.
    #[test]
    fn hemisphere_and_sphere_moments() {
        let n = 400;
        let (mut cos_sum, mut z_sum, mut z2_sum) = (0.0f64, 0.0f64, 0.0f64);
        for i in 0..n {
            for j in 0..n {
                let u = ((i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32);
                let w = cosine_hemisphere_local(u);
                assert!((w.length() - 1.0).abs() < 1e-5 && w.z >= 0.0);
                cos_sum += w.z as f64;
                let s = uniform_sphere(u);
                assert!((s.length() - 1.0).abs() < 1e-5);
                z_sum += s.z as f64;
                z2_sum += (s.z * s.z) as f64;
            }
        }
        let m = (n * n) as f64;
        assert!((cos_sum / m - 2.0 / 3.0).abs() < 1e-4, "E[cos] = {}", cos_sum / m);
        assert!((z_sum / m).abs() < 1e-4 && (z2_sum / m - 1.0 / 3.0).abs() < 1e-4);
        // The world-frame variant is the local one rotated into basis(n).
        let n3 = Vec3::new(0.3, -0.5, 0.81).normalize();
        let (t, b) = basis(n3);
        let u = (0.2, 0.7);
        let l = cosine_hemisphere_local(u);
        assert!((cosine_hemisphere(n3, u) - (l.x * t + l.y * b + l.z * n3)).length() < 1e-6);
        // The libm variant is the same map to f32 rounding.
        assert!((cosine_hemisphere_local_libm(u) - l).length() < 1e-6);
    }

    /// The two power-heuristic weights of one sample sum to 1; a delta (infinite) density wins.
    #[test]
    fn power_heuristic_weights() {
        for (a, b) in [(1.0f32, 1.0), (0.3, 2.0), (1e-3, 1e3), (5.0, 0.0)] {
            assert!((power_heuristic(a, b) + power_heuristic(b, a) - 1.0).abs() < 1e-6, "{a} {b}");
        }
        assert_eq!(power_heuristic(2.0, 2.0), 0.5);
        assert_eq!(power_heuristic(f32::INFINITY, 1.0), 1.0);
        assert_eq!(power_heuristic(0.0, 0.0), 0.0);
    }
}
