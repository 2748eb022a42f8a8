"""The PettingZoo adapter: PettingZoo's own API, seed, max-cycles and render tests, plus the
finishing rules checked against the dm_control environment's outcome."""

from __future__ import annotations

import functools
import importlib
import sys
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

import flock_mj

pytest.importorskip("pettingzoo")
from pettingzoo.test import (
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
)
from pettingzoo.utils.conversions import parallel_to_aec

from flock_mj.adapters import pettingzoo as fpz

SMALL = {"num_uavs": 3}


def test_parallel_api() -> None:
    parallel_api_test(fpz.parallel_env(task_kwargs=SMALL, environment_kwargs={"time_limit": 60}),
                      num_cycles=100)


def test_parallel_seed() -> None:
    parallel_seed_test(lambda: fpz.parallel_env(task_kwargs=SMALL,
                                                environment_kwargs={"time_limit": 60}))


def _seeded_parallel_env(**kwargs: Any) -> fpz.FlockParallelEnv:
    env = fpz.parallel_env(task_kwargs={**SMALL, "random": 0}, **kwargs)
    for i, agent in enumerate(env.possible_agents):
        env.action_space(agent).seed(i)
    return env


def test_max_cycles() -> None:
    """PettingZoo's test samples random actions and asserts that most agents live through
    max_cycles = 4. Random actions sometimes crash two of three UAVs into each other within 4
    steps (unseeded, this test failed now and then), so it runs on one seeded city and seeded
    action spaces."""
    max_cycles_test(SimpleNamespace(
        parallel_env=_seeded_parallel_env,
        env=lambda **kwargs: parallel_to_aec(_seeded_parallel_env(**kwargs))))


def test_render_through_aec() -> None:
    def make(render_mode: str | None = None) -> object:
        # render_test builds one env with "human" only to read metadata["render_modes"].
        return fpz.env(task_kwargs=SMALL, render_mode=None if render_mode == "human"
                       else render_mode)

    render_test(make)


def test_render_with_the_flock_renderer() -> None:
    from flock_mj.viz.rendering import FlockRenderer

    env = fpz.parallel_env(task_kwargs=SMALL, render_mode="rgb_array",
                           renderer=functools.partial(FlockRenderer, camera="top", width=160,
                                                      height=120))
    env.reset(seed=0)
    first = env.render()
    env.step({a: np.array([0.0, 1.0]) for a in env.agents})
    second = env.render()
    env.close()
    assert first is not None and second is not None
    assert first.shape == (120, 160, 3) and first.dtype == np.uint8
    assert not np.array_equal(first, second)  # the UAVs moved (and their trails grew)


def test_reset_seed_draws_the_city_of_that_seed() -> None:
    env = fpz.parallel_env(task_kwargs=SMALL)
    for seed in (3, 11):
        obs, infos = env.reset(seed=seed)
        expected = flock_mj.load("navigate", {**SMALL, "random": seed}).reset()
        got = np.stack([obs[a] for a in env.possible_agents])
        np.testing.assert_array_equal(got, expected.observation["state"])
        assert set(infos) == set(env.possible_agents)


def _fly(env: fpz.FlockParallelEnv, seed: int) -> list[tuple[dict, dict, dict]]:
    """Flies the shipped policy; per step (terminations, truncations, rewards)."""
    policy = flock_mj.load_policy("protocol1")
    obs, _ = env.reset(seed=seed)
    steps = []
    while env.agents:
        state = np.stack([obs[a] for a in env.agents])
        action = policy({"state": state})
        obs, rewards, terms, truncs, _ = env.step(dict(zip(env.agents, action, strict=True)))
        steps.append((terms, truncs, rewards))
    return steps


@pytest.mark.parametrize("limit", [500, 20])  # UAVs finish; the time runs out first
def test_finished_uavs_terminate_once_then_leave(limit: int) -> None:
    """Each UAV is terminated at its finish step (the env's own record) or truncated at the
    time limit, exactly once, and is absent from every later step."""
    env = fpz.parallel_env(task_kwargs={"num_uavs": 5}, environment_kwargs={"time_limit": limit})
    seen_term = seen_trunc = 0
    steps = _fly(env, seed=0)
    outcome = env.env.task.outcome()
    for i, agent in enumerate(env.possible_agents):
        present = [s for s, (terms, _, _) in enumerate(steps, 1) if agent in terms]
        ended = [s for s, (terms, truncs, _) in enumerate(steps, 1)
                 if agent in terms and (terms[agent] or truncs[agent])]
        assert len(ended) == 1 and present == list(range(1, ended[0] + 1))
        terminated, truncated = steps[ended[0] - 1][0][agent], steps[ended[0] - 1][1][agent]
        if outcome.finish_step[i] > 0:
            assert ended[0] == outcome.finish_step[i] and terminated and not truncated
            seen_term += 1
        else:
            assert ended[0] == limit and truncated and not terminated
            seen_trunc += 1
    assert (seen_term if limit == 500 else seen_trunc) > 0, (seen_term, seen_trunc)


def test_rewards_are_the_envs_per_uav_rewards() -> None:
    env = fpz.parallel_env(task_kwargs=SMALL)
    reference = flock_mj.load("navigate", {**SMALL, "random": 4})
    env.reset(seed=4)
    reference.reset()
    action = np.array([[0.1, 0.5], [-0.2, 1.0], [0.0, -0.3]])
    for _ in range(5):
        _, rewards, *_ = env.step(dict(zip(env.possible_agents, action, strict=True)))
        ts = reference.step(action)
        np.testing.assert_array_equal([rewards[a] for a in env.possible_agents], ts.reward)


