"""Evaluation metrics against hand-built cases."""

from __future__ import annotations

import numpy as np
import pytest

from flock_mj.evaluation import metrics


def test_cohesion_graph_connected_and_split():
    line = np.array([[0.0, 0.0], [40.0, 0.0], [80.0, 0.0], [120.0, 30.0]])  # 40, 40, 50 m hops
    assert metrics.is_connected(line, 50.0)
    assert not metrics.is_connected(line, 45.0)  # the last hop (50 m) breaks
    two_groups = np.array([[0.0, 0.0], [10.0, 0.0], [500.0, 0.0], [510.0, 0.0]])
    assert not metrics.is_connected(two_groups, 50.0)
    assert metrics.is_connected(two_groups, 490.0)
    assert metrics.is_connected(np.zeros((1, 2)), 1.0)
    # Connectivity through a chain, not only to the first node.
    chain = np.array([[0.0, 0.0], [200.0, 0.0], [100.0, 0.0], [150.0, 0.0], [50.0, 0.0]])
    assert metrics.is_connected(chain, 50.0)


def test_nearest_neighbour_distances_ignore_finished_uavs():
    pos = np.array([[0.0, 0.0], [3.0, 4.0], [100.0, 0.0]])
    nn = metrics.nearest_neighbour_distances(pos, np.array([True, True, True]))
    np.testing.assert_allclose(nn, [5.0, 5.0, np.hypot(97.0, 4.0)])
    nn = metrics.nearest_neighbour_distances(pos, np.array([True, False, True]))
    np.testing.assert_allclose(nn, [100.0, 5.0, 100.0])


@pytest.mark.parametrize(("k", "n", "lo", "hi"), [(95, 100, 0.8882, 0.9785),
                                                  (0, 10, 0.0, 0.2775), (10, 10, 0.7225, 1.0)])
def test_wilson_interval_matches_tables(k, n, lo, hi):
    got = metrics.wilson_interval(k, n)
    assert got == pytest.approx((lo, hi), abs=1e-3)


def test_nearest_neighbour_distances_of_a_whole_episode_equal_each_step_alone():
    rng = np.random.default_rng(5)
    pos = rng.uniform(0.0, 100.0, size=(6, 4, 2))
    active = rng.random((6, 4)) > 0.3
    batched = metrics.nearest_neighbour_distances(pos, active)
    assert batched.shape == (6, 4)
    for t in range(6):
        for i in range(4):
            others = [np.linalg.norm(pos[t, i] - pos[t, j]) for j in range(4)
                      if j != i and active[t, j]]
            assert batched[t, i] == pytest.approx(min(others) if others else np.inf)


def test_wilson_interval_widens_with_confidence_and_knows_nothing_of_no_trials():
    assert metrics.wilson_interval(0, 0) == (0.0, 1.0)
    lo95, hi95 = metrics.wilson_interval(30, 40)
    lo99, hi99 = metrics.wilson_interval(30, 40, confidence=0.99)
    assert lo99 < lo95 < 0.75 < hi95 < hi99
    # the closed form, z = 2.5758 for 99%
    z, p, n = 2.5758293, 0.75, 40
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    assert (lo99, hi99) == pytest.approx((centre - half, centre + half), abs=1e-6)


def test_connected_of_many_flocks_equals_scipy_components_of_each_active_subset() -> None:
    from scipy.sparse.csgraph import connected_components

    rng = np.random.default_rng(0)
    positions = rng.uniform(0.0, 110.0, (300, 9, 2))
    active = rng.random((300, 9)) < 0.7
    got = metrics.connected(positions, active, 50.0)
    expected = []
    for p, a in zip(positions, active, strict=True):
        q = p[a]
        near = np.hypot(*(q[:, None, :] - q[None, :, :]).transpose(2, 0, 1)) <= 50.0
        expected.append(len(q) < 2 or connected_components(near, directed=False)[0] == 1)
    assert got.tolist() == expected
    assert 30 < sum(expected) < 270  # both outcomes are exercised
