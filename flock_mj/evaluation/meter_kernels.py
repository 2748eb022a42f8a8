"""The compiled step of `meter.BatchMeter`: one call adds an observation of the flocks a step
names to their running sums (steering and speed changes, nearest-neighbour distances, the
proximity graph's connectivity), flock by flock and UAV by UAV in a fixed order.

A flock's sums take the same operations in the same order whatever the other rows of the
batch, so the single path (B = 1) and the batched path give equal metrics, episode for episode.
The sums run left to right (numpy's are pairwise) and the wrapping of angles uses atan2, so a
metric can differ from the numpy definitions in `evaluation.metrics` in its last bits
(`tests/test_meter.py` compares them); every path of this library measures with this one.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def observe(index, active, heading, speed, position, radius, nn_sum, nn_count, connected,
            multi, smooth, has_last, last_heading, last_speed, last_steer, last_active,
            stack, reached):  # pragma: no cover - compiled
    """Adds the observation of the flocks `index` (rows of the (B, K, ...) observation arrays
    `active`, `heading`, `speed`, `position`) to their sums; see `BatchMeter` for each.

    Smoothness: a UAV's steering at a step is its heading change, wrapped to [-pi, pi]; it
    enters the steering change once it flew both steps compared, and a UAV that finished at
    this step moved, so its last step counts. The neighbour metrics count observations with
    at least two flying UAVs: each flying UAV's distance to its nearest flying neighbour, and
    whether the graph of flying UAVs with an edge at distance <= `radius` is connected (a
    depth-first search from the first flying UAV; `stack` (K,) int64 and `reached` (K,) bool
    are scratch).
    """
    k = active.shape[1]
    for n in range(index.shape[0]):
        r = index[n]
        had = has_last[r]
        steer_sum, steer_count, speed_sum, speed_count = 0.0, 0, 0.0, 0
        flying = 0
        for u in range(k):
            flew = had and last_active[r, u]
            turn = heading[r, u] - last_heading[r, u]
            steer = math.atan2(math.sin(turn), math.cos(turn))
            if flew:
                previous = last_steer[r, u]
                if not math.isnan(previous):
                    steer_sum += abs(steer - previous)
                    steer_count += 1
                speed_sum += abs(speed[r, u] - last_speed[r, u])
                speed_count += 1
            last_heading[r, u] = heading[r, u]
            last_speed[r, u] = speed[r, u]
            last_steer[r, u] = steer if flew else np.nan
            now = active[r, u] > 0.5
            last_active[r, u] = now
            flying += now
        smooth[r, 0] += steer_sum
        smooth[r, 1] += steer_count
        smooth[r, 2] += speed_sum
        smooth[r, 3] += speed_count
        has_last[r] = True
        if flying < 2:
            continue
        here = last_active[r]
        total = 0.0
        for u in range(k):
            if not here[u]:
                continue
            nearest = np.inf
            for v in range(k):
                if v != u and here[v]:
                    d = math.hypot(position[r, v, 0] - position[r, u, 0],
                                   position[r, v, 1] - position[r, u, 1])
                    if d < nearest or math.isnan(d):  # a NaN stays, as in numpy's min
                        nearest = d
            total += nearest
        nn_sum[r] += total
        nn_count[r] += flying
        multi[r] += 1
        connected[r] += _connected(position[r], here, flying, radius, stack, reached)


@numba.njit(cache=True, inline="always")
def _connected(position, here, flying, radius, stack, reached):  # pragma: no cover - compiled
    """Whether the `flying` UAVs `here` of one (K, 2) flock form one graph with edges at
    distance <= radius (each UAV is pushed on `stack` once, when first `reached`)."""
    k = here.shape[0]
    reached[:] = False
    top = 0
    for u in range(k):
        if here[u]:
            reached[u] = True
            stack[0] = u
            top = 1
            break
    count = top
    while top:
        top -= 1
        u = stack[top]
        for v in range(k):
            if here[v] and not reached[v] and math.hypot(
                    position[v, 0] - position[u, 0], position[v, 1] - position[u, 1]) <= radius:
                reached[v] = True
                stack[top] = v
                top += 1
                count += 1
    return count == flying
