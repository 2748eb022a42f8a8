"""Property-based checks (hypothesis): valid configs give finite observations inside their
specs; invalid configs and actions raise the library's errors, never another exception."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import flock_mj

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,  # the same examples each run
                    suppress_health_check=[HealthCheck.too_slow])

base_task = st.fixed_dictionaries({
    "num_uavs": st.integers(1, 12),
    "protocol": st.sampled_from(["I", "II"]),
    "arrival_radius": st.floats(5.0, 80.0),
    "num_neighbours": st.integers(0, 6),
    "random": st.integers(0, 2**31 - 1),
    "world": st.fixed_dictionaries({
        "num_buildings": st.integers(0, 60),
        "heading_noise": st.floats(0.0, math.pi),
    }),
    "uav": st.fixed_dictionaries({
        "num_rangefinders": st.integers(1, 12),
        "max_speed": st.floats(1.0, 30.0),
        "rangefinder_range": st.floats(20.0, 200.0),
    }),
})


@st.composite
def valid_task(draw):
    """A task whose departure speed is within the UAV's speed limit (else a ConfigError)."""
    task = draw(base_task)
    task["world"]["initial_speed"] = draw(st.floats(0.0, task["uav"]["max_speed"]))
    return task


@SETTINGS
@given(task=valid_task(), action_seed=st.integers(0, 2**16))
def test_valid_configs_give_finite_observations_inside_their_specs(task, action_seed) -> None:
    env = flock_mj.load("navigate", task, {"time_limit": 20})
    specs = env.observation_spec()
    spec = env.action_spec()
    rng = np.random.default_rng(action_seed)
    ts = env.reset()
    for _ in range(20):
        for key, value in ts.observation.items():
            assert np.all(np.isfinite(value)), key
            specs[key].validate(value)
        if ts.last():
            break
        ts = env.step(rng.uniform(spec.minimum, spec.maximum))


bad_value = st.one_of(
    st.tuples(st.just("num_uavs"), st.one_of(st.integers(-5, 0), st.floats(0.5, 3.5))),
    st.tuples(st.just("protocol"), st.text(max_size=3).filter(lambda s: s not in ("I", "II"))),
    st.tuples(st.just("arrival_radius"), st.floats(-100.0, 0.0)),
    st.tuples(st.just("num_neighbours"), st.integers(65, 1000) | st.integers(-9, -1)),
    st.tuples(st.just("no_such_field"), st.integers()),
    st.tuples(st.just("world"), st.floats(11.0, 1e6).map(lambda v: {"initial_speed": v})),
)


@SETTINGS
@given(bad=bad_value)
def test_invalid_configs_raise_config_error(bad) -> None:
    key, value = bad
    try:
        flock_mj.load("navigate", {key: value})
    except flock_mj.ConfigError as e:
        assert key in str(e) or "initial_speed" in str(e)
    else:
        raise AssertionError(f"{key}={value!r} was accepted")


bad_action = st.one_of(
    st.just(np.full((3, 2), np.nan)),
    st.just(np.array([[np.inf, 0.0], [0.0, 0.0], [0.0, 0.0]])),
    st.integers(1, 6).filter(lambda n: n != 3).map(lambda n: np.zeros((n, 2))),
    st.just(np.zeros((3, 3))),
    st.just("fly"),
    st.just([[None, 1], [0, 0], [0, 0]]),
)


@SETTINGS
@given(action=bad_action)
def test_invalid_actions_raise_action_error_and_change_nothing(action) -> None:
    env = flock_mj.load("navigate", {"random": 1})
    env.reset()
    before = env.physics.uav_positions()
    try:
        env.step(action)
    except flock_mj.ActionError:
        pass
    else:
        raise AssertionError(f"action {action!r} was accepted")
    np.testing.assert_array_equal(env.physics.uav_positions(), before)
    assert env.task.step_count == 0


@SETTINGS
@given(scale=st.floats(1.0, 50.0), seed=st.integers(0, 1000))
def test_out_of_range_actions_are_clipped_to_the_spec(scale, seed) -> None:
    """The documented clipping, and only it: the heading changes by at most max_steer."""
    env = flock_mj.load("navigate_open", {"random": seed, "num_uavs": 2})
    env.reset()
    spec = env.action_spec()
    heading, speed = env.physics.uav_headings(), env.physics.uav_speeds()
    action = np.random.default_rng(seed).uniform(-scale, scale, (2, 2))
    env.step(action)
    turn = np.angle(np.exp(1j * (env.physics.uav_headings() - heading)))
    expected = np.clip(action[:, 0], spec.minimum[:, 0], spec.maximum[:, 0])
    np.testing.assert_allclose(turn, expected, atol=1e-9)
    np.testing.assert_allclose(env.physics.uav_speeds(),
                               np.clip(speed + np.clip(action[:, 1], -1, 1), 0, 10), atol=1e-9)
