"""The generalisation study: every controller at every flock size, resumable cell by cell, on
any executor; and the study of a set of training runs' policies (one per seed)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from flock_mj.agent.config import EVAL_SEED_START
from flock_mj.agent.files import write_atomic
from flock_mj.evaluation.cells import Cell, CellKey, cell_jobs, run_cells
from flock_mj.evaluation.executors import Executor, LocalExecutor
from flock_mj.evaluation.jobs import Job
from flock_mj.evaluation.report import markdown_table
from flock_mj.policies import fingerprint

if TYPE_CHECKING:
    from flock_mj.agent.config import TrainConfig

CONTROLLERS = ("protocol1", "protocol2", "swarm", "swarm_unshielded", "swarm_v1", "swarm_v1_safe",
               "swarm_v1_barrier", "classic", "classic_scaled", "orca", "classic_scaled_barrier",
               "greedy", "random")
SIZES = (3, 5, 7, 10, 20, 50)


_PLAIN = re.compile(r"[a-z0-9_]+")
"""Specs named as they are (the controllers, "greedy", "protocol1", ...); no hashed name is
one of them, as every hashed name holds a "-"."""


def cell_name(policy: str) -> str:
    """The file name stem of `policy`'s cells, distinct for distinct specs: a plain spec
    (lower-case letters, digits, "_") as it is, any other (a path) a readable slug of its end
    plus "-" and 12 hex digits of the SHA-256 of the whole spec ("runs/a/policy.pt" ->
    "runs_a_policy_pt-<hash>", never the name of "runs/a_policy.pt")."""
    if _PLAIN.fullmatch(policy):
        return policy
    slug = re.sub(r"[^A-Za-z0-9_]+", "_", policy).strip("_")[-48:].strip("_") or "policy"
    return f"{slug}-{hashlib.sha256(policy.encode()).hexdigest()[:12]}"


def cell_path(out_dir: Path, policy: str, k: int) -> Path:
    """Where the cell of `policy` at K = `k` is saved under `out_dir` (see `cell_name`)."""
    return out_dir / "cells" / f"{cell_name(str(policy))}_K{k}.json"


def run_study(
    out_dir: str | Path,
    controllers: Sequence[str] = CONTROLLERS,
    sizes: Sequence[int] = SIZES,
    episodes: int = 200,
    task_name: str = "navigate",
    seed_start: int = EVAL_SEED_START,
    workers: int = 2,
    progress: bool = True,
    *,
    executor: Executor | None = None,
    chunk: int = 50,
) -> list[Cell]:
    """Evaluates each (controller, K) cell not yet on disk, then writes table and JSON (the
    command draws the plot).

    The jobs of every missing cell run at once on `executor` (default: a `LocalExecutor` of
    `workers` processes); each cell is saved the moment its last job is in, as
    out_dir/cells/<cell_name(controller)>_K<k>.json, so an interrupted study resumes where it
    stopped. Every cell uses the same held-out cities.
    """
    out = Path(out_dir)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    found: dict[tuple[str, int], Cell] = {}
    jobs: list[tuple[CellKey, Job]] = []
    for policy in controllers:
        for k in sizes:
            saved = load_cell(cell_path(out, policy, k), episodes, seed_start, policy=policy)
            if saved is not None:
                found[(policy, k)] = saved
                continue
            jobs += cell_jobs(policy, [k], None, episodes, task_name, seed_start, chunk)
    if jobs:
        def save(cell: Cell, wall_s: float) -> None:
            save_cell(out, cell, wall_s)

        ran = run_cells(jobs, executor or LocalExecutor(workers, progress), "study", save)
        for (policy, k, _), cell in ran.items():
            found[(policy, k)] = cell
    cells = [found[(policy, k)] for policy in controllers for k in sizes]
    write_outputs(cells, out)
    return cells


def load_cell(path: Path, episodes: int, seed_start: int, *, policy: str | None = None
              ) -> Cell | None:
    """The cell saved at `path` if it is `policy`'s and holds `episodes` episodes from
    `seed_start` in the current format, of the policy as it is now (`policies.fingerprint`:
    the same file, the same inference); None if it is missing, another spec's or stale (then it
    is recomputed).

    A cell is a spec's when the spec string stored in it is `policy` (if given) and the file
    has the name `cell_path` gives that spec and its K (so a file written under another
    naming, where two specs could share a name, is never reused)."""
    if not path.exists():
        return None
    saved = json.loads(path.read_text())
    fields = [f.name for f in dataclasses.fields(Cell)]
    if not set(fields) <= set(saved) or not isinstance(saved["policy"], str) \
            or (policy is not None and saved["policy"] != str(policy)) \
            or path.name != cell_path(path.parent, saved["policy"], saved["num_uavs"]).name \
            or saved["episodes"] != episodes \
            or saved["seeds"][0] != seed_start \
            or saved.get("fingerprint") != fingerprint(saved["policy"]):
        return None
    values = {name: saved[name] for name in fields}
    values["success_ci"] = tuple(values["success_ci"])
    values["seeds"] = tuple(values["seeds"])
    return Cell(**values)


def save_cell(out_dir: Path, cell: Cell, wall_s: float) -> None:
    """Writes `cell` (with its `wall_s` and the policy's fingerprint; its "policy" field is the
    spec, which `load_cell` checks) to its file under out_dir/cells, atomically.

    `wall_s` is the study's wall-clock from the previous cell's completion (or the study's
    start) to this one's (`cells.run_cells`), so a study's cells sum to its time."""
    path = cell_path(out_dir, cell.policy, cell.num_uavs)
    extra = {"wall_s": wall_s, "fingerprint": fingerprint(cell.policy)}
    write_atomic(path, json.dumps(dataclasses.asdict(cell) | extra, indent=1))


def write_outputs(cells: Sequence[Cell], out: Path) -> None:
    """study.md (table) and study.json, atomically; `flock_mj.viz.figures.plot_success` draws
    the plot."""
    write_atomic(out / "study.md", markdown_table(cells))
    write_atomic(out / "study.json", json.dumps([dataclasses.asdict(c) for c in cells], indent=1))


def evaluate_runs(configs: Sequence[TrainConfig], sizes: Sequence[int] = (3, 5, 7),
                  episodes: int = 200, task_name: str | None = None,
                  seed_start: int = EVAL_SEED_START, executor: Executor | None = None
                  ) -> dict[int, list[Cell]]:
    """Table 2 cells of each run's policy.pt (its own protocol), as a study in
    <run_dir>/../eval; a saved cell older than its policy file is recomputed.

    Args:
        task_name: default: the task the runs trained on.
        executor: where the jobs run (default: a `LocalExecutor` of 2 processes).

    Returns:
        Training seed -> its cells.
    """
    policies = {c.seed: str(Path(c.run_dir) / "policy.pt") for c in configs}
    out = Path(configs[0].run_dir).parent / "eval"
    task = task_name or configs[0].task_name
    for policy in policies.values():
        for k in sizes:
            path = cell_path(out, policy, k)
            if path.exists() and path.stat().st_mtime < Path(policy).stat().st_mtime:
                path.unlink()
    cells = run_study(out, list(policies.values()), sizes, episodes, task, seed_start,
                      executor=executor)
    return {s: [c for c in cells if c.policy == p] for s, p in policies.items()}
