"""The task's per-step arrays, allocated for one flock or a batch of them.

A vector of environments allocates them with a leading batch axis and hands each environment
its slice, so that one compiled call steps every flock while each environment still reads its
own (`flock_mj.env.vector`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flock_mj.env import rewards


class StepBuffers(NamedTuple):
    """Arrays of shape (*batch, K, ...) the kernels write; see `Navigate` for their meaning."""

    state: np.ndarray
    """(*, K, S) float32: the paper's state."""
    neighbours: np.ndarray
    """(*, K, 2) int: the Protocol slots' UAV indices, -1 when empty."""
    neighbour_dist: np.ndarray
    """(*, K, 2) metres to the Protocol slots' UAVs, inf when empty."""
    target_dist: np.ndarray
    """(*, K) metres to the target after the step."""
    prev_target_dist: np.ndarray
    """(*, K) metres to the target before the step."""
    ranges: np.ndarray
    """(*, K, R) metres, misses at the maximum range."""
    active: np.ndarray
    """(*, K) bool: flying after the step."""
    was_active: np.ndarray
    """(*, K) bool: flying before the step."""
    arrived: np.ndarray
    """(*, K) bool: has arrived (not flying and not arrived: crashed)."""
    kind: np.ndarray
    """(*, K) int8: the step's outcome per UAV (`flock_mj.env.flight`)."""
    terms: np.ndarray
    """(*, 6, K) the reward terms, rows in `rewards.TERMS` order."""
    reward: np.ndarray
    """(*, K) their sum."""
    finish_step: np.ndarray
    """(*, K) int: the step at which the UAV arrived or crashed, -1 while flying."""
    collided: np.ndarray
    """(*, K) bool: crashed into another UAV."""
    steps: np.ndarray
    """(*, 1) int: steps taken in the episode."""
    nn_features: np.ndarray
    """(*, K, k, 5) float32: the k-nearest neighbourhood (`kernels.NEIGHBOUR_FEATURES`)."""
    nn_mask: np.ndarray
    """(*, K, k) float32: 1 where a neighbour slot is filled."""
    nn_index: np.ndarray
    """(*, K, k) int: the neighbours' indices, -1 when empty."""

    @classmethod
    def allocate(cls, batch: tuple[int, ...], k: int, state_size: int, num_ranges: int,
                 num_neighbours: int) -> StepBuffers:
        b = batch
        return cls(
            state=np.zeros((*b, k, state_size), np.float32),
            neighbours=np.full((*b, k, 2), -1, np.int64),
            neighbour_dist=np.full((*b, k, 2), np.inf),
            target_dist=np.zeros((*b, k)),
            prev_target_dist=np.zeros((*b, k)),
            ranges=np.zeros((*b, k, num_ranges)),
            active=np.ones((*b, k), bool),
            was_active=np.ones((*b, k), bool),
            arrived=np.zeros((*b, k), bool),
            kind=np.zeros((*b, k), np.int8),
            terms=np.zeros((*b, len(rewards.TERMS), k)),
            reward=np.zeros((*b, k)),
            finish_step=np.full((*b, k), -1, np.int64),
            collided=np.zeros((*b, k), bool),
            steps=np.zeros((*b, 1), np.int64),
            nn_features=np.zeros((*b, k, num_neighbours, 5), np.float32),
            nn_mask=np.zeros((*b, k, num_neighbours), np.float32),
            nn_index=np.full((*b, k, num_neighbours), -1, np.int64),
        )

    def select(self, index: int) -> StepBuffers:
        """Views of one flock's arrays (writes reach the batch)."""
        return StepBuffers(*(a[index] for a in self))
