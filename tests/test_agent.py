"""Flocking-DDPG's networks, optimiser, replay memory and soft updates against independent
computations (torch.nn modules, autograd, torch.optim.Adam, hand-written expectations)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from torch import nn

from flock_mj.agent import flush, products, update
from flock_mj.agent import networks as nets
from flock_mj.agent.adam import FlatAdam
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.policy import ActorPolicy
from flock_mj.agent.reference import PlainDDPG, flat_grad
from flock_mj.agent.replay import Batch, ReplayBuffer
from flock_mj.env.task import TaskConfig
from flock_mj.errors import ConfigError

# The update's large products through torch.mm, and through oneDNN where it runs (`products`).
PRODUCT_PATHS = [False, True] if products.USABLE else [False]


def _batch(n: int = 64, seed: int = 1) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.rand(n, 17, generator=g) * 2 - 1, torch.rand(n, 2, generator=g) * 2 - 1,
                 torch.randn(n, 1, generator=g) * 10, torch.rand(n, 17, generator=g) * 2 - 1,
                 (torch.rand(n, 1, generator=g) > 0.2).float())


def _modules_flat(modules: list[nn.Linear]) -> torch.Tensor:
    """The flat layout written out by hand: per layer W (in, out) row-major, then b."""
    return torch.cat([t for m in modules for t in (m.weight.detach().t().reshape(-1),
                                                    m.bias.detach())])


def _nn_actor(flat: torch.Tensor, sizes: tuple[int, ...]) -> list[nn.Linear]:
    """torch.nn.Linear layers holding the weights of a flat actor vector, sliced by hand."""
    layers, start = [], 0
    for fan_in, fan_out in itertools.pairwise(sizes):
        lin = nn.Linear(fan_in, fan_out)
        w = flat[start:start + fan_in * fan_out].reshape(fan_in, fan_out)
        start += fan_in * fan_out
        with torch.no_grad():
            lin.weight.copy_(w.t())
            lin.bias.copy_(flat[start:start + fan_out])
        start += fan_out
        layers.append(lin)
    assert start == flat.numel()
    return layers


def test_layer_shapes_and_parameter_counts_match_section_3_1():
    agent = FlockingDDPG(DDPGConfig())
    a, c = agent.actor_layout.shapes, agent.critic_layout.shapes
    assert [a[k] for k in ("w1", "w2", "w3")] == [(17, 300), (300, 400), (400, 2)]
    # The action joins the critic at its second layer: 300 hidden units + 2 action inputs.
    assert [c[k] for k in ("w1", "w2", "w3")] == [(17, 300), (302, 400), (400, 1)]
    assert agent.actor.numel() == 17 * 300 + 300 + 300 * 400 + 400 + 400 * 2 + 2 == 126_602
    assert agent.critic.numel() == 17 * 300 + 300 + 302 * 400 + 400 + 400 + 1 == 127_001


def test_initialisation_bounds_follow_ddpg():
    agent = FlockingDDPG(DDPGConfig(final_init=3e-3), seed=0)
    v = agent.actor_layout.views(agent.actor)
    assert v["w3"].abs().max() <= 3e-3 and v["w3"].abs().max() > 1e-3
    assert v["w1"].abs().max() <= 1 / np.sqrt(17) and v["w1"].abs().max() > 0.2
    assert v["w2"].abs().max() <= 1 / np.sqrt(300)


def test_act_and_policy_match_an_independent_torch_nn_forward():
    agent = FlockingDDPG(DDPGConfig(final_init=0.5), seed=2)
    l1, l2, l3 = _nn_actor(agent.actor, (17, 300, 400, 2))
    s = np.random.default_rng(0).uniform(-1, 1, (9, 17)).astype(np.float32)
    with torch.no_grad():
        expected = torch.tanh(l3(torch.relu(l2(torch.relu(l1(torch.from_numpy(s))))))).numpy()
    assert np.abs(expected).max() > 0.1  # not a trivially zero output
    np.testing.assert_allclose(agent.act(s), expected, rtol=1e-5, atol=1e-6)
    policy = ActorPolicy(agent.actor.numpy(), agent.config, TaskConfig())
    np.testing.assert_allclose(policy.normalised(s), expected, rtol=1e-5, atol=1e-6)
    # In action-spec units: steering times pi/4 rad, throttle times 1.
    np.testing.assert_allclose(policy({"state": s}), expected * [math.pi / 4, 1.0], rtol=1e-5,
                               atol=1e-6)


def test_critic_matches_an_independent_torch_nn_forward():
    agent = FlockingDDPG(DDPGConfig(), seed=4)
    ref = PlainDDPG(DDPGConfig(), seed=4)  # built from the same seed: the same weights
    torch.testing.assert_close(_modules_flat([ref.critic.l1, ref.critic.l2, ref.critic.l3]),
                               agent.critic, rtol=0, atol=0)
    batch = _batch()
    info = agent.gradients(batch)
    with torch.no_grad():
        q = ref.critic(batch.state, batch.action)
    assert q.abs().max() > 1e-3
    # Mean Q of the hand-written pass equals the nn.Module's on the same batch.
    torch.testing.assert_close(info.mean_q, q.mean(), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("onednn", PRODUCT_PATHS)
def test_hand_written_gradients_equal_autograd(onednn):
    agent = FlockingDDPG(DDPGConfig(), seed=3, onednn=onednn)
    ref = PlainDDPG(DDPGConfig(), seed=3)
    batch = _batch()
    ref.gradients(batch)
    agent.gradients(batch)
    ga, gc = flat_grad(ref.actor, agent.actor_layout), flat_grad(ref.critic, agent.critic_layout)
    assert gc.abs().max() > 1e-3 and ga.abs().max() > 1e-6
    torch.testing.assert_close(agent.actor_grad, ga, rtol=1e-4, atol=1e-7)
    torch.testing.assert_close(agent.critic_grad, gc, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("onednn", PRODUCT_PATHS)
def test_forked_update_gives_the_serial_update_bit_for_bit(onednn):
    # The actor's half on a second thread (agent.update's fork) reads what the critic's half
    # reads and writes its own buffers, so every parameter stays equal to the bit.
    forked = FlockingDDPG(DDPGConfig(), seed=5, parallel=True, onednn=onednn)
    serial = FlockingDDPG(DDPGConfig(), seed=5, parallel=False, onednn=onednn)
    start = forked.actor.clone()
    for i in range(25):
        batch = _batch(seed=40 + i)
        a, b = forked.update(batch), serial.update(batch)
        assert torch.equal(a.critic_loss, b.critic_loss) and torch.equal(a.mean_q, b.mean_q)
    assert not torch.equal(forked.actor, start)
    for name in ("actor", "critic", "actor_target", "critic_target"):
        assert torch.equal(getattr(forked, name), getattr(serial, name)), name


@pytest.mark.parametrize("onednn", PRODUCT_PATHS)
def test_forked_half_follows_the_runs_flush_to_zero(onednn):
    # Training flushes subnormals at one intra-op thread (training.torch_settings); the forked
    # actor half must too, or a forked run would differ from a serial one (agent.flush). States
    # of 1e-36 make subnormal w1 gradients, so flushing changes the result. A first fork at 2
    # threads, flushing off, starts the pool thread as an earlier caller would: with 2 OpenMP
    # threads whose helpers never flush (without `match`'s thread count this failed).
    b = _batch()
    tiny = Batch(b.state * 1e-36, b.action, b.reward, b.next_state * 1e-36, b.not_done)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    forked = {}
    try:
        FlockingDDPG(DDPGConfig(), seed=3, parallel=True, onednn=onednn).gradients(tiny)
        torch.set_num_threads(1)
        for on in (False, True):
            grads = []
            for parallel in (True, False):
                agent = FlockingDDPG(DDPGConfig(), seed=3, parallel=parallel, onednn=onednn)
                flush.set_flush_denormal(on)
                try:
                    agent.gradients(tiny)
                finally:
                    flush.set_flush_denormal(False)
                grads.append(agent.actor_grad.clone())
            assert torch.equal(grads[0], grads[1]), f"flushing {on}"
            forked[on] = grads[0]
    finally:
        torch.set_num_threads(before)
    subnormal = (forked[False] != 0) & (forked[False].abs() < torch.finfo(torch.float32).tiny)
    assert subnormal.any() and not torch.equal(forked[False], forked[True])


@pytest.mark.parametrize("onednn", PRODUCT_PATHS)
def test_compiled_gradients_equal_the_uncompiled_function(onednn):
    # TorchScript hands the skinny products to BLAS with other strides: equal up to rounding.
    agent, batch = FlockingDDPG(DDPGConfig(), seed=6, onednn=onednn), _batch(seed=7)
    agent.gradients(batch)
    actor_grad, critic_grad = torch.zeros_like(agent.actor), torch.zeros_like(agent.critic)
    a_views = agent.actor_layout.views

    def c_views(flat: torch.Tensor) -> dict[str, torch.Tensor]:
        return nets.critic_views(agent.critic_layout, flat)

    update.gradients(a_views(agent.actor), a_views(actor_grad), c_views(agent.critic),
                     c_views(critic_grad), a_views(agent.actor_target),
                     c_views(agent.critic_target), *batch, agent.config.gamma, False,
                     torch.get_num_threads(), agent.onednn)
    assert actor_grad.abs().max() > 1e-6 and critic_grad.abs().max() > 1e-3
    # A float32 sum of 64 products in another order: off by a few 64 x 2^-24 of its terms.
    for got, want in ((agent.actor_grad, actor_grad), (agent.critic_grad, critic_grad)):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=64 * 2**-24 * want.abs().max())


@pytest.mark.parametrize("onednn", PRODUCT_PATHS)
def test_updates_track_plain_pytorch_ddpg(onednn):
    agent = FlockingDDPG(DDPGConfig(), seed=3, onednn=onednn)
    ref = PlainDDPG(DDPGConfig(), seed=3)
    start = agent.critic_target.clone()
    for i in range(5):
        batch = _batch(seed=10 + i)
        agent.update(batch)
        ref.update(batch)
    target = ref.critic_target
    ref_flat = _modules_flat([target.l1, target.l2, target.l3])
    assert not torch.equal(agent.critic_target, start)
    torch.testing.assert_close(agent.critic_target, ref_flat, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(agent.actor, _modules_flat([ref.actor.l1, ref.actor.l2,
                                                           ref.actor.l3]), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("weight_decay", [0.0, 0.01])
def test_flat_adam_matches_torch_adam(weight_decay):
    p0 = torch.linspace(-1, 1, 50)
    grad = torch.zeros(50)
    fused = FlatAdam(p0.clone(), grad, 0.1, (0.9, 0.999), 1e-8, weight_decay)
    p2 = p0.clone().requires_grad_(True)
    ref = torch.optim.Adam([p2], lr=0.1, weight_decay=weight_decay, foreach=False)
    for step in range(4):
        g = torch.sin(torch.arange(50.0) + step)
        grad.copy_(g)
        fused.step()
        torch.testing.assert_close(grad, g, rtol=0, atol=0)  # the buffer is left unchanged
        p2.grad = g.clone()
        ref.step()
    assert fused.steps == 4 and not torch.equal(p2.detach(), p0)
    torch.testing.assert_close(fused.param, p2.detach())


def test_flat_adam_state_round_trip_continues_identically():
    g = torch.Generator().manual_seed(0)
    grads = [torch.randn(30, generator=g) for _ in range(6)]
    a_param, a_grad = torch.zeros(30), torch.zeros(30)
    a = FlatAdam(a_param, a_grad, 0.01, (0.9, 0.999), 1e-8, 0.01)
    for gr in grads[:3]:
        a_grad.copy_(gr)
        a.step()
    b_param, b_grad = a_param.clone(), torch.zeros(30)
    b = FlatAdam(b_param, b_grad, 0.01, (0.9, 0.999), 1e-8, 0.01)
    b.load_state_dict(a.state_dict())
    assert b.steps == 3
    for gr in grads[3:]:
        a_grad.copy_(gr)
        b_grad.copy_(gr)
        a.step()
        b.step()
    assert torch.equal(a_param, b_param)
    with pytest.raises(ValueError, match=r"\(30,\)"):
        b.load_state_dict({"m": torch.zeros(3), "v": torch.zeros(3), "steps": 1})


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
    assert set(batch.state[:, 0].tolist()) == {4.0, 5.0, 6.0, 7.0, 8.0}
    torch.testing.assert_close(batch.next_state, batch.state + 100)
    torch.testing.assert_close(batch.action[:, 0], batch.state[:, 0])
    torch.testing.assert_close(batch.reward[:, 0], batch.state[:, 0])
    # Each sampled row keeps its own done flag (4 and 7 were stored as not done).
    not_done_of = {5: 0.0, 6: 0.0, 7: 1.0, 8: 0.0, 4: 1.0}
    assert [not_done_of[int(v)] for v in batch.state[:, 0]] == batch.not_done[:, 0].tolist()


def test_replay_add_larger_than_capacity_keeps_the_newest():
    buf = ReplayBuffer(capacity=4, state_size=1, action_size=1)
    buf.add(np.zeros((2, 1), np.float32), np.zeros((2, 1), np.float32), np.zeros(2),
            np.zeros((2, 1), np.float32), np.zeros(2, bool))
    s = np.arange(10, 17, dtype=np.float32)[:, None]
    buf.add(s, s, s[:, 0], s, np.zeros(7, bool))
    # Row i of the 7 goes to slot (2 + i) % 4: the last four (13..16) land in 1, 2, 3, 0.
    np.testing.assert_array_equal(buf.state[:, 0], [16, 13, 14, 15])
    assert (buf.ptr, len(buf)) == ((2 + 7) % 4, 4)


def test_replay_state_dict_round_trip_keeps_every_field():
    rng = np.random.default_rng(3)
    buf = ReplayBuffer(4, 3, 2)
    buf.add(rng.normal(size=(6, 3)).astype(np.float32), rng.normal(size=(6, 2)).astype(
        np.float32), rng.normal(size=6), rng.normal(size=(6, 3)).astype(np.float32),
        np.array([True, False, False, True, False, True]))
    other = ReplayBuffer(4, 3, 2)
    other.load_state_dict(buf.state_dict())
    assert (other.ptr, other.size) == (buf.ptr, buf.size) == (2, 4)
    for field in ReplayBuffer.FIELDS:
        assert np.abs(getattr(buf, field)).sum() > 0, field
        np.testing.assert_array_equal(getattr(other, field), getattr(buf, field), err_msg=field)
    a, b = buf.sample(8, np.random.default_rng(1)), other.sample(8, np.random.default_rng(1))
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)


@pytest.mark.parametrize("bad", [
    {"actor_lr": -1e-4}, {"batch_size": 40_000}, {"gamma": 1.5}, {"tau": 0.0},
    {"learning_starts": 50_000}, {"noise_std": (0.05, -0.1)}, {"hidden": (300, 0)},
])
def test_invalid_agent_config_is_refused(bad):
    with pytest.raises(ConfigError, match=next(iter(bad))):
        DDPGConfig(**bad)
