"""Shared helpers for the learner tests."""

from __future__ import annotations

import numpy as np
import torch

from flock_mj.agent.replay import Batch
from flock_mj.agent.swarm import input_size


def swarm_batch(seed: int, n: int, k: int) -> Batch:
    """n random transitions of the large-flock learner's inputs (state 17, k neighbour slots,
    each filled with probability 0.7; 80 % not done)."""
    rng = np.random.default_rng(seed)

    def inputs() -> torch.Tensor:
        x = rng.uniform(-1, 1, (n, input_size(17, k))).astype(np.float32)
        x[:, 17 + 5 * k:] = rng.random((n, k)) < 0.7
        return torch.from_numpy(x)

    s, s2 = inputs(), inputs()
    a = torch.from_numpy(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
    r = torch.from_numpy(rng.normal(size=(n, 1)).astype(np.float32))
    nd = torch.from_numpy((rng.random((n, 1)) < 0.8).astype(np.float32))
    return Batch(s, a, r, s2, nd)
