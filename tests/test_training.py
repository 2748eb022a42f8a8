"""Training runs: seeded determinism, exact resume, learning on an easy task, what is stored and
logged, exploration noise, and clean failures."""

from __future__ import annotations

import csv
import math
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
from flock_mj.config import from_mapping
from flock_mj.env.uav import UavConfig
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
    assert isinstance(a.agent, FlockingDDPG) and isinstance(b.agent, FlockingDDPG)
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
    assert isinstance(resumed.agent, FlockingDDPG) and isinstance(straight.agent, FlockingDDPG)
    assert torch.equal(resumed.agent.actor, straight.agent.actor)
    assert torch.equal(resumed.agent.critic_target, straight.agent.critic_target)


def test_fresh_run_refuses_to_overwrite_and_resume_needs_same_config(tmp_path):
    train(train_config(tiny(tmp_path / "r", episodes=2)))
    with pytest.raises(CheckpointError, match="exists"):
        train(train_config(tiny(tmp_path / "r", episodes=2)))
    with pytest.raises(CheckpointError, match="different config"):
        train(train_config(tiny(tmp_path / "r", episodes=3, seed=9)), resume=True)
    # A run killed before its first checkpoint has nothing to resume: it starts over, saying so.
    with pytest.warns(UserWarning, match="does not exist yet; starting the run from episode 0"):
        started = train(train_config(tiny(tmp_path / "none", episodes=2)), resume=True)
    assert started.episode == 2 and (tmp_path / "none" / "checkpoint.pt").exists()


def test_nan_loss_stops_training_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    from flock_mj.agent.replay import ReplayBuffer

    original = ReplayBuffer.add

    def poisoned(self, state, action, reward, next_state, done):
        if self.size > 150:
            reward = np.full_like(reward, np.nan)
        return original(self, state, action, reward, next_state, done)

    monkeypatch.setattr(ReplayBuffer, "add", poisoned)
    # The NaN rewards reach the critic first; the actor's output follows within the episode.
    with pytest.raises(TrainingDivergedError,
                       match=r"diverged in episode \d+: (the actor's output|a loss) became "
                             r"non-finite.*critic nan"):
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


def test_non_finite_actor_output_is_named_as_such(tmp_path):
    trainer = Trainer(train_config(tiny(tmp_path / "x")))
    trainer.agent.actor[:5] = float("nan")
    with pytest.raises(TrainingDivergedError,
                       match=r"episode 1: the actor's output became non-finite.* at step 1 "):
        trainer.run_episode()


LEARN_SEEDS = range(12)
"""Training seeds of the learning test; at least 5 of them must learn (see below)."""


def _learns(run_dir: Path, seed: int) -> tuple[int, int, float, float]:
    """(untrained arrivals, trained arrivals, untrained and trained mean return) over 10
    held-out open cities, after 100 episodes of one UAV that starts at 5 m/s up to 45 degrees
    off the bearing to its target, 250 m or more away."""
    task = {"num_uavs": 1, "world": {**OPEN, "initial_speed": 5.0, "heading_noise": math.pi / 4}}
    cfg = train_config({"episodes": 100, "time_limit": 60, "task_name": "navigate_open",
                        "task": task, "agent": {"learning_starts": 500, "hidden": [64, 64],
                                                "actor_lr": 1e-3, "tau": 0.01,
                                                "critic_weight_decay": 0.0},
                        "run_dir": str(run_dir), "progress": False, "tensorboard": False,
                        "seed": seed})
    trainer = train(cfg)

    def evaluate(actor: np.ndarray) -> tuple[float, int]:
        policy = ActorPolicy(actor, cfg.agent, trainer.task_config)
        results = [run_episode(flock_mj.load("navigate_open", {**task, "random": 10_000 + s},
                                             {"time_limit": 60}), policy)[0]
                   for s in range(10)]
        return float(np.mean([r.mean_return for r in results])), sum(r.arrived for r in results)

    before, before_arrivals = evaluate(FlockingDDPG(cfg.agent, seed=seed).actor.numpy())
    after, after_arrivals = evaluate(trainer.agent.actor.numpy())
    return before_arrivals, after_arrivals, before, after


@pytest.mark.slow
def test_short_training_learns_to_fly_to_the_target_on_most_seeds(tmp_path):
    # Which seeds learn depends on the CPU's rounding (a seed that learns on one machine can
    # settle on standing still on another), so the claim is a fraction: at least 5 of 12.
    # The test prints how many learned (`pytest tests/test_training.py -k most_seeds -s`, with
    # and without the AVX2 settings of .ci/run): on the AVX-512 machine it was written on, 10
    # and 8 of 12, different seeds stalling; at a rate of 3 in 4, fewer than 5 of 12 has
    # probability ~0.3 %.
    runs = [_learns(tmp_path / f"learn{seed}", seed) for seed in LEARN_SEEDS]
    # The untrained actor holds its speed and does not steer: it arrives only when its start
    # heading happens to point at the target.
    assert all(before <= 4 for before, _, _, _ in runs), runs
    learned = [after >= 8 and r_after > r_before + 50 for _, after, r_before, r_after in runs]
    print(f"{sum(learned)} of {len(learned)} seeds learned")
    assert sum(learned) >= 5, runs


