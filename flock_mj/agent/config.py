"""Hyperparameters of Flocking-DDPG and of a training run: the paper's where it gives them,
DDPG's (Lillicrap et al. 2015) elsewhere.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from flock_mj.config import check_choice, check_int, check_range, normalise
from flock_mj.env import suite
from flock_mj.env.suite import TIME_LIMIT
from flock_mj.env.task import TaskConfig
from flock_mj.env.uav import UavConfig
from flock_mj.errors import ConfigError

ARCHITECTURES = ("mlp", "deepsets", "attention")
NEIGHBOUR_ARCHITECTURES = ("deepsets", "attention")
"""The architectures that read the neighbour slots (`agent.swarm`)."""
SHIELDS = ("none", "barrier")
"""`TrainConfig.shield`: no shield, or the braking-distance barrier filter (`safety.barrier`)."""
EVAL_SEED_START = 1_000_000
"""Evaluation cities use seeds from here on (`flock_mj.evaluation`); training seeds
(`TrainConfig.seed`, which also draws the training cities) stay below it."""


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    """Agent hyperparameters."""

    hidden: tuple[int, int] = (300, 400)
    """Hidden layer sizes of actor and critic (§3.1)."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor (DDPG §7)."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic (DDPG §7)."""
    critic_weight_decay: float = 1e-2
    """L2 weight decay of the critic (DDPG §7), added to its gradient as Adam(weight_decay) does."""
    gamma: float = 0.99
    """Discount factor (DDPG §7)."""
    tau: float = 1e-3
    """Soft target update rate epsilon of Table 1 (DDPG §7)."""
    batch_size: int = 64
    """Minibatch size L of Table 1 (DDPG §7)."""
    replay_size: int = 30_000
    """Capacity of the shared replay memory (§3.1)."""
    learning_starts: int = 5_000
    """Updates begin once the memory holds more transitions than this (§3.1)."""
    final_init: float = 3e-3
    """Final layers start as U(-final_init, final_init) (DDPG §7); others U(+-1/sqrt(fan_in))."""
    noise_std: tuple[float, float] = (0.05, 0.25)
    """Exploration noise N(0, (0.05, 0.25)) (§3.1), read as standard deviations in the paper's
    normalised action units: steering in units of pi (0.05 pi rad), throttle as is."""
    adam_betas: tuple[float, float] = (0.9, 0.999)
    """Adam's defaults (Kingma & Ba 2015), as in DDPG."""
    adam_eps: float = 1e-8
    """Adam's default epsilon."""
    architecture: str = "mlp"
    """"mlp": the paper's networks on the 17-number state; "deepsets": the large-flock actor and
    critic of `flock_mj.agent.swarm` over the state and the k-nearest neighbourhood (a masked
    mean over the slots); "attention": the same with multi-head attention over the slots."""
    embed_size: int = 64
    """Width of the neighbour encoder (architectures "deepsets" and "attention")."""
    attention_heads: int = 4
    """Heads of the attention encoder (architecture "attention"); divides embed_size."""
    smoothness: float = 0.0
    """lambda_T of CAPS's temporal smoothness term (Mysore et al. 2021): the actor also
    minimises lambda_T * mean ||mu(s) - mu(s')||^2 over the batch's consecutive states, in the
    normalised action units (architectures "deepsets" and "attention"; 0 leaves Table 1's
    update unchanged)."""

    def __post_init__(self) -> None:
        normalise(self)  # numpy scalars to Python numbers; the tuples' lengths checked
        name = "DDPGConfig"
        for i, h in enumerate(self.hidden):
            check_int(name, f"hidden[{i}]", h, 1)
        if len(self.hidden) != 2:
            check_int(name, "len(hidden)", len(self.hidden), 2, 2)
        for attr in ("actor_lr", "critic_lr"):
            check_range(name, attr, getattr(self, attr), 0.0, 1.0, low_open=True)
        check_range(name, "critic_weight_decay", self.critic_weight_decay, 0.0, 1.0)
        check_range(name, "gamma", self.gamma, 0.0, 1.0, high_open=True)
        check_range(name, "tau", self.tau, 0.0, 1.0, low_open=True)
        check_int(name, "replay_size", self.replay_size, 1)
        check_int(name, "batch_size", self.batch_size, 1, self.replay_size)
        check_int(name, "learning_starts", self.learning_starts, 0, self.replay_size)
        check_range(name, "final_init", self.final_init, 0.0)
        for i, std in enumerate(self.noise_std):
            check_range(name, f"noise_std[{i}]", std, 0.0)
        for i, beta in enumerate(self.adam_betas):
            check_range(name, f"adam_betas[{i}]", beta, 0.0, 1.0, high_open=True)
        check_range(name, "adam_eps", self.adam_eps, 0.0, low_open=True)
        check_choice(name, "architecture", self.architecture, ARCHITECTURES)
        check_int(name, "embed_size", self.embed_size, 1)
        if self.architecture == "attention":
            self._check_heads()
        check_range(name, "smoothness", self.smoothness, 0.0)
        if self.smoothness > 0 and self.architecture == "mlp":
            raise ConfigError(f"smoothness = {self.smoothness} needs architecture 'deepsets' or "
                              "'attention' (the paper's hand-written MLP update has no "
                              "smoothness term); "
                              "allowed: smoothness 0 with 'mlp'")

    def _check_heads(self) -> None:
        """The attention encoder splits embed_size into attention_heads equal heads."""
        check_int("DDPGConfig", "attention_heads", self.attention_heads, 1, self.embed_size)
        if self.embed_size % self.attention_heads:
            raise ConfigError(f"DDPGConfig.attention_heads = {self.attention_heads} does not "
                              f"divide embed_size = {self.embed_size}; allowed: its divisors")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """A training run."""

    episodes: int = 1000
    """M, the number of episodes (§3.1)."""
    time_limit: int = TIME_LIMIT
    """T, steps per episode (§3.1): the environment's default (`env.suite.TIME_LIMIT`, 500)."""
    task_name: str = "navigate"
    """Registered task to train on."""
    task: TaskConfig = dataclasses.field(default_factory=TaskConfig)
    """Changes to the task's defaults: fields left at TaskConfig's defaults take the registered
    task's own (e.g. navigate_open's empty world). K = 3 UAVs by default (§3.1)."""
    agent: DDPGConfig = dataclasses.field(default_factory=DDPGConfig)
    seed: int = 0
    """Seeds the networks, the noise, the sampling and the training cities; below
    `EVAL_SEED_START`, so that no training city is an evaluation city."""
    threads: int = 1
    """torch intra-op threads during `train`; 1 is fastest at batch 64 and leaves a core free."""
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
    shield: str = "none"
    """"barrier": every exploring action passes the barrier filter (`safety.barrier`) before
    the environment sees it, and the replay stores the action flown (shielded RL: the policy
    learns around the filter); the exported policy flies inside the same filter
    (`load_policy`). "none": the actor's actions fly as they are."""

    def __post_init__(self) -> None:
        normalise(self)  # numpy scalars to Python numbers; None for a nested config refused
        check_int("TrainConfig", "episodes", self.episodes, 1)
        check_int("TrainConfig", "time_limit", self.time_limit, 1)
        check_choice("TrainConfig", "task_name", self.task_name, suite.ALL_TASKS)
        check_int("TrainConfig", "seed", self.seed, 0, EVAL_SEED_START - 1)
        check_int("TrainConfig", "threads", self.threads, 1)
        check_int("TrainConfig", "checkpoint_every", self.checkpoint_every, 1)
        check_choice("TrainConfig", "shield", self.shield, SHIELDS)
        for i, k in enumerate(self.flock_sizes):
            check_int("TrainConfig", f"flock_sizes[{i}]", k, 1)
        if self.agent.architecture in NEIGHBOUR_ARCHITECTURES and self.task.num_neighbours == 0:
            raise ConfigError(
                f"agent.architecture = {self.agent.architecture!r} with task.num_neighbours = 0:"
                " it reads the neighbour slots; allowed: num_neighbours >= 1, or 'mlp'")
        if self.agent.architecture == "mlp" and self.task.num_neighbours > 0:
            # The paper's MLP reads the state alone: its policy file could not be loaded.
            raise ConfigError(
                f"agent.architecture = 'mlp' with task.num_neighbours = "
                f"{self.task.num_neighbours}: the MLP reads the {self.task.state_size}-number "
                "state only; allowed: architecture 'deepsets' or 'attention' for "
                "num_neighbours > 0, or num_neighbours = 0 for the MLP")


RESUMABLE_CHANGES = frozenset({"episodes", "progress", "tensorboard", "checkpoint_every",
                               "run_dir"})
"""TrainConfig fields a resumed run may change."""


def normalised_noise_std(agent: DDPGConfig, uav: UavConfig) -> np.ndarray:
    """(2,) exploration noise std in normalised action units (the actor's [-1, 1], which the
    action spec's bounds `uav.max_steer`, `uav.max_throttle` scale): `agent.noise_std` gives
    the steering std in units of pi rad (§3.1) and the throttle std as is. Flocking-DDPG's
    training and the SB3 adapter both explore with it."""
    std = agent.noise_std
    return np.array([std[0] * np.pi / uav.max_steer, std[1] / uav.max_throttle])
