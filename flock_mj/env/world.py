"""Procedural city generation: a pure, seeded function from a world config to buildings, start
and target.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numba
import numpy as np

from flock_mj.config import check_int, check_range, normalise
from flock_mj.env.uav import wrap_angles
from flock_mj.errors import WorldError


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The city. Lengths in metres, angles in radians."""

    side: float = 1414.0
    """Side of the square city; 1414 m gives the paper's 2 km^2 (§3.1)."""
    num_buildings: int = 120
    """Buildings per episode; most straight start-target lines meet a tall one
    (tests/test_env_world.py measures the share over 200 seeds)."""
    height_range: tuple[float, float] = (30.0, 200.0)
    """Building heights are U(30, 200) m (§3.1)."""
    radius_range: tuple[float, float] = (10.0, 30.0)
    """Building radii are U(10, 30) m (the paper is silent)."""
    building_gap: float = 10.0
    """Minimum free space between two building walls, so that streets stay passable."""
    edge_margin: float = 100.0
    """Start cluster centre and target keep this far from the city's edge."""
    min_start_target_distance: float = 800.0
    """The target is at least this far from the start cluster's centre."""
    start_spacing: float = 20.0
    """Grid spacing of the start cluster: the reward's ideal neighbour distance (eq. 3)."""
    start_jitter: float = 2.0
    """Uniform jitter of each start position around its grid point."""
    start_clearance: float = 40.0
    """Free space between the start cluster's outermost UAV and any building wall."""
    target_clearance: float = 20.0
    """Free space between the arrival disc and any building wall."""
    heading_noise: float = math.pi / 4
    """Start headings are the bearing to the target plus U(-heading_noise, heading_noise)."""
    initial_speed: float = 5.0
    """Speed of every UAV at departure, m/s: the flock starts in flight (the paper is silent)."""
    max_attempts: int = 50_000
    """Rejection-sampling budget for placing buildings."""
    reserved_flock_size: int = 50
    """The start area kept free of buildings fits a flock this large, so that one seed gives the
    same buildings, start centre and target for every flock size up to it (larger flocks widen
    the free area and so change the city; in a world too small for it, only the flock's own
    cluster is kept free)."""

    def __post_init__(self) -> None:
        normalise(self)  # numpy scalars to Python numbers; the ranges' lengths checked
        name = "WorldConfig"
        check_range(name, "side", self.side, 0.0, low_open=True)
        check_int(name, "num_buildings", self.num_buildings, 0)
        for attr in ("height_range", "radius_range"):
            lo, hi = getattr(self, attr)
            check_range(name, f"{attr}[0]", lo, 0.0, low_open=True)
            check_range(name, f"{attr}[1]", hi, lo)
        for attr in ("building_gap", "edge_margin", "min_start_target_distance", "start_jitter",
                     "start_clearance", "target_clearance", "initial_speed"):
            check_range(name, attr, getattr(self, attr), 0.0)
        check_range(name, "start_spacing", self.start_spacing, 2 * self.start_jitter, low_open=True)
        check_range(name, "heading_noise", self.heading_noise, 0.0, math.pi)
        check_int(name, "max_attempts", self.max_attempts, 1)
        check_int(name, "reserved_flock_size", self.reserved_flock_size, 1)


@dataclasses.dataclass(frozen=True)
class City:
    """One episode's world. Arrays are read-only."""

    buildings: np.ndarray
    """(N, 4) x, y, radius, height in metres."""
    start_positions: np.ndarray
    """(K, 2) metres."""
    start_headings: np.ndarray
    """(K,) radians from the x axis."""
    target: np.ndarray
    """(2,) metres."""
    side: float


def start_offsets(num_uavs: int, spacing: float) -> np.ndarray:
    """(K, 2) offsets of a square grid of `num_uavs` points centred on the origin."""
    return _start_offsets(int(num_uavs), float(spacing)).copy()


def cluster_radius(num_uavs: int, config: WorldConfig) -> float:
    """Radius of the start cluster of `num_uavs` UAVs, jitter included, metres."""
    return _cluster_radius(int(num_uavs), config.start_spacing, config.start_jitter)


