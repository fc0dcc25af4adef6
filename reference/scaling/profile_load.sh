#!/usr/bin/env bash
# Instructions (callgrind, one thread; load-independent) of the heavy scene's fixed costs: OBJ
# load (`load_obj_bytes` before the streaming load, `obj::load` since; in it tobj's
# `load_obj_buf` or our `fast::parse` / `fast::Parser::feed`) and BVH build
# (`Accel::build_inner`), for one or more binaries. The scene is reference/scenes/heavy_torus_box.toml
# at 32 x 32 pixels and --spp 1, so the path tracing is small. About 3-5 minutes per binary.
#   bash reference/scaling/profile_load.sh [BIN ...]      (default: target/release/tiltlens)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
OUT=target/scaling/profile
mkdir -p "$OUT"
if [ ! -f target/heavy/torus_1m.obj ]; then
    "$(bash reference/setup_venv.sh | tail -n 1)" reference/make_heavy_mesh.py >/dev/null
fi
sed -e "s|file = \"../../target/|file = \"$PWD/target/|" -e "s|^width_px = 320|width_px = 32|;s|^height_px = 320|height_px = 32|" \
    reference/scenes/heavy_torus_box.toml > "$OUT/heavy32.toml"
[ $# -eq 0 ] && set -- target/release/tiltlens
for BIN in "$@"; do
    n=$(basename "$BIN")
    valgrind --tool=callgrind --callgrind-out-file="$OUT/$n.callgrind" "$BIN" render "$OUT/heavy32.toml" --spp 1 \
        --threads 1 --quiet --force -o "$OUT/$n.exr" 2> "$OUT/$n.valgrind.log"
    callgrind_annotate --auto=no --inclusive=yes --threshold=99.9 "$OUT/$n.callgrind" > "$OUT/$n.inclusive.txt"
    echo "== $BIN"
    grep -m1 "PROGRAM TOTALS" "$OUT/$n.inclusive.txt"
    grep -E "obj::load_obj_bytes |obj::load |obj::load_obj |tobj::load_obj_buf |fast::parse |fast::Parser::feed|lines::for_each_line|Accel::build_inner |set.rs:tiltlens::accel" "$OUT/$n.inclusive.txt" | head -10
done
