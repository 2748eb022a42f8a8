"""Flocking-DDPG training (Table 1): every UAV acts and stores its transition, then one update."""

from __future__ import annotations

import contextlib
import json
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flock_mj.agent import checkpoint, flush, rundir, swarm
from flock_mj.agent.config import (
    NEIGHBOUR_ARCHITECTURES,
    RESUMABLE_CHANGES,
    TrainConfig,
    normalised_noise_std,
)
from flock_mj.agent.ddpg import FlockingDDPG
from flock_mj.agent.replay import ReplayBuffer
from flock_mj.config import changed_fields, from_mapping, to_dict
from flock_mj.env import rewards, suite
from flock_mj.env.task import TaskConfig
from flock_mj.errors import CheckpointError, FlockError
from flock_mj.safety.barrier import BarrierFilter


class TrainingDivergedError(FlockError):
    """A loss or the actor's output became NaN or infinite; nothing from the bad episode was
    written."""


LOG_FIELDS = ("episode", "num_uavs", "steps", "total_steps", "updates", "return", "success",
              "arrived", "crash_rate", "collision_rate", "shielded", "critic_loss", "actor_loss",
              "mean_q",
              *(f"term_{t}" for t in rewards.TERMS), "wall_s", "updates_per_s")


@contextlib.contextmanager
def torch_settings(threads: int) -> Iterator[None]:
    """torch's intra-op thread count and flush-to-zero of subnormals, for one run only.

    Both are process state (flushing is per thread: `agent.flush` gives the update's worker
    threads the same mode), so they are set here, around a run, never at import. Flushing matters:
    after ~12k updates 5-21% of Adam's state is subnormal, which slowed an update from 6.4 to
    7.2 ms. On exit the thread count is restored and flushing turned off again (torch cannot
    report the mode it found).
    """
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    flush.set_flush_denormal(True)
    try:
        yield
    finally:
        flush.set_flush_denormal(False)
        torch.set_num_threads(before)


