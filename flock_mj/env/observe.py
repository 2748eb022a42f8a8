"""Compiled (numba) observation kernels: the paper's state with Protocol I or II neighbour
slots, and the k-nearest neighbourhood of the large-flock observation. `kernels.settle` calls
them once per step and at every reset.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flock_mj.env.columns import (
    ARRIVED_FLAG,
    CRASHED_FLAG,
    HEADING,
    NB_DISTANCE,
    NB_FORWARD,
    NB_FORWARD_VELOCITY,
    NB_LEFT,
    NB_LEFT_VELOCITY,
    NEIGHBOUR_WIDTH,
    PROTOCOL_SLOTS,
    SPEED,
    STATE_HEADING,
    STATE_RANGES,
    STATE_SLOT_ANGLE,
    STATE_SLOT_DISTANCE,
    STATE_SPEED,
    STATE_TARGET_ANGLE,
    STATE_TARGET_DISTANCE,
)

INF = math.inf


@numba.njit(cache=True, inline="always")
def finished(flight, i: int) -> bool:
    """Whether UAV i of a (K, 4) flight state has arrived or crashed."""
    return flight[i, ARRIVED_FLAG] + flight[i, CRASHED_FLAG] > 0.5


@numba.njit(cache=True, inline="always")
def wrap_angle(a: float) -> float:
    """Wraps radians to (-pi, pi]."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@numba.njit(cache=True)
def observe(flight, target, params, sensed):  # pragma: no cover - compiled
    """The paper's state for every UAV, with Protocol I or II neighbour slots.

    Protocol I: slot 0 is the nearest flying UAV on the left (bearing in (0, pi)), slot 1 the
    nearest on the right (bearing in (-pi, 0] or exactly pi). Protocol II: slot 0 is the
    nearest flying UAV, slot 1 stays empty. An empty slot has index -1, distance inf, and
    reads angle 0 and distance +1 in the state.

    Args:
        flight: `FlightBuffers` (pos, flight and raw_ranges are read).
        target: (2,) metres.
        params: `SenseParams`.
        sensed: `SenseBuffers`, written in place: state (K, 8 + R) float32, neighbours (K, 2)
            int, neighbour_dist (K, 2) metres, target_dist (K,) metres, ranges (K, R) metres
            with misses at `params.range_max`.
    """
    pos, state_in, raw = flight.pos, flight.flight, flight.raw_ranges
    state, neighbours, neighbour_dist = sensed.state, sensed.neighbours, sensed.neighbour_dist
    range_max = params.range_max
    for i in range(pos.shape[0]):
        xi, yi, wi = pos[i, 0], pos[i, 1], state_in[i, HEADING]
        _slots(i, pos, state_in, wi, params.protocol_two, neighbours, neighbour_dist)
        tx, ty = target[0] - xi, target[1] - yi
        d1 = math.sqrt(tx * tx + ty * ty)
        sensed.target_dist[i] = d1
        state[i, STATE_HEADING] = wi / math.pi
        state[i, STATE_SPEED] = 2.0 * state_in[i, SPEED] / params.max_speed - 1.0
        state[i, STATE_TARGET_ANGLE] = wrap_angle(math.atan2(ty, tx) - wi) / math.pi
        state[i, STATE_TARGET_DISTANCE] = 2.0 * min(d1 / params.target_scale, 1.0) - 1.0
        for slot in range(PROTOCOL_SLOTS):
            j = neighbours[i, slot]
            if j < 0:
                state[i, STATE_SLOT_ANGLE + slot] = 0.0
                state[i, STATE_SLOT_DISTANCE + slot] = 1.0
            else:
                dx, dy = pos[j, 0] - xi, pos[j, 1] - yi
                state[i, STATE_SLOT_ANGLE + slot] = wrap_angle(math.atan2(dy, dx) - wi) / math.pi
                d = neighbour_dist[i, slot]
                state[i, STATE_SLOT_DISTANCE + slot] = \
                    2.0 * min(d / params.neighbour_scale, 1.0) - 1.0
        for r in range(raw.shape[1]):
            x = raw[i, r]
            x = range_max if x < 0.0 else min(x, range_max)
            sensed.ranges[i, r] = x
            state[i, STATE_RANGES + r] = 2.0 * x / range_max - 1.0


