#!/usr/bin/env bash
# The speed-vs-error report of reference/RESULTS.md, in one command:
#   bash reference/run_speed_report.sh
# (i) the default card scene scenes/cards/cards.toml (845 x 700, pupil camera in irradiance mode:
#     Mitsuba uses reference/pupil_sensor.py); (ii) the heavy scene: a 1.3 M-triangle displaced
#     torus in a closed diffuse box with an area light, path depth 4 (reference/make_heavy_mesh.py
#     writes the mesh into target/heavy/). Both renderers on 2 threads, same run, one common
#     reference per scene. Writes target/speed_vs_error/{cards,heavy}/ and copies the CSV, PNG and
#     JSON to reference/results/. About 15-20 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
cargo build --release --quiet
PY="$(bash reference/setup_venv.sh | tail -n 1)"
TL="$PWD/target/release/tiltlens"
THREADS="${THREADS:-2}"
mkdir -p reference/results

# Mitsuba's independent sampler needs several times tiltlens's spp for the same error (tiltlens
# uses scrambled Sobol), so the two spp lists differ: the curves must overlap in RMSE.
# scalar_rgb is left out of the card scene: it calls the Python pupil sensor per sample
# (~16 k samples/s, a 4-spp frame takes minutes).
"$PY" reference/speed_vs_error.py scenes/cards/cards.toml --tiltlens "$TL" --threads "$THREADS" \
    --spp 4,8,16,32,64 --mitsuba-spp 16,32,64,128,256,512 --ref-spp 256 --mitsuba-ref-spp 2048 \
    --variants llvm_ad_rgb --out target/speed_vs_error/cards | tee target/speed_vs_error_cards.txt

"$PY" reference/make_heavy_mesh.py >/dev/null
"$PY" reference/speed_vs_error.py reference/scenes/heavy_torus_box.toml --tiltlens "$TL" --threads "$THREADS" \
    --spp 4,8,16,32,64,128 --mitsuba-spp 4,8,16,32,64,128,256 --ref-spp 512 --mitsuba-ref-spp 512 \
    --variants llvm_ad_rgb,scalar_rgb --scalar-spp 4,16 --out target/speed_vs_error/heavy \
    | tee target/speed_vs_error_heavy.txt

for s in cards heavy; do
    for e in csv png json; do cp "target/speed_vs_error/$s/speed_vs_error.$e" "reference/results/${s}_speed_vs_error.$e"; done
    cp "target/speed_vs_error_$s.txt" "reference/results/${s}_speed_vs_error.txt"
done
echo "speed report: reference/results/"