class Trainer:
    """Holds everything a run needs; `train` drives it to `config.episodes`, checkpointing."""

    def __init__(self, config: TrainConfig):
        self.config = config
        self.run_dir = Path(config.run_dir)
        self.ckpt_path = self.run_dir / "checkpoint.pt"
        self.policy_path = self.run_dir / "policy.pt"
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
        self.num_neighbours = self.task_config.num_neighbours
        width = swarm.input_size(self.task_config.state_size, self.num_neighbours)
        self.agent: FlockingDDPG | swarm.SwarmDDPG = (
            swarm.SwarmDDPG(config.agent, self.task_config.state_size, self.num_neighbours,
                            seed=config.seed)
            if config.agent.architecture in NEIGHBOUR_ARCHITECTURES
            else FlockingDDPG(config.agent, width, 2, seed=config.seed))
        self.replay = ReplayBuffer(config.agent.replay_size, width, 2)
        self.rng = np.random.default_rng(config.seed)
        self.episode = 0
        self.total_steps = 0
        self.updates = 0
        self.wall_s = 0.0
        uav = self.task_config.uav
        self.scale = np.array([uav.max_steer, uav.max_throttle])
        """Action-spec units per normalised unit: (steering rad, throttle)."""
        self.noise_std = normalised_noise_std(config.agent, uav)
        """Exploration noise std in normalised units; the steering std is given in units of pi
        (§3.1)."""
        self.shield = shield(config.shield, self.task_config)
        """The filter every exploring action passes (None: no shield)."""

    # ------------------------------------------------------------------------------------------
    def explore(self, inputs: np.ndarray) -> np.ndarray:
        """mu(x) + N(0, noise_std), clipped to [-1, 1]: (K, D) agent inputs -> (K, 2) float32
        normalised actions.

        Raises:
            TrainingDivergedError: the actor's output is not finite.
        """
        noise = self.rng.normal(0.0, self.noise_std, size=(len(inputs), 2))
        mu = self.agent.act(inputs)
        if not np.isfinite(mu).all():
            raise TrainingDivergedError(f"the actor's output became non-finite: {mu.tolist()}")
        return np.clip(mu + noise, -1.0, 1.0).astype(np.float32)

    def run_episode(self) -> dict[str, float]:
        """One training episode; returns its log row (without the timing fields)."""
        cfg, replay, sizes = self.config.agent, self.replay, self.config.flock_sizes
        k = int(sizes[self.rng.integers(len(sizes))]) if len(sizes) > 1 else \
            self.task_config.num_uavs
        env = self.envs[k]
        ts = env.reset()
        returns, terms, losses = np.zeros(k), np.zeros(len(rewards.TERMS)), torch.zeros(3)
        steps = updates = shielded = flying = 0
        state = swarm.agent_input(ts.observation, self.num_neighbours)
        active = ts.observation["active"] > 0.5
        while not ts.last():
            try:
                action = self.explore(state)
            except TrainingDivergedError as e:
                raise self._diverged(f"{e} at step {steps + 1}", updates, losses) from None
            flown = action * self.scale
            if self.shield is not None:  # the replay stores what flew (shielded RL)
                flown = self.shield.filter(ts.observation, flown)
                action = (flown / self.scale).astype(np.float32)
                shielded += int(self.shield.last_modified.sum())
                flying += int(active.sum())
            ts = env.step(flown)
            next_state = swarm.agent_input(ts.observation, self.num_neighbours)
            next_active = ts.observation["active"] > 0.5
            # Only UAVs flying before the step store a transition; arriving or crashing ends a
            # UAV's episode (done: not bootstrapped); the time limit is a truncation (bootstrapped).
            replay.add(state[active], action[active], ts.reward[active], next_state[active],
                       ~next_active[active])
            returns += ts.reward
            terms += env.task.reward_term_totals()
            state, active = next_state, next_active
            steps += 1
            if len(replay) > cfg.learning_starts:
                losses += torch.stack(self.agent.update(replay.sample(cfg.batch_size, self.rng)))
                updates += 1
        means = (losses / max(updates, 1)).tolist()
        if updates and not np.isfinite(means).all():
            raise self._diverged("a loss became non-finite", updates, losses)
        self.total_steps += steps
        self.updates += updates
        self.episode += 1
        outcome = env.task.outcome()
        row: dict[str, float] = {
            "episode": self.episode, "num_uavs": k, "steps": steps,
            "total_steps": self.total_steps, "updates": self.updates,
            "return": float(returns.mean()), "success": float(outcome.success),
            "arrived": float(outcome.arrived.mean()), "crash_rate": float(outcome.crashed.mean()),
            "collision_rate": float(outcome.collided.mean()),
            "shielded": shielded / max(flying, 1),
            "critic_loss": means[0], "actor_loss": means[1], "mean_q": means[2],
            **{f"term_{t}": float(v / k) for t, v in zip(rewards.TERMS, terms, strict=True)},
        }
        return row

    def _diverged(self, what: str, updates: int, losses: torch.Tensor) -> TrainingDivergedError:
        c, a, q = (losses / max(updates, 1)).tolist()
        done = (f"updates {self.updates + 1}-{self.updates + updates} of this episode had mean "
                f"losses: critic {c}, actor {a}, Q {q}") if updates else "no update this episode"
        return TrainingDivergedError(
            f"training diverged in episode {self.episode + 1}: {what} ({done}); the last good "
            f"checkpoint {self.ckpt_path} was left untouched")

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
        """Writes run_dir/policy.pt, then run_dir/checkpoint.pt, each atomically.

        In this order policy.pt is never older than checkpoint.pt, whenever a run is killed.

        Raises:
            RunDirError: the directory is not writable or full; the last checkpoint is intact.
        """
        last = self.last_good()
        with rundir.disk_errors("policy", self.policy_path, last):
            self.export_policy(self.policy_path)
        with rundir.disk_errors("checkpoint", self.ckpt_path, last):
            checkpoint.save_atomic(self.state_dict(), self.ckpt_path)

    def last_good(self) -> str:
        """What survives a failed write, for error messages."""
        if not self.ckpt_path.exists():
            return "no checkpoint had been written yet"
        return f"the last checkpoint {self.ckpt_path} is intact"

    def restore(self) -> None:
        """Loads the run's checkpoint; its config must match this run's (episodes may grow)."""
        obj = checkpoint.load(self.ckpt_path, (checkpoint.TRAIN_FORMAT,))
        saved = _with_defaults(checkpoint.config_of(obj, self.ckpt_path), self.ckpt_path)
        mine = to_dict(self.config)
        diff = sorted(k for k in (set(saved) | set(mine)) - RESUMABLE_CHANGES - {"resolved_task"}
                      if saved.get(k) != mine.get(k))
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
        run: dict[str, Any] = {"episodes": self.episode, "updates": self.updates,
                               "train_wall_s": round(self.wall_s, 1)}
        if isinstance(self.agent, FlockingDDPG):  # which products trained it (agent.products)
            run["large_products"] = self.agent.products
        config = {**to_dict(self.config), "resolved_task": to_dict(self.task_config),
                  "meta": {**run, **(meta or {})}}
        checkpoint.save_atomic({"format": checkpoint.POLICY_FORMAT, "config": json.dumps(config),
                                "actor": self.agent.actor.clone()}, path)


