"""Jobs: the unit of work every executor maps (a policy spec, a task and city seeds), and the
task a policy is evaluated in.

A job names its policy by spec and loads it where it runs, so it pickles small, and its
results are the same in any process or on any machine.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from collections import OrderedDict
from typing import Any

from flock_mj.env import suite
from flock_mj.env.suite import FlockEnvironment
from flock_mj.env.vector import FlockVectorEnv
from flock_mj.evaluation.batched import run_episodes
from flock_mj.evaluation.rollout import run_episode
from flock_mj.policies import load_policy

Job = tuple[str, str, dict[str, Any], list[int]]
"""(policy spec, task name, task kwargs without "random", city seeds): one unit of work."""
BATCH = 32
"""Flocks a worker steps together in its vector environment."""
KEPT = 4
"""Vector environments a process keeps between jobs (the most recently used)."""
_kept: OrderedDict[str, FlockVectorEnv] = OrderedDict()


def policy_task(policy: str) -> dict[str, Any]:
    """Task kwargs for evaluating `policy`: its declared `task_kwargs`, the whole task a learned
    policy was trained on (world, reward, protocol), or nothing for a scripted controller (the
    registered task's defaults)."""
    return dict(load_policy(policy).task_kwargs)


def policy_env(policy: str, task: str = "navigate", num_uavs: int = 7,
               protocol: str | None = None, seed: int = 0,
               base: dict[str, Any] | None = None) -> FlockEnvironment:
    """The environment in which to show `policy`: the task it was trained on (a checkpoint's
    world, reward and protocol; the registered task's defaults for a scripted controller), with
    `num_uavs`, `protocol` (None: the policy's own, else "I") and the city of `seed`.

    Args:
        base: task kwargs to start from instead of the policy's own (to put two policies in
            exactly the same city).
    """
    kwargs = dict(policy_task(policy) if base is None else base)
    kwargs.update(num_uavs=num_uavs, random=seed)
    if protocol is not None:
        kwargs["protocol"] = protocol
    return suite.load(task, kwargs)


def run_chunk(job: Job) -> list[dict[str, Any]]:
    """Runs `job`'s policy once on each of its seeds; the same in any process or machine.

    The episodes run together through the vector environment (`batched.run_episodes`), with
    results equal, episode for episode, to one `run_episode` per seed in a fresh environment:
    a stateful policy (the random controller's generator) starts every episode from a fresh
    copy of the policy as loaded, so each seed gives the same result whatever the chunking;
    per-UAV policies take one batched call per step.

    Args:
        job: (policy spec for `flock_mj.load_policy`, task name, task kwargs, seeds).

    Returns:
        One `EpisodeResult` as a dict per seed, in seed order.
    """
    policy_name, task_name, task, seeds = job
    results = run_episodes(load_policy(policy_name), task_name, task, seeds,
                           venv=vector_env(task_name, task, max(1, min(BATCH, len(seeds)))))
    return [dataclasses.asdict(r) for r in results]


def vector_env(task_name: str, task: dict[str, Any], num_envs: int) -> FlockVectorEnv:
    """A vector environment of `num_envs` flocks of the task, kept in this process for the
    next job of the same task (building one compiles a MuJoCo model per flock, some 20 ms
    each); the `KEPT` most recently used are kept, the others closed. A kept environment's
    history does not reach a job: `batched.run_episodes` restarts every flock in its city."""
    key = json.dumps([task_name, task, num_envs], sort_keys=True, default=repr)
    venv = _kept.pop(key, None)
    if venv is None:
        venv = FlockVectorEnv(task_name, num_envs, {**task, "random": 0}, threads=1)
    _kept[key] = venv
    while len(_kept) > KEPT:
        _kept.popitem(last=False)[1].close()
    return venv


def kept_environments() -> int:
    """How many vector environments this process keeps for the next jobs."""
    return len(_kept)


def release_environments() -> None:
    """Closes and forgets the vector environments this process keeps."""
    while _kept:
        _kept.popitem()[1].close()


def run_chunk_single(job: Job) -> list[dict[str, Any]]:
    """`run_chunk` the reference way: a fresh single environment per seed (`flock-mj evaluate
    --single`; scripts/benchmark_eval.py times it against the batched path)."""
    policy_name, task_name, task, seeds = job
    loaded = load_policy(policy_name)
    out = []
    for seed in seeds:
        env = suite.load(task_name, {**task, "random": seed})
        policy = copy.deepcopy(loaded) if loaded.stateful else loaded
        result, _ = run_episode(env, policy, seed=seed)
        out.append(dataclasses.asdict(result))
    return out
