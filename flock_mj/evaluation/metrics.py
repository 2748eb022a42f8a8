"""Episode metrics shared by evaluation and the study: Wilson intervals, neighbour distances,
cohesion.
"""

from __future__ import annotations

import math

import numpy as np


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval for a binomial proportion (Wilson 1927)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(K, K) distances between (K, 2) positions."""
    rel = positions[None, :, :] - positions[:, None, :]
    return np.hypot(rel[..., 0], rel[..., 1])


def nearest_neighbour_distances(positions: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(K,) distance from each UAV to its nearest other active UAV; inf where there is none."""
    d = pairwise_distances(positions)
    d[:, ~active] = np.inf
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1) if len(d) else d.sum(axis=1)


def is_connected(positions: np.ndarray, radius: float) -> bool:
    """Whether the proximity graph (edge at distance <= radius) of (K, 2) positions is connected."""
    k = len(positions)
    if k <= 1:
        return True
    adjacency = pairwise_distances(positions) <= radius
    seen = np.zeros(k, bool)
    seen[0] = True
    frontier = seen.copy()
    while frontier.any():
        frontier = adjacency[frontier].any(axis=0) & ~seen
        seen |= frontier
    return bool(seen.all())
