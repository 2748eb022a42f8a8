"""The compiled barrier filter (`safety.barrier_kernel`, behind `BarrierFilter.filter`) makes the
same decisions, bit for bit, as the filter's numpy statement (`BarrierFilter.filter_reference`):
on flights through cities at K = 3-50, and on made-up observations that reach every branch
(barriers already broken, flockmates on top of each other or parallel, zero speeds, empty and
inactive slots, readings out of range, nominal actions beyond the limits)."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from flock_mj.env import suite
from flock_mj.env.uav import UavConfig
from flock_mj.safety.barrier import BarrierFilter, Decision

UAV = UavConfig()
RADIUS = 100.0


def assert_same(got: Decision, want: Decision) -> None:
    for name in Decision._fields:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)


def flight(k: int, seed: int, steps: int) -> Iterator[tuple[dict[str, np.ndarray], np.ndarray]]:
    """Observations of a flock flying random actions through the filter, with those actions."""
    env = suite.load("navigate", {"random": seed, "num_uavs": k, "num_neighbours": 6,
                                  "neighbour_radius": RADIUS})
    shield = BarrierFilter(None, UAV, neighbour_radius=RADIUS)
    rng = np.random.default_rng(seed)
    scale = np.array([UAV.max_steer, UAV.max_throttle])
    ts = env.reset()
    for _ in range(steps):
        obs = {key: np.array(value) for key, value in ts.observation.items()}
        nominal = rng.uniform(-1.2, 1.2, (k, 2)) * scale
        yield obs, nominal
        ts = env.step(shield.filter(obs, nominal))
        if ts.last():
            ts = env.reset()


FILTERS: dict[str, dict[str, Any]] = {
    "slots": {"neighbour_radius": RADIUS},
    "positions": {"neighbour_source": "position"},
    "no buildings": {"neighbour_radius": RADIUS, "check_buildings": False},
}


@pytest.mark.parametrize("k", [3, 20, 50])
def test_the_compiled_filter_decides_as_the_reference_in_flight(k: int) -> None:
    filters = {name: BarrierFilter(None, UAV, **kw) for name, kw in FILTERS.items()}
    modified = dict.fromkeys(filters, 0)
    for obs, nominal in flight(k, seed=k, steps=40):
        for name, shield in filters.items():
            want = shield.filter_reference(obs, nominal)
            assert_same(shield.decide(obs, nominal), want)
            modified[name] += int(want.modified.sum())
    assert all(modified.values()), modified  # the filter did act on every source


def made_up(rng: np.random.Generator, k: int, n: int) -> dict[str, np.ndarray]:
    """Neighbour slots and positions crowded enough to break the barrier, with degenerate
    pairs: a flockmate on top of the UAV, at rest, or flying parallel to it."""
    speed = rng.choice([0.0, 0.5, 1.0, 4.0, 9.0, 10.0], k) * (rng.random(k) < 0.7) \
        + rng.uniform(0, 10, k) * (rng.random(k) >= 0.7)
    rel = rng.uniform(-60.0, 60.0, (k, n, 2))
    rel[rng.random((k, n)) < 0.1] = 0.0  # on top of the UAV
    vel = rng.uniform(-10.0, 10.0, (k, n, 2))
    vel[rng.random((k, n)) < 0.15] = 0.0  # at rest
    parallel = rng.random((k, n)) < 0.15
    vel[parallel, 0], vel[parallel, 1] = speed[np.nonzero(parallel)[0]], 0.0
    feats = np.concatenate([rel / RADIUS, (vel - np.stack([speed, np.zeros(k)], 1)[:, None])
                            / (2 * UAV.max_speed), np.hypot(*rel.transpose(2, 0, 1))[..., None]
                            / RADIUS], axis=2)
    ranges = rng.uniform(0.0, 100.0, (k, UAV.num_rangefinders))
    ranges[rng.random(ranges.shape) < 0.4] = 100.0
    ranges[rng.random(ranges.shape) < 0.05] = -1.0
    ranges[rng.random(ranges.shape) < 0.05] = 130.0
    return {
        "speed": speed, "active": (rng.random(k) < 0.85).astype(float),
        "ranges": ranges, "neighbours": feats,
        "neighbour_mask": (rng.random((k, n)) < 0.8).astype(float),
        "position": rng.uniform(-40.0, 40.0, (k, 2)), "heading": rng.uniform(-math.pi, math.pi, k),
    }


@pytest.mark.parametrize("fov", [math.pi, 1.5 * math.pi])
def test_the_compiled_filter_decides_as_the_reference_on_made_up_flocks(fov: float) -> None:
    uav = UavConfig(rangefinder_fov=fov)
    filters = [BarrierFilter(None, uav, **kw) for kw in FILTERS.values()]
    rng = np.random.default_rng(int(fov * 10))
    scale = np.array([uav.max_steer, uav.max_throttle])
    infeasible = modified = 0
    for trial in range(150):
        k = int(rng.choice([1, 2, 5, 12]))
        obs = made_up(rng, k, n=int(rng.choice([0, 1, 6])) if trial % 5 else 6)
        nominal = rng.uniform(-1.5, 1.5, (k, 2)) * scale
        for shield in filters:
            want = shield.filter_reference(obs, nominal)
            assert_same(shield.decide(obs, nominal), want)
            infeasible += int(want.infeasible.sum())
            modified += int(want.modified.sum())
    assert infeasible > 0 and modified > 0  # both the fallback and the choice were reached


def test_filter_counts_what_it_decided() -> None:
    shield = BarrierFilter(None, UAV, neighbour_radius=RADIUS)
    rng = np.random.default_rng(5)
    obs = made_up(rng, 12, 6)
    nominal = rng.uniform(-1, 1, (12, 2)) * np.array([UAV.max_steer, UAV.max_throttle])
    want = shield.filter_reference(obs, nominal)
    np.testing.assert_array_equal(shield.filter(obs, nominal), want.action)
    np.testing.assert_array_equal(shield.last_modified, want.modified)
    np.testing.assert_array_equal(shield.last_infeasible, want.infeasible)
    assert shield.interventions == int(want.modified.sum()) > 0
    assert shield.infeasible == int(want.infeasible.sum())
