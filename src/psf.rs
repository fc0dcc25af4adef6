//! Wave optics for the pupil camera: the `[camera.optics]` description, the scalar Fraunhofer
//! point-spread function of the exit pupil, and what a camera sample does with them.
//!
//! Exists so renders can show diffraction and the aberrations of the paper's Zemax simulation
//! (0.55 µm, Zernike standard Z11 = 0.126 waves) on top of the geometric pupil model.
//!
//! # The model
//! - **PSF** (Goodman, "Introduction to Fourier Optics" §4.2/§6.2; Born & Wolf §8.8): the
//!   in-focus image of a point is |FT{P · exp(2πi W)}|², P the aperture (disk or N-gon, see
//!   [`crate::optics::aperture`]) and W the field-independent wavefront (Zernike terms + W040) in
//!   waves at the channel's wavelength. It is computed once per camera and wavelength by a
//!   radix-2 FFT of the pupil sampled with [`PUPIL_SAMPLES`] cells across its diameter (cell
//!   coverage anti-aliased with 4 × 4 sub-samples) zero-padded to [`GRID`]² (padding
//!   Q = GRID / PUPIL_SAMPLES), so the PSF cells are λû/(Q·D) wide (D = 2 r_p, û the
//!   pupil-to-sensor distance along the lens axis, per ray) and the grid spans ±(PUPIL_SAMPLES/2)
//!   λû/D (≈ ±64 λN, 52 Airy rings: the FFT's periodic wrap of the energy outside is < 0.2 %).
//! - **Through focus** (rotationally symmetric pupils: disk aperture, Zernike terms with m = 0
//!   — Noll 1, 4, 11, 22, 37, … — and W040): the PSF at defocus W020 is radial,
//!   I(v; W020) = |2π ∫₀¹ exp(2πi (W(ρ) + W020 ρ²)) J0(π ρ v) ρ dρ|² (v in λN), tabulated as
//!   radial CDFs ([`ThroughFocus`]) on a W020 grid (steps 1/32 wave to 1, 1/16 to 2, 1/8 to
//!   8, 1/4 to [`TF_MAX_W020`] = 24), per wavelength, built once per process for each optics
//!   description ([`WaveOptics::shared`]: a sweep's frames and ground truth share them). The render loop probes the scene along the chief
//!   ray of each pixel's centre (the first surface the camera sees,
//!   `Integrator::first_visible_distance`: alpha-masked texels are passed as camera rays pass
//!   them; a miss is the point at infinity) and the camera
//!   turns the depth into the probed point's defocus W020 (its Gaussian image against the
//!   sensor, `PupilCamera::generate_ray_psf`); the offset Δ is drawn from I(·; W020)
//!   (radius: each bracketing entry's quantile, read from its inverse table of 4096 quantile
//!   intervals — encircled energy within 1/4096 of the CDF's — interpolated linearly in W020;
//!   uniform angle), and every pupil ray of the sample is aimed at the object
//!   point at the probed depth whose chief image is x̂ − Δ, so the image of a point on a locally
//!   planar surface is exactly I(·; W020) (the pupil blur is inside the PSF, not added to it).
//!   This is what Zemax's image simulation assumes everywhere.
//! - **Convolution path** (non-symmetric pupils — blades, Zernike terms with m ≠ 0 — |W020|
//!   beyond the tables, and callers without a probe): the PSF's normalised intensity is a 2-D
//!   piecewise-constant distribution (CDF of rows, CDF within each row); a sample (a, b) ∈
//!   [0, 1)² gives an offset δ uniformly inside the chosen cell. The camera ray for sensor point
//!   x̂ is then the ideal ray towards x̂ − δ: the best-focus PSF convolved with the geometric
//!   defocus blur of the pupil sample.
//! - **Aberrations without diffraction** are geometric: the ray through pupil point ρ⃗ is
//!   re-aimed at x̂ − ε with ε the transverse ray aberration ([`crate::optics::wavefront`]).
//!   With diffraction on, the field-independent part (Zernike, W040) is in the PSF and only the
//!   field-dependent Seidel terms (W131, W222, W220, W311) stay geometric.
//! - **Channels**: one wavelength serves all three channels with one PSF. With three wavelengths
//!   (R, G, B) each channel has its own PSF, and the sampler picks the channel: the first PSF
//!   dimension a selects channel c = ⌊3a⌋ (then reused, rescaled, for the PSF row), the ray
//!   carries `channel = Some(c)` and weight × 3, and the renderer keeps only that channel of the
//!   path's colour. The estimator stays unbiased per channel; each channel gets a third of the
//!   samples. Zernike/Seidel coefficients are waves at the reference wavelength (the single one,
//!   or the middle, G, entry) and convert to waves at λ_c by λ_ref/λ_c (the optical path
//!   difference is achromatic).
//!
//! # Where this is approximate
//! - Through focus: exact for a locally planar, unoccluded surface whose depth is constant over
//!   the PSF's footprint and over a pixel (one probe per pixel: the pixel's depth sets W020 for
//!   all its samples). Approximate at occlusion edges and where the depth changes inside the
//!   footprint (README "Diffraction, aberrations and aperture shape": what an occlusion edge
//!   does); the tables' steps (λN/16 in radius, the W020 grid with interpolation between, the
//!   inverse tables' 1/4096 in EE) and their 112 λN extent (the energy beyond, ≤ 0.2 % in
//!   focus, is left out); a blended (alpha BLEND) surface is seen by the probe where its
//!   coverage is ≥ 0.5, one depth for the pixel's mixture.
//! - Convolution path: diffraction and defocus (and the field-dependent Seidel terms) combine by
//!   convolution instead of the exact |FT{P exp(2πi (W + W020 ρ²))}|²: max encircled-energy
//!   error 0.190 / 0.171 / 0.126 at 0.5 / 1 / 2 waves (`tests/wave_optics.rs`, previous model)
//!   and 0.067 at 8 waves (numpy, README "Diffraction, aberrations and aperture shape"); it
//!   applies only beyond the tables' 24 waves.
//! - The field-dependent Seidel terms (W131, W222, W220, W311) stay geometric on both paths.
//! - One PSF per wavelength for the whole field: û is per ray, but the pupil is the on-axis one
//!   (no field-dependent vignetting or pupil distortion in the PSF), and a tilted lens or sensor
//!   changes only û, not the PSF's shape (the obliquity of the sensor is not applied to δ).
//! - δ is applied in the lens's transverse plane at the sensor point (the same for ε).

use crate::fft::fft2_in_place;
use crate::error::{Error, Result};
use crate::optics::aperture::{Aperture, ApertureDesc};
use crate::optics::wavefront::{Seidel, Wavefront, ZernikeTerm};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// FFT grid size (cells per side).
pub(crate) const GRID: usize = 1024;
/// Pupil cells across the diameter (padding Q = GRID / PUPIL_SAMPLES = 8).
pub(crate) const PUPIL_SAMPLES: usize = 128;

