"""A trained actor as a policy: any flock size, actions in the action spec's units."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flock_mj.agent import checkpoint, inference, networks, swarm
from flock_mj.agent.config import NEIGHBOUR_ARCHITECTURES, SHIELDS, DDPGConfig
from flock_mj.config import from_mapping, to_dict
from flock_mj.env.task import TaskConfig
from flock_mj.errors import CheckpointError, ConfigError

INFERENCE_DTYPE = np.float64
"""The arithmetic of every learned policy's actions (the trained weights are float32)."""
INFERENCE = "float64-rowwise"
"""How learned policies compute (`agent.inference`): part of a saved evaluation's fingerprint."""


class ActorPolicy:
    """policy(observation) -> (K, 2) action, for any K: the paper's MLP on observation["state"],
    or the deep-sets or attention actor on the state and the k-nearest neighbourhood.

    The float32 observation goes through the trained float32 weights in float64 arithmetic, as the
    exported ONNX graph computes it: the two agree to float32 rounding of the action, whatever
    the batch (two float32 GEMMs summing in different orders differ by ~1e-6 at batch 4096).
    Each row is computed on its own in a fixed order (`agent.inference`), so a UAV's action
    does not depend on which or how many other rows share the call: batched evaluation equals
    single-environment evaluation bit for bit on any CPU."""

    per_uav = True
    """`policy_api.Policy`: each UAV's action depends on its own observation rows only (its
    state, and its neighbour slots for the deep-sets actor), so one call serves every row."""
    stateful = False
    """`policy_api.Policy`: a fixed function of the observation."""

    def __init__(self, actor: np.ndarray, agent: DDPGConfig, task: TaskConfig,
                 meta: Mapping[str, Any] | None = None, shield: str = "none"):
        self._forward = _actor_forward(np.array(actor, dtype=INFERENCE_DTYPE), agent, task)
        self.agent_config = agent
        self.task_config = task
        """The task the actor was trained on (flock size, protocol, reward)."""
        self.shield = shield
        """The shield the actor was trained inside (`TrainConfig.shield`): `load_policy`
        returns the actor inside it; this object is the bare actor."""
        self.meta = dict(meta or {})
        self._scale = np.array([task.uav.max_steer, task.uav.max_throttle])
        self._neighbours = task.num_neighbours

    @property
    def task_kwargs(self) -> dict[str, Any]:
        """`policy_api.Policy`: the whole task the actor was trained on;
        `flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": K, "random": s})`
        builds the environment this policy flies in."""
        return to_dict(self.task_config)

    def normalised(self, inputs: np.ndarray) -> np.ndarray:
        """mu(x) in [-1, 1], float64, for (K, D) inputs (`swarm.agent_input`; the state for the
        MLP), rounded to float32 on the way in as the observation is."""
        return self._forward(np.asarray(inputs, dtype=np.float32).astype(INFERENCE_DTYPE))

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
            if agent.architecture in NEIGHBOUR_ARCHITECTURES and isinstance(
                    saved.get("actor_net"), dict):
                actor = torch.cat([t.reshape(-1) for t in saved["actor_net"].values()])
        actor = checkpoint.check_tensor({"actor": actor}, "actor", size, path)
        shield = config.get("shield", "none")
        if shield not in SHIELDS:
            raise CheckpointError(f"checkpoint {path} names shield {shield!r}; allowed: "
                                  f"{list(SHIELDS)}")
        return cls(actor.numpy(), agent, task, {"path": str(path), **config.get("meta", {})},
                   shield)


def actor_size(agent: DDPGConfig, task: TaskConfig) -> int:
    """Parameters of the actor `agent` builds for `task`."""
    if agent.architecture in NEIGHBOUR_ARCHITECTURES:
        net = swarm.SwarmActor(task.state_size, task.num_neighbours, agent)
        return sum(p.numel() for p in net.parameters())
    return networks.actor_layout(task.state_size, agent.hidden, 2).size


class MlpForward:
    """The paper's actor (`networks.actor_forward`) in row-invariant float64; picklable."""

    def __init__(self, flat: np.ndarray, state_size: int, hidden: tuple[int, int]):
        p = networks.actor_layout(state_size, hidden, 2).views(torch.from_numpy(flat))
        codes = (inference.RELU, inference.RELU, inference.TANH)
        self.layers = tuple(
            inference.Dense(np.ascontiguousarray(p[f"w{i}"].numpy()), p[f"b{i}"].numpy().copy(),
                            code) for i, code in zip("123", codes, strict=True))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return inference.mlp(self.layers, x)


