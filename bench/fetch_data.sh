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

if [ ! -s "$DATA/ch2bet.nii.gz" ]; then
  download mricron-data
  rm -rf "$WORK/mricron" && mkdir -p "$WORK/mricron"
  dpkg -x "$WORK"/mricron-data_*.deb "$WORK/mricron"
  cp "$WORK/mricron/usr/share/mricron/templates/ch2bet.nii.gz" "$DATA/ch2bet.nii.gz.part"
  mv "$DATA/ch2bet.nii.gz.part" "$DATA/ch2bet.nii.gz"
  rm -rf "$WORK/mricron"
fi

if [ ! -s "$DATA/skull_2.9.inr" ]; then
  download libcgal-demo
  rm -rf "$WORK/cgal" && mkdir -p "$WORK/cgal"
  dpkg -x "$WORK"/libcgal-demo_*.deb "$WORK/cgal"
  tar -xzf "$WORK/cgal/usr/share/doc/libcgal-dev/data.tar.gz" -C "$WORK/cgal" data/images/skull_2.9.inr
  cp "$WORK/cgal/data/images/skull_2.9.inr" "$DATA/skull_2.9.inr.part"
  mv "$DATA/skull_2.9.inr.part" "$DATA/skull_2.9.inr"
  rm -rf "$WORK/cgal"
fi

rm -rf "$WORK"
ls -l "$DATA/ch2bet.nii.gz" "$DATA/skull_2.9.inr"
