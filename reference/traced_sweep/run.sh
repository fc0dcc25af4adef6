#!/bin/bash
# usage: reference/traced_sweep/run.sh [BIN] [SCALE]   (from a checkout root; BIN defaults to
# target/release/tiltlens, SCALE to 4 = 845 x 700 px)
#
# The cost and the homography fits of a traced sweep's ground truth (src/sweep/traced_truth.rs,
# README "Traced sweeps: ground truth and homographies"): the card scene of
# scenes/cards/cards_traced.toml through the paper's ideal-surface lens and through the double
# Gauss (scenes/lenses/dgauss_50mm.dat, same sensor and focus distance), frame 0 of the 13-frame
# ±8° lens-tilt sweep at the scene's default 64 spp. Prints, per lens: the frame's render time,
# the reference ground truth's time (the sweep's progress lines) and every frame's traced
# homography fit (RMS / max residual, difference from the pupil model's map, pixels).
set -eu
BIN=${1:-target/release/tiltlens}; SCALE=${2:-4}
R=$(pwd); T=$(mktemp -d)
for lens in paper_f24_mp1.toml dgauss_50mm.dat; do
  s="$T/${lens%%.*}.toml"
  sed -e "s#prescription = \"../lenses/paper_f24_mp1.toml\"#prescription = \"$R/scenes/lenses/$lens\"#" \
      -e "s#texture = \"\([a-z]*\).jpg\"#texture = \"$R/scenes/cards/\1.jpg\"#" \
      -e "s#^path = .*#path = \"$T/unused.exr\"#" scenes/cards/cards_traced.toml > "$s"
  echo "== $lens, --scale $SCALE; $(uptime)"
  "$BIN" sweep "$s" --out "$T/${lens%%.*}" --scale "$SCALE" --frames 0..1 2>&1 | grep -E "done in" || true
  python3 - "$T/${lens%%.*}/manifest.json" <<'PY'
import json, sys
m = json.load(open(sys.argv[1]))
for f in m["frames"]:
    t = f["homography"].get("traced_fit")
    if t:
        print("  %+6.2f deg: fit residual RMS %.4f px, max %.4f px; differs from the pupil model's map by <= %.4f px"
              % (f["value"], t["rms_residual_px"], t["max_residual_px"], t["max_difference_from_pupil_model_px"]))
PY
done
rm -rf "$T"
