"""`TrainConfig.overlap`: the update of each step runs in a learner thread while the flock acts
on a copy of the actor. Seeded runs repeat exactly, a killed run resumes exactly, each update
runs while its step's env.step does and samples the replay as it was before that step, the
flock never acts with the live actor, and the acting copy is the live actor after every
update."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from test_training import losses, tiny

from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.swarm import SwarmDDPG
from flock_mj.agent.training import Trainer, train, train_config

SWARM = {"task": {"num_uavs": 3, "num_neighbours": 2, "world": tiny(Path())["task"]["world"]},
         "agent": {"architecture": "deepsets", "hidden": [16, 16], "embed_size": 8,
                   "learning_starts": 40, "batch_size": 16, "replay_size": 300,
                   "smoothness": 0.5},
         "shield": "barrier"}


@pytest.mark.parametrize("extra", [{}, SWARM], ids=["mlp", "deepsets-shielded"])
def test_two_overlapped_runs_are_identical(tmp_path: Path, extra: dict) -> None:
    a = train(train_config(tiny(tmp_path / "a", overlap=True, **extra)))
    b = train(train_config(tiny(tmp_path / "b", overlap=True, **extra)))
    assert a.updates > 50
    fresh = Trainer(train_config(tiny(tmp_path / "fresh", overlap=True, **extra)))
    fresh.close()
    assert not torch.equal(a.agent.actor, fresh.agent.actor)  # the updates moved the actor
    assert losses(tmp_path / "a") == losses(tmp_path / "b")
    torch.testing.assert_close(a.agent.actor, b.agent.actor, rtol=0, atol=0)
    plain = train(train_config(tiny(tmp_path / "plain", **extra)))
    # One update per step once learning starts, in both: the runs are one until the replay
    # first holds more than learning_starts rows, where overlap's first update waits one step
    # (it samples the replay before the step's transitions); after that they part.
    assert plain.updates - plain.total_steps == a.updates - a.total_steps + 1
    assert losses(tmp_path / "plain") != losses(tmp_path / "a")


@pytest.mark.parametrize("extra", [{}, SWARM], ids=["mlp", "deepsets-shielded"])
def test_an_overlapped_run_killed_mid_way_resumes_exactly(tmp_path: Path, extra: dict,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    run = {"episodes": 6, "overlap": True, **extra}
    straight = train(train_config(tiny(tmp_path / "straight", **run)))
    original = Trainer.run_episode

    def crashing(self: Trainer) -> dict[str, float]:
        if self.episode == 3:
            raise KeyboardInterrupt("simulated kill")
        return original(self)

    monkeypatch.setattr(Trainer, "run_episode", crashing)
    with pytest.raises(KeyboardInterrupt):
        train(train_config(tiny(tmp_path / "killed", **run)))
    monkeypatch.setattr(Trainer, "run_episode", original)
    resumed = train(train_config(tiny(tmp_path / "killed", **run)), resume=True)
    assert losses(tmp_path / "killed") == losses(tmp_path / "straight")
    assert isinstance(resumed.agent, FlockingDDPG | SwarmDDPG)
    assert torch.equal(resumed.agent.actor, straight.agent.actor)


@pytest.mark.parametrize("extra", [{}, SWARM], ids=["mlp", "deepsets-shielded"])
def test_each_update_runs_beside_its_step_on_the_replay_before_it(tmp_path: Path,
                                                                  extra: dict) -> None:
    trainer = Trainer(train_config(tiny(tmp_path, overlap=True, **extra)))
    # Each list is appended by one thread only: the replay's size at each update, and at
    # each env.step, with the thread's name; and whether the update saw its step begin.
    at_update: list[tuple[int, str]] = []
    at_step: list[tuple[int, str]] = []
    beside: list[bool] = []
    stepping = threading.Event()
    update = trainer.agent.update
    env = trainer.envs[3 if extra else 2]
    step = env.step

    def spy_update(batch):  # type: ignore[no-untyped-def]
        at_update.append((len(trainer.replay), threading.current_thread().name))
        # An update waited for before its step would wait here in vain.
        beside.append(stepping.wait(timeout=10.0))
        stepping.clear()
        return update(batch)

    def spy_step(action):  # type: ignore[no-untyped-def]
        at_step.append((len(trainer.replay), threading.current_thread().name))
        stepping.set()
        return step(action)

    def live_act(x):  # type: ignore[no-untyped-def]
        raise AssertionError("the flock acted with the live actor")

    trainer.agent.update = spy_update  # type: ignore[method-assign]
    trainer.agent.act = live_act  # type: ignore[method-assign]
    env.step = spy_step  # type: ignore[method-assign]
    with trainer:
        for _ in range(3):
            trainer.run_episode()
    assert len(at_update) > 20 and all(beside)
    assert all(name.startswith("flock-mj-learner") for _, name in at_update)
    assert all(name == threading.main_thread().name for _, name in at_step)
    # One update beside every step whose replay, before the step's own transitions, holds more
    # than learning_starts (40) rows, and on that replay.
    assert [n for n, _ in at_update] == [n for n, _ in at_step if n > 40]


@pytest.mark.parametrize("extra", [{}, SWARM], ids=["mlp", "deepsets-shielded"])
def test_the_acting_copy_is_the_live_actor_after_each_update(tmp_path: Path,
                                                             extra: dict) -> None:
    trainer = Trainer(train_config(tiny(tmp_path, overlap=True, **extra)))
    agent, acting = trainer.agent, trainer.acting
    assert acting is not None
    x = np.random.default_rng(0).uniform(-1, 1, (5, trainer.replay.state.shape[1]))
    x = x.astype(np.float32)
    if isinstance(agent, SwarmDDPG):
        x[:, 17 + 5 * 2:] = 1.0
    first = acting.act(x)
    after: list[bool] = []
    sync = acting.sync

    def checked_sync() -> None:
        sync()
        after.append(np.array_equal(acting.act(x), agent.act(x)))

    acting.sync = checked_sync  # type: ignore[method-assign]
    with trainer:
        for _ in range(2):
            trainer.run_episode()
    assert len(after) == trainer.updates > 10 and all(after)
    assert not np.array_equal(acting.act(x), first)