@numba.njit(cache=True, inline="always")
def _slots(i, pos, flight, wi, protocol_two, neighbours, neighbour_dist
           ):  # pragma: no cover - compiled
    """UAV i's two Protocol slots: (K, 2) indices and distances, row i written in place.

    Each slot keeps the first UAV, in index order, at the least distance sqrt(dx^2 + dy^2).
    The square root is taken only for a UAV whose squared distance is below the slot's best
    one (sqrt is correctly rounded, hence monotone: one that is not below cannot have a
    smaller root), and it replaces the best only where its root is smaller, as when every
    root was compared: the same UAV and distance to the bit, without a root per pair."""
    xi, yi = pos[i, 0], pos[i, 1]
    cw, sw = math.cos(wi), math.sin(wi)
    best_l, best_r, jl, jr = INF, INF, -1, -1
    square_l, square_r = INF, INF
    for j in range(pos.shape[0]):
        dx, dy = pos[j, 0] - xi, pos[j, 1] - yi
        square = dx * dx + dy * dy
        left = not protocol_two and cw * dy - sw * dx > 0.0
        # One rarely taken branch per pair: the side picks the bound (a select), and only a
        # UAV below it is looked at further (the side's branch mispredicted about every
        # other pair: 1.2x slower at K = 50, a one-off timing).
        if square < (square_l if left else square_r) and j != i and not finished(flight, j):
            d = math.sqrt(square)
            if left:
                if d < best_l:
                    best_l, jl, square_l = d, j, square
            elif d < best_r:
                best_r, jr, square_r = d, j, square
    if protocol_two:
        best_l, jl, best_r, jr = best_r, jr, INF, -1
    neighbours[i, 0], neighbours[i, 1] = jl, jr
    neighbour_dist[i, 0], neighbour_dist[i, 1] = best_l, best_r


@numba.njit(cache=True)
def nearest_neighbours(flight, radius, max_speed, out):  # pragma: no cover - compiled
    """The k nearest flying UAVs within `radius` metres of each UAV, in its own frame.

    Slots are filled nearest first; ties go to the lower index. Finished UAVs are no one's
    neighbour. `flight` is a `FlightBuffers` (pos and flight are read); `out` a
    `NeighbourBuffers`, written in place: features (K, k, 5) with columns
    `NEIGHBOUR_FEATURES` (positions and distance divided by `radius`, velocities by
    2 * max_speed, so all lie in [-1, 1]), mask (K, k) float32 (1 = filled), index (K, k)
    int (-1 = empty). Empty slots read 0.
    """
    pos, state = flight.pos, flight.flight
    features, mask, index = out.features, out.mask, out.indices
    n, slots = pos.shape[0], features.shape[1]
    dist = np.empty(n)
    for i in range(n):
        xi, yi = pos[i, 0], pos[i, 1]
        wi, vi = state[i, HEADING], state[i, SPEED]
        cw, sw = math.cos(wi), math.sin(wi)
        for j in range(n):
            dx, dy = pos[j, 0] - xi, pos[j, 1] - yi
            d = math.sqrt(dx * dx + dy * dy)
            dist[j] = INF if (j == i or finished(state, j) or d > radius) else d
        for s in range(slots):
            best, jb = INF, -1
            for j in range(n):
                if dist[j] < best:
                    best, jb = dist[j], j
            index[i, s] = jb
            if jb < 0:
                mask[i, s] = 0.0
                for f in range(NEIGHBOUR_WIDTH):
                    features[i, s, f] = 0.0
                continue
            dist[jb] = INF
            dx, dy = pos[jb, 0] - xi, pos[jb, 1] - yi
            wj, vj = state[jb, HEADING], state[jb, SPEED]
            dvx = vj * math.cos(wj) - vi * cw
            dvy = vj * math.sin(wj) - vi * sw
            mask[i, s] = 1.0
            features[i, s, NB_FORWARD] = (cw * dx + sw * dy) / radius
            features[i, s, NB_LEFT] = (cw * dy - sw * dx) / radius
            features[i, s, NB_FORWARD_VELOCITY] = (cw * dvx + sw * dvy) / (2.0 * max_speed)
            features[i, s, NB_LEFT_VELOCITY] = (cw * dvy - sw * dvx) / (2.0 * max_speed)
            features[i, s, NB_DISTANCE] = best / radius
