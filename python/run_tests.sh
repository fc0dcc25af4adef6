#!/usr/bin/env bash
# The Python package's tests: a fresh venv (target/python-venv), the package installed from the
# repository path with one `pip install`, then pytest. The tests compare against the Rust binary,
# so it is built first (the same release build the main test command makes).
#   bash python/run_tests.sh [pytest args]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

cargo build --release --bin tiltlens
export TILTLENS_BIN="$PWD/target/release/tiltlens"

VENV="${TILTLENS_PY_VENV:-$PWD/target/python-venv}"
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
fi
# The one install command (maturin builds the extension into the shared target/ with the
# workspace's release profile).
"$VENV/bin/python" -m pip install --quiet "./python[test]"
cd python/tests
"$VENV/bin/python" -m pytest -q "$@"
