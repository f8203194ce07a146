#!/usr/bin/env bash
# Fuzz the readers with libFuzzer (README "Fuzzing"). Usage:
#   scripts/fuzz.sh TARGET[,TARGET...]|all [SECONDS] [extra libFuzzer flags]
# TARGET: vdb nifti inr nrrd mha ply obj off (one per reader, each through the project's read function).
# SECONDS: per target (default 60). The targets are built by scripts/build_asan.sh in the sanitizer tree
# (build-asan/, BUILD_DIR to change; the same tree scripts/sanitize.sh runs the suite in), so the readers
# run under AddressSanitizer + UBSan with libFuzzer's coverage. Each target starts from its seed corpus in
# tests/fuzz/TARGET/ plus what earlier runs kept (BUILD/corpus/TARGET/), and stops at the first crash,
# sanitizer report, hang (-timeout 20 s), allocation above 1 GB (-malloc_limit_mb=1024) or RSS above 2 GB:
# the input is then saved in BUILD/artifacts/TARGET/ and the script exits non-zero (after the other targets
# ran). FUZZ_JOBS targets run at once (default nproc; each gets a core, so the counts per target hold and
# `all` takes 8 / FUZZ_JOBS times SECONDS). Minimize a finding with:
#   BUILD/fuzz/fuzz_TARGET -minimize_crash=1 -max_total_time=60 ARTIFACT
# then add it to tests/fuzz/regressions/ with the target's extension (test_vdb_check.cpp reads every file
# under tests/fuzz/ through the reader of its extension).
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET=${1:?usage: scripts/fuzz.sh TARGET|all [SECONDS] [libFuzzer flags]}
SECONDS_EACH=${2:-60}
shift $(( $# >= 2 ? 2 : 1 ))
BUILD=${BUILD_DIR:-build-asan}
ALL=(vdb nifti inr nrrd mha ply obj off)
if [ "$TARGET" = all ]; then TARGETS=("${ALL[@]}"); else IFS=, read -r -a TARGETS <<<"$TARGET"; fi
for t in "${TARGETS[@]}"; do
  [[ " ${ALL[*]} " == *" $t "* ]] || { echo "fuzz.sh: unknown target '$t' (one of: ${ALL[*]} all)" >&2; exit 2; }
done
command -v clang++ >/dev/null || { echo "fuzz.sh: clang++ is missing; run scripts/install_deps.sh --fuzz" >&2; exit 2; }
# FUZZ_BUILD=0: the targets are built already (e.g. while another build runs in the same tree).
[ "${FUZZ_BUILD:-1}" = 0 ] || BUILD_DIR="$BUILD" bash scripts/build_asan.sh "${TARGETS[@]/#/fuzz_}"

# The same sanitizer settings as the suite (scripts/sanitize.sh); leaks are findings too.
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1:detect_stack_use_after_return=0:allocator_may_return_null=0"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:suppressions=$PWD/scripts/sanitize.supp"
export LSAN_OPTIONS="suppressions=$PWD/scripts/lsan.supp:print_suppressions=0"
# FUZZ_JOBS targets run at once (default nproc): each libFuzzer process is single-threaded, so on 2 cores two
# of them take the wall time of one while each still gets a whole core (the execution counts hold).
JOBS=${FUZZ_JOBS:-$(nproc)}
fuzz_one() { # TARGET: runs it, writes BUILD/fuzz_TARGET.summary, exit 1 on a finding
  local t=$1 corpus="$BUILD/corpus/$1" artifacts="$BUILD/artifacts/$1/" log="$BUILD/fuzz_$1.log" found="" rc=0
  mkdir -p "$corpus" "$artifacts"
  {
    echo "fuzz.sh: $t for ${SECONDS_EACH}s (log $log)"
    # -rss_limit_mb / -malloc_limit_mb: a file under 1 MB must never make a reader take 1 GB.
    if ! "$BUILD/fuzz/fuzz_$t" "$corpus" "tests/fuzz/$t" -max_total_time="$SECONDS_EACH" -timeout=20 \
         -rss_limit_mb=2048 -malloc_limit_mb=1024 -max_len=65536 -print_final_stats=1 \
         -artifact_prefix="$artifacts" "${EXTRA[@]}" >"$log" 2>&1; then
      rc=1
      found=" (stopped at the finding, before ${SECONDS_EACH}s: the count is not a rate)"
      echo "fuzz.sh: $t FOUND A PROBLEM:"; grep -E "ERROR|SUMMARY|Test unit written|==[0-9]+==" "$log" | head -20
    fi
    execs=$(grep -o "stat::number_of_executed_units: [0-9]*" "$log" | awk '{print $2}' | tail -1)
    echo "fuzz.sh: $t: ${execs:-?} executions$found, corpus $(ls "$corpus" | wc -l) inputs"
  } >"$BUILD/fuzz_$t.summary"
  return $rc
}
EXTRA=("$@")
# FUZZ_SEED: libFuzzer's -seed (default: a new one each run). A fixed seed from a fresh corpus makes runs alike
# (not identical: measured, the seed of README's open mha finding ran 154k executions without it when
# repeated); longer local runs without it explore further.
[ -n "${FUZZ_SEED:-}" ] && EXTRA+=("-seed=$FUZZ_SEED")
status=0
pids=() names=()
for t in "${TARGETS[@]}"; do
  while [ "$(jobs -rp | wc -l)" -ge "$JOBS" ]; do sleep 1; done
  fuzz_one "$t" & pids+=($!) names+=("$t")
done
for i in "${!pids[@]}"; do
  wait "${pids[$i]}" || status=1
  cat "$BUILD/fuzz_${names[$i]}.summary"
done
exit $status
