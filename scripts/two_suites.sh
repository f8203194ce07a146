#!/usr/bin/env bash
# Two test suites at once (issue 11 item 4): the suites of two separate checkouts run concurrently, and
# both must pass. They share only what two users' runs share (the machine's temporary folder, $HOME,
# ccache), so a fixed file name anywhere in the suite shows up as a failure here.
#   scripts/two_suites.sh                 # this checkout's build/ (built if needed) and a fresh clone of
#                                         # HEAD in build-two/checkout/ with its own build/
#   scripts/two_suites.sh BUILD_A BUILD_B # two existing, built trees
# Each suite runs with ctest -j$JOBS (default nproc), so the two together load the machine twice over.
# Uncommitted changes are not in the clone: commit first. Exits non-zero unless both suites pass.
set -euo pipefail
cd "$(dirname "$0")/.."
JOBS=${JOBS:-$(nproc)}
build_tree() { # SOURCE BUILD
  local launcher=()
  command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
  cmake -S "$1" -B "$2" -DCMAKE_BUILD_TYPE=Release "${launcher[@]}" >/dev/null
  cmake --build "$2" -j"$JOBS" >/dev/null
}
if [ $# -eq 2 ]; then
  A=$1 B=$2
else
  # ccache rewrites absolute paths under its base dir relative to the build folder, so the clone
  # (same layout, inside this checkout) reuses this tree's objects.
  export CCACHE_BASEDIR=${CCACHE_BASEDIR:-$PWD}
  CLONE=build-two/checkout
  rm -rf "$CLONE"
  git clone -q --shared . "$CLONE"
  git -C "$CLONE" checkout -q --detach "$(git rev-parse HEAD)"
  A=build B=$CLONE/build
  echo "two_suites: building $A and $B (clone of $(git rev-parse --short HEAD))"
  build_tree . "$A"
  build_tree "$CLONE" "$B"
fi
echo "two_suites: running the suites of $A and $B at once (ctest -j$JOBS each)"
start=$(date +%s)
ctest --test-dir "$A" -j"$JOBS" --output-on-failure >"$A/two_suites.log" 2>&1 & pa=$!
ctest --test-dir "$B" -j"$JOBS" --output-on-failure >"$B/two_suites.log" 2>&1 & pb=$!
ra=0 rb=0
wait $pa || ra=$?
wait $pb || rb=$?
for t in "$A:$ra" "$B:$rb"; do
  d=${t%:*} r=${t##*:}
  echo "two_suites: $d: $(grep -E 'tests passed|tests failed' "$d/two_suites.log" | tail -1) (exit $r; log $d/two_suites.log)"
  [ "$r" -eq 0 ] || grep -E '\*\*\*Failed|Failed  |Timeout' "$d/two_suites.log" | head -20
done
echo "two_suites: both ran in $(( $(date +%s) - start )) s"
[ $ra -eq 0 ] && [ $rb -eq 0 ]
