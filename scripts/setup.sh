#!/usr/bin/env bash
# Set up needlebot from scratch on a Debian machine: the system libraries for headless MuJoCo
# rendering (SPEC §7: EGL and OSMesa, software llvmpipe), a virtual environment in .venv, and the
# package with its dev extra. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

GL_PACKAGES=(libegl1 libopengl0 libgl1-mesa-dri libosmesa6)
if command -v apt-get >/dev/null 2>&1; then
  missing=()
  for p in "${GL_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  if [ "${#missing[@]}" -gt 0 ]; then
    SUDO=""
    [ "$(id -u)" -ne 0 ] && SUDO="sudo"
    echo "setup: installing ${missing[*]} (headless rendering)"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
else
  echo "setup: no apt-get; install EGL (libegl1 libopengl0 libgl1-mesa-dri) or OSMesa yourself" >&2
fi

PYTHON="${PYTHON:-python3}"
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'
echo "setup: done (.venv/bin/needlebot)"
