"""Shared helpers for the environment tests: loading, placing UAVs, and analytic references."""

from __future__ import annotations

import math
from typing import Any

import dm_env
import numpy as np
from numpy.typing import ArrayLike

import flock_mj
from flock_mj.env.columns import ARRIVED_FLAG, CRASHED_FLAG
from flock_mj.env.physics import FlockPhysics
from flock_mj.env.suite import FlockEnvironment


def make(task: str = "navigate_open", seed: int = 0, **task_kwargs: Any) -> FlockEnvironment:
    """Loads `task` with seed `seed` and `task_kwargs`, and resets it once."""
    env = flock_mj.load(task, {"random": seed, **task_kwargs})
    env.reset()
    return env


def assert_same_time_step(a: dm_env.TimeStep, b: dm_env.TimeStep) -> None:
    """Two dm_env time steps are the same to the bit: step type, every observation key and
    value, and the reward (None at a reset)."""
    assert a.step_type == b.step_type
    assert set(a.observation) == set(b.observation)
    for key, value in b.observation.items():
        np.testing.assert_array_equal(a.observation[key], value, key)
    if b.reward is None:
        assert a.reward is None
    else:
        np.testing.assert_array_equal(a.reward, b.reward)


def teleport(
    env: FlockEnvironment,
    positions: ArrayLike,
    headings: ArrayLike,
    speeds: ArrayLike | None = None,
) -> dict[str, np.ndarray]:
    """Puts the UAVs at (K, 2) `positions` with (K,) `headings` and `speeds`, then re-observes.

    Re-observing refreshes the task's cached state, neighbours and target distances, so that the
    next step's reward measures progress from here. Returns the task's observation.
    """
    k = env.physics.num_uavs
    env.physics.set_uav_state(
        np.asarray(positions, float).reshape(k, 2), np.asarray(headings, float).reshape(k),
        np.zeros(k) if speeds is None else np.asarray(speeds, float).reshape(k))
    refresh(env)
    return env.task.get_observation(env.physics)


def refresh(env: FlockEnvironment) -> None:
    """Re-senses and re-observes the physics as it is now (after UAVs were placed by hand), as a
    reset does: the state, neighbours and target distances, and no reward."""
    env.physics.sense()
    env.task.settle(env.physics, after_step=False)


def mark_finished(physics: FlockPhysics, arrived: ArrayLike, crashed: ArrayLike) -> None:
    """Sets the (K,) arrived and crashed flags in the flight state (an episode never clears
    them); `refresh` or a step shows them in the task's record."""
    flight = physics.buffers.flight
    flight[np.asarray(arrived, bool), ARRIVED_FLAG] = 1.0
    flight[np.asarray(crashed, bool), CRASHED_FLAG] = 1.0


def zero_action(env: FlockEnvironment) -> np.ndarray:
    return np.zeros((env.physics.num_uavs, 2))


def wrap(a: np.ndarray | float) -> np.ndarray:
    """Wraps radians to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, float), 2 * np.pi)


def ray_circle(
    origin: np.ndarray, angle: float, circles: np.ndarray, max_range: float
) -> float:
    """Distance along a horizontal ray from `origin` (2,) at `angle` to the first of `circles`
    (M, 3: x, y, radius), or `max_range` if none is met within it."""
    ux, uy = math.cos(angle), math.sin(angle)
    best = max_range
    for cx, cy, r in circles:
        px, py = origin[0] - cx, origin[1] - cy
        b = px * ux + py * uy
        c = px * px + py * py - r * r
        disc = b * b - c
        if disc < 0.0:
            continue
        t = -b - math.sqrt(disc)
        if t >= 0.0:
            best = min(best, t)
    return best


def expected_ranges(
    positions: np.ndarray, headings: np.ndarray, buildings: np.ndarray,
    fan: np.ndarray, altitude: float, max_range: float,
) -> np.ndarray:
    """(K, R) analytic rangefinder readings: only buildings taller than `altitude` can be hit."""
    tall = buildings[buildings[:, 3] > altitude][:, :3]
    return np.array([[ray_circle(p, w + a, tall, max_range) for a in fan]
                     for p, w in zip(positions, headings, strict=True)])


def reference_neighbours(
    positions: np.ndarray, headings: np.ndarray, active: np.ndarray, protocol: str
) -> np.ndarray:
    """(K, 2) neighbour indices by brute force, as the paper's Protocols I and II define them.

    Protocol I: slot 0 is the nearest flying UAV whose bearing (angle of the relative position
    minus the own heading, wrapped) lies in (0, pi): on the left; slot 1 the nearest of the
    others. Protocol II: slot 0 is the nearest flying UAV; slot 1 is empty (-1).
    """
    k = len(positions)
    out = np.full((k, 2), -1)
    for i in range(k):
        left: list[tuple[float, int]] = []
        right: list[tuple[float, int]] = []
        for j in range(k):
            if j == i or not active[j]:
                continue
            rel = positions[j] - positions[i]
            d = math.hypot(rel[0], rel[1])
            bearing = float(wrap(math.atan2(rel[1], rel[0]) - headings[i]))
            if protocol == "I" and 0.0 < bearing < math.pi:
                left.append((d, j))
            else:
                right.append((d, j))
        if protocol == "II":
            left, right = right, []
        if left:
            out[i, 0] = min(left)[1]
        if right:
            out[i, 1] = min(right)[1]
    return out


def clear_approach(env: FlockEnvironment, length: float, margin: float = 12.0
                   ) -> tuple[np.ndarray, np.ndarray]:
    """A tall building and a direction from its centre whose outward segment, from the wall to
    `length` m beyond it, stays more than `margin` m from every other tall wall.

    Returns:
        The building (4,) x, y, radius, height, and the unit direction (2,).
    """
    tall = env.physics.tall_buildings()
    for b, (x, y, r, _) in enumerate(tall):
        others = np.delete(tall, b, axis=0)
        for phi in np.linspace(-math.pi, math.pi, 12, endpoint=False):
            u = np.array([math.cos(phi), math.sin(phi)])
            points = np.array([x, y]) + (r + np.linspace(0.0, length, 30))[:, None] * u
            gaps = np.hypot(points[:, None, 0] - others[None, :, 0],
                            points[:, None, 1] - others[None, :, 1]) - others[None, :, 2]
            if gaps.min() > margin:
                return tall[b].copy(), u
    raise AssertionError("no tall building with a clear approach in this city")
