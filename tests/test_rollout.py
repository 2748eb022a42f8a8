"""run_episode and Recording: the recording round-trips through .npz with the task's outcome,
old files are refused clearly, and the cohesion radius is the task's too_far distance."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import flock_mj
from flock_mj.baselines.controllers import GreedyController
from flock_mj.errors import ConfigError
from flock_mj.evaluation.rollout import Recording, run_episode


def _root(parent: dict[int, int], i: int) -> int:
    while parent[i] != i:
        i = parent[i]
    return i


def _cohesion(rec: Recording, radius: float) -> float:
    """Fraction of states with >= 2 flying UAVs whose proximity graph is connected
    (union-find over the pairs)."""
    connected = multi = 0
    for pos, active in zip(rec.positions, rec.active, strict=True):
        idx = [int(i) for i in np.flatnonzero(active)]
        if len(idx) < 2:
            continue
        parent = {i: i for i in idx}
        for a in idx:
            for b in idx:
                if a < b and np.hypot(*(pos[a] - pos[b])) <= radius:
                    parent[_root(parent, a)] = _root(parent, b)
        multi += 1
        connected += len({_root(parent, i) for i in idx}) == 1
    return connected / multi


def test_recording_round_trips_with_its_outcome(tmp_path: Path) -> None:
    env = flock_mj.load("navigate", {"num_uavs": 3, "random": 4},
                        environment_kwargs={"time_limit": 60})
    result, rec = run_episode(env, GreedyController(), seed=4, record=True)
    assert rec is not None
    outcome = env.task.outcome()
    assert rec.crashed.sum() == result.crashed and rec.arrived.sum() == result.arrived
    np.testing.assert_array_equal(rec.finish_step, outcome.finish_step)
    path = tmp_path / "rec.npz"
    rec.save(path)
    back = Recording.load(path)
    for field in dataclasses.fields(Recording):
        np.testing.assert_array_equal(getattr(back, field.name), getattr(rec, field.name))
    assert isinstance(back.seed, int) and isinstance(back.protocol, str)
    # A file without the outcome (written before it was stored) is refused by name.
    with np.load(path) as z:
        old = {k: z[k] for k in z.files if k not in ("arrived", "finish_step")}
    np.savez(tmp_path / "old.npz", **old)
    with pytest.raises(ConfigError, match=r"arrived.*finish_step"):
        Recording.load(tmp_path / "old.npz")


@pytest.mark.parametrize("too_far", [12.0, 50.0])
def test_cohesion_uses_the_tasks_too_far_radius(too_far: float) -> None:
    env = flock_mj.load("navigate_open", {"num_uavs": 4, "random": 1,
                                          "reward": {"too_far": too_far}},
                        environment_kwargs={"time_limit": 80})
    result, rec = run_episode(env, GreedyController(), record=True)
    assert rec is not None
    assert result.cohesion == pytest.approx(_cohesion(rec, too_far))
    assert result.cohesion != pytest.approx(_cohesion(rec, 62.0 - too_far))  # it matters here


def test_smoothness_metrics_against_the_applied_actions() -> None:
    """Steering change and speed change recomputed from the actions the UAVs flew."""
    import numpy as np

    import flock_mj
    from flock_mj.evaluation.rollout import EpisodeMeter

    env = flock_mj.load("navigate_open", {"num_uavs": 3, "random": 4}, {"time_limit": 30})
    rng = np.random.default_rng(4)
    actions = np.stack([rng.uniform(-0.5, 0.5, (30, 3)), rng.uniform(-0.8, 0.8, (30, 3))], -1)
    ts = env.reset()
    meter = EpisodeMeter(3, 50.0)
    meter.observe(ts.observation)
    speeds = [ts.observation["speed"]]
    for a in actions:
        ts = env.step(a)
        meter.step(ts.observation, ts.reward, env.task.reward_term_totals())
        speeds.append(ts.observation["speed"])
        if ts.last():
            break
    n = len(speeds) - 1
    assert env.task.outcome().finish_step.max() < 0  # nobody finished: every row counts
    expected_steer = np.abs(np.diff(actions[:n, :, 0], axis=0)).mean()
    expected_speed = np.abs(np.diff(np.array(speeds), axis=0)).mean()
    result = meter.result(env.task.outcome(), n)
    assert result.steer_change == pytest.approx(expected_steer, rel=1e-9)
    assert result.speed_change == pytest.approx(expected_speed, rel=1e-9)
