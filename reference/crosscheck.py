#!/usr/bin/env python3
"""Statistical cross-check of a tiltlens render against Mitsuba 3 on the same scene.

    $(bash reference/setup_venv.sh) reference/crosscheck.py SCENE.toml [--tiltlens BIN]
        [--batches K] [--spp N] [--variant auto|llvm_ad_rgb|scalar_rgb] [--out DIR]
        [--camera auto|pupil|builtin] [--wrong-camera SPEC]... [--expect-fail]
        [--tiltlens-from DIR] [--results-json FILE]

1. `tiltlens export-mitsuba SCENE --out DIR/export` writes the loaded scene (src/mitsuba_export.rs);
2. `tiltlens render SCENE -o DIR/t_k.exr --spp N --seed k --quiet` for k = 0..K−1 (+ --seed-base; or, with
   --tiltlens-from, the batches of an earlier run when DIR/tiltlens_batches.json shows the same
   binary sha256, loaded-scene sha256, spp and seeds);
3. Mitsuba renders the export K times (independent sampler, seeds 10007 + seed-base + k) with the
   `tiltlens_pupil` sensor plugin (pupil_sensor.py), or the built-in thinlens/perspective when the
   export says it is exact and --camera allows it;
4. per channel, Welch's t-test (unequal variances) on the K batch means of each renderer, for
   every pixel, every 4x4 and 16x16 block sum and the whole image (common.compare_batches), with
   one Šidák correction over all these tests at a family-wise α = 1 %: when both renderers have
   the same expected image, a run fails with probability ≤ 1 %. The pixel tests see local errors
   (an edge, a shadow, a texel seam); the pooled tests see small errors spread over a region
   (a brightness, fall-off or radiometry error below the per-pixel noise).
   **Pass = no test fails** (no allowance of failing pixels).

Writes DIR/summary_TAG.json, DIR/error_map_TAG.png (both images and the signed relative
difference, failing pixels marked) and the mean images as EXR (TAG = correct or wrong_SPEC).
Exit status 1 when a test fails, 2 on usage / tool errors. The margin printed and recorded is
log10(α_per_test / smallest p): negative = passes by that many decades, positive = fails by it.

`--wrong-camera SPEC` (repeatable) deliberately perturbs the Mitsuba camera; each SPEC is compared
on its own against the same tiltlens batches. SPECs: see --help (m_p, tilt angle, tilt sign,
pivot, sensor distance in depths of focus or mm, radiometry). `--expect-fail` inverts the verdict:
exit 0 only when EVERY listed wrong camera fails, 1 when any passes (tool errors still exit 2):
reference/crosscheck_scenes.txt uses it to prove in the test command that the check sees subtle
camera errors. reference/detect_threshold.py bisects the smallest error each scene detects.

The Mitsuba variant: --variant, else $TILTLENS_MITSUBA_VARIANT, else llvm_ad_rgb when it runs,
else scalar_rgb (common.pick_variant).
"""

import argparse
import hashlib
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
    try:
        r = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    except OSError as e:
        die(f"cannot run {cmd[0]}: {e}")
    if r.returncode != 0:
        log("+ " + " ".join(cmd))
        log(r.stdout)
        log(r.stderr)
        die(f"command failed with status {r.returncode}: {' '.join(cmd)}")
    return r


WRONG_CAMERA_HELP = """perturb the Mitsuba camera (repeatable; each is checked on its own against the same tiltlens
batches): mp (m_p 2 -> 1, or 1 -> 2), tilt-sign (lens tilt negated), mp=X (m_p rendered as X),
tilt=D (lens tilt angle changed by D degrees about its own axis; an untilted lens is tilted about
x, i.e. tilt_x_deg = D), pivot=D (the lens turns about a point D mm further towards the sensor;
lens, sensor and scene otherwise in place), sensor-dof=K (sensor moved K depths of focus of one
pixel away from the lens: Δ = K·p·û/D_xp, D_xp = m_p·h_e the exit-pupil diameter,
û = ẑ_o − d̂_e), sensor-mm=D (sensor moved D mm), radiometry (irradiance <-> radiance)"""