/// One Zernike Standard coefficient as written in a scene.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZernikeCoefficient {
    pub noll: u32,
    pub waves: f64,
}

/// Which camera forms the image (`[camera.optics] model`): the paper's pupil model (default)
/// or every sample traced through the lens prescription ([`crate::camera::traced`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraModel {
    #[default]
    Pupil,
    Traced,
}

impl CameraModel {
    pub fn is_pupil(&self) -> bool {
        *self == CameraModel::Pupil
    }
}

/// `[camera.optics]`: everything off by default (the plain geometric camera).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OpticsDesc {
    /// Pupil (default; not written to sidecars/manifests, so their bytes and the fingerprints
    /// of pupil renders are unchanged) or traced.
    #[serde(skip_serializing_if = "CameraModel::is_pupil")]
    pub model: CameraModel,
    pub diffraction: bool,
    /// One wavelength (nm) for all channels, or three (R, G, B); empty = 550 nm.
    pub wavelength_nm: Vec<f64>,
    pub zernike_standard: Vec<ZernikeCoefficient>,
    pub seidel: Seidel,
    pub aperture: ApertureDesc,
}

impl OpticsDesc {
    /// True when no wave optics are switched on (the pupil camera then takes the geometric
    /// fast path; `model` is not wave optics).
    pub fn is_off(&self) -> bool {
        !self.diffraction && self.zernike_standard.iter().all(|z| z.waves == 0.0) && self.seidel.is_zero() && self.aperture.blades == 0
    }
    pub fn wavelengths_nm(&self) -> Vec<f64> {
        if self.wavelength_nm.is_empty() { vec![550.0] } else { self.wavelength_nm.clone() }
    }
    /// The wavelength the coefficients are given at: the single one or the middle (G) entry.
    pub fn reference_wavelength_nm(&self) -> f64 {
        let w = self.wavelengths_nm();
        w[w.len() / 2]
    }
    /// Check every value; errors name the key under `camera.optics`.
    pub fn validate(&self) -> Result<()> {
        const K: &str = "camera.optics";
        if self.model == CameraModel::Traced {
            // The traced camera's aberrations and apertures are the prescription's own.
            let why = "is not available with camera.optics.model = \"traced\" (the traced camera's aberrations and apertures are the prescription's own)";
            if self.diffraction {
                return Err(Error::invalid(format!("{K}.diffraction"), true, why));
            }
            if self.zernike_standard.iter().any(|z| z.waves != 0.0) {
                return Err(Error::invalid(format!("{K}.zernike_standard"), "(given)", why));
            }
            if !self.seidel.is_zero() {
                return Err(Error::invalid(format!("{K}.seidel"), "(given)", why));
            }
            if self.aperture.blades != 0 {
                return Err(Error::invalid(format!("{K}.aperture.blades"), self.aperture.blades, why));
            }
        }
        if !(self.wavelength_nm.is_empty() || self.wavelength_nm.len() == 1 || self.wavelength_nm.len() == 3) {
            return Err(Error::invalid(format!("{K}.wavelength_nm"), format!("{:?}", self.wavelength_nm), "give one wavelength or three (R, G, B)"));
        }
        for (i, w) in self.wavelength_nm.iter().enumerate() {
            if !(w.is_finite() && (100.0..=20_000.0).contains(w)) {
                return Err(Error::invalid(format!("{K}.wavelength_nm[{i}]"), w, "must be a wavelength in nm between 100 and 20000"));
            }
        }
        for (i, z) in self.zernike_standard.iter().enumerate() {
            if !(1..=231).contains(&z.noll) {
                return Err(Error::invalid(format!("{K}.zernike_standard[{i}].noll"), z.noll, "Noll index must be 1 ..= 231"));
            }
            if !(z.waves.is_finite() && z.waves.abs() <= 1000.0) {
                return Err(Error::invalid(format!("{K}.zernike_standard[{i}].waves"), z.waves, "must be finite, |waves| ≤ 1000"));
            }
        }
        let s = &self.seidel;
        for (k, v) in [("w040", s.w040), ("w131", s.w131), ("w222", s.w222), ("w220", s.w220), ("w311", s.w311)] {
            if !(v.is_finite() && v.abs() <= 1000.0) {
                return Err(Error::invalid(format!("{K}.seidel.{k}"), v, "must be finite, |waves| ≤ 1000"));
            }
        }
        self.aperture.validate(&format!("{K}.aperture"))
    }
    pub fn wavefront(&self) -> Wavefront {
        Wavefront { zernike: self.zernike_standard.iter().map(|z| ZernikeTerm::new(z.noll, z.waves)).collect(), seidel: self.seidel }
    }
}

// ---------------------------------------------------------------------------------------------
// PSF.

/// A PSF on a `GRID`² grid of cells, centred: cell (ix, iy) covers offsets
/// [(ix − GRID/2 − ½)/Q, (ix − GRID/2 + ½)/Q) in units of λû/D (D = 2 r_p), same for y; with
/// the CDFs for sampling.
#[derive(Clone, Debug)]
pub struct Psf {
    /// Normalised intensity (sums to 1), row-major, row = y.
    pub intensity: Vec<f64>,
    /// Cumulative row masses (GRID + 1 entries, last = 1).
    row_cdf: Vec<f64>,
    /// Per-row cumulative masses normalised to 1 (GRID × (GRID + 1)).
    col_cdf: Vec<f64>,
    /// Guide tables (Chen & Asau 1974): entry g is the interval holding CDF value g / G, so the
    /// search for u ∈ [g/G, (g+1)/G) is confined to entries g .. g+1 (the same interval as a
    /// full binary search, found in a step or two: sampling was a quarter of a render's time).
    row_guide: Vec<u32>,
    col_guide: Vec<u16>,
}

/// Guide entries for the row CDF and for each row's column CDF.
const ROW_GUIDE: usize = GRID;
const COL_GUIDE: usize = 64;

fn guide_table(cdf: &[f64], g: usize) -> Vec<usize> {
    (0..=g).map(|k| invert(cdf, k as f64 / g as f64).0).collect()
}

/// Cells per λû/D.
pub(crate) const PADDING: f64 = (GRID / PUPIL_SAMPLES) as f64;

