"""The optional safety layer: it changes actions only near walls or flockmates, away from them."""

from __future__ import annotations

import numpy as np
import pytest

import flock_mj
from flock_mj.baselines.safety import SafetyConfig, SafetyLayer
from flock_mj.env.uav import UavConfig
from flock_mj.policy_api import NO_TASK

UAV = UavConfig()


class Rows:
    """A per-UAV, stateless policy from a function of the observation."""

    per_uav, stateful, task_kwargs = True, False, NO_TASK

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, obs):
        return self.fn(obs)


_zero = Rows(lambda obs: np.zeros((obs["ranges"].shape[0], 2)))


def _obs(ranges, neighbours=None, mask=None):
    ranges = np.asarray(ranges, float)
    obs = {"ranges": ranges, "speed": np.full(len(ranges), 5.0)}
    if neighbours is not None:
        obs["neighbours"], obs["neighbour_mask"] = np.asarray(neighbours), np.asarray(mask)
    return obs


def test_no_danger_leaves_the_policy_alone() -> None:
    layer = SafetyLayer(Rows(lambda o: np.full((2, 2), 0.3)), UAV)
    np.testing.assert_array_equal(layer(_obs(np.full((2, 9), 100.0))), np.full((2, 2), 0.3))


def test_turns_away_from_a_wall_and_brakes_before_it() -> None:
    layer = SafetyLayer(_zero, UAV)
    right_wall = np.full(9, 100.0)
    right_wall[:2] = 8.0  # rays at -90 and -67.5 deg (the right) hit at 8 m
    left_wall = right_wall[::-1].copy()
    ahead = np.full(9, 100.0)
    ahead[4] = 5.0
    ahead[:4] = 30.0  # the right is more open than the left
    action = layer(_obs(np.stack([right_wall, left_wall, ahead])))
    assert action[0, 0] > 0 and action[1, 0] < 0  # left, away from the right wall; and back
    assert action[2, 0] < 0  # dead ahead: toward the freer right
    assert action[2, 1] == -UAV.max_throttle and action[0, 1] == 0.0  # brakes only when ahead
    assert np.all(np.abs(action[:, 0]) <= UAV.max_steer)


def test_turns_away_from_a_close_flockmate() -> None:
    layer = SafetyLayer(_zero, UAV, SafetyConfig(uav_distance=8.0))
    feats = np.zeros((1, 2, 5))
    feats[0, 0] = (0.02, 0.03, 0, 0, 0.036)  # 3.6 m away on the left (radius 100 m)
    action = layer(_obs(np.full((1, 9), 100.0), feats, np.array([[1.0, 0.0]])))
    assert action[0, 0] < 0


def test_batches_and_keeps_state_like_the_policy_it_wraps() -> None:
    """It reads each UAV's own rows only, so it is per-UAV exactly when the wrapped policy is,
    and stateful exactly when that one is; it flies in the wrapped policy's task."""
    swarm = flock_mj.load_policy("swarm_v1_safe")
    assert swarm.per_uav and not swarm.stateful
    assert swarm.task_kwargs == swarm.policy.task_kwargs
    around_random = SafetyLayer(flock_mj.load_policy("random"), UAV)
    assert not around_random.per_uav and around_random.stateful
    around_classic = SafetyLayer(flock_mj.load_policy("classic"), UAV)
    assert not around_classic.per_uav and not around_classic.stateful
    assert around_classic.task_kwargs == {}


def test_bad_config_is_rejected() -> None:
    with pytest.raises(flock_mj.ConfigError, match=r"safe_distance = -1\.0"):
        SafetyConfig(safe_distance=-1.0)
