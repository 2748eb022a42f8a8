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
from flock_mj.errors import ActionError, FlockError
from flock_mj.safety.barrier import BarrierFilter, Decision

UAV = UavConfig()
RADIUS = 100.0


def assert_same(got: Decision, want: Decision) -> None:
    for name, a, b in zip(Decision.__annotations__, got, want, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)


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
    cap = BarrierFilter(None, UAV).speed_cap(RADIUS)  # the slots' cap: 9.35 m/s
    speeds = [0.0, 0.5, 1.0, 4.0, 9.0, 10.0, cap - 1.0, cap - 0.5, cap, cap - 0.5 + 1e-9]
    speed = rng.choice(speeds, k) * (rng.random(k) < 0.7) \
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
    infeasible, modified = [0] * len(filters), [0] * len(filters)
    for trial in range(150):
        k = int(rng.choice([1, 2, 5, 12]))
        obs = made_up(rng, k, n=int(rng.choice([0, 1, 6])) if trial % 5 else 6)
        nominal = rng.uniform(-1.5, 1.5, (k, 2)) * scale
        for i, shield in enumerate(filters):
            want = shield.filter_reference(obs, nominal)
            assert_same(shield.decide(obs, nominal), want)
            infeasible[i] += int(want.infeasible.sum())
            modified[i] += int(want.modified.sum())
    # Every filter reached both the fallback and the choice.
    assert min(infeasible) > 0 and min(modified) > 0, (infeasible, modified)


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


@pytest.mark.parametrize("source", ["neighbours", "position"])
def test_bad_input_is_refused_by_both_statements(source: str) -> None:
    shield = BarrierFilter(None, UAV, neighbour_source=source, neighbour_radius=RADIUS)
    obs = made_up(np.random.default_rng(2), 5, 6)
    obs["active"][:] = 1.0
    obs["neighbour_mask"][:] = 1.0
    good = np.zeros((5, 2))
    for decide in (shield.decide, shield.filter_reference):
        decide(obs, good)
        with pytest.raises(ActionError, match=r"shape \(8, 2\); allowed: \(5, 2\)"):
            decide(obs, np.zeros((8, 2)))
        with pytest.raises(ActionError, match=r"non-finite values \[nan\] at \(uav, column\)"):
            decide(obs, np.where(np.arange(10).reshape(5, 2) == 3, np.nan, 0.0))
        for key, index in (("speed", (2,)), ("ranges", (1, 4))):
            bad = {**obs, key: obs[key].copy()}
            bad[key][index] = np.inf
            with pytest.raises(FlockError, match=f"observation '{key}' has non-finite"):
                decide(bad, good)
        bad = {**obs, "ranges": obs["ranges"][:, :7]}
        with pytest.raises(FlockError, match=r"'ranges' has shape \(5, 7\); allowed: \(5, 9\)"):
            decide(bad, good)
        key = "neighbours" if source == "neighbours" else "position"
        bad = {**obs, key: obs[key].copy()}
        bad[key][3, 0] = np.nan
        with pytest.raises(FlockError, match=f"non-finite flockmates: .*'{key}'.* \\[\\(3"):
            decide(bad, good)