def _greedy_explore(trainer: Trainer):
    """A replacement for `Trainer.explore`: steer at the target and hold 6 m/s, read from the
    state's columns (heading-relative target angle / pi, speed scaled to [-1, 1])."""
    uav = trainer.task_config.uav

    def explore(inputs: np.ndarray) -> np.ndarray:
        steer = np.clip(inputs[:, 2] * np.pi / uav.max_steer, -1, 1)
        speed = (inputs[:, 1] + 1.0) / 2.0 * uav.max_speed
        throttle = np.clip((6.0 - speed) / uav.max_throttle, -1, 1)
        return np.stack([steer, throttle], axis=1).astype(np.float32)
    return explore


@pytest.mark.parametrize("time_limit", [300, 20])
def test_replay_marks_terminations_done_and_time_limits_not(tmp_path, time_limit):
    cfg = tiny(tmp_path / "r", time_limit=time_limit, task={"num_uavs": 2, "world": OPEN},
               agent={"learning_starts": 10_000, "replay_size": 10_000, "hidden": [8, 8]})
    trainer = Trainer(train_config(cfg))
    trainer.explore = _greedy_explore(trainer)  # type: ignore[method-assign]
    row = trainer.run_episode()
    outcome = trainer.env.task.outcome()
    replay = trainer.replay
    not_done = replay.not_done[:len(replay), 0]
    if time_limit == 300:
        # Both UAVs fly straight to the target: each stores one row per step up to its arrival,
        # the last of which is a termination (not bootstrapped).
        assert outcome.arrived.all() and row["steps"] < time_limit
        assert len(replay) == int(outcome.finish_step.sum())
        assert int((not_done == 0).sum()) == 2
    else:
        # Nobody arrives in 20 steps: the time limit truncates, every row is bootstrapped.
        assert not outcome.arrived.any() and not outcome.crashed.any()
        assert row["steps"] == 20 and len(replay) == 2 * 20
        assert (not_done == 1).all()
        # Rows are (UAV 0, UAV 1) per step: each step's next states are the next step's states.
        np.testing.assert_array_equal(replay.next_state[:38], replay.state[2:40])


def test_exploration_noise_has_the_paper_scale_in_action_units(tmp_path):
    # N(0, (0.05, 0.25)) (§3.1): 0.05 pi rad of steering and 0.25 of throttle in the action's
    # own units, whatever the action limits that normalise them.
    for uav, std in (({}, (0.05, 0.25)), ({"max_steer": 0.5, "max_throttle": 2.0}, (0.02, 0.1))):
        cfg = tiny(tmp_path / "n", task={"num_uavs": 2, "world": OPEN, "uav": uav},
                   agent={"noise_std": std, "final_init": 1e-9, "hidden": [8, 8]})
        trainer = Trainer(train_config(cfg))
        inputs = np.zeros((20_000, 17), np.float32)
        mu = trainer.agent.act(inputs)
        noise = (trainer.explore(inputs) - mu) * trainer.scale
        limits = from_mapping(UavConfig, uav)
        assert np.abs(mu).max() < 1e-6
        assert (limits.max_steer, limits.max_throttle) == tuple(trainer.scale)
        expected = np.array([std[0] * np.pi, std[1]])
        # 20,000 draws: the sample std is within 2% of the true one with overwhelming odds
        # (relative standard error 0.5%); clipping at the action limits cuts beyond 4 sigma.
        np.testing.assert_allclose(noise.std(axis=0), expected, rtol=0.02)
        assert (np.abs(noise.mean(axis=0)) < 4 * expected / np.sqrt(20_000)).all()


def test_tensorboard_logs_every_episode_as_the_csv(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = tmp_path / "tb"
    train(train_config(tiny(run, episodes=3, tensorboard=True)))
    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    with (run / "log.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3
    for tag in ("return", "critic_loss", "term_step", "success"):
        logged = events.Scalars(tag)
        assert [e.step for e in logged] == [1, 2, 3]
        np.testing.assert_allclose([e.value for e in logged], [float(r[tag]) for r in rows],
                                   rtol=1e-6)


# ---------------------------------------------------------------------------------------------
# Checkpoint files


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> tuple[Trainer, Path]:
    run = tmp_path_factory.mktemp("p") / "run"
    return train(train_config(tiny(run, episodes=2))), run / "policy.pt"


@pytest.fixture(scope="module")
def policy_file(trained) -> Path:
    return trained[1]


def test_policy_checkpoint_rebuilds_network_and_task(trained):
    trainer, path = trained
    policy = flock_mj.load_policy(str(path))
    assert isinstance(policy, ActorPolicy)
    assert policy.task_config == trainer.task_config and policy.agent_config.hidden == (32, 32)
    assert policy.task_config.world.side == 400.0
    assert isinstance(trainer.agent, FlockingDDPG)
    assert policy.meta["large_products"] == trainer.agent.products
    saved = checkpoint.load(path, (checkpoint.POLICY_FORMAT,))["actor"]
    assert torch.equal(saved, trainer.agent.actor)
    assert not torch.equal(trainer.agent.actor, FlockingDDPG(trainer.config.agent, seed=5).actor)
    rng = np.random.default_rng(0)
    for k in (1, 3, 50):
        state = rng.uniform(-1, 1, (k, 17)).astype(np.float32)
        expected = trainer.agent.act(state) * trainer.scale
        # The policy computes in float64 on the same float32 weights (agent.policy), the
        # trainer's actor in float32: equal to float32 rounding.
        np.testing.assert_allclose(policy({"state": state}), expected, rtol=0, atol=1e-6)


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
