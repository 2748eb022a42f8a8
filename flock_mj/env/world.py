"""Procedural city generation: a pure, seeded function from a world config to buildings, start
and target.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from flock_mj.config import check_int, check_range
from flock_mj.errors import WorldError


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The city. Lengths in metres, angles in radians."""

    side: float = 1414.0
    """Side of the square city; 1414 m gives the paper's 2 km^2 (§3.1)."""
    num_buildings: int = 120
    """Buildings per episode: 74% of straight start-target lines meet a tall one (300 seeds)."""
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

    def __post_init__(self) -> None:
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
    cols = math.ceil(math.sqrt(num_uavs))
    idx = np.arange(num_uavs)
    grid = np.stack([idx % cols, idx // cols], axis=1).astype(float)
    rows = math.ceil(num_uavs / cols)
    grid -= np.array([(cols - 1) / 2, (rows - 1) / 2])
    return grid * spacing


def generate_city(
    config: WorldConfig,
    num_uavs: int,
    arrival_radius: float,
    random: np.random.RandomState,
) -> City:
    """Draws a city: start cluster, target, then non-overlapping buildings around them.

    Args:
        config: the world's parameters.
        num_uavs: K, the size of the start cluster.
        arrival_radius: radius of the arrival disc kept free of buildings.
        random: the task's random state; every draw comes from it.

    Raises:
        WorldError: if start and target cannot both fit, or the buildings cannot be placed.
    """
    offsets = start_offsets(num_uavs, config.start_spacing)
    cluster_radius = float(np.max(np.hypot(offsets[:, 0], offsets[:, 1]))) + config.start_jitter
    lo, hi = config.edge_margin + cluster_radius, config.side - config.edge_margin - cluster_radius
    t_lo, t_hi = config.edge_margin, config.side - config.edge_margin
    # The farthest two points of the allowed squares are their opposite corners.
    reach = math.hypot(max(hi, t_hi) - min(lo, t_lo), max(hi, t_hi) - min(lo, t_lo))
    if hi <= lo or t_hi <= t_lo or reach < config.min_start_target_distance:
        raise WorldError(
            f"cannot place start and target: side={config.side} m with edge_margin="
            f"{config.edge_margin} m and a start cluster of radius {cluster_radius:.1f} m "
            f"(num_uavs={num_uavs}) allows start-target distances up to {max(reach, 0.0):.0f} m, "
            f"but min_start_target_distance={config.min_start_target_distance} m; "
            "enlarge side or reduce the margin, cluster or distance"
        )
    start, target = _start_and_target(config, lo, hi, t_lo, t_hi, random)
    jitter = random.uniform(-config.start_jitter, config.start_jitter, size=(num_uavs, 2))
    positions = start + offsets + jitter
    bearing = math.atan2(target[1] - start[1], target[0] - start[0])
    headings = bearing + random.uniform(-config.heading_noise, config.heading_noise, num_uavs)
    keep_out = np.array([[start[0], start[1], cluster_radius + config.start_clearance],
                         [target[0], target[1], arrival_radius + config.target_clearance]])
    buildings = _place_buildings(config, keep_out, random)
    for arr in (buildings, positions, headings, target):
        arr.setflags(write=False)
    return City(buildings, positions, headings, target, config.side)


def _start_and_target(
    config: WorldConfig, lo: float, hi: float, t_lo: float, t_hi: float,
    random: np.random.RandomState,
) -> tuple[np.ndarray, np.ndarray]:
    for _ in range(config.max_attempts):
        start = random.uniform(lo, hi, size=2)
        target = random.uniform(t_lo, t_hi, size=2)
        if np.hypot(*(target - start)) >= config.min_start_target_distance:
            return start, target
    raise WorldError(
        f"no start/target pair at least min_start_target_distance="
        f"{config.min_start_target_distance} m apart found in {config.max_attempts} attempts"
    )


def _place_buildings(
    config: WorldConfig, keep_out: np.ndarray, random: np.random.RandomState
) -> np.ndarray:
    """Rejection-samples buildings; `keep_out` rows are (x, y, radius) discs to keep free."""
    n = config.num_buildings
    out = np.zeros((n, 4))
    placed = 0
    r_lo, r_hi = config.radius_range
    h_lo, h_hi = config.height_range
    for _ in range(config.max_attempts):
        if placed == n:
            break
        x, y = random.uniform(0.0, config.side, size=2)
        r = random.uniform(r_lo, r_hi)
        h = random.uniform(h_lo, h_hi)
        dk = np.hypot(keep_out[:, 0] - x, keep_out[:, 1] - y)
        if np.any(dk < keep_out[:, 2] + r):
            continue
        if placed:
            db = np.hypot(out[:placed, 0] - x, out[:placed, 1] - y)
            if np.any(db < out[:placed, 2] + r + config.building_gap):
                continue
        out[placed] = (x, y, r, h)
        placed += 1
    if placed < n:
        raise WorldError(
            f"placed only {placed} of num_buildings={n} buildings (radius_range="
            f"{config.radius_range}, building_gap={config.building_gap} m) in a {config.side} m "
            f"square within max_attempts={config.max_attempts}; reduce num_buildings or radii"
        )
    return out
