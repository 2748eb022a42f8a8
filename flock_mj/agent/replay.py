"""The shared replay memory: a preallocated ring buffer of per-UAV transitions."""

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
    """Fixed-capacity memory; when full, new transitions overwrite the oldest."""

    FIELDS = ("state", "action", "reward", "next_state", "not_done")

    def __init__(self, capacity: int, state_size: int, action_size: int):
        self.capacity = capacity
        self.state = np.zeros((capacity, state_size), np.float32)
        self.action = np.zeros((capacity, action_size), np.float32)
        self.reward = np.zeros((capacity, 1), np.float32)
        self.next_state = np.zeros((capacity, state_size), np.float32)
        self.not_done = np.zeros((capacity, 1), np.float32)
        self.ptr = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, state: np.ndarray, action: np.ndarray, reward: np.ndarray,
            next_state: np.ndarray, done: np.ndarray) -> None:
        """Stores n transitions at once: (n, S), (n, A), (n,), (n, S), (n,) bool."""
        n = len(state)
        idx = (self.ptr + np.arange(n)) % self.capacity
        self.state[idx] = state
        self.action[idx] = action
        self.reward[idx, 0] = reward
        self.next_state[idx] = next_state
        self.not_done[idx, 0] = 1.0 - done
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        idx = rng.integers(0, self.size, size=batch_size)
        return Batch(*(torch.from_numpy(getattr(self, f)[idx]) for f in self.FIELDS))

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
