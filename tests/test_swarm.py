"""The deep-sets learner: permutation invariance, its update against a hand computation, and a
short mixed-K training run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import flock_mj
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.replay import Batch
from flock_mj.agent.swarm import SwarmDDPG, agent_input, input_size
from flock_mj.agent.training import train, train_config

CONFIG = DDPGConfig(architecture="deepsets", hidden=(32, 32), embed_size=16)


def _inputs(rng: np.random.Generator, n: int, k: int) -> np.ndarray:
    x = rng.uniform(-1, 1, (n, input_size(17, k))).astype(np.float32)
    mask = (rng.random((n, k)) < 0.7).astype(np.float32)
    x[:, 17 + 5 * k:] = mask
    return x


@pytest.mark.parametrize("k", [1, 4, 6])
def test_permuting_neighbour_slots_leaves_actions_unchanged(k: int) -> None:
    agent = SwarmDDPG(CONFIG, 17, k, seed=1)
    rng = np.random.default_rng(k)
    x = _inputs(rng, 50, k)
    perm = rng.permutation(k)
    slots = x[:, 17:17 + 5 * k].reshape(50, k, 5)[:, perm].reshape(50, -1)
    y = np.concatenate([x[:, :17], slots, x[:, 17 + 5 * k:][:, perm]], axis=1)
    np.testing.assert_allclose(agent.act(y), agent.act(x), atol=1e-6)
    # and an empty slot's features are ignored
    z = x.copy()
    empty = z[:, 17 + 5 * k:] == 0
    z[:, 17:17 + 5 * k].reshape(50, k, 5)[empty] = 9.0
    np.testing.assert_allclose(agent.act(z), agent.act(x), atol=1e-6)


def test_critic_step_minimises_the_per_row_td_error() -> None:
    """The critic's loss is mean_i (Q(s_i, a_i) - y_i)^2 with y_i from the targets, row by row
    (a (n, 1) reward column must not broadcast against (n,) values)."""
    agent = SwarmDDPG(CONFIG, 17, 3, seed=2)
    rng = np.random.default_rng(2)
    n = 16
    s, s2 = (torch.from_numpy(_inputs(rng, n, 3)) for _ in range(2))
    generator = torch.Generator().manual_seed(2)
    a = torch.rand(n, 2, generator=generator) * 2 - 1
    r = torch.randn(n, 1, generator=generator)
    nd = torch.from_numpy((rng.random((n, 1)) < 0.8).astype(np.float32))
    with torch.no_grad():
        expected = 0.0
        for i in range(n):
            y = r[i, 0] + CONFIG.gamma * nd[i, 0] * agent.critic_target(
                s2[i:i + 1], agent.actor_target(s2[i:i + 1]))[0]
            expected += float((agent.critic_net(s[i:i + 1], a[i:i + 1])[0] - y) ** 2) / n
    info = agent.update(Batch(s, a, r, s2, nd))
    assert float(info.critic_loss) == pytest.approx(expected, rel=1e-5)


def test_short_mixed_size_training_run(tmp_path) -> None:
    config = train_config({
        "episodes": 4, "time_limit": 40, "task_name": "navigate_open", "seed": 3,
        "flock_sizes": (2, 4), "run_dir": str(tmp_path / "run"), "progress": False,
        "tensorboard": False, "task": {"num_neighbours": 3},
        "agent": {"architecture": "deepsets", "hidden": (32, 32), "embed_size": 8,
                  "learning_starts": 50, "batch_size": 16}})
    trainer = train(config)
    assert trainer.updates > 0
    sizes = {int(row["num_uavs"]) for row in _log(tmp_path / "run" / "log.csv")}
    assert sizes <= {2, 4} and len(sizes) == 2
    policy = flock_mj.load_policy(str(tmp_path / "run" / "policy.pt"))
    env = flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": 9, "random": 1})
    ts = env.reset()
    action = policy(ts.observation)
    assert action.shape == (9, 2) and np.all(np.isfinite(action))
    x = agent_input(ts.observation, 3)
    np.testing.assert_allclose(policy.normalised(x), trainer.agent.act(x), atol=1e-6)


def _log(path):
    import csv

    with open(path) as f:
        return list(csv.DictReader(f))
