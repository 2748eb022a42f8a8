"""Compiled (numba) step kernels: eq. (1) with swept contacts, and the 17-number state.

The loops below run over UAVs inside compiled code; no Python loop runs per UAV per step.
Profiling showed the numpy version of the same logic cost 3-4x the MuJoCo sensing call at K = 7,
because each of its ~100 array operations costs 1-3 µs on small arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

from flock_mj.env import rewards
from flock_mj.env.flight import (
    ARRIVED,
    ARRIVED_FLAG,
    CRASHED_FLAG,
    FLYING,
    HEADING,
    HIT_UAV,
    HIT_WALL,
    SPEED,
)

INF = math.inf
NEIGHBOUR_FEATURES = ("forward", "left", "forward_velocity", "left_velocity", "distance")
"""Columns of the k-nearest-neighbour observation, in the observing UAV's own frame."""


@numba.njit(cache=True, inline="always")
def finished(flight, i: int) -> bool:
    """Whether UAV i has arrived or crashed."""
    return flight[i, ARRIVED_FLAG] + flight[i, CRASHED_FLAG] > 0.5


@numba.njit(cache=True, inline="always")
def wrap_angle(a: float) -> float:
    """Wraps radians to (-pi, pi]."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@numba.njit(cache=True, inline="always")
def contact(px: float, py: float, mx: float, my: float, radius: float) -> float:
    """Fraction of a step at which a point moving from (px, py) by (mx, my) first comes within
    `radius` of the origin; inf if it does not, 0 if it starts within it."""
    c = px * px + py * py - radius * radius
    if c <= 0.0:
        return 0.0
    a = mx * mx + my * my
    if a == 0.0:
        return INF
    reach = radius + math.sqrt(a)
    if px * px + py * py > reach * reach:
        return INF
    b = px * mx + py * my
    disc = b * b - a * c
    if disc <= 0.0 or b >= 0.0:
        return INF
    s = (-b - math.sqrt(disc)) / a
    return s if s <= 1.0 else INF


@numba.njit(cache=True)
def fly(mocap_pos, mocap_quat, flight, steer, throttle, max_speed, walls, target,
        arrival_radius, uav_radius, kind, step, finish_step, collided):  # pragma: no cover
    """One control step of eq. (1) for every flying UAV, stopping each at its first contact.

    Args:
        mocap_pos: (K, 3) live MuJoCo mocap positions; x, y are updated in place.
        mocap_quat: (K, 4) live mocap orientations, updated in place.
        flight: (K, 4) heading, speed, arrived, crashed; updated in place.
        steer, throttle: (K,) clipped actions.
        max_speed: speed limit, m/s.
        walls: (M, 3) x, y and contact radius (building radius + UAV radius) of tall buildings.
        target: (2,) metres.
        arrival_radius, uav_radius: metres.
        kind: (K,) int8 output: FLYING, ARRIVED, HIT_WALL or HIT_UAV for this step.
        step: this step's number in the episode (1-based).
        finish_step: (K,) int, set to `step` for the UAVs that finish now.
        collided: (K,) bool, set for the UAVs that hit another UAV now.

    Returns:
        The number of UAVs that arrived or crashed during this step.
    """
    k = mocap_pos.shape[0]
    p0 = np.empty((k, 2))
    mv = np.zeros((k, 2))
    _steer(mocap_pos, flight, steer, throttle, max_speed, p0, mv, kind)
    done = 0
    for i in range(k):
        if finished(flight, i):
            continue
        best, what = _first_contact(i, p0, mv, flight, walls, target, arrival_radius,
                                    uav_radius)
        kind[i] = what
        if what != FLYING:
            done += 1
        frac = best if what != FLYING else 1.0
        mocap_pos[i, 0] = p0[i, 0] + frac * mv[i, 0]
        mocap_pos[i, 1] = p0[i, 1] + frac * mv[i, 1]
        mocap_quat[i, 0] = math.cos(flight[i, HEADING] / 2.0)
        mocap_quat[i, 3] = math.sin(flight[i, HEADING] / 2.0)
    _finish(flight, kind, step, finish_step, collided)
    return done


@numba.njit(cache=True, inline="always")
def _steer(mocap_pos, flight, steer, throttle, max_speed, p0, mv, kind
           ):  # pragma: no cover - compiled
    """Eq. (1)'s heading and speed update of every flying UAV; its start point and move."""
    for i in range(mocap_pos.shape[0]):
        p0[i, 0] = mocap_pos[i, 0]
        p0[i, 1] = mocap_pos[i, 1]
        kind[i] = FLYING
        if finished(flight, i):
            continue
        w = wrap_angle(flight[i, HEADING] + steer[i])
        v = min(max(flight[i, SPEED] + throttle[i], 0.0), max_speed)
        flight[i, HEADING] = w
        flight[i, SPEED] = v
        mv[i, 0] = v * math.cos(w)
        mv[i, 1] = v * math.sin(w)


