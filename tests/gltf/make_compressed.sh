#!/usr/bin/env bash
# Makes the compressed test files of tests/gltf_compressed.rs from the Blender-made ones beside
# this script, with the real tools: gltfpack (EXT_meshopt_compression) and gltf-pipeline
# (KHR_draco_mesh_compression). The outputs are committed, so the tests do not need the tools.
#
#   bash tests/gltf/make_compressed.sh   # installs both under target/npm first if missing
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
npm_dir="$here/../../target/npm"
bin="$npm_dir/node_modules/.bin"
[ -x "$bin/gltfpack" ] || npm install --prefix "$npm_dir" gltfpack@1.3.0
[ -x "$bin/gltf-pipeline" ] || npm install --prefix "$npm_dir" gltf-pipeline@4.3.1
cd "$here"
# meshopt. -noq: no quantization, no filters, so the geometry must decode exactly; -c: gltfpack's
# defaults (14-bit positions, 8-bit octahedral normals, 12-bit texture coordinates: KHR_mesh_quantization);
# -cc: more compression (index sequences, exponential/octahedral filters).
for input in single.gltf hierarchy.glb; do
  stem="${input%.*}"
  "$bin/gltfpack" -i "$input" -o "${stem}_meshopt_noq.glb" -c -noq
  "$bin/gltfpack" -i "$input" -o "${stem}_meshopt.glb" -c
  "$bin/gltfpack" -i "$input" -o "${stem}_meshopt_cc.glb" -cc
done
# Draco: gltf-pipeline's default quantization (positions 11 bits, normals 8, texture coordinates
# 10) and compression level (7: EdgeBreaker), 16-bit positions, and level 0 (speed 10: sequential
# connectivity).
for input in single.gltf hierarchy.glb; do
  stem="${input%.*}"
  "$bin/gltf-pipeline" -i "$input" -o "${stem}_draco.glb" -d
  "$bin/gltf-pipeline" -i "$input" -o "${stem}_draco_p16.glb" -d --draco.quantizePositionBits 16
  "$bin/gltf-pipeline" -i "$input" -o "${stem}_draco_sequential.glb" -d --draco.compressionLevel 0
done
# The same as .gltf + .bin, whose streams are read from the buffer file.
"$bin/gltfpack" -i single.gltf -o single_meshopt_noq_separate.gltf -c -noq
"$bin/gltf-pipeline" -i single.gltf -o single_draco_separate.gltf -d -s
