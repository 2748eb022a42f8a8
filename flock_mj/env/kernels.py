"""Compiled (numba) step kernels, one per stage of a control step, for a flock and for a batch.

    advance   eq. (1) with swept contacts (`FlockPhysics.step`)
    (sense)   MuJoCo's kinematics and rangefinders (`physics.sense_step`; its ray kernel
              `rays.sense_step` is compiled in `flock_mj.env.rays`)
    settle    the state, the neighbourhood, the record and the reward (`Navigate.after_step`)

The single environment calls `advance` and `settle` on its own buffers; the vector environment
calls `step_batch`, the three stages of every running flock in one call per thread, or, where
a flock senses with MuJoCo's sensors, `advance_batch` and `settle_batch`, which run the same
two functions on every running flock's buffers around the sensing. The entry points take the
records of `flock_mj.env.buffers` in their `plain` form, as Python hands them over, and name
them again at once.

The entry points release the GIL (`nogil`), so that other Python threads run while a flock
steps.

The loops run over UAVs inside compiled code; no Python loop runs per UAV per step. Profiling
showed the numpy version of the same logic cost 3-4x the MuJoCo sensing call at K = 7, because
each of its ~100 array operations costs 1-3 µs on small arrays.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flock_mj.env import rays, rewards
from flock_mj.env.buffers import FlightBuffers, FlightParams, SenseParams, named_step
from flock_mj.env.columns import (
    ARRIVED,
    ARRIVED_FLAG,
    CRASHED_FLAG,
    FLYING,
    HEADING,
    HIT_UAV,
    HIT_WALL,
    NEIGHBOUR_FEATURES,
    SPEED,
    STEER,
    THROTTLE,
)
from flock_mj.env.observe import INF, finished, nearest_neighbours, observe, wrap_angle

__all__ = ["NEIGHBOUR_FEATURES", "advance", "advance_batch", "contact", "finished",
           "gather_batch", "settle", "settle_batch", "step_batch", "wrap_angle"]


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


@numba.njit(cache=True, nogil=True)
def advance(flight, controls, walls, target, params):  # pragma: no cover - compiled
    """One control step of eq. (1) for every flying UAV of a flock, stopping each at its first
    contact, and the arrived/crashed flags of the UAVs that finish in it.

    Args:
        flight: `FlightBuffers` (or its `plain` tuple); pos, quat, flight and kind are updated
            in place (kind: FLYING, ARRIVED, HIT_WALL or HIT_UAV for this step).
        controls: (K, 2) clipped steering (rad) and throttle (m/s) per UAV, columns STEER and
            THROTTLE.
        walls: (M, 3) x, y and contact radius (building radius + UAV radius) of the tall
            buildings, metres, sorted by x (`EpisodeGeometry.walls`).
        target: (2,) metres.
        params: `FlightParams` (or its `plain` tuple).
    """
    _advance(FlightBuffers(*flight), controls, walls, target, FlightParams(*params))


@numba.njit(cache=True, inline="always")
def _advance(flight, controls, walls, target, params):  # pragma: no cover - compiled
    """`advance` on the named records."""
    k = flight.pos.shape[0]
    p0 = np.empty((k, 2))  # x, y at the start of the step
    mv = np.zeros((k, 2))  # x, y move of the whole step
    _steer(flight, controls, params.max_speed, p0, mv)
    state = flight.flight
    reach = _reach(walls, params)
    for i in range(k):
        if finished(state, i):
            continue
        best, what = _first_contact(i, p0, mv, state, walls, reach, target, params)
        flight.kind[i] = what
        frac = best if what != FLYING else 1.0
        flight.pos[i, 0] = p0[i, 0] + frac * mv[i, 0]
        flight.pos[i, 1] = p0[i, 1] + frac * mv[i, 1]
        flight.quat[i, 0] = math.cos(state[i, HEADING] / 2.0)
        flight.quat[i, 3] = math.sin(state[i, HEADING] / 2.0)
    for i in range(k):
        if flight.kind[i] == ARRIVED:
            state[i, ARRIVED_FLAG] = 1.0
        elif flight.kind[i] != FLYING:
            state[i, CRASHED_FLAG] = 1.0


@numba.njit(cache=True, inline="always")
def _steer(flight, controls, max_speed, p0, mv):  # pragma: no cover - compiled
    """Eq. (1)'s heading and speed update of every flying UAV; its start point and move."""
    state = flight.flight
    for i in range(flight.pos.shape[0]):
        p0[i, 0] = flight.pos[i, 0]
        p0[i, 1] = flight.pos[i, 1]
        flight.kind[i] = FLYING
        if finished(state, i):
            continue
        w = wrap_angle(state[i, HEADING] + controls[i, STEER])
        v = min(max(state[i, SPEED] + controls[i, THROTTLE], 0.0), max_speed)
        state[i, HEADING] = w
        state[i, SPEED] = v
        mv[i, 0] = v * math.cos(w)
        mv[i, 1] = v * math.sin(w)


