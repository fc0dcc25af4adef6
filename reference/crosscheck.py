#!/usr/bin/env python3
"""Statistical cross-check of a tiltlens render against Mitsuba 3 on the same scene.

    $(bash reference/setup_venv.sh) reference/crosscheck.py SCENE.toml [--tiltlens BIN]
        [--batches K] [--spp N] [--variant auto|llvm_ad_rgb|scalar_rgb] [--out DIR]
        [--camera auto|pupil|builtin] [--wrong-camera mp|tilt-sign] [--expect-fail]

1. `tiltlens export-mitsuba SCENE --out DIR/export` writes the loaded scene (src/mitsuba_export.rs);
2. `tiltlens render SCENE -o DIR/t_k.exr --spp N --seed k --quiet` for k = 0..K−1;
3. Mitsuba renders the export K times (independent sampler, seeds 10007 + k) with the
   `tiltlens_pupil` sensor plugin (pupil_sensor.py), or the built-in thinlens/perspective when the
   export says it is exact and --camera allows it;
4. per pixel and channel, Welch's t-test on the K batch means of each renderer (unequal
   variances), Šidák-corrected over all H·W·3 tests at a family-wise α = 1 %: under "same
   expected image" all pixels pass with probability 99 %. A pixel passes when its 3 channels do.

Writes DIR/summary.json, DIR/error_map.png (both images and the signed relative difference,
failing pixels marked) and the two mean images as EXR. Exit status 1 when fewer than 99.5 % of
the pixels pass or the image totals differ by more than 0.5 %; 2 on usage / tool errors.

`--wrong-camera` deliberately perturbs the Mitsuba camera to show that the test can fail:
`mp` renders the pupil magnification as 1 (as 2 when the lens has m_p = 1), `tilt-sign` flips the
tilt (transposes the lens rotation, or the sensor rotation for an untilted lens). Expected to
exit 1. `--expect-fail` inverts the verdict (exit 0 when the images DISAGREE, 1 when they pass;
tool errors still exit 2): reference/crosscheck_scenes.txt uses it with --wrong-camera to prove
in the test command that the cross-check can fail.

The Mitsuba variant: --variant, else $TILTLENS_MITSUBA_VARIANT, else llvm_ad_rgb when it runs,
else scalar_rgb (common.pick_variant).
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import common  # noqa: E402
from common import log  # noqa: E402

PASS_FRACTION = 0.995
MAX_MEAN_REL_DIFF = 0.005


def default_tiltlens():
    if os.environ.get("TILTLENS_BIN"):
        return os.environ["TILTLENS_BIN"]
    for prof in ("release", "debug"):
        p = os.path.join(common.ROOT, "target", prof, "tiltlens")
        if os.path.isfile(p) and os.access(p, os.X_OK):
            return p
    return "tiltlens"


def die(msg):
    log(f"crosscheck: {msg}")
    sys.exit(2)


VERBOSE = bool(os.environ.get("CROSSCHECK_VERBOSE"))


def run(cmd):
    if VERBOSE:
        log("+ " + " ".join(cmd))
    r = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        log("+ " + " ".join(cmd))
        log(r.stdout)
        log(r.stderr)
        die(f"command failed with status {r.returncode}: {' '.join(cmd)}")
    return r


def wrong_camera_override(cam, mode):
    if mode is None:
        return None
    if mode == "mp":
        mp = float(cam["pupil_magnification"])
        new = 1.0 if abs(mp - 1.0) > 1e-9 else 2.0
        log(f"--wrong-camera mp: rendering m_p = {new} instead of {mp}")
        return {"pupil_magnification": new}
    if mode == "tilt-sign":
        rl = np.asarray(cam["lens_rotation"], dtype=np.float64)
        ri = np.asarray(cam["sensor_rotation"], dtype=np.float64)
        if np.abs(rl - np.eye(3)).max() > 1e-12:
            log("--wrong-camera tilt-sign: lens rotation transposed (tilt angles negated)")
            return {"lens_rotation": rl.T.tolist()}
        if np.abs(ri - np.eye(3)).max() > 1e-12:
            log("--wrong-camera tilt-sign: sensor rotation transposed (tilt angles negated)")
            return {"sensor_rotation": ri.T.tolist()}
        die(f"--wrong-camera tilt-sign needs a tilted lens or sensor in the scene")
    die(f"unknown --wrong-camera {mode!r}")


def tonemap(img):
    x = np.clip(img / max(np.percentile(img, 99.5), 1e-12), 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def error_map_png(path, r, title):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    ax[0].imshow(tonemap(r["mean_a"]))
    ax[0].set_title("tiltlens (mean of batches)")
    ax[1].imshow(tonemap(r["mean_b"]))
    ax[1].set_title("Mitsuba 3 (mean of batches)")
    lim = max(float(np.percentile(np.abs(r["rel_diff"]), 99)), 1e-4)
    im = ax[2].imshow(r["rel_diff"], cmap="RdBu_r", vmin=-lim, vmax=lim)
    fy, fx = np.nonzero(~r["pixel_pass"])
    ax[2].scatter(fx, fy, s=4, c="k", marker="x", label="fails Welch test")
    ax[2].set_title("(tiltlens − Mitsuba) / Mitsuba, luminance")
    if fx.size:
        ax[2].legend(loc="lower right", fontsize=7)
    fig.colorbar(im, ax=ax[2], fraction=0.046)
    for a in ax:
        a.set_xticks([])
        a.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--tiltlens", default=None, help="tiltlens binary (default: $TILTLENS_BIN, target/{release,debug}/tiltlens, PATH)")
    ap.add_argument("--batches", type=int, default=16, help="independent renders per renderer (the per-pixel tests have K−1 dof per side: more batches, more power)")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel of each batch, both renderers")
    ap.add_argument("--variant", default="auto")
    ap.add_argument("--out", default=None)
    ap.add_argument("--camera", default="auto", choices=["auto", "pupil", "builtin"])
    ap.add_argument("--scalar-mitsuba-spp", type=int, default=None,
                    help="Mitsuba's spp per batch when the variant is scalar_rgb and the camera is the Python plugin "
                         "(called per sample there, ~50x slower than in llvm_ad_rgb); tiltlens keeps --spp. "
                         "Welch's test allows the unequal variances.")
    ap.add_argument("--wrong-camera", default=None, choices=["mp", "tilt-sign"])
    ap.add_argument("--alpha", type=float, default=0.01, help="family-wise error rate of the per-pixel tests")
    ap.add_argument("--expect-fail", action="store_true", help="invert the verdict: exit 0 only when the cross-check fails (for --wrong-camera)")
    args = ap.parse_args(argv)
    if args.batches < 2:
        die(f"--batches must be ≥ 2 (the test needs batch variances)")
    tl = args.tiltlens or default_tiltlens()
    stem = os.path.splitext(os.path.basename(args.scene))[0]
    out = args.out or os.path.join(common.ROOT, "target", "crosscheck", stem)
    os.makedirs(out, exist_ok=True)
    export = os.path.join(out, "export")
    if os.path.isdir(export):
        shutil.rmtree(export)

    variant = common.pick_variant(args.variant)
    import mitsuba as mi

    import load_export

    t0 = time.time()
    run([tl, "export-mitsuba", args.scene, "--out", export])
    t_tl = time.time()
    tiltlens_imgs = []
    for k in range(args.batches):
        p = os.path.join(out, f"t_{k}.exr")
        run([tl, "render", args.scene, "-o", p, "--spp", str(args.spp), "--seed", str(k), "--quiet"])
        tiltlens_imgs.append(common.read_exr_rgb(p))
    t_tl = time.time() - t_tl

    doc = load_export.read_export(export)
    override = wrong_camera_override(doc["camera"], args.wrong_camera)
    camera = "pupil" if override else args.camera
    uses_plugin = camera == "pupil" or doc["camera"]["kind"] == "pupil"
    mi_spp = args.spp
    if variant == "scalar_rgb" and uses_plugin and args.scalar_mitsuba_spp:
        mi_spp = args.scalar_mitsuba_spp
        log(f"crosscheck: scalar_rgb with the Python sensor plugin: Mitsuba renders {mi_spp} spp per batch (tiltlens {args.spp})")
    scene = load_export.load(export, spp=mi_spp, camera=camera, override=override)
    t_mi = time.time()
    mitsuba_imgs = [load_export.render(scene, spp=mi_spp, seed=10007 + k) for k in range(args.batches)]
    t_mi = time.time() - t_mi
    a, b = np.stack(tiltlens_imgs), np.stack(mitsuba_imgs)
    if a.shape != b.shape:
        die(f"image sizes differ: tiltlens {a.shape[1:]} vs Mitsuba {b.shape[1:]}")

    r = common.compare_batches(a, b, args.alpha)
    ok = r["pass_fraction"] >= PASS_FRACTION and abs(r["mean_rel_diff"]) <= MAX_MEAN_REL_DIFF
    summary = {
        "scene": os.path.abspath(args.scene),
        "variant": variant,
        "mitsuba_camera": "tiltlens_pupil" if uses_plugin else doc["camera"]["kind"],
        "wrong_camera": args.wrong_camera,
        "batches": args.batches,
        "spp_per_batch": args.spp,
        "mitsuba_spp_per_batch": mi_spp,
        "width": int(a.shape[2]),
        "height": int(a.shape[1]),
        "pass_fraction": r["pass_fraction"],
        "failing_pixels": r["failing_pixels"],
        "alpha_total": r["alpha_total"],
        "alpha_per_test": r["alpha_per_test"],
        "mean_rel_diff": r["mean_rel_diff"],
        "median_abs_pixel_rel_diff": r["median_abs_pixel_rel_diff"],
        "thresholds": {"pass_fraction": PASS_FRACTION, "abs_mean_rel_diff": MAX_MEAN_REL_DIFF},
        "passed": bool(ok),
        "expect_fail": bool(args.expect_fail),
        "seconds": {"tiltlens": t_tl, "mitsuba": t_mi, "total": time.time() - t0},
    }
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    common.write_exr(os.path.join(out, "tiltlens_mean.exr"), r["mean_a"])
    common.write_exr(os.path.join(out, "mitsuba_mean.exr"), r["mean_b"])
    error_map_png(os.path.join(out, "error_map.png"), r,
                  f"{stem}: {100 * r['pass_fraction']:.2f}% pixels pass (Šidák α={args.alpha:g}), "
                  f"mean rel diff {100 * r['mean_rel_diff']:+.3f}%  [{'PASS' if ok else 'FAIL'}]"
                  + (f"  wrong camera: {args.wrong_camera}" if args.wrong_camera else ""))
    print(f"{stem}: {100 * r['pass_fraction']:.2f}% of {r['pixels']} pixels pass "
          f"(Welch, {args.batches} batches x {args.spp} spp, Šidák α={args.alpha:g}); "
          f"mean rel diff {100 * r['mean_rel_diff']:+.3f}%; {'PASS' if ok else 'FAIL'}"
          + (f" (expected FAIL: {'ok' if not ok else 'NOT OK, the test did not detect the wrong camera'})" if args.expect_fail else "")
          + f"  [{t_tl:.1f} s tiltlens, {t_mi:.1f} s Mitsuba {variant}]  ({out})", flush=True)
    if args.expect_fail:
        return 0 if not ok else 1
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
