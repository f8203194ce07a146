#!/usr/bin/env bash
# Issue 11's experiment, repeatable: COUNT copies (default 300) of a small valid .vdb with 1..4 bytes
# flipped, inserted or deleted in the first 400 bytes, each given to the CLI (build/tools/vdb_isofit) under
# a 20 s timeout. Reports hangs, crashes (signals), the largest resident size, and messages holding bytes
# that are not printable; exits non-zero on any hang, crash, RSS above 1 GB or unprintable message.
#   scripts/mutate_vdb.sh [COUNT] [SEED]        (BUILD_DIR=build by default)
set -euo pipefail
cd "$(dirname "$0")/.."
COUNT=${1:-300}
SEED=${2:-1}
BUILD=${BUILD_DIR:-build}
CLI="$BUILD/tools/vdb_isofit"
[ -x "$CLI" ] || { echo "mutate_vdb.sh: build first ($CLI is missing)" >&2; exit 2; }
WORK=$(mktemp -d "${TMPDIR:-/tmp}/vdb_isofit_mutate.XXXXXX")
trap 'rm -rf "$WORK"' EXIT
"$BUILD/tools/vdb_isofit_synth" torus "$WORK/valid.vdb" --size 16 --quiet
python3 - "$WORK" "$COUNT" "$SEED" <<'PY'
import random, sys
work, count, seed = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
data = open(work + "/valid.vdb", "rb").read()
rng = random.Random(seed)
for m in range(count):
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        at = rng.randrange(min(len(b), 400))
        op = rng.randrange(3)
        if op == 0: b[at] ^= 1 << rng.randrange(8)
        elif op == 1: b.insert(at, rng.randrange(256))
        else: del b[at]
    open("%s/m%04d.vdb" % (work, m), "wb").write(b)
PY
hangs=0 crashes=0 ok=0 refused=0 unprintable=0 maxkb=0
for f in "$WORK"/m*.vdb; do
  set +e
  timeout 20 /usr/bin/time -f "%M" -o "$WORK/rss" "$CLI" "$f" -o "$WORK/out.ply" --quiet 2>"$WORK/err" >/dev/null
  rc=$?
  set -e
  kb=$(tail -1 "$WORK/rss" 2>/dev/null | grep -o '^[0-9]*' || echo 0)
  [ -n "$kb" ] && [ "$kb" -gt "$maxkb" ] && maxkb=$kb
  if [ $rc -eq 124 ]; then hangs=$((hangs + 1)); echo "HANG: $(basename "$f")"; cp "$f" "${TMPDIR:-/tmp}/"; 
  elif [ $rc -gt 128 ]; then crashes=$((crashes + 1)); echo "CRASH ($rc): $(basename "$f")"; cp "$f" "${TMPDIR:-/tmp}/";
  elif [ $rc -eq 0 ]; then ok=$((ok + 1));
  else refused=$((refused + 1)); fi
  # Messages must be printable ASCII or valid UTF-8 without control bytes.
  if LC_ALL=C grep -qP '[\x00-\x08\x0b-\x1f\x7f]' "$WORK/err" || ! iconv -f UTF-8 -t UTF-8 "$WORK/err" >/dev/null 2>&1; then
    unprintable=$((unprintable + 1)); echo "UNPRINTABLE message: $(basename "$f")"
  fi
done
echo "mutate_vdb.sh: $COUNT mutated files: $refused refused (clear error), $ok read, $hangs hangs (>20 s)," \
     "$crashes crashes, $unprintable unprintable messages, largest RSS $((maxkb / 1024)) MB"
[ $hangs -eq 0 ] && [ $crashes -eq 0 ] && [ $unprintable -eq 0 ] && [ $maxkb -lt 1048576 ]
