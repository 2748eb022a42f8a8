"""The shared replay memory: a preallocated ring buffer of per-UAV transitions.

A ring of rows rather than a library buffer: each environment step stores a variable number of
transitions (only the UAVs flying before the step), which step-indexed buffers such as SB3's
(one row per environment per step) cannot hold.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A sampled minibatch (L rows)."""

    state: torch.Tensor
    """(L, S) float32."""
    action: torch.Tensor
    """(L, A) float32, normalised to [-1, 1]."""
    reward: torch.Tensor
    """(L, 1) float32."""
    next_state: torch.Tensor
    """(L, S) float32."""
    not_done: torch.Tensor
    """(L, 1) float32: 0 for a real termination (arrival or crash), 1 otherwise."""


class ReplayBuffer:
    """Fixed-capacity memory; when full, new transitions overwrite the oldest.

    All fields share one (capacity, 2S + A + 2) float32 table, so that sampling is one row gather;
    `state`, `action`, `reward`, `next_state` and `not_done` are column views of it.
    """

    FIELDS = ("state", "action", "reward", "next_state", "not_done")

    def __init__(self, capacity: int, state_size: int, action_size: int):
        self.capacity = capacity
        widths = (state_size, action_size, 1, state_size, 1)
        self._table = np.zeros((capacity, sum(widths)), np.float32)
        self._widths = widths
        edges = np.cumsum((0, *widths)).tolist()
        self._columns = {f: slice(a, b)
                         for f, a, b in zip(self.FIELDS, edges[:-1], edges[1:], strict=True)}
        self.state = self._table[:, self._columns["state"]]
        self.action = self._table[:, self._columns["action"]]
        self.reward = self._table[:, self._columns["reward"]]
        self.next_state = self._table[:, self._columns["next_state"]]
        self.not_done = self._table[:, self._columns["not_done"]]
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, state: np.ndarray, action: np.ndarray, reward: np.ndarray,
            next_state: np.ndarray, done: np.ndarray) -> None:
        """Stores n transitions at once: (n, S), (n, A), (n,), (n, S), (n,) bool.

        `done` marks a real termination (arrival or crash: not bootstrapped); a time-limit
        truncation is not done.
        """
        n = len(state)
        if n > self.capacity:  # only the newest `capacity` rows would survive
            keep = slice(n - self.capacity, n)
            self.ptr = (self.ptr + n - self.capacity) % self.capacity
            state, action, reward = state[keep], action[keep], reward[keep]
            next_state, done, n = next_state[keep], done[keep], self.capacity
        first = min(n, self.capacity - self.ptr)
        for rows, src in ((slice(self.ptr, self.ptr + first), slice(0, first)),
                          (slice(0, n - first), slice(first, n))):
            if rows.start == rows.stop:
                continue
            self.state[rows] = state[src]
            self.action[rows] = action[src]
            self.reward[rows, 0] = reward[src]
            self.next_state[rows] = next_state[src]
            self.not_done[rows, 0] = 1.0 - done[src]
        self.ptr = (self.ptr + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """`batch_size` rows drawn uniformly with replacement; the fields are views of one copy."""
        rows = self._table.take(rng.integers(0, self.size, size=batch_size), axis=0)
        return Batch(*torch.from_numpy(rows).split(self._widths, dim=1))

    def state_dict(self) -> dict[str, torch.Tensor | int]:
        out: dict[str, torch.Tensor | int] = {
            f: torch.from_numpy(getattr(self, f)[:self.size].copy()) for f in self.FIELDS}
        out["ptr"], out["size"] = self.ptr, self.size
        return out

    def load_state_dict(self, state: dict[str, torch.Tensor | int]) -> None:
        size = int(state["size"])
        for f in self.FIELDS:
            value = state[f]
            assert isinstance(value, torch.Tensor)
            getattr(self, f)[:size] = value.numpy()
        self.ptr, self.size = int(state["ptr"]), size
