"""`load_policy`: controllers by name ("greedy", "random", "classic", "classic_scaled", the
shipped policies), a checkpoint path, or an exported .onnx file; each a `policy_api.Policy`,
whose declared capabilities (per-UAV batching, state, task) evaluation reads.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from flock_mj.errors import CheckpointError, ConfigError
from flock_mj.policy_api import Policy

if TYPE_CHECKING:
    from flock_mj.agent.policy import ActorPolicy

POLICIES = Path(str(resources.files("flock_mj.assets") / "policies"))
"""The shipped policies' folder: the repository's assets/policies/, installed as package data
(`flock_mj.assets`; an editable install maps it to the checkout), so that a wheel installed
anywhere finds them. A source tree merely put on sys.path has no `flock_mj.assets`: install it
(`pip install -e .`)."""
SHIPPED = {name: POLICIES / f"{name}.pt"
           for name in ("protocol1", "protocol2", "swarm", "swarm_v1")}
"""Policies trained by `scripts/train_seeds.py` and committed under assets/policies/, each the
median of its seeds by K = 7 success: the paper's Protocol I (`--preset table2_mixed_p1`, 3-7
UAVs) and II (`--preset table2_p2`, 3 UAVs), the large-flock policy `swarm` (`--preset
swarm_shielded`, 3-50 UAVs, trained inside the barrier filter and returned inside it), and the
first large-flock policy `swarm_v1` (`--preset swarm`, 3-20 UAVs, no filter)."""


def _greedy(**kwargs: Any) -> Policy:
    from flock_mj.baselines.controllers import GreedyController

    return GreedyController(**kwargs)


def _random(**kwargs: Any) -> Policy:
    from flock_mj.baselines.controllers import RandomController

    return RandomController(**kwargs)


def _classic(**kwargs: Any) -> Policy:
    from flock_mj.baselines.classic import ClassicFlocking

    return ClassicFlocking(**kwargs)


def _classic_scaled(**kwargs: Any) -> Policy:
    from flock_mj.baselines.classic_scaled import ScaledClassicFlocking

    return ScaledClassicFlocking(**kwargs)


def _orca(**kwargs: Any) -> Policy:
    from flock_mj.baselines.orca import OrcaController  # the orca extra (pyrvo)

    return OrcaController(**kwargs)


def _barrier(inner: Callable[..., Policy]) -> Callable[..., Policy]:
    """`inner` under the braking-distance barrier filter (`safety.barrier`); keyword
    arguments go to the filter's `BarrierConfig`."""
    def make(**kwargs: Any) -> Policy:
        from flock_mj.env.uav import UavConfig
        from flock_mj.safety.barrier import BarrierFilter

        return BarrierFilter(inner(), UavConfig(), **kwargs)
    return make


SCRIPTED: dict[str, Callable[..., Policy]] = {
    "greedy": _greedy, "random": _random, "classic": _classic, "classic_scaled": _classic_scaled,
    "orca": _orca, "classic_scaled_barrier": _barrier(_classic_scaled),
    "orca_barrier": _barrier(_orca),
}
SAFE = {"swarm_v1_safe": "swarm_v1", "protocol1_safe": "protocol1"}
"""Shipped policies wrapped in the rangefinder safety layer (`baselines.safety`), by name."""
BARRIER = {"swarm_v1_barrier": "swarm_v1"}
"""Shipped policies wrapped in the barrier filter (`safety.barrier`), by name."""
UNSHIELDED = {"swarm_unshielded": "swarm"}
"""Shipped policies trained inside a shield (`TrainConfig.shield`), as bare actors, by name:
`load_policy` otherwise returns such a policy inside its shield."""
UNSHIELDED_PREFIX = "unshielded:"
"""`"unshielded:" + path`: the bare actor of any policy file trained inside a shield (what
`swarm_unshielded` is for the shipped `swarm`), e.g. for an ablation's own runs."""
NAMES = (*SCRIPTED, *SHIPPED, *SAFE, *BARRIER, *UNSHIELDED)


def policy_file(name: str) -> Path:
    """The file behind a learned policy's name: the shipped file (the inner one for a SAFE
    wrapper), else `name` as a path.

    Raises:
        CheckpointError: no such file.
    """
    name = name.removeprefix(UNSHIELDED_PREFIX)
    wrapped = SAFE.get(name) or BARRIER.get(name) or UNSHIELDED.get(name)
    path = SHIPPED[wrapped] if wrapped else SHIPPED.get(name, Path(name))
    if not path.is_file():
        raise CheckpointError(f"no policy {name!r}: not one of {list(NAMES)} and no file {path}")
    return path


