"""Flocking-DDPG's learner: shared actor and critic, their targets, and one update per call
(Table 1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from flock_mj.agent import networks as nets
from flock_mj.agent import products, update
from flock_mj.agent.adam import FlatAdam
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.replay import Batch


class UpdateInfo(NamedTuple):
    """Scalars of one update, as 0-d tensors (read them with .item() only when logging)."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    mean_q: torch.Tensor


class FlockingDDPG:
    """The learner. Parameters live in flat float32 tensors (see `networks`) that autograd never
    tracks (the backward pass is written out), so no call needs `torch.no_grad`."""

    def __init__(self, config: DDPGConfig, state_size: int = 17, action_size: int = 2,
                 seed: int = 0, parallel: bool = True, onednn: bool | None = None):
        self.config = config
        self.parallel = parallel
        """Take the actor's gradient on a second thread beside the critic's (the same bits
        either way; `agent.update`)."""
        if onednn is None:
            onednn = products.requested()
        if onednn and not products.USABLE:
            raise ValueError(f"onednn=True (or {products.ENV_VAR}=1), but oneDNN's linear op "
                             "is not usable in this torch build or on this CPU; allowed here: "
                             "onednn=False")
        self.onednn = onednn
        """Run the (H1, H2) products through oneDNN, not torch.mm (`agent.products`; default
        False unless FLOCK_MJ_ONEDNN=1). It changes the last bits of those products, so a
        run's bits depend on it, and its checkpoints record it."""
        self.state_size, self.action_size = state_size, action_size
        self.actor_layout = nets.actor_layout(state_size, config.hidden, action_size)
        self.critic_layout = nets.critic_layout(state_size, config.hidden, action_size)
        gen = torch.Generator().manual_seed(seed)
        self.actor = torch.zeros(self.actor_layout.size)
        self.critic = torch.zeros(self.critic_layout.size)
        nets.initialise(self.actor, self.actor_layout, config.final_init, gen)
        nets.initialise(self.critic, self.critic_layout, config.final_init, gen)
        self.actor_target = self.actor.clone()
        self.critic_target = self.critic.clone()
        self._actor_grad = torch.zeros_like(self.actor)
        self._critic_grad = torch.zeros_like(self.critic)
        self.actor_opt = FlatAdam(self.actor, self._actor_grad, config.actor_lr,
                                  config.adam_betas, config.adam_eps)
        self.critic_opt = FlatAdam(self.critic, self._critic_grad, config.critic_lr,
                                   config.adam_betas, config.adam_eps, config.critic_weight_decay)
        self._views()

    @property
    def actor_grad(self) -> torch.Tensor:
        """Flat actor gradient of the last `gradients` call."""
        return self._actor_grad

    @property
    def critic_grad(self) -> torch.Tensor:
        """Flat critic gradient of the last `gradients` call (weight decay not included)."""
        return self._critic_grad

    def _views(self) -> None:
        self._a = self.actor_layout.views(self.actor)
        self._at = self.actor_layout.views(self.actor_target)
        self._ag = self.actor_layout.views(self._actor_grad)
        self._c = nets.critic_views(self.critic_layout, self.critic)
        self._ct = nets.critic_views(self.critic_layout, self.critic_target)
        self._cg = nets.critic_views(self.critic_layout, self._critic_grad)

    def act(self, state: np.ndarray) -> np.ndarray:
        """Deterministic actions mu(s), normalised to [-1, 1]: (K, S) float32 -> (K, A)."""
        return nets.actor_forward(self._a, torch.from_numpy(state), self.onednn).action.numpy()

    def update(self, batch: Batch) -> UpdateInfo:
        """One gradient step of actor and critic on a batch, then the soft target updates.

        Both gradients are taken at the current parameters, as Table 1 orders them (actor from
        the critic before its update), then both Adam steps are applied.
        """
        info = self.gradients(batch)
        # The four steps touch disjoint tensors; the actor's go last, as act() reads it next.
        self.critic_opt.step()
        self.critic_target.lerp_(self.critic, self.config.tau)
        self.actor_opt.step()
        self.actor_target.lerp_(self.actor, self.config.tau)
        return info

    def gradients(self, batch: Batch) -> UpdateInfo:
        """Computes the loss gradients of both networks into their flat gradient buffers
        (`agent.update`: compiled, the actor's half beside the critic's when `parallel`)."""
        s, a, r, s2, not_done = batch
        return UpdateInfo(*update.compiled()(
            self._a, self._ag, self._c, self._cg, self._at, self._ct, s, a, r, s2, not_done,
            self.config.gamma, self.parallel, torch.get_num_threads(), self.onednn))

    # ------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return {
            "actor": self.actor.clone(), "critic": self.critic.clone(),
            "actor_target": self.actor_target.clone(), "critic_target": self.critic_target.clone(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
            "large_products": self.products,
        }

    @property
    def products(self) -> str:
        """Which product path this learner runs: "oneDNN" or "torch.mm"."""
        return "oneDNN" if self.onednn else "torch.mm"

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restores a `state_dict`; one from before the product paths ran torch.mm.

        Raises:
            ValueError: it was saved by the other product path (a resumed run would leave its
                bits: build the learner with the saved path).
        """
        saved = state.get("large_products", "torch.mm")
        if saved != self.products:
            raise ValueError(f"the state was saved with the update's large products by {saved}; "
                             f"this learner runs {self.products}: build it with "
                             f"onednn={saved == 'oneDNN'} ({products.ENV_VAR}="
                             f"{int(saved == 'oneDNN')}) to resume it")
        for name in ("actor", "critic", "actor_target", "critic_target"):
            value = state[name]
            assert isinstance(value, torch.Tensor)
            getattr(self, name).copy_(value)
        for name in ("actor_opt", "critic_opt"):
            opt_state = state[name]
            assert isinstance(opt_state, dict)
            getattr(self, name).load_state_dict(opt_state)
