"""The compiled building certificate (`safety.certificate.certified`) decides as its numpy
reference does, for the default fan and a fan wider than pi (whose intervals wrap)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flock_mj.env.uav import UavConfig
from flock_mj.safety import certificate
from flock_mj.safety.barrier import BarrierFilter


def _cases(geometry: certificate.Geometry, k: int, seed: int
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Readings with hits at every distance and misses, directions over the fan, lengths from
    0 to beyond the longest commit."""
    rng = np.random.default_rng(seed)
    rays = len(geometry.angles)
    ranges = rng.uniform(0.0, 1.3 * geometry.max_range, (k, rays))
    ranges[rng.random((k, rays)) < 0.1] = -1.0  # below 0: clipped to a wall at 0 m
    close = rng.random((k, rays)) < 0.1
    ranges[close] = rng.uniform(0.0, 15.0, int(close.sum()))  # walls close by
    spread = float(np.ptp(geometry.angles)) / 2 + 0.3
    directions = rng.uniform(-spread, spread, (k, 9))
    directions[:, :3] = rng.choice(geometry.angles, (k, 3))  # along a ray, as candidates often are
    lengths = rng.uniform(0.0, 60.0, (k, 6))
    lengths[:, 0] = 0.0
    return ranges, directions, lengths


@pytest.mark.parametrize("fov", [math.pi, 1.5 * math.pi])
def test_compiled_certificate_decides_as_the_reference(fov: float) -> None:
    uav = UavConfig(rangefinder_fov=fov)
    geometry = BarrierFilter(None, uav).certificate_geometry
    assert geometry.fan_wraps == (fov > math.pi)
    ranges, directions, lengths = _cases(geometry, 3000, seed=int(fov * 100))
    got = certificate.certified(ranges, directions, lengths, geometry)
    want, need, room = certificate.certified_reference(ranges, directions, lengths, geometry)
    assert want.any() and not want.all()  # both outcomes occur
    differ = got != want
    # The only arithmetic that can round differently is arcsin/arccos (numpy's and libm's):
    # a decision may flip only where a needed and an available half-width tie to ~1e-15 rad.
    tie = (np.abs(need[:, None, :, :] - room[:, :, None, :]) < 1e-12).any(axis=3)
    assert not (differ & ~tie).any(), f"{int(differ.sum())} decisions differ off a tie"
    assert differ.sum() <= 1e-4 * differ.size


def test_half_width_matches_the_vectorised_capsule() -> None:
    rng = np.random.default_rng(3)
    s = np.concatenate([rng.uniform(0.0, 80.0, 2000), [0.0, 5.0, 10.0, 10.5]])
    length = np.concatenate([rng.uniform(0.0, 60.0, 2000), [3.0, 0.0, 20.0, 0.0]])
    want = certificate.capsule_half_width(s, length, 10.5)
    got = np.array([certificate.half_width(a, b, 10.5) for a, b in zip(s, length, strict=True)])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)
    assert (want == -1.0).any() and (want == math.pi).any()
