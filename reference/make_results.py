#!/usr/bin/env python3
"""Regenerate the cross-check tables of reference/RESULTS.md and README.md from measured results.

    python3 reference/make_results.py [--results target/crosscheck-results.json]
        [--thresholds target/crosscheck-thresholds.json] [--files reference/RESULTS.md README.md]

--results: the JSON array that reference/run_crosscheck.sh (the test command's cross-check) writes;
--thresholds: the JSON lines of reference/detect_threshold.py (optional). Each table is replaced
between its markers `<!-- NAME:begin -->` and `<!-- NAME:end -->` (NAME = crosscheck-table,
mustfail-table, threshold-table); a file without a table's markers keeps its text. Nothing
here is typed by hand: every figure comes from the two files. Plain Python (no numpy needed).
"""

import argparse
import json
import os
import re
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

LABELS = {
    "a_cards_thinlens": "(a) cards, untilted m_p = 1, radiance",
    "b_cards_tilted": "(b) cards, lens 8° / sensor 5°, m_p = 2, pivot 5 mm off the EP, irradiance",
    "c_cornell_box": "(c) closed diffuse box, area light, depth 5",
    "d_lights": "(d) point + spot + directional lights, irradiance",
    "e_gltf_textured": "(e) Blender glTF (textured quad) + trimesh .glb box, pinhole",
    "f_compound_tilt": "(f) compound lens tilt x + y, m_p = 1.5, pivot 4 mm, sensor tilt",
}

WRONG = {
    "mp": "m_p 2 → 1 (1 → 2)",
    "tilt-sign": "lens tilt negated",
    "radiometry": "radiometry swapped (irradiance ↔ radiance)",
}


def wrong_label(spec, cam_override):
    name, _, val = spec.partition("=")
    if not val:
        return WRONG.get(name, spec)
    if name == "mp":
        return f"m_p rendered as {float(val):g}"
    if name == "tilt":
        return f"lens tilt angle {float(val):+g}°"
    if name == "pivot":
        return f"pivot moved {float(val):g} mm"
    if name == "sensor-dof":
        return f"sensor moved {float(val):g} px depth of focus"
    if name == "sensor-mm":
        return f"sensor moved {float(val):g} mm"
    return spec


def stem(r):
    return os.path.splitext(os.path.basename(r["scene"]))[0]


def levels_cell(r):
    return " / ".join(str(l["failing_tests"]) for l in r["levels"])


def secs(r):
    s = r["seconds"]
    return f"{s['tiltlens']:.1f} / {s['mitsuba']:.1f} / {s['total']:.1f}"


