#!/usr/bin/env python3
"""Can OpticStudio's Huygens PSF sampling explain the ±8° king (README "How wide Zemax's blur
is, band by band")? A numerical experiment, written without the renderer's code.

Zemax's fitted blur there is ≈ 0.7x the geometric CoC for CoC 18–58 µm and the geometric one
from ≈ 71 µm up. Image Simulation uses a Huygens PSF (pupil sampling S x S, image sampling
N x N; the authors: 64 x 64 both). Two sampling artefacts change a wide PSF: the discrete pupil
sum repeats the PSF with period λ·N_w·S in the image (replicas entering the N x N box), and the
box itself truncates it. This script computes that Huygens PSF of pure defocus (W020 ρ²,
W020 = D / (8 λ N_w) waves for a geometric CoC of diameter D), box-integrated onto the Zemax
grid (4 full-resolution pixels of 1.78 µm), blurs the king's all-in-focus face with it and fits
the uniform disk exactly as `zemax_blur_fit.py` does (least squares over diameters, gain and
offset free). The same fit of a geometric disk of diameter D is the check of the method.

    $(bash reference/setup_venv.sh | tail -1) reference/zemax_huygens_sampling.py DS [--out OUT.json]

DS: a sweep of `scenes/cards/cards_zemax_geometric.toml` with its `pin_grid.png` (made by
`zemax_blur_fit.py`; any frame range; the pinhole reference is what is used). Settings: (S, N)
= (64, 64) the authors', (32, 64), (64, 32), (128, 128); λ = 0.55 µm, N_w = 2.459 (F/2.4 at the
king's 1 m, m_p = 1). About 4 min.
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import zemax_measure as zm

LAMBDA_MM = 0.55e-3
N_W = 2.459
PIXEL_MM = 1.78e-3      # full-resolution pixel; the Zemax grid is 4 of them
SETTINGS = [(64, 64), (32, 64), (64, 32), (128, 128)]
D_UM = [10, 18, 25, 33, 40, 47, 54, 58, 62, 66, 71, 80, 90, 100]


def huygens_psf_grid(d_mm, s, n):
    """The Huygens PSF of defocus giving a geometric CoC of diameter d_mm, summed over an s x s
    pupil grid, on an n x n box of full-resolution pixels, box-integrated 4 x 4 onto the Zemax
    grid: an odd-sized kernel centred on its middle texel (17 x 17 for n = 64)."""
    w020 = d_mm / (8 * LAMBDA_MM * N_W)
    u = (np.arange(s) + 0.5) / s * 2 - 1
    px, py = np.meshgrid(u, u)
    inside = px**2 + py**2 <= 1
    px, py = px[inside], py[inside]
    a = np.exp(2j * np.pi * w020 * (px**2 + py**2))
    # Full-resolution pixel centres, (2k + 1) Zemax texels wide and centred on the middle one;
    # points outside the n x n box are zero (the truncation).
    k = n // 8 + 1
    m = (2 * k + 1) * 4
    xs = (np.arange(m) - (m - 1) / 2) * PIXEL_MM
    na = 1 / (2 * N_W)
    ex = np.exp(-2j * np.pi * np.outer(xs, px) * na / LAMBDA_MM)
    ey = np.exp(-2j * np.pi * np.outer(xs, py) * na / LAMBDA_MM)
    field = np.einsum('ip,jp,p->ji', ex, ey, a, optimize=True)
    psf = np.abs(field) ** 2
    inbox = np.abs(xs) <= n * PIXEL_MM / 2
    psf *= inbox[None, :] & inbox[:, None]
    q = psf.reshape(2 * k + 1, 4, 2 * k + 1, 4).sum((1, 3))
    return q / q.sum()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('dataset')
    ap.add_argument('--out')
    args = ap.parse_args()
    m = json.load(open(os.path.join(args.dataset, 'manifest.json')))
    cam = zm.camera_numbers(m)
    pitch_um = cam['pitch'] * 4 * 1e3
    pin = zm.lum(zm.load_png01(os.path.join(args.dataset, 'pin_grid.png')))
    x0, y0, x1, y1 = zm.card_boxes(cam, pin.shape[1], pin.shape[0], cam['pitch'] * 4)['king']
    M = 30
    P = pin[y0 - M:y1 + M, x0 - M:x1 + M].astype(np.float64)
    grid = np.linspace(0.0, 24.0, 97)
    blurred = [zm.fft_convolve(P, zm.blur_kernel('disk', s))[M:-M, M:-M] for s in grid]

    def fitted_disk(img):
        tgt = img[M:-M, M:-M].ravel()
        errs = []
        for B in blurred:
            A = np.stack([B.ravel(), np.ones(B.size)], 1)
            coef, *_ = np.linalg.lstsq(A, tgt, rcond=None)
            errs.append(np.mean((A @ coef - tgt) ** 2))
        return float(grid[int(np.argmin(errs))])

    out = {'lambda_um': LAMBDA_MM * 1e3, 'n_w': N_W, 'zemax_px_um': pitch_um, 'settings': []}
    for s, n in SETTINGS:
        row = {'pupil_sampling': s, 'image_sampling': n, 'replica_period_um': LAMBDA_MM * N_W * s * 1e3,
               'box_um': n * PIXEL_MM * 1e3, 'points': []}
        print(f"pupil {s} x {s}, image {n} x {n}: replica period {row['replica_period_um']:.1f} µm, box {row['box_um']:.1f} µm")
        print('  CoC µm  CoC px  Huygens fit px  ratio  geometric-disk fit px')
        for d in D_UM:
            coc = d / pitch_um
            fh = fitted_disk(zm.fft_convolve(P, huygens_psf_grid(d * 1e-3, s, n)))
            fg = fitted_disk(zm.fft_convolve(P, zm.blur_kernel('disk', coc)))
            row['points'].append({'coc_um': d, 'coc_px': coc, 'huygens_fit_px': fh, 'geometric_fit_px': fg})
            print(f'  {d:6d}  {coc:6.2f}  {fh:14.2f}  {fh / coc:5.2f}  {fg:8.2f}', flush=True)
        out['settings'].append(row)
    if args.out:
        with open(args.out, 'w') as f:
            json.dump(out, f, indent=1)
        print('wrote', args.out)


if __name__ == '__main__':
    main()
