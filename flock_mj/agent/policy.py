"""A trained actor as a policy: any flock size, actions in the action spec's units."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flock_mj.agent import checkpoint, networks, swarm
from flock_mj.agent.config import DDPGConfig
from flock_mj.config import from_mapping, to_dict
from flock_mj.env.task import TaskConfig
from flock_mj.errors import CheckpointError, ConfigError

INFERENCE_DTYPE = np.float64
"""The arithmetic of every learned policy's actions (the trained weights are float32)."""


class ActorPolicy:
    """policy(observation) -> (K, 2) action, for any K: the paper's MLP on observation["state"],
    or the deep-sets actor on the state and the k-nearest neighbourhood.

    The float32 observation goes through the trained float32 weights in float64 arithmetic, as the
    exported ONNX graph computes it: the two agree to float32 rounding of the action, whatever
    the batch (two float32 GEMMs summing in different orders differ by ~1e-6 at batch 4096)."""

    per_uav = True
    """Each UAV's action depends on its own observation rows only (batchable)."""

    def __init__(self, actor: np.ndarray, agent: DDPGConfig, task: TaskConfig,
                 meta: Mapping[str, Any] | None = None):
        self._flat = torch.from_numpy(np.array(actor, dtype=INFERENCE_DTYPE))
        self._forward = _actor_forward(self._flat, agent, task)
        self.agent_config = agent
        self.task_config = task
        """The task the actor was trained on (flock size, protocol, reward)."""
        self.meta = dict(meta or {})
        self._scale = np.array([task.uav.max_steer, task.uav.max_throttle])
        self._neighbours = task.num_neighbours

    @property
    def task_kwargs(self) -> dict[str, Any]:
        """`flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": K, "random": s})`
        builds the environment this policy flies in."""
        return to_dict(self.task_config)

    @torch.inference_mode()
    def normalised(self, inputs: np.ndarray) -> np.ndarray:
        """mu(x) in [-1, 1], float64, for (K, D) inputs (`swarm.agent_input`; the state for the
        MLP), rounded to float32 on the way in as the observation is."""
        # torch, not numpy: numpy's multi-threaded BLAS was 50x slower on these small
        # matrices when the machine was loaded (24 ms against 0.4 ms per call, K = 10).
        x = np.asarray(inputs, dtype=np.float32).astype(INFERENCE_DTYPE)
        return self._forward(torch.from_numpy(x)).numpy()

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        x = swarm.agent_input(dict(obs), self._neighbours)
        return self.normalised(x) * self._scale

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> ActorPolicy:
        obj = checkpoint.load(path, (checkpoint.POLICY_FORMAT, checkpoint.TRAIN_FORMAT))
        config = checkpoint.config_of(obj, path)
        try:
            agent = from_mapping(DDPGConfig, config["agent"])
            task = from_mapping(TaskConfig, config.get("resolved_task", config["task"]))
        except (KeyError, ConfigError, TypeError) as e:
            raise CheckpointError(f"checkpoint {path} has an invalid config: {e}") from e
        size = actor_size(agent, task)
        if obj["format"] == checkpoint.POLICY_FORMAT:
            actor = obj["actor"]
        else:
            saved = obj.get("agent", {})
            actor = saved.get("actor")
            if agent.architecture == "deepsets" and isinstance(saved.get("actor_net"), dict):
                actor = torch.cat([t.reshape(-1) for t in saved["actor_net"].values()])
        actor = checkpoint.check_tensor({"actor": actor}, "actor", size, path)
        return cls(actor.numpy(), agent, task, {"path": str(path), **config.get("meta", {})})


def actor_size(agent: DDPGConfig, task: TaskConfig) -> int:
    """Parameters of the actor `agent` builds for `task`."""
    if agent.architecture == "deepsets":
        net = swarm.SwarmActor(task.state_size, task.num_neighbours, agent)
        return sum(p.numel() for p in net.parameters())
    return networks.actor_layout(task.state_size, agent.hidden, 2).size


def _actor_forward(flat: torch.Tensor, agent: DDPGConfig, task: TaskConfig
                   ) -> Callable[[torch.Tensor], torch.Tensor]:
    if agent.architecture == "deepsets":
        net = swarm.SwarmActor(task.state_size, task.num_neighbours, agent).to(flat.dtype)
        torch.nn.utils.vector_to_parameters(flat, net.parameters())
        net.eval()
        return net
    views = networks.actor_layout(task.state_size, agent.hidden, 2).views(flat)
    return lambda x: networks.actor_forward(views, x).action
