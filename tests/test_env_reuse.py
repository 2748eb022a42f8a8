"""A model compiled once and reused across resets flies exactly like one compiled per city; and
copies and pickles of the physics and of a whole environment carry on identically."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from env_helpers import assert_same_time_step

import flock_mj
from flock_mj.env.mjcf import build_xml
from flock_mj.env.physics import FlockPhysics
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.task import Navigate
from flock_mj.env.world import generate_city

MODEL_FIELDS = ("geom_pos", "geom_size", "geom_rbound", "geom_aabb", "geom_rgba", "site_pos",
                "site_size", "site_rgba")
"""Everything `load_city` writes, and the compiler derives from the XML."""


def _actions(seed: int, k: int, steps: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-0.3, 0.3, (steps, k)), rng.uniform(-0.4, 0.6, (steps, k))],
                    axis=-1)


@pytest.mark.parametrize("num_uavs", [3, 7])
def test_reused_model_equals_freshly_compiled_for_500_steps(num_uavs: int) -> None:
    reused = flock_mj.load("navigate", {"num_uavs": num_uavs, "random": 11})
    for _ in range(4):  # several cities written into the model first
        reused.reset()
    before = reused.task.random.get_state()
    ts_reused = reused.reset()
    config = reused.task.config
    rng = np.random.RandomState()
    rng.set_state(before)
    city = generate_city(config.world, num_uavs, config.arrival_radius, rng)
    # A model compiled from XML that holds this city, with a task drawing the same city.
    physics = FlockPhysics.for_layout(config.layout(), city)
    compiled = {f: getattr(physics.model.ptr, f).copy() for f in MODEL_FIELDS}
    task_rng = np.random.RandomState()
    task_rng.set_state(before)
    fresh = FlockEnvironment(physics, Navigate(config, random=task_rng), time_limit=500)
    ts_fresh = fresh.reset()
    for f in MODEL_FIELDS:  # writing the city reproduces what the compiler derived
        np.testing.assert_array_equal(getattr(physics.model.ptr, f), compiled[f], f)
        np.testing.assert_array_equal(getattr(reused.physics.model.ptr, f), compiled[f], f)
    assert_same_time_step(ts_reused, ts_fresh)
    # 500 steps, across episode ends: later episodes write new cities into both models.
    episodes = 1
    for action in _actions(3, num_uavs, 500):
        ts_reused, ts_fresh = reused.step(action), fresh.step(action)
        assert_same_time_step(ts_reused, ts_fresh)
        episodes += ts_reused.first()
    assert episodes >= 2


def test_each_physics_of_a_layout_is_its_own_copy_of_one_compile() -> None:
    """`for_layout` without a city copies the layout's model, compiled once per process: each
    copy is the model the XML compiles to, and writing one leaves the others and the kept
    model as they were."""
    config = flock_mj.load("navigate", {"num_uavs": 3, "random": 2}).task.config
    layout = config.layout()
    a, b = FlockPhysics.for_layout(layout), FlockPhysics.for_layout(layout)
    compiled = FlockPhysics.from_xml_string(build_xml(layout))
    compiled.attach(layout, None)
    assert a.model.to_bytes() == compiled.model.to_bytes()
    city = generate_city(config.world, 3, config.arrival_radius, np.random.RandomState(4))
    a.load_city(city, 5.0)
    assert a.model.to_bytes() != compiled.model.to_bytes()  # the city is in a's slots
    assert b.model.to_bytes() == compiled.model.to_bytes()
    # and the model kept for the layout was not written: a physics built after it is the XML's
    assert FlockPhysics.for_layout(layout).model.to_bytes() == compiled.model.to_bytes()


def _continue_identically(a: FlockEnvironment, b: FlockEnvironment, k: int) -> None:
    for action in _actions(5, k, 30):
        assert_same_time_step(a.step(action), b.step(action))


@pytest.mark.parametrize("how", ["copy", "pickle"])
def test_physics_copies_keep_read_outs_and_steps(how: str) -> None:
    env = flock_mj.load("navigate", {"num_uavs": 5, "random": 4})
    env.reset()
    for action in _actions(1, 5, 20):
        env.step(action)
    physics = env.physics
    twin = physics.copy() if how == "copy" else pickle.loads(pickle.dumps(physics))
    for name in ("uav_positions", "uav_headings", "uav_speeds", "uav_active", "rangefinders",
                 "buildings", "tall_buildings", "target_position", "raw_rangefinders"):
        np.testing.assert_array_equal(getattr(twin, name)(), getattr(physics, name)(), name)
    pos = physics.uav_positions() + 3.0
    for p in (physics, twin):
        p.set_uav_state(pos, np.zeros(5), np.zeros(5))
        p.sense()
    np.testing.assert_array_equal(twin.rangefinders(), physics.rangefinders())


def test_pickled_environment_continues_mid_episode() -> None:
    env = flock_mj.load("navigate", {"num_uavs": 5, "random": 6})
    env.reset()
    for action in _actions(2, 5, 25):
        env.step(action)
    twin = pickle.loads(pickle.dumps(env))
    _continue_identically(env, twin, 5)
    # and into the next episodes: the cities' random state travelled too
    for _ in range(2):
        assert_same_time_step(env.reset(), twin.reset())
