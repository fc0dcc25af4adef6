#!/usr/bin/env python3
"""Speed against error of the Zemax-grade stack (issue 11): diffraction + Z11 through focus
(`scenes/cards/cards_zemax.toml`) beside its geometric counterpart, Z11 as a ray aberration
(`scenes/cards/cards_zemax_z11_ray.toml`), on the untilted frame.

    bash reference/zemax_speed_vs_error.sh [--quick] [BIN]      # the entry point
    $(bash reference/setup_venv.sh | tail -1) reference/zemax_speed_vs_error.py [--quick]
        [--tiltlens BIN] [--scale 8] [--threads N] [--out DIR]

What it does: each scene at `--scale` (8: 422 x 350, a quarter of the scene's pixels) renders at
4 / 16 / 64 / 256 spp (seed 0) and once at 1024 spp (seed 1: an independent reference, one per
scene, since the two models form different images). Error = RMSE over all pixels and channels
against the scene's own reference; time = `result.elapsed_s` of the JSON sidecar (render only:
the process's one-off cost, scene load and the PSF / through-focus tables, is left out and
printed apart). Renders alternate between the two scenes, the order reversed at every spp, so
that load changes hit both. Equal error: each curve (RMSE against time) is interpolated in
log-log; at 5 log-spaced RMSE levels that both curves reach, ratio = Zemax-grade time /
geometric time. The reference's own noise adds the same MSE at every spp (1024 spp: 1/4 of the
256-spp MSE), which flattens both curves alike at their low end.

`--quick`: scale 32, 1 / 4 spp against a 16-spp reference: checks that the script runs (its
numbers mean nothing). Prints a markdown table (the README's) and writes OUT/report.json.
"""

import argparse
import json
import math
import os
import re
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from common import log, read_exr_rgb  # noqa: E402
from speed_vs_error import interp_time  # noqa: E402  (the speed report's equal-error interpolation)

SCENES = {"zemax_grade": "cards_zemax.toml", "geometric": "cards_zemax_z11_ray.toml"}


def scene_copy(name, scale, out):
    """The scene with absolute asset paths and the film at `scale` (written to OUT)."""
    src = os.path.join(ROOT, "scenes", "cards", name)
    text = open(src).read()
    cards = os.path.join(ROOT, "scenes", "cards")
    text, n = re.subn(r"^scale = [0-9.]+", f"scale = {scale}", text, flags=re.M)
    if n != 1:
        raise SystemExit(f"{src}: expected one `scale = ...` line in [camera.sensor]")
    text = text.replace('texture = "', f'texture = "{cards}/')
    text = text.replace('prescription = "../', f'prescription = "{ROOT}/scenes/')
    path = os.path.join(out, name)
    with open(path, "w") as f:
        f.write(text)
    return path


def render(bin_, scene, spp, seed, threads, exr):
    cmd = [bin_, "render", scene, "--spp", str(spp), "--seed", str(seed), "--quiet", "--force", "-o", exr]
    if threads:
        cmd += ["--threads", str(threads)]
    t0 = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    wall = time.time() - t0
    side = json.load(open(exr[:-4] + ".json"))
    return side["result"]["elapsed_s"], wall


