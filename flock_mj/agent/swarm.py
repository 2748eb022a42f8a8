"""The large-flock learner: a permutation-invariant (deep sets, or attention) actor and critic
over each UAV's own state and its k nearest neighbours, trained by the same Flocking-DDPG update.

Input layout of one UAV (`agent_input`): the paper's state (S), then k neighbour slots of
`kernels.NEIGHBOUR_FEATURES` (5 each), then the k slot masks. Each filled slot goes through
one shared encoder; the masked mean of the encodings (Zaheer et al. 2017; as in Hüttenrauch et
al. 2019), or attention from the own state over them (`AttentionEncoder`), joins the own state,
so neither the order nor the number of neighbours matters.
torch.nn with autograd: the flat hand-written networks of `networks.py` serve the paper's MLP.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch
from torch import nn

from flock_mj.agent import flush, swarm_update
from flock_mj.agent.config import DDPGConfig
from flock_mj.agent.ddpg import UpdateInfo
from flock_mj.agent.replay import Batch
from flock_mj.env.columns import NEIGHBOUR_WIDTH

NEIGHBOUR_SIZE = NEIGHBOUR_WIDTH
"""Features per neighbour slot (`flock_mj.env.columns.NEIGHBOUR_FEATURES`)."""


def agent_input(observation: dict[str, np.ndarray], num_neighbours: int) -> np.ndarray:
    """(K, S + 6k) float32: state, flattened neighbour slots and masks (k = 0: the state)."""
    state = np.asarray(observation["state"], np.float32)
    if num_neighbours == 0:
        return state
    k = state.shape[0]
    return np.concatenate([state, observation["neighbours"].reshape(k, -1),
                           observation["neighbour_mask"]], axis=1, dtype=np.float32)


def input_size(state_size: int, num_neighbours: int) -> int:
    return state_size + num_neighbours * (NEIGHBOUR_SIZE + 1)


def slot_encoder(embed: int) -> nn.Sequential:
    """phi: one neighbour slot's 5 features -> an `embed`-wide encoding (5-E-E, ReLU)."""
    return nn.Sequential(nn.Linear(NEIGHBOUR_SIZE, embed), nn.ReLU(), nn.Linear(embed, embed),
                         nn.ReLU())