def crosscheck_table(runs):
    out = ["| scene | Mitsuba camera | pixels | batches x spp | failing tests (px / 4x4 / 16x16 / image) of all | "
           "margin log10(α/min p) | mean rel. diff | s (tl / mi / total) | result |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        if r.get("wrong_camera") or "scene" not in r:
            continue
        out.append(f"| {LABELS.get(stem(r), stem(r))} | `{r['mitsuba_camera']}` | {r['width']}x{r['height']} | "
                   f"{r['batches']} x {r['spp_per_batch']} | {levels_cell(r)} of {r['tests']} | "
                   f"{r['log10_alpha_over_min_p']:+.2f} | {100 * r['mean_rel_diff']:+.3f} % | {secs(r)} | "
                   f"{'pass' if r['passed'] else '**FAIL**'} |")
    return out


def mustfail_table(runs):
    out = ["| scene | wrong Mitsuba camera | failing tests (px / 4x4 / 16x16 / image) of all | failing pixels | "
           "margin log10(α/min p) | mean rel. diff | s (mi) | result |",
           "|---|---|---|---|---|---|---|---|"]
    for r in runs:
        if not r.get("wrong_camera"):
            continue
        out.append(f"| {LABELS.get(stem(r), stem(r)).split(',')[0]} | {wrong_label(r['wrong_camera'], r.get('camera_override'))} "
                   f"(`{r['wrong_camera']}`) | {levels_cell(r)} of {r['tests']} | {r['failing_pixels']} | "
                   f"{r['log10_alpha_over_min_p']:+.1f} | {100 * r['mean_rel_diff']:+.3f} % | {r['seconds']['mitsuba']:.1f} | "
                   + ("**fails, as required**" if not r["passed"] else "**PASSES: not detected**") + " |")
    return out


def threshold_table(thr):
    kinds = ["mp", "tilt", "pivot", "sensor-dof", "radiometry"]
    head = {"mp": "m_p, relative", "tilt": "lens tilt, °", "pivot": "pivot, mm", "sensor-dof": "sensor, px depth of focus (pinhole: mm)",
            "radiometry": "radiometry swapped: margin"}
    out = ["| scene | batches x spp | " + " | ".join(head[k] for k in kinds) + " |", "|---" * (len(kinds) + 2) + "|"]
    for t in thr:
        st = os.path.basename(t["out_dir"].rstrip("/"))
        cells = []
        for k in kinds:
            v = t["thresholds"].get(k, t["thresholds"].get("sensor-mm") if k == "sensor-dof" else None)
            if v is None:
                cells.append("–")
            elif isinstance(v, str):
                cells.append(v)
            elif k == "radiometry":
                cells.append(f"{'fails' if v['fails'] else 'PASSES'}, {v['log10_alpha_over_min_p']:+.1f}")
            else:
                unit = " mm" if k == "sensor-dof" and "sensor-mm" in t["thresholds"] else ""
                fmt = (lambda x: f"{100 * x:.2g} %") if k == "mp" else (lambda x: f"{x:.3g}{unit}")
                cells.append(f"{fmt(v['passes_at'])} – {fmt(v['fails_at'])}")
        out.append(f"| {LABELS.get(st, st).split(',')[0]} | {t['batches']} x {t['spp_per_batch']} | " + " | ".join(cells) + " |")
    return out


def replace(text, name, lines):
    pat = re.compile(rf"(<!-- {name}:begin -->\n).*?(<!-- {name}:end -->)", re.S)
    if not pat.search(text):
        return text, False
    return pat.sub(lambda m: m.group(1) + "\n".join(lines) + "\n" + m.group(2), text), True


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--results", default=os.path.join(ROOT, "target", "crosscheck-results.json"))
    ap.add_argument("--thresholds", default=os.path.join(ROOT, "target", "crosscheck-thresholds.json"))
    ap.add_argument("--files", nargs="+", default=[os.path.join(HERE, "RESULTS.md"), os.path.join(ROOT, "README.md")])
    args = ap.parse_args()
    try:
        runs = json.load(open(args.results))
    except (OSError, ValueError) as e:
        sys.exit(f"make_results: cannot read {args.results}: {e}")
    tables = {"crosscheck-table": crosscheck_table(runs), "mustfail-table": mustfail_table(runs)}
    wall = [r for r in runs if "wall_s" in r]
    if wall:
        w = wall[-1]
        sha = sorted({r["tiltlens_binary_sha256"][:12] for r in runs if "tiltlens_binary_sha256" in r})
        tables["crosscheck-wall"] = [f"Whole cross-check (self-tests + {w['lines']} lines): **{w['wall_s']:.0f} s** on "
                                     f"{w['cpus']} CPUs (load average at the end {w['load_average'][0]:.1f}); git HEAD "
                                     f"`{(w.get('git_head') or '?')[:10]}`{' + uncommitted changes' if w.get('git_dirty') else ''}, "
                                     f"tiltlens sha256 `{', '.join(sha) or '?'}…`."]
    if os.path.exists(args.thresholds):
        thr = [json.loads(l) for l in open(args.thresholds) if l.strip()]
        tables["threshold-table"] = threshold_table(thr)
    for path in args.files:
        text = open(path).read()
        done = []
        for name, lines in tables.items():
            text, ok = replace(text, name, lines)
            if ok:
                done.append(name)
        with open(path + ".tmp", "w") as f:
            f.write(text)
        os.replace(path + ".tmp", path)
        print(f"make_results: {os.path.relpath(path, ROOT)}: {', '.join(done) or 'no markers'}")


if __name__ == "__main__":
    main()
