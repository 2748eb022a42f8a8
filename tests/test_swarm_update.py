"""The compiled large-flock update (`agent.swarm_update`) against the same update in eager
PyTorch (`reference.uncompiled_swarm_update`): the same operations in the same order, so the
same bits; and the compiled step follows the agent's own tensors through copies and loads."""

from __future__ import annotations

import copy
import dataclasses

import pytest
import torch
from agent_helpers import swarm_batch

from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.reference import UncompiledSwarmDDPG, uncompiled_swarm_update
from flock_mj.agent.replay import Batch
from flock_mj.agent.swarm import SwarmDDPG
from flock_mj.agent.training import Trainer, train_config

K = 4
CONFIG = DDPGConfig(architecture="deepsets", hidden=(32, 24), embed_size=8, attention_heads=2,
                    actor_lr=1e-3, critic_lr=1e-3)


def _batch(seed: int) -> Batch:
    return swarm_batch(seed, 32, K)


def _tensors(agent: SwarmDDPG) -> list[torch.Tensor]:
    """Every parameter of the four networks and both optimisers' moments."""
    out = [p.detach() for name in ("actor_net", "critic_net", "actor_target", "critic_target")
           for p in getattr(agent, name).parameters()]
    for opt in (agent.actor_opt, agent.critic_opt):
        for state in opt.state.values():
            out += [state["exp_avg"], state["exp_avg_sq"]]
    return out


@pytest.mark.parametrize("architecture", ["deepsets", "attention"])
@pytest.mark.parametrize("smoothness", [0.0, 0.5])
def test_the_compiled_update_gives_the_bits_of_the_eager_one(architecture: str,
                                                              smoothness: float) -> None:
    cfg = dataclasses.replace(CONFIG, architecture=architecture, smoothness=smoothness)
    agent = SwarmDDPG(cfg, 17, K, seed=3)
    eager, start = copy.deepcopy(agent), copy.deepcopy(agent)
    for step in range(4):
        batch = _batch(step)
        info = agent.update(batch)
        uncompiled_swarm_update(eager, batch)
    ours, theirs = _tensors(agent), _tensors(eager)
    # each network twice (live, target) and its two Adam moments
    networks = len(list(agent.actor_net.parameters())) + len(list(agent.critic_net.parameters()))
    assert len(ours) == len(theirs) == 4 * networks
    for a, b in zip(ours, theirs, strict=True):
        assert torch.equal(a, b)
    # Every live and target tensor moved, but the actor's attention key bias: it adds the
    # same q . b to every slot's score, which the softmax ignores (its gradient is 0; the
    # critic's moves by weight decay).
    still = [f"{name}.{p_name}" for name in ("actor_net", "critic_net", "actor_target",
                                             "critic_target")
             for (p_name, p), p0 in zip(getattr(agent, name).named_parameters(),
                                        getattr(start, name).parameters(), strict=True)
             if torch.equal(p, p0)]
    assert still == ([] if architecture == "deepsets" else
                     ["actor_net.encoder.key.bias", "actor_target.encoder.key.bias"])
    assert all(t.ndim == 0 and torch.isfinite(t) for t in info)


def test_a_copy_updates_its_own_networks_only() -> None:
    agent = SwarmDDPG(CONFIG, 17, K, seed=4)
    agent.update(_batch(0))  # compiles the step over agent's networks
    before = [t.clone() for t in _tensors(agent)]
    twin = copy.deepcopy(agent)
    twin.update(_batch(1))
    for a, b in zip(_tensors(agent), before, strict=True):
        assert torch.equal(a, b)  # the original did not move
    agent.update(_batch(1))
    for a, b in zip(_tensors(agent), _tensors(twin), strict=True):
        assert torch.equal(a, b)  # and the copy moved as the original then did


def test_a_loaded_state_is_what_the_compiled_step_trains() -> None:
    source = SwarmDDPG(CONFIG, 17, K, seed=5)
    for step in range(2):
        source.update(_batch(step))
    agent = SwarmDDPG(CONFIG, 17, K, seed=6)
    agent.update(_batch(9))  # compiled before the load
    agent.load_state_dict(copy.deepcopy(source.state_dict()))
    agent.update(_batch(2))
    source.update(_batch(2))
    for a, b in zip(_tensors(agent), _tensors(source), strict=True):
        assert torch.equal(a, b)


def test_training_with_either_update_runs_the_same_episodes(tmp_path) -> None:
    """A shielded mixed-K run: the compiled update and the eager one give the same log rows,
    the replay, filter and exploration noise included (what benchmark_train's swarm-step
    section times)."""
    values = {"episodes": 3, "time_limit": 30, "task_name": "navigate_open", "seed": 2,
              "flock_sizes": (3, 6), "progress": False, "tensorboard": False,
              "shield": "barrier", "task": {"num_neighbours": K},
              "agent": {"architecture": "deepsets", "hidden": (32, 24), "embed_size": 8,
                        "smoothness": 0.5, "learning_starts": 20, "batch_size": 16}}
    trainers = [Trainer(train_config({**values, "run_dir": str(tmp_path / name)}))
                for name in ("compiled", "eager")]
    eager = trainers[1]
    eager.agent = UncompiledSwarmDDPG(eager.config.agent, eager.task_config.state_size,
                                      eager.num_neighbours, seed=eager.config.seed)
    rows = [[t.run_episode() for _ in range(3)] for t in trainers]
    assert trainers[0].updates > 20
    assert rows[0] == rows[1]
    for a, b in zip(_tensors(trainers[0].agent), _tensors(eager.agent), strict=True):
        assert torch.equal(a, b)