@functools.lru_cache(maxsize=256)
def _start_offsets(num_uavs: int, spacing: float) -> np.ndarray:
    """`start_offsets`, computed once per (K, spacing) (read-only: callers copy or add to it)."""
    cols = math.ceil(math.sqrt(num_uavs))
    idx = np.arange(num_uavs)
    grid = np.stack([idx % cols, idx // cols], axis=1).astype(float)
    rows = math.ceil(num_uavs / cols)
    grid -= np.array([(cols - 1) / 2, (rows - 1) / 2])
    grid *= spacing
    grid.setflags(write=False)
    return grid


@functools.lru_cache(maxsize=256)
def _cluster_radius(num_uavs: int, spacing: float, jitter: float) -> float:
    offsets = _start_offsets(num_uavs, spacing)
    return float(np.max(np.hypot(offsets[:, 0], offsets[:, 1]))) + jitter


def generate_city(
    config: WorldConfig,
    num_uavs: int,
    arrival_radius: float,
    random: np.random.RandomState,
) -> City:
    """Draws a city: start centre and target, buildings around them, then the flock's start.

    The city (buildings, start centre, target) is drawn first, with a start area sized for
    `config.reserved_flock_size` UAVs, so that it depends on the seed alone for every
    `num_uavs` up to that size; the flock's jitter and headings are drawn after it.

    Args:
        config: the world's parameters.
        num_uavs: K, the size of the start cluster.
        arrival_radius: radius of the arrival disc kept free of buildings.
        random: the task's random state; every draw comes from it.

    Raises:
        WorldError: if start and target cannot both fit, or the buildings cannot be placed.
    """
    offsets = _start_offsets(num_uavs, config.start_spacing)
    own = cluster_radius(num_uavs, config)
    reserved = max(own, cluster_radius(config.reserved_flock_size, config))
    bounds = _start_bounds(config, reserved)
    if bounds is None:  # the reserved area does not fit this world: keep only the flock's own
        reserved = own
        bounds = _start_bounds(config, reserved)
    if bounds is None:
        raise WorldError(
            f"cannot place start and target: side={config.side} m with edge_margin="
            f"{config.edge_margin} m and a start cluster of radius {own:.1f} m "
            f"(num_uavs={num_uavs}) leaves no start-target pair "
            f"min_start_target_distance={config.min_start_target_distance} m apart; "
            "enlarge side or reduce the margin, cluster or distance"
        )
    lo, hi, t_lo, t_hi = bounds
    start, target = _start_and_target(config, lo, hi, t_lo, t_hi, random)
    keep_out = np.array([[start[0], start[1], reserved + config.start_clearance],
                         [target[0], target[1], arrival_radius + config.target_clearance]])
    buildings = _place_buildings(config, keep_out, random)
    jitter = random.uniform(-config.start_jitter, config.start_jitter, size=(num_uavs, 2))
    positions = start + offsets + jitter
    bearing = math.atan2(target[1] - start[1], target[0] - start[0])
    headings = wrap_angles(
        bearing + random.uniform(-config.heading_noise, config.heading_noise, num_uavs))
    for arr in (buildings, positions, headings, target):
        arr.setflags(write=False)
    return City(buildings, positions, headings, target, config.side)


def _start_bounds(config: WorldConfig, reserved: float
                  ) -> tuple[float, float, float, float] | None:
    """(lo, hi) of the start centre and (lo, hi) of the target per axis, or None if no pair
    min_start_target_distance apart fits."""
    lo, hi = config.edge_margin + reserved, config.side - config.edge_margin - reserved
    t_lo, t_hi = config.edge_margin, config.side - config.edge_margin
    # The farthest two points of the allowed squares are their opposite corners.
    reach = math.hypot(max(hi, t_hi) - min(lo, t_lo), max(hi, t_hi) - min(lo, t_lo))
    if hi <= lo or t_hi <= t_lo or reach < config.min_start_target_distance:
        return None
    return lo, hi, t_lo, t_hi


def _start_and_target(
    config: WorldConfig, lo: float, hi: float, t_lo: float, t_hi: float,
    random: np.random.RandomState,
) -> tuple[np.ndarray, np.ndarray]:
    distance = config.min_start_target_distance
    for _ in range(config.max_attempts):
        start = random.uniform(lo, hi, size=2)
        target = random.uniform(t_lo, t_hi, size=2)
        (sx, sy), (tx, ty) = start.tolist(), target.tolist()
        if not closer_than_py(tx - sx, ty - sy, distance):
            return start, target
    raise WorldError(
        f"no start/target pair at least min_start_target_distance="
        f"{config.min_start_target_distance} m apart found in {config.max_attempts} attempts"
    )


_CANDIDATES_PER_DRAW = 512
"""Building candidates drawn from the random state at a time (x, y, radius, height each)."""


def _place_buildings(
    config: WorldConfig, keep_out: np.ndarray, random: np.random.RandomState
) -> np.ndarray:
    """Rejection-samples buildings; `keep_out` rows are (x, y, radius) discs to keep free.

    Candidates are drawn in blocks and tested in compiled code: every block is drawn whole, so
    the draws consumed depend on the seed alone. Python rejection sampling cost 4.3 ms a city;
    the compiled test of every pair with hypot 70-150 µs; `accept_candidates` tests only
    nearby pairs, with squared distances that decide exactly as hypot does, in a few µs.
    """
    n = config.num_buildings
    out = np.zeros((n, 4))
    placed, tried = 0, 0
    side, (r_lo, r_hi), (h_lo, h_hi) = config.side, config.radius_range, config.height_range
    while placed < n and tried < config.max_attempts:
        m = min(_CANDIDATES_PER_DRAW, config.max_attempts - tried)
        xy = random.uniform(0.0, side, size=(m, 2))
        radii = random.uniform(r_lo, r_hi, size=m)
        heights = random.uniform(h_lo, h_hi, size=m)
        placed = accept_candidates(xy, radii, heights, keep_out, config.building_gap, out,
                                   placed)
        tried += m
    if placed < n:
        raise WorldError(
            f"placed only {placed} of num_buildings={n} buildings (radius_range="
            f"{config.radius_range}, building_gap={config.building_gap} m) in a {config.side} m "
            f"square within max_attempts={config.max_attempts}; reduce num_buildings or radii"
        )
    return out


_CLEAR_LOW, _CLEAR_HIGH = 1.0 - 1e-9, 1.0 + 1e-9
"""A squared distance this far below or above the squared limit decides `hypot(dx, dy) < limit`
without computing hypot (the roundings of both sides are ~1e-16 relative); in between,
`closer_than` computes hypot itself, so every decision is exactly the one hypot gives."""


def closer_than_py(dx: float, dy: float, limit: float) -> bool:
    """`closer_than` for Python floats: exactly `np.hypot(dx, dy) < limit` (limit >= 0)."""
    s = dx * dx + dy * dy
    square = limit * limit
    if s < square * _CLEAR_LOW:
        return True
    if s > square * _CLEAR_HIGH:
        return False
    return bool(np.hypot(dx, dy) < limit)


@numba.njit(cache=True, inline="always")
def closer_than(dx, dy, limit):  # pragma: no cover - compiled
    """Exactly `math.hypot(dx, dy) < limit` (limit >= 0), mostly without the hypot call."""
    s = dx * dx + dy * dy
    square = limit * limit
    if s < square * _CLEAR_LOW:
        return True
    if s > square * _CLEAR_HIGH:
        return False
    return math.hypot(dx, dy) < limit


_GRID_CELLS = 64
"""Most cells per axis of `accept_candidates`'s grid (cells wider than the largest limit
otherwise)."""


@numba.njit(cache=True)
def accept_candidates(xy, radii, heights, keep_out, gap, out,
                      placed):  # pragma: no cover - compiled
    """Appends to `out` each candidate (x, y, radius, height) clear of the keep-out discs and
    of the buildings placed so far (walls at least `gap` apart: a conflict is
    `hypot(dx, dy) < r_j + r + gap`); returns the new count.

    A candidate is tested only against the buildings in its own and the eight surrounding
    cells of a grid whose cells are wider than any pair's limit: the others are farther than
    their limit, so every decision is the one a test against all the buildings gives.
    """
    n = xy.shape[0]
    if n == 0 or placed == out.shape[0]:
        return placed
    r_max, x_lo, x_hi, y_lo, y_hi = 0.0, xy[0, 0], xy[0, 0], xy[0, 1], xy[0, 1]
    for c in range(n):
        r_max = max(r_max, radii[c])
        x_lo, x_hi = min(x_lo, xy[c, 0]), max(x_hi, xy[c, 0])
        y_lo, y_hi = min(y_lo, xy[c, 1]), max(y_hi, xy[c, 1])
    for j in range(placed):
        r_max = max(r_max, out[j, 2])
        x_lo, x_hi = min(x_lo, out[j, 0]), max(x_hi, out[j, 0])
        y_lo, y_hi = min(y_lo, out[j, 1]), max(y_hi, out[j, 1])
    # Cells a millionth wider than the largest limit: two points closer than a limit are never
    # two cells apart, whatever the rounding of their cell indices.
    cell = (2.0 * r_max + gap) * (1.0 + 1e-6)
    cell = max(cell, (x_hi - x_lo) / _GRID_CELLS, (y_hi - y_lo) / _GRID_CELLS, 1e-300)
    nx = int((x_hi - x_lo) / cell) + 1
    ny = int((y_hi - y_lo) / cell) + 1
    head = np.full(nx * ny, -1, np.int64)
    after = np.empty(out.shape[0], np.int64)
    for j in range(placed):
        g = int((out[j, 0] - x_lo) / cell) * ny + int((out[j, 1] - y_lo) / cell)
        after[j], head[g] = head[g], j
    for c in range(n):
        if placed == out.shape[0]:
            break
        x, y, r = xy[c, 0], xy[c, 1], radii[c]
        ok = True
        for j in range(keep_out.shape[0]):
            if closer_than(keep_out[j, 0] - x, keep_out[j, 1] - y, keep_out[j, 2] + r):
                ok = False
                break
        cx, cy = int((x - x_lo) / cell), int((y - y_lo) / cell)
        for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
            if not ok:
                break
            for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
                j = head[gx * ny + gy]
                while ok and j >= 0:
                    if closer_than(out[j, 0] - x, out[j, 1] - y, out[j, 2] + r + gap):
                        ok = False
                    j = after[j]
        if ok:
            out[placed, 0], out[placed, 1], out[placed, 2] = x, y, r
            out[placed, 3] = heights[c]
            g = cx * ny + cy
            after[placed], head[g] = head[g], placed
            placed += 1
    return placed
