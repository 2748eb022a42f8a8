"""B flock environments stepped together: one compiled call per thread steps its share of the
B flocks, eq. (1), MuJoCo's ray casting and the task's state and reward, on a thread pool (the
kernels and MuJoCo release the GIL).

Environment b is exactly `flock_mj.load(task_name, {**task_kwargs, "random": seed + b})`: its
task writes into slice b of shared arrays, so resets run the single environment's own code, and
each stage of a step runs the single environment's own function on its buffers, only batched:
`actions.validated`, then `kernels.advance`, the ray kernel of `physics.sense_step`
(`rays.sense_step`) and `kernels.settle`, flock after flock in one compiled call per thread
(`kernels.step_batch`; where a flock senses with MuJoCo's sensors, `advance_batch`, each
flock's `sense_step` on the threads and `settle_batch`), and `task.observation`.
A step can leave some environments out (`step(actions, active=...)`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import dm_env
import numba
import numpy as np
from numba.typed import List

from flock_mj.config import check_seed
from flock_mj.env import kernels, suite
from flock_mj.env import physics as flock_physics
from flock_mj.env.actions import Limits, validated
from flock_mj.env.buffers import StepBuffers
from flock_mj.env.columns import ACTION_WIDTH
from flock_mj.env.task import observation
from flock_mj.errors import ConfigError, StateError


class VectorTimeStep(NamedTuple):
    """A batch of dm_env time steps. Rows of environments that start a new episode at this call
    read step type FIRST, reward 0 and discount 1."""

    step_type: np.ndarray
    """(B,) int8 dm_env.StepType values."""
    reward: np.ndarray | None
    """(B, K) per-UAV rewards; None at `reset()`."""
    discount: np.ndarray | None
    """(B,) 0 where the episode terminated, else 1; None at `reset()`."""
    observation: dict[str, np.ndarray]
    """The single environment's observation keys with a leading (B,) axis."""

    def first(self) -> np.ndarray:
        return self.step_type == dm_env.StepType.FIRST

    def last(self) -> np.ndarray:
        return self.step_type == dm_env.StepType.LAST


