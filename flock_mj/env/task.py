"""The navigation task: the paper's 17-number state, Protocols I and II, reward (2)-(5),
arrival and crashes.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from dm_control.suite import base
from dm_env import specs

from flock_mj.config import check_choice, check_int, check_range
from flock_mj.env import kernels, rewards
from flock_mj.env.physics import FlockPhysics
from flock_mj.env.rewards import RewardConfig
from flock_mj.env.uav import UavConfig
from flock_mj.env.world import WorldConfig, generate_city
from flock_mj.errors import ActionError

PROTOCOLS = ("I", "II")
STATE_SIZE = 17
STATE_FIELDS = (
    "heading", "speed", "target_angle", "left_angle", "right_angle",
    "target_distance", "left_distance", "right_distance",
    *(f"range_{j}" for j in range(9)),
)
"""Names of the 17 state columns, the paper's (w, v, th1, th2, th3, d1, ..., d12)."""


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Everything that defines the navigation task apart from its random seed."""

    num_uavs: int = 3
    """K, the flock size; the paper trains with 3 (§3.1)."""
    protocol: str = "I"
    """"I": nearest neighbour left and right; "II": nearest neighbour only (§2.1)."""
    arrival_radius: float = 40.0
    """A UAV arrives when it comes within this of the target (the paper is silent)."""
    target_scale: float = 2000.0
    """d1 is normalised as 2 min(d1 / target_scale, 1) - 1; 2000 m spans the city's diagonal."""
    neighbour_scale: float = 100.0
    """d2, d3 are normalised as 2 min(d / neighbour_scale, 1) - 1; an empty slot reads +1."""
    world: WorldConfig = dataclasses.field(default_factory=WorldConfig)
    uav: UavConfig = dataclasses.field(default_factory=UavConfig)
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)

    def __post_init__(self) -> None:
        check_int("TaskConfig", "num_uavs", self.num_uavs, 1)
        check_choice("TaskConfig", "protocol", self.protocol, PROTOCOLS)
        for attr in ("arrival_radius", "target_scale", "neighbour_scale"):
            check_range("TaskConfig", attr, getattr(self, attr), 0.0, low_open=True)
        if self.uav.num_rangefinders != 9:
            check_int("TaskConfig", "uav.num_rangefinders", self.uav.num_rangefinders, 9, 9)


@dataclasses.dataclass(frozen=True)
class Outcome:
    """What has happened so far in the episode, per UAV."""

    arrived: np.ndarray
    """(K,) bool."""
    crashed: np.ndarray
    """(K,) bool: into a building taller than the altitude, or into another UAV."""
    collided: np.ndarray
    """(K,) bool: the crash was into another UAV."""
    finish_step: np.ndarray
    """(K,) int: the step (1-based) at which the UAV arrived or crashed; -1 while flying."""

    @property
    def success(self) -> bool:
        """Mission success: every UAV arrived and none crashed."""
        return bool(self.arrived.all())


