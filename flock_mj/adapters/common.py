"""What the PettingZoo, SB3 and Gymnasium adapters share: per-UAV spaces from the environment's
specs, seeding the city, and frames for `render_mode="rgb_array"`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Protocol

import numpy as np

from flock_mj.adapters import missing_extra
from flock_mj.env.physics import FlockPhysics
from flock_mj.env.suite import FlockEnvironment, load
from flock_mj.errors import ConfigError

try:
    from gymnasium import spaces
except ImportError as e:
    raise missing_extra("gymnasium", "flock_mj.adapters") from e

RENDER_MODES = ("rgb_array",)
"""`render_mode` choices besides None."""
FRAME_SIZE = (480, 640)
"""(height, width) of the default renderer's frames."""


class FrameSource(Protocol):
    """What `renderer(physics)` returns: `frame()` once per step, `close()` at the end."""

    def frame(self) -> np.ndarray: ...

    def close(self) -> None: ...


RendererFactory = Callable[[FlockPhysics], FrameSource]
"""Builds a frame source for a freshly reset physics, e.g.
`functools.partial(flock_mj.viz.rendering.FlockRenderer, camera="top")`."""


def make_env(task_name: str, task_kwargs: Mapping[str, Any] | None,
             environment_kwargs: Mapping[str, Any] | None, render_mode: str | None
             ) -> FlockEnvironment:
    """`flock_mj.load(...)` after checking `render_mode` (None or one of `RENDER_MODES`)."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ConfigError(f"render_mode = {render_mode!r}; allowed: None or "
                          f"{list(RENDER_MODES)}")
    return load(task_name, task_kwargs, environment_kwargs)


def observation_space(env: FlockEnvironment) -> spaces.Box:
    """One UAV's 17-number state: a float32 Box with the bounds of the "state" spec."""
    spec = env.observation_spec()["state"]
    low = np.broadcast_to(np.asarray(spec.minimum, np.float32), spec.shape)[0]
    high = np.broadcast_to(np.asarray(spec.maximum, np.float32), spec.shape)[0]
    return spaces.Box(low.copy(), high.copy(), dtype=np.float32)


NEIGHBOUR_KEYS = ("neighbours", "neighbour_mask")
"""The large-flock observation's keys (task_kwargs num_neighbours k > 0)."""


def agent_observation_space(env: FlockEnvironment) -> spaces.Box | spaces.Dict:
    """One UAV's observation: the 17-number state Box, or with the large-flock observation
    (k = num_neighbours > 0) a Dict of "state" (17,), "neighbours" (k, 5) and
    "neighbour_mask" (k,), each with its spec's bounds."""
    state = observation_space(env)
    if not env.task.config.num_neighbours:
        return state
    specs = env.observation_spec()
    parts: dict[str, spaces.Space[Any]] = {"state": state}
    for key in NEIGHBOUR_KEYS:
        spec = specs[key]
        parts[key] = spaces.Box(float(spec.minimum), float(spec.maximum), spec.shape[1:],
                                np.float32)
    return spaces.Dict(parts)


def agent_observation(observation: Mapping[str, np.ndarray], i: int
                      ) -> np.ndarray | dict[str, np.ndarray]:
    """UAV i's row of the environment's observation, as `agent_observation_space` shapes it
    (fresh arrays: nothing is shared with the environment or with earlier calls)."""
    state = np.array(observation["state"][i], np.float32)
    if NEIGHBOUR_KEYS[0] not in observation:  # the task has no large-flock observation
        return state
    out = {"state": state}
    for key in NEIGHBOUR_KEYS:
        out[key] = np.array(observation[key][i], np.float32)
    return out


def action_space(env: FlockEnvironment) -> spaces.Box:
    """One UAV's (steering rad, throttle): a float32 Box with the action spec's bounds."""
    spec = env.action_spec()
    low = np.broadcast_to(spec.minimum, spec.shape)[0].astype(np.float32)
    high = np.broadcast_to(spec.maximum, spec.shape)[0].astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def reseed(env: FlockEnvironment, seed: int | None) -> None:
    """The next reset draws the city that `flock_mj.load(..., {"random": seed})` would."""
    if seed is not None:
        env.task.random.seed(seed)


def top_view(physics: FlockPhysics) -> FrameSource:
    """The default frame source: the videos' renderer (`flock_mj.viz.rendering.FlockRenderer`)
    with the top camera, UAV markers and trails. Imported here, when frames are first asked
    for: the one import of viz from an adapter, and a lazy one (tests/test_architecture.py)."""
    from flock_mj.viz.rendering import FlockRenderer

    return FlockRenderer(physics, camera="top", width=FRAME_SIZE[1], height=FRAME_SIZE[0])


class Frames:
    """Frames of one environment: a frame source built lazily after each reset (so that trails
    start afresh with every episode)."""

    def __init__(self, env: FlockEnvironment, renderer: RendererFactory | None):
        self._env, self._factory = env, renderer or top_view
        self._source: FrameSource | None = None

    def reset(self) -> None:
        """Call after every `env.reset()`."""
        self.close()

    def frame(self) -> np.ndarray:
        """uint8 (H, W, 3) of the environment as it is now."""
        if self._source is None:
            self._source = self._factory(self._env.physics)
        return self._source.frame()

    def close(self) -> None:
        if self._source is not None:
            self._source.close()
            self._source = None