_MARGIN = 1.0
"""Metres added to every reach bound below: far more than the rounding of the bound's sums
(about 1e-13 m at city scale), so a skipped contact is one that `contact` returns inf for."""


@numba.njit(cache=True, inline="always")
def _reach(walls, params):  # pragma: no cover - compiled
    """(wall reach, UAV reach) in metres: the farthest apart a UAV and a wall centre, or two
    UAVs, can start a step and still touch within it. A move is at most max_speed long (a
    relative move at most twice that), so `contact`'s own test (distance > radius + move:
    inf) rejects every pair farther apart than these, with `_MARGIN` to spare."""
    widest = 0.0
    for b in range(walls.shape[0]):
        widest = max(widest, walls[b, 2])
    move = params.max_speed + _MARGIN
    return widest + move, 2.0 * params.uav_radius + 2.0 * move


@numba.njit(cache=True, inline="always")
def _first_contact(i, p0, mv, state, walls, reach, target, params
                   ):  # pragma: no cover - compiled
    """(fraction of the step, kind) of UAV i's first contact: a wall, a flying UAV, the
    arrival disc, or none (inf, FLYING). A crash at the same instant wins over an arrival.

    Only the walls whose x lies within `reach[0]` of the UAV's are tested (a binary search in
    the x-sorted walls), and only the UAVs within `reach[1]`: `contact` returns inf for every
    other one, so the first contact is the one a test of every wall and UAV finds, to the bit
    (the earliest fraction is a minimum, whatever order the walls are tested in)."""
    best = INF
    what = FLYING
    x, y = p0[i, 0], p0[i, 1]
    wall_reach, uav_reach = reach
    for b in range(np.searchsorted(walls[:, 0], x - wall_reach), walls.shape[0]):
        if walls[b, 0] > x + wall_reach:
            break
        s = contact(x - walls[b, 0], y - walls[b, 1], mv[i, 0], mv[i, 1], walls[b, 2])
        if s < best:
            best, what = s, HIT_WALL
    far = uav_reach * uav_reach
    for j in range(p0.shape[0]):
        if j == i or finished(state, j):
            continue
        dx, dy = x - p0[j, 0], y - p0[j, 1]
        if dx * dx + dy * dy > far:
            continue
        s = contact(dx, dy, mv[i, 0] - mv[j, 0], mv[i, 1] - mv[j, 1], 2.0 * params.uav_radius)
        if s < best:
            best, what = s, HIT_UAV
    s = contact(x - target[0], y - target[1], mv[i, 0], mv[i, 1], params.arrival_radius)
    if s < best:
        best, what = s, ARRIVED
    return best, what


@numba.njit(cache=True, nogil=True)
def settle(flight, target, buffers, sense_params, reward_params, after_step
           ):  # pragma: no cover - compiled
    """Everything after sensing, for one flock: the state (`observe`), who flies, the
    k-nearest neighbourhood when it has slots and, after a step (not at a reset), the step
    count, finish steps, collisions and the reward of eqs. (2)-(5). Leaves who flies and the
    target distances as the next step's before-values.

    Args (each record also as its `plain` tuple):
        flight: `FlightBuffers` as sensed now (read only).
        target: (2,) metres.
        buffers: `StepBuffers` of this flock, written in place.
        sense_params, reward_params: `SenseParams`, `rewards.RewardParams`.
        after_step: whether a step (eq. (1)) preceded this call.
    """
    _settle(FlightBuffers(*flight), target, named_step(buffers), SenseParams(*sense_params),
            rewards.RewardParams(*reward_params), after_step)


