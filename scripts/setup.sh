#!/usr/bin/env bash
# Set up everything labtool needs on a fresh Debian machine: the system libraries WeasyPrint
# loads (pango, harfbuzz), the sqlite3 shell, a virtual environment in .venv, and the package
# with its pinned dependencies (constraints.txt), the test tools and the browse extra
# (Datasette, for 'labtool browse'), and PostgreSQL's server for a store on a server. Safe to
# run again: it skips what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

# g++ compiles the small LAMMPS plugin that moves the gyratory mould (labtool/dem/plugin/);
# gcc and libc6-dev build the fault-injection shim the tests load with LD_PRELOAD (tests/shims);
# sqlite3 is the shell that queries the store's views from the command line; postgresql is the
# server of a store on PostgreSQL (docs/store.md), which the tests start in a temporary folder
# (scripts/pg_server.sh).
DEBIAN_PACKAGES=(libpango-1.0-0 libpangoft2-1.0-0 libharfbuzz-subset0 fontconfig g++ gcc libc6-dev sqlite3 postgresql)
missing=()
for pkg in "${DEBIAN_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "setup: installing Debian packages: ${missing[*]}" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PYTHON="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.labtool-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ] || [ constraints.txt -nt "$stamp" ]; then
  .venv/bin/python -m pip install -q --disable-pip-version-check -c constraints.txt -e '.[test,browse,dem]' 2>&1 \
    | { grep -v -E "^WARNING: Location .* is ignored" || true; } >&2
  touch "$stamp"
fi
# The DEM engine (LAMMPS) and labtool's mould plugin, built once against it.
.venv/bin/python -m labtool.dem.engine >/dev/null
# labtool's own modules byte-compiled now: the checkout is installed editable, and where
# PYTHONDONTWRITEBYTECODE is set (as on CI machines) Python would otherwise compile every
# module from source at each command's start (about 0.4 s of a sheet's start-up here).
.venv/bin/python -m compileall -q labtool >/dev/null
