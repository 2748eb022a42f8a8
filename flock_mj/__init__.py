"""flock_mj: flocking and navigation of UAVs in procedurally generated MuJoCo cities."""

from collections.abc import Callable, Mapping
from typing import Any

from flock_mj.env.suite import ALL_TASKS, FlockEnvironment, load
from flock_mj.env.vector import FlockVectorEnv, load_vector
from flock_mj.errors import (
    ActionError,
    CheckpointError,
    ConfigError,
    FlockError,
    WorldError,
)

__all__ = [
    "ALL_TASKS",
    "ActionError",
    "CheckpointError",
    "ConfigError",
    "FlockEnvironment",
    "FlockVectorEnv",
    "FlockError",
    "WorldError",
    "load",
    "load_vector",
    "load_policy",
]


def load_policy(spec: str, **kwargs: Any) -> Callable[[Mapping[str, Any]], Any]:
    """Loads a policy by name or checkpoint path; see `flock_mj.policies.load_policy`."""
    from flock_mj.policies import load_policy as _load

    return _load(spec, **kwargs)
