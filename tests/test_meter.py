"""`BatchMeter`'s compiled step against the metrics' numpy definitions, on random flights."""

from __future__ import annotations

import numpy as np
import pytest

from flock_mj.evaluation import metrics
from flock_mj.evaluation.meter import BatchMeter


def _flight(rng: np.random.Generator, b: int, k: int, steps: int) -> list[dict[str, np.ndarray]]:
    """Observations of `b` flocks: random walks whose UAVs drop out one by one; flock 0 keeps
    one UAV only, flock 1 spreads far enough to split its proximity graph."""
    position = rng.uniform(0, 60, (b, k, 2))
    position[1] *= 4.0
    heading = rng.uniform(-np.pi, np.pi, (b, k))
    speed = rng.uniform(0, 10, (b, k))
    active = np.ones((b, k), np.float32)
    active[0, 1:] = 0
    out = []
    for _ in range(steps):
        out.append({"position": position.copy(), "heading": heading.copy(),
                    "speed": speed.copy(), "active": active.copy()})
        position = position + rng.normal(0, 3, (b, k, 2))
        heading = np.angle(np.exp(1j * (heading + rng.normal(0, 1.5, (b, k)))))
        speed = np.clip(speed + rng.normal(0, 1, (b, k)), 0, 10)
        active[rng.random((b, k)) < 0.04] = 0
    return out


def _reference(flight: list[dict[str, np.ndarray]], radius: float) -> dict[str, np.ndarray]:
    """Each sum the meter keeps, from the whole flight at once with numpy."""
    active = np.array([o["active"] for o in flight]) > 0.5  # (T, B, K)
    position = np.array([o["position"] for o in flight])
    heading = np.array([o["heading"] for o in flight])
    speed = np.array([o["speed"] for o in flight])
    multi = active.sum(axis=2) >= 2
    nn = np.where(active, metrics.nearest_neighbour_distances(position, active), 0.0)
    steer = np.angle(np.exp(1j * np.diff(heading, axis=0)))  # steer[t]: the step into t + 1
    flew = active[:-1]  # flying before the step compared
    both = flew[1:] & flew[:-1]
    return {
        "nn_sum": np.where(multi[..., None], nn, 0.0).sum(axis=(0, 2)),
        "nn_count": np.where(multi[..., None], active, False).sum(axis=(0, 2)),
        "multi": multi.sum(axis=0),
        "connected": (metrics.connected(position, active, radius) & multi).sum(axis=0),
        "steer": np.where(both, np.abs(np.diff(steer, axis=0)), 0.0).sum(axis=(0, 2)),
        "steer_count": both.sum(axis=(0, 2)),
        "speed": np.where(flew, np.abs(np.diff(speed, axis=0)), 0.0).sum(axis=(0, 2)),
        "speed_count": flew.sum(axis=(0, 2)),
    }


@pytest.mark.parametrize(("num_uavs", "radius"), [(2, 50.0), (6, 50.0), (9, 25.0)])
def test_the_compiled_sums_are_the_numpy_definitions(num_uavs: int, radius: float) -> None:
    b, steps = 5, 40
    flight = _flight(np.random.default_rng(num_uavs), b, num_uavs, steps)
    meter = BatchMeter(b, num_uavs, radius)
    for o in flight:
        meter.observe(o, np.ones(b, bool))
    ref = _reference(flight, radius)
    np.testing.assert_allclose(meter.nn_sum, ref["nn_sum"], rtol=1e-12)
    np.testing.assert_allclose(meter.smooth[:, 0], ref["steer"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(meter.smooth[:, 2], ref["speed"], rtol=1e-12, atol=1e-12)
    for name, got in (("nn_count", meter.nn_count), ("multi", meter.multi),
                      ("connected", meter.connected), ("steer_count", meter.smooth[:, 1]),
                      ("speed_count", meter.smooth[:, 3])):
        np.testing.assert_array_equal(got, ref[name], name)
    assert meter.multi[0] == 0  # the lone UAV: no neighbour metrics
    assert 0 < meter.connected.sum() < meter.multi.sum()  # joined and split graphs both met


def test_a_flock_is_measured_alike_in_any_batch() -> None:
    """Flock 2's sums alone (B = 1, as the single path measures) and among others, stepped on
    some steps only, are the same bits."""
    flight = _flight(np.random.default_rng(7), 4, 5, 30)
    alone, batch = BatchMeter(1, 5, 50.0), BatchMeter(4, 5, 50.0)
    rows = np.random.default_rng(8).random((30, 4)) < 0.7
    rows[:, 2] = True
    for o, r in zip(flight, rows, strict=True):
        alone.observe({key: value[2:3] for key, value in o.items()}, np.ones(1, bool))
        batch.observe(o, r)
    for name in ("nn_sum", "nn_count", "multi", "connected", "smooth"):
        np.testing.assert_array_equal(getattr(alone, name)[0], getattr(batch, name)[2], name)


def test_a_nan_position_reads_as_nan_as_in_numpy() -> None:
    """A UAV beside a NaN neighbour has a NaN nearest distance, as numpy's min gives."""
    flight = _flight(np.random.default_rng(3), 3, 4, 2)
    flight[1]["position"][2, 1] = np.nan
    meter = BatchMeter(3, 4, 50.0)
    for o in flight:
        meter.observe(o, np.ones(3, bool))
    ref = _reference(flight, 50.0)
    assert np.isnan(meter.nn_sum[2]) and np.isnan(ref["nn_sum"][2])
    np.testing.assert_allclose(meter.nn_sum[:2], ref["nn_sum"][:2], rtol=1e-12)
