#!/usr/bin/env bash
# Build vdb_isofit, its tools and tests with AddressSanitizer + UndefinedBehaviorSanitizer (LeakSanitizer
# included) at -O1 (scripts/build_asan.sh: clang, the tree the fuzz targets share), and run the whole test
# suite under them. Any report fails the run: UB aborts (-fno-sanitize-recover=all), ASan/LSan exit
# non-zero. Third-party false positives are listed with their reason in scripts/sanitize.supp.
#   bash scripts/sanitize.sh              # whole suite (the documented command)
#   bash scripts/sanitize.sh '<ctest -R regex>'   # a subset
# BUILD_DIR (default build-asan) and JOBS (default nproc) can be set.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${BUILD_DIR:-build-asan}
JOBS=${JOBS:-$(nproc)}
# SANITIZE_BUILD=0: the tree is built already (CI builds it in its own step, to time it apart).
[ "${SANITIZE_BUILD:-1}" = 0 ] || BUILD_DIR="$BUILD" JOBS="$JOBS" bash scripts/build_asan.sh
SUPP="$PWD/scripts/sanitize.supp"
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1:detect_stack_use_after_return=0:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$SUPP"
export LSAN_OPTIONS="suppressions=$PWD/scripts/lsan.supp:print_suppressions=0"
ARGS=(--test-dir "$BUILD" --output-on-failure -j"$JOBS" --timeout 1500)
[ $# -ge 1 ] && ARGS+=(-R "$1")
ctest "${ARGS[@]}"
