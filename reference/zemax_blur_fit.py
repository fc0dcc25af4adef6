#!/usr/bin/env python3
"""How wide the Zemax stack's blur is, band by band, against the geometric circle of confusion
(README "The ±8° residual"; issue 11 item 6).

    tiltlens sweep scenes/cards/cards_zemax_geometric.toml --out DS --scale 1 --spp 16 --frames 0..1
    tiltlens sweep scenes/cards/cards_zemax_geometric.toml --out DS --scale 1 --spp 16 --frames 12..13
    tiltlens sweep scenes/cards/cards_zemax_geometric.toml --out DS --scale 1 --spp 16 --frames 6..7
    $(bash reference/setup_venv.sh | tail -1) reference/zemax_blur_fit.py DS K [CARD ...] [--search-shift] [--out OUT.json]

For frame K and each card (king, jack by default), in each of the 8 row bands of the card's
face box (`zemax_measure.card_boxes`, inset 0.8): the blur that turns the all-in-focus pinhole
reference (DS/reference_pinhole.exr, the reference pose, so in the registered frames'
geometry; 8-bit codes in Zemax's linear tone, 4x Lanczos down as the Zemax stack) into the band,
fitted by least squares (gain and offset free) over a uniform disk of diameter D (quarter-res
px, 0.25 px steps) and over a Gaussian of σ, for our frame K (made the Zemax stack's way,
`zemax_measure.zemax_grid_frame`) and for Zemax frame 12 − K rotated 180°. The Zemax card is
first registered to the pinhole by phase correlation and moved by a Fourier sub-pixel shift
(`--search-shift`: a least-squares search of shift and disk over the whole box instead, for
heavily blurred cards where phase correlation fails, e.g. frame 6). Printed beside them: the
median ground-truth CoC of the band (DS/ground_truth, `coc_px` warped like the frame, in
quarter-res px). Our fit recovering the ground-truth CoC is the check of the method.
"""
import argparse
import sys, os, json, numpy as np
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import zemax_measure as zm
import mitsuba as mi
mi.set_variant('scalar_rgb')
from common import read_exr_rgb
from PIL import Image

ap = argparse.ArgumentParser()
ap.add_argument('dataset'); ap.add_argument('frame', type=int); ap.add_argument('cards', nargs='*', default=['king', 'jack'])
ap.add_argument('--search-shift', action='store_true'); ap.add_argument('--out')
args = ap.parse_args()
ds, k, cards = args.dataset, args.frame, args.cards
result = {'dataset': ds, 'frame': k, 'cards': {}}
m = json.load(open(os.path.join(ds, 'manifest.json')))
cam = zm.camera_numbers(m); pitch = cam['pitch'] * 4
z = zm.lum(zm.transform(zm.load_zemax()[zm.FRAMES - 1 - k], 'rot180'))
ours = zm.lum(zm.zemax_grid_frame(ds, m, k))
pp = os.path.join(ds, 'pin_grid.png')
if not os.path.isfile(pp):
    codes = zm.to_codes(read_exr_rgb(os.path.join(ds, 'reference_pinhole.exr')), 'linear')
    Image.fromarray(zm.lanczos_down(codes, 4), 'RGB').save(pp)
