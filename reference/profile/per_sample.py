#!/usr/bin/env python3
"""Instructions per camera sample, by stage and by source line owner, from two callgrind self-cost
listings of the same render at two sample counts (the difference cancels the scene load, the
PSF/through-focus table build, the per-pixel probe and the output; reference/profile/diffraction_cost.sh):
    python3 reference/profile/per_sample.py LO.self.txt HI.self.txt SAMPLES [TOP]
SAMPLES = (spp_hi - spp_lo) x pixels. Stages as in buckets.py (its rules, run on each listing),
plus the psf.rs share (code of src/psf.rs, inlined wherever) and the TOP file:function rows."""
import contextlib
import io
import os
import re
import runpy
import sys
from collections import defaultdict

here = os.path.dirname(os.path.abspath(__file__))


def stages(path):
    argv = sys.argv
    sys.argv = ["buckets.py", path]
    with contextlib.redirect_stdout(io.StringIO()):
        g = runpy.run_path(os.path.join(here, "buckets.py"))
    sys.argv = argv
    return g["buckets"], g["total"]


line_re = re.compile(r"^\s*([\d,]+)\s+\(\s*[\d.]+%\)\s+(.*?):(.*?)(\s+\[.*\])?$")


def rows(path):
    out = defaultdict(int)
    for line in open(path):
        m = line_re.match(line)
        if m:
            f = re.sub(r"^/.*?/(src/[^/]+.*)$", r"\1", m.group(2)) if "/.cargo/" not in m.group(2) and "/rustc/" not in m.group(2) else os.path.basename(m.group(2))
            out[(f, m.group(3)[:90])] += int(m.group(1).replace(",", ""))
    return out


lo, hi, n = sys.argv[1], sys.argv[2], float(sys.argv[3])
top = int(sys.argv[4]) if len(sys.argv) > 4 else 12
(b0, t0), (b1, t1) = stages(lo), stages(hi)
print(f"| stage | instructions per sample |\n|---|---|")
for s in sorted(set(b0) | set(b1), key=lambda s: -(b1.get(s, 0) - b0.get(s, 0))):
    d = (b1.get(s, 0) - b0.get(s, 0)) / n
    if abs(d) >= 1.0:
        print(f"| {s} | {d:.0f} |")
print(f"| **total** | **{(t1 - t0) / n:.0f}** |")
r0, r1 = rows(lo), rows(hi)
psf = sum(r1[k] - r0.get(k, 0) for k in r1 if k[0].startswith("src/psf"))
print(f"\nof which code from src/psf.rs: {psf / n:.0f} per sample\n")
print("| file:function | per sample |\n|---|---|")
for k in sorted(r1, key=lambda k: -(r1[k] - r0.get(k, 0)))[:top]:
    print(f"| {k[0]}:{k[1]} | {(r1[k] - r0.get(k, 0)) / n:.1f} |")
