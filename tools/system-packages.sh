#!/bin/sh
# System packages that `make demo` and `make test` need before pip runs.
#
#   sh tools/system-packages.sh ['PACKAGE=why' ...]
#
# The Makefile calls this before it creates .venv, because scikit-sparse (CHOLMOD) has no wheels:
# pip builds it from source against SuiteSparse's headers, and CHOLMOD is only fast with an
# optimized BLAS.  On Debian/Ubuntu (dpkg + apt-get) it checks each package with `dpkg -s` and
#   - installs the missing ones with apt-get, saying once what it installs and why, when it can:
#     as root, or through passwordless sudo (`sudo -n true`);
#   - otherwise stops at once (exit 1) with one line naming the command to run.
# When nothing is missing it prints nothing.  Elsewhere (no dpkg/apt-get) it only looks for
# cholmod.h (in CHOLMOD_INCLUDE_DIRS, default: $CONDA_PREFIX/include /usr/include /usr/local/include
# /opt/homebrew/include, and their suitesparse/) and, when it is not found, stops with one line
# saying what to install.
#
# Always needed: libsuitesparse-dev, libopenblas0-pthread, build-essential; python3-dev and
# python3-venv too when PY (default python3) is Debian's own Python.  Extra arguments add
# packages as NAME=REASON (.ci/run adds the test-only ones this way), or NAME/COMMAND=REASON for a
# package that is only needed when COMMAND is not on PATH already (Node.js and npm often come from
# elsewhere, e.g. NodeSource's nodejs, which bundles npm and conflicts with Debian's npm package).
# MODALDEF_SYSTEM_PACKAGES=skip skips every check.
set -eu

say() { printf 'modaldef: setup: %s\n' "$*"; }

[ "${MODALDEF_SYSTEM_PACKAGES:-}" = skip ] && exit 0

PY=${PY:-python3}
set -- "libsuitesparse-dev=CHOLMOD headers for scikit-sparse" \
       "libopenblas0-pthread=fast BLAS for CHOLMOD" \
       "build-essential=C compiler to build scikit-sparse" "$@"
case "$(command -v "$PY" 2>/dev/null || true)" in
  /usr/bin/*) set -- "$@" "python3-dev=Python headers to build scikit-sparse" "python3-venv=python3 -m venv" ;;
esac

if ! command -v dpkg >/dev/null 2>&1 || ! command -v apt-get >/dev/null 2>&1; then
  # Not Debian: we cannot check packages by name; look for CHOLMOD's header only.
  dirs=${CHOLMOD_INCLUDE_DIRS:-${CONDA_PREFIX:+$CONDA_PREFIX/include} /usr/include /usr/local/include /opt/homebrew/include}
  for d in $dirs; do
    if [ -f "$d/cholmod.h" ] || [ -f "$d/suitesparse/cholmod.h" ]; then exit 0; fi
  done
  if command -v brew >/dev/null 2>&1; then cmd="brew install suite-sparse openblas"
  elif command -v dnf >/dev/null 2>&1; then cmd="sudo dnf install suitesparse-devel openblas-devel gcc"
  elif command -v pacman >/dev/null 2>&1; then cmd="sudo pacman -S suitesparse openblas gcc"
  else cmd="install SuiteSparse (CHOLMOD headers), OpenBLAS and a C compiler"; fi
  say "CHOLMOD headers (cholmod.h) not found; run '$cmd' first (or set MODALDEF_SYSTEM_PACKAGES=skip)" >&2
  exit 1
fi

missing="" why=""
for spec in "$@"; do
  pkg=${spec%%=*} reason=${spec#*=}
  [ "$reason" = "$spec" ] && reason=""
  case "$pkg" in
    */*) cmd=${pkg#*/} pkg=${pkg%%/*}
         command -v "$cmd" >/dev/null 2>&1 && continue ;;
  esac
  case " $missing " in *" $pkg "*) continue ;; esac
  # dpkg -s also succeeds for a removed package whose config files remain: read its status.
  if st=$(dpkg -s "$pkg" 2>/dev/null); then
    case "$st" in *"Status: install ok installed"*) continue ;; esac
  fi
  missing="${missing:+$missing }$pkg"
  item="$pkg${reason:+ ($reason)}"
  why="${why:+$why, }$item"
done
[ -z "$missing" ] && exit 0

export DEBIAN_FRONTEND=noninteractive
if [ "$(id -u)" -eq 0 ]; then
  sudo=""
elif command -v sudo >/dev/null 2>&1 && sudo -n true >/dev/null 2>&1; then
  sudo="sudo -n DEBIAN_FRONTEND=noninteractive"
else
  say "run 'sudo apt-get install $missing' first" >&2
  exit 1
fi

# "a, b, c" -> "a, b and c"
case "$why" in
  *", "*) last=${why##*, }; why="${why%, *} and $last" ;;
esac
say "installing $why with apt-get"
# shellcheck disable=SC2086  # $sudo and $missing are word lists
$sudo apt-get update -qq || true
# shellcheck disable=SC2086
if ! $sudo apt-get install -y -qq $missing; then
  say "apt-get install $missing failed; run 'sudo apt-get install $missing' and retry" >&2
  exit 1
fi