pin = zm.lum(zm.load_png01(pp))
gt = np.array(mi.Bitmap(os.path.join(ds, 'ground_truth', f'frame_{k:03d}.exr')))[:, :, 1:2].astype(np.float32)
gw = zm.warp_bilinear(gt, m['frames'][k]['homography']['to_reference_px'])[:, :, 0]
H, W = gw.shape
gq = gw[:H//4*4, :W//4*4].reshape(H//4, 4, W//4, 4).mean((1, 3)) / 4.0

kernel, conv = zm.blur_kernel, zm.fft_convolve

boxes = zm.card_boxes(cam, ours.shape[1], ours.shape[0], pitch)
grid = {'disk': np.linspace(0.0, 24.0, 97), 'gauss': np.linspace(0.05, 8.0, 80)}
for n in cards:
    x0, y0, x1, y1 = boxes[n]
    M = 30
    P = pin[y0-M:y1+M, x0-M:x1+M].astype(np.float64)
    # Register the Zemax card to the pinhole (phase correlation is blur-invariant for symmetric
    # PSFs), then move it by a Fourier sub-pixel shift.
    import zemax_residual as zr
    zb = z[y0-M:y1+M, x0-M:x1+M].astype(np.float64)
    dx, dy = zr.phase_shift(P, zb)
    if args.search_shift:
        # Heavily blurred cards defeat phase correlation: search the shift (and the disk) by
        # least squares over the whole box.
        fy0 = np.fft.fftfreq(zb.shape[0])[:, None]; fx0 = np.fft.fftfreq(zb.shape[1])[None, :]
        Zf = np.fft.fft2(zb)
        best = None
        for s_ in np.linspace(0, 24, 49):
            B = conv(P, kernel('disk', s_))[M:-M, M:-M]
            for ddx in np.arange(-6, 6.01, 0.5):
                for ddy in np.arange(-6, 6.01, 0.5):
                    zz = np.real(np.fft.ifft2(Zf * np.exp(2j*np.pi*(fx0*ddx + fy0*ddy))))[M:-M, M:-M]
                    A = np.stack([B.ravel(), np.ones(B.size)], 1)
                    c, *_ = np.linalg.lstsq(A, zz.ravel(), rcond=None)
                    e = np.mean((A @ c - zz.ravel())**2)
                    if best is None or e < best[0]:
                        best = (e, ddx, ddy, s_)
        _, dx, dy, s_ = best
        print(f'{n}: searched shift ({dx}, {dy}), whole-box disk {s_}')
    fy = np.fft.fftfreq(zb.shape[0])[:, None]; fx = np.fft.fftfreq(zb.shape[1])[None, :]
    zs = np.real(np.fft.ifft2(np.fft.fft2(zb) * np.exp(2j * np.pi * (fx * dx + fy * dy))))
    zimg = z.astype(np.float64).copy(); zimg[y0-M:y1+M, x0-M:x1+M] = zs
    ob = ours[y0-M:y1+M, x0-M:x1+M].astype(np.float64)
    odx, ody = zr.phase_shift(P, ob)
    print(f'{n}: Zemax shift vs pinhole ({dx:.2f}, {dy:.2f}) px, ours ({odx:.2f}, {ody:.2f}) px')
    edges = np.linspace(y0, y1, 9).round().astype(int)
    blurred = {kind: [conv(P, kernel(kind, s)) for s in grid[kind]] for kind in grid}
    card = result['cards'][n] = {'zemax_shift_px': [float(dx), float(dy)], 'bands': []}
    print(f'frame {k} {n}: band, GT CoC (quarter px), best disk D ours / Zemax (rms), best gauss sigma ours / Zemax (rms)')
    for b, (a, c) in enumerate(zip(edges[:-1], edges[1:])):
        row = [f'{b}', f'{np.median(gq[a:c, x0:x1]):5.2f}']
        fit = {'gt_coc_px': float(np.median(gq[a:c, x0:x1]))}
        for kind in ('disk', 'gauss'):
            for img in (ours, zimg):
                tgt = img[a:c, x0:x1].astype(np.float64)
                best = None
                for s, B in zip(grid[kind], blurred[kind]):
                    pred = B[a - y0 + M:c - y0 + M, M:M + x1 - x0]
                    # gain and offset free (tone, exposure)
                    A = np.stack([pred.ravel(), np.ones(pred.size)], 1)
                    coef, res, *_ = np.linalg.lstsq(A, tgt.ravel(), rcond=None)
                    e = np.sqrt(np.mean((A @ coef - tgt.ravel())**2))
                    if best is None or e < best[1]:
                        best = (s, e)
                row.append(f'{best[0]:5.2f} ({best[1]*255:4.1f})')
                fit[f"{kind}_{'ours' if img is ours else 'zemax'}"] = [float(best[0]), float(best[1] * 255)]
        card['bands'].append(fit)
        print('  ' + '  '.join(row))
if args.out:
    json.dump(result, open(args.out, 'w'), indent=1)
    print('wrote', args.out)
