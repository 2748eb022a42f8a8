"""The compiled large-flock update (`agent.swarm_update`) against the same update in eager
PyTorch (`reference.uncompiled_swarm_update`): the same operations in the same order, so the
same bits, with the actor's half on a second thread or not; and the compiled step follows the
agent's own tensors through copies and loads."""

from __future__ import annotations

import copy
import dataclasses
import multiprocessing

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


@pytest.mark.parametrize("parallel", [True, False])
@pytest.mark.parametrize("architecture", ["deepsets", "attention"])
@pytest.mark.parametrize("smoothness", [0.0, 0.5])
def test_the_compiled_update_gives_the_bits_of_the_eager_one(architecture: str,
                                                              smoothness: float,
                                                              parallel: bool) -> None:
    """Both halves on the calling thread or the actor's on a second, over 30 updates: the
    graph optimiser, left on in a thread, changes the gradients from its second call on."""
    cfg = dataclasses.replace(CONFIG, architecture=architecture, smoothness=smoothness)
    agent = SwarmDDPG(cfg, 17, K, seed=3, parallel=parallel)
    eager, start = copy.deepcopy(agent), copy.deepcopy(agent)
    for step in range(30):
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


def _update_in_child(agent: SwarmDDPG, batch: Batch, out: multiprocessing.Queue[object]
                     ) -> None:
    agent.update(batch)
    out.put([t.numpy().copy() for t in _tensors(agent)])  # by value: the child exits next


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(),
                    reason="no fork start method on this platform")
def test_a_forked_child_takes_the_actors_half_on_a_thread_of_its_own() -> None:
    """A child forked after the parent's updates inherits the agent but not its worker
    thread: its update starts a worker of its own and gives the parent's bits (a pool left
    pointing at the parent's thread would wait for ever). At one intra-op thread, training's
    default: a child forked after torch ran its products on OpenMP's helper threads waits for
    them for ever, whichever update it runs (tried)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        agent = SwarmDDPG(CONFIG, 17, K, seed=7)
        agent.update(_batch(0))  # starts the worker thread
        out: multiprocessing.Queue[object] = multiprocessing.get_context("fork").Queue()
        child = multiprocessing.get_context("fork").Process(
            target=_update_in_child, args=(agent, _batch(1), out))
        child.start()
        try:
            theirs = out.get(timeout=60)
        finally:
            child.join(timeout=10)
            if child.is_alive():
                child.kill()
        agent.update(_batch(1))
    finally:
        torch.set_num_threads(threads)
    assert isinstance(theirs, list)
    for a, b in zip(_tensors(agent), theirs, strict=True):
        assert torch.equal(a, torch.from_numpy(b))
