#!/usr/bin/env bash
# Data-cache misses per ray (callgrind's cache simulator) of tiltlens's traversals and of
# Embree's rtcIntersect1/rtcOccluded1 on LIMIT evenly strided rays (default 20000) of each ray
# set written by run_embree_bench.sh (run that first), one thread. perf's hardware counters are
# not available in this VM (`perf stat -e L1-dcache-load-misses` reports <not supported>), so
# the caches are simulated: D1 48 KiB 12-way and a last level of 2 MiB 16-way, 64-byte lines (this
# machine's per-core L1d and L2; its reported 480 MiB L3 is shared by the whole host and would
# hold the 100 MB scene, which no real cache near a core does).
#   bash reference/embree/count_cache_misses.sh   [LIMIT=20000] [ONLY=bvh8_avx2[,bvh8_scalar...]] [BENCH=traverse-bin]
# (BENCH: another build's bench binary, e.g. a copy of target/release/deps/traverse-HASH made
# before a change, for before/after figures on the same rays; ONLY is the bench's --only list)
# Prints, per ray set and traversal: instructions, D1 read misses and last-level read misses per
# ray, and for tiltlens's default traversal the share of the misses on node lines vs triangle
# lines (callgrind's per-source-line attribution of the inlined traversal).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
LIMIT="${LIMIT:-20000}"
OUT=target/embree
DATA="$OUT/data"
CACHE=(--cache-sim=yes --D1=49152,12,64 --LL=2097152,16,64 --I1=32768,8,64)
[ -f "$DATA/mesh.bin" ] || { echo "run reference/embree/run_embree_bench.sh first (writes $DATA)" >&2; exit 1; }
if [ -z "${BENCH:-}" ]; then
    cargo bench --bench traverse --no-run --quiet 2>/dev/null
    BENCH=$(ls -t target/release/deps/traverse-* | grep -v '\.d$' | head -n 1)
fi
valgrind --tool=callgrind "${CACHE[@]}" --callgrind-out-file="$OUT/ours.cache.callgrind" "$BENCH" --read "$DATA" --limit "$LIMIT" \
    --count --only "${ONLY:-bvh8_avx2}" --threads 1 > "$OUT/ours.cache.log" 2> "$OUT/ours.cache.valgrind.log"
cc -O2 -mavx2 -mfma -o "$OUT/embree_bench_avx2" reference/embree/embree_bench.c -lembree3 -lpthread -lm
EMBREE_CONFIG=isa=avx2 valgrind --tool=callgrind "${CACHE[@]}" --callgrind-out-file="$OUT/embree.cache.callgrind" --collect-atstart=no \
    --toggle-collect='worker_*' "$OUT/embree_bench_avx2" "$DATA" 1 1 "$LIMIT" > "$OUT/embree.cache.log" 2> "$OUT/embree.cache.valgrind.log"
python3 - "$OUT" "$LIMIT" <<'PY'
import re, subprocess, sys
out, limit = sys.argv[1], int(sys.argv[2])
EV = "Ir,D1mr,DLmr"
def annotate(path, *extra):
    return subprocess.run(["callgrind_annotate", f"--show={EV}", *extra, path], capture_output=True, text=True).stdout.splitlines()
def num(s):
    return int(s.replace(",", "")) if s not in (".", "") else 0
def inclusive(path, pat):
    res = {}
    for line in annotate(path, "--auto=no", "--inclusive=yes", "--threshold=100"):
        m = re.match(r"\s*([\d,]+)\s+(?:\([^)]*\)\s+)?([\d,.]+)\s+(?:\([^)]*\)\s+)?([\d,.]+)\s+(?:\([^)]*\)\s+)?(.*)", line)
        if not m:
            continue
        k = re.search(pat, m.group(4))
        if k:
            key = k.group(1)
            vals = tuple(num(m.group(i)) for i in (1, 2, 3))
            if key not in res or vals[0] > res[key][0]:
                res[key] = vals
    return res
label = {}
for line in open(f"{out}/ours.cache.log"):
    w = line.split()
    if w and w[0] == "COUNT":
        label[w[3]] = (w[1], w[2], int(w[4]))
ours = inclusive(f"{out}/ours.cache.callgrind", r"traverse::(trace_(?:set|packets)_\d+)\b")
emb = inclusive(f"{out}/embree.cache.callgrind", r"worker_(coherent|incoherent|shadow)\b")
print(f"| ray set | traversal | instructions / ray | D1 read misses / ray | LL (2 MiB) read misses / ray |")
print("|---|---|---|---|---|")
for k in sorted(label, key=lambda k: (label[k][1], label[k][0])):
    t, s, n = label[k]
    ir, d1, ll = ours.get(k, (0, 0, 0))
    print(f"| {s} | tiltlens {t} | {ir / n:.0f} | {d1 / n:.1f} | {ll / n:.1f} |")
for s, (ir, d1, ll) in emb.items():
    n = 2 * limit  # warm-up pass + one timed pass
    print(f"| {s} | Embree {'rtcOccluded1' if s == 'shadow' else 'rtcIntersect1'} | {ir / n:.0f} | {d1 / n:.1f} | {ll / n:.1f} |")
PY
# Per-source-line misses of the traversal code (all three ray sets together, ONLY traversal):
# which loads miss, node planes/child words or triangle data.
callgrind_annotate --show=DLmr,D1mr --auto=yes --context=0 "$OUT/ours.cache.callgrind" > "$OUT/ours.cache.lines.txt" 2>/dev/null || true
echo "per-line misses: $OUT/ours.cache.lines.txt"
