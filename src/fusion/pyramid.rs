//! Gaussian and Laplacian pyramids and multiresolution blending (Burt & Adelson).
//!
//! P. J. Burt and E. H. Adelson, "The Laplacian pyramid as a compact image code", IEEE Trans.
//! Commun. 31(4), 1983, and "A multiresolution spline with application to image mosaics", ACM
//! Trans. Graph. 2(4), 1983. REDUCE filters with the separable 5-tap binomial kernel
//! [1 4 6 4 1]/16 and keeps every second sample; EXPAND interpolates back with the same kernel
//! (times 2 per axis). Level k of the Laplacian pyramid is G_k − EXPAND(G_{k+1}); the coarsest
//! level is the Gaussian residual, so reconstruction is exact whatever the border rule.
//!
//! Blending: each frame's Laplacian level k is weighted by level k of the Gaussian pyramid of its
//! weight map, so the transition between frames is as wide as the band's wavelength. Fine detail
//! switches within a pixel or two while the low frequencies, where frames differ in brightness
//! rather than sharpness, cross over smoothly: no seam at the boundary of the selection.

use super::focus_measure::reflect;
use rayon::prelude::*;

/// Pixel types a pyramid can hold: luminance/weights (f32) and linear RGB.
pub trait Px: Copy + Send + Sync {
    const ZERO: Self;
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn scale(self, s: f32) -> Self;
}

impl Px for f32 {
    const ZERO: Self = 0.0;
    fn add(self, o: Self) -> Self {
        self + o
    }
    fn sub(self, o: Self) -> Self {
        self - o
    }
    fn scale(self, s: f32) -> Self {
        self * s
    }
}

impl Px for [f32; 3] {
    const ZERO: Self = [0.0; 3];
    fn add(self, o: Self) -> Self {
        [self[0] + o[0], self[1] + o[1], self[2] + o[2]]
    }
    fn sub(self, o: Self) -> Self {
        [self[0] - o[0], self[1] - o[1], self[2] - o[2]]
    }
    fn scale(self, s: f32) -> Self {
        [self[0] * s, self[1] * s, self[2] * s]
    }
}

/// One pyramid level: a row-major plane.
#[derive(Clone, Debug, PartialEq)]
pub struct Level<T> {
    pub width: usize,
    pub height: usize,
    pub data: Vec<T>,
}

const BINOMIAL5: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// Number of levels a `w` x `h` image supports when `requested` are asked for: at least 1, and
/// the coarsest level is at least 1 pixel on its short side (sizes halve, rounding up).
pub(crate) fn usable_levels(w: usize, h: usize, requested: u32) -> usize {
    let mut n = 1;
    let (mut a, mut b) = (w, h);
    while n < requested as usize && a.min(b) > 1 {
        a = a.div_ceil(2);
        b = b.div_ceil(2);
        n += 1;
    }
    n
}

/// REDUCE: binomial low-pass (reflected borders) and 2:1 decimation; size ⌈w/2⌉ x ⌈h/2⌉.
pub fn reduce<T: Px>(l: &Level<T>) -> Level<T> {
    let (w, h) = (l.width, l.height);
    let (w2, h2) = (w.div_ceil(2), h.div_ceil(2));
    // Horizontal pass at the decimated columns.
    let mut tmp = vec![T::ZERO; w2 * h];
    tmp.par_chunks_mut(w2.max(1)).enumerate().for_each(|(y, out)| {
        let row = &l.data[y * w..(y + 1) * w];
        for (x2, o) in out.iter_mut().enumerate() {
            let mut acc = T::ZERO;
            for (k, kv) in BINOMIAL5.iter().enumerate() {
                acc = acc.add(row[reflect(2 * x2 as i64 + k as i64 - 2, w)].scale(*kv));
            }
            *o = acc;
        }
    });
    let mut out = vec![T::ZERO; w2 * h2];
    out.par_chunks_mut(w2.max(1)).enumerate().for_each(|(y2, orow)| {
        for (k, kv) in BINOMIAL5.iter().enumerate() {
            let sy = reflect(2 * y2 as i64 + k as i64 - 2, h);
            for (o, s) in orow.iter_mut().zip(&tmp[sy * w2..(sy + 1) * w2]) {
                *o = o.add(s.scale(*kv));
            }
        }
    });
    Level { width: w2, height: h2, data: out }
}

/// EXPAND along one axis: fine sample i takes coarse samples j with 2j − i ∈ {−2..2}, weights
/// 2·[1 4 6 4 1]/16 (even i: 1/8, 3/4, 1/8; odd i: 1/2, 1/2), coarse index clamped.
#[inline]
fn expand_taps(i: usize, nc: usize) -> ([usize; 3], [f32; 3]) {
    let last = nc as i64 - 1;
    let c = |j: i64| j.clamp(0, last) as usize;
    let i = i as i64;
    if i % 2 == 0 {
        let j = i / 2;
        ([c(j - 1), c(j), c(j + 1)], [0.125, 0.75, 0.125])
    } else {
        let j = (i - 1) / 2;
        ([c(j), c(j + 1), 0], [0.5, 0.5, 0.0])
    }
}

