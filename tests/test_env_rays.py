"""The ray kernel (`env.rays`, mj_multiRay per UAV) against MuJoCo's rangefinder sensors, the
definition of the nine distances: over many cities, flock sizes and steps, the same
observations, rewards and episodes, and the same readings wherever a hit lies within the
range."""

from __future__ import annotations

import numpy as np
import pytest
from env_helpers import assert_same_time_step
from numba.typed import List

import flock_mj
from flock_mj.env import rays

pytestmark = pytest.mark.skipif(not rays.AVAILABLE, reason="MuJoCo's C library not found")


def _pair(k: int, seed: int):
    fast = flock_mj.load("navigate", {"num_uavs": k, "random": seed})
    ref = flock_mj.load("navigate", {"num_uavs": k, "random": seed})
    return fast, ref


@pytest.mark.parametrize("k", [3, 7, 20, 50])
def test_rays_equal_the_rangefinder_sensors_over_cities_and_steps(k: int) -> None:
    within = beyond = 0
    for seed in range(4):
        fast, ref = _pair(k, seed)
        ts_fast, ts_ref = fast.reset(), ref.reset()
        ref.physics.use_sensors()
        assert (fast.physics.sensing, ref.physics.sensing) == ("rays", "sensors")
        rng = np.random.default_rng(seed)
        for _ in range(120):
            if ts_ref.last():
                ts_fast, ts_ref = fast.reset(), ref.reset()
            action = np.stack([rng.uniform(-0.4, 0.4, k), rng.uniform(-1.0, 1.0, k)], axis=1)
            ts_fast, ts_ref = fast.step(action), ref.step(action)
            assert_same_time_step(ts_fast, ts_ref)
            # The sensors' own readings: a hit closer than the range, bit for bit; a hit at or
            # beyond it the sensor reads as the range, the rays (culled) as -1.
            sensors = ref.physics.data.sensordata.reshape(k, -1)
            kernel = fast.physics.data.sensordata.reshape(k, -1)
            hit = (sensors >= 0) & (sensors < 100.0)
            np.testing.assert_array_equal(kernel[hit], sensors[hit])
            assert set(np.unique(kernel[~hit])) <= {-1.0, 100.0}
            np.testing.assert_array_equal(fast.physics.raw_rangefinders(),
                                          ref.physics.raw_rangefinders())
            within += int(hit.sum())
            beyond += int((sensors == 100.0).sum())
    assert within > 100 and beyond > 100  # both cases were exercised


def test_the_vector_env_senses_with_the_rays_on_its_threads() -> None:
    """Two sensing threads and one give the same steps (the kernel releases the GIL and keeps
    its scratch per flock)."""
    a = flock_mj.load_vector("navigate", 6, {"num_uavs": 7, "random": 5}, threads=2)
    b = flock_mj.load_vector("navigate", 6, {"num_uavs": 7, "random": 5}, threads=1)
    a.reset()
    b.reset()
    rng = np.random.default_rng(0)
    for _ in range(60):
        action = np.stack([rng.uniform(-0.4, 0.4, (6, 7)), rng.uniform(-1, 1, (6, 7))], -1)
        ta, tb = a.step(action), b.step(action)
        for key, value in tb.observation.items():
            np.testing.assert_array_equal(ta.observation[key], value, key)
    a.close()
    b.close()


def test_sense_steps_counts_d_time_as_count_step_does() -> None:
    """`rays.sense_steps` adds each flock's time step to its d.time inside the compiled call
    (`mj_getState`/`mj_setState` on d.time alone), as `count_step` adds it in Python. The
    task's time step of 1 s keeps every sum an integer, where no rounding could show, so here
    d.time starts at 0.1 and the steps are 0.1 and 0.3 s: 500 additions that round."""
    venv = flock_mj.load_vector("navigate", 2, {"num_uavs": 3, "random": 2}, threads=1)
    venv.reset()
    physics = [env.physics for env in venv.envs]
    arguments = List([p.ray_arguments for p in physics])
    steps = np.array([0.1, 0.3])
    for p in physics:
        p.data.time = 0.1
    expected = [0.1, 0.1]
    for _ in range(500):
        rays.sense_steps(arguments, steps, np.array([0, 1], np.int64))
        expected = [t + float(dt) for t, dt in zip(expected, steps, strict=True)]
    assert [p.data.time for p in physics] == expected
    assert expected[0] != 0.1 + 500 * 0.1  # the additions did round
    venv.close()


def test_bad_site_layouts_are_refused() -> None:
    env = flock_mj.load("navigate", {"num_uavs": 2, "random": 0})
    m, d = env.physics.model.ptr, env.physics.data.ptr
    with pytest.raises(ValueError, match="consecutive"):
        rays.RaySensor(m, d, np.array([[0, 2, 4]]), np.zeros((1, 3)), 100.0)
    first = m.site("uav_0/rf_0").id
    hull = m.site("uav_0/hull").id  # on the body, but not at the rangefinders' point
    nose = m.site("uav_0/nose").id
    assert nose == hull + 1
    with pytest.raises(ValueError, match="one point"):
        rays.RaySensor(m, d, np.array([[hull, nose]]), np.zeros((1, 2)), 100.0)
    rays.RaySensor(m, d, np.array([[first, first + 1]]), np.zeros((1, 2)), 100.0)
