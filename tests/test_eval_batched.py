"""Batched evaluation through the vector environment equals the single-environment path,
episode for episode."""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest

import flock_mj
from flock_mj.evaluation.batched import run_episodes
from flock_mj.evaluation.rollout import run_episode


def _same(a, b) -> None:
    da, db = dataclasses.asdict(a), dataclasses.asdict(b)
    for key in da:
        va, vb = da[key], db[key]
        if isinstance(va, float) and math.isnan(va):
            assert math.isnan(vb), key
        else:
            assert va == vb, (key, va, vb)


@pytest.mark.parametrize(("name", "task", "num_envs"), [
    ("protocol1", {"num_uavs": 5}, 3), ("greedy", {"num_uavs": 3}, 4),
    ("random", {"num_uavs": 3}, 2), ("classic", {"num_uavs": 4}, 3),
    ("swarm_v1_safe", {"num_uavs": 6}, 3),
    # K >= 8: numpy sums 8 or more terms pairwise, so the masked per-flock sums of the batched
    # meter must take the same order for one flock and for many.
    ("greedy", {"num_uavs": 20}, 3), ("swarm", {"num_uavs": 12}, 2)])
def test_batched_results_equal_single_environment_runs(name, task, num_envs) -> None:
    loaded = flock_mj.load_policy(name)
    task = {**loaded.task_kwargs, **task}
    seeds = [1_000_000 + i for i in range(7)]
    got = run_episodes(loaded, "navigate", task, seeds, num_envs=num_envs)
    for seed, result in zip(seeds, got, strict=True):
        env = flock_mj.load("navigate", {**task, "random": seed})
        expected, _ = run_episode(env, copy.deepcopy(loaded), seed=seed)
        _same(result, expected)


def test_a_kept_vector_env_gives_the_same_results_whatever_ran_before() -> None:
    """run_chunk keeps its vector environment between jobs; a job's results do not depend on
    the jobs before it (other cities, another policy) nor on the order."""
    from flock_mj.evaluation import jobs

    task = {**flock_mj.load_policy("protocol1").task_kwargs, "num_uavs": 4}
    a = ("protocol1", "navigate", task, [1_000_100 + i for i in range(5)])
    b = ("greedy", "navigate", task, [1_000_200 + i for i in range(5)])
    jobs.release_environments()
    first = jobs.run_chunk(a)
    assert jobs.kept_environments() == 1
    jobs.run_chunk(b)
    assert jobs.kept_environments() == 1  # the same task: one environment, used again
    again = jobs.run_chunk(a)
    assert again == first
    fresh = [dataclasses.asdict(run_episode(flock_mj.load("navigate", {**task, "random": s}),
                                            flock_mj.load_policy("protocol1"), seed=s)[0])
             for s in a[3]]
    assert again == fresh