/// EXPAND to `w` x `h` (the size of the finer level).
pub fn expand<T: Px>(l: &Level<T>, w: usize, h: usize) -> Level<T> {
    let (wc, hc) = (l.width, l.height);
    let mut tmp = vec![T::ZERO; w * hc];
    tmp.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, out)| {
        let row = &l.data[y * wc..(y + 1) * wc];
        for (x, o) in out.iter_mut().enumerate() {
            let (j, k) = expand_taps(x, wc);
            *o = row[j[0]].scale(k[0]).add(row[j[1]].scale(k[1])).add(row[j[2]].scale(k[2]));
        }
    });
    let mut out = vec![T::ZERO; w * h];
    out.par_chunks_mut(w.max(1)).enumerate().for_each(|(y, orow)| {
        let (j, k) = expand_taps(y, hc);
        for t in 0..3 {
            if k[t] == 0.0 {
                continue;
            }
            for (o, s) in orow.iter_mut().zip(&tmp[j[t] * w..(j[t] + 1) * w]) {
                *o = o.add(s.scale(k[t]));
            }
        }
    });
    Level { width: w, height: h, data: out }
}

/// Gaussian pyramid with `levels` levels (level 0 = the input).
pub(crate) fn gaussian_pyramid<T: Px>(base: Level<T>, levels: usize) -> Vec<Level<T>> {
    let mut p = vec![base];
    while p.len() < levels.max(1) {
        let next = reduce(p.last().expect("pyramid has a level"));
        p.push(next);
    }
    p
}

/// Laplacian pyramid: band-pass levels followed by the Gaussian residual (same length as the
/// Gaussian pyramid).
pub fn laplacian_pyramid<T: Px>(base: Level<T>, levels: usize) -> Vec<Level<T>> {
    let g = gaussian_pyramid(base, levels);
    let n = g.len();
    let mut out = Vec::with_capacity(n);
    let mut g = g.into_iter();
    let mut fine = g.next().expect("pyramid has a level");
    for coarse in g {
        // G_k − EXPAND(G_{k+1}) written over G_k (no new plane per level).
        let up = expand(&coarse, fine.width, fine.height);
        fine.data.par_iter_mut().zip(&up.data).for_each(|(a, b)| *a = a.sub(*b));
        out.push(fine);
        fine = coarse;
    }
    out.push(fine);
    out
}

/// Collapse a Laplacian pyramid back into an image.
pub fn reconstruct<T: Px>(lap: &[Level<T>]) -> Level<T> {
    let mut cur = lap.last().expect("non-empty pyramid").clone();
    for l in lap.iter().rev().skip(1) {
        let mut up = expand(&cur, l.width, l.height);
        // l + EXPAND(cur), summed into the expanded plane.
        up.data.par_iter_mut().zip(&l.data).for_each(|(u, a)| *u = a.add(*u));
        cur = up;
    }
    cur
}

/// Multiresolution blend of `frames` (each `w` x `h`) with per-frame weight maps: the blended
/// Laplacian level k is Σ_f Gauss_k(weight_f) · Lap_k(frame_f) / Σ_f Gauss_k(weight_f).
/// Frames are processed one at a time, so memory is two pyramids plus one frame's.
pub fn blend<T: Px>(frames: &[&[T]], weights: &[&[f32]], w: usize, h: usize, levels: usize) -> Vec<T> {
    blend_owned(frames.iter().zip(weights).map(|(f, wt)| (f.to_vec(), wt.to_vec())), w, h, levels)
}

/// [`blend`] of (frame, weight map) pairs handed over one at a time and consumed: no copy of
/// each plane, and only one frame's planes alive at once however they are produced.
pub(crate) fn blend_owned<T: Px>(stack: impl Iterator<Item = (Vec<T>, Vec<f32>)>, w: usize, h: usize, levels: usize) -> Vec<T> {
    let mut num: Vec<Level<T>> = Vec::new();
    let mut den: Vec<Level<f32>> = Vec::new();
    for (f, wt) in stack {
        let lap = laplacian_pyramid(Level { width: w, height: h, data: f }, levels);
        let gw = gaussian_pyramid(Level { width: w, height: h, data: wt }, levels);
        if num.is_empty() {
            num = lap.iter().map(|l| Level { width: l.width, height: l.height, data: vec![T::ZERO; l.data.len()] }).collect();
            den = gw.iter().map(|l| Level { width: l.width, height: l.height, data: vec![0.0; l.data.len()] }).collect();
        }
        for k in 0..lap.len() {
            num[k].data.par_iter_mut().zip(&lap[k].data).zip(&gw[k].data).for_each(|((n, l), g)| *n = n.add(l.scale(*g)));
            den[k].data.par_iter_mut().zip(&gw[k].data).for_each(|(d, g)| *d += g);
        }
    }
    for (n, d) in num.iter_mut().zip(&den) {
        n.data.par_iter_mut().zip(&d.data).for_each(|(v, s)| {
            if *s > 1e-6 {
                *v = v.scale(1.0 / s);
            }
        });
    }
    if num.is_empty() {
        return vec![T::ZERO; w * h];
    }
    reconstruct(&num).data
}