class Navigate(base.Task):
    """Flock from the start cluster to the target through a new city each episode.

    Observations: "state" (K, 17) float32 in [-1, 1] (columns `STATE_FIELDS`); "active" (K,)
    float32, 1 while the UAV flies; and what a scripted controller may sense, in SI units:
    "position" (K, 2), "heading" (K,), "speed" (K,), "ranges" (K, 9), "target" (2,).
    A UAV that has arrived or crashed stays where it finished, is no one's neighbour, and gets
    reward 0 (every term 0) from the next step on. The episode terminates (discount 0) when no
    UAV flies; the time limit truncates it with discount 1.
    """

    def __init__(self, config: TaskConfig, random: int | np.random.RandomState | None = None):
        super().__init__(random=random)
        self.config = config
        self.arrival_radius = config.arrival_radius
        """A UAV arrives when it comes within this many metres of the target."""
        k, nr = config.num_uavs, config.uav.num_rangefinders
        self._k = k
        self._params = rewards.pack(config.reward)
        self._protocol_two = config.protocol == "II"
        self._state = np.zeros((k, STATE_SIZE), np.float32)
        self._neighbours = np.full((k, 2), -1, np.int64)
        self._neighbour_dist = np.full((k, 2), np.inf)
        self._target_dist = np.zeros(k)
        self._prev_target_dist = np.zeros(k)
        self._ranges = np.zeros((k, nr))
        self._kind = np.zeros(k, np.int8)
        self._terms = np.zeros((len(rewards.TERMS), k))
        self._reward = np.zeros(k)
        self._finish_step = np.full(k, -1)
        self._collided = np.zeros(k, bool)
        self._was_active = np.ones(k, bool)
        self._step_count = 0

    # ------------------------------------------------------------------------------------------
    # Episode
    def initialize_episode(self, physics: FlockPhysics) -> None:
        cfg = self.config
        city = generate_city(cfg.world, self._k, cfg.arrival_radius, self.random)
        physics.load_city(city, cfg.uav, cfg.arrival_radius)
        physics.set_uav_state(city.start_positions, city.start_headings,
                              np.full(self._k, cfg.world.initial_speed))
        physics.sense()
        self._pos, self._quat, self._flight, self._raw_ranges = physics.step_views()
        tall = physics.tall_buildings()
        self._walls = np.ascontiguousarray(
            np.column_stack([tall[:, 0], tall[:, 1], tall[:, 2] + cfg.uav.radius]))
        self._target = physics.target_position()
        self._finish_step[:] = -1
        self._collided[:] = False
        self._kind[:] = kernels.FLYING
        self._terms[:] = 0.0
        self._reward[:] = 0.0
        self._step_count = 0
        self._observe()

    def before_step(self, action: np.ndarray, physics: FlockPhysics) -> None:
        steer, throttle = self._validated(action)
        uav = self.config.uav
        self._was_active = self._active
        self._prev_target_dist[:] = self._target_dist
        self._step_count += 1
        finished = kernels.fly(self._pos, self._quat, self._flight, steer, throttle,
                               uav.max_speed, self._walls, self._target, self.arrival_radius,
                               uav.radius, self._kind)
        if finished:
            done = self._kind != kernels.FLYING
            self._finish_step[done] = self._step_count
            self._collided |= self._kind == kernels.HIT_UAV

    def after_step(self, physics: FlockPhysics) -> None:
        self._observe()
        rewards.compute(self._params, self._flight[:, 1], self._prev_target_dist,
                        self._target_dist, self._neighbour_dist, self._ranges, self._was_active,
                        self._kind, self._terms, self._reward)

    def get_observation(self, physics: FlockPhysics) -> dict[str, np.ndarray]:
        return {
            "state": self._state.copy(),
            "active": self._active.astype(np.float32),
            "position": self._pos[:, :2].copy(),
            "heading": self._flight[:, 0].copy(),
            "speed": self._flight[:, 1].copy(),
            "ranges": self._ranges.copy(),
            "target": self._target.copy(),
        }

    def get_reward(self, physics: FlockPhysics) -> np.ndarray:
        return self._reward.copy()

    def get_termination(self, physics: FlockPhysics) -> float | None:
        return None if self._active.any() else 0.0

    # ------------------------------------------------------------------------------------------
    # Specs and read-outs
    def action_spec(self, physics: FlockPhysics) -> specs.BoundedArray:
        uav = self.config.uav
        low = np.tile([-uav.max_steer, -uav.max_throttle], (self._k, 1))
        return specs.BoundedArray((self._k, 2), np.float64, low, -low, name="steer_throttle")

    def observation_spec(self, physics: FlockPhysics) -> dict[str, specs.Array]:
        k, r = self._k, self.config.uav.num_rangefinders
        return {
            "state": specs.BoundedArray((k, STATE_SIZE), np.float32, -1.0, 1.0, name="state"),
            "active": specs.BoundedArray((k,), np.float32, 0.0, 1.0, name="active"),
            "position": specs.Array((k, 2), np.float64, name="position"),
            "heading": specs.Array((k,), np.float64, name="heading"),
            "speed": specs.Array((k,), np.float64, name="speed"),
            "ranges": specs.Array((k, r), np.float64, name="ranges"),
            "target": specs.Array((2,), np.float64, name="target"),
        }

    def reward_spec(self) -> specs.Array:
        return specs.Array((self._k,), np.float64, name="reward")

    def reward_terms(self) -> dict[str, np.ndarray]:
        """The last step's reward terms, each (K,), named as in `rewards.TERMS`; they sum to
        the reward."""
        return {name: self._terms[t].copy() for t, name in enumerate(rewards.TERMS)}

    def reward_term_totals(self) -> np.ndarray:
        """(6,) each reward term of the last step summed over UAVs, in `rewards.TERMS` order."""
        return self._terms.sum(axis=1)

    def outcome(self, physics: FlockPhysics | None = None) -> Outcome:
        """Arrivals, crashes and UAV-UAV collisions so far in this episode."""
        return Outcome(self._flight[:, 2] > 0.5, self._flight[:, 3] > 0.5,
                       self._collided.copy(), self._finish_step.copy())

    @property
    def step_count(self) -> int:
        """Steps taken in this episode."""
        return self._step_count

    def neighbours(self) -> np.ndarray:
        """(K, 2) indices of the neighbours in each UAV's state, -1 for an empty slot."""
        return self._neighbours.copy()

    def neighbour_distances(self) -> np.ndarray:
        """(K, 2) metres to the neighbours in each UAV's state, inf for an empty slot."""
        return self._neighbour_dist.copy()

    def refresh(self) -> None:
        """Re-observes the physics as it is now (after UAVs were placed by hand, as tests do)."""
        self._observe()

    # ------------------------------------------------------------------------------------------
    # Internals
    def _validated(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        uav = self.config.uav
        allowed = (f"allowed: a ({self._k}, 2) array of finite floats, one (steering, throttle) "
                   f"row per UAV; steering is clipped to [-{uav.max_steer:.4f}, "
                   f"{uav.max_steer:.4f}] rad and throttle to [-{uav.max_throttle}, "
                   f"{uav.max_throttle}]")
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ActionError(f"action {action!r} is not numeric ({e}); {allowed}") from e
        if a.shape != (self._k, 2):
            raise ActionError(f"action has shape {a.shape}; {allowed}")
        if not np.isfinite(a).all():
            rows, cols = np.nonzero(~np.isfinite(a))
            raise ActionError(
                f"action has non-finite values {a[rows, cols].tolist()} at (uav, column) "
                f"{list(zip(rows.tolist(), cols.tolist(), strict=True))}; {allowed}"
            )
        return (np.clip(a[:, 0], -uav.max_steer, uav.max_steer),
                np.clip(a[:, 1], -uav.max_throttle, uav.max_throttle))

    def _observe(self) -> None:
        cfg, uav = self.config, self.config.uav
        kernels.observe(self._pos, self._flight, self._raw_ranges, self._target,
                        self._protocol_two, uav.rangefinder_range, uav.max_speed,
                        cfg.target_scale, cfg.neighbour_scale, self._state, self._neighbours,
                        self._neighbour_dist, self._target_dist, self._ranges)
        self._active = self._flight[:, 2] + self._flight[:, 3] < 0.5
