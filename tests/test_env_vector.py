"""The vector environment: environment b equals the single environment of seed s + b."""

from __future__ import annotations

import numpy as np
import pytest

import flock_mj


def _actions(rng: np.random.Generator, b: int, k: int) -> np.ndarray:
    return np.stack([rng.uniform(-0.4, 0.4, (b, k)), rng.uniform(-0.5, 0.7, (b, k))], axis=-1)


@pytest.mark.parametrize(("num_envs", "num_uavs", "task", "extra", "threads"), [
    (3, 3, "navigate", {}, 2), (2, 7, "navigate", {"protocol": "II", "num_neighbours": 4}, 2),
    (4, 2, "navigate_open", {}, 2), (3, 5, "navigate", {}, 1)])
def test_each_environment_equals_the_single_one(num_envs, num_uavs, task, extra, threads
                                                ) -> None:
    """On one thread or two (each steps a share of the flocks, `kernels.step_batch`)."""
    kwargs = {"num_uavs": num_uavs, **extra}
    env_kwargs = {"time_limit": 60}
    venv = flock_mj.load_vector(task, num_envs, {**kwargs, "random": 5}, env_kwargs,
                                threads=threads)
    singles = [flock_mj.load(task, {**kwargs, "random": 5 + b}, env_kwargs)
               for b in range(num_envs)]
    vts = venv.reset()
    sts = [e.reset() for e in singles]
    rng = np.random.default_rng(0)
    firsts = 0
    for step in range(200):
        for b, ts in enumerate(sts):
            assert vts.step_type[b] == ts.step_type, (step, b)
            # d.time counts the control steps, as the single environment's `count_step` does
            assert venv.envs[b].physics.time() == singles[b].physics.time(), (step, b)
            for key, value in ts.observation.items():
                np.testing.assert_array_equal(vts.observation[key][b], value, f"{key} {b}")
            if not ts.first():
                np.testing.assert_array_equal(vts.reward[b], ts.reward)
                assert vts.discount[b] == ts.discount
        actions = _actions(rng, num_envs, num_uavs)
        vts = venv.step(actions)
        sts = [e.step(actions[b]) for b, e in enumerate(singles)]
        firsts += int(vts.first().sum())
    assert firsts >= num_envs  # every environment went through at least one episode end
    for b, outcome in enumerate(venv.outcomes()):
        np.testing.assert_array_equal(outcome.finish_step, singles[b].task.outcome().finish_step)
    venv.close()


def test_inactive_environments_are_left_as_they_are() -> None:
    """`step(actions, active)`: an active environment steps as its single environment does
    (restarting when its episode had ended); an inactive one is not stepped nor restarted and
    repeats its last step type with reward 0, discount 1 and the same observation."""
    num_envs, num_uavs = 3, 3
    env_kwargs = {"time_limit": 6}
    venv = flock_mj.load_vector("navigate", num_envs, {"num_uavs": num_uavs, "random": 8},
                                env_kwargs)
    singles = [flock_mj.load("navigate", {"num_uavs": num_uavs, "random": 8 + b}, env_kwargs)
               for b in range(num_envs)]
    vts = venv.reset()
    sts = [e.reset() for e in singles]
    rng = np.random.default_rng(1)
    skipped = paused_lasts = 0
    for step in range(240):
        active = rng.random(num_envs) < 0.6
        actions = _actions(rng, num_envs, num_uavs)
        before = vts
        vts = venv.step(actions, active=active)
        for b, e in enumerate(singles):
            if active[b]:
                sts[b] = e.step(actions[b])
                ts = sts[b]
                assert vts.step_type[b] == ts.step_type, (step, b)
                if not ts.first():
                    np.testing.assert_array_equal(vts.reward[b], ts.reward)
                    assert vts.discount[b] == ts.discount
            else:
                skipped += 1
                paused_lasts += int(before.last()[b])
                assert vts.step_type[b] == before.step_type[b], (step, b)
                assert (vts.reward[b] == 0).all() and vts.discount[b] == 1.0
            for key, value in sts[b].observation.items():
                np.testing.assert_array_equal(vts.observation[key][b], value, f"{key} {b}")
    assert skipped > 100 and paused_lasts > 0  # inactive rows, some of them at an episode's end
    venv.close()


def test_bad_input_names_the_value() -> None:
    with pytest.raises(ValueError, match="num_envs = 0; allowed"):
        flock_mj.load_vector("navigate", 0)
    with pytest.raises(ValueError, match=r"random = 1\.5; allowed"):
        flock_mj.load_vector("navigate", 2, {"random": 1.5})
    venv = flock_mj.load_vector("navigate", 3, {"num_uavs": 2, "random": 1})
    venv.reset()
    with pytest.raises(flock_mj.ActionError, match=r"shape \(3, 2\); allowed: a \(3, 2, 2\)"):
        venv.step(np.zeros((3, 2)))
    bad = np.zeros((3, 2, 2))
    bad[1, 0, 1] = np.nan
    with pytest.raises(flock_mj.ActionError, match=r"environments \[1\]"):
        venv.step(bad)
    with pytest.raises(ValueError, match=r"active has dtype int64 and shape \(3,\); allowed: "
                                         r"a bool array of shape \(3,\)"):
        venv.step(np.zeros((3, 2, 2)), active=np.ones(3, np.int64))
    with pytest.raises(ValueError, match=r"shape \(2,\); allowed"):
        venv.step(np.zeros((3, 2, 2)), active=np.ones(2, bool))
    venv.close()


def test_a_flock_switched_to_the_sensors_senses_with_them() -> None:
    """The vector env steps its flocks in one compiled call per thread (`kernels.step_batch`); a
    flock switched to MuJoCo's sensors (`physics.use_sensors()`), here in mid-flight after
    the vector env has stepped on the rays, is sensed by them from then on: its raw readings
    are the sensors' (the range where the culled rays read -1)."""
    kwargs = {"num_uavs": 4}
    venv = flock_mj.load_vector("navigate", 2, {**kwargs, "random": 3})
    singles = [flock_mj.load("navigate", {**kwargs, "random": 3 + b}) for b in range(2)]
    venv.reset()
    for e in singles:
        e.reset()
    rays_single = flock_mj.load("navigate", {**kwargs, "random": 4})
    rays_single.reset()
    actions = np.zeros((2, 4, 2))
    actions[..., 1] = 0.3
    differ = 0
    for step in range(40):
        if step == 3:
            venv.envs[1].physics.use_sensors()
            singles[1].physics.use_sensors()
        venv.step(actions)
        for b, e in enumerate(singles):
            e.step(actions[b])
            np.testing.assert_array_equal(venv.envs[b].physics.data.sensordata,
                                          e.physics.data.sensordata)
        rays_single.step(actions[1])
        differ += int((rays_single.physics.data.sensordata
                       != singles[1].physics.data.sensordata).any())
    assert venv.envs[0].physics.sensing == "rays"
    assert differ > 0  # the rays' and the sensors' raw readings told apart on this flight
    venv.close()
