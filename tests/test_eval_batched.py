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
    ("swarm_v1_safe", {"num_uavs": 6}, 3)])
def test_batched_results_equal_single_environment_runs(name, task, num_envs) -> None:
    loaded = flock_mj.load_policy(name)
    task = {**loaded.task_kwargs, **task}
    seeds = [1_000_000 + i for i in range(7)]
    got = run_episodes(loaded, "navigate", task, seeds, num_envs=num_envs)
    for seed, result in zip(seeds, got, strict=True):
        env = flock_mj.load("navigate", {**task, "random": seed})
        expected, _ = run_episode(env, copy.deepcopy(loaded), seed=seed)
        _same(result, expected)
