"""flock_mj: flocking and navigation of UAVs in procedurally generated MuJoCo cities.

The environment API loads on first use (PEP 562), so that importing the package, or one of its
submodules such as `flock_mj.viz.gl`, does not import MuJoCo and dm_control before a script has
chosen its GL backend.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from flock_mj.errors import (
    ActionError,
    CheckpointError,
    ConfigError,
    FlockError,
    WorldError,
)

if TYPE_CHECKING:
    from flock_mj.env.suite import ALL_TASKS, FlockEnvironment, load
    from flock_mj.env.vector import FlockVectorEnv, load_vector
    from flock_mj.policy_api import Policy

_LAZY = {"ALL_TASKS": "flock_mj.env.suite", "FlockEnvironment": "flock_mj.env.suite",
         "load": "flock_mj.env.suite", "FlockVectorEnv": "flock_mj.env.vector",
         "load_vector": "flock_mj.env.vector"}

__all__ = [
    "ALL_TASKS",
    "ActionError",
    "CheckpointError",
    "ConfigError",
    "FlockEnvironment",
    "FlockError",
    "FlockVectorEnv",
    "WorldError",
    "load",
    "load_policy",
    "load_vector",
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'flock_mj' has no attribute {name!r}")


def load_policy(spec: str, **kwargs: Any) -> Policy:
    """Loads a policy by name or checkpoint path; see `flock_mj.policies.load_policy`."""
    from flock_mj.policies import load_policy as _load

    return _load(spec, **kwargs)
