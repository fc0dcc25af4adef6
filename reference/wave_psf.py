#!/usr/bin/env python3
"""Independent wave-optics reference: encircled energy of a pupil's Fraunhofer PSF.

Written without the renderer's code (numpy only), to check tiltlens's diffraction
(src/psf.rs) and aperture shapes. The PSF is |FFT{P exp(2 pi i W)}|^2 of the pupil sampled with
--pupil-samples cells across its diameter (each cell's coverage estimated with 8 x 8
sub-samples), zero-padded to --grid cells (padding Q = grid / pupil-samples), so PSF cells are
lambda*N/Q wide (N = image distance / pupil diameter, the working f-number). Radii are reported
in units of lambda*N.

Pupil: the unit disk, or a regular N-gon inscribed in it (vertex 0 at --rotation-deg from +x).
Wavefront (waves): Zernike Standard terms in Noll order and normalisation (Noll 1976:
Z_j = sqrt(n+1) R_n^m (m = 0), sqrt(2(n+1)) R_n^m cos(m theta) for even j, sin for odd j),
W040 rho^4, and defocus W020 rho^2.

Encircled energy EE(r): the PSF mass within radius r of the PSF's geometric centre (the grid
centre; the Zernike terms used here do not shift it), with each cell weighted by the linear
coverage estimate clip((r - rho_cell)/cell + 1/2, 0, 1).

Example (the committed tests/data/wave files are made by reference/make_wave_data.sh):
  /work/venvs/mitsuba/bin/python reference/wave_psf.py --out /tmp/airy.json
"""
import argparse
import json
import math
import sys

import numpy as np


def noll_nm(j):
    """Noll index -> (n, m) with m signed (+ cos for even j, - sin for odd j)."""
    n = 0
    while (n + 1) * (n + 2) // 2 < j:
        n += 1
    # Terms of order n occupy indices n(n+1)/2 + 1 .. (n+1)(n+2)/2; |m| has the parity of n and
    # rises in pairs; within a pair the even j is the cos term.
    k = j - n * (n + 1) // 2 - 1  # 0-based position within the order
    ms = []
    for mm in range(n % 2, n + 1, 2):
        ms += [mm] if mm == 0 else [mm, mm]
    m = ms[k]
    if m == 0:
        return n, 0
    return n, (m if j % 2 == 0 else -m)


