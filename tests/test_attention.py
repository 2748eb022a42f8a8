"""The attention encoder (architecture "attention"), the ablation partner of the deep-sets mean:
its torch networks, its row-invariant float64 inference, and a short training run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import flock_mj
from flock_mj.agent import swarm
from flock_mj.agent.config import DDPGConfig, TrainConfig
from flock_mj.agent.policy import ActorPolicy
from flock_mj.agent.training import train, train_config
from flock_mj.env.task import TaskConfig
from flock_mj.errors import ConfigError

K_SLOTS = 6
AGENT = DDPGConfig(architecture="attention", hidden=(32, 32), embed_size=16, attention_heads=4,
                   final_init=0.5)
TASK = TaskConfig(num_neighbours=K_SLOTS)


def _actor(seed: int = 0) -> swarm.SwarmActor:
    torch.manual_seed(seed)
    net = swarm.SwarmActor(TASK.state_size, K_SLOTS, AGENT)
    with torch.no_grad():  # larger weights than DDPG's init, so that attention is not uniform
        for p in net.parameters():
            p.mul_(3.0)
    return net


def _inputs(rows: int, seed: int) -> np.ndarray:
    """Rows of real flocks' observations: filled, partly filled and empty neighbour slots."""
    out, s = [], seed
    while sum(len(x) for x in out) < rows:
        env = flock_mj.load("navigate", {"num_neighbours": K_SLOTS, "num_uavs": 9, "random": s})
        out.append(swarm.agent_input(dict(env.reset().observation), K_SLOTS))
        s += 1
    x = np.concatenate(out)[:rows]
    x[0, TASK.state_size:] = 0.0  # one UAV that sees nobody
    x[1, TASK.state_size + K_SLOTS * swarm.NEIGHBOUR_SIZE + 2:] = 0.0  # two slots filled
    return x


def _policy(net: swarm.SwarmActor) -> ActorPolicy:
    flat = torch.nn.utils.parameters_to_vector(net.parameters()).detach().numpy()
    return ActorPolicy(flat, AGENT, TASK)


def test_float64_inference_matches_torch_float64() -> None:
    net = _actor()
    x = _inputs(40, seed=3)
    expected = net.double()(torch.from_numpy(x.astype(np.float64))).detach().numpy()
    got = _policy(_actor()).normalised(x)
    assert np.abs(expected).max() > 0.05
    # Sums of at most 272 products in another order: ~272 * 2^-53 relative, far below 1e-12.
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_rows_are_batch_invariant_and_slots_permutation_invariant() -> None:
    policy = _policy(_actor(1))
    x = _inputs(30, seed=7)
    alone = np.stack([policy.normalised(x[i:i + 1])[0] for i in range(len(x))])
    np.testing.assert_array_equal(policy.normalised(np.concatenate([x, x, x]))[30:60], alone)
    s, f = TASK.state_size, swarm.NEIGHBOUR_SIZE
    perm = np.random.default_rng(0).permutation(K_SLOTS)
    slots = x[:, s:s + K_SLOTS * f].reshape(len(x), K_SLOTS, f)[:, perm]
    masks = x[:, s + K_SLOTS * f:][:, perm]
    permuted = np.concatenate([x[:, :s], slots.reshape(len(x), -1), masks], axis=1)
    np.testing.assert_allclose(policy.normalised(permuted), alone, rtol=0, atol=1e-12)


def test_empty_neighbourhood_pools_zeros_and_empty_slots_are_ignored() -> None:
    enc = _actor(2).encoder
    assert isinstance(enc, swarm.AttentionEncoder)
    x = torch.from_numpy(_inputs(4, seed=11))
    out = enc(x)
    assert torch.equal(out[0, TASK.state_size:], torch.zeros(AGENT.embed_size))
    # Garbage in an empty slot's features changes nothing.
    y = x.clone()
    slot5 = TASK.state_size + 4 * swarm.NEIGHBOUR_SIZE
    y[1, slot5:slot5 + swarm.NEIGHBOUR_SIZE] = 7.0
    torch.testing.assert_close(enc(y)[1], out[1], rtol=0, atol=1e-6)
    # ... while a filled slot's features do change the pooled output.
    z = x.clone()
    z[1, TASK.state_size:TASK.state_size + swarm.NEIGHBOUR_SIZE] += 1.0
    assert not torch.allclose(enc(z)[1], out[1])


def test_config_checks() -> None:
    with pytest.raises(ConfigError, match="attention_heads = 3 does not divide embed_size = 16"):
        DDPGConfig(architecture="attention", embed_size=16, attention_heads=3)
    with pytest.raises(ConfigError, match="num_neighbours = 0"):
        TrainConfig(agent=DDPGConfig(architecture="attention"))


def test_short_training_run_exports_a_loadable_attention_policy(tmp_path) -> None:
    config = train_config({
        "episodes": 2, "time_limit": 30, "flock_sizes": (3, 5), "run_dir": str(tmp_path / "r"),
        "progress": False, "tensorboard": False, "seed": 4,
        "task": {"num_neighbours": 3},
        "agent": {"architecture": "attention", "hidden": (16, 16), "embed_size": 8,
                  "attention_heads": 2, "learning_starts": 10, "batch_size": 8,
                  "replay_size": 1000},
    })
    trainer = train(config)
    assert trainer.updates > 0
    policy = flock_mj.load_policy(tmp_path / "r" / "policy.pt")
    assert isinstance(policy, ActorPolicy)
    assert policy.agent_config.architecture == "attention"
    env = flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": 4, "random": 1})
    obs = env.reset().observation
    expected = trainer.agent.act(swarm.agent_input(dict(obs), 3))  # float32 torch
    np.testing.assert_allclose(policy.normalised(swarm.agent_input(dict(obs), 3)), expected,
                               rtol=0, atol=1e-5)
