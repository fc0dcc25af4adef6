#!/usr/bin/env bash
# Instructions per ray (callgrind; repeatable on a loaded machine, unlike wall-clock timings) of
# every tiltlens traversal and of Embree's rtcIntersect1/rtcOccluded1, on LIMIT evenly strided
# rays (default 100000) of each ray set written by run_embree_bench.sh (run that first), one thread
# (packet64 and bvh8_avx2_tiled: LIMIT rays as evenly strided whole 8 x 8 tiles).
#   bash reference/embree/count_instructions.sh
# Instruction counts are not times (Embree's kernels use wider SIMD per instruction), but they
# compare two versions of our own traversal exactly. Embree runs with isa=avx2 here: valgrind
# cannot execute its AVX-512 kernels (the timed bench lets Embree pick its best ISA).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
LIMIT="${LIMIT:-100000}"
OUT=target/embree
DATA="$OUT/data"
[ -f "$DATA/mesh.bin" ] || { echo "run reference/embree/run_embree_bench.sh first (writes $DATA)" >&2; exit 1; }
cargo bench --bench traverse --no-run --quiet 2>/dev/null
BENCH=$(ls -t target/release/deps/traverse-* | grep -v '\.d$' | head -n 1)
valgrind --tool=callgrind --callgrind-out-file="$OUT/ours.callgrind" "$BENCH" --read "$DATA" --limit "$LIMIT" \
    --count --threads 1 > "$OUT/ours.count.log" 2> "$OUT/ours.valgrind.log"
callgrind_annotate --auto=no --inclusive=yes --threshold=100 "$OUT/ours.callgrind" 2>/dev/null | grep -E "trace_(set|packets|tiled)_" > "$OUT/ours.trace_set.txt" || true
# Embree: count only inside the worker threads (the warm-up pass and one timed pass: 2 passes).
# The harness itself is compiled without -march=native (valgrind cannot decode AVX-512 either).
cc -O2 -mavx2 -mfma -o "$OUT/embree_bench_avx2" reference/embree/embree_bench.c -lembree3 -lpthread -lm
EMBREE_CONFIG=isa=avx2 valgrind --tool=callgrind --callgrind-out-file="$OUT/embree.callgrind" --collect-atstart=no --toggle-collect='worker_*' \
    "$OUT/embree_bench_avx2" "$DATA" 1 1 "$LIMIT" > "$OUT/embree.count.log" 2> "$OUT/embree.valgrind.log"
python3 - "$OUT" "$LIMIT" <<'PY'
import re, subprocess, sys
out, limit = sys.argv[1], int(sys.argv[2])
def inclusive(path):
    txt = subprocess.run(["callgrind_annotate", "--auto=no", "--inclusive=yes", "--threshold=100", path],
                         capture_output=True, text=True).stdout
    return txt.splitlines()
label = {}
for line in open(f"{out}/ours.count.log"):
    w = line.split()
    if w and w[0] == "COUNT":
        # Keyed by the counting function: trace_set_K (single rays), trace_packets_K (packets) or
        # trace_tiled_K (single rays in the packets' tile order).
        label[w[3]] = (w[1], w[2], int(w[4]))
cost = {}
for line in inclusive(f"{out}/ours.callgrind"):
    m = re.match(r"\s*([\d,]+)\s.*traverse::(trace_(?:set|packets|tiled)_\d+)\b", line)
    if m:
        k = m.group(2)
        cost[k] = max(cost.get(k, 0), int(m.group(1).replace(",", "")))
emb = {}
for line in inclusive(f"{out}/embree.callgrind"):
    m = re.match(r"\s*([\d,]+)\s.*worker_(coherent|incoherent|shadow)\b", line)
    if m:
        emb[m.group(2)] = max(emb.get(m.group(2), 0), int(m.group(1).replace(",", "")))
print(f"| ray set | traversal | instructions per ray ({limit} strided rays, 1 thread) |")
print("|---|---|---|")
for k in sorted(label, key=lambda k: (label[k][1], k)):
    t, s, n = label[k]
    print(f"| {s} | tiltlens {t} | {cost.get(k, 0) / n:.0f} |")
for s, c in emb.items():
    # Warm-up pass + one timed pass.
    print(f"| {s} | Embree {'rtcOccluded1' if s == 'shadow' else 'rtcIntersect1'} | {c / (2 * limit):.0f} |")
PY
