#!/usr/bin/env bash
# Fetch the benchmark's real scans from Debian packages (apt-get download + dpkg -x), into bench/data/.
# Idempotent: a scan already present is not fetched again. Needs only apt-get and dpkg (no root:
# `apt-get download` writes the .deb into the current directory). If the package lists are stale,
# `apt-get download` fails; then run `apt-get update` (as root) and retry, which this script does itself
# when it runs as root.
#   ch2bet.nii.gz   package mricron-data: usr/share/mricron/templates/ch2bet.nii.gz
#                   (skull-stripped Colin27 T1 MRI, 181x217x181, 1 mm)
#   skull_2.9.inr   package libcgal-demo: usr/share/doc/libcgal-dev/data.tar.gz -> data/images/skull_2.9.inr
#                   (CT skull, 64^3 float, anisotropic voxels, iso 2.9)
# Issue 8 (cases the project does not tune to; every voxel size other than 1):
#   inia19-t1-brain.nii.gz         mricron-data: usr/share/mricron/templates/ (INIA19 macaque T1 MRI, 0.5 mm)
#   JHU-WhiteMatter-labels-2mm.nii.gz  mricron-data: same folder (label map of 48 white-matter tracts, 2 mm)
#   aniso_vox.nii.gz               python3-dipy: usr/lib/python3/dist-packages/dipy/data/files/ (MRI head,
#                                  4 x 4 x 5 mm voxels)
#   liver.inr.gz                   libcgal-demo: data.tar.gz -> data/images/liver.inr.gz (CT label map,
#                                  0.62 x 0.62 x 1.33 mm)
#   bunny00.off armadillo.off hand.off femur.off camel.off knot2.off  libcgal-demo: data.tar.gz ->
#                                  data/meshes/ (closed meshes that run_bench.py turns into level sets and
#                                  CT-like fog volumes)
set -euo pipefail
HERE="$(cd "$(dirname "$0")" && pwd)"
DATA="${BENCH_DATA_DIR:-$HERE/data}"
mkdir -p "$DATA"
WORK="$DATA/.fetch"

download() {  # download PACKAGE into $WORK (retry once after apt-get update when root)
  local pkg="$1"
  mkdir -p "$WORK"
  ( cd "$WORK" && ls "${pkg}"_*.deb >/dev/null 2>&1 ) && return 0
  if ! ( cd "$WORK" && apt-get download "$pkg" ); then
    if [ "$(id -u)" -eq 0 ]; then
      echo "fetch_data: apt-get download $pkg failed; running apt-get update and retrying" >&2
      apt-get update -qq
      ( cd "$WORK" && apt-get download "$pkg" )
    else
      echo "fetch_data: apt-get download $pkg failed; run 'sudo apt-get update' and retry" >&2
      return 1
    fi
  fi
}

have() {  # every named file is present in $DATA
  local f
  for f in "$@"; do [ -s "$DATA/$f" ] || return 1; done
}

install_file() {  # SRC NAME: copy into $DATA through a temporary name (never a partial file)
  cp "$1" "$DATA/$2.part"
  mv "$DATA/$2.part" "$DATA/$2"
}

MRICRON=(ch2bet.nii.gz inia19-t1-brain.nii.gz JHU-WhiteMatter-labels-2mm.nii.gz)
if ! have "${MRICRON[@]}"; then
  download mricron-data
  rm -rf "$WORK/mricron" && mkdir -p "$WORK/mricron"
  dpkg -x "$WORK"/mricron-data_*.deb "$WORK/mricron"
  for f in "${MRICRON[@]}"; do install_file "$WORK/mricron/usr/share/mricron/templates/$f" "$f"; done
  rm -rf "$WORK/mricron"
fi

if ! have aniso_vox.nii.gz; then
  download python3-dipy
  rm -rf "$WORK/dipy" && mkdir -p "$WORK/dipy"
  dpkg -x "$WORK"/python3-dipy_*.deb "$WORK/dipy"
  install_file "$WORK/dipy/usr/lib/python3/dist-packages/dipy/data/files/aniso_vox.nii.gz" aniso_vox.nii.gz
  rm -rf "$WORK/dipy"
fi

CGAL_IMAGES=(skull_2.9.inr liver.inr.gz)
CGAL_MESHES=(bunny00.off armadillo.off hand.off femur.off camel.off knot2.off)
if ! have "${CGAL_IMAGES[@]}" "${CGAL_MESHES[@]}"; then
  download libcgal-demo
  rm -rf "$WORK/cgal" && mkdir -p "$WORK/cgal"
  dpkg -x "$WORK"/libcgal-demo_*.deb "$WORK/cgal"
  members=()
  for f in "${CGAL_IMAGES[@]}"; do members+=("data/images/$f"); done
  for f in "${CGAL_MESHES[@]}"; do members+=("data/meshes/$f"); done
  tar -xzf "$WORK/cgal/usr/share/doc/libcgal-dev/data.tar.gz" -C "$WORK/cgal" "${members[@]}"
  for m in "${members[@]}"; do install_file "$WORK/cgal/$m" "$(basename "$m")"; done
  rm -rf "$WORK/cgal"
fi

rm -rf "$WORK"
ls -l "$DATA"
