"""Evaluation through the vector environment: many episodes at once, one policy call per step
over every flock, with results identical, episode for episode, to `rollout.run_episode`."""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import dm_env
import numpy as np

from flock_mj.env.vector import FlockVectorEnv
from flock_mj.evaluation.meter import BatchMeter, EpisodeResult
from flock_mj.policy_api import Observation, Policy

BatchPolicy = Callable[[Observation], np.ndarray]
"""policy(batched observation (B, K, ...)) -> (B, K, 2) actions."""
FlockPolicy = Callable[[Observation, np.ndarray], np.ndarray]
"""policy(batched observation (B, K, ...), indices of the flocks to act for (N,)) -> (N, K, 2)
actions of those flocks."""


def batched(policy: Policy) -> BatchPolicy:
    """A batch policy from a per-flock one, as its declared capabilities allow
    (`policy_api.Policy`): a `per_uav` policy (learned actors, an exported graph, the safety
    layer around them) takes every UAV of every flock in one call; the others, which read
    flock-wide keys such as the target, are called flock by flock."""
    if policy.per_uav:
        def rows(obs: Observation) -> np.ndarray:
            b, k = obs["state"].shape[:2]
            flat = {key: value.reshape(b * k, *value.shape[2:]) for key, value in obs.items()
                    if value.shape[:2] == (b, k)}
            return np.asarray(policy(flat)).reshape(b, k, 2)
        return rows

    def flocks(obs: Observation) -> np.ndarray:
        b = obs["state"].shape[0]
        return np.stack([policy({key: value[i] for key, value in obs.items()})
                         for i in range(b)])
    return flocks


def run_episodes(policy: Policy, task_name: str, task: Mapping[str, Any], seeds: Sequence[int],
                 num_envs: int = 32, threads: int = 1, venv: FlockVectorEnv | None = None
                 ) -> list[EpisodeResult]:
    """One episode per seed, each in the city `load(task_name, {**task, "random": seed})` draws.

    A `stateful` policy (the random controller) flies every episode from a fresh copy of
    `policy` as given, each flock calling its own copy, so that an episode's result does not
    depend on the episodes before it; any other is shared (see `batched` for how it is called).
    The metrics of all flocks are taken together (`meter.BatchMeter`).

    Args:
        policy: any policy.
        seeds: city seeds; results come back in this order.
        num_envs: flocks stepped together.
        threads: stepping threads of the vector environment.
        venv: a vector environment of `task_name` and `task` to run in (any seed, any history:
            each flock restarts in its episode's city), left open; None: a new one of
            min(num_envs, len(seeds)) flocks, closed at the end.
    """
    seeds = [int(s) for s in seeds]
    own = venv is None
    if venv is None:
        venv = FlockVectorEnv(task_name, max(1, min(num_envs, len(seeds))),
                              {**task, "random": seeds[0] if seeds else 0}, threads=threads)
    n = venv.num_envs
    config = venv.config
    meter = BatchMeter(n, config.num_uavs, config.reward.too_far)
    running = np.zeros(n, bool)
    owners = [-1] * n
    policies: list[Policy] = [policy] * n
    results: dict[int, EpisodeResult] = {}
    queue = list(enumerate(seeds))

    def start(b: int) -> None:
        running[b] = bool(queue)
        if not queue:
            return
        owners[b], seed = queue.pop(0)
        venv.restart(b, seed)
        meter.start(b)
        if policy.stateful:
            policies[b] = copy.deepcopy(policy)

    try:
        for b in range(n):
            start(b)
        obs = venv.observation()
        meter.observe(obs, running)
        act = _per_flock(policies) if policy.stateful else _shared(batched(policy))
        actions = np.zeros((n, config.num_uavs, 2))
        while running.any():
            flying = np.flatnonzero(running)
            actions[flying] = act(obs, flying)
            ts = venv.step(actions, active=running)
            assert ts.reward is not None  # only reset() returns None
            obs = ts.observation
            meter.step(obs, ts.reward, venv.reward_term_totals(), running)
            last = running & (ts.step_type == dm_env.StepType.LAST)
            if last.any():
                for b in map(int, np.flatnonzero(last)):
                    env = venv.envs[b]
                    results[owners[b]] = meter.result(b, env.task.outcome(),
                                                      env.task.step_count, seeds[owners[b]])
                    start(b)
                obs = venv.observation()
                meter.observe(obs, last & running)
    finally:
        if own:
            venv.close()
    return [results[i] for i in range(len(seeds))]


def _shared(policy: BatchPolicy) -> FlockPolicy:
    """One policy for the flocks asked: the rows of their observations only, so that flocks with
    no episode left cost nothing (a per-UAV policy's action does not depend on the other rows
    of its call)."""
    def call(obs: Observation, flocks: np.ndarray) -> np.ndarray:
        return policy({key: value[flocks] for key, value in obs.items()})
    return call


def _per_flock(policies: list[Policy]) -> FlockPolicy:
    """Flock b's own copy of a stateful policy for each flock b asked."""
    def call(obs: Observation, flocks: np.ndarray) -> np.ndarray:
        return np.stack([policies[b]({key: value[b] for key, value in obs.items()})
                         for b in flocks])
    return call
