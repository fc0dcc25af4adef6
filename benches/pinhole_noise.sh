#!/bin/bash
# How noisy is the pinhole reference at fewer samples than the frames (sweep.pinhole_spp)?
# Renders frame 0 and the pinhole reference of scenes/cards/cards.toml at --scale 8 (423 x 350)
# with pinhole_spp = 8, 16, 32, 64 and 1024, and frame 0 at 64 and 1024 spp, then prints each
# image's RMSE (linear RGB) and PSNR (sRGB, peak 1) against its 1024-spp version. Several
# minutes on 2 cores. From a checkout root:
#   bash benches/pinhole_noise.sh [BIN]      (python: $TILTLENS_MITSUBA_VENV/bin/python, for EXR reading)
set -euo pipefail
BIN=${1:-target/release/tiltlens}
PY=${TILTLENS_MITSUBA_VENV:-/work/venvs/mitsuba}/bin/python
OUT=${PINHOLE_OUT:-/tmp/pinhole_noise}
rm -rf "$OUT"; mkdir -p "$OUT"
C=$PWD/scenes/cards
for n in 8 16 32 64 1024; do
  sed -e "s|texture = \"|texture = \"$C/|" -e "s|prescription = \"../|prescription = \"$PWD/scenes/|" \
      -e "s|^ground_truth = true|ground_truth = false\npinhole_spp = $n|" scenes/cards/cards.toml > "$OUT/p$n.toml"
  "$BIN" sweep "$OUT/p$n.toml" --scale 8 --frames 0..1 --out "$OUT/o$n" --quiet > /dev/null
done
"$BIN" sweep "$OUT/p64.toml" --scale 8 --frames 0..1 --spp 1024 --out "$OUT/f1024" --quiet > /dev/null
"$PY" - "$OUT" <<'PYEOF'
import sys, numpy as np, mitsuba as mi
mi.set_variant("scalar_rgb")
D = sys.argv[1]
def load(p):
    b = mi.Bitmap(p); names = [b.struct_()[i].name for i in range(b.channel_count())]
    a = np.array(b, copy=False)
    return np.stack([a[..., names.index(c)] for c in "RGB"], -1).astype(np.float64)
def srgb(x):
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.maximum(x, 0.0031308) ** (1 / 2.4) - 0.055)
def stats(a, ref):
    return np.sqrt(np.mean((a - ref) ** 2)), 10 * np.log10(1 / np.mean((srgb(a) - srgb(ref)) ** 2))
ref = load(f"{D}/o1024/reference_pinhole.exr")
for n in (8, 16, 32, 64):
    r, p = stats(load(f"{D}/o{n}/reference_pinhole.exr"), ref)
    print(f"pinhole reference, {n:3d} spp: RMSE {r:.5f}, PSNR {p:.2f} dB (against 1024 spp)")
r, p = stats(load(f"{D}/o64/frames/frame_000.exr"), load(f"{D}/f1024/frames/frame_000.exr"))
print(f"frame 0,            64 spp: RMSE {r:.5f}, PSNR {p:.2f} dB (against 1024 spp)")
PYEOF
