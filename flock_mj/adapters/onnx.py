"""ONNX export of a learned policy for onboard use, and `OnnxPolicy`, which runs such a file
through onnxruntime (`flock_mj.load_policy("x.onnx")`).

The graph maps "state" (batch, 17) float32 to "action" (batch, 2) float32 in physical units
(steering rad, throttle); the batch axis is dynamic. By default it computes in float64 on the
trained float32 weights, as `ActorPolicy` does, so the two agree to float32 rounding of the
action at any batch size; `precision="float32"` exports a faster graph that agrees to ~1e-6.
The file's metadata carries the task and agent configs, so that evaluation rebuilds the task
the policy was trained on. Needs
`pip install 'flock_mj[onnx]'`.
"""

from __future__ import annotations

import json
import logging
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flock_mj.adapters import missing_extra
from flock_mj.agent import networks
from flock_mj.agent.files import atomic_file, temporary
from flock_mj.agent.policy import ActorPolicy
from flock_mj.config import from_mapping, to_dict
from flock_mj.env.task import TaskConfig
from flock_mj.errors import CheckpointError, ConfigError, FlockError

try:
    import onnx
    import onnxruntime
except ImportError as e:
    raise missing_extra("onnxruntime" if "onnxruntime" in str(e) else "onnx", __name__) from e

OPSET = 18
PRECISIONS = ("float64", "float32")
"""Arithmetic inside the exported graph (its inputs and outputs are float32 either way)."""
INPUT, OUTPUT = "state", "action"
META_TASK, META_AGENT, META_INFO = "flock_mj.task", "flock_mj.agent", "flock_mj.meta"
"""metadata_props keys: the TaskConfig, DDPGConfig and checkpoint meta, as JSON."""


class WeightsPolicy(ActorPolicy):
    """An ActorPolicy that keeps its flat actor vector as the public `actor` (for export)."""

    def __init__(self, actor: np.ndarray, *args: Any, **kwargs: Any):
        super().__init__(actor, *args, **kwargs)
        self.actor = np.array(actor, dtype=np.float32)
        """The flat actor parameters as trained (float32), in `networks.actor_layout` order."""

    @classmethod
    def load(cls, path: str | Path) -> WeightsPolicy:
        """`from_checkpoint`, typed: it builds this class (it calls `cls(...)`)."""
        policy = cls.from_checkpoint(path)
        assert isinstance(policy, WeightsPolicy)
        return policy


class PhysicalActor(torch.nn.Module):
    """flock_mj's actor as torch.nn layers computing in `dtype`, with its tanh output scaled to
    physical units: float32 state in, float32 action out."""

    def __init__(self, actor: np.ndarray, state_size: int, hidden: tuple[int, int],
                 scale: np.ndarray, dtype: torch.dtype = torch.float64):
        super().__init__()
        self.dtype = dtype
        layout = networks.actor_layout(state_size, hidden, 2)
        p = layout.views(torch.from_numpy(np.array(actor, dtype=np.float32)).to(dtype))
        layers: list[torch.nn.Module] = []
        for n in ("1", "2", "3"):
            w = p["w" + n]  # (in, out); Linear keeps (out, in)
            lin = torch.nn.Linear(w.shape[0], w.shape[1], dtype=dtype)
            with torch.no_grad():
                lin.weight.copy_(w.t())
                lin.bias.copy_(p["b" + n])
            layers += [lin, torch.nn.ReLU() if n != "3" else torch.nn.Tanh()]
        self.mu = torch.nn.Sequential(*layers)
        self.register_buffer("scale", torch.tensor(np.asarray(scale), dtype=dtype))

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return (self.mu(state.to(self.dtype)) * self.scale).to(torch.float32)


def physical_actor(policy: WeightsPolicy, precision: str = "float64") -> PhysicalActor:
    """The policy's actor as a torch module: (batch, 17) state -> (batch, 2) rad, throttle,
    computing in `precision` (one of `PRECISIONS`).

    Raises:
        ConfigError: not the paper's MLP actor (the deep-sets actor is not exported yet), or an
            unknown precision.
    """
    if precision not in PRECISIONS:
        raise ConfigError(f"precision = {precision!r}; allowed: {list(PRECISIONS)}")
    if policy.shield != "none":
        raise ConfigError(f"ONNX export writes the bare actor, but this policy flies inside its "
                          f"training shield {policy.shield!r}; allowed: shield 'none'")
    if policy.agent_config.architecture != "mlp":
        raise ConfigError(f"ONNX export supports architecture 'mlp' (the paper's actor); this "
                          f"policy's is {policy.agent_config.architecture!r}")
    task = policy.task_config
    return PhysicalActor(policy.actor, task.state_size, policy.agent_config.hidden,
                         np.array([task.uav.max_steer, task.uav.max_throttle]),
                         getattr(torch, precision)).eval()


