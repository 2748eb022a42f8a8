"""Eq. (1) with clipped actions and speeds, computed by hand against the environment's steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from env_helpers import make, wrap

STEER, THROTTLE, VMAX = math.pi / 4, 1.0, 10.0

# Rows: steps; columns: UAVs; each entry (a1, a2). Steering beyond pi/4 and throttle beyond 1 are
# clipped; UAV 0 brakes below 0 first, then accelerates past 10 m/s.
ACTIONS = np.array(
    [[(0.3, -5.0), (2.0, 0.5), (-3.0, 3.0)]]
    + [[(-0.1, 2.0), (-0.2, 1.0), (math.pi / 4 + 0.3, 1.5)]] * 11
    + [[(1.5, -0.5), (0.0, -7.0), (-0.79, 0.25)],
       [(-1.2, 0.1), (0.7, 0.2), (0.0, -2.0)]]
)


def _reference(pos: np.ndarray, w: np.ndarray, v: np.ndarray, a: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (1): w += clip(a1); v = clip(v + clip(a2), 0, 10); x += v cos w; y += v sin w."""
    w = w + np.clip(a[:, 0], -STEER, STEER)
    v = np.clip(v + np.clip(a[:, 1], -THROTTLE, THROTTLE), 0.0, VMAX)
    pos = pos + np.column_stack([v * np.cos(w), v * np.sin(w)])
    return pos, w, v


def test_eq1_with_clipping() -> None:
    # 100 m start spacing keeps the three paths apart; the open city has nothing to hit. The
    # flock starts at rest, so that the first step's braking meets the 0 m/s floor.
    env = make("navigate_open", 3, world={"start_spacing": 100.0, "initial_speed": 0.0})
    physics = env.physics
    pos, w, v = physics.uav_positions(), physics.uav_headings(), physics.uav_speeds()
    np.testing.assert_array_equal(v, 0.0)
    speeds_seen = []
    for a in ACTIONS:
        pos, w, v = _reference(pos, w, v, a)
        ts = env.step(a)
        assert not ts.last()
        np.testing.assert_allclose(physics.uav_positions(), pos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(wrap(physics.uav_headings() - w), 0.0, atol=1e-12)
        assert np.all(np.abs(physics.uav_headings()) <= math.pi)
        np.testing.assert_allclose(physics.uav_speeds(), v, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ts.observation["position"], pos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ts.observation["speed"], v, rtol=0, atol=1e-12)
        speeds_seen.append(v)
    assert env.task.outcome().arrived.sum() + env.task.outcome().crashed.sum() == 0
    speeds = np.array(speeds_seen)
    # The script really reached both speed limits.
    assert speeds[0, 0] == 0.0 and speeds[:, 0].max() == VMAX
    assert speeds[12, 1] == 9.0 and speeds[:, 2].max() == VMAX  # -7 braked by only 1


@pytest.mark.parametrize("initial_speed", [0.0, 5.0])
def test_initial_speed(initial_speed: float) -> None:
    env = make("navigate_open", 4, world={"initial_speed": initial_speed})
    np.testing.assert_array_equal(env.physics.uav_speeds(), initial_speed)
    ts = env.reset()
    np.testing.assert_array_equal(ts.observation["speed"], initial_speed)
    np.testing.assert_allclose(ts.observation["state"][:, 1], 2 * initial_speed / VMAX - 1)


def test_state_encodes_heading_and_speed() -> None:
    env = make("navigate_open", 4, world={"initial_speed": 0.0})
    ts = env.step(np.array([[0.5, 1.0], [-0.5, 1.0], [0.0, 1.0]]))
    for _ in range(4):
        ts = env.step(np.array([[0.5, 1.0], [-0.5, 1.0], [0.0, 1.0]]))
    state = ts.observation["state"]
    np.testing.assert_allclose(state[:, 0], env.physics.uav_headings() / math.pi, atol=1e-6)
    np.testing.assert_allclose(state[:, 1], 2 * env.physics.uav_speeds() / VMAX - 1, atol=1e-6)
    np.testing.assert_allclose(state[:, 1], 0.0, atol=1e-6)  # 5 m/s after five +1 throttles
    rel = ts.observation["target"] - env.physics.uav_positions()
    bearing = wrap(np.arctan2(rel[:, 1], rel[:, 0]) - env.physics.uav_headings())
    np.testing.assert_allclose(state[:, 2], bearing / math.pi, atol=1e-6)
    d1 = np.hypot(rel[:, 0], rel[:, 1])
    np.testing.assert_allclose(state[:, 5], 2 * np.minimum(d1 / 2000.0, 1) - 1, atol=1e-6)
