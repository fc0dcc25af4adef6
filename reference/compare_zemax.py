#!/usr/bin/env python3
"""Our registered card stack beside the paper's registered Zemax stack, same frames, same crop.

    $(bash reference/setup_venv.sh | tail -1) reference/compare_zemax.py DATASET \
        [--zemax reference/zemax-stack] [--out reference/results/cards_vs_zemax.png]

DATASET is a `tiltlens sweep` directory at the Zemax grid (845 x 700, `scale = 4`) after
`tiltlens fuse` (which writes DATASET/fused/registered/frame_XXX.png). The Zemax frames are raw
sensor images, i.e. rotated by 180° relative to our upright images (CONVENTIONS.md); they are
rotated back here. Also prints, per frame, a sharpness score of each card region in both stacks
(mean |Laplacian| of the luminance inside the card's bounding box), so the moving sharp band can be
compared as numbers, not only by eye.
"""
import argparse
import json
import os

import matplotlib
matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))


def lum(img):
    img = img[..., :3].astype(np.float64)
    return 0.2126 * img[..., 0] + 0.7152 * img[..., 1] + 0.0722 * img[..., 2]


def sharpness(l, box):
    x0, y0, x1, y1 = box
    r = l[y0:y1, x0:x1]
    lap = np.abs(4 * r[1:-1, 1:-1] - r[:-2, 1:-1] - r[2:, 1:-1] - r[1:-1, :-2] - r[1:-1, 2:])
    return float(lap.mean())


def card_boxes(manifest, w, h):
    """Card bounding boxes (pixels, upright) from the card geometry and the reference camera."""
    cards = {"queen": (-70.0, -800.0), "king": (0.0, -1000.0), "jack": (70.0, -1200.0)}
    cam = manifest["camera"]
    lens = cam["lens"]
    pitch = manifest["pixel_mapping"]["pixel_pitch_mm"]
    zs = cam["sensor_distance_mm"]
    piv = cam["pivot_from_reference_mm"]
    boxes = {}
    for name, (cx, cz) in cards.items():
        # Untilted m_p-general chief-ray projection (Eq. 12 with no tilts), inset 10 % so the box
        # holds only the card face.
        pts = []
        for dx in (-32 * 0.8, 32 * 0.8):
            for dy in (-44.5 * 0.8, 44.5 * 0.8):
                x = np.array([cx + dx, dy, cz - piv])
                v = x - np.array([0, 0, lens["entrance_pupil_mm"]])
                v[2] *= lens["pupil_magnification"]
                s = (zs - lens["exit_pupil_mm"]) / v[2]
                xi, yi = s * v[0], s * v[1]
                pts.append((w / 2 - xi / pitch, h / 2 + yi / pitch))
        pts = np.array(pts)
        x0, y0 = np.clip(pts.min(0), 0, [w - 1, h - 1]).astype(int)
        x1, y1 = np.clip(pts.max(0), 0, [w, h]).astype(int)
        boxes[name] = (x0, y0, x1, y1)
    return boxes


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset")
    ap.add_argument("--zemax", default=os.path.join(HERE, "zemax-stack"))
    ap.add_argument("--out", default=os.path.join(HERE, "results", "cards_vs_zemax.png"))
    ap.add_argument("--frames", default="0,3,6,9,12")
    a = ap.parse_args()
    # Missing inputs: one line saying what to do, not a traceback.
    need = [(os.path.join(a.dataset, "manifest.json"), "run `tiltlens sweep scenes/cards/cards.toml --out DATASET --fuse` first"),
            (os.path.join(a.dataset, "fused", "registered", "frame_000.png"), "run `tiltlens fuse DATASET` first"),
            (os.path.join(a.zemax, "frame_000.png"), "give --zemax DIR (the stack ships in reference/zemax-stack)")]
    for path, fix in need:
        if not os.path.isfile(path):
            raise SystemExit(f"compare_zemax.py: {path} not found: {fix}")
    m = json.load(open(os.path.join(a.dataset, "manifest.json")))
    frames = [int(k) for k in a.frames.split(",")]
    ours = {k: mpimg.imread(os.path.join(a.dataset, "fused", "registered", f"frame_{k:03d}.png")) for k in range(len(m["frames"]))}
    zem = {k: np.rot90(mpimg.imread(os.path.join(a.zemax, f"frame_{k:03d}.png")), 2) for k in range(len(m["frames"]))}
    h, w = ours[0].shape[:2]
    if zem[0].shape[:2] != (h, w):
        raise SystemExit(f"our frames are {w}x{h}, the Zemax frames {zem[0].shape[1]}x{zem[0].shape[0]}: render at scale 4")
    # Same crop for both: the band of rows holding the cards.
    y0, y1 = int(0.18 * h), int(0.82 * h)
    fig, axes = plt.subplots(len(frames), 2, figsize=(9, 2.6 * len(frames)))
    for r, k in enumerate(frames):
        ang = m["frames"][k]["value"]
        for c, (img, who) in enumerate(((ours[k], "tiltlens"), (zem[k], "Zemax (rotated 180°)"))):
            ax = axes[r, c]
            ax.imshow(np.clip(img[y0:y1, :, :3], 0, 1))
            ax.set_title(f"frame {k:03d}, lens tilt {ang:+.2f}°: {who}", fontsize=8)
            ax.axis("off")
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    fig.savefig(a.out, dpi=80)
    boxes = card_boxes(m, w, h)
    rows = []
    for k in range(len(m["frames"])):
        lo, lz = lum(ours[k]), lum(zem[k])
        rows.append({"frame": k, "tilt_deg": m["frames"][k]["value"],
                     **{f"{n}_tiltlens": sharpness(lo, b) for n, b in boxes.items()},
                     **{f"{n}_zemax": sharpness(lz, b) for n, b in boxes.items()}})
    print(f"{'frame':>5} {'tilt':>7} | " + " ".join(f"{n + ' ours':>11} {n + ' zemax':>11}" for n in boxes))
    for r in rows:
        print(f"{r['frame']:>5} {r['tilt_deg']:>+7.2f} | " + " ".join(f"{r[n + '_tiltlens']:>11.4f} {r[n + '_zemax']:>11.4f}" for n in boxes))
    best = {n: (int(np.argmax([r[n + "_tiltlens"] for r in rows])), int(np.argmax([r[n + "_zemax"] for r in rows]))) for n in boxes}
    print("sharpest frame per card (tiltlens, Zemax):", best)
    json.dump({"boxes": {n: list(map(int, b)) for n, b in boxes.items()}, "rows": rows, "sharpest": best},
              open(os.path.splitext(a.out)[0] + ".json", "w"), indent=1)
    print("wrote", a.out)


if __name__ == "__main__":
    main()
