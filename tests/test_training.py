"""Training runs: seeded determinism, exact resume, learning on an easy task, and clean failures."""

from __future__ import annotations

import csv
import dataclasses
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

import flock_mj
from flock_mj.agent import checkpoint
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.policy import ActorPolicy
from flock_mj.agent.training import Trainer, TrainingDivergedError, train, train_config
from flock_mj.errors import CheckpointError, ConfigError
from flock_mj.evaluation.rollout import run_episode

OPEN = {"side": 400.0, "edge_margin": 50.0, "min_start_target_distance": 250.0,
        "heading_noise": 0.0, "initial_speed": 0.0}


def tiny(run_dir: Path, **overrides) -> dict:
    base = {"episodes": 4, "time_limit": 30, "task_name": "navigate_open",
            "task": {"num_uavs": 2, "world": OPEN},
            "agent": {"learning_starts": 40, "hidden": [32, 32], "batch_size": 16,
                      "replay_size": 200},
            "checkpoint_every": 2, "run_dir": str(run_dir), "progress": False,
            "tensorboard": False, "seed": 5}
    base.update(overrides)
    return base


def losses(run_dir: Path) -> list[tuple[str, ...]]:
    with (run_dir / "log.csv").open() as f:
        return [(r["episode"], r["critic_loss"], r["actor_loss"], r["mean_q"], r["return"])
                for r in csv.DictReader(f)]


def test_two_seeded_runs_are_identical(tmp_path):
    a = train(train_config(tiny(tmp_path / "a")))
    b = train(train_config(tiny(tmp_path / "b")))
    assert a.updates > 50
    assert losses(tmp_path / "a") == losses(tmp_path / "b")
    assert torch.equal(a.agent.critic, b.agent.critic)
    c = train(train_config(tiny(tmp_path / "c", seed=6)))
    assert losses(tmp_path / "c") != losses(tmp_path / "a")
    assert not torch.equal(c.agent.actor, a.agent.actor)


def test_resume_after_interruption_continues_exactly(tmp_path, monkeypatch):
    straight = train(train_config(tiny(tmp_path / "straight", episodes=6)))
    # Kill the second run in the middle of episode 4: its last checkpoint is episode 2's.
    calls = {"n": 0}
    original = Trainer.run_episode

    def crashing(self):
        if self.episode == 3:
            raise KeyboardInterrupt("simulated kill")
        calls["n"] += 1
        return original(self)

    monkeypatch.setattr(Trainer, "run_episode", crashing)
    with pytest.raises(KeyboardInterrupt):
        train(train_config(tiny(tmp_path / "killed", episodes=6)))
    monkeypatch.setattr(Trainer, "run_episode", original)
    resumed = train(train_config(tiny(tmp_path / "killed", episodes=6)), resume=True)
    assert calls["n"] == 3 and resumed.episode == 6
    assert losses(tmp_path / "killed") == losses(tmp_path / "straight")
    assert torch.equal(resumed.agent.actor, straight.agent.actor)
    assert torch.equal(resumed.agent.critic_target, straight.agent.critic_target)


def test_fresh_run_refuses_to_overwrite_and_resume_needs_same_config(tmp_path):
    train(train_config(tiny(tmp_path / "r", episodes=2)))
    with pytest.raises(CheckpointError, match="exists"):
        train(train_config(tiny(tmp_path / "r", episodes=2)))
    with pytest.raises(CheckpointError, match="different config"):
        train(train_config(tiny(tmp_path / "r", episodes=3, seed=9)), resume=True)
    with pytest.raises(CheckpointError, match="does not exist"):
        train(train_config(tiny(tmp_path / "none")), resume=True)


def test_nan_loss_stops_training_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    from flock_mj.agent.replay import ReplayBuffer

    original = ReplayBuffer.add

    def poisoned(self, state, action, reward, next_state, done):
        if self.size > 150:
            reward = np.full_like(reward, np.nan)
        return original(self, state, action, reward, next_state, done)

    monkeypatch.setattr(ReplayBuffer, "add", poisoned)
    with pytest.raises(TrainingDivergedError, match=r"non-finite loss in episode \d"):
        train(train_config(tiny(tmp_path / "nan", episodes=8)))
    saved = checkpoint.load(tmp_path / "nan" / "checkpoint.pt", (checkpoint.TRAIN_FORMAT,))
    assert saved["episode"] >= 2 and torch.isfinite(saved["agent"]["actor"]).all()
    ActorPolicy.from_checkpoint(tmp_path / "nan" / "policy.pt")


@pytest.mark.parametrize("bad", [{"episodes": 0}, {"agent": {"batch_size": 40_000}},
                                 {"agent": {"actor_lr": -1.0}}, {"bogus": 1},
                                 {"task": {"protocol": "III"}}, {"task_name": "fly"}])
