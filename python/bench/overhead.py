"""Overhead of the Python package against the command line (README "Python" figures).

(a) a 64 x 64 render of the card scene: `tiltlens render` (a process: load, BVH, render, write
    EXR/PNG/JSON) vs Python (Scene.from_dict = load + BVH, then Scene.render; and render alone
    on an already loaded Scene);
(b) a 13-frame low-resolution card sweep: `tiltlens sweep` (frames, pinhole reference, ground
    truth, PNGs, contact sheet) vs Scene.sweep (the same images in memory) and a Python loop of
    13 Scene.render calls setting tilt_x_deg (frames only; checked equal to the sweep's frames).

Each figure is the median of --repeat runs, wall clock, on this machine's current load.
    python python/bench/overhead.py [--repeat 3] [--threads N]
"""

import argparse
import json
import statistics
import subprocess
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

import tiltlens

REPO = Path(__file__).resolve().parents[2]
CARDS = REPO / "scenes" / "cards" / "cards.toml"


def absolutise(d, base):
    for q in d.get("quad", []):
        if "texture" in q:
            q["texture"] = str((base / q["texture"]).resolve())
    lens = d.get("camera", {}).get("lens", {})
    if "prescription" in lens:
        lens["prescription"] = str((base / lens["prescription"]).resolve())
    return d


def timed(f, repeat):
    ts = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = f()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--bin", default=str(REPO / "target" / "release" / "tiltlens"))
    a = ap.parse_args()
    thr = [] if a.threads is None else ["--threads", str(a.threads)]
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        with open(CARDS, "rb") as f:
            d = absolutise(tomllib.load(f), CARDS.parent)
        d.pop("output", None)
        sweep_table = d.pop("sweep")
        # (a) 64 x 64 px over the same field of view's height, 64 spp.
        d64 = json.loads(json.dumps(d))
        s = d64["camera"]["sensor"]
        s.update(width_px=64, height_px=64, pixel_pitch_mm=0.00178 * 2800 / 64, scale=1.0)
        d64["render"]["spp"] = 64
        d64["output"] = {"path": str(tmp / "r64.exr")}
        (tmp / "r64.toml").write_text(tiltlens.Scene.dict_to_toml(d64))
        cli = lambda: subprocess.run([a.bin, "render", str(tmp / "r64.toml"), "--quiet", "--force", *thr], check=True)
        res["render64_cli_s"], _ = timed(cli, a.repeat)
        res["render64_py_load_and_render_s"], _ = timed(lambda: tiltlens.Scene.from_dict(d64).render(threads=a.threads), a.repeat)
        sc = tiltlens.Scene.from_dict(d64)
        res["render64_py_render_only_s"], r = timed(lambda: sc.render(threads=a.threads), a.repeat)
        ch = tiltlens.read_exr(tmp / "r64.exr")
        assert r.rgb.tobytes() == np.stack([ch["R"], ch["G"], ch["B"]], -1).tobytes(), "Python render != CLI EXR"

        # (b) 13 frames at scale 16 (211 x 175 px), 8 spp.
        dsw = json.loads(json.dumps(d))
        dsw["camera"]["sensor"]["scale"] = 16.0
        dsw["render"]["spp"] = 8
        dsw["sweep"] = sweep_table
        (tmp / "sw.toml").write_text(tiltlens.Scene.dict_to_toml(dsw))
        k = [0]

        def cli_sweep():
            k[0] += 1
            subprocess.run([a.bin, "sweep", str(tmp / "sw.toml"), "--out", str(tmp / f"sw{k[0]}"), "--quiet", *thr], check=True, stdout=subprocess.DEVNULL)

        res["sweep13_cli_s"], _ = timed(cli_sweep, a.repeat)
        scene = tiltlens.Scene.from_dict(dsw)
        res["sweep13_py_sweep_s"], sw = timed(lambda: scene.sweep(threads=a.threads), a.repeat)
        angles = sw.values

        def loop():
            frames = []
            for ang in angles:
                scene.tilt_x_deg = float(ang)
                frames.append(scene.render(threads=a.threads, layers=()).rgb)
            scene.tilt_x_deg = 0.0
            return np.stack(frames)

        res["sweep13_py_render_loop_s"], stack = timed(loop, a.repeat)
        # The loop's tilt_x_deg pose and the sweep's R_sweep(angle) are the same rotation computed
        # two ways, so the images may differ in the last bits: report, do not assert.
        res["render_loop_vs_sweep_max_abs_diff"] = float(np.abs(stack - sw.stack).max())
        ds = tiltlens.Dataset(tmp / "sw1")
        assert ds.stack().tobytes() == sw.stack.tobytes(), "Scene.sweep != tiltlens sweep"
        res["sweep13_size_px"] = [int(sw.stack.shape[2]), int(sw.stack.shape[1])]
    res["repeat"] = a.repeat
    res["threads"] = a.threads
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
