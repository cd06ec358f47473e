#!/usr/bin/env bash
# Set up claysculpt on a fresh machine: system libraries for headless rendering (where we may
# install them), a virtual environment in .venv, and the pinned packages. Idempotent and quick
# when nothing changed (a stamp of pyproject.toml and this script is kept in .venv).
set -euo pipefail
cd "$(dirname "$0")/.."

log() { echo "[setup] $*" >&2; }

# 1. System libraries for headless OpenGL (pyrender on OSMesa) and for open3d (libusb). Without the GL
#    ones rendering falls back to the pure-numpy renderer, so a failure here is a warning, not an error;
#    without libusb `import open3d` fails (point-cloud checks against open3d, and its test, need it).
need_apt=()
for pkg in libosmesa6 libgl1 libxrender1 libusb-1.0-0; do  # libusb: open3d's wheel links it
  dpkg -s "$pkg" >/dev/null 2>&1 || need_apt+=("$pkg")
done
if ((${#need_apt[@]})); then
  if [[ $(id -u) == 0 ]] && command -v apt-get >/dev/null; then
    log "installing ${need_apt[*]}"
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need_apt[@]}"; } >/dev/null 2>&1 \
      || log "warning: could not install ${need_apt[*]}; images will use the numpy renderer, open3d may not import"
  else
    log "warning: ${need_apt[*]} missing and not root; images will use the numpy renderer"
  fi
fi

# 2. Python 3.11 to 3.13 (Taichi 1.7.4 supports those).
PY=${PYTHON:-}
if [[ -z $PY ]]; then
  for c in python3.11 python3.12 python3.13 python3; do
    if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 13))'; then
      PY=$c; break
    fi
  done
fi
[[ -n $PY ]] || { echo "setup: need Python 3.11, 3.12 or 3.13 (set PYTHON=...)" >&2; exit 1; }

if [[ ! -x .venv/bin/python ]]; then
  log "creating .venv with $PY"
  "$PY" -m venv .venv
fi

# 3. Pinned packages, installed again only when pyproject.toml or this script changed.
stamp=.venv/.claysculpt-setup
want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
if [[ "$(cat "$stamp" 2>/dev/null)" != "$want" ]]; then
  log "installing packages (first time: a few minutes; torch is large)"
  .venv/bin/python -m pip install -q --upgrade pip >/dev/null
  .venv/bin/python -m pip install -q -e ".[dev]"
  # pyrender pins PyOpenGL 3.1.0, which cannot use OSMesa; install it without its pins.
  .venv/bin/python -m pip install -q --no-deps pyrender==0.1.45
  echo "$want" >"$stamp"
fi
log "ready: .venv/bin/sculpt"