def test_invalid_train_config_is_refused_before_training(tmp_path, bad):
    with pytest.raises(ConfigError):
        train(train_config(tiny(tmp_path / "bad", **bad)))
    assert not (tmp_path / "bad").exists()


def test_short_training_learns_to_fly_to_the_target(tmp_path):
    task = {"num_uavs": 1, "world": OPEN}
    cfg = train_config({"episodes": 80, "time_limit": 50, "task_name": "navigate_open",
                        "task": task, "agent": {"learning_starts": 200, "hidden": [64, 64],
                                                "actor_lr": 1e-3, "tau": 0.01},
                        "run_dir": str(tmp_path / "learn"), "progress": False,
                        "tensorboard": False, "seed": 0})
    trainer = train(cfg)

    def mean_return(actor: np.ndarray) -> float:
        policy = ActorPolicy(actor, cfg.agent, trainer.task_config)
        out = []
        for seed in range(5):
            env = flock_mj.load("navigate_open", {**task, "random": 10_000 + seed},
                                {"time_limit": 50})
            out.append(run_episode(env, policy)[0].mean_return)
        return float(np.mean(out))

    untrained = mean_return(FlockingDDPG(cfg.agent, seed=0).actor.numpy())
    trained = mean_return(trainer.agent.actor.numpy())
    # Standing still earns the step penalty, -3 x 50 = -150; flying at the target earns progress.
    assert untrained < -140
    assert trained > untrained + 40, (untrained, trained)


# ---------------------------------------------------------------------------------------------
# Checkpoint files


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("p") / "run"
    train(train_config(tiny(run, episodes=2)))
    return run / "policy.pt"


def test_policy_checkpoint_rebuilds_network_and_task(policy_file):
    policy = flock_mj.load_policy(str(policy_file))
    assert policy.task_config.num_uavs == 2 and policy.agent_config.hidden == (32, 32)
    assert policy.task_config.world.side == 400.0
    for k in (1, 3, 50):
        obs = {"state": np.zeros((k, 17), np.float32)}
        assert policy(obs).shape == (k, 2)


def test_missing_checkpoint(tmp_path):
    with pytest.raises(CheckpointError, match=r"nope\.pt"):
        flock_mj.load_policy(str(tmp_path / "nope.pt"))


def test_truncated_checkpoint(tmp_path, policy_file):
    bad = tmp_path / "truncated.pt"
    bad.write_bytes(policy_file.read_bytes()[:5000])
    with pytest.raises(CheckpointError, match=r"truncated\.pt.*(truncated|corrupt)"):
        flock_mj.load_policy(str(bad))


def test_not_a_checkpoint(tmp_path):
    bad = tmp_path / "notes.pt"
    bad.write_text("hello, I am not a checkpoint")
    with pytest.raises(CheckpointError, match=r"notes\.pt"):
        flock_mj.load_policy(str(bad))
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, other)
    with pytest.raises(CheckpointError, match="format"):
        flock_mj.load_policy(str(other))


class _Evil:
    def __reduce__(self):
        return (print, ("pickled code ran",))


def test_pickled_code_is_never_executed(tmp_path, capsys):
    bad = tmp_path / "evil.pt"
    torch.save({"format": checkpoint.POLICY_FORMAT, "payload": _Evil()}, bad)
    with pytest.raises(CheckpointError, match=r"evil\.pt"):
        flock_mj.load_policy(str(bad))
    assert "pickled code ran" not in capsys.readouterr().out


def test_checkpoint_from_another_architecture(tmp_path, policy_file):
    obj = checkpoint.load(policy_file, (checkpoint.POLICY_FORMAT,))
    obj["actor"] = torch.zeros(obj["actor"].numel() + 7)
    bad = tmp_path / "mismatch.pt"
    torch.save(obj, bad)
    with pytest.raises(CheckpointError, match=r"mismatch\.pt.*another architecture"):
        flock_mj.load_policy(str(bad))


def test_atomic_save_leaves_old_file_on_failure(tmp_path):
    path = tmp_path / "c.pt"
    checkpoint.save_atomic({"format": "x", "v": torch.ones(2)}, path)

    with pytest.raises((AttributeError, TypeError, pickle.PicklingError)):
        checkpoint.save_atomic({"format": "x", "w": lambda: 0}, path)
    assert torch.equal(torch.load(path, weights_only=True)["v"], torch.ones(2))
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]


def test_train_config_round_trips_through_checkpoint(tmp_path):
    trainer = train(train_config(tiny(tmp_path / "rt", episodes=2)))
    obj = checkpoint.load(tmp_path / "rt" / "checkpoint.pt", (checkpoint.TRAIN_FORMAT,))
    cfg = checkpoint.config_of(obj, "x")
    assert cfg["agent"]["hidden"] == [32, 32]
    assert dataclasses.asdict(trainer.config)["seed"] == cfg["seed"] == 5
