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
# BenchMARL pins torchrl < 0.12, so its adapter's tests run again in its own environment
# (the main suite skips them); only for the whole suite, not for a chosen test file.
if [ "$#" -eq 0 ]; then
  echo "[test] pytest tests/test_benchmarl.py in BenchMARL's environment"
  (source "$ROOT/scripts/setup_benchmarl.sh" && "$FLOCK_PY" -m pytest tests/test_benchmarl.py)
fi
