"""flock_mj as a BenchMARL task, so that BenchMARL's own experiment runner trains its algorithms
(MAPPO, IPPO, MASAC, ...) on a flock, and the trained actor as a flock_mj policy file.

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from flock_mj.adapters.benchmarl import FlockTask, actor_mlp

    task = FlockTask.NAVIGATE.get_task({"num_uavs": 3, "protocol": "I"})
    experiment = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                            model_config=actor_mlp(), critic_model_config=actor_mlp(),
                            seed=0, config=ExperimentConfig.get_from_yaml())
    experiment.run()

The task is `FlockTorchRLEnv` (one agent group "uav", per-flock done flags, the global "state"
for centralised critics) with the actions and rewards cast to float32 for BenchMARL's networks.
The policy sees each UAV's own state ("observation"). Task config keys: `task_name`
("navigate"), `num_uavs`, `protocol`, `time_limit` (steps of an episode, also BenchMARL's
evaluation horizon) and `task_kwargs` (more keyword arguments of `flock_mj.load`).

BenchMARL 1.5 pins torchrl < 0.12, which the `torchrl` extra (0.15) does not meet, so it lives in
its own environment: `pip install "flock_mj[benchmarl]"`, then `pip install --no-deps
benchmarl==1.5.2` (its other pin, torchvision, is for image tasks, and PyPI's torchvision does not
import beside the CPU torch build `scripts/setup.sh` installs). `scripts/setup_benchmarl.sh` does
both.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from flock_mj.adapters.torchrl import GROUP, FlockTorchRLEnv
from flock_mj.adapters.torchrl_actor import export_mlp
from flock_mj.config import check_int, check_range, to_dict
from flock_mj.env.task import TaskConfig
from flock_mj.errors import ConfigError

try:
    import torch
    from benchmarl.algorithms import IppoConfig, IsacConfig, MappoConfig, MasacConfig
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from torch import nn
    from torchrl.data import Composite
    from torchrl.envs import DoubleToFloat, EnvBase, Transform
    from torchrl.modules import MultiAgentMLP
except ImportError as e:
    raise ImportError(f"{__name__} needs BenchMARL ({e}): bash scripts/setup_benchmarl.sh, or "
                      "pip install 'flock_mj[benchmarl]' then pip install --no-deps "
                      "benchmarl==1.5.2, in an environment without the torchrl extra") from e

HIDDEN = (300, 400)
"""The paper's actor layers: what `actor_mlp` builds and `export_actor` reads."""
ALGORITHMS: dict[str, Any] = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig,
                              "isac": IsacConfig}
"""BenchMARL's algorithm configs, by name; each from BenchMARL's own yaml defaults."""
FLOCKING_DDPG_FRAMES = 177_132
"""Flock steps (BenchMARL's frames) of Flocking-DDPG's shipped Protocol I training run."""


class FlockTaskClass(TaskClass):
    """One flock_mj task for BenchMARL (see the module)."""

    def _settings(self) -> tuple[str, dict[str, Any], int]:
        config = copy.deepcopy(self.config)
        task_name = config.pop("task_name", "navigate")
        time_limit = int(config.pop("time_limit", 500))
        kwargs = dict(config.pop("task_kwargs", {}) or {})
        kwargs.update(config)  # num_uavs, protocol
        return task_name, kwargs, time_limit

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        task_name, kwargs, time_limit = self._settings()
        return lambda: FlockTorchRLEnv(task_name, num_envs, kwargs, {"time_limit": time_limit},
                                       seed=int(seed or 0), device=device)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return self._settings()[2]

    def has_render(self, env: EnvBase) -> bool:
        return False

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        k = env.full_action_spec_unbatched[GROUP, "action"].shape[0]
        return {GROUP: [f"uav_{i}" for i in range(k)]}

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = env.full_observation_spec_unbatched
        return Composite({GROUP: Composite({"observation": spec[GROUP, "observation"].clone()},
                                           shape=spec[GROUP].shape)})

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    def get_env_transforms(self, env: EnvBase) -> list[Transform]:
        return [DoubleToFloat(in_keys=[(GROUP, "reward")], in_keys_inv=[(GROUP, "action")])]

    @staticmethod
    def env_name() -> str:
        return "flock_mj"


