"""The Gymnasium adapter: Gymnasium's env checker, the registered id, and one UAV's episode
against the dm_control environment it wraps."""

from __future__ import annotations

import importlib
import sys
import warnings

import numpy as np
import pytest

import flock_mj

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from flock_mj.adapters import gymnasium as fgym  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(fgym.ENV_IDS))
def test_check_env_passes_without_warnings(env_id: str) -> None:
    env = gymnasium.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # includes its not-reused-observations and render checks
    assert [str(w.message) for w in caught] == []
    assert env.unwrapped.env.task.config.num_uavs == 1


def test_episode_matches_the_dm_control_env() -> None:
    """Same city, same actions: observations, rewards and the ending equal the wrapped env's."""
    env = fgym.FlockEnv(environment_kwargs={"time_limit": 40})
    reference = flock_mj.load("navigate", {"num_uavs": 1, "random": 5}, {"time_limit": 40})
    obs, _ = env.reset(seed=5)
    ts = reference.reset()
    np.testing.assert_array_equal(obs, ts.observation["state"][0])
    rng = np.random.default_rng(0)
    done = False
    while not done:
        action = env.action_space.sample() if rng.random() < 0.5 else np.array([0.0, 1.0])
        obs, reward, terminated, truncated, info = env.step(action)
        ts = reference.step(action[None])
        np.testing.assert_array_equal(obs, ts.observation["state"][0])
        assert reward == ts.reward[0]
        done = terminated or truncated
        assert done == ts.last()
    flying = ts.observation["active"][0] > 0.5
    assert truncated == flying and terminated == (not flying)
    outcome = reference.task.outcome()
    assert info == {"arrived": bool(outcome.arrived[0]), "crashed": bool(outcome.crashed[0])}


def test_arrival_terminates() -> None:
    env = gymnasium.make("flock_mj/NavigateOpen-v0")
    policy = flock_mj.load_policy("greedy")
    env.reset(seed=0)
    raw = env.unwrapped.env
    terminated = truncated = False
    steps = 0
    while not (terminated or truncated):
        action = policy(raw.task.get_observation(raw.physics))[0]
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
    assert terminated and info["arrived"] and not info["crashed"]
    assert steps == raw.task.outcome().finish_step[0]


def test_bad_input() -> None:
    with pytest.raises(flock_mj.ConfigError, match=r"num_uavs = 3 .*allowed: 1"):
        fgym.FlockEnv(task_kwargs={"num_uavs": 3})
    env = fgym.FlockEnv()
    env.reset(seed=0)
    with pytest.raises(flock_mj.ActionError, match=r"shape \(3,\); allowed: \(2,\)"):
        env.step(np.zeros(3))
    with pytest.raises(flock_mj.ActionError):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(flock_mj.ActionError, match="not numeric"):
        env.step("left")


def test_missing_extra_names_the_pip_command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "gymnasium", None)
    monkeypatch.delitem(sys.modules, "flock_mj.adapters.gymnasium")
    monkeypatch.delitem(sys.modules, "flock_mj.adapters.common", raising=False)
    with pytest.raises(ImportError, match=r"pip install 'flock_mj\[gymnasium\]'"):
        importlib.import_module("flock_mj.adapters.gymnasium")
