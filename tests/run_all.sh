#!/usr/bin/env bash
# Every test of tiltlens, on a fresh machine: the Rust suite, then the Mitsuba 3 cross-check
# (its Python venv is created and cached under target/ by reference/setup_venv.sh).
# This is the README's test command; .ci/run calls exactly this.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

mkdir -p target
# One profile for everything (Cargo.toml): the release build of the main job is reused here.
echo "== Rust tests (cargo test --release) =="
cargo build --release
cargo test --release --no-fail-fast 2>&1 | tee target/rust-tests.log

echo "== Mitsuba 3 reference: environment =="
PY="$(bash reference/setup_venv.sh | tail -n 1)"
export TILTLENS_BIN="$PWD/target/release/tiltlens"

echo "== README examples, run as written =="
python3 tests/readme_examples.py --python "$PY"

echo "== Mitsuba 3 reference: pupil-sensor self-test =="
"$PY" reference/test_pupil_sensor.py
"$PY" reference/test_crosscheck.py
"$PY" reference/test_envmap_orientation.py
"$PY" reference/crosscheck_envmap.py
if "$PY" reference/crosscheck_envmap.py --wrong-rotation > target/envmap_wrong_rotation.log 2>&1; then
    echo "crosscheck_envmap.py did not detect a wrong map rotation"; exit 1
fi

echo "== Mitsuba 3 cross-check scenes =="
# (the cross-check scenes are listed in reference/crosscheck_scenes.txt)
if [ -f reference/crosscheck_scenes.txt ]; then
    while read -r scene args; do
        case "$scene" in ""|\#*) continue;; esac
        "$PY" reference/crosscheck.py "$scene" --tiltlens "$TILTLENS_BIN" $args
    done < reference/crosscheck_scenes.txt
fi
echo "== all tests passed =="
