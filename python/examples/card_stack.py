"""The paper's card stack from Python: a 13-frame lens-tilt sweep of the bundled card scene at
low resolution, its frames, the per-card focus curves and the omnifocus image, in one PNG.

    python python/examples/card_stack.py [--scale 16] [--spp 8] [--out reference/results/python_card_stack.png]

Per card (segmented by the reference pose's ground-truth depth), two focus curves over the tilt:
the ground-truth blur diameter (mean circle of confusion, px, from `Scene.sweep`'s ground truth)
and an image sharpness (mean squared Laplacian of the frame's smoothed luminance); each card is sharpest
where its blur is smallest. The fused image is `tiltlens.fuse` of the registered stack.
"""

import argparse
from pathlib import Path

import numpy as np

import tiltlens

REPO = Path(__file__).resolve().parents[2]


def box3(x):
    p = np.pad(x, 1, mode="edge")
    return sum(p[1 + dy : p.shape[0] - 1 + dy, 1 + dx : p.shape[1] - 1 + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) / 9


def laplacian_energy(lum, mask):
    # Smoothed first: at a few spp the Monte Carlo noise (largest where the pupil blur is
    # largest) would otherwise dominate the Laplacian and rank blurred cards as sharp.
    lum = box3(box3(lum))
    l = np.zeros_like(lum)
    l[1:-1, 1:-1] = lum[:-2, 1:-1] + lum[2:, 1:-1] + lum[1:-1, :-2] + lum[1:-1, 2:] - 4 * lum[1:-1, 1:-1]
    return float((l[mask] ** 2).mean()) if mask.any() else float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scale", type=float, default=16.0, help="camera.sensor.scale (16: 211 x 175 px)")
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--out", default=str(REPO / "reference" / "results" / "python_card_stack.png"))
    a = ap.parse_args()

    import tomllib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cards = REPO / "scenes" / "cards" / "cards.toml"
    with open(cards, "rb") as f:
        d = tomllib.load(f)
    d["camera"]["sensor"]["scale"] = a.scale
    d.pop("output")
    scene = tiltlens.Scene.from_dict(d, base_dir=cards.parent)
    sw = scene.sweep(spp=a.spp, progress=lambda k, n: print(f"\r{k}/{n} images", end="", flush=True))
    print()
    fused = tiltlens.fuse(sw.stack, sw.homographies, method="pyramid")

    # Cards by depth along the chief ray (queen 800 mm, king 1000 mm, jack 1200 mm from the
    # first lens surface; the depth is from the entrance pupil, 16 mm further back).
    names = {"queen (800 mm)": (700, 900), "king (1000 mm)": (900, 1100), "jack (1200 mm)": (1100, 1300)}
    lum = sw.stack @ np.array([0.2126, 0.7152, 0.0722], dtype=np.float32)
    curves = {}
    for name, (lo, hi) in names.items():
        coc, sharp = [], []
        for k in range(len(sw.values)):
            m = (sw.depth[k] > lo) & (sw.depth[k] < hi)
            coc.append(float(sw.coc[k][m].mean()) if m.any() else np.nan)
            sharp.append(laplacian_energy(lum[k], m))
        curves[name] = (np.array(coc), np.array(sharp))

    n = len(sw.values)
    fig = plt.figure(figsize=(14, 9), layout="constrained")
    gs = fig.add_gridspec(3, 7)
    show = lambda img: np.clip(img, 0, 1) ** (1 / 2.2)
    for i, k in enumerate(np.linspace(0, n - 1, 7).round().astype(int)):
        ax = fig.add_subplot(gs[0, i])
        ax.imshow(show(sw.stack[k]))
        ax.set_title(f"frame {k}: {sw.values[k]:+.1f}°", fontsize=9)
        ax.axis("off")
    ax = fig.add_subplot(gs[1:, :2])
    for name, (coc, _) in curves.items():
        ax.plot(sw.values, coc, "o-", label=name)
    ax.set_xlabel("lens tilt_x (deg)")
    ax.set_ylabel("mean ground-truth blur diameter (px)")
    ax.set_title("focus curve: blur (ground truth)")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[1:, 2:4])
    for name, (_, sharp) in curves.items():
        ax.plot(sw.values, sharp / np.nanmax(sharp), "o-", label=name)
    ax.set_xlabel("lens tilt_x (deg)")
    ax.set_ylabel("Laplacian energy / max")
    ax.set_title("focus curve: image sharpness")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(gs[1:, 4:])
    ax.imshow(show(fused["image"]))
    ax.set_title(f"omnifocus (pyramid fusion of {n} registered frames)")
    ax.axis("off")
    fig.suptitle(f"tiltlens from Python: card stack, {sw.stack.shape[2]} x {sw.stack.shape[1]} px, {a.spp} spp")
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    for name, (coc, sharp) in curves.items():
        # The cards lie at y = 0 and the lens turns about x: both curves are symmetric in the tilt.
        print(f"{name}: sharpest at |tilt| = {abs(sw.values[np.nanargmax(sharp)]):.2f} deg, least ground-truth blur at |tilt| = {abs(sw.values[np.nanargmin(coc)]):.2f} deg")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
