#!/usr/bin/env bash
# CTest `blender-import`: vdb_isofit's outputs as a Blender user opens them, in Debian's headless Blender.
#   run.sh TOOLS_DIR WORK_DIR
# Makes a CT-like thin spherical shell (vdb_isofit_synth: mid radius 40, wall 3, centre (64,64,64), no
# noise, so the outer surface is the sphere of radius 41.5 and its box [22.5, 105.5]^3), runs vdb_isofit on
# it (mesh PLY, base mesh OBJ, pyramid .vdb, stats), then check_outputs.py inside Blender.
# Exit 77 (CTest SKIP_RETURN_CODE: reported as skipped, not passed) when Blender is not installed
# (scripts/install_deps.sh --with-blender installs it).
set -euo pipefail
TOOLS=$1
WORK=$2
HERE=$(cd "$(dirname "$0")" && pwd)
BLENDER=${BLENDER:-blender}
if ! command -v "$BLENDER" >/dev/null 2>&1; then
  echo "blender-import: SKIPPED: '$BLENDER' is not installed (scripts/install_deps.sh --with-blender)"
  exit 77
fi
rm -rf "$WORK"
mkdir -p "$WORK"
# 96^3: voxel 4/3, the 3-unit wall 2.25 voxels thick; iso 500 from the grid's iso_value metadata.
"$TOOLS/vdb_isofit_synth" shell "$WORK/shell.vdb" --size 96 --noise 0 --quiet
"$TOOLS/vdb_isofit" "$WORK/shell.vdb" -o "$WORK/mesh.ply" --base-mesh "$WORK/base.obj" \
  --write-pyramid "$WORK/pyramid.vdb" --stats "$WORK/stats.json" --quiet
# --python-exit-code: a Python exception fails the test instead of Blender exiting 0.
# Tolerance of the mesh box: one voxel (4/3), the base mesh's distance to S^0 is within that.
exec "$BLENDER" -b --factory-startup -noaudio --python-exit-code 1 --python "$HERE/check_outputs.py" -- \
  "$WORK" 22.5 105.5 1.34 1.3333333
