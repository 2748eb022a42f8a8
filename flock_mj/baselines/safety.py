"""An optional safety layer around any policy: rangefinder repulsion from buildings.

It is a separately named wrapper (`load_policy("swarm_v1_safe")`), reported beside the bare
policy, so that the learned result stays the learned result. It reads only each UAV's own rows
of the observation (its rangefinders and neighbour slots), so it works for any flock size and
batches like the policy it wraps: per UAV if that one is, flock by flock otherwise; it keeps no
state of its own, so it is stateful exactly when the wrapped policy is.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from flock_mj.config import check_range
from flock_mj.env.uav import UavConfig
from flock_mj.policy_api import Observation, Policy


@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    """When and how hard the layer overrides the policy. Lengths in metres."""

    safe_distance: float = 20.0
    """Rays that hit closer than this push the UAV away, linearly stronger as they get closer."""
    steer_gain: float = 2.0
    """Steering added per unit of summed danger, in units of max_steer."""
    brake_distance: float = 12.0
    """A hit within the forward +-45 deg closer than this makes the UAV brake fully."""
    uav_distance: float = 8.0
    """Observed neighbours (the "neighbours" key) closer than this push the UAV away too, so
    that turning from a wall does not turn it into a flockmate."""

    def __post_init__(self) -> None:
        for attr in ("safe_distance", "steer_gain", "brake_distance", "uav_distance"):
            check_range("SafetyConfig", attr, getattr(self, attr), 0.0, low_open=True)


class SafetyLayer:
    """policy(obs) with its steering pushed away from close rangefinder hits.

    For each UAV, danger_j = max(0, 1 - range_j / safe_distance) per ray at angle a_j. The push
    turns away from the side with more danger (rays dead ahead count for the side whose rays
    read shorter), and a close hit ahead brakes. Everything else is the wrapped policy's.
    """

    def __init__(self, policy: Policy, uav: UavConfig, config: SafetyConfig | None = None):
        self.policy = policy
        self.per_uav = policy.per_uav
        """`policy_api.Policy`: the wrapped policy's; the layer itself reads each UAV's own
        rows only."""
        self.stateful = policy.stateful
        """`policy_api.Policy`: the wrapped policy's; the layer keeps no state."""
        self.config = config or SafetyConfig()
        self.uav = uav
        angles = uav.rangefinder_angles()
        self._side = np.sign(angles)  # +1 left, -1 right, 0 ahead
        self._front = np.abs(angles) <= np.pi / 4 + 1e-9
        self._weight = np.cos(angles / 2)  # rays ahead matter most

    @property
    def task_kwargs(self) -> dict[str, Any]:
        """`policy_api.Policy`: the wrapped policy's task."""
        return dict(self.policy.task_kwargs)

    def __call__(self, obs: Observation) -> np.ndarray:
        action = np.array(self.policy(obs), dtype=np.float64)
        ranges = np.asarray(obs["ranges"], dtype=np.float64)
        cfg, uav = self.config, self.uav
        danger = np.clip(1.0 - ranges / cfg.safe_distance, 0.0, 1.0) * self._weight
        left, right = danger[:, self._side > 0].sum(1), danger[:, self._side < 0].sum(1)
        ahead = danger[:, self._side == 0].sum(1)
        away = np.where(left >= right, -1.0, 1.0)  # turn toward the side in less danger
        push = (right - left) + away * ahead + self._from_neighbours(obs)
        action[:, 0] = np.clip(action[:, 0] + cfg.steer_gain * uav.max_steer * push,
                               -uav.max_steer, uav.max_steer)
        close_ahead = (ranges[:, self._front] < cfg.brake_distance).any(axis=1)
        action[close_ahead, 1] = -uav.max_throttle
        return action

    def _from_neighbours(self, obs: Observation) -> np.ndarray | float:
        """Steering away from neighbours nearer than uav_distance (0 without the key)."""
        if "neighbours" not in obs:
            return 0.0
        feats, mask = np.asarray(obs["neighbours"]), np.asarray(obs["neighbour_mask"])
        radius = float(self.task_kwargs.get("neighbour_radius", 100.0))
        dist = feats[..., 4] * radius
        danger = np.clip(1.0 - dist / self.config.uav_distance, 0.0, 1.0) * mask
        return -(np.sign(feats[..., 1]) * danger).sum(axis=1)
