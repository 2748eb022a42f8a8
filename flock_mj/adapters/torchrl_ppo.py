"""MAPPO and IPPO with TorchRL's own losses on `FlockTorchRLEnv`: one actor shared by every UAV
(as Flocking-DDPG shares its actor; `torchrl_actor`), a critic over the global state (MAPPO) or
each UAV's own state (IPPO), clipped PPO with GAE. The actor exports to a flock_mj policy file.
Needs `flock_mj[torchrl]`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from flock_mj.adapters import missing_extra
from flock_mj.adapters.torchrl import GROUP, FlockTorchRLEnv
from flock_mj.adapters.torchrl_actor import (
    collect,
    export_run,
    make_env,
    shared_actor,
)
from flock_mj.agent.training import TrainingDivergedError
from flock_mj.config import check_int, check_range
from flock_mj.errors import ConfigError

try:
    import torch
    from tensordict.nn import TensorDictModule
    from torch import nn
    from torchrl.data import LazyTensorStorage, ReplayBuffer, SamplerWithoutReplacement
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import ClipPPOLoss, ValueEstimators
except ImportError as e:
    raise missing_extra("torchrl", __name__) from e

ALGORITHMS = ("mappo", "ippo")
"""MAPPO: centralised critic on the global state; IPPO: each UAV's critic on its own state."""


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """A PPO run on `navigate`; budgets in flock steps (one step of one flock of K UAVs)."""

    algorithm: str = "mappo"
    """One of ALGORITHMS."""
    num_uavs: int = 3
    """K, the paper's Protocol I training flock."""
    protocol: str = "I"
    frames: int = 177_132
    """Flock steps of training: Flocking-DDPG's shipped Protocol I run took 177,132."""
    num_envs: int = 32
    """Flocks stepped together."""
    rollout: int = 100
    """Steps per flock per batch (a batch holds num_envs * rollout flock steps)."""
    epochs: int = 4
    minibatch: int = 800
    """Flock steps per gradient step."""
    lr: float = 3e-4
    gamma: float = 0.99
    lmbda: float = 0.95
    clip: float = 0.2
    entropy: float = 1e-3
    hidden: tuple[int, int] = (300, 400)
    """The actor's hidden layers: the paper's, so the actor exports to a flock_mj policy."""
    critic_hidden: int = 256
    time_limit: int = 500
    seed: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(f"PPOConfig.algorithm = {self.algorithm!r}; allowed: "
                              f"{list(ALGORITHMS)}")
        for name in ("num_uavs", "frames", "num_envs", "rollout", "epochs", "minibatch",
                     "critic_hidden", "time_limit"):
            check_int("PPOConfig", name, getattr(self, name), 1)
        check_int("PPOConfig", "seed", self.seed, 0)
        for name in ("lr", "clip"):
            check_range("PPOConfig", name, getattr(self, name), 0.0, math.inf, low_open=True)
        for name in ("gamma", "lmbda"):
            check_range("PPOConfig", name, getattr(self, name), 0.0, 1.0)


def build(config: PPOConfig) -> tuple[FlockTorchRLEnv, ProbabilisticActor, TensorDictModule]:
    """The environment, the stochastic actor and the critic of a run."""
    env = make_env(config.num_envs, config.num_uavs, config.protocol, config.time_limit,
                   config.seed)
    k, s = env.venv.num_uavs, env.venv.config.state_size
    actor = shared_actor(env, config.hidden)
    centralised = config.algorithm == "mappo"
    critic = TensorDictModule(
        MultiAgentMLP(s, 1, k, centralized=centralised, share_params=True, depth=2,
                      num_cells=config.critic_hidden, activation_class=nn.Tanh),
        in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return env, actor, critic


def train(config: PPOConfig, log: Callable[[dict[str, float]], None] | None = None
          ) -> tuple[ProbabilisticActor, list[dict[str, float]]]:
    """Trains; returns the actor and one log row per batch (flock steps so far, mean episode
    return per UAV of the flocks that finished in the batch, minibatches skipped so far for a
    non-finite loss, wall-clock).

    Raises:
        TrainingDivergedError: a network parameter became non-finite.
    """
    env, actor, critic = build(config)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=config.clip, entropy_coeff=config.entropy,
                       normalize_advantage=False)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"),
                  sample_log_prob=(GROUP, "log_prob"), value=(GROUP, "state_value"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=config.gamma, lmbda=config.lmbda)
    optimiser = torch.optim.Adam(loss.parameters(), config.lr)
    per_batch = config.num_envs * config.rollout
    buffer = ReplayBuffer(storage=LazyTensorStorage(per_batch),
                          sampler=SamplerWithoutReplacement(),
                          batch_size=max(1, config.minibatch))
    rows: list[dict[str, float]] = []
    td = env.reset()
    episode_return = torch.zeros(config.num_envs, env.venv.num_uavs)
    frames, skipped, start = 0, 0, time.monotonic()
    while frames < config.frames:
        batch, td, returns = collect(env, actor, td, config.rollout, episode_return)
        with torch.no_grad():
            loss.value_estimator(batch, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
        buffer.extend(batch.reshape(-1))
        for _ in range(config.epochs):
            for _ in range(max(1, per_batch // config.minibatch)):
                parts = loss(buffer.sample())
                total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                if not torch.isfinite(total):  # a saturated action's log-probability: skip
                    skipped += 1
                    continue
                optimiser.zero_grad()
                total.backward()
                norm = nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                if not torch.isfinite(norm):  # a finite loss can still have an infinite slope
                    skipped += 1
                    continue
                optimiser.step()
        frames += per_batch
        if not all(torch.isfinite(p).all() for p in loss.parameters()):
            raise TrainingDivergedError(f"PPO diverged after {frames} flock steps: a parameter "
                                        "became non-finite")
        row = {"frames": float(frames), "episodes": float(len(returns)), "skipped": skipped,
               "return": float(np.mean(returns)) if returns else math.nan,
               "wall_s": time.monotonic() - start}
        rows.append(row)
        if log is not None:
            log(row)
    env.close()
    return actor, rows


def export_policy(actor: ProbabilisticActor, config: PPOConfig, path: str | Path,
                  meta: dict[str, Any] | None = None) -> Path:
    """Writes the deterministic actor (tanh of the location head) as a flock_mj policy file,
    which `flock_mj.load_policy(path)` flies like Flocking-DDPG's."""
    return export_run(actor, config, path, "ppo", meta)
