#!/usr/bin/env bash
# Shared set-up for test.sh and demo.sh: a virtual environment with flock_mj installed (editable).
# Idempotent: a second run only checks what is there. Override the location with FLOCK_VENV.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${FLOCK_VENV:-$ROOT/.venv}"
PYTHON_BIN="${PYTHON:-python3}"
# Headless by default: dm_control picks its GL backend at import (scripts may choose another).
export MUJOCO_GL="${MUJOCO_GL:-egl}"
# Extras to install: the demo needs none; scripts/test.sh asks for all, so adapter tests run.
EXTRAS="${FLOCK_EXTRAS:-dev}"
MARKER="$VENV/.flock_mj_installed_${EXTRAS//,/_}"

if [ ! -x "$VENV/bin/python" ]; then
  echo "[setup] creating $VENV"
  "$PYTHON_BIN" -m venv "$VENV"
fi
PY="$VENV/bin/python"
pip_quiet() { "$PY" -m pip install --disable-pip-version-check -q "$@" 2>&1 | grep -v "^WARNING: Location" || true; }

if ! "$PY" -c "import torch" 2>/dev/null; then
  echo "[setup] installing torch (CPU build)"
  # Pinned first: on this machine kind torch 2.13.0 is a CPU build on local disk, while an
  # unpinned torch (asked for directly or by a dependency) pulls a multi-GB CUDA build.
  pip_quiet "torch==2.13.0" || pip_quiet torch --index-url https://download.pytorch.org/whl/cpu
fi
if ! "$PY" -c "import flock_mj, pytest, ruff" 2>/dev/null \
    || [ ! -e "$MARKER" ] || [ "$ROOT/pyproject.toml" -nt "$MARKER" ]; then
  echo "[setup] installing flock_mj[$EXTRAS] and its dependencies"
  pip_quiet -e "$ROOT[$EXTRAS]"
  touch "$MARKER"
fi
"$PY" -c "import flock_mj, torch" || { echo "[setup] flock_mj failed to install" >&2; exit 1; }

# OSMesa (software GL) lets the rendering tests exercise both offscreen backends. Optional:
# without it those tests skip with the reason; EGL is enough for videos.
if ! ldconfig -p 2>/dev/null | grep -q libOSMesa; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "[setup] installing libosmesa6 for the OSMesa backend"
    (apt-get install -y -q libosmesa6 >/dev/null 2>&1 \
      || (apt-get update -q >/dev/null 2>&1 && apt-get install -y -q libosmesa6 >/dev/null 2>&1)) \
      || echo "[setup] could not install libosmesa6; OSMesa tests will be skipped"
  else
    echo "[setup] libosmesa6 not installed (needs: apt-get install libosmesa6); OSMesa tests will skip"
  fi
fi
export FLOCK_PY="$PY"
