"""The pieces TorchRL learners on `FlockTorchRLEnv` share: the environment of a run, one
stochastic actor shared by every UAV, the per-UAV done flags their losses read, the returns of
finished episodes, and the export of the actor as a flock_mj policy file.

The actor's network is the paper's (17 -> 300 -> 400 -> 2 + 2, ReLU): its first two outputs are
the Tanh-normal's location, so `tanh(location) * bound` is the deterministic action, exactly the
actor of `flock_mj.agent.networks` that `load_policy` flies. Needs `flock_mj[torchrl]`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from flock_mj.adapters import missing_extra
from flock_mj.adapters.torchrl import GROUP, FlockTorchRLEnv
from flock_mj.agent import checkpoint, networks
from flock_mj.agent.config import DDPGConfig
from flock_mj.config import to_dict
from flock_mj.env.task import TaskConfig

try:
    import torch
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torch import nn
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
except ImportError as e:
    raise missing_extra("torchrl", __name__) from e

SCALE_FLOOR: Any = 0.01
"""Smallest standard deviation of the actor's normal (before the tanh), in normalised units."""


def make_env(num_envs: int, num_uavs: int, protocol: str, time_limit: int, seed: int
             ) -> FlockTorchRLEnv:
    """`navigate` with `num_envs` flocks, torch on one thread and its global seed set.

    One thread: on these small matrices torch's thread pool costs more than it gains, and on a
    loaded machine it was 100x slower (28 ms against 0.3 ms per layer at 96 rows)."""
    torch.set_num_threads(1)
    torch.manual_seed(seed)
    return FlockTorchRLEnv("navigate", num_envs, {"num_uavs": num_uavs, "protocol": protocol},
                           {"time_limit": time_limit}, seed=seed)


def shared_actor(env: FlockTorchRLEnv, hidden: tuple[int, int]) -> ProbabilisticActor:
    """A Tanh-normal actor, one network shared by every UAV, on each UAV's own state."""
    k, s = env.venv.num_uavs, env.venv.config.state_size
    body = MultiAgentMLP(s, 4, k, centralized=False, share_params=True, depth=2,
                         num_cells=list(hidden), activation_class=nn.ReLU)
    # A floor under the scale: log-probabilities of near-deterministic Tanh-normals overflow.
    module = TensorDictModule(nn.Sequential(body, NormalParamExtractor(scale_lb=SCALE_FLOOR)),
                              in_keys=[(GROUP, "observation")],
                              out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    space = env.full_action_spec[GROUP, "action"].space
    low, high = (bound[0].to(torch.float32) for bound in (space.low, space.high))  # (K, 2)
    return ProbabilisticActor(module, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
                              out_keys=[(GROUP, "action")], distribution_class=TanhNormal,
                              distribution_kwargs={"low": low, "high": high},
                              return_log_prob=True, log_prob_key=(GROUP, "log_prob"))


def collect(env: FlockTorchRLEnv, actor: ProbabilisticActor, td: Any, steps: int,
            running: torch.Tensor) -> tuple[Any, Any, list[float]]:
    """`steps` steps of every flock from `td`, without gradients: the batch (with per-UAV done
    flags), where the next batch continues, and the mean per-UAV returns of the episodes that
    ended in it (`running` carries the unfinished ones' sums)."""
    with torch.no_grad():
        batch = env.rollout(steps, actor, auto_reset=False, tensordict=td,
                            break_when_any_done=False)
        td = env.step_mdp(batch[..., -1])
        returns = finished_returns(batch, running)
        per_uav_dones(batch)
    return batch, td, returns


def per_uav_dones(batch: Any) -> None:
    """Copies the flock's done and terminated flags to every UAV, as losses read them per
    agent."""
    shape = batch.get(("next", GROUP, "reward")).shape
    for key in ("done", "terminated"):
        batch.set(("next", GROUP, key), batch.get(("next", key)).unsqueeze(-1).expand(shape))


def finished_returns(batch: Any, running: torch.Tensor) -> list[float]:
    """Mean per-UAV returns of the episodes that ended in `batch`; `running` carries the
    unfinished ones' sums (B, K) into the next batch."""
    rewards = batch.get(("next", GROUP, "reward"))[..., 0]  # (B, T, K)
    done = batch.get(("next", "done"))[..., 0]  # (B, T)
    out = []
    for t in range(rewards.shape[1]):
        running += rewards[:, t]
        for b in torch.nonzero(done[:, t]).reshape(-1).tolist():
            out.append(float(running[b].mean()))
            running[b] = 0.0
    return out


def export_run(actor: ProbabilisticActor, config: Any, path: str | Path, kind: str,
               meta: dict[str, Any] | None = None) -> Path:
    """`export_actor` for a run of `config` (a PPOConfig or SACConfig, stored under `kind` in
    the file's meta beside the trainer's name): its task is read off a one-flock env."""
    env = make_env(1, config.num_uavs, config.protocol, config.time_limit, config.seed)
    task_config = env.venv.config
    env.close()
    return export_actor(actor, task_config, config.hidden, path,
                        {"trainer": f"torchrl {config.algorithm}", kind: to_dict(config),
                         **(meta or {})})


def export_actor(actor: ProbabilisticActor, task_config: TaskConfig, hidden: tuple[int, int],
                 path: str | Path, meta: dict[str, Any]) -> Path:
    """Writes the deterministic actor (tanh of the location head) as a flock_mj policy file,
    which `flock_mj.load_policy(path)` flies like Flocking-DDPG's; `meta` names the trainer."""
    return export_mlp(actor.module[0].module[0], task_config, hidden, path, meta)


def export_mlp(body: MultiAgentMLP, task_config: TaskConfig, hidden: tuple[int, int],
               path: str | Path, meta: dict[str, Any]) -> Path:
    """`export_actor` of an actor's shared MultiAgentMLP body (state -> hidden -> location and
    scale, ReLU), wherever it was trained (this package's learners, BenchMARL's).

    Raises:
        ValueError: the body does not share its parameters or has not three linear layers.
    """
    if not body.share_params:
        raise ValueError("the actor's MultiAgentMLP does not share its parameters")
    params = body.params.flatten_keys()  # its weights live in .params
    names = list(params.keys())
    linear = sorted({key.rsplit(".", 1)[0] for key in names if key.endswith("weight")},
                    key=lambda name: int(name.rsplit(".", 1)[-1]))
    if len(linear) != 3:
        raise ValueError(f"the actor has linear layers {linear}; expected 3")
    layout = networks.actor_layout(task_config.state_size, hidden, 2)
    flat = torch.zeros(layout.size)
    views = layout.views(flat)
    for i, key in enumerate(linear, start=1):
        weight, bias = params[f"{key}.weight"].detach(), params[f"{key}.bias"].detach()
        if i == 3:  # the location half of (location, scale)
            weight, bias = weight[:2], bias[:2]
        views[f"w{i}"].copy_(weight.t())
        views[f"b{i}"].copy_(bias)
    task = to_dict(task_config)
    saved = {"agent": to_dict(DDPGConfig(hidden=hidden)), "task": task, "resolved_task": task,
             "meta": meta}
    checkpoint.save_atomic({"format": checkpoint.POLICY_FORMAT, "config": json.dumps(saved),
                            "actor": flat}, path)
    return Path(path)