def fingerprint(spec: str | Path) -> str:
    """What a saved evaluation of `spec` depends on beyond the code: for learned policies the
    policy file's SHA-256 and the arithmetic learned policies compute in
    (`agent.policy.INFERENCE`); "scripted" for code-defined controllers.

    Raises:
        CheckpointError: `spec` names no controller and no file.
    """
    name = str(spec)
    if name in SCRIPTED:
        return "scripted"
    from flock_mj.agent.policy import INFERENCE

    digest = hashlib.sha256(policy_file(name).read_bytes()).hexdigest()[:16]
    wrapper = ("-safe" if name in SAFE else "-barrier-position" if name in BARRIER
               else "-unshielded" if _unshielded(name) else "")
    return f"{digest}-{INFERENCE}{wrapper}"


def load_policy(spec: str | Path, **kwargs: Any) -> Policy:
    """A `policy_api.Policy`, `policy(time_step.observation) -> action`, for any flock size.

    Args:
        spec: a scripted controller ("greedy", "random", "classic"), a shipped policy
            ("protocol1", "protocol2"), or the path of a checkpoint written by training
            (`UNSHIELDED_PREFIX` + path: a shielded run's actor without its shield).
        **kwargs: passed to a scripted controller's constructor (e.g. `seed` for "random").

    Raises:
        CheckpointError: the file is missing or not a valid flock_mj checkpoint.
        ConfigError: unknown keyword arguments; `UNSHIELDED_PREFIX` before anything but the
            file of a policy trained inside a shield.
    """
    name = str(spec)
    if name.startswith(UNSHIELDED_PREFIX):
        return _bare(name)
    if name in SCRIPTED:
        try:
            return SCRIPTED[name](**kwargs)
        except TypeError as e:
            raise ConfigError(f"bad arguments {kwargs} for policy {name!r}: {e}") from e
    if kwargs:
        raise ConfigError(f"checkpoint policies take no arguments; got {sorted(kwargs)}")
    if name.endswith(".onnx"):  # an exported actor, run by onnxruntime (the onnx extra)
        from flock_mj.adapters.onnx import OnnxPolicy

        return OnnxPolicy(name)
    if name in SAFE:
        from flock_mj.agent.policy import ActorPolicy
        from flock_mj.baselines.safety import SafetyLayer

        inner = ActorPolicy.from_checkpoint(policy_file(name))
        return SafetyLayer(inner, inner.task_config.uav)
    if name in BARRIER:
        from flock_mj.agent.policy import ActorPolicy

        return shielded(ActorPolicy.from_checkpoint(policy_file(name)))
    from flock_mj.agent.policy import ActorPolicy

    actor = ActorPolicy.from_checkpoint(policy_file(name))
    if _unshielded(name) or actor.shield == "none":
        return actor
    return shielded(actor)


def _bare(spec: str) -> Policy:
    """The actor of `UNSHIELDED_PREFIX` + a checkpoint path, without its shield."""
    from flock_mj.agent.policy import ActorPolicy

    path = spec.removeprefix(UNSHIELDED_PREFIX)
    if path in NAMES or path.endswith(".onnx"):
        raise ConfigError(f"{spec!r}: {UNSHIELDED_PREFIX!r} takes the path of a policy file "
                          "trained inside a shield; allowed: a .pt path (shipped bare actors "
                          f"have names: {sorted(UNSHIELDED)})")
    actor = ActorPolicy.from_checkpoint(policy_file(path))
    if actor.shield == "none":
        raise ConfigError(f"{spec!r}: {path} was trained without a shield, so it flies bare "
                          f"already; allowed: load it as {path!r}")
    return actor


def _unshielded(name: str) -> bool:
    return name in UNSHIELDED or name.startswith(UNSHIELDED_PREFIX)


def shielded(actor: ActorPolicy) -> Policy:
    """A learned actor inside the barrier filter (`TrainConfig.shield` "barrier").

    The filter reads every flying flockmate within its sensing radius ("position"), which the
    no-collision guarantee assumes (docs/safety_filter.md, assumption 3). Training's shield
    reads the actor's k nearest slots instead, which a dense flock fills (then flockmates may
    be missing): cheaper, and enough to teach the actor what the filter does."""
    from flock_mj.safety.barrier import BarrierFilter

    task = actor.task_config
    return BarrierFilter(actor, task.uav, neighbour_source="position",
                         neighbour_radius=task.neighbour_radius)
