"""Run one episode of any policy, returning its metrics (`meter`) and, optionally, a recording
of every step. `Policy` is the contract of `flock_mj.policy_api`, named here for the callers of
`run_episode`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flock_mj.agent.files import atomic_file
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.task import Outcome
from flock_mj.errors import ConfigError
from flock_mj.evaluation.meter import EpisodeMeter, EpisodeResult
from flock_mj.policy_api import Policy

__all__ = ["EpisodeMeter", "EpisodeResult", "Policy", "Recording", "run_episode"]


@dataclasses.dataclass
class Recording:
    """Every step of one episode: index 0 is the reset. Saved as .npz with these field names.

    positions (T+1, K, 2) m, headings (T+1, K) rad, speeds (T+1, K) m/s, active (T+1, K) bool,
    rewards (T, K), buildings (N, 4) x, y, radius, height, target (2,); the outcome per UAV at
    the end: arrived, crashed, collided (K,) bool and finish_step (K,) int (the step at which it
    arrived or crashed, so index finish_step of the arrays is where it finished; -1: still
    flying); and scalars arrival_radius, altitude, seed, protocol.
    """

    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    active: np.ndarray
    rewards: np.ndarray
    buildings: np.ndarray
    target: np.ndarray
    arrived: np.ndarray
    crashed: np.ndarray
    collided: np.ndarray
    finish_step: np.ndarray
    arrival_radius: float
    altitude: float
    seed: int
    protocol: str

    def save(self, path: str | Path) -> None:
        """Writes every field to a compressed .npz at `path` (".npz" appended if it lacks it,
        as numpy does), atomically (`agent.files.atomic_file`)."""
        arrays: dict[str, Any] = {f.name: np.asarray(getattr(self, f.name))
                                  for f in dataclasses.fields(self)}
        path = Path(path)
        if not path.name.endswith(".npz"):
            path = path.with_name(path.name + ".npz")
        with atomic_file(path, "wb") as f:
            np.savez_compressed(f, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Recording:
        """Reads a recording written by `save`.

        Raises:
            ConfigError: the file lacks fields (written by an older flock_mj: record it again).
        """
        with np.load(path, allow_pickle=False) as z:
            missing = [f.name for f in dataclasses.fields(cls) if f.name not in z.files]
            if missing:
                raise ConfigError(f"recording {path} has no field(s) {missing}; it was written "
                                  "by an older flock_mj: record the episode again")
            values = {f.name: z[f.name] for f in dataclasses.fields(cls)}
        for name in ("arrival_radius", "altitude"):
            values[name] = float(values[name])
        values["seed"] = int(values["seed"])
        values["protocol"] = str(values["protocol"])
        return cls(**values)


def _recording(meter: EpisodeMeter, env: FlockEnvironment, outcome: Outcome, seed: int
               ) -> Recording:
    """The steps `meter` recorded (`record=True`) with `env`'s city and `outcome`."""
    pos, head, speed, act = (np.stack(x) for x in zip(*meter.frames, strict=True))
    config = env.task.config
    return Recording(
        pos, head, speed, act, np.array(meter.step_rewards).reshape(-1, meter.num_uavs),
        env.physics.buildings(), env.physics.target_position(),
        outcome.arrived.copy(), outcome.crashed.copy(), outcome.collided.copy(),
        outcome.finish_step.copy(), config.arrival_radius, config.uav.altitude, seed,
        config.protocol)


def run_episode(
    env: FlockEnvironment, policy: Policy, seed: int = -1, record: bool = False,
    on_step: Callable[[FlockEnvironment], None] | None = None,
) -> tuple[EpisodeResult, Recording | None]:
    """Runs one episode from reset to its last step.

    Args:
        env: a flock_mj environment (its task's random state decides the city).
        policy: maps observations to actions (only called here: any capabilities do).
        seed: reported in the result and the recording only.
        record: also return a `Recording`.
        on_step: called after reset and after every step (rendering hooks in here).

    Returns:
        The episode's metrics, and its recording (None unless `record`).
    """
    ts = env.reset()
    task = env.task
    meter = EpisodeMeter(task.config.num_uavs, task.config.reward.too_far, record)
    meter.observe(ts.observation)
    if on_step is not None:
        on_step(env)
    while not ts.last():
        ts = env.step(policy(ts.observation))
        meter.step(ts.observation, ts.reward, task.reward_term_totals())
        if on_step is not None:
            on_step(env)
    outcome = task.outcome()
    result = meter.result(outcome, task.step_count, seed)
    return result, _recording(meter, env, outcome, seed) if record else None