class FlockVectorEnv:
    """`num_envs` environments of one task, dm_env style, with (B, K, 2) actions."""

    def __init__(self, task_name: str, num_envs: int, task_kwargs: Mapping[str, Any] | None = None,
                 environment_kwargs: Mapping[str, Any] | None = None, threads: int = 2):
        """Args:
            task_name: one of `flock_mj.ALL_TASKS`.
            num_envs: B >= 1.
            task_kwargs: as for `flock_mj.load`; "random" must be an int seed s (default 0):
                environment b draws its cities from seed s + b.
            environment_kwargs: as for `flock_mj.load`.
            threads: stepping threads (1: step in the calling thread; each thread steps a
                share of the flocks, MuJoCo sensing included).

        Raises:
            ConfigError (a ValueError): bad num_envs, seed or threads, and whatever `load` rejects.
        """
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) \
                or num_envs < 1:
            raise ConfigError(f"num_envs = {num_envs!r}; allowed: an int >= 1")
        if isinstance(threads, bool) or not isinstance(threads, int | np.integer) or threads < 1:
            raise ConfigError(f"threads = {threads!r}; allowed: an int >= 1")
        kwargs = dict(task_kwargs or {})
        seed = kwargs.pop("random", 0)
        if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
            raise ConfigError(f"random = {seed!r}; allowed: an int seed >= 0 (environment b "
                              "uses seed + b)")
        first = suite.build(task_name, {**kwargs, "random": int(seed)}, environment_kwargs)
        config = first.task.config
        self.config = config
        self.num_envs = b = int(num_envs)
        self.num_uavs = k = config.num_uavs
        self._buf = StepBuffers.allocate((b,), k, config.state_size,
                                         config.uav.num_rangefinders, config.num_neighbours)
        self.envs = [suite.build(task_name, {**kwargs, "random": int(seed) + i},
                                 environment_kwargs, buffers=self._buf.select(i))
                     for i in range(b)]
        self._limit = first.step_limit
        del first
        physics = [env.physics for env in self.envs]
        self._flights = _typed([p.kernel_buffers for p in physics])
        self._steps = _typed([env.task.kernel_buffers for env in self.envs])
        self._walls = _typed([p.episode.walls for p in physics])
        self._goals = _typed([p.episode.target for p in physics])
        self._physics = physics
        self._sensors = [p.sense_step for p in physics]
        arguments = [p.ray_arguments for p in physics]
        self._ray_arguments = (None if any(a is None for a in arguments)
                               else _typed(arguments))
        """Every flock's ray-kernel arguments (`kernels.step_batch`), or None: some flock
        senses with the sensors."""
        self._on_rays = (-1, False)
        """(`physics.sensing_switches()` when read, whether every flock senses with rays)."""
        self._timesteps = np.array([p.model.ptr.opt.timestep for p in physics], np.float64)
        """Each flock's control step, which `kernels.step_batch` counts in its d.time; read once,
        like the ray arguments: a flock's physics is never replaced, and its timestep is the
        task's."""
        self._flight_params = physics[0].kernel_params
        self._sense_params, self._reward_params = self.envs[0].task.kernel_params
        self._limits = Limits.of(config.uav)
        self._targets = np.zeros((b, 2))
        self._gathered = (np.empty((b, k, 2)), np.empty((b, k)), np.empty((b, k)))
        """Scratch (B, K, 2) positions, (B, K) headings and speeds for the observation."""
        self._pending = np.ones(b, bool)
        self._step_type = np.full(b, dm_env.StepType.LAST, np.int8)
        """The step type each environment showed last (an inactive row repeats its own)."""
        chunks = np.array_split(np.arange(b), min(threads, b))
        self._chunks = [c for c in chunks if len(c)]
        self._pool = (ThreadPoolExecutor(len(self._chunks) - 1) if len(self._chunks) > 1
                      else None)
        """The threads beside the calling one, which steps the first chunk itself."""
        self._closed = False

    # ------------------------------------------------------------------------------------------
    def reset(self) -> VectorTimeStep:
        """Starts a new episode in every environment.

        Raises:
            StateError (a ValueError): the environment was closed.
        """
        self._check_open("reset")
        for i in range(self.num_envs):
            self._reset_one(i)
        step_type = np.full(self.num_envs, dm_env.StepType.FIRST, np.int8)
        return VectorTimeStep(step_type, None, None, self._observation())

    def step(self, actions: np.ndarray, active: np.ndarray | None = None) -> VectorTimeStep:
        """Steps every environment; one whose episode ended at the previous call starts its next
        episode instead (its row of `actions` is ignored), as dm_env does.

        Args:
            actions: (B, K, 2) steering (rad) and throttle, clipped like the single env's
                (`flock_mj.env.actions.validated`).
            active: (B,) bool, the environments to step (None: all). The others are left as
                they are: not stepped, not sensed, and not restarted if their episode ended
                (the next call that makes them active does). Their rows of `actions` are
                ignored and their rows of the time step repeat their last step type, with
                reward 0, discount 1 and their observation unchanged. Evaluation passes the
                flocks that still have an episode to fly, so that idle flocks cost nothing.

        Raises:
            ActionError (a ValueError): wrong shape, not numeric, or not finite (names the env).
            ConfigError (a ValueError): `active` is not a (B,) bool array.
            StateError (a ValueError): the environment was closed.
        """
        self._check_open("step")
        controls = validated(actions, (self.num_envs, self.num_uavs, ACTION_WIDTH), self._limits,
                             "actions")
        stepped = self._active(active)
        restart = self._pending & stepped
        for i in np.flatnonzero(restart):
            self._reset_one(int(i))
        running = stepped & ~restart
        if self._ray_arguments is not None and self._all_on_rays():
            self._step_compiled(controls, running)
        else:
            kernels.advance_batch(self._flights, controls, self._walls, self._goals, running,
                                  self._flight_params)
            self._sense(running)
            kernels.settle_batch(self._flights, self._goals, self._steps, running,
                                 self._sense_params, self._reward_params)
        record = self._buf.record
        step_type = np.empty(self.num_envs, np.int8)
        reward, discount = np.empty((self.num_envs, self.num_uavs)), np.empty(self.num_envs)
        _time_steps(record.active, record.steps, self._limit, self._buf.scored.reward, stepped,
                    restart, self._pending, self._step_type, step_type, reward, discount)
        return VectorTimeStep(step_type, reward, discount, self._observation())

    def close(self) -> None:
        """Stops the stepping threads; later `step`, `reset` and `restart` calls raise
        StateError. Closing again does nothing."""
        self._closed = True
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # ------------------------------------------------------------------------------------------
    def action_spec(self) -> Any:
        """The single environment's (K, 2) action spec; actions carry a leading (B,) axis."""
        return self.envs[0].action_spec()

    def observation_spec(self) -> dict[str, Any]:
        """The single environment's observation specs; observations carry a leading (B,)."""
        return self.envs[0].observation_spec()

    def restart(self, index: int, seed: int | None = None) -> None:
        """Starts environment `index`'s next episode now (with the cities of `seed`, as
        `load(..., {"random": seed})` would draw them, if given); `observation()` shows it.

        Raises:
            StateError (a ValueError): the environment was closed.
            ConfigError (a ValueError): `seed` is not an int in [0, 2**32 - 1].
        """
        self._check_open("restart")
        seed = check_seed("seed", seed, allow_state=False)
        if seed is not None:
            self.envs[index].task.random.seed(seed)
        self._reset_one(index)

    def observation(self) -> dict[str, np.ndarray]:
        """Every environment's current observation, (B, ...) arrays."""
        return self._observation()

    def reward_term_totals(self) -> np.ndarray:
        """(B, 6) each reward term of the last step summed over each flock's UAVs."""
        return self._buf.scored.terms.sum(axis=2)

    def outcomes(self) -> list[Any]:
        """Each environment's `Navigate.outcome()` so far in its episode."""
        return [env.task.outcome() for env in self.envs]

    # ------------------------------------------------------------------------------------------
    def _check_open(self, call: str) -> None:
        if self._closed:
            raise StateError(f"{call}() on a closed FlockVectorEnv: close() stopped its stepping "
                             "threads; build a new one with flock_mj.load_vector(...)")

    def _active(self, active: np.ndarray | None) -> np.ndarray:
        if active is None:
            return np.ones(self.num_envs, bool)
        mask = np.asarray(active)
        if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
            raise ConfigError(f"active has dtype {mask.dtype} and shape {mask.shape}; allowed: "
                              f"a bool array of shape ({self.num_envs},)")
        return mask

    def _reset_one(self, i: int) -> None:
        env = self.envs[i]
        env.reset()
        episode = env.physics.episode
        _put(self._walls, i, episode.walls)
        _put(self._goals, i, episode.target)
        self._targets[i] = episode.target
        self._pending[i] = False
        self._step_type[i] = dm_env.StepType.FIRST

    def _step_compiled(self, controls: np.ndarray, running: np.ndarray) -> None:
        """The running flocks' whole step (`kernels.step_batch`), one compiled call per chunk
        of flocks, the chunks on the threads: the same kernels on the same arguments as each
        flock's own step, without a Python call per flock."""
        args = (self._flights, controls, self._walls, self._goals, self._flight_params,
                self._ray_arguments, self._timesteps, self._steps, self._sense_params,
                self._reward_params)
        flocks = [c[running[c]] for c in self._chunks]
        if self._pool is None:
            kernels.step_batch(flocks[0], *args)
            return
        futures = [self._pool.submit(kernels.step_batch, c, *args) for c in flocks[1:]]
        try:
            kernels.step_batch(flocks[0], *args)  # the calling thread steps the first chunk
        finally:
            for f in futures:
                f.result()

    def _sense(self, running: np.ndarray) -> None:
        """The running flocks' sensing, where some flock senses with MuJoCo's sensors."""
        if self._pool is None:
            _sense_all(self._sensors, self._chunks[0], running)
            return
        futures = [self._pool.submit(_sense_all, self._sensors, c, running)
                   for c in self._chunks[1:]]
        try:
            _sense_all(self._sensors, self._chunks[0], running)
        finally:
            for f in futures:
                f.result()

    def _all_on_rays(self) -> bool:
        """Whether every flock senses with the rays, read again only after a switch."""
        switches = flock_physics.sensing_switches()
        if self._on_rays[0] != switches:
            self._on_rays = (switches, all(p.sensing == "rays" for p in self._physics))
        return self._on_rays[1]

    def _observation(self) -> dict[str, np.ndarray]:
        position, heading, speed = self._gathered
        kernels.gather_batch(self._flights, position, heading, speed)
        return observation(self._buf, position, heading, speed, self._targets)


