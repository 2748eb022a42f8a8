"""The step's pruned searches against tests of every pair: the first contact (walls found by x in
the sorted walls, UAVs within reach) and the Protocol slots (a square root only where a UAV could
be nearer)."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from env_helpers import make, teleport

from flock_mj.env import kernels
from flock_mj.env.buffers import FlightBuffers, SenseBuffers
from flock_mj.env.columns import ARRIVED, FLYING, HEADING, HIT_UAV, HIT_WALL, SPEED
from flock_mj.env.observe import observe
from flock_mj.env.physics import EpisodeGeometry
from flock_mj.env.suite import FlockEnvironment


def _first_contacts(start: np.ndarray, heading: np.ndarray, speed: np.ndarray,
                    walls: np.ndarray, target: np.ndarray, uav_radius: float,
                    arrival_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(K,) kinds and (K, 2) end points of one step of UAVs that all fly, testing every wall and
    every UAV (`kernels.contact` on each pair, the moves from math.cos and math.sin)."""
    k = len(start)
    move = np.array([[v * math.cos(w), v * math.sin(w)]
                     for w, v in zip(heading, speed, strict=True)])
    kinds, ends = np.full(k, FLYING), start.copy()
    for i in range(k):
        best, kind = math.inf, FLYING
        for x, y, r in walls:
            s = kernels.contact(start[i, 0] - x, start[i, 1] - y, *move[i], r)
            if s < best:
                best, kind = s, HIT_WALL
        for j in range(k):
            if j != i:
                s = kernels.contact(*(start[i] - start[j]), *(move[i] - move[j]),
                                    2.0 * uav_radius)
                if s < best:
                    best, kind = s, HIT_UAV
        s = kernels.contact(*(start[i] - target), *move[i], arrival_radius)
        if s < best:
            best, kind = s, ARRIVED
        kinds[i] = kind
        ends[i] = start[i] + (best if kind != FLYING else 1.0) * move[i]
    return kinds, ends