@numba.njit(cache=True, inline="always")
def _first_contact(i, p0, mv, flight, walls, target, arrival_radius, uav_radius
                   ):  # pragma: no cover - compiled
    """(fraction of the step, kind) of UAV i's first contact: a wall, a flying UAV, the
    arrival disc, or none (inf, FLYING). A crash at the same instant wins over an arrival."""
    best = INF
    what = FLYING
    for b in range(walls.shape[0]):
        s = contact(p0[i, 0] - walls[b, 0], p0[i, 1] - walls[b, 1], mv[i, 0], mv[i, 1],
                    walls[b, 2])
        if s < best:
            best, what = s, HIT_WALL
    for j in range(p0.shape[0]):
        if j == i or finished(flight, j):
            continue
        s = contact(p0[i, 0] - p0[j, 0], p0[i, 1] - p0[j, 1], mv[i, 0] - mv[j, 0],
                    mv[i, 1] - mv[j, 1], 2.0 * uav_radius)
        if s < best:
            best, what = s, HIT_UAV
    s = contact(p0[i, 0] - target[0], p0[i, 1] - target[1], mv[i, 0], mv[i, 1],
                arrival_radius)
    if s < best:
        best, what = s, ARRIVED
    return best, what


@numba.njit(cache=True, inline="always")
def _finish(flight, kind, step, finish_step, collided):  # pragma: no cover - compiled
    """Sets the flags, finish steps and collisions of the UAVs that finished this step."""
    for i in range(flight.shape[0]):
        if kind[i] == FLYING:
            continue
        finish_step[i] = step
        if kind[i] == ARRIVED:
            flight[i, ARRIVED_FLAG] = 1.0
        else:
            flight[i, CRASHED_FLAG] = 1.0
            collided[i] = collided[i] or kind[i] == HIT_UAV