impl Psf {
    /// The in-focus PSF of `aperture` with wavefront phase `phase_waves(x, y)` (normalised pupil
    /// coordinates).
    pub fn new(aperture: &Aperture, phase_waves: &dyn Fn(f64, f64) -> f64) -> Psf {
        let n = GRID;
        let dp = 2.0 / PUPIL_SAMPLES as f64; // pupil cell in pupil radii
        let (mut re, mut im) = (vec![0.0; n * n], vec![0.0; n * n]);
        let h = PUPIL_SAMPLES / 2 + 1;
        const SUB: usize = 4;
        for iy in (n / 2 - h)..(n / 2 + h) {
            for ix in (n / 2 - h)..(n / 2 + h) {
                let (x, y) = ((ix as f64 - n as f64 / 2.0) * dp, (iy as f64 - n as f64 / 2.0) * dp);
                let mut cover = 0usize;
                for sy in 0..SUB {
                    for sx in 0..SUB {
                        let ox = ((sx as f64 + 0.5) / SUB as f64 - 0.5) * dp;
                        let oy = ((sy as f64 + 0.5) / SUB as f64 - 0.5) * dp;
                        cover += aperture.contains(x + ox, y + oy) as usize;
                    }
                }
                if cover == 0 {
                    continue;
                }
                let amp = cover as f64 / (SUB * SUB) as f64;
                let (s, c) = (2.0 * std::f64::consts::PI * phase_waves(x, y)).sin_cos();
                re[iy * n + ix] = amp * c;
                im[iy * n + ix] = amp * s;
            }
        }
        // Kernel exp(+2πi k·n/N): the stationary-phase point is then x = −(λû/r_p)∇W, the
        // transverse ray aberration's sign (see module docs of optics::wavefront).
        fft2_in_place(&mut re, &mut im, n, 1.0);
        let mut intensity = vec![0.0; n * n];
        for ky in 0..n {
            for kx in 0..n {
                // Frequency index k ↔ centred cell (k + N/2) mod N.
                let (cy, cx) = ((ky + n / 2) % n, (kx + n / 2) % n);
                let v = re[ky * n + kx].powi(2) + im[ky * n + kx].powi(2);
                intensity[cy * n + cx] = v;
            }
        }
        let total: f64 = intensity.iter().sum();
        intensity.iter_mut().for_each(|v| *v /= total);
        let mut row_cdf = vec![0.0; n + 1];
        let mut col_cdf = vec![0.0; n * (n + 1)];
        for r in 0..n {
            let row = &intensity[r * n..(r + 1) * n];
            let cdf = &mut col_cdf[r * (n + 1)..(r + 1) * (n + 1)];
            for c in 0..n {
                cdf[c + 1] = cdf[c] + row[c];
            }
            let m = cdf[n];
            row_cdf[r + 1] = row_cdf[r] + m;
            if m > 0.0 {
                cdf.iter_mut().for_each(|v| *v /= m);
            }
        }
        let t = row_cdf[n];
        row_cdf.iter_mut().for_each(|v| *v /= t);
        let row_guide = guide_table(&row_cdf, ROW_GUIDE).into_iter().map(|i| i as u32).collect();
        let mut col_guide = Vec::with_capacity(n * (COL_GUIDE + 1));
        for r in 0..n {
            col_guide.extend(guide_table(&col_cdf[r * (n + 1)..(r + 1) * (n + 1)], COL_GUIDE).into_iter().map(|i| i as u16));
        }
        Psf { intensity, row_cdf, col_cdf, row_guide, col_guide }
    }

    /// Offset (units of λû/D) for a sample in [0, 1)²: row from `a`, column within it from `b`,
    /// uniform inside the cell.
    pub fn sample(&self, a: f64, b: f64) -> (f64, f64) {
        let n = GRID;
        let (r, fr) = invert_guided(&self.row_cdf, a, ROW_GUIDE, |g| self.row_guide[g] as usize);
        let cg = &self.col_guide[r * (COL_GUIDE + 1)..(r + 1) * (COL_GUIDE + 1)];
        let (c, fc) = invert_guided(&self.col_cdf[r * (n + 1)..(r + 1) * (n + 1)], b, COL_GUIDE, |g| cg[g] as usize);
        // usize → f64 through u32 (i < GRID): one conversion instruction instead of the
        // unsigned 64-bit sequence, the same value.
        let off = |i: usize, f: f64| (i as u32 as f64 + f - 0.5 - (n / 2) as f64) / PADDING;
        (off(c, fc), off(r, fr))
    }
}

/// Interval i with cdf[i] ≤ u < cdf[i + 1] (skipping empty ones) and the fraction inside it.
#[inline]
fn invert(cdf: &[f64], u: f64) -> (usize, f64) {
    let n = cdf.len() - 1;
    let i = cdf.partition_point(|&c| c <= u).clamp(1, n) - 1;
    let (c0, c1) = (cdf[i], cdf[i + 1]);
    let f = if c1 > c0 { ((u - c0) / (c1 - c0)).clamp(0.0, 1.0 - f64::EPSILON) } else { 0.5 };
    (i, f)
}

/// [`invert`] with a guide table of `g` + 1 entries (`guide(k)` = invert(cdf, k / g).0): the
/// answer for u lies between guide(⌊u g⌋) and guide(⌊u g⌋ + 1), so only that range is searched.
/// Gives exactly [`invert`]'s result (the largest i ≤ n − 1 with cdf[i] ≤ u).
#[inline]
fn invert_guided(cdf: &[f64], u: f64, g: usize, guide: impl Fn(usize) -> usize) -> (usize, f64) {
    let n = cdf.len() - 1;
    // Through i64 (one conversion and a clamp): f64 → usize has no single instruction and
    // cost a dozen per lookup; the same k for every u, NaN (0) included.
    let k = ((u * g as f64) as i64).clamp(0, g as i64 - 1) as usize;
    let lo = guide(k);
    let hi = (guide(k + 1) + 1).min(n);
    // cdf[lo] ≤ k/g ≤ u; count the entries lo+1 ..= hi that are ≤ u.
    let i = (lo + cdf[lo + 1..=hi].partition_point(|&c| c <= u)).min(n - 1);
    let (c0, c1) = (cdf[i], cdf[i + 1]);
    let f = if c1 > c0 { ((u - c0) / (c1 - c0)).clamp(0.0, 1.0 - f64::EPSILON) } else { 0.5 };
    (i, f)
}

// ---------------------------------------------------------------------------------------------
// Through-focus radial PSFs (rotationally symmetric pupils).

