#!/bin/sh
# box_meshopt.glb: box.glb re-encoded by glTF-Transform 4.5.1 with EXT_meshopt_compression (which
# also adds KHR_mesh_quantization); both are in extensionsRequired, which tiltlens must reject.
#   npm install @gltf-transform/cli   (in a scratch directory)
set -eu
cd "$(dirname "$0")"
npx gltf-transform meshopt box.glb box_meshopt.glb