@numba.njit(cache=True)
def observe(mocap_pos, flight, raw_ranges, target, protocol_two, range_max, max_speed,
            target_scale, neighbour_scale, state, neighbours, neighbour_dist, target_dist,
            ranges):  # pragma: no cover - compiled
    """The paper's state for every UAV, with Protocol I or II neighbour slots.

    Protocol I: slot 0 is the nearest flying UAV on the left (bearing in (0, pi)), slot 1 the
    nearest on the right (bearing in (-pi, 0] or exactly pi). Protocol II: slot 0 is the
    nearest flying UAV, slot 1 stays empty. An empty slot has index -1, distance inf, and
    reads angle 0 and distance +1 in the state.

    Outputs (written in place): state (K, 17) float32, neighbours (K, 2) int, neighbour_dist
    (K, 2) metres, target_dist (K,) metres, ranges (K, R) metres with misses at `range_max`.
    """
    k = mocap_pos.shape[0]
    nr = raw_ranges.shape[1]
    for i in range(k):
        xi, yi, wi = mocap_pos[i, 0], mocap_pos[i, 1], flight[i, HEADING]
        cw, sw = math.cos(wi), math.sin(wi)
        best_l, best_r, jl, jr = INF, INF, -1, -1
        for j in range(k):
            if j == i or finished(flight, j):
                continue
            dx, dy = mocap_pos[j, 0] - xi, mocap_pos[j, 1] - yi
            d = math.sqrt(dx * dx + dy * dy)
            if not protocol_two and cw * dy - sw * dx > 0.0:
                if d < best_l:
                    best_l, jl = d, j
            elif d < best_r:
                best_r, jr = d, j
        if protocol_two:
            best_l, jl, best_r, jr = best_r, jr, INF, -1
        neighbours[i, 0], neighbours[i, 1] = jl, jr
        neighbour_dist[i, 0], neighbour_dist[i, 1] = best_l, best_r
        tx, ty = target[0] - xi, target[1] - yi
        d1 = math.sqrt(tx * tx + ty * ty)
        target_dist[i] = d1
        state[i, 0] = wi / math.pi
        state[i, 1] = 2.0 * flight[i, SPEED] / max_speed - 1.0
        state[i, 2] = wrap_angle(math.atan2(ty, tx) - wi) / math.pi
        state[i, 5] = 2.0 * min(d1 / target_scale, 1.0) - 1.0
        for slot in range(2):
            j = neighbours[i, slot]
            if j < 0:
                state[i, 3 + slot] = 0.0
                state[i, 6 + slot] = 1.0
            else:
                dx, dy = mocap_pos[j, 0] - xi, mocap_pos[j, 1] - yi
                state[i, 3 + slot] = wrap_angle(math.atan2(dy, dx) - wi) / math.pi
                d = neighbour_dist[i, slot]
                state[i, 6 + slot] = 2.0 * min(d / neighbour_scale, 1.0) - 1.0
        for r in range(nr):
            x = raw_ranges[i, r]
            x = range_max if x < 0.0 else min(x, range_max)
            ranges[i, r] = x
            state[i, 8 + r] = 2.0 * x / range_max - 1.0


@numba.njit(cache=True)
def nearest_neighbours(mocap_pos, flight, radius, max_speed, features, mask, index
                       ):  # pragma: no cover - compiled
    """The k nearest flying UAVs within `radius` of each UAV, in its own frame.

    Slots are filled nearest first; ties go to the lower index. Finished UAVs are no one's
    neighbour. Outputs (written in place): features (K, k, 5) with columns
    `NEIGHBOUR_FEATURES` (positions and distance divided by `radius`, velocities by
    2 * max_speed, so all lie in [-1, 1]), mask (K, k) float32 (1 = filled), index (K, k)
    int (-1 = empty). Empty slots read 0.
    """
    n, slots = mocap_pos.shape[0], features.shape[1]
    dist = np.empty(n)
    for i in range(n):
        xi, yi = mocap_pos[i, 0], mocap_pos[i, 1]
        wi, vi = flight[i, HEADING], flight[i, SPEED]
        cw, sw = math.cos(wi), math.sin(wi)
        for j in range(n):
            dx, dy = mocap_pos[j, 0] - xi, mocap_pos[j, 1] - yi
            d = math.sqrt(dx * dx + dy * dy)
            dist[j] = INF if (j == i or finished(flight, j) or d > radius) else d
        for s in range(slots):
            best, jb = INF, -1
            for j in range(n):
                if dist[j] < best:
                    best, jb = dist[j], j
            index[i, s] = jb
            if jb < 0:
                mask[i, s] = 0.0
                for f in range(5):
                    features[i, s, f] = 0.0
                continue
            dist[jb] = INF
            dx, dy = mocap_pos[jb, 0] - xi, mocap_pos[jb, 1] - yi
            wj, vj = flight[jb, HEADING], flight[jb, SPEED]
            dvx = vj * math.cos(wj) - vi * cw
            dvy = vj * math.sin(wj) - vi * sw
            mask[i, s] = 1.0
            features[i, s, 0] = (cw * dx + sw * dy) / radius
            features[i, s, 1] = (cw * dy - sw * dx) / radius
            features[i, s, 2] = (cw * dvx + sw * dvy) / (2.0 * max_speed)
            features[i, s, 3] = (cw * dvy - sw * dvx) / (2.0 * max_speed)
            features[i, s, 4] = best / radius


