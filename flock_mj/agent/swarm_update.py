"""`SwarmDDPG`'s gradient step compiled by TorchScript, in three calls: the critic's
encoding of the states, the critic's half and the actor's half.

The large-flock networks keep autograd (`agent.swarm`); what compiling removes is Python's
part of each of the update's some 300 small operations. The three methods of `Gradients` run
the forward passes of `reference.uncompiled_swarm_update` on the same tensors and take each
network's gradient with `torch.autograd.grad` where that function calls `backward`, so the
two give the same gradients to the bit (`tests/test_swarm_update.py`).

`Gradients` holds the agent's networks, the critic as its encoder and head. TorchScript shares
their parameter tensors, so it sees every Adam step and `load_state_dict`. The parameters
whose gradients it takes come in as lists, as TorchScript cannot call `Module.parameters()`.
Call it inside `torch.jit.optimized_execution(False)`, on every thread that calls it (the
switch is per thread): the graph optimiser replaces autograd's derivatives by its own from
the second call on, which moved the attention networks' gradients by a few ulps.

The two halves share only the encoding (the actor's half reads it detached) and read-only
weights, so `SwarmDDPG.update` runs the actor's half on a Python thread while the calling
thread runs the critic's: each call releases the GIL while it runs. The halves are separate
calls from Python: with a `torch.jit.fork` of the actor's half inside one compiled method
(as the paper MLP's update does), the actor's gradients left the uncompiled update's bits
after some two dozen updates, forked or not (tried; docs/speed.md).
"""

from __future__ import annotations

import torch
from torch import nn

Grads = list[torch.Tensor]


def _present(grads: list[torch.Tensor | None]) -> Grads:
    """autograd.grad's gradients, each checked present (every parameter reaches the loss).
    In TorchScript autograd.grad returns List[Optional[Tensor]]; torch's stubs say a tuple of
    tensors, hence the two `type: ignore`s below."""
    out: Grads = []
    for g in grads:
        assert g is not None
        out.append(g)
    return out


class Gradients(nn.Module):
    """`encode(s)`, then `critic_half(s, a, r, s', not_done, encode(s), critic params)` ->
    (critic loss, mean Q, critic gradients) and `actor_half(s, s', encode(s) detached, actor
    params)` -> (actor loss, actor gradients), the losses and Q as 0-d tensors."""

    def __init__(self, actor: nn.Module, critic_encoder: nn.Module, critic_head: nn.Module,
                 actor_target: nn.Module, critic_target: nn.Module, gamma: float,
                 smoothness: float):
        super().__init__()
        self.actor, self.critic_encoder, self.critic_head = actor, critic_encoder, critic_head
        self.actor_target, self.critic_target = actor_target, critic_target
        self.gamma, self.smoothness = gamma, smoothness

    @torch.jit.export
    def encode(self, s: torch.Tensor) -> torch.Tensor:
        """The critic's encoding of the states, shared by Q(s, a) and Q(s, mu(s))."""
        return self.critic_encoder(s)

    @torch.jit.export
    def critic_half(self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor,
                    not_done: torch.Tensor, encoded: torch.Tensor, critic_params: Grads
                    ) -> tuple[torch.Tensor, torch.Tensor, Grads]:
        """The critic's loss, mean Q(s, a) and the critic's gradients; `encoded` is
        `encode(s)`, through which they reach the encoder."""
        r, not_done = r.reshape(-1), not_done.reshape(-1)  # (n,) like the critic's output
        with torch.no_grad():
            y = r + self.gamma * not_done * self.critic_target(s2, self.actor_target(s2))
        q = self.critic_head(torch.cat([encoded, a], dim=1)).squeeze(1)
        critic_loss = (q - y).square().mean()
        critic_grads = _present(torch.autograd.grad(  # type: ignore[arg-type]
            [critic_loss], critic_params))
        return critic_loss.detach(), q.detach().mean(), critic_grads

    @torch.jit.export
    def actor_half(self, s: torch.Tensor, s2: torch.Tensor, encoded: torch.Tensor,
                   actor_params: Grads) -> tuple[torch.Tensor, Grads]:
        """The actor's loss and its gradients; `encoded` is `encode(s)` detached: the actor's
        gradient reaches no critic weight."""
        n = s.shape[0]
        smooth = self.smoothness > 0
        mu_all = self.actor(torch.cat([s, s2]) if smooth else s)
        mu = mu_all[:n]
        q_pi = self.critic_head(torch.cat([encoded, mu], dim=1)).squeeze(1)
        actor_loss = -q_pi.mean()
        if smooth:  # CAPS's temporal term: consecutive actions stay close
            actor_loss = actor_loss + self.smoothness * (mu - mu_all[n:]).square().sum(1).mean()
        actor_grads = _present(torch.autograd.grad(  # type: ignore[arg-type]
            [actor_loss], actor_params))
        return actor_loss.detach(), actor_grads


def compiled(actor: nn.Module, critic_encoder: nn.Module, critic_head: nn.Module,
             actor_target: nn.Module, critic_target: nn.Module, gamma: float,
             smoothness: float) -> torch.jit.ScriptModule:
    """`Gradients` over these networks, compiled by TorchScript (call it with the graph
    optimiser off, as `SwarmDDPG.update` does)."""
    module: torch.jit.ScriptModule = torch.jit.script(
        Gradients(actor, critic_encoder, critic_head, actor_target, critic_target, gamma,
                  smoothness))
    return module
