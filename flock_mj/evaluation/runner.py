"""Evaluate policies without noise on held-out seeds: success with Wilson intervals and
flocking metrics.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import multiprocessing as mp
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from flock_mj.config import check_int
from flock_mj.env import suite
from flock_mj.env.suite import FlockEnvironment
from flock_mj.errors import ConfigError
from flock_mj.evaluation import metrics
from flock_mj.evaluation.batched import run_episodes
from flock_mj.evaluation.rollout import EpisodeResult, run_episode

EVAL_SEED_START = 1_000_000
"""Evaluation cities use seeds from here on; training seeds are below 1_000_000 (TrainConfig)."""


@dataclasses.dataclass(frozen=True)
class Cell:
    """One controller on one flock size and protocol."""

    policy: str
    num_uavs: int
    protocol: str
    episodes: int
    success_rate: float
    success_ci: tuple[float, float]
    """95% Wilson interval."""
    crash_rate: float
    """Fraction of UAVs that crashed (into buildings or UAVs)."""
    collision_rate: float
    """Fraction of UAVs that crashed into another UAV."""
    mean_arrival_time: float
    """Mean arrival step of the UAVs that arrived."""
    mean_nn_distance: float
    """Mean nearest-neighbour distance while flying, metres."""
    cohesion: float
    """Mean fraction of steps with a connected proximity graph of the task's too_far radius."""
    mean_return: float
    seeds: tuple[int, int]
    """First and last seed used."""
    arrival_rate: float = float("nan")
    """Fraction of UAVs that arrived (per-UAV arrival rate)."""
    steer_change: float = float("nan")
    """Mean |change of steering| per step, rad (control smoothness)."""
    speed_change: float = float("nan")
    """Mean |change of speed| per step, m/s."""


def policy_task(policy: str) -> dict[str, Any]:
    """Task kwargs for evaluating `policy`: the whole task a learned policy was trained on
    (world, reward, protocol), or nothing for a scripted one (the registered task's defaults)."""
    from flock_mj.policies import SCRIPTED, load_policy

    if policy in SCRIPTED:
        return {}
    return dict(getattr(load_policy(policy), "task_kwargs", {}))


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


Job = tuple[str, str, dict[str, Any], list[int]]
"""(policy spec, task name, task kwargs without "random", city seeds): one unit of work."""


def run_chunk(job: Job) -> list[dict[str, Any]]:
    """Runs `job`'s policy once on each of its seeds; the same in any process or machine.

    The episodes run together through the vector environment (`batched.run_episodes`), with
    results equal, episode for episode, to one `run_episode` per seed in a fresh environment.
    Scripted controllers start every episode from a fresh copy of the policy as loaded, so a
    stateful one (the random controller's generator) gives each seed the same result whatever
    the chunking; learned policies are stateless and take one batched call per step.

    Args:
        job: (policy spec for `flock_mj.load_policy`, task name, task kwargs, seeds); the
            policy is loaded here, so the job pickles small.

    Returns:
        One `EpisodeResult` as a dict per seed, in seed order.
    """
    from flock_mj.policies import load_policy

    policy_name, task_name, task, seeds = job
    loaded = load_policy(policy_name)
    stateless = getattr(loaded, "per_uav", False)
    results = run_episodes(loaded, task_name, task, seeds, num_envs=BATCH,
                           fresh=None if stateless else (lambda: copy.deepcopy(loaded)))
    return [dataclasses.asdict(r) for r in results]


BATCH = 32
"""Flocks a worker steps together in its vector environment."""


def run_chunk_single(job: Job) -> list[dict[str, Any]]:
    """`run_chunk` the old way: a fresh single environment per seed (the reference path that
    scripts/benchmark_eval.py times against the batched one)."""
    from flock_mj.policies import load_policy

    policy_name, task_name, task, seeds = job
    loaded = load_policy(policy_name)
    out = []
    for seed in seeds:
        env = suite.load(task_name, {**task, "random": seed})
        result, _ = run_episode(env, copy.deepcopy(loaded), seed=seed)
        out.append(dataclasses.asdict(result))
    return out


