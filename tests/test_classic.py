"""ClassicFlocking: Olfati-Saber's functions, sensing limits, and flights that must succeed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import flock_mj
from flock_mj.baselines.classic import ClassicConfig, ClassicFlocking, bump, phi, sigma_norm
from flock_mj.baselines.classic_scaled import ScaledClassicFlocking, scaled_config
from flock_mj.baselines.controllers import GreedyController
from flock_mj.env import task as task_module
from flock_mj.env.world import City
from flock_mj.evaluation.batched import run_episodes
from flock_mj.evaluation.metrics import pairwise_distances
from flock_mj.evaluation.rollout import run_episode


def _obs(position, heading, speed, active=None, ranges=None, target=(1000.0, 0.0)):
    position = np.asarray(position, dtype=float)
    k = len(position)
    return {
        "position": position,
        "heading": np.asarray(heading, dtype=float),
        "speed": np.asarray(speed, dtype=float),
        "active": np.ones(k, np.float32) if active is None else np.asarray(active, np.float32),
        "ranges": np.full((k, 9), 100.0) if ranges is None else np.asarray(ranges, float),
        "target": np.asarray(target, dtype=float),
        "state": np.zeros((k, 17), np.float32),
    }


# ----------------------------------------------------------------------------------------------
# Olfati-Saber's scalar functions
def test_sigma_norm_bump_and_phi_match_their_definitions():
    z = np.array([0.0, 3.0, 20.0])
    np.testing.assert_allclose(sigma_norm(z, 0.1), (np.sqrt(1 + 0.1 * z**2) - 1) / 0.1)
    np.testing.assert_allclose(bump(np.array([0.0, 0.1, 0.6, 1.0, 1.5]), 0.2),
                               [1.0, 1.0, 0.5, 0.0, 0.0], atol=1e-12)
    assert phi(np.array(0.0), 5.0, 20.0) == pytest.approx(0.0, abs=1e-12)
    assert phi(np.array(1e6), 5.0, 20.0) == pytest.approx(5.0, rel=1e-6)
    assert phi(np.array(-1e6), 5.0, 20.0) == pytest.approx(-20.0, rel=1e-6)


# ----------------------------------------------------------------------------------------------
# Registry, shapes and what the controller may sense
def test_load_policy_returns_it_and_rejects_unknown_gains():
    policy = flock_mj.load_policy("classic", c1_beta=4.0)
    assert isinstance(policy, ClassicFlocking)
    assert policy.config.c1_beta == 4.0
    with pytest.raises(flock_mj.ConfigError):
        flock_mj.load_policy("classic", no_such_gain=1.0)
    with pytest.raises(flock_mj.ConfigError):
        ClassicFlocking(epsilon=-1.0)


@pytest.mark.parametrize("k", [1, 3, 50])
def test_acts_with_the_right_shape_within_the_action_box(k):
    env = flock_mj.load("navigate_open", {"num_uavs": k, "random": 0})
    ts = env.reset()
    policy = flock_mj.load_policy("classic")
    spec = env.action_spec()
    for _ in range(3):
        action = policy(ts.observation)
        assert action.shape == (k, 2)
        assert np.all(action >= spec.minimum) and np.all(action <= spec.maximum)
        ts = env.step(action)


def test_ignores_uavs_beyond_the_sensing_radius_and_inactive_ones():
    policy = ClassicFlocking(sensing_radius=60.0)
    alone = policy(_obs([[0.0, 0.0]], [0.0], [5.0]))[0]
    # A UAV 70 m away, flying across: out of sensing range, so no effect.
    far = policy(_obs([[0.0, 0.0], [0.0, 70.0]], [0.0, -1.0], [5.0, 9.0]))[0]
    np.testing.assert_allclose(far, alone)
    # The same UAV at 30 m, active, pulls; once it has arrived (inactive) it does not.
    near = _obs([[0.0, 0.0], [0.0, 30.0]], [0.0, -1.0], [5.0, 9.0])
    assert not np.allclose(policy(near)[0], alone)
    near["active"][1] = 0.0
    np.testing.assert_allclose(policy(near)[0], alone)


def test_turns_away_from_a_rangefinder_hit():
    ranges = np.full((1, 9), 100.0)
    ranges[0, 6] = 12.0  # left of the heading, 45 degrees
    steer = ClassicFlocking()(_obs([[0.0, 0.0]], [0.0], [6.0], ranges=ranges))[0, 0]
    assert steer < -0.05  # to the right


# ----------------------------------------------------------------------------------------------
# Flights
def _one_building_city(config, num_uavs, arrival_radius, random):
    """Start at (100, 400) heading +x, target at (700, 400), a tall 30 m building dead ahead."""
    return City(buildings=np.array([[400.0, 400.0, 30.0, 150.0]]),
                start_positions=np.array([[100.0, 400.0]]), start_headings=np.zeros(1),
                target=np.array([700.0, 400.0]), side=800.0)


def test_flies_around_a_building_in_the_way_to_the_target(monkeypatch):
    monkeypatch.setattr(task_module, "generate_city", _one_building_city)
    env = flock_mj.load("navigate", {"num_uavs": 1, "random": 0})  # a model with slots
    greedy, _ = run_episode(env, GreedyController())
    assert greedy.crashed == 1  # the building does block the straight line
    result, rec = run_episode(env, flock_mj.load_policy("classic"), record=True)
    assert rec is not None
    assert result.success and result.crashed == 0
    clearance = np.hypot(*(rec.positions[:, 0] - [400.0, 400.0]).T) - 30.0
    assert clearance.min() > 3.0


def _closest_approach(rec) -> float:
    """The smallest distance between two flying UAVs over a recorded episode, metres."""
    closest = math.inf
    for pos, active in zip(rec.positions, rec.active, strict=True):
        if active.sum() >= 2:
            d = pairwise_distances(pos[active])
            np.fill_diagonal(d, np.inf)
            closest = min(closest, float(d.min()))
    return closest


@pytest.mark.parametrize("seed", range(6))
def test_keeps_three_uavs_apart_in_open_space_while_reaching_the_target(seed):
    env = flock_mj.load("navigate_open", {"num_uavs": 3, "random": seed})
    result, rec = run_episode(env, flock_mj.load_policy("classic"), record=True)
    assert rec is not None
    assert result.success and result.collided == 0
    closest = _closest_approach(rec)
    # Twice the collision distance (2 UAV radii): a near miss fails too. Seeds 0-7 measured
    # 5.3-9.5 m against this 4 m bound.
    assert closest > 2 * 2 * env.task.config.uav.radius
    # Connected at every step but a few: seeds 0-7 measured 1.0.
    assert result.cohesion > 0.9


@pytest.mark.parametrize(("gain", "value"), [
    ("epsilon", 0.0), ("sensing_radius", -1.0), ("c1_beta", -0.5), ("h_alpha", 1.0),
    ("h_beta", -0.1), ("phi_b", 1.0), ("desired_distance", 90.0), ("min_speed", 9.0),
    ("rangefinder_fov", 7.0),
])
def test_each_bad_gain_is_rejected_by_name(gain, value):
    # phi_b < phi_a (5), desired_distance > sensing_radius (80), min_speed > max_speed (8)
    with pytest.raises(flock_mj.ConfigError, match=gain):
        ClassicFlocking(**{gain: value})


def test_its_rays_point_where_the_environments_rangefinders_do():
    # A hit on ray j pushes the UAV away from that ray's direction in the world, which is
    # where the environment's rangefinder j looks (its site's z axis).
    env = flock_mj.load("navigate_open", {"num_uavs": 1, "random": 0})
    ts = env.reset()
    m, d = env.physics.model.ptr, env.physics.data.ptr
    policy = ClassicFlocking(lookahead=0.0, c2_beta=0.0)
    heading = ts.observation["heading"]
    for j in (0, 2, 4, 8):
        ranges = np.full((1, 9), 100.0)
        ranges[0, j] = 10.0
        push = policy.beta(ranges, heading, np.zeros((1, 2)))[0]
        look = d.site_xmat[m.site(f"uav_0/rf_{j}").id].reshape(3, 3)[:2, 2]
        assert np.dot(push, look) / np.linalg.norm(push) == pytest.approx(-1.0, abs=1e-9)


# ----------------------------------------------------------------------------------------------
# classic_scaled: the gains tuned per flock size
TUNED: dict[int, dict[str, float]] = {
    10: {"sensing_radius": 40.0},
    20: {"sensing_radius": 30.0},
    50: {"sensing_radius": 30.0, "desired_distance": 25.0},
}
"""The gains classic_scaled's docstring reports as tuned at each size, written out here."""


