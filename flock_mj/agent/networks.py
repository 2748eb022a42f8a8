"""Actor and critic of §3.1 as flat parameter vectors with hand-written forward and backward passes.

Actor: state -> 300 -> 400 -> action (ReLU, ReLU, tanh). Critic: state -> 300, then
concat(300, action) -> 400, then 1 (ReLU, ReLU, linear). Keeping each network in one flat tensor
lets one fused Adam step and one lerp soft update cover all of its parameters; the hand-written
backward pass skips autograd's per-op bookkeeping, which dominates at batch 64 (MUJOCO-FACTS).
`tests/test_agent.py` checks these gradients against autograd on `reference.py`'s modules.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch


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


def actor_forward(p: dict[str, torch.Tensor], state: torch.Tensor) -> ActorPass:
    """Actor activations; `action` is tanh-squashed to [-1, 1] (normalised units)."""
    h1 = torch.addmm(p["b1"], state, p["w1"]).relu_()
    h2 = torch.addmm(p["b2"], h1, p["w2"]).relu_()
    return ActorPass(h1, h2, torch.addmm(p["b3"], h2, p["w3"]).tanh_())


def critic_hidden(p: dict[str, torch.Tensor], state: torch.Tensor) -> torch.Tensor:
    """The critic's first hidden layer, which sees the state only."""
    return torch.addmm(p["b1"], state, p["w1"]).relu_()


def critic_head(p: dict[str, torch.Tensor], g1: torch.Tensor, action: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """From the first hidden layer and the action: (concat input, second hidden layer, Q)."""
    z = torch.cat((g1, action), dim=1)
    g2 = torch.addmm(p["b2"], z, p["w2"]).relu_()
    return z, g2, torch.addmm(p["b3"], g2, p["w3"])


def actor_backward(p: dict[str, torch.Tensor], g: dict[str, torch.Tensor], state: torch.Tensor,
                   fwd: ActorPass, d_action: torch.Tensor) -> None:
    """Writes d(loss)/d(actor parameters) into the views `g`, given d(loss)/d(action)."""
    dz3 = d_action * (1.0 - fwd.action * fwd.action)
    torch.mm(fwd.h2.t(), dz3, out=g["w3"])
    torch.sum(dz3, 0, out=g["b3"])
    dh2 = torch.mm(dz3, p["w3"].t()).mul_(fwd.h2 > 0)
    torch.mm(fwd.h1.t(), dh2, out=g["w2"])
    torch.sum(dh2, 0, out=g["b2"])
    dh1 = torch.mm(dh2, p["w2"].t()).mul_(fwd.h1 > 0)
    torch.mm(state.t(), dh1, out=g["w1"])
    torch.sum(dh1, 0, out=g["b1"])


def critic_backward(p: dict[str, torch.Tensor], g: dict[str, torch.Tensor], state: torch.Tensor,
                    g1: torch.Tensor, z: torch.Tensor, g2: torch.Tensor, d_q: torch.Tensor
                    ) -> None:
    """Writes d(loss)/d(critic parameters) into the views `g`, given d(loss)/dQ (L, 1)."""
    torch.mm(g2.t(), d_q, out=g["w3"])
    torch.sum(d_q, 0, out=g["b3"])
    dg2 = torch.mm(d_q, p["w3"].t()).mul_(g2 > 0)
    torch.mm(z.t(), dg2, out=g["w2"])
    torch.sum(dg2, 0, out=g["b2"])
    h1 = g1.shape[1]
    dg1 = torch.mm(dg2, p["w2"][:h1].t()).mul_(g1 > 0)
    torch.mm(state.t(), dg1, out=g["w1"])
    torch.sum(dg1, 0, out=g["b1"])


def action_gradient(p: dict[str, torch.Tensor], g2: torch.Tensor, d_q: torch.Tensor,
                    hidden1: int) -> torch.Tensor:
    """dQ/d(action) (L, A) for the critic pass that produced `g2`, scaled by `d_q` (L, 1)."""
    dg2 = torch.mm(d_q, p["w3"].t()).mul_(g2 > 0)
    return torch.mm(dg2, p["w2"][hidden1:].t())
