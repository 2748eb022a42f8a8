"""MASAC and ISAC with TorchRL's own SAC loss on `FlockTorchRLEnv`: one Tanh-normal actor
shared by every UAV (`torchrl_actor`, as Flocking-DDPG shares its actor), twin Q critics over
the global state and the UAV's action (MASAC) or the UAV's own state and action (ISAC), with a
learned entropy temperature and soft target critics. Experience is collected from several
flocks at once into a replay memory of flock steps; each batch is followed by a fixed number of
gradient steps (BenchMARL's off-policy defaults: 6,000 flock steps, then 1,000 updates of 400).
The actor exports to a flock_mj policy file. Needs `flock_mj[torchrl]`.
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
    from torchrl.data import LazyTensorStorage, RandomSampler, ReplayBuffer
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor
    from torchrl.objectives import SACLoss, SoftUpdate, ValueEstimators
except ImportError as e:
    raise missing_extra("torchrl", __name__) from e

ALGORITHMS = ("masac", "isac")
"""MASAC: each UAV's Q critic reads the global state (every UAV's) and its own action; ISAC:
its own state and action."""


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """A SAC run on `navigate`; budgets in flock steps (one step of one flock of K UAVs)."""

    algorithm: str = "masac"
    """One of ALGORITHMS."""
    num_uavs: int = 3
    """K, the paper's Protocol I training flock."""
    protocol: str = "I"
    frames: int = 177_132
    """Flock steps of training: Flocking-DDPG's shipped Protocol I run took 177,132."""
    num_envs: int = 30
    """Flocks stepped together."""
    rollout: int = 200
    """Steps per flock per batch (a batch holds num_envs * rollout flock steps)."""
    updates_per_batch: int = 1_000
    """Gradient steps after each batch, once `learning_starts` flock steps are stored."""
    batch_size: int = 400
    """Flock steps per gradient step."""
    replay_size: int = 200_000
    """Flock steps the replay memory holds: all of a run at Flocking-DDPG's budget (about 1 kB
    each at K = 3, allocated at the first batch)."""
    learning_starts: int = 6_000
    """Flock steps collected before the first gradient step."""
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    """Soft target update rate of the critics."""
    hidden: tuple[int, int] = (300, 400)
    """The actor's hidden layers: the paper's, so the actor exports to a flock_mj policy."""
    critic_hidden: int = 256
    time_limit: int = 500
    seed: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(f"SACConfig.algorithm = {self.algorithm!r}; allowed: "
                              f"{list(ALGORITHMS)}")
        for name in ("num_uavs", "frames", "num_envs", "rollout", "updates_per_batch",
                     "batch_size", "replay_size", "critic_hidden", "time_limit"):
            check_int("SACConfig", name, getattr(self, name), 1)
        check_int("SACConfig", "learning_starts", self.learning_starts, 0)
        check_int("SACConfig", "seed", self.seed, 0)
        check_range("SACConfig", "lr", self.lr, 0.0, math.inf, low_open=True)
        for name in ("gamma", "tau"):
            check_range("SACConfig", name, getattr(self, name), 0.0, 1.0)


def build(config: SACConfig) -> tuple[FlockTorchRLEnv, ProbabilisticActor, TensorDictModule]:
    """The environment, the stochastic actor and the Q critic (SACLoss makes its twin)."""
    env = make_env(config.num_envs, config.num_uavs, config.protocol, config.time_limit,
                   config.seed)
    k, s = env.venv.num_uavs, env.venv.config.state_size
    actor = shared_actor(env, config.hidden)
    centralised = config.algorithm == "masac"
    # MultiAgentMLP joins its inputs: (state, action) per UAV; centralised, every UAV's.
    qvalue = TensorDictModule(
        MultiAgentMLP(s + 2, 1, k, centralized=centralised, share_params=True, depth=2,
                      num_cells=config.critic_hidden, activation_class=nn.ReLU),
        in_keys=[(GROUP, "observation"), (GROUP, "action")],
        out_keys=[(GROUP, "state_action_value")])
    return env, actor, qvalue


def train(config: SACConfig, log: Callable[[dict[str, float]], None] | None = None
          ) -> tuple[ProbabilisticActor, list[dict[str, float]]]:
    """Trains; returns the actor and one log row per batch (flock steps so far, episodes that
    finished in the batch and their mean return per UAV, gradient steps so far, the entropy
    temperature, wall-clock).

    Raises:
        TrainingDivergedError: a loss or a network parameter became non-finite.
    """
    env, actor, qvalue = build(config)
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2",
                   target_entropy=-2.0, delay_qvalue=True)  # -dim(action) per UAV
    loss.set_keys(action=(GROUP, "action"), state_action_value=(GROUP, "state_action_value"),
                  log_prob=(GROUP, "log_prob"), reward=(GROUP, "reward"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"))
    loss.make_value_estimator(ValueEstimators.TD0, gamma=config.gamma)
    target = SoftUpdate(loss, tau=config.tau)
    optimiser = torch.optim.Adam(loss.parameters(), config.lr)
    buffer = ReplayBuffer(storage=LazyTensorStorage(config.replay_size), sampler=RandomSampler(),
                          batch_size=config.batch_size)
    rows: list[dict[str, float]] = []
    td = env.reset()
    episode_return = torch.zeros(config.num_envs, env.venv.num_uavs)
    frames, updates, start = 0, 0, time.monotonic()
    while frames < config.frames:
        batch, td, returns = collect(env, actor, td, config.rollout, episode_return)
        reward = batch.get(("next", GROUP, "reward"))  # float64 from the env
        batch.set(("next", GROUP, "reward"), reward.to(torch.float32))
        buffer.extend(batch.reshape(-1))
        frames += config.num_envs * config.rollout
        if len(buffer) >= config.learning_starts:
            for _ in range(config.updates_per_batch):
                parts = loss(buffer.sample())
                total = parts["loss_actor"] + parts["loss_qvalue"] + parts["loss_alpha"]
                if not torch.isfinite(total):
                    raise TrainingDivergedError(
                        f"SAC diverged after {frames} flock steps and {updates} updates: "
                        f"losses {({k: float(v) for k, v in parts.items() if v.numel() == 1})}")
                optimiser.zero_grad()
                total.backward()
                optimiser.step()
                target.step()
                updates += 1
        if not all(torch.isfinite(p).all() for p in loss.parameters()):
            raise TrainingDivergedError(f"SAC diverged after {frames} flock steps: a parameter "
                                        "became non-finite")
        row = {"frames": float(frames), "episodes": float(len(returns)),
               "return": float(np.mean(returns)) if returns else math.nan,
               "updates": float(updates), "alpha": float(loss.log_alpha.detach().exp()),
               "wall_s": time.monotonic() - start}
        rows.append(row)
        if log is not None:
            log(row)
    env.close()
    return actor, rows


def export_policy(actor: ProbabilisticActor, config: SACConfig, path: str | Path,
                  meta: dict[str, Any] | None = None) -> Path:
    """Writes the deterministic actor (tanh of the location head) as a flock_mj policy file,
    which `flock_mj.load_policy(path)` flies like Flocking-DDPG's."""
    return export_run(actor, config, path, "sac", meta)