@pytest.mark.parametrize(("k", "tuned"), [
    (1, 3), (3, 3), (7, 3), (8, 10), (10, 10), (14, 10), (15, 20), (20, 20), (31, 20),
    (32, 50), (50, 50), (200, 50),
])
def test_classic_scaled_picks_the_gains_tuned_nearest_its_flock_size(k, tuned):
    expected = ClassicConfig() if tuned == 3 else dataclasses.replace(ClassicConfig(),
                                                                      **TUNED[tuned])
    assert scaled_config(k) == expected
    policy = flock_mj.load_policy("classic_scaled")
    assert isinstance(policy, ScaledClassicFlocking)
    assert policy.controller(k).config == expected


def test_classic_scaled_acts_as_classic_with_those_gains_and_classic_is_unchanged():
    rng = np.random.default_rng(0)
    scaled = flock_mj.load_policy("classic_scaled")
    for k in (3, 10, 20, 50):
        obs = _obs(rng.uniform(0.0, 150.0, (k, 2)), rng.uniform(-np.pi, np.pi, k),
                   rng.uniform(2.0, 8.0, k), ranges=rng.uniform(5.0, 100.0, (k, 9)))
        np.testing.assert_array_equal(scaled(obs), ClassicFlocking(scaled_config(k))(obs))
    # The K <= 7 tuning is the "classic" policy's, at every size.
    classic = flock_mj.load_policy("classic")
    assert isinstance(classic, ClassicFlocking) and classic.config == ClassicConfig()
    assert ClassicConfig().sensing_radius == 80.0 and ClassicConfig().c1_alpha == 0.3