/// Radial step of the through-focus tables (units of λN, N = û / D).
pub(crate) const TF_DV: f64 = 1.0 / 16.0;
/// Radial intervals of a table: it spans 0 … TF_NV · TF_DV = 112 λN: the geometric blur radius
/// at [`TF_MAX_W020`] (4 |W020| λN = 96 λN) plus 16 λN for the blur edge's diffraction (the
/// in-focus Airy tail beyond 112 λN holds 2/(π² 112) = 0.18 % of the energy).
pub(crate) const TF_NV: usize = 1792;
/// Midpoint-rule nodes of the Hankel integral over the pupil radius: J0(π ρ v) turns through
/// ≤ π·112 rad across the pupil at the table's edge, 0.34 rad per node; the defocus phase
/// 2π W020 ρ² turns ≤ 4π |W020| / TF_NRHO per node (0.29 rad at 24 waves).
const TF_NRHO: usize = 1024;
/// Defocus (waves at the table's wavelength) covered by the through-focus tables: beyond it the
/// camera convolves the best-focus PSF with the geometric blur (the convolution's max
/// encircled-energy error, 0.067 at 8 waves and falling with defocus, is measured in the
/// README, "Diffraction, aberrations and aperture shape"). 24 waves covers every card of the
/// paper's Zemax sweep (the most defocused, the jack in the untilted frame, is ≈ 8.4 waves;
/// with 8 waves as the limit it fell on the convolution path and read 0.76x Zemax's focus).
pub const TF_MAX_W020: f64 = 24.0;

/// The W020 grid of the tables (waves): steps of 1/32 wave up to |W020| = 1, 1/16 up to 2,
/// 1/8 up to 8, 1/4 up to [`TF_MAX_W020`] (the PSF changes fastest with defocus near focus;
/// far from it the blur mostly scales, which the quantile interpolation follows).
fn tf_w020_grid() -> Vec<f64> {
    let mut pos = vec![0.0];
    let mut w: f64 = 0.0;
    while w < TF_MAX_W020 - 1e-12 {
        w += if w < 1.0 - 1e-12 {
            1.0 / 32.0
        } else if w < 2.0 - 1e-12 {
            1.0 / 16.0
        } else if w < 8.0 - 1e-12 {
            1.0 / 8.0
        } else {
            1.0 / 4.0
        };
        pos.push(w);
    }
    // −TF_MAX_W020 … −step, then 0 … TF_MAX_W020.
    let mut out: Vec<f64> = pos[1..].iter().rev().map(|w| -w).collect();
    out.extend(pos);
    out
}

/// J0(x) (Abramowitz & Stegun 9.1.10 power series for x ≤ 12, where its terms stay < 5e3 so
/// cancellation costs < 1e-12; Hankel's asymptotic expansion 9.2.5 beyond, summed until its
/// terms stop shrinking, < 1e-9 at x = 12). Written for the through-focus tables.
pub(crate) fn bessel_j0(x: f64) -> f64 {
    let x = x.abs();
    if x <= 12.0 {
        let q = -0.25 * x * x;
        let (mut term, mut sum) = (1.0, 1.0);
        for k in 1..80 {
            term *= q / (k * k) as f64;
            sum += term;
            if term.abs() < 1e-17 * sum.abs().max(1e-300) {
                break;
            }
        }
        return sum;
    }
    // J0(x) ≈ √(2/(πx)) (P cos χ − Q sin χ), χ = x − π/4, with P = Σ (−1)^k a_2k / x^2k and
    // Q = Σ (−1)^k a_(2k+1) / x^(2k+1), a_k = Π_(j=1..k) (2j − 1)² / (k! 8^k).
    let (mut p, mut q) = (1.0, 0.0);
    let mut a = 1.0;
    let mut last = f64::INFINITY;
    for k in 1..60 {
        let next = a * ((2 * k - 1) as f64).powi(2) / (k as f64 * 8.0 * x);
        if next.abs() >= last {
            break;
        }
        a = next;
        last = a.abs();
        // P: −, +, … for k = 2, 4, …; Q: −, +, … for k = 1, 3, … (A&S 9.2.9-10 with μ = 0).
        let sign = if ((k + 1) / 2) % 2 == 1 { -1.0 } else { 1.0 };
        if k % 2 == 0 { p += sign * a } else { q += sign * a }
        if a < 1e-17 {
            break;
        }
    }
    let chi = x - std::f64::consts::FRAC_PI_4;
    (2.0 / (std::f64::consts::PI * x)).sqrt() * (p * chi.cos() - q * chi.sin())
}

/// J0(π ρ_j v_k) for the midpoint nodes ρ_j and the half-step radii v_k = k · TF_DV / 2 (k = 0
/// ..= 2 TF_NV: the table's edges and the intervals' midpoints, for Simpson's rule), row k;
/// shared by every wavelength (the radii are in units of λN).
fn tf_j0_table() -> Vec<f64> {
    let mut out = vec![0.0; (2 * TF_NV + 1) * TF_NRHO];
    out.par_chunks_mut(TF_NRHO).enumerate().for_each(|(k, row)| {
        let v = k as f64 * 0.5 * TF_DV;
        for (j, o) in row.iter_mut().enumerate() {
            let rho = (j as f64 + 0.5) / TF_NRHO as f64;
            *o = bessel_j0(std::f64::consts::PI * rho * v);
        }
    });
    out
}

/// The PSF of a rotationally symmetric pupil (disk aperture, wavefront W(ρ) of m = 0 terms) at
/// every defocus W020 of a grid, as radial distributions for sampling:
/// I(v; W020) = |2π ∫₀¹ exp(2πi (W(ρ) + W020 ρ²)) J0(π ρ v) ρ dρ|² (v in λN: the Fraunhofer
/// integral of the disk in polar form, Born & Wolf §8.8), the mass I·2πv dv of each TF_DV
/// interval by Simpson's rule.
#[derive(Clone, Debug)]
pub struct ThroughFocus {
    /// Ascending W020 grid (waves at this table's wavelength).
    pub w020: Vec<f64>,
    /// Per W020 entry: the radial CDF at v_k = k · TF_DV, k = 0 ..= TF_NV (first 0, last 1).
    cdf: Vec<f64>,
    /// Per W020 entry: the fraction of the PSF's energy beyond the table's 112 λN (Parseval: the
    /// total is 4π in these units), which the sampler leaves out (renormalising the rest).
    pub outside: Vec<f64>,
    /// Per W020 entry: its radii (λN) at the quantiles u_k = k / [`TF_NU`], k = 0 ..= TF_NU (the
    /// exact inversion of the CDF, uniform in area inside an interval, rounded to f32): the
    /// sampler interpolates linearly between two nodes instead of searching the 1793-entry CDF
    /// (two binary searches were most of a through-focus sample's cost, README "Diffraction,
    /// aberrations and aperture shape"). The quantile is monotone, so the interpolated radius
    /// lies between the two nodes' radii and its CDF value within 1/TF_NU of u: the drawn
    /// distribution's encircled energy is within 1/TF_NU = 2.4e-4 of the CDF's at every radius.
    inverse: Vec<f32>,
    /// Guide of the W020 grid: entry k is the last grid index with w020 ≤ −TF_MAX_W020 + k ·
    /// [`TF_W020_GUIDE_STEP`] (the finest grid step, so a guide cell holds at most one grid
    /// point and the bracket is the guide entry or the next).
    w020_guide: Vec<u16>,
}