@numba.njit(cache=True, inline="always")
def _settle(flight, target, buffers, sense_params, reward_params, after_step
            ):  # pragma: no cover - compiled
    """`settle` on the named records."""
    sensed, record, scored = buffers.sensed, buffers.record, buffers.scored
    state = flight.flight
    observe(flight, target, sense_params, sensed)
    for i in range(state.shape[0]):
        record.active[i] = not finished(state, i)
        record.arrived[i] = state[i, ARRIVED_FLAG] > 0.5
    if buffers.neighbourhood.features.shape[1] > 0:
        nearest_neighbours(flight, sense_params.neighbour_radius, sense_params.max_speed,
                           buffers.neighbourhood)
    if after_step:
        _record(flight.kind, record)
        rewards.compute(reward_params, flight, sensed, scored)
    scored.was_active[:] = record.active
    scored.prev_target_dist[:] = sensed.target_dist


@numba.njit(cache=True, inline="always")
def _record(kind, record):  # pragma: no cover - compiled
    """Counts the step; sets the finish step and collision of the UAVs that finished in it."""
    record.steps[0] += 1
    for i in range(kind.shape[0]):
        if kind[i] == FLYING:
            continue
        record.finish_step[i] = record.steps[0]
        record.collided[i] = record.collided[i] or kind[i] == HIT_UAV


# ----------------------------------------------------------------------------------------------
# Batches: the same stages over every running flock b of a vector environment
@numba.njit(cache=True, nogil=True)
def advance_batch(flights, controls, walls, targets, running, params
                  ):  # pragma: no cover - compiled
    """`advance` for every running flock b.

    Args:
        flights: typed list of B `FlightBuffers` as `plain` tuples (each flock's
            `FlockPhysics.buffers`).
        controls: (B, K, 2) clipped steering and throttle.
        walls, targets: typed lists of each flock's (M_b, 3) walls, sorted by x as `advance`
            needs them (`EpisodeGeometry.walls`), and (2,) target.
        running: (B,) bool.
        params: `FlightParams` (or its `plain` tuple).
    """
    for b in range(len(flights)):
        if running[b]:
            advance(flights[b], controls[b], walls[b], targets[b], params)


@numba.njit(cache=True, nogil=True)
def settle_batch(flights, targets, buffers, running, sense_params, reward_params
                 ):  # pragma: no cover - compiled
    """`settle` after a step for every running flock b; `buffers` is a typed list of each
    flock's `StepBuffers` (slices of the batch's) as `plain` tuples."""
    for b in range(len(flights)):
        if running[b]:
            settle(flights[b], targets[b], buffers[b], sense_params, reward_params, True)


@numba.njit(cache=True, nogil=True)
def step_batch(flocks, flights, controls, walls, targets, flight_params, ray_arguments,
               timesteps, buffers, sense_params, reward_params):  # pragma: no cover - compiled
    """A whole control step of each flock b in `flocks` ((N,) int64), in one call: `advance`,
    the ray kernel's sensing (`rays.sense_step`, as `FlockPhysics.sense_step` runs it) and
    `settle`, flock after flock (the flocks share nothing, so the order of the stages across
    flocks does not matter). The arguments as for `advance_batch`, `settle_batch` and
    `rays.sense_steps`. The vector environment calls it once per stepping thread when every
    flock senses with the rays. It runs the stages' inlined bodies on records named once per
    flock: called per flock, `settle` took some 0.5 µs more at K = 3 than its inlined body
    (its records passed and named again; a one-off timing)."""
    clock = np.empty(1)
    fp, sp = FlightParams(*flight_params), SenseParams(*sense_params)
    rp = rewards.RewardParams(*reward_params)
    for b in flocks:
        flight, target = FlightBuffers(*flights[b]), targets[b]
        _advance(flight, controls[b], walls[b], target, fp)
        rays.sense_step(ray_arguments[b], timesteps[b], clock)
        _settle(flight, target, named_step(buffers[b]), sp, rp, True)


@numba.njit(cache=True, nogil=True)
def gather_batch(flights, position, heading, speed):  # pragma: no cover - compiled
    """Copies every flock's (K, 2) positions, (K,) headings and speeds into (B, ...) arrays;
    `flights` as for `advance_batch`."""
    for b in range(len(flights)):
        flight = FlightBuffers(*flights[b])
        pos, state = flight.pos, flight.flight
        for i in range(pos.shape[0]):
            position[b, i, 0] = pos[i, 0]
            position[b, i, 1] = pos[i, 1]
            heading[b, i] = state[i, HEADING]
            speed[b, i] = state[i, SPEED]
