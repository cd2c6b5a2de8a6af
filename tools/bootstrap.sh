#!/usr/bin/env bash
# Set up (or update) eyesim's virtual environment in ./.venv.
#   tools/bootstrap.sh          runtime dependencies
#   tools/bootstrap.sh --test   runtime + test dependencies + the ray extra (the tests start a
#                               local Ray for the Ray backend of sweeps)
# System libraries that the wheels load at import (open3d needs libusb-1.0-0 and friends) are
# installed with apt-get when run as root; otherwise the script stops and names them.
set -euo pipefail
cd "$(dirname "$0")/.."

extra=""
[ "${1:-}" = "--test" ] && extra="[test,ray]"
PYTHON="${PYTHON:-python3}"

# shared library -> Debian package that provides it
declare -A LIBS=(
  [libusb-1.0.so.0]=libusb-1.0-0
  [libgomp.so.1]=libgomp1
  [libGL.so.1]=libgl1
  [libEGL.so.1]=libegl1
  [libX11.so.6]=libx11-6
  [libudev.so.1]=libudev1
)

missing_packages() {
  local lib
  for lib in "${!LIBS[@]}"; do
    ldconfig -p 2>/dev/null | grep -q "$lib" || echo "${LIBS[$lib]}"
  done | sort -u
}

need_venv_module() {
  "$PYTHON" -c "import ensurepip, venv" >/dev/null 2>&1 || echo "python3-venv"
}

# the compiled CPD E-step kernel (setup.py) needs a C compiler and Python's headers; without
# them the install goes on and octreg takes its slower numpy path
need_compiler() {
  command -v cc >/dev/null || command -v gcc >/dev/null || echo "gcc"
  "$PYTHON" -c 'import sysconfig, os, sys
sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
    2>/dev/null || echo "python3-dev"
}

pkgs="$(missing_packages) $(need_venv_module)"
pkgs="$(echo $pkgs)"
optional="$(echo $(need_compiler))"
if [ -n "$optional" ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    pkgs="$(echo $pkgs $optional)"
  else
    echo "eyesim: without $optional the CPD E-step runs without its compiled kernel (slower);" >&2
    echo "        e.g.: sudo apt-get install $optional" >&2
  fi
fi
if [ -n "$pkgs" ]; then
  if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null; then
    echo "eyesim: installing system packages: $pkgs"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $pkgs >/dev/null
  else
    echo "eyesim: missing system packages: $pkgs" >&2
    echo "        install them first, e.g.: sudo apt-get install $pkgs" >&2
    exit 1
  fi
fi

if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "eyesim: Python >= 3.11 is required, $PYTHON is $("$PYTHON" --version 2>&1)" >&2
  exit 1
fi

[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check --upgrade pip
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".${extra}"
