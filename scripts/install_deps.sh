#!/usr/bin/env bash
# Install every Debian 12 package vdb_isofit needs to build, test and benchmark. Idempotent: packages
# already present are skipped, and apt-get runs only when something is missing. The list is checked
# on a bare Debian 12 (debootstrap minbase) root: FindOpenVDB.cmake also needs Boost iostreams and zlib headers.
set -euo pipefail
PKGS=(cmake g++ make pkg-config libopenvdb-dev libboost-iostreams-dev zlib1g-dev libtbb-dev libblosc-dev catch2 libnifti2-dev libinsighttoolkit5-dev time python3)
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
