"""The barrier filter's building certificate: which committed segments the rangefinders prove
clear of every building (a cylinder of radius >= rho), for all UAVs and candidates at once.

Ring by ring (s_i, s_i+1] around the UAV: the directions in which the segment's
(rho + delta)-neighbourhood reaches past s_i must all lie in directions in which some ray's
free part comes within rho of radius s_i+1 (both sets only shrink as s grows). The derivation
is in docs/safety_filter.md.

`certified` is a compiled loop (numba, no fast-math) that computes, per UAV, the quantities of
`certified_reference` that its decisions need (each ring's side half-width once, and only the
rings some length reaches), with the same operations; `certified_reference`, the vectorised
numpy statement of the same test, is kept as the definition the tests compare it with. The
only arithmetic beyond comparisons and min/max is the capsules' arcsin/arccos, which numpy and
libm may round differently in the last bit: the two agree wherever a needed and an available
half-width are not within such rounding of each other (tests/test_certificate.py).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np


class Geometry(NamedTuple):
    """The fan of rays and the rings the certificate is checked on (radians, metres)."""

    angles: np.ndarray
    """(R,) ray angles in the UAV's frame."""
    rings: np.ndarray
    """(G + 1,) ring radii s_0 < s_1 < ... from rho + delta out past the longest commit."""
    rho: float
    """The smallest building radius assumed."""
    clearance: float
    """delta = r + m_b: how far a committed segment stays from every wall."""
    max_range: float
    """The rangefinders' range: readings are clipped to it."""
    fan_wraps: bool
    """The fan spans more than pi, so the rays' intervals are also tried 2 pi away."""


def certified(ranges: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
              geometry: Geometry) -> np.ndarray:
    """(K, S, T) bool: no building can come within delta of the segment from the UAV along each
    of the (K, S) `directions` (own frame, rad) with each of the (K, T) `lengths`, given the
    (K, R) rangefinder readings."""
    g = geometry
    return certified_loop(np.ascontiguousarray(ranges, dtype=np.float64),
                          np.ascontiguousarray(directions, dtype=np.float64),
                          np.ascontiguousarray(lengths, dtype=np.float64),
                          np.ascontiguousarray(g.angles, dtype=np.float64),
                          np.ascontiguousarray(g.rings, dtype=np.float64),
                          float(g.rho), float(g.clearance), float(g.max_range), bool(g.fan_wraps))


@numba.njit(cache=True, nogil=True)
def half_width(s: float, length: float, radius: float) -> float:
    """`capsule_half_width` for one circle and segment (compiled)."""
    return _half_width(s, length, radius, math.asin(min(radius / s, 1.0)) if s > 0.0 else 0.0)


@numba.njit(cache=True, nogil=True)
def _half_width(s: float, length: float, radius: float, side: float) -> float:
    """`half_width` given `side`, asin(min(radius / s, 1)): the half-width while the circle
    meets the capsule's sides, which depends on s alone (so each ring's is computed once)."""
    if s < radius:
        return math.pi
    if s * s - radius * radius <= length * length:
        return side
    if s <= length + radius and length > 0.0:
        cos_cap = (s * s + length * length - radius * radius) / (2.0 * s * length)
        return math.acos(min(max(cos_cap, -1.0), 1.0))
    return -1.0


@numba.njit(cache=True, nogil=True)
def certified_loop(ranges: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
                   angles: np.ndarray, rings: np.ndarray, rho: float, clearance: float,
                   max_range: float, fan_wraps: bool) -> np.ndarray:
    """`certified` on C-contiguous float64 arrays and `Geometry`'s fields, compiled (also
    called from inside `barrier_kernel.decide`)."""
    k_uavs, n_dir = directions.shape
    n_len = lengths.shape[1]
    n_rays = angles.shape[0]
    n_rings = rings.shape[0] - 1
    copies = 3 if fan_wraps else 1
    width = copies * n_rays
    rho_out = rho + clearance
    out = np.empty((k_uavs, n_dir, n_len), dtype=np.bool_)
    left = np.empty((n_rings, width))
    right = np.empty((n_rings, width))
    need = np.empty((n_len, n_rings))
    ok = np.empty(n_len, dtype=np.bool_)
    # The sides' half-widths, ring by ring (available at the outer radius, needed at the inner).
    side_hi = np.empty(n_rings)
    side_lo = np.empty(n_rings)
    for g in range(n_rings):  # (a ring at radius 0 is inside every capsule: pi, unused)
        side_hi[g] = math.asin(min(rho / rings[g + 1], 1.0)) if rings[g + 1] > 0.0 else 0.0
        side_lo[g] = math.asin(min(rho_out / rings[g], 1.0)) if rings[g] > 0.0 else 0.0
    for k in range(k_uavs):
        # Needed: each segment's (rho + delta)-capsule's half-width at each ring's inner radius.
        # Only the first `used` rings need anything (the rest are -1 for every length), so
        # the rays' half-widths and the covered room are computed for those alone.
        used = 0
        for t in range(n_len):
            length = lengths[k, t]
            for g in range(n_rings):
                s_lo = rings[g]
                if s_lo < length + rho_out and length > 0.0:
                    need[t, g] = _half_width(s_lo, length, rho_out, side_lo[g])
                    used = max(used, g + 1)
                else:
                    need[t, g] = -1.0
        # Available: the rays' rho-capsules' half-widths at each ring's outer radius.
        for g in range(used):
            s_hi = rings[g + 1]
            for r in range(n_rays):
                free = min(max(ranges[k, r], 0.0), max_range)
                half = _half_width(s_hi, free, rho, side_hi[g])
                for c in range(copies):
                    j = c * n_rays + r
                    centre = angles[r] + (c - 1) * 2.0 * math.pi if fan_wraps else angles[r]
                    if half >= 0.0:
                        left[g, j] = centre - half
                        right[g, j] = centre + half
                    else:
                        left[g, j] = np.inf
                        right[g, j] = -np.inf
        for d in range(n_dir):
            phi = directions[k, d]
            # Ring by ring outward, while some length is still certified and needs the ring:
            # the widest covered interval around phi (sweeps in ray order, right then left)
            # against each needed half-width.
            for t in range(n_len):
                ok[t] = True
            alive = n_len
            for g in range(used):
                needed = False
                for t in range(n_len):
                    if ok[t] and need[t, g] >= 0.0:
                        needed = True
                        break
                if not needed:
                    continue
                up = phi
                for j in range(width):
                    if left[g, j] <= up:
                        up = max(up, right[g, j])
                down = phi
                for j in range(width - 1, -1, -1):
                    if right[g, j] >= down:
                        down = min(down, left[g, j])
                room = min(up - phi, phi - down)
                for t in range(n_len):
                    n = need[t, g]
                    if ok[t] and not (n < 0.0 or n <= room):
                        ok[t] = False
                        alive -= 1
                if alive == 0:
                    break
            for t in range(n_len):
                out[k, d, t] = ok[t]
    return out


