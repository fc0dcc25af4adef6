#!/bin/bash
# The full-resolution default stack (issue 13, goal ≤ 10 min): `tiltlens sweep
# scenes/cards/cards.toml --scale 1` = 13 frames 3380 x 2800 at 64 spp, 14 ground truths, the
# pinhole reference, manifest and contact sheet. Meant for the idle machine. From a checkout root:
#   bash benches/stack_time.sh OLD_BIN NEW_BIN [--old-full]
# 1. frame 0 alone (`--frames 0..1`: frame 0, its ground truth, the pinhole reference and the
#    reference ground truth), OLD then NEW then OLD then NEW (interleaved, so load hits both);
# 2. the whole stack with NEW (about 13 min on the idle 2-core machine), and with OLD as well
#    when --old-full is given (about as long again).
# Every line: wall and CPU (user + sys, /usr/bin/time) seconds, with the load average beside it;
# NEW's lines add its per-phase times (SweepReport.phases, `--json`). Images go under
# ${STACK_OUT:-/tmp/stack_time} (about 1.3 GB per full stack; each run's folder is removed first).
# STACK_SCALE=16 runs the same at 211 x 175 (a check that the script works, seconds).
set -euo pipefail
A=$1; B=$2; FULL_A=${3:-}
OUT=${STACK_OUT:-/tmp/stack_time}
mkdir -p "$OUT"
load() { cut -d' ' -f1-3 /proc/loadavg; }
phases() { # the JSON report's phases, one line (a binary without them prints nothing)
  python3 - "$1" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))["sweep"]
p = s.get("phases")
if p:
    parts = [f"{k} {v['wall_s']:.1f}/{(v['cpu_s'] or 0):.1f}" for k, v in p.items() if v["count"]]
    print("    phases wall/CPU s: " + ", ".join(parts))
print(f"    frame renders (sum of frame_render_s): {sum(s['frame_render_s']):.1f} s")
EOF
}
run() { # tag bin args...
  local tag=$1 bin=$2; shift 2
  rm -rf "$OUT/$tag"
  local l0; l0=$(load)
  /usr/bin/time -f "%e %U %S" -o "$OUT/$tag.time" "$bin" sweep scenes/cards/cards.toml --scale "${STACK_SCALE:-1}" "$@" \
    --out "$OUT/$tag" --quiet --json > "$OUT/$tag.json"
  read -r wall u s < "$OUT/$tag.time"
  echo "$tag: wall $wall s, CPU $(echo "$u + $s" | bc) s   (load before $l0, after $(load))"
  phases "$OUT/$tag.json"
  rm -rf "$OUT/$tag"
}
for i in 1 2; do
  run "frame0_old_$i" "$A" --frames 0..1
  run "frame0_new_$i" "$B" --frames 0..1
done
run full_new "$B"
if [ "$FULL_A" = --old-full ]; then
  run full_old "$A"
fi
