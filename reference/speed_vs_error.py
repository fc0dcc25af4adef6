#!/usr/bin/env python3
"""Speed versus error of tiltlens and Mitsuba 3 on one scene, on the same number of threads.

    $(bash reference/setup_venv.sh) reference/speed_vs_error.py SCENE.toml [--tiltlens BIN]
        [--threads 2] [--spp 4,16,64,256] [--ref-spp 4096] [--variants llvm_ad_rgb,scalar_rgb]
        [--camera auto|pupil|builtin] [--out DIR]

For each renderer (tiltlens; each Mitsuba variant that runs here) and each spp: the wall time and
the RMSE against one common reference = the mean of a `--ref-spp` tiltlens render and a
`--ref-spp` Mitsuba (first variant) render (the two are unbiased estimates of the same image, so
their mean is too, with half the variance). Threads: tiltlens gets RAYON_NUM_THREADS, Mitsuba
`drjit.set_thread_count` (both its LLVM and scalar back-ends use that pool).

Timings: tiltlens is timed as a whole process (scene load + BVH + render + EXR write); its fixed
cost is estimated from a 1-spp run and reported separately (`wall_minus_fixed_s`). Mitsuba is
timed around `mi.render` after loading and one warm-up render (LLVM kernels are compiled and
cached then). The time ratio at equal error is interpolated in log-log over the RMSE range both
curves cover. Writes DIR/speed_vs_error.csv, DIR/speed_vs_error.png, DIR/speed_vs_error.json.
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import log  # noqa: E402
from crosscheck import default_tiltlens, run  # noqa: E402


def tiltlens_render(tl, scene, out, spp, seed, threads):
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    cmd = [tl, "render", scene, "-o", out, "--spp", str(spp), "--seed", str(seed), "--quiet"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        log(r.stderr)
        raise SystemExit(f"speed_vs_error: {' '.join(cmd)} failed ({r.returncode})")
    return common.read_exr_rgb(out), wall


def rmse(img, ref):
    return float(np.sqrt(np.mean((img.astype(np.float64) - ref) ** 2)))


def time_at_error(rows, e):
    """log-log interpolation of wall time at RMSE e along one curve (None outside its range)."""
    pts = sorted((r["rmse"], r["time_s"]) for r in rows if r["rmse"] > 0 and r["time_s"] > 0)
    if len(pts) < 2:
        return None
    le = np.log([p[0] for p in pts])
    lt = np.log([p[1] for p in pts])
    x = np.log(e)
    if x < le.min() or x > le.max():
        return None
    return float(np.exp(np.interp(x, le, lt)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--tiltlens", default=None)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--spp", default="4,16,64,256")
    ap.add_argument("--ref-spp", type=int, default=4096)
    ap.add_argument("--variants", default="llvm_ad_rgb,scalar_rgb")
    ap.add_argument("--camera", default="auto", choices=["auto", "pupil", "builtin"])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    tl = args.tiltlens or default_tiltlens()
    spps = [int(s) for s in args.spp.split(",")]
    stem = os.path.splitext(os.path.basename(args.scene))[0]
    out = args.out or os.path.join(common.ROOT, "target", "speed_vs_error", stem)
    os.makedirs(out, exist_ok=True)
    export = os.path.join(out, "export")
    if os.path.isdir(export):
        import shutil

        shutil.rmtree(export)
    run([tl, "export-mitsuba", args.scene, "--out", export])

    # Mitsuba variants that work here, in the order given.
    variants = []
    for v in args.variants.split(","):
        got = common.pick_variant(v) if v != "auto" else None
        if got:
            variants.append(got)
    import drjit as dr
    import mitsuba as mi

    import load_export

    rows = []
    # tiltlens: fixed cost, reference, sweep.
    _, fixed = tiltlens_render(tl, args.scene, os.path.join(out, "t_fixed.exr"), 1, 999, args.threads)
    ref_t, ref_t_wall = tiltlens_render(tl, args.scene, os.path.join(out, "t_ref.exr"), args.ref_spp, 12345, args.threads)
    tl_imgs = []
    for spp in spps:
        img, wall = tiltlens_render(tl, args.scene, os.path.join(out, f"t_{spp}.exr"), spp, 7 + spp, args.threads)
        tl_imgs.append((spp, img, wall))

    mi_imgs = {}
    ref_m = None
    for v in variants:
        mi.set_variant(v)
        dr.set_thread_count(args.threads)
        scene = load_export.load(export, camera=args.camera)
        load_export.render(scene, spp=1, seed=1)  # warm-up: kernel compile / caches
        if ref_m is None:
            t0 = time.perf_counter()
            ref_m = load_export.render(scene, spp=args.ref_spp, seed=54321)
            log(f"Mitsuba {v} reference {args.ref_spp} spp: {time.perf_counter() - t0:.1f} s; tiltlens: {ref_t_wall:.1f} s")
        res = []
        for spp in spps:
            t0 = time.perf_counter()
            img = load_export.render(scene, spp=spp, seed=3 + spp)
            res.append((spp, img, time.perf_counter() - t0))
        mi_imgs[v] = res

    ref = 0.5 * (ref_t.astype(np.float64) + ref_m.astype(np.float64))
    ref_gap = rmse(ref_t, ref_m)
    for spp, img, wall in tl_imgs:
        rows.append({"renderer": "tiltlens", "variant": "-", "spp": spp, "time_s": wall,
                     "wall_minus_fixed_s": max(wall - fixed, 0.0), "rmse": rmse(img, ref)})
    for v, res in mi_imgs.items():
        for spp, img, wall in res:
            rows.append({"renderer": "mitsuba", "variant": v, "spp": spp, "time_s": wall, "wall_minus_fixed_s": wall, "rmse": rmse(img, ref)})

    with open(os.path.join(out, "speed_vs_error.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)

    # Equal-error time ratios (tiltlens / Mitsuba variant) at the geometric middle of the overlap.
    tl_rows = [r for r in rows if r["renderer"] == "tiltlens"]
    ratios = {}
    for v in mi_imgs:
        mr = [r for r in rows if r["variant"] == v]
        lo = max(min(r["rmse"] for r in tl_rows), min(r["rmse"] for r in mr))
        hi = min(max(r["rmse"] for r in tl_rows), max(r["rmse"] for r in mr))
        if lo > hi:
            ratios[v] = None
            continue
        e = float(np.sqrt(lo * hi))
        tt, tm = time_at_error(tl_rows, e), time_at_error(mr, e)
        ratios[v] = {"rmse": e, "tiltlens_s": tt, "mitsuba_s": tm, "ratio_tiltlens_over_mitsuba": tt / tm if tt and tm else None}

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    ax.loglog([r["time_s"] for r in tl_rows], [r["rmse"] for r in tl_rows], "o-", label="tiltlens (whole process)")
    ax.loglog([r["wall_minus_fixed_s"] for r in tl_rows], [r["rmse"] for r in tl_rows], "o:", alpha=0.5, label="tiltlens minus fixed cost")
    for v in mi_imgs:
        mr = [r for r in rows if r["variant"] == v]
        ax.loglog([r["time_s"] for r in mr], [r["rmse"] for r in mr], "s-", label=f"Mitsuba {v}")
    ax.axhline(ref_gap / 2, color="gray", ls="--", lw=0.8, label="reference noise (est.)")
    ax.set_xlabel(f"wall time (s), {args.threads} threads")
    ax.set_ylabel("RMSE vs common reference")
    ax.set_title(f"{stem}: speed vs error")
    ax.legend(fontsize=8)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "speed_vs_error.png"), dpi=110)
    plt.close(fig)

    summary = {"scene": os.path.abspath(args.scene), "threads": args.threads, "ref_spp": args.ref_spp,
               "tiltlens_fixed_cost_s": fixed, "reference_rmse_tiltlens_vs_mitsuba": ref_gap, "equal_error": ratios, "rows": rows}
    with open(os.path.join(out, "speed_vs_error.json"), "w") as f:
        json.dump(summary, f, indent=2)
    for r in rows:
        print(f"{r['renderer']:8s} {r['variant']:12s} spp {r['spp']:6d}  {r['time_s']:8.3f} s  RMSE {r['rmse']:.4e}")
    for v, q in ratios.items():
        if q and q["ratio_tiltlens_over_mitsuba"]:
            print(f"equal error {q['rmse']:.3e}: tiltlens {q['tiltlens_s']:.3f} s, Mitsuba {v} {q['mitsuba_s']:.3f} s, "
                  f"ratio tiltlens/Mitsuba = {q['ratio_tiltlens_over_mitsuba']:.2f}")
        else:
            print(f"equal error vs {v}: the RMSE ranges do not overlap; widen --spp")
    print(f"(reference: tiltlens vs Mitsuba {args.ref_spp}-spp renders differ by RMSE {ref_gap:.3e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
