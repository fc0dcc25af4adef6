#!/usr/bin/env bash
# Instructions per camera sample of the Zemax-grade camera against the geometric one (issue 11's
# ≤ 1.3x aim), load-independent: callgrind of `tiltlens render` at 1/16 of the card scenes'
# full size (211 x 175), one thread, at 4 and 12 spp; the difference of the two runs, per
# stage (reference/profile/per_sample.py), divided by 8 x 211 x 175 samples, cancels the scene
# load, the PSF / through-focus tables, the per-pixel probe and the output. Scenes: cards
# (the README's geometric reference), cards_zemax (diffraction + Z11 through focus) and
# cards_zemax_geometric (the same cards without [camera.optics]). About 4 minutes.
#   [OUT=target/profile/diffraction] bash reference/profile/diffraction_cost.sh [BIN]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
BIN="${1:-target/release/tiltlens}"
OUT="${OUT:-target/profile/diffraction}"
mkdir -p "$OUT"
C="$PWD/scenes/cards"
N=$((8 * 211 * 175))
for s in cards cards_zemax cards_zemax_geometric; do
    sed -e "s|^scale = 4.0|scale = 16.0|" -e "s|texture = \"|texture = \"$C/|" \
        -e "s|prescription = \"../|prescription = \"$PWD/scenes/|" "scenes/cards/$s.toml" > "$OUT/${s}_small.toml"
    for spp in 4 12; do
        valgrind --tool=callgrind --callgrind-out-file="$OUT/$s.$spp.callgrind" "$BIN" render "$OUT/${s}_small.toml" \
            --spp "$spp" --threads 1 --quiet --force -o "$OUT/$s.$spp.exr" 2> "$OUT/$s.$spp.valgrind.log"
        callgrind_annotate --auto=no --inclusive=no --threshold=100 "$OUT/$s.$spp.callgrind" > "$OUT/$s.$spp.self.txt"
    done
    echo "== $s: instructions per camera sample"
    python3 reference/profile/per_sample.py "$OUT/$s.4.self.txt" "$OUT/$s.12.self.txt" "$N" 12
done
