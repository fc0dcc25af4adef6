#!/usr/bin/env bash
# Speed against error of the Zemax-grade stack (cards_zemax.toml: diffraction + Z11 through
# focus) beside its geometric counterpart (cards_zemax_z11_ray.toml), untilted frame at scale 8
# (422 x 350), 4/16/64/256 spp against a 1024-spp reference each, interleaved; prints the
# README's table (reference/zemax_speed_vs_error.py has the method). About 1 min idle on 2 cores.
#   bash reference/zemax_speed_vs_error.sh [--quick] [BIN]     (--quick: tiny, checks it runs)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
args=()
if [ "${1:-}" = "--quick" ]; then args+=(--quick); shift; fi
BIN="${1:-target/release/tiltlens}"
PY="$(bash reference/setup_venv.sh | tail -n 1)"
exec "$PY" reference/zemax_speed_vs_error.py "${args[@]}" --tiltlens "$BIN"
