"""Crashes, collisions, arrivals, success, termination and the time limit."""

from __future__ import annotations

import math

import dm_env
import numpy as np
import pytest
from env_helpers import clear_approach, make, teleport, zero_action

import flock_mj


def test_crash_into_building_freezes_the_uav() -> None:
    env = make("navigate", 11, num_uavs=3)
    (x, y, r, _), u = clear_approach(env, 50.0)
    centre = np.array([x, y])
    facing = math.atan2(-u[1], -u[0])
    # All three on one line facing the wall, 15, 30 and 45 m out; only UAV 0 moves (5 m/s, +1).
    teleport(env, centre + np.outer(r + np.array([15.0, 30.0, 45.0]), u), np.full(3, facing),
             [5.0, 0.0, 0.0])
    assert env.task.neighbours()[1, 1] == 0  # UAV 0, straight ahead, is UAV 1's right slot
    go = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    for _ in (1, 2):  # 6 m, then 7 m: still 2 m short of contact
        ts = env.step(go)
        assert not env.task.outcome().crashed.any()
    ts = env.step(go)  # 8 m more: contact after 1 m
    out = env.task.outcome()
    np.testing.assert_array_equal(out.crashed, [True, False, False])
    np.testing.assert_array_equal(out.collided, False)
    np.testing.assert_array_equal(out.finish_step, [3, -1, -1])
    crash_point = centre + (r + 1.0) * u
    np.testing.assert_allclose(env.physics.uav_positions()[0], crash_point, atol=1e-9)
    assert ts.observation["active"].tolist() == [0.0, 1.0, 1.0]
    assert ts.mid() and ts.discount == 1.0
    heading, speed = env.physics.uav_headings()[0], env.physics.uav_speeds()[0]
    for _ in range(3):
        ts = env.step(np.array([[0.7, 1.0], [0.3, 0.0], [-0.3, 0.0]]))
        np.testing.assert_array_equal(env.physics.uav_positions()[0], crash_point)
        assert env.physics.uav_headings()[0] == heading and env.physics.uav_speeds()[0] == speed
        assert ts.reward[0] == 0.0 and ts.reward[1] != 0.0
        for term in env.task.reward_terms().values():
            assert term[0] == 0.0
        assert 0 not in env.task.neighbours()
        # UAV 1 now sees UAV 2, straight behind (on the left or right by a rounding error).
        assert 2 in env.task.neighbours()[1]
        assert env.task.neighbour_distances()[1].min() == pytest.approx(15.0)
    np.testing.assert_array_equal(env.task.outcome().finish_step, [3, -1, -1])


def test_uavs_flown_into_each_other_both_crash() -> None:
    env = make("navigate_open", 12, num_uavs=3)
    c = env.physics.uav_positions().mean(axis=0)
    # 10 m apart, face to face at 4 m/s; +1 throttle: 5 m each, contact (2 m apart) at 0.8.
    teleport(env, c + np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 60.0]]), [0.0, math.pi, 0.0],
             [4.0, 4.0, 0.0])
    ts = env.step(np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 0.0]]))
    out = env.task.outcome()
    np.testing.assert_array_equal(out.crashed, [True, True, False])
    np.testing.assert_array_equal(out.collided, [True, True, False])
    np.testing.assert_array_equal(out.arrived, False)
    np.testing.assert_allclose(env.physics.uav_positions()[:2],
                               c + np.array([[4.0, 0.0], [6.0, 0.0]]),
                               atol=1e-9)
    assert not out.success and ts.mid()
    np.testing.assert_array_equal(env.task.neighbours()[2], [-1, -1])


def test_near_miss_is_no_collision() -> None:
    env = make("navigate_open", 13, num_uavs=2)
    c = env.physics.uav_positions().mean(axis=0)
    # Passing 2.5 m apart (collision at 2 m): both keep flying.
    teleport(env, c + np.array([[0.0, 0.0], [10.0, 2.5]]), [0.0, math.pi], [4.0, 4.0])
    env.step(np.array([[0.0, 1.0], [0.0, 1.0]]))
    assert not env.task.outcome().crashed.any()


def test_arrival_success_and_termination() -> None:
    env = make("navigate_open", 14, num_uavs=2)
    target = env.physics.target_position()
    far = env.physics.uav_positions()[1]
    teleport(env, [target - np.array([45.0, 0.0]), far], [0.0, 0.0], [5.0, 0.0])
    ts = env.step(np.array([[0.0, 1.0], [0.0, 0.0]]))
    out = env.task.outcome()
    np.testing.assert_array_equal(out.arrived, [True, False])
    np.testing.assert_array_equal(out.crashed, False)
    assert not out.success and ts.mid() and ts.discount == 1.0
    np.testing.assert_allclose(env.physics.uav_positions()[0], target - np.array([40.0, 0.0]),
                               atol=1e-9)
    # The second arrives from 41 m out at 1 m/s: every UAV done, the episode terminates.
    teleport(env, [env.physics.uav_positions()[0], target + np.array([0.0, 41.0])],
             [0.0, -math.pi / 2])
    ts = env.step(np.array([[0.0, 0.0], [0.0, 1.0]]))
    out = env.task.outcome()
    np.testing.assert_array_equal(out.arrived, True)
    np.testing.assert_array_equal(out.finish_step, [1, 2])
    assert out.success
    assert ts.last() and ts.discount == 0.0
    assert env.step(zero_action(env)).first()  # and the next step starts a new episode
    assert not env.task.outcome().arrived.any()


def test_one_crash_spoils_success() -> None:
    env = make("navigate", 15, num_uavs=2)
    target = env.physics.target_position()
    (x, y, r, _), u = clear_approach(env, 20.0)
    wall_point = np.array([x, y]) + (r + 5.0) * u
    assert math.dist(wall_point, target) > 60.0
    # In one step UAV 0 reaches the arrival disc (free of buildings for 20 m beyond it) and
    # UAV 1 hits a wall 5 m ahead of it.
    teleport(env, [target - np.array([45.0, 0.0]), wall_point], [0.0, math.atan2(-u[1], -u[0])],
             [5.0, 9.0])
    ts = env.step(np.array([[0.0, 1.0], [0.0, 1.0]]))
    out = env.task.outcome()
    assert out.arrived.tolist() == [True, False] and out.crashed.tolist() == [False, True]
    assert not out.success
    assert ts.last() and ts.discount == 0.0


def test_time_limit_truncates_with_discount_one() -> None:
    env = flock_mj.load("navigate_open", {"random": 17, "world": {"initial_speed": 0.0}},
                        environment_kwargs={"time_limit": 5})
    ts = env.reset()
    kinds = []
    for _ in range(5):
        ts = env.step(zero_action(env))  # at rest: nobody moves, nobody finishes
        kinds.append(ts.step_type)
    assert kinds == [dm_env.StepType.MID] * 4 + [dm_env.StepType.LAST]
    assert ts.discount == 1.0
    assert env.task.outcome().arrived.sum() == env.task.outcome().crashed.sum() == 0
    assert env.step(zero_action(env)).first()