/// Quantile intervals of the through-focus sampler's inverse table (module docs of
/// [`ThroughFocus`]: EE within 1/TF_NU of the tables'; 321 × 4097 f32 = 5.3 MB per wavelength).
pub(crate) const TF_NU: usize = 4096;
/// Width (waves) of the W020 grid's guide cells: the grid's finest step.
const TF_W020_GUIDE_STEP: f64 = 1.0 / 32.0;

impl ThroughFocus {
    /// Tables for the radial wavefront `w_rho(ρ)` (waves at this wavelength); `j0` from
    /// [`tf_j0_table`].
    fn new(w_rho: &dyn Fn(f64) -> f64, j0: &[f64]) -> ThroughFocus {
        use std::f64::consts::PI;
        let w020 = tf_w020_grid();
        let drho = 1.0 / TF_NRHO as f64;
        let rho: Vec<f64> = (0..TF_NRHO).map(|j| (j as f64 + 0.5) * drho).collect();
        let base: Vec<f64> = rho.iter().map(|&r| w_rho(r)).collect();
        let rows: Vec<(Vec<f64>, f64)> = w020
            .par_iter()
            .map(|&wd| {
                // Pupil factor exp(2πi W) ρ dρ · 2π per node.
                let (pr, pi): (Vec<f64>, Vec<f64>) = rho
                    .iter()
                    .zip(&base)
                    .map(|(&r, &w)| {
                        let (s, c) = (2.0 * PI * (w + wd * r * r)).sin_cos();
                        (2.0 * PI * r * drho * c, 2.0 * PI * r * drho * s)
                    })
                    .unzip();
                // f = I(v) · 2π v at the half-step radii.
                let f: Vec<f64> = (0..=2 * TF_NV)
                    .map(|k| {
                        let jr = &j0[k * TF_NRHO..(k + 1) * TF_NRHO];
                        // Four partial sums per part, so the loop vectorises (a strict
                        // left-to-right sum cannot be reordered by the compiler).
                        let (mut re, mut im) = ([0.0f64; 4], [0.0f64; 4]);
                        for ((j4, a4), b4) in jr.chunks_exact(4).zip(pr.chunks_exact(4)).zip(pi.chunks_exact(4)) {
                            for l in 0..4 {
                                re[l] += j4[l] * a4[l];
                                im[l] += j4[l] * b4[l];
                            }
                        }
                        let (re, im) = ((re[0] + re[1]) + (re[2] + re[3]), (im[0] + im[1]) + (im[2] + im[3]));
                        (re * re + im * im) * PI * k as f64 * TF_DV
                    })
                    .collect();
                let mut cdf = vec![0.0; TF_NV + 1];
                for k in 0..TF_NV {
                    cdf[k + 1] = cdf[k] + (f[2 * k] + 4.0 * f[2 * k + 1] + f[2 * k + 2]) * TF_DV / 6.0;
                }
                let total = cdf[TF_NV];
                cdf.iter_mut().for_each(|c| *c /= total);
                (cdf, 1.0 - total / (4.0 * PI))
            })
            .collect();
        let outside = rows.iter().map(|r| r.1).collect();
        let cdf: Vec<f64> = rows.into_iter().flat_map(|r| r.0).collect();
        let inverse = cdf.par_chunks(TF_NV + 1).flat_map_iter(|c| (0..=TF_NU).map(move |k| quantile_of(c, k as f64 / TF_NU as f64) as f32)).collect();
        let cells = (2.0 * TF_MAX_W020 / TF_W020_GUIDE_STEP) as usize;
        let w020_guide = (0..=cells)
            .map(|k| {
                let edge = -TF_MAX_W020 + k as f64 * TF_W020_GUIDE_STEP;
                (w020.partition_point(|&w| w <= edge).max(1) - 1) as u16
            })
            .collect();
        ThroughFocus { w020, cdf, outside, inverse, w020_guide }
    }

    /// Whether the tables cover defocus `w020` (waves).
    #[inline]
    pub fn covers(&self, w020: f64) -> bool {
        // A relative 1e-9 of slack: a defocus of exactly TF_MAX_W020 computed through the
        // camera's geometry lands within rounding of the edge (sample clamps onto the table).
        w020.abs() <= TF_MAX_W020 * (1.0 + 1e-9)
    }

    /// The radial CDF of grid entry `i` at v_k, k = 0 ..= TF_NV.
    pub fn radial_cdf(&self, i: usize) -> &[f64] {
        &self.cdf[i * (TF_NV + 1)..(i + 1) * (TF_NV + 1)]
    }

    /// The bracketing grid entries of defocus `w020` and the interpolation weight of the upper.
    #[inline]
    fn bracket(&self, w020: f64) -> (usize, f64) {
        let w020 = w020.clamp(-TF_MAX_W020, TF_MAX_W020);
        let n = self.w020.len();
        // The guide cell's entry, then at most a step each way (a step back only where the
        // cell index rounded up at an edge): the binary search's answer, the last i ≤ n − 2
        // with w020[i] ≤ w020 (0 for a NaN, as partition_point gives).
        let cell = (((w020 + TF_MAX_W020) / TF_W020_GUIDE_STEP) as i64).clamp(0, self.w020_guide.len() as i64 - 1) as usize;
        let mut i = self.w020_guide[cell] as usize;
        while i + 1 < n && self.w020[i + 1] <= w020 {
            i += 1;
        }
        while i > 0 && self.w020[i] > w020 {
            i -= 1;
        }
        let i = i.min(n - 2);
        (i, ((w020 - self.w020[i]) / (self.w020[i + 1] - self.w020[i])).clamp(0.0, 1.0))
    }

    /// The radius (λN) at quantile `a` of defocus `w020`: each bracketing grid entry's radius
    /// interpolated between its two inverse-table nodes, then linearly in W020.
    #[inline]
    fn radius(&self, w020: f64, a: f64) -> f64 {
        let (i, t) = self.bracket(w020);
        let x = a * TF_NU as f64;
        let k = (x as i64).clamp(0, TF_NU as i64 - 1) as usize;
        let f = x - k as u32 as f64;
        let row = |i: usize| {
            let r = &self.inverse[i * (TF_NU + 1) + k..i * (TF_NU + 1) + k + 2];
            let (r0, r1) = (r[0] as f64, r[1] as f64);
            r0 + f * (r1 - r0)
        };
        (1.0 - t) * row(i) + t * row(i + 1)
    }

    /// An offset (units of λN) from the PSF at defocus `w020` (clamped to the tables) for sample
    /// (a, b) ∈ [0, 1)²: radius = the bracketing grid entries' radii at quantile `a`,
    /// interpolated linearly in W020 (quantile interpolation: exact at the grid points, and it
    /// follows a blur whose size grows with |W020| without the double edge a mixture of the
    /// two would have; the offset is continuous in W020, so a sensor point's offset does not
    /// jump where W020 varies across the image), angle 2πb.
    pub fn sample(&self, w020: f64, a: f64, b: f64) -> (f64, f64) {
        let v = self.radius(w020, a);
        let (s, c) = sin_cos_turn(b);
        (v * c, v * s)
    }