class SetForward:
    """`swarm.SwarmActor` in row-invariant float64: the slot encoder, the masked mean, the head;
    picklable."""

    def __init__(self, flat: np.ndarray, state_size: int, num_neighbours: int,
                 agent: DDPGConfig):
        net = _float64_actor(flat, state_size, num_neighbours, agent)
        self.state_size, self.k = state_size, num_neighbours
        self.phi = _dense_layers(net.encoder.phi, (inference.RELU, inference.RELU))
        self.head = _dense_layers(net.head, (inference.RELU, inference.RELU, inference.TANH))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        s, k, f = self.state_size, self.k, swarm.NEIGHBOUR_SIZE
        n = x.shape[0]
        slots = inference.mlp(self.phi, x[:, s:s + k * f].reshape(n * k, f))
        pooled = inference.masked_mean(slots.reshape(n, k, -1), x[:, s + k * f:])
        return inference.mlp(self.head, np.concatenate([x[:, :s], pooled], axis=1))


class AttentionForward:
    """`swarm.SwarmActor` with the attention encoder in row-invariant float64; picklable."""

    def __init__(self, flat: np.ndarray, state_size: int, num_neighbours: int,
                 agent: DDPGConfig):
        net = _float64_actor(flat, state_size, num_neighbours, agent)
        enc = net.encoder
        assert isinstance(enc, swarm.AttentionEncoder)
        self.state_size, self.k, self.heads = state_size, num_neighbours, enc.heads
        self.phi = _dense_layers(enc.phi, (inference.RELU, inference.RELU))
        (self.query,) = _dense_layers(torch.nn.Sequential(enc.query), (inference.LINEAR,))
        (self.key,) = _dense_layers(torch.nn.Sequential(enc.key), (inference.LINEAR,))
        (self.value,) = _dense_layers(torch.nn.Sequential(enc.value), (inference.LINEAR,))
        self.head = _dense_layers(net.head, (inference.RELU, inference.RELU, inference.TANH))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        s, k, f = self.state_size, self.k, swarm.NEIGHBOUR_SIZE
        n = x.shape[0]
        enc = inference.mlp(self.phi, x[:, s:s + k * f].reshape(n * k, f))
        q = inference.mlp((self.query,), x[:, :s])
        keys = inference.mlp((self.key,), enc).reshape(n, k, -1)
        values = inference.mlp((self.value,), enc).reshape(n, k, -1)
        pooled = inference.attention(q, keys, values, x[:, s + k * f:], self.heads)
        return inference.mlp(self.head, np.concatenate([x[:, :s], pooled], axis=1))


def _float64_actor(flat: np.ndarray, state_size: int, num_neighbours: int, agent: DDPGConfig
                   ) -> swarm.SwarmActor:
    """`swarm.SwarmActor` of `agent`'s architecture in float64 holding the flat parameters."""
    net = swarm.SwarmActor(state_size, num_neighbours, agent).to(torch.float64)
    torch.nn.utils.vector_to_parameters(torch.from_numpy(flat), net.parameters())
    return net


def _dense_layers(seq: torch.nn.Sequential, codes: tuple[int, ...]) -> tuple[inference.Dense, ...]:
    """The Linear layers of `seq`, in order, with the given activations."""
    linears = [m for m in seq if isinstance(m, torch.nn.Linear)]
    assert len(linears) == len(codes)
    return tuple(inference.Dense(np.ascontiguousarray(m.weight.detach().numpy().T),
                                 m.bias.detach().numpy().copy(), code)
                 for m, code in zip(linears, codes, strict=True))


def _actor_forward(flat: np.ndarray, agent: DDPGConfig, task: TaskConfig
                   ) -> MlpForward | SetForward | AttentionForward:
    if agent.architecture == "attention":
        return AttentionForward(flat, task.state_size, task.num_neighbours, agent)
    if agent.architecture == "deepsets":
        return SetForward(flat, task.state_size, task.num_neighbours, agent)
    return MlpForward(flat, task.state_size, agent.hidden)
