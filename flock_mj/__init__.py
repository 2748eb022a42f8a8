"""flock_mj: flocking and navigation of UAVs in procedurally generated MuJoCo cities."""

import os
from collections.abc import Callable, Mapping
from typing import Any

# dm_control picks its GL backend when first imported; with no display, its default (GLFW) only
# warns. Offscreen EGL is the right default for a headless simulator; MUJOCO_GL, when set, wins.
os.environ.setdefault("MUJOCO_GL", "egl")

from flock_mj.errors import (
    ActionError,
    CheckpointError,
    ConfigError,
    FlockError,
    WorldError,
)
from flock_mj.suite import ALL_TASKS, FlockEnvironment, load

__all__ = [
    "ALL_TASKS",
    "ActionError",
    "CheckpointError",
    "ConfigError",
    "FlockEnvironment",
    "FlockError",
    "WorldError",
    "load",
    "load_policy",
]


def load_policy(spec: str, **kwargs: Any) -> Callable[[Mapping[str, Any]], Any]:
    """Loads a policy by name or checkpoint path; see `flock_mj.policies.load_policy`."""
    from flock_mj.policies import load_policy as _load

    return _load(spec, **kwargs)
