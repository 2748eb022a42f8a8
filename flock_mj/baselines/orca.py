"""ORCA (optimal reciprocal collision avoidance) as a scripted baseline, on the RVO2 library.

J. van den Berg, S. J. Guy, M. Lin, D. Manocha, "Reciprocal n-body collision avoidance",
Robotics Research (ISRR 2009), Springer 2011. The velocity each step comes from RVO2, the
authors' reference C++ implementation (v2.0.3), through the `pyrvo` bindings (the `orca` extra:
`pip install 'flock_mj[orca]'`): half-plane ORCA constraints from every neighbour and obstacle,
then RVO2's 2-D linear program (and its 3-D fallback when they conflict).

What each UAV senses, in its own frame (x forward, y left), and nothing else (no map):

- Flockmates are ORCA agents: the "neighbours" slots when the task has them
  (`num_neighbours` > 0), else the flying UAVs within `sensing_radius` (from "position",
  "heading" and "speed"), at most `max_neighbours` of the nearest, with their velocities.
- Buildings are what the rangefinders hit: each hit is a small convex obstacle, a slab from the
  hit point `obstacle_depth` deep along the ray and, across it, as wide as the gap to the
  neighbouring rays at that range (capped at `max_obstacle_half_width`), so that the hits of one
  wall join up. Misses add nothing.
- The preferred velocity is `cruise_speed` toward the target.

The chosen velocity becomes an action under the UAV's limits: steering is its bearing, clipped
to +-max_steer; the wanted speed is its component along the heading (so a UAV slows while it
turns, and brakes for a velocity behind it), reached at +-max_throttle per step.

One small RVO2 simulator is built per flying UAV per step (its neighbours and its own hits), so
that no UAV avoids obstacles another one saw; that is a Python loop over UAVs, 0.1-0.2 ms each.

Tuning (task "navigate", default city, seeds 100-109, which evaluation never uses; K = 20, then
K = 50 for the best three): success / UAVs crashed per episode / UAVs collided per episode.
RVO2's customary radius 2.5, horizons 5 and 3 gave 0.10 / 3.2 / 1.2 at K = 20; the tracking lag
of a UAV that turns at most 45 deg a step wants a larger radius and a longer obstacle horizon:

    K = 20                        radius 3       radius 4       radius 5
    horizons 5, obstacles 6       0.70 0.3 0.2   0.80 0.1 0.0   0.90 0.2 0.2
    horizons 10, obstacles 6      0.70 0.6 0.6   0.80 0.3 0.2   1.00 0.0 0.0
    horizons 5, obstacles 10      0.60 0.5 0.4   1.00 0.0 0.0   1.00 0.0 0.0
    horizons 10, obstacles 10     0.60 0.3 0.0   0.90 0.2 0.2   0.90 0.2 0.2
    K = 50: radius 4, 5 / 10: 0.70 0.6 0.6; radius 5, 5 / 10: 0.80 0.2 0.0;
            radius 5, 10 / 6: 0.90 0.2 0.2

The defaults are radius 5, horizons 5 (flockmates) and 10 (obstacles), cruise and maximum speed
8 m/s (6 m/s gave 0.10 at K = 20 with the customary radius).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flock_mj.config import check_int, check_range, field_names
from flock_mj.env.uav import UavConfig
from flock_mj.errors import ConfigError
from flock_mj.policy_api import NO_TASK, Observation
from flock_mj.safety import flockmates

try:
    import pyrvo

    HAVE_PYRVO = True
except ImportError:  # pragma: no cover - the orca extra is installed in CI
    HAVE_PYRVO = False


@dataclasses.dataclass(frozen=True)
class OrcaConfig:
    """ORCA's parameters. Lengths in metres, speeds in m/s, times in seconds (1 step = 1 s)."""

    cruise_speed: float = 8.0
    """Speed of the preferred velocity, toward the target."""
    max_speed: float = 8.0
    """ORCA's speed limit (at most UavConfig.max_speed)."""
    sensing_radius: float = 60.0
    """Flockmates within this are agents (RVO2's neighborDist)."""
    max_neighbours: int = 10
    """At most this many of the nearest flockmates are agents."""
    time_horizon: float = 5.0
    """ORCA's horizon against flockmates."""
    time_horizon_obstacles: float = 10.0
    """ORCA's horizon against the rangefinder obstacles."""
    radius: float = 5.0
    """Agent radius: the UAV's 1 m collision radius (the env crashes two UAVs at 2 m) plus a
    margin for the turn and speed limits, which ORCA's holonomic velocities ignore."""
    obstacle_depth: float = 2.0
    """Depth of each rangefinder obstacle behind its hit point."""
    max_obstacle_half_width: float = 10.0
    """Cap on half the width of a rangefinder obstacle across its ray."""

    def __post_init__(self) -> None:
        name = "OrcaConfig"
        for attr in ("cruise_speed", "max_speed", "sensing_radius", "time_horizon",
                     "time_horizon_obstacles", "radius", "obstacle_depth",
                     "max_obstacle_half_width"):
            check_range(name, attr, getattr(self, attr), 0.0, low_open=True)
        check_int(name, "max_neighbours", self.max_neighbours, 0)