def _with_defaults(saved: dict[str, Any], path: Path) -> dict[str, Any]:
    """A saved config with the fields it predates at their defaults, so that a checkpoint
    written before a field was added (e.g. `DDPGConfig.smoothness`) still resumes.

    Raises:
        CheckpointError: the saved config is no valid TrainConfig.
    """
    values = {k: v for k, v in saved.items() if k != "resolved_task"}
    try:
        return {**to_dict(train_config(values)), "resolved_task": saved.get("resolved_task")}
    except (FlockError, TypeError, ValueError) as e:
        raise CheckpointError(f"checkpoint {path} has an invalid config: {e}") from e


def shield(kind: str, task: TaskConfig) -> BarrierFilter | None:
    """The training shield `kind` (`TrainConfig.shield`) for `task` (None for "none"): the
    barrier filter on the actor's own neighbour slots, whose radius also caps the speed (9.35
    m/s at 100 m). `load_policy` flies an actor trained with it inside the filter that reads
    every flockmate in range instead (`policies.shielded`)."""
    if kind == "none":
        return None
    return BarrierFilter(None, task.uav, neighbour_radius=task.neighbour_radius)


def train_config(values: dict[str, Any] | None = None) -> TrainConfig:
    """A TrainConfig from a nested mapping; unknown keys raise ConfigError."""
    return from_mapping(TrainConfig, values or {})


def train(config: TrainConfig, resume: bool = False) -> Trainer:
    """Trains to `config.episodes`, writing checkpoint.pt, policy.pt, log.csv and tb/ in run_dir.

    The run directory is locked for the duration; torch runs with `config.threads` threads.

    Args:
        config: the run.
        resume: continue from run_dir/checkpoint.pt (CSV rows after it are dropped); with no
            checkpoint there yet (a run killed before its first), start from the beginning.

    Raises:
        RunDirInUseError (a ConfigError): run_dir is in use by another process.
        RunDirError (an EnvironmentFault, not a ValueError): run_dir is not writable, or full.
        RunExistsError (a CheckpointError): a fresh run in a directory that already holds a
            run's checkpoint, policy, log or TensorBoard files (nothing there is touched).
        CheckpointError: a mismatched checkpoint.
        TrainingDivergedError: a loss became non-finite (the last checkpoint stays valid).
    """
    with rundir.RunLock(config.run_dir), torch_settings(config.threads):
        trainer = Trainer(config)
        _start(trainer, resume)
        with rundir.RunOutputs(trainer.run_dir, LOG_FIELDS, trainer.episode, config.episodes,
                               config.tensorboard, config.progress,
                               trainer.last_good) as outputs:
            while trainer.episode < config.episodes:
                t0, u0 = time.perf_counter(), trainer.updates
                row = trainer.run_episode()
                dt = time.perf_counter() - t0
                trainer.wall_s += dt
                row["wall_s"] = round(trainer.wall_s, 2)
                row["updates_per_s"] = round((trainer.updates - u0) / dt, 1)
                outputs.write(row)
                if trainer.episode % config.checkpoint_every == 0 or \
                        trainer.episode == config.episodes:
                    trainer.save()
    return trainer


def _start(trainer: Trainer, resume: bool) -> None:
    """Restores a resumed run, or refuses to start a fresh one in a directory holding a run."""
    if not resume:
        rundir.check_fresh(trainer.run_dir)  # before anything in the directory is touched
    # We hold the lock: the library's own temporary files there are a dead run's.
    rundir.remove_temporaries(trainer.run_dir)
    if resume and trainer.ckpt_path.exists():
        trainer.restore()
    elif resume:
        warnings.warn(f"{trainer.ckpt_path} does not exist yet; starting the run from episode 0",
                      stacklevel=3)
