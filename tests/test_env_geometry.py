"""Rangefinders against an analytic ray-circle cast, and UAVs that no ray can see."""

from __future__ import annotations

import math

import numpy as np
import pytest
from env_helpers import expected_ranges, make, teleport, zero_action

from flock_mj.env.suite import FlockEnvironment

TOL = 1e-3
"""Metres. The MJCF holds 9-decimal geometry; the measured error is below 1e-6 m."""


def _analytic(env: FlockEnvironment) -> np.ndarray:
    physics = env.physics
    uav = env.task.config.uav
    return expected_ranges(physics.uav_positions(), physics.uav_headings(), physics.buildings(),
                           uav.rangefinder_angles(), uav.altitude, uav.rangefinder_range)


def _beside_buildings(env: FlockEnvironment, rng: np.random.Generator
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Positions 1.5-60 m off the walls of random tall buildings, roughly facing them, outside
    every tall building, and at least 3 m from one another."""
    k = env.physics.num_uavs
    tall = env.physics.tall_buildings()
    positions: list[np.ndarray] = []
    headings: list[float] = []
    while len(positions) < k:
        x, y, r, _ = tall[rng.integers(len(tall))]
        phi = rng.uniform(-math.pi, math.pi)
        p = np.array([x, y]) + (r + rng.uniform(1.5, 60.0)) * np.array([math.cos(phi),
                                                                          math.sin(phi)])
        if np.any(np.hypot(*(tall[:, :2] - p).T) < tall[:, 2] + 1.0):
            continue
        if positions and np.min(np.hypot(*(np.array(positions) - p).T)) < 3.0:
            continue
        positions.append(p)
        headings.append(phi + math.pi + rng.uniform(-math.pi / 2, math.pi / 2))
    return np.array(positions), np.array(headings)


@pytest.mark.parametrize(("num_uavs", "seed"), [(3, 1), (3, 2), (7, 3), (7, 4)])
def test_rangefinders_match_ray_circle_cast(num_uavs: int, seed: int) -> None:
    env = make("navigate", seed, num_uavs=num_uavs)
    rng = np.random.default_rng(seed)
    hits = misses = 0
    for trial in range(6):
        if trial:  # trial 0 checks the start cluster as reset left it
            teleport(env, *_beside_buildings(env, rng))
        expected = _analytic(env)
        got = env.physics.rangefinders()
        assert got.shape == (num_uavs, 9)
        np.testing.assert_allclose(got, expected, rtol=0, atol=TOL)
        np.testing.assert_array_equal(got[expected >= 100.0], 100.0)
        hits += int(np.sum(expected < 100.0))
        misses += int(np.sum(expected >= 100.0))
    # Not vacuous: many rays met a wall, and many read the maximum range.
    assert hits >= 8 * num_uavs
    assert misses >= 8 * num_uavs


def test_rangefinders_after_steps_match_ray_circle_cast() -> None:
    """The step path (fly, then sense) keeps the rangefinders in sync with the moved UAVs."""
    env = make("navigate", 5, num_uavs=7)
    rng = np.random.default_rng(5)
    teleport(env, *_beside_buildings(env, rng), speeds=np.full(7, 3.0))
    hits = 0
    for _ in range(4):
        action = np.column_stack([rng.uniform(-0.5, 0.5, 7), np.zeros(7)])
        ts = env.step(action)
        expected = _analytic(env)
        np.testing.assert_allclose(env.physics.rangefinders(), expected, rtol=0, atol=TOL)
        np.testing.assert_allclose(ts.observation["ranges"], expected, rtol=0, atol=TOL)
        hits += int(np.sum(expected < 100.0))
    assert hits >= 10


def test_short_buildings_are_never_hit() -> None:
    """A UAV beside a building no taller than the altitude sees nothing of it."""
    env = make("navigate", 6, num_uavs=1)
    buildings = env.physics.buildings()
    short = buildings[buildings[:, 3] <= 100.0]
    assert len(short) > 10
    tall = env.physics.tall_buildings()
    seen = 0
    for x, y, r, _ in short:
        for phi in np.linspace(-math.pi, math.pi, 8, endpoint=False):
            p = np.array([x, y]) + (r + 3.0) * np.array([math.cos(phi), math.sin(phi)])
            if np.min(np.hypot(*(tall[:, :2] - p).T) - tall[:, 2]) < 110.0:
                continue  # a tall building within range would muddle the check
            teleport(env, p[None], np.array([phi + math.pi]))
            np.testing.assert_array_equal(env.physics.rangefinders(), 100.0)
            # Raw: -1 for a miss, or the cutoff for a wall beyond it.
            assert set(env.physics.raw_rangefinders().ravel()) <= {-1.0, 100.0}
            seen += 1
    assert seen >= 5


def test_rays_never_see_other_uavs_in_the_open() -> None:
    env = make("navigate_open", 0, num_uavs=7)
    centre = env.physics.uav_positions().mean(axis=0)
    ring = np.linspace(0, 2 * math.pi, 6, endpoint=False)
    positions = np.vstack([centre, centre + 3.0 * np.column_stack([np.cos(ring), np.sin(ring)])])
    # Every UAV faces the centre or the one beside it: dozens of rays pass through hulls.
    headings = np.concatenate([[0.0], ring + math.pi])
    obs = teleport(env, positions, headings)
    np.testing.assert_array_equal(env.physics.rangefinders(), 100.0)
    np.testing.assert_array_equal(obs["ranges"], 100.0)
    np.testing.assert_array_equal(obs["state"][:, 8:], 1.0)
    ts = env.step(zero_action(env))
    assert not env.task.outcome().crashed.any()
    np.testing.assert_array_equal(ts.observation["ranges"], 100.0)


def test_uav_between_a_uav_and_a_wall_is_transparent() -> None:
    env = make("navigate", 7, num_uavs=3)
    tall = env.physics.tall_buildings()
    for x, y, r, _ in tall:
        p = np.array([x, y]) + (r + 40.0) * np.array([1.0, 0.0])
        clearance = np.hypot(*(tall[:, :2] - p).T) - tall[:, 2]
        if np.sum(clearance < 100.0) == 1:  # only this building within range
            break
    else:
        pytest.fail("no isolated tall building in this city")
    # UAV 0 faces the building 40 m away; UAV 1 hovers 20 m ahead of it, UAV 2 5 m to its left.
    positions = np.array([p, p - np.array([20.0, 0.0]), p + np.array([0.0, 5.0])])
    teleport(env, positions, np.array([math.pi, 0.0, -math.pi / 2]))
    ranges = env.physics.rangefinders()
    assert ranges[0, 4] == pytest.approx(40.0, abs=TOL)  # ray 4 is straight ahead
    np.testing.assert_allclose(ranges, _analytic(env), rtol=0, atol=TOL)


def test_rangefinders_match_ray_circle_cast_over_many_resets() -> None:
    """One compiled model, 12 cities written into it: the rays see each city's buildings."""
    env = make("navigate", 40, num_uavs=5)
    rng = np.random.default_rng(40)
    hits = 0
    for _ in range(12):
        env.reset()
        teleport(env, *_beside_buildings(env, rng))
        expected = _analytic(env)
        np.testing.assert_allclose(env.physics.rangefinders(), expected, rtol=0, atol=TOL)
        hits += int(np.sum(expected < 100.0))
    assert hits >= 12 * 5 * 2