def summarise(policy: str, protocol: str, results: Sequence[EpisodeResult | dict[str, Any]]
              ) -> Cell:
    """Aggregates episode results (of one flock size) into a Cell."""
    rows = [r if isinstance(r, dict) else dataclasses.asdict(r) for r in results]
    n = len(rows)
    if n == 0:
        raise ConfigError(f"no episode results to summarise for {policy!r}")
    k = int(rows[0]["num_uavs"])
    wins = sum(bool(r["success"]) for r in rows)

    def mean(key: str) -> float:
        values = [r[key] for r in rows if not math.isnan(r[key])]
        return float(np.mean(values)) if values else float("nan")

    seeds = [int(r["seed"]) for r in rows]
    return Cell(policy, k, protocol, n, wins / n, metrics.wilson_interval(wins, n),
                sum(r["crashed"] for r in rows) / (n * k),
                sum(r["collided"] for r in rows) / (n * k),
                mean("mean_arrival_time"), mean("mean_nn_distance"), mean("cohesion"),
                mean("mean_return"), (min(seeds), max(seeds)),
                sum(r["arrived"] for r in rows) / (n * k), mean("steer_change"),
                mean("speed_change"))


def evaluation_jobs(
    policy: str, sizes: Iterable[int], protocols: Iterable[str] | None, episodes: int,
    task_name: str = "navigate", seed_start: int = EVAL_SEED_START, chunk: int = 50,
) -> tuple[list[Job], list[tuple[int, str]]]:
    """The jobs of `evaluate` (for `run_chunk` on any executor) and each job's (K, protocol).

    Raises:
        ConfigError: episodes or chunk below 1, or no flock size.
    """
    sizes = list(sizes)
    check_int("evaluate", "episodes", episodes, 1)
    check_int("evaluate", "chunk", chunk, 1)
    if not sizes:
        raise ConfigError("evaluate.sizes is empty; give at least one flock size")
    base = policy_task(policy)
    protocols = list(protocols) if protocols is not None else [base.get("protocol", "I")]
    seeds = list(range(seed_start, seed_start + episodes))
    jobs, keys = [], []
    for k in sizes:
        for protocol in protocols:
            task = {**base, "num_uavs": k, "protocol": protocol}
            for i in range(0, episodes, chunk):
                jobs.append((policy, task_name, task, seeds[i:i + chunk]))
                keys.append((k, protocol))
    return jobs, keys


def collect(policy: str, keys: Sequence[tuple[int, str]], outputs: Iterable[list[dict[str, Any]]]
            ) -> list[Cell]:
    """Cells from `run_chunk` outputs, given in the order of their jobs' `keys`."""
    results: dict[tuple[int, str], list[dict[str, Any]]] = {key: [] for key in keys}
    for key, rows in zip(keys, outputs, strict=True):
        results[key] += rows
    return [summarise(policy, p, results[(k, p)]) for (k, p) in results]


def evaluate(
    policy: str,
    sizes: Iterable[int] = (3, 5, 7),
    protocols: Iterable[str] | None = None,
    episodes: int = 200,
    task_name: str = "navigate",
    seed_start: int = EVAL_SEED_START,
    workers: int = 2,
    chunk: int = 50,
    progress: bool = True,
    single: bool = False,
) -> list[Cell]:
    """Runs `policy` deterministically on `episodes` held-out cities per (size, protocol).

    Args:
        policy: anything `flock_mj.load_policy` accepts.
        sizes: flock sizes K.
        protocols: observation protocols; default: the one the policy was trained with.
        episodes: episodes per cell; cell seeds are seed_start .. seed_start + episodes - 1, the
            same cities for every cell and every policy.
        workers: processes (one per core); the cells do not depend on it.
        chunk: episodes per job (a job's episodes share one vector environment).
        single: run each episode in its own environment (the reference path) instead.

    Raises:
        ConfigError: episodes, chunk or workers below 1, or no flock size.
    """
    check_int("evaluate", "workers", workers, 1)
    jobs, keys = evaluation_jobs(policy, sizes, protocols, episodes, task_name, seed_start, chunk)
    run = run_chunk_single if single else run_chunk
    return collect(policy, keys, _map(jobs, workers, progress, f"eval {policy}", run))


def _map(jobs: list[Job], workers: int, progress: bool, label: str,
         run: Callable[[Job], list[dict[str, Any]]]) -> list[Any]:
    """Runs `run` over jobs in order, in `workers` spawned processes (1: in this one)."""
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc=label, unit="chunk", disable=not progress)
    out = []
    if workers == 1:
        for job in jobs:
            out.append(run(job))
            bar.update(1)
    else:
        with mp.get_context("spawn").Pool(workers, initializer=single_thread) as pool:
            for rows in pool.imap(run, jobs):
                out.append(rows)
                bar.update(1)
    bar.close()
    return out


def single_thread() -> None:
    """Worker initializer: one thread for torch and for every BLAS/OpenMP pool in the process.

    One process per core, each single-threaded: thread pools inside every worker only fight
    each other (small-matrix inference ran 50x slower that way). threadpoolctl limits the pools
    already loaded, so torch is imported first.
    """
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    threadpool_limits(limits=1)
