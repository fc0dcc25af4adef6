#!/usr/bin/env bash
# Every test of tiltlens, on a fresh machine: the Rust suite, the README's examples, the Python
# package's tests, then the Mitsuba 3 cross-check
# (its Python venv is created and cached under target/ by reference/setup_venv.sh).
# This is the README's test command; .ci/run calls exactly this.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

mkdir -p target
# One profile for everything (Cargo.toml): the release build of the main job is reused here.
echo "== Rust tests (cargo test --release) =="
cargo build --release
echo "== clippy (every target, -D warnings) =="
bash .ci/clippy.sh
echo "== the SIMD hot loops call no intrinsic out of line (objdump) =="
bash .ci/hot_loop_calls.sh target/release/tiltlens
cargo test --release --no-fail-fast 2>&1 | tee target/rust-tests.log

echo "== Mitsuba 3 reference: environment =="
PY="$(bash reference/setup_venv.sh | tail -n 1)"
export TILTLENS_BIN="$PWD/target/release/tiltlens"

echo "== Python package (python/: maturin + PyO3, pytest) =="
bash python/run_tests.sh

echo "== README examples, run as written =="
python3 tests/readme_examples.py --python "$PY" --package-python "$PWD/target/python-venv/bin/python"

echo "== Mitsuba 3 cross-check =="
# Self-tests, then every line of reference/crosscheck_scenes.txt (a missing list fails); the
# figures of this run go to target/crosscheck-results.json.
bash reference/run_crosscheck.sh "$PY" "$PWD/target/crosscheck-results.json"

echo "== Mitsuba 3 environment-map cross-check (orientation, rotation; a wrong rotation must fail) =="
"$PY" reference/test_envmap_orientation.py
"$PY" reference/crosscheck_envmap.py
if "$PY" reference/crosscheck_envmap.py --wrong-rotation > target/envmap_wrong_rotation.log 2>&1; then
    echo "crosscheck_envmap.py did not detect a wrong map rotation"; exit 1
fi

echo "== the paper's Zemax stack: orientation (raw sensor images; Zemax frame k = paper tilt −α_k) =="
"$PY" reference/test_zemax_orientation.py

echo "== speed report: its arithmetic and checks on synthetic curves (the report itself: reference/run_speed_report.sh) =="
"$PY" reference/test_speed_vs_error.py
echo "== Zemax-grade speed against error, quick mode (runs, curves fall; the report itself: reference/zemax_speed_vs_error.sh) =="
"$PY" reference/zemax_speed_vs_error.py --quick --tiltlens "$TILTLENS_BIN" > target/zemax_speed_vs_error_quick.md
echo "== all tests passed =="
