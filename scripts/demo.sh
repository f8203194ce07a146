#!/usr/bin/env bash
# The README's first command (after install_deps.sh): build, make a CT-like sample volume (an open
# thin-walled vessel, generated here by vdb_isofit_synth: no download), run vdb_isofit on it, and print
# what it did. Outputs go to demo_out/.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD_DIR:-build}
OUT=${DEMO_OUT:-demo_out}
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD" -j"$(nproc)" --target vdb_isofit_cli vdb_isofit_launcher vdb_isofit_synth
mkdir -p "$OUT"
echo "== sample volume: CT-like open vessel, 256^3 dense fog grid (material 1000, air 0, blur, 2% noise)"
"$BUILD/tools/vdb_isofit_synth" vessel "$OUT/vessel.vdb"
echo "== vdb_isofit (stage lines as each stage ends; also kept in $OUT/vdb_isofit.log)"
# The CLI's progress goes to stderr unbuffered; tee shows it live and keeps a copy (pipefail, set above,
# makes a failing run fail the script).
"$BUILD/tools/vdb_isofit" "$OUT/vessel.vdb" --iso 500 -o "$OUT/vessel.ply" --base-mesh "$OUT/vessel_base.ply" \
  --write-pyramid "$OUT/vessel_pyramid.vdb" --stats "$OUT/vessel_stats.json" 2>&1 | tee "$OUT/vdb_isofit.log"
echo "== outputs"
ls -l "$OUT"