class SenseParams(NamedTuple):
    """The task constants the observation kernels read."""

    protocol_two: bool
    range_max: float
    max_speed: float
    target_scale: float
    neighbour_scale: float
    neighbour_radius: float


@numba.njit(cache=True)
def settle(mocap_pos, flight, raw_ranges, target, sp, rp, state, neighbours, neighbour_dist,
           target_dist, prev_target_dist, ranges, active, was_active, arrived, kind, terms,
           reward, nn_features, nn_mask, nn_index, with_reward):  # pragma: no cover - compiled
    """Everything after sensing: the state (`observe`), the k-nearest neighbourhood when it has
    slots, the active mask, and (unless at a reset) the reward of eqs. (2)-(5)."""
    observe(mocap_pos, flight, raw_ranges, target, sp.protocol_two, sp.range_max, sp.max_speed,
            sp.target_scale, sp.neighbour_scale, state, neighbours, neighbour_dist, target_dist,
            ranges)
    for i in range(mocap_pos.shape[0]):
        active[i] = not finished(flight, i)
        arrived[i] = flight[i, ARRIVED_FLAG] > 0.5
    if nn_features.shape[1] > 0:
        nearest_neighbours(mocap_pos, flight, sp.neighbour_radius, sp.max_speed, nn_features,
                           nn_mask, nn_index)
    if with_reward:
        rewards.compute(rp, flight[:, SPEED], prev_target_dist, target_dist, neighbour_dist,
                        ranges, was_active, kind, terms, reward)


@numba.njit(cache=True)
def advance_batch(pos_l, quat_l, flight_l, walls_l, targets, running, steer, throttle,
                  max_speed, arrival_radius, uav_radius, active, was_active, target_dist,
                  prev_target_dist, steps, kind, finish_step, collided):  # pragma: no cover
    """`Navigate.advance` for every running flock b of a batch: (B, K) actions; per-flock
    MjData views in typed lists; the other arrays (B, ...)."""
    for b in range(len(pos_l)):
        if not running[b]:
            continue
        was_active[b, :] = active[b, :]
        prev_target_dist[b, :] = target_dist[b, :]
        steps[b, 0] += 1
        fly(pos_l[b], quat_l[b], flight_l[b], steer[b], throttle[b], max_speed, walls_l[b],
            targets[b], arrival_radius, uav_radius, kind[b], steps[b, 0], finish_step[b],
            collided[b])


@numba.njit(cache=True)
def settle_batch(pos_l, flight_l, raw_l, targets, running, sp, rp, state, neighbours,
                 neighbour_dist, target_dist, prev_target_dist, ranges, active, was_active,
                 arrived, kind, terms, reward, nn_features, nn_mask, nn_index
                 ):  # pragma: no cover - compiled
    """`settle` (with the reward) for every running flock b of a batch."""
    for b in range(len(pos_l)):
        if running[b]:
            settle(pos_l[b], flight_l[b], raw_l[b], targets[b], sp, rp, state[b], neighbours[b],
                   neighbour_dist[b], target_dist[b], prev_target_dist[b], ranges[b],
                   active[b], was_active[b], arrived[b], kind[b], terms[b], reward[b],
                   nn_features[b], nn_mask[b], nn_index[b], True)


@numba.njit(cache=True)
def gather_batch(pos_l, flight_l, position, heading, speed):  # pragma: no cover - compiled
    """Copies every flock's (K, 2) positions, (K,) headings and speeds into (B, ...) arrays."""
    for b in range(len(pos_l)):
        for i in range(pos_l[b].shape[0]):
            position[b, i, 0] = pos_l[b][i, 0]
            position[b, i, 1] = pos_l[b][i, 1]
            heading[b, i] = flight_l[b][i, HEADING]
            speed[b, i] = flight_l[b][i, SPEED]