def split_input(x: torch.Tensor, state_size: int, num_neighbours: int,
                slot_size: int = NEIGHBOUR_SIZE
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(N, S + 6k) agent inputs -> own state (N, S), slots (N, k, 5), slot masks (N, k).
    `slot_size` is an argument so that TorchScript, which reads no module globals, compiles
    it (`agent.swarm_update`)."""
    s, k = state_size, num_neighbours
    slots = x[:, s:s + k * slot_size].reshape(-1, k, slot_size)
    return x[:, :s], slots, x[:, s + k * slot_size:]


class SetEncoder(nn.Module):
    """(N, S + 6k) inputs -> (N, S + E): own state joined with the masked mean embedding."""

    def __init__(self, state_size: int, num_neighbours: int, embed: int):
        super().__init__()
        self.state_size, self.k = state_size, num_neighbours
        self.phi = slot_encoder(embed)
        self.out_size = state_size + embed

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        own, slots, mask = split_input(x, self.state_size, self.k)
        mask = mask.unsqueeze(-1)
        pooled = (self.phi(slots) * mask).sum(1) / mask.sum(1).clamp(min=1.0)
        return torch.cat([own, pooled], dim=1)


class AttentionEncoder(nn.Module):
    """(N, S + 6k) inputs -> (N, S + E): own state joined with multi-head attention over the
    filled slots (the ablation partner of `SetEncoder`'s mean).

    Each slot is encoded by phi as in `SetEncoder`; the own state gives a query, each encoding
    a key and a value (E split into `heads` heads of E / heads); a head's weights are the
    softmax of query . key / sqrt(E / heads) over the filled slots only, and its output the
    weighted sum of the values. A UAV with no filled slot pools zeros, as the mean does.
    Permuting the slots leaves the output unchanged."""

    def __init__(self, state_size: int, num_neighbours: int, embed: int, heads: int):
        super().__init__()
        self.state_size, self.k, self.heads = state_size, num_neighbours, heads
        self.phi = slot_encoder(embed)
        self.query = nn.Linear(state_size, embed)
        self.key = nn.Linear(embed, embed)
        self.value = nn.Linear(embed, embed)
        self.out_size = state_size + embed

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        k, h = self.k, self.heads
        own, slots, mask = split_input(x, self.state_size, k)
        n = x.shape[0]
        enc = self.phi(slots)
        q = self.query(own).reshape(n, 1, h, -1)
        keys = self.key(enc).reshape(n, k, h, -1)
        values = self.value(enc).reshape(n, k, h, -1)
        scores = (q * keys).sum(-1) / keys.shape[-1] ** 0.5  # (N, k, h)
        filled = (mask > 0.5).unsqueeze(-1)
        weights = torch.softmax(scores.masked_fill(~filled, -1e9), dim=1) * filled
        # Rows with no filled slot: every weight is 0 (the softmax's uniform row times 0).
        pooled = (weights.unsqueeze(-1) * values).sum(1).reshape(n, -1)
        return torch.cat([own, pooled], dim=1)


def encoder(state_size: int, num_neighbours: int, config: DDPGConfig
            ) -> SetEncoder | AttentionEncoder:
    """The neighbour encoder of `config.architecture` ("deepsets" or "attention")."""
    if config.architecture == "attention":
        return AttentionEncoder(state_size, num_neighbours, config.embed_size,
                                config.attention_heads)
    return SetEncoder(state_size, num_neighbours, config.embed_size)


class SwarmActor(nn.Module):
    def __init__(self, state_size: int, num_neighbours: int, config: DDPGConfig,
                 action_size: int = 2):
        super().__init__()
        self.encoder = encoder(state_size, num_neighbours, config)
        h1, h2 = config.hidden
        self.head = nn.Sequential(nn.Linear(self.encoder.out_size, h1), nn.ReLU(),
                                  nn.Linear(h1, h2), nn.ReLU(), nn.Linear(h2, action_size),
                                  nn.Tanh())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(x))


class SwarmCritic(nn.Module):
    def __init__(self, state_size: int, num_neighbours: int, config: DDPGConfig,
                 action_size: int = 2):
        super().__init__()
        self.encoder = encoder(state_size, num_neighbours, config)
        h1, h2 = config.hidden
        self.head = nn.Sequential(nn.Linear(self.encoder.out_size + action_size, h1), nn.ReLU(),
                                  nn.Linear(h1, h2), nn.ReLU(), nn.Linear(h2, 1))

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.encoder(x), a], dim=1)).squeeze(1)


@torch.no_grad()
def _initialise(net: nn.Module, final: float, gen: torch.Generator) -> None:
    """DDPG's initialisation (§7): U(+-1/sqrt(fan_in)), the output layer U(+-final)."""
    layers = [m for m in net.modules() if isinstance(m, nn.Linear)]
    for i, layer in enumerate(layers):
        bound = final if i == len(layers) - 1 else layer.in_features ** -0.5
        layer.weight.uniform_(-bound, bound, generator=gen)
        layer.bias.uniform_(-bound, bound, generator=gen)


class SwarmDDPG:
    """Flocking-DDPG with the deep-sets networks: the interface of `FlockingDDPG`."""

    def __init__(self, config: DDPGConfig, state_size: int, num_neighbours: int,
                 action_size: int = 2, seed: int = 0, parallel: bool = True):
        self.config = config
        self.parallel = parallel
        """Take the actor's gradient on a second thread beside the critic's (the same bits
        either way; `agent.swarm_update`)."""
        self.actor_net = SwarmActor(state_size, num_neighbours, config, action_size)
        self.critic_net = SwarmCritic(state_size, num_neighbours, config, action_size)
        gen = torch.Generator().manual_seed(seed)  # a local generator: no global torch state
        for net in (self.actor_net, self.critic_net):
            _initialise(net, config.final_init, gen)
        self.actor_target = _frozen_copy(self.actor_net)
        self.critic_target = _frozen_copy(self.critic_net)
        self._actor_params = _tensors(self.actor_net)
        self._critic_params = _tensors(self.critic_net)
        self._live_params = [*self._actor_params, *self._critic_params]
        self._target_params = [*_tensors(self.actor_target), *_tensors(self.critic_target)]
        self.actor_opt = torch.optim.Adam(self._actor_params, config.actor_lr,
                                          betas=config.adam_betas, eps=config.adam_eps,
                                          fused=True)
        self.critic_opt = torch.optim.Adam(self._critic_params, config.critic_lr,
                                           betas=config.adam_betas, eps=config.adam_eps,
                                           weight_decay=config.critic_weight_decay,
                                           fused=True)
        self._gradients: torch.jit.ScriptModule | None = None
        self._pool: ThreadPoolExecutor | None = None  # the actor's half when `parallel`
        self._pool_pid = 0

    @property
    def actor(self) -> torch.Tensor:
        """The actor's parameters as one flat vector (what a policy checkpoint stores)."""
        return nn.utils.parameters_to_vector(self.actor_net.parameters()).detach()

    @torch.no_grad()
    def act(self, x: np.ndarray) -> np.ndarray:
        """Deterministic actions in [-1, 1]: (K, D) float32 -> (K, A)."""
        return self.actor_net(torch.from_numpy(x)).numpy()

    def update(self, batch: Batch) -> UpdateInfo:
        """One gradient step of critic and actor, then the soft target updates (Table 1).

        The arithmetic of `reference.eager_swarm_update`, in fewer calls and compiled
        (`agent.swarm_update`): the critic encodes the states once for Q(s, a) and Q(s, mu(s));
        with the smoothness term the actor runs once on s and s' stacked; one fused Adam
        kernel per network; the actor's gradient on a second thread beside the critic's when
        `parallel`. It gives the bits of `reference.uncompiled_swarm_update`.
        """
        if self._gradients is None:  # compiled on first use: an agent that only acts skips it
            self._gradients = swarm_update.compiled(
                self.actor_net, self.critic_net.encoder, self.critic_net.head, self.actor_target,
                self.critic_target, self.config.gamma, self.config.smoothness)
        halves = self._gradients
        s, a, r, s2, not_done = batch
        with torch.jit.optimized_execution(False):  # see `swarm_update.compiled`
            encoded = halves.encode(s)
            actor_half = self._worker().submit(self._actor_half, s, s2, encoded.detach(),
                                               torch.get_num_threads()) if self.parallel else None
            critic_loss, mean_q, critic_grads = halves.critic_half(s, a, r, s2, not_done,
                                                                   encoded, self._critic_params)
            actor_loss, actor_grads = actor_half.result() if actor_half is not None else \
                halves.actor_half(s, s2, encoded.detach(), self._actor_params)
        # Both gradients are in before any parameter moves: the actor's half reads the critic.
        for params, grads in ((self._critic_params, critic_grads),
                              (self._actor_params, actor_grads)):
            for p, g in zip(params, grads, strict=True):
                p.grad = g
        self.critic_opt.step()
        self.actor_opt.step()
        with torch.no_grad():
            for target, live in zip(self._target_params, self._live_params, strict=True):
                target.lerp_(live, self.config.tau)
        return UpdateInfo(critic_loss, actor_loss, mean_q)

    def _worker(self) -> ThreadPoolExecutor:
        """The thread that takes the actor's half, started on first use and again in a forked
        child process (which inherits the pool but not its thread)."""
        if self._pool is None or self._pool_pid != os.getpid():
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="flock-mj-actor-half")
            self._pool_pid = os.getpid()
        return self._pool

    def _actor_half(self, s: torch.Tensor, s2: torch.Tensor, encoded: torch.Tensor,
                    threads: int) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """`Gradients.actor_half` on the worker thread, which first takes the caller's rounding
        and intra-op thread count (`agent.flush`) and, as the optimiser switch is per thread,
        turns the graph optimiser off there too."""
        assert self._gradients is not None
        flush.match(threads)
        with torch.jit.optimized_execution(False):
            return self._gradients.actor_half(s, s2, encoded, self._actor_params)

    def __getstate__(self) -> dict[str, object]:
        """A copy (copy.deepcopy, pickle) compiles its own step over its own networks and
        starts its own worker: the compiled module holds these networks' tensors."""
        return {**self.__dict__, "_gradients": None, "_pool": None}

    def state_dict(self) -> dict[str, object]:
        return {"actor_net": self.actor_net.state_dict(),
                "critic_net": self.critic_net.state_dict(),
                "actor_target": self.actor_target.state_dict(),
                "critic_target": self.critic_target.state_dict(),
                "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict()}

    def load_state_dict(self, state: dict[str, object]) -> None:
        """Restores everything `state_dict` saved. The optimisers keep the implementation they
        were saved with: a checkpoint written before fused Adam (foreach) resumes on foreach
        Adam, so that it continues exactly."""
        for name in ("actor_net", "critic_net", "actor_target", "critic_target", "actor_opt",
                     "critic_opt"):
            value = state[name]
            assert isinstance(value, dict)
            getattr(self, name).load_state_dict(value)


def _tensors(net: nn.Module) -> list[torch.Tensor]:
    """The module's parameters in order, as a plain tensor list."""
    return list(net.parameters())


def _frozen_copy(net: nn.Module) -> nn.Module:
    import copy

    target = copy.deepcopy(net)
    for p in target.parameters():
        p.requires_grad_(False)
    return target
