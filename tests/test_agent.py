"""Flocking-DDPG's networks, optimiser, replay memory and soft updates against hand computations."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flock_mj.agent.adam import FlatAdam
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.reference import PlainDDPG, flat_grad, load_flat
from flock_mj.agent.replay import Batch, ReplayBuffer
from flock_mj.errors import ConfigError


def _batch(n: int = 64, seed: int = 1) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.rand(n, 17, generator=g) * 2 - 1, torch.rand(n, 2, generator=g) * 2 - 1,
                 torch.randn(n, 1, generator=g) * 10, torch.rand(n, 17, generator=g) * 2 - 1,
                 (torch.rand(n, 1, generator=g) > 0.2).float())


def _synced(config: DDPGConfig) -> tuple[FlockingDDPG, PlainDDPG]:
    agent, ref = FlockingDDPG(config, seed=3), PlainDDPG(config, seed=3)
    for module, flat, layout in ((ref.actor, agent.actor, agent.actor_layout),
                                 (ref.critic, agent.critic, agent.critic_layout),
                                 (ref.actor_target, agent.actor_target, agent.actor_layout),
                                 (ref.critic_target, agent.critic_target, agent.critic_layout)):
        load_flat(module, flat, layout)
    return agent, ref


def test_layer_shapes_and_parameter_counts_match_section_3_1():
    agent = FlockingDDPG(DDPGConfig())
    a, c = agent.actor_layout.shapes, agent.critic_layout.shapes
    assert [a[k] for k in ("w1", "w2", "w3")] == [(17, 300), (300, 400), (400, 2)]
    # The action joins the critic at its second layer: 300 hidden units + 2 action inputs.
    assert [c[k] for k in ("w1", "w2", "w3")] == [(17, 300), (302, 400), (400, 1)]
    assert agent.actor.numel() == 17 * 300 + 300 + 300 * 400 + 400 + 400 * 2 + 2 == 126_602
    assert agent.critic.numel() == 17 * 300 + 300 + 302 * 400 + 400 + 400 + 1 == 127_001
    ref = PlainDDPG(DDPGConfig())
    assert sum(p.numel() for p in ref.actor.parameters()) == agent.actor.numel()
    assert sum(p.numel() for p in ref.critic.parameters()) == agent.critic.numel()


def test_initialisation_bounds_follow_ddpg():
    agent = FlockingDDPG(DDPGConfig(final_init=3e-3), seed=0)
    v = agent.actor_layout.views(agent.actor)
    assert v["w3"].abs().max() <= 3e-3 and v["w3"].abs().max() > 1e-3
    assert v["w1"].abs().max() <= 1 / np.sqrt(17) and v["w1"].abs().max() > 0.2
    assert v["w2"].abs().max() <= 1 / np.sqrt(300)


def test_hand_written_gradients_equal_autograd():
    agent, ref = _synced(DDPGConfig())
    batch = _batch()
    ref.gradients(batch)
    agent.gradients(batch)
    ga, gc = flat_grad(ref.actor, agent.actor_layout), flat_grad(ref.critic, agent.critic_layout)
    assert gc.abs().max() > 1e-3 and ga.abs().max() > 1e-6
    torch.testing.assert_close(agent.actor_grad, ga, rtol=1e-4, atol=1e-7)
    torch.testing.assert_close(agent.critic_grad, gc, rtol=1e-4, atol=1e-6)


def test_updates_track_plain_pytorch_ddpg():
    agent, ref = _synced(DDPGConfig())
    for i in range(5):
        batch = _batch(seed=10 + i)
        agent.update(batch)
        ref.update(batch)
    ref_flat = torch.zeros_like(agent.critic_target)
    views = agent.critic_layout.views(ref_flat)
    for layer in "123":
        lin = getattr(ref.critic_target, "l" + layer)
        views["w" + layer].copy_(lin.weight.detach().t())
        views["b" + layer].copy_(lin.bias.detach())
    assert not torch.equal(agent.critic_target, _synced(DDPGConfig())[0].critic_target)
    torch.testing.assert_close(agent.critic_target, ref_flat, rtol=1e-4, atol=1e-6)


def test_flat_adam_matches_torch_adam():
    p1 = torch.linspace(-1, 1, 50)
    p2 = p1.clone().requires_grad_(True)
    opt = FlatAdam(p1, lr=0.1, betas=(0.9, 0.999), eps=1e-8, weight_decay=0.01)
    ref = torch.optim.Adam([p2], lr=0.1, weight_decay=0.01)
    for step in range(4):
        grad = torch.sin(torch.arange(50.0) + step)
        opt.step(grad.clone())
        p2.grad = grad.clone()
        ref.step()
    torch.testing.assert_close(p1, p2.detach())


def test_soft_update_is_eps_mix():
    agent = FlockingDDPG(DDPGConfig(tau=0.25), seed=0)
    before_target = agent.actor_target.clone()
    agent.update(_batch())
    expected = 0.25 * agent.actor + 0.75 * before_target
    torch.testing.assert_close(agent.actor_target, expected)


def test_replay_ring_buffer_wraps_around():
    buf = ReplayBuffer(capacity=5, state_size=2, action_size=1)
    for start in (0, 3, 6):
        n = 3
        s = np.arange(start, start + n, dtype=np.float32)[:, None].repeat(2, axis=1)
        buf.add(s, s[:, :1], s[:, 0], s + 100, np.array([True, False, True]))
    # Nine transitions into five slots: slots hold 5..8 and 4, written in that ring order.
    assert len(buf) == 5 and buf.ptr == 4
    np.testing.assert_array_equal(buf.state[:, 0], [5, 6, 7, 8, 4])
    np.testing.assert_array_equal(buf.not_done[:, 0], [0, 0, 1, 0, 1])
    batch = buf.sample(100, np.random.default_rng(0))
    assert set(batch.state[:, 0].tolist()) <= {4.0, 5.0, 6.0, 7.0, 8.0}
    torch.testing.assert_close(batch.next_state, batch.state + 100)


def test_replay_state_dict_round_trip():
    buf = ReplayBuffer(4, 3, 2)
    buf.add(np.ones((6, 3), np.float32), np.ones((6, 2), np.float32), np.arange(6.0),
            np.zeros((6, 3), np.float32), np.zeros(6, bool))
    other = ReplayBuffer(4, 3, 2)
    other.load_state_dict(buf.state_dict())
    assert (other.ptr, other.size) == (buf.ptr, buf.size)
    np.testing.assert_array_equal(other.reward, buf.reward)


@pytest.mark.parametrize("bad", [
    {"actor_lr": -1e-4}, {"batch_size": 40_000}, {"gamma": 1.5}, {"tau": 0.0},
    {"learning_starts": 50_000}, {"noise_std": (0.05, -0.1)}, {"hidden": (300, 0)},
])
def test_invalid_agent_config_is_refused(bad):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        DDPGConfig(**bad)


def test_act_matches_numpy_policy_forward():
    from flock_mj.agent.policy import ActorPolicy
    from flock_mj.env.task import TaskConfig

    agent = FlockingDDPG(DDPGConfig(final_init=0.5), seed=2)
    policy = ActorPolicy(agent.actor.numpy(), agent.config, TaskConfig())
    s = np.random.default_rng(0).uniform(-1, 1, (9, 17)).astype(np.float32)
    np.testing.assert_allclose(policy.normalised(s), agent.act(s), rtol=1e-5, atol=1e-6)
    action = policy({"state": s})
    assert action.shape == (9, 2)
    assert np.all(np.abs(action[:, 0]) <= np.pi / 4) and np.abs(action[:, 0]).max() > 0.05
