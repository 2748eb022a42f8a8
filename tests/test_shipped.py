"""Regression guard: the shipped policies still fly their held-out cities."""

from __future__ import annotations

import pytest

import flock_mj
from flock_mj.evaluation.rollout import run_episode
from flock_mj.evaluation.runner import EVAL_SEED_START

SEEDS = range(EVAL_SEED_START, EVAL_SEED_START + 8)


@pytest.mark.parametrize(("name", "protocol", "minimum"), [("protocol1", "I", 7),
                                                          ("protocol2", "II", 6)])
def test_shipped_policy_succeeds_on_fixed_held_out_seeds(name, protocol, minimum):
    policy = flock_mj.load_policy(name)
    assert policy.task_config.protocol == protocol and policy.task_config.num_uavs == 3
    wins = 0
    for seed in SEEDS:
        env = flock_mj.load("navigate", {"num_uavs": 3, "protocol": protocol, "random": seed})
        result, _ = run_episode(env, policy, seed=seed)
        wins += result.success
    # 200-episode evaluation: 97.5% (I) and 94% (II) at K = 3; these 8 seeds are its first 8.
    assert wins >= minimum, f"{name}: {wins}/8 successes"
