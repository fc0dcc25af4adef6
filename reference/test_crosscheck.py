#!/usr/bin/env python3
"""End-to-end test of crosscheck.py without the tiltlens CLI: a stand-in `tiltlens` (written to a
temporary directory) answers `export-mitsuba` by copying a hand-made export and `render` by
rendering that export with the independent pupil sensor plugin (pupil_sensor.py, the paper's
equations) in Mitsuba.

- Untilted m_p = 1 radiance camera: crosscheck renders its Mitsuba side with Mitsuba's *built-in*
  `thinlens` (the export's kind), the stand-in with the pupil plugin: two independent camera
  implementations (the thin-lens parameters are derived here as in src/mitsuba_export.rs), so a
  pass says that the pupil model with m_p = 1 is the thin lens and that the export's thin-lens
  mapping (origin, aperture, focus distance, field of view, orientation) is right.
- Tilted m_p = 1.4 camera: both sides use the plugin (no built-in is exact): this checks the
  statistics and the --wrong-camera machinery (an A/A test: it must pass with the same camera).

Checks: the correct camera passes (exit 0); --wrong-camera mp and --wrong-camera tilt-sign fail
(exit 1), and with --expect-fail the verdicts invert. Exits non-zero on failure.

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
scene = load_export.load(export, spp=spp, camera="pupil")  # never the built-in camera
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
        # (case, wrong camera, --expect-fail, wanted exit status)
        plan = [("untilted", None, False, 0), ("untilted", "mp", False, 1), ("tilted", None, False, 0),
                ("tilted", "tilt-sign", False, 1), ("tilted", "mp", False, 1), ("tilted", "mp", True, 0)]
        for name, wrong, expect_fail, want in plan:
            toml = dict(cases)[name]
            cmd = [sys.executable, os.path.join(HERE, "crosscheck.py"), toml, "--tiltlens", fake, "--batches", "6",
                   "--spp", "32", "--variant", variant, "--out", os.path.join(d, f"out_{name}_{wrong}_{expect_fail}")]
            if wrong:
                cmd += ["--wrong-camera", wrong]
            if expect_fail:
                cmd += ["--expect-fail"]
            # Wrong cameras reuse the stand-in's batches of the correct run (--tiltlens-from; its
            # record must match), which also tests the reuse: the summary must say where from.
            reuse = os.path.join(d, f"out_{name}_None_False") if wrong else None
            if reuse:
                cmd += ["--tiltlens-from", reuse]
            r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            line = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-800:]
            ok = r.returncode == want
            if reuse and ok:
                tag = f"wrong_{wrong.replace('=', '_')}"
                summ = json.load(open(os.path.join(d, f"out_{name}_{wrong}_{expect_fail}", f"summary_{tag}.json")))
                if os.path.realpath(os.path.join(os.path.dirname(HERE), summ["tiltlens_batches_from"])) != os.path.realpath(reuse):
                    ok = False
                    line += f"  [batches came from {summ['tiltlens_batches_from']}, not reused from {reuse}]"
            print(("PASS " if ok else "FAIL ") + f"{name} wrong-camera={wrong}{' --expect-fail' if expect_fail else ''}: exit {r.returncode} (want {want}): {line}", flush=True)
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