def _scene(env: FlockEnvironment, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Start points (K, 2) and headings (K,) at the edge of what one step at up to 10 m/s can
    reach, where a search that prunes too much would miss a contact: in each group of four
    UAVs, two 0-11 m off the wall of a tall building (the widest one half of the time), near
    its x axis and headed at its centre, and two on a head-on course 12-23 m apart (a closing
    speed of up to 20 m/s), all outside every tall building."""
    k = env.physics.num_uavs
    tall = env.physics.tall_buildings()
    widest = int(np.argmax(tall[:, 2]))

    def outside(p: np.ndarray) -> bool:
        return bool(np.all(np.hypot(*(tall[:, :2] - p).T) >= tall[:, 2] + 1.05))

    positions: list[np.ndarray] = []
    headings: list[float] = []
    while len(positions) < k:
        if len(positions) % 4 < 2:
            x, y, r, _ = tall[widest if rng.random() < 0.5 else rng.integers(len(tall))]
            phi = rng.choice([0.0, math.pi]) + rng.uniform(-0.2, 0.2)
            p = np.array([x, y]) + (r + 1.05 + rng.uniform(0.0, 11.0)) * np.array(
                [math.cos(phi), math.sin(phi)])
            if outside(p):
                positions.append(p)
                headings.append(phi + math.pi + rng.uniform(-0.05, 0.05))
            continue
        phi = rng.uniform(-math.pi, math.pi)
        p = positions[0] + rng.uniform(30.0, 60.0, 2)
        q = p + rng.uniform(12.0, 23.0) * np.array([math.cos(phi), math.sin(phi)])
        if outside(p) and outside(q):
            positions += [p, q][:k - len(positions)]
            headings += [phi, phi + math.pi][:k - len(headings)]
    return np.array(positions), np.array(headings)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_first_contact_equals_a_test_of_every_wall_and_uav(seed: int) -> None:
    env = make("navigate", seed, num_uavs=8)
    physics = env.physics
    rng = np.random.default_rng(seed)
    counts = dict.fromkeys((FLYING, HIT_WALL, HIT_UAV), 0)
    for _ in range(25):
        env.reset()
        walls = physics.episode.walls
        assert (np.diff(walls[:, 0]) >= 0.0).all()  # the kernel's search needs x order
        positions, headings = _scene(env, rng)
        teleport(env, positions, headings, rng.uniform(8.0, 10.0, 8))
        start = physics.uav_positions()
        controls = np.column_stack([rng.uniform(-0.05, 0.05, 8), rng.uniform(0.0, 1.0, 8)])
        kernels.advance(physics.kernel_buffers, controls, walls, physics.episode.target,
                        physics.kernel_params)
        kinds, ends = _first_contacts(start, physics.buffers.flight[:, HEADING],
                                      physics.buffers.flight[:, SPEED], walls,
                                      physics.episode.target, physics.uav_config.radius,
                                      physics.layout.arrival_radius)
        np.testing.assert_array_equal(physics.buffers.kind, kinds)
        # The kinds are exact; the end points carry the reference's moves, from Python's
        # math.cos and math.sin, which need not round as the compiled ones do (a few 1e-15 m
        # on a 10 m move), so they compare to 1e-9 m: a missed contact moves a UAV metres.
        np.testing.assert_allclose(physics.uav_positions(), ends, rtol=0.0, atol=1e-9)
        for kind in counts:
            counts[kind] += int((kinds == kind).sum())
    assert min(counts.values()) >= 10, counts  # every outcome was exercised


def _tied_layout() -> np.ndarray:
    """Three UAVs: UAV 0 at the origin, UAV 1 37 m straight ahead of it and UAV 2 to its right,
    nearer in squared distance than UAV 1 (by one unit in the last place of 37^2) but at the same
    distance, 37 m, once the root is rounded (float64, the kernel's arithmetic)."""
    square1 = 37.0 * 37.0
    y = -math.sqrt(square1 - 36.0 * 36.0)
    for _ in range(400):  # walk y a float at a time until 36^2 + y^2 rounds just below 37^2
        square = 36.0 * 36.0 + y * y
        if square < square1 and math.sqrt(square) == 37.0:
            return np.array([[0.0, 0.0], [37.0, 0.0], [36.0, y]])
        y = float(np.nextafter(y, 0.0 if square >= square1 else -np.inf))
    raise AssertionError("no tied layout found")


@pytest.mark.parametrize("protocol_two", [False, True])
def test_protocol_slot_ties_go_to_the_lower_index(protocol_two: bool) -> None:
    """UAVs 1 and 2 lie on UAV 0's right at one rounded distance; UAV 2's squared distance is
    the smaller. The slot keeps UAV 1, the first at the least distance, as comparing every
    root does."""
    layout = _tied_layout()
    k = len(layout)
    pos = np.column_stack([layout, np.full(k, 100.0)])
    flight = np.zeros((k, 4))  # heading 0: +y is left, -y right
    buffers = FlightBuffers(pos, np.zeros((k, 4)), flight, np.zeros(k, np.int8),
                            np.full((k, 9), -1.0))
    env = make("navigate_open", 0, num_uavs=k, protocol="II" if protocol_two else "I")
    sensed = SenseBuffers(np.zeros((k, 17), np.float32), np.zeros((k, 2), np.int64),
                          np.zeros((k, 2)), np.zeros(k), np.zeros((k, 9)))
    observe(buffers, np.array([900.0, 900.0]), env.task.sense_params, sensed)
    slot = 0 if protocol_two else 1  # Protocol II: the nearest; I: the nearest on the right
    assert sensed.neighbours[0, slot] == 1
    assert sensed.neighbour_dist[0, slot] == 37.0


def test_a_physics_pickled_with_walls_in_slot_order_comes_back_sorted() -> None:
    """A physics pickled before the walls were kept sorted by x holds them in slot order; the
    unpickled one sorts them, so that the kernel's search finds every wall."""
    physics = make("navigate", 4, num_uavs=3).physics
    episode = physics.episode
    assert len(episode.walls) > 2
    physics.episode = EpisodeGeometry.frozen(episode.buildings.copy(), episode.tall.copy(),
                                             episode.walls[::-1].copy(), episode.target.copy())
    clone = pickle.loads(pickle.dumps(physics))
    np.testing.assert_array_equal(clone.episode.walls, episode.walls)
    assert not clone.episode.walls.flags.writeable
