"""The barrier filter's choice, compiled: for every UAV, the closest candidate action that keeps
the pair barrier, the building certificate and the speed cap (`barrier.BarrierFilter.filter`).

`candidates` and `decide` compute, per UAV and candidate, exactly the quantities of the
filter's numpy statement (`BarrierFilter.filter_reference`, kept as the definition the tests
compare with): the same operations in the same order, without fast-math, so the actions agree
bit for bit. The candidates' cosines and sines are the one exception: they come from numpy
(`np.cos` / `np.sin` on the same (K, C) array as the reference's), whose SIMD loops may round
differently from libm's. The inputs are finite (`BarrierFilter.inputs` and
`flockmates` refuse the rest): Python's `min` and `max` here and numpy's `np.min` and
`np.maximum` treat NaN differently.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flock_mj.safety import certificate

_TINY = 1e-12
"""`barrier.closest_points`' threshold for a zero-length segment or parallel pair."""


@numba.njit(cache=True, nogil=True, error_model="numpy")
def braking(v: float, max_throttle: float) -> float:
    """`barrier.braking_distance` of one speed."""
    v = max(v, 0.0)
    n = np.floor(v / max_throttle)
    return (n + 1.0) * v - max_throttle * n * (n + 1.0) / 2.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _clip(x: float, low: float, high: float) -> float:
    return min(max(x, low), high)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def candidates(nominal: np.ndarray, max_steer: float, max_throttle: float,
               steer_offsets: np.ndarray, steer_values: np.ndarray, throttle_values: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`BarrierFilter.candidate_grid` and `candidates` at once: (K, S) steering angles, (K, T)
    throttles, and the (K, C) steering and throttle of every pair, steering-major, with braking
    straight last. `steer_offsets` are max_steer times the nominal offsets, `steer_values` and
    `throttle_values` the limits times the fixed fractions."""
    k_uavs = nominal.shape[0]
    n_off, n_fixed, n_thr = steer_offsets.shape[0], steer_values.shape[0], throttle_values.shape[0]
    n_steer, n_throttle = 1 + n_off + n_fixed, 1 + n_thr
    n_cand = n_steer * n_throttle + 1
    steers = np.empty((k_uavs, n_steer))
    throttles = np.empty((k_uavs, n_throttle))
    steer = np.empty((k_uavs, n_cand))
    throttle = np.empty((k_uavs, n_cand))
    for k in range(k_uavs):
        s0 = _clip(nominal[k, 0], -max_steer, max_steer)
        steers[k, 0] = s0
        for i in range(n_off):
            steers[k, 1 + i] = _clip(s0 + steer_offsets[i], -max_steer, max_steer)
        for i in range(n_fixed):
            steers[k, 1 + n_off + i] = steer_values[i]
        throttles[k, 0] = _clip(nominal[k, 1], -max_throttle, max_throttle)
        for i in range(n_thr):
            throttles[k, 1 + i] = throttle_values[i]
        for s in range(n_steer):
            for t in range(n_throttle):
                steer[k, s * n_throttle + t] = steers[k, s]
                throttle[k, s * n_throttle + t] = throttles[k, t]
        steer[k, n_cand - 1] = 0.0
        throttle[k, n_cand - 1] = -max_throttle
    return steers, throttles, steer, throttle


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _separating_line(own_len: float, px: float, py: float, vx: float, vy: float,
                     max_throttle: float) -> tuple[float, float, float]:
    """`BarrierFilter.separating_lines` for one pair: the unit normal (nx, ny) toward the
    flockmate at (px, py) flying at (vx, vy), and the line's offset."""
    mate_speed = math.hypot(vx, vy)
    mate_len = braking(max(mate_speed - max_throttle, 0.0), max_throttle)
    inv = max(mate_speed, _TINY)
    d1x, d1y = own_len, 0.0
    d2x, d2y = vx / inv * mate_len, vy / inv * mate_len
    # `closest_points` of [0, d1] and [p, p + d2].
    rx, ry = 0.0 - px, 0.0 - py
    a = d1x * d1x + d1y * d1y
    e = d2x * d2x + d2y * d2y
    f = d2x * rx + d2y * ry
    c = d1x * rx + d1y * ry
    b = d1x * d2x + d1y * d2y
    denom = a * e - b * b
    safe_a = a if a > _TINY else 1.0
    safe_e = e if e > _TINY else 1.0
    if denom > _TINY * max(a * e, _TINY):
        general = _clip((b * f - c * e) / (denom if denom > 0 else 1.0), 0.0, 1.0)
    else:
        general = 0.0
    s = general if a > _TINY else 0.0
    if a > _TINY and e <= _TINY:
        s = _clip(-c / safe_a, 0.0, 1.0)
    t = (b * s + f) / safe_e if e > _TINY else 0.0
    if t < 0.0 and a > _TINY:
        s = _clip(-c / safe_a, 0.0, 1.0)
    if t > 1.0 and a > _TINY:
        s = _clip((b - c) / safe_a, 0.0, 1.0)
    t = _clip(t, 0.0, 1.0)
    cax, cay = 0.0 + s * d1x, 0.0 + s * d1y
    cbx, cby = px + t * d2x, py + t * d2y
    gx, gy = cbx - cax, cby - cay
    dist = math.hypot(gx, gy)
    if dist > _TINY:
        norm = max(dist, _TINY)
        nx, ny = gx / norm, gy / norm
    else:
        norm = max(math.hypot(px, py), _TINY)
        nx, ny = px / norm, py / norm
    return nx, ny, nx * (0.5 * (cax + cbx)) + ny * (0.5 * (cay + cby))


@numba.njit(cache=True, nogil=True, error_model="numpy")
def decide(nominal: np.ndarray, active: np.ndarray, speed: np.ndarray, ranges: np.ndarray,
           position: np.ndarray, velocity: np.ndarray, mask: np.ndarray,
           steers: np.ndarray, throttles: np.ndarray, steer: np.ndarray, throttle: np.ndarray,
           cos_steer: np.ndarray, sin_steer: np.ndarray, max_steer: float,
           max_throttle: float, max_speed: float, half_gap: float, eps: float, cap: float,
           check_buildings: bool, angles: np.ndarray, rings: np.ndarray, rho: float,
           clearance: float, max_range: float, fan_wraps: bool
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The filtered (K, 2) actions, the UAVs whose action changed and those with no feasible
    candidate. Flockmates are (K, N, 2) positions and velocities and a (K, N) mask, in each
    UAV's frame; `half_gap` is half the pairs' gap 2 r + m_u, `eps` the slack allowed."""
    k_uavs, n_cand = steer.shape
    n_throttle = throttles.shape[1]
    n_slots = mask.shape[1]
    backup = n_cand - 1
    action = nominal.copy()
    modified = np.zeros(k_uavs, dtype=np.bool_)
    infeasible = np.zeros(k_uavs, dtype=np.bool_)
    # Each throttle's new speed and committed length, shared by the candidates that use it
    # (all but braking straight) and the certificate.
    grid_speed = np.empty(throttles.shape)
    grid_length = np.empty(throttles.shape)
    for k in range(k_uavs):
        for t in range(n_throttle):
            grid_speed[k, t] = _clip(speed[k] + throttles[k, t], 0.0, max_speed)
            grid_length[k, t] = braking(grid_speed[k, t], max_throttle)
    if check_buildings:
        clear = certificate.certified_loop(ranges, steers, grid_length, angles, rings, rho,
                                           clearance, max_range, fan_wraps)
    else:
        clear = np.ones((k_uavs, steers.shape[1], n_throttle), dtype=np.bool_)
    normal_x = np.empty(n_slots)
    normal_y = np.empty(n_slots)
    offset = np.empty(n_slots)
    for k in range(k_uavs):
        own_len = braking(max(speed[k] - max_throttle, 0.0), max_throttle)
        n_mates = 0
        for n in range(n_slots):
            if mask[k, n]:
                nx, ny, off = _separating_line(
                    own_len, position[k, n, 0], position[k, n, 1], velocity[k, n, 0],
                    velocity[k, n, 1], max_throttle)
                normal_x[n_mates], normal_y[n_mates], offset[n_mates] = nx, ny, off
                n_mates += 1
        best, best_cost, feasible = 0, np.inf, False
        fallback, fallback_slack = 0, -np.inf
        for c in range(n_cand):
            if c == backup:
                new_speed = _clip(speed[k] + throttle[k, c], 0.0, max_speed)
                length = braking(new_speed, max_throttle)
            else:
                new_speed = grid_speed[k, c % n_throttle]
                length = grid_length[k, c % n_throttle]
            end_x, end_y = length * cos_steer[k, c], length * sin_steer[k, c]
            slack = np.inf
            for m in range(n_mates):
                reach = max(end_x * normal_x[m] + end_y * normal_y[m], 0.0)
                slack = min(slack, offset[m] - half_gap - reach)
            if c == backup:
                allowed = True
            else:
                allowed = (new_speed <= cap + eps
                           and clear[k, c // n_throttle, c % n_throttle])
            if slack >= -eps and allowed:
                ds = (steer[k, c] - steer[k, 0]) / max_steer
                dt = (throttle[k, c] - throttle[k, 0]) / max_throttle
                cost = ds * ds + dt * dt
                if not feasible or cost < best_cost:
                    best, best_cost, feasible = c, cost, True
            candidate_slack = slack if allowed else -np.inf
            if c == 0 or candidate_slack > fallback_slack:
                fallback, fallback_slack = c, candidate_slack
        stuck = not feasible
        choice = fallback if stuck else best
        if active[k]:
            infeasible[k] = stuck
            if choice != 0:
                modified[k] = True
                action[k, 0] = steer[k, choice]
                action[k, 1] = throttle[k, choice]
    return action, modified, infeasible
