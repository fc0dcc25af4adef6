#!/usr/bin/env bash
# usage: bash .ci/hot_loop_calls.sh [BIN]   (default target/release/tiltlens)
# The SIMD copies of the hot loops (`*_avx2`, `*_avx512` functions of tiltlens: the render row,
# the ground-truth row, the traversals) must not call an intrinsic or a `core::array` helper out
# of line. A lane closure passed to `array::map`/`from_fn`, or a closure body LLVM declines to
# inline, is compiled without the caller's target features: every intrinsic in it becomes a
# call with its vectors passed through memory. That cost the card frame 1.33x after a merge that
# changed nothing in the render (session 8; README "Speed"), with every test still passing.
# Prints the offending calls and exits 1; skips (exit 0) where objdump is missing.
set -euo pipefail
BIN=${1:-target/release/tiltlens}
if ! command -v objdump >/dev/null; then echo "hot_loop_calls: objdump missing, skipped"; exit 0; fi
bad=$(objdump -d --no-show-raw-insn -C "$BIN" | awk '
  /^[0-9a-f]+ <.*>:$/ { fn = $0; hot = (fn ~ /<tiltlens::/ && fn ~ /_avx(2|512)/) ; next }
  hot && /call/ && /<core::(core_arch|array)::|try_map|try_from_fn|fast_ray::\{\{closure\}\}/ { sub(/.*call +[0-9a-f]+ /, ""); print fn " calls " $0 }' | sort | uniq -c)
if [ -n "$bad" ]; then
  echo "hot_loop_calls: out-of-line calls in the SIMD hot loops of $BIN:"; echo "$bad"; exit 1
fi
echo "hot_loop_calls: no out-of-line intrinsic or array-helper call in the SIMD hot loops"
