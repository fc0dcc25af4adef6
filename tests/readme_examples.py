#!/usr/bin/env python3
"""Run the README's code blocks as a user would copy them, so the README cannot drift.

    python3 tests/readme_examples.py [--readme README.md] [--python PY] [--list]

Every ```sh / ```bash block runs in bash (`set -euo pipefail`) from the repository root, in file
order, with `target/release` on PATH — what the README's install step does — and every ```python
block with PY (the test command passes the Mitsuba venv's python, which has numpy), or, when the
block imports the `tiltlens` package, with PACKAGE_PY (the venv `python/run_tests.sh` installed
the package into). Blocks share
the output folder `out/`, so a later block can read what an earlier one wrote (the dataset snippet
reads the main job's `out/cards`).

Skipped, on purpose and only these:
- lines that call `tests/run_all.sh` (this script is part of it: running it would recurse);
- blocks whose first line is a comment starting with `# (not run by the README check:` that says
  why (e.g. a Slurm array job). The script prints every skipped block so the list stays visible.

Exit status 1 if any block fails; the failing block, its exit status and its output are printed.
"""
import argparse
import os
import re
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SKIP_MARK = "# (not run by the README check:"
BLOCK = re.compile(r"^```([A-Za-z0-9_+-]*)[^\n]*\n(.*?)^```\s*$", re.S | re.M)


def blocks(text):
    for m in BLOCK.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        yield line, m.group(1).lower(), m.group(2)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--readme", default=os.path.join(ROOT, "README.md"))
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--package-python", default=None, help="python with the tiltlens package installed")
    ap.add_argument("--list", action="store_true", help="only list the blocks and what would run")
    a = ap.parse_args()
    text = open(a.readme, encoding="utf-8").read()
    env = dict(os.environ)
    env["PATH"] = os.path.join(ROOT, "target", "release") + os.pathsep + env.get("PATH", "")
    ran = skipped = failed = 0
    for line, lang, body in blocks(text):
        if lang not in ("sh", "bash", "python"):
            continue
        where = f"README.md:{line} ({lang})"
        first = body.lstrip().splitlines()[0] if body.strip() else ""
        if first.startswith(SKIP_MARK):
            print(f"readme: skip {where}: {first[len(SKIP_MARK):].rstrip(')').strip()}")
            skipped += 1
            continue
        if lang == "python":
            py = a.python
            if re.search(r"^\s*import .*\btiltlens\b|^\s*from tiltlens\b", body, re.M):
                if not a.package_python and not a.list:
                    print(f"readme: FAILED {where}: the block imports tiltlens; give --package-python")
                    failed += 1
                    continue
                py = a.package_python
            cmd = [py, "-c", body]
        else:
            kept = [ln for ln in body.splitlines() if "tests/run_all.sh" not in ln]
            if len(kept) != len(body.splitlines()):
                print(f"readme: {where}: leaving out the test-command line (this check is part of it)")
            cmd = ["bash", "-c", "set -euo pipefail\n" + "\n".join(kept)]
        if a.list:
            print(f"readme: would run {where}")
            continue
        t0 = time.time()
        print(f"readme: run {where} ...", flush=True)
        p = subprocess.run(cmd, cwd=ROOT, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True)
        dt = time.time() - t0
        if p.returncode != 0:
            failed += 1
            print(f"readme: FAILED {where}: exit {p.returncode} after {dt:.1f} s\n--- block ---\n{body}--- stdout (tail) ---\n"
                  f"{p.stdout[-3000:]}\n--- stderr (tail) ---\n{p.stderr[-3000:]}")
        else:
            ran += 1
            print(f"readme: ok {where} in {dt:.1f} s")
    print(f"readme: {ran} passed, {failed} failed, {skipped} skipped")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
