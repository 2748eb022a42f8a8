"""Actor and critic of §3.1 as flat parameter vectors with hand-written forward and backward passes.

Actor: state -> 300 -> 400 -> action (ReLU, ReLU, tanh). Critic: state -> 300, then
concat(300, action) -> 400, then 1 (ReLU, ReLU, linear). Each network lives in one flat tensor,
so that one fused Adam call and one lerp soft update cover all of its parameters.
Why hand-written backprop: at batch 64 an update is mostly per-op overhead, and autograd's
bookkeeping made the plain eager DDPG of the same networks about 2x slower per update
(`python scripts/benchmark_train.py --only update`). `tests/test_agent.py` checks these gradients
against autograd on `reference.py`'s modules. The (H1, H2)-sized products, most of an update's
arithmetic, go through `agent.products` (torch.mm, or oneDNN on request) by the `onednn` flag
each pass takes.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from flock_mj.agent import products


class Layout:
    """Named slices of a flat parameter vector."""

    def __init__(self, shapes: dict[str, tuple[int, ...]]):
        self.shapes = shapes
        self.offsets: dict[str, tuple[int, int]] = {}
        start = 0
        for name, shape in shapes.items():
            n = math.prod(shape)
            self.offsets[name] = (start, start + n)
            start += n
        self.size = start

    def views(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Shaped views (no copies) of `flat`, one per named parameter."""
        return {name: flat[a:b].view(self.shapes[name]) for name, (a, b) in self.offsets.items()}


def actor_layout(state: int, hidden: tuple[int, int], action: int) -> Layout:
    h1, h2 = hidden
    return Layout({"w1": (state, h1), "b1": (h1,), "w2": (h1, h2), "b2": (h2,),
                   "w3": (h2, action), "b3": (action,)})


def critic_layout(state: int, hidden: tuple[int, int], action: int) -> Layout:
    h1, h2 = hidden
    return Layout({"w1": (state, h1), "b1": (h1,), "w2": (h1 + action, h2), "b2": (h2,),
                   "w3": (h2, 1), "b3": (1,)})


def critic_views(layout: Layout, flat: torch.Tensor) -> dict[str, torch.Tensor]:
    """`layout.views(flat)` plus "w2_state" and "w2_action": the rows of w2 that multiply the
    first hidden layer and the action (split once here, not at every pass)."""
    views = layout.views(flat)
    h1 = views["w1"].shape[1]
    views["w2_state"], views["w2_action"] = views["w2"][:h1], views["w2"][h1:]
    return views


def initialise(flat: torch.Tensor, layout: Layout, final_init: float,
               generator: torch.Generator) -> None:
    """DDPG §7: hidden layers U(+-1/sqrt(fan_in)), the final layer U(+-final_init)."""
    p = layout.views(flat)
    for layer in ("1", "2", "3"):
        fan_in = layout.shapes["w" + layer][0]
        bound = final_init if layer == "3" else 1.0 / math.sqrt(fan_in)
        for name in ("w" + layer, "b" + layer):
            p[name].uniform_(-bound, bound, generator=generator)


class ActorPass(NamedTuple):
    h1: torch.Tensor
    h2: torch.Tensor
    action: torch.Tensor


class CriticPass(NamedTuple):
    g1: torch.Tensor
    """(L, H1) first hidden layer, which sees the state only."""
    g2: torch.Tensor
    """(L, H2) second hidden layer."""
    q: torch.Tensor
    """(L, 1) Q(s, a)."""


def actor_forward(p: dict[str, torch.Tensor], state: torch.Tensor, onednn: bool) -> ActorPass:
    """Actor activations; `action` is tanh-squashed to [-1, 1] (normalised units). `onednn`:
    the (H1, H2) layer through oneDNN (`agent.products`)."""
    h1 = torch.addmm(p["b1"], state, p["w1"]).relu_()
    h2 = products.linear_relu(p["b2"], h1, p["w2"], onednn)
    return ActorPass(h1, h2, torch.addmm(p["b3"], h2, p["w3"]).tanh_())


