"""Learned policies' inference is batch-invariant by construction (`agent.inference`): a row's
action is bit-identical however many rows share the call and wherever the row sits, and the
float64 arithmetic agrees with torch's float64 forward to a few ulps."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

import flock_mj
from flock_mj.agent import inference, swarm
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.policy import ActorPolicy
from flock_mj.env.task import TaskConfig


def _inputs(policy: ActorPolicy, rows: int, seed: int) -> np.ndarray:
    """Observation rows of real flocks (with filled and empty neighbour slots)."""
    out, s = [], seed
    while sum(len(x) for x in out) < rows:
        env = flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": 9, "random": s})
        out.append(swarm.agent_input(dict(env.reset().observation),
                                     policy.task_config.num_neighbours))
        s += 1
    return np.concatenate(out)[:rows]


@pytest.mark.parametrize("name", ["protocol1", "swarm_unshielded", "swarm_v1"])
def test_each_rows_action_is_independent_of_the_batch(name):
    policy = flock_mj.load_policy(name)
    x = _inputs(policy, 37, seed=5)
    alone = np.stack([policy.normalised(x[i:i + 1])[0] for i in range(len(x))])
    assert np.abs(alone).max() > 0.05  # not a trivially constant output
    rng = np.random.default_rng(0)
    for _ in range(5):
        order = rng.permutation(len(x))
        repeat = int(rng.integers(1, 12))
        batch = np.concatenate([x[order]] * repeat)  # rows at other positions, batch sizes
        got = policy.normalised(batch)
        for r in range(repeat):
            np.testing.assert_array_equal(got[r * len(x):(r + 1) * len(x)], alone[order])


def test_float64_rows_match_torch_float64_to_rounding():
    agent = FlockingDDPG(DDPGConfig(final_init=0.5), seed=3)
    policy = ActorPolicy(agent.actor.numpy(), agent.config, TaskConfig())
    s = np.random.default_rng(1).uniform(-1, 1, (50, 17)).astype(np.float32)
    views = agent.actor_layout.views(agent.actor.double())
    x = torch.from_numpy(s.astype(np.float64))
    h = torch.relu(x @ views["w1"] + views["b1"])
    h = torch.relu(h @ views["w2"] + views["b2"])
    expected = torch.tanh(h @ views["w3"] + views["b3"]).numpy()
    # Two float64 sums of 400 products in different orders: each partial sum rounds to within
    # 2^-53 relative, so they differ by at most ~400 * 2^-53 * sum|terms| (about 1e-13 here).
    np.testing.assert_allclose(policy.normalised(s), expected, rtol=0, atol=1e-12)


def test_dense_layer_sums_left_to_right():
    # The definition the invariance rests on, checked with numpy's separate multiply and add.
    rng = np.random.default_rng(2)
    x, w, b = rng.standard_normal((3, 7)), rng.standard_normal((7, 5)), rng.standard_normal(5)
    x[1, 2] = 0.0
    expected = np.array(b)[None].repeat(3, 0)
    for k in range(7):
        expected = expected + x[:, k:k + 1] * w[k]
    layer = inference.Dense(w, b, inference.LINEAR)
    np.testing.assert_array_equal(inference.mlp((layer,), x), expected)


@pytest.mark.parametrize("name", ["protocol1", "protocol2", "swarm", "swarm_v1", "swarm_v1_safe",
                                  "swarm_v1_barrier"])
def test_learned_policies_pickle(name):
    policy = flock_mj.load_policy(name)
    env = flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": 4, "random": 2})
    obs = env.reset().observation
    clone = pickle.loads(pickle.dumps(policy))
    np.testing.assert_array_equal(clone(obs), policy(obs))
