#!/usr/bin/env python3
"""Speed versus error of tiltlens and Mitsuba 3 on one scene, on the same number of threads.

    $(bash reference/setup_venv.sh) reference/speed_vs_error.py SCENE.toml [--tiltlens BIN]
        [--threads 2] [--spp 4,16,64,256] [--ref-spp 4096] [--variants llvm_ad_rgb,scalar_rgb]
        [--mitsuba-spp LIST] [--mitsuba-ref-spp N] [--scalar-spp 4,16] [--repeats 1] [--camera auto|pupil|builtin] [--out DIR]

For each renderer (tiltlens; each Mitsuba variant that runs here) and each spp: the wall time and
the RMSE against one common reference = the mean of a `--ref-spp` tiltlens render and a
`--ref-spp` Mitsuba (first variant) render (the two are unbiased estimates of the same image, so
their mean is too, with half the variance). Threads: tiltlens gets RAYON_NUM_THREADS, Mitsuba
`drjit.set_thread_count` (both its LLVM and scalar back-ends use that pool).

Timings: tiltlens is timed as a whole process (scene load + BVH + render + EXR write); its fixed
cost is estimated from a 1-spp run and reported separately (`wall_minus_fixed_s`). Mitsuba is
timed around `mi.render` after loading and one warm-up render (LLVM kernels are compiled and
cached then). The time ratio at equal error is interpolated in log-log over the RMSE range both
curves cover, at 7 log-spaced error levels: the JSON and the printout give the ratio at each
level and its range, for the whole tiltlens process and for tiltlens minus its fixed cost.
A common additive error floor (the reference's own noise) cancels in the ratio when both curves
fall as 1/spp in MSE; `rmse_ref_corrected` (= sqrt(MSE − gap²/4), gap = RMSE between the two
reference renders) is written too. Writes DIR/speed_vs_error.csv, .png and .json.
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
    cmd = [tl, "render", scene, "-o", out, "--spp", str(spp), "--seed", str(seed), "--threads", str(threads), "--quiet"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        log(r.stderr)
        raise SystemExit(f"speed_vs_error: {' '.join(cmd)} failed ({r.returncode})")
    return common.read_exr_rgb(out), wall


def uptime():
    try:
        return subprocess.run(["uptime"], stdout=subprocess.PIPE, text=True).stdout.strip()
    except OSError:
        return None


def machine_info(tl):
    """Where and with what the figures were measured (for RESULTS.md)."""
    import hashlib
    import platform

    cpu = None
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((l.split(":", 1)[1].strip() for l in f if l.startswith("model name")), None)
    except OSError:
        pass
    git = subprocess.run(["git", "-C", common.ROOT, "rev-parse", "HEAD"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", common.ROOT, "status", "--porcelain", "--untracked-files=no"], stdout=subprocess.PIPE,
                           stderr=subprocess.DEVNULL, text=True).stdout.split("\n")
    with open(tl, "rb") as f:
        sha = hashlib.sha256(f.read()).hexdigest()
    import mitsuba as mi

    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(), "uptime_start": uptime(),
            "git_head": git, "git_modified_files": [l[3:] for l in dirty if l.strip()], "tiltlens_bin": os.path.abspath(tl),
            "tiltlens_bin_mtime": time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(os.path.getmtime(tl))),
            "tiltlens_bin_sha256": sha, "mitsuba_version": mi.__version__}


def rmse(img, ref):
    return float(np.sqrt(np.mean((img.astype(np.float64) - ref) ** 2)))


def time_at_error(rows, e, key="time_s", err="rmse"):
    """log-log interpolation of wall time at RMSE e along one curve (None outside its range)."""
    pts = sorted((r[err], r[key]) for r in rows if r[err] > 0 and r[key] > 0)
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
    ap.add_argument("--mitsuba-spp", default=None, help="Mitsuba's spp list (default: --spp); its error per sample may differ, so the curves need their own ranges to overlap")
    ap.add_argument("--mitsuba-ref-spp", type=int, default=None, help="spp of the Mitsuba reference render (default: --ref-spp)")
    ap.add_argument("--scalar-spp", default=None, help="spp list for scalar_rgb (default: --spp); it is several times slower")
    ap.add_argument("--camera", default="auto", choices=["auto", "pupil", "builtin"])
    ap.add_argument("--repeats", type=int, default=1, help="time each sweep point this many times, keep the fastest (other load on the machine)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    tl = args.tiltlens or default_tiltlens()
    spps = [int(s) for s in args.spp.split(",")]
    mspps = [int(s) for s in args.mitsuba_spp.split(",")] if args.mitsuba_spp else spps
    mref_spp = args.mitsuba_ref_spp or args.ref_spp
    stem = os.path.splitext(os.path.basename(args.scene))[0]
    out = args.out or os.path.join(common.ROOT, "target", "speed_vs_error", stem)
    os.makedirs(out, exist_ok=True)
    export = os.path.join(out, "export")
    if os.path.isdir(export):
        import shutil

        shutil.rmtree(export)
    run([tl, "export-mitsuba", args.scene, "--out", export])

    # Mitsuba variants that work here, in the order given (llvm_ad_rgb needs a working LLVM).
    variants = []
    for v in args.variants.split(","):
        got = common.pick_variant("auto") if v == "llvm_ad_rgb" else common.pick_variant(v)
        if got == v and got not in variants:
            variants.append(got)
        elif got != v:
            log(f"speed_vs_error: variant {v} unavailable here, skipped")
    if not variants:
        raise SystemExit("speed_vs_error: no Mitsuba variant runs here")
    import drjit as dr
    import mitsuba as mi

    import load_export

    def mitsuba_scene(v):
        mi.set_variant(v)
        dr.set_thread_count(args.threads)
        sc = load_export.load(export, camera=args.camera)
        load_export.render(sc, spp=1, seed=1)  # warm-up: kernel compile / caches
        return sc

    def timed_mitsuba(sc, spp, seed):
        best, img = None, None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            img = load_export.render(sc, spp=spp, seed=seed)
            dt = time.perf_counter() - t0
            best = dt if best is None else min(best, dt)
        return img, best

    def timed_tiltlens(spp, seed, name):
        best, img = None, None
        for _ in range(args.repeats):
            img, dt = tiltlens_render(tl, args.scene, os.path.join(out, name), spp, seed, args.threads)
            best = dt if best is None else min(best, dt)
        return img, best

    rows = []
    info = machine_info(tl)
    # tiltlens fixed cost (1 spp), then the sweep interleaved with the first Mitsuba variant (so
    # that both see the same machine load), then both references, then the other variants.
    v0 = variants[0]
    scene0 = mitsuba_scene(v0)
    _, fixed = timed_tiltlens(1, 999, "t_fixed.exr")
    tl_imgs, mi_imgs = [], {v0: []}
    for k in range(max(len(spps), len(mspps))):
        if k < len(spps):
            spp = spps[k]
            img, wall = timed_tiltlens(spp, 7 + spp, f"t_{spp}.exr")
            tl_imgs.append((spp, img, wall))
            log(f"tiltlens {spp} spp: {wall:.2f} s")
        if k < len(mspps):
            spp = mspps[k]
            img, wall = timed_mitsuba(scene0, spp, 3 + spp)
            mi_imgs[v0].append((spp, img, wall))
            log(f"Mitsuba {v0} {spp} spp: {wall:.2f} s")
    ref_t, ref_t_wall = tiltlens_render(tl, args.scene, os.path.join(out, "t_ref.exr"), args.ref_spp, 12345, args.threads)
    t0 = time.perf_counter()
    ref_m = load_export.render(scene0, spp=mref_spp, seed=54321)
    ref_m_wall = time.perf_counter() - t0
    log(f"references: tiltlens {args.ref_spp} spp {ref_t_wall:.1f} s, Mitsuba {v0} {mref_spp} spp {ref_m_wall:.1f} s")
    del scene0
    for v in variants[1:]:
        sc = mitsuba_scene(v)
        res = []
        for spp in ([int(x) for x in args.scalar_spp.split(",")] if (v == "scalar_rgb" and args.scalar_spp) else mspps):
            img, wall = timed_mitsuba(sc, spp, 3 + spp)
            res.append((spp, img, wall))
            log(f"spp {spp}: Mitsuba {v} {wall:.2f} s")
        mi_imgs[v] = res
        del sc
    info["uptime_end"] = uptime()

    ref = 0.5 * (ref_t.astype(np.float64) + ref_m.astype(np.float64))
    ref_gap = rmse(ref_t, ref_m)
    def corr(e):
        return float(np.sqrt(max(e * e - ref_gap * ref_gap / 4, 0.0)))

    for spp, img, wall in tl_imgs:
        e = rmse(img, ref)
        rows.append({"renderer": "tiltlens", "variant": "-", "spp": spp, "time_s": wall,
                     "wall_minus_fixed_s": max(wall - fixed, 0.0), "rmse": e, "rmse_ref_corrected": corr(e)})
    for v, res in mi_imgs.items():
        for spp, img, wall in res:
            e = rmse(img, ref)
            rows.append({"renderer": "mitsuba", "variant": v, "spp": spp, "time_s": wall, "wall_minus_fixed_s": wall,
                         "rmse": e, "rmse_ref_corrected": corr(e)})

    with open(os.path.join(out, "speed_vs_error.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)

    # Equal-error time ratios (tiltlens / Mitsuba variant) over the RMSE range both curves cover,
    # for the raw RMSE and for the reference-noise-corrected one.
    tl_rows = [r for r in rows if r["renderer"] == "tiltlens"]

    def equal_error(mr, err):
        lo = max(min(r[err] for r in tl_rows), min(r[err] for r in mr))
        hi = min(max(r[err] for r in tl_rows), max(r[err] for r in mr))
        if not (lo > 0 and lo <= hi):
            return None
        levels = []
        for e in np.exp(np.linspace(np.log(lo), np.log(hi), 7)):
            e = float(min(max(e, lo), hi))
            tt = time_at_error(tl_rows, e, "time_s", err)
            tf = time_at_error(tl_rows, e, "wall_minus_fixed_s", err)
            tm = time_at_error(mr, e, "time_s", err)
            levels.append({"rmse": e, "tiltlens_s": tt, "tiltlens_minus_fixed_s": tf, "mitsuba_s": tm,
                           "ratio": tt / tm if tt and tm else None, "ratio_minus_fixed": tf / tm if tf and tm else None})
        mid = levels[len(levels) // 2]
        rs = [q["ratio"] for q in levels if q["ratio"]]
        rf = [q["ratio_minus_fixed"] for q in levels if q["ratio_minus_fixed"]]
        return {"error": err, "rmse": mid["rmse"], "tiltlens_s": mid["tiltlens_s"], "mitsuba_s": mid["mitsuba_s"],
                "ratio_tiltlens_over_mitsuba": mid["ratio"], "ratio_minus_fixed": mid["ratio_minus_fixed"],
                "ratio_range": [min(rs), max(rs)] if rs else None,
                "ratio_minus_fixed_range": [min(rf), max(rf)] if rf else None, "levels": levels}

    ratios, ratios_corr = {}, {}
    for v in mi_imgs:
        mr = [r for r in rows if r["variant"] == v]
        ratios[v] = equal_error(mr, "rmse")
        ratios_corr[v] = equal_error(mr, "rmse_ref_corrected")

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

    summary = {"scene": os.path.abspath(args.scene), "command": " ".join(sys.argv), "machine": info,
               "threads": args.threads, "ref_spp": args.ref_spp, "repeats": args.repeats,
               "reference_wall_s": {"tiltlens": ref_t_wall, "mitsuba_" + v0: ref_m_wall},
               "tiltlens_fixed_cost_s": fixed, "reference_rmse_tiltlens_vs_mitsuba": ref_gap, "mitsuba_ref_spp": mref_spp,
               "equal_error": ratios, "equal_error_ref_corrected": ratios_corr, "rows": rows}
    with open(os.path.join(out, "speed_vs_error.json"), "w") as f:
        json.dump(summary, f, indent=2)
    for r in rows:
        print(f"{r['renderer']:8s} {r['variant']:12s} spp {r['spp']:6d}  {r['time_s']:8.3f} s  RMSE {r['rmse']:.4e}")
    for name, rr in (("raw RMSE", ratios), ("RMSE minus reference noise", ratios_corr)):
        for v, q in rr.items():
            if q and q["ratio_tiltlens_over_mitsuba"]:
                print(f"[{name}] equal error {q['rmse']:.3e}: tiltlens {q['tiltlens_s']:.3f} s, Mitsuba {v} {q['mitsuba_s']:.3f} s, "
                      f"ratio tiltlens/Mitsuba = {q['ratio_tiltlens_over_mitsuba']:.2f} "
                      f"(over the common RMSE range {q['ratio_range'][0]:.2f}..{q['ratio_range'][1]:.2f}; "
                      f"tiltlens minus its fixed cost {q['ratio_minus_fixed_range'][0]:.2f}..{q['ratio_minus_fixed_range'][1]:.2f})")
            else:
                print(f"[{name}] equal error vs {v}: the RMSE ranges do not overlap; widen --spp / --mitsuba-spp")
    print(f"(references: tiltlens {args.ref_spp} spp vs Mitsuba {mref_spp} spp differ by RMSE {ref_gap:.3e}; "
          f"noise of their mean ~{ref_gap / 2:.3e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
