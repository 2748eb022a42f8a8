#!/usr/bin/env bash
# The test command: set up the virtual environment, then lint, type-check and run the test suite.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export FLOCK_EXTRAS="${FLOCK_EXTRAS:-dev,all}"
source "$ROOT/scripts/setup.sh"
cd "$ROOT"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
echo "[test] ruff"; "$FLOCK_PY" -m ruff check flock_mj tests scripts
echo "[test] mypy"; "$FLOCK_PY" -m mypy
echo "[test] pytest"; "$FLOCK_PY" -m pytest "$@"