def test_spaces() -> None:
    env = fpz.parallel_env(task_kwargs=SMALL)
    space = env.action_space("uav_1")
    assert space is env.action_space("uav_1") and space is not env.action_space("uav_0")
    np.testing.assert_allclose(space.high, [np.pi / 4, 1.0], rtol=1e-6)
    assert env.observation_space("uav_2").shape == (17,)
    assert env.observation_space("uav_2").dtype == np.float32
    with pytest.raises(flock_mj.ConfigError, match=r"uav_7.*allowed.*uav_0"):
        env.observation_space("uav_7")


def test_bad_actions_name_the_allowed_agents() -> None:
    env = fpz.parallel_env(task_kwargs=SMALL, environment_kwargs={"time_limit": 5})
    env.reset(seed=0)
    good = {a: np.zeros(2) for a in env.agents}
    with pytest.raises(flock_mj.ActionError, match=r"unknown agent ids \['drone'\].*uav_0"):
        env.step({**good, "drone": np.zeros(2)})
    with pytest.raises(flock_mj.ActionError, match=r"no action for live agents \['uav_2'\]"):
        env.step({"uav_0": np.zeros(2), "uav_1": np.zeros(2)})
    with pytest.raises(flock_mj.ActionError, match=r"uav_1.*two numbers"):
        env.step({**good, "uav_1": np.zeros(3)})
    while env.agents:
        env.step({a: np.zeros(2) for a in env.agents})
    with pytest.raises(flock_mj.ActionError, match="reset"):
        env.step(good)


def test_actions_for_finished_agents_are_refused() -> None:
    env = fpz.parallel_env(task_kwargs=SMALL)
    steps = 0  # fly the shipped policy until the first UAV arrives or crashes
    policy = flock_mj.load_policy("protocol1")
    obs, _ = env.reset(seed=0)
    while len(env.agents) == 3 and steps < 500:
        action = policy({"state": np.stack([obs[a] for a in env.agents])})
        obs, *_ = env.step(dict(zip(env.agents, action, strict=True)))
        steps += 1
    gone = sorted(set(env.possible_agents) - set(env.agents))
    assert gone, "no UAV finished"
    with pytest.raises(flock_mj.ActionError, match=rf"finished agents \['{gone[0]}'\].*live"):
        env.step({a: np.zeros(2) for a in [*env.agents, gone[0]]})


def test_bad_render_mode_and_max_cycles_conflict() -> None:
    with pytest.raises(flock_mj.ConfigError, match=r"render_mode = 'human'.*rgb_array"):
        fpz.parallel_env(render_mode="human")
    with pytest.raises(flock_mj.ConfigError, match="max_cycles = 4"):
        fpz.parallel_env(max_cycles=4, environment_kwargs={"time_limit": 9})


def test_missing_extra_names_the_pip_command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pettingzoo", None)
    monkeypatch.delitem(sys.modules, "flock_mj.adapters.pettingzoo")
    with pytest.raises(ImportError, match=r"pip install 'flock_mj\[pettingzoo\]'"):
        importlib.import_module("flock_mj.adapters.pettingzoo")


LARGE = {"num_uavs": 5, "num_neighbours": 3}


def test_large_flock_observation_is_a_dict() -> None:
    parallel_api_test(fpz.parallel_env(task_kwargs=LARGE, environment_kwargs={"time_limit": 40}),
                      num_cycles=50)
    env = fpz.parallel_env(task_kwargs=LARGE)
    space = env.observation_space("uav_4")
    assert sorted(space.spaces) == ["neighbour_mask", "neighbours", "state"]
    assert space["neighbours"].shape == (3, 5) and space["neighbour_mask"].shape == (3,)
    obs, _ = env.reset(seed=3)
    reference = flock_mj.load("navigate", {**LARGE, "random": 3})
    ts = reference.reset()
    for i, agent in enumerate(env.possible_agents):
        assert space.contains(obs[agent])
        for key in ("state", "neighbours", "neighbour_mask"):
            np.testing.assert_array_equal(obs[agent][key], ts.observation[key][i])
    assert ts.observation["neighbour_mask"].sum() > 0  # the check above compared real slots


@pytest.mark.parametrize(("versioned", "task"), [("navigate_v0", "navigate"),
                                                 ("navigate_open_v0", "navigate_open")])
def test_versioned_names_build_their_task_and_pickle(versioned, task):
    import pickle

    module = getattr(fpz, versioned)
    par = module.parallel_env(task_kwargs=SMALL)
    assert par.metadata["name"] == f"flock_mj_{versioned}"
    obs, _ = par.reset(seed=4)
    reference = fpz.parallel_env(task, SMALL)
    expected, _ = reference.reset(seed=4)
    for agent in par.agents:
        np.testing.assert_array_equal(obs[agent], expected[agent])
    clone = pickle.loads(pickle.dumps(par))
    actions = {a: np.array([0.1, 0.5]) for a in par.agents}
    assert pickle.dumps(clone.step(actions)) == pickle.dumps(par.step(actions))
    raw = module.raw_env(task_kwargs=SMALL)
    assert type(raw).__name__ != type(module.env(task_kwargs=SMALL)).__name__  # no wrapper
    raw.reset(seed=1)
    assert raw.agents == par.possible_agents
