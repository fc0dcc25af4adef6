#!/usr/bin/env bash
# Regenerate the cross-check tables of reference/RESULTS.md and README.md from the current binary:
# 1. reference/run_crosscheck.sh (exactly the test command's cross-check) -> target/crosscheck-results.json;
# 2. with --thresholds: reference/detect_threshold.py on every correct-camera line's output
#    -> target/crosscheck-thresholds.json (bisects the smallest detectable error; ~1-2 min a scene);
# 3. reference/make_results.py rewrites the tables between their markers.
#   usage: bash reference/make_results.sh [--thresholds] [--no-run]   (--no-run: reuse step 1's file)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
thresholds=0 run=1
for a in "$@"; do
    case "$a" in
        --thresholds) thresholds=1;;
        --no-run) run=0;;
        *) echo "make_results: unknown option $a" >&2; exit 2;;
    esac
done
PY="$(bash reference/setup_venv.sh | tail -n 1)"
export TILTLENS_BIN="${TILTLENS_BIN:-$root/target/release/tiltlens}"
results="$root/target/crosscheck-results.json"
if [ "$run" = 1 ]; then
    cargo build --release --quiet
    bash reference/run_crosscheck.sh "$PY" "$results"
fi
if [ "$thresholds" = 1 ]; then
    thr="$root/target/crosscheck-thresholds.json"
    rm -f "$thr"
    while read -r scene args; do
        case "$scene" in ""|\#*) continue;; esac
        case " $args " in *" --wrong-camera "*) continue;; esac
        out="target/crosscheck/$(basename "$scene" .toml)"
        case " $args " in *" --out "*) out="$(echo " $args " | sed -e 's/.* --out \([^ ]*\) .*/\1/')";; esac
        "$PY" reference/detect_threshold.py "$out" --json "$thr" < /dev/null
    done < reference/crosscheck_scenes.txt
fi
"$PY" reference/make_results.py --results "$results"
