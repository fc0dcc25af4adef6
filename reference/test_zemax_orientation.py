#!/usr/bin/env python3
"""The orientation of the paper's Zemax frames, asserted (README "Our stack beside the paper's
Zemax stack"; issue 11, item 6), plus self-tests of the measuring tools in zemax_measure.py.

    $(bash reference/setup_venv.sh | tail -1) reference/test_zemax_orientation.py [--bin target/release/tiltlens]

Renders frames 0 (−8°) and 12 (+8°) of scenes/cards/cards_zemax_geometric.toml at the Zemax grid
(845 x 700) with 8 spp (a few seconds), registers them, and checks against the Zemax frames:
  * the card layout and faces match the Zemax frames rotated by 180° (not mirrored);
  * the sharp band on every card sits on the same half as in Zemax frame 12 − k rotated by 180°,
    and on the opposite half of Zemax frame k rotated by 180° — i.e. Zemax's tilt labels have the
    opposite sign to the paper's (our) convention.
Either finding reversed (a renderer whose tilt or image rows flipped, a wrong transform of the
Zemax frames) fails. The bounds are the measured values with stated margins; the render is
deterministic (same scene, seed, spp → same bytes), so they cover platform float differences.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import zemax_measure as zm  # noqa: E402
from common import read_exr_rgb  # noqa: E402


def self_tests():
    # LoG of l = x² (+ any linear term) is 2 everywhere away from the edges: the filter's
    # normalisation, which the focus ratios rely on only through its shape, is right.
    y, x = np.mgrid[0:40, 0:40].astype(np.float64)
    f = zm.abs_log(0.01 * x * x + 0.3 * y, 1.5)
    assert abs(f[10:30, 10:30].mean() - 0.02) < 0.02 * 0.01, f[10:30, 10:30].mean()
    # Transforms: a marker at the top-left goes where each transform says.
    img = np.zeros((4, 6, 3))
    img[0, 0] = 1
    for t, (r, c) in {"identity": (0, 0), "rot180": (3, 5), "fliplr": (0, 5), "flipud": (3, 0)}.items():
        assert zm.transform(img, t)[r, c, 0] == 1, t
    # Band centroid: all focus in the bottom band → +0.875 (its centre) for 8 bands.
    p = np.zeros(8)
    p[-1] = 1
    assert abs(zm.band_centroid(p) - 0.875) < 1e-12
    # Bilinear warp: H = frame → reference shift by (+2, −3) px moves content that way exactly.
    a = np.random.default_rng(1).random((20, 30, 1)).astype(np.float32)
    h = [[1, 0, 2], [0, 1, -3], [0, 0, 1]]
    w = zm.warp_bilinear(a, h)
    assert np.allclose(w[0:17, 2:30], a[3:20, 0:28], atol=1e-6)
    # The Huygens PSF of zemax_huygens_sampling.py, 80 % encircled-energy radius on the Zemax
    # grid (whole texels, so coarse): with fine sampling a 90 µm blur's is the geometric disk's
    # (R·√0.8) within 10 %; the 32-pixel box truncates it and 64 x 64 sampling lets its replicas
    # in (the artefacts of the README's table), each by more than 15 %.
    import zemax_huygens_sampling as zh
    def ee80_px(psf):
        r = psf.shape[0] // 2
        yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
        rr = np.hypot(xx, yy).ravel()
        o = np.argsort(rr, kind="stable")
        return float(rr[o][np.searchsorted(np.cumsum(psf.ravel()[o]), 0.8)])
    want = 45.0 / (zh.PIXEL_MM * 4e3) * np.sqrt(0.8)
    fine, cut, replicas = (ee80_px(zh.huygens_psf_grid(90e-3, s, n)) for s, n in ((128, 128), (64, 32), (64, 64)))
    assert abs(fine / want - 1) < 0.10, (fine, want)
    assert cut < 0.85 * want and replicas > 1.15 * want, (cut, replicas, want)
    print("zemax_measure self-tests: ok")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(zm.ROOT, "target", "release", "tiltlens"))
    a = ap.parse_args()
    self_tests()
    if not os.path.isfile(a.bin):
        raise SystemExit(f"test_zemax_orientation.py: {a.bin} not found: run `cargo build --release` first")
    scene = os.path.join(zm.ROOT, "scenes", "cards", "cards_zemax_geometric.toml")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cards")
        for rng in ("0..1", "12..13"):
            subprocess.run([a.bin, "sweep", scene, "--out", out, "--spp", "8", "--frames", rng, "-q"], check=True, stdout=subprocess.DEVNULL)
        m = json.load(open(os.path.join(out, "manifest.json")))
        tone = zm.scene_tone(m, out)  # "linear": the scene reads the bitmaps as Zemax did
        ours = {}
        for k in (0, 12):
            codes = zm.to_codes(read_exr_rgb(os.path.join(out, "frames", f"frame_{k:03d}.exr")), tone).astype(np.float32)
            ours[k] = np.clip(np.round(zm.warp_bilinear(codes, m["frames"][k]["homography"]["to_reference_px"])), 0, 255) / 255.0
    zem = zm.load_zemax()
    cam = zm.camera_numbers(m)
    h, w = ours[0].shape[:2]
    assert (h, w) == zem[0].shape[:2], "the test scene must render on the Zemax grid (scale 4)"
    boxes = zm.card_boxes(cam, w, h, cam["pitch"])

    # Layout and faces, on the mean of the two frames of each stack (the moving band averages).
    mo = zm.lum((ours[0] + ours[12]) / 2)
    mz = {t: zm.lum((zm.transform(zem[0], t) + zm.transform(zem[12], t)) / 2) for t in ("identity", "rot180", "fliplr", "flipud")}
    layout = {t: zm.ncc(mo, v) for t, v in mz.items()}
    print("layout NCC:", {t: round(v, 3) for t, v in layout.items()})
    # Measured (13-frame means, 32 spp): rot180 0.978, fliplr 0.889, identity 0.287, flipud 0.270.
    # Only rot180 and fliplr put the queen (nearest, largest) on the left; rot180 must win.
    assert layout["rot180"] > 0.9 and layout["rot180"] > layout["fliplr"] + 0.03, layout
    assert max(layout["identity"], layout["flipud"]) < 0.5, layout
    for n, (x0, y0, x1, y1) in boxes.items():
        f_rot = zm.ncc(mo[y0:y1, x0:x1], mz["rot180"][y0:y1, x0:x1])
        f_lr = zm.ncc(mo[y0:y1, x0:x1], mz["fliplr"][y0:y1, x0:x1])
        print(f"{n} face NCC: rot180 {f_rot:.3f}, fliplr {f_lr:.3f}")
        # Measured here (frames 0 + 12, 8 spp) 0.926–0.944 vs 0.47–0.61 with the scene's linear
        # texture codes (Zemax's tone), 0.915–0.935 vs 0.47–0.59 with sRGB-decoded textures
        # (13-frame means at 32 spp, sRGB: 0.97–0.98 vs 0.42–0.60): the faces are not mirrored, so
        # "mirrored left-right with each bitmap flipped in place" would need mirrored bitmaps,
        # which these are not.
        assert f_rot > 0.85 and f_lr < 0.75, (n, f_rot, f_lr)

    # The sharp band: ours at frame k vs Zemax at 12 − k (and at k), both rotated 180°.
    worst_match, worst_gap = 0.0, np.inf
    for k in (0, 12):
        fo = zm.abs_log(zm.lum(ours[k]))
        for j, label in ((12 - k, "Zemax 12−k"), (k, "Zemax k")):
            z = zm.transform(zem[j], "rot180")
            fz = zm.abs_log(zm.lum(z))
            for n, b in boxes.items():
                co = zm.band_centroid(zm.band_profile(ours[k], b, flog=fo))
                cz = zm.band_centroid(zm.band_profile(z, b, flog=fz))
                print(f"frame {k:2d} {n:5s}: ours {co:+.2f}, {label} {cz:+.2f}")
                if j == 12 - k:
                    worst_match = max(worst_match, abs(co - cz))
                    assert np.sign(co) == np.sign(cz), f"frame {k} {n}: band on opposite halves vs Zemax frame {j}"
                else:
                    worst_gap = min(worst_gap, abs(co - cz))
                    assert np.sign(co) != np.sign(cz), f"frame {k} {n}: band on the same half as Zemax frame {j}"
    print(f"band centroid: worst |ours − Zemax(12−k)| {worst_match:.3f}, smallest |ours − Zemax(k)| {worst_gap:.3f}")
    # Measured here (8 spp): worst 0.099, smallest gap of the other pairing 0.563, with the
    # scene's linear texture codes (Zemax's tone, texture_color_space = "linear"); with sRGB-decoded
    # textures 0.206 (the queen, the most defocused card at ±8°, whose band profile the Monte
    # Carlo noise floor flattens: 0.10 at 32 spp) and 0.536. Bounds: 0.3 (1.5x the worst measured
    # either way) and 0.4 (0.75x the smallest gap): the two pairings stay apart with room for
    # float differences between platforms.
    assert worst_match < 0.3, worst_match
    assert worst_gap > 0.4, worst_gap
    print("Zemax orientation: ok (raw sensor images, rotated 180°; Zemax frame k = paper tilt −α_k)")


if __name__ == "__main__":
    main()
