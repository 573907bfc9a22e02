#!/usr/bin/env bash
# KHR_mesh_quantization test files, made by the real tool: meshoptimizer's gltfpack (from the npm
# registry) with its default quantization (positions in 14-bit unsigned shorts, moved into place
# by a dequantising node scale and translation; normals in normalised bytes; texture coordinates
# in 12 bits) and without meshopt compression (no -c):
#   single_quantized.glb      from single.gltf (one bumpy mesh, positions and normals)
#   hierarchy_quantized.glb   from hierarchy.glb (two meshes under animated nodes, a camera)
# Run from anywhere: npm install --prefix target/npm gltfpack (once), then this script.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
gltfpack="$here/../../target/npm/node_modules/.bin/gltfpack"
[ -x "$gltfpack" ] || npm install --prefix "$here/../../target/npm" gltfpack >/dev/null
for name in single hierarchy; do
  input="$here/$name.gltf"
  [ -f "$input" ] || input="$here/$name.glb"
  "$gltfpack" -i "$input" -o "$here/${name}_quantized.glb"
done
