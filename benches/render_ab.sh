#!/bin/bash
# Side-by-side wall clock of two tiltlens binaries on the per-sample path (issue 13), run
# interleaved (A B A B ...) so that machine load hits both alike; medians, with the load average
# printed beside every line. From a checkout root:
#   bash benches/render_ab.sh OLD_BIN NEW_BIN [ROUNDS] [what...]
# what (default: render sweep4):
#   render  `tiltlens render scenes/cards/cards.toml` (845 x 700, 64 spp, the scene's defaults):
#           the whole process, the render time from the sidecar's result.elapsed_s, and the CPU
#           time (user + sys, /usr/bin/time), the least load-sensitive of the three
#   render1 the same render with `--threads 1` (user + sys of one thread: the steadiest figure
#           on a loaded machine; README "The per-sample path, session 6")
#   sweep4  `tiltlens sweep scenes/cards/cards.toml --scale 4` (13 frames 845 x 700, 64 spp,
#           ground truth and pinhole reference), whole process, plus the per-frame render times
#           from the JSON report
#   full    the same sweep at --scale 1 (13 x 3380 x 2800: the full-resolution stack; about
#           17 min per binary on the idle 2-core machine, so ROUNDS=1; about 1.3 GB of images per
#           binary under AB_OUT (16x the 78 MB of --scale 4), removed before each run)
# SWEEP_ARGS adds options to both sweeps (e.g. SWEEP_ARGS="--spp 16" on a loaded machine).
# Writes under ${AB_OUT:-/tmp/render_ab}. Needs python3 (JSON fields).
set -euo pipefail
A=$1; B=$2; N=${3:-3}; shift 3 || shift $#
WHAT=("${@:-render sweep4}")
OUT=${AB_OUT:-/tmp/render_ab}
mkdir -p "$OUT"
med() { sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}'; }
load() { cut -d' ' -f1-3 /proc/loadavg; }
for what in ${WHAT[@]}; do
  : > "$OUT/$what.A"; : > "$OUT/$what.B"
  for i in $(seq "$N"); do
    for w in A B; do
      bin=$A; [ $w = B ] && bin=$B
      case $what in
        render|render1)
          threads=(); [ $what = render1 ] && threads=(--threads 1)
          t0=$(date +%s.%N)
          /usr/bin/time -f "%U %S" -o "$OUT/time_$w" "$bin" render scenes/cards/cards.toml "${threads[@]}" -o "$OUT/render_$w.exr" --quiet --force > /dev/null
          t1=$(date +%s.%N)
          r=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['result']['elapsed_s'])" "$OUT/render_$w.json")
          cpu=$(awk '{print $1 + $2}' "$OUT/time_$w")
          echo "$(echo "$t1 - $t0" | bc) $r $cpu" >> "$OUT/$what.$w" ;;
        sweep4|full)
          scale=4; [ $what = full ] && scale=1
          rm -rf "$OUT/sweep_$w"
          t0=$(date +%s.%N)
          "$bin" sweep scenes/cards/cards.toml --scale $scale ${SWEEP_ARGS:-} --out "$OUT/sweep_$w" --quiet --json > "$OUT/sweep_$w.json"
          t1=$(date +%s.%N)
          r=$(python3 -c "import json,sys; print(sum(json.load(open(sys.argv[1]))['sweep']['frame_render_s']))" "$OUT/sweep_$w.json")
          echo "$(echo "$t1 - $t0" | bc) $r" >> "$OUT/$what.$w" ;;
        *) echo "unknown: $what" >&2; exit 2 ;;
      esac
      echo "$what $w round $i: $(tail -n 1 "$OUT/$what.$w") (whole s, render s[, CPU s]; load $(load))"
    done
  done
  wa=$(cut -d' ' -f1 "$OUT/$what.A" | med); wb=$(cut -d' ' -f1 "$OUT/$what.B" | med)
  ra=$(cut -d' ' -f2 "$OUT/$what.A" | med); rb=$(cut -d' ' -f2 "$OUT/$what.B" | med)
  echo "$what: whole process A ${wa} s, B ${wb} s, B/A $(echo "scale=3; $wb / $wa" | bc); render A ${ra} s, B ${rb} s, B/A $(echo "scale=3; $rb / $ra" | bc)   (load $(load))"
  if [ "$what" = render ] || [ "$what" = render1 ]; then
    ca=$(cut -d' ' -f3 "$OUT/$what.A" | med); cb=$(cut -d' ' -f3 "$OUT/$what.B" | med)
    echo "$what: CPU (user + sys) A ${ca} s, B ${cb} s, B/A $(echo "scale=3; $cb / $ca" | bc)"
  fi
done
