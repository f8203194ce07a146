#!/usr/bin/env bash
# The random-volume soak of issue 11: build vdb_isofit_soak (tests/soak_main.cpp) and run seeds 1..COUNT
# (default 1000); prints each failed seed with its case and check, then the summary. Exit 1 on any failure.
#   bash scripts/soak.sh [COUNT] [FIRST]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD_DIR:-build}
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD" -j"$(nproc)" --target vdb_isofit_soak
"$BUILD/tests/vdb_isofit_soak" --count "${1:-1000}" --first "${2:-1}"
