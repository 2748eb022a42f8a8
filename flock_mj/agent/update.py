"""Table 1's gradient step for the paper's networks as one TorchScript function, with the
actor's half on a second thread beside the critic's.

Both gradients are taken at the current parameters (the actor's from the critic before its
update), so the two halves share only the critic's state part and read-only weights, and write
disjoint buffers: the actor's half writes the actor's gradient, the critic's half the critic's.
`torch.jit.fork` runs the actor's half on torch's inter-op pool; both halves run in compiled
code, outside the GIL, so they truly overlap (Python threads calling the same eager ops took
turns on the GIL and gained 1.1x). The forked half first takes the caller's flush-to-zero
mode and intra-op thread count (`agent.flush`; both are per thread). Forked or not, every
operation runs on the same inputs in the same order, so the result is the same to the bit
(`tests/test_agent.py`, at one intra-op thread);
it differs from calling `gradients` uncompiled only in the last bits of the skinny products
(the interpreter passes them to BLAS with other strides), well inside the test against
autograd.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import torch

from flock_mj.agent import flush
from flock_mj.agent import networks as nets

Params = dict[str, torch.Tensor]


def actor_half(actor: Params, actor_grad: Params, critic: Params, state: torch.Tensor,
               g1: torch.Tensor, pre2: torch.Tensor, threads: int, onednn: bool
               ) -> torch.Tensor:
    """Writes d(-mean Q(s, mu(s)))/d(actor) into `actor_grad`; returns Q(s, mu(s)) (L, 1).
    `threads`: the caller's intra-op thread count."""
    flush.match(threads)  # on a forked thread: round as the caller does (`agent.flush`)
    pi = nets.actor_forward(actor, state, onednn)
    critic_pi = nets.critic_action_part(critic, g1, pre2, pi.action)
    d_action = nets.action_gradient(critic, critic_pi, -1.0 / state.shape[0])
    nets.actor_backward(actor, actor_grad, state, pi, d_action, onednn)
    return critic_pi.q


def critic_half(critic: Params, critic_grad: Params, actor_target: Params,
                critic_target: Params, state: torch.Tensor, action: torch.Tensor,
                reward: torch.Tensor, next_state: torch.Tensor, not_done: torch.Tensor,
                g1: torch.Tensor, pre2: torch.Tensor, gamma: float, onednn: bool
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """Writes d(mean (Q(s, a) - y)^2)/d(critic) into `critic_grad`; returns (Q - y, Q)."""
    # Targets y = r + gamma Q'(s', mu'(s')); not_done = 0 for real terminations only.
    target_action = nets.actor_forward(actor_target, next_state, onednn).action
    q2 = nets.critic_forward(critic_target, next_state, target_action, onednn).q
    y = torch.addcmul(reward, not_done, q2, value=gamma)
    fwd = nets.critic_action_part(critic, g1, pre2, action)
    err = fwd.q - y
    nets.critic_backward(critic, critic_grad, state, action, fwd, err * (2.0 / state.shape[0]),
                         onednn)
    return err, fwd.q


def gradients(actor: Params, actor_grad: Params, critic: Params, critic_grad: Params,
              actor_target: Params, critic_target: Params, state: torch.Tensor,
              action: torch.Tensor, reward: torch.Tensor, next_state: torch.Tensor,
              not_done: torch.Tensor, gamma: float, parallel: bool, threads: int, onednn: bool
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Both networks' loss gradients into their buffers; returns (critic loss, actor loss,
    mean Q) as 0-d tensors. `parallel`: fork the actor's half beside the critic's; `threads`:
    the caller's `torch.get_num_threads()`, which the forked half takes (`agent.flush`);
    `onednn`: the (H1, H2) products through oneDNN (`agent.products`)."""
    # The critic's state part is shared by Q(s, a) and Q(s, mu(s)).
    g1, pre2 = nets.critic_state_part(critic, state, onednn)
    if parallel:
        future = torch.jit.fork(actor_half, actor, actor_grad, critic, state, g1, pre2,
                                threads, onednn)
        err, q = critic_half(critic, critic_grad, actor_target, critic_target, state, action,
                             reward, next_state, not_done, g1, pre2, gamma, onednn)
        q_pi = torch.jit.wait(future)
    else:
        q_pi = actor_half(actor, actor_grad, critic, state, g1, pre2, threads, onednn)
        err, q = critic_half(critic, critic_grad, actor_target, critic_target, state, action,
                             reward, next_state, not_done, g1, pre2, gamma, onednn)
    return err.square().mean(), -q_pi.mean(), q.mean()


@functools.cache
def compiled() -> Callable[..., tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """`gradients` compiled by TorchScript (once per process, on first use)."""
    fn: Callable[..., tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = \
        torch.jit.script(gradients)
    return fn