def zernike(j, rho, theta):
    n, m = noll_nm(j)
    ma = abs(m)
    r = np.zeros_like(rho)
    for k in range((n - ma) // 2 + 1):
        c = (-1) ** k * math.factorial(n - k) / (
            math.factorial(k) * math.factorial((n + ma) // 2 - k) * math.factorial((n - ma) // 2 - k))
        r = r + c * rho ** (n - 2 * k)
    if m == 0:
        return math.sqrt(n + 1) * r
    ang = np.cos(ma * theta) if m > 0 else np.sin(ma * theta)
    return math.sqrt(2 * (n + 1)) * r * ang


def polygon_inside(x, y, blades, rotation_rad):
    """Inside the regular N-gon inscribed in the unit circle: every edge's half-plane."""
    inside = np.ones_like(x, dtype=bool)
    apothem = math.cos(math.pi / blades)
    for k in range(blades):
        # Edge k joins vertices k and k+1; its outward normal points at their mid-angle.
        a = rotation_rad + (k + 0.5) * 2 * math.pi / blades
        inside &= x * math.cos(a) + y * math.sin(a) <= apothem
    return inside


def pupil_function(args):
    n = args.grid
    m = args.pupil_samples
    dp = 2.0 / m
    half = m // 2 + 1
    idx = np.arange(n // 2 - half, n // 2 + half)
    xc = (idx - n // 2) * dp
    X, Y = np.meshgrid(xc, xc)
    sub = 8
    cover = np.zeros_like(X)
    for sy in range(sub):
        for sx in range(sub):
            x = X + ((sx + 0.5) / sub - 0.5) * dp
            y = Y + ((sy + 0.5) / sub - 0.5) * dp
            if args.blades:
                ins = polygon_inside(x, y, args.blades, math.radians(args.rotation_deg)) & (x * x + y * y <= 1.0 + 1e-12)
            else:
                ins = x * x + y * y <= 1.0
            cover += ins
    cover /= sub * sub
    rho = np.hypot(X, Y)
    theta = np.arctan2(Y, X)
    w = args.defocus_waves * rho ** 2 + args.w040 * rho ** 4
    for term in args.zernike:
        j, c = term.split(":")
        w = w + float(c) * zernike(int(j), rho, theta)
    field = np.zeros((n, n), dtype=complex)
    field[np.ix_(idx, idx)] = cover * np.exp(2j * math.pi * w)
    return field


def psf(args):
    f = pupil_function(args)
    a = np.fft.fftshift(np.fft.ifft2(np.fft.ifftshift(f)))
    i = np.abs(a) ** 2
    return i / i.sum()


def convolve_geometric_defocus(intensity, q, w020):
    """The renderer's approximation: best-focus PSF convolved with the geometric defocus blur, a
    uniform disk of radius 4 W020 lambda*N (transverse ray aberration of W020 rho^2: |eps| =
    (u/r_p) lambda 2 W020 rho, u/r_p = 2N). Circular convolution by FFT (the grid is wide)."""
    n = intensity.shape[0]
    c = (np.arange(n) - n // 2) / q
    X, Y = np.meshgrid(c, c)
    radius = 4.0 * abs(w020)
    # Disk coverage per cell, 4 x 4 sub-samples.
    disk = np.zeros_like(X)
    for sy in range(4):
        for sx in range(4):
            disk += np.hypot(X + ((sx + 0.5) / 4 - 0.5) / q, Y + ((sy + 0.5) / 4 - 0.5) / q) <= radius
    disk /= disk.sum()
    out = np.real(np.fft.ifft2(np.fft.fft2(np.fft.ifftshift(intensity)) * np.fft.fft2(np.fft.ifftshift(disk))))
    out = np.fft.fftshift(np.clip(out, 0.0, None))
    return out / out.sum()


def encircled_energy(intensity, q, radii):
    n = intensity.shape[0]
    c = (np.arange(n) - n // 2) / q  # cell centres in lambda*N
    X, Y = np.meshgrid(c, c)
    rc = np.hypot(X, Y)
    cell = 1.0 / q
    out = []
    for r in radii:
        wgt = np.clip((r - rc) / cell + 0.5, 0.0, 1.0)
        out.append(float((intensity * wgt).sum()))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blades", type=int, default=0, help="0 = disk, N >= 3 = regular N-gon")
    p.add_argument("--rotation-deg", type=float, default=0.0)
    p.add_argument("--zernike", action="append", default=[], help="NOLL:WAVES, repeatable")
    p.add_argument("--w040", type=float, default=0.0, help="spherical aberration (waves)")
    p.add_argument("--defocus-waves", type=float, default=0.0, help="W020 (waves)")
    p.add_argument("--convolve-defocus-waves", type=float, default=0.0,
                   help="instead of exact defocus: convolve the PSF with the geometric blur of this W020")
    p.add_argument("--grid", type=int, default=2048)
    p.add_argument("--pupil-samples", type=int, default=256)
    p.add_argument("--r-max", type=float, default=8.0, help="largest radius (lambda N)")
    p.add_argument("--radii", type=int, default=161)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    q = args.grid / args.pupil_samples
    radii = [args.r_max * k / (args.radii - 1) for k in range(args.radii)]
    i = psf(args)
    if args.convolve_defocus_waves:
        i = convolve_geometric_defocus(i, q, args.convolve_defocus_waves)
    ee = encircled_energy(i, q, radii)
    doc = {
        "command": "reference/wave_psf.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "units": "radius in lambda*N (N = image distance / exit-pupil diameter)",
        "blades": args.blades,
        "rotation_deg": args.rotation_deg,
        "zernike": args.zernike,
        "w040": args.w040,
        "defocus_waves": args.defocus_waves,
        "convolve_defocus_waves": args.convolve_defocus_waves,
        "grid": args.grid,
        "pupil_samples": args.pupil_samples,
        "radius_lambda_n": radii,
        "encircled_energy": ee,
    }
    with open(args.out + ".tmp", "w") as fh:
        json.dump(doc, fh, indent=1)
    import os
    os.replace(args.out + ".tmp", args.out)


if __name__ == "__main__":
    main()
