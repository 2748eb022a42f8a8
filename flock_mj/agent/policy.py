"""A trained actor as a policy: any flock size, actions in the action spec's units."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flock_mj.agent import checkpoint, networks
from flock_mj.agent.config import DDPGConfig
from flock_mj.config import from_mapping
from flock_mj.env.task import STATE_SIZE, TaskConfig
from flock_mj.errors import CheckpointError, ConfigError


class ActorPolicy:
    """policy(observation) -> (K, 2) action, from observation["state"] (K, 17), for any K."""

    def __init__(self, actor: np.ndarray, agent: DDPGConfig, task: TaskConfig,
                 meta: Mapping[str, Any] | None = None):
        layout = networks.actor_layout(STATE_SIZE, agent.hidden, 2)
        self._flat = torch.from_numpy(np.array(actor, dtype=np.float32))
        self._views = layout.views(self._flat)
        self.agent_config = agent
        self.task_config = task
        """The task the actor was trained on (flock size, protocol, reward)."""
        self.meta = dict(meta or {})
        self._scale = np.array([task.uav.max_steer, task.uav.max_throttle])

    @torch.inference_mode()
    def normalised(self, state: np.ndarray) -> np.ndarray:
        """mu(s) in [-1, 1] for (K, 17) states (the training forward pass, without noise)."""
        # torch, not numpy: numpy's multi-threaded BLAS was 50x slower on these small
        # matrices when the machine was loaded (24 ms against 0.4 ms per call, K = 10).
        state = np.ascontiguousarray(state, dtype=np.float32)
        return networks.actor_forward(self._views, torch.from_numpy(state)).action.numpy()

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.normalised(np.asarray(obs["state"], np.float32)).astype(np.float64) \
            * self._scale

    @classmethod
    def from_checkpoint(cls, path: str | Path) -> ActorPolicy:
        obj = checkpoint.load(path, (checkpoint.POLICY_FORMAT, checkpoint.TRAIN_FORMAT))
        config = checkpoint.config_of(obj, path)
        try:
            agent = from_mapping(DDPGConfig, config["agent"])
            task = from_mapping(TaskConfig, config.get("resolved_task", config["task"]))
        except (KeyError, ConfigError, TypeError) as e:
            raise CheckpointError(f"checkpoint {path} has an invalid config: {e}") from e
        size = networks.actor_layout(STATE_SIZE, agent.hidden, 2).size
        actor = obj["actor"] if obj["format"] == checkpoint.POLICY_FORMAT else \
            obj.get("agent", {}).get("actor")
        actor = checkpoint.check_tensor({"actor": actor}, "actor", size, path)
        return cls(actor.numpy(), agent, task, {"path": str(path), **config.get("meta", {})})
