"""Test-wide settings that must come before MuJoCo is imported."""

from __future__ import annotations

import os

# scripts/test.sh exports this; a bare `pytest` gets the same headless backend rather than
# MuJoCo's default (GLFW, which needs a display).
os.environ.setdefault("MUJOCO_GL", "egl")
