#!/bin/sh
# Cache pybullet_data's duck (duck.obj, duck.mtl, duckCM.png; 265 kB, not committed) under
# target/test-assets/ for the ignored test `pybullet_duck_obj` in tests/loaders.rs (run it with --ignored).
# Downloads the pybullet wheel (about 100 MB) with pip and unzips only those files; pybullet
# itself is not installed.
set -eu
root=$(cd "$(dirname "$0")/../.." && pwd)
tmp=$(mktemp -d)
python3 -m pip download --no-deps --only-binary=:all: -d "$tmp" pybullet==3.2.7
mkdir -p "$root/target/test-assets"
unzip -o -q "$tmp"/pybullet-*.whl 'pybullet_data/duck.obj' 'pybullet_data/duck.mtl' 'pybullet_data/duckCM.png' -d "$root/target/test-assets"
rm -rf "$tmp"
echo "cached in $root/target/test-assets/pybullet_data"
