"""The update's large matrix products, (64, 300) x (300, 400) at the default sizes: torch.mm,
or oneDNN on request.

torch's x86 CPU wheels hand float32 `torch.mm` to MKL, which on the development machine's AMD
CPU (EPYC, Zen 5, AVX-512) ran its AVX2 kernels; oneDNN, built into the same wheels, picks its
kernels by the CPU's instruction sets. There a (64, 300) x (300, 400) product took 94-121 us
through oneDNN against 176-197 us through MKL (one-off timings; 185 us through oneDNN with
`ONEDNN_MAX_CPU_ISA=AVX2`), and the update's eight such products 0.92-0.94 against 1.50-1.51 ms
(`python scripts/benchmark_train.py --only update` prints both). The small products (the
17-wide first layer, the action's columns, the output layer) stay with torch: oneDNN's fixed
cost per call made the first layer's 2x slower.

`mm(a, b, onednn)` is a @ b, `mm_into` writes it into a buffer, and `linear(bias, x, w,
onednn)` / `linear_relu(...)` are x @ w + bias (then torch's ReLU): the product through oneDNN's
`torch.ops.mkldnn._linear_pointwise` when `onednn` is true, else `torch.mm` / `torch.addmm`
(then exactly the update as it ran before this module). The learner passes its own flag,
`FlockingDDPG(onednn=...)`, whose default (`requested`) is False unless `FLOCK_MJ_ONEDNN=1` is
in the environment when the learner is built; True where the op is missing (ARM, builds without
oneDNN) is refused, and so is resuming a checkpoint with the other path.
torch.mm stays the default: oneDNN made a Protocol I training step 1.10-1.16x faster on this
machine, and ten seeds per path do not tell the two apart in learning (oneDNN's first five
came out below torch.mm's, torch.mm's seeds 6-10 hold one that never learned; permutation
p = 0.75-0.89 over seeds 1-10, docs/results.md#is-it-luck-training-seeds), so the shipped
policies' path stays the one a new run takes.
The two paths are float32 sums of the same products in other orders, so they agree to float32
rounding, not to the bit (`tests/test_products.py`); each is deterministic on a machine at a
fixed thread count. `ONEDNN_MAX_CPU_ISA=AVX2` runs oneDNN's AVX2 kernels (CI's second pass);
at these shapes they gave the AVX-512 kernels' bits (a one-off check).
"""

from __future__ import annotations

import os
import platform

import torch

ENV_VAR = "FLOCK_MJ_ONEDNN"
"""Set it to 1 to make oneDNN the default of learners built afterwards (`requested`)."""


def onednn_usable() -> bool:
    """Whether this torch build runs oneDNN's linear op on this CPU (x86 only: on ARM the
    wheels' default products were not measured against it)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    if not torch.backends.mkldnn.is_available():
        return False
    try:
        torch.ops.mkldnn._linear_pointwise  # noqa: B018 (an op lookup raises if it is absent)
    except (AttributeError, RuntimeError):
        return False
    return True


def requested() -> bool:
    """The default of `FlockingDDPG(onednn=None)`, read when a learner is built:
    `FLOCK_MJ_ONEDNN` unset or 0 (torch.mm), or 1 (oneDNN)."""
    value = os.environ.get(ENV_VAR, "0")
    if value not in ("0", "1"):
        raise ValueError(f"{ENV_VAR}={value!r}; allowed: 0 (torch.mm, the default) or 1 "
                         "(oneDNN)")
    return value == "1"


USABLE = onednn_usable()
"""Whether oneDNN's linear op can run here."""


def _onednn_linear(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                   attr: str) -> torch.Tensor:
    """x @ weight.t() + bias through oneDNN (its linear op takes the weight as (out, in))."""
    return torch.ops.mkldnn._linear_pointwise(x, weight, bias, attr, [], "")


def unusable_op(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None,
                attr: str) -> torch.Tensor:
    """Stands in for oneDNN's op where it cannot run (so TorchScript never compiles a call to
    an op this build lacks); `FlockingDDPG` refuses onednn=True there first."""
    raise RuntimeError("oneDNN's linear op (torch.ops.mkldnn._linear_pointwise) is not usable "
                       "in this torch build or on this CPU; use onednn=False")


_linear_op = _onednn_linear if USABLE else unusable_op  # compiled only where the op exists


def mm(a: torch.Tensor, b: torch.Tensor, onednn: bool) -> torch.Tensor:
    """a @ b (oneDNN when `onednn`, else torch.mm)."""
    if onednn:
        return _linear_op(a, b.t(), None, "none")
    return torch.mm(a, b)


def linear(bias: torch.Tensor, x: torch.Tensor, w: torch.Tensor, onednn: bool) -> torch.Tensor:
    """x @ w + bias (oneDNN when `onednn`, else torch.addmm)."""
    if onednn:
        return _linear_op(x, w.t(), bias, "none")
    return torch.addmm(bias, x, w)


def linear_relu(bias: torch.Tensor, x: torch.Tensor, w: torch.Tensor, onednn: bool
                ) -> torch.Tensor:
    """relu(x @ w + bias): the product by oneDNN when `onednn` (else torch.addmm), then torch's
    relu_. Not oneDNN's fused ReLU: it turns NaN into 0 (tried), which would hide a diverged
    network from training's finiteness checks."""
    return linear(bias, x, w, onednn).relu_()


def mm_into(out: torch.Tensor, a: torch.Tensor, b: torch.Tensor, onednn: bool) -> None:
    """Writes a @ b into `out` (oneDNN's op has no out form: a copy then)."""
    if onednn:
        out.copy_(mm(a, b, onednn))
    else:
        torch.mm(a, b, out=out)
