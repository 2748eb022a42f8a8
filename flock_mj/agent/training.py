"""Flocking-DDPG training (Table 1): every UAV acts and stores its transition, then one update."""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flock_mj.agent import checkpoint, swarm
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.replay import ReplayBuffer
from flock_mj.config import changed_fields, check_choice, check_int, from_mapping, to_dict
from flock_mj.env import rewards, suite
from flock_mj.env.task import TaskConfig
from flock_mj.errors import CheckpointError, FlockError


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run."""

    episodes: int = 1000
    """M, the number of episodes (§3.1)."""
    time_limit: int = 500
    """T, steps per episode (§3.1)."""
    task_name: str = "navigate"
    """Registered task to train on."""
    task: TaskConfig = dataclasses.field(default_factory=TaskConfig)
    """Changes to the task's defaults: fields left at TaskConfig's defaults take the registered
    task's own (e.g. navigate_open's empty world). K = 3 UAVs by default (§3.1)."""
    agent: DDPGConfig = dataclasses.field(default_factory=DDPGConfig)
    seed: int = 0
    """Seeds the networks, the noise, the sampling and the training cities."""
    threads: int = 1
    """torch intra-op threads; 1 is fastest at batch 64 and leaves a core for another run."""
    checkpoint_every: int = 25
    """Episodes between checkpoints (and always after the last)."""
    run_dir: str = "runs/default"
    """Checkpoint, CSV and TensorBoard logs go here."""
    progress: bool = True
    """Show a tqdm progress bar."""
    tensorboard: bool = True
    """Also log to TensorBoard under run_dir/tb."""
    flock_sizes: tuple[int, ...] = ()
    """Train across flock sizes: each episode's K is drawn uniformly from these (the noise
    generator draws it); empty: every episode uses task.num_uavs."""

    def __post_init__(self) -> None:
        check_int("TrainConfig", "episodes", self.episodes, 1)
        check_int("TrainConfig", "time_limit", self.time_limit, 1)
        check_choice("TrainConfig", "task_name", self.task_name, suite.ALL_TASKS)
        check_int("TrainConfig", "seed", self.seed, 0, 999_999)
        check_int("TrainConfig", "threads", self.threads, 1)
        check_int("TrainConfig", "checkpoint_every", self.checkpoint_every, 1)
        for i, k in enumerate(self.flock_sizes):
            check_int("TrainConfig", f"flock_sizes[{i}]", k, 1)


class TrainingDivergedError(FlockError):
    """A loss became NaN or infinite; nothing from the bad episode was written."""


LOG_FIELDS = ("episode", "num_uavs", "steps", "total_steps", "updates", "return", "success", "arrived",
              "crash_rate", "collision_rate", "critic_loss", "actor_loss", "mean_q",
              *(f"term_{t}" for t in rewards.TERMS), "wall_s", "updates_per_s")


class Trainer:
    """Holds everything a run needs; `run()` trains to `config.episodes`, checkpointing."""

    def __init__(self, config: TrainConfig):
        self.config = config
        self.run_dir = Path(config.run_dir)
        self.ckpt_path = self.run_dir / "checkpoint.pt"
        torch.set_num_threads(config.threads)
        torch.set_flush_denormal(True)  # subnormal Adam state slows updates (MUJOCO-FACTS)
        task_kwargs = changed_fields(config.task, TaskConfig())
        # One environment per flock size, all drawing their cities from one random state.
        self.city_random = np.random.RandomState(config.seed)
        sizes = config.flock_sizes or (config.task.num_uavs,)
        self.envs = {k: suite.load(config.task_name,
                                   {**task_kwargs, "num_uavs": k, "random": self.city_random},
                                   {"time_limit": config.time_limit}) for k in sizes}
        self.env = self.envs[sizes[0]]
        self.task_config = self.env.task.config
        """The resolved task: what the policy is trained on and is evaluated with."""
        self._neighbours = self.task_config.num_neighbours
        width = swarm.input_size(self.task_config.state_size, self._neighbours)
        self.agent: FlockingDDPG | swarm.SwarmDDPG = (
            swarm.SwarmDDPG(config.agent, self.task_config.state_size, self._neighbours,
                            seed=config.seed)
            if config.agent.architecture == "deepsets"
            else FlockingDDPG(config.agent, width, 2, seed=config.seed))
        self.replay = ReplayBuffer(config.agent.replay_size, width, 2)
        self.rng = np.random.default_rng(config.seed)
        self.episode = 0
        self.total_steps = 0
        self.updates = 0
        self.wall_s = 0.0
        uav = config.task.uav
        self._scale = np.array([uav.max_steer, uav.max_throttle])
        # Noise std in normalised units: steering std is given in units of pi (§3.1).
        std = config.agent.noise_std
        self._noise_std = np.array([std[0] * np.pi / uav.max_steer, std[1] / uav.max_throttle])

    # ------------------------------------------------------------------------------------------
    def run_episode(self) -> dict[str, float]:
        """One training episode; returns its log row."""
        cfg = self.config.agent
        sizes = self.config.flock_sizes
        k = int(sizes[self.rng.integers(len(sizes))]) if len(sizes) > 1 else \
            self.env.task.config.num_uavs
        env, agent, replay = self.envs[k], self.agent, self.replay
        ts = env.reset()
        total = np.zeros(k)
        terms = np.zeros(len(rewards.TERMS))
        sums = torch.zeros(3)
        updates, steps = 0, 0
        state = swarm.agent_input(ts.observation, self._neighbours)
        active = ts.observation["active"] > 0.5
        while not ts.last():
            noise = self.rng.normal(0.0, self._noise_std, size=(k, 2))
            mu = agent.act(state)
            if not np.isfinite(mu).all():
                raise TrainingDivergedError(
                    f"non-finite loss in episode {self.episode + 1}: the actor outputs "
                    f"{mu.tolist()} at step {steps + 1}, after update {self.updates + updates}; "
                    f"the last good checkpoint {self.ckpt_path} was left untouched")
            action = np.clip(mu + noise, -1.0, 1.0).astype(np.float32)
            ts = env.step(action * self._scale)
            next_state = swarm.agent_input(ts.observation, self._neighbours)
            next_active = ts.observation["active"] > 0.5
            # Only UAVs flying before the step store a transition; arriving or crashing ends a
            # UAV's episode (not_done = 0); the time limit is a truncation (bootstrapped).
            replay.add(state[active], action[active], ts.reward[active], next_state[active],
                       ~next_active[active])
            total += ts.reward
            terms += env.task.reward_term_totals()
            state, active = next_state, next_active
            steps += 1
            if len(replay) > cfg.learning_starts:
                info = agent.update(replay.sample(cfg.batch_size, self.rng))
                sums += torch.stack(info)
                updates += 1
        outcome = env.task.outcome()
        means = (sums / max(updates, 1)).tolist()
        if updates and not all(np.isfinite(means)):
            raise TrainingDivergedError(
                f"non-finite loss in episode {self.episode + 1} (updates {self.updates + 1}-"
                f"{self.updates + updates}): critic {means[0]}, actor {means[1]}, Q {means[2]}; "
                f"the last good checkpoint {self.ckpt_path} was left untouched")
        self.total_steps += steps
        self.updates += updates
        self.episode += 1
        row: dict[str, float] = {
            "episode": self.episode, "num_uavs": k, "steps": steps,
            "total_steps": self.total_steps,
            "updates": self.updates, "return": float(total.mean()),
            "success": float(outcome.success), "arrived": float(outcome.arrived.mean()),
            "crash_rate": float(outcome.crashed.mean()),
            "collision_rate": float(outcome.collided.mean()),
            "critic_loss": means[0], "actor_loss": means[1], "mean_q": means[2],
        }
        row.update({f"term_{t}": float(v / k) for t, v in zip(rewards.TERMS, terms, strict=True)})
        return row

    # ------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "format": checkpoint.TRAIN_FORMAT,
            "config": json.dumps({**to_dict(self.config),
                                  "resolved_task": to_dict(self.task_config)}),
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "rng": checkpoint.rng_to_json(self.rng),
            "env_random": checkpoint.rng_to_json(self.city_random),
            "episode": self.episode, "total_steps": self.total_steps, "updates": self.updates,
            "wall_s": self.wall_s,
        }

    def save(self) -> None:
        checkpoint.save_atomic(self.state_dict(), self.ckpt_path)

    def restore(self) -> None:
        """Loads the run's checkpoint; its config must match this run's (episodes may grow)."""
        obj = checkpoint.load(self.ckpt_path, (checkpoint.TRAIN_FORMAT,))
        saved = checkpoint.config_of(obj, self.ckpt_path)
        mine = to_dict(self.config)
        ignore = {"episodes", "progress", "tensorboard", "checkpoint_every", "run_dir",
                  "resolved_task"}
        diff = sorted(k for k in set(saved) | set(mine)
                      if k not in ignore and saved.get(k) != mine.get(k))
        if diff:
            raise CheckpointError(f"checkpoint {self.ckpt_path} was written with a different "
                                  f"config (fields {diff}); resume with the same settings")
        try:
            self.agent.load_state_dict(obj["agent"])
            self.replay.load_state_dict(obj["replay"])
            checkpoint.rng_from_json(self.rng, obj["rng"])
            checkpoint.rng_from_json(self.city_random, obj["env_random"])
        except (KeyError, AssertionError, RuntimeError, ValueError, TypeError) as e:
            raise CheckpointError(f"checkpoint {self.ckpt_path} is incomplete or from another "
                                  f"architecture: {type(e).__name__}: {e}") from e
        self.episode, self.total_steps = int(obj["episode"]), int(obj["total_steps"])
        self.updates, self.wall_s = int(obj["updates"]), float(obj["wall_s"])

    def export_policy(self, path: str | Path, meta: dict[str, Any] | None = None) -> None:
        """Writes the actor alone (a few hundred kB) with the config to rebuild it."""
        config = {**to_dict(self.config), "resolved_task": to_dict(self.task_config),
                  "meta": {"episodes": self.episode,
                                                      "updates": self.updates,
                                                      "train_wall_s": round(self.wall_s, 1),
                                                      **(meta or {})}}
        checkpoint.save_atomic({"format": checkpoint.POLICY_FORMAT, "config": json.dumps(config),
                                "actor": self.agent.actor.clone()}, path)


def train_config(values: dict[str, Any] | None = None) -> TrainConfig:
    """A TrainConfig from a nested mapping; unknown keys raise ConfigError."""
    return from_mapping(TrainConfig, values or {})


def train(config: TrainConfig, resume: bool = False) -> Trainer:
    """Trains to `config.episodes`, writing checkpoint.pt, log.csv, tb/ and policy.pt in run_dir.

    Args:
        config: the run.
        resume: continue from run_dir/checkpoint.pt (CSV rows after it are dropped).

    Raises:
        CheckpointError: `resume` without a usable checkpoint, or a fresh run over an old one.
        TrainingDivergedError: a loss became non-finite (the last checkpoint stays valid).
    """
    trainer = Trainer(config)
    log_path = trainer.run_dir / "log.csv"
    if resume:
        trainer.restore()
    elif trainer.ckpt_path.exists():
        raise CheckpointError(f"{trainer.ckpt_path} exists; pass resume=True (--resume) to "
                              "continue it, or choose another run_dir")
    trainer.run_dir.mkdir(parents=True, exist_ok=True)
    rows = _read_log(log_path, trainer.episode)
    writer = _tensorboard(trainer, config)
    bar = None
    if config.progress:
        from tqdm import tqdm

        bar = tqdm(total=config.episodes, initial=trainer.episode, unit="ep", dynamic_ncols=True)
    try:
        with log_path.open("w", newline="") as f:
            out = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            out.writeheader()
            out.writerows(rows)
            f.flush()
            while trainer.episode < config.episodes:
                t0, u0 = time.perf_counter(), trainer.updates
                row = trainer.run_episode()
                dt = time.perf_counter() - t0
                trainer.wall_s += dt
                row["wall_s"] = round(trainer.wall_s, 2)
                row["updates_per_s"] = round((trainer.updates - u0) / dt, 1)
                rows.append(row)
                out.writerow(row)
                f.flush()
                if writer is not None:
                    for key, value in row.items():
                        if key != "episode":
                            writer.add_scalar(key, value, int(row["episode"]))
                if trainer.episode % config.checkpoint_every == 0 or \
                        trainer.episode == config.episodes:
                    trainer.save()
                    trainer.export_policy(trainer.run_dir / "policy.pt")
                if bar is not None:
                    recent = rows[-50:]
                    bar.set_postfix(ret=f"{np.mean([r['return'] for r in recent]):.0f}",
                                    success=f"{np.mean([r['success'] for r in recent]):.2f}",
                                    ups=row["updates_per_s"])
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return trainer


def _read_log(path: Path, upto: int) -> list[dict[str, Any]]:
    """Rows of an existing CSV log up to episode `upto` (later ones are redone on resume)."""
    if upto == 0 or not path.exists():
        return []
    with path.open(newline="") as f:
        rows = [{k: _number(v) for k, v in r.items()} for r in csv.DictReader(f)]
    return [r for r in rows if r["episode"] <= upto]


def _number(text: str) -> float:
    value = float(text)
    return int(value) if value.is_integer() else value


def _tensorboard(trainer: Trainer, config: TrainConfig) -> Any:
    if not config.tensorboard:
        return None
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(trainer.run_dir / "tb"), purge_step=trainer.episode + 1)
