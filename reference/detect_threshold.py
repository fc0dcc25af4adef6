#!/usr/bin/env python3
"""Smallest camera error the cross-check detects, per scene: bisection of --wrong-camera magnitudes.

    $(bash reference/setup_venv.sh) reference/detect_threshold.py OUT_DIR [--spp N] [--batches K]
        [--kinds mp,tilt,pivot,sensor-dof,radiometry] [--steps 4] [--json FILE]

OUT_DIR is a finished `crosscheck.py SCENE --out OUT_DIR` run (its export and tiltlens batches,
recorded in OUT_DIR/tiltlens_batches.json, are reused as they are). For each error kind the
Mitsuba side renders the perturbed camera with the crosscheck's seeds and statistic
(common.compare_batches: pixel + pooled block Welch tests, Šidák family-wise 1 %), and the
magnitude is bisected on a log scale between a passing and a failing value. Reported: the
interval [largest magnitude that passed, smallest that failed]. The threshold is itself a random
quantity (it depends on the noise of this one set of batches); read it to a factor of ~1.5.

Kinds and units (crosscheck.py --wrong-camera): mp = relative change of m_p (m_p·(1 − x)),
tilt = degrees subtracted from the lens tilt (about its own axis; about x when untilted),
pivot = mm the pivot moves towards the sensor, sensor-dof = depths of focus of one pixel the
sensor moves away from the lens (sensor-mm for a pinhole: mm); radiometry = swapped
(one comparison: verdict and margin).
"""

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import common  # noqa: E402
from common import log  # noqa: E402

# (kind, spec for magnitude x, first magnitude tried, largest magnitude tried)
KINDS = {
    "mp": (lambda cam, x: f"mp={float(cam['pupil_magnification']) * (1 - float(x))!r}", 0.05, 0.5),
    "tilt": (lambda cam, x: f"tilt={-float(x)!r}", 0.5, 8.0),
    "pivot": (lambda cam, x: f"pivot={float(x)!r}", 1.0, 16.0),
    "sensor-dof": (lambda cam, x: f"sensor-dof={float(x)!r}", 1.0, 16.0),
    "sensor-mm": (lambda cam, x: f"sensor-mm={float(x)!r}", 0.1, 10.0),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir")
    ap.add_argument("--kinds", default="mp,tilt,pivot,sensor-dof,radiometry")
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--alpha", type=float, default=0.01)
    ap.add_argument("--variant", default="auto")
    ap.add_argument("--json", default=None, help="append the result (one JSON line) to this file")
    args = ap.parse_args()
    common.pick_variant(args.variant)
    import crosscheck
    import load_export

    rec_path = os.path.join(args.out_dir, "tiltlens_batches.json")
    with open(rec_path) as f:
        rec = json.load(f)
    spp, k_batches = int(rec["spp"]), len(rec["seeds"])
    export = os.path.join(args.out_dir, "export")
    if crosscheck.export_digest(export) != rec["export_sha256"]:
        raise SystemExit(f"{args.out_dir}: export does not match the recorded tiltlens batches")
    a = np.stack([common.read_exr_rgb(os.path.join(args.out_dir, f"t_{k}.exr")) for k in range(k_batches)])
    doc = load_export.read_export(export)
    cam = doc["camera"]
    tilted = np.abs(np.asarray(cam["lens_rotation"]) - np.eye(3)).max() > 1e-12
    pinhole = float(cam["entrance_pupil_diameter_mm"]) == 0.0

    def fails(spec):
        override = crosscheck.wrong_camera_override(cam, spec)
        scene = load_export.load(export, spp=spp, camera="pupil", override=override)
        b = np.stack([load_export.render(scene, spp=spp, seed=10007 + sd) for sd in rec["seeds"]])
        r = common.compare_batches(a, b, args.alpha)
        log(f"  {spec}: {r['failing_tests']} failing tests, margin {r['log10_alpha_over_min_p']:+.2f}")
        return not r["passed"], r

    result = {"out_dir": os.path.relpath(os.path.abspath(args.out_dir), common.ROOT), "spp_per_batch": spp,
              "batches": k_batches, "thresholds": {}}
    t0 = time.time()
    for kind in args.kinds.split(","):
        if kind == "pivot" and not tilted:
            result["thresholds"][kind] = "n/a (untilted lens: the pivot is invisible)"
            continue
        if kind == "radiometry":  # not a magnitude: one comparison, its verdict and margin
            f, r = fails("radiometry")
            result["thresholds"][kind] = {"fails": f, "log10_alpha_over_min_p": r["log10_alpha_over_min_p"],
                                          "failing_tests": r["failing_tests"]}
            continue
        if kind == "sensor-dof" and pinhole:
            kind = "sensor-mm"
        make, x, xmax = KINDS[kind]
        lo, hi = None, None
        # Bracket by halving (while it fails) or doubling (while it passes), then bisect
        # geometrically between the last magnitude that passed and the first that failed.
        if fails(make(cam, x))[0]:
            hi = x
            for _ in range(10):
                x /= 2
                if not fails(make(cam, x))[0]:
                    lo = x
                    break
                hi = x
        else:
            lo = x
            while x * 2 <= xmax:
                x *= 2
                if fails(make(cam, x))[0]:
                    hi = x
                    break
                lo = x
        if hi is None or lo is None:
            result["thresholds"][kind] = f"not detected up to {lo!r}" if hi is None else f"detected down to {hi!r}"
            continue
        for _ in range(args.steps):
            mid = float(np.sqrt(lo * hi))
            if fails(make(cam, mid))[0]:
                hi = mid
            else:
                lo = mid
        result["thresholds"][kind] = {"passes_at": lo, "fails_at": hi, "spec_at_fail": make(cam, hi)}
        log(f"{args.out_dir}: {kind}: passes at {lo:.4g}, fails at {hi:.4g}")
    result["seconds"] = time.time() - t0
    print(json.dumps(result))
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps(result) + "\n")


if __name__ == "__main__":
    main()
