"""Episode metrics shared by evaluation, the study and the figures: Wilson intervals, neighbour
distances, cohesion.
"""

from __future__ import annotations

import numpy as np


def wilson_interval(successes: int, trials: int, confidence: float = 0.95
                    ) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (Wilson 1927), through scipy.

    Args:
        successes: k, in 0..trials.
        trials: n; with n = 0 nothing is known and the interval is (0, 1).
        confidence: the interval's confidence level, in (0, 1).
    """
    if trials <= 0:
        return (0.0, 1.0)
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def pairwise_distances(positions: np.ndarray) -> np.ndarray:
    """(..., K, K) distances between (..., K, 2) positions."""
    rel = positions[..., None, :, :] - positions[..., :, None, :]
    return np.hypot(rel[..., 0], rel[..., 1])


def nearest_neighbour_distances(positions: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(..., K) distance from each UAV to its nearest other active UAV; inf where there is none.

    Args:
        positions: (..., K, 2) positions, e.g. (K, 2) for one step or (T, K, 2) for an episode.
        active: (..., K) bool, which UAVs count as neighbours.
    """
    k = positions.shape[-2]
    d = pairwise_distances(positions)
    ignored = ~np.asarray(active, bool)[..., None, :] | np.eye(k, dtype=bool)
    d = np.where(ignored, np.inf, d)
    return d.min(axis=-1) if k else d.sum(axis=-1)


def connected(positions: np.ndarray, active: np.ndarray, radius: float) -> np.ndarray:
    """(...) whether the proximity graph (edge at distance <= radius) of the active UAVs of each
    (..., K, 2) flock is connected; True with fewer than two active UAVs.

    A breadth-first search over all flocks at once, from each flock's first active UAV: a
    frontier step adds the active UAVs within `radius` of the frontier, until no flock's
    frontier grows (a few steps: the graph's diameter).
    """
    active = np.asarray(active, bool)
    adjacency = (pairwise_distances(positions) <= radius) & active[..., None, :] \
        & active[..., :, None]
    first = np.argmax(active, axis=-1)
    seen = np.zeros(active.shape, bool)
    np.put_along_axis(seen, first[..., None], True, axis=-1)
    seen &= active
    frontier = seen.copy()
    while frontier.any():
        frontier = (adjacency & frontier[..., :, None]).any(axis=-2) & ~seen
        seen |= frontier
    return np.asarray((seen == active).all(axis=-1))


def is_connected(positions: np.ndarray, radius: float) -> bool:
    """Whether the proximity graph (edge at distance <= radius) of (K, 2) positions is connected."""
    return bool(connected(positions, np.ones(len(positions), bool), radius))
