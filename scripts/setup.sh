#!/usr/bin/env bash
# Set up needlebot from scratch on a Debian machine (a bare Debian 12 with python3 is enough):
#   1. the Debian packages: python3-venv (venv + ensurepip) and the libraries for headless MuJoCo
#      rendering (EGL and OSMesa, software llvmpipe: no GPU or display needed);
#   2. a virtual environment in .venv (recreated when a previous try left it half made);
#   3. the package, editable, with its dev extra.
# One line per step; the commands' output goes to a log whose tail is shown when a step fails.
# Safe to run again. Runs as root, or as a user with sudo (for apt only), or under sudo (the
# .venv then belongs to the user who called sudo).
#
# Options: --with-postgres (or NEEDLEBOT_WITH_POSTGRES=1) also installs the PostgreSQL server
# (the tuning tests start a throwaway cluster of their own with initdb/pg_ctl).
# PYTHON=... picks the interpreter for the venv (default python3).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"

WITH_POSTGRES="${NEEDLEBOT_WITH_POSTGRES:-0}"
for arg in "$@"; do
  case "$arg" in
    --with-postgres) WITH_POSTGRES=1 ;;
    -h | --help)
      sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
      exit 0
      ;;
    *)
      echo "setup: unknown option '$arg' (known: --with-postgres)" >&2
      exit 2
      ;;
  esac
done

LOG="${NEEDLEBOT_SETUP_LOG:-${TMPDIR:-/tmp}/needlebot-setup.$(id -u).log}"
: >"$LOG"

# as_user CMD...: run CMD as the user who asked for the setup (SUDO_USER under sudo, else us).
as_user() {
  if [ "$(id -u)" -eq 0 ] && [ -n "${SUDO_USER:-}" ] && [ "$SUDO_USER" != root ]; then
    sudo -u "$SUDO_USER" -H -- "$@"
  else
    "$@"
  fi
}

# step MESSAGE CMD...: print one line for the step, run CMD with its output in the log.
step() {
  local msg="$1"
  shift
  printf 'setup: %s ... ' "$msg"
  echo "### $msg: $*" >>"$LOG"
  local t0=$SECONDS
  if "$@" >>"$LOG" 2>&1; then
    echo "ok ($((SECONDS - t0)) s)"
  else
    local rc=$?
    echo "FAILED (exit $rc)"
    echo "setup: last lines of $LOG:" >&2
    tail -n 25 "$LOG" | sed 's/^/  | /' >&2
    exit "$rc"
  fi
}

# --- 1. Debian packages ------------------------------------------------------------------------
PACKAGES=(python3-venv libegl1 libopengl0 libgl1-mesa-dri libosmesa6)
[ "$WITH_POSTGRES" = 1 ] && PACKAGES+=(postgresql)

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }

SUDO=""
apt_install() {
  $SUDO apt-get update -q &&
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "$@"
}

if command -v apt-get >/dev/null 2>&1 && command -v dpkg-query >/dev/null 2>&1; then
  missing=()
  for p in "${PACKAGES[@]}"; do installed "$p" || missing+=("$p"); done
  if [ "${#missing[@]}" -gt 0 ]; then
    if [ "$(id -u)" -ne 0 ]; then
      if command -v sudo >/dev/null 2>&1; then
        SUDO="sudo"
      else
        echo "setup: needs root to install ${missing[*]}; run 'sudo bash $0' (or as root:" \
          "apt-get install ${missing[*]})" >&2
        exit 1
      fi
    fi
    step "apt: installing ${missing[*]}" apt_install "${missing[@]}"
  else
    echo "setup: apt: ${PACKAGES[*]} already installed"
  fi
else
  echo "setup: no apt-get here; make sure python3's venv module and EGL (libegl1 libopengl0" \
    "libgl1-mesa-dri) or OSMesa are installed" >&2
fi

# --- 2. the virtual environment ------------------------------------------------------------------
PYTHON="${PYTHON:-python3}"
if [ -e .venv ] && ! .venv/bin/python -m pip --version >/dev/null 2>&1; then
  # e.g. made by `python3 -m venv` before python3-venv was installed: no pip inside.
  step "venv: removing the half-made .venv (no working pip in it)" rm -rf .venv
fi
if [ -e .venv ]; then
  echo "setup: venv: .venv already there ($(.venv/bin/python --version 2>&1))"
else
  step "venv: creating .venv with $("$PYTHON" --version 2>&1)" as_user "$PYTHON" -m venv .venv
fi

# --- 3. the package ---------------------------------------------------------------------------
step "pip: installing needlebot (editable) with its dev extra into .venv" \
  as_user .venv/bin/python -m pip install --disable-pip-version-check -q -e "${ROOT}[dev]"
echo "setup: done: .venv/bin/needlebot ($(.venv/bin/python -c \
  'import importlib.metadata as m; print("needlebot", m.version("needlebot"))'))"
