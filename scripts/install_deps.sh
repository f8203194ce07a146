#!/usr/bin/env bash
# Install every Debian 12 package vdb_isofit needs to build, test and benchmark. Idempotent: packages
# already present are skipped, and apt-get runs only when something is missing. The list is checked
# on a bare Debian 12 (debootstrap minbase) root: FindOpenVDB.cmake also needs Boost iostreams and zlib headers.
#   --bench  also the full benchmark's primal marching-cubes reference: python3-vtk9 (VTK's flying edges; 45
#            packages with Qt5 and Open MPI, ~200 MB installed), which CI does not need: bench-smoke skips the
#            primal reference when VTK is missing, `python3 bench/run_bench.py` (a full run) requires it.
#   --fuzz   also clang and libclang-rt-14-dev (libFuzzer and the sanitizer runtimes) for scripts/fuzz.sh.
#   --with-blender  also Debian's Blender (3.4), for the blender-import test (skipped without it). Measured
#                   here: 180 packages, 215 MB download, 713 MB on disk, 6 min 16 s on a busy machine.
set -euo pipefail
PKGS=(cmake g++ make pkg-config libopenvdb-dev libboost-iostreams-dev zlib1g-dev libtbb-dev libblosc-dev catch2 libnifti2-dev libinsighttoolkit5-dev time python3)
for arg in "$@"; do
  case "$arg" in
    --bench) PKGS+=(python3-vtk9) ;;
    --with-blender) PKGS+=(blender) ;;
    --fuzz) PKGS+=(clang libclang-rt-14-dev) ;;
    *) echo "install_deps: unknown option '$arg' (use --bench, --with-blender and/or --fuzz)" >&2; exit 2 ;;
  esac
done
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "install_deps: all ${#PKGS[@]} packages present"
  exit 0
fi
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
echo "install_deps: installing ${missing[*]}"
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