def _axis_angle(r):
    """(unit axis, angle rad) of a rotation matrix."""
    ang = float(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    n = np.linalg.norm(w)
    if ang < 1e-12 or n < 1e-12:
        return None, 0.0
    return w / n, ang


def _rodrigues(axis, ang):
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(ang) * k + (1 - np.cos(ang)) * (k @ k)


def wrong_camera_override(cam, spec):
    """The camera keys a --wrong-camera SPEC changes (a dict for pupil_sensor.sensor_dict)."""
    name, _, val = spec.partition("=")

    def num():
        try:
            return float(val)
        except ValueError:
            die(f"--wrong-camera {spec}: {name}= needs a number, got {val!r}")

    rl = np.asarray(cam["lens_rotation"], dtype=np.float64)
    ri = np.asarray(cam["sensor_rotation"], dtype=np.float64)
    mp = float(cam["pupil_magnification"])
    if name == "mp" and not val:
        new = 1.0 if abs(mp - 1.0) > 1e-9 else 2.0
        log(f"--wrong-camera mp: rendering m_p = {new} instead of {mp}")
        return {"pupil_magnification": new}
    if name == "mp":
        new = num()
        if not new > 0:
            die(f"--wrong-camera {spec}: m_p must be > 0")
        return {"pupil_magnification": new}
    if name == "tilt-sign":
        if np.abs(rl - np.eye(3)).max() > 1e-12:
            log("--wrong-camera tilt-sign: lens rotation transposed (tilt angles negated)")
            return {"lens_rotation": rl.T.tolist()}
        if np.abs(ri - np.eye(3)).max() > 1e-12:
            log("--wrong-camera tilt-sign: sensor rotation transposed (tilt angles negated)")
            return {"sensor_rotation": ri.T.tolist()}
        die("--wrong-camera tilt-sign needs a tilted lens or sensor in the scene")
    if name == "tilt":
        d = np.radians(num())
        axis, ang = _axis_angle(rl)
        if axis is None:
            # R = Rx(−tilt_x) (shared/CONVENTIONS.md): tilt_x_deg = D turns the axis towards +y.
            axis, ang = np.array([-1.0, 0.0, 0.0]), 0.0
        return {"lens_rotation": _rodrigues(axis, ang + d).tolist()}
    if name == "pivot":
        dz = num()
        # New frame {C'} = {C} moved by dz along z (origin at the new pivot): pupils and sensor
        # keep their untilted places, the lens rotation now turns about (0, 0, dz).
        wfc = np.asarray(cam["world_from_camera"], dtype=np.float64) @ np.array(
            [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, dz], [0, 0, 0, 1]], dtype=np.float64)
        return {"world_from_camera": wfc.tolist(),
                "entrance_pupil_mm": float(cam["entrance_pupil_mm"]) - dz,
                "exit_pupil_mm": float(cam["exit_pupil_mm"]) - dz,
                "sensor_distance_mm": float(cam["sensor_distance_mm"]) - dz}
    if name in ("sensor-dof", "sensor-mm"):
        if name == "sensor-mm":
            dz = num()
        else:
            dxp = mp * float(cam["entrance_pupil_diameter_mm"])
            if not dxp > 0:
                die(f"--wrong-camera {spec}: a pinhole has no depth of focus; use sensor-mm=D")
            uh = float(cam["sensor_distance_mm"]) - float(cam["exit_pupil_mm"])
            dz = num() * float(cam["pixel_pitch_mm"]) * abs(uh) / dxp
            log(f"--wrong-camera {spec}: sensor moved {dz:+.5f} mm (one pixel's depth of focus = "
                f"{float(cam['pixel_pitch_mm']) * abs(uh) / dxp:.5f} mm)")
        return {"sensor_distance_mm": float(cam["sensor_distance_mm"]) + dz}
    if name == "radiometry" and not val:
        return {"radiometry": "radiance" if cam["radiometry"] == "irradiance" else "irradiance"}
    die(f"unknown --wrong-camera {spec!r}")


def sha256_file(path, h=None):
    h = h or hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h


def export_digest(export):
    """sha256 over the export directory (relative names and contents): the loaded scene."""
    h = hashlib.sha256()
    for dirpath, dirs, files in os.walk(export):
        dirs.sort()
        for fn in sorted(files):
            p = os.path.join(dirpath, fn)
            h.update(os.path.relpath(p, export).encode() + b"\0")
            if fn.endswith(".exr"):
                # Texture EXRs: hash the decoded texels. The exporter's EXR bytes differ from
                # run to run for identical pixels (measured: 143 k of 5.5 MB bytes differ, the
                # pixel arrays are equal; presumably the chunk order of parallel compression).
                import mitsuba as mi

                arr = np.ascontiguousarray(np.array(mi.Bitmap(p), dtype=np.float32))
                h.update(str(arr.shape).encode())
                h.update(arr.tobytes())
            else:
                sha256_file(p, h)
    return h.hexdigest()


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


def append_result(path, summary):
    """Append `summary` to the JSON array in `path` (created when missing), atomically."""
    runs = []
    if os.path.exists(path):
        try:
            with open(path) as f:
                runs = json.load(f)
        except ValueError as e:
            die(f"{path}: not a JSON array of results ({e}); delete it or pick another --results-json")
        if not isinstance(runs, list):
            die(f"{path}: expected a JSON array of results")
    runs.append(summary)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(runs, f, indent=1)
    os.replace(tmp, path)