class FlockTask(Task):
    """flock_mj's tasks for BenchMARL: `FlockTask.NAVIGATE.get_task(config)`."""

    NAVIGATE = None

    @staticmethod
    def associated_class() -> type[TaskClass]:
        return FlockTaskClass


def task(num_uavs: int = 3, protocol: str = "I", time_limit: int = 500,
         task_name: str = "navigate") -> TaskClass:
    """`FlockTask.NAVIGATE` with these settings."""
    navigate: Any = FlockTask.NAVIGATE  # an Enum member (mypy reads the None it is set to)
    return navigate.get_task({"task_name": task_name, "num_uavs": num_uavs,
                                        "protocol": protocol, "time_limit": time_limit})


def actor_mlp() -> MlpConfig:
    """BenchMARL's MLP in the paper's actor layout (300 and 400 ReLU units), so that
    `export_actor` can write it as a flock_mj policy file."""
    return MlpConfig(num_cells=list(HIDDEN), layer_class=nn.Linear, activation_class=nn.ReLU)


def export_actor(policy: nn.Module, task_config: TaskConfig, path: str | Path,
                 meta: dict[str, Any]) -> Path:
    """Writes a BenchMARL experiment's group policy (its one shared `MultiAgentMLP`, the
    location half of its Tanh-normal head) as a flock_mj policy file whose deterministic
    action, `tanh(location) * bound`, `flock_mj.load_policy(path)` flies like Flocking-DDPG's.

    Raises:
        ValueError: the policy holds not exactly one MultiAgentMLP, or not the paper's layout.
    """
    bodies = [m for m in policy.modules() if isinstance(m, MultiAgentMLP)]
    if len(bodies) != 1:
        raise ValueError(f"expected one MultiAgentMLP in the policy, found {len(bodies)}")
    return export_mlp(bodies[0], task_config, HIDDEN, path, meta)


@dataclasses.dataclass(frozen=True)
class BenchMARLConfig:
    """A BenchMARL experiment on `navigate`: BenchMARL's own defaults (its experiment and
    algorithm yaml files: learning rates, batch sizes, updates per batch) except for what is
    named here. The budget is in flock steps, BenchMARL's frames."""

    algorithm: str = "mappo"
    """A key of ALGORITHMS."""
    budget: float = 1.0
    """Multiple of FLOCKING_DDPG_FRAMES."""
    num_uavs: int = 3
    protocol: str = "I"
    time_limit: int = 500
    seed: int = 0
    checkpoint_batches: int = 5
    """Batches between BenchMARL's checkpoints (what `resume` continues from)."""
    experiment: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    """More fields of BenchMARL's ExperimentConfig to set (e.g. smaller batches for a test)."""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ConfigError(f"BenchMARLConfig.algorithm = {self.algorithm!r}; allowed: "
                              f"{sorted(ALGORITHMS)}")
        check_range("BenchMARLConfig", "budget", self.budget, 0.0, float("inf"), low_open=True)
        for name in ("num_uavs", "time_limit", "checkpoint_batches"):
            check_int("BenchMARLConfig", name, getattr(self, name), 1)
        check_int("BenchMARLConfig", "seed", self.seed, 0)
        known = {f.name for f in dataclasses.fields(ExperimentConfig)}
        unknown = sorted(set(self.experiment) - known)
        if unknown:
            raise ConfigError(f"BenchMARLConfig.experiment: unknown ExperimentConfig fields "
                              f"{unknown}")

    @property
    def frames(self) -> int:
        return max(1, round(self.budget * FLOCKING_DDPG_FRAMES))


