"""Bad actions, names, config values and impossible worlds raise ValueErrors that say why."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from env_helpers import make

import flock_mj
from flock_mj.env.world import WorldConfig

RANGES = ("[-0.7854, 0.7854]", "[-1.0, 1.0]")
"""How every ActionError message states the allowed steering and throttle ranges."""


@pytest.fixture(scope="module")
def env() -> flock_mj.FlockEnvironment:
    return make("navigate_open", 31)


def _good() -> np.ndarray:
    return np.array([[0.1, 0.5], [0.0, 0.0], [-0.2, 1.0]])


def _with(row: int, col: int, value: float) -> np.ndarray:
    a = _good()
    a[row, col] = value
    return a


@pytest.mark.parametrize(("action", "named"), [
    (_with(0, 0, math.nan), "nan"),
    (_with(2, 1, math.inf), "inf"),
    (_with(1, 0, -math.inf), "-inf"),
    (np.zeros(3), "(3,)"),
    (np.zeros((2, 2)), "(2, 2)"),
    (np.zeros((3, 3)), "(3, 3)"),
    (np.zeros((3, 2, 1)), "(3, 2, 1)"),
    (0.0, "()"),
    (None, "()"),
    ("steer left", "'steer left'"),
    ([["a", "b"]] * 3, "'a'"),
    ([[1j, 0.0]] * 3, "1j"),
    ({"steer": 0.1}, "'steer'"),
])
def test_bad_action_raises(env: flock_mj.FlockEnvironment, action: Any, named: str) -> None:
    before = env.physics.uav_positions(), env.task.step_count
    with pytest.raises(flock_mj.ActionError) as info:
        env.step(action)
    message = str(info.value)
    assert isinstance(info.value, ValueError)
    assert named in message, message
    assert "(3, 2)" in message and all(r in message for r in RANGES), message
    # A rejected action changes nothing, and the environment steps on.
    np.testing.assert_array_equal(env.physics.uav_positions(), before[0])
    assert env.task.step_count == before[1]
    assert env.step(np.zeros((3, 2))).mid()


def test_out_of_range_actions_are_clipped_not_rejected() -> None:
    env = make("navigate_open", 32)
    env.step(np.array([[0.0, 1.0], [0.0, 1.0], [0.0, 0.0]]))
    speed = env.physics.uav_speeds()
    env.step(np.array([[9.0, 9.0], [-9.0, -9.0], [0.0, 0.0]]))
    expected = np.clip(speed + np.array([1.0, -1.0, 0.0]), 0.0, 10.0)
    np.testing.assert_allclose(env.physics.uav_speeds(), expected)


def _raises(match: str, task: str = "navigate", task_kwargs: dict[str, Any] | None = None,
            environment_kwargs: dict[str, Any] | None = None,
            error: type[Exception] = flock_mj.ConfigError) -> str:
    with pytest.raises(ValueError, match=match) as info:
        flock_mj.load(task, task_kwargs, environment_kwargs)
    assert isinstance(info.value, error)
    return str(info.value)


def test_unknown_task_name() -> None:
    message = _raises("unknown task 'navigate_city'", "navigate_city")
    assert all(repr(name) in message for name in flock_mj.ALL_TASKS)


@pytest.mark.parametrize("task", ["navigate", "navigate_open"])
@pytest.mark.parametrize(("kwargs", "unknown", "allowed"), [
    ({"seed": 1}, "seed", ("random", "num_uavs", "protocol", "world", "reward")),
    ({"world": {"foo": 1}}, "foo", ("side", "num_buildings", "min_start_target_distance")),
    ({"uav": {"speed": 1}}, "speed", ("max_speed", "rangefinder_range")),
    ({"reward": {"shape": "peaked"}}, "shape", ("mutual_shape", "step_penalty")),
])
def test_unknown_keys(task: str, kwargs: dict[str, Any], unknown: str,
                      allowed: tuple[str, ...]) -> None:
    message = _raises(re.escape(f"['{unknown}']"), task, kwargs)
    assert "allowed" in message and all(f"'{a}'" in message for a in allowed), message


def test_unknown_environment_kwargs() -> None:
    message = _raises(re.escape("['n_steps']"), environment_kwargs={"n_steps": 3})
    assert "'time_limit'" in message


@pytest.mark.parametrize(("kwargs", "named", "allowed"), [
    ({"num_uavs": 0}, "num_uavs = 0", "[1, inf]"),
    ({"num_uavs": -3}, "num_uavs = -3", "[1, inf]"),
    ({"num_uavs": 2.5}, "num_uavs = 2.5", "[1, inf]"),
    ({"num_uavs": "3"}, "num_uavs = '3'", "[1, inf]"),
    ({"num_uavs": True}, "num_uavs = True", "[1, inf]"),
    ({"protocol": "III"}, "protocol = 'III'", "['I', 'II']"),
    ({"reward": {"mutual_shape": "flat"}}, "mutual_shape = 'flat'", "['printed', 'peaked']"),
    ({"arrival_radius": -1.0}, "arrival_radius = -1.0", "(0.0, inf]"),
    ({"neighbour_scale": 0.0}, "neighbour_scale = 0.0", "(0.0, inf]"),
    ({"world": {"side": -5.0}}, "side = -5.0", "(0.0, inf]"),
    ({"world": {"side": math.nan}}, "side = nan", "(0.0, inf]"),
    ({"world": {"num_buildings": -1}}, "num_buildings = -1", "[0, inf]"),
    ({"world": {"edge_margin": -1.0}}, "edge_margin = -1.0", "[0.0, inf]"),
    ({"world": {"radius_range": (30.0, 10.0)}}, "radius_range[1] = 10.0", "[30.0, inf]"),
    ({"world": {"heading_noise": 4.0}}, "heading_noise = 4.0", "[0.0, 3.14"),
    ({"uav": {"max_speed": -10.0}}, "max_speed = -10.0", "(0.0, inf]"),
    ({"uav": {"num_rangefinders": 0}}, "num_rangefinders = 0", "[1, inf]"),
    ({"num_neighbours": 65}, "num_neighbours = 65", "[0, 64]"),
    ({"reward": {"too_close": -1.0}}, "too_close = -1.0", "(0.0, inf]"),
    ({"reward": {"too_far": 5.0}}, "too_far = 5.0", "[10.0, inf]"),
    ({"world": 5}, "got 5", "mapping"),
])
def test_bad_values(kwargs: dict[str, Any], named: str, allowed: str) -> None:
    message = _raises(re.escape(named), task_kwargs=kwargs)
    assert allowed in message, message


@pytest.mark.parametrize("time_limit", [0, -5, math.inf, "500"])
def test_bad_time_limit(time_limit: Any) -> None:
    message = _raises("time_limit", environment_kwargs={"time_limit": time_limit})
    assert repr(time_limit) in message and "[1.0, inf]" in message


def test_config_instances_are_accepted() -> None:
    world = WorldConfig(num_buildings=0, side=900.0, min_start_target_distance=500.0)
    for task in flock_mj.ALL_TASKS:
        env = flock_mj.load(task, {"random": 0, "world": world})
        assert env.task.config.world == world


def test_open_task_keeps_its_world_defaults_under_a_partial_world() -> None:
    env = flock_mj.load("navigate_open", {"random": 0, "world": {"start_spacing": 30.0}})
    assert env.task.config.world.num_buildings == 0
    assert env.task.config.world.start_spacing == 30.0


def test_impossible_start_and_target() -> None:
    message = _raises("cannot place start and target", task_kwargs={
        "world": {"side": 300.0, "min_start_target_distance": 800.0}},
        error=flock_mj.WorldError)
    assert "side=300.0" in message and "min_start_target_distance=800.0" in message


def test_impossible_building_count() -> None:
    message = _raises("placed only", task_kwargs={"world": {"num_buildings": 5000}},
                      error=flock_mj.WorldError)
    assert "num_buildings=5000" in message


def test_every_error_is_caught_as_value_error_or_flock_error() -> None:
    """What users catch: each kind of bad input raised through the public API is both a
    ValueError and a FlockError (a behaviour, not a restatement of the class tree)."""
    env = flock_mj.load("navigate", {"random": 0})
    env.reset()
    cases = [lambda: flock_mj.load("navigate", {"num_uavs": 0}),
             lambda: flock_mj.load("navigate", {"world": {"num_buildings": 5000}}),
             lambda: env.step(np.full((3, 2), np.nan)),
             lambda: flock_mj.load_vector("navigate", 0)]
    for case in cases:
        for kind in (ValueError, flock_mj.FlockError):
            with pytest.raises(kind):
                case()