def _typed(items: list[Any]) -> Any:
    """A numba typed list of `items` (arrays, or `plain` records), built by the cached
    functions below: `List.append` called from Python compiles on every process start (1-2.5 s
    per item type, some 4 s per evaluation worker); compiled once and cached, the same list
    takes some 30 ms to build in a new process."""
    out = _list_of(items[0])
    for item in items[1:]:
        _append(out, item)
    return out


@numba.njit(cache=True)
def _list_of(item):  # pragma: no cover - compiled
    out = List()
    out.append(item)
    return out


@numba.njit(cache=True)
def _append(items, item):  # pragma: no cover - compiled
    items.append(item)


@numba.njit(cache=True)
def _put(items, i, item):  # pragma: no cover - compiled
    """`items[i] = item`, compiled (see `_typed`)."""
    items[i] = item


_FIRST, _MID, _LAST = (int(t) for t in (dm_env.StepType.FIRST, dm_env.StepType.MID,
                                        dm_env.StepType.LAST))
"""dm_env's step types as the compiled `_time_steps` writes them."""


@numba.njit(cache=True)
def _time_steps(active, steps, limit, scored, stepped, restart, pending, last, step_type, reward,
                discount):  # pragma: no cover - compiled
    """The time step of each environment b after `step`: FIRST (reward 0, discount 1) where it
    restarted; where it ran, LAST if its episode ended (terminated: no UAV flies, discount 0;
    or truncated: `limit` steps) else MID, with its (K,) `scored` rewards; where it was not
    stepped, its `last` step type, reward 0 and discount 1. Writes `step_type`, `reward`,
    `discount`, and updates `pending` (its episode ended: the next step restarts it) and
    `last` in place."""
    for b in range(stepped.shape[0]):
        reward[b, :] = 0.0
        discount[b] = 1.0
        if not stepped[b]:
            step_type[b] = last[b]
            continue
        if restart[b]:
            step_type[b] = _FIRST
            pending[b] = False
        else:
            terminated = not active[b].any()
            truncated = not terminated and steps[b, 0] >= limit
            pending[b] = terminated or truncated
            step_type[b] = _LAST if pending[b] else _MID
            reward[b, :] = scored[b]
            if terminated:
                discount[b] = 0.0
        last[b] = step_type[b]


def _sense_all(sensors: list[Callable[[], None]], chunk: np.ndarray, running: np.ndarray
               ) -> None:
    """Senses the running environments of one chunk (each flock's `FlockPhysics.sense_step`,
    which releases the GIL)."""
    for i in chunk:
        if running[i]:
            sensors[i]()


def load_vector(task_name: str, num_envs: int, task_kwargs: Mapping[str, Any] | None = None,
                environment_kwargs: Mapping[str, Any] | None = None, threads: int = 2
                ) -> FlockVectorEnv:
    """`num_envs` environments of `task_name` stepped together; see `FlockVectorEnv`."""
    return FlockVectorEnv(task_name, num_envs, task_kwargs, environment_kwargs, threads)


__all__ = ["FlockVectorEnv", "VectorTimeStep", "load_vector"]
