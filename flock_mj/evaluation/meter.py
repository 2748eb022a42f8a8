"""Episode metrics, accumulated one step at a time for B flocks at once: `BatchMeter` keeps every
running sum as a (B, ...) array and updates the flocks a step names in one compiled call;
`EpisodeMeter` is one flock's (B = 1), with an optional recording.

Both paths of evaluation (one environment per episode, and the vector environment) measure with
the same arithmetic: a flock's sums take the same operations in the same order whatever the
other rows of the batch, so their results are equal, episode for episode.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flock_mj.env import rewards
from flock_mj.env.task import Outcome
from flock_mj.evaluation import meter_kernels
from flock_mj.policy_api import Observation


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
    """Fraction of steps with >= 2 flying UAVs whose proximity graph is connected; its radius is
    eq. (3)'s too_far distance of the task (`RewardConfig.too_far`, 50 m by default)."""
    mean_return: float
    """Undiscounted return per UAV, averaged over UAVs."""
    term_returns: dict[str, float]
    """Each reward term summed over the episode, averaged over UAVs."""
    steer_change: float = float("nan")
    """Control smoothness: mean |change of steering| between consecutive steps, rad, over the
    UAVs flying in both (the steering a step applied is its heading change)."""
    speed_change: float = float("nan")
    """Mean |change of speed| per step, m/s, over the UAVs flying before and after it."""


Rows = np.ndarray
"""(B,) bool: the flocks an update applies to."""


class BatchMeter:
    """Running metrics of `num_envs` flocks of `num_uavs` UAVs, each flock's episode on its own.

    `start(b)` begins flock b's episode; `observe(obs, rows)` adds the flock state of the reset
    (or any observation that opens an episode); `step(obs, reward, totals, rows)` adds a step;
    `result(b, ...)` reads flock b's metrics. Observations carry the leading (B,) axis.

    Args:
        num_envs: B.
        num_uavs: K.
        cohesion_radius: the proximity-graph radius of the cohesion metric, metres.
    """

    def __init__(self, num_envs: int, num_uavs: int, cohesion_radius: float):
        b, k = num_envs, num_uavs
        self.num_envs, self.num_uavs, self.cohesion_radius = b, k, cohesion_radius
        self.nn_sum = np.zeros(b)
        self.nn_count = np.zeros(b, np.int64)
        self.connected = np.zeros(b, np.int64)
        self.multi = np.zeros(b, np.int64)
        """Observations with >= 2 flying UAVs (cohesion's denominator)."""
        self.terms = np.zeros((b, len(rewards.TERMS)))
        self.returns = np.zeros((b, k))
        self.smooth = np.zeros((b, 4))
        """Sum |d steer|, its count, sum |d speed|, its count."""
        self.has_last = np.zeros(b, bool)
        self.last_heading = np.zeros((b, k))
        self.last_speed = np.zeros((b, k))
        self.last_steer = np.full((b, k), np.nan)
        self.last_active = np.zeros((b, k), bool)
        self._stack, self._reached = np.zeros(k, np.int64), np.zeros(k, bool)
        """Scratch of the connectivity search."""

    def start(self, b: int) -> None:
        """Clears flock b's sums: its next observation opens a new episode."""
        for array in (self.nn_sum, self.nn_count, self.connected, self.multi, self.terms,
                      self.returns, self.smooth, self.has_last):
            array[b] = 0

    def observe(self, obs: Observation, rows: Rows) -> None:
        """Adds the flock state of `obs` for the flocks in `rows` (`meter_kernels.observe`:
        the steering and speed changes of the UAVs still flying, and with two or more flying,
        their nearest-neighbour distances and whether their proximity graph is connected)."""
        index = np.flatnonzero(rows)
        if not len(index):
            return
        meter_kernels.observe(
            index, obs["active"], obs["heading"], obs["speed"], obs["position"],
            float(self.cohesion_radius), self.nn_sum, self.nn_count, self.connected, self.multi,
            self.smooth, self.has_last, self.last_heading, self.last_speed, self.last_steer,
            self.last_active, self._stack, self._reached)

    def step(self, obs: Observation, reward: np.ndarray, term_totals: np.ndarray, rows: Rows
             ) -> None:
        """Adds one step of the flocks in `rows`: the observation after it, (B, K) rewards and
        (B, terms) per-term totals over UAVs."""
        self.returns[rows] += reward[rows]
        self.terms[rows] += term_totals[rows]
        self.observe(obs, rows)

    def result(self, b: int, outcome: Outcome, steps: int, seed: int = -1) -> EpisodeResult:
        """Flock b's episode metrics, given its final outcome and step count."""
        k = self.num_uavs
        arrival = outcome.finish_step[outcome.arrived]
        nan = float("nan")
        smooth = self.smooth[b]
        nn_count, multi = int(self.nn_count[b]), int(self.multi[b])
        return EpisodeResult(
            seed=seed, num_uavs=k, success=outcome.success, arrived=int(outcome.arrived.sum()),
            crashed=int(outcome.crashed.sum()), collided=int(outcome.collided.sum()),
            steps=int(steps), mean_arrival_time=float(arrival.mean()) if len(arrival) else nan,
            mean_nn_distance=float(self.nn_sum[b]) / nn_count if nn_count else nan,
            cohesion=int(self.connected[b]) / multi if multi else nan,
            mean_return=float(self.returns[b].mean()),
            term_returns={n: float(v / k)
                          for n, v in zip(rewards.TERMS, self.terms[b], strict=True)},
            steer_change=float(smooth[0] / smooth[1]) if smooth[1] else nan,
            speed_change=float(smooth[2] / smooth[3]) if smooth[3] else nan,
        )


_ONE = np.ones(1, bool)


class EpisodeMeter:
    """One flock's `BatchMeter` (B = 1) on unbatched observations, optionally keeping every
    step's positions, headings, speeds, activity and rewards for a recording.

    Args:
        num_uavs: K.
        cohesion_radius: the proximity-graph radius of the cohesion metric, metres.
        record: keep every step.
    """

    def __init__(self, num_uavs: int, cohesion_radius: float, record: bool = False):
        self.num_uavs, self.record = num_uavs, record
        self.batch = BatchMeter(1, num_uavs, cohesion_radius)
        self.frames: list[tuple[np.ndarray, ...]] = []
        self.step_rewards: list[np.ndarray] = []

    def observe(self, obs: Observation) -> None:
        """Adds the flock state of one observation (the reset's or a step's)."""
        if self.record:
            self.frames.append((obs["position"], obs["heading"], obs["speed"],
                                obs["active"] > 0.5))
        self.batch.observe({key: np.asarray(obs[key])[None]
                            for key in ("active", "heading", "speed", "position")}, _ONE)

    def step(self, obs: Observation, reward: np.ndarray, term_totals: np.ndarray) -> None:
        """Adds one step: its observation, (K,) rewards and per-term totals over UAVs."""
        self.batch.returns[0] += reward
        self.batch.terms[0] += term_totals
        if self.record:
            self.step_rewards.append(np.asarray(reward))
        self.observe(obs)

    def result(self, outcome: Outcome, steps: int, seed: int = -1) -> EpisodeResult:
        """The episode's metrics, given its final outcome and step count."""
        return self.batch.result(0, outcome, steps, seed)
