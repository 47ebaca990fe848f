#!/usr/bin/env bash
# Try the README's Quick start as a new user would, on a bare Debian 12 (bookworm): a debootstrap
# root with only python3, git, curl and ca-certificates, a fresh clone of the repository with
# shared/ beside it, then the README's two commands (`bash scripts/quickstart.sh` and
# `.venv/bin/python -m pytest -q`) inside it via chroot. Then, in the same root: the experiment
# again without ../shared (the authors' data absent must not crash), and `pip install .` (not
# editable) into a fresh venv with `needlebot reach` and `needlebot experiment` run from another
# folder. Prints the time and PASS/FAIL of each; exits 1 when any failed.
#
# usage: sudo bash scripts/check-fresh-debian.sh [REF]     (REF: default HEAD of this repository)
# env:   NEEDLEBOT_DEBOOTSTRAP_CACHE  where the bare root's tarball is kept between runs
#                                     (default /var/cache/needlebot-debootstrap)
#        NEEDLEBOT_SHARED             the shared/ folder to copy beside the clone (default
#                                     /work/shared; skipped when absent)
#        NEEDLEBOT_DEBIAN_MIRROR      debootstrap's mirror (default: the one the host's apt
#                                     sources use for the suite)
#        KEEP=1                       keep the root afterwards (its path is printed)
# Needs root (debootstrap, chroot, mount). Each run unpacks a fresh copy of the cached bare root.
set -euo pipefail

REPO="$(cd "$(dirname "$0")/.." && git rev-parse --show-toplevel)"
REF="${1:-HEAD}"
CACHE="${NEEDLEBOT_DEBOOTSTRAP_CACHE:-/var/cache/needlebot-debootstrap}"
SHARED="${NEEDLEBOT_SHARED:-/work/shared}"
SUITE=bookworm
INCLUDE=python3,git,curl,ca-certificates
# The archive the host's apt sources use for $SUITE (deb822 .sources files, then sources.list).
host_mirror() {
  local f uri
  for f in /etc/apt/sources.list.d/*.sources; do
    [ -f "$f" ] || continue
    uri=$(awk -v s="$SUITE" 'BEGIN { RS = "" }
      $0 ~ ("Suites:[^\n]*[ \t]" s "([ \t\n]|$)") || $0 ~ ("Suites:" s "([ \t\n]|$)") {
        if (match($0, /URIs:[ \t]*[^ \t\n]+/)) {
          u = substr($0, RSTART, RLENGTH); sub(/URIs:[ \t]*/, "", u); print u; exit
        }
      }' "$f")
    if [ -n "$uri" ]; then
      echo "$uri"
      return
    fi
  done
  [ -f /etc/apt/sources.list ] &&
    sed -E 's/\[[^]]*\]//' /etc/apt/sources.list | awk -v s="$SUITE" '$1 == "deb" && $3 == s { print $2; exit }'
}
MIRROR="${NEEDLEBOT_DEBIAN_MIRROR:-$(host_mirror)}"
if [ -z "$MIRROR" ]; then
  echo "check-fresh-debian: no apt source for $SUITE on this host; set NEEDLEBOT_DEBIAN_MIRROR" >&2
  exit 2
fi
TARBALL="$CACHE/$SUITE-minbase-${INCLUDE//,/-}.tar"

if [ "$(id -u)" -ne 0 ]; then
  echo "check-fresh-debian: needs root (debootstrap, chroot, mount): sudo bash $0 $*" >&2
  exit 2
fi
SHA="$(git -C "$REPO" rev-parse --verify "$REF^{commit}")" || {
  echo "check-fresh-debian: '$REF' is not a commit of $REPO" >&2
  exit 2
}
if [ -n "$(git -C "$REPO" status --porcelain --untracked-files=no)" ] && [ "$REF" = HEAD ]; then
  echo "check-fresh-debian: note: uncommitted changes in $REPO are not part of the check" >&2
fi

say() { printf 'check-fresh-debian: %s\n' "$*"; }

# --- the cached bare root ----------------------------------------------------------------------
if [ ! -s "$TARBALL" ]; then
  command -v debootstrap >/dev/null 2>&1 || {
    say "installing debootstrap on the host"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap >/dev/null
  }
  mkdir -p "$CACHE"
  build="$CACHE/building.$$"
  say "debootstrap $SUITE (minbase + $INCLUDE) from $MIRROR (once; cached in $TARBALL)"
  t0=$SECONDS
  if ! debootstrap --variant=minbase --include="$INCLUDE" "$SUITE" "$build" "$MIRROR" \
    >"$CACHE/debootstrap.log" 2>&1; then
    tail -n 20 "$CACHE/debootstrap.log" >&2
    rm -rf "$build"
    exit 1
  fi
  rm -rf "$build/var/cache/apt/archives/"*.deb
  tar -C "$build" --numeric-owner -cf "$TARBALL.tmp" . && mv "$TARBALL.tmp" "$TARBALL"
  rm -rf "$build"
  say "bare root built in $((SECONDS - t0)) s"
fi

