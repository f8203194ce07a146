#!/usr/bin/env bash
# Fuzz the readers with libFuzzer (README "Fuzzing"). Usage:
#   scripts/fuzz.sh TARGET|all [SECONDS] [extra libFuzzer flags]
# TARGET: vdb nifti inr ply obj off (one per reader). SECONDS: per target (default 60).
# Builds the targets with clang in build-fuzz/ (BUILD_DIR to change), starts from the seed corpus in
# tests/fuzz/TARGET/ plus what earlier runs found (build-fuzz/corpus/TARGET/), and stops at the first
# crash, hang (-timeout 20 s) or allocation above 1 GB (-malloc_limit_mb=1024) / RSS above 2 GB: the
# input is then saved in build-fuzz/artifacts/TARGET/ and the script exits non-zero. Minimize a finding
# with: build-fuzz/fuzz/fuzz_TARGET -minimize_crash=1 -runs=10000 ARTIFACT, then add it to
# tests/fuzz/regressions/ (test_fuzz_regressions.cpp reads every file there).
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET=${1:?usage: scripts/fuzz.sh TARGET|all [SECONDS] [libFuzzer flags]}
SECONDS_EACH=${2:-60}
shift $(( $# >= 2 ? 2 : 1 ))
BUILD=${BUILD_DIR:-build-fuzz}
ALL=(vdb nifti inr ply obj off)
if [ "$TARGET" = all ]; then TARGETS=("${ALL[@]}"); else TARGETS=("$TARGET"); fi
for t in "${TARGETS[@]}"; do
  [[ " ${ALL[*]} " == *" $t "* ]] || { echo "fuzz.sh: unknown target '$t' (one of: ${ALL[*]} all)" >&2; exit 2; }
done

command -v clang++ >/dev/null || { echo "fuzz.sh: clang++ is missing; run scripts/install_deps.sh --fuzz" >&2; exit 2; }
export CCACHE_DIR=${CCACHE_DIR:-$HOME/.ccache}
LAUNCHER=()
command -v ccache >/dev/null && LAUNCHER=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
cmake -S . -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
  -DVDB_ISOFIT_FUZZ=ON -DVDB_ISOFIT_BUILD_TESTS=OFF -DVDB_ISOFIT_BUILD_BENCH=OFF "${LAUNCHER[@]}" >/dev/null
cmake --build "$BUILD" -j"$(nproc)" --target "${TARGETS[@]/#/fuzz_}"

status=0
for t in "${TARGETS[@]}"; do
  corpus="$BUILD/corpus/$t" artifacts="$BUILD/artifacts/$t/"
  mkdir -p "$corpus" "$artifacts"
  log="$BUILD/fuzz_$t.log"
  echo "fuzz.sh: $t for ${SECONDS_EACH}s (log $log)"
  # -rss_limit_mb / -malloc_limit_mb: a file under 1 MB must never make a reader take 1 GB.
  if ! "$BUILD/fuzz/fuzz_$t" "$corpus" "tests/fuzz/$t" -max_total_time="$SECONDS_EACH" -timeout=20 \
       -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=65536 -print_final_stats=1 \
       -artifact_prefix="$artifacts" "$@" >"$log" 2>&1; then
    status=1
    echo "fuzz.sh: $t FOUND A PROBLEM:"; grep -E "ERROR|SUMMARY|Test unit written|==[0-9]+==" "$log" | head -20
  fi
  execs=$(grep -o "stat::number_of_executed_units: [0-9]*" "$log" | awk '{print $2}' | tail -1)
  echo "fuzz.sh: $t: ${execs:-?} executions, corpus $(ls "$corpus" | wc -l) inputs"
done
exit $status
