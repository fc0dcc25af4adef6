#!/usr/bin/env python3
"""End-to-end test of crosscheck.py without the tiltlens CLI: a stand-in `tiltlens` (written to a
temporary directory) answers `export-mitsuba` by copying a hand-made export and `render` by
rendering that export with Mitsuba's *built-in* camera (for an untilted m_p = 1 radiance camera,
which crosscheck renders with the independent pupil plugin) or the pupil plugin (tilted camera).

Checks: the correct camera passes (exit 0); --wrong-camera mp and --wrong-camera tilt-sign fail
(exit 1). Exits non-zero on failure.

    $(bash reference/setup_venv.sh) reference/test_crosscheck.py [--variant ...]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

FAKE = r'''#!{python}
import shutil, sys
sys.path.insert(0, {here!r})
args = sys.argv[1:]
export = open(args[1]).read().strip()
if args[0] == "export-mitsuba":
    shutil.copytree(export, args[args.index("--out") + 1])
    sys.exit(0)
assert args[0] == "render", args
import common, load_export
common.pick_variant({variant!r})
out, spp, seed = args[args.index("-o") + 1], int(args[args.index("--spp") + 1]), int(args[args.index("--seed") + 1])
scene = load_export.load(export, spp=spp, camera="auto")
common.write_exr(out, load_export.render(scene, spp=spp, seed=seed))
'''


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--variant", default="auto")
    args = ap.parse_args()
    import common

    variant = common.pick_variant(args.variant)
    import mitsuba as mi
    import test_pupil_sensor as tp

    fails = []
    with tempfile.TemporaryDirectory() as d:
        fake = os.path.join(d, "tiltlens")
        with open(fake, "w") as f:
            f.write(FAKE.format(python=sys.executable, here=HERE, variant=variant))
        os.chmod(fake, 0o755)
        cases = []
        for name, tilt in (("untilted", False), ("tilted", True)):
            ex = os.path.join(d, f"export_{name}")
            tp.write_mini_export(mi, ex, "perspective" if not tilt else "pupil")
            doc = json.load(open(os.path.join(ex, "scene.json")))
            doc["camera"]["entrance_pupil_diameter_mm"] = 4.0
            if tilt:
                doc["camera"]["lens_rotation"] = tp.rot(1.0, 0.5).tolist()
                doc["camera"]["pupil_magnification"] = 1.4
            else:  # make it a thin lens focused at 1000 mm (û = 52 → f = 52·1000/1052)
                doc["camera"].update({"kind": "thinlens", "aperture_radius": 2.0, "focus_distance": 1000.0,
                                      "focal_length_mm": 52.0 * 1000.0 / 1052.0})
            json.dump(doc, open(os.path.join(ex, "scene.json"), "w"))
            toml = os.path.join(d, f"{name}.toml")
            open(toml, "w").write(ex + "\n")
            cases.append((name, toml))
        plan = [("untilted", None, 0), ("untilted", "mp", 1), ("tilted", None, 0), ("tilted", "tilt-sign", 1), ("tilted", "mp", 1)]
        for name, wrong, want in plan:
            toml = dict(cases)[name]
            cmd = [sys.executable, os.path.join(HERE, "crosscheck.py"), toml, "--tiltlens", fake, "--batches", "6",
                   "--spp", "32", "--variant", variant, "--out", os.path.join(d, f"out_{name}_{wrong}")]
            if wrong:
                cmd += ["--wrong-camera", wrong]
            r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            line = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-800:]
            ok = r.returncode == want
            print(("PASS " if ok else "FAIL ") + f"{name} wrong-camera={wrong}: exit {r.returncode} (want {want}): {line}", flush=True)
            if not ok:
                fails.append(name)
                print(r.stderr[-2000:])
        keep = os.environ.get("CROSSCHECK_TEST_KEEP")
        if keep:
            shutil.copytree(d, keep, dirs_exist_ok=True, ignore=shutil.ignore_patterns("*.exr"))
    print("all checks passed" if not fails else f"{len(fails)} check(s) failed")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
