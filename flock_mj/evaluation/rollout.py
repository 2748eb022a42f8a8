"""Run one episode of any policy, returning its metrics and, optionally, a recording of every
step.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from flock_mj.env import rewards
from flock_mj.env.suite import FlockEnvironment
from flock_mj.evaluation import metrics

Policy = Callable[[Mapping[str, np.ndarray]], np.ndarray]
"""policy(time_step.observation) -> (K, 2) action in the action spec's units."""

COHESION_RADIUS = 50.0
"""Proximity-graph radius of the cohesion metric: eq. (3)'s too_far distance."""


@dataclasses.dataclass(frozen=True)
class EpisodeResult:
    """Metrics of one episode."""

    seed: int
    num_uavs: int
    success: bool
    """Every UAV arrived, none crashed."""
    arrived: int
    crashed: int
    """UAVs that crashed (into a building or another UAV)."""
    collided: int
    """UAVs that crashed into another UAV."""
    steps: int
    mean_arrival_time: float
    """Mean step of arrival over the UAVs that arrived; nan if none did."""
    mean_nn_distance: float
    """Nearest-neighbour distance averaged over steps and flying UAVs (nan with K = 1)."""
    cohesion: float
    """Fraction of steps with >= 2 flying UAVs whose 50 m proximity graph is connected."""
    mean_return: float
    """Undiscounted return per UAV, averaged over UAVs."""
    term_returns: dict[str, float]
    """Each reward term summed over the episode, averaged over UAVs."""


@dataclasses.dataclass
class Recording:
    """Every step of one episode: index 0 is the reset. Saved as .npz with these field names.

    positions (T+1, K, 2) m, headings (T+1, K) rad, speeds (T+1, K) m/s, active (T+1, K) bool,
    rewards (T, K), buildings (N, 4) x, y, radius, height, target (2,), and scalars
    arrival_radius, altitude, seed, protocol.
    """

    positions: np.ndarray
    headings: np.ndarray
    speeds: np.ndarray
    active: np.ndarray
    rewards: np.ndarray
    buildings: np.ndarray
    target: np.ndarray
    arrival_radius: float
    altitude: float
    seed: int
    protocol: str

    def save(self, path: str | Path) -> None:
        arrays: dict[str, Any] = {f.name: np.asarray(getattr(self, f.name))
                                  for f in dataclasses.fields(self)}
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> Recording:
        with np.load(path, allow_pickle=False) as z:
            values = {f.name: z[f.name] for f in dataclasses.fields(cls)}
        for name in ("arrival_radius", "altitude"):
            values[name] = float(values[name])
        values["seed"] = int(values["seed"])
        values["protocol"] = str(values["protocol"])
        return cls(**values)


def run_episode(
    env: FlockEnvironment, policy: Policy, seed: int = -1, record: bool = False,
    on_step: Callable[[FlockEnvironment], None] | None = None,
) -> tuple[EpisodeResult, Recording | None]:
    """Runs one episode from reset to its last step.

    Args:
        env: a flock_mj environment (its task's random state decides the city).
        policy: maps observations to actions.
        seed: reported in the result and the recording only.
        record: also return a `Recording`.
        on_step: called after reset and after every step (rendering hooks in here).
    """
    ts = env.reset()
    physics, task = env.physics, env.task
    k = task.config.num_uavs
    frames: list[tuple[np.ndarray, ...]] = []
    step_rewards: list[np.ndarray] = []
    nn_sum, nn_count, connected, multi = 0.0, 0, 0, 0
    terms = np.zeros(len(rewards.TERMS))
    total = np.zeros(k)

    def note(obs: Mapping[str, np.ndarray]) -> None:
        nonlocal nn_sum, nn_count, connected, multi
        active = obs["active"] > 0.5
        if record:
            frames.append((obs["position"], obs["heading"], obs["speed"], active))
        if active.sum() >= 2:
            nn = metrics.nearest_neighbour_distances(obs["position"], active)[active]
            nn_sum += float(nn.sum())
            nn_count += len(nn)
            multi += 1
            connected += metrics.is_connected(obs["position"][active], COHESION_RADIUS)

    note(ts.observation)
    if on_step is not None:
        on_step(env)
    while not ts.last():
        ts = env.step(policy(ts.observation))
        total += ts.reward
        terms += task.reward_term_totals()
        if record:
            step_rewards.append(ts.reward)
        note(ts.observation)
        if on_step is not None:
            on_step(env)
    outcome = task.outcome()
    arrival = outcome.finish_step[outcome.arrived]
    result = EpisodeResult(
        seed=seed, num_uavs=k, success=outcome.success, arrived=int(outcome.arrived.sum()),
        crashed=int(outcome.crashed.sum()), collided=int(outcome.collided.sum()),
        steps=int(task.step_count), mean_arrival_time=float(arrival.mean()) if len(arrival)
        else float("nan"), mean_nn_distance=nn_sum / nn_count if nn_count else float("nan"),
        cohesion=connected / multi if multi else float("nan"), mean_return=float(total.mean()),
        term_returns={n: float(v / k) for n, v in zip(rewards.TERMS, terms, strict=True)},
    )
    if not record:
        return result, None
    pos, head, speed, act = (np.stack(x) for x in zip(*frames, strict=True))
    recording = Recording(pos, head, speed, act, np.array(step_rewards).reshape(-1, k),
                          physics.buildings(), physics.target_position(),
                          task.arrival_radius, task.config.uav.altitude, seed,
                          task.config.protocol)
    return result, recording
