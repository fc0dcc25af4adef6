#!/usr/bin/env bash
# The Mitsuba 3 cross-check of the test command (tests/run_all.sh calls this): the two self-tests,
# then every line of reference/crosscheck_scenes.txt, each as
#   reference/crosscheck.py SCENE --tiltlens $TILTLENS_BIN --results-json RESULTS [ARGS]
# A missing or empty list is an error. Exit status: the first failure's.
#   usage: reference/run_crosscheck.sh PYTHON [RESULTS_JSON]   (default target/crosscheck-results.json)
# The figures of the run go to RESULTS_JSON (a JSON array, one object per comparison, rewritten
# from scratch), with the wall time of the whole cross-check under "wall_s" in a last object;
# reference/make_results.py turns that file into the tables of RESULTS.md and README.md.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
PY="${1:?usage: reference/run_crosscheck.sh PYTHON [RESULTS_JSON]}"
results="${2:-$root/target/crosscheck-results.json}"
: "${TILTLENS_BIN:=$root/target/release/tiltlens}"
export TILTLENS_BIN
mkdir -p "$(dirname "$results")"
rm -f "$results"
SECONDS=0

echo "== Mitsuba 3 reference: pupil-sensor self-test =="
"$PY" reference/test_pupil_sensor.py
"$PY" reference/test_crosscheck.py

echo "== Mitsuba 3 cross-check scenes =="
list=reference/crosscheck_scenes.txt
[ -f "$list" ] || { echo "run_crosscheck: $list is missing" >&2; exit 1; }
lines=0
while read -r scene args; do
    case "$scene" in ""|\#*) continue;; esac
    # shellcheck disable=SC2086  # the line's options, word-split on purpose
    "$PY" reference/crosscheck.py "$scene" --tiltlens "$TILTLENS_BIN" --results-json "$results" $args < /dev/null
    lines=$((lines + 1))
done < "$list"
[ "$lines" -gt 0 ] || { echo "run_crosscheck: $list lists no scenes" >&2; exit 1; }
wall=$SECONDS
"$PY" - "$results" "$wall" "$lines" <<'PYEOF'
import json, os, sys
path, wall, lines = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
runs = json.load(open(path))
import subprocess
def git(*a):
    r = subprocess.run(["git", *a], capture_output=True, text=True)
    return r.stdout.strip() if r.returncode == 0 else None
runs.append({"run": "whole cross-check (self-tests + all lines)", "wall_s": wall, "lines": lines,
             "load_average": os.getloadavg(), "cpus": os.cpu_count(),
             "git_head": git("rev-parse", "HEAD"), "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no"))})
json.dump(runs, open(path + ".tmp", "w"), indent=1)
os.replace(path + ".tmp", path)
PYEOF
printf 'cross-check: %d lines of %s passed in %.0f s; figures in %s\n' "$lines" "$list" "$wall" "$results"
