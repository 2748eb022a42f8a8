"""The generalisation study: every controller at every flock size, resumable cell by cell."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path

from flock_mj.evaluation.report import markdown_table
from flock_mj.evaluation.runner import EVAL_SEED_START, Cell, evaluate

CONTROLLERS = ("protocol1", "protocol2", "swarm", "swarm_safe", "classic", "classic_scaled",
               "greedy", "random")
SIZES = (3, 5, 7, 10, 20, 50)


def cell_path(out_dir: Path, policy: str, k: int) -> Path:
    safe = policy.replace("/", "_").replace(".", "_")
    return out_dir / "cells" / f"{safe}_K{k}.json"


def run_study(
    out_dir: str | Path,
    controllers: Sequence[str] = CONTROLLERS,
    sizes: Sequence[int] = SIZES,
    episodes: int = 200,
    task_name: str = "navigate",
    seed_start: int = EVAL_SEED_START,
    workers: int = 2,
    progress: bool = True,
) -> list[Cell]:
    """Evaluates each (controller, K) cell not yet on disk, then writes table, JSON and plot.

    Each finished cell is saved as out_dir/cells/<controller>_K<k>.json, so an interrupted
    study resumes where it stopped. Every cell uses the same held-out cities.
    """
    out = Path(out_dir)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    cells: list[Cell] = []
    for policy in controllers:
        for k in sizes:
            saved = load_cell(cell_path(out, policy, k), episodes, seed_start)
            if saved is not None:
                cells.append(saved)
                continue
            start = time.perf_counter()
            (cell,) = evaluate(policy, [k], None, episodes, task_name, seed_start, workers,
                               progress=progress)
            save_cell(out, cell, time.perf_counter() - start)
            cells.append(cell)
    write_outputs(cells, out)
    return cells


def load_cell(path: Path, episodes: int, seed_start: int) -> Cell | None:
    """The cell saved at `path` if it holds `episodes` episodes from `seed_start` in the current
    format, of the policy as it is now (`policies.fingerprint`: the same file, the same
    inference); None if it is missing or stale (then it is recomputed)."""
    from flock_mj.policies import fingerprint

    if not path.exists():
        return None
    saved = json.loads(path.read_text())
    fields = [f.name for f in dataclasses.fields(Cell)]
    if not set(fields) <= set(saved) or saved["episodes"] != episodes \
            or saved["seeds"][0] != seed_start \
            or saved.get("fingerprint") != fingerprint(saved["policy"]):
        return None
    values = {name: saved[name] for name in fields}
    values["success_ci"] = tuple(values["success_ci"])
    values["seeds"] = tuple(values["seeds"])
    return Cell(**values)


def save_cell(out_dir: Path, cell: Cell, wall_s: float) -> None:
    """Writes `cell` (with its `wall_s` and the policy's fingerprint) to its file under
    out_dir/cells, atomically."""
    from flock_mj.policies import fingerprint

    path = cell_path(out_dir, cell.policy, cell.num_uavs)
    tmp = path.with_suffix(".tmp")
    extra = {"wall_s": wall_s, "fingerprint": fingerprint(cell.policy)}
    tmp.write_text(json.dumps(dataclasses.asdict(cell) | extra, indent=1))
    tmp.replace(path)


def write_outputs(cells: Sequence[Cell], out: Path) -> None:
    """study.md (table) and study.json; `flock_mj.viz.figures.plot_success` draws the plot."""
    (out / "study.md").write_text(markdown_table(cells))
    (out / "study.json").write_text(json.dumps([dataclasses.asdict(c) for c in cells], indent=1))