def rmse(img, ref):
    return float(np.sqrt(np.mean((img.astype(np.float64) - ref) ** 2)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--tiltlens", default=os.path.join(ROOT, "target", "release", "tiltlens"))
    ap.add_argument("--scale", type=float, default=None)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    scale = a.scale or (32.0 if a.quick else 8.0)
    spps, ref_spp = ([1, 4], 16) if a.quick else ([4, 16, 64, 256], 1024)
    out = a.out or os.path.join(ROOT, "target", "zemax_speed_vs_error" + ("_quick" if a.quick else ""))
    os.makedirs(out, exist_ok=True)
    scenes = {k: scene_copy(v, scale, out) for k, v in SCENES.items()}
    keys = list(scenes)
    refs, one_off = {}, {}
    for k in keys:
        exr = os.path.join(out, f"{k}_ref{ref_spp}.exr")
        el, wall = render(a.tiltlens, scenes[k], ref_spp, 1, a.threads, exr)
        refs[k] = read_exr_rgb(exr).astype(np.float64)
        one_off[k] = wall - el
        log(f"{k}: reference {ref_spp} spp, {el:.2f} s render, {wall - el:.2f} s the rest of the process")
    rows = {k: [] for k in keys}
    for i, spp in enumerate(spps):
        for k in (keys if i % 2 == 0 else keys[::-1]):
            exr = os.path.join(out, f"{k}_{spp}.exr")
            el, wall = render(a.tiltlens, scenes[k], spp, 0, a.threads, exr)
            e = rmse(read_exr_rgb(exr), refs[k])
            rows[k].append({"spp": spp, "render_s": el, "process_s": wall, "rmse": e})
            log(f"{k}: {spp} spp, {el:.3f} s, RMSE {e:.5f}")
    h, w = refs[keys[0]].shape[:2]
    print(f"Film {w} x {h} (scale {scale:g}), threads {a.threads or 'all'}, reference {ref_spp} spp (seed 1), renders seed 0.\n")
    print("| spp | Zemax-grade s | Zemax-grade RMSE | geometric s | geometric RMSE | time ratio at equal spp |")
    print("|---|---|---|---|---|---|")
    for zr, gr in zip(rows["zemax_grade"], rows["geometric"]):
        print(f"| {zr['spp']} | {zr['render_s']:.3f} | {zr['rmse']:.5f} | {gr['render_s']:.3f} | {gr['rmse']:.5f} | {zr['render_s'] / gr['render_s']:.2f}x |")
    cz = [(r["rmse"], r["render_s"]) for r in rows["zemax_grade"]]
    cg = [(r["rmse"], r["render_s"]) for r in rows["geometric"]]
    lo = max(min(c[0] for c in cz), min(c[0] for c in cg))
    hi = min(max(c[0] for c in cz), max(c[0] for c in cg))
    levels = []
    if lo < hi:
        nlev = 5
        for j in range(nlev):
            e = math.exp(math.log(hi) + (math.log(lo) - math.log(hi)) * j / (nlev - 1))
            tz, tg = interp_time(cz, e), interp_time(cg, e)
            if tz and tg:
                levels.append({"rmse": e, "zemax_grade_s": tz, "geometric_s": tg, "ratio": tz / tg})
    print("\n| RMSE | Zemax-grade s | geometric s | ratio (Zemax-grade / geometric) |\n|---|---|---|---|")
    for l in levels:
        print(f"| {l['rmse']:.5f} | {l['zemax_grade_s']:.3f} | {l['geometric_s']:.3f} | {l['ratio']:.2f}x |")
    if levels:
        g = math.exp(sum(math.log(l["ratio"]) for l in levels) / len(levels))
        print(f"\nGeometric mean of the equal-error ratios: {g:.2f}x. One-off cost per process (load, tables, output): "
              + ", ".join(f"{k} {v:.2f} s" for k, v in one_off.items()) + ".")
    else:
        print("\nThe two curves share no RMSE range: no equal-error ratio.")
    json.dump({"scale": scale, "film_px": [w, h], "threads": a.threads, "reference_spp": ref_spp, "rows": rows, "equal_error": levels, "one_off_s": one_off},
              open(os.path.join(out, "report.json"), "w"), indent=1)
    for k in keys:
        r = rows[k]
        if not r[-1]["rmse"] < r[0]["rmse"]:
            raise SystemExit(f"{k}: RMSE does not fall with spp ({r[0]['rmse']} at {r[0]['spp']} spp, {r[-1]['rmse']} at {r[-1]['spp']})")


if __name__ == "__main__":
    main()
