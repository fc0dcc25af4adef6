#!/usr/bin/env bash
# Interleaved A/B of two tiltlens binaries on one scene (A B A B ...): whole-process user CPU,
# wall clock and peak RSS (/usr/bin/time), `--spp 1` so that the load and the BVH build dominate.
# Prints one line per run and the medians. Peak RSS does not depend on the machine's load; user
# CPU and wall do (the load average is printed at the end).
#   bash reference/scaling/build_ab.sh OLD_BIN NEW_BIN SCENE.toml [ROUNDS=3]
set -euo pipefail
OLD=$1; NEW=$2; SCENE=$3; ROUNDS=${4:-3}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
for r in $(seq "$ROUNDS"); do
    for tag in old new; do
        bin=$OLD; [ "$tag" = new ] && bin=$NEW
        /usr/bin/time -f "%U %e %M" -o "$OUT/t" "$bin" render "$SCENE" --spp 1 --quiet --force -o "$OUT/$tag.exr" >/dev/null 2>&1
        read -r user wall rss < "$OUT/t"
        echo "$tag round $r: user ${user} s, wall ${wall} s, peak RSS ${rss} kB"
        echo "$tag $user $wall $rss" >> "$OUT/all"
    done
done
med() { sort -g | awk '{ v[NR] = $1 } END { print v[int((NR + 1) / 2)] }'; }
for tag in old new; do
    u=$(awk -v t="$tag" '$1 == t { print $2 }' "$OUT/all" | med)
    w=$(awk -v t="$tag" '$1 == t { print $3 }' "$OUT/all" | med)
    m=$(awk -v t="$tag" '$1 == t { print $4 }' "$OUT/all" | med)
    echo "$tag median: user $u s, wall $w s, peak RSS $m kB"
done
uptime