def critic_state_part(p: dict[str, torch.Tensor], state: torch.Tensor, onednn: bool
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """(g1, b2 + g1 W2[:H1]): the first layer and the action-free part of the second.

    The second layer's input is concat(g1, action); splitting its product lets two actions on
    the same states (the stored one and mu(s)) share the large (L, H1) x (H1, H2) product.
    """
    g1 = torch.addmm(p["b1"], state, p["w1"]).relu_()
    return g1, products.linear(p["b2"], g1, p["w2_state"], onednn)


def critic_action_part(p: dict[str, torch.Tensor], g1: torch.Tensor, pre2: torch.Tensor,
                       action: torch.Tensor) -> CriticPass:
    """Finishes the critic for `action` (L, A) from `critic_state_part`'s outputs."""
    g2 = torch.addmm(pre2, action, p["w2_action"]).relu_()
    return CriticPass(g1, g2, torch.addmm(p["b3"], g2, p["w3"]))


def critic_forward(p: dict[str, torch.Tensor], state: torch.Tensor, action: torch.Tensor,
                   onednn: bool) -> CriticPass:
    """Critic activations for (L, S) states and (L, A) normalised actions."""
    return critic_action_part(p, *critic_state_part(p, state, onednn), action)


def relu_grad(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """`grad` where the ReLU output `out` is positive, else 0: one pass, where `grad * (out > 0)`
    builds and converts a bool mask (65 against 8 us at (64, 400) on this machine)."""
    return torch.ops.aten.threshold_backward(grad, out, 0.0)


def actor_backward(p: dict[str, torch.Tensor], g: dict[str, torch.Tensor], state: torch.Tensor,
                   fwd: ActorPass, d_action: torch.Tensor, onednn: bool) -> None:
    """Writes d(loss)/d(actor parameters) into the views `g`, given d(loss)/d(action)."""
    dz3 = d_action * (1.0 - fwd.action * fwd.action)
    torch.mm(fwd.h2.t(), dz3, out=g["w3"])
    torch.sum(dz3, 0, out=g["b3"])
    dh2 = relu_grad(torch.mm(dz3, p["w3"].t()), fwd.h2)
    products.mm_into(g["w2"], fwd.h1.t(), dh2, onednn)
    torch.sum(dh2, 0, out=g["b2"])
    dh1 = relu_grad(products.mm(dh2, p["w2"].t(), onednn), fwd.h1)
    torch.mm(state.t(), dh1, out=g["w1"])
    torch.sum(dh1, 0, out=g["b1"])


def critic_backward(p: dict[str, torch.Tensor], g: dict[str, torch.Tensor], state: torch.Tensor,
                    action: torch.Tensor, fwd: CriticPass, d_q: torch.Tensor, onednn: bool
                    ) -> None:
    """Writes d(loss)/d(critic parameters) into the views `g`, given d(loss)/dQ (L, 1)."""
    torch.mm(fwd.g2.t(), d_q, out=g["w3"])
    torch.sum(d_q, 0, out=g["b3"])
    dg2 = relu_grad(d_q * p["w3"].view(1, -1), fwd.g2)  # (L, 1) x (1, H2): an outer product
    products.mm_into(g["w2_state"], fwd.g1.t(), dg2, onednn)
    torch.mm(action.t(), dg2, out=g["w2_action"])
    torch.sum(dg2, 0, out=g["b2"])
    dg1 = relu_grad(products.mm(dg2, p["w2_state"].t(), onednn), fwd.g1)
    torch.mm(state.t(), dg1, out=g["w1"])
    torch.sum(dg1, 0, out=g["b1"])


def action_gradient(p: dict[str, torch.Tensor], fwd: CriticPass, d_q: float) -> torch.Tensor:
    """d_q * dQ/d(action) (L, A) for the critic pass `fwd`, with the same scale for every row."""
    dg2 = relu_grad(p["w3"].view(1, -1) * d_q, fwd.g2)  # broadcast over the L rows
    return torch.mm(dg2, p["w2_action"].t())