def tiltlens_batches(args, tl, export, out):
    """The K tiltlens batch images: rendered into `out`, or reused from --tiltlens-from DIR when
    DIR's record shows the same binary (sha256), the same loaded scene (sha256 of the export),
    spp, seeds and batch count. Returns (images, seconds spent rendering, where they came from, the record)."""
    key = {
        "binary_sha256": sha256_file(tl if os.path.sep in tl else shutil.which(tl) or tl).hexdigest(),
        "export_sha256": export_digest(export),
        "spp": args.spp,
        "seeds": list(range(args.seed_base, args.seed_base + args.batches)),
    }
    if args.tiltlens_from:
        rec = os.path.join(args.tiltlens_from, "tiltlens_batches.json")
        try:
            with open(rec) as f:
                old = json.load(f)
        except (OSError, ValueError):
            old = None
        if old == key:
            imgs = [common.read_exr_rgb(os.path.join(args.tiltlens_from, f"t_{k}.exr")) for k in range(args.batches)]
            return imgs, 0.0, os.path.abspath(args.tiltlens_from), key
        log(f"crosscheck: {rec} does not match this binary/scene/spp/batches; rendering afresh")
    t = time.time()
    imgs = []
    # The record is rewritten only after all batches exist: a run that dies half-way leaves none.
    stale = os.path.join(out, "tiltlens_batches.json")
    if os.path.exists(stale):
        os.remove(stale)
    for k in range(args.batches):
        p = os.path.join(out, f"t_{k}.exr")
        run([tl, "render", args.scene, "-o", p, "--spp", str(args.spp), "--seed", str(args.seed_base + k), "--quiet"])
        imgs.append(common.read_exr_rgb(p))
    with open(os.path.join(out, "tiltlens_batches.json"), "w") as f:
        json.dump(key, f, indent=1)
    return imgs, time.time() - t, os.path.abspath(out), key


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene")
    ap.add_argument("--tiltlens", default=None, help="tiltlens binary (default: $TILTLENS_BIN, target/{release,debug}/tiltlens, PATH)")
    ap.add_argument("--batches", type=int, default=16, help="independent renders per renderer (the per-pixel tests have K−1 dof per side: more batches, more power)")
    ap.add_argument("--spp", type=int, default=64, help="samples per pixel of each batch, both renderers (use ≥ 64 and a power of two: see README)")
    ap.add_argument("--variant", default="auto")
    ap.add_argument("--out", default=None)
    ap.add_argument("--camera", default="auto", choices=["auto", "pupil", "builtin"])
    ap.add_argument("--scalar-mitsuba-spp", type=int, default=None,
                    help="Mitsuba's spp per batch when the variant is scalar_rgb and the camera is the Python plugin "
                         "(called per sample there, ~50x slower than in llvm_ad_rgb); tiltlens keeps --spp. "
                         "Welch's test allows the unequal variances.")
    ap.add_argument("--wrong-camera", action="append", default=[], metavar="SPEC", help=WRONG_CAMERA_HELP)
    ap.add_argument("--alpha", type=float, default=0.01, help="family-wise false-alarm rate over all tests of one comparison")
    ap.add_argument("--expect-fail", action="store_true",
                    help="invert the verdict: exit 0 only when EVERY --wrong-camera comparison fails")
    ap.add_argument("--tiltlens-from", default=None, metavar="DIR",
                    help="reuse the tiltlens batches of an earlier run's --out DIR when binary, scene, spp and batches match")
    ap.add_argument("--seed-base", type=int, default=0,
                    help="tiltlens seeds BASE..BASE+K−1, Mitsuba seeds 10007+BASE+k (another independent run, e.g. to check the false-alarm rate)")
    ap.add_argument("--results-json", default=None, metavar="FILE", help="append one object per comparison to the JSON array in FILE")
    args = ap.parse_args(argv)
    if args.batches < 2:
        die("--batches must be ≥ 2 (the test needs batch variances)")
    if args.expect_fail and not args.wrong_camera:
        die("--expect-fail needs at least one --wrong-camera")
    tl = args.tiltlens or default_tiltlens()
    stem = os.path.splitext(os.path.basename(args.scene))[0]
    out = args.out or os.path.join(common.ROOT, "target", "crosscheck", stem)
    os.makedirs(out, exist_ok=True)
    export = os.path.join(out, "export")
    if os.path.isdir(export):
        shutil.rmtree(export)

    variant = common.pick_variant(args.variant)
    import load_export

    t0 = time.time()
    run([tl, "export-mitsuba", args.scene, "--out", export])
    tiltlens_imgs, t_tl, tl_from, tl_key = tiltlens_batches(args, tl, export, out)
    a = np.stack(tiltlens_imgs)
    doc = load_export.read_export(export)

    configs = args.wrong_camera or [None]
    verdicts = []
    for spec in configs:
        override = wrong_camera_override(doc["camera"], spec) if spec else None
        camera = "pupil" if override else args.camera
        uses_plugin = camera == "pupil" or doc["camera"]["kind"] == "pupil"
        mi_spp = args.spp
        if variant == "scalar_rgb" and uses_plugin and args.scalar_mitsuba_spp:
            mi_spp = args.scalar_mitsuba_spp
            log(f"crosscheck: scalar_rgb with the Python sensor plugin: Mitsuba renders {mi_spp} spp per batch (tiltlens {args.spp})")
        t_mi = time.time()
        scene = load_export.load(export, spp=mi_spp, camera=camera, override=override)
        b = np.stack([load_export.render(scene, spp=mi_spp, seed=10007 + args.seed_base + k) for k in range(args.batches)])
        t_mi = time.time() - t_mi
        if a.shape != b.shape:
            die(f"image sizes differ: tiltlens {a.shape[1:]} vs Mitsuba {b.shape[1:]}")
        r = common.compare_batches(a, b, args.alpha)
        ok = r["passed"]
        tag = f"wrong_{spec.replace('=', '_')}" if spec else "correct"
        summary = {
            "scene": os.path.relpath(os.path.abspath(args.scene), common.ROOT),
            "variant": variant,
            "mitsuba_camera": "tiltlens_pupil" if uses_plugin else doc["camera"]["kind"],
            "wrong_camera": spec,
            "camera_override": override,
            "batches": args.batches,
            "seed_base": args.seed_base,
            "spp_per_batch": args.spp,
            "mitsuba_spp_per_batch": mi_spp,
            "width": int(a.shape[2]),
            "height": int(a.shape[1]),
            "pass_fraction": r["pass_fraction"],
            "failing_pixels": r["failing_pixels"],
            "failing_tests": r["failing_tests"],
            "tests": r["tests"],
            "levels": r["levels"],
            "log10_alpha_over_min_p": r["log10_alpha_over_min_p"],
            "alpha_total": r["alpha_total"],
            "alpha_per_test": r["alpha_per_test"],
            "mean_rel_diff": r["mean_rel_diff"],
            "median_abs_pixel_rel_diff": r["median_abs_pixel_rel_diff"],
            "passed": bool(ok),
            "expect_fail": bool(args.expect_fail),
            "tiltlens_batches_from": os.path.relpath(tl_from, common.ROOT),
            "tiltlens_binary_sha256": tl_key["binary_sha256"],
            "seconds": {"tiltlens": t_tl, "mitsuba": t_mi, "total": time.time() - t0},
        }
        with open(os.path.join(out, f"summary_{tag}.json"), "w") as f:
            json.dump(summary, f, indent=2)
        if args.results_json:
            append_result(args.results_json, summary)
        common.write_exr(os.path.join(out, f"mitsuba_mean_{tag}.exr"), r["mean_b"])
        error_map_png(os.path.join(out, f"error_map_{tag}.png"), r,
                      f"{stem}: {r['failing_tests']} of {r['tests']} tests fail (Šidák α={args.alpha:g}), "
                      f"{r['failing_pixels']} px; mean rel diff {100 * r['mean_rel_diff']:+.3f}%  [{'PASS' if ok else 'FAIL'}]"
                      + (f"  wrong camera: {spec}" if spec else ""))
        lvl = ", ".join(f"{l['block_px']}{'px' if l['block_px'] != 'image' else ''}: {l['failing_tests']}" for l in r["levels"])
        print(f"{stem}{' [wrong camera ' + spec + ']' if spec else ''}: {r['failing_tests']} of {r['tests']} tests fail "
              f"(failing per block size {lvl}; Welch, {args.batches} batches x {args.spp} spp, Šidák α={args.alpha:g}); "
              f"margin log10(α/min p) = {r['log10_alpha_over_min_p']:+.2f}; mean rel diff {100 * r['mean_rel_diff']:+.3f}%; "
              f"{'PASS' if ok else 'FAIL'}"
              + (f" (expected FAIL: {'ok' if not ok else 'NOT OK, the test did not detect the wrong camera'})" if args.expect_fail else "")
              + f"  [{t_tl:.1f} s tiltlens, {t_mi:.1f} s Mitsuba {variant}]  ({out})", flush=True)
        verdicts.append(ok)
    common.write_exr(os.path.join(out, "tiltlens_mean.exr"), a.mean(0))
    if args.expect_fail:
        return 0 if not any(verdicts) else 1
    return 0 if all(verdicts) else 1


if __name__ == "__main__":
    sys.exit(main())
