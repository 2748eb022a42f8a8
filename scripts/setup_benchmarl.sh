#!/usr/bin/env bash
# BenchMARL's own virtual environment (default .venv-benchmarl; override with FLOCK_VENV):
# flock_mj[dev,benchmarl] (torchrl 0.11), then benchmarl 1.5.2 without its pins, which ask for
# torchvision (image tasks only; PyPI's build does not import beside the CPU torch installed
# here). Idempotent. Sourced, it leaves the venv's python in FLOCK_PY.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export FLOCK_VENV="${FLOCK_VENV:-$ROOT/.venv-benchmarl}"
export FLOCK_EXTRAS="dev,benchmarl"
source "$ROOT/scripts/setup.sh"
if ! "$FLOCK_PY" -c "import benchmarl" 2>/dev/null; then
  echo "[setup] installing benchmarl 1.5.2 (--no-deps)"
  "$FLOCK_PY" -m pip install --disable-pip-version-check -q --no-deps "benchmarl==1.5.2" 2>&1 \
    | grep -v "^WARNING: Location" || true
fi
"$FLOCK_PY" -c "import flock_mj.adapters.benchmarl" \
  || { echo "[setup] the BenchMARL adapter failed to import" >&2; exit 1; }
