#!/bin/bash
# Peak RSS and wall time of `tiltlens render` on the inputs of make_inputs.py, for each binary
# given (e.g. the commit before issue 9 and this one). Never run the sweep/huge-sensor inputs on
# an old binary without `ulimit -v`: they abort after trying to allocate (or fill) the memory.
run() { bin=$1; s=$2; shift 2
  rm -rf out_$s; mkdir -p out_$s
  /usr/bin/time -v "$bin" render $s.toml -o out_$s/r.exr --quiet --threads 2 "$@" > /dev/null 2> time_$s.txt
  rc=$?
  echo "$(basename "$bin") $s $* rc=$rc maxrss_kB=$(grep 'Maximum resident' time_$s.txt | awk '{print $6}') wall=$(grep 'Elapsed (wall' time_$s.txt | awk '{print $8}') $(grep -m1 'error' time_$s.txt | cut -c1-200)"
}
for bin in "$@"; do
  for s in grid100k grid1m px500 px2000 coinc hugetex; do run "$bin" $s; done
done
last="${@: -1}"
run "$last" hugetex --memory-limit-gb 2
run "$last" huge_sensor
"$last" sweep sweep.toml --out ds --quiet; echo "sweep rc=$?"
