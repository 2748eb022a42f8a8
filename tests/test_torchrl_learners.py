"""MAPPO/IPPO and MASAC/ISAC on the TorchRL env: a tiny run trains, its exported actor flies
through load_policy with the stochastic actor's deterministic action, and bad configs fail at
once."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torchrl", reason="needs the extra: pip install flock_mj[torchrl]")

import torch
from tensordict import TensorDict

import flock_mj
from flock_mj.adapters import torchrl_ppo, torchrl_sac
from flock_mj.errors import ConfigError

TINY_PPO = torchrl_ppo.PPOConfig(frames=160, num_envs=4, rollout=20, epochs=1, minibatch=40,
                                 hidden=(16, 16), critic_hidden=16, time_limit=30)
TINY_SAC = torchrl_sac.SACConfig(frames=160, num_envs=4, rollout=20, updates_per_batch=5,
                                 batch_size=16, learning_starts=80, hidden=(16, 16),
                                 critic_hidden=16, time_limit=30)
RUNS = [(torchrl_ppo, dataclasses.replace(TINY_PPO, algorithm=a)) for a in torchrl_ppo.ALGORITHMS]
RUNS += [(torchrl_sac, dataclasses.replace(TINY_SAC, algorithm=a)) for a in torchrl_sac.ALGORITHMS]


@pytest.mark.slow
@pytest.mark.parametrize(("learner", "config"), RUNS, ids=lambda v: getattr(v, "algorithm", ""))
def test_tiny_run_trains_and_exports_a_flyable_policy(tmp_path, learner: Any,
                                                      config: Any) -> None:
    _, actor, _ = learner.build(config)
    before = [p.detach().clone() for p in actor.parameters()]
    actor, rows = learner.train(config)
    assert [r["frames"] for r in rows] == [80.0, 160.0]
    if learner is torchrl_sac:  # learning starts once 80 flock steps are stored
        assert [r["updates"] for r in rows] == [5.0, 10.0]
        assert rows[-1]["alpha"] != 1.0  # the temperature is learned
    assert any(not torch.equal(a, b) for a, b in zip(actor.parameters(), before, strict=True))
    path = learner.export_policy(actor, config, tmp_path / "policy.pt")
    policy = flock_mj.load_policy(str(path))
    env = flock_mj.load("navigate", {**policy.task_kwargs, "random": 3})
    obs = env.reset().observation
    td = TensorDict({("uav", "observation"): torch.as_tensor(obs["state"])[None]},
                    batch_size=[1])
    with torch.no_grad():
        actor.module[0](td)
    expected = torch.tanh(td["uav", "loc"])[0].numpy() * [np.pi / 4, 1.0]
    # float32 torch against float64 rows: within float32 rounding of the layer sums.
    np.testing.assert_allclose(policy(obs), expected, rtol=0, atol=1e-5)


@pytest.mark.slow
def test_two_seeded_sac_runs_are_identical() -> None:
    a, rows_a = torchrl_sac.train(TINY_SAC)
    b, rows_b = torchrl_sac.train(TINY_SAC)
    assert [r["return"] for r in rows_a] == [r["return"] for r in rows_b]
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))


@pytest.mark.parametrize("bad", [{"algorithm": "masac"}, {"frames": 0}, {"lr": -1.0},
                                 {"gamma": 1.5}])
def test_bad_ppo_configs_are_refused(bad):
    with pytest.raises(ConfigError):
        dataclasses.replace(TINY_PPO, **bad)


@pytest.mark.parametrize("bad", [{"algorithm": "mappo"}, {"updates_per_batch": 0},
                                 {"batch_size": 0}, {"learning_starts": -1}, {"tau": 1.5},
                                 {"lr": 0.0}])
def test_bad_sac_configs_are_refused(bad):
    with pytest.raises(ConfigError, match="SACConfig"):
        dataclasses.replace(TINY_SAC, **bad)
