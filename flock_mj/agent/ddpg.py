"""Flocking-DDPG's learner: shared actor and critic, their targets, and one update per call
(Table 1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from flock_mj.agent import networks as nets
from flock_mj.agent.adam import FlatAdam
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.replay import Batch


class UpdateInfo(NamedTuple):
    """Scalars of one update, as 0-d tensors (read them with .item() only when logging)."""

    critic_loss: torch.Tensor
    actor_loss: torch.Tensor
    mean_q: torch.Tensor


class FlockingDDPG:
    """The learner. Parameters live in flat float32 tensors (see `networks`)."""

    def __init__(self, config: DDPGConfig, state_size: int = 17, action_size: int = 2,
                 seed: int = 0):
        self.config = config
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
        self.actor_opt = FlatAdam(self.actor, config.actor_lr, config.adam_betas, config.adam_eps)
        self.critic_opt = FlatAdam(self.critic, config.critic_lr, config.adam_betas,
                                   config.adam_eps, config.critic_weight_decay)
        self._views()

    @property
    def actor_grad(self) -> torch.Tensor:
        """Flat actor gradient of the last `gradients` call."""
        return self._actor_grad

    @property
    def critic_grad(self) -> torch.Tensor:
        """Flat critic gradient of the last `gradients` call (before weight decay is added)."""
        return self._critic_grad

    def _views(self) -> None:
        self._a = self.actor_layout.views(self.actor)
        self._at = self.actor_layout.views(self.actor_target)
        self._ag = self.actor_layout.views(self._actor_grad)
        self._c = self.critic_layout.views(self.critic)
        self._ct = self.critic_layout.views(self.critic_target)
        self._cg = self.critic_layout.views(self._critic_grad)

    @torch.no_grad()
    def act(self, state: np.ndarray) -> np.ndarray:
        """Deterministic actions mu(s), normalised to [-1, 1]: (K, S) float32 -> (K, A)."""
        return nets.actor_forward(self._a, torch.from_numpy(state)).action.numpy()

    @torch.no_grad()
    def q_value(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Q(s, a) for (L, S) states and (L, A) normalised actions -> (L,)."""
        g1 = nets.critic_hidden(self._c, torch.from_numpy(state))
        return nets.critic_head(self._c, g1, torch.from_numpy(action))[2][:, 0].numpy()

    @torch.no_grad()
    def update(self, batch: Batch) -> UpdateInfo:
        """One gradient step of actor and critic on a batch, then the soft target updates.

        Both gradients are taken at the current parameters, as Table 1 orders them (actor from
        the critic before its update), then both Adam steps are applied.
        """
        info = self.gradients(batch)
        self.actor_opt.step(self._actor_grad)
        self.critic_opt.step(self._critic_grad)
        self.actor_target.lerp_(self.actor, self.config.tau)
        self.critic_target.lerp_(self.critic, self.config.tau)
        return info

    @torch.no_grad()
    def gradients(self, batch: Batch) -> UpdateInfo:
        """Computes the loss gradients of both networks into their flat gradient buffers."""
        cfg, h1 = self.config, self.config.hidden[0]
        s, a, r, s2, not_done = batch
        n = s.shape[0]
        # Targets y = r + gamma Q'(s', mu'(s')); not_done = 0 for real terminations only.
        a2 = nets.actor_forward(self._at, s2).action
        q2 = nets.critic_head(self._ct, nets.critic_hidden(self._ct, s2), a2)[2]
        y = torch.addcmul(r, not_done, q2, value=cfg.gamma)
        # Critic on the stored actions, and on the actor's actions for the policy gradient.
        g1 = nets.critic_hidden(self._c, s)
        z, g2, q = nets.critic_head(self._c, g1, a)
        pi = nets.actor_forward(self._a, s)
        _, g2_pi, q_pi = nets.critic_head(self._c, g1, pi.action)
        # Actor: minimise -mean Q(s, mu(s)).
        d_action = nets.action_gradient(self._c, g2_pi, torch.full((n, 1), -1.0 / n), h1)
        nets.actor_backward(self._a, self._ag, s, pi, d_action)
        # Critic: minimise mean (Q(s, a) - y)^2.
        err = q - y
        nets.critic_backward(self._c, self._cg, s, g1, z, g2, err * (2.0 / n))
        return UpdateInfo(err.square().mean(), -q_pi.mean(), q.mean())

    # ------------------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, object]:
        return {
            "actor": self.actor.clone(), "critic": self.critic.clone(),
            "actor_target": self.actor_target.clone(), "critic_target": self.critic_target.clone(),
            "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        for name in ("actor", "critic", "actor_target", "critic_target"):
            value = state[name]
            assert isinstance(value, torch.Tensor)
            getattr(self, name).copy_(value)
        for name in ("actor_opt", "critic_opt"):
            opt_state = state[name]
            assert isinstance(opt_state, dict)
            getattr(self, name).load_state_dict(opt_state)
