"""Adam (Kingma & Ba 2015) over one flat parameter vector, with coupled L2 weight decay."""

from __future__ import annotations

import math

import torch


class FlatAdam:
    """torch.optim.Adam's update rule for a single flat tensor, in a handful of fused ops."""

    def __init__(self, param: torch.Tensor, lr: float, betas: tuple[float, float], eps: float,
                 weight_decay: float = 0.0):
        self.param = param
        self.lr, self.betas, self.eps, self.weight_decay = lr, betas, eps, weight_decay
        self.m = torch.zeros_like(param)
        self.v = torch.zeros_like(param)
        self.steps = 0
        self._denom = torch.empty_like(param)

    def step(self, grad: torch.Tensor) -> None:
        b1, b2 = self.betas
        self.steps += 1
        if self.weight_decay:
            grad.add_(self.param, alpha=self.weight_decay)
        self.m.lerp_(grad, 1.0 - b1)
        self.v.mul_(b2).addcmul_(grad, grad, value=1.0 - b2)
        bias1 = 1.0 - b1 ** self.steps
        bias2_sqrt = math.sqrt(1.0 - b2 ** self.steps)
        torch.sqrt(self.v, out=self._denom).div_(bias2_sqrt).add_(self.eps)
        self.param.addcdiv_(self.m, self._denom, value=-self.lr / bias1)

    def state_dict(self) -> dict[str, torch.Tensor | int]:
        return {"m": self.m.clone(), "v": self.v.clone(), "steps": self.steps}

    def load_state_dict(self, state: dict[str, torch.Tensor | int]) -> None:
        m, v = state["m"], state["v"]
        assert isinstance(m, torch.Tensor) and isinstance(v, torch.Tensor)
        self.m.copy_(m)
        self.v.copy_(v)
        self.steps = int(state["steps"])