WORK="$(mktemp -d /var/tmp/needlebot-fresh.XXXXXX)"
ROOTFS="$WORK/root"
MOUNTS=()
# shellcheck disable=SC2317  # run by the EXIT trap
cleanup() {
  local i
  for ((i = ${#MOUNTS[@]} - 1; i >= 0; i--)); do
    umount -R "${MOUNTS[$i]}" 2>/dev/null || umount -R -l "${MOUNTS[$i]}" 2>/dev/null || true
  done
  if [ "${KEEP:-0}" = 1 ]; then
    say "root kept: $ROOTFS"
  else
    rm -rf --one-file-system "$WORK"
  fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mkdir -p "$ROOTFS"
tar -C "$ROOTFS" --numeric-owner -xf "$TARBALL"

# --- what the host needs to reach the registries, copied in --------------------------------------
# apt: sources, configuration, credentials (files whose names apt ignores are left out)
cp -a /etc/apt/sources.list "$ROOTFS/etc/apt/" 2>/dev/null || true
rm -f "$ROOTFS/etc/apt/sources.list.d/"*
for f in /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources \
  /etc/apt/apt.conf.d/* /etc/apt/auth.conf /etc/apt/auth.conf.d/*; do
  [ -f "$f" ] && mkdir -p "$ROOTFS$(dirname "$f")" && cp -a "$f" "$ROOTFS$f"
done
# keyrings named by Signed-By that the bare root does not have
for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources; do
  [ -f "$f" ] || continue
  for key in $(grep -hoE 'Signed-By: *[^ ]+|signed-by=[^] ]+' "$f" |
    sed -E 's/^(Signed-By: *|signed-by=)//'); do
    if [ -f "$key" ] && [ ! -e "$ROOTFS$key" ]; then
      mkdir -p "$ROOTFS$(dirname "$key")" && cp -a "$key" "$ROOTFS$key"
    fi
  done
done
# name resolution and the host's extra CA certificates (a proxy's CA, for instance)
cp -L /etc/resolv.conf "$ROOTFS/etc/resolv.conf"
if compgen -G "/usr/local/share/ca-certificates/*" >/dev/null; then
  cp -a /usr/local/share/ca-certificates/. "$ROOTFS/usr/local/share/ca-certificates/"
fi
# pip configuration: global, XDG and the user's; entries naming local folders the bare root does
# not have (a wheel cache such as /opt/wheels or file:///opt/pypi) are dropped, since a new user's
# machine would not have them either.
PIP_FILES=(/etc/pip.conf /etc/xdg/pip/* "$HOME/.config/pip/pip.conf" "$HOME/.pip/pip.conf")
for f in "${PIP_FILES[@]}"; do
  [ -f "$f" ] || continue
  dest="$ROOTFS${f/#$HOME//root}"
  mkdir -p "$(dirname "$dest")"
  cp -a "$f" "$dest"
done
filter_local_paths() { # stdin: whitespace-separated values; stdout: those usable in the root
  local v p out=() vals
  read -r -a vals || true
  for v in "${vals[@]}"; do
    p="${v#file://}"
    case "$p" in
      /*) [ -e "$ROOTFS$p" ] && out+=("$v") ;;
      *) out+=("$v") ;;
    esac
  done
  echo "${out[*]:-}"
}
for f in "${PIP_FILES[@]}"; do
  dest="$ROOTFS${f/#$HOME//root}"
  case "$dest" in *.conf | *.ini) [ -f "$dest" ] || continue ;; *) continue ;; esac
  python3 - "$dest" "$ROOTFS" <<'PYEOF'
import configparser, os, sys
path, root = sys.argv[1], sys.argv[2]
cp = configparser.ConfigParser(interpolation=None)
cp.read(path)
def usable(v):
    p = v[len("file://"):] if v.startswith("file://") else v
    return not p.startswith("/") or os.path.exists(root + p)
for sec in cp.sections():
    for key, val in list(cp[sec].items()):
        kept = [v for v in val.split() if usable(v)]
        if kept:
            cp[sec][key] = " ".join(kept)
        else:
            del cp[sec][key]
with open(path, "w") as fh:
    cp.write(fh)
PYEOF
done
# the environment inside: a login's basics plus the host's PIP_* settings (local paths filtered)
CHROOT_ENV=(HOME=/root USER=root LOGNAME=root SHELL=/bin/bash LANG=C.UTF-8 TERM=dumb
  PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin)
while IFS='=' read -r name value; do
  value="$(printf '%s' "$value" | filter_local_paths)"
  [ -n "$value" ] && CHROOT_ENV+=("$name=$value")
done < <(env | grep -E '^PIP_[A-Z_]+=' || true)

# --- mounts ------------------------------------------------------------------------------------
mnt() { # mnt TARGET MOUNT-ARGS...
  local target="$ROOTFS$1"
  shift
  mkdir -p "$target"
  mount "$@" "$target"
  MOUNTS+=("$target")
}
mnt /proc -t proc proc
mnt /sys -t sysfs sys
mnt /dev --rbind /dev # with /dev/pts and /dev/shm (multiprocessing's semaphores)
mount --make-rslave "$ROOTFS/dev"

in_root() { chroot "$ROOTFS" /usr/bin/env -i "${CHROOT_ENV[@]}" /bin/bash -c "$1"; }
in_root 'update-ca-certificates >/dev/null 2>&1'

# --- the fresh clone, shared/ beside it ----------------------------------------------------------
HOMEDIR=/root/work
CLONE="$HOMEDIR/needlebot"
mkdir -p "$ROOTFS$HOMEDIR"
git clone -q --no-hardlinks "$REPO" "$ROOTFS$CLONE"
git -C "$ROOTFS$CLONE" checkout -q --detach "$SHA"
git -C "$ROOTFS$CLONE" remote remove origin
if [ -d "$SHARED" ]; then
  cp -a "$SHARED" "$ROOTFS$HOMEDIR/shared"
  say "clone of $(git -C "$REPO" rev-parse --short "$SHA") in $CLONE, shared/ beside it"
else
  say "clone of $(git -C "$REPO" rev-parse --short "$SHA") in $CLONE ($SHARED absent: no shared/)"
fi

# --- the checks ----------------------------------------------------------------------------------
RESULTS=()
FAILED=0
check() { # check NAME SCRIPT: run SCRIPT inside the root, log it, record time and PASS/FAIL
  local name="$1" script="$2" log="$WORK/check$((${#RESULTS[@]} + 1)).log" t0 t1 secs status
  say "$name ..."
  t0=$(date +%s.%N)
  if in_root "$script" >"$log" 2>&1; then status=PASS; else status="FAIL (exit $?)"; fi
  LAST_STATUS="$status"
  t1=$(date +%s.%N)
  secs=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.1f", b - a }')
  if [ "$status" = PASS ]; then
    tail -n 3 "$log" | sed 's/^/    /'
  else
    FAILED=1
    tail -n 40 "$log" | sed 's/^/    | /'
  fi
  RESULTS+=("$(printf '%-58s %8s s  %s' "$name" "$secs" "$status")")
  cp "$log" "$CACHE/last-check$((${#RESULTS[@]})).log" 2>/dev/null || true
}

check "README 1: bash scripts/quickstart.sh" "cd $CLONE && bash scripts/quickstart.sh"
check "README 2: .venv/bin/python -m pytest -q" "cd $CLONE && .venv/bin/python -m pytest -q"
check "setup.sh again (safe to rerun)" "cd $CLONE && bash scripts/setup.sh"
check "experiment without ../shared (authors' data absent)" "
  cd $CLONE && { [ ! -d ../shared ] || mv ../shared ../shared.away; } &&
  trap '[ ! -d ../shared.away ] || mv ../shared.away ../shared' EXIT &&
  .venv/bin/needlebot experiment experiments/paper_table1.toml --no-video --quiet \
    --out /tmp/noshared && ls /tmp/noshared/results.json /tmp/noshared/table1.md &&
  grep -F \"authors' data: n/a\" /tmp/noshared/table1.md"
check "setup.sh repairs a half-made .venv (made without pip)" "
  cd $CLONE && rm -rf .venv && python3 -m venv --without-pip .venv && bash scripts/setup.sh &&
  .venv/bin/python -m pip --version"
WHEEL_VENV=/tmp/wheelenv
check "pip install . (not editable) into a fresh venv" "
  python3 -m venv $WHEEL_VENV && cd $CLONE &&
  $WHEEL_VENV/bin/python -m pip install -q --disable-pip-version-check . &&
  cd / && $WHEEL_VENV/bin/python -c 'import needlebot.core.resources as r; print(r.model_file())'"
check "  from /tmp/x: needlebot reach (wheel)" "
  mkdir -p /tmp/x && cd /tmp/x &&
  $WHEEL_VENV/bin/needlebot reach --tip-mm=26,-14,-43 --controller pid --duration-s 1"
check "  from /tmp/x: needlebot experiment paper_table1 (wheel)" "
  cd /tmp/x && $WHEEL_VENV/bin/needlebot experiment paper_table1 --no-video --quiet \\
    --out /tmp/x/out && ls /tmp/x/out/results.json"
if [ "$LAST_STATUS" != PASS ]; then # the shipped file by its installed path, to tell the two apart
  check "  from /tmp/x: needlebot experiment <installed path> (wheel)" "
    cd /tmp/x && exp=\$($WHEEL_VENV/bin/python -c \\
      'from needlebot.core.resources import experiment_file as f; print(f(\"paper_table1\"))') &&
    echo \$exp && $WHEEL_VENV/bin/needlebot experiment \$exp --no-video --quiet \\
      --out /tmp/x/out2 && ls /tmp/x/out2/results.json"
fi

echo
say "results ($(git -C "$REPO" rev-parse --short "$SHA"), Debian $(cat "$ROOTFS/etc/debian_version"), $(nproc) CPUs)"
printf '  %s\n' "${RESULTS[@]}"
if [ "$FAILED" = 0 ]; then say PASS; else say FAIL; fi
exit "$FAILED"