def experiment_config(config: BenchMARLConfig, folder: Path) -> ExperimentConfig:
    """BenchMARL's default experiment config with this run's budget, folder and checkpoints;
    its own evaluation is off (the policy is evaluated on flock_mj's held-out cities) and it
    logs to CSV files."""
    experiment = ExperimentConfig.get_from_yaml()
    for name, value in config.experiment.items():
        setattr(experiment, name, value)
    experiment.max_n_frames = config.frames
    experiment.evaluation = False
    experiment.render = False
    experiment.loggers = ["csv"]
    experiment.create_json = False
    experiment.save_folder = str(folder)
    on_policy = ALGORITHMS[config.algorithm].on_policy()
    experiment.checkpoint_interval = (config.checkpoint_batches
                                      * experiment.collected_frames_per_batch(on_policy))
    experiment.checkpoint_at_end = True
    experiment.keep_checkpoints_num = 2
    return experiment


def latest_checkpoint(folder: Path) -> Path | None:
    """The checkpoint of the most frames under a run's BenchMARL folder, or None."""
    found = [(int(p.stem.rsplit("_", 1)[-1]), p) for p in folder.glob("*/checkpoints/*.pt")]
    return max(found)[1] if found else None


def train(config: BenchMARLConfig, out: str | Path, resume: bool = False,
          report: Callable[[str], None] = print) -> Path:
    """Runs BenchMARL's experiment (its `Experiment.run`) for `config`, then writes the actor
    as OUT/policy.pt and the training curve as OUT/log.csv (BenchMARL's own files are under
    OUT/benchmarl). With `resume`, continues from the run's last checkpoint.

    Raises:
        ConfigError: `resume` and the run has no checkpoint, or OUT has a finished policy and
            `resume` is not set.
    """
    torch.set_num_threads(1)  # small networks: a thread pool costs more than it gains
    out = Path(out)
    folder = out / "benchmarl"
    restore = latest_checkpoint(folder) if resume else None
    if resume and restore is None:
        raise ConfigError(f"--resume: no BenchMARL checkpoint under {folder}")
    if not resume and folder.exists() and any(folder.iterdir()):
        raise ConfigError(f"{folder} holds an earlier run; pass --resume to continue it or "
                          "choose another --out")
    folder.mkdir(parents=True, exist_ok=True)
    experiment_cfg = experiment_config(config, folder)
    experiment_cfg.restore_file = None if restore is None else str(restore)
    flock_task = task(config.num_uavs, config.protocol, config.time_limit)
    started = time.perf_counter()
    experiment = Experiment(task=flock_task, algorithm_config=ALGORITHMS[config.algorithm]
                            .get_from_yaml(), model_config=actor_mlp(),
                            critic_model_config=MlpConfig.get_from_yaml(), seed=config.seed,
                            config=experiment_cfg)
    report(f"BenchMARL {config.algorithm}: {config.frames} flock steps"
           + (f", resumed from {restore}" if restore else ""))
    experiment.run()
    wall = time.perf_counter() - started
    env = FlockTorchRLEnv("navigate", 1, {"num_uavs": config.num_uavs,
                                          "protocol": config.protocol},
                          {"time_limit": config.time_limit}, seed=config.seed)
    task_config = env.venv.config
    env.close()
    policy = export_actor(experiment.group_policies[GROUP], task_config, out / "policy.pt",
                          {"trainer": f"benchmarl {config.algorithm}",
                           "benchmarl": to_dict(config), "train_wall_s": round(wall, 1)})
    write_log(folder, out / "log.csv")
    return policy


def write_log(folder: Path, path: Path) -> None:
    """OUT/log.csv from BenchMARL's CSV scalars: one row per batch with the flock steps so far,
    the mean per-UAV return of the episodes that ended in it (nan if none did) and the
    seconds so far."""
    def column(name: str) -> dict[int, float]:
        files = sorted(folder.glob(f"*/*/scalars/{name}.csv"))
        rows: dict[int, float] = {}
        for file in files:
            with file.open() as f:
                rows.update({int(r[0]): float(r[1]) for r in csv.reader(f) if r})
        return rows

    frames, returns = column("counters_total_frames"), column(
        "collection_uav_reward_episode_reward_mean")
    seconds = column("timers_total_time")
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["batch", "frames", "return", "wall_s"])
        for i in sorted(frames):
            writer.writerow([i, int(frames[i]), returns.get(i, float("nan")),
                             seconds.get(i, float("nan"))])
