"""dm_control suite-style registry: `load(task_name, task_kwargs, environment_kwargs)`."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
from dm_control.rl import control
from dm_env import specs

from flock_mj.config import check_range, field_names, from_mapping
from flock_mj.env.physics import FlockPhysics
from flock_mj.env.task import Navigate, TaskConfig
from flock_mj.env.world import generate_city
from flock_mj.errors import ConfigError

TIME_LIMIT = 500
"""T = 500 steps of 1 s (§3.1)."""


class FlockEnvironment(control.Environment):
    """control.Environment with the task's per-UAV (K,) reward spec."""

    _task: Navigate
    _step_limit: float

    def reward_spec(self) -> specs.Array:
        return self._task.reward_spec()

    @property
    def task(self) -> Navigate:
        return self._task

    @property
    def step_limit(self) -> float:
        """Steps after which an episode is truncated (time_limit / control timestep)."""
        return float(self._step_limit)

    @contextlib.contextmanager
    def limited_to(self, steps: int | None) -> Iterator[None]:
        """Within the block, episodes are truncated after at most `steps` steps (None: as is)."""
        saved = self._step_limit
        if steps is not None:
            self._step_limit = min(saved, steps)
        try:
            yield
        finally:
            self._step_limit = saved


def _navigate(defaults: Mapping[str, Any]) -> Callable[..., FlockEnvironment]:
    def factory(task_kwargs: Mapping[str, Any], environment_kwargs: Mapping[str, Any]
                ) -> FlockEnvironment:
        kwargs = dict(task_kwargs)
        random = kwargs.pop("random", None)
        merged = {**defaults, **kwargs}
        if "world" in defaults and isinstance(kwargs.get("world"), Mapping):
            # A mapping refines the task's world; a WorldConfig given whole replaces it.
            merged["world"] = {**defaults["world"], **kwargs["world"]}
        config = from_mapping(TaskConfig, merged)
        task = Navigate(config, random=random)
        time_limit = environment_kwargs.get("time_limit", TIME_LIMIT)
        check_range("environment_kwargs", "time_limit", time_limit, 1.0)
        # A placeholder city for the first compile; every reset draws and compiles a new one.
        city = generate_city(config.world, config.num_uavs, config.arrival_radius,
                             np.random.RandomState(0))
        physics = FlockPhysics.from_city(city, config.uav, config.arrival_radius)
        return FlockEnvironment(physics, task, time_limit=float(time_limit))
    return factory


_OPEN_WORLD = {"num_buildings": 0, "min_start_target_distance": 400.0, "side": 800.0}

_TASKS: dict[str, Callable[..., FlockEnvironment]] = {
    "navigate": _navigate({}),
    "navigate_open": _navigate({"world": _OPEN_WORLD}),
}
ALL_TASKS: tuple[str, ...] = tuple(_TASKS)
"""Registered task names: "navigate" (the paper's city) and "navigate_open" (no buildings)."""

TASK_KWARGS = ("random", *field_names(TaskConfig))
ENVIRONMENT_KWARGS = ("time_limit",)


def load(
    task_name: str,
    task_kwargs: Mapping[str, Any] | None = None,
    environment_kwargs: Mapping[str, Any] | None = None,
) -> FlockEnvironment:
    """Loads a flock_mj environment, dm_control suite style.

    Args:
        task_name: one of `ALL_TASKS`.
        task_kwargs: "random" (seed or RandomState) and any `TaskConfig` field; nested "world",
            "uav" and "reward" may be mappings of `WorldConfig`, `UavConfig`, `RewardConfig` fields.
        environment_kwargs: "time_limit" in steps (default 500).

    Raises:
        ValueError: unknown task name or kwarg (the message lists the allowed ones), or a bad value.
    """
    if task_name not in _TASKS:
        raise ConfigError(f"unknown task {task_name!r}; allowed: {list(ALL_TASKS)}")
    task_kwargs = dict(task_kwargs or {})
    environment_kwargs = dict(environment_kwargs or {})
    for given, allowed, what in ((task_kwargs, TASK_KWARGS, "task_kwargs"),
                                 (environment_kwargs, ENVIRONMENT_KWARGS, "environment_kwargs")):
        unknown = sorted(set(given) - set(allowed))
        if unknown:
            raise ConfigError(f"unknown {what} {unknown}; allowed: {list(allowed)}")
    return _TASKS[task_name](task_kwargs, environment_kwargs)


__all__ = ["ALL_TASKS", "FlockEnvironment", "load"]