class OrcaController:
    """ORCA flocking-free navigation: avoid flockmates and rangefinder hits, fly to the target.

    Args:
        config: ORCA's parameters; any `OrcaConfig` field may instead be a keyword argument.
        uav: the UAV's limits and rangefinder fan (default `UavConfig()`).
        neighbour_radius: the task's `neighbour_radius`, to read the "neighbours" slots.

    Raises:
        ConfigError: an unknown keyword argument or a value out of range.
        ImportError: `pyrvo` is not installed (the `orca` extra).
    """

    per_uav = False
    """`policy_api.Policy`: it reads the flock-wide "target" (and "position" without neighbour
    slots)."""
    stateful = False
    task_kwargs: Mapping[str, Any] = NO_TASK
    """Any task; evaluated in the registered task's defaults."""

    def __init__(self, config: OrcaConfig | None = None, uav: UavConfig | None = None,
                 neighbour_radius: float = 100.0, **params: Any):
        if not HAVE_PYRVO:
            raise ImportError("flock_mj.baselines.orca needs 'pyrvo' (RVO2's bindings), which is "
                              "not installed: pip install 'flock_mj[orca]' (in a checkout: pip "
                              "install -e '.[orca]')")
        unknown = sorted(set(params) - set(field_names(OrcaConfig)))
        if unknown:
            raise ConfigError(f"unknown OrcaConfig field(s) {unknown}; allowed: "
                              f"{field_names(OrcaConfig)}")
        self.config = dataclasses.replace(config or OrcaConfig(), **params)
        self.uav = uav or UavConfig()
        check_range("OrcaController", "neighbour_radius", neighbour_radius, 0.0, low_open=True)
        self.neighbour_radius = float(neighbour_radius)
        if self.config.max_speed > self.uav.max_speed:
            raise ConfigError(f"OrcaConfig.max_speed = {self.config.max_speed} exceeds the UAV's "
                              f"max_speed {self.uav.max_speed}")
        angles = self.uav.rangefinder_angles()
        self._angles = angles
        gap = float(np.min(np.diff(angles))) if len(angles) > 1 else math.pi
        self._spread = math.tan(min(gap, math.pi / 2) / 2)  # half-width per metre of range

    def __call__(self, obs: Observation) -> np.ndarray:
        """(K, 2) steering (rad) and throttle (m/s) from one observation of the flock."""
        heading = np.asarray(obs["heading"], dtype=np.float64)
        pos = np.asarray(obs["position"], dtype=np.float64)
        to_target = np.asarray(obs["target"], dtype=np.float64)[None, :] - pos
        bearing = np.arctan2(to_target[:, 1], to_target[:, 0]) - heading
        preferred = self.config.cruise_speed * np.stack([np.cos(bearing), np.sin(bearing)], 1)
        return self.act(obs, preferred)

    def act(self, obs: Observation, preferred: np.ndarray) -> np.ndarray:
        """(K, 2) actions toward ORCA's velocities, given (K, 2) preferred velocities in each
        UAV's own frame (x forward, y left), m/s."""
        velocity = self.velocities(obs, preferred)
        return self.to_action(velocity, np.asarray(obs["speed"], dtype=np.float64))

    def velocities(self, obs: Observation, preferred: np.ndarray) -> np.ndarray:
        """(K, 2) ORCA velocities in each UAV's own frame (zero for finished UAVs)."""
        c = self.config
        speed = np.asarray(obs["speed"], dtype=np.float64)
        active = np.asarray(obs["active"]) > 0.5
        ranges = np.asarray(obs["ranges"], dtype=np.float64)
        rel, vel, mask = self.flockmates(obs)
        out = np.zeros((len(speed), 2))
        hits = ranges < self.uav.rangefinder_range * (1.0 - 1e-9)
        for i in np.flatnonzero(active):
            sim = pyrvo.RVOSimulator()
            sim.set_time_step(1.0)
            sim.set_agent_defaults(c.sensing_radius, c.max_neighbours, c.time_horizon,
                                   c.time_horizon_obstacles, c.radius, c.max_speed)
            sim.add_agent((0.0, 0.0))
            sim.set_agent_velocity(0, (float(speed[i]), 0.0))
            sim.set_agent_pref_velocity(0, (float(preferred[i, 0]), float(preferred[i, 1])))
            for j in np.flatnonzero(mask[i]):
                n = sim.add_agent((float(rel[i, j, 0]), float(rel[i, j, 1])))
                v = (float(vel[i, j, 0]), float(vel[i, j, 1]))
                sim.set_agent_velocity(n, v)
                sim.set_agent_pref_velocity(n, v)
            for k in np.flatnonzero(hits[i]):
                sim.add_obstacle(self._slab(float(ranges[i, k]), float(self._angles[k])))
            if hits[i].any():
                sim.process_obstacles()
            sim.do_step()
            out[i] = sim.get_agent_velocity(0).to_tuple()
        return out

    def flockmates(self, obs: Observation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each UAV's agents in its own frame: positions (K, N, 2), absolute velocities
        (K, N, 2) and a mask (K, N), at most `max_neighbours` per UAV."""
        c = self.config
        speed = np.asarray(obs["speed"], dtype=np.float64)
        active = np.asarray(obs["active"]) > 0.5
        if "neighbours" in obs:
            rel, vel, dist = flockmates.from_slots(obs, speed, self.neighbour_radius,
                                                   self.uav.max_speed)
            mask = (np.asarray(obs["neighbour_mask"]) > 0.5) & (dist <= c.sensing_radius)
        else:
            rel, vel, dist = flockmates.from_positions(obs, speed)
            mask = (active[None, :] & ~np.eye(len(speed), dtype=bool)
                    & (dist <= c.sensing_radius))
        mask &= active[:, None]
        if mask.shape[1] > c.max_neighbours:  # keep the nearest max_neighbours
            ranked = np.argsort(np.where(mask, dist, np.inf), axis=1, kind="stable")
            keep = np.zeros_like(mask)
            np.put_along_axis(keep, ranked[:, :c.max_neighbours], True, axis=1)
            mask &= keep
        return rel, vel, mask

    def _slab(self, distance: float, angle: float) -> list[tuple[float, float]]:
        """The obstacle of a ray hit: four corners, counterclockwise (RVO2's order)."""
        c = self.config
        half = min(max(distance * self._spread, 0.5), c.max_obstacle_half_width)
        ex, ey = math.cos(angle), math.sin(angle)
        nx, ny = -ey, ex
        hx, hy = distance * ex, distance * ey
        fx, fy = hx + c.obstacle_depth * ex, hy + c.obstacle_depth * ey
        return [(hx - half * nx, hy - half * ny), (fx - half * nx, fy - half * ny),
                (fx + half * nx, fy + half * ny), (hx + half * nx, hy + half * ny)]

    def to_action(self, velocity: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """(K, 2) action toward (K, 2) own-frame velocities: steering is their bearing, the
        wanted speed their component along the heading, both clipped to the UAV's limits."""
        uav = self.uav
        bearing = np.arctan2(velocity[:, 1], velocity[:, 0])
        along = np.hypot(velocity[:, 0], velocity[:, 1]) * np.cos(bearing)
        wanted = np.clip(along, 0.0, uav.max_speed)
        action = np.empty((len(speed), 2))
        action[:, 0] = np.clip(bearing, -uav.max_steer, uav.max_steer)
        action[:, 1] = np.clip(wanted - speed, -uav.max_throttle, uav.max_throttle)
        return action
