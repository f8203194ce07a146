#!/usr/bin/env bash
# The one sanitizer build tree (default build-asan/) that serves both scripts/sanitize.sh and
# scripts/fuzz.sh, so CI compiles the project once more, not twice: clang, -O1 -g, AddressSanitizer +
# UndefinedBehaviorSanitizer (LeakSanitizer included) on everything, -fno-sanitize-recover=all (any report
# fails), and with VDB_ISOFIT_FUZZ=ON the library also gets libFuzzer's coverage hooks
# (-fsanitize=fuzzer-no-link) and fuzz/ its targets (-fsanitize=fuzzer): the fuzzers then run under
# ASan/UBSan too, and the test suite links the same instrumented library (the hooks are inert without
# libFuzzer). Without clang++ (scripts/install_deps.sh --fuzz installs it) the tree is built with g++ and
# has no fuzz targets.
#   scripts/build_asan.sh [CMAKE_TARGET...]     (default: everything)
# BUILD_DIR (default build-asan) and JOBS (default nproc) can be set.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD_DIR:-build-asan}
JOBS=${JOBS:-$(nproc)}
# alignment stays recoverable only so that scripts/sanitize.supp can name the one third-party report (TBB);
# UBSAN_OPTIONS=halt_on_error=1 still stops at any other alignment report.
FLAGS="-O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all -fsanitize-recover=alignment"
if command -v clang++ >/dev/null; then
  COMPILER=(-DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ -DVDB_ISOFIT_FUZZ=ON)
else
  echo "build_asan.sh: clang++ is missing (scripts/install_deps.sh --fuzz): g++ build, no fuzz targets" >&2
  COMPILER=(-DVDB_ISOFIT_FUZZ=OFF)
fi
LAUNCHER=()
command -v ccache >/dev/null && LAUNCHER=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo "${COMPILER[@]}" "${LAUNCHER[@]}" \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="$FLAGS" -DCMAKE_C_FLAGS_RELWITHDEBINFO="$FLAGS" \
  -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined" \
  -DCMAKE_SHARED_LINKER_FLAGS="-fsanitize=address,undefined" >/dev/null
TARGETS=()
for t in "$@"; do TARGETS+=(--target "$t"); done
cmake --build "$BUILD" -j"$JOBS" "${TARGETS[@]}"