    /// Radius (λN) holding the fraction `q` of the PSF at defocus `w020`, as [`sample`](Self::sample)
    /// draws it (the ground truth's encircled-energy radii about the PSF's centre).
    pub fn ee_radius(&self, w020: f64, q: f64) -> f64 {
        self.radius(w020, q)
    }
}

/// The radius (λN) at quantile `u` of a radial CDF at v_k = k · TF_DV (uniform in area within
/// an interval): the exact inversion behind [`ThroughFocus`]'s inverse table.
fn quantile_of(cdf: &[f64], u: f64) -> f64 {
    let (j, f) = invert(cdf, u);
    let (v0, v1) = (j as f64 * TF_DV, (j + 1) as f64 * TF_DV);
    (v0 * v0 + f * (v1 * v1 - v0 * v0)).sqrt()
}

/// (sin 2πb, cos 2πb) for b ∈ [0, 1), the through-focus offset's angle: the quadrant q = ⌊4b⌋
/// by exact swaps and signs, the angle φ = (4b − q)·π/2 inside it folded to ≤ π/4 (φ > π/4 as
/// π/2 − φ) for the polynomial [`crate::sampling::sin_cos_quarter`] (4b, 4b − q and 1 − f are
/// exact). Within a few ulps of libm's sincos (tested), which cost ≈ 130 instructions a call
/// here (44 per camera sample of `cards_zemax`, callgrind): libm reduces any argument in
/// extended precision, which a turn in [0, 1) does not need.
#[inline]
pub(crate) fn sin_cos_turn(b: f64) -> (f64, f64) {
    use crate::sampling::sin_cos_quarter;
    use std::f64::consts::FRAC_PI_2;
    let t = 4.0 * b;
    let q = (t as usize).min(3);
    let f = t - q as f64;
    let (s, c) = if f <= 0.5 {
        sin_cos_quarter(FRAC_PI_2 * f)
    } else {
        let (s, c) = sin_cos_quarter(FRAC_PI_2 * (1.0 - f));
        (c, s)
    };
    match q {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

// ---------------------------------------------------------------------------------------------
// What the camera holds.

/// The prepared optics of one camera (built by `PupilCamera::with_optics`).
#[derive(Clone, Debug)]
pub struct WaveOptics {
    pub desc: OpticsDesc,
    pub aperture: Aperture,
    pub wavefront: Wavefront,
    /// Reference wavelength (mm) of the coefficients.
    pub reference_wavelength_mm: f64,
    /// Per-PSF wavelength (mm): one, or three (R, G, B).
    pub wavelengths_mm: Vec<f64>,
    /// Empty without diffraction; else one PSF per entry of `wavelengths_mm`.
    pub psfs: Vec<Psf>,
    /// Through-focus tables, one per entry of `wavelengths_mm`, when the pupil is rotationally
    /// symmetric (disk aperture, Zernike terms with m = 0, W040) and diffraction is on; else
    /// empty (the camera then convolves the best-focus PSF with the geometric defocus).
    pub through_focus: Vec<ThroughFocus>,
    /// Whether the field-independent wavefront (Zernike, W040) is applied geometrically (no
    /// diffraction) or lives in the PSF.
    pub geometric_on_axis: bool,
    /// Whether any geometric ray aberration is applied at all.
    pub any_geometric: bool,
}

impl WaveOptics {
    /// [`new`](Self::new), built once per process for each distinct description: the PSF and
    /// the through-focus tables depend on the optics only, not on the lens pose, so the frames
    /// of a sweep and their ground truth share one copy (about 1 s of CPU each otherwise).
    pub fn shared(desc: &OpticsDesc) -> Result<std::sync::Arc<WaveOptics>> {
        use std::sync::{Arc, Mutex, OnceLock};
        type Cache = Mutex<Vec<(OpticsDesc, Arc<WaveOptics>)>>;
        static CACHE: OnceLock<Cache> = OnceLock::new();
        let cache = CACHE.get_or_init(|| Mutex::new(Vec::new()));
        if let Some((_, w)) = cache.lock().unwrap_or_else(|e| e.into_inner()).iter().find(|(d, _)| d == desc) {
            return Ok(Arc::clone(w));
        }
        // Built outside the lock (rayon inside); two threads asking at once both build, one copy is kept.
        let w = Arc::new(WaveOptics::new(desc)?);
        let mut c = cache.lock().unwrap_or_else(|e| e.into_inner());
        if c.len() >= 8 {
            c.remove(0);
        }
        c.push((desc.clone(), Arc::clone(&w)));
        Ok(w)
    }

    pub fn new(desc: &OpticsDesc) -> Result<WaveOptics> {
        desc.validate()?;
        let aperture = Aperture::new(&desc.aperture)?;
        let wavefront = desc.wavefront();
        let lref = desc.reference_wavelength_nm() * 1e-6;
        let wavelengths_mm: Vec<f64> = desc.wavelengths_nm().iter().map(|w| w * 1e-6).collect();
        let psfs = if desc.diffraction {
            wavelengths_mm
                .iter()
                .map(|&l| {
                    let scale = lref / l;
                    Psf::new(&aperture, &|x, y| scale * wavefront.eval_on_axis(x, y).0)
                })
                .collect()
        } else {
            Vec::new()
        };
        let symmetric = aperture.is_disk() && desc.zernike_standard.iter().all(|z| z.waves == 0.0 || crate::optics::wavefront::noll_to_nm(z.noll).1 == 0);
        let through_focus = if desc.diffraction && symmetric {
            let j0 = tf_j0_table();
            wavelengths_mm
                .iter()
                .map(|&l| {
                    let scale = lref / l;
                    ThroughFocus::new(&|r| scale * wavefront.eval_on_axis(r, 0.0).0, &j0)
                })
                .collect()
        } else {
            Vec::new()
        };
        let aberrated = wavefront.zernike.iter().any(|t| t.waves != 0.0) || wavefront.seidel.w040 != 0.0;
        let geometric_on_axis = !desc.diffraction && aberrated;
        let any_geometric = geometric_on_axis || wavefront.seidel.field_dependent();
        Ok(WaveOptics { desc: desc.clone(), aperture, wavefront, reference_wavelength_mm: lref, wavelengths_mm, psfs, through_focus, geometric_on_axis, any_geometric })
    }

    /// Whether camera samples take the through-focus path: the camera needs the depth along the
    /// chief ray of each sensor point (the render loop's probe).
    #[inline]
    pub fn through_focus(&self) -> bool {
        !self.through_focus.is_empty()
    }

    /// A PSF offset for sample (a, b) at the defocus of optical path difference
    /// `defocus_opd_mm` (W020 = opd / λ_c waves at channel c's wavelength): from the
    /// through-focus tables where they cover it (`exact` = true), else from the best-focus PSF
    /// exactly as [`sample_psf`](Self::sample_psf) (the convolution path). Returns (channel,
    /// offset in units of λ_c û / D, λ_c in mm, exact).
    pub fn sample_psf_at_defocus(&self, a: f64, b: f64, defocus_opd_mm: f64) -> (Option<u8>, (f64, f64), f64, bool) {
        let (channel, c, a_rest) = self.pick_channel(a);
        let lambda = self.wavelengths_mm[c];
        let w020 = defocus_opd_mm / lambda;
        match self.through_focus.get(c) {
            Some(tf) if tf.covers(w020) => (channel, tf.sample(w020, a_rest, b), lambda, true),
            _ => {
                let (ch, d, l) = self.sample_psf(a, b);
                (ch, d, l, false)
            }
        }
    }

    /// Whether camera samples need the two PSF dimensions.
    pub fn diffraction(&self) -> bool {
        !self.psfs.is_empty()
    }

    /// The geometric wavefront gradient (waves per normalised pupil unit) at pupil (x, y), field h.
    pub fn geometric_gradient(&self, x: f64, y: f64, h: (f64, f64)) -> (f64, f64) {
        let (_, gx, gy) = if self.geometric_on_axis { self.wavefront.eval(x, y, h) } else { self.wavefront.seidel.eval(x, y, h, false) };
        (gx, gy)
    }

    /// A PSF offset for sample (a, b): (channel, offset in units of λ_c û / D, λ_c in mm).
    /// `channel` is `None` when one PSF serves all channels.
    pub fn sample_psf(&self, a: f64, b: f64) -> (Option<u8>, (f64, f64), f64) {
        let (channel, c, a_rest) = self.pick_channel(a);
        (channel, self.psfs[c].sample(a_rest, b), self.wavelengths_mm[c])
    }

    /// The channel of PSF sample dimension `a`: with three wavelengths c = ⌊3a⌋ and `a` rescaled
    /// for reuse (channel `Some(c)`); with one, channel 0 and `a` unchanged (channel `None`).
    #[inline]
    pub(crate) fn pick_channel(&self, a: f64) -> (Option<u8>, usize, f64) {
        if self.wavelengths_mm.len() == 3 {
            let t = 3.0 * a;
            let c = (t.floor() as usize).min(2);
            (Some(c as u8), c, t - c as f64)
        } else {
            (None, 0, a)
        }
    }
}

/// Keep channel `c` of an RGB triple (the others 0): the renderer's side of channel selection.
#[inline]
pub(crate) fn select_channel(rgb: [f32; 3], c: u8) -> [f32; 3] {
    let mut out = [0.0; 3];
    out[c as usize] = rgb[c as usize];
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fft::fft_in_place;

    /// The guided inversion returns exactly the plain binary search's answer, on a peaked PSF
    /// with empty cells (a 6-blade aperture with Z11) and at CDF values hitting entries exactly.
    #[test]
    fn guided_inversion_matches_binary_search() {
        let ap = Aperture::new(&ApertureDesc { blades: 6, rotation_deg: 5.0, curvature: 0.0 }).unwrap();
        let z = ZernikeTerm::new(11, 0.3);
        let p = Psf::new(&ap, &|x, y| z.eval(x, y).0);
        let n = GRID;
        let mut us: Vec<f64> = (0..20_000).map(|i| (i as f64 * 0.618_033_988_749_895) % 1.0).collect();
        us.extend(p.row_cdf.iter().take(n).copied());
        us.extend([0.0, 1.0 - f64::EPSILON, 0.5]);
        for &u in &us {
            assert_eq!(invert_guided(&p.row_cdf, u, ROW_GUIDE, |g| p.row_guide[g] as usize), invert(&p.row_cdf, u), "row u = {u}");
            let r = invert(&p.row_cdf, u).0;
            let cdf = &p.col_cdf[r * (n + 1)..(r + 1) * (n + 1)];
            let cg = &p.col_guide[r * (COL_GUIDE + 1)..(r + 1) * (COL_GUIDE + 1)];
            for v in [u, 1.0 - u, (u * 7.0) % 1.0] {
                assert_eq!(invert_guided(cdf, v, COL_GUIDE, |g| cg[g] as usize), invert(cdf, v), "row {r}, v = {v}");
            }
        }
    }

    /// The through-focus lookups: the guided W020 bracket returns exactly partition_point's
    /// answer on a dense sweep, the grid points themselves, the ends and beyond; the inverse
    /// table's radii are the exact quantiles at its nodes and within 1/TF_NU in CDF between
    /// them, at every entry of a Z11 table.
    #[test]
    fn through_focus_lookups_match_the_tables() {
        let z = ZernikeTerm::new(11, 0.3);
        let tf = ThroughFocus::new(&|r| z.eval(r, 0.0).0, &tf_j0_table());
        let n = tf.w020.len();
        let plain_bracket = |w: f64| {
            let w = w.clamp(-TF_MAX_W020, TF_MAX_W020);
            tf.w020.partition_point(|&g| g <= w).clamp(1, n - 1) - 1
        };
        let mut ws: Vec<f64> = (0..200_000).map(|i| -25.0 + 50.0 * ((i as f64 * 0.618_033_988_749_895) % 1.0)).collect();
        ws.extend(tf.w020.iter().copied());
        ws.extend(tf.w020.iter().map(|w| w - 1e-15));
        ws.extend(tf.w020.iter().map(|w| w + 1e-15));
        ws.extend([-TF_MAX_W020, TF_MAX_W020, 0.0, -0.0, 1e300, -1e300]);
        for &w in &ws {
            assert_eq!(tf.bracket(w).0, plain_bracket(w), "w020 = {w}");
        }
        // The inverse table: its nodes are the exact quantiles, and an interpolated radius's
        // exact CDF value (continuous: uniform in area inside an interval) is within 1/TF_NU of
        // its quantile (plus the f32 rounding of the nodes, ≤ 1e-6 in CDF here).
        let cdf_at = |cdf: &[f64], v: f64| {
            let j = ((v / TF_DV) as usize).min(TF_NV - 1);
            let (v0, v1) = (j as f64 * TF_DV, (j + 1) as f64 * TF_DV);
            cdf[j] + (cdf[j + 1] - cdf[j]) * ((v * v - v0 * v0) / (v1 * v1 - v0 * v0)).clamp(0.0, 1.0)
        };
        let us: Vec<f64> = (0..4000).map(|i| (i as f64 * 0.618_033_988_749_895) % 1.0).chain([0.0, 1.0 - f64::EPSILON]).collect();
        let mut worst = 0.0f64;
        for (k, &w) in tf.w020.iter().enumerate() {
            let cdf = tf.radial_cdf(k);
            for j in (0..=TF_NU).step_by(97) {
                let exact = quantile_of(cdf, j as f64 / TF_NU as f64);
                assert!((tf.inverse[k * (TF_NU + 1) + j] as f64 - exact).abs() <= 1e-6 * exact.max(1.0), "entry {k}, node {j}");
            }
            for &u in &us {
                worst = worst.max((cdf_at(cdf, tf.ee_radius(w, u)) - u).abs());
            }
        }
        eprintln!("inverse table: worst |CDF(radius(u)) − u| = {worst:.2e} (bound 1/TF_NU = {:.2e})", 1.0 / TF_NU as f64);
        assert!(worst <= 1.0 / TF_NU as f64 + 1e-6, "{worst}");
    }

    /// The turn's sine and cosine agree with libm's to 1e-15 (≈ 4 ulps of 1: the two round the
    /// angle differently, 2πb against (4b − q)·π/2, each ≤ 4.4e-16 in argument) on a dense set of
    /// b in [0, 1), the quadrant edges and the folds at π/4 included, and are exact at the
    /// quadrant edges' zeros.
    #[test]
    fn sin_cos_turn_matches_libm() {
        let mut bs: Vec<f64> = (0..1_000_000).map(|i| (i as f64 * 0.618_033_988_749_895) % 1.0).collect();
        for k in 0..8 {
            let e = k as f64 / 8.0;
            bs.extend([e, e + 1e-17, (e - 1e-16).max(0.0)]);
        }
        bs.push(1.0 - f64::EPSILON / 2.0);
        let mut worst = 0.0f64;
        for &b in &bs {
            let (s, c) = sin_cos_turn(b);
            let (s0, c0) = (2.0 * std::f64::consts::PI * b).sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        }
        eprintln!("sin_cos_turn: worst |Δ| against libm {worst:.2e}");
        assert!(worst < 1e-15, "{worst}");
        assert_eq!(sin_cos_turn(0.0), (0.0, 1.0));
        assert_eq!(sin_cos_turn(0.25), (1.0, -0.0));
    }

    /// J0 against its integral J0(x) = (1/π) ∫₀^π cos(x sin t) dt (trapezoid on the periodic
    /// integrand: exact to rounding with 4000 nodes for x ≤ 500) across the series / asymptotic
    /// switch at 12, to 1e-9.
    #[test]
    fn bessel_j0_matches_its_integral() {
        let m = 4000;
        for i in 0..=2000 {
            let x = i as f64 * 0.2;
            let s: f64 = (0..m).map(|k| (x * (std::f64::consts::PI * k as f64 / m as f64).sin()).cos()).sum::<f64>() / m as f64;
            assert!((bessel_j0(x) - s).abs() < 1e-9, "x = {x}: {} vs {s}", bessel_j0(x));
        }
    }

    /// The through-focus table's in-focus disk is the Airy pattern: its encircled energy
    /// (table CDF × the energy inside the table) equals 1 − J0²(πv) − J1²(πv) (Born & Wolf §8.5.2;
    /// J_n by the trapezoid rule on (1/π)∫₀^π cos(nt − x sin t) dt) within 1e-3 at 0.5 … 20 λN,
    /// and it leaves out < 0.3 % beyond 112 λN (the Airy tail there: 2/(π² 112) = 0.18 %).
    /// Prints the build time per wavelength.
    #[test]
    fn through_focus_in_focus_is_airy() {
        let t0 = std::time::Instant::now();
        let j0 = tf_j0_table();
        let t1 = std::time::Instant::now();
        let tf = ThroughFocus::new(&|_| 0.0, &j0);
        let t2 = std::time::Instant::now();
        eprintln!("J0 table {:.3} s, tables of {} W020 values {:.3} s", (t1 - t0).as_secs_f64(), tf.w020.len(), (t2 - t1).as_secs_f64());
        let i = tf.w020.iter().position(|&w| w == 0.0).unwrap();
        let jn = |n: f64, x: f64| {
            let m = 4000;
            (0..m).map(|k| { let t = std::f64::consts::PI * k as f64 / m as f64; (n * t - x * t.sin()).cos() }).sum::<f64>() / m as f64
        };
        let inside = 1.0 - tf.outside[i];
        for k in [8usize, 16, 20, 32, 80, 160, 320] {
            let v = k as f64 * TF_DV;
            let x = std::f64::consts::PI * v;
            let want = 1.0 - jn(0.0, x).powi(2) - jn(1.0, x).powi(2);
            let got = tf.radial_cdf(i)[k] * inside;
            eprintln!("EE({v:.3} λN) = {got:.5}, Airy {want:.5}");
            assert!((got - want).abs() < 1e-3, "v = {v}: {got} vs {want}");
        }
        assert!(tf.outside[i] < 0.003 && tf.outside[i] > 0.0, "{}", tf.outside[i]);
    }

    /// The W020 grid: symmetric, ascending, from −TF_MAX_W020 to TF_MAX_W020 with 0 once, in
    /// the documented steps (the ends must be grid points: the tables' edge cases are tested at
    /// ±8 waves).
    #[test]
    fn w020_grid_is_symmetric_and_spans_the_tables() {
        let g = tf_w020_grid();
        assert_eq!((g[0], g[g.len() - 1]), (-TF_MAX_W020, TF_MAX_W020));
        assert!(g.windows(2).all(|w| w[1] > w[0]), "strictly ascending");
        assert_eq!(g.iter().filter(|&&w| w == 0.0).count(), 1);
        assert!(g.iter().zip(g.iter().rev()).all(|(a, b)| *a == -*b));
        assert_eq!(g.len(), 2 * (32 + 16 + 48 + 64) + 1);
    }

    /// The FFT against a direct DFT on a random-ish vector.
    #[test]
    fn fft_matches_dft() {
        let n = 16;
        let re0: Vec<f64> = (0..n).map(|i| ((i * 7 + 3) % 11) as f64 - 5.0).collect();
        let im0: Vec<f64> = (0..n).map(|i| ((i * 5 + 1) % 7) as f64 - 3.0).collect();
        let (mut re, mut im) = (re0.clone(), im0.clone());
        fft_in_place(&mut re, &mut im, 1.0);
        for k in 0..n {
            let (mut sr, mut si) = (0.0, 0.0);
            for j in 0..n {
                let a = 2.0 * std::f64::consts::PI * (k * j) as f64 / n as f64;
                sr += re0[j] * a.cos() - im0[j] * a.sin();
                si += re0[j] * a.sin() + im0[j] * a.cos();
            }
            assert!((re[k] - sr).abs() < 1e-10 && (im[k] - si).abs() < 1e-10, "bin {k}");
        }
    }
}