def test_classic_scaled_rejects_bad_sizes_and_tables_by_name():
    with pytest.raises(flock_mj.ConfigError, match="num_uavs"):
        scaled_config(0)
    with pytest.raises(flock_mj.ConfigError, match="increasing"):
        scaled_config(20, ((15, {}), (8, {})))
    with pytest.raises(flock_mj.ConfigError, match="no_such_gain"):
        scaled_config(20, ((8, {"no_such_gain": 1.0}),))
    with pytest.raises(flock_mj.ConfigError, match="sensing_radius"):
        scaled_config(20, ((8, {"sensing_radius": -1.0}),))
    with pytest.raises(flock_mj.ConfigError):
        flock_mj.load_policy("classic_scaled", c1_beta=1.0)


@pytest.mark.parametrize("seed", range(2))
def test_classic_scaled_flies_twenty_uavs_to_the_target_keeping_them_apart(seed):
    env = flock_mj.load("navigate_open", {"num_uavs": 20, "random": seed})
    result, rec = run_episode(env, flock_mj.load_policy("classic_scaled"), seed, record=True)
    assert rec is not None
    assert result.success and result.collided == 0
    closest = _closest_approach(rec)
    # Four collision distances (2 UAV radii each): seeds 0-9 measured 9.0-12.4 m; the K <= 7
    # gains ("classic") come within 5.9-7.5 m at K = 20, so this tells the tunings apart.
    assert closest > 4 * 2 * env.task.config.uav.radius


def test_classic_scaled_crashes_few_of_fifty_uavs_in_the_city():
    # Seeds 0-7 are neither tuning (100-139) nor evaluation seeds. Measured: 1 UAV of 400
    # crashed with classic_scaled, 54 with "classic"; on seeds 100-139, 1.0 against 10.0 per
    # episode. The bound, 2.5 per episode, sits between them with room on both sides.
    results = run_episodes(flock_mj.load_policy("classic_scaled"), "navigate", {"num_uavs": 50},
                           list(range(8)), num_envs=8)
    assert sum(r.crashed for r in results) <= 2.5 * len(results)
