"""Evaluate policies without noise on held-out seeds: success with Wilson intervals and
flocking metrics.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing as mp
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flock_mj import metrics, suite
from flock_mj.config import to_dict
from flock_mj.rollout import EpisodeResult, run_episode
from flock_mj.task import TaskConfig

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
    """Mean fraction of steps with a connected 50 m proximity graph."""
    mean_return: float
    seeds: tuple[int, int]
    """First and last seed used."""


def policy_task(policy: str) -> dict[str, Any]:
    """Task kwargs for evaluating `policy`: the whole task a learned policy was trained on
    (world, reward, protocol), or nothing for a scripted one (the registered task's defaults)."""
    from flock_mj.policies import SCRIPTED, load_policy

    if policy in SCRIPTED:
        return {}
    task = getattr(load_policy(policy), "task_config", None)
    return to_dict(task) if isinstance(task, TaskConfig) else {}


def _run_chunk(job: tuple[str, str, dict[str, Any], list[int]]) -> list[dict[str, Any]]:
    from flock_mj.policies import load_policy

    policy_name, task_name, task, seeds = job
    policy = load_policy(policy_name)
    out = []
    for seed in seeds:
        env = suite.load(task_name, {**task, "random": seed})
        result, _ = run_episode(env, policy, seed=seed)
        out.append(dataclasses.asdict(result))
    return out


def summarise(policy: str, protocol: str, results: Sequence[EpisodeResult | dict[str, Any]]
              ) -> Cell:
    """Aggregates episode results into a Cell."""
    rows = [r if isinstance(r, dict) else dataclasses.asdict(r) for r in results]
    n = len(rows)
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
                mean("mean_return"), (min(seeds), max(seeds)))


def evaluate(
    policy: str,
    sizes: Iterable[int] = (3, 5, 7),
    protocols: Iterable[str] | None = None,
    episodes: int = 200,
    task_name: str = "navigate",
    seed_start: int = EVAL_SEED_START,
    workers: int = 2,
    chunk: int = 10,
    progress: bool = True,
) -> list[Cell]:
    """Runs `policy` deterministically on `episodes` held-out cities per (size, protocol).

    Args:
        policy: anything `flock_mj.load_policy` accepts.
        sizes: flock sizes K.
        protocols: observation protocols; default: the one the policy was trained with.
        episodes: episodes per cell; cell seeds are seed_start .. seed_start + episodes - 1, the
            same cities for every cell and every policy.
        workers: processes (one per core).
    """
    base = policy_task(policy)
    protocols = list(protocols) if protocols is not None else [base.get("protocol", "I")]
    jobs, keys = [], []
    for k in sizes:
        for protocol in protocols:
            task = {**base, "num_uavs": k, "protocol": protocol}
            seeds = list(range(seed_start, seed_start + episodes))
            for i in range(0, episodes, chunk):
                jobs.append((policy, task_name, task, seeds[i:i + chunk]))
                keys.append((k, protocol))
    results: dict[tuple[int, str], list[dict[str, Any]]] = {key: [] for key in keys}
    for key, rows in zip(keys, _map(jobs, workers, progress, f"eval {policy}"), strict=True):
        results[key] += rows
    return [summarise(policy, p, results[(k, p)]) for (k, p) in dict.fromkeys(keys)]


def _map(jobs: list[Any], workers: int, progress: bool, label: str) -> list[Any]:
    """Runs `_run_chunk` over jobs in order, in `workers` spawned processes."""
    from tqdm import tqdm

    bar = tqdm(total=len(jobs), desc=label, unit="chunk", disable=not progress)
    if workers <= 1:
        out = []
        for job in jobs:
            out.append(_run_chunk(job))
            bar.update(1)
        bar.close()
        return out
    # One process per core, each single-threaded: BLAS and torch thread pools inside every
    # worker only fight each other (small-matrix inference ran 50x slower that way).
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        with mp.get_context("spawn").Pool(workers, initializer=_single_thread) as pool:
            out = []
            for rows in pool.imap(_run_chunk, jobs):
                out.append(rows)
                bar.update(1)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    bar.close()
    return out


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _single_thread() -> None:
    import torch

    torch.set_num_threads(1)


def markdown_table(cells: Sequence[Cell], paper: dict[tuple[str, int], float] | None = None
                   ) -> str:
    """A Markdown table of cells (and the paper's success rate per (protocol, K) if given)."""
    head = ["policy", "protocol", "K", "episodes", "success [95% CI]"]
    if paper:
        head.append("paper")
    head += ["crash", "UAV-UAV", "arrival step", "NN dist (m)", "cohesion"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in cells:
        row = [c.policy, c.protocol, str(c.num_uavs), str(c.episodes),
               f"{100 * c.success_rate:.1f}% [{100 * c.success_ci[0]:.1f}, "
               f"{100 * c.success_ci[1]:.1f}]"]
        if paper:
            ref = paper.get((c.policy, c.num_uavs))
            row.append(f"{ref:.0f}%" if ref is not None else "-")
        row += [f"{100 * c.crash_rate:.1f}%", f"{100 * c.collision_rate:.1f}%",
                f"{c.mean_arrival_time:.0f}", f"{c.mean_nn_distance:.1f}", f"{c.cohesion:.2f}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_report(cells: Sequence[Cell], stem: str | Path, title: str = "",
                 paper: dict[tuple[str, int], float] | None = None) -> tuple[Path, Path]:
    """Writes `stem`.md and `stem`.json; returns their paths."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    md, js = stem.with_suffix(".md"), stem.with_suffix(".json")
    md.write_text((f"## {title}\n\n" if title else "") + markdown_table(cells, paper))
    js.write_text(json.dumps([dataclasses.asdict(c) for c in cells], indent=1))
    return md, js


PAPER_TABLE2 = {("protocol1", 3): 95.0, ("protocol1", 5): 95.0, ("protocol1", 7): 90.0,
                ("protocol2", 3): 72.0, ("protocol2", 5): 69.0, ("protocol2", 7): 51.0}
"""Table 2 of the paper, success rates in percent, by shipped policy and K."""