def export(checkpoint: str | Path, out: str | Path, precision: str = "float64") -> Path:
    """Writes the actor of a flock_mj policy or training checkpoint as an ONNX file.

    Args:
        checkpoint: a policy file (assets/policies/*.pt, `--export` of training) or a training
            checkpoint.pt.
        out: the .onnx file to write.
        precision: the graph's arithmetic, one of `PRECISIONS`: "float64" (the default) gives
            `load_policy`'s actions to float32 rounding; "float32" is faster on small batches.

    Raises:
        CheckpointError: `checkpoint` is missing or not a flock_mj checkpoint.
        ConfigError: an unknown precision, or an actor that is not the paper's MLP.
    """
    policy = WeightsPolicy.load(checkpoint)
    module = physical_actor(policy, precision)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, raw = temporary(out)  # torch writes the bare graph here; `out` is written once, whole
    os.close(fd)
    try:
        _torch_export(module, policy.task_config.state_size, raw)
        model = onnx.load(str(raw))
    finally:
        raw.unlink(missing_ok=True)
    meta = {META_TASK: to_dict(policy.task_config), META_AGENT: to_dict(policy.agent_config),
            META_INFO: {**policy.meta, "source": str(checkpoint), "precision": precision}}
    for key, value in meta.items():
        model.metadata_props.add(key=key, value=json.dumps(value))
    model.doc_string = (f"flock_mj policy: state (batch, {policy.task_config.state_size}) "
                        f"float32 in [-1, 1] -> action (batch, 2) float32, steering rad and "
                        f"throttle; computed in {precision}")
    onnx.checker.check_model(model, full_check=True)
    with atomic_file(out, "wb") as f:  # the bytes onnx.save writes (protobuf, no external data)
        f.write(model.SerializeToString())
    return out


def _torch_export(module: torch.nn.Module, state_size: int, out: Path) -> None:
    """torch.onnx.export with a dynamic batch axis, without torch's notes that do not apply."""
    registry = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry.level
    registry.setLevel(logging.ERROR)  # "torchvision is not installed, skipping ..." notes
    try:
        with warnings.catch_warnings():  # torch.export's own deprecation notice
            warnings.filterwarnings("ignore", message=r".*treespec, LeafSpec",
                                    category=FutureWarning)
            torch.onnx.export(module, (torch.zeros(2, state_size),), str(out),
                              input_names=[INPUT], output_names=[OUTPUT],
                              dynamic_shapes={"state": {0: torch.export.Dim("batch")}},
                              opset_version=OPSET, dynamo=True, external_data=False,
                              verbose=False)
    finally:
        registry.setLevel(level)


class OnnxPolicy:
    """policy(observation) -> (K, 2) float64 action from an exported file, via onnxruntime."""

    per_uav = True
    """`policy_api.Policy`: the graph maps each row of "state" to its action on its own, so
    batched evaluation calls it once on every UAV of every flock."""
    stateful = False
    """`policy_api.Policy`: a fixed function of the state."""

    def __init__(self, path: str | Path, threads: int = 1):
        """Args:
            path: an .onnx file written by `export`.
            threads: onnxruntime intra-op threads (1 is fastest for a flock's few rows).

        Raises:
            CheckpointError: the file is missing, not ONNX, or lacks flock_mj's metadata.
        """
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"ONNX policy {path} does not exist")
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        try:
            self.session = onnxruntime.InferenceSession(str(path), options,
                                                        providers=["CPUExecutionProvider"])
        except Exception as e:  # onnxruntime raises its own types for bad files
            raise CheckpointError(f"{path} is not a loadable ONNX model: {e}") from e
        props = self.session.get_modelmeta().custom_metadata_map
        try:
            self.task_config = from_mapping(TaskConfig, json.loads(props[META_TASK]))
            """The task the actor was trained on (flock size, protocol, reward)."""
            self.meta: dict[str, Any] = {"path": str(path), **json.loads(props[META_INFO])}
        except (KeyError, json.JSONDecodeError, FlockError, TypeError) as e:
            raise CheckpointError(f"{path} lacks flock_mj metadata ({e}); write it with "
                                  f"scripts/export_onnx.py") from e

        self.path = path
        self._threads = threads
        self._scale = np.array([self.task_config.uav.max_steer,
                                self.task_config.uav.max_throttle], np.float32)

    @property
    def task_kwargs(self) -> dict[str, Any]:
        """`policy_api.Policy`: the task in the file's metadata;
        `flock_mj.load("navigate", {**policy.task_kwargs, "num_uavs": K, "random": s})`
        builds the environment this policy flies in."""
        return to_dict(self.task_config)

    def actions(self, state: np.ndarray) -> np.ndarray:
        """(N, 2) float32 physical actions for (N, state size) states."""
        state = np.ascontiguousarray(state, dtype=np.float32)
        size = self.task_config.state_size
        if state.ndim != 2 or state.shape[1] != size:
            raise ConfigError(f"state has shape {state.shape}; allowed: (N, {size})")
        return self.session.run([OUTPUT], {INPUT: state})[0]

    def normalised(self, state: np.ndarray) -> np.ndarray:
        """The actions in [-1, 1] units (divided by the action bounds), as ActorPolicy's."""
        return self.actions(state) / self._scale

    def __call__(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.actions(obs["state"]).astype(np.float64)

    def __deepcopy__(self, memo: dict[int, Any]) -> OnnxPolicy:
        return self  # stateless: evaluation's per-episode copies can share the session

    def __reduce__(self) -> tuple[Any, ...]:
        return (OnnxPolicy, (self.path, self._threads))  # a session does not pickle: reopen


__all__ = ["OnnxPolicy", "PhysicalActor", "WeightsPolicy", "export", "physical_actor"]