def certified_reference(ranges: np.ndarray, directions: np.ndarray, lengths: np.ndarray,
                        geometry: Geometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`certified` in vectorised numpy: ((K, S, T) bool, (K, T, G) needed half-widths,
    (K, S, G) covered room), the last two for comparing where the two round differently."""
    g = geometry
    rho_out = g.rho + g.clearance
    s_lo, s_hi = g.rings[:-1], g.rings[1:]  # (G,)
    free = np.clip(ranges, 0.0, g.max_range)
    # Available: (K, G, R) half-widths of the rays' rho-capsules at radius s_hi.
    half = capsule_half_width(s_hi[None, :, None], free[:, None, :], g.rho)
    centre = np.broadcast_to(g.angles, half.shape)
    if g.fan_wraps:
        half = np.concatenate([half, half, half], axis=2)
        centre = np.concatenate([centre - 2 * math.pi, centre, centre + 2 * math.pi], axis=2)
    present = half >= 0.0
    left = np.where(present, centre - half, np.inf)
    right = np.where(present, centre + half, -np.inf)
    # The widest interval around each direction that the rays cover, (K, S, G): sweeps in
    # the rays' angle order from phi, right then left. Each step extends a covered stretch
    # by an interval that touches it, so [down, up] is covered; an interval that would join
    # only through a later one is missed, which only under-reports (safe).
    phi = directions[:, :, None]
    up = np.broadcast_to(phi, (*directions.shape, len(s_hi))).copy()
    down = up.copy()
    left, right = left[:, None], right[:, None]  # (K, 1, G, R)
    for j in range(left.shape[3]):
        up = np.where(left[..., j] <= up, np.maximum(up, right[..., j]), up)
    for j in range(left.shape[3] - 1, -1, -1):
        down = np.where(right[..., j] >= down, np.minimum(down, left[..., j]), down)
    room = np.minimum(up - phi, phi - down)  # 0 where phi itself is not covered
    # Needed: (K, T, G) half-widths of each segment's (rho + delta)-capsule at radius s_lo.
    need = capsule_half_width(s_lo[None, None, :], lengths[..., None], rho_out)
    need = np.where((s_lo[None, None, :] < lengths[..., None] + rho_out)
                    & (lengths[..., None] > 0.0), need, -1.0)
    ok = (need[:, None, :, :] < 0.0) | (need[:, None, :, :] <= room[:, :, None, :])
    return ok.all(axis=3), need, room


def capsule_half_width(s: np.ndarray, length: np.ndarray, radius: float) -> np.ndarray:
    """Half the angle, seen from a segment's start, of the circle of radius s that lies within
    `radius` of the segment [0, length] (its axis at angle 0): pi for s < radius, pi / 2 at
    s = radius (the limit from above), -1 where none of it does.

    The capsule's radial function falls with the angle, so this is where it equals s: on the
    sides while sqrt(s^2 - radius^2) <= length, else on the end cap (law of cosines).
    """
    s, length = np.broadcast_arrays(np.asarray(s, float), np.asarray(length, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        side = np.arcsin(np.minimum(radius / s, 1.0))
        cos_cap = (s * s + length * length - radius * radius) / (2.0 * s * length)
        cap = np.arccos(np.clip(cos_cap, -1.0, 1.0))
    on_side = s * s - radius * radius <= length * length
    out = np.where(on_side, side, np.where((s <= length + radius) & (length > 0.0), cap, -1.0))
    return np.where(s < radius, math.pi, out)
