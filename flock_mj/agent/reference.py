"""Oracles: a plain eager-PyTorch DDPG of the same networks (the gradient oracle of the tests and
a benchmark baseline), and the large-flock learner's update as first written
(`eager_swarm_update`, the oracle of `SwarmDDPG.update`) and before it was compiled
(`uncompiled_swarm_update`, which gives its bits).
"""

from __future__ import annotations

import torch
from torch import nn

from flock_mj.agent import networks as nets
from flock_mj.agent import swarm
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import UpdateInfo
from flock_mj.agent.replay import Batch


class Actor(nn.Module):
    def __init__(self, state: int, hidden: tuple[int, int], action: int):
        super().__init__()
        self.l1, self.l2 = nn.Linear(state, hidden[0]), nn.Linear(hidden[0], hidden[1])
        self.l3 = nn.Linear(hidden[1], action)

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.l3(torch.relu(self.l2(torch.relu(self.l1(s))))))


class Critic(nn.Module):
    def __init__(self, state: int, hidden: tuple[int, int], action: int):
        super().__init__()
        self.l1 = nn.Linear(state, hidden[0])
        self.l2 = nn.Linear(hidden[0] + action, hidden[1])
        self.l3 = nn.Linear(hidden[1], 1)

    def forward(self, s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        g1 = torch.relu(self.l1(s))
        return self.l3(torch.relu(self.l2(torch.cat([g1, a], dim=1))))


def load_flat(module: nn.Module, flat: torch.Tensor, layout: nets.Layout) -> None:
    """Copies a flat parameter vector into a module (nn.Linear stores W transposed)."""
    views = layout.views(flat)
    with torch.no_grad():
        for layer in ("1", "2", "3"):
            lin = getattr(module, "l" + layer)
            lin.weight.copy_(views["w" + layer].t())
            lin.bias.copy_(views["b" + layer])


def flat_grad(module: nn.Module, layout: nets.Layout) -> torch.Tensor:
    """The module's gradients in the flat layout."""
    out = torch.zeros(layout.size)
    views = layout.views(out)
    for layer in ("1", "2", "3"):
        lin = getattr(module, "l" + layer)
        views["w" + layer].copy_(lin.weight.grad.t())
        views["b" + layer].copy_(lin.bias.grad)
    return out


class PlainDDPG:
    """Textbook DDPG with autograd, torch.optim.Adam and a per-parameter soft update."""

    def __init__(self, config: DDPGConfig, state_size: int = 17, action_size: int = 2,
                 seed: int = 0):
        self.config = config
        self.actor = Actor(state_size, config.hidden, action_size)
        self.critic = Critic(state_size, config.hidden, action_size)
        self.actor_target = Actor(state_size, config.hidden, action_size)
        self.critic_target = Critic(state_size, config.hidden, action_size)
        # The same initial weights as FlockingDDPG(config, seed=seed), from a local generator.
        gen = torch.Generator().manual_seed(seed)
        actor_layout = nets.actor_layout(state_size, config.hidden, action_size)
        critic_layout = nets.critic_layout(state_size, config.hidden, action_size)
        for modules, layout in (((self.actor, self.actor_target), actor_layout),
                                ((self.critic, self.critic_target), critic_layout)):
            flat = torch.zeros(layout.size)
            nets.initialise(flat, layout, config.final_init, gen)
            for module in modules:
                load_flat(module, flat, layout)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr,
                                           weight_decay=config.critic_weight_decay)

    def gradients(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Actor and critic losses after backward (grads left in .grad), Table 1's order."""
        s, a, r, s2, not_done = batch
        with torch.no_grad():
            y = r + self.config.gamma * not_done * self.critic_target(s2, self.actor_target(s2))
        self.actor_opt.zero_grad()
        actor_loss = -self.critic(s, self.actor(s)).mean()
        actor_loss.backward()
        self.critic_opt.zero_grad()
        critic_loss = (self.critic(s, a) - y).pow(2).mean()
        critic_loss.backward()
        return actor_loss, critic_loss

    def update(self, batch: Batch) -> None:
        self.gradients(batch)
        self.actor_opt.step()
        self.critic_opt.step()
        tau = self.config.tau
        with torch.no_grad():
            for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
                for p, tp in zip(net.parameters(), target.parameters(), strict=True):
                    tp.mul_(1.0 - tau).add_(p, alpha=tau)


def eager_swarm_update(agent: swarm.SwarmDDPG, batch: Batch) -> None:
    """`SwarmDDPG.update` as first written: each network called on its own, the critic
    encoding the states twice and the actor running on s and s' apart, and a per-parameter
    soft update. It steps the agent's own optimisers (fused Adam in a new `SwarmDDPG`; the
    update as first written used torch's foreach Adam, which `benchmark_train.py` swaps in)."""
    cfg = agent.config
    s, a, r, s2, not_done = batch
    r, not_done = r.reshape(-1), not_done.reshape(-1)
    with torch.no_grad():
        y = r + cfg.gamma * not_done * agent.critic_target(s2, agent.actor_target(s2))
    critic_loss = (agent.critic_net(s, a) - y).square().mean()
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    mu = agent.actor_net(s)
    actor_loss = -agent.critic_net(s, mu).mean()
    if cfg.smoothness > 0:
        actor_loss = actor_loss + cfg.smoothness * (mu - agent.actor_net(s2)).square().sum(1).mean()
    agent.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward(inputs=list(agent.actor_net.parameters()))
    agent.critic_opt.step()
    agent.actor_opt.step()
    with torch.no_grad():
        for net, target in ((agent.actor_net, agent.actor_target),
                            (agent.critic_net, agent.critic_target)):
            for t, p in zip(target.parameters(), net.parameters(), strict=True):
                t.lerp_(p, cfg.tau)


def uncompiled_swarm_update(agent: swarm.SwarmDDPG, batch: Batch) -> UpdateInfo:
    """`SwarmDDPG.update` before it was compiled (`agent.swarm_update`), in eager PyTorch: the
    critic encodes the states once for Q(s, a) and Q(s, mu(s)); with the smoothness term the
    actor runs once on s and s' stacked; `backward` into `.grad`; a per-parameter soft update.
    Same operations in the same order as the compiled update, so the same bits; returns what
    `SwarmDDPG.update` returns."""
    cfg = agent.config
    s, a, r, s2, not_done = batch
    n = s.shape[0]
    r, not_done = r.reshape(-1), not_done.reshape(-1)
    critic, actor = agent.critic_net, agent.actor_net
    with torch.no_grad():
        y = r + cfg.gamma * not_done * agent.critic_target(s2, agent.actor_target(s2))
    encoded = critic.encoder(s)
    q = critic.head(torch.cat([encoded, a], dim=1)).squeeze(1)
    agent.critic_opt.zero_grad(set_to_none=True)
    critic_loss = (q - y).square().mean()
    critic_loss.backward()
    smooth = cfg.smoothness > 0
    mu_all = actor(torch.cat([s, s2]) if smooth else s)
    mu = mu_all[:n]
    actor_loss = -critic.head(torch.cat([encoded.detach(), mu], dim=1)).squeeze(1).mean()
    if smooth:
        actor_loss = actor_loss + cfg.smoothness * (mu - mu_all[n:]).square().sum(1).mean()
    agent.actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward(inputs=list(actor.parameters()))
    agent.critic_opt.step()
    agent.actor_opt.step()
    with torch.no_grad():
        for net, target in ((actor, agent.actor_target), (critic, agent.critic_target)):
            for t, p in zip(target.parameters(), net.parameters(), strict=True):
                t.lerp_(p, cfg.tau)
    return UpdateInfo(critic_loss.detach(), actor_loss.detach(), q.detach().mean())


class UncompiledSwarmDDPG(swarm.SwarmDDPG):
    """`SwarmDDPG` whose update runs in eager PyTorch (`uncompiled_swarm_update`): the same
    bits, so a trainer holding it runs the same episodes."""

    def update(self, batch: Batch) -> UpdateInfo:
        return uncompiled_swarm_update(self, batch)
